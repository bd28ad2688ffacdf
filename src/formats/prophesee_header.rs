//! The `%` text header that starts Prophesee `.raw` and `.dat` files.
//!
//! Lines start with `%`, hold `key value`, and end with `\n`; an optional `% end` line
//! closes the header. A line that is not printable text is taken as the start of the
//! binary data, since the first data byte may itself be `%`.

use super::{ByteSource, ReadError};
use crate::events::SensorSize;

/// Longest header line accepted, and the whole header's limit.
const MAX_LINE_BYTES: usize = 4096;
const MAX_HEADER_BYTES: u64 = 1 << 20;

/// The parsed header: `key value` pairs in file order.
#[derive(Clone, Debug, Default)]
pub struct PropheseeHeader {
    /// Each header line as (key, value), without the leading `% `.
    pub entries: Vec<(String, String)>,
}

impl PropheseeHeader {
    /// Consumes the header lines at the start of `src` (none is fine).
    pub fn parse(src: &mut ByteSource) -> Result<Self, ReadError> {
        let mut entries = Vec::new();
        loop {
            if src.offset() > MAX_HEADER_BYTES {
                return Err(ReadError::corrupt(src.path(), src.offset(), "`%` header longer than 1 MiB"));
            }
            let head = src.peek(MAX_LINE_BYTES)?;
            if head.first() != Some(&b'%') {
                break;
            }
            let Some(nl) = head.iter().position(|&b| b == b'\n') else { break };
            let line = &head[1..nl];
            let printable = line.iter().all(|&b| b == b'\t' || b == b'\r' || (0x20..0x7f).contains(&b));
            if !printable {
                break;
            }
            let line = String::from_utf8_lossy(line).trim().to_string();
            src.consume(nl + 1);
            if line == "end" {
                break;
            }
            let (key, value) = line.split_once(char::is_whitespace).unwrap_or((&line, ""));
            entries.push((key.to_string(), value.trim().to_string()));
        }
        Ok(Self { entries })
    }

    /// The value of the first entry named `key` (case-insensitive).
    pub fn get(&self, key: &str) -> Option<&str> {
        self.entries.iter().find(|(k, _)| k.eq_ignore_ascii_case(key)).map(|(_, v)| v.as_str())
    }

    /// Sensor size from `geometry`, `format ...;width=;height=`, `Width`/`Height`, or
    /// the camera's plugin name or sensor generation.
    pub fn sensor(&self) -> Option<SensorSize> {
        if let Some(g) = self.get("geometry").and_then(|g| g.parse().ok()) {
            return Some(g);
        }
        if let Some(format) = self.get("format") {
            let field = |name: &str| {
                format.split(';').find_map(|kv| {
                    let (k, v) = kv.split_once('=')?;
                    (k.trim() == name).then(|| v.trim().parse::<u16>().ok()).flatten()
                })
            };
            if let (Some(w), Some(h)) = (field("width"), field("height")) {
                return Some(SensorSize::new(w, h));
            }
        }
        let num = |k: &str| self.get(k).and_then(|v| v.parse::<u16>().ok()).filter(|&n| n > 0);
        if let (Some(w), Some(h)) = (num("Width"), num("Height")) {
            return Some(SensorSize::new(w, h));
        }
        let camera = [self.get("plugin_name"), self.get("sensor_generation")]
            .into_iter()
            .flatten()
            .collect::<Vec<_>>()
            .join(" ")
            .to_ascii_lowercase();
        sensor_of_camera(&camera)
    }
}

/// Known Prophesee sensors by the names their plugins and headers use.
fn sensor_of_camera(name: &str) -> Option<SensorSize> {
    const KNOWN: [(&str, SensorSize); 7] = [
        ("imx636", SensorSize::new(1280, 720)),
        ("gen41", SensorSize::new(1280, 720)),
        ("gen4", SensorSize::new(1280, 720)),
        ("imx8", SensorSize::new(320, 320)),
        ("genx320", SensorSize::new(320, 320)),
        ("gen31", SensorSize::new(640, 480)),
        ("gen3", SensorSize::new(640, 480)),
    ];
    if let Some((_, s)) = KNOWN.iter().find(|(k, _)| name.contains(k)) {
        return Some(*s);
    }
    // `sensor_generation` values such as `4.2` or `3.1`.
    match name.split_whitespace().last()? {
        g if g.starts_with("4.") => Some(SensorSize::new(1280, 720)),
        g if g.starts_with("3.") => Some(SensorSize::new(640, 480)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(bytes: &[u8]) -> (PropheseeHeader, u64) {
        let mut src = ByteSource::new(Box::new(std::io::Cursor::new(bytes.to_vec())), "h".into());
        let h = PropheseeHeader::parse(&mut src).unwrap();
        (h, src.offset())
    }

    #[test]
    fn geometry_and_plugin_names_give_the_sensor() {
        let (h, end) = parse(b"% evt 3.0\n% geometry 1280x720\n% end\n\x00\x80");
        assert_eq!(h.sensor(), Some(SensorSize::new(1280, 720)));
        assert_eq!(end, 36);
        let (h, _) = parse(b"% plugin_name hal_plugin_gen3_fx3\n% evt 2.0\n\x01");
        assert_eq!(h.sensor(), Some(SensorSize::new(640, 480)));
        let (h, _) = parse(b"% format EVT3;height=320;width=320\n");
        assert_eq!(h.sensor(), Some(SensorSize::new(320, 320)));
    }

    #[test]
    fn binary_data_starting_with_percent_is_not_header() {
        let (h, end) = parse(b"% evt 3.0\n%\x80\x01\n");
        assert_eq!(h.entries.len(), 1);
        assert_eq!(end, 10);
    }
}
