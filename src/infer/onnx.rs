//! A small writer of ONNX model files (the protobuf wire format, by hand): enough to
//! build graphs of standard operators with float initializers, typed inputs and outputs,
//! and metadata. Tests use it to make models with known responses; the training export
//! can use it where a framework's own exporter falls short.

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
}
