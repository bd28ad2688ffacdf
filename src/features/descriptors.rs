//! Descriptors at keypoints: the coarse descriptor map [D, H/8, W/8] sampled at each
//! keypoint (bi-cubic, or bilinear) and L2-normalized, one row each. Cell `(i, j)` of the
//! grid has its centre at pixel `(8j + 3.5, 8i + 3.5)` (see [`super::keypoints`]).

use ndarray::{Array2, ArrayView3};
use serde::Serialize;

use super::keypoints::Keypoint;
#[cfg(target_arch = "x86_64")]
use crate::runtime::simd::Level;
use crate::runtime::simd::multiversion;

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
    let done = match crate::runtime::simd::level() {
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
        match crate::runtime::simd::level() {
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
    use crate::runtime::simd::lanes32::{EVENS, ODDS};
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
    use crate::runtime::simd::Level;
    use ndarray::Array3;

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
                    crate::runtime::simd::with_level(level, || {
                        sample_descriptors(desc.view(), &keypoints, interpolation)
                    })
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
                crate::runtime::simd::with_level(level, || accumulate_taps(&planes, cells, &taps, &mut dispatched))
                    .unwrap();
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
