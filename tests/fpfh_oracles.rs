//! FPFH against the Open3D 0.20 and PCL 1.13 oracles on fragment.pcd (oracles a7 and a8 of
//! ../shared/oracles/README.md; ALGORITHMS.md §5.5).
//!
//! The cloud's own normals (float32 in input.ply) are injected, as the oracle did. Histograms are
//! computed for the 5000 stored query rows only, over the whole cloud's neighbourhoods (the
//! library computes SPFHs just for the queries and their neighbours).

mod common;

use pomona::features::fpfh::{FPFH_DIM, FpfhConvention, FpfhParams, FpfhResult, compute_fpfh};
use pomona::search::{NeighborIndex, Search};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

struct Fixture {
    dir: PathBuf,
    positions: Vec<[f64; 3]>,
    normals: Vec<[f64; 3]>,
    index: NeighborIndex,
    query: Vec<usize>,
}

fn fixture(test: &str) -> Option<&'static Fixture> {
    static FIX: OnceLock<Option<Fixture>> = OnceLock::new();
    let shared = common::shared_dir(test)?;
    FIX.get_or_init(|| {
        let dir = shared.join("oracles/a_fragment");
        let cloud = pomona::io::read_cloud(&dir.join("input.ply")).expect("read input.ply");
        let normals = cloud.normals.clone().expect("input.ply has normals");
        assert_eq!(cloud.len(), 113_662);
        let index = NeighborIndex::new(&cloud.positions).expect("index");
        let (q, _) = common::npy_i64(&dir.join("fpfh_query_idx.npy"));
        let query = q.into_iter().map(|v| v as usize).collect();
        Some(Fixture {
            dir,
            positions: cloud.positions,
            normals,
            index,
            query,
        })
    })
    .as_ref()
}

fn rows33(path: &Path) -> Vec<[f64; FPFH_DIM]> {
    let (v, s) = common::npy_f64(path);
    assert_eq!(s, vec![5000, FPFH_DIM], "{path:?}");
    v.chunks_exact(FPFH_DIM)
        .map(|c| {
            let mut r = [0.0; FPFH_DIM];
            r.copy_from_slice(c);
            r
        })
        .collect()
}

fn max_abs(a: &[f64; FPFH_DIM], b: &[f64; FPFH_DIM]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn run(fx: &Fixture, search: Search, convention: FpfhConvention) -> FpfhResult {
    let params = FpfhParams {
        search,
        convention,
        keep_spfh: true,
    };
    let t = std::time::Instant::now();
    let r = compute_fpfh(
        &fx.positions,
        &fx.normals,
        &fx.index,
        &params,
        Some(&fx.query),
    )
    .expect("compute_fpfh");
    eprintln!(
        "{search} {convention:?}: {} queries, {} SPFHs, {:.2} s",
        r.features.len(),
        r.n_spfh,
        t.elapsed().as_secs_f64()
    );
    assert_eq!(r.indices, fx.query);
    r
}

/// Open3D convention vs `fpfh_o3d_*` per bin; returns (max |Δ| over rows not excluded, the
/// fraction of all rows within 1e-9).
fn check_o3d(
    fx: &Fixture,
    ours: &FpfhResult,
    oracle: &str,
    excluded: &HashSet<usize>,
) -> (f64, f64) {
    let want = rows33(&fx.dir.join(oracle));
    let mut worst = 0.0f64;
    let mut ok = 0usize;
    for (k, (a, b)) in ours.features.iter().zip(&want).enumerate() {
        let d = max_abs(a, b);
        if d <= 1e-9 {
            ok += 1;
        }
        if !excluded.contains(&fx.query[k]) {
            worst = worst.max(d);
        }
        // Blocks of the Open3D convention sum to 200 (no query row is isolated here).
        for blk in a.chunks_exact(11) {
            let s: f64 = blk.iter().sum();
            assert!((s - 200.0).abs() < 1e-9, "row {k}: block sum {s}");
        }
    }
    let frac = ok as f64 / want.len() as f64;
    eprintln!("{oracle}: max |Δ| {worst:.3e} (tie-free rows), {frac:.4} of rows within 1e-9");
    (worst, frac)
}

/// PCL identity (a8): our own-SPFH vs `spfh_*` (≤ 1e-9), (ours_o3d − SPFH) and our PCL
/// convention vs `fpfh_pcl_*` (per-row max |Δ| ≤ 0.1 on ≥ 99 % of rows).
fn check_pcl(
    fx: &Fixture,
    o3d: &FpfhResult,
    pcl: &FpfhResult,
    tag: &str,
    excluded: &HashSet<usize>,
) {
    let spfh = rows33(&fx.dir.join(format!("spfh_{tag}.npy")));
    let want = rows33(&fx.dir.join(format!("fpfh_pcl_{tag}.npy")));
    let mut spfh_worst = 0.0f64;
    let (mut ok_diff, mut ok_pcl) = (0usize, 0usize);
    let (mut worst_diff, mut worst_pcl) = (0.0f64, 0.0f64);
    for k in 0..want.len() {
        if !excluded.contains(&fx.query[k]) {
            spfh_worst = spfh_worst.max(max_abs(&o3d.spfh[k], &spfh[k]));
        }
        let mut diff = [0.0; FPFH_DIM];
        for ((d, f), s) in diff.iter_mut().zip(&o3d.features[k]).zip(&o3d.spfh[k]) {
            *d = f - s;
        }
        let d1 = max_abs(&diff, &want[k]);
        let d2 = max_abs(&pcl.features[k], &want[k]);
        ok_diff += usize::from(d1 <= 0.1);
        ok_pcl += usize::from(d2 <= 0.1);
        worst_diff = worst_diff.max(d1);
        worst_pcl = worst_pcl.max(d2);
        for blk in pcl.features[k].chunks_exact(11) {
            let s: f64 = blk.iter().sum();
            assert!((s - 100.0).abs() < 1e-9, "PCL row {k}: block sum {s}");
        }
    }
    let n = want.len() as f64;
    let (f1, f2) = (ok_diff as f64 / n, ok_pcl as f64 / n);
    eprintln!(
        "{tag}: SPFH vs spfh_{tag} max |Δ| {spfh_worst:.3e}; (O3D − SPFH) vs PCL: {f1:.4} of rows \
         ≤ 0.1 (max {worst_diff:.3}); Pcl convention vs PCL: {f2:.4} ≤ 0.1 (max {worst_pcl:.3})"
    );
    assert!(spfh_worst <= 1e-9, "SPFH vs spfh_{tag}: {spfh_worst:e}");
    assert!(f1 >= 0.99, "(O3D − SPFH) vs fpfh_pcl_{tag}: {f1}");
    assert!(f2 >= 0.99, "Pcl convention vs fpfh_pcl_{tag}: {f2}");
}

#[test]
fn fpfh_radius_5cm_equals_open3d_and_pcl_identity() {
    let Some(fx) = fixture("fpfh_radius_5cm_equals_open3d_and_pcl_identity") else {
        return;
    };
    let s = Search::Radius(0.05);
    let o3d = run(fx, s, FpfhConvention::Open3d);
    let none = HashSet::new();
    let (worst, frac) = check_o3d(fx, &o3d, "fpfh_o3d_radius0.05.npy", &none);
    assert!(worst <= 1e-9, "radius 0.05 vs Open3D: max |Δ| {worst:e}");
    assert_eq!(frac, 1.0);
    let pcl = run(fx, s, FpfhConvention::Pcl);
    check_pcl(fx, &o3d, &pcl, "radius0.05", &none);
}

/// Query rows whose Hybrid(r, m) histogram depends on how an exact distance tie at the m-th
/// neighbour is broken: the row itself or one of its neighbours has d²₍m₎ = d²₍m+1₎ < r².
/// Open3D (nanoflann) keeps the tied point it visits first; we keep the lower index.
fn hybrid_tie_affected(fx: &Fixture, radius: f64, max_nn: usize) -> HashSet<usize> {
    let r2 = radius * radius;
    let mut buf = pomona::search::NeighborBuf::new();
    let tie = |i: usize, buf: &mut pomona::search::NeighborBuf| {
        fx.index
            .search_into(&fx.positions[i], Search::Knn(max_nn + 1), buf);
        let d = &buf.sq_dists;
        d.len() == max_nn + 1 && d[max_nn - 1] == d[max_nn] && d[max_nn - 1] < r2
    };
    let s = Search::Hybrid { radius, max_nn };
    let mut out = HashSet::new();
    for &q in &fx.query {
        let (nb, _) = fx.index.search(&fx.positions[q], s);
        if nb.iter().any(|&j| tie(j, &mut buf)) {
            out.insert(q);
        }
    }
    out
}

#[test]
fn fpfh_hybrid_5cm_100_equals_open3d() {
    let Some(fx) = fixture("fpfh_hybrid_5cm_100_equals_open3d") else {
        return;
    };
    let (radius, max_nn) = (0.05, 100);
    let s = Search::Hybrid { radius, max_nn };
    let o3d = run(fx, s, FpfhConvention::Open3d);
    // Kinect depth is quantised, so exact ties at the 100th neighbour occur (as at the 30th for
    // kNN 30): those rows follow the §5.5 relaxed rule, every other row must match to 1e-9.
    let ties = hybrid_tie_affected(fx, radius, max_nn);
    eprintln!(
        "hybrid: {} query rows touched by a tie at the {max_nn}th neighbour",
        ties.len()
    );
    assert!(ties.len() <= 50, "{} tie rows", ties.len());
    let (worst, frac) = check_o3d(fx, &o3d, "fpfh_o3d_hybrid0.05_100.npy", &ties);
    assert!(
        worst <= 1e-9,
        "hybrid vs Open3D on tie-free rows: max |Δ| {worst:e}"
    );
    assert!(
        frac >= 0.999,
        "hybrid vs Open3D: {frac} of rows within 1e-9"
    );
}

#[test]
fn fpfh_knn30_equals_open3d_on_tie_free_rows_and_pcl_identity() {
    let Some(fx) = fixture("fpfh_knn30_equals_open3d_on_tie_free_rows_and_pcl_identity") else {
        return;
    };
    let (ties, _) = common::npy_i64(&fx.dir.join("knn30_tie_affected_idx.npy"));
    let ties: HashSet<usize> = ties.into_iter().map(|v| v as usize).collect();
    assert_eq!(ties.len(), 87);
    let s = Search::Knn(30);
    let o3d = run(fx, s, FpfhConvention::Open3d);
    let (worst, frac) = check_o3d(fx, &o3d, "fpfh_o3d_knn30.npy", &ties);
    assert!(
        worst <= 1e-9,
        "kNN 30 vs Open3D on tie-free rows: max |Δ| {worst:e}"
    );
    assert!(
        frac >= 0.999,
        "kNN 30 vs Open3D: {frac} of rows within 1e-9"
    );
    let pcl = run(fx, s, FpfhConvention::Pcl);
    check_pcl(fx, &o3d, &pcl, "knn30", &ties);
}

#[test]
fn fpfh_subset_equals_full_cloud_computation() {
    // §5.5 item 4: SPFH restricted to the queries' neighbourhoods gives the full-cloud values.
    let Some(fx) = fixture("fpfh_subset_equals_full_cloud_computation") else {
        return;
    };
    let n = 20_000;
    let pos = &fx.positions[..n];
    let nrm = &fx.normals[..n];
    let idx = NeighborIndex::new(pos).expect("index");
    let params = FpfhParams {
        search: Search::Hybrid {
            radius: 0.02,
            max_nn: 50,
        },
        ..Default::default()
    };
    let full = compute_fpfh(pos, nrm, &idx, &params, None).expect("full");
    let q: Vec<usize> = vec![17, 5, 19_999, 5, 0, 12_345];
    let sub = compute_fpfh(pos, nrm, &idx, &params, Some(&q)).expect("subset");
    assert_eq!(sub.indices, q);
    assert!(sub.n_spfh < n);
    for (k, &r) in q.iter().enumerate() {
        assert_eq!(sub.features[k], full.features[r], "row {r}");
        assert_eq!(sub.neighbor_counts[k], full.neighbor_counts[r]);
    }
}

#[test]
fn fpfh_is_rigidly_invariant() {
    // §5.5 oracle (b): rotating and translating points and normals keeps the features.
    let Some(fx) = fixture("fpfh_is_rigidly_invariant") else {
        return;
    };
    let n = 5_000;
    let pos = &fx.positions[..n];
    let nrm = &fx.normals[..n];
    let (c, s) = (0.6f64.cos(), 0.6f64.sin());
    let rot = |v: &[f64; 3]| [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]];
    let pos2: Vec<[f64; 3]> = pos
        .iter()
        .map(|p| {
            let r = rot(p);
            [r[0] + 0.3, r[1] - 1.0, r[2] + 2.0]
        })
        .collect();
    let nrm2: Vec<[f64; 3]> = nrm.iter().map(rot).collect();
    let params = FpfhParams {
        search: Search::Knn(20),
        ..Default::default()
    };
    let a = compute_fpfh(pos, nrm, &NeighborIndex::new(pos).unwrap(), &params, None).unwrap();
    let b = compute_fpfh(
        &pos2,
        &nrm2,
        &NeighborIndex::new(&pos2).unwrap(),
        &params,
        None,
    )
    .unwrap();
    let close = a
        .features
        .iter()
        .zip(&b.features)
        .filter(|(x, y)| max_abs(x, y) <= 1e-9)
        .count();
    let frac = close as f64 / n as f64;
    eprintln!("rigid invariance: {frac:.4} of rows within 1e-9");
    // Edge flips (a feature exactly on a bin edge, or a swap-test tie) may move a few rows.
    assert!(frac >= 0.98, "{frac}");
}

/// The whole-cloud radius path of `compute_fpfh` (each pair evaluated once for both points)
/// against the per-query path, bit for bit. Needs no shared data.
#[test]
fn fpfh_symmetric_radius_pass_equals_per_point_pass() {
    // The whole-cloud radius path (each pair once) against the per-query path (all rows
    // given as a query list), bit for bit, on a noisy patch with duplicated points and
    // exactly equal normals (swap-test ties), under both conventions.
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut pts = Vec::new();
    let mut nrm = Vec::new();
    for k in 0..3000 {
        let (x, y): (f64, f64) = (rng.random_range(0.0..0.2), rng.random_range(0.0..0.2));
        let z = 0.02 * (20.0 * x).sin() + rng.random_range(-0.002..0.002);
        let n: [f64; 3] = if k % 5 == 0 {
            [0.0, 0.0, 1.0]
        } else {
            let v: [f64; 3] = [
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                1.0,
            ];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            [v[0] / l, v[1] / l, v[2] / l]
        };
        pts.push([x, y, z]);
        nrm.push(n);
        if k % 97 == 0 {
            pts.push([x, y, z]);
            nrm.push(n);
        }
    }
    let idx = NeighborIndex::new(&pts).unwrap();
    let all: Vec<usize> = (0..pts.len()).collect();
    for convention in [FpfhConvention::Open3d, FpfhConvention::Pcl] {
        let params = FpfhParams {
            search: Search::Radius(0.02),
            convention,
            keep_spfh: true,
        };
        let sym = compute_fpfh(&pts, &nrm, &idx, &params, None).unwrap();
        let per = compute_fpfh(&pts, &nrm, &idx, &params, Some(&all)).unwrap();
        assert!(sym.neighbor_counts.iter().sum::<usize>() > 50 * pts.len());
        assert_eq!(sym.neighbor_counts, per.neighbor_counts);
        assert_eq!(sym.spfh, per.spfh, "{convention:?}");
        assert_eq!(sym.features, per.features, "{convention:?}");
    }
}
