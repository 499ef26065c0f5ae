//! Synthetic orchard scans with exact ground truth (issue 3): a procedurally grown apple tree,
//! ray-cast by a Kinect v2 model, labelled per point (class and instance) and per apple (centre,
//! radius, visible fraction).
//!
//! - [`tree`] grows the tree ([`leaf`] and [`apple`] make its leaves and fruit),
//! - [`scene`] triangulates it with the ground and a trellis post,
//! - [`raycast`] is the generic BVH ray caster (reusable by the turntable renderer),
//! - [`kinect`] is the sensor model, [`orchard`] ties a scene together with its ground truth,
//! - [`image`] makes the pictures, [`output`] writes a scene directory, [`dataset`] many scenes.
//!
//! Everything is deterministic in the seeds (ChaCha8, per-row / per-tree sub-seeds; parallel
//! loops never reduce floats across threads), so the same seed gives byte-identical files.

pub mod apple;
pub mod dataset;
pub mod image;
pub mod kinect;
pub mod leaf;
pub mod orchard;
pub mod output;
pub mod raycast;
pub mod scene;
pub mod tree;
// Turntable scans (issue 3 item 5; helper H5's files).
pub mod turntable;
pub mod turntable_io;
pub mod vecmath;

pub use dataset::{DatasetParams, Manifest, write_dataset};
pub use orchard::{OrchardParams, OrchardScene, SceneTruth, generate};
pub use output::write_scene;
