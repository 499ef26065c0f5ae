//! Classifiers for segment and keypoint descriptors (ALGORITHMS.md §8): svm-scale scaling, the
//! multi-class RBF C-SVC (one-vs-one over linfa-svm), the GA tuner of (C, γ) with grouped
//! stratified k-fold cross-validation, and the k-NN and random-forest baselines of Table 7.
//!
//! Every routine here takes its samples as rows (`&[Vec<f64>]`, one row per sample, all of the
//! same length) and labels as `i32` class ids, does no I/O and prints nothing. Randomised
//! routines take an explicit seed and are deterministic for it.

pub mod cv;
pub mod fitness;
pub mod forest;
pub mod ga;
pub mod knn;
pub mod scale;
mod smo;
pub mod svm;
pub mod toy;

pub use cv::{Folds, grouped_stratified_folds};
pub use fitness::CvContext;
pub use forest::{ForestParams, RandomForest};
pub use ga::{
    GaParams, GaProgress, GaResult, GridResult, cv_fitness, grid_search, grid_search_in, tune_svm,
};
pub use knn::{Knn, KnnParams};
pub use scale::{ScaleMethod, Scaler};
pub use svm::{SvmBackend, SvmModel, SvmParams};

use crate::{Error, Result};

/// Checks that `rows` is a non-empty rectangular matrix of finite values with as many rows as
/// `n_labels` (when given), and returns its number of columns.
///
/// Every classifier calls this first so that malformed input becomes a typed error naming the
/// stage (`what`) instead of a panic deep inside a solver.
pub fn check_rows(what: &str, rows: &[Vec<f64>], n_labels: Option<usize>) -> Result<usize> {
    let Some(first) = rows.first() else {
        return Err(Error::InvalidInput(format!("{what}: no samples")));
    };
    let d = first.len();
    if d == 0 {
        return Err(Error::InvalidInput(format!(
            "{what}: samples have no features"
        )));
    }
    if let Some(n) = n_labels
        && n != rows.len()
    {
        return Err(Error::InvalidInput(format!(
            "{what}: {} samples but {n} labels",
            rows.len()
        )));
    }
    for (i, r) in rows.iter().enumerate() {
        if r.len() != d {
            return Err(Error::InvalidInput(format!(
                "{what}: sample {i} has {} features, sample 0 has {d}",
                r.len()
            )));
        }
        if let Some(j) = r.iter().position(|v| !v.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "{what}: sample {i} feature {j} is not finite ({})",
                r[j]
            )));
        }
    }
    Ok(d)
}

/// The distinct labels in order of first appearance (LIBSVM's label order, §8.1).
pub fn label_order(labels: &[i32]) -> Vec<i32> {
    let mut out: Vec<i32> = Vec::new();
    for &l in labels {
        if !out.contains(&l) {
            out.push(l);
        }
    }
    out
}

/// The class with the highest probability in `p` (one entry per class in `classes`); ties go to
/// the first, i.e. the smallest class. Shared by the k-NN and random-forest baselines.
pub(crate) fn most_probable(p: &[f64], classes: &[i32]) -> i32 {
    let mut best = 0;
    for c in 1..p.len() {
        if p[c] > p[best] {
            best = c;
        }
    }
    classes.get(best).copied().unwrap_or_default()
}
