//! `eventpoint run`: the streaming daemon (see `eventpoint::daemon`).

use std::path::PathBuf;

use anyhow::Result;
use eventpoint::daemon::{self, DaemonConfig};

/// Arguments of `eventpoint run`.
#[derive(clap::Args)]
pub struct Args {
    /// The daemon's configuration (see config/default.toml).
    #[arg(long, default_value = "config/default.toml")]
    config: PathBuf,
    /// Print every frame's result as a JSON line.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let config = DaemonConfig::from_file(&args.config).map_err(anyhow::Error::msg)?;
    tracing::info!(camera = %config.camera.name, source = %config.source.path.display(), "starting");
    // SIGINT and SIGTERM stop the source; the stages drain and files are closed.
    let stats = daemon::run_until_signal(&config, |result| {
        if args.json {
            println!("{}", serde_json::to_string(result).expect("results serialize"));
        }
    })?;
    for note in &stats.notes {
        let level = if note.starts_with(eventpoint::stage::slicer::NO_FRAME) { "warning" } else { "note" };
        eprintln!("{level}: {note}");
    }
    eprintln!("{}", serde_json::to_string(&stats)?);
    Ok(())
}
