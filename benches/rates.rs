//! The daemon at every event rate a camera sends: a simulated 1280×720 scene (EVT3, as
//! Prophesee HD cameras send it) replayed at real time and faster, looped, so that the
//! daemon sees 0.05 to 300 M events/s of sensor time per second of wall time, with the
//! default configuration and the wall-clock slicer of a live camera; then every real
//! recording in `../shared/data/real` at real time, default configuration.
//!
//! Per rate: frames per second, frames dropped, events thinned by the rate budget (and
//! dropped by the other filters), lag behind the sensor and latency (p50 / p99), stage
//! medians, peak resident memory, the health the last heartbeat gave. The baseline in
//! the same run is the ingest path alone (decode + filters + ring, as fast as it goes).
//!
//! `cargo bench --bench rates` (about 2 minutes); `EVENTPOINT_BENCH_SECONDS` sets each
//! run's length (default 10); `EVENTPOINT_BENCH_RATES=30,300` runs only those rates.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[allow(dead_code)] // only the real data and memory figures of the benchmarks' shared helpers
mod common;

use eventpoint::SensorSize;
use eventpoint::daemon::config::{SlicerClock, Speed};
use eventpoint::daemon::{self, DaemonConfig, DaemonStats};
use eventpoint::filter::FilterSection;
use eventpoint::formats::{EventReader, Format, ReadOptions, write_file};
use eventpoint::sim::{MotionConfig, Procedural, Scene, SceneConfig};
use eventpoint::stage::ring::EventRing;

/// Peak resident set since the last reset, MiB.
fn peak_rss_mib() -> f64 {
    common::status_mib("VmHWM")
}

/// Starts the peak resident set again from now (Linux: `5` to `clear_refs`).
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Runs `config` for `seconds` of wall time (or to its end), returning its summary and
/// the health of its last heartbeat.
fn run_for(config: &DaemonConfig, seconds: f64) -> DaemonStats {
    let stop = daemon::Shutdown::new();
    let timer = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_secs_f64(seconds));
            stop.trigger();
        })
    };
    let stats = daemon::run(config, &stop, |_| {}).unwrap();
    stop.trigger();
    timer.join().unwrap();
    stats
}

fn row(name: &str, offered_mev_s: f64, s: &DaemonStats, period_ms: f64) -> String {
    let lag = s.lag_ms.map_or("–".to_string(), |[p50, p99]| format!("{p50:.0} / {p99:.0}"));
    let wall_frames = s.wall_s * 1e3 / period_ms;
    format!(
        "| {name} | {offered_mev_s:.2} | {:.1} ({:.0} %) | {} | {} | {} | {} | {lag} | {:.0} / {:.0} | {:.1} | {:.1} | {:.0} | {} |",
        s.frames as f64 / s.wall_s,
        100.0 * s.frames as f64 / wall_frames.max(1.0),
        s.dropped_overload,
        s.skipped_to_keep_up + s.unread_to_keep_up,
        s.filter.thinned,
        s.filter.dropped() - s.filter.thinned,
        s.latency_p50_ms,
        s.latency_p99_ms,
        s.stages.infer_ms[0],
        s.stages.track_ms[0],
        peak_rss_mib(),
        serde_json::to_string(&s.health.state).unwrap().trim_matches('"'),
    )
}

const HEADER: &str = "| stream | offered Mev/s | frames/s (of the period's) | dropped | skipped undecoded (and jumped over) | thinned | other filters | lag p50 / p99 ms | latency p50 / p99 ms | infer p50 ms | track p50 ms | peak RSS MiB | health at the end |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|";

fn main() {
    let seconds: f64 = std::env::var("EVENTPOINT_BENCH_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(10.0);
    let dir = tempfile::tempdir().unwrap();
    let sensor = SensorSize::new(1280, 720);
    let mut scene = SceneConfig::procedural(sensor, Procedural::Polygons, 5);
    scene.motion = MotionConfig { speed_px_s: 500.0, ..MotionConfig::default() };
    let clip_us = 500_000;
    let (events, _) = Scene::new(scene).unwrap().simulate(clip_us);
    let file = dir.path().join("hd.raw");
    write_file(&file, Format::Evt3, Some(sensor), &events).unwrap();
    let clip_mev_s = events.len() as f64 / (clip_us as f64 * 1e-6) / 1e6;
    println!(
        "recording: 1280x720 polygons at 500 px/s, {} ms, {:.1} M events ({clip_mev_s:.1} Mev/s at real time), looped; \
         each rate is it replayed at rate / {clip_mev_s:.1} times real time (the scene moving as much faster)",
        clip_us / 1000,
        events.len() as f64 / 1e6
    );

    // Baseline: decode + the default filters + ring, as fast as it goes, one thread.
    let ring = EventRing::new(4 << 20);
    let mut filters = FilterSection::default().build(sensor).unwrap();
    let (started, mut n) = (Instant::now(), 0u64);
    let mut batch = eventpoint::EventBatch::default();
    let mut offset_us = 0;
    while started.elapsed().as_secs_f64() < 3.0 {
        let mut reader = EventReader::open(&file, &ReadOptions::default()).unwrap();
        while reader.next_batch(&mut batch).unwrap() {
            n += batch.len() as u64;
            batch.shift_time(offset_us);
            filters.apply(&mut batch);
            ring.append(&batch);
        }
        offset_us += clip_us;
    }
    println!(
        "baseline, ingest alone (decode + default filters + ring): {:.1} Mev/s\n",
        n as f64 / started.elapsed().as_secs_f64() / 1e6
    );

    let period_ms = DaemonConfig::default().slicer.period_ms;
    println!("{HEADER}");
    // EVENTPOINT_BENCH_RATES=30,300 runs only those rates (Mev/s), and no recording.
    let chosen = std::env::var("EVENTPOINT_BENCH_RATES").ok();
    let rates: Vec<f64> = chosen
        .clone()
        .ok_or(())
        .map(|r| {
            r.split(',').map(|v| v.trim().parse().expect("EVENTPOINT_BENCH_RATES: Mev/s, comma-separated")).collect()
        })
        .unwrap_or_else(|_| vec![0.05, 0.5, 5.0, 30.0, 100.0, 300.0]);
    for rate_mev_s in rates {
        let mut c = DaemonConfig::default();
        c.camera.name = "bench".into();
        c.source.path = file.clone();
        c.source.speed = Speed::Factor(rate_mev_s / clip_mev_s);
        c.source.looped = true;
        c.slicer.clock = SlicerClock::Wall;
        c.stats.period_s = 1.0;
        reset_peak_rss();
        let s = run_for(&c, seconds);
        println!("{}", row("simulated 1280x720", rate_mev_s, &s, period_ms));
        for note in &s.notes {
            println!("|   note: {note} ||||||||||||");
        }
    }

    if chosen.is_some() {
        return;
    }
    println!("\nreal recordings at real time, default configuration (event-clock slicer, as `eventpoint run`):\n");
    println!("{HEADER}");
    let data = common::real_data();
    let files: [(&str, Option<&str>); 9] = [
        ("prophesee/gen41_street_evt3.raw", None),
        ("prophesee/imx636_sky_evt3.raw", None),
        ("prophesee/imx636_sky.dat", None),
        ("prophesee/gen3_blob_evt2.raw", Some("640x480")),
        ("prophesee/gen3_sparklers_evt2.raw", None),
        ("prophesee/ncars_sample.dat", Some("78x42")),
        ("aedat4/davis346_static.aedat4", None),
        ("aedat4/dvxplorer_head.aedat4", None),
        ("mcap/ros2_eventpacket_evt3.mcap", None),
    ];
    for (name, sensor) in files {
        let path: PathBuf = data.join(name);
        if !path.is_file() {
            println!("| {name} | (not found under {}) ||||||||||||", data.display());
            continue;
        }
        let mut c = DaemonConfig::default();
        c.camera.name = "bench".into();
        c.source.path = path.clone();
        c.source.sensor = sensor.map(str::to_string);
        c.stats.period_s = 1.0;
        let span_s = recording_span_s(&path, sensor);
        reset_peak_rss();
        let s = run_for(&c, span_s + 5.0);
        let offered = s.events as f64 / span_s.max(1e-3) / 1e6;
        println!("{}", row(name, offered, &s, period_ms));
        for note in &s.notes {
            println!("|   note: {note} ||||||||||||");
        }
    }
}

/// The recording's span of sensor time, seconds.
fn recording_span_s(path: &Path, sensor: Option<&str>) -> f64 {
    let options = ReadOptions { sensor: sensor.map(|s| s.parse().unwrap()), ..ReadOptions::default() };
    let events = EventReader::open(path, &options).unwrap().read_all().unwrap();
    match (events.t_us.first(), events.t_us.last()) {
        (Some(a), Some(b)) => (b - a) as f64 * 1e-6,
        _ => 0.0,
    }
}
