//! `pomona reconstruct rgbd`: a `synth turntable` folder in, a closed mesh and its PNG render
//! out, with vertex and face counts, volume, area and the time printed; bad input gets an error
//! that names the file.

use std::path::Path;
use std::process::Command;

fn pomona(args: &[&str], dir: &Path) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pomona"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn rgbd_writes_a_watertight_mesh_and_a_render_and_prints_its_figures() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, out, err) = pomona(
        &[
            "synth",
            "turntable",
            "--fruit",
            "orange",
            "--views",
            "12",
            "--step",
            "30",
            "-o",
            "scan",
        ],
        dir.path(),
    );
    assert!(ok, "synth failed: {out}\n{err}");
    let (ok, out, err) = pomona(
        &[
            "reconstruct",
            "rgbd",
            "scan",
            "-o",
            "orange.ply",
            "--depth",
            "7",
            "--render",
            "view.png",
        ],
        dir.path(),
    );
    println!("{out}{err}");
    assert!(ok, "reconstruct rgbd failed: {err}");
    for needle in [
        "vertices",
        "faces",
        "watertight true",
        "volume",
        "area",
        "time:",
        "true volume",
    ] {
        assert!(out.contains(needle), "missing `{needle}` in:\n{out}");
    }
    let mesh = pomona::io::read_mesh(&dir.path().join("orange.ply")).unwrap();
    assert!(!mesh.faces.is_empty());
    let png = std::fs::read(dir.path().join("view.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}

#[test]
fn rgbd_on_a_missing_folder_or_a_broken_json_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, _, err) = pomona(
        &["reconstruct", "rgbd", "nowhere", "-o", "m.ply"],
        dir.path(),
    );
    assert!(!ok);
    assert!(err.contains("nowhere"), "{err}");
    std::fs::create_dir(dir.path().join("bad")).unwrap();
    std::fs::write(dir.path().join("bad/turntable.json"), "{\"rgbd\": 3").unwrap();
    let (ok, _, err) = pomona(&["reconstruct", "rgbd", "bad", "-o", "m.ply"], dir.path());
    assert!(!ok);
    assert!(err.contains("turntable.json"), "{err}");
    assert!(!dir.path().join("m.ply").exists());
}
