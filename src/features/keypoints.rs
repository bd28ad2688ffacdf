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

#[cfg(target_arch = "x86_64")]
use crate::simd::Level;
use crate::simd::multiversion;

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
    let n = match crate::simd::level() {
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
    use crate::simd::lanes32::{INTERLEAVE_HIGH, INTERLEAVE_LOW};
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

/// `planes` [D, cells] transposed to [cells, D] (here: per-channel sums to per-keypoint rows).
fn channels_last(planes: &[f32], d: usize, cells: usize) -> Vec<f32> {
    let mut out = vec![0f32; cells * d];
    #[cfg(target_arch = "x86_64")]
    let done = match crate::simd::level() {
        // SAFETY: the level in force is one the CPU has.
        Level::Avx512 => unsafe { channels_last_avx512(planes, d, cells, &mut out) },
        // SAFETY: as above.
        Level::Avx2 => unsafe { channels_last_avx2(planes, d, cells, &mut out) },
        Level::Scalar => 0,
    };
    #[cfg(not(target_arch = "x86_64"))]
    let done = 0;
    // The channels the vector versions did not take (all of them at the scalar level).
    for k in done..d {
        for (cell, &v) in planes[k * cells..(k + 1) * cells].iter().enumerate() {
            out[cell * d + k] = v;
        }
    }
    out
}

/// Channels `0..16·⌊D/16⌋` of [`channels_last`]: per cell, one gather picks its 16
/// values from 16 channel rows that are each read in order (16 streams the cache
/// follows) and one store writes them. Returns the number of channels done.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn channels_last_avx512(planes: &[f32], d: usize, cells: usize, out: &mut [f32]) -> usize {
    use std::arch::x86_64::*;
    assert!(planes.len() >= d * cells && out.len() >= d * cells && d * cells <= i32::MAX as usize);
    let rows: [i32; 16] = std::array::from_fn(|kk| (kk * cells) as i32);
    // SAFETY: `rows` has 16 lanes.
    let offsets = unsafe { _mm512_loadu_si512(rows.as_ptr() as *const __m512i) };
    let groups = d / 16;
    for g in 0..groups {
        let base = planes[g * 16 * cells..].as_ptr();
        for cell in 0..cells {
            // SAFETY: lane kk reads planes[(16g + kk) · cells + cell], inside `planes`
            // (asserted above); the store writes out[cell · d + 16g ..][..16], inside
            // `out` since 16g + 16 ≤ d.
            unsafe {
                let v = _mm512_i32gather_ps::<4>(offsets, base.add(cell));
                _mm512_storeu_ps(out.as_mut_ptr().add(cell * d + g * 16), v);
            }
        }
    }
    groups * 16
}

/// Channels `0..8·⌊D/8⌋` of [`channels_last`] for `cells` a multiple of 8: 8 × 8
/// blocks transposed in registers. Returns the number of channels done.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn channels_last_avx2(planes: &[f32], d: usize, cells: usize, out: &mut [f32]) -> usize {
    use std::arch::x86_64::*;
    if !cells.is_multiple_of(8) {
        return 0;
    }
    assert!(planes.len() >= d * cells && out.len() >= d * cells);
    let groups = d / 8;
    for g in 0..groups {
        for c0 in (0..cells).step_by(8) {
            // SAFETY: rows 8g..8g + 8 of `planes` hold `cells` values each and columns
            // c0..c0 + 8 exist (cells is a multiple of 8); the stores write 8 values of
            // rows c0..c0 + 8 of `out` ([cells, d]) from column 8g, inside it.
            unsafe {
                let r: [__m256; 8] =
                    std::array::from_fn(|k| _mm256_loadu_ps(planes.as_ptr().add((8 * g + k) * cells + c0)));
                // The classic 8 × 8 transpose: interleave pairs, then quads, then halves.
                let t0 = _mm256_unpacklo_ps(r[0], r[1]);
                let t1 = _mm256_unpackhi_ps(r[0], r[1]);
                let t2 = _mm256_unpacklo_ps(r[2], r[3]);
                let t3 = _mm256_unpackhi_ps(r[2], r[3]);
                let t4 = _mm256_unpacklo_ps(r[4], r[5]);
                let t5 = _mm256_unpackhi_ps(r[4], r[5]);
                let t6 = _mm256_unpacklo_ps(r[6], r[7]);
                let t7 = _mm256_unpackhi_ps(r[6], r[7]);
                let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
                let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
                let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
                let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
                let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
                let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
                let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
                let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
                let columns = [
                    _mm256_permute2f128_ps::<0x20>(u0, u4),
                    _mm256_permute2f128_ps::<0x20>(u1, u5),
                    _mm256_permute2f128_ps::<0x20>(u2, u6),
                    _mm256_permute2f128_ps::<0x20>(u3, u7),
                    _mm256_permute2f128_ps::<0x31>(u0, u4),
                    _mm256_permute2f128_ps::<0x31>(u1, u5),
                    _mm256_permute2f128_ps::<0x31>(u2, u6),
                    _mm256_permute2f128_ps::<0x31>(u3, u7),
                ];
                for (k, column) in columns.into_iter().enumerate() {
                    _mm256_storeu_ps(out.as_mut_ptr().add((c0 + k) * d + 8 * g), column);
                }
            }
        }
    }
    groups * 8
}

multiversion! {
    /// Descriptors at `keypoints` from `desc` [D, H/8, W/8]: one L2-normalized row each.
    pub fn sample_descriptors(desc: ArrayView3<f32>, keypoints: &[Keypoint], interpolation: Interpolation) -> Array2<f32> = sample_impl;
}

#[inline(always)]
fn sample_impl(desc: ArrayView3<f32>, keypoints: &[Keypoint], interpolation: Interpolation) -> Array2<f32> {
    let (d, hc, wc) = desc.dim();
    let n = keypoints.len();
    let mut out = Array2::<f32>::zeros((n, d));
    if hc == 0 || wc == 0 || n == 0 {
        return out;
    }
    // Channel by channel: each channel's plane (W/8 · H/8 floats) stays in the first-level
    // cache while every keypoint's taps read it, so the map is read once and nothing
    // its size is written (a channel-last copy of it cost more than the sampling).
    let desc = desc.as_standard_layout();
    let planes = desc.as_slice().expect("standard layout");
    let taps = Taps::new(keypoints, hc, wc, interpolation);
    let mut by_channel = vec![0f32; d * taps.lanes];
    accumulate_taps(planes, hc * wc, &taps, &mut by_channel);
    let rows = channels_last(&by_channel, d, taps.lanes);
    for (mut row, values) in out.rows_mut().into_iter().zip(rows.chunks_exact(d)) {
        let row = row.as_slice_mut().expect("rows of a standard array are contiguous");
        row.copy_from_slice(values);
        // Sixteen partial sums (a fixed order, so every build gives the same bits) let
        // the squares vectorize; a single running sum would not.
        let mut partial = [0f32; 16];
        for chunk in row.chunks(16) {
            partial.iter_mut().zip(chunk).for_each(|(p, v)| *p += v * v);
        }
        let norm = partial.iter().sum::<f32>().sqrt();
        if norm > 1e-12 {
            row.iter_mut().for_each(|v| *v /= norm);
        }
    }
    out
}

/// Interpolation taps of every keypoint, tap-major: `cell[t · lanes + k]` and
/// `weight[t · lanes + k]` for tap `t` of keypoint `k`, keypoints padded with
/// zero-weight taps to a multiple of 16 (`lanes`).
///
/// Taps come in pairs (2m, 2m + 1) on one row of cells. Where the grid is wide enough
/// (4 cells for bi-cubic, 2 for bilinear) the columns of a row are made contiguous: a
/// keypoint near the edge, whose clamped columns repeat, gets the span that fits inside
/// the grid, with the weights of repeated columns added up (the same interpolation).
/// Then each pair is two adjacent cells, which one 64-bit gather lane reads.
// Only the x86-64 kernels read the pair layout.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
struct Taps {
    count: usize,
    lanes: usize,
    cell: Vec<i32>,
    weight: Vec<f32>,
    /// Whether taps 2m and 2m + 1 are adjacent cells, for every keypoint.
    adjacent_pairs: bool,
    /// Per pair m, the two weights of each keypoint side by side:
    /// `pair_weight[m · 2 · lanes + 2k + {0, 1}]`.
    pair_weight: Vec<f32>,
}

impl Taps {
    fn new(keypoints: &[Keypoint], hc: usize, wc: usize, interpolation: Interpolation) -> Self {
        let side = match interpolation {
            Interpolation::Bilinear => 2,
            Interpolation::Bicubic => 4,
        };
        let count = side * side;
        let lanes = keypoints.len().div_ceil(16) * 16;
        let adjacent_pairs = wc >= side;
        let (mut cell, mut weight) = (vec![0i32; count * lanes], vec![0f32; count * lanes]);
        let clamp = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
        for (k, kp) in keypoints.iter().enumerate() {
            let gx = (kp.x - 3.5) / 8.0;
            let gy = (kp.y - 3.5) / 8.0;
            let (x0, y0) = (gx.floor(), gy.floor());
            let (tx, ty) = (gx - x0, gy - y0);
            // The first tap's offset from the cell at or before the keypoint.
            let before = side as isize / 2 - 1;
            let (first_x, first_y) = (x0 as isize - before, y0 as isize - before);
            let (wx, wy) = match interpolation {
                Interpolation::Bilinear => ([1.0 - tx, tx, 0.0, 0.0], [1.0 - ty, ty, 0.0, 0.0]),
                Interpolation::Bicubic => (cubic_weights(tx), cubic_weights(ty)),
            };
            // Columns: contiguous from `start` where the grid allows, weights moved onto
            // the clamped columns.
            let mut columns = [0usize; 4];
            let mut column_weight = [0f32; 4];
            let start = if adjacent_pairs { first_x.clamp(0, (wc - side) as isize) as usize } else { 0 };
            for i in 0..side {
                let c = clamp(first_x + i as isize, wc);
                if adjacent_pairs {
                    columns[i] = start + i;
                    column_weight[c - start] += wx[i];
                } else {
                    columns[i] = c;
                    column_weight[i] = wx[i];
                }
            }
            for (j, &wyj) in wy.iter().enumerate().take(side) {
                let row = clamp(first_y + j as isize, hc);
                for (i, (&column, &wxi)) in columns.iter().zip(&column_weight).enumerate().take(side) {
                    let t = side * j + i;
                    cell[t * lanes + k] = (row * wc + column) as i32;
                    weight[t * lanes + k] = wxi * wyj;
                }
            }
        }
        let mut pair_weight = vec![0f32; count * lanes];
        for m in 0..count / 2 {
            for k in 0..lanes {
                pair_weight[m * 2 * lanes + 2 * k] = weight[2 * m * lanes + k];
                pair_weight[m * 2 * lanes + 2 * k + 1] = weight[(2 * m + 1) * lanes + k];
            }
        }
        Self { count, lanes, cell, weight, adjacent_pairs, pair_weight }
    }
}

/// `by_channel[c · lanes + k] = Σ_t weight · planes[c][cell]` over keypoint `k`'s taps,
/// summed as (Σ even taps) + (Σ odd taps), each in tap order: the same bits with and
/// without AVX-512.
#[inline(always)]
fn accumulate_taps(planes: &[f32], cells: usize, taps: &Taps, by_channel: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if taps.adjacent_pairs {
        match crate::simd::level() {
            // Bi-cubic taps (the default) take the gather-free AVX2 kernel at AVX-512 too:
            // the gathers of the AVX-512 one made it slower than the AVX2 kernel on AMD
            // Zen 4/5 (0.49 against 0.39 ms for 1000 keypoints).
            // SAFETY: the level in force is one the CPU has, and AVX-512 implies AVX2.
            Level::Avx512 | Level::Avx2 if taps.count == 16 => {
                return unsafe { accumulate_bicubic_avx2(planes, cells, taps, by_channel) };
            }
            // SAFETY: as above.
            Level::Avx512 => return unsafe { accumulate_taps_avx512(planes, cells, taps, by_channel) },
            // Bilinear taps (an option; 4 a keypoint) take the portable loop with AVX2.
            Level::Avx2 | Level::Scalar => {}
        }
    }
    accumulate_taps_portable(planes, cells, taps, by_channel);
}

/// [`accumulate_taps`] in plain code.
#[inline(always)]
fn accumulate_taps_portable(planes: &[f32], cells: usize, taps: &Taps, by_channel: &mut [f32]) {
    let lanes = taps.lanes;
    for (plane, out) in planes.chunks_exact(cells).zip(by_channel.chunks_exact_mut(lanes)) {
        for (k, o) in out.iter_mut().enumerate() {
            let tap = |t: usize| taps.weight[t * lanes + k] * plane[taps.cell[t * lanes + k] as usize];
            let even = (0..taps.count).step_by(2).fold(0.0, |acc, t| acc + tap(t));
            let odd = (1..taps.count).step_by(2).fold(0.0, |acc, t| acc + tap(t));
            *o = even + odd;
        }
    }
}

/// [`accumulate_taps`] for taps in adjacent pairs: one 64-bit gather reads both cells of
/// a pair for 8 keypoints, so 16 keypoints' bi-cubic taps take 16 gathers of 8 lanes
/// (rather than 16 of 16 lanes, one per tap).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn accumulate_taps_avx512(planes: &[f32], cells: usize, taps: &Taps, by_channel: &mut [f32]) {
    use crate::simd::lanes32::{EVENS, ODDS};
    use std::arch::x86_64::*;
    let lanes = taps.lanes;
    assert!(taps.adjacent_pairs && by_channel.len() * cells == planes.len() * lanes);
    // Each pair reads its first tap's cell c and c + 1: both inside the plane.
    let pair_starts = taps.cell.chunks_exact(lanes).step_by(2).flatten();
    assert!(pair_starts.into_iter().all(|&c| (c as usize) + 1 < cells));
    // SAFETY: both tables hold 16 u32.
    let (evens, odds) =
        unsafe { (_mm512_loadu_si512(EVENS.as_ptr().cast()), _mm512_loadu_si512(ODDS.as_ptr().cast())) };
    let pairs = taps.count / 2;
    for (plane, out) in planes.chunks_exact(cells).zip(by_channel.chunks_exact_mut(lanes)) {
        let base = plane.as_ptr() as *const u8;
        for g in (0..lanes).step_by(16) {
            // SAFETY: every pair's cells c, c + 1 lie inside `plane` (asserted), so each
            // 8-byte gather lane reads inside it; tap arrays hold `count · lanes` and
            // pair weights `count · lanes` entries, and g + 16 ≤ lanes.
            unsafe {
                // Lanes 2k, 2k + 1: the even and odd taps of keypoint g + k (and + 8).
                let (mut first, mut second) = (_mm512_setzero_ps(), _mm512_setzero_ps());
                for m in 0..pairs {
                    let cell = taps.cell.as_ptr().add(2 * m * lanes + g);
                    let weight = taps.pair_weight.as_ptr().add(m * 2 * lanes + 2 * g);
                    let cells_first = _mm256_loadu_si256(cell as *const __m256i);
                    let cells_second = _mm256_loadu_si256(cell.add(8) as *const __m256i);
                    let v_first = _mm512_castpd_ps(_mm512_i32gather_pd::<4>(cells_first, base as *const f64));
                    let v_second = _mm512_castpd_ps(_mm512_i32gather_pd::<4>(cells_second, base as *const f64));
                    first = _mm512_add_ps(first, _mm512_mul_ps(_mm512_loadu_ps(weight), v_first));
                    second = _mm512_add_ps(second, _mm512_mul_ps(_mm512_loadu_ps(weight.add(16)), v_second));
                }
                let even = _mm512_permutex2var_ps(first, evens, second);
                let odd = _mm512_permutex2var_ps(first, odds, second);
                _mm512_storeu_ps(out.as_mut_ptr().add(g), _mm512_add_ps(even, odd));
            }
        }
    }
}

/// [`accumulate_taps`] for bi-cubic taps in contiguous rows of 4 cells, with AVX2 and
/// no gathers (slow on AMD): each keypoint's 4 rows are 4 plain loads of 4 cells, and
/// 4 × 4 transposes turn 8 keypoints' rows into one register per tap, 8 keypoints a
/// register, which then sum in the portable loop's order.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn accumulate_bicubic_avx2(planes: &[f32], cells: usize, taps: &Taps, by_channel: &mut [f32]) {
    use std::arch::x86_64::*;
    let lanes = taps.lanes;
    assert!(taps.adjacent_pairs && taps.count == 16 && by_channel.len() * cells == planes.len() * lanes);
    // Each row reads its first tap's cell c to c + 3: all inside the plane.
    let row_starts = taps.cell.chunks_exact(lanes).step_by(4).flatten();
    assert!(row_starts.into_iter().all(|&c| (c as usize) + 3 < cells));
    // Two channels at a time share each keypoint's tap cells and weights.
    let channels = planes.len() / cells;
    for c0 in (0..channels).step_by(2) {
        let pair = (channels - c0).min(2);
        let bases: [*const f32; 2] = std::array::from_fn(|c| planes[(c0 + c.min(pair - 1)) * cells..].as_ptr());
        for g in (0..lanes).step_by(8) {
            // SAFETY: every row's cells c..c + 4 lie inside each plane (asserted); tap
            // arrays hold `16 · lanes` entries and g + 8 ≤ lanes (a multiple of 16); the
            // stores write 8 values of rows c0 and c0 + 1 (when it exists) of `by_channel`.
            unsafe {
                let (mut even, mut odd) = ([_mm256_setzero_ps(); 2], [_mm256_setzero_ps(); 2]);
                for j in 0..4 {
                    let starts = taps.cell.as_ptr().add(4 * j * lanes + g);
                    let start: [usize; 8] = std::array::from_fn(|k| *starts.add(k) as usize);
                    let weight = |i: usize| _mm256_loadu_ps(taps.weight.as_ptr().add((4 * j + i) * lanes + g));
                    let weights = [weight(0), weight(1), weight(2), weight(3)];
                    for c in 0..2 {
                        // Keypoints k and k + 4 in the two halves of register k.
                        let rows: [__m256; 4] = std::array::from_fn(|k| {
                            let low = _mm_loadu_ps(bases[c].add(start[k]));
                            let high = _mm_loadu_ps(bases[c].add(start[k + 4]));
                            _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(low), high)
                        });
                        // Transposed: register i holds column i of keypoints 0..3 | 4..7.
                        let t0 = _mm256_unpacklo_ps(rows[0], rows[1]);
                        let t1 = _mm256_unpackhi_ps(rows[0], rows[1]);
                        let t2 = _mm256_unpacklo_ps(rows[2], rows[3]);
                        let t3 = _mm256_unpackhi_ps(rows[2], rows[3]);
                        let columns = [
                            _mm256_shuffle_ps::<0x44>(t0, t2),
                            _mm256_shuffle_ps::<0xEE>(t0, t2),
                            _mm256_shuffle_ps::<0x44>(t1, t3),
                            _mm256_shuffle_ps::<0xEE>(t1, t3),
                        ];
                        even[c] = _mm256_add_ps(even[c], _mm256_mul_ps(weights[0], columns[0]));
                        odd[c] = _mm256_add_ps(odd[c], _mm256_mul_ps(weights[1], columns[1]));
                        even[c] = _mm256_add_ps(even[c], _mm256_mul_ps(weights[2], columns[2]));
                        odd[c] = _mm256_add_ps(odd[c], _mm256_mul_ps(weights[3], columns[3]));
                    }
                }
                for c in 0..pair {
                    _mm256_storeu_ps(by_channel.as_mut_ptr().add((c0 + c) * lanes + g), _mm256_add_ps(even[c], odd[c]));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::Level;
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
            let run = |level| crate::simd::with_level(level, || detect(semi.view(), &params)).unwrap();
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

    /// `n` keypoints at random whole pixels of a grid of `hc` × `wc` cells.
    fn random_keypoints(rng: &mut crate::rng::Rng, n: usize, hc: usize, wc: usize) -> Vec<Keypoint> {
        (0..n)
            .map(|_| Keypoint { x: rng.below(8 * wc as u64) as f32, y: rng.below(8 * hc as u64) as f32, score: 1.0 })
            .collect()
    }

    /// Descriptor sampling (taps, channel transpose, normalization) gives the scalar
    /// level's rows bit for bit at every level this CPU runs, for dimensions that are
    /// and are not multiples of the vector widths.
    #[test]
    fn sampling_is_the_same_at_every_simd_level() {
        let mut rng = crate::rng::Rng::new(9);
        for (d, hc, wc) in [(128, 7, 9), (37, 5, 6)] {
            let desc = Array3::from_shape_fn((d, hc, wc), |_| rng.range(-1.0, 1.0) as f32);
            let keypoints = random_keypoints(&mut rng, 45, hc, wc);
            for interpolation in [Interpolation::Bicubic, Interpolation::Bilinear] {
                let run = |level| {
                    crate::simd::with_level(level, || sample_descriptors(desc.view(), &keypoints, interpolation))
                        .unwrap()
                };
                let reference = run(Level::Scalar);
                for level in Level::all_supported() {
                    assert!(run(level) == reference, "{level} {interpolation:?} d {d}: rows differ from scalar");
                }
            }
        }
        eprintln!("sampling compared at: {:?}", Level::all_supported().collect::<Vec<_>>());
    }

    /// Taps with contiguous columns interpolate as plain clamped taps do, and the
    /// AVX-512 pair gathers give the portable sums bit for bit, over whole frames
    /// (edges included), both interpolations, and grids 4 and 9 cells wide.
    #[test]
    fn pair_taps_interpolate_as_clamped_taps() {
        let mut rng = crate::rng::Rng::new(5);
        for (interpolation, hc, wc) in
            [(Interpolation::Bicubic, 6, 9), (Interpolation::Bicubic, 3, 4), (Interpolation::Bilinear, 5, 2)]
        {
            let (d, cells) = (32, hc * wc);
            let planes: Vec<f32> = (0..d * cells).map(|_| rng.range(-1.0, 1.0) as f32).collect();
            let keypoints = random_keypoints(&mut rng, 40, hc, wc);
            let taps = Taps::new(&keypoints, hc, wc, interpolation);
            assert!(taps.adjacent_pairs);
            let mut portable = vec![0f32; d * taps.lanes];
            accumulate_taps_portable(&planes, cells, &taps, &mut portable);
            for level in Level::all_supported() {
                let mut dispatched = vec![0f32; d * taps.lanes];
                crate::simd::with_level(level, || accumulate_taps(&planes, cells, &taps, &mut dispatched)).unwrap();
                assert!(portable == dispatched, "{interpolation:?} at {level}: vector and portable sums differ");
            }
            // Reference: every tap at its own clamped cell.
            for (k, kp) in keypoints.iter().enumerate() {
                let (gx, gy) = ((kp.x - 3.5) / 8.0, (kp.y - 3.5) / 8.0);
                let (x0, y0) = (gx.floor(), gy.floor());
                let (wx, wy, first) = match interpolation {
                    Interpolation::Bicubic => (cubic_weights(gx - x0), cubic_weights(gy - y0), -1),
                    Interpolation::Bilinear => {
                        let (tx, ty) = (gx - x0, gy - y0);
                        ([1.0 - tx, tx, 0.0, 0.0], [1.0 - ty, ty, 0.0, 0.0], 0)
                    }
                };
                let clamp = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
                for c in 0..d {
                    let mut want = 0f32;
                    for (j, &wyj) in wy.iter().enumerate() {
                        for (i, &wxi) in wx.iter().enumerate() {
                            let y = clamp(y0 as isize + first + j as isize, hc);
                            let x = clamp(x0 as isize + first + i as isize, wc);
                            want += wxi * wyj * planes[c * cells + y * wc + x];
                        }
                    }
                    let got = portable[c * taps.lanes + k];
                    assert!((got - want).abs() < 1e-5, "{interpolation:?} kp {kp:?} channel {c}: {got} vs {want}");
                }
            }
        }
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
