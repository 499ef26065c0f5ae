//! `synth turntable`: determinism (same seed → byte-identical files), 36 views at 10° steps, the
//! fruit's silhouette in every image against the exact projection of the true mesh turned by
//! k·10° (oracle: a triangle rasteriser independent of the ray caster), RGB-D depth on the true
//! surface within the stated noise model, and the true volume against the divergence theorem
//! (and, for the ellipsoid, against 4/3·π·abc; for the YCB apple, against mesh_gt.json).

mod common;

use pomona::TriangleMesh;
use pomona::io::obj::{read_mesh, read_obj, read_texture};
use pomona::synth::raycast::{Bvh, Ray};
use pomona::synth::turntable::{
    FruitKind, TurntableParams, fruit_from_obj, parametric_fruit, synthesize,
};
use pomona::synth::turntable_io::write_scan;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const SEED: u64 = 3;

struct Generated {
    _dir: tempfile::TempDir,
    path: PathBuf,
    seconds: f64,
}

fn generate(kind: FruitKind, seed: u64) -> Generated {
    let dir = tempfile::tempdir().unwrap();
    let t0 = std::time::Instant::now();
    let params = TurntableParams {
        seed,
        ..TurntableParams::default()
    };
    let fruit = parametric_fruit(kind, seed, params.mesh_resolution);
    let scan = synthesize(&fruit, &params).unwrap();
    write_scan(dir.path(), &scan).unwrap();
    let seconds = t0.elapsed().as_secs_f64();
    eprintln!(
        "{} seed {seed}: generated and written in {seconds:.2} s",
        kind.name()
    );
    Generated {
        path: dir.path().to_path_buf(),
        _dir: dir,
        seconds,
    }
}

/// The apple scan every test shares (generated once per test binary).
fn apple() -> &'static Generated {
    static G: OnceLock<Generated> = OnceLock::new();
    G.get_or_init(|| generate(FruitKind::Apple, SEED))
}

fn meta(dir: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(dir.join("turntable.json")).unwrap()).unwrap()
}

fn mat4(v: &Value) -> [[f64; 4]; 4] {
    let mut m = [[0.0; 4]; 4];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = v[i][j].as_f64().unwrap();
        }
    }
    m
}

fn files_under(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut e: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    e.sort();
    for p in e {
        if p.is_dir() {
            files_under(&p, out);
        } else {
            out.push(p);
        }
    }
}

/// The 4×4 turn by `deg` degrees about z (the turntable axis).
fn rot_z4(deg: f64) -> [[f64; 4]; 4] {
    let (s, c) = deg.to_radians().sin_cos();
    [
        [c, -s, 0.0, 0.0],
        [s, c, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

#[test]
fn same_seed_gives_byte_identical_files_and_another_seed_differs() {
    let a = apple();
    let b = generate(FruitKind::Apple, SEED);
    let (mut fa, mut fb) = (Vec::new(), Vec::new());
    files_under(&a.path, &mut fa);
    files_under(&b.path, &mut fb);
    let rel = |v: &[PathBuf], root: &Path| -> Vec<PathBuf> {
        v.iter()
            .map(|p| p.strip_prefix(root).unwrap().to_path_buf())
            .collect()
    };
    assert_eq!(rel(&fa, &a.path), rel(&fb, &b.path));
    assert_eq!(
        fa.len(),
        36 + 2 * 3 * 36 + 2,
        "36 RGB, 2 passes × 36 × (colour, depth, cloud), mesh, json"
    );
    for (x, y) in fa.iter().zip(&fb) {
        assert!(
            std::fs::read(x).unwrap() == std::fs::read(y).unwrap(),
            "{x:?} differs between two runs with the same seed"
        );
    }
    let c = generate(FruitKind::Apple, SEED + 1);
    let img = "images/rgb_000.png";
    assert_ne!(
        std::fs::read(a.path.join(img)).unwrap(),
        std::fs::read(c.path.join(img)).unwrap(),
        "a different seed must change the images"
    );
    eprintln!(
        "render+write: {:.2} s and {:.2} s",
        a.seconds.max(b.seconds),
        c.seconds
    );
}

#[test]
fn thirty_six_views_at_ten_degree_steps_with_consistent_extrinsics() {
    let g = apple();
    let m = meta(&g.path);
    assert_eq!(m["seed"].as_u64(), Some(SEED));
    assert_eq!(m["fruit"], "apple");
    assert_eq!(m["views"].as_u64(), Some(36));
    for section in ["rgb", "rgbd"] {
        let s = &m[section];
        let frames = s["frames"].as_array().unwrap();
        assert_eq!(frames.len(), 36);
        let w2c = mat4(&s["camera"]["world_to_camera"]);
        for (k, f) in frames.iter().enumerate() {
            let angle = f["angle_deg"].as_f64().unwrap();
            assert_eq!(angle, 10.0 * k as f64);
            for file in f["files"].as_array().unwrap() {
                assert!(g.path.join(file.as_str().unwrap()).exists(), "{file}");
            }
            // object_to_camera = world_to_camera · R_z(θ_k)
            let rz = rot_z4(angle);
            assert_eq!(mat4(&f["object_to_world"])[0][0], rz[0][0]);
            let o2c = mat4(&f["object_to_camera"]);
            for i in 0..4 {
                for j in 0..4 {
                    let e: f64 = (0..4).map(|q| w2c[i][q] * rz[q][j]).sum();
                    assert!((e - o2c[i][j]).abs() < 1e-12, "{section} frame {k}");
                }
            }
        }
    }
    for k in 0..36 {
        let name = format!("images/rgb_{:03}.png", 10 * k);
        let img = image::open(g.path.join(&name)).unwrap();
        assert_eq!((img.width(), img.height()), (640, 480), "{name}");
    }
    // The second pass: the same rig and angles, the fruit flipped (its +z within the
    // documented 4° tilt of −z) at a placement written only under truth_* names.
    let s = &m["rgbd_flipped"];
    let w2c = mat4(&s["camera"]["world_to_camera"]);
    assert_eq!(w2c, mat4(&m["rgbd"]["camera"]["world_to_camera"]));
    let pl = &s["truth_placement"];
    let f = mat4(&pl["object_to_world_at_angle_0"]);
    let tilt = (-f[2][2]).clamp(-1.0, 1.0).acos().to_degrees();
    assert!(tilt <= 4.0 + 1e-9, "flip tilt {tilt}°");
    assert!((tilt - pl["tilt_deg"].as_f64().unwrap()).abs() < 1e-6);
    for row in &f[..3] {
        assert!(row[3].abs() <= 0.004, "offset {}", row[3]);
    }
    let frames = s["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 36);
    for (k, fr) in frames.iter().enumerate() {
        assert!(
            fr.get("object_to_camera").is_none(),
            "truth under a plain name"
        );
        let angle = fr["angle_deg"].as_f64().unwrap();
        assert_eq!(angle, 10.0 * k as f64);
        for file in fr["files"].as_array().unwrap() {
            assert!(g.path.join(file.as_str().unwrap()).exists(), "{file}");
        }
        let rz = rot_z4(angle);
        let o2c = mat4(&fr["truth_object_to_camera"]);
        for i in 0..4 {
            for j in 0..4 {
                let e: f64 = (0..4)
                    .map(|q| w2c[i][q] * (0..4).map(|r| rz[q][r] * f[r][j]).sum::<f64>())
                    .sum();
                assert!((e - o2c[i][j]).abs() < 1e-12, "flipped frame {k}");
            }
        }
    }
    // The RGB camera is perpendicular to the axis: its optical axis has no z component.
    let w2c = mat4(&m["rgb"]["camera"]["world_to_camera"]);
    assert!(w2c[2][2].abs() < 1e-15);
}

/// Hue (degrees), saturation and value of an RGB pixel in [0, 1].
fn hsv(p: [f64; 3]) -> (f64, f64, f64) {
    let max = p[0].max(p[1]).max(p[2]);
    let min = p[0].min(p[1]).min(p[2]);
    let d = max - min;
    let h = if d == 0.0 {
        0.0
    } else if max == p[0] {
        60.0 * ((p[1] - p[2]) / d).rem_euclid(6.0)
    } else if max == p[1] {
        60.0 * ((p[2] - p[0]) / d + 2.0)
    } else {
        60.0 * ((p[0] - p[1]) / d + 4.0)
    };
    (h, if max > 0.0 { d / max } else { 0.0 }, max)
}

/// Chroma-key mask (ALGORITHMS.md §12.3 step 1) with the screen hue estimated as the median hue
/// of the image border: fruit = not (hue within ±25°, S ≥ 0.25, V ≥ 0.15).
fn chroma_mask(img: &image::RgbImage) -> Vec<bool> {
    let (w, h) = img.dimensions();
    let px = |x: u32, y: u32| img.get_pixel(x, y).0.map(|c| f64::from(c) / 255.0);
    let mut border: Vec<f64> = (0..w)
        .flat_map(|x| [hsv(px(x, 0)).0, hsv(px(x, h - 1)).0])
        .chain((0..h).flat_map(|y| [hsv(px(0, y)).0, hsv(px(w - 1, y)).0]))
        .collect();
    border.sort_by(f64::total_cmp);
    let h_bg = border[border.len() / 2];
    assert!((60.0..=300.0).contains(&h_bg), "screen hue {h_bg}");
    let mut mask = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let (hh, s, v) = hsv(px(x, y));
            let dh = (hh - h_bg).abs().min(360.0 - (hh - h_bg).abs());
            mask.push(!(dh <= 25.0 && s >= 0.25 && v >= 0.15));
        }
    }
    mask
}

/// Exact projection: pixel centres (u, v) covered by any projected triangle of the mesh.
fn project_mask(mesh: &TriangleMesh, o2c: &[[f64; 4]; 4], cam: &Value) -> Vec<bool> {
    let k = &cam["intrinsics"];
    let (w, h) = (
        k["width"].as_u64().unwrap() as usize,
        k["height"].as_u64().unwrap() as usize,
    );
    let (fx, fy, cx, cy) = (
        k["fx"].as_f64().unwrap(),
        k["fy"].as_f64().unwrap(),
        k["cx"].as_f64().unwrap(),
        k["cy"].as_f64().unwrap(),
    );
    let proj: Vec<[f64; 2]> = mesh
        .vertices
        .iter()
        .map(|p| {
            let c: Vec<f64> = (0..3)
                .map(|i| o2c[i][0] * p[0] + o2c[i][1] * p[1] + o2c[i][2] * p[2] + o2c[i][3])
                .collect();
            assert!(c[2] > 0.0);
            [fx * c[0] / c[2] + cx, fy * c[1] / c[2] + cy]
        })
        .collect();
    let mut mask = vec![false; w * h];
    for f in &mesh.faces {
        let [a, b, c] = f.map(|i| proj[i as usize]);
        let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        if area == 0.0 {
            continue;
        }
        let x0 = a[0].min(b[0]).min(c[0]).ceil().max(0.0) as usize;
        let x1 = (a[0].max(b[0]).max(c[0]).floor() as usize).min(w - 1);
        let y0 = a[1].min(b[1]).min(c[1]).ceil().max(0.0) as usize;
        let y1 = (a[1].max(b[1]).max(c[1]).floor() as usize).min(h - 1);
        let edge = |p: [f64; 2], q: [f64; 2], x: f64, y: f64| {
            ((q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0])) * area.signum()
        };
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (xf, yf) = (x as f64, y as f64);
                if edge(a, b, xf, yf) >= 0.0
                    && edge(b, c, xf, yf) >= 0.0
                    && edge(c, a, xf, yf) >= 0.0
                {
                    mask[y * w + x] = true;
                }
            }
        }
    }
    mask
}

fn iou(a: &[bool], b: &[bool]) -> f64 {
    let inter = a.iter().zip(b).filter(|(x, y)| **x && **y).count();
    let union = a.iter().zip(b).filter(|(x, y)| **x || **y).count();
    inter as f64 / union as f64
}

fn check_silhouettes(dir: &Path, min_iou: f64, frames: &[usize]) -> f64 {
    let m = meta(dir);
    let mesh_path = dir.join("mesh_gt.obj");
    let mesh = read_mesh(&mesh_path, &std::fs::read(&mesh_path).unwrap()).unwrap();
    let cam = &m["rgb"]["camera"];
    let mut worst: f64 = 1.0;
    for &k in frames {
        let f = &m["rgb"]["frames"][k];
        let img = image::open(dir.join(f["files"][0].as_str().unwrap()))
            .unwrap()
            .to_rgb8();
        let seen = chroma_mask(&img);
        let truth = project_mask(&mesh, &mat4(&f["object_to_camera"]), cam);
        let n_truth = truth.iter().filter(|&&x| x).count();
        assert!(
            n_truth > 10_000,
            "frame {k}: fruit covers only {n_truth} pixels"
        );
        let j = iou(&seen, &truth);
        assert!(j >= min_iou, "frame {k}: silhouette IoU {j:.5} < {min_iou}");
        worst = worst.min(j);
    }
    worst
}

#[test]
fn silhouette_in_every_image_matches_the_projection_of_the_turned_true_mesh() {
    let g = apple();
    let frames: Vec<usize> = (0..36).collect();
    // The brief asks for IoU ≥ 0.99; ray casting through pixel centres is exact, so the only
    // losses are chroma-key errors, and we hold it to 0.999.
    let worst = check_silhouettes(&g.path, 0.999, &frames);
    eprintln!("apple: worst silhouette IoU over 36 views = {worst:.6}");
    // The match must depend on the angle: image k against the projection at the wrong angle
    // scores clearly lower than against the right one (the apple is not a body of revolution).
    let m = meta(&g.path);
    let mesh_path = g.path.join("mesh_gt.obj");
    let mesh = read_mesh(&mesh_path, &std::fs::read(&mesh_path).unwrap()).unwrap();
    let cam = &m["rgb"]["camera"];
    for (shown, posed) in [(9usize, 0usize), (1, 0), (18, 0)] {
        let f = &m["rgb"]["frames"][shown];
        let img = image::open(g.path.join(f["files"][0].as_str().unwrap()))
            .unwrap()
            .to_rgb8();
        let seen = chroma_mask(&img);
        let right = iou(
            &seen,
            &project_mask(&mesh, &mat4(&f["object_to_camera"]), cam),
        );
        let wrong_pose = mat4(&m["rgb"]["frames"][posed]["object_to_camera"]);
        let wrong = iou(&seen, &project_mask(&mesh, &wrong_pose, cam));
        eprintln!(
            "apple: image {}° vs projection at {}°: IoU {wrong:.6} (at the right angle {right:.6})",
            10 * shown,
            10 * posed
        );
        assert!(
            wrong < right - 1e-3,
            "rotation by {}° not visible in the silhouette",
            10 * (shown - posed)
        );
    }
}

/// Both RGB-D passes' depth and clouds on the true surface (the second under its true
/// placement); the flipped pass sees the bottom the first pass never does.
#[test]
fn rgbd_depth_and_clouds_lie_on_the_true_surface_within_the_noise_model() {
    let g = apple();
    let m = meta(&g.path);
    let low = |z: &[f64]| z.iter().copied().fold(f64::INFINITY, f64::min);
    let first = check_rgbd_section(g, &m, "rgbd", "object_to_camera");
    let flipped = check_rgbd_section(g, &m, "rgbd_flipped", "truth_object_to_camera");
    let (zmin1, zmin2) = (low(&first), low(&flipped));
    let below = flipped.iter().filter(|&&z| z < zmin1).count();
    eprintln!(
        "lowest object z seen: first pass {:.2} mm, flipped pass {:.2} mm; {below} flipped-pass readings below the first pass's lowest",
        zmin1 * 1e3,
        zmin2 * 1e3
    );
    assert!(
        below > 1000,
        "the flipped pass sees no more of the bottom ({below})"
    );
}

/// One RGB-D section's depth and clouds against the true mesh; returns the object-frame z of
/// every checked reading's surface point.
fn check_rgbd_section(g: &Generated, m: &Value, section: &str, o2c_key: &str) -> Vec<f64> {
    let mesh_path = g.path.join("mesh_gt.obj");
    let mesh = read_mesh(&mesh_path, &std::fs::read(&mesh_path).unwrap()).unwrap();
    let tris: Vec<_> = mesh
        .faces
        .iter()
        .map(|f| f.map(|i| mesh.vertices[i as usize]))
        .collect();
    let bvh = Bvh::build(tris);
    let s = &m[section];
    let k = &s["camera"]["intrinsics"];
    let (w, h) = (
        k["width"].as_u64().unwrap() as usize,
        k["height"].as_u64().unwrap() as usize,
    );
    let (fx, fy, cx, cy) = (
        k["fx"].as_f64().unwrap(),
        k["fy"].as_f64().unwrap(),
        k["cx"].as_f64().unwrap(),
        k["cy"].as_f64().unwrap(),
    );
    // The flipped pass shares the first pass's depth model.
    let kn = m["rgbd"]["depth"]["noise_k_per_m"].as_f64().unwrap();
    let (mut sum_sq_norm, mut n_all, mut n_fruit_px) = (0.0, 0usize, 0usize);
    let mut z_seen = Vec::new();
    let mut worst: f64 = 0.0;
    for f in s["frames"].as_array().unwrap().iter().step_by(3) {
        let files = f["files"].as_array().unwrap();
        let depth = image::open(g.path.join(files[1].as_str().unwrap()))
            .unwrap()
            .to_luma16();
        assert_eq!(depth.dimensions(), (w as u32, h as u32));
        let o2c = mat4(&f[o2c_key]);
        // Camera centre and ray directions in the object frame: c = −Rᵀt, d = Rᵀ·d_cam.
        let rt = |v: [f64; 3]| [0, 1, 2].map(|j| (0..3).map(|i| o2c[i][j] * v[i]).sum::<f64>());
        let t = [o2c[0][3], o2c[1][3], o2c[2][3]];
        let c = rt(t).map(|x| -x);
        let mut cloud_expect = Vec::new();
        for v in 0..h {
            for u in 0..w {
                let dc = [(u as f64 - cx) / fx, (v as f64 - cy) / fy, 1.0];
                let hit = bvh.closest_hit(&Ray::new(c, rt(dc)), 0.0, f64::INFINITY);
                let d = depth.get_pixel(u as u32, v as u32).0[0];
                if hit.is_some() {
                    n_fruit_px += 1;
                }
                if d == 0 {
                    continue;
                }
                let hit = hit.unwrap_or_else(|| panic!("depth {d} mm at ({u}, {v}) off the fruit"));
                let z = f64::from(d) / 1000.0;
                let sigma = kn * hit.t * hit.t;
                let res = z - hit.t;
                // Along the line of sight the residual bounds the distance to the surface.
                let bound = 6.0 * sigma + 0.0005;
                assert!(
                    res.abs() <= bound,
                    "residual {res} m > {bound} m at ({u}, {v})"
                );
                worst = worst.max(res.abs());
                let dir = rt(dc);
                z_seen.push(c[2] + hit.t * dir[2]);
                sum_sq_norm += res * res / (sigma * sigma + 1e-6 / 12.0);
                n_all += 1;
                cloud_expect.push([dc[0] * z, dc[1] * z, z]);
            }
        }
        // The PLY cloud is the same back-projection.
        let ply = g.path.join(files[2].as_str().unwrap());
        let cloud = pomona::io::read_cloud(&ply).unwrap();
        assert_eq!(cloud.len(), cloud_expect.len(), "{ply:?}");
        assert!(cloud.colors.is_some());
        for (p, q) in cloud.positions.iter().zip(&cloud_expect) {
            for a in 0..3 {
                assert!((p[a] - q[a]).abs() < 1e-6, "{ply:?}: {p:?} vs {q:?}");
            }
        }
    }
    let rms = (sum_sq_norm / n_all as f64).sqrt();
    let coverage = n_all as f64 / n_fruit_px as f64;
    eprintln!(
        "{section}: {n_all} depth pixels on the fruit ({:.1} % of its pixels), normalised RMS residual {rms:.3}, worst |residual| {:.2} mm",
        100.0 * coverage,
        worst * 1000.0
    );
    assert!(
        (0.9..1.1).contains(&rms),
        "{section}: noise RMS {rms} does not follow σ = k·z²"
    );
    assert!(
        coverage > 0.8,
        "{section}: too many depth holes ({coverage})"
    );
    z_seen
}

#[test]
fn true_volume_is_the_divergence_theorem_volume_of_a_closed_mesh() {
    let g = apple();
    let m = meta(&g.path);
    let mesh_path = g.path.join("mesh_gt.obj");
    let mesh = read_mesh(&mesh_path, &std::fs::read(&mesh_path).unwrap()).unwrap();
    let topo = mesh.topology();
    assert!(topo.is_watertight(), "{topo:?}");
    assert_eq!(topo.euler_characteristic(), 2);
    let v = m["true_volume_m3"].as_f64().unwrap();
    let a = m["true_area_m2"].as_f64().unwrap();
    assert!(
        ((mesh.volume() - v) / v).abs() < 1e-12,
        "{} vs {v}",
        mesh.volume()
    );
    assert!(((mesh.area() - a) / a).abs() < 1e-12);
    // A Fuji-sized apple: 70–85 mm across, 150–320 cm³.
    assert!((150e-6..320e-6).contains(&v), "apple volume {v}");
    eprintln!(
        "apple seed {SEED}: V = {:.3} cm³, A = {:.3} cm²",
        v * 1e6,
        a * 1e4
    );

    // Ellipsoid: the inscribed mesh's volume approaches 4/3·π·abc from below.
    let params = TurntableParams::default();
    let e = parametric_fruit(FruitKind::Ellipsoid, 11, params.mesh_resolution);
    let exact = e.analytic_volume.unwrap();
    let rel = (e.mesh.volume() - exact) / exact;
    eprintln!(
        "ellipsoid: mesh V = {:.6e}, 4/3·π·abc = {exact:.6e}, rel {rel:.2e}",
        e.mesh.volume()
    );
    assert!(rel < 0.0 && rel > -1e-3, "{rel}");
}

#[test]
fn ycb_textured_apple_renders_with_its_true_volume() {
    let Some(shared) = common::shared_dir("ycb_textured_apple_renders_with_its_true_volume") else {
        return;
    };
    let obj = shared.join("data/real/ycb/plastic_apple/textured.obj");
    let gt: Value = serde_json::from_slice(
        &std::fs::read(shared.join("oracles/c_ycb/apple/mesh_gt.json")).unwrap(),
    )
    .unwrap();
    let model = read_obj(&obj, &std::fs::read(&obj).unwrap()).unwrap();
    let tex = read_texture(model.diffuse_texture().unwrap()).unwrap();
    let fruit = fruit_from_obj(&model, Some(tex), "plastic_apple").unwrap();
    let params = TurntableParams {
        seed: 1,
        views: 6,
        step_deg: 60.0,
        with_rgbd: false,
        ..TurntableParams::default()
    };
    let scan = synthesize(&fruit, &params).unwrap();
    let dir = tempfile::tempdir().unwrap();
    write_scan(dir.path(), &scan).unwrap();
    let v_gt = gt["mesh"]["volume_m3"].as_f64().unwrap();
    assert!(
        ((scan.volume - v_gt) / v_gt).abs() < 1e-9,
        "{} vs {v_gt}",
        scan.volume
    );
    assert_eq!(scan.fruit.mesh.vertices.len(), 8194);
    let worst = check_silhouettes(dir.path(), 0.999, &[0, 1, 2, 3, 4, 5]);
    eprintln!(
        "YCB apple: V = {:.6e} m³ (oracle {v_gt:.6e}), worst IoU {worst:.5}",
        scan.volume
    );
}

#[test]
fn orange_and_ellipsoid_silhouettes_match_too() {
    for kind in [FruitKind::Orange, FruitKind::Ellipsoid] {
        let dir = tempfile::tempdir().unwrap();
        let params = TurntableParams {
            seed: 5,
            views: 4,
            step_deg: 90.0,
            with_rgbd: false,
            ..TurntableParams::default()
        };
        let fruit = parametric_fruit(kind, 5, params.mesh_resolution);
        write_scan(dir.path(), &synthesize(&fruit, &params).unwrap()).unwrap();
        let worst = check_silhouettes(dir.path(), 0.999, &[0, 1, 2, 3]);
        eprintln!("{}: worst IoU {worst:.6}", kind.name());
    }
}

#[test]
fn cli_runs_without_shared_data_and_is_deterministic() {
    let exe = env!("CARGO_BIN_EXE_pomona");
    let run = |dir: &Path| {
        let out = std::process::Command::new(exe)
            .args(["synth", "turntable", "--fruit", "orange", "--seed", "2"])
            .args(["--views", "3", "--step", "120", "-o"])
            .arg(dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let stdout = run(a.path());
    run(b.path());
    eprintln!("{stdout}");
    assert!(stdout.contains("volume"), "{stdout}");
    let (mut fa, mut fb) = (Vec::new(), Vec::new());
    files_under(a.path(), &mut fa);
    files_under(b.path(), &mut fb);
    assert_eq!(fa.len(), 3 + 2 * 3 * 3 + 2, "two RGB-D passes by default");
    for (x, y) in fa.iter().zip(&fb) {
        assert_eq!(x.file_name(), y.file_name());
        assert!(
            std::fs::read(x).unwrap() == std::fs::read(y).unwrap(),
            "{x:?}"
        );
    }
    let m = meta(a.path());
    assert_eq!(m["fruit"], "orange");
    let names: Vec<&str> = m["rgb"]["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["files"][0].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "images/rgb_000.png",
            "images/rgb_120.png",
            "images/rgb_240.png"
        ]
    );
}
