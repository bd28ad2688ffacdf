//! A small writer of ONNX model files (the protobuf wire format, by hand): enough to
//! build graphs of standard operators with float initializers, typed inputs and outputs,
//! and metadata. Tests use it to make models with known responses; the training export
//! can use it where a framework's own exporter falls short. Its reading half takes the
//! float initializers back out of a model (a teacher's weights, for distillation).

/// One dimension of a tensor shape.
#[derive(Clone, Debug, PartialEq)]
pub enum Dim {
    /// A fixed size.
    Fixed(i64),
    /// A named dynamic size.
    Dynamic(String),
}

/// An operator attribute.
#[derive(Clone, Debug, PartialEq)]
pub enum Attr {
    /// An integer.
    Int(i64),
    /// A list of integers.
    Ints(Vec<i64>),
    /// A float.
    Float(f32),
}

/// One graph node.
#[derive(Clone, Debug)]
struct Node {
    op: String,
    inputs: Vec<String>,
    outputs: Vec<String>,
    attrs: Vec<(String, Attr)>,
}

/// A tensor stored in the model: float, or int64 (shapes, axes).
#[derive(Clone, Debug)]
struct Initializer {
    name: String,
    dims: Vec<i64>,
    data_type: u64,
    raw: Vec<u8>,
}

/// An ONNX graph under construction (float inputs and outputs).
#[derive(Clone, Debug, Default)]
pub struct OnnxGraph {
    nodes: Vec<Node>,
    initializers: Vec<Initializer>,
    inputs: Vec<(String, Vec<Dim>)>,
    outputs: Vec<(String, Vec<Dim>)>,
    metadata: Vec<(String, String)>,
}

/// ONNX `TensorProto.DataType.FLOAT` and `INT64`.
const FLOAT: u64 = 1;
const INT64: u64 = 7;
/// IR version and default-domain opset written.
const IR_VERSION: u64 = 8;
const OPSET: u64 = 17;

impl OnnxGraph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// Declares a float graph input.
    pub fn input(&mut self, name: &str, dims: Vec<Dim>) -> &mut Self {
        self.inputs.push((name.into(), dims));
        self
    }

    /// Declares a float graph output.
    pub fn output(&mut self, name: &str, dims: Vec<Dim>) -> &mut Self {
        self.outputs.push((name.into(), dims));
        self
    }

    /// Adds a float initializer of shape `dims` (row-major `data`).
    pub fn initializer(&mut self, name: &str, dims: &[i64], data: Vec<f32>) -> &mut Self {
        assert_eq!(dims.iter().product::<i64>() as usize, data.len(), "initializer {name}: shape and data differ");
        let raw = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.initializers.push(Initializer { name: name.into(), dims: dims.to_vec(), data_type: FLOAT, raw });
        self
    }

    /// Adds an int64 initializer (for operator inputs such as axes).
    pub fn initializer_i64(&mut self, name: &str, dims: &[i64], data: Vec<i64>) -> &mut Self {
        assert_eq!(dims.iter().product::<i64>() as usize, data.len(), "initializer {name}: shape and data differ");
        let raw = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.initializers.push(Initializer { name: name.into(), dims: dims.to_vec(), data_type: INT64, raw });
        self
    }

    /// Adds a node of operator `op`.
    pub fn node(&mut self, op: &str, inputs: &[&str], outputs: &[&str], attrs: Vec<(&str, Attr)>) -> &mut Self {
        self.nodes.push(Node {
            op: op.into(),
            inputs: inputs.iter().map(|s| s.to_string()).collect(),
            outputs: outputs.iter().map(|s| s.to_string()).collect(),
            attrs: attrs.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
        });
        self
    }

    /// Adds a `key = value` metadata entry.
    pub fn metadata(&mut self, key: &str, value: &str) -> &mut Self {
        self.metadata.push((key.into(), value.into()));
        self
    }

    /// The serialized `ModelProto`.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut graph = Vec::new();
        for n in &self.nodes {
            let mut node = Vec::new();
            n.inputs.iter().for_each(|s| bytes_field(&mut node, 1, s.as_bytes()));
            n.outputs.iter().for_each(|s| bytes_field(&mut node, 2, s.as_bytes()));
            bytes_field(&mut node, 4, n.op.as_bytes());
            for (name, attr) in &n.attrs {
                let mut a = Vec::new();
                bytes_field(&mut a, 1, name.as_bytes());
                match attr {
                    Attr::Float(f) => {
                        tag(&mut a, 2, 5);
                        a.extend_from_slice(&f.to_le_bytes());
                        varint_field(&mut a, 20, 1);
                    }
                    Attr::Int(i) => {
                        varint_field(&mut a, 3, *i as u64);
                        varint_field(&mut a, 20, 2);
                    }
                    Attr::Ints(v) => {
                        v.iter().for_each(|i| varint_field(&mut a, 8, *i as u64));
                        varint_field(&mut a, 20, 7);
                    }
                }
                bytes_field(&mut node, 5, &a);
            }
            bytes_field(&mut graph, 1, &node);
        }
        bytes_field(&mut graph, 2, b"eventpoint");
        for init in &self.initializers {
            let mut t = Vec::new();
            init.dims.iter().for_each(|d| varint_field(&mut t, 1, *d as u64));
            varint_field(&mut t, 2, init.data_type);
            bytes_field(&mut t, 8, init.name.as_bytes());
            bytes_field(&mut t, 9, &init.raw);
            bytes_field(&mut graph, 5, &t);
        }
        for (field, list) in [(11, &self.inputs), (12, &self.outputs)] {
            for (name, dims) in list {
                bytes_field(&mut graph, field, &value_info(name, dims));
            }
        }
        let mut model = Vec::new();
        varint_field(&mut model, 1, IR_VERSION);
        bytes_field(&mut model, 2, b"eventpoint");
        bytes_field(&mut model, 3, env!("CARGO_PKG_VERSION").as_bytes());
        bytes_field(&mut model, 7, &graph);
        let mut opset = Vec::new();
        bytes_field(&mut opset, 1, b"");
        varint_field(&mut opset, 2, OPSET);
        bytes_field(&mut model, 8, &opset);
        for (k, v) in &self.metadata {
            let mut e = Vec::new();
            bytes_field(&mut e, 1, k.as_bytes());
            bytes_field(&mut e, 2, v.as_bytes());
            bytes_field(&mut model, 14, &e);
        }
        model
    }
}

/// A float tensor read back from a model's initializers.
#[derive(Clone, Debug, PartialEq)]
pub struct FloatInitializer {
    /// Its name in the graph (`conv1a.w` …).
    pub name: String,
    /// Its shape.
    pub dims: Vec<i64>,
    /// Its values, row-major.
    pub data: Vec<f32>,
}

/// Why a model's initializers could not be read.
#[derive(Debug, thiserror::Error)]
#[error("byte {offset}: {what}")]
pub struct OnnxReadError {
    /// Where in the file the reader stopped.
    pub offset: usize,
    /// What it found there.
    pub what: String,
}

/// The float initializers of a serialized `ModelProto` (data in `raw_data` or in
/// `float_data`), in file order; initializers of other types are skipped.
pub fn read_float_initializers(model: &[u8]) -> Result<Vec<FloatInitializer>, OnnxReadError> {
    let mut out = Vec::new();
    for (field, graph_at, graph) in WireFields::new(model, 0) {
        if field? != (7, Wire::Bytes) {
            continue;
        }
        for (field, at, tensor) in WireFields::new(graph, graph_at) {
            if field? == (5, Wire::Bytes)
                && let Some(init) = read_tensor(tensor, at)?
            {
                out.push(init);
            }
        }
    }
    Ok(out)
}

/// One `TensorProto`, if it holds floats.
fn read_tensor(bytes: &[u8], base: usize) -> Result<Option<FloatInitializer>, OnnxReadError> {
    let (mut name, mut dims, mut data_type, mut data) = (String::new(), Vec::new(), 0, Vec::new());
    for (field, at, value) in WireFields::new(bytes, base) {
        let error = |what: &str| OnnxReadError { offset: at, what: what.to_string() };
        match field? {
            (1, Wire::Varint(d)) => dims.push(d as i64),
            (1, Wire::Bytes) => dims.extend(packed_varints(value, at)?.into_iter().map(|d| d as i64)),
            (2, Wire::Varint(t)) => data_type = t,
            (8, Wire::Bytes) => {
                name = String::from_utf8(value.to_vec()).map_err(|_| error("a name that is not UTF-8"))?
            }
            (4 | 9, Wire::Bytes) => {
                if value.len() % 4 != 0 {
                    return Err(error("float data whose length is not a multiple of 4"));
                }
                data.extend(value.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])));
            }
            _ => {}
        }
    }
    if data_type != FLOAT {
        return Ok(None);
    }
    if dims.iter().product::<i64>() != data.len() as i64 {
        return Err(OnnxReadError {
            offset: base,
            what: format!("initializer {name}: shape {dims:?} but {} values", data.len()),
        });
    }
    Ok(Some(FloatInitializer { name, dims, data }))
}

/// A protobuf field's wire type, with a varint's value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Wire {
    Varint(u64),
    Bytes,
    Fixed,
}

/// One field: (field number, wire), offset of its value in the file, the value's bytes
/// (empty for varints).
type Field<'a> = ((u64, Wire), usize, &'a [u8]);

/// The fields of one protobuf message, as [`Field`]s.
struct WireFields<'a> {
    bytes: &'a [u8],
    base: usize,
    at: usize,
    failed: bool,
}

impl<'a> WireFields<'a> {
    fn new(bytes: &'a [u8], base: usize) -> Self {
        Self { bytes, base, at: 0, failed: false }
    }

    fn varint(&mut self) -> Result<u64, OnnxReadError> {
        let mut value = 0u64;
        for shift in (0..64).step_by(7) {
            let Some(&b) = self.bytes.get(self.at) else {
                return Err(OnnxReadError { offset: self.base + self.at, what: "truncated varint".into() });
            };
            self.at += 1;
            value |= u64::from(b & 0x7f) << shift;
            if b < 0x80 {
                return Ok(value);
            }
        }
        Err(OnnxReadError { offset: self.base + self.at, what: "varint longer than 10 bytes".into() })
    }

    fn take(&mut self, n: usize) -> Result<(usize, &'a [u8]), OnnxReadError> {
        let start = self.at;
        let end = start.checked_add(n).filter(|&e| e <= self.bytes.len()).ok_or_else(|| OnnxReadError {
            offset: self.base + start,
            what: format!("a field of {n} bytes runs past the end of its message"),
        })?;
        self.at = end;
        Ok((self.base + start, &self.bytes[start..end]))
    }

    fn field(&mut self) -> Result<Field<'a>, OnnxReadError> {
        let key_at = self.base + self.at;
        let key = self.varint()?;
        let number = key >> 3;
        match key & 7 {
            0 => {
                let at = self.base + self.at;
                Ok(((number, Wire::Varint(self.varint()?)), at, &[]))
            }
            1 => self.take(8).map(|(at, v)| ((number, Wire::Fixed), at, v)),
            2 => {
                let n = self.varint()? as usize;
                self.take(n).map(|(at, v)| ((number, Wire::Bytes), at, v))
            }
            5 => self.take(4).map(|(at, v)| ((number, Wire::Fixed), at, v)),
            wire => Err(OnnxReadError { offset: key_at, what: format!("wire type {wire} (not protobuf 3)") }),
        }
    }
}

impl<'a> Iterator for WireFields<'a> {
    type Item = (Result<(u64, Wire), OnnxReadError>, usize, &'a [u8]);

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed || self.at >= self.bytes.len() {
            return None;
        }
        Some(match self.field() {
            Ok((field, at, value)) => (Ok(field), at, value),
            Err(e) => {
                self.failed = true;
                let at = e.offset;
                (Err(e), at, &[])
            }
        })
    }
}

/// A packed repeated varint field.
fn packed_varints(bytes: &[u8], base: usize) -> Result<Vec<u64>, OnnxReadError> {
    let mut fields = WireFields::new(bytes, base);
    let mut out = Vec::new();
    while fields.at < bytes.len() {
        out.push(fields.varint()?);
    }
    Ok(out)
}

fn value_info(name: &str, dims: &[Dim]) -> Vec<u8> {
    let mut shape = Vec::new();
    for d in dims {
        let mut dim = Vec::new();
        match d {
            Dim::Fixed(v) => varint_field(&mut dim, 1, *v as u64),
            Dim::Dynamic(s) => bytes_field(&mut dim, 2, s.as_bytes()),
        }
        bytes_field(&mut shape, 1, &dim);
    }
    let mut tensor = Vec::new();
    varint_field(&mut tensor, 1, FLOAT);
    bytes_field(&mut tensor, 2, &shape);
    let mut ty = Vec::new();
    bytes_field(&mut ty, 1, &tensor);
    let mut vi = Vec::new();
    bytes_field(&mut vi, 1, name.as_bytes());
    bytes_field(&mut vi, 2, &ty);
    vi
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn tag(out: &mut Vec<u8>, field: u64, wire: u64) {
    varint(out, field << 3 | wire);
}

fn varint_field(out: &mut Vec<u8>, field: u64, v: u64) {
    tag(out, field, 0);
    varint(out, v);
}

fn bytes_field(out: &mut Vec<u8>, field: u64, bytes: &[u8]) {
    tag(out, field, 2);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_and_fields_follow_the_wire_format() {
        let mut v = Vec::new();
        varint(&mut v, 300);
        assert_eq!(v, [0xac, 0x02]);
        let mut f = Vec::new();
        bytes_field(&mut f, 2, b"ab");
        assert_eq!(f, [0x12, 2, b'a', b'b']);
        let mut g = OnnxGraph::new();
        g.input("x", vec![Dim::Dynamic("n".into()), Dim::Fixed(3)]).output("x", vec![]);
        assert!(g.to_bytes().windows(10).any(|w| w == b"eventpoint"));
    }

    #[test]
    fn float_initializers_read_back_as_written_and_truncation_names_the_byte() {
        let mut g = OnnxGraph::new();
        g.initializer("a.w", &[2, 1, 1, 2], vec![1.0, -2.5, 3.0, 1e-7])
            .initializer_i64("axes", &[1], vec![1])
            .initializer("a.b", &[2], vec![0.5, 0.25]);
        let bytes = g.to_bytes();
        let read = read_float_initializers(&bytes).unwrap();
        assert_eq!(
            read,
            vec![
                FloatInitializer { name: "a.w".into(), dims: vec![2, 1, 1, 2], data: vec![1.0, -2.5, 3.0, 1e-7] },
                FloatInitializer { name: "a.b".into(), dims: vec![2], data: vec![0.5, 0.25] },
            ]
        );
        let err = read_float_initializers(&bytes[..bytes.len() / 2]).unwrap_err();
        assert!(err.offset > 0 && err.offset <= bytes.len(), "{err}");
        assert!(err.to_string().contains("past the end"), "{err}");
    }
}
