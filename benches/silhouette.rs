//! Silhouette path speed (issue 8 item 7: ≤ 0.5 s for 36 images): chroma-key masks, then edge
//! sections and the mesh, on a synthetic 36-view apple scan rendered in memory.

use criterion::{Criterion, criterion_group, criterion_main};
use pomona::reconstruct::edge_sections::{SectionCamera, SectionParams, reconstruct_edge_sections};
use pomona::reconstruct::silhouette::{KeyParams, Mask, key_image};
use pomona::reconstruct::{SilhouetteParams, silhouettes_to_mesh};
use pomona::synth::turntable::{
    FruitKind, MeshResolution, TurntableParams, parametric_fruit, synthesize,
};
use rayon::prelude::*;

fn bench(c: &mut Criterion) {
    let fruit = parametric_fruit(FruitKind::Apple, 11, MeshResolution::default());
    let params = TurntableParams {
        seed: 11,
        with_rgbd: false,
        ..TurntableParams::default()
    };
    let scan = synthesize(&fruit, &params).expect("synthetic scan");
    let k = params.rgb.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let imgs: Vec<&[u8]> = scan.rgb_images.iter().map(|v| v.as_slice()).collect();
    let sections = SectionParams {
        camera: SectionCamera::Perspective {
            focal_px: k.fx,
            distance: params.rgb.distance,
        },
        axis_col: Some(k.cx),
        ..SectionParams::default()
    };
    let sp = SilhouetteParams {
        sections: sections.clone(),
        ..SilhouetteParams::default()
    };
    let mut g = c.benchmark_group("silhouette");
    g.sample_size(10);
    g.bench_function("masks_36", |b| {
        b.iter(|| {
            imgs.par_iter()
                .map(|i| key_image(i, w, h, &KeyParams::default()).map(|s| s.mask))
                .collect::<pomona::Result<Vec<Mask>>>()
        })
    });
    let masks: Vec<Mask> = imgs
        .iter()
        .map(|i| key_image(i, w, h, &KeyParams::default()).map(|s| s.mask))
        .collect::<pomona::Result<_>>()
        .expect("masks");
    g.bench_function("sections_mesh_36_auto_direction", |b| {
        b.iter(|| reconstruct_edge_sections(&masks, &sections))
    });
    let known = SectionParams {
        direction: Some(1.0),
        ..sections.clone()
    };
    g.bench_function("sections_mesh_36_known_direction", |b| {
        b.iter(|| reconstruct_edge_sections(&masks, &known))
    });
    g.bench_function("images_to_mesh_36", |b| {
        b.iter(|| silhouettes_to_mesh(&imgs, w, h, &sp))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
