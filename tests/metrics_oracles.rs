//! Metrics against their oracles:
//! - Tao & Zhou Table 4 from its unique confusion matrix (`../shared/oracles/f_table4/table4.json`,
//!   ALGORITHMS.md §9.1): exact fractions, f64 values and the paper's truncated percentages;
//! - precision–recall curve, average precision and trapezoid AUC against scikit-learn 1.9.1 on the
//!   SVM scores of the corn oracle (`e_svm_corn/pr_metrics.json`, row e4) to 1e-12, plus the
//!   sklearn docstring cases and our own generated tie case (numbers embedded below).

mod common;

use pomona::metrics::{
    ConfusionMatrix, Ratio, Rounding, auc, average_precision, average_precision_from_curve,
    macro_average_precision, precision_recall_curve,
};
use serde_json::Value;

fn json(path: &std::path::Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path:?}: {e}"))
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn parse_fraction(s: &str) -> Ratio {
    let (n, d) = s.split_once('/').expect("fraction n/d");
    Ratio::new(n.parse().unwrap(), d.parse().unwrap())
}

fn assert_close(name: &str, ours: &[f64], theirs: &[f64], tol: f64) {
    assert_eq!(ours.len(), theirs.len(), "{name}: length");
    for (i, (a, b)) in ours.iter().zip(theirs).enumerate() {
        assert!(
            (a - b).abs() <= tol,
            "{name}[{i}]: ours {a:e}, sklearn {b:e}"
        );
    }
}

/// Table 4: per-class recall, precision and one-vs-rest accuracy from the unique matrix equal
/// the oracle's exact fractions, their f64 values, and the paper's printed (truncated) percents.
#[test]
fn table4_from_unique_confusion_matrix() {
    let Some(shared) = common::shared_dir("table4_from_unique_confusion_matrix") else {
        return;
    };
    let t = json(&shared.join("oracles/f_table4/table4.json"));
    let rows: Vec<Vec<u64>> = t["confusion_matrix"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap())
                .collect()
        })
        .collect();
    assert_eq!(t["rows"], "true class");
    let m = ConfusionMatrix::from_rows(&rows).unwrap();
    assert_eq!(m.total(), t["n"].as_u64().unwrap());
    let report = m.report();
    let order: Vec<&str> = t["order"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(order, ["apple", "branch", "leaf"]);
    for (c, name) in order.iter().enumerate() {
        let o = &t["per_class"][*name];
        let ours = &report.per_class[c];
        let k = ours.counts;
        assert_eq!(k.true_positives, o["tp"].as_u64().unwrap(), "{name} tp");
        assert_eq!(k.false_negatives, o["fn"].as_u64().unwrap(), "{name} fn");
        assert_eq!(k.false_positives, o["fp"].as_u64().unwrap(), "{name} fp");
        assert_eq!(k.true_negatives, o["tn"].as_u64().unwrap(), "{name} tn");
        let printed = &t["paper_printed_percent"][*name];
        for (metric, ratio, paper_key) in [
            ("recall", ours.recall, "recall"),
            ("precision", ours.precision, "precision"),
            ("accuracy_one_vs_rest", ours.accuracy, "accuracy"),
        ] {
            let want = &o[metric];
            assert_eq!(
                ratio,
                parse_fraction(want["fraction"].as_str().unwrap()),
                "{name} {metric} fraction"
            );
            assert_eq!(
                ratio.value(),
                want["value"].as_f64().unwrap(),
                "{name} {metric} value"
            );
            let trunc = ratio.percent(2, Rounding::Truncate);
            assert_eq!(
                trunc,
                want["percent_truncated_2dp"].as_f64().unwrap(),
                "{name} {metric} truncated percent"
            );
            assert_eq!(
                trunc,
                printed[paper_key].as_f64().unwrap(),
                "{name} {metric} as printed in the paper"
            );
        }
    }
    assert_eq!(
        report.overall_accuracy,
        parse_fraction(t["overall_accuracy"]["fraction"].as_str().unwrap())
    );
    assert_eq!(
        report.overall_accuracy.value(),
        t["overall_accuracy"]["value"].as_f64().unwrap()
    );
    assert_eq!(
        m.macro_recall_exact().unwrap(),
        parse_fraction(t["macro_recall"]["fraction_reduced"].as_str().unwrap())
    );
    assert_eq!(
        m.macro_precision_exact().unwrap(),
        parse_fraction(t["macro_precision"]["fraction_reduced"].as_str().unwrap())
    );
    assert!((report.macro_recall - t["macro_recall"]["value"].as_f64().unwrap()).abs() < 1e-15);
    assert!(
        (report.macro_precision - t["macro_precision"]["value"].as_f64().unwrap()).abs() < 1e-15
    );
    assert!(!report.zero_division);
    // The paper's printed apple accuracy "92.30" is a truncation; rounding would print 92.31.
    assert_eq!(
        report.per_class[0]
            .accuracy
            .format_percent(2, Rounding::Truncate),
        "92.30"
    );
    assert_eq!(
        report.per_class[0]
            .accuracy
            .format_percent(2, Rounding::HalfEven),
        "92.31"
    );
}

/// The same matrix built from label pairs (rows = true class) gives the same counts, so the
/// orientation of the matrix is the §9.1 one and not its transpose.
#[test]
fn confusion_from_labels_rows_are_true_class() {
    let rows = [[53u64, 0, 6], [0, 8, 5], [3, 9, 33]];
    let (mut yt, mut yp) = (Vec::new(), Vec::new());
    for (t, row) in rows.iter().enumerate() {
        for (p, &n) in row.iter().enumerate() {
            for _ in 0..n {
                yt.push(t);
                yp.push(p);
            }
        }
    }
    let a = ConfusionMatrix::from_labels(&yt, &yp, 3).unwrap();
    assert_eq!(a, ConfusionMatrix::from_rows(&rows).unwrap());
    assert_eq!(a.get(2, 1), Some(9));
    let apple = a.class_metrics(0).unwrap();
    assert_eq!(apple.precision, Ratio::new(53, 56));
    assert_eq!(apple.f1, Ratio::new(106, 115));
    let classes: Vec<pomona::Class> = yt.iter().map(|&i| pomona::Class::TREE[i]).collect();
    let preds: Vec<pomona::Class> = yp.iter().map(|&i| pomona::Class::TREE[i]).collect();
    assert_eq!(ConfusionMatrix::from_classes(&classes, &preds).unwrap(), a);
}

/// e4: P-R curve, AP and AUC on the 900 SVM decision values equal scikit-learn's to 1e-12
/// (stem = dec_sklearn, leaf = −dec_sklearn).
#[test]
fn pr_curve_ap_auc_match_sklearn_on_svm_scores() {
    let Some(shared) = common::shared_dir("pr_curve_ap_auc_match_sklearn_on_svm_scores") else {
        return;
    };
    let dir = shared.join("oracles/e_svm_corn");
    let (dec, _) = common::npy_f64(&dir.join("dec_sklearn.npy"));
    let (labels, _) = common::npy_i64(&dir.join("labels.npy"));
    let (test_idx, _) = common::npy_i64(&dir.join("test_idx.npy"));
    let y: Vec<i64> = test_idx.iter().map(|&i| labels[i as usize]).collect();
    assert_eq!(y.len(), dec.len());
    let oracle = json(&dir.join("pr_metrics.json"));
    for (label, sign) in [("2", 1.0), ("1", -1.0)] {
        let o = &oracle["classes"][label];
        let positive: i64 = label.parse().unwrap();
        let yt: Vec<bool> = y.iter().map(|&v| v == positive).collect();
        let s: Vec<f64> = dec.iter().map(|&d| sign * d).collect();
        assert_eq!(
            yt.iter().filter(|&&b| b).count() as u64,
            o["n_positive"].as_u64().unwrap()
        );
        let curve = precision_recall_curve(&yt, &s).unwrap();
        let want = &o["precision_recall_curve"];
        assert_close(
            "precision",
            &curve.precision,
            &f64s(&want["precision"]),
            1e-12,
        );
        assert_close("recall", &curve.recall, &f64s(&want["recall"]), 1e-12);
        assert_close(
            "thresholds",
            &curve.thresholds,
            &f64s(&want["thresholds"]),
            0.0,
        );
        let ap = average_precision(&yt, &s).unwrap();
        let ap_want = o["average_precision_score"].as_f64().unwrap();
        let area = auc(&curve.recall, &curve.precision).unwrap();
        let area_want = o["auc_trapezoid_recall_precision"].as_f64().unwrap();
        eprintln!(
            "class {label}: AP {ap} (sklearn {ap_want}, Δ {:e}); AUC {area} (sklearn {area_want}, Δ {:e})",
            ap - ap_want,
            area - area_want
        );
        assert!((ap - ap_want).abs() <= 1e-12, "AP {ap} vs {ap_want}");
        assert!(
            (area - area_want).abs() <= 1e-12,
            "AUC {area} vs {area_want}"
        );
    }
}

/// §9.2 oracle (the sklearn docstring case): y = [0,0,1,1], s = [0.1,0.4,0.35,0.8].
#[test]
fn pr_curve_docstring_case() {
    let y = [false, false, true, true];
    let s = [0.1, 0.4, 0.35, 0.8];
    let c = precision_recall_curve(&y, &s).unwrap();
    assert_close(
        "precision",
        &c.precision,
        &[0.5, 2.0 / 3.0, 0.5, 1.0, 1.0],
        1e-15,
    );
    assert_eq!(c.recall, vec![1.0, 1.0, 0.5, 0.5, 0.0]);
    assert_eq!(c.thresholds, vec![0.1, 0.35, 0.4, 0.8]);
    let ap = average_precision_from_curve(&c);
    assert!((ap - 0.8333333333333333).abs() < 1e-15, "AP {ap}");
    let area = auc(&c.recall, &c.precision).unwrap();
    // sklearn 1.9.1: auc(recall, precision) = 0.7916666666666666
    assert!((area - 0.7916666666666666).abs() < 1e-15, "AUC {area}");
}

/// Ties: 40 scores on an 11-level grid, so every threshold collects a run of equal scores.
/// Reference values are our own, generated with scikit-learn 1.9.1 / numpy 2.4.6 by
/// ```text
/// python3 -c "
/// import numpy as np
/// from sklearn.metrics import precision_recall_curve as prc, average_precision_score as aps, auc
/// rng=np.random.default_rng(2026); y=rng.integers(0,2,40); k=rng.integers(0,11,40); s=k/10.0
/// p,r,t=prc(y,s); print(list(y),list(k),[repr(float(v)) for v in p],[repr(float(v)) for v in r],
///                      [repr(float(v)) for v in t],repr(aps(y,s)),repr(auc(r,p)))"
/// ```
#[test]
fn pr_curve_with_ties_matches_sklearn() {
    let y: [u8; 40] = [
        1, 0, 0, 1, 0, 0, 0, 0, 1, 0, 1, 1, 1, 1, 1, 0, 1, 1, 0, 0, 0, 1, 1, 1, 0, 1, 1, 1, 0, 1,
        1, 1, 1, 0, 0, 0, 0, 0, 0, 0,
    ];
    let k: [u8; 40] = [
        9, 5, 1, 4, 2, 7, 9, 0, 5, 4, 10, 4, 1, 2, 5, 6, 3, 4, 7, 3, 10, 2, 10, 9, 10, 8, 5, 6, 2,
        3, 5, 10, 8, 6, 6, 4, 4, 9, 0, 3,
    ];
    let yt: Vec<bool> = y.iter().map(|&v| v == 1).collect();
    let s: Vec<f64> = k.iter().map(|&v| f64::from(v) / 10.0).collect();
    let c = precision_recall_curve(&yt, &s).unwrap();
    let p_want = [
        0.5,
        0.5263157894736842,
        0.5277777777777778,
        0.53125,
        0.5357142857142857,
        0.5454545454545454,
        0.47058823529411764,
        0.5384615384615384,
        0.6363636363636364,
        0.5555555555555556,
        0.6,
        1.0,
    ];
    let r_want = [
        1.0, 1.0, 0.95, 0.85, 0.75, 0.6, 0.4, 0.35, 0.35, 0.25, 0.15, 0.0,
    ];
    let t_want = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0];
    assert_close("precision", &c.precision, &p_want, 1e-12);
    assert_close("recall", &c.recall, &r_want, 1e-12);
    assert_close("thresholds", &c.thresholds, &t_want, 0.0);
    let ap = average_precision(&yt, &s).unwrap();
    assert!((ap - 0.554387950156139).abs() <= 1e-12, "AP {ap}");
    let area = auc(&c.recall, &c.precision).unwrap();
    assert!((area - 0.5779438644860471).abs() <= 1e-12, "AUC {area}");
    // Shuffling the samples changes nothing (ties are grouped, not broken by position).
    let mut idx: Vec<usize> = (0..40).collect();
    idx.reverse();
    let yt2: Vec<bool> = idx.iter().map(|&i| yt[i]).collect();
    let s2: Vec<f64> = idx.iter().map(|&i| s[i]).collect();
    assert_eq!(precision_recall_curve(&yt2, &s2).unwrap(), c);
}

/// Multi-class macro AP, the sklearn docstring case: 0.77… (sklearn 1.9.1 prints
/// `0.7777777777777777` for `average_precision_score(y_true, y_scores)`).
#[test]
fn macro_average_precision_docstring_case() {
    let y = [0usize, 0, 1, 1, 2, 2];
    let s = [
        0.7, 0.2, 0.1, 0.4, 0.3, 0.3, 0.1, 0.8, 0.1, 0.2, 0.3, 0.5, 0.4, 0.4, 0.2, 0.1, 0.2, 0.7,
    ];
    let ap = macro_average_precision(&y, &s, 3).unwrap();
    assert!((ap - 0.7777777777777777).abs() <= 1e-12, "macro AP {ap}");
    assert!(macro_average_precision(&[0, 0, 1], &s[..9], 3).is_err());
}

/// Bad inputs are typed errors, not panics.
#[test]
fn pr_inputs_are_validated() {
    assert!(precision_recall_curve(&[true], &[0.1, 0.2]).is_err());
    assert!(precision_recall_curve(&[], &[]).is_err());
    assert!(precision_recall_curve(&[true, false], &[f64::NAN, 0.2]).is_err());
}
