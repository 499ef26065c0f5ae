//! Mai et al. 2015, Table 1, on the synthetic orchard benchmark (issue 7 item 5).
//!
//! ```sh
//! cargo run --release --example fruits                 # writes experiments/results/fruits.md
//! cargo run --release --example fruits -- --scenes 8   # a quicker, smaller run
//! cargo run --release --example fruits -- --bound      # the information bound: fruit_bound.md
//! ```
//!
//! Each view's spheroid fits take gravity's "up" in the sensor frame from its camera pose (the
//! camera is pitched by up to about 30°; a robot knows this from its arm or an IMU), unless
//! `--up level` gives them the library default `[0, −1, 0]`; `--axis-prior SD|none` replaces
//! the default axis prior about it, `--no-shape-fits` leaves the breakdown's slow shape fits
//! out. `--shape-fit` adds the model path's optional last stage (`FruitOptions::shape_fit`,
//! `pomona::fruit::shape_fit`); `--shape-fit-gt` writes instead the shape fit against the
//! default spheroid on the ground-truth apple points (`shape_fit.rs`, with its settings flags).
//! `--no-verifier` makes the recall pass accept by its hand-written rules instead of the
//! learned verifier (`pomona::pipeline::fruit_verifier`, the default); `--verifier FILE` uses
//! another verifier file and `--verifier-thresholds RECALL,FIRST|off` other thresholds of its
//! forests; `--train-verifier OUT.json` trains it instead of writing the tables
//! (`verifier.rs`; `models/verifier.json` is written by `--train-verifier
//! models/verifier.json`).
//!
//! Scenes: `pomona::synth` orchard views (Kinect v2 model, depth noise σ = 1.5 mm·z², flying
//! pixels, grazing dropout), camera 0.8–2.0 m from the trunk, half front-lit and half back-lit
//! (alternating), test seeds from `--seed` upwards (the parameters were chosen on other seeds,
//! 1000+, with `--seed 1000`). A seed whose tree is in the training dataset of the model
//! (`datasets/orchard-small/manifest.json`) is skipped, so no table is scored on a tree the
//! classifier was trained on. Each scene is located three ways:
//! - **model**: what `pomona fruits SCAN --model M` runs (`pipeline::fruits::find_fruits`:
//!   classifier predict → apple points → Euclidean clusters → spheres, then the recall pass of
//!   `pipeline::fruit_points` for the apples the classifier missed: spheres on the unexplained
//!   points of the scan's fruit colour, kept when the scan around them confirms them), with
//!   `--model` (default `models/default.json`; `--no-model` leaves this table out,
//!   `--no-recall` the recall pass);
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

mod bias;
mod bound;
mod breakdown;
mod pairs;
mod shape_fit;
mod shape_oracle;
mod verifier;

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

/// The first calibration seed: `--fit-calibration` fits on these and above only (the tuning
/// seeds 1000 and 2000 and the held-out seeds 8000–13000 lie below).
const CALIBRATION_SEEDS: u64 = 20000;

/// Reweighting rounds of `--fit-calibration` (`fit_calibration`).
const CALIBRATION_ITERATIONS: usize = 40;

/// The issue's depth range (true centre depth z, metres) of the main tables.
const DEPTH_RANGE: [f64; 2] = [0.8, 2.0];

fn in_range(z: f64) -> bool {
    (DEPTH_RANGE[0]..=DEPTH_RANGE[1]).contains(&z)
}

/// A seen apple is scored when it has at least `min_points` returned points and at least 10 %
/// of its silhouette visible.
fn is_scored(a: &pomona::synth::orchard::AppleTruth, min_points: usize) -> bool {
    a.points_kept >= min_points && a.visible_fraction >= 0.1
}

/// The two rows (of Mai's four conditions) an apple counts in: its view's lighting, and
/// occluded < 50 % or > 50 % by its ground-truth blocked flag.
fn condition_rows(lighting: Lighting, blocked: bool) -> [usize; 2] {
    [
        if lighting == Lighting::FrontLit { 0 } else { 1 },
        if blocked { 3 } else { 2 },
    ]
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
    /// Print, per scene and in total, where the model path loses the points of the apples it
    /// misses (`--diagnose`).
    diagnose: bool,
    /// Leave the model path's recall pass out (`--no-recall`), to measure what it adds.
    no_recall: bool,
    /// Leave the model path's size-consistency step out (`--no-size`; with it the recall
    /// pass's small-apple step, which needs the scan's typical radius), to measure what they add.
    no_size: bool,
    /// Leave the model path's scan size prior out (`--no-scan-prior`: the second fit with the
    /// scan's own typical radius as a prior), to measure what it adds.
    no_scan_prior: bool,
    /// The size prior of the extra fitting-floor table and breakdown rows (`--size-prior
    /// MEAN_DIAM,SD_DIAM` in metres, or `fuji`, the default: the generator's own distribution).
    size_prior: pomona::fruit::SizePrior,
    /// Write the information bound of every scored apple instead of the tables (`--bound`,
    /// to `experiments/results/fruit_bound.md` unless `-o` names another file than fruits.md).
    bound: bool,
    /// Where every path's spheroid takes "up" (its axis start and the axis prior's mean) from
    /// (`--up pose|level`): `pose`, the scene's gravity in the sensor frame from the camera
    /// pose (what a robot knows from its arm or an IMU; not per-apple truth), or `level`, the
    /// library default `[0, −1, 0]` (a level camera). Default `pose`.
    up_from_pose: bool,
    /// `--axis-prior SD|none`: replaces the default's axis prior (radians about "up").
    axis_prior: Option<Option<f64>>,
    /// Leave the breakdown's shape fits (`shape_oracle`) out (`--no-shape-fits`; about a
    /// minute less on 4 scenes).
    no_shape_fits: bool,
    /// `--shape spheroid|fuji`: every path's final fit, the spheroid (default) or the Fuji
    /// template (`LocateParams::template`, axis prior 0.35 rad about the same "up").
    shape: Option<pomona::fruit::FruitShape>,
    /// `--bias-records FILE`: write one row per found apple of the model path (its
    /// observables and its errors in the estimator's frame; the `bias` module).
    bias_records: Option<PathBuf>,
    /// `--bias-report A.tsv,B.tsv[,…]`: read record files, write the cross-fitted bias report
    /// to `-o` (default `experiments/results/fruit_bias.md`) and run no scenes (the `bias`
    /// module).
    bias_report: Option<Vec<String>>,
    /// `--bias-fit-on C.tsv,D.tsv`: with `--bias-report`, also every correction fitted on
    /// these record files and applied to the report's.
    bias_fit_on: Option<Vec<String>>,
    /// `--fit-calibration OUT.json`: run the model path without its calibration on
    /// calibration seeds (20000 and up only), fit `pipeline::fruit_calibration` to the found
    /// apples' errors and write the calibration file (models/fruit_calibration.json).
    fit_calibration: Option<PathBuf>,
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        scenes: 24,
        seed: 0,
        min_points: 30,
        out: PathBuf::from("experiments/results/fruits.md"),
        model: Some(PathBuf::from("models/default.json")),
        breakdown_scenes: 4,
        diagnose: false,
        no_recall: false,
        no_size: false,
        no_scan_prior: false,
        size_prior: pomona::fruit::SizePrior::fuji(),
        bound: false,
        up_from_pose: true,
        axis_prior: None,
        no_shape_fits: false,
        shape: None,
        bias_records: None,
        bias_report: None,
        bias_fit_on: None,
        fit_calibration: None,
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
            "--diagnose" => a.diagnose = true,
            "--no-recall" => a.no_recall = true,
            "--no-shape" => {} // model_method: the recall pass without its shape rules
            "--no-session13-recall" => {} // model_method: the recall pass of session 12
            "--local-proposals" => {} // main: `MultiSphereParams::local` on (off by default)
            "--no-front-facing" => {} // model_method: `RecallParams::front_facing` off
            "--no-two-sphere" => {} // model_method: `RecallParams::two_sphere` off
            "--pair-errors" => {} // main: PAIR lines, the `pairs` module
            "--no-support" => {} // model_method: the support refit off
            "--shape-fit-gt" => {} // main: the shape fit on ground-truth points (`shape_fit`)
            "--shape-fit" => {} // model_method: `FruitOptions::shape_fit` on
            "--shape-fit-best-mode" | "--shape-fit-no-polish" => {} // shape_fit::params_from_args
            "--shape-fit-free"
            | "--shape-fit-residual"
            | "--shape-fit-iterations"
            | "--shape-fit-below-visible"
            | "--shape-fit-polish-points"
            | "--shape-fit-cone"
            | "--shape-fit-azimuths"
            | "--shape-fit-axis-sd"
            | "--shape-fit-points"
            | "--shape-fit-model-sd" => {
                val()?; // shape_fit::params_from_args reads them
            }
            "--no-recover" => {} // model_method: the support refit's own-point recovery off
            "--no-facing" => {}  // model_method: the support refit keeps back-facing inliers
            "--facing" => {
                val()?; // model_method: `SupportParams::min_facing`
            }
            "--no-verifier" => {} // model_method: the recall pass's rules decide
            "--train-verifier"
            | "--verifier"
            | "--train-scenes"
            | "--train-extra"
            | "--val-scenes"
            | "--verifier-dump"
            | "--verifier-thresholds" => {
                val()?; // main / model_method / verifier.rs read them
            }
            "--size-refit-ratio" | "--scan-prior-sd" | "--recover" | "--fragments" => {
                val()?; // model_method reads them
            }
            "--bias-records" => a.bias_records = Some(PathBuf::from(val()?)),
            "--bias-report" => {
                a.bias_report = Some(val()?.split(',').map(str::to_string).collect());
            }
            "--bias-fit-on" => {
                a.bias_fit_on = Some(val()?.split(',').map(str::to_string).collect());
            }
            "--fit-calibration" => a.fit_calibration = Some(PathBuf::from(val()?)),
            "--no-calibration" => {} // model_method: `FruitOptions::calibration` off
            "--no-size" => a.no_size = true,
            "--no-scan-prior" => a.no_scan_prior = true,
            "--size-prior" => a.size_prior = parse_size_prior(&val()?)?,
            "--bound" => a.bound = true,
            "--no-shape-fits" => a.no_shape_fits = true,
            "--shape" => {
                a.shape = match val()?.as_str() {
                    "spheroid" => None,
                    "fuji" => Some(pomona::fruit::FruitShape::fuji()),
                    v => bail!("--shape {v}: expected spheroid or fuji"),
                }
            }
            "--up" => {
                a.up_from_pose = match val()?.as_str() {
                    "pose" => true,
                    "level" => false,
                    v => bail!("--up {v}: expected pose or level"),
                }
            }
            "--axis-prior" => {
                a.axis_prior = Some(match val()?.as_str() {
                    "none" => None,
                    v => Some(v.parse()?),
                })
            }
            _ => bail!(
                "unknown argument {flag} (--scenes N --seed S --min-points K -o OUT --model M --no-model --breakdown-scenes B --diagnose --no-recall --no-shape --no-size --no-scan-prior --size-prior MEAN,SD|fuji --fragments JOIN_MM,MIN_INLIERS|off --bound --up pose|level --axis-prior SD|none --no-shape-fits --shape spheroid|fuji --no-support --no-recover --recover MM,DEG,SHARE|off --no-facing --facing COS --bias-records FILE --bias-report A.tsv,B.tsv --bias-fit-on C.tsv,D.tsv --no-calibration --fit-calibration OUT.json --no-verifier --verifier FILE|embedded --verifier-thresholds R,F|off --train-verifier OUT [--train-scenes N --train-extra K --val-scenes M --verifier-dump CSV])"
            ),
        }
    }
    if a.bound && a.out == Path::new("experiments/results/fruits.md") {
        a.out = PathBuf::from("experiments/results/fruit_bound.md");
    }
    if a.bias_report.is_some() && a.out == Path::new("experiments/results/fruits.md") {
        a.out = PathBuf::from("experiments/results/fruit_bias.md");
    }
    Ok(a)
}

/// `fuji` or `MEAN_DIAM,SD_DIAM` (metres).
fn parse_size_prior(v: &str) -> Result<pomona::fruit::SizePrior> {
    if v.eq_ignore_ascii_case("fuji") {
        return Ok(pomona::fruit::SizePrior::fuji());
    }
    let (m, sd) = v
        .split_once(',')
        .with_context(|| format!("--size-prior {v}: expected MEAN_DIAM,SD_DIAM or fuji"))?;
    let p = pomona::fruit::SizePrior::new(m.trim().parse()?, sd.trim().parse()?);
    p.validate()?;
    Ok(p)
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

/// The default [`LocateParams`] with `size_prior`, for one scene with its gravity as "up"
/// ([`scene_params`] from the pose): the ground-truth path's estimator as the bound and
/// shape-fit reports compare it.
fn default_params_with_size(
    scene: &pomona::synth::OrchardScene,
    size_prior: Option<pomona::fruit::SizePrior>,
) -> LocateParams {
    scene_params(
        &LocateParams {
            size_prior,
            ..LocateParams::default()
        },
        scene,
        true,
    )
}

/// The scene's apples that returned at least one point, and their true spheres.
fn seen_apples(
    scene: &pomona::synth::OrchardScene,
) -> (Vec<&pomona::synth::orchard::AppleTruth>, Vec<Sphere>) {
    let seen: Vec<&pomona::synth::orchard::AppleTruth> = scene
        .truth
        .apples
        .iter()
        .filter(|a| a.points_kept > 0)
        .collect();
    let truth = seen.iter().map(|a| truth_sphere(a)).collect();
    (seen, truth)
}

/// `params` for one scene: with `from_pose`, the spheroid's "up" is the scene's gravity
/// ([`sensor_up`]) instead of the level camera's `[0, −1, 0]`.
fn scene_params(
    params: &LocateParams,
    scene: &pomona::synth::OrchardScene,
    from_pose: bool,
) -> LocateParams {
    if !from_pose {
        return *params;
    }
    LocateParams {
        spheroid: params.spheroid.map(|sp| pomona::fruit::SpheroidParams {
            up: breakdown::sensor_up(scene),
            ..sp
        }),
        template: params.template.map(|t| pomona::fruit::TemplateParams {
            up: breakdown::sensor_up(scene),
            ..t
        }),
        ..*params
    }
}

/// The wood cue's settings, for a row name.
fn cue_text(c: &pomona::fruit::WoodCueParams) -> String {
    format!(
        "reach r + {:.0} mm, tilt ≤ {:.2} rad, patch {:.0} mm of ≥ {} points, axis prior {:.2} rad",
        c.reach * 1e3,
        c.max_tilt,
        c.patch * 1e3,
        c.min_points,
        c.prior_sd
    )
}

/// A true apple as the sphere the fits are scored against (its centre and nominal radius).
/// Writes a results file (atomically, its folder created) and echoes it to stdout.
fn write_results(path: &Path, text: &str) -> Result<()> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent)?;
    }
    pomona::atomic::write_bytes_atomic(path, text.as_bytes())?;
    print!("{text}");
    eprintln!("wrote {}", path.display());
    Ok(())
}

fn truth_sphere(a: &pomona::synth::orchard::AppleTruth) -> Sphere {
    Sphere {
        center: a.centre,
        radius: a.radius,
    }
}

/// The path `pomona fruits SCAN --model M` runs: classifier prediction, the fruit stage on the
/// apple-labelled input points, then the recall pass for the apples the classifier missed
/// (`pipeline::fruit_points`; `recall = false` leaves it out). The blocked flag is the one the
/// CLI reports; the stage time is the spheres and the recall pass together.
fn model_method(
    scene: &pomona::synth::OrchardScene,
    model: &Model,
    params: &LocateParams,
    recall: bool,
    size: bool,
    scan_prior: bool,
) -> Result<(Found, pomona::pipeline::fruits::FruitScene)> {
    let mut opts = FruitOptions {
        method: FruitMethod::Model,
        locate: *params,
        ..FruitOptions::default()
    };
    if !recall {
        opts.recall = None;
    }
    if std::env::args().any(|a| a == "--no-shape") {
        opts.recall.iter_mut().for_each(|r| r.shape = None); // without the shape rules
    }
    if std::env::args().any(|a| a == "--no-front-facing") {
        opts.recall.iter_mut().for_each(|r| r.front_facing = None);
    }
    if std::env::args().any(|a| a == "--no-two-sphere") {
        opts.recall.iter_mut().for_each(|r| r.two_sphere = false);
    }
    if std::env::args().any(|a| a == "--no-session13-recall") {
        // The recall pass as session 12 left it (fruit_points, step 8 off).
        for r in opts.recall.iter_mut() {
            if let Some(c) = r.chroma.as_mut() {
                c.flat_se = None;
                c.first_split = None;
            }
            if let Some(sp) = r.small.as_mut() {
                sp.min_shell_colour = 0.8;
            }
        }
    }
    if !size {
        opts.size = None;
    }
    if !scan_prior {
        opts.scan_prior = None;
    }
    if std::env::args().any(|a| a == "--no-support") {
        opts.support = None;
    }
    if std::env::args().any(|a| a == "--shape-fit") {
        opts.shape_fit = Some(shape_fit::params_from_args()?);
    }
    if std::env::args().any(|a| a == "--no-recover") {
        opts.support.iter_mut().for_each(|sp| sp.recover = None);
    }
    if std::env::args().any(|a| a == "--no-facing") {
        opts.support.iter_mut().for_each(|sp| sp.min_facing = None);
    }
    if std::env::args().any(|a| a == "--no-calibration" || a == "--fit-calibration") {
        opts.calibration = None; // a calibration is fitted on the uncalibrated path
    }
    // `--verifier PATH|embedded`: the recall pass's learned verifier
    // (`pipeline::fruit_verifier`); `--no-verifier` (and training it) leaves it out.
    if std::env::args().any(|a| a == "--no-verifier" || a == "--train-verifier") {
        opts.recall.iter_mut().for_each(|r| r.verifier = None);
    } else if let Some(v) = verifier_arg()? {
        opts.recall.iter_mut().for_each(|r| r.verifier = Some(v));
    }
    // `--size-refit-ratio R`, `--scan-prior-sd S`: other values of those defaults.
    let argv: Vec<String> = std::env::args().collect();
    for w in argv.windows(2) {
        match w[0].as_str() {
            "--size-refit-ratio" => {
                for sp in opts.size.iter_mut() {
                    sp.refit_ratio = w[1].parse()?;
                }
            }
            "--scan-prior-sd" if opts.scan_prior.is_some() => opts.scan_prior = Some(w[1].parse()?),
            // `--facing COS`: the support refit's `SupportParams::min_facing`.
            "--facing" => {
                let m: f64 = w[1].parse()?;
                opts.support
                    .iter_mut()
                    .for_each(|sp| sp.min_facing = Some(m));
            }
            // `--fragments JOIN_MM,MIN_INLIERS|off`: the small-apple step's fragment round
            // (`SmallParams::fragments`, `pipeline::fruit_fragments`).
            "--fragments" => {
                let fp = if w[1] == "off" {
                    None
                } else {
                    let (j, m) = w[1].split_once(',').with_context(|| {
                        format!("--fragments {}: expected JOIN_MM,MIN_INLIERS|off", w[1])
                    })?;
                    Some(pomona::pipeline::fruit_fragments::FragmentParams {
                        join: j.parse::<f64>()? * 1e-3,
                        min_inliers: m.parse()?,
                    })
                };
                for r in opts.recall.iter_mut() {
                    if let Some(sp) = r.small.as_mut() {
                        sp.fragments = fp;
                    }
                }
            }
            // `--recover MM,DEG,SHARE`: the support refit's own-point recovery
            // (`RecoverParams`: shell in mm, largest angle from the pole in degrees, chroma
            // share); `--recover off` (or `--no-recover`) leaves it out.
            "--recover" => {
                let rp = if w[1] == "off" {
                    None
                } else {
                    let v: Vec<f64> = w[1]
                        .split(',')
                        .map(str::parse)
                        .collect::<std::result::Result<_, _>>()?;
                    let [mm, deg, share] = v[..] else {
                        bail!("--recover {}: expected MM,DEG,SHARE or off", w[1]);
                    };
                    Some(pomona::pipeline::fruit_support::RecoverParams {
                        shell: mm * 1e-3,
                        max_angle: deg.to_radians(),
                        chroma_share: share,
                    })
                };
                for sp in opts.support.iter_mut() {
                    sp.recover = rp;
                }
            }
            _ => {}
        }
    }
    let fs = find_fruits(&scene.cloud, Some(model), &opts)?;
    if let Some(r) = &fs.shape_fit {
        let sec: f64 = fs
            .timings
            .iter()
            .filter(|t| t.stage == "shape fit")
            .map(|t| t.seconds)
            .sum();
        eprintln!(
            "shape fit: {} refitted, {} kept, {} points, {} ray evaluations, {:.1} ms",
            r.refitted,
            r.kept,
            r.points,
            r.evaluations,
            sec * 1e3
        );
    }
    if fs.calibrated > 0 {
        let sec: f64 = fs
            .timings
            .iter()
            .filter(|t| t.stage == "calibration")
            .map(|t| t.seconds)
            .sum();
        eprintln!("calibration: {} fruits, {:.3} ms", fs.calibrated, sec * 1e3);
    }
    let secs = |name: &str| -> f64 {
        fs.timings
            .iter()
            .filter(|t| t.stage == name)
            .map(|t| t.seconds)
            .sum()
    };
    if std::env::args().any(|a| a == "--diagnose") {
        // The recall pass's own time (its verifier features and scores included).
        eprintln!(
            "STAGE recall {:.2} ms (fragment round {:.2} ms)",
            secs("recall") * 1e3,
            fs.recall.as_ref().map_or(0.0, |r| r.fragment_seconds) * 1e3
        );
        if let Some(r) = &fs.support {
            eprintln!(
                "STAGE support {:.2} ms: {} refitted, {} inliers removed, {} recovered",
                secs("support") * 1e3,
                r.refitted,
                r.removed,
                r.recovered
            );
        }
    }
    let found = Found {
        spheres: fs.located.iter().map(|f| f.sphere).collect(),
        visible: fs.fruits.iter().map(|f| f.visible_fraction).collect(),
        blocked: fs.fruits.iter().map(|f| f.blocked).collect(),
        stage_ms: (secs("spheres")
            + secs("scan size prior")
            + secs("recall")
            + secs("size")
            + secs("support")
            + secs("calibration"))
            * 1e3,
        predict_ms: Some(secs("fruit points") * 1e3),
    };
    Ok((found, fs))
}

/// The verifier `--verifier PATH|embedded` names, loaded once (leaked: it lives as long as
/// the run).
fn verifier_arg() -> Result<Option<&'static pomona::pipeline::fruit_verifier::Verifier>> {
    use pomona::pipeline::fruit_verifier::Verifier;
    static CELL: std::sync::OnceLock<Option<&'static Verifier>> = std::sync::OnceLock::new();
    if let Some(v) = CELL.get() {
        return Ok(*v);
    }
    let argv: Vec<String> = std::env::args().collect();
    let value = |flag: &str| argv.windows(2).find(|w| w[0] == flag).map(|w| w[1].clone());
    let mut v = match value("--verifier") {
        None => None,
        Some(w) if w == "embedded" => Some(Verifier::embedded()?.clone()),
        Some(w) => Some(Verifier::load(Path::new(&w))?),
    };
    // `--verifier-thresholds RECALL,FIRST` (FIRST `off`: no first-pass stage): other
    // operating points of the same forests.
    if let (Some(t), Some(v)) = (value("--verifier-thresholds"), v.as_mut()) {
        let (r, f) = t
            .split_once(',')
            .with_context(|| format!("--verifier-thresholds {t}: expected RECALL,FIRST|off"))?;
        v.recall.threshold = r.parse()?;
        if f == "off" {
            v.first_pass = None;
        } else if let Some(st) = v.first_pass.as_mut() {
            st.threshold = f.parse()?;
        }
    }
    let v = v.map(|v| &*Box::leak(Box::new(v)));
    Ok(*CELL.get_or_init(|| v))
}

/// Where the model path loses the points of the scored apples (centre depth in the issue's
/// range), split into the apples it found and those it missed: how many of an apple's true
/// points it took as fruit, and, for the others, the class the classifier gave them and
/// whether their segment was mostly apple (an apple segment classified as something else) or
/// mostly not (apple points merged into a leaf or branch segment); `other` points are split
/// into those outside the model's depth window and the rest (SOR outliers, unreached points).
#[derive(Default)]
struct Diagnosis {
    /// [found, missed]: apples, true points, points taken as fruit, points labelled leaf or
    /// branch in an apple-majority segment, the same in a non-apple-majority segment, other
    /// outside the depth window, other inside it, points with the recall pass's fruit colour,
    /// points that were recall candidates.
    rows: [[usize; 9]; 2],
    /// [found, missed] apples by the fraction of their points taken as fruit: < 10 %,
    /// 10–50 %, 50–90 %, ≥ 90 %.
    recall_hist: [[usize; 4]; 2],
}

impl Diagnosis {
    fn add(
        &mut self,
        scene: &pomona::synth::OrchardScene,
        found: &Found,
        fs: &pomona::pipeline::fruits::FruitScene,
        model: &Model,
        min_points: usize,
    ) {
        let cloud = &scene.cloud;
        let (Some(labels), Some(inst), Some(pred)) =
            (&cloud.labels, &cloud.instances, &fs.prediction)
        else {
            return;
        };
        let apple = pomona::Class::Apple.id();
        let mut fruit = vec![false; cloud.len()];
        for &r in &fs.fruit_rows {
            fruit[r] = true;
        }
        let mut cand = vec![false; cloud.len()];
        let thr = fs.recall.as_ref().map_or(f64::INFINITY, |r| {
            for &i in &r.candidate_points {
                cand[i] = true;
            }
            r.threshold
        });
        let colours = cloud.colors.clone().unwrap_or_default();
        // Ground-truth apple share of every predicted segment (over its input points).
        let nseg = pred.segments.len();
        let mut seg_tot = vec![0usize; nseg];
        let mut seg_apple = vec![0usize; nseg];
        for (i, &s) in pred.point_segments.iter().enumerate() {
            if s >= 0 {
                seg_tot[s as usize] += 1;
                if labels[i] == apple {
                    seg_apple[s as usize] += 1;
                }
            }
        }
        let window = model.pipeline.preprocess.depth.map(|d| (d.lo, d.hi));
        let truth: Vec<Sphere> = scene.truth.apples.iter().map(truth_sphere).collect();
        let (matches, _) = match_spheres(&found.spheres, &truth);
        if let Some(r) = &fs.recall {
            for c in &r.candidates {
                let s = c.fruit.sphere;
                let hit = scene.truth.apples.iter().find(|a| {
                    a.points_kept > 0
                        && Sphere::center_distance(&s, &truth_sphere(a)) < 0.5 * a.radius
                });
                let e = &c.evidence;
                // Which apple it lies on, whether a final fruit matched that apple, and
                // whether the apple is scored (to tell rejected candidates on missed apples).
                let (hit_inst, hit_matched, hit_scored) = scene
                    .truth
                    .apples
                    .iter()
                    .zip(&matches)
                    .find(|(a, _)| {
                        a.points_kept > 0
                            && Sphere::center_distance(&s, &truth_sphere(a)) < 0.5 * a.radius
                    })
                    .map_or((-1, false, false), |(a, m)| {
                        (
                            a.instance,
                            m.fruit.is_some(),
                            a.points_kept >= min_points
                                && a.visible_fraction >= 0.1
                                && in_range(a.centre[2]),
                        )
                    });
                let mut gt = [0usize; 4];
                for &i in &c.fruit.inliers {
                    if let Some(k) = pomona::Class::from_id(labels[i]) {
                        gt[k.id() as usize] += 1;
                    }
                }
                let shape = pomona::pipeline::fruit_shape::shape_evidence(
                    &cloud.positions,
                    &c.fruit.inliers,
                    &s,
                    [0.0; 3],
                );
                eprintln!(
                    "CAND se={:.2},{:.2} small={} curv={:.2},{:.2} gta={} gtb={} gtl={} gto={} tp={} z={:.2} acc={} inl={} app={:.2} br={:.2} leaf={:.2} oth={:.2} shell={} shellcol={:.2} round={:.2} csh={:.2} amed={:.1} lmed={:.1} rg={:.1} vis={:.2} rms={:.4} r={:.4} thr={:.1} need={:.2},{:.2} why={} typ={:.4} chroma={:.3} cmed={:.3} apple={} matched={} scored={} score={:.3} ff={:.2} frag={}",
                    shape.curvature_se[0],
                    shape.curvature_se[1],
                    u8::from(c.small),
                    shape.curvature[0],
                    shape.curvature[1],
                    gt[0],
                    gt[1],
                    gt[2],
                    gt[3],
                    u8::from(hit.is_some()),
                    s.center[2],
                    u8::from(c.accepted),
                    e.inliers,
                    e.class_share[0],
                    e.class_share[1],
                    e.class_share[2],
                    e.class_share[3],
                    e.shell_points,
                    e.shell_colour,
                    e.roundness,
                    e.cluster_share,
                    r.medians.0.unwrap_or(f64::NAN),
                    r.medians.1.unwrap_or(f64::NAN),
                    e.mean_rg,
                    c.fruit.visible_fraction,
                    c.fruit.rms,
                    s.radius,
                    r.threshold,
                    c.shell_needed,
                    c.share_needed,
                    c.rejected_by().unwrap_or("-"),
                    fs.typical_radius.unwrap_or(f64::NAN),
                    e.chroma,
                    r.chroma_medians.0.unwrap_or(f64::NAN),
                    hit_inst,
                    u8::from(hit_matched),
                    u8::from(hit_scored),
                    c.score.unwrap_or(f64::NAN),
                    // Share of the inliers on the sphere's sensor-facing half.
                    c.fruit
                        .inliers
                        .iter()
                        .filter(|&&i| {
                            let p = cloud.positions[i];
                            (0..3)
                                .map(|k| (p[k] - s.center[k]) * -s.center[k])
                                .sum::<f64>()
                                > 0.0
                        })
                        .count() as f64
                        / c.fruit.inliers.len().max(1) as f64,
                    u8::from(c.fragment)
                );
            }
        }
        let mut rows_of: std::collections::HashMap<i32, Vec<usize>> = Default::default();
        for i in 0..cloud.len() {
            if labels[i] == apple && inst[i] >= 0 {
                rows_of.entry(inst[i]).or_default().push(i);
            }
        }
        if let Some(r) = &fs.recall {
            for c in &r.dropped {
                let s = c.fruit.sphere;
                let hit = scene.truth.apples.iter().find(|a| {
                    a.points_kept > 0
                        && Sphere::center_distance(&s, &truth_sphere(a)) < 0.5 * a.radius
                });
                let e = &c.evidence;
                eprintln!(
                    "DROP tp={} z={:.2} inl={} shell={} shellcol={:.2} curv={:.2},{:.2} se={:.2},{:.2} by-instance [{}] truth-pts {} why={} chroma={:.3} cmed={:.3} clmed={:.3}",
                    u8::from(hit.is_some()),
                    s.center[2],
                    e.inliers,
                    e.shell_points,
                    e.shell_colour,
                    e.shape.curvature[0],
                    e.shape.curvature[1],
                    e.shape.curvature_se[0],
                    e.shape.curvature_se[1],
                    instances_of(&c.fruit.inliers, inst, labels),
                    hit.map_or(0, |a| a.points_kept),
                    if c.rules_accepted {
                        "verifier"
                    } else if c.colour_ok {
                        "shape"
                    } else {
                        "leaf-colour"
                    },
                    e.chroma,
                    r.chroma_medians.0.unwrap_or(f64::NAN),
                    r.chroma_medians.1.unwrap_or(f64::NAN)
                );
            }
        }
        fp_lines(scene, found, fs);
        let first_rows: Vec<usize> = (0..pred.labels.len())
            .filter(|&i| pred.labels[i] == apple)
            .collect();
        let first_clusters = cluster_points(
            &cloud.positions,
            &first_rows,
            &LocateParams::default().clusters,
        )
        .unwrap_or_default();
        let cand_clusters = fs.recall.as_ref().map_or(Vec::new(), |r| {
            cluster_points(
                &cloud.positions,
                &r.candidate_points,
                &LocateParams::default().clusters,
            )
            .unwrap_or_default()
        });
        for (a, m) in scene.truth.apples.iter().zip(&matches) {
            if a.points_kept < min_points || a.visible_fraction < 0.1 || !in_range(a.centre[2]) {
                continue;
            }
            let k = usize::from(m.fruit.is_none());
            let rows = rows_of.get(&a.instance).map_or(&[][..], |v| &v[..]);
            let r = &mut self.rows[k];
            r[0] += 1;
            r[1] += rows.len();
            let mut taken = 0;
            for &i in rows {
                if let Some(c) = colours.get(i) {
                    let rg = (c[0] * 255.0).round() - (c[1] * 255.0).round();
                    if rg > thr {
                        r[7] += 1;
                    }
                }
                if cand[i] {
                    r[8] += 1;
                }
                if fruit[i] {
                    taken += 1;
                    continue;
                }
                let s = pred.point_segments[i];
                if s >= 0 {
                    let s = s as usize;
                    if 2 * seg_apple[s] >= seg_tot[s] {
                        r[3] += 1;
                    } else {
                        r[4] += 1;
                    }
                } else {
                    let z = cloud.positions[i][2];
                    match window {
                        Some((lo, hi)) if !(lo..=hi).contains(&z) => r[5] += 1,
                        _ => r[6] += 1,
                    }
                }
            }
            r[2] += taken;
            let f = taken as f64 / rows.len().max(1) as f64;
            if k == 1 {
                let t = truth_sphere(a);
                let nearest = |v: &mut dyn Iterator<Item = Sphere>| {
                    v.map(|s| s.center_distance(&t) / a.radius)
                        .fold(f64::INFINITY, f64::min)
                };
                let first = nearest(&mut fs.located.iter().map(|f| f.sphere));
                let cands = fs.recall.as_ref().map_or(f64::INFINITY, |r| {
                    nearest(&mut r.candidates.iter().map(|c| c.fruit.sphere))
                });
                eprintln!(
                    "MISS inst={} c=({:.3},{:.3}) z={:.2} vis={:.2} pts={} taken={} colour={} cand={} nearest fitted {:.2} r, nearest candidate {:.2} r",
                    a.instance,
                    a.centre[0],
                    a.centre[1],
                    a.centre[2],
                    a.visible_fraction,
                    rows.len(),
                    taken,
                    rows.iter()
                        .filter(|&&i| colours
                            .get(i)
                            .is_some_and(|c| (c[0] * 255.0).round() - (c[1] * 255.0).round() > thr))
                        .count(),
                    rows.iter().filter(|&&i| cand[i]).count(),
                    first,
                    cands
                );
                let in_clusters = |cl: &[Vec<usize>]| -> String {
                    let mut v: Vec<(usize, usize)> = cl
                        .iter()
                        .map(|c| {
                            (
                                c.iter()
                                    .filter(|&&i| inst[i] == a.instance && labels[i] == apple)
                                    .count(),
                                c.len(),
                            )
                        })
                        .filter(|&(k, _)| k > 0)
                        .collect();
                    v.sort_unstable_by(|x, y| y.cmp(x));
                    v.iter()
                        .map(|(k, n)| format!("{k}/{n}"))
                        .collect::<Vec<_>>()
                        .join(",")
                };
                let nearest_sphere = fs.located.iter().min_by(|x, y| {
                    x.sphere
                        .center_distance(&t)
                        .total_cmp(&y.sphere.center_distance(&t))
                });
                let spans = nearest_sphere
                    .map_or(String::new(), |f| instances_of(&f.inliers, inst, labels));
                eprintln!(
                    "  MISSDETAIL r={:.4} first-clusters [{}] cand-clusters [{}] nearest sphere r={:.4} inliers by instance [{}] (this {})",
                    a.radius,
                    in_clusters(&first_clusters),
                    in_clusters(&cand_clusters),
                    nearest_sphere.map_or(f64::NAN, |f| f.sphere.radius),
                    spans,
                    a.instance
                );
                // The apple's candidate points as 12.5 mm fragments (every size), and the
                // candidate-point clusters at 25 and 40 mm holding them (apple share / size).
                let own: Vec<usize> = rows.iter().copied().filter(|&i| cand[i]).collect();
                let frag = |rows: &[usize], tol: f64| {
                    cluster_points(
                        &cloud.positions,
                        rows,
                        &pomona::segment::EuclideanParams {
                            tolerance: tol,
                            min_size: 1,
                            max_size: usize::MAX,
                        },
                    )
                    .unwrap_or_default()
                };
                let mut sizes: Vec<usize> = frag(&own, 0.0125).iter().map(Vec::len).collect();
                sizes.sort_unstable_by(|x, y| y.cmp(x));
                let all_cand: Vec<usize> = fs
                    .recall
                    .as_ref()
                    .map_or(Vec::new(), |r| r.candidate_points.clone());
                eprintln!(
                    "  MISSFRAG own-fragments {:?} at25 [{}] at40 [{}]",
                    sizes,
                    in_clusters(&frag(&all_cand, 0.025)),
                    in_clusters(&frag(&all_cand, 0.04))
                );
            }
            let b = if f < 0.1 {
                0
            } else if f < 0.5 {
                1
            } else if f < 0.9 {
                2
            } else {
                3
            };
            self.recall_hist[k][b] += 1;
        }
    }

    fn print(&self, what: &str) {
        for (k, name) in ["found", "missed"].iter().enumerate() {
            let r = &self.rows[k];
            let pct = |v: usize| 100.0 * v as f64 / r[1].max(1) as f64;
            let h = &self.recall_hist[k];
            eprintln!(
                "DIAGNOSE {what}: {name} {} apples, {} true points: fruit {:.1} %, non-fruit in apple-majority segment {:.1} %, in non-apple segment {:.1} %, outside depth window {:.1} %, unreached in window {:.1} %, fruit colour {:.1} %, recall candidates {:.1} %; apples by share taken <10 % {} / 10-50 % {} / 50-90 % {} / >=90 % {}",
                r[0],
                r[1],
                pct(r[2]),
                pct(r[3]),
                pct(r[4]),
                pct(r[5]),
                pct(r[6]),
                pct(r[7]),
                pct(r[8]),
                h[0],
                h[1],
                h[2],
                h[3]
            );
        }
    }
}

/// Inlier counts by ground-truth apple instance (largest first, `-1` for non-apple points).
fn instances_of(inliers: &[usize], inst: &[i32], labels: &[i32]) -> String {
    let mut by: std::collections::BTreeMap<i32, usize> = Default::default();
    for &i in inliers {
        let k = if labels[i] == pomona::Class::Apple.id() {
            inst[i]
        } else {
            -1
        };
        *by.entry(k).or_default() += 1;
    }
    let mut v: Vec<(usize, i32)> = by.into_iter().map(|(k, n)| (n, k)).collect();
    v.sort_unstable_by(|x, y| y.cmp(x));
    v.iter()
        .map(|(n, k)| format!("{k}:{n}"))
        .collect::<Vec<_>>()
        .join(",")
}

/// `--diagnose`: one line per false positive of the model path (a sphere matched to no seen
/// apple): pass, depth, radius, inliers by ground-truth instance, the nearest seen apple.
fn fp_lines(
    scene: &pomona::synth::OrchardScene,
    found: &Found,
    fs: &pomona::pipeline::fruits::FruitScene,
) {
    let cloud = &scene.cloud;
    let (Some(labels), Some(inst)) = (&cloud.labels, &cloud.instances) else {
        return;
    };
    let (seen, truth) = seen_apples(scene);
    let (matches, _) = match_spheres(&found.spheres, &truth);
    let mut used = vec![None; found.spheres.len()];
    for (t, m) in matches.iter().enumerate() {
        if let Some(f) = m.fruit {
            used[f] = Some(t);
        }
    }
    let recalled = fs.recall.as_ref().map_or(0, |r| r.accepted().count());
    let first_n = fs.located.len() - recalled;
    let thr = fs.recall.as_ref().map_or(f64::INFINITY, |r| r.threshold);
    let colours = cloud.colors.clone().unwrap_or_default();
    for (k, f) in fs.located.iter().enumerate() {
        let s = f.sphere;
        // Shell colour as the recall pass measures it (8 mm shell, sensor-facing half).
        let (mut shell, mut red) = (0usize, 0usize);
        let mut shell_labels = [0usize; 4];
        for (j, p) in cloud.positions.iter().enumerate() {
            let d = [p[0] - s.center[0], p[1] - s.center[1], p[2] - s.center[2]];
            let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            if (dist - s.radius).abs() < 0.008
                && -(d[0] * s.center[0] + d[1] * s.center[1] + d[2] * s.center[2]) > 0.0
            {
                shell += 1;
                if let Some(l) = fs.prediction.as_ref().and_then(|p| p.labels.get(j))
                    && (0..4).contains(l)
                {
                    shell_labels[*l as usize] += 1;
                }
                if let Some(c) = colours.get(j)
                    && (c[0] * 255.0).round() - (c[1] * 255.0).round() > thr
                {
                    red += 1;
                }
            }
        }
        let mut gt = [0usize; 4];
        for &i in &f.inliers {
            if let Some(c) = pomona::Class::from_id(labels[i]) {
                gt[c.id() as usize] += 1;
            }
        }
        let shape = pomona::pipeline::fruit_shape::shape_evidence(
            &cloud.positions,
            &f.inliers,
            &s,
            [0.0; 3],
        );
        // Mean chromatic redness of the inliers over the classifier's apple median (the recall
        // pass's chroma rules).
        let chroma = f
            .inliers
            .iter()
            .filter_map(|&i| colours.get(i))
            .map(|c| {
                let t = c[0] + c[1] + c[2];
                if t > 0.0 { (c[0] - c[1]) / t } else { 0.0 }
            })
            .sum::<f64>()
            / f.inliers.len().max(1) as f64;
        let (cmed, lmed) = fs.recall.as_ref().map_or((f64::NAN, f64::NAN), |r| {
            (
                r.chroma_medians.0.unwrap_or(f64::NAN),
                r.chroma_medians.1.unwrap_or(f64::NAN),
            )
        });
        eprintln!(
            "FRUIT tp={} z={:.2} r={:.4} inl={} vis={:.2} rms={:.4} shell={} shellcol={:.2} gt={:?} curv={:.2},{:.2} se={:.2},{:.2} shl={:?} crel={:.2} chroma={:.3} camed={:.3} clmed={:.3}",
            u8::from(used[k].is_some()),
            s.center[2],
            s.radius,
            f.inliers.len(),
            f.visible_fraction,
            f.rms,
            shell,
            red as f64 / shell.max(1) as f64,
            gt,
            shape.curvature[0],
            shape.curvature[1],
            shape.curvature_se[0],
            shape.curvature_se[1],
            shell_labels,
            chroma / cmed,
            chroma,
            cmed,
            lmed
        );
        if used[k].is_some() {
            continue;
        }
        let (ti, d) = truth
            .iter()
            .enumerate()
            .map(|(i, t)| (i, t.center_distance(&s) / t.radius))
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .unwrap_or((usize::MAX, f64::NAN));
        let (near_inst, near_matched, near_vis, near_pts) =
            seen.get(ti).map_or((-2, false, f64::NAN, 0), |a| {
                (
                    a.instance,
                    matches[ti].fruit.is_some(),
                    a.visible_fraction,
                    a.points_kept,
                )
            });
        eprintln!(
            "FP pass={} z={:.2} r={:.4} inl={} vis={:.2} by-instance [{}] nearest apple {} at {:.2} r (matched {}, vis {:.2}, pts {})",
            if k < first_n { "first" } else { "recall" },
            s.center[2],
            s.radius,
            f.inliers.len(),
            f.visible_fraction,
            instances_of(&f.inliers, inst, labels),
            near_inst,
            d,
            near_matched,
            near_vis,
            near_pts
        );
    }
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
        let scored = is_scored(a, min_points);
        if !scored {
            tally.unscored += 1;
        }
        truth.push(truth_sphere(a));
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
        for r in condition_rows(lighting, is_blocked) {
            part.rows[r].add(hit);
        }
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
    if let Some(paths) = &args.bias_report {
        return write_results(
            &args.out,
            &bias::report(paths, args.bias_fit_on.as_deref())?,
        );
    }
    let mut bias_records = Vec::new();
    let mut params = LocateParams::default();
    if std::env::args().any(|a| a == "--local-proposals") {
        // Every method with the local proposals (measured and not adopted, `fruit::multi`).
        params.spheres.local = Some(pomona::fruit::multi::LocalProposals::default());
    }
    if let (Some(prior), Some(sp)) = (args.axis_prior, params.spheroid.as_mut()) {
        sp.axis_prior = prior;
    }
    params.template = args.shape.map(|shape| pomona::fruit::TemplateParams {
        shape,
        axis_prior: Some(0.35),
        ..Default::default()
    });
    let cue = pomona::fruit::WoodCueParams::default();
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
    let mut oracle_prior = Tally::default();
    let with_prior = LocateParams {
        size_prior: Some(args.size_prior),
        ..params
    };
    let prior_text = format!(
        "size prior {:.1} ± {:.1} mm{}",
        args.size_prior.mean_diameter * 1e3,
        args.size_prior.sd_diameter * 1e3,
        if args.size_prior == pomona::fruit::SizePrior::fuji() {
            " (Fuji, the generator's own distribution)"
        } else {
            ""
        }
    );
    use breakdown::Up;
    let g = if args.up_from_pose {
        Up::Gravity
    } else {
        Up::Own
    };
    let not_g = if args.up_from_pose {
        Up::Own
    } else {
        Up::Gravity
    };
    let spheroid_with = |f: &dyn Fn(&mut pomona::fruit::SpheroidParams)| LocateParams {
        spheroid: params.spheroid.map(|mut sp| {
            f(&mut sp);
            sp
        }),
        ..params
    };
    let up_name = if args.up_from_pose {
        "up = gravity from the camera pose"
    } else {
        "up = the level camera's [0, −1, 0]"
    };
    let mut parts = breakdown::Breakdown {
        shape_fits: !args.no_shape_fits,
        estimators: vec![
            (
                "before (RANSAC + geometric LM, adaptive shell)".into(),
                LocateParams {
                    ray_fit: None,
                    spheroid: None,
                    ..params
                },
                g,
            ),
            (
                "ray-weighted sphere".into(),
                LocateParams {
                    spheroid: None,
                    ..params
                },
                g,
            ),
            (
                format!(
                    "ray-weighted spheroid, b/a prior 0.956 ± 0.05, axis prior {} about {up_name} (default)",
                    params
                        .spheroid
                        .and_then(|sp| sp.axis_prior)
                        .map_or("none".into(), |a| format!("{a:.1} rad"))
                ),
                params,
                g,
            ),
            (
                format!(
                    "default, but {}",
                    if args.up_from_pose {
                        "up = the level camera's [0, −1, 0] (no pose)"
                    } else {
                        "up = gravity from the camera pose"
                    }
                ),
                params,
                not_g,
            ),
            (
                "default, but no axis prior".into(),
                spheroid_with(&|sp| sp.axis_prior = None),
                g,
            ),
            (
                "default, but axis prior 0.3 rad".into(),
                spheroid_with(&|sp| sp.axis_prior = Some(0.3)),
                g,
            ),
            (
                "default, but axis prior 0.5 rad".into(),
                spheroid_with(&|sp| sp.axis_prior = Some(0.5)),
                g,
            ),
            (
                format!(
                    "default + wood cue on the true branch points, gravity up from the pose ({})",
                    cue_text(&cue)
                ),
                params,
                Up::Wood(cue),
            ),
            (
                "ray-weighted spheroid, b/a prior 0.90 ± 0.05".into(),
                spheroid_with(&|sp| sp.flatten_prior = (0.90, 0.05)),
                g,
            ),
            (format!("default + {prior_text}"), with_prior, g),
            (
                "default + axis starts (up, along and across the view ray; lowest robust cost)"
                    .into(),
                spheroid_with(&|sp| sp.axis_starts = true),
                g,
            ),
            (
                format!("default + {prior_text} + axis starts"),
                LocateParams {
                    spheroid: with_prior.spheroid.map(|sp| pomona::fruit::SpheroidParams {
                        axis_starts: true,
                        ..sp
                    }),
                    ..with_prior
                },
                g,
            ),
        ],
        ..breakdown::Breakdown::default()
    };
    let mut bounds = args.bound.then(bound::Bounds::default);
    let shape_fit_params = shape_fit::params_from_args()?;
    let mut shape_gt = std::env::args()
        .any(|a| a == "--shape-fit-gt")
        .then(shape_fit::ShapeFitGt::default);
    let argv: Vec<String> = std::env::args().collect();
    if let Some(w) = argv.windows(2).find(|w| w[0] == "--train-verifier") {
        let m = model
            .as_ref()
            .context("--train-verifier needs the model path (--model)")?;
        return verifier::train(
            Path::new(&w[1]),
            m,
            &params,
            args.up_from_pose,
            &train_trees,
            args.min_points,
        );
    }
    let t0 = Instant::now();
    let mut diagnosis = Diagnosis::default();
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
    if args.fit_calibration.is_some()
        && let Some(bad) = seeds.iter().find(|&&s| s < CALIBRATION_SEEDS)
    {
        bail!(
            "--fit-calibration fits on calibration seeds {CALIBRATION_SEEDS} and up only (seed {bad}: the tuning and held-out seeds lie below)"
        );
    }
    for (i, &seed) in seeds.iter().enumerate() {
        let mut p = OrchardParams::from_seed(seed);
        p.view.lighting = Some(if i % 2 == 0 {
            Lighting::FrontLit
        } else {
            Lighting::BackLit
        });
        let scene = generate(&p)?;
        if let Some(b) = bounds.as_mut() {
            b.add_scene(&scene, args.min_points);
            continue;
        }
        if let Some(g) = shape_gt.as_mut() {
            g.add_scene(&scene, args.min_points, &shape_fit_params)?;
            eprintln!("scene {i} (seed {seed}): shape fit on ground-truth points");
            continue;
        }
        let base = params;
        let params = scene_params(&base, &scene, args.up_from_pose);
        let with_prior = scene_params(&with_prior, &scene, args.up_from_pose);
        let found = color_method(&scene, &params)?;
        let by_model = match &model {
            Some(m) => {
                let (f, fs) = model_method(
                    &scene,
                    m,
                    &params,
                    !args.no_recall,
                    !args.no_size,
                    !args.no_scan_prior,
                )?;
                if args.diagnose {
                    let mut d = Diagnosis::default();
                    d.add(&scene, &f, &fs, m, args.min_points);
                    d.print(&format!("scene {i}"));
                    diagnosis
                        .rows
                        .iter_mut()
                        .flatten()
                        .zip(d.rows.iter().flatten())
                        .for_each(|(a, b)| *a += b);
                    diagnosis
                        .recall_hist
                        .iter_mut()
                        .flatten()
                        .zip(d.recall_hist.iter().flatten())
                        .for_each(|(a, b)| *a += b);
                }
                if args.bias_records.is_some() || args.fit_calibration.is_some() {
                    bias_records.extend(bias::scene_records(
                        &scene,
                        seed,
                        &fs,
                        &params,
                        args.min_points,
                    ));
                }
                if std::env::args().any(|a| a == "--pair-errors") {
                    pairs::lines(&scene, i, &fs, &params, args.min_points)?;
                }
                Some(f)
            }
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
        let floor = truth_method(&scene, &with_prior)?;
        score(&mut oracle_prior, &scene, &floor, args.min_points);
        // The breakdown fits every apple with four estimators on four inputs: on the first
        // scenes only, to keep the whole experiment within its time budget.
        if i < args.breakdown_scenes {
            parts.add_scene(&scene, args.min_points);
        }
    }
    if let Some(b) = &bounds {
        return b.write(&args, &seeds, &skipped, t0.elapsed().as_secs_f64());
    }
    if let Some(g) = &shape_gt {
        let argv: Vec<String> = std::env::args().skip(1).collect();
        let text = format!(
            "Written by `fruits {}` ({:.0} s; seeds {:?}).\n\n{}",
            argv.join(" "),
            t0.elapsed().as_secs_f64(),
            seeds,
            g.markdown(&shape_fit_params)
        );
        return write_results(&args.out, &text);
    }
    if args.diagnose {
        diagnosis.print("all scenes");
    }
    if let Some(p) = &args.bias_records {
        bias::write_records(p, &bias_records)?;
    }
    if let Some(p) = &args.fit_calibration {
        let refs: Vec<&bias::Record> = bias_records.iter().collect();
        let cal = pomona::pipeline::fruit_calibration::fit_calibration(
            &bias::samples(&refs),
            CALIBRATION_ITERATIONS,
        )?;
        let argv: Vec<String> = std::env::args().skip(1).collect();
        let file = pomona::pipeline::fruit_calibration::CalibrationFile::new(
            &cal,
            "The default model path's calibration (pomona::pipeline::fruit_calibration): the \
             predicted centre error (view, up, side) and radius error of a fruit, linear in its \
             observables, fitted for mean centre and radius error on the fruits experiment's \
             synthetic orchard scenes of calibration seeds 20000 and up (the apples found at \
             0.8-2 m). Calibrated on the synthetic generator, like the classifier and the shape \
             fit's prior: real fruit needs its own calibration."
                .into(),
            format!("cargo run --release --example fruits -- {}", argv.join(" ")),
            seeds.clone(),
            bias_records.len(),
        );
        let text = serde_json::to_string_pretty(&file)? + "\n";
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent)?;
        }
        pomona::atomic::write_bytes_atomic(p, text.as_bytes())?;
        eprintln!(
            "wrote {} (fitted on {} fruits of seeds {:?})",
            p.display(),
            bias_records.len(),
            seeds
        );
    }
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# Fruit location: Mai et al. 2015 Table 1 on the synthetic orchard\n"
    );
    let axis_flag = format!(
        "{}{}{}",
        if args.shape.is_some() {
            " --shape fuji"
        } else {
            ""
        },
        if args.up_from_pose { "" } else { " --up level" },
        match args.axis_prior {
            None => String::new(),
            Some(None) => " --axis-prior none".into(),
            Some(Some(a)) => format!(" --axis-prior {a}"),
        }
    );
    let axis_text = format!(
        "sd {}, \"up\" = {}",
        params
            .spheroid
            .and_then(|sp| sp.axis_prior)
            .map_or("none".into(), |a| format!("{a} rad")),
        if args.up_from_pose {
            "gravity in the sensor frame from each view's camera pose (as a robot knows it from its arm or an IMU; `pomona fruits --up`)"
        } else {
            "the level camera's [0, −1, 0]"
        }
    );
    let model_flag = match &args.model {
        Some(p) => format!(
            " --model {}{}{}{}",
            p.display(),
            if args.no_recall { " --no-recall" } else { "" },
            if args.no_size { " --no-size" } else { "" },
            if args.no_scan_prior {
                " --no-scan-prior"
            } else {
                ""
            }
        ),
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
        "Written by `cargo run --release --example fruits -- --scenes {} --seed {} --min-points {} --breakdown-scenes {}{model_flag}{axis_flag}` \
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
         from the YCB apple mesh; its axis starts at \"up\" with a Gaussian prior about it, {axis_text}); \
         the reported radius is the spheroid's equatorial radius. \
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
        // The defaults the model path ran with (flags that change them are named in the command).
        let d = FruitOptions::default();
        let scan_prior_text = format!(
            " → refitted with the scan's own size prior (`FruitOptions::scan_prior`: a Gaussian prior on every radius, mean the scan's median radius of well-seen fruits, sd {:.1} % of it, chosen on seeds 1000 and 2000 in session 14; no cultivar given)",
            d.scan_prior.map_or(0.0, |s| s * 100.0)
        );
        let size_text = d.size.map_or(String::new(), |sp| {
            format!(
                " → size consistency (`pipeline::fruit_size`: a sphere larger than {} × the scan's median radius of well-seen fruits is refitted with the radius bounded at {} × it)",
                sp.max_ratio, sp.refit_ratio
            )
        });
        let support_text = if d.support.is_some() && !std::env::args().any(|a| a == "--no-support")
        {
            if std::env::args().any(|a| a == "--no-recover")
                || std::env::args()
                    .collect::<Vec<_>>()
                    .windows(2)
                    .any(|w| w[0] == "--recover")
            {
                " → the support refit (`pipeline::fruit_support`: every fruit refitted without the inliers another fruit explains better, those of leaf chroma and, unless `--no-facing`, those facing away from the sensor; chosen on seeds 1000 and 2000; own-point recovery as set by --recover / --no-recover)"
            } else {
                " → the support refit (`pipeline::fruit_support`: every fruit refitted without the inliers another fruit explains better, those of leaf chroma and, unless `--no-facing`, those facing away from the sensor (session 17), and with the fruit-coloured scan points within 10 mm of its sphere and 75° of its sensor-facing pole that no other fruit's surface is nearer (own-point recovery, session 15); chosen on seeds 1000 and 2000)"
            }
        } else {
            " (support refit off)"
        };
        table(
            &mut out,
            &format!(
                "Full pipeline (`pomona fruits SCAN --model {}`): classifier apple points → Euclidean clusters → RANSAC spheres{}{}{}{}{}",
                p.display(),
                if args.no_scan_prior || args.no_size {
                    ""
                } else {
                    scan_prior_text.as_str()
                },
                if args.no_size {
                    " (size-consistency step off: `--no-size`)"
                } else {
                    size_text.as_str()
                },
                match (args.no_recall, args.no_size) {
                    (true, _) => " (recall pass off: `--no-recall`)",
                    (false, true) =>
                        ", then the recall pass (`pipeline::fruit_points`: spheres on the unexplained points of the scan's fruit colour, confirmed by their shell colour and cluster share; its acceptance rules were chosen by looking at the scenes of seeds 0 and 1000, so scene 0 of this table is not held out for it; its small-apple step is off without the typical radius)",
                    (false, false) =>
                        ", then the recall pass (`pipeline::fruit_points`: spheres on the unexplained points of the scan's fruit colour, confirmed by their shell colour and cluster share, and a small-apple step with a lower inlier minimum, the radius within ±15 % of the typical one and stricter confirmation; its rules and the size step's were chosen by looking at the scenes of seeds 0 and 1000, so scene 0 of this table is not held out for them)",
                },
                support_text,
                if std::env::args().any(|a| a == "--shape-fit") {
                    " → the shape fit (`--shape-fit`, opt-in, `fruit::shape_fit`: every fruit refitted with the generator's 13-parameter apple surface, its axis searched from 7 starts about up, the posterior-weighted mean of their modes; seconds per scene; no calibration after it)"
                } else if std::env::args()
                    .any(|a| a == "--no-calibration" || a == "--fit-calibration")
                {
                    " (calibration off)"
                } else {
                    " → the calibration (`pipeline::fruit_calibration`: every centre and radius corrected by its error predicted from the fit's own observables, models/fruit_calibration.json, fitted on calibration seeds 20000 and up)"
                }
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
    table(
        &mut out,
        &format!(
            "Fitting floor with a size prior: the same, with `LocateParams::size_prior` = {prior_text}. \
             The synthetic apples are drawn from the Fuji distribution, so with the Fuji prior this table \
             is optimistic: the prior is exactly right here, and off by the cultivar difference elsewhere \
             (off by default; `pomona fruits --size-prior`)"
        ),
        &oracle_prior,
    );
    if args.breakdown_scenes > 0 {
        let _ = writeln!(
            out,
            "### Error breakdown: the same estimator, one factor at a time (ground-truth apple points, first {} scenes)\n",
            args.breakdown_scenes.min(args.scenes)
        );
        out.push_str(&parts.markdown());
    }
    write_results(&args.out, &out)
}
