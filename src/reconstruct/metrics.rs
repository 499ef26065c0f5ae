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
    Ok(sample_surface_faces(m, n, seed)?.0)
}

/// As [`sample_surface`] (the same points for the same seed), with the face index of every
/// sample (for its true normal, say).
pub fn sample_surface_faces(
    m: &TriangleMesh,
    n: usize,
    seed: u64,
) -> Result<(Vec<[f64; 3]>, Vec<u32>)> {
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
            let p = [0, 1, 2].map(|k| (1.0 - su) * a[k] + su * (1.0 - v) * b[k] + su * v * c[k]);
            (p, i as u32)
        })
        .unzip())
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
    Ok(summarize(&dab, &dba))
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

/// Closest point of triangle (a, b, c) to p (Ericson, Real-Time Collision Detection §5.1.5).
fn closest_on_triangle(p: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> [f64; 3] {
    let sub = |u: [f64; 3], v: [f64; 3]| [u[0] - v[0], u[1] - v[1], u[2] - v[2]];
    let dot = |u: [f64; 3], v: [f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    let at = |o: [f64; 3], u: [f64; 3], t: f64, v: [f64; 3], s: f64| {
        [0, 1, 2].map(|k| o[k] + t * u[k] + s * v[k])
    };
    let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
    let (d1, d2) = (dot(ab, ap), dot(ac, ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = sub(p, b);
    let (d3, d4) = (dot(ab, bp), dot(ac, bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return at(a, ab, d1 / (d1 - d3), ac, 0.0);
    }
    let cp = sub(p, c);
    let (d5, d6) = (dot(ab, cp), dot(ac, cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return at(a, ab, 0.0, ac, d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return at(b, sub(c, b), w, [0.0; 3], 0.0);
    }
    let denom = 1.0 / (va + vb + vc);
    at(a, ab, vb * denom, ac, vc * denom)
}

/// Exact Euclidean distance from every point to the surface of `mesh` (the nearest point on
/// any triangle, as Open3D `RaycastingScene.compute_distance` gives it). A k-d tree over the
/// face centroids finds the nearest centroid's face distance d; every face that could be
/// closer has its centroid within d + (largest centroid-to-corner distance), so those are all
/// checked.
pub fn point_mesh_distances(points: &[[f64; 3]], mesh: &TriangleMesh) -> Result<Vec<f64>> {
    let mut tris = Vec::with_capacity(mesh.faces.len());
    for f in &mesh.faces {
        let g = |i: u32| mesh.vertices.get(i as usize).copied();
        let (Some(a), Some(b), Some(c)) = (g(f[0]), g(f[1]), g(f[2])) else {
            return Err(Error::InvalidInput(format!("face {f:?} indexes no vertex")));
        };
        tris.push([a, b, c]);
    }
    if tris.is_empty() {
        return Err(Error::InvalidInput(
            "mesh without faces for a distance".into(),
        ));
    }
    let centroids: Vec<[f64; 3]> = tris
        .iter()
        .map(|t| [0, 1, 2].map(|k| (t[0][k] + t[1][k] + t[2][k]) / 3.0))
        .collect();
    let d3 = |u: [f64; 3], v: [f64; 3]| {
        ((u[0] - v[0]).powi(2) + (u[1] - v[1]).powi(2) + (u[2] - v[2]).powi(2)).sqrt()
    };
    let reach = tris
        .iter()
        .zip(&centroids)
        .map(|(t, &c)| d3(t[0], c).max(d3(t[1], c)).max(d3(t[2], c)))
        .fold(0.0, f64::max);
    let index = NeighborIndex::new(&centroids)?;
    let dist = |q: &[f64; 3], f: usize| {
        let t = tris[f];
        d3(*q, closest_on_triangle(*q, t[0], t[1], t[2]))
    };
    Ok(points
        .par_iter()
        .map(|q| {
            let (near, _) = index.search(q, Search::Knn(1));
            let Some(&f0) = near.first() else {
                return f64::INFINITY;
            };
            let d0 = dist(q, f0);
            let r = d0 + reach;
            if r <= 0.0 {
                return 0.0;
            }
            let (cands, _) = index.search(q, Search::Radius(r * (1.0 + 1e-9) + 1e-12));
            cands.iter().map(|&f| dist(q, f)).fold(d0, f64::min)
        })
        .collect())
}

/// Exact surface-to-surface distances: `n` seeded samples on each mesh, each measured to the
/// other mesh's surface (not to its samples), so the result has no sampling floor.
/// `mean_ab` is A's samples → B's surface; `chamfer_l1`, `hausdorff` and `hd95` as in
/// [`Distances`].
pub fn mesh_surface_distances(
    a: &TriangleMesh,
    b: &TriangleMesh,
    n: usize,
    seed: u64,
) -> Result<Distances> {
    let sa = sample_surface(a, n, seed)?;
    let sb = sample_surface(b, n, seed.wrapping_add(1))?;
    let dab = point_mesh_distances(&sa, b)?;
    let dba = point_mesh_distances(&sb, a)?;
    Ok(summarize(&dab, &dba))
}

fn summarize(dab: &[f64], dba: &[f64]) -> Distances {
    let mean = |d: &[f64]| d.iter().sum::<f64>() / d.len() as f64;
    let msq = |d: &[f64]| d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64;
    let max = |d: &[f64]| d.iter().copied().fold(0.0, f64::max);
    let mut pooled: Vec<f64> = dab.iter().chain(dba).copied().collect();
    pooled.sort_by(f64::total_cmp);
    let i95 = ((0.95 * pooled.len() as f64).ceil() as usize).clamp(1, pooled.len()) - 1;
    Distances {
        chamfer_l1: 0.5 * (mean(dab) + mean(dba)),
        chamfer_sq: msq(dab) + msq(dba),
        mean_ab: mean(dab),
        mean_ba: mean(dba),
        hausdorff: max(dab).max(max(dba)),
        hd95: pooled[i95],
    }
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

    #[test]
    fn exact_point_to_mesh_distance_on_the_unit_cube() {
        let m = unit_cube();
        let q = [
            [0.5, 0.5, 0.5],
            [2.0, 0.5, 0.5],
            [2.0, 2.0, 0.5],
            [2.0, 2.0, 2.0],
            [0.3, 0.9, 0.2],
        ];
        let d = point_mesh_distances(&q, &m).unwrap();
        let want = [0.5, 1.0, 2f64.sqrt(), 3f64.sqrt(), 0.1];
        for (g, w) in d.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{g} vs {w}");
        }
        // Samples of a surface lie on it: the exact distances to itself vanish.
        let s = mesh_surface_distances(&m, &m, 3000, 4).unwrap();
        assert!(s.hausdorff < 1e-12, "{}", s.hausdorff);
    }
}
