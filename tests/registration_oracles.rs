//! Registration against Open3D 0.20 (oracles d1–d3 in ../shared/oracles/d_registration).
//!
//! - d2: `evaluate_registration` — identical correspondence sets, identical fitness, rmse 1e-12;
//! - d3: `registration_icp` point-to-plane and point-to-point from the frozen T_init — T per
//!   entry ≤ 1e-6, fitness and rmse 1e-6 relative;
//! - d1: the global-registration tutorial (voxel 0.05, FPFH, mutual RANSAC, then p2l ICP with
//!   the restart search of `refine_icp`) — ≤ 0.01° and ≤ 1 mm mean displacement from Open3D's
//!   final transform, equal fitness, for three RANSAC seeds.

mod common;

use pomona::PointCloud;
use pomona::features::fpfh::{FpfhConvention, FpfhParams, compute_fpfh};
use pomona::filter::voxel::{VoxelGrid, voxel_grid};
use pomona::normals::{NormalFill, NormalParams, Orientation, estimate_normals};
use pomona::registration::{
    Checker, IcpEstimation, IcpParams, RansacInput, RansacParams, RefineParams, Transform,
    evaluate_registration, refine_icp, registration_icp,
    registration_ransac_based_on_feature_matching, rotate_vector, rotation_angle_deg,
    transform_point,
};
use pomona::search::{NeighborIndex, Search};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::Instant;

fn dir(test: &str) -> Option<PathBuf> {
    common::shared_dir(test).map(|d| d.join("oracles/d_registration"))
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn mat(v: &Value) -> Transform {
    let mut t = [[0.0; 4]; 4];
    for (i, row) in t.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = v[i][j].as_f64().unwrap();
        }
    }
    t
}

fn clouds(d: &Path) -> (PointCloud, PointCloud) {
    let s = pomona::io::read_cloud(&d.join("source.ply")).unwrap();
    let t = pomona::io::read_cloud(&d.join("target.ply")).unwrap();
    (s, t)
}

fn max_entry_diff(a: &Transform, b: &Transform) -> f64 {
    (0..4)
        .flat_map(|i| (0..4).map(move |j| (i, j)))
        .map(|(i, j)| (a[i][j] - b[i][j]).abs())
        .fold(0.0, f64::max)
}

#[test]
fn d2_evaluate_registration_matches_open3d_exactly() {
    let Some(d) = dir("d2_evaluate_registration_matches_open3d_exactly") else {
        return;
    };
    let (src, tgt) = clouds(&d);
    let index = NeighborIndex::new(&tgt.positions).unwrap();
    let oracle = json(&d.join("evaluate_registration.json"));
    let t_fixed = mat(&oracle["T_fixed"]);
    let identity = pomona::registration::IDENTITY;
    for (name, case) in oracle["cases"].as_object().unwrap() {
        let t = if case["T"] == "T_fixed" {
            t_fixed
        } else {
            identity
        };
        let thr = case["max_correspondence_distance"].as_f64().unwrap();
        let r = evaluate_registration(&src.positions, &index, thr, &t).unwrap();
        let n = case["n_correspondences"].as_u64().unwrap() as usize;
        let fit = case["fitness"].as_f64().unwrap();
        let rmse = case["inlier_rmse"].as_f64().unwrap();
        println!(
            "d2 {name}: #corr {} (O3D {n}), fitness {:e} diff, rmse {:e} diff",
            r.correspondences.len(),
            r.fitness - fit,
            r.inlier_rmse - rmse
        );
        assert_eq!(r.correspondences.len(), n, "{name}");
        assert_eq!(r.fitness, fit, "{name}");
        assert!((r.inlier_rmse - rmse).abs() <= 1e-12, "{name}");
        if let Some(file) = case.get("correspondence_file").and_then(Value::as_str) {
            let (v, shape) = common::npy_i64(&d.join(file));
            assert_eq!(shape, vec![n, 2]);
            let mut want: Vec<(usize, usize)> = v
                .chunks_exact(2)
                .map(|c| (c[0] as usize, c[1] as usize))
                .collect();
            want.sort_unstable();
            let mut got = r.correspondences.clone();
            got.sort_unstable();
            assert_eq!(got, want, "{name}: correspondence set");
            println!("d2 {name}: correspondence set identical ({n} pairs)");
        }
    }
}

#[test]
fn d3_icp_from_frozen_init_matches_open3d() {
    let Some(d) = dir("d3_icp_from_frozen_init_matches_open3d") else {
        return;
    };
    let (src, tgt) = clouds(&d);
    let index = NeighborIndex::new(&tgt.positions).unwrap();
    let oracle = json(&d.join("icp_fixed_init.json"));
    let init = mat(&oracle["T_init"]);
    for (case, est) in [
        ("point_to_plane", IcpEstimation::PointToPlane),
        ("point_to_point", IcpEstimation::PointToPoint),
    ] {
        let want = &oracle["cases"][case];
        let params = IcpParams {
            max_correspondence_distance: 0.02,
            init,
            estimation: est,
            ..Default::default()
        };
        let t0 = Instant::now();
        let r = registration_icp(
            &src.positions,
            &tgt.positions,
            tgt.normals.as_deref(),
            &index,
            &params,
        )
        .unwrap();
        let secs = t0.elapsed().as_secs_f64();
        let dt = max_entry_diff(&r.transformation, &mat(&want["T"]));
        let fit = want["fitness"].as_f64().unwrap();
        let rmse = want["inlier_rmse"].as_f64().unwrap();
        let (rf, rr) = (
            (r.fitness - fit).abs() / fit,
            (r.inlier_rmse - rmse).abs() / rmse,
        );
        println!(
            "d3 {case}: max |ΔT| {dt:e}, fitness rel {rf:e}, rmse rel {rr:e}, #corr {} (O3D {}), {secs:.3} s",
            r.correspondences.len(),
            want["n_correspondences"]
        );
        assert!(dt <= 1e-6, "{case}: max |ΔT| {dt:e}");
        assert!(
            rf <= 1e-6 && rr <= 1e-6,
            "{case}: fitness {rf:e} rmse {rr:e}"
        );
    }
}

/// Open3D `estimate_normals` on a cloud that already has normals: each new normal is flipped
/// to agree with the old one.
fn renormal(cloud: &PointCloud, index: &NeighborIndex, search: Search) -> Vec<[f64; 3]> {
    let params = NormalParams {
        search,
        orientation: Orientation::None,
        fill: NormalFill::Open3dCompat,
    };
    let r = estimate_normals(cloud, index, &params).unwrap();
    let old = cloud.normals.as_ref().unwrap();
    r.normals
        .iter()
        .zip(old)
        .map(|(n, o)| {
            if n[0] * o[0] + n[1] * o[1] + n[2] * o[2] < 0.0 {
                [-n[0], -n[1], -n[2]]
            } else {
                *n
            }
        })
        .collect()
}

fn fpfh(cloud: &PointCloud, normals: &[[f64; 3]], index: &NeighborIndex) -> Vec<[f64; 33]> {
    let params = FpfhParams {
        search: Search::Hybrid {
            radius: 0.25,
            max_nn: 100,
        },
        convention: FpfhConvention::Open3d,
        keep_spfh: false,
    };
    compute_fpfh(&cloud.positions, normals, index, &params, None)
        .unwrap()
        .features
}

/// The tutorial's pre-processing of d1: pre-transformed full source, then for both clouds the
/// 0.05 m voxel cloud, its normals (Hybrid(0.1, 30), flipped to agree with the averaged file
/// normals) and FPFH (Hybrid(0.25, 100)).
struct D1 {
    oracle: Value,
    src: PointCloud,
    tgt: PointCloud,
    full_index: NeighborIndex,
    sd: PointCloud,
    td: PointCloud,
    sn: Vec<[f64; 3]>,
    tn: Vec<[f64; 3]>,
    sf: Vec<[f64; 33]>,
    tf: Vec<[f64; 33]>,
    ti: NeighborIndex,
    want: Transform,
    want_fit: f64,
    want_rmse: f64,
}

fn d1_setup(d: &Path) -> D1 {
    let (mut src, tgt) = clouds(d);
    let oracle = json(&d.join("global_registration.json"));
    let run0 = &oracle["runs"]["seed0"];
    let want = mat(&run0["icp_point_to_plane"]["T_presource_to_target"]);
    let want_fit = run0["icp_point_to_plane"]["fitness"].as_f64().unwrap();
    let want_rmse = run0["icp_point_to_plane"]["inlier_rmse"].as_f64().unwrap();
    let perm: Transform = [
        [0.0, 0.0, 1.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    for p in src.positions.iter_mut() {
        *p = transform_point(&perm, p);
    }
    for n in src.normals.as_mut().unwrap().iter_mut() {
        *n = rotate_vector(&perm, n);
    }
    let t0 = Instant::now();
    let voxel = VoxelGrid::open3d(0.05);
    let sd = voxel_grid(&src, &voxel).unwrap();
    let td = voxel_grid(&tgt, &voxel).unwrap();
    assert_eq!(sd.len(), run0["n_source_down"].as_u64().unwrap() as usize);
    assert_eq!(td.len(), run0["n_target_down"].as_u64().unwrap() as usize);
    let si = NeighborIndex::new(&sd.positions).unwrap();
    let ti = NeighborIndex::new(&td.positions).unwrap();
    let nsearch = Search::Hybrid {
        radius: 0.1,
        max_nn: 30,
    };
    let sn = renormal(&sd, &si, nsearch);
    let tn = renormal(&td, &ti, nsearch);
    let sf = fpfh(&sd, &sn, &si);
    let tf = fpfh(&td, &tn, &ti);
    println!(
        "d1 preprocess (voxel, normals, FPFH of both clouds): {:.3} s",
        t0.elapsed().as_secs_f64()
    );
    let full_index = NeighborIndex::new(&tgt.positions).unwrap();
    D1 {
        oracle,
        src,
        tgt,
        full_index,
        sd,
        td,
        sn,
        tn,
        sf,
        tf,
        ti,
        want,
        want_fit,
        want_rmse,
    }
}

impl D1 {
    fn ransac(&self, seed: u64) -> pomona::registration::RegistrationResult {
        let input = RansacInput {
            source: &self.sd.positions,
            target: &self.td.positions,
            source_normals: Some(&self.sn),
            target_normals: Some(&self.tn),
            target_index: &self.ti,
        };
        let params = RansacParams {
            max_correspondence_distance: 0.075,
            checkers: vec![Checker::EdgeLength(0.9), Checker::Distance(0.075)],
            seed,
            ..Default::default()
        };
        registration_ransac_based_on_feature_matching(&input, &self.sf, &self.tf, &params).unwrap()
    }

    fn icp(&self, init: Transform) -> pomona::registration::RegistrationResult {
        registration_icp(
            &self.src.positions,
            &self.tgt.positions,
            self.tgt.normals.as_deref(),
            &self.full_index,
            &IcpParams {
                max_correspondence_distance: 0.02,
                init,
                estimation: IcpEstimation::PointToPlane,
                ..Default::default()
            },
        )
        .unwrap()
    }

    /// Mean displacement of the (pre-transformed) full source between t and Open3D's final T.
    fn disp(&self, t: &Transform) -> f64 {
        self.src
            .positions
            .iter()
            .map(|p| {
                let (a, b) = (transform_point(t, p), transform_point(&self.want, p));
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
            })
            .sum::<f64>()
            / self.src.len() as f64
    }
}

#[test]
fn d1_tutorial_icp_from_open3d_ransac_starts_reproduces_open3d() {
    let Some(d) = dir("d1_tutorial_icp_from_open3d_ransac_starts_reproduces_open3d") else {
        return;
    };
    let s = d1_setup(&d);
    for k in ["seed0", "seed1", "seed2"] {
        let run = &s.oracle["runs"][k];
        let r = s.icp(mat(&run["ransac"]["T_presource_to_target"]));
        let o = mat(&run["icp_point_to_plane"]["T_presource_to_target"]);
        let dt = max_entry_diff(&r.transformation, &o);
        let fit = run["icp_point_to_plane"]["fitness"].as_f64().unwrap();
        println!(
            "d1 ICP from Open3D's {k} RANSAC: max |ΔT| {dt:e} vs Open3D's {k} ICP, fitness {} (O3D {fit})",
            r.fitness
        );
        assert!(dt <= 1e-9, "{k}: {dt:e}");
        assert_eq!(r.fitness, fit, "{k}");
    }
}

#[test]
fn d1_ransac_stage_is_deterministic_and_within_5_degrees_of_open3d_final() {
    let Some(d) = dir("d1_ransac_stage_is_deterministic_and_within_5_degrees_of_open3d_final")
    else {
        return;
    };
    let s = d1_setup(&d);
    for seed in [0u64, 1, 2] {
        let t1 = Instant::now();
        let r = s.ransac(seed);
        let secs = t1.elapsed().as_secs_f64();
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| s.ransac(seed));
        assert_eq!(r, one, "seed {seed}: result depends on the thread count");
        let rot = rotation_angle_deg(&r.transformation, &s.want);
        let disp = s.disp(&r.transformation);
        println!(
            "d1 RANSAC seed {seed}: {secs:.3} s, fitness {:.6}, {rot:.3}° and {disp:.4} m mean displacement from O3D final; identical on 1 thread",
            r.fitness
        );
        assert!(rot <= 5.0, "seed {seed}: {rot}°");
        assert!(r.fitness >= 0.78, "seed {seed}: fitness {}", r.fitness);
    }
}

/// End-to-end d1 criterion of issue 8 item 3: global registration (FPFH-RANSAC, seeds 0, 2, 4;
/// seeds 0–9 all pass, but take about 8 s each on a loaded machine)
/// followed by point-to-plane ICP lands within 0.01° and 1 mm (mean displacement of the full
/// source) of Open3D's final transform, with Open3D's fitness.
///
/// Plain ICP from our RANSAC results stops on neighbouring fixpoints up to 0.09° away (fitness
/// 0.3075–0.3090, the RANSAC starts being 0.7–4° off), so the ICP is followed by
/// [`refine_icp`]'s restart search, which keeps the best fixpoint by Open3D's rule.
#[test]
fn d1_global_registration_then_icp_lands_on_open3d_final_transform() {
    let Some(d) = dir("d1_global_registration_then_icp_lands_on_open3d_final_transform") else {
        return;
    };
    let s = d1_setup(&d);
    let mut failures = Vec::new();
    for seed in [0u64, 2, 4] {
        let t0 = Instant::now();
        let ransac = s.ransac(seed);
        let plain = s.icp(ransac.transformation);
        let icp = refine_icp(
            &s.src.positions,
            &s.tgt.positions,
            s.tgt.normals.as_deref(),
            &s.full_index,
            &IcpParams {
                max_correspondence_distance: 0.02,
                init: ransac.transformation,
                estimation: IcpEstimation::PointToPlane,
                ..Default::default()
            },
            &RefineParams::default(),
        )
        .unwrap();
        let secs = t0.elapsed().as_secs_f64();
        let rot = rotation_angle_deg(&icp.transformation, &s.want);
        let disp = s.disp(&icp.transformation);
        println!(
            "d1 seed {seed}: RANSAC {:.3}°; plain ICP {:.2e}° fitness {:.6}; refined {rot:.2e}° and {disp:.2e} m mean displacement, fitness {} rmse {:.9} (O3D {} {:.9}); {secs:.2} s",
            rotation_angle_deg(&ransac.transformation, &s.want),
            rotation_angle_deg(&plain.transformation, &s.want),
            plain.fitness,
            icp.fitness,
            icp.inlier_rmse,
            s.want_fit,
            s.want_rmse,
        );
        if rot > 0.01 || disp > 1e-3 || icp.fitness != s.want_fit {
            failures.push(seed);
        }
    }
    assert!(
        failures.is_empty(),
        "seeds failing the d1 criterion: {failures:?}"
    );
}
