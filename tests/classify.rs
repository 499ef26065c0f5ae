//! Properties of the classifier core (ALGORITHMS.md §8): GA tuner, grouped CV, multi-class SVM,
//! k-NN and random forest, on synthetic problems with known answers.

mod common;

use std::collections::HashMap;

use pomona::classify::ga::{Fitness, GaParams, ga_optimise, grid_for_budget};
use pomona::classify::toy::{ToyParams, keypoint_problem};
use pomona::classify::{
    CvContext, ForestParams, Knn, KnnParams, RandomForest, SvmBackend, SvmModel, SvmParams,
    cv_fitness, grouped_stratified_folds, tune_svm,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// 4×4 checkerboard on [−1, 1]² (label by cell parity), `per_group` consecutive samples share a
/// group id and a cell. The default γ = 1/d = 0.5 with C = 1 is too smooth for it.
fn checkerboard(
    n_groups: usize,
    per_group: usize,
    seed: u64,
) -> (Vec<Vec<f64>>, Vec<i32>, Vec<i64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut x, mut y, mut g) = (Vec::new(), Vec::new(), Vec::new());
    for gid in 0..n_groups {
        let cx = rng.random_range(0..4usize);
        let cy = rng.random_range(0..4usize);
        for _ in 0..per_group {
            let px = -1.0 + 0.5 * (cx as f64 + rng.random_range(0.05..0.95));
            let py = -1.0 + 0.5 * (cy as f64 + rng.random_range(0.05..0.95));
            x.push(vec![px, py]);
            y.push(((cx + cy) % 2) as i32 + 1);
            g.push(gid as i64);
        }
    }
    (x, y, g)
}

/// `k` Gaussian blobs in `d` dimensions, centres `sep` apart on the axes.
fn blobs(n_per: usize, k: usize, d: usize, sep: f64, seed: u64) -> (Vec<Vec<f64>>, Vec<i32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for i in 0..n_per * k {
        let c = i % k;
        let row: Vec<f64> = (0..d)
            .map(|j| {
                let centre = if j == c % d { sep } else { 0.0 };
                let u1: f64 = rng.random_range(1e-12..1.0);
                let u2: f64 = rng.random::<f64>();
                centre + (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
            })
            .collect();
        x.push(row);
        y.push([7, 3, 5, 9][c]);
    }
    (x, y)
}

#[test]
fn ga_finds_the_optimum_of_a_synthetic_fitness_within_0_05_and_stays_in_bounds() {
    let (us, ws) = (3.3, -7.1);
    let params = GaParams {
        seed: 11,
        ..GaParams::default()
    };
    let res = ga_optimise(
        |u, w| {
            Ok(Fitness {
                accuracy: -((u - us).powi(2) + (w - ws).powi(2)),
                macro_recall: 0.0,
            })
        },
        &params,
        None,
    )
    .unwrap();
    let (u, w) = (res.best.log2_c, res.best.log2_gamma);
    eprintln!(
        "synthetic optimum ({us}, {ws}): GA found ({u:.4}, {w:.4}) after {} generations, {} evaluations",
        res.history.len() - 1,
        res.evaluations
    );
    assert!((u - us).abs() <= 0.05 && (w - ws).abs() <= 0.05);
    for gen_ in &res.history {
        for c in &gen_.population {
            assert!((-5.0..=15.0).contains(&c.log2_c) && (-15.0..=3.0).contains(&c.log2_gamma));
        }
    }
    // The best-so-far accuracy never decreases along the history.
    for w2 in res.history.windows(2) {
        assert!(w2[1].best.fitness.accuracy >= w2[0].best.fitness.accuracy);
    }
}

#[test]
fn ga_svm_is_deterministic_for_a_seed_and_beats_or_equals_the_default_cv_accuracy() {
    let (x, y, g) = checkerboard(40, 4, 5);
    let ga = GaParams {
        population: 8,
        max_generations: 8,
        patience: 4,
        seed: 3,
        ..GaParams::default()
    };
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let progress = |_: &pomona::classify::ga::GaProgress| {
        calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    };
    let a = tune_svm(
        &x,
        &y,
        Some(&g),
        &SvmParams::default(),
        &ga,
        Some(&progress),
    )
    .unwrap();
    let b = tune_svm(&x, &y, Some(&g), &SvmParams::default(), &ga, None).unwrap();
    assert_eq!(a, b, "same seed, same result and history");
    assert_eq!(
        calls.load(std::sync::atomic::Ordering::Relaxed),
        a.history.len()
    );
    let other = tune_svm(
        &x,
        &y,
        Some(&g),
        &SvmParams::default(),
        &GaParams {
            seed: 4,
            ..ga.clone()
        },
        None,
    )
    .unwrap();
    assert_ne!(
        a.history, other.history,
        "another seed explores differently"
    );

    let folds = grouped_stratified_folds(&y, Some(&g), 5, ga.seed).unwrap();
    let default = cv_fitness(&x, &y, &folds, &SvmParams::default()).unwrap();
    eprintln!(
        "checkerboard: default (C = 1, gamma = 1/d) CV accuracy {:.4}; GA best {:.4} at C = {:.3}, \
         gamma = {:.3} ({} evaluations)",
        default.accuracy,
        a.best.fitness.accuracy,
        a.best.c(),
        a.best.gamma(),
        a.evaluations
    );
    assert!(a.best.fitness.accuracy >= default.accuracy);
    assert!(a.best.fitness.accuracy > 0.8);
}

#[test]
fn grouped_cv_never_puts_one_group_in_two_folds_and_keeps_classes_balanced() {
    let (_, y, g) = checkerboard(97, 5, 8);
    for k in [2, 5, 10] {
        let folds = grouped_stratified_folds(&y, Some(&g), k, 1).unwrap();
        let mut fold_of_group: HashMap<i64, usize> = HashMap::new();
        for (i, &f) in folds.fold_of.iter().enumerate() {
            assert!(f < k);
            let prev = *fold_of_group.entry(g[i]).or_insert(f);
            assert_eq!(prev, f, "group {} in folds {prev} and {f}", g[i]);
        }
        for f in 0..k {
            let (train, valid) = folds.split(f);
            assert!(!valid.is_empty(), "fold {f} of {k} empty");
            assert_eq!(train.len() + valid.len(), y.len());
            let share = valid.iter().filter(|&&i| y[i] == 1).count() as f64 / valid.len() as f64;
            let overall = y.iter().filter(|&&l| l == 1).count() as f64 / y.len() as f64;
            assert!(
                (share - overall).abs() < 0.15,
                "fold {f}: share {share} vs {overall}"
            );
        }
    }
    // Without groups every sample is its own group; too few groups is an error, not a panic.
    assert!(grouped_stratified_folds(&y, None, 5, 1).is_ok());
    assert!(
        grouped_stratified_folds(&y[..10], Some(&[0, 0, 0, 0, 0, 1, 1, 1, 1, 1]), 5, 1).is_err()
    );
}

#[test]
fn multiclass_svm_separates_blobs_and_round_trips_through_serde() {
    let (x, y) = blobs(40, 3, 4, 4.0, 2);
    let model = SvmModel::train(&x, &y, &SvmParams::default()).unwrap();
    assert_eq!(
        model.classes,
        vec![7, 3, 5],
        "LIBSVM order: first appearance"
    );
    assert_eq!(model.binary.len(), 3);
    let (xt, yt) = blobs(40, 3, 4, 4.0, 99);
    let pred = model.predict(&xt).unwrap();
    let acc = pred.iter().zip(&yt).filter(|(a, b)| a == b).count() as f64 / yt.len() as f64;
    eprintln!("3 blobs: test accuracy {acc:.4}, nSV {}", model.n_support());
    assert!(acc > 0.9);
    let json = serde_json::to_string(&model).unwrap();
    let back: SvmModel = serde_json::from_str(&json).unwrap();
    for r in xt.iter().take(20) {
        assert_eq!(
            model.decision_values(r).unwrap(),
            back.decision_values(r).unwrap()
        );
    }
    // Malformed input is a typed error.
    assert!(SvmModel::train(&x, &y[1..], &SvmParams::default()).is_err());
    assert!(model.decision_values(&[0.0; 3]).is_err());
}

/// Writes rows in LIBSVM's sparse text format.
fn write_libsvm(path: &std::path::Path, x: &[Vec<f64>], y: &[i32]) {
    let mut s = String::new();
    for (r, l) in x.iter().zip(y) {
        s.push_str(&l.to_string());
        for (j, v) in r.iter().enumerate() {
            s.push_str(&format!(" {}:{v:.17e}", j + 1));
        }
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn multiclass_one_vs_one_matches_libsvm_svm_train_when_installed() {
    let train_bin = std::path::Path::new("/usr/bin/svm-train");
    if !train_bin.exists() {
        eprintln!("multiclass libsvm check: skipped, /usr/bin/svm-train is absent");
        return;
    }
    let (x, y) = blobs(50, 4, 3, 2.5, 21);
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("train.txt");
    let model_path = dir.path().join("model.txt");
    write_libsvm(&data, &x, &y);
    let out = std::process::Command::new(train_bin)
        .args([
            "-s", "0", "-t", "2", "-c", "4", "-g", "0.5", "-e", "1e-7", "-q",
        ])
        .arg(&data)
        .arg(&model_path)
        .output()
        .unwrap();
    assert!(out.status.success(), "svm-train failed: {out:?}");
    let text = std::fs::read_to_string(&model_path).unwrap();
    let field = |k: &str| -> Vec<f64> {
        text.lines()
            .find(|l| l.starts_with(k))
            .unwrap()
            .split_whitespace()
            .skip(1)
            .map(|v| v.parse().unwrap())
            .collect()
    };
    let (xt, yt) = blobs(50, 4, 3, 2.5, 22);
    for backend in [SvmBackend::Native, SvmBackend::Linfa] {
        let params = SvmParams {
            c: 4.0,
            gamma: Some(0.5),
            eps: 1e-7,
            backend,
            ..SvmParams::default()
        };
        let ours = SvmModel::train(&x, &y, &params).unwrap();
        let labels: Vec<i32> = field("label").iter().map(|&v| v as i32).collect();
        assert_eq!(ours.classes, labels);
        let rho = field("rho");
        let nr_sv: Vec<usize> = field("nr_sv").iter().map(|&v| v as usize).collect();
        let max_rho = ours
            .binary
            .iter()
            .zip(&rho)
            .map(|(b, r)| (b.rho - r).abs())
            .fold(0.0, f64::max);
        eprintln!(
            "4-class vs svm-train, {backend:?}: max |Δrho| over 6 pairs = {max_rho:.2e}, nr_sv ours {:?} libsvm {nr_sv:?}",
            ours.n_support_per_class()
        );
        assert!(max_rho <= 1e-3);
        assert_eq!(ours.n_support_per_class(), nr_sv);
        // Predictions: svm-predict on a fresh test set.
        let test = dir.path().join("test.txt");
        let pred_path = dir.path().join("pred.txt");
        write_libsvm(&test, &xt, &yt);
        let out = std::process::Command::new("/usr/bin/svm-predict")
            .args(["-q"])
            .arg(&test)
            .arg(&model_path)
            .arg(&pred_path)
            .output()
            .unwrap();
        assert!(out.status.success(), "svm-predict failed: {out:?}");
        let theirs: Vec<i32> = std::fs::read_to_string(&pred_path)
            .unwrap()
            .lines()
            .map(|l| l.trim().parse::<f64>().unwrap() as i32)
            .collect();
        assert_eq!(ours.predict(&xt).unwrap(), theirs);
    }
}

#[test]
fn knn_matches_brute_force_neighbours_and_votes() {
    for d in [3usize, 39, 7] {
        let (x, y) = blobs(100, 3, d, 1.5, d as u64);
        let knn = Knn::fit(&x, &y, KnnParams::default()).unwrap();
        let (q, _) = blobs(30, 3, d, 1.5, 1000 + d as u64);
        for qi in &q {
            let mut brute: Vec<(f64, usize)> = x
                .iter()
                .enumerate()
                .map(|(i, r)| (r.iter().zip(qi).map(|(a, b)| (a - b) * (a - b)).sum(), i))
                .collect();
            brute.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            brute.truncate(5);
            let got = knn.neighbours(qi).unwrap();
            let gi: Vec<usize> = got.iter().map(|p| p.1).collect();
            let bi: Vec<usize> = brute.iter().map(|p| p.1).collect();
            assert_eq!(gi, bi, "d = {d}");
            for (g, b) in got.iter().zip(&brute) {
                assert!((g.0 - b.0).abs() <= 1e-9 * (1.0 + b.0));
            }
            // Majority vote, ties to the smallest label.
            let mut votes: Vec<(i32, usize)> = Vec::new();
            for &(_, i) in &brute {
                match votes.iter_mut().find(|v| v.0 == y[i]) {
                    Some(v) => v.1 += 1,
                    None => votes.push((y[i], 1)),
                }
            }
            votes.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            assert_eq!(knn.predict_one(qi).unwrap(), votes[0].0);
        }
    }
    // Duplicate coordinates (many scaled features sit exactly at −1) still build and query.
    let x: Vec<Vec<f64>> = (0..500)
        .map(|i| {
            let mut r = vec![-1.0; 39];
            r[0] = (i % 7) as f64;
            r
        })
        .collect();
    let y: Vec<i32> = (0..500).map(|i: i32| i % 2).collect();
    let knn = Knn::fit(&x, &y, KnnParams { k: 3 }).unwrap();
    let nb = knn.neighbours(&x[0]).unwrap();
    assert_eq!(nb.iter().map(|p| p.1).collect::<Vec<_>>(), vec![0, 7, 14]);
}

#[test]
fn random_forest_is_accurate_on_a_separable_problem_and_deterministic_for_a_seed() {
    let (x, y) = blobs(100, 3, 6, 5.0, 4);
    let (xt, yt) = blobs(60, 3, 6, 5.0, 5);
    let p = ForestParams {
        seed: 9,
        ..ForestParams::default()
    };
    let rf = RandomForest::fit(&x, &y, p).unwrap();
    let pred = rf.predict(&xt).unwrap();
    let acc = pred.iter().zip(&yt).filter(|(a, b)| a == b).count() as f64 / yt.len() as f64;
    eprintln!(
        "random forest on separable blobs: test accuracy {acc:.4}, {} trees",
        rf.trees.len()
    );
    assert!(acc >= 0.95);
    assert_eq!(rf.trees.len(), 100);
    let again = RandomForest::fit(&x, &y, p).unwrap();
    assert_eq!(rf, again, "same seed, same forest");
    let other = RandomForest::fit(&x, &y, ForestParams { seed: 10, ..p }).unwrap();
    assert_ne!(rf.trees, other.trees);
    let prob = rf.predict_proba(&xt[0]).unwrap();
    assert!((prob.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    // Training accuracy of fully grown trees on their own data is near perfect.
    let train_acc = rf
        .predict(&x)
        .unwrap()
        .iter()
        .zip(&y)
        .filter(|(a, b)| a == b)
        .count() as f64
        / y.len() as f64;
    assert!(train_acc >= 0.99);
}

#[test]
fn grid_for_budget_stays_within_budget_and_bounds() {
    let p = GaParams::default();
    for budget in [4, 20, 100, 347, 1020] {
        let (u, w) = grid_for_budget(&p, budget);
        assert!(u.len() * w.len() <= budget && u.len() * w.len() * 10 >= budget * 8);
        assert_eq!((u[0], *u.last().unwrap()), (-5.0, 15.0));
        assert_eq!((w[0], *w.last().unwrap()), (-15.0, 3.0));
    }
}

#[test]
fn native_and_linfa_backends_agree_on_a_three_class_keypoint_problem() {
    let toy = keypoint_problem(&ToyParams {
        segments_per_class: vec![12, 8, 15],
        seed: 4,
        ..ToyParams::default()
    })
    .unwrap();
    let (x, y) = (&toy.rows, &toy.labels);
    let train = |backend, shrinking| {
        let p = SvmParams {
            c: 2.0,
            gamma: Some(0.05),
            eps: 1e-6,
            backend,
            shrinking,
            ..SvmParams::default()
        };
        SvmModel::train(x, y, &p).unwrap()
    };
    let linfa = train(SvmBackend::Linfa, false);
    for shrinking in [true, false] {
        let native = train(SvmBackend::Native, shrinking);
        let mut max = 0.0f64;
        for r in x {
            let a = native.decision_values(r).unwrap();
            let b = linfa.decision_values(r).unwrap();
            for (u, v) in a.iter().zip(&b) {
                max = max.max((u - v).abs());
            }
        }
        eprintln!(
            "n = {}: native (shrinking {shrinking}) vs linfa max |Δdec| = {max:.2e}, nSV {} vs {}",
            x.len(),
            native.n_support(),
            linfa.n_support()
        );
        assert!(max <= 1e-3, "max |Δdec| = {max}");
        assert_eq!(native.predict(x).unwrap(), linfa.predict(x).unwrap());
        assert_eq!(native.n_support_per_class(), linfa.n_support_per_class());
    }
}

#[test]
fn class_scores_have_one_column_per_class_and_rank_the_predicted_class_first() {
    let (x, y) = blobs(30, 3, 4, 4.0, 6);
    let model = SvmModel::train(&x, &y, &SvmParams::default()).unwrap();
    let scores = model.class_scores(&x).unwrap();
    let pred = model.predict_many(&x).unwrap();
    assert_eq!(scores.len(), x.len());
    for (s, p) in scores.iter().zip(&pred) {
        assert_eq!(s.len(), 3);
        let top = (0..3).max_by(|&a, &b| s[a].total_cmp(&s[b])).unwrap();
        // Without a tied vote the argmax of the scores is the predicted class.
        let max_votes = *p.votes.iter().max().unwrap();
        if p.votes.iter().filter(|&&v| v == max_votes).count() == 1 {
            assert_eq!(model.classes[top], p.label);
        }
    }
    assert!(model.class_scores(&[vec![0.0; 2]]).is_err());
}

#[test]
fn training_budget_gives_grouped_stratified_subsets_and_validates_on_whole_folds() {
    let toy = keypoint_problem(&ToyParams {
        segments_per_class: vec![30, 15, 50],
        seed: 2,
        ..ToyParams::default()
    })
    .unwrap();
    let folds = grouped_stratified_folds(&toy.labels, Some(&toy.groups), 5, 7).unwrap();
    let full = CvContext::new(&toy.rows, &toy.labels, Some(&toy.groups), &folds, None, 7).unwrap();
    let budget = 200;
    let budgeted = || {
        CvContext::new(
            &toy.rows,
            &toy.labels,
            Some(&toy.groups),
            &folds,
            Some(budget),
            7,
        )
        .unwrap()
    };
    let cut = budgeted();
    eprintln!(
        "n = {}: training sizes without budget {:?}, with budget {budget}: {:?}",
        toy.rows.len(),
        full.train_sizes(),
        cut.train_sizes()
    );
    for (f, (&a, &b)) in full
        .train_sizes()
        .iter()
        .zip(&cut.train_sizes())
        .enumerate()
    {
        assert!(a > budget, "fold {f}: the budget must bite in this test");
        // Whole groups are taken, so a subset can exceed the budget by less than one group per class.
        assert!(
            b <= budget + 3 * 15 && b >= budget / 2,
            "fold {f}: {b} samples"
        );
    }
    // The fast context gives the same fitness as training a model per fold when there is no budget.
    let p = SvmParams {
        c: 4.0,
        gamma: Some(0.03),
        ..SvmParams::default()
    };
    let fast = full.fitness(&p).unwrap();
    let slow = full
        .fitness(&SvmParams {
            backend: SvmBackend::Linfa,
            ..p.clone()
        })
        .unwrap();
    let reference = cv_fitness(&toy.rows, &toy.labels, &folds, &p).unwrap();
    eprintln!(
        "CV accuracy: native context {:.4}, linfa {:.4}, cv_fitness {:.4}, budgeted {:.4}",
        fast.accuracy,
        slow.accuracy,
        reference.accuracy,
        cut.fitness(&p).unwrap().accuracy
    );
    assert!((fast.accuracy - slow.accuracy).abs() <= 0.005);
    assert_eq!(fast, reference);
    // Deterministic for a seed.
    let again = budgeted();
    assert_eq!(again.train_sizes(), cut.train_sizes());
    assert_eq!(again.fitness(&p).unwrap(), cut.fitness(&p).unwrap());
}

/// Issue 5 item 8: GA-SVM tuning on a Table 3-sized problem (590 segments, 3–15 keypoints each,
/// 39-D) in under 20 s on 2 threads. Timing test, so ignored by default:
/// `cargo test --release --test classify -- --ignored --nocapture`.
#[test]
#[ignore]
fn ga_on_a_table_3_sized_keypoint_problem_takes_under_20_s_on_2_threads() {
    let toy = keypoint_problem(&ToyParams {
        seed: 1,
        ..ToyParams::default()
    })
    .unwrap();
    let ga = GaParams {
        seed: 1,
        ..GaParams::default()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let t = std::time::Instant::now();
    let res = pool
        .install(|| {
            tune_svm(
                &toy.rows,
                &toy.labels,
                Some(&toy.groups),
                &SvmParams::default(),
                &ga,
                None,
            )
        })
        .unwrap();
    let secs = t.elapsed().as_secs_f64();
    eprintln!(
        "GA on {} rows / 590 segments: {secs:.2} s, {} generations, {} evaluations, best {:.4} \
         at log2 C = {:.3}, log2 gamma = {:.3}",
        toy.rows.len(),
        res.history.len() - 1,
        res.evaluations,
        res.best.fitness.accuracy,
        res.best.log2_c,
        res.best.log2_gamma
    );
    assert!(secs < 20.0, "GA took {secs:.1} s");
}

#[test]
fn knn_round_trips_through_serde_with_identical_predictions() {
    let (x, y) = blobs(30, 3, 39, 3.0, 8);
    let knn = Knn::fit(&x, &y, KnnParams::default()).unwrap();
    let json = serde_json::to_string(&knn).unwrap();
    let back: Knn = serde_json::from_str(&json).unwrap();
    let (xt, _) = blobs(20, 3, 39, 3.0, 9);
    assert_eq!(knn.predict(&xt).unwrap(), back.predict(&xt).unwrap());
    assert_eq!(knn.classes(), back.classes());
    // A corrupted training set is a deserialisation error, not a panic.
    let bad = json.replacen("\"k\":5", "\"k\":0", 1);
    assert!(serde_json::from_str::<Knn>(&bad).is_err());
}
