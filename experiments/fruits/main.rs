//! Mai et al. 2015, Table 1, on the synthetic orchard benchmark (issue 7 item 5).
//!
//! ```sh
//! cargo run --release --example fruits                 # writes experiments/results/fruits.md
//! cargo run --release --example fruits -- --scenes 8   # a quicker, smaller run
//! ```
//!
//! Scenes: `pomona::synth` orchard views (Kinect v2 model, depth noise σ = 1.5 mm·z², flying
//! pixels, grazing dropout), camera 0.8–2.0 m from the trunk, half front-lit and half back-lit
//! (alternating), test seeds 0..N (the parameters were chosen on other seeds, 1000+, with
//! `--seed 1000`). Each scene is located with the colour-threshold method (Mai's own: R − G
//! above Otsu, Euclidean clusters, RANSAC spheres) and, when the default model is available
//! (`--model`, default `models/default.json`), with the classifier's apple points.
//!
//! Rows, as in Mai's Table 1: front-lit and back-lit views (all scored apples of those views);
//! occluded < 50 % and > 50 % (all views, by the ground-truth visible fraction). A ground-truth
//! apple is scored when it has at least `--min-points` returned points (default 30) and at least
//! 10 % of its silhouette visible; the others are counted but not scored (no method can locate
//! an apple the sensor did not see). Recognition = found / scored, found meaning a fitted centre
//! within r/2 (ALGORITHMS.md §10.4); errors are means over the found apples.

mod breakdown;

use anyhow::{Context, Result, bail};
use pomona::fruit::{
    LocateParams, Sphere, cluster_points, color_fruit_points, locate_fruits, match_spheres,
};
use pomona::segment::ColorThresholdParams;
use pomona::synth::kinect::Lighting;
use pomona::synth::{OrchardParams, generate};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// Mai et al. 2015 Table 1 (ALGORITHMS.md §10.4): recognition %, position error mm, radius
/// error mm.
const MAI: [(&str, f64, f64, f64); 4] = [
    ("Front-lit", 95.5, 8.2, 4.1),
    ("Back-lit", 88.5, 8.8, 4.8),
    ("Occluded < 50 %", 92.7, 6.4, 4.3),
    ("Occluded > 50 %", 87.4, 9.1, 4.6),
];

#[derive(Default, Clone)]
struct Row {
    scored: usize,
    found: usize,
    pos: Vec<f64>,
    rad: Vec<f64>,
}

impl Row {
    fn add(&mut self, found: Option<(f64, f64)>) {
        self.scored += 1;
        if let Some((p, r)) = found {
            self.found += 1;
            self.pos.push(p);
            self.rad.push(r);
        }
    }
    fn rate(&self) -> f64 {
        100.0 * self.found as f64 / self.scored.max(1) as f64
    }
    fn mean(v: &[f64]) -> f64 {
        v.iter().sum::<f64>() / v.len().max(1) as f64
    }
    fn median(v: &[f64]) -> f64 {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        if s.is_empty() {
            f64::NAN
        } else {
            s[s.len() / 2]
        }
    }
}

#[derive(Default, Clone)]
struct Tally {
    rows: [Row; 4],
    false_positives: usize,
    fruits: usize,
    unscored: usize,
    blocked_right: usize,
    blocked_total: usize,
    vis_abs_err: Vec<f64>,
    sphere_ms: Vec<f64>,
    points: Vec<usize>,
}

struct Args {
    scenes: usize,
    seed: u64,
    min_points: usize,
    out: PathBuf,
    model: Option<PathBuf>,
    breakdown_scenes: usize,
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        scenes: 24,
        seed: 0,
        min_points: 30,
        out: PathBuf::from("experiments/results/fruits.md"),
        model: Some(PathBuf::from("models/default.json")),
        breakdown_scenes: 4,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut val = || it.next().with_context(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--scenes" => a.scenes = val()?.parse()?,
            "--seed" => a.seed = val()?.parse()?,
            "--min-points" => a.min_points = val()?.parse()?,
            "--out" | "-o" => a.out = PathBuf::from(val()?),
            "--model" => a.model = Some(PathBuf::from(val()?)),
            "--no-model" => a.model = None,
            "--breakdown-scenes" => a.breakdown_scenes = val()?.parse()?,
            _ => bail!(
                "unknown argument {flag} (--scenes N --seed S --min-points K -o OUT --model M --no-model --breakdown-scenes B)"
            ),
        }
    }
    Ok(a)
}

/// One method's fruits in a scene: (fitted spheres, estimated visible fractions, blocked flags,
/// sphere-stage milliseconds).
type Found = (Vec<Sphere>, Vec<f64>, Vec<bool>, f64);

fn color_method(scene: &pomona::synth::OrchardScene, params: &LocateParams) -> Result<Found> {
    let t = Instant::now();
    let (rows, _) = color_fruit_points(&scene.cloud, &ColorThresholdParams::default())?;
    let pts = &scene.cloud.positions;
    let clusters = cluster_points(pts, &rows, &params.clusters)?;
    let fruits = locate_fruits(pts, &clusters, [0.0; 3], params)?;
    let ms = t.elapsed().as_secs_f64() * 1e3;
    Ok((
        fruits.iter().map(|f| f.sphere).collect(),
        fruits.iter().map(|f| f.visible_fraction).collect(),
        fruits.iter().map(|f| f.blocked).collect(),
        ms,
    ))
}

/// The fitting floor: spheres fitted to the ground-truth apple points (instance ids), one
/// cluster per apple, so segmentation errors are out of the picture.
fn truth_method(scene: &pomona::synth::OrchardScene, params: &LocateParams) -> Result<Found> {
    let t = Instant::now();
    let cloud = &scene.cloud;
    let (Some(labels), Some(inst)) = (&cloud.labels, &cloud.instances) else {
        bail!("the synthetic scene has no labels");
    };
    let mut by_instance: std::collections::BTreeMap<i32, Vec<usize>> = Default::default();
    for i in 0..cloud.len() {
        if labels[i] == pomona::Class::Apple.id() && inst[i] >= 0 {
            by_instance.entry(inst[i]).or_default().push(i);
        }
    }
    let clusters: Vec<Vec<usize>> = by_instance
        .into_values()
        .filter(|c| c.len() >= params.clusters.min_size)
        .collect();
    let fruits = locate_fruits(&cloud.positions, &clusters, [0.0; 3], params)?;
    let ms = t.elapsed().as_secs_f64() * 1e3;
    Ok((
        fruits.iter().map(|f| f.sphere).collect(),
        fruits.iter().map(|f| f.visible_fraction).collect(),
        fruits.iter().map(|f| f.blocked).collect(),
        ms,
    ))
}

fn score(tally: &mut Tally, scene: &pomona::synth::OrchardScene, found: &Found, min_points: usize) {
    let (spheres, vis, blocked, ms) = found;
    let lighting = scene.truth.sensor.light.lighting;
    let mut truth = Vec::new();
    let mut meta = Vec::new();
    for a in &scene.truth.apples {
        if a.points_kept < min_points || a.visible_fraction < 0.1 {
            if a.points_kept > 0 {
                tally.unscored += 1;
            }
            continue;
        }
        truth.push(Sphere {
            center: a.centre,
            radius: a.radius,
        });
        meta.push((a.visible_fraction, a.blocked));
    }
    let (matches, fp) = match_spheres(spheres, &truth);
    tally.false_positives += fp;
    tally.fruits += spheres.len();
    tally.sphere_ms.push(*ms);
    tally.points.push(scene.cloud.len());
    if std::env::var_os("H5_DIAG").is_some() {
        for (m, t) in matches.iter().zip(&truth) {
            if let Some(f) = m.fruit {
                let s = &spheres[f];
                let d = [
                    s.center[0] - t.center[0],
                    s.center[1] - t.center[1],
                    s.center[2] - t.center[2],
                ];
                let z = (t.center[0].powi(2) + t.center[1].powi(2) + t.center[2].powi(2)).sqrt();
                let u = [t.center[0] / z, t.center[1] / z, t.center[2] / z];
                let along = d[0] * u[0] + d[1] * u[1] + d[2] * u[2];
                let lat = ((d[0].powi(2) + d[1].powi(2) + d[2].powi(2)) - along * along)
                    .max(0.0)
                    .sqrt();
                eprintln!(
                    "DIAG {z:.3} {:.2} {:.2} {:.2}",
                    along * 1e3,
                    lat * 1e3,
                    m.radius_error * 1e3
                );
            }
        }
    }
    for (m, &(vf, is_blocked)) in matches.iter().zip(&meta) {
        let found = m
            .fruit
            .map(|_| (m.position_error * 1e3, m.radius_error.abs() * 1e3));
        let light_row = if lighting == Lighting::FrontLit { 0 } else { 1 };
        tally.rows[light_row].add(found);
        tally.rows[if is_blocked { 3 } else { 2 }].add(found);
        if let Some(f) = m.fruit {
            tally.blocked_total += 1;
            if blocked[f] == is_blocked {
                tally.blocked_right += 1;
            }
            tally.vis_abs_err.push((vis[f] - vf).abs());
        }
    }
}

fn table(out: &mut String, name: &str, t: &Tally) {
    let _ = writeln!(out, "### {name}\n");
    let _ = writeln!(
        out,
        "| Condition | Mai recognition | Mai position (mm) | Mai radius (mm) | apples scored | ours recognition | ours position mean / median (mm) | ours radius mean / median (mm) |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|");
    for (row, (label, mr, mp, mrad)) in t.rows.iter().zip(MAI) {
        let _ = writeln!(
            out,
            "| {label} | {mr:.1} % | {mp:.1} | {mrad:.1} | {} | {:.1} % ({}/{}) | {:.2} / {:.2} | {:.2} / {:.2} |",
            row.scored,
            row.rate(),
            row.found,
            row.scored,
            Row::mean(&row.pos),
            Row::median(&row.pos),
            Row::mean(&row.rad),
            Row::median(&row.rad),
        );
    }
    let all_found: usize = t.rows[..2].iter().map(|r| r.found).sum();
    let _ = writeln!(
        out,
        "\nFitted spheres {}, matched {all_found}, false positives {} ({:.1} % of the spheres). \
         Apples with returned points but not scored (fewer than the minimum points or < 10 % visible): {}.",
        t.fruits,
        t.false_positives,
        100.0 * t.false_positives as f64 / t.fruits.max(1) as f64,
        t.unscored
    );
    let _ = writeln!(
        out,
        "Blocked flag (visible fraction < 0.5) right on {}/{} found apples ({:.1} %); mean |estimated − true visible fraction| {:.3}.",
        t.blocked_right,
        t.blocked_total,
        100.0 * t.blocked_right as f64 / t.blocked_total.max(1) as f64,
        Row::mean(&t.vis_abs_err)
    );
    let mut ms = t.sphere_ms.clone();
    ms.sort_by(f64::total_cmp);
    let _ = writeln!(
        out,
        "Fruit stage per scene (fruit points → clusters → spheres): median {:.1} ms, max {:.1} ms, on scenes of {}–{} points.\n",
        Row::median(&ms),
        ms.last().copied().unwrap_or(f64::NAN),
        t.points.iter().min().unwrap_or(&0),
        t.points.iter().max().unwrap_or(&0)
    );
}

fn main() -> Result<()> {
    let args = parse_args()?;
    let params = LocateParams::default();
    let mut color = Tally::default();
    let mut oracle = Tally::default();
    let mut parts = breakdown::Breakdown {
        estimators: vec![
            (
                "before (RANSAC + geometric LM, adaptive shell)".into(),
                LocateParams {
                    ray_fit: None,
                    spheroid: None,
                    ..params
                },
            ),
            (
                "ray-weighted sphere".into(),
                LocateParams {
                    spheroid: None,
                    ..params
                },
            ),
            (
                "ray-weighted spheroid, b/a prior 0.956 ± 0.05 (default)".into(),
                params,
            ),
            (
                "ray-weighted spheroid, b/a prior 0.90 ± 0.05".into(),
                LocateParams {
                    spheroid: Some(pomona::fruit::SpheroidParams {
                        flatten_prior: (0.90, 0.05),
                        ..Default::default()
                    }),
                    ..params
                },
            ),
        ],
        ..breakdown::Breakdown::default()
    };
    let t0 = Instant::now();
    for i in 0..args.scenes {
        let mut p = OrchardParams::from_seed(args.seed + i as u64);
        p.view.lighting = Some(if i % 2 == 0 {
            Lighting::FrontLit
        } else {
            Lighting::BackLit
        });
        let scene = generate(&p)?;
        let found = color_method(&scene, &params)?;
        eprintln!(
            "scene {i} (seed {}): {} points, {} lit, {:.2} m, {} apples in truth, {} spheres ({:.1} ms)",
            args.seed + i as u64,
            scene.cloud.len(),
            scene.truth.sensor.light.lighting.name(),
            scene.truth.sensor.distance,
            scene.truth.apples.len(),
            found.0.len(),
            found.3
        );
        score(&mut color, &scene, &found, args.min_points);
        let floor = truth_method(&scene, &params)?;
        score(&mut oracle, &scene, &floor, args.min_points);
        // The breakdown fits every apple with four estimators on four inputs: on the first
        // scenes only, to keep the whole experiment within its time budget.
        if i < args.breakdown_scenes {
            parts.add_scene(&scene, args.min_points);
        }
    }
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# Fruit location: Mai et al. 2015 Table 1 on the synthetic orchard\n"
    );
    let _ = writeln!(
        out,
        "Written by `cargo run --release --example fruits -- --scenes {} --seed {} --min-points {} --breakdown-scenes {}` \
         ({:.0} s). Scenes: `pomona::synth` orchard views, seeds {}..{}, Kinect v2 noise model, \
         camera 0.8–2.0 m from the trunk, lighting alternating front/back. Targets (issue 7): \
         position ≤ 3 mm, radius ≤ 1.5 mm, recognition ≥ 97 % in every condition. Mai et al.'s \
         numbers are from a real Kinect in a real orchard, ours from a simulated one: the \
         comparison is of form, not a like-for-like benchmark.\n\n\
         Method (both tables): `pomona::fruit::locate_fruits` with `LocateParams::default()`: \
         RANSAC spheres (MSAC, τ = 5 mm, r ∈ [25, 60] mm, p = 0.99, seed 0) → geometric LM with \
         the noise-adaptive shell → sphere refit weighted by the depth-noise model \
         (σ_d ∝ z², lateral σ = 0.27 σ_d, scale from the residuals' MAD, Huber 2σ̂, rejection \
         3.5σ̂) → oblate spheroid under the same noise model (flattening prior b/a = 0.956 ± 0.05 \
         from the YCB apple mesh); the reported radius is the spheroid's equatorial radius. \
         The colour-threshold table uses no trained model (R − G above Otsu).\n",
        args.scenes,
        args.seed,
        args.min_points,
        args.breakdown_scenes,
        t0.elapsed().as_secs_f64(),
        args.seed,
        args.seed + args.scenes as u64,
    );
    table(
        &mut out,
        "Colour threshold (R − G, Otsu) → Euclidean clusters → RANSAC spheres",
        &color,
    );
    table(
        &mut out,
        "Fitting floor: ground-truth apple points (one cluster per apple instance) → RANSAC spheres",
        &oracle,
    );
    let _ = writeln!(
        out,
        "### Error breakdown: the same estimator, one factor at a time (ground-truth apple points, first {} scenes)\n",
        args.breakdown_scenes.min(args.scenes)
    );
    out.push_str(&parts.markdown());
    if let Some(parent) = args.out.parent() {
        std::fs::create_dir_all(parent)?;
    }
    pomona::atomic::write_bytes_atomic(&args.out, out.as_bytes())?;
    print!("{out}");
    eprintln!("wrote {}", args.out.display());
    Ok(())
}
