//! Distillation: a trained model (the teacher) supplies the targets of stages with
//! `labels = "teacher"`, so that a cheaper architecture (e.g. the strided stem) learns to
//! give the teacher's keypoints and descriptors without the teacher's training schedule.

use std::path::Path;

use anyhow::Context;
use burn::tensor::{Device, Tensor};

use super::config::DistillConfig;
use super::net::{EventPointNet, NetOutput};
use crate::infer::architecture::{Architecture, LayerWeights};
use crate::infer::onnx::read_float_initializers;

/// The teacher net, run without gradients.
pub struct Teacher {
    /// Its shape, read from its weights.
    pub architecture: Architecture,
    /// Its weights, in [`Architecture::layers`] order.
    pub weights: LayerWeights,
    net: EventPointNet,
}

/// What the teacher gives for a batch, on the training device.
pub struct TeacherTargets {
    /// Detector logits [N, 65, H/8, W/8].
    pub semi: Tensor<4>,
    /// Descriptors [N, D, H/8, W/8].
    pub desc: Tensor<4>,
    /// The first block's output [N, C1, H/2, W/2].
    pub stem: Tensor<4>,
}

impl Teacher {
    /// Loads the ONNX model at `path` (one this project exported).
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("reading the teacher {}", path.display()))?;
        let initializers = read_float_initializers(&bytes).with_context(|| format!("{}", path.display()))?;
        let (architecture, weights) = Architecture::from_initializers(&initializers)
            .map_err(|e| anyhow::anyhow!("{}: not an EventPoint model: {e}", path.display()))?;
        let net = EventPointNet::from_weights(&architecture, &weights, &Device::flex());
        Ok(Self { architecture, weights, net })
    }

    /// The teacher's outputs on `images` (any device), moved to `images`' device.
    pub fn targets(&self, images: &Tensor<4>) -> TeacherTargets {
        let device = images.device();
        let input = Tensor::<4>::from_data(images.to_data(), &Device::flex());
        let (NetOutput { semi, desc }, stem) = self.net.forward_with_stem(input);
        let to = |t: Tensor<4>| Tensor::<4>::from_data(t.into_data(), &device);
        TeacherTargets { semi: to(semi), desc: to(desc), stem: to(stem) }
    }

    /// Initial weights of a student of `arch`: the seed's He-normal weights, with every
    /// layer whose shape matches the teacher's taken from the teacher when `config` says so.
    pub fn student_weights(&self, arch: &Architecture, seed: u64, config: &DistillConfig) -> LayerWeights {
        let mut weights = arch.he_weights(seed);
        if config.init_from_teacher {
            let teacher_layers = self.architecture.layers();
            for (n, layer) in arch.layers().iter().enumerate() {
                if teacher_layers.get(n) == Some(layer) {
                    weights[n] = self.weights[n].clone();
                }
            }
        }
        weights
    }
}

/// The distillation losses of one batch: squared error of the detector logits, 1 − cosine
/// of the descriptors (both unit length) averaged over cells, squared error of the first
/// block's output; and the weighted sum of the three.
pub fn distill_loss(
    student: &NetOutput,
    student_stem: Tensor<4>,
    targets: &TeacherTargets,
    [detector_weight, descriptor_weight, stem_weight]: [f64; 3],
) -> (Tensor<1>, [f64; 3]) {
    let squared_error = |a: Tensor<4>, b: Tensor<4>| {
        let d = a.sub(b);
        d.clone().mul(d).mean()
    };
    let detector = squared_error(student.semi.clone(), targets.semi.clone());
    let descriptor = student.desc.clone().mul(targets.desc.clone()).sum_dim(1).mean().neg().add_scalar(1.0);
    let stem = squared_error(student_stem, targets.stem.clone());
    let value = |t: &Tensor<1>| t.clone().into_scalar::<f32>() as f64;
    let parts = [value(&detector), value(&descriptor), value(&stem)];
    let total = detector
        .mul_scalar(detector_weight)
        .add(descriptor.mul_scalar(descriptor_weight))
        .add(stem.mul_scalar(stem_weight));
    (total, parts)
}
