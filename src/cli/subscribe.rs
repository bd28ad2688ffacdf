//! `eventpoint subscribe`: prints what is published under a zenoh key expression.

use std::time::Duration;

use anyhow::{Result, anyhow};
use eventpoint::runtime::zenoh_session::ZenohSection;
use zenoh::Wait;

/// Arguments of `eventpoint subscribe`.
#[derive(clap::Args)]
pub struct Args {
    /// Key expression, e.g. `eventpoint/**` or `eventpoint/cam0/features`.
    key: String,
    /// Endpoints to connect to (a router or a daemon), e.g. `tcp/127.0.0.1:7447`.
    #[arg(long)]
    connect: Vec<String>,
    /// Stop after this many samples.
    #[arg(long)]
    count: Option<usize>,
    /// Stop after this many seconds without a sample.
    #[arg(long)]
    idle_s: Option<f64>,
}

pub fn run(args: Args) -> Result<()> {
    let section = ZenohSection { enabled: true, connect: args.connect.clone(), ..ZenohSection::default() };
    let session =
        zenoh::open(section.zenoh_config().map_err(anyhow::Error::msg)?).wait().map_err(|e| anyhow!("zenoh: {e}"))?;
    let subscriber = session.declare_subscriber(&args.key).wait().map_err(|e| anyhow!("zenoh: {e}"))?;
    let idle = args.idle_s.map(Duration::from_secs_f64);
    let mut seen = 0usize;
    while args.count.is_none_or(|n| seen < n) {
        let sample = match idle {
            Some(d) => match subscriber.recv_timeout(d).map_err(|e| anyhow!("zenoh: {e}"))? {
                Some(s) => s,
                None => break,
            },
            None => subscriber.recv().map_err(|e| anyhow!("zenoh: {e}"))?,
        };
        let payload = sample.payload().to_bytes();
        println!("{} {}", sample.key_expr(), String::from_utf8_lossy(&payload));
        seen += 1;
    }
    Ok(())
}
