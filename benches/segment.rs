//! Speed of segmentation (issue 4 item 7) on the PCL tutorial cloud's 259,847 finite points
//! (`../shared/oracles/b_rgbgrow/input_finite.ply`), with the tutorial parameters. Each timing
//! includes the k-d tree build, as PCL's `RegionGrowingRGB::extract` builds its own search.
//! Compare in the same sitting with
//! `../shared/peers/pcl_extra/pcl_extra rgbgrow input_finite.pcd out.pcd -dist 10 -pcolor 6
//! -rcolor 5 -k 30 -min 600` (its `core_ms`), after `pomona convert input_finite.ply
//! input_finite.pcd` (`ONLY=issue4 bash benches/peer_compare.sh` runs both). Two rayon threads.

use criterion::{Criterion, criterion_group, criterion_main};
use pomona::PointCloud;
use pomona::search::NeighborIndex;
use pomona::segment::{
    ColorRegionGrowingParams, ColorThresholdParams, EuclideanParams, RegionGrowingRgbParams,
    color_region_growing, color_threshold, euclidean_clusters, region_growing_rgb,
};
use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

fn tutorial_cloud() -> Option<PointCloud> {
    let p =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/oracles/b_rgbgrow/input_finite.ply");
    match pomona::io::read_cloud(&p) {
        Ok(c) => Some(c),
        Err(e) => {
            eprintln!("segment bench: input_finite.ply skipped ({e})");
            None
        }
    }
}

fn benches(c: &mut Criterion) {
    // Two threads, as in the peer comparison (benches/peer_compare.sh).
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build_global();
    let Some(cloud) = tutorial_cloud() else {
        return;
    };
    let mut g = c.benchmark_group("segment_259847");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    g.bench_function("region_growing_rgb_tutorial_min600", |b| {
        b.iter(|| {
            let index = NeighborIndex::from_cloud(&cloud).unwrap();
            black_box(
                region_growing_rgb(&cloud, &index, &RegionGrowingRgbParams::default()).unwrap(),
            )
        })
    });
    g.bench_function("color_region_growing_seed002", |b| {
        b.iter(|| {
            let index = NeighborIndex::from_cloud(&cloud).unwrap();
            let p = ColorRegionGrowingParams {
                distance_threshold: 0.02,
                ..Default::default()
            };
            black_box(color_region_growing(&cloud, &index, &p).unwrap())
        })
    });
    g.bench_function("rg_otsu_plus_euclidean", |b| {
        b.iter(|| {
            let index = NeighborIndex::from_cloud(&cloud).unwrap();
            let f = color_threshold(&cloud, &ColorThresholdParams::default()).unwrap();
            black_box(
                euclidean_clusters(&cloud, &index, Some(&f.fruit), &EuclideanParams::default())
                    .unwrap(),
            )
        })
    });
    g.finish();
}

criterion_group!(segment, benches);
criterion_main!(segment);
