//! The turntable axis and step from registered pairs ("axis from data", ALGORITHMS.md §11.4),
//! and the check that the pairs are one turntable's equal steps.
//!
//! Why: without the rig and the angles (`turntable.json`), nothing else tells whether the
//! pairwise registrations are right. Frames of one turn, in order, seen by one fixed camera,
//! are related by the same rotation about the same axis, so the pairs' rotation angles and
//! axes must agree; their spread is the evidence of a failed registration (on a fruit,
//! geometry alone slides to near-identity fits with scattered axes).
//!
//! For a relative pose (R, t): the axis direction is the rotation's axis-angle direction, the
//! signed angle is measured about the median axis, and a point on the axis solves
//! (I − R)·a = t in least squares over all pairs (the stacked system is rank 2: the minimum-norm
//! solution, by the SVD pseudo-inverse, is the axis point nearest the origin).

use super::{Axis, Transform};
use nalgebra::{DMatrix, DVector};

/// Tolerances of [`turn_consistency`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TurnTolerance {
    /// Largest allowed spread (max − min) of the pairs' rotation angles (degrees).
    pub max_angle_spread_deg: f64,
    /// Largest allowed angle between a pair's rotation axis and the median axis (degrees).
    pub max_axis_tilt_deg: f64,
    /// Smallest allowed median rotation (degrees): below it the axes are noise and the
    /// "turn" is a near-identity fit (the failure the check exists for).
    pub min_step_deg: f64,
}

impl Default for TurnTolerance {
    /// 2° of angle spread, 5° of axis tilt, a step of at least 1°.
    fn default() -> Self {
        TurnTolerance {
            max_angle_spread_deg: 2.0,
            max_axis_tilt_deg: 5.0,
            min_step_deg: 1.0,
        }
    }
}

/// The evidence of [`turn_consistency`] on a set of pairwise poses.
#[derive(Debug, Clone, PartialEq)]
pub struct TurnConsistency {
    /// Pairs judged.
    pub pairs: usize,
    /// Median rotation angle of the pairs (degrees, unsigned).
    pub median_angle_deg: f64,
    /// Smallest and largest rotation angle (degrees, unsigned).
    pub angle_range_deg: (f64, f64),
    /// Largest angle between a pair's axis and the median axis (degrees).
    pub worst_axis_tilt_deg: f64,
    /// The estimated turntable axis (direction: the median axis, oriented so that `step_deg`
    /// is negative; point: the least-squares axis point), None with fewer than 2 pairs.
    pub axis: Option<Axis>,
    /// Median signed rotation angle of the pairs about `axis` (degrees).
    pub step_deg: f64,
    /// Whether the spread and the tilt are within the tolerance and the step is not tiny.
    pub passed: bool,
    /// The tolerance applied.
    pub tolerance: TurnTolerance,
}

impl std::fmt::Display for TurnConsistency {
    /// "N pairs: rotations median M°, range A°..B°, worst axis T° off the median axis".
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} pairs: rotations median {:.2}°, range {:.2}°..{:.2}°, worst axis {:.1}° off the median axis (at most {}° of angle spread, {}° of axis tilt and a step of at least {}° wanted)",
            self.pairs,
            self.median_angle_deg,
            self.angle_range_deg.0,
            self.angle_range_deg.1,
            self.worst_axis_tilt_deg,
            self.tolerance.max_angle_spread_deg,
            self.tolerance.max_axis_tilt_deg,
            self.tolerance.min_step_deg
        )
    }
}

/// Axis-angle vector (radians) of a transform's rotation; near π the axis comes from the
/// symmetric part.
pub fn rotation_vector(t: &Transform) -> [f64; 3] {
    let tr = t[0][0] + t[1][1] + t[2][2];
    let angle = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos();
    let v = [t[2][1] - t[1][2], t[0][2] - t[2][0], t[1][0] - t[0][1]];
    if angle < 1e-12 {
        return v.map(|x| x / 2.0);
    }
    let s = angle.sin();
    if s.abs() < 1e-9 {
        let d = [t[0][0], t[1][1], t[2][2]];
        let i = (0..3).max_by(|&a, &b| d[a].total_cmp(&d[b])).unwrap_or(0);
        let mut axis = [0.0; 3];
        axis[i] = ((d[i] + 1.0) / 2.0).max(0.0).sqrt();
        for j in 0..3 {
            if j != i && axis[i] > 0.0 {
                axis[j] = (t[i][j] + t[j][i]) / (4.0 * axis[i]);
            }
        }
        return axis.map(|a| a * angle);
    }
    v.map(|x| x * angle / (2.0 * s))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Judges pairwise poses (each maps frame k into frame k−1, or any fixed order) as one
/// turntable's equal steps (module documentation) and estimates the axis and the step.
pub fn turn_consistency(poses: &[Transform], tolerance: &TurnTolerance) -> TurnConsistency {
    let rv: Vec<[f64; 3]> = poses.iter().map(rotation_vector).collect();
    let angles: Vec<f64> = rv
        .iter()
        .map(|w| {
            (w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
                .sqrt()
                .to_degrees()
        })
        .collect();
    let mut out = TurnConsistency {
        pairs: poses.len(),
        median_angle_deg: 0.0,
        angle_range_deg: (0.0, 0.0),
        worst_axis_tilt_deg: 0.0,
        axis: None,
        step_deg: 0.0,
        passed: false,
        tolerance: *tolerance,
    };
    if poses.len() < 2 {
        return out;
    }
    out.median_angle_deg = median(angles.clone());
    out.angle_range_deg = (
        angles.iter().copied().fold(f64::INFINITY, f64::min),
        angles.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    );
    // Unit axes, signed alike (toward the largest rotation vector's side), median per
    // component, normalised.
    let lead = rv
        .iter()
        .zip(&angles)
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(w, _)| *w)
        .unwrap_or([0.0, 0.0, 1.0]);
    let units: Vec<[f64; 3]> = rv
        .iter()
        .map(|w| {
            let l = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
            let u = if l > 0.0 { w.map(|x| x / l) } else { [0.0; 3] };
            let side = u[0] * lead[0] + u[1] * lead[1] + u[2] * lead[2];
            if side < 0.0 { u.map(|x| -x) } else { u }
        })
        .collect();
    let mut axis = [0.0; 3];
    for (a, x) in axis.iter_mut().enumerate() {
        *x = median(units.iter().map(|u| u[a]).collect());
    }
    let l = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    if l.is_nan() || l <= 0.0 {
        return out;
    }
    let mut axis = axis.map(|x| x / l);
    // The tilt compares unsigned axes, so a pair turning the other way shows in the step,
    // not here; a zero rotation has no axis and counts as 90° off.
    out.worst_axis_tilt_deg = rv
        .iter()
        .map(|w| {
            let lw = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
            if lw == 0.0 {
                return 90.0;
            }
            let d = (w[0] * axis[0] + w[1] * axis[1] + w[2] * axis[2]) / lw;
            d.abs().clamp(0.0, 1.0).acos().to_degrees()
        })
        .fold(0.0, f64::max);
    let mut step = median(
        rv.iter()
            .map(|w| (w[0] * axis[0] + w[1] * axis[1] + w[2] * axis[2]).to_degrees())
            .collect(),
    );
    if step > 0.0 {
        axis = axis.map(|x| -x);
        step = -step;
    }
    // (I − R_k)·a = t_k stacked; minimum-norm least squares.
    let n = poses.len();
    let mut m = DMatrix::<f64>::zeros(3 * n, 3);
    let mut b = DVector::<f64>::zeros(3 * n);
    for (k, t) in poses.iter().enumerate() {
        for i in 0..3 {
            for j in 0..3 {
                m[(3 * k + i, j)] = f64::from(u8::from(i == j)) - t[i][j];
            }
            b[3 * k + i] = t[i][3];
        }
    }
    let point = m
        .svd(true, true)
        .solve(&b, 1e-6)
        .ok()
        .filter(|x| x.iter().all(|v| v.is_finite()))
        .map(|x| [x[0], x[1], x[2]]);
    out.step_deg = step;
    out.axis = point.map(|point| Axis {
        point,
        direction: axis,
    });
    let (lo, hi) = out.angle_range_deg;
    out.passed = out.axis.is_some()
        && hi - lo <= tolerance.max_angle_spread_deg
        && out.worst_axis_tilt_deg <= tolerance.max_axis_tilt_deg
        && step.abs() >= tolerance.min_step_deg;
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registration::compose;

    #[test]
    fn equal_turns_pass_and_give_back_the_axis_and_step() {
        let truth = Axis {
            point: [0.05, -0.02, 0.3],
            direction: [0.1, -0.9, 0.3],
        };
        let wobble = |k: usize| {
            let tiny = Axis {
                point: [0.0; 3],
                direction: [1.0, 0.0, 0.0],
            };
            tiny.rotation(((k % 3) as f64 - 1.0) * 0.001)
        };
        let poses: Vec<Transform> = (0..12)
            .map(|k| compose(&wobble(k), &truth.rotation(10f64.to_radians())))
            .collect();
        let c = turn_consistency(&poses, &TurnTolerance::default());
        assert!(c.passed, "{c}");
        assert!((c.step_deg.abs() - 10.0).abs() < 0.1, "{}", c.step_deg);
        let ax = c.axis.unwrap();
        let l = (0.1f64 * 0.1 + 0.81 + 0.09).sqrt();
        let d: f64 = (0..3)
            .map(|i| ax.direction[i] * truth.direction[i] / l)
            .sum();
        assert!(d.abs() > 0.9999, "{ax:?}");
        // The step is negative about the returned direction, whatever the input's sign.
        assert!(c.step_deg < 0.0 && d < 0.0);
        // The returned point lies on the true axis (within the wobble's effect).
        let u = truth.direction.map(|x| x / l);
        let r: Vec<f64> = (0..3).map(|i| ax.point[i] - truth.point[i]).collect();
        let along: f64 = (0..3).map(|i| r[i] * u[i]).sum();
        let off = (0..3)
            .map(|i| (r[i] - along * u[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(off < 2e-3, "{off}");
    }

    #[test]
    fn near_identity_fits_with_scattered_axes_fail() {
        let poses: Vec<Transform> = (0..10)
            .map(|k| {
                let f = k as f64;
                Axis {
                    point: [0.0; 3],
                    direction: [f.sin(), f.cos(), 0.3 * f],
                }
                .rotation(0.004 + 0.002 * (k % 4) as f64)
            })
            .collect();
        let c = turn_consistency(&poses, &TurnTolerance::default());
        assert!(!c.passed, "{c}");
        assert!(c.worst_axis_tilt_deg > 5.0);
    }
}
