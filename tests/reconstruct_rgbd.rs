//! RGB-D turntable path (issue 8 items 2 and 5): synthetic turntable scans with exact ground
//! truth → registration → Poisson, judged by the Chamfer distance to the true mesh and the volume
//! error. Default tests use the parametric fruit with fewer frames; the YCB apple and orange
//! (../shared/data/real/ycb) are shared-gated. The accuracy tests scan two passes (the fruit
//! flipped for the second, as `synth turntable` does by default) and also judge the first pass
//! alone.

mod common;

use pomona::reconstruct::metrics::{mesh_distances, mesh_stats};
use pomona::reconstruct::rgbd::{
    RgbdFrame, RgbdParams, RgbdReconstruction, reconstruct_rgbd, reconstruct_rgbd_passes,
    scan_passes,
};
use pomona::reconstruct::silhouette::KeyParams;
use pomona::registration::{Transform, compose, rotation_angle_deg, transform_point};
use pomona::synth::turntable::{
    FruitKind, FruitModel, Intrinsics, MeshResolution, TurntableParams, TurntableScan,
    parametric_fruit, read_fruit_obj, synthesize, world_to_camera,
};
use std::sync::OnceLock;
use std::time::Instant;

/// A scan whose RGB camera renders a tiny image (only the RGB-D frames are used here), with
/// the second (flipped) RGB-D pass when `flip`.
fn scan(fruit: &FruitModel, views: usize, seed: u64, flip: bool) -> TurntableScan {
    let mut params = TurntableParams {
        seed,
        views,
        step_deg: 360.0 / views as f64,
        ..TurntableParams::default()
    };
    if !flip {
        params.flip = None;
    }
    params.rgb.intrinsics = Intrinsics::centred(16, 12, 20.0);
    synthesize(fruit, &params).unwrap()
}

/// The scan's RGB-D frames per pass, each with its silhouette keyed from the frame's colour
/// image, and the turntable angles of every third frame off by 0, 1 or 2 × `angle_error_deg`.
fn frames(scan: &TurntableScan, angle_error_deg: f64) -> (Vec<Vec<RgbdFrame>>, Transform) {
    let mut passes = scan_passes(scan, &KeyParams::default()).unwrap();
    for pass in &mut passes {
        for (k, f) in pass.iter_mut().enumerate() {
            f.angle_deg = f.angle_deg.map(|a| a + angle_error_deg * (k % 3) as f64);
        }
    }
    (passes, world_to_camera(&scan.params.rgbd))
}

/// The YCB fruit `name` (../shared/data/real/ycb/NAME/textured.obj) with its texture.
fn ycb(shared: &std::path::Path, name: &str) -> FruitModel {
    let obj = shared.join("data/real/ycb").join(name).join("textured.obj");
    read_fruit_obj(&obj).unwrap()
}

#[allow(dead_code)]
struct Figures {
    chamfer_mm: f64,
    volume_err_pct: f64,
    area_err_pct: f64,
    euler: i64,
    secs: f64,
    /// Inter-pass registration error against the true flip: rotation (°), tilt of the
    /// registered stalk–calyx axis (°), translation of the fruit's centre (mm).
    flip_err: Option<(f64, f64, f64)>,
}

/// The registered flip against the truth: E = T_reg·F should be the identity (F: the true
/// placement, object → pass-2 frame). Rotation angle of E (°), the angle E turns the object's
/// z axis by (°; the yaw about it is not in this one) and how far E moves the centre of the
/// true mesh's bounding box (mm).
fn flip_error(scan: &TurntableScan, rec: &RgbdReconstruction) -> Option<(f64, f64, f64)> {
    let (f, ip) = (scan.flip.as_ref()?, rec.inter_pass.first()?);
    let e = compose(&ip.transformation, &f.placement_truth);
    let (lo, hi) = scan.fruit.mesh.vertices.iter().fold(
        ([f64::MAX; 3], [f64::MIN; 3]),
        |(mut lo, mut hi), p| {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
            (lo, hi)
        },
    );
    let c = [0, 1, 2].map(|a| (lo[a] + hi[a]) / 2.0);
    let m = transform_point(&e, &c);
    let d = ((m[0] - c[0]).powi(2) + (m[1] - c[1]).powi(2) + (m[2] - c[2]).powi(2)).sqrt();
    Some((
        rotation_angle_deg(&e, &pomona::registration::IDENTITY),
        e[2][2].clamp(-1.0, 1.0).acos().to_degrees(),
        d * 1e3,
    ))
}

fn judge(name: &str, scan: &TurntableScan, rec: &RgbdReconstruction, secs: f64) -> Figures {
    let st = mesh_stats(&rec.mesh);
    let d = mesh_distances(&rec.mesh, &scan.fruit.mesh, 100_000, 7).unwrap();
    let verr = 100.0 * (st.volume - scan.volume) / scan.volume;
    let true_area = mesh_stats(&scan.fruit.mesh).area;
    let aerr = 100.0 * (st.area - true_area) / true_area;
    let ransac = rec.pairs.iter().filter(|p| p.used_ransac).count();
    let flip_err = flip_error(scan, rec);
    let inter = rec
        .inter_pass
        .iter()
        .map(|ip| {
            format!(
                "; pass {} onto pass 1: fitness {:.3} at 3v ({:.3} fine), rmse {:.3} mm, free-space violation {:?}, candidates (fitness, violation) {:?}, {:.2} s{}",
                ip.pass + 1,
                ip.coarse_fitness,
                ip.fitness,
                ip.inlier_rmse * 1e3,
                ip.violation,
                ip.candidates
                    .iter()
                    .map(|c| ((c.fitness * 1e3).round() / 1e3, c.violation.map(|v| (v * 1e4).round() / 1e4)))
                    .collect::<Vec<_>>(),
                ip.seconds,
                flip_err
                    .map(|(r, a, t)| {
                        format!(", error vs the true flip {r:.3}° (axis {a:.3}°) / {t:.3} mm")
                    })
                    .unwrap_or_default()
            )
        })
        .collect::<String>();
    println!(
        "{name}: {} frames ({:?} per pass), {:.2} s (frames {:.2}, registration {:.2}, merge {:.2}, hull {:.2}, Poisson {:.2}); merged {} points, hull {}; mesh {} v {} f watertight {} χ = {}; area {:.3} cm² vs {:.3} ({aerr:+.2} %); volume {:.3} cm³ vs {:.3} ({verr:+.3} %); Chamfer-L1 {:.4} mm (rec→gt {:.4}, gt→rec {:.4}), Hausdorff {:.3} mm, HD95 {:.3} mm; loop error {:?}; RANSAC kept on {ransac} pairs{inter}",
        rec.poses.len(),
        rec.pass_frames,
        secs,
        rec.timings[0],
        rec.timings[1],
        rec.timings[2],
        rec.timings[3],
        rec.timings[4],
        rec.merged.len(),
        rec.hull
            .as_ref()
            .map(|h| format!(
                "{:.3} cm³ ({:+.3} % vs truth), {} of {} vertices added",
                h.hull_volume * 1e6,
                100.0 * (h.hull_volume - scan.volume) / scan.volume,
                h.added,
                h.hull_vertices
            ))
            .unwrap_or_else(|| "off".into()),
        st.vertices,
        st.faces,
        st.watertight,
        st.euler,
        st.area * 1e4,
        true_area * 1e4,
        st.volume * 1e6,
        scan.volume * 1e6,
        d.chamfer_l1 * 1e3,
        d.mean_ab * 1e3,
        d.mean_ba * 1e3,
        d.hausdorff * 1e3,
        d.hd95 * 1e3,
        rec.loop_error,
    );
    assert!(st.watertight, "{name}: not watertight");
    Figures {
        chamfer_mm: d.chamfer_l1 * 1e3,
        volume_err_pct: verr,
        area_err_pct: aerr,
        euler: st.euler,
        secs,
        flip_err,
    }
}

/// Reconstructs the scan from its first `passes` passes.
fn run(
    name: &str,
    scan: &TurntableScan,
    passes: usize,
    angle_error_deg: f64,
    params: &RgbdParams,
) -> Figures {
    let (f, w2c) = frames(scan, angle_error_deg);
    assert!(f.len() >= passes, "{name}: the scan has {} passes", f.len());
    let refs: Vec<&[RgbdFrame]> = f.iter().take(passes).map(|p| p.as_slice()).collect();
    let t0 = Instant::now();
    let rec = reconstruct_rgbd_passes(&refs, Some(&w2c), params, &mut |_| {}).unwrap();
    let secs = t0.elapsed().as_secs_f64();
    judge(name, scan, &rec, secs)
}

#[test]
fn too_few_frames_and_bad_parameters_are_typed_errors() {
    let fruit = parametric_fruit(FruitKind::Orange, 1, MeshResolution::default());
    let s = scan(&fruit, 2, 1, false);
    let (f, w2c) = frames(&s, 0.0);
    let f = &f[0];
    let one = reconstruct_rgbd(&f[..1], Some(&w2c), &RgbdParams::default(), &mut |_| {});
    assert!(
        matches!(one, Err(pomona::Error::InvalidInput(_))),
        "{one:?}"
    );
    let none = reconstruct_rgbd_passes(&[], Some(&w2c), &RgbdParams::default(), &mut |_| {});
    assert!(
        matches!(none, Err(pomona::Error::InvalidInput(_))),
        "{none:?}"
    );
    let bad = RgbdParams {
        voxel: -1.0,
        ..RgbdParams::default()
    };
    let r = reconstruct_rgbd(f, Some(&w2c), &bad, &mut |_| {});
    assert!(
        matches!(r, Err(pomona::Error::InvalidParameter(_))),
        "{r:?}"
    );
    let mut empty = f.clone();
    empty[1].cloud = pomona::PointCloud::from_positions(vec![[f64::NAN; 3]; 5]);
    let r = reconstruct_rgbd(&empty, Some(&w2c), &RgbdParams::default(), &mut |_| {});
    assert!(matches!(r, Err(pomona::Error::InvalidInput(_))), "{r:?}");
}

/// The fruits of issue 8 item 5: the parametric apple and orange, and the YCB apple and orange
/// (../shared/data/real/ycb) when ../shared is present (a skip notice otherwise).
fn accuracy_fruits(test: &str) -> Vec<(String, FruitModel)> {
    let mut fruits: Vec<(String, FruitModel)> = [FruitKind::Apple, FruitKind::Orange]
        .into_iter()
        .map(|k| {
            (
                format!("parametric {}", k.name()),
                parametric_fruit(k, 1, MeshResolution::default()),
            )
        })
        .collect();
    if let Some(shared) = common::shared_dir(test) {
        for n in ["plastic_apple", "plastic_orange"] {
            fruits.push((format!("YCB {n}"), ycb(&shared, n)));
        }
    }
    fruits
}

/// The accuracy fruits scanned once per test binary: 36 frames per pass, two passes (the
/// second with the fruit flipped), seed 1.
fn accuracy_scans() -> &'static [(String, TurntableScan)] {
    static SCANS: OnceLock<Vec<(String, TurntableScan)>> = OnceLock::new();
    SCANS.get_or_init(|| {
        accuracy_fruits("reconstruct_rgbd accuracy tests")
            .into_iter()
            .map(|(name, fruit)| {
                let t0 = Instant::now();
                let s = scan(&fruit, 36, 1, true);
                println!(
                    "{name}: 2 × 36 RGB-D frames synthesised in {:.1} s",
                    t0.elapsed().as_secs_f64()
                );
                (name, s)
            })
            .collect()
    })
}

/// The fruit whose calyx basin (bottom, concave) the first pass's camera, 20° above the
/// plane of rotation, never sees: with one pass the hull fill bridges it and its volume
/// misses the 1 % bar (measured 2026-12-17: +2.00 %); the flipped second pass sees it.
const UNSEEN_BASIN: &str = "YCB plastic_apple";

/// Issue 8 item 5, two passes of 36 frames (the second with the fruit flipped and put back at
/// an unknown placement) and the default parameters (axis-constrained registration per pass,
/// FPFH-RANSAC + ICP between the passes, MLS denoising, hull fill from both passes, Poisson
/// depth 8): on every fruit a clean closed surface (χ = 2, area within 3 % of the truth, as a
/// CNC peeler needs), Chamfer-L1 ≤ 1 mm and volume error ≤ 1 %, the YCB apple included; the
/// inter-pass registration puts the fruit's axis within 2° and its centre within 2 mm of the
/// true flip's, and on the YCB apple (a real, asymmetric scan) the whole rotation within 2°.
/// The parametric fruits are surfaces of revolution up to faint lobes, so the yaw of their
/// flip is not determined by the shape (measured: 101.6° off on the parametric apple, which
/// does not change its mesh): only printed. Item 7's 30 s is measured by `cargo bench --bench rgbd`, not asserted
/// here: a wall-clock bar in a test fails on a loaded machine and says nothing about the code.
#[test]
fn fruit_36_frames_two_passes_meet_the_accuracy_criterion() {
    let mut failures = Vec::new();
    for (name, s) in accuracy_scans() {
        let f = run(name, s, 2, 0.0, &RgbdParams::default());
        let flip_ok = f
            .flip_err
            .is_some_and(|(r, axis, t)| axis < 2.0 && t < 2.0 && (name != UNSEEN_BASIN || r < 2.0));
        if f.chamfer_mm > 1.0
            || f.volume_err_pct.abs() > 1.0
            || f.euler != 2
            || f.area_err_pct.abs() > 3.0
            || !flip_ok
        {
            failures.push(name.clone());
        }
    }
    assert!(failures.is_empty(), "failing: {failures:?}");
}

/// The first pass alone (the single-pass behaviour, as an old one-pass scan reconstructs):
/// χ = 2, area within 3 %, Chamfer-L1 ≤ 1 mm on every fruit, volume error ≤ 1 % on every fruit
/// but the YCB apple ([`UNSEEN_BASIN`]), whose bridged basin keeps it above 1 %.
#[test]
fn fruit_36_frames_one_pass() {
    let mut failures = Vec::new();
    for (name, s) in accuracy_scans() {
        let f = run(
            &format!("{name}, one pass"),
            s,
            1,
            0.0,
            &RgbdParams::default(),
        );
        let volume_ok = if name == UNSEEN_BASIN {
            f.volume_err_pct > 1.0
        } else {
            f.volume_err_pct.abs() <= 1.0
        };
        if f.chamfer_mm > 1.0 || !volume_ok || f.euler != 2 || f.area_err_pct.abs() > 3.0 {
            failures.push(name.clone());
        }
    }
    assert!(failures.is_empty(), "failing: {failures:?}");
}

/// Mean distance (m) from true-surface samples in the lowest fifth of the fruit's height (the
/// cap the RGB-D camera, 20° above the equator, never sees) to the mesh.
fn bottom_fifth_mean(scan: &TurntableScan, rec: &RgbdReconstruction) -> f64 {
    use pomona::reconstruct::metrics::{point_mesh_distances, sample_surface};
    let gt = sample_surface(&scan.fruit.mesh, 20_000, 3).unwrap();
    let (zlo, zhi) = gt
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p[2]), b.max(p[2])));
    let low: Vec<[f64; 3]> = gt
        .into_iter()
        .filter(|p| p[2] <= zlo + 0.2 * (zhi - zlo))
        .collect();
    let d = point_mesh_distances(&low, &rec.mesh).unwrap();
    d.iter().sum::<f64>() / d.len() as f64
}

/// CI variant of the accuracy test (parametric orange, 36 frames, Poisson depth 7): with the
/// hull fill the mesh meets the true bottom cap far more closely than Poisson's own closure,
/// the volume error shrinks, and the Chamfer mean stays within 1 mm.
#[test]
fn fast_hull_fill_closes_the_unseen_bottom() {
    let fruit = parametric_fruit(FruitKind::Orange, 1, MeshResolution::default());
    let s = scan(&fruit, 36, 1, false);
    let (f, w2c) = frames(&s, 0.0);
    let f = &f[0];
    let mut params = RgbdParams::default();
    params.poisson.depth = 7;
    let mut out = Vec::new();
    for hull in [false, true] {
        let p = RgbdParams {
            hull: if hull { params.hull.clone() } else { None },
            ..params.clone()
        };
        let t0 = Instant::now();
        let rec = reconstruct_rgbd(f, Some(&w2c), &p, &mut |_| {}).unwrap();
        let fig = judge(
            &format!("orange, hull {hull}"),
            &s,
            &rec,
            t0.elapsed().as_secs_f64(),
        );
        assert_eq!(rec.hull.is_some(), hull);
        let bottom = bottom_fifth_mean(&s, &rec);
        println!(
            "hull {hull}: bottom fifth truth→mesh mean {:.3} mm",
            bottom * 1e3
        );
        out.push((bottom, fig));
    }
    let (off, on) = (&out[0], &out[1]);
    assert!(on.0 < 0.5 * off.0, "bottom {} vs {}", on.0, off.0);
    assert!(
        on.1.volume_err_pct.abs() < off.1.volume_err_pct.abs(),
        "volume error {} vs {}",
        on.1.volume_err_pct,
        off.1.volume_err_pct
    );
    assert!(on.1.chamfer_mm < 1.0, "{}", on.1.chamfer_mm);
}

/// Per-frame pose error against the synthetic truth, in the object frame: E = P_est·T_o2c
/// (identity when exact), over every pass's frames that were reconstructed. Returns (max |rotation about z| °, max off-axis tilt °, max |t| mm).
fn pose_errors(scan: &TurntableScan, rec: &RgbdReconstruction) -> (f64, f64, f64) {
    let (mut rz, mut tilt, mut tr) = (0.0f64, 0.0f64, 0.0f64);
    let truths = scan
        .rgbd_poses
        .iter()
        .chain(scan.flip.iter().flat_map(|f| f.poses.iter()));
    for (est, truth) in rec.poses.iter().zip(truths) {
        let e = pomona::registration::compose(est, &truth.object_to_camera);
        rz = rz.max(e[1][0].atan2(e[0][0]).to_degrees().abs());
        tilt = tilt.max(e[2][2].clamp(-1.0, 1.0).acos().to_degrees());
        tr = tr.max((e[0][3].powi(2) + e[1][3].powi(2) + e[2][3].powi(2)).sqrt() * 1e3);
    }
    (rz, tilt, tr)
}

/// The axis-constrained registration (the default pose mode) on the parametric apple, 36
/// frames, with the turntable angles of every third frame off by 2 × `err` degrees: the poses
/// match the truth about the axis to within `tol` degrees (off-axis rotation and translation
/// are exact by construction, since the rig is known). Poisson runs at depth 5 to keep it fast.
fn axis_registration_matches_the_truth(err: f64, tol: f64) {
    let fruit = parametric_fruit(FruitKind::Apple, 1, MeshResolution::default());
    let s = scan(&fruit, 36, 1, false);
    let (f, w2c) = frames(&s, err);
    let mut params = RgbdParams::default();
    params.poisson.depth = 5;
    let rec = reconstruct_rgbd(&f[0], Some(&w2c), &params, &mut |_| {}).unwrap();
    let (rz, tilt, tr) = pose_errors(&s, &rec);
    println!(
        "angle error {err}°: pose error max about-axis {rz:.4}°, off-axis {tilt:.4}°, translation {tr:.4} mm; loop error {:?}",
        rec.loop_error
    );
    // acos near 1 resolves ~1e-6°, hence the off-axis tolerance.
    assert!(rz < tol && tilt < 1e-4 && tr < 1e-6, "{rz} {tilt} {tr}");
}

#[test]
fn axis_registration_recovers_the_true_poses() {
    axis_registration_matches_the_truth(0.0, 0.05);
}

/// Diagnosis of the RGB-D path, one pose mode at a time (run with --nocapture): pose error
/// against the truth, then the merged cloud's distance to the true surface, then the mesh.
#[test]
#[ignore]
fn diagnose_pose_modes() {
    use pomona::reconstruct::metrics::point_mesh_distances;
    use pomona::reconstruct::rgbd::PoseMode;
    let param = |k: FruitKind| {
        (
            k.name().to_string(),
            parametric_fruit(k, 1, MeshResolution::default()),
        )
    };
    let fruits: Vec<(String, FruitModel)> = match std::env::var("DIAG_FRUIT").as_deref() {
        Ok("orange") => vec![param(FruitKind::Orange)],
        Ok("apple") => vec![param(FruitKind::Apple)],
        Ok("ycb") => accuracy_fruits("diagnose_pose_modes").split_off(2),
        _ => vec![param(FruitKind::Apple), param(FruitKind::Orange)],
    };
    let modes: Vec<PoseMode> = match std::env::var("DIAG_MODE").as_deref() {
        Ok("free") => vec![PoseMode::Free],
        Ok("axis") => vec![PoseMode::Axis],
        Ok("turntable") => vec![PoseMode::Turntable],
        _ => vec![PoseMode::Turntable, PoseMode::Axis, PoseMode::Free],
    };
    let angle_err: f64 = std::env::var("DIAG_ANGLE_ERR")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.0);
    for (name, fruit) in fruits {
        let passes = if std::env::var("DIAG_PASSES").as_deref() == Ok("1") {
            1
        } else {
            2
        };
        let s = scan(&fruit, 36, 1, passes == 2);
        for mode in &modes {
            let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
            let mut params = RgbdParams {
                poses: *mode,
                ..RgbdParams::default()
            };
            if let Some(d) = env("DIAG_DEPTH") {
                params.poisson.depth = d as u32;
            }
            if let Some(w) = env("DIAG_PW") {
                params.poisson.point_weight = w;
            }
            if let Some(r) = env("DIAG_DENOISE") {
                params.denoise_radius = (r > 0.0).then_some(r);
            }
            if let Some(s) = env("DIAG_SIGMA") {
                params.angle_sigma_deg = s;
            }
            if let Some(v) = env("DIAG_MERGE_VOXEL") {
                params.merge_voxel = v;
            }
            if let Some(v) = env("DIAG_LARGEST") {
                params.largest_component = v > 0.0;
            }
            if env("DIAG_HULL") == Some(0.0) {
                params.hull = None;
            }
            if let Some(v) = env("DIAG_ND") {
                params.poisson.normal_degree = v as u32;
            }
            if let Some(v) = env("DIAG_SPN") {
                params.poisson.samples_per_node = v;
            }
            if let Some(v) = env("DIAG_WDO") {
                params.poisson.weight_depth_offset = v as u32;
            }
            if env("DIAG_LINEAR") == Some(1.0) {
                params.poisson.edge_fit = pomona::reconstruct::poisson::EdgeFit::Linear;
            }
            let (f, w2c) = frames(&s, angle_err);
            let refs: Vec<&[RgbdFrame]> = f.iter().map(|p| p.as_slice()).collect();
            let t0 = Instant::now();
            // Free per-pass poses drift (see the module docs), and the inter-pass check then
            // refuses the merge: printed, and the next mode runs.
            let rec = match reconstruct_rgbd_passes(&refs, Some(&w2c), &params, &mut |_| {}) {
                Ok(r) => r,
                Err(e) => {
                    println!("{name} {mode:?}: {e}");
                    continue;
                }
            };
            let secs = t0.elapsed().as_secs_f64();
            let (rz, tilt, tr) = pose_errors(&s, &rec);
            let d = point_mesh_distances(&rec.merged.positions, &s.fruit.mesh).unwrap();
            let mean = d.iter().sum::<f64>() / d.len() as f64;
            let mut sorted = d.clone();
            sorted.sort_by(f64::total_cmp);
            println!(
                "{name} {mode:?}: pose error max about-axis {rz:.3}°, off-axis {tilt:.3}°, translation {tr:.3} mm; merged {} pts → true surface mean {:.4} mm, p95 {:.4} mm, max {:.3} mm",
                rec.merged.len(),
                mean * 1e3,
                sorted[sorted.len() * 95 / 100] * 1e3,
                sorted[sorted.len() - 1] * 1e3
            );
            // Where the mesh misses the truth: true-surface samples by height band.
            let gt =
                pomona::reconstruct::metrics::sample_surface(&s.fruit.mesh, 50_000, 3).unwrap();
            let dg = point_mesh_distances(&gt, &rec.mesh).unwrap();
            let (zlo, zhi) = gt
                .iter()
                .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p[2]), b.max(p[2])));
            let mut bands = String::new();
            for b in 0..5 {
                let (lo, hi) = (
                    zlo + (zhi - zlo) * b as f64 / 5.0,
                    zlo + (zhi - zlo) * (b + 1) as f64 / 5.0,
                );
                let sel: Vec<f64> = gt
                    .iter()
                    .zip(&dg)
                    .filter(|(p, _)| p[2] >= lo && p[2] <= hi)
                    .map(|(_, d)| *d)
                    .collect();
                let mean = sel.iter().sum::<f64>() / sel.len().max(1) as f64;
                let max = sel.iter().copied().fold(0.0, f64::max);
                bands += &format!(
                    " [{:.0}..{:.0} mm: mean {:.3} max {:.3}]",
                    lo * 1e3,
                    hi * 1e3,
                    mean * 1e3,
                    max * 1e3
                );
            }
            println!("{name} {mode:?}: truth→mesh by height{bands}");
            // DIAG_SAVE=DIR writes the mesh, the true mesh and the merged cloud for inspection.
            if let Ok(dir) = std::env::var("DIAG_SAVE") {
                let stem = format!("{name}_{mode:?}").replace(' ', "_");
                let dir = std::path::Path::new(&dir);
                std::fs::create_dir_all(dir).unwrap();
                pomona::io::write_mesh(&dir.join(format!("{stem}_mesh.ply")), &rec.mesh).unwrap();
                pomona::io::write_mesh(&dir.join(format!("{stem}_truth.ply")), &s.fruit.mesh)
                    .unwrap();
                pomona::io::write_cloud(&dir.join(format!("{stem}_merged.ply")), &rec.merged)
                    .unwrap();
            }
            judge(&format!("{name} {mode:?}"), &s, &rec, secs);
        }
    }
}
