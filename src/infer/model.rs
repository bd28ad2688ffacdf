//! The EventPoint model contract and its ONNX Runtime session.
//!
//! Contract: one input `image`, f32 [N, 1, H, W] with H and W multiples of 8 (dynamic);
//! outputs `semi`, f32 [N, 65, H/8, W/8], and `desc`, f32 [N, D, H/8, W/8] — the
//! SuperPoint convention, so SuperPoint-family exports run too. What the model expects
//! is stored in its ONNX metadata and checked on load:
//!
//! | key | meaning | accepted |
//! |---|---|---|
//! | `eventpoint.representation` | input frames | `tencode-gray`, `time-surface`, `time-window` ([`NetworkInput`]) |
//! | `eventpoint.input_normalization` | pixel values | `unit` (gray in [0, 1], BT.601 luma) |
//! | `eventpoint.window_us` | window length Δt it was trained for | a positive integer |
//!
//! Every tool feeds a model the frames its metadata names. A model without these keys
//! (e.g. a SuperPoint export) is accepted with a warning and fed `tencode-gray` frames. Frames whose sides are not multiples of 8 are cropped at
//! the right and bottom (keypoint coordinates are unchanged).

use std::path::{Path, PathBuf};

use ndarray::{Array3, Array4, Ix4};

use super::runtime::{self, RuntimeError};
use crate::encode::{GrayFrame, NetworkInput};

/// Metadata key of the input representation.
pub const META_REPRESENTATION: &str = "eventpoint.representation";
/// Metadata key of the input normalization.
pub const META_NORMALIZATION: &str = "eventpoint.input_normalization";
/// Metadata key of the window length.
pub const META_WINDOW_US: &str = "eventpoint.window_us";
/// Metadata key of the detector threshold τ the model is calibrated for (optional; the
/// paper's 0.015 otherwise).
pub const META_DETECTION_THRESHOLD: &str = "eventpoint.detection_threshold";
/// The normalization our frames have.
pub const NORMALIZATION: &str = "unit";

/// Session settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SessionOptions {
    /// Threads inside one operator; 0 means every core.
    pub intra_threads: usize,
    /// Let idle operator threads spin (ONNX Runtime's default: lowest latency when the
    /// model is all that runs; off in the daemon, whose other stages need the cores).
    pub spinning: bool,
}

/// The shipped model (`models/eventpoint.onnx`, see `models/README.md`), built into the
/// binary so that the commands run without a model file.
pub const SHIPPED_MODEL: &[u8] = include_bytes!("../../models/eventpoint.onnx");

impl Default for SessionOptions {
    fn default() -> Self {
        Self { intra_threads: 0, spinning: true }
    }
}

/// What a model says about itself.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ModelInfo {
    /// `eventpoint.representation`, if present.
    pub representation: Option<String>,
    /// The frames the model takes (its representation; Tencode gray when it names none).
    pub input: NetworkInput,
    /// `eventpoint.input_normalization`, if present.
    pub input_normalization: Option<String>,
    /// `eventpoint.window_us`, if present.
    pub window_us: Option<i64>,
    /// Descriptor length D, if the graph fixes it.
    pub descriptor_dim: Option<usize>,
    /// `eventpoint.detection_threshold`, if present.
    pub detection_threshold: Option<f32>,
}

/// Why a model cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// ONNX Runtime is missing or failed to start.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// The file is missing or not a model ONNX Runtime can load.
    #[error("{path}: cannot load the model: {message}")]
    Load {
        /// The model file.
        path: PathBuf,
        /// What ONNX Runtime said.
        message: String,
    },
    /// The model does not follow the contract (see the module doc).
    #[error("{path}: {what}")]
    Contract {
        /// The model file.
        path: PathBuf,
        /// What does not fit.
        what: String,
    },
    /// The frame cannot be fed to the model.
    #[error("frame {width}x{height}: {what}")]
    Frame {
        /// Frame width.
        width: usize,
        /// Frame height.
        height: usize,
        /// Why.
        what: String,
    },
    /// Running the model failed.
    #[error("{path}: inference failed: {message}")]
    Run {
        /// The model file.
        path: PathBuf,
        /// What ONNX Runtime said.
        message: String,
    },
}

/// The network's outputs for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct NetOutput {
    /// Detector logits, [65, H/8, W/8].
    pub semi: Array3<f32>,
    /// Coarse descriptors, [D, H/8, W/8].
    pub desc: Array3<f32>,
}

/// A loaded model, reused for every frame.
pub struct Model {
    session: ort::session::Session,
    path: PathBuf,
    info: ModelInfo,
}

impl Model {
    /// Loads and checks the model at `path`.
    pub fn load(path: &Path, options: SessionOptions) -> Result<Self, ModelError> {
        if !path.is_file() {
            return Err(ModelError::Load { path: path.into(), message: "no such file".into() });
        }
        let bytes = std::fs::read(path).map_err(|e| ModelError::Load { path: path.into(), message: e.to_string() })?;
        Self::from_bytes(&bytes, path, options)
    }

    /// The model at `path`, or the shipped one ([`SHIPPED_MODEL`]) when there is none;
    /// with the name to show for it.
    pub fn load_or_shipped(path: Option<&Path>, options: SessionOptions) -> Result<(Self, String), ModelError> {
        match path {
            Some(path) => Ok((Self::load(path, options)?, path.display().to_string())),
            None => Ok((
                Self::from_bytes(SHIPPED_MODEL, Path::new("models/eventpoint.onnx"), options)?,
                "models/eventpoint.onnx (built in)".to_string(),
            )),
        }
    }

    /// Loads and checks a model held in memory; `path` names it in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path, options: SessionOptions) -> Result<Self, ModelError> {
        let env = runtime::environment()?;
        let load = |e: &dyn std::fmt::Display| ModelError::Load { path: path.into(), message: e.to_string() };
        let threads = if options.intra_threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            options.intra_threads
        };
        let mut builder = ort::session::Session::builder(env)
            .map_err(|e| load(&e))?
            .with_optimization_level(ort::session::builder::GraphOptimizationLevel::All)
            .map_err(|e| load(&e))?
            .with_intra_threads(threads)
            .map_err(|e| load(&e))?
            .with_intra_op_spinning(options.spinning)
            .map_err(|e| load(&e))?;
        let session = builder.commit_from_memory(bytes).map_err(|e| load(&e))?;
        let info = check_contract(&session, path)?;
        Ok(Self { session, path: path.into(), info })
    }

    /// What the model says about itself.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Runs one gray frame (cropped to multiples of 8).
    pub fn run(&mut self, frame: &GrayFrame) -> Result<NetOutput, ModelError> {
        let (h8, w8) = (frame.height / 8 * 8, frame.width / 8 * 8);
        if h8 == 0 || w8 == 0 {
            return Err(ModelError::Frame {
                width: frame.width,
                height: frame.height,
                what: "smaller than 8 pixels; the network needs at least one 8x8 cell".into(),
            });
        }
        let mut input = Array4::<f32>::zeros((1, 1, h8, w8));
        for y in 0..h8 {
            let row = &frame.data[y * frame.width..y * frame.width + w8];
            input.slice_mut(ndarray::s![0, 0, y, ..]).iter_mut().zip(row).for_each(|(d, s)| *d = *s);
        }
        let run = |e: &dyn std::fmt::Display| ModelError::Run { path: self.path.clone(), message: e.to_string() };
        let tensor = ort::value::Tensor::from_array(input).map_err(|e| run(&e))?;
        let outputs = self.session.run(ort::inputs!["image" => tensor]).map_err(|e| run(&e))?;
        let take = |name: &str, channels: Option<usize>| -> Result<Array3<f32>, ModelError> {
            let bad = |what: String| ModelError::Contract { path: self.path.clone(), what };
            let value = outputs.get(name).ok_or_else(|| bad(format!("no output `{name}`")))?;
            let array = value.try_extract_array::<f32>().map_err(|e| bad(format!("output `{name}`: {e}")))?;
            let array =
                array.into_dimensionality::<Ix4>().map_err(|e| bad(format!("output `{name}` is not 4-D: {e}")))?;
            let (_, c, h, w) = array.dim();
            if (h, w) != (h8 / 8, w8 / 8) || channels.is_some_and(|k| k != c) {
                return Err(bad(format!(
                    "output `{name}` is [{c}, {h}, {w}] for a {w8}x{h8} input; expected [{}, {}, {}]",
                    channels.map_or("D".into(), |k| k.to_string()),
                    h8 / 8,
                    w8 / 8
                )));
            }
            Ok(array.index_axis(ndarray::Axis(0), 0).to_owned())
        };
        let semi = take("semi", Some(65))?;
        let desc = take("desc", None)?;
        Ok(NetOutput { semi, desc })
    }
}

/// Checks inputs, outputs and metadata against the contract.
fn check_contract(session: &ort::session::Session, path: &Path) -> Result<ModelInfo, ModelError> {
    let bad = |what: String| ModelError::Contract { path: path.into(), what };
    let shape_of = |outlet: &ort::value::Outlet| -> Option<Vec<i64>> {
        match outlet.dtype() {
            ort::value::ValueType::Tensor { ty: ort::value::TensorElementType::Float32, shape, .. } => {
                Some(shape.to_vec())
            }
            _ => None,
        }
    };
    let inputs = session.inputs();
    let names: Vec<&str> = inputs.iter().map(|o| o.name()).collect();
    let image = match inputs {
        [one] if one.name() == "image" => one,
        _ => return Err(bad(format!("the model must have one input named `image`, it has {names:?}"))),
    };
    match shape_of(image) {
        Some(s) if s.len() == 4 && (s[1] == 1 || s[1] < 0) => {}
        other => return Err(bad(format!("input `image` must be f32 [N, 1, H, W], it is {other:?}"))),
    }
    let output = |name: &str| session.outputs().iter().find(|o| o.name() == name);
    let out_names: Vec<&str> = session.outputs().iter().map(|o| o.name()).collect();
    let semi = output("semi").ok_or_else(|| bad(format!("no output `semi` (outputs: {out_names:?})")))?;
    let desc = output("desc").ok_or_else(|| bad(format!("no output `desc` (outputs: {out_names:?})")))?;
    match shape_of(semi) {
        Some(s) if s.len() == 4 && (s[1] == 65 || s[1] < 0) => {}
        other => return Err(bad(format!("output `semi` must be f32 [N, 65, H/8, W/8], it is {other:?}"))),
    }
    let descriptor_dim = match shape_of(desc) {
        Some(s) if s.len() == 4 => (s[1] > 0).then_some(s[1] as usize),
        other => return Err(bad(format!("output `desc` must be f32 [N, D, H/8, W/8], it is {other:?}"))),
    };
    let meta = session.metadata().map_err(|e| bad(format!("unreadable metadata: {e}")))?;
    let representation = meta.custom(META_REPRESENTATION);
    let input_normalization = meta.custom(META_NORMALIZATION);
    let window_us = match meta.custom(META_WINDOW_US) {
        None => None,
        Some(v) => Some(
            v.trim()
                .parse::<i64>()
                .ok()
                .filter(|&w| w > 0)
                .ok_or_else(|| bad(format!("metadata {META_WINDOW_US} = `{v}` is not a positive integer")))?,
        ),
    };
    let detection_threshold = match meta.custom(META_DETECTION_THRESHOLD) {
        None => None,
        Some(v) => Some(v.trim().parse::<f32>().ok().filter(|&t| t > 0.0 && t < 1.0).ok_or_else(|| {
            bad(format!("metadata {META_DETECTION_THRESHOLD} = `{v}` is not a probability in (0, 1)"))
        })?),
    };
    let input = match representation.as_deref() {
        None => NetworkInput::default(),
        Some(r) => NetworkInput::from_name(r).ok_or_else(|| {
            let known: Vec<&str> = NetworkInput::ALL.iter().map(|k| k.name()).collect();
            bad(format!(
                "the model expects `{r}` frames ({META_REPRESENTATION}); EventPoint makes {}",
                known.join(", ")
            ))
        })?,
    };
    if let Some(n) = input_normalization.as_deref().filter(|n| *n != NORMALIZATION) {
        return Err(bad(format!(
            "the model expects `{n}` input ({META_NORMALIZATION}); EventPoint feeds `{NORMALIZATION}`"
        )));
    }
    if representation.is_none() {
        tracing::warn!(model = %path.display(), "no EventPoint metadata; feeding {} frames in [0, 1]", input.name());
    }
    Ok(ModelInfo { representation, input, input_normalization, window_us, descriptor_dim, detection_threshold })
}
