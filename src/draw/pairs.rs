//! Drawing on RGB frames for pictures of results: side-by-side pairs, keypoints, matches.

use crate::encode::RgbFrame;
use crate::features::pair::{Features, PairResult};

/// Colour of keypoints.
pub const KEYPOINT: [u8; 3] = [0, 255, 0];
/// Colour of inlier matches.
pub const INLIER: [u8; 3] = [255, 255, 0];

/// `a` and `b` next to each other (heights may differ; the rest stays black).
pub fn side_by_side(a: &RgbFrame, b: &RgbFrame) -> RgbFrame {
    let (width, height) = (a.width + b.width, a.height.max(b.height));
    let mut out = RgbFrame { width, height, data: vec![0; 3 * width * height] };
    for (src, x0) in [(a, 0), (b, a.width)] {
        for y in 0..src.height {
            let s = &src.data[3 * y * src.width..3 * (y + 1) * src.width];
            out.data[3 * (y * width + x0)..3 * (y * width + x0 + src.width)].copy_from_slice(s);
        }
    }
    out
}

/// Sets pixel `(x, y)` if it is inside the frame.
pub fn put(f: &mut RgbFrame, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as usize) < f.width && (y as usize) < f.height {
        let i = 3 * (y as usize * f.width + x as usize);
        f.data[i..i + 3].copy_from_slice(&c);
    }
}

/// A small cross centred on `(x, y)`.
pub fn cross(f: &mut RgbFrame, x: f32, y: f32, c: [u8; 3]) {
    let (x, y) = (x.round() as i64, y.round() as i64);
    for d in -2..=2 {
        put(f, x + d, y, c);
        put(f, x, y + d, c);
    }
}

/// A straight line from `(x0, y0)` to `(x1, y1)` (Bresenham).
pub fn line(f: &mut RgbFrame, x0: f32, y0: f32, x1: f32, y1: f32, c: [u8; 3]) {
    let (mut x, mut y) = (x0.round() as i64, y0.round() as i64);
    let (x1, y1) = (x1.round() as i64, y1.round() as i64);
    let (dx, dy) = ((x1 - x).abs(), -(y1 - y).abs());
    let (sx, sy) = (if x < x1 { 1 } else { -1 }, if y < y1 { 1 } else { -1 });
    let mut err = dx + dy;
    loop {
        put(f, x, y, c);
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

/// The two frames side by side with every keypoint and the inlier matches.
pub fn pair_picture(f1: &RgbFrame, f2: &RgbFrame, a: &Features, b: &Features, pair: &PairResult) -> RgbFrame {
    let mut pic = side_by_side(f1, f2);
    let dx = f1.width as f32;
    a.keypoints.iter().for_each(|k| cross(&mut pic, k.x, k.y, KEYPOINT));
    b.keypoints.iter().for_each(|k| cross(&mut pic, k.x + dx, k.y, KEYPOINT));
    if let Ok(h) = &pair.homography {
        for (m, _) in pair.matches.iter().zip(&h.inliers).filter(|(_, inlier)| **inlier) {
            let (p, q) = (a.keypoints[m.i], b.keypoints[m.j]);
            line(&mut pic, p.x, p.y, q.x + dx, q.y, INLIER);
        }
    }
    pic
}
