//! Voxel-grid down-sampling (one centroid per occupied voxel), ALGORITHMS.md §1.2.
//!
//! Both peer conventions are available:
//! - **PCL `VoxelGrid`**: [`VoxelGrid::pcl`] — grid anchored at the origin, voxel index computed
//!   exactly as PCL does in float32 (`floor(p as f32 * (1.0f32 / leaf as f32))`), colours
//!   averaged then truncated to u8, normals not re-normalised;
//! - **Open3D `voxel_down_sample`**: [`VoxelGrid::open3d`] — grid anchored at min_bound − leaf/2,
//!   index `floor((p − o) / leaf)` in f64, float colour means, normals not re-normalised.
//!
//! The output is sorted by voxel (k, j, i), i.e. x fastest (PCL's order; Open3D's own order is a
//! hash order, so compare with it as sets). Within a voxel, points are summed in input order.

use crate::cloud::{PointCloud, ScalarField};
use crate::error::{Error, Result};
use rayon::prelude::*;

/// Where the voxel grid is anchored.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum VoxelAnchor {
    /// The origin, with PCL's float32 index arithmetic (`floor(p_f32 · inv_f32)`), so that
    /// boundary points fall in the same voxel as in PCL.
    Origin,
    /// The cloud's minimum bound minus half a leaf on every axis, in f64 (Open3D).
    #[default]
    MinBoundMinusHalfLeaf,
    /// A given corner of voxel (0, 0, 0), in f64.
    Custom([f64; 3]),
}

/// How the colours of a voxel are averaged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VoxelColor {
    /// f64 mean of the [0, 1] colours (Open3D).
    #[default]
    Float,
    /// Mean of the u8 values, truncated toward zero (PCL).
    TruncU8,
    /// Mean of the u8 values, rounded to nearest.
    RoundU8,
}

/// Parameters of [`voxel_grid`] (ALGORITHMS.md §1.2 "Ours").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoxelGrid {
    /// Leaf size per axis, metres (> 0).
    pub leaf: [f64; 3],
    /// Grid anchor.
    pub anchor: VoxelAnchor,
    /// Voxels holding fewer points are dropped (1 keeps every occupied voxel).
    pub min_points: usize,
    /// Colour averaging.
    pub color: VoxelColor,
    /// Re-normalise the mean normal to unit length (newer PCL); peers' plain means are not.
    pub renormalize_normals: bool,
}

impl Default for VoxelGrid {
    /// 5 mm leaf, Open3D anchoring, float colours, re-normalised normals (Appendix A).
    fn default() -> Self {
        VoxelGrid {
            leaf: [0.005; 3],
            anchor: VoxelAnchor::MinBoundMinusHalfLeaf,
            min_points: 1,
            color: VoxelColor::Float,
            renormalize_normals: true,
        }
    }
}

impl VoxelGrid {
    /// The project default with a cubic leaf of `leaf` metres.
    pub fn new(leaf: f64) -> Self {
        VoxelGrid {
            leaf: [leaf; 3],
            ..Default::default()
        }
    }

    /// Exactly Open3D's `voxel_down_sample(leaf)` (as a set).
    pub fn open3d(leaf: f64) -> Self {
        VoxelGrid {
            leaf: [leaf; 3],
            anchor: VoxelAnchor::MinBoundMinusHalfLeaf,
            min_points: 1,
            color: VoxelColor::Float,
            renormalize_normals: false,
        }
    }

    /// PCL 1.13 `VoxelGrid<PCLPointCloud2>` with `setLeafSize(leaf, leaf, leaf)`.
    pub fn pcl(leaf: f64) -> Self {
        VoxelGrid {
            leaf: [leaf; 3],
            anchor: VoxelAnchor::Origin,
            min_points: 1,
            color: VoxelColor::TruncU8,
            renormalize_normals: false,
        }
    }

    fn validate(&self) -> Result<()> {
        if self.leaf.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
            return Err(Error::InvalidParameter(format!(
                "voxel leaf must be finite and > 0 on every axis, got {:?}",
                self.leaf
            )));
        }
        Ok(())
    }
}

/// Integer voxel coordinates of every finite point (`None` for non-finite points).
fn voxel_coords(cloud: &PointCloud, p: &VoxelGrid) -> Result<Vec<Option<[i64; 3]>>> {
    let finite = |q: &[f64; 3]| q.iter().all(|v| v.is_finite());
    let too_big = || {
        Error::InvalidParameter(format!(
            "voxel leaf {:?} is too small for the cloud's extent (index overflow)",
            p.leaf
        ))
    };
    let Some((lo, hi)) = cloud.bounds() else {
        return Ok(vec![None; cloud.len()]);
    };
    match p.anchor {
        VoxelAnchor::Origin => {
            let inv = [
                1.0f32 / p.leaf[0] as f32,
                1.0f32 / p.leaf[1] as f32,
                1.0f32 / p.leaf[2] as f32,
            ];
            for a in 0..3 {
                let m = (lo[a] as f32 * inv[a])
                    .abs()
                    .max((hi[a] as f32 * inv[a]).abs());
                if !(m.is_finite() && f64::from(m) < f64::from(i32::MAX)) {
                    return Err(too_big());
                }
            }
            Ok(cloud
                .positions
                .par_iter()
                .map(|q| {
                    finite(q).then(|| {
                        [
                            (q[0] as f32 * inv[0]).floor() as i64,
                            (q[1] as f32 * inv[1]).floor() as i64,
                            (q[2] as f32 * inv[2]).floor() as i64,
                        ]
                    })
                })
                .collect())
        }
        anchor => {
            let o = match anchor {
                VoxelAnchor::Custom(o) => o,
                _ => [
                    lo[0] - p.leaf[0] * 0.5,
                    lo[1] - p.leaf[1] * 0.5,
                    lo[2] - p.leaf[2] * 0.5,
                ],
            };
            for a in 0..3 {
                let m = ((lo[a] - o[a]) / p.leaf[a])
                    .abs()
                    .max(((hi[a] - o[a]) / p.leaf[a]).abs());
                if !(m.is_finite() && m < f64::from(i32::MAX)) {
                    return Err(too_big());
                }
            }
            let l = p.leaf;
            Ok(cloud
                .positions
                .par_iter()
                .map(|q| {
                    finite(q).then(|| {
                        [
                            ((q[0] - o[0]) / l[0]).floor() as i64,
                            ((q[1] - o[1]) / l[1]).floor() as i64,
                            ((q[2] - o[2]) / l[2]).floor() as i64,
                        ]
                    })
                })
                .collect())
        }
    }
}

/// Majority value of a group (ties → smallest value).
fn majority(vals: &mut [i32]) -> i32 {
    vals.sort_unstable();
    let (mut best, mut best_n) = (vals[0], 0usize);
    let mut i = 0;
    while i < vals.len() {
        let mut j = i;
        while j < vals.len() && vals[j] == vals[i] {
            j += 1;
        }
        if j - i > best_n {
            best = vals[i];
            best_n = j - i;
        }
        i = j;
    }
    best
}

/// Down-samples `cloud` to one point per occupied voxel (the mean of every attribute).
///
/// Colours, normals, curvature and extra scalar fields are averaged; labels and instances take
/// the majority value (ties → the smaller id). Non-finite points are ignored. The result has no
/// `source_index` (an output point stands for several input rows) and no organisation.
pub fn voxel_grid(cloud: &PointCloud, params: &VoxelGrid) -> Result<PointCloud> {
    params.validate()?;
    cloud.validate()?;
    if cloud.len() > u32::MAX as usize {
        return Err(Error::InvalidInput(format!(
            "{} points exceed the voxel grid limit of {}",
            cloud.len(),
            u32::MAX
        )));
    }
    let coords = voxel_coords(cloud, params)?;
    let mut kmin = [i64::MAX; 3];
    let mut kmax = [i64::MIN; 3];
    for c in coords.iter().flatten() {
        for a in 0..3 {
            kmin[a] = kmin[a].min(c[a]);
            kmax[a] = kmax[a].max(c[a]);
        }
    }
    let mut out = PointCloud {
        viewpoint: cloud.viewpoint,
        position_kind: cloud.position_kind,
        float_colors: cloud.float_colors,
        ..Default::default()
    };
    if kmin[0] > kmax[0] {
        return Ok(out);
    }
    let dims: Vec<u128> = (0..3).map(|a| (kmax[a] - kmin[a] + 1) as u128).collect();
    if dims[0] * dims[1] * dims[2] > u64::MAX as u128 {
        return Err(Error::InvalidParameter(format!(
            "voxel leaf {:?} gives {}×{}×{} voxels, too many to index",
            params.leaf, dims[0], dims[1], dims[2]
        )));
    }
    let (dx, dy) = (dims[0] as u64, dims[1] as u64);
    // (linear key, row): sorting gives (k, j, i) order, rows ascending within a voxel.
    let mut keyed: Vec<(u64, u32)> = coords
        .par_iter()
        .enumerate()
        .filter_map(|(r, c)| {
            c.map(|c| {
                let i = (c[0] - kmin[0]) as u64;
                let j = (c[1] - kmin[1]) as u64;
                let k = (c[2] - kmin[2]) as u64;
                ((k * dy + j) * dx + i, r as u32)
            })
        })
        .collect();
    drop(coords);
    keyed.par_sort_unstable();

    // Group boundaries.
    let mut starts: Vec<usize> = Vec::new();
    for (g, w) in keyed.iter().enumerate() {
        if g == 0 || keyed[g - 1].0 != w.0 {
            starts.push(g);
        }
    }
    starts.push(keyed.len());
    let groups: Vec<(usize, usize)> = starts
        .windows(2)
        .map(|w| (w[0], w[1]))
        .filter(|(a, b)| b - a >= params.min_points.max(1))
        .collect();

    let rows = |&(a, b): &(usize, usize)| keyed[a..b].iter().map(|&(_, r)| r as usize);
    let mean3 = |v: &[[f64; 3]], g: &(usize, usize)| {
        let mut s = [0.0; 3];
        for r in rows(g) {
            for a in 0..3 {
                s[a] += v[r][a];
            }
        }
        let n = (g.1 - g.0) as f64;
        [s[0] / n, s[1] / n, s[2] / n]
    };
    out.positions = groups
        .par_iter()
        .map(|g| mean3(&cloud.positions, g))
        .collect();
    if let Some(colors) = &cloud.colors {
        let mode = params.color;
        out.colors = Some(
            groups
                .par_iter()
                .map(|g| match mode {
                    VoxelColor::Float => mean3(colors, g),
                    VoxelColor::TruncU8 | VoxelColor::RoundU8 => {
                        let mut s = [0.0; 3];
                        for r in rows(g) {
                            for a in 0..3 {
                                s[a] += (colors[r][a].clamp(0.0, 1.0) * 255.0).round();
                            }
                        }
                        let n = (g.1 - g.0) as f64;
                        s.map(|v| {
                            let m = v / n;
                            let m = if mode == VoxelColor::TruncU8 {
                                m.trunc()
                            } else {
                                m.round()
                            };
                            m / 255.0
                        })
                    }
                })
                .collect(),
        );
    }
    if let Some(normals) = &cloud.normals {
        let renorm = params.renormalize_normals;
        out.normals = Some(
            groups
                .par_iter()
                .map(|g| {
                    let mut s = [0.0; 3];
                    for r in rows(g) {
                        let nr = normals[r];
                        if nr.iter().all(|v| v.is_finite()) {
                            for a in 0..3 {
                                s[a] += nr[a];
                            }
                        }
                    }
                    let n = (g.1 - g.0) as f64;
                    let m = s.map(|v| v / n);
                    let len = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
                    if renorm && len > 0.0 {
                        m.map(|v| v / len)
                    } else {
                        m
                    }
                })
                .collect(),
        );
    }
    let mean1 = |v: &[f64], g: &(usize, usize)| {
        let s: f64 = rows(g).map(|r| v[r]).sum();
        s / (g.1 - g.0) as f64
    };
    if let Some(c) = &cloud.curvature {
        out.curvature = Some(groups.par_iter().map(|g| mean1(c, g)).collect());
    }
    let vote = |v: &[i32], g: &(usize, usize)| {
        let mut vals: Vec<i32> = rows(g).map(|r| v[r]).collect();
        majority(&mut vals)
    };
    if let Some(l) = &cloud.labels {
        out.labels = Some(groups.par_iter().map(|g| vote(l, g)).collect());
    }
    if let Some(l) = &cloud.instances {
        out.instances = Some(groups.par_iter().map(|g| vote(l, g)).collect());
    }
    out.fields = cloud
        .fields
        .iter()
        .map(|f| ScalarField {
            name: f.name.clone(),
            kind: f.kind,
            values: groups.par_iter().map(|g| mean1(&f.values, g)).collect(),
        })
        .collect();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boundary_point_goes_to_upper_voxel_and_order_is_x_fastest() {
        let c = PointCloud::from_positions(vec![
            [0.5, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.2, 0.0, 0.0],
        ]);
        let g = VoxelGrid {
            anchor: VoxelAnchor::Custom([0.0; 3]),
            ..VoxelGrid::new(1.0)
        };
        let out = voxel_grid(&c, &g).unwrap();
        assert_eq!(
            out.positions,
            vec![[0.35, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
        );
    }

    #[test]
    fn trunc_colours_truncate_the_u8_mean() {
        let mut c = PointCloud::from_positions(vec![[0.1, 0.1, 0.1], [0.2, 0.2, 0.2]]);
        c.colors = Some(vec![[1.0 / 255.0; 3], [2.0 / 255.0; 3]]);
        let out = voxel_grid(&c, &VoxelGrid::pcl(1.0)).unwrap();
        assert_eq!(out.colors.unwrap()[0], [1.0 / 255.0; 3]);
    }
}
