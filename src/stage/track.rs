//! Frame-to-frame tracking, the daemon's geometry stage: each frame's features are
//! matched to the previous frame and to a keyframe, homographies are estimated, and
//! keypoints keep a track id while they are matched from frame to frame.
//!
//! A keypoint inherits the id of the previous-frame keypoint it matches (an inlier of
//! the previous-frame homography when there is one, any mutual match otherwise); others
//! start new tracks. The keyframe is replaced by the current frame when its homography
//! fails or keeps fewer than `min_keyframe_inliers` inliers, or fewer than
//! `min_keyframe_inlier_share` of the previous-frame pair's.
//!
//! With `guided_radius_px`, both pairs are matched where the motion so far predicts
//! ([`match_pair_guided`]): the previous frame by the last frame-to-frame homography
//! (constant velocity), the keyframe by that step after the keyframe's last homography.
//! A guided pair that keeps fewer than `min_keyframe_inliers` inliers (the prediction
//! was wrong: a jolt, a dropped frame) is matched again over the whole frame.

use serde::Serialize;

use crate::features::pair::{Features, PairParams, PairResult, match_pair, match_pair_guided};
use crate::geometry::Homography;

/// Tracker settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerParams {
    /// Matching and estimation.
    pub pair: PairParams,
    /// Fewest keyframe inliers before the keyframe is replaced (and fewest inliers of a
    /// guided pair before it is matched again over the whole frame).
    pub min_keyframe_inliers: usize,
    /// How far from its predicted position a match may lie, pixels (0: no guided
    /// matching, every pair over the whole frame).
    pub guided_radius_px: f32,
    /// The keyframe is also replaced when its pair keeps fewer inliers than this share
    /// of the previous-frame pair's: a keyframe seen that much worse than the last frame
    /// gives a homography too loose to publish.
    pub min_keyframe_inlier_share: f32,
}

/// [`TrackerParams::min_keyframe_inlier_share`] by default.
pub const MIN_KEYFRAME_INLIER_SHARE: f32 = 0.5;

/// [`TrackerParams::guided_radius_px`] by default: at 700 px/s a constant-velocity
/// prediction 50 ms ahead is off by up to about 10 px where the motion turns.
pub const GUIDED_RADIUS_PX: f32 = 24.0;

impl Default for TrackerParams {
    /// The daemon's defaults: match refinement on (about 4 ms a pair of 1000 matches
    /// with AVX2), which with the shipped strided-stem model fits 20 frames/s at 640×480
    /// on a 2-core machine (README, Performance), and guided matching.
    fn default() -> Self {
        Self {
            pair: PairParams::default(),
            min_keyframe_inliers: 20,
            guided_radius_px: GUIDED_RADIUS_PX,
            min_keyframe_inlier_share: MIN_KEYFRAME_INLIER_SHARE,
        }
    }
}

/// A frame as the tracker keeps it.
#[derive(Clone, Debug)]
struct TrackedFrame {
    t_us: i64,
    features: Features,
    track_ids: Vec<u64>,
}

/// What one frame gave.
#[derive(Clone, Debug)]
pub struct TrackUpdate {
    /// The frame's time (its window's end), microseconds.
    pub t_us: i64,
    /// Track id of each keypoint, in keypoint order.
    pub track_ids: Vec<u64>,
    /// Matches and homography to the previous frame (`None` for the first frame).
    pub to_previous: Option<PairResult>,
    /// Matches and homography to the keyframe (`None` when this frame is the first).
    pub to_keyframe: Option<PairResult>,
    /// Time of the keyframe used.
    pub keyframe_t_us: i64,
    /// Whether this frame became the new keyframe.
    pub new_keyframe: bool,
}

/// Counters of a tracker.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct TrackerStats {
    /// Frames seen.
    pub frames: u64,
    /// Tracks started.
    pub tracks_started: u64,
    /// Keyframe replacements.
    pub keyframes: u64,
}

/// Tracks features across frames.
#[derive(Default)]
pub struct Tracker {
    params: TrackerParams,
    previous: Option<TrackedFrame>,
    keyframe: Option<TrackedFrame>,
    /// The last frame-to-previous homography: the constant-velocity prediction.
    step: Option<Homography>,
    /// The keyframe's homography to the previous frame.
    keyframe_to_previous: Option<Homography>,
    next_id: u64,
    stats: TrackerStats,
}

impl Tracker {
    /// A tracker with `params`.
    pub fn new(params: TrackerParams) -> Self {
        Self { params, ..Self::default() }
    }

    /// Counters so far.
    pub fn stats(&self) -> TrackerStats {
        self.stats
    }

    /// Forgets the previous frame, the keyframe and the motion, keeping the counters and
    /// track ids counting: the next frame is of a new event clock, unrelated to them.
    pub fn restart(&mut self) {
        *self = Self { params: self.params, next_id: self.next_id, stats: self.stats, ..Self::default() };
    }

    /// Adds the frame of time `t_us`.
    pub fn update(&mut self, t_us: i64, features: Features) -> TrackUpdate {
        self.stats.frames += 1;
        let (p, radius, min_inliers) =
            (&self.params.pair, self.params.guided_radius_px, self.params.min_keyframe_inliers);
        let current = &features;
        let pair_with = |earlier: &Features, prediction: Option<Homography>| match prediction.filter(|_| radius > 0.0) {
            Some(predicted) => {
                let guided = match_pair_guided(earlier, current, p, &predicted, radius);
                if guided.homography.as_ref().is_ok_and(|h| h.inlier_count >= min_inliers) {
                    guided
                } else {
                    match_pair(earlier, current, p)
                }
            }
            None => match_pair(earlier, current, p),
        };
        let (pair_with, step) = (&pair_with, self.step);
        let keyed_prediction = self.step.zip(self.keyframe_to_previous).map(|(s, k)| s.compose(&k));
        let (to_previous, to_keyframe) = match (&self.previous, &self.keyframe) {
            (None, _) => (None, None),
            // Right after a keyframe change the keyframe is the previous frame: match once.
            (Some(prev), Some(key)) if key.t_us == prev.t_us => {
                let pair = pair_with(&prev.features, step);
                (Some(pair.clone()), Some(pair))
            }
            // Two independent pairs: the keyframe's on a second thread, so the frame's
            // latency is the slower of the two rather than their sum.
            (Some(prev), key) => std::thread::scope(|scope| {
                let keyed = key.as_ref().map(|key| scope.spawn(move || pair_with(&key.features, keyed_prediction)));
                let to_previous = pair_with(&prev.features, step);
                (Some(to_previous), keyed.map(|h| h.join().expect("keyframe matching thread")))
            }),
        };
        let estimate =
            |pair: &Option<PairResult>| pair.as_ref().and_then(|p| p.homography.as_ref().ok()).map(|h| h.homography);
        self.step = estimate(&to_previous);
        let mut track_ids = vec![u64::MAX; features.keypoints.len()];
        if let (Some(prev), Some(pair)) = (&self.previous, &to_previous) {
            for (k, m) in pair.matches.iter().enumerate() {
                let kept = pair.homography.as_ref().map_or(true, |h| h.inliers[k]);
                if kept {
                    track_ids[m.j] = prev.track_ids[m.i];
                }
            }
        }
        for id in track_ids.iter_mut().filter(|id| **id == u64::MAX) {
            *id = self.next_id;
            self.next_id += 1;
            self.stats.tracks_started += 1;
        }
        let inliers = |pair: &Option<PairResult>| {
            pair.as_ref().and_then(|p| p.homography.as_ref().ok()).map_or(0, |h| h.inlier_count)
        };
        let needed = self
            .params
            .min_keyframe_inliers
            .max((self.params.min_keyframe_inlier_share * inliers(&to_previous) as f32).ceil() as usize);
        let keyframe_ok = to_keyframe.is_some() && inliers(&to_keyframe) >= needed;
        let frame = TrackedFrame { t_us, features, track_ids: track_ids.clone() };
        let new_keyframe = !keyframe_ok;
        let keyframe_t_us = if new_keyframe { t_us } else { self.keyframe.as_ref().map_or(t_us, |k| k.t_us) };
        if new_keyframe {
            self.keyframe = Some(frame.clone());
            self.stats.keyframes += 1;
        }
        // A new keyframe is this frame, the previous one of the next: matched once then.
        self.keyframe_to_previous = if new_keyframe { None } else { estimate(&to_keyframe) };
        self.previous = Some(frame);
        TrackUpdate { t_us, track_ids, to_previous, to_keyframe, keyframe_t_us, new_keyframe }
    }
}

/// Largest `tracker.guided_radius_px`: past this a prediction constrains little.
const MAX_GUIDED_RADIUS_PX: usize = 256;

/// `[tracker]`.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerSection {
    /// Fewest keyframe inliers before the keyframe is replaced.
    pub min_keyframe_inliers: usize,
    /// The keyframe is also replaced when it keeps fewer inliers than this percentage of
    /// the previous-frame pair's.
    pub min_keyframe_inlier_percent: usize,
    /// Keypoints kept per frame, strongest first (0: all): matching cost grows with
    /// the square of the count.
    pub max_keypoints: usize,
    /// Whether matches are refined on the frames' patches before estimation
    /// ([`crate::features::refine`]).
    pub refine: bool,
    /// Half the side of the refinement's patches, pixels of the level compared (the
    /// search runs at half resolution, the last sub-pixel step at full).
    pub refine_patch_radius: usize,
    /// Farthest refinement moves a match along each axis, half-resolution pixels
    /// (twice that in frame pixels).
    pub refine_search_radius: usize,
    /// How far from where the motion so far predicts a match may lie, pixels (0: every
    /// pair matched over the whole frame); see [`crate::stage::track`].
    pub guided_radius_px: usize,
}

impl TrackerSection {
    /// The refinement settings, `None` when off.
    pub fn refine_params(&self) -> Option<crate::features::RefineParams> {
        self.refine.then_some(crate::features::RefineParams {
            patch_radius: self.refine_patch_radius,
            search_radius: self.refine_search_radius,
        })
    }
}

impl Default for TrackerSection {
    fn default() -> Self {
        let refine = crate::features::RefineParams::default();
        Self {
            min_keyframe_inliers: 20,
            min_keyframe_inlier_percent: (MIN_KEYFRAME_INLIER_SHARE * 100.0).round() as usize,
            max_keypoints: 1000,
            // On: what lifts the learned features above classical ones; with the shipped
            // strided-stem model it fits beside inference at 20 frames/s on 2 AVX2 cores.
            refine: true,
            refine_patch_radius: refine.patch_radius,
            refine_search_radius: refine.search_radius,
            guided_radius_px: GUIDED_RADIUS_PX as usize,
        }
    }
}

impl TrackerSection {
    /// Checks every value, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        if self.refine_patch_radius == 0 {
            return Err("tracker.refine_patch_radius must be at least 1".into());
        }
        if self.min_keyframe_inlier_percent > 100 {
            return Err(format!(
                "tracker.min_keyframe_inlier_percent = {} must be at most 100",
                self.min_keyframe_inlier_percent
            ));
        }
        if self.guided_radius_px > MAX_GUIDED_RADIUS_PX {
            return Err(format!(
                "tracker.guided_radius_px = {} must be at most {MAX_GUIDED_RADIUS_PX} (0 turns guided matching off)",
                self.guided_radius_px
            ));
        }
        let max_search = crate::features::refine::MAX_SEARCH_RADIUS;
        if self.refine_search_radius > max_search {
            return Err(format!(
                "tracker.refine_search_radius = {} must be at most {max_search}",
                self.refine_search_radius
            ));
        }
        Ok(())
    }

    /// The tracker's settings for frames of the model described by `model`.
    pub fn params(&self, model: &crate::infer::ModelInfo) -> TrackerParams {
        let mut pair = crate::features::pair::PairParams::for_model(model);
        pair.detector.top_k = (self.max_keypoints > 0).then_some(self.max_keypoints);
        pair.refine = self.refine_params();
        TrackerParams {
            pair,
            min_keyframe_inliers: self.min_keyframe_inliers,
            guided_radius_px: self.guided_radius_px as f32,
            min_keyframe_inlier_share: self.min_keyframe_inlier_percent as f32 / 100.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::Keypoint;
    use crate::features::matching::{Descriptors, FloatDescriptors};
    use ndarray::Array2;

    /// Features of 30 points with distinct descriptors, moved by `(dx, dy)`, of which
    /// the first `drop` are missing.
    fn frame(dx: f32, dy: f32, drop: usize) -> Features {
        let pts: Vec<(f32, f32)> =
            (0..30).map(|i| ((i * 37 % 200) as f32 + 10.0, (i * 53 % 150) as f32 + 10.0)).collect();
        let keep: Vec<usize> = (drop..30).collect();
        let keypoints = keep.iter().map(|&i| Keypoint { x: pts[i].0 + dx, y: pts[i].1 + dy, score: 1.0 }).collect();
        let mut d = Array2::<f32>::zeros((keep.len(), 32));
        for (r, &i) in keep.iter().enumerate() {
            d[[r, i]] = 1.0;
        }
        Features { keypoints, descriptors: Descriptors::Float(FloatDescriptors::new(d)), patches: None }
    }

    #[test]
    fn ids_follow_keypoints_and_keyframes_change_when_support_is_lost() {
        let mut t = Tracker::new(TrackerParams::default());
        let first = t.update(0, frame(0.0, 0.0, 0));
        assert!(first.new_keyframe && first.to_previous.is_none());
        let second = t.update(10_000, frame(3.0, 1.0, 5));
        // The 25 remaining points keep the ids they had (ids 5..30).
        assert_eq!(second.track_ids, (5..30).collect::<Vec<u64>>());
        assert!(!second.new_keyframe, "25 inliers to the keyframe");
        let h = second.to_previous.unwrap().homography.unwrap();
        assert!((h.homography.0[0][2] - 3.0).abs() < 1e-6);
        // Most points gone: the keyframe is replaced.
        let third = t.update(20_000, frame(6.0, 2.0, 20));
        assert!(third.new_keyframe);
        assert_eq!(third.keyframe_t_us, 20_000);
        assert_eq!(t.stats(), TrackerStats { frames: 3, tracks_started: 30, keyframes: 2 });
    }
}
