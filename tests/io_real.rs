//! Every point cloud and mesh under `../shared/data/real` (PLY, PCD, XYZ, TXT, OBJ) is read,
//! its point count is checked against what the file itself declares (PLY `element vertex`,
//! PCD `POINTS`, numeric lines for text, `v` lines for OBJ — counted here by plain text
//! scanning, independently of the readers), and it is written back in the same format with
//! our writer and read again: every attribute must come back identical (positions, normals,
//! float colours and fields bitwise, u8 colours to the byte, labels and instances exactly).
//! Meshes additionally round-trip their faces through PLY/OBJ and STL.
//!
//! Text files that are not point data are excluded by rule: `LICENSE*`/`README*` and the
//! camera-parameter tables under `turntable/`.

mod common;

use pomona::PointCloud;
use pomona::cloud::color_to_u8;
use pomona::io::{self, Format};
use std::path::{Path, PathBuf};

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            walk(&p, out);
        } else {
            out.push(p);
        }
    }
}

fn point_files(real: &Path) -> Vec<PathBuf> {
    let mut all = Vec::new();
    walk(real, &mut all);
    all.into_iter()
        .filter(|p| {
            let ext = p
                .extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase)
                .unwrap_or_default();
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            let rel = p.strip_prefix(real).unwrap_or(p);
            ["ply", "pcd", "xyz", "txt", "obj"].contains(&ext.as_str())
                && !name.starts_with("LICENSE")
                && !name.starts_with("README")
                && !rel.starts_with("turntable")
        })
        .collect()
}

/// The point count the file declares, by plain text scanning.
fn declared_count(path: &Path) -> (usize, Option<usize>) {
    let bytes = std::fs::read(path).unwrap();
    let head = String::from_utf8_lossy(&bytes[..bytes.len().min(4096)]).into_owned();
    let ext = path
        .extension()
        .unwrap()
        .to_str()
        .unwrap()
        .to_ascii_lowercase();
    let word = |key: &str, lines: &str| -> Option<usize> {
        lines.lines().find_map(|l| {
            let l = l.trim();
            l.strip_prefix(key).and_then(|r| r.trim().parse().ok())
        })
    };
    match ext.as_str() {
        "ply" => (
            word("element vertex ", &head).unwrap(),
            word("element face ", &head),
        ),
        "pcd" => (word("POINTS ", &head).unwrap(), None),
        "obj" => {
            let text = String::from_utf8_lossy(&bytes);
            let v = text.lines().filter(|l| l.starts_with("v ")).count();
            let f = text.lines().filter(|l| l.starts_with("f ")).count();
            (v, Some(f))
        }
        _ => {
            let text = String::from_utf8_lossy(&bytes);
            let n = text
                .lines()
                .filter(|l| {
                    l.split([' ', ',', '\t'])
                        .find(|t| !t.is_empty())
                        .is_some_and(|t| t.parse::<f64>().is_ok())
                })
                .count();
            (n, None)
        }
    }
}

fn bits3(v: &[[f64; 3]]) -> Vec<[u64; 3]> {
    v.iter().map(|p| p.map(f64::to_bits)).collect()
}

/// Asserts equality of two sequences, reporting only the first difference.
fn same<T: PartialEq + std::fmt::Debug>(name: &str, what: &str, a: &[T], b: &[T]) {
    assert_eq!(a.len(), b.len(), "{name}: {what}: lengths differ");
    if let Some(i) = (0..a.len()).find(|&i| a[i] != b[i]) {
        panic!(
            "{name}: {what}: first difference at {i}: {:?} vs {:?}",
            a[i], b[i]
        );
    }
}

fn same_opt<T: PartialEq + std::fmt::Debug>(
    name: &str,
    what: &str,
    a: Option<&[T]>,
    b: Option<&[T]>,
) {
    match (a, b) {
        (Some(a), Some(b)) => same(name, what, a, b),
        (None, None) => {}
        _ => panic!("{name}: {what}: present in one only"),
    }
}

/// Asserts that two clouds carry identical data (see the module notes for the criteria).
fn assert_same(name: &str, a: &PointCloud, b: &PointCloud) {
    assert_eq!(a.len(), b.len(), "{name}: point count");
    assert_eq!(
        bits3(&a.positions),
        bits3(&b.positions),
        "{name}: positions"
    );
    assert_eq!(a.position_kind, b.position_kind, "{name}: position kind");
    same_opt(
        name,
        "normals",
        a.normals.as_deref().map(bits3).as_deref(),
        b.normals.as_deref().map(bits3).as_deref(),
    );
    assert_eq!(a.float_colors, b.float_colors, "{name}: float_colors");
    match (&a.colors, &b.colors) {
        (Some(ca), Some(cb)) if a.float_colors => {
            assert_eq!(bits3(ca), bits3(cb), "{name}: colours")
        }
        (Some(ca), Some(cb)) => {
            let u = |c: &Vec<[f64; 3]>| -> Vec<[u8; 3]> {
                c.iter().map(|p| p.map(color_to_u8)).collect()
            };
            same(name, "colours", &u(ca), &u(cb));
        }
        (None, None) => {}
        _ => panic!("{name}: colours present in one cloud only"),
    }
    let cbits = |c: &Option<Vec<f64>>| {
        c.as_ref()
            .map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
    };
    assert_eq!(
        cbits(&a.curvature),
        cbits(&b.curvature),
        "{name}: curvature"
    );
    assert_eq!(a.labels, b.labels, "{name}: labels");
    assert_eq!(a.instances, b.instances, "{name}: instances");
    assert_eq!(a.organization, b.organization, "{name}: organization");
    assert_eq!(a.fields.len(), b.fields.len(), "{name}: number of fields");
    for fa in &a.fields {
        let fb = b
            .field(&fa.name)
            .unwrap_or_else(|| panic!("{name}: field `{}` lost", fa.name));
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&fa.values),
            bits(&fb.values),
            "{name}: field `{}`",
            fa.name
        );
    }
}

#[test]
fn every_real_cloud_reads_with_its_declared_count_and_round_trips_losslessly() {
    let Some(shared) = common::shared_dir("io_real") else {
        return;
    };
    let real = shared.join("data/real");
    let files = point_files(&real);
    assert!(
        files.len() > 50,
        "expected the shared data set, found {} files",
        files.len()
    );
    let tmp = tempfile::tempdir().unwrap();
    let mut failures = Vec::new();
    let mut checked = 0;
    for path in &files {
        let rel = path.strip_prefix(&real).unwrap().display().to_string();
        let result = std::panic::catch_unwind(|| check_file(path, &rel, tmp.path()));
        match result {
            Ok(Ok(())) => checked += 1,
            Ok(Err(e)) => failures.push(format!("{rel}: {e}")),
            Err(p) => failures.push(format!(
                "{rel}: {}",
                p.downcast_ref::<String>().cloned().unwrap_or_default()
            )),
        }
    }
    eprintln!("io_real: {checked} of {} files round-tripped", files.len());
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

fn check_file(path: &Path, rel: &str, tmp: &Path) -> pomona::Result<()> {
    let (points, faces) = declared_count(path);
    let ext = path
        .extension()
        .unwrap()
        .to_str()
        .unwrap()
        .to_ascii_lowercase();
    let bytes = std::fs::read(path).unwrap();
    let format = io::detect_format(path, &bytes)?;
    let out = tmp.join(format!("rt.{ext}"));

    if format == Format::Obj || (format == Format::Ply && faces.is_some_and(|f| f > 0)) {
        let mesh = io::read_mesh(path)?;
        assert_eq!(mesh.vertices.len(), points, "{rel}: vertex count vs header");
        if format == Format::Ply {
            assert_eq!(Some(mesh.faces.len()), faces, "{rel}: face count vs header");
        } else {
            assert!(mesh.faces.len() >= faces.unwrap_or(0), "{rel}: face count");
        }
        io::write_mesh(&out, &mesh)?;
        let back = io::read_mesh(&out)?;
        assert_eq!(
            bits3(&mesh.vertices),
            bits3(&back.vertices),
            "{rel}: mesh vertices"
        );
        assert_eq!(mesh.faces, back.faces, "{rel}: mesh faces");
        assert_eq!(
            mesh.vertex_normals.as_deref().map(bits3),
            back.vertex_normals.as_deref().map(bits3),
            "{rel}: mesh normals"
        );
        // STL keeps each face's corners in f32.
        let stl = tmp.join("rt.stl");
        io::write_mesh(&stl, &mesh)?;
        let s = io::read_mesh(&stl)?;
        assert_eq!(s.faces.len(), mesh.faces.len(), "{rel}: STL face count");
        for (fa, fb) in mesh.faces.iter().zip(&s.faces) {
            for k in 0..3 {
                let pa = mesh.vertices[fa[k] as usize].map(|v| v as f32);
                let pb = s.vertices[fb[k] as usize].map(|v| v as f32);
                assert_eq!(pa, pb, "{rel}: STL corner");
            }
        }
        if format == Format::Obj {
            return Ok(());
        }
    }

    // Stored values are compared raw, so non-unit normals (VCGLIB's color.ply) are kept.
    let keep = io::ReadOptions {
        normals: io::NormalPolicy::Keep,
        ..Default::default()
    };
    let cloud = io::read_cloud_with(path, &keep)?;
    // PCD readers may drop NaN pixels of organised clouds (recorded in source_index).
    if cloud.source_index.is_none() {
        assert_eq!(cloud.len(), points, "{rel}: point count vs header");
    } else {
        assert!(cloud.len() <= points, "{rel}: more points than declared");
    }
    io::write_cloud(&out, &cloud)?;
    let back = io::read_cloud_with(&out, &keep)?;
    assert_same(rel, &cloud, &back);
    Ok(())
}
