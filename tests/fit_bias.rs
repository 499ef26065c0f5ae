//! The sphere refit under a depth sensor's noise on exact spheres: Kinect v2 pixel rays
//! intersected with a sphere, range noise σ(z) = 1.5 mm·z² drawn along each ray, grazing
//! dropouts as in `synth::kinect`. Issue 7 item 5: a maximum-likelihood fit under that noise
//! model must be nearly unbiased where the benchmark scores (0.8–2.0 m), while the first-order
//! (Sampson) residual is not.

use pomona::fruit::ray_fit::RayResidual;
use pomona::fruit::{
    LocateParams, RayNoiseParams, SizePrior, Sphere, SpheroidParams, fit_ray_weighted,
    locate_fruits,
};
use pomona::synth::kinect::{KinectParams, pixel_dir};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Returned points of the sphere `s` (sensor frame) seen by a Kinect v2, noisy when `noise`.
fn view(s: &Sphere, rng: &mut ChaCha8Rng, noise: bool) -> Vec<[f64; 3]> {
    let kp = KinectParams::default();
    let intr = kp.intrinsics();
    let mut out = Vec::new();
    for v in 0..kp.height {
        for u in 0..kp.width {
            let d = pixel_dir(intr, u as f64, v as f64);
            let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            let b = d[0] * s.center[0] + d[1] * s.center[1] + d[2] * s.center[2];
            let cc = s.center.iter().map(|x| x * x).sum::<f64>() - s.radius * s.radius;
            let disc = b * b - dd * cc;
            if disc < 0.0 {
                continue;
            }
            let t = (b - disc.sqrt()) / dd;
            let p = [d[0] * t, d[1] * t, d[2] * t];
            let n = [
                (p[0] - s.center[0]) / s.radius,
                (p[1] - s.center[1]) / s.radius,
                (p[2] - s.center[2]) / s.radius,
            ];
            let cos = -(n[0] * d[0] + n[1] * d[1] + n[2] * d[2]) / dd.sqrt();
            let inc = cos.clamp(-1.0, 1.0).acos().to_degrees();
            let x = ((inc - kp.grazing_start_deg) / (kp.grazing_end_deg - kp.grazing_start_deg))
                .clamp(0.0, 1.0);
            let drop = x * x * (3.0 - 2.0 * x);
            if rng.random::<f64>() < drop {
                continue;
            }
            let g: f64 = rng.sample(rand_distr::StandardNormal);
            let tt = if noise { t + kp.sigma(t) * g } else { t };
            out.push([d[0] * tt, d[1] * tt, d[2] * tt]);
        }
    }
    out
}

#[derive(Default, Debug)]
struct Stats {
    n: usize,
    along: f64,
    lat: f64,
    rad: f64,
    pos: f64,
}

impl Stats {
    fn add(&mut self, fit: &Sphere, truth: &Sphere) {
        let d: Vec<f64> = (0..3).map(|k| fit.center[k] - truth.center[k]).collect();
        let z = truth.center.iter().map(|x| x * x).sum::<f64>().sqrt();
        let along = (0..3).map(|k| d[k] * truth.center[k] / z).sum::<f64>();
        let n2 = d.iter().map(|x| x * x).sum::<f64>();
        self.n += 1;
        self.along += along * 1e3;
        self.lat += (n2 - along * along).max(0.0).sqrt() * 1e3;
        self.pos += n2.sqrt() * 1e3;
        self.rad += (fit.radius - truth.radius) * 1e3;
    }
    fn line(&self) -> String {
        let n = self.n.max(1) as f64;
        format!(
            "n {:3} pos {:5.2} along {:+5.2} lat {:5.2} radius {:+5.2} (mm)",
            self.n,
            self.pos / n,
            self.along / n,
            self.lat / n,
            self.rad / n
        )
    }
}

fn spheres(z: f64, count: usize, seed: u64) -> Vec<Sphere> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let x = rng.random_range(-0.5..0.5) * z;
            let y = rng.random_range(-0.4..0.4) * z;
            Sphere {
                center: [x, y, z],
                radius: rng.random_range(0.035..0.045),
            }
        })
        .collect()
}

/// Mean signed errors at depth `z` with `residual`: the ray-weighted sphere started at the
/// truth; the locate path (RANSAC → adaptive shell → ray-weighted sphere); and that path ending
/// with the ray-weighted spheroid (its b/a prior 0.956 ± 0.05 meets a sphere here), with the
/// axis prior.
fn bias_at(z: f64, residual: RayResidual, count: usize) -> (Stats, Stats, Stats) {
    let mut rng = ChaCha8Rng::seed_from_u64(7 + (z * 100.0) as u64);
    let params = LocateParams {
        ray_fit: Some(RayNoiseParams {
            residual,
            ..Default::default()
        }),
        spheroid: None,
        ..LocateParams::default()
    };
    // The axis prior keeps the spheroid's axis from wandering on a round view (see
    // `SpheroidParams::axis_prior`); the truth is a sphere, so its axis is arbitrary anyway.
    let with_spheroid = LocateParams {
        spheroid: Some(SpheroidParams {
            axis_prior: Some(0.5),
            ..Default::default()
        }),
        ..params
    };
    let (mut from_truth, mut located, mut spheroid) =
        (Stats::default(), Stats::default(), Stats::default());
    for s in spheres(z, count, 11 + (z * 100.0) as u64) {
        let pts = view(&s, &mut rng, true);
        let all: Vec<usize> = (0..pts.len()).collect();
        if let Some(f) = fit_ray_weighted(&pts, &all, [0.0; 3], &s, &params.ray_fit.unwrap()) {
            from_truth.add(&f.sphere, &s);
        }
        for (p, acc) in [(&params, &mut located), (&with_spheroid, &mut spheroid)] {
            let fr = locate_fruits(&pts, std::slice::from_ref(&all), [0.0; 3], p).unwrap();
            if let Some(b) = fr.iter().max_by_key(|f| f.inliers.len())
                && b.sphere.center_distance(&s) < 0.5 * s.radius
            {
                acc.add(&b.sphere, &s);
            }
        }
    }
    (from_truth, located, spheroid)
}

/// Prints the bias table for both residuals (a measurement, `--ignored --nocapture`).
#[test]
#[ignore]
fn bias_table() {
    for z in [1.0, 1.4, 1.8, 2.5] {
        for r in [RayResidual::FirstOrder, RayResidual::Exact] {
            let (a, b, c) = bias_at(z, r, 60);
            eprintln!(
                "z {z:.1} {r:?}: start at truth: {} | located: {} | spheroid: {}",
                a.line(),
                b.line(),
                c.line()
            );
        }
    }
}

/// At 1.8 m (σ_d ≈ 4.9 mm), 40 seeded spheres: the exact residual leaves the sphere's centre
/// within 1 mm of the truth along the ray and its radius within 0.6 mm on average, started at
/// the truth and through the locate path; the first-order residual, on the same points, is
/// pulled more than 1.5 mm towards the sensor (so the test tells the two apart). Ending with
/// the apple spheroid (axis prior 0.5 rad), whose flattening prior does not fit a sphere, the
/// centre is held to 1 mm along the ray and the radius to 0.6 mm as well.
#[test]
fn exact_residual_is_nearly_unbiased_at_1_8_m() {
    let (a, b, c) = bias_at(1.8, RayResidual::Exact, 40);
    let (fa, fb, fc) = bias_at(1.8, RayResidual::FirstOrder, 40);
    for (name, st) in [
        ("exact, from truth", &a),
        ("exact, located", &b),
        ("exact, spheroid", &c),
        ("first-order, from truth", &fa),
        ("first-order, located", &fb),
        ("first-order, spheroid", &fc),
    ] {
        eprintln!("{name}: {}", st.line());
    }
    for (name, st, along) in [
        ("from truth", &a, 1.0),
        ("located", &b, 1.0),
        ("spheroid", &c, 1.0),
    ] {
        let n = st.n as f64;
        assert!(st.n >= 38, "{name}: only {} of 40 spheres fitted", st.n);
        assert!(
            (st.along / n).abs() <= along,
            "{name}: centre {:+.2} mm along the ray",
            st.along / n
        );
        assert!(
            (st.rad / n).abs() <= 0.6,
            "{name}: radius {:+.2} mm",
            st.rad / n
        );
    }
    assert!(
        fa.along / fa.n as f64 <= -1.5,
        "first-order: {:+.2} mm along the ray",
        fa.along / fa.n as f64
    );
}

/// The size prior (`LocateParams::size_prior`) on 40 seeded noisy spheres at 1.8 m whose radii
/// are drawn uniformly from 35–45 mm (mean 40 mm, sd 2.9 mm), each seen half occluded (the
/// half of its view left of the centre, where the data fix the radius poorly), through the
/// locate path ending with the spheroid (axis prior 0.5 rad, as in `bias_at`): the prior of
/// that distribution
/// (diameter 80 ± 5.8 mm) lowers the mean |radius error| and the mean position error; a prior
/// for a smaller cultivar (70 ± 4 mm) pulls the radii down (mean signed error below −0.5 mm),
/// the bias the prior brings when it is wrong, and is why it is off by default. Measured:
/// |Δr| 2.68 → 1.65 mm, position 3.32 → 2.49 mm with the right prior; Δr +2.20 → −1.96 mm with
/// the wrong one.
#[test]
fn size_prior_helps_when_right_and_biases_when_wrong() {
    let base = LocateParams {
        spheroid: Some(SpheroidParams {
            axis_prior: Some(0.5),
            ..Default::default()
        }),
        ..LocateParams::default()
    };
    let with = |m: f64, sd: f64| LocateParams {
        size_prior: Some(SizePrior::new(m, sd)),
        ..base
    };
    let variants = [
        ("no prior", base),
        ("right prior", with(0.080, 0.0058)),
        ("wrong prior", with(0.070, 0.004)),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(181);
    // Per variant: fitted, Σ|Δr|, ΣΔr, Σ position error (mm).
    let mut acc = [(0usize, 0.0, 0.0, 0.0); 3];
    for s in spheres(1.8, 40, 1811) {
        // Half occluded: only the points left of the centre (a full view at 1.8 m fixes the
        // radius to 0.6 mm without a prior).
        let pts: Vec<[f64; 3]> = view(&s, &mut rng, true)
            .into_iter()
            .filter(|p| p[0] < s.center[0])
            .collect();
        let all: Vec<usize> = (0..pts.len()).collect();
        for ((_, p), a) in variants.iter().zip(acc.iter_mut()) {
            let fr = locate_fruits(&pts, std::slice::from_ref(&all), [0.0; 3], p).unwrap();
            if let Some(b) = fr.iter().max_by_key(|f| f.inliers.len())
                && b.sphere.center_distance(&s) < 0.5 * s.radius
            {
                let dr = (b.sphere.radius - s.radius) * 1e3;
                *a = (
                    a.0 + 1,
                    a.1 + dr.abs(),
                    a.2 + dr,
                    a.3 + b.sphere.center_distance(&s) * 1e3,
                );
            }
        }
    }
    let mean = |a: &(usize, f64, f64, f64)| {
        let n = a.0.max(1) as f64;
        (a.1 / n, a.2 / n, a.3 / n)
    };
    for ((name, _), a) in variants.iter().zip(&acc) {
        let (abs, signed, pos) = mean(a);
        eprintln!(
            "{name}: {} of 40 fitted, |Δr| {abs:.2} mm, Δr {signed:+.2} mm, position {pos:.2} mm",
            a.0
        );
        assert!(a.0 >= 38, "{name}: only {} of 40 fitted", a.0);
    }
    let (none, right, wrong) = (mean(&acc[0]), mean(&acc[1]), mean(&acc[2]));
    assert!(
        right.0 < none.0,
        "right prior |Δr| {} vs {}",
        right.0,
        none.0
    );
    assert!(
        right.2 < none.2,
        "right prior position {} vs {}",
        right.2,
        none.2
    );
    assert!(wrong.1 < -0.5, "wrong prior Δr {:+.2} mm", wrong.1);
}

#[path = "../experiments/fruits/breakdown.rs"]
#[allow(dead_code)]
mod breakdown;
#[path = "../experiments/fruits/shape_oracle.rs"]
#[allow(dead_code)]
mod shape_oracle;

/// The experiment's error breakdown (ground-truth apple points of the first 4 orchard scenes,
/// seeds 0–3, lighting alternating front/back) with the first-order and the exact residual, for
/// the ray-weighted sphere and the default spheroid, in one run (a measurement,
/// `--ignored --nocapture`, about a minute idle).
#[test]
#[ignore]
fn orchard_breakdown_first_order_vs_exact() {
    use pomona::synth::kinect::Lighting;
    use pomona::synth::{OrchardParams, generate};
    let rf = |r| {
        Some(RayNoiseParams {
            residual: r,
            ..Default::default()
        })
    };
    let spheroid = |axis_prior| {
        Some(SpheroidParams {
            axis_prior,
            ..Default::default()
        })
    };
    let (first, exact) = (RayResidual::FirstOrder, RayResidual::Exact);
    let d = LocateParams::default();
    let estimators: Vec<(String, LocateParams)> = vec![
        (
            "ray sphere, first-order".into(),
            LocateParams {
                ray_fit: rf(first),
                spheroid: None,
                ..d
            },
        ),
        (
            "ray sphere, exact".into(),
            LocateParams {
                ray_fit: rf(exact),
                spheroid: None,
                ..d
            },
        ),
        (
            "ray spheroid, first-order, no axis prior (before)".into(),
            LocateParams {
                ray_fit: rf(first),
                spheroid: spheroid(None),
                ..d
            },
        ),
        (
            "ray spheroid, exact, no axis prior (default)".into(),
            LocateParams {
                ray_fit: rf(exact),
                spheroid: spheroid(None),
                ..d
            },
        ),
        (
            "ray spheroid, exact, axis prior 0.5 rad".into(),
            LocateParams {
                ray_fit: rf(exact),
                spheroid: spheroid(Some(0.5)),
                ..d
            },
        ),
    ];
    let mut estimators = estimators;
    for k in [2.0, 2.5] {
        let rk = Some(RayNoiseParams {
            reject_inside: k,
            ..Default::default()
        });
        estimators.push((
            format!("ray sphere, exact, reject inside {k}"),
            LocateParams {
                ray_fit: rk,
                spheroid: None,
                ..d
            },
        ));
        estimators.push((
            format!("ray spheroid, exact, axis prior 0.5 rad, reject inside {k}"),
            LocateParams {
                ray_fit: rk,
                spheroid: spheroid(Some(0.5)),
                ..d
            },
        ));
    }
    let mut b = breakdown::Breakdown {
        estimators: estimators
            .into_iter()
            .map(|(n, p)| (n, p, breakdown::Up::Own))
            .collect(),
        ..Default::default()
    };
    for seed in 0..4u64 {
        let mut p = OrchardParams::from_seed(seed);
        p.view.lighting = Some(if seed % 2 == 0 {
            Lighting::FrontLit
        } else {
            Lighting::BackLit
        });
        let scene = generate(&p).expect("scene");
        b.add_scene(&scene, 30);
    }
    eprintln!("{}", b.markdown());
}

/// Wall time of `locate_fruits` on every scored apple of the first two orchard scenes (their
/// ground-truth points, one cluster each, all fitted in one call as the pipeline does) with
/// the first-order and the exact residual, alternating, best of 3 (a measurement,
/// `--ignored --nocapture`; report it as loaded when the machine is shared).
#[test]
#[ignore]
fn locate_time_first_order_vs_exact() {
    use pomona::synth::{OrchardParams, generate};
    for seed in 0..2u64 {
        let scene = generate(&OrchardParams::from_seed(seed)).expect("scene");
        let cloud = &scene.cloud;
        let (labels, inst) = (
            cloud.labels.as_ref().unwrap(),
            cloud.instances.as_ref().unwrap(),
        );
        let mut by: std::collections::BTreeMap<i32, Vec<usize>> = Default::default();
        for i in 0..cloud.len() {
            if labels[i] == pomona::Class::Apple.id() && inst[i] >= 0 {
                by.entry(inst[i]).or_default().push(i);
            }
        }
        let clusters: Vec<Vec<usize>> = by.into_values().filter(|c| c.len() >= 20).collect();
        let npts: usize = clusters.iter().map(Vec::len).sum();
        let mut line = format!(
            "scene seed {seed}: {} points, {} apple clusters, {npts} apple points:",
            cloud.len(),
            clusters.len()
        );
        for (name, r) in [
            ("first-order", RayResidual::FirstOrder),
            ("exact", RayResidual::Exact),
        ] {
            let p = LocateParams {
                ray_fit: Some(RayNoiseParams {
                    residual: r,
                    ..Default::default()
                }),
                ..LocateParams::default()
            };
            let mut best = f64::INFINITY;
            for _ in 0..3 {
                let t0 = std::time::Instant::now();
                let f = locate_fruits(&cloud.positions, &clusters, [0.0; 3], &p).unwrap();
                best = best.min(t0.elapsed().as_secs_f64() * 1e3);
                assert!(!f.is_empty());
            }
            line += &format!(" {name} {best:.1} ms");
        }
        eprintln!("{line}");
    }
}
