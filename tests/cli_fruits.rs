//! `pomona fruits` run as a real process on a synthetic orchard view: the colour-threshold
//! method without a model, JSON and CSV tables, the sphere mesh, and a clear error for a bad
//! output extension with no file left behind; the model method with and without its recall
//! pass (which adds found apples here, and may drop first-pass spheres its shape rules judge
//! branch spheres), with and without those shape rules (fewer false positives), with and
//! without its session-12 steps (chroma rules, dropped spheres' points offered again,
//! fixed-radius proposals: more apples found), with and without its session-13 rules
//! (leaf-coloured first-pass spheres dropped: fewer false positives), with and without the
//! scan size prior; and the
//! model method on every real cloud of ../shared/data/real, where it must finish and report.

mod common;

use pomona::fruit::{Sphere, match_spheres};
use pomona::pipeline::fruit_points::ChromaParams;
use pomona::pipeline::fruit_shape::ShapeParams;
use pomona::pipeline::fruits::{FruitOptions, FruitScene, find_fruits};
use pomona::synth::kinect::Lighting;
use pomona::synth::{OrchardParams, generate};
use std::path::Path;
use std::process::{Command, Output};

/// `pomona fruits SCAN <method…> -o OUT [extra…]`, run to completion, output echoed.
fn fruits(
    scan: &Path,
    method: &[&std::ffi::OsStr],
    out: &Path,
    extra: &[&std::ffi::OsStr],
) -> Output {
    let o = Command::new(env!("CARGO_BIN_EXE_pomona"))
        .arg("fruits")
        .arg(scan)
        .args(method)
        .arg("-o")
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    eprintln!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// `pomona fruits SCAN --model M -o OUT [extra…]`.
fn fruits_model(scan: &Path, model: &Path, out: &Path, extra: &[&str]) -> Output {
    let extra: Vec<&std::ffi::OsStr> = extra.iter().map(|e| e.as_ref()).collect();
    fruits(scan, &["--model".as_ref(), model.as_os_str()], out, &extra)
}

fn centres(v: &serde_json::Value) -> Vec<Sphere> {
    v["fruits"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| Sphere {
            center: [
                f["center"][0].as_f64().unwrap(),
                f["center"][1].as_f64().unwrap(),
                f["center"][2].as_f64().unwrap(),
            ],
            radius: f["radius"].as_f64().unwrap(),
        })
        .collect()
}

/// `pomona fruits --model` on `scene`, once as it is and once with `flag`: the two JSON reports.
fn with_and_without(
    scene: &pomona::synth::OrchardScene,
    model: &Path,
    flag: &str,
    both: &[&str],
) -> (serde_json::Value, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let scan = dir.path().join("scan.ply");
    pomona::io::write_cloud(&scan, &scene.cloud).unwrap();
    let with = dir.path().join("with.json");
    let without = dir.path().join("without.json");
    assert!(fruits_model(&scan, model, &with, both).status.success());
    let mut flags = both.to_vec();
    flags.push(flag);
    assert!(
        fruits_model(&scan, model, &without, &flags)
            .status
            .success()
    );
    let read = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    (read(&with), read(&without))
}

/// The scene's scored apples (at least 30 points kept and 10 % visible), as spheres.
fn scored_truth(scene: &pomona::synth::OrchardScene) -> Vec<Sphere> {
    scene
        .truth
        .apples
        .iter()
        .filter(|t| t.points_kept >= 30 && t.visible_fraction >= 0.1)
        .map(|t| Sphere {
            center: t.centre,
            radius: t.radius,
        })
        .collect()
}

/// Every apple of `scene` that returned at least one point, as a sphere.
fn seen_truth(scene: &pomona::synth::OrchardScene) -> Vec<Sphere> {
    scene
        .truth
        .apples
        .iter()
        .filter(|t| t.points_kept > 0)
        .map(|t| Sphere {
            center: t.centre,
            radius: t.radius,
        })
        .collect()
}

/// Of `fs`'s spheres: how many scored apples they find, and how many match no seen apple
/// (false positives).
fn found_and_false(scene: &pomona::synth::OrchardScene, fs: &FruitScene) -> (usize, usize) {
    let seen = seen_truth(scene);
    let s: Vec<Sphere> = fs.located.iter().map(|f| f.sphere).collect();
    let found = match_spheres(&s, &scored_truth(scene))
        .0
        .iter()
        .filter(|m| m.fruit.is_some())
        .count();
    (found, match_spheres(&s, &seen).1)
}

/// The orchard view of `seed` under `lighting` (the generator's own view otherwise).
fn orchard_view(seed: u64, lighting: Lighting) -> pomona::synth::OrchardScene {
    let mut p = OrchardParams::from_seed(seed);
    p.view.lighting = Some(lighting);
    generate(&p).unwrap()
}

/// The recall pass keeps every first-pass fruit as it was (the support refit off in both runs),
/// appends its own, and on a back-lit view (where the classifier misses most) finds more of
/// the true apples.
#[test]
fn fruits_model_recall_pass_adds_found_apples() {
    let Some(model) = common::default_model() else {
        return;
    };
    let scene = orchard_view(2, Lighting::BackLit);
    // The support refit runs after the recall pass and refits every fruit against its
    // neighbours (the recall pass's among them: its own-point recovery leaves a point to the
    // fruit whose surface is nearest); off in both runs, so that the recall pass alone is
    // compared.
    let (w, wo) = with_and_without(&scene, &model, "--no-recall", &["--no-support"]);
    assert!(wo["recall"].is_null());
    let r = &w["recall"];
    assert!(r["threshold"].as_f64().unwrap().is_finite());
    assert_eq!(r["learned"], true);
    let (a, b) = (centres(&w), centres(&wo));
    // The first-pass fruits come first, as they were, less those the shape rules drop as
    // branch spheres (pipeline::fruit_shape); the recall pass's own follow.
    let added = r["accepted"].as_u64().unwrap() as usize;
    let dropped = r["dropped_first"].as_u64().unwrap() as usize;
    assert!(a.len() >= added && dropped <= b.len());
    assert_eq!(a.len() - added, b.len() - dropped, "first-pass fruits kept");
    let mut rest = b.iter();
    assert!(
        a[..a.len() - added].iter().all(|f| rest.any(|g| g == f)),
        "the first-pass fruits changed"
    );
    let truth = scored_truth(&scene);
    let found = |s: &[Sphere]| {
        match_spheres(s, &truth)
            .0
            .iter()
            .filter(|m| m.fruit.is_some())
            .count()
    };
    let (fa, fb) = (found(&a), found(&b));
    eprintln!(
        "apples found: {fb} without the recall pass, {fa} with it, of {}",
        truth.len()
    );
    assert!(
        fa > fb,
        "the recall pass found no further apple ({fb} → {fa})"
    );
    for f in w["fruits"].as_array().unwrap() {
        let r = f["radius"].as_f64().unwrap();
        assert!((0.025..=0.060).contains(&r), "radius {r}");
    }
}

/// The recall pass's shape rules (`pipeline::fruit_shape`, on by default) drop first-pass
/// spheres fitted to branch points the classifier labelled apple and keep round candidates of
/// an apple's uneven colour: on a view none of their settings was chosen on, fewer false
/// positives (fitted spheres matched to no seen apple) and no fewer apples found than without
/// them. The view must be one where the rules fire: since the hanging-apple generator and the
/// model retrained on it, seed 3003 back-lit (this test's view before) drops nothing; front-lit
/// it drops 2 spheres, 9 → 7 false positives, 50 of 51 apples found either way (session 12;
/// since session 13 the leaf-colour rule of both runs drops 2 more first-pass spheres, and the
/// shape rules 1: 8 → 6 false positives, 50 → 51 apples found). Over seeds
/// 3000–3008, both lightings (18 views), the rules were not a pure gain before 1370cbe's
/// anisotropy test (not re-measured since): 1041 → 1031 apples found, 75 → 57 false positives.
#[test]
fn fruits_model_shape_rules_drop_branch_spheres() {
    let Some(model) = common::default_model() else {
        return;
    };
    let model = pomona::pipeline::model::Model::load(&model).unwrap();
    let scene = orchard_view(3003, Lighting::FrontLit);
    let run = |shape: Option<ShapeParams>| {
        let mut opts = FruitOptions::default();
        if let Some(r) = opts.recall.as_mut() {
            r.shape = shape;
            r.verifier = None; // the rules decide (the learned verifier has its own test)
        }
        // The support refit runs after the recall pass and moves fruits; off, so that the
        // dropped first-pass spheres can be found, sphere for sphere, in the run without the
        // shape rules. The calibration, last, moves them too.
        opts.support = None;
        opts.calibration = None;
        find_fruits(&scene.cloud, Some(&model), &opts).unwrap()
    };
    let with = run(Some(ShapeParams::default()));
    let without = run(None);
    let tally = |fs: &FruitScene| found_and_false(&scene, fs);
    let ((fw, pw), (fo, po)) = (tally(&with), tally(&without));
    let r = with.recall.as_ref().unwrap();
    // Since session 13 the recall pass also drops leaf-coloured first-pass fruits
    // (`ChromaParams::first_split`), with and without the shape rules alike.
    let by_shape = r.dropped.iter().filter(|d| d.colour_ok).count();
    eprintln!(
        "of {} scored apples: without the shape rules {fo} found, {po} false positives; with them {fw} found, {pw} false positives ({by_shape} first-pass spheres dropped by them, {} for their leaf colour)",
        scored_truth(&scene).len(),
        r.dropped.len() - by_shape
    );
    assert!(
        by_shape > 0,
        "no first-pass sphere dropped by the shape rules"
    );
    // The dropped fruits come with the evidence they were judged on: each meets its drop
    // rule and is gone from the result; those the shape rules dropped are fruits the run
    // without the rules kept (the first pass is the same in both runs), those dropped for
    // their colour are gone from both.
    assert_eq!(r.dropped.len(), r.dropped_first.len());
    let sh = ShapeParams::default();
    for d in &r.dropped {
        let e = &d.evidence;
        assert!(!d.accepted, "{e:?}");
        assert!(!with.located.iter().any(|f| f.sphere == d.fruit.sphere));
        let kept_without = without.located.iter().any(|f| f.sphere == d.fruit.sphere);
        if d.colour_ok {
            assert!(sh.drops_first(&e.shape, e.inliers, e.shell_colour), "{e:?}");
            assert!(e.shape.curvature_se[0] >= 0.0, "{e:?}");
            assert!(kept_without, "{e:?}");
        } else {
            assert!(r.first_chroma_min.is_some_and(|m| e.chroma < m), "{e:?}");
            assert!(!kept_without, "{e:?}");
        }
    }
    assert!(pw < po, "false positives {po} -> {pw}");
    assert!(fw >= fo, "apples found {fo} -> {fw}");
}

/// The recall pass's session-12 steps (`pipeline::fruit_points`, step 7, on by default): the
/// chromatic-redness rules (`RecallParams::chroma`), the points of dropped first-pass spheres
/// offered again (`RecallParams::reoffer_dropped`) and the small-apple step's fixed-radius
/// proposals (`SmallParams::fixed_radius`, `pipeline::fruit_fixed`). On a back-lit view none
/// of their settings was chosen on (seed 3001, scene 1 of the held-out seed 3000 of the fruits
/// experiment) they find more of the scored apples, with no more false positives (fitted
/// spheres matched to no seen apple), and every candidate they keep meets the chroma minimum.
#[test]
fn fruits_model_recall_steps_find_hidden_apples() {
    let Some(model) = common::default_model() else {
        return;
    };
    let model = pomona::pipeline::model::Model::load(&model).unwrap();
    let scene = orchard_view(3001, Lighting::BackLit);
    let run = |on: bool| {
        let mut opts = FruitOptions::default();
        // The rules decide (the learned verifier has its own test).
        opts.recall.iter_mut().for_each(|r| r.verifier = None);
        if !on && let Some(r) = opts.recall.as_mut() {
            r.chroma = None;
            r.reoffer_dropped = false;
            if let Some(s) = r.small.as_mut() {
                s.fixed_radius = false;
            }
        }
        find_fruits(&scene.cloud, Some(&model), &opts).unwrap()
    };
    let (with, without) = (run(true), run(false));
    let tally = |fs: &FruitScene| found_and_false(&scene, fs);
    let ((fw, pw), (fo, po)) = (tally(&with), tally(&without));
    eprintln!(
        "of {} scored apples: without the steps {fo} found, {po} false positives; with them {fw} found, {pw} false positives",
        scored_truth(&scene).len()
    );
    let r = with.recall.as_ref().unwrap();
    let (m, cp) = (r.chroma_medians.0.unwrap(), ChromaParams::default());
    for c in r.candidates.iter().filter(|c| c.accepted) {
        assert!(c.evidence.chroma >= cp.min * m, "{:?}", c.evidence);
    }
    assert!(
        r.candidates
            .iter()
            .any(|c| !c.accepted && c.rejected_by() == Some("chroma")),
        "the chroma minimum rejected nothing"
    );
    assert!(fw > fo, "apples found {fo} -> {fw}");
    assert!(pw <= po, "false positives {po} -> {pw}");
}

/// The recall pass's session-13 rules (`pipeline::fruit_points`, step 8, on by default): a
/// first-pass fruit whose inliers are leaf-coloured (chroma below 0.3 of the way from the
/// classifier's leaf median to its apple median, `ChromaParams::first_split`) is dropped, and
/// the apple-red minimum is not for a candidate whose surface is settled flat
/// (`ChromaParams::flat_se`). On a back-lit view none of their settings was chosen on (seed
/// 3003, scene 3 of seed 3000 of the fruits experiment) they leave fewer false positives and
/// no fewer apples found; every fruit dropped for its colour is below the minimum and matches
/// no seen apple.
#[test]
fn fruits_model_leaf_coloured_first_pass_spheres_are_dropped() {
    let Some(model) = common::default_model() else {
        return;
    };
    let model = pomona::pipeline::model::Model::load(&model).unwrap();
    let scene = orchard_view(3003, Lighting::BackLit);
    let run = |on: bool| {
        let mut opts = FruitOptions::default();
        // The rules decide (the learned verifier has its own test).
        opts.recall.iter_mut().for_each(|r| r.verifier = None);
        if !on && let Some(c) = opts.recall.as_mut().and_then(|r| r.chroma.as_mut()) {
            c.first_split = None;
            c.flat_se = None;
        }
        find_fruits(&scene.cloud, Some(&model), &opts).unwrap()
    };
    let (with, without) = (run(true), run(false));
    let tally = |fs: &FruitScene| found_and_false(&scene, fs);
    let ((fw, pw), (fo, po)) = (tally(&with), tally(&without));
    let r = with.recall.as_ref().unwrap();
    let by_colour: Vec<_> = r.dropped.iter().filter(|d| !d.colour_ok).collect();
    eprintln!(
        "of {} scored apples: without the rules {fo} found, {po} false positives; with them {fw} found, {pw} false positives ({} first-pass spheres dropped for their colour)",
        scored_truth(&scene).len(),
        by_colour.len()
    );
    assert!(
        !by_colour.is_empty(),
        "no first-pass sphere dropped for its colour"
    );
    let min = r.first_chroma_min.unwrap();
    let seen = seen_truth(&scene);
    for d in &by_colour {
        assert!(d.evidence.chroma < min, "{:?}", d.evidence);
        assert_eq!(d.rejected_by(), Some("chroma"));
        assert!(
            match_spheres(&[d.fruit.sphere], &seen).1 == 1,
            "a dropped sphere was on an apple: {:?}",
            d.fruit.sphere
        );
    }
    assert!(pw < po, "false positives {po} -> {pw}");
    assert!(fw >= fo, "apples found {fo} -> {fw}");
}

/// The recall pass's learned verifier (`pipeline::fruit_verifier`, on by default, embedded):
/// `--no-verifier` runs the rules instead, `--verifier FILE` reads another verifier, and a
/// verifier file of another version is refused with an error naming the file and the
/// version, leaving no output behind. The two runs' apples found and false positives on the
/// view are printed (the verifier's gain is measured on the fruits experiment, not asserted on
/// one view).
#[test]
fn fruits_model_verifier_switches_and_bad_files() {
    let Some(model) = common::default_model() else {
        return;
    };
    let scene = orchard_view(3001, Lighting::BackLit);
    let (w, wo) = with_and_without(&scene, &model, "--no-verifier", &[]);
    let truth = seen_truth(&scene);
    let tally = |v: &serde_json::Value| {
        let (m, unmatched) = match_spheres(&centres(v), &truth);
        (m.iter().filter(|m| m.fruit.is_some()).count(), unmatched)
    };
    let ((fw, pw), (fo, po)) = (tally(&w), tally(&wo));
    eprintln!("seen apples matched / unmatched spheres: rules {fo} / {po}, verifier {fw} / {pw}");
    assert!(w["recall"]["accepted"].is_u64() && wo["recall"]["accepted"].is_u64());
    let dir = tempfile::tempdir().unwrap();
    let scan = dir.path().join("scan.ply");
    pomona::io::write_cloud(&scan, &scene.cloud).unwrap();
    // The embedded verifier written to a file and read back gives the default's report.
    let file = dir.path().join("verifier.json");
    pomona::pipeline::fruit_verifier::Verifier::embedded()
        .unwrap()
        .save(&file)
        .unwrap();
    let again = dir.path().join("again.json");
    let o = fruits_model(
        &scan,
        &model,
        &again,
        &["--verifier", file.to_str().unwrap()],
    );
    assert!(o.status.success());
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&again).unwrap()).unwrap();
    assert_eq!(centres(&v), centres(&w));
    // Another version: refused.
    let mut val: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    val["version"] = serde_json::json!(99);
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, serde_json::to_vec(&val).unwrap()).unwrap();
    let out = dir.path().join("bad-out.json");
    let o = fruits_model(&scan, &model, &out, &["--verifier", bad.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.json") && err.contains("version 99"),
        "{err}"
    );
    assert!(!out.exists());
}

/// The scan's own size prior (on by default) fits the apples of a tree closer to their true
/// radius than without it (`--no-scan-prior`), on a view the recall rules were not tuned on.
#[test]
fn fruits_model_scan_size_prior_lowers_the_radius_error() {
    let Some(model) = common::default_model() else {
        return;
    };
    let scene = generate(&OrchardParams::from_seed(3001)).unwrap();
    let (w, wo) = with_and_without(&scene, &model, "--no-scan-prior", &[]);
    let truth = scored_truth(&scene);
    let errors = |s: &[Sphere]| -> (usize, f64) {
        let m: Vec<f64> = match_spheres(s, &truth)
            .0
            .iter()
            .filter(|m| m.fruit.is_some())
            .map(|m| m.radius_error.abs())
            .collect();
        (m.len(), m.iter().sum::<f64>() / m.len().max(1) as f64)
    };
    let ((nw, ew), (nwo, ewo)) = (errors(&centres(&w)), errors(&centres(&wo)));
    eprintln!(
        "mean |radius error|: {:.2} mm on {nwo} apples without the scan prior, {:.2} mm on {nw} with it",
        ewo * 1e3,
        ew * 1e3
    );
    assert!(
        nw >= 10 && nwo >= 10,
        "too few apples matched ({nw}, {nwo})"
    );
    assert!(
        ew < 0.9 * ewo,
        "the scan prior did not lower the radius error ({:.2} -> {:.2} mm)",
        ewo * 1e3,
        ew * 1e3
    );
}

/// The opt-in shape fit (`--shape-fit`: every fruit refitted with an apple-shaped surface, its
/// axis searched) places the apples of a tree closer to their true centres than the default
/// spheroid, on a view none of its settings were chosen on, and finds the same apples.
#[test]
fn fruits_model_shape_fit_lowers_the_position_error() {
    let Some(model) = common::default_model() else {
        return;
    };
    let scene = generate(&OrchardParams::from_seed(3001)).unwrap();
    // Against the default path without its calibration (which the shape fit replaces).
    let (default, shaped) = with_and_without(&scene, &model, "--shape-fit", &["--no-calibration"]);
    let truth = scored_truth(&scene);
    let (md, _) = match_spheres(&centres(&default), &truth);
    let (ms, _) = match_spheres(&centres(&shaped), &truth);
    let found = |m: &[pomona::fruit::AppleMatch]| m.iter().filter(|a| a.fruit.is_some()).count();
    // Mean position error over the apples both runs found.
    let common: Vec<(f64, f64)> = md
        .iter()
        .zip(&ms)
        .filter(|(d, s)| d.fruit.is_some() && s.fruit.is_some())
        .map(|(d, s)| (d.position_error, s.position_error))
        .collect();
    let n = common.len().max(1) as f64;
    let ed = common.iter().map(|c| c.0).sum::<f64>() / n;
    let es = common.iter().map(|c| c.1).sum::<f64>() / n;
    eprintln!(
        "found {} by default, {} with --shape-fit; mean position error on the {} both found: \
         {:.2} -> {:.2} mm",
        found(&md),
        found(&ms),
        common.len(),
        ed * 1e3,
        es * 1e3
    );
    assert!(
        common.len() >= 10,
        "too few apples matched ({})",
        common.len()
    );
    assert!(
        found(&ms) + 1 >= found(&md),
        "the shape fit lost apples ({} -> {})",
        found(&md),
        found(&ms)
    );
    assert!(
        es < ed,
        "the shape fit did not lower the position error ({:.2} -> {:.2} mm)",
        ed * 1e3,
        es * 1e3
    );
}

/// The calibration (on by default, `pipeline::fruit_calibration`, fitted on calibration seeds
/// 20000 and up) places the apples of a tree closer to their true centres than without it
/// (`--no-calibration`), on a view it was not fitted on, and finds the same apples; a
/// calibration file of another version is refused with an error naming it.
#[test]
fn fruits_model_calibration_lowers_the_position_error() {
    let Some(model) = common::default_model() else {
        return;
    };
    let scene = generate(&OrchardParams::from_seed(3001)).unwrap();
    let (cal, raw) = with_and_without(&scene, &model, "--no-calibration", &[]);
    let truth = scored_truth(&scene);
    let (mc, _) = match_spheres(&centres(&cal), &truth);
    let (mr, _) = match_spheres(&centres(&raw), &truth);
    let common: Vec<(f64, f64)> = mc
        .iter()
        .zip(&mr)
        .filter(|(c, r)| c.fruit.is_some() && r.fruit.is_some())
        .map(|(c, r)| (c.position_error, r.position_error))
        .collect();
    let n = common.len().max(1) as f64;
    let ec = common.iter().map(|c| c.0).sum::<f64>() / n;
    let er = common.iter().map(|c| c.1).sum::<f64>() / n;
    let found = |m: &[pomona::fruit::AppleMatch]| m.iter().filter(|a| a.fruit.is_some()).count();
    eprintln!(
        "found {} calibrated, {} without; mean position error on the {} both found: {:.2} -> \
         {:.2} mm",
        found(&mc),
        found(&mr),
        common.len(),
        er * 1e3,
        ec * 1e3
    );
    assert!(
        common.len() >= 10,
        "too few apples matched ({})",
        common.len()
    );
    assert_eq!(
        found(&mc),
        found(&mr),
        "the calibration changed the apples found"
    );
    assert_eq!(
        cal["fruits"].as_array().map(Vec::len),
        raw["fruits"].as_array().map(Vec::len)
    );
    assert!(
        ec < er,
        "the calibration did not lower the position error ({:.2} -> {:.2} mm)",
        er * 1e3,
        ec * 1e3
    );
    // The shipped file given explicitly gives the default's report; another version is refused.
    let dir = tempfile::tempdir().unwrap();
    let scan = dir.path().join("scan.ply");
    pomona::io::write_cloud(&scan, &scene.cloud).unwrap();
    let shipped =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/fruit_calibration.json");
    let out = dir.path().join("explicit.json");
    let shipped_arg = shipped.to_string_lossy().into_owned();
    assert!(
        fruits_model(&scan, &model, &out, &["--calibration", &shipped_arg])
            .status
            .success()
    );
    let explicit: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(explicit["fruits"], cal["fruits"]);
    let text = std::fs::read_to_string(&shipped).unwrap();
    let bad = dir.path().join("v2.json");
    std::fs::write(&bad, text.replacen("\"version\": 1", "\"version\": 2", 1)).unwrap();
    let bad_arg = bad.to_string_lossy().into_owned();
    let o = fruits_model(
        &scan,
        &model,
        &dir.path().join("x.json"),
        &["--calibration", &bad_arg],
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("v2.json") && err.contains("version 2"),
        "{err}"
    );
}

/// Every real cloud of ../shared/data/real that the readers accept: `pomona fruits` with the
/// default model (recall pass on) finishes and writes its JSON, whatever the cloud holds.
#[test]
fn fruits_model_every_real_cloud() {
    let Some(shared) = common::shared_dir("fruits_model_every_real_cloud") else {
        return;
    };
    let Some(model) = common::default_model() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("fruits.json");
    let mut ran = 0;
    for (f, points) in &common::real_clouds(&shared) {
        let o = fruits_model(f, &model, &out, &[]);
        assert!(o.status.success(), "{}: pomona fruits failed", f.display());
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert_eq!(v["points"].as_u64().unwrap() as usize, *points);
        assert!(v["fruits"].is_array());
        ran += 1;
    }
    assert!(ran > 10, "only {ran} real clouds ran");
}

/// `pomona fruits SCAN --method color-threshold -o OUT [extra…]`, run to completion; stdout
/// and stderr are echoed so a failure shows what the binary said.
fn fruits_color(scan: &Path, out: &Path, extra: &[&std::ffi::OsStr]) -> Output {
    fruits(
        scan,
        &["--method".as_ref(), "color-threshold".as_ref()],
        out,
        extra,
    )
}

#[test]
fn fruits_color_threshold_json_csv_and_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = OrchardParams::from_seed(21);
    p.view.distance = Some(1.1);
    p.view.lighting = Some(Lighting::FrontLit);
    let scene = generate(&p).unwrap();
    let scan = dir.path().join("scan.ply");
    pomona::io::write_cloud(&scan, &scene.cloud).unwrap();
    let json = dir.path().join("fruits.json");
    let mesh = dir.path().join("spheres.ply");
    let out = fruits_color(&scan, &json, &["--mesh".as_ref(), mesh.as_os_str()]);
    assert!(out.status.success());
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let fruits = v["fruits"].as_array().unwrap();
    assert!(!fruits.is_empty(), "no fruits in a front-lit view");
    for f in fruits {
        let r = f["radius"].as_f64().unwrap();
        assert!((0.025..=0.060).contains(&r), "radius {r}");
        assert!((f["diameter"].as_f64().unwrap() - 2.0 * r).abs() < 1e-12);
        let vf = f["visible_fraction"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&vf));
        assert_eq!(f["blocked"].as_bool().unwrap(), vf < 0.5);
        assert_eq!(f["blocked_by"], "visible-fraction");
    }
    let m = pomona::io::read_mesh(&mesh).unwrap();
    assert_eq!(m.vertices.len(), fruits.len() * 13 * 24);

    let csv = dir.path().join("fruits.csv");
    let out = fruits_color(&scan, &csv, &[]);
    assert!(out.status.success());
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.starts_with("id,center_x,center_y,center_z,radius,diameter,inliers,rms"));
    assert_eq!(text.lines().count(), fruits.len() + 1);

    // `--whole-fruit-radius` adds each fruit's whole best-fit sphere radius (JSON and CSV),
    // within `WholeFruitParams::max_change` (10 %) of its sphere's; without it there is none.
    assert!(
        fruits
            .iter()
            .all(|f| f.get("whole_sphere_radius").is_none())
    );
    let whole = dir.path().join("whole.json");
    let out = fruits_color(&scan, &whole, &["--whole-fruit-radius".as_ref()]);
    assert!(out.status.success());
    let w: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&whole).unwrap()).unwrap();
    let wf = w["fruits"].as_array().unwrap();
    assert_eq!(wf.len(), fruits.len());
    for f in wf {
        let r = f["radius"].as_f64().unwrap();
        let rw = f["whole_sphere_radius"].as_f64().unwrap();
        assert!(
            (rw - r).abs() <= 0.1 * r + 1e-12,
            "whole {rw} vs sphere {r}"
        );
    }
    let wcsv = dir.path().join("whole.csv");
    let out = fruits_color(&scan, &wcsv, &["--whole-fruit-radius".as_ref()]);
    assert!(out.status.success());
    let text = std::fs::read_to_string(&wcsv).unwrap();
    assert!(
        text.lines()
            .next()
            .unwrap()
            .ends_with(",blocked_by,whole_sphere_radius")
    );
    assert!(text.lines().skip(1).all(|l| l.split(',').count() == 12));

    let bad = dir.path().join("fruits.txt");
    let out = fruits_color(&scan, &bad, &[]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains(".json or .csv"));
    assert!(!bad.exists());
}
