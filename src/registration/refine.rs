//! Choosing among ICP fixpoints: a deterministic local search over restarts of
//! [`registration_icp`].
//!
//! Point-to-plane ICP with a hard correspondence threshold has many fixpoints close together:
//! each one is the least-squares optimum of its own correspondence set, and which one a run
//! reaches depends on where it starts. On Open3D's cloud_bin_0/1 pair, starts 1–4° apart end on
//! fixpoints up to 0.09° apart with different fitness, so "RANSAC, then ICP" alone is not
//! reproducible across RANSAC results (nor is Open3D's own RANSAC).
//!
//! [`refine_icp`] runs ICP from the start, then repeatedly restarts it from the current best
//! transform nudged by ±δ about each rotation axis and along each translation axis (12 restarts
//! per round, run in parallel and reduced in a fixed order), keeping a restart when it is better by
//! Open3D's rule (higher fitness, or equal fitness and lower rmse). Rounds repeat while they
//! improve; the step schedule goes from coarse to fine. The result is again an ordinary ICP
//! fixpoint, the best one found near the start.

use super::icp::{IcpParams, registration_icp, vector6_to_transform};
use super::{RegistrationResult, compose};
use crate::error::{Error, Result};
use crate::search::NeighborIndex;
use rayon::prelude::*;

/// Parameters of [`refine_icp`].
#[derive(Debug, Clone, PartialEq)]
pub struct RefineParams {
    /// Perturbation sizes, coarse to fine: (rotation in degrees, translation in metres).
    pub steps: Vec<(f64, f64)>,
    /// Maximum rounds per step size.
    pub max_rounds: usize,
}

impl Default for RefineParams {
    /// Steps (1°, 10 mm), (0.3°, 3 mm), (0.1°, 1 mm); at most 10 rounds each.
    fn default() -> Self {
        RefineParams {
            steps: vec![(1.0, 0.01), (0.3, 0.003), (0.1, 0.001)],
            max_rounds: 10,
        }
    }
}

/// ICP from `params.init`, then the restart search of the module documentation.
///
/// Arguments as [`registration_icp`]. Errors: those of [`registration_icp`], or a non-finite or
/// negative step.
pub fn refine_icp(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    target_normals: Option<&[[f64; 3]]>,
    target_index: &NeighborIndex,
    params: &IcpParams,
    refine: &RefineParams,
) -> Result<RegistrationResult> {
    if let Some(&(a, t)) = refine
        .steps
        .iter()
        .find(|(a, t)| !(a.is_finite() && t.is_finite() && *a >= 0.0 && *t >= 0.0))
    {
        return Err(Error::InvalidParameter(format!(
            "refine_icp: step ({a}°, {t} m) must be finite and non-negative"
        )));
    }
    let mut best = registration_icp(source, target, target_normals, target_index, params)?;
    for &(deg, metres) in &refine.steps {
        for _ in 0..refine.max_rounds {
            let base = best.transformation;
            let tries: Vec<Result<RegistrationResult>> = (0..12)
                .into_par_iter()
                .map(|k| {
                    let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                    let mut x = [0.0; 6];
                    if k < 6 {
                        x[k / 2] = sign * deg.to_radians();
                    } else {
                        x[3 + (k - 6) / 2] = sign * metres;
                    }
                    let start = compose(&vector6_to_transform(&x), &base);
                    registration_icp(
                        source,
                        target,
                        target_normals,
                        target_index,
                        &IcpParams {
                            init: start,
                            ..*params
                        },
                    )
                })
                .collect();
            let mut improved = false;
            for r in tries {
                let r = r?;
                if r.is_better_than(&best) {
                    best = r;
                    improved = true;
                }
            }
            if !improved {
                break;
            }
        }
    }
    Ok(best)
}
