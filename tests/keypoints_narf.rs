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

/// Stage timings on the oracle image (border extraction, interest image, selection), for
/// profiling: `cargo test --release --test keypoints_narf -- --ignored --nocapture`.
#[test]
#[ignore]
fn narf_stage_timings() {
    let Some(shared) = common::shared_dir("narf_stage_timings") else {
        return;
    };
    let (depth, intr) = load_depth(&shared.join("oracles/b_narf"));
    let img = RangeImage::from_depth(&depth, &intr).unwrap();
    // NARF_SUPPORTS="0.04" times one support only (e.g. under a profiler).
    let supports: Vec<f32> = std::env::var("NARF_SUPPORTS")
        .ok()
        .map(|v| v.split(',').filter_map(|t| t.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![0.2, 0.04]);
    for support in supports {
        let params = NarfParams {
            support_size: support,
            ..NarfParams::default()
        };
        let c0 = cpu_s();
        let t0 = std::time::Instant::now();
        let b = pomona::keypoints::narf::border::extract_with_floor(
            &img,
            &params.border,
            params.min_surface_change_score,
        );
        let t1 = std::time::Instant::now();
        let c1 = cpu_s();
        let interest = pomona::keypoints::narf::interest::interest_image(&img, &b, &params);
        let t2 = std::time::Instant::now();
        let kp = pomona::keypoints::narf::select(&img, &interest, &params);
        let t3 = std::time::Instant::now();
        let c3 = cpu_s();
        eprintln!(
            "support {support}: wall: borders {:.0} ms, interest {:.0} ms, select {:.0} ms; \
             process CPU: borders {:.0} ms, interest + select {:.0} ms; {} keypoints",
            (t1 - t0).as_secs_f64() * 1e3,
            (t2 - t1).as_secs_f64() * 1e3,
            (t3 - t2).as_secs_f64() * 1e3,
            (c1 - c0) * 1e3,
            (c3 - c1) * 1e3,
            kp.len()
        );
    }
}

/// User + system CPU seconds of this process (Linux /proc/self/stat; NaN elsewhere).
fn cpu_s() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |k: usize| {
        f.get(k)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    };
    (ticks(11) + ticks(12)) / 100.0
}

/// PCL `nkdGetDirectionAngle` → histogram cell, written out independently of the library.
fn brute_cell(p: [f32; 3], d: [f32; 3]) -> usize {
    let norm = |a: [f32; 3]| {
        let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        a.map(|c| c / l)
    };
    let cross = |a: [f32; 3], b: [f32; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let dot = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let z = norm(p);
    let x = norm(cross([0.0, -1.0, 0.0], z));
    let y = norm(cross(z, x));
    let (ux, uy) = (dot(x, d), dot(y, d));
    let c = (ux / (ux * ux + uy * uy).sqrt()).clamp(-1.0, 1.0);
    let mut two = 2.0 * c.acos();
    if two >= std::f32::consts::PI {
        two -= 2.0 * std::f32::consts::PI;
    }
    let v = ((0.5 * two + std::f32::consts::FRAC_PI_2) / std::f32::consts::PI * 18.0).floor();
    (v.max(0.0) as usize).min(17)
}

/// The ball interest value of every pixel by brute force over all pixels.
fn brute_ball(
    img: &RangeImage,
    b: &pomona::keypoints::narf::border::Borders,
    p: &NarfParams,
) -> Vec<f32> {
    let (w, n) = (img.width() as i32, img.len());
    let r = 0.5 * p.support_size;
    let usable = |i: usize| img.is_valid(i) && !b.is_veil_or_shadow(i);
    (0..n)
        .map(|i| {
            if !usable(i) {
                return 0.0;
            }
            let pt = img.point(i);
            let (x, y) = (i as i32 % w, i as i32 / w);
            let mut hist = [0.0f32; 18];
            let mut neg = 1.0f32;
            for j in 0..n {
                let sc = b.scores[j];
                if !usable(j) || sc < p.min_surface_change_score {
                    continue;
                }
                let cheb = (j as i32 % w - x).abs().max((j as i32 / w - y).abs());
                let q = img.point(j);
                let dd = (0..3).map(|a| (pt[a] - q[a]).powi(2)).sum::<f32>();
                if cheb > 1 && dd > r * r {
                    continue;
                }
                let f = dd.sqrt() / r;
                let o = p.optimal_distance_to_high_surface_change;
                neg = neg.min((1.0 - 0.5 * sc * (1.0 - f / o).max(0.0)).powi(2));
                let pos = if cheb < 2 { sc } else { sc * (1.0 - f) };
                let c = brute_cell(pt, b.directions[j]);
                hist[c] = hist[c].max(pos);
            }
            let mut best = 0.0f32;
            for c1 in 0..18 {
                for c2 in c1 + 1..18 {
                    if hist[c1] > 0.0 && hist[c2] > 0.0 {
                        let t = 2.0 * (c2 - c1) as f32 / 18.0;
                        let delta = if t <= 1.0 { t } else { 2.0 - t };
                        best = best.max(hist[c1] * hist[c2] * delta);
                    }
                }
            }
            neg * best.sqrt()
        })
        .collect()
}

/// A tilted wall 1.5 m away with two boxes in front (borders, corners and veils), 72×56 px; the
/// nearer box's face bends by `bulge`·(u − 24)² metres, to give the curvature stage work.
fn boxes_scene(bulge: f32) -> RangeImage {
    let intr = PinholeIntrinsics {
        width: 72,
        height: 56,
        fx: 60.0,
        fy: 60.0,
        cx: 35.5,
        cy: 27.5,
    };
    let depth: Vec<f32> = (0..intr.width * intr.height)
        .map(|i| {
            let (u, v) = ((i % intr.width) as f32, (i / intr.width) as f32);
            if (14.0..34.0).contains(&u) && (10.0..30.0).contains(&v) {
                1.0 + 0.004 * u + bulge * (u - 24.0).powi(2)
            } else if (40.0..60.0).contains(&u) && (25.0..45.0).contains(&v) {
                1.2 - 0.003 * v + 0.002 * u
            } else {
                1.5 + 0.01 * u - 0.005 * v
            }
        })
        .collect();
    RangeImage::from_depth(&depth, &intr).unwrap()
}

#[test]
fn tiled_ball_interest_equals_brute_force_above_the_threshold() {
    // A tilted wall 1.5 m away with two boxes in front: borders, corners and veils.
    let img = boxes_scene(0.0);
    let b = pomona::keypoints::narf::border::extract(&img, &Default::default());
    for support in [0.1f32, 0.3, 0.6] {
        let p = NarfParams {
            support_size: support,
            ..NarfParams::default()
        };
        let fast = pomona::keypoints::narf::interest::interest_image(&img, &b, &p);
        let slow = brute_ball(&img, &b, &p);
        let t = p.min_interest_value;
        let mut above = 0;
        for i in 0..img.len() {
            if slow[i] >= t || fast[i] >= t {
                above += 1;
                assert!(
                    (fast[i] - slow[i]).abs() <= 1e-5,
                    "support {support}, pixel {i}: tiled {} vs brute {}",
                    fast[i],
                    slow[i]
                );
            }
        }
        eprintln!("support {support}: {above} pixels at or above {t}");
        assert!(above > 0, "support {support}: no pixel above the threshold");
    }
}

#[test]
fn border_score_floor_only_drops_scores_below_it() {
    // The tilted wall with two boxes of the tiled-ball test: borders, veils and curvature.
    let img = boxes_scene(0.0004);
    let p = pomona::keypoints::narf::BorderParams::default();
    let full = pomona::keypoints::narf::border::extract(&img, &p);
    let floor = 0.05f32;
    let cut = pomona::keypoints::narf::border::extract_with_floor(&img, &p, floor);
    assert_eq!(full.traits, cut.traits);
    let (mut kept, mut dropped) = (0, 0);
    for i in 0..img.len() {
        if full.scores[i] >= floor {
            kept += 1;
            assert_eq!(full.scores[i], cut.scores[i], "pixel {i}");
            assert_eq!(full.directions[i], cut.directions[i], "pixel {i}");
        } else {
            assert!(
                cut.scores[i] == full.scores[i] || cut.scores[i] == 0.0,
                "pixel {i}"
            );
            if cut.scores[i] != full.scores[i] {
                dropped += 1;
            }
        }
    }
    eprintln!("floor {floor}: {kept} scores kept, {dropped} below it dropped");
    assert!(kept > 0 && dropped > 0, "{kept} kept, {dropped} dropped");
    assert!(
        full.traits
            .iter()
            .any(|t| t & pomona::keypoints::narf::border::OBSTACLE != 0)
    );
}
