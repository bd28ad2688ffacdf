//! The ROS 2 message definitions the ROS 2 sink publishes (`ros/eventpoint_msgs/msg/*.msg`,
//! a package a ROS 2 workspace builds), read at build time: their RIHS01 type hashes by
//! the ROS 2 rule (REP 2011: the SHA-256 of the type description's JSON), and CDR
//! (XCDR1, little-endian) serialization of a message given as JSON whose fields are named
//! as in the definition. An optional field is a bounded sequence `T[<=1]`: JSON `null`
//! is empty, a value is one element; nested JSON arrays of a primitive sequence are
//! flattened (a 3×3 homography as `float64[<=9]`).

use std::collections::BTreeMap;

use serde_json::Value;

/// The package's definitions, by type name (`eventpoint_msgs/msg/Features`), and the
/// standard ones they use.
const DEFINITIONS: &[(&str, &str)] = &[
    ("builtin_interfaces/msg/Time", "int32 sec\nuint32 nanosec\n"),
    // What the ROS 2 source expects (event_camera_msgs' definition, its fields).
    (
        "event_camera_msgs/msg/EventPacket",
        "std_msgs/Header header\nuint32 height\nuint32 width\nuint64 seq\nuint64 time_base\nstring encoding\nuint8 is_bigendian\nuint8[] events\n",
    ),
    ("std_msgs/msg/Header", "builtin_interfaces/Time stamp\nstring frame_id\n"),
    ("eventpoint_msgs/msg/Keypoint", include_str!("../../ros/eventpoint_msgs/msg/Keypoint.msg")),
    ("eventpoint_msgs/msg/TrackPoint", include_str!("../../ros/eventpoint_msgs/msg/TrackPoint.msg")),
    ("eventpoint_msgs/msg/Descriptors", include_str!("../../ros/eventpoint_msgs/msg/Descriptors.msg")),
    ("eventpoint_msgs/msg/Features", include_str!("../../ros/eventpoint_msgs/msg/Features.msg")),
    ("eventpoint_msgs/msg/FrameRef", include_str!("../../ros/eventpoint_msgs/msg/FrameRef.msg")),
    ("eventpoint_msgs/msg/Match", include_str!("../../ros/eventpoint_msgs/msg/Match.msg")),
    ("eventpoint_msgs/msg/MatchSet", include_str!("../../ros/eventpoint_msgs/msg/MatchSet.msg")),
    ("eventpoint_msgs/msg/Matches", include_str!("../../ros/eventpoint_msgs/msg/Matches.msg")),
    ("eventpoint_msgs/msg/HomographyEstimate", include_str!("../../ros/eventpoint_msgs/msg/HomographyEstimate.msg")),
    ("eventpoint_msgs/msg/Homography", include_str!("../../ros/eventpoint_msgs/msg/Homography.msg")),
    ("eventpoint_msgs/msg/Health", include_str!("../../ros/eventpoint_msgs/msg/Health.msg")),
];

/// The element type of a field.
#[derive(Clone, Debug, PartialEq)]
enum Element {
    /// `bool`, `int32`, `float64`, `string`, ...
    Primitive(String),
    /// Another message, by full type name.
    Nested(String),
}

/// How many elements a field holds.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Arity {
    One,
    Array(usize),
    Bounded(usize),
    Unbounded,
}

#[derive(Clone, Debug)]
struct Field {
    name: String,
    element: Element,
    arity: Arity,
}

/// Primitive type ids of the type description (type_description_interfaces/FieldType).
fn primitive_id(name: &str) -> Option<u32> {
    Some(match name {
        "int8" => 2,
        "uint8" => 3,
        "int16" => 4,
        "uint16" => 5,
        "int32" => 6,
        "uint32" => 7,
        "int64" => 8,
        "uint64" => 9,
        "float32" => 10,
        "float64" => 11,
        "char" => 13,
        "bool" => 15,
        "byte" => 16,
        "string" => 17,
        _ => return None,
    })
}

/// Every definition parsed, by type name.
pub struct Definitions {
    types: BTreeMap<String, Vec<Field>>,
}

impl Definitions {
    /// The shipped definitions (a malformed one is a bug in the repository: it panics,
    /// and the tests catch it).
    pub fn shipped() -> Self {
        let types = DEFINITIONS
            .iter()
            .map(|(name, text)| (name.to_string(), parse(name, text).unwrap_or_else(|e| panic!("{name}: {e}"))))
            .collect();
        Self { types }
    }

    fn fields(&self, type_name: &str) -> &[Field] {
        self.types.get(type_name).map_or(&[], Vec::as_slice)
    }

    /// The RIHS01 hash of `type_name`, as `RIHS01_<64 hex digits>`.
    pub fn type_hash(&self, type_name: &str) -> String {
        use sha2::Digest;
        let mut referenced = BTreeMap::new();
        self.collect_nested(type_name, &mut referenced);
        referenced.remove(type_name);
        let description = |name: &str| {
            let fields: Vec<String> = self
                .fields(name)
                .iter()
                .map(|f| {
                    let (base, nested) = match &f.element {
                        Element::Primitive(p) => (primitive_id(p).expect("parsed"), String::new()),
                        Element::Nested(n) => (1, n.clone()),
                    };
                    let (id, capacity) = match f.arity {
                        Arity::One => (base, 0),
                        Arity::Array(n) => (base + 48, n),
                        Arity::Bounded(n) => (base + 96, n),
                        Arity::Unbounded => (base + 144, 0),
                    };
                    format!(
                        "{{\"name\": \"{}\", \"type\": {{\"type_id\": {id}, \"capacity\": {capacity}, \"string_capacity\": 0, \"nested_type_name\": \"{nested}\"}}}}",
                        f.name
                    )
                })
                .collect();
            format!("{{\"type_name\": \"{name}\", \"fields\": [{}]}}", fields.join(", "))
        };
        let json = format!(
            "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
            description(type_name),
            referenced.keys().map(|n: &String| description(n)).collect::<Vec<_>>().join(", ")
        );
        let digest = sha2::Sha256::digest(json.as_bytes());
        format!("RIHS01_{}", digest.iter().map(|b| format!("{b:02x}")).collect::<String>())
    }

    fn collect_nested(&self, type_name: &str, into: &mut BTreeMap<String, ()>) {
        if into.insert(type_name.to_string(), ()).is_some() {
            return;
        }
        for f in self.fields(type_name) {
            if let Element::Nested(n) = &f.element {
                self.collect_nested(n, into);
            }
        }
    }

    /// `value` as the CDR of `type_name`, with its encapsulation header; errors name the
    /// field that does not fit.
    pub fn cdr(&self, type_name: &str, value: &Value) -> Result<Vec<u8>, String> {
        let mut out = Cdr { bytes: vec![0, 1, 0, 0] };
        self.write(type_name, value, &mut out)?;
        Ok(out.bytes)
    }

    fn write(&self, type_name: &str, value: &Value, out: &mut Cdr) -> Result<(), String> {
        for f in self.fields(type_name) {
            let v = value.get(&f.name).ok_or_else(|| format!("{type_name}: no field `{}`", f.name))?;
            let context = |e: String| format!("{type_name}.{}: {e}", f.name);
            match f.arity {
                Arity::One => self.write_element(&f.element, v, out).map_err(context)?,
                arity => {
                    let items: Vec<&Value> = match (v, &f.element) {
                        (Value::Null, _) => vec![],
                        (Value::Array(a), Element::Primitive(_)) => flatten(a),
                        (Value::Array(a), Element::Nested(_)) => a.iter().collect(),
                        (one, _) => vec![one],
                    };
                    match arity {
                        Arity::Array(n) if items.len() != n => {
                            return Err(context(format!("{} elements, not {n}", items.len())));
                        }
                        Arity::Bounded(n) if items.len() > n => {
                            return Err(context(format!("{} elements, more than {n}", items.len())));
                        }
                        Arity::Array(_) => {}
                        _ => out.u32(items.len() as u32),
                    }
                    for item in items {
                        self.write_element(&f.element, item, out).map_err(context)?;
                    }
                }
            }
        }
        Ok(())
    }

    fn write_element(&self, element: &Element, v: &Value, out: &mut Cdr) -> Result<(), String> {
        let p = match element {
            Element::Nested(n) => return self.write(n, v, out),
            Element::Primitive(p) => p.as_str(),
        };
        let int = || v.as_i64().or_else(|| v.as_u64().map(|u| u as i64)).ok_or(format!("{v} is not an integer"));
        let float = || v.as_f64().ok_or(format!("{v} is not a number"));
        match p {
            "bool" => out.raw(&[v.as_bool().ok_or(format!("{v} is not a bool"))? as u8], 1),
            "int8" | "uint8" | "byte" | "char" => out.raw(&[int()? as u8], 1),
            "int16" | "uint16" => out.raw(&(int()? as u16).to_le_bytes(), 2),
            "int32" | "uint32" => out.raw(&(int()? as u32).to_le_bytes(), 4),
            "int64" => out.raw(&int()?.to_le_bytes(), 8),
            "uint64" => out.raw(&v.as_u64().ok_or(format!("{v} is not an unsigned integer"))?.to_le_bytes(), 8),
            "float32" => out.raw(&(float()? as f32).to_le_bytes(), 4),
            "float64" => out.raw(&float()?.to_le_bytes(), 8),
            "string" => {
                let s = v.as_str().ok_or(format!("{v} is not a string"))?;
                out.u32(s.len() as u32 + 1);
                out.raw(s.as_bytes(), 1);
                out.raw(&[0], 1);
            }
            other => return Err(format!("unknown primitive {other}")),
        }
        Ok(())
    }
}

/// Nested JSON arrays as one list of their leaves.
fn flatten(values: &[Value]) -> Vec<&Value> {
    values.iter().flat_map(|v| if let Value::Array(a) = v { flatten(a) } else { vec![v] }).collect()
}

/// A CDR buffer: alignment counts from after the 4-byte encapsulation header.
struct Cdr {
    bytes: Vec<u8>,
}

impl Cdr {
    fn raw(&mut self, b: &[u8], align: usize) {
        while !(self.bytes.len() - 4).is_multiple_of(align) {
            self.bytes.push(0);
        }
        self.bytes.extend_from_slice(b);
    }

    fn u32(&mut self, v: u32) {
        self.raw(&v.to_le_bytes(), 4);
    }
}

/// Parses a `.msg` text of package type `type_name`: one `type name` a line, comments
/// after `#`; constants and default values are not used by these messages.
fn parse(type_name: &str, text: &str) -> Result<Vec<Field>, String> {
    let package = type_name.split('/').next().unwrap_or_default();
    let mut fields = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or_default().trim();
        if line.is_empty() {
            continue;
        }
        let mut parts = line.split_whitespace();
        let (Some(ty), Some(name), None) = (parts.next(), parts.next(), parts.next()) else {
            return Err(format!("line {}: `{line}` is not `type name`", k + 1));
        };
        let (base, arity) = match ty.split_once('[') {
            None => (ty, Arity::One),
            Some((base, rest)) => {
                let bound = rest.strip_suffix(']').ok_or(format!("line {}: unclosed [", k + 1))?;
                let arity = match bound {
                    "" => Arity::Unbounded,
                    b if b.starts_with("<=") => {
                        Arity::Bounded(b[2..].parse().map_err(|e| format!("line {}: {e}", k + 1))?)
                    }
                    b => Arity::Array(b.parse().map_err(|e| format!("line {}: {e}", k + 1))?),
                };
                (base, arity)
            }
        };
        let element = match (primitive_id(base), base.split_once('/')) {
            (Some(_), _) => Element::Primitive(base.to_string()),
            (None, Some((pkg, t))) => Element::Nested(format!("{pkg}/msg/{t}")),
            (None, None) => Element::Nested(format!("{package}/msg/{base}")),
        };
        fields.push(Field { name: name.to_string(), element, arity });
    }
    Ok(fields)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_definition_parses_and_resolves() {
        let d = Definitions::shipped();
        for (name, _) in DEFINITIONS {
            for f in d.fields(name) {
                if let Element::Nested(n) = &f.element {
                    assert!(d.types.contains_key(n), "{name}.{} names {n}, which is not defined", f.name);
                }
            }
        }
        assert!(d.type_hash("eventpoint_msgs/msg/Features").starts_with("RIHS01_"));
    }

    /// The hash of a type we did not write, as PyPI rosbags computes it from
    /// event_camera_msgs' definition (`Typestore.hash_rihs01`).
    #[test]
    fn the_event_packet_hash_is_the_one_rosbags_gives() {
        assert_eq!(
            Definitions::shipped().type_hash("event_camera_msgs/msg/EventPacket"),
            "RIHS01_dca16302358451c0cb7863545d5ecd3862eb1c86331d068f193273d7d0a4a06e"
        );
    }

    #[test]
    fn cdr_aligns_and_counts_like_xcdr1() {
        let d = Definitions::shipped();
        let v = serde_json::json!({"earlier": {"seq": 3, "t_us": -1}, "h": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "matches": 4, "inliers": 2});
        let b = d.cdr("eventpoint_msgs/msg/HomographyEstimate", &v).unwrap();
        // header 4 | seq u64 | t_us i64 | count u32 (+4 pad) | 9 f64 | u64 | u64
        assert_eq!(b.len(), 4 + 8 + 8 + 4 + 4 + 72 + 8 + 8);
        assert_eq!(&b[20..24], &9u32.to_le_bytes());
        let none = d
            .cdr(
                "eventpoint_msgs/msg/HomographyEstimate",
                &serde_json::json!({"earlier": {"seq": 3, "t_us": -1}, "h": null, "matches": 4, "inliers": 0}),
            )
            .unwrap();
        assert_eq!(&none[20..24], &0u32.to_le_bytes());
        let e = d.cdr("eventpoint_msgs/msg/FrameRef", &serde_json::json!({"seq": 1})).unwrap_err();
        assert!(e.contains("t_us"), "{e}");
    }
}
