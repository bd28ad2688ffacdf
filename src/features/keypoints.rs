//! Post-processing of the detector and descriptor heads.
//!
//! Detector: softmax over the 65 channels of each cell, the dustbin dropped,
//! depth-to-space to a full-resolution heatmap, threshold (the paper uses τ = 0.015 at
//! test time), non-maximum suppression, border removal, top-k.
//!
//! Descriptors: the coarse map is sampled at each keypoint and L2-normalized. Cell
//! `(i, j)` of the H/8 grid covers pixels `8j..8j+7` (and rows `8i..8i+7`), so its
//! centre is pixel `8j + 3.5`: pixel `x` lies at grid coordinate `(x − 3.5) / 8`. With
//! integer pixel centres (see [`crate::events`]) this is the one convention used
//! everywhere.

use ndarray::{Array2, ArrayView3};
use serde::Serialize;

/// A detected interest point.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Keypoint {
    /// Column, pixels.
    pub x: f32,
    /// Row, pixels.
    pub y: f32,
    /// Detector probability.
    pub score: f32,
}

/// Detector post-processing settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectorParams {
    /// Smallest probability kept (τ).
    pub threshold: f32,
    /// Non-maximum suppression radius, pixels (a square window of side 2r + 1).
    pub nms_radius: usize,
    /// Keypoints closer than this to the frame's edge are dropped, pixels.
    pub border: usize,
    /// Keep at most this many, the highest-scoring.
    pub top_k: Option<usize>,
}

impl Default for DetectorParams {
    fn default() -> Self {
        Self { threshold: 0.015, nms_radius: 4, border: 4, top_k: None }
    }
}

/// How descriptors are sampled between grid cells.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Interpolation {
    /// Bi-cubic (Keys, a = −0.5), as the paper describes.
    #[default]
    Bicubic,
    /// Bilinear.
    Bilinear,
}

/// The full-resolution keypoint probability map, [H, W], from `semi` [65, H/8, W/8].
pub fn heatmap(semi: ArrayView3<f32>) -> Array2<f32> {
    let (c, hc, wc) = semi.dim();
    assert_eq!(c, 65, "semi must have 65 channels");
    let mut heat = Array2::<f32>::zeros((hc * 8, wc * 8));
    let mut probs = [0f32; 65];
    for i in 0..hc {
        for j in 0..wc {
            let max = (0..65).map(|k| semi[[k, i, j]]).fold(f32::NEG_INFINITY, f32::max);
            let mut sum = 0.0;
            for (k, p) in probs.iter_mut().enumerate() {
                *p = (semi[[k, i, j]] - max).exp();
                sum += *p;
            }
            for k in 0..64 {
                heat[[i * 8 + k / 8, j * 8 + k % 8]] = probs[k] / sum;
            }
        }
    }
    heat
}

/// Keypoints from `semi` [65, H/8, W/8], strongest first.
pub fn detect(semi: ArrayView3<f32>, params: &DetectorParams) -> Vec<Keypoint> {
    let (c, hc, wc) = semi.dim();
    assert_eq!(c, 65, "semi must have 65 channels");
    let (h, w) = (hc * 8, wc * 8);
    let mut candidates: Vec<(f32, usize, usize)> = Vec::new();
    let mut logits = [0f32; 65];
    for i in 0..hc {
        for j in 0..wc {
            for (k, l) in logits.iter_mut().enumerate() {
                *l = semi[[k, i, j]];
            }
            // A cell's best pixel has probability at most 1 / (1 + e^(dustbin − best)):
            // cells that cannot reach the threshold skip the softmax (an exact bound).
            let best = logits[..64].iter().copied().fold(f32::NEG_INFINITY, f32::max);
            if 1.0 / (1.0 + (logits[64] - best).exp()) < params.threshold {
                continue;
            }
            let max = best.max(logits[64]);
            let sum: f32 = logits.iter().map(|l| (l - max).exp()).sum();
            for k in 0..64 {
                let p = (logits[k] - max).exp() / sum;
                if p >= params.threshold && p.is_finite() {
                    candidates.push((p, i * 8 + k / 8, j * 8 + k % 8));
                }
            }
        }
    }
    // Strongest first; ties in raster order, so results never depend on sort internals.
    candidates.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let r = params.nms_radius;
    let mut suppressed = vec![false; h * w];
    let mut out = Vec::new();
    for (p, y, x) in candidates {
        if suppressed[y * w + x] {
            continue;
        }
        for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
            suppressed[yy * w + x.saturating_sub(r)..yy * w + (x + r + 1).min(w)].fill(true);
        }
        let b = params.border;
        if x < b || y < b || x + b >= w || y + b >= h {
            continue;
        }
        out.push(Keypoint { x: x as f32, y: y as f32, score: p });
        if params.top_k.is_some_and(|k| out.len() >= k) {
            break;
        }
    }
    out
}

/// Keys' cubic convolution weights (a = −0.5) for offset `t` in [0, 1).
fn cubic_weights(t: f32) -> [f32; 4] {
    let a = -0.5f32;
    let w = |d: f32| {
        let d = d.abs();
        if d <= 1.0 {
            (a + 2.0) * d * d * d - (a + 3.0) * d * d + 1.0
        } else if d < 2.0 {
            a * d * d * d - 5.0 * a * d * d + 8.0 * a * d - 4.0 * a
        } else {
            0.0
        }
    };
    [w(1.0 + t), w(t), w(1.0 - t), w(2.0 - t)]
}

/// Descriptors at `keypoints` from `desc` [D, H/8, W/8]: one L2-normalized row each.
pub fn sample_descriptors(desc: ArrayView3<f32>, keypoints: &[Keypoint], interpolation: Interpolation) -> Array2<f32> {
    let (d, hc, wc) = desc.dim();
    let mut out = Array2::<f32>::zeros((keypoints.len(), d));
    if hc == 0 || wc == 0 || keypoints.is_empty() {
        return out;
    }
    // Channel-last copy: each grid cell's descriptor becomes one contiguous run, so a
    // tap is a contiguous multiply-add instead of D strided reads.
    let cells = desc.permuted_axes([1, 2, 0]).as_standard_layout().into_owned();
    let cells = cells.as_slice().expect("standard layout");
    let clamp = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
    let mut taps: Vec<(usize, f32)> = Vec::with_capacity(16);
    for (mut row, kp) in out.rows_mut().into_iter().zip(keypoints) {
        let gx = (kp.x - 3.5) / 8.0;
        let gy = (kp.y - 3.5) / 8.0;
        let (x0, y0) = (gx.floor(), gy.floor());
        let (tx, ty) = (gx - x0, gy - y0);
        let (x0, y0) = (x0 as isize, y0 as isize);
        taps.clear();
        match interpolation {
            Interpolation::Bilinear => {
                for (dx, dy, w) in
                    [(0, 0, (1.0 - tx) * (1.0 - ty)), (1, 0, tx * (1.0 - ty)), (0, 1, (1.0 - tx) * ty), (1, 1, tx * ty)]
                {
                    taps.push((clamp(y0 + dy, hc) * wc + clamp(x0 + dx, wc), w));
                }
            }
            Interpolation::Bicubic => {
                let (wx, wy) = (cubic_weights(tx), cubic_weights(ty));
                for (j, wyj) in wy.iter().enumerate() {
                    for (i, wxi) in wx.iter().enumerate() {
                        taps.push((clamp(y0 - 1 + j as isize, hc) * wc + clamp(x0 - 1 + i as isize, wc), wxi * wyj));
                    }
                }
            }
        }
        let row = row.as_slice_mut().expect("rows of a standard array are contiguous");
        for &(cell, w) in &taps {
            let src = &cells[cell * d..(cell + 1) * d];
            row.iter_mut().zip(src).for_each(|(o, s)| *o += w * s);
        }
        let norm = row.iter().map(|v| v * v).sum::<f32>().sqrt();
        if norm > 1e-12 {
            row.iter_mut().for_each(|v| *v /= norm);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    /// A `semi` whose cells all say "nothing" except chosen pixels.
    fn semi_with(hc: usize, wc: usize, peaks: &[(usize, usize, f32)]) -> Array3<f32> {
        let mut s = Array3::<f32>::zeros((65, hc, wc));
        for i in 0..hc {
            for j in 0..wc {
                s[[64, i, j]] = 10.0;
            }
        }
        for &(y, x, logit) in peaks {
            s[[(y % 8) * 8 + x % 8, y / 8, x / 8]] = logit;
        }
        s
    }

    #[test]
    fn softmax_depth_to_space_places_peaks_where_they_are() {
        let semi = semi_with(3, 4, &[(13, 21, 12.0)]);
        let heat = heatmap(semi.view());
        assert_eq!(heat.dim(), (24, 32));
        let (best, _) = heat.indexed_iter().max_by(|a, b| a.1.total_cmp(b.1)).unwrap();
        assert_eq!(best, (13, 21));
        let kps = detect(semi.view(), &DetectorParams::default());
        assert_eq!(kps.len(), 1);
        assert_eq!((kps[0].x, kps[0].y), (21.0, 13.0));
        assert!((kps[0].score - 0.88).abs() < 0.01);
    }

    #[test]
    fn nms_border_and_top_k() {
        // Two peaks 3 px apart (one suppressed), one far, one in the border.
        let semi = semi_with(4, 4, &[(10, 10, 12.0), (10, 13, 11.0), (20, 22, 11.5), (1, 17, 12.0)]);
        let kps = detect(semi.view(), &DetectorParams::default());
        let mut xy: Vec<(f32, f32)> = kps.iter().map(|k| (k.x, k.y)).collect();
        assert!(kps.windows(2).all(|w| w[0].score >= w[1].score), "strongest first");
        xy.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert_eq!(xy, vec![(10.0, 10.0), (22.0, 20.0)]);
        let one = detect(semi.view(), &DetectorParams { top_k: Some(1), ..Default::default() });
        assert_eq!(one.len(), 1);
    }

    #[test]
    fn descriptors_are_unit_length_and_exact_at_cell_centres() {
        let mut desc = Array3::<f32>::zeros((3, 2, 2));
        desc[[0, 0, 0]] = 2.0;
        desc[[1, 0, 1]] = 5.0;
        desc[[2, 1, 1]] = 1.0;
        let at_centre = [Keypoint { x: 3.5, y: 3.5, score: 1.0 }, Keypoint { x: 11.5, y: 3.5, score: 1.0 }];
        for interp in [Interpolation::Bicubic, Interpolation::Bilinear] {
            let d = sample_descriptors(desc.view(), &at_centre, interp);
            assert!((d[[0, 0]] - 1.0).abs() < 1e-6 && d[[0, 1]].abs() < 1e-6, "{interp:?}: {d}");
            assert!((d[[1, 1]] - 1.0).abs() < 1e-6, "{interp:?}: {d}");
        }
        let between = [Keypoint { x: 7.5, y: 3.5, score: 1.0 }];
        let d = sample_descriptors(desc.view(), &between, Interpolation::Bilinear);
        let norm: f32 = d.row(0).iter().map(|v| v * v).sum();
        assert!((norm - 1.0).abs() < 1e-5 && d[[0, 0]] > 0.0 && d[[0, 1]] > 0.0);
    }
}
