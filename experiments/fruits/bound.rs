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
//! The scoring is the main tables' (`is_scored`, `condition_rows`, `in_range` of main.rs); the
//! depth bins are the breakdown's ([`crate::breakdown::BINS`], by the distance to the centre).

use crate::breakdown::{BINS, estimate};
use anyhow::Result;
use pomona::fruit::bound::{BoundParams, SphereBound, fit_depths_ml, sphere_bound};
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
            jobs.push((a, truth, dirs, noisy));
        }
        let done: Vec<AppleBound> = jobs
            .par_iter()
            .map(|(a, truth, dirs, noisy)| {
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
