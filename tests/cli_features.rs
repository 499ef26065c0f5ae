//! `pomona features` run as a real process on the shipped demo scene (datasets/demo/scene.ply,
//! 39,054 points with `label` and `instance`): the CSV layout of each descriptor, the
//! per-descriptor invariants of the rows, and typed errors with a non-zero exit on bad input.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::Command;

fn pomona() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pomona"))
}

fn demo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/demo/scene.ply")
}

/// Runs `pomona features demo --descriptor D [extra] -o out.csv`; returns (header, rows).
fn run(descriptor: &str, extra: &[&str]) -> (Vec<String>, Vec<Vec<String>>) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("feats.csv");
    let res = pomona()
        .arg("features")
        .arg(demo())
        .args(["--descriptor", descriptor])
        .args(extra)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        res.status.success(),
        "{descriptor}: {}",
        String::from_utf8_lossy(&res.stderr)
    );
    let stdout = String::from_utf8_lossy(&res.stdout);
    assert!(stdout.contains("describe"), "{stdout}");
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    for r in &rows {
        assert_eq!(r.len(), header.len());
    }
    (header, rows)
}

fn values(row: &[String], skip: usize) -> Vec<f64> {
    row[skip..].iter().map(|v| v.parse().unwrap()).collect()
}

/// The demo scene's instance ids with at least 3 points (smaller ones are skipped).
fn instances() -> HashSet<i32> {
    let cloud = pomona::io::read_cloud(&demo()).unwrap();
    let mut count = std::collections::HashMap::new();
    for i in cloud.instances.unwrap() {
        if i >= 0 {
            *count.entry(i).or_insert(0usize) += 1;
        }
    }
    count
        .into_iter()
        .filter(|&(_, c)| c >= 3)
        .map(|(i, _)| i)
        .collect()
}

#[test]
fn color_fpfh_rows_per_keypoint() {
    let (header, rows) = run("color-fpfh", &[]);
    assert_eq!(&header[..3], ["segment", "keypoint", "label"]);
    assert_eq!(header.len(), 3 + 39);
    assert_eq!(header[3], "f0");
    let segs: HashSet<i32> = rows.iter().map(|r| r[0].parse().unwrap()).collect();
    // Every instance of 3+ points gets at least one keypoint row (fallback included).
    assert_eq!(segs, instances());
    for r in &rows {
        let label: i32 = r[2].parse().unwrap();
        assert!((0..4).contains(&label), "label {label}");
        let x = values(r, 3);
        assert!(
            x[..6].iter().all(|v| (0.0..=1.0).contains(v)),
            "{:?}",
            &x[..6]
        );
        // Stage-1 normalisation: each FPFH block sums to 1 (or is empty).
        for b in 0..3 {
            let s: f64 = x[6 + 11 * b..6 + 11 * (b + 1)].iter().sum();
            assert!((s - 1.0).abs() < 1e-9 || s == 0.0, "block sum {s}");
        }
    }
}

#[test]
fn vfh_and_esf_give_one_row_per_segment() {
    let want = instances();
    let (header, rows) = run("vfh", &[]);
    assert_eq!(&header[..2], ["segment", "label"]);
    assert_eq!(header.len(), 2 + 308);
    assert_eq!(rows.len(), want.len());
    for r in &rows {
        let x = values(r, 2);
        let vp: f64 = x[180..].iter().sum();
        assert!((vp - 100.0).abs() < 1e-6, "viewpoint block {vp}");
    }
    let (header, rows) = run("esf", &["--seed", "3"]);
    assert_eq!(header.len(), 2 + 640);
    assert_eq!(rows.len(), want.len());
    for r in &rows {
        let s: f64 = values(r, 2).iter().sum();
        assert!((s - 1.0).abs() < 1e-9, "ESF sums to {s}");
    }
}

#[test]
fn pooled_fpfh_is_one_row_of_66() {
    let (header, rows) = run("fpfh", &["--pooled"]);
    assert_eq!(&header[..2], ["segment", "label"]);
    assert_eq!(header.len(), 2 + 66);
    assert_eq!(rows.len(), instances().len());
}

#[test]
fn bad_input_fails_with_a_message_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("feats.csv");
    // Missing file.
    let missing = dir.path().join("nope.ply");
    let res = pomona()
        .arg("features")
        .arg(&missing)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!res.status.success());
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(err.contains("nope.ply"), "{err}");
    // A truncated PLY body.
    let bad = dir.path().join("bad.ply");
    std::fs::write(
        &bad,
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
         property float z\nend_header\n0 0 0\n",
    )
    .unwrap();
    let res = pomona()
        .arg("features")
        .arg(&bad)
        .args(["--descriptor", "esf", "-o"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!res.status.success());
    assert!(String::from_utf8_lossy(&res.stderr).contains("bad.ply"));
    // Colour-FPFH on a cloud without colours: a typed error, not a panic.
    let plain = dir.path().join("plain.ply");
    let mut cloud = pomona::PointCloud::from_positions(
        (0..200)
            .map(|i| [(i % 20) as f64 * 0.005, (i / 20) as f64 * 0.005, 1.0])
            .collect(),
    );
    cloud.instances = Some(vec![0; 200]);
    pomona::io::write_cloud(&plain, &cloud).unwrap();
    let res = pomona()
        .arg("features")
        .arg(&plain)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!res.status.success());
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(err.contains("colour"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.exists(), "no partial output");
}
