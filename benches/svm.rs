//! RBF C-SVC training speed against LIBSVM's `svm-train`, in one run on the same data, and the
//! GA's wall time on a problem the size of the paper's Table 3.
//!
//! 1. The e_svm_corn oracle (2100 × 39 scaled Color-FPFH rows, 2 classes) when ../shared is
//!    present, C = 8, γ = 0.05, ε = 1e-3: our native SMO, linfa-svm (shrinking off) and
//!    `svm-train -s 0 -t 2 -c 8 -g 0.05` on the same rows written in LIBSVM format, each on one
//!    thread (svm-train is single-threaded).
//! 2. A synthetic keypoint-as-sample problem shaped like Table 3 ([`pomona::classify::toy`]: 590
//!    segments, 3–15 keypoints each, 39-D, 3 classes), C = 1, γ = 1/39: the same three, plus the
//!    native solver with its one-vs-one pairs on 2 threads.
//! 3. The GA (§8.3b defaults, seed 1) on that problem with grouped 5-fold CV on 2 threads, and a
//!    grid search of the same number of evaluations on the same fitness.
//!
//! `cargo bench --bench svm`; `REPEAT=n` (default 3) sets the repetitions of the timings in 1–2
//! (the median is printed); `SKIP_GA=1` skips part 3.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use pomona::classify::ga::grid_for_budget;
use pomona::classify::toy::{ToyParams, keypoint_problem};
use pomona::classify::{
    CvContext, GaParams, SvmBackend, SvmModel, SvmParams, grid_search_in, grouped_stratified_folds,
    tune_svm,
};

fn npy_rows(path: &Path) -> Option<Vec<Vec<f64>>> {
    let bytes = std::fs::read(path).ok()?;
    let npy = npyz::NpyFile::new(&bytes[..]).ok()?;
    let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
    let v: Vec<f64> = npy.into_vec::<f64>().ok()?;
    let d = *shape.get(1)?;
    Some(v.chunks_exact(d).map(|c| c.to_vec()).collect())
}

/// An integer array stored as int64 or int32 (the oracle's labels and indices are int32).
fn npy_i64(path: &Path) -> Option<Vec<i64>> {
    let bytes = std::fs::read(path).ok()?;
    if let Ok(v) = npyz::NpyFile::new(&bytes[..]).ok()?.into_vec::<i64>() {
        return Some(v);
    }
    let v = npyz::NpyFile::new(&bytes[..])
        .ok()?
        .into_vec::<i32>()
        .ok()?;
    Some(v.into_iter().map(i64::from).collect())
}

/// The oracle's scaled training rows and labels, when ../shared is present.
fn oracle() -> Option<(Vec<Vec<f64>>, Vec<i32>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/oracles/e_svm_corn");
    let x = npy_rows(&dir.join("train_scaled.npy"))?;
    let labels = npy_i64(&dir.join("labels.npy"))?;
    let idx = npy_i64(&dir.join("train_idx.npy"))?;
    let y = idx.iter().map(|&i| labels[i as usize] as i32).collect();
    Some((x, y))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool")
}

/// Median wall time in seconds of `repeat` trainings on `threads` threads.
fn time_ours(x: &[Vec<f64>], y: &[i32], p: &SvmParams, threads: usize, repeat: usize) -> f64 {
    let pool = pool(threads);
    median(
        (0..repeat)
            .map(|_| {
                let t = Instant::now();
                let m = pool.install(|| SvmModel::train(x, y, p)).expect("training");
                std::hint::black_box(m);
                t.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

/// Median wall time of `svm-train` on the same rows, or `None` when it is not installed.
fn time_libsvm(x: &[Vec<f64>], y: &[i32], p: &SvmParams, repeat: usize) -> Option<f64> {
    let dir = tempfile::tempdir().ok()?;
    let data = dir.path().join("train.libsvm");
    let mut text = String::new();
    for (r, l) in x.iter().zip(y) {
        text.push_str(&l.to_string());
        for (j, v) in r.iter().enumerate() {
            if *v != 0.0 {
                text.push_str(&format!(" {}:{v:.17e}", j + 1));
            }
        }
        text.push('\n');
    }
    std::fs::write(&data, text).ok()?;
    let gamma = p.gamma.unwrap_or(1.0 / x[0].len() as f64);
    let mut times = Vec::new();
    for _ in 0..repeat {
        let t = Instant::now();
        let status = Command::new("svm-train")
            .args(["-s", "0", "-t", "2", "-q"])
            .args(["-c", &p.c.to_string(), "-g", &gamma.to_string()])
            .args(["-e", &p.eps.to_string()])
            .arg(&data)
            .arg(dir.path().join("model"))
            .status()
            .ok()?;
        if !status.success() {
            return None;
        }
        times.push(t.elapsed().as_secs_f64());
    }
    Some(median(times))
}

fn compare(name: &str, x: &[Vec<f64>], y: &[i32], p: &SvmParams, repeat: usize, linfa: bool) {
    let native = SvmParams {
        backend: SvmBackend::Native,
        ..p.clone()
    };
    let t_native = time_ours(x, y, &native, 1, repeat);
    let t_native2 = time_ours(x, y, &native, 2, repeat);
    let t_linfa = linfa.then(|| {
        let lp = SvmParams {
            backend: SvmBackend::Linfa,
            ..p.clone()
        };
        time_ours(x, y, &lp, 1, repeat.min(2))
    });
    let t_libsvm = time_libsvm(x, y, p, repeat);
    println!(
        "{name}: n = {}, d = {}, C = {}, gamma = {:.5}",
        x.len(),
        x[0].len(),
        p.c,
        p.gamma.unwrap_or(1.0 / x[0].len() as f64)
    );
    println!("  native SMO, 1 thread : {t_native:8.3} s");
    println!("  native SMO, 2 threads: {t_native2:8.3} s");
    if let Some(t) = t_linfa {
        println!("  linfa-svm, 1 thread  : {t:8.3} s");
    }
    match t_libsvm {
        Some(t) => {
            println!("  LIBSVM svm-train     : {t:8.3} s");
            println!(
                "  ratios: svm-train / native(1 thread) = {:.2}, svm-train / native(2) = {:.2}",
                t / t_native,
                t / t_native2
            );
            if let Some(tl) = t_linfa {
                println!("          linfa / svm-train = {:.2}", tl / t);
            }
        }
        None => println!("  LIBSVM svm-train not found in PATH: no ratio"),
    }
}

fn main() {
    let repeat: usize = std::env::var("REPEAT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3)
        .max(1);
    if let Some((x, y)) = oracle() {
        let p = SvmParams {
            c: 8.0,
            gamma: Some(0.05),
            ..SvmParams::default()
        };
        compare("e_svm_corn oracle", &x, &y, &p, repeat, true);
    } else {
        println!("e_svm_corn oracle: ../shared absent, skipped");
    }
    let toy = keypoint_problem(&ToyParams {
        seed: 1,
        ..ToyParams::default()
    })
    .expect("toy problem");
    compare(
        "Table 3-shaped keypoint problem (590 segments)",
        &toy.rows,
        &toy.labels,
        &SvmParams::default(),
        repeat,
        true,
    );
    if std::env::var("SKIP_GA").is_ok_and(|v| v == "1") {
        return;
    }
    let ga = GaParams {
        seed: 1,
        ..GaParams::default()
    };
    let base = SvmParams::default();
    let pool2 = pool(2);
    let t = Instant::now();
    let res = pool2
        .install(|| tune_svm(&toy.rows, &toy.labels, Some(&toy.groups), &base, &ga, None))
        .expect("GA");
    let t_ga = t.elapsed().as_secs_f64();
    println!(
        "GA (2 threads, budget {:?} training samples per fold): {t_ga:.2} s, {} generations, {} \
         evaluations, stopped early {}, best CV accuracy {:.4} at log2 C = {:.3}, log2 gamma = {:.3}",
        ga.max_train_samples,
        res.history.len() - 1,
        res.evaluations,
        res.stopped_early,
        res.best.fitness.accuracy,
        res.best.log2_c,
        res.best.log2_gamma
    );
    let folds =
        grouped_stratified_folds(&toy.labels, Some(&toy.groups), ga.folds, ga.seed).expect("folds");
    let ctx = CvContext::new(
        &toy.rows,
        &toy.labels,
        Some(&toy.groups),
        &folds,
        ga.max_train_samples,
        ga.seed,
    )
    .expect("context");
    let (gu, gw) = grid_for_budget(&ga, res.evaluations);
    let t = Instant::now();
    let grid = pool2
        .install(|| grid_search_in(&ctx, &base, &gu, &gw))
        .expect("grid");
    println!(
        "grid {}x{} = {} evaluations (2 threads): {:.2} s, best CV accuracy {:.4} at log2 C = \
         {:.3}, log2 gamma = {:.3}",
        gu.len(),
        gw.len(),
        grid.points.len(),
        t.elapsed().as_secs_f64(),
        grid.best.fitness.accuracy,
        grid.best.log2_c,
        grid.best.log2_gamma
    );
    let default = ctx.fitness(&base).expect("default fitness");
    println!(
        "default C = 1, gamma = 1/d: CV accuracy {:.4}",
        default.accuracy
    );
}
