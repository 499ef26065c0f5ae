//! Synthetic keypoint-descriptor problems shaped like the paper's training set (Table 3: about
//! 590 segments of three classes), for benchmarks and tests of the classifier's speed.
//!
//! Each segment has a class and 3 to 15 keypoints (§6.4 option A, keypoint-as-sample); each
//! keypoint is a `dim`-D row = class centre + a segment offset + keypoint noise, so keypoints of
//! one segment are correlated and grouped cross-validation matters. Rows are returned scaled to
//! [−1, 1] per feature (svm-scale), as the SVM sees them. The classes overlap (the noise is of the
//! order of the centre separation), so the optimal (C, γ) is interior, not at a bound.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::scale::{ScaleMethod, Scaler};
use crate::{Error, Result};

/// Shape of a synthetic keypoint problem.
#[derive(Debug, Clone, PartialEq)]
pub struct ToyParams {
    /// Segments per class, in class order (labels 1, 2, 3, …).
    pub segments_per_class: Vec<usize>,
    /// Smallest and largest number of keypoints per segment (inclusive).
    pub keypoints: (usize, usize),
    /// Descriptor dimension (39 for Color-FPFH).
    pub dim: usize,
    /// Distance between class centres, in units of the keypoint noise σ.
    pub separation: f64,
    /// σ of the per-segment offset, in units of the keypoint noise σ.
    pub segment_sigma: f64,
    /// Seed.
    pub seed: u64,
}

impl Default for ToyParams {
    /// 590 segments (apple 180, branch 90, leaf 320), 3–15 keypoints, 39-D.
    fn default() -> Self {
        ToyParams {
            segments_per_class: vec![180, 90, 320],
            keypoints: (3, 15),
            dim: 39,
            separation: 0.9,
            segment_sigma: 0.5,
            seed: 0,
        }
    }
}

/// A generated problem: scaled rows, labels and the segment id (group) of each row.
#[derive(Debug, Clone, PartialEq)]
pub struct ToyProblem {
    /// Rows scaled to [−1, 1] per feature.
    pub rows: Vec<Vec<f64>>,
    /// Class label of each row (1-based class index).
    pub labels: Vec<i32>,
    /// Segment id of each row.
    pub groups: Vec<i64>,
}

/// Generates a problem; segments are interleaved across classes so no class comes first.
pub fn keypoint_problem(p: &ToyParams) -> Result<ToyProblem> {
    let (kmin, kmax) = p.keypoints;
    if p.dim == 0 || kmin == 0 || kmin > kmax || p.segments_per_class.is_empty() {
        return Err(Error::InvalidParameter(format!(
            "toy problem: dim {} and keypoints {kmin}..={kmax} must be positive and ordered",
            p.dim
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let unit = Normal::new(0.0, 1.0).map_err(|e| Error::InvalidParameter(e.to_string()))?;
    let centres: Vec<Vec<f64>> = p
        .segments_per_class
        .iter()
        .map(|_| {
            (0..p.dim)
                .map(|_| p.separation * unit.sample(&mut rng) / 2f64.sqrt())
                .collect()
        })
        .collect();
    let mut order: Vec<usize> = Vec::new();
    let mut left = p.segments_per_class.clone();
    while left.iter().any(|&n| n > 0) {
        for (c, n) in left.iter_mut().enumerate() {
            if *n > 0 {
                *n -= 1;
                order.push(c);
            }
        }
    }
    let (mut raw, mut labels, mut groups) = (Vec::new(), Vec::new(), Vec::new());
    for (seg, &c) in order.iter().enumerate() {
        let offset: Vec<f64> = (0..p.dim)
            .map(|_| p.segment_sigma * unit.sample(&mut rng))
            .collect();
        let n = rng.random_range(kmin..=kmax);
        for _ in 0..n {
            raw.push(
                (0..p.dim)
                    .map(|j| centres[c][j] + offset[j] + unit.sample(&mut rng))
                    .collect::<Vec<f64>>(),
            );
            labels.push(c as i32 + 1);
            groups.push(seg as i64);
        }
    }
    let rows = Scaler::fit(&raw, ScaleMethod::default())?.transform(&raw)?;
    Ok(ToyProblem {
        rows,
        labels,
        groups,
    })
}
