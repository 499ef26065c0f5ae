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
