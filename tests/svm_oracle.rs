//! The RBF C-SVC and svm-scale against the LIBSVM 3.24 oracle `oracles/e_svm_corn`
//! (ALGORITHMS.md §8.1–8.2; oracles README rows e2/e3): 2100 training and 900 test Color-FPFH
//! rows of a labelled corn scan, `svm-train -s 0 -t 2 -c 8 -g 0.05` at the default tolerance and
//! at `-e 1e-7`.

mod common;

use std::path::Path;

use pomona::classify::{ScaleMethod, Scaler, SvmBackend, SvmModel, SvmParams};

struct Oracle {
    train_raw: Vec<Vec<f64>>,
    train: Vec<Vec<f64>>,
    train_labels: Vec<i32>,
    test: Vec<Vec<f64>>,
}

fn rows(path: &Path) -> Vec<Vec<f64>> {
    let (v, s) = common::npy_f64(path);
    assert_eq!(s.len(), 2, "{path:?}: expected 2-D");
    v.chunks_exact(s[1]).map(|c| c.to_vec()).collect()
}

fn load(dir: &Path) -> Oracle {
    let features = rows(&dir.join("features.npy"));
    let (labels, _) = common::npy_i64(&dir.join("labels.npy"));
    let (train_idx, _) = common::npy_i64(&dir.join("train_idx.npy"));
    Oracle {
        train_raw: train_idx
            .iter()
            .map(|&i| features[i as usize].clone())
            .collect(),
        train: rows(&dir.join("train_scaled.npy")),
        train_labels: train_idx
            .iter()
            .map(|&i| labels[i as usize] as i32)
            .collect(),
        test: rows(&dir.join("test_scaled.npy")),
    }
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Trains C = 8, γ = 0.05 at tolerance `eps` with `backend` and returns (model, binary decision
/// values, labels).
/// Test predictions that differ from LIBSVM's.
fn mismatches(labels: &[i32], want: &[i64]) -> usize {
    labels
        .iter()
        .zip(want)
        .filter(|(a, b)| i64::from(**a) != **b)
        .count()
}

fn train(o: &Oracle, eps: f64, backend: SvmBackend) -> (SvmModel, Vec<f64>, Vec<i32>) {
    let params = SvmParams {
        c: 8.0,
        gamma: Some(0.05),
        eps,
        backend,
        ..SvmParams::default()
    };
    let t0 = std::time::Instant::now();
    let model = SvmModel::train(&o.train, &o.train_labels, &params).unwrap();
    eprintln!(
        "eps {eps:e}: {backend:?} training on 2100 x 39 took {:.3} s",
        t0.elapsed().as_secs_f64()
    );
    let pred = model.predict_many(&o.test).unwrap();
    let dec = pred.iter().map(|p| p.decision[0]).collect();
    let labels = pred.iter().map(|p| p.label).collect();
    (model, dec, labels)
}

#[test]
fn decision_values_match_libsvm_tight_tolerance_to_1e_3_with_identical_predictions() {
    let Some(shared) = common::shared_dir("svm_oracle tight") else {
        return;
    };
    let dir = shared.join("oracles/e_svm_corn");
    let o = load(&dir);
    let (want, _) = common::npy_f64(&dir.join("dec_libsvm_eps1e-7.npy"));
    let (pred, _) = common::npy_i64(&dir.join("pred_libsvm.npy"));
    for backend in [SvmBackend::Native, SvmBackend::Linfa] {
        let (model, dec, labels) = train(&o, 1e-7, backend);
        let diff = max_abs_diff(&dec, &want);
        let mismatches = mismatches(&labels, &pred);
        eprintln!(
            "tight (-e 1e-7) {backend:?}: max |dec - libsvm| = {diff:.3e}, nSV = {} {:?}, rho = {:.9}, \
         prediction mismatches = {mismatches}",
            model.n_support(),
            model.n_support_per_class(),
            model.binary[0].rho
        );
        // LIBSVM's label order is [1, 2] (first seen in training), dec > 0 means label 1.
        assert_eq!(model.classes, vec![1, 2]);
        // Issue gate 1e-3; README e2 expects 5e-5 at this tolerance (LIBSVM keeps Q in float32).
        assert!(diff <= 5e-5, "max |Δdec| = {diff}");
        assert_eq!(mismatches, 0);
        // svm.json → tight_tolerance: total_sv 324, rho −6.643932789807149.
        assert_eq!(model.n_support(), 324);
        assert!((model.binary[0].rho - -6.643932789807149).abs() <= 1e-3);
    }
}

#[test]
fn default_tolerance_matches_libsvm_within_the_oracles_bounds() {
    let Some(shared) = common::shared_dir("svm_oracle default") else {
        return;
    };
    let dir = shared.join("oracles/e_svm_corn");
    let o = load(&dir);
    let (want, _) = common::npy_f64(&dir.join("dec_libsvm.npy"));
    let (want_tight, _) = common::npy_f64(&dir.join("dec_libsvm_eps1e-7.npy"));
    let (pred, _) = common::npy_i64(&dir.join("pred_libsvm.npy"));
    for backend in [SvmBackend::Native, SvmBackend::Linfa] {
        let (model, dec, labels) = train(&o, 1e-3, backend);
        let diff = max_abs_diff(&dec, &want);
        let diff_tight = max_abs_diff(&dec, &want_tight);
        let mismatches = mismatches(&labels, &pred);
        eprintln!(
            "default (-e 1e-3) {backend:?}: max |dec - libsvm| = {diff:.3e}, vs tight libsvm = {diff_tight:.3e}, \
         nSV = {} {:?}, mismatches = {mismatches}",
            model.n_support(),
            model.n_support_per_class()
        );
        // README e2: |Δdec| ≤ 2e-3 at ε = 1e-3, identical predictions, SV count 324 ± 1 %.
        assert!(diff <= 2e-3, "max |Δdec| = {diff}");
        assert_eq!(mismatches, 0);
        assert!((model.n_support() as f64 - 324.0).abs() <= 3.24);
    }
}

#[test]
fn scaler_reproduces_svm_scale_on_the_oracle() {
    let Some(shared) = common::shared_dir("svm_oracle scaling") else {
        return;
    };
    let dir = shared.join("oracles/e_svm_corn");
    let o = load(&dir);
    let scaler = Scaler::fit(&o.train_raw, ScaleMethod::default()).unwrap();
    let text = std::fs::read_to_string(dir.join("scaling.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let vec_of = |k: &str| -> Vec<f64> {
        json[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    assert_eq!(scaler.offset, vec_of("feature_min"), "per-feature minima");
    assert_eq!(scaler.spread, vec_of("feature_max"), "per-feature maxima");
    let scaled = scaler.transform(&o.train_raw).unwrap();
    let flat: Vec<f64> = scaled.concat();
    let want: Vec<f64> = o.train.concat();
    let diff = max_abs_diff(&flat, &want);
    let lo = flat.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = flat.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    eprintln!("scaling: max |ours - svm-scale %g output| = {diff:.3e}, range [{lo}, {hi}]");
    // svm-scale prints %g (6 significant digits): README e2 bound 1e-5.
    assert!(diff <= 1e-5, "max |Δ| = {diff}");
    assert_eq!((lo, hi), (-1.0, 1.0));
}

/// GA (§8.3b defaults) versus a grid search with the same number of CV evaluations, on a
/// 600-row subset (every 7th row and the next) of the oracle's training rows (about the 590
/// segments of the paper's training set), 5-fold stratified CV (the oracle's points are independent samples, so
/// each is its own group). Slow (minutes): `cargo test --release --test svm_oracle -- --ignored`.
#[test]
#[ignore]
fn ga_versus_grid_search_of_the_same_budget_on_the_oracle() {
    use pomona::classify::ga::{GaParams, grid_for_budget};
    use pomona::classify::{grid_search, grouped_stratified_folds, tune_svm};
    let Some(shared) = common::shared_dir("svm_oracle ga vs grid") else {
        return;
    };
    let o = load(&shared.join("oracles/e_svm_corn"));
    // POMONA_GA_FULL=1 uses all 2100 rows instead (about 10 times slower).
    let full = std::env::var("POMONA_GA_FULL").is_ok_and(|v| v == "1");
    let pick: Vec<usize> = (0..o.train.len()).filter(|i| full || i % 7 < 2).collect();
    let x: Vec<Vec<f64>> = pick.iter().map(|&i| o.train[i].clone()).collect();
    let y: Vec<i32> = pick.iter().map(|&i| o.train_labels[i]).collect();
    let ga = GaParams {
        seed: 1,
        ..GaParams::default()
    };
    let t0 = std::time::Instant::now();
    let res = tune_svm(&x, &y, None, &SvmParams::default(), &ga, None).unwrap();
    let t_ga = t0.elapsed().as_secs_f64();
    let (gu, gw) = grid_for_budget(&ga, res.evaluations);
    let folds = grouped_stratified_folds(&y, None, ga.folds, ga.seed).unwrap();
    let t1 = std::time::Instant::now();
    let grid = grid_search(&x, &y, &folds, &SvmParams::default(), &gu, &gw).unwrap();
    let t_grid = t1.elapsed().as_secs_f64();
    let default = pomona::classify::cv_fitness(&x, &y, &folds, &SvmParams::default()).unwrap();
    eprintln!(
        "n = {}: GA best CV acc {:.4} (C = {:.4}, gamma = {:.5}) after {} generations, {} evaluations, \
         stopped early {}, {t_ga:.1} s; grid {}x{} = {} evaluations best CV acc {:.4} (C = {:.4}, \
         gamma = {:.5}), {t_grid:.1} s; default C = 1, gamma = 1/d CV acc {:.4}",
        x.len(),
        res.best.fitness.accuracy,
        res.best.c(),
        res.best.gamma(),
        res.history.len() - 1,
        res.evaluations,
        res.stopped_early,
        gu.len(),
        gw.len(),
        grid.points.len(),
        grid.best.fitness.accuracy,
        grid.best.c(),
        grid.best.gamma(),
        default.accuracy
    );
    for g in &res.history {
        eprintln!(
            "  gen {:2}: best {:.4} mean {:.4} evals {}",
            g.generation, g.best.fitness.accuracy, g.mean_accuracy, g.evaluations
        );
    }
    // §8.3 oracle: GA-CV accuracy ≥ grid-search CV accuracy − 1 pp.
    assert!(res.best.fitness.accuracy >= grid.best.fitness.accuracy - 0.01);
}
