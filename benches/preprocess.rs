//! Speed of the pre-processing stages (issue 2 item 8), with 2 rayon threads, on the real
//! fragment.pcd (113,662 points) and on a synthetic 1M-point cloud.
//!
//! Each timing includes what Open3D's call includes: SOR and normals build their k-d tree
//! inside the timed region, as `remove_statistical_outlier` and `estimate_normals` do.
//! The 1M cloud is written to `target/bench_data/cloud_1m.ply` (and read back, so both sides see
//! the same float32 coordinates) for `benches/peer_compare.sh`, which times Open3D on the same
//! files in the same sitting.

use criterion::{Criterion, criterion_group, criterion_main};
use pomona::PointCloud;
use pomona::filter::{
    OutlierConvention, StatisticalOutlier, VoxelGrid, statistical_outlier_removal, voxel_grid,
};
use pomona::normals::{NormalFill, NormalParams, Orientation, estimate_normals};
use pomona::search::{NeighborIndex, Search};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Duration;

fn manifest() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// fragment.pcd from ../shared, if present.
fn fragment() -> Option<PointCloud> {
    let p = manifest().join("../shared/data/real/Open3D/examples/test_data/fragment.pcd");
    match pomona::io::read_cloud(&p) {
        Ok(c) => Some(c),
        Err(e) => {
            eprintln!("preprocess bench: fragment.pcd skipped ({e})");
            None
        }
    }
}

/// Path of the synthetic 1M-point cloud shared with the peer script.
pub fn cloud_1m_path() -> PathBuf {
    manifest().join("target/bench_data/cloud_1m.ply")
}

/// 1,000,000 points: 400 noisy spheres of radius 3–5 cm ("apples") in a 1.2 × 1.2 × 0.6 m box
/// at 1.0–1.6 m depth (70 %) and a wavy background surface at 1.8 m (30 %), 1 mm noise, coloured.
fn synth_1m() -> PointCloud {
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let noise = Normal::new(0.0, 0.001).unwrap_or_else(|_| unreachable!());
    let spheres: Vec<([f64; 3], f64)> = (0..400)
        .map(|_| {
            (
                [
                    rng.random_range(-0.6..0.6),
                    rng.random_range(-0.6..0.6),
                    rng.random_range(1.0..1.6),
                ],
                rng.random_range(0.03..0.05),
            )
        })
        .collect();
    let n = 1_000_000;
    let mut pos = Vec::with_capacity(n);
    let mut col = Vec::with_capacity(n);
    for i in 0..n {
        if i % 10 < 7 {
            let (c, r) = spheres[rng.random_range(0..spheres.len())];
            let z: f64 = rng.random_range(-1.0..1.0);
            let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let s = (1.0 - z * z).sqrt();
            let rr = r + noise.sample(&mut rng);
            pos.push([
                c[0] + rr * s * phi.cos(),
                c[1] + rr * s * phi.sin(),
                c[2] + rr * z,
            ]);
            col.push([0.8, 0.1 + 0.2 * (z + 1.0) / 2.0, 0.1]);
        } else {
            let x: f64 = rng.random_range(-0.8..0.8);
            let y: f64 = rng.random_range(-0.8..0.8);
            let z = 1.8 + 0.03 * (x * 9.0).sin() * (y * 7.0).cos() + noise.sample(&mut rng);
            pos.push([x, y, z]);
            col.push([0.2, 0.6, 0.2]);
        }
    }
    let mut c = PointCloud::from_positions(pos);
    c.colors = Some(col);
    c
}

fn cloud_1m() -> PointCloud {
    let path = cloud_1m_path();
    if let Ok(c) = pomona::io::read_cloud(&path)
        && c.len() == 1_000_000
    {
        return c;
    }
    let c = synth_1m();
    if let Some(d) = path.parent() {
        let _ = std::fs::create_dir_all(d);
    }
    match pomona::io::write_cloud(&path, &c).and_then(|_| pomona::io::read_cloud(&path)) {
        Ok(back) => back,
        Err(e) => {
            eprintln!("preprocess bench: cannot write {path:?} ({e}); using the in-memory cloud");
            c
        }
    }
}

fn bench_cloud(c: &mut Criterion, name: &str, cloud: &PointCloud) {
    let mut g = c.benchmark_group(name);
    g.sample_size(10);
    g.warm_up_time(Duration::from_secs(1));
    g.measurement_time(Duration::from_secs(if cloud.len() > 500_000 {
        15
    } else {
        5
    }));
    g.bench_function("voxel_0.01", |b| {
        b.iter(|| black_box(voxel_grid(cloud, &VoxelGrid::open3d(0.01)).map(|o| o.len())))
    });
    let sor = StatisticalOutlier {
        k: 20,
        std_mul: 2.0,
        convention: OutlierConvention::Open3d,
    };
    g.bench_function("sor_nb21", |b| {
        b.iter(|| {
            let index = NeighborIndex::from_cloud(cloud).unwrap_or_else(|e| panic!("{e}"));
            black_box(statistical_outlier_removal(cloud, &index, &sor).map(|r| r.kept.len()))
        })
    });
    let np = NormalParams {
        search: Search::Knn(30),
        orientation: Orientation::None,
        fill: NormalFill::Open3dCompat,
    };
    g.bench_function("normals_knn30", |b| {
        b.iter(|| {
            let index = NeighborIndex::from_cloud(cloud).unwrap_or_else(|e| panic!("{e}"));
            black_box(estimate_normals(cloud, &index, &np).map(|r| r.n_undefined))
        })
    });
    g.finish();
}

fn benches(c: &mut Criterion) {
    // Two threads, as the Open3D comparison (`--threads 2`).
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build_global();
    if let Some(f) = fragment() {
        bench_cloud(c, "fragment", &f);
    }
    let big = cloud_1m();
    bench_cloud(c, "cloud1m", &big);
}

criterion_group!(preprocess, benches);
criterion_main!(preprocess);
