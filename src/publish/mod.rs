//! Sinks: where results go. [`mcap_recorder`] writes MCAP logs that Foxglove opens;
//! `zenoh_publisher` (cargo feature `zenoh`) publishes them under
//! `eventpoint/<camera>/{features,homography,stats}`. Both carry the same versioned
//! JSON messages, made here.

pub mod mcap_recorder;
pub mod wire;
#[cfg(feature = "zenoh")]
pub mod zenoh_publisher;

use serde_json::{Value, json};

use crate::pipeline::FrameResult;

/// Version of the `eventpoint.Features` and `eventpoint.Homography` messages.
pub const FEATURES_VERSION: u32 = 1;

/// The `eventpoint.Features` message of one frame: keypoints `[x, y, score]`, track
/// ids, and the homographies to the previous frame and the keyframe.
pub fn features_message(camera: &str, result: &FrameResult) -> Value {
    json!({
        "version": FEATURES_VERSION, "camera": camera, "t0_us": result.window.t0_us, "t1_us": result.window.t1_us,
        "events": result.events, "keypoints": result.keypoints.iter().map(|k| [k.x, k.y, k.score]).collect::<Vec<_>>(),
        "track_ids": result.track_ids, "homography_to_previous": result.homography_to_previous,
        "inliers_to_previous": result.inliers_to_previous, "homography_to_keyframe": result.homography_to_keyframe,
        "keyframe_t_us": result.keyframe_t_us,
    })
}

/// The `eventpoint.Homography` message of one frame (frame pixels of the previous frame
/// and of the keyframe mapped to this frame's; `null` where none was found).
pub fn homography_message(camera: &str, result: &FrameResult) -> Value {
    json!({
        "version": FEATURES_VERSION, "camera": camera, "t_us": result.window.t1_us,
        "to_previous": result.homography_to_previous, "inliers_to_previous": result.inliers_to_previous,
        "to_keyframe": result.homography_to_keyframe, "keyframe_t_us": result.keyframe_t_us,
    })
}
