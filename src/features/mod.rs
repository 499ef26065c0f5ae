//! Local descriptors for keypoints: geometric FPFH, colour (RGB, HSI) and the 39-D Color-FPFH
//! of Tao & Zhou 2017 (ALGORITHMS.md §5–6).
//!
//! - [`fpfh`]: pair features, SPFH and FPFH, in the Open3D convention (blocks sum to 200,
//!   equal to `compute_fpfh_feature`) or the PCL one (blocks sum to 100).
//! - [`color`]: RGB → HSI (greys and black handled) and the colour of a keypoint, either its own
//!   or the mean over its neighbourhood.
//! - [`color_fpfh`]: the 39-D vector `[r, g, b, H, S, I, fpfh₀..₃₃]` per keypoint, and the
//!   segment-level aggregation choices (keypoint samples with a per-segment vote, or pooling).

pub mod color;
pub mod color_fpfh;
pub mod fpfh;

pub use color::{ColorSupport, Hsi, rgb_to_hsi};
pub use color_fpfh::{
    COLOR_FPFH_DIM, ColorFpfhParams, ColorFpfhResult, SegmentAggregation, compute_color_fpfh,
};
pub use fpfh::{FPFH_DIM, FpfhConvention, FpfhParams, FpfhResult, compute_fpfh};
