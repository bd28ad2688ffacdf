//! `eventpoint publish`: sends a file's events to a zenoh key as event packets
//! (`eventpoint::source::wire`), paced like the daemon's file source.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use eventpoint::EventBatch;
use eventpoint::formats::EventReader;
use eventpoint::source::wire;
use eventpoint::zenoh_session::ZenohSection;
use zenoh::Wait;

use super::InputArgs;

/// Arguments of `eventpoint publish`.
#[derive(clap::Args)]
pub struct Args {
    /// The event file.
    file: PathBuf,
    /// The key to publish on.
    #[arg(long, default_value = "eventpoint/cam0/events")]
    key: String,
    /// Endpoints to connect to (a daemon, a router).
    #[arg(long)]
    connect: Vec<String>,
    /// Event time per packet, milliseconds.
    #[arg(long, default_value_t = 5.0)]
    packet_ms: f64,
    /// Pace: a factor over real time; 0 sends as fast as possible.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Wait this long after connecting, so subscriptions are known before the first packet.
    #[arg(long, default_value_t = 500)]
    settle_ms: u64,
    #[command(flatten)]
    input: InputArgs,
}

pub fn run(args: Args) -> Result<()> {
    let mut reader = EventReader::open(&args.file, &args.input.options())?;
    let sensor = reader.sensor().context("the file gives no sensor size; give --sensor")?;
    let section = ZenohSection { enabled: true, connect: args.connect.clone(), ..ZenohSection::default() };
    let session =
        zenoh::open(section.zenoh_config().map_err(anyhow::Error::msg)?).wait().map_err(|e| anyhow!("zenoh: {e}"))?;
    let publisher = session
        .declare_publisher(args.key.clone())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow!("zenoh: {e}"))?;
    std::thread::sleep(Duration::from_millis(args.settle_ms));
    let packet_us = (args.packet_ms * 1e3).round().max(1.0) as i64;
    let (mut batch, mut packet) = (EventBatch::default(), EventBatch::default());
    let (wall0, mut t0, mut packets, mut events) = (Instant::now(), None::<i64>, 0u64, 0u64);
    let mut send = |packet: &mut EventBatch| -> Result<()> {
        let (Some(&first), Some(&last)) = (packet.t_us.first(), packet.t_us.last()) else { return Ok(()) };
        let start = *t0.get_or_insert(first);
        if args.speed > 0.0 {
            let due = Duration::from_secs_f64(((last - start) as f64 * 1e-6 / args.speed).max(0.0));
            if let Some(wait) = due.checked_sub(wall0.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        publisher.put(wire::encode_columns(sensor, packet)).wait().map_err(|e| anyhow!("zenoh put: {e}"))?;
        packets += 1;
        events += packet.len() as u64;
        packet.clear();
        Ok(())
    };
    while reader.next_batch(&mut batch)? {
        for i in 0..batch.len() {
            if packet.t_us.first().is_some_and(|&f| batch.t_us[i] - f >= packet_us) {
                send(&mut packet)?;
            }
            packet.push(batch.get(i));
        }
    }
    send(&mut packet)?;
    println!("{}: {events} events in {packets} packets on {}", args.file.display(), args.key);
    Ok(())
}
