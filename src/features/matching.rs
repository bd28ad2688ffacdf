//! Descriptor matching: mutual nearest neighbours on cosine similarity, computed as one
//! matrix product, with an optional ratio test and minimum similarity.

use ndarray::ArrayView2;
use serde::Serialize;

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

/// Mutual nearest neighbours between unit descriptors `a` [N, D] and `b` [M, D].
pub fn match_descriptors(a: ArrayView2<f32>, b: ArrayView2<f32>, params: &MatchParams) -> Vec<Match> {
    if a.nrows() == 0 || b.nrows() == 0 || a.ncols() != b.ncols() {
        return Vec::new();
    }
    let sim = a.dot(&b.t());
    let (n, m) = sim.dim();
    let sim = sim.as_standard_layout();
    let sim = sim.as_slice().expect("standard layout");
    // Best and second best per row; best per column in a second, branch-light pass.
    let row_best: Vec<(usize, f32, f32)> = sim
        .chunks_exact(m)
        .map(|row| {
            let (mut j_best, mut best, mut second) = (0usize, f32::NEG_INFINITY, f32::NEG_INFINITY);
            for (j, &s) in row.iter().enumerate() {
                if s > best {
                    (j_best, second, best) = (j, best, s);
                } else if s > second {
                    second = s;
                }
            }
            (j_best, best, second)
        })
        .collect();
    let mut col_max = vec![f32::NEG_INFINITY; m];
    let mut col_arg = vec![0u32; m];
    for (i, row) in sim.chunks_exact(m).enumerate() {
        for ((best, arg), &s) in col_max.iter_mut().zip(col_arg.iter_mut()).zip(row) {
            let better = s > *best;
            *best = if better { s } else { *best };
            *arg = if better { i as u32 } else { *arg };
        }
    }
    debug_assert_eq!(row_best.len(), n);
    // Distances between unit vectors: d² = 2 − 2s.
    let dist = |s: f32| (2.0 - 2.0 * s).max(0.0).sqrt();
    row_best
        .iter()
        .enumerate()
        .filter(|&(i, &(j, _, _))| col_arg[j] as usize == i)
        .filter(|&(_, &(_, s, _))| params.min_similarity.is_none_or(|t| s >= t))
        .filter(|&(_, &(_, s, s2))| {
            params.ratio.is_none_or(|r| m < 2 || dist(s) < r * dist(s2))
        })
        .map(|(i, &(j, s, _))| Match { i, j, similarity: s })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn mutual_nearest_neighbours_with_ratio_and_threshold() {
        let s = std::f32::consts::FRAC_1_SQRT_2;
        let a = array![[1.0, 0.0], [0.0, 1.0], [s, s], [0.8, 0.6]];
        let b = array![[0.0, 1.0], [0.96, 0.28], [0.6, 0.8]];
        let pairs = |m: Vec<Match>| m.iter().map(|m| (m.i, m.j)).collect::<Vec<_>>();
        // a3's nearest is b2, whose nearest is a2: not mutual.
        assert_eq!(pairs(match_descriptors(a.view(), b.view(), &MatchParams::default())), vec![(0, 1), (1, 0), (2, 2)]);
        let ratio = MatchParams { ratio: Some(0.3), ..Default::default() };
        assert_eq!(pairs(match_descriptors(a.view(), b.view(), &ratio)), vec![(1, 0), (2, 2)], "a0's two candidates are close");
        let tight = MatchParams { min_similarity: Some(0.99), ..Default::default() };
        assert_eq!(pairs(match_descriptors(a.view(), b.view(), &tight)), vec![(1, 0)]);
        assert!(match_descriptors(a.view(), array![[1.0, 0.0, 0.0]].view(), &MatchParams::default()).is_empty());
    }
}
