//! `pomona predict SCAN -o OUT.ply [--model M] [--json SUMMARY.json] [--units m|mm|auto]`:
//! the whole pipeline on one scan (units → preprocess → segment → describe → classify), the
//! input points written back with a `label` property (class id), a `segment` property and
//! class colours, and a JSON summary of the segments. Without `--model`, `models/default.json`
//! of the source tree the binary was built from is used (its path is fixed at build time), then
//! `models/default.json` under the current directory. The file is read at run time rather than
//! embedded, so the binary builds before a default model has been trained.

use anyhow::Context;
use pomona::Class;
use pomona::pipeline::Units;
use pomona::pipeline::model::Model;
use pomona::pipeline::predict::{PredictOptions, ScenePrediction, labelled_cloud, predict_scene};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Where the default model is looked for, in order.
fn default_model_paths() -> [PathBuf; 2] {
    [
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.json")),
        PathBuf::from("models/default.json"),
    ]
}

/// Unit of the scan's coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum UnitArg {
    /// Metres.
    M,
    /// Millimetres.
    Mm,
    /// Detect from the cloud (median range > 20 or extent > 50 means millimetres).
    Auto,
}

impl UnitArg {
    /// The pipeline's unit setting.
    pub fn units(self) -> Units {
        match self {
            UnitArg::M => Units::Metres,
            UnitArg::Mm => Units::Millimetres,
            UnitArg::Auto => Units::Auto,
        }
    }
}

/// Arguments of `pomona predict`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scan to classify (PLY, PCD, XYZ/TXT; colours expected).
    pub input: PathBuf,
    /// Output cloud (PLY recommended) with `label`, `segment` and class colours.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Model file (default: models/default.json of the source tree).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Also write a JSON summary of the segments here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Unit of the input coordinates (default: the model's setting, normally auto).
    #[arg(long, value_enum)]
    pub units: Option<UnitArg>,
}

/// The model at `path`, or the default model.
pub fn load_model(path: Option<&Path>) -> anyhow::Result<(Model, PathBuf)> {
    if let Some(p) = path {
        return Ok((Model::load(p)?, p.to_path_buf()));
    }
    let candidates = default_model_paths();
    for p in &candidates {
        if p.is_file() {
            return Ok((Model::load(p)?, p.clone()));
        }
    }
    anyhow::bail!(
        "no default model: neither {} nor {} exists; train one with `pomona train` and pass --model",
        candidates[0].display(),
        candidates[1].display()
    )
}

#[derive(Serialize)]
struct Summary<'a> {
    input: String,
    model: String,
    units: Units,
    input_points: usize,
    processed_points: usize,
    classes: Vec<&'static str>,
    points_per_class: serde_json::Value,
    segments_per_class: serde_json::Value,
    segments: &'a [pomona::pipeline::predict::SegmentSummary],
    warnings: &'a [String],
}

fn per_class(counts: [usize; 4]) -> serde_json::Value {
    let mut m = serde_json::Map::new();
    for c in [Class::Apple, Class::Branch, Class::Leaf, Class::Other] {
        m.insert(c.name().into(), counts[c.id() as usize].into());
    }
    serde_json::Value::Object(m)
}

/// The JSON summary of a prediction. It holds no timings (they are printed), so the same scan
/// and model give byte-identical summaries whatever the machine or thread count.
pub fn summary_json(input: &Path, model: &str, pred: &ScenePrediction) -> anyhow::Result<Vec<u8>> {
    let s = Summary {
        input: input.display().to_string(),
        model: model.to_string(),
        units: pred.units,
        input_points: pred.labels.len(),
        processed_points: pred.processed_points,
        classes: pred.classes.iter().map(|c| c.name()).collect(),
        points_per_class: per_class(pred.class_counts()),
        segments_per_class: per_class(pred.segment_counts()),
        segments: &pred.segments,
        warnings: &pred.warnings,
    };
    let mut bytes = serde_json::to_vec_pretty(&s)?;
    bytes.push(b'\n');
    Ok(bytes)
}

/// Runs `pomona predict`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let t_all = Instant::now();
    let (model, model_path) = load_model(args.model.as_deref()).context("loading the model")?;
    let model_name = model_path.display().to_string();
    let t = Instant::now();
    let cloud = pomona::io::read_cloud(&args.input)?;
    let read_s = t.elapsed().as_secs_f64();
    let pred = predict_scene(
        &cloud,
        &model,
        &PredictOptions {
            units: args.units.map(UnitArg::units),
        },
    )?;
    let t = Instant::now();
    let out = labelled_cloud(&cloud, &pred)?;
    pomona::io::write_cloud(&args.output, &out)?;
    let write_s = t.elapsed().as_secs_f64();
    let total = t_all.elapsed().as_secs_f64();
    if let Some(j) = &args.json {
        let bytes = summary_json(&args.input, &model_name, &pred)?;
        pomona::atomic::write_bytes_atomic(j, &bytes)?;
    }
    println!(
        "{}: {} points ({:?}), {} after preprocessing, {} segments",
        args.input.display(),
        cloud.len(),
        pred.units,
        pred.processed_points,
        pred.segments.len()
    );
    let pc = pred.class_counts();
    let sc = pred.segment_counts();
    for c in [Class::Apple, Class::Branch, Class::Leaf, Class::Other] {
        let k = c.id() as usize;
        println!(
            "  {:<7} {:>4} segments {:>8} points ({:.1} %)",
            c.name(),
            sc[k],
            pc[k],
            100.0 * pc[k] as f64 / cloud.len().max(1) as f64
        );
    }
    if sc[Class::Apple.id() as usize] == 0 {
        println!("  no apples found");
    }
    let mut stages = vec![format!("read {:.0} ms", read_s * 1e3)];
    stages.extend(
        pred.timings
            .iter()
            .map(|t| format!("{} {:.0} ms", t.stage, t.seconds * 1e3)),
    );
    stages.push(format!("write {:.0} ms", write_s * 1e3));
    println!("  time: {} = {:.2} s in total", stages.join(", "), total);
    for w in &pred.warnings {
        println!("  warning: {w}");
    }
    println!("wrote {}", args.output.display());
    if let Some(j) = &args.json {
        println!("wrote {}", j.display());
    }
    Ok(())
}
