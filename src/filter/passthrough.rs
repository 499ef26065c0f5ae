//! Pass-through (depth) filter, ALGORITHMS.md §1.1 (PCL `PassThrough` semantics).
//!
//! Keeps the points whose chosen field lies in `[lo, hi]`, both ends inclusive; with `negative`
//! the complement is kept. Non-finite points are always dropped, whichever way the test goes.

use crate::cloud::PointCloud;
use crate::error::{Error, Result};

/// The scalar a pass-through filter tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PassField {
    /// The x coordinate.
    X,
    /// The y coordinate.
    Y,
    /// The z coordinate (depth in a camera frame).
    #[default]
    Z,
    /// Distance from the origin, ‖p‖.
    Range,
}

/// Parameters of [`pass_through`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassThrough {
    /// Field tested.
    pub field: PassField,
    /// Lower limit (inclusive).
    pub lo: f64,
    /// Upper limit (inclusive).
    pub hi: f64,
    /// Keep the points outside `[lo, hi]` instead.
    pub negative: bool,
}

impl Default for PassThrough {
    /// z ∈ [0.5, 2.0] m: the Kinect v2 depth band of seed 002 (Appendix A).
    fn default() -> Self {
        PassThrough {
            field: PassField::Z,
            lo: 0.5,
            hi: 2.0,
            negative: false,
        }
    }
}

/// Indices (ascending) of the points that pass. Errors when `lo > hi` or a limit is NaN.
pub fn pass_through(cloud: &PointCloud, params: &PassThrough) -> Result<Vec<usize>> {
    let PassThrough {
        field,
        lo,
        hi,
        negative,
    } = *params;
    if lo.is_nan() || hi.is_nan() || lo > hi {
        return Err(Error::InvalidParameter(format!(
            "pass-through limits must satisfy lo <= hi, got [{lo}, {hi}]"
        )));
    }
    Ok(cloud
        .positions
        .iter()
        .enumerate()
        .filter(|(_, p)| {
            if !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()) {
                return false;
            }
            let v = match field {
                PassField::X => p[0],
                PassField::Y => p[1],
                PassField::Z => p[2],
                PassField::Range => (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt(),
            };
            (lo <= v && v <= hi) != negative
        })
        .map(|(i, _)| i)
        .collect())
}
