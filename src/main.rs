//! The `pomona` command: parse arguments, call the library, print. Nothing else lives here.

mod cli;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Coloured fruit-tree point clouds → apple / branch / leaf, fruit locations, turntable meshes.
#[derive(Parser)]
#[command(name = "pomona", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the main job on the embedded default data and print a summary.
    Demo(cli::demo::Args),
    /// Describe a cloud file: format, point count, fields, bounds, colour statistics.
    Info(cli::info::Args),
    /// Convert a cloud between PLY, PCD and XYZ/TXT (format chosen by extension).
    Convert(cli::convert::Args),
    /// Depth pass-through, outlier removal, voxel grid and normals.
    Preprocess(cli::preprocess::Args),
    /// Generate synthetic orchard scenes, datasets and turntable scans with ground truth.
    Synth(cli::synth::Args),
    /// Segment a coloured cloud (PCL RegionGrowingRGB, seed-002 RGB growing, R−G Otsu, Euclidean).
    Segment(cli::segment::Args),
    /// Describe every segment (Color-FPFH, FPFH, VFH or ESF) and write the rows as CSV.
    Features(cli::features::Args),
    /// Turntable reconstruction: silhouettes or RGB-D frames → closed mesh.
    Reconstruct(cli::reconstruct::Args),
    /// Train a classifier on a labelled dataset (manifest, labelled scenes or class folders).
    Train(cli::train::Args),
    /// Classify every point of a scan with a trained model (preprocess → segment → describe → classify).
    Predict(cli::predict::Args),
    /// Locate every apple of a scan: centre, radius, visible fraction, blocked flag (RANSAC spheres).
    Fruits(cli::fruits::Args),
    /// Evaluate a model on a test dataset: HTML/Markdown report, CSV/JSON tables, P-R curves, plots.
    Report(cli::report::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => cli::demo::run(a),
        Command::Info(a) => cli::info::run(a),
        Command::Convert(a) => cli::convert::run(a),
        Command::Preprocess(a) => cli::preprocess::run(a),
        Command::Synth(a) => cli::synth::run(a),
        Command::Reconstruct(a) => cli::reconstruct::run(a),
        Command::Segment(a) => cli::segment::run(a),
        Command::Features(a) => cli::features::run(a),
        Command::Train(a) => cli::train::run(a),
        Command::Predict(a) => cli::predict::run(a),
        Command::Fruits(a) => cli::fruits::run(a),
        Command::Report(a) => cli::report::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if cli::is_broken_pipe(&e) {
                return ExitCode::SUCCESS;
            }
            eprintln!("pomona: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
