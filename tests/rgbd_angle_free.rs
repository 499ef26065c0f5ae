//! The RGB-D chain without `turntable.json` (no rig, no angles): FPFH-RANSAC + point-to-plane
//! ICP per pair, coloured ICP (opt-in), the turntable axis and step from the data, and the
//! consistency check that refuses unreliable poses. Only a diagnosis for now (ignored): the
//! refusal is tested end to end in tests/cli_reconstruct.rs.

use pomona::reconstruct::rgbd::{RgbdFrame, RgbdParams, RgbdReconstruction, reconstruct_rgbd};
use pomona::registration::{Transform, compose, rotation_angle_deg};
use pomona::synth::turntable::{
    FruitKind, FruitModel, Intrinsics, MeshResolution, TurntableParams, TurntableScan,
    parametric_fruit, synthesize,
};

/// One pass of `views` frames (a tiny RGB image: only the RGB-D frames are used).
fn scan(fruit: &FruitModel, views: usize, seed: u64) -> TurntableScan {
    let mut params = TurntableParams {
        seed,
        views,
        step_deg: 360.0 / views as f64,
        ..TurntableParams::default()
    };
    params.flip = None;
    params.rgb.intrinsics = Intrinsics::centred(16, 12, 20.0);
    synthesize(fruit, &params).unwrap()
}

/// The frames as a bare folder would give them: clouds (with colours) in order, no angles,
/// no silhouettes.
fn bare_frames(scan: &TurntableScan) -> Vec<RgbdFrame> {
    scan.clouds
        .iter()
        .map(|c| RgbdFrame {
            cloud: c.clone(),
            angle_deg: None,
            silhouette: None,
        })
        .collect()
}

/// The true relative pose of consecutive frames (source k → target k−1, camera frames).
fn true_pair(scan: &TurntableScan, s: usize, t: usize) -> Transform {
    let p = &scan.rgbd_poses;
    compose(
        &p[t].object_to_camera,
        &pomona::reconstruct::rgbd::invert_rigid(&p[s].object_to_camera),
    )
}

fn pair_errors(scan: &TurntableScan, rec: &RgbdReconstruction) -> Vec<f64> {
    rec.pairs
        .iter()
        .map(|r| rotation_angle_deg(&r.transformation, &true_pair(scan, r.source, r.target)))
        .collect()
}

fn levels_from_env() -> Option<Vec<(f64, usize)>> {
    let s = std::env::var("LEVELS").ok()?;
    Some(
        s.split(',')
            .map(|l| {
                let (a, b) = l.split_once(':').unwrap();
                (a.parse().unwrap(), b.parse().unwrap())
            })
            .collect(),
    )
}

/// Diagnosis (run with --nocapture; LEVELS="4:50,2:30,1:14" overrides the coloured ICP
/// levels): per pair, the rotation error against the truth with and without coloured ICP.
#[test]
#[ignore]
fn diagnose_angle_free() {
    let fruit = parametric_fruit(FruitKind::Apple, 1, MeshResolution::default());
    let s = scan(&fruit, 36, 1);
    let frames = bare_frames(&s);
    for colored in [false, true] {
        let mut p = RgbdParams::default();
        p.poisson.depth = 5;
        p.hull = None;
        p.angle_free.colored_icp = colored;
        p.angle_free.require_consistent = false;
        p.angle_free.axis_from_data = false;
        if let Some(l) = std::env::var("LAMBDA").ok().and_then(|x| x.parse().ok()) {
            p.angle_free.lambda_geometric = l;
        }
        if std::env::var("SIGNAL").is_ok_and(|x| x == "intensity") {
            p.angle_free.signal = pomona::reconstruct::rgbd::ColorSignal::Intensity;
        }
        if let Some(l) = levels_from_env() {
            p.angle_free.colored_levels = l;
        }
        let t0 = std::time::Instant::now();
        let rec = reconstruct_rgbd(&frames, None, &p, &mut |_| {}).unwrap();
        let e = pair_errors(&s, &rec);
        let angles: Vec<f64> = rec
            .pairs
            .iter()
            .map(|r| rotation_angle_deg(&r.transformation, &pomona::registration::IDENTITY))
            .collect();
        if let Some(j) = rec.turn_checks.first().and_then(|c| c.joint) {
            println!(
                "joint: {:.3}° from the identity, {:.3}° from the truth",
                rotation_angle_deg(&j, &pomona::registration::IDENTITY),
                rotation_angle_deg(&j, &true_pair(&s, 1, 0))
            );
        }
        println!(
            "coloured {colored}: {:.1} s, pair rotation error vs truth (°): {:?}\n angles {:?}\n check {:?}",
            t0.elapsed().as_secs_f64(),
            e.iter()
                .map(|x| (x * 100.0).round() / 100.0)
                .collect::<Vec<_>>(),
            angles
                .iter()
                .map(|x| (x * 100.0).round() / 100.0)
                .collect::<Vec<_>>(),
            rec.turn_checks.first().map(|c| c.consistency.to_string())
        );
    }
}
