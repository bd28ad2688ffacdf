//! Procedural textures: random polygons, stripes, checkerboards, blobs, and "synthetic
//! shapes" scenes (after SuperPoint's MagicPoint data) whose corners are known exactly.
//!
//! Shapes are drawn at pixel resolution and then blurred slightly (σ = 0.7 px) against
//! aliasing; a corner's position is its polygon vertex, exact in texture coordinates.

use super::texture::Texture;
use crate::rng::Rng;

/// Which procedural texture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Procedural {
    /// Overlapping random polygons of random gray levels.
    Polygons,
    /// Sums of square-wave stripes at random orientations and periods.
    Stripes,
    /// A checkerboard (corners known).
    Checkerboard,
    /// Random Gaussian blobs.
    Blobs,
    /// Separate triangles, quadrilaterals, stars and small checkerboards (corners known).
    Shapes,
}

impl Procedural {
    /// Whether the texture's corners are known exactly (its scenes can train the
    /// detector on exact labels).
    pub fn corners_known(self) -> bool {
        matches!(self, Procedural::Checkerboard | Procedural::Shapes)
    }
}

const ANTI_ALIAS_SIGMA_PX: f32 = 0.7;

/// Generates a `width` × `height` texture of `kind` from `rng`.
pub fn generate(kind: Procedural, width: usize, height: usize, rng: &mut Rng) -> Texture {
    let mut t = match kind {
        Procedural::Polygons => polygons(width, height, rng),
        Procedural::Stripes => stripes(width, height, rng),
        Procedural::Checkerboard => checkerboard(width, height, rng),
        Procedural::Blobs => blobs(width, height, rng),
        Procedural::Shapes => shapes(width, height, rng),
    };
    t.blur(ANTI_ALIAS_SIGMA_PX);
    t
}

/// Even-odd point-in-polygon test.
fn inside(poly: &[[f64; 2]], x: f64, y: f64) -> bool {
    let mut c = false;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + n - 1) % n]);
        if (a[1] > y) != (b[1] > y) && x < (b[0] - a[0]) * (y - a[1]) / (b[1] - a[1]) + a[0] {
            c = !c;
        }
    }
    c
}

/// Fills `poly` with `level`.
fn fill(t: &mut Texture, poly: &[[f64; 2]], level: f32) {
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in poly {
        x0 = x0.min(p[0]);
        y0 = y0.min(p[1]);
        x1 = x1.max(p[0]);
        y1 = y1.max(p[1]);
    }
    let clamp = |v: f64, hi: usize| (v.max(0.0) as usize).min(hi.saturating_sub(1));
    for y in clamp(y0.floor(), t.height)..=clamp(y1.ceil(), t.height) {
        for x in clamp(x0.floor(), t.width)..=clamp(x1.ceil(), t.width) {
            if inside(poly, x as f64, y as f64) {
                t.data[y * t.width + x] = level;
            }
        }
    }
}

/// Interior angle at each vertex, in degrees (counter-clockwise order not assumed).
fn vertex_angles(poly: &[[f64; 2]]) -> Vec<f64> {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let (p, a, b) = (poly[i], poly[(i + n - 1) % n], poly[(i + 1) % n]);
            let (u, v) = ([a[0] - p[0], a[1] - p[1]], [b[0] - p[0], b[1] - p[1]]);
            let cos = (u[0] * v[0] + u[1] * v[1]) / ((u[0].hypot(u[1]) * v[0].hypot(v[1])).max(1e-12));
            cos.clamp(-1.0, 1.0).acos().to_degrees()
        })
        .collect()
}

/// A random convex polygon of `n` vertices around `(cx, cy)` with radius about `r`,
/// whose angles are all distinct corners (20°..150°).
fn convex_polygon(rng: &mut Rng, n: usize, cx: f64, cy: f64, r: f64) -> Vec<[f64; 2]> {
    loop {
        let mut angles: Vec<f64> = (0..n).map(|_| rng.range(0.0, std::f64::consts::TAU)).collect();
        angles.sort_by(f64::total_cmp);
        let poly: Vec<[f64; 2]> = angles
            .iter()
            .map(|a| {
                let rr = r * rng.range(0.7, 1.0);
                [cx + rr * a.cos(), cy + rr * a.sin()]
            })
            .collect();
        let ok = vertex_angles(&poly).iter().all(|&a| (20.0..150.0).contains(&a));
        let edges_ok = (0..n).all(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            (a[0] - b[0]).hypot(a[1] - b[1]) > 0.35 * r
        });
        if ok && edges_ok {
            return poly;
        }
    }
}

/// A gray level at least `min_contrast` away from `other`.
fn level_apart(rng: &mut Rng, other: f32, min_contrast: f32) -> f32 {
    loop {
        let v = rng.range(0.05, 1.0) as f32;
        if (v - other).abs() >= min_contrast {
            return v;
        }
    }
}

fn polygons(width: usize, height: usize, rng: &mut Rng) -> Texture {
    let mut t = Texture::constant(width, height, rng.range(0.1, 0.9) as f32);
    let count = (width * height / 6000).clamp(20, 400);
    for _ in 0..count {
        let r = rng.range(8.0, 60.0);
        let (cx, cy) = (rng.range(0.0, width as f64), rng.range(0.0, height as f64));
        let n = 3 + rng.below(5) as usize;
        let poly = convex_polygon(rng, n, cx, cy, r);
        fill(&mut t, &poly, rng.range(0.05, 1.0) as f32);
    }
    t
}

fn stripes(width: usize, height: usize, rng: &mut Rng) -> Texture {
    let layers: Vec<(f64, f64, f64, f64)> = (0..3)
        .map(|_| {
            (rng.range(0.0, std::f64::consts::PI), rng.range(8.0, 48.0), rng.range(0.0, 100.0), rng.range(0.3, 1.0))
        })
        .collect();
    let total: f64 = layers.iter().map(|l| l.3).sum();
    let mut t = Texture::constant(width, height, 0.0);
    for y in 0..height {
        for x in 0..width {
            let mut v = 0.0;
            for &(angle, period, phase, weight) in &layers {
                let s = x as f64 * angle.cos() + y as f64 * angle.sin() + phase;
                v += weight * ((s / period).rem_euclid(1.0) < 0.5) as u8 as f64;
            }
            t.data[y * width + x] = (0.08 + 0.9 * v / total) as f32;
        }
    }
    t
}

fn checkerboard(width: usize, height: usize, rng: &mut Rng) -> Texture {
    let cell = rng.range(16.0, 48.0).round() as usize;
    let dark = rng.range(0.05, 0.35) as f32;
    let light = rng.range(0.65, 1.0) as f32;
    let mut t = Texture::constant(width, height, dark);
    for y in 0..height {
        for x in 0..width {
            if (x / cell + y / cell).is_multiple_of(2) {
                t.data[y * width + x] = light;
            }
        }
    }
    // Cell boundaries lie between pixels: a corner is at (k·cell − 0.5).
    for gy in 1..height.div_ceil(cell) {
        for gx in 1..width.div_ceil(cell) {
            t.corners.push([(gx * cell) as f64 - 0.5, (gy * cell) as f64 - 0.5]);
        }
    }
    t
}

fn blobs(width: usize, height: usize, rng: &mut Rng) -> Texture {
    let count = (width * height / 4000).clamp(10, 300);
    let blobs: Vec<(f64, f64, f64, f64)> = (0..count)
        .map(|_| {
            let s = rng.range(4.0, 30.0);
            (rng.range(0.0, width as f64), rng.range(0.0, height as f64), s, rng.range(-1.0, 1.0))
        })
        .collect();
    let mut acc = vec![0.0f64; width * height];
    for &(cx, cy, s, a) in &blobs {
        let r = (3.0 * s).ceil() as isize;
        for y in (cy as isize - r).max(0)..(cy as isize + r).min(height as isize) {
            for x in (cx as isize - r).max(0)..(cx as isize + r).min(width as isize) {
                let d2 = (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2);
                acc[y as usize * width + x as usize] += a * (-d2 / (2.0 * s * s)).exp();
            }
        }
    }
    let (lo, hi) = acc.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let span = (hi - lo).max(1e-9);
    Texture {
        width,
        height,
        data: acc.iter().map(|v| (0.05 + 0.95 * (v - lo) / span) as f32).collect(),
        corners: vec![],
    }
}

fn shapes(width: usize, height: usize, rng: &mut Rng) -> Texture {
    let background = rng.range(0.1, 0.9) as f32;
    let mut t = Texture::constant(width, height, background);
    let mut placed: Vec<(f64, f64, f64)> = Vec::new();
    let target = (width * height / 9000).clamp(6, 300);
    let mut attempts = 0;
    while placed.len() < target && attempts < target * 40 {
        attempts += 1;
        let r = rng.range(12.0, 40.0);
        let margin = r + 4.0;
        if width as f64 <= 2.0 * margin || height as f64 <= 2.0 * margin {
            break;
        }
        let (cx, cy) = (rng.range(margin, width as f64 - margin), rng.range(margin, height as f64 - margin));
        if placed.iter().any(|&(px, py, pr)| (px - cx).hypot(py - cy) < pr + r + 6.0) {
            continue;
        }
        placed.push((cx, cy, r));
        let level = level_apart(rng, background, 0.3);
        match rng.below(4) {
            0 => {
                let poly = convex_polygon(rng, 3, cx, cy, r);
                fill(&mut t, &poly, level);
                t.corners.extend_from_slice(&poly);
            }
            1 => {
                let poly = convex_polygon(rng, 4, cx, cy, r);
                fill(&mut t, &poly, level);
                t.corners.extend_from_slice(&poly);
            }
            2 => {
                let points = 5 + rng.below(2) as usize;
                let inner = rng.range(0.4, 0.55);
                let rot = rng.range(0.0, std::f64::consts::TAU);
                let poly: Vec<[f64; 2]> = (0..2 * points)
                    .map(|k| {
                        let a = rot + k as f64 * std::f64::consts::PI / points as f64;
                        let rr = if k % 2 == 0 { r } else { r * inner };
                        [cx + rr * a.cos(), cy + rr * a.sin()]
                    })
                    .collect();
                fill(&mut t, &poly, level);
                t.corners.extend_from_slice(&poly);
            }
            _ => {
                // A small checkerboard inscribed in the circle, axis-aligned.
                let n = 2 + rng.below(3) as usize;
                let cell = (r * std::f64::consts::SQRT_2 / n as f64).floor().max(4.0);
                let (x0, y0) = ((cx - cell * n as f64 / 2.0).round(), (cy - cell * n as f64 / 2.0).round());
                let other = level_apart(rng, level, 0.3);
                for j in 0..n {
                    for i in 0..n {
                        let (ax, ay) = (x0 + i as f64 * cell - 0.5, y0 + j as f64 * cell - 0.5);
                        let sq = [[ax, ay], [ax + cell, ay], [ax + cell, ay + cell], [ax, ay + cell]];
                        fill(&mut t, &sq, if (i + j) % 2 == 0 { level } else { other });
                    }
                }
                for j in 0..=n {
                    for i in 0..=n {
                        t.corners.push([x0 + i as f64 * cell - 0.5, y0 + j as f64 * cell - 0.5]);
                    }
                }
            }
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_have_corners_on_intensity_changes() {
        let mut rng = Rng::new(3);
        let t = generate(Procedural::Shapes, 320, 240, &mut rng);
        assert!(t.corners.len() >= 18, "{} corners", t.corners.len());
        for c in &t.corners {
            // Around a corner the texture is not flat.
            let vals: Vec<f32> = (0..36)
                .map(|k| {
                    let a = (k as f64 * 10.0).to_radians();
                    t.sample((c[0] + 3.0 * a.cos()) as f32, (c[1] + 3.0 * a.sin()) as f32)
                })
                .collect();
            let (lo, hi) = vals.iter().fold((1.0f32, 0.0f32), |(lo, hi), &v| (lo.min(v), hi.max(v)));
            assert!(hi - lo > 0.1, "corner {c:?} sits on a flat patch: {vals:?}");
        }
    }

    #[test]
    fn every_kind_is_deterministic_for_a_seed() {
        for kind in
            [Procedural::Polygons, Procedural::Stripes, Procedural::Checkerboard, Procedural::Blobs, Procedural::Shapes]
        {
            let a = generate(kind, 96, 64, &mut Rng::new(9));
            let b = generate(kind, 96, 64, &mut Rng::new(9));
            assert_eq!(a.data, b.data, "{kind:?}");
            let (lo, hi) = a.data.iter().fold((1.0f32, 0.0f32), |(lo, hi), &v| (lo.min(v), hi.max(v)));
            assert!(hi - lo > 0.2, "{kind:?} has contrast");
        }
    }
}
