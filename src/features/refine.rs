//! Match refinement: each match's frame-2 point moves to where the frame-1 patch around
//! its keypoint correlates best (zero-mean normalized cross-correlation, ZNCC), coarse to
//! fine: a search at half resolution, then a sub-pixel step (a parabola through the
//! peak) at full resolution around its answer.
//!
//! Why: on event frames a detector finds a structure again only to within a few pixels —
//! the events a corner fires depend on how it moves — while the patches of the two
//! Tencode frames still line up. Why coarse to fine: a 10 ms Tencode frame is a sparse,
//! random sample of its structures' events (two frames of the same edge share few
//! pixels), so the correlation of small full-resolution patches peaks pixels away from
//! the truth on one match in six; a smoothed half-resolution frame turns the samples
//! into the structures' density, and a patch four times the area averages over more of
//! it. On the selection textures this raised match precision by 0.13 / 0.11 / 0.10 at
//! 25 / 50 / 100 ms over a 17×17 full-resolution search (models/README.md).
//!
//! Frames are quantized to 8 bits once ([`PatchFrame`]), so that a candidate position
//! costs one integer pass over the patch, which the compiler vectorizes.

use crate::encode::GrayFrame;
use crate::geometry::Homography;
use crate::simd::multiversion;

/// Refinement settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RefineParams {
    /// Half the side of the compared patches, in pixels of the level compared (a patch
    /// is `2r + 1` square; at half resolution it covers twice the side of the frame).
    pub patch_radius: usize,
    /// Farthest the point may move along each axis at half resolution, whole half-
    /// resolution pixels (so twice that in frame pixels, plus the sub-pixel steps); at
    /// most [`MAX_SEARCH_RADIUS`].
    pub search_radius: usize,
}

impl Default for RefineParams {
    /// 33×33 patches, ±3 half-resolution pixels (±6 px): chosen on the selection
    /// textures (models/README.md).
    fn default() -> Self {
        Self { patch_radius: 16, search_radius: 3 }
    }
}

/// One resolution of a frame, quantized to 8 bits.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Plane {
    width: usize,
    height: usize,
    values: Vec<u8>,
}

impl Plane {
    /// `values` in [0, 1] as 0..=255.
    #[inline(always)]
    fn quantize(width: usize, height: usize, values: &[f32]) -> Self {
        let values = values.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
        Self { width, height, values }
    }

    /// The `side` values of row `y` from column `x`.
    fn row(&self, x: usize, y: usize, side: usize) -> &[u8] {
        &self.values[y * self.width + x..y * self.width + x + side]
    }

    /// The plane resampled: output pixel q takes the bilinear value at `back(q)` (0
    /// outside the plane).
    fn warped(&self, back: &Homography) -> Plane {
        let (w, h) = (self.width, self.height);
        let mut values = vec![0u8; w * h];
        let m = back.0;
        for y in 0..h {
            let yf = y as f64;
            // The numerators and denominator are linear along a row.
            let (mut u, mut v, mut d) = (m[0][1] * yf + m[0][2], m[1][1] * yf + m[1][2], m[2][1] * yf + m[2][2]);
            for out in &mut values[y * w..(y + 1) * w] {
                if d > 1e-12 {
                    let (sx, sy) = (u / d, v / d);
                    if sx >= 0.0 && sy >= 0.0 && sx <= (w - 1) as f64 && sy <= (h - 1) as f64 {
                        let (x0, y0) = (sx as usize, sy as usize);
                        let (fx, fy) = ((sx - x0 as f64) as f32, (sy - y0 as f64) as f32);
                        // On the last column or row the far neighbour is the pixel itself.
                        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
                        let at = |dx: usize, dy: usize| self.values[[y0, y1][dy] * w + [x0, x1][dx]] as f32;
                        let top = at(0, 0) + fx * (at(1, 0) - at(0, 0));
                        let bottom = at(0, 1) + fx * (at(1, 1) - at(0, 1));
                        *out = (top + fy * (bottom - top)).round() as u8;
                    }
                }
                (u, v, d) = (u + m[0][0], v + m[1][0], d + m[2][0]);
            }
        }
        Plane { width: w, height: h, values }
    }

    /// How many pixels the plane extends past integer pixel (x, y) on its nearest side
    /// (negative outside): the largest radius of a patch around it that fits.
    fn room(&self, x: isize, y: isize) -> isize {
        x.min(y).min(self.width as isize - 1 - x).min(self.height as isize - 1 - y)
    }
}

/// A frame prepared for patch correlation: its pixels, and a half-resolution copy
/// smoothed by a 5-tap binomial (σ = 1 px) before 2×2 averaging.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PatchFrame {
    fine: Plane,
    coarse: Plane,
}

impl PatchFrame {
    /// Both levels of `frame` (values in [0, 1]).
    pub fn from_gray(frame: &GrayFrame) -> Self {
        patch_levels(frame)
    }

    /// This frame as a later frame would see it if `motion` (this frame's pixels to the
    /// later one's) were exact: each level resampled (bilinear; 0 where this frame saw
    /// nothing). Refining a match from the warped frame at `motion(p)` instead of from
    /// this one at `p` lines the patches up under zoom and rotation, which otherwise
    /// decorrelate them: at 11 % zoom a 33-pixel patch at half resolution is off by 7 px
    /// at its edge. `None` when the motion cannot be inverted.
    pub fn warped(&self, motion: &Homography) -> Option<PatchFrame> {
        let back = motion.inverse()?;
        // Half-resolution pixel i is full-resolution 2i + 0.5: the same map on that grid.
        let half = Homography([[2.0, 0.0, 0.5], [0.0, 2.0, 0.5], [0.0, 0.0, 1.0]]);
        let coarse_back = half.inverse()?.compose(&back).compose(&half);
        Some(PatchFrame { fine: self.fine.warped(&back), coarse: self.coarse.warped(&coarse_back) })
    }
}

multiversion! {
    /// [`PatchFrame::from_gray`], built per vector width: rounding vectorizes from
    /// SSE4.1 on.
    fn patch_levels(frame: &GrayFrame) -> PatchFrame = patch_levels_impl;
}

#[inline(always)]
fn patch_levels_impl(frame: &GrayFrame) -> PatchFrame {
    let (w, h) = (frame.width, frame.height);
    if w == 0 || h == 0 {
        let empty = Plane { width: 0, height: 0, values: Vec::new() };
        return PatchFrame { fine: empty.clone(), coarse: empty };
    }
    const BINOMIAL: [f32; 5] = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];
    let smooth = crate::filter::separable_blur(&frame.data, w, h, &BINOMIAL);
    let (cw, ch) = (w / 2, h / 2);
    let mut half = vec![0.0f32; cw * ch];
    for y in 0..ch {
        let (top, bottom) = (&smooth[2 * y * w..], &smooth[(2 * y + 1) * w..]);
        for x in 0..cw {
            half[y * cw + x] = 0.25 * (top[2 * x] + top[2 * x + 1] + bottom[2 * x] + bottom[2 * x + 1]);
        }
    }
    PatchFrame { fine: Plane::quantize(w, h, &frame.data), coarse: Plane::quantize(cw, ch, &half) }
}

/// Where the point went, and how well the patches agree there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Refined {
    /// The refined position in frame 2, pixels.
    pub x: f32,
    /// The refined position in frame 2, pixels.
    pub y: f32,
    /// ZNCC of the two patches at the answer's whole pixel, in [−1, 1].
    pub zncc: f32,
}

/// x-offsets scored together: the search window, plus one pixel each side for the
/// parabola, is at most this wide (so `search_radius` ≤ [`MAX_SEARCH_RADIUS`]).
const LANES: usize = 16;

/// Largest [`RefineParams::search_radius`].
pub const MAX_SEARCH_RADIUS: usize = (LANES - 3) / 2;

/// Smallest patch radius refinement works with: near a frame's border the patch and the
/// search window shrink to what fits, down to this and a ±1 px window.
pub const MIN_PATCH_RADIUS: usize = 4;

/// The position near `guess` in `b` whose patch matches the patch of `a` around `at`
/// best: searched at half resolution, then stepped to sub-pixel at full resolution.
/// Where the half-resolution patch does not fit (near a border), the search runs at full
/// resolution over the same distance. `None` when the template is flat or not even a
/// [`MIN_PATCH_RADIUS`] patch with a ±1 px window fits in the frames. When nothing in
/// the window correlates positively the answer is `guess` itself with that
/// (non-positive) peak: a sign the match is wrong.
pub fn refine_point(
    a: &PatchFrame,
    at: [f32; 2],
    b: &PatchFrame,
    guess: [f32; 2],
    params: &RefineParams,
) -> Option<Refined> {
    // Half-resolution pixel i averages full-resolution pixels 2i and 2i + 1.
    let down = |p: [f32; 2]| [(p[0] - 0.5) / 2.0, (p[1] - 0.5) / 2.0];
    let search = params.search_radius.min(MAX_SEARCH_RADIUS);
    let start = match correlate(&a.coarse, down(at), &b.coarse, down(guess), params.patch_radius, search) {
        Some(r) if r.zncc <= 0.0 => return Some(Refined { x: guess[0], y: guess[1], zncc: r.zncc }),
        Some(r) => Refined { x: 2.0 * r.x + 0.5, y: 2.0 * r.y + 0.5, zncc: r.zncc },
        None => {
            let search = (2 * search).min(MAX_SEARCH_RADIUS);
            return correlate(&a.fine, at, &b.fine, guess, params.patch_radius, search);
        }
    };
    Some(correlate(&a.fine, at, &b.fine, [start.x, start.y], params.patch_radius, 0).unwrap_or(start))
}

multiversion! {
    /// The whole-pixel offset within ±`search` of `guess` where `b`'s patch correlates
    /// best with `a`'s around `at`, stepped to sub-pixel by a parabola through the
    /// neighbours; near a border the patch, then the window, shrink to fit. Built per
    /// vector width for the template's copy and sums.
    fn correlate(a: &Plane, at: [f32; 2], b: &Plane, guess: [f32; 2], patch_radius: usize, search: usize) -> Option<Refined> = correlate_impl;
}

#[inline(always)]
fn correlate_impl(
    a: &Plane,
    at: [f32; 2],
    b: &Plane,
    guess: [f32; 2],
    patch_radius: usize,
    search: usize,
) -> Option<Refined> {
    let (ax, ay) = (at[0].round() as isize, at[1].round() as isize);
    // The template is centred on the whole pixel nearest `at`, a remainder away from the
    // point; the search is centred where that pixel should be, the remainder away from
    // the guess (else a half-pixel remainder would put the true offset past the
    // sub-pixel step's ±1 reach).
    let remainder = [at[0] - ax as f32, at[1] - ay as f32];
    let (gx, gy) = ((guess[0] - remainder[0]).round() as isize, (guess[1] - remainder[1]).round() as isize);
    // The window reaches one pixel past the search radius, for the parabola: a patch of
    // radius r searched ±s needs r + s + 1 pixels of frame 2 around the guess.
    let room_b = b.room(gx, gy);
    let r = (patch_radius as isize).min(a.room(ax, ay)).min(room_b - 1 - (search as isize).min(1));
    if r < MIN_PATCH_RADIUS.min(patch_radius) as isize {
        return None;
    }
    let s = (search as isize).min(room_b - r - 1);
    let r = r as usize;
    let side = 2 * r + 1;
    let mut pixels = Vec::with_capacity(side * side);
    for y in ay as usize - r..=ay as usize + r {
        pixels.extend_from_slice(a.row(ax as usize - r, y, side));
    }
    let template = Template::new(pixels, side);
    let span = 2 * s as usize + 3;
    let origin = ((gx - s - 1) as usize - r, (gy - s - 1) as usize - r);
    let mut scores = zncc_scores(&template, b, origin, span)?;
    // A score the grid left out (NaN) is computed on its own, once.
    let mut score = |ox: isize, oy: isize| {
        let (col, row) = ((ox + s + 1) as usize, (oy + s + 1) as usize);
        let v = &mut scores[row * span + col];
        if v.is_nan() {
            *v = zncc_one(&template, b, (origin.0 + col, origin.1 + row));
        }
        *v
    };
    // The best whole-pixel offset; ties go to the one nearest the guess, then raster order.
    let mut best = (0, 0, score(0, 0));
    for oy in -s..=s {
        for ox in -s..=s {
            let v = score(ox, oy);
            let nearer = ox * ox + oy * oy < best.0 * best.0 + best.1 * best.1;
            if v > best.2 || (v == best.2 && nearer) {
                best = (ox, oy, v);
            }
        }
    }
    let (bx, by, peak) = best;
    if peak <= 0.0 {
        return Some(Refined { x: guess[0], y: guess[1], zncc: peak });
    }
    let step = |low: f32, high: f32| {
        let curvature = low - 2.0 * peak + high;
        if curvature < 0.0 { (0.5 * (low - high) / curvature).clamp(-0.5, 0.5) } else { 0.0 }
    };
    // Where the template's centre landed, plus the remainder: the point.
    let dx = step(score(bx - 1, by), score(bx + 1, by)) + remainder[0];
    let dy = step(score(bx, by - 1), score(bx, by + 1)) + remainder[1];
    Some(Refined { x: (gx + bx) as f32 + dx, y: (gy + by) as f32 + dy, zncc: peak })
}

/// ZNCC of `template` (`side` × `side`) against the patches of `b` whose top-left pixel
/// is `origin` plus an offset in `0..span` on each axis, row by row (−1 where the patch
/// of `b` is flat); `None` when the template is flat. The AVX2 path leaves out (NaN)
/// what [`correlate`] reads only now and then: the sub-pixel step's grid (it reads 5 of
/// 9 scores), the first and last rows and a last column that would take a whole register
/// (parabola neighbours of a best score on the window's edge); [`zncc_one`] computes
/// those on demand. Every score given is the portable loop's, bit for bit.
fn zncc_scores(template: &Template, b: &Plane, origin: (usize, usize), span: usize) -> Option<Vec<f32>> {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::level() >= crate::simd::Level::Avx2 {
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
fn zncc_one(template: &Template, b: &Plane, origin: (usize, usize)) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::level() >= crate::simd::Level::Avx2 {
        // SAFETY: the level in force is one the CPU has.
        return unsafe { x86::zncc_one_avx2(template, b, origin) };
    }
    zncc_grid_lanes::<1>(template, b, origin, 1).map_or(-1.0, |one| one[0])
}

/// A frame-1 patch, with its part of every score computed once.
struct Template {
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
    fn new(pixels: Vec<u8>, side: usize) -> Self {
        let n = pixels.len() as i64;
        // 32-bit sums, which vectorize: at most 33² · 255² < 2³².
        let sum = pixels.iter().map(|&v| v as u32).sum::<u32>() as i64;
        let energy = pixels.iter().map(|&v| v as u32 * v as u32).sum::<u32>() as i64;
        Self { pixels, side, n, sum, centred: n * energy - sum * sum }
    }
}

/// Which kernel [`zncc_scores`] runs at the SIMD level in force, for reports.
pub fn kernel_name() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::level() >= crate::simd::Level::Avx2 {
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
            _ => unreachable!("span {span}: search radii are at most {}", super::MAX_SEARCH_RADIUS),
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
    use crate::events::SensorSize;

    /// A smooth, textured frame: blobs whose sampled values vary at sub-pixel shifts.
    fn texture(width: usize, height: usize, shift: (f32, f32)) -> GrayFrame {
        let mut frame = GrayFrame::zeros(SensorSize::new(width as u16, height as u16));
        for y in 0..height {
            for x in 0..width {
                let (u, v) = (x as f32 - shift.0, y as f32 - shift.1);
                let value = 0.5 + 0.25 * (u * 0.31).sin() * (v * 0.23).cos() + 0.2 * ((u + 2.0 * v) * 0.17).sin();
                frame.data[y * width + x] = value;
            }
        }
        frame
    }

    #[test]
    fn finds_a_sub_pixel_shift_from_a_guess_pixels_away() {
        let a = PatchFrame::from_gray(&texture(80, 60, (0.0, 0.0)));
        let b = PatchFrame::from_gray(&texture(80, 60, (2.3, -1.6)));
        let params = RefineParams::default();
        // The point at (40, 30) in frame 1 is at (42.3, 28.4) in frame 2; guess 3 px off.
        // To a few tenths of a pixel: the full-resolution step moves at most half a pixel
        // from the whole pixel nearest the half-resolution answer.
        let got = refine_point(&a, [40.0, 30.0], &b, [44.0, 27.0], &params).unwrap();
        assert!((got.x - 42.3).abs() < 0.3 && (got.y - 28.4).abs() < 0.3, "{got:?}");
        assert!(got.zncc > 0.95);
    }

    #[test]
    fn stays_inside_the_search_window_and_refuses_patches_past_the_frame() {
        let a = PatchFrame::from_gray(&texture(80, 60, (0.0, 0.0)));
        let b = PatchFrame::from_gray(&texture(80, 60, (0.0, 0.0)));
        let params = RefineParams { patch_radius: 4, search_radius: 1 };
        // The parabola through an asymmetric peak is off by a fraction of a pixel.
        let got = refine_point(&a, [40.0, 30.0], &b, [40.0, 30.0], &params).unwrap();
        assert!((got.x - 40.0).abs() < 0.2 && (got.y - 30.0).abs() < 0.2 && got.zncc > 0.999, "{got:?}");
        // The true position is 6 px away: ±1 half-resolution pixel, its half-pixel step
        // and the full-resolution half-pixel step reach 3.5 px from the guess at most.
        let far = refine_point(&a, [40.0, 30.0], &b, [46.0, 30.0], &params);
        assert!(far.is_none_or(|r| (r.x - 46.0).abs() <= 3.5 && (r.y - 30.0).abs() <= 3.5), "{far:?}");
        assert_eq!(refine_point(&a, [2.0, 30.0], &b, [40.0, 30.0], &params), None);
        assert_eq!(refine_point(&a, [40.0, 30.0], &b, [40.0, 57.0], &params), None);
    }

    #[test]
    fn the_half_resolution_search_reaches_twice_as_far() {
        let a = PatchFrame::from_gray(&texture(120, 90, (0.0, 0.0)));
        let b = PatchFrame::from_gray(&texture(120, 90, (-4.6, 3.2)));
        // (60, 45) is at (55.4, 48.2); the guess is 5.6 px off along x, past a ±4 px
        // full-resolution search but within ±3 half-resolution pixels.
        let got = refine_point(&a, [60.0, 45.0], &b, [61.0, 47.0], &RefineParams::default()).unwrap();
        assert!((got.x - 55.4).abs() < 0.45 && (got.y - 48.2).abs() < 0.45, "{got:?}");
    }

    /// A sparse frame as 10 ms of events make it: each pixel of a fixed random pattern's
    /// bright structures fires with probability `p`, independently per frame.
    fn sparse(width: usize, height: usize, shift: (f32, f32), p: f32, seed: u64) -> GrayFrame {
        let mut rng = crate::rng::Rng::new(seed);
        let mut frame = texture(width, height, shift);
        for v in frame.data.iter_mut() {
            *v = if *v > 0.6 && (rng.unit() as f32) < p { 0.8 } else { 0.0 };
        }
        frame
    }

    #[test]
    fn on_sparse_event_like_frames_the_shift_is_found_to_a_pixel() {
        let a = PatchFrame::from_gray(&sparse(160, 120, (0.0, 0.0), 0.4, 1));
        let b = PatchFrame::from_gray(&sparse(160, 120, (2.3, -1.6), 0.4, 2));
        let mut within_1px = 0;
        let points: Vec<(f32, f32)> =
            (0..5).flat_map(|i| (0..4).map(move |j| (40.0 + 20.0 * i as f32, 30.0 + 20.0 * j as f32))).collect();
        for &(x, y) in &points {
            let got = refine_point(&a, [x, y], &b, [x, y], &RefineParams::default()).unwrap();
            within_1px += (((got.x - x - 2.3).powi(2) + (got.y - y + 1.6).powi(2)).sqrt() < 1.0) as usize;
        }
        // A 17×17 search at full resolution alone (the refinement before this one) finds
        // 11 of these 20 to within a pixel.
        assert!(within_1px >= 17, "{within_1px} of {}", points.len());
    }

    #[test]
    fn near_a_border_the_patch_and_window_shrink_to_fit() {
        let a = PatchFrame::from_gray(&texture(80, 60, (0.0, 0.0)));
        let b = PatchFrame::from_gray(&texture(80, 60, (2.3, -1.6)));
        // (40, 7) is at (42.3, 5.4) in frame 2; from a guess 6 px from the top edge only a
        // 9×9 patch searched ±1 px fits (the parabola on it is good to a few tenths).
        let got = refine_point(&a, [40.0, 7.0], &b, [43.0, 6.0], &RefineParams::default()).unwrap();
        assert!((got.x - 42.3).abs() < 0.4 && (got.y - 5.4).abs() < 0.4, "{got:?}");
        // 4 px from the edge not even that fits.
        assert_eq!(refine_point(&a, [40.0, 7.0], &b, [43.0, 4.0], &RefineParams::default()), None);
    }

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
                for level in crate::simd::Level::all_supported() {
                    let got =
                        crate::simd::with_level(level, || zncc_scores(&prepared, &b, origin, span)).unwrap().unwrap();
                    for (k, (&g, &r)) in got.iter().zip(&reference).enumerate() {
                        // Left out only in the sub-pixel step's grid or as the last column
                        // of a width one past a register; then computed on its own.
                        let g = if g.is_nan() {
                            let (row, col) = (k / span, k % span);
                            let edge = row == 0 || row == span - 1 || (col == span - 1 && span % 8 == 1);
                            assert!(span <= 3 || edge, "{level}: score {k} of span {span} left out");
                            let origin = (origin.0 + k % span, origin.1 + k / span);
                            crate::simd::with_level(level, || zncc_one(&prepared, &b, origin)).unwrap()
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
            crate::simd::with_level(level, || {
                points
                    .iter()
                    .map(|&p| refine_point(&a, p, &b, [p[0] + 2.0, p[1] - 1.0], &RefineParams::default()))
                    .collect::<Vec<_>>()
            })
            .unwrap()
        };
        let reference = run(crate::simd::Level::Scalar);
        for level in crate::simd::Level::all_supported() {
            assert_eq!(run(level), reference, "{level}");
        }
        eprintln!("refinement compared at: {:?}", crate::simd::Level::all_supported().collect::<Vec<_>>());
    }

    #[test]
    fn from_the_warped_frame_a_match_is_refined_across_a_zoom() {
        // Frame 2 is frame 1 zoomed by 1.15 about (60, 45): (70, 55) moves to
        // (71.5, 56.5). Guess 2 px off.
        let (w, h, zoom) = (120usize, 90usize, 1.15);
        let a = PatchFrame::from_gray(&texture(w, h, (0.0, 0.0)));
        let mut zoomed = GrayFrame::zeros(SensorSize::new(w as u16, h as u16));
        for y in 0..h {
            for x in 0..w {
                let (u, v) = ((x as f32 - 60.0) / zoom as f32 + 60.0, (y as f32 - 45.0) / zoom as f32 + 45.0);
                zoomed.data[y * w + x] =
                    0.5 + 0.25 * (u * 0.31).sin() * (v * 0.23).cos() + 0.2 * ((u + 2.0 * v) * 0.17).sin();
            }
        }
        let b = PatchFrame::from_gray(&zoomed);
        let motion = Homography([[zoom, 0.0, 60.0 * (1.0 - zoom)], [0.0, zoom, 45.0 * (1.0 - zoom)], [0.0, 0.0, 1.0]]);
        let warped = a.warped(&motion).unwrap();
        let params = RefineParams::default();
        let (at, guess) = ([70.0f32, 55.0f32], [73.0, 58.0]);
        let (px, py) = motion.apply(at[0] as f64, at[1] as f64).unwrap();
        let shaped = refine_point(&warped, [px as f32, py as f32], &b, guess, &params).unwrap();
        let plain = refine_point(&a, at, &b, guess, &params).unwrap();
        assert!((shaped.x - 71.5).abs() < 0.3 && (shaped.y - 56.5).abs() < 0.3, "{shaped:?}");
        // On this smooth texture the plain patch finds the point too, at a lower peak.
        assert!(shaped.zncc > 0.95 && shaped.zncc > plain.zncc + 0.05, "warped {shaped:?}, plain {plain:?}");
        // The identity warp is the frame itself.
        assert_eq!(a.warped(&Homography([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])), Some(a.clone()));
    }

    #[test]
    fn a_flat_template_is_not_refined() {
        let flat = PatchFrame::from_gray(&GrayFrame::zeros(SensorSize::new(40, 40)));
        let b = PatchFrame::from_gray(&texture(40, 40, (0.0, 0.0)));
        assert_eq!(refine_point(&flat, [20.0, 20.0], &b, [20.0, 20.0], &RefineParams::default()), None);
    }
}
