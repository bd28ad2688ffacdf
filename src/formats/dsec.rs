//! DSEC `events.h5`: HDF5 datasets `events/x` (u16), `events/y` (u16), `events/t` (u32,
//! µs after `t_offset`), `events/p` (u8), the scalar `t_offset` (i64 µs) and `ms_to_idx`,
//! compressed with the Blosc (Zstd) filter. Read in slices of the batch size, so memory
//! stays constant. Built with the `dsec` cargo feature (it links the HDF5 C library).
//! DSEC's event cameras are 640×480, the sensor size used unless `--sensor` says otherwise.

use std::path::{Path, PathBuf};

use hdf5_metno as hdf5;

use super::{DecodeReport, Decoder, OutOfSensor, ReadError, ReadOptions};
use crate::events::{EventBatch, SensorSize};

/// The sensor of every DSEC recording.
pub const DSEC_SENSOR: SensorSize = SensorSize::new(640, 480);

/// [`Decoder`] over a DSEC `events.h5`.
pub(crate) struct DsecDecoder {
    path: PathBuf,
    columns: [hdf5::Dataset; 4],
    t_offset_us: i64,
    len: usize,
    next: usize,
    file_bytes: u64,
    sensor: SensorSize,
    policy: OutOfSensor,
    report: DecodeReport,
}

impl DsecDecoder {
    pub fn open(path: &Path, options: &ReadOptions) -> Result<Self, ReadError> {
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
        Ok(Self {
            path: path.to_path_buf(),
            columns,
            t_offset_us,
            len,
            next: 0,
            file_bytes: std::fs::metadata(path).map(|m| m.len()).unwrap_or(0),
            sensor: options.sensor.unwrap_or(DSEC_SENSOR),
            policy: options.out_of_sensor,
            report: DecodeReport::default(),
        })
    }
}

impl Decoder for DsecDecoder {
    fn decode(&mut self, out: &mut EventBatch, batch_events: usize) -> Result<bool, ReadError> {
        if self.next >= self.len {
            return Ok(false);
        }
        let range = self.next..(self.next + batch_events).min(self.len);
        let path = &self.path;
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
            if self.sensor.contains(x[i], y[i]) {
                out.push_raw(self.t_offset_us + t[i] as i64, x[i], y[i], p[i] != 0);
            } else if self.policy == OutOfSensor::Drop {
                self.report.out_of_sensor_dropped += 1;
            } else {
                return Err(ReadError::Corrupt {
                    path: path.clone(),
                    offset: 0,
                    what: format!(
                        "event {} at ({}, {}) lies outside the {} sensor",
                        range.start + i,
                        x[i],
                        y[i],
                        self.sensor
                    ),
                });
            }
        }
        self.next = range.end;
        Ok(true)
    }

    fn position(&self) -> u64 {
        (self.file_bytes as f64 * self.next as f64 / self.len.max(1) as f64) as u64
    }

    fn sensor(&self) -> Option<SensorSize> {
        Some(self.sensor)
    }

    fn report(&self) -> DecodeReport {
        self.report.clone()
    }
}
