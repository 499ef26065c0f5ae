//! Outlier removal: statistical (ALGORITHMS.md §1.3) and radius (§1.4), each in the PCL and the
//! Open3D convention.
//!
//! Both take the cloud's shared [`NeighborIndex`] (built once per cloud) and return the kept
//! indices in ascending order.
//!
//! The neighbour count `k` is always **excluding the point itself** (PCL's `mean_k`); the
//! Open3D convention therefore searches k + 1 neighbours, so Open3D's `nb_neighbors = 21`
//! is `k = 20` here. With that mapping both conventions keep the same points, apart from
//! the boundary (≤ versus <).

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::search::{NeighborIndex, Search};

/// Which peer's definition an outlier filter follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OutlierConvention {
    /// PCL: neighbours exclude the point; keep iff d̄ ≤ threshold (inclusive).
    #[default]
    Pcl,
    /// Open3D: neighbours include the point (its zero distance enters the mean); keep iff
    /// d̄ > 0 and d̄ < threshold (strict).
    Open3d,
}

/// Parameters of [`statistical_outlier_removal`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatisticalOutlier {
    /// Neighbours per point, excluding the point itself (PCL `mean_k`; Open3D `nb_neighbors − 1`).
    pub k: usize,
    /// Standard-deviation multiplier of the threshold μ + std_mul·σ.
    pub std_mul: f64,
    /// Peer convention.
    pub convention: OutlierConvention,
}

impl Default for StatisticalOutlier {
    /// k = 30, std_mul = 1.0, PCL convention (Appendix A).
    fn default() -> Self {
        StatisticalOutlier {
            k: 30,
            std_mul: 1.0,
            convention: OutlierConvention::Pcl,
        }
    }
}

/// Result of [`statistical_outlier_removal`].
#[derive(Debug, Clone, PartialEq)]
pub struct SorResult {
    /// Kept indices, ascending.
    pub kept: Vec<usize>,
    /// Per-point mean neighbour distance d̄ (0 where the search found nothing).
    pub mean_dists: Vec<f64>,
    /// Mean μ of d̄ over the valid points.
    pub mean: f64,
    /// Standard deviation σ of d̄ (Bessel-corrected).
    pub std_dev: f64,
    /// The threshold μ + std_mul·σ.
    pub threshold: f64,
}

/// Statistical outlier removal: a point is an outlier when its mean distance to its k nearest
/// neighbours is more than `std_mul` standard deviations above the cloud's mean.
///
/// `index` must be built over `cloud`'s positions.
pub fn statistical_outlier_removal(
    cloud: &PointCloud,
    index: &NeighborIndex,
    params: &StatisticalOutlier,
) -> Result<SorResult> {
    let StatisticalOutlier {
        k,
        std_mul,
        convention,
    } = *params;
    if k == 0 {
        return Err(Error::InvalidParameter(
            "statistical outlier removal needs k >= 1 neighbour".into(),
        ));
    }
    if !std_mul.is_finite() {
        return Err(Error::InvalidParameter(format!(
            "statistical outlier removal: std_mul must be finite, got {std_mul}"
        )));
    }
    check_index(cloud, index)?;
    // (mean distance, valid)
    let stats: Vec<(f64, bool)> = index.map_neighborhoods(
        &cloud.positions,
        Search::Knn(k + 1),
        |_, nb| match convention {
            OutlierConvention::Pcl => {
                // Skip result 0 (the point itself on duplicate-free data), as PCL does.
                let rest = nb.get(1..).unwrap_or(&[]);
                if rest.is_empty() {
                    (0.0, false)
                } else {
                    let s: f64 = rest.iter().map(|&(d, _)| d.sqrt()).sum();
                    (s / rest.len() as f64, true)
                }
            }
            OutlierConvention::Open3d => {
                if nb.is_empty() {
                    (0.0, false)
                } else {
                    let s: f64 = nb.iter().map(|&(d, _)| d.sqrt()).sum();
                    (s / nb.len() as f64, true)
                }
            }
        },
    )?;
    let n_valid = stats.iter().filter(|s| s.1).count();
    let (mean, std_dev) = match convention {
        OutlierConvention::Pcl => {
            let (mut sum, mut sq) = (0.0, 0.0);
            for &(d, v) in &stats {
                if v {
                    sum += d;
                    sq += d * d;
                }
            }
            let n = n_valid as f64;
            let mean = if n_valid > 0 { sum / n } else { 0.0 };
            let var = if n_valid > 1 {
                (sq - sum * sum / n) / (n - 1.0)
            } else {
                0.0
            };
            (mean, var.max(0.0).sqrt())
        }
        OutlierConvention::Open3d => {
            let n = n_valid as f64;
            let sum: f64 = stats.iter().filter(|s| s.0 > 0.0).map(|s| s.0).sum();
            let mean = if n_valid > 0 { sum / n } else { 0.0 };
            let sq: f64 = stats
                .iter()
                .filter(|s| s.0 > 0.0)
                .map(|s| (s.0 - mean) * (s.0 - mean))
                .sum();
            let var = if n_valid > 1 { sq / (n - 1.0) } else { 0.0 };
            (mean, var.sqrt())
        }
    };
    let threshold = mean + std_mul * std_dev;
    let finite = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
    let kept = stats
        .iter()
        .enumerate()
        .filter(|&(i, &(d, _))| {
            finite(&cloud.positions[i])
                && match convention {
                    OutlierConvention::Pcl => d <= threshold,
                    OutlierConvention::Open3d => d > 0.0 && d < threshold,
                }
        })
        .map(|(i, _)| i)
        .collect();
    Ok(SorResult {
        kept,
        mean_dists: stats.into_iter().map(|s| s.0).collect(),
        mean,
        std_dev,
        threshold,
    })
}

/// Parameters of [`radius_outlier_removal`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadiusOutlier {
    /// Search radius, metres (not squared).
    pub radius: f64,
    /// Minimum number of *other* points within the radius for a point to be kept
    /// (PCL `min_pts`; Open3D `nb_points`).
    pub min_neighbors: usize,
    /// Peer convention: PCL counts d² ≤ r² (inclusive), Open3D d² < r² (strict).
    pub convention: OutlierConvention,
}

impl Default for RadiusOutlier {
    /// r = 0.02 m, at least 4 others, PCL convention (Appendix A).
    fn default() -> Self {
        RadiusOutlier {
            radius: 0.02,
            min_neighbors: 4,
            convention: OutlierConvention::Pcl,
        }
    }
}

/// Radius outlier removal: keeps the points with at least `min_neighbors` other points within
/// `radius`. Returns the kept indices, ascending. `index` must be built over `cloud`.
pub fn radius_outlier_removal(
    cloud: &PointCloud,
    index: &NeighborIndex,
    params: &RadiusOutlier,
) -> Result<Vec<usize>> {
    let RadiusOutlier {
        radius,
        min_neighbors: m,
        convention,
    } = *params;
    if !(radius.is_finite() && radius > 0.0) {
        return Err(Error::InvalidParameter(format!(
            "radius outlier removal: radius must be finite and > 0, got {radius}"
        )));
    }
    check_index(cloud, index)?;
    let r2 = radius * radius;
    let keep: Vec<bool> = match convention {
        // kNN(m + 1): the (m+1)-th result (m others) must be within r, inclusive.
        OutlierConvention::Pcl => {
            index.map_neighborhoods(&cloud.positions, Search::Knn(m + 1), |i, nb| {
                let finite = cloud.positions[i].iter().all(|v| v.is_finite());
                finite && nb.len() == m + 1 && nb.last().is_some_and(|&(d, _)| d <= r2)
            })?
        }
        // Count d² < r² including the point: kept iff count > m.
        OutlierConvention::Open3d => {
            index.map_neighborhoods(&cloud.positions, Search::Radius(radius), |_, nb| {
                nb.len() > m
            })?
        }
    };
    Ok(keep
        .iter()
        .enumerate()
        .filter(|(_, k)| **k)
        .map(|(i, _)| i)
        .collect())
}

fn check_index(cloud: &PointCloud, index: &NeighborIndex) -> Result<()> {
    if index.len() != cloud.len() {
        return Err(Error::InvalidInput(format!(
            "neighbour index covers {} points but the cloud has {}",
            index.len(),
            cloud.len()
        )));
    }
    Ok(())
}
