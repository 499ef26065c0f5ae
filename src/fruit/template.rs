//! A cultivar shape template fitted under the depth sensor's noise model: an axisymmetric
//! apple profile (flattened poles, stalk cavity, calyx basin, taper; no ribs) moved, scaled and
//! turned onto a fruit's points.
//!
//! The spheroid of [`super::ray_fit`] is symmetric about its equator, so on a partial view its
//! axis also absorbs the shape misfit of the pole concavities, and it cannot tell the stalk
//! end from the calyx end. A template with the stalk cavity, the calyx basin and the taper is
//! not symmetric and knows which end is which, so a good axis cue (gravity, the wood the fruit
//! hangs from) can place it. On the ground-truth apple points of the synthetic orchard
//! (`experiments/fruits`, the error breakdown) the generator's mean Fuji shape on each apple's
//! *true* axis halves the default spheroid's position error; on the spheroid's own axis it
//! gains nothing. The axis is the missing piece: this fit takes it from a prior.
//!
//! **Measured, not adopted** (ground-truth points, seed 1000, position mm, visible ≥ 0.5 / < 0.5;
//! the default spheroid 1.79 / 4.25): the template started on the true axis 1.18 / 2.09, on it
//! tilted by 10° 1.38 / 2.65 and by 20° 1.76 / 3.02, about gravity (prior 0.35 rad) 3.04 / 4.45.
//! It needs an axis within about 10–20°, which neither gravity, the wood cue nor the streak
//! cue ([`super::streak_axis`]) gives; on the model path it was worse in 18 of 20 seed ×
//! condition cells. So [`super::LocateParams::template`] defaults to `None`.
//!
//! The fit: six unknowns, the centre c, the scale s (the equatorial radius, half the caliper
//! diameter) and two axis angles (the axis m re-linearised at every step), minimising the
//! robust cost of the residuals of the radial implicit function F(p) = ‖p − c‖ − s·g(θ), θ the
//! polar angle of p − c from the stalk end and g the unit profile ([`FruitShape::profile`]):
//! with the noise model's default [`RayResidual::Exact`], the exact Mahalanobis distance to the
//! sphere of the local radius s·g(θ); with `FirstOrder`, F/σ_F (measured worse on the true axis:
//! 1.53 / 2.68 mm against 1.18 / 2.09 mm, visible ≥ 0.5 / < 0.5, seed 1000). σ_F and the
//! Mahalanobis metric are the noise under the sensor model of [`RayNoiseParams`] (σ_d along the pixel ray, σ_l across it, σ̂ estimated from the residuals'
//! MAD), plus a Gaussian prior on the axis' tilt from a given "up" ([`TemplateParams`]) and the
//! optional radius prior of the noise model. The loop is the one of the ray-weighted sphere and
//! spheroid (Levenberg–Marquardt with step acceptance at a fixed σ̂, re-estimated after each
//! accepted step only while it still moves, Huber weights, zero weight beyond the rejection
//! bounds), sharing their helpers. The Jacobian is analytic.

use super::ray_fit::{
    COST_TOL, LAMBDA_DOWN, LAMBDA_MAX, LAMBDA_MIN, LAMBDA_UP, LAMBDA0, Ray, RayNoiseParams,
    RayResidual, STEP_TOL, add_weighted_outer, damped, kept, mad_scale, noise_at, perp_basis,
    predicted_decrease, rescaled, robust_sum, robust_weight, sphere_distance, symmetrize, thinned,
    unit, valid_scale, viewed_points,
};
use super::sphere::Sphere;
use crate::error::{Error, Result};
use nalgebra::{SMatrix, SVector};
use std::f64::consts::PI;

/// An axisymmetric fruit profile: the surface radius along the polar angle θ from the stalk
/// end, for an equatorial radius of 1 (see [`FruitShape::profile`]). The terms are those of
/// the synthetic orchard's generator (`synth::apple::Apple::radius_at`) without its ribs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FruitShape {
    /// Polar half-height over the equatorial radius (< 1: flattened poles).
    pub flatten: f64,
    /// Depth of the stalk cavity, fraction of the equatorial radius.
    pub cavity_depth: f64,
    /// Angular half-width of the stalk cavity (radians).
    pub cavity_width: f64,
    /// Depth of the calyx basin, fraction of the equatorial radius.
    pub calyx_depth: f64,
    /// Angular half-width of the calyx basin (radians).
    pub calyx_width: f64,
    /// Conical taper (wider towards the stalk end), fraction of the equatorial radius.
    pub taper: f64,
}

impl FruitShape {
    /// The Fuji preset: the synthetic orchard generator's own mean shape (the middle of the
    /// ranges `synth::apple::Apple::random` draws from: flattening 0.84–0.94, cavity depth
    /// 0.14–0.22 and width 0.32–0.45 rad, calyx depth 0.06–0.11, taper 0–0.05; the calyx width
    /// fixed at 0.35 rad). It is not measured on real Fuji apples: on the synthetic orchard it
    /// is the benchmark generator's own shape, so scores with it are optimistic there (as with
    /// the Fuji size prior), and on real fruit it is a guess.
    pub fn fuji() -> FruitShape {
        FruitShape {
            flatten: 0.89,
            cavity_depth: 0.18,
            cavity_width: 0.385,
            calyx_depth: 0.085,
            calyx_width: 0.35,
            taper: 0.025,
        }
    }

    /// The unit profile g(θ) and its derivative g'(θ) at the polar angle `theta` from the stalk
    /// end: the ellipse of semi-axes 1 and `flatten`, minus the Gaussian stalk cavity
    /// (`cavity_depth`·exp(−(θ/`cavity_width`)²)) and calyx basin (at θ = π), plus the taper
    /// `taper`·cos θ·sin θ. The surface of a fruit of equatorial radius s lies at s·g(θ).
    pub fn profile(&self, theta: f64) -> (f64, f64) {
        let (s, c) = theta.sin_cos();
        let f2 = self.flatten * self.flatten;
        let q = s * s + c * c / f2;
        let ell = 1.0 / q.sqrt();
        let d_ell = -ell * ell * ell * s * c * (1.0 - 1.0 / f2);
        let w2 = self.cavity_width * self.cavity_width;
        let cav = self.cavity_depth * (-(theta * theta) / w2).exp();
        let d_cav = cav * (-2.0 * theta / w2);
        let k2 = self.calyx_width * self.calyx_width;
        let t = PI - theta;
        let calyx = self.calyx_depth * (-(t * t) / k2).exp();
        let d_calyx = calyx * (2.0 * t / k2);
        let taper = self.taper * c * s;
        let d_taper = self.taper * (c * c - s * s);
        (ell - cav - calyx + taper, d_ell - d_cav - d_calyx + d_taper)
    }

    /// Checks that the parameters describe a star-shaped fruit: flattening in (0.3, 1.5],
    /// depths in [0, 0.5), widths in (0, 1.5] rad, |taper| < 0.2, all finite.
    pub fn validate(&self) -> Result<()> {
        let ok = (self.flatten > 0.3 && self.flatten <= 1.5)
            && (0.0..0.5).contains(&self.cavity_depth)
            && (0.0..0.5).contains(&self.calyx_depth)
            && (self.cavity_width > 0.0 && self.cavity_width <= 1.5)
            && (self.calyx_width > 0.0 && self.calyx_width <= 1.5)
            && self.taper.abs() < 0.2;
        if ok {
            Ok(())
        } else {
            Err(Error::InvalidParameter(format!(
                "fruit shape out of range: {self:?}"
            )))
        }
    }
}

/// Settings of [`fit_template_ray_weighted`] beyond the noise model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TemplateParams {
    /// The fruit's shape.
    pub shape: FruitShape,
    /// The mean of the axis prior, pointing from the centre to the stalk end (unit, in the
    /// cloud's frame): gravity's "up" for hanging fruit, or a cue's direction (the wood the
    /// fruit hangs from).
    pub up: [f64; 3],
    /// Gaussian prior on the axis' tilt from `up` (standard deviation, radians); `None` leaves
    /// the axis free.
    pub axis_prior: Option<f64>,
    /// Also fit from the opposite axis (stalk end away from `up`) and keep the fit of the lower
    /// robust cost: for a cue whose sign is unknown. The prior is on the tilt of the axis line
    /// (sign free), so both fits feel it alike.
    pub both_signs: bool,
    /// Hold the axis at the start's instead of fitting it (four unknowns).
    pub fixed_axis: bool,
    /// Axis search: besides the fit from `up`, fixed-axis fits (centre and scale free) from
    /// the axes on rings about `up` ([`AXIS_RINGS`]), the one of the lowest robust cost (the
    /// axis prior included) then refined with the axis free, and the lower-cost of the two
    /// fits kept. The fit from `up` alone falls into local minima when `up` is far from the
    /// axis (on the orchard's ground-truth apple points a fit from the true axis often reached
    /// a lower cost than the one from gravity). Costs about [`AXIS_RINGS`]' 24 short fits more.
    pub axis_search: bool,
    /// Trial steps at most (each one evaluation of every residual). Default 20.
    pub rounds: usize,
}

impl Default for TemplateParams {
    fn default() -> Self {
        TemplateParams {
            shape: FruitShape::fuji(),
            up: [0.0, -1.0, 0.0],
            axis_prior: Some(0.7),
            both_signs: false,
            fixed_axis: false,
            axis_search: false,
            rounds: 20,
        }
    }
}

/// The axis search's starts ([`TemplateParams::axis_search`]): rings of (tilt from `up` in
/// radians, number of azimuths), 24 axes in all.
pub const AXIS_RINGS: [(f64, usize); 3] = [(0.44, 6), (0.87, 8), (1.31, 10)];

/// Trial steps of each fixed-axis fit of the axis search.
const SEARCH_ROUNDS: usize = 6;

/// Result of [`fit_template_ray_weighted`].
#[derive(Debug, Clone, PartialEq)]
pub struct TemplateFit {
    /// Centre (the point the profile is star-shaped around).
    pub center: [f64; 3],
    /// Equatorial radius (half the caliper diameter).
    pub radius: f64,
    /// Unit axis from the centre to the stalk end.
    pub axis: [f64; 3],
    /// Estimated depth noise at 1 m, σ̂₁ (metres).
    pub sigma_at_1m: f64,
    /// Indices (into the points) whose normalised residual lies within the rejection bounds,
    /// ascending.
    pub inliers: Vec<usize>,
    /// The robust cost at the solution (half a χ², units of σ̂, priors included).
    pub cost: f64,
}

impl TemplateFit {
    /// The fit as a sphere: its centre and equatorial radius.
    pub fn sphere(&self) -> Sphere {
        Sphere {
            center: self.center,
            radius: self.radius,
        }
    }
}

/// The state of the fit: centre (relative to the viewpoint), scale, unit axis.
#[derive(Debug, Clone, Copy)]
struct State {
    c: [f64; 3],
    s: f64,
    m: [f64; 3],
}

/// Each point's normalised residual and its gradient (see [`point_residual`]).
type Residuals = Vec<(f64, SVector<f64, 6>)>;

/// The points of one fit, relative to the viewpoint, with their rays and noise.
#[derive(Clone)]
struct Problem<'a> {
    pts: Vec<[f64; 3]>,
    rays: Vec<Ray>,
    noise: Vec<(f64, f64)>,
    params: &'a RayNoiseParams,
    tp: &'a TemplateParams,
    up: [f64; 3],
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// One point's normalised residual z (units of σ₁) and its gradient with respect to
/// (c, s, α, β), the axis m' = normalize(m + α e1 + β e2), under `residual`: the first-order
/// F/σ_F, or ([`RayResidual::Exact`]) the exact Mahalanobis distance to the sphere about c of
/// the local radius s·g(θ) at the point's polar angle (the surface's own distance away from
/// the steep cavity walls, where its normal departs from the radial direction; with it the
/// limb points, whose range error moves them along the surface, keep an unbiased residual, as
/// in the ray-weighted sphere).
#[allow(clippy::too_many_arguments)]
#[inline]
fn point_residual(
    q: &[f64; 3],
    u: &[f64; 3],
    (sd, sl): (f64, f64),
    st: &State,
    (e1, e2): ([f64; 3], [f64; 3]),
    shape: &FruitShape,
    residual: RayResidual,
    warm: &mut f64,
) -> (f64, SVector<f64, 6>) {
    let v = [q[0] - st.c[0], q[1] - st.c[1], q[2] - st.c[2]];
    let d = dot(v, v).sqrt().max(1e-12);
    let vh = [v[0] / d, v[1] / d, v[2] / d];
    let cos = dot(vh, st.m).clamp(-1.0, 1.0);
    let theta = cos.acos();
    // The unit direction of v across the axis (any one on the axis itself).
    let perp = [
        vh[0] - cos * st.m[0],
        vh[1] - cos * st.m[1],
        vh[2] - cos * st.m[2],
    ];
    let rho = unit(perp).unwrap_or(e1);
    let sin = theta.sin();
    // The polar unit vector (direction of increasing θ).
    let et = [
        cos * rho[0] - sin * st.m[0],
        cos * rho[1] - sin * st.m[1],
        cos * rho[2] - sin * st.m[2],
    ];
    let (g, dg) = shape.profile(theta);
    if residual == RayResidual::Exact {
        let big_r = st.s * g;
        let (z, mf, _) = sphere_distance(q, u, sd, sl, &st.c, big_r, warm);
        let mu = dot(mf, *u);
        let sm = (sd * sd * mu * mu + sl * sl * (1.0 - mu * mu).max(0.0))
            .sqrt()
            .max(1e-12);
        // z(c, R) with R = s·g(θ(q; c, m)): ∂z/∂c = −(m_f + ∂R/∂c)/σ_m, ∂R/∂c = −(s g'/d) e_θ;
        // ∂z/∂s = −g/σ_m; ∂z/∂α = s g' (e1·ρ̂)/σ_m (∂θ/∂α = −e1·ρ̂).
        let k = st.s * dg / d;
        let j = SVector::<f64, 6>::from([
            -(mf[0] - k * et[0]) / sm,
            -(mf[1] - k * et[1]) / sm,
            -(mf[2] - k * et[2]) / sm,
            -g / sm,
            st.s * dg * dot(e1, rho) / sm,
            st.s * dg * dot(e2, rho) / sm,
        ]);
        return (z, j);
    }
    let f = d - st.s * g;
    // ∇F = v̂ − (s g'/d) e_θ (∂θ/∂v = e_θ/d).
    let k = st.s * dg / d;
    let n = [vh[0] - k * et[0], vh[1] - k * et[1], vh[2] - k * et[2]];
    let nu = dot(n, *u);
    let nn = dot(n, n);
    let sf = (sd * sd * nu * nu + sl * sl * (nn - nu * nu).max(0.0))
        .sqrt()
        .max(1e-12);
    // ∂F/∂c = −∇F, ∂F/∂s = −g, ∂F/∂α = s g' (e1·ρ̂) (∂θ/∂α = −e1·ρ̂), likewise β.
    let j = SVector::<f64, 6>::from([
        -n[0] / sf,
        -n[1] / sf,
        -n[2] / sf,
        -g / sf,
        st.s * dg * dot(e1, rho) / sf,
        st.s * dg * dot(e2, rho) / sf,
    ]);
    (f / sf, j)
}

impl Problem<'_> {
    fn eval(&self, st: &State, out: &mut Residuals, warm: &mut [f64]) {
        let basis = perp_basis(st.m);
        let r = self.params.residual;
        out.clear();
        out.extend(
            self.pts
                .iter()
                .zip(&self.rays)
                .zip(&self.noise)
                .zip(warm.iter_mut())
                .map(|(((q, (u, _)), n), w)| {
                    point_residual(q, u, *n, st, basis, &self.tp.shape, r, w)
                }),
        );
    }

    /// The priors' cost (half a χ²).
    fn prior_cost(&self, st: &State) -> f64 {
        let mut p = 0.0;
        if let (Some(sa), false) = (self.tp.axis_prior, self.tp.fixed_axis) {
            let d = dot(self.up, st.m);
            p += 0.5 * (1.0 - d * d).max(0.0) / (sa * sa);
        }
        if let Some((r0, sr)) = self.params.radius_prior {
            p += 0.5 * ((st.s - r0) / sr).powi(2);
        }
        p
    }

    /// The robust cost at the noise scale `sigma` (half a χ², units of σ̂).
    fn cost(&self, res: &[(f64, SVector<f64, 6>)], st: &State, sigma: f64) -> f64 {
        robust_sum(res.iter().map(|r| r.0), sigma, self.params) + self.prior_cost(st)
    }

    /// The Levenberg–Marquardt loop from `st`; the final state, residuals and σ̂.
    fn solve(&self, mut st: State) -> Option<(State, Residuals, f64)> {
        let params = self.params;
        let n_free = if self.tp.fixed_axis { 4 } else { 6 };
        let mut res = Vec::with_capacity(self.pts.len());
        let mut trial = Vec::with_capacity(self.pts.len());
        let mut scratch = Vec::with_capacity(self.pts.len());
        // Each point's root of the previous evaluation (warm start of the nearest-point search).
        let mut warm = vec![f64::NAN; self.pts.len()];
        self.eval(&st, &mut res, &mut warm);
        let mut evals = 1;
        let mut s = mad_scale(res.iter().map(|r| r.0), &mut scratch)?;
        if !(s > 0.0 && s.is_finite()) {
            return None;
        }
        let mut cost = s * s * self.cost(&res, &st, s);
        let mut lambda = LAMBDA0;
        'steps: loop {
            let (e1, e2) = perp_basis(st.m);
            let mut jtj = SMatrix::<f64, 6, 6>::zeros();
            let mut jte = SVector::<f64, 6>::zeros();
            for (z, j) in &res {
                let w = robust_weight(z / s, params);
                if w == 0.0 {
                    continue;
                }
                add_weighted_outer(&mut jtj, &mut jte, w, j, *z);
            }
            symmetrize(&mut jtj);
            let s2 = s * s;
            if let (Some(sa), false) = (self.tp.axis_prior, self.tp.fixed_axis) {
                // As the spheroid's: the axis' offset from ±up in the tangent plane of m.
                let sg = if dot(self.up, st.m) < 0.0 { -1.0 } else { 1.0 };
                let t1 = sg * dot(self.up, e1);
                let t2 = sg * dot(self.up, e2);
                let w = s2 / (sa * sa);
                jtj[(4, 4)] += w;
                jtj[(5, 5)] += w;
                jte[4] -= w * t1;
                jte[5] -= w * t2;
            }
            if let Some((r0, sr)) = params.radius_prior {
                let w = s2 / (sr * sr);
                jtj[(3, 3)] += w;
                jte[3] += w * (st.s - r0);
            }
            if n_free == 4 {
                for k in 4..6 {
                    for r in 0..6 {
                        jtj[(k, r)] = 0.0;
                        jtj[(r, k)] = 0.0;
                    }
                    jtj[(k, k)] = 1.0;
                    jte[k] = 0.0;
                }
            }
            loop {
                if evals > self.tp.rounds.max(1) {
                    break 'steps;
                }
                let mut delta = damped(&jtj, lambda).cholesky()?.solve(&(-jte));
                if n_free == 4 {
                    delta[4] = 0.0;
                    delta[5] = 0.0;
                }
                if !delta.iter().all(|v| v.is_finite()) {
                    return None;
                }
                // A step may not shrink the scale below a tenth of itself.
                if st.s + delta[3] < 0.1 * st.s {
                    delta *= 0.9 * st.s / (-delta[3]);
                }
                let predicted = predicted_decrease(&jtj, &jte, &delta);
                if predicted.partial_cmp(&(COST_TOL * s2)) != Some(std::cmp::Ordering::Greater) {
                    break 'steps;
                }
                let next = State {
                    c: [st.c[0] + delta[0], st.c[1] + delta[1], st.c[2] + delta[2]],
                    s: st.s + delta[3],
                    m: unit([
                        st.m[0] + delta[4] * e1[0] + delta[5] * e2[0],
                        st.m[1] + delta[4] * e1[1] + delta[5] * e2[1],
                        st.m[2] + delta[4] * e1[2] + delta[5] * e2[2],
                    ])?,
                };
                if next.s.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                    return None;
                }
                self.eval(&next, &mut trial, &mut warm);
                evals += 1;
                let next_cost = s2 * self.cost(&trial, &next, s);
                if next_cost < cost {
                    // The step as a surface displacement: centre and scale by their own
                    // length, a turn by θ about a fifth of the radius·θ (the profile's
                    // departure from a sphere is of that order).
                    let turn = (delta[4] * delta[4] + delta[5] * delta[5]).sqrt() * 0.2 * st.s;
                    let moved = (delta[0] * delta[0]
                        + delta[1] * delta[1]
                        + delta[2] * delta[2]
                        + delta[3] * delta[3]
                        + turn * turn)
                        .sqrt();
                    st = next;
                    std::mem::swap(&mut res, &mut trial);
                    cost = next_cost;
                    lambda = (lambda / LAMBDA_DOWN).max(LAMBDA_MIN);
                    let rescale = rescaled(res.iter().map(|r| r.0), s, &mut scratch);
                    if let Some(ns) = rescale {
                        s = ns;
                        cost = s * s * self.cost(&res, &st, s);
                    }
                    if moved < STEP_TOL && rescale.is_none() {
                        break 'steps;
                    }
                    break;
                }
                lambda *= LAMBDA_UP;
                if lambda > LAMBDA_MAX {
                    break 'steps;
                }
            }
        }
        let sigma = valid_scale(res.iter().map(|r| r.0), &mut scratch).unwrap_or(s);
        Some((st, res, sigma))
    }
}

/// Fits the template `tp.shape` to `points[idx]` seen from `viewpoint`, starting from the
/// centre and equatorial radius of `init` with the axis `tp.up` (and, with
/// [`TemplateParams::both_signs`], also from −`tp.up`, keeping the fit of the lower robust cost
/// at the first fit's noise scale), under the noise model and robust loss of `params` (its
/// radius prior included; see the module documentation). Deterministic. `None` with fewer than
/// 8 points, a point at the viewpoint, an invalid shape or start, or a failed solve.
pub fn fit_template_ray_weighted(
    points: &[[f64; 3]],
    idx: &[usize],
    viewpoint: [f64; 3],
    init: &Sphere,
    params: &RayNoiseParams,
    tp: &TemplateParams,
) -> Option<TemplateFit> {
    if idx.len() < 8
        || !init.is_finite()
        || init.radius.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
        || tp.shape.validate().is_err()
        || idx.iter().any(|&i| i >= points.len())
    {
        return None;
    }
    let up = unit(tp.up)?;
    let all = idx;
    let idx = &*thinned(all, params.max_points);
    let (pts, rays) = viewed_points(points, idx, viewpoint)?;
    let noise: Vec<(f64, f64)> = rays.iter().map(|r| noise_at(r.1, params)).collect();
    let problem = Problem {
        pts,
        rays,
        noise,
        params,
        tp,
        up,
    };
    let c = [
        init.center[0] - viewpoint[0],
        init.center[1] - viewpoint[1],
        init.center[2] - viewpoint[2],
    ];
    let start = |m: [f64; 3]| State {
        c,
        s: init.radius,
        m,
    };
    let (mut st, mut res, sigma) = problem.solve(start(up))?;
    if tp.axis_search && !tp.fixed_axis {
        let (e1, e2) = perp_basis(up);
        let held = TemplateParams {
            fixed_axis: true,
            rounds: SEARCH_ROUNDS,
            ..*tp
        };
        let search = Problem {
            tp: &held,
            ..problem.clone()
        };
        let mut best: Option<(f64, State)> = None;
        for &(tilt, n) in &AXIS_RINGS {
            for k in 0..n {
                let phi = std::f64::consts::TAU * (k as f64 + 0.5 * (n % 2) as f64) / n as f64;
                let (sn, cs) = tilt.sin_cos();
                let Some(m) = unit([
                    cs * up[0] + sn * (phi.cos() * e1[0] + phi.sin() * e2[0]),
                    cs * up[1] + sn * (phi.cos() * e1[1] + phi.sin() * e2[1]),
                    cs * up[2] + sn * (phi.cos() * e1[2] + phi.sin() * e2[2]),
                ]) else {
                    continue;
                };
                if let Some((s1, r1, _)) = search.solve(start(m)) {
                    // Its cost with the axis prior (held fits leave it out of their own).
                    let c = problem.cost(&r1, &s1, sigma);
                    if best.as_ref().is_none_or(|(bc, _)| c < *bc) {
                        best = Some((c, s1));
                    }
                }
            }
        }
        if let Some((_, s1)) = best
            && let Some((s2, r2, _)) = problem.solve(s1)
            && problem.cost(&r2, &s2, sigma) < problem.cost(&res, &st, sigma)
        {
            st = s2;
            res = r2;
        }
    }
    if tp.both_signs
        && let Some((st2, res2, _)) = problem.solve(start([-up[0], -up[1], -up[2]]))
        && problem.cost(&res2, &st2, sigma) < problem.cost(&res, &st, sigma)
    {
        st = st2;
        res = res2;
    }
    let cost = problem.cost(&res, &st, sigma);
    if all.len() > idx.len() {
        // Thinned: every point classified at the fitted shape.
        let (pts, rays) = viewed_points(points, all, viewpoint)?;
        let basis = perp_basis(st.m);
        res = pts
            .iter()
            .zip(&rays)
            .map(|(q, (u, rho))| {
                let mut w = f64::NAN;
                let n = noise_at(*rho, params);
                point_residual(q, u, n, &st, basis, &tp.shape, params.residual, &mut w)
            })
            .collect();
    }
    let mut inliers: Vec<usize> = all
        .iter()
        .zip(&res)
        .filter(|(_, (z, _))| kept(z / sigma, params))
        .map(|(&i, _)| i)
        .collect();
    inliers.sort_unstable();
    let center = [
        st.c[0] + viewpoint[0],
        st.c[1] + viewpoint[1],
        st.c[2] + viewpoint[2],
    ];
    (center.iter().all(|v| v.is_finite()) && st.s.is_finite() && cost.is_finite()).then_some(
        TemplateFit {
            center,
            radius: st.s,
            axis: st.m,
            sigma_at_1m: sigma,
            inliers,
            cost,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::apple::Apple;

    /// The points of `apple` seen from the origin on a pixel grid of `step` radians (ray cast
    /// onto its surface: the first crossing along each ray), with depth noise σ = `sigma1`·z²
    /// along the ray from a seeded stream.
    fn view(apple: &Apple, step: f64, sigma1: f64, seed: u64) -> Vec<[f64; 3]> {
        use crate::synth::vecmath::{gauss, norm, normalize, scale};
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let c = apple.centre;
        let z = norm(c);
        let half = (apple.bounding_radius() / z).asin();
        let n = (half / step).ceil() as i64;
        let mut out = Vec::new();
        for i in -n..=n {
            for j in -n..=n {
                let d = normalize([
                    c[0] / z + i as f64 * step,
                    c[1] / z + j as f64 * step,
                    c[2] / z,
                ]);
                let mut t = z - 1.2 * apple.radius;
                let mut prev = None;
                while t < z {
                    if apple.radial_offset(scale(d, t)) < 0.0 {
                        prev = Some(t);
                        break;
                    }
                    t += 2e-4;
                }
                let Some(t1) = prev else { continue };
                let (mut lo, mut hi) = (t1 - 2e-4, t1);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if apple.radial_offset(scale(d, mid)) < 0.0 {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                let t = 0.5 * (lo + hi);
                out.push(scale(d, t + sigma1 * t * t * gauss(&mut rng)));
            }
        }
        out
    }

    fn fuji_apple(centre: [f64; 3], radius: f64, axis: [f64; 3]) -> Apple {
        let f = FruitShape::fuji();
        Apple {
            centre,
            radius,
            axis: crate::synth::vecmath::normalize(axis),
            flatten: f.flatten,
            cavity_depth: f.cavity_depth,
            cavity_width: f.cavity_width,
            calyx_depth: f.calyx_depth,
            rib: 0.0,
            rib_phase: 0.0,
            taper: f.taper,
            blush_dir: [1.0, 0.0, 0.0],
            blush: 0.5,
            noise_seed: 0,
        }
    }

    fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
        dot(a, b).clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// Oracle: on the exact points of an apple of the template's own shape (stalk end tilted
    /// towards the sensor), from a start 5.4 mm and 3 mm off and an "up" 15° off the true
    /// axis, the fit recovers the centre, the radius and the axis; with the opposite "up" and
    /// `both_signs` it finds the right end; the fixed-axis fit on the wrong axis does worse
    /// (the test can fail); and it is deterministic.
    #[test]
    fn recovers_exact_template_apple() {
        let axis = crate::synth::vecmath::normalize([0.2, -1.0, -0.8]);
        let apple = fuji_apple([0.05, -0.02, 1.5], 0.043, axis);
        let pts = view(&apple, 0.0009, 0.0, 1);
        assert!(pts.len() > 500, "{} points", pts.len());
        let idx: Vec<usize> = (0..pts.len()).collect();
        let init = Sphere {
            center: [0.053, -0.022, 1.504],
            radius: 0.040,
        };
        let off = {
            let (e1, _) = crate::synth::vecmath::basis(axis);
            crate::synth::vecmath::normalize([
                axis[0] + 0.268 * e1[0],
                axis[1] + 0.268 * e1[1],
                axis[2] + 0.268 * e1[2],
            ])
        };
        assert!((angle_deg(off, axis) - 15.0).abs() < 0.1);
        let tp = TemplateParams {
            up: off,
            axis_prior: Some(0.5),
            ..TemplateParams::default()
        };
        let rp = RayNoiseParams::default();
        let f = fit_template_ray_weighted(&pts, &idx, [0.0; 3], &init, &rp, &tp).unwrap();
        let dc = crate::synth::vecmath::norm(crate::synth::vecmath::sub(f.center, apple.centre));
        assert!(dc < 1e-4, "centre off by {dc}");
        assert!((f.radius - 0.043).abs() < 1e-4, "radius {}", f.radius);
        assert!(
            angle_deg(f.axis, axis) < 1.0,
            "axis {}°",
            angle_deg(f.axis, axis)
        );
        assert!(f.inliers.len() > pts.len() * 9 / 10);
        let again = fit_template_ray_weighted(&pts, &idx, [0.0; 3], &init, &rp, &tp).unwrap();
        assert_eq!(f, again, "not deterministic");
        let flipped = TemplateParams {
            up: [-off[0], -off[1], -off[2]],
            both_signs: true,
            ..tp
        };
        let g = fit_template_ray_weighted(&pts, &idx, [0.0; 3], &init, &rp, &flipped).unwrap();
        assert!(
            angle_deg(g.axis, axis) < 1.0,
            "sign: axis {}°",
            angle_deg(g.axis, axis)
        );
        let held = TemplateParams {
            fixed_axis: true,
            ..tp
        };
        let h = fit_template_ray_weighted(&pts, &idx, [0.0; 3], &init, &rp, &held).unwrap();
        let dh = crate::synth::vecmath::norm(crate::synth::vecmath::sub(h.center, apple.centre));
        assert!(dh > 10.0 * dc.max(1e-5), "held axis {dh} vs free {dc}");
        assert_eq!(h.axis, off);
    }

    /// A generated apple (its own random shape and ribs, not the template's) under Kinect-like
    /// noise at 1.5 m: centre within 3 mm and radius within 1.5 mm of the truth from a start
    /// 5 mm off, the axis closer to the truth than the 15° "up" it started from.
    #[test]
    fn fits_generated_noisy_apple() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let axis = crate::synth::vecmath::normalize([0.3, -1.0, -0.5]);
        let apple = Apple::random(&mut rng, [-0.03, 0.01, 1.5], 0.086, axis, [0.0, 0.0, -1.0]);
        let pts = view(&apple, 0.0009, 0.0015, 2);
        let idx: Vec<usize> = (0..pts.len()).collect();
        let (e1, _) = crate::synth::vecmath::basis(axis);
        let off = crate::synth::vecmath::normalize([
            axis[0] + 0.268 * e1[0],
            axis[1] + 0.268 * e1[1],
            axis[2] + 0.268 * e1[2],
        ]);
        let init = Sphere {
            center: [-0.027, 0.014, 1.503],
            radius: 0.041,
        };
        let tp = TemplateParams {
            up: off,
            axis_prior: Some(0.5),
            ..TemplateParams::default()
        };
        let rp = RayNoiseParams::default();
        let f = fit_template_ray_weighted(&pts, &idx, [0.0; 3], &init, &rp, &tp).unwrap();
        let dc = crate::synth::vecmath::norm(crate::synth::vecmath::sub(f.center, apple.centre));
        assert!(dc < 3e-3, "centre off by {dc}");
        assert!(
            (f.radius - apple.radius).abs() < 1.5e-3,
            "radius {} vs {}",
            f.radius,
            apple.radius
        );
        assert!(
            angle_deg(f.axis, axis) < 15.0,
            "axis {}°",
            angle_deg(f.axis, axis)
        );
        eprintln!(
            "generated apple: {} points, centre {:.2} mm, radius {:+.2} mm, axis {:.1}°",
            pts.len(),
            dc * 1e3,
            (f.radius - apple.radius) * 1e3,
            angle_deg(f.axis, axis)
        );
    }

    /// The profile's derivative is the derivative of its value (central differences), and the
    /// Fuji profile has radius 1 at the equator and the generator's mean shape elsewhere.
    #[test]
    fn profile_derivative_and_generator_match() {
        let f = FruitShape::fuji();
        for i in 1..200 {
            let t = PI * i as f64 / 200.0;
            let h = 1e-6;
            let num = (f.profile(t + h).0 - f.profile(t - h).0) / (2.0 * h);
            assert!(
                (num - f.profile(t).1).abs() < 1e-6,
                "θ {t}: {num} vs {}",
                f.profile(t).1
            );
        }
        assert!((f.profile(PI / 2.0).0 - 1.0).abs() < 1e-6);
        let a = fuji_apple([0.0; 3], 0.04, [0.0, 0.0, 1.0]);
        for i in 0..=50 {
            let t = PI * i as f64 / 50.0;
            assert!((a.radius_at(t, 0.3) - 0.04 * f.profile(t).0).abs() < 1e-12);
        }
    }
}
