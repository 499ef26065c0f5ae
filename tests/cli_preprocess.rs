//! `pomona preprocess` run as a real process: stage report, the written cloud, errors on stderr
//! with a non-zero exit, and no partial output file left behind.

use pomona::PointCloud;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::process::Command;

/// A noisy 20 cm square patch at z ≈ 1 m plus a few far outliers and points outside the depth
/// band, with colours.
fn write_input(path: &Path) -> PointCloud {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut pts = Vec::new();
    for _ in 0..20_000 {
        let x: f64 = rng.random_range(-0.1..0.1);
        let y: f64 = rng.random_range(-0.1..0.1);
        pts.push([x, y, 1.0 + 0.001 * rng.random_range(-1.0..1.0)]);
    }
    for _ in 0..20 {
        pts.push([
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
            rng.random_range(1.2..1.4),
        ]);
    }
    for _ in 0..100 {
        pts.push([0.0, 0.0, rng.random_range(3.0..4.0)]);
    }
    let mut cloud = PointCloud::from_positions(pts);
    cloud.colors = Some(
        (0..cloud.len())
            .map(|i| [(i % 256) as f64 / 255.0, 0.5, 0.25])
            .collect(),
    );
    pomona::io::write_cloud(path, &cloud).unwrap();
    cloud
}

fn pomona() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pomona"))
}

/// Every stage runs, prints its counts, and the output has the voxelised points with unit
/// normals facing the sensor at the origin.
#[test]
fn preprocess_runs_all_stages_and_writes_oriented_normals() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    let output = dir.path().join("out.ply");
    let cloud = write_input(&input);
    let res = pomona()
        .args(["preprocess"])
        .arg(&input)
        .arg("-o")
        .arg(&output)
        .args(["--depth", "0.5..2.0", "--voxel", "0.01", "--sor", "20,2.0"])
        .args(["--normals-radius", "0.03"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&res.stdout);
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(res.status.success(), "stdout:\n{stdout}\nstderr:\n{stderr}");
    for stage in ["depth", "sor", "voxel", "normals"] {
        assert!(
            stdout.lines().any(|l| l.starts_with(stage)),
            "no `{stage}` line in:\n{stdout}"
        );
    }
    // The depth band removes exactly the 100 far points.
    let depth_line = stdout.lines().find(|l| l.starts_with("depth")).unwrap();
    assert!(
        depth_line.contains(&format!("{} ->", cloud.len()))
            && depth_line.contains(&format!("-> {:>10}", cloud.len() - 100)),
        "{depth_line}"
    );
    let out = pomona::io::read_cloud(&output).unwrap();
    // A 20 cm square at 1 cm voxels: about 400 voxels (edges may add a row or column).
    assert!((380..=480).contains(&out.len()), "{} voxels", out.len());
    let normals = out.normals.as_ref().expect("normals written");
    let mut defined = 0;
    for (n, p) in normals.iter().zip(&out.positions) {
        if n[0].is_nan() {
            continue;
        }
        defined += 1;
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        assert!((len - 1.0).abs() < 1e-5, "normal length {len}");
        assert!(
            n[0] * -p[0] + n[1] * -p[1] + n[2] * -p[2] >= 0.0,
            "not facing the sensor"
        );
    }
    assert!(defined as f64 >= 0.95 * out.len() as f64);
}

/// A missing input is an error on stderr naming the file, with a non-zero exit and no output.
#[test]
fn missing_input_fails_with_message_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let output = dir.path().join("out.ply");
    let res = pomona()
        .args(["preprocess", "does-not-exist.ply", "-o"])
        .arg(&output)
        .args(["--voxel", "0.01"])
        .output()
        .unwrap();
    assert!(!res.status.success());
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(stderr.contains("does-not-exist.ply"), "{stderr}");
    assert!(!output.exists());
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "left a file behind"
    );
}

/// Malformed or conflicting options are rejected before anything is read or written.
#[test]
fn bad_options_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    write_input(&input);
    let output = dir.path().join("out.ply");
    for bad in [
        vec!["--sor", "20"],
        vec!["--depth", "2..1"],
        vec!["--voxel", "-1"],
        vec!["--normals-k", "10", "--normals-radius", "0.02"],
        vec!["--normals-k", "0"],
    ] {
        let res = pomona()
            .arg("preprocess")
            .arg(&input)
            .arg("-o")
            .arg(&output)
            .args(&bad)
            .output()
            .unwrap();
        assert!(!res.status.success(), "{bad:?} accepted");
        assert!(!res.stderr.is_empty(), "{bad:?}: no message");
        assert!(!output.exists(), "{bad:?}: wrote output");
    }
}

/// A depth band that keeps nothing is an error (non-zero exit), not an empty file.
#[test]
fn empty_result_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    write_input(&input);
    let output = dir.path().join("out.ply");
    let res = pomona()
        .arg("preprocess")
        .arg(&input)
        .arg("-o")
        .arg(&output)
        .args(["--depth", "10..20"])
        .output()
        .unwrap();
    assert!(!res.status.success());
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(stderr.contains("empty"), "{stderr}");
    assert!(!output.exists());
}
