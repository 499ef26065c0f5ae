//! k-nearest-neighbour baseline (ALGORITHMS.md §8.4): Euclidean distance on scaled features,
//! uniform votes, ties to the smallest class, probability = vote fraction.
//!
//! The training rows go into a kiddo `ImmutableKdTree` built once. kiddo fixes the dimension at
//! compile time, so the descriptor dimensions of this project (2, 3, 32, 33, 39, 78, 79, 308,
//! 352, 640) have a tree each; any other dimension falls back to an exact brute-force scan, which
//! returns the same neighbours. Neighbours are ordered by (squared distance, training index) and
//! are exact at the k-th boundary, so the result does not depend on kiddo's order among ties.

use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use serde::{Deserialize, Serialize};

use super::check_rows;
use crate::{Error, Result};

/// k-NN parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct KnnParams {
    /// Number of neighbours (default 5, sklearn's default; the paper does not state k).
    pub k: usize,
}

impl Default for KnnParams {
    fn default() -> Self {
        KnnParams { k: 5 }
    }
}

macro_rules! knn_index {
    ($($var:ident => $k:literal),*) => {
        enum Index {
            $($var(ImmutableKdTree<f64, $k>),)*
            Brute,
        }

        impl Index {
            fn build(rows: &[Vec<f64>]) -> Result<Index> {
                let d = rows.first().map_or(0, |r| r.len());
                match d {
                    $($k => {
                        let pts: Vec<[f64; $k]> = rows
                            .iter()
                            .map(|r| {
                                let mut p = [0.0; $k];
                                p.copy_from_slice(r);
                                p
                            })
                            .collect();
                        ImmutableKdTree::new_from_slice(&pts)
                            .map(Index::$var)
                            .map_err(|e| {
                                Error::InvalidInput(format!("k-NN: cannot build the k-d tree: {e:?}"))
                            })
                    })*
                    _ => Ok(Index::Brute),
                }
            }

            /// Up to `ask` nearest (sq_dist, index) pairs, or `None` for the brute-force index.
            fn nearest(&self, q: &[f64], ask: NonZeroUsize) -> Option<Vec<(f64, u32)>> {
                match self {
                    $(Index::$var(t) => {
                        let mut p = [0.0; $k];
                        p.copy_from_slice(q);
                        Some(
                            t.query(&p)
                                .nearest_n::<SquaredEuclidean<f64>>(ask)
                                .execute()
                                .iter()
                                .map(|r| (r.distance, r.item))
                                .collect(),
                        )
                    })*
                    Index::Brute => None,
                }
            }

            /// Every (sq_dist, index) with sq_dist ≤ `r2`, or `None` for the brute-force index.
            fn within(&self, q: &[f64], r2: f64) -> Option<Vec<(f64, u32)>> {
                match self {
                    $(Index::$var(t) => {
                        let mut p = [0.0; $k];
                        p.copy_from_slice(q);
                        let mut out = Vec::new();
                        t.query(&p)
                            .within::<SquaredEuclidean<f64>>(r2)
                            .unsorted()
                            .visit(|r| out.push((r.distance, r.item)));
                        Some(out)
                    })*
                    Index::Brute => None,
                }
            }
        }
    };
}

knn_index!(D2 => 2, D3 => 3, D32 => 32, D33 => 33, D39 => 39, D78 => 78, D79 => 79,
    D308 => 308, D352 => 352, D640 => 640);

fn cmp_pair(a: &(f64, u32), b: &(f64, u32)) -> std::cmp::Ordering {
    a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
}

/// A fitted k-NN classifier.
pub struct Knn {
    params: KnnParams,
    rows: Vec<Vec<f64>>,
    class_of: Vec<usize>,
    classes: Vec<i32>,
    index: Index,
}

impl std::fmt::Debug for Knn {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Knn")
            .field("k", &self.params.k)
            .field("n_train", &self.rows.len())
            .field("classes", &self.classes)
            .finish()
    }
}

/// What a serialised k-NN holds: k and the training set (the k-d tree is rebuilt on loading).
#[derive(Serialize)]
struct KnnRef<'a> {
    k: usize,
    rows: &'a [Vec<f64>],
    labels: Vec<i32>,
}

#[derive(Deserialize)]
struct KnnOwned {
    k: usize,
    rows: Vec<Vec<f64>>,
    labels: Vec<i32>,
}

impl Serialize for Knn {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        KnnRef {
            k: self.params.k,
            rows: &self.rows,
            labels: self.class_of.iter().map(|&c| self.classes[c]).collect(),
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for Knn {
    /// Validates the stored training set like [`Knn::fit`] and rebuilds the k-d tree.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let data = KnnOwned::deserialize(d)?;
        Knn::fit(&data.rows, &data.labels, KnnParams { k: data.k })
            .map_err(serde::de::Error::custom)
    }
}

impl Knn {
    /// Stores the training set and builds its k-d tree once.
    pub fn fit(rows: &[Vec<f64>], labels: &[i32], params: KnnParams) -> Result<Knn> {
        check_rows("k-NN training", rows, Some(labels.len()))?;
        if params.k == 0 {
            return Err(Error::InvalidParameter("k-NN: k must be at least 1".into()));
        }
        if rows.len() > u32::MAX as usize {
            return Err(Error::InvalidInput(format!(
                "k-NN: {} training samples exceed 2^32",
                rows.len()
            )));
        }
        let mut classes = labels.to_vec();
        classes.sort_unstable();
        classes.dedup();
        let class_of = labels
            .iter()
            .map(|l| classes.binary_search(l).unwrap_or(0))
            .collect();
        Ok(Knn {
            params,
            rows: rows.to_vec(),
            class_of,
            classes,
            index: Index::build(rows)?,
        })
    }

    /// Class labels in ascending order (the order of [`Self::predict_proba`]).
    pub fn classes(&self) -> &[i32] {
        &self.classes
    }

    /// The min(k, n) nearest training samples of `q` as (squared distance, training index),
    /// sorted by (distance, index).
    pub fn neighbours(&self, q: &[f64]) -> Result<Vec<(f64, usize)>> {
        let d = self.rows.first().map_or(0, |r| r.len());
        if q.len() != d {
            return Err(Error::InvalidInput(format!(
                "k-NN: query has {} features, the training set has {d}",
                q.len()
            )));
        }
        let n = self.rows.len();
        let kk = self.params.k.min(n);
        let ask = if kk < n { kk + 1 } else { kk };
        let mut out = match NonZeroUsize::new(ask).and_then(|a| self.index.nearest(q, a)) {
            Some(v) => v,
            None => self.brute(q),
        };
        out.sort_unstable_by(cmp_pair);
        if out.len() > kk {
            let dk = out[kk - 1].0;
            if out[kk].0 == dk {
                // A tie straddles the k-th place: take all points at distance ≤ dk.
                if let Some(v) = self.index.within(q, dk) {
                    out = v;
                    out.sort_unstable_by(cmp_pair);
                }
            }
            out.truncate(kk);
        }
        Ok(out.into_iter().map(|(d, i)| (d, i as usize)).collect())
    }

    fn brute(&self, q: &[f64]) -> Vec<(f64, u32)> {
        self.rows
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let d2: f64 = r.iter().zip(q).map(|(a, b)| (a - b) * (a - b)).sum();
                (d2, i as u32)
            })
            .collect()
    }

    /// Vote fraction per class (in [`Self::classes`] order).
    pub fn predict_proba(&self, q: &[f64]) -> Result<Vec<f64>> {
        let nb = self.neighbours(q)?;
        let mut votes = vec![0.0; self.classes.len()];
        for &(_, i) in &nb {
            if let Some(&c) = self.class_of.get(i) {
                votes[c] += 1.0;
            }
        }
        let total = nb.len().max(1) as f64;
        Ok(votes.into_iter().map(|v| v / total).collect())
    }

    /// Majority label of the k nearest neighbours; ties go to the smallest class.
    pub fn predict_one(&self, q: &[f64]) -> Result<i32> {
        let p = self.predict_proba(q)?;
        Ok(super::most_probable(&p, &self.classes))
    }

    /// Labels of many queries (in parallel).
    pub fn predict(&self, rows: &[Vec<f64>]) -> Result<Vec<i32>> {
        rows.par_iter().map(|r| self.predict_one(r)).collect()
    }
}
