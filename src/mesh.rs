//! [`TriangleMesh`]: what reconstruction produces and the mesh writers store.

/// An indexed triangle mesh in metres. Faces are counter-clockwise seen from outside.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriangleMesh {
    /// Vertex positions.
    pub vertices: Vec<[f64; 3]>,
    /// Triangles as vertex indices.
    pub faces: Vec<[u32; 3]>,
    /// Optional per-vertex unit normals.
    pub vertex_normals: Option<Vec<[f64; 3]>>,
    /// Optional per-vertex colours in [0, 1].
    pub vertex_colors: Option<Vec<[f64; 3]>>,
}

/// Edge-topology summary of a mesh, from [`TriangleMesh::topology`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MeshTopology {
    /// Vertices referenced by at least one face.
    pub vertices: usize,
    /// Distinct undirected edges.
    pub edges: usize,
    /// Faces.
    pub faces: usize,
    /// Edges used by exactly one face (holes).
    pub boundary_edges: usize,
    /// Edges used by more than two faces.
    pub non_manifold_edges: usize,
    /// Two-face edges whose faces traverse it in the same direction (inconsistent orientation).
    pub misoriented_edges: usize,
    /// Edges traversed a different number of times in each direction: the surface has a
    /// boundary there (as a chain), so the divergence-theorem volume is not meaningful.
    pub unbalanced_edges: usize,
}

impl MeshTopology {
    /// Euler characteristic V − E + F (2 for a closed genus-0 surface).
    pub fn euler_characteristic(&self) -> i64 {
        self.vertices as i64 - self.edges as i64 + self.faces as i64
    }

    /// True when every edge is traversed as often in each direction (a closed, consistently
    /// oriented surface, possibly with non-manifold edges): the condition for
    /// [`TriangleMesh::volume`] to be translation-invariant.
    pub fn is_closed(&self) -> bool {
        self.unbalanced_edges == 0
    }

    /// True when every edge is shared by exactly two faces with opposite orientations.
    pub fn is_watertight(&self) -> bool {
        self.boundary_edges == 0 && self.non_manifold_edges == 0 && self.misoriented_edges == 0
    }
}

impl TriangleMesh {
    /// The corner positions of face `f`, or `None` when it refers past the vertex list.
    fn corners(&self, f: &[u32; 3]) -> Option<[[f64; 3]; 3]> {
        Some([
            *self.vertices.get(f[0] as usize)?,
            *self.vertices.get(f[1] as usize)?,
            *self.vertices.get(f[2] as usize)?,
        ])
    }

    /// Area-weighted unit vertex normals: each face adds (v1 − v0) × (v2 − v0) to its three
    /// corners. Outward for a counter-clockwise closed mesh, as Poisson samples and PLY normals
    /// want. Faces with an out-of-range index are skipped; a vertex with no face gets +z.
    pub fn area_weighted_normals(&self) -> Vec<[f64; 3]> {
        use crate::vec3::{cross, dot, sub};
        let mut n = vec![[0.0; 3]; self.vertices.len()];
        for f in &self.faces {
            let Some([a, b, c]) = self.corners(f) else {
                continue;
            };
            let fn_ = cross(sub(b, a), sub(c, a));
            for &i in f {
                let v = &mut n[i as usize];
                v[0] += fn_[0];
                v[1] += fn_[1];
                v[2] += fn_[2];
            }
        }
        n.into_iter()
            .map(|a| {
                let l = dot(a, a).sqrt();
                if l > 0.0 {
                    [a[0] / l, a[1] / l, a[2] / l]
                } else {
                    [0.0, 0.0, 1.0]
                }
            })
            .collect()
    }

    /// Surface area A = ½·Σ‖(v1−v0) × (v2−v0)‖ (ALGORITHMS.md §12.4). Faces with an
    /// out-of-range index are skipped.
    pub fn area(&self) -> f64 {
        let mut sum = 0.0;
        for f in &self.faces {
            if let Some([a, b, c]) = self.corners(f) {
                let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
                let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
                let n = [
                    u[1] * v[2] - u[2] * v[1],
                    u[2] * v[0] - u[0] * v[2],
                    u[0] * v[1] - u[1] * v[0],
                ];
                sum += (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            }
        }
        0.5 * sum
    }

    /// Signed volume by the divergence theorem, V = (1/6)·Σ v0·(v1 × v2) (ALGORITHMS.md §12.4):
    /// positive for outward (counter-clockwise) faces, and meaningful only for a closed mesh
    /// (check [`TriangleMesh::topology`] first).
    pub fn volume(&self) -> f64 {
        let mut sum = 0.0;
        for f in &self.faces {
            if let Some([a, b, c]) = self.corners(f) {
                sum += a[0] * (b[1] * c[2] - b[2] * c[1])
                    + a[1] * (b[2] * c[0] - b[0] * c[2])
                    + a[2] * (b[0] * c[1] - b[1] * c[0]);
            }
        }
        sum / 6.0
    }

    /// Merges vertices with bit-identical positions (texture seams split vertices that are one
    /// point of the surface). Returns the welded mesh and, for each old vertex, its new index.
    /// The first occurrence's normal and colour are kept; faces that become degenerate (two equal
    /// corners) are dropped.
    pub fn welded_by_position(&self) -> (TriangleMesh, Vec<u32>) {
        let mut map: std::collections::HashMap<[u64; 3], u32> = std::collections::HashMap::new();
        let mut remap = Vec::with_capacity(self.vertices.len());
        let mut keep: Vec<usize> = Vec::new();
        for (i, p) in self.vertices.iter().enumerate() {
            // +0.0 and −0.0 are the same point.
            let key = p.map(|x| if x == 0.0 { 0u64 } else { x.to_bits() });
            let next = keep.len() as u32;
            let id = *map.entry(key).or_insert(next);
            if id == next {
                keep.push(i);
            }
            remap.push(id);
        }
        let pick = |a: &Option<Vec<[f64; 3]>>| {
            a.as_ref()
                .filter(|a| a.len() == self.vertices.len())
                .map(|a| keep.iter().map(|&i| a[i]).collect::<Vec<_>>())
        };
        let faces = self
            .faces
            .iter()
            .filter_map(|f| {
                let g = [
                    *remap.get(f[0] as usize)?,
                    *remap.get(f[1] as usize)?,
                    *remap.get(f[2] as usize)?,
                ];
                (g[0] != g[1] && g[1] != g[2] && g[0] != g[2]).then_some(g)
            })
            .collect();
        let mesh = TriangleMesh {
            vertices: keep.iter().map(|&i| self.vertices[i]).collect(),
            faces,
            vertex_normals: pick(&self.vertex_normals),
            vertex_colors: pick(&self.vertex_colors),
        };
        (mesh, remap)
    }

    /// Counts vertices, edges and faces and classifies every edge (boundary, non-manifold,
    /// inconsistently oriented), for the watertightness check of ALGORITHMS.md §12.3 step 7.
    pub fn topology(&self) -> MeshTopology {
        // Directed edge counts keyed by the undirected edge (lo, hi): (lo→hi uses, hi→lo uses).
        let mut edges: std::collections::HashMap<(u32, u32), (u32, u32)> =
            std::collections::HashMap::with_capacity(self.faces.len() * 3 / 2 + 1);
        let mut used = vec![false; self.vertices.len()];
        for f in &self.faces {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                if let Some(u) = used.get_mut(a as usize) {
                    *u = true;
                }
                let e = edges.entry((a.min(b), a.max(b))).or_insert((0, 0));
                if a < b {
                    e.0 += 1;
                } else {
                    e.1 += 1;
                }
            }
        }
        let mut t = MeshTopology {
            vertices: used.iter().filter(|&&u| u).count(),
            edges: edges.len(),
            faces: self.faces.len(),
            boundary_edges: 0,
            non_manifold_edges: 0,
            misoriented_edges: 0,
            unbalanced_edges: 0,
        };
        for &(f, b) in edges.values() {
            if f != b {
                t.unbalanced_edges += 1;
            }
            match f + b {
                1 => t.boundary_edges += 1,
                2 if f != 1 => t.misoriented_edges += 1,
                2 => {}
                _ => t.non_manifold_edges += 1,
            }
        }
        t
    }
}
