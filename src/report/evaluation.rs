//! The numbers of a report, computed from plain predictions: one [`ScoredSet`] (a model's
//! predictions and per-class scores on a test set) becomes a [`SetMetrics`] (confusion matrix,
//! Table 4 metrics, one-vs-rest P-R curve, average precision and trapezoid AUC per class).

use crate::error::{Error, Result};
use crate::metrics::{
    ConfusionMatrix, MetricsReport, PrCurve, auc, average_precision_from_curve,
    precision_recall_curve,
};

/// The predictions of one model on one test set, as plain data.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ScoredSet {
    /// Name shown in legends and tables, e.g. `Color-FPFH` or `GA-SVM`.
    pub name: String,
    /// True class index of every test sample.
    pub truth: Vec<usize>,
    /// Predicted class index of every test sample.
    pub predicted: Vec<usize>,
    /// Per sample, one score per class (higher = more likely that class); used for the
    /// one-vs-rest P-R curves. Probabilities, decision values or vote fractions all work.
    pub scores: Vec<Vec<f64>>,
    /// Extra facts printed beside the set (e.g. `("dimension", "39")`).
    pub facts: Vec<(String, String)>,
}

/// One class's ranking quality.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassRanking {
    /// The one-vs-rest P-R curve (scikit-learn conventions).
    pub curve: PrCurve,
    /// Average precision; `None` when the class has no positive test sample.
    pub average_precision: Option<f64>,
    /// Trapezoid area under (recall, precision); `None` without positives.
    pub pr_auc: Option<f64>,
}

/// Everything computed for one [`ScoredSet`].
#[derive(Debug, Clone, PartialEq)]
pub struct SetMetrics {
    /// The set's name.
    pub name: String,
    /// Its facts, copied.
    pub facts: Vec<(String, String)>,
    /// Confusion matrix, rows = true class.
    pub confusion: ConfusionMatrix,
    /// Recall, precision, one-vs-rest accuracy per class; overall accuracy; macro means.
    pub report: MetricsReport,
    /// One entry per class.
    pub ranking: Vec<ClassRanking>,
}

impl SetMetrics {
    /// Mean AP over the classes that have positives (scikit-learn's macro average over the
    /// classes present); `None` when no class has positives.
    pub fn macro_average_precision(&self) -> Option<f64> {
        let aps: Vec<f64> = self
            .ranking
            .iter()
            .filter_map(|r| r.average_precision)
            .collect();
        (!aps.is_empty()).then(|| aps.iter().sum::<f64>() / aps.len() as f64)
    }
}

/// Computes the metrics of `set` over `n_classes` classes. Errors (naming the set) on
/// mismatched lengths, a class index out of range, a score row of the wrong length, non-finite
/// scores or an empty set.
pub fn evaluate_set(set: &ScoredSet, n_classes: usize) -> Result<SetMetrics> {
    let name = &set.name;
    let n = set.truth.len();
    if n == 0 {
        return Err(Error::InvalidInput(format!("{name}: no test samples")));
    }
    if set.predicted.len() != n || set.scores.len() != n {
        return Err(Error::InvalidInput(format!(
            "{name}: {n} true labels, {} predictions and {} score rows",
            set.predicted.len(),
            set.scores.len()
        )));
    }
    if let Some(i) = set.scores.iter().position(|r| r.len() != n_classes) {
        return Err(Error::InvalidInput(format!(
            "{name}: score row {i} has {} values for {n_classes} classes",
            set.scores[i].len()
        )));
    }
    let confusion = ConfusionMatrix::from_labels(&set.truth, &set.predicted, n_classes)
        .map_err(|e| Error::InvalidInput(format!("{name}: {e}")))?;
    let report = confusion.report();
    let mut ranking = Vec::with_capacity(n_classes);
    for c in 0..n_classes {
        let y: Vec<bool> = set.truth.iter().map(|&t| t == c).collect();
        let s: Vec<f64> = set.scores.iter().map(|r| r[c]).collect();
        let curve = precision_recall_curve(&y, &s)
            .map_err(|e| Error::InvalidInput(format!("{name}, class {c}: {e}")))?;
        let (average_precision, pr_auc) = if curve.no_positives {
            (None, None)
        } else {
            let a = auc(&curve.recall, &curve.precision)
                .map_err(|e| Error::InvalidInput(format!("{name}, class {c}: {e}")))?;
            (Some(average_precision_from_curve(&curve)), Some(a))
        };
        ranking.push(ClassRanking {
            curve,
            average_precision,
            pr_auc,
        });
    }
    Ok(SetMetrics {
        name: name.clone(),
        facts: set.facts.clone(),
        confusion,
        report,
        ranking,
    })
}
