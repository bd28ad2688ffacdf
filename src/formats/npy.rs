//! NumPy `.npy` (format versions 1–3).
//!
//! Read: a structured array with fields named `t` (or `ts`, `timestamp`), `x`, `y` and `p`
//! (or `polarity`, `pol`, `on`), or a C-order 2-D array of shape (N, 4) whose columns are
//! t, x, y, p. Any little- or big-endian integer, bool or float field type is accepted;
//! integer times are microseconds, float times are seconds. Polarity is ON when > 0.
//! Write: a structured array `[('t', '<i8'), ('x', '<u2'), ('y', '<u2'), ('p', '|u1')]`.

use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use super::{ByteSource, DecodeReport, Decoder, EventWriter, OutOfSensor, ReadError, ReadOptions, WriteError};
use crate::events::{EventBatch, SensorSize};

/// The first bytes of every `.npy` file.
pub const MAGIC: &[u8] = b"\x93NUMPY";
const MAX_HEADER_BYTES: usize = 1 << 20;
/// Our writer's fixed header length, so the count can be patched in at the end.
const WRITTEN_HEADER_BYTES: usize = 192;

/// A scalar field type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Scalar {
    kind: u8,
    size: usize,
    big_endian: bool,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        let b = s.as_bytes();
        let (big_endian, rest) = match b.first()? {
            b'<' | b'|' | b'=' => (false, &b[1..]),
            b'>' => (true, &b[1..]),
            _ => (false, b),
        };
        let kind = *rest.first()?;
        let size: usize = std::str::from_utf8(&rest[1..]).ok()?.parse().ok()?;
        let ok = match kind {
            b'i' | b'u' => matches!(size, 1 | 2 | 4 | 8),
            b'f' => matches!(size, 4 | 8),
            b'b' => size == 1,
            _ => false,
        };
        ok.then_some(Scalar { kind, size, big_endian })
    }

    /// The value at the start of `b` as f64 (exact for every integer we accept up to 2^53)
    /// and as i64 (for integers).
    #[inline]
    fn read(&self, b: &[u8]) -> (i64, f64) {
        let mut raw = [0u8; 8];
        raw[..self.size].copy_from_slice(&b[..self.size]);
        if self.big_endian {
            raw[..self.size].reverse();
        }
        let u = u64::from_le_bytes(raw);
        match (self.kind, self.size) {
            (b'f', 4) => {
                let v = f32::from_bits(u as u32) as f64;
                (v as i64, v)
            }
            (b'f', _) => {
                let v = f64::from_bits(u);
                (v as i64, v)
            }
            (b'i', n) => {
                let shift = 64 - 8 * n as u32;
                let v = ((u << shift) as i64) >> shift;
                (v, v as f64)
            }
            _ => (u as i64, u as f64),
        }
    }
}

/// Offsets of the four columns within one record.
#[derive(Clone, Copy, Debug)]
struct Layout {
    record: usize,
    fields: [(usize, Scalar); 4],
}

/// [`Decoder`] over a `.npy` file.
pub(crate) struct NpyDecoder {
    src: ByteSource,
    layout: Layout,
    remaining: u64,
    sensor: Option<SensorSize>,
    policy: OutOfSensor,
    report: DecodeReport,
}

impl NpyDecoder {
    pub fn new(mut src: ByteSource, options: &ReadOptions) -> Result<Self, ReadError> {
        let head = src.take_array::<8>("NPY magic and version")?;
        if &head[..6] != MAGIC {
            return Err(ReadError::corrupt(src.path(), 0, "not a .npy file (bad magic)"));
        }
        let major = head[6];
        let header_len = match major {
            1 => u16::from_le_bytes(src.take_array::<2>("NPY header length")?) as usize,
            2 | 3 => u32::from_le_bytes(src.take_array::<4>("NPY header length")?) as usize,
            v => return Err(ReadError::corrupt(src.path(), 6, format!("NPY format version {v} is not supported"))),
        };
        if header_len > MAX_HEADER_BYTES {
            return Err(ReadError::corrupt(src.path(), 8, format!("NPY header length {header_len} is implausible")));
        }
        let header_at = src.offset();
        let header = src.take_vec(header_len, "NPY header")?;
        let header = String::from_utf8_lossy(&header).to_string();
        let bad =
            |what: String| ReadError::corrupt(src.path(), header_at, format!("NPY header `{}`: {what}", header.trim()));
        let (layout, records) = parse_header(&header).map_err(bad)?;
        Ok(Self {
            src,
            layout,
            remaining: records,
            sensor: options.sensor,
            policy: options.out_of_sensor,
            report: DecodeReport::default(),
        })
    }
}

/// Parses the header dictionary into a record layout and the record count.
fn parse_header(h: &str) -> Result<(Layout, u64), String> {
    let value_of = |key: &str| -> Result<&str, String> {
        let k = h.find(&format!("'{key}'")).ok_or_else(|| format!("no '{key}'"))?;
        let rest = &h[k + key.len() + 2..];
        Ok(rest[rest.find(':').ok_or("no ':'")? + 1..].trim_start())
    };
    if value_of("fortran_order")?.starts_with("True") {
        return Err("Fortran-ordered arrays are not supported".into());
    }
    let shape = value_of("shape")?.strip_prefix('(').ok_or("shape is not a tuple")?;
    let shape = &shape[..shape.find(')').ok_or("unterminated shape")?];
    let dims: Vec<u64> = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<u64>().map_err(|_| format!("shape entry `{s}` is not a count")))
        .collect::<Result<_, _>>()?;
    let descr = value_of("descr")?;
    if let Some(list) = descr.strip_prefix('[') {
        if dims.len() != 1 {
            return Err(format!("a structured array must be 1-D, shape has {} dimensions", dims.len()));
        }
        let list = &list[..list.find(']').ok_or("unterminated descr list")?];
        let mut offset = 0usize;
        let mut found: [Option<(usize, Scalar)>; 4] = [None; 4];
        for item in list.split(')').map(|s| s.trim_start_matches([',', ' ', '('])).filter(|s| !s.trim().is_empty()) {
            let parts: Vec<&str> = item.split(',').map(|s| s.trim().trim_matches(['\'', '"'])).collect();
            if parts.len() != 2 {
                return Err(format!("field `{item}` is not (name, type)"));
            }
            let ty = Scalar::parse(parts[1]).ok_or_else(|| format!("field type `{}` is not supported", parts[1]))?;
            let slot = match parts[0] {
                "t" | "ts" | "timestamp" => Some(0),
                "x" => Some(1),
                "y" => Some(2),
                "p" | "polarity" | "pol" | "on" => Some(3),
                _ => None,
            };
            if let Some(s) = slot {
                found[s] = Some((offset, ty));
            }
            offset += ty.size;
        }
        let names = ["t", "x", "y", "p"];
        let mut fields = [(0, Scalar { kind: b'u', size: 1, big_endian: false }); 4];
        for i in 0..4 {
            fields[i] = found[i].ok_or_else(|| format!("no field `{}`", names[i]))?;
        }
        Ok((Layout { record: offset, fields }, dims[0]))
    } else {
        let ty = descr.trim_start_matches(['\'', '"']);
        let ty = Scalar::parse(&ty[..ty.find(['\'', '"']).ok_or("unterminated descr")?])
            .ok_or_else(|| format!("type {descr} is not supported"))?;
        if dims.len() != 2 || dims[1] != 4 {
            return Err(format!("a plain array must have shape (N, 4) with columns t, x, y, p, not {dims:?}"));
        }
        let fields = [(0, ty), (ty.size, ty), (2 * ty.size, ty), (3 * ty.size, ty)];
        Ok((Layout { record: 4 * ty.size, fields }, dims[0]))
    }
}

impl Decoder for NpyDecoder {
    fn decode(&mut self, out: &mut EventBatch, batch_events: usize) -> Result<bool, ReadError> {
        if self.remaining == 0 {
            if !self.src.at_end()? {
                let at = self.src.offset();
                return Err(ReadError::corrupt(self.src.path(), at, "bytes after the last record"));
            }
            return Ok(false);
        }
        let rec = self.layout.record;
        let n = (batch_events as u64).min(self.remaining) as usize;
        let offset = self.src.offset();
        let bytes = self.src.peek(n * rec)?;
        let whole = bytes.len() / rec;
        if whole == 0 {
            let what = format!("{} records missing", self.remaining);
            return Err(ReadError::truncated(self.src.path(), offset, what));
        }
        let whole = whole.min(n);
        let [ft, fx, fy, fp] = self.layout.fields;
        out.reserve(whole);
        let bytes = &self.src.available()[..whole * rec];
        for (i, r) in bytes.chunks_exact(rec).enumerate() {
            let (ti, tf) = ft.1.read(&r[ft.0..]);
            let t = if ft.1.kind == b'f' { (tf * 1e6).round() as i64 } else { ti };
            let (x, _) = fx.1.read(&r[fx.0..]);
            let (y, _) = fy.1.read(&r[fy.0..]);
            let (pi, pf) = fp.1.read(&r[fp.0..]);
            let on = if fp.1.kind == b'f' { pf > 0.0 } else { pi > 0 };
            let coords = u16::try_from(x).ok().zip(u16::try_from(y).ok());
            match coords.filter(|&(x, y)| self.sensor.is_none_or(|s| s.contains(x, y))) {
                Some((x, y)) => out.push_raw(t, x, y, on),
                None if self.policy == OutOfSensor::Drop => self.report.out_of_sensor_dropped += 1,
                None => {
                    let s = self.sensor.map(|s| format!("the {s} sensor")).unwrap_or("16-bit pixel range".into());
                    return Err(ReadError::corrupt(
                        self.src.path(),
                        offset + (i * rec) as u64,
                        format!("event at ({x}, {y}) lies outside {s}"),
                    ));
                }
            }
        }
        self.src.consume(whole * rec);
        self.remaining -= whole as u64;
        Ok(true)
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

/// Writes a structured `.npy`; the record count is patched into the header at the end.
pub struct NpyWriter {
    out: std::io::BufWriter<File>,
    path: PathBuf,
    count: u64,
    record: Vec<u8>,
}

impl NpyWriter {
    /// A writer on a newly created `file`.
    pub fn new(file: File, path: &Path) -> Result<Self, WriteError> {
        let mut w = Self {
            out: std::io::BufWriter::with_capacity(1 << 20, file),
            path: path.to_path_buf(),
            count: 0,
            record: Vec::new(),
        };
        let header = w.header();
        w.out.write_all(&header).map_err(|e| w.io(e))?;
        Ok(w)
    }

    fn io(&self, source: std::io::Error) -> WriteError {
        WriteError::Io { path: self.path.clone(), source }
    }

    fn header(&self) -> Vec<u8> {
        let dict = format!(
            "{{'descr': [('t', '<i8'), ('x', '<u2'), ('y', '<u2'), ('p', '|u1')], 'fortran_order': False, 'shape': ({},), }}",
            self.count
        );
        let mut h = Vec::with_capacity(WRITTEN_HEADER_BYTES);
        h.extend_from_slice(MAGIC);
        h.extend_from_slice(&[1, 0]);
        h.extend_from_slice(&((WRITTEN_HEADER_BYTES - 10) as u16).to_le_bytes());
        h.extend_from_slice(dict.as_bytes());
        h.resize(WRITTEN_HEADER_BYTES - 1, b' ');
        h.push(b'\n');
        h
    }
}

impl EventWriter for NpyWriter {
    fn write_batch(&mut self, events: &EventBatch) -> Result<(), WriteError> {
        self.record.clear();
        self.record.reserve(events.len() * 13);
        for i in 0..events.len() {
            self.record.extend_from_slice(&events.t_us[i].to_le_bytes());
            self.record.extend_from_slice(&events.x[i].to_le_bytes());
            self.record.extend_from_slice(&events.y[i].to_le_bytes());
            self.record.push(events.p[i]);
        }
        self.out.write_all(&self.record).map_err(|e| self.io(e))?;
        self.count += events.len() as u64;
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(), WriteError> {
        let header = self.header();
        let result = (|| {
            self.out.flush()?;
            let file = self.out.get_mut();
            file.seek(SeekFrom::Start(0))?;
            file.write_all(&header)?;
            file.flush()
        })();
        result.map_err(|e| self.io(e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn structured_and_plain_headers() {
        let (l, n) = parse_header("{'descr': [('x', '<u2'), ('y', '<u2'), ('p', '<i2'), ('t', '<i8')], 'fortran_order': False, 'shape': (7,), }").unwrap();
        assert_eq!((l.record, n), (14, 7));
        assert_eq!(l.fields[0].0, 6);
        let (l, n) = parse_header("{'descr': '<f8', 'fortran_order': False, 'shape': (3, 4), }").unwrap();
        assert_eq!((l.record, n), (32, 3));
        assert!(parse_header("{'descr': '<f8', 'fortran_order': True, 'shape': (3, 4), }").is_err());
        assert!(parse_header("{'descr': '<c16', 'fortran_order': False, 'shape': (3, 4), }").is_err());
    }

    #[test]
    fn signed_and_big_endian_scalars() {
        let s = Scalar::parse("<i2").unwrap();
        assert_eq!(s.read(&(-3i16).to_le_bytes()).0, -3);
        let s = Scalar::parse(">u4").unwrap();
        assert_eq!(s.read(&7u32.to_be_bytes()).0, 7);
    }
}
