//! Open3D `registration_ransac_based_on_feature_matching` (ALGORITHMS.md §11.2), deterministic.
//!
//! Loop (it < est_k, est_k starting at max_iteration): draw ransac_n correspondences uniformly
//! with replacement, estimate T by Umeyama without scale, run the checkers, validate T on all
//! source points (nearest target within max_corr: fitness, rmse), keep it when it is better
//! (higher fitness, or equal fitness and lower rmse), and on every improvement lower
//! est_k = ⌈log(1 − confidence)/log(1 − ωⁿ)⌉ with ω the fraction of correspondences that T
//! brings within max_corr.
//!
//! Determinism with parallelism: iteration `it` draws from its own stream — a ChaCha8Rng seeded
//! with `seed`, stream = it / 32, drawn in order within each block of 32 iterations — so the
//! hypotheses do not depend on the thread count. Iterations are evaluated speculatively in
//! parallel batches and then reduced **in iteration order**, applying the early exit exactly as
//! a sequential loop would; the result equals that of the sequential algorithm.

use super::correspondence::{CorrespondenceParams, correspondences_from_features};
use super::evaluate::{check_max_corr, evaluate_registration};
use super::icp::estimate_point_to_point;
use super::{RegistrationResult, Transform, rotate_vector, transform_point};
use crate::error::{Error, Result};
use crate::search::{NeighborBuf, NeighborIndex, Search};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// A pruning test run on each sampled hypothesis before the costly validation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Checker {
    /// Open3D `CorrespondenceCheckerBasedOnEdgeLength(sim)`: every pair of sampled points must
    /// have ‖sₐ−s_b‖ ≥ sim·‖tₐ−t_b‖ and ‖tₐ−t_b‖ ≥ sim·‖sₐ−s_b‖.
    EdgeLength(f64),
    /// Open3D `CorrespondenceCheckerBasedOnDistance(τ)`: every ‖T·s − t‖ ≤ τ.
    Distance(f64),
    /// Open3D `CorrespondenceCheckerBasedOnNormal(θ)` (radians): every n_t·(R·n_s) ≥ cos θ.
    /// Needs both clouds' normals.
    Normal(f64),
}

/// Open3D `RANSACConvergenceCriteria`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacCriteria {
    /// Maximum number of iterations.
    pub max_iteration: usize,
    /// Desired probability of drawing at least one all-inlier sample (0..1).
    pub confidence: f64,
}

impl Default for RansacCriteria {
    /// Open3D's defaults: 100000 iterations, confidence 0.999.
    fn default() -> Self {
        RansacCriteria {
            max_iteration: 100_000,
            confidence: 0.999,
        }
    }
}

/// Parameters of [`registration_ransac_based_on_correspondence`] and
/// [`registration_ransac_based_on_feature_matching`].
#[derive(Debug, Clone, PartialEq)]
pub struct RansacParams {
    /// Validation threshold (metres): inliers have d² < max_corr².
    pub max_correspondence_distance: f64,
    /// Sample size (≥ 3).
    pub ransac_n: usize,
    /// Checkers, all of which must pass.
    pub checkers: Vec<Checker>,
    /// Stopping rule.
    pub criteria: RansacCriteria,
    /// Feature matching (feature-based entry point only).
    pub matching: CorrespondenceParams,
    /// Seed of the ChaCha8 streams.
    pub seed: u64,
}

impl Default for RansacParams {
    /// The Open3D tutorial at a 5 mm voxel: max_corr 1.5v, ransac_n 3, EdgeLength(0.9) and
    /// Distance(1.5v), (100000, 0.999), mutual filter, seed 0.
    fn default() -> Self {
        let v = 0.005;
        RansacParams {
            max_correspondence_distance: 1.5 * v,
            ransac_n: 3,
            checkers: vec![Checker::EdgeLength(0.9), Checker::Distance(1.5 * v)],
            criteria: RansacCriteria::default(),
            matching: CorrespondenceParams::default(),
            seed: 0,
        }
    }
}

/// Point clouds of one registration problem, borrowed.
#[derive(Debug, Clone, Copy)]
pub struct RansacInput<'a> {
    /// Source positions.
    pub source: &'a [[f64; 3]],
    /// Target positions.
    pub target: &'a [[f64; 3]],
    /// Source normals (only the normal checker uses them).
    pub source_normals: Option<&'a [[f64; 3]]>,
    /// Target normals (only the normal checker uses them).
    pub target_normals: Option<&'a [[f64; 3]]>,
    /// Neighbour index over `target`.
    pub target_index: &'a NeighborIndex,
}

/// Iterations per RNG stream block.
const BLOCK: usize = 32;
/// Iterations evaluated speculatively per parallel batch.
const BATCH: usize = 1024;

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn passes(
    checker: &Checker,
    input: &RansacInput,
    sample: &[(usize, usize)],
    t: &Transform,
) -> bool {
    match *checker {
        Checker::EdgeLength(sim) => {
            for a in 0..sample.len() {
                for b in a + 1..sample.len() {
                    let ds = dist(&input.source[sample[a].0], &input.source[sample[b].0]);
                    let dt = dist(&input.target[sample[a].1], &input.target[sample[b].1]);
                    if ds < sim * dt || dt < sim * ds {
                        return false;
                    }
                }
            }
            true
        }
        Checker::Distance(tau) => sample
            .iter()
            .all(|&(i, j)| dist(&transform_point(t, &input.source[i]), &input.target[j]) <= tau),
        Checker::Normal(theta) => {
            let (Some(ns), Some(nt)) = (input.source_normals, input.target_normals) else {
                return false;
            };
            let c = theta.cos();
            sample.iter().all(|&(i, j)| {
                let n = rotate_vector(t, &ns[i]);
                (n[0] * nt[j][0] + n[1] * nt[j][1]) + n[2] * nt[j][2] >= c
            })
        }
    }
}

/// Fitness and rmse of `t` over all source points (sequential; called inside parallel tasks).
fn validate(
    input: &RansacInput,
    t: &Transform,
    max_corr: f64,
    buf: &mut NeighborBuf,
) -> (f64, f64) {
    let search = Search::Hybrid {
        radius: max_corr,
        max_nn: 1,
    };
    let (mut n, mut sum) = (0usize, 0.0);
    for p in input.source {
        input
            .target_index
            .search_into(&transform_point(t, p), search, buf);
        if let Some(&d) = buf.sq_dists.first() {
            n += 1;
            sum += d;
        }
    }
    if n == 0 {
        (0.0, 0.0)
    } else {
        (
            n as f64 / input.source.len() as f64,
            (sum / n as f64).sqrt(),
        )
    }
}

/// One validated hypothesis of a batch.
struct Hypothesis {
    it: usize,
    t: Transform,
    fitness: f64,
    rmse: f64,
}

/// Open3D `registration_ransac_based_on_correspondence`: RANSAC over given (source, target)
/// correspondences. Returns the best hypothesis, re-evaluated with its correspondence set; an
/// empty result (identity, fitness 0) when there are fewer correspondences than ransac_n or no
/// hypothesis passes the checkers.
pub fn registration_ransac_based_on_correspondence(
    input: &RansacInput,
    corres: &[(usize, usize)],
    params: &RansacParams,
) -> Result<RegistrationResult> {
    let max_corr = params.max_correspondence_distance;
    check_max_corr(max_corr, "RANSAC")?;
    if params.ransac_n < 3 {
        return Err(Error::InvalidParameter(format!(
            "RANSAC: ransac_n must be >= 3, got {}",
            params.ransac_n
        )));
    }
    if !(params.criteria.confidence > 0.0 && params.criteria.confidence < 1.0) {
        return Err(Error::InvalidParameter(format!(
            "RANSAC: confidence must lie in (0, 1), got {}",
            params.criteria.confidence
        )));
    }
    if input.target_index.len() != input.target.len() {
        return Err(Error::InvalidInput(format!(
            "RANSAC: the neighbour index covers {} points but the target has {}",
            input.target_index.len(),
            input.target.len()
        )));
    }
    if let Some(&(i, j)) = corres
        .iter()
        .find(|&&(i, j)| i >= input.source.len() || j >= input.target.len())
    {
        return Err(Error::InvalidInput(format!(
            "RANSAC: correspondence ({i}, {j}) is out of range ({} source, {} target points)",
            input.source.len(),
            input.target.len()
        )));
    }
    if params
        .checkers
        .iter()
        .any(|c| matches!(c, Checker::Normal(_)))
        && (input.source_normals.map(<[_]>::len) != Some(input.source.len())
            || input.target_normals.map(<[_]>::len) != Some(input.target.len()))
    {
        return Err(Error::InvalidInput(
            "RANSAC: the normal checker needs normals on both clouds".into(),
        ));
    }
    if corres.len() < params.ransac_n || input.source.is_empty() {
        return Ok(RegistrationResult::default());
    }
    let n = params.ransac_n;
    let max_iter = params.criteria.max_iteration;
    let log_conf = (1.0 - params.criteria.confidence).ln();
    let mut est_k = max_iter;
    let mut best: Option<Hypothesis> = None;
    let mut start = 0;
    while start < est_k.min(max_iter) {
        let end = (start + BATCH).min(est_k).min(max_iter);
        let first_block = start / BLOCK;
        let last_block = end.div_ceil(BLOCK);
        let found: Vec<Vec<Hypothesis>> = (first_block..last_block)
            .into_par_iter()
            .map_init(NeighborBuf::new, |buf, b| {
                let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
                rng.set_stream(b as u64);
                let mut sample = vec![(0usize, 0usize); n];
                let mut out = Vec::new();
                for it in b * BLOCK..(b + 1) * BLOCK {
                    for s in sample.iter_mut() {
                        *s = corres[rng.random_range(0..corres.len())];
                    }
                    if it < start || it >= end {
                        continue;
                    }
                    let t = estimate_point_to_point(input.source, input.target, &sample);
                    if !params
                        .checkers
                        .iter()
                        .all(|c| passes(c, input, &sample, &t))
                    {
                        continue;
                    }
                    let (fitness, rmse) = validate(input, &t, max_corr, buf);
                    out.push(Hypothesis {
                        it,
                        t,
                        fitness,
                        rmse,
                    });
                }
                out
            })
            .collect();
        for h in found.into_iter().flatten() {
            if h.it >= est_k {
                break;
            }
            let better = best.as_ref().is_none_or(|b| {
                h.fitness > b.fitness || (h.fitness == b.fitness && h.rmse < b.rmse)
            });
            if !better {
                continue;
            }
            let good = corres
                .iter()
                .filter(|&&(i, j)| {
                    dist(&transform_point(&h.t, &input.source[i]), &input.target[j]) < max_corr
                })
                .count();
            let omega = good as f64 / corres.len() as f64;
            let k = log_conf / (1.0 - omega.powi(n as i32)).ln();
            if k.is_finite() && k >= 0.0 && k < est_k as f64 {
                est_k = k.ceil() as usize;
            }
            best = Some(h);
        }
        start = end;
    }
    match best {
        None => Ok(RegistrationResult::default()),
        Some(h) => evaluate_registration(input.source, input.target_index, max_corr, &h.t),
    }
}

/// Open3D `registration_ransac_based_on_feature_matching`: matches the features
/// ([`correspondences_from_features`] with `params.matching`), then runs
/// [`registration_ransac_based_on_correspondence`]. Features are parallel to the points.
pub fn registration_ransac_based_on_feature_matching<const D: usize>(
    input: &RansacInput,
    source_features: &[[f64; D]],
    target_features: &[[f64; D]],
    params: &RansacParams,
) -> Result<RegistrationResult> {
    if source_features.len() != input.source.len() || target_features.len() != input.target.len() {
        return Err(Error::InvalidInput(format!(
            "RANSAC: {} / {} features for {} / {} points",
            source_features.len(),
            target_features.len(),
            input.source.len(),
            input.target.len()
        )));
    }
    let corres = correspondences_from_features(source_features, target_features, &params.matching)?;
    registration_ransac_based_on_correspondence(input, &corres, params)
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use crate::registration::icp::vector6_to_transform;

    #[test]
    fn recovers_a_rigid_motion_from_noisy_correspondences_deterministically() {
        let src: Vec<[f64; 3]> = (0..300)
            .map(|i| {
                let f = i as f64;
                [(f * 0.37).sin(), (f * 0.71).cos(), (f * 0.13).sin() * 2.0]
            })
            .collect();
        let t = vector6_to_transform(&[0.3, -0.2, 0.5, 0.4, 0.1, -0.3]);
        let dst: Vec<[f64; 3]> = src.iter().map(|p| transform_point(&t, p)).collect();
        // 40 % outliers: wrong partners.
        let corres: Vec<(usize, usize)> = (0..300)
            .map(|i| {
                if i % 5 < 2 {
                    (i, (i * 7 + 13) % 300)
                } else {
                    (i, i)
                }
            })
            .collect();
        let idx = NeighborIndex::new(&dst).unwrap();
        let input = RansacInput {
            source: &src,
            target: &dst,
            source_normals: None,
            target_normals: None,
            target_index: &idx,
        };
        let params = RansacParams {
            max_correspondence_distance: 0.01,
            checkers: vec![Checker::EdgeLength(0.9), Checker::Distance(0.01)],
            seed: 7,
            ..Default::default()
        };
        let a = registration_ransac_based_on_correspondence(&input, &corres, &params).unwrap();
        let b = registration_ransac_based_on_correspondence(&input, &corres, &params).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.fitness, 1.0);
        for i in 0..3 {
            for j in 0..4 {
                assert!((a.transformation[i][j] - t[i][j]).abs() < 1e-9);
            }
        }
    }
}
