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
const SKIPPED_KIND: [&str; 16] =
    ["", "reserved", "", "", "", "", "", "", "", "", "", "", "", "", "others", "continued"];

/// Words decoded per inner block; the scratch columns hold the most events a block can
/// give (12 per word, all vector words).
const BLOCK_WORDS: usize = 1024;
const SCRATCH_EVENTS: usize = 16 * 1024;
/// Scratch indices are masked so the compiler drops bounds checks; a block never
/// yields more than `12 * BLOCK_WORDS < SCRATCH_EVENTS` events, so nothing wraps.
const SCRATCH_MASK: usize = SCRATCH_EVENTS - 1;

/// Per word type: which time bits survive, and the factor that places the word's value
/// (TIME_LOW replaces bits 11..0; TIME_HIGH sets bits 23..12 and clears 11..0; other
/// words leave the time alone).
const TIME_RULE: [(i64, i64); 16] = {
    let mut r = [(!0i64, 0i64); 16];
    r[0x6] = (!0xfff, 1);
    r[0x8] = (0, 1 << 12);
    r
};
/// Counters of the words that carry no CD event, packed in 16-bit lanes of one u64
/// (a block has fewer than 2^16 words): triggers, OTHERS, CONTINUED, reserved types.
const TALLY: [u64; 16] = {
    let mut t = [0u64; 16];
    t[0xa] = 1;
    t[0xe] = 1 << 16;
    t[0x7] = 1 << 32;
    t[0xf] = 1 << 32;
    t[0x1] = 1 << 48;
    t[0x9] = 1 << 48;
    t[0xb] = 1 << 48;
    t[0xc] = 1 << 48;
    t[0xd] = 1 << 48;
    t
};

/// Fixed-size scratch columns for one block; `xyp` packs x (bits 10..0), polarity
/// (bit 11) and y (bits 22..12) so the hot loop stores two values per word.
#[derive(Clone, Debug)]
struct Scratch {
    t_us: [i64; SCRATCH_EVENTS],
    xyp: [u32; SCRATCH_EVENTS],
    x: [u16; SCRATCH_EVENTS],
    y: [u16; SCRATCH_EVENTS],
    p: [u8; SCRATCH_EVENTS],
}

/// Streaming EVT 3.0 word decoder, usable on files and on network or MCAP payloads.
///
/// The inner loop decodes a block of words into fixed scratch columns with no bounds
/// checks or allocation; sensor bounds are checked afterwards over whole columns.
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
    scratch: Box<Scratch>,
}

impl Evt3Decoder {
    /// A decoder for a sensor of `sensor` size (bounds are not checked when `None`).
    /// `time_base_us` is added to every timestamp.
    pub fn new(sensor: Option<SensorSize>, policy: OutOfSensor, time_base_us: i64) -> Self {
        let scratch = Box::new(Scratch {
            t_us: [0; SCRATCH_EVENTS],
            xyp: [0; SCRATCH_EVENTS],
            x: [0; SCRATCH_EVENTS],
            y: [0; SCRATCH_EVENTS],
            p: [0; SCRATCH_EVENTS],
        });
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
            scratch,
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
    pub fn decode(&mut self, bytes: &[u8], offset: u64, path: &Path, out: &mut EventBatch) -> Result<(), ReadError> {
        let mut bytes = &bytes[..bytes.len() & !1];
        let mut offset = offset;
        if !self.have_time_high {
            // Words before the first TIME_HIGH have no time base (OpenEB skips them too).
            let first = bytes.chunks_exact(2).position(|w| w[1] >> 4 == 0x8);
            let skip = first.map_or(bytes.len(), |i| 2 * i);
            self.before_time_high += skip as u64 / 2;
            bytes = &bytes[skip..];
            offset += skip as u64;
            if bytes.is_empty() {
                return Ok(());
            }
            self.have_time_high = true;
            self.time_high = u16::from_le_bytes([bytes[0], bytes[1]]) & 0xfff;
            self.time_low = 0;
            bytes = &bytes[2..];
            offset += 2;
        }
        for (k, block) in bytes.chunks(2 * BLOCK_WORDS).enumerate() {
            let n = self.decode_block(block, offset + (k * 2 * BLOCK_WORDS) as u64, path)?;
            let s = &self.scratch;
            out.t_us.extend_from_slice(&s.t_us[..n]);
            out.x.extend_from_slice(&s.x[..n]);
            out.y.extend_from_slice(&s.y[..n]);
            out.p.extend_from_slice(&s.p[..n]);
        }
        Ok(())
    }

    /// Decodes one block into the scratch columns; returns the number of events.
    fn decode_block(&mut self, block: &[u8], offset: u64, path: &Path) -> Result<usize, ReadError> {
        // Time register: TIME_HIGH in bits 23..12, TIME_LOW in bits 11..0.
        let mut time = ((self.time_high as i64) << 12) | self.time_low as i64;
        let epoch_at_start = self.time_base_us + self.epoch_us;
        let mut epoch = epoch_at_start;
        let (mut y, mut base_x, mut on) = (self.y as u32, self.base_x, self.on as u32);
        let y_at_start = self.y;
        let mut n = 0usize;
        let mut tally = 0u64;
        let s = &mut *self.scratch;
        let mut step = |w: u32, n: &mut usize| {
            let kind = (w >> 12) as usize;
            let value = (w & 0xfff) as i64;
            // A TIME_HIGH far below the last one is a rollover (rare); computed without a
            // branch on the word type, which alternates too irregularly to predict.
            let rolled = (kind == 0x8) & ((time >> 12) - value > TIME_HIGH_HALF_RANGE as i64);
            epoch += rolled as i64 * ROLLOVER_US;
            // Branch-free for the frequent words, which alternate too irregularly for a
            // branch predictor: `time = (time & keep) | value * scale` with keep and
            // scale looked up by word type, and every word writes a candidate event at
            // slot n, which only an ADDR_X keeps.
            let (keep, scale) = TIME_RULE[kind];
            time = (time & keep) | (value * scale);
            tally += TALLY[kind];
            y = if kind == 0x0 { w & 0x7ff } else { y };
            let i = *n & SCRATCH_MASK;
            s.t_us[i] = epoch + time;
            s.xyp[i] = (w & 0xfff) | y << 12;
            *n += (kind == 0x2) as usize;
            if (kind as u32).wrapping_sub(3) < 3 {
                // VECT_BASE_X, VECT_12, VECT_8: ordinary branches.
                if kind == 0x3 {
                    base_x = (w & 0x7ff) as u16;
                    on = w >> 11 & 1;
                } else {
                    let (mut mask, span) = if kind == 0x4 { (w & 0xfff, 12) } else { (w & 0xff, 8) };
                    let (t, yp) = (epoch + time, y << 12 | on << 11);
                    while mask != 0 {
                        let i = *n & SCRATCH_MASK;
                        s.t_us[i] = t;
                        s.xyp[i] = yp | base_x.wrapping_add(mask.trailing_zeros() as u16) as u32 & 0x7ff;
                        *n += 1;
                        mask &= mask - 1;
                    }
                    base_x = base_x.wrapping_add(span);
                }
            }
        };
        // Four words per load.
        let mut quads = block.chunks_exact(8);
        for q in &mut quads {
            let v = u64::from_le_bytes(q.try_into().expect("8 bytes"));
            step(v as u32 & 0xffff, &mut n);
            step((v >> 16) as u32 & 0xffff, &mut n);
            step((v >> 32) as u32 & 0xffff, &mut n);
            step((v >> 48) as u32, &mut n);
        }
        for pair in quads.remainder().chunks_exact(2) {
            step(u16::from_le_bytes([pair[0], pair[1]]) as u32, &mut n);
        }
        let s = &mut *self.scratch;
        // Unpack addresses and polarity (a vectorizable pass).
        for i in 0..n {
            let v = s.xyp[i];
            s.x[i] = (v & 0x7ff) as u16;
            s.y[i] = (v >> 12 & 0x7ff) as u16;
            s.p[i] = (v >> 11 & 1) as u8;
        }
        self.report.time_rollovers += ((epoch - epoch_at_start) / ROLLOVER_US) as u64;
        self.report.trigger_events += tally & 0xffff;
        self.skipped_by_type[0xe] += tally >> 16 & 0xffff;
        self.skipped_by_type[0xf] += tally >> 32 & 0xffff;
        self.skipped_by_type[0x1] += tally >> 48;
        (self.y, self.base_x, self.on) = (y as u16, base_x, on != 0);
        self.time_high = (time >> 12) as u16;
        self.time_low = (time & 0xfff) as u16;
        self.epoch_us = epoch - self.time_base_us;
        if let Some(sensor) = self.sensor {
            // Bounds are checked over the decoded columns (vectorized), not per word.
            let s = &self.scratch;
            let x_max = s.x[..n].iter().copied().max().unwrap_or(0);
            let y_max = s.y[..n].iter().copied().max().unwrap_or(0);
            if x_max >= sensor.width || y_max >= sensor.height {
                return self.drop_outside(n, block, offset, path, y_at_start);
            }
        }
        Ok(n)
    }

    /// Removes the scratch events outside the sensor (policy `Drop`), or names the first
    /// such word (policy `Error`), found by decoding the block's addresses again.
    #[cold]
    fn drop_outside(
        &mut self,
        n: usize,
        block: &[u8],
        offset: u64,
        path: &Path,
        y_at_start: u16,
    ) -> Result<usize, ReadError> {
        let sensor = self.sensor.expect("bounds are checked only with a sensor");
        if self.policy == OutOfSensor::Error {
            let (mut y, mut base_x) = (y_at_start, 0u16);
            for (j, pair) in block.chunks_exact(2).enumerate() {
                let w = u16::from_le_bytes([pair[0], pair[1]]);
                let xs: Vec<u16> = match w >> 12 {
                    0x0 => {
                        y = w & 0x7ff;
                        vec![]
                    }
                    0x2 => vec![w & 0x7ff],
                    0x3 => {
                        base_x = w & 0x7ff;
                        vec![]
                    }
                    k @ (0x4 | 0x5) => {
                        let (mask, span) = if k == 0x4 { (w & 0xfff, 12) } else { (w & 0xff, 8) };
                        let xs = (0..span).filter(|b| mask >> b & 1 == 1).map(|b| base_x.wrapping_add(b)).collect();
                        base_x = base_x.wrapping_add(span);
                        xs
                    }
                    _ => vec![],
                };
                if let Some(&x) = xs.iter().find(|&&x| !sensor.contains(x, y)) {
                    return Err(ReadError::corrupt(
                        path,
                        offset + 2 * j as u64,
                        format!("event at ({x}, {y}) lies outside the {sensor} sensor"),
                    ));
                }
            }
        }
        let s = &mut *self.scratch;
        let mut kept = 0;
        for i in 0..n {
            if sensor.contains(s.x[i], s.y[i]) {
                s.t_us[kept] = s.t_us[i];
                s.x[kept] = s.x[i];
                s.y[kept] = s.y[i];
                s.p[kept] = s.p[i];
                kept += 1;
            }
        }
        self.report.out_of_sensor_dropped += (n - kept) as u64;
        Ok(kept)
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

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(
        words: &[u16],
        sensor: Option<SensorSize>,
        policy: OutOfSensor,
    ) -> Result<(EventBatch, DecodeReport), ReadError> {
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        let mut d = Evt3Decoder::new(sensor, policy, 0);
        let mut out = EventBatch::default();
        d.decode(&bytes, 0, Path::new("w"), &mut out)?;
        Ok((out, d.report()))
    }

    #[test]
    fn vectors_time_and_rollover() {
        let words = [
            0x2005,                    // ADDR_X before any TIME_HIGH: skipped
            0x8fff,                    // TIME_HIGH 0xfff
            0x6003,                    // TIME_LOW 3
            0x0007,                    // y = 7
            0x3800 | 10,               // base x 10, ON
            0x4000 | 0b1000_0000_0101, // x 10, 12, 21
            0x5000 | 0b1,              // x 22
            0x8001,                    // rollover: high 1, low reset
            0x2000 | 4,                // OFF at x 4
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
        // A vector running past the right edge: x 6, 7 kept, 8, 9 outside.
        let words = [0x8000, 0x0003, 0x3000 | 6, 0x4000 | 0b1111];
        let (ev, rep) = decode(&words, sensor, OutOfSensor::Drop).unwrap();
        assert_eq!((ev.x.clone(), rep.out_of_sensor_dropped), (vec![6, 7], 2));
        let err = decode(&words, sensor, OutOfSensor::Error).unwrap_err().to_string();
        assert!(err.contains("byte 6") && err.contains("(8, 3)"), "{err}");
    }
}
