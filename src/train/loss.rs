//! The paper's losses (Sec. 3.4): focal loss on the 65-channel detector output and the
//! hinge loss on descriptor pairs.

use burn::tensor::activation::{log_softmax, relu};
use burn::tensor::{Tensor, TensorData};

use crate::train::dataset::DUSTBIN;

/// Focal-loss parameters (the paper: α = 0.75, γ = 2).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FocalParams {
    /// Weight of the positive (labelled) channel; 1 − α weighs the others.
    pub alpha: f64,
    /// Focusing exponent.
    pub gamma: f64,
}

/// Hinge-loss parameters (the paper: m_p = 1, m_n = 0.2).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HingeParams {
    /// Positive margin m_p: corresponding descriptors are pushed to similarity ≥ m_p.
    pub positive_margin: f64,
    /// Negative margin m_n: other pairs are pushed to similarity ≤ m_n.
    pub negative_margin: f64,
    /// Weight λ of the positive term. `None` balances the two terms (λ = negative pairs /
    /// positive pairs in each batch), so both count equally however many cells a frame
    /// has. The paper prints 0.001, which would leave the few positive pairs (about 1 in
    /// 300 at 30×40 cells) nearly unweighted; SuperPoint's 250 at that size is close to
    /// balanced, which is what `None` gives at every size.
    pub lambda: Option<f64>,
    /// Correspondence distance ε, pixels (the paper: 8).
    pub epsilon_px: f64,
}

/// One-hot targets [N, 65, Hc, Wc] from cell labels (one `u8` per cell, row-major, per
/// image; [`DUSTBIN`] for no keypoint).
pub fn one_hot(labels: &[Vec<u8>], hc: usize, wc: usize, device: &burn::tensor::Device) -> Tensor<4> {
    let n = labels.len();
    let mut data = vec![0f32; n * 65 * hc * wc];
    for (b, image) in labels.iter().enumerate() {
        assert_eq!(image.len(), hc * wc, "one label per cell");
        for (cell, &label) in image.iter().enumerate() {
            let channel = label.min(DUSTBIN) as usize;
            data[(b * 65 + channel) * hc * wc + cell] = 1.0;
        }
    }
    Tensor::from_data(TensorData::new(data, [n, 65, hc, wc]), device)
}

/// The detector loss l_p: focal loss on the softmax of `semi` against one-hot `target`,
/// averaged over the 65·Hc·Wc outputs and the batch; `image_weights` [N, 1, 1, 1] scales
/// each image's term.
pub fn focal_loss(
    semi: Tensor<4>,
    target: Tensor<4>,
    params: FocalParams,
    image_weights: Option<Tensor<4>>,
) -> Tensor<1> {
    let log_p = log_softmax(semi, 1);
    let p = log_p.clone().exp();
    // log(1 − p), kept finite where the softmax saturates.
    let log_not_p = p.clone().neg().add_scalar(1.0).clamp_min(1e-7).log();
    let positive = p.clone().neg().add_scalar(1.0).powf_scalar(params.gamma).mul(log_p).mul_scalar(params.alpha);
    let negative = p.powf_scalar(params.gamma).mul(log_not_p).mul_scalar(1.0 - params.alpha);
    let not_target = target.clone().neg().add_scalar(1.0);
    let per_output = positive.mul(target).add(negative.mul(not_target)).neg();
    let per_output = match image_weights {
        Some(w) => per_output.mul(w),
        None => per_output,
    };
    per_output.mean().reshape([1])
}

/// The descriptor loss l_desc between `desc_a` and `desc_b` ([N, D, Hc, Wc], unit
/// length per cell): `correspondence` [N, P, P] (P = Hc·Wc) is 1 where cell i of a and
/// cell j of b see the same point (s in the paper), `mask` [N, P, P] weighs the pairs
/// that count (0 for the others; 1 each for the paper's loss). With λ =
/// [`HingeParams::lambda`] the result is the paper's (λ·Σ positive terms + Σ negative
/// terms) / pairs; without, the weighted mean over positive pairs plus the weighted mean
/// over negative pairs.
///
/// `hardest_negative_weight` adds a term that is not in the paper: for each cell of `a`
/// with a correspondence, the hinge (margin m_n) on its most similar non-corresponding
/// cell of `b`, averaged over those cells. The mean over all negative pairs is ruled by
/// the many easy ones, while nearest-neighbour matching fails on the hardest.
pub fn descriptor_loss(
    desc_a: Tensor<4>,
    desc_b: Tensor<4>,
    correspondence: Tensor<3>,
    mask: Tensor<3>,
    params: HingeParams,
    hardest_negative_weight: Option<f64>,
) -> Tensor<1> {
    let [n, d, hc, wc] = desc_a.dims();
    let a = desc_a.reshape([n, d, hc * wc]);
    let b = desc_b.reshape([n, d, hc * wc]);
    let similarity = a.swap_dims(1, 2).matmul(b);
    let positive_pairs = correspondence.clone().mul(mask.clone());
    let negative_pairs = correspondence.neg().add_scalar(1.0).mul(mask);
    let positive = relu(similarity.clone().neg().add_scalar(params.positive_margin)).mul(positive_pairs.clone());
    let negative = relu(similarity.clone().sub_scalar(params.negative_margin)).mul(negative_pairs.clone());
    let count = |t: Tensor<3>| t.sum().into_scalar::<f32>().max(1.0) as f64;
    let (n_pos, n_neg) = (count(positive_pairs.clone()), count(negative_pairs.clone()));
    // The paper's form, (λ·Σ positive + Σ negative) / pairs, or both means.
    let (w_pos, w_neg) = match params.lambda {
        Some(lambda) => (lambda / (n_pos + n_neg), 1.0 / (n_pos + n_neg)),
        None => (1.0 / n_pos, 1.0 / n_neg),
    };
    let paper = positive.sum().mul_scalar(w_pos).add(negative.sum().mul_scalar(w_neg)).reshape([1]);
    let Some(weight) = hardest_negative_weight else { return paper };
    // Cells that are no negative of a row sit at similarity −2, below any real one.
    let is_negative = negative_pairs.clone().greater_elem(0.0).float();
    let hardest = similarity.mul(is_negative.clone()).sub(is_negative.neg().add_scalar(1.0).mul_scalar(2.0)).max_dim(2);
    let has_positive = positive_pairs.sum_dim(2).greater_elem(0.0).float();
    let rows = count(has_positive.clone());
    let hard = relu(hardest.sub_scalar(params.negative_margin)).mul(has_positive).sum().mul_scalar(1.0 / rows);
    paper.add(hard.mul_scalar(weight).reshape([1]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;

    const FOCAL: FocalParams = FocalParams { alpha: 0.75, gamma: 2.0 };

    #[test]
    fn focal_loss_is_small_for_confident_right_answers_and_large_for_wrong_ones() {
        let device = Device::flex();
        let labels = vec![vec![5u8, DUSTBIN]];
        let target = one_hot(&labels, 1, 2, &device);
        let logits = |right: bool| {
            let mut v = vec![0f32; 65 * 2];
            let (a, b) = if right { (5, DUSTBIN as usize) } else { (7, 3) };
            v[a * 2] = 20.0;
            v[b * 2 + 1] = 20.0;
            Tensor::<4>::from_data(TensorData::new(v, [1, 65, 1, 2]), &device)
        };
        let right = focal_loss(logits(true), target.clone(), FOCAL, None).into_scalar::<f32>();
        let wrong = focal_loss(logits(false), target.clone(), FOCAL, None).into_scalar::<f32>();
        assert!(right < 1e-6, "{right}");
        assert!(wrong > 0.05, "{wrong}");
        // Uniform logits: p = 1/65 everywhere; the closed form of the paper's l_p.
        let uniform = Tensor::<4>::zeros([1, 65, 1, 2], &device);
        let p = 1.0f64 / 65.0;
        let pos = -0.75 * (1.0 - p).powi(2) * p.ln();
        let neg = -0.25 * p.powi(2) * (1.0 - p).ln();
        let expected = (pos + 64.0 * neg) / 65.0;
        let got = focal_loss(uniform.clone(), target.clone(), FOCAL, None).into_scalar::<f32>() as f64;
        assert!((got - expected).abs() < 1e-6, "{got} vs {expected}");
        let weights = Tensor::<4>::from_data(TensorData::new(vec![2f32], [1, 1, 1, 1]), &device);
        let doubled = focal_loss(uniform, target, FOCAL, Some(weights)).into_scalar::<f32>() as f64;
        assert!((doubled - 2.0 * expected).abs() < 1e-6);
    }

    #[test]
    fn hinge_loss_rewards_matching_descriptors_and_separated_others() {
        let device = Device::flex();
        let hinge = HingeParams { positive_margin: 1.0, negative_margin: 0.2, lambda: None, epsilon_px: 8.0 };
        // Two cells with orthogonal unit descriptors [1, D=2, 1, 2].
        let desc = |v: [f32; 4]| Tensor::<4>::from_data(TensorData::new(v.to_vec(), [1, 2, 1, 2]), &device);
        let eye = Tensor::<3>::from_data(TensorData::new(vec![1f32, 0.0, 0.0, 1.0], [1, 2, 2]), &device);
        let all = Tensor::<3>::ones([1, 2, 2], &device);
        let a = desc([1.0, 0.0, 0.0, 1.0]);
        let loss = |b| descriptor_loss(a.clone(), b, eye.clone(), all.clone(), hinge, None).into_scalar::<f32>();
        assert!(loss(a.clone()) < 1e-6, "same descriptors: positives at 1, negatives at 0");
        // Swapped: each positive pair has similarity 0 (loss 1), each negative 1 (loss 0.8).
        let swapped = loss(desc([0.0, 1.0, 1.0, 0.0]));
        assert!((swapped - 1.8).abs() < 1e-5, "{swapped}");
        let with_hard =
            |b| descriptor_loss(a.clone(), b, eye.clone(), all.clone(), hinge, Some(0.5)).into_scalar::<f32>();
        assert!(with_hard(a.clone()) < 1e-6, "the hardest negative is orthogonal: below the margin");
        // Swapped: each row's hardest negative has similarity 1, a hinge of 0.8.
        let swapped_hard = with_hard(desc([0.0, 1.0, 1.0, 0.0]));
        assert!((swapped_hard - (1.8 + 0.5 * 0.8)).abs() < 1e-5, "{swapped_hard}");
        let paper = HingeParams { lambda: Some(0.5), ..hinge };
        let weighted =
            descriptor_loss(a.clone(), desc([0.0, 1.0, 1.0, 0.0]), eye, all, paper, None).into_scalar::<f32>();
        assert!((weighted - (0.5 * 2.0 + 2.0 * 0.8) / 4.0).abs() < 1e-5, "{weighted}");
    }
}
