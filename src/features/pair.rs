//! Features of a frame and the geometry between two frames: the one code path shared by
//! `eventpoint match`, evaluation and the daemon.

use std::time::Instant;

use serde::Serialize;

use super::matching::{Descriptors, match_any};
use super::{DetectorParams, Interpolation, Keypoint, Match, MatchParams, detect, sample_descriptors};
use crate::encode::GrayFrame;
use crate::geometry::{HomographyEstimate, NoHomography, RansacParams, estimate_homography};
use crate::infer::{Model, ModelError};

/// Keypoints and their descriptors (one each, in the same order).
#[derive(Clone, Debug, PartialEq)]
pub struct Features {
    /// Keypoints, strongest first.
    pub keypoints: Vec<Keypoint>,
    /// Descriptors: for EventPoint, [keypoints, D] and L2-normalized.
    pub descriptors: Descriptors,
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
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairParams {
    /// Detector post-processing.
    pub detector: DetectorParams,
    /// Descriptor sampling.
    pub interpolation: Interpolation,
    /// Matching.
    pub matching: MatchParams,
    /// Homography estimation.
    pub ransac: RansacParams,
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
}

/// Runs the model on a frame and post-processes its outputs.
pub fn extract(
    model: &mut Model,
    frame: &GrayFrame,
    params: &PairParams,
) -> Result<(Features, ExtractTiming), ModelError> {
    let t0 = Instant::now();
    let out = model.run(frame)?;
    let t1 = Instant::now();
    let keypoints = detect(out.semi.view(), &params.detector);
    let descriptors = sample_descriptors(out.desc.view(), &keypoints, params.interpolation);
    let timing =
        ExtractTiming { infer_ms: (t1 - t0).as_secs_f64() * 1e3, postprocess_ms: t1.elapsed().as_secs_f64() * 1e3 };
    Ok((Features { keypoints, descriptors: Descriptors::Float(descriptors) }, timing))
}

/// Matches between two frames and the homography mapping frame-1 pixels to frame-2 pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct PairResult {
    /// Mutual nearest-neighbour matches.
    pub matches: Vec<Match>,
    /// The estimate, or why there is none.
    pub homography: Result<HomographyEstimate, NoHomography>,
    /// Milliseconds spent matching.
    pub match_ms: f64,
    /// Milliseconds spent estimating the homography.
    pub homography_ms: f64,
}

/// Matches `a` to `b` and estimates the homography from the matches.
pub fn match_pair(a: &Features, b: &Features, params: &PairParams) -> PairResult {
    let t0 = Instant::now();
    let matches = match_any(&a.descriptors, &b.descriptors, &params.matching);
    let t1 = Instant::now();
    let pa: Vec<[f64; 2]> = matches.iter().map(|m| [a.keypoints[m.i].x as f64, a.keypoints[m.i].y as f64]).collect();
    let pb: Vec<[f64; 2]> = matches.iter().map(|m| [b.keypoints[m.j].x as f64, b.keypoints[m.j].y as f64]).collect();
    let homography = estimate_homography(&pa, &pb, &params.ransac);
    PairResult {
        matches,
        homography,
        match_ms: (t1 - t0).as_secs_f64() * 1e3,
        homography_ms: t1.elapsed().as_secs_f64() * 1e3,
    }
}
