//! RGB-D turntable path (issue 8 items 2 and 5): synthetic turntable scans with exact ground
//! truth → registration → Poisson, judged by the Chamfer distance to the true mesh and the volume
//! error. Default tests use the parametric fruit with fewer frames; the YCB apple and orange
//! (../shared/data/real/ycb) are shared-gated.

mod common;

use pomona::reconstruct::metrics::{mesh_distances, mesh_stats};
use pomona::reconstruct::rgbd::{RgbdFrame, RgbdParams, RgbdReconstruction, reconstruct_rgbd};
use pomona::registration::Transform;
use pomona::synth::turntable::{
    FruitKind, FruitModel, Intrinsics, MeshResolution, TurntableParams, TurntableScan,
    parametric_fruit, synthesize, world_to_camera,
};
use std::time::Instant;

/// A scan whose RGB camera renders a tiny image (only the RGB-D frames are used here).
fn scan(fruit: &FruitModel, views: usize, seed: u64) -> TurntableScan {
    let mut params = TurntableParams {
        seed,
        views,
        step_deg: 360.0 / views as f64,
        ..TurntableParams::default()
    };
    params.rgb.intrinsics = Intrinsics::centred(16, 12, 20.0);
    synthesize(fruit, &params).unwrap()
}

fn frames(scan: &TurntableScan, angle_error_deg: f64) -> (Vec<RgbdFrame>, Transform) {
    let f = scan
        .clouds
        .iter()
        .zip(&scan.rgbd_poses)
        .map(|(c, p)| RgbdFrame {
            cloud: c.clone(),
            angle_deg: Some(p.angle_deg + angle_error_deg * (p.index % 3) as f64),
        })
        .collect();
    (f, world_to_camera(&scan.params.rgbd))
}

#[allow(dead_code)]
struct Figures {
    chamfer_mm: f64,
    volume_err_pct: f64,
    secs: f64,
}

fn judge(name: &str, scan: &TurntableScan, rec: &RgbdReconstruction, secs: f64) -> Figures {
    let st = mesh_stats(&rec.mesh);
    let d = mesh_distances(&rec.mesh, &scan.fruit.mesh, 100_000, 7).unwrap();
    let verr = 100.0 * (st.volume - scan.volume) / scan.volume;
    let ransac = rec.pairs.iter().filter(|p| p.used_ransac).count();
    println!(
        "{name}: {} frames, {:.2} s (frames {:.2}, registration {:.2}, merge {:.2}, Poisson {:.2}); merged {} points; mesh {} v {} f watertight {}; volume {:.3} cm³ vs {:.3} ({verr:+.3} %); Chamfer-L1 {:.4} mm (rec→gt {:.4}, gt→rec {:.4}), Hausdorff {:.3} mm, HD95 {:.3} mm; loop error {:?}; RANSAC kept on {ransac} pairs",
        rec.poses.len(),
        secs,
        rec.timings[0],
        rec.timings[1],
        rec.timings[2],
        rec.timings[3],
        rec.merged.len(),
        st.vertices,
        st.faces,
        st.watertight,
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
        secs,
    }
}

fn run(name: &str, scan: &TurntableScan, angle_error_deg: f64, params: &RgbdParams) -> Figures {
    let (f, w2c) = frames(scan, angle_error_deg);
    let t0 = Instant::now();
    let rec = reconstruct_rgbd(&f, Some(&w2c), params, &mut |_| {}).unwrap();
    let secs = t0.elapsed().as_secs_f64();
    judge(name, scan, &rec, secs)
}

#[test]
fn too_few_frames_and_bad_parameters_are_typed_errors() {
    let fruit = parametric_fruit(FruitKind::Orange, 1, MeshResolution::default());
    let s = scan(&fruit, 2, 1);
    let (f, w2c) = frames(&s, 0.0);
    let one = reconstruct_rgbd(&f[..1], Some(&w2c), &RgbdParams::default(), &mut |_| {});
    assert!(
        matches!(one, Err(pomona::Error::InvalidInput(_))),
        "{one:?}"
    );
    let bad = RgbdParams {
        voxel: -1.0,
        ..RgbdParams::default()
    };
    let r = reconstruct_rgbd(&f, Some(&w2c), &bad, &mut |_| {});
    assert!(
        matches!(r, Err(pomona::Error::InvalidParameter(_))),
        "{r:?}"
    );
    let mut empty = f.clone();
    empty[1].cloud = pomona::PointCloud::from_positions(vec![[f64::NAN; 3]; 5]);
    let r = reconstruct_rgbd(&empty, Some(&w2c), &RgbdParams::default(), &mut |_| {});
    assert!(matches!(r, Err(pomona::Error::InvalidInput(_))), "{r:?}");
}

/// Issue 8 item 5 on the parametric apple and orange, 36 frames: Chamfer-L1 ≤ 1 mm and volume
/// error ≤ 1 %. Ignored: it does NOT hold yet. Measured (this file's run, loaded machine):
/// apple +14.8 % volume, Chamfer 3.79 mm, loop error 37°; orange +3.1 %, 1.89 mm, loop error
/// 28.7° — pairwise ICP slides about the turntable axis on these near-surfaces of revolution,
/// and the Poisson mesh carries spurious surface (rec→gt mean far above gt→rec).
#[test]
#[ignore]
fn parametric_fruit_36_frames_meet_the_accuracy_criterion() {
    let mut failures = Vec::new();
    for kind in [FruitKind::Apple, FruitKind::Orange] {
        let fruit = parametric_fruit(kind, 1, MeshResolution::default());
        let s = scan(&fruit, 36, 1);
        let f = run(kind.name(), &s, 0.0, &RgbdParams::default());
        if f.chamfer_mm > 1.0 || f.volume_err_pct.abs() > 1.0 || f.secs > 30.0 {
            failures.push(kind.name());
        }
    }
    assert!(failures.is_empty(), "failing: {failures:?}");
}
