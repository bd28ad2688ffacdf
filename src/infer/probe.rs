//! A hand-built model for checking the inference path end to end: its detector fires
//! exactly at isolated bright pixels, so the expected keypoints of any frame are known.
//! It is not a trained model and is never used as one.

use super::model::{META_NORMALIZATION, META_REPRESENTATION, META_WINDOW_US, NORMALIZATION};
use super::onnx::{Attr, Dim, OnnxGraph};
use crate::encode::NetworkInput;
use crate::rng::Rng;

/// Logit gain of a lit pixel and the dustbin's constant logit: a cell with one lit pixel
/// puts ≈ 1 on it; an empty cell gives every pixel e⁰ / (64 + e⁵) ≈ 0.005, under the
/// paper's τ = 0.015.
const PIXEL_GAIN: f32 = 20.0;
const DUSTBIN_LOGIT: f32 = 5.0;

/// The ONNX bytes of the probe: `semi` = Conv 8×8 stride 8 with one-hot kernels (channel
/// k sees pixel k of its cell), `desc` = Conv 8×8 stride 8 with seeded random kernels of
/// `descriptor_dim` channels. Metadata declares Tencode-gray input of `window_us`.
pub fn corner_probe(descriptor_dim: usize, window_us: i64) -> Vec<u8> {
    let mut semi_w = vec![0f32; 65 * 64];
    for k in 0..64 {
        semi_w[k * 64 + k] = PIXEL_GAIN;
    }
    let mut semi_b = vec![0f32; 65];
    semi_b[64] = DUSTBIN_LOGIT;
    let mut rng = Rng::new(0x5eed);
    let desc_w: Vec<f32> = (0..descriptor_dim * 64).map(|_| rng.normal() as f32).collect();
    let dynamic = |n: &str| Dim::Dynamic(n.into());
    let conv = || vec![("kernel_shape", Attr::Ints(vec![8, 8])), ("strides", Attr::Ints(vec![8, 8]))];
    let mut g = OnnxGraph::new();
    g.input("image", vec![dynamic("n"), Dim::Fixed(1), dynamic("h"), dynamic("w")])
        .output("semi", vec![dynamic("n"), Dim::Fixed(65), dynamic("hc"), dynamic("wc")])
        .output("desc", vec![dynamic("n"), Dim::Fixed(descriptor_dim as i64), dynamic("hc"), dynamic("wc")])
        .initializer("semi_w", &[65, 1, 8, 8], semi_w)
        .initializer("semi_b", &[65], semi_b)
        .initializer("desc_w", &[descriptor_dim as i64, 1, 8, 8], desc_w)
        .node("Conv", &["image", "semi_w", "semi_b"], &["semi"], conv())
        .node("Conv", &["image", "desc_w"], &["desc"], conv())
        .metadata(META_REPRESENTATION, NetworkInput::TencodeGray.name())
        .metadata(META_NORMALIZATION, NORMALIZATION)
        .metadata(META_WINDOW_US, &window_us.to_string());
    g.to_bytes()
}
