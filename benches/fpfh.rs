//! Speed of FPFH (issue 4 item 7), 2 rayon threads, radius 25 mm on the full 259,847-point
//! Kinect cloud `../shared/oracles/b_rgbgrow/input_finite.ply` (the PCL region-growing tutorial
//! scene, finite points), and on the fragment.pcd oracle cloud at radius 5 cm.
//!
//! Normals are estimated once with Hybrid(0.01 m, 30), oriented toward the sensor, and the cloud
//! with those normals is written to `$CARGO_TARGET_DIR/bench_data/fpfh_bench_cloud.ply`
//! (`target/` when the variable is unset) so that the peer script times Open3D on identical
//! input in the same sitting: `python3 ../shared/peers/o3d_fpfh.py
//! target/bench_data/fpfh_bench_cloud.ply --radius 0.025 --max-nn 0 --threads 2`
//! (`bash benches/peer_compare.sh` runs both).
//!
//! The timed region includes building the k-d tree, as Open3D's `compute_fpfh_feature` builds
//! its own inside the call.

use criterion::{Criterion, criterion_group, criterion_main};
use pomona::PointCloud;
use pomona::features::fpfh::{FpfhParams, compute_fpfh};
use pomona::normals::{NormalFill, NormalParams, Orientation, estimate_normals};
use pomona::search::{NeighborIndex, Search};
use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

fn manifest() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The cargo target directory this bench runs under (`CARGO_TARGET_DIR`, else `target/`).
fn target_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| manifest().join("target"))
}

fn read(rel: &str) -> Option<PointCloud> {
    let p = manifest().join(rel);
    match pomona::io::read_cloud(&p) {
        Ok(c) => Some(c),
        Err(e) => {
            eprintln!("fpfh bench: {rel} skipped ({e})");
            None
        }
    }
}

/// The Kinect cloud with freshly estimated normals (written out for the peer script).
fn kinect_with_normals() -> Option<PointCloud> {
    let mut cloud = read("../shared/oracles/b_rgbgrow/input_finite.ply")?;
    let index = NeighborIndex::from_cloud(&cloud).ok()?;
    let params = NormalParams {
        search: Search::Hybrid {
            radius: 0.01,
            max_nn: 30,
        },
        orientation: Orientation::TowardCamera([0.0; 3]),
        fill: NormalFill::Open3dCompat,
    };
    let r = estimate_normals(&cloud, &index, &params).ok()?;
    cloud.normals = Some(r.normals);
    cloud.curvature = None;
    let out = target_dir().join("bench_data/fpfh_bench_cloud.ply");
    if let Some(dir) = out.parent() {
        let _ = std::fs::create_dir_all(dir);
    }
    match pomona::io::write_cloud(&out, &cloud) {
        Ok(()) => eprintln!(
            "fpfh bench: wrote {} ({} points)",
            out.display(),
            cloud.len()
        ),
        Err(e) => eprintln!("fpfh bench: could not write the peer input ({e})"),
    }
    Some(cloud)
}

fn bench_cloud(c: &mut Criterion, name: &str, cloud: &PointCloud, search: Search) {
    let Some(normals) = cloud.normals.as_deref() else {
        return;
    };
    let params = FpfhParams {
        search,
        ..Default::default()
    };
    let mut g = c.benchmark_group(name);
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(30));
    g.bench_function("index+fpfh all points", |b| {
        b.iter(|| {
            let index = NeighborIndex::new(&cloud.positions).expect("index");
            black_box(compute_fpfh(&cloud.positions, normals, &index, &params, None).expect("fpfh"))
        })
    });
    let index = NeighborIndex::new(&cloud.positions).expect("index");
    let q: Vec<usize> = (0..cloud.len()).step_by(100).collect();
    g.bench_function("fpfh 1% keypoints (index prebuilt)", |b| {
        b.iter(|| {
            black_box(
                compute_fpfh(&cloud.positions, normals, &index, &params, Some(&q)).expect("fpfh"),
            )
        })
    });
    g.finish();
}

fn benches(c: &mut Criterion) {
    // Two threads, as the Open3D comparison (`--threads 2`).
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build_global();
    if let Some(cloud) = kinect_with_normals() {
        bench_cloud(c, "fpfh_kinect_259k_r25mm", &cloud, Search::Radius(0.025));
    }
    if let Some(cloud) = read("../shared/oracles/a_fragment/input.ply") {
        bench_cloud(c, "fpfh_fragment_114k_r5cm", &cloud, Search::Radius(0.05));
    }
}

criterion_group!(fpfh, benches);
criterion_main!(fpfh);
