//! `pomona convert IN OUT`: rewrite a cloud (or mesh) in another format, losing nothing.
//!
//! Formats come from the extensions. Clouds go between PLY, PCD and XYZ/TXT/CSV; meshes
//! between PLY, OBJ and STL (mesh mode is chosen when either side is OBJ/STL, or with
//! `--mesh`). NaN points and non-unit normals are kept unless `--drop-nan` is given, so a
//! conversion never changes the data. The output is written to a temporary file and renamed,
//! so a failed run leaves an existing OUT untouched.

use pomona::io::{
    self, Format, NanPolicy, NormalPolicy, PcdEncoding, PlyEncoding, ReadOptions, WriteOptions,
};
use std::path::PathBuf;

/// PCD body encodings selectable on the command line.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum PcdArg {
    /// Text.
    Ascii,
    /// Packed binary.
    Binary,
    /// LZF-compressed columns.
    BinaryCompressed,
}

/// Arguments of `pomona convert`.
#[derive(clap::Args)]
pub struct Args {
    /// Input file (.ply, .pcd, .xyz, .txt, .csv, .obj, .stl).
    pub input: PathBuf,
    /// Output file; its extension chooses the format.
    pub output: PathBuf,
    /// Write text encodings (PLY ascii, PCD ascii, ascii STL).
    #[arg(long)]
    pub ascii: bool,
    /// Write binary PLY as big endian.
    #[arg(long, conflicts_with = "ascii")]
    pub big_endian: bool,
    /// PCD body encoding (overrides --ascii for PCD output).
    #[arg(long, value_enum)]
    pub pcd_encoding: Option<PcdArg>,
    /// Drop points with NaN/infinite coordinates (recording their source rows) instead of keeping them.
    #[arg(long)]
    pub drop_nan: bool,
    /// Treat the input as a triangle mesh (faces are kept).
    #[arg(long)]
    pub mesh: bool,
}

/// Runs `pomona convert`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut w = if args.ascii {
        WriteOptions::ascii()
    } else {
        WriteOptions::default()
    };
    if args.big_endian {
        w.ply = PlyEncoding::BinaryBigEndian;
    }
    if let Some(p) = args.pcd_encoding {
        w.pcd = match p {
            PcdArg::Ascii => PcdEncoding::Ascii,
            PcdArg::Binary => PcdEncoding::Binary,
            PcdArg::BinaryCompressed => PcdEncoding::BinaryCompressed,
        };
    }
    let is_mesh_fmt =
        |p: &PathBuf| matches!(Format::from_extension(p), Some(Format::Obj | Format::Stl));
    if args.mesh || is_mesh_fmt(&args.input) || is_mesh_fmt(&args.output) {
        let mesh = io::read_mesh(&args.input)?;
        io::write_mesh_with(&args.output, &mesh, &w)?;
        println!(
            "{} -> {}: {} vertices, {} faces",
            args.input.display(),
            args.output.display(),
            mesh.vertices.len(),
            mesh.faces.len()
        );
        return Ok(());
    }
    let opts = ReadOptions {
        nan: if args.drop_nan {
            NanPolicy::Drop
        } else {
            NanPolicy::Keep
        },
        normals: NormalPolicy::Keep,
    };
    let cloud = io::read_cloud_with(&args.input, &opts)?;
    io::write_cloud_with(&args.output, &cloud, &w)?;
    println!(
        "{} -> {}: {} points",
        args.input.display(),
        args.output.display(),
        cloud.len()
    );
    Ok(())
}
