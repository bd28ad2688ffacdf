//! `eventpoint._eventpoint`: the Python extension module over the EventPoint crate.
//!
//! One module per concern, as the data path goes: [`events`] (reading files into numpy,
//! and numpy events back into the crate's batches), [`encode`] (Tencode and the other
//! frames), [`detect`] (the model, descriptor matching, homographies) and [`tracker`]
//! (the daemon's processing chain on pushed events). The Python package
//! (`python/eventpoint/__init__.py`) re-exports them with the event dtype.
//!
//! Every long call releases the GIL; every error of the crate becomes an exception of
//! [`EventPointError`]'s family carrying the crate's message (file, byte offset or line).

// `!(x > limit)` rejects NaN together with small values, as in the core crate.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod detect;
mod encode;
mod events;
mod records;
mod tracker;

use eventpoint::SensorSize;
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;

pyo3::create_exception!(eventpoint, EventPointError, PyException, "Base class of every error EventPoint raises.");
pyo3::create_exception!(
    eventpoint,
    ReadError,
    EventPointError,
    "An event file could not be read: the message names the file and the byte offset or line."
);
pyo3::create_exception!(
    eventpoint,
    ModelError,
    EventPointError,
    "The ONNX model could not be loaded or run (ONNX Runtime missing, a bad model file)."
);
pyo3::create_exception!(
    eventpoint,
    NoHomographyError,
    EventPointError,
    "No homography fits the correspondences (too few, degenerate, or no consensus)."
);

/// A `sensor` argument: `(width, height)` or `"WIDTHxHEIGHT"`.
pub(crate) fn sensor_arg(sensor: &Bound<'_, PyAny>) -> PyResult<SensorSize> {
    if let Ok(text) = sensor.extract::<String>() {
        return text.parse().map_err(PyValueError::new_err);
    }
    let (width, height): (u32, u32) =
        sensor.extract().map_err(|_| PyValueError::new_err("sensor must be (width, height) or \"WIDTHxHEIGHT\""))?;
    match (u16::try_from(width), u16::try_from(height)) {
        (Ok(w), Ok(h)) if w > 0 && h > 0 => Ok(SensorSize::new(w, h)),
        _ => Err(PyValueError::new_err(format!("sensor {width}x{height}: each side must be 1..65535"))),
    }
}

/// The crate's message, with the CLI's flag names turned into this API's arguments.
pub(crate) fn message(error: &dyn std::fmt::Display) -> String {
    error.to_string().replace("with --format", "with format=").replace("give --sensor", "give sensor=")
}

/// A serializable value as Python objects, through JSON: numbers as `json` parses
/// them, so a dict equals the parsed JSON the CLI prints.
pub(crate) fn json_to_py<'py>(py: Python<'py>, value: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(|e| EventPointError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

#[pymodule]
fn _eventpoint(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    // Benchmarks refuse a debug build (the test command's).
    m.add("_debug_build", cfg!(debug_assertions))?;
    // The optional formats built in (tests skip what a build lacks).
    m.add("_features", if cfg!(feature = "dsec") { vec!["dsec"] } else { Vec::new() })?;
    m.add("EventPointError", py.get_type::<EventPointError>())?;
    m.add("ReadError", py.get_type::<ReadError>())?;
    m.add("ModelError", py.get_type::<ModelError>())?;
    m.add("NoHomographyError", py.get_type::<NoHomographyError>())?;
    events::register(m)?;
    encode::register(m)?;
    detect::register(m)?;
    tracker::register(m)?;
    Ok(())
}
