//! Screened Poisson reconstruction (issue 8 items 2 and 5; ALGORITHMS.md §12.1 oracles):
//! analytic sphere and ellipsoid samples reconstruct to watertight, outward meshes close to the
//! truth; flipped normals flip the volume; bad input is a typed error; and on the oracle YCB
//! apple our depth-8 mesh is at least as close to the true mesh as Open3D's.

mod common;

use pomona::mesh::TriangleMesh;
use pomona::reconstruct::metrics::{
    mesh_distances, mesh_stats, mesh_surface_distances, sample_surface,
};
use pomona::reconstruct::{PoissonParams, poisson_reconstruct};
use std::time::Instant;

/// A UV sphere of unit radius (`rings` × `segments`), outward.
fn uv_sphere(rings: usize, segments: usize) -> TriangleMesh {
    let mut vertices = vec![[0.0, 0.0, 1.0]];
    for r in 1..rings {
        let th = std::f64::consts::PI * r as f64 / rings as f64;
        for s in 0..segments {
            let ph = 2.0 * std::f64::consts::PI * s as f64 / segments as f64;
            vertices.push([th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()]);
        }
    }
    vertices.push([0.0, 0.0, -1.0]);
    let last = vertices.len() as u32 - 1;
    let at = |r: usize, s: usize| (1 + (r - 1) * segments + s % segments) as u32;
    let mut faces = Vec::new();
    for s in 0..segments {
        faces.push([0, at(1, s), at(1, s + 1)]);
        faces.push([last, at(rings - 1, s + 1), at(rings - 1, s)]);
    }
    for r in 1..rings - 1 {
        for s in 0..segments {
            faces.push([at(r, s), at(r + 1, s), at(r + 1, s + 1)]);
            faces.push([at(r, s), at(r + 1, s + 1), at(r, s + 1)]);
        }
    }
    TriangleMesh {
        vertices,
        faces,
        vertex_normals: None,
        vertex_colors: None,
    }
}

/// An ellipsoid with semi-axes `ax` centred at `c`: a fine mesh, `n` seeded surface samples and
/// their analytic outward normals.
fn ellipsoid(
    ax: [f64; 3],
    c: [f64; 3],
    n: usize,
    seed: u64,
) -> (TriangleMesh, Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let mut mesh = uv_sphere(180, 360);
    for v in &mut mesh.vertices {
        *v = std::array::from_fn(|a| c[a] + ax[a] * v[a]);
    }
    let pts = sample_surface(&mesh, n, seed).unwrap();
    // Project each sample radially onto the true surface and take ∇(Σ x²/a²).
    let (pts, nrm): (Vec<_>, Vec<_>) = pts
        .iter()
        .map(|p| {
            let q: [f64; 3] = std::array::from_fn(|a| (p[a] - c[a]) / ax[a]);
            let l = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
            let q = q.map(|v| v / l);
            let p: [f64; 3] = std::array::from_fn(|a| c[a] + ax[a] * q[a]);
            let g: [f64; 3] = std::array::from_fn(|a| q[a] / ax[a]);
            let gl = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            (p, g.map(|v| v / gl))
        })
        .unzip();
    (mesh, pts, nrm)
}

fn ellipsoid_volume(ax: [f64; 3]) -> f64 {
    4.0 / 3.0 * std::f64::consts::PI * ax[0] * ax[1] * ax[2]
}

#[test]
fn sphere_depth7_is_watertight_outward_within_2_percent_and_2_cells() {
    // §12.1 oracle: R = 0.04, D = 7, volume within 2 %, Hausdorff to the sphere < 2 cells.
    let r = 0.04;
    let c = [0.013, -0.021, 0.4];
    let (_, pts, nrm) = ellipsoid([r; 3], c, 30_000, 1);
    let params = PoissonParams {
        depth: 7,
        ..PoissonParams::default()
    };
    let t = Instant::now();
    let res = poisson_reconstruct(&pts, &nrm, &params).unwrap();
    let dt = t.elapsed().as_secs_f64();
    let st = mesh_stats(&res.mesh);
    let topo = res.mesh.topology();
    assert!(topo.is_watertight(), "{topo:?}");
    assert_eq!(topo.euler_characteristic(), 2);
    assert!(res.mesh.volume() > 0.0, "outward orientation");
    let exact = ellipsoid_volume([r; 3]);
    let cell = 2.0 * r * 1.1 / 128.0;
    let max_dev = res
        .mesh
        .vertices
        .iter()
        .map(|v| ((0..3).map(|a| (v[a] - c[a]).powi(2)).sum::<f64>().sqrt() - r).abs())
        .fold(0.0, f64::max);
    println!(
        "sphere D7: {} v, {} f, V {:+.3} %, max |d| {:.3} cells, iso {:.4}, residual {:.2e}, {dt:.2} s",
        st.vertices,
        st.faces,
        100.0 * (st.volume - exact) / exact,
        max_dev / cell,
        res.iso_value,
        res.relative_residual
    );
    assert!((st.volume - exact).abs() / exact < 0.02);
    assert!(max_dev < 2.0 * cell, "{} cells", max_dev / cell);
    assert_eq!(res.densities.len(), res.mesh.vertices.len());
}

#[test]
fn ellipsoid_depth7_volume_and_chamfer_to_truth() {
    let ax = [0.05, 0.035, 0.028];
    let (truth, pts, nrm) = ellipsoid(ax, [0.0, 0.0, 0.0], 40_000, 2);
    let params = PoissonParams {
        depth: 7,
        ..PoissonParams::default()
    };
    let res = poisson_reconstruct(&pts, &nrm, &params).unwrap();
    let st = mesh_stats(&res.mesh);
    assert!(res.mesh.topology().is_watertight());
    assert!(res.mesh.volume() > 0.0);
    let exact = ellipsoid_volume(ax);
    let d = mesh_distances(&res.mesh, &truth, 50_000, 3).unwrap();
    let cell = 2.0 * ax[0] * 1.1 / 128.0;
    println!(
        "ellipsoid D7: V {:+.3} %, Chamfer-L1 {:.4} mm, Hausdorff {:.4} mm (cell {:.3} mm)",
        100.0 * (st.volume - exact) / exact,
        d.chamfer_l1 * 1e3,
        d.hausdorff * 1e3,
        cell * 1e3
    );
    assert!((st.volume - exact).abs() / exact < 0.02);
    assert!(
        d.chamfer_l1 < 0.5 * cell,
        "Chamfer {} cells",
        d.chamfer_l1 / cell
    );
    assert!(
        d.hausdorff < 2.0 * cell,
        "Hausdorff {} cells",
        d.hausdorff / cell
    );
}

#[test]
fn flipped_normals_flip_the_volume_sign() {
    let (_, pts, nrm) = ellipsoid([0.03, 0.03, 0.02], [0.0; 3], 8_000, 4);
    let params = PoissonParams {
        depth: 5,
        ..PoissonParams::default()
    };
    let up = poisson_reconstruct(&pts, &nrm, &params).unwrap();
    let flipped: Vec<[f64; 3]> = nrm.iter().map(|n| n.map(|v| -v)).collect();
    let down = poisson_reconstruct(&pts, &flipped, &params).unwrap();
    assert!(up.mesh.volume() > 0.0);
    assert!(down.mesh.volume() < 0.0, "{}", down.mesh.volume());
}

#[test]
fn density_trim_removes_the_sparse_side() {
    // Half an ellipsoid (z > 0 only): Poisson closes the open side with an invented cap, far from
    // every sample. The 10 % lowest-density vertices must be invented ones (more than 2 mm
    // from every sample).
    let (_, pts, nrm) = ellipsoid([0.03, 0.03, 0.03], [0.0; 3], 20_000, 5);
    let (pts, nrm): (Vec<_>, Vec<_>) = pts.into_iter().zip(nrm).filter(|(p, _)| p[2] > 0.0).unzip();
    let base = PoissonParams {
        depth: 6,
        ..PoissonParams::default()
    };
    let full = poisson_reconstruct(&pts, &nrm, &base).unwrap();
    let trimmed = poisson_reconstruct(
        &pts,
        &nrm,
        &PoissonParams {
            density_trim_quantile: Some(0.1),
            ..base
        },
    )
    .unwrap();
    let index = pomona::search::NeighborIndex::new(&pts).unwrap();
    let invented = |m: &TriangleMesh| {
        m.vertices
            .iter()
            .filter(|v| {
                let (_, d2) = index.search(v, pomona::search::Search::Knn(1));
                d2[0] > 0.002f64.powi(2)
            })
            .count()
    };
    let (a, b) = (invented(&full.mesh), invented(&trimmed.mesh));
    println!(
        "half ellipsoid D6: {} -> {} vertices after a 10 % density trim; invented {a} -> {b}",
        full.mesh.vertices.len(),
        trimmed.mesh.vertices.len()
    );
    let removed = full.mesh.vertices.len() - trimmed.mesh.vertices.len();
    assert!(removed > 0);
    assert!(
        a > 0,
        "the open side must have been closed by invented surface"
    );
    // The lowest-density vertices are the invented ones: at least 90 % of those removed.
    assert!(
        (a - b) as f64 >= 0.9 * removed as f64,
        "{} of {removed} removed vertices were invented",
        a - b
    );
    assert_eq!(trimmed.densities.len(), trimmed.mesh.vertices.len());
}

#[test]
fn bad_input_is_a_typed_error() {
    let p = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
    ];
    let n = [[1.0, 0.0, 0.0]; 4];
    let d = PoissonParams::default();
    assert!(poisson_reconstruct(&p, &n[..3], &d).is_err());
    assert!(poisson_reconstruct(&p[..3], &n[..3], &d).is_err());
    let mut bad = p;
    bad[2][1] = f64::NAN;
    assert!(poisson_reconstruct(&bad, &n, &d).is_err());
    let mut zero = n;
    zero[1] = [0.0; 3];
    assert!(poisson_reconstruct(&p, &zero, &d).is_err());
    assert!(poisson_reconstruct(&[[0.5; 3]; 4], &n, &d).is_err());
    for params in [
        PoissonParams {
            depth: 0,
            ..d.clone()
        },
        PoissonParams {
            depth: 12,
            ..d.clone()
        },
        PoissonParams {
            scale: 0.5,
            ..d.clone()
        },
        PoissonParams {
            point_weight: -1.0,
            ..d.clone()
        },
        PoissonParams {
            density_trim_quantile: Some(1.5),
            ..d.clone()
        },
    ] {
        assert!(poisson_reconstruct(&p, &n, &params).is_err(), "{params:?}");
    }
}

/// The oracle apple (c3): Open3D 0.20 depth 8 on `full_sample.ply`. Our depth-8 mesh must be at
/// least as close to the true YCB mesh as Open3D's (`poisson_depth8.ply`), each measured the same
/// way here: the exact mean distance from 100k seeded samples of the mesh to the true surface
/// (the oracle's `mean_poisson_samples_to_true_m`, Open3D 0.015 mm), the exact mean distance from
/// the mesh's vertices to the true surface, the exact and sampled Hausdorff distances, the sampled
/// Chamfer-L1 and the volume error; and watertight.
#[test]
fn oracle_apple_depth8_at_least_as_close_to_the_true_mesh_as_open3d() {
    let Some(shared) = common::shared_dir("oracle_apple_depth8") else {
        return;
    };
    let dir = shared.join("oracles/c_ycb/apple");
    let cloud = pomona::io::read_cloud(&dir.join("full_sample.ply")).unwrap();
    let normals = cloud.normals.clone().expect("full_sample.ply has normals");
    let truth = pomona::io::read_mesh(&shared.join("data/real/ycb/plastic_apple/textured.obj"))
        .unwrap()
        .welded_by_position()
        .0;
    let o3d = pomona::io::read_mesh(&dir.join("poisson_depth8.ply")).unwrap();
    let t = Instant::now();
    let ours = poisson_reconstruct(&cloud.positions, &normals, &PoissonParams::default()).unwrap();
    let dt = t.elapsed().as_secs_f64();
    let st = mesh_stats(&ours.mesh);
    assert!(st.watertight, "{:?}", ours.mesh.topology());
    let v_true = truth.volume();
    let n = 100_000;
    // Sampled (sample-to-sample, the oracle's own metric) and exact (sample-to-surface).
    let d_ours = mesh_distances(&ours.mesh, &truth, n, 77).unwrap();
    let d_o3d = mesh_distances(&o3d, &truth, n, 77).unwrap();
    let e_ours = mesh_surface_distances(&ours.mesh, &truth, n, 78).unwrap();
    let e_o3d = mesh_surface_distances(&o3d, &truth, n, 78).unwrap();
    let report = |who: &str,
                  m: &pomona::mesh::TriangleMesh,
                  d: &pomona::reconstruct::metrics::Distances,
                  e: &pomona::reconstruct::metrics::Distances| {
        println!(
            "apple D8 {who}: {} v / {} f, V {:+.4} %; sampled Chamfer-L1 {:.4} mm, Hausdorff {:.4} mm; \
             exact mean {:.4} / {:.4} mm (mesh→true / true→mesh), exact Hausdorff {:.4} mm, HD95 {:.4} mm",
            m.vertices.len(),
            m.faces.len(),
            100.0 * (m.volume() - v_true) / v_true,
            d.chamfer_l1 * 1e3,
            d.hausdorff * 1e3,
            e.mean_ab * 1e3,
            e.mean_ba * 1e3,
            e.hausdorff * 1e3,
            e.hd95 * 1e3
        );
    };
    println!(
        "apple D8: ours in {dt:.2} s ({:?}), {} active nodes",
        ours.timings, ours.active_nodes
    );
    report("ours", &ours.mesh, &d_ours, &e_ours);
    report("Open3D", &o3d, &d_o3d, &e_o3d);
    // Vertices → true surface (exact), for both meshes.
    let vertex_mean = |m: &TriangleMesh| {
        let d = pomona::reconstruct::metrics::point_mesh_distances(&m.vertices, &truth).unwrap();
        d.iter().sum::<f64>() / d.len() as f64
    };
    let (vm_ours, vm_o3d) = (vertex_mean(&ours.mesh), vertex_mean(&o3d));
    println!(
        "apple D8 exact mean vertex→true: ours {:.4} mm, Open3D {:.4} mm",
        vm_ours * 1e3,
        vm_o3d * 1e3
    );
    // The sampled Chamfer is dominated by the 100k-sample spacing (0.22 mm for both), hence the
    // 1 % allowance; every other figure must be no worse than Open3D's.
    assert!(
        e_ours.mean_ab <= e_o3d.mean_ab,
        "exact mean mesh→true: ours {} mm, Open3D {} mm",
        e_ours.mean_ab * 1e3,
        e_o3d.mean_ab * 1e3
    );
    assert!(
        e_ours.mean_ba <= e_o3d.mean_ba,
        "exact mean true→mesh: ours {} mm, Open3D {} mm",
        e_ours.mean_ba * 1e3,
        e_o3d.mean_ba * 1e3
    );
    assert!(
        vm_ours <= vm_o3d,
        "exact mean vertex→true: ours {} mm, Open3D {} mm",
        vm_ours * 1e3,
        vm_o3d * 1e3
    );
    assert!((st.volume - v_true).abs() <= (o3d.volume() - v_true).abs());
    assert!(e_ours.hausdorff <= e_o3d.hausdorff, "exact Hausdorff");
    assert!(d_ours.hausdorff <= d_o3d.hausdorff, "sampled Hausdorff");
    assert!(
        d_ours.chamfer_l1 <= 1.01 * d_o3d.chamfer_l1,
        "sampled Chamfer"
    );
}

/// Parameter sweep on the oracle apple (exact mean distance to the true mesh), for the report:
/// `POISSON_SWEEP="8,4,10,8;8,2,10,8,1" cargo test --release --test poisson -- --ignored
/// --nocapture sweep`. Each `;`-separated item is `depth,point_weight,area_neighbors,cg_iterations`
/// optionally followed by `,normal_degree,samples_per_node,weight_depth_offset,hermite(0|1)`;
/// omitted fields keep [`PoissonParams::default`].
#[test]
#[ignore]
fn oracle_apple_point_weight_sweep() {
    let Some(shared) = common::shared_dir("oracle_apple_point_weight_sweep") else {
        return;
    };
    let dir = shared.join("oracles/c_ycb/apple");
    let cloud = pomona::io::read_cloud(&dir.join("full_sample.ply")).unwrap();
    let normals = cloud.normals.clone().expect("normals");
    let truth = pomona::io::read_mesh(&shared.join("data/real/ycb/plastic_apple/textured.obj"))
        .unwrap()
        .welded_by_position()
        .0;
    let spec = std::env::var("POISSON_SWEEP").unwrap_or_else(|_| "8,4,10,8;8,2,10,8".into());
    for item in spec.split(';') {
        let v: Vec<f64> = item
            .split(',')
            .map(|x| x.trim().parse().expect("POISSON_SWEEP: numbers"))
            .collect();
        let d = PoissonParams::default();
        let get = |i: usize, def: f64| v.get(i).copied().unwrap_or(def);
        let p = PoissonParams {
            depth: get(0, f64::from(d.depth)) as u32,
            point_weight: get(1, d.point_weight),
            area_neighbors: get(2, d.area_neighbors as f64) as usize,
            cg_iterations: get(3, f64::from(d.cg_iterations)) as u32,
            normal_degree: get(4, f64::from(d.normal_degree)) as u32,
            samples_per_node: get(5, d.samples_per_node),
            weight_depth_offset: get(6, f64::from(d.weight_depth_offset)) as u32,
            edge_fit: if get(7, 1.0) != 0.0 {
                pomona::reconstruct::poisson::EdgeFit::Hermite
            } else {
                pomona::reconstruct::poisson::EdgeFit::Linear
            },
            ..d
        };
        let t = Instant::now();
        let r = poisson_reconstruct(&cloud.positions, &normals, &p).unwrap();
        let dt = t.elapsed().as_secs_f64();
        let e = mesh_surface_distances(&r.mesh, &truth, 100_000, 78).unwrap();
        println!(
            "{item}: {dt:.2} s, V {:+.4} %, exact mean {:.4} / {:.4} mm, exact Hausdorff {:.4} mm, residual {:.2e}",
            100.0 * (r.mesh.volume() - truth.volume()) / truth.volume(),
            e.mean_ab * 1e3,
            e.mean_ba * 1e3,
            e.hausdorff * 1e3,
            r.relative_residual
        );
    }
}

/// Issue 8 item 7, same sitting as Open3D (also `cargo bench --bench poisson`): 190,000 seeded
/// samples of the YCB apple with true face normals, our depth 8 against
/// `../shared/peers/o3d_poisson.py --depth 8 --threads 2` on the same PLY.
/// `cargo test --release --test poisson -- --ignored --nocapture speed_190k`.
#[test]
#[ignore]
fn speed_190k_depth8_vs_open3d() {
    let Some(shared) = common::shared_dir("speed_190k_depth8_vs_open3d") else {
        return;
    };
    let truth = pomona::io::read_mesh(&shared.join("data/real/ycb/plastic_apple/textured.obj"))
        .unwrap()
        .welded_by_position()
        .0;
    let (pts, faces) =
        pomona::reconstruct::metrics::sample_surface_faces(&truth, 190_000, 190).unwrap();
    let normals: Vec<[f64; 3]> = faces
        .iter()
        .map(|&f| {
            let [a, b, c] = truth.faces[f as usize].map(|i| truth.vertices[i as usize]);
            let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let n = [
                u[1] * v[2] - u[2] * v[1],
                u[2] * v[0] - u[0] * v[2],
                u[0] * v[1] - u[1] * v[0],
            ];
            let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            n.map(|x| x / l)
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let ply = dir.path().join("apple_190k.ply");
    let mut cloud = pomona::cloud::PointCloud::from_positions(pts);
    cloud.normals = Some(normals);
    pomona::io::write_cloud(&ply, &cloud).unwrap();
    let back = pomona::io::read_cloud(&ply).unwrap();
    let normals = back.normals.clone().unwrap();
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..3 {
        let t = Instant::now();
        let r = poisson_reconstruct(&back.positions, &normals, &PoissonParams::default()).unwrap();
        times.push(t.elapsed().as_secs_f64());
        last = Some(r);
    }
    let r = last.unwrap();
    times.sort_by(f64::total_cmp);
    let e = mesh_surface_distances(&r.mesh, &truth, 100_000, 78).unwrap();
    println!(
        "pomona D8 on {} points: median {:.3} s of {times:?} ({:?}); {} v, watertight {}, V {:+.4} %, exact mean mesh→true {:.4} mm, exact Hausdorff {:.4} mm",
        back.positions.len(),
        times[1],
        r.timings,
        r.mesh.vertices.len(),
        r.mesh.topology().is_watertight(),
        100.0 * (r.mesh.volume() - truth.volume()) / truth.volume(),
        e.mean_ab * 1e3,
        e.hausdorff * 1e3
    );
    let out_mesh = dir.path().join("o3d.ply");
    let out = std::process::Command::new("python3")
        .arg(shared.join("peers/o3d_poisson.py"))
        .arg(&ply)
        .args(["--depth", "8", "--threads", "2", "--repeat", "3", "--out"])
        .arg(&out_mesh)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    println!("open3d: {}", text.trim());
    if let Ok(m) = pomona::io::read_mesh(&out_mesh) {
        let eo = mesh_surface_distances(&m, &truth, 100_000, 78).unwrap();
        println!(
            "open3d D8 mesh: {} v, V {:+.4} %, exact mean mesh→true {:.4} mm, exact Hausdorff {:.4} mm",
            m.vertices.len(),
            100.0 * (m.volume() - truth.volume()) / truth.volume(),
            eo.mean_ab * 1e3,
            eo.hausdorff * 1e3
        );
    }
    if let Ok(v) = serde_json::from_str::<serde_json::Value>(text.trim())
        && let Some(t) = v["time_s"].as_f64()
    {
        println!("open3d / pomona = {:.2}", t / times[1]);
    }
}
