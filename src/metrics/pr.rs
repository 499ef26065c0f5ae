//! Precision–recall curves, average precision and the trapezoid AUC, with scikit-learn's exact
//! conventions (ALGORITHMS.md §9.2–§9.3; `sklearn.metrics.precision_recall_curve`,
//! `average_precision_score`, `auc`, checked against scikit-learn 1.9.1).
//!
//! The curve has one point per *distinct* score, ordered by ascending threshold, followed by the
//! extra point (precision 1, recall 0) that has no threshold. Average precision is the
//! non-interpolated step integral −Σ diff(recall)·precision\[:−1\]; [`auc`] is the trapezoid rule,
//! which interpolates linearly and is therefore a different (usually slightly lower) number.
//! Sums follow numpy's pairwise summation so results agree with scikit-learn to the last bits.

use crate::error::{Error, Result};

/// A precision–recall curve as `sklearn.metrics.precision_recall_curve` returns it.
///
/// `precision` and `recall` have one entry more than `thresholds`: the final (1, 0) point.
/// `thresholds` ascend, so `recall` descends.
#[derive(Debug, Clone, PartialEq)]
pub struct PrCurve {
    /// Precision at each threshold, then 1.
    pub precision: Vec<f64>,
    /// Recall at each threshold, then 0.
    pub recall: Vec<f64>,
    /// The distinct scores, ascending; a sample is predicted positive when its score ≥ threshold.
    pub thresholds: Vec<f64>,
    /// True when `y_true` has no positive sample: recall is then set to 1 everywhere, as
    /// scikit-learn does (with a warning the caller should print).
    pub no_positives: bool,
}

fn check_inputs(y_true: &[bool], scores: &[f64]) -> Result<()> {
    if y_true.len() != scores.len() {
        return Err(Error::InvalidInput(format!(
            "{} labels but {} scores",
            y_true.len(),
            scores.len()
        )));
    }
    if scores.is_empty() {
        return Err(Error::InvalidInput(
            "a precision-recall curve needs at least one sample".into(),
        ));
    }
    if let Some(i) = scores.iter().position(|s| !s.is_finite()) {
        return Err(Error::InvalidInput(format!(
            "score {i} is not finite ({})",
            scores[i]
        )));
    }
    Ok(())
}

/// The precision–recall curve of binary labels (`true` = positive) and scores, exactly as
/// `sklearn.metrics.precision_recall_curve(y_true, scores)` (drop_intermediate = False).
///
/// Scores are sorted descending (stable); a threshold sits at the last sample of each run of equal
/// scores; tps = cumulative positives there, fps = (index + 1) − tps; precision = tps/(tps+fps),
/// recall = tps/tps_total. Errors on mismatched lengths, no samples or non-finite scores.
pub fn precision_recall_curve(y_true: &[bool], scores: &[f64]) -> Result<PrCurve> {
    check_inputs(y_true, scores)?;
    let n = scores.len();
    let mut order: Vec<usize> = (0..n).collect();
    // Finite scores: partial_cmp is total here and treats −0 = +0 as numpy does.
    order.sort_by(|&a, &b| {
        scores[b]
            .partial_cmp(&scores[a])
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let mut tps: Vec<f64> = Vec::new();
    let mut fps: Vec<f64> = Vec::new();
    let mut thresholds: Vec<f64> = Vec::new();
    let mut cum = 0.0f64;
    for (pos, &i) in order.iter().enumerate() {
        if y_true[i] {
            cum += 1.0;
        }
        let last_of_run = match order.get(pos + 1) {
            Some(&next) => scores[next] != scores[i],
            None => true,
        };
        if last_of_run {
            tps.push(cum);
            fps.push(1.0 + pos as f64 - cum);
            thresholds.push(scores[i]);
        }
    }
    let total = cum;
    let no_positives = total == 0.0;
    let m = tps.len();
    let mut precision = Vec::with_capacity(m + 1);
    let mut recall = Vec::with_capacity(m + 1);
    for j in (0..m).rev() {
        let ps = tps[j] + fps[j];
        precision.push(if ps != 0.0 { tps[j] / ps } else { 0.0 });
        recall.push(if no_positives { 1.0 } else { tps[j] / total });
    }
    precision.push(1.0);
    recall.push(0.0);
    thresholds.reverse();
    Ok(PrCurve {
        precision,
        recall,
        thresholds,
        no_positives,
    })
}

/// Average precision of a curve: max(0, −Σ (R\[i+1\] − R\[i\])·P\[i\]), scikit-learn's step integral.
pub fn average_precision_from_curve(curve: &PrCurve) -> f64 {
    let terms: Vec<f64> = curve
        .recall
        .windows(2)
        .zip(&curve.precision)
        .map(|(r, &p)| (r[1] - r[0]) * p)
        .collect();
    let s = -pairwise_sum(&terms);
    if s > 0.0 { s } else { 0.0 }
}

/// `sklearn.metrics.average_precision_score(y_true, scores)` for binary labels.
/// With no positive sample it is 0 (scikit-learn warns).
pub fn average_precision(y_true: &[bool], scores: &[f64]) -> Result<f64> {
    Ok(average_precision_from_curve(&precision_recall_curve(
        y_true, scores,
    )?))
}

/// Macro-averaged average precision of a multi-class problem, as
/// `average_precision_score(y_true, scores)` with `y_true` in `0..n_classes` and `scores` an
/// (n_samples × n_classes) row-major matrix: each class against the rest, then the plain mean.
///
/// scikit-learn binarises over the classes present in `y_true` and demands one score column per
/// present class, so a class with no sample is an error here too.
pub fn macro_average_precision(y_true: &[usize], scores: &[f64], n_classes: usize) -> Result<f64> {
    if n_classes < 2 {
        return Err(Error::InvalidParameter(format!(
            "macro average precision needs at least 2 classes, got {n_classes}"
        )));
    }
    if Some(scores.len()) != y_true.len().checked_mul(n_classes) {
        return Err(Error::InvalidInput(format!(
            "{} scores for {} samples × {n_classes} classes",
            scores.len(),
            y_true.len()
        )));
    }
    if let Some(i) = y_true.iter().position(|&t| t >= n_classes) {
        return Err(Error::InvalidInput(format!(
            "label {} of sample {i} is outside 0..{n_classes}",
            y_true[i]
        )));
    }
    let mut aps = Vec::with_capacity(n_classes);
    for c in 0..n_classes {
        if !y_true.contains(&c) {
            return Err(Error::InvalidInput(format!(
                "class {c} has no sample, so its average precision is undefined"
            )));
        }
        let yc: Vec<bool> = y_true.iter().map(|&t| t == c).collect();
        let sc: Vec<f64> = scores.iter().skip(c).step_by(n_classes).copied().collect();
        aps.push(average_precision(&yc, &sc)?);
    }
    Ok(pairwise_sum(&aps) / n_classes as f64)
}

/// Area under a curve by the trapezoid rule, as `sklearn.metrics.auc(x, y)`.
///
/// `x` must be monotonic (non-decreasing or non-increasing; a decreasing x, such as recall,
/// gives a positive area) and hold at least 2 points. For a P-R curve call
/// `auc(&curve.recall, &curve.precision)`.
pub fn auc(x: &[f64], y: &[f64]) -> Result<f64> {
    if x.len() != y.len() {
        return Err(Error::InvalidInput(format!(
            "auc: {} x values but {} y values",
            x.len(),
            y.len()
        )));
    }
    if x.len() < 2 {
        return Err(Error::InvalidInput(format!(
            "auc needs at least 2 points, got {}",
            x.len()
        )));
    }
    if let Some(i) = x.iter().chain(y).position(|v| !v.is_finite()) {
        return Err(Error::InvalidInput(format!(
            "auc: value {i} of x then y is not finite"
        )));
    }
    let dx: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
    let direction = if dx.iter().any(|&d| d < 0.0) {
        if dx.iter().all(|&d| d <= 0.0) {
            -1.0
        } else {
            return Err(Error::InvalidInput(
                "auc: x is neither increasing nor decreasing".into(),
            ));
        }
    } else {
        1.0
    };
    let terms: Vec<f64> = dx
        .iter()
        .zip(y.windows(2))
        .map(|(&d, w)| d * (w[1] + w[0]) / 2.0)
        .collect();
    Ok(direction * pairwise_sum(&terms))
}

/// numpy's pairwise summation of a contiguous f64 array (`np.sum`, `np.add.reduce`): blocks of
/// at most 128 summed with 8 accumulators, larger arrays split in two at a multiple of 8.
fn pairwise_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        let mut res = 0.0;
        for &v in a {
            res += v;
        }
        res
    } else if n <= 128 {
        let mut r = [0.0f64; 8];
        r.copy_from_slice(&a[..8]);
        let mut i = 8;
        while i < n - n % 8 {
            for (j, rj) in r.iter_mut().enumerate() {
                *rj += a[i + j];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &v in &a[i..] {
            res += v;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise_sum(&a[..n2]) + pairwise_sum(&a[n2..])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairwise_sum_matches_naive_on_small_integers() {
        let a: Vec<f64> = (0..1000).map(|i| i as f64).collect();
        assert_eq!(pairwise_sum(&a), 499_500.0);
        assert_eq!(pairwise_sum(&[]), 0.0);
    }

    #[test]
    fn auc_rejects_non_monotonic_x() {
        assert!(auc(&[0.0, 1.0, 0.5], &[1.0, 1.0, 1.0]).is_err());
        assert!(auc(&[0.0], &[1.0]).is_err());
        assert_eq!(auc(&[1.0, 0.0], &[1.0, 1.0]).unwrap(), 1.0);
    }

    #[test]
    fn no_positives_gives_unit_recall_and_zero_ap() {
        let c = precision_recall_curve(&[false, false], &[0.2, 0.4]).unwrap();
        assert!(c.no_positives);
        assert_eq!(c.recall, vec![1.0, 1.0, 0.0]);
        assert_eq!(average_precision_from_curve(&c), 0.0);
    }
}
