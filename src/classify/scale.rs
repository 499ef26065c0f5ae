//! Per-feature scaling learned on training data only (ALGORITHMS.md §8.2).
//!
//! The default reproduces `svm-scale -l -1 -u 1`: min and max per feature from the training rows,
//! exact minima map to `lower` and exact maxima to `upper`, a constant feature outputs 0 (svm-scale
//! drops it from its sparse output, which reads back as 0), and test values outside the training
//! range extrapolate without clipping. z-score (σ with ddof = 0; σ = 0 becomes 1) is the option.

use serde::{Deserialize, Serialize};

use super::check_rows;
use crate::{Error, Result};

/// Which scaling to learn.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum ScaleMethod {
    /// svm-scale's linear map of [min, max] onto [lower, upper].
    MinMax {
        /// Image of each feature's training minimum (svm-scale `-l`, default −1).
        lower: f64,
        /// Image of each feature's training maximum (svm-scale `-u`, default 1).
        upper: f64,
    },
    /// (x − μ)/σ as sklearn's StandardScaler.
    ZScore,
}

impl Default for ScaleMethod {
    fn default() -> Self {
        ScaleMethod::MinMax {
            lower: -1.0,
            upper: 1.0,
        }
    }
}

/// A fitted scaler; serialisable so a model file can carry it next to the classifier.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scaler {
    /// The method it was fitted with.
    pub method: ScaleMethod,
    /// Per feature: the training minimum (MinMax) or mean (ZScore).
    pub offset: Vec<f64>,
    /// Per feature: the training maximum (MinMax) or standard deviation (ZScore; 0 became 1).
    pub spread: Vec<f64>,
}

impl Scaler {
    /// Learns the per-feature parameters from the training rows.
    pub fn fit(rows: &[Vec<f64>], method: ScaleMethod) -> Result<Self> {
        let d = check_rows("scaler fit", rows, None)?;
        if let ScaleMethod::MinMax { lower, upper } = method
            && !(lower.is_finite() && upper.is_finite() && lower < upper)
        {
            return Err(Error::InvalidParameter(format!(
                "scaling range [{lower}, {upper}] must be finite with lower < upper"
            )));
        }
        let (offset, spread) = match method {
            ScaleMethod::MinMax { .. } => {
                let mut lo = vec![f64::INFINITY; d];
                let mut hi = vec![f64::NEG_INFINITY; d];
                for r in rows {
                    for ((l, h), &v) in lo.iter_mut().zip(hi.iter_mut()).zip(r) {
                        *l = l.min(v);
                        *h = h.max(v);
                    }
                }
                (lo, hi)
            }
            ScaleMethod::ZScore => {
                let n = rows.len() as f64;
                let mut mean = vec![0.0; d];
                for r in rows {
                    for (m, &v) in mean.iter_mut().zip(r) {
                        *m += v;
                    }
                }
                mean.iter_mut().for_each(|m| *m /= n);
                let mut var = vec![0.0; d];
                for r in rows {
                    for ((s, &m), &v) in var.iter_mut().zip(&mean).zip(r) {
                        *s += (v - m) * (v - m);
                    }
                }
                let sd = var
                    .into_iter()
                    .map(|s| {
                        let sd = (s / n).sqrt();
                        if sd > 0.0 { sd } else { 1.0 }
                    })
                    .collect();
                (mean, sd)
            }
        };
        Ok(Scaler {
            method,
            offset,
            spread,
        })
    }

    /// Builds a MinMax scaler from known minima and maxima (for example svm-scale's range file).
    pub fn from_min_max(lower: f64, upper: f64, min: Vec<f64>, max: Vec<f64>) -> Result<Self> {
        if min.len() != max.len() || min.is_empty() {
            return Err(Error::InvalidInput(format!(
                "scaler: {} minima and {} maxima",
                min.len(),
                max.len()
            )));
        }
        Ok(Scaler {
            method: ScaleMethod::MinMax { lower, upper },
            offset: min,
            spread: max,
        })
    }

    /// Number of features the scaler expects.
    pub fn n_features(&self) -> usize {
        self.offset.len()
    }

    /// Scales one sample.
    pub fn transform_row(&self, row: &[f64]) -> Result<Vec<f64>> {
        if row.len() != self.offset.len() {
            return Err(Error::InvalidInput(format!(
                "scaler: sample has {} features, the scaler was fitted on {}",
                row.len(),
                self.offset.len()
            )));
        }
        let out = row
            .iter()
            .zip(self.offset.iter().zip(&self.spread))
            .map(|(&v, (&a, &b))| match self.method {
                ScaleMethod::MinMax { lower, upper } => {
                    if a == b {
                        0.0
                    } else if v == a {
                        lower
                    } else if v == b {
                        upper
                    } else {
                        lower + (upper - lower) * (v - a) / (b - a)
                    }
                }
                ScaleMethod::ZScore => (v - a) / b,
            })
            .collect();
        Ok(out)
    }

    /// Scales every sample.
    pub fn transform(&self, rows: &[Vec<f64>]) -> Result<Vec<Vec<f64>>> {
        rows.iter().map(|r| self.transform_row(r)).collect()
    }
}
