//! Segmentation (ALGORITHMS.md §3): split a coloured cloud into regions that later stages
//! classify (apple / branch / leaf) or fit spheres to.
//!
//! Four algorithms, each a params struct with `Default` (Appendix A) and a function returning a
//! [`Segmentation`]:
//!
//! - [`region_growing_rgb`]: PCL `RegionGrowingRGB` reproduced exactly (§3.1): point-colour
//!   growth over kNN lists, segment colour merge, small-region merge, cluster-size filter.
//! - [`color_region_growing`]: the simplified RGB region growing of seed 002 (§3.2): BFS with a
//!   colour-difference and a Euclidean-distance threshold over kNN neighbours.
//! - [`color_threshold`]: R−G thresholding with an automatic Otsu threshold (§3.3, seed 001).
//! - [`euclidean`]: PCL Euclidean cluster extraction (§3.4).
//!
//! Every algorithm that needs neighbours takes a [`crate::search::NeighborIndex`] built once by
//! the caller over the same cloud, so a pipeline shares one k-d tree. [`score`] compares a
//! segmentation with ground-truth instances (purity, over- and under-segmentation) and two
//! partitions with each other (agreement after one-to-one matching).

pub mod absorb;
pub mod color_region_growing;
pub mod color_threshold;
pub mod euclidean;
pub mod region_growing_rgb;
pub mod score;

pub use absorb::{AbsorbParams, absorb_unassigned};
pub use color_region_growing::{
    ColorCompare, ColorRegionGrowingParams, SmallRegionPolicy, color_region_growing,
};
pub use color_threshold::{
    ColorThresholdParams, ColorThresholdResult, RgMeasure, ThresholdMode, color_threshold, otsu,
};
pub use euclidean::{EuclideanParams, euclidean_clusters};
pub use region_growing_rgb::{RegionGrowingRgbParams, RegionGrowingRgbResult, region_growing_rgb};
pub use score::{
    InstanceScore, PartitionAgreement, ScoreParams, partition_agreement, score_instances,
};

use crate::cloud::{PointCloud, color_to_u8};
use crate::error::{Error, Result};

/// A partition of (part of) a cloud into segments.
///
/// `labels[i]` is the segment of point `i` (`-1` = in no segment) and `clusters[s]` lists the
/// points of segment `s` in ascending order; the two views always agree. Segment ids are dense
/// (`0..clusters.len()`); what their order means is stated by each algorithm.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Segmentation {
    /// Segment per point, `-1` for none.
    pub labels: Vec<i32>,
    /// Point indices of each segment, ascending.
    pub clusters: Vec<Vec<usize>>,
}

impl Segmentation {
    /// Builds both views from per-point labels (`-1` or any negative = none). Label values are
    /// kept as segment ids, so they must be dense: every id in `0..=max` must occur.
    pub fn from_labels(labels: Vec<i32>) -> Result<Self> {
        let n_clusters = labels.iter().copied().max().map_or(0, |m| (m + 1).max(0)) as usize;
        let mut clusters = vec![Vec::new(); n_clusters];
        let mut labels = labels;
        for (i, l) in labels.iter_mut().enumerate() {
            if *l < 0 {
                *l = -1;
            } else {
                clusters[*l as usize].push(i);
            }
        }
        if let Some(s) = clusters.iter().position(Vec::is_empty) {
            return Err(Error::InvalidInput(format!(
                "segment labels are not dense: id {s} has no point"
            )));
        }
        Ok(Segmentation { labels, clusters })
    }

    /// Builds both views from clusters over `n` points. Clusters must be disjoint and in range;
    /// their indices are sorted.
    pub fn from_clusters(n: usize, clusters: Vec<Vec<usize>>) -> Result<Self> {
        let mut labels = vec![-1i32; n];
        let mut clusters = clusters;
        for (s, c) in clusters.iter_mut().enumerate() {
            c.sort_unstable();
            for &i in c.iter() {
                match labels.get_mut(i) {
                    Some(l) if *l == -1 => *l = s as i32,
                    Some(_) => {
                        return Err(Error::InvalidInput(format!("point {i} is in two clusters")));
                    }
                    None => {
                        return Err(Error::InvalidInput(format!(
                            "cluster index {i} out of range for {n} points"
                        )));
                    }
                }
            }
        }
        Ok(Segmentation { labels, clusters })
    }

    /// Number of segments.
    pub fn num_segments(&self) -> usize {
        self.clusters.len()
    }

    /// Number of points in no segment.
    pub fn num_unassigned(&self) -> usize {
        self.labels.iter().filter(|&&l| l < 0).count()
    }

    /// Segment sizes, largest first.
    pub fn sizes_desc(&self) -> Vec<usize> {
        let mut s: Vec<usize> = self.clusters.iter().map(Vec::len).collect();
        s.sort_unstable_by(|a, b| b.cmp(a));
        s
    }

    /// Renumbers segments by size, largest first (ties by smallest first index), as PCL's
    /// Euclidean extraction orders its output.
    pub fn sort_by_size_desc(&mut self) {
        let mut order: Vec<usize> = (0..self.clusters.len()).collect();
        order.sort_by(|&a, &b| {
            let (ca, cb) = (&self.clusters[a], &self.clusters[b]);
            cb.len().cmp(&ca.len()).then(ca.first().cmp(&cb.first()))
        });
        let mut old = std::mem::take(&mut self.clusters);
        self.clusters = order.iter().map(|&s| std::mem::take(&mut old[s])).collect();
        for (s, c) in self.clusters.iter().enumerate() {
            for &i in c {
                self.labels[i] = s as i32;
            }
        }
    }

    /// A distinct, deterministic display colour for segment `s` (golden-ratio hue walk at full
    /// saturation); unassigned points are drawn grey by the CLI.
    pub fn segment_color(s: usize) -> [f64; 3] {
        let h = (s as f64 * 0.618_033_988_749_895 + 0.1).fract() * 6.0;
        // Alternate value levels so neighbouring ids differ in brightness as well as hue.
        let v = [1.0, 0.75, 0.55][s % 3];
        let sat = [0.9, 1.0, 0.7][(s / 3) % 3];
        let c = v * sat;
        let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
        let m = v - c;
        let (r, g, b) = match h as u32 {
            0 => (c, x, 0.0),
            1 => (x, c, 0.0),
            2 => (0.0, c, x),
            3 => (0.0, x, c),
            4 => (x, 0.0, c),
            _ => (c, 0.0, x),
        };
        [r + m, g + m, b + m]
    }
}

/// The cloud's colours as u8 RGB (`round(clamp(c,0,1)·255)`, exact for colours read from u8
/// files). Errors when the cloud has no colours: every colour segmentation needs them.
pub fn colors_u8(cloud: &PointCloud, what: &str) -> Result<Vec<[u8; 3]>> {
    let colors = cloud.colors.as_ref().ok_or_else(|| {
        Error::InvalidInput(format!("{what} needs colours, but the cloud has none"))
    })?;
    if colors.len() != cloud.len() {
        return Err(Error::InvalidInput(format!(
            "{what}: {} colours for {} points",
            colors.len(),
            cloud.len()
        )));
    }
    Ok(colors
        .iter()
        .map(|c| [color_to_u8(c[0]), color_to_u8(c[1]), color_to_u8(c[2])])
        .collect())
}

/// Squared RGB distance on u8 values, in integers.
#[inline]
pub(crate) fn rgb_d2(a: [u8; 3], b: [u8; 3]) -> u32 {
    let d = |x: u8, y: u8| {
        let t = i32::from(x) - i32::from(y);
        (t * t) as u32
    };
    d(a[0], b[0]) + d(a[1], b[1]) + d(a[2], b[2])
}

/// Checks that an index was built over this cloud.
pub(crate) fn check_index(
    cloud: &PointCloud,
    index: &crate::search::NeighborIndex,
    what: &str,
) -> Result<()> {
    if index.len() != cloud.len() {
        return Err(Error::InvalidInput(format!(
            "{what}: the neighbour index holds {} points but the cloud {}",
            index.len(),
            cloud.len()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_and_clusters_agree() {
        let s = Segmentation::from_labels(vec![1, -1, 0, 1, -5]).unwrap();
        assert_eq!(s.clusters, vec![vec![2], vec![0, 3]]);
        assert_eq!(s.labels, vec![1, -1, 0, 1, -1]);
        assert_eq!(s.num_unassigned(), 2);
        let t = Segmentation::from_clusters(5, vec![vec![2], vec![3, 0]]).unwrap();
        assert_eq!(s, t);
        assert!(Segmentation::from_labels(vec![0, 2]).is_err());
        assert!(Segmentation::from_clusters(2, vec![vec![0], vec![0]]).is_err());
        assert!(Segmentation::from_clusters(2, vec![vec![2]]).is_err());
    }

    #[test]
    fn sort_by_size_renumbers_consistently() {
        let mut s = Segmentation::from_labels(vec![0, 1, 1, 2, 2, 2]).unwrap();
        s.sort_by_size_desc();
        assert_eq!(s.sizes_desc(), vec![3, 2, 1]);
        assert_eq!(s.labels, vec![2, 1, 1, 0, 0, 0]);
        assert_eq!(s.clusters[0], vec![3, 4, 5]);
    }

    #[test]
    fn segment_colours_are_distinct_for_many_ids() {
        let cols: Vec<[u8; 3]> = (0..200)
            .map(|s| Segmentation::segment_color(s).map(color_to_u8))
            .collect();
        let mut u = cols.clone();
        u.sort_unstable();
        u.dedup();
        assert_eq!(u.len(), cols.len());
    }
}
