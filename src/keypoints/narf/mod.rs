//! NARF keypoints on a range image, as PCL 1.13's `NarfKeypoint` with a
//! `RangeImageBorderExtractor` (ALGORITHMS.md §4.1; Steder et al. 2011).
//!
//! This is the detector compared with PCL on the `b_narf` oracle; segments use the point-based
//! [`super::narf_like`] detector instead. The stages:
//!
//! 1. [`RangeImage`]: a planar (pinhole) range image from a depth image
//!    ([`RangeImage::from_depth`], PCL `setDepthImage`) or from points
//!    ([`RangeImage::from_points`], z-buffer projection).
//! 2. [`border::extract`]: obstacle / shadow / veil borders and surface-change scores
//!    ([`border::extract_with_floor`] skips the scores that NARF would ignore).
//! 3. [`interest`]: the interest value of every pixel. We compute PCL's *complete* interest
//!    image (`calculate_sparse_interest_image = false`); PCL's default sparse variant is a speed
//!    heuristic with nearly the same values. Pixels whose interest provably stays below the
//!    threshold are skipped with an exact upper bound, which is where the speed comes from.
//! 4. Selection: interest ≥ `min_interest_value`, no strictly larger 8-neighbour, then greedy
//!    acceptance by decreasing interest with a minimum 3-D distance of
//!    `min_distance_between_interest_points · support_size`.
//!
//! Computation is in f32, as PCL's. The result is a list of pixel indices (v·width + u),
//! ascending, as PCL's `compute` returns them.

pub mod border;
pub mod interest;
mod range_image;

pub use border::BorderParams;
pub use interest::InterestMode;
pub use range_image::{PinholeIntrinsics, RangeImage};

use crate::error::{Error, Result};

/// `NarfKeypoint` parameters (PCL defaults, except `support_size`, which PCL leaves unset).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NarfParams {
    /// Support size in metres (a diameter; the search radius is half of it). Project default
    /// 0.04 m; the PCL tutorial uses 0.2 m.
    pub support_size: f32,
    /// Minimum interest value of a keypoint (0.45).
    pub min_interest_value: f32,
    /// Surface-change scores below this are ignored (0.2).
    pub min_surface_change_score: f32,
    /// Optimal distance to a high surface change, fraction of the search radius (0.25).
    pub optimal_distance_to_high_surface_change: f32,
    /// Minimum distance between keypoints, fraction of the support size (0.25).
    pub min_distance_between_interest_points: f32,
    /// Cap on the number of keypoints (`None` = PCL's −1, unlimited).
    pub max_keypoints: Option<usize>,
    /// Suppress pixels with a strictly larger 8-neighbour (true).
    pub do_non_maximum_suppression: bool,
    /// Which pixels count for the interest value: [`InterestMode::Ball`] (default, fast) or
    /// PCL's connected [`InterestMode::Complete`] region.
    pub interest_mode: InterestMode,
    /// Border extractor parameters.
    pub border: BorderParams,
}

impl Default for NarfParams {
    fn default() -> Self {
        NarfParams {
            support_size: 0.04,
            min_interest_value: 0.45,
            min_surface_change_score: 0.2,
            optimal_distance_to_high_surface_change: 0.25,
            min_distance_between_interest_points: 0.25,
            max_keypoints: None,
            do_non_maximum_suppression: true,
            interest_mode: InterestMode::Ball,
            border: BorderParams::default(),
        }
    }
}

impl NarfParams {
    fn validate(&self) -> Result<()> {
        let pos = |name: &str, v: f32| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidParameter(format!(
                    "NARF: {name} must be finite and > 0, got {v}"
                )))
            }
        };
        pos("support_size", self.support_size)?;
        pos(
            "optimal_distance_to_high_surface_change",
            self.optimal_distance_to_high_surface_change,
        )?;
        for (name, v) in [
            ("min_interest_value", self.min_interest_value),
            ("min_surface_change_score", self.min_surface_change_score),
            (
                "min_distance_between_interest_points",
                self.min_distance_between_interest_points,
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::InvalidParameter(format!(
                    "NARF: {name} must be finite and >= 0, got {v}"
                )));
            }
        }
        let b = &self.border;
        if b.pixel_radius_borders < 1
            || b.pixel_radius_plane_extraction < 1
            || b.pixel_radius_border_direction < 0
            || b.pixel_radius_principal_curvature < 1
        {
            return Err(Error::InvalidParameter(format!(
                "NARF: border pixel radii must be >= 1, got {b:?}"
            )));
        }
        Ok(())
    }
}

/// NARF keypoints of a range image: pixel indices (v·width + u), ascending.
pub fn narf_keypoints(image: &RangeImage, params: &NarfParams) -> Result<Vec<usize>> {
    params.validate()?;
    if image.is_empty() {
        return Ok(Vec::new());
    }
    let borders =
        border::extract_with_floor(image, &params.border, params.min_surface_change_score);
    let interest = interest::interest_image(image, &borders, params);
    Ok(select(image, &interest, params))
}

/// Selection (§4.1.4): threshold, 8-neighbour non-maximum suppression, greedy minimum distance.
pub fn select(image: &RangeImage, interest: &[f32], params: &NarfParams) -> Vec<usize> {
    let (w, h) = (image.width() as i64, image.height() as i64);
    let mut cand: Vec<usize> = Vec::new();
    for i in 0..image.len() {
        let v = interest[i];
        if !image.is_valid(i) || v < params.min_interest_value {
            continue;
        }
        let (x, y) = ((i as i64) % w, (i as i64) / w);
        let mut is_max = true;
        if params.do_non_maximum_suppression {
            'n: for y2 in y - 1..=y + 1 {
                for x2 in x - 1..=x + 1 {
                    if x2 < 0 || y2 < 0 || x2 >= w || y2 >= h {
                        continue;
                    }
                    if interest[(y2 * w + x2) as usize] > v {
                        is_max = false;
                        break 'n;
                    }
                }
            }
        }
        if is_max {
            cand.push(i);
        }
    }
    cand.sort_by(|&a, &b| interest[b].total_cmp(&interest[a]).then(a.cmp(&b)));
    let min_d2 = (params.min_distance_between_interest_points * params.support_size).powi(2);
    let mut accepted: Vec<usize> = Vec::new();
    for c in cand {
        if params.max_keypoints.is_some_and(|m| accepted.len() >= m) {
            break;
        }
        let p = image.point(c);
        let close = accepted.iter().any(|&a| {
            let q = image.point(a);
            let (dx, dy, dz) = (p[0] - q[0], p[1] - q[1], p[2] - q[2]);
            dx * dx + dy * dy + dz * dz < min_d2
        });
        if !close {
            accepted.push(c);
        }
    }
    accepted.sort_unstable();
    accepted
}
