//! Coverage after segmentation: every point a segmentation left out joins the segment nearest
//! to it **along the cloud's surface** (a geodesic, multi-source nearest-segment assignment).
//!
//! Region growing keeps colour-pure regions and drops the ones below its minimum size, which on
//! an orchard canopy leaves most leaf points in no segment (a leaf is 10–20 voxels of 5 mm). A
//! classifier then labels only the segmented points. [`absorb_unassigned`] closes the gap
//! without touching the segments themselves: the segmented points are the sources of a
//! Dijkstra search over the neighbour graph (an edge joins a point to each of its `k` nearest
//! neighbours closer than `step`), and each unassigned point takes the segment whose points
//! reach it by the shortest path, provided that path is at most `max_distance` long. Points
//! farther from every segment, or in a component without one, stay unassigned.
//!
//! An optional colour gate (`color_threshold`, u8 RGB distance) blocks an edge whose two ends
//! differ too much in colour, so a green leaf next to a red apple is not pulled into the apple
//! segment through one contact edge; it is then reached from a better-matching segment or left
//! out.
//!
//! The result is deterministic: the search order is (path length, point index), and ties between
//! segments at the same path length go to the first point settled.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::{Segmentation, check_index, colors_u8, rgb_d2};
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::search::{NeighborIndex, Search};

/// Parameters of [`absorb_unassigned`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AbsorbParams {
    /// Neighbours per point that form the graph's edges (the point itself included).
    pub k: usize,
    /// Longest edge, metres.
    pub step: f64,
    /// Longest path from a segment to a point it absorbs, metres.
    pub max_distance: f64,
    /// When set, an edge whose ends differ by at least this RGB distance (u8 units) is not used.
    pub color_threshold: Option<f64>,
}

impl Default for AbsorbParams {
    /// k 16, step 0.03 m (6 × the 5 mm voxel, so sparse scans stay connected), paths up to
    /// 0.3 m, no colour gate: the values that labelled the most tree points correctly on the
    /// demo scene and three held-out synthetic scenes (models/README.md; the colour gate at 80
    /// and shorter reaches measured worse).
    fn default() -> Self {
        AbsorbParams {
            k: 16,
            step: 0.03,
            max_distance: 0.3,
            color_threshold: None,
        }
    }
}

impl AbsorbParams {
    /// Checks the parameters (k ≥ 1, step > 0 and finite, max_distance ≥ 0, a colour threshold
    /// ≥ 0 and finite).
    pub fn validate(&self) -> Result<()> {
        if self.k == 0 {
            return Err(Error::InvalidParameter("absorption needs k >= 1".into()));
        }
        if !(self.step > 0.0 && self.step.is_finite()) {
            return Err(Error::InvalidParameter(format!(
                "absorption step must be finite and > 0, got {}",
                self.step
            )));
        }
        if self.max_distance.is_nan() || self.max_distance < 0.0 {
            return Err(Error::InvalidParameter(format!(
                "absorption distance must be >= 0, got {}",
                self.max_distance
            )));
        }
        if let Some(t) = self.color_threshold
            && !(t >= 0.0 && t.is_finite())
        {
            return Err(Error::InvalidParameter(format!(
                "absorption colour threshold must be finite and >= 0, got {t}"
            )));
        }
        Ok(())
    }
}

/// A queue entry: path length, point, segment. Ordered so that the max-heap pops the shortest
/// path first, then the smallest point index.
#[derive(PartialEq)]
struct Entry(f64, u32, i32);

impl Eq for Entry {}

impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .0
            .total_cmp(&self.0)
            .then(other.1.cmp(&self.1))
            .then(other.2.cmp(&self.2))
    }
}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Assigns the unassigned points of `seg` to their geodesically nearest segment (see the module
/// docs). Segment ids keep their meaning; segments only gain points. `index` must be built over
/// `cloud`, and `seg` must cover its points. The colour gate needs colours.
pub fn absorb_unassigned(
    cloud: &PointCloud,
    index: &NeighborIndex,
    seg: &Segmentation,
    params: &AbsorbParams,
) -> Result<Segmentation> {
    params.validate()?;
    check_index(cloud, index, "absorption")?;
    let n = cloud.len();
    if seg.labels.len() != n {
        return Err(Error::InvalidInput(format!(
            "absorption: {} segment labels for {n} points",
            seg.labels.len()
        )));
    }
    let rgb = match params.color_threshold {
        Some(_) => Some(colors_u8(cloud, "absorption with a colour gate")?),
        None => None,
    };
    let tc2 = params.color_threshold.map_or(f64::INFINITY, |t| t * t);
    let open: Vec<usize> = (0..n).filter(|&i| seg.labels[i] < 0).collect();
    if open.is_empty() || seg.clusters.is_empty() {
        return Ok(seg.clone());
    }
    // The neighbourhoods of the unassigned points only: they hold every edge the search uses
    // (an edge is followed in both directions).
    let queries: Vec<[f64; 3]> = open.iter().map(|&i| cloud.positions[i]).collect();
    let nb = index.neighborhoods(
        &queries,
        Search::Hybrid {
            radius: params.step,
            max_nn: params.k,
        },
    )?;
    let mut slot = vec![u32::MAX; n];
    for (s, &i) in open.iter().enumerate() {
        slot[i] = s as u32;
    }
    let ok_color = |a: usize, b: usize| match &rgb {
        Some(c) => f64::from(rgb_d2(c[a], c[b])) < tc2,
        None => true,
    };
    let mut label = seg.labels.clone();
    let mut dist = vec![f64::INFINITY; open.len()];
    let mut heap = BinaryHeap::new();
    // Sources: each unassigned point's segmented neighbours.
    for (s, &q) in open.iter().enumerate() {
        for (&p, &d2) in nb.indices_of(s).iter().zip(nb.sq_dists_of(s)) {
            let p = p as usize;
            let lp = seg.labels[p];
            if lp < 0 || !ok_color(p, q) {
                continue;
            }
            let d = d2.sqrt();
            if d <= params.max_distance && d < dist[s] {
                dist[s] = d;
                label[q] = lp;
            }
        }
        if label[q] >= 0 {
            heap.push(Entry(dist[s], q as u32, label[q]));
        }
    }
    // Reverse edges: an unassigned point u in the list of another unassigned point v can be
    // reached from v, and v from u.
    let mut rev: Vec<Vec<(u32, f64)>> = vec![Vec::new(); open.len()];
    for (s, &q) in open.iter().enumerate() {
        for (&p, &d2) in nb.indices_of(s).iter().zip(nb.sq_dists_of(s)) {
            let t = slot[p as usize];
            if t != u32::MAX && p as usize != q {
                rev[t as usize].push((s as u32, d2.sqrt()));
            }
        }
    }
    let mut done = vec![false; open.len()];
    while let Some(Entry(d, u, l)) = heap.pop() {
        let su = slot[u as usize] as usize;
        if done[su] || d > dist[su] || label[u as usize] != l {
            continue;
        }
        done[su] = true;
        let forward = nb
            .indices_of(su)
            .iter()
            .zip(nb.sq_dists_of(su))
            .map(|(&p, &d2)| (p, d2.sqrt()));
        let backward = rev[su].iter().map(|&(t, e)| (open[t as usize] as u32, e));
        for (v, e) in forward.chain(backward) {
            let sv = slot[v as usize];
            if sv == u32::MAX || done[sv as usize] || !ok_color(u as usize, v as usize) {
                continue;
            }
            let nd = d + e;
            let sv = sv as usize;
            if nd <= params.max_distance && nd < dist[sv] {
                dist[sv] = nd;
                label[v as usize] = l;
                heap.push(Entry(nd, v, l));
            }
        }
    }
    Segmentation::from_labels(label)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize, step: f64) -> Vec<[f64; 3]> {
        (0..n).map(|i| [i as f64 * step, 0.0, 0.0]).collect()
    }

    #[test]
    fn points_join_the_segment_nearest_along_the_surface() {
        // 0..10 segment 0, 30..40 segment 1, 10..30 unassigned, 5 mm apart.
        let c = PointCloud::from_positions(line(40, 0.005));
        let idx = NeighborIndex::from_cloud(&c).unwrap();
        let labels: Vec<i32> = (0..40)
            .map(|i| match i {
                0..10 => 0,
                30.. => 1,
                _ => -1,
            })
            .collect();
        let seg = Segmentation::from_labels(labels).unwrap();
        let p = AbsorbParams {
            max_distance: 1.0,
            ..Default::default()
        };
        let out = absorb_unassigned(&c, &idx, &seg, &p).unwrap();
        assert_eq!(out.num_unassigned(), 0);
        for i in 10..20 {
            assert_eq!(out.labels[i], 0, "point {i}");
        }
        for i in 20..30 {
            assert_eq!(out.labels[i], 1, "point {i}");
        }
        // The segments only gained points.
        for s in 0..2 {
            assert!(seg.clusters[s].iter().all(|i| out.clusters[s].contains(i)));
        }
    }

    #[test]
    fn path_length_and_gaps_limit_the_reach() {
        let mut pts = line(20, 0.005);
        pts.push([1.0, 0.0, 0.0]); // isolated
        let c = PointCloud::from_positions(pts);
        let idx = NeighborIndex::from_cloud(&c).unwrap();
        let labels: Vec<i32> = (0..21).map(|i| if i < 2 { 0 } else { -1 }).collect();
        let seg = Segmentation::from_labels(labels).unwrap();
        let p = AbsorbParams {
            max_distance: 0.0201,
            ..Default::default()
        };
        let out = absorb_unassigned(&c, &idx, &seg, &p).unwrap();
        // Point 1 is at 0.005; points up to 0.025 (index 5) are within 0.02 of it.
        assert_eq!(out.clusters[0], (0..6).collect::<Vec<_>>());
        assert_eq!(out.labels[20], -1);
    }

    #[test]
    fn colour_gate_blocks_edges_between_unlike_points() {
        let cols: Vec<[u8; 3]> = (0..10)
            .map(|i| if i < 5 { [200, 30, 30] } else { [30, 200, 30] })
            .collect();
        let c = PointCloud::from_rgb8(line(10, 0.005), &cols);
        let idx = NeighborIndex::from_cloud(&c).unwrap();
        let labels: Vec<i32> = (0..10).map(|i| if i == 0 { 0 } else { -1 }).collect();
        let seg = Segmentation::from_labels(labels).unwrap();
        let mut p = AbsorbParams {
            max_distance: 1.0,
            ..Default::default()
        };
        assert_eq!(
            absorb_unassigned(&c, &idx, &seg, &p)
                .unwrap()
                .num_unassigned(),
            0
        );
        p.color_threshold = Some(60.0);
        let out = absorb_unassigned(&c, &idx, &seg, &p).unwrap();
        assert_eq!(out.clusters[0], (0..5).collect::<Vec<_>>());
        assert!(out.labels[5..].iter().all(|&l| l == -1));
    }

    #[test]
    fn bad_parameters_and_mismatched_labels_are_errors() {
        let c = PointCloud::from_positions(line(5, 0.005));
        let idx = NeighborIndex::from_cloud(&c).unwrap();
        let seg = Segmentation::from_labels(vec![0, -1, -1, -1, -1]).unwrap();
        for p in [
            AbsorbParams {
                k: 0,
                ..Default::default()
            },
            AbsorbParams {
                step: 0.0,
                ..Default::default()
            },
            AbsorbParams {
                max_distance: f64::NAN,
                ..Default::default()
            },
        ] {
            assert!(absorb_unassigned(&c, &idx, &seg, &p).is_err());
        }
        let short = Segmentation::from_labels(vec![0, -1]).unwrap();
        assert!(absorb_unassigned(&c, &idx, &short, &AbsorbParams::default()).is_err());
        // The colour gate on a cloud without colours.
        let p = AbsorbParams {
            color_threshold: Some(10.0),
            ..Default::default()
        };
        assert!(absorb_unassigned(&c, &idx, &seg, &p).is_err());
    }
}
