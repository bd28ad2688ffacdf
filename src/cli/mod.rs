//! Subcommands of the `eventpoint` tool, one module each.

mod chart;
mod convert;
mod demo;
mod encode;
mod eval;
mod info;
mod pair;
#[cfg(feature = "zenoh")]
mod publish;
mod replay;
#[cfg(feature = "zenoh")]
mod router;
mod run;
mod schema;
mod simulate;
#[cfg(feature = "zenoh")]
mod subscribe;
mod track;
#[cfg(feature = "train")]
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use eventpoint::SensorSize;
use eventpoint::formats::{Format, OutOfSensor, ReadOptions};

/// Learned interest points for event cameras.
#[derive(Parser)]
#[command(name = "eventpoint", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a scene, decode it again, build Tencode frames; print and save a summary.
    Demo(demo::Args),
    /// Describe an event file: format, sensor, count, span, rate, polarity, monotonicity.
    Info(info::Args),
    /// Turn the events of a time window into a picture (Tencode and other representations).
    Encode(encode::Args),
    /// Generate events of a textured plane seen by a moving camera, with ground truth.
    Simulate(simulate::Args),
    /// Convert an event file to another format.
    Convert(convert::Args),
    /// Keypoints of two time windows, their matches and the homography between them.
    Match(pair::Args),
    /// Evaluate models on a protocol with ground truth.
    Eval(eval::Args),
    /// Draw a chart again from saved numbers (a training run's loss curve).
    Chart(chart::Args),
    /// Run a file through the processing chain (slicer, model, tracker); record MCAP.
    Replay(replay::Args),
    /// Follow given points through an event file: each point's position in every frame,
    /// and when it is lost.
    Track(track::Args),
    /// The streaming daemon: source, ring buffer, slicer, inference, tracker, sinks.
    Run(run::Args),
    /// Write the JSON Schemas of the messages the daemon publishes and records.
    Schema(schema::Args),
    /// Print what is published under a zenoh key (feature `zenoh`).
    #[cfg(feature = "zenoh")]
    Subscribe(subscribe::Args),
    /// Send a file's events to a zenoh key (feature `zenoh`).
    #[cfg(feature = "zenoh")]
    Publish(publish::Args),
    /// A zenoh router for daemons and subscribers across hosts (feature `zenoh`).
    #[cfg(feature = "zenoh")]
    Router(router::Args),
    /// Train an EventPoint model from simulated events (feature `train`).
    #[cfg(feature = "train")]
    Train(train::Args),
}

/// Options every command that reads an event file takes.
#[derive(clap::Args, Clone, Debug)]
struct InputArgs {
    /// Format of the input, instead of detecting it.
    #[arg(long, value_enum)]
    format: Option<Format>,
    /// Sensor size WIDTHxHEIGHT, where the file has none or to override it.
    #[arg(long)]
    sensor: Option<SensorSize>,
    /// What to do with events outside the sensor.
    #[arg(long, value_enum, default_value_t = OutOfSensor::Error)]
    out_of_sensor: OutOfSensor,
    /// The event topic of a ROS 2 log or bag with several cameras (default: the first).
    #[arg(long)]
    topic: Option<String>,
}

impl InputArgs {
    fn options(&self) -> ReadOptions {
        ReadOptions {
            format: self.format,
            sensor: self.sensor,
            out_of_sensor: self.out_of_sensor,
            topic: self.topic.clone(),
            ..ReadOptions::default()
        }
    }
}

/// A byte-progress bar on stderr for reading `path` (hidden when stderr is no terminal).
fn file_progress(path: &std::path::Path) -> indicatif::ProgressBar {
    let len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    // Cleared however it ends, so that an error is printed on a line of its own.
    let bar = indicatif::ProgressBar::new(len).with_finish(indicatif::ProgressFinish::AndClear);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {bytes}/{total_bytes} {wide_bar} {eta}")
            .expect("valid template"),
    );
    bar
}

/// What is logged unless `RUST_LOG` says otherwise: warnings, and the daemon's
/// components and the commands at info (the stats heartbeat, sources starting and ending).
const DEFAULT_LOG: &str = "warn,eventpoint::cli=info,eventpoint::daemon=info,eventpoint::source=info,eventpoint::stage=info,eventpoint::sink=info,eventpoint::runtime::zenoh_session=info";

/// Parses and runs the command line.
pub fn run() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| DEFAULT_LOG.into()))
        .with_writer(std::io::stderr)
        // Colours for a terminal only: a service's journal or log file gets plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    // A forced SIMD level this CPU cannot run (or a misspelt one) stops every command
    // before it starts, rather than running silently on other kernels.
    if let Err(e) = eventpoint::runtime::simd::selection() {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let result = match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Info(a) => info::run(a),
        Command::Encode(a) => encode::run(a),
        Command::Simulate(a) => simulate::run(a),
        Command::Convert(a) => convert::run(a),
        Command::Match(a) => pair::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Chart(a) => chart::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Track(a) => track::run(a),
        Command::Run(a) => run::run(a),
        Command::Schema(a) => schema::run(a),
        #[cfg(feature = "zenoh")]
        Command::Subscribe(a) => subscribe::run(a),
        #[cfg(feature = "zenoh")]
        Command::Publish(a) => publish::run(a),
        #[cfg(feature = "zenoh")]
        Command::Router(a) => router::run(a),
        #[cfg(feature = "train")]
        Command::Train(a) => train::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_message(&e));
            ExitCode::FAILURE
        }
    }
}

/// `error` and its causes, joined by ": " as `{:#}` does, leaving out a cause whose text
/// the message already holds: our errors name their source in their own message (so that
/// a log line of one is complete), while context added by `anyhow` does not.
fn error_message(error: &anyhow::Error) -> String {
    let mut message = error.to_string();
    for cause in error.chain().skip(1) {
        let text = cause.to_string();
        if !message.contains(&text) {
            message = format!("{message}: {text}");
        }
    }
    message
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_messages_name_each_cause_once() {
        let io = || std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let read = eventpoint::formats::ReadError::Io { path: "a.raw".into(), source: io() };
        assert_eq!(error_message(&anyhow::Error::new(read)), "a.raw: no such file");
        let added = anyhow::Error::new(io()).context("creating out");
        assert_eq!(error_message(&added), "creating out: no such file");
    }
}
