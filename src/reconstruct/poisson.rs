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
    /// Above `base_depth`, each level updates only the nodes within this many nodes of a cell
    /// holding a sample; the rest keep the prolonged coarser solution (0 = the whole grid).
    pub band_cells: u32,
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
            band_cells: 4,
        }
    }
}

/// The surface and what a caller needs to judge or trim it.
#[derive(Debug, Clone)]
pub struct PoissonResult {
    /// The iso-surface, counter-clockwise seen from outside (after trimming, if asked).
    pub mesh: crate::mesh::TriangleMesh,
    /// Per vertex: the sample density around it, Σ over depths ℓ = 2 … D−1 of the trilinear
    /// sample count at depth ℓ interpolated at the vertex, divided by 4^(D−1−ℓ) (a surface's count
    /// per node quadruples per coarser level). Positive almost everywhere, largest near the
    /// samples; low values mark surface invented far from the data.
    pub densities: Vec<f64>,
    /// The iso-value used (mean χ at the samples).
    pub iso_value: f64,
    /// Relative residual ‖b − Ax‖/‖b‖ on the finest level's active nodes after its iterations.
    pub relative_residual: f64,
    /// Nodes the finest level's solver updated (the band around the samples).
    pub active_nodes: usize,
    /// Time per stage.
    pub timings: PoissonTimings,
}

/// Seconds spent in each stage of [`poisson_reconstruct`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PoissonTimings {
    /// Validation, bounding cube, per-sample areas (k-d tree) and sorting.
    pub setup: f64,
    /// Right-hand sides, bands and the cascadic CG solve, all levels.
    pub solve: f64,
    /// Iso-value, marching cubes, densities and trimming.
    pub extract: f64,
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
    let t0 = std::time::Instant::now();
    validate(points, normals, params)?;
    let frame = Frame::new(points, params.scale)?;
    let samples = Samples::new(points, normals, &frame, params)?;
    // Σ a_s n_s·(p_s − c) ≈ ∫ n·x dA = 3V: positive for outward normals. The screening target
    // takes its sign, so inward normals give a consistent χ ≈ −1 inside and a surface whose
    // signed volume is negative, instead of a conflict between the two terms.
    let kappa = 0.5 * samples.orientation().signum();
    let depth = params.depth as usize;
    let base = (params.base_depth as usize).clamp(1, depth);
    let t_setup = t0.elapsed().as_secs_f64();
    let mut x: Vec<f32> = Vec::new();
    let mut prev: Option<Level> = None;
    let mut residual = 0.0;
    let mut active = 0;
    for d in base..=depth {
        let band = (d > base && params.band_cells > 0).then_some(params.band_cells as usize);
        let level = Level::new(d, &samples, params.point_weight, kappa, band);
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
        active = level.active();
        x = sol;
        prev = Some(level);
    }
    let level = prev.ok_or_else(|| Error::InvalidParameter("depth must be ≥ 1".into()))?;
    let t_solve = t0.elapsed().as_secs_f64() - t_setup;
    let iso = samples.mean_value(&level, &x);
    let grid = marching_cubes(&x, [level.m; 3], iso as f32);
    drop(x);
    let h = level.h;
    let vertices: Vec<[f64; 3]> = grid
        .vertices
        .par_iter()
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
    let t_extract = t0.elapsed().as_secs_f64() - t_setup - t_solve;
    Ok(PoissonResult {
        mesh,
        densities,
        iso_value: iso,
        relative_residual: residual,
        active_nodes: active,
        timings: PoissonTimings {
            setup: t_setup,
            solve: t_solve,
            extract: t_extract,
        },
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

    /// Σ a_s n_s·(p_s − centroid): three times the enclosed volume for outward normals.
    fn orientation(&self) -> f64 {
        let n = self.pos.len() as f64;
        let c: [f64; 3] = std::array::from_fn(|a| self.pos.iter().map(|p| p[a]).sum::<f64>() / n);
        (0..self.pos.len())
            .map(|s| {
                (0..3)
                    .map(|a| self.area[s] * self.nrm[s][a] * (self.pos[s][a] - c[a]))
                    .sum::<f64>()
            })
            .sum()
    }

    /// Multi-scale sample density at grid-unit vertex positions of depth `depth` (see
    /// [`PoissonResult::densities`]).
    fn vertex_densities(&self, grid_vertices: &[[f64; 3]], depth: usize) -> Vec<f64> {
        let top = depth.saturating_sub(1).max(1);
        let levels: Vec<(usize, f64, Vec<f32>)> = (2.min(top)..=top)
            .into_par_iter()
            .map(|dd| {
                let n = 1usize << dd;
                let m = n + 1;
                let mut count = vec![0f32; m * m * m];
                for p in &self.pos {
                    let (b, w) = trilinear(p, n);
                    for c in 0..8 {
                        count[b + corner(c, m)] += weight(&w, c) as f32;
                    }
                }
                (n, 0.25f64.powi((top - dd) as i32), count)
            })
            .collect();
        let nf = (1usize << depth) as f64;
        grid_vertices
            .par_iter()
            .map(|g| {
                let u = g.map(|v| v / nf);
                levels
                    .iter()
                    .map(|(n, scale, count)| {
                        let (b, w) = trilinear(&u, *n);
                        let s: f64 = (0..8)
                            .map(|c| f64::from(count[b + corner(c, n + 1)]) * weight(&w, c))
                            .sum();
                        s * scale
                    })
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

/// One grid of the cascade: the right-hand side, the Jacobi diagonal, the screening data and
/// the active node segments the solver touches.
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
    /// Disjoint, sorted runs `start..end` of node indices (along x) the solver updates; all
    /// other nodes keep their value (boundary nodes 0, nodes outside the band the prolonged
    /// coarse solution).
    segments: Vec<(usize, usize)>,
}

/// A raw pointer that rayon tasks may share; every use writes a range no other task touches.
#[derive(Clone, Copy)]
struct SharedMut(*mut f32);
// SAFETY: used only to write disjoint segments of one slice from parallel tasks.
unsafe impl Send for SharedMut {}
// SAFETY: as above.
unsafe impl Sync for SharedMut {}

impl SharedMut {
    /// The mutable subslice `a..b`.
    ///
    /// # Safety
    /// The caller guarantees `a..b` lies inside the slice this pointer came from and that no
    /// other live reference overlaps it.
    #[allow(clippy::mut_from_ref)]
    unsafe fn range(&self, a: usize, b: usize) -> &mut [f32] {
        // SAFETY: guaranteed by the caller.
        unsafe { std::slice::from_raw_parts_mut(self.0.add(a), b - a) }
    }
}

impl Level {
    fn new(d: usize, s: &Samples, alpha: f64, kappa: f64, band: Option<usize>) -> Self {
        let n = 1usize << d;
        let m = n + 1;
        let mm = m * m;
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
            layer_start[b as usize / mm + 1] += 1;
        }
        for k in 0..m {
            layer_start[k + 1] += layer_start[k];
        }
        let mut rhs = vec![0f32; m * mm];
        let mut diag = vec![6f32; m * mm];
        let inv_h2 = 1.0 / (h * h);
        let step = [1usize, m, mm];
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
                let origin = base[2] * mm + base[1] * m + base[0];
                for c in 0..8 {
                    let t = (weight(&f, c) * v) as f32;
                    let node = origin + corner(c, m);
                    rhs[node] += t;
                    rhs[node + step[a]] -= t;
                }
            }
            let (b, w) = trilinear(p, n);
            for c in 0..8 {
                let wc = weight(&w, c);
                rhs[b + corner(c, m)] += (screen * kappa * wc) as f32;
                diag[b + corner(c, m)] += (screen * wc * wc) as f32;
            }
        }
        // Dirichlet boundary: rhs 0, diagonal 1 (never used).
        let zero_boundary = |v: &mut [f32], fill: f32| {
            v[..mm].fill(fill);
            v[(m - 1) * mm..].fill(fill);
            for k in 1..m - 1 {
                let slab = &mut v[k * mm..(k + 1) * mm];
                slab[..m].fill(fill);
                slab[(m - 1) * m..].fill(fill);
                for j in 1..m - 1 {
                    slab[j * m] = fill;
                    slab[j * m + m - 1] = fill;
                }
            }
        };
        zero_boundary(&mut rhs, 0.0);
        zero_boundary(&mut diag, 1.0);
        let segments = match band {
            None => (1..n)
                .flat_map(|k| (1..n).map(move |j| (k * mm + j * m + 1, k * mm + j * m + n)))
                .collect(),
            Some(b) => band_segments(&sbase, n, b),
        };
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
            segments,
        }
    }

    fn len(&self) -> usize {
        self.m * self.m * self.m
    }

    /// Nodes the solver updates.
    fn active(&self) -> usize {
        self.segments.iter().map(|(a, b)| b - a).sum()
    }

    /// χ at sample `s` (trilinear).
    fn interpolate(&self, x: &[f32], s: usize) -> f64 {
        let b = self.sbase[s] as usize;
        let f = self.sfrac[s].map(f64::from);
        (0..8)
            .map(|c| f64::from(x[b + corner(c, self.m)]) * weight(&f, c))
            .sum()
    }

    /// y = A·x on the active segments (7-point Laplacian plus screening); returns Σ x·y over
    /// them. Entries of `y` outside the segments are left as they are.
    fn apply(&self, x: &[f32], y: &mut [f32]) -> f64 {
        let m = self.m;
        let mm = m * m;
        let out = SharedMut(y.as_mut_ptr());
        let mut dot: f64 = self
            .segments
            .par_iter()
            .with_min_len(64)
            .map(|&(a, b)| {
                // SAFETY: segments are disjoint ranges inside `y`.
                let row = unsafe { out.range(a, b) };
                let mut acc = 0f32;
                for (o, c) in row.iter_mut().zip(a..b) {
                    let v = 6.0 * x[c]
                        - x[c - 1]
                        - x[c + 1]
                        - x[c - m]
                        - x[c + m]
                        - x[c - mm]
                        - x[c + mm];
                    *o = v;
                    acc += v * x[c];
                }
                f64::from(acc)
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

    /// Jacobi-preconditioned CG on the active nodes, from `x` (the other nodes are fixed); at
    /// most `iters` iterations, stops when ‖r‖ ≤ tol·‖b‖. Returns the final relative residual.
    fn solve(&self, x: &mut [f32], iters: usize, tol: f64) -> f64 {
        let len = self.len();
        let segs = &self.segments;
        let mut q = vec![0f32; len];
        let mut r = vec![0f32; len];
        let mut p = vec![0f32; len];
        self.apply(x, &mut q);
        let (rp, pp) = (SharedMut(r.as_mut_ptr()), SharedMut(p.as_mut_ptr()));
        let (bb, rz0, rr0) = segs
            .par_iter()
            .with_min_len(64)
            .map(|&(a, b)| {
                // SAFETY: disjoint segments.
                let (rs, ps) = unsafe { (rp.range(a, b), pp.range(a, b)) };
                let mut acc = (0f64, 0f64, 0f64);
                for (t, c) in (a..b).enumerate() {
                    let bv = f64::from(self.rhs[c]);
                    rs[t] = self.rhs[c] - q[c];
                    ps[t] = rs[t] / self.diag[c];
                    acc.0 += bv * bv;
                    acc.1 += f64::from(rs[t]) * f64::from(ps[t]);
                    acc.2 += f64::from(rs[t]) * f64::from(rs[t]);
                }
                acc
            })
            .reduce(|| (0.0, 0.0, 0.0), |u, v| (u.0 + v.0, u.1 + v.1, u.2 + v.2));
        let bnorm = bb.sqrt().max(1e-300);
        let mut rz = rz0;
        let mut rnorm = rr0.sqrt();
        for _ in 0..iters {
            if rnorm <= tol * bnorm || rz <= 0.0 {
                break;
            }
            let pq = self.apply(&p, &mut q);
            if pq <= 0.0 {
                break;
            }
            let alpha = (rz / pq) as f32;
            let (xp, rp) = (SharedMut(x.as_mut_ptr()), SharedMut(r.as_mut_ptr()));
            let (rz_new, rr): (f64, f64) = segs
                .par_iter()
                .with_min_len(64)
                .map(|&(a, b)| {
                    // SAFETY: disjoint segments.
                    let (xs, rs) = unsafe { (xp.range(a, b), rp.range(a, b)) };
                    let mut acc = (0f64, 0f64);
                    for (t, c) in (a..b).enumerate() {
                        xs[t] += alpha * p[c];
                        rs[t] -= alpha * q[c];
                        let z = rs[t] / self.diag[c];
                        acc.0 += f64::from(rs[t]) * f64::from(z);
                        acc.1 += f64::from(rs[t]) * f64::from(rs[t]);
                    }
                    acc
                })
                .reduce(|| (0.0, 0.0), |u, v| (u.0 + v.0, u.1 + v.1));
            let beta = (rz_new / rz) as f32;
            rz = rz_new;
            rnorm = rr.sqrt();
            let pp = SharedMut(p.as_mut_ptr());
            segs.par_iter().with_min_len(64).for_each(|&(a, b)| {
                // SAFETY: disjoint segments.
                let ps = unsafe { pp.range(a, b) };
                for (t, c) in (a..b).enumerate() {
                    ps[t] = r[c] / self.diag[c] + beta * ps[t];
                }
            });
        }
        rnorm / bnorm
    }
}

/// Runs of interior nodes within `band` nodes of a cell holding a sample (sample lower nodes
/// `sbase` on a grid of `n` cells), by separable dilation of a node mask.
fn band_segments(sbase: &[u32], n: usize, band: usize) -> Vec<(usize, usize)> {
    let m = n + 1;
    let mm = m * m;
    let mut seed = vec![0u8; m * mm];
    for &b in sbase {
        seed[b as usize] = 1;
    }
    // Cell (lower node b) covers nodes b..b+1 per axis: dilate by [−band, band + 1].
    let dilate_line = |src: &[u8], dst: &mut [u8], len: usize, stride: usize| {
        let mut last: isize = isize::MIN / 2;
        for i in 0..len {
            if src[i * stride] != 0 {
                last = i as isize;
            }
            if i as isize - last <= band as isize + 1 {
                dst[i * stride] = 1;
            }
        }
        let mut next: isize = isize::MAX / 2;
        for i in (0..len).rev() {
            if src[i * stride] != 0 {
                next = i as isize;
            }
            if next - i as isize <= band as isize {
                dst[i * stride] = 1;
            }
        }
    };
    let mut tmp = vec![0u8; m * mm];
    // x then y, per slab.
    seed.par_chunks_mut(mm)
        .zip(tmp.par_chunks_mut(mm))
        .for_each(|(s, t)| {
            for j in 0..m {
                dilate_line(&s[j * m..(j + 1) * m], &mut t[j * m..(j + 1) * m], m, 1);
            }
            s.fill(0);
            for i in 0..m {
                dilate_line(&t[i..], &mut s[i..], m, m);
            }
        });
    // z: node k is active when any slab in k−band−1 ..= k+band holds a mark.
    let src = &seed;
    let mask: Vec<u8> = (0..m)
        .into_par_iter()
        .flat_map_iter(|k| {
            let lo = k.saturating_sub(band + 1);
            let hi = (k + band).min(m - 1);
            let mut out = vec![0u8; mm];
            for kk in lo..=hi {
                for (o, &v) in out.iter_mut().zip(&src[kk * mm..(kk + 1) * mm]) {
                    *o |= v;
                }
            }
            out
        })
        .collect();
    let mut segs = Vec::new();
    for k in 1..n {
        for j in 1..n {
            let row = k * mm + j * m;
            let mut i = 1;
            while i < n {
                if mask[row + i] != 0 {
                    let a = i;
                    while i < n && mask[row + i] != 0 {
                        i += 1;
                    }
                    segs.push((row + a, row + i));
                } else {
                    i += 1;
                }
            }
        }
    }
    segs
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
                if i.is_multiple_of(2) {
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
