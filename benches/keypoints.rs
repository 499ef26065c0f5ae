//! Keypoint benchmarks: NARF on the `b_narf` oracle's 640 × 480 Kinect depth image (support
//! 0.2 m and 0.04 m; timed like PCL's `core_ms`, border extraction + interest + selection on a
//! built range image) and the NARF-like detector on a synthetic segment.
//! `bash benches/narf_peer.sh` runs this and PCL's `NarfKeypoint` on the same input.

use criterion::{Criterion, criterion_group, criterion_main};
use pomona::PointCloud;
use pomona::keypoints::narf::{NarfParams, PinholeIntrinsics, RangeImage, narf_keypoints};
use pomona::keypoints::{KeypointParams, segment_keypoints};
use std::path::Path;

fn oracle_image() -> Option<RangeImage> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/oracles/b_narf");
    let bytes = std::fs::read(dir.join("depth.npy")).ok()?;
    let npy = npyz::NpyFile::new(&bytes[..]).ok()?;
    let depth: Vec<f32> = npy.into_vec::<f32>().ok()?;
    let intr = PinholeIntrinsics {
        width: 640,
        height: 480,
        fx: 525.0,
        fy: 525.0,
        cx: 320.0,
        cy: 240.0,
    };
    RangeImage::from_depth(&depth, &intr).ok()
}

fn bench_narf(c: &mut Criterion) {
    let Some(img) = oracle_image() else {
        eprintln!("keypoints bench: ../shared/oracles/b_narf absent, NARF bench skipped");
        return;
    };
    let mut g = c.benchmark_group("narf_b_narf");
    g.sample_size(10);
    for support in [0.2f32, 0.04] {
        let p = NarfParams {
            support_size: support,
            ..NarfParams::default()
        };
        g.bench_function(format!("support_{support}"), |b| {
            b.iter(|| narf_keypoints(&img, &p).unwrap())
        });
    }
    g.finish();
}

fn bench_narf_like(c: &mut Criterion) {
    // A 10 cm cube's three visible faces at 2.5 mm spacing (≈ 4,800 points).
    let n = 40;
    let a = 0.1;
    let s = a / n as f64;
    let mut pts = Vec::new();
    for f in 0..3 {
        for i in 0..=n {
            for j in 0..=n {
                let (u, v) = (i as f64 * s, j as f64 * s);
                pts.push(match f {
                    0 => [a, u, v],
                    1 => [v, a, u],
                    _ => [u, v, a],
                });
            }
        }
    }
    let cloud = PointCloud::from_positions(pts);
    let seg: Vec<usize> = (0..cloud.len()).collect();
    let p = KeypointParams {
        sensor: Some([0.65; 3]),
        ..KeypointParams::default()
    };
    c.bench_function("narf_like_cube_segment", |b| {
        b.iter(|| segment_keypoints(&cloud, &seg, &p).unwrap())
    });
}

criterion_group!(benches, bench_narf, bench_narf_like);
criterion_main!(benches);
