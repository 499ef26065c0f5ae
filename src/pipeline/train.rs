//! Training a [`Model`] from a [`SampleSet`] (issue 5 items 1, 5 and 7).
//!
//! The training split's segments become classifier samples (every descriptor row of a segment,
//! optionally at most `max_rows_per_segment` of them, evenly spaced, under §6.4 option A; the
//! one pooled or global row otherwise), each carrying its segment's class and group (tree, or
//! scene/file when trees are unknown). The scaler is fitted on those samples only (§8.2). Folds
//! are grouped by that group, so no tree — and hence no segment — is split between training and
//! validation; with fewer than two groups the segment itself is the group. The GA (§8.3) tunes
//! (C, γ) on those folds; the final classifier is trained on every training sample.
//!
//! Two estimates are stored: a segment-level cross-validation (each fold's model retrained
//! with the final hyper-parameters, its validation segments decided by the §6.4A vote), and
//! the held-out test split (trees never seen in training), predicted exactly as `predict` will.
//! The blocked-apple model (§8.6) repeats all of this on the apple segments that have
//! occlusion ground truth, with labels blocked (≥ 50 % occluded) and unblocked.

use rayon::prelude::*;
use std::time::Instant;

use super::PipelineParams;
use super::model::{
    BLOCKED_LABELS, BlockedInputs, BlockedModel, Classifier, CvMetrics, EvalMetrics, GaSummary,
    MODEL_FORMAT, MODEL_VERSION, Model, TrainingSummary, classify_batch,
};
use super::samples::SampleSet;
use crate::class::Class;
use crate::classify::ga::{GaProgress, GaResult, Objective};
use crate::classify::{
    ForestParams, GaParams, RandomForest, ScaleMethod, Scaler, SvmModel, SvmParams,
    grouped_stratified_folds, tune_svm,
};
use crate::error::{Error, Result};
use crate::synth::dataset::Split;

/// Which classifier to train (issue 5 items 3 and 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ClassifierKind {
    /// RBF C-SVC with (C, γ) tuned by the GA.
    #[default]
    GaSvm,
    /// RBF C-SVC with C = 1, γ = 1/d.
    Svm,
    /// k-NN.
    Knn,
    /// Random forest.
    Rf,
}

impl ClassifierKind {
    /// Command-line name.
    pub fn name(self) -> &'static str {
        match self {
            ClassifierKind::GaSvm => "ga-svm",
            ClassifierKind::Svm => "svm",
            ClassifierKind::Knn => "knn",
            ClassifierKind::Rf => "rf",
        }
    }
}

/// Training parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainParams {
    /// The classifier.
    pub classifier: ClassifierKind,
    /// Seed of the folds, the GA and the forest.
    pub seed: u64,
    /// Cross-validation folds (at most the number of groups).
    pub folds: usize,
    /// GA settings (its `folds` and `seed` are replaced by the two above).
    pub ga: GaParams,
    /// SVM settings other than C and γ (tolerance, class weights, solver).
    pub svm: SvmParams,
    /// k of the k-NN.
    pub knn_k: usize,
    /// Trees of the forest.
    pub forest_trees: usize,
    /// Training uses at most this many descriptor rows per segment (evenly spaced); prediction
    /// always uses all. `None`: all rows.
    pub max_rows_per_segment: Option<usize>,
    /// Also train the blocked-apple classifier when the data allow it.
    pub blocked: bool,
    /// Weight the SVM's C per side of the blocked-apple problem by n / (2 n_side) (LIBSVM
    /// `-wi`, §8.1 pitfalls): blocked apples are the minority, and without weights the SVM
    /// tends to call every apple unblocked.
    pub blocked_balanced: bool,
    /// What the blocked-apple classifier reads (default: the occlusion cues alone).
    pub blocked_inputs: BlockedInputs,
    /// What the blocked-apple GA maximises (default: balanced accuracy, since always answering
    /// "unblocked" already scores about 85 % accuracy).
    pub blocked_objective: Objective,
}

impl Default for TrainParams {
    fn default() -> Self {
        TrainParams {
            classifier: ClassifierKind::GaSvm,
            seed: 0,
            folds: 5,
            ga: GaParams::default(),
            svm: SvmParams::default(),
            knn_k: 5,
            forest_trees: 100,
            max_rows_per_segment: None,
            blocked: true,
            blocked_balanced: true,
            blocked_inputs: BlockedInputs::Cues,
            blocked_objective: Objective::BalancedAccuracy,
        }
    }
}

/// Which model a progress report belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// The apple / branch / leaf classifier.
    Classes,
    /// The blocked-apple classifier.
    Blocked,
}

/// GA progress callback of [`train`].
pub type TrainProgress<'a> = &'a (dyn Fn(Stage, &GaProgress) + Sync);

/// Wall-clock seconds of the parts of [`train`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Timings {
    /// Scaling, GA tuning, the final fit and the segment-level cross-validation of the class
    /// model.
    pub fit: f64,
    /// Prediction of the test split.
    pub test: f64,
    /// Everything about the blocked-apple model.
    pub blocked: f64,
}

/// What [`train`] returns besides the model.
#[derive(Debug, Clone)]
pub struct TrainOutcome {
    /// The model.
    pub model: Model,
    /// The GA run of the class model (GA-SVM only), with its full history.
    pub ga: Option<GaResult>,
    /// The GA run of the blocked-apple model.
    pub blocked_ga: Option<GaResult>,
    /// Why no blocked-apple model was trained, if none was.
    pub blocked_skipped: Option<String>,
    /// Timings.
    pub timings: Timings,
}

/// A training segment seen by the fitting code: its descriptor rows, label and group.
struct Seg<'a> {
    rows: &'a [Vec<f64>],
    label: i32,
    group: usize,
}

/// A fitted classifier head with its cross-validation.
struct Head {
    scaler: Scaler,
    classifier: Classifier,
    cv: CvMetrics,
    ga: Option<GaResult>,
    samples: usize,
    dim: usize,
}

/// Hyper-parameters fixed after tuning, used for the final fit and every CV fold.
#[derive(Clone)]
enum Hyper {
    Svm(SvmParams),
    Knn(usize),
    Forest(ForestParams),
}

fn fit_with(h: &Hyper, rows: &[Vec<f64>], labels: &[i32]) -> Result<Classifier> {
    Ok(match h {
        Hyper::Svm(p) => Classifier::Svm(SvmModel::train(rows, labels, p)?),
        Hyper::Knn(k) => Classifier::Knn {
            k: *k,
            rows: rows.to_vec(),
            labels: labels.to_vec(),
        },
        Hyper::Forest(p) => Classifier::Forest(RandomForest::fit(rows, labels, *p)?),
    })
}

/// At most `max` rows of a segment, evenly spaced (all when `max` is `None` or larger).
fn budget(rows: &[Vec<f64>], max: Option<usize>) -> Vec<&Vec<f64>> {
    match max {
        Some(m) if m > 0 && rows.len() > m => (0..m).map(|i| &rows[i * rows.len() / m]).collect(),
        _ => rows.iter().collect(),
    }
}

fn fit_head(
    segs: &[Seg],
    labels: &[i32],
    params: &TrainParams,
    progress: Option<&(dyn Fn(&GaProgress) + Sync)>,
) -> Result<Head> {
    // Samples, with the segment each comes from.
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut y: Vec<i32> = Vec::new();
    let mut seg_of: Vec<usize> = Vec::new();
    for (s, seg) in segs.iter().enumerate() {
        for r in budget(seg.rows, params.max_rows_per_segment) {
            rows.push(r.clone());
            y.push(seg.label);
            seg_of.push(s);
        }
    }
    let scaler = Scaler::fit(&rows, ScaleMethod::default())?;
    let scaled = scaler.transform(&rows)?;
    drop(rows);

    // Groups: the segment's group when there are at least two, else the segment.
    let mut distinct: Vec<usize> = segs.iter().map(|s| s.group).collect();
    distinct.sort_unstable();
    distinct.dedup();
    let (grouping, seg_group): (&str, Vec<i64>) = if distinct.len() >= 2 {
        ("group", segs.iter().map(|s| s.group as i64).collect())
    } else {
        ("segment", (0..segs.len() as i64).collect())
    };
    let n_groups = if grouping == "group" {
        distinct.len()
    } else {
        segs.len()
    };
    let k = params.folds.min(n_groups);
    if k < 2 {
        return Err(Error::InvalidInput(format!(
            "training needs at least 2 segments in 2 groups for cross-validation, got {} \
             segments in {n_groups} groups",
            segs.len()
        )));
    }
    let groups: Vec<i64> = seg_of.iter().map(|&s| seg_group[s]).collect();
    let folds = grouped_stratified_folds(&y, Some(&groups), k, params.seed)?;

    let (hyper, ga) = match params.classifier {
        ClassifierKind::GaSvm => {
            let ga_params = GaParams {
                folds: k,
                seed: params.seed,
                ..params.ga.clone()
            };
            let r = tune_svm(
                &scaled,
                &y,
                Some(&groups),
                &params.svm,
                &ga_params,
                progress,
            )?;
            let p = SvmParams {
                c: r.best.c(),
                gamma: Some(r.best.gamma()),
                ..params.svm.clone()
            };
            (Hyper::Svm(p), Some(r))
        }
        ClassifierKind::Svm => (
            Hyper::Svm(SvmParams {
                c: 1.0,
                gamma: None,
                ..params.svm.clone()
            }),
            None,
        ),
        ClassifierKind::Knn => (Hyper::Knn(params.knn_k), None),
        ClassifierKind::Rf => (
            Hyper::Forest(ForestParams {
                n_trees: params.forest_trees,
                seed: params.seed,
                ..ForestParams::default()
            }),
            None,
        ),
    };
    let mut classifier = fit_with(&hyper, &scaled, &y)?;
    if let (Some(r), Classifier::Svm(svm)) = (&ga, &classifier) {
        classifier = Classifier::GaSvm {
            svm: svm.clone(),
            tuning: GaSummary {
                log2_c: r.best.log2_c,
                log2_gamma: r.best.log2_gamma,
                cv_sample_accuracy: r.best.fitness.accuracy,
                evaluations: r.evaluations,
                generations: r.history.last().map_or(0, |g| g.generation),
                stopped_early: r.stopped_early,
                best_accuracy_history: r.history.iter().map(|g| g.best.fitness.accuracy).collect(),
            },
        };
    }

    // Segment-level CV with the final hyper-parameters on the same folds.
    let seg_fold: Vec<usize> = {
        let mut f = vec![0; segs.len()];
        for (i, &s) in seg_of.iter().enumerate() {
            f[s] = folds.fold_of[i];
        }
        f
    };
    let per_fold: Vec<Vec<(usize, usize)>> = (0..k)
        .into_par_iter()
        .map(|f| {
            let (train, _) = folds.split(f);
            let tr: Vec<Vec<f64>> = train.iter().map(|&i| scaled[i].clone()).collect();
            let tl: Vec<i32> = train.iter().map(|&i| y[i]).collect();
            let model = fit_with(&hyper, &tr, &tl)?;
            let members: Vec<usize> = (0..segs.len()).filter(|&s| seg_fold[s] == f).collect();
            let subs: Vec<Vec<Vec<f64>>> = members
                .iter()
                .map(|&s| {
                    budget(segs[s].rows, params.max_rows_per_segment)
                        .into_iter()
                        .cloned()
                        .collect()
                })
                .collect();
            let refs: Vec<&[Vec<f64>]> = subs.iter().map(Vec::as_slice).collect();
            let pred = classify_batch(labels, &scaler, &model, &refs)?;
            Ok(members
                .into_iter()
                .zip(pred)
                .map(|(s, (p, _, _))| (s, p))
                .collect())
        })
        .collect::<Result<_>>()?;
    let pos = |l: i32| labels.iter().position(|&c| c == l).unwrap_or(0);
    let mut truth = Vec::new();
    let mut pred = Vec::new();
    for (s, p) in per_fold.into_iter().flatten() {
        truth.push(pos(segs[s].label));
        pred.push(p);
    }
    let dim = scaler.n_features();
    Ok(Head {
        scaler,
        classifier,
        cv: CvMetrics {
            folds: k,
            grouping: grouping.to_string(),
            segments: EvalMetrics::from_predictions(&truth, &pred, labels.len()),
        },
        ga,
        samples: y.len(),
        dim,
    })
}

fn evaluate(
    segs: &[Seg],
    labels: &[i32],
    scaler: &Scaler,
    classifier: &Classifier,
) -> Result<EvalMetrics> {
    let refs: Vec<&[Vec<f64>]> = segs.iter().map(|s| s.rows).collect();
    let pred: Vec<usize> = classify_batch(labels, scaler, classifier, &refs)?
        .into_iter()
        .map(|p| p.0)
        .collect();
    let pos = |l: i32| labels.iter().position(|&c| c == l).unwrap_or(0);
    let truth: Vec<usize> = segs.iter().map(|s| pos(s.label)).collect();
    Ok(EvalMetrics::from_predictions(&truth, &pred, labels.len()))
}

/// Trains the class model (and the blocked-apple model) on `samples`, which were produced with
/// `pipeline`; `progress` receives the GA's per-generation reports.
pub fn train(
    samples: &SampleSet,
    pipeline: &PipelineParams,
    params: &TrainParams,
    progress: Option<TrainProgress>,
) -> Result<TrainOutcome> {
    let mut timings = Timings::default();
    let t = Instant::now();
    let train_segs: Vec<&super::samples::SegmentSample> = samples
        .segments
        .iter()
        .filter(|s| s.split == Split::Train)
        .collect();
    let test_segs: Vec<&super::samples::SegmentSample> = samples
        .segments
        .iter()
        .filter(|s| s.split == Split::Test)
        .collect();
    let mut classes: Vec<Class> = train_segs.iter().map(|s| s.class).collect();
    classes.sort_unstable();
    classes.dedup();
    if classes.len() < 2 {
        return Err(Error::InvalidInput(format!(
            "{}: the training split holds {} class(es) ({}); a model needs at least 2",
            samples.dataset.display(),
            classes.len(),
            classes
                .iter()
                .map(|c| c.name())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let labels: Vec<i32> = classes.iter().map(|c| c.id()).collect();
    fn to_seg<'a>(s: &&'a super::samples::SegmentSample) -> Seg<'a> {
        Seg {
            rows: &s.features.rows,
            label: s.class.id(),
            group: s.group,
        }
    }
    let tr: Vec<Seg> = train_segs.iter().map(to_seg).collect();
    // Test segments of classes the model does not know cannot be scored fairly; keep them out
    // and say so in the summary.
    let te: Vec<Seg> = test_segs
        .iter()
        .filter(|s| classes.contains(&s.class))
        .map(to_seg)
        .collect();
    let class_progress = progress.map(|p| move |g: &GaProgress| p(Stage::Classes, g));
    let head = fit_head(
        &tr,
        &labels,
        params,
        class_progress
            .as_ref()
            .map(|f| f as &(dyn Fn(&GaProgress) + Sync)),
    )?;
    timings.fit = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let test = if te.is_empty() {
        None
    } else {
        Some(evaluate(&te, &labels, &head.scaler, &head.classifier)?)
    };
    timings.test = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let (blocked, blocked_ga, blocked_skipped) = if params.blocked {
        match train_blocked(samples, params, progress)? {
            Ok((m, ga)) => (Some(m), ga, None),
            Err(why) => (None, None, Some(why)),
        }
    } else {
        (None, None, Some("not requested".to_string()))
    };
    timings.blocked = t.elapsed().as_secs_f64();

    let count = |segs: &[&super::samples::SegmentSample]| -> Vec<usize> {
        classes
            .iter()
            .map(|c| segs.iter().filter(|s| s.class == *c).count())
            .collect()
    };
    let mut dropped: Vec<(String, usize)> = samples
        .dropped
        .iter()
        .map(|(k, v)| (k.clone(), *v))
        .collect();
    let unknown = test_segs.len() - te.len();
    if unknown > 0 {
        dropped.push(("test class not in training".into(), unknown));
    }
    let model = Model {
        format: MODEL_FORMAT.into(),
        version: MODEL_VERSION,
        classes: classes.clone(),
        pipeline: pipeline.clone(),
        scaler: head.scaler,
        classifier: head.classifier,
        training: TrainingSummary {
            dataset: samples.dataset.display().to_string(),
            kind: samples.kind.name().into(),
            source: samples.source.name().into(),
            seed: params.seed,
            scenes: [
                samples.scene_count(Split::Train),
                samples.scene_count(Split::Test),
            ],
            groups: [samples.groups(Split::Train), samples.groups(Split::Test)],
            train_segments: count(&train_segs),
            test_segments: count(&test_segs),
            train_samples: head.samples,
            sample_dim: head.dim,
            dropped,
        },
        cv: CvMetrics {
            grouping: if head.cv.grouping == "group" {
                samples.grouping.to_string()
            } else {
                head.cv.grouping.clone()
            },
            ..head.cv
        },
        test,
        blocked,
    };
    Ok(TrainOutcome {
        model,
        ga: head.ga,
        blocked_ga,
        blocked_skipped,
        timings,
    })
}

/// Minimum apples per side (blocked / unblocked) in training for a blocked-apple model.
const MIN_BLOCKED_PER_CLASS: usize = 5;

/// One apple of the blocked-apple problem: its classifier rows, label and group.
type AppleRows = (Vec<Vec<f64>>, i32, usize);

type BlockedResult = std::result::Result<(BlockedModel, Option<GaResult>), String>;

fn train_blocked(
    samples: &SampleSet,
    params: &TrainParams,
    progress: Option<TrainProgress>,
) -> Result<BlockedResult> {
    // (rows, label, group) of the apples of a split with occlusion truth.
    let inputs = params.blocked_inputs;
    let apples = |split: Split| -> Result<Vec<AppleRows>> {
        samples
            .segments
            .iter()
            .filter(|s| s.split == split && s.class == Class::Apple)
            .filter_map(|s| {
                s.blocked.map(|b| {
                    let rows = inputs.rows(&s.features, s.cues.as_deref())?;
                    let label = if b {
                        BLOCKED_LABELS[0]
                    } else {
                        BLOCKED_LABELS[1]
                    };
                    Ok((rows, label, s.group))
                })
            })
            .collect()
    };
    let (tr_rows, te_rows) = (apples(Split::Train)?, apples(Split::Test)?);
    fn as_segs(v: &[AppleRows]) -> Vec<Seg<'_>> {
        v.iter()
            .map(|(rows, label, group)| Seg {
                rows,
                label: *label,
                group: *group,
            })
            .collect()
    }
    let tr = as_segs(&tr_rows);
    let te = as_segs(&te_rows);
    let count = |v: &[Seg]| {
        let b = v.iter().filter(|s| s.label == BLOCKED_LABELS[0]).count();
        [b, v.len() - b]
    };
    let (ntr, nte) = (count(&tr), count(&te));
    if ntr.iter().any(|&n| n < MIN_BLOCKED_PER_CLASS) {
        return Ok(Err(format!(
            "too few training apples with occlusion truth: {} blocked, {} unblocked (need {} \
             of each)",
            ntr[0], ntr[1], MIN_BLOCKED_PER_CLASS
        )));
    }
    let mut bp = params.clone();
    bp.ga.objective = params.blocked_objective;
    if params.blocked_balanced {
        let n = tr.len() as f64;
        bp.svm.class_weights = BLOCKED_LABELS
            .iter()
            .zip(ntr)
            .map(|(&l, c)| (l, n / (2.0 * c as f64)))
            .collect();
    }
    let p = progress.map(|p| move |g: &GaProgress| p(Stage::Blocked, g));
    let head = fit_head(
        &tr,
        &BLOCKED_LABELS,
        &bp,
        p.as_ref().map(|f| f as &(dyn Fn(&GaProgress) + Sync)),
    )?;
    let test = if te.is_empty() {
        None
    } else {
        Some(evaluate(
            &te,
            &BLOCKED_LABELS,
            &head.scaler,
            &head.classifier,
        )?)
    };
    let grouping = if head.cv.grouping == "group" {
        samples.grouping.to_string()
    } else {
        head.cv.grouping.clone()
    };
    Ok(Ok((
        BlockedModel {
            inputs,
            scaler: head.scaler,
            classifier: head.classifier,
            train_segments: ntr,
            test_segments: nte,
            cv: CvMetrics {
                grouping,
                ..head.cv
            },
            test,
        },
        head.ga,
    )))
}
