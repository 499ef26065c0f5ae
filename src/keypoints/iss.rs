//! Intrinsic shape signatures (Zhong 2009) with Open3D 0.20's conventions (ALGORITHMS.md §4.3).
//!
//! Per point, the scatter matrix is the mean-centred covariance (divided by |N|) of its
//! neighbours within the salient radius (the point included). With eigenvalues
//! λ1 ≥ λ2 ≥ λ3, a point is a candidate iff |N| ≥ min_neighbors, λ2/λ1 < γ21 and λ3/λ2 < γ32;
//! its saliency is λ3 (0 for non-candidates). A candidate with λ3 > 0 is a keypoint iff
//! |N(i, r_nms)| ≥ min_neighbors and no neighbour within the non-maximum radius has a strictly
//! larger saliency. Radii of 0 become 6ρ and 4ρ, ρ = the mean nearest-neighbour distance.

use super::KeypointParams;
use crate::error::{Error, Result};
use crate::normals::eigen3::sym_eigen3;
use crate::search::{NeighborIndex, Search};

/// ISS parameters (Open3D `compute_iss_keypoints` names and defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IssParams {
    /// Salient radius in metres; 0 = 6 × resolution.
    pub salient_radius: f64,
    /// Non-maximum-suppression radius in metres; 0 = 4 × resolution.
    pub non_max_radius: f64,
    /// Bound on λ2/λ1.
    pub gamma_21: f64,
    /// Bound on λ3/λ2.
    pub gamma_32: f64,
    /// Minimum neighbourhood size for both tests.
    pub min_neighbors: usize,
}

impl Default for IssParams {
    fn default() -> Self {
        IssParams {
            salient_radius: 0.0,
            non_max_radius: 0.0,
            gamma_21: 0.975,
            gamma_32: 0.975,
            min_neighbors: 5,
        }
    }
}

impl From<&KeypointParams> for IssParams {
    fn from(p: &KeypointParams) -> Self {
        IssParams {
            salient_radius: p.iss_salient_radius,
            non_max_radius: p.iss_non_max_radius,
            gamma_21: p.iss_gamma_21,
            gamma_32: p.iss_gamma_32,
            min_neighbors: p.iss_min_neighbors,
        }
    }
}

/// Mean distance from each point to its nearest other point (Open3D `ComputeResolution`).
pub fn resolution(positions: &[[f64; 3]], index: &NeighborIndex) -> Result<f64> {
    let d = index.map_neighborhoods(positions, Search::Knn(2), |_, nb| {
        nb.get(1).map_or(0.0, |&(d2, _)| d2.sqrt())
    })?;
    if d.is_empty() {
        return Ok(0.0);
    }
    Ok(d.iter().sum::<f64>() / d.len() as f64)
}

/// ISS keypoints of `positions`, as indices ordered by saliency (descending; ties by index).
pub fn iss_keypoints(positions: &[[f64; 3]], params: &IssParams) -> Result<Vec<usize>> {
    if positions.is_empty() {
        return Ok(Vec::new());
    }
    let index = NeighborIndex::new(positions)?;
    let (mut r_sal, mut r_nms) = (params.salient_radius, params.non_max_radius);
    if r_sal == 0.0 || r_nms == 0.0 {
        let rho = resolution(positions, &index)?;
        if rho <= 0.0 {
            return Ok(Vec::new());
        }
        if r_sal == 0.0 {
            r_sal = 6.0 * rho;
        }
        if r_nms == 0.0 {
            r_nms = 4.0 * rho;
        }
    }
    for (name, r) in [("salient radius", r_sal), ("non-max radius", r_nms)] {
        if !(r.is_finite() && r > 0.0) {
            return Err(Error::InvalidParameter(format!(
                "ISS {name} must be finite and > 0, got {r}"
            )));
        }
    }
    let min_nb = params.min_neighbors;
    let saliency: Vec<f64> =
        index.map_neighborhoods(positions, Search::Radius(r_sal), |_, nb| {
            if nb.len() < min_nb || nb.is_empty() {
                return 0.0;
            }
            let n = nb.len() as f64;
            let mut mu = [0.0; 3];
            for &(_, j) in nb {
                let p = positions[j as usize];
                for a in 0..3 {
                    mu[a] += p[a];
                }
            }
            mu = mu.map(|v| v / n);
            let mut c = [[0.0; 3]; 3];
            for &(_, j) in nb {
                let p = positions[j as usize];
                let d = [p[0] - mu[0], p[1] - mu[1], p[2] - mu[2]];
                for a in 0..3 {
                    for b in a..3 {
                        c[a][b] += d[a] * d[b];
                    }
                }
            }
            for a in 0..3 {
                for b in a..3 {
                    c[a][b] /= n;
                    c[b][a] = c[a][b];
                }
            }
            let [l3, l2, l1] = sym_eigen3(&c).values;
            if l2 / l1 < params.gamma_21 && l3 / l2 < params.gamma_32 {
                l3
            } else {
                0.0
            }
        })?;
    let is_key: Vec<bool> =
        index.map_neighborhoods(positions, Search::Radius(r_nms), |i, nb| {
            let s = saliency[i];
            s > 0.0 && nb.len() >= min_nb && nb.iter().all(|&(_, j)| saliency[j as usize] <= s)
        })?;
    let mut out: Vec<usize> = (0..positions.len()).filter(|&i| is_key[i]).collect();
    out.sort_by(|&a, &b| saliency[b].total_cmp(&saliency[a]).then(a.cmp(&b)));
    Ok(out)
}
