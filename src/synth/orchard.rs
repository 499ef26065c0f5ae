//! One synthetic orchard scene: grow a tree, place a Kinect v2, ray-cast, and record the exact
//! ground truth (per-point class and instance, per-apple centre, radius and visibility).

use super::apple::Apple;
use super::kinect::{self, CameraPose, Frame, KinectParams, Light, Lighting};
use super::raycast::Ray;
use super::scene::Scene;
use super::tree::{self, TreeParams};
use super::vecmath::*;
use crate::class::Class;
use crate::cloud::{PointCloud, ScalarField, ScalarKind};
use crate::error::{Error, Result};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Sub-seed tags (kept stable: changing them changes every generated file).
const TAG_TREE: u64 = 0x7472_6565;
const TAG_VIEW: u64 = 0x7669_6577;
const TAG_KEEP: u64 = 0x6b65_6570;
const TAG_SENSOR: u64 = 0x7365_6e73;
const TAG_NEIGHBOUR: u64 = 0x6e65_6967;

/// The tree seed for tree number `index` under a master seed.
pub fn tree_seed(master: u64, index: u64) -> u64 {
    sub_seed(master, TAG_TREE, index)
}

/// The view seed for view number `index` of a tree.
pub fn view_seed(tree_seed: u64, index: u64) -> u64 {
    sub_seed(tree_seed, TAG_VIEW, index)
}

/// Where the camera stands and how the scene is lit. `None` fields are drawn from the view seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewParams {
    /// Horizontal distance from the sensor to the trunk axis (m); default drawn from
    /// [`ViewParams::distance_range`].
    pub distance: Option<f64>,
    /// Range the distance is drawn from (m).
    pub distance_range: [f64; 2],
    /// Azimuth of the camera around the trunk (degrees; 0 = in front of the row, −y side).
    pub azimuth_deg: Option<f64>,
    /// Lighting; default drawn (half front-lit, half back-lit).
    pub lighting: Option<Lighting>,
    /// Sensor height above the ground (m); default drawn from 1.1–1.7 m.
    pub height: Option<f64>,
}

impl Default for ViewParams {
    fn default() -> Self {
        ViewParams {
            distance: None,
            distance_range: [0.8, 2.0],
            azimuth_deg: None,
            lighting: None,
            height: None,
        }
    }
}

/// Everything that defines one scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrchardParams {
    /// Seed of the tree (geometry, colours).
    pub tree_seed: u64,
    /// Seed of the view (camera, light, sensor noise).
    pub view_seed: u64,
    /// Tree generator parameters.
    pub tree: TreeParams,
    /// Sensor model.
    pub kinect: KinectParams,
    /// Camera placement and lighting.
    pub view: ViewParams,
    /// Fraction of the returned points kept in the output cloud (1 = all; smaller values make
    /// small datasets; the ground truth is always computed at full resolution).
    pub keep_fraction: f64,
}

impl OrchardParams {
    /// Parameters of the single scene `pomona synth orchard --seed seed` (tree 0, view 0).
    pub fn from_seed(seed: u64) -> OrchardParams {
        let t = tree_seed(seed, 0);
        OrchardParams {
            tree_seed: t,
            view_seed: view_seed(t, 0),
            tree: TreeParams::default(),
            kinect: KinectParams::default(),
            view: ViewParams::default(),
            keep_fraction: 1.0,
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        self.kinect.validate()?;
        self.tree.sizes.validate()?;
        if !(self.keep_fraction > 0.0 && self.keep_fraction <= 1.0) {
            return Err(Error::InvalidParameter(format!(
                "keep fraction {} must be in (0, 1]",
                self.keep_fraction
            )));
        }
        let [a, b] = self.view.distance_range;
        let d_ok = self.view.distance.is_none_or(|d| d > 0.2 && d < 10.0);
        if !(a > 0.2 && b >= a && b < 10.0 && d_ok) {
            return Err(Error::InvalidParameter(format!(
                "camera distance {:?} / range [{a}, {b}] m must lie in (0.2, 10) m",
                self.view.distance
            )));
        }
        if self.tree.scaffolds == 0 || self.tree.height < 0.5 || self.tree.trunk_radius <= 0.0 {
            return Err(Error::InvalidParameter(format!(
                "tree parameters out of range: {} scaffolds, height {} m, trunk radius {} m",
                self.tree.scaffolds, self.tree.height, self.tree.trunk_radius
            )));
        }
        Ok(())
    }
}

/// Ground truth of one apple.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AppleTruth {
    /// Instance id (the `instance` value of its points).
    pub instance: i32,
    /// Which tree it hangs on: 0 the scanned tree, −1 / +1 its left / right neighbour in the row.
    pub tree: i32,
    /// True centre in the sensor frame (m).
    pub centre: V3,
    /// True centre in the world frame (m; z up, trunk at the origin).
    pub centre_world: V3,
    /// True radius = half the true (equatorial caliper) diameter (m).
    pub radius: f64,
    /// True diameter (m).
    pub diameter: f64,
    /// Pixels whose ray hits this apple when it is ray-cast alone (its silhouette; pixels outside
    /// the image count too, so a fruit cut by the image border is partly hidden).
    pub silhouette_pixels: usize,
    /// Silhouette pixels inside the image where this apple is the first surface in the scene.
    pub visible_pixels: usize,
    /// `visible_pixels / silhouette_pixels` (0 when the silhouette is empty, which includes
    /// apples behind the sensor or nearer than its minimum range).
    pub visible_fraction: f64,
    /// More than 50 % occluded: `visible_fraction < 0.5`.
    pub blocked: bool,
    /// Returned points labelled with this instance in the full frame.
    pub points: usize,
    /// Points of this instance in the written cloud (after `keep_fraction`).
    pub points_kept: usize,
}

/// Point counts per class.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClassCounts {
    /// Apple points.
    pub apple: usize,
    /// Branch points.
    pub branch: usize,
    /// Leaf points.
    pub leaf: usize,
    /// Other points (ground, post, flying pixels).
    pub other: usize,
}

impl ClassCounts {
    fn from_labels(labels: &[i32]) -> ClassCounts {
        let mut c = ClassCounts::default();
        for &l in labels {
            match Class::from_id(l) {
                Some(Class::Apple) => c.apple += 1,
                Some(Class::Branch) => c.branch += 1,
                Some(Class::Leaf) => c.leaf += 1,
                Some(Class::Other) => c.other += 1,
                None => {}
            }
        }
        c
    }

    /// Total points.
    pub fn total(&self) -> usize {
        self.apple + self.branch + self.leaf + self.other
    }
}

/// The sensor record of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorInfo {
    /// Model name.
    pub model: String,
    /// Sensor parameters.
    pub params: KinectParams,
    /// `[fx, fy, cx, cy]` in pixels.
    pub intrinsics: [f64; 4],
    /// Viewpoint of the cloud in its own (sensor) frame: always the origin.
    pub viewpoint: V3,
    /// Pose of the sensor in the world frame.
    pub pose: CameraPose,
    /// Horizontal distance from the sensor to the trunk axis (m).
    pub distance: f64,
    /// Camera azimuth around the trunk (degrees).
    pub azimuth_deg: f64,
    /// Light of the view.
    pub light: Light,
    /// Unit vector towards the sun in the sensor frame.
    pub sun_sensor: V3,
}

/// The generator record of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeneratorInfo {
    /// Crate name and version.
    pub generator: String,
    /// Tree seed.
    pub tree_seed: u64,
    /// View seed.
    pub view_seed: u64,
    /// Tree parameters.
    pub tree: TreeParams,
    /// Fraction of points kept.
    pub keep_fraction: f64,
    /// Number of leaves.
    pub leaves: usize,
    /// Number of woody axes.
    pub branches: usize,
    /// Number of apples.
    pub apples: usize,
    /// Number of triangles ray-cast.
    pub triangles: usize,
}

/// The JSON sidecar of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneTruth {
    /// Format tag.
    pub format: String,
    /// Format version.
    pub version: u32,
    /// Generator record.
    pub generator: GeneratorInfo,
    /// Sensor record.
    pub sensor: SensorInfo,
    /// Points per class in the full frame.
    pub counts: ClassCounts,
    /// Points per class in the written cloud.
    pub counts_kept: ClassCounts,
    /// Per-apple truth, indexed by instance id.
    pub apples: Vec<AppleTruth>,
}

/// A generated scene.
#[derive(Debug, Clone)]
pub struct OrchardScene {
    /// The returned points (sensor frame) with `labels`, `instances`, colours and a `pixel` field
    /// (row-major pixel index `v · width + u`), viewpoint at the origin.
    pub cloud: PointCloud,
    /// The organised frame (full resolution) for pictures and analysis.
    pub frame: Frame,
    /// Ground truth and parameters.
    pub truth: SceneTruth,
    /// The apples' exact shapes (world frame), indexed by instance id.
    pub apples: Vec<Apple>,
}

/// Generates one scene.
pub fn generate(params: &OrchardParams) -> Result<OrchardScene> {
    params.validate()?;
    let mut trng = ChaCha8Rng::seed_from_u64(params.tree_seed);
    let tree = tree::grow(&params.tree, &mut trng);
    let side: f64 = if trng.random::<bool>() { 1.0 } else { -1.0 };
    let mut trees = vec![tree];
    let mut tree_of_apple = vec![0i32; trees[0].apples.len()];
    let mut post_x = side * trng.random_range(0.75..1.2);
    if params.tree.neighbours {
        // In-row neighbours (tall spindle: about 1 m apart), grown from their own sub-seeds so
        // that they belong to this tree's scenes only.
        let spacing = trng.random_range(0.9..1.1);
        post_x = side * spacing * trng.random_range(0.4..0.6);
        for (k, dx) in [(1u64, -1.0f64), (2, 1.0)] {
            let mut nrng = ChaCha8Rng::seed_from_u64(sub_seed(params.tree_seed, TAG_NEIGHBOUR, k));
            let mut n = tree::grow(&params.tree, &mut nrng);
            n.translate([dx * spacing, nrng.random_range(-0.08..0.08), 0.0]);
            tree_of_apple.extend(std::iter::repeat_n(dx as i32, n.apples.len()));
            trees.push(n);
        }
    }
    let scene = Scene::build(&trees, post_x, mix64(params.tree_seed));

    let mut vrng = ChaCha8Rng::seed_from_u64(params.view_seed);
    let v = &params.view;
    let drawn_d = vrng.random_range(v.distance_range[0]..=v.distance_range[1]);
    let distance = v.distance.unwrap_or(drawn_d);
    let drawn_az = vrng.random_range(-40.0..40.0);
    let azimuth_deg = v.azimuth_deg.unwrap_or(drawn_az);
    let drawn_light = if vrng.random::<bool>() {
        Lighting::FrontLit
    } else {
        Lighting::BackLit
    };
    let lighting = v.lighting.unwrap_or(drawn_light);
    let drawn_h = vrng.random_range(1.1..1.7);
    let height = v.height.unwrap_or(drawn_h);
    let target = [
        vrng.random_range(-0.12..0.12),
        0.0,
        vrng.random_range(1.2..1.6),
    ];
    let az = azimuth_deg.to_radians();
    let position = [distance * az.sin(), -distance * az.cos(), height];
    let pose = CameraPose::look_at(position, target);
    let light = Light::new(lighting, pose.rotation[2], &mut vrng);
    let frame = kinect::render(
        &scene,
        &pose,
        &light,
        &params.kinect,
        sub_seed(params.view_seed, TAG_SENSOR, 0),
    );

    let mut apples = apple_truth(&scene, &pose, &params.kinect, &frame);
    for (a, t) in apples.iter_mut().zip(&tree_of_apple) {
        a.tree = *t;
    }
    let (cloud, kept_labels) = to_cloud(&frame, params.keep_fraction, params.view_seed);
    let mut truth_apples = apples;
    if let Some(inst) = &cloud.instances {
        for &i in inst {
            if let Some(a) = usize::try_from(i)
                .ok()
                .and_then(|i| truth_apples.get_mut(i))
            {
                a.points_kept += 1;
            }
        }
    }
    let (fx, fy, cx, cy) = params.kinect.intrinsics();
    let truth = SceneTruth {
        format: "pomona-synth-orchard".into(),
        version: 1,
        generator: GeneratorInfo {
            generator: format!("pomona {}", env!("CARGO_PKG_VERSION")),
            tree_seed: params.tree_seed,
            view_seed: params.view_seed,
            tree: params.tree.clone(),
            keep_fraction: params.keep_fraction,
            leaves: scene.leaf_count,
            branches: scene.branch_count,
            apples: scene.apples.len(),
            triangles: scene.bvh.len(),
        },
        sensor: SensorInfo {
            model: "Kinect v2 (simulated)".into(),
            params: params.kinect.clone(),
            intrinsics: [fx, fy, cx, cy],
            viewpoint: [0.0; 3],
            sun_sensor: {
                let r = &pose.rotation;
                [
                    dot(r[0], light.sun),
                    dot(r[1], light.sun),
                    dot(r[2], light.sun),
                ]
            },
            pose,
            distance,
            azimuth_deg,
            light,
        },
        counts: ClassCounts::from_labels(&frame.labels),
        counts_kept: ClassCounts::from_labels(&kept_labels),
        apples: truth_apples,
    };
    Ok(OrchardScene {
        cloud,
        frame,
        truth,
        apples: scene.apples,
    })
}

/// Visible fraction of every apple: its silhouette is found by ray-casting the apple alone
/// through every pixel centre of its projected bounding box; the visible part is the silhouette
/// pixels inside the image where the full scene's first surface is this apple.
fn apple_truth(
    scene: &Scene,
    pose: &CameraPose,
    kp: &KinectParams,
    frame: &Frame,
) -> Vec<AppleTruth> {
    let (fx, fy, cx, cy) = kp.intrinsics();
    let (w, h) = (kp.width as i64, kp.height as i64);
    let mut points = vec![0usize; scene.apples.len()];
    for &i in &frame.instances {
        if let Some(p) = usize::try_from(i).ok().and_then(|i| points.get_mut(i)) {
            *p += 1;
        }
    }
    scene
        .apples
        .par_iter()
        .enumerate()
        .map(|(i, a)| {
            let cs = pose.to_sensor(a.centre);
            let rb = a.bounding_radius();
            let (mut sil, mut vis) = (0usize, 0usize);
            // Apples nearer than the sensor's minimum range return nothing; they are not
            // measured (silhouette 0, visible fraction 0), which also bounds the work here.
            if cs[2] - rb >= kp.min_range {
                let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
                for dx in [-rb, rb] {
                    for dz in [-rb, rb] {
                        let u = fx * (cs[0] + dx) / (cs[2] + dz) + cx;
                        u0 = u0.min(u);
                        u1 = u1.max(u);
                    }
                }
                for dy in [-rb, rb] {
                    for dz in [-rb, rb] {
                        let v = fy * (cs[1] + dy) / (cs[2] + dz) + cy;
                        v0 = v0.min(v);
                        v1 = v1.max(v);
                    }
                }
                let bvh = &scene.apple_bvhs[i];
                for v in (v0.floor() as i64 - 1)..=(v1.ceil() as i64) {
                    for u in (u0.floor() as i64 - 1)..=(u1.ceil() as i64) {
                        let d = pose.to_world_dir(kinect::pixel_dir(
                            (fx, fy, cx, cy),
                            u as f64,
                            v as f64,
                        ));
                        if bvh
                            .closest_hit(&Ray::new(pose.position, d), 1e-4, 50.0)
                            .is_none()
                        {
                            continue;
                        }
                        sil += 1;
                        if (0..w).contains(&u) && (0..h).contains(&v) {
                            let idx = (v * w + u) as usize;
                            if frame.first_instance[idx] == i as i32 {
                                vis += 1;
                            }
                        }
                    }
                }
            }
            let vf = if sil > 0 {
                vis as f64 / sil as f64
            } else {
                0.0
            };
            AppleTruth {
                instance: i as i32,
                tree: 0,
                centre: cs,
                centre_world: a.centre,
                radius: a.radius,
                diameter: 2.0 * a.radius,
                silhouette_pixels: sil,
                visible_pixels: vis,
                visible_fraction: vf,
                blocked: vf < 0.5,
                points: points[i],
                points_kept: 0,
            }
        })
        .collect()
}

/// The returned points of a frame as a cloud, keeping each with probability `keep` (drawn in
/// pixel order from the view seed). Also returns the kept labels.
fn to_cloud(frame: &Frame, keep: f64, seed: u64) -> (PointCloud, Vec<i32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(seed, TAG_KEEP, 0));
    let mut idx = Vec::new();
    for (i, p) in frame.points.iter().enumerate() {
        if !p[2].is_finite() {
            continue;
        }
        if keep < 1.0 && rng.random::<f64>() >= keep {
            continue;
        }
        idx.push(i);
    }
    let labels: Vec<i32> = idx.iter().map(|&i| frame.labels[i]).collect();
    let cloud = PointCloud {
        positions: idx.iter().map(|&i| frame.points[i]).collect(),
        colors: Some(idx.iter().map(|&i| frame.colors[i]).collect()),
        labels: Some(labels.clone()),
        instances: Some(idx.iter().map(|&i| frame.instances[i]).collect()),
        fields: vec![ScalarField {
            name: "pixel".into(),
            kind: ScalarKind::I32,
            values: idx.iter().map(|&i| i as f64).collect(),
        }],
        viewpoint: Some([0.0; 3]),
        position_kind: Some(ScalarKind::F32),
        ..Default::default()
    };
    (cloud, labels)
}
