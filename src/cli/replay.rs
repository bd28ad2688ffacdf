//! `eventpoint replay`: an event file (any format, MCAP event logs included) through the
//! daemon's processing chain as fast as it reads, printing frame results and optionally
//! recording them to MCAP for Foxglove.

use std::path::PathBuf;

use anyhow::{Context, Result};
use eventpoint::encode::tencode;
use eventpoint::events::SensorSize;
use eventpoint::formats::{EventReader, ReadOptions};
use eventpoint::infer::{Model, SessionOptions};
use eventpoint::sink::mcap::McapRecorder;
use eventpoint::stage::chain::{ReplayConfig, ReplayStats, replay};
use eventpoint::stage::slicer::SlicerConfig;

use super::InputArgs;

/// Arguments of `eventpoint replay`.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    chain: ChainArgs,
    /// Record frames, keypoints and features to this MCAP file.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Camera name in topics and messages.
    #[arg(long, default_value = "cam0")]
    camera: String,
    /// Print one JSON object per frame instead of a line of text.
    #[arg(long)]
    json: bool,
}

/// An event file and the processing chain's settings, as `replay` and `track` take them.
#[derive(clap::Args)]
pub struct ChainArgs {
    /// The event file.
    pub events: PathBuf,
    /// The ONNX model (default: the shipped one, built into the binary).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Time between frames, milliseconds (event clock).
    #[arg(long, default_value_t = 50.0)]
    period_ms: f64,
    /// Window length Δt, milliseconds.
    #[arg(long, default_value_t = 10.0)]
    window_ms: f64,
    /// Longest a window is stretched to when it shows too little structure,
    /// milliseconds (the window length: a fixed window).
    #[arg(long, default_value_t = eventpoint::stage::slicer::DEFAULT_MAX_WINDOW_US as f64 / 1e3)]
    max_window_ms: f64,
    /// Edge events per sensor pixel below which a window is stretched.
    #[arg(long, default_value_t = eventpoint::stage::slicer::DEFAULT_STRETCH_EDGE_DENSITY)]
    stretch_edge_density: f64,
    /// Windows with fewer events are skipped (and counted).
    #[arg(long, default_value_t = 100)]
    min_events: usize,
    /// Windows with fewer events beside another event (isolated noise left out) are
    /// skipped (and counted); 0: no such check.
    #[arg(long, default_value_t = eventpoint::stage::slicer::DEFAULT_MIN_EDGE_EVENTS)]
    min_edge_events: usize,
    /// Longest time between the frames the tracker sees, milliseconds: a longer period is
    /// cut into steps it follows the motion through without printing them.
    #[arg(long, default_value_t = eventpoint::stage::slicer::DEFAULT_MAX_STEP_US as f64 / 1e3)]
    max_step_ms: f64,
    #[command(flatten)]
    input: InputArgs,
}

/// What a replay of [`ChainArgs`] runs with.
pub struct Chain {
    /// How the file is read (its sensor size known).
    pub options: ReadOptions,
    /// The sensor.
    pub sensor: SensorSize,
    /// The model.
    pub model: Model,
    /// The chain's settings.
    pub config: ReplayConfig,
}

impl ChainArgs {
    /// Checks the settings, opens the file for its sensor and loads the model.
    pub fn chain(&self) -> Result<Chain> {
        for (name, v) in
            [("--period-ms", self.period_ms), ("--window-ms", self.window_ms), ("--max-step-ms", self.max_step_ms)]
        {
            if !(v.is_finite() && v > 0.0) {
                anyhow::bail!("{name} {v} must be positive");
            }
        }
        let options = self.input.options();
        let sensor = EventReader::open(&self.events, &options)?
            .sensor()
            .context("the file gives no sensor size; give --sensor")?;
        let options = ReadOptions { sensor: Some(sensor), ..options };
        let (model, _) = Model::load_or_shipped(self.model.as_deref(), SessionOptions::default())?;
        let config = ReplayConfig {
            slicer: SlicerConfig {
                period_us: (self.period_ms * 1e3).round() as i64,
                window_us: (self.window_ms * 1e3).round() as i64,
                max_window_us: (self.max_window_ms.max(self.window_ms) * 1e3).round() as i64,
                stretch_edge_events: (self.stretch_edge_density * sensor.width as f64 * sensor.height as f64).round()
                    as usize,
                min_events: self.min_events,
                min_edge_events: self.min_edge_events,
                max_step_us: (self.max_step_ms * 1e3).round() as i64,
            },
            tracker: eventpoint::stage::track::TrackerParams {
                pair: eventpoint::features::pair::PairParams::for_model(model.info()),
                ..Default::default()
            },
            ..ReplayConfig::default()
        };
        Ok(Chain { options, sensor, model, config })
    }

    /// Prints what the replay lost and noted on stderr, then its statistics.
    pub fn report(&self, config: &ReplayConfig, stats: &ReplayStats) -> Result<()> {
        for loss in stats.decode.losses() {
            eprintln!("warning: {}: {loss}", self.events.display());
        }
        for note in stats.slicer.notes(&config.slicer).into_iter().chain(stats.filter.notes()) {
            let level = if note.starts_with(eventpoint::stage::slicer::NO_FRAME) { "warning" } else { "note" };
            eprintln!("{level}: {}: {note}", self.events.display());
        }
        eprintln!("{}", serde_json::to_string(stats)?);
        Ok(())
    }
}

pub fn run(args: Args) -> Result<()> {
    let Chain { options, sensor, model, config } = args.chain.chain()?;
    let mut recorder = args.record.as_ref().map(|p| McapRecorder::create(p, &args.camera)).transpose()?;
    let stats = replay(&args.chain.events, &options, model, &config, |result, events| {
        if let Some(r) = recorder.as_mut() {
            let frame = tencode::rgb(events, 0..events.len(), result.window, sensor);
            r.record(&frame, &result).map_err(|e| e.to_string())?;
        }
        if args.json {
            println!("{}", serde_json::to_string(&result).map_err(|e| e.to_string())?);
        } else {
            println!(
                "t {:.6} s: {} events, {} keypoints, {} inliers to the previous frame",
                result.window.t1_us as f64 * 1e-6,
                result.events,
                result.keypoints.len(),
                result.inliers_to_previous
            );
        }
        Ok(())
    })?;
    if let Some(r) = recorder {
        r.finish()?;
    }
    args.chain.report(&config, &stats)
}
