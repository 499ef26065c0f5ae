//! NARF on a range image against PCL 1.13 `NarfKeypoint` (oracle `b_narf`, ALGORITHMS.md §4.1):
//! the PCL tutorial's organized Kinect cloud as a depth image, support 0.2 m and 0.04 m.
//! Criterion (oracles README, b4): ≥ 80 % of PCL's keypoints have one of ours within 3 pixels,
//! and ≥ 80 % of ours have a PCL one.

mod common;

use pomona::keypoints::narf::{NarfParams, PinholeIntrinsics, RangeImage, narf_keypoints};
use std::path::Path;

fn load_depth(dir: &Path) -> (Vec<f32>, PinholeIntrinsics) {
    let (d, shape) = common::npy_f64(&dir.join("depth.npy"));
    assert_eq!(shape, vec![480, 640]);
    let js: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("intrinsics.json")).unwrap())
            .unwrap();
    let g = |k: &str| js[k].as_f64().unwrap();
    let intr = PinholeIntrinsics {
        width: g("width") as usize,
        height: g("height") as usize,
        fx: g("fx"),
        fy: g("fy"),
        cx: g("cx"),
        cy: g("cy"),
    };
    (d.into_iter().map(|v| v as f32).collect(), intr)
}

/// Fraction of `a` with a member of `b` within `px` pixels (Euclidean in pixel coordinates).
fn matched(a: &[usize], b: &[usize], width: usize, px: f64) -> f64 {
    if a.is_empty() {
        return 1.0;
    }
    let hit = a
        .iter()
        .filter(|&&i| {
            let (x, y) = ((i % width) as f64, (i / width) as f64);
            b.iter().any(|&j| {
                let (u, v) = ((j % width) as f64, (j / width) as f64);
                ((x - u).powi(2) + (y - v).powi(2)).sqrt() <= px
            })
        })
        .count();
    hit as f64 / a.len() as f64
}

#[test]
fn narf_matches_pcl_on_the_b_narf_oracle_for_both_support_sizes() {
    let Some(shared) = common::shared_dir("narf_matches_pcl") else {
        return;
    };
    let dir = shared.join("oracles/b_narf");
    let (depth, intr) = load_depth(&dir);
    let img = RangeImage::from_depth(&depth, &intr).unwrap();
    for (support, file) in [
        (0.2f32, "keypoints_support0.2.npy"),
        (0.04, "keypoints_support0.04.npy"),
    ] {
        let (pcl, _) = common::npy_i64(&dir.join(file));
        let pcl: Vec<usize> = pcl.into_iter().map(|v| v as usize).collect();
        let params = NarfParams {
            support_size: support,
            ..NarfParams::default()
        };
        let t0 = std::time::Instant::now();
        let ours = narf_keypoints(&img, &params).unwrap();
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        let recall = matched(&pcl, &ours, intr.width, 3.0);
        let precision = matched(&ours, &pcl, intr.width, 3.0);
        eprintln!(
            "support {support}: PCL {} keypoints, ours {} ({ms:.0} ms); PCL matched {:.1} %, ours matched {:.1} %",
            pcl.len(),
            ours.len(),
            100.0 * recall,
            100.0 * precision
        );
        assert!(
            recall >= 0.8,
            "support {support}: only {:.1} % of PCL's keypoints matched",
            100.0 * recall
        );
        assert!(
            precision >= 0.8,
            "support {support}: only {:.1} % of our keypoints matched",
            100.0 * precision
        );
    }
}

#[test]
fn narf_is_deterministic_and_bad_inputs_are_errors() {
    let intr = PinholeIntrinsics {
        width: 4,
        height: 3,
        ..PinholeIntrinsics::kinect()
    };
    assert!(RangeImage::from_depth(&[1.0; 5], &intr).is_err());
    let bad = PinholeIntrinsics { fx: 0.0, ..intr };
    assert!(RangeImage::from_depth(&[1.0; 12], &bad).is_err());
    let img = RangeImage::from_depth(&[1.0; 12], &intr).unwrap();
    let p = NarfParams {
        support_size: -1.0,
        ..NarfParams::default()
    };
    assert!(narf_keypoints(&img, &p).is_err());
    let a = narf_keypoints(&img, &NarfParams::default()).unwrap();
    let b = narf_keypoints(&img, &NarfParams::default()).unwrap();
    assert_eq!(a, b);
}
