//! Multi-class RBF C-SVC with LIBSVM's conventions (ALGORITHMS.md §8.1). Two binary solvers
//! are selectable with [`SvmParams::backend`]:
//! - [`SvmBackend::Native`] (default): our port of LIBSVM's SMO ([`super::smo`]) with working
//!   shrinking and an LRU kernel cache;
//! - [`SvmBackend::Linfa`]: linfa-svm 0.8.1, the crate the project brief names.
//!
//! Why the native solver is the default: linfa-svm's shrinking is broken, and without it linfa is
//! about 10× slower than our solver on the corn oracle (see the classify report and
//! `benches/svm.rs`), too slow for the GA's thousands of trainings. Both agree with LIBSVM on the
//! oracle (`tests/svm_oracle.rs`). linfa-svm's conventions map onto LIBSVM's as follows:
//! - `gaussian_kernel(eps)` is exp(−‖x−y‖²/eps), so eps = 1/γ;
//! - `pos_neg_weights(c_pos, c_neg)` is the box bound of the `true` and `false` samples, so LIBSVM's
//!   `-c C -wi w` becomes c_pos = C·w_i;
//! - the fitted `alpha` is y_i·α_i per training sample in input order and `rho` is LIBSVM's ρ, so
//!   the decision value is Σ_i y_i α_i K(x_i, x) − ρ, > 0 meaning the `true` class;
//! - its defaults differ from LIBSVM (tolerance 1e-7, linear kernel), so every parameter is set
//!   explicitly here; Platt scaling is not used (linfa fits it on the training set, so P-R curves
//!   use decision values instead).
//! - shrinking stays **off**: in linfa-svm 0.8.1 `do_shrinking` iterates over a range fixed
//!   before the active set shrinks (on the oracle at `-e 1e-7` the active-set size underflows and
//!   the solver panics), `reconstruct_gradient` tests the wrong variable for being free, and the
//!   solution is un-permuted with the inverse permutation. Without shrinking the active set is
//!   never permuted, and the solution is LIBSVM's (shrinking only changes LIBSVM's speed).
//!
//! Multi-class problems are composed one-vs-one exactly as LIBSVM does: classes in order of first
//! appearance, a binary problem for every pair i < j with class i as the positive side and the
//! samples of i followed by those of j, f_ij > 0 voting for i, the prediction the first class with
//! the most votes. The binary problems are independent and train in parallel. The trained model
//! keeps LIBSVM's layout (shared support vectors, one coefficient list and ρ per pair) and is
//! serde-serialisable so a model file can embed it.

use linfa::prelude::*;
use linfa_svm::Svm;
use ndarray::{Array1, Array2};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::smo::{self, BinaryProblem, KernelSource, RowKernel};
use super::{check_rows, label_order};
use crate::{Error, Result};

/// One solved pair: source indices of its support vectors, their y·α, and ρ.
pub(crate) type PairSolution = (Vec<usize>, Vec<f64>, f64);

/// The one-vs-one pairs (i, j), i < j, of `k` classes in LIBSVM order.
pub(crate) fn ovo_pairs(k: usize) -> Vec<(usize, usize)> {
    (0..k)
        .flat_map(|i| ((i + 1)..k).map(move |j| (i, j)))
        .collect()
}

/// Solves every one-vs-one pair with the native SMO, in parallel. `members[c]` lists the source
/// indices of class c in training order and `cbox[c]` is its box bound C·w_c; the samples of a
/// pair are those of i followed by those of j, as LIBSVM orders them.
pub(crate) fn solve_pairs(
    kernel: &dyn KernelSource,
    members: &[Vec<usize>],
    cbox: &[f64],
    params: &SvmParams,
) -> Vec<PairSolution> {
    ovo_pairs(members.len())
        .par_iter()
        .map(|&(i, j)| {
            let idx: Vec<usize> = members[i].iter().chain(&members[j]).copied().collect();
            let positive: Vec<bool> = (0..idx.len()).map(|t| t < members[i].len()).collect();
            let sol = smo::solve(&BinaryProblem {
                kernel,
                idx: &idx,
                positive: &positive,
                c_pos: cbox[i],
                c_neg: cbox[j],
                eps: params.eps,
                shrinking: params.shrinking,
                cache_bytes: params.cache_mb.saturating_mul(1 << 20),
            });
            let mut sv = Vec::new();
            let mut coef = Vec::new();
            for (t, &a) in sol.coef.iter().enumerate() {
                if a != 0.0 {
                    sv.push(idx[t]);
                    coef.push(a);
                }
            }
            (sv, coef, sol.rho)
        })
        .collect()
}

/// Which binary solver trains the one-vs-one problems.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum SvmBackend {
    /// Our port of LIBSVM's SMO ([`super::smo`]): shrinking, LRU kernel cache. The default.
    #[default]
    Native,
    /// linfa-svm 0.8.1, always with shrinking off (its shrinking is broken, see the module doc).
    Linfa,
}

fn default_true() -> bool {
    true
}

fn default_cache_mb() -> usize {
    100
}

/// Training parameters of the C-SVC. The defaults are LIBSVM's `svm-train -s 0 -t 2`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SvmParams {
    /// Box constraint C (LIBSVM `-c`, default 1).
    pub c: f64,
    /// RBF width γ in K(x, y) = exp(−γ‖x−y‖²); `None` means LIBSVM's default 1/n_features.
    pub gamma: Option<f64>,
    /// SMO stopping tolerance on the maximal KKT violation (LIBSVM `-e`, default 1e-3).
    pub eps: f64,
    /// Per-class multipliers of C (LIBSVM `-wi`), as (label, weight); unlisted classes have 1.
    pub class_weights: Vec<(i32, f64)>,
    /// Binary solver (default [`SvmBackend::Native`]).
    #[serde(default)]
    pub backend: SvmBackend,
    /// LIBSVM's shrinking heuristic (`-h`, default on); the linfa backend ignores it (always off).
    #[serde(default = "default_true")]
    pub shrinking: bool,
    /// Kernel cache per binary problem in MB (LIBSVM `-m`, default 100); native backend only.
    #[serde(default = "default_cache_mb")]
    pub cache_mb: usize,
}

impl Default for SvmParams {
    fn default() -> Self {
        SvmParams {
            c: 1.0,
            gamma: None,
            eps: 1e-3,
            class_weights: Vec::new(),
            backend: SvmBackend::Native,
            shrinking: true,
            cache_mb: 100,
        }
    }
}

/// One binary problem of the one-vs-one composition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BinarySvm {
    /// Index (into [`SvmModel::classes`]) of the positive class i.
    pub positive: usize,
    /// Index of the negative class j (> i).
    pub negative: usize,
    /// Support vectors of this problem, as indices into [`SvmModel::support_vectors`].
    pub sv: Vec<usize>,
    /// y·α of each of those support vectors (LIBSVM's sv_coef).
    pub coef: Vec<f64>,
    /// The bias ρ: f(x) = Σ coef·K(sv, x) − ρ.
    pub rho: f64,
}

/// A trained multi-class RBF C-SVC.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SvmModel {
    /// Class labels in LIBSVM order (first appearance in the training labels).
    pub classes: Vec<i32>,
    /// The γ trained with.
    pub gamma: f64,
    /// The C trained with.
    pub c: f64,
    /// Number of features per sample.
    pub n_features: usize,
    /// Union of the support vectors of all pairs, grouped by class (in `classes` order), each
    /// group in training order.
    pub support_vectors: Vec<Vec<f64>>,
    /// Class index of each support vector.
    pub sv_class: Vec<usize>,
    /// The k(k−1)/2 binary problems in LIBSVM order (0,1), (0,2), …, (1,2), ….
    pub binary: Vec<BinarySvm>,
}

/// Everything the model says about one sample.
#[derive(Debug, Clone, PartialEq)]
pub struct SvmPrediction {
    /// The predicted label.
    pub label: i32,
    /// Pairwise decision values f_ij in [`SvmModel::binary`] order.
    pub decision: Vec<f64>,
    /// Votes per class (in `classes` order).
    pub votes: Vec<usize>,
    /// One score per class for P-R curves: for two classes (f, −f); otherwise sklearn's
    /// one-vs-rest aggregation votes_c + S_c/(3(|S_c|+1)), S_c the signed confidences for c.
    pub scores: Vec<f64>,
}

impl SvmModel {
    /// Trains on `rows` (already scaled, §8.2) with their `labels`.
    pub fn train(rows: &[Vec<f64>], labels: &[i32], params: &SvmParams) -> Result<SvmModel> {
        let d = check_rows("SVM training", rows, Some(labels.len()))?;
        let gamma = params.gamma.unwrap_or(1.0 / d as f64);
        if !(params.c.is_finite() && params.c > 0.0) {
            return Err(Error::InvalidParameter(format!(
                "SVM: C must be positive and finite, got {}",
                params.c
            )));
        }
        if !(gamma.is_finite() && gamma > 0.0) {
            return Err(Error::InvalidParameter(format!(
                "SVM: gamma must be positive and finite, got {gamma}"
            )));
        }
        if !(params.eps.is_finite() && params.eps > 0.0) {
            return Err(Error::InvalidParameter(format!(
                "SVM: tolerance must be positive, got {}",
                params.eps
            )));
        }
        if let Some(&(l, w)) = params
            .class_weights
            .iter()
            .find(|(_, w)| !(w.is_finite() && *w > 0.0))
        {
            return Err(Error::InvalidParameter(format!(
                "SVM: weight of class {l} must be positive, got {w}"
            )));
        }
        let classes = label_order(labels);
        let k = classes.len();
        let class_of: Vec<usize> = labels
            .iter()
            .map(|l| classes.iter().position(|c| c == l).unwrap_or(0))
            .collect();
        let members: Vec<Vec<usize>> = (0..k)
            .map(|c| (0..labels.len()).filter(|&i| class_of[i] == c).collect())
            .collect();
        let weight = |c: usize| {
            params
                .class_weights
                .iter()
                .find(|(l, _)| *l == classes[c])
                .map_or(1.0, |(_, w)| *w)
        };
        let pairs = ovo_pairs(k);

        // Each pair: (sample indices of its support vectors, their coefficients, rho).
        let solved: Vec<PairSolution> = match params.backend {
            SvmBackend::Native => {
                let flat = rows.concat();
                let kernel = RowKernel::new(&flat, d, gamma);
                let cbox: Vec<f64> = (0..k).map(|c| params.c * weight(c)).collect();
                solve_pairs(&kernel, &members, &cbox, params)
            }
            SvmBackend::Linfa => pairs
                .par_iter()
                .map(|&(i, j)| {
                    let idx: Vec<usize> = members[i].iter().chain(&members[j]).copied().collect();
                    let mut flat = Vec::with_capacity(idx.len() * d);
                    for &s in &idx {
                        flat.extend_from_slice(&rows[s]);
                    }
                    let records = Array2::from_shape_vec((idx.len(), d), flat)
                        .map_err(|e| Error::InvalidInput(format!("SVM training: {e}")))?;
                    let targets: Array1<bool> = idx.iter().map(|&s| class_of[s] == i).collect();
                    let data = Dataset::new(records, targets);
                    let fitted: Svm<f64, bool> = Svm::<f64, bool>::params()
                        .pos_neg_weights(params.c * weight(i), params.c * weight(j))
                        .gaussian_kernel(1.0 / gamma)
                        .eps(params.eps)
                        .shrinking(false)
                        .fit(&data)
                        .map_err(|e| {
                            Error::InvalidInput(format!(
                                "SVM training of classes {} vs {}: {e}",
                                classes[i], classes[j]
                            ))
                        })?;
                    let mut sv = Vec::new();
                    let mut coef = Vec::new();
                    for (p, &a) in fitted.alpha.iter().enumerate() {
                        if a != 0.0 {
                            sv.push(idx[p]);
                            coef.push(a);
                        }
                    }
                    Ok((sv, coef, fitted.rho))
                })
                .collect::<Result<_>>()?,
        };

        // Shared support-vector table in LIBSVM order: by class, then training order.
        let mut is_sv = vec![false; rows.len()];
        for (sv, _, _) in &solved {
            for &s in sv {
                is_sv[s] = true;
            }
        }
        let mut table_of = vec![usize::MAX; rows.len()];
        let mut support_vectors = Vec::new();
        let mut sv_class = Vec::new();
        for (c, m) in members.iter().enumerate() {
            for &s in m {
                if is_sv[s] {
                    table_of[s] = support_vectors.len();
                    support_vectors.push(rows[s].clone());
                    sv_class.push(c);
                }
            }
        }
        let binary = pairs
            .iter()
            .zip(solved)
            .map(|(&(i, j), (sv, coef, rho))| BinarySvm {
                positive: i,
                negative: j,
                sv: sv.iter().map(|&s| table_of[s]).collect(),
                coef,
                rho,
            })
            .collect();
        Ok(SvmModel {
            classes,
            gamma,
            c: params.c,
            n_features: d,
            support_vectors,
            sv_class,
            binary,
        })
    }

    /// Total number of support vectors (LIBSVM's `total_sv`).
    pub fn n_support(&self) -> usize {
        self.support_vectors.len()
    }

    /// Support vectors per class in `classes` order (LIBSVM's `nr_sv`).
    pub fn n_support_per_class(&self) -> Vec<usize> {
        let mut n = vec![0; self.classes.len()];
        for &c in &self.sv_class {
            if let Some(v) = n.get_mut(c) {
                *v += 1;
            }
        }
        n
    }

    /// Pairwise decision values f_ij(x) = Σ coef·exp(−γ‖sv − x‖²) − ρ in [`Self::binary`] order.
    pub fn decision_values(&self, x: &[f64]) -> Result<Vec<f64>> {
        if x.len() != self.n_features {
            return Err(Error::InvalidInput(format!(
                "SVM: sample has {} features, the model was trained on {}",
                x.len(),
                self.n_features
            )));
        }
        let kernel: Vec<f64> = self
            .support_vectors
            .iter()
            .map(|sv| {
                let d2: f64 = sv.iter().zip(x).map(|(a, b)| (a - b) * (a - b)).sum();
                (-self.gamma * d2).exp()
            })
            .collect();
        Ok(self
            .binary
            .iter()
            .map(|b| {
                b.sv.iter()
                    .zip(&b.coef)
                    .map(|(&s, &a)| a * kernel.get(s).copied().unwrap_or(0.0))
                    .sum::<f64>()
                    - b.rho
            })
            .collect())
    }

    /// Label, decision values, votes and per-class scores of one sample.
    pub fn predict_full(&self, x: &[f64]) -> Result<SvmPrediction> {
        let decision = self.decision_values(x)?;
        let k = self.classes.len();
        let mut votes = vec![0usize; k];
        let mut conf = vec![0.0; k];
        for (b, &f) in self.binary.iter().zip(&decision) {
            if f > 0.0 {
                votes[b.positive] += 1;
            } else {
                votes[b.negative] += 1;
            }
            conf[b.positive] += f;
            conf[b.negative] -= f;
        }
        let mut best = 0;
        for c in 1..k {
            if votes[c] > votes[best] {
                best = c;
            }
        }
        let scores = if k == 2 {
            vec![decision[0], -decision[0]]
        } else {
            (0..k)
                .map(|c| votes[c] as f64 + conf[c] / (3.0 * (conf[c].abs() + 1.0)))
                .collect()
        };
        Ok(SvmPrediction {
            label: self.classes.get(best).copied().unwrap_or_default(),
            decision,
            votes,
            scores,
        })
    }

    /// Predicted label of one sample.
    pub fn predict_one(&self, x: &[f64]) -> Result<i32> {
        Ok(self.predict_full(x)?.label)
    }

    /// Predicted labels of many samples (in parallel).
    pub fn predict(&self, rows: &[Vec<f64>]) -> Result<Vec<i32>> {
        rows.par_iter().map(|r| self.predict_one(r)).collect()
    }

    /// Per-class scores of many samples for P-R curves, one row per sample with one entry per
    /// class in [`Self::classes`] order: for two classes (f, −f); for more, sklearn's one-vs-rest
    /// aggregation votes_c + S_c/(3(|S_c|+1)), S_c the summed signed pairwise decision values in
    /// favour of c (§8.1 "Scores for P-R curves"). The argmax of a row is the predicted class
    /// except when the vote is tied, where the LIBSVM vote rule (first class) decides the label.
    pub fn class_scores(&self, rows: &[Vec<f64>]) -> Result<Vec<Vec<f64>>> {
        rows.par_iter()
            .map(|r| self.predict_full(r).map(|p| p.scores))
            .collect()
    }

    /// Full predictions of many samples (in parallel).
    pub fn predict_many(&self, rows: &[Vec<f64>]) -> Result<Vec<SvmPrediction>> {
        rows.par_iter().map(|r| self.predict_full(r)).collect()
    }
}
