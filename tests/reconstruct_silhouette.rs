//! Silhouette path (issue 8 items 1 and 5) on synthetic turntable scans rendered by
//! `pomona::synth::turntable`: the edge-section mesh must be watertight and its volume within
//! 0.5 percentage points of the exact 36-view visual hull (oracle: a fine calibrated voxel carve
//! of the same masks with the generator's own projection matrices, at two resolutions to show
//! convergence). The error against the true mesh volume is printed.

mod common;

use pomona::reconstruct::edge_sections::{SectionCamera, SectionParams, SectionRule};
use pomona::reconstruct::metrics::{mesh_distances, mesh_stats};
use pomona::reconstruct::visual_hull::{HullParams, Projection, carve};
use pomona::reconstruct::{SilhouetteParams, silhouettes_to_mesh};
use pomona::synth::turntable::{
    FruitKind, FruitModel, MeshResolution, TurntableParams, parametric_fruit, read_fruit_obj,
    synthesize,
};
use std::time::Instant;

fn projections(scan: &pomona::synth::turntable::TurntableScan) -> Vec<Projection> {
    let k = scan.params.rgb.intrinsics.matrix();
    scan.rgb_poses
        .iter()
        .map(|p| {
            std::array::from_fn(|r| {
                std::array::from_fn(|c| (0..3).map(|i| k[r][i] * p.object_to_camera[i][c]).sum())
            })
        })
        .collect()
}

struct Outcome {
    edge: f64,
    hull: f64,
    truth: f64,
}

fn check(name: &str, fruit: &FruitModel, seed: u64) -> Outcome {
    let params = TurntableParams {
        seed,
        with_rgbd: false,
        ..TurntableParams::default()
    };
    let scan = synthesize(fruit, &params).unwrap();
    let k = params.rgb.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let imgs: Vec<&[u8]> = scan.rgb_images.iter().map(|v| v.as_slice()).collect();
    let sp = SilhouetteParams {
        sections: SectionParams {
            camera: SectionCamera::Perspective {
                focal_px: k.fx,
                distance: params.rgb.distance,
            },
            step_deg: params.step_deg,
            direction: None,
            axis_col: Some(k.cx),
            ..SectionParams::default()
        },
        ..SilhouetteParams::default()
    };
    let t0 = Instant::now();
    let rec = silhouettes_to_mesh(&imgs, w, h, &sp).unwrap();
    let dt = t0.elapsed().as_secs_f64();
    let st = mesh_stats(&rec.mesh);
    let topo = rec.mesh.topology();
    assert!(
        st.watertight,
        "{name}: edge-section mesh not watertight: {topo:?}"
    );
    assert_eq!(topo.euler_characteristic(), 2, "{name}: χ ≠ 2");
    // The axis row found in the images must be the principal row (the camera looks at the axis).
    assert!(
        (rec.sections.axis_row - k.cy).abs() < 1.0,
        "{name}: axis row {} vs {}",
        rec.sections.axis_row,
        k.cy
    );
    assert_eq!(rec.sections.direction, 1.0, "{name}: turning direction");

    let cams = projections(&scan);
    let lo = [-0.07, -0.07, -0.08];
    let hi = [0.07, 0.07, 0.08];
    let mut hull_vols = Vec::new();
    let mut hull_mesh = None;
    for res in [240, 360] {
        let hp = HullParams {
            resolution: res,
            bbox: Some((lo, hi)),
        };
        let t = Instant::now();
        let hull = carve(&rec.masks, &cams, &hp).unwrap();
        let m = hull.mesh();
        let hs = mesh_stats(&m);
        assert!(hs.watertight, "{name}: carved hull not watertight");
        println!(
            "{name}: carve {res} cells (h = {:.3} mm): mesh volume {:.4} cm³, count volume {:.4} cm³, {:.2} s",
            hull.step * 1e3,
            hs.volume * 1e6,
            hull.volume_by_count() * 1e6,
            t.elapsed().as_secs_f64()
        );
        hull_vols.push((hull.step, hs.volume));
        hull_mesh = Some(m);
    }
    // Richardson extrapolation to h → 0 (the carve's volume error is O(h)).
    let ((h1, v1), (h2, v2)) = (hull_vols[0], hull_vols[1]);
    let exact = v2 + (v2 - v1) * h2 / (h1 - h2);
    let truth = scan.volume;
    let pp = |v: f64, r: f64| 100.0 * (v - r) / r;
    let d = mesh_distances(&rec.mesh, hull_mesh.as_ref().unwrap(), 20_000, 7).unwrap();
    println!(
        "{name}: edge sections {} v / {} f, V = {:.4} cm³, A = {:.3} cm², {:.3} s (masks + sections); \
         exact hull (extrapolated) {:.4} cm³; truth {:.4} cm³; edge − hull {:+.3} pp, edge − truth {:+.3} pp, \
         hull − truth {:+.3} pp; Chamfer-L1 to the hull {:.3} mm, Hausdorff {:.3} mm",
        st.vertices,
        st.faces,
        st.volume * 1e6,
        st.area * 1e4,
        dt,
        exact * 1e6,
        truth * 1e6,
        pp(st.volume, exact),
        pp(st.volume, truth),
        pp(exact, truth),
        d.chamfer_l1 * 1e3,
        d.hausdorff * 1e3
    );
    assert!(
        pp(st.volume, exact).abs() <= 0.5,
        "{name}: edge-section volume {:+.3} pp from the exact hull",
        pp(st.volume, exact)
    );
    assert!(
        (v1 - v2).abs() / v2 < 0.01,
        "{name}: the carve has not converged"
    );
    Outcome {
        edge: st.volume,
        hull: exact,
        truth,
    }
}

#[test]
fn parametric_fruits_match_the_exact_visual_hull() {
    for (kind, seed) in [
        (FruitKind::Ellipsoid, 3),
        (FruitKind::Apple, 11),
        (FruitKind::Orange, 5),
    ] {
        let fruit = parametric_fruit(kind, seed, MeshResolution::default());
        let o = check(kind.name(), &fruit, seed);
        // A visual hull contains the object: never below the truth (up to pixel quantisation).
        assert!(
            o.hull > 0.99 * o.truth && o.edge > 0.99 * o.truth,
            "{}",
            kind.name()
        );
    }
}

#[test]
fn ycb_apple_and_orange_match_the_exact_visual_hull() {
    let Some(shared) = common::shared_dir("ycb_apple_and_orange_match_the_exact_visual_hull")
    else {
        return;
    };
    for name in ["plastic_apple", "plastic_orange"] {
        let obj = shared.join("data/real/ycb").join(name).join("textured.obj");
        let fruit = read_fruit_obj(&obj).unwrap();
        let o = check(name, &fruit, 1);
        assert!(o.hull > 0.99 * o.truth, "{name}");
    }
}

#[test]
fn section_view_rule_is_seed_000s_single_silhouette_estimate() {
    // Oracle: an ellipsoid's seed-000 sections (top half of each view only) are wider than the
    // hull's in perspective, never smaller; both meshes are watertight.
    let fruit = parametric_fruit(FruitKind::Ellipsoid, 2, MeshResolution::default());
    let params = TurntableParams {
        seed: 2,
        with_rgbd: false,
        ..TurntableParams::default()
    };
    let scan = synthesize(&fruit, &params).unwrap();
    let k = params.rgb.intrinsics;
    let imgs: Vec<&[u8]> = scan.rgb_images.iter().map(|v| v.as_slice()).collect();
    let mut vols = Vec::new();
    for rule in [SectionRule::SectionView, SectionRule::AllViews] {
        let sp = SilhouetteParams {
            sections: SectionParams {
                camera: SectionCamera::Perspective {
                    focal_px: k.fx,
                    distance: params.rgb.distance,
                },
                direction: Some(1.0),
                directions_per_view: 1,
                rule,
                ..SectionParams::default()
            },
            ..SilhouetteParams::default()
        };
        let rec = silhouettes_to_mesh(&imgs, k.width as usize, k.height as usize, &sp).unwrap();
        assert!(rec.mesh.topology().is_watertight());
        vols.push(rec.mesh.volume());
    }
    println!(
        "ellipsoid: section-view rule {:.4} cm³, all-views rule {:.4} cm³, truth {:.4} cm³",
        vols[0] * 1e6,
        vols[1] * 1e6,
        scan.volume * 1e6
    );
    assert!(vols[0] >= vols[1]);
}
