//! The structured numpy records the package hands out: events (`t`, `x`, `y`, `p`, the
//! field names Metavision and tonic use) and track points. Each is a `#[repr(C)]` struct
//! whose numpy dtype names its fields at their Rust offsets, so a `Vec` of them becomes
//! an array without a copy.

use std::mem::{offset_of, size_of};

use numpy::{Element, PyArrayDescr, PyArrayDescrMethods};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyDict;

/// One event: time in µs, pixel, polarity (1 ON, 0 OFF); 16 bytes, aligned.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EventRecord {
    /// Time, µs.
    pub t: i64,
    /// Column.
    pub x: u16,
    /// Row.
    pub y: u16,
    /// Polarity: 1 ON, 0 OFF.
    pub p: i8,
    _pad: [u8; 3],
}

impl EventRecord {
    /// The event at `t` µs, pixel `(x, y)`, polarity `p` (1 ON).
    pub fn new(t: i64, x: u16, y: u16, p: u8) -> Self {
        Self { t, x, y, p: p as i8, _pad: [0; 3] }
    }
}

/// A track's point in one frame, as `features.tracks` carries it.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrackRecord {
    /// The track.
    pub track_id: u64,
    /// The `seq` of its first frame.
    pub born_seq: u64,
    /// Its first frame's window end, µs.
    pub born_t_us: i64,
    /// Frames since its first.
    pub age_frames: u64,
    /// Column, pixels.
    pub x: f32,
    /// Row, pixels.
    pub y: f32,
    /// ZNCC of its patches in the previous frame and this one (0 when not refined).
    pub zncc: f32,
    /// The keypoint that shows it in this frame, −1 for none.
    pub keypoint: i32,
    /// Frames in a row without a keypoint of its own.
    pub missed_frames: u32,
    /// Its index among the given points, −1 for a track a keypoint started.
    pub given: i32,
    /// Whether the patches placed it in this frame.
    pub refined: bool,
    _pad: [u8; 7],
}

impl TrackRecord {
    /// A record with every field given (the padding zeroed).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        track_id: u64,
        (born_seq, born_t_us, age_frames): (u64, i64, u64),
        (x, y): (f32, f32),
        zncc: f32,
        keypoint: i32,
        missed_frames: u32,
        given: i32,
        refined: bool,
    ) -> Self {
        Self {
            track_id,
            born_seq,
            born_t_us,
            age_frames,
            x,
            y,
            zncc,
            keypoint,
            missed_frames,
            given,
            refined,
            _pad: [0; 7],
        }
    }
}

/// A match between two frames' keypoints, as a frame's matches carry it.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MatchRecord {
    /// Keypoint index in the earlier frame.
    pub i: u32,
    /// Keypoint index in this frame.
    pub j: u32,
    /// Where the match lies in this frame, pixels.
    pub x: f32,
    /// Where the match lies in this frame, pixels.
    pub y: f32,
    /// Whether the homography keeps it.
    pub inlier: bool,
    _pad: [u8; 3],
}

impl MatchRecord {
    /// The match of keypoints `i` and `j`, lying at `(x, y)` in the later frame.
    pub fn new(i: u32, j: u32, (x, y): (f32, f32), inlier: bool) -> Self {
        Self { i, j, x, y, inlier, _pad: [0; 3] }
    }
}

/// A numpy dtype of `fields` — (name, numpy format, byte offset) — in records of `size`.
fn record_dtype(py: Python<'_>, fields: &[(&str, &str, usize)], size: usize) -> PyResult<Py<PyArrayDescr>> {
    let spec = PyDict::new(py);
    spec.set_item("names", fields.iter().map(|f| f.0).collect::<Vec<_>>())?;
    spec.set_item("formats", fields.iter().map(|f| f.1).collect::<Vec<_>>())?;
    spec.set_item("offsets", fields.iter().map(|f| f.2).collect::<Vec<_>>())?;
    spec.set_item("itemsize", size)?;
    let dtype = PyArrayDescr::new(py, &spec)?;
    debug_assert_eq!(dtype.itemsize(), size);
    Ok(dtype.unbind())
}

/// The dtype of [`EventRecord`].
pub fn event_dtype(py: Python<'_>) -> PyResult<Bound<'_, PyArrayDescr>> {
    static DTYPE: PyOnceLock<Py<PyArrayDescr>> = PyOnceLock::new();
    let fields = [
        ("t", "<i8", offset_of!(EventRecord, t)),
        ("x", "<u2", offset_of!(EventRecord, x)),
        ("y", "<u2", offset_of!(EventRecord, y)),
        ("p", "i1", offset_of!(EventRecord, p)),
    ];
    Ok(DTYPE.get_or_try_init(py, || record_dtype(py, &fields, size_of::<EventRecord>()))?.bind(py).clone())
}

/// The dtype of [`TrackRecord`].
pub fn track_dtype(py: Python<'_>) -> PyResult<Bound<'_, PyArrayDescr>> {
    static DTYPE: PyOnceLock<Py<PyArrayDescr>> = PyOnceLock::new();
    let fields = [
        ("track_id", "<u8", offset_of!(TrackRecord, track_id)),
        ("x", "<f4", offset_of!(TrackRecord, x)),
        ("y", "<f4", offset_of!(TrackRecord, y)),
        ("born_seq", "<u8", offset_of!(TrackRecord, born_seq)),
        ("born_t_us", "<i8", offset_of!(TrackRecord, born_t_us)),
        ("age_frames", "<u8", offset_of!(TrackRecord, age_frames)),
        ("keypoint", "<i4", offset_of!(TrackRecord, keypoint)),
        ("missed_frames", "<u4", offset_of!(TrackRecord, missed_frames)),
        ("refined", "?", offset_of!(TrackRecord, refined)),
        ("zncc", "<f4", offset_of!(TrackRecord, zncc)),
        ("given", "<i4", offset_of!(TrackRecord, given)),
    ];
    Ok(DTYPE.get_or_try_init(py, || record_dtype(py, &fields, size_of::<TrackRecord>()))?.bind(py).clone())
}

/// The dtype of [`MatchRecord`].
pub fn match_dtype(py: Python<'_>) -> PyResult<Bound<'_, PyArrayDescr>> {
    static DTYPE: PyOnceLock<Py<PyArrayDescr>> = PyOnceLock::new();
    let fields = [
        ("i", "<u4", offset_of!(MatchRecord, i)),
        ("j", "<u4", offset_of!(MatchRecord, j)),
        ("x", "<f4", offset_of!(MatchRecord, x)),
        ("y", "<f4", offset_of!(MatchRecord, y)),
        ("inlier", "?", offset_of!(MatchRecord, inlier)),
    ];
    Ok(DTYPE.get_or_try_init(py, || record_dtype(py, &fields, size_of::<MatchRecord>()))?.bind(py).clone())
}

/// Implements numpy's `Element` for a record type with the dtype `$dtype` gives.
macro_rules! record_element {
    ($record:ty, $dtype:ident) => {
        // SAFETY: the record is plain `Copy` data whose dtype names every field at its
        // offset with its exact type, in records of the struct's size.
        unsafe impl Element for $record {
            const IS_COPY: bool = true;

            fn get_dtype(py: Python<'_>) -> Bound<'_, PyArrayDescr> {
                $dtype(py).expect("numpy builds the records' dtype")
            }

            fn clone_ref(&self, _py: Python<'_>) -> Self {
                *self
            }
        }
    };
}

record_element!(EventRecord, event_dtype);
record_element!(TrackRecord, track_dtype);
record_element!(MatchRecord, match_dtype);
