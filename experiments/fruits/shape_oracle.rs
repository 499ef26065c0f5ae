//! The shape oracle of the error breakdown: how close *any* fit could come to the true centre
//! and radius if it knew each apple's exact shape.
//!
//! For every scored apple, the generator's own surface `r(θ, φ)` (flattening, stalk cavity,
//! calyx basin, ribs, taper, true axis and rib phase) is fitted to the apple's points with only
//! its centre and its scale free (4 unknowns; the scale is the radius), by iteratively
//! reweighted Gauss–Newton on the along-ray residual divided by the sensor's depth noise
//! σ(z) (Huber, k = 2), started at the truth. It reads the truth, so it is no estimator: what is
//! left of its error is what the depth noise and the view leave of the centre and radius when
//! the shape is perfectly known. The gap between it and the estimator is the shape model's
//! share of the error; the oracle's own error bounds what a better shape model could reach.
//!
//! Two steps towards an estimator follow: the generator's mean Fuji shape ([`mean_template`])
//! with the true axis, started at the truth (the cost of per-apple shape variation); and the
//! same template on the default estimator's spheroid axis (both stalk directions tried, the
//! lower robust cost kept), started at its spheroid. The last one reads no truth, but its
//! template is the generator's own shape model, so it is optimistic for real apples.

use nalgebra::{DMatrix, DVector};
use pomona::synth::apple::Apple;
use pomona::synth::kinect::KinectParams;
use pomona::synth::vecmath::{add, dot, norm, normalize, scale, sub};

/// Huber threshold on the noise-normalised residual.
const HUBER: f64 = 2.0;
/// Smallest |cos| between the ray and the surface's radial direction used to turn a radial
/// offset into an along-ray one (grazing points would otherwise get huge residuals).
const MIN_COS: f64 = 0.25;

/// Noise-normalised along-ray residuals of `points` (world frame; `depths` their sensor
/// depths, `eye` the sensor position) against `shape` moved to centre `c` and scaled to `r`.
fn residuals(
    shape: &Apple,
    c: [f64; 3],
    r: f64,
    points: &[[f64; 3]],
    depths: &[f64],
    eye: [f64; 3],
    kp: &KinectParams,
) -> Vec<f64> {
    let mut s = shape.clone();
    s.centre = c;
    s.radius = r;
    points
        .iter()
        .zip(depths)
        .map(|(&p, &z)| {
            let f = s.radial_offset(p);
            let g = sub(p, c);
            let u = sub(p, eye);
            let cos = (dot(g, u) / (norm(g) * norm(u)).max(1e-12))
                .abs()
                .max(MIN_COS);
            f / cos / kp.sigma(z).max(1e-5)
        })
        .collect()
}

/// One shape fit: centre (world frame), radius, axis and robust cost.
pub type ShapeFit = ([f64; 3], f64, [f64; 3], f64);

/// Fits `shape` (its centre, radius and axis the start) to one apple's points: centre and
/// scale free, and the axis too when `free_axis` (with `axis_prior` = Some(sd), a Gaussian
/// prior of that many radians on its tilt from the start axis). `None` when the normal
/// equations are singular (too few points) or the fit runs off (centre moved by more than half
/// the radius).
#[allow(clippy::too_many_arguments)]
pub fn fit(
    shape: &Apple,
    points: &[[f64; 3]],
    depths: &[f64],
    eye: [f64; 3],
    kp: &KinectParams,
    free_axis: bool,
    radius_prior: Option<(f64, f64)>,
    axis_prior: Option<f64>,
) -> Option<ShapeFit> {
    if points.len() < 8 {
        return None;
    }
    let n = if free_axis { 6 } else { 4 };
    let (e1, e2) = pomona::synth::vecmath::basis(shape.axis);
    let axis_of = |x: &DVector<f64>| {
        if free_axis {
            normalize(add(shape.axis, add(scale(e1, x[4]), scale(e2, x[5]))))
        } else {
            shape.axis
        }
    };
    let mut x = DVector::<f64>::zeros(n);
    for k in 0..3 {
        x[k] = shape.centre[k];
    }
    x[3] = shape.radius;
    let eval = |x: &DVector<f64>| {
        let mut s = shape.clone();
        s.axis = axis_of(x);
        let mut r = residuals(&s, [x[0], x[1], x[2]], x[3], points, depths, eye, kp);
        if let Some((mean, sd)) = radius_prior {
            r.push((x[3] - mean) / sd);
        }
        if let (true, Some(sd)) = (free_axis, axis_prior) {
            r.push(x[4] / sd);
            r.push(x[5] / sd);
        }
        r
    };
    for _ in 0..30 {
        let r0 = eval(&x);
        let w: Vec<f64> = r0
            .iter()
            .map(|e| {
                if e.abs() <= HUBER {
                    1.0
                } else {
                    HUBER / e.abs()
                }
            })
            .collect();
        // Central-difference Jacobian, one column per unknown.
        let cols: Vec<Vec<f64>> = (0..n)
            .map(|k| {
                let h = if k < 4 { 1e-5 } else { 1e-4 };
                let (mut a, mut b) = (x.clone(), x.clone());
                a[k] += h;
                b[k] -= h;
                eval(&a)
                    .iter()
                    .zip(eval(&b))
                    .map(|(p, m)| (p - m) / (2.0 * h))
                    .collect()
            })
            .collect();
        let mut jtj = DMatrix::<f64>::zeros(n, n);
        let mut jtr = DVector::<f64>::zeros(n);
        for i in 0..r0.len() {
            for a in 0..n {
                jtr[a] += w[i] * cols[a][i] * r0[i];
                for b in 0..n {
                    jtj[(a, b)] += w[i] * cols[a][i] * cols[b][i];
                }
            }
        }
        // A little damping keeps the axis steps bounded on round views.
        for a in 0..n {
            jtj[(a, a)] *= 1.0 + 1e-6;
        }
        let step = jtj.lu().solve(&(-jtr))?;
        x += &step;
        if step.norm() < 1e-8 {
            break;
        }
    }
    let c = [x[0], x[1], x[2]];
    // Robust (Huber) cost at the solution, to choose between starts.
    let cost: f64 = eval(&x)
        .iter()
        .map(|e| {
            let a = e.abs();
            if a <= HUBER {
                0.5 * a * a
            } else {
                HUBER * (a - 0.5 * HUBER)
            }
        })
        .sum();
    (x.iter().all(|v| v.is_finite()) && norm(sub(c, shape.centre)) < 0.5 * shape.radius)
        .then_some((c, x[3], axis_of(&x), cost))
}

/// Axis search with a template: fixed-axis fits (centre and scale free) along `starts` unit
/// directions (both stalk directions matter: cavity and calyx differ), the lowest robust cost
/// kept and refined with the axis free.
pub fn fit_axis_search(
    template: &Apple,
    starts: &[[f64; 3]],
    radius_prior: Option<(f64, f64)>,
    points: &[[f64; 3]],
    depths: &[f64],
    eye: [f64; 3],
    kp: &KinectParams,
) -> Option<ShapeFit> {
    let best = starts
        .iter()
        .filter_map(|&axis| {
            let t = Apple {
                axis,
                ..template.clone()
            };
            fit(&t, points, depths, eye, kp, false, radius_prior, None)
        })
        .min_by(|a, b| a.3.total_cmp(&b.3))?;
    let t = Apple {
        centre: best.0,
        radius: best.1,
        axis: best.2,
        ..template.clone()
    };
    fit(&t, points, depths, eye, kp, true, radius_prior, None).or(Some(best))
}

/// `n` unit directions spread evenly over the sphere (Fibonacci lattice).
pub fn sphere_directions(n: usize) -> Vec<[f64; 3]> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let phi = golden * i as f64;
            [r * phi.cos(), r * phi.sin(), z]
        })
        .collect()
}

/// The generator's Fuji shape at the middle of its parameter ranges (`Apple::random`): the
/// "mean apple" template, with no ribs (they average out) and `shape`'s centre, radius and axis.
pub fn mean_template(shape: &Apple) -> Apple {
    Apple {
        flatten: 0.89,
        cavity_depth: 0.18,
        cavity_width: 0.385,
        calyx_depth: 0.085,
        rib: 0.0,
        taper: 0.025,
        ..shape.clone()
    }
}

/// World-frame displacement `d` expressed in the sensor frame of a pose with rotation rows
/// `rot`.
pub fn to_sensor_dir(rot: &[[f64; 3]; 3], d: [f64; 3]) -> [f64; 3] {
    [dot(rot[0], d), dot(rot[1], d), dot(rot[2], d)]
}

/// `axis` tilted by `angle` radians towards the unit direction at azimuth `phi` about it (the
/// sensitivity rows' perturbed axis).
pub fn tilted(axis: [f64; 3], angle: f64, phi: f64) -> [f64; 3] {
    let (e1, e2) = pomona::synth::vecmath::basis(axis);
    let side = add(scale(e1, phi.cos()), scale(e2, phi.sin()));
    normalize(add(scale(axis, angle.cos()), scale(side, angle.sin())))
}
