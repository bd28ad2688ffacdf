//! Prophesee EVT 2.0: 32-bit little-endian words, the type in the top 4 bits.
//!
//! CD words carry the low 6 bits of the timestamp, `TIME_HIGH` words bits 33..6.
//! As for EVT3 (OpenEB semantics): words before the first `TIME_HIGH` are skipped and
//! counted; a `TIME_HIGH` that falls by more than half its range is a rollover of the
//! 34-bit counter and is unwrapped. The files carry no geometry line: the sensor comes
//! from the plugin name in the header, or from `--sensor`. `EXT_TRIGGER` words are kept
//! apart as [`Trigger`]s.

use std::path::PathBuf;

use super::prophesee_header::PropheseeHeader;
use super::{ByteSource, DecodeReport, Decoder, OutOfSensor, ReadError, ReadOptions};
use crate::events::{EventBatch, PendingTriggers, SensorSize, Trigger};

const HIGH_HALF_RANGE: u32 = 1 << 27;
const ROLLOVER_US: i64 = 1 << 34;

/// [`Decoder`] over an EVT 2.0 `.raw` file.
pub(crate) struct Evt2Decoder {
    src: ByteSource,
    sensor: Option<SensorSize>,
    policy: OutOfSensor,
    epoch_us: i64,
    time_high: u32,
    have_time_high: bool,
    report: DecodeReport,
    before_time_high: u64,
    others: u64,
    continued: u64,
    reserved: u64,
    triggers: PendingTriggers,
}

impl Evt2Decoder {
    pub fn new(mut src: ByteSource, options: &ReadOptions) -> Result<Self, ReadError> {
        let header = PropheseeHeader::parse(&mut src)?;
        Ok(Self {
            src,
            sensor: options.sensor.or(header.sensor()),
            policy: options.out_of_sensor,
            epoch_us: 0,
            time_high: 0,
            have_time_high: false,
            report: DecodeReport::default(),
            before_time_high: 0,
            others: 0,
            continued: 0,
            reserved: 0,
            triggers: PendingTriggers::default(),
        })
    }
}

impl Decoder for Evt2Decoder {
    fn decode(&mut self, out: &mut EventBatch, batch_events: usize) -> Result<bool, ReadError> {
        let offset = self.src.offset();
        let want = batch_events * 4;
        let bytes = self.src.peek(want)?;
        if bytes.len() < 4 {
            if !bytes.is_empty() {
                let what = format!("EVT2 word: {} bytes of 4", bytes.len());
                return Err(ReadError::truncated(self.src.path(), offset, what));
            }
            return Ok(false);
        }
        let n = bytes.len().min(want) & !3;
        let (width, height) = self.sensor.map_or((u16::MAX, u16::MAX), |s| (s.width, s.height));
        let mut words = &self.src.available()[..n];
        let mut word_offset = offset;
        if !self.have_time_high {
            // Words before the first TIME_HIGH have no time base (OpenEB skips them too).
            let first = words.chunks_exact(4).position(|c| c[3] >> 4 == 0x8).unwrap_or(n / 4);
            self.before_time_high += first as u64;
            words = &words[4 * first..];
            word_offset += 4 * first as u64;
        }
        let (mut epoch, mut high) = (self.epoch_us, self.time_high);
        let mut base = epoch + ((high as i64) << 6);
        let (mut triggers, mut others, mut continued, mut reserved, mut rollovers) = (0u64, 0u64, 0u64, 0u64, 0u64);
        out.reserve(words.len() / 4);
        for (i, chunk) in words.chunks_exact(4).enumerate() {
            let w = u32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
            match w >> 28 {
                kind @ (0x0 | 0x1) => {
                    let t = base + ((w >> 22) & 0x3f) as i64;
                    let x = ((w >> 11) & 0x7ff) as u16;
                    let y = (w & 0x7ff) as u16;
                    if x < width && y < height {
                        out.push_raw(t, x, y, kind == 1);
                    } else if self.policy == OutOfSensor::Drop {
                        self.report.out_of_sensor_dropped += 1;
                    } else {
                        let path: PathBuf = self.src.path().into();
                        let sensor = self.sensor.map(|s| s.to_string()).unwrap_or_default();
                        return Err(ReadError::corrupt(
                            &path,
                            word_offset + 4 * i as u64,
                            format!("event at ({x}, {y}) lies outside the {sensor} sensor"),
                        ));
                    }
                }
                0x8 => {
                    let new_high = w & 0x0fff_ffff;
                    if self.have_time_high && new_high < high && high - new_high > HIGH_HALF_RANGE {
                        epoch += ROLLOVER_US;
                        rollovers += 1;
                    }
                    self.have_time_high = true;
                    high = new_high;
                    base = epoch + ((high as i64) << 6);
                }
                0xa => {
                    // EXT_TRIGGER: the time's 6 low bits at 27..22, the input at 12..8,
                    // the edge in bit 0.
                    let t_us = base + ((w >> 22) & 0x3f) as i64;
                    self.triggers.push(Trigger { t_us, id: ((w >> 8) & 0x1f) as u16, rising: w & 1 == 1 });
                    triggers += 1;
                }
                0xe => others += 1,
                0xf => continued += 1,
                _ => reserved += 1,
            }
        }
        (self.epoch_us, self.time_high) = (epoch, high);
        self.report.trigger_events += triggers;
        self.report.time_rollovers += rollovers;
        self.others += others;
        self.continued += continued;
        self.reserved += reserved;
        self.src.consume(n);
        Ok(true)
    }

    fn position(&self) -> u64 {
        self.src.offset()
    }

    fn sensor(&self) -> Option<SensorSize> {
        self.sensor
    }

    fn report(&self) -> DecodeReport {
        let mut r = self.report.clone();
        for (kind, n) in [
            ("before_first_time_high", self.before_time_high),
            ("others", self.others),
            ("continued", self.continued),
            ("reserved", self.reserved),
        ] {
            if n > 0 {
                r.skip(kind, n);
            }
        }
        r.skip_untaken_triggers(&self.triggers);
        r
    }

    fn take_triggers(&mut self) -> Vec<Trigger> {
        self.triggers.take()
    }
}
