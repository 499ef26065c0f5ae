//! Random-forest baseline (ALGORITHMS.md §8.5), our own CART with sklearn's defaults.
//!
//! linfa-ensemble 0.8.1 builds on ndarray 0.16 too, but its random forest draws one feature
//! subset per tree; sklearn's forest (the spec) draws ⌊√d⌋ candidate features at every split.
//! So the trees are ours: bootstrap samples, Gini impurity, `max_features` candidates per split
//! (features found constant in the node do not count against it, as in sklearn), thresholds at
//! midpoints between consecutive distinct values, min_samples_split 2, min_samples_leaf 1, no
//! depth limit. A leaf stores its class frequencies; the forest's probability is their mean over
//! the trees. Trees are grown in parallel, each from its own seed drawn in order from the forest
//! seed, so the forest is deterministic for a seed.

use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::check_rows;
use crate::{Error, Result};

/// Random-forest parameters (defaults: sklearn `RandomForestClassifier()` with a seed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ForestParams {
    /// Number of trees (default 100).
    pub n_trees: usize,
    /// Candidate features per split; `None` means ⌊√d⌋ (at least 1).
    pub max_features: Option<usize>,
    /// Draw a bootstrap sample per tree (default true).
    pub bootstrap: bool,
    /// Seed of the whole forest.
    pub seed: u64,
}

impl Default for ForestParams {
    fn default() -> Self {
        ForestParams {
            n_trees: 100,
            max_features: None,
            bootstrap: true,
            seed: 0,
        }
    }
}

/// One node of a tree.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Node {
    /// Samples with `x[feature] <= threshold` go to `left`, the others to `right`.
    Split {
        /// Feature tested.
        feature: usize,
        /// Threshold (midpoint of two consecutive training values).
        threshold: f64,
        /// Index of the left child in the tree's node list.
        left: usize,
        /// Index of the right child.
        right: usize,
    },
    /// Class frequencies of the training samples that reached the leaf.
    Leaf(Vec<f64>),
}

/// A fitted random forest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RandomForest {
    /// Class labels in ascending order (the order of the probabilities).
    pub classes: Vec<i32>,
    /// Number of features per sample.
    pub n_features: usize,
    /// The trees, each a node list with its root at index 0.
    pub trees: Vec<Vec<Node>>,
}

fn gini(counts: &[f64], total: f64) -> f64 {
    if total <= 0.0 {
        return 0.0;
    }
    1.0 - counts
        .iter()
        .map(|c| (c / total) * (c / total))
        .sum::<f64>()
}

struct Grower<'a> {
    rows: &'a [Vec<f64>],
    class_of: &'a [usize],
    nc: usize,
    max_features: usize,
}

impl Grower<'_> {
    fn counts(&self, idx: &[usize]) -> Vec<f64> {
        let mut c = vec![0.0; self.nc];
        for &i in idx {
            c[self.class_of[i]] += 1.0;
        }
        c
    }

    /// Best (feature, threshold) for the samples `idx`, or None when no split lowers impurity.
    fn best_split(&self, idx: &[usize], rng: &mut ChaCha8Rng) -> Option<(usize, f64)> {
        let d = self.rows.first().map_or(0, |r| r.len());
        let total = self.counts(idx);
        let n = idx.len() as f64;
        let parent = gini(&total, n) * n;
        let mut features: Vec<usize> = (0..d).collect();
        features.shuffle(rng);
        let mut best: Option<(f64, usize, f64)> = None;
        let mut visited = 0;
        let mut pairs: Vec<(f64, usize)> = Vec::with_capacity(idx.len());
        for &f in &features {
            if visited >= self.max_features {
                break;
            }
            pairs.clear();
            pairs.extend(idx.iter().map(|&i| (self.rows[i][f], self.class_of[i])));
            pairs.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
            let (lo, hi) = (pairs[0].0, pairs[pairs.len() - 1].0);
            if lo == hi {
                continue; // constant in this node: does not count (sklearn)
            }
            visited += 1;
            let mut left = vec![0.0; self.nc];
            for s in 0..pairs.len() - 1 {
                left[pairs[s].1] += 1.0;
                if pairs[s].0 == pairs[s + 1].0 {
                    continue;
                }
                let nl = (s + 1) as f64;
                let nr = n - nl;
                let right: Vec<f64> = total.iter().zip(&left).map(|(t, l)| t - l).collect();
                let cost = gini(&left, nl) * nl + gini(&right, nr) * nr;
                if best.is_none_or(|b| cost < b.0) {
                    let mut thr = 0.5 * (pairs[s].0 + pairs[s + 1].0);
                    if thr >= pairs[s + 1].0 {
                        thr = pairs[s].0;
                    }
                    best = Some((cost, f, thr));
                }
            }
        }
        best.filter(|b| b.0 < parent - 1e-12).map(|b| (b.1, b.2))
    }

    fn grow(&self, sample: Vec<usize>, rng: &mut ChaCha8Rng) -> Vec<Node> {
        let mut nodes: Vec<Node> = vec![Node::Leaf(Vec::new())];
        let mut stack = vec![(0usize, sample)];
        while let Some((at, idx)) = stack.pop() {
            let counts = self.counts(&idx);
            let pure = counts.iter().filter(|&&c| c > 0.0).count() <= 1;
            let split = if pure || idx.len() < 2 {
                None
            } else {
                self.best_split(&idx, rng)
            };
            match split {
                None => {
                    let n = idx.len().max(1) as f64;
                    nodes[at] = Node::Leaf(counts.into_iter().map(|c| c / n).collect());
                }
                Some((feature, threshold)) => {
                    let (l, r): (Vec<usize>, Vec<usize>) = idx
                        .into_iter()
                        .partition(|&i| self.rows[i][feature] <= threshold);
                    let left = nodes.len();
                    nodes.push(Node::Leaf(Vec::new()));
                    let right = nodes.len();
                    nodes.push(Node::Leaf(Vec::new()));
                    nodes[at] = Node::Split {
                        feature,
                        threshold,
                        left,
                        right,
                    };
                    stack.push((right, r));
                    stack.push((left, l));
                }
            }
        }
        nodes
    }
}

impl RandomForest {
    /// Grows the forest on `rows` with their `labels`.
    pub fn fit(rows: &[Vec<f64>], labels: &[i32], params: ForestParams) -> Result<RandomForest> {
        let d = check_rows("random-forest training", rows, Some(labels.len()))?;
        if params.n_trees == 0 {
            return Err(Error::InvalidParameter(
                "random forest: n_trees must be at least 1".into(),
            ));
        }
        let max_features = params
            .max_features
            .unwrap_or(((d as f64).sqrt().floor() as usize).max(1))
            .clamp(1, d);
        let mut classes = labels.to_vec();
        classes.sort_unstable();
        classes.dedup();
        let class_of: Vec<usize> = labels
            .iter()
            .map(|l| classes.binary_search(l).unwrap_or(0))
            .collect();
        let grower = Grower {
            rows,
            class_of: &class_of,
            nc: classes.len(),
            max_features,
        };
        let mut master = ChaCha8Rng::seed_from_u64(params.seed);
        let seeds: Vec<u64> = (0..params.n_trees).map(|_| master.random()).collect();
        let n = rows.len();
        let trees = seeds
            .par_iter()
            .map(|&s| {
                let mut rng = ChaCha8Rng::seed_from_u64(s);
                let sample: Vec<usize> = if params.bootstrap {
                    (0..n).map(|_| rng.random_range(0..n)).collect()
                } else {
                    (0..n).collect()
                };
                grower.grow(sample, &mut rng)
            })
            .collect();
        Ok(RandomForest {
            classes,
            n_features: d,
            trees,
        })
    }

    /// Mean over trees of the leaf class frequencies (in [`Self::classes`] order).
    pub fn predict_proba(&self, x: &[f64]) -> Result<Vec<f64>> {
        if x.len() != self.n_features {
            return Err(Error::InvalidInput(format!(
                "random forest: sample has {} features, the forest was trained on {}",
                x.len(),
                self.n_features
            )));
        }
        let mut p = vec![0.0; self.classes.len()];
        for tree in &self.trees {
            let mut at = 0;
            loop {
                match tree.get(at) {
                    Some(Node::Split {
                        feature,
                        threshold,
                        left,
                        right,
                    }) => {
                        at = if x.get(*feature).is_some_and(|v| v <= threshold) {
                            *left
                        } else {
                            *right
                        };
                    }
                    Some(Node::Leaf(freq)) => {
                        for (a, b) in p.iter_mut().zip(freq) {
                            *a += b;
                        }
                        break;
                    }
                    None => break,
                }
            }
        }
        let nt = self.trees.len().max(1) as f64;
        p.iter_mut().for_each(|v| *v /= nt);
        Ok(p)
    }

    /// Most probable label; ties go to the smallest class.
    pub fn predict_one(&self, x: &[f64]) -> Result<i32> {
        let p = self.predict_proba(x)?;
        Ok(super::most_probable(&p, &self.classes))
    }

    /// Labels of many samples (in parallel).
    pub fn predict(&self, rows: &[Vec<f64>]) -> Result<Vec<i32>> {
        rows.par_iter().map(|r| self.predict_one(r)).collect()
    }
}
