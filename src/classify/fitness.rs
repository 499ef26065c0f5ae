//! Cross-validated fitness of an SVM's (C, γ) on fixed folds, fast enough for a GA
//! (ALGORITHMS.md §8.3).
//!
//! A GA evaluates hundreds of (C, γ) on the same folds, so everything that does not depend on
//! (C, γ) is done once, in [`CvContext::new`]: the training and validation indices of each fold,
//! the optional per-fold training budget, and the squared distances between the fold's training
//! samples and between its validation and training samples (`f32`, as LIBSVM keeps its kernel
//! cache). A fitness evaluation then only exponentiates: the native SMO ([`super::smo`]) reads its
//! kernel columns from the distance matrix, and validation decision values use the same matrix.
//!
//! **Training budget.** With keypoint-as-sample training (§6.4A) a 590-segment data set has
//! thousands of rows, and SMO costs grow with the square of the training size. When
//! `max_train` is set, each fold trains on at most that many samples: whole groups (segments) are
//! drawn in a seeded random order and taken while their majority class is below its share of the
//! budget, so the subset is grouped and stratified. Validation always uses the whole held-out
//! fold. The budget affects only the fitness; the final model is trained on every sample by the
//! caller.
//!
//! With the linfa backend the fitness is computed by training [`SvmModel`]s fold by fold (no
//! distance matrices), so both backends can be compared on the same folds.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::cv::Folds;
use super::ga::Fitness;
use super::smo::DistKernel;
use super::svm::{SvmBackend, SvmModel, SvmParams, ovo_pairs, solve_pairs};
use super::{check_rows, label_order};
use crate::{Error, Result};

/// Largest total size of the per-fold distance matrices (in `f32` values, 1 GiB); beyond it the
/// kernel is computed from the rows.
const MAX_DIST_VALUES: usize = 1 << 28;

/// Precomputed per-fold data for evaluating many SVM parameter sets.
pub struct CvContext<'a> {
    rows: &'a [Vec<f64>],
    labels: &'a [i32],
    folds: Vec<FoldData>,
}

struct FoldData {
    /// Training sample indices (ascending; a budgeted subset when `max_train` applies).
    train: Vec<usize>,
    /// Validation sample indices (ascending; the whole fold).
    valid: Vec<usize>,
    /// Squared distances train × train and valid × train, or empty when too large.
    d2_tt: Vec<f32>,
    d2_vt: Vec<f32>,
}

fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Grouped, stratified subset of at most `max` of the `train` samples (see the module doc).
fn budget_subset(
    train: &[usize],
    labels: &[i32],
    groups: Option<&[i64]>,
    max: usize,
    seed: u64,
) -> Vec<usize> {
    if train.len() <= max {
        return train.to_vec();
    }
    let classes = label_order(labels);
    let class_idx = |l: i32| classes.iter().position(|&c| c == l).unwrap_or(0);
    // Groups in order of first appearance: members and per-class counts.
    let mut ids: Vec<i64> = Vec::new();
    let mut members: Vec<Vec<usize>> = Vec::new();
    let mut lookup = std::collections::HashMap::new();
    for &i in train {
        let gid = groups.map_or(i as i64, |g| g[i]);
        let gi = *lookup.entry(gid).or_insert_with(|| {
            ids.push(gid);
            members.push(Vec::new());
            members.len() - 1
        });
        members[gi].push(i);
    }
    let majority = |m: &[usize]| {
        let mut count = vec![0usize; classes.len()];
        for &i in m {
            count[class_idx(labels[i])] += 1;
        }
        (0..count.len())
            .max_by_key(|&c| (count[c], usize::MAX - c))
            .unwrap_or(0)
    };
    let major: Vec<usize> = members.iter().map(|m| majority(m)).collect();
    let mut per_class = vec![0usize; classes.len()];
    for (m, &c) in members.iter().zip(&major) {
        per_class[c] += m.len();
    }
    let target: Vec<usize> = per_class
        .iter()
        .map(|&n| ((max as f64) * n as f64 / train.len() as f64).round() as usize)
        .collect();
    let mut order: Vec<usize> = (0..members.len()).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let mut taken = vec![0usize; classes.len()];
    let mut out = Vec::new();
    for g in order {
        let c = major[g];
        if taken[c] == 0 || taken[c] + members[g].len() <= target[c] {
            taken[c] += members[g].len();
            out.extend_from_slice(&members[g]);
        }
    }
    out.sort_unstable();
    out
}

impl<'a> CvContext<'a> {
    /// Prepares `folds` over `rows` (already scaled) for fitness evaluations. `groups` (one id per
    /// sample) and `seed` drive the budgeted subsets when `max_train` is `Some`.
    pub fn new(
        rows: &'a [Vec<f64>],
        labels: &'a [i32],
        groups: Option<&[i64]>,
        folds: &Folds,
        max_train: Option<usize>,
        seed: u64,
    ) -> Result<Self> {
        Self::new_with(rows, labels, groups, folds, max_train, seed, true)
    }

    /// [`Self::new`], optionally without the distance matrices (the linfa backend needs none).
    pub(crate) fn new_with(
        rows: &'a [Vec<f64>],
        labels: &'a [i32],
        groups: Option<&[i64]>,
        folds: &Folds,
        max_train: Option<usize>,
        seed: u64,
        precompute: bool,
    ) -> Result<Self> {
        check_rows("cross-validation", rows, Some(labels.len()))?;
        if folds.fold_of.len() != rows.len() {
            return Err(Error::InvalidInput(format!(
                "cross-validation: {} samples but {} fold ids",
                rows.len(),
                folds.fold_of.len()
            )));
        }
        if let Some(g) = groups
            && g.len() != rows.len()
        {
            return Err(Error::InvalidInput(format!(
                "cross-validation: {} samples but {} group ids",
                rows.len(),
                g.len()
            )));
        }
        if max_train == Some(0) {
            return Err(Error::InvalidParameter(
                "cross-validation: the training budget must be at least 1 sample".into(),
            ));
        }
        let splits: Vec<(Vec<usize>, Vec<usize>)> = (0..folds.k)
            .map(|f| {
                let (train, valid) = folds.split(f);
                let train = match max_train {
                    Some(m) => budget_subset(
                        &train,
                        labels,
                        groups,
                        m,
                        seed ^ (0x6275_6467_6574 + f as u64),
                    ),
                    None => train,
                };
                (train, valid)
            })
            .collect();
        let total: usize = splits
            .iter()
            .map(|(t, v)| t.len().saturating_mul(t.len() + v.len()))
            .sum();
        let precompute = precompute && total <= MAX_DIST_VALUES;
        let folds = splits
            .into_par_iter()
            .map(|(train, valid)| {
                let (mut d2_tt, mut d2_vt) = (Vec::new(), Vec::new());
                if precompute {
                    let m = train.len();
                    d2_tt = vec![0f32; m * m];
                    d2_tt
                        .par_chunks_mut(m.max(1))
                        .enumerate()
                        .for_each(|(a, out)| {
                            for (o, &b) in out.iter_mut().zip(&train) {
                                *o = sq_dist(&rows[train[a]], &rows[b]) as f32;
                            }
                        });
                    d2_vt = vec![0f32; valid.len() * m];
                    d2_vt
                        .par_chunks_mut(m.max(1))
                        .enumerate()
                        .for_each(|(v, out)| {
                            for (o, &b) in out.iter_mut().zip(&train) {
                                *o = sq_dist(&rows[valid[v]], &rows[b]) as f32;
                            }
                        });
                }
                FoldData {
                    train,
                    valid,
                    d2_tt,
                    d2_vt,
                }
            })
            .collect();
        Ok(CvContext {
            rows,
            labels,
            folds,
        })
    }

    /// Number of training samples of each fold (after the budget).
    pub fn train_sizes(&self) -> Vec<usize> {
        self.folds.iter().map(|f| f.train.len()).collect()
    }

    /// Mean fold accuracy and macro recall of the pooled fold predictions for `params`.
    pub fn fitness(&self, params: &SvmParams) -> Result<Fitness> {
        let d = self.rows[0].len();
        let gamma = params.gamma.unwrap_or(1.0 / d as f64);
        if !(params.c.is_finite() && params.c > 0.0 && gamma.is_finite() && gamma > 0.0) {
            return Err(Error::InvalidParameter(format!(
                "cross-validation: C = {} and gamma = {gamma} must be positive and finite",
                params.c
            )));
        }
        let per_fold: Vec<Vec<(usize, i32)>> = self
            .folds
            .par_iter()
            .map(|f| self.fold_predictions(f, params, gamma))
            .collect::<Result<_>>()?;
        Ok(score(self.labels, &per_fold))
    }

    fn fold_predictions(
        &self,
        f: &FoldData,
        params: &SvmParams,
        gamma: f64,
    ) -> Result<Vec<(usize, i32)>> {
        if f.train.is_empty() || f.valid.is_empty() {
            return Ok(Vec::new());
        }
        if params.backend == SvmBackend::Linfa || f.d2_tt.is_empty() {
            let tr: Vec<Vec<f64>> = f.train.iter().map(|&i| self.rows[i].clone()).collect();
            let tl: Vec<i32> = f.train.iter().map(|&i| self.labels[i]).collect();
            let model = SvmModel::train(&tr, &tl, params)?;
            return f
                .valid
                .iter()
                .map(|&i| Ok((i, model.predict_one(&self.rows[i])?)))
                .collect();
        }
        let m = f.train.len();
        let tl: Vec<i32> = f.train.iter().map(|&i| self.labels[i]).collect();
        let classes = label_order(&tl);
        let k = classes.len();
        let members: Vec<Vec<usize>> = (0..k)
            .map(|c| (0..m).filter(|&t| tl[t] == classes[c]).collect())
            .collect();
        let cbox: Vec<f64> = classes
            .iter()
            .map(|l| {
                params.c
                    * params
                        .class_weights
                        .iter()
                        .find(|(c, _)| c == l)
                        .map_or(1.0, |(_, w)| *w)
            })
            .collect();
        let kernel = DistKernel {
            d2: &f.d2_tt,
            m,
            gamma: gamma as f32,
        };
        let solved = solve_pairs(&kernel, &members, &cbox, params);
        // Union of the support vectors, so each validation sample exponentiates each once.
        let mut slot = vec![usize::MAX; m];
        let mut union = Vec::new();
        for (sv, _, _) in &solved {
            for &s in sv {
                if slot[s] == usize::MAX {
                    slot[s] = union.len();
                    union.push(s);
                }
            }
        }
        let pairs = ovo_pairs(k);
        let g = -(gamma as f32);
        let mut kv = vec![0f32; union.len()];
        let mut out = Vec::with_capacity(f.valid.len());
        for (v, &i) in f.valid.iter().enumerate() {
            let row = &f.d2_vt[v * m..(v + 1) * m];
            for (o, &s) in kv.iter_mut().zip(&union) {
                *o = (g * row[s]).exp();
            }
            let mut votes = vec![0usize; k];
            for (&(a, b), (sv, coef, rho)) in pairs.iter().zip(&solved) {
                let f: f64 = sv
                    .iter()
                    .zip(coef)
                    .map(|(&s, &c)| c * f64::from(kv[slot[s]]))
                    .sum::<f64>()
                    - rho;
                votes[if f > 0.0 { a } else { b }] += 1;
            }
            let mut best = 0;
            for c in 1..k {
                if votes[c] > votes[best] {
                    best = c;
                }
            }
            out.push((i, classes[best]));
        }
        Ok(out)
    }
}

/// Mean accuracy over the non-empty folds and macro recall of the pooled predictions.
pub(crate) fn score(labels: &[i32], per_fold: &[Vec<(usize, i32)>]) -> Fitness {
    let classes = label_order(labels);
    let mut acc_sum = 0.0;
    let mut n_folds = 0;
    let mut hit = vec![0usize; classes.len()];
    let mut tot = vec![0usize; classes.len()];
    for pred in per_fold {
        if pred.is_empty() {
            continue;
        }
        let correct = pred.iter().filter(|(i, p)| labels[*i] == *p).count();
        acc_sum += correct as f64 / pred.len() as f64;
        n_folds += 1;
        for (i, p) in pred {
            if let Some(c) = classes.iter().position(|&c| c == labels[*i]) {
                tot[c] += 1;
                if labels[*i] == *p {
                    hit[c] += 1;
                }
            }
        }
    }
    let recalls: Vec<f64> = hit
        .iter()
        .zip(&tot)
        .filter(|(_, t)| **t > 0)
        .map(|(h, t)| *h as f64 / *t as f64)
        .collect();
    Fitness {
        accuracy: acc_sum / n_folds.max(1) as f64,
        macro_recall: recalls.iter().sum::<f64>() / recalls.len().max(1) as f64,
    }
}
