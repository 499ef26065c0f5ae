//! VFH-308 (ALGORITHMS.md §7.3): dimensions and block sums, a hand-computed two-point case,
//! invariance to point order and to rotation about the viewing axis through the centroid, and
//! (ignored, needs PCL's `pcl_vfh_estimation`) equality with PCL 1.13 under its flags.

use pomona::features::vfh::{VFH_DIM, VfhParams, vfh};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A bumpy patch about 1 m in front of the origin with normals facing it, `n` points.
fn bumpy_patch(n: usize, seed: u64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pts = Vec::with_capacity(n);
    let mut nrm = Vec::with_capacity(n);
    for _ in 0..n {
        let (x, y): (f64, f64) = (rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05));
        let z = 1.0 + 0.02 * (20.0 * x).sin() + 3.0 * y * y;
        // Surface normal of z = f(x, y), oriented toward the origin (−z).
        let (fx, fy) = (0.4 * (20.0 * x).cos(), 6.0 * y);
        let l = (fx * fx + fy * fy + 1.0).sqrt();
        pts.push([x + 0.1, y - 0.05, z]);
        nrm.push([fx / l, fy / l, -1.0 / l]);
    }
    (pts, nrm)
}

fn l1(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum()
}

#[test]
fn dimension_and_block_sums() {
    let (pts, nrm) = bumpy_patch(400, 1);
    let rows: Vec<usize> = (0..pts.len()).collect();
    let h = vfh(&pts, &nrm, &rows, [0.0; 3], &VfhParams::default()).unwrap();
    assert_eq!(h.len(), VFH_DIM);
    assert!(h.iter().all(|v| v.is_finite() && *v >= 0.0));
    // No point sits at the centroid, so every pair is valid: each angle block sums to
    // 100·N/(N − 1); the distance block is empty; the viewpoint block sums to 100.
    let want = 100.0 * 400.0 / 399.0;
    for b in 0..3 {
        let s: f64 = h[45 * b..45 * (b + 1)].iter().sum();
        assert!((s - want).abs() < 1e-9, "block {b} sums to {s}");
    }
    assert!(h[135..180].iter().all(|&v| v == 0.0));
    let vp: f64 = h[180..].iter().sum();
    assert!((vp - 100.0).abs() < 1e-9);
    // With size_component the distance block fills too.
    let p = VfhParams {
        size_component: true,
        ..Default::default()
    };
    let h = vfh(&pts, &nrm, &rows, [0.0; 3], &p).unwrap();
    let s: f64 = h[135..180].iter().sum();
    assert!((s - want).abs() < 1e-9);
}

#[test]
fn two_points_by_hand() {
    // p0 = (−1, 0, 1), p1 = (1, 0, 1), both normals (0, 0, −1), viewpoint at the origin.
    // c = (0, 0, 1), n_c = (0, 0, −1). Pair (c, p0): d = (−1, 0, 0), a1 = a2 = 0 (no swap),
    // u = n_c, v = d × u = (0, −1, 0), w = u × v = (−1, 0, 0): f2 = v·n = 0,
    // f1 = atan2(w·n, u·n) = atan2(0, 1) = 0, f3 = a1 = 0; the same for p1.
    // Bins floor(45·π/2π) = floor(22.5) = 22 for f1 and floor(45·0.5) = 22 for f2, f3;
    // increment 100/(N − 1) = 100 per pair, so 200 at 22, 67 and 112.
    // Viewpoint: d_vp = (0, 0, −1), n·d_vp = 1, β = 1 → bin 127, 2 × 100/2 = 100.
    let pts = [[-1.0, 0.0, 1.0], [1.0, 0.0, 1.0]];
    let nrm = [[0.0, 0.0, -1.0]; 2];
    let h = vfh(&pts, &nrm, &[0, 1], [0.0; 3], &VfhParams::default()).unwrap();
    let mut want = vec![0.0; VFH_DIM];
    want[22] = 200.0;
    want[67] = 200.0;
    want[112] = 200.0;
    want[180 + 127] = 100.0;
    assert_eq!(h, want);
    // PCL's homogeneous direction (0, 0, −1, −1)/√2: n·d = 1/√2, β = 0.8536 → bin 109.
    let h = vfh(&pts, &nrm, &[0, 1], [0.0; 3], &VfhParams::pcl_1_13()).unwrap();
    assert_eq!(h[180 + 109], 100.0);
    assert_eq!(h[180 + 127], 0.0);
}

#[test]
fn invariant_to_point_order() {
    let (pts, nrm) = bumpy_patch(300, 2);
    let rows: Vec<usize> = (0..pts.len()).collect();
    let mut rev = rows.clone();
    rev.reverse();
    let a = vfh(&pts, &nrm, &rows, [0.0; 3], &VfhParams::default()).unwrap();
    let b = vfh(&pts, &nrm, &rev, [0.0; 3], &VfhParams::default()).unwrap();
    // The centroid sums differ by rounding only: at most a rare bin flip of one increment.
    assert!(
        l1(&a, &b) <= 2.0 * 100.0 / 299.0 + 1e-9,
        "L1 {}",
        l1(&a, &b)
    );
}

#[test]
fn invariant_to_rotation_about_the_viewing_axis() {
    let (pts, nrm) = bumpy_patch(500, 3);
    let rows: Vec<usize> = (0..pts.len()).collect();
    let a = vfh(&pts, &nrm, &rows, [0.0; 3], &VfhParams::default()).unwrap();
    // Rotate points (about c) and normals about the axis from c to the viewpoint.
    let n = pts.len() as f64;
    let c = pts
        .iter()
        .fold([0.0; 3], |s, p| [s[0] + p[0], s[1] + p[1], s[2] + p[2]]);
    let c = c.map(|v| v / n);
    let l = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
    let k = [-c[0] / l, -c[1] / l, -c[2] / l];
    let rot = |v: [f64; 3], t: f64| {
        // Rodrigues: v cos t + (k × v) sin t + k (k·v)(1 − cos t).
        let kv = k[0] * v[0] + k[1] * v[1] + k[2] * v[2];
        let kx = [
            k[1] * v[2] - k[2] * v[1],
            k[2] * v[0] - k[0] * v[2],
            k[0] * v[1] - k[1] * v[0],
        ];
        [0, 1, 2].map(|i| v[i] * t.cos() + kx[i] * t.sin() + k[i] * kv * (1.0 - t.cos()))
    };
    for t in [0.7, 2.1, -1.3] {
        let p2: Vec<[f64; 3]> = pts
            .iter()
            .map(|p| {
                let r = rot([p[0] - c[0], p[1] - c[1], p[2] - c[2]], t);
                [r[0] + c[0], r[1] + c[1], r[2] + c[2]]
            })
            .collect();
        let n2: Vec<[f64; 3]> = nrm.iter().map(|m| rot(*m, t)).collect();
        let b = vfh(&p2, &n2, &rows, [0.0; 3], &VfhParams::default()).unwrap();
        // Equal up to a few bin-edge flips (each moves one increment of ~0.2 or 0.25).
        let d = l1(&a, &b);
        assert!(d < 3.0, "rotation {t}: L1 {d}");
    }
}

#[test]
fn bad_input_is_an_error() {
    let pts = [[0.0; 3], [1.0, 0.0, 0.0]];
    let nrm = [[0.0, 0.0, 1.0], [f64::NAN; 3]];
    // Only one point with a finite normal.
    assert!(vfh(&pts, &nrm, &[0, 1], [0.0; 3], &VfhParams::default()).is_err());
    // Row out of range.
    assert!(vfh(&pts, &nrm, &[0, 5], [0.0; 3], &VfhParams::default()).is_err());
    // Length mismatch.
    assert!(vfh(&pts, &nrm[..1], &[0], [0.0; 3], &VfhParams::default()).is_err());
}

/// PCL 1.13 `pcl_vfh_estimation` on the same cloud (written as ASCII PCD, float32 values), with
/// our PCL flags on. PCL computes in float32, so bins may flip where a feature sits within
/// float32 rounding of an edge; we require L1 ≤ 2 increments and every bin within one
/// increment. Run with `cargo test --release --test features_vfh -- --ignored`.
#[test]
#[ignore = "needs PCL's pcl_vfh_estimation (Debian pcl-tools)"]
fn equals_pcl_vfh_estimation() {
    let dir = std::env::temp_dir().join(format!("pomona_vfh_peer_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (seed, n) in [(11u64, 500usize), (12, 2000)] {
        let (pts, nrm) = bumpy_patch(n, seed);
        // Round to f32 first so both sides read identical values.
        let r32 = |v: f64| f64::from(v as f32);
        let pts: Vec<[f64; 3]> = pts.iter().map(|p| p.map(r32)).collect();
        let nrm: Vec<[f64; 3]> = nrm.iter().map(|p| p.map(r32)).collect();
        let mut s = format!(
            "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z normal_x normal_y normal_z\nSIZE 4 4 4 4 4 4\n\
             TYPE F F F F F F\nCOUNT 1 1 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n\
             POINTS {n}\nDATA ascii\n"
        );
        for (p, m) in pts.iter().zip(&nrm) {
            s += &format!(
                "{} {} {} {} {} {}\n",
                p[0] as f32, p[1] as f32, p[2] as f32, m[0] as f32, m[1] as f32, m[2] as f32
            );
        }
        let inp = dir.join("in.pcd");
        let out = dir.join("out.pcd");
        std::fs::write(&inp, s).unwrap();
        let st = std::process::Command::new("pcl_vfh_estimation")
            .arg(&inp)
            .arg(&out)
            .output()
            .expect("pcl_vfh_estimation runs");
        assert!(
            st.status.success(),
            "{}",
            String::from_utf8_lossy(&st.stderr)
        );
        let text = std::fs::read_to_string(&out).unwrap();
        let data = text.split("DATA ascii").nth(1).expect("ascii PCD");
        let peer: Vec<f64> = data
            .split_whitespace()
            .map(|t| t.parse().unwrap())
            .collect();
        assert_eq!(peer.len(), VFH_DIM);
        let rows: Vec<usize> = (0..n).collect();
        let ours = vfh(&pts, &nrm, &rows, [0.0; 3], &VfhParams::pcl_1_13()).unwrap();
        let incr = 100.0 / (n as f64 - 1.0);
        let d = l1(&ours, &peer);
        let worst = ours
            .iter()
            .zip(&peer)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f64, f64::max);
        eprintln!("n = {n}: L1 {d:.3e}, max |Δ| {worst:.3e} (increment {incr:.3})");
        assert!(d <= 2.0 * incr + 1e-3, "n = {n}: L1 {d}");
        assert!(worst <= incr + 1e-3, "n = {n}: max {worst}");
        // The spec's default binning differs from PCL 1.13's (f2, f3 blocks).
        let spec = vfh(&pts, &nrm, &rows, [0.0; 3], &VfhParams::default()).unwrap();
        assert!(l1(&spec[45..135], &peer[45..135]) > 10.0);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
