//! Feature correspondences (Open3D `CorrespondencesFromFeatures`, ALGORITHMS.md §11.1).
//!
//! Each source feature is matched with its nearest target feature (L2). With the mutual filter
//! a pair (i, j) is kept only when i is also the nearest source feature of j; if fewer than
//! `mutual_consistency_ratio`·N_src pairs survive, all forward matches are used instead.
//! The nearest neighbour is found by exact brute force in parallel (ties: lowest index).

use crate::error::{Error, Result};
use rayon::prelude::*;

/// Parameters of [`correspondences_from_features`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrespondenceParams {
    /// Keep only mutual nearest neighbours.
    pub mutual_filter: bool,
    /// Fall back to forward matches when fewer than this fraction of the source survive.
    pub mutual_consistency_ratio: f64,
}

impl Default for CorrespondenceParams {
    /// Open3D's defaults for the tutorial: mutual filter on, ratio 0.1.
    fn default() -> Self {
        CorrespondenceParams {
            mutual_filter: true,
            mutual_consistency_ratio: 0.1,
        }
    }
}

fn sq_dist<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Index of the nearest row of `to` for every row of `from` (None when `to` is empty).
fn nearest_all<const D: usize>(from: &[[f64; D]], to: &[[f64; D]]) -> Vec<Option<usize>> {
    from.par_iter()
        .with_min_len(16)
        .map(|f| {
            let mut best: Option<(f64, usize)> = None;
            for (j, t) in to.iter().enumerate() {
                let d = sq_dist(f, t);
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, j));
                }
            }
            best.map(|(_, j)| j)
        })
        .collect()
}

/// (source row, target row) matches between two feature sets, in source order.
///
/// Errors: a non-finite feature (it would match arbitrarily).
pub fn correspondences_from_features<const D: usize>(
    source: &[[f64; D]],
    target: &[[f64; D]],
    params: &CorrespondenceParams,
) -> Result<Vec<(usize, usize)>> {
    for (what, set) in [("source", source), ("target", target)] {
        if let Some(i) = set.iter().position(|f| f.iter().any(|v| !v.is_finite())) {
            return Err(Error::InvalidInput(format!(
                "feature matching: {what} feature {i} has non-finite entries"
            )));
        }
    }
    let forward: Vec<(usize, usize)> = nearest_all(source, target)
        .into_iter()
        .enumerate()
        .filter_map(|(i, j)| j.map(|j| (i, j)))
        .collect();
    if !params.mutual_filter {
        return Ok(forward);
    }
    let backward = nearest_all(target, source);
    let mutual: Vec<(usize, usize)> = forward
        .iter()
        .copied()
        .filter(|&(i, j)| backward.get(j).copied().flatten() == Some(i))
        .collect();
    if (mutual.len() as f64) >= params.mutual_consistency_ratio * source.len() as f64 {
        Ok(mutual)
    } else {
        Ok(forward)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutual_filter_keeps_only_reciprocal_pairs() {
        let s = [[0.0], [1.0], [1.1]];
        let t = [[0.05], [1.08]];
        let all = CorrespondenceParams {
            mutual_filter: false,
            ..Default::default()
        };
        assert_eq!(
            correspondences_from_features(&s, &t, &all).unwrap(),
            vec![(0, 0), (1, 1), (2, 1)]
        );
        let m = correspondences_from_features(&s, &t, &CorrespondenceParams::default()).unwrap();
        assert_eq!(m, vec![(0, 0), (2, 1)]);
    }
}
