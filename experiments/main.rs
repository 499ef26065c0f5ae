//! Reproductions of Tao & Zhou 2017's tables and figures on our synthetic orchard dataset, and
//! the leaf-vs-stem check on real maize scans. One command each:
//!
//! ```text
//! cargo run --release --example experiment -- table4|table5|table6|table7|table8|fig9|fig10|report|corn|all
//!     [--dataset DIR] [--seed N] [--out DIR]
//! ```
//!
//! Each command writes `experiments/results/<name>.md` (and figures) with the paper's numbers
//! beside ours. Work shared between commands (describing the dataset under one descriptor,
//! training one classifier) is done once per process, so `all` costs little more than its
//! largest part. Everything is seeded: the same seed gives the same numbers (times aside).
//! See experiments/README.md.

#[allow(dead_code)]
mod corn;
mod paper;

use pomona::features::color_fpfh::SegmentAggregation;
use pomona::features::describe::{DescribeParams, Descriptor};
use pomona::metrics::Rounding;
use pomona::pipeline::PipelineParams;
use pomona::pipeline::evaluate::{
    classified_scene, first_test_scene, load_dataset, score_blocked, score_split,
};
use pomona::pipeline::model::{BlockedInputs, Model};
use pomona::pipeline::samples::SampleSet;
use pomona::pipeline::train::{ClassifierKind, TrainParams, train};
use pomona::report::{
    ReportData, ScoredSet, SetMetrics, comparison_figure, evaluate_set, render, write_report,
};
use pomona::synth::dataset::Split;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

type AnyResult<T> = Result<T, String>;

const CLASSES: [&str; 3] = ["apple", "branch", "leaf"];

/// `p` relative to the crate root when it lies under it, so the results do not carry this
/// machine's checkout path.
fn shown(p: &Path) -> String {
    p.strip_prefix(env!("CARGO_MANIFEST_DIR"))
        .unwrap_or(p)
        .display()
        .to_string()
}

fn classes() -> Vec<String> {
    CLASSES.map(String::from).to_vec()
}

/// A trained model scored on the test split.
struct Run {
    model: Model,
    set: ScoredSet,
    metrics: SetMetrics,
    blocked: Option<SetMetrics>,
    train_s: f64,
    test_s: f64,
}

struct Described {
    samples: SampleSet,
    describe_s: f64,
}

struct Ctx {
    dataset: PathBuf,
    seed: u64,
    out: PathBuf,
    described: HashMap<&'static str, Described>,
    runs: HashMap<(&'static str, &'static str), Run>,
}

fn descriptor_label(d: Descriptor) -> &'static str {
    match d {
        Descriptor::ColorFpfh => "Color-FPFH",
        Descriptor::Fpfh => "FPFH",
        Descriptor::Vfh => "VFH",
        Descriptor::Esf => "ESF",
    }
}

fn classifier_label(k: ClassifierKind) -> &'static str {
    match k {
        ClassifierKind::GaSvm => "GA-SVM",
        ClassifierKind::Svm => "SVM",
        ClassifierKind::Knn => "KNN",
        ClassifierKind::Rf => "RF",
    }
}

const CLASSIFIERS: [ClassifierKind; 4] = [
    ClassifierKind::GaSvm,
    ClassifierKind::Svm,
    ClassifierKind::Knn,
    ClassifierKind::Rf,
];

/// The pipeline of `pomona train`'s defaults under descriptor `d`: local descriptors pooled per
/// segment (§6.4 option B), the aggregation `models/default.json` ships with. Option A (every
/// keypoint a sample) trains on ~10× more rows and took 819 s for the GA-SVM alone here.
fn pipeline_for(d: Descriptor) -> PipelineParams {
    PipelineParams {
        describe: DescribeParams {
            descriptor: d,
            aggregation: SegmentAggregation::Pooled { log_count: false },
            ..DescribeParams::default()
        },
        ..PipelineParams::default()
    }
}

impl Ctx {
    fn described(&mut self, d: Descriptor) -> AnyResult<&Described> {
        if !self.described.contains_key(d.name()) {
            eprintln!("describing {} with {}", shown(&self.dataset), d);
            let t = Instant::now();
            let samples =
                load_dataset(&self.dataset, &pipeline_for(d), None).map_err(|e| e.to_string())?;
            let describe_s = t.elapsed().as_secs_f64();
            eprintln!(
                "  {} segments ({} train, {} test) in {describe_s:.1} s",
                samples.segments.len(),
                samples.class_counts(Split::Train).iter().sum::<usize>(),
                samples.class_counts(Split::Test).iter().sum::<usize>()
            );
            self.described.insert(
                d.name(),
                Described {
                    samples,
                    describe_s,
                },
            );
        }
        Ok(&self.described[d.name()])
    }

    fn run(&mut self, d: Descriptor, k: ClassifierKind) -> AnyResult<&Run> {
        let key = (d.name(), k.name());
        if !self.runs.contains_key(&key) {
            let seed = self.seed;
            let samples = &self.described(d)?.samples;
            eprintln!(
                "training {} on {}",
                classifier_label(k),
                descriptor_label(d)
            );
            let params = TrainParams {
                classifier: k,
                seed,
                // The blocked-apple model is Table 8's; only the GA-SVM rows report it.
                blocked: k == ClassifierKind::GaSvm,
                // Table 8 compares descriptors, so the blocked model reads the descriptor, as
                // in the paper; Pomona's default (occlusion cues) gets its own row there.
                blocked_inputs: BlockedInputs::Descriptor,
                ..TrainParams::default()
            };
            let t = Instant::now();
            let outcome =
                train(samples, &pipeline_for(d), &params, None).map_err(|e| e.to_string())?;
            let train_s = t.elapsed().as_secs_f64() - outcome.timings.test;
            let t = Instant::now();
            let name = if k == ClassifierKind::GaSvm {
                descriptor_label(d).to_string()
            } else {
                classifier_label(k).to_string()
            };
            let set = score_split(&outcome.model, samples, Split::Test, &name)
                .map_err(|e| e.to_string())?;
            let test_s = t.elapsed().as_secs_f64();
            let metrics = evaluate_set(&set, 3).map_err(|e| e.to_string())?;
            let blocked = score_blocked(&outcome.model, samples, Split::Test, &name)
                .map_err(|e| e.to_string())?
                .map(|b| evaluate_set(&b, 2))
                .transpose()
                .map_err(|e| e.to_string())?;
            eprintln!(
                "  accuracy {} in {train_s:.1} s (test {test_s:.2} s)",
                metrics.report.overall_accuracy
            );
            self.runs.insert(
                key,
                Run {
                    model: outcome.model,
                    set,
                    metrics,
                    blocked,
                    train_s,
                    test_s,
                },
            );
        }
        Ok(&self.runs[&key])
    }

    fn header(&self, title: &str, command: &str) -> String {
        format!(
            "# {title}\n\nCommand: `cargo run --release --example experiment -- {command}` \
             (dataset `{}`, seed {}). Tao & Zhou 2017 (seed 002) numbers beside ours. Test \
             samples are segments of held-out trees (the dataset's test split); nothing \
             here is measured on training data. Percentages: ours rounded half-even, with the \
             exact fraction; the paper's as printed (truncated). Per-class accuracy is the \
             paper's one-vs-rest (TP+TN)/n.\n\n",
            shown(&self.dataset),
            self.seed
        )
    }

    fn write(&self, name: &str, text: &str) -> AnyResult<()> {
        std::fs::create_dir_all(&self.out).map_err(|e| format!("{}: {e}", self.out.display()))?;
        let path = self.out.join(name);
        pomona::atomic::write_bytes_atomic(&path, text.as_bytes()).map_err(|e| e.to_string())?;
        println!("wrote {}", path.display());
        Ok(())
    }
}

fn pct(r: &pomona::metrics::Ratio) -> String {
    format!("{} ({})", r.format_percent(2, Rounding::HalfEven), r)
}

fn split_line(s: &SampleSet) -> String {
    let tr = s.class_counts(Split::Train);
    let te = s.class_counts(Split::Test);
    format!(
        "Segments (apple/branch/leaf): train {}/{}/{} from {} trees, test {}/{}/{} from {} trees \
         (the paper: train 473, test 59/13/45).\n\n",
        tr[0],
        tr[1],
        tr[2],
        s.groups(Split::Train),
        te[0],
        te[1],
        te[2],
        s.groups(Split::Test)
    )
}

fn table4(ctx: &mut Ctx) -> AnyResult<()> {
    let mut s = ctx.header(
        "Table 4 — recall, precision and accuracy per class (Color-FPFH + GA-SVM)",
        "table4",
    );
    s.push_str(&split_line(&ctx.described(Descriptor::ColorFpfh)?.samples));
    let run = ctx.run(Descriptor::ColorFpfh, ClassifierKind::GaSvm)?;
    let m = &run.metrics;
    s.push_str(
        "| class | paper correct/total | ours correct/total | paper recall % | ours recall % | \
         paper precision % | ours precision % | paper accuracy % | ours accuracy % |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for (c, p) in paper::TABLE4.iter().enumerate() {
        let cm = &m.report.per_class[c];
        let _ = writeln!(
            s,
            "| {} | {}/{} | {}/{} | {:.2} | {} | {:.2} | {} | {:.2} | {} |",
            p.0,
            p.1,
            p.2,
            cm.counts.true_positives,
            cm.support,
            p.3,
            pct(&cm.recall),
            p.4,
            pct(&cm.precision),
            p.5,
            pct(&cm.accuracy)
        );
    }
    let _ = writeln!(
        s,
        "\nOverall accuracy: paper 94/117 = 80.34 %, ours {}. Our confusion matrix (rows true \
         apple, branch, leaf; columns predicted): {:?}. The paper's unique matrix: \
         [[53, 0, 6], [0, 8, 5], [3, 9, 33]].",
        pct(&m.report.overall_accuracy),
        m.confusion.rows()
    );
    ctx.write("table4.md", &s)
}

fn descriptor_runs(ctx: &mut Ctx) -> AnyResult<()> {
    for d in Descriptor::ALL {
        ctx.run(d, ClassifierKind::GaSvm)?;
    }
    Ok(())
}

/// Paper column of our descriptor in the 5-column tables.
fn paper_col(d: Descriptor) -> usize {
    match d {
        Descriptor::ColorFpfh => 0,
        Descriptor::Fpfh => 1,
        Descriptor::Vfh => 3,
        Descriptor::Esf => 4,
    }
}

fn table5(ctx: &mut Ctx) -> AnyResult<()> {
    descriptor_runs(ctx)?;
    let mut s = ctx.header(
        "Table 5 — one-vs-rest accuracy per class by descriptor (GA-SVM)",
        "table5",
    );
    s.push_str(&split_line(&ctx.described(Descriptor::ColorFpfh)?.samples));
    s.push_str("| class |");
    for d in Descriptor::ALL {
        let _ = write!(s, " paper {0} | ours {0} |", descriptor_label(d));
    }
    s.push_str(" paper SHOT |\n|---|");
    s.push_str(&"---:|".repeat(2 * Descriptor::ALL.len() + 1));
    s.push('\n');
    for (c, (name, row)) in paper::TABLE5.iter().enumerate() {
        let _ = write!(s, "| {name} |");
        for d in Descriptor::ALL {
            let m = &ctx.runs[&(d.name(), ClassifierKind::GaSvm.name())].metrics;
            let _ = write!(
                s,
                " {:.2} | {} |",
                row[paper_col(d)],
                pct(&m.report.per_class[c].accuracy)
            );
        }
        let _ = writeln!(s, " {:.2} |", row[2]);
    }
    s.push_str("| overall |");
    for d in Descriptor::ALL {
        let m = &ctx.runs[&(d.name(), ClassifierKind::GaSvm.name())].metrics;
        let _ = write!(s, " — | {} |", pct(&m.report.overall_accuracy));
    }
    s.push_str(
        " — |\n\nSHOT is not implemented in Pomona (issue 4 item 5 makes it optional), so \
                its column is the paper's only. Recall and precision per class for every \
                descriptor are in `fig9.md`.\n",
    );
    ctx.write("table5.md", &s)
}

fn table6(ctx: &mut Ctx) -> AnyResult<()> {
    descriptor_runs(ctx)?;
    let threads = rayon::current_num_threads();
    let mut s = ctx.header(
        "Table 6 — descriptor dimension, training and test time",
        "table6",
    );
    let _ = write!(
        s,
        "Times are wall-clock seconds on this machine with {threads} rayon threads; the paper's \
         on a Core i7 3.2 GHz. Training = scaling, GA tuning of (C, γ) with grouped 5-fold CV, \
         final fit and the segment-level CV; test = classifying every test segment. Describing \
         = reading, preprocessing, segmenting and describing every scene of the dataset (train \
         and test), which the paper does not report separately.\n\n\
         | descriptor | paper dimension | ours dimension | training rows | paper training s | ours training s | paper testing s | ours testing s | ours describing s | C | γ |\n\
         |---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n"
    );
    for d in Descriptor::ALL {
        let p = paper::TABLE6[paper_col(d)];
        let describe_s = ctx.described[d.name()].describe_s;
        let run = &ctx.runs[&(d.name(), ClassifierKind::GaSvm.name())];
        let dim = if d.is_local() {
            format!("n × {}", run.model.training.sample_dim)
        } else {
            run.model.training.sample_dim.to_string()
        };
        let (c, g) = svm_params(&run.model);
        let _ = writeln!(
            s,
            "| {} | {} | {dim} | {} | {:.0} | {:.2} | {:.0} | {:.3} | {describe_s:.1} | {c} | {g} |",
            descriptor_label(d),
            p.1,
            run.model.training.train_samples,
            p.2,
            run.train_s,
            p.3,
            run.test_s
        );
    }
    let _ = writeln!(
        s,
        "\n| SHOT | n × 352 | — | — | {:.0} | — | {:.0} | — | — | | |",
        paper::TABLE6[2].2,
        paper::TABLE6[2].3
    );
    ctx.write("table6.md", &s)
}

fn svm_params(model: &Model) -> (String, String) {
    let v = serde_json::to_value(&model.classifier).unwrap_or_default();
    let find = |key: &str| -> String {
        fn walk(v: &serde_json::Value, key: &str) -> Option<f64> {
            match v {
                serde_json::Value::Object(m) => m
                    .get(key)
                    .and_then(|x| x.as_f64())
                    .or_else(|| m.values().find_map(|x| walk(x, key))),
                _ => None,
            }
        }
        walk(&v, key).map_or("—".into(), |x| format!("{x:.4}"))
    };
    (find("c"), find("gamma"))
}

fn table7(ctx: &mut Ctx) -> AnyResult<()> {
    for k in CLASSIFIERS {
        ctx.run(Descriptor::ColorFpfh, k)?;
    }
    let mut s = ctx.header(
        "Table 7 — one-vs-rest accuracy per class by classifier (Color-FPFH)",
        "table7",
    );
    s.push_str(&split_line(&ctx.described(Descriptor::ColorFpfh)?.samples));
    s.push_str("| class |");
    for k in CLASSIFIERS {
        let _ = write!(s, " paper {0} | ours {0} |", classifier_label(k));
    }
    s.push_str("\n|---|");
    s.push_str(&"---:|".repeat(2 * CLASSIFIERS.len()));
    s.push('\n');
    for (c, (name, row)) in paper::TABLE7.iter().enumerate() {
        let _ = write!(s, "| {name} |");
        for (i, k) in CLASSIFIERS.iter().enumerate() {
            let m = &ctx.runs[&(Descriptor::ColorFpfh.name(), k.name())].metrics;
            let _ = write!(
                s,
                " {:.2} | {} |",
                row[i],
                pct(&m.report.per_class[c].accuracy)
            );
        }
        s.push('\n');
    }
    s.push_str("| overall |");
    for k in CLASSIFIERS {
        let m = &ctx.runs[&(Descriptor::ColorFpfh.name(), k.name())].metrics;
        let _ = write!(s, " — | {} |", pct(&m.report.overall_accuracy));
    }
    s.push_str(
        "\n\nGA-SVM: (C, γ) tuned by the GA with grouped CV on the training trees; SVM: C = 1, \
         γ = 1/d; KNN: k = 5; RF: 100 trees (ALGORITHMS.md §8.4–8.5). AP per class in \
         `fig10.md`.\n",
    );
    ctx.write("table7.md", &s)
}

/// One row of Table 8: accuracy, test apples per side and AP per side of a blocked-apple model,
/// or why there is none.
fn blocked_row(s: &mut String, name: &str, paper: &str, b: Option<&SetMetrics>) {
    let Some(b) = b else {
        let _ = writeln!(
            s,
            "| {name} | {paper} | not trained: too few blocked or unblocked training apples | | | |"
        );
        return;
    };
    let rows = b.confusion.rows();
    let ap = |i: usize| {
        b.ranking[i]
            .average_precision
            .map_or("—".into(), |v| format!("{v:.4}"))
    };
    let _ = writeln!(
        s,
        "| {name} | {paper} | {} | {}/{} | {} | {} |",
        pct(&b.report.overall_accuracy),
        rows[0].iter().sum::<u64>(),
        rows[1].iter().sum::<u64>(),
        ap(0),
        ap(1)
    );
}

fn table8(ctx: &mut Ctx) -> AnyResult<()> {
    descriptor_runs(ctx)?;
    let mut s = ctx.header(
        "Table 8 — blocked (≥ 50 % occluded) vs unblocked apples, accuracy by descriptor",
        "table8",
    );
    s.push_str(
        "A second GA-SVM on apple segments only (seed 002 §5; ALGORITHMS.md §8.6), trained on \
         the training trees' apples with occlusion ground truth from the synthetic scenes, C \
         weighted per side by n/(2 n_side); tested on the test trees' apples.\n\n\
         | descriptor | paper accuracy % | ours accuracy % | ours test apples (blocked/unblocked) | ours AP blocked | ours AP unblocked |\n\
         |---|---:|---:|---:|---:|---:|\n",
    );
    for d in Descriptor::ALL {
        let run = &ctx.runs[&(d.name(), ClassifierKind::GaSvm.name())];
        let p = paper::TABLE8[paper_col(d)];
        blocked_row(
            &mut s,
            descriptor_label(d),
            &format!("{p:.2}"),
            run.blocked.as_ref(),
        );
    }
    let _ = writeln!(s, "| SHOT | {:.2} | — | | | |", paper::TABLE8[2]);
    // Pomona's default blocked model (`pomona train`): occlusion cues of the segment's points
    // (sphere-fit visible fraction, size, projected shape) instead of the descriptor.
    let d = Descriptor::ColorFpfh;
    let seed = ctx.seed;
    let samples = &ctx.described(d)?.samples;
    let params = TrainParams {
        classifier: ClassifierKind::GaSvm,
        seed,
        blocked: true,
        blocked_inputs: BlockedInputs::Cues,
        ..TrainParams::default()
    };
    eprintln!("training the blocked-apple GA-SVM on occlusion cues");
    let outcome = train(samples, &pipeline_for(d), &params, None).map_err(|e| e.to_string())?;
    let cues = score_blocked(&outcome.model, samples, Split::Test, "occlusion cues")
        .map_err(|e| e.to_string())?
        .map(|b| evaluate_set(&b, 2))
        .transpose()
        .map_err(|e| e.to_string())?;
    blocked_row(
        &mut s,
        "occlusion cues (Pomona's default, `pomona train`)",
        "—",
        cues.as_ref(),
    );
    if let Some(b) = &cues {
        let rows = b.confusion.rows();
        let blocked_right = rows[0][0];
        let unblocked_right = rows[1][1];
        let nb = rows[0].iter().sum::<u64>().max(1);
        let nu = rows[1].iter().sum::<u64>().max(1);
        let _ = writeln!(
            s,
            "\nOcclusion cues: blocked recall {blocked_right}/{nb}, unblocked recall \
             {unblocked_right}/{nu}, balanced accuracy {:.2} %. Always answering \
             \"unblocked\" would score {:.2} % ({nu}/{}) with balanced accuracy 50 %.",
            50.0 * (blocked_right as f64 / nb as f64 + unblocked_right as f64 / nu as f64),
            100.0 * nu as f64 / (nb + nu) as f64,
            nb + nu
        );
    }
    ctx.write("table8.md", &s)
}

fn figure_md(ctx: &Ctx, title: &str, cmd: &str, sets: &[SetMetrics], fig: &str) -> String {
    let mut s = ctx.header(title, cmd);
    s.push_str(&pomona::report::tables::comparison_markdown(
        sets,
        &classes(),
        Rounding::HalfEven,
    ));
    s.push('\n');
    for m in sets {
        let _ = writeln!(s, "**{}**\n", m.name);
        s.push_str(&pomona::report::tables::per_class_markdown(
            m,
            &classes(),
            Rounding::HalfEven,
        ));
        s.push('\n');
    }
    let _ = writeln!(s, "![{title}]({fig}.png)\n\nAlso `{fig}.svg`.");
    s
}

fn write_figure(ctx: &Ctx, name: &str, caption: &str, sets: &[SetMetrics]) -> AnyResult<()> {
    let f = comparison_figure(caption, sets, &classes());
    let (w, h) = f.size();
    let fig = render(name, w, h, &f).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(&ctx.out).map_err(|e| e.to_string())?;
    for (ext, bytes) in [("svg", fig.svg.as_bytes()), ("png", fig.png.as_slice())] {
        let p = ctx.out.join(format!("{name}.{ext}"));
        pomona::atomic::write_bytes_atomic(&p, bytes).map_err(|e| e.to_string())?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

fn fig9(ctx: &mut Ctx) -> AnyResult<()> {
    descriptor_runs(ctx)?;
    let sets: Vec<SetMetrics> = Descriptor::ALL
        .iter()
        .map(|&d| {
            ctx.runs[&(d.name(), ClassifierKind::GaSvm.name())]
                .metrics
                .clone()
        })
        .collect();
    write_figure(ctx, "fig9", "P-R by descriptor (GA-SVM), test trees", &sets)?;
    let s = figure_md(
        ctx,
        "Fig. 9 — precision–recall by descriptor (GA-SVM)",
        "fig9",
        &sets,
        "fig9",
    );
    ctx.write(
        "fig9.md",
        &format!(
            "{s}\nThe paper shows the curves only (no AP/AUC numbers) and reports that \
             Color-FPFH has the largest area for all three classes.\n"
        ),
    )
}

fn fig10(ctx: &mut Ctx) -> AnyResult<()> {
    for k in CLASSIFIERS {
        ctx.run(Descriptor::ColorFpfh, k)?;
    }
    let sets: Vec<SetMetrics> = CLASSIFIERS
        .iter()
        .map(|k| {
            ctx.runs[&(Descriptor::ColorFpfh.name(), k.name())]
                .metrics
                .clone()
        })
        .collect();
    write_figure(
        ctx,
        "fig10",
        "P-R by classifier (Color-FPFH), test trees",
        &sets,
    )?;
    let s = figure_md(
        ctx,
        "Fig. 10 — precision–recall by classifier (Color-FPFH)",
        "fig10",
        &sets,
        "fig10",
    );
    ctx.write(
        "fig10.md",
        &format!(
            "{s}\nThe paper plots apple only and reports that GA-SVM has the largest area; we \
             draw all three classes.\n"
        ),
    )
}

fn report(ctx: &mut Ctx) -> AnyResult<()> {
    descriptor_runs(ctx)?;
    for k in CLASSIFIERS {
        ctx.run(Descriptor::ColorFpfh, k)?;
    }
    let main = ctx.runs[&(Descriptor::ColorFpfh.name(), ClassifierKind::GaSvm.name())]
        .set
        .clone();
    let descriptors = Descriptor::ALL
        .iter()
        .map(|&d| {
            ctx.runs[&(d.name(), ClassifierKind::GaSvm.name())]
                .set
                .clone()
        })
        .collect();
    let classifiers = CLASSIFIERS
        .iter()
        .map(|k| {
            ctx.runs[&(Descriptor::ColorFpfh.name(), k.name())]
                .set
                .clone()
        })
        .collect();
    let samples = &ctx.described[Descriptor::ColorFpfh.name()].samples;
    let scene = match first_test_scene(samples) {
        Some(p) => {
            let cloud = pomona::io::read_cloud(p).map_err(|e| e.to_string())?;
            let model =
                &ctx.runs[&(Descriptor::ColorFpfh.name(), ClassifierKind::GaSvm.name())].model;
            Some(
                classified_scene(&cloud, model, &format!("{} (test tree)", shown(p)))
                    .map_err(|e| e.to_string())?,
            )
        }
        None => None,
    };
    let data = ReportData {
        title: "Pomona — Tao & Zhou 2017 reproduced on the synthetic orchard".into(),
        classes: classes(),
        provenance: vec![
            ("dataset".into(), shown(&ctx.dataset)),
            ("seed".into(), ctx.seed.to_string()),
            (
                "command".into(),
                "cargo run --release --example experiment -- report".into(),
            ),
        ],
        main,
        descriptors,
        classifiers,
        scene,
        rounding: Rounding::HalfEven,
    };
    let dir = ctx.out.join("report");
    let out = write_report(&dir, &data).map_err(|e| e.to_string())?;
    println!("wrote {} files to {}", out.files.len(), dir.display());
    Ok(())
}

fn run_corn(ctx: &Ctx) -> AnyResult<()> {
    let shared = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared");
    if !shared.join("ALGORITHMS.md").exists() {
        println!(
            "corn: skipped, ../shared is absent (the maize scans are read from \
             ../shared/data/real/corn)"
        );
        return Ok(());
    }
    let params = corn::CornParams {
        seed: ctx.seed.wrapping_add(7),
        ..corn::CornParams::default()
    };
    eprintln!("corn: describing 14 plants and training");
    let r = corn::run(&corn::corn_dir(&shared), &params)?;
    for v in &r.variants {
        let rep = v.confusion.report();
        println!(
            "corn {}: accuracy {} ({}), AP stem {:.4}, AP leaf {:.4}",
            v.variant.name(),
            rep.overall_accuracy.format_percent(2, Rounding::HalfEven),
            rep.overall_accuracy,
            v.ap[0],
            v.ap[1]
        );
    }
    ctx.write("corn.md", &corn::markdown(&r, &params))
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mut command = None;
    let mut dataset = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/datasets/orchard-small"
    ));
    let mut seed = 1u64;
    let mut out = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/experiments/results"));
    while let Some(a) = args.next() {
        match a.as_str() {
            "--dataset" => dataset = args.next().map(PathBuf::from).unwrap_or(dataset),
            "--seed" => {
                seed = match args.next().and_then(|s| s.parse().ok()) {
                    Some(s) => s,
                    None => {
                        eprintln!("experiment: --seed needs an integer");
                        std::process::exit(2);
                    }
                }
            }
            "--out" => out = args.next().map(PathBuf::from).unwrap_or(out),
            c if command.is_none() => command = Some(c.to_string()),
            other => {
                eprintln!("experiment: unexpected argument {other}");
                std::process::exit(2);
            }
        }
    }
    let Some(command) = command else {
        eprintln!(
            "usage: cargo run --release --example experiment -- \
             table4|table5|table6|table7|table8|fig9|fig10|report|corn|all [--dataset DIR] [--seed N] [--out DIR]"
        );
        std::process::exit(2);
    };
    let mut ctx = Ctx {
        dataset,
        seed,
        out,
        described: HashMap::new(),
        runs: HashMap::new(),
    };
    let t = Instant::now();
    let steps: Vec<&str> = if command == "all" {
        vec![
            "table4", "table5", "table6", "table7", "table8", "fig9", "fig10", "report", "corn",
        ]
    } else {
        vec![command.as_str()]
    };
    for step in steps {
        let r = match step {
            "table4" => table4(&mut ctx),
            "table5" => table5(&mut ctx),
            "table6" => table6(&mut ctx),
            "table7" => table7(&mut ctx),
            "table8" => table8(&mut ctx),
            "fig9" => fig9(&mut ctx),
            "fig10" => fig10(&mut ctx),
            "report" => report(&mut ctx),
            "corn" => run_corn(&ctx),
            other => Err(format!("unknown experiment {other}")),
        };
        if let Err(e) = r {
            eprintln!("experiment {step}: error: {e}");
            std::process::exit(1);
        }
    }
    eprintln!("done in {:.1} s", t.elapsed().as_secs_f64());
}
