//! Features of a frame and the geometry between two frames: the one code path shared by
//! `eventpoint match`, evaluation and the daemon.

use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use super::matching::{Descriptors, FloatDescriptors, match_any, match_guided};
use super::refine::{Refined, refine_point};
use super::{
    DetectorParams, Interpolation, Keypoint, Match, MatchParams, PatchFrame, RefineParams, detect, sample_descriptors,
};
use crate::encode::GrayFrame;
use crate::encode::binning::Binning;
use crate::geometry::{Homography, HomographyEstimate, NoHomography, RansacParams, estimate_homography};
use crate::infer::{Model, ModelError};

/// Keypoints and their descriptors (one each, in the same order).
#[derive(Clone, Debug, PartialEq)]
pub struct Features {
    /// Keypoints, strongest first.
    pub keypoints: Vec<Keypoint>,
    /// Descriptors: for EventPoint, [keypoints, D] and L2-normalized.
    pub descriptors: Descriptors,
    /// The frame they were found in, kept for match refinement (`None`: not refined).
    pub patches: Option<Arc<PatchFrame>>,
}

/// Milliseconds spent in each stage of one extraction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ExtractTiming {
    /// ONNX Runtime.
    pub infer_ms: f64,
    /// Detector and descriptor post-processing.
    pub postprocess_ms: f64,
}

/// Settings of extraction and pair matching.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairParams {
    /// Detector post-processing.
    pub detector: DetectorParams,
    /// Descriptor sampling.
    pub interpolation: Interpolation,
    /// Matching.
    pub matching: MatchParams,
    /// Refinement of the matches on the frames' patches before estimation (`None`: off).
    pub refine: Option<RefineParams>,
    /// Homography estimation.
    pub ransac: RansacParams,
}

impl Default for PairParams {
    /// Every part's defaults, refinement on.
    fn default() -> Self {
        Self {
            detector: DetectorParams::default(),
            interpolation: Interpolation::default(),
            matching: MatchParams::default(),
            refine: Some(RefineParams::default()),
            ransac: RansacParams::default(),
        }
    }
}

impl PairParams {
    /// The defaults, with the detector threshold the model says it is calibrated for
    /// ([`crate::infer::model::META_DETECTION_THRESHOLD`]).
    pub fn for_model(info: &crate::infer::ModelInfo) -> Self {
        let mut params = Self::default();
        if let Some(t) = info.detection_threshold {
            params.detector.threshold = t;
        }
        params
    }

    /// What a frame's features keep for the match refinement: its patches when
    /// refinement is on, else nothing.
    pub fn patches(&self, frame: &GrayFrame) -> Option<Arc<PatchFrame>> {
        self.refine.map(|_| Arc::new(PatchFrame::from_gray(frame)))
    }
}

/// Runs the model on a frame and post-processes its outputs.
pub fn extract(
    model: &mut Model,
    frame: &GrayFrame,
    params: &PairParams,
) -> Result<(Features, ExtractTiming), ModelError> {
    extract_binned(model, frame, frame, Binning::NONE, params)
}

/// Runs the model on `input`, the frame binned by `binning` ([`Binning`]), and
/// post-processes its outputs: keypoints on the sensor's pixel grid, the refinement's
/// patches from `frame` at full resolution.
pub fn extract_binned(
    model: &mut Model,
    input: &GrayFrame,
    frame: &GrayFrame,
    binning: Binning,
    params: &PairParams,
) -> Result<(Features, ExtractTiming), ModelError> {
    let t0 = Instant::now();
    let out = model.run(input)?;
    let t1 = Instant::now();
    let mut keypoints = detect(out.semi.view(), &params.detector);
    let descriptors = sample_descriptors(out.desc.view(), &keypoints, params.interpolation);
    if binning != Binning::NONE {
        keypoints.iter_mut().for_each(|k| (k.x, k.y) = (binning.to_sensor_px(k.x), binning.to_sensor_px(k.y)));
    }
    let timing =
        ExtractTiming { infer_ms: (t1 - t0).as_secs_f64() * 1e3, postprocess_ms: t1.elapsed().as_secs_f64() * 1e3 };
    Ok((
        Features {
            keypoints,
            descriptors: Descriptors::Float(FloatDescriptors::new(descriptors)),
            patches: params.patches(frame),
        },
        timing,
    ))
}

/// Whether `h` departs from a translation by more than [`WARP_FROM_DEFORMATION`] at the
/// centre of `points` (frame-1 pixels).
fn deforms(h: &Homography, points: impl ExactSizeIterator<Item = [f32; 2]>) -> bool {
    let n = points.len().max(1) as f64;
    let (x, y) = points.fold((0.0, 0.0), |(x, y), p| (x + p[0] as f64 / n, y + p[1] as f64 / n));
    h.jacobian(x, y).is_some_and(|j| {
        (j[0][0] - 1.0).abs().max((j[1][1] - 1.0).abs()).max(j[0][1].abs()).max(j[1][0].abs()) > WARP_FROM_DEFORMATION
    })
}

/// Each of `points` — a frame-1 pixel and where it should be in frame 2 — refined on the
/// two frames' patches as a match is: searched around that guess for frame 1's patch
/// around the pixel, taken from frame 1 warped by `h` (frame 1 → frame 2) where `h`
/// deforms. `None` where refinement has no answer (a flat patch, too near the border);
/// nothing without both frames' patches.
pub fn refine_carried(
    a: &Features,
    b: &Features,
    refine: &RefineParams,
    h: &Homography,
    points: &[([f32; 2], [f32; 2])],
) -> Option<Vec<Option<Refined>>> {
    let (patches_a, patches_b) = (a.patches.as_ref()?, b.patches.as_ref()?);
    let warped = deforms(h, points.iter().map(|p| p.0)).then(|| patches_a.warped(h)).flatten();
    let refined = points
        .iter()
        .map(|&(at, guess)| match &warped {
            Some(w) => {
                let (x, y) = h.apply(at[0] as f64, at[1] as f64)?;
                refine_point(w, [x as f32, y as f32], patches_b, guess, refine)
            }
            None => refine_point(patches_a, at, patches_b, guess, refine),
        })
        .collect();
    Some(refined)
}

/// Matches between two frames and the homography mapping frame-1 pixels to frame-2 pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct PairResult {
    /// Mutual nearest-neighbour matches (less those refinement dropped).
    pub matches: Vec<Match>,
    /// Where each match lies in frame 2: its keypoint, moved by the refinement when on
    /// (and both frames carry their patches). The homography is fitted to these.
    pub points_b: Vec<[f64; 2]>,
    /// The estimate, or why there is none.
    pub homography: Result<HomographyEstimate, NoHomography>,
    /// Milliseconds spent matching.
    pub match_ms: f64,
    /// Milliseconds spent refining the matches.
    pub refine_ms: f64,
    /// Milliseconds spent estimating the homography.
    pub homography_ms: f64,
}

/// Matches `a` to `b`, refines the matches when `params.refine` is on, and estimates
/// the homography from them. Refinement drops the matches whose patches correlate
/// nowhere near the matched keypoint (ZNCC ≤ 0 over the whole search window).
pub fn match_pair(a: &Features, b: &Features, params: &PairParams) -> PairResult {
    let t0 = Instant::now();
    let matches = match_any(&a.descriptors, &b.descriptors, &params.matching);
    refine_and_estimate(a, b, params, matches, None, t0)
}

/// [`match_pair`] with the matches restricted to keypoints of `b` within `radius_px` of
/// where `predicted` maps those of `a` ([`match_guided`]; binary descriptors are matched
/// over the whole frame), refined from `a`'s patches warped by `predicted` where it
/// zooms, rotates or shears by more than [`WARP_FROM_DEFORMATION`].
pub fn match_pair_guided(
    a: &Features,
    b: &Features,
    params: &PairParams,
    predicted: &Homography,
    radius_px: f32,
) -> PairResult {
    let t0 = Instant::now();
    let matches = match (&a.descriptors, &b.descriptors) {
        (Descriptors::Float(da), Descriptors::Float(db)) => {
            match_guided(&a.keypoints, da, &b.keypoints, db, predicted, radius_px, &params.matching)
        }
        _ => match_any(&a.descriptors, &b.descriptors, &params.matching),
    };
    refine_and_estimate(a, b, params, matches, Some(predicted), t0)
}

/// The rest of a pair from matches found otherwise (e.g. [`super::matching::match_rectified`]
/// for a stereo pair): refinement when `params.refine` is on, then the homography.
pub fn pair_from_matches(a: &Features, b: &Features, params: &PairParams, matches: Vec<Match>) -> PairResult {
    refine_and_estimate(a, b, params, matches, None, Instant::now())
}

/// [`pair_from_matches`] for matches that `predicted` already maps closely (e.g. carried
/// through intermediate frames): refined from frame 1 warped by it where it deforms.
pub fn pair_from_predicted_matches(
    a: &Features,
    b: &Features,
    params: &PairParams,
    matches: Vec<Match>,
    predicted: &Homography,
) -> PairResult {
    refine_and_estimate(a, b, params, matches, Some(predicted), Instant::now())
}

/// Largest departure of a predicted motion's local linear part from the identity (any
/// entry of its Jacobian at the matches' centre) below which refinement uses frame 1's
/// own patches: warping a frame costs about a millisecond at 640×480.
pub const WARP_FROM_DEFORMATION: f64 = 0.02;

/// The rest of a pair from its matches (found since `t0`): refinement when on (from
/// frame 1 warped by `predicted` where that deforms it), then the homography.
fn refine_and_estimate(
    a: &Features,
    b: &Features,
    params: &PairParams,
    mut matches: Vec<Match>,
    predicted: Option<&Homography>,
    t0: Instant,
) -> PairResult {
    let t1 = Instant::now();
    let point = |k: &Keypoint| [k.x as f64, k.y as f64];
    let mut pb: Vec<[f64; 2]> = matches.iter().map(|m| point(&b.keypoints[m.j])).collect();
    if let (Some(refine), Some(patches_a), Some(patches_b)) = (&params.refine, &a.patches, &b.patches) {
        let warp = predicted.filter(|h| deforms(h, matches.iter().map(|m| [a.keypoints[m.i].x, a.keypoints[m.i].y])));
        let warped = warp.and_then(|h| patches_a.warped(h).map(|w| (h, w)));
        let mut kept = 0;
        for k in 0..matches.len() {
            let (p, q) = (&a.keypoints[matches[k].i], &b.keypoints[matches[k].j]);
            let from = warped.as_ref().and_then(|(h, w)| h.apply(p.x as f64, p.y as f64).map(|at| (w, at)));
            let refined = match from {
                Some((w, at)) => refine_point(w, [at.0 as f32, at.1 as f32], patches_b, [q.x, q.y], refine),
                None => refine_point(patches_a, [p.x, p.y], patches_b, [q.x, q.y], refine),
            };
            match refined {
                Some(r) if r.zncc <= 0.0 => continue,
                Some(r) => pb[k] = [r.x as f64, r.y as f64],
                None => {}
            }
            (matches[kept], pb[kept]) = (matches[k], pb[k]);
            kept += 1;
        }
        matches.truncate(kept);
        pb.truncate(kept);
    }
    let t2 = Instant::now();
    let pa: Vec<[f64; 2]> = matches.iter().map(|m| point(&a.keypoints[m.i])).collect();
    let homography = estimate_homography(&pa, &pb, &params.ransac);
    PairResult {
        matches,
        points_b: pb,
        homography,
        match_ms: (t1 - t0).as_secs_f64() * 1e3,
        refine_ms: (t2 - t1).as_secs_f64() * 1e3,
        homography_ms: t2.elapsed().as_secs_f64() * 1e3,
    }
}
