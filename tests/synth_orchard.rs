//! Synthetic orchard scenes and datasets (issue 3 items 1–4, 6, 7).
//!
//! Oracles: byte comparison of two runs (determinism); the generator's own exact apple shapes
//! (points on their apple); the definition of `blocked`; the split rule (no tree on both sides).

use pomona::Class;
use pomona::synth::dataset::{DatasetParams, Manifest, Split};
use pomona::synth::kinect::{KinectParams, Lighting};
use pomona::synth::orchard::{self, OrchardParams, OrchardScene, SceneTruth};
use pomona::synth::vecmath::{add, scale};
use std::collections::BTreeSet;
use std::path::Path;

fn scene(seed: u64, distance: f64, lighting: Lighting) -> OrchardScene {
    let mut p = OrchardParams::from_seed(seed);
    p.view.distance = Some(distance);
    p.view.lighting = Some(lighting);
    orchard::generate(&p).expect("generate")
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

/// Same seed → byte-identical scene.ply, scene.json, camera.png, classes.png; another seed →
/// different files.
#[test]
fn same_seed_gives_identical_files() {
    let tmp = tempfile::tempdir().unwrap();
    let gen_into = |seed: u64, name: &str| {
        let dir = tmp.path().join(name);
        let s = orchard::generate(&OrchardParams::from_seed(seed)).unwrap();
        pomona::synth::write_scene(&dir, &s).unwrap();
        files(&dir)
    };
    let a = gen_into(11, "a");
    let b = gen_into(11, "b");
    let names: Vec<&str> = a.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        ["camera.png", "classes.png", "scene.json", "scene.ply"]
    );
    for ((na, ba), (nb, bb)) in a.iter().zip(&b) {
        assert_eq!(na, nb);
        assert!(ba == bb, "{na} differs between two runs with the same seed");
        assert!(ba.len() > 1000, "{na} is suspiciously small");
    }
    let c = gen_into(12, "c");
    for ((na, ba), (_, bc)) in a.iter().zip(&c) {
        assert!(ba != bc, "{na} is identical for seeds 11 and 12");
    }
    // The sidecar parses back to the in-memory truth, and the PLY has the promised properties.
    let json = std::fs::read_to_string(tmp.path().join("a/scene.json")).unwrap();
    let truth: SceneTruth = serde_json::from_str(&json).unwrap();
    assert_eq!(
        truth.generator.tree_seed,
        OrchardParams::from_seed(11).tree_seed
    );
    let ply = &a.iter().find(|(n, _)| n == "scene.ply").unwrap().1;
    let header_end = ply.windows(10).position(|w| w == b"end_header").unwrap();
    let header = String::from_utf8_lossy(&ply[..header_end]);
    assert!(header.contains("format binary_little_endian"), "{header}");
    for prop in ["label", "instance", "pixel", "red"] {
        assert!(
            header.contains(prop),
            "PLY header lacks `{prop}`:\n{header}"
        );
    }
}

/// All four classes appear with plausible shares; apples are present, some blocked and some
/// free; `blocked` is exactly `visible_fraction < 0.5`; points ≤ visible pixels ≤ silhouette.
#[test]
fn class_counts_and_visibility_are_sensible() {
    let mut blocked = 0;
    let mut free = 0;
    for (seed, d, l) in [(3, 1.2, Lighting::FrontLit), (4, 1.8, Lighting::BackLit)] {
        let s = scene(seed, d, l);
        let c = &s.truth.counts;
        let n = c.total();
        assert_eq!(n, s.cloud.len());
        assert!(n > 100_000, "only {n} points");
        assert!(
            c.apple > 1000 && c.branch > 500 && c.leaf > 20_000 && c.other > 100,
            "{c:?}"
        );
        assert!(c.leaf > c.apple, "leaves should dominate: {c:?}");
        let labels = s.cloud.labels.as_ref().unwrap();
        let inst = s.cloud.instances.as_ref().unwrap();
        for (l, i) in labels.iter().zip(inst) {
            assert!(Class::from_id(*l).is_some());
            if *l == Class::Apple.id() {
                assert!((*i as usize) < s.truth.apples.len());
            }
            if *l == Class::Leaf.id() || *l == Class::Branch.id() {
                assert!(
                    *i >= s.truth.apples.len() as i32,
                    "leaf/branch ids follow apple ids"
                );
            }
        }
        for a in &s.truth.apples {
            assert_eq!(a.blocked, a.visible_fraction < 0.5);
            assert!(a.visible_pixels <= a.silhouette_pixels);
            assert!(a.points <= a.visible_pixels);
            if a.silhouette_pixels > 0 {
                if a.blocked {
                    blocked += 1;
                } else {
                    free += 1;
                }
            }
        }
    }
    assert!(blocked > 0 && free > 0, "blocked {blocked}, free {free}");
}

/// Every apple point lies on its apple's exact surface within 5 σ of the depth noise + 1.5 mm
/// (tessellation), and the recorded radius is the generator's (half the diameter).
#[test]
fn apple_points_lie_on_their_true_surface() {
    let s = scene(5, 1.0, Lighting::FrontLit);
    let pose = &s.truth.sensor.pose;
    let kp = &s.truth.sensor.params;
    let labels = s.cloud.labels.as_ref().unwrap();
    let inst = s.cloud.instances.as_ref().unwrap();
    let mut checked = 0;
    let mut worst: f64 = 0.0;
    for ((p, &l), &i) in s.cloud.positions.iter().zip(labels).zip(inst) {
        if l != Class::Apple.id() {
            continue;
        }
        let apple = &s.apples[i as usize];
        let r = &pose.rotation;
        let w = add(
            pose.position,
            add(add(scale(r[0], p[0]), scale(r[1], p[1])), scale(r[2], p[2])),
        );
        let off = apple.radial_offset(w).abs();
        let tol = 5.0 * kp.sigma(p[2]) + 0.0015;
        assert!(
            off <= tol,
            "apple {i} point {p:?} is {off} m off its surface (tol {tol})"
        );
        worst = worst.max(off / tol);
        checked += 1;
    }
    assert!(checked > 2000, "only {checked} apple points");
    assert!(worst > 0.05, "no noise at all?");
    for (t, a) in s.truth.apples.iter().zip(&s.apples) {
        assert_eq!(t.radius, a.radius);
        assert_eq!(t.diameter, 2.0 * a.radius);
        assert!(
            (0.0765..=0.0935).contains(&t.diameter),
            "diameter {}",
            t.diameter
        );
        let c = pose.to_sensor(a.centre);
        assert!(c.iter().zip(&t.centre).all(|(x, y)| (x - y).abs() < 1e-12));
    }
}

/// A dataset's manifest puts each tree wholly in train or test, the test trees being the last
/// ~30 %, and lists every scene directory, which exists.
#[test]
fn dataset_split_is_by_tree() {
    let tmp = tempfile::tempdir().unwrap();
    let p = DatasetParams {
        seed: 9,
        trees: 4,
        views: 2,
        keep_fraction: 0.5,
        kinect: KinectParams {
            width: 128,
            height: 106,
            ..KinectParams::default()
        },
        ..DatasetParams::default()
    };
    let m = pomona::synth::write_dataset(tmp.path(), &p, |_| {}).unwrap();
    let text = std::fs::read_to_string(tmp.path().join("manifest.json")).unwrap();
    let back: Manifest = serde_json::from_str(&text).unwrap();
    assert_eq!(back, m);
    assert_eq!(m.scenes.len(), 8);
    let train: BTreeSet<usize> = m
        .scenes
        .iter()
        .filter(|s| s.split == Split::Train)
        .map(|s| s.tree)
        .collect();
    let test: BTreeSet<usize> = m
        .scenes
        .iter()
        .filter(|s| s.split == Split::Test)
        .map(|s| s.tree)
        .collect();
    assert!(train.is_disjoint(&test), "train {train:?} test {test:?}");
    assert_eq!(test.iter().copied().collect::<Vec<_>>(), m.test_trees);
    assert_eq!(m.test_trees, vec![3]);
    let lightings: BTreeSet<&str> = m.scenes.iter().map(|s| s.lighting.name()).collect();
    assert_eq!(lightings.len(), 2, "both lighting conditions appear");
    for s in &m.scenes {
        let dir = tmp.path().join(&s.path);
        for f in ["scene.ply", "scene.json", "camera.png", "classes.png"] {
            assert!(dir.join(f).is_file(), "{} missing", dir.join(f).display());
        }
        assert!((0.8..=2.0).contains(&s.distance));
    }
    // Views of one tree share the tree seed; different trees do not.
    assert_eq!(m.scenes[0].tree_seed, m.scenes[1].tree_seed);
    assert_ne!(m.scenes[0].tree_seed, m.scenes[2].tree_seed);
}

/// Realism figures for the notes (run with `--ignored --nocapture`): points per class, points per
/// unoccluded apple near 1 m and 2 m, depth noise at 1 m measured two ways (against the exact
/// depth per pixel, and as the residual of apple points from their true surface).
#[test]
#[ignore]
fn realism_report() {
    let mut near: Vec<usize> = Vec::new();
    let mut far: Vec<usize> = Vec::new();
    let mut dz_1m: Vec<f64> = Vec::new();
    let mut surf_1m: Vec<f64> = Vec::new();
    for (seed, d, l) in [
        (21, 1.0, Lighting::FrontLit),
        (22, 1.4, Lighting::BackLit),
        (23, 2.0, Lighting::FrontLit),
        (24, 2.0, Lighting::BackLit),
        (25, 1.2, Lighting::FrontLit),
        (26, 1.6, Lighting::BackLit),
    ] {
        let s = scene(seed, d, l);
        let c = &s.truth.counts;
        let f = &s.frame;
        // Flying pixels are the `other` points without an instance (ground and post have one).
        let fly = f
            .labels
            .iter()
            .zip(&f.instances)
            .filter(|(l, i)| **l == 3 && **i == -1)
            .count();
        println!(
            "seed {seed} d={d} {:?}: {} points: apple {} branch {} leaf {} other {} (pixels {}, returns {:.1} %, apples {}, blocked {}), flying pixels {fly}",
            l,
            c.total(),
            c.apple,
            c.branch,
            c.leaf,
            c.other,
            f.width * f.height,
            100.0 * c.total() as f64 / (f.width * f.height) as f64,
            s.truth.apples.len(),
            s.truth
                .apples
                .iter()
                .filter(|a| a.blocked && a.silhouette_pixels > 0)
                .count(),
        );
        for a in &s.truth.apples {
            if a.visible_fraction > 0.95 {
                let z = a.centre[2];
                if (0.9..1.1).contains(&z) {
                    near.push(a.points);
                }
                if (1.85..2.15).contains(&z) {
                    far.push(a.points);
                }
            }
        }
        for (i, p) in f.points.iter().enumerate() {
            let t = f.true_depth[i];
            if p[2].is_finite() && f.labels[i] != 3 && (0.95..1.05).contains(&t) {
                dz_1m.push(p[2] - t);
            }
        }
        let pose = &s.truth.sensor.pose;
        let labels = s.cloud.labels.as_ref().unwrap();
        let inst = s.cloud.instances.as_ref().unwrap();
        for ((p, &l), &i) in s.cloud.positions.iter().zip(labels).zip(inst) {
            if l == 0 && (0.95..1.05).contains(&p[2]) {
                let r = &pose.rotation;
                let w = add(
                    pose.position,
                    add(add(scale(r[0], p[0]), scale(r[1], p[1])), scale(r[2], p[2])),
                );
                surf_1m.push(s.apples[i as usize].radial_offset(w));
            }
        }
    }
    let mean = |v: &[usize]| v.iter().sum::<usize>() as f64 / v.len().max(1) as f64;
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
    println!(
        "unoccluded apples (visible > 95 %): at 1.0±0.1 m {} apples, mean {:.0} points; at 2.0±0.15 m {} apples, mean {:.0} points",
        near.len(),
        mean(&near),
        far.len(),
        mean(&far)
    );
    println!(
        "depth noise at 1 m: σ(z − z_true) = {:.2} mm over {} pixels; apple-surface residual RMS = {:.2} mm over {} points",
        1000.0 * rms(&dz_1m),
        dz_1m.len(),
        1000.0 * rms(&surf_1m),
        surf_1m.len()
    );
}

/// The shipped small dataset is what the generator makes: regenerating its first scene from the
/// manifest's own parameters gives byte-identical files.
#[test]
fn shipped_dataset_is_reproducible() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/orchard-small");
    let text = std::fs::read_to_string(root.join("manifest.json")).expect("shipped manifest");
    let m: Manifest = serde_json::from_str(&text).unwrap();
    assert!(m.train_trees.len() >= 3 && !m.test_trees.is_empty());
    let entry = &m.scenes[0];
    let scene = orchard::generate(&m.params.scene(entry.tree, entry.view)).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    pomona::synth::output::write_scene_with(tmp.path(), &scene, m.params.picture_scale).unwrap();
    let fresh = files(tmp.path());
    let shipped = files(&root.join(&entry.path));
    assert_eq!(fresh.len(), shipped.len());
    for ((nf, bf), (ns, bs)) in fresh.iter().zip(&shipped) {
        assert_eq!(nf, ns);
        assert!(
            bf == bs,
            "{nf} of {} differs from a fresh run: regenerate with the command in datasets/README.md",
            entry.path
        );
    }
}
