//! Wavefront OBJ meshes (stub, owned by the turntable work).

use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;
use std::io::Write;
use std::path::Path;

/// Parses an OBJ file already read into memory (polygons are fan-triangulated).
pub fn read_mesh(path: &Path, _bytes: &[u8]) -> Result<TriangleMesh> {
    Err(Error::Unsupported {
        path: path.to_path_buf(),
        format: "OBJ",
        detail: "OBJ reader not yet implemented".into(),
    })
}

/// Writes a mesh as OBJ.
pub fn write_mesh(path: &Path, _w: &mut dyn Write, _mesh: &TriangleMesh) -> Result<()> {
    Err(Error::Unsupported {
        path: path.to_path_buf(),
        format: "OBJ",
        detail: "OBJ writer not yet implemented".into(),
    })
}
