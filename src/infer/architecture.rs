//! The network of the paper's Table 1 (SuperPoint-like): a VGG-style encoder to H/8, a
//! 65-channel detector head and a D-channel descriptor head, with a width multiplier
//! (1.0 = the paper; smaller for real time on CPU) and a choice of stem (the first
//! block at full resolution as the paper, or strided). Written as an ONNX graph with
//! given or seeded He-initialized weights, so benchmarks and exports share one definition.

use super::model::{META_NORMALIZATION, META_REPRESENTATION, META_WINDOW_US, NORMALIZATION};
use super::onnx::{Attr, Dim, FloatInitializer, OnnxGraph};
use crate::encode::NetworkInput;
use crate::rng::Rng;

/// Each layer's (kernel `[out, in, k, k]` row-major, bias `[out]`), in
/// [`Architecture::layers`] order.
pub type LayerWeights = Vec<(Vec<f32>, Vec<f32>)>;

/// Added to a descriptor's squared norm before the root (see [`Architecture::onnx`]).
pub const DESCRIPTOR_EPS: f32 = 1e-12;

/// How the encoder's first block brings the image to H/2.
///
/// The paper's block runs two 3×3 convolutions at full resolution and pools; at 640×480
/// its conv1b alone is 40 % of the quarter-width net's multiply-adds, and both layers
/// stream full-resolution activations through memory, which on a 2-core AVX2 machine
/// makes them half the frame time. The strided stem reaches H/2 in its first layer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stem {
    /// Table 1: conv1a and conv1b (3×3) at H×W, then 2×2 max pooling.
    #[default]
    FullResolution,
    /// conv1a as a 6×6 convolution of stride 2 (padding 2), then conv1b as a 1×1 at H/2,
    /// and no pooling: half the quarter-width net's frame time on AVX2. A 6×6 stride-2
    /// window covers input pixels 2i−2 … 2i+3, exactly the pixels Table 1's pooled cell i
    /// depends on (two 3×3 layers, then 2×2 pooling), centred where it is (2i + 0.5): a
    /// small two-layer network of the same window, so it can be distilled from Table 1's
    /// block and keypoint positions keep their meaning.
    Strided,
}

impl Stem {
    /// conv1a's kernel side.
    pub fn conv1a_kernel(self) -> usize {
        match self {
            Stem::FullResolution => 3,
            Stem::Strided => 6,
        }
    }

    /// conv1b's kernel side.
    pub fn conv1b_kernel(self) -> usize {
        match self {
            Stem::FullResolution => 3,
            Stem::Strided => 1,
        }
    }

    /// conv1a's stride.
    pub fn conv1a_stride(self) -> usize {
        match self {
            Stem::FullResolution => 1,
            Stem::Strided => 2,
        }
    }

    /// conv1a's padding on each side: 1 for a 3×3 kernel, 2 for the strided 6×6 (which
    /// with stride 2 gives exactly H/2 × W/2 for even H, W).
    pub fn conv1a_padding(self) -> usize {
        match self {
            Stem::FullResolution => 1,
            Stem::Strided => 2,
        }
    }

    /// Whether the first block ends with 2×2 max pooling.
    pub fn pools(self) -> bool {
        self == Stem::FullResolution
    }

    /// Its name, as in the configuration and the model's metadata.
    pub fn name(self) -> &'static str {
        match self {
            Stem::FullResolution => "full-resolution",
            Stem::Strided => "strided",
        }
    }
}

/// Shape of the network.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Architecture {
    /// Channel multiplier of every layer but the outputs (1.0 = 64-64-128-128, 256 heads).
    pub width: f32,
    /// Descriptor length D.
    pub descriptor_dim: usize,
    /// The first block (optional in configurations and checkpoints: Table 1's).
    #[serde(default)]
    pub stem: Stem,
}

impl Architecture {
    /// The paper's network.
    pub const PAPER: Architecture = Architecture { width: 1.0, descriptor_dim: 256, stem: Stem::FullResolution };

    /// The paper's network at `width` with descriptors of `descriptor_dim`.
    pub const fn table1(width: f32, descriptor_dim: usize) -> Architecture {
        Architecture { width, descriptor_dim, stem: Stem::FullResolution }
    }

    /// How the model's metadata names it (`eventpoint.architecture`).
    pub fn describe(&self) -> String {
        format!("width {}, descriptor {}, stem {}", self.width, self.descriptor_dim, self.stem.name())
    }

    /// Channels of a layer whose paper width is `c`.
    fn ch(&self, c: usize) -> usize {
        ((c as f32 * self.width).round() as usize).max(1)
    }

    /// The convolution layers as (name, in, out, kernel), in order.
    pub fn layers(&self) -> Vec<(String, usize, usize, usize)> {
        let (c1, c2, c3, c4, c5) = (self.ch(64), self.ch(64), self.ch(128), self.ch(128), self.ch(256));
        vec![
            ("conv1a".into(), 1, c1, self.stem.conv1a_kernel()),
            ("conv1b".into(), c1, c1, self.stem.conv1b_kernel()),
            ("conv2a".into(), c1, c2, 3),
            ("conv2b".into(), c2, c2, 3),
            ("conv3a".into(), c2, c3, 3),
            ("conv3b".into(), c3, c3, 3),
            ("conv4a".into(), c3, c4, 3),
            ("conv4b".into(), c4, c4, 3),
            ("convPa".into(), c4, c5, 3),
            ("convPb".into(), c5, 65, 1),
            ("convDa".into(), c4, c5, 3),
            ("convDb".into(), c5, self.descriptor_dim, 1),
        ]
    }

    /// The architecture and weights of a model this project wrote (read back with
    /// [`super::onnx::read_float_initializers`]): width, descriptor length and stem follow
    /// from conv1a's and convDb's shapes, and every layer must then have its shape.
    pub fn from_initializers(initializers: &[FloatInitializer]) -> Result<(Architecture, LayerWeights), String> {
        let find =
            |name: &str| initializers.iter().find(|t| t.name == name).ok_or_else(|| format!("no initializer {name}"));
        let conv1a = find("conv1a.w")?;
        let conv_db = find("convDb.w")?;
        let (Some(&c1), Some(&k1), Some(&d)) = (conv1a.dims.first(), conv1a.dims.get(2), conv_db.dims.first()) else {
            return Err("conv1a.w and convDb.w must be 4-d".into());
        };
        let stem = match k1 {
            3 => Stem::FullResolution,
            6 => Stem::Strided,
            k => return Err(format!("conv1a.w has a {k}×{k} kernel, neither stem's")),
        };
        let arch = Architecture { width: c1 as f32 / 64.0, descriptor_dim: d as usize, stem };
        let weights = arch
            .layers()
            .iter()
            .map(|(name, i, o, k)| {
                let (w, b) = (find(&format!("{name}.w"))?, find(&format!("{name}.b"))?);
                let expected = [*o as i64, *i as i64, *k as i64, *k as i64];
                if w.dims != expected || b.dims != [*o as i64] {
                    return Err(format!(
                        "{name}: shapes {:?} / {:?}, {} expects {expected:?}",
                        w.dims,
                        b.dims,
                        arch.describe()
                    ));
                }
                Ok((w.data.clone(), b.data.clone()))
            })
            .collect::<Result<_, String>>()?;
        Ok((arch, weights))
    }

    /// Number of weights.
    pub fn parameter_count(&self) -> usize {
        self.layers().iter().map(|(_, i, o, k)| i * o * k * k + o).sum()
    }

    /// The ONNX graph with He-initialized weights from `seed` (for benchmarks and tests;
    /// random weights are not a model).
    pub fn random_onnx(&self, seed: u64, window_us: i64) -> Vec<u8> {
        self.onnx(&self.he_weights(seed), window_us)
    }

    /// He-normal kernels and zero biases for every layer, drawn from `seed` (the initial
    /// weights of training, and the weights of [`Architecture::random_onnx`]).
    pub fn he_weights(&self, seed: u64) -> Vec<(Vec<f32>, Vec<f32>)> {
        let mut rng = Rng::new(seed);
        self.layers()
            .iter()
            .map(|(_, i, o, k)| {
                let std = (2.0 / (i * k * k) as f64).sqrt();
                let w: Vec<f32> = (0..i * o * k * k).map(|_| (std * rng.normal()) as f32).collect();
                (w, vec![0f32; *o])
            })
            .collect()
    }

    /// As [`Architecture::onnx_with_metadata`] for Tencode gray input, with the
    /// contract's metadata only.
    pub fn onnx(&self, weights: &[(Vec<f32>, Vec<f32>)], window_us: i64) -> Vec<u8> {
        self.onnx_with_metadata(weights, NetworkInput::TencodeGray, window_us, &[])
    }

    /// The ONNX graph with `weights` (kernel `[out, in, k, k]` row-major, bias `[out]`) for
    /// each of [`Architecture::layers`], the contract's metadata (its input `input`) and
    /// `extra` entries. The descriptor output is L2-normalized per cell
    /// as x·x → sum → + ε → sqrt → div, which every ONNX Runtime build supports (ε inside
    /// the root keeps the training gradient finite where a cell's raw descriptor is 0).
    pub fn onnx_with_metadata(
        &self,
        weights: &[(Vec<f32>, Vec<f32>)],
        input: NetworkInput,
        window_us: i64,
        extra: &[(&str, String)],
    ) -> Vec<u8> {
        let layers = self.layers();
        assert_eq!(weights.len(), layers.len(), "one (kernel, bias) per layer");
        let dynamic = |n: &str| Dim::Dynamic(n.into());
        let mut g = OnnxGraph::new();
        g.input("image", vec![dynamic("n"), Dim::Fixed(1), dynamic("h"), dynamic("w")])
            .output("semi", vec![dynamic("n"), Dim::Fixed(65), dynamic("hc"), dynamic("wc")])
            .output("desc", vec![dynamic("n"), Dim::Fixed(self.descriptor_dim as i64), dynamic("hc"), dynamic("wc")]);
        for ((name, i, o, k), (w, b)) in layers.iter().zip(weights) {
            g.initializer(&format!("{name}.w"), &[*o as i64, *i as i64, *k as i64, *k as i64], w.clone());
            g.initializer(&format!("{name}.b"), &[*o as i64], b.clone());
        }
        let strided_conv =
            |g: &mut OnnxGraph, name: &str, input: &str, output: &str, k: usize, stride: usize, pad: usize| {
                g.node(
                    "Conv",
                    &[input, &format!("{name}.w"), &format!("{name}.b")],
                    &[output],
                    vec![
                        ("kernel_shape", Attr::Ints(vec![k as i64; 2])),
                        ("strides", Attr::Ints(vec![stride as i64; 2])),
                        ("pads", Attr::Ints(vec![pad as i64; 4])),
                    ],
                );
            };
        let conv = |g: &mut OnnxGraph, name: &str, input: &str, output: &str, k: usize| {
            strided_conv(g, name, input, output, k, 1, k / 2)
        };
        let pool = vec![("kernel_shape", Attr::Ints(vec![2, 2])), ("strides", Attr::Ints(vec![2, 2]))];
        let mut x = "image".to_string();
        for (block, names) in
            [["conv1a", "conv1b"], ["conv2a", "conv2b"], ["conv3a", "conv3b"], ["conv4a", "conv4b"]].iter().enumerate()
        {
            for n in names {
                if *n == "conv1a" {
                    let stem = self.stem;
                    let k = stem.conv1a_kernel();
                    strided_conv(&mut g, n, &x, "conv1a.pre", k, stem.conv1a_stride(), stem.conv1a_padding());
                } else {
                    let k = if *n == "conv1b" { self.stem.conv1b_kernel() } else { 3 };
                    conv(&mut g, n, &x, &format!("{n}.pre"), k);
                }
                g.node("Relu", &[&format!("{n}.pre")], &[n], vec![]);
                x = n.to_string();
            }
            if block < 3 && (block > 0 || self.stem.pools()) {
                let p = format!("pool{}", block + 1);
                g.node("MaxPool", &[&x], &[&p], pool.clone());
                x = p;
            }
        }
        conv(&mut g, "convPa", &x, "convPa.pre", 3);
        g.node("Relu", &["convPa.pre"], &["convPa"], vec![]);
        conv(&mut g, "convPb", "convPa", "semi", 1);
        conv(&mut g, "convDa", &x, "convDa.pre", 3);
        g.node("Relu", &["convDa.pre"], &["convDa"], vec![]);
        conv(&mut g, "convDb", "convDa", "desc.raw", 1);
        g.initializer_i64("axes", &[1], vec![1]);
        g.initializer("eps", &[1], vec![DESCRIPTOR_EPS]);
        g.node("Mul", &["desc.raw", "desc.raw"], &["desc.sq"], vec![])
            .node("ReduceSum", &["desc.sq", "axes"], &["desc.sum"], vec![("keepdims", Attr::Int(1))])
            .node("Add", &["desc.sum", "eps"], &["desc.sum_eps"], vec![])
            .node("Sqrt", &["desc.sum_eps"], &["desc.norm"], vec![])
            .node("Div", &["desc.raw", "desc.norm"], &["desc"], vec![])
            .metadata(META_REPRESENTATION, input.name())
            .metadata(META_NORMALIZATION, NORMALIZATION)
            .metadata(META_WINDOW_US, &window_us.to_string());
        for (key, value) in extra {
            g.metadata(key, value);
        }
        g.to_bytes()
    }
}
