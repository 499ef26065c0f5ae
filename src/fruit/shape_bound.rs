//! The information bound of an apple's centre when its shape and axis are unknown: the
//! [`bound`](super::bound) module's Cramér–Rao / van Trees bound for the synthetic orchard
//! generator's own surface (`synth::apple::Apple::radius_at`) instead of a perfect sphere.
//!
//! **Model.** The fruit is the star-shaped surface ‖p − c‖ = R(θ, φ; ψ) about its centre c, θ
//! the polar angle from the stalk end of its axis a and φ the azimuth about it from the frame
//! vector e₁ (e₂ = a × e₁), with R the generator's
//! R = r/√(sin²θ + cos²θ/f²) − κ r e^{−(θ/w)²} − λ r e^{−((π−θ)/0.35)²} + r sin²θ (ρ_a sin 5φ +
//! ρ_b cos 5φ) + τ r cos θ sin θ
//! ([`ShapedFruit::radius_at`]; the unit test checks it against `Apple::radius_at` to 1e-12).
//! The generator's rib amplitude and phase (ρ, ϕ) enter as ρ_a = ρ cos ϕ, ρ_b = ρ sin ϕ, which
//! is the same surface but smooth in its parameters (the phase has no information as ρ → 0).
//! Ray i, p(t) = o + t d, meets it first at t_i(ψ) and returns z_i = t_i + σ(t_i) ε_i, the
//! [`bound`](super::bound) module's sensor.
//!
//! **Parameters** ψ, in the order of [`PARAM_NAMES`]: the centre (3), the nominal radius r,
//! two small rotations (α, β) of the whole fruit about e₁ and e₂ (the axis's two degrees of
//! freedom in the tangent plane of the true axis; the third rotation, about the axis itself,
//! is the ribs' phase, carried by ρ_a, ρ_b), and the shape: flattening f, cavity depth κ and
//! width w, calyx depth λ, the ribs ρ_a, ρ_b and the taper τ. The calyx width (0.35 rad) is
//! fixed in the generator and so here. [`Unknowns`] picks which of them are estimated; the
//! others are taken as known.
//!
//! **Gradient.** With F(p; ψ) = ‖p − c‖ − R(θ(p), φ(p); ψ) (positive outside), the hit
//! satisfies F(o + t d; ψ) = 0, so ∂t/∂ψ = −(∂F/∂ψ)/(∇F·d) (implicit differentiation at the
//! true hit, [`ShapedFruit::depth_gradient`]). ∇F = q/‖q‖ − ∂R/∂θ ∇θ − ∂R/∂φ ∇φ analytically
//! ([`ShapedFruit::offset_gradient`], q = p − c); then exactly ∂F/∂c = −∇F (F depends on p − c
//! only), ∂F/∂r = −R/r (R is linear in r), ∂F/∂α = −(e₁ × q)·∇F and likewise for β (turning
//! the fruit by ω turns q by −ω in its own frame), and ∂F/∂(shape) = −∂R/∂(shape) by central
//! differences of R (step 1e-6). For a sphere this is
//! the [`bound`](super::bound) module's analytic gradient (unit test: 1e-6 relative), and the
//! unit test checks every component against central differences of the ray–surface
//! intersection itself ([`ShapedFruit::front_intersection`]: a march along the ray inside the
//! bounding sphere in 0.2 mm steps to the first sign change of F, then bisection; a ray that
//! only clips the surface between two samples is found by a golden-section search for F's
//! minimum near the smallest sample).
//!
//! **Information and priors.** J = Σ_i g_i g_iᵀ/σ_i² ([`shape_information`]); the bound
//! ([`shape_bound`]) is (J + J_P)⁻¹ restricted to the unknowns, J_P the prior's information
//! ([`ShapePrior::information`]): 1/σ_r² on the radius, a 2 × 2 block on the axis rotation, and
//! 1/sd² on each shape parameter. Van Trees' Bayesian bound needs a prior density that is
//! smooth and vanishes at the ends of its support; the generator draws its shape parameters
//! uniformly (`Apple::random`), whose Fisher information is infinite, and van Trees with it
//! says nothing beyond "shape known". [`ShapePriorKind`] therefore replaces each uniform
//! range [a, b] by a nearby smooth prior: a Gaussian of the same sd (b − a)/√12 (information
//! 12/(b − a)²), or a Beta(3, 3) on the same range (information 40/(b − a)²: more peaked, so a
//! lower bound); the ribs' (ρ_a, ρ_b) by a Gaussian of the same second moment in both kinds.
//! The bound with these priors is the bound of a nearby problem, not of the generator's exact
//! one. As in [`bound`](super::bound), the information is evaluated at the fruit's true
//! parameters (per fruit, conditioned on its rays), not averaged over the prior: it is van
//! Trees' bound for a fruit whose information varies little over the prior's range.
//!
//! **Attained?** [`fit_shape_map`] is the maximum-likelihood (no prior) or maximum a posteriori
//! fit of the same model (Gauss–Newton on the depths with the priors as penalties). Measured:
//! on one generator apple at 1.5 m (rays below 80° incidence, 200 seeded draws, centre and
//! radius on the known shape) its mean squared centre error is 1.19 × tr of the bound (unit
//! test); on the benchmark's apples (`fruits --bound`, fits started at the truth) the
//! 13-parameter MAP fit's mean ‖e‖ is within 2–11 % of the shape-and-axis-unknown bound, in
//! mean squared error 0.77–0.95 of it.
//!
//! **What the bound ignores** (as [`bound`](super::bound)'s): the silhouette's information
//! (which pixels hit the fruit; an estimator that fits the outline can beat the bound where it
//! is not occluded), the variance's own dependence on ψ (negligible, measured there), lateral
//! noise, and biased estimators (which beat the bound without its prior term only by a prior
//! of their own: with the prior term they beat it only when that prior is wrong for the
//! population, i.e. the bound assumes the generator's distributions are known).

use super::bound::gaussian_mean_norm;
use crate::synth::apple::Apple;
use crate::synth::kinect::CameraPose;
use crate::vec3::{V3, add, axpy, cross, dot, norm, scale, sub};
use nalgebra::{DMatrix, Matrix2, Matrix3, SMatrix, SymmetricEigen};
use std::f64::consts::PI;

/// Number of parameters ψ of the model (module documentation).
pub const N_PARAMS: usize = 13;

/// The parameters' names, in ψ's order (module documentation).
pub const PARAM_NAMES: [&str; N_PARAMS] = [
    "c_x",
    "c_y",
    "c_z",
    "radius",
    "axis α (about e₁)",
    "axis β (about e₂)",
    "flatten",
    "cavity depth",
    "cavity width",
    "calyx depth",
    "rib ρ_a (sin 5φ)",
    "rib ρ_b (cos 5φ)",
    "taper",
];

/// The generator's calyx half-width (radians), fixed in `Apple::radius_at`.
pub const CALYX_WIDTH: f64 = 0.35;

/// The uniform ranges `Apple::random` draws the shape from (the unit test checks them against
/// its draws): flatten, cavity depth, cavity width (rad), calyx depth, rib amplitude, taper.
/// The rib phase is uniform on [0, 2π).
pub const GENERATOR_RANGES: [(&str, f64, f64); 6] = [
    ("flatten", 0.84, 0.94),
    ("cavity depth", 0.14, 0.22),
    ("cavity width", 0.32, 0.45),
    ("calyx depth", 0.06, 0.11),
    ("rib amplitude", 0.006, 0.02),
    ("taper", 0.0, 0.05),
];

/// Steps of the march along a ray (metres along the ray).
const MARCH_STEP: f64 = 2e-4;

/// A point in a [`ShapedFruit`]'s frame, for the surface function's gradients: its offset
/// `q` from the centre, its coordinates (x, y along e₁, e₂; z along the axis), ρ = √(x² + y²),
/// d = ‖q‖ and their squares. Shared by [`ShapedFruit::offset_gradient`] and the shape fit's
/// fused evaluation so that both differentiate θ and φ the same way.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LocalPoint {
    pub q: V3,
    pub e2: V3,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub rho2: f64,
    pub rho: f64,
    pub d2: f64,
    pub d: f64,
}

impl LocalPoint {
    /// ∇θ and ∇φ at the point (θ from the axis, φ about it from e₁).
    pub(crate) fn angle_gradients(&self, f: &ShapedFruit) -> (V3, V3) {
        let radial = add(scale(f.e1, self.x), scale(self.e2, self.y));
        let grad_theta = axpy(
            scale(radial, self.z / (self.d2 * self.rho)),
            -self.rho / self.d2,
            f.axis,
        );
        let grad_phi = scale(
            sub(scale(self.e2, self.x), scale(f.e1, self.y)),
            1.0 / self.rho2,
        );
        (grad_theta, grad_phi)
    }
}

/// The generator's fruit surface in some frame (the sensor's, for a bound), with the
/// parameters of the module documentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapedFruit {
    /// Centre c (m): the point the surface is star-shaped about.
    pub centre: V3,
    /// Nominal (mean equatorial) radius r (m).
    pub radius: f64,
    /// Unit axis a, from the centre towards the stalk cavity (θ = 0).
    pub axis: V3,
    /// Unit vector ⊥ `axis` where φ = 0; e₂ = a × e₁.
    pub e1: V3,
    /// Shape (ψ₆…ψ₁₂): flatten, cavity depth, cavity width (rad), calyx depth, ρ_a, ρ_b, taper.
    pub shape: [f64; 7],
}

impl ShapedFruit {
    /// A perfect sphere (flatten 1, no cavity, calyx, ribs or taper) with its axis along z: the
    /// shape whose bound is [`bound::sphere_bound`](super::bound::sphere_bound)'s.
    pub fn sphere(centre: V3, radius: f64) -> ShapedFruit {
        ShapedFruit {
            centre,
            radius,
            axis: [0.0, 0.0, 1.0],
            e1: [1.0, 0.0, 0.0],
            shape: [1.0, 0.0, 0.385, 0.0, 0.0, 0.0, 0.0],
        }
    }

    /// The generator's apple (world frame) in the frame of `pose` (the sensor's: centre
    /// `pose.to_sensor`, directions turned by its rotation), its rib amplitude and phase as
    /// (ρ_a, ρ_b). The frame vector e₁ is the one `Apple::radius_at`'s azimuth is measured from,
    /// so the surfaces agree point for point.
    pub fn in_sensor_frame(apple: &Apple, pose: &CameraPose) -> ShapedFruit {
        let rot = |v: V3| {
            let r = &pose.rotation;
            [dot(r[0], v), dot(r[1], v), dot(r[2], v)]
        };
        let (e1, _) = crate::synth::vecmath::basis(apple.axis);
        ShapedFruit {
            centre: pose.to_sensor(apple.centre),
            radius: apple.radius,
            axis: rot(apple.axis),
            e1: rot(e1),
            shape: [
                apple.flatten,
                apple.cavity_depth,
                apple.cavity_width,
                apple.calyx_depth,
                apple.rib * apple.rib_phase.cos(),
                apple.rib * apple.rib_phase.sin(),
                apple.taper,
            ],
        }
    }

    /// e₂ = a × e₁.
    pub fn e2(&self) -> V3 {
        cross(self.axis, self.e1)
    }

    /// The fruit turned by the small rotation α e₁ + β e₂ about its centre (ψ₄, ψ₅): the frame
    /// (a, e₁) turned by Rodrigues' formula.
    pub fn rotated(&self, alpha: f64, beta: f64) -> ShapedFruit {
        let w = add(scale(self.e1, alpha), scale(self.e2(), beta));
        let angle = norm(w);
        if angle == 0.0 {
            return *self;
        }
        let k = scale(w, 1.0 / angle);
        let (s, c) = angle.sin_cos();
        let turn = |v: V3| {
            add(
                add(scale(v, c), scale(cross(k, v), s)),
                scale(k, dot(k, v) * (1.0 - c)),
            )
        };
        ShapedFruit {
            axis: turn(self.axis),
            e1: turn(self.e1),
            ..*self
        }
    }

    /// The surface radius R(θ, φ) (m) at polar angle `theta` from the stalk end and azimuth
    /// `phi` from e₁: the generator's formula (module documentation).
    pub fn radius_at(&self, theta: f64, phi: f64) -> f64 {
        radius_of(self.radius, &self.shape, theta, phi)
    }

    /// (θ, φ, ‖q‖) of q = p − c in the fruit's frame; θ by atan2, accurate near the poles.
    fn polar(&self, p: V3) -> (f64, f64, f64) {
        let q = sub(p, self.centre);
        let d = norm(q);
        let along = dot(q, self.axis);
        let theta = norm(cross(q, self.axis)).atan2(along);
        let phi = dot(q, self.e2()).atan2(dot(q, self.e1));
        (theta, phi, d)
    }

    /// F(p) = ‖p − c‖ − R(θ, φ): the signed radial distance of `p` from the surface (positive
    /// outside; `Apple::radial_offset` in this frame).
    pub fn surface_offset(&self, p: V3) -> f64 {
        let (theta, phi, d) = self.polar(p);
        d - self.radius_at(theta, phi)
    }

    /// A radius no surface point exceeds (m): the ellipse's larger semi-axis plus the ribs' and
    /// the taper's largest outward terms (and the dents', when negative), with a margin.
    pub fn bounding_radius(&self) -> f64 {
        let s = &self.shape;
        let r = self.radius.abs();
        r * (s[0].abs().max(1.0)
            + (-s[1]).max(0.0)
            + (-s[3]).max(0.0)
            + s[4].hypot(s[5])
            + 0.5 * s[6].abs())
            * 1.001
            + 1e-9
    }

    /// The ray parameter t > 0 of the first intersection of o + t·d with the surface, `None`
    /// when the ray misses it (module documentation: a march in 0.2 mm steps, bisection, and a
    /// search for a clipped chord between samples). `d` need not be a unit vector.
    pub fn front_intersection(&self, origin: V3, dir: V3) -> Option<f64> {
        let dd = dot(dir, dir);
        if !(dd.is_finite() && dd > 0.0) {
            return None;
        }
        let oc = sub(self.centre, origin);
        let t0 = dot(dir, oc) / dd;
        let miss2 = (dot(oc, oc) - t0 * t0 * dd).max(0.0);
        let rb = self.bounding_radius();
        if miss2.is_nan() || miss2 >= rb * rb {
            return None;
        }
        let half = ((rb * rb - miss2) / dd).sqrt();
        let (t_in, t_out) = (t0 - half, t0 + half);
        let f = |t: f64| self.surface_offset(axpy(origin, t, dir));
        let step = MARCH_STEP / dd.sqrt();
        let n = ((t_out - t_in) / step).ceil().max(1.0) as usize;
        let mut t_prev = t_in;
        let (mut t_min, mut f_min) = (t_in, f(t_in));
        for k in 1..=n {
            let t = (t_in + k as f64 * step).min(t_out);
            let v = f(t);
            if v <= 0.0 {
                return bisect(&f, t_prev, t).filter(|&t| t > 0.0);
            }
            if v < f_min {
                (t_min, f_min) = (t, v);
            }
            t_prev = t;
        }
        // No sample inside: a chord shorter than a step may lie near the smallest sample.
        let (mut a, mut b) = ((t_min - step).max(t_in), (t_min + step).min(t_out));
        let g = 0.5 * (5f64.sqrt() - 1.0);
        let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
        let (mut f1, mut f2) = (f(x1), f(x2));
        for _ in 0..80 {
            if f1.min(f2) <= 0.0 {
                break;
            }
            if f1 < f2 {
                (b, x2, f2) = (x2, x1, f1);
                x1 = b - g * (b - a);
                f1 = f(x1);
            } else {
                (a, x1, f1) = (x1, x2, f2);
                x2 = a + g * (b - a);
                f2 = f(x2);
            }
        }
        let inside = if f1 <= 0.0 {
            x1
        } else if f2 <= 0.0 {
            x2
        } else {
            return None;
        };
        bisect(&f, (t_min - step).max(t_in), inside).filter(|&t| t > 0.0)
    }

    /// The front intersection near `guess` (a ray parameter of a nearby surface's hit): Newton's
    /// iteration on F(o + t d) from `guess`, accepted when it converges within 5 mm of it onto a
    /// surface entered from outside (∇F·d < 0), else [`ShapedFruit::front_intersection`]. For
    /// fits, whose iterates move the hits little; not guaranteed to be the first hit when the
    /// surface folds within those 5 mm.
    pub fn front_intersection_near(&self, origin: V3, dir: V3, guess: f64) -> Option<f64> {
        let len = norm(dir);
        let mut t = guess;
        for _ in 0..12 {
            let p = axpy(origin, t, dir);
            let Some(g) = self.offset_gradient(p) else {
                break;
            };
            let slope = dot(g, dir);
            if slope.is_nan() || slope >= 0.0 {
                break;
            }
            let step = self.surface_offset(p) / slope;
            t -= step;
            if !t.is_finite() || (t - guess).abs() * len > 5e-3 {
                break;
            }
            if step.abs() * len < 1e-13 {
                return (t > 0.0).then_some(t);
            }
        }
        self.front_intersection(origin, dir)
    }

    /// `p` in the fruit's frame ([`LocalPoint`]); `None` on the axis itself or at the centre,
    /// where θ or φ has no gradient.
    pub(crate) fn local(&self, p: V3) -> Option<LocalPoint> {
        let q = sub(p, self.centre);
        let e2 = self.e2();
        let (x, y, z) = (dot(q, self.e1), dot(q, e2), dot(q, self.axis));
        let rho2 = x * x + y * y;
        let rho = rho2.sqrt();
        let d2 = rho2 + z * z;
        let d = d2.sqrt();
        if !(rho > 1e-12 * d && d > 0.0) {
            return None;
        }
        Some(LocalPoint {
            q,
            e2,
            x,
            y,
            z,
            rho2,
            rho,
            d2,
            d,
        })
    }

    /// ∇F at `p` (the surface's outward normal scaled by 1/cos of its angle to the radius):
    /// q/‖q‖ − ∂R/∂θ ∇θ − ∂R/∂φ ∇φ, analytic. `None` on the axis itself (θ = 0 or π, where the
    /// generator's taper makes a cone point) or at the centre.
    pub fn offset_gradient(&self, p: V3) -> Option<V3> {
        let l = self.local(p)?;
        let theta = l.rho.atan2(l.z);
        let phi = l.y.atan2(l.x);
        let (r_theta, r_phi) = radius_derivatives(self.radius, &self.shape, theta, phi);
        let (grad_theta, grad_phi) = l.angle_gradients(self);
        let g = sub(
            sub(scale(l.q, 1.0 / l.d), scale(grad_theta, r_theta)),
            scale(grad_phi, r_phi),
        );
        g.iter().all(|v| v.is_finite()).then_some(g)
    }

    /// The gradient ∂t/∂ψ (the 13 parameters of [`PARAM_NAMES`]) of the front intersection t
    /// of o + t·d with the surface, at that t, by implicit differentiation (module
    /// documentation). `None` when the ray is tangent there (∇F·d ≈ 0) or not finite.
    pub fn depth_gradient(&self, origin: V3, dir: V3, t: f64) -> Option<[f64; N_PARAMS]> {
        let p = axpy(origin, t, dir);
        let q = sub(p, self.centre);
        let grad = self.offset_gradient(p)?;
        let dfdt = dot(grad, dir);
        if !(dfdt.is_finite() && dfdt.abs() > 1e-9 * norm(dir) * norm(grad)) {
            return None;
        }
        let (theta, phi, _) = self.polar(p);
        let mut g = [0.0; N_PARAMS];
        for k in 0..3 {
            g[k] = grad[k] / dfdt;
        }
        g[3] = self.radius_at(theta, phi) / self.radius / dfdt;
        g[4] = dot(cross(self.e1, q), grad) / dfdt;
        g[5] = dot(cross(self.e2(), q), grad) / dfdt;
        let hs = 1e-6;
        for k in 0..7 {
            let (mut sp, mut sm) = (self.shape, self.shape);
            sp[k] += hs;
            sm[k] -= hs;
            let d_r = (radius_of(self.radius, &sp, theta, phi)
                - radius_of(self.radius, &sm, theta, phi))
                / (2.0 * hs);
            g[6 + k] = d_r / dfdt;
        }
        g.iter().all(|v| v.is_finite()).then_some(g)
    }
}

/// The generator's R(θ, φ) for radius `r` and `shape` (module documentation).
fn radius_of(r: f64, s: &[f64; 7], theta: f64, phi: f64) -> f64 {
    let (sn, cs) = theta.sin_cos();
    let ell = r / (sn * sn + cs * cs / (s[0] * s[0])).sqrt();
    let cavity = s[1] * r * (-(theta / s[2]).powi(2)).exp();
    let calyx = s[3] * r * (-((PI - theta) / CALYX_WIDTH).powi(2)).exp();
    let (s5, c5) = (5.0 * phi).sin_cos();
    let rib = r * sn * sn * (s[4] * s5 + s[5] * c5);
    let taper = s[6] * r * cs * sn;
    ell - cavity - calyx + rib + taper
}

/// (∂R/∂θ, ∂R/∂φ) of [`radius_of`], analytic (exactly zero for a sphere).
fn radius_derivatives(r: f64, s: &[f64; 7], theta: f64, phi: f64) -> (f64, f64) {
    let (sn, cs) = theta.sin_cos();
    let f2 = s[0] * s[0];
    let qq = sn * sn + cs * cs / f2;
    let d_ell = -r * sn * cs * (1.0 - 1.0 / f2) / (qq * qq.sqrt());
    let cavity = s[1] * r * (-(theta / s[2]).powi(2)).exp();
    let d_cavity = cavity * (-2.0 * theta / (s[2] * s[2]));
    let u = PI - theta;
    let calyx = s[3] * r * (-(u / CALYX_WIDTH).powi(2)).exp();
    let d_calyx = calyx * (2.0 * u / (CALYX_WIDTH * CALYX_WIDTH));
    let (s5, c5) = (5.0 * phi).sin_cos();
    let ribs = s[4] * s5 + s[5] * c5;
    let d_rib_theta = r * 2.0 * sn * cs * ribs;
    let d_rib_phi = r * sn * sn * 5.0 * (s[4] * c5 - s[5] * s5);
    let d_taper = s[6] * r * (cs * cs - sn * sn);
    (
        d_ell - d_cavity - d_calyx + d_rib_theta + d_taper,
        d_rib_phi,
    )
}

/// Bisection of `f` between `a` (f > 0) and `b` (f ≤ 0) to the last bit: the root's t.
fn bisect(f: &impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> Option<f64> {
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if m <= a.min(b) || m >= a.max(b) {
            break;
        }
        if f(m) <= 0.0 {
            b = m;
        } else {
            a = m;
        }
    }
    let t = 0.5 * (a + b);
    t.is_finite().then_some(t)
}

/// The Fisher information of ψ from the depths along `dirs` seen from `origin`
/// ([`shape_information`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeInformation {
    /// J = Σ g gᵀ/σ² over the rays that meet the surface (ψ's order, SI units and radians).
    pub information: SMatrix<f64, N_PARAMS, N_PARAMS>,
    /// Rays that met the surface with a finite gradient and noise.
    pub rays: usize,
    /// Rays skipped: missed the surface, tangent, or σ not positive and finite.
    pub skipped: usize,
}

/// The information J of the fruit's 13 parameters from the depths (ray parameters t) along
/// `dirs` from `origin`, each with noise `sigma(t)` (m): J = Σ g gᵀ/σ(t)² over the rays that
/// meet the surface, g = [`ShapedFruit::depth_gradient`] at the true hit.
pub fn shape_information<F: Fn(f64) -> f64>(
    origin: V3,
    dirs: &[V3],
    fruit: &ShapedFruit,
    sigma: F,
) -> ShapeInformation {
    let mut info = SMatrix::<f64, N_PARAMS, N_PARAMS>::zeros();
    let (mut rays, mut skipped) = (0, 0);
    for &d in dirs {
        let Some((t, g)) = fruit
            .front_intersection(origin, d)
            .and_then(|t| fruit.depth_gradient(origin, d, t).map(|g| (t, g)))
        else {
            skipped += 1;
            continue;
        };
        let s = sigma(t);
        if !(s.is_finite() && s > 0.0) {
            skipped += 1;
            continue;
        }
        let g = SMatrix::<f64, N_PARAMS, 1>::from(g);
        info += (g * g.transpose()) / (s * s);
        rays += 1;
    }
    ShapeInformation {
        information: info,
        rays,
        skipped,
    }
}

/// Which parameters are estimated; the others are known exactly.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unknowns {
    /// Centre and radius, the true shape and axis known (the "sphere-like" bound of the true
    /// surface).
    Pose,
    /// Centre, radius and the axis (α, β); the shape known.
    PoseAxis,
    /// Centre, radius and the shape; the axis known.
    PoseShape,
    /// All 13: centre, radius, axis and shape.
    All,
}

impl Unknowns {
    /// The indices into ψ of the unknowns, centre first.
    pub fn indices(self) -> Vec<usize> {
        match self {
            Unknowns::Pose => (0..4).collect(),
            Unknowns::PoseAxis => (0..6).collect(),
            Unknowns::PoseShape => (0..4).chain(6..N_PARAMS).collect(),
            Unknowns::All => (0..N_PARAMS).collect(),
        }
    }
}

/// The smooth stand-in for the generator's uniform shape ranges (module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShapePriorKind {
    /// A Gaussian of the uniform's sd (b − a)/√12 per parameter.
    Gaussian,
    /// A Beta(3, 3) density on the same range, information 40/(b − a)² (as a Gaussian of sd
    /// (b − a)/√40); the ribs keep the Gaussian.
    Beta33,
}

/// The generator's shape prior's sds, ψ₆…ψ₁₂'s order, for a [`ShapePriorKind`]: for the range
/// parameters (b − a)/√12 (Gaussian) or (b − a)/√40 (Beta(3, 3): the sd of the Gaussian with
/// its information); for each of ρ_a, ρ_b √(E\[ρ²\]/2) with ρ uniform on its range (the
/// second moment of ρ cos ϕ for a uniform phase), in both kinds.
pub fn generator_shape_sd(kind: ShapePriorKind) -> [f64; 7] {
    let k = match kind {
        ShapePriorKind::Gaussian => 12f64.sqrt(),
        ShapePriorKind::Beta33 => 40f64.sqrt(),
    };
    let sd = |i: usize| (GENERATOR_RANGES[i].2 - GENERATOR_RANGES[i].1) / k;
    let (a, b) = (GENERATOR_RANGES[4].1, GENERATOR_RANGES[4].2);
    let rib2 = (b * b * b - a * a * a) / (3.0 * (b - a));
    let rib = (0.5 * rib2).sqrt();
    [sd(0), sd(1), sd(2), sd(3), rib, rib, sd(5)]
}

/// The prior of a [`shape_bound`]: independent blocks on the radius, the axis rotation and the
/// shape. A block left `None` adds no information (a flat prior).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ShapePrior {
    /// Standard deviation (m) of a Gaussian prior on the radius.
    pub radius_sd: Option<f64>,
    /// The axis prior's information on (α, β) (rad⁻²), e.g. the gravity cue's (the experiment
    /// maps the generator's distribution of the axis about up to the fruit's (α, β)).
    pub axis_information: Option<Matrix2<f64>>,
    /// Standard deviations of Gaussian priors on the seven shape parameters (ψ₆…ψ₁₂), e.g.
    /// [`generator_shape_sd`].
    pub shape_sd: Option<[f64; 7]>,
}

impl ShapePrior {
    /// The prior's information J_P (13 × 13, block diagonal).
    pub fn information(&self) -> SMatrix<f64, N_PARAMS, N_PARAMS> {
        let mut j = SMatrix::<f64, N_PARAMS, N_PARAMS>::zeros();
        if let Some(sr) = self.radius_sd.filter(|s| s.is_finite() && *s > 0.0) {
            j[(3, 3)] = 1.0 / (sr * sr);
        }
        if let Some(a) = self.axis_information {
            j.fixed_view_mut::<2, 2>(4, 4).copy_from(&a);
        }
        if let Some(sd) = self.shape_sd {
            for (k, s) in sd.iter().enumerate() {
                if s.is_finite() && *s > 0.0 {
                    j[(6 + k, 6 + k)] = 1.0 / (s * s);
                }
            }
        }
        j
    }
}

/// The bound of one fruit's centre ([`shape_bound`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeBound {
    /// The centre block of (J + J_P)⁻¹ over the unknowns (m²).
    pub position_covariance: Matrix3<f64>,
    /// RMS centre error bound √tr (m).
    pub position_rms: f64,
    /// Mean ‖e‖ of e ~ N(0, `position_covariance`) (m; [`gaussian_mean_norm`]).
    pub position_mean_norm: f64,
    /// Radius sd bound (m).
    pub radius_sd: f64,
    /// RMS axis angle bound √(var α + var β) (rad), when the axis is unknown.
    pub axis_rms: Option<f64>,
}

/// The bound (J + J_P)⁻¹ of the `unknowns` (the others known), from a fruit's information
/// `info` ([`shape_information`]) and its prior's `prior` ([`ShapePrior::information`]);
/// `radius` (m) sets the units the singularity test compares the parameters in. `None` when
/// the matrix is not finite or singular (smallest eigenvalue below 1e-12 of the largest, each
/// parameter in the unit that moves the surface by about 1 mm: the rays do not fix the
/// unknowns and the prior does not either).
pub fn shape_bound(
    info: &SMatrix<f64, N_PARAMS, N_PARAMS>,
    prior: &SMatrix<f64, N_PARAMS, N_PARAMS>,
    unknowns: Unknowns,
    radius: f64,
) -> Option<ShapeBound> {
    let idx = unknowns.indices();
    let n = idx.len();
    let m = DMatrix::from_fn(n, n, |i, j| {
        info[(idx[i], idx[j])] + prior[(idx[i], idx[j])]
    });
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    // Each parameter in the unit that moves the surface by about 1 mm (1 mm for the centre and
    // the radius, 1 mm / r for the angles and the shape fractions), so that the singularity
    // test compares like with like; then invert by the eigen-decomposition of the scaled,
    // symmetric positive definite matrix.
    if !(radius.is_finite() && radius > 0.0) {
        return None;
    }
    let d: Vec<f64> = idx
        .iter()
        .map(|&k| if k < 4 { 1e3 } else { 1e3 * radius })
        .collect();
    let scaled = DMatrix::from_fn(n, n, |i, j| m[(i, j)] / (d[i] * d[j]));
    let eig = SymmetricEigen::new(scaled);
    let max = eig.eigenvalues.max();
    let min = eig.eigenvalues.min();
    if !(max > 0.0 && min > 1e-12 * max) {
        return None;
    }
    let inv = eig.eigenvalues.map(|l| 1.0 / l);
    let si = &eig.eigenvectors * DMatrix::from_diagonal(&inv) * eig.eigenvectors.transpose();
    let cov = DMatrix::from_fn(n, n, |i, j| si[(i, j)] / (d[i] * d[j]));
    let cc = Matrix3::from_fn(|i, j| cov[(i, j)]);
    let axis_rms = idx
        .iter()
        .position(|&k| k == 4)
        .map(|i| (cov[(i, i)] + cov[(i + 1, i + 1)]).max(0.0).sqrt());
    Some(ShapeBound {
        position_covariance: cc,
        position_rms: cc.trace().max(0.0).sqrt(),
        position_mean_norm: gaussian_mean_norm(&cc),
        radius_sd: cov[(3, 3)].max(0.0).sqrt(),
        axis_rms,
    })
}

/// The priors of [`fit_shape_map`], as penalties on the unknowns (the same Gaussians as a
/// [`ShapePrior`], with their means).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MapPrior {
    /// (mean, sd) of the radius (m).
    pub radius: Option<(f64, f64)>,
    /// (up, sd): a Gaussian on the axis's tilt from the unit vector `up`, isotropic with sd
    /// (rad) per tangent component (of the rotation vector from up to the axis).
    pub axis: Option<(V3, f64)>,
    /// (means, sds) of the seven shape parameters.
    pub shape: Option<([f64; 7], [f64; 7])>,
}

impl MapPrior {
    /// The prior's residuals (value − mean)/sd, appended to `out` for the unknowns in `idx`.
    fn residuals(&self, f: &ShapedFruit, idx: &[usize], out: &mut Vec<f64>) {
        if let Some((m, sd)) = self.radius
            && idx.contains(&3)
        {
            out.push((f.radius - m) / sd);
        }
        if let Some((up, sd)) = self.axis
            && idx.contains(&4)
        {
            let u = tilt_from(up, f.axis);
            out.push(u[0] / sd);
            out.push(u[1] / sd);
        }
        if let Some((m, sd)) = self.shape {
            for k in 0..7 {
                if idx.contains(&(6 + k)) {
                    out.push((f.shape[k] - m[k]) / sd[k]);
                }
            }
        }
    }
}

/// The rotation vector from `up` to `axis` (unit vectors), its components on a fixed basis
/// ⊥ `up` (`synth::vecmath::basis`).
fn tilt_from(up: V3, axis: V3) -> [f64; 2] {
    tilt_on(up, axis, crate::synth::vecmath::basis(up))
}

/// The rotation vector from `up` to `axis` (unit vectors), its components on `basis` (two
/// unit vectors ⊥ `up`): the axis prior's residual, shared with [`super::shape_fit`], which
/// keeps the basis of its `up` instead of recomputing it.
pub(crate) fn tilt_on(up: V3, axis: V3, basis: (V3, V3)) -> [f64; 2] {
    let k = cross(up, axis);
    let s = norm(k);
    let theta = s.atan2(dot(up, axis));
    let scale_k = if s > 1e-12 { theta / s } else { 1.0 };
    [dot(k, basis.0) * scale_k, dot(k, basis.1) * scale_k]
}

/// The fruit moved by the step `delta` over the unknowns `idx` (centre and radius added, the
/// axis turned by [`ShapedFruit::rotated`], the shape added); shared with
/// [`super::shape_fit`].
pub(crate) fn stepped(f: &ShapedFruit, idx: &[usize], delta: &[f64]) -> ShapedFruit {
    let mut g = *f;
    let (mut al, mut be) = (0.0, 0.0);
    for (&k, &d) in idx.iter().zip(delta) {
        match k {
            0..3 => g.centre[k] += d,
            3 => g.radius += d,
            4 => al = d,
            5 => be = d,
            _ => g.shape[k - 6] += d,
        }
    }
    g.rotated(al, be)
}

/// The Jacobian by central differences (step 1e-7) over the unknowns `idx` of a residual
/// vector of `rows` entries (a prior's, whose derivatives are not worth writing out): the
/// Gauss–Newton fits of this module and of [`super::shape_fit`] add it to their normal
/// equations.
pub(crate) fn central_jacobian(
    f: &ShapedFruit,
    idx: &[usize],
    rows: usize,
    mut residuals: impl FnMut(&ShapedFruit) -> Vec<f64>,
) -> DMatrix<f64> {
    let h = 1e-7;
    let n = idx.len();
    let mut jac = DMatrix::<f64>::zeros(rows, n);
    for i in 0..n {
        let mut e = vec![0.0; n];
        e[i] = h;
        let rp = residuals(&stepped(f, idx, &e));
        e[i] = -h;
        let rm = residuals(&stepped(f, idx, &e));
        for k in 0..rows {
            jac[(k, i)] = (rp[k] - rm[k]) / (2.0 * h);
        }
    }
    jac
}

/// A Gauss–Newton step taken with halving: `step` over the unknowns `idx`, halved at most
/// `tries` times until the trial fruit has a positive radius and a cost (by `cost`, which also
/// returns what the caller keeps of the trial, e.g. each ray's hit) no higher than `current`.
/// `None` when no trial qualified (the fit has converged or is stuck).
pub(crate) fn halving_step<H>(
    f: &ShapedFruit,
    idx: &[usize],
    step: &[f64],
    tries: usize,
    current: f64,
    mut cost: impl FnMut(&ShapedFruit) -> (f64, H),
) -> Option<(ShapedFruit, f64, H)> {
    let mut scale_f = 1.0;
    for _ in 0..tries {
        let delta: Vec<f64> = step.iter().map(|v| v * scale_f).collect();
        let trial = stepped(f, idx, &delta);
        if trial.radius > 0.0 {
            let (ct, kept) = cost(&trial);
            if ct <= current {
                return Some((trial, ct, kept));
            }
        }
        scale_f *= 0.5;
    }
    None
}

/// The maximum a posteriori fit of the `unknowns` of a [`ShapedFruit`] to `depths` (ray
/// parameters) measured along `dirs` from `origin`, the noise σ(t) known, with `prior`'s
/// penalties (none: the maximum-likelihood fit): Gauss–Newton from `start` (the other
/// parameters held at `start`'s) with step halving so the cost never rises, at most 30 steps.
/// A ray that misses the current surface is continued by its closest approach to the centre
/// (as [`bound::fit_depths_ml`](super::bound::fit_depths_ml)). The estimator the experiment
/// sets beside [`shape_bound`]; it needs a good start (the experiment starts it at the truth,
/// which it reads for that only). `None` when the lengths differ or the normal equations are
/// singular.
pub fn fit_shape_map<F: Fn(f64) -> f64>(
    origin: V3,
    dirs: &[V3],
    depths: &[f64],
    sigma: F,
    start: &ShapedFruit,
    prior: &MapPrior,
    unknowns: Unknowns,
) -> Option<ShapedFruit> {
    if dirs.len() != depths.len() {
        return None;
    }
    let idx = unknowns.indices();
    let n = idx.len();
    let w: Vec<f64> = depths.iter().map(|&z| 1.0 / sigma(z).powi(2)).collect();
    // The depth and its gradient along ray `d` for the fruit `f`, the hit searched near
    // `guess` (the previous iterate's, when there is one).
    let model = |f: &ShapedFruit, d: V3, guess: Option<f64>| -> (f64, [f64; N_PARAMS], bool) {
        let t = match guess {
            Some(g) => f.front_intersection_near(origin, d, g),
            None => f.front_intersection(origin, d),
        };
        if let Some((t, g)) = t.and_then(|t| f.depth_gradient(origin, d, t).map(|g| (t, g))) {
            return (t, g, true);
        }
        let dd = dot(d, d);
        let mut g = [0.0; N_PARAMS];
        for k in 0..3 {
            g[k] = d[k] / dd;
        }
        (dot(d, sub(f.centre, origin)) / dd, g, false)
    };
    // The cost, and each ray's hit (when it meets the surface) for the next search.
    let cost = |f: &ShapedFruit, guesses: &[Option<f64>]| -> (f64, Vec<Option<f64>>) {
        let mut hits = Vec::with_capacity(dirs.len());
        let mut data = 0.0;
        for (((&d, &z), &w), &guess) in dirs.iter().zip(depths).zip(&w).zip(guesses) {
            let (t, _, hit) = model(f, d, guess);
            data += w * (z - t).powi(2);
            hits.push(hit.then_some(t));
        }
        let mut r = Vec::new();
        prior.residuals(f, &idx, &mut r);
        (data + r.iter().map(|v| v * v).sum::<f64>(), hits)
    };
    let mut f = *start;
    let (mut c, mut hits) = cost(&f, &vec![None; dirs.len()]);
    for _ in 0..30 {
        let mut a = DMatrix::<f64>::zeros(n, n);
        let mut b = nalgebra::DVector::<f64>::zeros(n);
        for (((&d, &z), &wi), &guess) in dirs.iter().zip(depths).zip(&w).zip(&hits) {
            let (t, g, _) = model(&f, d, guess);
            for i in 0..n {
                b[i] += wi * (z - t) * g[idx[i]];
                for j in 0..n {
                    a[(i, j)] += wi * g[idx[i]] * g[idx[j]];
                }
            }
        }
        // The prior's residuals and their Jacobian (central differences over the unknowns).
        let mut r0 = Vec::new();
        prior.residuals(&f, &idx, &mut r0);
        if !r0.is_empty() {
            let jac = central_jacobian(&f, &idx, r0.len(), |g| {
                let mut r = Vec::new();
                prior.residuals(g, &idx, &mut r);
                r
            });
            a += jac.transpose() * &jac;
            b -= jac.transpose() * nalgebra::DVector::from_vec(r0);
        }
        let step = a.cholesky()?.solve(&b);
        let Some((trial, ct, th)) =
            halving_step(&f, &idx, step.as_slice(), 12, c, |g| cost(g, &hits))
        else {
            break;
        };
        let gain = c - ct;
        (f, c, hits) = (trial, ct, th);
        // Converged: the cost (a χ² of about one per ray) no longer falls by 1e-6.
        if gain < 1e-6 {
            break;
        }
    }
    (f.centre.iter().all(|v| v.is_finite()) && f.radius.is_finite()).then_some(f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fruit::bound::{BoundParams, sphere_bound};
    use crate::fruit::sphere::Sphere;
    use crate::synth::kinect::{KinectParams, pixel_dir};
    use crate::synth::vecmath::{normalize, random_unit};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn sigma(t: f64) -> f64 {
        0.0015 * t * t
    }

    /// Kinect v2 pixel rays (unit depth) that meet `f` with incidence below `max_deg` on the
    /// sphere of its nominal radius (a stand-in for the sensor's grazing dropout).
    fn rays(f: &ShapedFruit, max_deg: f64) -> Vec<V3> {
        let kp = KinectParams::default();
        let intr = kp.intrinsics();
        let s = Sphere {
            center: f.centre,
            radius: f.radius,
        };
        (0..kp.height)
            .flat_map(|v| (0..kp.width).map(move |u| (u, v)))
            .map(|(u, v)| pixel_dir(intr, u as f64, v as f64))
            .filter(|&d| {
                crate::fruit::bound::front_intersection([0.0; 3], d, &s).is_some_and(|t| {
                    let q = sub(scale(d, t), s.center);
                    let cos = -dot(q, d) / (norm(d) * s.radius);
                    cos.clamp(-1.0, 1.0).acos().to_degrees() < max_deg
                })
            })
            .collect()
    }

    /// A seeded generator apple at `centre` (sensor frame = world frame: the identity pose),
    /// its axis tilted about 40° towards the camera so the cavity is in view.
    fn apple(seed: u64, centre: V3) -> (Apple, ShapedFruit) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let axis = normalize([0.2, -0.6, -0.75]);
        let sun = random_unit(&mut rng);
        let a = Apple::random(&mut rng, centre, 0.086, axis, sun);
        let pose = CameraPose {
            position: [0.0; 3],
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        };
        let f = ShapedFruit::in_sensor_frame(&a, &pose);
        (a, f)
    }

    #[test]
    fn surface_is_the_generators_in_any_frame() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let a = Apple::random(
            &mut rng,
            [0.3, -0.2, 1.7],
            0.084,
            normalize([0.1, 0.3, 1.0]),
            [1.0, 0.0, 0.0],
        );
        let pose = CameraPose::look_at([1.5, -2.0, 1.2], [0.2, 0.1, 1.6]);
        let f = ShapedFruit::in_sensor_frame(&a, &pose);
        for _ in 0..2000 {
            let p = axpy(
                a.centre,
                rng.random_range(0.01..0.06),
                random_unit(&mut rng),
            );
            let want = a.radial_offset(p);
            let got = f.surface_offset(pose.to_sensor(p));
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
            assert!(f.radius_at(0.3, 1.0) < f.bounding_radius());
        }
        // The bounding radius holds on a dense grid.
        let rb = f.bounding_radius();
        for i in 0..=180 {
            for j in 0..360 {
                let r = f.radius_at(PI * i as f64 / 180.0, (j as f64).to_radians());
                assert!(r < rb, "R {r} over the bounding radius {rb}");
            }
        }
    }

    #[test]
    fn ranges_are_the_generators() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut lo = [f64::INFINITY; 6];
        let mut hi = [f64::NEG_INFINITY; 6];
        for _ in 0..4000 {
            let a = Apple::random(&mut rng, [0.0; 3], 0.085, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]);
            let v = [
                a.flatten,
                a.cavity_depth,
                a.cavity_width,
                a.calyx_depth,
                a.rib,
                a.taper,
            ];
            for k in 0..6 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        for (k, (name, a, b)) in GENERATOR_RANGES.iter().enumerate() {
            let w = b - a;
            assert!(
                lo[k] >= *a && lo[k] < a + 0.01 * w && hi[k] <= *b && hi[k] > b - 0.01 * w,
                "{name}: drawn {}..{} vs range {a}..{b}",
                lo[k],
                hi[k]
            );
        }
    }

    #[test]
    fn sphere_reproduces_the_sphere_bound() {
        let c = [0.05, -0.03, 1.5];
        let f = ShapedFruit::sphere(c, 0.04);
        let s = Sphere {
            center: c,
            radius: 0.04,
        };
        let dirs = rays(&f, 85.0);
        for d in dirs.iter().step_by(11) {
            let t = f
                .front_intersection([0.0; 3], *d)
                .expect("meets the sphere");
            let ts = crate::fruit::bound::front_intersection([0.0; 3], *d, &s).expect("meets");
            assert!((t - ts).abs() < 1e-12, "{t} vs {ts}");
        }
        for sd in [None, Some(0.002)] {
            let want = sphere_bound(
                [0.0; 3],
                &dirs,
                &s,
                sigma,
                &BoundParams {
                    radius_prior_sd: sd,
                    ..Default::default()
                },
            )
            .expect("the disc fixes the sphere");
            let info = shape_information([0.0; 3], &dirs, &f, sigma);
            assert_eq!(info.rays, want.rays);
            let prior = ShapePrior {
                radius_sd: sd,
                ..Default::default()
            };
            let got = shape_bound(
                &info.information,
                &prior.information(),
                Unknowns::Pose,
                0.04,
            )
            .expect("the disc fixes the sphere");
            let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
            assert!(rel(got.position_rms, want.position_rms) < 1e-6);
            assert!(rel(got.radius_sd, want.radius_sd) < 1e-6);
            assert!(rel(got.position_mean_norm, want.position_mean_norm) < 1e-6);
            let wc = want.position_covariance();
            let scale = wc.norm();
            assert!((got.position_covariance - wc).norm() < 1e-6 * scale);
            // A sphere has no axis: without an axis prior the axis is not fixed.
            let free = shape_bound(
                &info.information,
                &prior.information(),
                Unknowns::PoseAxis,
                0.04,
            );
            if let Some(free) = free {
                panic!("a sphere's axis was fixed: {:?}", free.axis_rms);
            }
        }
    }

    #[test]
    fn gradient_matches_differences_of_the_intersection() {
        let (_, f) = apple(8, [0.04, -0.05, 1.4]);
        let origin = [0.0; 3];
        let dirs = rays(&f, 75.0);
        assert!(dirs.len() > 300, "{} rays", dirs.len());
        let perturbed = |k: usize, e: f64| -> ShapedFruit {
            let mut g = f;
            match k {
                0..3 => g.centre[k] += e,
                3 => g.radius += e,
                4 => g = f.rotated(e, 0.0),
                5 => g = f.rotated(0.0, e),
                _ => g.shape[k - 6] += e,
            }
            g
        };
        let mut checked = [0usize; N_PARAMS];
        for d in dirs.iter().step_by(2) {
            let Some(t) = f.front_intersection(origin, *d) else {
                continue;
            };
            let Some(g) = f.depth_gradient(origin, *d, t) else {
                continue;
            };
            for k in 0..N_PARAMS {
                let h = if k < 4 { 1e-7 } else { 1e-6 };
                let (Some(tp), Some(tm)) = (
                    perturbed(k, h).front_intersection(origin, *d),
                    perturbed(k, -h).front_intersection(origin, *d),
                ) else {
                    continue;
                };
                // A hit that jumps (a cavity rim) is not differentiable there.
                if (tp - t).abs() > 1e-3 || (tm - t).abs() > 1e-3 {
                    continue;
                }
                let fd = (tp - tm) / (2.0 * h);
                assert!(
                    (fd - g[k]).abs() <= 1e-4 * (1.0 + g[k].abs()),
                    "{}: implicit {} vs difference {fd}",
                    PARAM_NAMES[k],
                    g[k]
                );
                checked[k] += 1;
            }
        }
        assert!(
            checked.iter().all(|&c| c > 100),
            "components checked: {checked:?}"
        );
    }

    #[test]
    fn more_unknowns_never_lower_the_bound() {
        let (_, f) = apple(9, [-0.1, 0.05, 1.3]);
        // A side cap: the left 40 % of the disc, like an occluded apple.
        let mut dirs = rays(&f, 88.0);
        dirs.sort_by(|a, b| a[0].total_cmp(&b[0]));
        dirs.truncate(dirs.len() * 2 / 5);
        let info = shape_information([0.0; 3], &dirs, &f, sigma);
        assert!(info.rays > 100, "{} rays", info.rays);
        for radius_sd in [None, Some(0.002)] {
            let prior = ShapePrior {
                radius_sd,
                axis_information: Some(Matrix2::identity() / 0.4f64.powi(2)),
                shape_sd: Some(generator_shape_sd(ShapePriorKind::Gaussian)),
            };
            let j = prior.information();
            let b = |u| shape_bound(&info.information, &j, u, f.radius).expect("the prior fixes ψ");
            let (pose, axis, shape, all) = (
                b(Unknowns::Pose),
                b(Unknowns::PoseAxis),
                b(Unknowns::PoseShape),
                b(Unknowns::All),
            );
            eprintln!(
                "prior {radius_sd:?}: mean ‖e‖ {:.3} / {:.3} / {:.3} / {:.3} mm",
                pose.position_mean_norm * 1e3,
                axis.position_mean_norm * 1e3,
                shape.position_mean_norm * 1e3,
                all.position_mean_norm * 1e3
            );
            // C_more − C_less is positive semi-definite (the centre block of a Schur complement).
            for (less, more) in [
                (&pose, &axis),
                (&pose, &shape),
                (&axis, &all),
                (&shape, &all),
            ] {
                let diff = more.position_covariance - less.position_covariance;
                let min = SymmetricEigen::new(diff).eigenvalues.min();
                assert!(
                    min >= -1e-9 * less.position_covariance.norm(),
                    "more unknowns lowered the bound: eigenvalue {min:e}"
                );
                assert!(more.position_rms >= less.position_rms * (1.0 - 1e-9));
            }
            assert!(all.position_rms > 1.05 * pose.position_rms, "shape costs");
            // Priors pinning the extra parameters give back the known-shape bound.
            let pinned = ShapePrior {
                axis_information: Some(Matrix2::identity() * 1e10),
                shape_sd: Some([1e-5; 7]),
                ..prior
            };
            let p = shape_bound(
                &info.information,
                &pinned.information(),
                Unknowns::All,
                f.radius,
            )
            .expect("pinned");
            assert!((p.position_rms - pose.position_rms).abs() < 1e-3 * pose.position_rms);
        }
    }

    /// Seeded Monte Carlo: `n` noisy views of `f` along `dirs`, each fitted by
    /// [`fit_shape_map`] from the truth; returns (empirical Σ ‖ĉ − c‖² / n, tr of the bound).
    fn monte_carlo(
        f: &ShapedFruit,
        dirs: &[V3],
        prior: &MapPrior,
        bound_prior: &ShapePrior,
        unknowns: Unknowns,
        n: usize,
        seed: u64,
    ) -> (f64, f64) {
        let info = shape_information([0.0; 3], dirs, f, sigma);
        let bound = shape_bound(
            &info.information,
            &bound_prior.information(),
            unknowns,
            f.radius,
        )
        .expect("the rays fix the unknowns");
        let hit: Vec<(V3, f64)> = dirs
            .iter()
            .filter_map(|&d| f.front_intersection([0.0; 3], d).map(|t| (d, t)))
            .collect();
        let hd: Vec<V3> = hit.iter().map(|h| h.0).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut sq = 0.0;
        for _ in 0..n {
            let z: Vec<f64> = hit
                .iter()
                .map(|&(_, t)| t + sigma(t) * crate::synth::vecmath::gauss(&mut rng))
                .collect();
            let fit = fit_shape_map([0.0; 3], &hd, &z, sigma, f, prior, unknowns)
                .expect("the fit converges");
            sq += dot(sub(fit.centre, f.centre), sub(fit.centre, f.centre));
        }
        (sq / n as f64, bound.position_rms.powi(2))
    }

    #[test]
    fn ml_fit_on_the_true_shape_attains_the_bound() {
        let (_, f) = apple(8, [0.04, -0.05, 1.5]);
        let dirs = rays(&f, 80.0);
        let (emp, bound) = monte_carlo(
            &f,
            &dirs,
            &MapPrior::default(),
            &ShapePrior::default(),
            Unknowns::Pose,
            200,
            17,
        );
        let ratio = emp / bound;
        eprintln!(
            "{} rays: empirical E‖e‖² {emp:.3e} m², bound {bound:.3e} m², ratio {ratio:.3}",
            dirs.len()
        );
        assert!(
            (0.8..=1.25).contains(&ratio),
            "empirical / bound = {ratio:.3}"
        );
    }

    #[test]
    fn clipped_chords_are_found() {
        // Rays passing 0.05 mm and 10 nm inside the sphere's limb: chords of 4 mm (found by the
        // march) and 0.06 mm (shorter than its 0.2 mm step: found by the minimum search).
        let f = ShapedFruit::sphere([0.0, 0.0, 1.0], 0.04);
        for inside in [5e-5, 1e-8] {
            let m: f64 = 0.04 - inside;
            let d = [m, 0.0, (1.0 - m * m).sqrt()];
            let s = Sphere {
                center: [0.0, 0.0, 1.0],
                radius: 0.04,
            };
            let want = crate::fruit::bound::front_intersection([0.0; 3], d, &s);
            let got = f.front_intersection([0.0; 3], d);
            let (Some(w), Some(g)) = (want, got) else {
                panic!("missed: {want:?} vs {got:?}");
            };
            assert!((w - g).abs() < 1e-9, "{w} vs {g}");
        }
        let m: f64 = 0.04 + 1e-6;
        assert!(
            f.front_intersection([0.0; 3], [m, 0.0, (1.0 - m * m).sqrt()])
                .is_none()
        );
    }
}
