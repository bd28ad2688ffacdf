//! `eventpoint replay`: an event file (any format, MCAP event logs included) through the
//! daemon's processing chain as fast as it reads, printing frame results and optionally
//! recording them to MCAP for Foxglove.

use std::path::PathBuf;

use anyhow::{Context, Result};
use eventpoint::encode::tencode;
use eventpoint::formats::EventReader;
use eventpoint::infer::{Model, SessionOptions};
use eventpoint::sink::mcap::McapRecorder;
use eventpoint::stage::chain::{ReplayConfig, replay};
use eventpoint::stage::slicer::SlicerConfig;

use super::InputArgs;

/// Arguments of `eventpoint replay`.
#[derive(clap::Args)]
pub struct Args {
    /// The event file.
    events: PathBuf,
    /// The ONNX model (default: the shipped one, built into the binary).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Record frames, keypoints and features to this MCAP file.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Camera name in topics and messages.
    #[arg(long, default_value = "cam0")]
    camera: String,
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
    /// Print one JSON object per frame instead of a line of text.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    input: InputArgs,
}

pub fn run(args: Args) -> Result<()> {
    for (name, v) in
        [("--period-ms", args.period_ms), ("--window-ms", args.window_ms), ("--max-step-ms", args.max_step_ms)]
    {
        if !(v.is_finite() && v > 0.0) {
            anyhow::bail!("{name} {v} must be positive");
        }
    }
    let options = args.input.options();
    let sensor =
        EventReader::open(&args.events, &options)?.sensor().context("the file gives no sensor size; give --sensor")?;
    let options = eventpoint::formats::ReadOptions { sensor: Some(sensor), ..options };
    let (model, _) = Model::load_or_shipped(args.model.as_deref(), SessionOptions::default())?;
    let config = ReplayConfig {
        slicer: SlicerConfig {
            period_us: (args.period_ms * 1e3).round() as i64,
            window_us: (args.window_ms * 1e3).round() as i64,
            max_window_us: (args.max_window_ms.max(args.window_ms) * 1e3).round() as i64,
            stretch_edge_events: (args.stretch_edge_density * sensor.width as f64 * sensor.height as f64).round()
                as usize,
            min_events: args.min_events,
            min_edge_events: args.min_edge_events,
            max_step_us: (args.max_step_ms * 1e3).round() as i64,
        },
        tracker: eventpoint::stage::track::TrackerParams {
            pair: eventpoint::features::pair::PairParams::for_model(model.info()),
            ..Default::default()
        },
        ..ReplayConfig::default()
    };
    let mut recorder = args.record.as_ref().map(|p| McapRecorder::create(p, &args.camera)).transpose()?;
    let stats = replay(&args.events, &options, model, &config, |result, events| {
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
    for loss in stats.decode.losses() {
        eprintln!("warning: {}: {loss}", args.events.display());
    }
    for note in stats.slicer.notes(&config.slicer).into_iter().chain(stats.filter.notes()) {
        let level = if note.starts_with(eventpoint::stage::slicer::NO_FRAME) { "warning" } else { "note" };
        eprintln!("{level}: {}: {note}", args.events.display());
    }
    eprintln!("{}", serde_json::to_string(&stats)?);
    Ok(())
}
