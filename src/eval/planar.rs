//! The planar protocol (the paper's HVGA-ATIS evaluation, Sec. 4) on simulated scenes
//! with exact ground truth: for frame pairs whose starts differ by 25, 50 and 100 ms,
//! Tencode frames of Δt = 10 ms are matched and a homography is estimated; the measures
//! of [`super::metrics`] are averaged per gap.
//!
//! A frame's geometry is taken at its window's end, where Tencode's newest (brightest in
//! red/blue, darkest in green) events are: the true homography of a pair maps sensor
//! pixels at `T1 + Δt` to sensor pixels at `T2 + Δt`.

use serde::Serialize;

use super::EvalFrame;
use super::baseline::{Baseline, BaselineError, CvWorker};
use super::metrics::{
    PairMetrics, SUCCESS_CORNER_ERROR_PX, corner_error, match_precision, repeatability, reprojection_error,
};
use crate::encode::{GrayFrame, NetworkInput, Window};
use crate::features::pair::{Features, PairParams, extract, match_pair};
use crate::geometry::Homography;
use crate::infer::{Model, ModelError};
use crate::sim::{Scene, SceneConfig, SimError, TextureSource};

/// What to evaluate on.
#[derive(Clone, Debug)]
pub struct PlanarProtocol {
    /// Scene of the first evaluation sequence; sequence k of texture i uses seed
    /// `scene.seed + i · sequences + k`.
    pub scene: SceneConfig,
    /// Textures to run the sequences on, each in turn (empty: the scene's own).
    pub textures: Vec<TextureSource>,
    /// Number of sequences (per texture).
    pub sequences: usize,
    /// Frame-pair starts per sequence, microseconds after the sequence start.
    pub t1_us: Vec<i64>,
    /// Gaps T2 − T1, microseconds.
    pub gaps_us: Vec<i64>,
    /// Window length Δt, microseconds.
    pub window_us: i64,
    /// Correct-match threshold, pixels.
    pub precision_px: f64,
}

impl PlanarProtocol {
    /// The paper's settings (gaps 25, 50, 100 ms; Δt = 10 ms; 3 px) on `scene`.
    pub fn paper(scene: SceneConfig, sequences: usize) -> Self {
        Self {
            scene,
            textures: Vec::new(),
            sequences,
            t1_us: vec![100_000, 250_000, 400_000],
            gaps_us: vec![25_000, 50_000, 100_000],
            window_us: 10_000,
            precision_px: 3.0,
        }
    }
}

/// Averages over the pairs of one gap.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct GapSummary {
    /// T2 − T1, milliseconds.
    pub gap_ms: f64,
    /// Pairs evaluated.
    pub pairs: usize,
    /// Mean reprojection error over pairs with a homography, pixels.
    pub reprojection_error_px: Option<f64>,
    /// Mean match precision over pairs with matches.
    pub match_precision: Option<f64>,
    /// Mean corner error over pairs with a homography, pixels.
    pub corner_error_px: Option<f64>,
    /// Share of pairs whose corner error is under 5 px (no homography counts as failure).
    pub success_rate: f64,
    /// Mean repeatability.
    pub repeatability: Option<f64>,
    /// Mean number of matches.
    pub matches: f64,
}

/// One evaluated frame pair: where it comes from, so that a failure can be simulated
/// again (`eventpoint simulate --texture T --seed S`), and its measures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairRecord {
    /// Texture of the sequence.
    pub texture: TextureSource,
    /// Sequence index, per texture.
    pub sequence: usize,
    /// Scene seed of the sequence.
    pub seed: u64,
    /// Start of the first frame's window, milliseconds after the sequence start.
    pub t1_ms: f64,
    /// T2 − T1, milliseconds.
    pub gap_ms: f64,
    /// The pair's measures.
    #[serde(flatten)]
    pub metrics: PairMetrics,
}

/// What one method scored: a summary per gap, in the protocol's order, and every pair.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanarResult {
    /// Averages per gap.
    pub gaps: Vec<GapSummary>,
    /// Every pair, by texture, sequence, first frame and gap.
    pub pairs: Vec<PairRecord>,
}

/// Why an evaluation stopped.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A scene could not be made.
    #[error(transparent)]
    Scene(#[from] SimError),
    /// The model failed.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A baseline failed.
    #[error(transparent)]
    Baseline(#[from] BaselineError),
    /// Frame-pair alignment asked of a method that gives features.
    #[error("only a dense aligner (ecc) aligns frame pairs")]
    NotDense,
}

/// Keypoints kept per frame by the baselines (OpenCV's `nfeatures`).
pub const BASELINE_MAX_KEYPOINTS: usize = 1000;

/// A method under evaluation: an EventPoint model, or a classical baseline.
pub enum Method<'a> {
    /// An ONNX model through the inference path.
    Model(&'a mut Model),
    /// A classical baseline (OpenCV's, or an event-corner detector described by ORB).
    Baseline(Baseline, &'a mut CvWorker),
}

impl Method<'_> {
    /// Keypoints and descriptors of `frame`, or `None` for a dense aligner (which scores
    /// frame pairs through [`Method::align`]).
    pub fn frame_features(&mut self, frame: &EvalFrame, params: &PairParams) -> Result<Option<Features>, EvalError> {
        match self {
            Method::Baseline(b, _) if b.is_dense() => Ok(None),
            _ => self.features(frame, params).map(Some),
        }
    }

    /// The homography a dense aligner finds from `first`'s pixels to `second`'s (`None`:
    /// it did not converge); an error for the other methods.
    pub fn align(&mut self, first: &GrayFrame, second: &GrayFrame) -> Result<Option<Homography>, EvalError> {
        match self {
            Method::Baseline(b, worker) if b.is_dense() => Ok(worker.align(first, second)?),
            _ => Err(EvalError::NotDense),
        }
    }

    /// Keypoints and descriptors of `frame`.
    pub fn features(&mut self, frame: &EvalFrame, params: &PairParams) -> Result<Features, EvalError> {
        Ok(match self {
            Method::Model(model) => match model.info().input {
                NetworkInput::TencodeGray => extract(model, &frame.tencode, params)?.0,
                // The Table 2 ablation's models, on their own frames of the same events.
                input => {
                    let range = frame.events.window(frame.window.t0_us, frame.window.t1_us);
                    extract(model, &input.encode(frame.events, range, frame.window, frame.sensor), params)?.0
                }
            },
            Method::Baseline(b, worker) => {
                let mut features = worker.frame_features(*b, frame, BASELINE_MAX_KEYPOINTS)?;
                // The same refinement as the model's matches get, on the same frame.
                features.patches = params.patches(&frame.tencode);
                features
            }
        })
    }
}

fn mean(v: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    super::metrics::mean(v.flatten())
}

/// Microseconds as milliseconds: the one conversion of the records and the summaries,
/// so that a summary finds its gap's records by equality.
fn ms(us: i64) -> f64 {
    us as f64 / 1000.0
}

/// Runs the protocol with `method` on the same Tencode frames for every method.
pub fn evaluate(
    method: &mut Method,
    protocol: &PlanarProtocol,
    params: &PairParams,
) -> Result<PlanarResult, EvalError> {
    let mut records = Vec::new();
    let end_us = protocol.t1_us.iter().max().copied().unwrap_or(0)
        + protocol.gaps_us.iter().max().copied().unwrap_or(0)
        + protocol.window_us;
    let textures =
        if protocol.textures.is_empty() { vec![protocol.scene.texture.clone()] } else { protocol.textures.clone() };
    let runs = textures.iter().enumerate().flat_map(|(i, t)| (0..protocol.sequences).map(move |k| (i, t, k)));
    for (i, texture, k) in runs {
        let mut config = protocol.scene.clone();
        config.texture = texture.clone();
        // Each sequence its own seed, over textures too: the seed draws the motion, and
        // textures sharing motions would make every texture's pairs fail or pass together.
        config.seed += (i * protocol.sequences + k) as u64;
        let (sensor, seed) = (config.sensor, config.seed);
        let scene = Scene::new(config)?;
        let t0 = scene.config.t_start_us;
        let (events, _) = scene.simulate(end_us + 1);
        let frame =
            |start_us: i64| EvalFrame::new(&events, Window::starting_at(t0 + start_us, protocol.window_us), sensor);
        let (w, h) = (sensor.width as f64, sensor.height as f64);
        for &t1 in &protocol.t1_us {
            let frame1 = frame(t1);
            let f1 = method.frame_features(&frame1, params)?;
            for &gap in &protocol.gaps_us {
                let frame2 = frame(t1 + gap);
                let Some(truth) = scene.sensor_homography(frame1.window.t1_us, frame2.window.t1_us) else { continue };
                let record = |metrics| PairRecord {
                    texture: texture.clone(),
                    sequence: k,
                    seed,
                    t1_ms: ms(t1),
                    gap_ms: ms(gap),
                    metrics,
                };
                let Some(f1) = &f1 else {
                    // A dense aligner: its homography is all there is to score.
                    let estimate = method.align(&frame1.tencode, &frame2.tencode)?;
                    let corner_error_px = estimate.and_then(|e| corner_error(&e, &truth, w, h));
                    records.push(record(PairMetrics {
                        corner_error_px,
                        success: corner_error_px.is_some_and(|e| e < SUCCESS_CORNER_ERROR_PX),
                        ..PairMetrics::default()
                    }));
                    continue;
                };
                let f2 = method.features(&frame2, params)?;
                let pair = match_pair(f1, &f2, params);
                let mut m = PairMetrics {
                    match_precision: match_precision(
                        &f1.keypoints,
                        &pair.matches,
                        &pair.points_b,
                        &truth,
                        protocol.precision_px,
                    ),
                    repeatability: repeatability(&f1.keypoints, &f2.keypoints, &truth, w, h, protocol.precision_px),
                    matches: pair.matches.len(),
                    ..PairMetrics::default()
                };
                if let Ok(est) = &pair.homography {
                    let inliers: Vec<_> = pair
                        .matches
                        .iter()
                        .zip(&pair.points_b)
                        .zip(&est.inliers)
                        .filter(|(_, ok)| **ok)
                        .map(|((mm, q), _)| {
                            let p = f1.keypoints[mm.i];
                            ((p.x as f64, p.y as f64), (q[0], q[1]))
                        })
                        .collect();
                    m.inliers = est.inlier_count;
                    m.reprojection_error_px = reprojection_error(&est.homography, &inliers);
                    m.corner_error_px = corner_error(&est.homography, &truth, w, h);
                    m.success = m.corner_error_px.is_some_and(|e| e < SUCCESS_CORNER_ERROR_PX);
                }
                records.push(record(m));
            }
        }
    }
    let gaps = protocol
        .gaps_us
        .iter()
        .map(|&gap| {
            let gap_ms = ms(gap);
            let pairs: Vec<&PairMetrics> = records.iter().filter(|r| r.gap_ms == gap_ms).map(|r| &r.metrics).collect();
            GapSummary {
                gap_ms,
                pairs: pairs.len(),
                reprojection_error_px: mean(pairs.iter().map(|p| p.reprojection_error_px)),
                match_precision: mean(pairs.iter().map(|p| p.match_precision)),
                corner_error_px: mean(pairs.iter().map(|p| p.corner_error_px)),
                success_rate: pairs.iter().filter(|p| p.success).count() as f64 / pairs.len().max(1) as f64,
                repeatability: mean(pairs.iter().map(|p| p.repeatability)),
                matches: pairs.iter().map(|p| p.matches as f64).sum::<f64>() / pairs.len().max(1) as f64,
            }
        })
        .collect();
    Ok(PlanarResult { gaps, pairs: records })
}

/// The summaries as a markdown table, one row per method and gap; `precision_px` is the
/// protocol's correct-match threshold (for the header).
pub fn markdown_table(rows: &[(String, Vec<GapSummary>)], precision_px: f64) -> String {
    let f = |v: Option<f64>, digits: usize| v.map_or("–".to_string(), |x| format!("{x:.digits$}"));
    let mut s = format!(
        "| method | gap ms | pairs | reprojection px | precision@{precision_px}px | corner error px | success | repeatability | matches |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for (method, gaps) in rows {
        for g in gaps {
            s += &format!(
                "| {method} | {} | {} | {} | {} | {} | {:.0} % | {} | {:.0} |\n",
                g.gap_ms,
                g.pairs,
                f(g.reprojection_error_px, 2),
                f(g.match_precision, 2),
                f(g.corner_error_px, 2),
                100.0 * g.success_rate,
                f(g.repeatability, 2),
                g.matches
            );
        }
    }
    s
}
