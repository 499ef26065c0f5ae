//! Speed of one full-resolution orchard scene (issue 3 item 6: a 200k-point scene in < 2 s on
//! 2 cores): tree growth, triangulation, BVH, ray casting, shading, noise and ground truth.

use criterion::{Criterion, criterion_group, criterion_main};
use pomona::synth::kinect::Lighting;
use pomona::synth::orchard::{self, OrchardParams};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut p = OrchardParams::from_seed(1);
    // A view with ~200k returns (camera 1 m from the trunk, 2 m up, looking down at the canopy).
    p.view.distance = Some(1.0);
    p.view.height = Some(2.0);
    p.view.lighting = Some(Lighting::FrontLit);
    let n = orchard::generate(&p).map(|s| s.cloud.len()).unwrap_or(0);
    eprintln!("synth orchard scene: {n} points");
    let mut g = c.benchmark_group("synth");
    g.sample_size(10);
    g.bench_function("orchard_scene_512x424", |b| {
        b.iter(|| black_box(orchard::generate(black_box(&p)).map(|s| s.cloud.len())))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
