//! RGB-D turntable path (issue 8 item 7): 36 synthetic frames per pass of the parametric apple
//! and orange → registration → Poisson (depth 8), timed end to end, for the default scan of two
//! passes (the second with the fruit flipped, registered onto the first) and for the first pass
//! alone. Target: ≤ 30 s for 36 frames.
//! The colour key of the frames' silhouettes (for the hull fill) is timed with the path.
//! `cargo bench --bench rgbd` (set `REPEAT` for more runs; the best is reported too).

use pomona::reconstruct::rgbd::{RgbdFrame, RgbdParams, reconstruct_rgbd_passes, scan_passes};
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
        let w2c = world_to_camera(&scan.params.rgbd);
        for passes in [2, 1] {
            let mut best = f64::INFINITY;
            for r in 0..repeat {
                let t0 = Instant::now();
                // The colour key is part of the path (from the frames' colour images), so it
                // is timed.
                let mut keyed = scan_passes(&scan, &KeyParams::default()).expect("colour key");
                keyed.truncate(passes);
                let t_key = t0.elapsed().as_secs_f64();
                let refs: Vec<&[RgbdFrame]> = keyed.iter().map(|p| p.as_slice()).collect();
                let points: usize = refs
                    .iter()
                    .flat_map(|p| p.iter())
                    .map(|f| f.cloud.len())
                    .sum();
                let rec =
                    reconstruct_rgbd_passes(&refs, Some(&w2c), &RgbdParams::default(), &mut |_| {})
                        .expect("reconstruction");
                let secs = t0.elapsed().as_secs_f64();
                best = best.min(secs);
                let inter = rec
                    .inter_pass
                    .iter()
                    .map(|ip| {
                        format!(
                            ", inter-pass {:.2} s (fitness {:.3}, rmse {:.3} mm)",
                            ip.seconds,
                            ip.coarse_fitness,
                            ip.inlier_rmse * 1e3
                        )
                    })
                    .collect::<String>();
                println!(
                    "rgbd {} {passes} pass(es) run {r}: {:?} frames ({points} points) → {} faces in {secs:.2} s (colour key {t_key:.2}, frames {:.2}, registration {:.2}{inter}, merge {:.2}, hull {:.2}, Poisson {:.2}); volume {:+.2} % vs truth",
                    kind.name(),
                    rec.pass_frames,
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
                "rgbd {} {passes} pass(es): best of {repeat}: {best:.2} s (target ≤ 30 s for 36 frames a pass)",
                kind.name()
            );
        }
    }
}
