//! Training samples (issue 5 item 1): the three dataset layouts, ground-truth and region-grown
//! segments, groups and splits that keep trees (and so segments) apart, class balance, the
//! blocked-apple truth, and typed errors for unusable datasets. Training on the samples checks
//! that cross-validation is grouped by tree and that the test metrics cover exactly the
//! held-out segments.

use pomona::Class;
use pomona::PointCloud;
use pomona::error::Error;
use pomona::features::describe::Descriptor;
use pomona::pipeline::PipelineParams;
use pomona::pipeline::model::{BLOCKED_CUE_NAMES, blocked_cues};
use pomona::pipeline::samples::{
    DatasetKind, SampleOptions, SampleSet, SegmentSource, load_samples,
};
use pomona::pipeline::train::{ClassifierKind, TrainParams, train};
use pomona::synth::dataset::{Manifest, Split};
use std::path::{Path, PathBuf};

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/orchard-small")
}

/// VFH: one row per segment, the cheapest descriptor, so these tests stay fast.
fn vfh() -> PipelineParams {
    let mut p = PipelineParams::default();
    p.describe.descriptor = Descriptor::Vfh;
    p
}

fn manifest() -> Manifest {
    let bytes = std::fs::read(shipped().join("manifest.json")).unwrap();
    serde_json::from_slice(&bytes).unwrap()
}

fn scene_ply(m: &Manifest, i: usize) -> PathBuf {
    shipped().join(&m.scenes[i].path).join("scene.ply")
}

#[test]
fn manifest_samples_follow_trees_and_split() {
    let m = manifest();
    let set = load_samples(&shipped(), &vfh(), &SampleOptions::default(), None).unwrap();
    assert_eq!(set.kind, DatasetKind::Manifest);
    assert_eq!(set.grouping, "tree");
    assert_eq!(set.scenes.len(), m.scenes.len());
    for (rec, entry) in set.scenes.iter().zip(&m.scenes) {
        assert_eq!(rec.group, entry.tree);
        assert_eq!(rec.split, entry.split);
        assert!(rec.points < rec.points_read, "preprocessing removed points");
    }
    for s in &set.segments {
        let entry = &m.scenes[s.scene];
        assert_eq!(s.group, entry.tree, "a segment's group is its tree");
        assert_eq!(s.split, entry.split);
        assert_ne!(s.class, Class::Other);
        assert_eq!(s.features.rows.len(), 1, "VFH gives one row per segment");
        assert_eq!(s.features.rows[0].len(), 308);
        assert!(s.points >= SampleOptions::default().min_points);
        assert!(s.purity > 0.5);
    }
    // No tree on both sides.
    for s in &set.segments {
        let other = if s.split == Split::Train {
            &m.test_trees
        } else {
            &m.train_trees
        };
        assert!(!other.contains(&s.group));
    }
    // Every class in both splits, and the counts add up.
    let (tr, te) = (
        set.class_counts(Split::Train),
        set.class_counts(Split::Test),
    );
    assert!(tr.iter().chain(&te).all(|&n| n > 0), "{tr:?} {te:?}");
    assert_eq!(
        tr.iter().chain(&te).sum::<usize>(),
        set.segments.len(),
        "class counts cover every segment"
    );
    assert_eq!(set.groups(Split::Train), m.train_trees.len());
    assert_eq!(set.groups(Split::Test), m.test_trees.len());
    // Apples carry the occlusion truth of scene.json; nothing else does.
    let apples: Vec<_> = set
        .segments
        .iter()
        .filter(|s| s.class == Class::Apple)
        .collect();
    assert!(apples.iter().all(|s| s.blocked.is_some()));
    assert!(apples.iter().any(|s| s.blocked == Some(true)));
    assert!(apples.iter().any(|s| s.blocked == Some(false)));
    for s in &apples {
        assert_eq!(
            s.blocked,
            s.visible_fraction.map(|v| v < 0.5),
            "blocked = visible fraction below one half"
        );
    }
    assert!(
        set.segments
            .iter()
            .filter(|s| s.class != Class::Apple)
            .all(|s| s.blocked.is_none())
    );
    // Apples, and only apples, carry the finite occlusion cues of the blocked-apple model.
    for s in &set.segments {
        match (&s.cues, s.class) {
            (Some(c), Class::Apple) => {
                assert_eq!(c.len(), BLOCKED_CUE_NAMES.len());
                assert!(c.iter().all(|v| v.is_finite()), "{c:?}");
            }
            (None, Class::Apple) => panic!("an apple without cues"),
            (Some(_), other) => panic!("a {other:?} segment with cues"),
            (None, _) => {}
        }
    }
    // The manifest file itself names the same dataset.
    let again = load_samples(
        &shipped().join("manifest.json"),
        &vfh(),
        &SampleOptions::default(),
        None,
    )
    .unwrap();
    assert_eq!(again.segments.len(), set.segments.len());
}

#[test]
fn training_folds_group_by_tree_and_test_is_held_out() {
    let set = load_samples(&shipped(), &vfh(), &SampleOptions::default(), None).unwrap();
    let params = TrainParams {
        classifier: ClassifierKind::Knn,
        seed: 4,
        ..TrainParams::default()
    };
    let out = train(&set, &vfh(), &params, None).unwrap();
    let m = &out.model;
    let m_man = manifest();
    // Four training trees: at most four folds, one tree each.
    assert_eq!(m.cv.grouping, "tree");
    assert_eq!(m.cv.folds, m_man.train_trees.len().min(5));
    let tr = set.class_counts(Split::Train);
    let te = set.class_counts(Split::Test);
    assert_eq!(m.training.train_segments, tr.to_vec());
    assert_eq!(m.training.test_segments, te.to_vec());
    assert_eq!(m.cv.segments.segments, tr.iter().sum::<usize>());
    let test = m.test.as_ref().unwrap();
    assert_eq!(test.segments, te.iter().sum::<usize>());
    assert!(test.accuracy > 0.6, "k-NN on VFH: {}", test.accuracy);
    // The blocked-apple model is trained and evaluated on apples only.
    let b = m.blocked.as_ref().expect("blocked-apple model");
    let apples_tr = set
        .segments
        .iter()
        .filter(|s| s.split == Split::Train && s.class == Class::Apple)
        .count();
    assert_eq!(b.train_segments.iter().sum::<usize>(), apples_tr);
    assert_eq!(b.cv.segments.segments, apples_tr);
    // Same seed, same model.
    let again = train(&set, &vfh(), &params, None).unwrap();
    assert_eq!(again.model, out.model);
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

#[test]
fn labelled_scene_folder_groups_by_scene() {
    let m = manifest();
    let dir = tmp();
    // Three scenes of three trees, one nested a level down; instances removed from one, so its
    // ground-truth segments come from per-class Euclidean clusters.
    for (k, i) in [0usize, 2, 4].into_iter().enumerate() {
        let dst = if k == 1 {
            std::fs::create_dir_all(dir.path().join("sub")).unwrap();
            dir.path().join("sub/b.ply")
        } else {
            dir.path().join(format!("{}.ply", ["a", "b", "c"][k]))
        };
        let mut cloud = pomona::io::read_cloud(&scene_ply(&m, i)).unwrap();
        if k == 2 {
            cloud.instances = None;
        }
        pomona::io::write_cloud(&dst, &cloud).unwrap();
    }
    let set = load_samples(dir.path(), &vfh(), &SampleOptions::default(), None).unwrap();
    assert_eq!(set.kind, DatasetKind::LabelledScenes);
    assert_eq!(set.grouping, "scene");
    let names: Vec<String> = set
        .scenes
        .iter()
        .map(|s| {
            s.path
                .strip_prefix(dir.path())
                .unwrap()
                .display()
                .to_string()
        })
        .collect();
    assert_eq!(names, ["a.ply", "c.ply", "sub/b.ply"]);
    // round(3 · 0.3) = 1 test scene: the last by path.
    let splits: Vec<Split> = set.scenes.iter().map(|s| s.split).collect();
    assert_eq!(splits, [Split::Train, Split::Train, Split::Test]);
    for s in &set.segments {
        assert_eq!(s.group, s.scene);
        assert!(s.blocked.is_none(), "no scene.json, no occlusion truth");
    }
    // The scene without instances still gives segments of every class it holds.
    let c_scene = 1;
    let classes: Vec<Class> = set
        .segments
        .iter()
        .filter(|s| s.scene == c_scene)
        .map(|s| s.class)
        .collect();
    assert!(classes.contains(&Class::Apple) && classes.contains(&Class::Leaf));
    assert!(
        set.segments
            .iter()
            .all(|s| s.purity == 1.0 || s.scene != c_scene)
    );
}

#[test]
fn class_folders_make_one_segment_per_file() {
    let m = manifest();
    let cloud = pomona::io::read_cloud(&scene_ply(&m, 0)).unwrap();
    let dir = tmp();
    // Cut the largest ground-truth instances of each class out as files (the paper's Fig. 7).
    let labels = cloud.labels.clone().unwrap();
    let inst = cloud.instances.clone().unwrap();
    let mut by: std::collections::BTreeMap<i32, Vec<usize>> = Default::default();
    for (i, &k) in inst.iter().enumerate() {
        if k >= 0 {
            by.entry(k).or_default().push(i);
        }
    }
    let mut written = [0usize; 3];
    let mut by_size: Vec<(i32, Vec<usize>)> = by.into_iter().collect();
    by_size.sort_by_key(|(_, v)| std::cmp::Reverse(v.len()));
    for (k, pts) in by_size {
        let Some(c) = Class::from_id(labels[pts[0]]).filter(|c| *c != Class::Other) else {
            continue;
        };
        let ci = c.id() as usize;
        if written[ci] >= 4 {
            continue;
        }
        let sub = dir.path().join(c.name().to_uppercase());
        std::fs::create_dir_all(&sub).unwrap();
        let mut seg = cloud.select(&pts);
        seg.labels = None;
        seg.instances = None;
        pomona::io::write_cloud(&sub.join(format!("{k:05}.ply")), &seg).unwrap();
        written[ci] += 1;
    }
    let opts = SampleOptions {
        min_points: 5,
        ..SampleOptions::default()
    };
    let set = load_samples(dir.path(), &vfh(), &opts, None).unwrap();
    assert_eq!(set.kind, DatasetKind::ClassFolders);
    assert_eq!(set.grouping, "file");
    assert_eq!(set.scenes.len(), written.iter().sum::<usize>());
    for s in &set.segments {
        let rec = &set.scenes[s.scene];
        let folder = rec.path.parent().unwrap().file_name().unwrap();
        assert_eq!(
            folder.to_str().unwrap().to_lowercase(),
            s.class.name(),
            "class from the folder name"
        );
        assert_eq!(rec.segments, 1);
        assert_eq!(s.points, rec.points, "the whole file is the segment");
    }
    // round(4 · 0.3) = 1 test file per class.
    for c in Class::TREE {
        let n = |sp| {
            set.scenes
                .iter()
                .filter(|r| {
                    r.split == sp && r.path.to_string_lossy().contains(&c.name().to_uppercase())
                })
                .count()
        };
        assert_eq!((n(Split::Train), n(Split::Test)), (3, 1), "{c:?}");
    }
}

#[test]
fn region_grown_segments_are_labelled_by_majority() {
    let m = manifest();
    let dir = tmp();
    std::fs::copy(scene_ply(&m, 1), dir.path().join("s.ply")).unwrap();
    let opts = SampleOptions {
        source: SegmentSource::RegionGrown,
        min_points: 10,
        ..SampleOptions::default()
    };
    let set: SampleSet = load_samples(dir.path(), &vfh(), &opts, None).unwrap();
    assert_eq!(set.source, SegmentSource::RegionGrown);
    assert!(!set.segments.is_empty());
    for s in &set.segments {
        assert!(s.purity >= opts.min_purity, "{}", s.purity);
    }
    // With a single scene there is no test split.
    assert!(set.segments.iter().all(|s| s.split == Split::Train));
}

#[test]
fn unusable_datasets_are_typed_errors() {
    let p = PipelineParams::default();
    let o = SampleOptions::default();
    let dir = tmp();
    // Missing path.
    let e = load_samples(&dir.path().join("nope"), &p, &o, None).unwrap_err();
    assert!(matches!(e, Error::Io { .. }), "{e:?}");
    assert!(e.to_string().contains("nope"));
    // An empty folder is not a dataset.
    let e = load_samples(dir.path(), &p, &o, None).unwrap_err();
    assert!(e.to_string().contains("not a dataset"), "{e}");
    // A scene without labels.
    let mut cloud = pomona::io::read_cloud(&scene_ply(&manifest(), 0)).unwrap();
    cloud.labels = None;
    pomona::io::write_cloud(&dir.path().join("x.ply"), &cloud).unwrap();
    let e = load_samples(dir.path(), &p, &o, None).unwrap_err();
    assert!(matches!(e, Error::Unsupported { .. }), "{e:?}");
    assert!(
        e.to_string().contains("x.ply") && e.to_string().contains("label"),
        "{e}"
    );
    // A corrupt manifest.
    let mdir = tmp();
    std::fs::write(mdir.path().join("manifest.json"), b"{\"format\": ").unwrap();
    let e = load_samples(mdir.path(), &p, &o, None).unwrap_err();
    assert!(matches!(e, Error::Malformed { .. }), "{e:?}");
    assert!(e.to_string().contains("manifest.json"));
    // A bad test fraction.
    let bad = SampleOptions {
        test_fraction: 1.5,
        ..SampleOptions::default()
    };
    assert!(matches!(
        load_samples(&shipped(), &p, &bad, None),
        Err(Error::InvalidParameter(_))
    ));
}

/// The near half of a sphere of radius 4 cm centred 1 m in front of the origin, sampled on a
/// 2 mm grid across the line of sight; with `half`, only the points with x > 0 (an apple whose
/// left half is hidden).
fn sphere_cap(half: bool) -> PointCloud {
    let (r, z0) = (0.04, 1.0);
    let mut pts = Vec::new();
    let n = 40;
    for i in -n..=n {
        for j in -n..=n {
            let (x, y) = (i as f64 * r / n as f64, j as f64 * r / n as f64);
            let h = r * r - x * x - y * y;
            if h < 0.0 || (half && x <= 0.0) {
                continue;
            }
            pts.push([x, y, z0 - h.sqrt()]);
        }
    }
    PointCloud::from_positions(pts)
}

#[test]
fn occlusion_cues_tell_a_whole_apple_from_a_half_hidden_one() {
    let cue = |name: &str, c: &[f64]| c[BLOCKED_CUE_NAMES.iter().position(|n| *n == name).unwrap()];
    let full = sphere_cap(false);
    let half = sphere_cap(true);
    let cf = blocked_cues(&full, &(0..full.len()).collect::<Vec<_>>());
    let ch = blocked_cues(&half, &(0..half.len()).collect::<Vec<_>>());
    // Both fits find the 4 cm sphere.
    for c in [&cf, &ch] {
        assert!((cue("sphere_radius", c) - 0.04).abs() < 1e-3, "{c:?}");
        assert!(cue("sphere_rms_over_radius", c) < 1e-3, "{c:?}");
        assert!((cue("view_distance", c) - 1.0).abs() < 0.05, "{c:?}");
    }
    assert!(cue("sphere_visible_fraction", &cf) > 0.9, "{cf:?}");
    let vh = cue("sphere_visible_fraction", &ch);
    assert!((0.4..0.6).contains(&vh), "{ch:?}");
    // A whole disk is centred and round; the half disk sits 4/(3π) r off centre and is flat.
    assert!(cue("centroid_offset_over_radius", &cf) < 0.05, "{cf:?}");
    let off = cue("centroid_offset_over_radius", &ch);
    assert!(
        (off - 4.0 / (3.0 * std::f64::consts::PI)).abs() < 0.05,
        "{ch:?}"
    );
    assert!(cue("spread_ratio", &cf) > 0.95, "{cf:?}");
    assert!(cue("spread_ratio", &ch) < 0.7, "{ch:?}");
    assert!(cue("ln_points", &cf) > cue("ln_points", &ch));
    // Degenerate segments still give finite cues.
    let one = PointCloud::from_positions(vec![[0.0, 0.0, 1.0]]);
    let c1 = blocked_cues(&one, &[0]);
    assert_eq!(c1.len(), BLOCKED_CUE_NAMES.len());
    assert!(c1.iter().all(|v| v.is_finite()), "{c1:?}");
    assert!(blocked_cues(&one, &[]).iter().all(|v| v.is_finite()));
}
