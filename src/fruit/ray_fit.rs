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
//! The fit here is the maximum-likelihood estimator under that noise: each point's residual is
//! the Mahalanobis distance (σ_d along its pixel ray, σ_l across) from the point to the nearest
//! point of the surface ([`RayResidual::Exact`], the default). On the cap that is the range error
//! along the ray, linear in the noise, so the noise averages out; the first-order ("Sampson")
//! residual ([`RayResidual::FirstOrder`]: e_i = ‖p_i − c‖ − r over its standard deviation
//! s_i = √(σ_d²(n·u)² + σ_l²(1 − (n·u)²)), n the sphere normal at p_i, u the unit ray) adds a
//! one-signed δ²·sin²θ/(2r) for a range error δ at incidence θ, and stays biased (measured in
//! `tests/fit_bias.rs` on exact spheres under Kinect v2 noise at 1.8 m: centre −2.46 mm along
//! the ray, radius −1.46 mm first-order; −0.45 / −0.20 mm exact). The scale σ₁ is not taken
//! from a data sheet but estimated from the residuals (1.4826·MAD of the normalised residuals);
//! only the *form* of the noise model (exponent γ, lateral-to-depth ratio) is a sensor
//! parameter. Both fits (sphere and spheroid) are Levenberg–Marquardt on the robust cost (Huber
//! loss of the normalised residuals, constant beyond the rejection bounds, plus the priors) at
//! a fixed noise scale σ̂: the Gauss–Newton model uses the Huber (IRLS) weights at the current
//! shape, the exact residual's gradient is the one at the fixed nearest point (envelope
//! theorem), a trial step is accepted only when the cost drops (λ / 3, else λ × 10 and retry),
//! and σ̂ is re-estimated after each accepted step but adopted only while it still moves by
//! more than [`SIGMA_TOL`]. Points beyond `reject`·σ̂ normalised residual get weight 0 (leaves
//! and flying pixels in the same cluster). On the orchard view of `cargo bench --bench sphere
//! -- orchard` (54 fruits, first pass and scan-prior pass) the sphere fit takes 3.5 and the
//! spheroid 7.4 evaluations of all residuals per fit (the start and every trial step; a fit
//! on thinned points, [`RayNoiseParams::max_points`], also classifies all its points once at
//! the end), 20 of the 108 spheroid fits stopping at the cap of 12 trial steps. The former
//! iteration (a Gauss–Newton step per round with σ̂ and the weights re-estimated every round,
//! no step acceptance, and one more evaluation after the last round), counted on the same
//! run: 7.4 and 11.8 evaluations per fit, 4 sphere and 67 spheroid fits at the 12-round cap.
//! The capped ones are partial views whose optimum lies along a long shallow valley (larger
//! and flatter, the centre further back), which they are still descending.
//!
//! **The apples the model path lost with these fits (issue 7 item 5; a diagnosis, no change made
//! for it).** `cargo run --release --example fruits -- --scenes 24 --seed 0 --min-points 30
//! --breakdown-scenes 0 --model models/default.json --diagnose` found 1155 of 1218 apples with the
//! former iteration (commit c573b30) and 1149 with these fits: 14 lost, 8 gained. None is an apple
//! the search had fitted within r/2 that a refit then moved off. Where they went:
//! - 11 of the 14 are lost in the recall pass of `pipeline::fruit_points`. For 6, the candidate on
//!   the apple (0.03–0.34 r from it) is still there but its refitted sphere now falls on the wrong
//!   side of a hard threshold: shell colour 0.62 → 0.55, 0.82 → 0.79 (needed 0.8), 0.63 → 0.55 (the
//!   radius 49.7 → 52.5 mm on a candidate with 10 branch points), and the shape rule's κ_min·r 0.70
//!   → 0.28 and 0.82 → 0.01 (inliers 64 → 62 and 34 → 37), which `pipeline::fruit_shape` itself
//!   gives a standard error of 0.40 and 0.44; one more is now proposed by the small-apple step,
//!   whose shell-colour minimum is 0.8 (0.69; 0.70 in the main step before). For the other 5, no
//!   candidate is proposed any more, because the first pass's spheres leave other points
//!   unexplained.
//! - 1 is a first-pass fruit that the shape rules now drop (κ_min·r 0.41 → 0.02, 66 → 69 inliers,
//!   shell colour 0.51).
//! - 2 are first-pass spheres on clusters shared with a neighbour and leaves. Traced on these fits:
//!   one keeps no ray-weighted sphere in either pass and its spheroid leaves the radius bound (a =
//!   119 / 67 mm without / with the scan prior), so the fruit keeps the RANSAC sphere, 0.72 r off
//!   (0.63 r after the size step). The other's scan-prior sphere fit moves 33 mm sideways onto the
//!   neighbour's and the leaf points (0.51 → 0.73 r; 0.53 r after the size step). Traced on the
//!   former iteration too: its fits made the same moves there (a ray-weighted sphere of r = 161
//!   / 65 mm, not kept; the same 33 mm sideways move), and it kept the two apples only through
//!   the size step's refits (`pipeline::fruit_size`), which ended 0.46 r and 0.31 r from them,
//!   against 0.63 r and 0.53 r now.
//!
//! Of the 8 gained, 4 are first-pass spheres on such shared clusters and 4 are recall candidates.
//! The distributions do not move (before / after, all depths): fitted spheres matched to an apple
//! 1279 / 1277, their median κ_min·r 1.18 / 1.19 (below 0.3: 126 / 122); recall candidates on an
//! apple 237 / 238, accepted 219 / 215. 14 lost against 8 gained is itself weak evidence of a real
//! loss (a sign test gives p = 0.29), and on other seeds (`--scenes 8`, the same arguments) the
//! change found more or as many: seed 1000 392 → 397 of 412, seed 3000 438 → 438 of 471. With the
//! fits run to full convergence (`COST_TOL` 1e-7, 200 steps; the 9 scenes with losses), 8 of the
//! same 10 apples stay lost, so the early stop is not the cause either. On the ground-truth apple
//! points (the fitting-floor table of the same two runs) the change found 1200 → 1205. What loses
//! apples is hard thresholds in the recall pass and the shape rules. They act on statistics (shell
//! colour, curvature) whose noise is as large as the changes the refits make, so which apples cross
//! them moves with any change to the fits. A guard tried for the sideways move, which dropped the
//! ray-weighted sphere when its centre moved more than 0.25 r (the spheroid's bound) from the
//! search's sphere, made things worse on the same 24 scenes: 1141 found, front-lit position 4.57 mm
//! against 4.25 mm (fitting floor 1209 found, front-lit 4.04 mm against 3.95 mm). It was not kept.

use super::sphere::Sphere;
use nalgebra::{Matrix4, Vector4};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Both ray-weighted fits stop once an accepted step is shorter than this (metres; the
/// spheroid's step is measured as the largest displacement of its surface, so a turn θ of its
/// axis counts (a² − b²)/b·θ, nothing on a round fruit whose axis is undefined), or when the
/// decrease the next step predicts is below [`COST_TOL`]. It was chosen for the former
/// iteration (no step acceptance, σ̂ re-estimated every round): on the ground-truth apple points
/// of orchard scenes 0–3 (`--breakdown-scenes 4`), 1e-6 against 1e-7 changed the mean
/// position and radius errors by at most 0.07 mm either way. With step acceptance most fits
/// now end on [`COST_TOL`] first.
pub(super) const STEP_TOL: f64 = 1e-6;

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
    /// Points *inside* the surface by more than this many σ̂ get weight 0 (and are not
    /// inliers): a one-sided bound for fruit whose stalk cavity and calyx dip below the
    /// convex shape. Default 3.5 (= `reject`, symmetric).
    pub reject_inside: f64,
    /// Trial steps at most (each one evaluation of every residual), of the sphere fit and of
    /// the spheroid fit alike. Default 12: on the orchard bench view the sphere fits never
    /// reach it and 20 of 108 spheroid fits do (see the module documentation).
    pub rounds: usize,
    /// Optional Gaussian radius prior (mean r₀, standard deviation σ_r), metres.
    pub radius_prior: Option<(f64, f64)>,
    /// The sphere fit's residual. Default [`RayResidual::Exact`].
    pub residual: RayResidual,
    /// When set, a fit over more points than this fits every k-th of them (k the smallest
    /// stride that leaves at most this many, in the order given) and only classifies all of
    /// them as inliers or not at the end: a cheaper, coarser fit, e.g. a pilot pass whose fits
    /// are refined again on all the points (`pipeline::fruits`' first pass when the scan-prior
    /// pass follows it). Default `None`.
    pub max_points: Option<usize>,
}

impl Default for RayNoiseParams {
    fn default() -> Self {
        RayNoiseParams {
            depth_exponent: 2.0,
            lateral_ratio: 0.27,
            huber: 2.0,
            reject: 3.5,
            reject_inside: 3.5,
            rounds: 12,
            radius_prior: None,
            residual: RayResidual::Exact,
            max_points: None,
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
    /// Indices (into the points) with normalised residual within the rejection bounds
    /// (`reject`·σ̂ outside, `reject_inside`·σ̂ inside), ascending.
    pub inliers: Vec<usize>,
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable_by(mid, f64::total_cmp).1)
}

/// How [`fit_ray_weighted`] measures a point's misfit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RayResidual {
    /// First-order (Sampson): the radial residual ‖p − c‖ − r divided by the noise projected
    /// on the radial normal. Cheap, but a range error δ on a point seen at incidence θ adds
    /// δ²·sin²θ/(2r) to it, a one-signed term that near the limb is as large as the noise
    /// itself at 2 m, so the noise no longer averages out.
    FirstOrder,
    /// Exact: the Mahalanobis distance, under the anisotropic noise (σ_d along the pixel ray,
    /// σ_l across it), from the point to the nearest point of the sphere. On the cap it is the
    /// range error along the ray (linear in the noise, so unbiased); near the limb it bends
    /// over to the lateral miss distance, so rays that graze or miss the current sphere keep
    /// a continuous residual. Found per point as the distance to an ellipse in the plane of
    /// the ray and the centre.
    Exact,
}

/// Distance from (y0, y1) ≥ 0 to the ellipse x0²/e0² + x1²/e1² = 1 with e0 ≥ e1 > 0, and the
/// nearest point (Eberly, "Distance from a point to an ellipse"), the root found by Newton's
/// method from the left (the secular function is convex and decreasing there, so the iterates
/// rise monotonically to the root).
fn point_ellipse(e0: f64, e1: f64, y0: f64, y1: f64, warm: &mut f64) -> (f64, f64, f64) {
    if y1 > 0.0 {
        if y0 > 0.0 {
            let (z0, z1) = (y0 / e0, y1 / e1);
            let g = z0 * z0 + z1 * z1 - 1.0;
            if g == 0.0 {
                *warm = f64::NAN;
                return (0.0, y0, y1);
            }
            let r0 = (e0 / e1) * (e0 / e1);
            let n0 = r0 * z0;
            let hi = if g < 0.0 {
                0.0
            } else {
                (n0 * n0 + z1 * z1).sqrt() - 1.0
            };
            let lo = z1 - 1.0;
            let secular = |s: f64| {
                let (a, b) = (n0 / (s + r0), z1 / (s + 1.0));
                (
                    a * a + b * b - 1.0,
                    -2.0 * (a * a / (s + r0) + b * b / (s + 1.0)),
                )
            };
            // Start from the root of the previous call for this point when there is one (the
            // fits move little between rounds): a start right of the root (F < 0) takes one
            // Newton step, which lands left of it (F is convex and decreasing), and the
            // iteration then rises monotonically as from `lo`.
            let mut s = lo;
            if warm.is_finite() {
                let w = warm.clamp(lo, hi);
                let (f, df) = secular(w);
                s = if f >= 0.0 { w } else { (w - f / df).max(lo) };
            }
            for _ in 0..80 {
                let (f, df) = secular(s);
                if f <= 0.0 {
                    break;
                }
                let next = (s - f / df).min(hi);
                // Also stops on NaN.
                if next.partial_cmp(&s) != Some(std::cmp::Ordering::Greater) {
                    break;
                }
                // Newton converges quadratically here, so after a step of relative size ε the
                // root is known to about ε²: 1e-8 leaves ~1e-16.
                let done = next - s <= 1e-8 * (1.0 + s.abs());
                s = next;
                if done {
                    break;
                }
            }
            *warm = s;
            let x0 = r0 * y0 / (s + r0);
            let x1 = y1 / (s + 1.0);
            (
                ((x0 - y0) * (x0 - y0) + (x1 - y1) * (x1 - y1)).sqrt(),
                x0,
                x1,
            )
        } else {
            *warm = f64::NAN;
            (((y1 - e1).abs()), 0.0, e1)
        }
    } else {
        *warm = f64::NAN;
        let (num, den) = (e0 * y0, e0 * e0 - e1 * e1);
        if num < den {
            let t = num / den;
            let (x0, x1) = (e0 * t, e1 * (1.0 - t * t).max(0.0).sqrt());
            (((x0 - y0) * (x0 - y0) + x1 * x1).sqrt(), x0, x1)
        } else {
            ((y0 - e0).abs(), e0, 0.0)
        }
    }
}

/// The signed Mahalanobis distance (negative inside) from the point `q` to the sphere (`c`,
/// `r`) under noise `sd` along the unit direction `u` and `sl` across it, with the nearest
/// surface point's unit normal and that point relative to `c`. All three lie in the plane of
/// the line (q, u) and the centre, where the sphere is an ellipse once the noise is whitened.
#[inline]
pub(super) fn sphere_distance(
    q: &[f64; 3],
    u: &[f64; 3],
    sd: f64,
    sl: f64,
    c: &[f64; 3],
    r: f64,
    warm: &mut f64,
) -> (f64, [f64; 3], [f64; 3]) {
    // Axis X from the centre towards the line (−ê), axis Y along u. The point sits at
    // (d, q·u − c·u) from the centre.
    let w = [c[0] - q[0], c[1] - q[1], c[2] - q[2]];
    let wa = w[0] * u[0] + w[1] * u[1] + w[2] * u[2];
    let cp = [w[0] - wa * u[0], w[1] - wa * u[1], w[2] - wa * u[2]];
    let d = (cp[0] * cp[0] + cp[1] * cp[1] + cp[2] * cp[2]).sqrt();
    let e = if d > 1e-12 * r.max(1e-12) {
        [cp[0] / d, cp[1] / d, cp[2] / d]
    } else {
        perp_basis(*u).0
    };
    let yy = -wa;
    // Normalised coordinates: the sphere is the ellipse with semi-axes r/σ_l, r/σ_d.
    let (ax, ay) = (r / sl, r / sd);
    let (px, py) = (d / sl, yy.abs() / sd);
    let (dist, fx, fy) = if ax >= ay {
        point_ellipse(ax, ay, px, py, warm)
    } else {
        let (dd, f1, f0) = point_ellipse(ay, ax, py, px, warm);
        (dd, f0, f1)
    };
    let inside = (px / ax).powi(2) + (py / ay).powi(2) < 1.0;
    // Foot point back in metres, relative to the centre, and its normal.
    let (xs, ys) = (fx * sl, fy.copysign(yy) * sd);
    let foot = [
        -xs * e[0] + ys * u[0],
        -xs * e[1] + ys * u[1],
        -xs * e[2] + ys * u[2],
    ];
    let mn = (foot[0] * foot[0] + foot[1] * foot[1] + foot[2] * foot[2])
        .sqrt()
        .max(1e-300);
    let m = [foot[0] / mn, foot[1] / mn, foot[2] / mn];
    (if inside { -dist } else { dist }, m, foot)
}

/// The noise σ_d along the ray and σ_l across it of a point at range `rho` (units of σ₁).
#[inline]
pub(super) fn noise_at(rho: f64, p: &RayNoiseParams) -> (f64, f64) {
    let sd = rho.powf(p.depth_exponent).max(1e-12);
    (sd, (p.lateral_ratio * rho).max(1e-6 * sd))
}

/// Per point: the normalised residual (units of σ₁) and its Jacobian with respect to
/// `x` = (c, r), for the point `q` (relative to the viewpoint) on the unit ray `u` with the
/// noise (σ_d, σ_l) of its range ([`noise_at`]).
#[inline]
fn residual(
    q: &[f64; 3],
    u: &[f64; 3],
    (sd, sl): (f64, f64),
    x: &Vector4<f64>,
    p: &RayNoiseParams,
    warm: &mut f64,
) -> (f64, Vector4<f64>) {
    // Noise of a residual measured along the unit normal n: √(σ_d²(n·u)² + σ_l²(1 − (n·u)²)).
    let shape = |n: &[f64; 3]| {
        let cos = n[0] * u[0] + n[1] * u[1] + n[2] * u[2];
        (sd * sd * cos * cos + sl * sl * (1.0 - cos * cos))
            .sqrt()
            .max(1e-12)
    };
    let jac = |n: &[f64; 3], s: f64| Vector4::new(-n[0] / s, -n[1] / s, -n[2] / s, -1.0 / s);
    let c = [x[0], x[1], x[2]];
    let r = x[3];
    match p.residual {
        RayResidual::FirstOrder => {
            let d = [q[0] - c[0], q[1] - c[1], q[2] - c[2]];
            let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-12);
            let n = [d[0] / dist, d[1] / dist, d[2] / dist];
            let s = shape(&n);
            ((dist - r) / s, jac(&n, s))
        }
        RayResidual::Exact => {
            let (z, m, _) = sphere_distance(q, u, sd, sl, &c, r, warm);
            // Envelope theorem: the distance's gradient is the one at the fixed foot point,
            // −[m, 1]/√(mᵀΣm).
            (z, jac(&m, shape(&m)))
        }
    }
}

/// Adds w·j·jᵀ (upper triangle only; [`symmetrize`] fills the rest) to `jtj` and w·j·z to
/// `jte`: the per-point normal-equation update of both ray-weighted fits, without the
/// temporaries of a full outer product.
#[inline]
pub(super) fn add_weighted_outer<const N: usize>(
    jtj: &mut nalgebra::SMatrix<f64, N, N>,
    jte: &mut nalgebra::SVector<f64, N>,
    w: f64,
    j: &nalgebra::SVector<f64, N>,
    z: f64,
) {
    for r in 0..N {
        let wr = w * j[r];
        for col in r..N {
            jtj[(r, col)] += wr * j[col];
        }
        jte[r] += wr * z;
    }
}

/// Copies the upper triangle of `m` into its lower one.
#[inline]
pub(super) fn symmetrize<const N: usize>(m: &mut nalgebra::SMatrix<f64, N, N>) {
    for r in 0..N {
        for col in r + 1..N {
            m[(col, r)] = m[(r, col)];
        }
    }
}

/// Huber weight of a signed residual `z` noise-sigmas long (negative inside), zero beyond the
/// rejection bounds: the robust loss both ray-weighted fits share.
pub(super) fn robust_weight(z: f64, params: &RayNoiseParams) -> f64 {
    let t = z.abs();
    if !kept(z, params) {
        0.0
    } else if t > params.huber {
        params.huber / t
    } else {
        1.0
    }
}

/// Whether a signed normalised residual `z` (units of σ̂) lies within the rejection bounds.
pub(super) fn kept(z: f64, params: &RayNoiseParams) -> bool {
    z < params.reject && z > -params.reject_inside
}

/// A unit viewing direction and the range along it.
pub(super) type Ray = ([f64; 3], f64);

/// `points[idx]` relative to `viewpoint`, with each one's unit viewing ray and range: the frame
/// both ray-weighted fits work in. `None` when a point sits at the viewpoint or is not finite.
pub(super) fn viewed_points(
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

/// Levenberg–Marquardt damping of both ray-weighted fits: the start, the factor it is divided
/// by after an accepted step and multiplied by after a rejected one, and its bounds (a step
/// still rejected at the upper bound means no descent is left: the fit has converged).
pub(super) const LAMBDA0: f64 = 1e-2;
pub(super) const LAMBDA_DOWN: f64 = 3.0;
pub(super) const LAMBDA_UP: f64 = 10.0;
pub(super) const LAMBDA_MIN: f64 = 1e-9;
pub(super) const LAMBDA_MAX: f64 = 1e8;

/// Both ray-weighted fits re-estimate the noise scale σ̂ (1.4826·MAD of the normalised
/// residuals) after every accepted step, but adopt it (which changes the cost being minimised)
/// only when it moved by more than this fraction; once it holds still, the cost is fixed and
/// the Levenberg–Marquardt iteration converges on it. The MAD of a few hundred residuals has a
/// standard error of about 5 % itself; at 1 % it moved by more at nearly every step on the
/// orchard apples and the cost never held still.
const SIGMA_TOL: f64 = 0.05;

/// Both ray-weighted fits stop when the decrease of the robust cost that the next step
/// predicts (its quadratic model) is below this, in units of the cost (half a χ²): a step
/// that gains 0.01 moves the estimate by about 0.14 of its standard error. At 1e-6 the
/// orchard fits spent most of their last evaluations on trial steps predicted to gain 0.001–0.04
/// that the cost then rejected (the approximate spheroid distance and the rejection kink
/// make the model inexact at that scale).
pub(super) const COST_TOL: f64 = 1e-2;

/// The robust loss ρ of a signed normalised residual `t` (units of σ̂): Huber (½t² within
/// `huber`, linear beyond), constant beyond the rejection bounds (at its value there), so the
/// cost is continuous and rejected points do not pull. Its IRLS weight ρ'(t)/t is
/// [`robust_weight`].
pub(super) fn robust_rho(t: f64, params: &RayNoiseParams) -> f64 {
    let h = params.huber;
    let rho = |t: f64| {
        if t <= h {
            0.5 * t * t
        } else {
            h * t - 0.5 * h * h
        }
    };
    if kept(t, params) {
        rho(t.abs())
    } else {
        rho(if t > 0.0 {
            params.reject
        } else {
            params.reject_inside
        })
    }
}

/// `idx` thinned to at most `max` by a fixed stride (all of it without `max`).
pub(super) fn thinned(idx: &[usize], max: Option<usize>) -> std::borrow::Cow<'_, [usize]> {
    match max {
        Some(n) if n > 0 && idx.len() > n => {
            let k = idx.len().div_ceil(n);
            std::borrow::Cow::Owned(idx.iter().step_by(k).copied().collect())
        }
        _ => std::borrow::Cow::Borrowed(idx),
    }
}

/// 1.4826·median |z| of the residuals `z` (the MAD scale about zero), using `scratch`.
pub(super) fn mad_scale(z: impl Iterator<Item = f64>, scratch: &mut Vec<f64>) -> Option<f64> {
    scratch.clear();
    scratch.extend(z.map(f64::abs));
    median(scratch).map(|m| 1.4826 * m)
}

/// The MAD scale of `z` ([`mad_scale`]) when it is a usable one (positive and finite).
pub(super) fn valid_scale(z: impl Iterator<Item = f64>, scratch: &mut Vec<f64>) -> Option<f64> {
    mad_scale(z, scratch).filter(|v| *v > 0.0 && v.is_finite())
}

/// The new noise scale of both Levenberg–Marquardt loops after an accepted step: the MAD scale
/// of the residuals `z` when it moved from `s` by more than [`SIGMA_TOL`], else `None` (the
/// cost stays comparable between steps).
pub(super) fn rescaled(
    z: impl Iterator<Item = f64>,
    s: f64,
    scratch: &mut Vec<f64>,
) -> Option<f64> {
    valid_scale(z, scratch).filter(|ns| (ns / s - 1.0).abs() > SIGMA_TOL)
}

/// Σ ρ(z/σ) over the normalised residuals `z` (ρ the robust loss [`robust_rho`]).
pub(super) fn robust_sum(z: impl Iterator<Item = f64>, sigma: f64, params: &RayNoiseParams) -> f64 {
    z.map(|z| robust_rho(z / sigma, params)).sum()
}

/// `jtj` with Levenberg–Marquardt damping λ on its diagonal (relative, with a floor).
pub(super) fn damped<const N: usize>(
    jtj: &nalgebra::SMatrix<f64, N, N>,
    lambda: f64,
) -> nalgebra::SMatrix<f64, N, N> {
    let mut d = *jtj;
    for k in 0..N {
        d[(k, k)] += lambda * jtj[(k, k)].max(1e-12) + 1e-12;
    }
    d
}

/// The decrease of the quadratic model ½‖J δ + e‖² for the step `delta`.
pub(super) fn predicted_decrease<const N: usize>(
    jtj: &nalgebra::SMatrix<f64, N, N>,
    jte: &nalgebra::SVector<f64, N>,
    delta: &nalgebra::SVector<f64, N>,
) -> f64 {
    -(jte.dot(delta) + 0.5 * delta.dot(&(jtj * delta)))
}

/// Counts of the fits one of the ray-weighted estimators has run in this process, for
/// profiling (`cargo bench --bench sphere -- orchard` prints them): how many fits, how many
/// evaluations of all their residuals (the unit of their cost: the start and every trial
/// step), and how many stopped at the cap [`RayNoiseParams::rounds`] instead of converging.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FitCounts {
    /// Fits run.
    pub fits: usize,
    /// Residual evaluations over all of them.
    pub evaluations: usize,
    /// Fits stopped by the round cap.
    pub capped: usize,
}

struct Counters([AtomicUsize; 3]);

static SPHERE_COUNTERS: Counters = Counters([const { AtomicUsize::new(0) }; 3]);
static SPHEROID_COUNTERS: Counters = Counters([const { AtomicUsize::new(0) }; 3]);

fn count_fit(c: &Counters, evaluations: usize, capped: bool) {
    c.0[0].fetch_add(1, Ordering::Relaxed);
    c.0[1].fetch_add(evaluations, Ordering::Relaxed);
    c.0[2].fetch_add(usize::from(capped), Ordering::Relaxed);
}

impl Counters {
    fn read(&self) -> FitCounts {
        FitCounts {
            fits: self.0[0].load(Ordering::Relaxed),
            evaluations: self.0[1].load(Ordering::Relaxed),
            capped: self.0[2].load(Ordering::Relaxed),
        }
    }
}

/// The counts of [`fit_ray_weighted`] and of [`fit_spheroid_ray_weighted`] (with
/// [`fit_spheroid_ray_weighted_from`]) run so far in this process, all threads; subtract two
/// readings to count one stage.
pub fn fit_counts() -> (FitCounts, FitCounts) {
    (SPHERE_COUNTERS.read(), SPHEROID_COUNTERS.read())
}

/// Fits a sphere to `points[idx]` seen from `viewpoint`, starting from `init`, under the noise
/// model of [`RayNoiseParams`] (see the module documentation): Levenberg–Marquardt on the
/// robust cost at a fixed noise scale σ̂, which is re-estimated (MAD) after an accepted step
/// only while it still changes ([`SIGMA_TOL`]). `None` with fewer than 5 points, a point at the
/// viewpoint, or a non-finite result.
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
    let all = idx;
    let idx = &*thinned(all, params.max_points);
    let (pts, rays) = viewed_points(points, idx, viewpoint)?;
    let noise: Vec<(f64, f64)> = rays.iter().map(|r| noise_at(r.1, params)).collect();
    let mut x = Vector4::new(
        init.center[0] - viewpoint[0],
        init.center[1] - viewpoint[1],
        init.center[2] - viewpoint[2],
        init.radius,
    );
    // Each point's root of the previous evaluation (warm start of the nearest-point search).
    let mut warm = vec![f64::NAN; pts.len()];
    let eval = |x: &Vector4<f64>, out: &mut Vec<(f64, Vector4<f64>)>, warm: &mut [f64]| {
        out.clear();
        out.extend(
            pts.iter()
                .zip(&rays)
                .zip(&noise)
                .zip(warm.iter_mut())
                .map(|(((q, (u, _)), n), w)| residual(q, u, *n, x, params, w)),
        );
    };
    let prior_cost = |x: &Vector4<f64>| {
        params
            .radius_prior
            .map_or(0.0, |(r0, sr)| 0.5 * ((x[3] - r0) / sr).powi(2))
    };
    // The robust cost times σ̂² (the units of the normal equations below).
    let cost_of = |res: &[(f64, Vector4<f64>)], x: &Vector4<f64>, sigma: f64| {
        sigma * sigma * (robust_sum(res.iter().map(|r| r.0), sigma, params) + prior_cost(x))
    };
    let mut res = Vec::with_capacity(pts.len());
    let mut trial = Vec::with_capacity(pts.len());
    let mut scratch = Vec::with_capacity(pts.len());
    eval(&x, &mut res, &mut warm);
    let mut evals = 1;
    let mut sigma = mad_scale(res.iter().map(|r| r.0), &mut scratch);
    let mut capped = false;
    if sigma.is_some_and(|s| s > 0.0 && s.is_finite()) {
        let mut s = sigma.unwrap_or(1.0);
        let mut cost = cost_of(&res, &x, s);
        let mut lambda = LAMBDA0;
        'steps: loop {
            let mut jtj = Matrix4::<f64>::zeros();
            let mut jte = Vector4::<f64>::zeros();
            for (z, j) in &res {
                let w = robust_weight(z / s, params);
                if w == 0.0 {
                    continue;
                }
                add_weighted_outer(&mut jtj, &mut jte, w, j, *z);
            }
            symmetrize(&mut jtj);
            if let Some((r0, sr)) = params.radius_prior {
                // The prior in the same units as the data term: residual (r − r₀)/σ_r against
                // data residuals z/σ̂.
                let w = s * s / (sr * sr);
                jtj[(3, 3)] += w;
                jte[3] += w * (x[3] - r0);
            }
            loop {
                if evals > params.rounds.max(1) {
                    capped = true;
                    break 'steps;
                }
                let damped = damped(&jtj, lambda);
                let mut delta = damped.cholesky()?.solve(&(-jte));
                // A step may not shrink the radius below a tenth of itself (the exact residual
                // is strongly curved where rays graze the sphere).
                if x[3] + delta[3] < 0.1 * x[3] {
                    delta *= 0.9 * x[3] / (-delta[3]);
                }
                let predicted = predicted_decrease(&jtj, &jte, &delta);
                if predicted.partial_cmp(&(COST_TOL * s * s)) != Some(std::cmp::Ordering::Greater) {
                    break 'steps;
                }
                let next = x + delta;
                if !next.iter().all(|v| v.is_finite()) || next[3] <= 0.0 {
                    return None;
                }
                eval(&next, &mut trial, &mut warm);
                evals += 1;
                let next_cost = cost_of(&trial, &next, s);
                if next_cost < cost {
                    x = next;
                    std::mem::swap(&mut res, &mut trial);
                    cost = next_cost;
                    lambda = (lambda / LAMBDA_DOWN).max(LAMBDA_MIN);
                    let rescale = rescaled(res.iter().map(|r| r.0), s, &mut scratch);
                    if let Some(ns) = rescale {
                        s = ns;
                        cost = cost_of(&res, &x, s);
                    }
                    if delta.norm() < STEP_TOL && rescale.is_none() {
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
        sigma = valid_scale(res.iter().map(|r| r.0), &mut scratch).or(Some(s));
    }
    count_fit(&SPHERE_COUNTERS, evals, capped);
    let sigma = sigma.unwrap_or(f64::NAN);
    let sigma_ok = sigma.is_finite() && sigma > 0.0;
    if all.len() > idx.len() {
        // Thinned: every point classified at the fitted sphere.
        let (pts, rays) = viewed_points(points, all, viewpoint)?;
        res.clear();
        res.extend(pts.iter().zip(&rays).map(|(q, (u, rho))| {
            let mut w = f64::NAN;
            residual(q, u, noise_at(*rho, params), &x, params, &mut w)
        }));
    }
    let mut inliers: Vec<usize> = all
        .iter()
        .zip(&res)
        .filter(|(_, (z, _))| !sigma_ok || kept(z / sigma, params))
        .map(|(&i, _)| i)
        .collect();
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
    /// Starting axis (unit, in the cloud's frame) and the mean of [`Self::axis_prior`]: fruit
    /// hang, so gravity's "up". Default `[0, −1, 0]`, the camera convention of depth sensors (y
    /// down in the image), right for a level camera; a pitched or rolled camera should give
    /// its own (`pomona fruits --up`; the orchard experiment passes each view's from its
    /// camera pose).
    pub up: [f64; 3],
    /// Optional Gaussian prior on the axis' tilt from `up` (standard deviation, radians; sign
    /// free). Without it, noise on a nearly round view can turn the axis towards the sensor,
    /// and a flattened shape along the ray then moves the centre towards the sensor by up to
    /// a − b: on exact spheres under Kinect v2 noise at 1.8 m (`tests/fit_bias.rs`) the centre
    /// lands 1.5 mm towards the sensor without it, 0.35 mm with `Some(0.5)`. Default
    /// `Some(0.7)` (session 12): apples hang, so their stalk axes scatter about gravity (on
    /// the synthetic orchard a mean 32° from it), and a partial noisy view cannot pin the axis
    /// down by itself. Measured by `cargo run --release --example fruits -- --scenes 4
    /// --min-points 30 --up level|pose --axis-prior none|0.3|0.5|0.7`, mean position error
    /// over the scored apples at 0.8–2 m, from the level camera's up without a prior to
    /// gravity from the camera pose with `Some(0.7)`: ground-truth apple points 2.93 → 2.74
    /// and 3.10 → 2.98 mm on the tuning seeds 1000 and 2000, 2.99 → 2.93 mm on the held-out
    /// seed 3000, 3.23 → 3.07 mm on seed 0; the model path 3.21 → 3.13, 3.12 → 3.10, 3.61 →
    /// 3.41 and 3.49 → 3.53 mm (0.3 and 0.5 were less steady; most of the gain is the prior,
    /// gravity instead of the level camera's up adding 0.00–0.07 mm). On the previous
    /// generator, whose axes were nearly random, `Some(0.5)` measured worse (4.89 mm against
    /// 4.66 mm).
    pub axis_prior: Option<f64>,
    /// Also start the fit from the two axes orthogonal to `up` (along the view ray to the
    /// fruit and across it) and keep the fit of the lowest robust cost
    /// ([`spheroid_cost`]; another start must be lower by 3, the 95 % point of χ²₂/2), for fruit
    /// that do not hang straight. Costs two more fits. Default `false`: on the ground-truth
    /// apple points of orchard scenes 0–3 (240 apples, `cargo run --release --example fruits --
    /// --scenes 4 --breakdown-scenes 4 --no-model`) it lowered the mean position error on
    /// noise-free apple points from 3.44 to 2.71 mm, but on the scans themselves only from
    /// 4.68 to 4.42 mm, and on noisy exact spheres it raised it from 3.51 to 3.77 mm (a round
    /// view's axis is undefined, so the lowest cost follows the noise): not a steady gain.
    pub axis_starts: bool,
}

impl Default for SpheroidParams {
    fn default() -> Self {
        SpheroidParams {
            flatten_prior: (0.956, 0.05),
            flatten_bounds: (0.75, 1.0),
            up: [0.0, -1.0, 0.0],
            axis_prior: Some(0.7),
            axis_starts: false,
        }
    }
}

pub(super) fn unit(v: [f64; 3]) -> Option<[f64; 3]> {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (n > 1e-12 && n.is_finite()).then(|| [v[0] / n, v[1] / n, v[2] / n])
}

pub(super) fn perp_basis(m: [f64; 3]) -> ([f64; 3], [f64; 3]) {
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
    let (f, g) = spheroid_implicit(q, c, a, b, m);
    let gn = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt().max(1e-12);
    (f / gn, [g[0] / gn, g[1] / gn, g[2] / gn])
}

/// The implicit spheroid F(x) = |x⊥|²/a² + h²/b² − 1 (h = (x − c)·m) at `x` and its gradient.
#[inline]
fn spheroid_implicit(x: &[f64; 3], c: [f64; 3], a: f64, b: f64, m: [f64; 3]) -> (f64, [f64; 3]) {
    let d = [x[0] - c[0], x[1] - c[1], x[2] - c[2]];
    let h = d[0] * m[0] + d[1] * m[1] + d[2] * m[2];
    let p = [d[0] - h * m[0], d[1] - h * m[1], d[2] - h * m[2]];
    let (ia, ib) = (1.0 / (a * a), 1.0 / (b * b));
    let f = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) * ia + h * h * ib - 1.0;
    let g = [
        2.0 * (p[0] * ia + h * m[0] * ib),
        2.0 * (p[1] * ia + h * m[1] * ib),
        2.0 * (p[2] * ia + h * m[2] * ib),
    ];
    (f, g)
}

/// The gradient of the implicit spheroid F (see [`spheroid_implicit`]) at the fixed point `x`
/// with respect to the seven fit parameters (centre, a, b, and the axis angles α, β of
/// m' = normalize(m + α·e1 + β·e2) at α = β = 0, `e1`, `e2` ⊥ `m`). Analytic, so the exact
/// residual's Jacobian costs one pass instead of fourteen evaluations of F by central
/// differences: ∂F/∂c = −∇F, ∂F/∂a = −2|x⊥|²/a³, ∂F/∂b = −2h²/b³ and
/// ∂F/∂α = 2h·(d·e1)·(1/b² − 1/a²) (likewise β), with d = x − c and h = d·m.
#[allow(clippy::too_many_arguments)]
#[inline]
fn spheroid_parameter_gradient(
    x: &[f64; 3],
    c: [f64; 3],
    a: f64,
    b: f64,
    m: [f64; 3],
    e1: [f64; 3],
    e2: [f64; 3],
) -> nalgebra::SVector<f64, 7> {
    let d = [x[0] - c[0], x[1] - c[1], x[2] - c[2]];
    let h = d[0] * m[0] + d[1] * m[1] + d[2] * m[2];
    let p = [d[0] - h * m[0], d[1] - h * m[1], d[2] - h * m[2]];
    let (ia, ib) = (1.0 / (a * a), 1.0 / (b * b));
    let p2 = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
    let tilt = 2.0 * h * (ib - ia);
    nalgebra::SVector::<f64, 7>::from([
        -2.0 * (p[0] * ia + h * m[0] * ib),
        -2.0 * (p[1] * ia + h * m[1] * ib),
        -2.0 * (p[2] * ia + h * m[2] * ib),
        -2.0 * p2 * ia / a,
        -2.0 * h * h * ib / b,
        tilt * (d[0] * e1[0] + d[1] * e1[1] + d[2] * e1[2]),
        tilt * (d[0] * e2[0] + d[1] * e2[1] + d[2] * e2[2]),
    ])
}

/// The signed Mahalanobis distance from `q` (noise `sd` along the unit ray `u`, `sl` across)
/// to the spheroid (c, a, b, m), and the nearest surface point. The stretch x ↦ c + S(x − c),
/// S = I + (a/b − 1)·m mᵀ, maps the spheroid onto the sphere of radius a and the noise to
/// σ_l²·S Sᵀ + (σ_d² − σ_l²)·(Su)(Su)ᵀ; the lateral part is taken as σ_l²·I (S Sᵀ differs from
/// I by (a/b)² − 1 along the axis only, about 10 % of the small lateral variance at b/a =
/// 0.95), which leaves the depth-along-the-ray structure [`sphere_distance`] solves exactly.
#[allow(clippy::too_many_arguments)]
#[inline]
fn spheroid_distance(
    q: &[f64; 3],
    u: &[f64; 3],
    sd: f64,
    sl: f64,
    c: [f64; 3],
    a: f64,
    b: f64,
    m: [f64; 3],
    warm: &mut f64,
) -> (f64, [f64; 3]) {
    let stretch = |v: [f64; 3], k: f64| {
        let h = (k - 1.0) * (v[0] * m[0] + v[1] * m[1] + v[2] * m[2]);
        [v[0] + h * m[0], v[1] + h * m[1], v[2] + h * m[2]]
    };
    let k = a / b;
    let dq = stretch([q[0] - c[0], q[1] - c[1], q[2] - c[2]], k);
    let qs = [c[0] + dq[0], c[1] + dq[1], c[2] + dq[2]];
    let us = stretch(*u, k);
    let g = (us[0] * us[0] + us[1] * us[1] + us[2] * us[2]).sqrt();
    let us = [us[0] / g, us[1] / g, us[2] / g];
    let sds = (sl * sl + (sd * sd - sl * sl) * g * g).max(1e-24).sqrt();
    let (z, _, foot) = sphere_distance(&qs, &us, sds, sl, &c, a, warm);
    let f = stretch(foot, 1.0 / k);
    (z, [c[0] + f[0], c[1] + f[1], c[2] + f[2]])
}

/// Fits an oblate spheroid to `points[idx]` seen from `viewpoint`, starting from the sphere
/// `init` (a = b = r would leave the axis undefined, so the start is b/a at the prior mean,
/// volume-preserving, about `shape.up`), with the noise model and robust loss of `params`:
/// [`fit_spheroid_ray_weighted_from`] from that start. `None` on too few points or a failed
/// solve.
pub fn fit_spheroid_ray_weighted(
    points: &[[f64; 3]],
    idx: &[usize],
    viewpoint: [f64; 3],
    init: &Sphere,
    params: &RayNoiseParams,
    shape: &SpheroidParams,
) -> Option<(Spheroid, Vec<usize>)> {
    if !init.is_finite() {
        return None;
    }
    let k0 = shape.flatten_prior.0;
    let a = init.radius / k0.cbrt();
    let start = Spheroid {
        center: init.center,
        a,
        b: a * k0,
        axis: unit(shape.up)?,
    };
    fit_spheroid_ray_weighted_from(points, idx, viewpoint, &start, params, shape)
}

/// The state of the spheroid fit: centre (relative to the viewpoint), equatorial radius a,
/// flattening k = b/a (kept within [`SpheroidParams::flatten_bounds`]), unit axis m.
#[derive(Debug, Clone, Copy)]
struct Shape {
    c: [f64; 3],
    a: f64,
    k: f64,
    m: [f64; 3],
}

/// Fits an oblate spheroid to `points[idx]` seen from `viewpoint`, starting from `start` (e.g.
/// an earlier fit of the same fruit; b/a is clamped into the flattening bounds), with the noise
/// model and robust loss of `params` and the flattening and axis priors of `shape`.
///
/// Seven unknowns: the centre, a, the flattening k = b/a and two axis angles (re-linearised at
/// every step). Levenberg–Marquardt on the robust cost at a fixed noise scale σ̂ (Huber, zero
/// weight beyond the rejection bounds, plus the priors): a trial step is accepted when that cost
/// drops (λ / 3), else λ × 10 and retry from the same point. The flattening bounds are handled
/// inside the step: a step that would leave them is replaced by the one with k on the bound and
/// the other six unknowns solved for with k fixed there. σ̂ is re-estimated after each accepted
/// step and adopted only while it still moves by more than [`SIGMA_TOL`]. It stops when a step
/// moves the surface by less than [`STEP_TOL`], the predicted decrease is below [`COST_TOL`],
/// or after `params.rounds` trial steps. The Jacobian is analytic for the exact residual (the
/// implicit surface's gradient at the fixed nearest point) and by central differences for the
/// first-order one. `None` on too few points or a failed solve.
pub fn fit_spheroid_ray_weighted_from(
    points: &[[f64; 3]],
    idx: &[usize],
    viewpoint: [f64; 3],
    start: &Spheroid,
    params: &RayNoiseParams,
    shape: &SpheroidParams,
) -> Option<(Spheroid, Vec<usize>)> {
    spheroid_fit_counted(points, idx, viewpoint, start, params, shape).map(|(s, i, _, _)| (s, i))
}

/// The standard deviation of the first-order (Sampson) spheroid residual of a point at range
/// `rho` on the unit ray `u`, where the surface normal is `n` (units of σ₁).
fn first_order_sd(n: [f64; 3], u: &[f64; 3], rho: f64, params: &RayNoiseParams) -> f64 {
    let cos = n[0] * u[0] + n[1] * u[1] + n[2] * u[2];
    let sd = rho.powf(params.depth_exponent);
    let sl = params.lateral_ratio * rho;
    (sd * sd * cos * cos + sl * sl * (1.0 - cos * cos))
        .sqrt()
        .max(1e-12)
}

/// One point's normalised spheroid residual (units of σ₁) under `params.residual`, and (exact
/// residual) the nearest surface point: `q` relative to the viewpoint on the unit ray `u` at
/// range `rho`, with noise `(σ_d, σ_l)` ([`noise_at`]), the spheroid `(c, a, b, m)` and the
/// nearest-point search's warm start `warm`.
fn spheroid_point_residual(
    q: &[f64; 3],
    u: &[f64; 3],
    rho: f64,
    (sd, sl): (f64, f64),
    (c, a, b, m): ([f64; 3], f64, f64, [f64; 3]),
    params: &RayNoiseParams,
    warm: &mut f64,
) -> (f64, [f64; 3]) {
    match params.residual {
        RayResidual::FirstOrder => {
            let (e, n) = spheroid_residual(q, c, a, b, m);
            (e / first_order_sd(n, u, rho, params), [0.0; 3])
        }
        RayResidual::Exact => spheroid_distance(q, u, sd, sl, c, a, b, m, warm),
    }
}

/// [`fit_spheroid_ray_weighted_from`] with its evaluation count and whether it stopped at the
/// cap (as [`fit_counts`] counts them).
fn spheroid_fit_counted(
    points: &[[f64; 3]],
    idx: &[usize],
    viewpoint: [f64; 3],
    start: &Spheroid,
    params: &RayNoiseParams,
    shape: &SpheroidParams,
) -> Option<(Spheroid, Vec<usize>, usize, bool)> {
    let (lo, hi) = shape.flatten_bounds;
    if idx.len() < 8
        || !(start.center.iter().all(|v| v.is_finite()) && start.a > 0.0 && start.b > 0.0)
        || !(lo > 0.0 && lo <= hi && hi.is_finite())
        || idx.iter().any(|&i| i >= points.len())
    {
        return None;
    }
    let all = idx;
    let idx = &*thinned(all, params.max_points);
    let (pts, rays) = viewed_points(points, idx, viewpoint)?;
    let noise: Vec<(f64, f64)> = rays.iter().map(|r| noise_at(r.1, params)).collect();
    let up = unit(shape.up)?;
    let mut st = Shape {
        c: [
            start.center[0] - viewpoint[0],
            start.center[1] - viewpoint[1],
            start.center[2] - viewpoint[2],
        ],
        a: start.a,
        k: (start.b / start.a).clamp(lo, hi),
        m: unit(start.axis)?,
    };
    // Each point's root of the previous evaluation (warm start of the nearest-point search).
    let mut warm = vec![f64::NAN; pts.len()];
    // Per point: the normalised residual z (units of σ₁) at a shape and (exact residual) the
    // nearest surface point.
    let eval = |st: &Shape, out: &mut Vec<(f64, [f64; 3])>, warm: &mut [f64]| {
        let (c, a, b, m) = (st.c, st.a, st.k * st.a, st.m);
        out.clear();
        out.extend(pts.iter().zip(&rays).zip(&noise).zip(warm.iter_mut()).map(
            |(((q, (u, rho)), &n), w)| {
                spheroid_point_residual(q, u, *rho, n, (c, a, b, m), params, w)
            },
        ));
    };
    let (km, ks) = shape.flatten_prior;
    // The priors' cost (half a χ²).
    let prior_cost = |st: &Shape| {
        let mut p = 0.5 * ((st.k - km) / ks).powi(2);
        if let Some(sa) = shape.axis_prior {
            let d = up[0] * st.m[0] + up[1] * st.m[1] + up[2] * st.m[2];
            p += 0.5 * (1.0 - d * d).max(0.0) / (sa * sa);
        }
        if let Some((r0, sr)) = params.radius_prior {
            p += 0.5 * ((st.a - r0) / sr).powi(2);
        }
        p
    };
    // The robust cost times σ̂² (the units of the normal equations below).
    let cost_of = |res: &[(f64, [f64; 3])], st: &Shape, sigma: f64| {
        sigma * sigma * (robust_sum(res.iter().map(|r| r.0), sigma, params) + prior_cost(st))
    };
    let mut res = Vec::with_capacity(pts.len());
    let mut trial = Vec::with_capacity(pts.len());
    let mut scratch = Vec::with_capacity(pts.len());
    eval(&st, &mut res, &mut warm);
    let mut evals = 1;
    let mut capped = false;
    let mut sigma = mad_scale(res.iter().map(|r| r.0), &mut scratch)?;
    if sigma > 0.0 && sigma.is_finite() {
        let mut s = sigma;
        let mut cost = cost_of(&res, &st, s);
        let mut lambda = LAMBDA0;
        'steps: loop {
            let (e1, e2) = perp_basis(st.m);
            let (c, a, b, m) = (st.c, st.a, st.k * st.a, st.m);
            let (jtj, jte) = {
                let mut jtj = nalgebra::SMatrix::<f64, 7, 7>::zeros();
                let mut jte = nalgebra::SVector::<f64, 7>::zeros();
                // Parameter vector of the first-order residual's differences: dc (3), da, db,
                // dα, dβ with m' = normalize(m + α e1 + β e2).
                let moved = |dx: &[f64; 7]| {
                    let mm = [
                        m[0] + dx[5] * e1[0] + dx[6] * e2[0],
                        m[1] + dx[5] * e1[1] + dx[6] * e2[1],
                        m[2] + dx[5] * e1[2] + dx[6] * e2[2],
                    ];
                    (
                        [c[0] + dx[0], c[1] + dx[1], c[2] + dx[2]],
                        a + dx[3],
                        b + dx[4],
                        unit(mm).unwrap_or(m),
                    )
                };
                let hstep = [1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-5, 1e-5];
                let grad = |f: &dyn Fn([f64; 3], f64, f64, [f64; 3]) -> f64| {
                    let mut j = nalgebra::SVector::<f64, 7>::zeros();
                    for k in 0..7 {
                        let mut dp = [0.0; 7];
                        let mut dm = [0.0; 7];
                        dp[k] = hstep[k];
                        dm[k] = -hstep[k];
                        let (cp, ap, bp, mp) = moved(&dp);
                        let (cm, am, bm, mm) = moved(&dm);
                        j[k] = (f(cp, ap, bp, mp) - f(cm, am, bm, mm)) / (2.0 * hstep[k]);
                    }
                    j
                };
                for (((q, (u, rho)), &(sd, sl)), (z, foot)) in
                    pts.iter().zip(&rays).zip(&noise).zip(&res)
                {
                    let w = robust_weight(z / s, params);
                    if w == 0.0 {
                        continue;
                    }
                    // The gradient of z with respect to (c, a, b, α, β).
                    let mut j = match params.residual {
                        RayResidual::FirstOrder => {
                            let (_, n) = spheroid_residual(q, c, a, b, m);
                            grad(&|cc, aa, bb, mm| spheroid_residual(q, cc, aa, bb, mm).0)
                                / first_order_sd(n, u, *rho, params)
                        }
                        RayResidual::Exact => {
                            // Envelope theorem: at the fixed nearest point x*, ∂z/∂θ =
                            // (∂F/∂θ)/√(∇Fᵀ Σ ∇F) for the implicit surface F = 0 (F > 0
                            // outside). ∇F is −(∂F/∂c), the first three parameter derivatives.
                            let jf = spheroid_parameter_gradient(foot, c, a, b, m, e1, e2);
                            let g = [-jf[0], -jf[1], -jf[2]];
                            let gg = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
                            let gu = g[0] * u[0] + g[1] * u[1] + g[2] * u[2];
                            let s = (sl * sl * gg + (sd * sd - sl * sl) * gu * gu)
                                .sqrt()
                                .max(1e-300);
                            jf / s
                        }
                    };
                    // To (c, a, k, α, β): b = k·a.
                    let jb = j[4];
                    j[3] += st.k * jb;
                    j[4] = a * jb;
                    add_weighted_outer(&mut jtj, &mut jte, w, &j, *z);
                }
                symmetrize(&mut jtj);
                // Priors, in the data term's units (× σ̂²).
                let s2 = s * s;
                // Flattening: (k − k₀)/σ_k.
                jtj[(4, 4)] += s2 / (ks * ks);
                jte[4] += s2 * (st.k - km) / (ks * ks);
                if let Some(sa) = shape.axis_prior {
                    // The axis' offset from `up` in the tangent plane (e1, e2) of m, where the
                    // step (dα, dβ) moves it: residuals (dα − t₁, dβ − t₂)/σ_a, t = the
                    // components of up.
                    let sg = if up[0] * m[0] + up[1] * m[1] + up[2] * m[2] < 0.0 {
                        -1.0
                    } else {
                        1.0
                    };
                    let t1 = sg * (up[0] * e1[0] + up[1] * e1[1] + up[2] * e1[2]);
                    let t2 = sg * (up[0] * e2[0] + up[1] * e2[1] + up[2] * e2[2]);
                    let w = s2 / (sa * sa);
                    jtj[(5, 5)] += w;
                    jtj[(6, 6)] += w;
                    jte[5] -= w * t1;
                    jte[6] -= w * t2;
                }
                if let Some((r0, sr)) = params.radius_prior {
                    let w = s2 / (sr * sr);
                    jtj[(3, 3)] += w;
                    jte[3] += w * (a - r0);
                }
                (jtj, jte)
            };
            loop {
                if evals > params.rounds.max(1) {
                    capped = true;
                    break 'steps;
                }
                let mut damped = damped(&jtj, lambda);
                let mut delta = damped.cholesky()?.solve(&(-jte));
                // A step that leaves the flattening bounds: k on the bound, the other six
                // unknowns solved with it fixed there.
                let kn = st.k + delta[4];
                if !(lo..=hi).contains(&kn) {
                    let dk = kn.clamp(lo, hi) - st.k;
                    let mut rhs = -jte;
                    for r in 0..7 {
                        rhs[r] -= damped[(r, 4)] * dk;
                        damped[(r, 4)] = 0.0;
                        damped[(4, r)] = 0.0;
                    }
                    damped[(4, 4)] = 1.0;
                    rhs[4] = dk;
                    delta = damped.cholesky()?.solve(&rhs);
                }
                if !delta.iter().all(|v| v.is_finite()) {
                    return None;
                }
                let predicted = predicted_decrease(&jtj, &jte, &delta);
                if predicted.partial_cmp(&(COST_TOL * s * s)) != Some(std::cmp::Ordering::Greater) {
                    break 'steps;
                }
                let next = Shape {
                    c: [st.c[0] + delta[0], st.c[1] + delta[1], st.c[2] + delta[2]],
                    a: st.a + delta[3],
                    k: (st.k + delta[4]).clamp(lo, hi),
                    m: unit([
                        m[0] + delta[5] * e1[0] + delta[6] * e2[0],
                        m[1] + delta[5] * e1[1] + delta[6] * e2[1],
                        m[2] + delta[5] * e1[2] + delta[6] * e2[2],
                    ])?,
                };
                // Also rejects NaN.
                if next.a.partial_cmp(&(0.1 * st.a)) != Some(std::cmp::Ordering::Greater) {
                    lambda *= LAMBDA_UP;
                    if lambda > LAMBDA_MAX {
                        break 'steps;
                    }
                    continue;
                }
                eval(&next, &mut trial, &mut warm);
                evals += 1;
                let next_cost = cost_of(&trial, &next, s);
                if next_cost < cost {
                    // The step as the largest displacement of the surface: the centre and the
                    // radii move it by their own length, a turn of the axis by θ at most
                    // (a² − b²)/b·θ (nothing on a sphere, whose axis is undefined: that turn
                    // need not converge).
                    let db = next.k * next.a - b;
                    let turn = (delta[5] * delta[5] + delta[6] * delta[6]).sqrt()
                        * (a * a - b * b).abs()
                        / b;
                    let moved = (delta[0] * delta[0]
                        + delta[1] * delta[1]
                        + delta[2] * delta[2]
                        + delta[3] * delta[3]
                        + db * db
                        + turn * turn)
                        .sqrt();
                    st = next;
                    std::mem::swap(&mut res, &mut trial);
                    cost = next_cost;
                    lambda = (lambda / LAMBDA_DOWN).max(LAMBDA_MIN);
                    let rescale = rescaled(res.iter().map(|r| r.0), s, &mut scratch);
                    if let Some(ns) = rescale {
                        s = ns;
                        cost = cost_of(&res, &st, s);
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
        sigma = valid_scale(res.iter().map(|r| r.0), &mut scratch).unwrap_or(s);
    }
    count_fit(&SPHEROID_COUNTERS, evals, capped);
    let sigma_ok = sigma.is_finite() && sigma > 0.0;
    if all.len() > idx.len() {
        // Thinned: every point classified at the fitted shape.
        let (pts, rays) = viewed_points(points, all, viewpoint)?;
        let (c, a, b, m) = (st.c, st.a, st.k * st.a, st.m);
        res.clear();
        res.extend(pts.iter().zip(&rays).map(|(q, (u, rho))| {
            let mut w = f64::NAN;
            spheroid_point_residual(
                q,
                u,
                *rho,
                noise_at(*rho, params),
                (c, a, b, m),
                params,
                &mut w,
            )
        }));
    }
    let mut inliers: Vec<usize> = all
        .iter()
        .zip(&res)
        .filter(|(_, (z, _))| !sigma_ok || kept(z / sigma, params))
        .map(|(&i, _)| i)
        .collect();
    inliers.sort_unstable();
    let s = Spheroid {
        center: [
            st.c[0] + viewpoint[0],
            st.c[1] + viewpoint[1],
            st.c[2] + viewpoint[2],
        ],
        a: st.a,
        b: st.k * st.a,
        axis: st.m,
    };
    (s.center.iter().all(|v| v.is_finite()) && s.a.is_finite() && s.b.is_finite())
        .then_some((s, inliers, evals, capped))
}

/// The robust cost of the spheroid `s` on `points[idx]` seen from `viewpoint`, at the noise
/// scale `sigma_at_1m` (σ̂₁, e.g. [`RayFit::sigma_at_1m`]): Σ ρ(z_i/σ̂) over the points (ρ the
/// Huber loss of `params`, constant beyond the rejection bounds), plus the flattening prior of
/// `shape` and the radius prior of `params`, in the same units. Compares fits of one fruit
/// from different starts (smaller is better). `None` on invalid input.
pub fn spheroid_cost(
    points: &[[f64; 3]],
    idx: &[usize],
    viewpoint: [f64; 3],
    s: &Spheroid,
    sigma_at_1m: f64,
    params: &RayNoiseParams,
    shape: &SpheroidParams,
) -> Option<f64> {
    if !(sigma_at_1m > 0.0 && sigma_at_1m.is_finite()) || idx.iter().any(|&i| i >= points.len()) {
        return None;
    }
    let (pts, rays) = viewed_points(points, idx, viewpoint)?;
    let c = [
        s.center[0] - viewpoint[0],
        s.center[1] - viewpoint[1],
        s.center[2] - viewpoint[2],
    ];
    let mut cost = 0.0;
    for (q, (u, range)) in pts.iter().zip(&rays) {
        let (sd, sl) = noise_at(*range, params);
        let mut warm = f64::NAN;
        let (z, _) = spheroid_distance(q, u, sd, sl, c, s.a, s.b, s.axis, &mut warm);
        cost += robust_rho(z / sigma_at_1m, params);
    }
    let (km, ks) = shape.flatten_prior;
    cost += 0.5 * ((s.b - km * s.a) / (ks * s.a)).powi(2);
    if let Some((r0, sr)) = params.radius_prior {
        cost += 0.5 * ((s.a - r0) / sr).powi(2);
    }
    cost.is_finite().then_some(cost)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A warm start anywhere (left or right of the root, far off, or from another point)
    /// gives the same nearest point as the cold start from the left, and the result lies on
    /// the ellipse: the warm start only saves Newton steps.
    #[test]
    fn point_ellipse_warm_start_matches_cold() {
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut checked = 0;
        for _ in 0..2000 {
            let e0 = 1.0 + 20.0 * next();
            let e1 = e0 * (0.05 + 0.95 * next());
            let (y0, y1) = (2.0 * e0 * next(), 2.0 * e1 * next());
            let mut cold = f64::NAN;
            let (d, x0, x1) = point_ellipse(e0, e1, y0, y1, &mut cold);
            assert!(
                ((x0 / e0).powi(2) + (x1 / e1).powi(2) - 1.0).abs() < 1e-9,
                "foot point off the ellipse for ({e0}, {e1}, {y0}, {y1})"
            );
            if !cold.is_finite() {
                continue;
            }
            for guess in [cold, cold * 1.5 + 0.1, cold - 0.5, 1e6, -1e6, 0.0] {
                let mut w = guess;
                let (dw, w0, w1) = point_ellipse(e0, e1, y0, y1, &mut w);
                let tol = 1e-9 * (1.0 + d);
                assert!(
                    (dw - d).abs() < tol
                        && (w0 - x0).abs() < tol * e0
                        && (w1 - x1).abs() < tol * e0,
                    "warm start {guess} for ({e0}, {e1}, {y0}, {y1}): {dw} vs {d}"
                );
                checked += 1;
            }
        }
        assert!(checked > 5000, "only {checked} warm starts checked");
    }

    /// `spheroid_cost` is lowest at the spheroid the points lie on: moving its centre 2 mm
    /// along the ray or across it, or turning its axis by 0.3 rad, raises the cost; and the
    /// radius prior adds its own term.
    #[test]
    fn spheroid_cost_is_lowest_at_the_true_shape() {
        let truth = Spheroid {
            center: [0.05, -0.02, 1.4],
            a: 0.042,
            b: 0.037,
            axis: unit([0.1, -1.0, 0.2]).unwrap(),
        };
        // The half of the surface facing the sensor at the origin, on a θ × φ grid.
        let (e1, e2) = perp_basis(truth.axis);
        let mut pts = Vec::new();
        for i in 1..30 {
            let th = std::f64::consts::PI * i as f64 / 30.0;
            for j in 0..60 {
                let ph = std::f64::consts::TAU * j as f64 / 60.0;
                let (s, c) = th.sin_cos();
                let d = [
                    truth.a * s * (ph.cos() * e1[0] + ph.sin() * e2[0])
                        + truth.b * c * truth.axis[0],
                    truth.a * s * (ph.cos() * e1[1] + ph.sin() * e2[1])
                        + truth.b * c * truth.axis[1],
                    truth.a * s * (ph.cos() * e1[2] + ph.sin() * e2[2])
                        + truth.b * c * truth.axis[2],
                ];
                let p = [
                    truth.center[0] + d[0],
                    truth.center[1] + d[1],
                    truth.center[2] + d[2],
                ];
                // Outward normal of the implicit surface; keep it if it faces the origin.
                let (_, g) = spheroid_implicit(&p, truth.center, truth.a, truth.b, truth.axis);
                if g[0] * p[0] + g[1] * p[1] + g[2] * p[2] < 0.0 {
                    pts.push(p);
                }
            }
        }
        assert!(pts.len() > 500);
        let idx: Vec<usize> = (0..pts.len()).collect();
        let params = RayNoiseParams::default();
        let shape = SpheroidParams::default();
        let sigma = 0.0015;
        let cost = |s: &Spheroid, p: &RayNoiseParams| {
            spheroid_cost(&pts, &idx, [0.0; 3], s, sigma, p, &shape).unwrap()
        };
        let c0 = cost(&truth, &params);
        let moved = |dc: [f64; 3]| Spheroid {
            center: [
                truth.center[0] + dc[0],
                truth.center[1] + dc[1],
                truth.center[2] + dc[2],
            ],
            ..truth
        };
        let tilted = Spheroid {
            axis: unit([0.4, -1.0, 0.2]).unwrap(),
            ..truth
        };
        for (name, s) in [
            ("along the ray", moved([0.0, 0.0, 0.002])),
            ("across the ray", moved([0.002, 0.0, 0.0])),
            ("axis turned", tilted),
        ] {
            let c = cost(&s, &params);
            assert!(c > c0 + 1.0, "{name}: cost {c} vs {c0} at the truth");
        }
        let with_prior = RayNoiseParams {
            radius_prior: Some((0.040, 0.001)),
            ..params
        };
        assert!((cost(&truth, &with_prior) - c0 - 2.0).abs() < 1e-9);
        assert!(spheroid_cost(&pts, &idx, [0.0; 3], &truth, 0.0, &params, &shape).is_none());
    }

    /// A deterministic, roughly Gaussian unit-variance noise source for the tests (a sum of 4
    /// xorshift uniforms, rescaled), so the noisy views are the same on every run.
    fn test_gauss() -> impl FnMut() -> f64 {
        let mut rng = 0x2545_f491_4f6c_dd1du64;
        move || {
            let mut acc = 0.0;
            for _ in 0..4 {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                acc += (rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            }
            acc * 3f64.sqrt()
        }
    }

    /// The visible half (facing the origin) of the spheroid `t` on a θ × φ grid, each point
    /// moved along its ray by a deterministic pseudo-random range error of standard deviation
    /// about `sd1`·ρ² (ρ its range).
    fn seen_half(t: &Spheroid, sd1: f64) -> Vec<[f64; 3]> {
        let (e1, e2) = perp_basis(t.axis);
        let mut gauss = test_gauss();
        let mut pts = Vec::new();
        for i in 1..40 {
            let th = std::f64::consts::PI * i as f64 / 40.0;
            for j in 0..80 {
                let ph = std::f64::consts::TAU * j as f64 / 80.0;
                let (s, c) = th.sin_cos();
                let p: [f64; 3] = std::array::from_fn(|k| {
                    t.center[k]
                        + t.a * s * (ph.cos() * e1[k] + ph.sin() * e2[k])
                        + t.b * c * t.axis[k]
                });
                let (_, g) = spheroid_implicit(&p, t.center, t.a, t.b, t.axis);
                if g[0] * p[0] + g[1] * p[1] + g[2] * p[2] < 0.0 {
                    let rho = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                    let f = 1.0 + sd1 * rho * gauss();
                    pts.push([p[0] * f, p[1] * f, p[2] * f]);
                }
            }
        }
        pts
    }

    /// The Levenberg–Marquardt spheroid fit converges (stops before its cap) on a noisy view
    /// of an oblate spheroid from a sphere start 3 mm off, close to the truth; started again
    /// from its own result it stops within three evaluations at the same shape; and on a
    /// sphere (b/a = 1, the flattening bound) it keeps b/a within the bounds.
    #[test]
    fn spheroid_fit_converges_and_restarts_cheaply() {
        let truth = Spheroid {
            center: [0.05, -0.02, 1.4],
            a: 0.042,
            b: 0.038,
            axis: unit([0.1, -1.0, 0.2]).unwrap(),
        };
        let pts = seen_half(&truth, 0.0015);
        let idx: Vec<usize> = (0..pts.len()).collect();
        let params = RayNoiseParams::default();
        let shape = SpheroidParams::default();
        let k0 = shape.flatten_prior.0;
        let r = 0.040;
        let start = Spheroid {
            center: [
                truth.center[0] + 0.003,
                truth.center[1],
                truth.center[2] + 0.002,
            ],
            a: r / k0.cbrt(),
            b: r / k0.cbrt() * k0,
            axis: shape.up,
        };
        let (s, inl, evals, capped) =
            spheroid_fit_counted(&pts, &idx, [0.0; 3], &start, &params, &shape).unwrap();
        assert!(
            !capped && evals <= params.rounds,
            "{evals} evaluations, capped {capped}"
        );
        let dc = (0..3)
            .map(|k| (s.center[k] - truth.center[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(dc < 1e-3, "centre off by {dc}");
        assert!((s.a - truth.a).abs() < 1e-3, "a {} vs {}", s.a, truth.a);
        assert!((s.b - truth.b).abs() < 1.5e-3, "b {} vs {}", s.b, truth.b);
        assert!(inl.len() > pts.len() * 9 / 10);
        let (s2, _, evals2, capped2) =
            spheroid_fit_counted(&pts, &idx, [0.0; 3], &s, &params, &shape).unwrap();
        assert!(!capped2 && evals2 <= 3, "restart: {evals2} evaluations");
        let moved = (0..3)
            .map(|k| (s2.center[k] - s.center[k]).powi(2))
            .sum::<f64>()
            .sqrt()
            + (s2.a - s.a).abs()
            + (s2.b - s.b).abs();
        assert!(moved < 5e-5, "restart moved the shape by {moved}");
        let ball = Spheroid {
            b: truth.a,
            ..truth
        };
        let pts = seen_half(&ball, 0.0015);
        let idx: Vec<usize> = (0..pts.len()).collect();
        let (s, _, evals, capped) =
            spheroid_fit_counted(&pts, &idx, [0.0; 3], &start, &params, &shape).unwrap();
        let k = s.b / s.a;
        assert!(
            (shape.flatten_bounds.0..=shape.flatten_bounds.1).contains(&k),
            "b/a {k} outside the bounds"
        );
        assert!(!capped, "sphere: {evals} evaluations, capped");
        assert!((s.a - ball.a).abs() < 1.5e-3, "sphere a {}", s.a);
    }

    /// Tilted apples seen by a pitched camera: the generator's Fuji shapes (cavity, calyx,
    /// ribs; `synth::apple`), their axes 35° from the camera's −y, towards gravity's up in that
    /// camera's frame (5° off it), seen from one side at 1.5 m with depth noise and the upper
    /// half hidden. The shape alone misleads the axis (from the level camera's up without a
    /// prior); the default axis prior (0.7 rad) about gravity brings the axes and the centres
    /// closer, by a modest margin, as on the orchard benchmark (0.1–0.2 mm there).
    #[test]
    fn axis_prior_about_gravity_finds_tilted_apples() {
        use crate::synth::apple::Apple;
        use rand::SeedableRng;
        let tilt = 35f64.to_radians();
        let axis = [0.0, -tilt.cos(), -tilt.sin()];
        let gravity = unit([0.0, -(tilt - 0.09).cos(), -(tilt - 0.09).sin()]).unwrap();
        let params = RayNoiseParams::default();
        let mut gauss = test_gauss();
        let (mut axis_err, mut centre_err) = ([0.0; 2], [0.0; 2]);
        let n = 32;
        for seed in 0..n {
            let mut arng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let c = [0.03, 0.02, 1.5];
            let apple = Apple::random(&mut arng, c, 0.0855, axis, [1.0, 0.0, 0.0]);
            let (e1, e2) = perp_basis(apple.axis);
            let mut pts = Vec::new();
            for i in 0..30 {
                let th = std::f64::consts::PI * (i as f64 + 0.5) / 30.0;
                for j in 0..60 {
                    let ph = std::f64::consts::TAU * (j as f64 + 0.5) / 60.0;
                    let r = apple.radius_at(th, ph);
                    let d: [f64; 3] = std::array::from_fn(|k| {
                        th.cos() * apple.axis[k] + th.sin() * (ph.cos() * e1[k] + ph.sin() * e2[k])
                    });
                    let p: [f64; 3] = std::array::from_fn(|k| c[k] + r * d[k]);
                    // The side facing the sensor at the origin, its upper half hidden (by
                    // leaves, say).
                    if d[0] * p[0] + d[1] * p[1] + d[2] * p[2] < -0.2 * p[2] && p[1] > c[1] {
                        let rho = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                        let f = 1.0 + 0.0015 * rho * gauss();
                        pts.push([p[0] * f, p[1] * f, p[2] * f]);
                    }
                }
            }
            let idx: Vec<usize> = (0..pts.len()).collect();
            let init = Sphere {
                center: [c[0], c[1], c[2] + 0.004],
                radius: 0.041,
            };
            let sphere = fit_ray_weighted(&pts, &idx, [0.0; 3], &init, &params)
                .unwrap()
                .sphere;
            for (k, (up, prior)) in [([0.0, -1.0, 0.0], None), (gravity, Some(0.7))]
                .into_iter()
                .enumerate()
            {
                let shape = SpheroidParams {
                    up,
                    axis_prior: prior,
                    ..SpheroidParams::default()
                };
                let (s, _) =
                    fit_spheroid_ray_weighted(&pts, &idx, [0.0; 3], &sphere, &params, &shape)
                        .unwrap();
                let d = (0..3).map(|q| s.axis[q] * apple.axis[q]).sum::<f64>();
                axis_err[k] += d.abs().min(1.0).acos().to_degrees() / n as f64;
                centre_err[k] += (0..3)
                    .map(|q| (s.center[q] - c[q]).powi(2))
                    .sum::<f64>()
                    .sqrt()
                    * 1e3
                    / n as f64;
            }
        }
        eprintln!(
            "mean axis error {:.1}° alone, {:.1}° with the prior; centre {:.2} / {:.2} mm",
            axis_err[0], axis_err[1], centre_err[0], centre_err[1]
        );
        assert_eq!(SpheroidParams::default().axis_prior, Some(0.7));
        assert!(
            axis_err[0] > 10.0,
            "the shape alone found the axes: no test"
        );
        assert!(axis_err[1] < axis_err[0] - 0.5, "axes {axis_err:?}");
        assert!(
            centre_err[1] < centre_err[0] - 0.05,
            "centres {centre_err:?}"
        );
    }

    /// A thinned fit ([`RayNoiseParams::max_points`]) still classifies every point: its
    /// inliers are indices of the full set, nearly all of it on a clean view.
    #[test]
    fn thinned_fits_classify_every_point() {
        let truth = Spheroid {
            center: [0.0, 0.0, 1.2],
            a: 0.04,
            b: 0.038,
            axis: [0.0, -1.0, 0.0],
        };
        let pts = seen_half(&truth, 0.0015);
        let idx: Vec<usize> = (0..pts.len()).collect();
        let params = RayNoiseParams {
            max_points: Some(200),
            ..RayNoiseParams::default()
        };
        let init = Sphere {
            center: [0.001, 0.0, 1.201],
            radius: 0.039,
        };
        let fit = fit_ray_weighted(&pts, &idx, [0.0; 3], &init, &params).unwrap();
        assert!(pts.len() > 1000 && fit.inliers.len() > pts.len() * 9 / 10);
        let (s, inl) = fit_spheroid_ray_weighted(
            &pts,
            &idx,
            [0.0; 3],
            &fit.sphere,
            &params,
            &SpheroidParams::default(),
        )
        .unwrap();
        assert!(
            inl.len() > pts.len() * 9 / 10,
            "{} of {}",
            inl.len(),
            pts.len()
        );
        assert!((s.a - truth.a).abs() < 1.5e-3);
    }

    /// The analytic parameter gradient of the implicit spheroid matches central differences of
    /// F under the same parametrisation (centre, a, b, axis angles about `perp_basis(m)`).
    #[test]
    fn spheroid_gradient_matches_central_differences() {
        let c = [0.02, -0.01, 1.1];
        let (a, b) = (0.041, 0.037);
        let m = unit([0.2, -0.9, 0.3]).unwrap();
        let (e1, e2) = perp_basis(m);
        let f = |dx: [f64; 7], x: &[f64; 3]| {
            let mm = unit([
                m[0] + dx[5] * e1[0] + dx[6] * e2[0],
                m[1] + dx[5] * e1[1] + dx[6] * e2[1],
                m[2] + dx[5] * e1[2] + dx[6] * e2[2],
            ])
            .unwrap();
            spheroid_implicit(
                x,
                [c[0] + dx[0], c[1] + dx[1], c[2] + dx[2]],
                a + dx[3],
                b + dx[4],
                mm,
            )
            .0
        };
        for x in [
            [0.05, 0.01, 1.08],
            [0.0, -0.05, 1.09],
            [0.03, 0.02, 1.07],
            [-0.01, 0.0, 1.06],
        ] {
            let g = spheroid_parameter_gradient(&x, c, a, b, m, e1, e2);
            for k in 0..7 {
                let h = 1e-6;
                let (mut dp, mut dm) = ([0.0; 7], [0.0; 7]);
                dp[k] = h;
                dm[k] = -h;
                let num = (f(dp, &x) - f(dm, &x)) / (2.0 * h);
                assert!(
                    (g[k] - num).abs() <= 1e-6 * (1.0 + num.abs()),
                    "parameter {k} at {x:?}: analytic {} numeric {num}",
                    g[k]
                );
            }
        }
    }
}
