//! RGB-D turntable path (issue 8 item 7): 36 synthetic frames of the parametric apple and orange
//! → registration → Poisson (depth 8), timed end to end. Target: ≤ 30 s for 36 frames.
//! The colour key of the frames' silhouettes (for the hull fill) is timed with the path.
//! `cargo bench --bench rgbd` (set `REPEAT` for more runs; the best is reported too).

use pomona::reconstruct::rgbd::{FrameSilhouette, RgbdFrame, RgbdParams, reconstruct_rgbd};
use pomona::reconstruct::silhouette::KeyParams;
use pomona::synth::turntable::{
    FruitKind, Intrinsics, MeshResolution, TurntableParams, parametric_fruit, synthesize,
    world_to_camera,
};
use std::time::Instant;

fn main() {
    let repeat: usize = std::env::var("REPEAT")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    for kind in [FruitKind::Apple, FruitKind::Orange] {
        let fruit = parametric_fruit(kind, 1, MeshResolution::default());
        let mut params = TurntableParams {
            seed: 1,
            ..TurntableParams::default()
        };
        params.rgb.intrinsics = Intrinsics::centred(16, 12, 20.0);
        let scan = synthesize(&fruit, &params).expect("synthesis");
        let k = scan.params.rgbd.intrinsics;
        let frames: Vec<RgbdFrame> = scan
            .clouds
            .iter()
            .zip(&scan.rgbd_poses)
            .map(|(c, p)| RgbdFrame {
                cloud: c.clone(),
                angle_deg: Some(p.angle_deg),
                silhouette: None,
            })
            .collect();
        // The colour key is part of the path (from the frames' colour images), so it is timed.
        let with_silhouettes = |frames: &[RgbdFrame]| -> Vec<RgbdFrame> {
            use rayon::prelude::*;
            let sil: Vec<FrameSilhouette> = scan
                .rgbd_color
                .par_iter()
                .map(|rgb| {
                    FrameSilhouette::from_color(
                        rgb,
                        k.width as usize,
                        k.height as usize,
                        k.matrix(),
                        &KeyParams::default(),
                    )
                    .expect("colour key")
                })
                .collect();
            frames
                .iter()
                .zip(sil)
                .map(|(f, s)| RgbdFrame {
                    silhouette: Some(s),
                    ..f.clone()
                })
                .collect()
        };
        let points: usize = frames.iter().map(|f| f.cloud.len()).sum();
        let w2c = world_to_camera(&scan.params.rgbd);
        let mut best = f64::INFINITY;
        for r in 0..repeat {
            let t0 = Instant::now();
            let keyed = with_silhouettes(&frames);
            let t_key = t0.elapsed().as_secs_f64();
            let rec = reconstruct_rgbd(&keyed, Some(&w2c), &RgbdParams::default(), &mut |_| {})
                .expect("reconstruction");
            let secs = t0.elapsed().as_secs_f64();
            best = best.min(secs);
            println!(
                "rgbd {} run {r}: {} frames ({points} points) → {} faces in {secs:.2} s (colour key {t_key:.2}, frames {:.2}, registration {:.2}, merge {:.2}, hull {:.2}, Poisson {:.2}); volume {:+.2} % vs truth",
                kind.name(),
                frames.len(),
                rec.mesh.faces.len(),
                rec.timings[0],
                rec.timings[1],
                rec.timings[2],
                rec.timings[3],
                rec.timings[4],
                100.0 * (rec.mesh.volume() - scan.volume) / scan.volume
            );
        }
        println!(
            "rgbd {}: best of {repeat}: {best:.2} s (target ≤ 30 s)",
            kind.name()
        );
    }
}
