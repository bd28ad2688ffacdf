//! The detector (the model through ONNX Runtime, then keypoints and descriptors),
//! descriptor matching and homography estimation: the steps of `eventpoint match`, one
//! call each.

use std::path::PathBuf;

use eventpoint::encode::GrayFrame;
use eventpoint::features::pair::{PairParams, extract};
use eventpoint::features::refine::{MAX_SEARCH_RADIUS, MIN_PATCH_RADIUS, refine_point};
use eventpoint::features::{Keypoint, MatchParams, PatchFrame, RefineParams, match_descriptors as mutual_matches};
use eventpoint::geometry::{RansacParams, estimate_homography};
use eventpoint::infer::{Model, SessionOptions};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::encode::{gray_from_array, window_events};
use crate::{ModelError, NoHomographyError, message, sensor_arg};

/// A frame's features: (N, 2) keypoints, (N,) scores, (N, D) descriptors.
type FeatureArrays<'py> = (Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>, Bound<'py, PyArray2<f32>>);

/// Points with one value each: (N, 2) and (N,).
type PointsAnd<'py, T> = (Bound<'py, PyArray2<T>>, Bound<'py, PyArray1<T>>);

/// A (3, 3) homography and its (N,) inlier mask.
type HomographyAndInliers<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<bool>>);

/// Keypoints as (N, 2) pixel coordinates and (N,) scores.
pub fn keypoint_arrays<'py>(py: Python<'py>, keypoints: &[Keypoint]) -> PointsAnd<'py, f32> {
    let xy: Vec<f32> = keypoints.iter().flat_map(|k| [k.x, k.y]).collect();
    let xy = ndarray::Array2::from_shape_vec((keypoints.len(), 2), xy).expect("two coordinates a keypoint");
    let scores: Vec<f32> = keypoints.iter().map(|k| k.score).collect();
    (xy.into_pyarray(py), scores.into_pyarray(py))
}

/// The learned detector and descriptor: a model (the shipped one by default) through
/// ONNX Runtime, then the daemon's keypoint and descriptor post-processing.
///
/// ``model``: an ONNX file of your own (``eventpoint train``); ``max_keypoints``: the
/// strongest kept (``None``: all); ``threshold``: the detector's τ (default: the
/// model's calibrated one); ``nms_radius``, ``border``: non-maximum suppression radius
/// and the margin left out, pixels. ONNX Runtime comes from the ``onnxruntime`` package
/// (or ``$ORT_DYLIB_PATH``); it uses every core unless ``threads`` says otherwise.
#[pyclass(module = "eventpoint")]
pub struct Detector {
    model: Model,
    params: PairParams,
    source: String,
}

impl Detector {
    /// The model's keypoints, scores and descriptors of `frame`, as arrays.
    fn features_of<'py>(&mut self, py: Python<'py>, frame: &GrayFrame) -> PyResult<FeatureArrays<'py>> {
        let (model, params) = (&mut self.model, &self.params);
        let (features, _) =
            py.detach(|| extract(model, frame, params)).map_err(|e| ModelError::new_err(message(&e)))?;
        let (xy, scores) = keypoint_arrays(py, &features.keypoints);
        let descriptors = match features.descriptors {
            eventpoint::features::matching::Descriptors::Float(d) => d.values().clone(),
            eventpoint::features::matching::Descriptors::Binary(_) => {
                return Err(ModelError::new_err("the model gives binary descriptors; detect() returns float ones"));
            }
        };
        Ok((xy, scores, descriptors.into_pyarray(py)))
    }
}

#[pymethods]
impl Detector {
    #[new]
    #[pyo3(signature = (model=None, max_keypoints=Some(1000), threshold=None, nms_radius=4, border=4, threads=0))]
    fn new(
        py: Python<'_>,
        model: Option<PathBuf>,
        max_keypoints: Option<usize>,
        threshold: Option<f32>,
        nms_radius: usize,
        border: usize,
        threads: usize,
    ) -> PyResult<Self> {
        // Not spinning between calls: a notebook or script does other work between frames.
        let options = SessionOptions { intra_threads: threads, spinning: false };
        let (model, source) = py
            .detach(|| Model::load_or_shipped(model.as_deref(), options))
            .map_err(|e| ModelError::new_err(message(&e)))?;
        let mut params = PairParams::for_model(model.info());
        if let Some(t) = threshold {
            if !(t > 0.0 && t < 1.0) {
                return Err(PyValueError::new_err(format!("threshold {t} must lie in (0, 1)")));
            }
            params.detector.threshold = t;
        }
        params.detector.top_k = max_keypoints.filter(|&k| k > 0);
        (params.detector.nms_radius, params.detector.border) = (nms_radius, border);
        // The match refinement needs the frames of both sides of a pair; a single
        // frame's detections do not.
        params.refine = None;
        Ok(Self { model, params, source })
    }

    /// Keypoints of a frame of the model's input (``tencode(..., gray=True)`` for the
    /// shipped model): ``(keypoints, scores, descriptors)`` as float32 arrays (N, 2)
    /// pixel coordinates (x, y), (N,) probabilities, (N, D) unit descriptors, strongest
    /// first.
    fn detect<'py>(&mut self, py: Python<'py>, frame: &Bound<'py, PyAny>) -> PyResult<FeatureArrays<'py>> {
        let frame = gray_from_array(frame)?;
        self.features_of(py, &frame)
    }

    /// ``detect`` on the events of ``[t_end_us - window_us, t_end_us)`` made into the
    /// model's input (its own window length when ``window_us`` is ``None``, else 10 ms).
    #[pyo3(signature = (events, sensor, t_end_us, window_us=None))]
    fn detect_events<'py>(
        &mut self,
        py: Python<'py>,
        events: &Bound<'py, PyAny>,
        sensor: &Bound<'py, PyAny>,
        t_end_us: i64,
        window_us: Option<i64>,
    ) -> PyResult<FeatureArrays<'py>> {
        let sensor = sensor_arg(sensor)?;
        let window_us = window_us.or(self.model.info().window_us).unwrap_or(10_000);
        let (batch, window) = window_events(events, sensor, t_end_us, window_us)?;
        let input = self.model.info().input;
        let frame = py.detach(|| input.encode(&batch, 0..batch.len(), window, sensor));
        self.features_of(py, &frame)
    }

    /// Where the model came from: its file, or the shipped model.
    #[getter]
    fn model(&self) -> &str {
        &self.source
    }

    /// Descriptor length D, when the model fixes it.
    #[getter]
    fn descriptor_dim(&self) -> Option<usize> {
        self.model.info().descriptor_dim
    }

    /// The window length the model was trained on, µs, when it says.
    #[getter]
    fn window_us(&self) -> Option<i64> {
        self.model.info().window_us
    }

    fn __repr__(&self) -> String {
        format!("Detector(model={:?}, max_keypoints={:?})", self.source, self.params.detector.top_k)
    }
}

/// Rows of `values` scaled to unit length (zero rows stay zero).
fn unit_rows(values: &PyReadonlyArray2<'_, f32>) -> ndarray::Array2<f32> {
    let mut rows = values.as_array().to_owned();
    for mut row in rows.rows_mut() {
        let norm = row.iter().map(|v| v * v).sum::<f32>().sqrt();
        if norm > 0.0 {
            row.mapv_inplace(|v| v / norm);
        }
    }
    rows
}

/// Mutual nearest neighbours between descriptors ``desc_a`` (N, D) and ``desc_b``
/// (M, D), compared by cosine (rows are scaled to unit length): an (K, 2) int64 array of
/// index pairs ``(i, j)``. ``ratio`` adds Lowe's ratio test, ``min_similarity`` drops
/// pairs less similar than that cosine.
#[pyfunction(name = "match")]
#[pyo3(signature = (desc_a, desc_b, ratio=None, min_similarity=None))]
fn match_descriptors<'py>(
    py: Python<'py>,
    desc_a: PyReadonlyArray2<'py, f32>,
    desc_b: PyReadonlyArray2<'py, f32>,
    ratio: Option<f32>,
    min_similarity: Option<f32>,
) -> PyResult<Bound<'py, PyArray2<i64>>> {
    if desc_a.shape()[1] != desc_b.shape()[1] {
        return Err(PyValueError::new_err(format!(
            "descriptors of {} and {} values cannot be matched",
            desc_a.shape()[1],
            desc_b.shape()[1]
        )));
    }
    let (a, b) = (unit_rows(&desc_a), unit_rows(&desc_b));
    if a.iter().chain(b.iter()).any(|v| !v.is_finite()) {
        return Err(PyValueError::new_err("descriptors must be finite"));
    }
    let params = MatchParams { ratio, min_similarity };
    let matches = py.detach(|| mutual_matches(a.view(), b.view(), &params));
    let pairs: Vec<i64> = matches.iter().flat_map(|m| [m.i as i64, m.j as i64]).collect();
    Ok(ndarray::Array2::from_shape_vec((matches.len(), 2), pairs).expect("two indices a match").into_pyarray(py))
}

/// Match refinement, the daemon's: each ``points_b[k]`` moved to where the patch of
/// ``frame_b`` best matches ``frame_a``'s patch around ``points_a[k]`` (ZNCC, searched
/// ±2·``search_radius`` px around it, then to sub-pixel). ``frame_a``, ``frame_b``: the
/// (H, W) float32 frames the points were detected in. Returns ``(points, zncc)``:
/// (N, 2) float32 refined positions (the guess where the patches give no answer: flat,
/// or at the border) and (N,) float32 correlations, NaN where no answer. Keypoints sit
/// on whole pixels where the edges crossed; refined, a homography fitted to them is
/// several times closer to the truth.
#[pyfunction]
#[pyo3(signature = (frame_a, frame_b, points_a, points_b, patch_radius=16, search_radius=3))]
#[allow(clippy::too_many_arguments)]
fn refine<'py>(
    py: Python<'py>,
    frame_a: &Bound<'py, PyAny>,
    frame_b: &Bound<'py, PyAny>,
    points_a: PyReadonlyArray2<'py, f64>,
    points_b: PyReadonlyArray2<'py, f64>,
    patch_radius: usize,
    search_radius: usize,
) -> PyResult<PointsAnd<'py, f32>> {
    let (a, b) = (points("points_a", &points_a)?, points("points_b", &points_b)?);
    if a.len() != b.len() {
        return Err(PyValueError::new_err(format!("{} points against {}: give pairs", a.len(), b.len())));
    }
    if patch_radius < MIN_PATCH_RADIUS || search_radius > MAX_SEARCH_RADIUS {
        return Err(PyValueError::new_err(format!(
            "patch_radius must be at least {MIN_PATCH_RADIUS} and search_radius at most {MAX_SEARCH_RADIUS}"
        )));
    }
    let (frame_a, frame_b) = (gray_from_array(frame_a)?, gray_from_array(frame_b)?);
    if (frame_a.width, frame_a.height) != (frame_b.width, frame_b.height) {
        return Err(PyValueError::new_err("frame_a and frame_b differ in size"));
    }
    let params = RefineParams { patch_radius, search_radius };
    let refined = py.detach(|| {
        let (patches_a, patches_b) = (PatchFrame::from_gray(&frame_a), PatchFrame::from_gray(&frame_b));
        let f32s = |p: [f64; 2]| [p[0] as f32, p[1] as f32];
        a.iter()
            .zip(&b)
            .map(|(&p, &q)| (q, refine_point(&patches_a, f32s(p), &patches_b, f32s(q), &params)))
            .collect::<Vec<_>>()
    });
    let xy: Vec<f32> = refined.iter().flat_map(|(q, r)| r.map_or([q[0] as f32, q[1] as f32], |r| [r.x, r.y])).collect();
    let zncc: Vec<f32> = refined.iter().map(|(_, r)| r.map_or(f32::NAN, |r| r.zncc)).collect();
    let xy = ndarray::Array2::from_shape_vec((refined.len(), 2), xy).expect("two coordinates a point");
    Ok((xy.into_pyarray(py), zncc.into_pyarray(py)))
}

/// The points of an (N, 2) array.
fn points(name: &str, array: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<[f64; 2]>> {
    let view = array.as_array();
    if view.ncols() != 2 {
        return Err(PyValueError::new_err(format!("{name} must be (N, 2) pixel coordinates, not {:?}", view.dim())));
    }
    Ok(view.rows().into_iter().map(|r| [r[0], r[1]]).collect())
}

/// The homography ``H`` with ``H · a ≈ b`` by the project's RANSAC: ``(H, inliers)``,
/// a float64 (3, 3) array normalised to ``H[2, 2] = 1`` and an (N,) bool mask.
/// ``points_a``, ``points_b``: (N, 2) pixel coordinates of the same N correspondences;
/// ``threshold_px``: the inlier reprojection error; ``min_inlier_share``: the least share
/// of the correspondences a model must hold; ``seed``: the sampling's (results are
/// reproducible). Raises ``NoHomographyError`` when none fits.
#[pyfunction]
#[pyo3(signature = (points_a, points_b, threshold_px=3.0, confidence=0.999, max_iterations=2000, min_inliers=8, min_inlier_share=0.2, seed=0))]
#[allow(clippy::too_many_arguments)]
fn find_homography<'py>(
    py: Python<'py>,
    points_a: PyReadonlyArray2<'py, f64>,
    points_b: PyReadonlyArray2<'py, f64>,
    threshold_px: f64,
    confidence: f64,
    max_iterations: usize,
    min_inliers: usize,
    min_inlier_share: f64,
    seed: u64,
) -> PyResult<HomographyAndInliers<'py>> {
    let (a, b) = (points("points_a", &points_a)?, points("points_b", &points_b)?);
    if a.len() != b.len() {
        return Err(PyValueError::new_err(format!("{} points against {}: give pairs", a.len(), b.len())));
    }
    if !(threshold_px > 0.0 && confidence > 0.0 && confidence < 1.0 && (0.0..=1.0).contains(&min_inlier_share)) {
        return Err(PyValueError::new_err(
            "threshold_px must be positive, confidence in (0, 1) and min_inlier_share in [0, 1]",
        ));
    }
    let params = RansacParams { threshold_px, confidence, max_iterations, min_inliers, min_inlier_share, seed };
    let estimate =
        py.detach(|| estimate_homography(&a, &b, &params)).map_err(|e| NoHomographyError::new_err(e.to_string()))?;
    let h = estimate.homography.normalized().0;
    let h = ndarray::Array2::from_shape_fn((3, 3), |(r, c)| h[r][c]);
    Ok((h.into_pyarray(py), estimate.inliers.into_pyarray(py)))
}

/// Adds this module's class and functions to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Detector>()?;
    m.add_function(wrap_pyfunction!(match_descriptors, m)?)?;
    m.add_function(wrap_pyfunction!(refine, m)?)?;
    m.add_function(wrap_pyfunction!(find_homography, m)?)?;
    Ok(())
}
