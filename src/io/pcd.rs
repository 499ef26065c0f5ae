//! PCL's PCD format (stub, owned by the PCD work).

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::io::ReadOptions;
use std::io::Write;
use std::path::Path;

/// How a PCD file stores its body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PcdEncoding {
    /// Text, one point per line.
    Ascii,
    /// Packed little-endian records.
    #[default]
    Binary,
    /// Column-major records compressed with LZF.
    BinaryCompressed,
}

/// Parses a PCD file already read into memory.
pub fn read_cloud(path: &Path, _bytes: &[u8], _opts: &ReadOptions) -> Result<PointCloud> {
    Err(Error::Unsupported {
        path: path.to_path_buf(),
        format: "PCD",
        detail: "PCD reader not yet implemented".into(),
    })
}

/// Writes a cloud as PCD.
pub fn write_cloud(
    path: &Path,
    _w: &mut dyn Write,
    _cloud: &PointCloud,
    _encoding: PcdEncoding,
) -> Result<()> {
    Err(Error::Unsupported {
        path: path.to_path_buf(),
        format: "PCD",
        detail: "PCD writer not yet implemented".into(),
    })
}
