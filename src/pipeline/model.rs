//! The model file: a versioned JSON document holding everything needed to classify the segments
//! of a new scan — the pipeline parameters the training data went through, the classes, the
//! scaler, the classifier (GA-tuned SVM, plain SVM, k-NN or random forest), how keypoint
//! predictions become one segment decision, a summary of the training data, cross-validation
//! and held-out test metrics, and optionally the blocked-apple classifier (§8.6).
//!
//! The file never holds timings or paths of the machine it was made on, so the same dataset and
//! seed give a byte-identical file. [`Model::load`] checks the format tag and version before it
//! decodes the rest, so a model of another version gets an error saying so rather than a
//! complaint about some field.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

use super::PipelineParams;
use crate::atomic::write_bytes_atomic;
use crate::class::Class;
use crate::classify::{Knn, KnnParams, RandomForest, Scaler, SvmModel};
use crate::error::{Error, FileHeader, Result};
use crate::features::describe::SegmentFeatures;

/// Version of the model format this build reads and writes. Bump it whenever a field changes
/// meaning or layout.
pub const MODEL_VERSION: u32 = 1;

/// Format tag stored in every model file.
pub const MODEL_FORMAT: &str = "pomona-model";

/// A summary of the GA run that chose (C, γ) (the full history is printed by `pomona train`
/// and kept here per generation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaSummary {
    /// log2 C of the best individual.
    pub log2_c: f64,
    /// log2 γ of the best individual.
    pub log2_gamma: f64,
    /// Its cross-validation accuracy over samples (keypoint rows or pooled segments).
    pub cv_sample_accuracy: f64,
    /// Distinct fitness evaluations (each one k-fold cross-validation).
    pub evaluations: usize,
    /// Generations run (the initial population counts as 0).
    pub generations: usize,
    /// True when the patience rule stopped the run.
    pub stopped_early: bool,
    /// Best accuracy so far after each generation (the convergence history).
    pub best_accuracy_history: Vec<f64>,
}

/// The trained classifier over scaled samples. Class labels are [`Class`] ids (or, for the
/// blocked-apple model, 0 = blocked and 1 = unblocked).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Classifier {
    /// RBF C-SVC with (C, γ) tuned by the GA (§8.3).
    GaSvm {
        /// The SVM trained on all training samples with the GA's best (C, γ).
        svm: SvmModel,
        /// How (C, γ) were found.
        tuning: GaSummary,
    },
    /// RBF C-SVC with LIBSVM's defaults C = 1, γ = 1/d (Table 7 baseline).
    Svm(SvmModel),
    /// k-NN on the scaled samples (§8.4); the k-d tree is rebuilt on load.
    Knn {
        /// Neighbours.
        k: usize,
        /// Scaled training samples.
        rows: Vec<Vec<f64>>,
        /// Their labels.
        labels: Vec<i32>,
    },
    /// Random forest (§8.5).
    Forest(RandomForest),
}

impl Classifier {
    /// Short name (`ga-svm`, `svm`, `knn`, `rf`).
    pub fn name(&self) -> &'static str {
        match self {
            Classifier::GaSvm { .. } => "ga-svm",
            Classifier::Svm(_) => "svm",
            Classifier::Knn { .. } => "knn",
            Classifier::Forest(_) => "rf",
        }
    }

    /// Per sample: the predicted label's position in `labels` and one score per entry of
    /// `labels` (higher = more likely). SVM scores are decision-value based (§8.1 "Scores for
    /// P-R curves"), k-NN and forest scores are probabilities. Samples must already be scaled.
    pub fn predict_scores(
        &self,
        labels: &[i32],
        rows: &[Vec<f64>],
    ) -> Result<Vec<(usize, Vec<f64>)>> {
        let pos = |l: i32| {
            labels.iter().position(|&c| c == l).ok_or_else(|| {
                Error::InvalidInput(format!("model: classifier predicts unknown label {l}"))
            })
        };
        // Map a score vector in the classifier's own class order onto `labels` order.
        let remap = |own: &[i32], s: &[f64]| -> Vec<f64> {
            labels
                .iter()
                .map(|l| {
                    own.iter()
                        .position(|c| c == l)
                        .and_then(|i| s.get(i).copied())
                        .unwrap_or(f64::NEG_INFINITY)
                })
                .collect()
        };
        match self {
            Classifier::GaSvm { svm, .. } | Classifier::Svm(svm) => svm
                .predict_many(rows)?
                .into_iter()
                .map(|p| Ok((pos(p.label)?, remap(&svm.classes, &p.scores))))
                .collect(),
            Classifier::Knn {
                k,
                rows: x,
                labels: y,
            } => {
                let knn = Knn::fit(x, y, KnnParams { k: *k })?;
                let own = knn.classes().to_vec();
                rows.par_iter()
                    .map(|r| {
                        let p = knn.predict_proba(r)?;
                        let s = remap(&own, &p);
                        Ok((argmax_first(&s), s))
                    })
                    .collect()
            }
            Classifier::Forest(rf) => rows
                .par_iter()
                .map(|r| {
                    let p = rf.predict_proba(r)?;
                    let s = remap(&rf.classes, &p);
                    Ok((argmax_first(&s), s))
                })
                .collect(),
        }
    }
}

/// Index of the largest value, the first on ties.
fn argmax_first(s: &[f64]) -> usize {
    let mut best = 0;
    for (i, v) in s.iter().enumerate() {
        if *v > s[best] {
            best = i;
        }
    }
    best
}

/// Quality of segment predictions against the truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalMetrics {
    /// Segments evaluated.
    pub segments: usize,
    /// Fraction of segments predicted correctly.
    pub accuracy: f64,
    /// Confusion counts, row = true class, column = predicted class, in the model's class order.
    pub confusion: Vec<Vec<u64>>,
    /// Recall per class (`None` when the class has no segment).
    pub recall: Vec<Option<f64>>,
    /// Precision per class (`None` when nothing was predicted as the class).
    pub precision: Vec<Option<f64>>,
}

impl EvalMetrics {
    /// Metrics of predicted against true class positions (both indices into the class list of
    /// length `n_classes`).
    pub fn from_predictions(truth: &[usize], pred: &[usize], n_classes: usize) -> EvalMetrics {
        let mut confusion = vec![vec![0u64; n_classes]; n_classes];
        for (&t, &p) in truth.iter().zip(pred) {
            if t < n_classes && p < n_classes {
                confusion[t][p] += 1;
            }
        }
        let correct: u64 = (0..n_classes).map(|c| confusion[c][c]).sum();
        let ratio = |num: u64, den: u64| (den > 0).then(|| num as f64 / den as f64);
        let recall = (0..n_classes)
            .map(|c| ratio(confusion[c][c], confusion[c].iter().sum()))
            .collect();
        let precision = (0..n_classes)
            .map(|c| {
                ratio(
                    confusion[c][c],
                    (0..n_classes).map(|t| confusion[t][c]).sum(),
                )
            })
            .collect();
        EvalMetrics {
            segments: truth.len(),
            accuracy: ratio(correct, truth.len() as u64).unwrap_or(0.0),
            confusion,
            recall,
            precision,
        }
    }
}

impl EvalMetrics {
    /// Balanced accuracy: the mean recall over the classes that have segments (`None` when
    /// none has). 50 % for a classifier that always answers one class of two.
    pub fn balanced_accuracy(&self) -> Option<f64> {
        let r: Vec<f64> = self.recall.iter().flatten().copied().collect();
        (!r.is_empty()).then(|| r.iter().sum::<f64>() / r.len() as f64)
    }
}

/// Cross-validation on the training split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CvMetrics {
    /// Number of folds.
    pub folds: usize,
    /// What a fold group is (`tree`, `scene` or `segment`): no group spans two folds.
    pub grouping: String,
    /// Segment-level metrics of the out-of-fold predictions (each fold's model trained with the
    /// final hyper-parameters on the other folds). With GA tuning the hyper-parameters were
    /// chosen on the same folds, so this is an optimistic estimate; the held-out test is not.
    pub segments: EvalMetrics,
}

/// Counts of the data a model was trained and tested on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingSummary {
    /// The dataset as given on the command line.
    pub dataset: String,
    /// Its layout (`manifest`, `labelled_scenes`, `class_folders`).
    pub kind: String,
    /// Where segments came from (`ground_truth` or `region_grown`).
    pub source: String,
    /// Seed of folds, GA and forest.
    pub seed: u64,
    /// Scenes in the training and test split.
    pub scenes: [usize; 2],
    /// Trees (or scenes when trees are unknown) in the training and test split.
    pub groups: [usize; 2],
    /// Training segments per class (model class order).
    pub train_segments: Vec<usize>,
    /// Test segments per class.
    pub test_segments: Vec<usize>,
    /// Classifier input samples (keypoint rows or pooled segments) in training.
    pub train_samples: usize,
    /// Dimension of a classifier input sample.
    pub sample_dim: usize,
    /// Segments dropped while building samples, by reason.
    pub dropped: Vec<(String, usize)>,
}

/// Blocked (≥ 50 % occluded) versus unblocked apples (seed 002 §5, ALGORITHMS.md §8.6), a second
/// classifier over the segment's occlusion cues, its descriptor rows, or both ([`BlockedInputs`]).
/// Labels: 0 = blocked, 1 = unblocked (the positive class).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockedModel {
    /// What the classifier reads: descriptor rows, occlusion cues, or both.
    #[serde(default)]
    pub inputs: BlockedInputs,
    /// Scaler fitted on the training apples.
    pub scaler: Scaler,
    /// The classifier.
    pub classifier: Classifier,
    /// Training apples: [blocked, unblocked].
    pub train_segments: [usize; 2],
    /// Test apples: [blocked, unblocked].
    pub test_segments: [usize; 2],
    /// Cross-validation on the training apples.
    pub cv: CvMetrics,
    /// Held-out test apples (absent when the dataset has no test split).
    pub test: Option<EvalMetrics>,
}

/// What the blocked-apple classifier reads for one apple segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BlockedInputs {
    /// The class model's descriptor rows (what seed 002 §5 used; Table 8). Models written before
    /// the cues existed read as this.
    #[default]
    Descriptor,
    /// The occlusion cues of [`blocked_cues`] only, one row per segment.
    Cues,
    /// Each descriptor row followed by the cues.
    DescriptorAndCues,
}

impl BlockedInputs {
    /// Command-line name (`descriptor`, `cues`, `descriptor-and-cues`).
    pub fn name(self) -> &'static str {
        match self {
            BlockedInputs::Descriptor => "descriptor",
            BlockedInputs::Cues => "cues",
            BlockedInputs::DescriptorAndCues => "descriptor-and-cues",
        }
    }

    /// True when the segment's points are needed (the cues are computed from them).
    pub fn needs_points(self) -> bool {
        self != BlockedInputs::Descriptor
    }

    /// The classifier rows of one segment from its descriptor rows and (when needed) its cues.
    pub fn rows(self, feats: &SegmentFeatures, cues: Option<&[f64]>) -> Result<Vec<Vec<f64>>> {
        let cues = || {
            cues.ok_or_else(|| {
                Error::InvalidInput(
                    "the blocked-apple model needs the occlusion cues of the segment".into(),
                )
            })
        };
        Ok(match self {
            BlockedInputs::Descriptor => feats.rows.clone(),
            BlockedInputs::Cues => vec![cues()?.to_vec()],
            BlockedInputs::DescriptorAndCues => {
                let c = cues()?;
                feats
                    .rows
                    .iter()
                    .map(|r| r.iter().chain(c).copied().collect())
                    .collect()
            }
        })
    }
}

/// Names of the values [`blocked_cues`] returns, in order.
pub const BLOCKED_CUE_NAMES: [&str; 10] = [
    "ln_points",
    "view_distance",
    "sphere_radius",
    "sphere_visible_fraction",
    "sphere_rms_over_radius",
    "centroid_offset_over_radius",
    "spread_major",
    "spread_minor",
    "spread_ratio",
    "extent_over_diameter",
];

/// Occlusion cues of one apple segment (`points`, rows of `cloud`, metres) seen from the
/// cloud's viewpoint (the origin when it has none), for the blocked-apple classifier (§8.6,
/// seed 002 §5), in [`BLOCKED_CUE_NAMES`] order:
///
/// - its size: ln(point count) and the distance of its centroid from the viewpoint;
/// - a geometric sphere fit ([`crate::fruit::fit_geometric`] from the algebraic fit): radius
///   (clamped to [5 mm, 15 cm]), the share of the sphere's silhouette the points cover
///   ([`crate::fruit::visible_fraction`], the estimate `pomona fruits` uses), the RMS residual
///   over the radius, and how far the points' centroid sits from the sphere's centre across the
///   line of sight, over the radius (0 for a fully seen fruit, about 0.42 for a half disk);
/// - the shape of the points projected onto the plane across the line of sight: the square
///   roots of the two eigenvalues of their covariance (a full disk of radius R gives R/2 for
///   both, a half disk R/2 and 0.26 R), their ratio, and the extent along the major axis over
///   the fitted diameter.
///
/// Every value is finite: a segment too small or too flat for a sphere fit falls back to the
/// centroid and the spread of its points.
pub fn blocked_cues(cloud: &crate::cloud::PointCloud, points: &[usize]) -> Vec<f64> {
    use crate::fruit::{LmParams, Sphere, VisibilityParams, fit_algebraic, fit_geometric};
    let pos = &cloud.positions;
    let idx: Vec<usize> = points
        .iter()
        .copied()
        .filter(|&i| pos.get(i).is_some_and(|p| p.iter().all(|v| v.is_finite())))
        .collect();
    let n = idx.len();
    let vp = cloud.viewpoint.unwrap_or([0.0; 3]);
    let mut c = [0.0; 3];
    for &i in &idx {
        for k in 0..3 {
            c[k] += pos[i][k];
        }
    }
    if n > 0 {
        c.iter_mut().for_each(|v| *v /= n as f64);
    }
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let view = sub(c, vp);
    let dist = dot(view, view).sqrt();
    // Plane across the line of sight through the centroid.
    let w = if dist > 0.0 {
        [view[0] / dist, view[1] / dist, view[2] / dist]
    } else {
        [0.0, 0.0, 1.0]
    };
    let helper = if w[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let e1 = {
        let v = cross(w, helper);
        let l = dot(v, v).sqrt();
        [v[0] / l, v[1] / l, v[2] / l]
    };
    let e2 = cross(w, e1);
    let uv: Vec<[f64; 2]> = idx
        .iter()
        .map(|&i| {
            let d = sub(pos[i], c);
            [dot(d, e1), dot(d, e2)]
        })
        .collect();
    let (mut suu, mut svv, mut suv) = (0.0, 0.0, 0.0);
    for p in &uv {
        suu += p[0] * p[0];
        svv += p[1] * p[1];
        suv += p[0] * p[1];
    }
    let m = n.max(1) as f64;
    let (suu, svv, suv) = (suu / m, svv / m, suv / m);
    let tr = 0.5 * (suu + svv);
    let disc = (0.25 * (suu - svv).powi(2) + suv * suv).sqrt();
    let (l1, l2) = ((tr + disc).max(0.0), (tr - disc).max(0.0));
    // Major axis direction, and the extent of the points along it.
    let major = if suv.abs() > 1e-300 || suu >= svv {
        let (a, b) = if suv.abs() > 1e-300 {
            (l1 - svv, suv)
        } else {
            (1.0, 0.0)
        };
        let l = (a * a + b * b).sqrt().max(1e-300);
        [a / l, b / l]
    } else {
        [0.0, 1.0]
    };
    let along: Vec<f64> = uv
        .iter()
        .map(|p| p[0] * major[0] + p[1] * major[1])
        .collect();
    let extent = along.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        - along.iter().copied().fold(f64::INFINITY, f64::min);
    let extent = if extent.is_finite() { extent } else { 0.0 };

    let fallback = Sphere {
        center: c,
        radius: (2.0 * l1.sqrt()).max(0.005),
    };
    let fit = fit_algebraic(pos, &idx)
        .filter(Sphere::is_finite)
        .and_then(|init| fit_geometric(pos, &idx, &init, &LmParams::default()))
        .filter(|f| f.sphere.is_finite() && f.rms.is_finite());
    let (sphere, rms) = match fit {
        Some(f) => (f.sphere, f.rms),
        None => (fallback, 0.0),
    };
    let r = sphere.radius.clamp(0.005, 0.15);
    let sphere = Sphere {
        radius: r,
        ..sphere
    };
    let vis = crate::fruit::visible_fraction(pos, &idx, &sphere, vp, &VisibilityParams::default());
    let off = sub(c, sphere.center);
    let offset = (dot(off, e1).powi(2) + dot(off, e2).powi(2)).sqrt() / r;
    let (s1, s2) = (l1.sqrt(), l2.sqrt());
    let out = [
        (n as f64 + 1.0).ln(),
        dist,
        r,
        vis,
        (rms / r).min(1.0),
        offset.min(2.0),
        s1,
        s2,
        if s1 > 0.0 { s2 / s1 } else { 0.0 },
        (extent / (2.0 * r)).min(4.0),
    ];
    out.iter()
        .map(|v| if v.is_finite() { *v } else { 0.0 })
        .collect()
}

/// Label ids of the blocked-apple model, in its score order.
pub const BLOCKED_LABELS: [i32; 2] = [0, 1];

/// What the blocked-apple model says about one apple segment.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockedPrediction {
    /// True when the apple is predicted to be at least 50 % occluded.
    pub blocked: bool,
    /// Scores `[blocked, unblocked]`, higher = more likely.
    pub scores: Vec<f64>,
}

/// A trained pipeline model (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Model {
    /// Always [`MODEL_FORMAT`].
    pub format: String,
    /// [`MODEL_VERSION`] of the build that wrote it.
    pub version: u32,
    /// The classes the model distinguishes, in score order.
    pub classes: Vec<Class>,
    /// The pipeline the training segments went through.
    pub pipeline: PipelineParams,
    /// Scaler fitted on the training samples only (§8.2).
    pub scaler: Scaler,
    /// The classifier.
    pub classifier: Classifier,
    /// What it was trained on.
    pub training: TrainingSummary,
    /// Cross-validation on the training split.
    pub cv: CvMetrics,
    /// Held-out test split (trees never seen in training); absent when the dataset has none.
    pub test: Option<EvalMetrics>,
    /// The blocked-apple classifier, when the dataset had occlusion ground truth.
    pub blocked: Option<BlockedModel>,
}

/// What the model says about one segment.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentPrediction {
    /// The predicted class.
    pub class: Class,
    /// One score per model class ([`Model::classes`] order), higher = more likely, for P-R
    /// curves: the mean over the segment's samples.
    pub scores: Vec<f64>,
    /// Votes per model class (samples predicted as each class).
    pub votes: Vec<usize>,
}

/// Classifies segments given as their descriptor rows (one per keypoint under §6.4 option A,
/// else a single row) by the §6.4A vote: per segment (predicted position in `labels`, mean
/// scores, votes). All rows go through the scaler and the classifier in one parallel batch.
#[allow(clippy::type_complexity)] // (segment, scores, votes) rows, used once by the caller
pub(crate) fn classify_batch(
    labels: &[i32],
    scaler: &Scaler,
    classifier: &Classifier,
    segments: &[&[Vec<f64>]],
) -> Result<Vec<(usize, Vec<f64>, Vec<usize>)>> {
    if let Some(i) = segments.iter().position(|r| r.is_empty()) {
        return Err(Error::InvalidInput(format!(
            "segment {i} has no descriptor rows"
        )));
    }
    let flat: Vec<Vec<f64>> = segments
        .iter()
        .flat_map(|r| r.iter())
        .map(|r| scaler.transform_row(r))
        .collect::<Result<_>>()?;
    let preds = classifier.predict_scores(labels, &flat)?;
    let mut out = Vec::with_capacity(segments.len());
    let mut start = 0;
    for r in segments {
        out.push(vote(labels.len(), &preds[start..start + r.len()]));
        start += r.len();
    }
    Ok(out)
}

/// §6.4A vote over per-sample predictions: majority, ties to the larger summed score, then to the
/// lower index. Returns (winner, mean scores, votes).
pub(crate) fn vote(n: usize, preds: &[(usize, Vec<f64>)]) -> (usize, Vec<f64>, Vec<usize>) {
    let mut votes = vec![0usize; n];
    let mut sums = vec![0.0; n];
    for (c, s) in preds {
        if let Some(v) = votes.get_mut(*c) {
            *v += 1;
        }
        for (a, b) in sums.iter_mut().zip(s) {
            *a += b;
        }
    }
    let mut best = 0;
    for c in 1..n {
        if votes[c] > votes[best] || (votes[c] == votes[best] && sums[c] > sums[best]) {
            best = c;
        }
    }
    let m = preds.len().max(1) as f64;
    (best, sums.into_iter().map(|s| s / m).collect(), votes)
}

/// True when a JSON error means the input was cut short: serde_json's end-of-input category, or
/// a syntax error found at the last non-blank byte (a file cut inside a number or a literal,
/// e.g. `1e` or `tru`, is reported as an invalid value there, not as end of input).
fn ends_at_eof(bytes: &[u8], e: &serde_json::Error) -> bool {
    use serde_json::error::Category;
    match e.classify() {
        Category::Eof => true,
        Category::Syntax => {
            let end = bytes
                .iter()
                .rposition(|b| !b.is_ascii_whitespace())
                .map_or(0, |i| i + 1);
            // serde_json counts lines from 1 and columns in bytes from 1 (0 at a line start).
            let line_start = if e.line() <= 1 {
                Some(0)
            } else {
                bytes
                    .iter()
                    .enumerate()
                    .filter(|(_, b)| **b == b'\n')
                    .nth(e.line() - 2)
                    .map(|(i, _)| i + 1)
            };
            line_start.is_some_and(|s| s + e.column() >= end)
        }
        _ => false,
    }
}

fn class_labels(classes: &[Class]) -> Vec<i32> {
    classes.iter().map(|c| c.id()).collect()
}

impl Model {
    /// Reads a model file. A missing or unreadable file, a file that is not JSON or is cut
    /// short, a file of another format or version, and a model that is internally inconsistent
    /// each give a typed error naming the file.
    pub fn load(path: &Path) -> Result<Model> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Model::from_json(path, &bytes)
    }

    /// Decodes a model from JSON bytes; `path` is only used in error messages.
    pub fn from_json(path: &Path, bytes: &[u8]) -> Result<Model> {
        let json_err = |e: serde_json::Error| {
            let detail = e.to_string();
            if ends_at_eof(bytes, &e) {
                Error::Truncated {
                    path: path.to_path_buf(),
                    format: "model JSON",
                    detail,
                }
            } else {
                Error::Malformed {
                    path: path.to_path_buf(),
                    format: "model JSON",
                    detail,
                }
            }
        };
        // Check the tag and version first, so that another version is reported as such.
        let header: FileHeader = serde_json::from_slice(bytes).map_err(json_err)?;
        header.check(
            path,
            "model",
            MODEL_FORMAT,
            MODEL_VERSION,
            " (not a Pomona model file)",
            "retrain it with `pomona train`",
        )?;
        let model: Model = serde_json::from_slice(bytes).map_err(json_err)?;
        model.check().map_err(|detail| Error::Malformed {
            path: path.to_path_buf(),
            format: "model JSON",
            detail,
        })?;
        Ok(model)
    }

    /// Internal consistency: classes, scaler and classifier dimensions agree.
    fn check(&self) -> std::result::Result<(), String> {
        if self.classes.len() < 2 {
            return Err(format!(
                "{} classes; a model needs at least 2",
                self.classes.len()
            ));
        }
        let d = self.scaler.n_features();
        if self.scaler.spread.len() != d || d == 0 {
            return Err("the scaler's minima and maxima differ in length".into());
        }
        let dims = |c: &Classifier| match c {
            Classifier::GaSvm { svm, .. } | Classifier::Svm(svm) => svm.n_features,
            Classifier::Knn { rows, .. } => rows.first().map_or(0, Vec::len),
            Classifier::Forest(rf) => rf.n_features,
        };
        if dims(&self.classifier) != d {
            return Err(format!(
                "the classifier expects {} features but the scaler {d}",
                dims(&self.classifier)
            ));
        }
        if let Some(b) = &self.blocked
            && dims(&b.classifier) != b.scaler.n_features()
        {
            return Err("the blocked-apple classifier and its scaler disagree".into());
        }
        Ok(())
    }

    /// Writes the model as pretty JSON, atomically (temporary sibling, then rename).
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut bytes = serde_json::to_vec_pretty(self)
            .map_err(|e| Error::io(path, std::io::Error::other(e)))?;
        bytes.push(b'\n');
        write_bytes_atomic(path, &bytes)
    }

    /// Classifies described segments: one prediction per segment (keypoint vote per §6.4
    /// option A, or the pooled row). All rows are classified in one parallel batch.
    pub fn classify_segments(&self, feats: &[SegmentFeatures]) -> Result<Vec<SegmentPrediction>> {
        let labels = class_labels(&self.classes);
        let rows: Vec<&[Vec<f64>]> = feats.iter().map(|f| f.rows.as_slice()).collect();
        Ok(
            classify_batch(&labels, &self.scaler, &self.classifier, &rows)?
                .into_iter()
                .map(|(c, scores, votes)| SegmentPrediction {
                    class: self.classes[c],
                    scores,
                    votes,
                })
                .collect(),
        )
    }

    /// Blocked-apple decision for one apple segment from its descriptor rows alone, or `None`
    /// when the model has no blocked classifier or its classifier reads occlusion cues (use
    /// [`Self::classify_blocked_at`] then).
    pub fn classify_blocked(&self, feats: &SegmentFeatures) -> Result<Option<BlockedPrediction>> {
        Ok(self
            .classify_blocked_segments(std::slice::from_ref(feats))?
            .and_then(|mut v| v.pop()))
    }

    /// Blocked-apple decisions for many apple segments from their descriptor rows alone, or
    /// `None` when the model has no blocked classifier or its classifier reads occlusion cues.
    pub fn classify_blocked_segments(
        &self,
        feats: &[SegmentFeatures],
    ) -> Result<Option<Vec<BlockedPrediction>>> {
        match &self.blocked {
            Some(b) if !b.inputs.needs_points() => {
                self.classify_blocked_with_cues(feats, &vec![Vec::new(); feats.len()])
            }
            _ => Ok(None),
        }
    }

    /// Blocked-apple decision for one apple segment of `cloud` (its rows `points`, the cloud
    /// the descriptor `feats` was computed on), or `None` when the model has no blocked
    /// classifier. Computes the [`blocked_cues`] when the classifier reads them.
    pub fn classify_blocked_at(
        &self,
        cloud: &crate::cloud::PointCloud,
        points: &[usize],
        feats: &SegmentFeatures,
    ) -> Result<Option<BlockedPrediction>> {
        let Some(b) = &self.blocked else {
            return Ok(None);
        };
        let cues = if b.inputs.needs_points() {
            blocked_cues(cloud, points)
        } else {
            Vec::new()
        };
        Ok(self
            .classify_blocked_with_cues(std::slice::from_ref(feats), &[cues])?
            .and_then(|mut v| v.pop()))
    }

    /// Blocked-apple decisions for many apple segments given their descriptor rows and their
    /// [`blocked_cues`] (parallel to `feats`; ignored by a descriptor-only classifier), in one
    /// batch, or `None` when the model has no blocked classifier.
    pub fn classify_blocked_with_cues(
        &self,
        feats: &[SegmentFeatures],
        cues: &[Vec<f64>],
    ) -> Result<Option<Vec<BlockedPrediction>>> {
        let Some(b) = &self.blocked else {
            return Ok(None);
        };
        if cues.len() != feats.len() {
            return Err(Error::InvalidInput(format!(
                "blocked apples: {} segments but {} cue rows",
                feats.len(),
                cues.len()
            )));
        }
        let rows: Vec<Vec<Vec<f64>>> = feats
            .iter()
            .zip(cues)
            .map(|(f, c)| b.inputs.rows(f, Some(c)))
            .collect::<Result<_>>()?;
        let refs: Vec<&[Vec<f64>]> = rows.iter().map(Vec::as_slice).collect();
        Ok(Some(
            classify_batch(&BLOCKED_LABELS, &b.scaler, &b.classifier, &refs)?
                .into_iter()
                .map(|(c, scores, _)| BlockedPrediction {
                    blocked: BLOCKED_LABELS[c] == 0,
                    scores,
                })
                .collect(),
        ))
    }
}
