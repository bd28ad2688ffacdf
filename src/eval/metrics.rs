//! Measures of one frame pair, given the true homography `H_gt` (frame-1 pixels →
//! frame-2 pixels):
//!
//! - **reprojection error** (the paper's HVGA-ATIS measure): inlier points of frame 2
//!   mapped back to frame 1 by the *estimated* homography, mean distance to their
//!   reference points;
//! - **match precision at ε px**: share of matches with `‖H_gt·p1 − p2‖ < ε`;
//! - **corner error**: mean distance between the frame's four corners mapped by the
//!   estimated and by the true homography; a pair *succeeds* when it is under 5 px;
//! - **repeatability at ε px**: share of keypoints, among those whose true position lies
//!   in the other frame, that have a keypoint of the other frame within ε (both ways).

use serde::Serialize;

use crate::features::{Keypoint, Match};
use crate::geometry::Homography;

/// Threshold of a successful homography, pixels (corner error).
pub const SUCCESS_CORNER_ERROR_PX: f64 = 5.0;

/// All measures of one pair; `None` where undefined (no matches, no homography).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PairMetrics {
    /// Mean reprojection error of the inliers, pixels.
    pub reprojection_error_px: Option<f64>,
    /// Share of correct matches at the precision threshold.
    pub match_precision: Option<f64>,
    /// Mean corner error of the estimated homography, pixels.
    pub corner_error_px: Option<f64>,
    /// Whether the corner error is under [`SUCCESS_CORNER_ERROR_PX`].
    pub success: bool,
    /// Repeatability of the detector.
    pub repeatability: Option<f64>,
    /// Number of matches.
    pub matches: usize,
    /// Number of RANSAC inliers.
    pub inliers: usize,
}

/// Mean over `values`, `None` when empty.
pub(crate) fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

/// A point of frame 1 and its match in frame 2, pixels.
pub type PointPair = ((f64, f64), (f64, f64));

/// The paper's reprojection error: inlier points of frame 2 mapped to frame 1 by the
/// inverse of `estimated`, mean distance to their frame-1 points.
pub fn reprojection_error(estimated: &Homography, pairs: &[PointPair]) -> Option<f64> {
    let back = estimated.inverse()?;
    mean(pairs.iter().filter_map(|&(p1, p2)| back.apply_projective(p2.0, p2.1).map(|q| dist(q, p1))))
}

/// Share of `matches` whose frame-1 keypoint lands within `eps_px` of its frame-2 point
/// (`points_b`, one per match: the matched keypoint, or where refinement moved it)
/// under the true homography.
pub fn match_precision(
    kp1: &[Keypoint],
    matches: &[Match],
    points_b: &[[f64; 2]],
    truth: &Homography,
    eps_px: f64,
) -> Option<f64> {
    mean(matches.iter().zip(points_b).map(|(m, q)| {
        let p = kp1[m.i];
        let ok = truth.apply(p.x as f64, p.y as f64).is_some_and(|t| dist(t, (q[0], q[1])) < eps_px);
        ok as u8 as f64
    }))
}

/// Mean distance of the frame's four corners under `estimated` and `truth`.
pub fn corner_error(estimated: &Homography, truth: &Homography, width: f64, height: f64) -> Option<f64> {
    let corners = [(0.0, 0.0), (width - 1.0, 0.0), (0.0, height - 1.0), (width - 1.0, height - 1.0)];
    let errors: Option<Vec<f64>> =
        corners.iter().map(|&(x, y)| Some(dist(estimated.apply_projective(x, y)?, truth.apply(x, y)?))).collect();
    mean(errors?.into_iter())
}

/// Symmetric repeatability at `eps_px` between keypoints of frames of `width` × `height`.
pub fn repeatability(
    kp1: &[Keypoint],
    kp2: &[Keypoint],
    truth: &Homography,
    width: f64,
    height: f64,
    eps_px: f64,
) -> Option<f64> {
    let inv = truth.inverse()?;
    let inside = |p: (f64, f64)| p.0 >= 0.0 && p.1 >= 0.0 && p.0 <= width - 1.0 && p.1 <= height - 1.0;
    let one_way = |from: &[Keypoint], to: &[Keypoint], h: &Homography| -> (usize, usize) {
        let mut visible = 0;
        let mut repeated = 0;
        for k in from {
            let Some(t) = h.apply(k.x as f64, k.y as f64).filter(|&t| inside(t)) else { continue };
            visible += 1;
            repeated += to.iter().any(|o| dist(t, (o.x as f64, o.y as f64)) < eps_px) as usize;
        }
        (visible, repeated)
    };
    let (v1, r1) = one_way(kp1, kp2, truth);
    let (v2, r2) = one_way(kp2, kp1, &inv);
    (v1 + v2 > 0).then(|| (r1 + r2) as f64 / (v1 + v2) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kp(x: f32, y: f32) -> Keypoint {
        Keypoint { x, y, score: 1.0 }
    }

    #[test]
    fn measures_on_a_known_translation() {
        let truth = Homography::translation(10.0, 5.0);
        let kp1 = vec![kp(20.0, 20.0), kp(50.0, 40.0), kp(80.0, 10.0), kp(95.0, 70.0)];
        // The last point leaves the 100x80 frame; one frame-2 point is 2 px off.
        let kp2 = vec![kp(30.0, 25.0), kp(60.0, 45.0), kp(92.0, 15.0)];
        let matches = vec![
            Match { i: 0, j: 0, similarity: 1.0 },
            Match { i: 1, j: 1, similarity: 1.0 },
            Match { i: 2, j: 2, similarity: 1.0 },
            Match { i: 3, j: 0, similarity: 0.5 },
        ];
        let points_b: Vec<[f64; 2]> = matches.iter().map(|m| [kp2[m.j].x as f64, kp2[m.j].y as f64]).collect();
        assert_eq!(match_precision(&kp1, &matches, &points_b, &truth, 3.0), Some(0.75));
        assert_eq!(match_precision(&kp1, &matches[2..3], &points_b[2..3], &truth, 1.0), Some(0.0));
        // A refined frame-2 point is what counts: moved onto the truth, the match is right.
        assert_eq!(match_precision(&kp1, &matches[2..3], &[[90.0, 15.0]], &truth, 1.0), Some(1.0));
        let off = Homography::translation(12.0, 5.0);
        assert!((corner_error(&off, &truth, 100.0, 80.0).unwrap() - 2.0).abs() < 1e-9);
        let pairs = [((20.0, 20.0), (30.0, 25.0)), ((50.0, 40.0), (60.0, 45.0))];
        assert!((reprojection_error(&off, &pairs).unwrap() - 2.0).abs() < 1e-9);
        assert!(reprojection_error(&truth, &pairs).unwrap() < 1e-9);
        // Visible: kp1 0,1,2 (3 of 4) → all repeated within 3 px; kp2 all 3 visible back.
        assert_eq!(repeatability(&kp1, &kp2, &truth, 100.0, 80.0, 3.0), Some(1.0));
        assert_eq!(repeatability(&kp1, &kp2, &truth, 100.0, 80.0, 1.0), Some(4.0 / 6.0));
        assert_eq!(match_precision(&kp1, &[], &[], &truth, 3.0), None);
    }
}
