//! The Cramér–Rao bound of a sphere seen by a depth camera: how well *any* unbiased estimator
//! can locate a fruit's centre and radius from the depths its pixels return, given the noise.
//!
//! **Model.** The camera at `origin` looks along known pixel rays p(t) = o + t·d (d need not be
//! a unit vector; the measurement is the ray parameter t). Ray i meets the sphere (centre c,
//! radius r) first at t_i(c, r), the smaller root of ‖o + t d − c‖² = r², and returns
//! z_i = t_i(c, r) + σ_i·ε_i with ε_i ~ N(0, 1) independent. That is the benchmark's sensor
//! (`synth::kinect`): its pixel directions are d = (x, y, 1), so t is the depth z, and it adds
//! σ(z) = σ₁·z² along the ray and nothing across it. A caller whose noise is on the Euclidean
//! range ρ = t‖d‖ instead passes σ_t = σ_ρ/‖d‖.
//!
//! **Gradient.** Differentiating f(t, c, r) = ‖o + t d − c‖² − r² = 0 implicitly, with
//! p = o + t d: ∂f/∂t = 2(p − c)·d, ∂f/∂c = −2(p − c), ∂f/∂r = −2r, so
//! ∂t/∂c = (p − c)/((p − c)·d) and ∂t/∂r = r/((p − c)·d) ([`depth_gradient`]). On the front
//! surface (p − c)·d < 0: a larger sphere is met sooner, and moving the centre by δ·d delays
//! the hit by δ. At the limb (p − c)·d → 0 and the gradient grows without bound: a ray that
//! grazes the sphere carries much lateral information, but there the linearisation the bound
//! rests on holds only for noise small against the ray's miss distance, so the bound is not
//! attained there. Measured (unit test, r = 40 mm at 1.5 m, Kinect v2 pixels, 2000 seeded
//! maximum-likelihood fits): on the whole disc with every pixel ray the fits' centre variance is
//! 1.24–1.28 × tr J⁻¹[c, c] (1.02 with the rays beyond 80° incidence left out, 1.01 beyond
//! 72°); with the simulator's own grazing dropout (72°–88°) 1.14–1.15, and 1.04 on a 40 % side
//! cap. On the benchmark's own apples (`fruits --bound`, whose rays have that dropout) the
//! maximum-likelihood fit ([`fit_depths_ml`]) comes within a few per cent of the bound.
//!
//! **Information.** J = Σ_i g_i g_iᵀ / σ_i² over the rays that meet the sphere (g_i the
//! gradient of t_i with respect to θ = (c_x, c_y, c_z, r)); with a Gaussian radius prior of
//! standard deviation σ_r, J + e_r e_rᵀ/σ_r² (the Bayesian information of van Trees' bound, for
//! an information that varies little over the prior's range, as it does over a few mm of
//! radius). Any unbiased estimator's covariance is at least J⁻¹ ([`SphereBound::covariance`]);
//! an efficient one's centre error is then N(0, J⁻¹[c, c]) to first order, whose mean norm
//! [`SphereBound::position_mean_norm`] is the figure to set beside a table of mean position
//! errors (computed exactly by quadrature, [`gaussian_mean_norm`]).
//!
//! **What the bound ignores.**
//! - *The silhouette.* Which pixels return a hit on the fruit and which do not is information
//!   too (the outline fixes the lateral position and the size); the bound counts only the
//!   depths along the rays that hit, the ray set taken as given. An estimator that also fits the
//!   outline can beat it where the outline is not hidden by occluders.
//! - *The dependence of the variance on the parameters.* σ_i = σ(t_i) moves with the sphere,
//!   which adds 2(σ'(t_i)/σ_i)² g_i g_iᵀ per ray (`BoundParams::variance_information`). For
//!   σ = σ₁t² that is 8/t² against 1/σ² = 1/(σ₁²t⁴), a ratio 8σ₁²t² = 8(σ/t)²: 7.2e-5 at 2 m for
//!   the Kinect's σ₁ = 1.5 mm/m², so it changes the bound by less than 1e-4 relative (the
//!   experiment `fruits --bound` measures it on every apple).
//! - *The fruit's real shape.* An apple is not a sphere (flattened poles, cavities, ribs): a
//!   sphere fitted to it is biased by the shape, which no variance bound sees. The bound is for
//!   a perfect sphere; [`shape_bound`](super::shape_bound) gives it for the synthetic
//!   generator's own surface with its shape and axis known or unknown (more unknowns only raise
//!   it, but the true surface with everything known is *lower* than the sphere's: its relief
//!   carries information about the centre; `fruits --bound` measures both).
//! - *Bias.* A biased estimator (a prior, robust weights, a window) can go below J⁻¹ without
//!   the prior term; the bound with the prior is the fair comparison for those.
//! - *Lateral noise.* The benchmark's sensor has none; a real camera's pixel footprint adds a
//!   little lateral noise that would only raise the bound.

use super::sphere::Sphere;
use crate::vec3::{axpy, dot, sub};
use nalgebra::{Matrix3, Matrix4, SymmetricEigen, Vector4};

/// Options of [`sphere_bound`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BoundParams {
    /// Standard deviation σ_r (m) of a Gaussian prior on the radius, added as 1/σ_r² to the
    /// radius information (the Bayesian, van Trees bound); `None`: the plain Cramér–Rao bound.
    pub radius_prior_sd: Option<f64>,
    /// Also count the information in the noise level itself: σ_i = σ(t_i) moves with the sphere,
    /// adding 2(σ'/σ)² g gᵀ per ray (σ' by central differences of the given σ(t)). Default
    /// `false`, the usual bound; it is negligible for the Kinect (module documentation).
    pub variance_information: bool,
}

/// The bound of one sphere seen along a set of rays ([`sphere_bound`]). Parameter order
/// (c_x, c_y, c_z, r), metres.
#[derive(Debug, Clone, PartialEq)]
pub struct SphereBound {
    /// The Fisher information J (with the prior's term when one is given), 1/m².
    pub information: Matrix4<f64>,
    /// J⁻¹: the least covariance of an unbiased estimator of (c, r), m².
    pub covariance: Matrix4<f64>,
    /// Rays that met the sphere (the others are skipped).
    pub rays: usize,
    /// RMS centre error bound √tr J⁻¹[c, c] (m).
    pub position_rms: f64,
    /// Radius standard deviation bound √J⁻¹[r, r] (m).
    pub radius_sd: f64,
    /// Mean ‖e‖ of e ~ N(0, J⁻¹[c, c]): the mean position error of an efficient estimator (m),
    /// by quadrature ([`gaussian_mean_norm`]), not Monte Carlo.
    pub position_mean_norm: f64,
}

impl SphereBound {
    /// The 3 × 3 centre block J⁻¹[c, c] of the bound (m²).
    pub fn position_covariance(&self) -> Matrix3<f64> {
        self.covariance.fixed_view::<3, 3>(0, 0).into_owned()
    }
}

/// The ray parameter t > 0 of the first intersection of o + t·d with the sphere, or `None` when
/// the ray misses it (or meets it only behind the origin). `d` need not be a unit vector.
pub fn front_intersection(origin: [f64; 3], dir: [f64; 3], sphere: &Sphere) -> Option<f64> {
    let dd = dot(dir, dir);
    if dd.is_nan() || dd <= 0.0 {
        return None;
    }
    let oc = sub(sphere.center, origin);
    let b = dot(dir, oc);
    let disc = b * b - dd * (dot(oc, oc) - sphere.radius * sphere.radius);
    if disc.is_nan() || disc < 0.0 {
        return None;
    }
    let t = (b - disc.sqrt()) / dd;
    (t > 0.0).then_some(t)
}

/// The gradient (∂t/∂c_x, ∂t/∂c_y, ∂t/∂c_z, ∂t/∂r) of the front intersection t of o + t·d with
/// the sphere, at that t: (p − c, r)/((p − c)·d) with p = o + t d (module documentation).
/// `None` when the ray is tangent ((p − c)·d = 0, the gradient is unbounded) or not finite.
pub fn depth_gradient(
    origin: [f64; 3],
    dir: [f64; 3],
    sphere: &Sphere,
    t: f64,
) -> Option<[f64; 4]> {
    let pc = sub(axpy(origin, t, dir), sphere.center);
    let den = dot(pc, dir);
    let g = [pc[0] / den, pc[1] / den, pc[2] / den, sphere.radius / den];
    (den != 0.0 && g.iter().all(|v| v.is_finite())).then_some(g)
}

/// The Cramér–Rao bound (or with `params.radius_prior_sd`, van Trees' Bayesian bound) of the
/// sphere's centre and radius from the depths along `dirs` seen from `origin`, the depth along
/// each ray (its parameter t, see the module documentation) having noise `sigma(t)` (m).
///
/// Rays that miss the sphere, are tangent to it or have a non-positive or non-finite σ are
/// skipped. `None` when the information is singular (fewer than 4 useful rays, or rays that do
/// not fix all four parameters: smallest eigenvalue below 1e-12 of the largest) or not finite.
pub fn sphere_bound<F: Fn(f64) -> f64>(
    origin: [f64; 3],
    dirs: &[[f64; 3]],
    sphere: &Sphere,
    sigma: F,
    params: &BoundParams,
) -> Option<SphereBound> {
    let mut info = Matrix4::<f64>::zeros();
    let mut rays = 0;
    for &d in dirs {
        let Some(t) = front_intersection(origin, d, sphere) else {
            continue;
        };
        let Some(g) = depth_gradient(origin, d, sphere, t) else {
            continue;
        };
        let s = sigma(t);
        if !(s.is_finite() && s > 0.0) {
            continue;
        }
        let mut w = 1.0 / (s * s);
        if params.variance_information {
            let h = 1e-6 * t.max(1e-3);
            let ds = (sigma(t + h) - sigma(t - h)) / (2.0 * h);
            if ds.is_finite() {
                w += 2.0 * (ds / s) * (ds / s);
            }
        }
        let g = Vector4::from(g);
        info += w * g * g.transpose();
        rays += 1;
    }
    if let Some(sr) = params.radius_prior_sd
        && sr.is_finite()
        && sr > 0.0
    {
        info[(3, 3)] += 1.0 / (sr * sr);
    }
    if !info.iter().all(|v| v.is_finite()) {
        return None;
    }
    let eig = SymmetricEigen::new(info);
    let max = eig.eigenvalues.max();
    let min = eig.eigenvalues.min();
    if !(max > 0.0 && min > 1e-12 * max) {
        return None;
    }
    // J⁻¹ from the eigen-decomposition (J is symmetric positive definite here).
    let inv = eig.eigenvalues.map(|l| 1.0 / l);
    let covariance = eig.eigenvectors * Matrix4::from_diagonal(&inv) * eig.eigenvectors.transpose();
    let cc: Matrix3<f64> = covariance.fixed_view::<3, 3>(0, 0).into_owned();
    Some(SphereBound {
        information: info,
        covariance,
        rays,
        position_rms: cc.trace().max(0.0).sqrt(),
        radius_sd: covariance[(3, 3)].max(0.0).sqrt(),
        position_mean_norm: gaussian_mean_norm(&cc),
    })
}

/// E‖e‖ for e ~ N(0, Σ) in ℝ³ (Σ symmetric positive semi-definite), exactly up to quadrature
/// error (below 1e-9 relative): with λ_k the eigenvalues of Σ and √x = (2√π)⁻¹ ∫₀^∞ (1 − e^{−sx})
/// s^{−3/2} ds, E‖e‖ = (2√π)⁻¹ ∫₀^∞ (1 − Π_k (1 + 2sλ_k)^{−1/2}) s^{−3/2} ds, integrated by the
/// trapezoid rule in ln s (the integrand decays exponentially at both ends there), with the tail
/// beyond the last node in closed form. Examples: σ·2√(2/π) for Σ = σ²I, σ√(2/π) in one
/// dimension.
pub fn gaussian_mean_norm(cov: &Matrix3<f64>) -> f64 {
    let eig = SymmetricEigen::new(*cov);
    let lam: Vec<f64> = eig
        .eigenvalues
        .iter()
        .map(|&l| l.max(0.0))
        .filter(|&l| l > 0.0)
        .collect();
    let (Some(max), Some(min)) = (
        lam.iter().copied().reduce(f64::max),
        lam.iter().copied().reduce(f64::min),
    ) else {
        return 0.0;
    };
    if !max.is_finite() {
        return f64::INFINITY;
    }
    // 1 − P(s), P(s) = Π (1 + 2sλ)^{−1/2}, without cancellation for small s.
    let one_minus_p = |s: f64| -> f64 {
        let ln_p: f64 = lam.iter().map(|&l| -0.5 * (2.0 * s * l).ln_1p()).sum();
        -ln_p.exp_m1()
    };
    let (u0, u1) = ((1e-12 / max).ln(), (1e12 / min).ln());
    let h = 0.02;
    let n = ((u1 - u0) / h).ceil() as usize;
    let mut sum = 0.0;
    for k in 0..=n {
        let u = u0 + k as f64 * h;
        let s = u.exp();
        // ds = s du: (1 − P) s^{−3/2} ds = (1 − P) s^{−1/2} du.
        let f = one_minus_p(s) / s.sqrt();
        sum += if k == 0 || k == n { 0.5 * f } else { f };
    }
    let (s0, s_end) = (u0.exp(), (u0 + n as f64 * h).exp());
    // Below s0, 1 − P = s·Σλ to within 1e-12: ∫ Σλ s^{−1/2} ds = 2Σλ√s0. Beyond s_end,
    // 1 − P = 1 to within 1e-6 (at most 1e-6 of a tail that is itself 1e-6 of the whole):
    // ∫ s^{−3/2} ds = 2/√s_end.
    let sum_lam: f64 = lam.iter().sum();
    let integral = sum * h + 2.0 * sum_lam * s0.sqrt() + 2.0 / s_end.sqrt();
    integral / (2.0 * std::f64::consts::PI.sqrt())
}

/// The maximum-likelihood fit of a sphere to `depths` (ray parameters) measured along `dirs` from
/// `origin` under the module's model, the noise σ(t) known: Gauss–Newton on
/// Σ (z_i − t_i(c, r))²/σ(z_i)² (the weights from the measured depths, which differs from the
/// exact likelihood's σ(t_i(c, r)) by the negligible variance term), from `start`, with step
/// halving so the cost never rises; at most 50 steps. A ray that misses the current sphere is
/// continued by its closest approach to the centre, t = d·(c − o)/d·d (continuous in the
/// centre at the tangent). The efficient estimator the bound is set against (the unit test
/// measures it attain the bound); it has no robustness to outliers and needs a good start.
/// `None` when the normal equations are singular or the lengths differ.
pub fn fit_depths_ml<F: Fn(f64) -> f64>(
    origin: [f64; 3],
    dirs: &[[f64; 3]],
    depths: &[f64],
    sigma: F,
    start: &Sphere,
) -> Option<Sphere> {
    if dirs.len() != depths.len() {
        return None;
    }
    let w: Vec<f64> = depths
        .iter()
        .map(|&z| 1.0 / (sigma(z) * sigma(z)))
        .collect();
    let model = |s: &Sphere, d: [f64; 3]| -> (f64, [f64; 4]) {
        match front_intersection(origin, d, s)
            .and_then(|t| depth_gradient(origin, d, s, t).map(|g| (t, g)))
        {
            Some(tg) => tg,
            None => {
                let dd = dot(d, d);
                (
                    dot(d, sub(s.center, origin)) / dd,
                    [d[0] / dd, d[1] / dd, d[2] / dd, 0.0],
                )
            }
        }
    };
    let cost = |s: &Sphere| -> f64 {
        dirs.iter()
            .zip(depths)
            .zip(&w)
            .map(|((&d, &z), &w)| {
                let e = z - model(s, d).0;
                w * e * e
            })
            .sum()
    };
    let mut s = *start;
    let mut c = cost(&s);
    for _ in 0..50 {
        let mut a = Matrix4::<f64>::zeros();
        let mut b = Vector4::<f64>::zeros();
        for ((&d, &zi), &wi) in dirs.iter().zip(depths).zip(&w) {
            let (t, g) = model(&s, d);
            let g = Vector4::from(g);
            a += wi * g * g.transpose();
            b += wi * (zi - t) * g;
        }
        let step = a.cholesky()?.solve(&b);
        let mut f = 1.0;
        let mut improved = false;
        for _ in 0..20 {
            let trial = Sphere {
                center: [
                    s.center[0] + f * step[0],
                    s.center[1] + f * step[1],
                    s.center[2] + f * step[2],
                ],
                radius: s.radius + f * step[3],
            };
            let ct = cost(&trial);
            if trial.radius > 0.0 && ct <= c {
                s = trial;
                c = ct;
                improved = true;
                break;
            }
            f *= 0.5;
        }
        if !improved || f * step.norm() < 1e-10 {
            break;
        }
    }
    s.is_finite().then_some(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::kinect::{KinectParams, pixel_dir};
    use crate::synth::vecmath::gauss;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const SIGMA_1M: f64 = 0.0015;

    fn sigma(t: f64) -> f64 {
        SIGMA_1M * t * t
    }

    /// The Kinect v2 pixel rays (unit-depth directions) that meet `s` and that the simulator's
    /// grazing dropout keeps (probability 1 − smoothstep(72°, 88°, incidence), seeded), sorted
    /// by x; `share` of them, from the left (a cap cut off by a vertical edge, like an occluded
    /// fruit).
    fn cap_rays(s: &Sphere, share: f64) -> Vec<[f64; 3]> {
        let kp = KinectParams::default();
        let intr = kp.intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut dirs: Vec<[f64; 3]> = (0..kp.height)
            .flat_map(|v| (0..kp.width).map(move |u| (u, v)))
            .map(|(u, v)| pixel_dir(intr, u as f64, v as f64))
            .filter(|&d| {
                front_intersection([0.0; 3], d, s).is_some_and(|t| {
                    let q = sub([d[0] * t, d[1] * t, d[2] * t], s.center);
                    let cos = -dot(q, d) / (dot(d, d).sqrt() * s.radius);
                    let inc = cos.clamp(-1.0, 1.0).acos().to_degrees();
                    let drop = crate::synth::vecmath::smoothstep(
                        kp.grazing_start_deg,
                        kp.grazing_end_deg,
                        inc,
                    );
                    rng.random::<f64>() >= drop
                })
            })
            .collect();
        dirs.sort_by(|a, b| a[0].total_cmp(&b[0]));
        let keep = ((share * dirs.len() as f64).round() as usize).min(dirs.len());
        dirs.truncate(keep);
        dirs
    }

    #[test]
    fn gradient_matches_central_differences() {
        let s = Sphere {
            center: [0.12, -0.07, 1.45],
            radius: 0.041,
        };
        let origin = [0.01, 0.02, -0.03];
        let mut checked = 0;
        for d in cap_rays(&s, 1.0).iter().step_by(7) {
            let d = [d[0] * 1.3, d[1] * 1.3, d[2] * 1.3]; // not unit depth: t ≠ z
            let Some(t) = front_intersection(origin, d, &s) else {
                continue;
            };
            let g = depth_gradient(origin, d, &s, t).expect("front hit has a gradient");
            let h = 1e-7;
            for k in 0..4 {
                let shifted = |e: f64| {
                    let mut q = s;
                    if k < 3 {
                        q.center[k] += e;
                    } else {
                        q.radius += e;
                    }
                    front_intersection(origin, d, &q)
                };
                let (Some(tp), Some(tm)) = (shifted(h), shifted(-h)) else {
                    continue;
                };
                let fd = (tp - tm) / (2.0 * h);
                assert!(
                    (fd - g[k]).abs() <= 1e-5 * (1.0 + g[k].abs()),
                    "component {k}: analytic {} vs finite difference {fd}",
                    g[k]
                );
                checked += 1;
            }
        }
        assert!(checked > 100, "only {checked} components checked");
    }

    #[test]
    fn mean_norm_of_known_gaussians() {
        let s = 0.003;
        let iso = gaussian_mean_norm(&(Matrix3::identity() * s * s));
        let want = s * 2.0 * (2.0 / std::f64::consts::PI).sqrt();
        assert!((iso - want).abs() < 1e-9 * want, "{iso} vs {want}");
        let one = gaussian_mean_norm(&Matrix3::from_diagonal(&nalgebra::Vector3::new(
            s * s,
            0.0,
            0.0,
        )));
        let want = s * (2.0 / std::f64::consts::PI).sqrt();
        assert!((one - want).abs() < 1e-9 * want, "{one} vs {want}");
        let two = gaussian_mean_norm(&Matrix3::from_diagonal(&nalgebra::Vector3::new(
            s * s,
            s * s,
            0.0,
        )));
        let want = s * (std::f64::consts::PI / 2.0).sqrt();
        assert!((two - want).abs() < 1e-9 * want, "{two} vs {want}");
        // A strongly anisotropic, rotated one against a seeded Monte Carlo (200 000 draws).
        let r = nalgebra::Rotation3::from_euler_angles(0.3, -0.7, 1.1).into_inner();
        let d = Matrix3::from_diagonal(&nalgebra::Vector3::new(1e-4, 4e-6, 1e-6));
        let cov = r * d * r.transpose();
        let chol = cov.cholesky().expect("positive definite").l();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = 200_000;
        let mc: f64 = (0..n)
            .map(|_| {
                let z = nalgebra::Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng));
                (chol * z).norm()
            })
            .sum::<f64>()
            / n as f64;
        let q = gaussian_mean_norm(&cov);
        assert!(
            (q - mc).abs() < 0.01 * q,
            "quadrature {q} vs Monte Carlo {mc}"
        );
    }

    /// Seeded Monte Carlo: `n` noisy views of `s` along `dirs`, each fitted by [`fit_depths_ml`] from
    /// the truth; returns (empirical tr Cov(ĉ), tr J⁻¹[c, c]).
    fn monte_carlo(s: &Sphere, dirs: &[[f64; 3]], n: usize, seed: u64) -> (f64, f64) {
        let bound = sphere_bound([0.0; 3], dirs, s, sigma, &BoundParams::default())
            .expect("the cap fixes the sphere");
        let t: Vec<f64> = dirs
            .iter()
            .map(|&d| front_intersection([0.0; 3], d, s).expect("rays meet the sphere"))
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut fits = Vec::with_capacity(n);
        for _ in 0..n {
            let z: Vec<f64> = t.iter().map(|&t| t + sigma(t) * gauss(&mut rng)).collect();
            if let Some(f) = fit_depths_ml([0.0; 3], dirs, &z, sigma, s) {
                fits.push(f.center);
            }
        }
        assert_eq!(fits.len(), n, "every fit converges");
        let m = fits.len() as f64;
        let mean: [f64; 3] = [0, 1, 2].map(|k| fits.iter().map(|c| c[k]).sum::<f64>() / m);
        let tr: f64 = fits
            .iter()
            .map(|c| (0..3).map(|k| (c[k] - mean[k]).powi(2)).sum::<f64>())
            .sum::<f64>()
            / (m - 1.0);
        (tr, bound.position_covariance().trace())
    }

    #[test]
    fn monte_carlo_ml_fit_attains_the_bound() {
        let s = Sphere {
            center: [0.05, -0.03, 1.5],
            radius: 0.040,
        };
        for (share, seed) in [(1.0, 11), (0.4, 12)] {
            let dirs = cap_rays(&s, share);
            let (emp, bound) = monte_carlo(&s, &dirs, 1000, seed);
            let ratio = emp / bound;
            eprintln!(
                "share {share}: {} rays, empirical tr {:.3e} m², bound {:.3e} m², ratio {ratio:.3}",
                dirs.len(),
                emp,
                bound
            );
            assert!(
                (0.85..=1.15).contains(&ratio),
                "share {share}: empirical / bound = {ratio:.3}"
            );
        }
    }

    #[test]
    fn prior_shrinks_the_bound_and_vanishes_when_wide() {
        let s = Sphere {
            center: [-0.08, 0.04, 1.8],
            radius: 0.043,
        };
        let dirs = cap_rays(&s, 0.4);
        let plain = sphere_bound([0.0; 3], &dirs, &s, sigma, &BoundParams::default())
            .expect("the cap fixes the sphere");
        let with = |sd: f64| {
            sphere_bound(
                [0.0; 3],
                &dirs,
                &s,
                sigma,
                &BoundParams {
                    radius_prior_sd: Some(sd),
                    ..Default::default()
                },
            )
            .expect("the cap fixes the sphere")
        };
        // The side cap keeps one limb, so the radius is known to 1.4 mm without a prior; a
        // 2 mm prior still shrinks both (to 1.74 / 1.16 mm from 2.02 / 1.42 mm RMS, position /
        // radius), a 0.1 mm one pins the radius.
        let tight = with(0.002);
        assert!(tight.position_rms < 0.95 * plain.position_rms);
        assert!(tight.radius_sd < 0.9 * plain.radius_sd);
        assert!(with(1e-4).radius_sd < 1e-4);
        assert!(tight.position_mean_norm < plain.position_mean_norm);
        let mut last = tight.position_rms;
        for sd in [0.005, 0.02, 0.1, 1.0] {
            let b = with(sd);
            assert!(b.position_rms >= last && b.position_rms <= plain.position_rms);
            last = b.position_rms;
        }
        let wide = with(1e3);
        assert!((wide.position_rms - plain.position_rms).abs() < 1e-6 * plain.position_rms);
        assert!((wide.radius_sd - plain.radius_sd).abs() < 1e-6 * plain.radius_sd);
    }

    #[test]
    fn variance_information_is_negligible_and_misses_are_skipped() {
        let s = Sphere {
            center: [0.0, 0.0, 2.0],
            radius: 0.04,
        };
        let mut dirs = cap_rays(&s, 1.0);
        let n = dirs.len();
        let plain = sphere_bound([0.0; 3], &dirs, &s, sigma, &BoundParams::default())
            .expect("the disc fixes the sphere");
        assert_eq!(plain.rays, n);
        let full = sphere_bound(
            [0.0; 3],
            &dirs,
            &s,
            sigma,
            &BoundParams {
                variance_information: true,
                ..Default::default()
            },
        )
        .expect("the disc fixes the sphere");
        let rel = 1.0 - full.position_rms / plain.position_rms;
        // 8(σ/t)² = 8·(1.5 mm · 2)² ≈ 7.2e-5 in the information: half that in the RMS.
        assert!(rel > 0.0 && rel < 1e-4, "relative change {rel:e}");
        dirs.push([1.0, 0.0, 1.0]);
        dirs.push([0.0, 0.0, -1.0]);
        let more = sphere_bound([0.0; 3], &dirs, &s, sigma, &BoundParams::default())
            .expect("the disc fixes the sphere");
        assert_eq!(more.rays, n);
        assert_eq!(more.covariance, plain.covariance);
        assert!(
            sphere_bound([0.0; 3], &dirs[..3], &s, sigma, &BoundParams::default()).is_none(),
            "three rays cannot fix four parameters"
        );
    }
}
