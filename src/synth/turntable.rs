//! Synthetic turntable scans with exact ground truth (issue 3 item 5): a fruit rotating about a
//! fixed axis, seen by (a) an RGB camera perpendicular to the axis in front of a chroma-key screen,
//! 36 images one per 10° (the set-up of seed 000, ALGORITHMS.md §12.3), and (b) a registered
//! RGB-D camera of the RealSense class looking at the same rotation from slightly above (seed 003,
//! §11.4), giving 16-bit depth in millimetres, colour, and a partial cloud per frame. By default
//! ([`TurntableParams::flip`]) the RGB-D camera scans a second turn with the fruit turned upside
//! down and put back by hand at a seeded, unknown placement ([`FlipParams`], [`FlipPass`]), so
//! that the bottom cap is seen too.
//!
//! Frames and conventions (also written to `turntable.json`):
//! - **Object frame**: the fruit's own frame; its stalk–calyx axis is +z and the rotation axis is
//!   the z axis through the origin. The ground-truth mesh is stored in this frame.
//! - **World frame**: fixed to the turntable. At frame k the object has turned by
//!   θ_k = k·Δθ counter-clockwise about +z: `p_world = R_z(θ_k)·p_object`.
//! - **Camera frame**: OpenCV convention, x right, y down, z forward; pinhole without distortion;
//!   pixel (u, v) has its centre at image coordinates (u, v), so `cx = (W − 1)/2` is the centre.
//!   Depth is the camera z, not the ray length.
//!
//! Rendering is exact ray casting (one ray through each pixel centre, [`crate::synth::raycast`]),
//! so the silhouette in image k is exactly the set of pixel centres covered by the projection of
//! the true mesh turned by θ_k. Shading is Lambert plus a Blinn highlight from a lamp beside the
//! camera; pixel noise, a vignetted background with a soft shadow behind the fruit, and seeded
//! variations of the background hue make the chroma key something to estimate, not a constant.
//!
//! Everything is deterministic given the seed: each image row draws its noise from its own
//! `ChaCha8Rng` stream, so the output does not depend on the thread count.
//!
//! This module computes images in memory; [`crate::synth::turntable_io`] writes them.

use crate::PointCloud;
use crate::error::{Error, Result};
use crate::io::obj::{ObjModel, Texture};
use crate::mesh::TriangleMesh;
use crate::synth::raycast::{Bvh, Ray};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::Serialize;
use std::f64::consts::PI;

/// The parametric fruits `synth turntable` generates without any external data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FruitKind {
    /// An apple with a stalk cavity, a calyx basin, five faint lobes and Fuji-like streaked
    /// red-over-yellow colouring.
    Apple,
    /// A slightly oblate sphere, orange, with a dimpled (pitted) peel in the shading.
    Orange,
    /// A plain tri-axial ellipsoid (yellow, lightly mottled); its analytic volume is known.
    Ellipsoid,
}

impl std::str::FromStr for FruitKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "apple" => Ok(FruitKind::Apple),
            "orange" => Ok(FruitKind::Orange),
            "ellipsoid" => Ok(FruitKind::Ellipsoid),
            other => Err(Error::InvalidParameter(format!(
                "unknown fruit `{other}` (apple, orange or ellipsoid)"
            ))),
        }
    }
}

impl FruitKind {
    /// The lower-case name used on the command line and in `turntable.json`.
    pub fn name(self) -> &'static str {
        match self {
            FruitKind::Apple => "apple",
            FruitKind::Orange => "orange",
            FruitKind::Ellipsoid => "ellipsoid",
        }
    }
}

/// Seeded look of a parametric fruit (phases of the colour pattern).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pattern {
    kind: FruitKind,
    blush_phase: f64,
    streak_phase: f64,
    mottle_phase: f64,
    /// Apple stalk: polar half-angle (rad) and the radius of the cavity floor it grows from.
    stalk: Option<(f64, f64)>,
}

/// How the surface gets its colour.
#[derive(Debug, Clone, PartialEq)]
enum Albedo {
    Procedural(Pattern),
    /// Per render-face corner texture coordinates and the image.
    Textured {
        corner_uv: Vec<[[f64; 2]; 3]>,
        texture: Texture,
    },
    Uniform([f64; 3]),
}

/// A fruit ready to render: its true mesh in the object frame and its colouring.
#[derive(Debug, Clone, PartialEq)]
pub struct FruitModel {
    /// `apple`, `orange`, `ellipsoid`, or `mesh` for a loaded scan.
    pub name: String,
    /// Where it came from (a description, or the mesh file name).
    pub source: String,
    /// The ground-truth mesh: welded, closed, outward (counter-clockwise) faces, with unit
    /// per-vertex normals, in metres in the object frame.
    pub mesh: TriangleMesh,
    /// Translation added to the source coordinates to centre a loaded mesh on the axis.
    pub offset: [f64; 3],
    /// The exact volume of the parametric shape when known (ellipsoid: 4/3·π·abc).
    pub analytic_volume: Option<f64>,
    /// Shape parameters (semi-axes or radius) for the record.
    pub shape: Vec<(String, f64)>,
    /// Faces rendered (indices into `mesh.vertices`, parallel to the colour data).
    render_faces: Vec<[u32; 3]>,
    albedo: Albedo,
    specular: f64,
}

/// Latitude–longitude resolution of parametric meshes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshResolution {
    /// Rings from pole to pole (the mesh has `rings − 1` latitude rows plus two poles).
    pub rings: usize,
    /// Vertices around each ring.
    pub segments: usize,
}

impl Default for MeshResolution {
    fn default() -> Self {
        MeshResolution {
            rings: 120,
            segments: 240,
        }
    }
}

fn seeded(seed: u64, stream: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(splitmix(seed ^ splitmix(stream)))
}

fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn mix(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: [f64; 3]) -> [f64; 3] {
    let l = dot(a, a).sqrt();
    if l > 0.0 {
        [a[0] / l, a[1] / l, a[2] / l]
    } else {
        [0.0, 0.0, 1.0]
    }
}

/// A closed latitude–longitude mesh of the star-shaped surface `r(direction)`.
/// `extra_rings` are polar angles added to the uniform rings (for fine detail such as a stalk).
fn radial_mesh(
    res: MeshResolution,
    extra_rings: &[f64],
    r: impl Fn([f64; 3], f64, f64) -> f64,
) -> TriangleMesh {
    let ns = res.segments.max(3);
    let mut thetas: Vec<f64> = (1..res.rings.max(3))
        .map(|i| PI * i as f64 / res.rings.max(3) as f64)
        .chain(extra_rings.iter().copied().filter(|t| *t > 0.0 && *t < PI))
        .collect();
    thetas.sort_by(f64::total_cmp);
    thetas.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    let nr = thetas.len() + 1;
    let mut v = Vec::with_capacity((nr - 1) * ns + 2);
    v.push([0.0, 0.0, r([0.0, 0.0, 1.0], 0.0, 0.0)]);
    for &th in &thetas {
        for j in 0..ns {
            let ph = 2.0 * PI * j as f64 / ns as f64;
            let d = [th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()];
            let rr = r(d, th, ph);
            v.push([rr * d[0], rr * d[1], rr * d[2]]);
        }
    }
    v.push([0.0, 0.0, -r([0.0, 0.0, -1.0], PI, 0.0)]);
    let south = (v.len() - 1) as u32;
    let idx = |i: usize, j: usize| (1 + (i - 1) * ns + (j % ns)) as u32;
    let mut f = Vec::with_capacity(2 * ns * (nr - 1));
    for j in 0..ns {
        f.push([0, idx(1, j), idx(1, j + 1)]);
    }
    for i in 1..nr - 1 {
        for j in 0..ns {
            let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
            f.push([a, b, c]);
            f.push([a, c, d]);
        }
    }
    for j in 0..ns {
        f.push([south, idx(nr - 1, j + 1), idx(nr - 1, j)]);
    }
    let mut mesh = TriangleMesh {
        vertices: v,
        faces: f,
        vertex_normals: None,
        vertex_colors: None,
    };
    orient_outward(&mut mesh);
    mesh.vertex_normals = Some(mesh.area_weighted_normals());
    mesh
}

fn orient_outward(mesh: &mut TriangleMesh) {
    if mesh.volume() < 0.0 {
        for f in &mut mesh.faces {
            f.swap(1, 2);
        }
    }
}

/// Polar half-angle of the apple stalk and the width of its flank (radians).
const STALK_THETA: f64 = 0.05;
const STALK_EDGE: f64 = 0.01;

/// Builds a parametric fruit. The seed varies its size (±4 %) and the phases of its colouring.
pub fn parametric_fruit(kind: FruitKind, seed: u64, res: MeshResolution) -> FruitModel {
    let mut rng = seeded(seed, 0xF2017);
    let mut jitter = |spread: f64| 1.0 + spread * (2.0 * rng.random::<f64>() - 1.0);
    let scale = jitter(0.04);
    let (a_j, c_j) = (jitter(0.02), jitter(0.02));
    let (blush_phase, streak_phase, mottle_phase) = (
        2.0 * PI * rng.random::<f64>(),
        2.0 * PI * rng.random::<f64>(),
        2.0 * PI * rng.random::<f64>(),
    );
    let lobe_phase = 2.0 * PI * rng.random::<f64>();
    let stalk_len = 0.016 * (0.85 + 0.3 * rng.random::<f64>());
    let mut stalk = None;
    let (mesh, analytic, shape, source, specular) = match kind {
        FruitKind::Ellipsoid => {
            let (a, b, c) = (0.040 * scale * a_j, 0.034 * scale, 0.030 * scale * c_j);
            let m = radial_mesh(res, &[], |d, _, _| {
                1.0 / ((d[0] / a).powi(2) + (d[1] / b).powi(2) + (d[2] / c).powi(2)).sqrt()
            });
            (
                m,
                Some(4.0 / 3.0 * PI * a * b * c),
                vec![("a".into(), a), ("b".into(), b), ("c".into(), c)],
                "parametric ellipsoid",
                0.10,
            )
        }
        FruitKind::Orange => {
            let (a, c) = (0.038 * scale * a_j, 0.0345 * scale * c_j);
            let m = radial_mesh(res, &[], |d, _, ph| {
                let e =
                    1.0 / ((d[0] * d[0] + d[1] * d[1]) / (a * a) + d[2] * d[2] / (c * c)).sqrt();
                // A faint irregularity so the silhouette is not a perfect ellipse.
                e * (1.0 + 0.006 * (3.0 * ph + lobe_phase).sin() * (1.0 - d[2] * d[2]))
            });
            (
                m,
                None,
                vec![("equatorial_radius".into(), a), ("polar_radius".into(), c)],
                "parametric orange (oblate spheroid, dimpled peel)",
                0.25,
            )
        }
        FruitKind::Apple => {
            let r0 = 0.0375 * scale * a_j;
            let flat = 0.90 * c_j;
            let body = move |d: [f64; 3], th: f64, ph: f64| {
                let s2 = d[0] * d[0] + d[1] * d[1];
                let base = r0 / (s2 + d[2] * d[2] / (flat * flat)).sqrt();
                let shoulder = 1.0 + 0.06 * s2 * d[2].max(-0.2);
                let cavity = 1.0 - 0.32 * (-(th / 0.30).powi(2)).exp();
                let calyx = 1.0 - 0.16 * (-((PI - th) / 0.28).powi(2)).exp();
                let lobes = 1.0
                    + 0.015 * (5.0 * ph + lobe_phase).cos() * (-((PI - th) / 0.8).powi(2)).exp();
                base * shoulder * cavity * calyx * lobes
            };
            // The stalk: a slender cone from the cavity floor, ~16 mm long and ~2.3 mm thick where
            // it leaves the fruit, meshed with fine rings near the pole.
            let floor = body([0.0, 0.0, 1.0], 0.0, 0.0);
            let tip = floor + stalk_len;
            stalk = Some((STALK_THETA + STALK_EDGE, floor));
            let fine: Vec<f64> = (1..=48).map(|i| 0.0025 * i as f64).collect();
            let m = radial_mesh(res, &fine, |d, th, ph| {
                let st = tip
                    * (1.0 - smoothstep(STALK_THETA - STALK_EDGE, STALK_THETA + STALK_EDGE, th));
                body(d, th, ph).max(st)
            });
            (
                m,
                None,
                vec![
                    ("radius".into(), r0),
                    ("height_ratio".into(), flat),
                    ("stalk_length".into(), stalk_len),
                ],
                "parametric apple (stalk in a stalk cavity, calyx basin, five faint lobes, Fuji-like streaks)",
                0.35,
            )
        }
    };
    let pattern = Pattern {
        kind,
        blush_phase,
        streak_phase,
        mottle_phase,
        stalk,
    };
    FruitModel {
        name: kind.name().to_string(),
        source: source.to_string(),
        render_faces: mesh.faces.clone(),
        mesh,
        offset: [0.0; 3],
        analytic_volume: analytic,
        shape,
        albedo: Albedo::Procedural(pattern),
        specular,
    }
}

/// A fruit from an OBJ scan file (e.g. a YCB `textured.obj`) with the `map_Kd` texture its
/// material names, if any: what `synth turntable --mesh` renders, in one call for the CLI and
/// for tests and benches that scan the real fruits.
pub fn read_fruit_obj(path: &std::path::Path) -> Result<FruitModel> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let model = crate::io::obj::read_obj(path, &bytes)?;
    let texture = match model.diffuse_texture() {
        Some(t) => Some(crate::io::obj::read_texture(t)?),
        None => None,
    };
    fruit_from_obj(&model, texture, &path.display().to_string())
}

/// A fruit from a loaded OBJ scan (e.g. a YCB `textured.obj`) and, optionally, its texture.
///
/// The mesh is welded by exact position (seams split vertices only in the texture), checked to be
/// closed, oriented outward and translated so that the centre of its bounding box is the origin:
/// the rotation axis is then the scan's own z axis through that centre.
pub fn fruit_from_obj(
    model: &ObjModel,
    texture: Option<Texture>,
    source: &str,
) -> Result<FruitModel> {
    let (mut mesh, remap) = model.to_mesh().welded_by_position();
    if mesh.faces.is_empty() {
        return Err(Error::InvalidInput(format!(
            "{source}: the mesh has no faces"
        )));
    }
    let topo = mesh.topology();
    if !topo.is_closed() {
        return Err(Error::InvalidInput(format!(
            "{source}: the mesh is not closed after welding ({} boundary, {} misoriented, {} unbalanced edges); its volume would be meaningless",
            topo.boundary_edges, topo.misoriented_edges, topo.unbalanced_edges
        )));
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in &mesh.vertices {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let offset = [
        -(lo[0] + hi[0]) / 2.0,
        -(lo[1] + hi[1]) / 2.0,
        -(lo[2] + hi[2]) / 2.0,
    ];
    for p in &mut mesh.vertices {
        for a in 0..3 {
            p[a] += offset[a];
        }
    }
    let flipped = mesh.volume() < 0.0;
    orient_outward(&mut mesh);
    mesh.vertex_normals = Some(mesh.area_weighted_normals());
    let mut render_faces = Vec::with_capacity(model.triangles.len());
    let mut corner_uv = Vec::with_capacity(model.triangles.len());
    let mut all_uv = true;
    for t in &model.triangles {
        let mut f = [0u32; 3];
        let mut uv = [[0.0; 2]; 3];
        for k in 0..3 {
            f[k] = *remap.get(t[k].v as usize).ok_or_else(|| {
                Error::InvalidInput(format!("{source}: face refers past the vertices"))
            })?;
            match t[k].vt.and_then(|i| model.texcoords.get(i as usize)) {
                Some(c) => uv[k] = *c,
                None => all_uv = false,
            }
        }
        if flipped {
            f.swap(1, 2);
            uv.swap(1, 2);
        }
        render_faces.push(f);
        corner_uv.push(uv);
    }
    let albedo = match texture {
        Some(texture) if all_uv => Albedo::Textured { corner_uv, texture },
        _ => Albedo::Uniform([0.75, 0.2, 0.15]),
    };
    Ok(FruitModel {
        name: "mesh".into(),
        source: source.to_string(),
        mesh,
        offset,
        analytic_volume: None,
        shape: Vec::new(),
        render_faces,
        albedo,
        specular: 0.2,
    })
}

/// Pinhole intrinsics in pixels (no distortion); pixel (u, v) is centred at (u, v).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// A centred principal point, `((W − 1)/2, (H − 1)/2)`, and square pixels.
    pub fn centred(width: u32, height: u32, f: f64) -> Intrinsics {
        Intrinsics {
            width,
            height,
            fx: f,
            fy: f,
            cx: (f64::from(width) - 1.0) / 2.0,
            cy: (f64::from(height) - 1.0) / 2.0,
        }
    }

    /// The 3×3 camera matrix K, row-major.
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }
}

/// Where a camera stands relative to the turntable.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CameraRig {
    /// Intrinsics.
    pub intrinsics: Intrinsics,
    /// Distance from the camera centre to the axis point at the origin, metres.
    pub distance: f64,
    /// Elevation of the viewing direction above the plane perpendicular to the axis, degrees
    /// (0 = perpendicular to the axis).
    pub elevation_deg: f64,
    /// True: the axis runs left→right in the image (seed 000); false: bottom→top (a turntable).
    pub axis_horizontal: bool,
}

impl CameraRig {
    /// World-to-camera rotation (rows = camera x, y, z axes in world) and the camera centre.
    pub fn pose(&self) -> ([[f64; 3]; 3], [f64; 3]) {
        let e = self.elevation_deg.to_radians();
        let centre = [0.0, -self.distance * e.cos(), self.distance * e.sin()];
        let z = normalize([-centre[0], -centre[1], -centre[2]]);
        if self.axis_horizontal {
            // Image right = +z (the axis), image down = z_c × x_c.
            let x = normalize(sub([0.0, 0.0, 1.0], {
                let k = dot([0.0, 0.0, 1.0], z);
                [z[0] * k, z[1] * k, z[2] * k]
            }));
            let y = cross(z, x);
            ([x, y, z], centre)
        } else {
            let x = normalize(cross(z, [0.0, 0.0, 1.0]));
            let y = cross(z, x);
            ([x, y, z], centre)
        }
    }
}

/// Everything `synth turntable` can be told. `Default` is the documented set-up.
#[derive(Debug, Clone, PartialEq)]
pub struct TurntableParams {
    /// Seed of every random choice (fruit size and pattern, background, noise).
    pub seed: u64,
    /// Number of positions in the full turn (36).
    pub views: usize,
    /// Rotation between positions, degrees (10).
    pub step_deg: f64,
    /// The RGB camera of seed 000: 640×480, f = 800 px (43.6° horizontal field of view, a
    /// webcam with a short telephoto setting), 0.30 m from the axis, perpendicular to it, the
    /// axis horizontal in the image: 0.375 mm per pixel at the axis.
    pub rgb: CameraRig,
    /// The registered RGB-D camera of seed 003 (RealSense D415-class colour-aligned depth):
    /// 640×480, f = 615 px, 0.35 m from the axis, 20° above the plane of rotation.
    pub rgbd: CameraRig,
    /// Also render the RGB-D frames.
    pub with_rgbd: bool,
    /// Depth noise σ(z) = `depth_noise_k` · z² (metres; 0.01 m⁻¹ = 2 % RMS at 2 m, about 1.2 mm
    /// at 0.35 m, the RealSense D4xx datasheet figure scaled quadratically).
    pub depth_noise_k: f64,
    /// Pixels whose surface is seen at more grazing angle than this cosine give no depth (0), as
    /// active stereo fails there.
    pub grazing_cos_min: f64,
    /// Chroma-key screen colour before shading; `None` = a seeded saturated green.
    pub background: Option<[f64; 3]>,
    /// Per-channel Gaussian pixel noise σ in [0, 1] units.
    pub pixel_noise: f64,
    /// Resolution of parametric meshes.
    pub mesh_resolution: MeshResolution,
    /// A second RGB-D pass with the fruit turned upside down and put back by hand (`None`: one
    /// pass). The camera of the first pass, 20° above the plane of rotation, never sees the
    /// bottom cap (its concave calyx basin on an apple); a scanner operator flips the fruit
    /// and scans it again, so two passes are the default.
    pub flip: Option<FlipParams>,
}

/// How the fruit is put back for the second RGB-D pass ([`TurntableParams::flip`]): turned by
/// 180° about a horizontal axis, then a random yaw about the turntable axis, a random tilt and
/// a random offset, as a hand sets it down. All drawn from the scan's seed (stream `0xF1F`).
///
/// The placement is ground truth: [`FlipPass::placement_truth`] and the `truth_*` fields of
/// `turntable.json`. The reconstruction must find it from the data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlipParams {
    /// Largest tilt away from an exact flip, degrees: the tilt angle is uniform in
    /// [0, `max_tilt_deg`] about a horizontal axis of uniform direction (default 4°).
    pub max_tilt_deg: f64,
    /// Largest offset of the fruit from where the first pass had it, metres: each of x, y
    /// (horizontal) and z is uniform in ±`max_offset` (default 4 mm).
    pub max_offset: f64,
}

impl Default for FlipParams {
    /// Up to 4° of tilt and ±4 mm of offset per axis; the yaw is always uniform in [0°, 360°).
    fn default() -> Self {
        FlipParams {
            max_tilt_deg: 4.0,
            max_offset: 0.004,
        }
    }
}

/// The second RGB-D pass of a scan ([`TurntableParams::flip`]): the same rig and turntable
/// angles, with the fruit flipped.
#[derive(Debug, Clone)]
pub struct FlipPass {
    /// Ground truth, never to be read by a reconstruction: 4×4 row-major
    /// `p_world = placement_truth · p_object` at turntable angle 0 of this pass (at frame k,
    /// `p_world = R_z(θ_k) · placement_truth · p_object`).
    pub placement_truth: [[f64; 4]; 4],
    /// The random parts of the placement (truth, for the record): yaw (°), tilt (°) and the
    /// tilt axis's direction in the horizontal plane (°), and the offset (metres).
    pub yaw_deg: f64,
    /// Tilt away from an exact flip, degrees.
    pub tilt_deg: f64,
    /// Direction of the horizontal tilt axis, degrees from +x.
    pub tilt_axis_deg: f64,
    /// Offset of the object origin in the world (metres).
    pub offset: [f64; 3],
    /// Per frame, the pose; `object_to_world` and `object_to_camera` include the placement.
    pub poses: Vec<FramePose>,
    /// Colour images (8-bit RGB, registered to the depth).
    pub color: Vec<Vec<u8>>,
    /// Depth in millimetres (0 = no reading).
    pub depth: Vec<Vec<u16>>,
    /// The depth back-projected into each camera frame (metres), coloured.
    pub clouds: Vec<PointCloud>,
}

impl Default for TurntableParams {
    fn default() -> Self {
        TurntableParams {
            seed: 0,
            views: 36,
            step_deg: 10.0,
            rgb: CameraRig {
                intrinsics: Intrinsics::centred(640, 480, 800.0),
                distance: 0.30,
                elevation_deg: 0.0,
                axis_horizontal: true,
            },
            rgbd: CameraRig {
                intrinsics: Intrinsics::centred(640, 480, 615.0),
                distance: 0.35,
                elevation_deg: 20.0,
                axis_horizontal: false,
            },
            with_rgbd: true,
            depth_noise_k: 0.01,
            grazing_cos_min: 0.2,
            background: None,
            pixel_noise: 0.012,
            mesh_resolution: MeshResolution::default(),
            flip: Some(FlipParams::default()),
        }
    }
}

impl TurntableParams {
    fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidParameter(m));
        if self.views == 0 || self.views > 3600 {
            return bad(format!("views = {} (1 to 3600)", self.views));
        }
        if !(self.step_deg.is_finite()) {
            return bad(format!("step = {}°", self.step_deg));
        }
        for (name, r) in [("rgb", &self.rgb), ("rgbd", &self.rgbd)] {
            let k = r.intrinsics;
            if k.width == 0 || k.height == 0 || k.width > 16384 || k.height > 16384 {
                return bad(format!("{name} image {}×{}", k.width, k.height));
            }
            if !(k.fx > 0.0 && k.fy > 0.0 && k.cx.is_finite() && k.cy.is_finite()) {
                return bad(format!("{name} intrinsics {k:?}"));
            }
            if !(r.distance > 0.0 && r.distance.is_finite() && r.elevation_deg.abs() < 90.0) {
                return bad(format!(
                    "{name} camera at {} m, elevation {}°",
                    r.distance, r.elevation_deg
                ));
            }
        }
        if !(self.depth_noise_k >= 0.0 && self.pixel_noise >= 0.0) {
            return bad("negative noise".into());
        }
        if let Some(f) = &self.flip
            && !(f.max_tilt_deg >= 0.0
                && f.max_tilt_deg <= 45.0
                && f.max_offset >= 0.0
                && f.max_offset <= 0.05)
        {
            return bad(format!(
                "flip tilt up to {}° (0 to 45), offset up to {} m (0 to 0.05)",
                f.max_tilt_deg, f.max_offset
            ));
        }
        Ok(())
    }
}

/// One rotation position and the transforms that go with it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FramePose {
    /// Frame number k.
    pub index: usize,
    /// θ_k = k·Δθ, degrees.
    pub angle_deg: f64,
    /// 4×4 row-major `p_world = T·p_object` (a rotation about the axis).
    pub object_to_world: [[f64; 4]; 4],
    /// 4×4 row-major `p_camera = T·p_object` for the camera this frame belongs to.
    pub object_to_camera: [[f64; 4]; 4],
}

/// The scan in memory: images, depth maps, partial clouds and the truth.
#[derive(Debug, Clone)]
pub struct TurntableScan {
    /// The fruit that was rendered (with its true mesh).
    pub fruit: FruitModel,
    /// The parameters used.
    pub params: TurntableParams,
    /// The chroma-key colour actually used (before shading).
    pub background: [f64; 3],
    /// RGB poses, one per view.
    pub rgb_poses: Vec<FramePose>,
    /// RGB images, row-major 8-bit RGB, `width × height × 3` bytes each.
    pub rgb_images: Vec<Vec<u8>>,
    /// RGB-D poses (empty without RGB-D).
    pub rgbd_poses: Vec<FramePose>,
    /// RGB-D colour images (8-bit RGB, registered to the depth).
    pub rgbd_color: Vec<Vec<u8>>,
    /// RGB-D depth in millimetres (0 = no reading), row-major.
    pub rgbd_depth: Vec<Vec<u16>>,
    /// Per RGB-D frame, the depth back-projected into the camera frame (metres) with colours;
    /// `viewpoint` is the camera centre (the origin).
    pub clouds: Vec<PointCloud>,
    /// True surface area of the mesh, m².
    pub area: f64,
    /// True volume of the mesh by the divergence theorem, m³.
    pub volume: f64,
    /// The second RGB-D pass (fruit flipped), when [`TurntableParams::flip`] asked for one and
    /// the RGB-D frames were rendered.
    pub flip: Option<FlipPass>,
}

fn rot_z(theta: f64) -> [[f64; 3]; 3] {
    let (s, c) = theta.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

fn mat_vec(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

fn mat_t_vec(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    ]
}

fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

fn homogeneous(r: &[[f64; 3]; 3], t: [f64; 3]) -> [[f64; 4]; 4] {
    // `+ 0.0` turns −0.0 into 0.0 so the JSON shows no negative zeros.
    let m = [
        [r[0][0], r[0][1], r[0][2], t[0]],
        [r[1][0], r[1][1], r[1][2], t[1]],
        [r[2][0], r[2][1], r[2][2], t[2]],
        [0.0, 0.0, 0.0, 1.0],
    ];
    m.map(|row| row.map(|x| x + 0.0))
}

/// The 4×4 world-to-camera transform of a rig, row-major.
pub fn world_to_camera(rig: &CameraRig) -> [[f64; 4]; 4] {
    let (r, c) = rig.pose();
    let t = mat_vec(&r, c);
    homogeneous(&r, [-t[0], -t[1], -t[2]])
}

fn frame_pose(rig: &CameraRig, index: usize, step_deg: f64) -> FramePose {
    let angle_deg = index as f64 * step_deg;
    let rz = rot_z(angle_deg.to_radians());
    let (r, c) = rig.pose();
    let rc = mat_mul(&r, &rz);
    let t = mat_vec(&r, c);
    FramePose {
        index,
        angle_deg,
        object_to_world: homogeneous(&rz, [0.0; 3]),
        object_to_camera: homogeneous(&rc, [-t[0], -t[1], -t[2]]),
    }
}

/// What a ray found, for shading.
#[derive(Clone, Copy)]
struct Surface {
    /// Camera z of the hit (metres).
    depth: f64,
    /// Albedo in [0, 1].
    albedo: [f64; 3],
    /// Unit shading normal, object frame.
    normal: [f64; 3],
    /// Cosine between the geometric normal and the reversed view ray.
    cos_view: f64,
    /// Hit point, object frame.
    point: [f64; 3],
}

fn procedural_albedo(p: &Pattern, x: [f64; 3]) -> [f64; 3] {
    let r = dot(x, x).sqrt().max(1e-12);
    let th = (x[2] / r).clamp(-1.0, 1.0).acos();
    let ph = x[1].atan2(x[0]);
    match p.kind {
        FruitKind::Apple => {
            let base = [0.84, 0.74, 0.34];
            let red = [0.74, 0.12, 0.10];
            let dark = [0.50, 0.05, 0.08];
            let blush = 0.72
                + 0.35 * (ph - p.blush_phase).cos()
                + 0.12 * (2.0 * (ph - p.mottle_phase)).cos()
                + 0.10 * th.cos();
            let streak = 0.5
                + 0.5
                    * (29.0 * ph
                        + p.streak_phase
                        + 2.5 * (3.0 * th + p.mottle_phase).sin()
                        + 1.3 * (11.0 * ph).sin())
                    .sin();
            let f = (smoothstep(0.2, 0.8, blush) * (0.7 + 0.4 * streak)).clamp(0.0, 1.0);
            let mut c = mix(base, mix(red, dark, 0.6 * streak), f);
            // Lenticels: small pale dots on a jittered grid over the surface.
            let cell = 0.0025;
            let q = x.map(|v| (v / cell).floor());
            let h = splitmix(
                (q[0] as i64 as u64).wrapping_mul(73_856_093)
                    ^ (q[1] as i64 as u64).wrapping_mul(19_349_663)
                    ^ (q[2] as i64 as u64).wrapping_mul(83_492_791),
            );
            if h.is_multiple_of(7) {
                let centre = [0, 1, 2].map(|a| {
                    (q[a] + 0.25 + 0.5 * ((h >> (8 * a + 8)) & 0xff) as f64 / 255.0) * cell
                });
                let d2 = dot(sub(x, centre), sub(x, centre));
                let w = (-d2 / (2.0 * (0.00025f64).powi(2))).exp();
                c = mix(c, [0.90, 0.82, 0.55], 0.6 * w);
            }
            if let Some((st, floor)) = p.stalk
                && th < st
                && r > floor + 0.0008
            {
                // Woody stalk, greener near the fruit, darker towards the cut tip.
                let along = ((r - floor) / 0.016).clamp(0.0, 1.0);
                return mix([0.42, 0.36, 0.16], [0.30, 0.20, 0.11], along);
            }
            let cavity = smoothstep(0.45, 0.12, th);
            let calyx = smoothstep(PI - 0.35, PI - 0.08, th);
            c = mix(c, [0.50, 0.45, 0.20], 0.8 * cavity);
            mix(c, [0.32, 0.26, 0.14], 0.85 * calyx)
        }
        FruitKind::Orange => {
            let base = [0.96, 0.52, 0.06];
            let k = 2.0 * PI / 0.0022;
            let dimple = (k * x[0] + p.mottle_phase).sin()
                * (k * x[1] + p.streak_phase).sin()
                * (k * x[2]).sin();
            let mottle = 1.0 + 0.04 * (5.0 * ph + 2.0 * th + p.blush_phase).sin();
            let s = mottle * (1.0 - 0.07 * (0.5 + 0.5 * dimple));
            let c = base.map(|v| (v * s).min(1.0));
            let navel = smoothstep(PI - 0.12, PI - 0.04, th);
            mix(c, [0.55, 0.45, 0.15], navel)
        }
        FruitKind::Ellipsoid => {
            let base = [0.90, 0.74, 0.18];
            let m = 1.0
                + 0.05 * (4.0 * ph + 3.0 * th + p.mottle_phase).sin()
                + 0.03 * (9.0 * th + p.streak_phase).sin();
            base.map(|v| (v * m).min(1.0))
        }
    }
}

struct Scene<'a> {
    fruit: &'a FruitModel,
    bvh: Bvh,
}

impl Scene<'_> {
    /// Casts the ray `origin + t·dir` (object frame) and describes the hit.
    fn trace(&self, origin: [f64; 3], dir: [f64; 3], depth_scale: f64) -> Option<Surface> {
        let hit = self
            .bvh
            .closest_hit(&Ray::new(origin, dir), 0.0, f64::INFINITY)?;
        let f = *self.fruit.render_faces.get(hit.triangle)?;
        let v = &self.fruit.mesh.vertices;
        let (a, b, c) = (
            *v.get(f[0] as usize)?,
            *v.get(f[1] as usize)?,
            *v.get(f[2] as usize)?,
        );
        let w = [1.0 - hit.u - hit.v, hit.u, hit.v];
        let point = [0, 1, 2].map(|k| w[0] * a[k] + w[1] * b[k] + w[2] * c[k]);
        let geo = normalize(cross(sub(b, a), sub(c, a)));
        let normal = match &self.fruit.mesh.vertex_normals {
            Some(n) => {
                let (na, nb, nc) = (
                    *n.get(f[0] as usize)?,
                    *n.get(f[1] as usize)?,
                    *n.get(f[2] as usize)?,
                );
                normalize([0, 1, 2].map(|k| w[0] * na[k] + w[1] * nb[k] + w[2] * nc[k]))
            }
            None => geo,
        };
        let dn = normalize(dir);
        let albedo = match &self.fruit.albedo {
            Albedo::Procedural(p) => procedural_albedo(p, point),
            Albedo::Uniform(c) => *c,
            Albedo::Textured { corner_uv, texture } => {
                let uv = corner_uv.get(hit.triangle)?;
                texture.sample([
                    w[0] * uv[0][0] + w[1] * uv[1][0] + w[2] * uv[2][0],
                    w[0] * uv[0][1] + w[1] * uv[1][1] + w[2] * uv[2][1],
                ])
            }
        };
        Some(Surface {
            depth: hit.t * depth_scale,
            albedo,
            normal,
            cos_view: -dot(geo, dn),
            point,
        })
    }
}

/// Renders one view: colour bytes and, when `depth` is wanted, camera-z per pixel (NaN = miss).
struct ViewOut {
    rgb: Vec<u8>,
    depth: Vec<f64>,
    cos_view: Vec<f64>,
}

struct ViewSpec<'a> {
    rig: &'a CameraRig,
    angle_rad: f64,
    background: [f64; 3],
    pixel_noise: f64,
    stream: u64,
    seed: u64,
    specular: f64,
    /// Projected fruit centre and radius (pixels) for the soft shadow on the screen.
    shadow: ([f64; 2], f64),
    /// Object → world at angle 0 (rotation, translation) when the fruit is not placed as the
    /// object frame says (the flipped second pass).
    placement: Option<([[f64; 3]; 3], [f64; 3])>,
}

fn render_view(scene: &Scene, spec: &ViewSpec) -> ViewOut {
    let k = spec.rig.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let (r_cw, centre) = spec.rig.pose();
    let rz_inv = rot_z(-spec.angle_rad);
    // World (turned back to angle 0) → object: the identity, or the inverse placement.
    let to_obj = |p: [f64; 3]| match &spec.placement {
        Some((r, t)) => mat_t_vec(r, sub(p, *t)),
        None => p,
    };
    let dir_to_obj = |d: [f64; 3]| match &spec.placement {
        Some((r, _)) => mat_t_vec(r, d),
        None => d,
    };
    let origin = to_obj(mat_vec(&rz_inv, centre));
    // The lamp: above and to the left of the camera, fixed in the world.
    let lamp_w = {
        let up = mat_t_vec(&r_cw, [0.0, -1.0, 0.0]);
        let left = mat_t_vec(&r_cw, [-1.0, 0.0, 0.0]);
        [0, 1, 2].map(|a| centre[a] + 0.25 * up[a] + 0.15 * left[a])
    };
    let lamp = to_obj(mat_vec(&rz_inv, lamp_w));
    let mut rgb = vec![0u8; w * h * 3];
    let mut depth = vec![f64::NAN; w * h];
    let mut cosv = vec![0.0; w * h];
    let (sc, sr) = spec.shadow;
    rgb.par_chunks_mut(w * 3)
        .zip(depth.par_chunks_mut(w))
        .zip(cosv.par_chunks_mut(w))
        .enumerate()
        .for_each(|(row, ((line, drow), crow))| {
            let mut rng = seeded(spec.seed, spec.stream.wrapping_mul(1 << 20) + row as u64);
            let vy = row as f64;
            for col in 0..w {
                let ux = col as f64;
                let dc = [(ux - k.cx) / k.fx, (vy - k.cy) / k.fy, 1.0];
                let dir = dir_to_obj(mat_vec(&rz_inv, mat_t_vec(&r_cw, dc)));
                let colour = match scene.trace(origin, dir, 1.0) {
                    Some(s) => {
                        drow[col] = s.depth;
                        crow[col] = s.cos_view;
                        let l = normalize(sub(lamp, s.point));
                        let vdir = normalize([-dir[0], -dir[1], -dir[2]]);
                        let mut n = s.normal;
                        if dot(n, vdir) < 0.0 {
                            n = [-n[0], -n[1], -n[2]];
                        }
                        let diff = dot(n, l).max(0.0);
                        let hv = normalize([l[0] + vdir[0], l[1] + vdir[1], l[2] + vdir[2]]);
                        let spec_ = spec.specular * dot(n, hv).max(0.0).powi(40);
                        s.albedo.map(|a| a * (0.28 + 0.72 * diff) + spec_)
                    }
                    None => {
                        let nx = (ux - k.cx) / (w as f64 / 2.0);
                        let ny = (vy - k.cy) / (h as f64 / 2.0);
                        let vignette = 1.0 - 0.12 * (nx * nx + ny * ny);
                        let gradient = 1.0 + 0.07 * ny - 0.03 * nx;
                        let d2 = (ux - sc[0]).powi(2) + (vy - sc[1]).powi(2);
                        let shadow = 1.0 - 0.22 * (-d2 / (2.0 * (0.9 * sr).powi(2))).exp();
                        let s = vignette * gradient * shadow;
                        spec.background.map(|b| b * s)
                    }
                };
                for ch in 0..3 {
                    let z: f64 = rng.sample(StandardNormal);
                    let v = (colour[ch] + spec.pixel_noise * z).clamp(0.0, 1.0);
                    line[col * 3 + ch] = (v * 255.0).round() as u8;
                }
            }
        });
    ViewOut {
        rgb,
        depth,
        cos_view: cosv,
    }
}

/// Renders the whole turntable sequence for `fruit` (no file I/O; see
/// [`crate::synth::turntable_io::write_scan`]).
pub fn synthesize(fruit: &FruitModel, params: &TurntableParams) -> Result<TurntableScan> {
    params.validate()?;
    let topo = fruit.mesh.topology();
    if !topo.is_closed() {
        return Err(Error::InvalidInput(format!(
            "turntable fruit `{}` is not a closed mesh ({topo:?})",
            fruit.name
        )));
    }
    let tris: Vec<_> = fruit
        .render_faces
        .iter()
        .map(|f| {
            let v = &fruit.mesh.vertices;
            let g = |i: u32| v.get(i as usize).copied().unwrap_or([0.0; 3]);
            [g(f[0]), g(f[1]), g(f[2])]
        })
        .collect();
    let scene = Scene {
        fruit,
        bvh: Bvh::build(tris),
    };
    let background = params.background.unwrap_or_else(|| {
        let mut rng = seeded(params.seed, 0xB6);
        let mut j = |s: f64| s * (2.0 * rng.random::<f64>() - 1.0);
        [0.16 + j(0.04), 0.60 + j(0.06), 0.26 + j(0.05)]
    });
    let radius = fruit
        .mesh
        .vertices
        .iter()
        .map(|p| dot(*p, *p).sqrt())
        .fold(0.0, f64::max);
    let shadow_for = |rig: &CameraRig| {
        let k = rig.intrinsics;
        let r = k.fx * radius / rig.distance;
        ([k.cx + 0.35 * r, k.cy + 0.25 * r], 1.2 * r)
    };

    let rgb_poses: Vec<FramePose> = (0..params.views)
        .map(|i| frame_pose(&params.rgb, i, params.step_deg))
        .collect();
    let mut rgb_images = Vec::with_capacity(params.views);
    for p in &rgb_poses {
        let out = render_view(
            &scene,
            &ViewSpec {
                rig: &params.rgb,
                angle_rad: p.angle_deg.to_radians(),
                background,
                pixel_noise: params.pixel_noise,
                stream: 2 * p.index as u64,
                seed: params.seed,
                specular: fruit.specular,
                shadow: shadow_for(&params.rgb),
                placement: None,
            },
        );
        rgb_images.push(out.rgb);
    }

    let render_pass = |placement: Option<([[f64; 3]; 3], [f64; 3])>, first_stream: usize| {
        let k = params.rgbd.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let mut out_pass = RgbdRender::default();
        let place4 = placement.map(|(r, t)| homogeneous(&r, t));
        for i in 0..params.views {
            // Render and noise streams: frame i of pass 1 is stream i, of pass 2 `views + i`.
            let stream = first_stream + i;
            let mut pose = frame_pose(&params.rgbd, i, params.step_deg);
            if let Some(f) = &place4 {
                pose.object_to_world = mat4_mul(&pose.object_to_world, f);
                pose.object_to_camera = mat4_mul(&pose.object_to_camera, f);
            }
            let out = render_view(
                &scene,
                &ViewSpec {
                    rig: &params.rgbd,
                    angle_rad: pose.angle_deg.to_radians(),
                    background,
                    pixel_noise: params.pixel_noise,
                    stream: 2 * stream as u64 + 1,
                    seed: params.seed,
                    specular: fruit.specular,
                    shadow: shadow_for(&params.rgbd),
                    placement,
                },
            );
            let mut depth_mm = vec![0u16; w * h];
            depth_mm
                .par_chunks_mut(w)
                .enumerate()
                .for_each(|(row, line)| {
                    let mut rng =
                        seeded(params.seed ^ 0xDE97, ((stream as u64) << 20) | row as u64);
                    for (col, d) in line.iter_mut().enumerate() {
                        let z = out.depth[row * w + col];
                        let g: f64 = rng.sample(StandardNormal);
                        if !z.is_finite() || out.cos_view[row * w + col] < params.grazing_cos_min {
                            continue;
                        }
                        let zn = z + params.depth_noise_k * z * z * g;
                        let mm = (zn * 1000.0).round();
                        if mm >= 1.0 && mm <= f64::from(u16::MAX) {
                            *d = mm as u16;
                        }
                    }
                });
            out_pass
                .clouds
                .push(depth_to_cloud(&depth_mm, &out.rgb, &k));
            out_pass.color.push(out.rgb);
            out_pass.depth.push(depth_mm);
            out_pass.poses.push(pose);
        }
        out_pass
    };
    let (first, flip) = if params.with_rgbd {
        let first = render_pass(None, 0);
        let flip = params.flip.as_ref().map(|fp| {
            let pl = draw_flip(params.seed, fp);
            let r = render_pass(Some((pl.rotation, pl.offset)), params.views);
            FlipPass {
                placement_truth: homogeneous(&pl.rotation, pl.offset),
                yaw_deg: pl.yaw_deg,
                tilt_deg: pl.tilt_deg,
                tilt_axis_deg: pl.tilt_axis_deg,
                offset: pl.offset,
                poses: r.poses,
                color: r.color,
                depth: r.depth,
                clouds: r.clouds,
            }
        });
        (first, flip)
    } else {
        (RgbdRender::default(), None)
    };
    Ok(TurntableScan {
        fruit: fruit.clone(),
        params: params.clone(),
        background,
        rgb_poses,
        rgb_images,
        rgbd_poses: first.poses,
        rgbd_color: first.color,
        rgbd_depth: first.depth,
        clouds: first.clouds,
        area: fruit.mesh.area(),
        volume: fruit.mesh.volume(),
        flip,
    })
}

/// One RGB-D pass as rendered.
#[derive(Default)]
struct RgbdRender {
    poses: Vec<FramePose>,
    color: Vec<Vec<u8>>,
    depth: Vec<Vec<u16>>,
    clouds: Vec<PointCloud>,
}

/// A drawn flip placement ([`FlipParams`]).
struct Placement {
    rotation: [[f64; 3]; 3],
    offset: [f64; 3],
    yaw_deg: f64,
    tilt_deg: f64,
    tilt_axis_deg: f64,
}

/// Rodrigues rotation about a unit axis.
fn rot_axis(u: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
    let (s, c) = angle.sin_cos();
    let k = [[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]];
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let kk: f64 = (0..3).map(|a| k[i][a] * k[a][j]).sum();
            m[i][j] = f64::from(u8::from(i == j)) + s * k[i][j] + (1.0 - c) * kk;
        }
    }
    m
}

/// The second pass's placement: R = R_z(yaw)·R_tilt·R_x(180°), offset t; seeded.
fn draw_flip(seed: u64, fp: &FlipParams) -> Placement {
    let mut rng = seeded(seed, 0xF1F);
    let yaw_deg = 360.0 * rng.random::<f64>();
    let tilt_deg = fp.max_tilt_deg * rng.random::<f64>();
    let tilt_axis_deg = 360.0 * rng.random::<f64>();
    let offset = [0, 1, 2].map(|_| fp.max_offset * (2.0 * rng.random::<f64>() - 1.0));
    let flip = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
    let a = tilt_axis_deg.to_radians();
    let tilt = rot_axis([a.cos(), a.sin(), 0.0], tilt_deg.to_radians());
    let rotation = mat_mul(&rot_z(yaw_deg.to_radians()), &mat_mul(&tilt, &flip));
    Placement {
        rotation,
        offset,
        yaw_deg,
        tilt_deg,
        tilt_axis_deg,
    }
}

fn mat4_mul(a: &[[f64; 4]; 4], b: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut m = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            m[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum::<f64>() + 0.0;
        }
    }
    m
}

/// Back-projects a depth image (millimetres, 0 = none) into a coloured cloud in the camera frame:
/// `z = d/1000`, `x = (u − cx)·z/fx`, `y = (v − cy)·z/fy`. Points are in row-major pixel order;
/// `source_index` holds each point's pixel index `v·W + u`.
pub fn depth_to_cloud(depth_mm: &[u16], rgb: &[u8], k: &Intrinsics) -> PointCloud {
    let w = k.width as usize;
    let mut pos = Vec::new();
    let mut col = Vec::new();
    let mut src = Vec::new();
    for (i, &d) in depth_mm.iter().enumerate() {
        if d == 0 {
            continue;
        }
        let (u, v) = ((i % w) as f64, (i / w) as f64);
        let z = f64::from(d) / 1000.0;
        pos.push([(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z]);
        let c = rgb
            .get(3 * i..3 * i + 3)
            .map(|c| [c[0], c[1], c[2]].map(|x| f64::from(x) / 255.0))
            .unwrap_or([0.0; 3]);
        col.push(c);
        src.push(i);
    }
    PointCloud {
        positions: pos,
        colors: Some(col),
        viewpoint: Some([0.0; 3]),
        source_index: Some(src),
        ..Default::default()
    }
}
