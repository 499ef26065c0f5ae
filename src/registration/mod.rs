//! Pairwise rigid registration with Open3D's semantics (ALGORITHMS.md §11).
//!
//! - [`evaluate`]: `evaluate_registration` — the nearest target point of every transformed
//!   source point within a threshold, fitness and inlier RMSE;
//! - [`icp`]: `registration_icp`, point-to-point (Umeyama without scale) and point-to-plane
//!   (Gauss–Newton, R = Rz·Ry·Rx, T ← ΔT·T);
//! - [`correspondence`]: nearest-feature matches with the mutual filter;
//! - [`ransac`]: `registration_ransac_based_on_feature_matching` with the edge-length, distance
//!   and normal checkers, seeded (ChaCha8) and deterministic although parallel;
//! - [`refine`]: ICP restarts around the result, keeping the best fixpoint (Open3D's rule);
//! - [`axis_icp`]: point-to-plane ICP over the one angle about a known (turntable) axis;
//! - [`colored_icp`]: Open3D `registration_colored_icp` (point-to-plane plus a photometric
//!   term on the intensity gradients), which sees a turn the geometry of a fruit cannot;
//! - [`turn`]: the turntable axis and step from registered pairs, and the check that the pairs
//!   are one turn's equal steps.
//!
//! Transforms are row-major 4×4 matrices ([`Transform`]) mapping source coordinates into the
//! target frame.

pub mod axis_icp;
pub mod colored_icp;
pub mod correspondence;
pub mod evaluate;
pub mod icp;
pub mod ransac;
pub mod refine;
pub mod turn;

pub use axis_icp::{Axis, AxisIcpParams, AxisIcpResult, axis_icp};
pub use colored_icp::{
    ColoredIcpParams, ColoredPair, ColoredTarget, color_gradients, intensities,
    registration_colored_icp, registration_colored_icp_joint,
};
pub use correspondence::{CorrespondenceParams, correspondences_from_features};
pub use evaluate::evaluate_registration;
pub use icp::{IcpCriteria, IcpEstimation, IcpParams, registration_icp};
pub use ransac::{
    Checker, RansacCriteria, RansacInput, RansacParams,
    registration_ransac_based_on_correspondence, registration_ransac_based_on_feature_matching,
};
pub use refine::{RefineParams, refine_icp};
pub use turn::{TurnConsistency, TurnTolerance, turn_consistency};

/// A rigid transform as a row-major homogeneous 4×4 matrix (last row 0 0 0 1).
pub type Transform = [[f64; 4]; 4];

/// The identity transform.
pub const IDENTITY: Transform = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

/// Outcome of a registration or of an evaluation (Open3D `RegistrationResult`).
#[derive(Debug, Clone, PartialEq)]
pub struct RegistrationResult {
    /// The estimated (or evaluated) source → target transform.
    pub transformation: Transform,
    /// #correspondences / #source points.
    pub fitness: f64,
    /// sqrt(Σ d² / #correspondences) over the correspondences (point-to-point), 0 if none.
    pub inlier_rmse: f64,
    /// (source row, target row) pairs, in source order.
    pub correspondences: Vec<(usize, usize)>,
}

impl Default for RegistrationResult {
    /// Identity, no correspondences, fitness and rmse 0 (Open3D's empty result).
    fn default() -> Self {
        RegistrationResult {
            transformation: IDENTITY,
            fitness: 0.0,
            inlier_rmse: 0.0,
            correspondences: Vec::new(),
        }
    }
}

impl RegistrationResult {
    /// Open3D `IsBetterRANSACThan`: higher fitness, or equal fitness and lower rmse.
    pub fn is_better_than(&self, other: &RegistrationResult) -> bool {
        self.fitness > other.fitness
            || (self.fitness == other.fitness && self.inlier_rmse < other.inlier_rmse)
    }
}

/// T·p for a point, evaluated as ((T₀·x + T₁·y) + T₂·z) + t (Eigen's order, no FMA).
#[inline]
pub fn transform_point(t: &Transform, p: &[f64; 3]) -> [f64; 3] {
    let row = |r: &[f64; 4]| ((r[0] * p[0] + r[1] * p[1]) + r[2] * p[2]) + r[3];
    [row(&t[0]), row(&t[1]), row(&t[2])]
}

/// R·n for a direction (the rotation part only).
#[inline]
pub fn rotate_vector(t: &Transform, n: &[f64; 3]) -> [f64; 3] {
    let row = |r: &[f64; 4]| (r[0] * n[0] + r[1] * n[1]) + r[2] * n[2];
    [row(&t[0]), row(&t[1]), row(&t[2])]
}

/// The product a·b of two homogeneous transforms.
pub fn compose(a: &Transform, b: &Transform) -> Transform {
    let mut out = [[0.0; 4]; 4];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

/// Checks that every entry of a transform is finite.
pub(crate) fn check_transform(t: &Transform, what: &str) -> crate::Result<()> {
    if t.iter().flatten().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(crate::Error::InvalidParameter(format!(
            "{what}: the transform has non-finite entries"
        )))
    }
}

/// Rotation angle between two transforms' rotations, in degrees (acos((tr(RaᵀRb) − 1)/2)).
pub fn rotation_angle_deg(a: &Transform, b: &Transform) -> f64 {
    let mut tr = 0.0;
    for i in 0..3 {
        for k in 0..3 {
            tr += a[k][i] * b[k][i];
        }
    }
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}
