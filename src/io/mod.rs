//! Reading and writing point clouds (PLY, PCD, XYZ/TXT) and triangle meshes (PLY, OBJ, STL).
//!
//! The format is chosen by extension and confirmed by sniffing the first bytes: a file that
//! starts with a PLY or PCD magic line is read as that format whatever its name, a `.ply` file
//! without the magic line is a malformed PLY, and anything else is read as text XYZ. Every
//! reader reads the whole file into memory and parses the byte slice; every reader returns a
//! typed [`Error`] naming the file and the problem (never a panic, never an allocation sized by
//! an untrusted header); every writer is atomic (see [`crate::atomic`]).

use crate::atomic::write_atomic;
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;
use std::io::Write;
use std::path::Path;

pub mod obj;
pub mod pcd;
pub mod ply;
pub mod stl;
pub mod xyz;

pub use pcd::PcdEncoding;
pub use ply::PlyEncoding;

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

/// What to do with stored normals that are not unit vectors.
///
/// Every stage downstream assumes unit normals, so a file whose normals are far from unit length
/// (Open3D's `test_sample_wrong_format.ply` stores `(0.0037, 0, -4.16)`) is refused by default
/// rather than silently producing wrong angles. Zero and NaN normals mean "undefined" and are
/// always accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NormalPolicy {
    /// A normal whose length differs from 1 by more than [`NORMAL_TOLERANCE`] is an error.
    #[default]
    Error,
    /// Keep the stored values as they are.
    Keep,
    /// Rescale every non-zero finite normal to unit length.
    Normalize,
}

/// Largest accepted deviation of a stored normal's length from 1 under [`NormalPolicy::Error`].
pub const NORMAL_TOLERANCE: f64 = 0.05;

/// Options for [`read_cloud_with`].
#[derive(Debug, Clone, Default)]
pub struct ReadOptions {
    /// Treatment of non-finite points.
    pub nan: NanPolicy,
    /// Treatment of non-unit normals.
    pub normals: NormalPolicy,
}

/// A file format Pomona reads or writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    /// Stanford PLY (ascii, binary little or big endian).
    Ply,
    /// PCL's PCD (ascii, binary, binary_compressed).
    Pcd,
    /// Whitespace- or comma-separated text, one point per line (`.xyz`, `.txt`, `.csv`, `.pts`).
    Xyz,
    /// Wavefront OBJ mesh.
    Obj,
    /// STL mesh (binary or ascii).
    Stl,
}

impl Format {
    /// Short upper-case name used in messages ("PLY", "PCD", …).
    pub fn name(self) -> &'static str {
        match self {
            Format::Ply => "PLY",
            Format::Pcd => "PCD",
            Format::Xyz => "XYZ",
            Format::Obj => "OBJ",
            Format::Stl => "STL",
        }
    }

    /// The format a file name's extension stands for, if any (case-insensitive).
    pub fn from_extension(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "ply" => Some(Format::Ply),
            "pcd" => Some(Format::Pcd),
            "xyz" | "txt" | "csv" | "pts" | "xyzrgb" | "xyzn" | "asc" => Some(Format::Xyz),
            "obj" => Some(Format::Obj),
            "stl" => Some(Format::Stl),
            _ => None,
        }
    }
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The format announced by a file's first bytes, when they carry a magic line.
pub fn sniff(bytes: &[u8]) -> Option<Format> {
    let head = &bytes[..bytes.len().min(512)];
    if head.starts_with(b"ply\n") || head.starts_with(b"ply\r\n") || head.starts_with(b"ply \n") {
        return Some(Format::Ply);
    }
    // PCD: the optional "# .PCD" comment, else the first keyword line.
    let text = String::from_utf8_lossy(head);
    for line in text.lines() {
        let l = line.trim_start();
        if l.is_empty() {
            continue;
        }
        if l.starts_with("# .PCD") {
            return Some(Format::Pcd);
        }
        if l.starts_with('#') {
            continue;
        }
        if l.starts_with("VERSION") || l.starts_with("FIELDS") {
            return Some(Format::Pcd);
        }
        break;
    }
    if head.starts_with(b"solid ") || head == b"solid" {
        return Some(Format::Stl);
    }
    None
}

/// Chooses the format of `path` from its extension, confirmed by its first bytes.
///
/// A PLY or PCD magic line wins over the extension (a PCD saved as `.txt` is still read as
/// PCD); a `.ply`/`.pcd` name without its magic is read as that format so the reader reports
/// what is wrong; an unknown extension falls back to text XYZ when the bytes look like text.
pub fn detect_format(path: &Path, bytes: &[u8]) -> Result<Format> {
    let by_ext = Format::from_extension(path);
    let by_magic = sniff(bytes);
    match (by_ext, by_magic) {
        (Some(Format::Stl), _) => Ok(Format::Stl),
        (Some(Format::Obj), _) => Ok(Format::Obj),
        (_, Some(m @ (Format::Ply | Format::Pcd))) => Ok(m),
        (Some(e), _) => Ok(e),
        (None, Some(m)) => Ok(m),
        (None, None) => {
            let head = &bytes[..bytes.len().min(4096)];
            let texty = !head.is_empty()
                && head
                    .iter()
                    .all(|&b| b == b'\n' || b == b'\r' || b == b'\t' || (0x20..0x7f).contains(&b));
            if texty {
                Ok(Format::Xyz)
            } else {
                Err(Error::UnknownFormat {
                    path: path.to_path_buf(),
                    detail: "no known extension (.ply, .pcd, .xyz, .txt, .obj, .stl) and no \
                             PLY/PCD magic line; the bytes are not text"
                        .into(),
                })
            }
        }
    }
}

/// What the reader learnt about a file besides its points, for `pomona info`.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceInfo {
    /// The format it was read as.
    pub format: Format,
    /// Body encoding as the header names it (`binary_little_endian`, `ascii`,
    /// `binary_compressed`, …), `text` for XYZ, `binary`/`ascii` for STL.
    pub encoding: String,
    /// PLY elements (name, declared count) in header order; empty for other formats.
    pub elements: Vec<(String, usize)>,
    /// Number of faces when the file is a mesh (OBJ, STL, PLY with a face element).
    pub faces: Option<usize>,
}

fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// Reads a point cloud, choosing the format from the extension and the header.
pub fn read_cloud(path: &Path) -> Result<PointCloud> {
    read_cloud_with(path, &ReadOptions::default())
}

/// Reads a point cloud with explicit options.
///
/// Meshes (OBJ, STL, PLY with faces) are read as the cloud of their vertices.
pub fn read_cloud_with(path: &Path, opts: &ReadOptions) -> Result<PointCloud> {
    read_cloud_info(path, opts).map(|(c, _)| c)
}

/// Reads a point cloud and reports what the file was ([`SourceInfo`]).
pub fn read_cloud_info(path: &Path, opts: &ReadOptions) -> Result<(PointCloud, SourceInfo)> {
    let bytes = read_bytes(path)?;
    let format = detect_format(path, &bytes)?;
    let mut info = SourceInfo {
        format,
        encoding: header_encoding(format, &bytes),
        elements: Vec::new(),
        faces: None,
    };
    let mut cloud = match format {
        Format::Ply => {
            let header = ply::parse_header(path, &bytes)?;
            info.elements = header.element_counts();
            info.faces = header.face_count();
            ply::read_cloud(path, &bytes, opts)?
        }
        Format::Pcd => pcd::read_cloud(path, &bytes, opts)?,
        Format::Xyz => xyz::read_cloud(path, &bytes, opts)?,
        Format::Obj | Format::Stl => {
            let mesh = if format == Format::Obj {
                obj::read_mesh(path, &bytes)?
            } else {
                stl::read_mesh(path, &bytes)?
            };
            info.faces = Some(mesh.faces.len());
            let cloud = mesh_to_cloud(mesh);
            if cloud.is_empty() {
                return Err(Error::Empty {
                    path: path.to_path_buf(),
                    detail: format!("{format} file has no vertices"),
                });
            }
            apply_nan_policy(path, cloud, opts.nan)?
        }
    };
    check_normals(path, format, &mut cloud, opts.normals)?;
    cloud.validate().map_err(|e| Error::Malformed {
        path: path.to_path_buf(),
        format: format.name(),
        detail: e.to_string(),
    })?;
    Ok((cloud, info))
}

/// The body encoding named in a PLY `format` line or a PCD `DATA` line.
fn header_encoding(format: Format, bytes: &[u8]) -> String {
    let head = String::from_utf8_lossy(&bytes[..bytes.len().min(8192)]);
    match format {
        Format::Ply => head
            .lines()
            .find_map(|l| l.strip_prefix("format "))
            .and_then(|r| r.split_whitespace().next())
            .unwrap_or("unknown")
            .to_string(),
        Format::Pcd => head
            .lines()
            .find_map(|l| l.strip_prefix("DATA "))
            .map(|r| r.trim().to_string())
            .unwrap_or_else(|| "unknown".into()),
        Format::Xyz | Format::Obj => "text".into(),
        Format::Stl => {
            if stl::is_ascii(bytes) {
                "ascii".into()
            } else {
                "binary".into()
            }
        }
    }
}

fn mesh_to_cloud(mesh: TriangleMesh) -> PointCloud {
    PointCloud {
        positions: mesh.vertices,
        colors: mesh.vertex_colors,
        normals: mesh.vertex_normals,
        position_kind: Some(crate::cloud::ScalarKind::F64),
        ..Default::default()
    }
}

/// Applies a [`NanPolicy`] to an unorganised cloud just read from `path`.
///
/// `Auto` and `Error` refuse the first non-finite point; `Drop` removes them and records
/// `source_index`; `Keep` leaves the cloud as is. Shared by the PLY, XYZ and mesh readers.
pub(crate) fn apply_nan_policy(
    path: &Path,
    cloud: PointCloud,
    policy: NanPolicy,
) -> Result<PointCloud> {
    let Some(first) = cloud.first_non_finite() else {
        return Ok(cloud);
    };
    match policy {
        NanPolicy::Keep => Ok(cloud),
        NanPolicy::Auto | NanPolicy::Error => Err(Error::NonFinite {
            path: path.to_path_buf(),
            index: first,
            value: cloud.positions[first],
        }),
        NanPolicy::Drop => {
            let keep: Vec<usize> = (0..cloud.len())
                .filter(|&i| cloud.positions[i].iter().all(|v| v.is_finite()))
                .collect();
            if keep.is_empty() {
                return Err(Error::Empty {
                    path: path.to_path_buf(),
                    detail: "every point has a non-finite coordinate".into(),
                });
            }
            Ok(cloud.select(&keep))
        }
    }
}

/// Enforces the [`NormalPolicy`] on a cloud read from `path`.
fn check_normals(
    path: &Path,
    format: Format,
    cloud: &mut PointCloud,
    policy: NormalPolicy,
) -> Result<()> {
    let Some(normals) = cloud.normals.as_mut() else {
        return Ok(());
    };
    match policy {
        NormalPolicy::Keep => Ok(()),
        NormalPolicy::Normalize => {
            for n in normals.iter_mut() {
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                if len.is_finite() && len > 0.0 {
                    *n = [n[0] / len, n[1] / len, n[2] / len];
                }
            }
            Ok(())
        }
        NormalPolicy::Error => {
            for (i, n) in normals.iter().enumerate() {
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                if len.is_finite() && len > 0.0 && (len - 1.0).abs() > NORMAL_TOLERANCE {
                    let row = cloud.source_index.as_ref().and_then(|s| s.get(i)).copied();
                    return Err(Error::Malformed {
                        path: path.to_path_buf(),
                        format: format.name(),
                        detail: format!(
                            "point {} has normal ({}, {}, {}) of length {len:.4}, not a unit \
                             vector (read with NormalPolicy::Keep or Normalize to accept it)",
                            row.unwrap_or(i),
                            n[0],
                            n[1],
                            n[2]
                        ),
                    });
                }
            }
            Ok(())
        }
    }
}

/// Reads a triangle mesh (PLY with a face element, OBJ or STL).
pub fn read_mesh(path: &Path) -> Result<TriangleMesh> {
    let bytes = read_bytes(path)?;
    let mesh = match detect_format(path, &bytes)? {
        Format::Ply => ply::read_mesh(path, &bytes)?,
        Format::Obj => obj::read_mesh(path, &bytes)?,
        Format::Stl => stl::read_mesh(path, &bytes)?,
        f => {
            return Err(Error::Unsupported {
                path: path.to_path_buf(),
                format: f.name(),
                detail: "not a mesh format (meshes are read from PLY, OBJ and STL)".into(),
            });
        }
    };
    if mesh.vertices.is_empty() {
        return Err(Error::Empty {
            path: path.to_path_buf(),
            detail: "the mesh has no vertices".into(),
        });
    }
    Ok(mesh)
}

/// Options for [`write_cloud_with`] and [`write_mesh_with`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WriteOptions {
    /// PLY body encoding (default binary little endian).
    pub ply: PlyEncoding,
    /// PCD body encoding (default binary).
    pub pcd: PcdEncoding,
    /// Write STL as text instead of binary.
    pub stl_ascii: bool,
}

impl WriteOptions {
    /// Text encodings everywhere (PLY ascii, PCD ascii, STL ascii).
    pub fn ascii() -> Self {
        WriteOptions {
            ply: PlyEncoding::Ascii,
            pcd: PcdEncoding::Ascii,
            stl_ascii: true,
        }
    }
}

/// Writes a point cloud, choosing the format from the extension (binary PLY for `.ply`).
pub fn write_cloud(path: &Path, cloud: &PointCloud) -> Result<()> {
    write_cloud_with(path, cloud, &WriteOptions::default())
}

/// Writes a point cloud with explicit encodings; the format comes from the extension.
pub fn write_cloud_with(path: &Path, cloud: &PointCloud, opts: &WriteOptions) -> Result<()> {
    cloud.validate()?;
    let format = Format::from_extension(path).ok_or_else(|| Error::UnknownFormat {
        path: path.to_path_buf(),
        detail: "cannot choose an output format: use .ply, .pcd, .xyz, .txt or .csv".into(),
    })?;
    match format {
        Format::Ply => write_atomic(path, |w| ply::write_cloud(path, w, cloud, opts.ply)),
        Format::Pcd => write_atomic(path, |w| pcd::write_cloud(path, w, cloud, opts.pcd)),
        Format::Xyz => {
            let sep = if is_csv(path) { b',' } else { b' ' };
            write_atomic(path, |w| xyz::write_cloud(path, w, cloud, sep))
        }
        Format::Obj | Format::Stl => Err(Error::Unsupported {
            path: path.to_path_buf(),
            format: format.name(),
            detail: "point clouds are written as PLY, PCD or XYZ; this is a mesh format".into(),
        }),
    }
}

fn is_csv(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
}

/// Writes a triangle mesh as PLY, OBJ or STL by extension.
pub fn write_mesh(path: &Path, mesh: &TriangleMesh) -> Result<()> {
    write_mesh_with(path, mesh, &WriteOptions::default())
}

/// Writes a triangle mesh as PLY, OBJ or STL by extension, with explicit encodings.
pub fn write_mesh_with(path: &Path, mesh: &TriangleMesh, opts: &WriteOptions) -> Result<()> {
    check_mesh(path, mesh)?;
    match Format::from_extension(path) {
        Some(Format::Ply) => write_atomic(path, |w| ply::write_mesh(path, w, mesh, opts.ply)),
        Some(Format::Obj) => {
            write_atomic(path, |w| obj::write_mesh(path, w as &mut dyn Write, mesh))
        }
        Some(Format::Stl) => write_atomic(path, |w| stl::write_mesh(path, w, mesh, opts.stl_ascii)),
        _ => Err(Error::UnknownFormat {
            path: path.to_path_buf(),
            detail: "cannot choose a mesh format: use .ply, .obj or .stl".into(),
        }),
    }
}

/// Checks that a mesh's faces index existing vertices and its optional arrays match.
fn check_mesh(path: &Path, mesh: &TriangleMesh) -> Result<()> {
    let n = mesh.vertices.len();
    for (name, len) in [
        ("vertex_normals", mesh.vertex_normals.as_ref().map(Vec::len)),
        ("vertex_colors", mesh.vertex_colors.as_ref().map(Vec::len)),
    ] {
        if let Some(l) = len
            && l != n
        {
            return Err(Error::InvalidInput(format!(
                "{}: mesh attribute `{name}` has {l} entries for {n} vertices",
                path.display()
            )));
        }
    }
    if let Some((i, f)) = mesh
        .faces
        .iter()
        .enumerate()
        .find(|(_, f)| f.iter().any(|&v| v as usize >= n))
    {
        return Err(Error::InvalidInput(format!(
            "{}: face {i} {f:?} indexes beyond the {n} vertices",
            path.display()
        )));
    }
    Ok(())
}

/// Io-error mapping for writers: `w.write_all(..).map_err(wio(path))`.
pub(crate) fn wio(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |e| Error::io(path, e)
}

/// Per-channel statistics of colours in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelStats {
    /// Mean value.
    pub mean: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

/// What `pomona info` reports about a cloud: counts, attribute list, bounds, colour statistics
/// and the label histogram. Computed by [`summarize`], printed by the CLI.
#[derive(Debug, Clone, PartialEq)]
pub struct CloudSummary {
    /// Number of points.
    pub points: usize,
    /// Points with a NaN or infinite coordinate.
    pub non_finite: usize,
    /// Attributes present, as (name, storage type) pairs in writer order.
    pub attributes: Vec<(String, String)>,
    /// Axis-aligned bounds over finite points.
    pub bounds: Option<([f64; 3], [f64; 3])>,
    /// Red, green and blue statistics, when there are colours.
    pub colors: Option<[ChannelStats; 3]>,
    /// Number of points per label (sorted by label), when there are labels.
    pub labels: Option<Vec<(i32, usize)>>,
    /// Number of distinct instance ids, when there are instances.
    pub instances: Option<usize>,
    /// Normals whose length differs from 1 by more than [`NORMAL_TOLERANCE`] (zero/NaN excluded).
    pub non_unit_normals: Option<usize>,
}

fn kind_label(k: crate::cloud::ScalarKind) -> String {
    ply::kind_name(k).to_string()
}

/// Summarises a cloud for display.
pub fn summarize(cloud: &PointCloud) -> CloudSummary {
    use crate::cloud::ScalarKind;
    let pk = cloud.position_kind.unwrap_or(ScalarKind::F32);
    let mut attributes = vec![("x y z".to_string(), kind_label(pk))];
    if cloud.normals.is_some() {
        attributes.push(("nx ny nz".into(), "float".into()));
    }
    if cloud.colors.is_some() {
        let t = if cloud.float_colors { "float" } else { "uchar" };
        attributes.push(("red green blue".into(), t.into()));
    }
    if cloud.curvature.is_some() {
        attributes.push(("curvature".into(), "float".into()));
    }
    if cloud.labels.is_some() {
        attributes.push(("label".into(), "int".into()));
    }
    if cloud.instances.is_some() {
        attributes.push(("instance".into(), "int".into()));
    }
    for f in &cloud.fields {
        attributes.push((f.name.clone(), kind_label(f.kind)));
    }
    let colors = cloud.colors.as_ref().filter(|c| !c.is_empty()).map(|c| {
        let mut out = [ChannelStats {
            mean: 0.0,
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
        }; 3];
        for p in c {
            for (s, &v) in out.iter_mut().zip(p) {
                s.mean += v;
                s.min = s.min.min(v);
                s.max = s.max.max(v);
            }
        }
        for s in &mut out {
            s.mean /= c.len() as f64;
        }
        out
    });
    let labels = cloud.labels.as_ref().map(|l| {
        let mut h = std::collections::BTreeMap::<i32, usize>::new();
        for &v in l {
            *h.entry(v).or_default() += 1;
        }
        h.into_iter().collect()
    });
    let instances = cloud.instances.as_ref().map(|l| {
        let mut v = l.clone();
        v.sort_unstable();
        v.dedup();
        v.len()
    });
    let non_unit_normals = cloud.normals.as_ref().map(|n| {
        n.iter()
            .filter(|n| {
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                len.is_finite() && len > 0.0 && (len - 1.0).abs() > NORMAL_TOLERANCE
            })
            .count()
    });
    CloudSummary {
        points: cloud.len(),
        non_finite: cloud
            .positions
            .iter()
            .filter(|p| !p.iter().all(|v| v.is_finite()))
            .count(),
        attributes,
        bounds: cloud.bounds(),
        colors,
        labels,
        instances,
        non_unit_normals,
    }
}
