//! Events between files, numpy and the crate: `read` (a whole file), `EventReader`
//! (slices of a file in bounded memory), `count_events` (the reader alone, no array), and
//! numpy events back into an [`EventBatch`] for the functions that take events.

use std::ffi::CString;
use std::path::PathBuf;

use eventpoint::EventBatch;
use eventpoint::formats::{self, DecodeReport, Format, OutOfSensor, ReadOptions};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::{PyStopIteration, PyTypeError, PyUserWarning, PyValueError};
use pyo3::prelude::*;

use crate::records::{EventRecord, event_dtype, track_dtype};
use crate::{ReadError, message, sensor_arg};

/// The read options of the keyword arguments every reading call takes.
fn read_options(
    format: Option<&str>,
    sensor: Option<&Bound<'_, PyAny>>,
    topic: Option<String>,
    out_of_sensor: &str,
) -> PyResult<ReadOptions> {
    let format = match format {
        None => None,
        Some(name) => {
            Some(Format::ALL.into_iter().find(|f| f.name() == name.to_ascii_lowercase()).ok_or_else(|| {
                let names: Vec<_> = Format::ALL.iter().map(|f| f.name()).collect();
                PyValueError::new_err(format!("format {name:?}: use one of {}", names.join(", ")))
            })?)
        }
    };
    let out_of_sensor = match out_of_sensor {
        "error" => OutOfSensor::Error,
        "drop" => OutOfSensor::Drop,
        other => return Err(PyValueError::new_err(format!("out_of_sensor {other:?}: use \"error\" or \"drop\""))),
    };
    let sensor = sensor.map(sensor_arg).transpose()?;
    Ok(ReadOptions { format, sensor, out_of_sensor, topic, ..ReadOptions::default() })
}

/// The crate's read error as the package's exception.
fn read_error(e: formats::ReadError) -> PyErr {
    ReadError::new_err(message(&e))
}

/// A Python warning for each thing the reader repaired or skipped, so that nothing is
/// lost silently.
fn warn_losses(py: Python<'_>, path: &std::path::Path, report: &DecodeReport) -> PyResult<()> {
    for loss in report.losses() {
        let text = CString::new(format!("{}: {loss}", path.display())).unwrap_or_default();
        PyErr::warn(py, &py.get_type::<PyUserWarning>(), &text, 1)?;
    }
    Ok(())
}

/// Appends `batch[range]` to `out` as records.
fn append_records(batch: &EventBatch, range: std::ops::Range<usize>, out: &mut Vec<EventRecord>) {
    let (t, x) = (&batch.t_us[range.clone()], &batch.x[range.clone()]);
    let (y, p) = (&batch.y[range.clone()], &batch.p[range]);
    out.reserve(t.len());
    out.extend(t.iter().zip(x).zip(y).zip(p).map(|(((&t, &x), &y), &p)| EventRecord::new(t, x, y, p)));
}

/// Opens `path` and hands each decoded batch to `each`; what the reader repaired or
/// skipped at the end.
fn for_each_batch(
    path: &std::path::Path,
    options: &ReadOptions,
    mut each: impl FnMut(&EventBatch),
) -> Result<DecodeReport, formats::ReadError> {
    let mut reader = formats::EventReader::open(path, options)?;
    let mut batch = EventBatch::default();
    while reader.next_batch(&mut batch)? {
        each(&batch);
    }
    Ok(reader.report())
}

/// Every event of `path` as a structured array with fields ``t`` (int64, µs), ``x``,
/// ``y`` (uint16) and ``p`` (int8, 1 ON, 0 OFF): ``eventpoint.EVENT_DTYPE``.
///
/// Reads every format the ``eventpoint`` CLI reads: EVT2, EVT3, DAT, AEDAT4, RPG text,
/// CSV, npy, N-Caltech101 bin, ROS 2 MCAP logs and rosbag2 bags (and DSEC ``events.h5``
/// in a build with the ``dsec`` feature). ``format`` names one instead of detecting it;
/// ``sensor`` — ``(width, height)`` or ``"WIDTHxHEIGHT"`` — sizes files that do not say;
/// ``topic`` picks the camera of a ROS 2 log with several; ``out_of_sensor="drop"``
/// drops (and counts) events outside the sensor instead of raising. What the reader
/// repaired or skipped is given as a ``UserWarning``; the sensor size is
/// ``EventReader(path).sensor``.
///
/// Raises ``ReadError`` naming the file and the byte offset or line of bad input.
#[pyfunction]
#[pyo3(signature = (path, format=None, sensor=None, topic=None, out_of_sensor="error"))]
fn read<'py>(
    py: Python<'py>,
    path: PathBuf,
    format: Option<&str>,
    sensor: Option<&Bound<'py, PyAny>>,
    topic: Option<String>,
    out_of_sensor: &str,
) -> PyResult<Bound<'py, PyArray1<EventRecord>>> {
    let options = read_options(format, sensor, topic, out_of_sensor)?;
    let mut records = Vec::new();
    let report = py
        .detach(|| for_each_batch(&path, &options, |batch| append_records(batch, 0..batch.len(), &mut records)))
        .map_err(read_error)?;
    warn_losses(py, &path, &report)?;
    Ok(PyArray1::from_vec(py, records))
}

/// How many events `path` holds: the reader alone, decoding into its own batches and
/// making no array (what ``read`` costs beyond it is the array).
#[pyfunction]
#[pyo3(signature = (path, format=None, sensor=None, topic=None, out_of_sensor="error"))]
fn count_events(
    py: Python<'_>,
    path: PathBuf,
    format: Option<&str>,
    sensor: Option<&Bound<'_, PyAny>>,
    topic: Option<String>,
    out_of_sensor: &str,
) -> PyResult<u64> {
    let options = read_options(format, sensor, topic, out_of_sensor)?;
    let mut n = 0u64;
    py.detach(|| for_each_batch(&path, &options, |batch| n += batch.len() as u64)).map_err(read_error)?;
    Ok(n)
}

/// The benchmarks' baseline: the Rust reader loading `path` into its own columns
/// ([`formats::read_file`]) and dropping them, as a Rust program reading a whole file
/// does; the count.
#[pyfunction]
fn _read_into_columns(py: Python<'_>, path: PathBuf) -> PyResult<usize> {
    py.detach(|| formats::read_file(&path).map(|(events, _)| events.len())).map_err(read_error)
}

/// How an [`EventReader`] cuts the stream.
#[derive(Clone, Copy, Debug)]
enum Slicing {
    /// As the reader decodes it.
    Batches,
    /// Windows of this many µs, back to back from the first event.
    Window { window_us: i64 },
    /// This many events a slice.
    Count { n_events: usize },
}

/// Iterates over an event file in slices without loading it whole: each item is an
/// array of ``EVENT_DTYPE`` (see ``read``), so a recording of any length streams in
/// bounded memory.
///
/// ``window_us`` gives back-to-back windows ``[t0 + k·window_us, t0 + (k+1)·window_us)``
/// from the first event (empty arrays where no event fell), ``n_events`` slices of that
/// many events (the last may be shorter); neither: the batches as decoded. Other
/// arguments as for ``read``. ``sensor``, ``format`` and ``report`` tell what the file
/// is and what the reader repaired or skipped so far.
#[pyclass(module = "eventpoint")]
pub struct EventReader {
    /// In a mutex only for the type: Python objects may be shared between threads,
    /// and every call that reads holds the object exclusively anyway.
    reader: std::sync::Mutex<formats::EventReader>,
    path: PathBuf,
    slicing: Slicing,
    /// Events read and not yet handed out: `pending[next..]`.
    pending: EventBatch,
    next: usize,
    /// The current window's start (window slicing).
    window_t0_us: Option<i64>,
    /// The file has no more events.
    drained: bool,
    batch: EventBatch,
}

impl EventReader {
    /// The file's reader (a panic in another call cannot have left it half-updated in
    /// a way that matters to these reads of its state).
    fn file(&self) -> std::sync::MutexGuard<'_, formats::EventReader> {
        self.reader.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Reads one more batch into `pending`; false at the end of the file.
    fn read_more(&mut self) -> Result<bool, formats::ReadError> {
        if self.drained {
            return Ok(false);
        }
        if self.next > 0 && self.next * 2 >= self.pending.len() {
            let rest = self.pending.slice(self.next..self.pending.len());
            (self.pending, self.next) = (rest, 0);
        }
        if !self.reader.get_mut().unwrap_or_else(|p| p.into_inner()).next_batch(&mut self.batch)? {
            self.drained = true;
            return Ok(false);
        }
        self.pending.extend_from(&self.batch);
        Ok(true)
    }

    /// The next slice's events, `None` at the end.
    fn next_slice(&mut self) -> Result<Option<Vec<EventRecord>>, formats::ReadError> {
        let end = match self.slicing {
            Slicing::Batches => {
                while self.next == self.pending.len() {
                    if !self.read_more()? {
                        return Ok(None);
                    }
                }
                self.pending.len()
            }
            Slicing::Count { n_events } => {
                while self.pending.len() - self.next < n_events && self.read_more()? {}
                if self.next == self.pending.len() {
                    return Ok(None);
                }
                (self.next + n_events).min(self.pending.len())
            }
            Slicing::Window { window_us } => {
                while self.next == self.pending.len() {
                    if !self.read_more()? {
                        return Ok(None);
                    }
                }
                let t0 = *self.window_t0_us.get_or_insert(self.pending.t_us[self.next]);
                let t1 = t0.saturating_add(window_us);
                let end = loop {
                    let after = self.pending.t_us[self.next..].iter().position(|&t| t >= t1);
                    match after {
                        Some(k) => break self.next + k,
                        None if self.read_more()? => continue,
                        None => break self.pending.len(),
                    }
                };
                self.window_t0_us = Some(t1);
                end
            }
        };
        let mut records = Vec::with_capacity(end - self.next);
        append_records(&self.pending, self.next..end, &mut records);
        self.next = end;
        Ok(Some(records))
    }
}

#[pymethods]
impl EventReader {
    #[new]
    #[pyo3(signature = (path, window_us=None, n_events=None, format=None, sensor=None, topic=None, out_of_sensor="error"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        path: PathBuf,
        window_us: Option<i64>,
        n_events: Option<usize>,
        format: Option<&str>,
        sensor: Option<&Bound<'_, PyAny>>,
        topic: Option<String>,
        out_of_sensor: &str,
    ) -> PyResult<Self> {
        let slicing = match (window_us, n_events) {
            (Some(_), Some(_)) => return Err(PyValueError::new_err("give window_us or n_events, not both")),
            (Some(w), None) if w <= 0 => return Err(PyValueError::new_err(format!("window_us {w} must be positive"))),
            (None, Some(0)) => return Err(PyValueError::new_err("n_events must be positive")),
            (Some(window_us), None) => Slicing::Window { window_us },
            (None, Some(n_events)) => Slicing::Count { n_events },
            (None, None) => Slicing::Batches,
        };
        let options = read_options(format, sensor, topic, out_of_sensor)?;
        let reader = py.detach(|| formats::EventReader::open(&path, &options)).map_err(read_error)?;
        Ok(Self {
            reader: std::sync::Mutex::new(reader),
            path,
            slicing,
            pending: EventBatch::default(),
            next: 0,
            window_t0_us: None,
            drained: false,
            batch: EventBatch::default(),
        })
    }

    /// The sensor size ``(width, height)`` from the file or the ``sensor`` argument;
    /// ``None`` if neither says.
    #[getter]
    fn sensor(&self) -> Option<(u16, u16)> {
        self.file().sensor().map(|s| (s.width, s.height))
    }

    /// The file's format, as ``read``'s ``format`` names it.
    #[getter]
    fn format(&self) -> &'static str {
        self.file().format().name()
    }

    /// What the reader repaired or skipped so far, by kind (counts).
    #[getter]
    fn report<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        crate::json_to_py(py, &self.file().report())
    }

    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(mut slf: PyRefMut<'py, Self>, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<EventRecord>>> {
        let this = &mut *slf;
        match py.detach(|| this.next_slice()).map_err(read_error)? {
            Some(records) => Ok(PyArray1::from_vec(py, records)),
            None => {
                let report = this.file().report();
                warn_losses(py, &this.path, &report)?;
                Err(PyStopIteration::new_err(()))
            }
        }
    }

    fn __repr__(&self) -> String {
        let file = self.file();
        let sensor = file.sensor().map_or("unknown size".into(), |s| s.to_string());
        format!("EventReader({:?}, {}, {sensor}, {:?})", self.path.display(), file.format().name(), self.slicing)
    }
}

/// Events given to a function as a numpy array: ``EVENT_DTYPE`` itself, or any
/// structured array with fields ``t`` (µs), ``x``, ``y`` and ``p`` (ON where > 0, so
/// Metavision's and tonic's arrays too); with `window` `(t0_us, t1_us)`, only the events
/// with `t0_us <= t < t1_us` (found by bisection: the times sorted, as files give them).
pub fn batch_from_events(events: &Bound<'_, PyAny>, window: Option<(i64, i64)>) -> PyResult<EventBatch> {
    let py = events.py();
    let within = |t: &dyn Fn(usize) -> i64, n: usize| -> std::ops::Range<usize> {
        let Some((t0_us, t1_us)) = window else { return 0..n };
        let first_at_or_after = |limit: i64| {
            let (mut lo, mut hi) = (0, n);
            while lo < hi {
                let mid = (lo + hi) / 2;
                if t(mid) < limit { lo = mid + 1 } else { hi = mid }
            }
            lo
        };
        let start = first_at_or_after(t0_us);
        start..first_at_or_after(t1_us).max(start)
    };
    if let Ok(array) = events.cast::<PyArray1<EventRecord>>() {
        let records = array.readonly();
        let records = records.as_slice()?;
        let range = within(&|k| records[k].t, records.len());
        let mut batch = EventBatch::with_capacity(range.len());
        for r in &records[range] {
            batch.push_raw(r.t, r.x, r.y, r.p > 0);
        }
        return Ok(batch);
    }
    let np = py.import("numpy")?;
    let field = |name: &str| -> PyResult<Bound<'_, PyAny>> {
        events.get_item(name).map_err(|_| {
            PyTypeError::new_err(format!(
                "events must be a structured array with fields t, x, y, p (eventpoint.EVENT_DTYPE); no field {name:?}"
            ))
        })
    };
    let column = |name: &str| -> PyResult<PyReadonlyArray1<'_, i64>> {
        let values = np.call_method1("ascontiguousarray", (field(name)?, "int64"))?;
        Ok(values.cast_into::<PyArray1<i64>>()?.readonly())
    };
    let (t, x, y) = (column("t")?, column("x")?, column("y")?);
    let on = np
        .call_method1("ascontiguousarray", (field("p")?.rich_compare(0, pyo3::basic::CompareOp::Gt)?,))?
        .cast_into::<PyArray1<bool>>()?
        .readonly();
    let n = t.len();
    if [x.len(), y.len(), on.len()] != [n; 3] {
        return Err(PyValueError::new_err("events: the fields t, x, y, p differ in length"));
    }
    let (t, x, y, on) = (t.as_slice()?, x.as_slice()?, y.as_slice()?, on.as_slice()?);
    let range = within(&|k| t[k], n);
    let mut batch = EventBatch::with_capacity(range.len());
    for k in range {
        let (Ok(column), Ok(row)) = (u16::try_from(x[k]), u16::try_from(y[k])) else {
            return Err(PyValueError::new_err(format!(
                "events[{k}]: pixel ({}, {}) is not a sensor pixel",
                x[k], y[k]
            )));
        };
        batch.push_raw(t[k], column, row, on[k]);
    }
    Ok(batch)
}

/// Adds this module's functions, class and dtypes to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read, m)?)?;
    m.add_function(wrap_pyfunction!(count_events, m)?)?;
    m.add_function(wrap_pyfunction!(_read_into_columns, m)?)?;
    m.add_class::<EventReader>()?;
    m.add("EVENT_DTYPE", event_dtype(m.py())?)?;
    m.add("TRACK_DTYPE", track_dtype(m.py())?)?;
    Ok(())
}
