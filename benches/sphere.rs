//! Fruit sphere fitting on a realistic scan's worth of apples (issue 7 item 6: every apple of a
//! 200k-point scan fitted in < 50 ms).
//!
//! Scene: 20 apples (r 30–45 mm), each seen from one side as a partial cap (half-angle 60–90°,
//! radial noise σ = 1.5 mm, 2 000–5 000 points) plus 10 % outliers in its bounding box; 16 apples
//! alone in their cluster and 2 pairs of touching apples sharing one cluster each (18 clusters).
//! That is what reaches the sphere stage after colour segmentation and Euclidean clustering of a
//! 200k-point tree scan. Benchmarked: `extract_spheres` with the project defaults (τ = 5 mm,
//! r ∈ [25, 60] mm, p = 0.99), and a single 8 000-point cap with `ransac_sphere`.
//!
//! The orchard benchmark (`orchard_every_apple_*`) fits every apple of a synthetic orchard
//! view of 191 518 points (see `orchard_scan`) as `pomona fruits --model` does
//! (`pipeline::fruits::fit_scan_fruits`: the first pass, then the scan's own size prior), and
//! first prints the stage time, the size step's extra cost, and one `locate_fruits` pass with
//! one part of the estimator left out at a time. `cargo bench --bench sphere -- orchard_none`
//! prints only that breakdown; `RAYON_NUM_THREADS=1` gives the single-core figure, steadier on
//! a loaded machine.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use pomona::fruit::{MultiSphereParams, RansacParams, Sphere, extract_spheres, ransac_sphere};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// A cap facing −z (towards a camera at the origin looking along +z), with outliers.
fn apple(rng: &mut ChaCha8Rng, s: &Sphere, n: usize, half_angle: f64, out: &mut Vec<[f64; 3]>) {
    let normal = Normal::new(0.0, 0.0015).unwrap();
    let zmin = half_angle.cos();
    for _ in 0..n {
        let z: f64 = rng.random_range(zmin..=1.0);
        let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let rho = (1.0 - z * z).max(0.0).sqrt();
        let r = s.radius + normal.sample(rng);
        out.push([
            s.center[0] + r * rho * phi.cos(),
            s.center[1] + r * rho * phi.sin(),
            s.center[2] - r * z,
        ]);
    }
    let h = s.radius * 1.2;
    for _ in 0..n / 10 {
        out.push([
            s.center[0] + rng.random_range(-h..h),
            s.center[1] + rng.random_range(-h..h),
            s.center[2] + rng.random_range(-h..0.0),
        ]);
    }
}

fn scene() -> (Vec<[f64; 3]>, Vec<Vec<usize>>, usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let mut pts = Vec::new();
    let mut clusters = Vec::new();
    let mut apples = 0;
    for k in 0..18 {
        let start = pts.len();
        let c = [
            (k % 6) as f64 * 0.3 - 0.75,
            (k / 6) as f64 * 0.35 - 0.35,
            1.2 + rng.random_range(0.0..0.6),
        ];
        let r = rng.random_range(0.030..0.045);
        let n = rng.random_range(2000..5000);
        let half = rng.random_range(1.05..1.57);
        apple(
            &mut rng,
            &Sphere {
                center: c,
                radius: r,
            },
            n,
            half,
            &mut pts,
        );
        apples += 1;
        if k < 2 {
            // A touching neighbour in the same cluster.
            let r2 = rng.random_range(0.030..0.045);
            let c2 = [c[0] + r + r2, c[1], c[2]];
            let n2 = rng.random_range(2000..5000);
            apple(
                &mut rng,
                &Sphere {
                    center: c2,
                    radius: r2,
                },
                n2,
                half,
                &mut pts,
            );
            apples += 1;
        }
        clusters.push((start..pts.len()).collect());
    }
    (pts, clusters, apples)
}

fn bench_spheres(c: &mut Criterion) {
    let (pts, clusters, apples) = scene();
    let params = MultiSphereParams::default();
    let found = extract_spheres(&pts, &clusters, &params).unwrap();
    eprintln!(
        "scene: {} points in {} clusters, {apples} apples; found {} spheres ({} merges)",
        pts.len(),
        clusters.len(),
        found.fruits.len(),
        found.merges
    );
    c.bench_function("extract_spheres_20_apples", |b| {
        b.iter(|| extract_spheres(black_box(&pts), black_box(&clusters), &params).unwrap())
    });
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut one = Vec::new();
    let s = Sphere {
        center: [0.0, 0.0, 1.0],
        radius: 0.04,
    };
    apple(&mut rng, &s, 8000, 1.3, &mut one);
    let p = RansacParams::default();
    c.bench_function("ransac_sphere_8k_cap", |b| {
        b.iter(|| ransac_sphere(black_box(&one), &p).unwrap())
    });
}

/// The orchard view of the scan benchmark: `pomona synth orchard --seed 9 --distance 1.2
/// --height 1.7 --lighting front` (Kinect v2 model, 512 × 424 pixels, default canopy),
/// 191 518 points, with its ground-truth apple clusters (one per apple instance with at least
/// 20 points). The sensor has 217 088 pixels and sky and canopy gaps return nothing, so no
/// default-canopy view reaches 200 000 points: of the seeds 0–14 at 0.5–1.5 m, heights 1.1–1.7 m
/// and azimuths 0–30° tried, this one came closest (seed 9 at 0.8 m, the previous choice: 158 115;
/// a closer camera returns fewer points, 121 129 at 0.6 m, as the canopy then overfills the
/// view less evenly and more pixels fall under the 0.5 m minimum range). Only a denser canopy
/// (`--leaf-density 2`: 199 704) comes nearer, by leaves rather than apples.
fn orchard_scan() -> (pomona::synth::OrchardScene, Vec<Vec<usize>>) {
    let mut p = pomona::synth::OrchardParams::from_seed(9);
    p.view.distance = Some(1.2);
    p.view.height = Some(1.7);
    p.view.lighting = Some(pomona::synth::kinect::Lighting::FrontLit);
    let scene = pomona::synth::generate(&p).expect("synthetic orchard scene");
    let cloud = &scene.cloud;
    let labels = cloud.labels.as_ref().expect("synthetic labels");
    let inst = cloud.instances.as_ref().expect("synthetic instances");
    let mut by = std::collections::BTreeMap::<i32, Vec<usize>>::new();
    for i in 0..cloud.len() {
        if labels[i] == pomona::Class::Apple.id() && inst[i] >= 0 {
            by.entry(inst[i]).or_default().push(i);
        }
    }
    let clusters: Vec<Vec<usize>> = by.into_values().filter(|c| c.len() >= 20).collect();
    (scene, clusters)
}

/// CPU time (ms) this process's threads have run so far, from Linux's per-thread
/// `/proc/self/task/*/schedstat` (nanoseconds on the CPU); `None` elsewhere. Unlike wall time
/// it does not grow when other processes share the cores, so it compares variants on a
/// loaded machine.
fn process_cpu_ms() -> Option<f64> {
    let mut ns = 0u64;
    for task in std::fs::read_dir("/proc/self/task").ok()? {
        let stat = std::fs::read_to_string(task.ok()?.path().join("schedstat")).ok()?;
        ns += stat.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(ns as f64 * 1e-6)
}

/// Median wall time (ms) of `runs` calls of `f`, and the median CPU time of all threads
/// ([`process_cpu_ms`], NaN where unavailable).
fn median_ms(runs: usize, mut f: impl FnMut()) -> (f64, f64) {
    let (mut t, mut cpu): (Vec<f64>, Vec<f64>) = (0..runs)
        .map(|_| {
            let c0 = process_cpu_ms();
            let s = std::time::Instant::now();
            f();
            let wall = s.elapsed().as_secs_f64() * 1e3;
            let c = match (c0, process_cpu_ms()) {
                (Some(a), Some(b)) => b - a,
                _ => f64::NAN,
            };
            (wall, c)
        })
        .unzip();
    t.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    (t[t.len() / 2], cpu[cpu.len() / 2])
}

/// Runs per row of the breakdown table: `POMONA_BENCH_RUNS` (e.g. 1 under
/// `valgrind --tool=callgrind`), default 5.
fn breakdown_runs() -> usize {
    std::env::var("POMONA_BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&n| n > 0)
        .unwrap_or(5)
}

/// Issue 7 item 6 on a real-sized scan: every apple of the orchard view of [`orchard_scan`]
/// fitted as `pomona fruits --model` fits it (`pipeline::fruits::fit_scan_fruits` with
/// `FruitOptions::default()`: the first pass, then the scan's own size prior refining the same
/// candidates), from (a) the ground-truth apple points, one cluster per apple (the "spheres"
/// stage alone, with the scan's line-of-sight index built inside), and (b) the R − G colour
/// threshold of the whole scan (threshold, clustering, spheres; the classifier-free path).
/// Before the criterion runs it prints the cost of the stage and of its parts, with one part
/// of the estimator left out at a time (median of `POMONA_BENCH_RUNS` runs, all threads; wall
/// time and the CPU time of all threads), so the share of each part can be read off, and the
/// residual evaluations per fit of the ray-weighted sphere and spheroid fits of one run
/// ([`pomona::fruit::fit_counts`]), with how many stopped at their round cap.
/// Writes each apple cluster of the orchard scan (metres, sensor frame) to
/// `$CARGO_TARGET_DIR/bench_data/orchard_clusters/cNN.pcd` (`target/` when unset), the input of
/// the PCL peer (`pcl_extra sphere`, one SACSegmentation SPHERE with coefficient optimisation
/// per cluster) in `ONLY=issue7 bash benches/peer_compare.sh`.
fn write_peer_clusters(cloud: &pomona::PointCloud, clusters: &[Vec<usize>]) {
    let root = std::env::var_os("CARGO_TARGET_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target"));
    let dir = root.join("bench_data/orchard_clusters");
    let _ = std::fs::remove_dir_all(&dir);
    if let Err(e) = std::fs::create_dir_all(&dir) {
        eprintln!("sphere bench: could not create {} ({e})", dir.display());
        return;
    }
    for (k, c) in clusters.iter().enumerate() {
        let part =
            pomona::PointCloud::from_positions(c.iter().map(|&i| cloud.positions[i]).collect());
        if let Err(e) = pomona::io::write_cloud(&dir.join(format!("c{k:02}.pcd")), &part) {
            eprintln!("sphere bench: could not write the peer input ({e})");
            return;
        }
    }
    eprintln!(
        "sphere bench: wrote {} clusters to {} (PCL peer input)",
        clusters.len(),
        dir.display()
    );
}

fn bench_scene(c: &mut Criterion) {
    use pomona::fruit::{
        LocateParams, SightIndex, cluster_points, color_fruit_points, locate_fruits,
    };
    use pomona::pipeline::fruits::{FruitOptions, fit_scan_fruits};
    let (scene, clusters) = orchard_scan();
    write_peer_clusters(&scene.cloud, &clusters);
    let cloud = &scene.cloud;
    let opts = FruitOptions::default();
    let params = opts.locate;
    let viewpoint = [0.0; 3];
    let fit_all = |clusters: &[Vec<usize>], opts: &FruitOptions| {
        let sight = opts
            .locate
            .see_through
            .as_ref()
            .map(|st| SightIndex::new(&cloud.positions, viewpoint, st.cell));
        fit_scan_fruits(&cloud.positions, clusters, viewpoint, opts, sight.as_ref()).unwrap()
    };
    let apple_points: usize = clusters.iter().map(Vec::len).sum();
    let counts0 = pomona::fruit::ray_fit::fit_counts();
    let fit = fit_all(&clusters, &opts);
    let counts1 = pomona::fruit::ray_fit::fit_counts();
    eprintln!(
        "orchard scan (seed 9, 1.2 m, front-lit): {} points, {} apple clusters ({apple_points} \
         points), {} fruits, typical radius {}, scan size prior {}",
        cloud.len(),
        clusters.len(),
        fit.located.len(),
        fit.typical_radius
            .map_or("none".into(), |r| format!("{:.1} mm", r * 1e3)),
        if fit.prior.is_some() {
            "ran"
        } else {
            "did not run"
        }
    );
    // Evaluations of all residuals per fit (the start and every trial step), and the fits that
    // stopped at the round cap, of the one run above.
    for (name, a, b) in [
        ("ray-weighted sphere", counts0.0, counts1.0),
        ("spheroid", counts0.1, counts1.1),
    ] {
        let fits = b.fits - a.fits;
        eprintln!(
            "  {name:<20} {fits:4} fits, {:5.2} evaluations per fit, {} stopped at the cap",
            (b.evaluations - a.evaluations) as f64 / fits.max(1) as f64,
            b.capped - a.capped
        );
    }
    let runs = breakdown_runs();
    let row = |name: &str, f: &mut dyn FnMut()| {
        let (ms, cpu) = median_ms(runs, f);
        eprintln!("  {name:<40} {ms:8.1} ms wall {cpu:8.1} ms CPU (all threads)");
    };
    row("every apple fitted (first + prior pass)", &mut || {
        black_box(fit_all(&clusters, &opts));
    });
    let first_only = FruitOptions {
        scan_prior: None,
        ..opts
    };
    row("  first pass alone (--no-scan-prior)", &mut || {
        black_box(fit_all(&clusters, &first_only));
    });
    row("  scan index alone (shared with recall)", &mut || {
        black_box(pomona::search::NeighborIndex::from_cloud(cloud).unwrap());
    });
    row("  + size step (scan index, refit)", &mut || {
        use pomona::pipeline::fruit_size::{FruitContext, refit_oversized};
        // As `pipeline::fruits` does: one line-of-sight index of the scan for both.
        let sight = opts
            .locate
            .see_through
            .as_ref()
            .map(|st| SightIndex::new(&cloud.positions, viewpoint, st.cell));
        let mut f = fit_scan_fruits(
            &cloud.positions,
            &clusters,
            viewpoint,
            &opts,
            sight.as_ref(),
        )
        .unwrap();
        if let (Some(t), Some(sp)) = (f.typical_radius, opts.size.as_ref()) {
            let index = pomona::search::NeighborIndex::from_cloud(cloud).unwrap();
            let mut mask = vec![false; cloud.len()];
            for &i in clusters.iter().flatten() {
                mask[i] = true;
            }
            let ctx = FruitContext {
                positions: &cloud.positions,
                viewpoint,
                index: &index,
                sight: sight.as_ref(),
                fruit_mask: &mask,
            };
            let lp = f.prior.unwrap_or(params);
            let report = refit_oversized(&ctx, &mut f.located, t, &lp, sp).unwrap();
            black_box(report);
        }
        black_box(f);
    });
    eprintln!("  one locate_fruits pass, by part:");
    let variants: [(&str, LocateParams); 7] = [
        ("default (all parts)", params),
        (
            "+ Fuji size prior (option)",
            LocateParams {
                size_prior: Some(pomona::fruit::SizePrior::fuji()),
                ..params
            },
        ),
        (
            "+ spheroid axis starts (option)",
            LocateParams {
                spheroid: params.spheroid.map(|sp| pomona::fruit::SpheroidParams {
                    axis_starts: true,
                    ..sp
                }),
                ..params
            },
        ),
        (
            "no spheroid",
            LocateParams {
                spheroid: None,
                ..params
            },
        ),
        (
            "no ray fit (nor spheroid)",
            LocateParams {
                ray_fit: None,
                spheroid: None,
                ..params
            },
        ),
        (
            "RANSAC + sight test only",
            LocateParams {
                adaptive_shell: None,
                ray_fit: None,
                spheroid: None,
                ..params
            },
        ),
        (
            "RANSAC only (no sight test)",
            LocateParams {
                adaptive_shell: None,
                ray_fit: None,
                spheroid: None,
                see_through: None,
                ..params
            },
        ),
    ];
    for (name, p) in &variants {
        row(&format!("  {name}"), &mut || {
            black_box(locate_fruits(&cloud.positions, &clusters, viewpoint, p).unwrap());
        });
    }
    c.bench_function("orchard_every_apple_truth_clusters", |b| {
        b.iter(|| fit_all(black_box(&clusters), &opts))
    });
    c.bench_function("orchard_every_apple_color_threshold", |b| {
        b.iter(|| {
            let (rows, _) = color_fruit_points(black_box(cloud), &Default::default()).unwrap();
            let cl = cluster_points(&cloud.positions, &rows, &params.clusters).unwrap();
            fit_all(&cl, &opts)
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench_spheres, bench_scene
}
criterion_main!(benches);
