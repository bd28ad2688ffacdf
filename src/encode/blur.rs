//! Separable filters over row-major `f32` planes: the simulator's anti-aliasing and the
//! match refinement's smoothing share one convolution.

use crate::runtime::simd::multiversion;

multiversion! {
    /// `values` (`width` × `height`, row by row) convolved with the odd-length `kernel`
    /// along each axis, the border pixels repeated.
    pub(crate) fn separable_blur(values: &[f32], width: usize, height: usize, kernel: &[f32]) -> Vec<f32> = blur_impl;
}

#[inline(always)]
fn blur_impl(values: &[f32], width: usize, height: usize, kernel: &[f32]) -> Vec<f32> {
    debug_assert!(kernel.len() % 2 == 1 && values.len() == width * height);
    if values.is_empty() {
        return Vec::new();
    }
    let r = kernel.len() / 2;
    // The index `d − r` pixels from `i`, clamped into 0..n.
    let at = |i: usize, d: usize, n: usize| (i + d).saturating_sub(r).min(n - 1);
    let mut across = vec![0.0f32; values.len()];
    // Pixels whose taps all fall inside the row: tap by tap over the whole run, so the
    // loop vectorizes; each pixel still sums its taps in kernel order from 0.
    let interior = if width > 2 * r { r..width - r } else { 0..0 };
    for (row, out) in values.chunks_exact(width).zip(across.chunks_exact_mut(width)) {
        for (d, &k) in kernel.iter().enumerate().filter(|_| !interior.is_empty()) {
            let src = &row[interior.start + d - r..interior.end + d - r];
            out[interior.clone()].iter_mut().zip(src).for_each(|(o, &v)| *o += k * v);
        }
        for x in (0..interior.start).chain(interior.end..width) {
            out[x] = kernel.iter().enumerate().fold(0.0, |acc, (d, k)| acc + k * row[at(x, d, width)]);
        }
    }
    let mut down = vec![0.0f32; values.len()];
    for (y, out) in down.chunks_exact_mut(width).enumerate() {
        for (d, k) in kernel.iter().enumerate() {
            let src = &across[at(y, d, height) * width..][..width];
            out.iter_mut().zip(src).for_each(|(o, s)| *o += k * s);
        }
    }
    down
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_spreads_as_the_kernel_and_borders_repeat() {
        let mut values = vec![0.0f32; 5 * 4];
        values[2 * 5 + 2] = 1.0;
        let out = separable_blur(&values, 5, 4, &[0.25, 0.5, 0.25]);
        assert_eq!(out[2 * 5 + 2], 0.25);
        assert_eq!(out[5 + 1], 0.0625);
        assert!((out.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        // A constant plane stays constant up to the border.
        let flat = separable_blur(&[0.5; 12], 4, 3, &[0.1, 0.2, 0.4, 0.2, 0.1]);
        assert!(flat.iter().all(|v| (v - 0.5).abs() < 1e-6));
    }

    /// The interior's tap-by-tap sums are the clamped per-pixel sums bit for bit, at
    /// every SIMD level, for rows narrower and wider than the kernel.
    #[test]
    fn interior_runs_sum_as_per_pixel_taps() {
        let mut rng = crate::rng::Rng::new(2);
        let kernel = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];
        for (w, h) in [(1, 3), (3, 2), (4, 4), (5, 3), (37, 11)] {
            let values: Vec<f32> = (0..w * h).map(|_| rng.unit() as f32).collect();
            let r = kernel.len() / 2;
            let at = |i: usize, d: usize, n: usize| (i + d).saturating_sub(r).min(n - 1);
            let mut across = vec![0.0f32; w * h];
            for y in 0..h {
                for x in 0..w {
                    across[y * w + x] =
                        kernel.iter().enumerate().fold(0.0, |acc, (d, k)| acc + k * values[y * w + at(x, d, w)]);
                }
            }
            let mut want = vec![0.0f32; w * h];
            for y in 0..h {
                for (d, k) in kernel.iter().enumerate() {
                    for x in 0..w {
                        want[y * w + x] += k * across[at(y, d, h) * w + x];
                    }
                }
            }
            for level in crate::runtime::simd::Level::all_supported() {
                let got = crate::runtime::simd::with_level(level, || separable_blur(&values, w, h, &kernel)).unwrap();
                assert!(got == want, "{level} {w}x{h}");
            }
        }
    }
}
