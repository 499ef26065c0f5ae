//! Writing a [`TurntableScan`] to a directory: the output stage of `pomona synth turntable`.
//!
//! Layout of `DIR`:
//! - `images/rgb_000.png … rgb_350.png`: the RGB views, named by the angle in degrees (by index
//!   `rgb_k0000.png …` when the angles are not distinct whole degrees below 1000).
//! - `rgbd/color_000.png`, `rgbd/depth_000.png` (16-bit grey PNG, millimetres, 0 = no reading),
//!   `rgbd/cloud_000.ply` (the depth back-projected into the camera frame, coloured, binary PLY
//!   through [`crate::io::write_cloud`]).
//! - `rgbd_flipped/` (when the scan has a second pass, [`crate::synth::turntable::FlipPass`]):
//!   the same three files per frame for the pass with the fruit turned upside down; its
//!   `turntable.json` section `rgbd_flipped` lists the angles and files, and the placement
//!   only under `truth_*` names (ground truth, never a reconstruction input).
//! - `mesh_gt.obj`: the true mesh in the object frame (positions, unit vertex normals).
//! - `turntable.json`: fruit, seed, true volume and area, the axis, every camera's intrinsics and
//!   extrinsics and each frame's angle and object-to-camera transform.
//!
//! Every file is written atomically and its bytes depend only on the scan, so the same seed gives
//! byte-identical directories.

use crate::atomic::write_atomic;
use crate::error::{Error, Result};
use crate::synth::turntable::{CameraRig, FramePose, Intrinsics, TurntableScan, world_to_camera};
use image::ImageEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

/// What [`write_scan`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct WrittenScan {
    /// Every file written, in order.
    pub files: Vec<PathBuf>,
    /// The metadata file.
    pub json: PathBuf,
}

#[derive(Serialize)]
struct CameraJson<'a> {
    model: &'static str,
    intrinsics: &'a Intrinsics,
    k: [[f64; 3]; 3],
    distortion: [f64; 5],
    distance_to_axis_m: f64,
    elevation_deg: f64,
    axis_in_image: &'static str,
    m_per_px_at_axis: f64,
    world_to_camera: [[f64; 4]; 4],
    camera_center_world: [f64; 3],
}

#[derive(Serialize)]
struct FrameJson<'a> {
    #[serde(flatten)]
    pose: &'a FramePose,
    files: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    n_points: Option<usize>,
}

#[derive(Serialize)]
struct MeshJson {
    file: &'static str,
    frame: &'static str,
    n_vertices: usize,
    n_triangles: usize,
    volume_m3: f64,
    area_m2: f64,
    volume_method: &'static str,
    watertight_consistently_oriented: bool,
    closed: bool,
    non_manifold_edges: usize,
    euler_characteristic: i64,
    analytic_volume_m3: Option<f64>,
    equivalent_diameter_m: f64,
    bbox_min: [f64; 3],
    bbox_max: [f64; 3],
    source_offset_m: [f64; 3],
}

#[derive(Serialize)]
struct Meta<'a> {
    generator: String,
    seed: u64,
    fruit: &'a str,
    source: &'a str,
    shape: std::collections::BTreeMap<&'a str, f64>,
    units: &'static str,
    conventions: &'static str,
    axis: AxisJson,
    views: usize,
    step_deg: f64,
    true_volume_m3: f64,
    true_area_m2: f64,
    mesh_gt: MeshJson,
    background_rgb: [f64; 3],
    background: &'static str,
    lighting: &'static str,
    pixel_noise_sigma: f64,
    rgb: SectionJson<'a>,
    #[serde(skip_serializing_if = "Option::is_none")]
    rgbd: Option<SectionJson<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    rgbd_flipped: Option<FlippedJson<'a>>,
}

/// The second (flipped) RGB-D pass: its frames carry only the angle and the files as inputs;
/// the placement and the per-frame object transforms are truth, named so.
#[derive(Serialize)]
struct FlippedJson<'a> {
    about: &'static str,
    camera: CameraJson<'a>,
    truth_placement: PlacementJson,
    frames: Vec<FlippedFrameJson>,
}

#[derive(Serialize)]
struct PlacementJson {
    object_to_world_at_angle_0: [[f64; 4]; 4],
    composition: &'static str,
    yaw_deg: f64,
    tilt_deg: f64,
    tilt_axis_deg: f64,
    offset_m: [f64; 3],
}

#[derive(Serialize)]
struct FlippedFrameJson {
    index: usize,
    angle_deg: f64,
    truth_object_to_world: [[f64; 4]; 4],
    truth_object_to_camera: [[f64; 4]; 4],
    files: Vec<String>,
    n_points: Option<usize>,
}

#[derive(Serialize)]
struct AxisJson {
    frame: &'static str,
    point: [f64; 3],
    direction: [f64; 3],
    rotation: &'static str,
}

#[derive(Serialize)]
struct SectionJson<'a> {
    camera: CameraJson<'a>,
    #[serde(skip_serializing_if = "Option::is_none")]
    depth: Option<DepthJson>,
    frames: Vec<FrameJson<'a>>,
}

#[derive(Serialize)]
struct DepthJson {
    format: &'static str,
    unit: &'static str,
    registered_to_color: bool,
    noise: &'static str,
    noise_k_per_m: f64,
    grazing_cos_min: f64,
    clouds: &'static str,
}

fn camera_json(rig: &CameraRig) -> CameraJson<'_> {
    let (_, c) = rig.pose();
    CameraJson {
        model: "pinhole, no distortion; pixel (u, v) centred at (u, v); x right, y down, z forward",
        intrinsics: &rig.intrinsics,
        k: rig.intrinsics.matrix(),
        distortion: [0.0; 5],
        distance_to_axis_m: rig.distance,
        elevation_deg: rig.elevation_deg,
        axis_in_image: if rig.axis_horizontal {
            "horizontal: +z of the object points to the image right"
        } else {
            "vertical: +z of the object points up the image"
        },
        m_per_px_at_axis: rig.distance / rig.intrinsics.fx,
        world_to_camera: world_to_camera(rig),
        camera_center_world: c,
    }
}

fn png_rgb(path: &Path, w: &mut dyn Write, rgb: &[u8], k: &Intrinsics) -> Result<()> {
    PngEncoder::new_with_quality(w, CompressionType::Fast, FilterType::Sub)
        .write_image(rgb, k.width, k.height, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::io(path, std::io::Error::other(e)))
}

fn png_depth(path: &Path, w: &mut dyn Write, depth: &[u16], k: &Intrinsics) -> Result<()> {
    // PNG stores 16-bit samples big-endian; the encoder takes them in native order.
    let bytes: Vec<u8> = depth.iter().flat_map(|d| d.to_ne_bytes()).collect();
    PngEncoder::new_with_quality(w, CompressionType::Fast, FilterType::Sub)
        .write_image(&bytes, k.width, k.height, image::ExtendedColorType::L16)
        .map_err(|e| Error::io(path, std::io::Error::other(e)))
}

/// File stem of frame `i` at `angle` given the whole set of poses.
fn stem(poses: &[FramePose], i: usize) -> String {
    let whole = poses
        .iter()
        .all(|p| p.angle_deg.fract() == 0.0 && p.angle_deg >= 0.0 && p.angle_deg < 1000.0);
    let mut angles: Vec<i64> = poses.iter().map(|p| p.angle_deg as i64).collect();
    angles.dedup();
    match poses.get(i) {
        Some(p) if whole && angles.len() == poses.len() => format!("{:03}", p.angle_deg as i64),
        _ => format!("k{i:04}"),
    }
}

fn mkdir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

/// One frame as listed in `turntable.json`: its pose, its files (relative to the scan
/// folder) and its number of cloud points.
type ListedFrame<'a> = (&'a FramePose, Vec<String>, Option<usize>);

/// Writes one RGB-D pass into `dir/sub/` (`color_*.png`, `depth_*.png`, `cloud_*.ply`),
/// appending the paths to `files`.
#[allow(clippy::too_many_arguments)]
fn write_rgbd_pass<'a>(
    dir: &Path,
    sub: &str,
    poses: &'a [FramePose],
    color: &[Vec<u8>],
    depth: &[Vec<u16>],
    clouds: &[crate::PointCloud],
    k: &Intrinsics,
    files: &mut Vec<PathBuf>,
) -> Result<Vec<ListedFrame<'a>>> {
    let mut out = Vec::with_capacity(poses.len());
    if poses.is_empty() {
        return Ok(out);
    }
    let folder = dir.join(sub);
    mkdir(&folder)?;
    for (i, pose) in poses.iter().enumerate() {
        let s = stem(poses, i);
        let (cn, dn, pn) = (
            format!("color_{s}.png"),
            format!("depth_{s}.png"),
            format!("cloud_{s}.ply"),
        );
        let (cp, dp, pp) = (folder.join(&cn), folder.join(&dn), folder.join(&pn));
        if let Some(c) = color.get(i) {
            write_atomic(&cp, |w| png_rgb(&cp, w, c, k))?;
            files.push(cp);
        }
        if let Some(d) = depth.get(i) {
            write_atomic(&dp, |w| png_depth(&dp, w, d, k))?;
            files.push(dp);
        }
        let n_points = clouds.get(i).map(|c| c.len());
        if let Some(cloud) = clouds.get(i) {
            crate::io::write_cloud(&pp, cloud)?;
            files.push(pp);
        }
        out.push((
            pose,
            vec![
                format!("{sub}/{cn}"),
                format!("{sub}/{dn}"),
                format!("{sub}/{pn}"),
            ],
            n_points,
        ));
    }
    Ok(out)
}

/// Writes the scan under `dir` (created if needed) and returns the list of files.
pub fn write_scan(dir: &Path, scan: &TurntableScan) -> Result<WrittenScan> {
    let mut files = Vec::new();
    let images = dir.join("images");
    mkdir(&images)?;
    let p = &scan.params;
    let mut rgb_frames = Vec::new();
    for (i, (pose, img)) in scan.rgb_poses.iter().zip(&scan.rgb_images).enumerate() {
        let name = format!("rgb_{}.png", stem(&scan.rgb_poses, i));
        let path = images.join(&name);
        write_atomic(&path, |w| png_rgb(&path, w, img, &p.rgb.intrinsics))?;
        files.push(path);
        rgb_frames.push(FrameJson {
            pose,
            files: vec![format!("images/{name}")],
            n_points: None,
        });
    }
    let rgbd_frames: Vec<FrameJson> = write_rgbd_pass(
        dir,
        "rgbd",
        &scan.rgbd_poses,
        &scan.rgbd_color,
        &scan.rgbd_depth,
        &scan.clouds,
        &p.rgbd.intrinsics,
        &mut files,
    )?
    .into_iter()
    .map(|(pose, files, n_points)| FrameJson {
        pose,
        files,
        n_points,
    })
    .collect();
    let flipped_frames: Vec<FlippedFrameJson> = match &scan.flip {
        Some(f) => write_rgbd_pass(
            dir,
            "rgbd_flipped",
            &f.poses,
            &f.color,
            &f.depth,
            &f.clouds,
            &p.rgbd.intrinsics,
            &mut files,
        )?
        .into_iter()
        .map(|(pose, files, n_points)| FlippedFrameJson {
            index: pose.index,
            angle_deg: pose.angle_deg,
            truth_object_to_world: pose.object_to_world,
            truth_object_to_camera: pose.object_to_camera,
            files,
            n_points,
        })
        .collect(),
        None => Vec::new(),
    };
    let mesh_path = dir.join("mesh_gt.obj");
    write_atomic(&mesh_path, |w| {
        crate::io::obj::write_mesh(&mesh_path, w, &scan.fruit.mesh)
    })?;
    files.push(mesh_path);

    let m = &scan.fruit.mesh;
    let topo = m.topology();
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for v in &m.vertices {
        for a in 0..3 {
            lo[a] = lo[a].min(v[a]);
            hi[a] = hi[a].max(v[a]);
        }
    }
    let meta = Meta {
        generator: format!("pomona {} synth turntable", env!("CARGO_PKG_VERSION")),
        seed: p.seed,
        fruit: &scan.fruit.name,
        source: &scan.fruit.source,
        shape: scan
            .fruit
            .shape
            .iter()
            .map(|(k, v)| (k.as_str(), *v))
            .collect(),
        units: "metres, degrees; depth PNG in millimetres",
        conventions: "object frame: the fruit's stalk-calyx axis is +z, the rotation axis is z through the origin, mesh_gt.obj is in this frame. World frame: the turntable; at frame k the object has turned by angle_deg counter-clockwise about +z, p_world = object_to_world * p_object. Camera: OpenCV (x right, y down, z forward), p_camera = object_to_camera * p_object = world_to_camera * object_to_world * p_object. Matrices are 4x4 row-major.",
        axis: AxisJson {
            frame: "world (= object)",
            point: [0.0; 3],
            direction: [0.0, 0.0, 1.0],
            rotation: "counter-clockwise about +direction (right-hand rule), angle_deg = index * step_deg",
        },
        views: p.views,
        step_deg: p.step_deg,
        true_volume_m3: scan.volume,
        true_area_m2: scan.area,
        mesh_gt: MeshJson {
            file: "mesh_gt.obj",
            frame: "object",
            n_vertices: m.vertices.len(),
            n_triangles: m.faces.len(),
            volume_m3: scan.volume,
            area_m2: scan.area,
            volume_method: "divergence theorem, V = 1/6 sum v0.(v1 x v2); A = 1/2 sum |(v1-v0)x(v2-v0)|",
            watertight_consistently_oriented: topo.is_watertight(),
            closed: topo.is_closed(),
            non_manifold_edges: topo.non_manifold_edges,
            euler_characteristic: topo.euler_characteristic(),
            analytic_volume_m3: scan.fruit.analytic_volume,
            equivalent_diameter_m: (6.0 * scan.volume / std::f64::consts::PI).cbrt(),
            bbox_min: lo,
            bbox_max: hi,
            source_offset_m: scan.fruit.offset,
        },
        background_rgb: scan.background,
        background: "chroma-key screen of background_rgb, multiplied by a vignette, a vertical gradient and a soft shadow behind the fruit, plus pixel noise: estimate it, do not assume it",
        lighting: "one lamp above-left of each camera, fixed in the world; Lambert (ambient 0.28) plus a Blinn highlight",
        pixel_noise_sigma: p.pixel_noise,
        rgb: SectionJson {
            camera: camera_json(&p.rgb),
            depth: None,
            frames: rgb_frames,
        },
        rgbd_flipped: scan
            .flip
            .as_ref()
            .filter(|_| !flipped_frames.is_empty())
            .map(|f| FlippedJson {
                about: "second RGB-D pass: the same rig and turntable angles, the fruit turned upside down and put back by hand (an unknown placement). Read only angle_deg and files; every truth_* field is ground truth for evaluation, never an input to a reconstruction",
                camera: camera_json(&p.rgbd),
                truth_placement: PlacementJson {
                    object_to_world_at_angle_0: f.placement_truth,
                    composition: "R_z(yaw) * R_tilt(axis in the xy plane at tilt_axis_deg from +x, tilt_deg) * R_x(180 deg), then + offset_m",
                    yaw_deg: f.yaw_deg,
                    tilt_deg: f.tilt_deg,
                    tilt_axis_deg: f.tilt_axis_deg,
                    offset_m: f.offset,
                },
                frames: flipped_frames,
            }),
        rgbd: (!rgbd_frames.is_empty()).then(|| SectionJson {
            camera: camera_json(&p.rgbd),
            depth: Some(DepthJson {
                format: "16-bit greyscale PNG",
                unit: "millimetre, camera z (not ray length), 0 = no reading",
                registered_to_color: true,
                noise: "z_measured = round(1000 * (z + N(0, (k z^2)^2))) mm; no reading where the surface cosine to the view ray is below grazing_cos_min; the screen is beyond range (0)",
                noise_k_per_m: p.depth_noise_k,
                grazing_cos_min: p.grazing_cos_min,
                clouds: "cloud_*.ply: every pixel with depth, x = (u - cx) z / fx, y = (v - cy) z / fy, z = depth/1000, in the camera frame, coloured from color_*.png",
            }),
            frames: rgbd_frames,
        }),
    };
    let json = dir.join("turntable.json");
    let mut bytes =
        serde_json::to_vec_pretty(&meta).map_err(|e| Error::io(&json, std::io::Error::other(e)))?;
    bytes.push(b'\n');
    crate::atomic::write_bytes_atomic(&json, &bytes)?;
    files.push(json.clone());
    Ok(WrittenScan { files, json })
}
