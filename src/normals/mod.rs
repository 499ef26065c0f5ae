//! Normal and curvature estimation by PCA of each point's neighbourhood (ALGORITHMS.md §2).
//!
//! For point i with neighbourhood N(i) (the point itself included), the covariance is the biased
//! C = (1/|N|)·Σ (p − μ)(p − μ)ᵀ, computed in two centred passes. Its eigen-pairs come from the
//! closed-form solver of [`eigen3`] (as Open3D's `FastEigen3x3`); the normal is the eigenvector
//! of the smallest eigenvalue and the curvature (surface variation) is λ0 / (λ0 + λ1 + λ2).
//!
//! Eigenvector signs are arbitrary, so the normal is then oriented ([`Orientation`]); the project
//! default is toward the sensor at the origin, since Kinect clouds are in the camera frame.
//!
//! Undefined normals (fewer than 3 neighbours, all neighbours coincident, or collinear
//! neighbours) are NaN with their flag set in [`NormalResult::undefined`]; with
//! [`NormalFill::Open3dCompat`] they get Open3D's values instead (C := I when |N| < 3, which gives
//! (0, 0, 1); a zero normal becomes (0, 0, 1)) before orientation.

pub mod eigen3;

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::search::{NeighborIndex, Search};
use eigen3::sym_eigen3;

/// How estimated normals are oriented (their sign).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Orientation {
    /// Leave the solver's sign.
    None,
    /// Flip when n·(vp − p) < 0 (PCL `flipNormalTowardsViewpoint`). Default: vp = origin.
    TowardViewpoint([f64; 3]),
    /// Like [`Orientation::TowardViewpoint`] with the cloud's own `viewpoint`, or the origin.
    #[default]
    TowardCloudViewpoint,
    /// Flip when n·d < 0 (Open3D `orient_normals_to_align_with_direction`); a zero normal
    /// becomes d.
    AlignWith([f64; 3]),
    /// Flip when n·(c − p) < 0 (Open3D `orient_normals_towards_camera_location`); a zero normal
    /// becomes normalize(c − p), or (0, 0, 1) when p = c.
    TowardCamera([f64; 3]),
}

/// What undefined normals become.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NormalFill {
    /// NaN normal and NaN curvature, flagged in [`NormalResult::undefined`].
    #[default]
    Nan,
    /// Open3D's values: |N| < 3 uses C = I (normal (0, 0, 1)); a zero solver output becomes
    /// (0, 0, 1); collinear neighbourhoods keep the solver's perpendicular. Then oriented.
    /// Curvature stays NaN and the flag is still set.
    Open3dCompat,
}

/// Parameters of [`estimate_normals`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalParams {
    /// Neighbourhood definition.
    pub search: Search,
    /// Sign convention.
    pub orientation: Orientation,
    /// Treatment of undefined normals.
    pub fill: NormalFill,
}

impl Default for NormalParams {
    /// Hybrid(0.015 m, 30) — 3 voxels at the 5 mm default — oriented toward the cloud's
    /// viewpoint (the origin when unknown), NaN for undefined normals (Appendix A).
    fn default() -> Self {
        NormalParams {
            search: Search::Hybrid {
                radius: 0.015,
                max_nn: 30,
            },
            orientation: Orientation::TowardCloudViewpoint,
            fill: NormalFill::Nan,
        }
    }
}

/// Output of [`estimate_normals`], one entry per input point.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NormalResult {
    /// Unit normals (NaN where undefined, unless filled).
    pub normals: Vec<[f64; 3]>,
    /// Surface variation λ0 / Σλ in [0, 1/3] (NaN where undefined).
    pub curvature: Vec<f64>,
    /// True where the normal is undefined (|N| < 3, coincident or collinear neighbours, or a
    /// non-finite point).
    pub undefined: Vec<bool>,
    /// Number of `true` entries in `undefined`.
    pub n_undefined: usize,
}

/// Relative size of λ1 against λ2 below which a neighbourhood counts as collinear.
const COLLINEAR_REL: f64 = 1e-12;

/// PCA of one neighbourhood: (normal, curvature, defined). `nb` holds (sq_dist, row) pairs.
fn pca_normal(pos: &[[f64; 3]], nb: &[(f64, u32)], fill: NormalFill) -> ([f64; 3], f64, bool) {
    let nan = [f64::NAN; 3];
    let undefined = |fallback: [f64; 3]| match fill {
        NormalFill::Nan => (nan, f64::NAN, false),
        NormalFill::Open3dCompat => (fallback, f64::NAN, false),
    };
    if nb.len() < 3 {
        return undefined([0.0, 0.0, 1.0]);
    }
    let n = nb.len() as f64;
    let mut mu = [0.0; 3];
    for &(_, j) in nb {
        let p = pos[j as usize];
        mu[0] += p[0];
        mu[1] += p[1];
        mu[2] += p[2];
    }
    mu = mu.map(|v| v / n);
    let (mut xx, mut xy, mut xz, mut yy, mut yz, mut zz) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for &(_, j) in nb {
        let p = pos[j as usize];
        let (dx, dy, dz) = (p[0] - mu[0], p[1] - mu[1], p[2] - mu[2]);
        xx += dx * dx;
        xy += dx * dy;
        xz += dx * dz;
        yy += dy * dy;
        yz += dy * dz;
        zz += dz * dz;
    }
    let c = [
        [xx / n, xy / n, xz / n],
        [xy / n, yy / n, yz / n],
        [xz / n, yz / n, zz / n],
    ];
    let e = sym_eigen3(&c);
    let v = e.vectors[0];
    let len2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    if len2.is_nan() || len2 <= 0.0 {
        return undefined([0.0, 0.0, 1.0]);
    }
    let [l0, l1, l2] = e.values;
    if l1 <= COLLINEAR_REL * l2 {
        return undefined(v);
    }
    let sum = l0 + l1 + l2;
    let curv = if sum > 0.0 { (l0 / sum).abs() } else { 0.0 };
    (v, curv, true)
}

fn orient(n: [f64; 3], p: [f64; 3], o: Orientation, cloud_vp: [f64; 3]) -> [f64; 3] {
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let neg = |a: [f64; 3]| [-a[0], -a[1], -a[2]];
    if n.iter().any(|v| v.is_nan()) {
        return n;
    }
    let toward = |vp: [f64; 3]| {
        let r = [vp[0] - p[0], vp[1] - p[1], vp[2] - p[2]];
        if dot(n, r) < 0.0 { neg(n) } else { n }
    };
    match o {
        Orientation::None => n,
        Orientation::TowardViewpoint(vp) => toward(vp),
        Orientation::TowardCloudViewpoint => toward(cloud_vp),
        Orientation::AlignWith(d) => {
            if dot(n, n) == 0.0 {
                d
            } else if dot(n, d) < 0.0 {
                neg(n)
            } else {
                n
            }
        }
        Orientation::TowardCamera(c) => {
            let r = [c[0] - p[0], c[1] - p[1], c[2] - p[2]];
            if dot(n, n) == 0.0 {
                let l = dot(r, r).sqrt();
                if l == 0.0 {
                    [0.0, 0.0, 1.0]
                } else {
                    r.map(|v| v / l)
                }
            } else if dot(n, r) < 0.0 {
                neg(n)
            } else {
                n
            }
        }
    }
}

/// Estimates a normal and a curvature for every point of `cloud`, in parallel.
///
/// `index` must be built over `cloud`'s positions (build it once and share it).
pub fn estimate_normals(
    cloud: &PointCloud,
    index: &NeighborIndex,
    params: &NormalParams,
) -> Result<NormalResult> {
    params.search.validate()?;
    if index.len() != cloud.len() {
        return Err(Error::InvalidInput(format!(
            "neighbour index covers {} points but the cloud has {}",
            index.len(),
            cloud.len()
        )));
    }
    let pos = &cloud.positions;
    let vp = cloud.viewpoint.unwrap_or([0.0; 3]);
    let per_point = index.map_neighborhoods(pos, params.search, |i, nb| {
        let p = pos[i];
        if !p.iter().all(|v| v.is_finite()) {
            return ([f64::NAN; 3], f64::NAN, false);
        }
        let (n, c, ok) = pca_normal(pos, nb, params.fill);
        (orient(n, p, params.orientation, vp), c, ok)
    })?;
    let mut out = NormalResult {
        normals: Vec::with_capacity(per_point.len()),
        curvature: Vec::with_capacity(per_point.len()),
        undefined: Vec::with_capacity(per_point.len()),
        n_undefined: 0,
    };
    for (n, c, ok) in per_point {
        out.normals.push(n);
        out.curvature.push(c);
        out.undefined.push(!ok);
        out.n_undefined += usize::from(!ok);
    }
    Ok(out)
}

/// Estimates normals and stores them (and the curvature) in `cloud`, replacing any present.
/// Returns the number of undefined normals.
pub fn estimate_normals_in_place(
    cloud: &mut PointCloud,
    index: &NeighborIndex,
    params: &NormalParams,
) -> Result<usize> {
    let r = estimate_normals(cloud, index, params)?;
    cloud.normals = Some(r.normals);
    cloud.curvature = Some(r.curvature);
    Ok(r.n_undefined)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_gives_z_normal_zero_curvature_and_faces_the_viewpoint() {
        let mut pts = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                pts.push([
                    i as f64 * 0.01 + 0.003 * (j % 3) as f64,
                    j as f64 * 0.01,
                    1.0,
                ]);
            }
        }
        let cloud = PointCloud::from_positions(pts);
        let idx = NeighborIndex::from_cloud(&cloud).unwrap();
        let params = NormalParams {
            search: Search::Knn(10),
            ..Default::default()
        };
        let r = estimate_normals(&cloud, &idx, &params).unwrap();
        assert_eq!(r.n_undefined, 0);
        for (n, c) in r.normals.iter().zip(&r.curvature) {
            assert!((n[2] + 1.0).abs() < 1e-12, "{n:?}");
            assert!(c.abs() < 1e-12);
        }
    }

    #[test]
    fn fewer_than_three_neighbours_is_nan_or_open3d_z() {
        let cloud = PointCloud::from_positions(vec![[0.0, 0.0, 1.0], [0.0, 0.0, 3.0]]);
        let idx = NeighborIndex::from_cloud(&cloud).unwrap();
        let mut p = NormalParams {
            search: Search::Radius(0.5),
            ..Default::default()
        };
        let r = estimate_normals(&cloud, &idx, &p).unwrap();
        assert!(r.normals[0][0].is_nan() && r.undefined[0]);
        p.fill = NormalFill::Open3dCompat;
        let r = estimate_normals(&cloud, &idx, &p).unwrap();
        assert_eq!(r.normals[0], [0.0, 0.0, -1.0]);
    }
}
