//! Zero-mean normalized cross-correlation of a template against a window of patches:
//! the portable loop, and the AVX2 kernels that give its scores bit for bit.

use super::LANES;
use super::plane::Plane;
use crate::runtime::simd::multiversion;

/// ZNCC of `template` (`side` × `side`) against the patches of `b` whose top-left pixel
/// is `origin` plus an offset in `0..span` on each axis, row by row (−1 where the patch
/// of `b` is flat); `None` when the template is flat. The AVX2 path leaves out (NaN)
/// what [`correlate`] reads only now and then: the sub-pixel step's grid (it reads 5 of
/// 9 scores), the first and last rows and a last column that would take a whole register
/// (parabola neighbours of a best score on the window's edge); [`zncc_one`] computes
/// those on demand. Every score given is the portable loop's, bit for bit.
pub(super) fn zncc_scores(template: &Template, b: &Plane, origin: (usize, usize), span: usize) -> Option<Vec<f32>> {
    #[cfg(target_arch = "x86_64")]
    if crate::runtime::simd::level() >= crate::runtime::simd::Level::Avx2 {
        // SAFETY: the level in force is one the CPU has.
        return unsafe { x86::zncc_grid_avx2(template, b, origin, span) };
    }
    if span <= NARROW_LANES {
        zncc_grid_narrow(template, b, origin, span)
    } else {
        zncc_grid(template, b, origin, span)
    }
}

/// The score of one patch of `b` (top-left pixel `origin`) against a template that is not
/// flat, as [`zncc_scores`] gives it.
pub(super) fn zncc_one(template: &Template, b: &Plane, origin: (usize, usize)) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if crate::runtime::simd::level() >= crate::runtime::simd::Level::Avx2 {
        // SAFETY: the level in force is one the CPU has.
        return unsafe { x86::zncc_one_avx2(template, b, origin) };
    }
    zncc_grid_lanes::<1>(template, b, origin, 1).map_or(-1.0, |one| one[0])
}

/// A frame-1 patch, with its part of every score computed once.
pub(super) struct Template {
    pixels: Vec<u8>,
    side: usize,
    /// Pixels: side².
    n: i64,
    /// Σt.
    sum: i64,
    /// n·Σt² − (Σt)²: zero for a flat template.
    centred: i64,
}

impl Template {
    /// Inlined into [`correlate`]'s builds, so that the sums vectorize at their width.
    #[inline(always)]
    pub(super) fn new(pixels: Vec<u8>, side: usize) -> Self {
        let n = pixels.len() as i64;
        // 32-bit sums, which vectorize: at most 33² · 255² < 2³².
        let sum = pixels.iter().map(|&v| v as u32).sum::<u32>() as i64;
        let energy = pixels.iter().map(|&v| v as u32 * v as u32).sum::<u32>() as i64;
        Self { pixels, side, n, sum, centred: n * energy - sum * sum }
    }
}

/// Which kernel `zncc_scores` runs at the SIMD level in force, for reports.
pub fn kernel_name() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    if crate::runtime::simd::level() >= crate::runtime::simd::Level::Avx2 {
        return "avx2 (vpmaddwd)";
    }
    "scalar"
}

/// The score from a patch's sums, shared by every kernel so they agree to the bit:
/// `(n·Σtb − Σt·Σb) / √((n·Σt² − (Σt)²)(n·Σb² − (Σb)²))`, −1 for a flat patch.
#[inline(always)]
fn zncc_from_sums(n: i64, t_sum: i64, t_centred: i64, sum: i64, energy: i64, cross: i64) -> f32 {
    let centred = n * energy - sum * sum;
    if centred > 0 {
        let numerator = n * cross - t_sum * sum;
        (numerator as f64 / ((t_centred as f64) * (centred as f64)).sqrt()) as f32
    } else {
        -1.0
    }
}

multiversion! {
    /// ZNCC of `template` (`side` × `side`) against every patch of `b` whose top-left
    /// pixel is `origin` plus an offset in `0..span` on each axis, row by row (−1 where
    /// the patch of `b` is flat); `None` when the template is flat. All `span` x-offsets
    /// of a row are accumulated together in fixed-width integer lanes, which the compiler
    /// vectorizes (32-bit lane products need SSE4.1 or wider, hence the versions).
    fn zncc_grid(template: &Template, b: &Plane, origin: (usize, usize), span: usize) -> Option<Vec<f32>> = zncc_grid_lanes::<LANES>;
}

multiversion! {
    /// [`zncc_grid`] for a `span` of at most [`NARROW_LANES`] (the sub-pixel step's
    /// 3 × 3), in as many lanes: a quarter of the work.
    fn zncc_grid_narrow(template: &Template, b: &Plane, origin: (usize, usize), span: usize) -> Option<Vec<f32>> = zncc_grid_lanes::<NARROW_LANES>;
}

/// Lanes of [`zncc_grid_narrow`].
const NARROW_LANES: usize = 4;

#[inline(always)]
fn zncc_grid_lanes<const LANES: usize>(
    template: &Template,
    b: &Plane,
    origin: (usize, usize),
    span: usize,
) -> Option<Vec<f32>> {
    debug_assert!(span <= LANES);
    let (n, t_sum, t_centred, side) = (template.n, template.sum, template.centred, template.side);
    let template = &template.pixels[..];
    if t_centred == 0 {
        return None;
    }
    // The region of `b` the patches cover, each row padded so that every lane reads.
    let (rows, width) = (span + side - 1, side - 1 + LANES);
    let mut region = vec![0u8; rows * width];
    for (y, out) in region.chunks_exact_mut(width).enumerate() {
        out[..span + side - 1].copy_from_slice(b.row(origin.0, origin.1 + y, span + side - 1));
    }
    // Per region row and x-offset: the sum and the energy of the `side` pixels from it.
    let mut row_sum = vec![[0i32; LANES]; rows];
    let mut row_energy = vec![[0i32; LANES]; rows];
    for (y, row) in region.chunks_exact(width).enumerate() {
        for j in 0..side {
            let seg: &[u8; LANES] = row[j..j + LANES].try_into().expect("padded row");
            for l in 0..LANES {
                let v = seg[l] as i32;
                row_sum[y][l] += v;
                row_energy[y][l] += v * v;
            }
        }
    }
    let mut scores = vec![-1.0f32; span * span];
    for oy in 0..span {
        let (mut cross, mut sum, mut energy) = ([0i32; LANES], [0i32; LANES], [0i32; LANES]);
        for k in 0..side {
            let row = &region[(oy + k) * width..(oy + k + 1) * width];
            for (j, &t) in template[k * side..(k + 1) * side].iter().enumerate() {
                let t = t as i16;
                for (c, &v) in cross.iter_mut().zip(&row[j..j + LANES]) {
                    // u8 × u8 fits 16 bits unsigned; the sum widens to 32.
                    *c += (t as u16).wrapping_mul(v as u16) as i32;
                }
            }
            for l in 0..LANES {
                sum[l] += row_sum[oy + k][l];
                energy[l] += row_energy[oy + k][l];
            }
        }
        for ox in 0..span {
            scores[oy * span + ox] =
                zncc_from_sums(n, t_sum, t_centred, sum[ox] as i64, energy[ox] as i64, cross[ox] as i64);
        }
    }
    Some(scores)
}

/// The AVX2 kernels of [`zncc_scores`] and [`zncc_one`].
///
/// The grid: for 8 x-offsets at once, the cross term of a patch row is a sum over pairs
/// of template columns (2q, 2q + 1): a register holds, for each offset, the two region
/// pixels those columns meet (16 zero-extended 16-bit lanes), and one `vpmaddwd` with the
/// template pair broadcast adds both products into the offset's 32-bit lane. The pair
/// registers of a region row are built once and serve every y-offset whose patch covers
/// that row, whose sums stay in machine registers (the y-offsets are a constant of each
/// build); the patch sums and energies come from the same registers.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{Plane, Template, zncc_from_sums};

    /// x-offsets per register.
    const LANES: usize = 8;

    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn zncc_grid_avx2(
        template: &Template,
        b: &Plane,
        origin: (usize, usize),
        span: usize,
    ) -> Option<Vec<f32>> {
        if template.centred == 0 {
            return None;
        }
        let mut scores = vec![f32::NAN; span * span];
        // The sub-pixel step reads its centre and 4 neighbours: left to `zncc_one`.
        if span <= 3 {
            return Some(scores);
        }
        // One build per width, so that the y-offsets' sums stay in machine registers.
        match span {
            5 => grid::<5, 3>(template, b, origin, &mut scores),
            7 => grid::<7, 5>(template, b, origin, &mut scores),
            9 => grid::<9, 7>(template, b, origin, &mut scores),
            11 => grid::<11, 9>(template, b, origin, &mut scores),
            13 => grid::<13, 11>(template, b, origin, &mut scores),
            15 => grid::<15, 13>(template, b, origin, &mut scores),
            _ => unreachable!("span {span}: search radii are at most {}", super::super::MAX_SEARCH_RADIUS),
        }
        Some(scores)
    }

    /// The scores of the `INNER` = `SPAN` − 2 inner rows of a `SPAN` × `SPAN` grid into
    /// `scores`. The first and last rows are only ever parabola neighbours (of a best
    /// score on the window's edge), and so is the last column, which is left out where it
    /// would be a register of its own: all left NaN.
    #[target_feature(enable = "avx2")]
    fn grid<const SPAN: usize, const INNER: usize>(
        template: &Template,
        b: &Plane,
        origin: (usize, usize),
        scores: &mut [f32],
    ) {
        let side = template.side;
        let pairs = side.div_ceil(2);
        // Template rows widened to 16 bits and padded to whole pairs, so that a pair is
        // one 32-bit word; an odd side's last pair is (t, 0), so the pixel past the
        // patch adds nothing.
        let mut template_pairs = vec![0u16; side * 2 * pairs];
        for (row, out) in template.pixels.chunks_exact(side).zip(template_pairs.chunks_exact_mut(2 * pairs)) {
            out.iter_mut().zip(row).for_each(|(o, &t)| *o = t as u16);
        }
        let rows = INNER + side - 1;
        let groups = SPAN / LANES + usize::from(SPAN % LANES > 1);
        // Region rows: every offset of a group, its patch and the pair's second pixel,
        // plus a 16-byte load's reach; zeros past what `b` has.
        let width = groups * LANES + 2 * pairs + 16;
        let available = (b.width - origin.0).min(SPAN + side);
        let mut region = vec![0u8; rows * width];
        for (y, out) in region.chunks_exact_mut(width).enumerate() {
            out[..available].copy_from_slice(b.row(origin.0, origin.1 + 1 + y, available));
        }
        let mask = if side % 2 == 1 { 0x0000_ffff } else { -1 };
        // Written in full by each group before it is read.
        let mut pair_registers: Vec<__m256i> = Vec::with_capacity(rows * pairs);
        let (mut row_sum, mut row_energy) = ([_mm256_setzero_si256(); 64], [_mm256_setzero_si256(); 64]);
        assert!(rows <= 64, "patches of at most 33 pixels");
        for group in 0..groups {
            let x0 = group * LANES;
            // SAFETY: every load reads 16 bytes from x0 + 2q + {0, 1} ≤ width − 16 of a
            // region row; the stores write the `rows · pairs` registers.
            unsafe {
                let ones = _mm256_set1_epi16(1);
                let keep_last = _mm256_set1_epi32(mask);
                let registers = pair_registers.as_mut_ptr();
                for y in 0..rows {
                    let row = region.as_ptr().add(y * width + x0);
                    let (mut sum, mut energy) = (_mm256_setzero_si256(), _mm256_setzero_si256());
                    for q in 0..pairs {
                        let here = _mm_loadu_si128(row.add(2 * q) as *const __m128i);
                        let next = _mm_loadu_si128(row.add(2 * q + 1) as *const __m128i);
                        // Lane pair l: the pixels at x0 + l + 2q and x0 + l + 2q + 1.
                        let mut pair = _mm256_cvtepu8_epi16(_mm_unpacklo_epi8(here, next));
                        registers.add(y * pairs + q).write(pair);
                        if q + 1 == pairs {
                            pair = _mm256_and_si256(pair, keep_last);
                        }
                        sum = _mm256_add_epi32(sum, _mm256_madd_epi16(pair, ones));
                        energy = _mm256_add_epi32(energy, _mm256_madd_epi16(pair, pair));
                    }
                    row_sum[y] = sum;
                    row_energy[y] = energy;
                }
                pair_registers.set_len(rows * pairs);
            }
            let mut cross = [_mm256_setzero_si256(); INNER];
            // SAFETY: the reads stay inside the `rows · pairs` registers (oy + k < rows)
            // and the `side · pairs` template pairs.
            unsafe {
                let registers = pair_registers.as_ptr();
                let weights = template_pairs.as_ptr();
                for k in 0..side {
                    for q in 0..pairs {
                        let weight =
                            _mm256_set1_epi32((weights.add(2 * (k * pairs + q)) as *const i32).read_unaligned());
                        let column = registers.add(k * pairs + q);
                        for (oy, c) in cross.iter_mut().enumerate() {
                            *c = _mm256_add_epi32(*c, _mm256_madd_epi16(*column.add(oy * pairs), weight));
                        }
                    }
                }
            }
            for (oy, c) in cross.iter().enumerate() {
                let (mut sum, mut energy) = (_mm256_setzero_si256(), _mm256_setzero_si256());
                for k in 0..side {
                    sum = _mm256_add_epi32(sum, row_sum[oy + k]);
                    energy = _mm256_add_epi32(energy, row_energy[oy + k]);
                }
                let (mut cv, mut sv, mut ev) = ([0i32; LANES], [0i32; LANES], [0i32; LANES]);
                // SAFETY: each store writes one register into an 8-lane array.
                unsafe {
                    _mm256_storeu_si256(cv.as_mut_ptr() as *mut __m256i, *c);
                    _mm256_storeu_si256(sv.as_mut_ptr() as *mut __m256i, sum);
                    _mm256_storeu_si256(ev.as_mut_ptr() as *mut __m256i, energy);
                }
                for l in 0..LANES.min(SPAN - x0) {
                    scores[(oy + 1) * SPAN + x0 + l] = zncc_from_sums(
                        template.n,
                        template.sum,
                        template.centred,
                        sv[l] as i64,
                        ev[l] as i64,
                        cv[l] as i64,
                    );
                }
            }
        }
    }

    /// One patch's score: 16 pixels of a row at a time in 16-bit lanes; a row's last
    /// pixels (under 16) by one more load that ends where the row does, its lanes that
    /// the loads before it covered masked off (rows under 16 pixels one by one).
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn zncc_one_avx2(template: &Template, b: &Plane, origin: (usize, usize)) -> f32 {
        let side = template.side;
        let full = side / 16 * 16;
        let ones = _mm256_set1_epi16(1);
        // 16-bit lanes at or past `16 − (side − full)` are the row's last pixels.
        let tail_from = (16 - (side - full)) as i16;
        let tail = _mm256_cmpgt_epi16(
            _mm256_setr_epi16(1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16),
            _mm256_set1_epi16(tail_from),
        );
        let tail_ones = _mm256_and_si256(tail, ones);
        let (mut cross_v, mut sum_v, mut energy_v) =
            (_mm256_setzero_si256(), _mm256_setzero_si256(), _mm256_setzero_si256());
        let (mut cross, mut sum, mut energy) = (0i64, 0i64, 0i64);
        for (k, t_row) in template.pixels.chunks_exact(side).enumerate() {
            let row = b.row(origin.0, origin.1 + k, side);
            for x in (0..full).step_by(16) {
                // SAFETY: 16 bytes from x < full ≤ side of both rows.
                unsafe {
                    let v = _mm256_cvtepu8_epi16(_mm_loadu_si128(row.as_ptr().add(x) as *const __m128i));
                    let t = _mm256_cvtepu8_epi16(_mm_loadu_si128(t_row.as_ptr().add(x) as *const __m128i));
                    cross_v = _mm256_add_epi32(cross_v, _mm256_madd_epi16(v, t));
                    sum_v = _mm256_add_epi32(sum_v, _mm256_madd_epi16(v, ones));
                    energy_v = _mm256_add_epi32(energy_v, _mm256_madd_epi16(v, v));
                }
            }
            if full == side {
                continue;
            }
            if full == 0 {
                for (&v, &t) in row.iter().zip(t_row) {
                    let (v, t) = (v as i64, t as i64);
                    (cross, sum, energy) = (cross + v * t, sum + v, energy + v * v);
                }
                continue;
            }
            // SAFETY: 16 bytes ending at the end (side ≥ 16) of both rows.
            unsafe {
                let v = _mm256_cvtepu8_epi16(_mm_loadu_si128(row.as_ptr().add(side - 16) as *const __m128i));
                let t = _mm256_cvtepu8_epi16(_mm_loadu_si128(t_row.as_ptr().add(side - 16) as *const __m128i));
                let v_tail = _mm256_and_si256(v, tail);
                cross_v = _mm256_add_epi32(cross_v, _mm256_madd_epi16(v_tail, t));
                sum_v = _mm256_add_epi32(sum_v, _mm256_madd_epi16(v, tail_ones));
                energy_v = _mm256_add_epi32(energy_v, _mm256_madd_epi16(v_tail, v));
            }
        }
        let lanes = |v: __m256i| {
            let mut out = [0i32; 8];
            // SAFETY: one register into an 8-lane array.
            unsafe { _mm256_storeu_si256(out.as_mut_ptr() as *mut __m256i, v) };
            out.iter().map(|&x| x as i64).sum::<i64>()
        };
        zncc_from_sums(
            template.n,
            template.sum,
            template.centred,
            sum + lanes(sum_v),
            energy + lanes(energy_v),
            cross + lanes(cross_v),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::refine::test_frames::sparse;
    use crate::features::refine::{PatchFrame, RefineParams, refine_point};

    /// Every score the vector kernel gives is the portable loop's, bit for bit, for
    /// every search width and patch size refinement uses (odd and even pair counts),
    /// and whole refinements agree at every SIMD level this CPU runs.
    #[test]
    fn the_vector_kernel_scores_as_the_portable_loop() {
        let mut rng = crate::rng::Rng::new(12);
        let frame = sparse(96, 80, (0.0, 0.0), 0.5, 3);
        let b = PatchFrame::from_gray(&frame).fine;
        let mut compared = 0;
        for side in [9, 17, 20, 33] {
            for span in [3, 5, 7, 9, 11, 13, 15] {
                let template: Vec<u8> = (0..side * side).map(|_| rng.below(256) as u8).collect();
                let origin =
                    (rng.below((96 - side - span) as u64) as usize, rng.below((80 - side - span) as u64) as usize);
                let prepared = Template::new(template.clone(), side);
                let reference = zncc_grid_lanes::<LANES>(&prepared, &b, origin, span).unwrap();
                for level in crate::runtime::simd::Level::all_supported() {
                    let got = crate::runtime::simd::with_level(level, || zncc_scores(&prepared, &b, origin, span))
                        .unwrap()
                        .unwrap();
                    for (k, (&g, &r)) in got.iter().zip(&reference).enumerate() {
                        // Left out only in the sub-pixel step's grid or as the last column
                        // of a width one past a register; then computed on its own.
                        let g = if g.is_nan() {
                            let (row, col) = (k / span, k % span);
                            let edge = row == 0 || row == span - 1 || (col == span - 1 && span % 8 == 1);
                            assert!(span <= 3 || edge, "{level}: score {k} of span {span} left out");
                            let origin = (origin.0 + k % span, origin.1 + k / span);
                            crate::runtime::simd::with_level(level, || zncc_one(&prepared, &b, origin)).unwrap()
                        } else {
                            g
                        };
                        assert_eq!(g.to_bits(), r.to_bits(), "{level}: side {side} span {span} score {k}");
                        compared += 1;
                    }
                }
            }
        }
        assert!(compared > 1000);
        let a = PatchFrame::from_gray(&sparse(160, 120, (0.0, 0.0), 0.4, 1));
        let b = PatchFrame::from_gray(&sparse(160, 120, (2.3, -1.6), 0.4, 2));
        let points: Vec<[f32; 2]> =
            (0..40).map(|_| [rng.range(5.0, 155.0) as f32, rng.range(5.0, 115.0) as f32]).collect();
        let run = |level| {
            crate::runtime::simd::with_level(level, || {
                points
                    .iter()
                    .map(|&p| refine_point(&a, p, &b, [p[0] + 2.0, p[1] - 1.0], &RefineParams::default()))
                    .collect::<Vec<_>>()
            })
            .unwrap()
        };
        let reference = run(crate::runtime::simd::Level::Scalar);
        for level in crate::runtime::simd::Level::all_supported() {
            assert_eq!(run(level), reference, "{level}");
        }
        eprintln!("refinement compared at: {:?}", crate::runtime::simd::Level::all_supported().collect::<Vec<_>>());
    }
}
