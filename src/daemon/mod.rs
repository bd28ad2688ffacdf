//! `eventpoint run`: the streaming daemon, components by role wired from the config
//! (`topology`):
//!
//! ```text
//! sources (tokio)            stages (threads)                               sinks
//! file | zenoh ─[batches]→ ring + slicer ─[frame queue]→ inference workers
//! wall-clock timer ─┘                     ─[features]→ in order → tracker → callback
//!                                                                        ─→ zenoh (tokio)
//!                                                                        ─→ MCAP (thread)
//! heartbeat (tokio): every counter every stats.period_s → log, zenoh `stats`
//! ```
//!
//! A tokio runtime runs the I/O side: the zenoh session, source and sink, the slicer's
//! wall-clock timer, the heartbeat and the signals. The CPU-bound stages run on their own
//! threads joined by crossbeam channels. The frame queue is where overload shows: with
//! `overload = "drop-oldest"` the oldest waiting frame is dropped and counted; with
//! `"block"` the source waits, and a replay gives exactly
//! [`crate::stage::chain::replay`]'s results. One [`Shutdown`] stops everything: the
//! source ends, every stage drains, and the MCAP file is closed valid.

pub mod config;
mod topology;

pub use crate::runtime::Shutdown;
pub use config::{DaemonConfig, Overload};

use crate::sink::mcap::RecordError;
pub use crate::sink::stats::{DaemonStats, StageLatencies};
use crate::stage::chain::FrameResult;

/// Why the daemon could not run.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// A file source decoded no event at all.
    #[error("{}: no events decoded{}", path.display(), report.losses_note())]
    NoEvents {
        /// The file.
        path: std::path::PathBuf,
        /// What was skipped instead.
        report: crate::formats::DecodeReport,
    },
    /// A zenoh source heard no event packet before its idle timeout.
    #[error(
        "no event packet on `{key}` within {waited_s} s (source.idle_timeout_s): is the publisher running, and on the same zenoh network?"
    )]
    NoPackets {
        /// The key subscribed to.
        key: String,
        /// How long it waited, seconds.
        waited_s: f64,
    },
    /// A bad configuration.
    #[error("configuration: {0}")]
    Config(String),
    /// The async runtime could not start.
    #[error("starting the tokio runtime: {0}")]
    Runtime(#[from] std::io::Error),
    /// The source failed.
    #[error(transparent)]
    Read(#[from] crate::formats::ReadError),
    /// The model failed.
    #[error(transparent)]
    Model(#[from] crate::infer::ModelError),
    /// A sink failed.
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// Runs the daemon until the source ends or `shutdown` is triggered, handing every
/// tracked frame to `on_result`.
pub fn run(
    config: &DaemonConfig,
    shutdown: &Shutdown,
    on_result: impl FnMut(&FrameResult),
) -> Result<DaemonStats, DaemonError> {
    topology::run(config, shutdown, false, on_result)
}

/// [`run`] as a service: SIGINT and SIGTERM trigger the shutdown.
pub fn run_until_signal(
    config: &DaemonConfig,
    on_result: impl FnMut(&FrameResult),
) -> Result<DaemonStats, DaemonError> {
    topology::run(config, &Shutdown::new(), true, on_result)
}
