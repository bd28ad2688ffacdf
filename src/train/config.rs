//! `config/train*.toml`: everything a training run depends on, validated before it starts
//! with errors that name the key.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::batch::AdaptationParams;
use super::loss::{FocalParams, HingeParams};
use crate::infer::architecture::Architecture;
use crate::train::dataset::SampleConfig;

/// A whole training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Seed of the initial weights, the samples and the pseudo-labels.
    pub seed: u64,
    /// Network shape.
    pub model: Architecture,
    /// Optimizer.
    pub optimizer: OptimizerConfig,
    /// Samples (triplet + partner) per step; each gives 4 frames.
    pub batch_size: usize,
    /// How samples look (crop, window ranges, motion, noise, textures).
    pub data: SampleConfig,
    /// Loss settings.
    pub loss: LossConfig,
    /// The stages, run in order.
    pub stages: Vec<StageConfig>,
    /// Steps between checkpoints (model, optimizer, ONNX export).
    pub checkpoint_every: usize,
    /// Validation: samples drawn from seeds no training step uses.
    pub validation: ValidationConfig,
    /// Window Δt written into the exported model's metadata, microseconds: the frames it
    /// is meant to be run on (the evaluation's 10 ms).
    pub export_window_us: i64,
    /// Detector threshold τ written into the exported model's metadata, which every tool
    /// applies by default: a net trained from scratch with the focal loss gives lower
    /// probabilities than SuperPoint's, so the paper's test τ = 0.015 keeps too few points.
    /// (Optional for checkpoints written before the key existed: the paper's 0.015.)
    #[serde(default = "paper_test_threshold")]
    pub export_detection_threshold: f32,
    /// A teacher for stages with `labels = "teacher"` (optional).
    #[serde(default)]
    pub distill: Option<DistillConfig>,
}

/// Distillation: a trained model whose outputs a (cheaper) net learns to reproduce.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DistillConfig {
    /// The teacher, an ONNX model of this project's architecture (its shape is read from
    /// its weights), path from the working directory.
    pub teacher: std::path::PathBuf,
    /// Whether the layers whose shape matches the teacher's start from its weights (a
    /// run from scratch otherwise starts from the seed's He-normal weights).
    pub init_from_teacher: bool,
}

/// The optimizer of every stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimizerConfig {
    /// `sgd` (the paper: plain SGD, lr 1e-3) or `adamw`.
    pub kind: OptimizerKind,
    /// Learning rate.
    pub learning_rate: f64,
    /// Decoupled weight decay (AdamW) or L2 penalty (SGD); 0 for none.
    pub weight_decay: f64,
}

/// Which optimizer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OptimizerKind {
    /// Stochastic gradient descent without momentum (the paper's "default parameters").
    Sgd,
    /// AdamW, β = (0.9, 0.999).
    Adamw,
}

/// Loss settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossConfig {
    /// Focal loss of the detector.
    pub focal: FocalParams,
    /// Detector-loss weights w_h, w_m, w_l (the paper: 0.5, 0.5, 1.0); the partner frame
    /// is an F_l and takes w_l.
    pub frame_weights: [f64; 3],
    /// Hinge loss of the descriptor.
    pub hinge: HingeParams,
}

/// Where a stage's detector targets come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Labels {
    /// The simulator's exact corners (Stage 0, synthetic shapes).
    Exact,
    /// Homographic adaptation with the current detector (Stage 1).
    Homographic,
    /// The outputs of the `[distill]` teacher on the same frames: its detector logits
    /// (squared error, weighted by `detector_weight`), its descriptors (1 − cosine,
    /// `descriptor_weight`) and its first block's output (squared error, `stem_weight`).
    Teacher,
}

/// One stage of the schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageConfig {
    /// Name (in logs and the loss CSV).
    pub name: String,
    /// Optimizer steps.
    pub steps: usize,
    /// Detector targets.
    pub labels: Labels,
    /// Settings of homographic adaptation (with `labels = "homographic"`).
    #[serde(default)]
    pub adaptation: AdaptationParams,
    /// Weight of the detector loss.
    pub detector_weight: f64,
    /// Weight of the descriptor loss.
    pub descriptor_weight: f64,
    /// Textures of this stage's scenes (default: `data.textures`).
    #[serde(default)]
    pub textures: Option<Vec<crate::sim::Procedural>>,
    /// Photographs of this stage's scenes (default: `data.photos`), PNG paths relative to
    /// the working directory; with exact labels they train the descriptor only.
    #[serde(default)]
    pub photos: Option<Vec<std::path::PathBuf>>,
    /// Learning rate of this stage (default: `optimizer.learning_rate`), e.g. lower for a
    /// last stage that fine-tunes.
    #[serde(default)]
    pub learning_rate: Option<f64>,
    /// Partner-frame delay range of this stage, microseconds (default: `data.partner_gap_us`).
    #[serde(default)]
    pub partner_gap_us: Option<(i64, i64)>,
    /// Partner-frame window range of this stage, microseconds (default: `data.partner_window_us`).
    #[serde(default)]
    pub partner_window_us: Option<(i64, i64)>,
    /// Peak image-speed range of this stage's scenes, pixels per second (default:
    /// `data.speed_px_s`); rotation, zoom and perspective change in step with it.
    #[serde(default)]
    pub speed_px_s: Option<(f64, f64)>,
    /// Crop of this stage's samples (default: `data.crop`), e.g. the paper's 320×240 for
    /// a last stage after cheaper small-crop ones: the net is convolutional, so the
    /// weights carry over, and a larger crop holds more distractors per positive.
    #[serde(default)]
    pub crop: Option<crate::events::SensorSize>,
    /// Whether this stage's photographs get detector labels from their strong corners
    /// (default: `data.photo_corners`).
    #[serde(default)]
    pub photo_corners: Option<bool>,
    /// Weight of the hardest-negative term of the descriptor loss in this stage (not in
    /// the paper; default: without, see [`super::loss::descriptor_loss`]).
    #[serde(default)]
    pub hardest_negative_weight: Option<f64>,
    /// Weights of the descriptor pairs F_h–F_l, F_m–F_l and F_l–partner in the hinge loss
    /// (default: 1 each, the paper's), e.g. to stress the pairs across motion.
    #[serde(default)]
    pub descriptor_pair_weights: Option<[f64; 3]>,
    /// With `labels = "teacher"`: weight of the squared error between the first block's
    /// output at H/2 and the teacher's (default 0), which lets a new stem learn to feed
    /// the teacher's later layers what they were trained on.
    #[serde(default)]
    pub stem_weight: Option<f64>,
}

/// Validation settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationConfig {
    /// Samples in the validation split.
    pub samples: usize,
    /// Steps between validation passes.
    pub every: usize,
}

/// The paper's test-time detector threshold.
fn paper_test_threshold() -> f32 {
    0.015
}

impl TrainConfig {
    /// Reads and validates a TOML file.
    pub fn from_file(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let config: TrainConfig = toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        config.validate().map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(config)
    }

    /// Total optimizer steps over all stages.
    pub fn total_steps(&self) -> usize {
        self.stages.iter().map(|s| s.steps).sum()
    }

    /// The stage that step `step` (0-based) belongs to, and the step within it.
    pub fn stage_at(&self, step: usize) -> Option<(usize, usize)> {
        let mut start = 0;
        for (k, s) in self.stages.iter().enumerate() {
            if step < start + s.steps {
                return Some((k, step - start));
            }
            start += s.steps;
        }
        None
    }

    /// How the samples of stage `k` look: `data` with the stage's overrides.
    pub fn stage_data(&self, k: usize) -> SampleConfig {
        let stage = &self.stages[k];
        let mut data = self.data.clone();
        if let Some(textures) = &stage.textures {
            data.textures = textures.clone();
        }
        if let Some(photos) = &stage.photos {
            data.photos = photos.clone();
        }
        if let Some(gap) = stage.partner_gap_us {
            data.partner_gap_us = gap;
        }
        if let Some(window) = stage.partner_window_us {
            data.partner_window_us = window;
        }
        if let Some(speed) = stage.speed_px_s {
            data.speed_px_s = speed;
        }
        if let Some(crop) = stage.crop {
            data.crop = crop;
        }
        if let Some(on) = stage.photo_corners {
            data.photo_corners = on;
        }
        data
    }

    /// The descriptor pair weights of stage `k`.
    pub fn stage_pair_weights(&self, k: usize) -> [f64; 3] {
        self.stages[k].descriptor_pair_weights.unwrap_or([1.0; 3])
    }

    /// The learning rate of stage `k`.
    pub fn stage_learning_rate(&self, k: usize) -> f64 {
        self.stages[k].learning_rate.unwrap_or(self.optimizer.learning_rate)
    }

    /// Checks every value, naming the key of the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        let m = &self.model;
        if !(m.width.is_finite() && m.width > 0.0 && m.width <= 4.0) {
            return Err(format!("model.width = {} must be in (0, 4]", m.width));
        }
        if m.descriptor_dim == 0 || m.descriptor_dim > 1024 {
            return Err(format!("model.descriptor_dim = {} must be in 1..=1024", m.descriptor_dim));
        }
        let o = &self.optimizer;
        if !(o.learning_rate.is_finite() && o.learning_rate > 0.0 && o.learning_rate < 1.0) {
            return Err(format!("optimizer.learning_rate = {} must be in (0, 1)", o.learning_rate));
        }
        if !(o.weight_decay.is_finite() && o.weight_decay >= 0.0) {
            return Err(format!("optimizer.weight_decay = {} must be >= 0", o.weight_decay));
        }
        if self.batch_size == 0 || self.batch_size > 256 {
            return Err(format!("batch_size = {} must be in 1..=256", self.batch_size));
        }
        self.data.validate().map_err(|e| format!("data: {e}"))?;
        let f = &self.loss.focal;
        if !(f.alpha > 0.0 && f.alpha < 1.0 && f.gamma >= 0.0 && f.gamma.is_finite()) {
            return Err(format!("loss.focal = {f:?}: alpha must be in (0, 1) and gamma >= 0"));
        }
        if self.loss.frame_weights.iter().any(|w| !(w.is_finite() && *w >= 0.0)) {
            return Err(format!("loss.frame_weights = {:?} must be >= 0", self.loss.frame_weights));
        }
        let h = &self.loss.hinge;
        if !(h.positive_margin.is_finite() && h.negative_margin.is_finite() && h.negative_margin < h.positive_margin) {
            return Err(format!("loss.hinge: negative_margin must be below positive_margin ({h:?})"));
        }
        if !(h.epsilon_px > 0.0 && h.epsilon_px.is_finite()) || h.lambda.is_some_and(|l| !(l > 0.0 && l.is_finite())) {
            return Err(format!("loss.hinge: epsilon_px and lambda must be > 0 ({h:?})"));
        }
        if self.stages.is_empty() {
            return Err("stages: at least one [[stages]] is needed".into());
        }
        for (k, s) in self.stages.iter().enumerate() {
            let key = format!("stages[{k}] ({})", s.name);
            if s.steps == 0 {
                return Err(format!("{key}.steps must be > 0"));
            }
            let stem = s.stem_weight.unwrap_or(0.0);
            if !(s.detector_weight >= 0.0 && s.descriptor_weight >= 0.0 && stem >= 0.0 && stem.is_finite())
                || s.detector_weight + s.descriptor_weight + stem <= 0.0
            {
                return Err(format!(
                    "{key}: detector_weight, descriptor_weight and stem_weight must be >= 0, not all 0"
                ));
            }
            if s.labels != Labels::Teacher && stem > 0.0 {
                return Err(format!("{key}.stem_weight needs labels = \"teacher\""));
            }
            if s.labels == Labels::Teacher && self.distill.is_none() {
                return Err(format!("{key}: labels = \"teacher\" needs a [distill] section naming the teacher"));
            }
            if s.textures.as_ref().is_some_and(|t| t.is_empty()) && self.stage_data(k).photos.is_empty() {
                return Err(format!("{key}.textures must not be empty"));
            }
            if s.learning_rate.is_some_and(|lr| !(lr.is_finite() && lr > 0.0 && lr < 1.0)) {
                return Err(format!("{key}.learning_rate = {:?} must be in (0, 1)", s.learning_rate));
            }
            if s.hardest_negative_weight.is_some_and(|w| !(w >= 0.0 && w.is_finite())) {
                return Err(format!("{key}.hardest_negative_weight = {:?} must be >= 0", s.hardest_negative_weight));
            }
            if let Some(w) = s.descriptor_pair_weights
                && (w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) || w.iter().sum::<f64>() <= 0.0)
            {
                return Err(format!("{key}.descriptor_pair_weights = {w:?} must be >= 0, not all 0"));
            }
            self.stage_data(k).validate().map_err(|e| format!("{key}: {e}"))?;
            let a = &s.adaptation;
            if s.labels == Labels::Homographic && !(a.threshold > 0.0 && a.threshold < 1.0) {
                return Err(format!("{key}.adaptation.threshold = {} must be in (0, 1)", a.threshold));
            }
        }
        if self.checkpoint_every == 0 {
            return Err("checkpoint_every must be > 0".into());
        }
        if self.validation.samples == 0 || self.validation.every == 0 {
            return Err("validation.samples and validation.every must be > 0".into());
        }
        if !(self.export_detection_threshold > 0.0 && self.export_detection_threshold < 1.0) {
            return Err(format!("export_detection_threshold = {} must be in (0, 1)", self.export_detection_threshold));
        }
        if self.export_window_us <= 0 {
            return Err(format!("export_window_us = {} must be > 0", self.export_window_us));
        }
        Ok(())
    }
}
