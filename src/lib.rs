//! EventPoint: learned interest points for event cameras, from raw events to features.
//!
//! The modules follow the data path: [`formats`] (file readers and writers) →
//! [`buffer`] (the daemon's ring buffer) → [`encode`] (Tencode and other frames) →
//! [`features`] (keypoints, descriptors, matching) → [`geometry`] (homographies), with
//! [`sim`] (the event simulator that provides ground truth), [`dataset`] (training
//! samples from it) and [`eval`] (protocols with ground truth) beside them; [`charts`]
//! draws what evaluation and training report.

// `!(x > limit)` is how the code rejects NaN together with small values; the
// `partial_cmp` spelling clippy suggests reads worse.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod buffer;
pub mod charts;
pub mod daemon;
pub mod dataset;
pub mod encode;
pub mod eval;
pub mod events;
pub mod features;
mod filter;
pub mod formats;
pub mod geometry;
pub mod infer;
pub mod pipeline;
pub mod publish;
pub mod queue;
pub mod rng;
pub mod sim;
pub mod simd;
pub mod slicer;
pub mod stats;
pub mod track;
#[cfg(feature = "train")]
pub mod train;
pub mod viz;

pub use events::{Event, EventBatch, SensorSize};
