//! The RGB-D turntable path (issue 8 item 2, seed 003): partial clouds of a fruit turning on a
//! turntable → registered, merged cloud → screened Poisson → closed mesh.
//!
//! Steps (ALGORITHMS.md §11.4, §11.2, §11.3, §12.1):
//! 1. **Per frame** (in parallel): drop non-finite points, voxel down-sample at `voxel` for
//!    registration, PCA normals oriented toward the camera (the frame's origin).
//! 2. **Initial guess** for each consecutive pair (k → k−1) from the turntable: with the
//!    world-to-camera transform W of the rig and the angles θ, T0 = W·R_z(θ_{k−1} − θ_k)·W⁻¹ (the
//!    axis is the world z axis, as `synth turntable` writes it). Without a rig or an angle the
//!    guess is the identity.
//! 3. **Per pair, default ([`PoseMode::Axis`], rig and angles known)**: the relative pose of
//!    two turntable frames is a rotation about the calibrated axis, so only the angle is
//!    refined: point-to-plane ICP over that one angle ([`crate::registration::axis_icp`]) from
//!    T0 at 3v, then at 0.4v, pulled toward the turntable angle with σ = `angle_sigma_deg`.
//!    The measured angle increments are closed over the full turn (their excess over 360°
//!    removed in equal parts). Free 6-DOF pairwise ICP slid by up to 4° off the axis and 16 mm
//!    on the parametric apple (tests/reconstruct_rgbd.rs `diagnose_pose_modes`).
//!
//!    **Per pair, [`PoseMode::Free`]** (or no rig/angles): point-to-plane ICP from T0 at 3v,
//!    then at 0.4v; if the fitness at 3v is below `min_fitness` (or there is no prior), FPFH-RANSAC (Hybrid(5v, 100),
//!    mutual matching, EdgeLength 0.9 and Distance 1.5v) followed by the same two ICPs, and the
//!    candidate with the higher fitness at 3v wins (ties: lower rmse).
//!    **Without the rig or the angles** ([`AngleFreeParams`]): after the free pairs
//!    (optionally refined by coloured ICP, off by default as it does not recover the turn
//!    yet), the pairs are judged as one turntable's equal steps
//!    ([`crate::registration::turn_consistency`]); poses that fail are refused
//!    ([`Error::InconsistentPoses`]) unless `require_consistent` is off, and poses that pass
//!    are re-registered about the axis and step found, as [`PoseMode::Axis`].
//! 4. **Chain and loop closure** ([`PoseMode::Free`]): poses P_k = P_{k−1}·T_{k−1←k}. When the
//!    frames close a full turn, the closing pair (0 → last) gives the loop error E = P_last·T_{last←0}, which should be
//!    the identity; its rotation (axis-angle) and translation are removed in equal fractions
//!    per step.
//! 5. **Merge**: every frame's full-resolution points go into the output frame (the object frame
//!    of `synth turntable` when the rig and the angle of frame 0 are known, else frame 0's
//!    camera), each carrying the unit direction toward the camera that saw it. Voxel grid at
//!    `merge_voxel` (positions and view directions averaged), statistical outlier removal, PCA
//!    normals flipped to agree with the mean view direction: a surface is only ever seen from its
//!    outer side, so this orients normals outward even in the stalk cavity, where "away from the
//!    centroid or the axis" fails.
//!    First (`denoise_radius`, 8 mm by default) each point is projected onto the quadric
//!    fitted to its neighbours (moving least squares): the merged shell is as thick as the
//!    depth noise, and Poisson on it gives a surface full of small handles.
//! 6. **Hull fill** ([`HullFill`], when every frame carries its silhouette): a camera above the
//!    equator never sees the bottom cap (depth drops out beyond 78° from the view ray), and
//!    Poisson closes an unseen region smoothly but too flat. The visual hull of the colour
//!    silhouettes under the registered poses contains the fruit; its vertices that no frame's
//!    depth saw are added to the samples with the hull's outward normals. Measured on the YCB
//!    orange (36 frames, tests/reconstruct_rgbd.rs `diagnose_pose_modes`): the lowest eighth of
//!    the height is −2.42 % of the volume without the fill, +0.18 % with it. The hull cannot
//!    see concavities: the YCB apple's calyx basin (bottom) is bridged (+0.93 % there).
//! 7. **Poisson** ([`super::poisson`]) on the oriented points: a watertight mesh (optionally
//!    only its largest connected component).
//!
//! **Two passes** ([`reconstruct_rgbd_passes`]): a scanner operator turns the fruit upside
//! down and scans it again, so the camera sees the bottom cap (the YCB apple's concave calyx
//! basin, which the hull fill of one pass bridges: +2.00 % volume). Each pass gets steps 1–4
//! with its own turntable prior; the second pass's cloud (voxel v, MLS-denoised, normals from
//! the view directions) is then registered onto the first's with no prior
//! ([`InterPassParams`]): FPFH-RANSAC on the clouds thinned to 2v, each result also turned by
//! 180° about each principal axis of the first pass's cloud, point-to-plane ICP at 3v then
//! 0.4v from every candidate, and the candidate kept whose points least often lie where the
//! other pass's cameras saw through (free space). RANSAC alone lands on the fruit's top laid
//! onto its bottom (179° off on the parametric apple): only a band of the fruit is in both
//! passes, and top and bottom look alike, so that placement overlaps more. Then steps 5–7 on
//! every frame of both passes.
//!
//! [`read_scan_dir`] reads a `synth turntable` folder (or a bare folder of clouds).

use super::poisson::{PoissonParams, poisson_reconstruct};
use crate::PointCloud;
use crate::error::{Error, Result};
use crate::features::fpfh::{FpfhConvention, FpfhParams, compute_fpfh};
use crate::filter::outlier::{StatisticalOutlier, statistical_outlier_removal};
use crate::filter::voxel::{VoxelGrid, voxel_grid};
use crate::mesh::TriangleMesh;
use crate::normals::{NormalFill, NormalParams, Orientation, estimate_normals};
use crate::reconstruct::silhouette::{KeyParams, Mask, key_image};
use crate::reconstruct::visual_hull::{HullParams, Projection, hull_level_set};
use crate::registration::{
    Checker, IDENTITY, IcpEstimation, IcpParams, RansacCriteria, RansacInput, RansacParams,
    RegistrationResult, Transform, compose, evaluate_registration, registration_icp,
    registration_ransac_based_on_feature_matching, rotate_vector, transform_point,
};
use crate::search::{NeighborIndex, Search};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// One RGB-D frame: a partial cloud in its camera's frame and, when known, the turntable angle
/// and the fruit's silhouette in the frame's registered colour image.
#[derive(Debug, Clone)]
pub struct RgbdFrame {
    /// Points in the camera frame (metres); the camera centre is the origin.
    pub cloud: PointCloud,
    /// Turntable angle of this frame in degrees (counter-clockwise about the axis), if known.
    pub angle_deg: Option<f64>,
    /// The fruit's silhouette in this frame's colour image, if known: with every frame's, the
    /// visual hull closes the surface no depth reading saw ([`HullFill`]).
    pub silhouette: Option<FrameSilhouette>,
}

/// The fruit's silhouette in one frame's colour image (registered to the depth) and that
/// camera's intrinsics. The colour key sees the whole outline, where depth drops out at
/// grazing angles, so the visual hull of these masks contains the fruit.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameSilhouette {
    /// Foreground mask, the size of the colour image.
    pub mask: Mask,
    /// Camera matrix K (pixels; pixel centres at integer coordinates, as the depth cloud's
    /// back-projection uses).
    pub k: [[f64; 3]; 3],
}

impl FrameSilhouette {
    /// Keys an 8-bit RGB colour image (row-major) against its chroma-key screen
    /// ([`crate::reconstruct::silhouette::key_image`]).
    ///
    /// Errors: a buffer of the wrong size, or a border that is neither a screen nor dark.
    pub fn from_color(
        rgb: &[u8],
        width: usize,
        height: usize,
        k: [[f64; 3]; 3],
        key: &KeyParams,
    ) -> Result<FrameSilhouette> {
        Ok(FrameSilhouette {
            mask: key_image(rgb, width, height, key)?.mask,
            k,
        })
    }
}

/// The RGB-D frames of an in-memory synthetic scan ([`crate::synth::turntable::synthesize`]),
/// per pass: the first, then the flipped one when the scan has it. Each frame carries its
/// turntable angle and its silhouette keyed (in parallel) from the frame's colour image, as
/// [`read_scan_dir`] reads them back from the written folder; the flip's placement (truth) is
/// not used.
///
/// Errors: a colour image the key rejects.
pub fn scan_passes(
    scan: &crate::synth::turntable::TurntableScan,
    key: &KeyParams,
) -> Result<Vec<Vec<RgbdFrame>>> {
    let k = scan.params.rgbd.intrinsics;
    let one = |clouds: &[PointCloud],
               poses: &[crate::synth::turntable::FramePose],
               color: &[Vec<u8>]|
     -> Result<Vec<RgbdFrame>> {
        clouds
            .par_iter()
            .zip(poses)
            .zip(color)
            .map(|((c, p), rgb)| {
                Ok(RgbdFrame {
                    cloud: c.clone(),
                    angle_deg: Some(p.angle_deg),
                    silhouette: Some(FrameSilhouette::from_color(
                        rgb,
                        k.width as usize,
                        k.height as usize,
                        k.matrix(),
                        key,
                    )?),
                })
            })
            .collect()
    };
    let mut out = vec![one(&scan.clouds, &scan.rgbd_poses, &scan.rgbd_color)?];
    if let Some(f) = &scan.flip {
        out.push(one(&f.clouds, &f.poses, &f.color)?);
    }
    Ok(out)
}

/// Closing the surface no depth reading saw (the bottom cap below a camera looking down) with
/// the visual hull of the frames' silhouettes, instead of leaving it to Poisson's smooth
/// extrapolation, which flattens it.
///
/// The hull is the level-set hull of [`crate::reconstruct::visual_hull::hull_level_set`] under
/// the registered poses. A hull vertex x is *seen* by frame k when k's depth at the pixel of x
/// reaches x (depth ≥ z_k(x) − `seen_tolerance`): the camera then saw the surface there or saw
/// through x. Only the vertices no frame saw are added to the Poisson samples, with the hull's
/// outward normals; everywhere else the depth alone decides. The hull contains the fruit, so
/// the fill can only err outward, by the hull's excess over the unseen cap.
#[derive(Debug, Clone, PartialEq)]
pub struct HullFill {
    /// Grid cells along the longest side of the hull's box.
    pub resolution: usize,
    /// Depth tolerance of the seen test (metres; about 2.5σ of the depth noise at 0.35 m).
    pub seen_tolerance: f64,
}

impl Default for HullFill {
    /// 128 cells, 3 mm.
    fn default() -> Self {
        HullFill {
            resolution: 128,
            seen_tolerance: 0.003,
        }
    }
}

/// How the frame poses are found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PoseMode {
    /// Pairwise 6-DOF registration (turntable guess, FPFH-RANSAC fallback, point-to-plane
    /// ICP) and loop closure in SE(3). Used whenever the rig or an angle is unknown.
    Free,
    /// Pairwise point-to-plane ICP over the one angle about the calibrated turntable axis
    /// ([`crate::registration::axis_icp`]), from the turntable guess; the angle increments are
    /// closed over the full turn. Needs the rig and every angle, else falls back to `Free`.
    #[default]
    Axis,
    /// No registration: the poses are the rig and the angles as given (the ceiling a perfect
    /// registration could reach). Needs the rig and every angle, else falls back to `Free`.
    Turntable,
}

/// Parameters of [`reconstruct_rgbd`].
#[derive(Debug, Clone, PartialEq)]
pub struct RgbdParams {
    /// How the frame poses are found.
    pub poses: PoseMode,
    /// Registration voxel v (metres); ICP runs at 3v then 0.4v, RANSAC at 1.5v.
    pub voxel: f64,
    /// Below this ICP fitness (at 3v) the turntable guess is not trusted and FPFH-RANSAC runs.
    pub min_fitness: f64,
    /// Seed of the RANSAC streams.
    pub seed: u64,
    /// Voxel of the merged cloud (metres).
    pub merge_voxel: f64,
    /// Normal search radius on the merged cloud (metres), with at most 30 neighbours.
    pub normal_radius: f64,
    /// Statistical outlier removal on the merged cloud (None: skip).
    pub outliers: Option<StatisticalOutlier>,
    /// Spread the loop-closure error when the frames close a full turn.
    pub loop_closure: bool,
    /// [`PoseMode::Axis`]: standard deviation (degrees) of the turntable angles as given; the
    /// angle ICP is pulled toward the turntable guess with the weight (0.4v / σ)² per
    /// correspondence (0 or ∞: no pull).
    pub angle_sigma_deg: f64,
    /// Before normals, each merged point is projected onto the quadric fitted (moving least
    /// squares) to its neighbours within this radius (metres; at most 400 neighbours): the
    /// merged shell is as thick as the depth noise, and Poisson on it gives a rough surface
    /// full of handles (parametric apple, 36 frames: area +85 %, χ = −1470 without; χ = 2 and
    /// the area within 1 % at 8 mm). None: skip.
    pub denoise_radius: Option<f64>,
    /// Keep only the mesh's largest connected component: Poisson on noisy points leaves
    /// small closed bubbles (without the denoising, 3855 of them on the YCB orange).
    pub largest_component: bool,
    /// Fill the surface no depth reading saw from the visual hull of the frames' silhouettes,
    /// when every frame carries one (None: Poisson alone closes it).
    pub hull: Option<HullFill>,
    /// Registration of every further pass (the fruit flipped) onto the first.
    pub inter_pass: InterPassParams,
    /// The angle-free chain (no rig or no angles): coloured ICP, the turn from the data, and
    /// the consistency check.
    pub angle_free: AngleFreeParams,
    /// Poisson parameters.
    pub poisson: PoissonParams,
}

/// The chain without the rig or the angles (a bare folder of clouds in turntable order;
/// [`PoseMode::Free`] is then the only mode). After FPFH-RANSAC and point-to-plane ICP per
/// consecutive pair, each pair can be refined by coloured ICP
/// ([`crate::registration::registration_colored_icp`]) coarse to fine at `colored_levels`
/// correspondence distances (multiples of v; gradients within twice that, at most 30
/// neighbours), when every frame has colours: a fruit is nearly a surface of revolution and
/// the geometric fit slides to near-identity, the skin's colour should pin the turn.
/// **Off by default: it does not recover the turn yet.** Measured on the parametric apple
/// (seed 1, 36 frames, true step 10°; tests/rgbd_angle_free.rs `diagnose_angle_free`): per
/// pair, errors against the true pair rotation of 1–22° (red chromaticity) and 9–21°
/// (intensity: the lamp fixed beside the camera shades the fruit, and that shading does not
/// turn with it); the joint transform of all pairs lands 7.5° from the truth at λ = 0.968,
/// 2.6° at λ = 0.99, 62° at λ = 0.5. The pairs are then judged as one turntable's equal steps
/// ([`crate::registration::turn_consistency`]); when they pass, the axis and the step they
/// give seed the axis-constrained registration of [`PoseMode::Axis`] (as if `turntable.json`
/// gave that rig and equal angles; a full turn when n steps are within half a step of 360°,
/// and the step is then 360°/n). When they fail, the reconstruction returns
/// [`Error::InconsistentPoses`] with the evidence, unless `require_consistent` is off (then the
/// free chain's poses are used and the report says the check failed).
#[derive(Debug, Clone, PartialEq)]
pub struct AngleFreeParams {
    /// Refine every pair by coloured ICP (needs colours on every frame).
    pub colored_icp: bool,
    /// The per-point scalar coloured ICP matches.
    pub signal: ColorSignal,
    /// First one transform shared by all consecutive pairs (coloured ICP on their pooled
    /// normal equations, every level, from the identity); each pair is then refined alone at
    /// the finest level from it. Off: each pair runs every level alone from its FPFH-RANSAC +
    /// ICP result.
    pub joint: bool,
    /// Coloured ICP levels: (max_corr in multiples of v, iterations), coarse to fine.
    pub colored_levels: Vec<(f64, usize)>,
    /// Weight of the geometric term of coloured ICP (Open3D: 0.968).
    pub lambda_geometric: f64,
    /// Tolerances of the consistency check.
    pub tolerance: crate::registration::TurnTolerance,
    /// Refuse poses that fail the check ([`Error::InconsistentPoses`]).
    pub require_consistent: bool,
    /// Re-register with the axis-constrained path seeded by the axis and step from the data.
    pub axis_from_data: bool,
}

/// The per-point scalar of coloured ICP in the angle-free chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColorSignal {
    /// (r + g + b)/3, as Open3D. Carries the shading of a lamp fixed beside the camera,
    /// which does not turn with the fruit and pulls the fit toward the identity.
    Intensity,
    /// r/(r + g + b): Lambert shading scales the three channels alike and cancels, while the
    /// skin's blush (red over yellow or green) remains.
    RedChromaticity,
}

impl Default for AngleFreeParams {
    /// Coloured ICP off (see the type's documentation); when on: red chromaticity, the joint
    /// transform first, levels 4v (50 iterations), 2v (30), v (14), λ = 0.968. The default
    /// tolerance, refusal on, the axis from the data on.
    fn default() -> Self {
        AngleFreeParams {
            colored_icp: false,
            signal: ColorSignal::RedChromaticity,
            joint: true,
            colored_levels: vec![(4.0, 50), (2.0, 30), (1.0, 14)],
            lambda_geometric: crate::registration::colored_icp::DEFAULT_LAMBDA_GEOMETRIC,
            tolerance: crate::registration::TurnTolerance::default(),
            require_consistent: true,
            axis_from_data: true,
        }
    }
}

/// How a further pass of the same fruit (turned upside down by hand, at an unknown placement)
/// is registered onto the first ([`reconstruct_rgbd_passes`]): each pass is first merged
/// under its own turntable poses; the further pass's cloud is then registered onto the first's
/// by FPFH-RANSAC (Hybrid(5v, 100), mutual matching, EdgeLength 0.9 and Distance 1.5v, 1.5v
/// correspondences) and point-to-plane ICP at 3v then 0.4v, with v = [`RgbdParams::voxel`];
/// no prior, as the flip is unknown. RANSAC runs `tries` times with seeds `seed + i`; each
/// result and its half-turns about the principal axes are refined by ICP, and among those with
/// fitness ≥ `min_fitness` the one that least violates free space wins (the other pass's
/// cameras saw through fewer of its points), since a fruit's top laid onto its bottom overlaps
/// as well as the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct InterPassParams {
    /// RANSAC restarts (each followed by its principal-axis turns and the ICPs).
    pub tries: usize,
    /// RANSAC iterations per try (on the clouds thinned to 2v).
    pub ransac_iterations: usize,
    /// Above this free-space violation of the kept candidate ([`InterPassReport::violation`])
    /// the registration is taken as failed. Measured on the parametric apple (36 frames a
    /// pass): 0.014 at the true flip, 0.04 for its top laid onto its bottom.
    pub max_violation: f64,
    /// Below this fitness at 3v the registration is taken as failed and the reconstruction
    /// returns [`Error::InvalidInput`] with the evidence. The overlap of two passes (camera
    /// 20° above the plane, fruit flipped) is the band the two views share: about 0.9 of a
    /// pass's points when registered right.
    pub min_fitness: f64,
    /// Above this inlier rmse of the fine ICP (metres) the registration is taken as failed.
    pub max_rmse: f64,
}

impl Default for InterPassParams {
    /// 1 try of 10000 iterations, fitness ≥ 0.6, rmse ≤ 1 mm, violation ≤ 0.03.
    fn default() -> Self {
        InterPassParams {
            tries: 1,
            ransac_iterations: 10_000,
            min_fitness: 0.6,
            max_rmse: 0.001,
            max_violation: 0.03,
        }
    }
}

/// How a further pass was registered onto the first ([`InterPassParams`]).
#[derive(Debug, Clone, PartialEq)]
pub struct InterPassReport {
    /// The pass (1 = the second).
    pub pass: usize,
    /// Points of this pass's and of the first pass's registration clouds (voxel v).
    pub points: (usize, usize),
    /// This pass's frame (its turntable object frame) → the output frame.
    pub transformation: Transform,
    /// Fitness at 3v of the kept candidate.
    pub coarse_fitness: f64,
    /// Fitness of the fine (0.4v) ICP.
    pub fitness: f64,
    /// Inlier rmse of the fine ICP (metres).
    pub inlier_rmse: f64,
    /// Free-space violation of the kept candidate: the share of the places where one pass's
    /// points lie where the other pass's cameras saw through (mean of both directions; None
    /// when the frames carry no camera matrix).
    pub violation: Option<f64>,
    /// Every candidate tried, after its ICPs.
    pub candidates: Vec<InterPassCandidate>,
    /// This pass's own loop-closure error (as [`RgbdReconstruction::loop_error`]).
    pub loop_error: Option<(f64, f64)>,
    /// Seconds the inter-pass registration took.
    pub seconds: f64,
}

impl Default for RgbdParams {
    /// v = 2 mm, fitness 0.3, seed 0, merge voxel 1 mm, normals within 4 mm, SOR (k 20,
    /// 2σ, Open3D convention), MLS denoising within 8 mm, loop closure on, hull fill on (when
    /// the frames carry silhouettes), largest component only, Poisson at its defaults (depth 8).
    fn default() -> Self {
        RgbdParams {
            poses: PoseMode::default(),
            voxel: 0.002,
            min_fitness: 0.3,
            seed: 0,
            merge_voxel: 0.001,
            normal_radius: 0.004,
            outliers: Some(StatisticalOutlier {
                k: 20,
                std_mul: 2.0,
                convention: crate::filter::outlier::OutlierConvention::Open3d,
            }),
            loop_closure: true,
            angle_sigma_deg: 0.5,
            denoise_radius: Some(0.008),
            largest_component: true,
            hull: Some(HullFill::default()),
            inter_pass: InterPassParams::default(),
            angle_free: AngleFreeParams::default(),
            poisson: PoissonParams::default(),
        }
    }
}

/// How one consecutive pair was registered.
#[derive(Debug, Clone, PartialEq)]
pub struct PairReport {
    /// Source frame k (registered onto `target`).
    pub source: usize,
    /// Target frame.
    pub target: usize,
    /// Fitness at 3v of the ICP started from the turntable guess (None without a guess).
    pub prior_fitness: Option<f64>,
    /// Fitness at 3v of the RANSAC + ICP candidate, when RANSAC ran.
    pub ransac_fitness: Option<f64>,
    /// Whether the RANSAC candidate was kept.
    pub used_ransac: bool,
    /// The kept transform (source camera → target camera).
    pub transformation: Transform,
    /// Its fitness and rmse at 0.4v (the fine ICP's own figures).
    pub fitness: f64,
    /// Inlier rmse of the fine ICP.
    pub inlier_rmse: f64,
}

/// The RGB-D path's output.
#[derive(Debug, Clone)]
pub struct RgbdReconstruction {
    /// The closed mesh, in the output frame.
    pub mesh: TriangleMesh,
    /// The merged, filtered, oriented cloud of the depth readings (Poisson also gets the
    /// hull samples, when there are any).
    pub merged: PointCloud,
    /// The hull fill, when it ran.
    pub hull: Option<HullReport>,
    /// Per frame, camera → output frame.
    pub poses: Vec<Transform>,
    /// Per consecutive pair (and the closing pair last, when there is one).
    pub pairs: Vec<PairReport>,
    /// Loop-closure error before it was spread: rotation (degrees) and translation (metres).
    pub loop_error: Option<(f64, f64)>,
    /// True when the output frame is the turntable's object frame (rig and angle 0 known).
    pub object_frame: bool,
    /// Per further pass, its registration onto the first (empty with one pass).
    pub inter_pass: Vec<InterPassReport>,
    /// Frames per pass, in order (`poses` runs through the passes in this order).
    pub pass_frames: Vec<usize>,
    /// Per pass registered without the rig or the angles ([`AngleFreeParams`]): the check of
    /// its pairwise poses (after coloured ICP) as one turntable's equal steps, and whether
    /// the axis-constrained re-registration from that turn ran.
    pub turn_checks: Vec<TurnCheck>,
    /// Seconds spent per stage: frames, registration (with the inter-pass registration),
    /// merge, hull fill, Poisson.
    pub timings: [f64; 5],
}

/// The consistency check of one pass registered without the rig or the angles
/// ([`AngleFreeParams`]).
#[derive(Debug, Clone, PartialEq)]
pub struct TurnCheck {
    /// The pass (0 = the first).
    pub pass: usize,
    /// Whether coloured ICP refined the pairs (every frame had colours).
    pub colored_icp: bool,
    /// The transform shared by all consecutive pairs ([`AngleFreeParams::joint`]), when it ran.
    pub joint: Option<Transform>,
    /// The evidence on the free pairwise poses (after coloured ICP when it ran).
    pub consistency: crate::registration::TurnConsistency,
    /// Whether the poses come from the axis-constrained registration seeded by the turn found.
    pub axis_from_data: bool,
    /// Whether the frames were taken as a full turn (loop closed).
    pub full_turn: bool,
}

/// What the hull fill did.
#[derive(Debug, Clone, PartialEq)]
pub struct HullReport {
    /// Volume of the level-set visual hull (m³): an upper bound on the fruit's.
    pub hull_volume: f64,
    /// Vertices of the hull mesh.
    pub hull_vertices: usize,
    /// Hull vertices no frame saw, added to the Poisson samples.
    pub added: usize,
}

/// Inverse of a rigid transform.
pub fn invert_rigid(t: &Transform) -> Transform {
    let mut out = IDENTITY;
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = t[j][i];
        }
    }
    for i in 0..3 {
        out[i][3] = -(0..3).map(|k| t[k][i] * t[k][3]).sum::<f64>();
    }
    out
}

fn rot_z(deg: f64) -> Transform {
    let (s, c) = deg.to_radians().sin_cos();
    let mut t = IDENTITY;
    t[0][0] = c;
    t[0][1] = -s;
    t[1][0] = s;
    t[1][1] = c;
    t
}

/// Rodrigues: axis-angle vector (radians) and translation → rigid transform.
fn exp_rotation(w: [f64; 3], t: [f64; 3]) -> Transform {
    let angle = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    let mut out = IDENTITY;
    if angle > 0.0 {
        let u = w.map(|x| x / angle);
        let (s, c) = angle.sin_cos();
        let k = [[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]];
        for i in 0..3 {
            for j in 0..3 {
                let kk: f64 = (0..3).map(|m| k[i][m] * k[m][j]).sum();
                out[i][j] = f64::from(u8::from(i == j)) + s * k[i][j] + (1.0 - c) * kk;
            }
        }
    }
    for i in 0..3 {
        out[i][3] = t[i];
    }
    out
}

/// A frame prepared for registration.
struct Prepared {
    positions: Vec<[f64; 3]>,
    normals: Vec<[f64; 3]>,
    index: NeighborIndex,
    /// Intensities of the voxel-averaged colours, when the frame has colours.
    intensity: Option<Vec<f64>>,
}

fn finite_cloud(cloud: &PointCloud, k: usize) -> Result<PointCloud> {
    let keep: Vec<usize> = (0..cloud.len())
        .filter(|&i| cloud.positions[i].iter().all(|v| v.is_finite()))
        .collect();
    if keep.len() < 10 {
        return Err(Error::InvalidInput(format!(
            "RGB-D frame {k}: {} finite points (at least 10 are needed)",
            keep.len()
        )));
    }
    let mut c = cloud.select(&keep);
    c.normals = None;
    c.curvature = None;
    Ok(c)
}

fn prepare(frame: &RgbdFrame, k: usize, p: &RgbdParams) -> Result<Prepared> {
    let c = finite_cloud(&frame.cloud, k)?;
    let down = voxel_grid(&c, &VoxelGrid::new(p.voxel))?;
    if down.len() < 10 {
        return Err(Error::InvalidInput(format!(
            "RGB-D frame {k}: {} points after the {} m voxel grid",
            down.len(),
            p.voxel
        )));
    }
    let index = NeighborIndex::new(&down.positions)?;
    let normals = estimate_normals(
        &down,
        &index,
        &NormalParams {
            search: Search::Hybrid {
                radius: 2.5 * p.voxel,
                max_nn: 30,
            },
            orientation: Orientation::TowardCamera([0.0; 3]),
            fill: NormalFill::Open3dCompat,
        },
    )?
    .normals;
    Ok(Prepared {
        intensity: down.colors.as_deref().map(|c| match p.angle_free.signal {
            ColorSignal::Intensity => crate::registration::intensities(c),
            ColorSignal::RedChromaticity => c
                .iter()
                .map(|x| {
                    let s = x[0] + x[1] + x[2];
                    if s > 1e-6 { x[0] / s } else { 1.0 / 3.0 }
                })
                .collect(),
        }),
        positions: down.positions,
        normals,
        index,
    })
}

fn icp(
    src: &Prepared,
    tgt: &Prepared,
    init: Transform,
    max_corr: f64,
) -> Result<RegistrationResult> {
    registration_icp(
        &src.positions,
        &tgt.positions,
        Some(&tgt.normals),
        &tgt.index,
        &IcpParams {
            max_correspondence_distance: max_corr,
            init,
            estimation: IcpEstimation::PointToPlane,
            ..Default::default()
        },
    )
}

/// Coarse then fine ICP; returns (fine result, fitness and rmse of the result at 3v).
fn two_stage(
    src: &Prepared,
    tgt: &Prepared,
    init: Transform,
    v: f64,
) -> Result<(RegistrationResult, RegistrationResult)> {
    let coarse = icp(src, tgt, init, 3.0 * v)?;
    let fine = icp(src, tgt, coarse.transformation, 0.4 * v)?;
    let score = evaluate_registration(&src.positions, &tgt.index, 3.0 * v, &fine.transformation)?;
    Ok((fine, score))
}

fn fpfh(p: &Prepared, v: f64) -> Result<Vec<[f64; 33]>> {
    Ok(compute_fpfh(
        &p.positions,
        &p.normals,
        &p.index,
        &FpfhParams {
            search: Search::Hybrid {
                radius: 5.0 * v,
                max_nn: 100,
            },
            convention: FpfhConvention::Open3d,
            keep_spfh: false,
        },
        None,
    )?
    .features)
}

fn register_pair(
    frames: &[Prepared],
    feats: &dyn Fn(usize) -> Result<std::sync::Arc<Vec<[f64; 33]>>>,
    (s, t): (usize, usize),
    prior: Option<Transform>,
    p: &RgbdParams,
) -> Result<PairReport> {
    let v = p.voxel;
    let (src, tgt) = (&frames[s], &frames[t]);
    let from_prior = match prior {
        Some(t0) => Some(two_stage(src, tgt, t0, v)?),
        None => None,
    };
    let need_ransac = from_prior
        .as_ref()
        .is_none_or(|(_, score)| score.fitness < p.min_fitness);
    let from_ransac = if need_ransac {
        let (fs, ft) = (feats(s)?, feats(t)?);
        let input = RansacInput {
            source: &src.positions,
            target: &tgt.positions,
            source_normals: Some(&src.normals),
            target_normals: Some(&tgt.normals),
            target_index: &tgt.index,
        };
        let params = RansacParams {
            max_correspondence_distance: 1.5 * v,
            ransac_n: 3,
            checkers: vec![Checker::EdgeLength(0.9), Checker::Distance(1.5 * v)],
            criteria: RansacCriteria::default(),
            seed: p.seed ^ ((s as u64) << 20 | t as u64),
            ..Default::default()
        };
        let r = registration_ransac_based_on_feature_matching(&input, &fs, &ft, &params)?;
        Some(two_stage(src, tgt, r.transformation, v)?)
    } else {
        None
    };
    let prior_fitness = from_prior.as_ref().map(|(_, sc)| sc.fitness);
    let ransac_fitness = from_ransac.as_ref().map(|(_, sc)| sc.fitness);
    let (kept, used_ransac) = match (from_prior, from_ransac) {
        (Some(a), Some(b)) => {
            if b.1.is_better_than(&a.1) {
                (b.0, true)
            } else {
                (a.0, false)
            }
        }
        (Some(a), None) => (a.0, false),
        (None, Some(b)) => (b.0, true),
        (None, None) => unreachable!("RANSAC runs whenever there is no prior"),
    };
    Ok(PairReport {
        source: s,
        target: t,
        prior_fitness,
        ransac_fitness,
        used_ransac,
        transformation: kept.transformation,
        fitness: kept.fitness,
        inlier_rmse: kept.inlier_rmse,
    })
}

/// Whether the angles close a full turn: the step from the last frame back to the first equals
/// the mean step (within 1°) and the steps add up to 360°.
fn closes_turn(angles: &[Option<f64>]) -> bool {
    let Some(a): Option<Vec<f64>> = angles.iter().copied().collect() else {
        return false;
    };
    if a.len() < 3 {
        return false;
    }
    let span = a[a.len() - 1] - a[0];
    let step = span / (a.len() - 1) as f64;
    let closing = 360.0 - span.rem_euclid(360.0);
    step.abs() > 0.0 && (closing - step.abs()).abs() < 1.0
}

/// Turntable guess T_{t←s} (source camera s → target camera t).
fn turntable_prior(w2c: &Transform, from_deg: f64, to_deg: f64) -> Transform {
    compose(w2c, &compose(&rot_z(to_deg - from_deg), &invert_rigid(w2c)))
}

/// Runs the whole RGB-D path on frames in turntable order (one pass; see
/// [`reconstruct_rgbd_passes`] for a scan with the fruit flipped).
///
/// `world_to_camera` is the rig (turntable axis = world z through the origin, as written in
/// `turntable.json`); with it and per-frame angles, the turntable guess seeds every pair.
/// `progress` is called with the name of each stage as it starts.
///
/// Errors: fewer than 2 frames, a frame with fewer than 10 finite points, bad parameters, or
/// a failure of Poisson.
pub fn reconstruct_rgbd(
    frames: &[RgbdFrame],
    world_to_camera: Option<&Transform>,
    params: &RgbdParams,
    progress: &mut dyn FnMut(&str),
) -> Result<RgbdReconstruction> {
    reconstruct_rgbd_passes(&[frames], world_to_camera, params, progress)
}

/// The RGB-D path on several passes of the same fruit on the same rig, each a turn of frames
/// in order: the second and later ones with the fruit turned upside down and put back at an
/// unknown placement, so that the camera (above the plane of rotation) sees what the first
/// pass missed, the bottom cap.
///
/// Each pass is registered with its turntable prior as in [`reconstruct_rgbd`]; every further
/// pass is then registered onto the first by FPFH-RANSAC and point-to-plane ICP on the two
/// passes' merged clouds ([`InterPassParams`]; no prior); all frames are merged under the
/// composed poses, and the hull fill uses every frame's silhouette and depth. The output frame
/// is the first pass's.
///
/// Errors: those of [`reconstruct_rgbd`] for any pass, no pass, and an inter-pass
/// registration below [`InterPassParams::min_fitness`] or above its `max_rmse`
/// ([`Error::InvalidInput`], with the fitness and rmse of every try).
pub fn reconstruct_rgbd_passes(
    passes: &[&[RgbdFrame]],
    world_to_camera: Option<&Transform>,
    params: &RgbdParams,
    progress: &mut dyn FnMut(&str),
) -> Result<RgbdReconstruction> {
    let p = params;
    for (name, v) in [
        ("voxel", p.voxel),
        ("merge_voxel", p.merge_voxel),
        ("normal_radius", p.normal_radius),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::InvalidParameter(format!(
                "RGB-D reconstruction: {name} must be finite and > 0, got {v}"
            )));
        }
    }
    if passes.is_empty() {
        return Err(Error::InvalidInput(
            "RGB-D reconstruction needs at least one pass of frames".into(),
        ));
    }
    for (q, frames) in passes.iter().enumerate() {
        if frames.len() < 2 {
            return Err(Error::InvalidInput(format!(
                "RGB-D reconstruction needs at least 2 frames{}, got {}",
                if passes.len() > 1 {
                    format!(" in pass {}", q + 1)
                } else {
                    String::new()
                },
                frames.len()
            )));
        }
    }
    if passes.len() > 1 && p.inter_pass.tries == 0 {
        return Err(Error::InvalidParameter(
            "RGB-D reconstruction: inter_pass.tries must be at least 1".into(),
        ));
    }
    if let Some(w) = world_to_camera {
        crate::registration::check_transform(w, "RGB-D rig world_to_camera")?;
    }
    let t0 = std::time::Instant::now();
    progress("frames");
    let prepared: Vec<Vec<Prepared>> = passes
        .iter()
        .map(|frames| {
            frames
                .par_iter()
                .enumerate()
                .map(|(k, f)| prepare(f, k, p))
                .collect::<Result<Vec<_>>>()
        })
        .collect::<Result<_>>()?;
    let t_frames = t0.elapsed().as_secs_f64();

    progress("registration");
    let t1 = std::time::Instant::now();
    let mut regs: Vec<Registered> = passes
        .iter()
        .zip(&prepared)
        .map(|(frames, prep)| register_pass(frames, prep, world_to_camera, p))
        .collect::<Result<_>>()?;
    drop(prepared);
    let mut inter_pass = Vec::new();
    if passes.len() > 1 {
        progress("inter-pass registration");
        let target = pass_cloud(passes[0], &regs[0].poses, p.voxel, p.denoise_radius)?;
        for q in 1..passes.len() {
            let t = std::time::Instant::now();
            let source = pass_cloud(passes[q], &regs[q].poses, p.voxel, p.denoise_radius)?;
            let views = match (
                PassViews::new(passes[0], &regs[0].poses),
                PassViews::new(passes[q], &regs[q].poses),
            ) {
                (Some(a), Some(b)) => Some((a, b)),
                _ => None,
            };
            let (fine, score, violation, candidates) =
                register_passes(&source, &target, views.as_ref().map(|(a, b)| (a, b)), p)?;
            let report = InterPassReport {
                pass: q,
                points: (source.positions.len(), target.positions.len()),
                transformation: fine.transformation,
                coarse_fitness: score.fitness,
                fitness: fine.fitness,
                inlier_rmse: fine.inlier_rmse,
                violation,
                candidates,
                loop_error: regs[q].loop_error,
                seconds: t.elapsed().as_secs_f64(),
            };
            let ip = &p.inter_pass;
            if !(report.coarse_fitness >= ip.min_fitness
                && report.inlier_rmse <= ip.max_rmse
                && report.violation.is_none_or(|x| x <= ip.max_violation))
            {
                return Err(Error::InvalidInput(format!(
                    "RGB-D pass {} does not register onto pass 1: fitness {:.3} at {:.1} mm (at least {} wanted), fine-ICP rmse {:.3} mm (at most {:.3} mm wanted), free-space violation {:?} (at most {} wanted); candidates {:?}. Is it the same fruit, on the same rig?",
                    q + 1,
                    report.coarse_fitness,
                    3e3 * p.voxel,
                    ip.min_fitness,
                    report.inlier_rmse * 1e3,
                    ip.max_rmse * 1e3,
                    report.violation,
                    ip.max_violation,
                    report
                        .candidates
                        .iter()
                        .map(|c| (c.fitness, c.violation))
                        .collect::<Vec<_>>()
                )));
            }
            for pose in &mut regs[q].poses {
                *pose = compose(&report.transformation, pose);
            }
            inter_pass.push(report);
        }
    }
    let t_reg = t1.elapsed().as_secs_f64();
    let all_frames: Vec<&RgbdFrame> = passes.iter().flat_map(|f| f.iter()).collect();
    let pass_frames: Vec<usize> = passes.iter().map(|f| f.len()).collect();
    let turn_checks: Vec<TurnCheck> = regs
        .iter_mut()
        .enumerate()
        .filter_map(|(q, r)| {
            r.turn_check.take().map(|mut c| {
                c.pass = q;
                c
            })
        })
        .collect();
    let mut reg = regs.remove(0);
    for r in regs {
        reg.poses.extend(r.poses);
        reg.pairs.extend(r.pairs);
    }
    let mut rec = finish(&all_frames, reg, p, progress, [t_frames, t_reg])?;
    rec.inter_pass = inter_pass;
    rec.turn_checks = turn_checks;
    rec.pass_frames = pass_frames;
    Ok(rec)
}

/// [`AngleFreeParams`]: refines every pair's transform by coloured ICP, coarse to fine, from
/// its current value; the report gets the last level's fitness and rmse. The intensity
/// gradients of each target frame are computed once per level.
fn colored_refine(
    prepared: &[Prepared],
    pairs: &mut [PairReport],
    p: &RgbdParams,
) -> Result<Option<Transform>> {
    use crate::registration::{
        ColoredIcpParams, ColoredTarget, IcpCriteria, color_gradients, registration_colored_icp,
    };
    use std::sync::{Arc, OnceLock};
    let levels = &p.angle_free.colored_levels;
    let v = p.voxel;
    type Gradients = OnceLock<Arc<Vec<[f64; 3]>>>;
    let cache: Vec<Vec<Gradients>> = (0..prepared.len())
        .map(|_| (0..levels.len()).map(|_| OnceLock::new()).collect())
        .collect();
    let gradients = |k: usize, l: usize| -> Result<Arc<Vec<[f64; 3]>>> {
        if let Some(g) = cache[k][l].get() {
            return Ok(g.clone());
        }
        let f = &prepared[k];
        let g = Arc::new(color_gradients(
            &f.positions,
            &f.normals,
            f.intensity.as_deref().unwrap_or(&[]),
            &f.index,
            Search::Hybrid {
                radius: 2.0 * levels[l].0 * v,
                max_nn: 30,
            },
        )?);
        Ok(cache[k][l].get_or_init(|| g).clone())
    };
    let params_at = |l: usize, init: Transform| ColoredIcpParams {
        max_correspondence_distance: levels[l].0 * v,
        init,
        lambda_geometric: p.angle_free.lambda_geometric,
        criteria: IcpCriteria {
            max_iteration: levels[l].1,
            ..Default::default()
        },
    };
    let mut joint = None;
    if p.angle_free.joint {
        // One transform for every consecutive pair (equal turntable steps), from the identity.
        let mut t = IDENTITY;
        for l in 0..levels.len() {
            let grads: Vec<Arc<Vec<[f64; 3]>>> = (0..pairs.len())
                .into_par_iter()
                .map(|i| gradients(pairs[i].target, l))
                .collect::<Result<_>>()?;
            let problems: Vec<crate::registration::ColoredPair> = pairs
                .iter()
                .zip(&grads)
                .map(|(r, g)| {
                    let (src, tgt) = (&prepared[r.source], &prepared[r.target]);
                    crate::registration::ColoredPair {
                        source: &src.positions,
                        source_intensity: src.intensity.as_deref().unwrap_or(&[]),
                        target: ColoredTarget {
                            positions: &tgt.positions,
                            normals: &tgt.normals,
                            intensity: tgt.intensity.as_deref().unwrap_or(&[]),
                            gradients: g,
                            index: &tgt.index,
                        },
                    }
                })
                .collect();
            t = crate::registration::registration_colored_icp_joint(&problems, &params_at(l, t))?
                .transformation;
        }
        joint = Some(t);
    }
    pairs.par_iter_mut().try_for_each(|r| -> Result<()> {
        let (src, tgt) = (&prepared[r.source], &prepared[r.target]);
        let mut t = joint.unwrap_or(r.transformation);
        let mut last = None;
        let first = if joint.is_some() { levels.len() - 1 } else { 0 };
        for l in first..levels.len() {
            let g = gradients(r.target, l)?;
            let target = ColoredTarget {
                positions: &tgt.positions,
                normals: &tgt.normals,
                intensity: tgt.intensity.as_deref().unwrap_or(&[]),
                gradients: &g,
                index: &tgt.index,
            };
            let res = registration_colored_icp(
                &src.positions,
                src.intensity.as_deref().unwrap_or(&[]),
                &target,
                &params_at(l, t),
            )?;
            t = res.transformation;
            last = Some(res);
        }
        if let Some(res) = last {
            r.transformation = res.transformation;
            r.fitness = res.fitness;
            r.inlier_rmse = res.inlier_rmse;
        }
        Ok(())
    })?;
    Ok(joint)
}

/// A rig and turntable angles equivalent to a turn found in the data: W maps the world z axis
/// through the origin onto `axis` (camera frame), and θ_k = k·|step| with the step about the
/// axis negative (as [`crate::registration::turn_consistency`] orients it), so that
/// [`turntable_prior`] reproduces the measured pair transform. When n steps are within half a
/// step of 360°, the frames are taken as a full turn and the step is 360°/n. Returns
/// (W, θ, full turn).
fn rig_from_turn(
    axis: &crate::registration::Axis,
    step_deg: f64,
    n: usize,
) -> (Transform, Vec<f64>, bool) {
    let d = axis.direction;
    let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let u = d.map(|x| x / l);
    // Any unit vector not parallel to u, then Gram–Schmidt.
    let pick = if u[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let dot = pick[0] * u[0] + pick[1] * u[1] + pick[2] * u[2];
    let e0 = [
        pick[0] - dot * u[0],
        pick[1] - dot * u[1],
        pick[2] - dot * u[2],
    ];
    let l0 = (e0[0] * e0[0] + e0[1] * e0[1] + e0[2] * e0[2]).sqrt();
    let e0 = e0.map(|x| x / l0);
    let e1 = [
        u[1] * e0[2] - u[2] * e0[1],
        u[2] * e0[0] - u[0] * e0[2],
        u[0] * e0[1] - u[1] * e0[0],
    ];
    let mut w = IDENTITY;
    for i in 0..3 {
        w[i][0] = e0[i];
        w[i][1] = e1[i];
        w[i][2] = u[i];
        w[i][3] = axis.point[i];
    }
    let mut step = step_deg.abs();
    let full = (n as f64 * step - 360.0).abs() < 0.5 * step;
    if full {
        step = 360.0 / n as f64;
    }
    let theta = (0..n).map(|k| k as f64 * step).collect();
    (w, theta, full)
}

/// One pass's poses (steps 2–4 of the module documentation), camera → the pass's output frame.
fn register_pass(
    frames: &[RgbdFrame],
    prepared: &[Prepared],
    world_to_camera: Option<&Transform>,
    p: &RgbdParams,
) -> Result<Registered> {
    let n = frames.len();
    let angles: Vec<Option<f64>> = frames.iter().map(|f| f.angle_deg).collect();
    let closing = p.loop_closure && closes_turn(&angles);
    let known: Option<Vec<f64>> = angles.iter().copied().collect();
    if let (Some(w), Some(theta), PoseMode::Axis | PoseMode::Turntable) =
        (world_to_camera, known.as_ref(), p.poses)
    {
        return if p.poses == PoseMode::Turntable {
            Ok(Registered {
                poses: theta
                    .iter()
                    .map(|&a| compose(&rot_z(-a), &invert_rigid(w)))
                    .collect(),
                pairs: Vec::new(),
                loop_error: None,
                object_frame: true,
                turn_check: None,
            })
        } else {
            axis_poses(prepared, w, theta, closing, p)
        };
    }
    let mut jobs: Vec<(usize, usize)> = (1..n).map(|k| (k, k - 1)).collect();
    if closing {
        jobs.push((0, n - 1));
    }
    let feature_cache: Vec<std::sync::OnceLock<std::sync::Arc<Vec<[f64; 33]>>>> =
        (0..n).map(|_| std::sync::OnceLock::new()).collect();
    let feats = |k: usize| -> Result<std::sync::Arc<Vec<[f64; 33]>>> {
        if let Some(f) = feature_cache[k].get() {
            return Ok(f.clone());
        }
        let f = std::sync::Arc::new(fpfh(&prepared[k], p.voxel)?);
        Ok(feature_cache[k].get_or_init(|| f).clone())
    };
    let pairs: Vec<PairReport> = jobs
        .par_iter()
        .map(|&(s, t)| {
            let prior = match (world_to_camera, angles[s], angles[t]) {
                (Some(w), Some(a), Some(b)) => Some(turntable_prior(w, a, b)),
                _ => None,
            };
            register_pair(prepared, &feats, (s, t), prior, p)
        })
        .collect::<Result<_>>()?;
    let mut pairs = pairs;
    let mut turn_check = None;
    if world_to_camera.is_none() || known.is_none() {
        let af = &p.angle_free;
        let colored = af.colored_icp && prepared.iter().all(|f| f.intensity.is_some());
        let joint = if colored {
            colored_refine(prepared, &mut pairs, p)?
        } else {
            None
        };
        let rel: Vec<Transform> = pairs.iter().map(|r| r.transformation).collect();
        let consistency = crate::registration::turn_consistency(&rel, &af.tolerance);
        let mut check = TurnCheck {
            pass: 0,
            colored_icp: colored,
            joint,
            consistency,
            axis_from_data: false,
            full_turn: false,
        };
        if !check.consistency.passed && af.require_consistent {
            return Err(Error::InconsistentPoses(format!(
                "the pairwise registrations of {n} frames (FPFH-RANSAC + point-to-plane ICP{}) are not one turntable's equal steps: {}. The poses, and so the mesh, would be unreliable; give turntable.json (rig and angles) for the turntable-constrained path",
                match (colored, af.colored_icp) {
                    (true, _) => " + coloured ICP",
                    (false, true) => "; no colours, so no coloured ICP",
                    (false, false) => "",
                },
                check.consistency
            )));
        }
        if let (true, true, Some(axis)) = (
            check.consistency.passed,
            af.axis_from_data,
            check.consistency.axis,
        ) {
            let (w, theta, full) = rig_from_turn(&axis, check.consistency.step_deg, n);
            let closing = p.loop_closure && full;
            let mut reg = axis_poses(prepared, &w, &theta, closing, p)?;
            reg.object_frame = false;
            check.axis_from_data = true;
            check.full_turn = closing;
            reg.turn_check = Some(check);
            return Ok(reg);
        }
        turn_check = Some(check);
    }
    // Chain: P_k maps camera k into camera 0.
    let mut chain = vec![IDENTITY; n];
    for k in 1..n {
        chain[k] = compose(&chain[k - 1], &pairs[k - 1].transformation);
    }
    let mut loop_error = None;
    if closing {
        let e = compose(&chain[n - 1], &pairs[n - 1].transformation);
        let einv = invert_rigid(&e);
        let w = crate::registration::turn::rotation_vector(&einv);
        let rot_deg = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
            .sqrt()
            .to_degrees();
        let trans = (e[0][3].powi(2) + e[1][3].powi(2) + e[2][3].powi(2)).sqrt();
        loop_error = Some((rot_deg, trans));
        for (k, pose) in chain.iter_mut().enumerate() {
            let f = k as f64 / n as f64;
            let c = exp_rotation(
                w.map(|x| x * f),
                [einv[0][3] * f, einv[1][3] * f, einv[2][3] * f],
            );
            *pose = compose(&c, pose);
        }
    }
    let object_frame = matches!((world_to_camera, angles[0]), (Some(_), Some(_)));
    let to_output = match (world_to_camera, angles[0]) {
        (Some(w), Some(a0)) => compose(&rot_z(-a0), &invert_rigid(w)),
        _ => IDENTITY,
    };
    let poses: Vec<Transform> = chain.iter().map(|c| compose(&to_output, c)).collect();
    Ok(Registered {
        poses,
        pairs,
        loop_error,
        object_frame,
        turn_check,
    })
}

/// A pass's frames under its poses, as one cloud for the inter-pass registration: voxel grid
/// at `v` (positions and view directions averaged), PCA normals (Hybrid(2.5v, 30)) flipped to
/// agree with the view directions.
fn pass_cloud(
    frames: &[RgbdFrame],
    poses: &[Transform],
    v: f64,
    denoise_radius: Option<f64>,
) -> Result<Prepared> {
    let refs: Vec<&RgbdFrame> = frames.iter().collect();
    let all = gather(&refs, poses);
    let mut down = voxel_grid(&all, &VoxelGrid::new(v))?;
    drop(all);
    if down.len() < 10 {
        return Err(Error::InvalidInput(format!(
            "RGB-D pass: {} points after the {v} m voxel grid",
            down.len()
        )));
    }
    if let Some(r) = denoise_radius {
        denoise(&mut down, r)?;
    }
    let views = down.normals.take().unwrap_or_default();
    let index = NeighborIndex::new(&down.positions)?;
    let est = estimate_normals(
        &down,
        &index,
        &NormalParams {
            search: Search::Hybrid {
                radius: 2.5 * v,
                max_nn: 30,
            },
            orientation: Orientation::None,
            fill: NormalFill::Open3dCompat,
        },
    )?;
    Ok(Prepared {
        normals: agree_with_views(&est.normals, &views),
        positions: down.positions,
        index,
        intensity: None,
    })
}

/// Each normal flipped, if need be, to point toward the camera that saw its point.
fn agree_with_views(normals: &[[f64; 3]], views: &[[f64; 3]]) -> Vec<[f64; 3]> {
    normals
        .iter()
        .zip(views)
        .map(|(nv, v)| {
            let d = nv[0] * v[0] + nv[1] * v[1] + nv[2] * v[2];
            if d < 0.0 { nv.map(|x| -x) } else { *nv }
        })
        .collect()
}

/// What one pass's cameras saw, for the free-space test of [`free_space_violation`].
struct PassViews {
    /// Per frame.
    cams: Vec<FrameView>,
}

/// One frame's camera for [`free_space_violation`].
struct FrameView {
    /// Output frame → camera.
    to_cam: Transform,
    /// Camera matrix.
    k: [[f64; 3]; 3],
    /// Image width and height.
    size: (usize, usize),
    /// Depth image (camera z, NaN = no reading).
    depth: Vec<f64>,
}

impl PassViews {
    /// `None` when a frame carries no silhouette (no camera matrix).
    fn new(frames: &[RgbdFrame], poses: &[Transform]) -> Option<PassViews> {
        let cams = frames
            .par_iter()
            .zip(poses)
            .map(|(f, pose)| {
                let s = f.silhouette.as_ref()?;
                Some(FrameView {
                    to_cam: invert_rigid(pose),
                    k: s.k,
                    size: (s.mask.width, s.mask.height),
                    depth: depth_image(&f.cloud, s),
                })
            })
            .collect::<Option<Vec<_>>>()?;
        Some(PassViews { cams })
    }
}

/// Free-space consistency of points (with outward normals) against another pass's depth:
/// of the (point, frame) pairs where the frame's camera faces the point (cosine ≥ 0.5 to the
/// normal) and the point projects into the image, the fraction where the camera saw beyond
/// the point by more than `tol` (or saw nothing: the point would have given a reading), i.e.
/// looked through it. A pair where the camera saw something nearer (occlusion) says nothing.
/// Registered right, only noise violates; a wrong placement (a fruit's top laid onto its
/// bottom) puts surface where the other pass saw through.
fn free_space_violation(
    pts: &[[f64; 3]],
    normals: &[[f64; 3]],
    t: &Transform,
    views: &PassViews,
    tol: f64,
) -> f64 {
    let (bad, all) = pts
        .par_iter()
        .zip(normals)
        .map(|(q, n)| {
            let x = transform_point(t, q);
            let n = rotate_vector(t, n);
            let (mut bad, mut all) = (0usize, 0usize);
            for FrameView {
                to_cam,
                k,
                size: (w, h),
                depth,
            } in &views.cams
            {
                let c = transform_point(to_cam, &x);
                if c[2] <= 0.0 {
                    continue;
                }
                let nc = rotate_vector(to_cam, &n);
                let l = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
                if -(nc[0] * c[0] + nc[1] * c[1] + nc[2] * c[2]) / l < 0.5 {
                    continue;
                }
                let u = (k[0][0] * c[0] + k[0][1] * c[1]) / c[2] + k[0][2];
                let v = k[1][1] * c[1] / c[2] + k[1][2];
                let (ui, vi) = ((u + 0.5).floor(), (v + 0.5).floor());
                if ui < 0.0 || vi < 0.0 || ui >= *w as f64 || vi >= *h as f64 {
                    continue;
                }
                let d = depth[vi as usize * w + ui as usize];
                if d.is_nan() || d > c[2] + tol {
                    bad += 1;
                    all += 1;
                } else if d >= c[2] - tol {
                    all += 1;
                }
            }
            (bad, all)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    bad as f64 / all.max(1) as f64
}

/// One candidate of the inter-pass registration, after its ICPs.
#[derive(Debug, Clone, PartialEq)]
pub struct InterPassCandidate {
    /// Where it came from: `ransac i`, or `ransac i, turned 180° about principal axis j`.
    pub origin: String,
    /// Fitness at 3v.
    pub fitness: f64,
    /// Free-space violation (mean of both directions; None without camera matrices).
    pub violation: Option<f64>,
}

/// 180° about the line through `c` along the unit `a`.
fn half_turn(c: [f64; 3], a: [f64; 3]) -> Transform {
    // R = 2aaᵀ − I; t = c − R·c.
    let mut t = IDENTITY;
    for i in 0..3 {
        for j in 0..3 {
            t[i][j] = 2.0 * a[i] * a[j] - f64::from(u8::from(i == j));
        }
    }
    for i in 0..3 {
        t[i][3] = c[i] - (0..3).map(|j| t[i][j] * c[j]).sum::<f64>();
    }
    t
}

/// Centroid and principal axes (unit eigenvectors of the covariance) of points.
fn principal_axes(pts: &[[f64; 3]]) -> ([f64; 3], [[f64; 3]; 3]) {
    use nalgebra::{Matrix3, Vector3};
    let n = pts.len().max(1) as f64;
    let mut c = [0.0; 3];
    for q in pts {
        for a in 0..3 {
            c[a] += q[a] / n;
        }
    }
    let mut cov = Matrix3::<f64>::zeros();
    for q in pts {
        let d = Vector3::new(q[0] - c[0], q[1] - c[1], q[2] - c[2]);
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let axes = std::array::from_fn(|i| {
        let col = eig.eigenvectors.column(i);
        [col[0], col[1], col[2]]
    });
    (c, axes)
}

/// The kept inter-pass registration: the fine ICP result, its score at 3v, its violation,
/// and every candidate.
type InterPass = (
    RegistrationResult,
    RegistrationResult,
    Option<f64>,
    Vec<InterPassCandidate>,
);

/// [`InterPassParams`]: FPFH-RANSAC on the two pass clouds thinned to 2v, and each result also
/// turned by 180° about each principal axis of the target cloud (a fruit is close to
/// symmetric, and its top laid onto its bottom fits about as well as the truth: RANSAC, which
/// maximises the overlap, prefers that wrong placement, since only a band of the fruit is in
/// both passes while top and bottom look alike). Every candidate is refined by ICP at 3v
/// then 0.4v on the 2 mm clouds and judged by free space ([`free_space_violation`]); the
/// least violating of those with fitness ≥ `min_fitness` wins (without camera matrices: the
/// highest fitness).
fn register_passes(
    src: &Prepared,
    tgt: &Prepared,
    views: Option<(&PassViews, &PassViews)>,
    p: &RgbdParams,
) -> Result<InterPass> {
    let v = p.voxel;
    let coarse = |c: &Prepared| -> Result<Prepared> {
        let mut cloud = PointCloud::from_positions(c.positions.clone());
        cloud.normals = Some(c.normals.clone());
        let down = voxel_grid(&cloud, &VoxelGrid::new(2.0 * v))?;
        let index = NeighborIndex::new(&down.positions)?;
        Ok(Prepared {
            normals: down.normals.unwrap_or_default(),
            positions: down.positions,
            index,
            intensity: None,
        })
    };
    let (cs, ct) = (coarse(src)?, coarse(tgt)?);
    let (fs, ft) = rayon::join(|| fpfh(&cs, 2.0 * v), || fpfh(&ct, 2.0 * v));
    let (fs, ft) = (fs?, ft?);
    let input = RansacInput {
        source: &cs.positions,
        target: &ct.positions,
        source_normals: Some(&cs.normals),
        target_normals: Some(&ct.normals),
        target_index: &ct.index,
    };
    let mc = 3.0 * v;
    let starts: Vec<(String, Transform)> = (0..p.inter_pass.tries)
        .into_par_iter()
        .map(|i| {
            let params = RansacParams {
                max_correspondence_distance: mc,
                ransac_n: 3,
                checkers: vec![Checker::EdgeLength(0.9), Checker::Distance(mc)],
                criteria: RansacCriteria {
                    max_iteration: p.inter_pass.ransac_iterations,
                    confidence: 0.999,
                },
                seed: p.seed.wrapping_add(i as u64) ^ 0x1F11_9A55,
                ..Default::default()
            };
            let r = registration_ransac_based_on_feature_matching(&input, &fs, &ft, &params)?;
            Ok((format!("ransac {i}"), r.transformation))
        })
        .collect::<Result<_>>()?;
    let (c, axes) = principal_axes(&tgt.positions);
    let mut all = Vec::new();
    for (name, t) in &starts {
        all.push((name.clone(), *t));
        for (j, a) in axes.iter().enumerate() {
            all.push((
                format!("{name}, turned 180° about principal axis {j}"),
                compose(&half_turn(c, *a), t),
            ));
        }
    }
    let tol = p.hull.as_ref().map_or(0.003, |h| h.seen_tolerance);
    let runs: Vec<(RegistrationResult, RegistrationResult, Option<f64>)> = all
        .par_iter()
        .map(|(_, t)| {
            let (fine, score) = two_stage(src, tgt, *t, v)?;
            let viol = views.map(|(v1, v2)| {
                let t = &fine.transformation;
                let a = free_space_violation(&src.positions, &src.normals, t, v1, tol);
                let b =
                    free_space_violation(&tgt.positions, &tgt.normals, &invert_rigid(t), v2, tol);
                0.5 * (a + b)
            });
            Ok((fine, score, viol))
        })
        .collect::<Result<_>>()?;
    let candidates: Vec<InterPassCandidate> = all
        .iter()
        .zip(&runs)
        .map(|((name, _), (_, sc, viol))| InterPassCandidate {
            origin: name.clone(),
            fitness: sc.fitness,
            violation: *viol,
        })
        .collect();
    let min_fit = p.inter_pass.min_fitness;
    let better = |a: &(RegistrationResult, RegistrationResult, Option<f64>),
                  b: &(RegistrationResult, RegistrationResult, Option<f64>)| {
        let (oka, okb) = (a.1.fitness >= min_fit, b.1.fitness >= min_fit);
        if oka != okb {
            return oka;
        }
        match (a.2, b.2) {
            (Some(x), Some(y)) if oka && x != y => x < y,
            _ => a.1.is_better_than(&b.1),
        }
    };
    let mut best = 0;
    for i in 1..runs.len() {
        if better(&runs[i], &runs[best]) {
            best = i;
        }
    }
    let (fine, score, viol) = runs.into_iter().nth(best).ok_or_else(|| {
        Error::InvalidParameter("RGB-D reconstruction: no inter-pass RANSAC try".into())
    })?;
    Ok((fine, score, viol, candidates))
}

/// What registration hands to the merge.
struct Registered {
    poses: Vec<Transform>,
    pairs: Vec<PairReport>,
    loop_error: Option<(f64, f64)>,
    object_frame: bool,
    /// The angle-free chain's check (pass index 0 until the caller sets it).
    turn_check: Option<TurnCheck>,
}

/// Merge and Poisson (steps 5 and 6).
fn finish(
    frames: &[&RgbdFrame],
    reg: Registered,
    p: &RgbdParams,
    progress: &mut dyn FnMut(&str),
    [t_frames, t_reg]: [f64; 2],
) -> Result<RgbdReconstruction> {
    progress("merge");
    let t2 = std::time::Instant::now();
    let merged = merge(frames, &reg.poses, p)?;
    let t_merge = t2.elapsed().as_secs_f64();

    let silhouettes: Option<Vec<&FrameSilhouette>> =
        frames.iter().map(|f| f.silhouette.as_ref()).collect();
    let t_hull = std::time::Instant::now();
    let (positions, normals, hull) = match (&p.hull, silhouettes) {
        (Some(fill), Some(sil)) => {
            progress("hull");
            let (hp, hn, report) = hull_fill(frames, &sil, &reg.poses, &merged, fill)?;
            let mut pos = merged.positions.clone();
            let mut nor = merged.normals.clone().unwrap_or_default();
            pos.extend(hp);
            nor.extend(hn);
            (Some(pos), Some(nor), Some(report))
        }
        _ => (None, None, None),
    };
    let t_hull = t_hull.elapsed().as_secs_f64();

    progress("poisson");
    let t3 = std::time::Instant::now();
    let rec = poisson_reconstruct(
        positions.as_deref().unwrap_or(&merged.positions),
        normals
            .as_deref()
            .unwrap_or(merged.normals.as_deref().unwrap_or(&[])),
        &p.poisson,
    )?;
    drop((positions, normals));
    let mesh = if p.largest_component {
        largest_component(rec.mesh)
    } else {
        rec.mesh
    };
    let t_poisson = t3.elapsed().as_secs_f64();
    Ok(RgbdReconstruction {
        mesh,
        merged,
        hull,
        poses: reg.poses,
        pairs: reg.pairs,
        loop_error: reg.loop_error,
        object_frame: reg.object_frame,
        inter_pass: Vec::new(),
        pass_frames: vec![frames.len()],
        turn_checks: Vec::new(),
        timings: [t_frames, t_reg, t_merge, t_hull, t_poisson],
    })
}

/// Per frame, the depth (camera z) of its cloud at every pixel of the silhouette's image
/// (NaN = no reading), by projecting the cloud's points back with K.
fn depth_image(cloud: &PointCloud, sil: &FrameSilhouette) -> Vec<f64> {
    let (w, h) = (sil.mask.width, sil.mask.height);
    let k = &sil.k;
    let mut d = vec![f64::NAN; w * h];
    for q in &cloud.positions {
        if !(q.iter().all(|v| v.is_finite()) && q[2] > 0.0) {
            continue;
        }
        let u = (k[0][0] * q[0] + k[0][1] * q[1]) / q[2] + k[0][2];
        let v = k[1][1] * q[1] / q[2] + k[1][2];
        let (ui, vi) = ((u + 0.5).floor(), (v + 0.5).floor());
        if ui < 0.0 || vi < 0.0 || ui >= w as f64 || vi >= h as f64 {
            continue;
        }
        let i = vi as usize * w + ui as usize;
        if d[i].is_nan() || q[2] < d[i] {
            d[i] = q[2];
        }
    }
    d
}

/// Positions and outward normals of the hull vertices no depth reading saw, and the report.
type HullSamples = (Vec<[f64; 3]>, Vec<[f64; 3]>, HullReport);

/// [`HullFill`]: the visual hull under the registered poses, and the hull vertices (with
/// outward normals) that no frame's depth saw.
fn hull_fill(
    frames: &[&RgbdFrame],
    sil: &[&FrameSilhouette],
    poses: &[Transform],
    merged: &PointCloud,
    fill: &HullFill,
) -> Result<HullSamples> {
    if !(fill.seen_tolerance.is_finite() && fill.seen_tolerance >= 0.0) {
        return Err(Error::InvalidParameter(format!(
            "RGB-D hull fill: seen_tolerance must be finite and >= 0, got {}",
            fill.seen_tolerance
        )));
    }
    // Object → camera k, and P_k = K·[R | t].
    let to_cam: Vec<Transform> = poses.iter().map(invert_rigid).collect();
    let cams: Vec<Projection> = sil
        .iter()
        .zip(&to_cam)
        .map(|(s, t)| {
            std::array::from_fn(|i| {
                std::array::from_fn(|j| (0..3).map(|m| s.k[i][m] * t[m][j]).sum())
            })
        })
        .collect();
    let masks: Vec<Mask> = sil.iter().map(|s| s.mask.clone()).collect();
    // The box: the merged cloud's bounds, padded by a quarter of its largest extent on every
    // side (the unseen cap lies beyond the seen points).
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for q in &merged.positions {
        for a in 0..3 {
            lo[a] = lo[a].min(q[a]);
            hi[a] = hi[a].max(q[a]);
        }
    }
    let pad = 0.25 * (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
    let hull = hull_level_set(
        &masks,
        &cams,
        &HullParams {
            resolution: fill.resolution,
            bbox: Some((lo.map(|x| x - pad), hi.map(|x| x + pad))),
        },
    )?;
    drop(masks);
    let normals = hull.area_weighted_normals();
    let depths: Vec<Vec<f64>> = frames
        .par_iter()
        .zip(sil)
        .map(|(f, s)| depth_image(&f.cloud, s))
        .collect();
    let tol = fill.seen_tolerance;
    let unseen: Vec<usize> = (0..hull.vertices.len())
        .into_par_iter()
        .filter(|&i| {
            let x = hull.vertices[i];
            !sil.iter().zip(&to_cam).zip(&depths).any(|((s, t), d)| {
                let c = transform_point(t, &x);
                if c[2] <= 0.0 {
                    return false;
                }
                let u = (s.k[0][0] * c[0] + s.k[0][1] * c[1]) / c[2] + s.k[0][2];
                let v = s.k[1][1] * c[1] / c[2] + s.k[1][2];
                let (ui, vi) = ((u + 0.5).floor(), (v + 0.5).floor());
                let (w, h) = (s.mask.width, s.mask.height);
                if ui < 0.0 || vi < 0.0 || ui >= w as f64 || vi >= h as f64 {
                    return false;
                }
                let z = d[vi as usize * w + ui as usize];
                z >= c[2] - tol
            })
        })
        .collect();
    let report = HullReport {
        hull_volume: hull.volume(),
        hull_vertices: hull.vertices.len(),
        added: unseen.len(),
    };
    Ok((
        unseen.iter().map(|&i| hull.vertices[i]).collect(),
        unseen.iter().map(|&i| normals[i]).collect(),
        report,
    ))
}

/// The connected component (by shared vertices) with the most faces, compacted.
fn largest_component(mesh: TriangleMesh) -> TriangleMesh {
    let nv = mesh.vertices.len();
    let mut parent: Vec<u32> = (0..nv as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            let up = parent[parent[x as usize] as usize];
            parent[x as usize] = up;
            x = up;
        }
        x
    }
    for f in &mesh.faces {
        let a = find(&mut parent, f[0]);
        for &v in &f[1..] {
            let b = find(&mut parent, v);
            if a != b {
                parent[b as usize] = a;
            }
        }
    }
    let mut count = vec![0usize; nv];
    let roots: Vec<u32> = mesh
        .faces
        .iter()
        .map(|f| {
            let r = find(&mut parent, f[0]);
            count[r as usize] += 1;
            r
        })
        .collect();
    let Some(best) = (0..nv).max_by_key(|&r| count[r]) else {
        return mesh;
    };
    if count[best] == mesh.faces.len() {
        return mesh;
    }
    let mut remap = vec![u32::MAX; nv];
    let mut vertices = Vec::new();
    let mut faces = Vec::with_capacity(count[best]);
    for (f, &r) in mesh.faces.iter().zip(&roots) {
        if r as usize == best {
            faces.push(f.map(|v| {
                if remap[v as usize] == u32::MAX {
                    remap[v as usize] = vertices.len() as u32;
                    vertices.push(mesh.vertices[v as usize]);
                }
                remap[v as usize]
            }));
        }
    }
    TriangleMesh {
        vertices,
        faces,
        vertex_normals: None,
        vertex_colors: None,
    }
}

/// Moving-least-squares projection (quadric): every point is moved onto the height field
/// w = a₀ + a₁u + a₂v + a₃u² + a₄uv + a₅v², fitted by weighted least squares, (1 − d²/r²)²,
/// to all its neighbours within `radius` (at most 400) in the frame of their PCA plane.
///
/// Why a quadric and a radius rather than a plane and k neighbours: the merged shell is as
/// thick as the depth noise (σ ≈ 1.2 mm at 0.35 m), and the k nearest neighbours of a point
/// lie mostly on its own side of the shell, so a k-NN plane keeps half the noise; a plane
/// through the centroid of a curved patch also sits inside the surface by about r²/(4R),
/// which the quadric removes.
fn denoise(cloud: &mut PointCloud, radius: f64) -> Result<()> {
    let index = NeighborIndex::new(&cloud.positions)?;
    let pts = &cloud.positions;
    let r2 = radius * radius;
    let moved = index.map_neighborhoods(
        pts,
        Search::Hybrid {
            radius,
            max_nn: 400,
        },
        |i, nb| mls_project(pts, i, nb, r2),
    )?;
    cloud.positions = moved;
    Ok(())
}

/// [`denoise`] for one point: its projection onto the weighted quadric of its neighbours
/// `nb` ((squared distance, index) pairs within √r2); the point itself when the fit is
/// degenerate (fewer than 10 neighbours or a singular system).
fn mls_project(pts: &[[f64; 3]], i: usize, nb: &[(f64, u32)], r2: f64) -> [f64; 3] {
    use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
    let q = pts[i];
    if nb.len() < 10 {
        return q;
    }
    let r = r2.sqrt();
    let weight = |d2: f64| {
        let t = 1.0 - d2 / r2;
        if t > 0.0 { t * t } else { 0.0 }
    };
    let mut wsum = 0.0;
    let mut c = [0.0; 3];
    for &(d2, j) in nb {
        let w = weight(d2);
        wsum += w;
        for a in 0..3 {
            c[a] += w * pts[j as usize][a];
        }
    }
    if wsum <= 0.0 {
        return q;
    }
    let c = Vector3::from(c.map(|x| x / wsum));
    let mut cov = Matrix3::<f64>::zeros();
    for &(d2, j) in nb {
        let d = Vector3::from(pts[j as usize]) - c;
        cov += weight(d2) * d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let n: Vector3<f64> = eig.eigenvectors.column(order[0]).into();
    let t1: Vector3<f64> = eig.eigenvectors.column(order[2]).into();
    let t2 = n.cross(&t1);
    let mut ata = Matrix6::<f64>::zeros();
    let mut atb = Vector6::<f64>::zeros();
    for &(d2, j) in nb {
        let d = Vector3::from(pts[j as usize]) - c;
        let (u, v, h) = (d.dot(&t1) / r, d.dot(&t2) / r, d.dot(&n));
        let row = Vector6::new(1.0, u, v, u * u, u * v, v * v);
        let w = weight(d2);
        ata += w * row * row.transpose();
        atb += w * h * row;
    }
    let Some(a) = ata.cholesky().map(|ch| ch.solve(&atb)) else {
        return q;
    };
    let d = Vector3::from(q) - c;
    let (u, v) = (d.dot(&t1) / r, d.dot(&t2) / r);
    let h = a[0] + a[1] * u + a[2] * v + a[3] * u * u + a[4] * u * v + a[5] * v * v;
    if !h.is_finite() || h.abs() > r {
        return q;
    }
    let p = c + (u * r) * t1 + (v * r) * t2 + h * n;
    [p[0], p[1], p[2]]
}

/// [`PoseMode::Axis`]: per consecutive pair (and the closing pair on a full turn), coarse
/// (3v) then fine (0.4v) point-to-plane ICP over the angle about the rig's axis, started from
/// the turntable guess. Each pair measures the angle increment ψ_t − ψ_s; on a full turn the
/// increments' excess over 360° is removed in equal parts. Pose k = R_z(−ψ_k)·W⁻¹, with
/// ψ_0 = θ_0, so the output frame is the object frame.
fn axis_poses(
    prepared: &[Prepared],
    w: &Transform,
    theta: &[f64],
    closing: bool,
    p: &RgbdParams,
) -> Result<Registered> {
    use crate::registration::{Axis, AxisIcpParams, axis_icp, rotate_vector};
    let n = prepared.len();
    let axis = Axis {
        point: transform_point(w, &[0.0; 3]),
        direction: rotate_vector(w, &[0.0, 0.0, 1.0]),
    };
    let mut jobs: Vec<(usize, usize)> = (1..n).map(|k| (k, k - 1)).collect();
    if closing {
        jobs.push((0, n - 1));
    }
    let v = p.voxel;
    let sigma = p.angle_sigma_deg.to_radians();
    let prior_weight = if sigma > 0.0 && sigma.is_finite() {
        (0.4 * v / sigma).powi(2)
    } else {
        0.0
    };
    let measured: Vec<(PairReport, f64)> = jobs
        .par_iter()
        .map(|&(s, t)| {
            let (src, tgt) = (&prepared[s], &prepared[t]);
            let run = |init: Transform, max_corr: f64| {
                axis_icp(
                    &src.positions,
                    &tgt.positions,
                    &tgt.normals,
                    &tgt.index,
                    &AxisIcpParams {
                        axis,
                        max_correspondence_distance: max_corr,
                        init,
                        max_iteration: 50,
                        angle_tolerance: 1e-7,
                        prior_weight,
                    },
                )
            };
            let prior = turntable_prior(w, theta[s], theta[t]);
            let coarse = run(prior, 3.0 * v)?;
            let fine = run(coarse.result.transformation, 0.4 * v)?;
            let score = evaluate_registration(
                &src.positions,
                &tgt.index,
                3.0 * v,
                &fine.result.transformation,
            )?;
            let delta = (theta[t] - theta[s]) + (coarse.angle + fine.angle).to_degrees();
            Ok((
                PairReport {
                    source: s,
                    target: t,
                    prior_fitness: Some(score.fitness),
                    ransac_fitness: None,
                    used_ransac: false,
                    transformation: fine.result.transformation,
                    fitness: fine.result.fitness,
                    inlier_rmse: fine.result.inlier_rmse,
                },
                delta,
            ))
        })
        .collect::<Result<_>>()?;
    // Increment from frame k−1 to frame k: ψ_k − ψ_{k−1} = −Δ(k → k−1).
    let mut inc: Vec<f64> = measured[..n - 1].iter().map(|(_, d)| -d).collect();
    let mut loop_error = None;
    if closing {
        let close = -measured[n - 1].1;
        let total: f64 = inc.iter().sum::<f64>() + close;
        let err = total - 360.0 * (total / 360.0).round();
        loop_error = Some((err.abs(), 0.0));
        let share = err / n as f64;
        for x in inc.iter_mut() {
            *x -= share;
        }
    }
    let mut psi = Vec::with_capacity(n);
    psi.push(theta[0]);
    for k in 1..n {
        psi.push(psi[k - 1] + inc[k - 1]);
    }
    let winv = invert_rigid(w);
    let poses = psi.iter().map(|&a| compose(&rot_z(-a), &winv)).collect();
    Ok(Registered {
        poses,
        pairs: measured.into_iter().map(|(r, _)| r).collect(),
        loop_error,
        object_frame: true,
        turn_check: None,
    })
}

/// Every frame's finite points in the output frame, each with the unit direction toward the
/// camera that saw it (in `normals`).
fn gather(frames: &[&RgbdFrame], poses: &[Transform]) -> PointCloud {
    type Part = (Vec<[f64; 3]>, Vec<[f64; 3]>);
    let parts: Vec<Part> = frames
        .par_iter()
        .zip(poses)
        .map(|(f, pose)| {
            let cam = transform_point(pose, &[0.0; 3]);
            let pts: Vec<[f64; 3]> = f
                .cloud
                .positions
                .iter()
                .filter(|q| q.iter().all(|v| v.is_finite()))
                .map(|q| transform_point(pose, q))
                .collect();
            let views = pts
                .iter()
                .map(|q| {
                    let d = [cam[0] - q[0], cam[1] - q[1], cam[2] - q[2]];
                    let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                    if l > 0.0 {
                        d.map(|x| x / l)
                    } else {
                        [0.0, 0.0, 1.0]
                    }
                })
                .collect();
            (pts, views)
        })
        .collect();
    let total: usize = parts.iter().map(|(a, _)| a.len()).sum();
    let mut positions = Vec::with_capacity(total);
    let mut views = Vec::with_capacity(total);
    for (a, b) in parts {
        positions.extend(a);
        views.extend(b);
    }
    let mut all = PointCloud::from_positions(positions);
    all.normals = Some(views);
    all
}

/// Frames → one oriented cloud in the output frame (step 5 of the module documentation).
fn merge(frames: &[&RgbdFrame], poses: &[Transform], p: &RgbdParams) -> Result<PointCloud> {
    let all = gather(frames, poses);
    let mut down = voxel_grid(&all, &VoxelGrid::new(p.merge_voxel))?;
    drop(all);
    if let Some(sor) = &p.outliers {
        let index = NeighborIndex::new(&down.positions)?;
        let kept = statistical_outlier_removal(&down, &index, sor)?.kept;
        down = down.select(&kept);
    }
    if down.len() < 4 {
        return Err(Error::Empty {
            path: PathBuf::from("RGB-D merge"),
            detail: format!("{} points left after filtering", down.len()),
        });
    }
    if let Some(r) = p.denoise_radius {
        denoise(&mut down, r)?;
    }
    let index = NeighborIndex::new(&down.positions)?;
    let views = down.normals.take().unwrap_or_default();
    let est = estimate_normals(
        &down,
        &index,
        &NormalParams {
            search: Search::Hybrid {
                radius: p.normal_radius,
                max_nn: 30,
            },
            orientation: Orientation::None,
            fill: NormalFill::Open3dCompat,
        },
    )?;
    down.normals = Some(agree_with_views(&est.normals, &views));
    down.curvature = Some(est.curvature);
    Ok(down)
}

/// A turntable scan read from disk: frames in order, the rig when known, and the truth when
/// the folder carries it.
#[derive(Debug, Clone)]
pub struct ScanDir {
    /// Frames in turntable order.
    pub frames: Vec<RgbdFrame>,
    /// The RGB-D camera's world-to-camera transform, when `turntable.json` gives it.
    pub world_to_camera: Option<Transform>,
    /// True volume (m³) from `turntable.json`, when present.
    pub true_volume: Option<f64>,
    /// The cloud files read, in order.
    pub files: Vec<PathBuf>,
    /// Why the frames carry no silhouettes, when they do not (no colour images listed, or one
    /// that could not be keyed): the hull fill is then off.
    pub silhouette_note: Option<String>,
    /// The second pass (fruit flipped, `rgbd_flipped` in `turntable.json`), when the scan has
    /// one: its frames (angles and clouds, with silhouettes when `frames` have them) and cloud
    /// files. Its placement is not read: the reconstruction registers it.
    pub flipped: Option<(Vec<RgbdFrame>, Vec<PathBuf>)>,
}

fn json_err(path: &Path, detail: String) -> Error {
    Error::Malformed {
        path: path.to_path_buf(),
        format: "turntable.json",
        detail,
    }
}

fn json_matrix(v: &serde_json::Value, path: &Path, what: &str) -> Result<Transform> {
    let mut t = [[0.0; 4]; 4];
    for (i, row) in t.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = v
                .get(i)
                .and_then(|r| r.get(j))
                .and_then(serde_json::Value::as_f64)
                .ok_or_else(|| json_err(path, format!("{what} is not a 4×4 matrix of numbers")))?;
        }
    }
    Ok(t)
}

/// Reads a `synth turntable` folder: `turntable.json` (rig, angles, truth) and the clouds it
/// lists under `rgbd/` and, for a second pass with the fruit flipped, under `rgbd_flipped/`
/// (its `truth_*` fields are not read). Without `turntable.json`, every `.ply`/`.pcd` in `DIR/rgbd/` (else in
/// `DIR`) is read in name order, with no angles.
///
/// Errors: a missing or unreadable folder or file, malformed JSON, no clouds.
pub fn read_scan_dir(dir: &Path) -> Result<ScanDir> {
    if !dir.is_dir() {
        return Err(Error::io(
            dir,
            std::io::Error::new(std::io::ErrorKind::NotFound, "not a directory"),
        ));
    }
    let json_path = dir.join("turntable.json");
    if json_path.is_file() {
        let text = std::fs::read_to_string(&json_path).map_err(|e| Error::io(&json_path, e))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| json_err(&json_path, format!("not JSON: {e}")))?;
        let rgbd = v.get("rgbd").ok_or_else(|| {
            json_err(
                &json_path,
                "no `rgbd` section (scanned with --no-rgbd?)".into(),
            )
        })?;
        let w2c = json_matrix(
            &rgbd["camera"]["world_to_camera"],
            &json_path,
            "rgbd.camera.world_to_camera",
        )?;
        let kmat = json_k(&rgbd["camera"]["k"]);
        let (frames, files, colors) = read_section(dir, &json_path, rgbd, "rgbd")?;
        // The second pass (fruit flipped), when the scan has one: only its angles and files
        // are read, never its truth_* fields.
        let mut flipped = match v.get("rgbd_flipped") {
            Some(sec) => {
                if let Some(w) = sec["camera"].get("world_to_camera") {
                    let w2 = json_matrix(w, &json_path, "rgbd_flipped.camera.world_to_camera")?;
                    if w2 != w2c {
                        return Err(json_err(
                            &json_path,
                            "rgbd_flipped.camera.world_to_camera differs from rgbd's (two rigs are not supported)".into(),
                        ));
                    }
                }
                Some(read_section(dir, &json_path, sec, "rgbd_flipped")?)
            }
            None => None,
        };
        let mut all_colors = colors;
        if let Some((_, _, c)) = &flipped {
            all_colors.extend(c.iter().cloned());
        }
        let n1 = frames.len();
        let mut all: Vec<RgbdFrame> = frames;
        if let Some((f, _, _)) = flipped.as_mut() {
            all.append(f);
        }
        let silhouette_note = match attach_silhouettes(&mut all, &all_colors, kmat) {
            Ok(()) => None,
            Err(note) => {
                for f in &mut all {
                    f.silhouette = None;
                }
                Some(note)
            }
        };
        let second = all.split_off(n1);
        let flipped = flipped.map(|(_, files, _)| (second, files));
        return Ok(ScanDir {
            frames: all,
            world_to_camera: Some(w2c),
            true_volume: v["true_volume_m3"].as_f64(),
            files,
            silhouette_note,
            flipped,
        });
    }
    let sub = dir.join("rgbd");
    let folder = if sub.is_dir() { sub } else { dir.to_path_buf() };
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&folder)
        .map_err(|e| Error::io(&folder, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| e.eq_ignore_ascii_case("ply") || e.eq_ignore_ascii_case("pcd"))
        })
        .collect();
    paths.sort();
    if paths.is_empty() {
        return Err(Error::Empty {
            path: folder,
            detail: "no turntable.json and no .ply/.pcd clouds".into(),
        });
    }
    let frames = paths
        .iter()
        .map(|p| {
            crate::io::read_cloud(p).map(|cloud| RgbdFrame {
                cloud,
                angle_deg: None,
                silhouette: None,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(ScanDir {
        frames,
        world_to_camera: None,
        true_volume: None,
        files: paths,
        silhouette_note: Some("no turntable.json (no camera matrix)".into()),
        flipped: None,
    })
}

/// The frames listed by one RGB-D section of `turntable.json` (`rgbd` or `rgbd_flipped`):
/// the clouds read, with their angles; the cloud files; the colour images, when listed.
type Section = (Vec<RgbdFrame>, Vec<PathBuf>, Vec<Option<PathBuf>>);

fn read_section(
    dir: &Path,
    json_path: &Path,
    sec: &serde_json::Value,
    name: &str,
) -> Result<Section> {
    let list = sec["frames"]
        .as_array()
        .ok_or_else(|| json_err(json_path, format!("{name}.frames is not a list")))?;
    let mut frames = Vec::with_capacity(list.len());
    let mut files = Vec::with_capacity(list.len());
    let mut colors = Vec::with_capacity(list.len());
    for (k, f) in list.iter().enumerate() {
        let listed = f["files"].as_array();
        colors.push(
            listed
                .and_then(|a| {
                    a.iter()
                        .filter_map(serde_json::Value::as_str)
                        .find(|s| s.contains("color") && s.ends_with(".png"))
                })
                .map(|s| dir.join(s)),
        );
        let cloud_name = listed
            .and_then(|a| {
                a.iter()
                    .filter_map(serde_json::Value::as_str)
                    .find(|s| s.ends_with(".ply") || s.ends_with(".pcd"))
            })
            .ok_or_else(|| json_err(json_path, format!("{name} frame {k} lists no cloud file")))?;
        let path = dir.join(cloud_name);
        let cloud = crate::io::read_cloud(&path)?;
        frames.push(RgbdFrame {
            cloud,
            angle_deg: f["angle_deg"].as_f64(),
            silhouette: None,
        });
        files.push(path);
    }
    if frames.is_empty() {
        return Err(Error::Empty {
            path: json_path.to_path_buf(),
            detail: format!("no RGB-D frames listed in `{name}`"),
        });
    }
    Ok((frames, files, colors))
}

/// The camera matrix K from `turntable.json`, if it is a 3×3 matrix of numbers.
fn json_k(v: &serde_json::Value) -> Option<[[f64; 3]; 3]> {
    let mut k = [[0.0; 3]; 3];
    for (i, row) in k.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = v.get(i)?.get(j)?.as_f64()?;
        }
    }
    Some(k)
}

/// Keys every frame's colour image into its silhouette (in parallel); on the first failure,
/// the reason (the frames then carry none).
fn attach_silhouettes(
    frames: &mut [RgbdFrame],
    colors: &[Option<PathBuf>],
    k: Option<[[f64; 3]; 3]>,
) -> std::result::Result<(), String> {
    let k = k.ok_or("turntable.json gives no rgbd.camera.k")?;
    let sil: Vec<FrameSilhouette> = colors
        .par_iter()
        .enumerate()
        .map(|(i, c)| {
            let c = c
                .as_ref()
                .ok_or_else(|| format!("RGB-D frame {i} lists no colour image"))?;
            let img = image::open(c)
                .map_err(|e| format!("{}: {e}", c.display()))?
                .to_rgb8();
            let (w, h) = (img.width() as usize, img.height() as usize);
            FrameSilhouette::from_color(img.as_raw(), w, h, k, &KeyParams::default())
                .map_err(|e| format!("{}: not keyed ({e})", c.display()))
        })
        .collect::<std::result::Result<_, String>>()?;
    for (f, s) in frames.iter_mut().zip(sil) {
        f.silhouette = Some(s);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_and_exp_rotation_round_trip() {
        let t = exp_rotation([0.1, -0.2, 0.3], [0.01, 0.02, -0.03]);
        let w = crate::registration::turn::rotation_vector(&t);
        assert!((w[0] - 0.1).abs() < 1e-12 && (w[1] + 0.2).abs() < 1e-12);
        let inv = invert_rigid(&t);
        let id = compose(&t, &inv);
        for i in 0..4 {
            for j in 0..4 {
                let want = f64::from(u8::from(i == j));
                assert!((id[i][j] - want).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn turntable_prior_is_a_rotation_about_the_camera_frame_axis() {
        // Camera 0.35 m from the axis: the axis point maps onto itself under the prior.
        let mut w2c = exp_rotation([0.3, 0.1, -0.2], [0.0, 0.0, 0.0]);
        w2c[2][3] = 0.35;
        let t = turntable_prior(&w2c, 10.0, 0.0);
        let a = transform_point(&w2c, &[0.0, 0.0, 0.05]);
        let b = transform_point(&t, &a);
        assert!((0..3).all(|i| (a[i] - b[i]).abs() < 1e-12));
        let ang = crate::registration::rotation_angle_deg(&t, &IDENTITY);
        assert!((ang - 10.0).abs() < 1e-9);
    }

    #[test]
    fn full_turn_is_detected() {
        let a: Vec<Option<f64>> = (0..36).map(|k| Some(10.0 * k as f64)).collect();
        assert!(closes_turn(&a));
        assert!(!closes_turn(&a[..30]));
        assert!(!closes_turn(&[Some(0.0), None, Some(20.0)]));
    }
}
