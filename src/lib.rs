//! # Pomona
//!
//! Coloured 3D scans of fruit trees in, decisions a harvesting robot can act on out; scans of
//! harvested fruit in, meshes a CNC peeler can follow out.
//!
//! The modules follow the pipeline, and data flows one way through them:
//! [`io`] → [`cloud`] → [`filter`] → [`normals`] → (segment → keypoints → features → classify →
//! fruit → report). [`search`] is the neighbour index every stage shares; [`synth`] builds the
//! synthetic orchard and turntable scans with exact ground truth.
//!
//! Conventions: metres, f64 everywhere, colours in [0, 1], radii never squared in a public API
//! (the neighbour index squares them internally), every random routine takes an explicit seed.
#![warn(missing_docs)]
// Numeric kernels (the LIBSVM SMO port, covariance accumulation, voxel neighbourhoods) index
// several arrays with one loop variable; iterator rewrites would obscure the formulas they follow.
#![allow(clippy::needless_range_loop)]

pub mod atomic;
pub mod class;
pub mod classify;
pub mod cloud;
pub mod error;
pub mod features;
pub mod filter;
pub mod fruit;
pub mod io;
pub mod keypoints;
pub mod mesh;
pub mod metrics;
pub mod normals;
pub mod pipeline;
pub mod reconstruct;
pub mod registration;
pub mod report;
pub mod search;
pub mod segment;
pub mod synth;
pub mod vec3;

pub use class::Class;
pub use cloud::PointCloud;
pub use error::{Error, Result};
pub use mesh::TriangleMesh;
