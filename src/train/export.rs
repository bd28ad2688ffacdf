//! The trained net as an ONNX model of the inference contract ([`crate::infer::model`]),
//! written by the project's own graph writer ([`crate::infer::architecture::Architecture::onnx`]).

use super::config::TrainConfig;
use super::net::EventPointNet;
use crate::infer::model::META_DETECTION_THRESHOLD;

/// The ONNX bytes of `net`, with the contract's metadata, the window and detector
/// threshold of `config`, and what it was trained with.
pub fn onnx_bytes(net: &EventPointNet, config: &TrainConfig, step: usize) -> Vec<u8> {
    let stages: Vec<String> = config.stages.iter().map(|s| format!("{} {}", s.name, s.steps)).collect();
    config.model.onnx_with_metadata(
        &net.weights(),
        config.data.representation,
        config.export_window_us,
        &[
            (META_DETECTION_THRESHOLD, config.export_detection_threshold.to_string()),
            ("eventpoint.training", format!("seed {}, step {step}; stages: {}", config.seed, stages.join(", "))),
            ("eventpoint.architecture", config.model.describe()),
        ],
    )
}
