//! The daemon under sustained load (issue 5's targets): a simulated 640×480 recording
//! replayed faster and faster (looped), frames at 20 per second of wall time (the live
//! slicer), the shipped model, drop-oldest overload. For each speed it reports the events
//! ingested per second, frames per second, frames dropped, latency from window end to
//! tracked result (p50/p99) and peak resident memory. The baseline in the same run is
//! the same source with the model's work removed (`max` speed, no inference): the rate
//! the ingest path alone sustains.
//!
//! `cargo bench --bench daemon` (about 2 minutes); `EVENTPOINT_BENCH_SECONDS=600` makes
//! each run 10 minutes, the memory-stability check (`EVENTPOINT_BENCH_SPEED=12` runs
//! only that speed).

use std::time::{Duration, Instant};

#[allow(dead_code)] // only the memory figures of the benchmarks' shared helpers
mod common;

use common::status_mib;

use eventpoint::SensorSize;
use eventpoint::daemon::config::{SlicerClock, Speed};
use eventpoint::daemon::{self, DaemonConfig, Overload};
use eventpoint::formats::{EventReader, Format, ReadOptions, write_file};
use eventpoint::infer::{Model, SessionOptions};
use eventpoint::sim::{MotionConfig, Procedural, Scene, SceneConfig};
use eventpoint::stage::ring::EventRing;

/// Peak resident set size of this process, MiB.
fn peak_rss_mib() -> f64 {
    status_mib("VmHWM")
}

fn main() {
    let seconds: f64 = std::env::var("EVENTPOINT_BENCH_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(15.0);
    let dir = tempfile::tempdir().unwrap();
    let sensor = SensorSize::new(640, 480);
    let mut scene = SceneConfig::procedural(sensor, Procedural::Polygons, 3);
    scene.motion = MotionConfig { speed_px_s: 400.0, ..MotionConfig::default() };
    let (events, _) = Scene::new(scene).unwrap().simulate(1_000_000);
    let file = dir.path().join("dense.raw");
    write_file(&file, Format::Evt3, Some(sensor), &events).unwrap();
    let rate_mev_s = events.len() as f64 / 1e6;
    println!(
        "recording: 640x480 polygons, 1 s, {:.2} M events ({rate_mev_s:.2} Mev/s at real time), looped",
        rate_mev_s
    );

    // Baseline: the ingest path alone (decode + ring buffer), as fast as it goes.
    let ring = EventRing::new(4 << 20);
    let started = Instant::now();
    let mut n = 0u64;
    let mut batch = eventpoint::EventBatch::default();
    while started.elapsed().as_secs_f64() < 3.0 {
        let mut reader = EventReader::open(&file, &ReadOptions::default()).unwrap();
        while reader.next_batch(&mut batch).unwrap() {
            ring.append(&batch);
            n += batch.len() as u64;
        }
    }
    let baseline = n as f64 / started.elapsed().as_secs_f64() / 1e6;
    println!("baseline, ingest alone (decode + ring): {baseline:.1} Mev/s\n");

    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/eventpoint.onnx");
    // The latency goal's yardstick: the model's own frame time, back to back, with the
    // same session options as the row (all cores, or one thread): [p50, p99] ms. Its p99
    // shows the host's own spread, which no pipeline can go under.
    let gray = eventpoint::encode::GrayFrame::zeros(sensor);
    let frame_ms = |intra_threads: usize| -> [f64; 2] {
        let mut m = Model::load(&model, SessionOptions { intra_threads, spinning: false }).unwrap();
        m.run(&gray).unwrap();
        let mut times: Vec<f64> = (0..100)
            .map(|_| {
                let t = Instant::now();
                m.run(&gray).unwrap();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        times.sort_by(f64::total_cmp);
        [times[times.len() / 2], times[times.len() * 99 / 100]]
    };
    let frame_ms = [frame_ms(0), frame_ms(1)];
    // The same model at the daemon's cadence, one frame every 50 ms: between frames its
    // threads sleep and its caches cool, as in the daemon; with and without spinning.
    for spinning in [false, true] {
        let mut m = Model::load(&model, SessionOptions { intra_threads: 0, spinning }).unwrap();
        m.run(&gray).unwrap();
        let mut times: Vec<f64> = (0..100)
            .map(|_| {
                std::thread::sleep(Duration::from_millis(50));
                let t = Instant::now();
                m.run(&gray).unwrap();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        times.sort_by(f64::total_cmp);
        println!(
            "model frame time at 20 frames/s, alone{}: p50 {:.1} ms, p99 {:.1} ms",
            if spinning { ", spinning" } else { "" },
            times[times.len() / 2],
            times[times.len() * 99 / 100]
        );
    }
    for (name, [p50, p99]) in [("all cores", frame_ms[0]), ("one thread", frame_ms[1])] {
        println!(
            "model frame time, back to back, {name}: p50 {p50:.1} ms, p99 {p99:.1} ms (p99 / p50 = {:.2})",
            p99 / p50
        );
    }
    println!("latency goal: p99 <= 1.5 x the row's back-to-back p50\n");
    println!(
        "| speed | period ms | workers × threads | refine | offered Mev/s | ingested Mev/s | vs ingest alone | frames/s | dropped | latency p50 / p99 ms | latency p99 / frame time | inference p50 / p99 ms | tracking p50 / p99 ms | peak RSS MiB |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    // (speed, workers, threads per worker, ONNX Runtime spinning, match refinement,
    // period ms: 100 is cut into two steps of 50, the model's cadence of the default)
    let runs = [
        (1.0, 1, 0, false, true, 50.0),
        (1.0, 1, 0, false, false, 50.0),
        (1.0, 1, 0, true, true, 50.0),
        (1.0, 1, 0, false, true, 100.0),
        (5.0, 1, 0, false, true, 50.0),
        (10.0, 1, 0, false, true, 50.0),
        (20.0, 1, 0, false, true, 50.0),
        (20.0, 1, 0, false, false, 50.0),
        (20.0, 2, 1, false, true, 50.0),
    ];
    // EVENTPOINT_BENCH_SPEED=F runs only speed ×F (one worker), e.g. for a long memory run,
    // with refinement as the daemon's default has it unless EVENTPOINT_BENCH_REFINE=off.
    let only = std::env::var("EVENTPOINT_BENCH_SPEED").ok().and_then(|s| s.parse::<f64>().ok());
    let refine_default =
        std::env::var("EVENTPOINT_BENCH_REFINE").map_or(DaemonConfig::default().tracker.refine, |v| v != "off");
    let runs = match only {
        Some(factor) => vec![(factor, 1, 0, false, refine_default, DaemonConfig::default().slicer.period_ms)],
        None => runs.to_vec(),
    };
    let (mut stage_lines, mut rss_lines) = (Vec::new(), Vec::new());
    for (factor, workers, threads, spinning, refine, period_ms) in runs {
        let mut c = DaemonConfig::default();
        c.camera.name = "bench".into();
        c.source.path = file.clone();
        c.source.speed = Speed::Factor(factor);
        c.source.looped = true;
        c.slicer.clock = SlicerClock::Wall;
        c.inference.model = Some(model.clone());
        c.inference.threads = threads;
        c.inference.workers = workers;
        c.inference.spinning = spinning;
        c.inference.overload = Overload::DropOldest;
        c.tracker.refine = refine;
        c.slicer.period_ms = period_ms;
        c.stats.period_s = 3600.0;
        let stop = daemon::Shutdown::new();
        // Stops the run after `seconds`, sampling the resident set ten times on the way.
        let timer = {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let rss: Vec<f64> = (0..10)
                    .map(|_| {
                        std::thread::sleep(Duration::from_secs_f64(seconds / 10.0));
                        status_mib("VmRSS")
                    })
                    .collect();
                stop.trigger();
                rss
            })
        };
        let s = daemon::run(&c, &stop, |_| {}).unwrap();
        let rss = timer.join().unwrap();
        let ingested = s.events as f64 / s.wall_s / 1e6;
        let yardstick = frame_ms[usize::from(threads == 1)][0];
        let threads = if threads == 0 { "all".to_string() } else { threads.to_string() }
            + if spinning { ", spinning" } else { "" };
        let refined = if refine { "on" } else { "off" };
        println!(
            "| ×{factor} | {period_ms} | {workers} × {threads} | {refined} | {:.1} | {ingested:.1} | {:.2} | {:.1} | {} | {:.1} / {:.1} | {:.2} | {:.1} / {:.1} | {:.1} / {:.1} | {:.0} |",
            rate_mev_s * factor,
            ingested / baseline,
            s.frames as f64 / s.wall_s,
            match s.dropped_steps {
                0 => s.dropped_overload.to_string(),
                steps => format!("{} + {steps} steps", s.dropped_overload),
            },
            s.latency_p50_ms,
            s.latency_p99_ms,
            s.latency_p99_ms / yardstick,
            s.stages.infer_ms[0],
            s.stages.infer_ms[1],
            s.stages.track_ms[0],
            s.stages.track_ms[1],
            peak_rss_mib()
        );
        stage_lines.push(format!(
            "×{factor}, {period_ms} ms, {workers} × {threads}, refine {refined}: {}",
            serde_json::to_string(&s.stages).unwrap()
        ));
        let rss: Vec<String> = rss.iter().map(|m| format!("{m:.0}")).collect();
        rss_lines
            .push(format!("×{factor}, {period_ms} ms, {workers} × {threads}, refine {refined}: {}", rss.join(" ")));
    }
    println!("\nstage times [p50, p99] ms:");
    stage_lines.iter().for_each(|l| println!("  {l}"));
    println!("\nresident set, MiB, at each tenth of the run:");
    rss_lines.iter().for_each(|l| println!("  {l}"));
}
