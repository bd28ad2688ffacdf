//! EventPoint: learned interest points for event cameras, from raw events to features.
//!
//! The modules follow the data path: [`formats`] (file readers and writers) and
//! [`source`] (where the daemon's events come from) → [`stage`] (ring buffer, slicer,
//! inference, tracker: the one processing chain) over [`encode`] (Tencode and other
//! frames), [`infer`] (the model), [`features`] (keypoints, descriptors, matching) and
//! [`geometry`] (homographies) → [`sink`] (zenoh, MCAP, stats: where results go, as typed
//! messages); [`daemon`] wires them from its config. Below them all, [`runtime`]: what
//! the process gives every component (the stop signal, the zenoh session). Beside them: [`sim`] (the event
//! simulator that provides ground truth), [`train`] (training samples from it, and the
//! training) and [`eval`] (protocols with ground truth); [`draw`] makes the pictures and
//! charts that matching, evaluation and training report.

// `!(x > limit)` is how the code rejects NaN together with small values; the
// `partial_cmp` spelling clippy suggests reads worse.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod daemon;
pub mod draw;
pub mod encode;
pub mod eval;
pub mod events;
pub mod features;
pub mod filter;
pub mod formats;
pub mod geometry;
pub mod infer;
pub mod rng;
pub mod runtime;
pub mod sim;
pub mod sink;
pub mod source;
pub mod stage;
#[cfg(feature = "train")]
pub mod train;

pub use events::{Event, EventBatch, SensorSize};
