//! `pomona train DATASET -o MODEL`: build labelled segments from a dataset, tune and train a
//! classifier, and write the model file ([`pomona::pipeline`]). Prints the class balance, the
//! cross-validation and held-out test accuracy, and the time of each step; the GA shows a
//! progress bar when stderr is a terminal.

use anyhow::Context;
use pomona::Class;
use pomona::classify::ga::GaProgress;
use pomona::features::SegmentAggregation;
use pomona::features::describe::Descriptor;
use pomona::keypoints::KeypointMethod;
use pomona::pipeline::model::{BlockedInputs, EvalMetrics, Model};
use pomona::pipeline::samples::{SampleOptions, SegmentSource, load_samples};
use pomona::pipeline::train::{ClassifierKind, Stage, TrainParams, train};
use pomona::pipeline::{PipelineParams, Units};
use pomona::synth::dataset::Split;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

/// Classifier choice on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ClassifierArg {
    /// RBF SVM with (C, γ) tuned by the genetic algorithm (§8.3).
    GaSvm,
    /// RBF SVM with LIBSVM's defaults C = 1, γ = 1/d.
    Svm,
    /// k-nearest neighbours (k = 5).
    Knn,
    /// Random forest (100 trees).
    Rf,
}

/// How keypoint descriptors become samples (§6.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum AggregationArg {
    /// Option A: every keypoint a sample, segments decided by vote.
    Keypoints,
    /// Option B: mean ⊕ std of the keypoint rows, one sample per segment.
    Pooled,
    /// Option B plus log(number of keypoints + 1).
    PooledLog,
}

/// Keypoint detector of the local descriptors (§4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum KeypointsArg {
    /// NARF-like detector (§4.2), the project default.
    NarfLike,
    /// Intrinsic shape signatures.
    Iss,
    /// Uniform sampling (1 cm voxels).
    Uniform,
    /// Every point of the segment.
    All,
}

/// Segment source.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SegmentsArg {
    /// Ground-truth instances.
    Gt,
    /// The pipeline's region growing, labelled by majority.
    RegionGrown,
}

/// Inputs of the blocked-apple classifier.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BlockedInputsArg {
    /// Occlusion cues only (sphere-fit visible fraction, size, shape of the projection).
    Cues,
    /// The class model's descriptor only (seed 002 §5).
    Descriptor,
    /// Descriptor rows followed by the cues.
    DescriptorAndCues,
}

/// Unit of the input clouds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum UnitsArg {
    /// Detect per cloud.
    Auto,
    /// Metres.
    M,
    /// Millimetres.
    Mm,
}

/// Arguments of `pomona train`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset: a `pomona synth dataset` manifest (or its folder), a folder of labelled scene
    /// clouds, or a folder with apple/ branch/ leaf/ sub-folders of segment clouds.
    pub dataset: PathBuf,
    /// Model file to write (JSON).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Descriptor.
    #[arg(long, value_enum, default_value_t = Descriptor::ColorFpfh)]
    pub descriptor: Descriptor,
    /// Classifier.
    #[arg(long, value_enum, default_value_t = ClassifierArg::GaSvm)]
    pub classifier: ClassifierArg,
    /// Seed of the folds, the GA and the forest; the same seed gives the same model file.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Keypoint aggregation (local descriptors). The default is pooling (§6.4 option B): on
    /// the shipped dataset it trains in about a tenth of the time of keypoint voting and
    /// recognises branches far better (see models/README.md).
    #[arg(long, value_enum, default_value_t = AggregationArg::Pooled)]
    pub aggregation: AggregationArg,
    /// Keypoint detector of the local descriptors.
    #[arg(long, value_enum, default_value_t = KeypointsArg::NarfLike)]
    pub keypoints: KeypointsArg,
    /// Segments from ground-truth instances or from region growing labelled by majority.
    #[arg(long, value_enum, default_value_t = SegmentsArg::Gt)]
    pub segments: SegmentsArg,
    /// Drop segments with fewer points (with a defined normal) after preprocessing.
    #[arg(long, default_value_t = 20)]
    pub min_points: usize,
    /// Cross-validation folds (at most the number of training trees/scenes).
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    /// Train on at most this many keypoints per segment (evenly spaced); prediction uses all.
    #[arg(long)]
    pub max_keypoints: Option<usize>,
    /// GA population.
    #[arg(long, default_value_t = 20)]
    pub population: usize,
    /// GA generation limit.
    #[arg(long, default_value_t = 50)]
    pub generations: usize,
    /// Do not train the blocked-apple classifier.
    #[arg(long)]
    pub no_blocked: bool,
    /// What the blocked-apple classifier reads: the occlusion cues of each apple segment
    /// (visible fraction of a fitted sphere, size, shape), the descriptor, or both.
    #[arg(long, value_enum, default_value_t = BlockedInputsArg::Cues)]
    pub blocked_inputs: BlockedInputsArg,
    /// Unit of the input clouds.
    #[arg(long, value_enum, default_value_t = UnitsArg::Auto)]
    pub units: UnitsArg,
    /// Also write the GA convergence history (every generation's population) as JSON.
    #[arg(long, value_name = "FILE")]
    pub history: Option<PathBuf>,
}

fn pct(v: f64) -> String {
    format!("{:.1} %", 100.0 * v)
}

fn opt_pct(v: Option<f64>) -> String {
    v.map_or_else(|| "–".to_string(), pct)
}

fn print_eval(
    so: &mut impl Write,
    title: &str,
    names: &[&str],
    m: &EvalMetrics,
) -> std::io::Result<()> {
    writeln!(
        so,
        "{title}: {} of {} segments correct ({})",
        m.confusion
            .iter()
            .enumerate()
            .map(|(i, r)| r[i])
            .sum::<u64>(),
        m.segments,
        pct(m.accuracy)
    )?;
    write!(so, "  {:<10}", "true\\pred")?;
    for n in names {
        write!(so, " {n:>9}")?;
    }
    writeln!(so, " {:>9} {:>9}", "recall", "precision")?;
    for (i, row) in m.confusion.iter().enumerate() {
        write!(so, "  {:<10}", names[i])?;
        for v in row {
            write!(so, " {v:>9}")?;
        }
        writeln!(
            so,
            " {:>9} {:>9}",
            opt_pct(m.recall[i]),
            opt_pct(m.precision[i])
        )?;
    }
    Ok(())
}

/// Runs `pomona train`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let start = Instant::now();
    let mut pipeline = PipelineParams::default();
    pipeline.describe.descriptor = args.descriptor;
    pipeline.describe.aggregation = match args.aggregation {
        AggregationArg::Keypoints => SegmentAggregation::KeypointSamples,
        AggregationArg::Pooled => SegmentAggregation::Pooled { log_count: false },
        AggregationArg::PooledLog => SegmentAggregation::Pooled { log_count: true },
    };
    pipeline.describe.keypoints.method = match args.keypoints {
        KeypointsArg::NarfLike => KeypointMethod::NarfLike,
        KeypointsArg::Iss => KeypointMethod::Iss,
        KeypointsArg::Uniform => KeypointMethod::Uniform,
        KeypointsArg::All => KeypointMethod::All,
    };
    pipeline.units = match args.units {
        UnitsArg::Auto => Units::Auto,
        UnitsArg::M => Units::Metres,
        UnitsArg::Mm => Units::Millimetres,
    };
    let opts = SampleOptions {
        source: match args.segments {
            SegmentsArg::Gt => SegmentSource::GroundTruth,
            SegmentsArg::RegionGrown => SegmentSource::RegionGrown,
        },
        min_points: args.min_points,
        ..SampleOptions::default()
    };
    let tty = std::io::stderr().is_terminal();

    // Samples.
    let bar = tty.then(|| {
        let b = indicatif::ProgressBar::new(0);
        b.set_message("describing scenes");
        b
    });
    let on_scene = |done: usize, total: usize| {
        if let Some(b) = &bar {
            b.set_length(total as u64);
            b.set_position(done as u64);
        }
    };
    let t = Instant::now();
    let samples = load_samples(&args.dataset, &pipeline, &opts, Some(&on_scene))
        .with_context(|| format!("reading the dataset {}", args.dataset.display()))?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let describe_s = t.elapsed().as_secs_f64();
    let mut so = std::io::stdout().lock();
    writeln!(
        so,
        "dataset   {} ({}, {} segments): {} training and {} test scenes, {} + {} {}s",
        args.dataset.display(),
        samples.kind.name(),
        samples.source.name(),
        samples.scene_count(Split::Train),
        samples.scene_count(Split::Test),
        samples.groups(Split::Train),
        samples.groups(Split::Test),
        samples.grouping
    )?;
    writeln!(
        so,
        "describe  {} segments with {} in {:.2} s",
        samples.segments.len(),
        args.descriptor,
        describe_s
    )?;
    writeln!(so, "class balance (segments):")?;
    writeln!(so, "  {:<8} {:>7} {:>7}", "class", "train", "test")?;
    let (ctr, cte) = (
        samples.class_counts(Split::Train),
        samples.class_counts(Split::Test),
    );
    for (i, c) in Class::TREE.iter().enumerate() {
        writeln!(so, "  {:<8} {:>7} {:>7}", c.name(), ctr[i], cte[i])?;
    }
    if !samples.dropped.is_empty() {
        let d: Vec<String> = samples
            .dropped
            .iter()
            .map(|(k, v)| format!("{v} {k}"))
            .collect();
        writeln!(so, "  dropped: {}", d.join(", "))?;
    }
    so.flush()?;

    // Training.
    let params = TrainParams {
        classifier: match args.classifier {
            ClassifierArg::GaSvm => ClassifierKind::GaSvm,
            ClassifierArg::Svm => ClassifierKind::Svm,
            ClassifierArg::Knn => ClassifierKind::Knn,
            ClassifierArg::Rf => ClassifierKind::Rf,
        },
        seed: args.seed,
        folds: args.folds,
        ga: pomona::classify::GaParams {
            population: args.population,
            max_generations: args.generations,
            ..Default::default()
        },
        max_rows_per_segment: args.max_keypoints,
        blocked: !args.no_blocked,
        blocked_inputs: match args.blocked_inputs {
            BlockedInputsArg::Cues => BlockedInputs::Cues,
            BlockedInputsArg::Descriptor => BlockedInputs::Descriptor,
            BlockedInputsArg::DescriptorAndCues => BlockedInputs::DescriptorAndCues,
        },
        ..TrainParams::default()
    };
    let ga_bar: Mutex<Option<(Stage, indicatif::ProgressBar)>> = Mutex::new(None);
    let on_gen = |stage: Stage, g: &GaProgress| {
        if !tty {
            return;
        }
        let Ok(mut slot) = ga_bar.lock() else {
            return;
        };
        if slot.as_ref().is_none_or(|(s, _)| *s != stage) {
            if let Some((_, b)) = slot.take() {
                b.finish_and_clear();
            }
            let b = indicatif::ProgressBar::new(g.max_generations as u64 + 1);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] gen {pos}/{len} {msg} ({elapsed})",
            ) {
                b.set_style(style.progress_chars("=> "));
            }
            b.set_prefix(match stage {
                Stage::Classes => "GA classes",
                Stage::Blocked => "GA blocked",
            });
            *slot = Some((stage, b));
        }
        if let Some((_, b)) = slot.as_ref() {
            b.set_position(g.generation as u64 + 1);
            b.set_message(format!(
                "best CV {} after {} evaluations",
                pct(g.best_accuracy),
                g.evaluations
            ));
        }
    };
    let t = Instant::now();
    let outcome = train(&samples, &pipeline, &params, Some(&on_gen))?;
    if let Ok(mut slot) = ga_bar.lock()
        && let Some((_, b)) = slot.take()
    {
        b.finish_and_clear();
    }
    let train_s = t.elapsed().as_secs_f64();
    let m: &Model = &outcome.model;
    let names: Vec<&str> = m.classes.iter().map(|c| c.name()).collect();
    writeln!(
        so,
        "train     {} on {} samples of {} values ({} per segment)",
        m.classifier.name(),
        m.training.train_samples,
        m.training.sample_dim,
        match args.aggregation {
            AggregationArg::Keypoints if args.descriptor.is_local() => "one per keypoint",
            AggregationArg::Keypoints => "one",
            _ => "one pooled",
        }
    )?;
    if let pomona::pipeline::model::Classifier::GaSvm { svm, tuning } = &m.classifier {
        writeln!(
            so,
            "  GA: C = 2^{:.3} = {:.4}, gamma = 2^{:.3} = {:.5}; CV accuracy over samples {} \
             ({} evaluations, {} generations{}); {} support vectors",
            tuning.log2_c,
            tuning.log2_c.exp2(),
            tuning.log2_gamma,
            tuning.log2_gamma.exp2(),
            pct(tuning.cv_sample_accuracy),
            tuning.evaluations,
            tuning.generations,
            if tuning.stopped_early {
                ", stopped early"
            } else {
                ""
            },
            svm.n_support()
        )?;
    }
    print_eval(
        &mut so,
        &format!(
            "CV ({} folds grouped by {}, training split)",
            m.cv.folds, m.cv.grouping
        ),
        &names,
        &m.cv.segments,
    )?;
    match &m.test {
        Some(test) => print_eval(
            &mut so,
            "test (held-out trees, never seen in training)",
            &names,
            test,
        )?,
        None => writeln!(so, "test: the dataset has no test split")?,
    }
    match (&m.blocked, &outcome.blocked_skipped) {
        (Some(b), _) => {
            writeln!(
                so,
                "blocked apples (< 50 % visible), inputs {}: train {} blocked / {} unblocked, \
                 test {} / {}",
                b.inputs.name(),
                b.train_segments[0],
                b.train_segments[1],
                b.test_segments[0],
                b.test_segments[1]
            )?;
            let bn = ["blocked", "unblocked"];
            print_eval(
                &mut so,
                &format!("  CV ({} folds grouped by {})", b.cv.folds, b.cv.grouping),
                &bn,
                &b.cv.segments,
            )?;
            writeln!(
                so,
                "  CV balanced accuracy {}",
                opt_pct(b.cv.segments.balanced_accuracy())
            )?;
            if let Some(t) = &b.test {
                print_eval(&mut so, "  test", &bn, t)?;
                let n = b.test_segments[0] + b.test_segments[1];
                writeln!(
                    so,
                    "  test balanced accuracy {} (always \"unblocked\": accuracy {}, balanced \
                     50.0 %)",
                    opt_pct(t.balanced_accuracy()),
                    pct(b.test_segments[1] as f64 / n.max(1) as f64)
                )?;
            }
        }
        (None, Some(why)) => writeln!(so, "blocked apples: no model ({why})")?,
        (None, None) => {}
    }
    if let Some(h) = &args.history {
        let hist = serde_json::json!({
            "classes": outcome.ga.as_ref().map(|g| &g.history),
            "blocked": outcome.blocked_ga.as_ref().map(|g| &g.history),
        });
        let bytes = serde_json::to_vec_pretty(&hist)?;
        pomona::atomic::write_bytes_atomic(h, &bytes)?;
        writeln!(so, "wrote GA history {}", h.display())?;
    }
    m.save(&args.output)?;
    writeln!(
        so,
        "time      describe {:.2} s, train {:.2} s (class model {:.2} s incl. GA and CV, test \
         {:.2} s, blocked model {:.2} s), total {:.2} s",
        describe_s,
        train_s,
        outcome.timings.fit,
        outcome.timings.test,
        outcome.timings.blocked,
        start.elapsed().as_secs_f64()
    )?;
    writeln!(so, "wrote     {}", args.output.display())?;
    Ok(())
}
