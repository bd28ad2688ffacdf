//! Post-processing of the detector head: softmax over the 65 channels of each cell, the
//! dustbin dropped, depth-to-space to a full-resolution heatmap, threshold (the paper
//! uses τ = 0.015 at test time), non-maximum suppression, border removal, top-k. The
//! descriptor head is sampled at the keypoints by [`super::descriptors`].
//!
//! Coordinates: cell
//! `(i, j)` of the H/8 grid covers pixels `8j..8j+7` (and rows `8i..8i+7`), so its
//! centre is pixel `8j + 3.5`: pixel `x` lies at grid coordinate `(x − 3.5) / 8`. With
//! integer pixel centres (see [`crate::events`]) this is the one convention used
//! everywhere.

use ndarray::{Array2, ArrayView3};
use serde::Serialize;

#[cfg(target_arch = "x86_64")]
use crate::runtime::simd::Level;
use crate::runtime::simd::multiversion;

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
    /// Keypoints closer than this to the frame's edge are dropped, pixels. Nearer the
    /// edge the network sees its zero padding and mismatches more (`eval dsec` drops a
    /// whole descriptor cell, 8 px: 3–7 % fewer wrong stereo matches); the tracker keeps
    /// 4, since its homographies need the periphery under zoom (8 px cost 5 points of
    /// zoom success in `eval track`).
    pub border: usize,
    /// Keep at most this many, the highest-scoring.
    pub top_k: Option<usize>,
}

/// Keypoints this near the edge are left out of stereo matching, pixels: one descriptor
/// cell. There the network sees its zero padding and the refinement's patches leave the
/// frame, and such keypoints mismatch: on `eval dsec`'s fixture the detector's 4 px kept
/// 3–7 % more wrong matches. (A tracker keeps them: its homography needs the periphery.)
pub const STEREO_BORDER_PX: usize = 8;

impl Default for DetectorParams {
    fn default() -> Self {
        Self { threshold: 0.015, nms_radius: 4, border: 4, top_k: None }
    }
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

/// `e^x` for `x ≤ 0` (larger `x` is not asked for here), to 2e-7 relative, in plain
/// arithmetic the compiler vectorizes: a softmax over a whole row of cells costs as much
/// as a few hundred library `exp` calls. Inputs below −87 give `e^−87`, NaN gives
/// `e^−87` too (a NaN logit never becomes a keypoint).
#[inline(always)]
fn exp_nonpositive(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5 · 2^23: adding and subtracting it rounds to the nearest integer.
    const ROUND: f32 = 12_582_912.0;
    let x = x.max(-87.0);
    let shifted = x * std::f32::consts::LOG2_E + ROUND;
    let n = shifted - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let poly = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    // `shifted`'s low bits hold n (its bits are those of ROUND plus n), so 2^n is built
    // in integer lanes, without a float-to-int conversion the compiler cannot vectorize.
    poly * f32::from_bits(shifted.to_bits().wrapping_sub(ROUND.to_bits() - 127) << 23)
}

/// Per cell of one row of cells (`planes[k]` is channel `k` of the row): the best of
/// the 64 position logits, the maximum with the dustbin, and the softmax denominator
/// relative to that maximum. Vectorized across the row.
#[inline(always)]
fn cell_row_softmax(planes: &[&[f32]; 65], best: &mut [f32], max: &mut [f32], sum: &mut [f32]) {
    best.fill(f32::NEG_INFINITY);
    for plane in &planes[..64] {
        best.iter_mut().zip(*plane).for_each(|(b, &l)| *b = b.max(l));
    }
    max.iter_mut().zip(best.iter()).zip(planes[64]).for_each(|((m, &b), &d)| *m = b.max(d));
    sum.fill(0.0);
    for plane in planes {
        sum.iter_mut().zip(max.iter()).zip(*plane).for_each(|((s, &m), &l)| *s += exp_nonpositive(l - m));
    }
}

multiversion! {
    /// Keypoints from `semi` [65, H/8, W/8], strongest first.
    pub fn detect(semi: ArrayView3<f32>, params: &DetectorParams) -> Vec<Keypoint> = detect_impl;
}

#[inline(always)]
fn detect_impl(semi: ArrayView3<f32>, params: &DetectorParams) -> Vec<Keypoint> {
    let (c, hc, wc) = semi.dim();
    assert_eq!(c, 65, "semi must have 65 channels");
    let (h, w) = (hc * 8, wc * 8);
    let semi = semi.as_standard_layout();
    let semi = semi.as_slice().expect("standard layout");
    let cells = hc * wc;
    // A cell's best pixel has probability at most 1 / (1 + e^(dustbin − best)), below the
    // threshold exactly when dustbin − best > ln(1/τ − 1): such cells are skipped.
    let skip_above = (1.0 / params.threshold - 1.0).ln();
    // Candidates as sort keys: −log p (strongest first), then the raster index (ties in
    // raster order, so results never depend on sort internals).
    let mut candidates: Vec<u64> = Vec::new();
    // Per cell: best position logit, maximum with the dustbin, softmax denominator.
    let (mut best, mut max, mut sum) = (vec![0f32; cells], vec![0f32; cells], vec![0f32; cells]);
    let plane_row = |k: usize, i: usize| &semi[k * cells + i * wc..k * cells + (i + 1) * wc];
    for i in 0..hc {
        let planes: [&[f32]; 65] = std::array::from_fn(|k| plane_row(k, i));
        let row = i * wc..(i + 1) * wc;
        cell_row_softmax(&planes, &mut best[row.clone()], &mut max[row.clone()], &mut sum[row]);
    }
    // Scores in the log domain, log p = logit − (max + ln sum): ordering and the
    // threshold need no exp, and only the keypoints kept get one.
    let ln_threshold = params.threshold.ln();
    let mut offset = vec![0f32; wc];
    let mut keys = vec![0u64; wc + 16];
    for i in 0..hc {
        let row = i * wc..(i + 1) * wc;
        let dustbin = plane_row(64, i);
        for (j, o) in offset.iter_mut().enumerate() {
            let c = row.start + j;
            *o = if dustbin[j] - best[c] > skip_above { f32::INFINITY } else { max[c] + sum[c].ln() };
        }
        for k in 0..64 {
            let first_index = (i * 8 + k / 8) * w + k % 8;
            compact_candidates(plane_row(k, i), &offset, ln_threshold, first_index, &mut keys, &mut candidates);
        }
    }
    let r = params.nms_radius;
    let mut suppressed = vec![false; h * w];
    let mut out = Vec::new();
    // Greedy NMS in key order; true once `top_k` keypoints are kept.
    let mut visit = |key: u64| -> bool {
        let index = (key & 0xffff_ffff) as usize;
        let (y, x) = (index / w, index % w);
        if suppressed[index] {
            return false;
        }
        for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
            suppressed[yy * w + x.saturating_sub(r)..yy * w + (x + r + 1).min(w)].fill(true);
        }
        let b = params.border;
        if x < b || y < b || x + b >= w || y + b >= h {
            return false;
        }
        let score = exp_nonpositive(-f32::from_bits((key >> 32) as u32));
        out.push(Keypoint { x: x as f32, y: y as f32, score });
        params.top_k.is_some_and(|k| out.len() >= k)
    };
    // With a `top_k`, the strongest 8·k candidates usually suffice: they are selected
    // (linear time) and sorted, and more (twice as many each round) only while NMS
    // needs them. Every key of a round precedes every key left, so the order visited is
    // that of a full sort.
    let mut rest = &mut candidates[..];
    let mut round = params.top_k.map_or(usize::MAX, |k| 8 * k.max(1));
    while !rest.is_empty() {
        let take = round.min(rest.len());
        if take < rest.len() {
            rest.select_nth_unstable(take);
        }
        let (head, tail) = rest.split_at_mut(take);
        head.sort_unstable();
        if head.iter().any(|&key| visit(key)) {
            break;
        }
        rest = tail;
        round = round.saturating_mul(2);
    }
    out
}

/// Appends to `candidates` the sort keys of the positions of one plane row (position j
/// at pixel index `first_index + 8j`) whose log-probability `logits[j] − offset[j]` is
/// at least `ln_threshold`: `(−log p bits) << 32 | pixel index`, in position order.
/// `keys` is scratch of at least `logits.len() + 16` entries.
#[inline(always)]
fn compact_candidates(
    logits: &[f32],
    offset: &[f32],
    ln_threshold: f32,
    first_index: usize,
    keys: &mut [u64],
    candidates: &mut Vec<u64>,
) {
    assert!(offset.len() >= logits.len() && keys.len() >= logits.len() + 16);
    assert!(first_index + 8 * logits.len() <= u32::MAX as usize);
    #[cfg(target_arch = "x86_64")]
    let n = match crate::runtime::simd::level() {
        // SAFETY: the level in force is one the CPU has.
        Level::Avx512 => unsafe { compact_candidates_avx512(logits, offset, ln_threshold, first_index as u32, keys) },
        // SAFETY: as above.
        Level::Avx2 => unsafe { compact_candidates_avx2(logits, offset, ln_threshold, first_index as u32, keys) },
        Level::Scalar => compact_candidates_portable(logits, offset, ln_threshold, first_index, keys),
    };
    #[cfg(not(target_arch = "x86_64"))]
    let n = compact_candidates_portable(logits, offset, ln_threshold, first_index, keys);
    candidates.extend_from_slice(&keys[..n]);
}

/// [`compact_candidates`] in plain code, into `keys`; returns how many. Branch-free:
/// every position writes its key at the next free slot, and only candidates advance it
/// (a quarter pass on a flat heatmap, too irregularly for a predicted branch).
#[inline(always)]
fn compact_candidates_portable(
    logits: &[f32],
    offset: &[f32],
    ln_threshold: f32,
    first_index: usize,
    keys: &mut [u64],
) -> usize {
    let mut n = 0;
    for (j, (&l, &o)) in logits.iter().zip(offset).enumerate() {
        let log_p = l - o;
        // −log p ≥ +0 (never −0: 0 − x), whose bits grow with it.
        keys[n] = (((0.0 - log_p).to_bits() as u64) << 32) | (first_index + 8 * j) as u64;
        n += (log_p >= ln_threshold) as usize;
    }
    n
}

/// [`compact_candidates`] 16 positions at a time: the passing lanes' keys, built as
/// (index, bits) pairs, are compressed into `keys`; returns how many.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn compact_candidates_avx512(
    logits: &[f32],
    offset: &[f32],
    ln_threshold: f32,
    first_index: u32,
    keys: &mut [u64],
) -> usize {
    use crate::runtime::simd::lanes32::{INTERLEAVE_HIGH, INTERLEAVE_LOW};
    use std::arch::x86_64::*;
    const EIGHTS: [u32; 16] = [0, 8, 16, 24, 32, 40, 48, 56, 64, 72, 80, 88, 96, 104, 112, 120];
    // SAFETY: each table holds 16 u32.
    let (pairs_low, pairs_high, eights) = unsafe {
        (
            _mm512_loadu_si512(INTERLEAVE_LOW.as_ptr().cast()),
            _mm512_loadu_si512(INTERLEAVE_HIGH.as_ptr().cast()),
            _mm512_loadu_si512(EIGHTS.as_ptr().cast()),
        )
    };
    let threshold = _mm512_set1_ps(ln_threshold);
    let mut index = _mm512_add_epi32(_mm512_set1_epi32(first_index as i32), eights);
    let mut n = 0;
    for start in (0..logits.len()).step_by(16) {
        let lanes = (logits.len() - start).min(16);
        let in_row: __mmask16 = if lanes == 16 { !0 } else { (1u16 << lanes) - 1 };
        // SAFETY: the masked loads read only lanes below `lanes`, inside both slices
        // (offset is at least as long as logits, asserted by the caller); the stores
        // write keys[n..n + 8] twice with n + 16 ≤ start + 16 ≤ keys.len().
        unsafe {
            let l = _mm512_maskz_loadu_ps(in_row, logits.as_ptr().add(start));
            let o = _mm512_maskz_loadu_ps(in_row, offset.as_ptr().add(start));
            let log_p = _mm512_sub_ps(l, o);
            let pass = _mm512_mask_cmp_ps_mask::<_CMP_GE_OQ>(in_row, log_p, threshold);
            let bits = _mm512_castps_si512(_mm512_sub_ps(_mm512_setzero_ps(), log_p));
            let low = _mm512_permutex2var_epi32(index, pairs_low, bits);
            let high = _mm512_permutex2var_epi32(index, pairs_high, bits);
            let (pass_low, pass_high) = (pass as u8, (pass >> 8) as u8);
            _mm512_storeu_si512(keys.as_mut_ptr().add(n).cast(), _mm512_maskz_compress_epi64(pass_low, low));
            n += pass_low.count_ones() as usize;
            _mm512_storeu_si512(keys.as_mut_ptr().add(n).cast(), _mm512_maskz_compress_epi64(pass_high, high));
            n += pass_high.count_ones() as usize;
        }
        index = _mm512_add_epi32(index, _mm512_set1_epi32(128));
    }
    n
}

/// [`compact_candidates`] 8 positions at a time: the keys of 4 positions fill a
/// register, and the passing ones are moved to its front by a permute chosen by their
/// 4-bit mask; returns how many.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
fn compact_candidates_avx2(
    logits: &[f32],
    offset: &[f32],
    ln_threshold: f32,
    first_index: u32,
    keys: &mut [u64],
) -> usize {
    use std::arch::x86_64::*;
    /// Per 4-bit mask, the 32-bit lane pairs of the passing 64-bit lanes, in order.
    const COMPRESS: [[i32; 8]; 16] = {
        let mut table = [[0i32; 8]; 16];
        let mut mask = 0;
        while mask < 16 {
            let (mut lane, mut at) = (0i32, 0usize);
            while lane < 4 {
                if mask >> lane & 1 == 1 {
                    table[mask][2 * at] = 2 * lane;
                    table[mask][2 * at + 1] = 2 * lane + 1;
                    at += 1;
                }
                lane += 1;
            }
            mask += 1;
        }
        table
    };
    let threshold = _mm256_set1_ps(ln_threshold);
    let eights = _mm256_setr_epi32(0, 8, 16, 24, 32, 40, 48, 56);
    let mut index = _mm256_add_epi32(_mm256_set1_epi32(first_index as i32), eights);
    let full = logits.len() / 8 * 8;
    let mut n = 0;
    for start in (0..full).step_by(8) {
        // SAFETY: 8 values from `start` lie inside both slices (offset is at least as
        // long as logits, asserted by the caller); each store writes keys[n..n + 4]
        // with n + 8 ≤ start + 8 ≤ keys.len().
        unsafe {
            let l = _mm256_loadu_ps(logits.as_ptr().add(start));
            let o = _mm256_loadu_ps(offset.as_ptr().add(start));
            let log_p = _mm256_sub_ps(l, o);
            let pass = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_GE_OQ>(log_p, threshold)) as usize;
            if pass != 0 {
                let bits = _mm256_castps_si256(_mm256_sub_ps(_mm256_setzero_ps(), log_p));
                // (index, bits) pairs: 64-bit keys with the bits above the index.
                let low = _mm256_unpacklo_epi32(index, bits);
                let high = _mm256_unpackhi_epi32(index, bits);
                // unpack works within 128-bit halves: positions 0 1 4 5 and 2 3 6 7.
                let first = _mm256_permute2x128_si256::<0x20>(low, high);
                let second = _mm256_permute2x128_si256::<0x31>(low, high);
                for (keys4, mask) in [(first, pass & 15), (second, pass >> 4)] {
                    let order = _mm256_loadu_si256(COMPRESS[mask].as_ptr().cast());
                    _mm256_storeu_si256(keys.as_mut_ptr().add(n).cast(), _mm256_permutevar8x32_epi32(keys4, order));
                    n += mask.count_ones() as usize;
                }
            }
        }
        index = _mm256_add_epi32(index, _mm256_set1_epi32(64));
    }
    n + compact_candidates_portable(
        &logits[full..],
        &offset[full..],
        ln_threshold,
        first_index as usize + 8 * full,
        &mut keys[n..],
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::simd::Level;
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

    /// Detection (softmax, candidate compaction, NMS) gives the scalar level's
    /// keypoints at every level this CPU runs.
    #[test]
    fn detection_is_the_same_at_every_simd_level() {
        let mut rng = crate::rng::Rng::new(4);
        let semi =
            Array3::from_shape_fn((65, 30, 41), |(k, _, _)| if k == 64 { 3.0 } else { rng.normal() as f32 * 2.0 });
        for params in [DetectorParams { threshold: 0.002, ..Default::default() }, DetectorParams::default()] {
            let run = |level| crate::runtime::simd::with_level(level, || detect(semi.view(), &params)).unwrap();
            let reference = run(Level::Scalar);
            assert!(reference.len() > 50, "{} keypoints", reference.len());
            for level in Level::all_supported() {
                assert_eq!(run(level), reference, "{level}");
            }
        }
    }

    #[test]
    fn top_k_gives_the_strongest_of_the_full_list() {
        // Many candidates (a low threshold over random logits): the selected head is not
        // always enough after NMS, so both paths run.
        // Also at 640×480, where the rounds of selection matter most.
        let mut rng = crate::rng::Rng::new(8);
        for (hc, wc, ks) in [(12, 16, vec![1, 10, 60]), (60, 80, vec![1000, 2500])] {
            let semi = Array3::from_shape_fn((65, hc, wc), |(k, _, _)| if k == 64 { 2.0 } else { rng.normal() as f32 });
            let params = DetectorParams { threshold: 0.001, ..Default::default() };
            let all = detect(semi.view(), &params);
            assert!(all.len() > 3 * ks[0], "{} keypoints", all.len());
            for k in ks.into_iter().chain([all.len(), all.len() + 5]) {
                let top = detect(semi.view(), &DetectorParams { top_k: Some(k), ..params });
                assert_eq!(top, all[..k.min(all.len())], "top {k} of {hc}x{wc} cells");
            }
        }
    }

    /// Every vector candidate compaction this CPU runs gives the portable one's keys,
    /// for every row length (tails), with values on the threshold, NaN and infinities.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn vector_compaction_matches_the_portable_one() {
        let mut rng = crate::rng::Rng::new(3);
        let special = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -3.0, 0.0];
        let mut checked = Vec::new();
        for len in [1, 7, 8, 9, 15, 16, 17, 80, 81, 160] {
            let logits: Vec<f32> = (0..len)
                .map(|_| if rng.below(10) == 0 { special[rng.below(5) as usize] } else { rng.range(-8.0, 0.5) as f32 })
                .collect();
            let offset: Vec<f32> = (0..len).map(|_| rng.range(-1.0, 1.0) as f32).collect();
            let mut portable = vec![0u64; len + 16];
            let n = compact_candidates_portable(&logits, &offset, -3.0, 1234, &mut portable);
            assert!(n > 0, "len {len}");
            for level in Level::all_supported().filter(|&l| l > Level::Scalar) {
                let mut keys = vec![0u64; len + 16];
                // SAFETY: the CPU runs `level` (`all_supported`).
                let got = unsafe {
                    match level {
                        Level::Avx512 => compact_candidates_avx512(&logits, &offset, -3.0, 1234, &mut keys),
                        _ => compact_candidates_avx2(&logits, &offset, -3.0, 1234, &mut keys),
                    }
                };
                assert_eq!(portable[..n], keys[..got], "{level}: len {len}");
                checked.push(level);
            }
        }
        assert!(!Level::Avx2.supported() || checked.contains(&Level::Avx2), "AVX2 path not compared");
        checked.dedup();
        eprintln!("candidate compaction compared with the portable loop at: {checked:?}");
    }

    #[test]
    fn fast_exp_is_accurate_over_its_range() {
        for i in 0..=100_000 {
            let x = -90.0 * i as f32 / 100_000.0;
            let (got, want) = (exp_nonpositive(x), (x.max(-87.0) as f64).exp());
            assert!(((got as f64 - want) / want).abs() < 3e-7, "e^{x}: {got} vs {want}");
        }
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert!(exp_nonpositive(f32::NAN) < 1e-37);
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
}
