//! Helpers shared by the integration tests: locating ../shared and reading its `.npy` oracles.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The `../shared` folder beside the project, if present.
///
/// When it is absent the test should skip: this prints a notice and returns `None`. Under
/// `POMONA_REQUIRE_SHARED=1` (set by `.ci/run`) absence is a failure instead.
pub fn shared_dir(test: &str) -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared");
    if dir.join("ALGORITHMS.md").exists() {
        return Some(dir);
    }
    if std::env::var("POMONA_REQUIRE_SHARED").is_ok_and(|v| v == "1") {
        panic!("{test}: ../shared is required (POMONA_REQUIRE_SHARED=1) but absent at {dir:?}");
    }
    eprintln!(
        "{test}: skipped, ../shared is absent (a fresh clone); set it beside the project to run"
    );
    None
}

/// The shipped model `models/default.json`, or `None` (with a notice) before it is trained.
pub fn default_model() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/default.json");
    if p.is_file() {
        Some(p)
    } else {
        eprintln!("skipped: models/default.json has not been trained yet");
        None
    }
}

/// Every cloud file (PLY, PCD, XYZ, TXT) under `shared/data/real`, sorted: the real clouds the
/// CLI must get through, whatever they hold.
pub fn real_cloud_files(shared: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    let mut stack = vec![shared.join("data/real")];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if matches!(
                p.extension().and_then(|e| e.to_str()),
                Some("ply" | "pcd" | "xyz" | "txt")
            ) {
                files.push(p);
            }
        }
    }
    files.sort();
    files
}

/// The real cloud files the readers accept and that hold points, with their point counts. Some
/// `.txt` files are notes and some PLYs are deliberately malformed: those are left out.
pub fn real_clouds(shared: &Path) -> Vec<(PathBuf, usize)> {
    real_cloud_files(shared)
        .into_iter()
        .filter_map(|f| {
            let n = pomona::io::read_cloud(&f).ok()?.len();
            (n > 0).then_some((f, n))
        })
        .collect()
}

/// Reads a `.npy` array as f64 (any float or integer dtype), with its shape.
pub fn npy_f64(path: &Path) -> (Vec<f64>, Vec<usize>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
    let dtype = npy.dtype();
    let descr = match &dtype {
        npyz::DType::Plain(t) => t.to_string(),
        other => panic!("{path:?}: unsupported dtype {other:?}"),
    };
    let values: Vec<f64> = match &descr[1..] {
        "f8" => npy.into_vec::<f64>().unwrap(),
        "f4" => npy
            .into_vec::<f32>()
            .unwrap()
            .into_iter()
            .map(f64::from)
            .collect(),
        "i4" => npy
            .into_vec::<i32>()
            .unwrap()
            .into_iter()
            .map(f64::from)
            .collect(),
        "i8" => npy
            .into_vec::<i64>()
            .unwrap()
            .into_iter()
            .map(|v| v as f64)
            .collect(),
        "u1" | "b1" => npy
            .into_vec::<u8>()
            .unwrap()
            .into_iter()
            .map(f64::from)
            .collect(),
        d => panic!("{path:?}: unsupported dtype {d}"),
    };
    (values, shape)
}

/// Reads a `.npy` array of integers (any integer dtype) as i64.
pub fn npy_i64(path: &Path) -> (Vec<i64>, Vec<usize>) {
    let (v, s) = npy_f64(path);
    (v.into_iter().map(|x| x as i64).collect(), s)
}

/// Reads an (n, 3) `.npy` array as rows.
pub fn npy_rows3(path: &Path) -> Vec<[f64; 3]> {
    let (v, s) = npy_f64(path);
    assert_eq!(s.len(), 2, "{path:?}: expected 2-D");
    assert_eq!(s[1], 3, "{path:?}: expected 3 columns");
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}
