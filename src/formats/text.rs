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
    /// For each of the first 16 fields: 0 = t, 1 = x, 2 = y, 3 = p, 255 = ignored.
    roles: [u8; 16],
}

impl Columns {
    fn new(t: usize, x: usize, y: usize, p: usize, count: usize, unit: TimeUnit) -> Self {
        let mut roles = [255u8; 16];
        for (role, field) in [t, x, y, p].into_iter().enumerate() {
            if field < roles.len() {
                roles[field] = role as u8;
            }
        }
        Self { t, x, y, p, count, unit, roles }
    }
}

/// [`Decoder`] over a text file.
pub(crate) struct TextDecoder {
    src: ByteSource,
    rules: LineRules,
    line: u64,
    report: DecodeReport,
    comments: u64,
}

/// How lines are read: layout, columns, sensor bounds.
#[derive(Clone, Copy, Debug)]
struct LineRules {
    dialect: Dialect,
    columns: Columns,
    sensor: Option<SensorSize>,
    policy: OutOfSensor,
}

impl TextDecoder {
    pub fn new(mut src: ByteSource, options: &ReadOptions, dialect: Dialect) -> Result<Self, ReadError> {
        let mut line = 0u64;
        let mut sensor = options.sensor;
        let mut columns = Columns::new(0, 1, 2, 3, 4, TimeUnit::Seconds);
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
            rules: LineRules { dialect, columns, sensor, policy: options.out_of_sensor },
            line,
            report: DecodeReport::default(),
            comments: 0,
        })
    }
}

impl LineRules {
    /// The general path for one line: comments and blank lines are counted, anything
    /// malformed is an error naming the line.
    fn parse(
        &self,
        path: &Path,
        line: u64,
        text: &[u8],
        report: &mut DecodeReport,
        comments: &mut u64,
        out: &mut EventBatch,
    ) -> Result<(), ReadError> {
        let text = text.strip_suffix(b"\r").unwrap_or(text);
        let text = trim(text);
        if text.is_empty() || text[0] == b'#' {
            *comments += 1;
            return Ok(());
        }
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
        let field = |i: usize| trim(fields[i]);
        let t = match c.unit {
            TimeUnit::Seconds => parse_seconds_as_us(field(c.t)),
            TimeUnit::Micros => parse_int(field(c.t)),
            TimeUnit::Nanos => parse_int(field(c.t)).map(|ns| ns.div_euclid(1000)),
        }
        .ok_or_else(|| bad(format!("timestamp `{}` is not a number", String::from_utf8_lossy(field(c.t)))))?;
        let coord = |i: usize, name: &str| {
            parse_int(field(i))
                .and_then(|v| u16::try_from(v).ok())
                .ok_or_else(|| bad(format!("{name} `{}` is not a pixel coordinate", String::from_utf8_lossy(field(i)))))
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
                report.out_of_sensor_dropped += 1;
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
        let mut parsed_any = false;
        let sensor = self.rules.sensor.unwrap_or(SensorSize::new(u16::MAX, u16::MAX));
        while out.len() < batch_events {
            if self.src.peek(CHUNK_BYTES)?.is_empty() {
                break;
            }
            let (avail, path) = (self.src.available(), self.src.path());
            // Whole lines only; the last line of the file may lack its newline.
            let Some(last_nl) = avail.iter().rposition(|&b| b == b'\n') else {
                if avail.len() >= CHUNK_BYTES {
                    return Err(ReadError::bad_line(path, self.line + 1, "line longer than 1 MiB"));
                }
                self.line += 1;
                self.rules.parse(path, self.line, avail, &mut self.report, &mut self.comments, out)?;
                let n = avail.len();
                self.src.consume(n);
                parsed_any = true;
                break;
            };
            let chunk = &avail[..=last_nl];
            let mut start = 0;
            for end in memchr::memchr_iter(b'\n', chunk) {
                let text = &chunk[start..end];
                self.line += 1;
                let parsed = match self.rules.dialect {
                    Dialect::Rpg => fast_rpg_line(&chunk[start..], text.len()),
                    Dialect::Csv => None,
                }
                .or_else(|| fast_line(&chunk[start..], text.len(), &self.rules.columns, self.rules.dialect));
                match parsed {
                    Some((t, x, y, on)) if sensor.contains(x, y) => out.push_raw(t, x, y, on),
                    _ => self.rules.parse(path, self.line, text, &mut self.report, &mut self.comments, out)?,
                }
                start = end + 1;
            }
            self.src.consume(last_nl + 1);
            parsed_any = true;
        }
        Ok(parsed_any)
    }

    fn position(&self) -> u64 {
        self.src.offset()
    }

    fn sensor(&self) -> Option<SensorSize> {
        self.rules.sensor
    }

    fn report(&self) -> DecodeReport {
        let mut r = self.report.clone();
        if self.comments > 0 {
            r.skip("comment_or_blank_lines", self.comments);
        }
        r
    }
}

const POW10_U64: [u64; 20] = {
    let mut p = [1u64; 20];
    let mut k = 1;
    while k < 20 {
        p[k] = p[k - 1] * 10;
        k += 1;
    }
    p
};

/// The run of decimal digits at `buf[i..]` (at most 16) as a number and its length,
/// eight bytes at a time without a branch per digit: a digit-length loop would
/// mispredict once for every field of varying width.
#[inline]
fn digits_swar(buf: &[u8], i: usize) -> (u64, usize) {
    let (first, len) = digits8(buf, i);
    if len < 8 {
        return (first, len);
    }
    let (second, len2) = digits8(buf, i + 8);
    (first * POW10_U64[len2] + second, 8 + len2)
}

/// Up to 8 leading digits of `buf[i..]`.
#[inline]
fn digits8(buf: &[u8], i: usize) -> (u64, usize) {
    let v = match buf.get(i..i + 8) {
        Some(b) => u64::from_le_bytes(b.try_into().expect("8 bytes")),
        None => {
            let mut pad = [b' '; 8];
            let rest = buf.get(i..).unwrap_or(&[]);
            pad[..rest.len()].copy_from_slice(rest);
            u64::from_le_bytes(pad)
        }
    };
    // A byte is a digit when its high nibble is 3 and its low nibble at most 9.
    let high_not_3 = (v & 0xf0f0_f0f0_f0f0_f0f0) ^ 0x3030_3030_3030_3030;
    let low_over_9 = ((v & 0x0f0f_0f0f_0f0f_0f0f) + 0x0606_0606_0606_0606) & 0xf0f0_f0f0_f0f0_f0f0;
    let not_digit = high_not_3 | low_over_9;
    let len = (not_digit.trailing_zeros() / 8) as usize;
    if len == 0 {
        return (0, 0);
    }
    // Digits to the top bytes (zeros below act as leading zeros), then pairwise sums.
    let mut d = (v & 0x0f0f_0f0f_0f0f_0f0f) << (8 * (8 - len));
    d = (d * 10 + (d >> 8)) & 0x00ff_00ff_00ff_00ff;
    d = (d * 100 + (d >> 16)) & 0x0000_ffff_0000_ffff;
    d = (d * 10000 + (d >> 32)) & 0xffff_ffff;
    (d, len)
}

/// One numeric field as read in one pass: sign, digits as an integer, digits after the
/// decimal point (`None` without a point).
#[derive(Clone, Copy)]
struct Number {
    negative: bool,
    mantissa: u64,
    frac_digits: Option<usize>,
}

impl Number {
    fn int(self) -> Option<i64> {
        let v = i64::try_from(self.mantissa).ok()?;
        self.frac_digits.is_none().then_some(if self.negative { -v } else { v })
    }

    /// Seconds to microseconds exactly as [`parse_seconds_as_us`] does.
    fn seconds_as_us(self) -> Option<i64> {
        const POW10: [f64; 16] = [1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15];
        let v = self.mantissa as f64 / POW10[self.frac_digits.unwrap_or(0)];
        Some(((if self.negative { -v } else { v }) * 1e6) as i64)
    }
}

/// One well-formed line in one pass, numbers parsed while scanning, or `None` for
/// anything unusual (comments, blank lines, long numbers, errors), which the general path
/// then judges and reports precisely.
/// The RPG layout `t x y p` read straight through, single spaces between fields (what
/// the dataset and our writer produce); anything else returns `None` for [`fast_line`].
#[inline]
fn fast_rpg_line(buf: &[u8], n: usize) -> Option<(i64, u16, u16, bool)> {
    let (int, int_len) = digits_swar(buf, 0);
    let mut i = int_len;
    let (mantissa, frac_digits) = if buf.get(i) == Some(&b'.') {
        let (frac, frac_len) = digits_swar(buf, i + 1);
        i += 1 + frac_len;
        (int.wrapping_mul(POW10_U64[frac_len.min(19)]).wrapping_add(frac), frac_len)
    } else {
        (int, 0)
    };
    if int_len == 0 || int_len + frac_digits > 15 || buf.get(i) != Some(&b' ') {
        return None;
    }
    let t = Number { negative: false, mantissa, frac_digits: Some(frac_digits) }.seconds_as_us()?;
    let field = |i: &mut usize| -> Option<u64> {
        let (v, len) = digits8(buf, *i + 1);
        *i += 1 + len;
        (len > 0 && len < 8).then_some(v)
    };
    let x = u16::try_from(field(&mut i)?).ok()?;
    if buf.get(i) != Some(&b' ') {
        return None;
    }
    let y = u16::try_from(field(&mut i)?).ok()?;
    if buf.get(i) != Some(&b' ') {
        return None;
    }
    let on = match buf.get(i + 1) {
        Some(b'1') => true,
        Some(b'0') => false,
        _ => return None,
    };
    (i + 2 == n).then_some((t, x, y, on))
}

/// `buf` starts with the line, whose length is `n`; it may continue past the line (the
/// digit reader looks up to 16 bytes ahead, and a newline stops it).
#[inline]
fn fast_line(buf: &[u8], n: usize, c: &Columns, dialect: Dialect) -> Option<(i64, u16, u16, bool)> {
    let text = &buf[..n];
    let csv = dialect == Dialect::Csv;
    let mut values = [Number { negative: false, mantissa: 0, frac_digits: None }; 4];
    let mut i = 0usize;
    let mut field = 0usize;
    while i < n {
        let b = text[i];
        if !csv && (b == b' ' || b == b'\t') {
            i += 1;
            continue;
        }
        if b == b'\r' && i + 1 == n {
            break;
        }
        // A field: [-]digits[.digits], at most 15 digits, read 8 bytes at a time.
        let negative = b == b'-';
        i += negative as usize;
        let (int, int_len) = digits_swar(buf, i);
        i += int_len;
        let (mut mantissa, mut digits, mut frac_digits) = (int, int_len, None);
        if i < n && text[i] == b'.' {
            let (frac, frac_len) = digits_swar(buf, i + 1);
            i += 1 + frac_len;
            mantissa = mantissa.wrapping_mul(POW10_U64[frac_len.min(19)]).wrapping_add(frac);
            digits += frac_len;
            frac_digits = Some(frac_len);
        }
        if digits == 0 || digits > 15 || i > n {
            return None;
        }
        let num = Number { negative, mantissa, frac_digits };
        if let Some(&role) = c.roles.get(field)
            && (role as usize) < values.len()
        {
            values[role as usize] = num;
        }
        field += 1;
        if i < n {
            match text[i] {
                b',' if csv => i += 1,
                b' ' | b'\t' if !csv => {}
                b'\r' if i + 1 == n => break,
                _ => return None,
            }
        }
    }
    if field != c.count {
        return None;
    }
    let [t, x, y, p] = values;
    let t = match c.unit {
        TimeUnit::Seconds => t.seconds_as_us()?,
        TimeUnit::Micros => t.int()?,
        TimeUnit::Nanos => t.int()?.div_euclid(1000),
    };
    let x = u16::try_from(x.int()?).ok()?;
    let y = u16::try_from(y.int()?).ok()?;
    let on = match p.int()? {
        1 => true,
        0 => false,
        _ => return None,
    };
    Some((t, x, y, on))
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
    let need =
        |cands: &[&str], what: &str| find(cands).ok_or_else(|| format!("CSV header `{header}` has no {what} column"));
    let x = need(&["x"], "x")?;
    let y = need(&["y"], "y")?;
    let p = need(&["p", "polarity", "pol", "on"], "polarity (p)")?;
    if names.len() > 16 {
        return Err(format!("CSV header `{header}` has {} columns; at most 16 are supported", names.len()));
    }
    Ok(Columns::new(t, x, y, p, names.len(), unit))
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
    let v = parse_decimal(s).or_else(|| std::str::from_utf8(s).ok()?.parse::<f64>().ok())?;
    let us = v * 1e6;
    (us.is_finite() && us.abs() < 9.2e18).then_some(us as i64)
}

/// Plain decimals (`[-]digits[.digits]`, at most 15 significant digits) as the
/// correctly rounded f64 that a full float parser gives: the digits form an exact
/// integer below 2^53 and the power of ten is exact, so one IEEE division rounds once.
/// Anything else (exponents, more digits) returns `None` for the general parser.
fn parse_decimal(s: &[u8]) -> Option<f64> {
    const POW10: [f64; 16] = [1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15];
    let (neg, body) = match s {
        [b'-', rest @ ..] => (true, rest),
        _ => (false, s),
    };
    let mut mantissa = 0u64;
    let mut digits = 0usize;
    let mut frac_digits = None;
    for (i, &b) in body.iter().enumerate() {
        match b {
            b'0'..=b'9' => {
                mantissa = mantissa * 10 + (b - b'0') as u64;
                digits += 1;
            }
            b'.' if frac_digits.is_none() => frac_digits = Some(body.len() - i - 1),
            _ => return None,
        }
    }
    if digits == 0 || digits > 15 {
        return None;
    }
    let v = mantissa as f64 / POW10[frac_digits.unwrap_or(0)];
    Some(if neg { -v } else { v })
}

/// Writes the text dialects.
pub struct TextWriter<W: Write> {
    out: W,
    path: PathBuf,
    dialect: Dialect,
    line: Vec<u8>,
}

impl<W: Write> TextWriter<W> {
    /// A writer on `out`; the sensor size (as the `# sensor WxH` line the reader takes)
    /// and CSV's header are written at once.
    pub fn new(mut out: W, path: &Path, dialect: Dialect, sensor: Option<SensorSize>) -> Result<Self, WriteError> {
        let io = |source| WriteError::Io { path: path.to_path_buf(), source };
        if let Some(sensor) = sensor {
            writeln!(out, "# sensor {sensor}").map_err(io)?;
        }
        if dialect == Dialect::Csv {
            out.write_all(b"t_us,x,y,p\n").map_err(io)?;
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
        assert_eq!(parse_seconds_as_us(b"-0.5"), Some(-500_000));
        // The fast path gives exactly what the float parser gives.
        for text in ["49.012157999", "0.000001", "913.716224", "17.2955449999", "123456.789012"] {
            let slow = (text.parse::<f64>().unwrap() * 1e6) as i64;
            assert_eq!(parse_seconds_as_us(text.as_bytes()), Some(slow), "{text}");
        }
    }

    #[test]
    fn swar_digits_match_a_plain_parse() {
        for text in ["0", "7", "12", "1234567", "12345678", "123456789", "1234567890123456", "12x", "x", ""] {
            let want_len = text.bytes().take_while(u8::is_ascii_digit).count().min(16);
            let want = text[..want_len].parse::<u64>().unwrap_or(0);
            assert_eq!(digits_swar(text.as_bytes(), 0), (want, want_len), "{text}");
        }
        let line = b"49.012157999 12 7 1\n";
        assert_eq!(fast_rpg_line(line, line.len() - 1), Some((49_012_157, 12, 7, true)));
        assert_eq!(fast_rpg_line(b"1.5 3 4 0\n", 9), Some((1_500_000, 3, 4, false)));
        assert_eq!(fast_rpg_line(b"1.5  3 4 0\n", 10), None, "double spaces take the general path");
        assert_eq!(fast_rpg_line(b"1.5 3 4 0 9\n", 11), None);
        assert_eq!(
            fast_line(line, line.len() - 1, &Columns::new(0, 1, 2, 3, 4, TimeUnit::Seconds), Dialect::Rpg),
            Some((49_012_157, 12, 7, true))
        );
    }

    #[test]
    fn csv_header_maps_columns() {
        let c = parse_csv_header("x,y,polarity,timestamp").unwrap();
        assert_eq!((c.t, c.x, c.y, c.p, c.unit), (3, 0, 1, 2, TimeUnit::Micros));
        assert!(parse_csv_header("a,b,c").is_err());
    }
}
