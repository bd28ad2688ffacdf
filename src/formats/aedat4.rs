//! iniVation AEDAT 4.0: a magic line, an `IOHeader` flatbuffer (compression, data-table
//! position, an XML description of the streams), then packets of
//! `i32 stream_id, i32 size, size bytes` whose payload is a size-prefixed flatbuffer,
//! compressed as the header says (none, LZ4 frame or Zstd frame).
//!
//! Events come from the first stream of type `EVTS`; packets of every other stream
//! (frames, IMU, triggers, further event streams) are skipped and counted by type.
//! The flatbuffers are read directly with bounds checks: a bad offset is a
//! [`ReadError::Corrupt`] at the packet's offset, never a panic.

use std::io::Read;

use super::{ByteSource, DecodeReport, Decoder, OutOfSensor, ReadError, ReadOptions};
use crate::events::{EventBatch, SensorSize};

/// The first bytes of every AEDAT 4.0 file.
pub const MAGIC: &[u8] = b"#!AER-DAT4.0\r\n";
/// Refuse headers and packets bigger than this (a corrupt size field).
const MAX_BLOCK_BYTES: usize = 1 << 28;
const EVENT_STRUCT_BYTES: usize = 16;

/// Payload compression named in the `IOHeader`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Compression {
    None,
    Lz4,
    Zstd,
}

/// One stream of the file, from the XML description.
#[derive(Clone, Debug)]
struct StreamInfo {
    id: i32,
    type_id: String,
    size: Option<SensorSize>,
}

/// [`Decoder`] over an AEDAT 4.0 file.
pub(crate) struct Aedat4Decoder {
    src: ByteSource,
    compression: Compression,
    data_table_position: i64,
    streams: Vec<StreamInfo>,
    events_stream: Option<i32>,
    sensor: Option<SensorSize>,
    policy: OutOfSensor,
    report: DecodeReport,
    payload: Vec<u8>,
}

/// Bounds-checked reads of little-endian flatbuffer fields.
struct Flat<'a> {
    buf: &'a [u8],
}

impl<'a> Flat<'a> {
    fn bytes<const N: usize>(&self, at: usize) -> Option<[u8; N]> {
        self.buf.get(at..at.checked_add(N)?)?.try_into().ok()
    }
    fn u16(&self, at: usize) -> Option<u16> {
        self.bytes(at).map(u16::from_le_bytes)
    }
    fn u32(&self, at: usize) -> Option<u32> {
        self.bytes(at).map(u32::from_le_bytes)
    }
    fn i32(&self, at: usize) -> Option<i32> {
        self.bytes(at).map(i32::from_le_bytes)
    }
    fn i64(&self, at: usize) -> Option<i64> {
        self.bytes(at).map(i64::from_le_bytes)
    }
    /// Absolute position of field `index` of the table at `table`, `None` if absent.
    fn field(&self, table: usize, index: usize) -> Option<Option<usize>> {
        let vtable = (table as i64).checked_sub(self.i32(table)? as i64)?;
        let vtable = usize::try_from(vtable).ok()?;
        let vtable_len = self.u16(vtable)? as usize;
        let slot = 4 + 2 * index;
        if slot + 2 > vtable_len {
            return Some(None);
        }
        match self.u16(vtable + slot)? {
            0 => Some(None),
            off => Some(Some(table.checked_add(off as usize)?)),
        }
    }
    /// Follows the unsigned offset stored at `at`.
    fn deref(&self, at: usize) -> Option<usize> {
        at.checked_add(self.u32(at)? as usize)
    }
    /// The string whose offset is stored at `at`.
    fn string(&self, at: usize) -> Option<&'a str> {
        let s = self.deref(at)?;
        let len = self.u32(s)? as usize;
        std::str::from_utf8(self.buf.get(s + 4..(s + 4).checked_add(len)?)?).ok()
    }
}

impl Aedat4Decoder {
    pub fn new(mut src: ByteSource, options: &ReadOptions) -> Result<Self, ReadError> {
        let magic = src.take_vec(MAGIC.len(), "AEDAT4 magic")?;
        if magic != MAGIC {
            return Err(ReadError::corrupt(src.path(), 0, "not an AEDAT 4.0 file (bad magic line)"));
        }
        let header_at = src.offset();
        let header_len = u32::from_le_bytes(src.take_array::<4>("AEDAT4 header size")?) as usize;
        if header_len > MAX_BLOCK_BYTES {
            return Err(ReadError::corrupt(src.path(), header_at, format!("header size {header_len} is implausible")));
        }
        let body_at = src.offset();
        let header = src.take_vec(header_len, "AEDAT4 IOHeader")?;
        let bad = |what: &str| ReadError::corrupt(src.path(), body_at, format!("IOHeader: {what}"));
        let flat = Flat { buf: &header };
        let root = flat.u32(0).ok_or_else(|| bad("no root offset"))? as usize;
        let compression = match flat.field(root, 0).ok_or_else(|| bad("bad table"))? {
            None => 0,
            Some(at) => flat.i32(at).ok_or_else(|| bad("bad compression field"))?,
        };
        let compression = match compression {
            0 => Compression::None,
            1 | 2 => Compression::Lz4,
            3 | 4 => Compression::Zstd,
            other => return Err(bad(&format!("unknown compression type {other}"))),
        };
        let data_table_position = match flat.field(root, 1).ok_or_else(|| bad("bad table"))? {
            None => -1,
            Some(at) => flat.i64(at).ok_or_else(|| bad("bad data table field"))?,
        };
        let info = match flat.field(root, 2).ok_or_else(|| bad("bad table"))? {
            None => return Err(bad("no stream description")),
            Some(at) => flat.string(at).ok_or_else(|| bad("bad description string"))?,
        };
        let streams = parse_streams(info);
        let events = streams.iter().find(|s| s.type_id == "EVTS");
        let sensor = options.sensor.or(events.and_then(|s| s.size));
        let events_stream = events.map(|s| s.id);
        Ok(Self {
            src,
            compression,
            data_table_position,
            streams,
            events_stream,
            sensor,
            policy: options.out_of_sensor,
            report: DecodeReport::default(),
            payload: Vec::new(),
        })
    }

    /// Decompresses the packet body into `self.payload`.
    fn decompress(&mut self, body: Vec<u8>, at: u64) -> Result<(), ReadError> {
        self.payload.clear();
        let limit = MAX_BLOCK_BYTES as u64;
        let result = match self.compression {
            Compression::None => {
                self.payload = body;
                return Ok(());
            }
            Compression::Lz4 => {
                lz4_flex::frame::FrameDecoder::new(&body[..]).take(limit).read_to_end(&mut self.payload)
            }
            Compression::Zstd => match ruzstd::decoding::StreamingDecoder::new(&body[..]) {
                Ok(d) => d.take(limit).read_to_end(&mut self.payload),
                Err(e) => Err(std::io::Error::other(e.to_string())),
            },
        };
        result.map(|_| ()).map_err(|e| {
            ReadError::corrupt(self.src.path(), at, format!("packet does not decompress ({:?}): {e}", self.compression))
        })
    }

    /// Appends the events of the decompressed EVTS packet that started at `at`.
    fn events_of_payload(&mut self, at: u64, out: &mut EventBatch) -> Result<(), ReadError> {
        let path = self.src.path().to_path_buf();
        let bad = |what: &str| ReadError::corrupt(&path, at, format!("EVTS packet: {what}"));
        let flat = Flat { buf: &self.payload };
        // Size-prefixed buffer: u32 size, u32 root offset, 4-byte identifier.
        if flat.bytes::<4>(8) != Some(*b"EVTS") {
            return Err(bad("identifier is not EVTS"));
        }
        let root = flat.deref(4).ok_or_else(|| bad("no root offset"))?;
        let Some(vector_field) = flat.field(root, 0).ok_or_else(|| bad("bad table"))? else {
            return Ok(());
        };
        let vector = flat.deref(vector_field).ok_or_else(|| bad("bad elements offset"))?;
        let count = flat.u32(vector).ok_or_else(|| bad("bad elements length"))? as usize;
        let start = vector + 4;
        let end = count.checked_mul(EVENT_STRUCT_BYTES).and_then(|n| n.checked_add(start));
        let Some(elements) = end.and_then(|end| self.payload.get(start..end)) else {
            return Err(bad(&format!("{count} events do not fit the packet")));
        };
        let (width, height) = self.sensor.map_or((i16::MAX as u16, i16::MAX as u16), |s| (s.width, s.height));
        out.reserve(count);
        for e in elements.chunks_exact(EVENT_STRUCT_BYTES) {
            let t = i64::from_le_bytes(e[0..8].try_into().expect("8 bytes"));
            let x = i16::from_le_bytes([e[8], e[9]]);
            let y = i16::from_le_bytes([e[10], e[11]]);
            if x >= 0 && y >= 0 && (x as u16) < width && (y as u16) < height {
                out.push_raw(t, x as u16, y as u16, e[12] != 0);
            } else if self.policy == OutOfSensor::Drop {
                self.report.out_of_sensor_dropped += 1;
            } else {
                let sensor = self.sensor.map(|s| s.to_string()).unwrap_or_default();
                return Err(bad(&format!("event at ({x}, {y}) lies outside the {sensor} sensor")));
            }
        }
        Ok(())
    }
}

impl Decoder for Aedat4Decoder {
    fn decode(&mut self, out: &mut EventBatch, batch_events: usize) -> Result<bool, ReadError> {
        let mut any = false;
        while out.len() < batch_events {
            let at = self.src.offset();
            if self.data_table_position >= 0 && at as i64 >= self.data_table_position {
                break;
            }
            if self.src.at_end()? {
                break;
            }
            let head = self.src.take_array::<8>("AEDAT4 packet header")?;
            let stream = i32::from_le_bytes(head[0..4].try_into().expect("4 bytes"));
            let size = i32::from_le_bytes(head[4..8].try_into().expect("4 bytes"));
            if size < 0 || size as usize > MAX_BLOCK_BYTES {
                return Err(ReadError::corrupt(self.src.path(), at + 4, format!("packet size {size} is implausible")));
            }
            let Some(info) = self.streams.iter().find(|s| s.id == stream) else {
                return Err(ReadError::corrupt(
                    self.src.path(),
                    at,
                    format!("packet of stream {stream}, which the header does not describe"),
                ));
            };
            if Some(stream) != self.events_stream {
                let kind = format!("{}_packets", info.type_id.to_ascii_lowercase());
                self.src.skip(size as u64, "AEDAT4 packet")?;
                self.report.skip(&kind, 1);
                continue;
            }
            let body = self.src.take_vec(size as usize, "AEDAT4 packet")?;
            self.decompress(body, at)?;
            self.events_of_payload(at, out)?;
            any = true;
        }
        Ok(any || !out.is_empty())
    }

    fn position(&self) -> u64 {
        self.src.offset()
    }

    fn sensor(&self) -> Option<SensorSize> {
        self.sensor
    }

    fn report(&self) -> DecodeReport {
        self.report.clone()
    }
}

/// The streams listed under `outInfo` in the description XML: every node with a numeric
/// name, its attributes read up to the next such node.
fn parse_streams(xml: &str) -> Vec<StreamInfo> {
    const OPEN: &str = "<node name=\"";
    let starts: Vec<(usize, i32)> = xml
        .match_indices(OPEN)
        .filter_map(|(at, _)| {
            let name = &xml[at + OPEN.len()..];
            let id = name[..name.find('"')?].parse::<i32>().ok()?;
            Some((at, id))
        })
        .collect();
    let mut streams: Vec<StreamInfo> = Vec::new();
    for (k, &(at, id)) in starts.iter().enumerate() {
        let body = &xml[at..starts.get(k + 1).map_or(xml.len(), |s| s.0)];
        let attr = |key: &str| -> Option<&str> {
            let v = &body[body.find(&format!("key=\"{key}\""))?..];
            let open = v.find('>')? + 1;
            let close = v[open..].find('<')? + open;
            Some(v[open..close].trim())
        };
        let dim = |k: &str| attr(k).and_then(|v| v.parse::<u16>().ok()).filter(|&n| n > 0);
        let size = match (dim("sizeX"), dim("sizeY")) {
            (Some(w), Some(h)) => Some(SensorSize::new(w, h)),
            _ => None,
        };
        if !streams.iter().any(|s| s.id == id) {
            streams.push(StreamInfo { id, type_id: attr("typeIdentifier").unwrap_or("").to_string(), size });
        }
    }
    streams
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_read_from_the_description() {
        let xml = r#"<dv version="2.0"><node name="outInfo" path="/m/outInfo/">
            <node name="0" path="/m/outInfo/0/"><attr key="typeIdentifier" type="string">EVTS</attr>
              <node name="info" path="/m/outInfo/0/info/"><attr key="sizeX" type="int">346</attr>
              <attr key="sizeY" type="int">260</attr></node></node>
            <node name="3" path="/m/outInfo/3/"><attr key="typeIdentifier" type="string">TRIG</attr>
              <node name="info" path="/m/outInfo/3/info/"></node></node></node></dv>"#;
        let s = parse_streams(xml);
        assert_eq!(s.len(), 2);
        assert_eq!((s[0].id, s[0].type_id.as_str(), s[0].size), (0, "EVTS", Some(SensorSize::new(346, 260))));
        assert_eq!((s[1].id, s[1].type_id.as_str(), s[1].size), (3, "TRIG", None));
    }
}
