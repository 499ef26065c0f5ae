//! Malformed input never panics and always gives the right typed [`pomona::Error`] variant,
//! with a message that names the file and the problem: Open3D's deliberately wrong
//! `test_sample_wrong_format.ply`, truncated binary files, header counts that lie in either
//! direction, NaN coordinates, empty clouds, a two-billion-vertex header on a 1 KB file, garbage
//! headers and values — plus every prefix and many corruptions of small valid files.

mod common;

use pomona::io::{self, NanPolicy, ReadOptions};
use pomona::{Error, PointCloud};
use std::path::{Path, PathBuf};

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Asserts the error message names the file and contains `what`.
fn names(e: &Error, path: &Path, what: &str) {
    let msg = e.to_string();
    let file = path.file_name().unwrap().to_str().unwrap();
    assert!(msg.contains(file), "message does not name {file}: {msg}");
    assert!(
        msg.contains(what),
        "message does not mention `{what}`: {msg}"
    );
}

fn small_cloud(n: usize) -> PointCloud {
    let mut c = PointCloud::from_positions(
        (0..n)
            .map(|i| [i as f64 * 0.5, -(i as f64), 1.0 + i as f64 / 8.0])
            .collect(),
    );
    c.colors = Some(
        (0..n)
            .map(|i| [(i % 256) as f64 / 255.0, 0.0, 1.0])
            .collect(),
    );
    c.labels = Some((0..n).map(|i| (i % 4) as i32).collect());
    c
}

fn binary_ply(dir: &Path, n: usize) -> Vec<u8> {
    let p = dir.join("valid.ply");
    io::write_cloud(&p, &small_cloud(n)).unwrap();
    std::fs::read(p).unwrap()
}

#[test]
fn open3d_wrong_format_ply_is_refused_for_its_non_unit_normals() {
    let Some(shared) = common::shared_dir("io_malformed") else {
        return;
    };
    let path = shared.join("data/real/Open3D/examples/test_data/test_sample_wrong_format.ply");
    let e = io::read_cloud(&path).unwrap_err();
    assert!(matches!(e, Error::Malformed { .. }), "{e:?}");
    names(&e, &path, "not a unit vector");
    names(&e, &path, "point 0");
    // Explicitly keeping the stored values reads both rows and every property.
    let keep = ReadOptions {
        normals: io::NormalPolicy::Keep,
        ..Default::default()
    };
    let c = io::read_cloud_with(&path, &keep).unwrap();
    assert_eq!(c.len(), 2);
    let intensity = c
        .field("intensity")
        .expect("char intensity kept as a field");
    assert_eq!(intensity.values, vec![100.0, 127.0]);
    assert_eq!(intensity.kind, pomona::cloud::ScalarKind::I8);
}

#[test]
fn truncated_binary_ply_reports_expected_and_actual_size() {
    let dir = tempfile::tempdir().unwrap();
    let full = binary_ply(dir.path(), 100);
    let path = write(dir.path(), "cut.ply", &full[..full.len() - 700]);
    let e = io::read_cloud(&path).unwrap_err();
    assert!(matches!(e, Error::Truncated { .. }), "{e:?}");
    names(&e, &path, "element vertex declares 100 rows");
}

#[test]
fn header_vertex_count_larger_or_smaller_than_the_body_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let body = "0 0 0\n1 0 0\n0 1 0\n";
    let more = format!(
        "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\n\
         property float z\nend_header\n{body}"
    );
    let path = write(dir.path(), "more.ply", more.as_bytes());
    let e = io::read_cloud(&path).unwrap_err();
    assert!(matches!(e, Error::Truncated { .. }), "{e:?}");
    names(&e, &path, "row 3 of 5");

    let fewer = more.replace("vertex 5", "vertex 2");
    let path = write(dir.path(), "fewer.ply", fewer.as_bytes());
    let e = io::read_cloud(&path).unwrap_err();
    assert!(matches!(e, Error::Malformed { .. }), "{e:?}");
    names(&e, &path, "line 10");

    // Binary: a header promising one more row than the body holds.
    let full = binary_ply(dir.path(), 10);
    let text = String::from_utf8_lossy(&full).into_owned();
    assert!(text.contains("element vertex 10\n"));
    let lied: Vec<u8> = {
        let pos = full
            .windows(18)
            .position(|w| w == b"element vertex 10\n")
            .unwrap();
        let mut v = full[..pos].to_vec();
        v.extend_from_slice(b"element vertex 11\n");
        v.extend_from_slice(&full[pos + 18..]);
        v
    };
    let path = write(dir.path(), "lied.ply", &lied);
    let e = io::read_cloud(&path).unwrap_err();
    assert!(matches!(e, Error::Truncated { .. }), "{e:?}");
    names(&e, &path, "room for 10 rows");

    // Binary: fewer rows declared than stored.
    let mut fewer = full[..full
        .windows(18)
        .position(|w| w == b"element vertex 10\n")
        .unwrap()]
        .to_vec();
    fewer.extend_from_slice(b"element vertex 9\n");
    fewer.extend_from_slice(&full[fewer.len() + 1..]);
    let path = write(dir.path(), "fewer_bin.ply", &fewer);
    let e = io::read_cloud(&path).unwrap_err();
    assert!(matches!(e, Error::Malformed { .. }), "{e:?}");
    names(&e, &path, "follow the last declared element");
}

#[test]
fn nan_coordinates_name_the_row_unless_asked_to_drop_or_keep() {
    let dir = tempfile::tempdir().unwrap();
    let ply = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
               property float z\nend_header\n0 0 0\n1 nan 0\n0 1 0\n";
    let xyz = "0 0 0\n1 0 0\n0 1 inf\n";
    for (name, text, row) in [("nan.ply", ply, 1), ("nan.xyz", xyz, 2)] {
        let path = write(dir.path(), name, text.as_bytes());
        let e = io::read_cloud(&path).unwrap_err();
        match &e {
            Error::NonFinite { index, .. } => assert_eq!(*index, row, "{name}"),
            other => panic!("{name}: expected NonFinite, got {other:?}"),
        }
        names(&e, &path, &format!("point {row}"));
        let drop = ReadOptions {
            nan: NanPolicy::Drop,
            ..Default::default()
        };
        let c = io::read_cloud_with(&path, &drop).unwrap();
        assert_eq!(c.len(), 2, "{name}");
        let expect: Vec<usize> = (0..3).filter(|&i| i != row).collect();
        assert_eq!(c.source_index.as_deref(), Some(&expect[..]), "{name}");
        let keep = ReadOptions {
            nan: NanPolicy::Keep,
            ..Default::default()
        };
        assert_eq!(
            io::read_cloud_with(&path, &keep).unwrap().len(),
            3,
            "{name}"
        );
    }
}

#[test]
fn empty_clouds_are_typed_empty_errors() {
    let dir = tempfile::tempdir().unwrap();
    let ply = "ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\n\
               property float y\nproperty float z\nend_header\n";
    let cases: [(&str, &[u8]); 3] = [
        ("empty.ply", ply.as_bytes()),
        ("empty.xyz", b""),
        ("only_header.txt", b"//X,Y,Z\n\n"),
    ];
    for (name, bytes) in cases {
        let path = write(dir.path(), name, bytes);
        let e = io::read_cloud(&path).unwrap_err();
        assert!(matches!(e, Error::Empty { .. }), "{name}: {e:?}");
        names(&e, &path, "empty");
    }
}

#[test]
fn two_billion_declared_vertices_on_a_1kb_file_is_truncated_at_once() {
    let dir = tempfile::tempdir().unwrap();
    for (fmt, name) in [
        ("binary_little_endian", "huge_le.ply"),
        ("binary_big_endian", "huge_be.ply"),
        ("ascii", "huge_ascii.ply"),
    ] {
        let mut bytes = format!(
            "ply\nformat {fmt} 1.0\nelement vertex 2000000000\nproperty float x\n\
             property float y\nproperty float z\nproperty uchar red\nproperty uchar green\n\
             property uchar blue\nend_header\n"
        )
        .into_bytes();
        if fmt == "ascii" {
            while bytes.len() < 1024 {
                bytes.extend_from_slice(b"0.5 0.25 1 10 20 30\n");
            }
        } else {
            bytes.resize(1024, 7);
        }
        let path = write(dir.path(), name, &bytes);
        let t = std::time::Instant::now();
        let e = io::read_cloud(&path).unwrap_err();
        assert!(
            t.elapsed().as_secs_f64() < 1.0,
            "{name}: took {:?}",
            t.elapsed()
        );
        assert!(matches!(e, Error::Truncated { .. }), "{name}: {e:?}");
        names(&e, &path, "2000000000");
    }
}

#[test]
fn garbage_headers_and_values_are_malformed_with_a_line_number() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, &str, &str); 6] = [
        ("nomagic.ply", "hello\nworld\n", "line 1"),
        (
            "badprop.ply",
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty flot x\nend_header\n1\n",
            "line 4: unknown property type `flot`",
        ),
        (
            "noend.ply",
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n",
            "end_header",
        ),
        (
            "badcount.ply",
            "ply\nformat ascii 1.0\nelement vertex -3\nproperty float x\nend_header\n",
            "line 3: element count `-3`",
        ),
        (
            "badvalue.ply",
            "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
             property float z\nproperty uchar red\nend_header\n0 0 0 1\n0 zero 0 2\n",
            "line 10",
        ),
        (
            "range.ply",
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
             property float z\nproperty uchar red\nend_header\n0 0 0 300\n",
            "out of range for uchar",
        ),
    ];
    for (name, text, what) in cases {
        let path = write(dir.path(), name, text.as_bytes());
        let e = io::read_cloud(&path).unwrap_err();
        assert!(matches!(e, Error::Malformed { .. }), "{name}: {e:?}");
        names(&e, &path, what);
    }
    let xyz = [
        ("ragged.xyz", "0 0 0\n1 1 1\n2 2\n", "line 3"),
        ("words.txt", "x y z\n0 0 0\n1 1 one\n", "line 3"),
        ("twocol.xyz", "0 0\n1 1\n", "at least x y z"),
        ("trailer.xyz", "0 0 0\n1 1 1\nend of data\n", "line 3"),
    ];
    for (name, text, what) in xyz {
        let path = write(dir.path(), name, text.as_bytes());
        let e = io::read_cloud(&path).unwrap_err();
        assert!(matches!(e, Error::Malformed { .. }), "{name}: {e:?}");
        names(&e, &path, what);
    }
}

#[test]
fn mesh_faces_pointing_past_the_vertices_are_malformed() {
    let dir = tempfile::tempdir().unwrap();
    let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                property float z\nelement face 1\nproperty list uchar int vertex_indices\n\
                end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n";
    let path = write(dir.path(), "badface.ply", text.as_bytes());
    let e = io::read_mesh(&path).unwrap_err();
    assert!(matches!(e, Error::Malformed { .. }), "{e:?}");
    names(&e, &path, "vertex 7");
    // As a cloud the faces are skipped but still walked.
    assert_eq!(io::read_cloud(&path).unwrap().len(), 3);
}

/// Every prefix and many single-byte corruptions of small valid files give Ok or a typed error.
#[test]
fn no_prefix_or_corruption_of_a_valid_file_panics() {
    let dir = tempfile::tempdir().unwrap();
    let cloud = small_cloud(20);
    let mut mesh = pomona::TriangleMesh {
        vertices: cloud.positions.clone(),
        ..Default::default()
    };
    mesh.faces = (0..18u32).map(|i| [i, i + 1, i + 2]).collect();
    let mut files = Vec::new();
    for (name, ascii) in [
        ("a.ply", true),
        ("b.ply", false),
        ("c.xyz", true),
        ("d.csv", true),
    ] {
        let p = dir.path().join(name);
        let opts = if ascii {
            io::WriteOptions::ascii()
        } else {
            io::WriteOptions::default()
        };
        io::write_cloud_with(&p, &cloud, &opts).unwrap();
        files.push((name, std::fs::read(&p).unwrap(), false));
    }
    for name in ["m.ply", "m.stl"] {
        let p = dir.path().join(name);
        io::write_mesh(&p, &mesh).unwrap();
        files.push((name, std::fs::read(&p).unwrap(), true));
    }
    let p = dir.path().join("m_ascii.stl");
    io::write_mesh_with(&p, &mesh, &io::WriteOptions::ascii()).unwrap();
    files.push(("m_ascii.stl", std::fs::read(&p).unwrap(), true));

    // The parsers are driven from memory (no file system round trip per variant).
    let opts = ReadOptions::default();
    let mut probes = 0;
    for (name, bytes, is_mesh) in &files {
        let ext = Path::new(name).extension().unwrap().to_str().unwrap();
        let path = Path::new(name);
        let mut variants: Vec<Vec<u8>> = (0..bytes.len()).map(|k| bytes[..k].to_vec()).collect();
        for k in (0..bytes.len()).step_by(3) {
            for b in [0u8, b'9', b'\n', 0xff, b' '] {
                let mut v = bytes.clone();
                v[k] = b;
                variants.push(v);
            }
        }
        for v in variants {
            let r = std::panic::catch_unwind(|| match ext {
                "ply" => {
                    if *is_mesh {
                        let _ = io::ply::read_mesh(path, &v);
                    }
                    let _ = io::ply::read_cloud(path, &v, &opts);
                }
                "stl" => {
                    let _ = io::stl::read_mesh(path, &v);
                }
                _ => {
                    let _ = io::xyz::read_cloud(path, &v, &opts);
                }
            });
            assert!(r.is_ok(), "{name}: panicked on a {}-byte variant", v.len());
            probes += 1;
        }
    }
    assert!(probes > 1000);
}
