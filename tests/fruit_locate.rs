//! Fruit location end to end on one synthetic orchard view (issue 7): spheres fitted to the
//! ground-truth apple points and to the colour-threshold fruit points, matched to the true
//! apples; the visible-fraction estimate against the ray-cast truth; and the YCB apple/orange
//! partial views (shared-gated) against the mesh's least-squares sphere.

mod common;

use pomona::Class;
use pomona::fruit::{
    FruitShape, LocateParams, Sphere, TemplateParams, cluster_points, color_fruit_points,
    locate_fruits, match_spheres,
};
use pomona::segment::ColorThresholdParams;
use pomona::synth::kinect::Lighting;
use pomona::synth::{OrchardParams, generate};
use std::collections::BTreeMap;

fn scene(seed: u64, distance: f64, lighting: Lighting) -> pomona::synth::OrchardScene {
    let mut p = OrchardParams::from_seed(seed);
    p.view.distance = Some(distance);
    p.view.lighting = Some(lighting);
    generate(&p).expect("synthetic scene")
}

fn scored_truth(s: &pomona::synth::OrchardScene) -> Vec<(Sphere, f64)> {
    s.truth
        .apples
        .iter()
        .filter(|a| a.points_kept >= 30 && a.visible_fraction >= 0.1)
        .map(|a| {
            (
                Sphere {
                    center: a.centre,
                    radius: a.radius,
                },
                a.visible_fraction,
            )
        })
        .collect()
}

/// The ground-truth apple points of `cloud`, by instance.
fn apple_instances(cloud: &pomona::cloud::PointCloud) -> BTreeMap<i32, Vec<usize>> {
    let labels = cloud.labels.as_ref().unwrap();
    let inst = cloud.instances.as_ref().unwrap();
    let mut by: BTreeMap<i32, Vec<usize>> = BTreeMap::new();
    for i in 0..cloud.len() {
        if labels[i] == Class::Apple.id() && inst[i] >= 0 {
            by.entry(inst[i]).or_default().push(i);
        }
    }
    by
}

/// Ground-truth apple points, one cluster per instance, at 1.0 m front-lit: nearly every apple
/// is found, and the errors stay within what the fitting floor measured on the benchmark
/// (median position < 6 mm, median |radius error| < 4 mm), and the visible fraction estimate
/// tracks the truth (mean absolute error < 0.2).
#[test]
fn truth_segments_give_located_apples() {
    let s = scene(11, 1.0, Lighting::FrontLit);
    let cloud = &s.cloud;
    let by = apple_instances(cloud);
    let params = LocateParams::default();
    let clusters: Vec<Vec<usize>> = by.into_values().filter(|c| c.len() >= 20).collect();
    let fruits = locate_fruits(&cloud.positions, &clusters, [0.0; 3], &params).unwrap();
    let truth = scored_truth(&s);
    let spheres: Vec<Sphere> = fruits.iter().map(|f| f.sphere).collect();
    let t: Vec<Sphere> = truth.iter().map(|x| x.0).collect();
    let (m, _fp) = match_spheres(&spheres, &t);
    let found: Vec<_> = m.iter().filter(|x| x.fruit.is_some()).collect();
    let rate = found.len() as f64 / t.len() as f64;
    let mut pos: Vec<f64> = found.iter().map(|x| x.position_error * 1e3).collect();
    let mut rad: Vec<f64> = found.iter().map(|x| x.radius_error.abs() * 1e3).collect();
    pos.sort_by(f64::total_cmp);
    rad.sort_by(f64::total_cmp);
    let vis_err: f64 = m
        .iter()
        .zip(&truth)
        .filter_map(|(x, (_, vf))| x.fruit.map(|f| (fruits[f].visible_fraction - vf).abs()))
        .sum::<f64>()
        / found.len() as f64;
    eprintln!(
        "{} scored apples, found {:.1} %, median position {:.2} mm, median |Δr| {:.2} mm, mean |Δvisible| {:.3}",
        t.len(),
        rate * 100.0,
        pos[pos.len() / 2],
        rad[rad.len() / 2],
        vis_err
    );
    assert!(t.len() >= 20, "only {} scored apples", t.len());
    assert!(rate >= 0.95, "recognition {rate}");
    assert!(pos[pos.len() / 2] < 6.0);
    assert!(rad[rad.len() / 2] < 4.0);
    assert!(vis_err < 0.2, "visible fraction error {vis_err}");
}

/// The template path (`LocateParams::template`, the Fuji shape) told each apple's true axis
/// (a tight prior about it) beats the default spheroid on the ground-truth apple points of a
/// 1.6 m view, on the mean position error of the apples both find: the template's shape and
/// axis handling work inside `locate_fruits`. This is a check of the fit, not an estimator
/// (the axis is the truth's; no cue gives it that well, see `experiments/fruits`' breakdown).
/// Measured when written (seed 21, 93 apples): spheroid 3.16 mm, template 1.96 mm.
#[test]
fn template_on_the_true_axis_beats_the_spheroid() {
    let s = scene(21, 1.6, Lighting::FrontLit);
    let cloud = &s.cloud;
    let by = apple_instances(cloud);
    let rot = &s.truth.sensor.pose.rotation;
    let (mut sum_default, mut sum_template, mut n) = (0.0, 0.0, 0usize);
    for a in &s.truth.apples {
        let Some(idx) = by.get(&a.instance) else {
            continue;
        };
        if a.points_kept < 30 || a.visible_fraction < 0.1 || idx.len() < 30 {
            continue;
        }
        let wa = s.apples[a.instance as usize].axis;
        let axis = [0, 1, 2].map(|k| rot[k][0] * wa[0] + rot[k][1] * wa[1] + rot[k][2] * wa[2]);
        let spheroid = LocateParams::default();
        let template = LocateParams {
            template: Some(TemplateParams {
                shape: FruitShape::fuji(),
                up: axis,
                axis_prior: Some(0.02),
                ..TemplateParams::default()
            }),
            ..spheroid
        };
        let truth = Sphere {
            center: a.centre,
            radius: a.radius,
        };
        let err = |p: &LocateParams| {
            let f =
                locate_fruits(&cloud.positions, std::slice::from_ref(idx), [0.0; 3], p).unwrap();
            f.iter()
                .max_by_key(|f| f.inliers.len())
                .map(|f| f.sphere.center_distance(&truth))
                .filter(|&d| d < 0.5 * truth.radius)
        };
        if let (Some(d), Some(t)) = (err(&spheroid), err(&template)) {
            sum_default += d * 1e3;
            sum_template += t * 1e3;
            n += 1;
        }
    }
    let (d, t) = (
        sum_default / n.max(1) as f64,
        sum_template / n.max(1) as f64,
    );
    eprintln!("{n} apples: mean position spheroid {d:.2} mm, template on the true axis {t:.2} mm");
    assert!(n >= 15, "only {n} apples");
    assert!(
        t < d - MARGIN_MM,
        "template {t:.2} mm vs spheroid {d:.2} mm"
    );
}

/// How much lower the template's mean position error must be than the spheroid's in
/// [`template_on_the_true_axis_beats_the_spheroid`] (mm): half the gap measured when the test
/// was written.
const MARGIN_MM: f64 = 0.6;

/// The colour-threshold path runs on a whole scan and finds most apples of a front-lit view.
#[test]
fn color_threshold_path_finds_apples() {
    let s = scene(12, 1.2, Lighting::FrontLit);
    let params = LocateParams::default();
    let (rows, thr) = color_fruit_points(&s.cloud, &ColorThresholdParams::default()).unwrap();
    let clusters = cluster_points(&s.cloud.positions, &rows, &params.clusters).unwrap();
    let fruits = locate_fruits(&s.cloud.positions, &clusters, [0.0; 3], &params).unwrap();
    let t: Vec<Sphere> = scored_truth(&s).iter().map(|x| x.0).collect();
    let spheres: Vec<Sphere> = fruits.iter().map(|f| f.sphere).collect();
    let (m, fp) = match_spheres(&spheres, &t);
    let found = m.iter().filter(|x| x.fruit.is_some()).count();
    eprintln!(
        "R−G threshold {thr}: {} fruit points, {} clusters, {} spheres, {found}/{} apples, {fp} false positives",
        rows.len(),
        clusters.len(),
        fruits.len(),
        t.len()
    );
    assert!(!fruits.is_empty());
    assert!(found > 0);
}

/// One YCB partial view (../shared/oracles/c_ycb): its cloud, camera centre, mean range and
/// the mesh's area-weighted least-squares sphere radius.
struct YcbView {
    name: String,
    fruit: &'static str,
    view: usize,
    cloud: pomona::cloud::PointCloud,
    viewpoint: [f64; 3],
    range: f64,
    mesh_radius: f64,
}

/// The 12 YCB partial views: apple, orange × 3 views × 2 noise levels.
fn ycb_views(shared: &std::path::Path) -> Vec<YcbView> {
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(shared.join("oracles/c_ycb/meta.json")).unwrap(),
    )
    .unwrap();
    let mut out = Vec::new();
    for fruit in ["apple", "orange"] {
        let dir = shared.join("oracles/c_ycb").join(fruit);
        let gt: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("mesh_gt.json")).unwrap())
                .unwrap();
        let mesh_radius = gt["lsq_sphere_area_weighted"]["geometric"]["radius"]
            .as_f64()
            .unwrap();
        for view in 0..3 {
            for noise in 1..=2 {
                let path = dir.join(format!("view{view}_noise{noise}mm.ply"));
                let cloud = pomona::io::read_cloud(&path).unwrap();
                let cam = &meta["fruits"][fruit]["views"][format!("view{view}")]["camera"];
                let viewpoint = [0, 1, 2].map(|k| cam[k].as_f64().unwrap());
                let np = cloud.len().max(1) as f64;
                let range = (0..3)
                    .map(|k| {
                        let m = cloud.positions.iter().map(|p| p[k]).sum::<f64>() / np;
                        (m - viewpoint[k]).powi(2)
                    })
                    .sum::<f64>()
                    .sqrt();
                out.push(YcbView {
                    name: format!("{fruit} view{view} noise{noise}mm"),
                    fruit,
                    view,
                    cloud,
                    viewpoint,
                    range,
                    mesh_radius,
                });
            }
        }
    }
    out
}

/// The located fruit with the most inliers on a YCB view, fitted as a sphere (the reference is
/// the mesh's best-fit sphere, not the apple spheroid). These views carry isotropic N(0, σ)
/// noise (oracles/c_ycb/meta.json), not a depth sensor's, so the ray-weighted refit's noise
/// model is set accordingly: with no growth with range (σ_d = 1), the lateral σ_l = ratio·ρ
/// equals σ_d at the view's range ρ when ratio = 1/ρ (ρ varies by ±10 % across the fruit).
/// `reject_inside` is the one-sided rejection bound for points inside the sphere.
fn ycb_fit(v: &YcbView, reject_inside: f64) -> pomona::fruit::LocatedFruit {
    ycb_fit_with(v, reject_inside, None)
}

/// [`ycb_fit`] with an optional size prior.
fn ycb_fit_with(
    v: &YcbView,
    reject_inside: f64,
    size_prior: Option<pomona::fruit::SizePrior>,
) -> pomona::fruit::LocatedFruit {
    let all: Vec<usize> = (0..v.cloud.len()).collect();
    let params = LocateParams {
        size_prior,
        ray_fit: Some(pomona::fruit::RayNoiseParams {
            depth_exponent: 0.0,
            lateral_ratio: 1.0 / v.range,
            reject_inside,
            ..Default::default()
        }),
        spheroid: None,
        ..LocateParams::default()
    };
    let fruits = locate_fruits(&v.cloud.positions, &[all], v.viewpoint, &params).unwrap();
    fruits
        .into_iter()
        .max_by_key(|f| f.inliers.len())
        .expect("a fruit")
}

/// Shared-gated: on the 12 YCB partial views (apple, orange × 3 views × 2 noise levels), the
/// located fruit's radius against the mesh's area-weighted least-squares sphere. Issue 7 asks
/// for 1 mm; the test prints every view and asserts the bar the measurement supports (see the
/// report), so a regression fails.
#[test]
fn ycb_partial_views_radius_vs_mesh_sphere() {
    let Some(shared) = common::shared_dir("ycb_partial_views_radius_vs_mesh_sphere") else {
        return;
    };
    let views = ycb_views(&shared);
    let default_inside = pomona::fruit::RayNoiseParams::default().reject_inside;
    let mut worst: f64 = 0.0;
    let mut within_1mm = 0;
    for v in &views {
        let best = ycb_fit(v, default_inside);
        let dr = (best.sphere.radius - v.mesh_radius) * 1e3;
        eprintln!(
            "{}: r {:.2} mm vs mesh {:.2} mm: {dr:+.2} mm ({} inliers)",
            v.name,
            best.sphere.radius * 1e3,
            v.mesh_radius * 1e3,
            best.inliers.len()
        );
        worst = worst.max(dr.abs());
        within_1mm += usize::from(dr.abs() <= 1.0);
    }
    eprintln!(
        "{within_1mm}/{} views within 1 mm; worst {worst:.2} mm",
        views.len()
    );
    assert_eq!(views.len(), 12);
    assert!(worst <= 2.5, "worst radius error {worst} mm");
}

/// Shared-gated: the same 12 YCB views with the Fuji size prior (85.5 ± 4.0 mm caliper), a
/// prior for the wrong fruit: the YCB apple's best-fit sphere is about 75 mm across and the
/// orange's about 70 mm, 2.6–4 prior sd below the Fuji mean. The views hold hundreds of
/// points with 1–2 mm noise, and the data outweigh the prior: measured, every radius moves by
/// at most 0.01 mm (8/12 views within 1 mm and worst 1.85 mm, against 1.84 mm without). The
/// test prints every view and bounds the harm at 0.1 mm per view.
#[test]
fn ycb_partial_views_with_a_wrong_size_prior() {
    let Some(shared) = common::shared_dir("ycb_partial_views_with_a_wrong_size_prior") else {
        return;
    };
    let views = ycb_views(&shared);
    let inside = pomona::fruit::RayNoiseParams::default().reject_inside;
    let fuji = Some(pomona::fruit::SizePrior::fuji());
    let (mut worst_off, mut worst_on, mut within) = (0.0f64, 0.0f64, 0);
    for v in &views {
        let off = ycb_fit_with(v, inside, None).sphere.radius;
        let on = ycb_fit_with(v, inside, fuji).sphere.radius;
        let (d_off, d_on) = ((off - v.mesh_radius) * 1e3, (on - v.mesh_radius) * 1e3);
        eprintln!(
            "{}: without prior {d_off:+.2} mm, with the Fuji prior {d_on:+.2} mm (shift {:+.2} mm)",
            v.name,
            d_on - d_off
        );
        worst_off = worst_off.max(d_off.abs());
        worst_on = worst_on.max(d_on.abs());
        within += usize::from(d_on.abs() <= 1.0);
        let shift = (on - off) * 1e3;
        assert!(
            shift.abs() < 0.1,
            "{}: the Fuji prior moved the radius by {shift:+.2} mm",
            v.name
        );
    }
    eprintln!(
        "Fuji prior: {within}/{} views within 1 mm; worst {worst_on:.2} mm (without: {worst_off:.2} mm)",
        views.len()
    );
    assert_eq!(views.len(), 12);
    assert!(
        worst_on <= worst_off + 0.1,
        "worst {worst_on} mm with the prior vs {worst_off} mm"
    );
}

/// Shared-gated measurement (`--ignored --nocapture`): the YCB radius errors of
/// [`ycb_partial_views_radius_vs_mesh_sphere`] with the one-sided rejection of points inside
/// the sphere at 3.5 (symmetric, the default), 2.5 and 2.0 σ̂.
#[test]
#[ignore]
fn ycb_radius_vs_reject_inside() {
    let Some(shared) = common::shared_dir("ycb_radius_vs_reject_inside") else {
        return;
    };
    let views = ycb_views(&shared);
    for inside in [3.5, 2.5, 2.0] {
        let mut line = String::new();
        let (mut worst, mut ok) = (0.0f64, 0);
        for v in &views {
            let b = ycb_fit(v, inside);
            let dr = (b.sphere.radius - v.mesh_radius) * 1e3;
            worst = worst.max(dr.abs());
            ok += usize::from(dr.abs() <= 1.0);
            line += &format!(" {dr:+.2}");
        }
        eprintln!("reject inside {inside}: {ok}/12 within 1 mm, worst {worst:.2} mm |{line}");
    }
}

/// Shared-gated: why the YCB apple's side views miss issue 7's 1 mm (item 5), and that our fit
/// is not the reason. For each of the 12 views, the least-squares sphere of the *exact* visible
/// surface (the oracle's noise-free samples `full_sample.ply` at `view*_visible_idx.npy`, the
/// points the noisy views were made from) is the best any sphere fit to that view can do; its
/// radius minus the whole mesh's best-fit radius is the view's own gap, which no estimator of a
/// sphere from those points removes. Measured: apple views 0 and 1 (side views) +1.58 and +1.63 mm
/// (scipy gives the same); every other view within 0.9 mm. The test asserts that our fit on the
/// noisy view comes within 0.35 mm of that exact visible sphere (so the miss is the data's), and
/// prints both.
#[test]
fn ycb_partial_views_match_the_visible_surface() {
    let Some(shared) = common::shared_dir("ycb_partial_views_match_the_visible_surface") else {
        return;
    };
    let views = ycb_views(&shared);
    let default_inside = pomona::fruit::RayNoiseParams::default().reject_inside;
    let mut worst_vs_visible: f64 = 0.0;
    for v in &views {
        let dir = shared.join("oracles/c_ycb").join(v.fruit);
        let full = pomona::io::read_cloud(&dir.join("full_sample.ply")).unwrap();
        let (idx, _) = common::npy_i64(&dir.join(format!("view{}_visible_idx.npy", v.view)));
        let idx: Vec<usize> = idx.into_iter().map(|i| i as usize).collect();
        let start = pomona::fruit::fit_algebraic(&full.positions, &idx).expect("a start");
        let exact = pomona::fruit::fit_geometric(
            &full.positions,
            &idx,
            &start,
            &pomona::fruit::LmParams::default(),
        )
        .expect("a least-squares sphere")
        .sphere;
        let ours = ycb_fit(v, default_inside).sphere;
        let gap = (exact.radius - v.mesh_radius) * 1e3;
        let vs_visible = (ours.radius - exact.radius) * 1e3;
        eprintln!(
            "{}: exact visible surface's sphere {gap:+.2} mm from the mesh's; ours {:+.2} mm from \
             the mesh's, {vs_visible:+.2} mm from the visible surface's",
            v.name,
            (ours.radius - v.mesh_radius) * 1e3
        );
        worst_vs_visible = worst_vs_visible.max(vs_visible.abs());
    }
    eprintln!("worst |ours − exact visible sphere| {worst_vs_visible:.2} mm");
    assert_eq!(views.len(), 12);
    assert!(
        worst_vs_visible <= 0.35,
        "a fit {worst_vs_visible:.2} mm from the exact visible surface's sphere"
    );
}

/// Shared-gated: issue 7's YCB check (item 5) with the whole fruit's best-fit sphere radius
/// (`fruit::whole_fruit`) in place of the sphere fit's. Each view is fitted as in
/// [`ycb_partial_views_radius_vs_mesh_sphere`]; then, from the fit's inliers, its viewpoint and
/// "up" = +z of the mesh frame (the oracle's objects stand stem up in it; a robot has gravity),
/// `whole_fruit_radius` revolves the view's horizontal bands about a vertical axis when the view
/// is within 20° of the horizon (views 0 and 1) and keeps the sphere's radius otherwise (view 2,
/// 53° above). Its settings were chosen on the synthetic generator's apples only (see the
/// module); these views were run once with them. The test prints every view before → after and
/// asserts what was measured: every view within issue 7's 1 mm and the worst within 0.75 mm
/// (measured: 0.50 mm; the sphere fit alone: 8/12, worst 1.85 mm), the side views by the
/// revolved profile and view 2 by the sphere.
#[test]
fn ycb_whole_fruit_radius_vs_mesh_sphere() {
    use pomona::fruit::whole_fruit::{WholeFruitMethod, WholeFruitParams, whole_fruit_radius};
    let Some(shared) = common::shared_dir("ycb_whole_fruit_radius_vs_mesh_sphere") else {
        return;
    };
    let views = ycb_views(&shared);
    let inside = pomona::fruit::RayNoiseParams::default().reject_inside;
    let params = WholeFruitParams::default();
    let (mut worst_before, mut worst_after, mut within) = (0.0f64, 0.0f64, 0);
    for v in &views {
        let fit = ycb_fit(v, inside);
        let w = whole_fruit_radius(
            &v.cloud.positions,
            &fit.inliers,
            &fit.sphere,
            v.viewpoint,
            [0.0, 0.0, 1.0],
            &params,
        )
        .expect("a whole-fruit radius");
        let before = (fit.sphere.radius - v.mesh_radius) * 1e3;
        let after = (w.radius - v.mesh_radius) * 1e3;
        eprintln!(
            "{}: sphere {before:+.2} mm → whole fruit {after:+.2} mm ({:?}, elevation {:+.1}°, {} bands)",
            v.name,
            w.method,
            w.elevation.to_degrees(),
            w.bands
        );
        worst_before = worst_before.max(before.abs());
        worst_after = worst_after.max(after.abs());
        within += usize::from(after.abs() <= 1.0);
        let expected = if v.view == 2 {
            WholeFruitMethod::Sphere
        } else {
            WholeFruitMethod::Revolved
        };
        assert_eq!(w.method, expected, "{}", v.name);
    }
    eprintln!(
        "whole-fruit radius: {within}/{} views within 1 mm, worst {worst_after:.2} mm (sphere fit: worst {worst_before:.2} mm)",
        views.len()
    );
    assert_eq!(views.len(), 12);
    assert_eq!(within, 12, "worst {worst_after:.2} mm");
    assert!(
        worst_after <= WHOLE_FRUIT_WORST_MM,
        "worst {worst_after:.2} mm"
    );
}

/// The bar on [`ycb_whole_fruit_radius_vs_mesh_sphere`]'s worst view (mm): 0.50 mm measured
/// when the test was written, plus half the sphere fit's 0.5 mm spread between noise levels.
const WHOLE_FRUIT_WORST_MM: f64 = 0.75;
