//! Keypoints of a segment (ALGORITHMS.md §4): the few points per segment at which descriptors
//! are computed, since a descriptor at every point is redundant.
//!
//! [`segment_keypoints`] picks them for one segment and [`segments_keypoints`] for many, in
//! parallel. Every detector works on the segment's own points only (neighbours never cross into
//! another segment) and returns indices into the full cloud, ascending. The methods
//! ([`KeypointMethod`]):
//!
//! - [`KeypointMethod::NarfLike`] (default): the point-based NARF-like detector of §4.2 option B
//!   ([`narf_like`]): borders by the largest angular gap, surface change from the normal
//!   covariance, the NARF interest value, non-maximum suppression and a minimum distance.
//! - [`KeypointMethod::Iss`]: intrinsic shape signatures with Open3D's conventions ([`iss`]).
//! - [`KeypointMethod::Uniform`]: PCL `UniformSampling` ([`sampling::uniform_sampling`]).
//! - [`KeypointMethod::All`]: every point of the segment.
//!
//! When a detector finds fewer than `min_keypoints` points, the fallback of §4.4
//! ([`fallback`]) adds the point closest to the centroid and then farthest points, and the result
//! is marked `fallback = true`. A non-empty segment never gets an empty keypoint set.
//!
//! **Normals.** NARF-like needs normals. When the cloud carries them (from
//! [`crate::normals`]) they are used as they are; when it has none, normals are estimated on the
//! segment alone with [`crate::normals::NormalParams::default`] (Hybrid(0.015 m, 30), oriented
//! toward the cloud's viewpoint or the origin). ISS, uniform sampling and `All` use positions only.
//!
//! The NARF detector on a range image (§4.1), used to compare with PCL, is [`narf`].

pub mod fallback;
pub mod iss;
pub mod narf;
pub mod narf_like;
pub mod sampling;

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Which detector [`segment_keypoints`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum KeypointMethod {
    /// Point-based NARF-like detector (ALGORITHMS.md §4.2 option B), the project default.
    #[default]
    NarfLike,
    /// Intrinsic shape signatures (§4.3), Open3D conventions.
    Iss,
    /// PCL `UniformSampling` with radius `uniform_radius` (§4.3).
    Uniform,
    /// Every point of the segment.
    All,
}

/// Parameters of the keypoint stage; defaults follow ALGORITHMS.md Appendix A (voxel 5 mm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct KeypointParams {
    /// Detector.
    pub method: KeypointMethod,
    /// NARF support size in metres: a *diameter*; the interest neighbourhood has radius
    /// `support_size / 2`. Default 0.04 m (apples are 75–85 mm across).
    pub support_size: f64,
    /// K_min: segments with fewer keypoints get the fallback of §4.4. Default 3.
    pub min_keypoints: usize,
    /// Cap on the keypoints per segment (the strongest are kept for NARF-like and ISS; for
    /// uniform sampling and `All` the first in output order). `None` = no cap.
    pub max_keypoints: Option<usize>,
    /// NARF-like: radius of the border test and of the normal-covariance neighbourhood
    /// (r_s = 3 voxels). Default 0.015 m.
    pub border_radius: f64,
    /// NARF-like: a point is a border point when its largest angular gap exceeds this (radians).
    /// Default π/2 (PCL `BoundaryEstimation`).
    pub border_angle: f64,
    /// NARF: minimum interest value of a keypoint. Default 0.45.
    pub min_interest_value: f64,
    /// NARF: surface-change scores below this are ignored. Default 0.2.
    pub min_surface_change_score: f64,
    /// NARF: optimal distance to a high surface change, as a fraction of the search radius.
    /// Default 0.25.
    pub optimal_distance_to_high_surface_change: f64,
    /// NARF: accepted keypoints are at least this fraction of `support_size` apart. Default 0.25.
    pub min_distance_between_interest_points: f64,
    /// NARF-like: the immediate neighbours (kNN) always considered. Default 9.
    pub immediate_neighbors: usize,
    /// Sensor position for the NARF view frame; `None` uses the cloud's viewpoint, else the
    /// origin.
    pub sensor: Option<[f64; 3]>,
    /// ISS salient radius in metres; 0 = 6 × the mean nearest-neighbour distance (Open3D).
    pub iss_salient_radius: f64,
    /// ISS non-maximum radius in metres; 0 = 4 × the mean nearest-neighbour distance (Open3D).
    pub iss_non_max_radius: f64,
    /// ISS λ2/λ1 bound. Default 0.975.
    pub iss_gamma_21: f64,
    /// ISS λ3/λ2 bound. Default 0.975.
    pub iss_gamma_32: f64,
    /// ISS minimum neighbourhood size. Default 5.
    pub iss_min_neighbors: usize,
    /// Uniform sampling voxel edge in metres. Default 0.01 m (2 voxels).
    pub uniform_radius: f64,
}

impl Default for KeypointParams {
    fn default() -> Self {
        KeypointParams {
            method: KeypointMethod::NarfLike,
            support_size: 0.04,
            min_keypoints: 3,
            max_keypoints: None,
            border_radius: 0.015,
            border_angle: std::f64::consts::FRAC_PI_2,
            min_interest_value: 0.45,
            min_surface_change_score: 0.2,
            optimal_distance_to_high_surface_change: 0.25,
            min_distance_between_interest_points: 0.25,
            immediate_neighbors: 9,
            sensor: None,
            iss_salient_radius: 0.0,
            iss_non_max_radius: 0.0,
            iss_gamma_21: 0.975,
            iss_gamma_32: 0.975,
            iss_min_neighbors: 5,
            uniform_radius: 0.01,
        }
    }
}

impl KeypointParams {
    /// Checks every parameter the chosen method reads.
    pub fn validate(&self) -> Result<()> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidParameter(format!(
                    "keypoints: {name} must be finite and > 0, got {v}"
                )))
            }
        };
        let non_negative = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidParameter(format!(
                    "keypoints: {name} must be finite and >= 0, got {v}"
                )))
            }
        };
        if self.max_keypoints == Some(0) {
            return Err(Error::InvalidParameter(
                "keypoints: max_keypoints must be >= 1 when set".into(),
            ));
        }
        match self.method {
            KeypointMethod::NarfLike => {
                positive("support_size", self.support_size)?;
                positive("border_radius", self.border_radius)?;
                positive("border_angle", self.border_angle)?;
                positive(
                    "optimal_distance_to_high_surface_change",
                    self.optimal_distance_to_high_surface_change,
                )?;
                non_negative("min_interest_value", self.min_interest_value)?;
                non_negative("min_surface_change_score", self.min_surface_change_score)?;
                non_negative(
                    "min_distance_between_interest_points",
                    self.min_distance_between_interest_points,
                )?;
                if self.immediate_neighbors == 0 {
                    return Err(Error::InvalidParameter(
                        "keypoints: immediate_neighbors must be >= 1".into(),
                    ));
                }
            }
            KeypointMethod::Iss => {
                non_negative("iss_salient_radius", self.iss_salient_radius)?;
                non_negative("iss_non_max_radius", self.iss_non_max_radius)?;
                positive("iss_gamma_21", self.iss_gamma_21)?;
                positive("iss_gamma_32", self.iss_gamma_32)?;
            }
            KeypointMethod::Uniform => positive("uniform_radius", self.uniform_radius)?,
            KeypointMethod::All => {}
        }
        if let Some(s) = self.sensor
            && !s.iter().all(|v| v.is_finite())
        {
            return Err(Error::InvalidParameter(format!(
                "keypoints: sensor position must be finite, got {s:?}"
            )));
        }
        Ok(())
    }
}

/// Keypoints of one segment as indices into `cloud`; never empty for a non-empty segment.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SegmentKeypoints {
    /// Rows of the cloud, ascending for detectors; fallback points follow the detector's.
    pub indices: Vec<usize>,
    /// True when the detector found fewer than `min_keypoints` and §4.4 filled the set.
    pub fallback: bool,
}

/// Keypoints of one segment (`segment` = rows of `cloud`), with the §4.4 fallback.
///
/// Errors when a row is out of range or repeated, when a segment point is not finite, or when a
/// parameter is out of its domain. An empty segment gives an empty, non-fallback result.
pub fn segment_keypoints(
    cloud: &PointCloud,
    segment: &[usize],
    params: &KeypointParams,
) -> Result<SegmentKeypoints> {
    params.validate()?;
    check_segment(cloud, segment)?;
    keypoints_unchecked(cloud, segment, params)
}

/// Keypoints of every segment, in parallel (rayon), in the order of `segments`.
pub fn segments_keypoints(
    cloud: &PointCloud,
    segments: &[Vec<usize>],
    params: &KeypointParams,
) -> Result<Vec<SegmentKeypoints>> {
    params.validate()?;
    segments
        .par_iter()
        .map(|s| {
            check_segment(cloud, s)?;
            keypoints_unchecked(cloud, s, params)
        })
        .collect()
}

fn keypoints_unchecked(
    cloud: &PointCloud,
    segment: &[usize],
    params: &KeypointParams,
) -> Result<SegmentKeypoints> {
    if segment.is_empty() {
        return Ok(SegmentKeypoints::default());
    }
    let positions: Vec<[f64; 3]> = segment.iter().map(|&i| cloud.positions[i]).collect();
    // Local indices (into `positions`) of the detector's keypoints.
    let mut local: Vec<usize> = match params.method {
        KeypointMethod::All => (0..segment.len()).collect(),
        KeypointMethod::Uniform => sampling::uniform_sampling(&positions, params.uniform_radius)?,
        KeypointMethod::Iss => iss::iss_keypoints(&positions, &iss::IssParams::from(params))?,
        KeypointMethod::NarfLike => {
            let normals = cloud
                .normals
                .as_ref()
                .map(|n| segment.iter().map(|&i| n[i]).collect::<Vec<_>>());
            let sensor = params.sensor.or(cloud.viewpoint).unwrap_or([0.0; 3]);
            narf_like::narf_like_keypoints(&positions, normals.as_deref(), sensor, params)?
        }
    };
    if let Some(cap) = params.max_keypoints {
        local.truncate(cap);
    }
    let mut indices: Vec<usize> = local.iter().map(|&l| segment[l]).collect();
    indices.sort_unstable();
    let mut fallback_used = false;
    if local.len() < params.min_keypoints {
        let filled = fallback::fill(&positions, &local, params.min_keypoints);
        indices.extend(filled[local.len()..].iter().map(|&l| segment[l]));
        fallback_used = true;
    }
    Ok(SegmentKeypoints {
        indices,
        fallback: fallback_used,
    })
}

fn check_segment(cloud: &PointCloud, segment: &[usize]) -> Result<()> {
    let n = cloud.len();
    for &i in segment {
        if i >= n {
            return Err(Error::InvalidInput(format!(
                "keypoints: segment row {i} is out of range for a cloud of {n} points"
            )));
        }
        let p = cloud.positions[i];
        if !p.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "keypoints: segment point {i} has a non-finite coordinate {p:?}"
            )));
        }
    }
    let mut sorted = segment.to_vec();
    sorted.sort_unstable();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(Error::InvalidInput(format!(
            "keypoints: segment lists row {} twice",
            w[0]
        )));
    }
    Ok(())
}
