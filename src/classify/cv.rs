//! Grouped, stratified k-fold cross-validation (ALGORITHMS.md §6.4A and §8.3).
//!
//! With keypoint-as-sample training every keypoint of a segment (or every segment of a tree)
//! shares a group id, and a group must never be split between training and validation: that
//! would leak the segment into its own validation and inflate the GA fitness. Groups are dealt
//! to folds greedily in the manner of sklearn's `StratifiedGroupKFold(shuffle=True)`: groups are
//! shuffled with the seed, stably sorted by the spread of their class counts (most skewed first),
//! and each goes to the fold where the per-class share of samples stays most even (ties: the
//! fold with fewer samples, then the lower fold index).

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::label_order;
use crate::{Error, Result};

/// A fold assignment: `fold_of[i]` is the validation fold of sample i.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Folds {
    /// Number of folds.
    pub k: usize,
    /// Validation fold of each sample.
    pub fold_of: Vec<usize>,
}

impl Folds {
    /// Sample indices (ascending) used for training and for validation in `fold`.
    pub fn split(&self, fold: usize) -> (Vec<usize>, Vec<usize>) {
        let mut train = Vec::new();
        let mut valid = Vec::new();
        for (i, &f) in self.fold_of.iter().enumerate() {
            if f == fold {
                valid.push(i);
            } else {
                train.push(i);
            }
        }
        (train, valid)
    }
}

/// Assigns samples to `k` folds so that no group spans two folds and classes stay balanced.
///
/// `groups` gives one id per sample; `None` makes every sample its own group (plain stratified
/// k-fold). Fails when there are fewer groups than folds or fewer than 2 folds.
#[allow(clippy::needless_range_loop)] // folds and classes are indexed in parallel arrays
pub fn grouped_stratified_folds(
    labels: &[i32],
    groups: Option<&[i64]>,
    k: usize,
    seed: u64,
) -> Result<Folds> {
    let n = labels.len();
    if k < 2 {
        return Err(Error::InvalidParameter(format!(
            "cross-validation needs at least 2 folds, got {k}"
        )));
    }
    if let Some(g) = groups
        && g.len() != n
    {
        return Err(Error::InvalidInput(format!(
            "cross-validation: {n} labels but {} group ids",
            g.len()
        )));
    }
    let classes = label_order(labels);
    let nc = classes.len();
    let class_idx = |l: i32| classes.iter().position(|&c| c == l).unwrap_or(0);
    // Distinct groups in order of first appearance, with their per-class counts.
    let mut group_ids: Vec<i64> = Vec::new();
    let mut group_of: Vec<usize> = Vec::with_capacity(n);
    let mut lookup = std::collections::HashMap::new();
    for i in 0..n {
        let gid = groups.map_or(i as i64, |g| g[i]);
        let gi = *lookup.entry(gid).or_insert_with(|| {
            group_ids.push(gid);
            group_ids.len() - 1
        });
        group_of.push(gi);
    }
    let ng = group_ids.len();
    if ng < k {
        return Err(Error::InvalidInput(format!(
            "cross-validation: {ng} groups cannot fill {k} folds"
        )));
    }
    let mut counts = vec![vec![0usize; nc]; ng];
    for (i, &l) in labels.iter().enumerate() {
        counts[group_of[i]][class_idx(l)] += 1;
    }
    let totals: Vec<f64> = (0..nc)
        .map(|c| counts.iter().map(|g| g[c]).sum::<usize>() as f64)
        .collect();

    let mut order: Vec<usize> = (0..ng).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    order.shuffle(&mut rng);
    let spread = |g: &[usize]| {
        let m = g.iter().sum::<usize>() as f64 / nc as f64;
        g.iter().map(|&c| (c as f64 - m).powi(2)).sum::<f64>() / nc as f64
    };
    order.sort_by(|&a, &b| spread(&counts[b]).total_cmp(&spread(&counts[a])));

    let mut fold_counts = vec![vec![0usize; nc]; k];
    let mut fold_sizes = vec![0usize; k];
    let mut fold_of_group = vec![0usize; ng];
    for &g in &order {
        let mut best: Option<(f64, usize, usize)> = None;
        for f in 0..k {
            // Mean over classes of the std over folds of the class share, with g added to f.
            let mut cost = 0.0;
            for c in 0..nc {
                if totals[c] == 0.0 {
                    continue;
                }
                let shares: Vec<f64> = (0..k)
                    .map(|ff| {
                        let add = if ff == f { counts[g][c] } else { 0 };
                        (fold_counts[ff][c] + add) as f64 / totals[c]
                    })
                    .collect();
                let m = shares.iter().sum::<f64>() / k as f64;
                cost += (shares.iter().map(|s| (s - m).powi(2)).sum::<f64>() / k as f64).sqrt();
            }
            cost /= nc as f64;
            let better = match best {
                None => true,
                Some((bc, bs, _)) => {
                    cost < bc - 1e-12 || ((cost - bc).abs() <= 1e-12 && fold_sizes[f] < bs)
                }
            };
            if better {
                best = Some((cost, fold_sizes[f], f));
            }
        }
        let f = best.map_or(0, |b| b.2);
        fold_of_group[g] = f;
        for c in 0..nc {
            fold_counts[f][c] += counts[g][c];
        }
        fold_sizes[f] += counts[g].iter().sum::<usize>();
    }
    // A fold left empty (possible with very uneven groups) takes the smallest group of the largest
    // fold that holds more than one group.
    for f in 0..k {
        if fold_sizes[f] == 0 {
            let donor = (0..k)
                .filter(|&ff| fold_of_group.iter().filter(|&&x| x == ff).count() > 1)
                .max_by_key(|&ff| fold_sizes[ff]);
            if let Some(d) = donor
                && let Some(g) = (0..ng)
                    .filter(|&g| fold_of_group[g] == d)
                    .min_by_key(|&g| counts[g].iter().sum::<usize>())
            {
                let sz = counts[g].iter().sum::<usize>();
                fold_of_group[g] = f;
                fold_sizes[d] -= sz;
                fold_sizes[f] += sz;
            }
        }
    }
    Ok(Folds {
        k,
        fold_of: group_of.iter().map(|&g| fold_of_group[g]).collect(),
    })
}
