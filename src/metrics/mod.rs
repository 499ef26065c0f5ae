//! Classification metrics for the reports: the confusion matrix with the paper's one-vs-rest
//! semantics, and precision–recall curves with scikit-learn's exact conventions.
//!
//! - [`confusion`]: [`ConfusionMatrix`] (rows = true class, columns = predicted class, ALGORITHMS.md
//!   §9.1), per-class recall, precision, F1 and the one-vs-rest accuracy (TP + TN)/n of Tao & Zhou's
//!   Table 4, kept as exact fractions ([`Ratio`]) so a report can print `108/117` and a percentage
//!   truncated or rounded exactly.
//! - [`pr`]: [`precision_recall_curve`], [`average_precision`] and [`auc`], equal to
//!   `sklearn.metrics.precision_recall_curve`, `average_precision_score` and `auc` (§9.2–§9.3).
//!
//! The one convention to know: one-vs-rest "accuracy" is *not* overall accuracy. It is inflated for
//! rare classes, so always report it next to recall and precision.

pub mod confusion;
pub mod pr;

pub use confusion::{ClassCounts, ClassMetrics, ConfusionMatrix, MetricsReport, Ratio, Rounding};
pub use pr::{
    PrCurve, auc, average_precision, average_precision_from_curve, macro_average_precision,
    precision_recall_curve,
};
