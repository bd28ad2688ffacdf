//! `eventpoint demo`: the main job on an embedded default scene, end to end.
//!
//! Simulates a "synthetic shapes" scene, writes it as EVT3, decodes it again into the
//! daemon's ring buffer, builds Tencode frames and a triplet from window queries, runs
//! the processing chain (slicer, the shipped model, tracker, MCAP recorder) over the
//! recording, scores each frame-to-frame homography against the simulator's ground
//! truth, and prints and saves a summary.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, ensure};
use eventpoint::encode::triplet::TripletSpec;
use eventpoint::encode::{Window, tencode};
use eventpoint::eval::metrics::{SUCCESS_CORNER_ERROR_PX, corner_error};
use eventpoint::features::pair::PairParams;
use eventpoint::formats::{EventReader, Format, ReadOptions, open_writer};
use eventpoint::geometry::Homography;
use eventpoint::infer::{Model, SessionOptions};
use eventpoint::sim::{Procedural, Scene, SceneConfig};
use eventpoint::sink::mcap::McapRecorder;
use eventpoint::stage::chain::{ReplayConfig, replay};
use eventpoint::stage::ring::EventRing;
use eventpoint::stage::track::TrackerParams;
use eventpoint::{EventBatch, SensorSize};
use serde::Serialize;

/// Arguments of `eventpoint demo`.
#[derive(clap::Args)]
pub struct Args {
    /// Folder for the outputs.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Seed of the scene.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulated duration, milliseconds.
    #[arg(long, default_value_t = 500)]
    duration_ms: i64,
    /// Model to run (default: the shipped `models/eventpoint.onnx`, built into the binary).
    #[arg(long)]
    model: Option<PathBuf>,
}

/// How the processing chain did on the recording.
#[derive(Serialize)]
struct PipelineSummary {
    model: String,
    frames: usize,
    mean_keypoints: f64,
    mean_inliers: f64,
    homographies: usize,
    median_corner_error_px: Option<f64>,
    success_rate: f64,
    wall_s: f64,
    results: PathBuf,
    recording: PathBuf,
}

/// One Tencode frame of the demo.
#[derive(Serialize)]
struct FrameSummary {
    t0_us: i64,
    window_us: i64,
    events: usize,
    pixels_lit: usize,
    corners_visible: usize,
    png: PathBuf,
}

/// What the demo prints and saves as `summary.json`.
#[derive(Serialize)]
struct Summary {
    sensor: SensorSize,
    duration_ms: i64,
    events: u64,
    noise_events: u64,
    simulate_s: f64,
    decode_s: f64,
    decode_mev_s: f64,
    recording: PathBuf,
    ground_truth: PathBuf,
    frames: Vec<FrameSummary>,
    triplet_pngs: Vec<PathBuf>,
    pipeline: PipelineSummary,
}

pub fn run(args: Args) -> Result<()> {
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let sensor = SensorSize::new(320, 240);
    let duration_us = args.duration_ms.max(100) * 1000;
    let scene = Scene::new(SceneConfig::procedural(sensor, Procedural::Shapes, args.seed))?;

    // 1. Simulate straight into an EVT3 file, with ground truth beside it.
    let recording = args.out.join("shapes.raw");
    let started = Instant::now();
    let mut writer = open_writer(&recording, Format::Evt3, Some(sensor))?;
    let mut written = 0u64;
    let stats = scene.simulate_into(duration_us, 10_000, |b, _| {
        written += b.len() as u64;
        writer.write_batch(b)
    })?;
    writer.finish()?;
    let simulate_s = started.elapsed().as_secs_f64();
    let ground_truth = args.out.join("shapes.gt.json");
    std::fs::write(&ground_truth, serde_json::to_vec(&scene.ground_truth(duration_us, 1000))?)?;
    scene.texture.save_png(&args.out.join("texture.png"))?;

    // 2. Decode it again into the ring buffer, as the daemon's ingest does.
    let started = Instant::now();
    let mut reader = EventReader::open(&recording, &ReadOptions::default())?;
    let ring = EventRing::new(4 << 20);
    let mut batch = EventBatch::default();
    while reader.next_batch(&mut batch)? {
        ring.append(&batch);
    }
    let decode_s = started.elapsed().as_secs_f64();
    let events = ring.stats().appended;
    ensure!(events == written, "decoded {events} events of the {written} written");

    // 3. Tencode frames of 10 ms windows from ring-buffer queries, and one triplet.
    let mut frames = Vec::new();
    let mut window_events = EventBatch::default();
    for k in 1..5 {
        let window = Window::starting_at(k * duration_us / 5, 10_000);
        ring.read_window(window.t0_us, window.t1_us, &mut window_events);
        let frame = tencode::rgb(&window_events, 0..window_events.len(), window, sensor);
        let png = args.out.join(format!("tencode_{:03}ms.png", window.t0_us / 1000));
        frame.save_png(&png)?;
        frames.push(FrameSummary {
            t0_us: window.t0_us,
            window_us: window.len_us(),
            events: window_events.len(),
            pixels_lit: frame.data.chunks_exact(3).filter(|p| p != &[0, 0, 0]).count(),
            corners_visible: scene.corners_at(window.t1_us).len(),
            png,
        });
    }
    let spec = TripletSpec::default();
    let t_base = duration_us / 2;
    ring.read_window(t_base - spec.high_us, t_base + spec.high_us, &mut window_events);
    let triplet = eventpoint::encode::triplet::encode(
        &window_events,
        t_base,
        &spec,
        eventpoint::encode::NetworkInput::TencodeGray,
        sensor,
    );
    let mut triplet_pngs = Vec::new();
    for (f, tag) in triplet.iter().zip(["h", "m", "l"]) {
        let p = args.out.join(format!("triplet_{tag}.png"));
        f.save_png(&p)?;
        triplet_pngs.push(p);
    }

    // 4. The processing chain over the recording, scored against the ground truth.
    let pipeline = run_pipeline(&args, &scene, &recording)?;

    let summary = Summary {
        sensor,
        duration_ms: duration_us / 1000,
        events,
        noise_events: stats.noise_events,
        simulate_s,
        decode_s,
        decode_mev_s: events as f64 / decode_s.max(1e-9) * 1e-6,
        recording,
        ground_truth,
        frames,
        triplet_pngs,
        pipeline,
    };
    print_summary(&summary);
    let path = args.out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)?)?;
    println!("saved {}", path.display());
    Ok(())
}

fn print_summary(s: &Summary) {
    println!("EventPoint demo: synthetic shapes, {} sensor, {} ms", s.sensor, s.duration_ms);
    println!(
        "simulated {} events ({} noise) in {:.2} s -> {}",
        s.events,
        s.noise_events,
        s.simulate_s,
        s.recording.display()
    );
    println!("decoded EVT3 into the ring buffer in {:.3} s ({:.1} Mev/s)", s.decode_s, s.decode_mev_s);
    println!("{:>8} {:>8} {:>8} {:>8} {:>8}  png", "t0 ms", "len ms", "events", "lit px", "corners");
    for f in &s.frames {
        println!(
            "{:>8} {:>8} {:>8} {:>8} {:>8}  {}",
            f.t0_us / 1000,
            f.window_us / 1000,
            f.events,
            f.pixels_lit,
            f.corners_visible,
            f.png.display()
        );
    }
    for p in &s.triplet_pngs {
        println!("triplet frame {}", p.display());
    }
    let p = &s.pipeline;
    println!(
        "pipeline ({}): {} frames, {:.0} keypoints and {:.0} inliers per frame, {} homographies, median corner error {}, success {:.0} % in {:.2} s",
        p.model,
        p.frames,
        p.mean_keypoints,
        p.mean_inliers,
        p.homographies,
        p.median_corner_error_px.map_or("-".into(), |e| format!("{e:.2} px")),
        p.success_rate * 100.0,
        p.wall_s
    );
    println!("frame results {}, recording {}", p.results.display(), p.recording.display());
}

/// Replays `recording` through slicer, model and tracker (as `eventpoint replay`),
/// records MCAP and scores each frame-to-previous homography against the scene's truth.
fn run_pipeline(args: &Args, scene: &Scene, recording: &std::path::Path) -> Result<PipelineSummary> {
    let options = SessionOptions::default();
    let (model, name) = Model::load_or_shipped(args.model.as_deref(), options)?;
    let config = ReplayConfig {
        tracker: TrackerParams { pair: PairParams::for_model(model.info()), ..TrackerParams::default() },
        ..ReplayConfig::default()
    };
    let mcap = args.out.join("pipeline.mcap");
    let mut recorder = McapRecorder::create(&mcap, "demo")?;
    let sensor = scene.config.sensor;
    let started = Instant::now();
    let mut results = Vec::new();
    let mut previous_end = None::<i64>;
    let mut errors = Vec::new();
    replay(recording, &ReadOptions::default(), model, &config, |result, events| {
        let frame = tencode::rgb(events, 0..events.len(), result.window, sensor);
        recorder.record(&frame, &result).map_err(|e| e.to_string())?;
        if let Some(t_prev) = previous_end {
            let truth = scene.sensor_homography(t_prev, result.window.t1_us);
            let error = match (result.homography_to_previous, truth) {
                (Some(h), Some(truth)) => {
                    corner_error(&Homography(h), &truth, sensor.width as f64, sensor.height as f64)
                }
                _ => None,
            };
            errors.push(error);
        }
        previous_end = Some(result.window.t1_us);
        results.push(result);
        Ok(())
    })?;
    recorder.finish()?;
    let wall_s = started.elapsed().as_secs_f64();
    let path = args.out.join("pipeline.json");
    std::fs::write(&path, serde_json::to_string_pretty(&results)?)?;
    let n = results.len().max(1) as f64;
    let mut found: Vec<f64> = errors.iter().flatten().copied().collect();
    found.sort_by(f64::total_cmp);
    let successes = found.iter().filter(|&&e| e < SUCCESS_CORNER_ERROR_PX).count();
    Ok(PipelineSummary {
        model: name,
        frames: results.len(),
        mean_keypoints: results.iter().map(|r| r.keypoints.len()).sum::<usize>() as f64 / n,
        mean_inliers: results.iter().map(|r| r.inliers_to_previous).sum::<usize>() as f64 / n,
        homographies: found.len(),
        median_corner_error_px: (!found.is_empty()).then(|| found[found.len() / 2]),
        success_rate: successes as f64 / errors.len().max(1) as f64,
        wall_s,
        results: path,
        recording: mcap,
    })
}
