//! Confusion matrix and per-class one-vs-rest metrics with the semantics of Tao & Zhou's Table 4
//! (ALGORITHMS.md §9.1).
//!
//! `C[t][p]` counts samples of true class `t` predicted as `p` (rows = true class). For a class `c`:
//! TP = C\[c\]\[c\], FN = row sum − TP, FP = column sum − TP, TN = n − TP − FN − FP; recall =
//! TP/(TP+FN), precision = TP/(TP+FP), F1 = 2TP/(2TP+FP+FN) and the paper's **one-vs-rest accuracy
//! (TP+TN)/n**, which is not the overall accuracy. Every quantity is kept as an exact fraction
//! ([`Ratio`]); 0/0 evaluates to 0 and is flagged (scikit-learn's `zero_division="warn"`).

use std::fmt;

use crate::class::Class;
use crate::error::{Error, Result};

/// An exact, unreduced fraction `num/den` of counts, such as recall 53/59.
///
/// Kept unreduced so that a report can print the counts it came from (33/44, not 3/4). A zero
/// denominator means "undefined": [`Ratio::value`] is then 0, as scikit-learn's
/// `zero_division="warn"` gives, and [`Ratio::is_defined`] is false so the caller can warn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Ratio {
    /// Numerator.
    pub num: u64,
    /// Denominator (0 = undefined).
    pub den: u64,
}

/// How a percentage is cut to a fixed number of decimals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Rounding {
    /// Round half to even (the project's reports).
    #[default]
    HalfEven,
    /// Truncate toward zero (what the paper's Table 4 prints: 108/117 → "92.30").
    Truncate,
}

impl Ratio {
    /// The fraction `num/den`.
    pub fn new(num: u64, den: u64) -> Self {
        Ratio { num, den }
    }

    /// False when the denominator is 0 (the metric is undefined and reported as 0).
    pub fn is_defined(&self) -> bool {
        self.den != 0
    }

    /// The value as f64, correctly rounded (`num as f64 / den as f64`); 0 when undefined.
    pub fn value(&self) -> f64 {
        if self.den == 0 {
            0.0
        } else {
            self.num as f64 / self.den as f64
        }
    }

    /// The same fraction in lowest terms (0/0 stays 0/0).
    pub fn reduced(&self) -> Ratio {
        let g = gcd(self.num as u128, self.den as u128);
        if g <= 1 {
            *self
        } else {
            Ratio::new((self.num as u128 / g) as u64, (self.den as u128 / g) as u64)
        }
    }

    /// The exact mean of several fractions, reduced, or `None` when the list is empty or the
    /// exact result does not fit in u64 (then use the f64 mean of the values).
    pub fn mean(ratios: &[Ratio]) -> Option<Ratio> {
        if ratios.is_empty() {
            return None;
        }
        let (mut n, mut d): (u128, u128) = (0, 1);
        for r in ratios {
            let r = if r.den == 0 {
                Ratio::new(0, 1)
            } else {
                r.reduced()
            };
            let (rn, rd) = (r.num as u128, r.den as u128);
            let g = gcd(d, rd);
            let l = (d / g).checked_mul(rd)?;
            n = n.checked_mul(l / d)?.checked_add(rn.checked_mul(l / rd)?)?;
            d = l;
            let g2 = gcd(n, d).max(1);
            n /= g2;
            d /= g2;
        }
        d = d.checked_mul(ratios.len() as u128)?;
        let g = gcd(n, d).max(1);
        let (n, d) = (n / g, d / g);
        Some(Ratio::new(u64::try_from(n).ok()?, u64::try_from(d).ok()?))
    }

    /// Percentage scaled to `decimals` places as an integer count of 10^−decimals percent,
    /// computed exactly in integers; `None` when undefined or on overflow.
    fn scaled_percent(&self, decimals: u32, rounding: Rounding) -> Option<u128> {
        if self.den == 0 {
            return None;
        }
        let scale = 10u128.checked_pow(decimals)?;
        let top = (self.num as u128).checked_mul(100)?.checked_mul(scale)?;
        let den = self.den as u128;
        let (q, r) = (top / den, top % den);
        Some(match rounding {
            Rounding::Truncate => q,
            Rounding::HalfEven => {
                let twice = 2 * r;
                if twice > den || (twice == den && q % 2 == 1) {
                    q + 1
                } else {
                    q
                }
            }
        })
    }

    /// The percentage cut to `decimals` places exactly (no floating-point rounding before the
    /// cut), as the nearest f64: 108/117 with 2 decimals truncated gives 92.3. 0 when undefined.
    pub fn percent(&self, decimals: u32, rounding: Rounding) -> f64 {
        match self.scaled_percent(decimals, rounding) {
            Some(q) => q as f64 / 10f64.powi(decimals as i32),
            None if self.den == 0 => 0.0,
            None => 100.0 * self.value(),
        }
    }

    /// The percentage as text with exactly `decimals` places, e.g. "92.30" for 108/117 truncated.
    /// An undefined ratio prints as 0 with the same number of places.
    pub fn format_percent(&self, decimals: u32, rounding: Rounding) -> String {
        let q = match self.scaled_percent(decimals, rounding) {
            Some(q) => q,
            None if self.den == 0 => 0,
            None => return format!("{:.*}", decimals as usize, 100.0 * self.value()),
        };
        if decimals == 0 {
            return q.to_string();
        }
        let scale = 10u128.pow(decimals);
        format!(
            "{}.{:0width$}",
            q / scale,
            q % scale,
            width = decimals as usize
        )
    }
}

impl fmt::Display for Ratio {
    /// Prints `num/den`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.num, self.den)
    }
}

fn gcd(mut a: u128, mut b: u128) -> u128 {
    while b != 0 {
        let t = a % b;
        a = b;
        b = t;
    }
    a
}

/// The four one-vs-rest counts of one class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClassCounts {
    /// C\[c\]\[c\].
    pub true_positives: u64,
    /// Row sum − TP: samples of class c predicted as something else.
    pub false_negatives: u64,
    /// Column sum − TP: samples of other classes predicted as c.
    pub false_positives: u64,
    /// n − TP − FN − FP.
    pub true_negatives: u64,
}

/// The metrics of one class against the rest, as exact fractions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClassMetrics {
    /// Class index (row / column of the matrix).
    pub class: usize,
    /// TP, FN, FP, TN.
    pub counts: ClassCounts,
    /// Samples of this class (TP + FN).
    pub support: u64,
    /// TP/(TP+FN).
    pub recall: Ratio,
    /// TP/(TP+FP).
    pub precision: Ratio,
    /// 2TP/(2TP+FP+FN), the harmonic mean of precision and recall.
    pub f1: Ratio,
    /// (TP+TN)/n, the paper's Eq. (4): one-vs-rest accuracy, inflated for rare classes.
    pub accuracy: Ratio,
}

/// Every number of a classification report: per-class metrics, overall accuracy, macro means.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricsReport {
    /// Total number of samples n.
    pub n: u64,
    /// One entry per class, in class order.
    pub per_class: Vec<ClassMetrics>,
    /// trace(C)/n.
    pub overall_accuracy: Ratio,
    /// Mean recall over the classes that occur (in truth or prediction), as scikit-learn's
    /// `average="macro"` with its default labels; undefined recalls count as 0.
    pub macro_recall: f64,
    /// Mean precision over the same classes.
    pub macro_precision: f64,
    /// Mean F1 over the same classes.
    pub macro_f1: f64,
    /// True when some class that occurs has an undefined (0/0) recall, precision or F1, counted
    /// as 0 (scikit-learn would warn).
    pub zero_division: bool,
}

/// A square matrix of counts: `get(t, p)` = samples of true class `t` predicted as `p`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfusionMatrix {
    n_classes: usize,
    /// Row-major, rows = true class.
    counts: Vec<u64>,
}

impl ConfusionMatrix {
    /// An all-zero matrix for `n_classes` classes (at least 1).
    pub fn new(n_classes: usize) -> Result<Self> {
        if n_classes == 0 {
            return Err(Error::InvalidParameter(
                "a confusion matrix needs at least one class".into(),
            ));
        }
        let len = n_classes
            .checked_mul(n_classes)
            .ok_or_else(|| Error::InvalidParameter(format!("{n_classes} classes is too many")))?;
        Ok(ConfusionMatrix {
            n_classes,
            counts: vec![0; len],
        })
    }

    /// A matrix from its rows (row = true class, column = predicted class); the rows must form a
    /// non-empty square.
    pub fn from_rows<R: AsRef<[u64]>>(rows: &[R]) -> Result<Self> {
        let mut m = ConfusionMatrix::new(rows.len())?;
        for (t, row) in rows.iter().enumerate() {
            let row = row.as_ref();
            if row.len() != rows.len() {
                return Err(Error::InvalidInput(format!(
                    "confusion matrix row {t} has {} entries, expected {} (the matrix must be square)",
                    row.len(),
                    rows.len()
                )));
            }
            m.counts[t * m.n_classes..(t + 1) * m.n_classes].copy_from_slice(row);
        }
        Ok(m)
    }

    /// Counts pairs of (true, predicted) class indices, each in `0..n_classes`.
    pub fn from_labels(y_true: &[usize], y_pred: &[usize], n_classes: usize) -> Result<Self> {
        if y_true.len() != y_pred.len() {
            return Err(Error::InvalidInput(format!(
                "{} true labels but {} predictions",
                y_true.len(),
                y_pred.len()
            )));
        }
        let mut m = ConfusionMatrix::new(n_classes)?;
        for (&t, &p) in y_true.iter().zip(y_pred) {
            m.record(t, p)?;
        }
        Ok(m)
    }

    /// Counts pairs of tree classes (apple, branch, leaf, in that order, §9.1). `Class::Other`
    /// is not a tree class and is rejected.
    pub fn from_classes(y_true: &[Class], y_pred: &[Class]) -> Result<Self> {
        let to_index = |c: Class| -> Result<usize> {
            Class::TREE.iter().position(|&k| k == c).ok_or_else(|| {
                Error::InvalidInput(format!(
                    "class '{}' is not one of apple, branch, leaf",
                    c.name()
                ))
            })
        };
        let t: Vec<usize> = y_true.iter().map(|&c| to_index(c)).collect::<Result<_>>()?;
        let p: Vec<usize> = y_pred.iter().map(|&c| to_index(c)).collect::<Result<_>>()?;
        ConfusionMatrix::from_labels(&t, &p, Class::TREE.len())
    }

    /// Adds one sample of true class `t` predicted as `p`.
    pub fn record(&mut self, t: usize, p: usize) -> Result<()> {
        let k = self.n_classes;
        if t >= k || p >= k {
            return Err(Error::InvalidInput(format!(
                "label pair (true {t}, predicted {p}) is outside 0..{k}"
            )));
        }
        self.counts[t * k + p] += 1;
        Ok(())
    }

    /// Number of classes (rows = columns).
    pub fn n_classes(&self) -> usize {
        self.n_classes
    }

    /// C\[t\]\[p\], or `None` outside the matrix.
    pub fn get(&self, t: usize, p: usize) -> Option<u64> {
        if t < self.n_classes && p < self.n_classes {
            Some(self.counts[t * self.n_classes + p])
        } else {
            None
        }
    }

    /// The rows (row = true class).
    pub fn rows(&self) -> Vec<Vec<u64>> {
        self.counts
            .chunks_exact(self.n_classes)
            .map(<[u64]>::to_vec)
            .collect()
    }

    /// n = ΣC.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// Samples whose true class is `t` (0 outside the matrix).
    pub fn row_sum(&self, t: usize) -> u64 {
        if t >= self.n_classes {
            return 0;
        }
        self.counts[t * self.n_classes..(t + 1) * self.n_classes]
            .iter()
            .sum()
    }

    /// Samples predicted as `p` (0 outside the matrix).
    pub fn col_sum(&self, p: usize) -> u64 {
        if p >= self.n_classes {
            return 0;
        }
        (0..self.n_classes)
            .map(|t| self.counts[t * self.n_classes + p])
            .sum()
    }

    fn check_class(&self, c: usize) -> Result<()> {
        if c >= self.n_classes {
            return Err(Error::InvalidParameter(format!(
                "class {c} is outside 0..{}",
                self.n_classes
            )));
        }
        Ok(())
    }

    /// TP, FN, FP, TN of class `c` against the rest.
    pub fn counts(&self, c: usize) -> Result<ClassCounts> {
        self.check_class(c)?;
        let tp = self.counts[c * self.n_classes + c];
        let fn_ = self.row_sum(c) - tp;
        let fp = self.col_sum(c) - tp;
        let tn = self.total() - tp - fn_ - fp;
        Ok(ClassCounts {
            true_positives: tp,
            false_negatives: fn_,
            false_positives: fp,
            true_negatives: tn,
        })
    }

    /// Recall, precision, F1 and one-vs-rest accuracy of class `c`.
    pub fn class_metrics(&self, c: usize) -> Result<ClassMetrics> {
        let k = self.counts(c)?;
        let (tp, fn_, fp, tn) = (
            k.true_positives,
            k.false_negatives,
            k.false_positives,
            k.true_negatives,
        );
        Ok(ClassMetrics {
            class: c,
            counts: k,
            support: tp + fn_,
            recall: Ratio::new(tp, tp + fn_),
            precision: Ratio::new(tp, tp + fp),
            f1: Ratio::new(2 * tp, 2 * tp + fp + fn_),
            accuracy: Ratio::new(tp + tn, tp + tn + fp + fn_),
        })
    }

    /// trace(C)/n.
    pub fn overall_accuracy(&self) -> Ratio {
        let trace: u64 = (0..self.n_classes)
            .map(|c| self.counts[c * self.n_classes + c])
            .sum();
        Ratio::new(trace, self.total())
    }

    /// Classes that occur in truth or prediction: scikit-learn's default label set for macro means.
    fn present_classes(&self) -> Vec<usize> {
        (0..self.n_classes)
            .filter(|&c| self.row_sum(c) + self.col_sum(c) > 0)
            .collect()
    }

    /// Every per-class metric, the overall accuracy and the macro means.
    pub fn report(&self) -> MetricsReport {
        let per_class: Vec<ClassMetrics> = (0..self.n_classes)
            .filter_map(|c| self.class_metrics(c).ok())
            .collect();
        let present = self.present_classes();
        let mean = |f: &dyn Fn(&ClassMetrics) -> f64| -> f64 {
            if present.is_empty() {
                return 0.0;
            }
            let s: f64 = present.iter().map(|&c| f(&per_class[c])).sum();
            s / present.len() as f64
        };
        let zero_division = present.iter().any(|&c| {
            let m = &per_class[c];
            !m.recall.is_defined() || !m.precision.is_defined() || !m.f1.is_defined()
        });
        MetricsReport {
            n: self.total(),
            overall_accuracy: self.overall_accuracy(),
            macro_recall: mean(&|m| m.recall.value()),
            macro_precision: mean(&|m| m.precision.value()),
            macro_f1: mean(&|m| m.f1.value()),
            zero_division,
            per_class,
        }
    }

    /// Exact macro recall over the classes that occur, when it fits in u64 (e.g. 25852/34515 for
    /// Table 4).
    pub fn macro_recall_exact(&self) -> Option<Ratio> {
        let r: Vec<Ratio> = self
            .present_classes()
            .into_iter()
            .filter_map(|c| self.class_metrics(c).ok().map(|m| m.recall))
            .collect();
        Ratio::mean(&r)
    }

    /// Exact macro precision over the classes that occur, when it fits in u64.
    pub fn macro_precision_exact(&self) -> Option<Ratio> {
        let r: Vec<Ratio> = self
            .present_classes()
            .into_iter()
            .filter_map(|c| self.class_metrics(c).ok().map(|m| m.precision))
            .collect();
        Ratio::mean(&r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percent_rounding_is_exact() {
        let r = Ratio::new(108, 117);
        assert_eq!(r.format_percent(2, Rounding::Truncate), "92.30");
        assert_eq!(r.format_percent(2, Rounding::HalfEven), "92.31");
        // 1/8 = 12.5 %: half-even to 0 places gives 12, 3/8 = 37.5 % gives 38.
        assert_eq!(Ratio::new(1, 8).format_percent(0, Rounding::HalfEven), "12");
        assert_eq!(Ratio::new(3, 8).format_percent(0, Rounding::HalfEven), "38");
        assert_eq!(
            Ratio::new(0, 0).format_percent(2, Rounding::Truncate),
            "0.00"
        );
        assert_eq!(r.percent(2, Rounding::Truncate), 92.3);
    }

    #[test]
    fn zero_division_is_zero_and_flagged() {
        // Class 1 is never predicted: precision 0/0.
        let m = ConfusionMatrix::from_rows(&[[2u64, 0], [1, 0]]).unwrap();
        let c = m.class_metrics(1).unwrap();
        assert!(!c.precision.is_defined());
        assert_eq!(c.precision.value(), 0.0);
        assert!(m.report().zero_division);
    }

    #[test]
    fn non_square_rows_are_rejected() {
        assert!(ConfusionMatrix::from_rows(&[vec![1u64, 2], vec![3]]).is_err());
        assert!(ConfusionMatrix::from_labels(&[0, 3], &[0, 1], 3).is_err());
    }
}
