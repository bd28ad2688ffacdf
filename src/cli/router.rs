//! `eventpoint router`: a zenoh router in this process (feature `zenoh`), for deployments
//! without the zenoh project's `zenohd`. It reads the same configuration file
//! (`deploy/zenoh-router.json5`) and runs until SIGINT or SIGTERM.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use zenoh::Wait;

/// Arguments of `eventpoint router`.
#[derive(clap::Args)]
pub struct Args {
    /// zenoh configuration (JSON5, as for `zenohd -c`); default: zenoh's router defaults.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Endpoints to listen on instead of the configuration's, e.g. `tcp/0.0.0.0:7447`.
    #[arg(long)]
    listen: Vec<String>,
}

/// Runs `eventpoint router`.
pub fn run(args: Args) -> Result<()> {
    let mut config = match &args.config {
        Some(path) => zenoh::Config::from_file(path).map_err(|e| anyhow!("{}: {e}", path.display()))?,
        None => zenoh::Config::default(),
    };
    let mode = config.get_json("mode").unwrap_or_default();
    if !(mode.is_empty() || mode == "null" || mode == "\"router\"") {
        anyhow::bail!("the router's configuration sets mode = {mode}; it must be \"router\"");
    }
    config.insert_json5("mode", "\"router\"").map_err(|e| anyhow!("zenoh mode: {e}"))?;
    if !args.listen.is_empty() {
        let endpoints = serde_json::to_string(&args.listen).expect("strings");
        config.insert_json5("listen/endpoints", &endpoints).map_err(|e| anyhow!("--listen: {e}"))?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("installing the signal handler")?;
    }
    let session = zenoh::open(config).wait().map_err(|e| anyhow!("zenoh router: {e}"))?;
    tracing::info!(zid = %session.zid(), "zenoh router running");
    eprintln!("router {} running; SIGINT or SIGTERM stops it", session.zid());
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(100));
    }
    session.close().wait().map_err(|e| anyhow!("closing the router: {e}"))?;
    Ok(())
}
