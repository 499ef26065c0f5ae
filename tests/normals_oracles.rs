//! Peer tests of PCA normals against ../shared/oracles/a_fragment (rows a5 and a6 of its README)
//! on the real fragment.pcd cloud (113,662 points): Open3D `estimate_normals` (KNN 30 and
//! Radius 2 cm, oriented toward the origin) and PCL `NormalEstimation` (normals and curvature).

mod common;

use common::{npy_f64, npy_rows3, shared_dir};
use pomona::PointCloud;
use pomona::normals::{NormalFill, NormalParams, NormalResult, Orientation, estimate_normals};
use pomona::search::{NeighborIndex, Search};
use std::path::{Path, PathBuf};

/// Rows with fewer than 3 neighbours (self included) at r = 2 cm (meta.json
/// `normals.radius0.02.neighbour_count_incl_self.rows_lt_3`).
const RADIUS_LT3_ROWS: [usize; 12] = [
    67231, 67232, 68963, 68964, 95022, 95374, 100008, 100392, 103072, 103073, 105795, 107757,
];
/// Points with a distance tie at the 30th neighbour (meta.json `fpfh.knn30.ties`): their kNN(30)
/// set, hence their normal, depends on the tie-break, so the README lets them differ.
const KNN30_TIE_ROWS: [usize; 3] = [36737, 106050, 106217];

fn load(test: &str) -> Option<(PathBuf, PointCloud, NeighborIndex)> {
    let dir = shared_dir(test)?.join("oracles/a_fragment");
    let mut cloud = read(&dir.join("input.ply"));
    // Estimate on a copy without the file's normals, as the oracle did.
    cloud.normals = None;
    assert_eq!(cloud.len(), 113_662);
    let index = NeighborIndex::from_cloud(&cloud).unwrap();
    Some((dir, cloud, index))
}

fn read(path: &Path) -> PointCloud {
    pomona::io::read_cloud(path).unwrap_or_else(|e| panic!("{e}"))
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn run(
    cloud: &PointCloud,
    index: &NeighborIndex,
    search: Search,
    o: Orientation,
    fill: NormalFill,
) -> NormalResult {
    let params = NormalParams {
        search,
        orientation: o,
        fill,
    };
    estimate_normals(cloud, index, &params).unwrap()
}

/// a5: signed n·n' ≥ 1 − 1e-9 against Open3D (both oriented toward (0,0,0)), in the
/// Open3D-compatible fill mode; the 3 kNN tie rows are reported but not required.
#[test]
fn normals_match_open3d_knn30_and_radius_2cm() {
    let Some((dir, cloud, index)) = load("normals_match_open3d_knn30_and_radius_2cm") else {
        return;
    };
    let cam = Orientation::TowardCamera([0.0; 3]);
    for (search, file, skip) in [
        (
            Search::Knn(30),
            "normals_o3d_knn30.npy",
            &KNN30_TIE_ROWS[..],
        ),
        (Search::Radius(0.02), "normals_o3d_radius0.02.npy", &[][..]),
    ] {
        let ours = run(&cloud, &index, search, cam, NormalFill::Open3dCompat);
        let theirs = npy_rows3(&dir.join(file));
        let mut worst = (f64::INFINITY, 0usize);
        let mut bad = Vec::new();
        for (i, (a, b)) in ours.normals.iter().zip(&theirs).enumerate() {
            let d = dot(*a, *b);
            if skip.contains(&i) {
                eprintln!("{file}: tie row {i}: dot {d}");
                continue;
            }
            if d < worst.0 {
                worst = (d, i);
            }
            if d.is_nan() || d < 1.0 - 1e-9 {
                bad.push((i, d));
            }
        }
        eprintln!("{file}: min signed dot {} at row {}", worst.0, worst.1);
        assert!(
            bad.is_empty(),
            "{file}: {} rows below 1 - 1e-9: {:?}",
            bad.len(),
            &bad[..bad.len().min(10)]
        );
        if let Search::Radius(_) = search {
            for &r in &RADIUS_LT3_ROWS {
                assert_eq!(
                    ours.normals[r],
                    [0.0, 0.0, -1.0],
                    "row {r} (< 3 neighbours)"
                );
                assert!(ours.undefined[r]);
            }
            assert_eq!(ours.n_undefined, RADIUS_LT3_ROWS.len());
        }
    }
}

/// a5/§2: in the default NaN mode the rows with < 3 neighbours are NaN and flagged, and no
/// other row is.
#[test]
fn radius_normals_flag_exactly_the_rows_with_fewer_than_3_neighbours() {
    let Some((_, cloud, index)) =
        load("radius_normals_flag_exactly_the_rows_with_fewer_than_3_neighbours")
    else {
        return;
    };
    let ours = run(
        &cloud,
        &index,
        Search::Radius(0.02),
        Orientation::TowardViewpoint([0.0; 3]),
        NormalFill::Nan,
    );
    let flagged: Vec<usize> = (0..cloud.len()).filter(|&i| ours.undefined[i]).collect();
    assert_eq!(flagged, RADIUS_LT3_ROWS.to_vec());
    for &r in &RADIUS_LT3_ROWS {
        assert!(ours.normals[r][0].is_nan() && ours.curvature[r].is_nan());
    }
    // Oriented toward the sensor: n·(0 − p) ≥ 0 on every defined row.
    for i in 0..cloud.len() {
        if !ours.undefined[i] {
            let p = cloud.positions[i];
            assert!(
                dot(ours.normals[i], [-p[0], -p[1], -p[2]]) >= 0.0,
                "row {i}"
            );
        }
    }
}

/// a6: PCL `NormalEstimation` (k 30 and r 2 cm, viewpoint origin): |n·n'| ≥ 1 − 1e-5 and
/// curvature within 1e-4 relative or 1e-6 absolute; PCL's NaN rows are exactly our undefined
/// rows.
///
/// PCL computes in float32, and on fragment.pcd its kNN(30) normals disagree with Open3D's own
/// by more than 1e-5 on 0.001 % of rows (README a6: Open3D-vs-PCL min |dot| 0.99997). So a row
/// may miss the PCL tolerance only if (a) it is at most 1 in 10,000 rows and (b) our normal
/// there matches the Open3D oracle to 1e-9 — i.e. the disagreement is PCL's float32, not ours.
/// The 3 kNN tie rows (different neighbour sets) are excluded.
#[test]
fn normals_and_curvature_match_pcl() {
    let Some((dir, cloud, index)) = load("normals_and_curvature_match_pcl") else {
        return;
    };
    for (search, tag) in [
        (Search::Knn(30), "knn30"),
        (Search::Radius(0.02), "radius0.02"),
    ] {
        let ours = run(
            &cloud,
            &index,
            search,
            Orientation::TowardViewpoint([0.0; 3]),
            NormalFill::Nan,
        );
        let theirs = npy_rows3(&dir.join(format!("normals_pcl_{tag}.npy")));
        let (curv, _) = npy_f64(&dir.join(format!("curvature_pcl_{tag}.npy")));
        let o3d = npy_rows3(&dir.join(format!("normals_o3d_{tag}.npy")));
        let mut min_dot = f64::INFINITY;
        let mut off_rows = Vec::new();
        for i in 0..cloud.len() {
            let pcl_nan = theirs[i][0].is_nan();
            assert_eq!(pcl_nan, ours.undefined[i], "{tag}: NaN mismatch at row {i}");
            if pcl_nan || (tag == "knn30" && KNN30_TIE_ROWS.contains(&i)) {
                continue;
            }
            let d = dot(ours.normals[i], theirs[i]).abs();
            min_dot = min_dot.min(d);
            let (a, b) = (ours.curvature[i], curv[i]);
            let err = (a - b).abs();
            let curv_ok = err <= 1e-6 || err <= 1e-4 * b.abs();
            if d < 1.0 - 1e-5 || !curv_ok {
                let d_o3d = dot(ours.normals[i], o3d[i]).abs();
                eprintln!(
                    "{tag}: row {i}: |dot| PCL {d}, Open3D {d_o3d}; curvature {a} vs PCL {b}"
                );
                assert!(
                    d_o3d >= 1.0 - 1e-9,
                    "{tag}: row {i} differs from both peers"
                );
                off_rows.push(i);
            }
        }
        eprintln!(
            "PCL {tag}: min |dot| {min_dot}, {} rows outside the PCL tolerance",
            off_rows.len()
        );
        assert!(
            off_rows.len() <= cloud.len() / 10_000,
            "{tag}: {} rows outside the PCL tolerance",
            off_rows.len()
        );
    }
}
