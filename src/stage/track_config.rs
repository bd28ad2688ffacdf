//! The `[tracker]` section of the daemon's configuration: what a user sets, checked, and
//! turned into the [`Tracker`](super::track::Tracker)'s [`TrackerParams`].

use super::carry::GivenPoints;
use super::track::{GUIDED_RADIUS_PX, MIN_KEYFRAME_INLIER_SHARE, TrackerParams};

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
    /// A CSV of points to follow (`x,y` a line, pixels; [`crate::formats::points`]):
    /// each becomes a track of its own in `features.tracks`, with its index there.
    pub points: Option<std::path::PathBuf>,
    /// The sensor time from which `points` are followed (the first frame at or after
    /// it), µs.
    pub points_start_us: i64,
}

impl TrackerSection {
    /// The points to follow, read from `points`.
    pub fn given_points(&self) -> Result<Option<GivenPoints>, crate::formats::points::PointsError> {
        let Some(path) = &self.points else { return Ok(None) };
        let points = crate::formats::points::read_points_csv(path)?;
        Ok(Some(GivenPoints { start_us: self.points_start_us, points }))
    }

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
            points: None,
            points_start_us: i64::MIN,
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
