//! Resampling a quantized plane through a homography (bilinear), the cost of refining
//! from a frame warped by the predicted motion: a portable loop and an AVX2 kernel that
//! gives its values bit for bit.
//!
//! Both compute in `f32` with the same operations in the same order (no fused
//! multiply-adds) and round halves up (values are never negative), so the kernel is checked against the loop
//! exactly. The source is read from a copy padded by a row and a word: the far
//! neighbours of the last column and row are read unchecked — their weight there is
//! exactly zero — and the kernel's 32-bit gathers stay inside.

use crate::geometry::Homography;

/// Smallest denominator of a source point: where the homography sends a pixel to (or
/// behind) infinity, the output stays 0.
const MIN_DEPTH: f32 = 1e-12;

/// The map of one output row: source numerators and denominator, each `along · x + at`.
#[derive(Clone, Copy, Debug)]
struct RowMap {
    along: [f32; 3],
    at: [f32; 3],
}

/// `values` (`width` × `height`) resampled: output pixel q takes the bilinear value at
/// `back(q)`, 0 where that falls outside the plane.
pub(super) fn resample(values: &[u8], width: usize, height: usize, back: &Homography) -> Vec<u8> {
    let (w, h) = (width, height);
    let mut out = vec![0u8; w * h];
    if w == 0 || h == 0 {
        return out;
    }
    let mut padded = Vec::with_capacity(w * h + w + 4);
    padded.extend_from_slice(&values[..w * h]);
    padded.resize(w * h + w + 4, 0);
    let m = back.0;
    let along = [m[0][0] as f32, m[1][0] as f32, m[2][0] as f32];
    for (y, row) in out.chunks_exact_mut(w).enumerate() {
        let yf = y as f64;
        let at = [(m[0][1] * yf + m[0][2]) as f32, (m[1][1] * yf + m[1][2]) as f32, (m[2][1] * yf + m[2][2]) as f32];
        let map = RowMap { along, at };
        let done = vector_part(&padded, w, h, map, row);
        scalar_part(&padded, w, h, map, row, done);
    }
    out
}

/// The pixels of `row` the vector kernel of the level in force resamples, from the
/// first: how many.
fn vector_part(padded: &[u8], w: usize, h: usize, map: RowMap, row: &mut [u8]) -> usize {
    #[cfg(target_arch = "x86_64")]
    if crate::runtime::simd::level() >= crate::runtime::simd::Level::Avx2 {
        // SAFETY: the level in force is one the CPU has; `padded` holds w·h + w + 4 bytes.
        // AVX-512 runs this kernel too: its gathers are no faster per pixel.
        return unsafe { x86::resample_row_avx2(padded, w, h, map, row) };
    }
    let _ = (padded, w, h, map, row);
    0
}

/// Resamples `row` from pixel `from` on, one pixel at a time.
fn scalar_part(padded: &[u8], w: usize, h: usize, map: RowMap, row: &mut [u8], from: usize) {
    let (x_max, y_max) = ((w - 1) as f32, (h - 1) as f32);
    for (x, out) in row.iter_mut().enumerate().skip(from) {
        let xf = x as f32;
        let u = map.along[0] * xf + map.at[0];
        let v = map.along[1] * xf + map.at[1];
        let d = map.along[2] * xf + map.at[2];
        if !(d > MIN_DEPTH) {
            continue;
        }
        let (sx, sy) = (u / d, v / d);
        if !(sx >= 0.0 && sy >= 0.0 && sx <= x_max && sy <= y_max) {
            continue;
        }
        let (x0, y0) = (sx as usize, sy as usize);
        let (fx, fy) = (sx - x0 as f32, sy - y0 as f32);
        let i = y0 * w + x0;
        let [a, b, c, e] = [padded[i], padded[i + 1], padded[i + w], padded[i + w + 1]].map(f32::from);
        let top = a + fx * (b - a);
        let bottom = c + fx * (e - c);
        *out = (top + fy * (bottom - top) + 0.5) as u8;
    }
}

/// The AVX2 kernel: 8 output pixels at once, two 32-bit gathers (a source pixel and its
/// right neighbour, in the row and the row below) for their four neighbours.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{MIN_DEPTH, RowMap};

    /// Resamples the first whole 8s of `row` as [`super::scalar_part`] would; returns
    /// how many pixels it did.
    ///
    /// # Safety
    /// The CPU must have AVX2, and `padded` must hold `w · h + w + 4` bytes.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn resample_row_avx2(padded: &[u8], w: usize, h: usize, map: RowMap, row: &mut [u8]) -> usize {
        debug_assert!(padded.len() >= w * h + w + 4);
        let n = row.len() / 8 * 8;
        let along = map.along.map(|c| _mm256_set1_ps(c));
        let at = map.at.map(|c| _mm256_set1_ps(c));
        let lane = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
        let (x_max, y_max) = (_mm256_set1_ps((w - 1) as f32), _mm256_set1_ps((h - 1) as f32));
        let (zero, min_depth) = (_mm256_setzero_ps(), _mm256_set1_ps(MIN_DEPTH));
        let width = _mm256_set1_epi32(w as i32);
        let byte = _mm256_set1_epi32(0xFF);
        let half = _mm256_set1_ps(0.5);
        // Bytes 0 and 4 of each 128-bit half, after the packs: the 8 results in order.
        let gather_low = _mm256_setr_epi32(0, 4, 0, 0, 0, 0, 0, 0);
        let base = padded.as_ptr() as *const i32;
        for x in (0..n).step_by(8) {
            let xf = _mm256_add_ps(_mm256_set1_ps(x as f32), lane);
            let u = _mm256_add_ps(_mm256_mul_ps(along[0], xf), at[0]);
            let v = _mm256_add_ps(_mm256_mul_ps(along[1], xf), at[1]);
            let d = _mm256_add_ps(_mm256_mul_ps(along[2], xf), at[2]);
            let (sx, sy) = (_mm256_div_ps(u, d), _mm256_div_ps(v, d));
            let inside = _mm256_and_ps(
                _mm256_and_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(d, min_depth), _mm256_cmp_ps::<_CMP_GE_OQ>(sx, zero)),
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GE_OQ>(sy, zero),
                    _mm256_and_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(sx, x_max), _mm256_cmp_ps::<_CMP_LE_OQ>(sy, y_max)),
                ),
            );
            if _mm256_movemask_ps(inside) == 0 {
                continue;
            }
            // Lanes outside read pixel 0 (their result is masked off).
            let (sx, sy) = (_mm256_and_ps(sx, inside), _mm256_and_ps(sy, inside));
            let (x0, y0) = (_mm256_cvttps_epi32(sx), _mm256_cvttps_epi32(sy));
            let fx = _mm256_sub_ps(sx, _mm256_cvtepi32_ps(x0));
            let fy = _mm256_sub_ps(sy, _mm256_cvtepi32_ps(y0));
            let i = _mm256_add_epi32(_mm256_mullo_epi32(y0, width), x0);
            // SAFETY: i ≤ w·h − 1 + w and each gather reads 4 bytes from i (or i + w, at
            // most w·h + w − 1 + 3 < w·h + w + 4 = the padded length).
            let (top_pair, bottom_pair) = unsafe {
                (_mm256_i32gather_epi32::<1>(base, i), _mm256_i32gather_epi32::<1>(base, _mm256_add_epi32(i, width)))
            };
            let first = |pair: __m256i| _mm256_cvtepi32_ps(_mm256_and_si256(pair, byte));
            let second = |pair: __m256i| _mm256_cvtepi32_ps(_mm256_and_si256(_mm256_srli_epi32::<8>(pair), byte));
            let (a, b, c, e) = (first(top_pair), second(top_pair), first(bottom_pair), second(bottom_pair));
            let top = _mm256_add_ps(a, _mm256_mul_ps(fx, _mm256_sub_ps(b, a)));
            let bottom = _mm256_add_ps(c, _mm256_mul_ps(fx, _mm256_sub_ps(e, c)));
            let value = _mm256_add_ps(top, _mm256_mul_ps(fy, _mm256_sub_ps(bottom, top)));
            // Rounded as the loop rounds: half added, then truncated.
            let q = _mm256_cvttps_epi32(_mm256_add_ps(value, half));
            let q = _mm256_and_si256(q, _mm256_castps_si256(inside));
            let words = _mm256_packus_epi32(q, q);
            let bytes = _mm256_packus_epi16(words, words);
            let eight = _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(bytes, gather_low));
            // SAFETY: x + 8 ≤ n ≤ row.len().
            unsafe { _mm_storel_epi64(row.as_mut_ptr().add(x) as *mut __m128i, eight) };
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane(w: usize, h: usize, seed: u64) -> Vec<u8> {
        let mut rng = crate::rng::Rng::new(seed);
        (0..w * h).map(|_| rng.below(256) as u8).collect()
    }

    /// About `(cx, cy)`: rotate by `deg`, scale by `zoom`, shift, and tilt by `p`.
    fn motion(deg: f64, zoom: f64, shift: (f64, f64), p: f64, (cx, cy): (f64, f64)) -> Homography {
        let (s, c) = deg.to_radians().sin_cos();
        let (a, b) = (zoom * c, zoom * s);
        let tx = cx - a * cx + b * cy + shift.0;
        let ty = cy - b * cx - a * cy + shift.1;
        Homography([[a, -b, tx], [b, a, ty], [p, 0.5 * p, 1.0]])
    }

    #[test]
    fn whole_pixel_shifts_move_the_plane_and_leave_zeros_where_it_saw_nothing() {
        let (w, h) = (37, 21);
        let values = plane(w, h, 4);
        // Output (x, y) reads source (x + 3, y − 2).
        let back = Homography([[1.0, 0.0, 3.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]]);
        for level in crate::runtime::simd::Level::all_supported() {
            let out = crate::runtime::simd::with_level(level, || resample(&values, w, h, &back)).unwrap();
            for y in 0..h {
                for x in 0..w {
                    let source = (x + 3 < w && y >= 2).then(|| values[(y - 2) * w + x + 3]);
                    assert_eq!(out[y * w + x], source.unwrap_or(0), "{level}: ({x}, {y})");
                }
            }
        }
    }

    /// The vector kernel gives the portable loop's values bit for bit, on motions that
    /// rotate, zoom, tilt and leave the plane, on widths that are and are not whole 8s.
    #[test]
    fn the_vector_kernel_resamples_as_the_portable_loop() {
        let mut compared = 0;
        for (w, h) in [(64, 48), (61, 37), (7, 5), (480, 360)] {
            let values = plane(w, h, w as u64);
            let centre = (w as f64 / 2.0, h as f64 / 2.0);
            let motions = [
                motion(0.0, 1.0, (0.0, 0.0), 0.0, centre),
                motion(7.0, 1.1, (2.5, -1.25), 0.0, centre),
                motion(-30.0, 0.8, (10.0, 4.0), 0.0, centre),
                motion(3.0, 1.02, (-0.5, 0.5), 2e-4, centre),
                motion(0.0, 1.0, (0.5, 0.5), 0.0, centre),
                motion(45.0, 2.0, (w as f64, 0.0), 1e-2, centre),
            ];
            for back in motions {
                let reference = crate::runtime::simd::with_level(crate::runtime::simd::Level::Scalar, || {
                    resample(&values, w, h, &back)
                })
                .unwrap();
                for level in crate::runtime::simd::Level::all_supported() {
                    let got = crate::runtime::simd::with_level(level, || resample(&values, w, h, &back)).unwrap();
                    assert_eq!(got, reference, "{level}: {w}x{h} {back:?}");
                    compared += 1;
                }
            }
        }
        assert!(compared >= 24);
    }
}
