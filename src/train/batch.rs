//! From simulator samples to the tensors of one training step: the frames, the detector
//! targets (exact corners, or pseudo-labels by homographic adaptation), and the
//! descriptor correspondences between frames.

use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::encode::GrayFrame;
use crate::features::keypoints::heatmap;
use crate::geometry::Homography;
use crate::rng::Rng;
use crate::train::dataset::{DUSTBIN, FRAMES, LOW, PARTNER, Sample, cell_labels};

use super::net::EventPointNet;

/// Frame pairs of a sample whose descriptors are trained to agree: F_h–F_l and F_m–F_l
/// (the paper's spatio-temporal correspondences) and F_l–partner (across motion).
pub const DESCRIPTOR_PAIRS: [(usize, usize); 3] = [(0, LOW), (1, LOW), (LOW, PARTNER)];

/// A cell takes part in the descriptor loss when at least this many of its 64 pixels
/// saw events: a cell with no events has no appearance to describe.
pub const ACTIVE_CELL_PIXELS: usize = 2;

/// The tensors of one step.
#[derive(Clone, Debug)]
pub struct Batch {
    /// Frames [B·4, 1, H, W], sample-major in [`FRAMES`] order.
    pub images: Tensor<4>,
    /// Cell labels per image (as [`crate::train::dataset::Sample::labels`]).
    pub labels: Vec<Vec<u8>>,
    /// Per image: whether its labels train the detector (false for exact labels of a
    /// scene whose corners are unknown, e.g. a photograph).
    pub labelled: Vec<bool>,
    /// For each sample and each of [`DESCRIPTOR_PAIRS`]: the image indices (a, b).
    pub pair_a: Tensor<1, Int>,
    /// See [`Batch::pair_a`].
    pub pair_b: Tensor<1, Int>,
    /// Correspondences s [pairs, P, P].
    pub correspondence: Tensor<3>,
    /// Weight of each cell pair [pairs, P, P]: its frame pair's weight where both cells
    /// are active, 0 elsewhere.
    pub mask: Tensor<3>,
    /// Cells per image (Hc, Wc).
    pub cells: (usize, usize),
}

/// Builds a batch from `samples` with their (possibly replaced) `labels`; the cell pairs
/// of [`DESCRIPTOR_PAIRS`]`[k]` weigh `pair_weights[k]` in the descriptor loss. An image
/// is [`Batch::labelled`] when its sample's corners are known; set them all when the
/// labels come from elsewhere (homographic adaptation labels any scene).
pub fn build(
    samples: &[Sample],
    labels: Vec<Vec<u8>>,
    epsilon_px: f64,
    pair_weights: [f64; DESCRIPTOR_PAIRS.len()],
    device: &Device,
) -> Batch {
    let (w, h) = (samples[0].frames[0].width, samples[0].frames[0].height);
    let (wc, hc) = (w / 8, h / 8);
    let mut pixels = Vec::with_capacity(samples.len() * FRAMES * w * h);
    for s in samples {
        for f in &s.frames {
            pixels.extend_from_slice(&f.data);
        }
    }
    let images = Tensor::from_data(TensorData::new(pixels, [samples.len() * FRAMES, 1, h, w]), device);
    let p = hc * wc;
    let (mut a_idx, mut b_idx) = (Vec::new(), Vec::new());
    let mut corr = Vec::with_capacity(samples.len() * DESCRIPTOR_PAIRS.len() * p * p);
    let mut mask = Vec::with_capacity(corr.capacity());
    for (k, s) in samples.iter().enumerate() {
        let active: Vec<Vec<bool>> = s.frames.iter().map(active_cells).collect();
        for ((a, b), weight) in DESCRIPTOR_PAIRS.into_iter().zip(pair_weights) {
            a_idx.push((k * FRAMES + a) as i64);
            b_idx.push((k * FRAMES + b) as i64);
            let a_to_b = s.to_low[b].inverse().map(|inv| inv.compose(&s.to_low[a]));
            corr.extend(correspondences(a_to_b.as_ref(), hc, wc, epsilon_px));
            for i in 0..p {
                mask.extend((0..p).map(|j| if active[a][i] && active[b][j] { weight as f32 } else { 0.0 }));
            }
        }
    }
    let pairs = a_idx.len();
    Batch {
        images,
        labels,
        labelled: samples.iter().flat_map(|s| [s.corners_known; FRAMES]).collect(),
        pair_a: Tensor::from_data(TensorData::new(a_idx, [pairs]), device),
        pair_b: Tensor::from_data(TensorData::new(b_idx, [pairs]), device),
        correspondence: Tensor::from_data(TensorData::new(corr, [pairs, p, p]), device),
        mask: Tensor::from_data(TensorData::new(mask, [pairs, p, p]), device),
        cells: (hc, wc),
    }
}

/// Which cells of `frame` saw events (row-major over cells).
fn active_cells(frame: &GrayFrame) -> Vec<bool> {
    let (wc, hc) = (frame.width / 8, frame.height / 8);
    let mut count = vec![0usize; wc * hc];
    for y in 0..hc * 8 {
        for x in 0..wc * 8 {
            if frame.data[y * frame.width + x] > 0.0 {
                count[(y / 8) * wc + x / 8] += 1;
            }
        }
    }
    count.into_iter().map(|c| c >= ACTIVE_CELL_PIXELS).collect()
}

/// s [P·P] row-major: 1 where cell i's centre, mapped by `a_to_b`, lies within `epsilon_px`
/// of cell j's centre. Cell (r, c) covers pixels 8c..8c+7, so its centre is 8c + 3.5.
pub fn correspondences(a_to_b: Option<&Homography>, hc: usize, wc: usize, epsilon_px: f64) -> Vec<f32> {
    let p = hc * wc;
    let centre = |cell: usize| ((cell % wc) as f64 * 8.0 + 3.5, (cell / wc) as f64 * 8.0 + 3.5);
    let mut s = vec![0f32; p * p];
    let Some(h) = a_to_b else { return s };
    for i in 0..p {
        let (x, y) = centre(i);
        let Some((u, v)) = h.apply(x, y) else { continue };
        for j in 0..p {
            let (cx, cy) = centre(j);
            if (u - cx).hypot(v - cy) < epsilon_px {
                s[i * p + j] = 1.0;
            }
        }
    }
    s
}

/// Settings of homographic adaptation (SuperPoint's, Sec. 3.4.1 of the paper).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptationParams {
    /// Random homographies per frame (besides the identity).
    pub homographies: usize,
    /// Aggregated probability above which a pixel is a pseudo-label (the paper: 0.005).
    pub threshold: f32,
    /// Largest rotation, degrees.
    pub max_rotation_deg: f64,
    /// Largest relative scale change (0.2 = ×0.8 … ×1.2).
    pub max_scale: f64,
    /// Largest translation, as a fraction of the frame size.
    pub max_translation: f64,
    /// Largest perspective term, per pixel of the frame's larger side.
    pub max_perspective: f64,
}

impl Default for AdaptationParams {
    fn default() -> Self {
        Self {
            homographies: 8,
            threshold: 0.005,
            max_rotation_deg: 25.0,
            max_scale: 0.2,
            max_translation: 0.1,
            max_perspective: 0.2,
        }
    }
}

/// Pseudo-labels by homographic adaptation with the current detector: each sample's F_l
/// is warped by random homographies, the net's heatmaps are warped back and averaged,
/// and each cell's strongest pixel above the threshold becomes its label. F_h and F_m
/// share F_l's labels (the paper's scheme: one base time); the partner frame gets them
/// through its exact homography.
pub fn homographic_labels(
    net: &EventPointNet,
    samples: &[Sample],
    params: &AdaptationParams,
    rng: &mut Rng,
    device: &Device,
) -> Vec<Vec<u8>> {
    let mut out = Vec::with_capacity(samples.len() * FRAMES);
    for sample in samples {
        let low = &sample.frames[LOW];
        let (w, h) = (low.width, low.height);
        let warps: Vec<Homography> = std::iter::once(Homography::IDENTITY)
            .chain((0..params.homographies).map(|_| random_homography(w, h, params, rng)))
            .collect();
        let mut pixels = Vec::with_capacity(warps.len() * w * h);
        for warp in &warps {
            pixels.extend(warp_frame(low, warp).data);
        }
        let images = Tensor::<4>::from_data(TensorData::new(pixels, [warps.len(), 1, h, w]), device);
        let semi = net.forward(images).semi;
        let [_, _, hc, wc] = semi.dims();
        let semi = semi.into_data().try_to_vec::<f32>().expect("float output");
        let mut sum = vec![0f32; w * h];
        let mut seen = vec![0f32; w * h];
        for (k, warp) in warps.iter().enumerate() {
            let view = ndarray::ArrayView3::from_shape((65, hc, wc), &semi[k * 65 * hc * wc..(k + 1) * 65 * hc * wc])
                .expect("semi shape");
            let heat = heatmap(view);
            // Pixel p of F_l sits at warp(p) in the warped frame.
            for y in 0..h {
                for x in 0..w {
                    let Some((u, v)) = warp.apply(x as f64, y as f64) else { continue };
                    let (u, v) = (u.round(), v.round());
                    if u >= 0.0 && v >= 0.0 && (u as usize) < w && (v as usize) < h {
                        sum[y * w + x] += heat[[v as usize, u as usize]];
                        seen[y * w + x] += 1.0;
                    }
                }
            }
        }
        let mean: Vec<f32> = sum.iter().zip(&seen).map(|(s, n)| if *n > 0.0 { s / n } else { 0.0 }).collect();
        let points = cell_maxima(&mean, w, h, params.threshold);
        let labels = cell_labels(&points, low.size(), rng);
        let partner = sample.to_low[PARTNER].inverse().map(|low_to_partner| {
            let moved: Vec<_> = points
                .iter()
                .filter_map(|&(id, x, y)| {
                    low_to_partner.apply(x as f64, y as f64).map(|(u, v)| (id, u as f32, v as f32))
                })
                .collect();
            cell_labels(&moved, low.size(), rng)
        });
        let partner = partner.unwrap_or_else(|| vec![DUSTBIN; labels.len()]);
        out.extend([labels.clone(), labels.clone(), labels, partner]);
    }
    out
}

/// Each cell's strongest pixel of `heat` when above `threshold`, as (cell, x, y).
fn cell_maxima(heat: &[f32], w: usize, h: usize, threshold: f32) -> Vec<(usize, f32, f32)> {
    let (wc, hc) = (w / 8, h / 8);
    let mut best = vec![(threshold, usize::MAX); wc * hc];
    for y in 0..hc * 8 {
        for x in 0..wc * 8 {
            let v = heat[y * w + x];
            let cell = (y / 8) * wc + x / 8;
            if v > best[cell].0 {
                best[cell] = (v, y * w + x);
            }
        }
    }
    best.iter()
        .enumerate()
        .filter(|(_, (_, at))| *at != usize::MAX)
        .map(|(cell, &(_, at))| (cell, (at % w) as f32, (at / w) as f32))
        .collect()
}

/// A random homography about the frame centre: rotation, scale, translation, perspective.
fn random_homography(w: usize, h: usize, p: &AdaptationParams, rng: &mut Rng) -> Homography {
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    let mut sym = |a: f64| rng.range(-a, a);
    let angle = sym(p.max_rotation_deg).to_radians();
    let scale = 1.0 + sym(p.max_scale);
    let (tx, ty) = (sym(p.max_translation) * w as f64, sym(p.max_translation) * h as f64);
    let side = w.max(h) as f64;
    let (px, py) = (sym(p.max_perspective) / side, sym(p.max_perspective) / side);
    Homography::translation(cx + tx, cy + ty)
        .compose(&Homography::perspective(px, py))
        .compose(&Homography::rotation_scale(angle, scale))
        .compose(&Homography::translation(-cx, -cy))
}

/// `frame` seen through `warp` (output pixel q shows input pixel warp⁻¹(q)), nearest
/// neighbour: Tencode values are event markers, not intensities to blend.
pub fn warp_frame(frame: &GrayFrame, warp: &Homography) -> GrayFrame {
    let mut out = GrayFrame::zeros(frame.size());
    let Some(inv) = warp.inverse() else { return out };
    for y in 0..frame.height {
        for x in 0..frame.width {
            let Some((u, v)) = inv.apply(x as f64, y as f64) else { continue };
            let (u, v) = (u.round(), v.round());
            if u >= 0.0 && v >= 0.0 && (u as usize) < frame.width && (v as usize) < frame.height {
                out.data[y * frame.width + x] = frame.at(u as usize, v as usize);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_correspondences_are_each_cell_and_its_near_neighbours() {
        let s = correspondences(Some(&Homography::IDENTITY), 3, 4, 8.0);
        let p = 12;
        for i in 0..p {
            assert_eq!(s[i * p + i], 1.0, "a cell corresponds to itself");
            // Neighbours are exactly 8 px away: not within ε = 8.
            assert_eq!(s[i * p..(i + 1) * p].iter().sum::<f32>(), 1.0);
        }
        let shifted = correspondences(Some(&Homography::translation(4.0, 0.0)), 3, 4, 8.0);
        assert_eq!(shifted[1], 1.0, "cell 0 moved by 4 px is 4 px from cell 1");
        assert!(correspondences(None, 3, 4, 8.0).iter().all(|&v| v == 0.0));
    }

    #[test]
    fn pair_weights_scale_the_cell_pairs_of_their_frame_pair_only() {
        let config =
            crate::train::dataset::SampleConfig { crop: crate::events::SensorSize::new(48, 32), ..Default::default() };
        let samples = vec![config.sample(5).unwrap()];
        let labels: Vec<Vec<u8>> = samples[0].labels.to_vec();
        let device = Device::flex();
        let slabs = |weights| -> Vec<Vec<f32>> {
            let batch = build(&samples, labels.clone(), 8.0, weights, &device);
            let mask = batch.mask.into_data().try_to_vec::<f32>().unwrap();
            mask.chunks(mask.len() / DESCRIPTOR_PAIRS.len()).map(<[f32]>::to_vec).collect()
        };
        let paper = slabs([1.0; 3]);
        assert!(paper.iter().all(|slab| slab.iter().all(|&v| v == 0.0 || v == 1.0)));
        assert!(paper.iter().all(|slab| slab.contains(&1.0)), "every frame pair has active cells");
        let stressed = slabs([0.0, 0.5, 2.0]);
        for (k, w) in [0.0f32, 0.5, 2.0].into_iter().enumerate() {
            assert!(stressed[k].iter().zip(&paper[k]).all(|(&s, &p)| s == w * p), "pair {k}");
        }
    }

    #[test]
    fn warping_moves_pixels_and_cell_maxima_find_them() {
        let mut frame = GrayFrame::zeros(crate::events::SensorSize::new(32, 16));
        frame.data[5 * 32 + 9] = 1.0;
        let moved = warp_frame(&frame, &Homography::translation(10.0, 2.0));
        assert_eq!(moved.at(19, 7), 1.0);
        assert_eq!(moved.data.iter().filter(|&&v| v > 0.0).count(), 1);
        assert_eq!(cell_maxima(&moved.data, 32, 16, 0.5), vec![(2, 19.0, 7.0)]);
    }
}
