//! The model file (issue 5 item 5): save → load round trip, the keypoint vote, and clear typed
//! errors for a model of another version, another format, a truncated or corrupted file and a
//! missing file. Also checks the shipped `models/default.json` loads and describes itself.

use pomona::Class;
use pomona::classify::{ScaleMethod, Scaler, SvmModel, SvmParams};
use pomona::error::Error;
use pomona::features::describe::SegmentFeatures;
use pomona::pipeline::PipelineParams;
use pomona::pipeline::model::{
    Classifier, CvMetrics, EvalMetrics, MODEL_FORMAT, MODEL_VERSION, Model, TrainingSummary,
};
use std::path::{Path, PathBuf};

/// Three well-separated 2-D blobs, one per tree class.
fn blobs() -> (Vec<Vec<f64>>, Vec<i32>) {
    let centres = [[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]];
    let mut rows = Vec::new();
    let mut labels = Vec::new();
    for (c, m) in centres.iter().enumerate() {
        for i in 0..15 {
            let a = i as f64 * 0.7;
            rows.push(vec![m[0] + 0.5 * a.cos(), m[1] + 0.5 * a.sin()]);
            labels.push(Class::TREE[c].id());
        }
    }
    (rows, labels)
}

fn toy_model() -> Model {
    let (rows, labels) = blobs();
    let scaler = Scaler::fit(&rows, ScaleMethod::default()).unwrap();
    let scaled = scaler.transform(&rows).unwrap();
    let svm = SvmModel::train(&scaled, &labels, &SvmParams::default()).unwrap();
    let eval = EvalMetrics::from_predictions(&[0, 1, 2], &[0, 1, 2], 3);
    Model {
        format: MODEL_FORMAT.into(),
        version: MODEL_VERSION,
        classes: Class::TREE.to_vec(),
        pipeline: PipelineParams::default(),
        scaler,
        classifier: Classifier::Svm(svm),
        training: TrainingSummary {
            dataset: "toy".into(),
            kind: "manifest".into(),
            source: "ground_truth".into(),
            seed: 3,
            scenes: [1, 0],
            groups: [1, 0],
            train_segments: vec![15, 15, 15],
            test_segments: vec![0, 0, 0],
            train_samples: rows.len(),
            sample_dim: 2,
            dropped: vec![],
        },
        cv: CvMetrics {
            folds: 3,
            grouping: "segment".into(),
            segments: eval,
        },
        test: None,
        blocked: None,
    }
}

fn tmp(name: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(name);
    (dir, p)
}

fn feats(rows: Vec<Vec<f64>>) -> SegmentFeatures {
    SegmentFeatures {
        keypoints: (0..rows.len()).collect(),
        rows,
        keypoint_fallback: false,
    }
}

#[test]
fn round_trip_is_exact_and_classifies_by_vote() {
    let m = toy_model();
    let (_d, path) = tmp("m.json");
    m.save(&path).unwrap();
    let back = Model::load(&path).unwrap();
    assert_eq!(back, m);
    // Saving again gives the same bytes.
    let (_d2, path2) = tmp("m2.json");
    back.save(&path2).unwrap();
    assert_eq!(
        std::fs::read(&path).unwrap(),
        std::fs::read(&path2).unwrap()
    );

    // Segment 0: all keypoints in the apple blob. Segment 1: two leaf keypoints, one branch.
    let segs = vec![
        feats(vec![vec![0.1, 0.0], vec![0.0, 0.2], vec![-0.1, 0.1]]),
        feats(vec![vec![0.0, 5.1], vec![0.2, 4.9], vec![5.0, 0.1]]),
    ];
    let p = back.classify_segments(&segs).unwrap();
    assert_eq!(p.len(), 2);
    assert_eq!(p[0].class, Class::Apple);
    assert_eq!(p[0].votes, vec![3, 0, 0]);
    assert_eq!(p[1].class, Class::Leaf);
    assert_eq!(p[1].votes, vec![0, 1, 2]);
    for s in &p {
        assert_eq!(s.scores.len(), 3);
        let best = (0..3)
            .max_by(|&a, &b| s.scores[a].total_cmp(&s.scores[b]))
            .unwrap();
        assert_eq!(
            Class::TREE[best],
            s.class,
            "scores rank the predicted class first"
        );
    }
    // No blocked classifier in this model.
    assert!(back.classify_blocked(&segs[0]).unwrap().is_none());
    // A segment without rows, or with rows of the wrong length, is an error, not a panic.
    assert!(back.classify_segments(&[feats(vec![])]).is_err());
    assert!(back.classify_segments(&[feats(vec![vec![1.0]])]).is_err());
}

fn json_of(m: &Model) -> serde_json::Value {
    serde_json::to_value(m).unwrap()
}

fn write(path: &Path, v: &serde_json::Value) {
    std::fs::write(path, serde_json::to_vec(v).unwrap()).unwrap();
}

#[test]
fn another_version_is_a_clear_error() {
    let mut v = json_of(&toy_model());
    v["version"] = serde_json::json!(MODEL_VERSION + 1);
    let (_d, path) = tmp("future.json");
    write(&path, &v);
    let e = Model::load(&path).unwrap_err();
    assert!(matches!(e, Error::Unsupported { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(msg.contains("future.json"), "{msg}");
    assert!(
        msg.contains(&format!("model version {}", MODEL_VERSION + 1)),
        "{msg}"
    );
    assert!(
        msg.contains(&format!("reads version {MODEL_VERSION}")),
        "{msg}"
    );

    // Version missing altogether.
    v.as_object_mut().unwrap().remove("version");
    write(&path, &v);
    let msg = Model::load(&path).unwrap_err().to_string();
    assert!(msg.contains("model version missing"), "{msg}");
}

#[test]
fn another_format_is_a_clear_error() {
    let mut v = json_of(&toy_model());
    v["format"] = serde_json::json!("pomona-synth-dataset");
    let (_d, path) = tmp("manifest.json");
    write(&path, &v);
    let e = Model::load(&path).unwrap_err();
    assert!(matches!(e, Error::Unsupported { .. }), "{e:?}");
    assert!(e.to_string().contains("not a Pomona model file"), "{e}");
}

#[test]
fn truncated_and_corrupted_files_are_typed_errors() {
    let m = toy_model();
    let (_d, path) = tmp("m.json");
    m.save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let cut = tmp("cut.json");
    // Every prefix that lacks the closing brace, down to one byte: never a panic, always a
    // truncation error naming the file. That includes a cut inside a number or a literal
    // (serde_json calls `1e` at the end an invalid number, not end of input) and a cut of just
    // the final `}` (the save adds a newline after it, which alone is not content).
    let end = bytes
        .iter()
        .rposition(|b| !b.is_ascii_whitespace())
        .unwrap()
        + 1;
    assert_eq!(bytes[end - 1], b'}');
    for len in 1..end {
        std::fs::write(&cut.1, &bytes[..len]).unwrap();
        let e = Model::load(&cut.1).unwrap_err();
        assert!(
            matches!(e, Error::Truncated { .. }),
            "prefix of {len} of {end} bytes: {e:?}"
        );
        assert!(e.to_string().contains("cut.json"), "{len}: {e}");
    }
    // An empty file is an error as well.
    std::fs::write(&cut.1, b"").unwrap();
    let e = Model::load(&cut.1).unwrap_err();
    assert!(e.to_string().contains("cut.json"), "{e}");
    // The whole file without its trailing newline is still the same model.
    std::fs::write(&cut.1, &bytes[..end]).unwrap();
    assert_eq!(Model::load(&cut.1).unwrap(), m);
    // A corrupted byte in the middle is a syntax error, not a truncation.
    let mut bad = bytes.clone();
    let mid = bytes.iter().position(|&b| b == b':').unwrap();
    bad[mid] = b'#';
    std::fs::write(&cut.1, &bad).unwrap();
    let e = Model::load(&cut.1).unwrap_err();
    assert!(matches!(e, Error::Malformed { .. }), "{e:?}");
    assert!(e.to_string().contains("cut.json"), "{e}");
    // Garbage, and valid JSON of the wrong shape.
    for (name, body) in [
        ("garbage.json", &b"\x00\x01not json at all"[..]),
        ("array.json", b"[1, 2, 3]"),
    ] {
        let p = cut.0.path().join(name);
        std::fs::write(&p, body).unwrap();
        let e = Model::load(&p).unwrap_err();
        assert!(matches!(e, Error::Malformed { .. }), "{name}: {e:?}");
        assert!(e.to_string().contains(name), "{e}");
    }
    // A field of the wrong type deep inside.
    let mut v = json_of(&m);
    v["scaler"]["offset"] = serde_json::json!("oops");
    let p = cut.0.path().join("field.json");
    write(&p, &v);
    let e = Model::load(&p).unwrap_err();
    assert!(matches!(e, Error::Malformed { .. }), "{e:?}");
    // Internally inconsistent: scaler and classifier dimensions disagree.
    let mut v = json_of(&m);
    v["scaler"]["offset"] = serde_json::json!([0.0, 0.0, 0.0]);
    v["scaler"]["spread"] = serde_json::json!([1.0, 1.0, 1.0]);
    write(&p, &v);
    let e = Model::load(&p).unwrap_err();
    assert!(e.to_string().contains("features"), "{e}");
    // Missing file.
    let e = Model::load(&cut.0.path().join("absent.json")).unwrap_err();
    assert!(matches!(e, Error::Io { .. }), "{e:?}");
}

#[test]
fn shipped_default_model_loads() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/default.json");
    let m = Model::load(&path).unwrap();
    assert_eq!(m.version, MODEL_VERSION);
    assert_eq!(m.classes, Class::TREE.to_vec());
    assert_eq!(m.training.kind, "manifest");
    // The test split exists and was not part of training.
    let test = m.test.as_ref().expect("default model has a held-out test");
    assert!(test.segments > 0);
    assert_eq!(
        test.segments,
        m.training.test_segments.iter().sum::<usize>()
    );
    assert!(
        m.blocked.is_some(),
        "default model carries the blocked-apple classifier"
    );
}

#[test]
fn shipped_model_cut_short_is_a_truncation_error() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/default.json");
    let bytes = std::fs::read(&path).unwrap();
    let end = bytes
        .iter()
        .rposition(|b| !b.is_ascii_whitespace())
        .unwrap()
        + 1;
    let (_d, cut) = tmp("default-cut.json");
    // Without its last byte of content, and at spread-out positions through the whole file.
    let step = (end / 61).max(1);
    for len in std::iter::once(end - 1).chain((1..end).step_by(step)) {
        std::fs::write(&cut, &bytes[..len]).unwrap();
        let e = Model::load(&cut).unwrap_err();
        assert!(
            matches!(e, Error::Truncated { .. }),
            "prefix of {len} of {end} bytes: {e:?}"
        );
        assert!(e.to_string().contains("default-cut.json"), "{e}");
    }
}
