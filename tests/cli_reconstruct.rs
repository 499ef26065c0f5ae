//! `pomona reconstruct rgbd`: a `synth turntable` folder in (two passes, the second with the
//! fruit flipped, found by itself; or one pass), a closed mesh and its PNG render out, with the
//! passes and the inter-pass registration, vertex and face counts, volume, area and the time
//! printed; bad input gets an error that names the file.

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
        "rgbd: 2 passes (12 + 12 frames",
        "pass 2 (fruit flipped) registered onto pass 1",
        "free-space violation",
    ] {
        assert!(out.contains(needle), "missing `{needle}` in:\n{out}");
    }
    let mesh = pomona::io::read_mesh(&dir.path().join("orange.ply")).unwrap();
    assert!(!mesh.faces.is_empty());
    let png = std::fs::read(dir.path().join("view.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // A one-pass scan (the layout of older scans) still reconstructs, and says so.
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
            "--passes",
            "1",
            "-o",
            "scan1",
        ],
        dir.path(),
    );
    assert!(ok, "synth --passes 1 failed: {out}\n{err}");
    assert!(!dir.path().join("scan1/rgbd_flipped").exists());
    let (ok, out, err) = pomona(
        &[
            "reconstruct",
            "rgbd",
            "scan1",
            "-o",
            "one.ply",
            "--depth",
            "7",
            "--no-render",
        ],
        dir.path(),
    );
    println!("{out}{err}");
    assert!(ok, "reconstruct rgbd (one pass) failed: {err}");
    assert!(out.contains("rgbd: 1 pass (12 frames"), "{out}");
    assert!(!out.contains("registered onto pass 1"), "{out}");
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

/// Without turntable.json the poses come from the data alone; frames that are not one turn's
/// equal steps (here a real scan's clouds in a scrambled order: the true steps are 60°, 150°,
/// …) fail the consistency check, so no mesh is written unless `--force` is given, and the
/// error names the folder and the evidence.
#[test]
fn rgbd_without_turntable_json_refuses_inconsistent_poses_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, out, err) = pomona(
        &[
            "synth",
            "turntable",
            "--fruit",
            "apple",
            "--views",
            "8",
            "--step",
            "45",
            "--passes",
            "1",
            "--seed",
            "3",
            "-o",
            "scan",
        ],
        dir.path(),
    );
    assert!(ok, "synth failed: {out}\n{err}");
    std::fs::create_dir_all(dir.path().join("bare/rgbd")).unwrap();
    // Positions 0, 3, 1, 6, 2, 7, 4, 5: steps of 135°, −90°, 225°, … (not equal).
    for (new, old) in [0, 3, 1, 6, 2, 7, 4, 5].iter().enumerate() {
        std::fs::copy(
            dir.path()
                .join(format!("scan/rgbd/cloud_{:03}.ply", old * 45)),
            dir.path().join(format!("bare/rgbd/frame_{new:02}.ply")),
        )
        .unwrap();
    }
    let args = [
        "reconstruct",
        "rgbd",
        "bare",
        "-o",
        "bare.ply",
        "--depth",
        "6",
        "--no-render",
    ];
    let (ok, out, err) = pomona(&args, dir.path());
    println!("{out}{err}");
    assert!(!ok, "inconsistent poses were accepted:\n{out}");
    for needle in [
        "bare",
        "inconsistent poses",
        "range",
        "off the median axis",
        "--force",
    ] {
        assert!(err.contains(needle), "missing `{needle}` in:\n{err}");
    }
    assert!(!dir.path().join("bare.ply").exists());
    let mut forced = args.to_vec();
    forced.push("--force");
    let (ok, out, err) = pomona(&forced, dir.path());
    println!("{out}{err}");
    assert!(ok, "--force failed: {err}");
    assert!(out.contains("check FAILED"), "{out}");
    assert!(err.contains("WARNING (--force)"), "{err}");
    assert!(dir.path().join("bare.ply").exists());
}
