//! Viewpoint Feature Histogram (Rusu et al. 2010): one 308-bin descriptor per segment, as PCL's
//! `VFHEstimation` with its default parameters (ALGORITHMS.md §7.3).
//!
//! Layout: f1 θ (45) | f2 α (45) | f3 φ (45) | f4 distance (45) | viewpoint (128).
//! - Blocks f1–f3: the pair features (§5.1, the FPFH code with its swap rule) between the
//!   segment's centroid c with the **mean** normal n_c (not re-normalised, as PCL) and every
//!   point. Degenerate pairs (a point at c, or a line parallel to the source normal) are skipped,
//!   yet the increment is 100/(N − 1), so a block sums to 100·N_valid/(N − 1).
//! - Block f4 is filled only with `size_component` (PCL default off: 45 zeros).
//! - The viewpoint block bins (n_i·d_vp + 1)/2 into 128 bins, increment 100/N (sums to 100),
//!   where d_vp is the unit direction from c to the viewpoint.
//!
//! Two PCL 1.13 behaviours are available as flags, both off by default because the spec's
//! conventions are the ones of the paper's era and of the descriptor's definition:
//! - `pcl_modern_binning`: PCL ≥ 1.8-ish bins f2 and f3 with (f + π)/(2π) like f1, which crowds
//!   them into ~15 central bins; the default bins them with (f + 1)/2.
//! - `pcl_homogeneous_viewpoint`: PCL normalises the 4-vector (vp − c, −1) (its centroid has
//!   w = 1, the viewpoint w = 0), which shrinks n·d_vp by 1/√(‖vp − c‖² + 1). The default uses
//!   the true unit direction.
//!
//! With both flags on, the result equals `pcl_vfh_estimation` to PCL's float precision (the
//! ignored peer test in tests/features_vfh.rs).
//!
//! Points with a non-finite normal are left out of the segment entirely (PCL would average the
//! finite ones but still bin the NaN pairs into bin 0). Computation is f64.

use super::fpfh::pair_features_checked;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Bins of each of the four pair-feature blocks.
pub const VFH_FEATURE_BINS: usize = 45;
/// Bins of the viewpoint block.
pub const VFH_VIEWPOINT_BINS: usize = 128;
/// Length of a VFH descriptor: 4·45 + 128.
pub const VFH_DIM: usize = 4 * VFH_FEATURE_BINS + VFH_VIEWPOINT_BINS;

/// Parameters of [`vfh`]. The default is PCL `VFHEstimation`'s defaults with the spec's
/// binning (§7.3).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct VfhParams {
    /// Sensor position; `None` takes the cloud's viewpoint when known, else the origin (PCL's
    /// default viewpoint).
    pub viewpoint: Option<[f64; 3]>,
    /// Fill the f4 (distance) block: bin round(100·d), or floor(45·d/d_max) with
    /// `normalize_distances`. PCL default false.
    pub size_component: bool,
    /// With `size_component`, bin distances relative to the largest point–centroid distance.
    pub normalize_distances: bool,
    /// Re-normalise the mean normal n_c to unit length (PCL does not).
    pub renormalize_mean_normal: bool,
    /// Bin f2 and f3 with (f + π)/(2π) like f1, as PCL 1.13 does.
    pub pcl_modern_binning: bool,
    /// Reproduce PCL's homogeneous viewpoint direction (see the module docs).
    pub pcl_homogeneous_viewpoint: bool,
}

impl VfhParams {
    /// The settings that reproduce PCL 1.13's `VFHEstimation` (both PCL flags on).
    pub fn pcl_1_13() -> Self {
        VfhParams {
            pcl_modern_binning: true,
            pcl_homogeneous_viewpoint: true,
            ..Default::default()
        }
    }
}

/// `clamp(floor(x), 0, bins − 1)` (NaN goes to 0).
#[inline]
fn bin(x: f64, bins: usize) -> usize {
    (x.floor() as i64).clamp(0, bins as i64 - 1) as usize
}

/// The VFH of one segment: `rows` index `positions` and `normals`; `viewpoint` is the sensor
/// position used when `params.viewpoint` is `None`.
///
/// Errors when a row is out of range, a used position is not finite, or fewer than two points
/// with finite normals remain.
pub fn vfh(
    positions: &[[f64; 3]],
    normals: &[[f64; 3]],
    rows: &[usize],
    viewpoint: [f64; 3],
    params: &VfhParams,
) -> Result<Vec<f64>> {
    let n_all = positions.len();
    if normals.len() != n_all {
        return Err(Error::InvalidInput(format!(
            "VFH: {} normals for {n_all} points",
            normals.len()
        )));
    }
    let mut used = Vec::with_capacity(rows.len());
    for &r in rows {
        if r >= n_all {
            return Err(Error::InvalidInput(format!(
                "VFH: segment row {r} is out of range for a cloud of {n_all} points"
            )));
        }
        if !positions[r].iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "VFH: segment point {r} has a non-finite position {:?}",
                positions[r]
            )));
        }
        if normals[r].iter().all(|v| v.is_finite()) {
            used.push(r);
        }
    }
    let n = used.len();
    if n < 2 {
        return Err(Error::InvalidInput(format!(
            "VFH needs at least 2 points with finite normals in a segment, got {n} (of {})",
            rows.len()
        )));
    }
    let vp = params.viewpoint.unwrap_or(viewpoint);
    if !vp.iter().all(|v| v.is_finite()) {
        return Err(Error::InvalidParameter(format!(
            "VFH: viewpoint must be finite, got {vp:?}"
        )));
    }

    // Centroids of positions and normals.
    let mut c = [0.0; 3];
    let mut nc = [0.0; 3];
    for &r in &used {
        for a in 0..3 {
            c[a] += positions[r][a];
            nc[a] += normals[r][a];
        }
    }
    let nf = n as f64;
    for a in 0..3 {
        c[a] /= nf;
        nc[a] /= nf;
    }
    if params.renormalize_mean_normal {
        let l = (nc[0] * nc[0] + nc[1] * nc[1] + nc[2] * nc[2]).sqrt();
        if l > 0.0 {
            nc = [nc[0] / l, nc[1] / l, nc[2] / l];
        }
    }

    let mut h = vec![0.0; VFH_DIM];
    let incr = 100.0 / (nf - 1.0);
    let max_dist = if params.size_component && params.normalize_distances {
        used.iter()
            .map(|&r| {
                let p = positions[r];
                let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
            })
            .fold(0.0f64, f64::max)
    } else {
        1.0
    };
    let nb = VFH_FEATURE_BINS as f64;
    for &r in &used {
        let Some(f) = pair_features_checked(&c, &nc, &positions[r], &normals[r]) else {
            continue;
        };
        let b1 = bin(nb * ((f[0] + PI) / (2.0 * PI)), VFH_FEATURE_BINS);
        let (b2, b3) = if params.pcl_modern_binning {
            (
                bin(nb * ((f[1] + PI) / (2.0 * PI)), VFH_FEATURE_BINS),
                bin(nb * ((f[2] + PI) / (2.0 * PI)), VFH_FEATURE_BINS),
            )
        } else {
            (
                bin(nb * ((f[1] + 1.0) * 0.5), VFH_FEATURE_BINS),
                bin(nb * ((f[2] + 1.0) * 0.5), VFH_FEATURE_BINS),
            )
        };
        h[b1] += incr;
        h[VFH_FEATURE_BINS + b2] += incr;
        h[2 * VFH_FEATURE_BINS + b3] += incr;
        if params.size_component {
            let b4 = if params.normalize_distances {
                if max_dist > 0.0 {
                    bin(nb * (f[3] / max_dist), VFH_FEATURE_BINS)
                } else {
                    0
                }
            } else {
                ((f[3] * 100.0).round() as i64).clamp(0, VFH_FEATURE_BINS as i64 - 1) as usize
            };
            h[3 * VFH_FEATURE_BINS + b4] += incr;
        }
    }

    // Viewpoint block.
    let dv = [vp[0] - c[0], vp[1] - c[1], vp[2] - c[2]];
    let w2 = if params.pcl_homogeneous_viewpoint {
        1.0
    } else {
        0.0
    };
    let len = (dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2] + w2).sqrt();
    let dv = if len > 0.0 {
        [dv[0] / len, dv[1] / len, dv[2] / len]
    } else {
        // Viewpoint at the centroid: no direction; every normal bins at β = 1/2.
        [0.0; 3]
    };
    let vincr = 100.0 / nf;
    let off = 4 * VFH_FEATURE_BINS;
    for &r in &used {
        let m = normals[r];
        let beta = ((m[0] * dv[0] + m[1] * dv[1] + m[2] * dv[2]) + 1.0) * 0.5;
        h[off + bin(beta * VFH_VIEWPOINT_BINS as f64, VFH_VIEWPOINT_BINS)] += vincr;
    }
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planar_patch_facing_the_viewpoint_fills_the_last_vp_bin() {
        // §7.3 oracle: normals (0,0,-1) face a viewpoint on the -z side.
        let mut pts = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                pts.push([i as f64 * 0.01, j as f64 * 0.01, 1.0]);
            }
        }
        let nrm = vec![[0.0, 0.0, -1.0]; pts.len()];
        let rows: Vec<usize> = (0..pts.len()).collect();
        let c = [0.045, 0.045, 1.0];
        let h = vfh(
            &pts,
            &nrm,
            &rows,
            c,
            &VfhParams {
                viewpoint: Some([0.045, 0.045, 0.0]),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(h.len(), VFH_DIM);
        let vp = &h[180..];
        assert!((vp[127] - 100.0).abs() < 1e-9, "{}", vp[127]);
        assert!((vp.iter().sum::<f64>() - 100.0).abs() < 1e-9);
        // f4 block empty by default.
        assert!(h[135..180].iter().all(|&v| v == 0.0));
    }
}
