//! Reading and writing point clouds (PLY, PCD, XYZ/TXT) and triangle meshes (PLY, OBJ, STL).
//!
//! The format is chosen by extension and confirmed by sniffing the first bytes. Every reader
//! returns a typed [`Error`] naming the file and the problem; every writer is atomic
//! (see [`crate::atomic`]).

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;
use std::path::Path;

pub mod obj;
pub mod pcd;

/// What to do with points whose coordinates are NaN or infinite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NanPolicy {
    /// Organised clouds (depth images): drop them and record `source_index`; unorganised: error.
    #[default]
    Auto,
    /// Always an error naming the first bad row.
    Error,
    /// Drop them, recording each kept point's source row in `source_index`.
    Drop,
    /// Keep them in place (organised clouds keep their width × height).
    Keep,
}

/// Options for [`read_cloud_with`].
#[derive(Debug, Clone, Default)]
pub struct ReadOptions {
    /// Treatment of non-finite points.
    pub nan: NanPolicy,
}

/// Reads a point cloud, choosing the format from the extension and the header.
pub fn read_cloud(path: &Path) -> Result<PointCloud> {
    read_cloud_with(path, &ReadOptions::default())
}

/// Reads a point cloud with explicit options.
pub fn read_cloud_with(path: &Path, _opts: &ReadOptions) -> Result<PointCloud> {
    Err(Error::UnknownFormat {
        path: path.to_path_buf(),
        detail: "readers not yet implemented".into(),
    })
}

/// Writes a point cloud, choosing the format from the extension (binary PLY for `.ply`).
pub fn write_cloud(path: &Path, _cloud: &PointCloud) -> Result<()> {
    Err(Error::UnknownFormat {
        path: path.to_path_buf(),
        detail: "writers not yet implemented".into(),
    })
}

/// Writes a triangle mesh as PLY, OBJ or STL by extension.
pub fn write_mesh(path: &Path, _mesh: &TriangleMesh) -> Result<()> {
    Err(Error::UnknownFormat {
        path: path.to_path_buf(),
        detail: "writers not yet implemented".into(),
    })
}
