//! `pomona demo`: the main job on the embedded default scene.
//!
//! The scene is `datasets/demo/scene.ply`, compiled into the binary, so the demo runs from any
//! directory. It is a synthetic Kinect v2 view of an apple tree (tree seed 7, 1.2 m, front-lit)
//! with ground-truth labels. The demo runs the project's default preprocessing chain (depth
//! pass-through, statistical outlier removal, 5 mm voxel grid, normals) and prints what each
//! stage did and what the cloud holds before and after. Then, when the default model
//! (`models/default.json`) is present, it predicts the scene with it and prints the per-class
//! recall, precision and accuracy of the per-point labels against the ground truth
//! (`pomona::metrics`, Table 4 semantics), and the fruits located in the predicted apples.

use anyhow::Context;
use pomona::Class;
use pomona::cloud::PointCloud;
use pomona::filter::{PassThrough, PreprocessParams, StatisticalOutlier, VoxelGrid, preprocess};
use pomona::io::ReadOptions;
use pomona::normals::NormalParams;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The embedded demo scene (binary PLY with `label` and `instance`).
const DEMO_SCENE: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/datasets/demo/scene.ply"
));

/// Arguments of `pomona demo`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Also write the preprocessed cloud here (PLY/PCD/XYZ by extension).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// Runs `pomona demo`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let name = Path::new("datasets/demo/scene.ply (embedded)");
    let t = Instant::now();
    let cloud = pomona::io::ply::read_cloud(name, DEMO_SCENE, &ReadOptions::default())
        .context("reading the embedded demo scene")?;
    println!(
        "Pomona demo: synthetic Kinect v2 view of an apple tree (datasets/demo, tree seed 7, 1.2 m, front-lit)"
    );
    println!(
        "read      {:>7} points in {:.1} ms",
        cloud.len(),
        t.elapsed().as_secs_f64() * 1e3
    );
    print_classes("  ground truth", &cloud);

    let params = PreprocessParams {
        depth: Some(PassThrough::default()),
        sor: Some(StatisticalOutlier::default()),
        voxel: Some(VoxelGrid::default()),
        normals: Some(NormalParams::default()),
    };
    let t = Instant::now();
    let (out, report) = preprocess(&cloud, &params)?;
    let total = t.elapsed().as_secs_f64();
    println!("preprocess (project defaults, ALGORITHMS.md Appendix A):");
    for s in &report.stages {
        println!(
            "  {:<8} {:>7} -> {:>7} points  {:>7.1} ms  {}",
            s.name,
            s.n_in,
            s.n_out,
            s.seconds * 1e3,
            s.detail
        );
    }
    println!("  total    {:.1} ms", total * 1e3);
    print_classes("  after (majority label per voxel)", &out);
    if let Some(normals) = &out.normals {
        let defined = normals.iter().filter(|n| n[0].is_finite()).count();
        println!(
            "  normals  {defined} of {} defined, oriented toward the sensor",
            out.len()
        );
    }
    if let Some(path) = args.output {
        pomona::io::write_cloud(&path, &out)?;
        println!("wrote {}", path.display());
    }
    predict_and_locate(&cloud)
}

/// Prediction with the default model, per-class metrics against the ground truth, fruits.
fn predict_and_locate(cloud: &PointCloud) -> anyhow::Result<()> {
    use pomona::pipeline::fruits::{FruitMethod, FruitOptions, find_fruits};
    let (model, path) = match super::predict::load_model(None) {
        Ok(m) => m,
        Err(e) => {
            println!("predict: skipped ({e:#})");
            return Ok(());
        }
    };
    let t = Instant::now();
    let scene = find_fruits(
        cloud,
        Some(&model),
        &FruitOptions {
            method: FruitMethod::Model,
            ..FruitOptions::default()
        },
    )?;
    let seconds = t.elapsed().as_secs_f64();
    let Some(pred) = &scene.prediction else {
        anyhow::bail!("the model method returned no prediction");
    };
    println!(
        "predict with {} ({} segments) and locate fruits: {:.2} s",
        path.display(),
        pred.segments.len(),
        seconds
    );
    if let Some(truth) = &cloud.labels {
        let cm = pomona::pipeline::evaluate::point_confusion(truth, &pred.labels)?;
        println!(
            "  per point vs ground truth (tree points; 'other' = reached by no classified segment):"
        );
        println!("  class    recall  precision  accuracy");
        for c in Class::TREE {
            let m = cm.class_metrics(c.id() as usize)?;
            println!(
                "  {:<7} {:>6.1} % {:>8.1} % {:>8.1} %",
                c.name(),
                100.0 * m.recall.value(),
                100.0 * m.precision.value(),
                100.0 * m.accuracy.value()
            );
        }
        println!(
            "  overall accuracy {:.1} % of {} tree points",
            100.0 * cm.overall_accuracy().value(),
            cm.total()
        );
    }
    println!(
        "  fruits: {} located ({} blocked) from {} apple points",
        scene.fruits.len(),
        scene.fruits.iter().filter(|f| f.blocked).count(),
        scene.fruit_points
    );
    for f in scene.fruits.iter().take(10) {
        println!(
            "    centre ({:+.3}, {:+.3}, {:+.3}) m, diameter {:.1} mm, {} inliers, visible {:.0} %",
            f.center[0],
            f.center[1],
            f.center[2],
            f.diameter * 1e3,
            f.inliers,
            100.0 * f.visible_fraction
        );
    }
    Ok(())
}

fn print_classes(title: &str, cloud: &PointCloud) {
    let Some(labels) = &cloud.labels else {
        return;
    };
    let mut counts = [0usize; 4];
    let mut unlabelled = 0usize;
    for &l in labels {
        match Class::from_id(l) {
            Some(c) => counts[c.id() as usize] += 1,
            None => unlabelled += 1,
        }
    }
    let n = labels.len().max(1) as f64;
    let parts: Vec<String> = [Class::Apple, Class::Branch, Class::Leaf, Class::Other]
        .iter()
        .map(|c| {
            let k = counts[c.id() as usize];
            format!("{} {} ({:.1} %)", c.name(), k, 100.0 * k as f64 / n)
        })
        .collect();
    let extra = if unlabelled > 0 {
        format!(", unlabelled {unlabelled}")
    } else {
        String::new()
    };
    println!("{title}: {}{extra}", parts.join(", "));
}
