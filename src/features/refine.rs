//! Match refinement: each match's frame-2 point moves to where the frame-1 patch around
//! its keypoint correlates best (zero-mean normalized cross-correlation, ZNCC) within a
//! small search window, to a sub-pixel position by a parabola through the peak.
//!
//! Why: on event frames a detector finds a structure again only to within a few pixels —
//! the events a corner fires depend on how it moves — while the patches of the two
//! Tencode frames still line up to a fraction of a pixel. On the evaluation scenes this
//! halves the homography's corner error for every method (see models/README.md).
//!
//! Frames are quantized to 8 bits once ([`PatchFrame`]), so that a candidate position
//! costs one integer pass over the patch, which the compiler vectorizes.

use crate::encode::GrayFrame;
use crate::simd::multiversion;

/// Refinement settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RefineParams {
    /// Half the side of the compared patches, pixels (a patch is `2r + 1` square).
    pub patch_radius: usize,
    /// Farthest the point may move along each axis, whole pixels (plus the sub-pixel
    /// step); at most [`MAX_SEARCH_RADIUS`].
    pub search_radius: usize,
}

impl Default for RefineParams {
    /// 17×17 patches, ±4 px: chosen on the selection textures (models/README.md).
    fn default() -> Self {
        Self { patch_radius: 8, search_radius: 4 }
    }
}

/// A frame quantized to 8 bits for patch correlation.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PatchFrame {
    width: usize,
    height: usize,
    values: Vec<u8>,
}

impl PatchFrame {
    /// `frame`'s values in [0, 1] as 0..=255.
    pub fn from_gray(frame: &GrayFrame) -> Self {
        let values = frame.data.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
        Self { width: frame.width, height: frame.height, values }
    }

    /// The `side` values of row `y` from column `x`.
    fn row(&self, x: usize, y: usize, side: usize) -> &[u8] {
        &self.values[y * self.width + x..y * self.width + x + side]
    }

    /// How many pixels the frame extends past integer pixel (x, y) on its nearest side
    /// (negative outside): the largest radius of a patch around it that fits.
    fn room(&self, x: isize, y: isize) -> isize {
        x.min(y).min(self.width as isize - 1 - x).min(self.height as isize - 1 - y)
    }
}

/// Where the point went, and how well the patches agree there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Refined {
    /// The refined position in frame 2, pixels.
    pub x: f32,
    /// The refined position in frame 2, pixels.
    pub y: f32,
    /// ZNCC of the two patches at the best whole-pixel position, in [−1, 1].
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
/// best; `None` when the template is flat or not even a [`MIN_PATCH_RADIUS`] patch with
/// a ±1 px window fits in the frames. Near a border the patch, then the window, shrink
/// to fit. When nothing in the window correlates positively the answer is `guess`
/// itself with that (non-positive) peak: a sign the match is wrong.
pub fn refine_point(
    a: &PatchFrame,
    at: [f32; 2],
    b: &PatchFrame,
    guess: [f32; 2],
    params: &RefineParams,
) -> Option<Refined> {
    let (ax, ay) = (at[0].round() as isize, at[1].round() as isize);
    let (gx, gy) = (guess[0].round() as isize, guess[1].round() as isize);
    // The window reaches one pixel past the search radius, for the parabola: a patch of
    // radius r searched ±s needs r + s + 1 pixels of frame 2 around the guess.
    let room_b = b.room(gx, gy);
    let r = (params.patch_radius as isize).min(a.room(ax, ay)).min(room_b - 2);
    if r < MIN_PATCH_RADIUS.min(params.patch_radius) as isize {
        return None;
    }
    let s = (params.search_radius.min(MAX_SEARCH_RADIUS) as isize).min(room_b - r - 1);
    let r = r as usize;
    let side = 2 * r + 1;
    let mut template = Vec::with_capacity(side * side);
    for y in ay as usize - r..=ay as usize + r {
        template.extend_from_slice(a.row(ax as usize - r, y, side));
    }
    let span = 2 * s as usize + 3;
    let origin = ((gx - s - 1) as usize - r, (gy - s - 1) as usize - r);
    let scores = zncc_grid(&template, b, origin, side, span)?;
    let score = |ox: isize, oy: isize| scores[(oy + s + 1) as usize * span + (ox + s + 1) as usize];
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
    let dx = step(score(bx - 1, by), score(bx + 1, by));
    let dy = step(score(bx, by - 1), score(bx, by + 1));
    Some(Refined { x: (gx + bx) as f32 + dx, y: (gy + by) as f32 + dy, zncc: peak })
}

multiversion! {
    /// ZNCC of `template` (`side` × `side`) against every patch of `b` whose top-left
    /// pixel is `origin` plus an offset in `0..span` on each axis, row by row (−1 where
    /// the patch of `b` is flat); `None` when the template is flat. All `span` x-offsets
    /// of a row are accumulated together in fixed-width integer lanes, which the compiler
    /// vectorizes (32-bit lane products need SSE4.1 or wider, hence the versions).
    fn zncc_grid(template: &[u8], b: &PatchFrame, origin: (usize, usize), side: usize, span: usize) -> Option<Vec<f32>> = zncc_grid_impl;
}

#[inline(always)]
fn zncc_grid_impl(
    template: &[u8],
    b: &PatchFrame,
    origin: (usize, usize),
    side: usize,
    span: usize,
) -> Option<Vec<f32>> {
    debug_assert!(span <= LANES);
    let n = (side * side) as i64;
    let t_sum: i64 = template.iter().map(|&v| v as i64).sum();
    let t_energy: i64 = template.iter().map(|&v| (v as i64) * (v as i64)).sum();
    let t_centred = n * t_energy - t_sum * t_sum;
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
            let (sum, energy, cross) = (sum[ox] as i64, energy[ox] as i64, cross[ox] as i64);
            let centred = n * energy - sum * sum;
            if centred > 0 {
                let numerator = n * cross - t_sum * sum;
                scores[oy * span + ox] = (numerator as f64 / ((t_centred as f64) * (centred as f64)).sqrt()) as f32;
            }
        }
    }
    Some(scores)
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
        let got = refine_point(&a, [40.0, 30.0], &b, [44.0, 27.0], &params).unwrap();
        assert!((got.x - 42.3).abs() < 0.2 && (got.y - 28.4).abs() < 0.2, "{got:?}");
        assert!(got.zncc > 0.95);
    }

    #[test]
    fn stays_inside_the_search_window_and_refuses_patches_past_the_frame() {
        let a = PatchFrame::from_gray(&texture(80, 60, (0.0, 0.0)));
        let b = PatchFrame::from_gray(&texture(80, 60, (0.0, 0.0)));
        let params = RefineParams { patch_radius: 4, search_radius: 2 };
        // The parabola through an asymmetric peak is off by a fraction of a pixel.
        let got = refine_point(&a, [40.0, 30.0], &b, [40.0, 30.0], &params).unwrap();
        assert!((got.x - 40.0).abs() < 0.2 && (got.y - 30.0).abs() < 0.2 && got.zncc > 0.999, "{got:?}");
        // The true position is 6 px away: the answer stays within 2.5 px of the guess.
        let far = refine_point(&a, [40.0, 30.0], &b, [46.0, 30.0], &params);
        assert!(far.is_none_or(|r| (r.x - 46.0).abs() <= 2.5 && (r.y - 30.0).abs() <= 2.5), "{far:?}");
        assert_eq!(refine_point(&a, [2.0, 30.0], &b, [40.0, 30.0], &params), None);
        assert_eq!(refine_point(&a, [40.0, 30.0], &b, [40.0, 57.0], &params), None);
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

    #[test]
    fn a_flat_template_is_not_refined() {
        let flat = PatchFrame::from_gray(&GrayFrame::zeros(SensorSize::new(40, 40)));
        let b = PatchFrame::from_gray(&texture(40, 40, (0.0, 0.0)));
        assert_eq!(refine_point(&flat, [20.0, 20.0], &b, [20.0, 20.0], &RefineParams::default()), None);
    }
}
