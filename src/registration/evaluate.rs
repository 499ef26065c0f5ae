//! Open3D `evaluate_registration` (ALGORITHMS.md §11.3 "Oracle").
//!
//! Every transformed source point looks up its nearest target point with Hybrid(max_corr, 1):
//! a correspondence iff d² < max_corr². fitness = #corr / #source and
//! inlier_rmse = sqrt(Σ d² / #corr) (0 without correspondences).

use super::{RegistrationResult, Transform, check_transform, transform_point};
use crate::error::{Error, Result};
use crate::search::{NeighborIndex, Search};

/// (source, target) pairs in source order and their squared distances.
pub(crate) type Matches = (Vec<(usize, usize)>, Vec<f64>);

/// Correspondences of already transformed source points (`moved`) against `target_index`:
/// (pairs in source order, their squared distances). Runs in parallel.
pub(crate) fn nearest_within(
    moved: &[[f64; 3]],
    target_index: &NeighborIndex,
    max_corr: f64,
) -> Result<Matches> {
    let search = Search::Hybrid {
        radius: max_corr,
        max_nn: 1,
    };
    let hits = target_index.map_neighborhoods(moved, search, |_, nb| nb.first().copied())?;
    let mut pairs = Vec::new();
    let mut d2 = Vec::new();
    for (i, h) in hits.into_iter().enumerate() {
        if let Some((d, j)) = h {
            pairs.push((i, j as usize));
            d2.push(d);
        }
    }
    Ok((pairs, d2))
}

/// Builds the result from correspondences and their squared distances.
pub(crate) fn result_from(
    transformation: Transform,
    n_source: usize,
    pairs: Vec<(usize, usize)>,
    d2: &[f64],
) -> RegistrationResult {
    let (fitness, inlier_rmse) = if pairs.is_empty() || n_source == 0 {
        (0.0, 0.0)
    } else {
        let sum: f64 = d2.iter().sum();
        (
            pairs.len() as f64 / n_source as f64,
            (sum / pairs.len() as f64).sqrt(),
        )
    };
    RegistrationResult {
        transformation,
        fitness,
        inlier_rmse,
        correspondences: pairs,
    }
}

pub(crate) fn check_max_corr(max_corr: f64, what: &str) -> Result<()> {
    if max_corr.is_finite() && max_corr > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter(format!(
            "{what}: max_correspondence_distance must be finite and > 0, got {max_corr}"
        )))
    }
}

/// Open3D `evaluate_registration(source, target, max_corr, T)`.
///
/// `target_index` is the neighbour index of the target cloud (built once by the caller).
/// Errors: a non-positive threshold or a non-finite transform.
pub fn evaluate_registration(
    source: &[[f64; 3]],
    target_index: &NeighborIndex,
    max_corr: f64,
    transformation: &Transform,
) -> Result<RegistrationResult> {
    check_max_corr(max_corr, "evaluate_registration")?;
    check_transform(transformation, "evaluate_registration")?;
    let moved: Vec<[f64; 3]> = source
        .iter()
        .map(|p| transform_point(transformation, p))
        .collect();
    let (pairs, d2) = nearest_within(&moved, target_index, max_corr)?;
    Ok(result_from(*transformation, source.len(), pairs, &d2))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registration::IDENTITY;

    #[test]
    fn shifted_copy_has_full_fitness_and_rmse_equal_to_the_shift() {
        let pts: Vec<[f64; 3]> = (0..50)
            .map(|i| [i as f64 * 0.1, (i % 7) as f64 * 0.1, 0.0])
            .collect();
        let idx = NeighborIndex::new(&pts).unwrap();
        let mut t = IDENTITY;
        t[2][3] = 0.01;
        let r = evaluate_registration(&pts, &idx, 0.02, &t).unwrap();
        assert_eq!(r.fitness, 1.0);
        assert!((r.inlier_rmse - 0.01).abs() < 1e-15);
        let r = evaluate_registration(&pts, &idx, 0.005, &t).unwrap();
        assert_eq!((r.fitness, r.inlier_rmse), (0.0, 0.0));
    }
}
