//! Calibrated visual hull: voxel carving with one 3×4 projection matrix per silhouette, meshed
//! by marching tetrahedra (six Freudenthal tetrahedra per cube, no ambiguous cases), so the
//! surface is closed and consistently oriented by construction.
//!
//! A grid node is kept iff it projects in front of every camera and inside every silhouette. The
//! mesh vertices sit half-way along the kept–carved grid edges. When no box is given, the box is
//! found coarse-to-fine: a 48-cell carve of a generous cube around the point nearest to all
//! optical axes, then the kept nodes' bounds plus two cells.
//!
//! For a synthetic camera this is also the "exact" 36-view hull the edge-section path is judged
//! against: its volume converges as O(h) in the cell size h (see the tests for the figures).

use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;
use crate::reconstruct::silhouette::Mask;
use rayon::prelude::*;
use std::collections::HashMap;

/// A 3×4 camera matrix P: pixel (u, v) = (P₀·X / P₂·X, P₁·X / P₂·X) for X = (x, y, z, 1).
pub type Projection = [[f64; 4]; 3];

/// Parameters of [`carve`]. `Default`: 160 cells along the longest side of the box, box found
/// automatically.
#[derive(Debug, Clone, PartialEq)]
pub struct HullParams {
    /// Cells along the longest side of the box.
    pub resolution: usize,
    /// The box (min, max) to carve; `None` = found coarse-to-fine.
    pub bbox: Option<([f64; 3], [f64; 3])>,
}

impl Default for HullParams {
    fn default() -> Self {
        HullParams {
            resolution: 160,
            bbox: None,
        }
    }
}

/// A carved grid of nodes.
#[derive(Debug, Clone, PartialEq)]
pub struct VoxelHull {
    /// Position of node (0, 0, 0).
    pub origin: [f64; 3],
    /// Node spacing (the same along every axis).
    pub step: f64,
    /// Nodes along x, y, z.
    pub dims: [usize; 3],
    /// Kept flags, x fastest.
    pub occupied: Vec<bool>,
}

impl VoxelHull {
    /// Number of kept nodes.
    pub fn count(&self) -> usize {
        self.occupied.iter().filter(|&&b| b).count()
    }

    /// Volume by node count (each kept node stands for one cell).
    pub fn volume_by_count(&self) -> f64 {
        self.count() as f64 * self.step.powi(3)
    }

    /// The node position.
    pub fn node(&self, i: usize, j: usize, k: usize) -> [f64; 3] {
        [
            self.origin[0] + i as f64 * self.step,
            self.origin[1] + j as f64 * self.step,
            self.origin[2] + k as f64 * self.step,
        ]
    }

    /// Marching-tetrahedra surface of the kept nodes (closed, outward; welded on grid edges).
    pub fn mesh(&self) -> TriangleMesh {
        marching_tetrahedra(self)
    }
}

#[inline]
fn project(p: &Projection, x: [f64; 3]) -> Option<(f64, f64)> {
    let h = |r: &[f64; 4]| r[0] * x[0] + r[1] * x[1] + r[2] * x[2] + r[3];
    let w = h(&p[2]);
    if w <= 0.0 {
        return None;
    }
    Some((h(&p[0]) / w, h(&p[1]) / w))
}

fn inside_all(masks: &[Mask], cams: &[Projection], x: [f64; 3]) -> bool {
    masks
        .iter()
        .zip(cams)
        .all(|(m, p)| project(p, x).is_some_and(|(u, v)| m.at(u, v)))
}

fn carve_box(
    masks: &[Mask],
    cams: &[Projection],
    lo: [f64; 3],
    hi: [f64; 3],
    n: usize,
) -> VoxelHull {
    let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let step = ext[0].max(ext[1]).max(ext[2]) / n.max(2) as f64;
    // One carved node of padding on every side keeps the surface closed.
    let dims = ext.map(|e| (e / step).ceil() as usize + 3);
    let origin = [lo[0] - step, lo[1] - step, lo[2] - step];
    let mut occupied = vec![false; dims[0] * dims[1] * dims[2]];
    occupied
        .par_chunks_mut(dims[0] * dims[1])
        .enumerate()
        .for_each(|(k, slab)| {
            if k == 0 || k + 1 == dims[2] {
                return;
            }
            for j in 1..dims[1] - 1 {
                for i in 1..dims[0] - 1 {
                    let x = [
                        origin[0] + i as f64 * step,
                        origin[1] + j as f64 * step,
                        origin[2] + k as f64 * step,
                    ];
                    slab[j * dims[0] + i] = inside_all(masks, cams, x);
                }
            }
        });
    VoxelHull {
        origin,
        step,
        dims,
        occupied,
    }
}

/// Camera centre C of P = [M | p₄]: C = −M⁻¹·p₄; and the unit viewing direction (third row of M).
fn centre_and_axis(p: &Projection) -> Option<([f64; 3], [f64; 3])> {
    let m = nalgebra::Matrix3::new(
        p[0][0], p[0][1], p[0][2], p[1][0], p[1][1], p[1][2], p[2][0], p[2][1], p[2][2],
    );
    let inv = m.try_inverse()?;
    let c = -(inv * nalgebra::Vector3::new(p[0][3], p[1][3], p[2][3]));
    let d = nalgebra::Vector3::new(p[2][0], p[2][1], p[2][2]) * m.determinant().signum();
    let d = d.normalize();
    Some(([c.x, c.y, c.z], [d.x, d.y, d.z]))
}

/// The point nearest (least squares) to every optical axis, and the mean camera distance to it.
fn convergence_point(cams: &[Projection]) -> Result<([f64; 3], f64)> {
    let mut a = nalgebra::Matrix3::<f64>::zeros();
    let mut b = nalgebra::Vector3::<f64>::zeros();
    let mut centres = Vec::new();
    for p in cams {
        let (c, d) = centre_and_axis(p)
            .ok_or_else(|| Error::InvalidInput("singular projection matrix".into()))?;
        let d = nalgebra::Vector3::from(d);
        let c = nalgebra::Vector3::from(c);
        let q = nalgebra::Matrix3::identity() - d * d.transpose();
        a += q;
        b += q * c;
        centres.push(c);
    }
    let x = a
        .try_inverse()
        .ok_or_else(|| Error::InvalidInput("optical axes are parallel: no common point".into()))?
        * b;
    let dist = centres.iter().map(|c| (c - x).norm()).sum::<f64>() / centres.len() as f64;
    Ok(([x.x, x.y, x.z], dist))
}

fn occupied_bounds(h: &VoxelHull) -> Option<([f64; 3], [f64; 3])> {
    let mut lo = [usize::MAX; 3];
    let mut hi = [0usize; 3];
    let mut any = false;
    for k in 0..h.dims[2] {
        for j in 0..h.dims[1] {
            for i in 0..h.dims[0] {
                if h.occupied[(k * h.dims[1] + j) * h.dims[0] + i] {
                    any = true;
                    for (a, v) in [i, j, k].into_iter().enumerate() {
                        lo[a] = lo[a].min(v);
                        hi[a] = hi[a].max(v);
                    }
                }
            }
        }
    }
    any.then(|| {
        (
            h.node(
                lo[0].saturating_sub(2),
                lo[1].saturating_sub(2),
                lo[2].saturating_sub(2),
            ),
            h.node(hi[0] + 2, hi[1] + 2, hi[2] + 2),
        )
    })
}

/// Carves the visual hull of `masks` seen through `cams` (one matrix per mask).
pub fn carve(masks: &[Mask], cams: &[Projection], p: &HullParams) -> Result<VoxelHull> {
    if masks.is_empty() || masks.len() != cams.len() {
        return Err(Error::InvalidInput(format!(
            "{} silhouettes and {} projection matrices",
            masks.len(),
            cams.len()
        )));
    }
    if p.resolution < 4 || p.resolution > 2048 {
        return Err(Error::InvalidParameter(format!(
            "resolution {} (4 to 2048)",
            p.resolution
        )));
    }
    let (lo, hi) = match p.bbox {
        Some(b) => b,
        None => {
            let (c, dist) = convergence_point(cams)?;
            let r = 0.5 * dist;
            let coarse = carve_box(masks, cams, c.map(|x| x - r), c.map(|x| x + r), 48);
            occupied_bounds(&coarse).ok_or_else(|| {
                Error::InvalidInput("the silhouettes have no common volume".into())
            })?
        }
    };
    let hull = carve_box(masks, cams, lo, hi, p.resolution);
    if hull.count() == 0 {
        return Err(Error::InvalidInput(
            "the silhouettes have no common volume in the box".into(),
        ));
    }
    Ok(hull)
}

/// 1-D squared Euclidean distance transform (Felzenszwalb & Huttenlocher 2012) of `f` into
/// `d`, with scratch `v` (len n) and `z` (len n + 1).
fn edt_1d(f: &[f64], d: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        loop {
            let p = v[k];
            let s =
                ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q as f64 - p as f64));
            if s <= z[k] && k > 0 {
                k -= 1;
                continue;
            }
            if s <= z[k] {
                // k == 0 and the new parabola dominates from −∞.
                v[0] = q;
                z[1] = f64::INFINITY;
                break;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
            break;
        }
    }
    k = 0;
    for (q, out) in d.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        *out = (q as f64 - p as f64).powi(2) + f[p];
    }
}

/// Exact Euclidean distance (in pixels, between pixel centres) from every pixel to the nearest
/// pixel where `target(mask)` holds; infinite when there is none.
fn distance_to(m: &Mask, target: bool) -> Vec<f64> {
    let (w, h) = (m.width, m.height);
    const BIG: f64 = 1e20;
    let mut g: Vec<f64> = m
        .data
        .iter()
        .map(|&b| if b == target { 0.0 } else { BIG })
        .collect();
    let n = w.max(h);
    let (mut f, mut d) = (vec![0.0; n], vec![0.0; n]);
    let (mut v, mut z) = (vec![0usize; n], vec![0.0; n + 1]);
    for x in 0..w {
        for y in 0..h {
            f[y] = g[y * w + x];
        }
        edt_1d(&f[..h], &mut d[..h], &mut v, &mut z);
        for y in 0..h {
            g[y * w + x] = d[y];
        }
    }
    for y in 0..h {
        f[..w].copy_from_slice(&g[y * w..(y + 1) * w]);
        edt_1d(&f[..w], &mut d[..w], &mut v, &mut z);
        g[y * w..(y + 1) * w].copy_from_slice(&d[..w]);
    }
    g.into_iter()
        .map(|d2| {
            if d2 >= BIG * 0.5 {
                f64::INFINITY
            } else {
                d2.sqrt()
            }
        })
        .collect()
}

/// Signed distance (pixels) to the silhouette boundary, which is taken half-way between
/// foreground and background pixel centres: positive inside, negative outside.
pub fn signed_distance(m: &Mask) -> Vec<f32> {
    let to_bg = distance_to(m, false);
    let to_fg = distance_to(m, true);
    m.data
        .iter()
        .zip(to_bg.iter().zip(&to_fg))
        .map(|(&inside, (&db, &df))| {
            let v = if inside { db - 0.5 } else { -(df - 0.5) };
            v.clamp(-1e6, 1e6) as f32
        })
        .collect()
}

/// The visual hull as a level set: every grid node gets min over views of the signed distance
/// of its projection to that view's silhouette boundary (bilinear in the per-pixel signed
/// distances, converted to metres at the node's depth), and marching cubes extracts the zero
/// set. Unlike the binary carve (O(h) volume error), the surface is placed to sub-voxel
/// accuracy, so it converges as O(h²) and needs no extrapolation. Returns the closed, outward
/// mesh; `p.bbox` must be given or is found as in [`carve`].
pub fn hull_level_set(masks: &[Mask], cams: &[Projection], p: &HullParams) -> Result<TriangleMesh> {
    let coarse = carve(
        masks,
        cams,
        &HullParams {
            resolution: 48,
            bbox: p.bbox,
        },
    )?;
    let (lo, hi) = match p.bbox {
        Some(b) => b,
        None => occupied_bounds(&coarse)
            .ok_or_else(|| Error::InvalidInput("the silhouettes have no common volume".into()))?,
    };
    let sdfs: Vec<Vec<f32>> = masks.par_iter().map(signed_distance).collect();
    // Per camera: P scaled so that ‖M₂‖ = 1 (w is then the depth), and the focal length.
    let cams_n: Vec<(Projection, f64)> = cams
        .iter()
        .map(|c| {
            let n2 = (c[2][0].powi(2) + c[2][1].powi(2) + c[2][2].powi(2)).sqrt();
            let q: Projection = c.map(|r| r.map(|v| v / n2));
            let r2 = [q[2][0], q[2][1], q[2][2]];
            let f = |r: &[f64; 4]| {
                let d = r[0] * r2[0] + r[1] * r2[1] + r[2] * r2[2];
                ((r[0] - d * r2[0]).powi(2)
                    + (r[1] - d * r2[1]).powi(2)
                    + (r[2] - d * r2[2]).powi(2))
                .sqrt()
            };
            (q, 0.5 * (f(&q[0]) + f(&q[1])))
        })
        .collect();
    let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let step = ext[0].max(ext[1]).max(ext[2]) / p.resolution.max(2) as f64;
    let dims = ext.map(|e| (e / step).ceil() as usize + 3);
    let origin = [lo[0] - step, lo[1] - step, lo[2] - step];
    let mut field = vec![-1f32; dims[0] * dims[1] * dims[2]];
    field
        .par_chunks_mut(dims[0] * dims[1])
        .enumerate()
        .for_each(|(k, slab)| {
            if k == 0 || k + 1 == dims[2] {
                return;
            }
            for j in 1..dims[1] - 1 {
                for i in 1..dims[0] - 1 {
                    let x = [
                        origin[0] + i as f64 * step,
                        origin[1] + j as f64 * step,
                        origin[2] + k as f64 * step,
                    ];
                    let mut best = f64::INFINITY;
                    for ((m, sd), (q, f)) in masks.iter().zip(&sdfs).zip(&cams_n) {
                        let w = q[2][0] * x[0] + q[2][1] * x[1] + q[2][2] * x[2] + q[2][3];
                        let Some((u, v)) = project(q, x) else {
                            best = f64::NEG_INFINITY;
                            break;
                        };
                        let d = bilinear(sd, m.width, m.height, u, v) * w / f;
                        best = best.min(d);
                        if best < -4.0 * step {
                            break;
                        }
                    }
                    slab[j * dims[0] + i] = best.clamp(-1.0, 1.0) as f32;
                }
            }
        });
    let g = super::marching_cubes::marching_cubes(&field, dims, 0.0);
    Ok(TriangleMesh {
        vertices: g
            .vertices
            .iter()
            .map(|v| [0, 1, 2].map(|a| origin[a] + v[a] * step))
            .collect(),
        faces: g.faces,
        vertex_normals: None,
        vertex_colors: None,
    })
}

/// Bilinear interpolation of a per-pixel field at (u, v) (pixel centres at integers), clamped
/// to the image.
fn bilinear(f: &[f32], w: usize, h: usize, u: f64, v: f64) -> f64 {
    let u = u.clamp(0.0, (w - 1) as f64);
    let v = v.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (
        (u.floor() as usize).min(w.saturating_sub(2)),
        (v.floor() as usize).min(h.saturating_sub(2)),
    );
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (u - x0 as f64, v - y0 as f64);
    let at = |x: usize, y: usize| f64::from(f[y * w + x]);
    (1.0 - fy) * ((1.0 - fx) * at(x0, y0) + fx * at(x1, y0))
        + fy * ((1.0 - fx) * at(x0, y1) + fx * at(x1, y1))
}

/// The six tetrahedra of a cube around its main diagonal 0–7 (corner bit 1 = +x, 2 = +y, 4 = +z).
const TETS: [[usize; 4]; 6] = [
    [0, 1, 3, 7],
    [0, 1, 5, 7],
    [0, 2, 3, 7],
    [0, 2, 6, 7],
    [0, 4, 5, 7],
    [0, 4, 6, 7],
];

fn marching_tetrahedra(h: &VoxelHull) -> TriangleMesh {
    let [nx, ny, nz] = h.dims;
    let idx = |i: usize, j: usize, k: usize| (k * ny + j) * nx + i;
    // Triangles as triples of grid edges (node pairs, lower index first), built per slab.
    let tris: Vec<[(u32, u32); 3]> = (0..nz.saturating_sub(1))
        .into_par_iter()
        .flat_map_iter(|k| {
            let mut out = Vec::new();
            for j in 0..ny - 1 {
                for i in 0..nx - 1 {
                    let corner: [usize; 8] = std::array::from_fn(|c| {
                        idx(i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1))
                    });
                    let occ = corner.map(|n| h.occupied[n]);
                    if occ.iter().all(|&o| o) || occ.iter().all(|&o| !o) {
                        continue;
                    }
                    for t in TETS {
                        let ins: Vec<usize> = t.iter().copied().filter(|&c| occ[c]).collect();
                        let outs: Vec<usize> = t.iter().copied().filter(|&c| !occ[c]).collect();
                        let e = |a: usize, b: usize| {
                            let (p, q) = (corner[a] as u32, corner[b] as u32);
                            (p.min(q), p.max(q))
                        };
                        match (ins.len(), outs.len()) {
                            (1, 3) => out.push([
                                e(ins[0], outs[0]),
                                e(ins[0], outs[1]),
                                e(ins[0], outs[2]),
                            ]),
                            (3, 1) => out.push([
                                e(outs[0], ins[0]),
                                e(outs[0], ins[1]),
                                e(outs[0], ins[2]),
                            ]),
                            (2, 2) => {
                                let (a, b, c, d) = (ins[0], ins[1], outs[0], outs[1]);
                                out.push([e(a, c), e(a, d), e(b, d)]);
                                out.push([e(a, c), e(b, d), e(b, c)]);
                            }
                            _ => {}
                        }
                    }
                }
            }
            out
        })
        .collect();
    let pos = |n: u32| {
        let n = n as usize;
        h.node(n % nx, (n / nx) % ny, n / (nx * ny))
    };
    let mut ids: HashMap<(u32, u32), u32> = HashMap::with_capacity(tris.len());
    let mut vertices = Vec::new();
    let mut faces = Vec::with_capacity(tris.len());
    for t in &tris {
        let f = t.map(|e| {
            *ids.entry(e).or_insert_with(|| {
                let (a, b) = (pos(e.0), pos(e.1));
                vertices.push([0, 1, 2].map(|k| 0.5 * (a[k] + b[k])));
                (vertices.len() - 1) as u32
            })
        });
        // Orient outward: the normal must point from the kept end of an edge to the carved end.
        let (a, b, c) = (
            vertices[f[0] as usize],
            vertices[f[1] as usize],
            vertices[f[2] as usize],
        );
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let w = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let nrm = [
            u[1] * w[2] - u[2] * w[1],
            u[2] * w[0] - u[0] * w[2],
            u[0] * w[1] - u[1] * w[0],
        ];
        let mut out_dir = [0.0; 3];
        for e in t {
            let (p, q) = (pos(e.0), pos(e.1));
            let (kin, kout) = if h.occupied[e.0 as usize] {
                (p, q)
            } else {
                (q, p)
            };
            for k in 0..3 {
                out_dir[k] += kout[k] - kin[k];
            }
        }
        let dotp = nrm[0] * out_dir[0] + nrm[1] * out_dir[1] + nrm[2] * out_dir[2];
        faces.push(if dotp >= 0.0 { f } else { [f[0], f[2], f[1]] });
    }
    TriangleMesh {
        vertices,
        faces,
        vertex_normals: None,
        vertex_colors: None,
    }
}

/// Reprojects a hull into a camera: the mask of pixels whose centre sees a kept node, by
/// splatting each kept node's projected cell (a disc of the projected half-diagonal).
pub fn reproject(h: &VoxelHull, cam: &Projection, width: usize, height: usize) -> Mask {
    let mut m = Mask::new(width, height);
    let [nx, ny, nz] = h.dims;
    let half = h.step * 0.5;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                if !h.occupied[(k * ny + j) * nx + i] {
                    continue;
                }
                let x = h.node(i, j, k);
                let Some((u, v)) = project(cam, x) else {
                    continue;
                };
                let Some((u2, v2)) = project(cam, [x[0] + half, x[1] + half, x[2] + half]) else {
                    continue;
                };
                let r = ((u2 - u).powi(2) + (v2 - v).powi(2)).sqrt().max(0.5);
                let (x0, x1) = ((u - r).floor() as i64, (u + r).ceil() as i64);
                let (y0, y1) = ((v - r).floor() as i64, (v + r).ceil() as i64);
                for py in y0.max(0)..=y1.min(height as i64 - 1) {
                    for pxl in x0.max(0)..=x1.min(width as i64 - 1) {
                        if (pxl as f64 - u).powi(2) + (py as f64 - v).powi(2) <= r * r {
                            m.data[py as usize * width + pxl as usize] = true;
                        }
                    }
                }
            }
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signed_distance_matches_brute_force() {
        let (w, h) = (23, 17);
        let mut m = Mask::new(w, h);
        let mut s = 99u64;
        for px in m.data.iter_mut() {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1);
            *px = (s >> 60) < 5;
        }
        let sd = signed_distance(&m);
        for y in 0..h {
            for x in 0..w {
                let me = m.data[y * w + x];
                let mut best = f64::INFINITY;
                for yy in 0..h {
                    for xx in 0..w {
                        if m.data[yy * w + xx] != me {
                            let d = ((x as f64 - xx as f64).powi(2)
                                + (y as f64 - yy as f64).powi(2))
                            .sqrt();
                            best = best.min(d);
                        }
                    }
                }
                let want = if me { best - 0.5 } else { -(best - 0.5) };
                assert!((f64::from(sd[y * w + x]) - want).abs() < 1e-4, "({x},{y})");
            }
        }
    }
}
