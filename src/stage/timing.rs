//! Where each frame's time goes: every stage adds its part to the frame's
//! [`StageTiming`] on its way through, and the stats board summarizes them.

/// Where one frame's time went, ms.
#[derive(Clone, Copy, Debug, Default)]
pub struct StageTiming {
    /// From when the window's newest events were made to when the slicer cut it: how
    /// late the events reached the pipeline (`None` without real time: a replay as fast
    /// as it reads).
    pub source_ms: Option<f64>,
    /// From when the window's newest events were made to when its result went to the
    /// sinks: the frame's lag behind the sensor.
    pub lag_ms: Option<f64>,
    /// Waiting in the frame queue for a worker.
    pub queue_wait_ms: f64,
    /// The model's input from the window's events.
    pub encode_ms: f64,
    /// ONNX Runtime.
    pub infer_ms: f64,
    /// Keypoints and descriptors from the network outputs.
    pub postprocess_ms: f64,
    /// Matching, homographies and handing the result to the sinks.
    pub track_ms: f64,
    /// Of the tracking, the pair to the previous frame: matching, refining the matches,
    /// estimating the homography.
    pub match_ms: f64,
    /// See `match_ms`.
    pub refine_ms: f64,
    /// See `match_ms`.
    pub homography_ms: f64,
}
