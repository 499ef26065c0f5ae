//! The apple's axis from the wood it hangs from: a cue for the spheroid refit's axis
//! ([`super::SpheroidParams::up`] and its prior), which the shape of a partial, noisy view
//! cannot give (README "Known shortcomings": an axis search from the shape alone followed the
//! noise).
//!
//! An apple hangs on a short stalk from a spur on the underside of a branch or twig, so its
//! stalk end points at the wood just above it. Among the scan's woody points (the caller's
//! choice: the classifier's branch points, or the ground truth's in an experiment), those
//! within `reach` of the fruit's surface and within `max_tilt` of gravity's "up" as seen from
//! its centre are the candidates; the nearest one and the woody points within `patch` of it
//! are the wood the fruit hangs from, and the direction from the centre to their mean is the
//! cue. Leaves and other fruit must not be given as wood: they surround apples on every side.

use crate::error::Result;
use crate::search::{NeighborBuf, NeighborIndex, Search};

/// Settings of the wood cue ([`WoodIndex::stalk_direction`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WoodCueParams {
    /// How far beyond the fruit's radius the wood may lie (m). Default 0.10 (the generator
    /// hangs an apple's centre 15–35 mm plus its radius below its spur; apples of a cluster
    /// hang further from it).
    pub reach: f64,
    /// Largest angle between "up" and the direction from the centre to a woody point (rad).
    /// Default 1.3 (74°).
    pub max_tilt: f64,
    /// The woody points within this distance of the nearest one form the patch whose mean
    /// gives the direction (m). Default 0.01.
    pub patch: f64,
    /// Fewest points in that patch; fewer, and there is no cue. Default 2 (a twig at 1–2 m is
    /// one to three pixels wide).
    pub min_points: usize,
    /// Standard deviation of the axis prior about the cue when one is found (rad); without
    /// a cue the spheroid keeps its own settings. Default 0.5.
    pub prior_sd: f64,
}

impl Default for WoodCueParams {
    fn default() -> Self {
        WoodCueParams {
            reach: 0.10,
            max_tilt: 1.3,
            patch: 0.01,
            min_points: 2,
            prior_sd: 0.5,
        }
    }
}

/// A neighbour index over a scan's woody points, queried once per fruit.
pub struct WoodIndex {
    points: Vec<[f64; 3]>,
    index: Option<NeighborIndex>,
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn unit(v: [f64; 3]) -> Option<[f64; 3]> {
    let n = dot(v, v).sqrt();
    (n > 1e-12 && n.is_finite()).then(|| [v[0] / n, v[1] / n, v[2] / n])
}

impl WoodIndex {
    /// Indexes `points[wood]` (indices outside `points` and non-finite points are skipped).
    pub fn new(points: &[[f64; 3]], wood: &[usize]) -> Result<WoodIndex> {
        let pts: Vec<[f64; 3]> = wood
            .iter()
            .filter_map(|&i| points.get(i))
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .copied()
            .collect();
        let index = if pts.is_empty() {
            None
        } else {
            Some(NeighborIndex::new(&pts)?)
        };
        Ok(WoodIndex { points: pts, index })
    }

    /// Number of woody points indexed.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether no woody point is indexed.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The unit direction from a fruit's `centre` (radius `radius`) to the wood it hangs
    /// from, given gravity's `up` in the same frame ([`stalk_direction`] over the indexed
    /// points within `radius + params.reach`).
    pub fn stalk_direction(
        &self,
        centre: [f64; 3],
        radius: f64,
        up: [f64; 3],
        params: &WoodCueParams,
    ) -> Option<[f64; 3]> {
        let index = self.index.as_ref()?;
        if !(radius.is_finite() && centre.iter().all(|v| v.is_finite())) {
            return None;
        }
        let mut buf = NeighborBuf::new();
        index.search_unsorted_into(&centre, Search::Radius(radius + params.reach), &mut buf);
        stalk_direction(&self.points, &buf.indices, centre, radius, up, params)
    }
}

/// The unit direction from a fruit's `centre` (radius `radius`) to the wood it hangs from,
/// given gravity's `up` in the same frame (see the module documentation), among the woody
/// points `points[near]` (any superset of those within `radius + params.reach` of the centre;
/// the others are ignored), or `None` when no woody patch of `params.min_points` lies above it
/// within reach.
pub fn stalk_direction(
    points: &[[f64; 3]],
    near: &[usize],
    centre: [f64; 3],
    radius: f64,
    up: [f64; 3],
    params: &WoodCueParams,
) -> Option<[f64; 3]> {
    let up = unit(up)?;
    if !(radius > 0.0 && radius.is_finite() && centre.iter().all(|v| v.is_finite())) {
        return None;
    }
    let cos_tilt = params.max_tilt.cos();
    let reach = radius + params.reach;
    let above: Vec<(usize, f64)> = near
        .iter()
        .filter_map(|&i| {
            let v = sub(*points.get(i)?, centre);
            let d = dot(v, v).sqrt();
            (d > 0.5 * radius && d <= reach && dot(v, up) >= cos_tilt * d).then_some((i, d))
        })
        .collect();
    let &(nearest, _) = above.iter().min_by(|a, b| a.1.total_cmp(&b.1))?;
    let p0 = points[nearest];
    let p2 = params.patch * params.patch;
    let mut sum = [0.0; 3];
    let mut n = 0usize;
    for &(i, _) in &above {
        let p = points[i];
        let d = sub(p, p0);
        if dot(d, d) <= p2 {
            sum = [sum[0] + p[0], sum[1] + p[1], sum[2] + p[2]];
            n += 1;
        }
    }
    if n < params.min_points.max(1) {
        return None;
    }
    let k = 1.0 / n as f64;
    unit(sub([sum[0] * k, sum[1] * k, sum[2] * k], centre))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn angle(a: [f64; 3], b: [f64; 3]) -> f64 {
        dot(a, b).clamp(-1.0, 1.0).acos()
    }

    /// Points along a twig (a line, 1 mm apart) from `a` to `b`.
    fn twig(a: [f64; 3], b: [f64; 3]) -> Vec<[f64; 3]> {
        let d = sub(b, a);
        let n = (dot(d, d).sqrt() / 0.001) as usize;
        (0..=n)
            .map(|k| {
                let t = k as f64 / n as f64;
                [a[0] + t * d[0], a[1] + t * d[1], a[2] + t * d[2]]
            })
            .collect()
    }

    /// A fruit hanging below a horizontal twig, seen with the sensor's y down: the cue points
    /// from the centre to the twig right above it; wood below the fruit, beside it beyond the
    /// tilt bound, or out of reach gives no cue, and neither does a patch of too few points.
    #[test]
    fn finds_the_twig_above_and_nothing_else() {
        let c = [0.02, 0.1, 1.3];
        let r = 0.042;
        let up = [0.0, -1.0, 0.0];
        let params = WoodCueParams::default();
        // The spur 30 mm above the top of the fruit, slightly behind it, the twig along x.
        let spur = [c[0], c[1] - r - 0.03, c[2] + 0.005];
        let wood = twig(
            [spur[0] - 0.1, spur[1], spur[2]],
            [spur[0] + 0.1, spur[1], spur[2]],
        );
        let idx: Vec<usize> = (0..wood.len()).collect();
        let index = WoodIndex::new(&wood, &idx).unwrap();
        let d = index.stalk_direction(c, r, up, &params).unwrap();
        let want = unit(sub(spur, c)).unwrap();
        assert!(angle(d, want) < 0.02, "cue {d:?}, spur at {want:?}");
        // The same through the free function on a superset of the points.
        let d2 = stalk_direction(&wood, &idx, c, r, up, &params).unwrap();
        assert!(angle(d, d2) < 1e-6);
        // Gravity the other way: the twig is now below the fruit.
        assert!(
            index
                .stalk_direction(c, r, [0.0, 1.0, 0.0], &params)
                .is_none()
        );
        // A twig level with the centre, beside the fruit (90° from up).
        let side = twig(
            [c[0] + r + 0.02, c[1], c[2] - 0.05],
            [c[0] + r + 0.02, c[1], c[2] + 0.05],
        );
        let sidx: Vec<usize> = (0..side.len()).collect();
        assert!(stalk_direction(&side, &sidx, c, r, up, &params).is_none());
        // Out of reach: 150 mm above the top.
        let far: Vec<[f64; 3]> = wood.iter().map(|p| [p[0], p[1] - 0.12, p[2]]).collect();
        assert!(stalk_direction(&far, &idx, c, r, up, &params).is_none());
        // A single woody point is not a patch.
        let lone = [[spur[0], spur[1], spur[2]]];
        assert!(stalk_direction(&lone, &[0], c, r, up, &params).is_none());
        // Invalid input gives no cue.
        assert!(stalk_direction(&wood, &idx, c, 0.0, up, &params).is_none());
        assert!(stalk_direction(&wood, &idx, c, r, [0.0; 3], &params).is_none());
        assert!(WoodIndex::new(&wood, &[]).unwrap().is_empty());
    }
}
