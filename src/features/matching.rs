//! Descriptor matching: mutual nearest neighbours on cosine similarity (8-bit
//! similarities), with an optional ratio test and minimum
//! similarity; the same among the pairs a predicted motion allows (guided matching, f32);
//! and mutual nearest neighbours on Hamming distance for binary descriptors (ORB
//! baselines).

use std::collections::HashMap;

use ndarray::{Array2, ArrayView2};
use serde::Serialize;

use super::Keypoint;
use super::int8::{self, QuantizedDescriptors};
use crate::geometry::Homography;

/// A correspondence between row `i` of the first set and row `j` of the second.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Match {
    /// Index in the first set.
    pub i: usize,
    /// Index in the second set.
    pub j: usize,
    /// Cosine similarity of the two (unit) descriptors.
    pub similarity: f32,
}

/// Matching settings.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MatchParams {
    /// Lowe's ratio test on descriptor distances: keep when best / second best < ratio.
    pub ratio: Option<f32>,
    /// Drop matches less similar than this.
    pub min_similarity: Option<f32>,
}

/// Unit-length float descriptors, one row each, with their 8-bit form for matching:
/// quantized once per frame, however many pairs the frame is matched in.
#[derive(Clone, Debug, PartialEq)]
pub struct FloatDescriptors {
    values: Array2<f32>,
    /// Boxed: two quantizations and a panel layout make it several times the size
    /// of the other [`Descriptors`] variant.
    quantized: Box<QuantizedDescriptors>,
}

impl FloatDescriptors {
    /// `values` [N, D], rows of unit length.
    pub fn new(values: Array2<f32>) -> Self {
        let quantized = Box::new(QuantizedDescriptors::new(values.view()));
        Self { values, quantized }
    }

    /// The rows, [N, D].
    pub fn values(&self) -> &Array2<f32> {
        &self.values
    }
}

/// Descriptors of one frame.
#[derive(Clone, Debug, PartialEq)]
pub enum Descriptors {
    /// Unit-length float vectors (EventPoint, SIFT).
    Float(FloatDescriptors),
    /// 256-bit binary strings (ORB).
    Binary(Vec<[u8; 32]>),
}

impl Descriptors {
    /// Number of descriptors.
    pub fn len(&self) -> usize {
        match self {
            Descriptors::Float(d) => d.values.nrows(),
            Descriptors::Binary(d) => d.len(),
        }
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Mutual nearest neighbours of two descriptor sets of the same kind (none otherwise).
/// For binary descriptors the similarity is `1 − hamming / 256`, and the ratio test
/// and minimum similarity apply to it as to floats.
pub fn match_any(a: &Descriptors, b: &Descriptors, params: &MatchParams) -> Vec<Match> {
    match (a, b) {
        (Descriptors::Float(a), Descriptors::Float(b)) => match_float(a, b, params),
        (Descriptors::Binary(a), Descriptors::Binary(b)) => match_binary(a, b, params),
        _ => Vec::new(),
    }
}

/// Mutual nearest neighbours on Hamming distance.
pub fn match_binary(a: &[[u8; 32]], b: &[[u8; 32]], params: &MatchParams) -> Vec<Match> {
    let hamming = |x: &[u8; 32], y: &[u8; 32]| -> u32 {
        (0..4)
            .map(|k| {
                let (u, v) = (
                    u64::from_le_bytes(x[8 * k..8 * k + 8].try_into().expect("8")),
                    u64::from_le_bytes(y[8 * k..8 * k + 8].try_into().expect("8")),
                );
                (u ^ v).count_ones()
            })
            .sum()
    };
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    let mut col_best = vec![(u32::MAX, 0usize); b.len()];
    let mut row_best = Vec::with_capacity(a.len());
    for (i, x) in a.iter().enumerate() {
        let (mut best, mut second, mut j_best) = (u32::MAX, u32::MAX, 0usize);
        for (j, y) in b.iter().enumerate() {
            let d = hamming(x, y);
            if d < best {
                (second, best, j_best) = (best, d, j);
            } else if d < second {
                second = d;
            }
            if d < col_best[j].0 {
                col_best[j] = (d, i);
            }
        }
        row_best.push((j_best, best, second));
    }
    let sim = |d: u32| 1.0 - d as f32 / 256.0;
    row_best
        .iter()
        .enumerate()
        .filter(|&(i, &(j, _, _))| col_best[j].1 == i)
        .filter(|&(_, &(_, d, _))| params.min_similarity.is_none_or(|t| sim(d) >= t))
        .filter(|&(_, &(_, d, d2))| params.ratio.is_none_or(|r| b.len() < 2 || (d as f32) < r * d2 as f32))
        .map(|(i, &(j, d, _))| Match { i, j, similarity: sim(d) })
        .collect()
}

/// Mutual nearest neighbours among the pairs a predicted motion allows: keypoint `i` of
/// `a` may match keypoint `j` of `b` only when `j` lies within `radius_px` of where
/// `predicted` maps `i`. Float descriptors only (the tracker's); the similarity is the
/// exact f32 cosine, and the ratio test and minimum similarity apply as in
/// [`match_descriptors`] (the ratio among the allowed candidates). Ties go to the lower
/// index.
///
/// Why: over long gaps (the tracker's keyframe) a structure's descriptor drifts and its
/// nearest neighbour in the whole frame is often elsewhere, while its true match is the
/// best one near where the motion so far puts it.
pub fn match_guided(
    a_keypoints: &[Keypoint],
    a: &FloatDescriptors,
    b_keypoints: &[Keypoint],
    b: &FloatDescriptors,
    predicted: &Homography,
    radius_px: f32,
    params: &MatchParams,
) -> Vec<Match> {
    if a_keypoints.is_empty() || b_keypoints.is_empty() || a.values.ncols() != b.values.ncols() || radius_px <= 0.0 {
        return Vec::new();
    }
    // b's keypoints in square cells of the radius: the candidates of a point lie in the
    // 3 × 3 cells around it.
    let cell = |v: f32| (v / radius_px).floor() as i64;
    let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (j, k) in b_keypoints.iter().enumerate() {
        cells.entry((cell(k.x), cell(k.y))).or_default().push(j);
    }
    let radius_sq = radius_px * radius_px;
    let mut table = Candidates::new(a_keypoints.len(), b_keypoints.len());
    for (i, k) in a_keypoints.iter().enumerate() {
        let Some((px, py)) = predicted.apply(k.x as f64, k.y as f64) else { continue };
        let (px, py) = (px as f32, py as f32);
        let (cx, cy) = (cell(px), cell(py));
        let da = a.values.row(i);
        for (x, y) in (cx - 1..=cx + 1).flat_map(|x| (cy - 1..=cy + 1).map(move |y| (x, y))) {
            for &j in cells.get(&(x, y)).map_or(&[][..], Vec::as_slice) {
                let q = &b_keypoints[j];
                if (q.x - px).powi(2) + (q.y - py).powi(2) <= radius_sq {
                    table.offer(i, j, da.dot(&b.values.row(j)));
                }
            }
        }
    }
    table.mutual(params, |s| (2.0 - 2.0 * s).max(0.0).sqrt())
}

/// The candidates of a restricted matching (each keypoint of a compared only with some
/// of b's): per keypoint of a its best candidate and the second-best similarity, per
/// keypoint of b its best; ties go to the lower index.
struct Candidates {
    rows: Vec<Option<(usize, f32, f32)>>,
    cols: Vec<Option<(f32, usize)>>,
}

impl Candidates {
    fn new(a: usize, b: usize) -> Self {
        Self { rows: vec![None; a], cols: vec![None; b] }
    }

    /// Records that a's `i` and b's `j` are candidates with similarity `s`.
    fn offer(&mut self, i: usize, j: usize, s: f32) {
        self.rows[i] = match self.rows[i] {
            Some((bj, bs, second)) if s < bs || (s == bs && j > bj) => Some((bj, bs, second.max(s))),
            Some((_, bs, second)) => Some((j, s, second.max(bs))),
            None => Some((j, s, f32::NEG_INFINITY)),
        };
        if self.cols[j].is_none_or(|(cs, ci)| s > cs || (s == cs && i < ci)) {
            self.cols[j] = Some((s, i));
        }
    }

    /// The mutual bests, less those `params`' ratio test (on `distance` of the
    /// similarities, against the second best) or similarity floor rejects.
    fn mutual(self, params: &MatchParams, distance: impl Fn(f32) -> f32) -> Vec<Match> {
        let cols = self.cols;
        self.rows
            .into_iter()
            .enumerate()
            .filter_map(|(i, row)| row.map(|r| (i, r)))
            .filter(|&(i, (j, _, _))| cols[j].is_some_and(|(_, ci)| ci == i))
            .filter(|&(_, (_, s, second))| {
                params.ratio.is_none_or(|r| second == f32::NEG_INFINITY || distance(s) < r * distance(second))
            })
            .filter(|&(_, (_, s, _))| params.min_similarity.is_none_or(|t| s >= t))
            .map(|(i, (j, s, _))| Match { i, j, similarity: s })
            .collect()
    }
}

/// Where the matches of a rectified stereo pair may lie: the second (right) keypoint
/// within `row_px` of the first's row, and left of it by a disparity in
/// `[-row_px, max_disparity_px]` (a point is never further right in the right view).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RowBand {
    /// Largest row difference, pixels.
    pub row_px: f32,
    /// Largest disparity, pixels.
    pub max_disparity_px: f32,
}

/// Mutual nearest neighbours of a rectified stereo pair, each keypoint's candidates
/// those inside `band` (a keypoint's best is the best there, both ways), with `params`'
/// ratio test (against the second best in the band) and similarity floor. Either kind
/// of descriptor; similarity as [`match_any`]'s.
pub fn match_rectified(
    a_keypoints: &[Keypoint],
    a: &Descriptors,
    b_keypoints: &[Keypoint],
    b: &Descriptors,
    band: RowBand,
    params: &MatchParams,
) -> Vec<Match> {
    let hamming = |x: &[u8; 32], y: &[u8; 32]| x.iter().zip(y).map(|(u, v)| (u ^ v).count_ones()).sum::<u32>();
    /// Similarity of a pair of indices, higher is closer.
    type Similarity<'d> = Box<dyn Fn(usize, usize) -> f32 + 'd>;
    // Similarity, and the distance the ratio test compares.
    let (similarity, distance): (Similarity, fn(f32) -> f32) = match (a, b) {
        (Descriptors::Float(da), Descriptors::Float(db)) if da.values.ncols() == db.values.ncols() => {
            (Box::new(|i, j| da.values.row(i).dot(&db.values.row(j))), |s| (2.0 - 2.0 * s).max(0.0).sqrt())
        }
        (Descriptors::Binary(da), Descriptors::Binary(db)) => {
            (Box::new(|i, j| 1.0 - hamming(&da[i], &db[j]) as f32 / 256.0), |s| 256.0 * (1.0 - s))
        }
        _ => return Vec::new(),
    };
    // b's keypoints by row, so each a keypoint looks only at its band.
    let mut by_row: Vec<usize> = (0..b_keypoints.len()).collect();
    by_row.sort_by(|&p, &q| b_keypoints[p].y.total_cmp(&b_keypoints[q].y));
    let mut table = Candidates::new(a_keypoints.len(), b_keypoints.len());
    for (i, k) in a_keypoints.iter().enumerate() {
        let from = by_row.partition_point(|&j| b_keypoints[j].y < k.y - band.row_px);
        for &j in by_row[from..].iter().take_while(|&&j| b_keypoints[j].y <= k.y + band.row_px) {
            let disparity = k.x - b_keypoints[j].x;
            if (-band.row_px..=band.max_disparity_px).contains(&disparity) {
                table.offer(i, j, similarity(i, j));
            }
        }
    }
    table.mutual(params, distance)
}

/// Mutual nearest neighbours between unit descriptors `a` [N, D] and `b` [M, D].
///
/// Nearest neighbours are found on 8-bit similarities ([`super::int8`]), ties going to
/// the lower index; the ratio test compares those too. The similarity reported, and the
/// one `min_similarity` tests, is the exact f32 cosine of the matched pair.
pub fn match_descriptors(a: ArrayView2<f32>, b: ArrayView2<f32>, params: &MatchParams) -> Vec<Match> {
    if a.nrows() == 0 || b.nrows() == 0 || a.ncols() != b.ncols() {
        return Vec::new();
    }
    let (qa, qb) = (QuantizedDescriptors::new(a), QuantizedDescriptors::new(b));
    mutual_nearest(a, &qa, b, &qb, params)
}

/// [`match_descriptors`] on descriptors quantized beforehand.
pub fn match_float(a: &FloatDescriptors, b: &FloatDescriptors, params: &MatchParams) -> Vec<Match> {
    if a.values.nrows() == 0 || b.values.nrows() == 0 || a.values.ncols() != b.values.ncols() {
        return Vec::new();
    }
    mutual_nearest(a.values.view(), &a.quantized, b.values.view(), &b.quantized, params)
}

/// The matches of [`match_descriptors`] from both forms of both sets (neither empty).
fn mutual_nearest(
    a: ArrayView2<f32>,
    qa: &QuantizedDescriptors,
    b: ArrayView2<f32>,
    qb: &QuantizedDescriptors,
    params: &MatchParams,
) -> Vec<Match> {
    let nearest = int8::nearest(qa, qb);
    let m = qb.rows();
    // Distances between unit vectors: d² = 2 − 2s.
    let dist = |s: f32| (2.0 - 2.0 * s).max(0.0).sqrt();
    nearest
        .rows
        .iter()
        .enumerate()
        .filter(|&(i, row)| nearest.cols[row.j] == i)
        .filter(|&(_, row)| params.ratio.is_none_or(|r| m < 2 || dist(row.best) < r * dist(row.second)))
        .map(|(i, row)| Match { i, j: row.j, similarity: a.row(i).dot(&b.row(row.j)) })
        .filter(|m| params.min_similarity.is_none_or(|t| m.similarity >= t))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn rectified_matching_looks_only_along_the_row_at_a_positive_disparity() {
        let kp = |x: f32, y: f32| Keypoint { x, y, score: 1.0 };
        let left = [kp(50.0, 20.0), kp(50.0, 40.0)];
        // Right: the same descriptor as left 0 one row off at disparity 10 (allowed),
        // an identical one 6 rows off (outside the band), one at a negative disparity.
        let right = [kp(40.0, 21.0), kp(45.0, 26.0), kp(55.0, 40.0), kp(30.0, 40.5)];
        let d = |rows: ndarray::Array2<f32>| Descriptors::Float(FloatDescriptors::new(rows));
        let a = d(array![[1.0, 0.0], [0.0, 1.0]]);
        let b = d(array![[0.9, 0.436], [1.0, 0.0], [0.0, 1.0], [0.6, 0.8]]);
        let band = RowBand { row_px: 2.0, max_disparity_px: 30.0 };
        let found = match_rectified(&left, &a, &right, &b, band, &MatchParams::default());
        let pairs: Vec<(usize, usize)> = found.iter().map(|m| (m.i, m.j)).collect();
        assert_eq!(pairs, vec![(0, 0), (1, 3)], "{found:?}");
        let binary = |v: &[u8]| Descriptors::Binary(v.iter().map(|&b| [b; 32]).collect());
        let found =
            match_rectified(&left, &binary(&[1, 2]), &right, &binary(&[3, 1, 2, 2]), band, &MatchParams::default());
        assert_eq!(found.iter().map(|m| (m.i, m.j)).collect::<Vec<_>>(), vec![(0, 0), (1, 3)]);
    }

    #[test]
    fn mutual_nearest_neighbours_with_ratio_and_threshold() {
        let s = std::f32::consts::FRAC_1_SQRT_2;
        let a = array![[1.0, 0.0], [0.0, 1.0], [s, s], [0.8, 0.6]];
        let b = array![[0.0, 1.0], [0.96, 0.28], [0.6, 0.8]];
        let pairs = |m: Vec<Match>| m.iter().map(|m| (m.i, m.j)).collect::<Vec<_>>();
        // a3's nearest is b2, whose nearest is a2: not mutual.
        assert_eq!(pairs(match_descriptors(a.view(), b.view(), &MatchParams::default())), vec![(0, 1), (1, 0), (2, 2)]);
        // Ratios 0.316 (a0) and 0.286 (a2) exactly; 8-bit similarities move these 2-D ones
        // by about 0.015 (0.315 and 0.301), both still on their side of 0.305.
        let ratio = MatchParams { ratio: Some(0.305), ..Default::default() };
        assert_eq!(
            pairs(match_descriptors(a.view(), b.view(), &ratio)),
            vec![(1, 0), (2, 2)],
            "a0's two candidates are close"
        );
        let tight = MatchParams { min_similarity: Some(0.99), ..Default::default() };
        assert_eq!(pairs(match_descriptors(a.view(), b.view(), &tight)), vec![(1, 0)]);
        assert!(match_descriptors(a.view(), array![[1.0, 0.0, 0.0]].view(), &MatchParams::default()).is_empty());
    }

    #[test]
    fn guided_matching_takes_the_best_candidate_near_the_prediction() {
        let kp = |x: f32, y: f32| Keypoint { x, y, score: 1.0 };
        let unit = |v: [f32; 3]| {
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            [v[0] / n, v[1] / n, v[2] / n]
        };
        let rows = |v: &[[f32; 3]]| FloatDescriptors::new(Array2::from_shape_fn((v.len(), 3), |(r, c)| v[r][c]));
        // a0 at (10, 10) moves by (+30, 0); its descriptor drifted, so b's decoy at
        // (200, 100) is the nearest in the whole frame, and its true match b1 at (40, 10)
        // only the best near the prediction. a1 at (100, 50) -> b2 at (130, 50).
        let a_kp = [kp(10.0, 10.0), kp(100.0, 50.0)];
        let a = rows(&[unit([1.0, 0.0, 0.0]), unit([0.0, 1.0, 0.0])]);
        let b_kp = [kp(200.0, 100.0), kp(40.0, 10.0), kp(130.0, 50.0)];
        let b = rows(&[unit([1.0, 0.0, 0.0]), unit([0.8, 0.0, 0.6]), unit([0.0, 1.0, 0.1])]);
        let pairs = |m: Vec<Match>| m.iter().map(|m| (m.i, m.j)).collect::<Vec<_>>();
        assert_eq!(pairs(match_float(&a, &b, &MatchParams::default())), vec![(0, 0), (1, 2)]);
        let shift = Homography([[1.0, 0.0, 30.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        let guided = match_guided(&a_kp, &a, &b_kp, &b, &shift, 8.0, &MatchParams::default());
        assert_eq!(pairs(guided.clone()), vec![(0, 1), (1, 2)]);
        assert!((guided[0].similarity - 0.8).abs() < 1e-6, "the exact cosine");
        // Nothing within the radius of a wrong prediction: no match.
        let wrong = Homography([[1.0, 0.0, -60.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        assert!(match_guided(&a_kp, &a, &b_kp, &b, &wrong, 8.0, &MatchParams::default()).is_empty());
        // A minimum similarity drops the drifted match.
        let strict = MatchParams { min_similarity: Some(0.9), ..Default::default() };
        assert_eq!(pairs(match_guided(&a_kp, &a, &b_kp, &b, &shift, 8.0, &strict)), vec![(1, 2)]);
    }

    #[test]
    fn binary_descriptors_match_on_hamming_distance() {
        let mut a = [[0u8; 32]; 3];
        a[1][0] = 0xff;
        a[2][5] = 0x0f;
        let mut b = a;
        b[1][1] = 0x01; // one bit away from a[1]
        b.swap(0, 2);
        let m = match_binary(&a, &b, &MatchParams::default());
        assert_eq!(m.iter().map(|m| (m.i, m.j)).collect::<Vec<_>>(), vec![(0, 2), (1, 1), (2, 0)]);
        assert!((m[1].similarity - (1.0 - 1.0 / 256.0)).abs() < 1e-6);
    }
}
