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
use crate::error::{Error, Result};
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
/// classifier over the same descriptors. Labels: 0 = blocked, 1 = unblocked (the positive class).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockedModel {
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
            if e.classify() == serde_json::error::Category::Eof {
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
        #[derive(Deserialize)]
        struct Header {
            format: Option<String>,
            version: Option<serde_json::Value>,
        }
        let header: Header = serde_json::from_slice(bytes).map_err(json_err)?;
        if header.format.as_deref() != Some(MODEL_FORMAT) {
            return Err(Error::Unsupported {
                path: path.to_path_buf(),
                format: "model",
                detail: format!(
                    "format tag is {:?}, expected \"{MODEL_FORMAT}\" (not a Pomona model file)",
                    header.format.unwrap_or_default()
                ),
            });
        }
        match header.version.as_ref().and_then(serde_json::Value::as_u64) {
            Some(v) if v == u64::from(MODEL_VERSION) => {}
            v => {
                return Err(Error::Unsupported {
                    path: path.to_path_buf(),
                    format: "model",
                    detail: format!(
                        "model version {}, but this build of pomona reads version \
                         {MODEL_VERSION}; retrain it with `pomona train`",
                        v.map_or_else(|| "missing".to_string(), |v| v.to_string())
                    ),
                });
            }
        }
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

    /// Blocked-apple decision for one apple segment, or `None` when the model has no blocked
    /// classifier.
    pub fn classify_blocked(&self, feats: &SegmentFeatures) -> Result<Option<BlockedPrediction>> {
        Ok(self
            .classify_blocked_segments(std::slice::from_ref(feats))?
            .and_then(|mut v| v.pop()))
    }

    /// Blocked-apple decisions for many apple segments in one batch, or `None` when the model
    /// has no blocked classifier.
    pub fn classify_blocked_segments(
        &self,
        feats: &[SegmentFeatures],
    ) -> Result<Option<Vec<BlockedPrediction>>> {
        let Some(b) = &self.blocked else {
            return Ok(None);
        };
        let rows: Vec<&[Vec<f64>]> = feats.iter().map(|f| f.rows.as_slice()).collect();
        Ok(Some(
            classify_batch(&BLOCKED_LABELS, &b.scaler, &b.classifier, &rows)?
                .into_iter()
                .map(|(c, scores, _)| BlockedPrediction {
                    blocked: BLOCKED_LABELS[c] == 0,
                    scores,
                })
                .collect(),
        ))
    }
}
