//! The frames refinement compares: each Tencode frame quantized to 8 bits at full and at
//! half resolution ([`PatchFrame`]), and warped by a predicted motion.

use crate::encode::GrayFrame;
use crate::geometry::Homography;
use crate::runtime::simd::multiversion;

/// One resolution of a frame, quantized to 8 bits.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) struct Plane {
    pub(super) width: usize,
    pub(super) height: usize,
    pub(super) values: Vec<u8>,
}

impl Plane {
    /// `values` in [0, 1] as 0..=255.
    #[inline(always)]
    fn quantize(width: usize, height: usize, values: &[f32]) -> Self {
        let values = values.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
        Self { width, height, values }
    }

    /// The `side` values of row `y` from column `x`.
    pub(super) fn row(&self, x: usize, y: usize, side: usize) -> &[u8] {
        &self.values[y * self.width + x..y * self.width + x + side]
    }

    /// The plane resampled: output pixel q takes the bilinear value at `back(q)` (0
    /// outside the plane).
    fn warped(&self, back: &Homography) -> Plane {
        let values = super::warp::resample(&self.values, self.width, self.height, back);
        Plane { width: self.width, height: self.height, values }
    }

    /// How many pixels the plane extends past integer pixel (x, y) on its nearest side
    /// (negative outside): the largest radius of a patch around it that fits.
    pub(super) fn room(&self, x: isize, y: isize) -> isize {
        x.min(y).min(self.width as isize - 1 - x).min(self.height as isize - 1 - y)
    }
}

/// A frame prepared for patch correlation: its pixels, and a half-resolution copy
/// smoothed by a 5-tap binomial (σ = 1 px) before 2×2 averaging.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PatchFrame {
    pub(super) fine: Plane,
    pub(super) coarse: Plane,
}

impl PatchFrame {
    /// Width and height of the frame, pixels.
    pub fn size(&self) -> (usize, usize) {
        (self.fine.width, self.fine.height)
    }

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
    let smooth = crate::encode::blur::separable_blur(&frame.data, w, h, &BINOMIAL);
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
