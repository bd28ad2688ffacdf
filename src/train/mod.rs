//! Self-supervised training of EventPoint with burn on the CPU (`flex` backend), behind
//! the cargo feature `train`: the net ([`net`]), the paper's losses ([`loss`]), batches and
//! pseudo-labels from the simulator ([`batch`]), the configuration ([`config`]), the loop
//! with checkpoints and resume ([`trainer`]), distillation from a trained model ([`distill`]), the loss curve ([`crate::draw::charts::loss_svg`]) and the ONNX
//! export ([`export`]).

pub mod batch;
pub mod config;
pub mod dataset;
pub mod distill;
pub mod export;
pub mod loss;
pub mod net;
pub mod trainer;

/// burn itself, for callers that hold its tensors and modules.
pub use burn;
pub use config::TrainConfig;
pub use net::EventPointNet;
pub use trainer::{TrainOptions, TrainSummary, export_checkpoint, train};
