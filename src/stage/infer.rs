//! The inference stage: workers, each with its own ONNX Runtime session, take frames
//! from the frame queue and hand their features on; [`InOrder`] gives them back to the
//! tracker in frame order, whatever order they finished in, skipping frames the queue
//! dropped.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use crossbeam_channel::Sender;

use super::chain::{FeatureExtractor, Frame};
use super::queue::{DroppedFrames, FrameReceiver, Overload};
use crate::features::pair::Features;
use crate::infer::ModelError;
use crate::runtime::Shutdown;
use crate::stage::timing::StageTiming;

/// `[inference]`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InferenceSection {
    /// The ONNX model (absent: the shipped one, built into the binary).
    pub model: Option<PathBuf>,
    /// ONNX Runtime intra-op threads of each worker (0: every core).
    pub threads: usize,
    /// Inference workers, each with its own session; results reach the tracker in frame
    /// order whatever order they finish in.
    pub workers: usize,
    /// Let ONNX Runtime's threads spin between operators and frames: lower and steadier
    /// inference latency, for CPU time the other stages could have used.
    pub spinning: bool,
    /// How much of the stream may wait for inference, ms of windows: the frame queue holds
    /// this long a run of the slicer's windows ([`Self::queue_capacity`]), so a stall of
    /// the model shorter than this drops nothing whatever the frame period.
    pub queue_ms: f64,
    /// Overload policy.
    pub overload: Overload,
    /// The largest frame the model runs on, megapixels: a larger sensor's events are
    /// binned by a power of two until their frame fits (1280×720 → 640×360), and the
    /// keypoints put back on the sensor's grid (0: never binned).
    pub max_input_megapixels: f64,
}

/// [`InferenceSection::queue_ms`] by default: two frames at the default 50 ms period, four
/// at 25 ms, a bound on the lag a saturated model adds.
pub const DEFAULT_QUEUE_MS: f64 = 100.0;

/// The most frames the queue holds however short the windows' tick: each carries its
/// window's events, so this bounds the queue's memory.
pub const MAX_QUEUE_FRAMES: usize = 32;

/// [`InferenceSection::max_input_megapixels`] by default: 640×480 (0.31 MP) runs whole,
/// 1280×720 (0.92 MP) binned 2×2, at a quarter of the model's time.
pub const DEFAULT_MAX_INPUT_MEGAPIXELS: f64 = 0.5;

impl Default for InferenceSection {
    fn default() -> Self {
        Self {
            model: None,
            threads: 0,
            workers: 1,
            spinning: false,
            queue_ms: DEFAULT_QUEUE_MS,
            overload: Overload::DropOldest,
            max_input_megapixels: DEFAULT_MAX_INPUT_MEGAPIXELS,
        }
    }
}

impl InferenceSection {
    /// Checks every value, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        if self.model.as_ref().is_some_and(|m| m.as_os_str().is_empty()) {
            return Err("inference.model is empty: name a model file, or leave the key out for the built-in one".into());
        }
        if !(self.queue_ms.is_finite() && self.queue_ms >= 0.0) {
            return Err(format!("inference.queue_ms = {} must be 0 (one frame) or more", self.queue_ms));
        }
        if self.workers == 0 {
            return Err("inference.workers must be at least 1".into());
        }
        if !(self.max_input_megapixels.is_finite() && self.max_input_megapixels >= 0.0) {
            return Err(format!(
                "inference.max_input_megapixels = {} must be 0 (never bin) or more",
                self.max_input_megapixels
            ));
        }
        Ok(())
    }

    /// Frames the queue holds when the slicer hands on a window every `tick_us`: `queue_ms`
    /// of them, at least one, at most [`MAX_QUEUE_FRAMES`].
    pub fn queue_capacity(&self, tick_us: i64) -> usize {
        let frames = (self.queue_ms * 1e3 / tick_us.max(1) as f64).round();
        (frames as usize).clamp(1, MAX_QUEUE_FRAMES)
    }

    /// The model, loaded once per worker (the built-in one when `model` is absent).
    pub fn load_models(&self) -> Result<Vec<crate::infer::Model>, ModelError> {
        let options = crate::infer::SessionOptions { intra_threads: self.threads, spinning: self.spinning };
        (0..self.workers)
            .map(|_| crate::infer::Model::load_or_shipped(self.model.as_deref(), options).map(|(model, _)| model))
            .collect()
    }
}

/// A worker's result for one frame.
pub struct Inferred {
    /// The frame.
    pub frame: Frame,
    /// Its keypoints and descriptors.
    pub features: Features,
    /// Its time so far (the tracker adds its own).
    pub timing: StageTiming,
}

/// One worker: frames from `frames` through `extractor` to `out`, until the queue ends or
/// the tracker has gone. A failing model triggers `shutdown`: one broken worker stops the
/// daemon rather than leave a gap.
pub fn run_worker(
    mut extractor: FeatureExtractor,
    frames: FrameReceiver,
    out: Sender<Inferred>,
    shutdown: &Shutdown,
) -> Result<(), ModelError> {
    while let Some(frame) = frames.recv() {
        let started = Instant::now();
        let (features, timing) = extractor.extract(&frame).inspect_err(|_| shutdown.trigger())?;
        let timing = StageTiming {
            source_ms: frame.events_made_at.map(|at| frame.made_at.saturating_duration_since(at).as_secs_f64() * 1e3),
            queue_wait_ms: (started - frame.made_at).as_secs_f64() * 1e3,
            encode_ms: timing.encode_ms,
            infer_ms: timing.extract.infer_ms,
            postprocess_ms: timing.extract.postprocess_ms,
            ..StageTiming::default()
        };
        if out.send(Inferred { frame, features, timing }).is_err() {
            break;
        }
    }
    Ok(())
}

/// Puts workers' results back in frame order: a finished frame waits for those before
/// it, unless the queue dropped them.
pub struct InOrder {
    pending: BTreeMap<u64, Inferred>,
    next_seq: u64,
    dropped: DroppedFrames,
}

impl InOrder {
    /// Ordering results of frames numbered from 0, skipping those in `dropped`.
    pub fn new(dropped: DroppedFrames) -> Self {
        Self { pending: BTreeMap::new(), next_seq: 0, dropped }
    }

    /// Takes `inferred` in and hands on, in order, every result now due.
    pub fn push(&mut self, inferred: Inferred, due: impl FnMut(Inferred)) {
        self.pending.insert(inferred.frame.seq, inferred);
        self.hand_on(due);
    }

    /// Hands on, in order, every result due now (a frame waited for may since have been
    /// dropped).
    pub fn hand_on(&mut self, mut due: impl FnMut(Inferred)) {
        loop {
            if let Some(inferred) = self.pending.remove(&self.next_seq) {
                due(inferred);
            } else if !self.dropped.take(self.next_seq) {
                break;
            }
            self.next_seq += 1;
        }
    }

    /// Whatever still waits (behind a frame a failed worker never finished), in order.
    pub fn rest(self) -> impl Iterator<Item = Inferred> {
        self.pending.into_values()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encode::Window;
    use crate::events::EventBatch;
    use crate::features::matching::Descriptors;

    fn inferred(seq: u64) -> Inferred {
        let frame = Frame {
            seq,
            published_seq: Some(seq),
            clock: 0,
            window: Window { t0_us: 0, t1_us: seq as i64 },
            stretched: false,
            events: EventBatch::default(),
            made_at: Instant::now(),
            events_made_at: None,
            ros_offset_ns: None,
        };
        let features = Features { keypoints: vec![], descriptors: Descriptors::Binary(vec![]), patches: None };
        Inferred { frame, features, timing: StageTiming::default() }
    }

    #[test]
    fn results_come_out_in_frame_order_past_dropped_frames() {
        let (tx, rx, dropped) = crate::stage::queue::frame_queue(1, Overload::DropOldest);
        // Frames 0 and 1 go in; 0 is dropped for 1 (a queue of one).
        for seq in 0..2 {
            assert!(tx.send(inferred(seq).frame));
        }
        assert_eq!(rx.recv().map(|f| f.seq), Some(1));
        assert_eq!(dropped.count(), 1);
        let mut order = InOrder::new(dropped);
        let mut out = Vec::new();
        // Workers finish 3 before 2, and 1 last.
        order.push(inferred(3), |i| out.push(i.frame.seq));
        order.push(inferred(2), |i| out.push(i.frame.seq));
        assert!(out.is_empty(), "frame 1 is still being inferred: {out:?}");
        order.push(inferred(1), |i| out.push(i.frame.seq));
        assert_eq!(out, vec![1, 2, 3], "0 was dropped, so nothing waits for it");
        order.push(inferred(5), |i| out.push(i.frame.seq));
        assert_eq!(order.rest().map(|i| i.frame.seq).collect::<Vec<_>>(), vec![5], "what a failed worker left");
    }

    #[test]
    fn the_queue_holds_a_time_not_a_count_of_frames() {
        let section = InferenceSection::default();
        assert_eq!(section.queue_capacity(50_000), 2, "the default period");
        assert_eq!(section.queue_capacity(25_000), 4, "frames twice as often: twice as many wait");
        assert_eq!(section.queue_capacity(1_000), MAX_QUEUE_FRAMES, "bounded memory");
        let one = InferenceSection { queue_ms: 0.0, ..section };
        assert_eq!(one.queue_capacity(50_000), 1, "never less than one frame");
        assert!(InferenceSection { queue_ms: -1.0, ..one }.validate().is_err());
    }
}
