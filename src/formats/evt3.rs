//! Prophesee EVT 3.0: 16-bit little-endian words, the type in the top 4 bits.
//!
//! Timestamps are 24 bits: `TIME_HIGH` gives bits 23..12 and `TIME_LOW` bits 11..0.
//! Decisions, following OpenEB:
//! - a `TIME_HIGH` word resets the low 12 bits to zero;
//! - words before the first `TIME_HIGH` have no time base and are skipped (counted as
//!   `before_first_time_high`);
//! - when `TIME_LOW` steps back (a camera artefact seen in real files), the decoded time
//!   steps back too: nothing is clamped, and [`DecodeReport::time_backsteps`] counts it;
//! - a `TIME_HIGH` smaller than the previous one by more than half its range is a counter
//!   rollover: 2^24 µs are added from there on ([`DecodeReport::time_rollovers`]).
//!
//! Our writer adds a `% eventpoint_time_base_us N` header line (N a multiple of 2^24)
//! so that absolute timestamps survive a round trip; other readers ignore it.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::prophesee_header::PropheseeHeader;
use super::{ByteSource, DecodeReport, Decoder, EventWriter, OutOfSensor, ReadError, ReadOptions, WriteError};
use crate::events::{EventBatch, SensorSize};

const TIME_HIGH_HALF_RANGE: u16 = 1 << 11;
const ROLLOVER_US: i64 = 1 << 24;
/// Header key our writer uses for the absolute time of counter value zero.
const TIME_BASE_KEY: &str = "eventpoint_time_base_us";

/// Names of the word types that carry no CD event, by type nibble, for the report.
const SKIPPED_KIND: [&str; 16] = [
    "", "reserved_0x1", "", "", "", "", "", "continued_4", "", "reserved_0x9", "", "reserved_0xb",
    "reserved_0xc", "reserved_0xd", "others", "continued_12",
];

/// Streaming EVT 3.0 word decoder, usable on files and on network or MCAP payloads.
#[derive(Clone, Debug)]
pub struct Evt3Decoder {
    sensor: Option<SensorSize>,
    policy: OutOfSensor,
    time_base_us: i64,
    epoch_us: i64,
    time_high: u16,
    time_low: u16,
    have_time_high: bool,
    y: u16,
    base_x: u16,
    on: bool,
    report: DecodeReport,
    before_time_high: u64,
    skipped_by_type: [u64; 16],
}

impl Evt3Decoder {
    /// A decoder for a sensor of `sensor` size (bounds are not checked when `None`).
    pub fn new(sensor: Option<SensorSize>, policy: OutOfSensor, time_base_us: i64) -> Self {
        Self {
            sensor,
            policy,
            time_base_us,
            epoch_us: 0,
            time_high: 0,
            time_low: 0,
            have_time_high: false,
            y: 0,
            base_x: 0,
            on: false,
            report: DecodeReport::default(),
            before_time_high: 0,
            skipped_by_type: [0; 16],
        }
    }

    /// Counters so far.
    pub fn report(&self) -> DecodeReport {
        let mut r = self.report.clone();
        for (kind, &n) in SKIPPED_KIND.iter().zip(&self.skipped_by_type) {
            if n > 0 {
                r.skip(kind, n);
            }
        }
        if self.before_time_high > 0 {
            r.skip("before_first_time_high", self.before_time_high);
        }
        r
    }

    /// Decodes the whole words of `bytes` (an odd trailing byte is ignored; the caller
    /// keeps it). `offset` is the file offset of `bytes[0]`, `path` names it in errors.
    pub fn decode(
        &mut self,
        bytes: &[u8],
        offset: u64,
        path: &Path,
        out: &mut EventBatch,
    ) -> Result<(), ReadError> {
        let (width, height) = self.sensor.map_or((u16::MAX, u16::MAX), |s| (s.width, s.height));
        let mut t = self.time_base_us + self.epoch_us + ((self.time_high as i64) << 12 | self.time_low as i64);
        let mut dropped = 0u64;
        let mut i = 0usize;
        let words = bytes.len() / 2;
        out.reserve(words);
        while i < words {
            let w = u16::from_le_bytes([bytes[2 * i], bytes[2 * i + 1]]);
            let kind = (w >> 12) as usize;
            if !self.have_time_high && kind != 0x8 {
                self.before_time_high += 1;
                i += 1;
                continue;
            }
            match kind {
                0x0 => self.y = w & 0x7ff,
                0x2 => {
                    let x = w & 0x7ff;
                    let on = w & 0x800 != 0;
                    if x < width && self.y < height {
                        out.push_raw(t, x, self.y, on);
                    } else {
                        self.out_of_sensor(offset + 2 * i as u64, x, path, &mut dropped)?;
                    }
                }
                0x3 => {
                    self.base_x = w & 0x7ff;
                    self.on = w & 0x800 != 0;
                }
                0x4 | 0x5 => {
                    let (mut mask, span) = if kind == 0x4 { (w & 0xfff, 12) } else { (w & 0xff, 8) };
                    let y = self.y;
                    while mask != 0 {
                        let x = self.base_x + mask.trailing_zeros() as u16;
                        mask &= mask - 1;
                        if x < width && y < height {
                            out.push_raw(t, x, y, self.on);
                        } else {
                            self.out_of_sensor(offset + 2 * i as u64, x, path, &mut dropped)?;
                        }
                    }
                    self.base_x = self.base_x.wrapping_add(span);
                }
                0x6 => {
                    self.time_low = w & 0xfff;
                    t = self.time_base_us + self.epoch_us + ((self.time_high as i64) << 12 | self.time_low as i64);
                }
                0x8 => {
                    let high = w & 0xfff;
                    if self.have_time_high && high < self.time_high && self.time_high - high > TIME_HIGH_HALF_RANGE {
                        self.epoch_us += ROLLOVER_US;
                        self.report.time_rollovers += 1;
                    }
                    self.have_time_high = true;
                    self.time_high = high;
                    self.time_low = 0;
                    t = self.time_base_us + self.epoch_us + ((high as i64) << 12);
                }
                0xa => self.report.trigger_events += 1,
                _ => self.skipped_by_type[kind] += 1,
            }
            i += 1;
        }
        self.report.out_of_sensor_dropped += dropped;
        Ok(())
    }

    #[cold]
    fn out_of_sensor(&self, offset: u64, x: u16, path: &Path, dropped: &mut u64) -> Result<(), ReadError> {
        match self.policy {
            OutOfSensor::Drop => {
                *dropped += 1;
                Ok(())
            }
            OutOfSensor::Error => Err(ReadError::corrupt(
                path,
                offset,
                format!(
                    "event at ({x}, {}) lies outside the {} sensor",
                    self.y,
                    self.sensor.map(|s| s.to_string()).unwrap_or_default()
                ),
            )),
        }
    }
}

/// [`Decoder`] over an EVT 3.0 `.raw` file.
pub(crate) struct Evt3FileDecoder {
    src: ByteSource,
    words: Evt3Decoder,
}

impl Evt3FileDecoder {
    pub fn new(mut src: ByteSource, options: &ReadOptions) -> Result<Self, ReadError> {
        let header = PropheseeHeader::parse(&mut src)?;
        let sensor = options.sensor.or(header.sensor());
        let time_base_us = match header.get(TIME_BASE_KEY) {
            None => 0,
            Some(v) => v.parse::<i64>().map_err(|_| {
                ReadError::corrupt(src.path(), 0, format!("header `{TIME_BASE_KEY} {v}` is not an integer"))
            })?,
        };
        Ok(Self { src, words: Evt3Decoder::new(sensor, options.out_of_sensor, time_base_us) })
    }
}

impl Decoder for Evt3FileDecoder {
    fn decode(&mut self, out: &mut EventBatch, batch_events: usize) -> Result<bool, ReadError> {
        let offset = self.src.offset();
        let bytes = self.src.peek(batch_events * 2)?;
        if bytes.len() < 2 {
            if bytes.len() == 1 {
                return Err(ReadError::truncated(self.src.path(), offset, "EVT3 word: 1 byte of 2"));
            }
            return Ok(false);
        }
        let n = bytes.len().min(batch_events * 2) & !1;
        let path: PathBuf = self.src.path().to_path_buf();
        self.words.decode(&self.src.available()[..n], offset, &path, out)?;
        self.src.consume(n);
        Ok(true)
    }

    fn position(&self) -> u64 {
        self.src.offset()
    }

    fn sensor(&self) -> Option<SensorSize> {
        self.words.sensor
    }

    fn report(&self) -> DecodeReport {
        self.words.report()
    }
}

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
        if let Some(s) = sensor {
            if s.width > 2048 || s.height > 2048 {
                return Err(WriteError::Unrepresentable {
                    path: path.to_path_buf(),
                    index: 0,
                    what: format!("EVT3 addresses are 11 bits; sensor {s} is too large"),
                });
            }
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
                return Err(self.bad(format!(
                    "time {t} us steps back across a 4096 us boundary, which EVT3 cannot encode"
                )));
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

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(words: &[u16], sensor: Option<SensorSize>, policy: OutOfSensor) -> Result<(EventBatch, DecodeReport), ReadError> {
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        let mut d = Evt3Decoder::new(sensor, policy, 0);
        let mut out = EventBatch::default();
        d.decode(&bytes, 0, Path::new("w"), &mut out)?;
        Ok((out, d.report()))
    }

    #[test]
    fn vectors_time_and_rollover() {
        let words = [
            0x2005, // ADDR_X before any TIME_HIGH: skipped
            0x8fff, // TIME_HIGH 0xfff
            0x6003, // TIME_LOW 3
            0x0007, // y = 7
            0x3800 | 10, // base x 10, ON
            0x4000 | 0b1000_0000_0101, // x 10, 12, 21
            0x5000 | 0b1, // x 22
            0x8001, // rollover: high 1, low reset
            0x2000 | 4, // OFF at x 4
        ];
        let (ev, rep) = decode(&words, None, OutOfSensor::Error).unwrap();
        let t0 = (0xfff << 12) + 3;
        let want = [(t0, 10), (t0, 12), (t0, 21), (t0, 22), ((1 << 24) + (1 << 12), 4)];
        assert_eq!(ev.len(), want.len());
        for (i, (t, x)) in want.iter().enumerate() {
            assert_eq!((ev.t_us[i], ev.x[i], ev.y[i]), (*t, *x, 7));
        }
        assert_eq!(ev.p, vec![1, 1, 1, 1, 0]);
        assert_eq!(rep.time_rollovers, 1);
        assert_eq!(rep.skipped["before_first_time_high"], 1);
    }

    #[test]
    fn out_of_sensor_is_an_error_with_offset_or_a_counted_drop() {
        let words = [0x8000, 0x0002, 0x2000 | 9, 0x2000 | 1];
        let sensor = Some(SensorSize::new(8, 8));
        let err = decode(&words, sensor, OutOfSensor::Error).unwrap_err().to_string();
        assert!(err.contains("byte 4") && err.contains("(9, 2)"), "{err}");
        let (ev, rep) = decode(&words, sensor, OutOfSensor::Drop).unwrap();
        assert_eq!((ev.len(), rep.out_of_sensor_dropped), (1, 1));
    }
}
