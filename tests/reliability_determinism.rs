//! Determinism across thread counts (issue 9, item 4): `synth`, `train`, `predict` and `report`
//! give byte-identical outputs for the same seed with `RAYON_NUM_THREADS=1` and `=2`.
//!
//! Each stage runs twice, once per thread count, in separate folders; every file the two runs
//! write is compared byte for byte. The later stages consume the earlier stage's 1-thread output,
//! so both runs of a stage see exactly the same input.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn pomona(args: &[&str], cwd: &Path, threads: usize) {
    let out = Command::new(env!("CARGO_BIN_EXE_pomona"))
        .args(args)
        .current_dir(cwd)
        .env("RAYON_NUM_THREADS", threads.to_string())
        .output()
        .expect("run pomona");
    assert!(
        out.status.success(),
        "pomona {args:?} with {threads} thread(s) failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Every file under `dir`, by path relative to it.
fn files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

fn assert_same(stage: &str, a: &Path, b: &Path) {
    let fa = files(a);
    let fb = files(b);
    assert!(!fa.is_empty(), "{stage}: wrote nothing");
    assert_eq!(
        fa.keys().collect::<Vec<_>>(),
        fb.keys().collect::<Vec<_>>(),
        "{stage}: the two runs wrote different files"
    );
    for (name, bytes) in &fa {
        assert!(
            bytes == &fb[name],
            "{stage}: {} differs between 1 and 2 threads",
            name.display()
        );
    }
}

/// Where a stage writes: a folder `out/` or one named file.
#[derive(Clone, Copy)]
enum Out {
    Dir,
    File(&'static str),
}

/// Runs `args` (with `OUT` replaced by the run's output path and `OUT_JSON` by a summary path) once per thread count and compares.
fn both(stage: &str, root: &Path, args: &[&str], out: Out) -> PathBuf {
    let mut outs = Vec::new();
    for threads in [1usize, 2] {
        let dir = root.join(format!("{stage}-{threads}"));
        std::fs::create_dir_all(&dir).unwrap();
        let out = match out {
            Out::Dir => dir.join("out"),
            Out::File(name) => dir.join(name),
        };
        let out_s = out.to_string_lossy().into_owned();
        let json_s = dir.join("summary.json").to_string_lossy().into_owned();
        let a: Vec<&str> = args
            .iter()
            .map(|s| match *s {
                "OUT" => out_s.as_str(),
                "OUT_JSON" => json_s.as_str(),
                other => other,
            })
            .collect();
        pomona(&a, root, threads);
        outs.push(dir);
    }
    assert_same(stage, &outs[0], &outs[1]);
    outs[0].clone()
}

#[test]
fn synth_train_predict_report_are_byte_identical_on_one_and_two_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();

    let data = both(
        "dataset",
        root,
        &[
            "synth",
            "dataset",
            "--trees",
            "3",
            "--views",
            "1",
            "--seed",
            "7",
            "--picture-scale",
            "4",
            "-o",
            "OUT",
        ],
        Out::Dir,
    )
    .join("out");
    let manifest = data.join("manifest.json");
    let manifest = manifest.to_string_lossy().into_owned();

    let model = both(
        "train",
        root,
        &[
            "train",
            &manifest,
            "-o",
            "OUT",
            "--classifier",
            "svm",
            "--seed",
            "3",
        ],
        Out::File("model.json"),
    )
    .join("model.json");
    let model = model.to_string_lossy().into_owned();

    let scene = std::fs::read_dir(&data)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .flat_map(|d| walk_ply(&d))
        .next()
        .expect("a scene cloud in the dataset");
    let scene = scene.to_string_lossy().into_owned();
    both(
        "predict",
        root,
        &[
            "predict", &scene, "--model", &model, "-o", "OUT", "--json", "OUT_JSON",
        ],
        Out::File("pred.ply"),
    );

    both(
        "report",
        root,
        &[
            "report", "--model", &model, "--test", &manifest, "-o", "OUT",
        ],
        Out::Dir,
    );
}

fn walk_ply(dir: &Path) -> Vec<PathBuf> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            v.extend(walk_ply(&p));
        } else if p.extension().is_some_and(|x| x == "ply") {
            v.push(p);
        }
    }
    v.sort();
    v
}
