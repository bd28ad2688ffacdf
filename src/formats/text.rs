//! Text formats, one event a line.
//!
//! - `rpg`: `t x y p` separated by spaces or tabs, `t` in seconds (decimal, converted to
//!   microseconds exactly for up to 6 fractional digits, rounded beyond), `p` in {0, 1}
//!   (or -1/1), as in the RPG Event Camera Dataset. Lines starting with `#` are comments.
//! - `csv`: a header line naming the columns, comma-separated. Time columns: `t`, `t_us`,
//!   `ts`, `timestamp` (integer microseconds), `t_s`, `t[s]`, `time` (seconds), `t_ns`
//!   (nanoseconds, floored to microseconds). Also `x`, `y`, and `p`/`polarity`/`pol`/`on`.
//!   Other columns are ignored. A leading `# sensor WxH` line gives the sensor size.
//!
//! Both writers emit what the readers read back identically.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::{ByteSource, DecodeReport, Decoder, EventWriter, OutOfSensor, ReadError, ReadOptions, WriteError};
use crate::events::{EventBatch, SensorSize};

const CHUNK_BYTES: usize = 1 << 20;
const MAX_LINE_BYTES: usize = 1 << 16;

/// Which text layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dialect {
    /// `t[s] x y p`.
    Rpg,
    /// Comma-separated with a header.
    Csv,
}

/// Unit of a CSV time column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum TimeUnit {
    Seconds,
    Micros,
    Nanos,
}

/// Where each field sits in a line.
#[derive(Clone, Copy, Debug)]
struct Columns {
    t: usize,
    x: usize,
    y: usize,
    p: usize,
    count: usize,
    unit: TimeUnit,
}

/// [`Decoder`] over a text file.
pub(crate) struct TextDecoder {
    src: ByteSource,
    dialect: Dialect,
    columns: Columns,
    sensor: Option<SensorSize>,
    policy: OutOfSensor,
    line: u64,
    report: DecodeReport,
    comments: u64,
}

impl TextDecoder {
    pub fn new(mut src: ByteSource, options: &ReadOptions, dialect: Dialect) -> Result<Self, ReadError> {
        let mut line = 0u64;
        let mut sensor = options.sensor;
        let mut columns = Columns { t: 0, x: 1, y: 2, p: 3, count: 4, unit: TimeUnit::Seconds };
        if dialect == Dialect::Csv {
            loop {
                let text = next_line(&mut src, line + 1)?
                    .ok_or_else(|| ReadError::bad_line(src.path(), line + 1, "CSV file has no header line"))?;
                line += 1;
                let text = text.trim();
                if let Some(comment) = text.strip_prefix('#') {
                    if let Some(size) = comment.trim().strip_prefix("sensor") {
                        let parsed = size.trim().parse::<SensorSize>();
                        let parsed = parsed.map_err(|e| ReadError::bad_line(src.path(), line, e))?;
                        sensor = sensor.or(Some(parsed));
                    }
                    continue;
                }
                columns = parse_csv_header(text).map_err(|e| ReadError::bad_line(src.path(), line, e))?;
                break;
            }
        }
        Ok(Self {
            src,
            dialect,
            columns,
            sensor,
            policy: options.out_of_sensor,
            line,
            report: DecodeReport::default(),
            comments: 0,
        })
    }

    fn parse_line(&mut self, text: &[u8], out: &mut EventBatch) -> Result<(), ReadError> {
        let line = self.line;
        let path = self.src.path();
        let bad = |what: String| ReadError::bad_line(path, line, what);
        let separator = if self.dialect == Dialect::Csv { b',' } else { b' ' };
        let mut fields: [&[u8]; 16] = [&[]; 16];
        let mut n = 0usize;
        let split = text.split(|&b| b == separator || (separator == b' ' && b == b'\t'));
        for field in split.filter(|f| separator == b',' || !f.is_empty()) {
            if n < fields.len() {
                fields[n] = field;
            }
            n += 1;
        }
        let c = self.columns;
        if n < c.count {
            return Err(bad(format!("{n} fields, expected {}", c.count)));
        }
        let field = |i: usize| trim(fields[i.min(15)]);
        let t = match c.unit {
            TimeUnit::Seconds => parse_seconds_as_us(field(c.t)),
            TimeUnit::Micros => parse_int(field(c.t)),
            TimeUnit::Nanos => parse_int(field(c.t)).map(|ns| ns.div_euclid(1000)),
        }
        .ok_or_else(|| bad(format!("timestamp `{}` is not a number", String::from_utf8_lossy(field(c.t)))))?;
        let coord = |i: usize, name: &str| {
            parse_int(field(i)).and_then(|v| u16::try_from(v).ok()).ok_or_else(|| {
                bad(format!("{name} `{}` is not a pixel coordinate", String::from_utf8_lossy(field(i))))
            })
        };
        let x = coord(c.x, "x")?;
        let y = coord(c.y, "y")?;
        let on = match field(c.p) {
            b"1" | b"+1" | b"true" | b"True" => true,
            b"0" | b"-1" | b"false" | b"False" => false,
            other => return Err(bad(format!("polarity `{}` is not 0/1 or -1/1", String::from_utf8_lossy(other)))),
        };
        if self.sensor.is_some_and(|s| !s.contains(x, y)) {
            if self.policy == OutOfSensor::Drop {
                self.report.out_of_sensor_dropped += 1;
                return Ok(());
            }
            let s = self.sensor.map(|s| s.to_string()).unwrap_or_default();
            return Err(bad(format!("event at ({x}, {y}) lies outside the {s} sensor")));
        }
        out.push_raw(t, x, y, on);
        Ok(())
    }
}

impl Decoder for TextDecoder {
    fn decode(&mut self, out: &mut EventBatch, batch_events: usize) -> Result<bool, ReadError> {
        let at_end = self.src.peek(CHUNK_BYTES)?.is_empty();
        if at_end {
            return Ok(false);
        }
        let mut parsed_any = false;
        while out.len() < batch_events {
            let avail = self.src.peek(CHUNK_BYTES)?;
            if avail.is_empty() {
                break;
            }
            // Whole lines only; the last line of the file may lack its newline.
            let Some(last_nl) = avail.iter().rposition(|&b| b == b'\n') else {
                if avail.len() >= MAX_LINE_BYTES && avail.len() >= CHUNK_BYTES {
                    return Err(ReadError::bad_line(self.src.path(), self.line + 1, "line longer than 64 KiB"));
                }
                let tail = avail.to_vec();
                self.src.consume(tail.len());
                self.line += 1;
                self.handle_line(&tail, out)?;
                parsed_any = true;
                break;
            };
            let chunk = avail[..=last_nl].to_vec();
            self.src.consume(chunk.len());
            for text in chunk[..last_nl].split(|&b| b == b'\n') {
                self.line += 1;
                self.handle_line(text, out)?;
            }
            parsed_any = true;
        }
        Ok(parsed_any)
    }

    fn position(&self) -> u64 {
        self.src.offset()
    }

    fn sensor(&self) -> Option<SensorSize> {
        self.sensor
    }

    fn report(&self) -> DecodeReport {
        let mut r = self.report.clone();
        if self.comments > 0 {
            r.skip("comment_or_blank_lines", self.comments);
        }
        r
    }
}

impl TextDecoder {
    fn handle_line(&mut self, text: &[u8], out: &mut EventBatch) -> Result<(), ReadError> {
        let text = text.strip_suffix(b"\r").unwrap_or(text);
        let body = trim(text);
        if body.is_empty() || body[0] == b'#' {
            self.comments += 1;
            return Ok(());
        }
        self.parse_line(body, out)
    }
}

/// Reads one line (without its newline) during header parsing.
fn next_line(src: &mut ByteSource, line: u64) -> Result<Option<String>, ReadError> {
    let avail = src.peek(MAX_LINE_BYTES)?;
    if avail.is_empty() {
        return Ok(None);
    }
    let len = match avail.iter().position(|&b| b == b'\n') {
        Some(nl) => nl + 1,
        None if avail.len() < MAX_LINE_BYTES => avail.len(),
        None => return Err(ReadError::bad_line(src.path(), line, "line longer than 64 KiB")),
    };
    let text = String::from_utf8_lossy(&avail[..len]).trim_end().to_string();
    src.consume(len);
    Ok(Some(text))
}

fn parse_csv_header(header: &str) -> Result<Columns, String> {
    let names: Vec<String> = header.split(',').map(|n| n.trim().to_ascii_lowercase()).collect();
    let find = |cands: &[&str]| names.iter().position(|n| cands.contains(&n.as_str()));
    let (t, unit) = if let Some(i) = find(&["t", "t_us", "ts", "timestamp", "t[us]"]) {
        (i, TimeUnit::Micros)
    } else if let Some(i) = find(&["t_s", "t[s]", "time", "seconds"]) {
        (i, TimeUnit::Seconds)
    } else if let Some(i) = find(&["t_ns", "t[ns]"]) {
        (i, TimeUnit::Nanos)
    } else {
        return Err(format!("CSV header `{header}` has no time column (t, t_us, t_s or t_ns)"));
    };
    let need = |cands: &[&str], what: &str| {
        find(cands).ok_or_else(|| format!("CSV header `{header}` has no {what} column"))
    };
    let x = need(&["x"], "x")?;
    let y = need(&["y"], "y")?;
    let p = need(&["p", "polarity", "pol", "on"], "polarity (p)")?;
    Ok(Columns { t, x, y, p, count: names.len(), unit })
}

fn trim(mut s: &[u8]) -> &[u8] {
    while let [b' ' | b'\t' | b'\r', rest @ ..] = s {
        s = rest;
    }
    while let [rest @ .., b' ' | b'\t' | b'\r'] = s {
        s = rest;
    }
    s
}

/// Parses a decimal integer with optional sign.
fn parse_int(s: &[u8]) -> Option<i64> {
    let (neg, digits) = match s {
        [b'-', rest @ ..] => (true, rest),
        [b'+', rest @ ..] => (false, rest),
        _ => (false, s),
    };
    if digits.is_empty() || digits.len() > 18 {
        return None;
    }
    let mut v = 0i64;
    for &b in digits {
        let d = b.wrapping_sub(b'0');
        if d > 9 {
            return None;
        }
        v = v * 10 + d as i64;
    }
    Some(if neg { -v } else { v })
}

/// Converts decimal seconds to microseconds the way the Python tooling around event
/// datasets does (`int(float(t) * 1e6)`, truncating), which the reference figures of the
/// shared recordings follow: `32.925996000` becomes 32 925 995 µs.
pub fn parse_seconds_as_us(s: &[u8]) -> Option<i64> {
    let v: f64 = std::str::from_utf8(s).ok()?.parse().ok()?;
    let us = v * 1e6;
    (us.is_finite() && us.abs() < 9.2e18).then_some(us as i64)
}

/// Writes the text dialects.
pub struct TextWriter<W: Write> {
    out: W,
    path: PathBuf,
    dialect: Dialect,
    line: Vec<u8>,
}

impl<W: Write> TextWriter<W> {
    /// A writer on `out`; CSV gets its header at once.
    pub fn new(mut out: W, path: &Path, dialect: Dialect) -> Result<Self, WriteError> {
        if dialect == Dialect::Csv {
            out.write_all(b"t_us,x,y,p\n")
                .map_err(|source| WriteError::Io { path: path.to_path_buf(), source })?;
        }
        Ok(Self { out, path: path.to_path_buf(), dialect, line: Vec::with_capacity(1 << 16) })
    }
}

impl<W: Write> EventWriter for TextWriter<W> {
    fn write_batch(&mut self, events: &EventBatch) -> Result<(), WriteError> {
        for i in 0..events.len() {
            let (t, x, y, p) = (events.t_us[i], events.x[i], events.y[i], events.p[i]);
            match self.dialect {
                Dialect::Rpg => {
                    let sign = if t < 0 { "-" } else { "" };
                    let a = t.unsigned_abs();
                    // The centre of the microsecond (a trailing 5 at the 7th decimal), so
                    // that truncating float readers, ours too, land in the right one.
                    let _ = writeln!(self.line, "{sign}{}.{:06}5 {x} {y} {p}", a / 1_000_000, a % 1_000_000);
                }
                Dialect::Csv => {
                    let _ = writeln!(self.line, "{t},{x},{y},{p}");
                }
            }
            if self.line.len() > 60_000 {
                self.out.write_all(&self.line).map_err(|source| WriteError::Io { path: self.path.clone(), source })?;
                self.line.clear();
            }
        }
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(), WriteError> {
        let path = self.path.clone();
        let io = |source| WriteError::Io { path: path.clone(), source };
        self.out.write_all(&self.line).map_err(io)?;
        self.out.flush().map_err(io)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_parse_exactly() {
        assert_eq!(parse_seconds_as_us(b"32.925996000"), Some(32_925_995));
        assert_eq!(parse_seconds_as_us(b"32.9259965"), Some(32_925_996));
        assert_eq!(parse_seconds_as_us(b"49.012157999"), Some(49_012_157));
        assert_eq!(parse_seconds_as_us(b"12"), Some(12_000_000));
        assert_eq!(parse_seconds_as_us(b"1e-3"), Some(1000));
        assert_eq!(parse_seconds_as_us(b"abc"), None);
        assert_eq!(parse_seconds_as_us(b"inf"), None);
    }

    #[test]
    fn csv_header_maps_columns() {
        let c = parse_csv_header("x,y,polarity,timestamp").unwrap();
        assert_eq!((c.t, c.x, c.y, c.p, c.unit), (3, 0, 1, 2, TimeUnit::Micros));
        assert!(parse_csv_header("a,b,c").is_err());
    }
}
