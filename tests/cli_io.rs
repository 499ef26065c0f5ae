//! `pomona info` and `pomona convert`, run as the real binary in a temporary directory:
//! info reports format, count, fields, bounds, colour statistics and the label histogram of a
//! generated file; convert goes PLY → PCD → XYZ → PLY (ascii and binary) without changing a
//! value; errors exit non-zero and name the file on stderr; a failed convert leaves an existing
//! output untouched and no temporary file behind.

use pomona::PointCloud;
use pomona::cloud::{ScalarField, ScalarKind};
use std::path::Path;
use std::process::Command;

fn pomona(args: &[&str], dir: &Path) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pomona"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run pomona");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn sample() -> PointCloud {
    let n = 50;
    let mut c = PointCloud::from_positions(
        (0..n)
            .map(|i| {
                let t = i as f64;
                [t * 0.25, 0.0 - t, 2.0 + (t * 0.5).sin()]
            })
            .collect(),
    );
    // Colours: red runs 0..=245 (step 5), green 100, blue 255 -> known mean/min/max.
    c.colors = Some(
        (0..n)
            .map(|i| [(i * 5) as f64 / 255.0, 100.0 / 255.0, 1.0])
            .collect(),
    );
    c.labels = Some((0..n).map(|i| if i < 10 { 0 } else { 2 }).collect());
    c.fields.push(ScalarField {
        name: "intensity".into(),
        kind: ScalarKind::U16,
        values: (0..n).map(|i| (i * 1000) as f64).collect(),
    });
    c.position_kind = Some(ScalarKind::F64);
    c
}

#[test]
fn info_reports_format_count_fields_bounds_colours_and_labels() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.ply");
    pomona::io::write_cloud(&path, &sample()).unwrap();
    let (ok, out, err) = pomona(&["info", "s.ply"], dir.path());
    assert!(ok, "{err}");
    for want in [
        "PLY (binary_little_endian)",
        "points:     50",
        "x y z                    double",
        "red green blue           uchar",
        "intensity                ushort",
        "bounds min: (0.000000, -49.000000,",
        "bounds max: (12.250000, 0.000000,",
        "red    mean 0.4804  min 0.0000  max 0.9608",
        "green  mean 0.3922  min 0.3922  max 0.3922",
        "0 apple              10   20.0%",
        "2 leaf               40   80.0%",
    ] {
        assert!(out.contains(want), "missing `{want}` in:\n{out}");
    }
}

#[test]
fn convert_chains_through_every_cloud_format_without_changing_a_value() {
    let dir = tempfile::tempdir().unwrap();
    let src = sample();
    pomona::io::write_cloud(&dir.path().join("a.ply"), &src).unwrap();
    let steps: [(&str, &str, &[&str]); 5] = [
        ("a.ply", "b.pcd", &[]),
        ("b.pcd", "c.xyz", &[]),
        ("c.xyz", "d.ply", &["--ascii"]),
        ("d.ply", "e.ply", &["--big-endian"]),
        ("e.ply", "f.csv", &[]),
    ];
    for (i, o, extra) in steps {
        let mut args = vec!["convert", i, o];
        args.extend_from_slice(extra);
        let (ok, out, err) = pomona(&args, dir.path());
        assert!(ok, "convert {i} {o}: {err}");
        assert!(out.contains("50 points"), "{out}");
        let back = pomona::io::read_cloud(&dir.path().join(o)).unwrap();
        assert_eq!(back.positions, src.positions, "{o}: positions");
        assert_eq!(back.labels, src.labels, "{o}: labels");
        let u8s = |c: &PointCloud| -> Vec<[u8; 3]> {
            c.colors
                .as_ref()
                .unwrap()
                .iter()
                .map(|p| p.map(pomona::cloud::color_to_u8))
                .collect()
        };
        assert_eq!(u8s(&back), u8s(&src), "{o}: colours");
        assert_eq!(
            back.field("intensity").map(|f| &f.values),
            src.field("intensity").map(|f| &f.values),
            "{o}: intensity"
        );
    }
    let d = std::fs::read(dir.path().join("d.ply")).unwrap();
    assert!(d.starts_with(b"ply\nformat ascii 1.0\n"));
    let e = std::fs::read(dir.path().join("e.ply")).unwrap();
    assert!(e.starts_with(b"ply\nformat binary_big_endian 1.0\n"));
}

#[test]
fn errors_exit_non_zero_and_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("bad.ply"),
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
          property float z\nend_header\n0 0 0\n",
    )
    .unwrap();
    for args in [
        &["info", "bad.ply"][..],
        &["info", "missing.pcd"],
        &["convert", "bad.ply", "out.xyz"],
        &["convert", "missing.xyz", "out.ply"],
    ] {
        let (ok, _, err) = pomona(args, dir.path());
        assert!(!ok, "{args:?} should fail");
        let file = args[1];
        assert!(
            err.contains(file),
            "{args:?}: stderr does not name {file}: {err}"
        );
        assert!(err.starts_with("pomona: error:"), "{err}");
    }
    let (_, _, err) = pomona(&["info", "bad.ply"], dir.path());
    assert!(err.contains("truncated PLY"), "{err}");
    let (ok, _, err) = pomona(&["convert", "bad.ply", "out.unknownext"], dir.path());
    assert!(!ok && err.contains("bad.ply"), "{err}");
}

#[test]
fn failed_convert_leaves_existing_output_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.ply");
    std::fs::write(&out, b"previous content").unwrap();
    std::fs::write(dir.path().join("bad.xyz"), b"0 0 0\n1 1 1\n2 2 oops\n").unwrap();
    let (ok, _, err) = pomona(&["convert", "bad.xyz", "out.ply"], dir.path());
    assert!(!ok);
    assert!(err.contains("bad.xyz") && err.contains("line 3"), "{err}");
    assert_eq!(std::fs::read(&out).unwrap(), b"previous content");
    // Writing fails too (unknown output extension): nothing created, nothing left behind.
    std::fs::write(dir.path().join("ok.xyz"), b"0 0 0\n1 1 1\n").unwrap();
    let (ok, _, _) = pomona(&["convert", "ok.xyz", "out.unknownext"], dir.path());
    assert!(!ok);
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        names
            .iter()
            .all(|n| !n.ends_with(".tmp") && !n.contains("unknownext")),
        "{names:?}"
    );
    // A successful convert replaces it.
    let (ok, _, err) = pomona(&["convert", "ok.xyz", "out.ply"], dir.path());
    assert!(ok, "{err}");
    assert!(std::fs::read(&out).unwrap().starts_with(b"ply\n"));
}

#[test]
fn convert_meshes_between_ply_obj_and_stl() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = pomona::TriangleMesh {
        vertices: vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ],
        faces: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        ..Default::default()
    };
    pomona::io::write_mesh(&dir.path().join("t.ply"), &mesh).unwrap();
    let (ok, out, err) = pomona(&["convert", "t.ply", "t.stl"], dir.path());
    assert!(ok, "{err}");
    assert!(out.contains("4 vertices, 4 faces"), "{out}");
    let (ok, _, err) = pomona(&["convert", "t.stl", "t2.ply", "--mesh"], dir.path());
    assert!(ok, "{err}");
    let back = pomona::io::read_mesh(&dir.path().join("t2.ply")).unwrap();
    assert_eq!(
        back.vertices.len(),
        4,
        "STL corners are merged back into shared vertices"
    );
    let corners = |m: &pomona::TriangleMesh| -> Vec<[[f64; 3]; 3]> {
        m.faces
            .iter()
            .map(|f| f.map(|i| m.vertices[i as usize]))
            .collect()
    };
    assert_eq!(corners(&back), corners(&mesh));
    let (ok, out, err) = pomona(&["info", "t.stl"], dir.path());
    assert!(ok, "{err}");
    assert!(
        out.contains("STL (binary)") && out.contains("faces:      4"),
        "{out}"
    );
}
