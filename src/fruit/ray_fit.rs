//! Sphere refinement under a depth sensor's noise model: residuals weighted by the noise each
//! point carries in the direction that matters, with a robust loss.
//!
//! A time-of-flight or structured-light camera measures *range along the pixel ray*; the ray's
//! direction is known to a fraction of a pixel. Its noise is therefore strongly anisotropic:
//! σ_d(z) = σ₁·z^γ along the ray (γ = 2 for the Kinect family), and only the pixel footprint,
//! σ_l(ρ) = κ·ρ, across it. The plain geometric fit (§10.3 b) treats both alike. On a fruit
//! seen at 2 m (σ_d ≈ 6 mm) that throws away the precise lateral information at the limb
//! (where the ray is tangent to the surface and depth noise moves a point *along* the surface)
//! and lets the noisy cap drag the sphere; combined with an inlier shell of fixed width, the
//! result is biased (measured in `experiments/fruits`: centre 4–8 mm towards the sensor, radius
//! 3–5 mm small at 1.6–3 m on exact spheres with simulated noise).
//!
//! The fit here is the first-order maximum-likelihood (gradient-weighted, "Sampson") estimator:
//! the orthogonal residual e_i = ‖p_i − c‖ − r has variance s_i² = σ_d²(n·u)² + σ_l²(1 − (n·u)²),
//! with n the sphere normal at p_i and u the unit ray from the viewpoint. The scale σ₁ is not
//! taken from a data sheet but estimated from the residuals (1.4826·MAD of e_i / s_i); only the
//! *form* of the noise model (exponent γ, lateral-to-depth ratio) is a sensor parameter.
//! Iteratively reweighted least squares: each round fixes the noise weights and Huber weights
//! at the current sphere and solves the weighted problem by Gauss–Newton with a radius
//! prior (optional); points beyond `reject`·σ̂ normalised residual get weight 0 (leaves and
//! flying pixels in the same cluster).

use super::sphere::Sphere;
use nalgebra::{Matrix4, Vector4};

/// The sensor's noise model and the robust loss of [`fit_ray_weighted`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayNoiseParams {
    /// Exponent γ of the depth noise σ_d ∝ z^γ (z = distance from the viewpoint). Default 2
    /// (Kinect v1 disparity quantisation and the Kinect v2 time-of-flight model).
    pub depth_exponent: f64,
    /// Lateral noise σ_l at 1 m divided by the depth noise σ_d at 1 m; σ_l grows linearly with
    /// range (pixel footprint). Default 0.27: a Kinect v2 pixel (1.38 mrad) quantises the ray
    /// direction to ±0.69 mrad, σ = 0.40 mm at 1 m, against σ_d ≈ 1.5 mm at 1 m (Kinect v2
    /// accuracy studies report 1–2 mm at 1 m).
    pub lateral_ratio: f64,
    /// Huber threshold on the normalised residual (units of σ̂). Default 2.
    pub huber: f64,
    /// Points whose normalised residual exceeds this many σ̂ get weight 0. Default 3.5.
    pub reject: f64,
    /// IRLS rounds at most. Default 12.
    pub rounds: usize,
    /// Optional Gaussian radius prior (mean r₀, standard deviation σ_r), metres.
    pub radius_prior: Option<(f64, f64)>,
}

impl Default for RayNoiseParams {
    fn default() -> Self {
        RayNoiseParams {
            depth_exponent: 2.0,
            lateral_ratio: 0.27,
            huber: 2.0,
            reject: 3.5,
            rounds: 12,
            radius_prior: None,
        }
    }
}

/// Result of [`fit_ray_weighted`].
#[derive(Debug, Clone, PartialEq)]
pub struct RayFit {
    /// The fitted sphere.
    pub sphere: Sphere,
    /// Estimated depth noise at 1 m, σ̂₁ (metres).
    pub sigma_at_1m: f64,
    /// Indices (into the points) with normalised residual below `reject`·σ̂, ascending.
    pub inliers: Vec<usize>,
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable_by(mid, f64::total_cmp).1)
}

/// Per-point (residual e, noise shape s/σ₁, unit normal n) at sphere `x` = (c, r).
fn residuals(
    pts: &[[f64; 3]],
    rays: &[([f64; 3], f64)],
    x: &Vector4<f64>,
    p: &RayNoiseParams,
) -> Vec<(f64, f64, [f64; 3])> {
    pts.iter()
        .zip(rays)
        .map(|(q, (u, rho))| {
            let d = [q[0] - x[0], q[1] - x[1], q[2] - x[2]];
            let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-12);
            let n = [d[0] / dist, d[1] / dist, d[2] / dist];
            let cos = n[0] * u[0] + n[1] * u[1] + n[2] * u[2];
            let sd = rho.powf(p.depth_exponent);
            let sl = p.lateral_ratio * rho;
            let s = (sd * sd * cos * cos + sl * sl * (1.0 - cos * cos))
                .sqrt()
                .max(1e-12);
            (dist - x[3], s, n)
        })
        .collect()
}

/// Huber weight of a residual `t` noise-sigmas long, zero beyond the rejection bound: the
/// robust loss both ray-weighted fits share.
fn robust_weight(t: f64, params: &RayNoiseParams) -> f64 {
    if t > params.reject {
        0.0
    } else if t > params.huber {
        params.huber / t
    } else {
        1.0
    }
}

/// A unit viewing direction and the range along it.
type Ray = ([f64; 3], f64);

/// `points[idx]` relative to `viewpoint`, with each one's unit viewing ray and range: the frame
/// both ray-weighted fits work in. `None` when a point sits at the viewpoint or is not finite.
fn viewed_points(
    points: &[[f64; 3]],
    idx: &[usize],
    viewpoint: [f64; 3],
) -> Option<(Vec<[f64; 3]>, Vec<Ray>)> {
    let pts: Vec<[f64; 3]> = idx
        .iter()
        .map(|&i| {
            let p = points[i];
            [
                p[0] - viewpoint[0],
                p[1] - viewpoint[1],
                p[2] - viewpoint[2],
            ]
        })
        .collect();
    let mut rays = Vec::with_capacity(pts.len());
    for q in &pts {
        let rho = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
        if !(rho > 1e-9 && rho.is_finite()) {
            return None;
        }
        rays.push(([q[0] / rho, q[1] / rho, q[2] / rho], rho));
    }
    Some((pts, rays))
}

/// Fits a sphere to `points[idx]` seen from `viewpoint`, starting from `init`, under the noise
/// model of [`RayNoiseParams`] (see the module documentation). `None` with fewer than 5 points,
/// a point at the viewpoint, or a non-finite result.
pub fn fit_ray_weighted(
    points: &[[f64; 3]],
    idx: &[usize],
    viewpoint: [f64; 3],
    init: &Sphere,
    params: &RayNoiseParams,
) -> Option<RayFit> {
    if idx.len() < 5 || !init.is_finite() || idx.iter().any(|&i| i >= points.len()) {
        return None;
    }
    let (pts, rays) = viewed_points(points, idx, viewpoint)?;
    let mut x = Vector4::new(
        init.center[0] - viewpoint[0],
        init.center[1] - viewpoint[1],
        init.center[2] - viewpoint[2],
        init.radius,
    );
    let mut sigma = f64::NAN;
    for _round in 0..params.rounds.max(1) {
        let res = residuals(&pts, &rays, &x, params);
        let mut z: Vec<f64> = res.iter().map(|(e, s, _)| e / s).collect();
        let mut zabs: Vec<f64> = z.iter().map(|v| v.abs()).collect();
        sigma = 1.4826 * median(&mut zabs)?;
        if !(sigma > 0.0 && sigma.is_finite()) {
            break;
        }
        // Weighted Gauss–Newton step with weights fixed at the current sphere.
        let mut jtj = Matrix4::<f64>::zeros();
        let mut jte = Vector4::<f64>::zeros();
        for ((e, s, n), zi) in res.iter().zip(z.iter_mut()) {
            let w_rob = robust_weight((*zi / sigma).abs(), params);
            if w_rob == 0.0 {
                continue;
            }
            let w = w_rob / (s * s);
            // J = ∂e/∂(c, r) = [−n, −1].
            let j = Vector4::new(-n[0], -n[1], -n[2], -1.0);
            jtj += w * j * j.transpose();
            jte += w * j * *e;
        }
        if let Some((r0, sr)) = params.radius_prior {
            // The prior in the same units as the data term: residual (r − r₀)/σ_r against
            // data residuals e/(σ̂·s).
            let w = 1.0 / (sr * sr) * (sigma * sigma);
            jtj[(3, 3)] += w;
            jte[3] += w * (x[3] - r0);
        }
        let delta = jtj.cholesky()?.solve(&(-jte));
        x += delta;
        if !x.iter().all(|v| v.is_finite()) || x[3] <= 0.0 {
            return None;
        }
        if delta.norm() < 1e-9 {
            break;
        }
    }
    let res = residuals(&pts, &rays, &x, params);
    let sigma_ok = sigma.is_finite() && sigma > 0.0;
    let inliers: Vec<usize> = idx
        .iter()
        .zip(&res)
        .filter(|(_, (e, s, _))| !sigma_ok || (e / s).abs() < params.reject * sigma)
        .map(|(&i, _)| i)
        .collect();
    let mut inliers = inliers;
    inliers.sort_unstable();
    let sphere = Sphere {
        center: [
            x[0] + viewpoint[0],
            x[1] + viewpoint[1],
            x[2] + viewpoint[2],
        ],
        radius: x[3],
    };
    sphere.is_finite().then_some(RayFit {
        sphere,
        sigma_at_1m: sigma,
        inliers,
    })
}

/// An oblate spheroid (an apple's shape to first order: equatorial radius `a` = half the
/// caliper diameter, polar half-height `b` ≤ `a`, symmetry axis `axis`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spheroid {
    /// Centre.
    pub center: [f64; 3],
    /// Equatorial radius a.
    pub a: f64,
    /// Polar half-height b.
    pub b: f64,
    /// Unit symmetry axis.
    pub axis: [f64; 3],
}

/// Settings of [`fit_spheroid_ray_weighted`] beyond the noise model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpheroidParams {
    /// Gaussian prior on the flattening b/a (mean, standard deviation). Keeps b/a defined on
    /// small or one-sided views. Default (0.956, 0.05): the mean is the one real apple shape at
    /// hand, the YCB plastic apple (`data/real/ycb`, mesh extents 75.4 × 74.9 × 71.9 mm: height
    /// 71.9 over mean width 75.2), the spread a guess covering round to clearly oblate fruit.
    pub flatten_prior: (f64, f64),
    /// b/a is kept within these bounds.
    pub flatten_bounds: (f64, f64),
    /// Starting axis (unit, in the cloud's frame): fruit hang, so "up". Default `[0, −1, 0]`,
    /// the camera convention of depth sensors (y down in the image).
    pub up: [f64; 3],
}

impl Default for SpheroidParams {
    fn default() -> Self {
        SpheroidParams {
            flatten_prior: (0.956, 0.05),
            flatten_bounds: (0.75, 1.0),
            up: [0.0, -1.0, 0.0],
        }
    }
}

fn unit(v: [f64; 3]) -> Option<[f64; 3]> {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (n > 1e-12 && n.is_finite()).then(|| [v[0] / n, v[1] / n, v[2] / n])
}

fn perp_basis(m: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let h = if m[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let e1 = unit([
        m[1] * h[2] - m[2] * h[1],
        m[2] * h[0] - m[0] * h[2],
        m[0] * h[1] - m[1] * h[0],
    ])
    .unwrap_or([1.0, 0.0, 0.0]);
    let e2 = [
        m[1] * e1[2] - m[2] * e1[1],
        m[2] * e1[0] - m[0] * e1[2],
        m[0] * e1[1] - m[1] * e1[0],
    ];
    (e1, e2)
}

/// Sampson residual F/|∇F| of point q (relative to the viewpoint) and the unit normal, for
/// centre c, radii (a, b) and axis m.
#[inline]
fn spheroid_residual(q: &[f64; 3], c: [f64; 3], a: f64, b: f64, m: [f64; 3]) -> (f64, [f64; 3]) {
    let d = [q[0] - c[0], q[1] - c[1], q[2] - c[2]];
    let h = d[0] * m[0] + d[1] * m[1] + d[2] * m[2];
    let p = [d[0] - h * m[0], d[1] - h * m[1], d[2] - h * m[2]];
    let (ia, ib) = (1.0 / (a * a), 1.0 / (b * b));
    let f = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) * ia + h * h * ib - 1.0;
    let g = [
        2.0 * (p[0] * ia + h * m[0] * ib),
        2.0 * (p[1] * ia + h * m[1] * ib),
        2.0 * (p[2] * ia + h * m[2] * ib),
    ];
    let gn = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt().max(1e-12);
    (f / gn, [g[0] / gn, g[1] / gn, g[2] / gn])
}

/// Fits an oblate spheroid to `points[idx]` seen from `viewpoint`, starting from the sphere
/// `init` (a = b = r would leave the axis undefined, so the start is b/a at the prior mean,
/// volume-preserving, about `shape.up`), with the noise model and robust loss of `params`.
/// Seven unknowns (centre, a, b, two axis angles re-linearised each round), Gauss–Newton with
/// numerical derivatives, Levenberg damping, IRLS weights as in [`fit_ray_weighted`], and the
/// flattening prior of `shape`. `None` on too few points or a failed solve.
pub fn fit_spheroid_ray_weighted(
    points: &[[f64; 3]],
    idx: &[usize],
    viewpoint: [f64; 3],
    init: &Sphere,
    params: &RayNoiseParams,
    shape: &SpheroidParams,
) -> Option<(Spheroid, Vec<usize>)> {
    if idx.len() < 8 || !init.is_finite() || idx.iter().any(|&i| i >= points.len()) {
        return None;
    }
    let (pts, rays) = viewed_points(points, idx, viewpoint)?;
    let k0 = shape.flatten_prior.0;
    let mut c = [
        init.center[0] - viewpoint[0],
        init.center[1] - viewpoint[1],
        init.center[2] - viewpoint[2],
    ];
    let mut a = init.radius / k0.cbrt();
    let mut b = a * k0;
    let mut m = unit(shape.up)?;
    let mut sigma = f64::NAN;
    let noise_shape = |n: [f64; 3], u: &[f64; 3], rho: f64| {
        let cos = n[0] * u[0] + n[1] * u[1] + n[2] * u[2];
        let sd = rho.powf(params.depth_exponent);
        let sl = params.lateral_ratio * rho;
        (sd * sd * cos * cos + sl * sl * (1.0 - cos * cos))
            .sqrt()
            .max(1e-12)
    };
    let mut lambda = 1e-3;
    for _round in 0..(2 * params.rounds).max(1) {
        let res: Vec<(f64, f64)> = pts
            .iter()
            .zip(&rays)
            .map(|(q, (u, rho))| {
                let (e, n) = spheroid_residual(q, c, a, b, m);
                (e, noise_shape(n, u, *rho))
            })
            .collect();
        let mut zabs: Vec<f64> = res.iter().map(|(e, s)| (e / s).abs()).collect();
        sigma = 1.4826 * median(&mut zabs)?;
        if !(sigma > 0.0 && sigma.is_finite()) {
            break;
        }
        let (e1, e2) = perp_basis(m);
        // Parameter vector: dc (3), da, db, dα, dβ with m' = normalize(m + α e1 + β e2).
        let eval = |dx: &[f64; 7], q: &[f64; 3]| {
            let mm = [
                m[0] + dx[5] * e1[0] + dx[6] * e2[0],
                m[1] + dx[5] * e1[1] + dx[6] * e2[1],
                m[2] + dx[5] * e1[2] + dx[6] * e2[2],
            ];
            let mm = unit(mm).unwrap_or(m);
            spheroid_residual(
                q,
                [c[0] + dx[0], c[1] + dx[1], c[2] + dx[2]],
                a + dx[3],
                b + dx[4],
                mm,
            )
            .0
        };
        let hstep = [1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-5, 1e-5];
        let mut jtj = nalgebra::SMatrix::<f64, 7, 7>::zeros();
        let mut jte = nalgebra::SVector::<f64, 7>::zeros();
        let mut cost = 0.0;
        for (q, (e, s)) in pts.iter().zip(&res) {
            let w_rob = robust_weight((e / s / sigma).abs(), params);
            if w_rob == 0.0 {
                continue;
            }
            let w = w_rob / (s * s);
            let mut j = nalgebra::SVector::<f64, 7>::zeros();
            for k in 0..7 {
                let mut dp = [0.0; 7];
                let mut dm = [0.0; 7];
                dp[k] = hstep[k];
                dm[k] = -hstep[k];
                j[k] = (eval(&dp, q) - eval(&dm, q)) / (2.0 * hstep[k]);
            }
            jtj += w * j * j.transpose();
            jte += w * j * *e;
            cost += w * e * e;
        }
        let _ = cost;
        // Priors, in the data term's units (× σ̂²).
        let s2 = sigma * sigma;
        let (km, ks) = shape.flatten_prior;
        // Flattening: (b − k₀a)/(σ_k a).
        {
            let r = (b - km * a) / (ks * a);
            let mut j = nalgebra::SVector::<f64, 7>::zeros();
            j[3] = -km / (ks * a) - r / a;
            j[4] = 1.0 / (ks * a);
            jtj += s2 * j * j.transpose();
            jte += s2 * j * r;
        }
        if let Some((r0, sr)) = params.radius_prior {
            let w = s2 / (sr * sr);
            jtj[(3, 3)] += w;
            jte[3] += w * (a - r0);
        }
        let mut damped = jtj;
        for k in 0..7 {
            damped[(k, k)] += lambda * jtj[(k, k)].max(1e-12) + 1e-12;
        }
        let delta = damped.cholesky()?.solve(&(-jte));
        if !delta.iter().all(|v| v.is_finite()) {
            return None;
        }
        c = [c[0] + delta[0], c[1] + delta[1], c[2] + delta[2]];
        a += delta[3];
        let nm = [
            m[0] + delta[5] * e1[0] + delta[6] * e2[0],
            m[1] + delta[5] * e1[1] + delta[6] * e2[1],
            m[2] + delta[5] * e1[2] + delta[6] * e2[2],
        ];
        m = unit(nm)?;
        // Also rejects NaN.
        if a.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        b = (b + delta[4]).clamp(shape.flatten_bounds.0 * a, shape.flatten_bounds.1 * a);
        if b.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        lambda = (lambda * 0.3).max(1e-9);
        if delta.norm() < 1e-9 {
            break;
        }
    }
    let sigma_ok = sigma.is_finite() && sigma > 0.0;
    let mut inliers: Vec<usize> = idx
        .iter()
        .zip(pts.iter().zip(&rays))
        .filter(|(_, (q, (u, rho)))| {
            let (e, n) = spheroid_residual(q, c, a, b, m);
            !sigma_ok || (e / noise_shape(n, u, *rho)).abs() < params.reject * sigma
        })
        .map(|(&i, _)| i)
        .collect();
    inliers.sort_unstable();
    let s = Spheroid {
        center: [
            c[0] + viewpoint[0],
            c[1] + viewpoint[1],
            c[2] + viewpoint[2],
        ],
        a,
        b,
        axis: m,
    };
    (s.center.iter().all(|v| v.is_finite()) && a.is_finite() && b.is_finite())
        .then_some((s, inliers))
}
