//! The report writer: every file appears, the HTML is self-contained, the numbers in the tables
//! are the metrics module's, the drawn P-R steps integrate to the AP, output is deterministic,
//! and inconsistent input is a typed error.

use pomona::Class;
use pomona::metrics::{Rounding, average_precision};
use pomona::report::{
    Curve, FruitOutline, ReportData, SceneView, ScoredSet, evaluate_set, write_report,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn classes() -> Vec<String> {
    ["apple", "branch", "leaf"].map(String::from).to_vec()
}

/// A synthetic 3-class test set: scores = one-hot truth + noise of width `noise`.
fn scored(name: &str, n: usize, noise: f64, seed: u64) -> ScoredSet {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut set = ScoredSet {
        name: name.into(),
        ..Default::default()
    };
    for i in 0..n {
        let t = i % 3;
        let s: Vec<f64> = (0..3)
            .map(|c| f64::from(u8::from(c == t)) + noise * rng.random::<f64>())
            .collect();
        let p = (0..3).max_by(|&a, &b| s[a].total_cmp(&s[b])).unwrap();
        set.truth.push(t);
        set.predicted.push(p);
        set.scores.push(s);
    }
    set.facts.push(("dimension".into(), "39".into()));
    set
}

fn scene() -> SceneView {
    // A small "tree": a leaf sheet, a branch line and two apple spheres, 1.5 m in front.
    let mut positions = Vec::new();
    let mut cls = Vec::new();
    for i in 0..60 {
        for j in 0..40 {
            positions.push([-0.4 + i as f64 * 0.012, -0.3 + j as f64 * 0.012, 1.6]);
            cls.push(Some(Class::Leaf));
        }
    }
    for k in 0..200 {
        positions.push([0.0, -0.4 + k as f64 * 0.004, 1.55]);
        cls.push(Some(Class::Branch));
    }
    let fruits = [
        FruitOutline {
            centre: [0.1, 0.0, 1.45],
            radius: 0.04,
        },
        FruitOutline {
            centre: [-0.15, 0.1, 1.45],
            radius: 0.035,
        },
    ];
    for f in &fruits {
        for a in 0..40 {
            for b in 0..20 {
                let th = a as f64 / 40.0 * std::f64::consts::TAU;
                let ph = b as f64 / 20.0 * std::f64::consts::PI;
                positions.push([
                    f.centre[0] + f.radius * ph.sin() * th.cos(),
                    f.centre[1] + f.radius * ph.sin() * th.sin(),
                    f.centre[2] - f.radius * ph.cos().abs(),
                ]);
                cls.push(Some(Class::Apple));
            }
        }
    }
    cls[0] = None;
    SceneView {
        caption: "synthetic test scene".into(),
        positions,
        classes: cls,
        fruits: fruits.to_vec(),
    }
}

fn data() -> ReportData {
    ReportData {
        title: "Pomona report test".into(),
        classes: classes(),
        provenance: vec![("seed".into(), "1".into())],
        main: scored("Color-FPFH + GA-SVM", 117, 1.2, 1),
        descriptors: vec![
            scored("Color-FPFH", 117, 1.2, 1),
            scored("FPFH", 117, 1.8, 2),
        ],
        classifiers: vec![scored("GA-SVM", 117, 1.2, 1), scored("KNN", 117, 2.0, 3)],
        scene: Some(scene()),
        rounding: Rounding::HalfEven,
    }
}

#[test]
fn report_writes_every_file_and_is_deterministic() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    let b = tmp.path().join("b");
    let d = data();
    let out = write_report(&a, &d).unwrap();
    write_report(&b, &d).unwrap();
    let names = [
        "report.html",
        "report.md",
        "metrics.json",
        "per_class.csv",
        "confusion.csv",
        "pr_curves.csv",
        "pr_classes.svg",
        "pr_classes.png",
        "confusion.svg",
        "confusion.png",
        "pr_descriptors.svg",
        "pr_descriptors.png",
        "pr_classifiers.svg",
        "pr_classifiers.png",
        "scene.svg",
        "scene.png",
    ];
    for n in names {
        let pa = std::fs::read(a.join(n)).unwrap_or_else(|e| panic!("{n}: {e}"));
        let pb = std::fs::read(b.join(n)).unwrap();
        assert!(!pa.is_empty(), "{n} is empty");
        assert_eq!(pa, pb, "{n} differs between two runs on the same data");
    }
    assert_eq!(out.files.len(), names.len());
    // Set POMONA_KEEP_REPORT=DIR to look at the pictures.
    if let Some(keep) = std::env::var_os("POMONA_KEEP_REPORT") {
        std::fs::create_dir_all(&keep).unwrap();
        for n in names {
            std::fs::copy(a.join(n), std::path::Path::new(&keep).join(n)).unwrap();
        }
    }
    // PNGs decode at their stated size.
    let img = image::open(a.join("confusion.png")).unwrap();
    assert!(img.width() > 300 && img.height() > 300);
    let scene = image::open(a.join("scene.png")).unwrap().to_rgb8();
    // The scene shows class colours: some apple-red and leaf-green pixels.
    let count = |c: [u8; 3]| {
        scene
            .pixels()
            .filter(|p| {
                p.0.iter()
                    .zip(c)
                    .all(|(&v, w)| (v as i32 - w as i32).abs() <= 90 && v <= w.max(40))
            })
            .count()
    };
    assert!(count(Class::Apple.color()) > 100, "no apple pixels");
    assert!(count(Class::Leaf.color()) > 1000, "no leaf pixels");
}

#[test]
fn html_is_self_contained() {
    let tmp = tempfile::tempdir().unwrap();
    write_report(tmp.path(), &data()).unwrap();
    let html = std::fs::read_to_string(tmp.path().join("report.html")).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>"));
    for bad in [
        "<script",
        "<link",
        "src=\"http",
        "href=\"http",
        "@import",
        "url(http",
    ] {
        assert!(!html.contains(bad), "report.html references {bad}");
    }
    // Every figure is inlined.
    assert_eq!(html.matches("<svg").count(), 5, "five inline figures");
    assert!(
        html.contains("data:image/png;base64,"),
        "scene raster inlined"
    );
    assert!(!html.contains("<?xml"));
    let md = std::fs::read_to_string(tmp.path().join("report.md")).unwrap();
    assert!(md.contains("![P-R per class](pr_classes.png)"));
}

#[test]
fn tables_carry_the_metrics_module_numbers() {
    let tmp = tempfile::tempdir().unwrap();
    let d = data();
    let out = write_report(tmp.path(), &d).unwrap();
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("metrics.json")).unwrap()).unwrap();
    for c in 0..3 {
        let y: Vec<bool> = d.main.truth.iter().map(|&t| t == c).collect();
        let s: Vec<f64> = d.main.scores.iter().map(|r| r[c]).collect();
        let ap = average_precision(&y, &s).unwrap();
        assert_eq!(out.main.ranking[c].average_precision, Some(ap));
        assert_eq!(
            json["main"]["per_class"][c]["average_precision"].as_f64(),
            Some(ap)
        );
        let cm = out.main.report.per_class[c];
        assert_eq!(
            json["main"]["per_class"][c]["recall"]["fraction"],
            cm.recall.to_string()
        );
    }
    let n: u64 = json["main"]["n"].as_u64().unwrap();
    assert_eq!(n, 117);
    let conf = std::fs::read_to_string(tmp.path().join("confusion.csv")).unwrap();
    let rows = out.main.confusion.rows();
    let first: Vec<u64> = conf
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .skip(1)
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(first, rows[0]);
    let per_class = std::fs::read_to_string(tmp.path().join("per_class.csv")).unwrap();
    // header + 3 main + 2×3 descriptor + 2×3 classifier rows
    assert_eq!(per_class.lines().count(), 1 + 3 + 6 + 6);
}

#[test]
fn drawn_steps_integrate_to_average_precision() {
    let set = scored("x", 300, 1.5, 9);
    let m = evaluate_set(&set, 3).unwrap();
    for r in &m.ranking {
        let steps = Curve::from_pr("c", &r.curve).steps();
        let area: f64 = steps.windows(2).map(|w| (w[1].0 - w[0].0) * w[1].1).sum();
        let ap = r.average_precision.unwrap();
        assert!((area - ap).abs() < 1e-12, "area {area} vs AP {ap}");
    }
}

#[test]
fn inconsistent_input_is_a_typed_error() {
    let tmp = tempfile::tempdir().unwrap();
    let mut d = data();
    d.descriptors[1].scores.pop();
    let e = write_report(tmp.path(), &d).unwrap_err().to_string();
    assert!(e.contains("FPFH") && e.contains("score rows"), "{e}");
    let mut d = data();
    d.main.truth[3] = 7;
    assert!(write_report(tmp.path(), &d).is_err());
    let mut d = data();
    d.classes.truncate(1);
    assert!(write_report(tmp.path(), &d).is_err());
    let mut d = data();
    d.scene.as_mut().unwrap().classes.pop();
    let e = write_report(tmp.path(), &d).unwrap_err().to_string();
    assert!(e.contains("scene"), "{e}");
}
