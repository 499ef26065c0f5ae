//! Point-to-plane ICP constrained to a rotation about a known axis (ALGORITHMS.md §11.4, the
//! turntable prior).
//!
//! On a turntable every relative pose between two frames is a rotation about the turntable
//! axis, so once the axis is calibrated only the angle is unknown. Free 6-DOF ICP on a fruit —
//! nearly a surface of revolution — slides along the poorly constrained directions and the
//! errors add up around the turn; with one degree of freedom the off-axis rotation and the
//! translation are exact by construction, and the angle is what the data pin down.
//!
//! Loop: x_i = R_u(φ)·(T₀·s_i − a) + a, nearest target point q_i within max_corr, residual
//! r_i = (x_i − q_i)·n_i, Jacobian J_i = (u × (x_i − a))·n_i, Gauss–Newton step
//! Δφ = −ΣJr / ΣJ², stop when |Δφ| < `angle_tolerance` or after `max_iteration` steps.

use super::evaluate::{check_max_corr, nearest_within, result_from};
use super::{RegistrationResult, Transform, check_transform, compose, transform_point};
use crate::error::{Error, Result};
use crate::search::NeighborIndex;

/// A rotation axis: a point on it and its direction (normalised on use).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axis {
    /// A point on the axis.
    pub point: [f64; 3],
    /// The axis direction; rotations are counter-clockwise about it (right-hand rule).
    pub direction: [f64; 3],
}

impl Axis {
    /// The rigid transform rotating by `angle` radians about this axis (Rodrigues).
    pub fn rotation(&self, angle: f64) -> Transform {
        let d = self.direction;
        let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let u = d.map(|x| x / l);
        let (s, c) = angle.sin_cos();
        let k = [[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]];
        let mut r = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                let kk: f64 = (0..3).map(|m| k[i][m] * k[m][j]).sum();
                r[i][j] = f64::from(u8::from(i == j)) + s * k[i][j] + (1.0 - c) * kk;
            }
        }
        let a = self.point;
        let mut t = super::IDENTITY;
        for i in 0..3 {
            t[i][..3].copy_from_slice(&r[i]);
            t[i][3] = a[i] - (0..3).map(|j| r[i][j] * a[j]).sum::<f64>();
        }
        t
    }
}

/// Parameters of [`axis_icp`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisIcpParams {
    /// The rotation axis, in the target frame.
    pub axis: Axis,
    /// Correspondence threshold (metres): pairs need d² < max_corr².
    pub max_correspondence_distance: f64,
    /// Start transform (source → target); the result is R_u(φ)·init.
    pub init: Transform,
    /// Maximum number of Gauss–Newton steps.
    pub max_iteration: usize,
    /// Stop when the angle step is below this (radians).
    pub angle_tolerance: f64,
    /// Weight w of a prior that keeps φ near 0 (the init): the cost is
    /// Σ r_i² + w·#pairs·φ², i.e. w = (σ_r / σ_φ)² for a residual noise σ_r (metres) and an
    /// init angle uncertainty σ_φ (radians). 0: no prior.
    pub prior_weight: f64,
}

/// Result of [`axis_icp`]: the registration and the angle φ (radians) added to `init`.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisIcpResult {
    /// Transform R_u(φ)·init, with the fitness and rmse of its last evaluation.
    pub result: RegistrationResult,
    /// φ in radians.
    pub angle: f64,
}

/// Point-to-plane ICP over the single angle about `params.axis` (module documentation).
///
/// `target_index` is built over `target`; `target_normals` are unit length.
/// Errors: a bad threshold, a non-finite init or axis, a zero axis direction, or mismatched
/// normals.
pub fn axis_icp(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    target_normals: &[[f64; 3]],
    target_index: &NeighborIndex,
    params: &AxisIcpParams,
) -> Result<AxisIcpResult> {
    check_max_corr(params.max_correspondence_distance, "axis_icp")?;
    check_transform(&params.init, "axis_icp init")?;
    let ax = params.axis;
    let d = ax.direction;
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if !(len.is_finite() && len > 0.0) || ax.point.iter().any(|v| !v.is_finite()) {
        return Err(Error::InvalidParameter(format!(
            "axis_icp: the axis must be finite with a non-zero direction, got {ax:?}"
        )));
    }
    if target_normals.len() != target.len() || target_index.len() != target.len() {
        return Err(Error::InvalidInput(format!(
            "axis_icp: {} target points, {} normals, an index over {}",
            target.len(),
            target_normals.len(),
            target_index.len()
        )));
    }
    let u = d.map(|x| x / len);
    let a = ax.point;
    let start: Vec<[f64; 3]> = source
        .iter()
        .map(|p| transform_point(&params.init, p))
        .collect();
    let max_corr = params.max_correspondence_distance;
    let mut angle = 0.0;
    let mut moved = start.clone();
    let (mut pairs, mut d2) = nearest_within(&moved, target_index, max_corr)?;
    for _ in 0..params.max_iteration {
        let (mut jj, mut jr) = (0.0, 0.0);
        for &(i, j) in &pairs {
            let x = moved[i];
            let n = target_normals[j];
            let q = target[j];
            let r = (x[0] - q[0]) * n[0] + (x[1] - q[1]) * n[1] + (x[2] - q[2]) * n[2];
            let v = [x[0] - a[0], x[1] - a[1], x[2] - a[2]];
            let c = [
                u[1] * v[2] - u[2] * v[1],
                u[2] * v[0] - u[0] * v[2],
                u[0] * v[1] - u[1] * v[0],
            ];
            let jac = c[0] * n[0] + c[1] * n[1] + c[2] * n[2];
            jj += jac * jac;
            jr += jac * r;
        }
        let lambda = params.prior_weight * pairs.len() as f64;
        jj += lambda;
        jr += lambda * angle;
        if jj.is_nan() || jj <= 0.0 {
            break;
        }
        let step = -jr / jj;
        if !step.is_finite() {
            break;
        }
        angle += step;
        let rot = ax.rotation(angle);
        moved = start.iter().map(|p| transform_point(&rot, p)).collect();
        (pairs, d2) = nearest_within(&moved, target_index, max_corr)?;
        if step.abs() < params.angle_tolerance {
            break;
        }
    }
    let transformation = compose(&ax.rotation(angle), &params.init);
    Ok(AxisIcpResult {
        result: result_from(transformation, source.len(), pairs, &d2),
        angle,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_fixes_the_axis_and_turns_by_the_angle() {
        let ax = Axis {
            point: [0.1, -0.2, 0.3],
            direction: [0.0, 0.0, 2.0],
        };
        let t = ax.rotation(0.5);
        let p = transform_point(&t, &[0.1, -0.2, 1.0]);
        assert!((p[0] - 0.1).abs() < 1e-15 && (p[1] + 0.2).abs() < 1e-15);
        let q = transform_point(&t, &[1.1, -0.2, 0.0]);
        assert!((q[0] - 0.1 - 0.5f64.cos()).abs() < 1e-12);
        assert!((q[1] + 0.2 - 0.5f64.sin()).abs() < 1e-12);
    }

    #[test]
    fn recovers_a_rotation_about_an_off_origin_axis() {
        // An ellipsoid-like bumpy blob; target = source turned by 0.2 rad about the axis.
        let mut src = Vec::new();
        let mut nrm = Vec::new();
        for i in 0..60 {
            for j in 1..30 {
                let (th, ph) = (i as f64 * 0.1047, j as f64 * 0.1047);
                let r = 1.0 + 0.1 * (3.0 * th).sin() * ph.sin();
                let p = [
                    r * ph.sin() * th.cos() * 1.3,
                    r * ph.sin() * th.sin(),
                    r * ph.cos(),
                ];
                src.push([p[0] + 0.5, p[1], p[2]]);
                let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                nrm.push(p.map(|x| x / l));
            }
        }
        let ax = Axis {
            point: [0.5, 0.0, 0.0],
            direction: [0.0, 0.0, 1.0],
        };
        let truth = ax.rotation(0.2);
        let tgt: Vec<[f64; 3]> = src.iter().map(|p| transform_point(&truth, p)).collect();
        let tn: Vec<[f64; 3]> = nrm
            .iter()
            .map(|n| super::super::rotate_vector(&truth, n))
            .collect();
        let idx = NeighborIndex::new(&tgt).unwrap();
        let r = axis_icp(
            &src,
            &tgt,
            &tn,
            &idx,
            &AxisIcpParams {
                axis: ax,
                max_correspondence_distance: 0.5,
                init: ax.rotation(0.17),
                max_iteration: 50,
                angle_tolerance: 1e-10,
                prior_weight: 0.0,
            },
        )
        .unwrap();
        assert!((r.angle - 0.03).abs() < 1e-6, "{}", r.angle);
        assert!(r.result.fitness > 0.99);
    }
}
