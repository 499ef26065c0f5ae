//! Fragment groups for the recall pass's small-apple step (issue 7 item 5, recognition of the
//! apples more than 50 % occluded; item 2, "apples split across segments are merged").
//!
//! An apple seen through leaves returns its fruit-coloured points in patches: on the tuning
//! seeds 1000 and 2000 (8 scenes each, session 17, `fruits --diagnose`, `MISSFRAG` lines) 11 of
//! the 22 apples the model path missed had their recall candidate points in 12.5 mm fragments
//! of 1–17 points ([10, 10, 2], [9, 9, 3, 3], [16, 8], [5, 3, 3, 3, …]) that the small-apple
//! step's clusters (12.5 mm, at least 12 points, [`super::fruit_points::SmallParams`]) either
//! drop or fit one at a time, while at 25 mm most of them formed one nearly pure cluster
//! (20 of 21, 25 of 31, 26 of 46, 17 of 17 points). Clustering the whole small step at 25 mm
//! instead (session 14) lost apples whose fragments joined other points (396 → 395 / 378 →
//! 376 found, false positives 14 → 18 / 11 → 12, with the rules).
//!
//! This step leaves the small-apple step as it is and adds one round after it, on what that
//! step could not use: [`fragment_groups`] takes the candidate points the small step had
//! (`rest`), drops those of its clusters a sphere came from, joins the remaining 12.5 mm
//! fragments at a wider tolerance ([`FragmentParams::join`]) and keeps the joined clusters that
//! hold at least two fragments (a single fragment was the small step's to fit). The groups are
//! fitted and judged exactly as the small step's clusters ([`super::fruit_points`]: the
//! small-step settings, the front-facing and fixed-radius proposals, the verifier or the
//! rules), with their own inlier minimum ([`FragmentParams::min_inliers`]).

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::fruit::cluster_points;
use crate::search::{NeighborBuf, NeighborIndex, Search};
use crate::segment::EuclideanParams;

/// Settings of the fragment round ([`fragment_groups`], module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FragmentParams {
    /// The tolerance (metres) at which the fragments are joined: two fragments are one group
    /// when a point of one lies within it of a point of the other. Default 0.025.
    pub join: f64,
    /// Inlier minimum of a group's sphere (the small step asks 15). Default 12 (module docs).
    pub min_inliers: usize,
}

impl Default for FragmentParams {
    fn default() -> Self {
        FragmentParams {
            join: 0.025,
            min_inliers: 12,
        }
    }
}

impl FragmentParams {
    /// Checks the ranges: `join` finite and positive, `min_inliers` at least 5 (a sphere
    /// needs more than 4 points).
    pub fn validate(&self) -> Result<()> {
        if !(self.join.is_finite() && self.join > 0.0) || self.min_inliers < 5 {
            return Err(Error::InvalidParameter(format!(
                "recall fragments need a positive join and min_inliers >= 5, got {} and {}",
                self.join, self.min_inliers
            )));
        }
        Ok(())
    }
}

/// The fragment groups of the small-apple step (module docs): the points of `rest` (the small
/// step's candidate points, indices into `positions`) not in a cluster of `used` (the small
/// step's clusters a sphere came from), split into fragments at `tolerance` (the clusters'
/// tolerance, every size), joined at `params.join`; a joined cluster is kept when it has
/// between `min_points` and `max_points` points and holds at least two fragments. Each group
/// is returned sorted ascending, the groups in the order of their smallest index.
pub fn fragment_groups(
    positions: &[[f64; 3]],
    rest: &[usize],
    used: &[&[usize]],
    tolerance: f64,
    (min_points, max_points): (usize, usize),
    params: &FragmentParams,
) -> Result<Vec<Vec<usize>>> {
    params.validate()?;
    let mut taken: Vec<usize> = used.iter().flat_map(|c| c.iter().copied()).collect();
    taken.sort_unstable();
    let free: Vec<usize> = rest
        .iter()
        .copied()
        .filter(|i| taken.binary_search(i).is_err())
        .collect();
    if free.len() < min_points {
        return Ok(Vec::new());
    }
    let every = |tol: f64| EuclideanParams {
        tolerance: tol,
        min_size: 1,
        max_size: usize::MAX,
    };
    // Which fragment every free point lies in.
    let fragments = cluster_points(positions, &free, &every(tolerance))?;
    let mut fragment_of: Vec<(usize, usize)> = fragments
        .iter()
        .enumerate()
        .flat_map(|(k, f)| f.iter().map(move |&i| (i, k)))
        .collect();
    fragment_of.sort_unstable();
    let frag = |i: usize| {
        fragment_of
            .binary_search_by_key(&i, |&(j, _)| j)
            .ok()
            .map(|p| fragment_of[p].1)
    };
    // The join, on the fragments of at most `max_points` points alone: a joined cluster
    // holding a larger fragment is larger than `max_points` and dropped, and so is every
    // cluster of the small fragments within the join tolerance of a large fragment's point
    // (it belongs to the same joined cluster); any other cluster of the small fragments is a
    // joined cluster of all the free points as it stands. The result is that of joining every
    // free point, at a fraction of the cost (most free points lie in large fragments).
    let join = params.join.max(tolerance);
    let cap = max_points.max(min_points);
    let (small, large): (Vec<&Vec<usize>>, Vec<&Vec<usize>>) =
        fragments.iter().partition(|f| f.len() <= cap);
    let small_pts: Vec<usize> = small.iter().flat_map(|f| f.iter().copied()).collect();
    let large_index = if large.is_empty() {
        None
    } else {
        let pts: Vec<[f64; 3]> = large
            .iter()
            .flat_map(|f| f.iter().map(|&i| positions[i]))
            .collect();
        Some(NeighborIndex::from_cloud(&PointCloud::from_positions(pts))?)
    };
    let mut buf = NeighborBuf::new();
    let mut near_large = |g: &[usize]| {
        large_index.as_ref().is_some_and(|ix| {
            g.iter().any(|&i| {
                ix.search_unsorted_into(&positions[i], Search::Radius(join), &mut buf);
                !buf.indices.is_empty()
            })
        })
    };
    let joined = cluster_points(positions, &small_pts, &every(join))?;
    let mut groups: Vec<Vec<usize>> = joined
        .into_iter()
        .filter(|g| (min_points..=cap).contains(&g.len()))
        .filter(|g| {
            let first = g.first().and_then(|&i| frag(i));
            g.iter().any(|&i| frag(i) != first)
        })
        .filter(|g| !near_large(g))
        .map(|mut g| {
            g.sort_unstable();
            g
        })
        .collect();
    groups.sort_by_key(|g| g.first().copied());
    Ok(groups)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` points on a line along x from `x0`, `step` apart, at y = `y`.
    fn line(x0: f64, y: f64, n: usize, step: f64) -> Vec<[f64; 3]> {
        (0..n).map(|k| [x0 + k as f64 * step, y, 1.0]).collect()
    }

    #[test]
    fn two_fragments_close_together_form_one_group() {
        // Two 8-point fragments 20 mm apart (more than 12.5, less than 25 mm), and a third
        // fragment 200 mm away.
        let mut pts = line(0.0, 0.0, 8, 0.005);
        pts.extend(line(0.055, 0.0, 8, 0.005));
        pts.extend(line(0.4, 0.0, 8, 0.005));
        let rest: Vec<usize> = (0..pts.len()).collect();
        let g = fragment_groups(
            &pts,
            &rest,
            &[],
            0.0125,
            (12, 120),
            &FragmentParams::default(),
        )
        .unwrap();
        assert_eq!(g, vec![(0..16).collect::<Vec<usize>>()]);
    }

    #[test]
    fn a_single_fragment_is_not_a_group() {
        // One 20-point fragment: the small step's to fit, not a group.
        let pts = line(0.0, 0.0, 20, 0.005);
        let rest: Vec<usize> = (0..20).collect();
        let g = fragment_groups(
            &pts,
            &rest,
            &[],
            0.0125,
            (12, 120),
            &FragmentParams::default(),
        )
        .unwrap();
        assert!(g.is_empty());
    }

    #[test]
    fn used_clusters_and_size_bounds_are_respected() {
        let mut pts = line(0.0, 0.0, 8, 0.005);
        pts.extend(line(0.055, 0.0, 8, 0.005));
        let rest: Vec<usize> = (0..16).collect();
        // The second fragment was a cluster a sphere came from: what is left is one fragment.
        let used: Vec<usize> = (8..16).collect();
        let g = fragment_groups(
            &pts,
            &rest,
            &[&used],
            0.0125,
            (5, 120),
            &FragmentParams::default(),
        )
        .unwrap();
        assert!(g.is_empty());
        // Too large a group for the bounds.
        let g = fragment_groups(
            &pts,
            &rest,
            &[],
            0.0125,
            (5, 15),
            &FragmentParams::default(),
        )
        .unwrap();
        assert!(g.is_empty());
        // A join tolerance below the gap keeps them apart.
        let g = fragment_groups(
            &pts,
            &rest,
            &[],
            0.0125,
            (5, 120),
            &FragmentParams {
                join: 0.015,
                ..FragmentParams::default()
            },
        )
        .unwrap();
        assert!(g.is_empty());
    }

    #[test]
    fn fragments_joined_through_a_large_one_are_dropped() {
        // Two 8-point fragments 20 mm either side of a 40-point fragment: all three join into
        // one 56-point cluster, above a 50-point maximum, so nothing is a group, although the
        // two small ones alone lie 60 mm apart.
        let mut pts = line(0.0, 0.0, 8, 0.005);
        pts.extend(line(0.055, 0.0, 40, 0.005));
        pts.extend(line(0.27, 0.0, 8, 0.005));
        let rest: Vec<usize> = (0..pts.len()).collect();
        let params = FragmentParams::default();
        let g = fragment_groups(&pts, &rest, &[], 0.0125, (5, 50), &params).unwrap();
        assert!(g.is_empty(), "{g:?}");
        // With the large fragment far away, the two small ones (20 mm apart) form a group.
        let mut pts = line(0.0, 0.0, 8, 0.005);
        pts.extend(line(0.055, 0.0, 8, 0.005));
        pts.extend(line(1.0, 0.0, 40, 0.005));
        let g = fragment_groups(&pts, &rest, &[], 0.0125, (5, 50), &params).unwrap();
        assert_eq!(g, vec![(0..16).collect::<Vec<usize>>()]);
    }

    #[test]
    fn invalid_settings_are_errors() {
        let p = FragmentParams {
            join: 0.0,
            ..FragmentParams::default()
        };
        assert!(fragment_groups(&[], &[], &[], 0.0125, (12, 120), &p).is_err());
        let p = FragmentParams {
            min_inliers: 4,
            ..FragmentParams::default()
        };
        assert!(p.validate().is_err());
    }
}
