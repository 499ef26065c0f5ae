//! Screened Poisson surface reconstruction (Kazhdan, Bolitho & Hoppe 2006; Kazhdan & Hoppe
//! 2013), on a cascade of uniform grids (ALGORITHMS.md §12.1).
//!
//! The indicator χ (1 inside, 0 outside, Dirichlet 0 on the bounding cube) minimises
//! ∫‖∇χ − V‖² + α·2^d·(A/N)·Σ_s (χ(p_s) − ½)², where V is the normal field of the oriented
//! samples (each sample carries its share of the surface area, estimated from its k nearest
//! neighbours) and A/N is the mean area per sample, both in unit-cube coordinates.
//!
//! Discretisation at depth d (2^d cells per axis, nodes on cell corners): χ is trilinear in the
//! node values; V is splatted onto the staggered grid of cell edges with a B-spline kernel
//! (quadratic by default, as PoissonRecon's `NORMAL_DEGREE`) whose width grows where samples are
//! sparse (`samples_per_node`), so that the system is DᵀD x = DᵀV with D the forward-difference
//! gradient (the 7-point Laplacian and a consistent divergence), plus the screening PᵀP of the
//! trilinear sample weights (summed per cell on levels whose cells hold several samples). The
//! system is solved coarse-to-fine (cascadic multigrid): exactly at `base_depth`, then a few
//! Jacobi-preconditioned conjugate-gradient iterations per finer level, each level started from
//! the trilinear prolongation of the one below. The iso-value is the mean of χ at the samples,
//! and the surface comes from table-free marching cubes ([`super::marching_cubes`], Hermite edge
//! fit by default): watertight and oriented outward by construction.
//!
//! Convention: normals must point **outward**. Flipped normals give an inside-out surface (its
//! signed volume is negative), which is how a caller can detect them.

use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;
use crate::search::{NeighborIndex, Search};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use super::marching_cubes::EdgeFit;
use super::marching_cubes::marching_cubes_fit;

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
    /// B-spline degree of the kernel that splats each normal into the vector field: 1 =
    /// trilinear (tent), 2 = quadratic (PoissonRecon's and Open3D's `NORMAL_DEGREE`).
    pub normal_degree: u32,
    /// Density adaptivity of the normal kernel (PoissonRecon's `samples_per_node`, Open3D 1.5):
    /// a sample of area share a is splatted with a kernel of width max(h, √(samples_per_node·a)),
    /// so that sparse samples still give a smooth field. 0 = always one cell h.
    pub samples_per_node: f64,
    /// Relative sample weights (area shares) from a kernel density estimate this many levels
    /// below `depth` (PoissonRecon: 2), scaled so that they sum to the k-nearest-neighbour total
    /// area; 0 = each sample's own k-nearest-neighbour area (noisier).
    pub weight_depth_offset: u32,
    /// Vertex placement on the grid edges ([`EdgeFit::Hermite`] = Open3D's default non-linear
    /// fit, `linear_fit=False`).
    pub edge_fit: EdgeFit,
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
            normal_degree: 2,
            samples_per_node: 1.5,
            weight_depth_offset: 2,
            edge_fit: EdgeFit::Hermite,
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
    /// Part of `solve`: building the levels (splatting, screening data, bands).
    pub levels: f64,
    /// Part of `solve`: prolongation of each level's solution to the next.
    pub prolong: f64,
    /// Part of `solve`: conjugate-gradient iterations, all levels.
    pub cg: f64,
    /// Part of `extract`: marching cubes.
    pub marching_cubes: f64,
    /// Part of `extract`: vertex densities.
    pub densities: f64,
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
    let mut tm = PoissonTimings::default();
    let clock = std::time::Instant::now;
    for d in base..=depth {
        let band = (d > base && params.band_cells > 0).then_some(params.band_cells as usize);
        let t = clock();
        let level = Level::new(d, &samples, params, kappa, band);
        tm.levels += t.elapsed().as_secs_f64();
        let t = clock();
        let mut sol = match &prev {
            None => vec![0f32; level.len()],
            Some(coarse) => prolong(&x, coarse, &level),
        };
        tm.prolong += t.elapsed().as_secs_f64();
        let t = clock();
        let iters = if d == base {
            2000
        } else {
            (params.cg_iterations as usize)
                .saturating_mul(1 << (depth - d))
                .clamp(1, 200)
        };
        let tol = if d == base { 1e-7 } else { 1e-5 };
        residual = level.solve(&mut sol, iters, tol);
        tm.cg += t.elapsed().as_secs_f64();
        active = level.active();
        x = sol;
        prev = Some(level);
    }
    let level = prev.ok_or_else(|| Error::InvalidParameter("depth must be ≥ 1".into()))?;
    let t_solve = t0.elapsed().as_secs_f64() - t_setup;
    let iso = samples.mean_value(&level, &x);
    let t = clock();
    let grid = marching_cubes_fit(&x, [level.m; 3], iso as f32, params.edge_fit);
    tm.marching_cubes = t.elapsed().as_secs_f64();
    drop(x);
    let h = level.h;
    let vertices: Vec<[f64; 3]> = grid
        .vertices
        .par_iter()
        .map(|g| frame.to_world([g[0] * h, g[1] * h, g[2] * h]))
        .collect();
    let t = clock();
    let densities = samples.vertex_densities(&grid.vertices, depth);
    tm.densities = t.elapsed().as_secs_f64();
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
            ..tm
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
    if !(1..=2).contains(&p.normal_degree) {
        return Err(Error::InvalidParameter(format!(
            "Poisson normal_degree {} must be 1 or 2",
            p.normal_degree
        )));
    }
    if !(p.samples_per_node.is_finite() && p.samples_per_node >= 0.0) {
        return Err(Error::InvalidParameter(format!(
            "Poisson samples_per_node {} must be finite and ≥ 0",
            p.samples_per_node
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
        let mut area: Vec<f64> = order.iter().map(|&i| area[i]).collect();
        let pos: Vec<[f64; 3]> = pos;
        let wd = p.depth.saturating_sub(p.weight_depth_offset);
        if p.weight_depth_offset > 0 && wd >= 1 {
            let rho = kernel_density(&pos, wd as usize);
            let total: f64 = area.iter().sum();
            let inv: f64 = rho.iter().map(|r| 1.0 / r).sum();
            for (a, r) in area.iter_mut().zip(&rho) {
                *a = total / inv / r;
            }
        }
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

/// Kernel density of the samples at each sample: a quadratic B-spline of one cell at depth `d`
/// (PoissonRecon's `WEIGHT_DEGREE` 2 estimator), splatted and read back. Always > 0 (every
/// sample sees its own kernel).
fn kernel_density(pos: &[[f64; 3]], d: usize) -> Vec<f64> {
    let n = 1usize << d;
    let m = n + 1;
    let taps = |p: &[f64; 3]| -> [[(usize, f64); 3]; 3] {
        std::array::from_fn(|a| {
            let g = p[a] * n as f64;
            let c = g.round().clamp(0.0, n as f64);
            let dl = g - c;
            let w = [
                0.5 * (0.5 - dl).powi(2),
                0.75 - dl * dl,
                0.5 * (0.5 + dl).powi(2),
            ];
            let c = c as usize;
            // Taps outside the grid get weight 0 (index clamped, never read with weight).
            std::array::from_fn(|t| {
                let i = (c + t).wrapping_sub(1);
                if i < m { (i, w[t]) } else { (0, 0.0) }
            })
        })
    };
    let mut grid = vec![0f64; m * m * m];
    for p in pos {
        let t = taps(p);
        for &(k, wk) in &t[2] {
            for &(j, wj) in &t[1] {
                for &(i, wi) in &t[0] {
                    grid[(k * m + j) * m + i] += wk * wj * wi;
                }
            }
        }
    }
    pos.par_iter()
        .map(|p| {
            let t = taps(p);
            let mut v = 0.0;
            for &(k, wk) in &t[2] {
                for &(j, wj) in &t[1] {
                    for &(i, wi) in &t[0] {
                        v += wk * wj * wi * grid[(k * m + j) * m + i];
                    }
                }
            }
            v.max(1e-300)
        })
        .collect()
}

/// The 1-D taps of a B-spline kernel of `degree` (1 tent, 2 quadratic) and width `w` (grid
/// units, ≥ 1) centred at grid coordinate `g`, on nodes 0..len, normalised to sum 1.
fn spline_taps(g: f64, w: f64, degree: u32, len: usize, out: &mut Vec<(usize, f64)>) {
    out.clear();
    let support = if degree == 1 { w } else { 1.5 * w };
    let lo = (g - support).ceil().max(0.0) as usize;
    let hi = ((g + support).floor() as isize).min(len as isize - 1);
    let mut sum = 0.0;
    let mut i = lo as isize;
    while i <= hi {
        let x = ((i as f64 - g) / w).abs();
        let v = if degree == 1 {
            1.0 - x
        } else if x < 0.5 {
            0.75 - x * x
        } else {
            0.5 * (1.5 - x).powi(2)
        };
        if v > 0.0 {
            out.push((i as usize, v));
            sum += v;
        }
        i += 1;
    }
    if sum > 0.0 {
        for t in out.iter_mut() {
            t.1 /= sum;
        }
    } else {
        // Degenerate (g outside the grid): the nearest node takes it all.
        out.push((g.round().clamp(0.0, (len - 1) as f64) as usize, 1.0));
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
    m: usize,
    h: f64,
    rhs: Vec<f32>,
    diag: Vec<f32>,
    /// Screening weight per sample, α·2^d·(A/N)/h.
    screen: f64,
    /// Per sample: lower node and trilinear fractions at this level.
    sbase: Vec<u32>,
    sfrac: Vec<[f32; 3]>,
    /// The screening term PᵀP, per sample or per occupied cell (see [`Screening`]).
    screening: Screening,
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
    fn new(d: usize, s: &Samples, params: &PoissonParams, kappa: f64, band: Option<usize>) -> Self {
        let alpha = params.point_weight;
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
        let screening = Screening::new(&sbase, &sfrac, n);
        let mut rhs = vec![0f32; m * mm];
        let mut diag = vec![6f32; m * mm];
        let inv_h2 = 1.0 / (h * h);
        let step = [1usize, m, mm];
        let mut taps: [Vec<(usize, f64)>; 3] = Default::default();
        for (si, p) in s.pos.iter().enumerate() {
            // Divergence of the staggered normal field: edge e (lower node i, axis a) carries
            // V_e = a_s·(−n_a)·K_e/h³ (K the normalised kernel weight of the edge centre);
            // b_i += h·(V_{i−e_a} − V_i).
            let an = s.area[si] * inv_h2;
            let w = if params.samples_per_node > 0.0 {
                ((params.samples_per_node * s.area[si]).sqrt() * n as f64).max(1.0)
            } else {
                1.0
            };
            for a in 0..3 {
                for (b, tb) in taps.iter_mut().enumerate() {
                    // Edge centres along their own axis (n of them), nodes along the others.
                    let (len, g) = if b == a {
                        (n, p[b] * n as f64 - 0.5)
                    } else {
                        (n + 1, p[b] * n as f64)
                    };
                    spline_taps(g, w, params.normal_degree, len, tb);
                }
                let v = an * s.nrm[si][a];
                for &(k, wk) in &taps[2] {
                    for &(j, wj) in &taps[1] {
                        let row = k * mm + j * m;
                        let vkj = v * wk * wj;
                        for &(i, wi) in &taps[0] {
                            let t = (vkj * wi) as f32;
                            let node = row + i;
                            rhs[node] += t;
                            rhs[node + step[a]] -= t;
                        }
                    }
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
            m,
            h,
            rhs,
            diag,
            screen,
            sbase,
            sfrac,
            screening,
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
    /// A sample or cell whose lower node lies in layer k touches layers k and k+1, so even and
    /// odd layers are processed in two parallel passes over disjoint two-layer chunks.
    fn add_screening(&self, x: &[f32], y: &mut [f32]) -> f64 {
        let m = self.m;
        let mm = m * m;
        let scr = self.screen;
        let sc = &self.screening;
        let corners: [usize; 8] = std::array::from_fn(|c| corner(c, m));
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
                    let mut acc = 0f64;
                    for u in sc.layer_start[k]..sc.layer_start[k + 1] {
                        let b = sc.base[u] as usize;
                        let xs: [f32; 8] = std::array::from_fn(|c| x[b + corners[c]]);
                        match &sc.terms {
                            ScreenTerms::Samples(w) => {
                                let w = &w[u];
                                let chi: f32 = (0..8).map(|c| w[c] * xs[c]).sum();
                                acc += f64::from(chi) * f64::from(chi);
                                let t = scr as f32 * chi;
                                for c in 0..8 {
                                    chunk[b + corners[c] - off] += t * w[c];
                                }
                            }
                            ScreenTerms::Cells(mat) => {
                                let mat = &mat[u];
                                for r in 0..8 {
                                    let row = &mat[8 * r..8 * r + 8];
                                    let v: f32 = (0..8).map(|c| row[c] * xs[c]).sum();
                                    acc += f64::from(v) * f64::from(xs[r]);
                                    chunk[b + corners[r] - off] += scr as f32 * v;
                                }
                            }
                        }
                    }
                    scr * acc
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

/// The screening operator PᵀP of one level (P: the trilinear weights of each sample on its
/// cell's 8 corner nodes, 0 on boundary nodes), stored per sample (rank-one terms) or, when the
/// cells hold several samples each, summed per occupied cell into one 8×8 matrix: the coarse
/// levels then cost one matrix per cell instead of one term per sample in every CG iteration.
struct Screening {
    /// Per unit (sample or cell): its lower node index, in ascending z layer.
    base: Vec<u32>,
    /// Units per lower-node z layer (layer k: `layer_start[k]..layer_start[k+1]`).
    layer_start: Vec<usize>,
    terms: ScreenTerms,
}

/// The per-unit data of [`Screening`].
enum ScreenTerms {
    /// Per sample: its 8 corner weights.
    Samples(Vec<[f32; 8]>),
    /// Per occupied cell: Σ over its samples of w·wᵀ (row-major 8×8).
    Cells(Vec<[f32; 64]>),
}

impl Screening {
    /// Samples (lower nodes `sbase`, fractions `sfrac`, sorted by z layer) on a grid of `n`
    /// cells per axis. Cells are used when they hold at least 4 samples on average.
    fn new(sbase: &[u32], sfrac: &[[f32; 3]], n: usize) -> Self {
        let m = n + 1;
        let mm = m * m;
        let weights = |s: usize| -> [f64; 8] {
            let b = sbase[s] as usize;
            let f = sfrac[s].map(f64::from);
            std::array::from_fn(|c| {
                let idx = b + corner(c, m);
                let (i, j, k) = (idx % m, (idx / m) % m, idx / mm);
                if i > 0 && j > 0 && k > 0 && i < n && j < n && k < n {
                    weight(&f, c)
                } else {
                    0.0
                }
            })
        };
        let mut order: Vec<u32> = (0..sbase.len() as u32).collect();
        order.par_sort_unstable_by_key(|&s| sbase[s as usize]);
        let mut groups: Vec<(usize, usize)> = Vec::new();
        let mut a = 0;
        while a < order.len() {
            let key = sbase[order[a] as usize];
            let mut b = a + 1;
            while b < order.len() && sbase[order[b] as usize] == key {
                b += 1;
            }
            groups.push((a, b));
            a = b;
        }
        let (base, terms) = if sbase.len() >= 4 * groups.len() {
            let base: Vec<u32> = groups
                .iter()
                .map(|&(a, _)| sbase[order[a] as usize])
                .collect();
            let mats: Vec<[f32; 64]> = groups
                .par_iter()
                .map(|&(a, b)| {
                    let mut acc = [0f64; 64];
                    for &s in &order[a..b] {
                        let w = weights(s as usize);
                        for r in 0..8 {
                            for c in 0..8 {
                                acc[8 * r + c] += w[r] * w[c];
                            }
                        }
                    }
                    acc.map(|v| v as f32)
                })
                .collect();
            (base, ScreenTerms::Cells(mats))
        } else {
            let w = (0..sbase.len())
                .into_par_iter()
                .map(|s| weights(s).map(|v| v as f32))
                .collect();
            (sbase.to_vec(), ScreenTerms::Samples(w))
        };
        let mut layer_start = vec![0usize; m + 1];
        for &b in &base {
            layer_start[b as usize / mm + 1] += 1;
        }
        for k in 0..m {
            layer_start[k + 1] += layer_start[k];
        }
        Self {
            base,
            layer_start,
            terms,
        }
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
/// piecewise-trilinear function it represents), as three separable 1-D passes (x, y, z).
fn prolong(x: &[f32], coarse: &Level, fine: &Level) -> Vec<f32> {
    let mc = coarse.m;
    let mf = fine.m;
    debug_assert_eq!(mf, 2 * mc - 1);
    // One fine line from a coarse line (values at stride 1).
    let up = |src: &[f32], dst: &mut [f32]| {
        for (i, d) in dst.iter_mut().enumerate() {
            *d = if i % 2 == 0 {
                src[i / 2]
            } else {
                0.5 * (src[i / 2] + src[i / 2 + 1])
            };
        }
    };
    // x: (k, j) coarse rows → fine rows.
    let mut ax = vec![0f32; mc * mc * mf];
    ax.par_chunks_mut(mf)
        .zip(x.par_chunks(mc))
        .for_each(|(d, s)| up(s, d));
    // y: per coarse k, the slab of mc rows (length mf) → mf rows.
    let mut ay = vec![0f32; mc * mf * mf];
    ay.par_chunks_mut(mf * mf)
        .zip(ax.par_chunks(mc * mf))
        .for_each(|(d, s)| {
            for (j, row) in d.chunks_mut(mf).enumerate() {
                let r0 = &s[(j / 2) * mf..(j / 2 + 1) * mf];
                if j % 2 == 0 {
                    row.copy_from_slice(r0);
                } else {
                    let r1 = &s[(j / 2 + 1) * mf..(j / 2 + 2) * mf];
                    for ((o, &u), &v) in row.iter_mut().zip(r0).zip(r1) {
                        *o = 0.5 * (u + v);
                    }
                }
            }
        });
    drop(ax);
    // z: fine slab k from coarse slabs k/2 (and k/2 + 1).
    let slab = mf * mf;
    let mut out = vec![0f32; mf * slab];
    out.par_chunks_mut(slab).enumerate().for_each(|(k, d)| {
        let s0 = &ay[(k / 2) * slab..(k / 2 + 1) * slab];
        if k % 2 == 0 {
            d.copy_from_slice(s0);
        } else {
            let s1 = &ay[(k / 2 + 1) * slab..(k / 2 + 2) * slab];
            for ((o, &u), &v) in d.iter_mut().zip(s0).zip(s1) {
                *o = 0.5 * (u + v);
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
