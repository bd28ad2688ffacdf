//! Prophesee `.dat` (CD events): a `%` header, one byte event type, one byte event
//! size (8), then records of `u32 t_us, u32 (x:14 | y:14 | p:4)`, little-endian.
//!
//! The 32-bit timestamp is unwrapped when it falls by more than half its range. A
//! polarity nibble above 1 is not a CD polarity: such records are skipped and counted.

use super::prophesee_header::PropheseeHeader;
use super::{ByteSource, DecodeReport, Decoder, OutOfSensor, ReadError, ReadOptions};
use crate::events::{EventBatch, SensorSize};

const RECORD_BYTES: usize = 8;

/// [`Decoder`] over a `.dat` file.
pub(crate) struct DatDecoder {
    src: ByteSource,
    sensor: Option<SensorSize>,
    policy: OutOfSensor,
    epoch_us: i64,
    last_raw_t: u32,
    report: DecodeReport,
    bad_polarity: u64,
}

impl DatDecoder {
    pub fn new(mut src: ByteSource, options: &ReadOptions) -> Result<Self, ReadError> {
        let header = PropheseeHeader::parse(&mut src)?;
        let at = src.offset();
        let [_event_type, event_size] = src.take_array::<2>("DAT event type and size")?;
        if event_size as usize != RECORD_BYTES {
            return Err(ReadError::corrupt(
                src.path(),
                at + 1,
                format!("DAT event size is {event_size}, only 8-byte CD events are supported"),
            ));
        }
        Ok(Self {
            src,
            sensor: options.sensor.or(header.sensor()),
            policy: options.out_of_sensor,
            epoch_us: 0,
            last_raw_t: 0,
            report: DecodeReport::default(),
            bad_polarity: 0,
        })
    }
}

impl Decoder for DatDecoder {
    fn decode(&mut self, out: &mut EventBatch, batch_events: usize) -> Result<bool, ReadError> {
        let offset = self.src.offset();
        let Some(n) = self.src.peek_records(RECORD_BYTES, batch_events, "DAT record")? else { return Ok(false) };
        let (width, height) = self.sensor.map_or((u16::MAX, u16::MAX), |s| (s.width, s.height));
        out.reserve(n / RECORD_BYTES);
        let bytes = &self.src.available()[..n];
        for (i, r) in bytes.chunks_exact(RECORD_BYTES).enumerate() {
            let raw_t = u32::from_le_bytes([r[0], r[1], r[2], r[3]]);
            let data = u32::from_le_bytes([r[4], r[5], r[6], r[7]]);
            if raw_t < self.last_raw_t && self.last_raw_t - raw_t > 1 << 31 {
                self.epoch_us += 1 << 32;
                self.report.time_rollovers += 1;
            }
            self.last_raw_t = raw_t;
            let x = (data & 0x3fff) as u16;
            let y = ((data >> 14) & 0x3fff) as u16;
            let p = data >> 28;
            if p > 1 {
                self.bad_polarity += 1;
                continue;
            }
            if x < width && y < height {
                out.push_raw(self.epoch_us + raw_t as i64, x, y, p == 1);
            } else if self.policy == OutOfSensor::Drop {
                self.report.out_of_sensor_dropped += 1;
            } else {
                let sensor = self.sensor.map(|s| s.to_string()).unwrap_or_default();
                return Err(ReadError::corrupt(
                    self.src.path(),
                    offset + (i * RECORD_BYTES) as u64,
                    format!("event at ({x}, {y}) lies outside the {sensor} sensor"),
                ));
            }
        }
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
        if self.bad_polarity > 0 {
            r.skip("polarity_above_1", self.bad_polarity);
        }
        r
    }
}
