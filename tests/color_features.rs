//! RGB → HSI (ALGORITHMS.md §6.2), the 39-D Color-FPFH layout (§6.3) and segment aggregation
//! (§6.4), checked against values computed by hand from the spec's formulas.

use pomona::PointCloud;
use pomona::features::color::{ColorSupport, keypoint_colors, rgb_to_hsi};
use pomona::features::color_fpfh::{
    COLOR_FPFH_DIM, ColorFpfhParams, SegmentAggregation, SegmentDescriptors, color_fpfh_vector,
    compute_color_fpfh, normalize_fpfh_blocks, pooled_descriptor, segment_samples, vote_segment,
    vote_segments,
};
use pomona::features::fpfh::{FpfhConvention, FpfhParams, compute_fpfh};
use pomona::search::{NeighborIndex, Search};
use std::f64::consts::PI;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-12
}

#[test]
fn hsi_of_primaries_matches_hand_values() {
    // Red: num = 1, den = 1, θ = 0 -> H = 0; S = 1; I = 1/3.
    let r = rgb_to_hsi([1.0, 0.0, 0.0]);
    assert!(r.hue_defined && close(r.h, 0.0) && close(r.s, 1.0) && close(r.i, 1.0 / 3.0));
    // Green: num = -0.5, den = 1, θ = 2π/3, b ≤ g -> H = 1/3.
    let g = rgb_to_hsi([0.0, 1.0, 0.0]);
    assert!(g.hue_defined && close(g.h, 1.0 / 3.0) && close(g.s, 1.0) && close(g.i, 1.0 / 3.0));
    // Blue: num = -0.5, den = 1, θ = 2π/3, b > g -> H = (2π − 2π/3)/2π = 2/3.
    let b = rgb_to_hsi([0.0, 0.0, 1.0]);
    assert!(b.hue_defined && close(b.h, 2.0 / 3.0) && close(b.s, 1.0) && close(b.i, 1.0 / 3.0));
    // Yellow (1,1,0): num = 0.5, den = 1, θ = π/3 -> H = 1/6; S = 1; I = 2/3.
    let y = rgb_to_hsi([1.0, 1.0, 0.0]);
    assert!(close(y.h, 1.0 / 6.0) && close(y.s, 1.0) && close(y.i, 2.0 / 3.0));
    // (0.8, 0.4, 0.2): num = 0.5(0.4 + 0.6) = 0.5; den = √(0.16 + 0.6·0.2) = √0.28;
    // S = 1 − 3·0.2/1.4; I = 1.4/3.
    let o = rgb_to_hsi([0.8, 0.4, 0.2]);
    let th = (0.5 / 0.28f64.sqrt()).acos();
    assert!(
        close(o.h, th / (2.0 * PI)),
        "{} vs {}",
        o.h,
        th / (2.0 * PI)
    );
    assert!(close(o.s, 1.0 - 0.6 / 1.4) && close(o.i, 1.4 / 3.0));
}

#[test]
fn hsi_of_greys_white_and_black_is_masked() {
    for v in [1.0, 0.5, 0.2, 1.0 / 255.0] {
        let h = rgb_to_hsi([v, v, v]);
        assert!(!h.hue_defined, "grey {v}");
        assert_eq!(h.h, 0.0);
        assert!(close(h.s, 0.0), "grey {v}: S {}", h.s);
        assert!(close(h.i, v));
    }
    let k = rgb_to_hsi([0.0, 0.0, 0.0]);
    assert!(!k.hue_defined && k.h == 0.0 && k.s == 0.0 && k.i == 0.0);
    // Nearly grey but not quite: the hue is defined and finite.
    let n = rgb_to_hsi([0.5, 0.5, 0.5 + 1e-6]);
    assert!(n.hue_defined && n.h.is_finite() && (0.0..1.0).contains(&n.h));
}

#[test]
fn hue_is_continuous_around_the_wheel() {
    // Sweep the fully saturated hue circle in 3600 steps: consecutive hues differ by about
    // 1/3600 (circularly), never jump, and increase through red to green to blue.
    let steps = 3600;
    let wheel = |t: f64| -> [f64; 3] {
        // Piecewise-linear RGB wheel through R, Y, G, C, B, M.
        let k = t * 6.0;
        let f = k - k.floor();
        match k.floor() as i64 {
            0 => [1.0, f, 0.0],
            1 => [1.0 - f, 1.0, 0.0],
            2 => [0.0, 1.0, f],
            3 => [0.0, 1.0 - f, 1.0],
            4 => [f, 0.0, 1.0],
            _ => [1.0, 0.0, 1.0 - f],
        }
    };
    let mut prev = rgb_to_hsi(wheel(0.0)).h;
    let mut total = 0.0;
    for s in 1..=steps {
        let h = rgb_to_hsi(wheel((s % steps) as f64 / steps as f64)).h;
        assert!((0.0..1.0).contains(&h));
        let mut d = h - prev;
        if d < -0.5 {
            d += 1.0;
        }
        assert!(d > 0.0 && d < 3.0 / steps as f64, "step {s}: {prev} -> {h}");
        total += d;
        prev = h;
    }
    assert!((total - 1.0).abs() < 1e-9, "one full turn, got {total}");
}

#[test]
fn color_fpfh_layout_is_rgb_hsi_then_33_bins() {
    let mut f = [0.0; 33];
    for (b, v) in f.iter_mut().enumerate() {
        *v = (b + 1) as f64;
    }
    let rgb = [0.8, 0.4, 0.2];
    let hsi = rgb_to_hsi(rgb);
    let x = color_fpfh_vector(rgb, &hsi, &f, false);
    assert_eq!(x.len(), COLOR_FPFH_DIM);
    assert_eq!(COLOR_FPFH_DIM, 39);
    assert_eq!(&x[..3], &rgb);
    assert_eq!([x[3], x[4], x[5]], [hsi.h, hsi.s, hsi.i]);
    assert_eq!(&x[6..], &f);
    // Stage 1: each 11-bin block divided by its sum (1..11 sums to 66, 12..22 to 187, 23..33
    // to 308).
    let y = color_fpfh_vector(rgb, &hsi, &f, true);
    assert!(close(y[6], 1.0 / 66.0) && close(y[6 + 11], 12.0 / 187.0));
    assert!(close(y[38], 33.0 / 308.0));
    let z = normalize_fpfh_blocks(&[0.0; 33]);
    assert_eq!(z, [0.0; 33]);
}

fn synthetic_cloud() -> PointCloud {
    // A bumpy 30×30 sheet, red on the left and green on the right, normals from the surface.
    let mut cloud = PointCloud::default();
    let mut colors = Vec::new();
    let mut normals = Vec::new();
    for i in 0..30 {
        for j in 0..30 {
            let (x, y) = (i as f64 * 0.004, j as f64 * 0.004);
            let z = 0.01 * (x * 60.0).sin() * (y * 45.0).cos();
            cloud.positions.push([x, y, z]);
            let (dx, dy) = (
                0.01 * 60.0 * (x * 60.0).cos() * (y * 45.0).cos(),
                -0.01 * 45.0 * (x * 60.0).sin() * (y * 45.0).sin(),
            );
            let l = (dx * dx + dy * dy + 1.0).sqrt();
            normals.push([-dx / l, -dy / l, 1.0 / l]);
            colors.push(if i < 15 {
                [0.9, 0.1, 0.1]
            } else {
                [0.1, 0.8, 0.2]
            });
        }
    }
    cloud.colors = Some(colors);
    cloud.normals = Some(normals);
    cloud
}

#[test]
fn color_fpfh_per_keypoint_combines_colour_and_normalised_fpfh() {
    let cloud = synthetic_cloud();
    let index = NeighborIndex::from_cloud(&cloud).unwrap();
    let kp = vec![31, 465, 880];
    let search = Search::Hybrid {
        radius: 0.02,
        max_nn: 100,
    };
    let params = ColorFpfhParams {
        fpfh: FpfhParams {
            search,
            ..Default::default()
        },
        ..Default::default()
    };
    let r = compute_color_fpfh(&cloud, &index, &kp, &params).unwrap();
    assert_eq!(r.keypoints, kp);
    let normals = cloud.normals.as_ref().unwrap();
    let colors = cloud.colors.as_ref().unwrap();
    for (fpfh_conv, scale) in [
        (FpfhConvention::Open3d, 200.0),
        (FpfhConvention::Pcl, 100.0),
    ] {
        let p = FpfhParams {
            search,
            convention: fpfh_conv,
            keep_spfh: false,
        };
        let f = compute_fpfh(&cloud.positions, normals, &index, &p, Some(&kp)).unwrap();
        let pr = ColorFpfhParams { fpfh: p, ..params };
        let d = compute_color_fpfh(&cloud, &index, &kp, &pr).unwrap();
        for k in 0..kp.len() {
            let x = &d.descriptors[k];
            assert_eq!(&x[..3], &colors[kp[k]]);
            // Stage 1 makes each block sum to 1 whatever the convention's scale.
            for b in 0..33 {
                assert!((x[6 + b] - f.features[k][b] / scale).abs() < 1e-12);
            }
            // The two conventions differ, but the colour part does not.
            assert_eq!(&x[..6], &r.descriptors[k][..6]);
        }
    }
    assert!(r.hue_defined.iter().all(|&h| h));
    // Keypoint 31 (red side): H = 0 (red), keypoint 880 (green side) H near 0.37.
    assert!(r.descriptors[0][3] < 1e-12);
    assert!((r.descriptors[2][3] - rgb_to_hsi([0.1, 0.8, 0.2]).h).abs() < 1e-12);
}

#[test]
fn neighbourhood_colour_is_the_mean_and_averages_hue_as_an_angle() {
    let cloud = synthetic_cloud();
    let index = NeighborIndex::from_cloud(&cloud).unwrap();
    let colors = cloud.colors.as_ref().unwrap();
    // Row 14·30 + 15 = 435 lies on the red/green border (column 14 is red, 15 green): its nine
    // nearest neighbours mix both.
    let search = Search::Knn(9);
    let c = keypoint_colors(
        &cloud.positions,
        colors,
        &index,
        &[435, 0],
        ColorSupport::Neighborhood(search),
    )
    .unwrap();
    let (nb, _) = index.search(&cloud.positions[435], search);
    let n = nb.len() as f64;
    let mut mean = [0.0; 3];
    for &j in &nb {
        for k in 0..3 {
            mean[k] += colors[j][k] / n;
        }
    }
    for (got, want) in c[0].rgb.iter().zip(&mean) {
        assert!((got - want).abs() < 1e-12);
    }
    // Hue: circular mean of the red (0) and green hues in the neighbourhood.
    let hg = rgb_to_hsi([0.1, 0.8, 0.2]).h * 2.0 * PI;
    let n_green = nb.iter().filter(|&&j| j / 30 >= 15).count() as f64;
    let n_red = n - n_green;
    let want = (n_green * hg.sin()).atan2(n_red + n_green * hg.cos()) / (2.0 * PI);
    assert!(n_green > 0.0 && n_red > 0.0);
    assert!(
        (c[0].hsi.h - want).abs() < 1e-12,
        "{} vs {want}",
        c[0].hsi.h
    );
    // Point support: the keypoint's own colour.
    let p = keypoint_colors(
        &cloud.positions,
        colors,
        &index,
        &[435],
        ColorSupport::Point,
    )
    .unwrap();
    assert_eq!(p[0].rgb, colors[435]);
}

#[test]
fn segment_aggregation_keypoint_samples_and_pooling() {
    let mut a = [0.0; 39];
    let mut b = [0.0; 39];
    for k in 0..39 {
        a[k] = k as f64;
        b[k] = k as f64 + 2.0;
    }
    let seg0 = [a, b];
    let seg1 = [a];
    let segs = [
        SegmentDescriptors {
            descriptors: &seg0,
            label: 0,
        },
        SegmentDescriptors {
            descriptors: &seg1,
            label: 2,
        },
    ];
    // Option A: every keypoint a sample with its segment's label and group.
    let s = segment_samples(&segs, SegmentAggregation::KeypointSamples).unwrap();
    assert_eq!(s.labels, vec![0, 0, 2]);
    assert_eq!(s.groups, vec![0, 0, 1]);
    assert!(s.features.iter().all(|f| f.len() == 39));
    // Option B: mean ⊕ std = 78-D (79 with log(n+1)); one keypoint gives std 0.
    let agg = SegmentAggregation::Pooled { log_count: false };
    let p = segment_samples(&segs, agg).unwrap();
    assert_eq!(agg.dim(), 78);
    assert_eq!(p.features[0].len(), 78);
    assert!(close(p.features[0][5], 6.0) && close(p.features[0][39 + 5], 1.0));
    assert!(p.features[1][39..].iter().all(|&v| v == 0.0));
    let q = pooled_descriptor(&seg0, true).unwrap();
    assert_eq!(q.len(), 79);
    assert!(close(q[78], 3f64.ln()));
    assert!(pooled_descriptor(&[], false).is_err());
    let empty: [[f64; 39]; 0] = [];
    let bad = [SegmentDescriptors {
        descriptors: &empty,
        label: 1,
    }];
    assert!(segment_samples(&bad, SegmentAggregation::KeypointSamples).is_err());
}

#[test]
fn segment_vote_majority_then_probability_then_lowest_class() {
    // Oracle A: unanimous keypoints give that class.
    assert_eq!(vote_segment(&[1, 1, 1], None, 3).unwrap().class, 1);
    assert_eq!(vote_segment(&[2, 0, 2], None, 3).unwrap().class, 2);
    // Tie 1:1 without probabilities -> lowest class index.
    assert_eq!(vote_segment(&[2, 1], None, 3).unwrap().class, 1);
    // Tie broken by the summed probability.
    let probs = vec![vec![0.1, 0.2, 0.7], vec![0.2, 0.6, 0.2]];
    let v = vote_segment(&[2, 1], Some(&probs), 3).unwrap();
    assert_eq!(v.class, 2);
    assert_eq!(v.votes, vec![0, 1, 1]);
    let mp = v.mean_probability.unwrap();
    assert!(close(mp[2], 0.45) && close(mp[1], 0.4));
    assert!(vote_segment(&[], None, 3).is_err());
    assert!(vote_segment(&[3], None, 3).is_err());
    // Per-segment votes from groups.
    let votes = vote_segments(&[0, 1, 0, 1, 1], 2, &[0, 2, 0, 1, 2], None, 3).unwrap();
    assert_eq!(votes[0].class, 0);
    assert_eq!(votes[1].class, 2);
    assert!(vote_segments(&[0, 3], 2, &[0, 0], None, 3).is_err());
}

#[test]
fn color_fpfh_errors_name_the_missing_input() {
    let mut cloud = synthetic_cloud();
    let index = NeighborIndex::from_cloud(&cloud).unwrap();
    let p = ColorFpfhParams::default();
    cloud.colors = None;
    let e = compute_color_fpfh(&cloud, &index, &[0], &p).unwrap_err();
    assert!(e.to_string().contains("colour"), "{e}");
    let mut cloud = synthetic_cloud();
    cloud.normals = None;
    let e = compute_color_fpfh(&cloud, &index, &[0], &p).unwrap_err();
    assert!(e.to_string().contains("normals"), "{e}");
}
