//! Frames of a time window's events as float32 arrays: Tencode (the paper's eq. 3, in RGB
//! or as the network's gray input), the time surfaces and time window, and the three
//! temporal resolutions of Sec. 3.2.

use eventpoint::encode::triplet::{TripletSpec, encode as encode_triplet};
use eventpoint::encode::{
    AnyFrame, EncodeParams, GrayFrame, NetworkInput, Representation, Window, encode as encode_frame,
};
use eventpoint::{EventBatch, SensorSize};
use numpy::{IntoPyArray, PyArray3, PyArrayDyn, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::events::batch_from_events;
use crate::sensor_arg;

/// The events of `[t_end_us - window_us, t_end_us)` of `events`, checked to lie on `sensor`.
pub fn window_events(
    events: &Bound<'_, PyAny>,
    sensor: SensorSize,
    t_end_us: i64,
    window_us: i64,
) -> PyResult<(EventBatch, Window)> {
    if window_us <= 0 {
        return Err(PyValueError::new_err(format!("window_us {window_us} must be positive")));
    }
    let window = Window::starting_at(t_end_us - window_us, window_us);
    let batch = batch_from_events(events, Some((window.t0_us, window.t1_us)))?;
    check_on_sensor(&batch, sensor)?;
    Ok((batch, window))
}

/// An error naming the first event outside `sensor`.
pub fn check_on_sensor(batch: &EventBatch, sensor: SensorSize) -> PyResult<()> {
    match (0..batch.len()).find(|&k| !sensor.contains(batch.x[k], batch.y[k])) {
        None => Ok(()),
        Some(k) => Err(PyValueError::new_err(format!(
            "event at t = {} µs, pixel ({}, {}) lies outside the {sensor} sensor",
            batch.t_us[k], batch.x[k], batch.y[k]
        ))),
    }
}

/// A frame as float32: gray (H, W) in [0, 1], RGB (3, H, W) in [0, 1] (8-bit values / 255).
fn frame_array(py: Python<'_>, frame: AnyFrame) -> PyResult<Bound<'_, PyArrayDyn<f32>>> {
    match frame {
        AnyFrame::Gray(gray) => {
            let (h, w) = (gray.height, gray.width);
            let array = ndarray::Array2::from_shape_vec((h, w), gray.data).expect("a frame holds H·W values");
            Ok(array.into_dyn().into_pyarray(py))
        }
        AnyFrame::Rgb(rgb) => {
            let (h, w) = (rgb.height, rgb.width);
            let hwc = ndarray::Array3::from_shape_vec((h, w, 3), rgb.data).expect("a frame holds H·W·3 values");
            let chw = hwc.permuted_axes([2, 0, 1]).mapv(|v| v as f32 / 255.0);
            Ok(chw.into_dyn().into_pyarray(py))
        }
    }
}

/// The representation a name gives.
fn representation(name: &str) -> PyResult<Representation> {
    let all = [
        ("tencode", Representation::Tencode),
        ("tencode-gray", Representation::TencodeGray),
        ("time-surface", Representation::TimeSurface),
        ("time-surface-exp", Representation::TimeSurfaceExp),
        ("time-window", Representation::TimeWindow),
    ];
    all.iter().find(|(n, _)| *n == name.replace('_', "-")).map(|(_, r)| *r).ok_or_else(|| {
        let names: Vec<_> = all.iter().map(|(n, _)| *n).collect();
        PyValueError::new_err(format!("representation {name:?}: use one of {}", names.join(", ")))
    })
}

/// Tencode (the paper's eq. 3) of the events in ``[t_end_us - window_us, t_end_us)``:
/// float32 ``(3, H, W)`` RGB in [0, 1] (8-bit values / 255: what ``eventpoint encode``
/// writes as PNG), or with ``gray=True`` the ``(H, W)`` luma the network takes as input.
///
/// ``events``: a structured array with fields ``t``, ``x``, ``y``, ``p`` sorted by time
/// (``eventpoint.read``'s, Metavision's or tonic's); ``sensor``: ``(width, height)``.
#[pyfunction]
#[pyo3(signature = (events, sensor, t_end_us, window_us, gray=false))]
fn tencode<'py>(
    py: Python<'py>,
    events: &Bound<'py, PyAny>,
    sensor: &Bound<'py, PyAny>,
    t_end_us: i64,
    window_us: i64,
    gray: bool,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let repr = if gray { Representation::TencodeGray } else { Representation::Tencode };
    encode_as(py, events, sensor, (t_end_us, window_us), repr, EncodeParams::default())
}

/// The events of ``[t_end_us - window_us, t_end_us)`` as ``representation``:
/// ``"tencode"`` (3, H, W), ``"tencode-gray"``, ``"time-surface"`` (latest timestamp,
/// scaled to the window), ``"time-surface-exp"`` (exponential decay with ``tau_us``)
/// or ``"time-window"`` (polarity of the latest event, 0.5 where none), each (H, W);
/// float32 in [0, 1].
#[pyfunction]
#[pyo3(signature = (events, sensor, t_end_us, window_us, representation="tencode", tau_us=10_000.0))]
fn encode<'py>(
    py: Python<'py>,
    events: &Bound<'py, PyAny>,
    sensor: &Bound<'py, PyAny>,
    t_end_us: i64,
    window_us: i64,
    representation: &str,
    tau_us: f64,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    if !(tau_us > 0.0) {
        return Err(PyValueError::new_err(format!("tau_us {tau_us} must be positive")));
    }
    let repr = self::representation(representation)?;
    encode_as(py, events, sensor, (t_end_us, window_us), repr, EncodeParams { decay_tau_us: tau_us })
}

fn encode_as<'py>(
    py: Python<'py>,
    events: &Bound<'py, PyAny>,
    sensor: &Bound<'py, PyAny>,
    (t_end_us, window_us): (i64, i64),
    repr: Representation,
    params: EncodeParams,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let sensor = sensor_arg(sensor)?;
    let (batch, window) = window_events(events, sensor, t_end_us, window_us)?;
    let frame = py.detach(|| encode_frame(repr, &batch, window, sensor, &params));
    frame_array(py, frame)
}

/// The three temporal resolutions of the paper's Sec. 3.2 around ``t_us``: gray Tencode
/// frames of windows ``lengths_us`` = (high, mid, low) long centred on it, as float32
/// ``(3, H, W)``.
#[pyfunction]
#[pyo3(signature = (events, sensor, t_us, lengths_us=(50_000, 25_000, 10_000)))]
fn triplet<'py>(
    py: Python<'py>,
    events: &Bound<'py, PyAny>,
    sensor: &Bound<'py, PyAny>,
    t_us: i64,
    lengths_us: (i64, i64, i64),
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let sensor = sensor_arg(sensor)?;
    let spec = TripletSpec { high_us: lengths_us.0, mid_us: lengths_us.1, low_us: lengths_us.2 };
    spec.validate().map_err(PyValueError::new_err)?;
    let longest = spec.high_us.max(spec.mid_us).max(spec.low_us);
    let batch = batch_from_events(events, Some((t_us - longest / 2 - 1, t_us + longest / 2 + 1)))?;
    check_on_sensor(&batch, sensor)?;
    let frames = py.detach(|| encode_triplet(&batch, t_us, &spec, NetworkInput::TencodeGray, sensor));
    let (h, w) = (sensor.height as usize, sensor.width as usize);
    let data: Vec<f32> = frames.into_iter().flat_map(|f| f.data).collect();
    Ok(ndarray::Array3::from_shape_vec((3, h, w), data).expect("three H·W frames").into_pyarray(py))
}

/// Adds this module's functions to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(tencode, m)?)?;
    m.add_function(wrap_pyfunction!(encode, m)?)?;
    m.add_function(wrap_pyfunction!(triplet, m)?)?;
    Ok(())
}

/// A gray frame from an (H, W) float32 array (the network's input).
pub fn gray_from_array(frame: &Bound<'_, PyAny>) -> PyResult<GrayFrame> {
    let array = frame
        .cast::<numpy::PyArray2<f32>>()
        .map_err(|_| PyValueError::new_err("frame must be a 2-D float32 array (H, W), e.g. tencode(..., gray=True)"))?
        .readonly();
    let view = array.as_array();
    let (height, width) = view.dim();
    if height == 0 || width == 0 || height > u16::MAX as usize || width > u16::MAX as usize {
        return Err(PyValueError::new_err(format!("frame of {width}x{height} pixels")));
    }
    Ok(GrayFrame { width, height, data: view.iter().copied().collect() })
}
