//! Mesh metrics (ALGORITHMS.md §12.4): area and divergence-theorem volume (on
//! [`TriangleMesh`]), the watertightness check, seeded area-weighted surface sampling, and the
//! Chamfer (CD_L1 and CD_sq) and Hausdorff (max and HD95) distances between two meshes or
//! clouds, by nearest neighbours in a k-d tree built once per side.

use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;
use crate::search::{NeighborIndex, Search};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Size and shape of a mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshStats {
    /// Vertices.
    pub vertices: usize,
    /// Faces.
    pub faces: usize,
    /// |V| by the divergence theorem.
    pub volume: f64,
    /// Surface area.
    pub area: f64,
    /// Every edge used by exactly two faces with opposite orientations.
    pub watertight: bool,
    /// Euler characteristic V − E + F (2 for a closed genus-0 surface).
    pub euler: i64,
    /// Equivalent diameter (6V/π)^{1/3}.
    pub equivalent_diameter: f64,
    /// Sphericity π^{1/3}(6V)^{2/3}/A.
    pub sphericity: f64,
}

/// Volume, area, watertightness and the fruit descriptors of a mesh.
pub fn mesh_stats(m: &TriangleMesh) -> MeshStats {
    let topo = m.topology();
    let volume = m.volume().abs();
    let area = m.area();
    MeshStats {
        vertices: m.vertices.len(),
        faces: m.faces.len(),
        volume,
        area,
        watertight: topo.is_watertight(),
        euler: topo.euler_characteristic(),
        equivalent_diameter: (6.0 * volume / std::f64::consts::PI).cbrt(),
        sphericity: if area > 0.0 {
            std::f64::consts::PI.cbrt() * (6.0 * volume).powf(2.0 / 3.0) / area
        } else {
            0.0
        },
    }
}

/// `n` points on the surface, faces chosen with probability ∝ area and
/// p = (1−√u)·a + √u(1−v)·b + √u·v·c (seeded, ChaCha8).
pub fn sample_surface(m: &TriangleMesh, n: usize, seed: u64) -> Result<Vec<[f64; 3]>> {
    let mut cum = Vec::with_capacity(m.faces.len());
    let mut tris = Vec::with_capacity(m.faces.len());
    let mut total = 0.0;
    for f in &m.faces {
        let g = |i: u32| m.vertices.get(i as usize).copied();
        let (Some(a), Some(b), Some(c)) = (g(f[0]), g(f[1]), g(f[2])) else {
            return Err(Error::InvalidInput(format!("face {f:?} indexes no vertex")));
        };
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let w = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let nx = u[1] * w[2] - u[2] * w[1];
        let ny = u[2] * w[0] - u[0] * w[2];
        let nz = u[0] * w[1] - u[1] * w[0];
        total += 0.5 * (nx * nx + ny * ny + nz * nz).sqrt();
        cum.push(total);
        tris.push([a, b, c]);
    }
    if total.is_nan() || total <= 0.0 {
        return Err(Error::InvalidInput("mesh surface of zero area".into()));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Ok((0..n)
        .map(|_| {
            let x = rng.random::<f64>() * total;
            let i = cum.partition_point(|&c| c <= x).min(tris.len() - 1);
            let [a, b, c] = tris[i];
            let su = rng.random::<f64>().sqrt();
            let v = rng.random::<f64>();
            [0, 1, 2].map(|k| (1.0 - su) * a[k] + su * (1.0 - v) * b[k] + su * v * c[k])
        })
        .collect())
}

/// Distances between two point sets (name the variant when reporting).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Distances {
    /// CD_L1 = ½·[mean_a d(a,B) + mean_b d(b,A)].
    pub chamfer_l1: f64,
    /// CD_sq = mean_a d(a,B)² + mean_b d(b,A)².
    pub chamfer_sq: f64,
    /// Mean of d(a, B) (A → B).
    pub mean_ab: f64,
    /// Mean of d(b, A) (B → A).
    pub mean_ba: f64,
    /// Hausdorff H = max(max_a d(a,B), max_b d(b,A)).
    pub hausdorff: f64,
    /// 95th percentile of the pooled distances.
    pub hd95: f64,
}

fn nn_dists(from: &[[f64; 3]], to: &[[f64; 3]]) -> Result<Vec<f64>> {
    if to.is_empty() || from.is_empty() {
        return Err(Error::InvalidInput("empty point set for a distance".into()));
    }
    let index = NeighborIndex::new(to)?;
    Ok(from
        .par_iter()
        .map(|q| {
            let (_, d2) = index.search(q, Search::Knn(1));
            d2.first().copied().unwrap_or(f64::INFINITY).sqrt()
        })
        .collect())
}

/// Chamfer and Hausdorff distances between point sets A and B (nearest-neighbour distances,
/// as Open3D `compute_point_cloud_distance` returns them).
pub fn point_distances(a: &[[f64; 3]], b: &[[f64; 3]]) -> Result<Distances> {
    let dab = nn_dists(a, b)?;
    let dba = nn_dists(b, a)?;
    let mean = |d: &[f64]| d.iter().sum::<f64>() / d.len() as f64;
    let msq = |d: &[f64]| d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64;
    let max = |d: &[f64]| d.iter().copied().fold(0.0, f64::max);
    let mut pooled: Vec<f64> = dab.iter().chain(&dba).copied().collect();
    pooled.sort_by(f64::total_cmp);
    let i95 = ((0.95 * pooled.len() as f64).ceil() as usize).clamp(1, pooled.len()) - 1;
    Ok(Distances {
        chamfer_l1: 0.5 * (mean(&dab) + mean(&dba)),
        chamfer_sq: msq(&dab) + msq(&dba),
        mean_ab: mean(&dab),
        mean_ba: mean(&dba),
        hausdorff: max(&dab).max(max(&dba)),
        hd95: pooled[i95],
    })
}

/// Distances between two meshes from `n` seeded area-weighted samples on each.
pub fn mesh_distances(
    a: &TriangleMesh,
    b: &TriangleMesh,
    n: usize,
    seed: u64,
) -> Result<Distances> {
    let sa = sample_surface(a, n, seed)?;
    let sb = sample_surface(b, n, seed.wrapping_add(1))?;
    point_distances(&sa, &sb)
}

/// Distances between a mesh (`n` seeded samples) and a reference cloud.
pub fn mesh_cloud_distances(
    a: &TriangleMesh,
    cloud: &[[f64; 3]],
    n: usize,
    seed: u64,
) -> Result<Distances> {
    let sa = sample_surface(a, n, seed)?;
    point_distances(&sa, cloud)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_cube() -> TriangleMesh {
        let vertices = (0..8)
            .map(|i| {
                [
                    f64::from(i & 1),
                    f64::from((i >> 1) & 1),
                    f64::from((i >> 2) & 1),
                ]
            })
            .collect();
        let faces = vec![
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ];
        TriangleMesh {
            vertices,
            faces,
            vertex_normals: None,
            vertex_colors: None,
        }
    }

    #[test]
    fn unit_cube_volume_area_watertight() {
        let s = mesh_stats(&unit_cube());
        assert!((s.volume - 1.0).abs() < 1e-12 && (s.area - 6.0).abs() < 1e-12);
        assert!(s.watertight && s.euler == 2);
        assert!(
            unit_cube().volume() > 0.0,
            "outward faces give a positive volume"
        );
    }

    #[test]
    fn volume_translation_invariant_and_flips_with_orientation() {
        let mut m = unit_cube();
        for v in &mut m.vertices {
            v[0] += 3.5;
            v[2] -= 7.25;
        }
        assert!((m.volume() - 1.0).abs() < 1e-12);
        for f in &mut m.faces {
            f.swap(1, 2);
        }
        assert!((m.volume() + 1.0).abs() < 1e-12);
    }

    #[test]
    fn chamfer_of_a_set_with_itself_is_zero_and_hausdorff_is_symmetric() {
        let m = unit_cube();
        let a = sample_surface(&m, 2000, 1).unwrap();
        let d = point_distances(&a, &a).unwrap();
        assert_eq!(d.chamfer_l1, 0.0);
        assert_eq!(d.hausdorff, 0.0);
        let b: Vec<[f64; 3]> = sample_surface(&m, 1500, 2)
            .unwrap()
            .into_iter()
            .map(|p| [p[0] * 1.1, p[1], p[2]])
            .collect();
        let ab = point_distances(&a, &b).unwrap();
        let ba = point_distances(&b, &a).unwrap();
        assert_eq!(ab.hausdorff, ba.hausdorff);
        assert!((ab.chamfer_l1 - ba.chamfer_l1).abs() < 1e-12);
        // Scaling x by 1.1 moves the x = 1 face by 0.1: the Hausdorff distance is ≈ 0.1.
        assert!((ab.hausdorff - 0.1).abs() < 0.03, "{}", ab.hausdorff);
    }

    #[test]
    fn samples_lie_on_the_surface_and_are_seeded() {
        let m = unit_cube();
        let a = sample_surface(&m, 500, 9).unwrap();
        assert_eq!(a, sample_surface(&m, 500, 9).unwrap());
        for p in &a {
            let on_face = p
                .iter()
                .any(|&x| x.abs() < 1e-12 || (x - 1.0).abs() < 1e-12);
            assert!(on_face && p.iter().all(|&x| (-1e-12..=1.0 + 1e-12).contains(&x)));
        }
    }
}
