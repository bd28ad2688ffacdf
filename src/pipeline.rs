//! The daemon's processing chain run over a file as fast as it can be read: ingest →
//! ring buffer → slicer → Tencode → model → features → tracker. It is the same code the
//! daemon's stages run, one after another on one thread, so its outputs are the
//! reference the streaming daemon must reproduce.

use std::ops::ControlFlow;
use std::path::Path;

use serde::Serialize;

use crate::buffer::{EventRing, RingStats};
use crate::encode::{GrayFrame, Window};
use crate::events::EventBatch;
use crate::features::Keypoint;
use crate::features::pair::extract;
use crate::formats::{DecodeReport, EventReader, ReadError, ReadOptions};
use crate::infer::{Model, ModelError};
use crate::slicer::{Slicer, SlicerConfig, SlicerStats};
use crate::track::{Tracker, TrackerParams, TrackerStats};

/// Settings of a replay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReplayConfig {
    /// Which windows become frames.
    pub slicer: SlicerConfig,
    /// Matching, estimation and keyframes.
    pub tracker: TrackerParams,
    /// Ring-buffer capacity, events.
    pub ring_events: usize,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self { slicer: SlicerConfig::default(), tracker: TrackerParams::default(), ring_events: 4 << 20 }
    }
}

/// A match as the tracker used it: keypoint `i` of the earlier frame (the previous frame
/// or the keyframe) is at `(x, y)` in this one, where this frame's keypoint `j` lies,
/// moved by the match refinement when that is on.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FrameMatch {
    /// Keypoint index in the earlier frame.
    pub i: u32,
    /// Keypoint index in this frame.
    pub j: u32,
    /// Where the match lies in this frame, pixels (the homography is fitted to these).
    pub x: f32,
    /// Where the match lies in this frame, pixels.
    pub y: f32,
    /// Whether the homography keeps it as an inlier (false without a homography).
    pub inlier: bool,
}

impl FrameMatch {
    /// The matches of a tracker pair.
    fn all_of(pair: &Option<crate::features::pair::PairResult>) -> Vec<FrameMatch> {
        let Some(pair) = pair else { return Vec::new() };
        let inliers = pair.homography.as_ref().ok().map(|h| &h.inliers);
        pair.matches
            .iter()
            .zip(&pair.points_b)
            .enumerate()
            .map(|(k, (m, q))| FrameMatch {
                i: m.i as u32,
                j: m.j as u32,
                x: q[0] as f32,
                y: q[1] as f32,
                inlier: inliers.is_some_and(|v| v[k]),
            })
            .collect()
    }
}

/// What one frame gave.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameResult {
    /// The frame's window.
    pub window: Window,
    /// Events in it.
    pub events: usize,
    /// Keypoints, strongest first.
    pub keypoints: Vec<Keypoint>,
    /// Track id of each keypoint.
    pub track_ids: Vec<u64>,
    /// Homography from the previous frame's pixels to this frame's, if estimated.
    pub homography_to_previous: Option<[[f64; 3]; 3]>,
    /// Its inliers (0 without one).
    pub inliers_to_previous: usize,
    /// Homography from the keyframe's pixels to this frame's, if estimated.
    pub homography_to_keyframe: Option<[[f64; 3]; 3]>,
    /// The keyframe's window end.
    pub keyframe_t_us: i64,
    /// The matches to the previous frame.
    pub matches_to_previous: Vec<FrameMatch>,
    /// The matches to the keyframe (the same as to the previous frame when that is the
    /// keyframe).
    pub matches_to_keyframe: Vec<FrameMatch>,
}

impl FrameResult {
    /// Adds a frame's features to `tracker` and gathers what it gave.
    pub fn track(
        tracker: &mut Tracker,
        window: Window,
        events: usize,
        features: crate::features::pair::Features,
    ) -> Self {
        let keypoints = features.keypoints.clone();
        let update = tracker.update(window.t1_us, features);
        let estimate = |p: &Option<crate::features::pair::PairResult>| {
            p.as_ref().and_then(|p| p.homography.as_ref().ok()).map(|h| (h.homography.0, h.inlier_count))
        };
        let (previous, keyframe) = (estimate(&update.to_previous), estimate(&update.to_keyframe));
        Self {
            window,
            events,
            keypoints,
            track_ids: update.track_ids,
            homography_to_previous: previous.map(|x| x.0),
            inliers_to_previous: previous.map_or(0, |x| x.1),
            homography_to_keyframe: keyframe.map(|x| x.0),
            keyframe_t_us: update.keyframe_t_us,
            matches_to_previous: FrameMatch::all_of(&update.to_previous),
            matches_to_keyframe: FrameMatch::all_of(&update.to_keyframe),
        }
    }
}

/// Counters of a replay.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ReplayStats {
    /// The ring buffer's counters.
    pub ring: RingStats,
    /// The slicer's counters.
    pub slicer: SlicerStats,
    /// The tracker's counters.
    pub tracker: TrackerStats,
    /// What the reader repaired or skipped (by kind: e.g. MCAP packets of an encoding
    /// it does not decode), so that nothing is lost silently.
    pub decode: DecodeReport,
}

/// Why a replay stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The model failed.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The sink failed.
    #[error("{0}")]
    Sink(String),
    /// The file gives no sensor size.
    #[error("{0}: no sensor size in the file; give one in the read options")]
    NoSensor(std::path::PathBuf),
    /// Nothing in the file decoded to an event.
    #[error("{}: no events decoded{}", path.display(), report.losses_note())]
    NoEvents {
        /// The file.
        path: std::path::PathBuf,
        /// What was skipped instead.
        report: DecodeReport,
    },
}

/// Replays `path` through the chain, handing each frame's result (and its window's
/// events) to `sink`; a sink error stops the replay and is returned.
pub fn replay(
    path: &Path,
    read: &ReadOptions,
    model: &mut Model,
    config: &ReplayConfig,
    mut sink: impl FnMut(FrameResult, &EventBatch) -> Result<(), String>,
) -> Result<ReplayStats, ReplayError> {
    let mut reader = EventReader::open(path, read)?;
    let sensor = reader.sensor().ok_or_else(|| ReplayError::NoSensor(path.to_path_buf()))?;
    let ring = EventRing::new(config.ring_events);
    let mut slicer = Slicer::new(config.slicer);
    let mut tracker = Tracker::new(config.tracker);
    let (mut batch, mut window_events) = (EventBatch::default(), EventBatch::default());
    let mut gray = GrayFrame::zeros(sensor);
    let input = model.info().input;
    while reader.next_batch(&mut batch)? {
        // One event clock at a time, sliced before a reset discards it.
        let flow = ring.append_each_clock(&batch, |change| -> ControlFlow<ReplayError> {
            if let Some(t_us) = change.restart_at_us() {
                // A new event clock (a log restarted, a camera reset): its frames are
                // unrelated to the ones before.
                tracing::warn!(source = %path.display(), t_us, "the event clock went back or jumped ahead; slicing and tracking start again");
                slicer.restart_at(t_us);
                tracker.restart();
            }
            let newest = ring.newest_t_us().unwrap_or(i64::MIN);
            while let Some(window) = slicer.next_frame(&ring, newest, &mut window_events) {
                input.encode_into(&window_events, 0..window_events.len(), window, &mut gray);
                let features = match extract(model, &gray, &config.tracker.pair) {
                    Ok((features, _)) => features,
                    Err(e) => return ControlFlow::Break(e.into()),
                };
                let result = FrameResult::track(&mut tracker, window, window_events.len(), features);
                if let Err(e) = sink(result, &window_events) {
                    return ControlFlow::Break(ReplayError::Sink(e));
                }
            }
            ControlFlow::Continue(())
        });
        if let ControlFlow::Break(e) = flow {
            return Err(e);
        }
    }
    let (ring, decode) = (ring.stats(), reader.report());
    if ring.appended == 0 {
        return Err(ReplayError::NoEvents { path: path.to_path_buf(), report: decode });
    }
    Ok(ReplayStats { ring, slicer: slicer.stats(), tracker: tracker.stats(), decode })
}
