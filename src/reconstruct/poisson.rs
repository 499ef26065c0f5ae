//! Screened Poisson surface reconstruction (Kazhdan, Bolitho & Hoppe 2006; Kazhdan & Hoppe
//! 2013), on a cascade of uniform grids (ALGORITHMS.md §12.1).
//!
//! The indicator χ (1 inside, 0 outside, Dirichlet 0 on the bounding cube) minimises
//! ∫‖∇χ − V‖² + α·2^d·(A/N)·Σ_s (χ(p_s) − ½)², where V is the normal field of the oriented
//! samples (each sample carries its share of the surface area, estimated from its k nearest
//! neighbours) and A/N is the mean area per sample, both in unit-cube coordinates.
//!
//! Discretisation at depth d (2^d cells per axis, nodes on cell corners): χ is trilinear in the
//! node values; V is splatted (trilinear) onto the staggered grid of cell edges, so that the
//! system is DᵀD x = DᵀV with D the forward-difference gradient (the 7-point Laplacian and a
//! consistent divergence), plus the screening PᵀP of the trilinear sample weights. The system
//! is solved coarse-to-fine (cascadic multigrid): exactly at `base_depth`, then a few
//! Jacobi-preconditioned conjugate-gradient iterations per finer level, each level started from
//! the trilinear prolongation of the one below. The iso-value is the mean of χ at the samples,
//! and the surface comes from table-free marching cubes ([`super::marching_cubes`]): watertight
//! and oriented outward by construction.
//!
//! Convention: normals must point **outward**. Flipped normals give an inside-out surface (its
//! signed volume is negative), which is how a caller can detect them.

use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;
use crate::search::{NeighborIndex, Search};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::marching_cubes::marching_cubes;

/// Parameters of [`poisson_reconstruct`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoissonParams {
    /// Finest grid depth D: 2^D cells per axis over the scaled bounding cube (1 ..= 9).
    pub depth: u32,
    /// Screening weight α (the 2013 paper and PCL use 4; Open3D fixes 2).
    pub point_weight: f64,
    /// The bounding cube is the points' largest extent times `scale` (≥ 1; Open3D 1.1).
    pub scale: f64,
    /// When set, vertices whose density is below this quantile of all vertex densities are
    /// removed with their triangles (Open3D tutorial: 0.01). The result is then no longer
    /// watertight.
    pub density_trim_quantile: Option<f64>,
    /// Conjugate-gradient iterations at the finest level; each coarser level gets twice as many
    /// as the level above it (capped at 200).
    pub cg_iterations: u32,
    /// Depth solved to convergence before the cascade starts (clamped to `depth`).
    pub base_depth: u32,
    /// Neighbours (the sample included) used to estimate each sample's area, π·r_k²/(k−1).
    pub area_neighbors: usize,
}

impl Default for PoissonParams {
    fn default() -> Self {
        Self {
            depth: 8,
            point_weight: 4.0,
            scale: 1.1,
            density_trim_quantile: None,
            cg_iterations: 8,
            base_depth: 5,
            area_neighbors: 10,
        }
    }
}

/// The surface and what a caller needs to judge or trim it.
#[derive(Debug, Clone)]
pub struct PoissonResult {
    /// The iso-surface, counter-clockwise seen from outside (after trimming, if asked).
    pub mesh: crate::mesh::TriangleMesh,
    /// Per vertex: the sample density around it (trilinear sample counts splatted one level
    /// coarser than `depth`, interpolated at the vertex). Low values mark surface invented far
    /// from the data.
    pub densities: Vec<f64>,
    /// The iso-value used (mean χ at the samples).
    pub iso_value: f64,
    /// Relative residual ‖b − Ax‖/‖b‖ after the last level's iterations.
    pub relative_residual: f64,
}

/// Screened Poisson surface from oriented points (normals pointing outward).
///
/// Errors: different lengths, fewer than 4 points, a non-finite coordinate or normal, a zero
/// normal, all points coincident, or a parameter out of range.
pub fn poisson_reconstruct(
    points: &[[f64; 3]],
    normals: &[[f64; 3]],
    params: &PoissonParams,
) -> Result<PoissonResult> {
    validate(points, normals, params)?;
    let frame = Frame::new(points, params.scale)?;
    let samples = Samples::new(points, normals, &frame, params)?;
    let depth = params.depth as usize;
    let base = (params.base_depth as usize).clamp(1, depth);
    let mut x: Vec<f32> = Vec::new();
    let mut prev: Option<Level> = None;
    let mut residual = 0.0;
    for d in base..=depth {
        let level = Level::new(d, &samples, params.point_weight);
        let mut sol = match &prev {
            None => vec![0f32; level.len()],
            Some(coarse) => prolong(&x, coarse, &level),
        };
        let iters = if d == base {
            2000
        } else {
            (params.cg_iterations as usize)
                .saturating_mul(1 << (depth - d))
                .clamp(1, 200)
        };
        let tol = if d == base { 1e-7 } else { 1e-5 };
        residual = level.solve(&mut sol, iters, tol);
        x = sol;
        prev = Some(level);
    }
    let level = prev.ok_or_else(|| Error::InvalidParameter("depth must be ≥ 1".into()))?;
    let iso = samples.mean_value(&level, &x);
    let grid = marching_cubes(&x, [level.m; 3], iso as f32);
    let h = level.h;
    let vertices: Vec<[f64; 3]> = grid
        .vertices
        .iter()
        .map(|g| frame.to_world([g[0] * h, g[1] * h, g[2] * h]))
        .collect();
    let densities = samples.vertex_densities(&grid.vertices, depth);
    let mut mesh = TriangleMesh {
        vertices,
        faces: grid.faces,
        vertex_normals: None,
        vertex_colors: None,
    };
    let densities = match params.density_trim_quantile {
        Some(q) if q > 0.0 && !densities.is_empty() => trim(&mut mesh, densities, q),
        _ => densities,
    };
    Ok(PoissonResult {
        mesh,
        densities,
        iso_value: iso,
        relative_residual: residual,
    })
}

fn validate(points: &[[f64; 3]], normals: &[[f64; 3]], p: &PoissonParams) -> Result<()> {
    if points.len() != normals.len() {
        return Err(Error::InvalidInput(format!(
            "Poisson: {} points but {} normals",
            points.len(),
            normals.len()
        )));
    }
    if points.len() < 4 {
        return Err(Error::InvalidInput(format!(
            "Poisson needs at least 4 oriented points, got {}",
            points.len()
        )));
    }
    if !(1..=9).contains(&p.depth) {
        return Err(Error::InvalidParameter(format!(
            "Poisson depth {} outside 1..=9",
            p.depth
        )));
    }
    if !(p.point_weight.is_finite() && p.point_weight >= 0.0) {
        return Err(Error::InvalidParameter(format!(
            "Poisson point_weight {} must be finite and ≥ 0",
            p.point_weight
        )));
    }
    if !(p.scale.is_finite() && p.scale >= 1.0) {
        return Err(Error::InvalidParameter(format!(
            "Poisson scale {} must be finite and ≥ 1",
            p.scale
        )));
    }
    if let Some(q) = p.density_trim_quantile
        && !(0.0..1.0).contains(&q)
    {
        return Err(Error::InvalidParameter(format!(
            "density_trim_quantile {q} outside [0, 1)"
        )));
    }
    if p.area_neighbors < 2 {
        return Err(Error::InvalidParameter(
            "Poisson area_neighbors must be ≥ 2".into(),
        ));
    }
    for (i, (q, n)) in points.iter().zip(normals).enumerate() {
        if !q.iter().chain(n).all(|v| v.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "Poisson: point {i} has a non-finite coordinate or normal"
            )));
        }
        if n[0] * n[0] + n[1] * n[1] + n[2] * n[2] < 1e-24 {
            return Err(Error::InvalidInput(format!(
                "Poisson: point {i} has a zero normal"
            )));
        }
    }
    Ok(())
}

/// The scaled bounding cube: world = origin + u·side for u ∈ [0, 1]³.
struct Frame {
    origin: [f64; 3],
    side: f64,
}

impl Frame {
    fn new(points: &[[f64; 3]], scale: f64) -> Result<Self> {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in points {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
        if extent <= 0.0 {
            return Err(Error::InvalidInput(
                "Poisson: all points coincide (zero extent)".into(),
            ));
        }
        let side = extent * scale;
        let origin = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]) - 0.5 * side);
        Ok(Self { origin, side })
    }

    fn to_unit(&self, p: &[f64; 3]) -> [f64; 3] {
        std::array::from_fn(|a| (p[a] - self.origin[a]) / self.side)
    }

    fn to_world(&self, u: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|a| self.origin[a] + u[a] * self.side)
    }
}

/// Oriented samples in unit-cube coordinates, sorted by finest-level cell layer (z), with
/// their area shares.
struct Samples {
    pos: Vec<[f64; 3]>,
    nrm: Vec<[f64; 3]>,
    area: Vec<f64>,
    mean_area: f64,
}

impl Samples {
    fn new(
        points: &[[f64; 3]],
        normals: &[[f64; 3]],
        frame: &Frame,
        p: &PoissonParams,
    ) -> Result<Self> {
        let index = NeighborIndex::new(points)?;
        let k = p.area_neighbors.min(points.len());
        let s2 = frame.side * frame.side;
        let area: Vec<f64> = index.map_neighborhoods(points, Search::Knn(k), |_, nb| {
            let r2 = nb.last().map_or(0.0, |x| x.0);
            std::f64::consts::PI * r2 / (k - 1) as f64 / s2
        })?;
        let n = 1usize << p.depth;
        let key = |q: &[f64; 3]| {
            let u = frame.to_unit(q);
            let c = |a: usize| ((u[a] * n as f64) as usize).min(n - 1);
            (c(2) * n + c(1)) * n + c(0)
        };
        let mut order: Vec<usize> = (0..points.len()).collect();
        order.par_sort_by_key(|&i| key(&points[i]));
        let pos = order.iter().map(|&i| frame.to_unit(&points[i])).collect();
        let nrm = order
            .iter()
            .map(|&i| {
                let v = normals[i];
                let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                v.map(|c| c / l)
            })
            .collect();
        let area: Vec<f64> = order.iter().map(|&i| area[i]).collect();
        let mean_area = area.iter().sum::<f64>() / area.len() as f64;
        Ok(Self {
            pos,
            nrm,
            area,
            mean_area,
        })
    }

    /// Mean of the trilinear χ at the samples.
    fn mean_value(&self, level: &Level, x: &[f32]) -> f64 {
        let sum: f64 = (0..self.pos.len())
            .into_par_iter()
            .map(|s| level.interpolate(x, s))
            .sum();
        sum / self.pos.len() as f64
    }

    /// Sample counts splatted (trilinear) at depth − 1, interpolated at grid-unit vertex
    /// positions of the finest level.
    fn vertex_densities(&self, grid_vertices: &[[f64; 3]], depth: usize) -> Vec<f64> {
        let dd = depth.saturating_sub(1).max(1);
        let n = 1usize << dd;
        let m = n + 1;
        let mut count = vec![0f64; m * m * m];
        for p in &self.pos {
            let (b, w) = trilinear(p, n);
            for c in 0..8 {
                count[b + corner(c, m)] += weight(&w, c);
            }
        }
        let nf = (1usize << depth) as f64;
        grid_vertices
            .par_iter()
            .map(|g| {
                let u = g.map(|v| v / nf);
                let (b, w) = trilinear(&u, n);
                (0..8)
                    .map(|c| count[b + corner(c, m)] * weight(&w, c))
                    .sum()
            })
            .collect()
    }
}

/// Lower node index and fractions of unit-cube point `u` on a grid of `n` cells per axis.
fn trilinear(u: &[f64; 3], n: usize) -> (usize, [f64; 3]) {
    let m = n + 1;
    let mut base = [0usize; 3];
    let mut frac = [0f64; 3];
    for a in 0..3 {
        let g = (u[a] * n as f64).clamp(0.0, n as f64);
        let i = (g.floor() as usize).min(n - 1);
        base[a] = i;
        frac[a] = g - i as f64;
    }
    ((base[2] * m + base[1]) * m + base[0], frac)
}

fn corner(c: usize, m: usize) -> usize {
    (c & 1) + ((c >> 1) & 1) * m + ((c >> 2) & 1) * m * m
}

fn weight(f: &[f64; 3], c: usize) -> f64 {
    let w = |a: usize, bit: usize| if bit == 0 { 1.0 - f[a] } else { f[a] };
    w(0, c & 1) * w(1, (c >> 1) & 1) * w(2, (c >> 2) & 1)
}

/// One grid of the cascade: the right-hand side, the Jacobi diagonal and the screening data.
struct Level {
    n: usize,
    m: usize,
    h: f64,
    rhs: Vec<f32>,
    diag: Vec<f32>,
    /// Screening weight per sample, α·2^d·(A/N)/h.
    screen: f64,
    /// Per sample: lower node and trilinear fractions at this level.
    sbase: Vec<u32>,
    sfrac: Vec<[f32; 3]>,
    /// Sample ranges per lower-node z layer (layer k: `layer_start[k]..layer_start[k+1]`).
    layer_start: Vec<usize>,
}

impl Level {
    fn new(d: usize, s: &Samples, alpha: f64) -> Self {
        let n = 1usize << d;
        let m = n + 1;
        let h = 1.0 / n as f64;
        let screen = alpha * (n as f64) * s.mean_area / h;
        let ns = s.pos.len();
        let mut sbase = Vec::with_capacity(ns);
        let mut sfrac = Vec::with_capacity(ns);
        for p in &s.pos {
            let (b, f) = trilinear(p, n);
            sbase.push(b as u32);
            sfrac.push(f.map(|v| v as f32));
        }
        let mut layer_start = vec![0usize; m + 1];
        for &b in &sbase {
            layer_start[b as usize / (m * m) + 1] += 1;
        }
        for k in 0..m {
            layer_start[k + 1] += layer_start[k];
        }
        let mut rhs = vec![0f64; m * m * m];
        let mut diag = vec![0f64; m * m * m];
        let inv_h2 = 1.0 / (h * h);
        let step = [1usize, m, m * m];
        for (si, p) in s.pos.iter().enumerate() {
            // Divergence of the staggered normal field: edge e (lower node i, axis a) carries
            // V_e = a_s·(−n_a)·T_e/h³; b_i += h·(V_{i−e_a} − V_i).
            let an = s.area[si] * inv_h2;
            for a in 0..3 {
                let mut base = [0usize; 3];
                let mut f = [0f64; 3];
                for b in 0..3 {
                    let len = if b == a { n } else { n + 1 };
                    let g = p[b] * n as f64 - if b == a { 0.5 } else { 0.0 };
                    let g = g.clamp(0.0, (len - 1) as f64);
                    let i = (g.floor() as usize).min(len - 2);
                    base[b] = i;
                    f[b] = g - i as f64;
                }
                let v = an * s.nrm[si][a];
                for c in 0..8 {
                    let t = weight(&f, c) * v;
                    let node = (base[2] + ((c >> 2) & 1)) * m * m
                        + (base[1] + ((c >> 1) & 1)) * m
                        + base[0]
                        + (c & 1);
                    rhs[node] += t;
                    rhs[node + step[a]] -= t;
                }
            }
            let (b, w) = trilinear(p, n);
            for c in 0..8 {
                let wc = weight(&w, c);
                rhs[b + corner(c, m)] += screen * 0.5 * wc;
                diag[b + corner(c, m)] += screen * wc * wc;
            }
        }
        let interior = |idx: usize| {
            let (i, j, k) = (idx % m, (idx / m) % m, idx / (m * m));
            i > 0 && j > 0 && k > 0 && i < n && j < n && k < n
        };
        let rhs = rhs
            .par_iter()
            .enumerate()
            .map(|(i, &v)| if interior(i) { v as f32 } else { 0.0 })
            .collect();
        let diag = diag
            .par_iter()
            .enumerate()
            .map(|(i, &v)| if interior(i) { (6.0 + v) as f32 } else { 1.0 })
            .collect();
        Self {
            n,
            m,
            h,
            rhs,
            diag,
            screen,
            sbase,
            sfrac,
            layer_start,
        }
    }

    fn len(&self) -> usize {
        self.m * self.m * self.m
    }

    /// χ at sample `s` (trilinear).
    fn interpolate(&self, x: &[f32], s: usize) -> f64 {
        let b = self.sbase[s] as usize;
        let f = self.sfrac[s].map(f64::from);
        (0..8)
            .map(|c| f64::from(x[b + corner(c, self.m)]) * weight(&f, c))
            .sum()
    }

    /// y = A·x (7-point Laplacian on interior nodes plus screening); returns x·y.
    fn apply(&self, x: &[f32], y: &mut [f32]) -> f64 {
        let m = self.m;
        let mm = m * m;
        let n = self.n;
        let mut dot: f64 = y
            .par_chunks_mut(mm)
            .enumerate()
            .map(|(k, slab)| {
                if k == 0 || k == n {
                    slab.fill(0.0);
                    return 0.0;
                }
                let mut acc = 0f64;
                for j in 0..m {
                    let row = &mut slab[j * m..(j + 1) * m];
                    if j == 0 || j == n {
                        row.fill(0.0);
                        continue;
                    }
                    let o = k * mm + j * m;
                    row[0] = 0.0;
                    row[n] = 0.0;
                    let mut racc = 0f32;
                    for i in 1..n {
                        let c = o + i;
                        let v = 6.0 * x[c]
                            - x[c - 1]
                            - x[c + 1]
                            - x[c - m]
                            - x[c + m]
                            - x[c - mm]
                            - x[c + mm];
                        row[i] = v;
                        racc += v * x[c];
                    }
                    acc += f64::from(racc);
                }
                acc
            })
            .sum();
        dot += self.add_screening(x, y);
        dot
    }

    /// y += screen·PᵀP·x on interior nodes; returns screen·‖P x‖² restricted likewise.
    /// Samples whose lower node lies in layer k touch layers k and k+1, so even and odd layers
    /// are processed in two parallel passes over disjoint two-layer chunks.
    fn add_screening(&self, x: &[f32], y: &mut [f32]) -> f64 {
        let m = self.m;
        let mm = m * m;
        let n = self.n;
        let scr = self.screen;
        let mut total = 0.0;
        for parity in 0..2 {
            let (_, tail) = y.split_at_mut(parity * mm);
            total += tail
                .par_chunks_mut(2 * mm)
                .enumerate()
                .map(|(c, chunk)| {
                    let k = 2 * c + parity;
                    if k >= m {
                        return 0.0;
                    }
                    let off = k * mm;
                    let mut acc = 0.0;
                    for s in self.layer_start[k]..self.layer_start[k + 1] {
                        let b = self.sbase[s] as usize;
                        let f = self.sfrac[s].map(f64::from);
                        let mut w = [0f64; 8];
                        let mut chi = 0.0;
                        for (cn, wc) in w.iter_mut().enumerate() {
                            let idx = b + corner(cn, m);
                            let (i, j, kk) = (idx % m, (idx / m) % m, idx / mm);
                            if i > 0 && j > 0 && kk > 0 && i < n && j < n && kk < n {
                                *wc = weight(&f, cn);
                                chi += *wc * f64::from(x[idx]);
                            }
                        }
                        acc += scr * chi * chi;
                        for (cn, wc) in w.iter().enumerate() {
                            if *wc != 0.0 {
                                let idx = b + corner(cn, m) - off;
                                chunk[idx] += (scr * chi * wc) as f32;
                            }
                        }
                    }
                    acc
                })
                .sum::<f64>();
        }
        total
    }

    /// Jacobi-preconditioned CG from `x`; at most `iters` iterations, stops when
    /// ‖r‖ ≤ tol·‖b‖. Returns the final relative residual.
    fn solve(&self, x: &mut [f32], iters: usize, tol: f64) -> f64 {
        let len = self.len();
        let mut q = vec![0f32; len];
        self.apply(x, &mut q);
        let mut r: Vec<f32> = self.rhs.par_iter().zip(&q).map(|(b, ax)| b - ax).collect();
        let bnorm = self
            .rhs
            .par_iter()
            .map(|&v| f64::from(v) * f64::from(v))
            .sum::<f64>()
            .sqrt()
            .max(1e-300);
        let mut p: Vec<f32> = r.par_iter().zip(&self.diag).map(|(r, d)| r / d).collect();
        let mut rz: f64 = r
            .par_iter()
            .zip(&p)
            .map(|(&a, &b)| f64::from(a) * f64::from(b))
            .sum();
        let mut rnorm = r
            .par_iter()
            .map(|&v| f64::from(v) * f64::from(v))
            .sum::<f64>()
            .sqrt();
        for _ in 0..iters {
            if rnorm <= tol * bnorm || rz <= 0.0 {
                break;
            }
            let pq = self.apply(&p, &mut q);
            if pq <= 0.0 {
                break;
            }
            let alpha = (rz / pq) as f32;
            let (rz_new, rr): (f64, f64) = x
                .par_chunks_mut(4096)
                .zip(r.par_chunks_mut(4096))
                .zip(p.par_chunks(4096).zip(q.par_chunks(4096)))
                .zip(self.diag.par_chunks(4096))
                .map(|(((xc, rc), (pc, qc)), dc)| {
                    let mut a = 0f64;
                    let mut b = 0f64;
                    for i in 0..xc.len() {
                        xc[i] += alpha * pc[i];
                        rc[i] -= alpha * qc[i];
                        let z = rc[i] / dc[i];
                        a += f64::from(rc[i]) * f64::from(z);
                        b += f64::from(rc[i]) * f64::from(rc[i]);
                    }
                    (a, b)
                })
                .reduce(|| (0.0, 0.0), |u, v| (u.0 + v.0, u.1 + v.1));
            let beta = (rz_new / rz) as f32;
            rz = rz_new;
            rnorm = rr.sqrt();
            p.par_iter_mut()
                .zip(&r)
                .zip(&self.diag)
                .for_each(|((pv, rv), dv)| *pv = rv / dv + beta * *pv);
        }
        rnorm / bnorm
    }
}

/// Trilinear prolongation of a coarse solution onto the next finer level (exact for the
/// piecewise-trilinear function it represents).
fn prolong(x: &[f32], coarse: &Level, fine: &Level) -> Vec<f32> {
    let mc = coarse.m;
    let mf = fine.m;
    let mut out = vec![0f32; fine.len()];
    out.par_chunks_mut(mf * mf)
        .enumerate()
        .for_each(|(k, slab)| {
            let taps = |i: usize| -> [(usize, f32); 2] {
                if i % 2 == 0 {
                    [(i / 2, 1.0), (i / 2, 0.0)]
                } else {
                    [(i / 2, 0.5), (i / 2 + 1, 0.5)]
                }
            };
            let tk = taps(k);
            for j in 0..mf {
                let tj = taps(j);
                for i in 0..mf {
                    let ti = taps(i);
                    let mut v = 0f32;
                    for &(kk, wk) in &tk {
                        for &(jj, wj) in &tj {
                            for &(ii, wi) in &ti {
                                let w = wk * wj * wi;
                                if w != 0.0 {
                                    v += w * x[(kk * mc + jj) * mc + ii];
                                }
                            }
                        }
                    }
                    slab[j * mf + i] = v;
                }
            }
        });
    out
}

/// Removes vertices whose density is below the `q`-quantile, with their faces, and compacts
/// the mesh. Returns the kept vertices' densities.
fn trim(mesh: &mut TriangleMesh, densities: Vec<f64>, q: f64) -> Vec<f64> {
    let mut sorted = densities.clone();
    sorted.sort_by(f64::total_cmp);
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    let threshold = sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64);
    let keep: Vec<bool> = densities.iter().map(|&d| d >= threshold).collect();
    let mut remap = vec![u32::MAX; densities.len()];
    let mut vertices = Vec::new();
    let mut kept = Vec::new();
    for (i, &k) in keep.iter().enumerate() {
        if k {
            remap[i] = vertices.len() as u32;
            vertices.push(mesh.vertices[i]);
            kept.push(densities[i]);
        }
    }
    mesh.faces = mesh
        .faces
        .iter()
        .filter(|f| f.iter().all(|&v| keep[v as usize]))
        .map(|f| f.map(|v| remap[v as usize]))
        .collect();
    mesh.vertices = vertices;
    kept
}
