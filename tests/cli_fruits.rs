//! `pomona fruits` run as a real process on a synthetic orchard view: the colour-threshold
//! method without a model, JSON and CSV tables, the sphere mesh, and a clear error for a bad
//! output extension with no file left behind.

use pomona::synth::kinect::Lighting;
use pomona::synth::{OrchardParams, generate};
use std::path::Path;
use std::process::{Command, Output};

/// `pomona fruits SCAN --method color-threshold -o OUT [extra…]`, run to completion; stdout
/// and stderr are echoed so a failure shows what the binary said.
fn fruits_color(scan: &Path, out: &Path, extra: &[&std::ffi::OsStr]) -> Output {
    let o = Command::new(env!("CARGO_BIN_EXE_pomona"))
        .arg("fruits")
        .arg(scan)
        .args(["--method", "color-threshold", "-o"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    eprintln!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

#[test]
fn fruits_color_threshold_json_csv_and_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = OrchardParams::from_seed(21);
    p.view.distance = Some(1.1);
    p.view.lighting = Some(Lighting::FrontLit);
    let scene = generate(&p).unwrap();
    let scan = dir.path().join("scan.ply");
    pomona::io::write_cloud(&scan, &scene.cloud).unwrap();
    let json = dir.path().join("fruits.json");
    let mesh = dir.path().join("spheres.ply");
    let out = fruits_color(&scan, &json, &["--mesh".as_ref(), mesh.as_os_str()]);
    assert!(out.status.success());
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let fruits = v["fruits"].as_array().unwrap();
    assert!(!fruits.is_empty(), "no fruits in a front-lit view");
    for f in fruits {
        let r = f["radius"].as_f64().unwrap();
        assert!((0.025..=0.060).contains(&r), "radius {r}");
        assert!((f["diameter"].as_f64().unwrap() - 2.0 * r).abs() < 1e-12);
        let vf = f["visible_fraction"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&vf));
        assert_eq!(f["blocked"].as_bool().unwrap(), vf < 0.5);
        assert_eq!(f["blocked_by"], "visible-fraction");
    }
    let m = pomona::io::read_mesh(&mesh).unwrap();
    assert_eq!(m.vertices.len(), fruits.len() * 13 * 24);

    let csv = dir.path().join("fruits.csv");
    let out = fruits_color(&scan, &csv, &[]);
    assert!(out.status.success());
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.starts_with("id,center_x,center_y,center_z,radius,diameter,inliers,rms"));
    assert_eq!(text.lines().count(), fruits.len() + 1);

    let bad = dir.path().join("fruits.txt");
    let out = fruits_color(&scan, &bad, &[]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains(".json or .csv"));
    assert!(!bad.exists());
}
