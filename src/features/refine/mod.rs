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

mod plane;
mod warp;
mod zncc;

pub use plane::PatchFrame;
pub use zncc::kernel_name;

use crate::runtime::simd::multiversion;
use plane::Plane;
use zncc::{Template, zncc_one, zncc_scores};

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

/// Frames the refinement tests of this module and its kernels share.
#[cfg(test)]
pub(crate) mod test_frames {
    use crate::encode::GrayFrame;
    use crate::events::SensorSize;

    /// A smooth, textured frame: blobs whose sampled values vary at sub-pixel shifts.
    pub(crate) fn texture(width: usize, height: usize, shift: (f32, f32)) -> GrayFrame {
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

    /// A sparse frame as 10 ms of events make it: each pixel of a fixed random pattern's
    /// bright structures fires with probability `p`, independently per frame.
    pub(crate) fn sparse(width: usize, height: usize, shift: (f32, f32), p: f32, seed: u64) -> GrayFrame {
        let mut rng = crate::rng::Rng::new(seed);
        let mut frame = texture(width, height, shift);
        for v in frame.data.iter_mut() {
            *v = if *v > 0.6 && (rng.unit() as f32) < p { 0.8 } else { 0.0 };
        }
        frame
    }
}

#[cfg(test)]
mod tests {
    use super::test_frames::{sparse, texture};
    use super::*;
    use crate::encode::GrayFrame;
    use crate::events::SensorSize;
    use crate::geometry::Homography;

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
