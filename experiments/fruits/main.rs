//! Mai et al. 2015, Table 1, on the synthetic orchard benchmark (issue 7 item 5).
//!
//! ```sh
//! cargo run --release --example fruits                 # writes experiments/results/fruits.md
//! cargo run --release --example fruits -- --scenes 8   # a quicker, smaller run
//! ```
//!
//! Scenes: `pomona::synth` orchard views (Kinect v2 model, depth noise σ = 1.5 mm·z², flying
//! pixels, grazing dropout), camera 0.8–2.0 m from the trunk, half front-lit and half back-lit
//! (alternating), test seeds from `--seed` upwards (the parameters were chosen on other seeds,
//! 1000+, with `--seed 1000`). A seed whose tree is in the training dataset of the model
//! (`datasets/orchard-small/manifest.json`) is skipped, so no table is scored on a tree the
//! classifier was trained on. Each scene is located three ways:
//! - **model**: what `pomona fruits SCAN --model M` runs (`pipeline::fruits::find_fruits`:
//!   classifier predict → apple points → Euclidean clusters → spheres), with `--model`
//!   (default `models/default.json`; `--no-model` leaves this table out);
//! - **colour threshold**: Mai's own segmentation (R − G above Otsu, Euclidean clusters,
//!   RANSAC spheres), no trained model;
//! - **fitting floor**: the ground-truth apple points, one cluster per apple instance.
//!
//! Rows, as in Mai's Table 1: front-lit and back-lit views (all scored apples of those views);
//! occluded < 50 % and > 50 % (all views, by the ground-truth visible fraction). A ground-truth
//! apple is scored when it has at least `--min-points` returned points (default 30) and at least
//! 10 % of its silhouette visible; the others are counted but not scored (no method can locate
//! an apple the sensor did not see). Recognition = found / scored, found meaning a fitted centre
//! within r/2 (ALGORITHMS.md §10.4); errors are means over the found apples.
//!
//! **Depth rule.** The issue's benchmark is "Kinect noise at 0.8–2.0 m": the main table of each
//! method scores the apples whose true centre depth (sensor-frame z) lies in [0.8, 2.0] m. The
//! scenes put the camera 0.8–2.0 m from the *trunk*, so apples range about 0.5–3 m; the others
//! are scored in a separate table below it, never dropped. Matching is done once against every
//! seen apple (any depth, scored or not); a sphere matched to a seen but unscored apple is
//! neither a hit nor a false positive, and an unmatched sphere is a false positive of the table
//! its own centre depth falls in.

mod breakdown;

use anyhow::{Context, Result, bail};
use pomona::fruit::{
    LocateParams, Sphere, cluster_points, color_fruit_points, locate_fruits, match_spheres,
};
use pomona::pipeline::fruits::{FruitMethod, FruitOptions, find_fruits};
use pomona::pipeline::model::Model;
use pomona::segment::ColorThresholdParams;
use pomona::synth::kinect::Lighting;
use pomona::synth::{Manifest, OrchardParams, generate};
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Mai et al. 2015 Table 1 (ALGORITHMS.md §10.4): recognition %, position error mm, radius
/// error mm.
const MAI: [(&str, f64, f64, f64); 4] = [
    ("Front-lit", 95.5, 8.2, 4.1),
    ("Back-lit", 88.5, 8.8, 4.8),
    ("Occluded < 50 %", 92.7, 6.4, 4.3),
    ("Occluded > 50 %", 87.4, 9.1, 4.6),
];

/// The issue's depth range (true centre depth z, metres) of the main tables.
const DEPTH_RANGE: [f64; 2] = [0.8, 2.0];

fn in_range(z: f64) -> bool {
    (DEPTH_RANGE[0]..=DEPTH_RANGE[1]).contains(&z)
}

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

/// The rows of one depth class (in the issue's range, or outside it).
#[derive(Default, Clone)]
struct Part {
    rows: [Row; 4],
    /// Fitted spheres whose centre lies in this depth class.
    fruits: usize,
    /// Of those, matched to no seen apple.
    false_positives: usize,
    blocked_right: usize,
    blocked_total: usize,
    vis_abs_err: Vec<f64>,
}

#[derive(Default, Clone)]
struct Tally {
    near: Part,
    far: Part,
    /// Spheres matched to a seen apple that is not scored (too few points or < 10 % visible).
    matched_unscored: usize,
    unscored: usize,
    stage_ms: Vec<f64>,
    predict_ms: Vec<f64>,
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

/// One method's fruits in a scene.
struct Found {
    spheres: Vec<Sphere>,
    visible: Vec<f64>,
    blocked: Vec<bool>,
    /// Fruit stage: fruit points → clusters → spheres (ms).
    stage_ms: f64,
    /// Classifier prediction before it (model method), ms.
    predict_ms: Option<f64>,
}

impl Found {
    /// Located fruits of a method without a classifier stage, timed from `t`.
    fn located(fruits: &[pomona::fruit::LocatedFruit], t: Instant) -> Found {
        Found {
            spheres: fruits.iter().map(|f| f.sphere).collect(),
            visible: fruits.iter().map(|f| f.visible_fraction).collect(),
            blocked: fruits.iter().map(|f| f.blocked).collect(),
            stage_ms: t.elapsed().as_secs_f64() * 1e3,
            predict_ms: None,
        }
    }
}

fn color_method(scene: &pomona::synth::OrchardScene, params: &LocateParams) -> Result<Found> {
    let t = Instant::now();
    let (rows, _) = color_fruit_points(&scene.cloud, &ColorThresholdParams::default())?;
    let pts = &scene.cloud.positions;
    let clusters = cluster_points(pts, &rows, &params.clusters)?;
    let fruits = locate_fruits(pts, &clusters, [0.0; 3], params)?;
    Ok(Found::located(&fruits, t))
}

/// The path `pomona fruits SCAN --model M` runs: classifier prediction, then the fruit stage on
/// the apple-labelled input points. The blocked flag is the one the CLI reports.
fn model_method(
    scene: &pomona::synth::OrchardScene,
    model: &Model,
    params: &LocateParams,
) -> Result<Found> {
    let opts = FruitOptions {
        method: FruitMethod::Model,
        locate: *params,
        ..FruitOptions::default()
    };
    let fs = find_fruits(&scene.cloud, Some(model), &opts)?;
    let secs = |name: &str| -> f64 {
        fs.timings
            .iter()
            .filter(|t| t.stage == name)
            .map(|t| t.seconds)
            .sum()
    };
    Ok(Found {
        spheres: fs.located.iter().map(|f| f.sphere).collect(),
        visible: fs.fruits.iter().map(|f| f.visible_fraction).collect(),
        blocked: fs.fruits.iter().map(|f| f.blocked).collect(),
        stage_ms: secs("spheres") * 1e3,
        predict_ms: Some(secs("fruit points") * 1e3),
    })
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
    Ok(Found::located(&fruits, t))
}

fn score(tally: &mut Tally, scene: &pomona::synth::OrchardScene, found: &Found, min_points: usize) {
    let lighting = scene.truth.sensor.light.lighting;
    // Every seen apple takes part in the matching; only the scored ones enter the rows.
    let mut truth = Vec::new();
    let mut meta = Vec::new();
    for a in &scene.truth.apples {
        if a.points_kept == 0 {
            continue;
        }
        let scored = a.points_kept >= min_points && a.visible_fraction >= 0.1;
        if !scored {
            tally.unscored += 1;
        }
        truth.push(Sphere {
            center: a.centre,
            radius: a.radius,
        });
        meta.push((scored, a.visible_fraction, a.blocked, a.centre[2]));
    }
    let (matches, _) = match_spheres(&found.spheres, &truth);
    let mut used = vec![false; found.spheres.len()];
    for m in &matches {
        if let Some(f) = m.fruit {
            used[f] = true;
        }
    }
    for (s, &u) in found.spheres.iter().zip(&used) {
        let part = if in_range(s.center[2]) {
            &mut tally.near
        } else {
            &mut tally.far
        };
        part.fruits += 1;
        if !u {
            part.false_positives += 1;
        }
    }
    tally.stage_ms.push(found.stage_ms);
    if let Some(ms) = found.predict_ms {
        tally.predict_ms.push(ms);
    }
    tally.points.push(scene.cloud.len());
    if std::env::var_os("H5_DIAG").is_some() {
        for (m, t) in matches.iter().zip(&truth) {
            if let Some(f) = m.fruit {
                let s = &found.spheres[f];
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
    for (m, &(scored, vf, is_blocked, z)) in matches.iter().zip(&meta) {
        if !scored {
            if m.fruit.is_some() {
                tally.matched_unscored += 1;
            }
            continue;
        }
        let part = if in_range(z) {
            &mut tally.near
        } else {
            &mut tally.far
        };
        let hit = m
            .fruit
            .map(|_| (m.position_error * 1e3, m.radius_error.abs() * 1e3));
        let light_row = if lighting == Lighting::FrontLit { 0 } else { 1 };
        part.rows[light_row].add(hit);
        part.rows[if is_blocked { 3 } else { 2 }].add(hit);
        if let Some(f) = m.fruit {
            part.blocked_total += 1;
            if found.blocked[f] == is_blocked {
                part.blocked_right += 1;
            }
            part.vis_abs_err.push((found.visible[f] - vf).abs());
        }
    }
}

fn part_table(out: &mut String, p: &Part) {
    let _ = writeln!(
        out,
        "| Condition | Mai recognition | Mai position (mm) | Mai radius (mm) | apples scored | ours recognition | ours position mean / median (mm) | ours radius mean / median (mm) |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|");
    for (row, (label, mr, mp, mrad)) in p.rows.iter().zip(MAI) {
        if row.scored == 0 {
            let _ = writeln!(
                out,
                "| {label} | {mr:.1} % | {mp:.1} | {mrad:.1} | 0 | – | – | – |"
            );
            continue;
        }
        let errors = |v: &[f64]| {
            if v.is_empty() {
                "–".to_string()
            } else {
                format!("{:.2} / {:.2}", Row::mean(v), Row::median(v))
            }
        };
        let _ = writeln!(
            out,
            "| {label} | {mr:.1} % | {mp:.1} | {mrad:.1} | {} | {:.1} % ({}/{}) | {} | {} |",
            row.scored,
            row.rate(),
            row.found,
            row.scored,
            errors(&row.pos),
            errors(&row.rad),
        );
    }
    let found: usize = p.rows[..2].iter().map(|r| r.found).sum();
    let scored: usize = p.rows[..2].iter().map(|r| r.scored).sum();
    let _ = writeln!(
        out,
        "\nAll conditions: {:.1} % ({found}/{scored}). Fitted spheres with centre in this depth class {}, \
         false positives {} ({:.1} % of them). Blocked flag right on {}/{} found apples ({:.1} %); \
         mean |estimated − true visible fraction| {:.3}.\n",
        100.0 * found as f64 / scored.max(1) as f64,
        p.fruits,
        p.false_positives,
        100.0 * p.false_positives as f64 / p.fruits.max(1) as f64,
        p.blocked_right,
        p.blocked_total,
        100.0 * p.blocked_right as f64 / p.blocked_total.max(1) as f64,
        Row::mean(&p.vis_abs_err)
    );
}

fn table(out: &mut String, name: &str, t: &Tally) {
    let _ = writeln!(out, "### {name}\n");
    let _ = writeln!(
        out,
        "**Apples with centre depth {}–{} m** (the issue's range):\n",
        DEPTH_RANGE[0], DEPTH_RANGE[1]
    );
    part_table(out, &t.near);
    let _ = writeln!(
        out,
        "**Extra: apples outside {}–{} m** (centre depth < {} m or > {} m; not part of the target):\n",
        DEPTH_RANGE[0], DEPTH_RANGE[1], DEPTH_RANGE[0], DEPTH_RANGE[1]
    );
    part_table(out, &t.far);
    let _ = writeln!(
        out,
        "Seen apples not scored (fewer than the minimum points or < 10 % visible): {}; spheres matched to one of them (neither hit nor false positive): {}.",
        t.unscored, t.matched_unscored
    );
    let mut ms = t.stage_ms.clone();
    ms.sort_by(f64::total_cmp);
    let _ = writeln!(
        out,
        "Fruit stage per scene (fruit points → clusters → spheres, all threads, inside this run): median {:.1} ms, max {:.1} ms, on scenes of {}–{} points.",
        Row::median(&ms),
        ms.last().copied().unwrap_or(f64::NAN),
        t.points.iter().min().unwrap_or(&0),
        t.points.iter().max().unwrap_or(&0)
    );
    if !t.predict_ms.is_empty() {
        let _ = writeln!(
            out,
            "Classifier prediction before it (preprocess → segment → describe → classify → absorb → map): median {:.0} ms per scene.",
            Row::median(&t.predict_ms)
        );
    }
    let _ = writeln!(out);
}

/// Tree seeds of the training dataset recorded in the model (its manifest), if readable.
fn training_trees(model: &Model) -> Result<BTreeSet<u64>> {
    let dir = Path::new(&model.training.dataset);
    let path = dir.join("manifest.json");
    let bytes = std::fs::read(&path)
        .with_context(|| format!("reading the model's training manifest {}", path.display()))?;
    let m: Manifest =
        serde_json::from_slice(&bytes).with_context(|| format!("parsing {}", path.display()))?;
    Ok(m.scenes.iter().map(|s| s.tree_seed).collect())
}

fn main() -> Result<()> {
    let args = parse_args()?;
    let params = LocateParams::default();
    let model = match &args.model {
        Some(p) => {
            Some(Model::load(p).with_context(|| format!("loading the model {}", p.display()))?)
        }
        None => None,
    };
    let train_trees = match &model {
        Some(m) => training_trees(m)?,
        None => BTreeSet::new(),
    };
    let mut color = Tally::default();
    let mut classifier = Tally::default();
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
    let mut seeds = Vec::new();
    let mut skipped = Vec::new();
    let mut seed = args.seed;
    while seeds.len() < args.scenes {
        if train_trees.contains(&OrchardParams::from_seed(seed).tree_seed) {
            skipped.push(seed);
        } else {
            seeds.push(seed);
        }
        seed += 1;
    }
    for (i, &seed) in seeds.iter().enumerate() {
        let mut p = OrchardParams::from_seed(seed);
        p.view.lighting = Some(if i % 2 == 0 {
            Lighting::FrontLit
        } else {
            Lighting::BackLit
        });
        let scene = generate(&p)?;
        let found = color_method(&scene, &params)?;
        let by_model = match &model {
            Some(m) => Some(model_method(&scene, m, &params)?),
            None => None,
        };
        eprintln!(
            "scene {i} (seed {seed}): {} points, {} lit, {:.2} m, {} apples in truth, {} colour spheres ({:.1} ms), {} model spheres",
            scene.cloud.len(),
            scene.truth.sensor.light.lighting.name(),
            scene.truth.sensor.distance,
            scene.truth.apples.len(),
            found.spheres.len(),
            found.stage_ms,
            by_model.as_ref().map_or(0, |f| f.spheres.len()),
        );
        score(&mut color, &scene, &found, args.min_points);
        if let Some(f) = &by_model {
            score(&mut classifier, &scene, f, args.min_points);
        }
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
    let model_flag = match &args.model {
        Some(p) => format!(" --model {}", p.display()),
        None => " --no-model".into(),
    };
    let skipped_text = if skipped.is_empty() {
        String::new()
    } else {
        format!(
            " (seed{} {} skipped: its tree is in the model's training dataset)",
            if skipped.len() > 1 { "s" } else { "" },
            skipped
                .iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    let _ = writeln!(
        out,
        "Written by `cargo run --release --example fruits -- --scenes {} --seed {} --min-points {} --breakdown-scenes {}{model_flag}` \
         ({:.0} s). Scenes: `pomona::synth` orchard views, seeds {}{skipped_text}, Kinect v2 noise model, \
         camera 0.8–2.0 m from the trunk, lighting alternating front/back. Targets (issue 7): \
         position ≤ 3 mm, radius ≤ 1.5 mm, recognition ≥ 97 % in every condition, \"with Kinect \
         noise at 0.8–2.0 m\". Mai et al.'s numbers are from a real Kinect in a real orchard, ours \
         from a simulated one: the comparison is of form, not a like-for-like benchmark.\n\n\
         **Depth rule.** The camera stands 0.8–2.0 m from the trunk, so the apples lie about \
         0.5–3 m from it. Each method's main table scores the apples whose true centre depth \
         (sensor-frame z) lies in [0.8, 2.0] m; a second table scores all the others. Matching \
         (a fitted centre within r/2, one to one, nearest first) is done once against every seen \
         apple; a sphere matched to a seen but unscored apple is neither a hit nor a false \
         positive; an unmatched sphere is a false positive of the table its own centre depth falls \
         in.\n\n\
         Method (every table): `pomona::fruit::locate_fruits` with `LocateParams::default()`: \
         RANSAC spheres (MSAC, τ = 5 mm, r ∈ [25, 60] mm, p = 0.99, seed 0; n_min = \
         max(20, min(0.2·|cluster|, 40))), each kept only if it passes the line-of-sight test \
         (at most max(3, 0.05·inliers) scan points seen behind the front surface of a ball of \
         0.5 r, 10 mm margin) → geometric LM with \
         the noise-adaptive shell → sphere refit weighted by the depth-noise model \
         (σ_d ∝ z², lateral σ = 0.27 σ_d, scale from the residuals' MAD, Huber 2σ̂, rejection \
         3.5σ̂) → oblate spheroid under the same noise model (flattening prior b/a = 0.956 ± 0.05 \
         from the YCB apple mesh); the reported radius is the spheroid's equatorial radius. \
         The tables differ only in which points are fruit.\n",
        args.scenes,
        args.seed,
        args.min_points,
        args.breakdown_scenes,
        t0.elapsed().as_secs_f64(),
        seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
    );
    if let Some(p) = &args.model {
        table(
            &mut out,
            &format!(
                "Full pipeline (`pomona fruits SCAN --model {}`): classifier apple points → Euclidean clusters → RANSAC spheres",
                p.display()
            ),
            &classifier,
        );
    }
    table(
        &mut out,
        "Colour threshold (R − G, Otsu; no trained model) → Euclidean clusters → RANSAC spheres",
        &color,
    );
    table(
        &mut out,
        "Fitting floor: ground-truth apple points (one cluster per apple instance) → RANSAC spheres",
        &oracle,
    );
    if args.breakdown_scenes > 0 {
        let _ = writeln!(
            out,
            "### Error breakdown: the same estimator, one factor at a time (ground-truth apple points, first {} scenes)\n",
            args.breakdown_scenes.min(args.scenes)
        );
        out.push_str(&parts.markdown());
    }
    if let Some(parent) = args.out.parent() {
        std::fs::create_dir_all(parent)?;
    }
    pomona::atomic::write_bytes_atomic(&args.out, out.as_bytes())?;
    print!("{out}");
    eprintln!("wrote {}", args.out.display());
    Ok(())
}
