//! Open3D `registration_icp` (ALGORITHMS.md §11.3): point-to-point and point-to-plane ICP.
//!
//! Loop (as Open3D): transform the source by T_init, find correspondences (nearest target point
//! within max_corr, [`super::evaluate`]), then per iteration estimate ΔT on the current
//! correspondences, set T ← ΔT·T, move the working copy of the source by ΔT, re-evaluate, and
//! stop when |Δfitness| < relative_fitness **and** |Δrmse| < relative_rmse, or after
//! max_iteration iterations. The result's fitness and rmse are those of the last evaluation.

use super::evaluate::{check_max_corr, nearest_within, result_from};
use super::{IDENTITY, RegistrationResult, Transform, check_transform, compose, transform_point};
use crate::error::{Error, Result};
use crate::search::NeighborIndex;
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

/// How ΔT is estimated from the correspondences.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum IcpEstimation {
    /// Umeyama/Kabsch without scale (Open3D `TransformationEstimationPointToPoint(False)`).
    PointToPoint,
    /// Linearised point-to-plane on the target normals (Open3D
    /// `TransformationEstimationPointToPlane()`, L2 kernel).
    #[default]
    PointToPlane,
}

/// Open3D `ICPConvergenceCriteria`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpCriteria {
    /// Stop when |Δfitness| is below this (together with the rmse test).
    pub relative_fitness: f64,
    /// Stop when |Δrmse| is below this (together with the fitness test).
    pub relative_rmse: f64,
    /// Maximum number of iterations.
    pub max_iteration: usize,
}

impl IcpCriteria {
    /// Whether an iteration from `prev` to `next` has converged: both |Δfitness| and |Δrmse|
    /// below their thresholds (Open3D's rule).
    pub fn converged(&self, prev: &RegistrationResult, next: &RegistrationResult) -> bool {
        (prev.fitness - next.fitness).abs() < self.relative_fitness
            && (prev.inlier_rmse - next.inlier_rmse).abs() < self.relative_rmse
    }
}

impl Default for IcpCriteria {
    /// Open3D's defaults: 1e-6, 1e-6, 30.
    fn default() -> Self {
        IcpCriteria {
            relative_fitness: 1e-6,
            relative_rmse: 1e-6,
            max_iteration: 30,
        }
    }
}

/// Parameters of [`registration_icp`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpParams {
    /// Correspondence threshold (metres): pairs need d² < max_corr².
    pub max_correspondence_distance: f64,
    /// Start transform.
    pub init: Transform,
    /// ΔT estimation.
    pub estimation: IcpEstimation,
    /// Stopping rule.
    pub criteria: IcpCriteria,
}

impl Default for IcpParams {
    /// 0.02 m (4 voxels at 5 mm), identity start, point-to-plane, Open3D's criteria.
    fn default() -> Self {
        IcpParams {
            max_correspondence_distance: 0.02,
            init: IDENTITY,
            estimation: IcpEstimation::PointToPlane,
            criteria: IcpCriteria::default(),
        }
    }
}

/// Umeyama without scale on pairs (source, target): the T minimising Σ‖R·s + t − q‖².
/// Fewer than one pair gives the identity.
pub fn estimate_point_to_point(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    pairs: &[(usize, usize)],
) -> Transform {
    if pairs.is_empty() {
        return IDENTITY;
    }
    let n = pairs.len() as f64;
    let mut ms = Vector3::zeros();
    let mut mt = Vector3::zeros();
    for &(i, j) in pairs {
        ms += Vector3::from(source[i]);
        mt += Vector3::from(target[j]);
    }
    ms /= n;
    mt /= n;
    // Σ = (1/n)·Σ (q − q̄)(s − s̄)ᵀ (Eigen::umeyama's orientation).
    let mut sigma = Matrix3::zeros();
    for &(i, j) in pairs {
        let ds = Vector3::from(source[i]) - ms;
        let dt = Vector3::from(target[j]) - mt;
        sigma += dt * ds.transpose();
    }
    sigma /= n;
    let svd = sigma.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return IDENTITY;
    };
    let mut s = Matrix3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * v_t;
    let t = mt - r * ms;
    to_transform(&r, &t)
}

fn to_transform(r: &Matrix3<f64>, t: &Vector3<f64>) -> Transform {
    let mut out = IDENTITY;
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = r[(i, j)];
        }
        out[i][3] = t[i];
    }
    out
}

/// Open3D `TransformVector6dToMatrix4d`: ξ = (α, β, γ, tx, ty, tz) → [Rz(γ)·Ry(β)·Rx(α) | t].
pub fn vector6_to_transform(x: &[f64; 6]) -> Transform {
    let rot = |axis: Vector3<f64>, a: f64| {
        *nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_unchecked(axis), a).matrix()
    };
    let r = rot(Vector3::z(), x[2]) * rot(Vector3::y(), x[1]) * rot(Vector3::x(), x[0]);
    to_transform(&r, &Vector3::new(x[3], x[4], x[5]))
}

/// One Gauss–Newton step of point-to-plane: solves (JᵀJ)ξ = −Jᵀr with r = (s − q)·n_q and
/// J = [(s × n_q)ᵀ, n_qᵀ]; a singular system gives the identity.
pub fn estimate_point_to_plane(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    target_normals: &[[f64; 3]],
    pairs: &[(usize, usize)],
) -> Transform {
    let mut jtj = Matrix6::<f64>::zeros();
    let mut jtr = Vector6::<f64>::zeros();
    for &(i, j) in pairs {
        let s = Vector3::from(source[i]);
        let q = Vector3::from(target[j]);
        let n = Vector3::from(target_normals[j]);
        let r = (s - q).dot(&n);
        let c = s.cross(&n);
        let jac = Vector6::new(c[0], c[1], c[2], n[0], n[1], n[2]);
        jtj += jac * jac.transpose();
        jtr += jac * r;
    }
    solve_step(&jtj, &jtr)
}

/// Solves (JᵀJ)ξ = −Jᵀr (Cholesky, LU fallback) and returns ΔT; a singular or non-finite
/// system gives the identity. Shared by the point-to-plane and coloured ICP steps.
pub(super) fn solve_step(jtj: &Matrix6<f64>, jtr: &Vector6<f64>) -> Transform {
    let rhs = -jtr;
    let x = match jtj.cholesky() {
        Some(ch) => ch.solve(&rhs),
        None => match jtj.lu().solve(&rhs) {
            Some(x) => x,
            None => return IDENTITY,
        },
    };
    if x.iter().any(|v| !v.is_finite()) {
        return IDENTITY;
    }
    vector6_to_transform(&[x[0], x[1], x[2], x[3], x[4], x[5]])
}

/// Open3D `registration_icp(source, target, max_corr, init, estimation, criteria)`.
///
/// `target_index` is built over `target`; point-to-plane needs `target_normals` (unit length).
/// Errors: bad threshold, non-finite init, or point-to-plane without (matching) target normals.
pub fn registration_icp(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    target_normals: Option<&[[f64; 3]]>,
    target_index: &NeighborIndex,
    params: &IcpParams,
) -> Result<RegistrationResult> {
    check_max_corr(params.max_correspondence_distance, "registration_icp")?;
    check_transform(&params.init, "registration_icp init")?;
    if target_index.len() != target.len() {
        return Err(Error::InvalidInput(format!(
            "registration_icp: the neighbour index covers {} points but the target has {}",
            target_index.len(),
            target.len()
        )));
    }
    let normals = match (params.estimation, target_normals) {
        (IcpEstimation::PointToPlane, None) => {
            return Err(Error::InvalidInput(
                "registration_icp: point-to-plane needs target normals".into(),
            ));
        }
        (_, Some(n)) if n.len() != target.len() => {
            return Err(Error::InvalidInput(format!(
                "registration_icp: {} target normals for {} target points",
                n.len(),
                target.len()
            )));
        }
        (_, n) => n,
    };
    let max_corr = params.max_correspondence_distance;
    let mut transformation = params.init;
    let mut moved: Vec<[f64; 3]> = source
        .iter()
        .map(|p| transform_point(&transformation, p))
        .collect();
    let (pairs, d2) = nearest_within(&moved, target_index, max_corr)?;
    let mut result = result_from(transformation, source.len(), pairs, &d2);
    for _ in 0..params.criteria.max_iteration {
        let update = match (params.estimation, normals) {
            (IcpEstimation::PointToPlane, Some(n)) => {
                estimate_point_to_plane(&moved, target, n, &result.correspondences)
            }
            _ => estimate_point_to_point(&moved, target, &result.correspondences),
        };
        transformation = compose(&update, &transformation);
        for p in moved.iter_mut() {
            *p = transform_point(&update, p);
        }
        let (pairs, d2) = nearest_within(&moved, target_index, max_corr)?;
        let next = result_from(transformation, source.len(), pairs, &d2);
        let done = params.criteria.converged(&result, &next);
        result = next;
        if done {
            break;
        }
    }
    Ok(result)
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;

    #[test]
    fn vector6_is_rz_ry_rx() {
        let t = vector6_to_transform(&[0.1, 0.0, 0.0, 1.0, 2.0, 3.0]);
        assert!((t[1][1] - 0.1f64.cos()).abs() < 1e-15 && (t[2][1] - 0.1f64.sin()).abs() < 1e-15);
        let a = vector6_to_transform(&[0.1, 0.2, 0.3, 0.0, 0.0, 0.0]);
        let (x, y, z) = (
            vector6_to_transform(&[0.1, 0.0, 0.0, 0.0, 0.0, 0.0]),
            vector6_to_transform(&[0.0, 0.2, 0.0, 0.0, 0.0, 0.0]),
            vector6_to_transform(&[0.0, 0.0, 0.3, 0.0, 0.0, 0.0]),
        );
        let b = compose(&z, &compose(&y, &x));
        for i in 0..4 {
            for j in 0..4 {
                assert!((a[i][j] - b[i][j]).abs() < 1e-15);
            }
        }
        assert_eq!(t[0][3], 1.0);
    }

    #[test]
    fn point_to_point_recovers_a_known_transform() {
        let src: Vec<[f64; 3]> = (0..40)
            .map(|i| {
                let f = i as f64;
                [(f * 0.37).sin(), (f * 0.71).cos(), (f * 0.13).sin() * 2.0]
            })
            .collect();
        let t = vector6_to_transform(&[0.2, -0.1, 0.3, 0.5, -0.2, 0.1]);
        let dst: Vec<[f64; 3]> = src.iter().map(|p| transform_point(&t, p)).collect();
        let pairs: Vec<(usize, usize)> = (0..40).map(|i| (i, i)).collect();
        let e = estimate_point_to_point(&src, &dst, &pairs);
        for i in 0..4 {
            for j in 0..4 {
                assert!((e[i][j] - t[i][j]).abs() < 1e-12, "{e:?} vs {t:?}");
            }
        }
    }
}
