//! ESF-640 (ALGORITHMS.md §7.4): the vector sums to 1, a fixed seed gives a fixed vector, two
//! seeds agree closely, translation and uniform scale leave it unchanged, a sphere and a plane
//! are far apart, and degenerate segments are typed errors.

use pomona::features::esf::{ESF_DIM, EsfParams, esf};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn sphere(n: usize, r: f64, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let v: [f64; 3] = [0, 1, 2].map(|_| rng.random_range(-1.0..1.0));
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-9);
            v.map(|x| x / l * r)
        })
        .collect()
}

fn plane(n: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            [
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.05..0.05),
                1.0,
            ]
        })
        .collect()
}

fn l1(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum()
}

fn all(n: usize) -> Vec<usize> {
    (0..n).collect()
}

#[test]
fn sums_to_one_and_is_reproducible() {
    let pts = sphere(2000, 0.04, 1);
    let p = EsfParams::default();
    let a = esf(&pts, &all(pts.len()), &p).unwrap();
    assert_eq!(a.len(), ESF_DIM);
    assert!(a.iter().all(|v| v.is_finite() && *v >= 0.0));
    assert!((a.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    let b = esf(&pts, &all(pts.len()), &p).unwrap();
    assert_eq!(a, b, "same seed, same vector");
}

#[test]
fn two_seeds_agree_closely() {
    let pts = sphere(2000, 0.04, 2);
    let a = esf(
        &pts,
        &all(pts.len()),
        &EsfParams {
            seed: 1,
            ..Default::default()
        },
    )
    .unwrap();
    let b = esf(
        &pts,
        &all(pts.len()),
        &EsfParams {
            seed: 2,
            ..Default::default()
        },
    )
    .unwrap();
    let d = l1(&a, &b);
    eprintln!("two seeds: L1 {d:.4}");
    assert!(d > 0.0, "different seeds draw different triplets");
    // Sampling noise of 20000 triplets over 640 bins; measured 0.06–0.07 here.
    assert!(d < 0.12, "L1 {d}");
}

#[test]
fn invariant_to_translation_and_uniform_scale() {
    let pts = sphere(1500, 0.04, 3);
    let moved: Vec<[f64; 3]> = pts
        .iter()
        .map(|p| [p[0] * 3.0 + 0.7, p[1] * 3.0 - 2.0, p[2] * 3.0 + 1.1])
        .collect();
    let p = EsfParams::default();
    let a = esf(&pts, &all(pts.len()), &p).unwrap();
    let b = esf(&moved, &all(pts.len()), &p).unwrap();
    // Same seed, same triplets; the scaled coordinates differ by rounding, which may flip a
    // voxel or a bin edge rarely.
    let d = l1(&a, &b);
    assert!(d < 0.01, "L1 {d}");
}

#[test]
fn separates_a_sphere_from_a_plane() {
    let s = sphere(2000, 0.04, 4);
    let q = plane(2000, 5);
    let p = EsfParams::default();
    let a = esf(&s, &all(s.len()), &p).unwrap();
    let b = esf(&q, &all(q.len()), &p).unwrap();
    let d = l1(&a, &b);
    eprintln!("sphere vs plane: L1 {d:.3}");
    assert!(d > 0.3, "L1 {d}");
}

#[test]
fn degenerate_segments_are_errors() {
    let p = EsfParams::default();
    let two = [[0.0; 3], [1.0, 0.0, 0.0]];
    assert!(esf(&two, &[0, 1], &p).is_err());
    // Collinear points never give a valid triangle: the draw cap ends the loop.
    let line: Vec<[f64; 3]> = (0..50).map(|i| [i as f64 * 0.01, 0.0, 0.0]).collect();
    let e = esf(
        &line,
        &all(50),
        &EsfParams {
            samples: 200,
            seed: 0,
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("valid triangles"), "{e}");
    // Out of range and non-finite rows.
    assert!(esf(&line, &[0, 1, 99], &p).is_err());
    let mut bad = line.clone();
    bad[3] = [f64::NAN, 0.0, 0.0];
    assert!(esf(&bad, &all(50), &p).is_err());
}
