//! DSEC `events.h5`: HDF5 datasets `events/x` (u16), `events/y` (u16), `events/t` (u32,
//! µs after `t_offset`), `events/p` (u8), the scalar `t_offset` (i64 µs) and `ms_to_idx`,
//! compressed with the Blosc (Zstd) filter. Read in slices of the batch size, so memory
//! stays constant. Built with the `dsec` cargo feature (it links the HDF5 C library).
//! DSEC's event cameras are 640×480, the sensor size used unless `--sensor` says otherwise.

use std::path::{Path, PathBuf};

use hdf5_metno as hdf5;

use super::{DecodeReport, Decoder, OutOfSensor, ReadError, ReadOptions, WriteError};
use crate::events::{EventBatch, SensorSize};

/// The sensor of every DSEC recording.
pub const DSEC_SENSOR: SensorSize = SensorSize::new(640, 480);

/// [`Decoder`] over a DSEC `events.h5`.
pub(crate) struct DsecDecoder {
    path: PathBuf,
    columns: EventColumns,
    next: usize,
    file_bytes: u64,
    sensor: SensorSize,
    policy: OutOfSensor,
    report: DecodeReport,
}

impl DsecDecoder {
    pub fn open(path: &Path, options: &ReadOptions) -> Result<Self, ReadError> {
        Ok(Self {
            path: path.to_path_buf(),
            columns: EventColumns::open(path)?,
            next: 0,
            file_bytes: std::fs::metadata(path).map(|m| m.len()).unwrap_or(0),
            sensor: options.sensor.unwrap_or(DSEC_SENSOR),
            policy: options.out_of_sensor,
            report: DecodeReport::default(),
        })
    }
}

/// The datasets of an `events.h5`, checked to be there and of one length.
struct EventColumns {
    file: hdf5::File,
    columns: [hdf5::Dataset; 4],
    t_offset_us: i64,
    len: usize,
}

impl EventColumns {
    fn open(path: &Path) -> Result<Self, ReadError> {
        let bad = |what: String| ReadError::corrupt(path, 0, what);
        let file = hdf5::File::open(path).map_err(|e| bad(format!("not a readable HDF5 file: {e}")))?;
        let dataset = |name: &str| file.dataset(name).map_err(|e| bad(format!("DSEC dataset `{name}` missing: {e}")));
        let columns = [dataset("events/x")?, dataset("events/y")?, dataset("events/t")?, dataset("events/p")?];
        let len = columns[0].size();
        if let Some(c) = columns.iter().find(|c| c.size() != len) {
            return Err(bad(format!(
                "DSEC columns differ in length: `{}` has {}, events/x has {len}",
                c.name(),
                c.size()
            )));
        }
        let t_offset_us =
            dataset("t_offset")?.read_scalar::<i64>().map_err(|e| bad(format!("DSEC `t_offset`: {e}")))?;
        Ok(Self { file, columns, t_offset_us, len })
    }

    /// Events `range` of the file, times on the absolute clock (`t_offset` added).
    fn read(&self, path: &Path, range: std::ops::Range<usize>, out: &mut EventBatch) -> Result<(), ReadError> {
        let read_err = |name: &str, e: hdf5::Error| {
            ReadError::corrupt(path, 0, format!("DSEC `{name}`, events {}..{}: {e}", range.start, range.end))
        };
        let [cx, cy, ct, cp] = &self.columns;
        let x = cx.read_slice_1d::<u16, _>(range.clone()).map_err(|e| read_err("events/x", e))?;
        let y = cy.read_slice_1d::<u16, _>(range.clone()).map_err(|e| read_err("events/y", e))?;
        let t = ct.read_slice_1d::<u32, _>(range.clone()).map_err(|e| read_err("events/t", e))?;
        let p = cp.read_slice_1d::<u8, _>(range.clone()).map_err(|e| read_err("events/p", e))?;
        out.reserve(range.len());
        for i in 0..range.len() {
            out.push_raw(self.t_offset_us + t[i] as i64, x[i], y[i], p[i] != 0);
        }
        Ok(())
    }
}

/// A DSEC `events.h5` read by time: `ms_to_idx` (for each millisecond after `t_offset`,
/// the index of its first event) finds a window's events without reading those before
/// it, as DSEC's own `EventSlicer` does. For evaluations that take windows at given
/// times (disparity timestamps); streaming reads go through [`super::EventReader`].
pub struct DsecEvents {
    path: PathBuf,
    columns: EventColumns,
    ms_to_idx: Vec<u64>,
}

impl DsecEvents {
    /// Opens `path`; an error names a missing dataset, `ms_to_idx` included.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let columns = EventColumns::open(path)?;
        let bad = |what: String| ReadError::corrupt(path, 0, what);
        let index = columns.file.dataset("ms_to_idx").map_err(|e| {
            bad(format!("DSEC dataset `ms_to_idx` missing (it indexes the events by millisecond): {e}"))
        })?;
        let ms_to_idx = index.read_raw::<u64>().map_err(|e| bad(format!("DSEC `ms_to_idx`: {e}")))?;
        if let Some(k) = ms_to_idx.windows(2).position(|w| w[0] > w[1]) {
            return Err(bad(format!("DSEC `ms_to_idx` decreases at millisecond {}", k + 1)));
        }
        if let Some(&last) = ms_to_idx.last().filter(|&&i| i as usize > columns.len) {
            return Err(bad(format!("DSEC `ms_to_idx` points at event {last} of {}", columns.len)));
        }
        Ok(Self { path: path.to_path_buf(), columns, ms_to_idx })
    }

    /// Events in the file.
    pub fn len(&self) -> usize {
        self.columns.len
    }

    /// Whether the file has no events.
    pub fn is_empty(&self) -> bool {
        self.columns.len == 0
    }

    /// The absolute time of relative time zero, µs.
    pub fn t_offset_us(&self) -> i64 {
        self.columns.t_offset_us
    }

    /// The events with `t0_us <= t < t1_us` (absolute times), in file order.
    pub fn window(&self, t0_us: i64, t1_us: i64) -> Result<EventBatch, ReadError> {
        let mut out = EventBatch::default();
        let (rel0, rel1) = (t0_us - self.t_offset_us(), t1_us - self.t_offset_us());
        if rel1 <= 0 || t1_us <= t0_us {
            return Ok(out);
        }
        // The candidate range from the millisecond index, then exact bounds from `t`.
        let index = |ms: i64| self.ms_to_idx.get(ms.max(0) as usize).map_or(self.len(), |&i| i as usize);
        let (from, to) = (index(rel0.div_euclid(1000)), index((rel1 + 999).div_euclid(1000)));
        if from >= to {
            return Ok(out);
        }
        self.columns.read(&self.path, from..to, &mut out)?;
        let start = out.t_us.partition_point(|&t| t < t0_us);
        let end = out.t_us.partition_point(|&t| t < t1_us);
        Ok(out.slice(start..end))
    }
}

/// Writes `events` (sorted by time, at or after `t_offset_us`) as a DSEC `events.h5`:
/// the columns Blosc-Zstd compressed as DSEC distributes them, `t_offset`, and
/// `ms_to_idx` up to the millisecond after the last event.
pub fn write_events_h5(path: &Path, events: &EventBatch, t_offset_us: i64) -> Result<(), WriteError> {
    let io = |e: hdf5::Error| WriteError::Io { path: path.to_path_buf(), source: std::io::Error::other(e.to_string()) };
    let mut t_rel = Vec::with_capacity(events.len());
    for (index, &t) in events.t_us.iter().enumerate() {
        let rel = u32::try_from(t - t_offset_us).map_err(|_| WriteError::Unrepresentable {
            path: path.to_path_buf(),
            index: index as u64,
            what: format!("time {t} us is not within 2^32 us after t_offset {t_offset_us}"),
        })?;
        t_rel.push(rel);
    }
    let last_ms = t_rel.last().map_or(0, |&t| t as usize / 1000 + 1);
    let ms_to_idx: Vec<u64> =
        (0..=last_ms).map(|ms| t_rel.partition_point(|&t| (t as usize) < ms * 1000) as u64).collect();
    let file = hdf5::File::create(path).map_err(io)?;
    let group = file.create_group("events").map_err(io)?;
    let chunk = events.len().clamp(1, 1 << 16);
    macro_rules! column {
        ($name:literal, $data:expr) => {
            group
                .new_dataset_builder()
                .chunk(chunk)
                .blosc_zstd(5, true)
                .with_data(&$data[..])
                .create($name)
                .map_err(io)?
        };
    }
    column!("x", events.x);
    column!("y", events.y);
    column!("t", t_rel);
    column!("p", events.p);
    file.new_dataset::<i64>().create("t_offset").map_err(io)?.write_scalar(&t_offset_us).map_err(io)?;
    file.new_dataset_builder().with_data(&ms_to_idx[..]).create("ms_to_idx").map_err(io)?;
    Ok(())
}

impl Decoder for DsecDecoder {
    fn decode(&mut self, out: &mut EventBatch, batch_events: usize) -> Result<bool, ReadError> {
        if self.next >= self.columns.len {
            return Ok(false);
        }
        let range = self.next..(self.next + batch_events).min(self.columns.len);
        let first_new = out.len();
        self.columns.read(&self.path, range.clone(), out)?;
        // Events outside the sensor: dropped and counted, or an error naming the event.
        let mut kept = first_new;
        for i in first_new..out.len() {
            let (x, y) = (out.x[i], out.y[i]);
            if self.sensor.contains(x, y) {
                (out.t_us[kept], out.x[kept], out.y[kept], out.p[kept]) = (out.t_us[i], x, y, out.p[i]);
                kept += 1;
            } else if self.policy == OutOfSensor::Drop {
                self.report.out_of_sensor_dropped += 1;
            } else {
                let what = format!(
                    "event {} at ({x}, {y}) lies outside the {} sensor",
                    range.start + i - first_new,
                    self.sensor
                );
                return Err(ReadError::Corrupt { path: self.path.clone(), offset: 0, what });
            }
        }
        out.t_us.truncate(kept);
        out.x.truncate(kept);
        out.y.truncate(kept);
        out.p.truncate(kept);
        self.next = range.end;
        Ok(true)
    }

    fn position(&self) -> u64 {
        (self.file_bytes as f64 * self.next as f64 / self.columns.len.max(1) as f64) as u64
    }

    fn sensor(&self) -> Option<SensorSize> {
        Some(self.sensor)
    }

    fn report(&self) -> DecodeReport {
        self.report.clone()
    }
}
