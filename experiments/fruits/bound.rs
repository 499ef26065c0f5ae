//! The information bound of the benchmark (`--bound`, issue 7 item 5): for every scored apple,
//! the Cramér–Rao bound ([`pomona::fruit::bound`]) of a perfect sphere (its true centre and
//! nominal radius) seen along the apple's own returned pixel rays, each depth with the
//! simulator's noise σ(z) = σ₁z² along its ray, and beside it what the estimator achieves on
//! exactly that input (the breakdown's `sphere + noise`: the same rays, the sphere's depths plus
//! seeded noise, drawn as the breakdown draws them).
//!
//! Three bounds per apple: no prior (Cramér–Rao); the scan prior the pipeline uses (a Gaussian
//! prior on the radius of sd 5 % of the typical radius, here the scene's median true radius as
//! the breakdown's stand-in for it); the Fuji prior (sd 2.0 mm on r, 85.5 ± 4.0 mm diameter,
//! the generator's own distribution). With a prior, the bound is van Trees' Bayesian bound,
//! which assumes the prior is right on average. The estimator is the fruits `ray-weighted
//! sphere` (RANSAC → geometric LM → sphere refit under the depth-noise model, no spheroid)
//! with the same prior as the bound beside it.
//!
//! A seeded Monte Carlo ([`MC_DRAWS`] fresh noise draws per apple) measures the efficiency
//! more precisely than the one draw per apple of the tables: the no-prior estimator and the
//! plain maximum-likelihood fit (`fruit::bound::fit_depths_ml`, started at the truth) against
//! the no-prior bound.
//!
//! A second report bounds the same apples with the generator's own surface
//! ([`pomona::fruit::shape_bound`]): its true shape and axis known, the axis unknown with the
//! gravity prior (the generator's distribution of axes about up, measured on every apple of the
//! scenes), the shape unknown with smooth stand-ins for the generator's uniform shape priors,
//! and both; each with the three size priors. Beside it, the default estimator (spheroid, up
//! from the pose, the same size prior) on each apple's own returned points (the ground-truth
//! points path), and a verdict per condition against the 3 mm target.
//!
//! The scoring is the main tables' (`is_scored`, `condition_rows`, `in_range` of main.rs); the
//! depth bins are the breakdown's ([`crate::breakdown::BINS`], by the distance to the centre).

use crate::breakdown::{BINS, estimate};
use anyhow::Result;
use nalgebra::{Matrix2, SMatrix};
use pomona::fruit::bound::{BoundParams, SphereBound, fit_depths_ml, sphere_bound};
use pomona::fruit::shape_bound::{
    GENERATOR_RANGES, MapPrior, N_PARAMS, ShapePrior, ShapePriorKind, ShapedFruit, Unknowns,
    fit_shape_map, generator_shape_sd, shape_bound, shape_information,
};
use pomona::fruit::{LocateParams, SizePrior, Sphere};
use pomona::synth::OrchardScene;
use pomona::synth::vecmath::{dot, gauss, norm, scale, sub};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::fmt::Write as _;

/// The bound variants, in table order: name, and the prior kind.
const PRIORS: [&str; 3] = [
    "none (Cramér–Rao)",
    "scan prior (sd 5 % of r)",
    "Fuji prior (sd 2.0 mm on r)",
];

/// Rays beyond this incidence (degrees) are left out of the diagnostic "limb-free" bound: the
/// unit test of `fruit::bound` measured the bound attained within 2–5 % in variance without
/// them, and optimistic by 14 % (with the simulator's grazing dropout) to 24–28 % (without)
/// with them, on a whole disc at 1.5 m.
const LIMB_DEG: f64 = 80.0;

/// One bound's figures (mm).
#[derive(Clone, Copy)]
struct B {
    mean_norm: f64,
    rms: f64,
    radius_sd: f64,
}

impl B {
    fn of(b: &SphereBound) -> B {
        B {
            mean_norm: b.position_mean_norm * 1e3,
            rms: b.position_rms * 1e3,
            radius_sd: b.radius_sd * 1e3,
        }
    }
}

/// One scored apple.
#[derive(Clone)]
struct AppleBound {
    /// True centre depth z (m), the main tables' depth rule.
    depth: f64,
    /// Distance to the true centre (m), the breakdown's bins.
    distance: f64,
    rows: [usize; 2],
    rays: usize,
    /// Per prior: the bound from all the rays, and from the rays up to [`LIMB_DEG`].
    bound: [Option<B>; 3],
    bound_no_limb: [Option<B>; 3],
    /// Relative change of the no-prior RMS bound when the variance's own dependence on the
    /// sphere is counted (`BoundParams::variance_information`).
    variance_rel: Option<f64>,
    /// Per prior: the estimator's (position, |radius|) error (mm) on `sphere + noise`, when it
    /// found the apple (a centre within r/2).
    est: [Option<(f64, f64)>; 3],
    /// The seeded Monte Carlo of [`MC_DRAWS`] noise draws (no prior).
    mc: Option<Mc>,
    /// The generator-shape bound's inputs and the estimators on the apple's own points.
    shape: ShapeApple,
}

/// One apple's inputs to the bound with its shape and axis unknown ([`shape_bound`]), and
/// what the estimators achieve on its ground-truth points.
#[derive(Clone)]
struct ShapeApple {
    /// Its information J (`fruit::shape_bound`'s 13 parameters) along its rays.
    info: SMatrix<f64, N_PARAMS, N_PARAMS>,
    /// Rays that met the generator's surface, and rays that did not (or grazed it).
    rays: usize,
    skipped: usize,
    /// True nominal radius (m).
    radius: f64,
    /// ∂u/∂(α, β): the world tilt chart u of the axis (rotation vector from up, world x and y
    /// components, rad) against the fruit's axis rotations, by central differences.
    chart: Matrix2<f64>,
    /// The radius prior sd of each size prior (as the sphere bound's).
    radius_sd: [Option<f64>; 3],
    /// Per size prior: the default estimator's position error (mm) on the apple's own returned
    /// points (the ground-truth points path), when it found it (a centre within r/2).
    gt: [Option<f64>; 3],
    /// The Monte Carlo of the shape bound, on every [`SHAPE_MC_EVERY`]-th apple.
    mc: Option<ShapeMc>,
}

/// Every how many apples (by instance id) the shape bound's Monte Carlo runs.
const SHAPE_MC_EVERY: i32 = 4;
/// Noise draws per apple of the shape bound's Monte Carlo.
const SHAPE_MC_DRAWS: usize = 3;

/// One apple's Monte Carlo of the shape bound: [`SHAPE_MC_DRAWS`] fresh noise draws on the
/// generator's true surface along its rays, fitted by `fruit::shape_bound::fit_shape_map` from
/// the truth: (a) the maximum-likelihood fit of centre and radius on the known shape, (c) the
/// maximum a posteriori fit of all 13 parameters with the Fuji, gravity and Gaussian shape
/// priors (centred on the generator's means and up).
#[derive(Clone, Copy)]
struct ShapeMc {
    /// The gravity prior's sd (rad) the fit (c) used (the tilts measured so far).
    axis_sd: f64,
    /// Σ ‖e‖ and Σ ‖e‖² (mm, mm²) over the draws of fit (a), then of fit (c); draws fitted.
    sums: [(f64, f64, usize); 2],
}

/// Draws of the per-apple Monte Carlo: fresh `sphere + noise` views of the same rays, each fitted
/// by the no-prior estimator and by the maximum-likelihood fit started at the truth.
const MC_DRAWS: usize = 50;

/// Sums of position errors (mm) over Monte Carlo fits.
#[derive(Default, Clone, Copy)]
struct Sums {
    n: usize,
    norm: f64,
    sq: f64,
    /// Σ |radius error| (mm).
    radius: f64,
}

impl Sums {
    fn add(&mut self, e: f64, radius: f64) {
        self.n += 1;
        self.norm += e;
        self.sq += e * e;
        self.radius += radius.abs();
    }
}

/// One apple's Monte Carlo against its (no-prior) bound.
#[derive(Default, Clone, Copy)]
struct Mc {
    /// The bound's mean ‖e‖ (mm) and tr J⁻¹[c, c] (mm²).
    bound_mean_norm: f64,
    bound_trace: f64,
    /// The bound's radius mean |error| √(2/π)·sd (mm).
    bound_radius: f64,
    /// The estimator's and the maximum-likelihood fit's errors.
    est: Sums,
    ml: Sums,
}

/// The bounds of every scored apple over the scenes.
#[derive(Default)]
pub struct Bounds {
    apples: Vec<AppleBound>,
    /// The scenes' depth noise at 1 m (m).
    noise_at_1m: f64,
    /// The tilt u (world rotation vector from up to the axis, x and y, rad) of every apple the
    /// generator made in the scenes (their trees and neighbours, seen or not).
    tilts: Vec<[f64; 2]>,
}

/// The tilt chart u(a) of a world axis a: the rotation vector from up (world z) to a, its
/// x and y components (θ/sin θ)·(−a_y, a_x), θ the angle from up.
fn tilt(a: [f64; 3]) -> [f64; 2] {
    let s = a[0].hypot(a[1]);
    let theta = s.atan2(a[2]);
    let k = if s > 1e-12 { theta / s } else { 1.0 };
    [-a[1] * k, a[0] * k]
}

/// A group of apples' means.
#[derive(Default)]
struct Agg {
    apples: usize,
    bounded: usize,
    mean_norm: f64,
    rms: f64,
    radius_sd: f64,
    over_3: usize,
    radius_over: usize,
    no_limb: f64,
    no_limb_n: usize,
    found: usize,
    est_pos: f64,
    est_rad: f64,
    /// Sums over the apples with both a bound and a found estimate: bound, achieved (position),
    /// bound, achieved (radius, E|e| = √(2/π)·sd for the bound).
    pair: [f64; 4],
}

/// E|e| of a zero-mean Gaussian of standard deviation 1: √(2/π).
const HALF_NORMAL: f64 = 0.797_884_560_802_865_4;

fn aggregate<'a>(apples: impl Iterator<Item = &'a AppleBound>, k: usize) -> Agg {
    let mut g = Agg::default();
    for a in apples {
        g.apples += 1;
        if let Some(b) = a.bound[k] {
            g.bounded += 1;
            g.mean_norm += b.mean_norm;
            g.rms += b.rms;
            g.radius_sd += b.radius_sd;
            g.over_3 += usize::from(b.mean_norm > 3.0);
            g.radius_over += usize::from(HALF_NORMAL * b.radius_sd > 1.5);
        }
        if let Some(b) = a.bound_no_limb[k] {
            g.no_limb += b.mean_norm;
            g.no_limb_n += 1;
        }
        if let Some((p, r)) = a.est[k] {
            g.found += 1;
            g.est_pos += p;
            g.est_rad += r;
            if let Some(b) = a.bound[k] {
                g.pair[0] += b.mean_norm;
                g.pair[1] += p;
                g.pair[2] += HALF_NORMAL * b.radius_sd;
                g.pair[3] += r;
            }
        }
    }
    g
}

impl Agg {
    fn bound_mean(&self) -> f64 {
        self.mean_norm / self.bounded.max(1) as f64
    }
    fn radius_mean_abs(&self) -> f64 {
        HALF_NORMAL * self.radius_sd / self.bounded.max(1) as f64
    }
    /// One Markdown row after the `label` cells.
    fn row(&self, o: &mut String, label: &str) {
        let nb = self.bounded.max(1) as f64;
        let nf = self.found.max(1) as f64;
        let _ = writeln!(
            o,
            "| {label} | {} ({} bounded) | {:.2} | {:.2} | {:.2} / {:.2} | {:.1} % | {:.1} % | {:.2} | {:.1} % ({}/{}) | {:.2} | {:.2} | {:.2} | {:.2} |",
            self.apples,
            self.bounded,
            self.mean_norm / nb,
            self.rms / nb,
            self.radius_sd / nb,
            self.radius_mean_abs(),
            100.0 * self.over_3 as f64 / nb,
            100.0 * self.radius_over as f64 / nb,
            self.no_limb / self.no_limb_n.max(1) as f64,
            100.0 * self.found as f64 / self.apples.max(1) as f64,
            self.found,
            self.apples,
            self.est_pos / nf,
            self.est_rad / nf,
            self.pair[0] / self.pair[1].max(f64::MIN_POSITIVE),
            self.pair[2] / self.pair[3].max(f64::MIN_POSITIVE),
        );
    }
}

const HEADER: &str = "| prior | apples | bound: mean ‖e‖ (mm) | bound: RMS (mm) | bound: radius sd / mean abs (mm) | apples with mean ‖e‖ bound > 3 mm | apples with radius mean-abs bound > 1.5 mm | bound without rays > 80° incidence: mean ‖e‖ (mm) | estimator found | estimator position mean (mm) | estimator radius abs mean (mm) | efficiency, position (bound / achieved) | efficiency, radius (bound / achieved) |";

/// One Markdown row of the Monte Carlo table over `apples`.
fn mc_row<'a>(o: &mut String, label: &str, apples: impl Iterator<Item = &'a AppleBound>) {
    // [bound mean‖e‖, est mean‖e‖, bound tr, est mse] over apples the estimator found at least
    // once, the same for the ML fit; fits tried and found.
    // …, bound radius mean |e|, achieved radius mean |e|.
    let (mut e, mut m) = ([0.0; 6], [0.0; 6]);
    let (mut n, mut tried, mut found) = (0usize, 0usize, [0usize; 2]);
    for mc in apples.filter_map(|a| a.mc) {
        n += 1;
        tried += MC_DRAWS;
        for (acc, s, k) in [(&mut e, mc.est, 0), (&mut m, mc.ml, 1)] {
            found[k] += s.n;
            if s.n > 0 {
                let nf = s.n as f64;
                acc[0] += mc.bound_mean_norm;
                acc[1] += s.norm / nf;
                acc[2] += mc.bound_trace;
                acc[3] += s.sq / nf;
                acc[4] += mc.bound_radius;
                acc[5] += s.radius / nf;
            }
        }
    }
    let pct = |k: usize| 100.0 * found[k] as f64 / tried.max(1) as f64;
    let _ = writeln!(
        o,
        "| {label} | {n} | {:.2} | {:.2} ({:.1} % found) | {:.2} ({:.1} % found) | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} | {:.2} | {:.3} | {:.3} |",
        e[0] / n.max(1) as f64,
        e[1] / n.max(1) as f64,
        pct(0),
        m[1] / n.max(1) as f64,
        pct(1),
        e[0] / e[1].max(f64::MIN_POSITIVE),
        m[0] / m[1].max(f64::MIN_POSITIVE),
        e[2] / e[3].max(f64::MIN_POSITIVE),
        m[2] / m[3].max(f64::MIN_POSITIVE),
        e[4] / n.max(1) as f64,
        e[5] / n.max(1) as f64,
        m[5] / n.max(1) as f64,
        e[4] / e[5].max(f64::MIN_POSITIVE),
        m[4] / m[5].max(f64::MIN_POSITIVE),
    );
}

const MC_HEADER: &str = "| apples | bound: mean ‖e‖ (mm) | estimator: mean ‖e‖ (mm) | ML fit from the truth: mean ‖e‖ (mm) | estimator efficiency, Σ bound mean ‖e‖ / Σ achieved | ML efficiency, the same | estimator, Σ tr J⁻¹ / Σ mean ‖e‖² | ML, the same | bound: radius mean abs (mm) | estimator: radius mean abs (mm) | ML: radius mean abs (mm) | estimator radius efficiency | ML radius efficiency |";

/// The bounds with the generator's shape ([`shape_bound`]), in table order: name, unknowns,
/// shape prior (when the shape is unknown). The axis prior (gravity) applies whenever the axis
/// is unknown.
const SHAPE_ROWS: [(&str, Unknowns, Option<ShapePriorKind>); 5] = [
    ("(a) true shape and axis known", Unknowns::Pose, None),
    (
        "(a′) axis known, shape unknown (Gaussian shape prior)",
        Unknowns::PoseShape,
        Some(ShapePriorKind::Gaussian),
    ),
    (
        "(b) shape known, axis unknown (gravity prior)",
        Unknowns::PoseAxis,
        None,
    ),
    (
        "(c) shape and axis unknown (Gaussian shape prior)",
        Unknowns::All,
        Some(ShapePriorKind::Gaussian),
    ),
    (
        "(c′) shape and axis unknown (Beta(3, 3) shape prior)",
        Unknowns::All,
        Some(ShapePriorKind::Beta33),
    ),
];

/// The row of [`SHAPE_ROWS`] the verdict reads: shape and axis unknown, Gaussian shape prior.
const VERDICT_ROW: usize = 3;

/// One apple's shape bounds (mm, and the axis RMS in degrees), per [`SHAPE_ROWS`] row and size
/// prior; `axis_sd` the gravity prior's sd (rad) of the world tilt u's x and y components.
type ShapeCell = Option<(f64, f64, Option<f64>)>;

fn shape_bounds(a: &AppleBound, axis_sd: [f64; 2]) -> [[ShapeCell; 3]; 5] {
    let sh = &a.shape;
    let w = Matrix2::new(
        1.0 / (axis_sd[0] * axis_sd[0]),
        0.0,
        0.0,
        1.0 / (axis_sd[1] * axis_sd[1]),
    );
    let axis_information = sh.chart.transpose() * w * sh.chart;
    SHAPE_ROWS.map(|(_, unknowns, kind)| {
        sh.radius_sd.map(|radius_sd| {
            let prior = ShapePrior {
                radius_sd,
                axis_information: Some(axis_information),
                shape_sd: kind.map(generator_shape_sd),
            };
            shape_bound(&sh.info, &prior.information(), unknowns, sh.radius).map(|b| {
                (
                    b.position_mean_norm * 1e3,
                    b.position_rms * 1e3,
                    b.axis_rms.map(f64::to_degrees),
                )
            })
        })
    })
}

/// Sums of one group's shape bounds for one row and size prior.
#[derive(Default, Clone, Copy)]
struct ShapeSums {
    bounded: usize,
    mean_norm: f64,
    rms: f64,
    over_3: usize,
}

/// Sums of one group's shape bounds for one row: per size prior, and Σ axis RMS (degrees)
/// with its count for the Fuji prior.
#[derive(Default)]
struct ShapeAgg {
    n: usize,
    k: [ShapeSums; 3],
    axis: (usize, f64),
}

impl ShapeAgg {
    fn add(&mut self, cells: &[ShapeCell; 3]) {
        self.n += 1;
        for (acc, c) in self.k.iter_mut().zip(cells) {
            if let Some((m, r, _)) = c {
                acc.bounded += 1;
                acc.mean_norm += m;
                acc.rms += r;
                acc.over_3 += usize::from(*m > 3.0);
            }
        }
        if let Some((_, _, Some(ax))) = cells[2] {
            self.axis.0 += 1;
            self.axis.1 += ax;
        }
    }
    fn mean(&self, k: usize) -> f64 {
        self.k[k].mean_norm / self.k[k].bounded.max(1) as f64
    }
    fn over_3(&self, k: usize) -> f64 {
        100.0 * self.k[k].over_3 as f64 / self.k[k].bounded.max(1) as f64
    }
    fn row(&self, o: &mut String, label: &str) {
        let f =
            |g: &dyn Fn(&ShapeSums) -> String| self.k.iter().map(g).collect::<Vec<_>>().join(" / ");
        let _ = writeln!(
            o,
            "| {label} | {} ({}) | {} | {} | {} | {} |",
            self.n,
            f(&|c| c.bounded.to_string()),
            f(&|c| format!("{:.2}", c.mean_norm / c.bounded.max(1) as f64)),
            f(&|c| format!("{:.2}", c.rms / c.bounded.max(1) as f64)),
            f(&|c| format!("{:.1} %", 100.0 * c.over_3 as f64 / c.bounded.max(1) as f64)),
            if self.axis.0 > 0 {
                format!("{:.1}", self.axis.1 / self.axis.0 as f64)
            } else {
                "–".into()
            },
        );
    }
}

impl Bounds {
    /// Adds one scene's scored apples (the main tables' rules, any depth).
    pub fn add_scene(&mut self, scene: &OrchardScene, min_points: usize) {
        let Some(ap) = crate::breakdown::ApplePixels::of(scene) else {
            return;
        };
        let (by, typical) = (&ap.by, ap.typical);
        let kp = &scene.truth.sensor.params;
        self.noise_at_1m = kp.noise_at_1m;
        let lighting = scene.truth.sensor.light.lighting;
        // The breakdown's noise stream and order, so the `sphere + noise` points of its first
        // scenes are the same points.
        let view_seed = scene.truth.generator.view_seed;
        let mut rng = ChaCha8Rng::seed_from_u64(view_seed ^ 0xb7ea_c0de);
        let base = LocateParams {
            spheroid: None,
            ..LocateParams::default()
        };
        let fuji = SizePrior::fuji();
        let estimators = [
            base,
            LocateParams {
                size_prior: Some(SizePrior::new(2.0 * typical, 0.05 * 2.0 * typical)),
                ..base
            },
            LocateParams {
                size_prior: Some(fuji),
                ..base
            },
        ];
        let prior_sd = [None, Some(0.05 * typical), Some(fuji.radius().1)];
        let sigma = |t: f64| kp.sigma(t);
        self.tilts.extend(scene.apples.iter().map(|a| tilt(a.axis)));
        // The gravity prior's sd for the Monte Carlo's fit (c): the tilts measured so far.
        let mc_axis_sd = {
            let n = self.tilts.len().max(1) as f64;
            (self
                .tilts
                .iter()
                .map(|u| u[0] * u[0] + u[1] * u[1])
                .sum::<f64>()
                / (2.0 * n))
                .sqrt()
        };
        let up = crate::breakdown::sensor_up(scene);
        let shape_sd = generator_shape_sd(ShapePriorKind::Gaussian);
        let mid = |i: usize| 0.5 * (GENERATOR_RANGES[i].1 + GENERATOR_RANGES[i].2);
        let map_prior = MapPrior {
            radius: Some(fuji.radius()),
            axis: Some((up, mc_axis_sd)),
            shape: Some(([mid(0), mid(1), mid(2), mid(3), 0.0, 0.0, mid(5)], shape_sd)),
        };
        // The estimators of the ground-truth points path (main.rs's defaults: spheroid on, up
        // from the camera pose), with each size prior.
        let pose = &scene.truth.sensor.pose;
        let with_size = |size_prior| crate::default_params_with_size(scene, size_prior);
        let gt_estimators = [
            with_size(None),
            with_size(Some(SizePrior::new(2.0 * typical, 0.05 * 2.0 * typical))),
            with_size(Some(fuji)),
        ];
        let mut jobs = Vec::new();
        for a in &scene.truth.apples {
            if !crate::is_scored(a, min_points) {
                continue;
            }
            let Some(idx) = by.get(&a.instance) else {
                continue;
            };
            let truth = crate::truth_sphere(a);
            let dirs = ap.rays(idx);
            let noisy: Vec<[f64; 3]> = dirs
                .iter()
                .filter_map(|&d| {
                    pomona::fruit::bound::front_intersection([0.0; 3], d, &truth)
                        .map(|t| scale(d, t + kp.sigma(t) * gauss(&mut rng)))
                })
                .collect();
            let Some(apple) = scene.apples.get(a.instance as usize) else {
                continue;
            };
            let own: Vec<[f64; 3]> = idx.iter().map(|&i| scene.cloud.positions[i]).collect();
            jobs.push((a, truth, dirs, noisy, apple, own));
        }
        let done: Vec<AppleBound> = jobs
            .par_iter()
            .map(|(a, truth, dirs, noisy, apple, own)| {
                let shaped = ShapedFruit::in_sensor_frame(apple, pose);
                let si = shape_information([0.0; 3], dirs, &shaped, sigma);
                let h = 1e-6;
                let u = |al: f64, be: f64| tilt(pose.to_world_dir(shaped.rotated(al, be).axis));
                let (ap, am, bp, bm) = (u(h, 0.0), u(-h, 0.0), u(0.0, h), u(0.0, -h));
                let chart = Matrix2::new(
                    (ap[0] - am[0]) / (2.0 * h),
                    (bp[0] - bm[0]) / (2.0 * h),
                    (ap[1] - am[1]) / (2.0 * h),
                    (bp[1] - bm[1]) / (2.0 * h),
                );
                let gt = std::array::from_fn(|k| {
                    estimate(own, truth, &gt_estimators[k]).map(|s| s.center_distance(truth) * 1e3)
                });
                let mc = (a.instance % SHAPE_MC_EVERY == 0).then(|| {
                    let mut rng = ChaCha8Rng::seed_from_u64(
                        view_seed ^ (0x5ba9_e000 << 16) ^ a.instance as u64,
                    );
                    let hit: Vec<([f64; 3], f64)> = dirs
                        .iter()
                        .filter_map(|&d| shaped.front_intersection([0.0; 3], d).map(|t| (d, t)))
                        .collect();
                    let hd: Vec<[f64; 3]> = hit.iter().map(|h| h.0).collect();
                    let mut sums = [(0.0, 0.0, 0usize); 2];
                    for _ in 0..SHAPE_MC_DRAWS {
                        let z: Vec<f64> = hit
                            .iter()
                            .map(|&(_, t)| t + kp.sigma(t) * gauss(&mut rng))
                            .collect();
                        let fits = [
                            (MapPrior::default(), Unknowns::Pose),
                            (map_prior, Unknowns::All),
                        ];
                        for (acc, (prior, unknowns)) in sums.iter_mut().zip(fits) {
                            if let Some(f) =
                                fit_shape_map([0.0; 3], &hd, &z, sigma, &shaped, &prior, unknowns)
                            {
                                let e = norm(sub(f.centre, shaped.centre)) * 1e3;
                                acc.0 += e;
                                acc.1 += e * e;
                                acc.2 += 1;
                            }
                        }
                    }
                    ShapeMc {
                        axis_sd: mc_axis_sd,
                        sums,
                    }
                });
                let shape = ShapeApple {
                    info: si.information,
                    rays: si.rays,
                    skipped: si.skipped,
                    radius: a.radius,
                    chart,
                    radius_sd: prior_sd,
                    gt,
                    mc,
                };
                let bound_of = |dirs: &[[f64; 3]], sd: Option<f64>, var: bool| {
                    sphere_bound(
                        [0.0; 3],
                        dirs,
                        truth,
                        sigma,
                        &BoundParams {
                            radius_prior_sd: sd,
                            variance_information: var,
                        },
                    )
                };
                let no_limb: Vec<[f64; 3]> = dirs
                    .iter()
                    .copied()
                    .filter(|&d| incidence_deg(d, truth).is_some_and(|i| i <= LIMB_DEG))
                    .collect();
                let plain = bound_of(dirs, None, false);
                let variance_rel = plain.as_ref().and_then(|p| {
                    bound_of(dirs, None, true).map(|v| 1.0 - v.position_rms / p.position_rms)
                });
                let bound = prior_sd.map(|sd| bound_of(dirs, sd, false).as_ref().map(B::of));
                let bound_no_limb =
                    prior_sd.map(|sd| bound_of(&no_limb, sd, false).as_ref().map(B::of));
                let est = std::array::from_fn(|k| {
                    (noisy.len() >= 5)
                        .then(|| estimate(noisy, truth, &estimators[k]))
                        .flatten()
                        .map(|s: Sphere| {
                            (
                                s.center_distance(truth) * 1e3,
                                (s.radius - truth.radius).abs() * 1e3,
                            )
                        })
                });
                let mc = plain.as_ref().map(|p| {
                    let mut rng =
                        ChaCha8Rng::seed_from_u64(view_seed ^ (0x6d63 << 32) ^ a.instance as u64);
                    let hit: Vec<([f64; 3], f64)> = dirs
                        .iter()
                        .filter_map(|&d| {
                            pomona::fruit::bound::front_intersection([0.0; 3], d, truth)
                                .map(|t| (d, t))
                        })
                        .collect();
                    let hit_dirs: Vec<[f64; 3]> = hit.iter().map(|h| h.0).collect();
                    let mut m = Mc {
                        bound_mean_norm: p.position_mean_norm * 1e3,
                        bound_trace: p.position_rms.powi(2) * 1e6,
                        bound_radius: HALF_NORMAL * p.radius_sd * 1e3,
                        ..Mc::default()
                    };
                    for _ in 0..MC_DRAWS {
                        let z: Vec<f64> = hit
                            .iter()
                            .map(|&(_, t)| t + kp.sigma(t) * gauss(&mut rng))
                            .collect();
                        let pts: Vec<[f64; 3]> =
                            hit.iter().zip(&z).map(|(h, &z)| scale(h.0, z)).collect();
                        let err = |s: Sphere| {
                            (
                                norm(sub(s.center, truth.center)) * 1e3,
                                (s.radius - truth.radius) * 1e3,
                            )
                        };
                        if let Some(s) = estimate(&pts, truth, &estimators[0]) {
                            let (e, r) = err(s);
                            m.est.add(e, r);
                        }
                        if let Some(s) = fit_depths_ml([0.0; 3], &hit_dirs, &z, sigma, truth)
                            .filter(|s| s.center_distance(truth) < 0.5 * truth.radius)
                        {
                            let (e, r) = err(s);
                            m.ml.add(e, r);
                        }
                    }
                    m
                });
                AppleBound {
                    depth: a.centre[2],
                    distance: norm(a.centre),
                    rows: crate::condition_rows(lighting, a.blocked),
                    rays: plain.as_ref().map_or(0, |p| p.rays),
                    bound,
                    bound_no_limb,
                    variance_rel,
                    est,
                    mc,
                    shape,
                }
            })
            .collect();
        self.apples.extend(done);
    }

    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        let mut o = String::new();
        let near: Vec<&AppleBound> = self
            .apples
            .iter()
            .filter(|a| crate::in_range(a.depth))
            .collect();
        let _ = writeln!(
            o,
            "**Apples with centre depth {}–{} m** (the issue's range), by Mai's conditions (an apple counts in its view's lighting row and in one occlusion row):\n",
            crate::DEPTH_RANGE[0],
            crate::DEPTH_RANGE[1]
        );
        let _ = writeln!(o, "| condition |{}", &HEADER[1..]);
        let _ = writeln!(
            o,
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        );
        for (row, (name, ..)) in crate::MAI.iter().enumerate() {
            for (k, prior) in PRIORS.iter().enumerate() {
                aggregate(near.iter().copied().filter(|a| a.rows.contains(&row)), k)
                    .row(&mut o, &format!("{name} | {prior}"));
            }
        }
        let _ = writeln!(
            o,
            "\n**Verdict per condition** (apples in 0.8–2 m; targets: mean position error ≤ 3 mm, mean radius error ≤ 1.5 mm; \"above the bound\" means the bound leaves room for the target, \"below\" that no estimator of the kind the bound covers can meet it):\n"
        );
        for (row, (name, ..)) in crate::MAI.iter().enumerate() {
            let parts: Vec<String> = PRIORS
                .iter()
                .enumerate()
                .map(|(k, prior)| {
                    let g = aggregate(near.iter().copied().filter(|a| a.rows.contains(&row)), k);
                    let (p, r) = (g.bound_mean(), g.radius_mean_abs());
                    format!(
                        "{prior}: position bound {p:.2} mm, 3 mm target {} it; radius bound {r:.2} mm, 1.5 mm target {} it",
                        if p <= 3.0 { "above" } else { "below" },
                        if r <= 1.5 { "above" } else { "below" },
                    )
                })
                .collect();
            let _ = writeln!(o, "- {name}: {}.", parts.join("; "));
        }
        let _ = writeln!(
            o,
            "\n**By the breakdown's depth bins** (distance to the true centre, m; every scored apple, any depth):\n"
        );
        let _ = writeln!(o, "| distance (m) |{}", &HEADER[1..]);
        let _ = writeln!(
            o,
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        );
        for (k, prior) in PRIORS.iter().enumerate() {
            for b in BINS {
                aggregate(
                    self.apples
                        .iter()
                        .filter(|a| a.distance >= b.0 && a.distance < b.1),
                    k,
                )
                .row(&mut o, &format!("{:.1}–{:.1} | {prior}", b.0, b.1.min(3.0)));
            }
            aggregate(self.apples.iter(), k).row(&mut o, &format!("all | {prior}"));
        }
        let _ = writeln!(
            o,
            "\n**Seeded Monte Carlo, no prior** ({MC_DRAWS} fresh `sphere + noise` draws per apple, the same rays): the estimator above (no prior) and the plain maximum-likelihood fit of `fruit::bound::fit_depths_ml` (σ known, started at the truth: it reads the truth for its start only), both scored as found when within r/2; per apple the mean over its draws, then the sums over apples. Efficiency 1 = the bound attained; below 1, the estimator's error exceeds the bound. Above 1 is possible: the r/2 rule drops the worst draws, and neither fit is exactly unbiased (the estimator's robust weights and radius bounds, the ML fit's continuation of the rays that miss), while the bound binds unbiased estimators only.\n"
        );
        let _ = writeln!(o, "| group {MC_HEADER}");
        let _ = writeln!(
            o,
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        );
        for (row, (name, ..)) in crate::MAI.iter().enumerate() {
            mc_row(
                &mut o,
                &format!("{name}, 0.8–2 m"),
                near.iter().copied().filter(|a| a.rows.contains(&row)),
            );
        }
        for b in BINS {
            mc_row(
                &mut o,
                &format!("distance {:.1}–{:.1} m, any depth", b.0, b.1.min(3.0)),
                self.apples
                    .iter()
                    .filter(|a| a.distance >= b.0 && a.distance < b.1),
            );
        }
        mc_row(&mut o, "all scored apples", self.apples.iter());
        let rel: Vec<f64> = self.apples.iter().filter_map(|a| a.variance_rel).collect();
        let max_rel = rel.iter().copied().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut rays: Vec<usize> = self.apples.iter().map(|a| a.rays).collect();
        rays.sort_unstable();
        let _ = writeln!(
            o,
            "\nRays per apple (returned pixels that meet the true sphere): median {}, range {}–{}. \
             Counting the variance's own dependence on the sphere (σ_i = σ(t_i) moves with it) changes \
             the no-prior RMS bound by at most {:.1e} relative over the {} apples.",
            rays.get(rays.len() / 2).copied().unwrap_or(0),
            rays.first().copied().unwrap_or(0),
            rays.last().copied().unwrap_or(0),
            max_rel,
            rel.len()
        );
        o.push_str(&self.shape_markdown(&near));
        o
    }

    /// The second report: the bound with the generator's shape and axis unknown.
    fn shape_markdown(&self, near: &[&AppleBound]) -> String {
        let mut o = String::new();
        let n = self.tilts.len().max(1) as f64;
        let mean = [0, 1].map(|k| self.tilts.iter().map(|u| u[k]).sum::<f64>() / n);
        let axis_sd =
            [0, 1].map(|k| (self.tilts.iter().map(|u| u[k] * u[k]).sum::<f64>() / n).sqrt());
        let mut angles: Vec<f64> = self
            .tilts
            .iter()
            .map(|u| u[0].hypot(u[1]).to_degrees())
            .collect();
        angles.sort_by(f64::total_cmp);
        let down = angles.iter().filter(|&&a| a > 90.0).count();
        let g = generator_shape_sd(ShapePriorKind::Gaussian);
        let b = generator_shape_sd(ShapePriorKind::Beta33);
        let fmt = |v: &[f64; 7]| {
            v.iter()
                .map(|x| format!("{x:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let _ = writeln!(
            o,
            "\n# The bound with the apple's shape and axis unknown\n\n\
             The same apples and rays, now with the generator's own surface (`synth::apple::Apple::radius_at`: \
             flattened poles, stalk cavity, calyx basin, five ribs, taper) instead of a sphere: \
             `pomona::fruit::shape_bound` intersects each ray with the apple's true surface and differentiates the \
             hit implicitly in 13 parameters ψ: centre (3), nominal radius, the axis's two tangent-plane rotations \
             about the true axis, and the shape (flatten, cavity depth and width, calyx depth, the ribs as \
             (ρ cos ϕ, ρ sin ϕ), taper; the calyx width is fixed in the generator). Noise σ(z) as above. \
             The bound is van Trees' (J + J_P)⁻¹ over the unknowns of each row, the others known, with the \
             information evaluated at each apple's true ψ (as the sphere bound's prior rows).\n\n\
             **Priors** (the generator's own distributions, so these bounds assume the estimator knows them):\n\
             - size: none / the scan prior (sd 5 % of r) / the Fuji prior (sd 2.0 mm on r), as above;\n\
             - axis (the gravity cue): the generator's distribution of the axis about up, measured on all {} apples \
             it made in these scenes (trees and neighbours, seen or not): tilt chart u = rotation vector from up \
             (world x, y), mean ({:.1}°, {:.1}°), RMS ({:.1}°, {:.1}°) per axis; median tilt {:.1}°, {} apples \
             ({:.1} %) stalk-down (> 90°). The prior is a Gaussian in u with those RMS about up, mapped to each \
             apple's (α, β) by the chart's Jacobian (which overstates it for the few stalk-down apples, where \
             the chart is stretched);\n\
             - shape: van Trees needs a smooth prior density vanishing at its support's ends, and the generator \
             draws its shape parameters uniformly (infinite information: with it van Trees says only \"shape \
             known\", rows (a) and (b)). So the rows with the shape unknown bound a nearby problem: each uniform \
             range [a, b] replaced by a Gaussian of the same sd (b − a)/√12 (sds {}; order flatten, cavity \
             depth, cavity width, calyx depth, ρ_a, ρ_b, taper; the ribs' components by their second moment) or by \
             a Beta(3, 3) on the same range, information 40/(b − a)² (as sds {}; ribs unchanged).\n",
            self.tilts.len(),
            mean[0].to_degrees(),
            mean[1].to_degrees(),
            axis_sd[0].to_degrees(),
            axis_sd[1].to_degrees(),
            angles.get(angles.len() / 2).copied().unwrap_or(0.0),
            down,
            100.0 * down as f64 / n,
            fmt(&g),
            fmt(&b),
        );
        let cells: Vec<[[ShapeCell; 3]; 5]> =
            near.iter().map(|a| shape_bounds(a, axis_sd)).collect();
        let _ = writeln!(
            o,
            "**Apples with centre depth {}–{} m**, by Mai's conditions; each cell none / scan / Fuji size prior:\n",
            crate::DEPTH_RANGE[0],
            crate::DEPTH_RANGE[1]
        );
        let _ = writeln!(
            o,
            "| condition | bound | apples (bounded) | mean ‖e‖ bound (mm) | RMS bound (mm) | apples with mean ‖e‖ bound > 3 mm | axis RMS bound, Fuji prior (deg) |\n|---|---|---|---|---|---|---|"
        );
        for (row, (name, ..)) in crate::MAI.iter().enumerate() {
            let group: Vec<usize> = (0..near.len())
                .filter(|&i| near[i].rows.contains(&row))
                .collect();
            // The sphere bound of the table above, on the same apples.
            let mut sphere = ShapeAgg::default();
            for &i in &group {
                sphere.add(&near[i].bound.map(|b| b.map(|b| (b.mean_norm, b.rms, None))));
            }
            sphere.row(
                &mut o,
                &format!("{name} | perfect sphere (the table above)"),
            );
            for (v, (label, ..)) in SHAPE_ROWS.iter().enumerate() {
                let mut agg = ShapeAgg::default();
                for &i in &group {
                    agg.add(&cells[i][v]);
                }
                agg.row(&mut o, &format!("{name} | {label}"));
            }
        }
        let _ = writeln!(
            o,
            "\n**Achieved on the same apples** (the ground-truth points path: each apple's own returned points, \
             the real shape and noise, fitted alone by `locate_fruits` with main.rs's defaults: spheroid, up from \
             the camera pose, the same size prior; found = centre within r/2), beside bound (c) on the apples it \
             found; each cell none / scan / Fuji size prior. The model path's numbers are in fruits.md.\n\n\
             | condition | apples | found | achieved mean ‖e‖ (mm) | bound (c) on the found apples (mm) | achieved − bound (mm) |\n|---|---|---|---|---|---|"
        );
        let mut verdicts = Vec::new();
        for (row, (name, ..)) in crate::MAI.iter().enumerate() {
            let group: Vec<usize> = (0..near.len())
                .filter(|&i| near[i].rows.contains(&row))
                .collect();
            let per_k: [(usize, f64, f64); 3] = std::array::from_fn(|k| {
                let (mut found, mut ach, mut bnd) = (0usize, 0.0, 0.0);
                for &i in &group {
                    if let (Some(e), Some((m, ..))) =
                        (near[i].shape.gt[k], cells[i][VERDICT_ROW][k])
                    {
                        found += 1;
                        ach += e;
                        bnd += m;
                    }
                }
                let nf = found.max(1) as f64;
                (found, ach / nf, bnd / nf)
            });
            let j = |f: &dyn Fn(&(usize, f64, f64)) -> String| {
                per_k.iter().map(f).collect::<Vec<_>>().join(" / ")
            };
            let _ = writeln!(
                o,
                "| {name} | {} | {} | {} | {} | {} |",
                group.len(),
                j(&|c| c.0.to_string()),
                j(&|c| format!("{:.2}", c.1)),
                j(&|c| format!("{:.2}", c.2)),
                j(&|c| format!("{:+.2}", c.1 - c.2)),
            );
            let mut agg = ShapeAgg::default();
            let mut beta = ShapeAgg::default();
            for &i in &group {
                agg.add(&cells[i][VERDICT_ROW]);
                beta.add(&cells[i][VERDICT_ROW + 1]);
            }
            let side = |m: f64| if m < 3.0 { "above" } else { "below" };
            verdicts.push(format!(
                "- {name}: with the shape and axis unknown (Gaussian shape prior, gravity axis prior) the bound is \
                 {:.2} mm with the Fuji size prior ({:.1} % of the {} apples above 3 mm), {:.2} mm with the scan \
                 prior, {:.2} mm with none; the 3 mm target is {} the bound with the Fuji prior, {} it with the \
                 scan prior and {} it with none (Beta(3, 3) shape prior, Fuji: {:.2} mm). Our estimator on the \
                 ground-truth points achieves {:.2} mm (Fuji prior, on the {} apples it found, whose bound is {:.2} mm): \
                 it leaves {:.2} mm above the bound.",
                agg.mean(2),
                agg.over_3(2),
                agg.k[2].bounded,
                agg.mean(1),
                agg.mean(0),
                side(agg.mean(2)),
                side(agg.mean(1)),
                side(agg.mean(0)),
                beta.mean(2),
                per_k[2].1,
                per_k[2].0,
                per_k[2].2,
                per_k[2].1 - per_k[2].2,
            ));
        }
        let _ = writeln!(
            o,
            "\n**Seeded Monte Carlo of the shape bound** (every {SHAPE_MC_EVERY}th apple by instance id, \
             {SHAPE_MC_DRAWS} fresh noise draws each on the generator's true surface along its rays, fitted by \
             `fruit::shape_bound::fit_shape_map` started at the truth, which it reads for its start only): (a) the \
             maximum-likelihood fit of centre and radius on the known true shape and axis, against bound (a) with \
             no prior; (c) the maximum a posteriori fit of all 13 parameters with the Fuji size prior, the gravity \
             prior (isotropic, the RMS of the tilts measured up to that scene) and the Gaussian shape priors \
             centred on the generator's means, against bound (c) with the same priors. The apples' true shapes are \
             draws of the generator's uniform distributions, so (c)'s mean over apples is what van Trees bounds \
             (for the Gaussian stand-in prior). Efficiency Σ tr J⁻¹ / Σ mean ‖e‖² (1 = the bound attained).\n\n\
             | condition | apples | (a) bound mean ‖e‖ (mm) | (a) ML fit mean ‖e‖ (mm) | (a) efficiency | (c) bound mean ‖e‖ (mm) | (c) MAP fit mean ‖e‖ (mm) | (c) efficiency |\n|---|---|---|---|---|---|---|---|"
        );
        let mut mc_rows = Vec::new();
        for (row, (name, ..)) in crate::MAI.iter().enumerate() {
            // [bound mean, achieved mean, bound tr, achieved mean sq] for (a) and (c).
            let mut acc = [[0.0f64; 4]; 2];
            let mut apples = 0usize;
            for a in near.iter().filter(|a| a.rows.contains(&row)) {
                let Some(mc) = a.shape.mc else { continue };
                let sh = &a.shape;
                let w = Matrix2::identity() / (mc.axis_sd * mc.axis_sd);
                let priors = [
                    ShapePrior::default(),
                    ShapePrior {
                        radius_sd: sh.radius_sd[2],
                        axis_information: Some(sh.chart.transpose() * w * sh.chart),
                        shape_sd: Some(generator_shape_sd(ShapePriorKind::Gaussian)),
                    },
                ];
                let bounds: Vec<_> = [Unknowns::Pose, Unknowns::All]
                    .iter()
                    .zip(&priors)
                    .map(|(&u, p)| shape_bound(&sh.info, &p.information(), u, sh.radius))
                    .collect();
                if bounds.iter().any(Option::is_none) || mc.sums.iter().any(|s| s.2 == 0) {
                    continue;
                }
                apples += 1;
                for (k, b) in bounds.iter().flatten().enumerate() {
                    let (se, sq, n) = mc.sums[k];
                    acc[k][0] += b.position_mean_norm * 1e3;
                    acc[k][1] += se / n as f64;
                    acc[k][2] += b.position_rms.powi(2) * 1e6;
                    acc[k][3] += sq / n as f64;
                }
            }
            let m = apples.max(1) as f64;
            mc_rows.push((apples, acc[1][0] / m, acc[1][1] / m));
            let _ = writeln!(
                o,
                "| {name} | {apples} | {:.2} | {:.2} | {:.3} | {:.2} | {:.2} | {:.3} |",
                acc[0][0] / m,
                acc[0][1] / m,
                acc[0][2] / acc[0][3].max(f64::MIN_POSITIVE),
                acc[1][0] / m,
                acc[1][1] / m,
                acc[1][2] / acc[1][3].max(f64::MIN_POSITIVE),
            );
        }
        let _ = writeln!(
            o,
            "\n**Verdict per condition** (\"the target is above the bound\": the bound leaves room for a mean \
             position error ≤ 3 mm; \"below\": no estimator the bound covers can reach it):\n"
        );
        for (v, (n, bound, achieved)) in verdicts.iter().zip(&mc_rows) {
            let _ = writeln!(
                o,
                "{v} The shape-aware MAP fit of the Monte Carlo (all 13 parameters, the same priors, perfect \
                 segmentation, started at the truth) reaches {achieved:.2} mm on {n} of these apples, whose bound is \
                 {bound:.2} mm."
            );
        }
        let (rays, skipped) = near.iter().fold((0usize, 0usize), |(r, s), a| {
            (r + a.shape.rays, s + a.shape.skipped)
        });
        let _ = writeln!(
            o,
            "\n**What the bound does not cover.** (1) The silhouette: which pixels hit the apple is information \
             too (the outline fixes its lateral position and size where no leaf hides it); an estimator that fits \
             the outline can beat these bounds, so a bound above 3 mm would not by itself prove the target \
             infeasible. (2) Bias: the prior rows are van Trees' Bayesian bounds, which bind every estimator, biased \
             or not, on average over the prior; a biased estimator beats them only if the population's prior is \
             not the one assumed (here the generator's own, which real fruit would not follow), while the no-prior \
             rows bind unbiased estimators only. (3) Approximations: the information is evaluated at each apple's \
             true ψ rather than averaged over the prior; the shape's uniform priors are replaced by Gaussian or \
             Beta(3, 3) ones (a nearby problem); the axis prior is a Gaussian fit to the generator's tilts; the \
             surface is the generator's analytic one, not the rendered mesh; the rays' set (segmentation and \
             occlusion) is taken as given and perfect; near the limb the bound is optimistic (see the sphere \
             bound's note). Of the {} rays of these apples, {} ({:.2} %) missed the analytic surface or grazed it \
             and were left out.",
            rays + skipped,
            skipped,
            100.0 * skipped as f64 / (rays + skipped).max(1) as f64,
        );
        o
    }

    /// Writes the report to `args.out` (fruit_bound.md by default) and prints it.
    pub fn write(
        &self,
        args: &crate::Args,
        seeds: &[u64],
        skipped: &[u64],
        seconds: f64,
    ) -> Result<()> {
        let mut out = String::new();
        let model = args.model.as_ref().map_or(" --no-model".to_string(), |p| {
            format!(" --model {}", p.display())
        });
        let _ = writeln!(
            out,
            "Written by `cargo run --release --example fruits -- --bound --scenes {} --seed {} --min-points {}{model}` ({seconds:.0} s; the model only selects the scenes: a seed whose tree it was trained on is skipped, as in fruits.md).\n",
            args.scenes, args.seed, args.min_points
        );
        let join = |v: &[u64]| v.iter().map(u64::to_string).collect::<Vec<_>>().join(", ");
        let _ = writeln!(
            out,
            "# The information bound of the fruit-location benchmark (issue 7 item 5)\n\n\
             Scenes: the main table's, `pomona::synth` orchard views of seeds {}{}, lighting alternating front/back. \
             For every scored apple (at least {} returned points and at least 10 % visible, as in fruits.md), \
             its own returned pixel rays (ground-truth instance points) are intersected with its true sphere \
             (centre, nominal radius), as the breakdown's `sphere, exact` input is made; each depth has the \
             simulator's noise σ(z) = {:.1} mm · z² along its ray and nothing across it. \
             `pomona::fruit::bound` gives the Cramér–Rao bound J⁻¹ of (centre, radius) from those depths \
             (J = Σ g gᵀ/σ², g the gradient of the ray's depth); with a radius prior it is van Trees' \
             Bayesian bound (J + 1/σ_r² on the radius), which assumes the prior right on average. \
             \"mean ‖e‖\" is the mean norm of N(0, J⁻¹[c, c]): the mean position error an efficient \
             estimator would have, the figure to set beside the tables' mean position errors \
             (exact, by quadrature); the radius's mean |error| is √(2/π) × its sd. \
             Priors: the scan prior the pipeline uses (sd 5 % of the radius; its mean, for the estimator, \
             the scene's median true radius as in the breakdown) and the Fuji prior (85.5 ± 4.0 mm diameter, \
             sd 2.0 mm on r, the generator's own distribution).\n\n\
             The estimator beside each bound: the fruits `ray-weighted sphere` (RANSAC → geometric LM → \
             sphere refit under the depth-noise model, spheroid off) with the same prior, on the breakdown's \
             `sphere + noise` input (the same rays, the true sphere's depths plus seeded noise from the \
             breakdown's stream, so on the first scenes these are the breakdown's points); found = a centre \
             within r/2. Efficiency = Σ bound / Σ achieved over the apples with both (1 = efficient).\n\n\
             **What the bound covers.** A perfect sphere, perfect segmentation, the noise model known. \
             It ignores the silhouette's information (which pixels hit the apple: an estimator that fits \
             the outline could do better where it is not hidden), the apple's real shape (its bias is \
             extra, see fruits.md's breakdown) and the biases an estimator may trade for variance \
             (compare with the prior's rows). Near the limb the bound is optimistic (not attained: the \
             rays there carry information only in the small-noise limit; `fruit::bound`'s documentation \
             gives its unit test's measurement); the column without the rays beyond {LIMB_DEG:.0}° \
             incidence shows how much of the bound those rays make (the sensor's grazing dropout \
             already removes most of them).\n",
            join(seeds),
            if skipped.is_empty() {
                String::new()
            } else {
                format!(
                    " (seeds {} skipped: its tree is in the model's training dataset)",
                    join(skipped)
                )
            },
            args.min_points,
            1e3 * self.noise_at_1m,
        );
        out.push_str(&self.markdown());
        crate::write_results(&args.out, &out)
    }
}

/// Incidence (degrees) of the ray `d` (from the origin) on the sphere at its front hit.
fn incidence_deg(d: [f64; 3], s: &Sphere) -> Option<f64> {
    let t = pomona::fruit::bound::front_intersection([0.0; 3], d, s)?;
    let q = sub(scale(d, t), s.center);
    let cos = -dot(q, d) / (norm(d) * s.radius);
    Some(cos.clamp(-1.0, 1.0).acos().to_degrees())
}
