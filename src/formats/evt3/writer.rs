//! The EVT 3.0 writer.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::{ROLLOVER_US, TIME_BASE_KEY};
use crate::events::{EventBatch, SensorSize};
use crate::formats::{EventWriter, WriteError};

/// Writes EVT 3.0 with a `%` header: `TIME_HIGH`, `TIME_LOW`, `ADDR_Y` when they change,
/// then one `ADDR_X` per event (no vector words, which every EVT3 reader accepts).
pub struct Evt3Writer<W: Write> {
    out: W,
    path: PathBuf,
    sensor: Option<SensorSize>,
    time_base_us: Option<i64>,
    high: i64,
    low: Option<u16>,
    y: Option<u16>,
    index: u64,
    words: Vec<u8>,
}

impl<W: Write> Evt3Writer<W> {
    /// A writer on `out`; the header is written with the first events.
    pub fn new(out: W, path: &Path, sensor: Option<SensorSize>) -> Result<Self, WriteError> {
        if let Some(s) = sensor
            && (s.width > 2048 || s.height > 2048)
        {
            return Err(WriteError::Unrepresentable {
                path: path.to_path_buf(),
                index: 0,
                what: format!("EVT3 addresses are 11 bits; sensor {s} is too large"),
            });
        }
        Ok(Self {
            out,
            path: path.to_path_buf(),
            sensor,
            time_base_us: None,
            high: 0,
            low: None,
            y: None,
            index: 0,
            words: Vec::with_capacity(1 << 16),
        })
    }

    fn io(&self, source: std::io::Error) -> WriteError {
        WriteError::Io { path: self.path.clone(), source }
    }

    fn write_header(&mut self, time_base_us: i64) -> Result<(), WriteError> {
        let mut h = String::from("% evt 3.0\n");
        if let Some(s) = self.sensor {
            h += &format!("% format EVT3;height={};width={}\n% geometry {s}\n", s.height, s.width);
        }
        h += &format!("% {TIME_BASE_KEY} {time_base_us}\n% end\n");
        self.out.write_all(h.as_bytes()).map_err(|e| self.io(e))?;
        self.time_base_us = Some(time_base_us);
        Ok(())
    }

    fn word(&mut self, w: u16) {
        self.words.extend_from_slice(&w.to_le_bytes());
    }

    fn bad(&self, what: String) -> WriteError {
        WriteError::Unrepresentable { path: self.path.clone(), index: self.index, what }
    }
}

impl<W: Write> EventWriter for Evt3Writer<W> {
    fn write_batch(&mut self, events: &EventBatch) -> Result<(), WriteError> {
        if events.is_empty() {
            return Ok(());
        }
        let base = match self.time_base_us {
            Some(b) => b,
            None => {
                let b = events.t_us[0].div_euclid(ROLLOVER_US) * ROLLOVER_US;
                self.write_header(b)?;
                // Start one step before the first time so its TIME_HIGH is written.
                self.high = -1;
                b
            }
        };
        for i in 0..events.len() {
            let (t, x, y, on) = (events.t_us[i], events.x[i], events.y[i], events.p[i] != 0);
            if x >= 2048 || y >= 2048 {
                return Err(self.bad(format!("address ({x}, {y}) does not fit EVT3's 11 bits")));
            }
            if let Some(s) = self.sensor.filter(|s| !s.contains(x, y)) {
                return Err(self.bad(format!("event at ({x}, {y}) lies outside the {s} sensor")));
            }
            let rel = t - base;
            let high = rel >> 12;
            if high < self.high {
                return Err(
                    self.bad(format!("time {t} us steps back across a 4096 us boundary, which EVT3 cannot encode"))
                );
            }
            if high != self.high {
                // Intermediate TIME_HIGH words keep every step under half the counter
                // range, so readers unwrap rollovers correctly over long gaps.
                while high - self.high > 1024 && self.high >= 0 {
                    self.high += 1024;
                    self.word(0x8000 | (self.high & 0xfff) as u16);
                }
                self.high = high;
                self.word(0x8000 | (high & 0xfff) as u16);
                self.low = None;
            }
            let low = (rel & 0xfff) as u16;
            if self.low != Some(low) {
                self.word(0x6000 | low);
                self.low = Some(low);
            }
            if self.y != Some(y) {
                self.word(y);
                self.y = Some(y);
            }
            self.word(0x2000 | ((on as u16) << 11) | x);
            self.index += 1;
        }
        self.out.write_all(&self.words).map_err(|e| self.io(e))?;
        self.words.clear();
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(), WriteError> {
        if self.time_base_us.is_none() {
            self.write_header(0)?;
        }
        self.out.flush().map_err(|e| self.io(e))
    }
}
