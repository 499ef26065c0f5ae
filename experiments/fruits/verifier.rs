//! `--train-verifier OUT.json`: trains the recall pass's candidate verifier
//! (`pomona::pipeline::fruit_verifier`) and writes it.
//!
//! ```sh
//! cargo run --release --example fruits -- --train-verifier models/verifier.json
//! ```
//!
//! Training scenes from seed 20000 (`--train-scenes N`, default 24; `--train-extra K` adds K
//! scenes from seed 50000), validation scenes from
//! seed 30000 (`--val-scenes M`, default 16), both outside the tuning (1000, 2000) and every
//! held-out seed; a seed whose tree is in the classifier's training dataset is skipped. Every
//! scene runs the model path with the rules (no verifier); each candidate of the recall pass's
//! main and small-apple steps is labelled true when its centre lies within half a radius of a
//! seen apple that no first-pass fruit lies within half a radius of (an apple the pass would
//! add), else false; each first-pass fruit is labelled true when within half a radius of a
//! seen apple (the first-pass stage). The truth is read only for these labels. The forests
//! (100 trees, seed 1, ⌊√d⌋ features per split) are fitted on the training scenes; the
//! validation scenes report the counts at a few thresholds and their own choices
//! (`fruit_verifier::choose_threshold`, `choose_drop_threshold`); the shipped thresholds,
//! [`RECALL_THRESHOLD`] and [`FIRST_THRESHOLD`], were chosen on the tuning seeds among those
//! choices and one more pair. The run is deterministic (the same file for the same build).
//! `--verifier-dump CSV` also writes every recall candidate's features, label and the rules'
//! verdict.

use anyhow::{Context, Result};
use pomona::classify::ForestParams;
use pomona::fruit::{LocateParams, Sphere};
use pomona::pipeline::fruit_verifier::{
    FEATURE_NAMES, Verifier, VerifierStage, VerifierTraining, choose_drop_threshold,
    choose_threshold,
};
use pomona::pipeline::fruits::FruitOrigin;
use pomona::pipeline::model::Model;
use pomona::synth::kinect::Lighting;
use pomona::synth::{OrchardParams, generate};
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One labelled candidate.
struct Sample {
    seed: u64,
    x: Vec<f64>,
    label: bool,
    /// On an apple the fruits table scores (at least `--min-points` points, 10 % visible,
    /// centre depth 0.8–2 m).
    scored: bool,
    rules: bool,
    /// A first-pass fruit (analysis only), not a recall candidate.
    first: bool,
}

/// The first `n` usable seeds from `from` (skipping the classifier's training trees).
fn seeds_from(from: u64, n: usize, train_trees: &BTreeSet<u64>) -> Vec<u64> {
    let mut out = Vec::new();
    let mut s = from;
    while out.len() < n {
        if !train_trees.contains(&OrchardParams::from_seed(s).tree_seed) {
            out.push(s);
        }
        s += 1;
    }
    out
}

/// The labelled candidates of one scene (see the module docs).
fn scene_samples(
    seed: u64,
    i: usize,
    model: &Model,
    base: &LocateParams,
    up_from_pose: bool,
    min_points: usize,
) -> Result<Vec<Sample>> {
    let mut p = OrchardParams::from_seed(seed);
    p.view.lighting = Some(if i.is_multiple_of(2) {
        Lighting::FrontLit
    } else {
        Lighting::BackLit
    });
    let scene = generate(&p)?;
    let params = super::scene_params(base, &scene, up_from_pose);
    let (_, fs) = super::model_method(&scene, model, &params, true, true, true)?;
    let (_, truth) = super::seen_apples(&scene);
    let first: Vec<Sphere> = fs
        .located
        .iter()
        .zip(&fs.origins)
        .filter(|(_, o)| !matches!(o, FruitOrigin::Recall))
        .map(|(f, _)| f.sphere)
        .collect();
    let (seen, _) = super::seen_apples(&scene);
    let open: Vec<(&Sphere, bool)> = truth
        .iter()
        .zip(&seen)
        .filter(|(t, _)| !first.iter().any(|f| f.center_distance(t) < 0.5 * t.radius))
        .map(|(t, a)| {
            (
                t,
                super::is_scored(a, min_points) && super::in_range(a.centre[2]),
            )
        })
        .collect();
    let mut out = Vec::new();
    if let Some(r) = &fs.recall {
        // The first-pass fruits (analysis only, `first = true`): labelled true when within
        // half a radius of a seen apple; their spheres from `dropped` or, for the kept ones,
        // the located fruits of the first pass in order (after the support refit).
        let mut kept = fs
            .located
            .iter()
            .zip(&fs.origins)
            .filter(|(_, o)| !matches!(o, FruitOrigin::Recall))
            .map(|(f, _)| f.sphere);
        for (k, x) in r.first_features.iter().enumerate() {
            let (sphere, was_dropped) = match r.dropped_first.iter().position(|&d| d == k) {
                Some(j) => (r.dropped.get(j).map(|c| c.fruit.sphere), true),
                None => (kept.next(), false),
            };
            let Some(s) = sphere else { continue };
            let on = truth
                .iter()
                .zip(&seen)
                .find(|(t, _)| s.center_distance(t) < 0.5 * t.radius);
            out.push(Sample {
                seed,
                x: x.clone(),
                label: on.is_some(),
                scored: on.is_some_and(|(_, a)| {
                    super::is_scored(a, min_points) && super::in_range(a.centre[2])
                }),
                rules: !was_dropped,
                first: true,
            });
        }
        for c in &r.candidates {
            if c.features.is_empty() {
                continue; // the split spheres: not judged
            }
            let s = c.fruit.sphere;
            let on = open
                .iter()
                .find(|(t, _)| s.center_distance(t) < 0.5 * t.radius);
            out.push(Sample {
                seed,
                x: c.features.clone(),
                label: on.is_some(),
                scored: on.is_some_and(|(_, sc)| *sc),
                rules: c.rules_accepted,
                first: false,
            });
        }
    }
    eprintln!(
        "verifier scene {i} (seed {seed}): {} candidates, {} on apples the first pass missed",
        out.iter().filter(|s| !s.first).count(),
        out.iter().filter(|s| s.label && !s.first).count()
    );
    Ok(out)
}

/// The first-pass stage: a forest on every first-pass fruit of the training scenes
/// (labelled true within half a radius of a seen apple), its drop threshold chosen on the
/// validation fruits the rules keep ([`choose_drop_threshold`], weight [`DROP_WEIGHT`]).
/// Prints the validation counts at a few thresholds. Returns the stage and the (true, false)
/// validation fruits it drops.
fn first_pass_stage(
    train: &[Sample],
    val: &[Sample],
    forest: ForestParams,
    report: &mut String,
) -> Result<(VerifierStage, [usize; 2])> {
    let rows: Vec<Vec<f64>> = train.iter().map(|s| s.x.clone()).collect();
    let labels: Vec<bool> = train.iter().map(|s| s.label).collect();
    let mut st = VerifierStage::fit(&rows, &labels, forest, 0.0)?;
    let kept: Vec<&Sample> = val.iter().filter(|s| s.rules).collect();
    let _ = writeln!(
        report,
        "first pass: train {} fruits ({} true), validation {} ({} true, {} on scored apples); the rules keep {} true, {} false",
        train.len(),
        labels.iter().filter(|&&l| l).count(),
        val.len(),
        val.iter().filter(|s| s.label).count(),
        val.iter().filter(|s| s.scored).count(),
        kept.iter().filter(|s| s.label).count(),
        kept.iter().filter(|s| !s.label).count()
    );
    let scores: Vec<f64> = kept
        .iter()
        .map(|s| st.score(&s.x))
        .collect::<pomona::Result<_>>()?;
    let klabels: Vec<bool> = kept.iter().map(|s| s.label).collect();
    let (chosen, _) = choose_drop_threshold(&scores, &klabels, DROP_WEIGHT);
    let _ = writeln!(
        report,
        "first pass: the validation's own choice (false dropped − {DROP_WEIGHT} × true dropped): {chosen:.3}; shipped: {FIRST_THRESHOLD}"
    );
    st.threshold = FIRST_THRESHOLD;
    let dropped = [
        kept.iter()
            .zip(&scores)
            .filter(|(s, sc)| s.label && **sc < FIRST_THRESHOLD)
            .count(),
        kept.iter()
            .zip(&scores)
            .filter(|(s, sc)| !s.label && **sc < FIRST_THRESHOLD)
            .count(),
    ];
    for t in [0.05, 0.1, 0.2, 0.3, 0.4, 0.5, chosen] {
        let drop = |f: &dyn Fn(&Sample) -> bool| {
            kept.iter()
                .zip(&scores)
                .filter(|(s, sc)| **sc < t && f(s))
                .count()
        };
        let _ = writeln!(
            report,
            "first pass: dropping the kept fruits below {t:.3}: {} false, {} true ({} on scored apples)",
            drop(&|s| !s.label),
            drop(&|s| s.label),
            drop(&|s| s.scored)
        );
    }
    Ok((st, dropped))
}

/// The validation's own choice of the first-pass threshold (reported, not shipped) weighs one
/// true fruit dropped as this many false ones.
const DROP_WEIGHT: f64 = 3.0;

/// The shipped recall threshold: chosen on the tuning seeds 1000 and 2000 (8 scenes each)
/// among 0.48 (the validation's own choice, [`choose_threshold`] at the rules' false count)
/// and 0.4, with the first-pass stage off, at 0.1 and at 0.425 (the validation's own
/// choice with [`DROP_WEIGHT`]): found / false positives 0.48 + off 776 / 26, 0.48 + 0.1
/// 776 / 22, 0.48 + 0.425 772 / 12, 0.4 + 0.1 780 / 24, the rules 774 / 26.
const RECALL_THRESHOLD: f64 = 0.4;

/// The shipped first-pass threshold (see [`RECALL_THRESHOLD`]): on the validation fruits the
/// rules keep it drops 8 false and no true one; 0.425 dropped 33 false and 1 true there, but
/// 4 true apples of 54–87 inliers on the tuning seeds.
const FIRST_THRESHOLD: f64 = 0.1;

/// `--train-verifier OUT` (module docs).
pub fn train(
    out: &Path,
    model: &Model,
    base: &LocateParams,
    up_from_pose: bool,
    train_trees: &BTreeSet<u64>,
    min_points: usize,
) -> Result<()> {
    let argv: Vec<String> = std::env::args().collect();
    let value = |flag: &str| argv.windows(2).find(|w| w[0] == flag).map(|w| w[1].clone());
    let n_train: usize = value("--train-scenes").map_or(Ok(24), |v| v.parse())?;
    let n_val: usize = value("--val-scenes").map_or(Ok(16), |v| v.parse())?;
    let dump = value("--verifier-dump").map(PathBuf::from);
    // `--train-extra K`: K more training scenes from seed 50000 (session 17).
    let n_extra: usize = value("--train-extra").map_or(Ok(0), |v| v.parse())?;
    let mut train_seeds = seeds_from(20000, n_train, train_trees);
    train_seeds.extend(seeds_from(50000, n_extra, train_trees));
    let val_seeds = seeds_from(30000, n_val, train_trees);
    let mut train_s = Vec::new();
    for (i, &s) in train_seeds.iter().enumerate() {
        train_s.extend(scene_samples(s, i, model, base, up_from_pose, min_points)?);
    }
    let mut val_s = Vec::new();
    for (i, &s) in val_seeds.iter().enumerate() {
        val_s.extend(scene_samples(s, i, model, base, up_from_pose, min_points)?);
    }
    let (first_train, train_s): (Vec<Sample>, Vec<Sample>) =
        train_s.into_iter().partition(|s| s.first);
    let (first_val, val_s): (Vec<Sample>, Vec<Sample>) = val_s.into_iter().partition(|s| s.first);
    let rows: Vec<Vec<f64>> = train_s.iter().map(|s| s.x.clone()).collect();
    let labels: Vec<bool> = train_s.iter().map(|s| s.label).collect();
    let forest = ForestParams {
        n_trees: 100,
        seed: 1,
        ..ForestParams::default()
    };
    let count = |v: &[Sample], f: &dyn Fn(&Sample) -> bool| -> [usize; 2] {
        [
            v.iter().filter(|s| s.label && f(s)).count(),
            v.iter().filter(|s| !s.label && f(s)).count(),
        ]
    };
    let rules_val = count(&val_s, &|s| s.rules);
    let rules_train = count(&train_s, &|s| s.rules);
    let mut report = String::new();
    let (first_stage, first_dropped) =
        first_pass_stage(&first_train, &first_val, forest, &mut report)?;
    let mut v = Verifier::new(
        VerifierStage::fit(&rows, &labels, forest, 0.5)?,
        Some(first_stage),
        VerifierTraining {
            train_seeds: train_seeds.clone(),
            validation_seeds: val_seeds.clone(),
            train_samples: train_s.len(),
            train_positives: labels.iter().filter(|&&l| l).count(),
            validation_samples: val_s.len(),
            validation_positives: val_s.iter().filter(|s| s.label).count(),
            rules_accepted: rules_val,
            verifier_accepted: [0, 0],
            first_pass_dropped: first_dropped,
            criterion: format!(
                "recall {RECALL_THRESHOLD}, first pass {FIRST_THRESHOLD}: chosen on the tuning seeds 1000 and 2000 among the validation's own choices (recall: the most true validation candidates with at most the rules' false count; first pass: false dropped less {DROP_WEIGHT} times true dropped) and 0.4 / 0.1"
            ),
            forest,
        },
    );
    let scores: Vec<f64> = val_s
        .iter()
        .map(|s| v.score(&s.x))
        .collect::<pomona::Result<_>>()?;
    let vlabels: Vec<bool> = val_s.iter().map(|s| s.label).collect();
    let (thr, acc_own) = choose_threshold(&scores, &vlabels, rules_val[1]);
    let _ = writeln!(
        report,
        "verifier: the validation's own choice (the most true with at most the rules' {} false): {thr:.3}, {} true, {} false; shipped: {RECALL_THRESHOLD}",
        rules_val[1], acc_own[0], acc_own[1]
    );
    let acc = [
        scores
            .iter()
            .zip(&vlabels)
            .filter(|(s, l)| **l && **s >= RECALL_THRESHOLD)
            .count(),
        scores
            .iter()
            .zip(&vlabels)
            .filter(|(s, l)| !**l && **s >= RECALL_THRESHOLD)
            .count(),
    ];
    let thr = RECALL_THRESHOLD;
    v.recall.threshold = thr;
    v.training.verifier_accepted = acc;
    let _ = writeln!(
        report,
        "verifier: train {} candidates ({} true; rules accept {} true, {} false), validation {} ({} true; rules accept {} true, {} false)",
        train_s.len(),
        v.training.train_positives,
        rules_train[0],
        rules_train[1],
        val_s.len(),
        v.training.validation_positives,
        rules_val[0],
        rules_val[1]
    );
    let _ = writeln!(
        report,
        "verifier: shipped threshold {thr:.3}: validation accepts {} true, {} false",
        acc[0], acc[1]
    );
    for t in [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8] {
        let a = [
            scores
                .iter()
                .zip(&vlabels)
                .filter(|(s, l)| **l && **s >= t)
                .count(),
            scores
                .iter()
                .zip(&vlabels)
                .filter(|(s, l)| !**l && **s >= t)
                .count(),
        ];
        let _ = writeln!(
            report,
            "verifier: validation at {t:.1}: {} true, {} false",
            a[0], a[1]
        );
    }
    for budget in [rules_val[1] / 2, rules_val[1] * 3 / 2, rules_val[1] * 2] {
        let (t, a) = choose_threshold(&scores, &vlabels, budget);
        let _ = writeln!(
            report,
            "verifier: validation with at most {budget} false: threshold {t:.3}, {} true, {} false",
            a[0], a[1]
        );
    }
    // The same on the candidates on scored apples (what the table's recognition counts).
    let scored_rules = val_s.iter().filter(|s| s.scored && s.rules).count();
    let scored_all = val_s.iter().filter(|s| s.scored).count();
    for (name, t) in [("chosen", thr), ("0.3", 0.3), ("0.2", 0.2)] {
        let n = val_s
            .iter()
            .zip(&scores)
            .filter(|(s, sc)| s.scored && **sc >= t)
            .count();
        let _ = writeln!(
            report,
            "verifier: validation, scored apples ({scored_all} candidates): rules accept {scored_rules}, threshold {name} ({t:.3}) {n}"
        );
    }
    eprint!("{report}");
    v.save(out)
        .with_context(|| format!("writing {}", out.display()))?;
    eprintln!("wrote {}", out.display());
    if let Some(path) = dump {
        let mut csv = String::new();
        let _ = writeln!(
            csv,
            "split,seed,label,scored,rules,score,{}",
            FEATURE_NAMES.join(",")
        );
        for (split, set) in [("train", &train_s), ("val", &val_s)] {
            for s in set.iter() {
                let score = v.score(&s.x)?;
                let _ = writeln!(
                    csv,
                    "{split},{},{},{},{},{score:.4},{}",
                    s.seed,
                    u8::from(s.label),
                    u8::from(s.scored),
                    u8::from(s.rules),
                    s.x.iter()
                        .map(|x| format!("{x:.5}"))
                        .collect::<Vec<_>>()
                        .join(",")
                );
            }
        }
        std::fs::write(&path, csv).with_context(|| format!("writing {}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}
