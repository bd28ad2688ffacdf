//! The 3×3 homography type acting on pixel coordinates.
//!
//! Points use the pixel convention of [`crate::events`]: integer coordinates are pixel
//! centres. A homography maps `(x, y, 1)` to `(x', y', w')` and then to `(x'/w', y'/w')`.

use serde::{Deserialize, Serialize};

/// A 3×3 homography, row-major.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Homography(pub [[f64; 3]; 3]);

impl Homography {
    /// The identity map.
    pub const IDENTITY: Homography = Homography([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);

    /// Translation by `(tx, ty)`.
    pub fn translation(tx: f64, ty: f64) -> Self {
        Homography([[1.0, 0.0, tx], [0.0, 1.0, ty], [0.0, 0.0, 1.0]])
    }

    /// Rotation by `angle_rad` (counter-clockwise in a y-up frame, clockwise on screen)
    /// and uniform scale `s` about the origin.
    pub fn rotation_scale(angle_rad: f64, s: f64) -> Self {
        let (sin, cos) = angle_rad.sin_cos();
        Homography([[s * cos, -s * sin, 0.0], [s * sin, s * cos, 0.0], [0.0, 0.0, 1.0]])
    }

    /// A pure perspective term: `w' = 1 + px·x + py·y`.
    pub fn perspective(px: f64, py: f64) -> Self {
        Homography([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [px, py, 1.0]])
    }

    /// The map `self ∘ other` (first `other`, then `self`).
    pub fn compose(&self, other: &Homography) -> Homography {
        let (a, b) = (&self.0, &other.0);
        let mut m = [[0.0; 3]; 3];
        for (i, row) in m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
            }
        }
        Homography(m)
    }

    /// The inverse map, `None` when singular.
    pub fn inverse(&self) -> Option<Homography> {
        let m = &self.0;
        let c = |r0: usize, r1: usize, c0: usize, c1: usize| m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0];
        let adj = [
            [c(1, 2, 1, 2), -c(0, 2, 1, 2), c(0, 1, 1, 2)],
            [-c(1, 2, 0, 2), c(0, 2, 0, 2), -c(0, 1, 0, 2)],
            [c(1, 2, 0, 1), -c(0, 2, 0, 1), c(0, 1, 0, 1)],
        ];
        let det = m[0][0] * adj[0][0] + m[0][1] * adj[1][0] + m[0][2] * adj[2][0];
        let scale = m.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
        if !det.is_finite() || det.abs() <= 1e-12 * scale.powi(3) {
            return None;
        }
        Some(Homography(adj.map(|row| row.map(|v| v / det))).normalized())
    }

    /// Scaled so that `h[2][2] = 1` where possible (the same map).
    pub fn normalized(&self) -> Homography {
        let s = self.0[2][2];
        if s.abs() > 1e-15 { Homography(self.0.map(|r| r.map(|v| v / s))) } else { *self }
    }

    /// Maps a point; `None` when it goes to infinity or behind the camera (`w' <= 0`),
    /// which is what a camera-to-plane map means.
    #[inline]
    pub fn apply(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let m = &self.0;
        let w = m[2][0] * x + m[2][1] * y + m[2][2];
        if w <= 1e-12 {
            return None;
        }
        Some(((m[0][0] * x + m[0][1] * y + m[0][2]) / w, (m[1][0] * x + m[1][1] * y + m[1][2]) / w))
    }

    /// The derivative of [`Homography::apply`] at (x, y): how a small offset there maps,
    /// `[[∂u/∂x, ∂u/∂y], [∂v/∂x, ∂v/∂y]]`; `None` where the point does not map.
    pub fn jacobian(&self, x: f64, y: f64) -> Option<[[f64; 2]; 2]> {
        let m = &self.0;
        let (u, v) = self.apply(x, y)?;
        let w = m[2][0] * x + m[2][1] * y + m[2][2];
        Some([
            [(m[0][0] - m[2][0] * u) / w, (m[0][1] - m[2][1] * u) / w],
            [(m[1][0] - m[2][0] * v) / w, (m[1][1] - m[2][1] * v) / w],
        ])
    }

    /// Maps a point for any sign of `w'` (the projective map, for estimated homographies
    /// whose overall sign is arbitrary); `None` only at infinity.
    #[inline]
    pub fn apply_projective(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let m = &self.0;
        let w = m[2][0] * x + m[2][1] * y + m[2][2];
        if w.abs() <= 1e-12 {
            return None;
        }
        Some(((m[0][0] * x + m[0][1] * y + m[0][2]) / w, (m[1][0] * x + m[1][1] * y + m[1][2]) / w))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_jacobian_is_the_derivative_of_the_map() {
        let h = Homography([[1.1, 0.05, 3.0], [-0.04, 0.95, -2.0], [1e-4, -2e-4, 1.0]]);
        let (x, y, e) = (120.0, 80.0, 1e-4);
        let j = h.jacobian(x, y).unwrap();
        let (u, v) = h.apply(x, y).unwrap();
        let (ux, vx) = h.apply(x + e, y).unwrap();
        let (uy, vy) = h.apply(x, y + e).unwrap();
        let numeric = [[(ux - u) / e, (uy - u) / e], [(vx - v) / e, (vy - v) / e]];
        for r in 0..2 {
            for c in 0..2 {
                assert!((j[r][c] - numeric[r][c]).abs() < 1e-5, "{j:?} vs {numeric:?}");
            }
        }
    }

    #[test]
    fn inverse_undoes_and_compose_chains() {
        let h = Homography::translation(5.0, -3.0)
            .compose(&Homography::rotation_scale(0.3, 1.2))
            .compose(&Homography::perspective(1e-4, -2e-4));
        let inv = h.inverse().unwrap();
        let (x, y) = h.apply(17.0, 42.0).unwrap();
        let (bx, by) = inv.apply(x, y).unwrap();
        assert!((bx - 17.0).abs() < 1e-9 && (by - 42.0).abs() < 1e-9);
        assert!(Homography([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]).inverse().is_none());
    }
}
