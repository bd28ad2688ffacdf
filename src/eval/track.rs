//! `eventpoint eval track`: the daemon itself — its config file, file source paced as the
//! config says, slicer, model, tracker — run over simulated sequences, every homography
//! it publishes (to the previous frame and to the keyframe) scored against the
//! simulator's truth. What users get in the daemon's real-time configuration, with its
//! frame drops and per-frame times, rather than the planar protocol's chosen frame pairs.
//!
//! Each sequence is one texture, one kind of motion and one speed; pairs are summarized
//! per reference (previous frame or keyframe) and gap, per motion kind and per speed.
//! The truth of a pair relates the times its frames' features show
//! ([`FrameResult::features_t_us`]: when 15 % of each window's events had come),
//! for every method alike.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::EvalFrame;
use super::baseline::{Baseline, BaselineError, CvWorker};
use super::metrics::{SUCCESS_CORNER_ERROR_PX, corner_error, match_precision, mean};
use super::planar::{BASELINE_MAX_KEYPOINTS, EvalError, Method};
use crate::daemon::{self, DaemonConfig, DaemonError, DaemonStats};
use crate::encode::Window;
use crate::events::{EventBatch, SensorSize};
use crate::features::pair::{Features, PairParams, match_pair};
use crate::features::{Keypoint, Match};
use crate::formats::{EventReader, Format, ReadOptions, WriteError, open_writer};
use crate::geometry::Homography;
use crate::infer::{Model, SessionOptions};
use crate::sim::{CameraConfig, MotionConfig, Scene, SceneConfig, SimError, TextureSource};
use crate::stage::chain::{FrameMatch, FrameResult};
use crate::stage::slicer::step_windows;
use crate::stage::track::{TrackerParams, pair_through_steps};

/// How the camera moves in a sequence; each at a peak speed of the fastest-moving part of
/// the view (`speed_px_s`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum MotionKind {
    /// Translation only (the simulator's sweep and sway; its peak speed).
    Translation,
    /// Rotation about the sensor centre only, ±30°; the speed is at the corners.
    Rotation,
    /// Zoom only, ±20 %; the speed is at the corners.
    Zoom,
    /// The simulator's default mix: translation at the speed, with rotation ±10°, zoom
    /// ±10 % and perspective on the same clock.
    Mixed,
}

/// Rotation amplitude of [`MotionKind::Rotation`], degrees.
const ROTATION_DEG: f64 = 30.0;

/// Zoom amplitude of [`MotionKind::Zoom`]: the scale swings within [1/1.2, 1.2].
const ZOOM: f64 = 0.2;

/// How long each sequence's camera has been running before its first event is given to
/// the daemon, µs: a simulator starts with every pixel's reference at the first image,
/// so its first few milliseconds fire only where the image has already changed by the
/// contrast threshold, which no camera that was on before the sequence shows (the first
/// frame's keypoints then sit off the edges the next frames show, and every track and
/// given point seeded there starts off by a few pixels).
const WARM_UP_US: i64 = 50_000;

/// Translation amplitude of the rotation and zoom sequences, as a share of the sensor's
/// larger side: small enough to add under 1 % to their speed (the simulator derives its
/// clock from the translation, so it cannot be zero).
const STILL_AMPLITUDE: f64 = 0.001;

impl MotionKind {
    /// Every kind, in table order.
    pub const ALL: [MotionKind; 4] =
        [MotionKind::Translation, MotionKind::Rotation, MotionKind::Zoom, MotionKind::Mixed];

    /// The simulator's motion for this kind at a peak speed of `speed_px_s` on `sensor`.
    /// The trajectory's components are sinusoids on one clock ω ([`crate::sim::trajectory`]):
    /// rotation `A sin(0.9 ωt)` moves a corner at radius r by up to `0.9 ω A r`, zoom
    /// `(1 + z)^sin(1.1 ωt)` by up to about `1.1 ω ln(1 + z) r`; ω is set so that this
    /// is the speed, and the translation amplitude so that its own speed `ω · amplitude`
    /// adds almost nothing.
    pub fn motion(self, speed_px_s: f64, sensor: SensorSize) -> MotionConfig {
        let side = sensor.width.max(sensor.height) as f64;
        let corner_radius = 0.5 * (sensor.width as f64).hypot(sensor.height as f64);
        let still = |omega_rad_s: f64| MotionConfig {
            speed_px_s: omega_rad_s * STILL_AMPLITUDE * side,
            translation_amplitude: STILL_AMPLITUDE,
            rotation_deg: 0.0,
            zoom: 0.0,
            perspective: 0.0,
        };
        match self {
            MotionKind::Translation => {
                MotionConfig { speed_px_s, rotation_deg: 0.0, zoom: 0.0, perspective: 0.0, ..MotionConfig::default() }
            }
            MotionKind::Rotation => {
                let omega = speed_px_s / (0.9 * ROTATION_DEG.to_radians() * corner_radius);
                MotionConfig { rotation_deg: ROTATION_DEG, ..still(omega) }
            }
            MotionKind::Zoom => {
                // d/dt (1 + z)^sin φ = 1.1 ω a e^(a sin φ) cos φ with a = ln(1 + z), largest
                // where sin φ = a cos² φ.
                let a = (1.0 + ZOOM).ln();
                let sin = ((1.0 + 4.0 * a * a).sqrt() - 1.0) / (2.0 * a);
                let peak_rate = a * (a * sin).exp() * (1.0 - sin * sin).sqrt();
                let omega = speed_px_s / (1.1 * peak_rate * corner_radius);
                MotionConfig { zoom: ZOOM, ..still(omega) }
            }
            MotionKind::Mixed => MotionConfig { speed_px_s, ..MotionConfig::default() },
        }
    }

    /// Its name in tables.
    pub fn name(self) -> &'static str {
        match self {
            MotionKind::Translation => "translation",
            MotionKind::Rotation => "rotation",
            MotionKind::Zoom => "zoom",
            MotionKind::Mixed => "mixed",
        }
    }
}

/// What to run the daemon over.
#[derive(Clone, Debug)]
pub struct TrackProtocol {
    /// Sensor of every sequence.
    pub sensor: SensorSize,
    /// Textures, each run with every motion and speed.
    pub textures: Vec<TextureSource>,
    /// Kinds of motion.
    pub motions: Vec<MotionKind>,
    /// Peak speeds, pixels per second.
    pub speeds_px_s: Vec<f64>,
    /// Length of each sequence, milliseconds.
    pub duration_ms: i64,
    /// Scene seed of the first sequence; each next one adds 1.
    pub seed: u64,
    /// Correct-match threshold, pixels.
    pub precision_px: f64,
    /// Whether `eventpoint match` ([`MATCH`]) is scored on the daemon's windows too.
    pub score_match: bool,
    /// Background activity of the sensor, events per pixel per second (the camera model's
    /// default: 0.1).
    pub noise_hz: f64,
}

/// The method name of the daemon's own pairs.
pub const DAEMON: &str = "eventpoint";

/// The method name of `eventpoint match` on the daemon's windows: the daemon's model and
/// tracker settings, each published window paired with the one before through the steps
/// the slicer cuts between them ([`pair_through_steps`]), with no motion from before.
pub const MATCH: &str = "match";

/// Which earlier frame a pair's homography maps from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Reference {
    /// The frame published before.
    Previous,
    /// The tracker's keyframe, where it is older than the previous frame.
    Keyframe,
}

/// One scored homography.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrackPair {
    /// Who made the homography: [`DAEMON`], or a baseline's name.
    pub method: String,
    /// Index of the sequence in [`TrackResult::sequences`].
    pub sequence: usize,
    /// Which earlier frame.
    pub reference: Reference,
    /// The frame's window end, milliseconds after the sequence start.
    pub t_ms: f64,
    /// Time since the earlier frame's window end, milliseconds.
    pub gap_ms: f64,
    /// Mean corner error of the published homography, pixels (`None`: none published).
    pub corner_error_px: Option<f64>,
    /// Whether the corner error is under [`SUCCESS_CORNER_ERROR_PX`].
    pub success: bool,
    /// Share of the published matches within the precision threshold of the truth.
    pub match_precision: Option<f64>,
    /// Matches published.
    pub matches: usize,
    /// Their inliers.
    pub inliers: usize,
}

/// One sequence: what it was and how the daemon ran it.
#[derive(Clone, Debug, Serialize)]
pub struct SequenceRecord {
    /// Its texture.
    pub texture: TextureSource,
    /// Its motion.
    pub motion: MotionKind,
    /// Its peak speed, pixels per second.
    pub speed_px_s: f64,
    /// Its scene seed (`eventpoint simulate --seed` makes it again).
    pub seed: u64,
    /// Events simulated.
    pub events: u64,
    /// Frames due in its duration at the slicer's period.
    pub frames_due: u64,
    /// The daemon's counters and latencies.
    pub daemon: DaemonStats,
    /// How long its tracks held, at 5 and at 3 px, and its given points ([`super::feature_age`]).
    pub feature_age: super::feature_age::TrackAges,
    /// The same for the KLT baseline's tracks from the same seeds ([`super::klt`]), when run.
    pub klt_feature_age: Option<super::feature_age::TrackAges>,
    /// The daemon's and (when run) KLT's tracks frame by frame, for the chart.
    pub track_errors: [Vec<super::feature_age::TrackErrorAt>; 2],
}

/// Averages over a group of pairs.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TrackSummary {
    /// What the group is (a gap, a motion kind, a speed).
    pub group: String,
    /// Pairs in it.
    pub pairs: usize,
    /// Share with a corner error under 5 px (no homography counts as failure).
    pub success_rate: f64,
    /// Mean match precision over pairs with matches.
    pub match_precision: Option<f64>,
    /// Median corner error over pairs with a homography, pixels.
    pub median_corner_error_px: Option<f64>,
    /// Mean matches.
    pub matches: f64,
    /// Mean inliers.
    pub inliers: f64,
}

impl TrackSummary {
    pub(super) fn of<'a>(group: String, pairs: impl Iterator<Item = &'a TrackPair>) -> Self {
        let pairs: Vec<&TrackPair> = pairs.collect();
        let n = pairs.len().max(1) as f64;
        let mut errors: Vec<f64> = pairs.iter().filter_map(|p| p.corner_error_px).collect();
        errors.sort_by(f64::total_cmp);
        Self {
            group,
            pairs: pairs.len(),
            success_rate: pairs.iter().filter(|p| p.success).count() as f64 / n,
            match_precision: mean(pairs.iter().filter_map(|p| p.match_precision)),
            median_corner_error_px: (!errors.is_empty()).then(|| errors[errors.len() / 2]),
            matches: pairs.iter().map(|p| p.matches as f64).sum::<f64>() / n,
            inliers: pairs.iter().map(|p| p.inliers as f64).sum::<f64>() / n,
        }
    }
}

/// Frames and time over all sequences.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TrackTiming {
    /// Frames due at the slicer's period.
    pub frames_due: u64,
    /// Frames that reached the tracker.
    pub frames_tracked: u64,
    /// Frames dropped at the inference queue (overload).
    pub frames_dropped: u64,
    /// Windows the slicer skipped as too sparse.
    pub windows_skipped: u64,
    /// Steps the tracker followed between published frames (a period longer than the
    /// slicer's `max_step_ms`).
    pub steps_tracked: u64,
    /// Steps dropped at the inference queue (overload).
    pub steps_dropped: u64,
    /// Frames the tracker, behind, published without their keyframe pair (not scored).
    pub keyframe_pairs_deferred: u64,
    /// Median over sequences of the per-sequence latency median, ms.
    pub latency_p50_ms: f64,
    /// Largest per-sequence 99th percentile latency, ms.
    pub latency_p99_ms: f64,
    /// Medians over sequences of each stage's per-sequence median, ms: encode, infer,
    /// post-process, track.
    pub stage_p50_ms: [f64; 4],
}

/// Everything one run gave.
#[derive(Clone, Debug, Serialize)]
pub struct TrackResult {
    /// The model the daemon ran.
    pub model: PathBuf,
    /// The slicer period, ms (the frame-to-frame gap when nothing is dropped).
    pub period_ms: f64,
    /// Published frames per second of wall time the replay's pace asked for (`None`: as
    /// fast as it reads).
    pub wall_frames_per_s: Option<f64>,
    /// Per method, reference and gap: `(method, reference, summary)`.
    pub by_gap: Vec<(String, Reference, TrackSummary)>,
    /// Frame-to-previous pairs per method and motion kind.
    pub by_motion: Vec<(String, TrackSummary)>,
    /// Frame-to-previous pairs per method, motion kind and speed.
    pub by_motion_speed: Vec<(String, MotionKind, f64, TrackSummary)>,
    /// Frame-to-previous pairs per method and speed, over every motion kind.
    pub by_speed: Vec<(String, f64, TrackSummary)>,
    /// The daemon's frames and time.
    pub timing: TrackTiming,
    /// Every sequence.
    pub sequences: Vec<SequenceRecord>,
    /// Every scored pair.
    pub pairs: Vec<TrackPair>,
}

/// Why `eval track` stopped.
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// A scene could not be made.
    #[error(transparent)]
    Scene(#[from] SimError),
    /// The sequence file could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The sequence file could not be read back for the baselines.
    #[error(transparent)]
    Read(#[from] crate::formats::ReadError),
    /// A baseline failed.
    #[error(transparent)]
    Baseline(#[from] BaselineError),
    /// The model failed on a frame of `eventpoint match`.
    #[error(transparent)]
    Model(#[from] EvalError),
    /// The daemon failed.
    #[error("daemon on {path}: {source}")]
    Daemon {
        /// The sequence file.
        path: PathBuf,
        /// What failed.
        source: DaemonError,
    },
}

/// Runs the daemon configured by `config` (its source, recording and publishing replaced
/// by each sequence's file, nothing and nothing) over every sequence of `protocol`,
/// writing each sequence to `scratch` first; then each of `baselines` on the Tencode
/// frames of the windows the daemon published, frame to previous frame. `progress` is
/// called after each sequence with its index and record.
pub fn evaluate(
    config: &DaemonConfig,
    protocol: &TrackProtocol,
    scratch: &Path,
    mut baselines: Option<(&[Baseline], &mut CvWorker)>,
    mut progress: impl FnMut(usize, &SequenceRecord),
) -> Result<TrackResult, TrackError> {
    let mut config = config.clone();
    config.source.kind = daemon::config::SourceKind::File;
    config.source.path = scratch.to_path_buf();
    config.source.format = Some(Format::Evt3);
    config.source.looped = false;
    config.record.mcap = None;
    #[cfg(feature = "zenoh")]
    {
        config.zenoh.enabled = false;
    }
    // One summary at the end rather than log lines while the progress bar runs.
    config.stats.period_s = 3600.0;
    let period_ms = config.slicer.period_ms;
    let mut matcher = match protocol.score_match {
        true => {
            let (model, _) = Model::load_or_shipped(config.inference.model.as_deref(), SessionOptions::default())
                .map_err(EvalError::from)?;
            Some((config.tracker.params(model.info()), model))
        }
        false => None,
    };
    let runs = protocol.textures.iter().flat_map(|texture| {
        protocol.motions.iter().flat_map(move |&motion| protocol.speeds_px_s.iter().map(move |&s| (texture, motion, s)))
    });
    let (mut sequences, mut pairs) = (Vec::new(), Vec::new());
    for (index, (texture, motion, speed_px_s)) in runs.enumerate() {
        let scene = Scene::new(SceneConfig {
            sensor: protocol.sensor,
            texture: texture.clone(),
            motion: motion.motion(speed_px_s, protocol.sensor),
            camera: CameraConfig { noise_rate_hz: protocol.noise_hz, ..CameraConfig::default() },
            seed: protocol.seed + index as u64,
            t_start_us: -WARM_UP_US,
        })?;
        let duration_us = protocol.duration_ms * 1000;
        let mut writer = open_writer(scratch, Format::Evt3, Some(protocol.sensor))?;
        let mut simulated = 0u64;
        scene.simulate_into(WARM_UP_US + duration_us, 10_000, |batch, _| {
            let sequence = batch.slice(batch.window(0, i64::MAX));
            simulated += sequence.len() as u64;
            writer.write_batch(&sequence)
        })?;
        writer.finish()?;
        let mut results = Vec::new();
        let stats = daemon::run(&config, &daemon::Shutdown::new(), |r| results.push(r.clone()))
            .map_err(|source| TrackError::Daemon { path: scratch.to_path_buf(), source })?;
        pairs.extend(score(&scene, &results, index, protocol.precision_px));
        let (mut klt_feature_age, mut klt_errors) = (None, Vec::new());
        // The events, for the methods run on the same windows and the given points'
        // calibration.
        let same_windows = baselines.is_some() || matcher.is_some();
        let events = match same_windows || config.tracker.points.is_some() {
            true => Some(EventReader::open(scratch, &ReadOptions::default())?.read_all()?),
            false => None,
        };
        if let Some(events) = events.as_ref().filter(|_| same_windows) {
            if let Some((params, model)) = matcher.as_mut() {
                let max_step_us = config.slicer.config(protocol.sensor).max_step_us;
                pairs.extend(score_match(&scene, events, &results, index, model, params, max_step_us, protocol)?);
            }
            if let Some((methods, worker)) = baselines.as_mut() {
                let params = baseline_params(&config);
                for &method in methods.iter().filter(|m| !m.is_tracker()) {
                    pairs.extend(score_baseline(&scene, events, &results, index, method, worker, &params, protocol)?);
                }
                if methods.contains(&Baseline::Klt) {
                    let klt = super::klt::klt_results(events, &results, protocol.sensor, worker)?;
                    klt_feature_age = Some(super::feature_age::TrackAges::of(&scene, &klt, None));
                    klt_errors = super::feature_age::error_over_time(&scene, &klt);
                }
            }
        }
        let record = SequenceRecord {
            texture: texture.clone(),
            motion,
            speed_px_s,
            seed: scene.config.seed,
            events: simulated,
            frames_due: (protocol.duration_ms as f64 / period_ms).floor() as u64,
            daemon: stats,
            feature_age: super::feature_age::TrackAges::of(&scene, &results, events.as_ref()),
            klt_feature_age,
            track_errors: [super::feature_age::error_over_time(&scene, &results), klt_errors],
        };
        progress(index, &record);
        sequences.push(record);
    }
    let model = config.inference.model.clone().unwrap_or_else(|| "models/eventpoint.onnx (built in)".into());
    // An invalid speed has already failed the daemon's validation.
    let wall_per_event_s = config.source.speed.wall_per_event_s().unwrap_or(0.0);
    let wall_frames_per_s = (wall_per_event_s > 0.0).then(|| 1e3 / (period_ms * wall_per_event_s));
    Ok(super::track_summary::summarize(model, (period_ms, wall_frames_per_s), sequences, pairs, protocol))
}

/// Scores each published homography of one sequence: to the previous frame, and to the
/// keyframe where that is an older frame.
fn score(scene: &Scene, results: &[FrameResult], sequence: usize, precision_px: f64) -> Vec<TrackPair> {
    let sensor = scene.config.sensor;
    let by_time: HashMap<i64, &FrameResult> = results.iter().map(|r| (r.window.t1_us, r)).collect();
    let mut pairs = Vec::new();
    for (previous, current) in results.iter().zip(results.iter().skip(1)) {
        let t_us = current.window.t1_us;
        let mut add = |reference, earlier: &FrameResult, homography: Option<[[f64; 3]; 3]>, found: &[FrameMatch]| {
            let Some(truth) = scene.sensor_homography(earlier.features_t_us, current.features_t_us) else {
                return;
            };
            let corner_error_px = homography
                .and_then(|h| corner_error(&Homography(h), &truth, sensor.width as f64, sensor.height as f64));
            pairs.push(TrackPair {
                method: DAEMON.to_string(),
                sequence,
                reference,
                t_ms: t_us as f64 / 1e3,
                gap_ms: (t_us - earlier.window.t1_us) as f64 / 1e3,
                corner_error_px,
                success: corner_error_px.is_some_and(|e| e < SUCCESS_CORNER_ERROR_PX),
                match_precision: precision(&earlier.keypoints, found, &truth, precision_px),
                matches: found.len(),
                inliers: found.iter().filter(|m| m.inlier).count(),
            });
        };
        add(Reference::Previous, previous, current.homography_to_previous, &current.matches_to_previous);
        // A keyframe pair the tracker deferred (behind) was never matched: not scored.
        if current.keyframe_t_us < previous.window.t1_us
            && current.keyframe.is_some()
            && let Some(keyframe) = by_time.get(&current.keyframe_t_us)
        {
            add(Reference::Keyframe, keyframe, current.homography_to_keyframe, &current.matches_to_keyframe);
        }
    }
    pairs
}

/// [`match_precision`] of published matches.
fn precision(earlier: &[Keypoint], found: &[FrameMatch], truth: &Homography, eps_px: f64) -> Option<f64> {
    let matches: Vec<Match> =
        found.iter().map(|m| Match { i: m.i as usize, j: m.j as usize, similarity: 0.0 }).collect();
    let points: Vec<[f64; 2]> = found.iter().map(|m| [m.x as f64, m.y as f64]).collect();
    match_precision(earlier, &matches, &points, truth, eps_px)
}

/// The daemon's matching and refinement settings (its tracker section), for the
/// baselines' matches.
fn baseline_params(config: &DaemonConfig) -> PairParams {
    PairParams { refine: config.tracker.refine_params(), ..PairParams::default() }
}

/// Scores `method` on the frames the daemon published in one sequence, each to the one
/// before: the same windows, Tencode frames of the same events.
#[allow(clippy::too_many_arguments)]
fn score_baseline(
    scene: &Scene,
    events: &EventBatch,
    results: &[FrameResult],
    sequence: usize,
    method: Baseline,
    worker: &mut CvWorker,
    params: &PairParams,
    protocol: &TrackProtocol,
) -> Result<Vec<TrackPair>, TrackError> {
    let sensor = scene.config.sensor;
    let features = |worker: &mut CvWorker, frame: &EvalFrame| -> Result<Option<Features>, TrackError> {
        if method.is_dense() {
            return Ok(None);
        }
        let mut f = worker.frame_features(method, frame, BASELINE_MAX_KEYPOINTS)?;
        f.patches = params.patches(&frame.tencode);
        Ok(Some(f))
    };
    let mut pairs = Vec::new();
    // The frame before, with its events, Tencode frame and features.
    let mut earlier: Option<(&FrameResult, EvalFrame, Option<Features>)> = None;
    for current in results {
        let frame = EvalFrame::new(events, current.window, sensor);
        let found = features(worker, &frame)?;
        if let Some((previous, previous_frame, previous_features)) = &earlier
            && let Some(truth) = scene.sensor_homography(previous.features_t_us, current.features_t_us)
        {
            let (estimate, precision, matches, inliers) = match (previous_features, &found) {
                (Some(a), Some(b)) => {
                    let pair = match_pair(a, b, params);
                    let precision =
                        match_precision(&a.keypoints, &pair.matches, &pair.points_b, &truth, protocol.precision_px);
                    let inliers = pair.homography.as_ref().map_or(0, |e| e.inlier_count);
                    (pair.homography.ok().map(|e| e.homography), precision, pair.matches.len(), inliers)
                }
                _ => (worker.align(&previous_frame.tencode, &frame.tencode)?, None, 0, 0),
            };
            let found = Found { estimate, precision, matches, inliers };
            pairs.push(to_previous(method.name(), scene, sequence, [previous.window, current.window], &truth, found));
        }
        earlier = Some((current, frame, found));
    }
    Ok(pairs)
}

/// What a method found for one frame pair.
struct Found {
    estimate: Option<Homography>,
    precision: Option<f64>,
    matches: usize,
    inliers: usize,
}

/// The record of `method`'s pair from window `earlier` to `current`, scored against
/// `truth`.
fn to_previous(
    method: &str,
    scene: &Scene,
    sequence: usize,
    [earlier, current]: [Window; 2],
    truth: &Homography,
    found: Found,
) -> TrackPair {
    let sensor = scene.config.sensor;
    let corner_error_px =
        found.estimate.and_then(|e| corner_error(&e, truth, sensor.width as f64, sensor.height as f64));
    TrackPair {
        method: method.to_string(),
        sequence,
        reference: Reference::Previous,
        t_ms: current.t1_us as f64 / 1e3,
        gap_ms: (current.t1_us - earlier.t1_us) as f64 / 1e3,
        corner_error_px,
        success: corner_error_px.is_some_and(|e| e < SUCCESS_CORNER_ERROR_PX),
        match_precision: found.precision,
        matches: found.matches,
        inliers: found.inliers,
    }
}

/// Scores [`MATCH`] on the windows the daemon published in one sequence, each to the one
/// before, through the steps between them no more than `max_step_us` apart.
#[allow(clippy::too_many_arguments)]
fn score_match(
    scene: &Scene,
    events: &EventBatch,
    results: &[FrameResult],
    sequence: usize,
    model: &mut Model,
    params: &TrackerParams,
    max_step_us: i64,
    protocol: &TrackProtocol,
) -> Result<Vec<TrackPair>, TrackError> {
    let sensor = scene.config.sensor;
    let mut features = |window: Window| -> Result<Features, TrackError> {
        Ok(Method::Model(&mut *model).features(&EvalFrame::new(events, window, sensor), &params.pair)?)
    };
    let mut pairs = Vec::new();
    let mut earlier: Option<(&FrameResult, Features)> = None;
    for current in results {
        let found = features(current.window)?;
        if let Some((before, previous)) = earlier.take()
            && let Some(truth) = scene.sensor_homography(before.features_t_us, current.features_t_us)
        {
            let window = before.window;
            let steps = step_windows(window, current.window, max_step_us)
                .into_iter()
                .map(|w| Ok((w.t1_us, features(w)?)))
                .collect::<Result<Vec<_>, TrackError>>()?;
            let keypoints = previous.keypoints.clone();
            let pair =
                pair_through_steps(*params, (window.t1_us, previous), steps, (current.window.t1_us, found.clone()));
            let found = Found {
                precision: match_precision(&keypoints, &pair.matches, &pair.points_b, &truth, protocol.precision_px),
                matches: pair.matches.len(),
                inliers: pair.homography.as_ref().map_or(0, |e| e.inlier_count),
                estimate: pair.homography.ok().map(|e| e.homography),
            };
            pairs.push(to_previous(MATCH, scene, sequence, [window, current.window], &truth, found));
        }
        earlier = Some((current, found));
    }
    Ok(pairs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::sim::Trajectory;

    /// Fastest a sensor corner or the centre moves over the texture, px/s, over 4 s.
    fn peak_speed(motion: MotionConfig, sensor: SensorSize) -> f64 {
        let size = Trajectory::texture_size_for(&motion, sensor);
        let trajectory = Trajectory::new(motion, sensor, size, &mut Rng::new(3));
        let (w, h) = (sensor.width as f64 - 1.0, sensor.height as f64 - 1.0);
        let points = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h), (w / 2.0, h / 2.0)];
        let mut peak = 0.0f64;
        for k in 0..4000 {
            let t = k as f64 * 1e-3;
            let (a, b) = (trajectory.homography_at(t), trajectory.homography_at(t + 1e-4));
            for &(x, y) in &points {
                let (p, q) = (a.apply(x, y).unwrap(), b.apply(x, y).unwrap());
                peak = peak.max((q.0 - p.0).hypot(q.1 - p.1) / 1e-4);
            }
        }
        peak
    }

    #[test]
    fn each_motion_kind_reaches_its_speed_and_only_its_own_motion() {
        let sensor = SensorSize::new(480, 360);
        for kind in MotionKind::ALL {
            for speed in [250.0, 700.0] {
                let motion = kind.motion(speed, sensor);
                motion.validate().unwrap();
                let peak = peak_speed(motion, sensor);
                // Translation's perpendicular sway and the mix's other components add to
                // the sweep's speed; rotation and zoom reach theirs at the corners.
                let (low, high) = match kind {
                    MotionKind::Rotation | MotionKind::Zoom => (0.9, 1.05),
                    MotionKind::Translation | MotionKind::Mixed => (0.95, 1.6),
                };
                assert!(peak > low * speed && peak < high * speed, "{kind:?} at {speed}: peak {peak}");
                let still = |v: f64| v == 0.0;
                match kind {
                    MotionKind::Translation => assert!(still(motion.rotation_deg) && still(motion.zoom)),
                    MotionKind::Rotation => assert!(still(motion.zoom) && motion.speed_px_s < 0.01 * speed),
                    MotionKind::Zoom => assert!(still(motion.rotation_deg) && motion.speed_px_s < 0.01 * speed),
                    MotionKind::Mixed => assert!(motion.rotation_deg > 0.0 && motion.zoom > 0.0),
                }
            }
        }
    }
}
