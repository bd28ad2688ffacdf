//! The planar scene the simulated camera looks at: a gray texture with bilinear lookup.

use std::path::Path;

/// A gray texture, intensities in [0, 1], with the corner points known for it (texture
/// pixel coordinates; empty when the texture has no exactly known corners).
#[derive(Clone, Debug)]
pub struct Texture {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Intensities, row-major.
    pub data: Vec<f32>,
    /// Exactly known corner positions, in texture pixels.
    pub corners: Vec<[f64; 2]>,
}

impl Texture {
    /// A texture of constant intensity `v`.
    pub fn constant(width: usize, height: usize, v: f32) -> Self {
        Self { width, height, data: vec![v; width * height], corners: Vec::new() }
    }

    /// Loads an image file as gray (BT.601 luma), enlarged (never shrunk) to at least
    /// `min_width` × `min_height`; returns the texture and the enlargement factor.
    pub fn from_image(path: &Path, min_width: usize, min_height: usize) -> Result<(Self, f64), image::ImageError> {
        let img = image::open(path)?.to_luma32f();
        let (w, h) = (img.width() as usize, img.height() as usize);
        // Enlarge small pictures so the camera's view stays on the texture.
        let scale = (min_width as f64 / w as f64).max(min_height as f64 / h as f64).max(1.0);
        let img = if scale > 1.0 {
            let (nw, nh) = ((w as f64 * scale).ceil() as u32, (h as f64 * scale).ceil() as u32);
            image::imageops::resize(&img, nw, nh, image::imageops::FilterType::Triangle)
        } else {
            img
        };
        let (width, height) = (img.width() as usize, img.height() as usize);
        Ok((Self { width, height, data: img.into_raw(), corners: Vec::new() }, scale))
    }

    /// Bilinear lookup at continuous `(x, y)` (pixel centres at integers), clamped at the
    /// borders.
    #[inline]
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        let xm = (self.width - 1) as f32;
        let ym = (self.height - 1) as f32;
        let x = x.clamp(0.0, xm);
        let y = y.clamp(0.0, ym);
        let x0 = (x as usize).min(self.width.saturating_sub(2));
        let y0 = (y as usize).min(self.height.saturating_sub(2));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let i = y0 * self.width + x0;
        let (w1, h1) = ((self.width > 1) as usize, if self.height > 1 { self.width } else { 0 });
        let a = self.data[i] + (self.data[i + w1] - self.data[i]) * fx;
        let b = self.data[i + h1] + (self.data[i + h1 + w1] - self.data[i + h1]) * fx;
        a + (b - a) * fy
    }

    /// Separable Gaussian blur with standard deviation `sigma` pixels (anti-aliasing).
    pub fn blur(&mut self, sigma: f32) {
        if sigma <= 0.0 {
            return;
        }
        let r = (3.0 * sigma).ceil() as isize;
        let kernel: Vec<f32> = (-r..=r).map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp()).collect();
        let norm: f32 = kernel.iter().sum();
        let kernel: Vec<f32> = kernel.iter().map(|k| k / norm).collect();
        self.data = crate::encode::blur::separable_blur(&self.data, self.width, self.height, &kernel);
    }

    /// A `width` × `height` view of this texture, `scale` texture pixels per view pixel,
    /// whose pixel (0, 0) is at `origin` (texture pixels): output pixel (x, y) is the
    /// bilinear value at `origin + scale·(x, y)`, clamped at the borders. For random
    /// crops of a photograph at random magnifications.
    pub fn view(&self, origin: [f32; 2], scale: f32, width: usize, height: usize) -> Texture {
        let mut data = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                data.push(self.sample(origin[0] + scale * x as f32, origin[1] + scale * y as f32));
            }
        }
        Texture { width, height, data, corners: Vec::new() }
    }

    /// The view of [`Texture::view`] with this texture's corners carried into it (those
    /// inside the view, in view pixels).
    pub fn view_with_corners(&self, origin: [f32; 2], scale: f32, width: usize, height: usize) -> Texture {
        let mut view = self.view(origin, scale, width, height);
        let (o, s) = ([origin[0] as f64, origin[1] as f64], scale as f64);
        let inside =
            |c: &[f64; 2]| c[0] >= 0.0 && c[1] >= 0.0 && c[0] <= width as f64 - 1.0 && c[1] <= height as f64 - 1.0;
        view.corners = self.corners.iter().map(|c| [(c[0] - o[0]) / s, (c[1] - o[1]) / s]).filter(inside).collect();
        view
    }

    /// The strong corners of an image texture (Shi–Tomasi: the smaller eigenvalue of
    /// the gradient structure tensor over a 5×5 window), for photographs, whose corners
    /// no one drew: local maxima at least `min_distance_px` apart whose response is at
    /// least `relative_threshold` of the strongest. A view that magnifies the photo keeps
    /// them where they are in the scene, so the simulator can carry them into every frame
    /// exactly, like the drawn corners of synthetic shapes.
    pub fn strong_corners(&self, relative_threshold: f32, min_distance_px: usize) -> Vec<[f64; 2]> {
        let (w, h) = (self.width, self.height);
        if w < 8 || h < 8 {
            return Vec::new();
        }
        let at = |x: usize, y: usize| self.data[y * w + x];
        // Per pixel: gx², gy², gx·gy by central differences (0 on the outermost ring).
        let mut tensor = vec![[0.0f32; 3]; w * h];
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let gx = 0.5 * (at(x + 1, y) - at(x - 1, y));
                let gy = 0.5 * (at(x, y + 1) - at(x, y - 1));
                tensor[y * w + x] = [gx * gx, gy * gy, gx * gy];
            }
        }
        // The window sums, and the smaller eigenvalue of each (a border of 3 stays 0).
        const R: usize = 2;
        let mut response = vec![0.0f32; w * h];
        for y in R + 1..h - R - 1 {
            for x in R + 1..w - R - 1 {
                let mut m = [0.0f32; 3];
                for yy in y - R..=y + R {
                    for t in &tensor[yy * w + x - R..=yy * w + x + R] {
                        (0..3).for_each(|k| m[k] += t[k]);
                    }
                }
                let (half_trace, diff) = (0.5 * (m[0] + m[1]), 0.5 * (m[0] - m[1]));
                response[y * w + x] = half_trace - (diff * diff + m[2] * m[2]).sqrt();
            }
        }
        let strongest = response.iter().copied().fold(0.0f32, f32::max);
        if strongest <= 0.0 {
            return Vec::new();
        }
        let floor = relative_threshold * strongest;
        // Strongest first; a candidate is kept unless a kept one is nearer than the
        // distance, whose disc each kept one marks.
        let mut candidates: Vec<(f32, usize)> =
            response.iter().enumerate().filter(|&(_, &r)| r >= floor).map(|(i, &r)| (r, i)).collect();
        candidates.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let d = min_distance_px as isize;
        let mut suppressed = vec![false; w * h];
        let mut kept = Vec::new();
        for (_, i) in candidates {
            if suppressed[i] {
                continue;
            }
            let (x, y) = ((i % w) as isize, (i / w) as isize);
            for yy in (y - d + 1).max(0)..(y + d).min(h as isize) {
                for xx in (x - d + 1).max(0)..(x + d).min(w as isize) {
                    if (xx - x).pow(2) + (yy - y).pow(2) < d * d {
                        suppressed[yy as usize * w + xx as usize] = true;
                    }
                }
            }
            kept.push([x as f64, y as f64]);
        }
        kept
    }

    /// The texture with every value replaced by `f(value)`.
    pub fn map(&self, f: impl Fn(f32) -> f32) -> Texture {
        Texture { data: self.data.iter().map(|&v| f(v)).collect(), ..self.clone() }
    }

    /// Writes the texture as an 8-bit gray PNG.
    pub fn save_png(&self, path: &Path) -> Result<(), image::ImageError> {
        let bytes: Vec<u8> = self.data.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
        image::save_buffer(path, &bytes, self.width as u32, self.height as u32, image::ColorType::L8)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_interpolates_and_clamps() {
        let t = Texture { width: 2, height: 2, data: vec![0.0, 1.0, 0.0, 1.0], corners: vec![] };
        assert!((t.sample(0.25, 0.5) - 0.25).abs() < 1e-6);
        assert_eq!(t.sample(-5.0, 0.0), 0.0);
        assert_eq!(t.sample(9.0, 9.0), 1.0);
    }

    #[test]
    fn strong_corners_are_the_corners_of_a_square_not_its_edges() {
        let mut t = Texture::constant(64, 48, 0.2);
        for y in 16..32 {
            for x in 20..44 {
                t.data[y * 64 + x] = 0.8;
            }
        }
        let corners = t.strong_corners(0.2, 4);
        assert_eq!(corners.len(), 4, "{corners:?}");
        for [x, y] in corners {
            // Each lies within 1.5 px of one of the square's corners (19.5/43.5, 15.5/31.5):
            // the 5×5 window's response peaks a pixel inside the corner.
            let near = |v: f64, a: f64, b: f64| (v - a).abs() <= 1.5 || (v - b).abs() <= 1.5;
            assert!(near(x, 19.5, 43.5) && near(y, 15.5, 31.5), "({x}, {y})");
        }
        // A view carries them: 0.75 texture pixels per view pixel, from (4, 4); one that
        // does not hold the right half drops its two corners.
        t.corners = t.strong_corners(0.2, 4);
        let view = t.view_with_corners([4.0, 4.0], 0.75, 64, 48);
        let back: Vec<[f64; 2]> = view.corners.iter().map(|c| [4.0 + 0.75 * c[0], 4.0 + 0.75 * c[1]]).collect();
        assert_eq!(back.len(), 4);
        assert!(back.iter().zip(&t.corners).all(|(a, b)| (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9));
        assert_eq!(t.view_with_corners([10.0, 8.0], 0.5, 64, 48).corners.len(), 2);
    }

    #[test]
    fn views_crop_and_magnify() {
        let t = Texture { width: 4, height: 4, data: (0..16).map(|v| v as f32).collect(), corners: vec![] };
        let v = t.view([1.0, 2.0], 0.5, 3, 2);
        assert_eq!((v.width, v.height), (3, 2));
        // Row 2 of t starts at 8; half a pixel per step along x, then half a row down.
        assert_eq!(v.data, vec![9.0, 9.5, 10.0, 11.0, 11.5, 12.0]);
    }
}
