//! `pomona train` run as a real process on the shipped dataset: what it prints (class balance,
//! grouped CV, held-out test, timings), the model file it writes, byte-identical output for the
//! same seed, and errors on stderr with a non-zero exit and no model file left behind.

use pomona::pipeline::model::Model;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn pomona() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pomona"))
}

fn dataset() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/orchard-small")
}

fn run(args: &[&str]) -> Output {
    pomona().args(args).output().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn trains_knn_on_the_shipped_dataset_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.json");
    let ds = dataset();
    let o = run(&[
        "train",
        ds.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--descriptor",
        "vfh",
        "--classifier",
        "knn",
    ]);
    let stdout = text(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}", text(&o.stderr));
    for want in [
        "class balance (segments):",
        "apple",
        "branch",
        "leaf",
        "CV (4 folds grouped by tree, training split)",
        "test (held-out trees, never seen in training)",
        "blocked apples",
        "time      describe",
        "wrote",
    ] {
        assert!(stdout.contains(want), "missing {want:?} in\n{stdout}");
    }
    let m = Model::load(&out).unwrap();
    assert_eq!(m.classifier.name(), "knn");
    assert_eq!(m.pipeline.describe.descriptor.name(), "vfh");
    assert_eq!(m.training.kind, "manifest");
    assert_eq!(m.cv.grouping, "tree");
    // The printed test accuracy is the stored one.
    let t = m.test.as_ref().unwrap();
    let line = format!(
        "{} of {} segments correct ({:.1} %)",
        (0..t.confusion.len())
            .map(|i| t.confusion[i][i])
            .sum::<u64>(),
        t.segments,
        100.0 * t.accuracy
    );
    assert!(stdout.contains(&line), "{line} not in\n{stdout}");
}

#[test]
fn same_seed_gives_the_same_model_file() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dataset();
    let mut files = Vec::new();
    for name in ["a.json", "b.json"] {
        let out = dir.path().join(name);
        let o = run(&[
            "train",
            ds.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--descriptor",
            "vfh",
            "--population",
            "4",
            "--generations",
            "2",
            "--no-blocked",
            "--seed",
            "9",
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        assert!(text(&o.stdout).contains("GA: C = 2^"));
        files.push(std::fs::read(&out).unwrap());
    }
    assert_eq!(
        files[0], files[1],
        "byte-identical model files for one seed"
    );
    let m: Model = Model::from_json(Path::new("a.json"), &files[0]).unwrap();
    assert_eq!(m.classifier.name(), "ga-svm");
    assert_eq!(m.training.seed, 9);
    assert!(m.blocked.is_none());
}

#[test]
fn bad_datasets_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.json");
    // Missing dataset.
    let missing = dir.path().join("no-such-dataset");
    let o = run(&[
        "train",
        missing.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.starts_with("pomona: error:") && err.contains("no-such-dataset"),
        "{err}"
    );
    // A corrupt manifest.
    let bad = dir.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join("manifest.json"), b"{\"format\": \"pomona-synth-da").unwrap();
    let o = run(&["train", bad.to_str().unwrap(), "-o", out.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(err.contains("manifest.json"), "{err}");
    // Nothing was written.
    assert!(!out.exists());
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_file())
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}
