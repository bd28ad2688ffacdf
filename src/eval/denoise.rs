//! `eventpoint eval denoise`: the filters before the ring ([`crate::filter`]) scored on
//! simulated streams whose every event is labelled — the scene's (signal), background
//! activity, or a hot pixel's ([`crate::sim::noise`]) — at several background rates:
//! the share of the noise each filter removes and of the signal it keeps, and its speed
//! on one core, beside dv-processing's `BackgroundActivityNoiseFilter` (the PyPI wheel)
//! on the same streams in the same run.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use serde::Serialize;

use super::track::MotionKind;
use crate::events::{EventBatch, SensorSize};
use crate::filter::FilterSection;
use crate::sim::noise::{Label, LabelledEvents, NoiseConfig};
use crate::sim::{CameraConfig, Scene, SceneConfig, SimError, TextureSource};

const DV_WORKER: &str = include_str!("dv_denoise.py");

/// Sensor time of each stream's start, µs.
const STREAM_START_US: i64 = 1_000_000;

/// Events handed to a filter at a time (a camera driver's packet; dv-processing's too).
const PACKET_EVENTS: usize = 10_000;

/// The streams and the filters' settings.
#[derive(Clone, Debug)]
pub struct DenoiseProtocol {
    /// Sensor of every stream.
    pub sensor: SensorSize,
    /// Textures, each seen with every motion.
    pub textures: Vec<TextureSource>,
    /// Kinds of motion.
    pub motions: Vec<MotionKind>,
    /// Peak speed, pixels per second.
    pub speed_px_s: f64,
    /// Length of each stream, milliseconds.
    pub duration_ms: i64,
    /// Background activity levels, events per pixel per second: one table row group each.
    pub noise_hz: Vec<f64>,
    /// Hot pixels per stream, and each one's rate (events per second).
    pub hot_pixels: usize,
    /// Each hot pixel's rate, events per second.
    pub hot_rate_hz: f64,
    /// The background-activity window of ours and dv-processing's, µs.
    pub background_window_us: u32,
    /// The refractory period scored, µs.
    pub refractory_us: u32,
    /// Scene seed of the first stream (the next ones count up).
    pub seed: u64,
    /// Whether dv-processing's filter runs beside ours.
    pub dv_processing: bool,
}

/// One method at one noise level, over every stream.
#[derive(Clone, Debug, Serialize)]
pub struct DenoiseRow {
    /// The filter and its setting.
    pub method: String,
    /// Background activity, events per pixel per second.
    pub noise_hz: f64,
    /// Events in, over every stream.
    pub events: u64,
    /// Of them noise (background and hot pixels).
    pub noise_events: u64,
    /// Share of the noise removed.
    pub noise_removed: f64,
    /// Share of the hot pixels' events removed.
    pub hot_pixel_removed: f64,
    /// Share of the signal kept.
    pub signal_kept: f64,
    /// Speed on one core, million events per second (the filter alone).
    pub mev_per_s: f64,
}

/// Why the evaluation stopped.
#[derive(Debug, thiserror::Error)]
pub enum DenoiseError {
    /// A scene could not be made.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// A filter setting is bad.
    #[error("{0}")]
    Config(String),
    /// dv-processing could not run or answered wrongly.
    #[error("dv-processing (python3 with the `dv-processing` wheel; scripts/setup installs it): {0}")]
    DvProcessing(String),
    /// The scratch file could not be written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// What failed.
        source: std::io::Error,
    },
}

/// A filter scored, ours (by its section) or dv-processing's.
enum Method {
    Ours(String, FilterSection),
    DvProcessing(u32),
}

impl Method {
    fn name(&self) -> String {
        match self {
            Method::Ours(name, _) => name.clone(),
            Method::DvProcessing(window_us) => format!("dv-processing background {window_us} µs"),
        }
    }
}

/// What one method kept of one stream, and how long it took.
struct Kept {
    mask: Vec<bool>,
    seconds: f64,
}

/// Runs every method over every stream of `protocol` (dv-processing's through a scratch
/// file in `scratch`), row by row.
pub fn evaluate(protocol: &DenoiseProtocol, scratch: &Path) -> Result<Vec<DenoiseRow>, DenoiseError> {
    let none = FilterSection::none;
    let mut methods = vec![
        Method::Ours("hot pixels (default)".into(), FilterSection { hot_pixels: true, ..none() }),
        Method::Ours(
            format!("refractory {} µs", protocol.refractory_us),
            FilterSection { refractory_us: protocol.refractory_us, ..none() },
        ),
        Method::Ours(
            format!("background {} µs", protocol.background_window_us),
            FilterSection { background_window_us: protocol.background_window_us, ..none() },
        ),
        Method::Ours(
            format!("default + background {} µs", protocol.background_window_us),
            FilterSection { background_window_us: protocol.background_window_us, ..FilterSection::default() },
        ),
    ];
    if protocol.dv_processing {
        methods.push(Method::DvProcessing(protocol.background_window_us));
    }
    let streams: Vec<(usize, &TextureSource, MotionKind)> = protocol
        .textures
        .iter()
        .flat_map(|t| protocol.motions.iter().map(move |&m| (t, m)))
        .enumerate()
        .map(|(i, (t, m))| (i, t, m))
        .collect();
    let mut rows = Vec::new();
    for &noise_hz in &protocol.noise_hz {
        let mut totals: Vec<Totals> = methods.iter().map(|_| Totals::default()).collect();
        for &(index, texture, motion) in &streams {
            let stream = labelled_stream(protocol, texture, motion, index, noise_hz)?;
            for (method, total) in methods.iter().zip(&mut totals) {
                let kept = run(method, &stream, protocol.sensor, scratch)?;
                total.add(&stream, &kept);
            }
        }
        for (method, total) in methods.iter().zip(&totals) {
            rows.push(total.row(method.name(), noise_hz));
        }
    }
    Ok(rows)
}

/// One stream: the scene simulated without noise, then noise merged in with labels.
fn labelled_stream(
    protocol: &DenoiseProtocol,
    texture: &TextureSource,
    motion: MotionKind,
    index: usize,
    noise_hz: f64,
) -> Result<LabelledEvents, DenoiseError> {
    let seed = protocol.seed + index as u64;
    let scene = Scene::new(SceneConfig {
        sensor: protocol.sensor,
        texture: texture.clone(),
        motion: motion.motion(protocol.speed_px_s, protocol.sensor),
        camera: CameraConfig { noise_rate_hz: 0.0, ..CameraConfig::default() },
        seed,
        // A camera's clock is far from 0 when a stream starts (and dv-processing takes
        // its never-set time surface, 0, as an event at time 0).
        t_start_us: STREAM_START_US,
    })?;
    let duration_us = protocol.duration_ms * 1000;
    let (signal, _) = scene.simulate(duration_us);
    let noise = NoiseConfig {
        background_hz: noise_hz,
        hot_pixels: protocol.hot_pixels,
        hot_rate_hz: protocol.hot_rate_hz,
        seed: seed ^ 0x6e6f_6973,
    };
    Ok(noise.add_to(&signal, protocol.sensor, (STREAM_START_US, STREAM_START_US + duration_us)))
}

/// What `method` keeps of `stream`, fed packet by packet.
fn run(method: &Method, stream: &LabelledEvents, sensor: SensorSize, scratch: &Path) -> Result<Kept, DenoiseError> {
    match method {
        Method::Ours(_, section) => {
            // The kept events are matched back to the stream in order, as dv-processing's.
            let mut filters = section.build(sensor).map_err(DenoiseError::Config)?;
            let events = &stream.events;
            let mut kept = EventBatch::with_capacity(events.len());
            let mut packet = EventBatch::with_capacity(PACKET_EVENTS);
            let mut seconds = 0.0;
            for start in (0..events.len()).step_by(PACKET_EVENTS) {
                packet.clear();
                packet.extend_from_range(events, start..(start + PACKET_EVENTS).min(events.len()));
                let began = Instant::now();
                filters.apply(&mut packet);
                seconds += began.elapsed().as_secs_f64();
                kept.extend_from(&packet);
            }
            Ok(Kept { mask: subsequence_mask(events, &kept), seconds })
        }
        Method::DvProcessing(window_us) => dv_processing(stream, sensor, *window_us, scratch),
    }
}

/// Which events of `all` are the events of `kept`, a subsequence of it in order.
fn subsequence_mask(all: &EventBatch, kept: &EventBatch) -> Vec<bool> {
    let mut j = 0;
    (0..all.len())
        .map(|i| {
            let same = j < kept.len()
                && (kept.t_us[j], kept.x[j], kept.y[j], kept.p[j]) == (all.t_us[i], all.x[i], all.y[i], all.p[i]);
            j += same as usize;
            same
        })
        .collect()
}

fn dv_processing(
    stream: &LabelledEvents,
    sensor: SensorSize,
    window_us: u32,
    scratch: &Path,
) -> Result<Kept, DenoiseError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| DenoiseError::Io { path, source }
    };
    std::fs::create_dir_all(scratch).map_err(io(scratch))?;
    let (events_path, mask_path) = (scratch.join("denoise-events.bin"), scratch.join("denoise-mask.bin"));
    let e = &stream.events;
    let mut bytes = Vec::with_capacity(e.len() * 13);
    for i in 0..e.len() {
        bytes.extend_from_slice(&e.t_us[i].to_le_bytes());
        bytes.extend_from_slice(&e.x[i].to_le_bytes());
        bytes.extend_from_slice(&e.y[i].to_le_bytes());
        bytes.push(e.p[i]);
    }
    std::fs::write(&events_path, bytes).map_err(io(&events_path))?;
    let output = Command::new("python3")
        .args(["-c", DV_WORKER])
        .arg(&events_path)
        .args([sensor.width.to_string(), sensor.height.to_string(), window_us.to_string()])
        .arg(&mask_path)
        .output()
        .map_err(|e| DenoiseError::DvProcessing(format!("python3 did not start: {e}")))?;
    if !output.status.success() {
        return Err(DenoiseError::DvProcessing(String::from_utf8_lossy(&output.stderr).trim().to_string()));
    }
    let answer: serde_json::Value = serde_json::from_slice(&output.stdout).map_err(|e| {
        DenoiseError::DvProcessing(format!("unreadable answer ({e}): {}", String::from_utf8_lossy(&output.stdout)))
    })?;
    let mask = std::fs::read(&mask_path).map_err(io(&mask_path))?;
    if mask.len() != e.len() {
        return Err(DenoiseError::DvProcessing(format!("{} mask bytes for {} events", mask.len(), e.len())));
    }
    let seconds = answer["seconds"].as_f64().unwrap_or(f64::NAN);
    Ok(Kept { mask: mask.iter().map(|&m| m != 0).collect(), seconds })
}

/// Counts over the streams of one method and noise level.
#[derive(Default)]
struct Totals {
    events: u64,
    kept_by_label: [u64; 3],
    by_label: [u64; 3],
    seconds: f64,
}

fn slot(label: Label) -> usize {
    match label {
        Label::Signal => 0,
        Label::Background => 1,
        Label::HotPixel => 2,
    }
}

impl Totals {
    fn add(&mut self, stream: &LabelledEvents, kept: &Kept) {
        self.events += stream.labels.len() as u64;
        for (&label, &k) in stream.labels.iter().zip(&kept.mask) {
            self.by_label[slot(label)] += 1;
            self.kept_by_label[slot(label)] += k as u64;
        }
        self.seconds += kept.seconds;
    }

    fn row(&self, method: String, noise_hz: f64) -> DenoiseRow {
        let share = |kept: u64, of: u64| if of == 0 { f64::NAN } else { kept as f64 / of as f64 };
        let noise = self.by_label[1] + self.by_label[2];
        let noise_kept = self.kept_by_label[1] + self.kept_by_label[2];
        DenoiseRow {
            method,
            noise_hz,
            events: self.events,
            noise_events: noise,
            noise_removed: 1.0 - share(noise_kept, noise),
            hot_pixel_removed: 1.0 - share(self.kept_by_label[2], self.by_label[2]),
            signal_kept: share(self.kept_by_label[0], self.by_label[0]),
            mev_per_s: self.events as f64 / self.seconds / 1e6,
        }
    }
}

/// The rows as a markdown table.
pub fn markdown(rows: &[DenoiseRow], protocol: &DenoiseProtocol) -> String {
    let mut out = format!(
        "Noise filters on {} labelled streams ({} textures × {} motions at {} px/s, {} ms, {}; {} hot pixels at {} Hz)\n\n",
        protocol.textures.len() * protocol.motions.len(),
        protocol.textures.len(),
        protocol.motions.len(),
        protocol.speed_px_s,
        protocol.duration_ms,
        protocol.sensor,
        protocol.hot_pixels,
        protocol.hot_rate_hz,
    );
    out.push_str(
        "| noise (Hz/px) | method | noise removed | hot-pixel events removed | signal kept | Mev/s (1 core) |\n",
    );
    out.push_str("|---|---|---|---|---|---|\n");
    for r in rows {
        out.push_str(&format!(
            "| {} | {} | {:.1} % | {:.1} % | {:.1} % | {:.0} |\n",
            r.noise_hz,
            r.method,
            100.0 * r.noise_removed,
            100.0 * r.hot_pixel_removed,
            100.0 * r.signal_kept,
            r.mev_per_s
        ));
    }
    out
}
