//! The Harris response as the event-based Harris detectors compute it (Vasco et al. 2016,
//! in the form of Mueggler et al.'s reference implementation): 5×5 Sobel gradients
//! normalized by their largest tap, their products weighted by a 5×5 Gaussian of σ = 1,
//! and `det − k·trace²` with k = 0.04. A pixel's response needs the 9×9 neighbourhood
//! around it, so one function serves both a whole surface (luvHarris) and a single patch
//! (evHarris, whose "surface" is the 9×9 patch itself).

/// Binomial smoothing taps of the 5×5 Sobel kernel.
const SMOOTH: [f32; 5] = [1.0, 4.0, 6.0, 4.0, 1.0];
/// Derivative taps of the 5×5 Sobel kernel.
const DERIVATIVE: [f32; 5] = [1.0, 2.0, 0.0, -2.0, -1.0];
/// The kernel's largest tap (6 · 2): gradients of a unit step stay of order one.
const LARGEST_TAP: f32 = 12.0;
/// Harris' k.
const K: f32 = 0.04;
/// Side of the neighbourhood a response needs: the 5×5 Gaussian over 5×5 gradients.
pub const PATCH: usize = 9;
/// Pixels from a pixel to the edge of its neighbourhood.
const REACH: usize = PATCH / 2;

/// Response above which the detectors call a pixel a corner (the reference
/// implementation's value for binary patches; the TOS of luvHarris is nearly binary too).
pub const CORNER_THRESHOLD: f32 = 8.0;

/// 1-D Gaussian of σ = 1 over −2..=2, summing to one (its outer product is the 2-D one).
fn gaussian() -> [f32; 5] {
    let g = [-2.0f32, -1.0, 0.0, 1.0, 2.0].map(|i| (-i * i / 2.0).exp());
    let sum: f32 = g.iter().sum();
    g.map(|v| v / sum)
}

/// Reusable buffers of [`Harris::response_map`], so that the per-event patches of
/// evHarris allocate nothing.
#[derive(Default)]
pub struct Harris {
    horizontal_derivative: Vec<f32>,
    horizontal_smooth: Vec<f32>,
    products: [Vec<f32>; 3],
    blurred_rows: [Vec<f32>; 3],
}

impl Harris {
    /// The response of every pixel of the `width × height` image `image` (row-major) into
    /// `out`; 0 within [`PATCH`]` / 2` pixels of the border, where the neighbourhood is
    /// incomplete.
    pub fn response_map(&mut self, image: &[f32], width: usize, height: usize, out: &mut Vec<f32>) {
        let (w, h) = (width, height);
        assert_eq!(image.len(), w * h, "image of {w}x{h}");
        out.clear();
        out.resize(w * h, 0.0);
        if w < PATCH || h < PATCH {
            return;
        }
        let reset = |v: &mut Vec<f32>| {
            v.clear();
            v.resize(w * h, 0.0);
        };
        reset(&mut self.horizontal_derivative);
        reset(&mut self.horizontal_smooth);
        self.products.iter_mut().for_each(reset);
        self.blurred_rows.iter_mut().for_each(reset);
        // Sobel, separably: along rows first, then along columns (gradients at 2..w-2).
        for y in 0..h {
            for x in 2..w - 2 {
                let row = &image[y * w + x - 2..y * w + x + 3];
                let dot = |taps: &[f32; 5]| row.iter().zip(taps).map(|(a, b)| a * b).sum::<f32>();
                self.horizontal_derivative[y * w + x] = dot(&DERIVATIVE);
                self.horizontal_smooth[y * w + x] = dot(&SMOOTH);
            }
        }
        for y in 2..h - 2 {
            for x in 2..w - 2 {
                let column = |v: &[f32], taps: &[f32; 5]| (0..5).map(|k| v[(y + k - 2) * w + x] * taps[k]).sum::<f32>();
                let dx = column(&self.horizontal_derivative, &SMOOTH) / LARGEST_TAP;
                let dy = column(&self.horizontal_smooth, &DERIVATIVE) / LARGEST_TAP;
                let i = y * w + x;
                self.products[0][i] = dx * dx;
                self.products[1][i] = dx * dy;
                self.products[2][i] = dy * dy;
            }
        }
        // The Gaussian, separably, over the gradients: responses at REACH..w-REACH.
        let g = gaussian();
        for (product, blurred) in self.products.iter().zip(self.blurred_rows.iter_mut()) {
            for y in 2..h - 2 {
                for x in REACH..w - REACH {
                    blurred[y * w + x] = (0..5).map(|k| product[y * w + x + k - 2] * g[k]).sum();
                }
            }
        }
        for y in REACH..h - REACH {
            for x in REACH..w - REACH {
                let [a, b, d] =
                    [0, 1, 2].map(|c| (0..5).map(|k| self.blurred_rows[c][(y + k - 2) * w + x] * g[k]).sum::<f32>());
                out[y * w + x] = a * d - b * b - K * (a + d) * (a + d);
            }
        }
    }

    /// The response at the centre of a [`PATCH`]` × `[`PATCH`] patch.
    pub fn response_at_centre(&mut self, patch: &[f32; PATCH * PATCH], scratch: &mut Vec<f32>) -> f32 {
        self.response_map(patch, PATCH, PATCH, scratch);
        scratch[REACH * PATCH + REACH]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 9×9 patch of ones where `inside(dx, dy)` (offsets from the centre), else zeros.
    fn patch(inside: impl Fn(i32, i32) -> bool) -> [f32; PATCH * PATCH] {
        std::array::from_fn(|i| {
            let (dx, dy) = ((i % PATCH) as i32 - 4, (i / PATCH) as i32 - 4);
            if inside(dx, dy) { 1.0 } else { 0.0 }
        })
    }

    #[test]
    fn a_corner_responds_and_an_edge_or_a_flat_patch_does_not() {
        let mut harris = Harris::default();
        let mut scratch = Vec::new();
        let mut at_centre = |p: [f32; 81]| harris.response_at_centre(&p, &mut scratch);
        let corner = at_centre(patch(|dx, dy| dx >= 0 && dy >= 0));
        let edge = at_centre(patch(|dx, _| dx >= 0));
        let flat = at_centre(patch(|_, _| true));
        assert!(corner > CORNER_THRESHOLD, "corner {corner}");
        assert!(edge < 0.0, "a straight edge has one gradient direction: {edge}");
        assert!(flat.abs() < 1e-5, "flat {flat}");
    }

    #[test]
    fn the_map_gives_each_pixel_the_response_of_its_own_patch() {
        let (w, h) = (23, 17);
        let mut rng = crate::rng::Rng::new(5);
        let image: Vec<f32> = (0..w * h).map(|_| if rng.unit() < 0.4 { 1.0 } else { 0.0 }).collect();
        let mut harris = Harris::default();
        let mut map = Vec::new();
        harris.response_map(&image, w, h, &mut map);
        let mut scratch = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let inside = (4..w - 4).contains(&x) && (4..h - 4).contains(&y);
                if !inside {
                    assert_eq!(map[y * w + x], 0.0, "border ({x}, {y})");
                    continue;
                }
                let p: [f32; 81] = std::array::from_fn(|i| image[(y + i / 9 - 4) * w + x + i % 9 - 4]);
                let alone = harris.response_at_centre(&p, &mut scratch);
                assert!((map[y * w + x] - alone).abs() < 1e-4, "({x}, {y}): {} vs {alone}", map[y * w + x]);
            }
        }
    }
}
