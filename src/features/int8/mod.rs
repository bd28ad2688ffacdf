//! 8-bit descriptor similarities for matching.
//!
//! Each descriptor is quantized twice, with its own scale (so the bytes use their whole
//! range): to `round(v · 127 / max|v|)` for use as the first operand `a` and to
//! `round(v · 64 / max|v|)` for use as the second operand `b`. Pairs are compared by
//! exact integer dot products `Σ a·b`, rescaled to a cosine as `(dot · 1/s_b) · 1/s_a`
//! in f32. The integers, and so the similarities, are the same on every CPU; the AMX,
//! AVX-512 VNNI and AVX2 kernels only compute them faster than the portable loop.
//!
//! Why the second operand has fewer levels: AVX2's one byte multiply, `vpmaddubsw`,
//! takes unsigned by signed bytes and saturates pairs to 16 bits. With `a + 128`
//! (1…255) as the unsigned side and `b` (−64…64) as the signed side a pair is at most
//! 2 · 255 · 64 = 32640, so the exact sum needs no `vpsignb` and no second broadcast:
//! a third fewer instructions a product than two 8-bit operands, which fit only with
//! a sign trick. Quantization moves a cosine by about 1e-3, far below the gap between
//! a descriptor's best and second-best neighbour, and it makes the 1000 × 1000 product
//! several times cheaper than f32.

use ndarray::ArrayView2;

use crate::runtime::simd::multiversion;

/// The largest code of the first operand: a descriptor's largest component maps to ±127.
const FIRST_CODE_MAX: f32 = 127.0;

/// The largest code of the second operand, small enough that AVX2 multiplies it by an
/// unsigned byte without saturating (see the module documentation).
const SECOND_CODE_MAX: f32 = 64.0;

/// Descriptors quantized to signed bytes, rows padded with zeros to a multiple of 64:
/// as the first operand (row-major) and as the second (row-major for the portable loop,
/// and in the panel layout the vector kernels read). A frame's descriptors are
/// quantized once and matched as either operand (the tracker matches each frame to the
/// previous frame and to a keyframe).
#[derive(Clone, Debug, PartialEq)]
pub struct QuantizedDescriptors {
    first: Codes,
    second: Codes,
    rows: usize,
    stride: usize,
    panels: Panels,
}

/// One quantization of the rows: `rows` × `stride` codes and, per row, the factor that
/// turns a code back into the component.
#[derive(Clone, Debug, PartialEq)]
struct Codes {
    codes: Vec<i8>,
    /// Per row, `max|v| / code_max`.
    inverse_scale: Vec<f32>,
}

impl Codes {
    fn row(&self, i: usize, stride: usize) -> &[i8] {
        &self.codes[i * stride..(i + 1) * stride]
    }
}

/// Rows per panel: one AVX-512 register of 32-bit sums, two AVX2 registers.
const PANEL: usize = 16;

/// The second operand's rows in panels (padded with zero rows to an even number of
/// panels): for each group of 4 components, the panel's 16 rows' 4 bytes side by side
/// (64 bytes: one AVX-512 register, two AVX2 registers, or one row of an AMX tile); and
/// `128 · Σ b` per row, taken off the sums of the kernels that read `a` as `a + 128`.
#[derive(Clone, Debug, PartialEq)]
struct Panels {
    bytes: Vec<i8>,
    offsets: Vec<i32>,
    /// `1/s` per row (0 for the padding).
    inverse_scale: Vec<f32>,
    count: usize,
}

impl Panels {
    fn new(second: &Codes, rows: usize, stride: usize) -> Self {
        let count = rows.div_ceil(2 * PANEL) * 2;
        let mut bytes = vec![0i8; count * PANEL * stride];
        let mut offsets = vec![0i32; count * PANEL];
        let mut padded_scale = vec![0f32; count * PANEL];
        padded_scale[..rows].copy_from_slice(&second.inverse_scale);
        for (j, offset) in offsets.iter_mut().enumerate().take(rows) {
            let (panel, lane) = (j / PANEL, j % PANEL);
            let row = second.row(j, stride);
            for (g, quad) in row.chunks_exact(4).enumerate() {
                let at = panel * PANEL * stride + g * PANEL * 4 + lane * 4;
                bytes[at..at + 4].copy_from_slice(quad);
            }
            *offset = 128 * row.iter().map(|&q| q as i32).sum::<i32>();
        }
        Self { bytes, offsets, inverse_scale: padded_scale, count }
    }
}

impl QuantizedDescriptors {
    /// Quantizes the rows of `descriptors` (halves round to even; an all-zero row
    /// stays zero).
    pub fn new(descriptors: ArrayView2<f32>) -> Self {
        let (rows, dim) = descriptors.dim();
        let stride = dim.div_ceil(64) * 64;
        let descriptors = descriptors.as_standard_layout();
        let values = descriptors.as_slice().expect("standard layout");
        let quantize = |code_max| {
            let (codes, inverse_scale) = quantize_rows(values, rows, dim, stride, code_max);
            Codes { codes, inverse_scale }
        };
        let (first, second) = (quantize(FIRST_CODE_MAX), quantize(SECOND_CODE_MAX));
        let panels = Panels::new(&second, rows, stride);
        Self { first, second, rows, stride, panels }
    }

    /// Number of descriptors.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The first operand's bytes as `a + 128`, the unsigned side of `vpdpbusd` and
    /// `vpmaddubsw`.
    #[cfg(target_arch = "x86_64")]
    fn first_unsigned(&self) -> Vec<u8> {
        self.first.codes.iter().map(|&q| (q as u8) ^ 0x80).collect()
    }
}

multiversion! {
    /// The codes (`rows` × `stride`, zero-padded) and `1/s` of each row of `values`
    /// (`rows` × `dim`, row-major), the largest component mapped to ±`code_max`: halves
    /// round to even, an all-zero row stays zero.
    fn quantize_rows(values: &[f32], rows: usize, dim: usize, stride: usize, code_max: f32) -> (Vec<i8>, Vec<f32>) = quantize_rows_impl;
}

#[inline(always)]
fn quantize_rows_impl(values: &[f32], rows: usize, dim: usize, stride: usize, code_max: f32) -> (Vec<i8>, Vec<f32>) {
    let mut codes = vec![0i8; rows * stride];
    let mut inverse_scale = vec![0f32; rows];
    // 1.5 · 2^23: adding it rounds to an integer (ties to even) held in the low
    // bits, read off without a float-to-int conversion (which would not vectorize).
    const ROUND: f32 = 12_582_912.0;
    for ((row, out), inverse) in
        values.chunks_exact(dim.max(1)).zip(codes.chunks_exact_mut(stride.max(1))).zip(&mut inverse_scale)
    {
        // Eight running maxima, so that the search vectorizes; the largest of a set
        // does not depend on the order it is searched in.
        let mut partial = [0f32; 8];
        for chunk in row.chunks(8) {
            partial.iter_mut().zip(chunk).for_each(|(m, v)| *m = m.max(v.abs()));
        }
        let largest = partial.iter().fold(0f32, |m, &v| m.max(v));
        if !(largest > 0.0 && largest.is_finite()) {
            continue;
        }
        let scale = code_max / largest;
        *inverse = largest / code_max;
        for (o, &v) in out.iter_mut().zip(row) {
            let shifted = (v * scale).clamp(-code_max, code_max) + ROUND;
            *o = shifted.to_bits().wrapping_sub(ROUND.to_bits()) as i8;
        }
    }
    (codes, inverse_scale)
}

/// The nearest neighbours of a row of `a` among the rows of `b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RowNearest {
    /// Index of the most similar row of `b` (the lowest index among equals).
    pub j: usize,
    /// Its similarity (the cosine, to quantization accuracy).
    pub best: f32,
    /// The best similarity among the other rows of `b` (−∞ when there are none).
    pub second: f32,
}

/// Row and column nearest neighbours of `a` × `bᵀ`.
#[derive(Clone, Debug, PartialEq)]
pub struct Nearest {
    /// Per row of `a`.
    pub rows: Vec<RowNearest>,
    /// Per row of `b`: the most similar row of `a` (the lowest index among equals).
    pub cols: Vec<usize>,
}

/// Nearest neighbours both ways between `a` and `b` (same dimension, neither empty),
/// without keeping the similarity matrix. Runs on AMX tiles, AVX-512 VNNI or AVX2 as
/// the SIMD level in force allows ([`crate::runtime::simd`]), on portable code otherwise; all
/// give the same answer.
pub fn nearest(a: &QuantizedDescriptors, b: &QuantizedDescriptors) -> Nearest {
    assert_eq!(a.stride, b.stride, "descriptors of different dimensions");
    assert!(a.rows > 0 && b.rows > 0, "nothing to match");
    #[cfg(target_arch = "x86_64")]
    if let Some(kernel) = x86::Kernel::for_level(crate::runtime::simd::level()) {
        // SAFETY: `for_level` returns only kernels whose features the CPU (and, for
        // AMX, the kernel's permission) provides.
        return unsafe { x86::nearest(kernel, a, b) };
    }
    portable_nearest(a, b)
}

/// The kernel [`nearest`] runs at the SIMD level in force, for reports.
pub fn kernel_name() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    if let Some(kernel) = x86::Kernel::for_level(crate::runtime::simd::level()) {
        return kernel.name();
    }
    "scalar"
}

/// The reference: plain integer dot products, one pair at a time.
fn portable_nearest(a: &QuantizedDescriptors, b: &QuantizedDescriptors) -> Nearest {
    let mut col_best = vec![(f32::NEG_INFINITY, 0usize); b.rows];
    let mut rows = Vec::with_capacity(a.rows);
    for i in 0..a.rows {
        let x = a.first.row(i, a.stride);
        let mut row = RowNearest { j: 0, best: f32::NEG_INFINITY, second: f32::NEG_INFINITY };
        for (j, col) in col_best.iter_mut().enumerate() {
            let dot: i32 = x.iter().zip(b.second.row(j, b.stride)).map(|(&p, &q)| p as i32 * q as i32).sum();
            let s = (dot as f32 * b.second.inverse_scale[j]) * a.first.inverse_scale[i];
            if s > row.best {
                (row.second, row.best, row.j) = (row.best, s, j);
            } else if s > row.second {
                row.second = s;
            }
            if s > col.0 {
                *col = (s, i);
            }
        }
        rows.push(row);
    }
    Nearest { rows, cols: col_best.into_iter().map(|(_, i)| i).collect() }
}

/// A row's neighbours from per-lane state (each lane the best, second best and argument
/// over the columns it saw, in increasing order): the best lane, ties to the lowest
/// column; the second best of all.
#[cfg(target_arch = "x86_64")]
fn combine_lanes(best: &[f32], second: &[f32], arg: &[i32]) -> RowNearest {
    let top = best.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let lane = (0..best.len()).filter(|&l| best[l] == top).min_by_key(|&l| arg[l]).unwrap_or(0);
    let others = (0..best.len()).filter(|&l| l != lane).map(|l| best[l]).fold(f32::NEG_INFINITY, f32::max);
    RowNearest { j: arg[lane] as usize, best: top, second: others.max(second[lane]) }
}

#[cfg(target_arch = "x86_64")]
mod x86;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use ndarray::Array2;

    fn unit_rows(n: usize, d: usize, rng: &mut Rng) -> Array2<f32> {
        let mut a = Array2::from_shape_fn((n, d), |_| rng.normal() as f32);
        for mut row in a.rows_mut() {
            let norm = row.dot(&row).sqrt();
            row /= norm;
        }
        a
    }

    #[test]
    fn the_fast_kernel_finds_the_portable_neighbours() {
        let mut rng = Rng::new(5);
        // The x86 kernels compared (none elsewhere).
        #[cfg_attr(not(target_arch = "x86_64"), allow(unused_mut))]
        let mut checked = std::collections::BTreeSet::<&str>::new();
        // Sizes that are not multiples of the block, panel or padding; one set with
        // repeated rows, so that ties must go to the lower index.
        for (n, m, d) in [(37, 53, 100), (8, 16, 64), (1, 1, 3), (19, 40, 256), (30, 70, 128), (70, 33, 128)] {
            let (a, mut b) = (unit_rows(n, d, &mut rng), unit_rows(m, d, &mut rng));
            if m == 70 {
                for j in (0..m).step_by(3) {
                    let row = b.row(j % 5).to_owned();
                    b.row_mut(j).assign(&row);
                }
            }
            let (qa, qb) = (QuantizedDescriptors::new(a.view()), QuantizedDescriptors::new(b.view()));
            let (fast, reference) = (nearest(&qa, &qb), portable_nearest(&qa, &qb));
            assert_eq!(fast, reference, "n {n} m {m} d {d}");
            // Every x86 kernel this machine has, not only the one `nearest` picks.
            #[cfg(target_arch = "x86_64")]
            for &kernel in x86::Kernel::all_available() {
                // SAFETY: `all_available` lists only kernels the CPU and OS allow.
                assert_eq!(unsafe { x86::nearest(kernel, &qa, &qb) }, reference, "{kernel:?}: n {n} m {m} d {d}");
                checked.insert(kernel.name());
            }
            // And what each SIMD level dispatches to.
            for level in crate::runtime::simd::Level::all_supported() {
                let got = crate::runtime::simd::with_level(level, || nearest(&qa, &qb)).unwrap();
                assert_eq!(got, reference, "level {level}: n {n} m {m} d {d}");
            }
            // And the integers are the cosines to quantization accuracy.
            for (i, row) in fast.rows.iter().enumerate() {
                let cos = a.row(i).dot(&b.row(row.j));
                assert!((row.best - cos).abs() < 0.01, "{} vs {cos}", row.best);
            }
        }
        // On an x86-64 CPU with AVX2 (every one this project is measured on) at least
        // the AVX2 kernel was compared with the portable one.
        #[cfg(target_arch = "x86_64")]
        assert!(!crate::runtime::simd::Level::Avx2.supported() || checked.contains("avx2"), "{checked:?}");
        eprintln!("int8 kernels checked against the portable loop: {checked:?}");
    }
}
