//! The sphere model of a fruit (ALGORITHMS.md §10.1, §10.3): the 4-point minimal solve, the
//! residual, the algebraic (Kåsa) least-squares fit and the geometric Levenberg–Marquardt fit.
//!
//! Residual convention (the one PCL's `SampleConsensusModelSphere` uses): e = |‖p − c‖ − r|, in
//! metres, not squared. All fits centre the points first, so they are exact to rounding far from
//! the origin as well.

use nalgebra::{DMatrix, DVector, Matrix3, Matrix4, Vector3, Vector4};

/// A sphere: centre and radius in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    /// Centre c.
    pub center: [f64; 3],
    /// Radius r > 0.
    pub radius: f64,
}

fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn norm(a: &[f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

impl Sphere {
    /// Signed distance of `p` to the surface: ‖p − c‖ − r (negative inside).
    pub fn signed_distance(&self, p: &[f64; 3]) -> f64 {
        norm(&sub(p, &self.center)) - self.radius
    }

    /// The RANSAC residual |‖p − c‖ − r|.
    pub fn residual(&self, p: &[f64; 3]) -> f64 {
        self.signed_distance(p).abs()
    }

    /// True when centre and radius are finite and the radius is positive.
    pub fn is_finite(&self) -> bool {
        self.center.iter().all(|v| v.is_finite()) && self.radius.is_finite() && self.radius > 0.0
    }

    /// Distance between the centres of two spheres.
    pub fn center_distance(&self, other: &Sphere) -> f64 {
        norm(&sub(&self.center, &other.center))
    }
}

/// The sphere through 4 points, or `None` when they are (nearly) coplanar or coincident.
///
/// Solves the linear form 2p·c + D = ‖p‖² of §10.1 after subtracting the first point (which
/// removes D): 2 q_i·c' = ‖q_i‖², q_i = p_i − p_0, c = p_0 + c', r = ‖c'‖. Rejected when
/// |det Q| < 1e-12·s³ with s the largest ‖q_i‖ (the translation-invariant form of §10.1's
/// determinant test), and when the result is not finite.
pub fn sphere_from_four(p: &[[f64; 3]; 4]) -> Option<Sphere> {
    let q: Vec<Vector3<f64>> = (1..4).map(|i| Vector3::from(sub(&p[i], &p[0]))).collect();
    let scale = q.iter().map(|v| v.norm()).fold(0.0f64, f64::max);
    if !scale.is_finite() || scale <= 0.0 {
        return None;
    }
    let m = Matrix3::from_rows(&[
        (2.0 * q[0]).transpose(),
        (2.0 * q[1]).transpose(),
        (2.0 * q[2]).transpose(),
    ]);
    let det = m.determinant() / 8.0;
    if det.abs() < 1e-12 * scale * scale * scale {
        return None;
    }
    let b = Vector3::new(
        q[0].norm_squared(),
        q[1].norm_squared(),
        q[2].norm_squared(),
    );
    let c = m.lu().solve(&b)?;
    let s = Sphere {
        center: [p[0][0] + c[0], p[0][1] + c[1], p[0][2] + c[2]],
        radius: c.norm(),
    };
    s.is_finite().then_some(s)
}

fn centroid(points: &[[f64; 3]], idx: &[usize]) -> [f64; 3] {
    let mut m = [0.0; 3];
    for &i in idx {
        for k in 0..3 {
            m[k] += points[i][k];
        }
    }
    let n = idx.len() as f64;
    [m[0] / n, m[1] / n, m[2] / n]
}

/// Algebraic (Kåsa) least-squares sphere over `points[idx]`: minimises
/// Σ([2qᵀ 1]·[c'; D] − ‖q‖²)² with q = p − mean, by QR; r = sqrt(D + ‖c'‖²).
///
/// Biased toward small radii on noisy partial caps, so it serves as the starting point of
/// [`fit_geometric`]. `None` with fewer than 4 points, a degenerate (planar) set, or D + ‖c'‖² ≤ 0.
pub fn fit_algebraic(points: &[[f64; 3]], idx: &[usize]) -> Option<Sphere> {
    if idx.len() < 4 || idx.iter().any(|&i| i >= points.len()) {
        return None;
    }
    let m = centroid(points, idx);
    // Scale to unit spread so that the 4 columns are comparable.
    let spread = idx
        .iter()
        .map(|&i| norm(&sub(&points[i], &m)))
        .fold(0.0f64, f64::max);
    if !spread.is_finite() || spread <= 0.0 {
        return None;
    }
    let n = idx.len();
    let mut a = DMatrix::<f64>::zeros(n, 4);
    let mut b = DVector::<f64>::zeros(n);
    for (row, &i) in idx.iter().enumerate() {
        let q = sub(&points[i], &m);
        let q = [q[0] / spread, q[1] / spread, q[2] / spread];
        a[(row, 0)] = 2.0 * q[0];
        a[(row, 1)] = 2.0 * q[1];
        a[(row, 2)] = 2.0 * q[2];
        a[(row, 3)] = 1.0;
        b[row] = q[0] * q[0] + q[1] * q[1] + q[2] * q[2];
    }
    let qr = a.qr();
    let r = qr.r();
    // Rank check on the triangular factor.
    let diag_max = (0..4).map(|k| r[(k, k)].abs()).fold(0.0f64, f64::max);
    if (0..4).any(|k| r[(k, k)].abs() <= 1e-12 * diag_max) {
        return None;
    }
    let qtb = qr.q().transpose() * b;
    let x = r.solve_upper_triangular(&qtb)?;
    let c = [x[0], x[1], x[2]];
    let r2 = x[3] + c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
    if r2.is_nan() || r2 <= 0.0 {
        return None;
    }
    let s = Sphere {
        center: [
            m[0] + spread * c[0],
            m[1] + spread * c[1],
            m[2] + spread * c[2],
        ],
        radius: spread * r2.sqrt(),
    };
    s.is_finite().then_some(s)
}

/// Settings of the geometric Levenberg–Marquardt fit (§10.3 b).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmParams {
    /// Initial damping λ0 (×10 on a rejected step, /10 on an accepted one). Default 1e-3.
    pub lambda0: f64,
    /// Stop when the step ‖Δ‖ < `step_tol`·r. Default 1e-10.
    pub step_tol: f64,
    /// At most this many iterations. Default 100.
    pub max_iterations: usize,
    /// Optional radius prior (r0, w): adds the residual √w·(r − r0). Default none.
    pub radius_prior: Option<(f64, f64)>,
}

impl Default for LmParams {
    fn default() -> Self {
        LmParams {
            lambda0: 1e-3,
            step_tol: 1e-10,
            max_iterations: 100,
            radius_prior: None,
        }
    }
}

/// Result of a geometric fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeometricFit {
    /// The fitted sphere.
    pub sphere: Sphere,
    /// Root mean square of ‖p − c‖ − r over the points.
    pub rms: f64,
    /// LM iterations done.
    pub iterations: usize,
    /// True when the step tolerance was reached before the iteration limit.
    pub converged: bool,
}

/// Cost Σ(‖q − c‖ − r)² (+ prior), JᵀJ and Jᵀe at x, in one pass over the centred points.
fn evaluate(
    q: &[[f64; 3]],
    x: &Vector4<f64>,
    prior: Option<(f64, f64)>,
) -> (f64, Matrix4<f64>, Vector4<f64>) {
    // Upper triangle of JᵀJ with J = [u, 1]·(−1), u = (q − c)/‖q − c‖: the sign cancels in JᵀJ.
    let (mut sxx, mut sxy, mut sxz, mut syy, mut syz, mut szz) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut sx, mut sy, mut sz, mut n1) = (0.0, 0.0, 0.0, 0.0);
    let (mut gx, mut gy, mut gz, mut ge) = (0.0, 0.0, 0.0, 0.0);
    let mut f = 0.0;
    for p in q {
        let d = [p[0] - x[0], p[1] - x[1], p[2] - x[2]];
        let dist = norm(&d);
        let e = dist - x[3];
        f += e * e;
        if dist == 0.0 {
            continue;
        }
        let u = [d[0] / dist, d[1] / dist, d[2] / dist];
        sxx += u[0] * u[0];
        sxy += u[0] * u[1];
        sxz += u[0] * u[2];
        syy += u[1] * u[1];
        syz += u[1] * u[2];
        szz += u[2] * u[2];
        sx += u[0];
        sy += u[1];
        sz += u[2];
        n1 += 1.0;
        gx += u[0] * e;
        gy += u[1] * e;
        gz += u[2] * e;
        ge += e;
    }
    let mut jtj = Matrix4::new(
        sxx, sxy, sxz, sx, sxy, syy, syz, sy, sxz, syz, szz, sz, sx, sy, sz, n1,
    );
    // Jᵀe with J_i = −[u_i, 1].
    let mut jte = Vector4::new(-gx, -gy, -gz, -ge);
    if let Some((r0, w)) = prior {
        let pr = x[3] - r0;
        f += w * pr * pr;
        jtj[(3, 3)] += w;
        jte[3] += w * pr;
    }
    (f, jtj, jte)
}

/// Geometric least-squares sphere over `points[idx]` from `init`: minimises Σ(‖p − c‖ − r)² by
/// Levenberg–Marquardt with the analytic Jacobian J = [−(p − c)ᵀ/‖p − c‖, −1] and Marquardt's
/// diagonal damping. `None` with fewer than 4 points or a non-finite start.
pub fn fit_geometric(
    points: &[[f64; 3]],
    idx: &[usize],
    init: &Sphere,
    params: &LmParams,
) -> Option<GeometricFit> {
    if idx.len() < 4 || !init.is_finite() || idx.iter().any(|&i| i >= points.len()) {
        return None;
    }
    let m = centroid(points, idx);
    let q: Vec<[f64; 3]> = idx.iter().map(|&i| sub(&points[i], &m)).collect();
    let mut x = Vector4::new(
        init.center[0] - m[0],
        init.center[1] - m[1],
        init.center[2] - m[2],
        init.radius,
    );
    let prior = params.radius_prior;
    let (mut f, mut jtj, mut jte) = evaluate(&q, &x, prior);
    let mut lambda = params.lambda0;
    let mut iterations = 0;
    let mut converged = false;
    while iterations < params.max_iterations {
        iterations += 1;
        // Inner loop: raise λ until a step does not raise the cost.
        let mut accepted = false;
        let mut small_step = false;
        for _ in 0..30 {
            let mut a = jtj;
            for k in 0..4 {
                a[(k, k)] += lambda * jtj[(k, k)].max(1e-30);
            }
            let Some(delta) = a.cholesky().map(|c| c.solve(&(-jte))) else {
                lambda *= 10.0;
                continue;
            };
            small_step = delta.norm() < params.step_tol * x[3].abs().max(1e-12);
            let x_new = x + delta;
            let (f_new, jtj_new, jte_new) = evaluate(&q, &x_new, prior);
            if f_new.is_finite() && f_new <= f {
                x = x_new;
                f = f_new;
                jtj = jtj_new;
                jte = jte_new;
                lambda = (lambda / 10.0).max(1e-15);
                accepted = true;
                break;
            }
            if small_step {
                break;
            }
            lambda *= 10.0;
        }
        if small_step || !accepted {
            converged = true;
            break;
        }
    }
    let sphere = Sphere {
        center: [x[0] + m[0], x[1] + m[1], x[2] + m[2]],
        radius: x[3],
    };
    if !sphere.is_finite() {
        return None;
    }
    let ss = match prior {
        Some((r0, w)) => f - w * (x[3] - r0).powi(2),
        None => f,
    }
    .max(0.0);
    Some(GeometricFit {
        sphere,
        rms: (ss / q.len() as f64).sqrt(),
        iterations,
        converged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn four_exact_points_give_the_exact_sphere() {
        let c = [0.3, -1.2, 2.5];
        let r = 0.04;
        let dirs = [
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [-0.6, -0.8, 0.0],
        ];
        let p: [[f64; 3]; 4] = dirs.map(|d| [c[0] + r * d[0], c[1] + r * d[1], c[2] + r * d[2]]);
        let s = sphere_from_four(&p).unwrap();
        for (a, b) in s.center.iter().zip(&c) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!((s.radius - r).abs() < 1e-12);
    }

    #[test]
    fn coplanar_points_are_rejected() {
        let p = [
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [0.0, 1.0, 1.0],
            [0.7, 0.3, 1.0],
        ];
        assert!(sphere_from_four(&p).is_none());
        let same = [[1.0, 2.0, 3.0]; 4];
        assert!(sphere_from_four(&same).is_none());
    }
}
