//! Neighbour search (ALGORITHMS.md §0.3) against brute force, on random clouds with many exact
//! distance ties (coordinates quantised to a coarse grid), for kNN, Radius and Hybrid, single
//! queries and the parallel CSR batch.

use pomona::search::{Backend, NeighborBuf, NeighborIndex, Neighborhoods, Search};

const BACKENDS: [Backend; 2] = [Backend::Bucket, Backend::Kiddo];
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Points on an integer grid scaled by `step`: many pairs share exactly the same distance.
fn quantised_cloud(n: usize, levels: i32, step: f64, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pts: Vec<[f64; 3]> = Vec::with_capacity(n);
    let mut seen = std::collections::HashSet::new();
    while pts.len() < n {
        let c = [0, 1, 2].map(|_| rng.random_range(0..levels));
        if seen.insert(c) {
            pts.push(c.map(|v| f64::from(v) * step));
        }
    }
    pts
}

fn sq(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    dx * dx + dy * dy + dz * dz
}

/// Brute force: every point with its squared distance, sorted by (d², index).
fn brute_sorted(pts: &[[f64; 3]], q: &[f64; 3]) -> Vec<(f64, usize)> {
    let mut all: Vec<(f64, usize)> = pts.iter().enumerate().map(|(i, p)| (sq(p, q), i)).collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    all
}

fn brute(pts: &[[f64; 3]], q: &[f64; 3], s: Search) -> (Vec<usize>, Vec<f64>) {
    let all = brute_sorted(pts, q);
    let sel: Vec<(f64, usize)> = match s {
        Search::Knn(k) => all.into_iter().take(k).collect(),
        Search::Radius(r) => all.into_iter().filter(|x| x.0 < r * r).collect(),
        Search::Hybrid { radius, max_nn } => all
            .into_iter()
            .take(max_nn)
            .filter(|x| x.0 < radius * radius)
            .collect(),
    };
    (
        sel.iter().map(|x| x.1).collect(),
        sel.iter().map(|x| x.0).collect(),
    )
}

fn searches(step: f64) -> Vec<Search> {
    vec![
        Search::Knn(1),
        Search::Knn(7),
        Search::Knn(30),
        Search::Radius(2.0 * step),
        Search::Radius(3.3 * step),
        Search::Hybrid {
            radius: 2.5 * step,
            max_nn: 10,
        },
        Search::Hybrid {
            radius: 4.0 * step,
            max_nn: 30,
        },
    ]
}

/// Single queries equal brute force exactly — including the tie-break by index at the k-th
/// boundary — for cloud points (which get themselves back first) and for off-cloud queries,
/// with both backends.
#[test]
fn single_queries_equal_brute_force_with_ties() {
    let step = 0.01;
    for (seed, backend) in (0..3).flat_map(|s| BACKENDS.map(|b| (s, b))) {
        let pts = quantised_cloud(2000, 16, step, seed);
        let index = NeighborIndex::with_backend(&pts, backend).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
        let mut queries: Vec<[f64; 3]> = pts.iter().step_by(7).copied().collect();
        // Off-cloud queries at half-grid positions create further ties.
        for _ in 0..200 {
            queries.push([0, 1, 2].map(|_| f64::from(rng.random_range(0..32)) * step * 0.5));
        }
        let mut buf = NeighborBuf::new();
        let mut boundary_ties = 0;
        for s in searches(step) {
            for q in &queries {
                index.search_into(q, s, &mut buf);
                let (bi, bd) = brute(&pts, q, s);
                assert_eq!(buf.indices, bi, "{backend:?} {s} at {q:?}");
                assert_eq!(buf.sq_dists, bd, "{backend:?} {s} at {q:?}");
                if let Search::Knn(k) = s {
                    let all = brute_sorted(&pts, q);
                    if all.len() > k && all[k - 1].0 == all[k].0 {
                        boundary_ties += 1;
                    }
                }
            }
        }
        // The data must actually exercise ties at the kNN boundary, or the test proves little.
        assert!(boundary_ties > 50, "only {boundary_ties} boundary ties");
    }
}

/// kNN with k ≥ N returns every point; a cloud point is its own first neighbour.
#[test]
fn knn_larger_than_cloud_returns_all_points_self_first() {
    let pts = quantised_cloud(25, 5, 0.1, 9);
    for backend in BACKENDS {
        let index = NeighborIndex::with_backend(&pts, backend).unwrap();
        for (i, p) in pts.iter().enumerate() {
            let (idx, d) = index.search(p, Search::Knn(100));
            assert_eq!(idx.len(), 25);
            assert_eq!(idx[0], i);
            assert_eq!(d[0], 0.0);
        }
    }
}

/// The parallel CSR batch holds exactly the single-query results, in query order.
#[test]
fn batch_csr_equals_single_queries() {
    let step = 0.01;
    let pts = quantised_cloud(5000, 24, step, 42);
    let index = NeighborIndex::new(&pts).unwrap();
    for s in searches(step) {
        let nb: Neighborhoods = index.neighborhoods(&pts, s).unwrap();
        assert_eq!(nb.len(), pts.len());
        assert_eq!(nb.offsets[0], 0);
        assert_eq!(*nb.offsets.last().unwrap(), nb.indices.len());
        let mut buf = NeighborBuf::new();
        for (i, q) in pts.iter().enumerate() {
            index.search_into(q, s, &mut buf);
            let got: Vec<usize> = nb.indices_of(i).iter().map(|&v| v as usize).collect();
            assert_eq!(got, buf.indices, "{s} query {i}");
            assert_eq!(nb.sq_dists_of(i), &buf.sq_dists[..], "{s} query {i}");
        }
    }
}

/// Invalid parameters are errors for the batch API.
#[test]
fn invalid_parameters_are_rejected() {
    let pts = quantised_cloud(10, 4, 0.1, 1);
    let index = NeighborIndex::new(&pts).unwrap();
    assert!(index.neighborhoods(&pts, Search::Knn(0)).is_err());
    assert!(index.neighborhoods(&pts, Search::Radius(-1.0)).is_err());
    assert!(index.neighborhoods(&pts, Search::Radius(f64::NAN)).is_err());
    assert!(
        index
            .neighborhoods(
                &pts,
                Search::Hybrid {
                    radius: 0.1,
                    max_nn: 0
                }
            )
            .is_err()
    );
}

/// Continuous random coordinates on a larger cloud (deeper tree, parallel build): both backends
/// equal brute force for every search kind.
#[test]
fn large_random_cloud_equals_brute_force_both_backends() {
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let pts: Vec<[f64; 3]> = (0..60_000)
        .map(|_| [0, 1, 2].map(|_| rng.random_range(0.0..1.0)))
        .collect();
    let queries: Vec<[f64; 3]> = pts.iter().step_by(601).copied().collect();
    for backend in BACKENDS {
        let index = NeighborIndex::with_backend(&pts, backend).unwrap();
        for s in [
            Search::Knn(30),
            Search::Radius(0.03),
            Search::Hybrid {
                radius: 0.03,
                max_nn: 20,
            },
        ] {
            let nb = index.neighborhoods(&queries, s).unwrap();
            for (i, q) in queries.iter().enumerate() {
                let (bi, bd) = brute(&pts, q, s);
                let got: Vec<usize> = nb.indices_of(i).iter().map(|&v| v as usize).collect();
                assert_eq!(got, bi, "{backend:?} {s} query {i}");
                assert_eq!(nb.sq_dists_of(i), &bd[..]);
            }
        }
    }
}
