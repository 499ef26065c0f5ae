//! Seed 002's simplified RGB region growing (Tao & Zhou 2017, Fig. 2; ALGORITHMS.md §3.2).
//!
//! A breadth-first growth over kNN neighbours: from each unlabelled point (index order) a new
//! region grows; the current point `s` adds a neighbour `q` when `q` is unlabelled, their
//! Euclidean distance is ≤ `T_d`, and their RGB distance (u8 units) is < `T_c`. The colour is
//! compared with the current point ([`ColorCompare::SeedPoint`], the paper's reading) or with
//! the region's running mean ([`ColorCompare::RegionMean`]). Regions with fewer than
//! `min_size` points are then dropped (label −1) or merged into the nearest kept region.
//!
//! The paper's text and pseudo-code disagree (§13 item 1); this is the standard BFS reading
//! ([UNVERIFIED]). With `T_d = ∞` and no post-filter it equals PCL RegionGrowingRGB's growth,
//! except that PCL accepts CD² ≤ T² and this accepts CD < T_c.

use super::{Segmentation, check_index, colors_u8, rgb_d2};
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::search::{NeighborIndex, Search};

/// What a candidate's colour is compared with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColorCompare {
    /// The current (popped) point, as in the paper.
    SeedPoint,
    /// The running mean colour of the region grown so far.
    RegionMean,
}

/// What happens to regions below `min_size`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SmallRegionPolicy {
    /// Their points become unlabelled (−1).
    Drop,
    /// Each joins the kept region holding the nearest kNN neighbour of any of its points
    /// (dropped when no such neighbour exists).
    MergeNearest,
}

/// Parameters of [`color_region_growing`]. `Default` = Appendix A: k 30, T_c 20 (u8),
/// T_d 0.01 m (2 × the 5 mm voxel), min size 50, seed-point comparison, small regions dropped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColorRegionGrowingParams {
    /// Neighbours per point (the point itself included, as every kNN here).
    pub k: usize,
    /// Colour threshold T_c in u8 RGB units: a neighbour joins when CD < T_c.
    pub color_threshold: f64,
    /// Distance threshold T_d in metres: neighbours farther than this are skipped.
    pub distance_threshold: f64,
    /// Regions with fewer points are post-filtered (see `small_regions`).
    pub min_size: usize,
    /// Colour reference of the test.
    pub compare: ColorCompare,
    /// Treatment of regions below `min_size`.
    pub small_regions: SmallRegionPolicy,
}

impl Default for ColorRegionGrowingParams {
    fn default() -> Self {
        ColorRegionGrowingParams {
            k: 30,
            color_threshold: 20.0,
            distance_threshold: 0.01,
            min_size: 50,
            compare: ColorCompare::SeedPoint,
            small_regions: SmallRegionPolicy::Drop,
        }
    }
}

impl ColorRegionGrowingParams {
    /// Checks the parameters (k ≥ 1, thresholds ≥ 0 and not NaN; T_d may be +∞).
    pub fn validate(&self) -> Result<()> {
        if self.k == 0 {
            return Err(Error::InvalidParameter(
                "region growing needs k >= 1".into(),
            ));
        }
        if !(self.color_threshold >= 0.0 && self.color_threshold.is_finite()) {
            return Err(Error::InvalidParameter(format!(
                "colour threshold must be finite and >= 0, got {}",
                self.color_threshold
            )));
        }
        if self.distance_threshold.is_nan() || self.distance_threshold < 0.0 {
            return Err(Error::InvalidParameter(format!(
                "distance threshold must be >= 0, got {}",
                self.distance_threshold
            )));
        }
        Ok(())
    }
}

/// Segments a coloured cloud with seed 002's RGB region growing (see the module docs).
///
/// Regions are numbered in seed order (the order of their first point); dropped regions leave
/// no gap. `index` must be built over `cloud`.
pub fn color_region_growing(
    cloud: &PointCloud,
    index: &NeighborIndex,
    params: &ColorRegionGrowingParams,
) -> Result<Segmentation> {
    params.validate()?;
    check_index(cloud, index, "colour region growing")?;
    let rgb = colors_u8(cloud, "colour region growing")?;
    let n = cloud.len();
    let nb = index.neighborhoods(&cloud.positions, Search::Knn(params.k))?;
    let tc2 = params.color_threshold * params.color_threshold;
    let td2 = params.distance_threshold * params.distance_threshold;

    let mut label = vec![-1i32; n];
    let mut order: Vec<u32> = Vec::with_capacity(n);
    let mut starts: Vec<usize> = Vec::new();
    for a in 0..n {
        if label[a] != -1 || nb.count(a) == 0 {
            continue;
        }
        let r = starts.len() as i32;
        starts.push(order.len());
        label[a] = r;
        order.push(a as u32);
        let mut sum = rgb[a].map(u64::from);
        let mut cnt = 1u64;
        let mut head = order.len() - 1;
        while head < order.len() {
            let s = order[head] as usize;
            head += 1;
            for (&q, &d2) in nb.indices_of(s).iter().zip(nb.sq_dists_of(s)) {
                let q = q as usize;
                if label[q] != -1 || d2 > td2 {
                    continue;
                }
                let cd2 = match params.compare {
                    ColorCompare::SeedPoint => f64::from(rgb_d2(rgb[s], rgb[q])),
                    ColorCompare::RegionMean => {
                        let m = sum.map(|v| v as f64 / cnt as f64);
                        (0..3)
                            .map(|c| (m[c] - f64::from(rgb[q][c])).powi(2))
                            .sum::<f64>()
                    }
                };
                if cd2 < tc2 {
                    label[q] = r;
                    order.push(q as u32);
                    for c in 0..3 {
                        sum[c] += u64::from(rgb[q][c]);
                    }
                    cnt += 1;
                }
            }
        }
    }
    let nreg = starts.len();
    starts.push(order.len());
    let size = |r: usize| starts[r + 1] - starts[r];
    let keep: Vec<bool> = (0..nreg).map(|r| size(r) >= params.min_size).collect();

    // Merge target of each small region: the kept region of the nearest kNN neighbour.
    let mut target: Vec<i32> = (0..nreg)
        .map(|r| if keep[r] { r as i32 } else { -1 })
        .collect();
    if params.small_regions == SmallRegionPolicy::MergeNearest {
        for r in (0..nreg).filter(|&r| !keep[r]) {
            let mut best: Option<(f64, u32)> = None;
            for &p in &order[starts[r]..starts[r + 1]] {
                let p = p as usize;
                for (&q, &d2) in nb.indices_of(p).iter().zip(nb.sq_dists_of(p)) {
                    let lq = label[q as usize];
                    if lq < 0 || !keep[lq as usize] {
                        continue;
                    }
                    if best.is_none_or(|(bd, bq)| (d2, q) < (bd, bq)) {
                        best = Some((d2, q));
                    }
                }
            }
            if let Some((_, q)) = best {
                target[r] = label[q as usize];
            }
        }
    }
    // Dense ids over kept regions, in seed order.
    let mut new_id = vec![-1i32; nreg];
    let mut next = 0;
    for r in 0..nreg {
        if keep[r] {
            new_id[r] = next;
            next += 1;
        }
    }
    let labels = label
        .iter()
        .map(|&l| {
            if l < 0 {
                -1
            } else {
                let t = target[l as usize];
                if t < 0 { -1 } else { new_id[t as usize] }
            }
        })
        .collect();
    Segmentation::from_labels(labels)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(pts: Vec<[f64; 3]>, cols: Vec<[u8; 3]>) -> PointCloud {
        PointCloud::from_rgb8(pts, &cols)
    }

    fn blob(centre: [f64; 3], n: usize) -> Vec<[f64; 3]> {
        // A small grid around `centre` with 2 mm spacing.
        (0..n)
            .map(|i| {
                [
                    centre[0] + (i % 5) as f64 * 0.002,
                    centre[1] + ((i / 5) % 5) as f64 * 0.002,
                    centre[2] + (i / 25) as f64 * 0.002,
                ]
            })
            .collect()
    }

    #[test]
    fn two_separated_blobs_of_distinct_colour_give_two_regions() {
        let mut pts = blob([0.0; 3], 100);
        pts.extend(blob([1.0, 0.0, 0.0], 100));
        let cols: Vec<[u8; 3]> = (0..200)
            .map(|i| {
                if i < 100 {
                    [200, 30, 30]
                } else {
                    [30, 200, 30]
                }
            })
            .collect();
        let c = cloud(pts, cols);
        let idx = NeighborIndex::from_cloud(&c).unwrap();
        let s = color_region_growing(&c, &idx, &Default::default()).unwrap();
        assert_eq!(s.num_segments(), 2);
        assert_eq!(s.clusters[0], (0..100).collect::<Vec<_>>());
        assert_eq!(s.clusters[1], (100..200).collect::<Vec<_>>());
    }

    #[test]
    fn colour_ramp_chains_but_region_mean_does_not() {
        // Per-neighbour step 10 < 20 chains into one region; the ends differ by 990 > T_c.
        let pts: Vec<[f64; 3]> = (0..100).map(|i| [i as f64 * 0.002, 0.0, 0.0]).collect();
        let cols: Vec<[u8; 3]> = (0..100)
            .map(|i| [(i * 2) as u8, 255 - (i * 2) as u8, 0])
            .collect();
        let c = cloud(pts, cols);
        let idx = NeighborIndex::from_cloud(&c).unwrap();
        let p = ColorRegionGrowingParams {
            k: 3,
            min_size: 1,
            ..Default::default()
        };
        assert_eq!(
            color_region_growing(&c, &idx, &p).unwrap().num_segments(),
            1
        );
        let p = ColorRegionGrowingParams {
            compare: ColorCompare::RegionMean,
            ..p
        };
        assert!(color_region_growing(&c, &idx, &p).unwrap().num_segments() > 1);
    }

    #[test]
    fn distance_threshold_cuts_and_small_regions_drop_or_merge() {
        // Same colour, a 5 cm gap: two regions with T_d = 1 cm (k large enough to reach over).
        let mut pts = blob([0.0; 3], 100);
        pts.extend(blob([0.05, 0.0, 0.0], 20));
        let c = cloud(pts, vec![[100, 100, 100]; 120]);
        let idx = NeighborIndex::from_cloud(&c).unwrap();
        let p = ColorRegionGrowingParams {
            k: 120,
            min_size: 1,
            ..Default::default()
        };
        assert_eq!(
            color_region_growing(&c, &idx, &p).unwrap().num_segments(),
            2
        );
        let p = ColorRegionGrowingParams {
            distance_threshold: f64::INFINITY,
            ..p
        };
        assert_eq!(
            color_region_growing(&c, &idx, &p).unwrap().num_segments(),
            1
        );
        let p = ColorRegionGrowingParams {
            k: 120,
            min_size: 50,
            ..Default::default()
        };
        let s = color_region_growing(&c, &idx, &p).unwrap();
        assert_eq!((s.num_segments(), s.num_unassigned()), (1, 20));
        // MergeNearest: the small blob's kNN lists (k = 120) reach the kept blob, so it joins it
        // (the distance cut applies to growth only).
        let p = ColorRegionGrowingParams {
            small_regions: SmallRegionPolicy::MergeNearest,
            ..p
        };
        let s = color_region_growing(&c, &idx, &p).unwrap();
        assert_eq!((s.num_segments(), s.num_unassigned()), (1, 0));
        assert_eq!(s.clusters[0].len(), 120);
    }
}
