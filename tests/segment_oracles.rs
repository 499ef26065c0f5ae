//! Oracle tests b1–b3 (../shared/oracles/README.md): our PCL RegionGrowingRGB against PCL 1.13
//! `RegionGrowingRGB<PointXYZRGB>` on the PCL tutorial cloud, and against the oracle's numpy
//! reference (`rgbgrow_ref.py`, ties by (float32 d², index)) which we must match exactly.
//!
//! - b1: tutorial subset (36 838 points), tutorial parameters, min 600 → PCL's partition (1 cluster).
//! - b2: same with min 1 → PCL's partition exactly (1189 clusters); 1243 segments, 1189 regions.
//! - b3: all 259 847 finite points, min 600 and min 1: ≥ 98 % / ≥ 99.9 % of points agree with
//!   PCL after one-to-one matching (FLANN orders exact kNN ties by tree visit, so not 100 %), and
//!   the labels equal `labels_finite_*_ref.npy` exactly as partitions.

mod common;

use pomona::search::NeighborIndex;
use pomona::segment::{RegionGrowingRgbParams, partition_agreement, region_growing_rgb};
use std::path::Path;
use std::time::Instant;

fn labels(path: &Path) -> Vec<i32> {
    let (v, s) = common::npy_i64(path);
    assert_eq!(s.len(), 1, "{path:?}");
    v.into_iter().map(|x| x as i32).collect()
}

fn tutorial(min: usize) -> RegionGrowingRgbParams {
    RegionGrowingRgbParams {
        point_color_threshold: 6.0,
        region_color_threshold: 5.0,
        distance_threshold: 10.0,
        neighbour_number: 30,
        min_cluster_size: min,
        ..Default::default()
    }
}

#[test]
fn b1_b2_tutorial_subset_reproduces_pcl_partition_exactly() {
    let Some(shared) = common::shared_dir("b1_b2_tutorial_subset") else {
        return;
    };
    let dir = shared.join("oracles/b_rgbgrow");
    let cloud = pomona::io::read_cloud(&dir.join("input_z0-1.ply")).unwrap();
    assert_eq!(cloud.len(), 36838);
    let index = NeighborIndex::from_cloud(&cloud).unwrap();
    for (min, file, want_clusters) in [
        (600, "labels_tutorial.npy", 1),
        (1, "labels_tutorial_min1.npy", 1189),
    ] {
        let t = Instant::now();
        let r = region_growing_rgb(&cloud, &index, &tutorial(min)).unwrap();
        let el = t.elapsed().as_secs_f64();
        let pcl = labels(&dir.join(file));
        let a = partition_agreement(&r.segmentation.labels, &pcl).unwrap();
        println!(
            "b tutorial min {min}: {} segments, {} regions, {} clusters (PCL {}), identical {}, \
             agreeing {:.6}, {el:.3} s",
            r.n_segments,
            r.n_regions,
            r.segmentation.num_segments(),
            a.n_clusters.1,
            a.identical,
            a.points_agreeing
        );
        // meta.json reference_check: 1243 segments, 1189 homogeneous regions.
        assert_eq!((r.n_segments, r.n_regions), (1243, 1189));
        assert_eq!(r.segmentation.num_segments(), want_clusters);
        assert!(a.identical, "min {min}: partition differs from PCL");
    }
}

#[test]
fn b3_full_cloud_matches_pcl_and_the_reference() {
    let Some(shared) = common::shared_dir("b3_full_cloud") else {
        return;
    };
    let dir = shared.join("oracles/b_rgbgrow");
    let cloud = pomona::io::read_cloud(&dir.join("input_finite.ply")).unwrap();
    assert_eq!(cloud.len(), 259847);
    let t = Instant::now();
    let index = NeighborIndex::from_cloud(&cloud).unwrap();
    let t_index = t.elapsed().as_secs_f64();
    for (min, pcl_file, ref_file, min_agree) in [
        (
            600,
            "labels_finite_all.npy",
            "labels_finite_all_ref.npy",
            0.98,
        ),
        (
            1,
            "labels_finite_min1.npy",
            "labels_finite_min1_ref.npy",
            0.999,
        ),
    ] {
        let t = Instant::now();
        let r = region_growing_rgb(&cloud, &index, &tutorial(min)).unwrap();
        let el = t.elapsed().as_secs_f64();
        let pcl = labels(&dir.join(pcl_file));
        let refl = labels(&dir.join(ref_file));
        let vs_pcl = partition_agreement(&r.segmentation.labels, &pcl).unwrap();
        let vs_ref = partition_agreement(&r.segmentation.labels, &refl).unwrap();
        println!(
            "b3 min {min}: {} segments, {} regions, {} clusters, {} unassigned; vs PCL \
             ({} clusters): agreeing {:.6}; vs reference: identical {} (agreeing {:.6}); \
             index {t_index:.3} s + segmentation {el:.3} s",
            r.n_segments,
            r.n_regions,
            r.segmentation.num_segments(),
            r.segmentation.num_unassigned(),
            vs_pcl.n_clusters.1,
            vs_pcl.points_agreeing,
            vs_ref.identical,
            vs_ref.points_agreeing
        );
        // meta.json reference_check: 21939 segments, 20749 homogeneous regions.
        assert_eq!((r.n_segments, r.n_regions), (21939, 20749));
        assert!(
            vs_pcl.points_agreeing >= min_agree,
            "min {min}: {:.6} of points agree with PCL (need {min_agree})",
            vs_pcl.points_agreeing
        );
        assert!(vs_ref.identical, "min {min}: differs from the reference");
    }
}
