//! Read speed of the PLY reader (issue 2 item 8: 1M binary-PLY points in ≤ 0.1 s).
//!
//! A 1,000,000-point binary little-endian PLY with `float x y z` and `uchar red green blue`
//! (15 bytes a point, 15 MB) is generated in a temporary directory from a fixed seed; the timed
//! region is the whole `pomona::io::read_cloud` call: reading the file from disk (page cache),
//! parsing the header, decoding every column and assembling the cloud. The same cloud in ascii
//! PLY and as XYZ text is timed too, for reference (no target), and so is ply-rs-bw's own
//! `read_ply` on the binary file (the reason the body is decoded by Pomona).

use criterion::{Criterion, criterion_group, criterion_main};
use pomona::PointCloud;
use pomona::cloud::ScalarKind;
use pomona::io::{PlyEncoding, WriteOptions};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::time::Duration;

fn cloud(n: usize) -> PointCloud {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut c = PointCloud::from_positions(
        (0..n)
            .map(|_| {
                [
                    rng.random_range(-2.0..2.0f32) as f64,
                    rng.random_range(-2.0..2.0f32) as f64,
                    rng.random_range(0.0..4.0f32) as f64,
                ]
            })
            .collect(),
    );
    c.colors = Some(
        (0..n)
            .map(|_| [0; 3].map(|_: i32| f64::from(rng.random_range(0..=255u8)) / 255.0))
            .collect(),
    );
    c.position_kind = Some(ScalarKind::F32);
    c
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("temp dir");
    let n = 1_000_000;
    let src = cloud(n);
    let bin = dir.path().join("cloud_1m.ply");
    pomona::io::write_cloud(&bin, &src).expect("write binary PLY");
    let ascii = dir.path().join("cloud_1m_ascii.ply");
    let opts = WriteOptions {
        ply: PlyEncoding::Ascii,
        ..Default::default()
    };
    pomona::io::write_cloud_with(&ascii, &src, &opts).expect("write ascii PLY");
    let xyz = dir.path().join("cloud_1m.xyz");
    pomona::io::write_cloud(&xyz, &src).expect("write XYZ");
    let check = pomona::io::read_cloud(&bin).expect("read back");
    assert_eq!(check.len(), n);
    assert_eq!(check.positions, src.positions);

    let mut g = c.benchmark_group("io_read");
    g.sample_size(20).measurement_time(Duration::from_secs(6));
    g.bench_function("ply_binary_1m_xyz_rgb", |b| {
        b.iter(|| black_box(pomona::io::read_cloud(&bin).expect("read")))
    });
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    // For comparison: ply-rs-bw's own payload decoder (one hash map per vertex) on the same file.
    g.bench_function("ply_rs_bw_read_ply_1m_xyz_rgb", |b| {
        b.iter(|| {
            let bytes = std::fs::read(&bin).expect("read");
            let parser = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new();
            let ply = parser.read_ply(&mut &bytes[..]).expect("ply-rs-bw");
            black_box(ply.payload.get("vertex").map(Vec::len))
        })
    });
    g.bench_function("ply_ascii_1m_xyz_rgb", |b| {
        b.iter(|| black_box(pomona::io::read_cloud(&ascii).expect("read")))
    });
    g.bench_function("xyz_text_1m_xyz_rgb", |b| {
        b.iter(|| black_box(pomona::io::read_cloud(&xyz).expect("read")))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
