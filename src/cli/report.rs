//! `pomona report --model M --test DATASET -o DIR`: score a trained model on the held-out split
//! of a dataset and write `report.html` (self-contained), `report.md`, CSV/JSON tables and the
//! figures ([`pomona::report`]). `--compare` adds other models on the same test split: models
//! with another descriptor go to the descriptor comparison (Fig. 9), models with the same
//! descriptor and another classifier to the classifier comparison (Fig. 10). The first test
//! scene is classified, its fruits fitted, and pictured (Fig. 8). Progress bars on a terminal.

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use pomona::metrics::Rounding;
use pomona::pipeline::PipelineParams;
use pomona::pipeline::evaluate::{classified_scene, first_test_scene, load_dataset, score_split};
use pomona::pipeline::model::Model;
use pomona::pipeline::samples::SampleSet;
use pomona::report::{ReportData, write_report};
use pomona::synth::dataset::Split;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// Arguments of `pomona report`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The model to report on (a file written by `pomona train`).
    #[arg(long)]
    model: PathBuf,
    /// The dataset whose test split is scored (manifest, folder of labelled scenes, or class
    /// folders).
    #[arg(long)]
    test: PathBuf,
    /// Output folder (created if missing).
    #[arg(short, long)]
    output: PathBuf,
    /// Other models to compare on the same test split (by descriptor or by classifier).
    #[arg(long, num_args = 1..)]
    compare: Vec<PathBuf>,
    /// Skip the classified-scene picture.
    #[arg(long)]
    no_scene: bool,
    /// Truncate percentages to 2 decimals as the paper prints them (default: round half-even).
    #[arg(long)]
    paper_truncate: bool,
}

fn bar(total: usize, what: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(total as u64);
    if let Ok(style) =
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} scenes ({elapsed})")
    {
        b.set_style(style.progress_chars("=> "));
    }
    b.set_message(what.to_string());
    b
}

/// The index in `cache` of `dataset` described with `m`'s pipeline, describing it on first use.
fn samples_for(
    cache: &mut Vec<(PipelineParams, SampleSet)>,
    dataset: &Path,
    m: &Model,
) -> anyhow::Result<usize> {
    if let Some(i) = cache.iter().position(|(p, _)| *p == m.pipeline) {
        return Ok(i);
    }
    let pb = bar(
        0,
        &format!(
            "describing {} ({})",
            dataset.display(),
            m.pipeline.describe.descriptor
        ),
    );
    let progress = |done: usize, total: usize| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    };
    let s = load_dataset(dataset, &m.pipeline, Some(&progress))
        .with_context(|| format!("loading {}", dataset.display()))?;
    pb.finish_and_clear();
    cache.push((m.pipeline.clone(), s));
    Ok(cache.len() - 1)
}

fn label(model: &Model) -> String {
    format!(
        "{} + {}",
        model.pipeline.describe.descriptor,
        model.classifier.name()
    )
}

/// Runs the command.
pub fn run(a: Args) -> anyhow::Result<()> {
    let model = Model::load(&a.model)?;
    let others = a
        .compare
        .iter()
        .map(|p| Model::load(p).map(|m| (p.clone(), m)))
        .collect::<Result<Vec<_>, _>>()?;

    let mut cache: Vec<(PipelineParams, SampleSet)> = Vec::new();
    let i = samples_for(&mut cache, &a.test, &model)?;
    let main = score_split(&model, &cache[i].1, Split::Test, &label(&model))?;
    let scene_path = first_test_scene(&cache[i].1).map(|p| p.to_path_buf());
    let n_test = main.truth.len();

    let mut descriptors = Vec::new();
    let mut classifiers = Vec::new();
    for (path, m) in &others {
        if m.classes != model.classes {
            anyhow::bail!(
                "{}: its classes differ from the main model's; only models of the same classes compare",
                path.display()
            );
        }
        let j = samples_for(&mut cache, &a.test, m)?;
        let set = score_split(m, &cache[j].1, Split::Test, &label(m))?;
        if m.pipeline.describe.descriptor != model.pipeline.describe.descriptor {
            descriptors.push(set);
        } else {
            classifiers.push(set);
        }
    }
    if !descriptors.is_empty() {
        descriptors.insert(0, main.clone());
    }
    if !classifiers.is_empty() {
        classifiers.insert(0, main.clone());
    }

    let scene = match (&scene_path, a.no_scene) {
        (Some(p), false) => {
            let sp = bar(1, "classifying a test scene");
            let cloud = pomona::io::read_cloud(p)?;
            let view = classified_scene(
                &cloud,
                &model,
                &format!("{} — {}", p.display(), label(&model)),
            )?;
            sp.finish_and_clear();
            Some(view)
        }
        _ => None,
    };

    let data = ReportData {
        title: format!("Pomona report — {}", label(&model)),
        classes: model.classes.iter().map(|c| c.name().to_string()).collect(),
        provenance: vec![
            ("model".into(), a.model.display().to_string()),
            ("trained on".into(), model.training.dataset.clone()),
            ("training seed".into(), model.training.seed.to_string()),
            ("test dataset".into(), a.test.display().to_string()),
            (
                "test split".into(),
                format!("{n_test} segments of held-out trees"),
            ),
        ],
        main,
        descriptors,
        classifiers,
        scene,
        rounding: if a.paper_truncate {
            Rounding::Truncate
        } else {
            Rounding::HalfEven
        },
    };
    let out = write_report(&a.output, &data)?;
    let r = &out.main.report;
    println!(
        "{}: {} test segments, accuracy {} ({})",
        out.main.name,
        r.n,
        r.overall_accuracy.format_percent(2, data.rounding),
        r.overall_accuracy
    );
    for (c, name) in data.classes.iter().enumerate() {
        let m = &r.per_class[c];
        let ap = out.main.ranking[c]
            .average_precision
            .map_or("—".to_string(), |v| format!("{v:.4}"));
        println!(
            "  {name:<7} recall {} ({})  precision {} ({})  AP {ap}",
            m.recall.format_percent(2, data.rounding),
            m.recall,
            m.precision.format_percent(2, data.rounding),
            m.precision
        );
    }
    for m in out.descriptors.iter().chain(&out.classifiers) {
        println!(
            "  compare {}: accuracy {}",
            m.name,
            m.report.overall_accuracy.format_percent(2, data.rounding)
        );
    }
    println!(
        "wrote {} files to {} (open report.html)",
        out.files.len(),
        a.output.display()
    );
    Ok(())
}
