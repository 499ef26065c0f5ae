//! Descriptors: local ones for keypoints (geometric FPFH, colour, the 39-D Color-FPFH of
//! Tao & Zhou 2017, ALGORITHMS.md §5–6) and global ones per segment (VFH, ESF, §7).
//!
//! - [`fpfh`]: pair features, SPFH and FPFH, in the Open3D convention (blocks sum to 200,
//!   equal to `compute_fpfh_feature`) or the PCL one (blocks sum to 100).
//! - [`color`]: RGB → HSI (greys and black handled) and the colour of a keypoint, either its own
//!   or the mean over its neighbourhood.
//! - [`color_fpfh`]: the 39-D vector `[r, g, b, H, S, I, fpfh₀..₃₃]` per keypoint, and the
//!   segment-level aggregation choices (keypoint samples with a per-segment vote, or pooling).
//! - [`vfh`]: the 308-D Viewpoint Feature Histogram of a segment (PCL `VFHEstimation`).
//! - [`describe`]: the per-segment dispatch (`describe_segments`) that turns segments into
//!   classifier rows for any of the four descriptors.
//! - [`esf`]: the 640-D Ensemble of Shape Functions of a segment (PCL `ESFEstimation`, seeded).

pub mod color;
pub mod color_fpfh;
pub mod describe;
pub mod esf;
pub mod fpfh;
pub mod vfh;

pub use color::{ColorSupport, Hsi, rgb_to_hsi};
pub use color_fpfh::{
    COLOR_FPFH_DIM, ColorFpfhParams, ColorFpfhResult, SegmentAggregation, compute_color_fpfh,
};
pub use describe::{DescribeParams, Descriptor, SegmentFeatures, describe_segments};
pub use esf::{ESF_DIM, EsfParams, esf};
pub use fpfh::{FPFH_DIM, FpfhConvention, FpfhParams, FpfhResult, compute_fpfh};
pub use vfh::{VFH_DIM, VfhParams, vfh};
