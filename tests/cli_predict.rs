//! `pomona predict` run as a real process with the default model (`models/default.json`):
//! on the shipped demo scene (labels and colours written back for every input point, a JSON
//! summary, the per-stage timings), on a millimetre copy of it (units detected), and on every
//! real cloud of ../shared/data/real, where it must finish and report even when there is no
//! apple.

mod common;

use std::path::Path;
use std::process::Command;

fn pomona() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pomona"))
}

fn run_predict(
    input: &Path,
    dir: &Path,
    extra: &[&str],
) -> (serde_json::Value, pomona::PointCloud) {
    let out_ply = dir.join("out.ply");
    let json = dir.join("summary.json");
    let out = pomona()
        .arg("predict")
        .arg(input)
        .arg("-o")
        .arg(&out_ply)
        .arg("--json")
        .arg(&json)
        .args(extra)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "predict failed on {input:?}");
    assert!(stdout.contains("time:"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    (v, pomona::io::read_cloud(&out_ply).unwrap())
}

#[test]
fn predict_demo_scene_metres_and_millimetres() {
    if common::default_model().is_none() {
        return;
    }
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/demo/scene.ply");
    let input = pomona::io::read_cloud(&scene).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (v, out) = run_predict(&scene, dir.path(), &[]);
    assert_eq!(out.len(), input.len());
    let labels = out.labels.as_ref().expect("label property");
    assert!(labels.iter().all(|&l| (0..=3).contains(&l)));
    assert_eq!(v["units"], "metres");
    assert_eq!(v["input_points"].as_u64().unwrap() as usize, input.len());
    let per_class = &v["points_per_class"];
    let sum: u64 = ["apple", "branch", "leaf", "other"]
        .iter()
        .map(|c| per_class[c].as_u64().unwrap())
        .sum();
    assert_eq!(sum as usize, input.len());
    assert!(
        per_class["apple"].as_u64().unwrap() > 0,
        "no apple points on the demo scene"
    );
    // Coverage and quality against the ground truth: the tree points get a tree class, not
    // `other` (before absorption, 5,729 of 26,627 did), and most of them the right one
    // (measured 95.5 % labelled, 85.6 % correct on the hanging-apple demo scene; 95.6 % and 85.2 % before).
    let truth = input.labels.as_ref().unwrap();
    let cm = pomona::pipeline::evaluate::point_confusion(truth, labels).unwrap();
    let tree = cm.total() as f64;
    let other: u64 = (0..3).map(|t| cm.get(t, 3).unwrap()).sum();
    assert!(
        (other as f64) < 0.1 * tree,
        "{other} of {tree} tree points left other"
    );
    assert!(
        cm.overall_accuracy().value() > 0.75,
        "per-point accuracy {}",
        cm.overall_accuracy().value()
    );
    // Class colours follow the labels.
    let colors = out.colors.as_ref().unwrap();
    for (l, c) in labels.iter().zip(colors).take(1000) {
        let want = pomona::Class::from_id(*l).unwrap().color();
        assert_eq!(c.map(pomona::cloud::color_to_u8), want);
    }
    // The same scan in millimetres: detected, and the same labels.
    let mut mm = input.clone();
    for p in &mut mm.positions {
        for x in p.iter_mut() {
            *x *= 1000.0;
        }
    }
    let mm_path = dir.path().join("scene_mm.ply");
    pomona::io::write_cloud(&mm_path, &mm).unwrap();
    let (v_mm, out_mm) = run_predict(&mm_path, dir.path(), &[]);
    assert_eq!(v_mm["units"], "millimetres");
    let same = out_mm
        .labels
        .as_ref()
        .unwrap()
        .iter()
        .zip(labels)
        .filter(|(a, b)| a == b)
        .count();
    assert!(
        same as f64 >= 0.99 * labels.len() as f64,
        "{same} of {}",
        labels.len()
    );
}

/// Every real cloud of ../shared/data/real (PLY, PCD, XYZ, TXT): predict finishes and writes its
/// summary (97 clouds in 23 s on an idle 2-core machine).
#[test]
fn predict_every_real_cloud() {
    let Some(shared) = common::shared_dir("predict_every_real_cloud") else {
        return;
    };
    if common::default_model().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut ran = 0;
    for (f, points) in &common::real_clouds(&shared) {
        let (v, out) = run_predict(f, dir.path(), &[]);
        assert_eq!(out.len(), *points);
        eprintln!(
            "{}: apple segments {}",
            f.display(),
            v["segments_per_class"]["apple"]
        );
        ran += 1;
    }
    assert!(ran > 10, "only {ran} real clouds ran");
}
