//! Euclidean cluster extraction (PCL `extractEuclideanClusters`; ALGORITHMS.md §3.4).
//!
//! Connected components of the ε-graph: two points are linked when their distance is < ε (the
//! neighbour index's strict radius test; PCL's FLANN boundary is unverified and measure-zero).
//! Components with `min_size ≤ size ≤ max_size` are kept; the points of a rejected component
//! stay unassigned (−1), never reassigned. Clusters are ordered by size, largest first (ties by
//! the smallest index), indices ascending inside each, as PCL returns them.
//!
//! The radius neighbourhoods are computed in parallel; the components are then found by one
//! sequential BFS over them (the partition does not depend on the visit order).

use super::{Segmentation, check_index};
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::search::{NeighborIndex, Search};

/// Parameters of [`euclidean_clusters`]. `Default` = project (Appendix A): ε 0.0125 m
/// (2.5 × the 5 mm voxel), min 50, max 25 000. PCL tutorial: 0.02 / 100 / 25 000.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EuclideanParams {
    /// Cluster tolerance ε in metres.
    pub tolerance: f64,
    /// Smallest accepted cluster.
    pub min_size: usize,
    /// Largest accepted cluster.
    pub max_size: usize,
}

impl Default for EuclideanParams {
    fn default() -> Self {
        EuclideanParams {
            tolerance: 0.0125,
            min_size: 50,
            max_size: 25_000,
        }
    }
}

impl EuclideanParams {
    /// The PCL tutorial values: ε 0.02 m, min 100, max 25 000.
    pub fn pcl_tutorial() -> Self {
        EuclideanParams {
            tolerance: 0.02,
            min_size: 100,
            max_size: 25_000,
        }
    }
}

/// Extracts Euclidean clusters from the points `subset` of `cloud` (all points when `None`).
///
/// `index` is built over the whole cloud (shared with other stages); neighbours outside the
/// subset are ignored. Labels are per row of `cloud`; rows outside the subset are −1.
pub fn euclidean_clusters(
    cloud: &PointCloud,
    index: &NeighborIndex,
    subset: Option<&[usize]>,
    params: &EuclideanParams,
) -> Result<Segmentation> {
    check_index(cloud, index, "Euclidean clustering")?;
    if !(params.tolerance.is_finite() && params.tolerance > 0.0) {
        return Err(Error::InvalidParameter(format!(
            "cluster tolerance must be finite and > 0, got {}",
            params.tolerance
        )));
    }
    if params.min_size > params.max_size {
        return Err(Error::InvalidParameter(format!(
            "min cluster size {} exceeds max {}",
            params.min_size, params.max_size
        )));
    }
    let n = cloud.len();
    let rows: Vec<usize> = match subset {
        Some(s) => {
            if let Some(&bad) = s.iter().find(|&&i| i >= n) {
                return Err(Error::InvalidInput(format!(
                    "subset index {bad} out of range for {n} points"
                )));
            }
            s.to_vec()
        }
        None => (0..n).collect(),
    };
    let mut in_subset = vec![false; n];
    for &i in &rows {
        in_subset[i] = true;
    }
    let queries: Vec<[f64; 3]> = rows.iter().map(|&i| cloud.positions[i]).collect();
    let nb = index.neighborhoods(&queries, Search::Radius(params.tolerance))?;
    // Row → position in `rows` (neighbourhood id).
    let mut slot = vec![u32::MAX; n];
    for (k, &i) in rows.iter().enumerate() {
        slot[i] = k as u32;
    }

    let mut processed = vec![false; n];
    let mut clusters: Vec<Vec<usize>> = Vec::new();
    let mut queue: Vec<usize> = Vec::new();
    for &start in &rows {
        if processed[start] || nb.count(slot[start] as usize) == 0 {
            continue;
        }
        processed[start] = true;
        queue.clear();
        queue.push(start);
        let mut head = 0;
        while head < queue.len() {
            let p = queue[head];
            head += 1;
            for &q in nb.indices_of(slot[p] as usize) {
                let q = q as usize;
                if in_subset[q] && !processed[q] {
                    processed[q] = true;
                    queue.push(q);
                }
            }
        }
        if queue.len() >= params.min_size && queue.len() <= params.max_size {
            clusters.push(queue.clone());
        }
    }
    let mut seg = Segmentation::from_clusters(n, clusters)?;
    seg.sort_by_size_desc();
    Ok(seg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn equals_union_find_over_brute_force_pairs() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let pts: Vec<[f64; 3]> = (0..600)
            .map(|_| {
                [
                    rng.random_range(0.0..1.0),
                    rng.random_range(0.0..1.0),
                    rng.random_range(0.0..0.1),
                ]
            })
            .collect();
        let c = PointCloud::from_positions(pts.clone());
        let idx = NeighborIndex::from_cloud(&c).unwrap();
        let eps = 0.05;
        let p = EuclideanParams {
            tolerance: eps,
            min_size: 1,
            max_size: usize::MAX,
        };
        let s = euclidean_clusters(&c, &idx, None, &p).unwrap();
        // Union-find reference.
        let mut parent: Vec<usize> = (0..pts.len()).collect();
        fn find(p: &mut [usize], i: usize) -> usize {
            let mut r = i;
            while p[r] != r {
                r = p[r];
            }
            p[i] = r;
            r
        }
        for i in 0..pts.len() {
            for j in i + 1..pts.len() {
                let d2: f64 = (0..3).map(|a| (pts[i][a] - pts[j][a]).powi(2)).sum();
                if d2 < eps * eps {
                    let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                    parent[a] = b;
                }
            }
        }
        for i in 0..pts.len() {
            for j in 0..pts.len() {
                let same_ref = find(&mut parent, i) == find(&mut parent, j);
                assert_eq!(same_ref, s.labels[i] == s.labels[j], "{i} {j}");
            }
        }
        // Sorted by size, descending.
        let sizes: Vec<usize> = s.clusters.iter().map(Vec::len).collect();
        assert!(sizes.windows(2).all(|w| w[0] >= w[1]));
        // Size filter: rejected components stay unassigned.
        let p = EuclideanParams { min_size: 5, ..p };
        let t = euclidean_clusters(&c, &idx, None, &p).unwrap();
        assert!(t.clusters.iter().all(|c| c.len() >= 5));
        let small: usize = s
            .clusters
            .iter()
            .filter(|c| c.len() < 5)
            .map(Vec::len)
            .sum();
        assert_eq!(t.num_unassigned(), small);
    }

    #[test]
    fn subset_ignores_outside_points() {
        // Three points in a row 1 cm apart; without the middle one the ends are 2 cm apart.
        let c = PointCloud::from_positions(vec![[0.0; 3], [0.01, 0.0, 0.0], [0.02, 0.0, 0.0]]);
        let idx = NeighborIndex::from_cloud(&c).unwrap();
        let p = EuclideanParams {
            tolerance: 0.015,
            min_size: 1,
            max_size: 10,
        };
        assert_eq!(
            euclidean_clusters(&c, &idx, None, &p)
                .unwrap()
                .num_segments(),
            1
        );
        let s = euclidean_clusters(&c, &idx, Some(&[0, 2]), &p).unwrap();
        assert_eq!(s.num_segments(), 2);
        assert_eq!(s.labels[1], -1);
    }
}
