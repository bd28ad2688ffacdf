//! `Tracker`: the daemon's processing chain (filters → ring → slicer → model → tracker)
//! on events pushed from Python, giving the frames the daemon would publish as
//! `TrackedFrame`s: numpy arrays, and `to_dict()` equal to a line of `eventpoint run --json`.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use eventpoint::SensorSize;
use eventpoint::encode::binning::Binning;
use eventpoint::filter::FilterSection;
use eventpoint::infer::{Model, SessionOptions};
use eventpoint::stage::carry::GivenPoints;
use eventpoint::stage::chain::{FeatureExtractor, FrameMaker, FrameResult, TrackStep};
use eventpoint::stage::infer::InferenceSection;
use eventpoint::stage::ring::RingSection;
use eventpoint::stage::slicer::SlicerSection;
use eventpoint::stage::track::Pace;
use eventpoint::stage::track_config::TrackerSection;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use serde::de::DeserializeOwned;

use crate::detect::keypoint_arrays;
use crate::encode::check_on_sensor;
use crate::events::batch_from_events;
use crate::records::{MatchRecord, TrackRecord};
use crate::{EventPointError, ModelError, json_to_py, message, sensor_arg};

/// The sections of a daemon config the chain uses; the others (camera, source, sinks)
/// are left to the daemon.
#[derive(Default)]
struct ChainSections {
    filter: FilterSection,
    ring: RingSection,
    slicer: SlicerSection,
    inference: InferenceSection,
    tracker: TrackerSection,
}

/// `table[key]` as a section (its defaults where absent); errors name the file and section.
fn section<T: DeserializeOwned + Default>(path: &Path, table: &toml::Table, key: &str) -> PyResult<T> {
    match table.get(key) {
        None => Ok(T::default()),
        Some(value) => value
            .clone()
            .try_into()
            .map_err(|e| PyValueError::new_err(format!("{}: [{key}]: {}", path.display(), e.message()))),
    }
}

impl ChainSections {
    /// The sections of the daemon config at `path`, checked.
    fn from_file(path: &Path) -> PyResult<Self> {
        let text =
            std::fs::read_to_string(path).map_err(|e| PyValueError::new_err(format!("{}: {e}", path.display())))?;
        let table: toml::Table = text.parse().map_err(|e| PyValueError::new_err(format!("{}: {e}", path.display())))?;
        let sections = Self {
            filter: section(path, &table, "filter")?,
            ring: section(path, &table, "ring")?,
            slicer: section(path, &table, "slicer")?,
            inference: section(path, &table, "inference")?,
            tracker: section(path, &table, "tracker")?,
        };
        let checks = [
            sections.filter.validate(),
            sections.ring.validate(),
            sections.slicer.validate(),
            sections.inference.validate(),
            sections.tracker.validate(),
        ];
        for check in checks {
            check.map_err(|e| PyValueError::new_err(format!("{}: {e}", path.display())))?;
        }
        Ok(sections)
    }
}

/// The daemon's processing chain on events you push: the filters, ring buffer and slicer
/// (a frame every ``slicer.period_ms`` of event time), the model, and the tracker
/// (matches, homographies to the previous frame and the keyframe, tracks).
///
/// ``sensor``: ``(width, height)``; ``config``: a daemon config file (its
/// ``[filter]``, ``[ring]``, ``[slicer]``, ``[inference]`` and ``[tracker]`` sections;
/// the others are the daemon's); ``model``: an ONNX file instead of the config's or the
/// shipped one; ``points``: (K, 2) pixel positions to follow from ``points_start_us``
/// (each frame's ``tracks`` has them, ``given`` = their index); ``descriptors``: keep
/// each frame's descriptors. ``push(events)`` returns the frames the events completed,
/// ``finish()`` the last one of a stream shorter than one window.
#[pyclass(module = "eventpoint")]
pub struct Tracker {
    sensor: SensorSize,
    frames: FrameMaker,
    extractor: FeatureExtractor,
    tracking: TrackStep,
    finished: bool,
}

impl Tracker {
    /// Frames, through the model and the tracker, of what `push` sliced.
    fn run(&mut self, py: Python<'_>, batch: Option<&eventpoint::EventBatch>) -> PyResult<Vec<TrackedFrame>> {
        let Self { frames, extractor, tracking, .. } = self;
        let results = py.detach(|| {
            let mut results = Vec::new();
            let mut through = |frame: eventpoint::stage::chain::Frame| -> ControlFlow<String> {
                let features = match extractor.extract(&frame) {
                    Ok((features, _)) => features,
                    Err(e) => return ControlFlow::Break(message(&e)),
                };
                if let Some(result) = tracking.track(&frame, features, Pace::OnTime) {
                    results.push(TrackedFrame { result });
                }
                ControlFlow::Continue(())
            };
            let flow = match batch {
                Some(batch) => frames.push(batch, true, &mut through),
                None => frames.finish().map_or(ControlFlow::Continue(()), &mut through),
            };
            match flow {
                ControlFlow::Continue(()) => Ok(results),
                ControlFlow::Break(e) => Err(e),
            }
        });
        results.map_err(ModelError::new_err)
    }
}

#[pymethods]
impl Tracker {
    #[new]
    #[pyo3(signature = (sensor, config=None, model=None, points=None, points_start_us=0, descriptors=false))]
    fn new(
        py: Python<'_>,
        sensor: &Bound<'_, PyAny>,
        config: Option<PathBuf>,
        model: Option<PathBuf>,
        points: Option<PyReadonlyArray2<'_, f32>>,
        points_start_us: i64,
        descriptors: bool,
    ) -> PyResult<Self> {
        let sensor = sensor_arg(sensor)?;
        let sections = match &config {
            Some(path) => ChainSections::from_file(path)?,
            None => ChainSections::default(),
        };
        let filters = sections.filter.build(sensor).map_err(PyValueError::new_err)?;
        let frames = FrameMaker::new(filters, sections.ring.capacity_events, sections.slicer.config(sensor));
        let model_path = model.or(sections.inference.model.clone());
        let options =
            SessionOptions { intra_threads: sections.inference.threads, spinning: sections.inference.spinning };
        let (model, _) = py
            .detach(|| Model::load_or_shipped(model_path.as_deref(), options))
            .map_err(|e| ModelError::new_err(message(&e)))?;
        let params = sections.tracker.params(model.info());
        let binning = Binning::for_sensor(sensor, sections.inference.max_input_megapixels);
        let extractor = FeatureExtractor::new(model, sensor, params.pair, binning);
        let mut tracking = TrackStep::new(params, descriptors);
        let given = match points {
            Some(points) => {
                let view = points.as_array();
                if view.ncols() != 2 {
                    return Err(PyValueError::new_err(format!("points must be (K, 2) pixels, not {:?}", view.dim())));
                }
                Some(GivenPoints {
                    start_us: points_start_us,
                    points: view.rows().into_iter().map(|r| [r[0], r[1]]).collect(),
                })
            }
            None => sections.tracker.given_points().map_err(|e| PyValueError::new_err(e.to_string()))?,
        };
        if let Some(given) = given {
            tracking.follow_given(given);
        }
        Ok(Self { sensor, frames, extractor, tracking, finished: false })
    }

    /// Appends ``events`` (a structured array with fields ``t``, ``x``, ``y``, ``p``, in
    /// time order, continuing the stream) and returns the frames they completed.
    fn push(&mut self, py: Python<'_>, events: &Bound<'_, PyAny>) -> PyResult<Vec<TrackedFrame>> {
        if self.finished {
            return Err(EventPointError::new_err("the tracker was finished; make a new one for another stream"));
        }
        let batch = batch_from_events(events, None)?;
        check_on_sensor(&batch, self.sensor)?;
        self.run(py, Some(&batch))
    }

    /// Ends the stream: the frame of its last events when it gave none since it
    /// started (a stream shorter than one window), unless they are too sparse.
    fn finish(&mut self, py: Python<'_>) -> PyResult<Vec<TrackedFrame>> {
        if std::mem::replace(&mut self.finished, true) {
            return Ok(Vec::new());
        }
        self.run(py, None)
    }

    /// The chain's counters: what the filters dropped (``filter``), the ring
    /// (``ring``), the windows sliced, stretched and skipped (``slicer``) and the
    /// tracker's (``tracker``), as in the daemon's ``stats``.
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let stats = serde_json::json!({
            "filter": self.frames.filter_stats(),
            "ring": self.frames.ring_stats(),
            "slicer": self.frames.slicer_stats(),
            "tracker": self.tracking.stats(),
        });
        json_to_py(py, &stats)
    }

    /// The sensor ``(width, height)``.
    #[getter]
    fn sensor(&self) -> (u16, u16) {
        (self.sensor.width, self.sensor.height)
    }
}

/// One published frame of a ``Tracker``: its keypoints with their tracks, every live
/// track's point, and the matches and homographies to the previous frame and the
/// keyframe. Arrays are numpy; ``to_dict()`` is the frame as ``eventpoint run --json``
/// prints it.
#[pyclass(module = "eventpoint", frozen)]
pub struct TrackedFrame {
    result: FrameResult,
}

/// A 3×3 homography as a (3, 3) float64 array.
fn homography_array(py: Python<'_>, h: Option<[[f64; 3]; 3]>) -> Option<Bound<'_, PyArray2<f64>>> {
    h.map(|h| ndarray::Array2::from_shape_fn((3, 3), |(r, c)| h[r][c]).into_pyarray(py))
}

/// Matches as records.
fn match_records<'py>(
    py: Python<'py>,
    matches: &[eventpoint::stage::chain::FrameMatch],
) -> Bound<'py, PyArray1<MatchRecord>> {
    let records: Vec<MatchRecord> = matches.iter().map(|m| MatchRecord::new(m.i, m.j, (m.x, m.y), m.inlier)).collect();
    PyArray1::from_vec(py, records)
}

#[pymethods]
impl TrackedFrame {
    /// The frame's number among the published frames (a gap: a frame dropped).
    #[getter]
    fn seq(&self) -> u64 {
        self.result.seq
    }

    /// Its window ``(t0_us, t1_us)``, half-open, sensor µs.
    #[getter]
    fn window(&self) -> (i64, i64) {
        (self.result.window.t0_us, self.result.window.t1_us)
    }

    /// When its keypoints' and tracks' positions hold, sensor µs: the time by which 15 %
    /// of the window's events had come, where a Tencode frame shows its edges.
    #[getter]
    fn features_t_us(&self) -> i64 {
        self.result.features_t_us
    }

    /// Whether the window was stretched past ``window_ms`` to show enough structure.
    #[getter]
    fn window_stretched(&self) -> bool {
        self.result.window_stretched
    }

    /// Events in the window.
    #[getter]
    fn events(&self) -> usize {
        self.result.events
    }

    /// Keypoints, (N, 2) float32 pixel coordinates (x, y), strongest first.
    #[getter]
    fn keypoints<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        keypoint_arrays(py, &self.result.keypoints).0
    }

    /// Their detector probabilities, (N,) float32.
    #[getter]
    fn scores<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        keypoint_arrays(py, &self.result.keypoints).1
    }

    /// Each keypoint's track id, (N,) uint64: the id of the keypoint it matched in the
    /// previous frame; an id is never given to another track.
    #[getter]
    fn track_ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        self.result.track_ids.clone().into_pyarray(py)
    }

    /// The ``seq`` of each keypoint's track's first frame, (N,) uint64.
    #[getter]
    fn born_seq<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        self.result.track_born.iter().map(|b| b.seq).collect::<Vec<_>>().into_pyarray(py)
    }

    /// The window end of each keypoint's track's first frame, (N,) int64 µs.
    #[getter]
    fn born_t_us<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.result.track_born.iter().map(|b| b.t_us).collect::<Vec<_>>().into_pyarray(py)
    }

    /// Frames since each keypoint's track's first, (N,) uint64.
    #[getter]
    fn age_frames<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        let seq = self.result.seq;
        self.result.track_born.iter().map(|b| seq.saturating_sub(b.seq)).collect::<Vec<_>>().into_pyarray(py)
    }

    /// The keypoints' descriptors (N, D) float32, when the tracker keeps them.
    #[getter]
    fn descriptors<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f32>>> {
        self.result.descriptors.clone().map(|d| d.into_pyarray(py))
    }

    /// Every live track's point in this frame, oldest track first: an array of
    /// ``TRACK_DTYPE`` (``track_id``, ``x``, ``y``, ``born_seq``, ``born_t_us``,
    /// ``age_frames``, ``keypoint`` (−1: none shows it), ``missed_frames``, ``refined``,
    /// ``zncc``, ``given`` (index of a given point, −1 otherwise)).
    #[getter]
    fn tracks<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<TrackRecord>> {
        let seq = self.result.seq;
        let records: Vec<TrackRecord> = self
            .result
            .tracks
            .iter()
            .zip(&self.result.tracks_born)
            .map(|(p, born)| {
                TrackRecord::new(
                    p.track_id,
                    (born.seq, born.t_us, seq.saturating_sub(born.seq)),
                    (p.x, p.y),
                    p.zncc.unwrap_or(0.0),
                    p.keypoint.map_or(-1, |j| j as i32),
                    p.missed_frames,
                    p.given.map_or(-1, |i| i as i32),
                    p.zncc.is_some(),
                )
            })
            .collect();
        PyArray1::from_vec(py, records)
    }

    /// The previous published frame's ``seq``, when this one was matched to it.
    #[getter]
    fn previous_seq(&self) -> Option<u64> {
        self.result.previous.map(|f| f.seq)
    }

    /// The keyframe's ``seq``, when this one was matched to it.
    #[getter]
    fn keyframe_seq(&self) -> Option<u64> {
        self.result.keyframe.map(|f| f.seq)
    }

    /// Homography from the previous frame's pixels to this frame's, (3, 3) float64, or
    /// ``None`` where none was estimated.
    #[getter]
    fn homography_to_previous<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        homography_array(py, self.result.homography_to_previous)
    }

    /// Homography from the keyframe's pixels to this frame's, (3, 3) float64, or ``None``.
    #[getter]
    fn homography_to_keyframe<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        homography_array(py, self.result.homography_to_keyframe)
    }

    /// The matches to the previous frame: an array of ``MATCH_DTYPE`` (``i`` in the
    /// earlier frame, ``j`` in this one, ``x``, ``y`` where it lies here, ``inlier``).
    #[getter]
    fn matches_to_previous<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<MatchRecord>> {
        match_records(py, &self.result.matches_to_previous)
    }

    /// The matches to the keyframe, as ``matches_to_previous``.
    #[getter]
    fn matches_to_keyframe<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<MatchRecord>> {
        match_records(py, &self.result.matches_to_keyframe)
    }

    /// The frame as plain Python objects: exactly what ``eventpoint run --json`` prints
    /// for it, parsed.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &self.result)
    }

    fn __repr__(&self) -> String {
        format!(
            "TrackedFrame(seq={}, window=({}, {}), keypoints={}, tracks={}, inliers_to_previous={})",
            self.result.seq,
            self.result.window.t0_us,
            self.result.window.t1_us,
            self.result.keypoints.len(),
            self.result.tracks.len(),
            self.result.inliers_to_previous
        )
    }
}

/// Adds this module's classes to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Tracker>()?;
    m.add_class::<TrackedFrame>()?;
    m.add("MATCH_DTYPE", crate::records::match_dtype(m.py())?)?;
    Ok(())
}
