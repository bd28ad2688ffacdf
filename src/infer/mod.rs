//! Inference: ONNX Runtime sessions running the EventPoint model contract.
//!
//! - [`architecture`]: the paper's network (Table 1) as an ONNX graph;
//! - [`runtime`]: finding the ONNX Runtime library and the one environment per process;
//! - [`model`]: loading a model, checking its contract and metadata, running frames;
//! - [`onnx`]: a small ONNX writer (test models with known responses, exports);
//! - [`probe`]: a hand-built model with a known response, for end-to-end checks.

pub mod architecture;
pub mod model;
pub mod onnx;
pub mod probe;
pub mod runtime;

pub use model::{Model, ModelError, ModelInfo, NetOutput, SessionOptions};
