//! Segmentation on synthetic orchard scenes against their ground-truth apple instances (issue
//! 4 item 1): apple purity, over- and under-segmentation for every method, with Appendix A
//! defaults on 5 mm voxel clouds. Run with `--nocapture` to see the table.
//!
//! Oracle: the generator's per-point class and instance labels (carried through the voxel grid
//! by majority). The assertions are properties any sound segmentation must have on these scenes:
//! the R−G + Euclidean pipeline of seed 001 yields segments that are mostly apple and finds most
//! apples; the seed-002 colour growing keeps apple segments pure; PCL's RegionGrowingRGB with
//! the tutorial's parameters (minimum cluster 600 points, region merging) misses no apple but
//! puts most apples in a segment with another one, and a minimum cluster size of 50 splits them
//! better; every method is deterministic. A control checks the scorer on partitions whose scores
//! are known: the ground truth itself and the ground truth with two apples merged.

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
        let s_pcl50 = score_instances(&pcl50.segmentation.labels, &gl, &gi, &sp).unwrap();
        row("pcl-rgb (min 50)", &s_pcl50, t.elapsed().as_secs_f64());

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
        // Measured (seeds 1, 2, 3): tutorial under-segmented 0.988, 0.804, 0.727, missed 0;
        // minimum cluster 50: under-segmented 0.790, 0.393, 0.273.
        assert!(
            s_pcl.under_segmented >= 0.5,
            "seed {seed}: pcl-rgb (tutorial) under-segments only {:.3} of apples",
            s_pcl.under_segmented
        );
        assert!(
            s_pcl.missed <= 0.05,
            "seed {seed}: pcl-rgb (tutorial) misses {:.3} of apples",
            s_pcl.missed
        );
        assert!(
            s_pcl50.under_segmented < s_pcl.under_segmented,
            "seed {seed}: pcl-rgb min 50 under-segments {:.3}, tutorial {:.3}",
            s_pcl50.under_segmented,
            s_pcl.under_segmented
        );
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
    }
}

/// The scorer on partitions with known scores (seed-1 scene, 5 mm voxels, every instance
/// scored): the ground-truth partition (each apple instance one segment, each other class one
/// segment, apple-class points without an instance unassigned) has purity 1 and no over-, under-segmentation or misses; merging the two largest
/// apples into one segment makes exactly those two under-segmented and lowers the purity.
#[test]
fn scorer_control_ground_truth_and_two_merged_apples() {
    let scene = orchard::generate(&OrchardParams::from_seed(1)).unwrap();
    let cloud = voxel_grid(&scene.cloud, &VoxelGrid::new(0.005)).unwrap();
    let gl = cloud.labels.clone().unwrap();
    let gi = cloud.instances.clone().unwrap();
    let sp = ScoreParams {
        min_instance_points: 1,
        ..Default::default()
    };
    let apple = |i: usize| gl[i] == sp.apple_label && gi[i] >= 0;
    let max_inst = gi.iter().copied().max().unwrap_or(0).max(0);
    let truth: Vec<i32> = (0..cloud.len())
        .map(|i| {
            if apple(i) {
                gi[i]
            } else if gl[i] == sp.apple_label {
                -1 // apple class without an instance: unassigned
            } else {
                max_inst + 1 + gl[i].max(0)
            }
        })
        .collect();
    let s = score_instances(&truth, &gl, &gi, &sp).unwrap();
    println!("ground truth: {s:?}");
    assert!(s.n_instances >= 2, "need two apples, got {}", s.n_instances);
    assert_eq!(s.apple_purity, 1.0);
    assert_eq!(s.apple_class_purity, 1.0);
    assert_eq!(s.over_segmented, 0.0);
    assert_eq!(s.under_segmented, 0.0);
    assert_eq!(s.missed, 0.0);
    assert_eq!(s.mean_coverage, 1.0);

    // The two largest apple instances.
    let mut size = std::collections::BTreeMap::<i32, usize>::new();
    for i in (0..cloud.len()).filter(|&i| apple(i)) {
        *size.entry(gi[i]).or_default() += 1;
    }
    let mut by_size: Vec<(usize, i32)> = size.iter().map(|(&g, &c)| (c, g)).collect();
    by_size.sort_unstable_by(|a, b| b.cmp(a));
    let (a, b) = (by_size[0].1, by_size[1].1);
    let merged: Vec<i32> = truth.iter().map(|&l| if l == b { a } else { l }).collect();
    let m = score_instances(&merged, &gl, &gi, &sp).unwrap();
    println!("apples {a} and {b} merged: {m:?}");
    let two = 2.0 / m.n_instances as f64;
    assert!(
        (m.under_segmented - two).abs() < 1e-12,
        "under-segmented {} for two merged apples of {}",
        m.under_segmented,
        m.n_instances
    );
    assert!(m.under_segmented > 0.0);
    assert!(m.apple_purity < 1.0, "purity {}", m.apple_purity);
    assert_eq!(m.over_segmented, 0.0);
    assert_eq!(m.missed, 0.0);
}
