//! Marching cubes on a dense scalar grid, without a case table (ALGORITHMS.md §12.1,
//! iso-surface step).
//!
//! Each cube's iso-contour is traced face by face: on every cube face the sign changes are
//! joined into directed segments, the ambiguous face (two diagonal corners inside) is resolved
//! by the asymptotic decider (the bilinear saddle value), and the segments of a cube close into
//! loops that become polygons. A face's segments depend only on that face's four values, so the
//! two cubes sharing it produce the same segments in opposite directions: the surface is
//! watertight and consistently oriented by construction. Polygons are fanned with diagonals that
//! join cube edges not sharing a face (no other cube can produce such an edge); when no such fan
//! exists a centre vertex is added.
//!
//! Convention: a grid node is *inside* when its value is strictly greater than `iso`, and faces
//! are counter-clockwise seen from the outside (normals point towards lower values).

use rayon::prelude::*;

/// A triangle mesh in grid coordinates (node (i, j, k) is at (i, j, k)).
#[derive(Debug, Clone, Default)]
pub struct GridSurface {
    /// Vertex positions in grid units.
    pub vertices: Vec<[f64; 3]>,
    /// Counter-clockwise triangles seen from outside.
    pub faces: Vec<[u32; 3]>,
}

/// The 4 corners of each cube face, counter-clockwise seen from outside the cube.
/// Corner c = dx + 2·dy + 4·dz.
const FACES: [[usize; 4]; 6] = [
    [0, 4, 6, 2], // x = 0
    [1, 3, 7, 5], // x = 1
    [0, 1, 5, 4], // y = 0
    [2, 6, 7, 3], // y = 1
    [0, 2, 3, 1], // z = 0
    [4, 5, 7, 6], // z = 1
];

/// Local cube edge id (0..12) of the edge joining corners `a` and `b` (differing in one bit):
/// axis·4 + the two other corner bits.
const fn local_edge(a: usize, b: usize) -> usize {
    let lo = if a < b { a } else { b };
    let bit = a ^ b;
    let axis = if bit == 1 {
        0
    } else if bit == 2 {
        1
    } else {
        2
    };
    // The two bits of `lo` other than `axis`, packed.
    let others = match axis {
        0 => lo >> 1,
        1 => (lo & 1) | ((lo >> 2) << 1),
        _ => lo & 3,
    };
    axis * 4 + others
}

/// Axis and lower corner of local edge `e`.
const fn edge_geometry(e: usize) -> (usize, usize) {
    let axis = e / 4;
    let o = e % 4;
    let lo = match axis {
        0 => o << 1,
        1 => (o & 1) | ((o >> 1) << 2),
        _ => o,
    };
    (axis, lo)
}

/// Whether two local edges lie on a common cube face.
fn share_face(e1: usize, e2: usize) -> bool {
    FACES.iter().any(|f| {
        let on = |e: usize| (0..4).any(|k| local_edge(f[k], f[(k + 1) % 4]) == e);
        on(e1) && on(e2)
    })
}

/// One polygon of a cube: global edge ids of its vertices, in order.
type Polygon = Vec<u64>;

/// Where a surface vertex is placed on a grid edge whose two end values straddle the iso-value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum EdgeFit {
    /// Linear interpolation of the two end values (classic marching cubes; exact when the field
    /// is piecewise linear along the edge).
    #[default]
    Linear,
    /// The root of the cubic Hermite interpolant through the two end values, with slopes from
    /// central differences over the neighbouring nodes along the edge's axis (one-sided at the
    /// grid border). For a smooth field sampled on the grid this removes the linear fit's
    /// O(h²·f''/f') bias; PoissonRecon's non-linear fit (Open3D `linear_fit=False`) does the
    /// same. Falls back to the linear fit when the interpolant is not monotone on the edge.
    Hermite,
}

/// Extracts the `iso` surface of `values` (x fastest: index = (k·ny + j)·nx + i) on a grid of
/// `dims = [nx, ny, nz]` nodes. Cubes containing a non-finite value are skipped.
pub fn marching_cubes(values: &[f32], dims: [usize; 3], iso: f32) -> GridSurface {
    marching_cubes_fit(values, dims, iso, EdgeFit::Linear)
}

/// [`marching_cubes`] with a choice of vertex placement on the edges ([`EdgeFit`]). The
/// topology (faces) does not depend on `fit`: only vertex positions along their edges do.
pub fn marching_cubes_fit(values: &[f32], dims: [usize; 3], iso: f32, fit: EdgeFit) -> GridSurface {
    let [nx, ny, nz] = dims;
    if nx < 2 || ny < 2 || nz < 2 || values.len() != nx * ny * nz {
        return GridSurface::default();
    }
    let mut shares = [[false; 12]; 12];
    for (a, row) in shares.iter_mut().enumerate() {
        for (b, s) in row.iter_mut().enumerate() {
            *s = share_face(a, b);
        }
    }
    let corner_offset: [usize; 8] =
        std::array::from_fn(|c| (c & 1) + ((c >> 1) & 1) * nx + ((c >> 2) & 1) * nx * ny);
    let isof = f64::from(iso);
    // Per cube layer: triangles as (edge id or centre marker) triples, and centre polygons.
    let layers: Vec<(Vec<[u64; 3]>, Vec<Polygon>)> = (0..nz - 1)
        .into_par_iter()
        .map(|k| {
            let mut tris = Vec::new();
            let mut centres: Vec<Polygon> = Vec::new();
            for j in 0..ny - 1 {
                for i in 0..nx - 1 {
                    let base = (k * ny + j) * nx + i;
                    let mut v = [0f64; 8];
                    let mut mask = 0u8;
                    let mut finite = true;
                    for c in 0..8 {
                        let x = values[base + corner_offset[c]];
                        finite &= x.is_finite();
                        v[c] = f64::from(x) - isof;
                        if x > iso {
                            mask |= 1 << c;
                        }
                    }
                    if mask == 0 || mask == 255 || !finite {
                        continue;
                    }
                    cube_polygons(&v, mask, &shares, base, &mut tris, &mut centres);
                }
            }
            (tris, centres)
        })
        .collect();
    assemble(values, dims, iso, fit, layers)
}

/// Traces the loops of one cube and appends its triangles (global edge ids; `u64::MAX - n`
/// marks the centre of the n-th centre polygon of this layer).
fn cube_polygons(
    v: &[f64; 8],
    mask: u8,
    shares: &[[bool; 12]; 12],
    base: usize,
    tris: &mut Vec<[u64; 3]>,
    centres: &mut Vec<Polygon>,
) {
    let inside = |c: usize| mask & (1 << c) != 0;
    let mut next = [usize::MAX; 12];
    for f in &FACES {
        let cross: [bool; 4] = std::array::from_fn(|k| inside(f[k]) != inside(f[(k + 1) % 4]));
        let n = cross.iter().filter(|&&c| c).count();
        let e = |k: usize| local_edge(f[k % 4], f[(k + 1) % 4]);
        // out→in crossings: c_k outside, c_{k+1} inside.
        let out_in = |k: usize| cross[k] && !inside(f[k]);
        if n == 2 {
            let s = (0..4).find(|&k| out_in(k));
            let t = (0..4).find(|&k| cross[k] && inside(f[k]));
            if let (Some(s), Some(t)) = (s, t) {
                next[e(s)] = e(t);
            }
        } else if n == 4 {
            // Inside corners c_a and c_{a+2}: connected iff f_a·f_{a+2} > f_{a+1}·f_{a+3}.
            let a = if inside(f[0]) { 0 } else { 1 };
            let connected = v[f[a]] * v[f[a + 2]] > v[f[(a + 1) % 4]] * v[f[(a + 3) % 4]];
            for k in (0..4).filter(|&k| out_in(k)) {
                let t = if connected { k + 3 } else { k + 1 };
                next[e(k)] = e(t);
            }
        }
    }
    let mut seen = [false; 12];
    for start in 0..12 {
        if next[start] == usize::MAX || seen[start] {
            continue;
        }
        let mut lp: Vec<usize> = Vec::with_capacity(8);
        let mut e = start;
        while e != usize::MAX && !seen[e] {
            seen[e] = true;
            lp.push(e);
            e = next[e];
        }
        if lp.len() < 3 {
            continue;
        }
        emit_polygon(&lp, shares, base, tris, centres);
    }
}

/// Encodes a cube-local edge as (cube origin node index)·12 + local edge; `assemble`, which knows
/// the grid size, turns it into a global edge id.
fn encode(base: usize, e: usize) -> u64 {
    base as u64 * 12 + e as u64
}

fn emit_polygon(
    lp: &[usize],
    shares: &[[bool; 12]; 12],
    base: usize,
    tris: &mut Vec<[u64; 3]>,
    centres: &mut Vec<Polygon>,
) {
    let m = lp.len();
    if m == 3 {
        tris.push([
            encode(base, lp[0]),
            encode(base, lp[1]),
            encode(base, lp[2]),
        ]);
        return;
    }
    for s in 0..m {
        let ok = (2..m - 1).all(|j| !shares[lp[s]][lp[(s + j) % m]]);
        if ok {
            for j in 1..m - 1 {
                tris.push([
                    encode(base, lp[s]),
                    encode(base, lp[(s + j) % m]),
                    encode(base, lp[(s + j + 1) % m]),
                ]);
            }
            return;
        }
    }
    let id = u64::MAX - centres.len() as u64;
    let poly: Polygon = lp.iter().map(|&e| encode(base, e)).collect();
    for w in 0..m {
        tris.push([poly[w], poly[(w + 1) % m], id]);
    }
    centres.push(poly);
}

/// Turns cube-local edge codes into shared vertices and builds the mesh.
fn assemble(
    values: &[f32],
    dims: [usize; 3],
    iso: f32,
    fit: EdgeFit,
    layers: Vec<(Vec<[u64; 3]>, Vec<Polygon>)>,
) -> GridSurface {
    let [nx, ny, nz] = dims;
    let corner_offset: [usize; 8] =
        std::array::from_fn(|c| (c & 1) + ((c >> 1) & 1) * nx + ((c >> 2) & 1) * nx * ny);
    // Cube-local code → global edge id (lower node index · 3 + axis).
    let to_global = |code: u64| -> u64 {
        let base = (code / 12) as usize;
        let (axis, lo) = edge_geometry((code % 12) as usize);
        (base + corner_offset[lo]) as u64 * 3 + axis as u64
    };
    let mut edges: Vec<u64> = layers
        .par_iter()
        .flat_map_iter(|(t, _)| {
            t.iter()
                .flat_map(|tri| tri.iter().copied())
                .filter(|&c| c < u64::MAX / 2)
                .map(to_global)
        })
        .collect();
    edges.par_sort_unstable();
    edges.dedup();
    let step = [1usize, nx, nx * ny];
    let isof = f64::from(iso);
    let mut vertices: Vec<[f64; 3]> = edges
        .par_iter()
        .map(|&g| {
            let node = (g / 3) as usize;
            let axis = (g % 3) as usize;
            let a = f64::from(values[node]);
            let b = f64::from(values[node + step[axis]]);
            let i = node % nx;
            let j = (node / nx) % ny;
            let k = node / (nx * ny);
            let linear = if b != a {
                ((isof - a) / (b - a)).clamp(0.0, 1.0)
            } else {
                0.5
            };
            let t = match fit {
                EdgeFit::Linear => linear,
                EdgeFit::Hermite => {
                    let pos = [i, j, k][axis];
                    let len = [nx, ny, nz][axis];
                    let s = step[axis];
                    let before = (pos > 0).then(|| f64::from(values[node - s]));
                    let after = (pos + 2 < len).then(|| f64::from(values[node + 2 * s]));
                    hermite_root(
                        a - isof,
                        b - isof,
                        before.map(|v| v - isof),
                        after.map(|v| v - isof),
                    )
                    .unwrap_or(linear)
                }
            };
            let mut p = [i as f64, j as f64, k as f64];
            p[axis] += t;
            p
        })
        .collect();
    let index_of = |code: u64| -> u32 {
        let g = to_global(code);
        edges.binary_search(&g).unwrap_or(0) as u32
    };
    let mut faces = Vec::new();
    for (tris, centres) in &layers {
        let first_centre = vertices.len();
        for poly in centres {
            let mut c = [0.0; 3];
            for &code in poly {
                let p = vertices[index_of(code) as usize];
                for d in 0..3 {
                    c[d] += p[d];
                }
            }
            vertices.push(c.map(|x| x / poly.len() as f64));
        }
        faces.extend(tris.iter().map(|t| {
            t.map(|code| {
                if code >= u64::MAX / 2 {
                    (first_centre + (u64::MAX - code) as usize) as u32
                } else {
                    index_of(code)
                }
            })
        }));
    }
    GridSurface { vertices, faces }
}

/// Root in [0, 1] of the cubic Hermite interpolant with end values `a`, `b` (opposite signs)
/// and slopes from central differences (`before` = value at −1, `after` = value at 2; one-sided
/// differences when absent). `None` when the cubic is not monotone on [0, 1] (its root would be
/// ambiguous) or a value is not finite.
fn hermite_root(a: f64, b: f64, before: Option<f64>, after: Option<f64>) -> Option<f64> {
    let d0 = before.map_or(b - a, |m| 0.5 * (b - m));
    let d1 = after.map_or(b - a, |p| 0.5 * (p - a));
    if !(a.is_finite() && b.is_finite() && d0.is_finite() && d1.is_finite()) {
        return None;
    }
    // H(t) = c0 + c1 t + c2 t² + c3 t³.
    let (c0, c1) = (a, d0);
    let c2 = 3.0 * (b - a) - 2.0 * d0 - d1;
    let c3 = 2.0 * (a - b) + d0 + d1;
    // Monotone on [0, 1] iff H' = c1 + 2 c2 t + 3 c3 t² keeps the sign of b − a there: check the
    // ends and the interior extremum of H'.
    let dir = (b - a).signum();
    let dh = |t: f64| c1 + 2.0 * c2 * t + 3.0 * c3 * t * t;
    let mut ok = dh(0.0) * dir >= 0.0 && dh(1.0) * dir >= 0.0;
    if c3 != 0.0 {
        let te = -c2 / (3.0 * c3);
        if te > 0.0 && te < 1.0 {
            ok &= dh(te) * dir >= 0.0;
        }
    }
    if !ok {
        return None;
    }
    let h = |t: f64| ((c3 * t + c2) * t + c1) * t + c0;
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if (h(mid) > 0.0) == (a > 0.0) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(0.5 * (lo + hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere_grid(n: usize, r: f64, c: [f64; 3]) -> Vec<f32> {
        let mut v = vec![0f32; n * n * n];
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let d = ((i as f64 - c[0]).powi(2)
                        + (j as f64 - c[1]).powi(2)
                        + (k as f64 - c[2]).powi(2))
                    .sqrt();
                    v[(k * n + j) * n + i] = (r - d) as f32;
                }
            }
        }
        v
    }

    fn mesh_of(s: &GridSurface) -> crate::mesh::TriangleMesh {
        crate::mesh::TriangleMesh {
            vertices: s.vertices.clone(),
            faces: s.faces.clone(),
            vertex_normals: None,
            vertex_colors: None,
        }
    }

    #[test]
    fn edge_tables_are_consistent() {
        for e in 0..12 {
            let (axis, lo) = edge_geometry(e);
            assert_eq!(local_edge(lo, lo | (1 << axis)), e);
        }
        // Every face lists 4 distinct edges, every edge lies on exactly 2 faces.
        let mut count = [0; 12];
        for f in &FACES {
            for k in 0..4 {
                count[local_edge(f[k], f[(k + 1) % 4])] += 1;
            }
        }
        assert!(count.iter().all(|&c| c == 2));
    }

    #[test]
    fn sphere_is_watertight_outward_and_close_in_volume() {
        let r = 9.3;
        let s = marching_cubes(&sphere_grid(24, r, [11.2, 11.7, 12.1]), [24; 3], 0.0);
        let m = mesh_of(&s);
        let t = m.topology();
        assert!(t.is_watertight(), "{t:?}");
        assert_eq!(t.euler_characteristic(), 2);
        let exact = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        let v = m.volume();
        assert!(v > 0.0, "outward faces give a positive volume");
        assert!((v - exact).abs() / exact < 0.01, "{v} vs {exact}");
    }

    #[test]
    fn hermite_fit_is_exact_for_quadratics_and_closer_on_a_sphere() {
        // Central differences are exact slopes for a quadratic, so the Hermite cubic reproduces
        // it and finds its root: f(x) = (x − 0.3)(x + 2) sampled at x = −1..2.
        let f = |x: f64| (x - 0.3) * (x + 2.0);
        let t = hermite_root(f(0.0), f(1.0), Some(f(-1.0)), Some(f(2.0))).unwrap();
        assert!((t - 0.3).abs() < 1e-9, "{t}");
        // On a cubic the slopes are only approximate: the root is still closer than the linear
        // fit's. f(x) = (x − 0.3)·(1 + x²/4): linear gives 0.255, Hermite about 0.278.
        let f = |x: f64| (x - 0.3) * (1.0 + 0.25 * x * x);
        let t = hermite_root(f(0.0), f(1.0), Some(f(-1.0)), Some(f(2.0))).unwrap();
        let linear = f(0.0) / (f(0.0) - f(1.0));
        assert!(
            (t - 0.3).abs() < 0.6 * (linear - 0.3).abs(),
            "{t} vs {linear}"
        );
        // On a sampled signed distance the Hermite vertices lie closer to the sphere.
        let (r, c) = (6.3, [9.2, 9.7, 10.1]);
        let g = sphere_grid(20, r, c);
        let err = |s: &GridSurface| {
            s.vertices
                .iter()
                .map(|v| ((0..3).map(|a| (v[a] - c[a]).powi(2)).sum::<f64>().sqrt() - r).abs())
                .sum::<f64>()
                / s.vertices.len() as f64
        };
        let lin = marching_cubes_fit(&g, [20; 3], 0.0, EdgeFit::Linear);
        let her = marching_cubes_fit(&g, [20; 3], 0.0, EdgeFit::Hermite);
        assert_eq!(lin.faces, her.faces);
        assert!(
            err(&her) < 0.5 * err(&lin),
            "{} vs {}",
            err(&her),
            err(&lin)
        );
    }

    #[test]
    fn every_single_cube_configuration_is_closed() {
        // All 256 sign patterns of one cube, with random magnitudes, inside a padded 4³ grid whose
        // border is outside: every mesh must be watertight.
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f64 / (1u64 << 31) as f64) as f32
        };
        for trial in 0..4 {
            for mask in 1u32..256 {
                let mut g = vec![-1f32; 64];
                for c in 0..8 {
                    let (i, j, k) = (1 + (c & 1), 1 + ((c >> 1) & 1), 1 + ((c >> 2) & 1));
                    let mag = 0.05 + rnd();
                    g[(k * 4 + j) * 4 + i] = if mask & (1 << c) != 0 { mag } else { -mag };
                }
                let s = marching_cubes(&g, [4; 3], 0.0);
                let m = mesh_of(&s);
                let t = m.topology();
                assert!(t.is_watertight(), "mask {mask} trial {trial}: {t:?}");
                assert!(m.volume() > 0.0, "mask {mask}");
            }
        }
    }

    #[test]
    fn random_fields_stay_watertight() {
        let mut state = 7u64;
        let n = 10;
        for _ in 0..20 {
            let mut g = vec![-1f32; n * n * n];
            for k in 1..n - 1 {
                for j in 1..n - 1 {
                    for i in 1..n - 1 {
                        state = state
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        g[(k * n + j) * n + i] = ((state >> 40) as f32 / (1u64 << 24) as f32) - 0.5;
                    }
                }
            }
            let m = mesh_of(&marching_cubes(&g, [n; 3], 0.0));
            let t = m.topology();
            assert!(t.boundary_edges == 0 && t.misoriented_edges == 0, "{t:?}");
            assert!(t.non_manifold_edges == 0, "{t:?}");
            assert!(m.volume() > 0.0);
        }
    }
}
