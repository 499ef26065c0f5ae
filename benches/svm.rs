//! Training and prediction time of the RBF C-SVC (C = 8, γ = 0.05, ε = 1e-3, as the LIBSVM
//! oracle) on the e_svm_corn oracle's 2100 scaled training rows when ../shared is present, else
//! on a synthetic 2100 × 39 problem. Compare with `svm-train -s 0 -t 2 -c 8 -g 0.05` on
//! `oracles/e_svm_corn/train.scaled` (see the classify report for the measured ratio).

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use pomona::classify::{SvmModel, SvmParams};

fn npy_rows(path: &Path) -> Option<(Vec<Vec<f64>>, usize)> {
    let bytes = std::fs::read(path).ok()?;
    let npy = npyz::NpyFile::new(&bytes[..]).ok()?;
    let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
    let v: Vec<f64> = npy.into_vec::<f64>().ok()?;
    let d = *shape.get(1)?;
    Some((v.chunks_exact(d).map(|c| c.to_vec()).collect(), d))
}

fn npy_i32(path: &Path) -> Option<Vec<i32>> {
    let bytes = std::fs::read(path).ok()?;
    npyz::NpyFile::new(&bytes[..]).ok()?.into_vec::<i32>().ok()
}

/// Oracle training rows and labels, or a deterministic synthetic stand-in.
fn data() -> (Vec<Vec<f64>>, Vec<i32>, &'static str) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/oracles/e_svm_corn");
    if let (Some((x, _)), Some(labels), Some(idx)) = (
        npy_rows(&dir.join("train_scaled.npy")),
        npy_i32(&dir.join("labels.npy")),
        npy_i32(&dir.join("train_idx.npy")),
    ) {
        let y = idx.iter().map(|&i| labels[i as usize]).collect();
        return (x, y, "e_svm_corn");
    }
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let x: Vec<Vec<f64>> = (0..2100)
        .map(|_| (0..39).map(|_| next()).collect())
        .collect();
    let y = x
        .iter()
        .map(|r| if r[0] + r[1] * r[2] > 0.3 { 2 } else { 1 })
        .collect();
    (x, y, "synthetic")
}

fn bench(c: &mut Criterion) {
    let (x, y, name) = data();
    let params = SvmParams {
        c: 8.0,
        gamma: Some(0.05),
        ..SvmParams::default()
    };
    let mut g = c.benchmark_group(format!("svm_{name}"));
    g.sample_size(10);
    g.bench_function("train_2100x39_c8_g0.05_e1e-3", |b| {
        b.iter(|| SvmModel::train(&x, &y, &params))
    });
    let tight = SvmParams {
        eps: 1e-7,
        ..params.clone()
    };
    g.bench_function("train_2100x39_c8_g0.05_e1e-7", |b| {
        b.iter(|| SvmModel::train(&x, &y, &tight))
    });
    if let Ok(model) = SvmModel::train(&x, &y, &params) {
        g.bench_function("predict_2100", |b| b.iter(|| model.predict(&x)));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
