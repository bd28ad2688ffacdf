//! `eventpoint match`: features of two time windows of a file, their matches and the
//! homography between them. A public contract: scripts read its `--json` output.
//!
//! The pair goes through the daemon's tracker: windows further apart than `--max-step-ms`
//! are joined by steps between them, as the daemon's slicer cuts a long period, so the
//! second window is matched where the motion through the steps carried the first.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use eventpoint::SensorSize;
use eventpoint::draw::pairs;
use eventpoint::encode::binning::Binning;
use eventpoint::encode::{Window, tencode};
use eventpoint::events::stats::StreamStats;
use eventpoint::features::pair::{PairParams, extract_binned};
use eventpoint::features::{DetectorParams, Interpolation, MatchParams, RefineParams};
use eventpoint::formats::read_windows;
use eventpoint::infer::{Model, SessionOptions};
use eventpoint::stage::slicer::{DEFAULT_MAX_STEP_US, step_windows};
use eventpoint::stage::track::{TrackerParams, pair_through_steps};
use serde::Serialize;

use super::InputArgs;

/// Arguments of `eventpoint match`.
#[derive(clap::Args)]
pub struct Args {
    /// The event file.
    events: PathBuf,
    /// Start of the first window, seconds in the file's own clock.
    #[arg(long)]
    t1: f64,
    /// Start of the second window, seconds.
    #[arg(long)]
    t2: f64,
    /// Window length, seconds: frames are made from the events in [T, T + DT).
    #[arg(long)]
    window: f64,
    /// The ONNX model (default: the shipped `models/eventpoint.onnx`, built into the binary).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Print one JSON object (the documented contract) instead of text.
    #[arg(long)]
    json: bool,
    /// Draw both frames with keypoints and inlier matches into this PNG.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Detector threshold τ (default: the model's `eventpoint.detection_threshold`, else
    /// the paper's 0.015).
    #[arg(long)]
    threshold: Option<f32>,
    /// Non-maximum suppression radius, pixels.
    #[arg(long, default_value_t = DetectorParams::default().nms_radius)]
    nms_radius: usize,
    /// Keep at most this many keypoints per frame.
    #[arg(long)]
    top_k: Option<usize>,
    /// Descriptor interpolation.
    #[arg(long, value_enum, default_value_t = Interpolation::Bicubic)]
    interpolation: Interpolation,
    /// Lowe ratio test threshold.
    #[arg(long)]
    ratio: Option<f32>,
    /// Minimum descriptor similarity of a match.
    #[arg(long)]
    min_similarity: Option<f32>,
    /// Leave the matches where the detector put them (no patch refinement before the
    /// homography; see `features::refine`).
    #[arg(long)]
    no_refine: bool,
    /// The largest frame the model runs on, megapixels: larger sensors' events are binned
    /// by a power of two until it fits, as the daemon's `[inference] max_input_megapixels`
    /// (0: never binned).
    #[arg(long, default_value_t = eventpoint::stage::infer::DEFAULT_MAX_INPUT_MEGAPIXELS)]
    max_input_megapixels: f64,
    /// RANSAC inlier threshold, pixels.
    #[arg(long, default_value_t = 3.0)]
    ransac_px: f64,
    /// Longest time between the frames the tracker follows, milliseconds: windows further
    /// apart are joined by evenly spaced steps (the daemon's `slicer.max_step_ms`).
    #[arg(long, default_value_t = DEFAULT_MAX_STEP_US as f64 / 1e3)]
    max_step_ms: f64,
    /// ONNX Runtime intra-op threads (0: every core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    #[command(flatten)]
    input: InputArgs,
}

/// Milliseconds per stage.
#[derive(Serialize, Default)]
struct Timing {
    read: f64,
    encode: f64,
    infer: f64,
    postprocess: f64,
    #[serde(rename = "match")]
    matching: f64,
    refine: f64,
    homography: f64,
    total: f64,
}

/// The `--json` object.
#[derive(Serialize)]
struct Output {
    keypoints1: Vec<[f32; 3]>,
    keypoints2: Vec<[f32; 3]>,
    matches: Vec<[f32; 5]>,
    homography: Option<[[f64; 3]; 3]>,
    inliers: usize,
    /// Why `homography` is null.
    homography_reason: Option<String>,
    /// Events in each window.
    events: [usize; 2],
    /// Windows between the two that the tracker followed the motion through.
    steps: usize,
    /// Conditions worth knowing (empty windows).
    warnings: Vec<String>,
    timing_ms: Timing,
}

fn us(seconds: f64) -> i64 {
    (seconds * 1e6).round() as i64
}

pub fn run(args: Args) -> Result<()> {
    let started = Instant::now();
    if !(args.window > 0.0) {
        bail!("--window must be positive (seconds)");
    }
    if !(args.max_step_ms > 0.0) {
        bail!("--max-step-ms must be positive (milliseconds)");
    }
    let dt = us(args.window);
    let windows = [Window::starting_at(us(args.t1), dt), Window::starting_at(us(args.t2), dt)];
    let steps = step_windows(windows[0], windows[1], us(args.max_step_ms * 1e-3));
    let (mut model, _) = Model::load_or_shipped(
        args.model.as_deref(),
        SessionOptions { intra_threads: args.threads, ..SessionOptions::default() },
    )?;
    let mut timing = Timing::default();
    let t = Instant::now();
    let asked: Vec<(i64, i64)> = windows.iter().chain(&steps).map(|w| (w.t0_us, w.t1_us)).collect();
    let read = read_windows(&args.events, &args.input.options(), &asked)?;
    timing.read = t.elapsed().as_secs_f64() * 1e3;
    let (first, last) = (read.t_first_us.unwrap_or(0), read.t_last_us.unwrap_or(0));
    for (w, name) in windows.iter().zip(["--t1", "--t2"]) {
        let after_end = read.reached_end && w.t0_us > last;
        if read.t_first_us.is_none() || w.t1_us <= first || after_end {
            bail!(
                "{}: {name} window [{:.6}, {:.6}) s lies outside the file's events ({:.6} .. {:.6} s)",
                args.events.display(),
                w.t0_us as f64 * 1e-6,
                w.t1_us as f64 * 1e-6,
                first as f64 * 1e-6,
                last as f64 * 1e-6
            );
        }
    }
    let sensor = match read.sensor.or(args.input.sensor) {
        Some(s) => s,
        None => {
            let mut stats = StreamStats::default();
            read.windows.iter().for_each(|b| stats.add(b));
            let (x, y) = stats.x_range.zip(stats.y_range).context("no sensor size and no events; give --sensor")?;
            SensorSize::new(x.1 + 1, y.1 + 1)
        }
    };
    let mut warnings = Vec::new();
    let t = Instant::now();
    let frames: Vec<_> = windows
        .iter()
        .zip(&read.windows)
        .enumerate()
        .map(|(k, (w, ev))| {
            if ev.is_empty() {
                warnings.push(format!("window {} has no events; its frame is empty", k + 1));
            }
            tencode::rgb(ev, 0..ev.len(), *w, sensor)
        })
        .collect();
    // The model's own input (Tencode gray, the luma of the pictures' RGB, unless its
    // metadata names another).
    let input = model.info().input;
    let grays: Vec<_> = windows
        .iter()
        .chain(&steps)
        .zip(&read.windows)
        .map(|(w, ev)| input.encode(ev, 0..ev.len(), *w, sensor))
        .collect();
    // What the model sees: the same windows binned for a large sensor (the daemon's rule).
    let binning = Binning::for_sensor(sensor, args.max_input_megapixels);
    let model_inputs: Vec<_> = match binning == Binning::NONE {
        true => Vec::new(),
        false => windows
            .iter()
            .chain(&steps)
            .zip(&read.windows)
            .map(|(w, ev)| {
                let mut binned = eventpoint::EventBatch::default();
                binning.bin_events(ev, 0..ev.len(), &mut binned);
                input.encode(&binned, 0..binned.len(), *w, binning.input_size(sensor))
            })
            .collect(),
    };
    timing.encode = t.elapsed().as_secs_f64() * 1e3;
    let params = PairParams {
        detector: DetectorParams {
            threshold: args
                .threshold
                .or(model.info().detection_threshold)
                .unwrap_or(DetectorParams::default().threshold),
            nms_radius: args.nms_radius,
            top_k: args.top_k,
            ..DetectorParams::default()
        },
        interpolation: args.interpolation,
        matching: MatchParams { ratio: args.ratio, min_similarity: args.min_similarity },
        refine: (!args.no_refine).then(RefineParams::default),
        ransac: eventpoint::geometry::RansacParams { threshold_px: args.ransac_px, ..Default::default() },
    };
    let mut features = Vec::new();
    for (k, g) in grays.iter().enumerate() {
        let model_input = model_inputs.get(k).unwrap_or(g);
        let (f, tm) = extract_binned(&mut model, model_input, g, binning, &params)?;
        timing.infer += tm.infer_ms;
        timing.postprocess += tm.postprocess_ms;
        features.push(f);
    }
    let (a, b) = (features[0].clone(), features[1].clone());
    let mut features = features.into_iter();
    let (first, second) = (features.next().expect("two frames"), features.next().expect("two frames"));
    let steps_followed = steps.iter().map(|w| w.t1_us).zip(features).collect();
    let params = TrackerParams { pair: params, ..TrackerParams::default() };
    let pair = pair_through_steps(params, (windows[0].t1_us, first), steps_followed, (windows[1].t1_us, second));
    timing.matching = pair.match_ms;
    timing.refine = pair.refine_ms;
    timing.homography = pair.homography_ms;
    let (a, b) = (&a, &b);
    if let Some(path) = &args.png {
        let pic = pairs::pair_picture(&frames[0], &frames[1], a, b, &pair);
        pic.save_png(path).with_context(|| format!("writing {}", path.display()))?;
    }
    timing.total = started.elapsed().as_secs_f64() * 1e3;
    let output = Output {
        keypoints1: a.keypoints.iter().map(|k| [k.x, k.y, k.score]).collect(),
        keypoints2: b.keypoints.iter().map(|k| [k.x, k.y, k.score]).collect(),
        matches: pair
            .matches
            .iter()
            .zip(&pair.points_b)
            .map(|(m, q)| [a.keypoints[m.i].x, a.keypoints[m.i].y, q[0] as f32, q[1] as f32, m.similarity])
            .collect(),
        homography: pair.homography.as_ref().ok().map(|h| h.homography.0),
        inliers: pair.homography.as_ref().map_or(0, |h| h.inlier_count),
        homography_reason: pair.homography.as_ref().err().map(|e| e.to_string()),
        events: [read.windows[0].len(), read.windows[1].len()],
        steps: steps.len(),
        warnings,
        timing_ms: timing,
    };
    if args.json {
        println!("{}", serde_json::to_string(&output)?);
    } else {
        println!("frame 1: {} events, {} keypoints", output.events[0], output.keypoints1.len());
        println!("frame 2: {} events, {} keypoints", output.events[1], output.keypoints2.len());
        println!("matches: {}, inliers: {}", output.matches.len(), output.inliers);
        match (&output.homography, &output.homography_reason) {
            (Some(h), _) => println!("homography (frame 1 -> frame 2): {h:?}"),
            (None, Some(r)) => println!("no homography: {r}"),
            _ => {}
        }
        output.warnings.iter().for_each(|w| println!("warning: {w}"));
        println!("time: {:.1} ms", output.timing_ms.total);
    }
    Ok(())
}
