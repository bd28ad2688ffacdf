//! The trainable network: the paper's Table 1 in burn, layer for layer the graph that
//! [`Architecture::onnx`] writes, so a trained net exports by handing its weights over.

use burn::module::{Module, Param};
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};

use crate::infer::architecture::{Architecture, DESCRIPTOR_EPS};

/// EventPoint: VGG-style encoder to H/8, detector head (`semi`, 65 channels) and
/// descriptor head (`desc`, D channels, L2-normalized per cell).
#[derive(Module, Debug)]
pub struct EventPointNet {
    /// Encoder convolutions 1a … 4b, in order.
    encoder: Vec<Conv2d>,
    /// 2×2 max pooling after blocks 2 and 3, and after block 1 with Table 1's stem.
    pool: MaxPool2d,
    /// Whether block 1 pools (Table 1's stem; the strided stem reaches H/2 in conv1a).
    pool_first_block: bool,
    /// Detector head: 3×3 then 1×1 to 65 channels.
    detector: Vec<Conv2d>,
    /// Descriptor head: 3×3 then 1×1 to D channels.
    descriptor: Vec<Conv2d>,
}

/// The outputs of one forward pass.
#[derive(Clone, Debug)]
pub struct NetOutput {
    /// Detector logits [N, 65, H/8, W/8].
    pub semi: Tensor<4>,
    /// L2-normalized descriptors [N, D, H/8, W/8].
    pub desc: Tensor<4>,
}

impl EventPointNet {
    /// A net of `arch` with He-normal weights and zero biases drawn from `seed` (the same
    /// initialization as [`Architecture::random_onnx`], so runs are reproducible).
    pub fn init(arch: &Architecture, seed: u64, device: &Device) -> Self {
        Self::from_weights(arch, &arch.he_weights(seed), device)
    }

    /// A net of `arch` with `weights` in [`Architecture::layers`] order (kernel
    /// `[out, in, k, k]` row-major, bias `[out]`).
    pub fn from_weights(arch: &Architecture, weights: &[(Vec<f32>, Vec<f32>)], device: &Device) -> Self {
        let mut convs = arch.layers().into_iter().zip(weights).enumerate().map(|(n, ((_, i, o, k), (w, b)))| {
            let (stride, pad) =
                if n == 0 { (arch.stem.conv1a_stride(), arch.stem.conv1a_padding()) } else { (1, k / 2) };
            let mut conv = Conv2dConfig::new([i, o], [k, k])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                .init(device);
            conv.weight = Param::from_tensor(Tensor::from_data(TensorData::new(w.clone(), [o, i, k, k]), device));
            conv.bias = Some(Param::from_tensor(Tensor::from_data(TensorData::new(b.clone(), [o]), device)));
            conv
        });
        let encoder = convs.by_ref().take(8).collect();
        let detector = convs.by_ref().take(2).collect();
        let descriptor = convs.collect();
        Self {
            encoder,
            pool: MaxPool2dConfig::new([2, 2]).with_strides([2, 2]).init(),
            pool_first_block: arch.stem.pools(),
            detector,
            descriptor,
        }
    }

    /// Runs the net on `image` [N, 1, H, W] (H, W multiples of 8).
    pub fn forward(&self, image: Tensor<4>) -> NetOutput {
        self.forward_with_stem(image).0
    }

    /// As [`EventPointNet::forward`], with the first block's output at H/2 (after its
    /// pooling, if it pools): what a strided stem learns to reproduce when distilled.
    pub fn forward_with_stem(&self, image: Tensor<4>) -> (NetOutput, Tensor<4>) {
        let mut x = image;
        let mut stem = None;
        for (n, conv) in self.encoder.iter().enumerate() {
            x = relu(conv.forward(x));
            if n == 1 {
                if self.pool_first_block {
                    x = self.pool.forward(x);
                }
                stem = Some(x.clone());
            } else if n % 2 == 1 && n < 7 {
                x = self.pool.forward(x);
            }
        }
        let stem = stem.expect("the encoder has a first block");
        let semi = self.detector[1].forward(relu(self.detector[0].forward(x.clone())));
        let raw = self.descriptor[1].forward(relu(self.descriptor[0].forward(x)));
        // x·x → sum → + ε → sqrt → div: exactly the exported graph's normalization.
        let norm = raw.clone().mul(raw.clone()).sum_dim(1).add_scalar(DESCRIPTOR_EPS).sqrt();
        (NetOutput { semi, desc: raw.div(norm) }, stem)
    }

    /// The weights in [`Architecture::layers`] order, for [`Architecture::onnx`].
    pub fn weights(&self) -> Vec<(Vec<f32>, Vec<f32>)> {
        let to_vec = |data: TensorData| data.try_to_vec::<f32>().expect("float parameters");
        self.encoder
            .iter()
            .chain(&self.detector)
            .chain(&self.descriptor)
            .map(|conv| {
                let bias = conv.bias.as_ref().expect("every layer has a bias");
                (to_vec(conv.weight.val().into_data()), to_vec(bias.val().into_data()))
            })
            .collect()
    }
}
