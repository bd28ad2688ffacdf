//! The daemon at every event rate a camera sends: simulated 1280×720 clips (EVT3, as
//! Prophesee HD cameras send it) whose sensor time holds 0.05 to 300 M events/s, each
//! replayed looped at real time with the default configuration and the wall-clock
//! slicer of a live camera; then every real recording in `../shared/data/real` at real
//! time, default configuration.
//!
//! Per rate: frames per second, frames dropped, events thinned by the rate budget (and
//! dropped by the other filters), lag behind the sensor and latency (p50 / p99), stage
//! medians, peak resident memory, the health the last heartbeat gave. The baseline in
//! the same run is the ingest path alone on the same clip (decode + filters + ring, as
//! fast as it goes).
//!
//! `cargo bench --bench rates` (about 4 minutes); `EVENTPOINT_BENCH_SECONDS` sets each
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

/// What a run gave: its summary, and its frames per second from the first frame on
/// (the seconds before it load the model and open the source).
struct Run {
    stats: DaemonStats,
    /// `None` with fewer than two frames.
    frames_per_s: Option<f64>,
}

/// Runs `config` for `seconds` of wall time (or to its end).
fn run_for(config: &DaemonConfig, seconds: f64) -> Run {
    let stop = daemon::Shutdown::new();
    let timer = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_secs_f64(seconds));
            stop.trigger();
        })
    };
    let (mut first, mut frames) = (None, 0u64);
    let stats = daemon::run(config, &stop, |_| {
        first.get_or_insert_with(Instant::now);
        frames += 1;
    })
    .unwrap();
    let since_first_s = first.map_or(0.0, |t| t.elapsed().as_secs_f64());
    stop.trigger();
    timer.join().unwrap();
    // Frames after the first over the time since it, plus the period it takes to end.
    let frames_per_s = (frames >= 2).then(|| (frames - 1) as f64 / since_first_s.max(1e-3));
    Run { stats, frames_per_s }
}

fn row(name: &str, offered_mev_s: f64, run: &Run, period_ms: f64) -> String {
    let s = &run.stats;
    let lag = s.lag_ms.map_or("–".to_string(), |[p50, p99]| format!("{p50:.0} / {p99:.0}"));
    let frames = match run.frames_per_s {
        Some(per_s) => format!("{per_s:.1} ({:.0} %)", per_s * period_ms / 10.0),
        None => format!("{} frame(s)", s.frames),
    };
    format!(
        "| {name} | {offered_mev_s:.2} | {frames} | {} | {} | {} | {} | {lag} | {:.0} / {:.0} | {:.1} | {:.1} | {:.0} | {} |",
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
    let period_ms = DaemonConfig::default().slicer.period_ms;
    // EVENTPOINT_BENCH_RATES=30,300 runs only those rates (Mev/s), and no recording.
    let chosen = std::env::var("EVENTPOINT_BENCH_RATES").ok();
    let rates: Vec<f64> = chosen
        .clone()
        .ok_or(())
        .map(|r| {
            r.split(',').map(|v| v.trim().parse().expect("EVENTPOINT_BENCH_RATES: Mev/s, comma-separated")).collect()
        })
        .unwrap_or_else(|_| vec![0.05, 0.5, 5.0, 30.0, 100.0, 300.0]);
    println!(
        "simulated 1280x720 clips whose sensor time holds each rate, EVT3, looped at real time (speed 1), \
         wall-clock slicer; ingest alone = decode + the default filters + the ring on one thread, as fast as it goes\n"
    );
    println!("{HEADER}");
    for rate_mev_s in rates {
        let clip = Clip::at(dir.path(), sensor, rate_mev_s);
        let mut c = DaemonConfig::default();
        c.camera.name = "bench".into();
        c.source.path = clip.file.clone();
        c.source.speed = Speed::Factor(1.0);
        c.source.looped = true;
        c.slicer.clock = SlicerClock::Wall;
        c.stats.period_s = 1.0;
        reset_peak_rss();
        let run = run_for(&c, seconds);
        println!("{}", row(&clip.name(), clip.rate_mev_s, &run, period_ms));
        println!("|   ingest alone: {:.1} Mev/s ||||||||||||", clip.ingest_alone_mev_s(sensor));
        for note in &run.stats.notes {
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
        let run = run_for(&c, span_s + 5.0);
        let offered = run.stats.events as f64 / span_s.max(1e-3) / 1e6;
        println!("{}", row(name, offered, &run, period_ms));
        for note in &run.stats.notes {
            println!("|   note: {note} ||||||||||||");
        }
    }
}

/// A simulated clip whose sensor time holds about a chosen event rate.
struct Clip {
    file: PathBuf,
    texture: Procedural,
    speed_px_s: f64,
    duration_us: i64,
    /// Events per second of the clip's sensor time, millions.
    rate_mev_s: f64,
}

impl Clip {
    /// A clip of about `target_mev_s`: a polygon scene for the quiet rates (500 ms), a
    /// checkerboard for the busy ones (100 ms, so that 300 Mev/s stays a file of tens of
    /// MB), moving as fast as the rate needs. The rate grows with the speed about as its
    /// 1.6th power (measured): a probe, a guess and up to three corrections.
    fn at(dir: &Path, sensor: SensorSize, target_mev_s: f64) -> Clip {
        let (texture, duration_us) =
            if target_mev_s <= 5.0 { (Procedural::Polygons, 500_000) } else { (Procedural::Checkerboard, 100_000) };
        let simulate = |speed_px_s: f64, duration_us: i64| {
            let mut scene = SceneConfig::procedural(sensor, texture, 5);
            scene.motion = MotionConfig { speed_px_s, ..MotionConfig::default() };
            // Background activity of 0.1 Hz a pixel alone is 0.09 Mev/s at HD: a quieter
            // sensor for the quiet rates.
            scene.camera.noise_rate_hz *= target_mev_s.min(1.0);
            let (events, _) = Scene::new(scene).unwrap().simulate(duration_us);
            let rate = events.len() as f64 / (duration_us as f64 * 1e-6) / 1e6;
            (events, rate)
        };
        let guess =
            |speed_px_s: f64, rate: f64| (speed_px_s * (target_mev_s / rate).powf(1.0 / 1.6)).clamp(2.0, 6000.0);
        let (_, probe_rate) = simulate(1000.0, 20_000);
        let mut speed_px_s = guess(1000.0, probe_rate);
        let (mut events, mut rate_mev_s) = simulate(speed_px_s, duration_us);
        for _ in 0..3 {
            if (0.8..1.25).contains(&(rate_mev_s / target_mev_s)) {
                break;
            }
            speed_px_s = guess(speed_px_s, rate_mev_s);
            (events, rate_mev_s) = simulate(speed_px_s, duration_us);
        }
        let file = dir.join(format!("hd_{target_mev_s}.raw"));
        write_file(&file, Format::Evt3, Some(sensor), &events).unwrap();
        Clip { file, texture, speed_px_s, duration_us, rate_mev_s }
    }

    /// The row's name: what the clip shows.
    fn name(&self) -> String {
        format!("{:?} at {:.0} px/s, {} ms looped", self.texture, self.speed_px_s, self.duration_us / 1000)
            .to_lowercase()
    }

    /// Decode + the default filters + the ring on one thread, as fast as it goes, over
    /// a second of wall time, Mev/s: the ingest path's ceiling on this clip.
    fn ingest_alone_mev_s(&self, sensor: SensorSize) -> f64 {
        let ring = EventRing::new(4 << 20);
        let mut filters = FilterSection::default().build(sensor).unwrap();
        let (started, mut n, mut offset_us) = (Instant::now(), 0u64, 0);
        let mut batch = eventpoint::EventBatch::default();
        while started.elapsed().as_secs_f64() < 1.0 {
            let mut reader = EventReader::open(&self.file, &ReadOptions::default()).unwrap();
            while reader.next_batch(&mut batch).unwrap() {
                n += batch.len() as u64;
                batch.shift_time(offset_us);
                filters.apply(&mut batch);
                ring.append(&batch);
            }
            offset_us += self.duration_us;
        }
        n as f64 / started.elapsed().as_secs_f64() / 1e6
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
