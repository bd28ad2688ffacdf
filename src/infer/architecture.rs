//! The network of the paper's Table 1 (SuperPoint-like): a VGG-style encoder to H/8, a
//! 65-channel detector head and a D-channel descriptor head, with a width multiplier
//! (1.0 = the paper; smaller for real time on CPU). Written as an ONNX graph with
//! given or seeded He-initialized weights, so benchmarks and exports share one definition.

use super::model::{META_NORMALIZATION, META_REPRESENTATION, META_WINDOW_US, NORMALIZATION, REPRESENTATION};
use super::onnx::{Attr, Dim, OnnxGraph};
use crate::rng::Rng;

/// Added to a descriptor's squared norm before the root (see [`Architecture::onnx`]).
pub const DESCRIPTOR_EPS: f32 = 1e-12;

/// Shape of the network.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Architecture {
    /// Channel multiplier of every layer but the outputs (1.0 = 64-64-128-128, 256 heads).
    pub width: f32,
    /// Descriptor length D.
    pub descriptor_dim: usize,
}

impl Architecture {
    /// The paper's network.
    pub const PAPER: Architecture = Architecture { width: 1.0, descriptor_dim: 256 };

    /// Channels of a layer whose paper width is `c`.
    fn ch(&self, c: usize) -> usize {
        ((c as f32 * self.width).round() as usize).max(1)
    }

    /// The convolution layers as (name, in, out, kernel), in order.
    pub fn layers(&self) -> Vec<(String, usize, usize, usize)> {
        let (c1, c2, c3, c4, c5) = (self.ch(64), self.ch(64), self.ch(128), self.ch(128), self.ch(256));
        vec![
            ("conv1a".into(), 1, c1, 3),
            ("conv1b".into(), c1, c1, 3),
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

    /// As [`Architecture::onnx_with_metadata`] with the contract's metadata only.
    pub fn onnx(&self, weights: &[(Vec<f32>, Vec<f32>)], window_us: i64) -> Vec<u8> {
        self.onnx_with_metadata(weights, window_us, &[])
    }

    /// The ONNX graph with `weights` (kernel `[out, in, k, k]` row-major, bias `[out]`) for
    /// each of [`Architecture::layers`], the contract's metadata and `extra` entries. The descriptor output is L2-normalized per cell
    /// as x·x → sum → + ε → sqrt → div, which every ONNX Runtime build supports (ε inside
    /// the root keeps the training gradient finite where a cell's raw descriptor is 0).
    pub fn onnx_with_metadata(
        &self,
        weights: &[(Vec<f32>, Vec<f32>)],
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
        let conv = |g: &mut OnnxGraph, name: &str, input: &str, output: &str, k: usize| {
            let pad = (k / 2) as i64;
            g.node(
                "Conv",
                &[input, &format!("{name}.w"), &format!("{name}.b")],
                &[output],
                vec![("kernel_shape", Attr::Ints(vec![k as i64; 2])), ("pads", Attr::Ints(vec![pad; 4]))],
            );
        };
        let pool = vec![("kernel_shape", Attr::Ints(vec![2, 2])), ("strides", Attr::Ints(vec![2, 2]))];
        let mut x = "image".to_string();
        for (block, names) in
            [["conv1a", "conv1b"], ["conv2a", "conv2b"], ["conv3a", "conv3b"], ["conv4a", "conv4b"]].iter().enumerate()
        {
            for n in names {
                conv(&mut g, n, &x, &format!("{n}.pre"), 3);
                g.node("Relu", &[&format!("{n}.pre")], &[n], vec![]);
                x = n.to_string();
            }
            if block < 3 {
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
            .metadata(META_REPRESENTATION, REPRESENTATION)
            .metadata(META_NORMALIZATION, NORMALIZATION)
            .metadata(META_WINDOW_US, &window_us.to_string());
        for (key, value) in extra {
            g.metadata(key, value);
        }
        g.to_bytes()
    }
}
