//! Homography from point correspondences: normalized DLT inside RANSAC.
//!
//! RANSAC draws minimal samples of 4 matches (rejecting samples with 3 nearly collinear
//! points), fits each by the normalized DLT, and scores it by the number of matches whose
//! forward reprojection error is under the threshold (tested without a division:
//! `|H·a − w·b|² < t²·w²` for the projective coordinates `H·a` and their `w`; scoring
//! stops once a hypothesis can no longer beat the best, which changes no result). The iteration count adapts to the
//! best inlier ratio so far (confidence 0.999). The best model is refit on all its
//! inliers (and the inliers recounted). Too few or degenerate matches give a
//! [`NoHomography`] saying why — never NaN, never a panic.

use serde::Serialize;

use super::Homography;
use crate::rng::Rng;
use crate::runtime::simd::multiversion;

/// RANSAC settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RansacParams {
    /// Inlier threshold on the reprojection error, pixels.
    pub threshold_px: f64,
    /// Probability that the returned model comes from an all-inlier sample.
    pub confidence: f64,
    /// Upper bound on the iterations.
    pub max_iterations: usize,
    /// Fewest inliers accepted.
    pub min_inliers: usize,
    /// Smallest share of the correspondences a model must hold: among a few hundred
    /// matches, nearly all wrong (a frame that shares little with the other), the best
    /// of 2000 samples still gathers a dozen by chance, packed where the wrong matches
    /// crowd; right pairs of the tracking evaluation hold a quarter of their matches or
    /// more.
    pub min_inlier_share: f64,
    /// Seed of the sampling (estimates are reproducible).
    pub seed: u64,
}

impl Default for RansacParams {
    fn default() -> Self {
        Self {
            threshold_px: 3.0,
            confidence: 0.999,
            max_iterations: 2000,
            min_inliers: 8,
            min_inlier_share: 0.2,
            seed: 0,
        }
    }
}

/// A homography with its support.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HomographyEstimate {
    /// Maps points of the first set to the second.
    pub homography: Homography,
    /// For each correspondence, whether it is an inlier.
    pub inliers: Vec<bool>,
    /// Number of inliers.
    pub inlier_count: usize,
    /// RANSAC iterations run.
    pub iterations: usize,
}

/// Why no homography was found.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, thiserror::Error)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum NoHomography {
    /// Fewer correspondences than a homography needs (or than `min_inliers`).
    #[error("too few matches: {count} (need at least {needed})")]
    TooFewMatches {
        /// Correspondences given.
        count: usize,
        /// The least that could work.
        needed: usize,
    },
    /// Every sample was degenerate (points collinear or coincident) or gave a singular fit.
    #[error("degenerate configuration: no 4 matches in general position")]
    Degenerate,
    /// The best model had too few inliers.
    #[error("no consensus: best model has {best} inliers (need {needed})")]
    NoConsensus {
        /// Inliers of the best model.
        best: usize,
        /// Required inliers.
        needed: usize,
    },
}

/// Estimates `H` with `H · a[i] ≈ b[i]`.
pub fn estimate_homography(
    a: &[[f64; 2]],
    b: &[[f64; 2]],
    params: &RansacParams,
) -> Result<HomographyEstimate, NoHomography> {
    let n = a.len().min(b.len());
    let needed = params.min_inliers.max(4);
    if n < needed {
        return Err(NoHomography::TooFewMatches { count: n, needed });
    }
    // The support a model needs: the fewest inliers, and their share of the matches.
    let consensus = needed.max((params.min_inlier_share * n as f64).ceil() as usize);
    if a[..n].iter().chain(&b[..n]).flatten().any(|v| !v.is_finite()) {
        return Err(NoHomography::Degenerate);
    }
    let mut rng = Rng::new(params.seed);
    let t2 = params.threshold_px * params.threshold_px;
    // Coordinates as columns, so that scoring a hypothesis vectorizes.
    let column = |p: &[[f64; 2]], k: usize| -> Vec<f64> { p[..n].iter().map(|q| q[k]).collect() };
    let points = Columns { ax: column(a, 0), ay: column(a, 1), bx: column(b, 0), by: column(b, 1) };
    let mut best: Option<(Homography, usize)> = None;
    let mut iterations = 0;
    let mut needed_iterations = params.max_iterations;
    let mut fits = 0usize;
    while iterations < needed_iterations.min(params.max_iterations) {
        iterations += 1;
        let Some(sample) = draw_sample(&mut rng, n) else { break };
        let (sa, sb) = (sample.map(|i| a[i]), sample.map(|i| b[i]));
        if degenerate(&sa) || degenerate(&sb) {
            continue;
        }
        let Some(h) = four_point(&sa, &sb) else { continue };
        fits += 1;
        // A count at or below the best so far is not needed exactly.
        let to_beat = best.as_ref().map_or(0, |(_, c)| *c);
        let count = count_inliers(&h, &points, t2, to_beat);
        if best.is_none() || count > to_beat {
            best = Some((h, count));
            let w = count as f64 / n as f64;
            needed_iterations = adaptive_iterations(w, params.confidence);
        }
    }
    let Some((h, _)) = best else {
        // No sample gave a model: try once more with every match before giving up.
        return if fits == 0 && !degenerate(&a[..n]) {
            dlt(&a[..n], &b[..n])
                .map_or(Err(NoHomography::Degenerate), |h| finish(h, a, b, n, t2, consensus, iterations))
        } else {
            Err(NoHomography::Degenerate)
        };
    };
    finish(h, a, b, n, t2, consensus, iterations)
}

/// Refits on the inliers of `h`, recounts, and checks the support.
fn finish(
    h: Homography,
    a: &[[f64; 2]],
    b: &[[f64; 2]],
    n: usize,
    t2: f64,
    needed: usize,
    iterations: usize,
) -> Result<HomographyEstimate, NoHomography> {
    let inliers_of = |h: &Homography| -> Vec<bool> { (0..n).map(|i| is_inlier(h, a[i], b[i], t2)).collect() };
    let mut inliers = inliers_of(&h);
    let mut homography = h;
    // Refit on the inliers until they stop changing: least squares over the consensus,
    // first algebraic (the DLT), then on the reprojection error itself.
    for round in 0..REFIT_ROUNDS {
        let ia: Vec<[f64; 2]> = (0..n).filter(|&i| inliers[i]).map(|i| a[i]).collect();
        let ib: Vec<[f64; 2]> = (0..n).filter(|&i| inliers[i]).map(|i| b[i]).collect();
        let refit = if round == 0 { dlt(&ia, &ib) } else { gauss_newton(&homography, &ia, &ib) };
        let Some(refit) = refit.filter(|_| ia.len() >= 4) else { break };
        let refit_inliers = inliers_of(&refit);
        if refit_inliers.iter().filter(|&&v| v).count() < ia.len() {
            break;
        }
        let same = refit_inliers == inliers;
        homography = refit;
        inliers = refit_inliers;
        if same && round > 0 {
            break;
        }
    }
    let inlier_count = inliers.iter().filter(|&&v| v).count();
    if inlier_count < needed {
        return Err(NoHomography::NoConsensus { best: inlier_count, needed });
    }
    Ok(HomographyEstimate { homography, inliers, inlier_count, iterations })
}

/// Refits after RANSAC: one DLT, then Gauss–Newton steps, each on the inliers of the last.
const REFIT_ROUNDS: usize = 6;

/// One Gauss–Newton step from `h` on Σ |H·a/w − b|² over the correspondences (the
/// reprojection error RANSAC thresholds, which the DLT only approximates), in Hartley-
/// normalized coordinates for conditioning; `None` when the step is singular.
fn gauss_newton(h: &Homography, a: &[[f64; 2]], b: &[[f64; 2]]) -> Option<Homography> {
    let (ta, tb) = (normalization(a)?, normalization(b)?);
    let hn = tb.compose(h).compose(&ta.inverse()?).normalized();
    let m = &hn.0;
    let mut jtj = [[0.0f64; 8]; 8];
    let mut jtr = [0.0f64; 8];
    for (p, q) in a.iter().zip(b) {
        let (x, y) = ta.apply_projective(p[0], p[1])?;
        let (u, v) = tb.apply_projective(q[0], q[1])?;
        let w = m[2][0] * x + m[2][1] * y + 1.0;
        if w.abs() < 1e-12 {
            return None;
        }
        let px = (m[0][0] * x + m[0][1] * y + m[0][2]) / w;
        let py = (m[1][0] * x + m[1][1] * y + m[1][2]) / w;
        // d(px, py)/d(h11 h12 h13 h21 h22 h23 h31 h32), h33 = 1.
        let jx = [x / w, y / w, 1.0 / w, 0.0, 0.0, 0.0, -px * x / w, -px * y / w];
        let jy = [0.0, 0.0, 0.0, x / w, y / w, 1.0 / w, -py * x / w, -py * y / w];
        for (j, r) in [(jx, px - u), (jy, py - v)] {
            for i in 0..8 {
                jtr[i] += j[i] * r;
                for k in 0..8 {
                    jtj[i][k] += j[i] * j[k];
                }
            }
        }
    }
    let step = solve8(jtj, jtr)?;
    let mut next = *m;
    for (i, d) in step.iter().enumerate() {
        next[i / 3][i % 3] -= d;
    }
    let refined = tb.inverse()?.compose(&Homography(next)).compose(&ta).normalized();
    refined.0.iter().flatten().all(|v| v.is_finite()).then_some(refined)
}

/// Solves the 8×8 system `m · x = r` by Gaussian elimination with partial pivoting.
fn solve8(mut m: [[f64; 8]; 8], mut r: [f64; 8]) -> Option<[f64; 8]> {
    for col in 0..8 {
        let pivot = (col..8).max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))?;
        if m[pivot][col].abs() < 1e-12 {
            return None;
        }
        m.swap(col, pivot);
        r.swap(col, pivot);
        let (done, below) = m.split_at_mut(col + 1);
        let pivot_row = &done[col];
        for (offset, row) in below.iter_mut().enumerate() {
            let f = row[col] / pivot_row[col];
            for (v, p) in row[col..].iter_mut().zip(&pivot_row[col..]) {
                *v -= f * p;
            }
            r[col + 1 + offset] -= f * r[col];
        }
    }
    let mut x = [0.0f64; 8];
    for row in (0..8).rev() {
        let tail: f64 = (row + 1..8).map(|k| m[row][k] * x[k]).sum();
        x[row] = (r[row] - tail) / m[row][row];
    }
    Some(x)
}

/// Iterations so that an all-inlier sample is drawn with probability `confidence`.
fn adaptive_iterations(inlier_ratio: f64, confidence: f64) -> usize {
    let p_good = inlier_ratio.powi(4);
    if p_good >= 1.0 - 1e-12 {
        return 1;
    }
    if p_good <= 1e-12 {
        return usize::MAX;
    }
    ((1.0 - confidence).ln() / (1.0 - p_good).ln()).ceil().max(1.0) as usize
}

/// Four distinct indices below `n`.
fn draw_sample(rng: &mut Rng, n: usize) -> Option<[usize; 4]> {
    if n < 4 {
        return None;
    }
    let mut s = [0usize; 4];
    let mut k = 0;
    while k < 4 {
        let i = rng.below(n as u64) as usize;
        if !s[..k].contains(&i) {
            s[k] = i;
            k += 1;
        }
    }
    Some(s)
}

/// Whether some three of the points are (nearly) collinear or coincident.
fn degenerate(p: &[[f64; 2]]) -> bool {
    if p.len() > 4 {
        // For larger sets: degenerate only when all points lie near one line.
        let (cx, cy) = p.iter().fold((0.0, 0.0), |(x, y), q| (x + q[0], y + q[1]));
        let (cx, cy) = (cx / p.len() as f64, cy / p.len() as f64);
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for q in p {
            let (dx, dy) = (q[0] - cx, q[1] - cy);
            sxx += dx * dx;
            sxy += dx * dy;
            syy += dy * dy;
        }
        let tr = sxx + syy;
        let det = sxx * syy - sxy * sxy;
        let small = tr / 2.0 - ((tr * tr / 4.0 - det).max(0.0)).sqrt();
        return small <= 1e-6 * tr.max(1e-12);
    }
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            for k in j + 1..p.len() {
                let (a, b, c) = (p[i], p[j], p[k]);
                let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
                // Squared lengths: |area| ≤ 1e-3 · scale² and scale < 1e-9, without roots.
                let scale2 =
                    ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).max((c[0] - a[0]).powi(2) + (c[1] - a[1]).powi(2));
                if area * area <= 1e-6 * scale2 * scale2 || scale2 < 1e-18 {
                    return true;
                }
            }
        }
    }
    false
}

/// Matched points, one column per coordinate.
struct Columns {
    ax: Vec<f64>,
    ay: Vec<f64>,
    bx: Vec<f64>,
    by: Vec<f64>,
}

multiversion! {
    /// How many matches `h` maps within `√t2` pixels ([`is_inlier`], computed the same
    /// way across whole columns) when that is more than `to_beat`; otherwise some count
    /// no larger than `to_beat` (scoring stops once the rest cannot make up the gap).
    fn count_inliers(h: &Homography, points: &Columns, t2: f64, to_beat: usize) -> usize = count_inliers_impl;
}

/// Points scored between checks whether a hypothesis can still beat the best.
const SCORE_BLOCK: usize = 128;

#[inline(always)]
fn count_inliers_impl(h: &Homography, points: &Columns, t2: f64, to_beat: usize) -> usize {
    let m = &h.0;
    let Columns { ax, ay, bx, by } = points;
    let n = ax.len();
    let mut count = 0;
    for start in (0..n).step_by(SCORE_BLOCK) {
        let end = (start + SCORE_BLOCK).min(n);
        count += ax[start..end]
            .iter()
            .zip(&ay[start..end])
            .zip(bx[start..end].iter().zip(&by[start..end]))
            .map(|((&x, &y), (&u, &v))| {
                let w = m[2][0] * x + m[2][1] * y + m[2][2];
                let dx = m[0][0] * x + m[0][1] * y + m[0][2] - u * w;
                let dy = m[1][0] * x + m[1][1] * y + m[1][2] - v * w;
                // At infinity (|w| tiny) the error is infinite: never an inlier.
                (w.abs() > 1e-12 && dx * dx + dy * dy < t2 * (w * w)) as usize
            })
            .sum::<usize>();
        if count + (n - end) <= to_beat {
            break;
        }
    }
    count
}

/// Whether `h` maps `a` within `√t2` pixels of `b`: the reprojection error test
/// `|H·a/w − b|² < t2` multiplied through by `w²` (no division); never at infinity.
#[inline]
fn is_inlier(h: &Homography, a: [f64; 2], b: [f64; 2], t2: f64) -> bool {
    let m = &h.0;
    let (x, y) = (a[0], a[1]);
    let w = m[2][0] * x + m[2][1] * y + m[2][2];
    let dx = m[0][0] * x + m[0][1] * y + m[0][2] - b[0] * w;
    let dy = m[1][0] * x + m[1][1] * y + m[1][2] - b[1] * w;
    w.abs() > 1e-12 && dx * dx + dy * dy < t2 * (w * w)
}

/// Hartley normalization: centroid to the origin, mean distance √2.
fn normalization(p: &[[f64; 2]]) -> Option<Homography> {
    let n = p.len() as f64;
    let (cx, cy) = p.iter().fold((0.0, 0.0), |(x, y), q| (x + q[0], y + q[1]));
    let (cx, cy) = (cx / n, cy / n);
    let mean = p.iter().map(|q| (q[0] - cx).hypot(q[1] - cy)).sum::<f64>() / n;
    if !(mean > 1e-12) {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean;
    Some(Homography([[s, 0.0, -s * cx], [0.0, s, -s * cy], [0.0, 0.0, 1.0]]))
}

/// The normalized direct linear transform: least squares over all correspondences.
fn dlt(a: &[[f64; 2]], b: &[[f64; 2]]) -> Option<Homography> {
    let (ta, tb) = (normalization(a)?, normalization(b)?);
    // Accumulate AᵀA (9×9) from the two rows each correspondence gives.
    let mut ata = [[0.0f64; 9]; 9];
    for (p, q) in a.iter().zip(b) {
        let (x, y) = ta.apply_projective(p[0], p[1])?;
        let (u, v) = tb.apply_projective(q[0], q[1])?;
        let r1 = [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u];
        let r2 = [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v];
        for r in [r1, r2] {
            for i in 0..9 {
                for j in 0..9 {
                    ata[i][j] += r[i] * r[j];
                }
            }
        }
    }
    let h = smallest_eigenvector(ata);
    let hn = Homography([[h[0], h[1], h[2]], [h[3], h[4], h[5]], [h[6], h[7], h[8]]]);
    let h = tb.inverse()?.compose(&hn).compose(&ta);
    let m = &h.0;
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    if !det.is_finite() || det.abs() < 1e-12 || m[2][2].abs() < 1e-12 {
        return None;
    }
    let h = h.normalized();
    h.0.iter().flatten().all(|v| v.is_finite()).then_some(h)
}

/// The homography through exactly four correspondences (RANSAC's minimal sample), in
/// closed form: `S_b · S_a⁻¹`, where `S_p` maps the unit square's corners to the four
/// points `p` (Heckbert's square-to-quad map, a few dozen operations). `None` when the
/// points are degenerate (three collinear) or the result is not finite.
fn four_point(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> Option<Homography> {
    let h = square_to_quad(b)?.compose(&square_to_quad(a)?.inverse()?).normalized();
    h.0.iter().flatten().all(|v| v.is_finite()).then_some(h)
}

/// The homography taking (0, 0), (1, 0), (1, 1), (0, 1) to `q[0..4]`.
fn square_to_quad(q: &[[f64; 2]; 4]) -> Option<Homography> {
    let [[x0, y0], [x1, y1], [x2, y2], [x3, y3]] = *q;
    let (sx, sy) = (x0 - x1 + x2 - x3, y0 - y1 + y2 - y3);
    let (dx1, dx2, dy1, dy2) = (x1 - x2, x3 - x2, y1 - y2, y3 - y2);
    let det = dx1 * dy2 - dx2 * dy1;
    let scale = (dx1.abs() + dx2.abs()) * (dy1.abs() + dy2.abs());
    if !(det.abs() > 1e-12 * scale) {
        return None;
    }
    let g = (sx * dy2 - dx2 * sy) / det;
    let h = (dx1 * sy - sx * dy1) / det;
    Some(Homography([[x1 - x0 + g * x1, x3 - x0 + h * x3, x0], [y1 - y0 + g * y1, y3 - y0 + h * y3, y0], [g, h, 1.0]]))
}

/// Eigenvector of the smallest eigenvalue of a symmetric 9×9 matrix (cyclic Jacobi).
fn smallest_eigenvector(mut m: [[f64; 9]; 9]) -> [f64; 9] {
    let mut v = [[0.0f64; 9]; 9];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..60 {
        let off: f64 = (0..9)
            .flat_map(|i| (0..9).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| m[i][j] * m[i][j])
            .sum();
        let diag: f64 = (0..9).map(|i| m[i][i] * m[i][i]).sum();
        if off <= 1e-30 * diag.max(1e-300) {
            break;
        }
        for p in 0..9 {
            for q in p + 1..9 {
                if m[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (m[q][q] - m[p][p]) / (2.0 * m[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for row in m.iter_mut() {
                    let (mkp, mkq) = (row[p], row[q]);
                    row[p] = c * mkp - s * mkq;
                    row[q] = s * mkp + c * mkq;
                }
                let (row_p, row_q) = (m[p], m[q]);
                for (k, (&mpk, &mqk)) in row_p.iter().zip(&row_q).enumerate() {
                    m[p][k] = c * mpk - s * mqk;
                    m[q][k] = s * mpk + c * mqk;
                }
                for row in v.iter_mut() {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    let k = (0..9).min_by(|&i, &j| m[i][i].total_cmp(&m[j][j])).expect("nine eigenvalues");
    std::array::from_fn(|i| v[i][k])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn division_free_scoring_counts_what_the_reprojection_error_counts() {
        let mut r = Rng::new(4);
        // The last homography sends the line x + y = 300 to infinity.
        for h in [
            Homography([[0.9, -0.1, 12.0], [0.08, 1.05, -7.0], [1e-4, -2e-4, 1.0]]),
            Homography([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0 / 300.0, 1.0 / 300.0, -1.0]]),
        ] {
            let a: Vec<[f64; 2]> = (0..500).map(|_| [r.unit() * 320.0, r.unit() * 240.0]).collect();
            let mut b: Vec<[f64; 2]> =
                a.iter().map(|p| h.apply_projective(p[0], p[1]).map_or([0.0, 0.0], |(x, y)| [x, y])).collect();
            b.iter_mut().for_each(|p| *p = [p[0] + r.normal() * 4.0, p[1] + r.normal() * 4.0]);
            b.push([1e9, 0.0]);
            let mut a = a;
            a.push([150.0, 150.0]); // exactly on the line at infinity
            let column = |p: &[[f64; 2]], k: usize| -> Vec<f64> { p.iter().map(|q| q[k]).collect() };
            let points = Columns { ax: column(&a, 0), ay: column(&a, 1), bx: column(&b, 0), by: column(&b, 1) };
            // The reprojection error itself, with its division.
            let error2 = |p: [f64; 2], q: [f64; 2]| {
                h.apply_projective(p[0], p[1]).map_or(f64::INFINITY, |(x, y)| (x - q[0]).powi(2) + (y - q[1]).powi(2))
            };
            let pointwise = (0..a.len()).filter(|&i| error2(a[i], b[i]) < 9.0).count();
            assert!(pointwise > 100 && pointwise < 500);
            assert_eq!((0..a.len()).filter(|&i| is_inlier(&h, a[i], b[i], 9.0)).count(), pointwise);
            assert_eq!(count_inliers(&h, &points, 9.0, 0), pointwise);
            // Against a better count, scoring may stop early, but never reports more.
            assert!(count_inliers(&h, &points, 9.0, pointwise) <= pointwise);
            assert_eq!(count_inliers(&h, &points, 9.0, pointwise - 1), pointwise);
        }
    }

    #[test]
    fn the_four_point_solver_agrees_with_the_dlt() {
        let truth = Homography([[0.9, -0.1, 12.0], [0.08, 1.05, -7.0], [1e-4, -2e-4, 1.0]]);
        let a = [[10.0, 20.0], [300.0, 15.0], [280.0, 220.0], [25.0, 230.0]];
        let b: Vec<[f64; 2]> = a.iter().map(|p| truth.apply(p[0], p[1]).map(|(u, v)| [u, v]).unwrap()).collect();
        let b: [[f64; 2]; 4] = b.try_into().unwrap();
        for h in [four_point(&a, &b).unwrap(), dlt(&a, &b).unwrap()] {
            for (p, q) in a.iter().zip(&b) {
                let (u, v) = h.apply(p[0], p[1]).unwrap();
                assert!((u - q[0]).abs() < 1e-6 && (v - q[1]).abs() < 1e-6);
            }
        }
        let collinear = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]];
        assert!(four_point(&collinear, &collinear).is_none());
    }

    #[test]
    fn gauss_newton_lowers_the_reprojection_error_of_the_dlt() {
        // Noise that grows across the image makes the DLT's algebraic least squares
        // differ from the reprojection error's.
        let a = points(300, 4);
        let h = truth();
        let mut r = Rng::new(5);
        let b: Vec<[f64; 2]> = a
            .iter()
            .map(|p| {
                let (x, y) = h.apply(p[0], p[1]).unwrap();
                let sigma = 0.2 + 3.0 * p[0] / 640.0;
                [x + sigma * r.normal(), y + sigma * r.normal()]
            })
            .collect();
        let cost = |h: &Homography| -> f64 {
            a.iter()
                .zip(&b)
                .map(|(p, q)| {
                    let (x, y) = h.apply(p[0], p[1]).unwrap();
                    (x - q[0]).powi(2) + (y - q[1]).powi(2)
                })
                .sum()
        };
        let dlt_fit = dlt(&a, &b).unwrap();
        let mut refined = dlt_fit;
        for _ in 0..3 {
            refined = gauss_newton(&refined, &a, &b).unwrap();
        }
        assert!(cost(&refined) < cost(&dlt_fit), "{} vs the DLT's {}", cost(&refined), cost(&dlt_fit));
        // At the optimum a further step changes nothing.
        let again = gauss_newton(&refined, &a, &b).unwrap();
        assert!((cost(&again) - cost(&refined)).abs() < 1e-6 * cost(&refined));
    }

    fn truth() -> Homography {
        Homography([[1.05, 0.08, 12.0], [-0.06, 0.97, -7.0], [2e-4, -1e-4, 1.0]])
    }

    fn points(n: usize, seed: u64) -> Vec<[f64; 2]> {
        let mut r = Rng::new(seed);
        (0..n).map(|_| [r.range(0.0, 640.0), r.range(0.0, 480.0)]).collect()
    }

    /// `a` carried by [`truth`] with Gaussian noise of `noise_px` where `agrees(i)`, random
    /// points on a 640×480 sensor elsewhere.
    fn mapped_or_random(a: &[[f64; 2]], agrees: impl Fn(usize) -> bool, noise_px: f64, seed: u64) -> Vec<[f64; 2]> {
        let (h, mut r) = (truth(), Rng::new(seed));
        let mut out = Vec::with_capacity(a.len());
        for (i, p) in a.iter().enumerate() {
            out.push(match agrees(i) {
                true => {
                    let (x, y) = h.apply(p[0], p[1]).unwrap();
                    [x + noise_px * r.normal(), y + noise_px * r.normal()]
                }
                false => [r.range(0.0, 640.0), r.range(0.0, 480.0)],
            });
        }
        out
    }

    #[test]
    fn exact_correspondences_give_the_homography() {
        let a = points(20, 1);
        let h = truth();
        let b: Vec<[f64; 2]> = a.iter().map(|p| h.apply(p[0], p[1]).map(|(x, y)| [x, y]).unwrap()).collect();
        let e = estimate_homography(&a, &b, &RansacParams::default()).unwrap();
        assert_eq!(e.inlier_count, 20);
        for (x, y) in [(0.0, 0.0), (640.0, 480.0), (320.0, 10.0)] {
            let (p, q) = (e.homography.apply(x, y).unwrap(), h.apply(x, y).unwrap());
            assert!((p.0 - q.0).abs() < 1e-6 && (p.1 - q.1).abs() < 1e-6);
        }
    }

    #[test]
    fn half_outliers_and_noise_are_handled() {
        let a = points(200, 2);
        let h = truth();
        let b = mapped_or_random(&a, |i| i % 2 == 0, 0.5, 9);
        let e = estimate_homography(&a, &b, &RansacParams::default()).unwrap();
        assert!(e.inlier_count >= 95 && e.inlier_count <= 110, "{} inliers", e.inlier_count);
        let (p, q) = (e.homography.apply(320.0, 240.0).unwrap(), h.apply(320.0, 240.0).unwrap());
        assert!((p.0 - q.0).hypot(p.1 - q.1) < 1.0);
        let again = estimate_homography(&a, &b, &RansacParams::default()).unwrap();
        assert_eq!(e, again, "seeded: reproducible");
    }

    #[test]
    fn a_model_that_holds_too_small_a_share_of_the_matches_is_refused() {
        // 38 correspondences agree (more than `min_inliers`), 162 are random: the model of
        // the 38 holds 19 % of the matches, under the 20 % a pair must share.
        let a = points(200, 7);
        let b = mapped_or_random(&a, |i| i < 38, 0.0, 8);
        let refused = estimate_homography(&a, &b, &RansacParams::default());
        assert!(matches!(refused, Err(NoHomography::NoConsensus { best: 38.., needed: 40 })), "{refused:?}");
        // Without the share, the same 38 are a model.
        let any_share = RansacParams { min_inlier_share: 0.0, ..RansacParams::default() };
        assert!(estimate_homography(&a, &b, &any_share).is_ok_and(|e| e.inlier_count >= 38));
    }

    #[test]
    fn too_few_degenerate_and_inconsistent_inputs_say_why() {
        let a = points(3, 3);
        assert_eq!(
            estimate_homography(&a, &a, &RansacParams::default()),
            Err(NoHomography::TooFewMatches { count: 3, needed: 8 })
        );
        let line: Vec<[f64; 2]> = (0..20).map(|i| [i as f64, 2.0 * i as f64]).collect();
        assert_eq!(estimate_homography(&line, &line, &RansacParams::default()), Err(NoHomography::Degenerate));
        let same: Vec<[f64; 2]> = vec![[5.0, 5.0]; 20];
        assert_eq!(estimate_homography(&same, &same, &RansacParams::default()), Err(NoHomography::Degenerate));
        let (a, b) = (points(30, 4), points(30, 5));
        assert!(matches!(estimate_homography(&a, &b, &RansacParams::default()), Err(NoHomography::NoConsensus { .. })));
        let mut nan = points(10, 6);
        nan[3][0] = f64::NAN;
        assert_eq!(estimate_homography(&nan, &nan, &RansacParams::default()), Err(NoHomography::Degenerate));
    }
}
