//! Peer tests of the pre-processing filters against ../shared/oracles/a_fragment (rows a1–a4 of
//! its README): Open3D and PCL voxel grids, Open3D and PCL statistical outlier removal, on the
//! real fragment.pcd cloud (113,662 points).

mod common;

use common::{npy_i64, npy_rows3, shared_dir};
use pomona::PointCloud;
use pomona::filter::{
    OutlierConvention, StatisticalOutlier, VoxelGrid, statistical_outlier_removal, voxel_grid,
};
use pomona::search::NeighborIndex;
use std::path::{Path, PathBuf};

/// Minimal reader for the oracle's fixed layout (binary little-endian PLY: float xyz, uchar
/// rgb, float normals), used only if `pomona::io::read_cloud` cannot read it.
fn read_fixed_ply(path: &Path) -> PointCloud {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    let marker = b"end_header\n";
    let end = bytes
        .windows(marker.len())
        .position(|w| w == marker)
        .expect("PLY header end")
        + marker.len();
    let header = std::str::from_utf8(&bytes[..end]).expect("ASCII header");
    assert!(header.contains("binary_little_endian"));
    let n: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .expect("vertex count")
        .trim()
        .parse()
        .expect("count");
    let has_normals = header.contains("property float nx");
    let stride = if has_normals { 27 } else { 15 };
    let body = &bytes[end..];
    assert!(body.len() >= n * stride, "truncated body");
    let f = |o: usize| {
        f64::from(f32::from_le_bytes([
            body[o],
            body[o + 1],
            body[o + 2],
            body[o + 3],
        ]))
    };
    let mut c = PointCloud::default();
    let mut colors = Vec::with_capacity(n);
    let mut normals = Vec::with_capacity(n);
    for i in 0..n {
        let o = i * stride;
        c.positions.push([f(o), f(o + 4), f(o + 8)]);
        colors.push([0, 1, 2].map(|k| f64::from(body[o + 12 + k]) / 255.0));
        if has_normals {
            normals.push([f(o + 15), f(o + 19), f(o + 23)]);
        }
    }
    c.colors = Some(colors);
    c.normals = has_normals.then_some(normals);
    c
}

/// The oracle input cloud, read with Pomona's reader when it can, else the fixed-layout reader.
pub fn read_input(path: &Path) -> PointCloud {
    match pomona::io::read_cloud(path) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("pomona::io::read_cloud failed ({e}); using the test's fixed-layout reader");
            read_fixed_ply(path)
        }
    }
}

fn oracle_dir(test: &str) -> Option<PathBuf> {
    shared_dir(test).map(|d| d.join("oracles/a_fragment"))
}

fn lex_sorted(
    mut rows: Vec<([f64; 3], [f64; 3], [f64; 3])>,
) -> Vec<([f64; 3], [f64; 3], [f64; 3])> {
    rows.sort_by(|a, b| {
        a.0[0]
            .total_cmp(&b.0[0])
            .then(a.0[1].total_cmp(&b.0[1]))
            .then(a.0[2].total_cmp(&b.0[2]))
    });
    rows
}

fn max_abs_diff(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| (0..3).map(move |k| (x[k] - y[k]).abs()))
        .fold(0.0, f64::max)
}

/// a1: Open3D `voxel_down_sample(0.01)` — same voxel set (57,012), points, colours and normals
/// within 1e-9 after a lexicographic sort.
#[test]
fn voxel_open3d_mode_equals_open3d_as_sets() {
    let Some(dir) = oracle_dir("voxel_open3d_mode_equals_open3d_as_sets") else {
        return;
    };
    let cloud = read_input(&dir.join("input.ply"));
    assert_eq!(cloud.len(), 113_662);
    let out = voxel_grid(&cloud, &VoxelGrid::open3d(0.01)).unwrap();
    let pts = npy_rows3(&dir.join("voxel_o3d_points.npy"));
    let cols = npy_rows3(&dir.join("voxel_o3d_colors.npy"));
    let nrm = npy_rows3(&dir.join("voxel_o3d_normals.npy"));
    assert_eq!(out.len(), pts.len(), "voxel count");
    let ours = lex_sorted(
        (0..out.len())
            .map(|i| {
                (
                    out.positions[i],
                    out.colors.as_ref().unwrap()[i],
                    out.normals.as_ref().unwrap()[i],
                )
            })
            .collect(),
    );
    let theirs = lex_sorted((0..pts.len()).map(|i| (pts[i], cols[i], nrm[i])).collect());
    let split = |v: &[([f64; 3], [f64; 3], [f64; 3])], k: usize| -> Vec<[f64; 3]> {
        v.iter()
            .map(|r| match k {
                0 => r.0,
                1 => r.1,
                _ => r.2,
            })
            .collect()
    };
    for (k, name) in ["points", "colours", "normals"].iter().enumerate() {
        let d = max_abs_diff(&split(&ours, k), &split(&theirs, k));
        eprintln!("a1 voxel Open3D: max |Δ| {name} = {d:e}");
        assert!(d <= 1e-9, "{name}: max |Δ| {d:e} > 1e-9");
    }
}

/// a2: PCL `VoxelGrid` at 1 cm — same count (57,011) and order, points and normals to 1e-5
/// relative, colours exactly equal after truncation.
#[test]
fn voxel_pcl_mode_equals_pcl_in_order() {
    let Some(dir) = oracle_dir("voxel_pcl_mode_equals_pcl_in_order") else {
        return;
    };
    let cloud = read_input(&dir.join("input.ply"));
    let out = voxel_grid(&cloud, &VoxelGrid::pcl(0.01)).unwrap();
    let pts = npy_rows3(&dir.join("voxel_pcl_points.npy"));
    let cols = npy_rows3(&dir.join("voxel_pcl_colors_u8.npy"));
    let nrm = npy_rows3(&dir.join("voxel_pcl_normals.npy"));
    assert_eq!(out.len(), pts.len(), "voxel count");
    // Relative to the magnitude of the value, with a floor at 1 cm (resp. 0.01 for normals),
    // since PCL averages in float32.
    let rel = |a: f64, b: f64, floor: f64| (a - b).abs() / b.abs().max(floor);
    let (mut worst_p, mut worst_n) = (0.0f64, 0.0f64);
    let oc = out.colors.as_ref().unwrap();
    let on = out.normals.as_ref().unwrap();
    for i in 0..pts.len() {
        for k in 0..3 {
            worst_p = worst_p.max(rel(out.positions[i][k], pts[i][k], 0.01));
            worst_n = worst_n.max(rel(on[i][k], nrm[i][k], 0.01));
            let ours_u8 = (oc[i][k] * 255.0).round();
            assert_eq!(ours_u8, cols[i][k], "voxel {i} colour channel {k}");
        }
    }
    eprintln!("a2 voxel PCL: max relative Δ points {worst_p:e}, normals {worst_n:e}");
    assert!(worst_p <= 1e-5, "points: {worst_p:e}");
    assert!(worst_n <= 1e-5, "normals: {worst_n:e}");
}

fn check_sor(convention: OutlierConvention, file: &str, test: &str) {
    let Some(dir) = oracle_dir(test) else {
        return;
    };
    let cloud = read_input(&dir.join("input.ply"));
    let index = NeighborIndex::from_cloud(&cloud).unwrap();
    let params = StatisticalOutlier {
        k: 20,
        std_mul: 2.0,
        convention,
    };
    let res = statistical_outlier_removal(&cloud, &index, &params).unwrap();
    let (want, _) = npy_i64(&dir.join(file));
    let want: Vec<usize> = want.into_iter().map(|v| v as usize).collect();
    let ours: std::collections::BTreeSet<usize> = res.kept.iter().copied().collect();
    let theirs: std::collections::BTreeSet<usize> = want.iter().copied().collect();
    let sym = ours.symmetric_difference(&theirs).count();
    eprintln!(
        "{file}: kept {} (oracle {}), symmetric difference {sym}, threshold {}",
        res.kept.len(),
        want.len(),
        res.threshold
    );
    assert_eq!(sym, 0, "kept sets differ");
    assert_eq!(
        res.kept, want,
        "kept indices must be ascending and identical"
    );
}

/// a3: Open3D `remove_statistical_outlier(nb_neighbors=21, std_ratio=2)` = our Open3D
/// convention with k = 20 (excluding self): identical kept index set (112,248).
#[test]
fn sor_open3d_convention_keeps_open3d_set() {
    check_sor(
        OutlierConvention::Open3d,
        "sor_o3d_kept.npy",
        "sor_open3d_convention_keeps_open3d_set",
    );
}

/// a4: PCL `StatisticalOutlierRemoval(mean_k=20, std_mul=2)`: identical kept index set.
#[test]
fn sor_pcl_convention_keeps_pcl_set() {
    check_sor(
        OutlierConvention::Pcl,
        "sor_pcl_kept.npy",
        "sor_pcl_convention_keeps_pcl_set",
    );
}

/// §1.4 oracle: radius outlier removal equals a brute-force O(N²) count in both conventions
/// (PCL: ≥ m others with d² ≤ r²; Open3D: > m points, self included, with d² < r²), on a random
/// cloud with sparse outliers.
#[test]
fn radius_outlier_removal_equals_brute_force_counts() {
    use pomona::filter::{RadiusOutlier, radius_outlier_removal};
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut pts: Vec<[f64; 3]> = (0..3000)
        .map(|_| [rng.random_range(0.0..0.3), rng.random_range(0.0..0.3), 1.0])
        .collect();
    for _ in 0..30 {
        pts.push([0, 1, 2].map(|_| rng.random_range(-1.0..1.0)));
    }
    let cloud = PointCloud::from_positions(pts.clone());
    let index = NeighborIndex::from_cloud(&cloud).unwrap();
    let (r, m) = (0.012, 4);
    for convention in [OutlierConvention::Pcl, OutlierConvention::Open3d] {
        let kept = radius_outlier_removal(
            &cloud,
            &index,
            &RadiusOutlier {
                radius: r,
                min_neighbors: m,
                convention,
            },
        )
        .unwrap();
        let want: Vec<usize> = (0..pts.len())
            .filter(|&i| {
                let c = (0..pts.len())
                    .filter(|&j| {
                        let d: f64 = (0..3).map(|a| (pts[i][a] - pts[j][a]).powi(2)).sum();
                        match convention {
                            OutlierConvention::Pcl => j != i && d <= r * r,
                            OutlierConvention::Open3d => d < r * r,
                        }
                    })
                    .count();
                match convention {
                    OutlierConvention::Pcl => c >= m,
                    OutlierConvention::Open3d => c > m,
                }
            })
            .collect();
        assert!(
            want.len() > 2500 && want.len() < pts.len(),
            "test data must remove some"
        );
        assert_eq!(kept, want, "{convention:?}");
    }
}

/// §1.3 equivalence oracle on random data: Open3D(nb = k+1, r) keeps the same points as
/// PCL(mean_k = k, r); the PCL threshold equals (k+1)/k times the Open3D one.
#[test]
fn sor_conventions_agree_on_random_data() {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut pts: Vec<[f64; 3]> = (0..5000)
        .map(|_| {
            [
                rng.random_range(0.0..0.5),
                rng.random_range(0.0..0.5),
                rng.random_range(1.0..1.01),
            ]
        })
        .collect();
    for _ in 0..50 {
        pts.push([0, 1, 2].map(|_| rng.random_range(-1.0..2.0)));
    }
    let cloud = PointCloud::from_positions(pts);
    let index = NeighborIndex::from_cloud(&cloud).unwrap();
    let run = |convention| {
        statistical_outlier_removal(
            &cloud,
            &index,
            &StatisticalOutlier {
                k: 15,
                std_mul: 1.0,
                convention,
            },
        )
        .unwrap()
    };
    let (p, o) = (run(OutlierConvention::Pcl), run(OutlierConvention::Open3d));
    assert!(p.kept.len() < cloud.len() && p.kept.len() > 4000);
    assert_eq!(p.kept, o.kept);
    assert!((p.threshold * 15.0 / 16.0 - o.threshold).abs() < 1e-12 * p.threshold);
}

/// §1.1 oracle: pass-through keeps exactly the mask count, inclusive at both ends, drops
/// non-finite points, complements with `negative`, and is idempotent.
#[test]
fn pass_through_is_inclusive_and_idempotent() {
    use pomona::filter::{PassField, PassThrough, pass_through};
    let zs = [0.4, 0.5, 1.0, 2.0, 2.1, f64::NAN];
    let cloud = PointCloud::from_positions(zs.iter().map(|&z| [0.0, 0.0, z]).collect());
    let p = PassThrough::default();
    let kept = pass_through(&cloud, &p).unwrap();
    assert_eq!(kept, vec![1, 2, 3]);
    let neg = pass_through(
        &cloud,
        &PassThrough {
            negative: true,
            ..p
        },
    )
    .unwrap();
    assert_eq!(neg, vec![0, 4]);
    let again = pass_through(&cloud.select(&kept), &p).unwrap();
    assert_eq!(again, vec![0, 1, 2]);
    let range = PassThrough {
        field: PassField::Range,
        lo: 0.0,
        hi: 1.0,
        negative: false,
    };
    assert_eq!(pass_through(&cloud, &range).unwrap(), vec![0, 1, 2]);
    assert!(
        pass_through(
            &cloud,
            &PassThrough {
                lo: 2.0,
                hi: 1.0,
                ..p
            }
        )
        .is_err()
    );
}
