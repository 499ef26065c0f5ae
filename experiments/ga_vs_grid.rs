//! GA against a grid search of the same budget (issue 5 item 3, ALGORITHMS.md §8.3b): on the
//! same scaled samples, the same grouped folds and the same fitness ([`CvContext`]), the GA of
//! §8.3b and an even grid over the same box of (log2 C, log2 γ) with at most as many points as
//! the GA made fitness evaluations. For each seed it reports the best CV accuracy each found, the
//! held-out test accuracy of an SVM trained on the whole training split with the chosen (C, γ),
//! the number of evaluations and the wall time of the search.
//!
//! Data:
//! - `datasets/orchard-small` (shipped): ground-truth segments, pooled 78-D Color-FPFH exactly as
//!   `pomona train` builds them, folds grouped by tree, test = the held-out trees 4–5.
//! - with `--corn`, when `../shared/oracles/e_svm_corn` is present: the real maize leaf/stem
//!   Color-FPFH rows of that oracle (already svm-scaled; its own train/test split of points of
//!   one plant, so folds are plain stratified and the test is not a different plant). The GA
//!   and the grid train on at most `--corn-max` rows per fold (the fitness budget of
//!   [`CvContext`]); the final model is trained on all training rows.
//!
//! `cargo run --release --example ga_vs_grid -- [--seeds 1,2,3] [--corn] [--corn-max 600]
//! [--out experiments/results/ga_vs_grid.md]`. Prints the table and writes it as Markdown.

use std::path::{Path, PathBuf};
use std::time::Instant;

use pomona::classify::ga::{GaParams, ga_optimise, grid_for_budget};
use pomona::classify::{
    CvContext, ScaleMethod, Scaler, SvmModel, SvmParams, grid_search_in, grouped_stratified_folds,
};
use pomona::features::SegmentAggregation;
use pomona::pipeline::PipelineParams;
use pomona::pipeline::samples::{SampleOptions, load_samples};
use pomona::synth::dataset::Split;

/// One problem: scaled training rows with labels and groups, scaled test rows with labels.
struct Problem {
    name: String,
    train: Vec<Vec<f64>>,
    train_y: Vec<i32>,
    groups: Option<Vec<i64>>,
    folds: usize,
    test: Vec<Vec<f64>>,
    test_y: Vec<i32>,
    budget: Option<usize>,
}

/// One search's outcome.
struct Row {
    problem: String,
    seed: u64,
    method: &'static str,
    evaluations: usize,
    seconds: f64,
    log2_c: f64,
    log2_gamma: f64,
    cv: f64,
    test: f64,
    test_balanced: f64,
}

fn orchard(dataset: &Path) -> pomona::Result<Problem> {
    let mut pipeline = PipelineParams::default();
    pipeline.describe.aggregation = SegmentAggregation::Pooled { log_count: false };
    let set = load_samples(dataset, &pipeline, &SampleOptions::default(), None)?;
    let part = |split: Split| {
        let segs: Vec<_> = set.segments.iter().filter(|s| s.split == split).collect();
        let rows: Vec<Vec<f64>> = segs.iter().map(|s| s.features.rows[0].clone()).collect();
        let y: Vec<i32> = segs.iter().map(|s| s.class.id()).collect();
        let g: Vec<i64> = segs.iter().map(|s| s.group as i64).collect();
        (rows, y, g)
    };
    let (tr, ty, tg) = part(Split::Train);
    let (te, tey, _) = part(Split::Test);
    let scaler = Scaler::fit(&tr, ScaleMethod::default())?;
    let mut trees = tg.clone();
    trees.sort_unstable();
    trees.dedup();
    Ok(Problem {
        name: format!(
            "orchard-small ({} train segments of {} trees, {} test segments)",
            tr.len(),
            trees.len(),
            te.len()
        ),
        train: scaler.transform(&tr)?,
        train_y: ty,
        groups: Some(tg),
        folds: 5.min(trees.len()),
        test: scaler.transform(&te)?,
        test_y: tey,
        budget: GaParams::default().max_train_samples,
    })
}

fn npy_rows(path: &Path) -> Option<Vec<Vec<f64>>> {
    let bytes = std::fs::read(path).ok()?;
    let npy = npyz::NpyFile::new(&bytes[..]).ok()?;
    let d = *npy.shape().get(1)? as usize;
    let v: Vec<f64> = npy.into_vec::<f64>().ok()?;
    Some(v.chunks_exact(d).map(<[f64]>::to_vec).collect())
}

fn npy_i64(path: &Path) -> Option<Vec<i64>> {
    let bytes = std::fs::read(path).ok()?;
    npyz::NpyFile::new(&bytes[..]).ok()?.into_vec::<i64>().ok()
}

fn corn(max: usize) -> Option<Problem> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/oracles/e_svm_corn");
    let train = npy_rows(&dir.join("train_scaled.npy"))?;
    let test = npy_rows(&dir.join("test_scaled.npy"))?;
    let labels = npy_i64(&dir.join("labels.npy"))?;
    let y = |f: &str| -> Option<Vec<i32>> {
        Some(
            npy_i64(&dir.join(f))?
                .iter()
                .map(|&i| labels[i as usize] as i32)
                .collect(),
        )
    };
    let (train_y, test_y) = (y("train_idx.npy")?, y("test_idx.npy")?);
    Some(Problem {
        name: format!(
            "maize leaf/stem, e_svm_corn oracle ({} train points, {} test points, fitness \
             budget {max} rows per fold)",
            train.len(),
            test.len()
        ),
        train,
        train_y,
        groups: None,
        folds: 5,
        test,
        test_y,
        budget: Some(max),
    })
}

/// Accuracy and balanced accuracy of an SVM with (2^u, 2^w) trained on the whole training part.
fn test_scores(p: &Problem, u: f64, w: f64) -> pomona::Result<(f64, f64)> {
    let svm = SvmModel::train(
        &p.train,
        &p.train_y,
        &SvmParams {
            c: u.exp2(),
            gamma: Some(w.exp2()),
            ..SvmParams::default()
        },
    )?;
    let pred = svm.predict_many(&p.test)?;
    let mut classes = p.train_y.clone();
    classes.sort_unstable();
    classes.dedup();
    let mut hit = vec![0usize; classes.len()];
    let mut tot = vec![0usize; classes.len()];
    for (t, q) in p.test_y.iter().zip(&pred) {
        if let Some(c) = classes.iter().position(|c| c == t) {
            tot[c] += 1;
            hit[c] += usize::from(q.label == *t);
        }
    }
    let acc = hit.iter().sum::<usize>() as f64 / tot.iter().sum::<usize>().max(1) as f64;
    let rec: Vec<f64> = hit
        .iter()
        .zip(&tot)
        .filter(|(_, t)| **t > 0)
        .map(|(h, t)| *h as f64 / *t as f64)
        .collect();
    Ok((acc, rec.iter().sum::<f64>() / rec.len().max(1) as f64))
}

fn run(p: &Problem, seed: u64, out: &mut Vec<Row>) -> pomona::Result<()> {
    let folds = grouped_stratified_folds(&p.train_y, p.groups.as_deref(), p.folds, seed)?;
    let ga = GaParams {
        folds: p.folds,
        seed,
        max_train_samples: p.budget,
        ..GaParams::default()
    };
    let ctx = CvContext::new(
        &p.train,
        &p.train_y,
        p.groups.as_deref(),
        &folds,
        p.budget,
        seed,
    )?;
    let base = SvmParams::default();
    let t = Instant::now();
    let res = ga_optimise(
        |u, w| {
            ctx.fitness(&SvmParams {
                c: u.exp2(),
                gamma: Some(w.exp2()),
                ..base.clone()
            })
        },
        &ga,
        None,
    )?;
    let ga_s = t.elapsed().as_secs_f64();
    let (gu, gw) = grid_for_budget(&ga, res.evaluations);
    let t = Instant::now();
    let grid = grid_search_in(&ctx, &base, &gu, &gw)?;
    let grid_s = t.elapsed().as_secs_f64();
    for (method, best, evals, secs) in [
        ("GA", res.best, res.evaluations, ga_s),
        ("grid", grid.best, grid.points.len(), grid_s),
    ] {
        let (test, test_balanced) = test_scores(p, best.log2_c, best.log2_gamma)?;
        let row = Row {
            problem: p.name.clone(),
            seed,
            method,
            evaluations: evals,
            seconds: secs,
            log2_c: best.log2_c,
            log2_gamma: best.log2_gamma,
            cv: best.fitness.accuracy,
            test,
            test_balanced,
        };
        eprintln!(
            "{} seed {seed} {method}: {evals} evaluations in {secs:.1} s, log2 C {:.3}, log2 gamma \
             {:.3}, CV {:.2} %, test {:.2} % (balanced {:.2} %)",
            p.name,
            row.log2_c,
            row.log2_gamma,
            100.0 * row.cv,
            100.0 * row.test,
            100.0 * row.test_balanced
        );
        out.push(row);
    }
    Ok(())
}

fn markdown(rows: &[Row], load: &str, cmd: &str) -> String {
    let mut s = String::from(
        "# GA against a grid search of the same budget\n\n\
         Issue 5 item 3 (ALGORITHMS.md §8.3b). Both searches use the same scaled samples, the same \
         grouped folds and the same fitness (mean fold accuracy of an RBF C-SVC, native SMO, \
         ε = 1e-3) over the same box log2 C ∈ [−5, 15], log2 γ ∈ [−15, 3]. The grid is even, with \
         as many values per axis as fit in the number of evaluations the GA made for that seed \
         (`grid_for_budget`). \"CV\" is the best fitness found, measured on the folds the search \
         optimised, so it is optimistic; \"test\" is an SVM trained on the whole training part with \
         the chosen (C, γ), scored on data no search saw. Times are wall seconds of the search \
         alone (the fold distance matrices are built once, before both, and not counted).\n\n",
    );
    s.push_str(&format!(
        "Command: `{cmd}`. Load average at the start: {load}.\n\n"
    ));
    let mut problems: Vec<&str> = rows.iter().map(|r| r.problem.as_str()).collect();
    problems.dedup();
    for p in problems {
        s.push_str(&format!("## {p}\n\n"));
        s.push_str(
            "| seed | search | evaluations | time (s) | log2 C | log2 γ | CV accuracy | test \
             accuracy | test balanced accuracy |\n|---|---|---|---|---|---|---|---|---|\n",
        );
        let sel: Vec<&Row> = rows.iter().filter(|r| r.problem == p).collect();
        for r in &sel {
            s.push_str(&format!(
                "| {} | {} | {} | {:.1} | {:.3} | {:.3} | {:.2} % | {:.2} % | {:.2} % |\n",
                r.seed,
                r.method,
                r.evaluations,
                r.seconds,
                r.log2_c,
                r.log2_gamma,
                100.0 * r.cv,
                100.0 * r.test,
                100.0 * r.test_balanced
            ));
        }
        for m in ["GA", "grid"] {
            let v: Vec<&&Row> = sel.iter().filter(|r| r.method == m).collect();
            let n = v.len().max(1) as f64;
            let mean = |f: &dyn Fn(&Row) -> f64| v.iter().map(|r| f(r)).sum::<f64>() / n;
            s.push_str(&format!(
                "| mean | {m} | {:.0} | {:.1} | | | {:.2} % | {:.2} % | {:.2} % |\n",
                mean(&|r| r.evaluations as f64),
                mean(&|r| r.seconds),
                100.0 * mean(&|r| r.cv),
                100.0 * mean(&|r| r.test),
                100.0 * mean(&|r| r.test_balanced)
            ));
        }
        let ga: Vec<&&Row> = sel.iter().filter(|r| r.method == "GA").collect();
        let grid: Vec<&&Row> = sel.iter().filter(|r| r.method == "grid").collect();
        let within = ga
            .iter()
            .zip(&grid)
            .filter(|(a, b)| a.cv >= b.cv - 0.01)
            .count();
        s.push_str(&format!(
            "\nGA CV accuracy ≥ grid CV accuracy − 1 pp (the §8.3b oracle) for {within} of {} \
             seeds.\n\n",
            ga.len()
        ));
    }
    s
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut seeds: Vec<u64> = vec![1, 2, 3];
    let mut with_corn = false;
    let mut corn_max = 600;
    let mut out = PathBuf::from("experiments/results/ga_vs_grid.md");
    let mut dataset = PathBuf::from("datasets/orchard-small");
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut val = || {
            it.next()
                .cloned()
                .ok_or_else(|| anyhow::anyhow!("{a} needs a value"))
        };
        match a.as_str() {
            "--seeds" => {
                seeds = val()?
                    .split(',')
                    .map(str::parse)
                    .collect::<Result<_, _>>()?
            }
            "--corn" => with_corn = true,
            "--corn-max" => corn_max = val()?.parse()?,
            "--out" => out = PathBuf::from(val()?),
            "--dataset" => dataset = PathBuf::from(val()?),
            other => anyhow::bail!("unknown argument {other}"),
        }
    }
    let load = std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into());
    let mut problems = vec![orchard(&dataset)?];
    if with_corn {
        match corn(corn_max) {
            Some(p) => problems.push(p),
            None => eprintln!("../shared/oracles/e_svm_corn not found: skipping the maize rows"),
        }
    }
    let mut rows = Vec::new();
    for p in &problems {
        for &seed in &seeds {
            run(p, seed, &mut rows)?;
        }
    }
    let cmd = format!(
        "cargo run --release --example ga_vs_grid -- {}",
        args.join(" ")
    );
    let md = markdown(&rows, &load, cmd.trim_end());
    print!("{md}");
    pomona::atomic::write_bytes_atomic(&out, md.as_bytes())?;
    eprintln!("wrote {}", out.display());
    Ok(())
}
