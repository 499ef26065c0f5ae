//! Segmentation on synthetic orchard scenes against their ground-truth apple instances (issue
//! 4 item 1): apple purity, over- and under-segmentation for every method, with Appendix A
//! defaults on 5 mm voxel clouds. Run with `--nocapture` to see the table.
//!
//! Oracle: the generator's per-point class and instance labels (carried through the voxel grid
//! by majority). The assertions are properties any sound segmentation must have on these scenes:
//! the R−G + Euclidean pipeline of seed 001 yields segments that are mostly apple and finds most
//! apples; the seed-002 colour growing keeps apple segments pure; every method is deterministic.

use pomona::filter::{VoxelGrid, voxel_grid};
use pomona::search::NeighborIndex;
use pomona::segment::{
    ColorRegionGrowingParams, ColorThresholdParams, EuclideanParams, InstanceScore,
    RegionGrowingRgbParams, ScoreParams, color_region_growing, color_threshold, euclidean_clusters,
    region_growing_rgb, score_instances,
};
use pomona::synth::orchard::{self, OrchardParams};
use std::time::Instant;

fn row(name: &str, s: &InstanceScore, secs: f64) {
    println!(
        "{name:<22} segs {:>5} apple-segs {:>4} | purity {:.3} class-purity {:.3} | over {:.3} \
         under {:.3} missed {:.3} | segs/apple {:.2} coverage {:.3} | {secs:.3} s",
        s.n_segments,
        s.n_apple_segments,
        s.apple_purity,
        s.apple_class_purity,
        s.over_segmented,
        s.under_segmented,
        s.missed,
        s.segments_per_instance,
        s.mean_coverage
    );
}

#[test]
fn synthetic_scenes_apple_purity_over_under_segmentation() {
    // Instances seen by fewer than 50 voxels (the minimum segment size) are not scored.
    let sp = ScoreParams {
        min_instance_points: 50,
        ..Default::default()
    };
    for seed in [1u64, 2, 3] {
        let scene = orchard::generate(&OrchardParams::from_seed(seed)).unwrap();
        let cloud = voxel_grid(&scene.cloud, &VoxelGrid::new(0.005)).unwrap();
        let gl = cloud.labels.clone().unwrap();
        let gi = cloud.instances.clone().unwrap();
        let index = NeighborIndex::from_cloud(&cloud).unwrap();
        println!(
            "scene seed {seed}: {} points raw, {} after 5 mm voxel grid, {} apple instances with >= 50 points",
            scene.cloud.len(),
            cloud.len(),
            score_instances(&vec![-1; cloud.len()], &gl, &gi, &sp)
                .unwrap()
                .n_instances
        );

        let t = Instant::now();
        let pcl = region_growing_rgb(&cloud, &index, &RegionGrowingRgbParams::default()).unwrap();
        let s_pcl = score_instances(&pcl.segmentation.labels, &gl, &gi, &sp).unwrap();
        row("pcl-rgb (tutorial)", &s_pcl, t.elapsed().as_secs_f64());
        let p50 = RegionGrowingRgbParams {
            min_cluster_size: 50,
            ..Default::default()
        };
        let t = Instant::now();
        let pcl50 = region_growing_rgb(&cloud, &index, &p50).unwrap();
        let s = score_instances(&pcl50.segmentation.labels, &gl, &gi, &sp).unwrap();
        row("pcl-rgb (min 50)", &s, t.elapsed().as_secs_f64());

        let t = Instant::now();
        let rgb =
            color_region_growing(&cloud, &index, &ColorRegionGrowingParams::default()).unwrap();
        let s_rgb = score_instances(&rgb.labels, &gl, &gi, &sp).unwrap();
        row("rgb (seed 002)", &s_rgb, t.elapsed().as_secs_f64());

        let t = Instant::now();
        let fruit = color_threshold(&cloud, &ColorThresholdParams::default()).unwrap();
        let rg = euclidean_clusters(
            &cloud,
            &index,
            Some(&fruit.fruit),
            &EuclideanParams::default(),
        )
        .unwrap();
        let s_rg = score_instances(&rg.labels, &gl, &gi, &sp).unwrap();
        row(
            &format!("rg-otsu(T={})+eucl", fruit.threshold),
            &s_rg,
            t.elapsed().as_secs_f64(),
        );

        let t = Instant::now();
        let eu = euclidean_clusters(&cloud, &index, None, &EuclideanParams::default()).unwrap();
        let s = score_instances(&eu.labels, &gl, &gi, &sp).unwrap();
        row("euclidean (all)", &s, t.elapsed().as_secs_f64());

        // Properties.
        assert!(s_rg.n_instances > 0, "seed {seed}: scene without apples");
        assert!(
            s_rg.apple_class_purity >= 0.75,
            "seed {seed}: R−G+Euclidean segments only {:.3} apple",
            s_rg.apple_class_purity
        );
        assert!(
            s_rg.missed <= 0.25,
            "seed {seed}: R−G+Euclidean misses {:.3} of apples",
            s_rg.missed
        );
        assert!(
            s_rgb.apple_purity >= 0.8,
            "seed {seed}: seed-002 apple segments only {:.3} pure",
            s_rgb.apple_purity
        );
        // Determinism: a second run gives the same labels.
        let again =
            color_region_growing(&cloud, &index, &ColorRegionGrowingParams::default()).unwrap();
        assert_eq!(again, rgb);
        let again = region_growing_rgb(&cloud, &index, &RegionGrowingRgbParams::default()).unwrap();
        assert_eq!(again, pcl);
        let _ = s_pcl;
    }
}
