//! Turntable reconstruction (issue 8): photographs or depth frames of a fruit turning on a
//! turntable → a closed triangle mesh, and the metrics that judge it.
//!
//! - [`silhouette`]: chroma-key masks and 3×3-kernel contours (§12.3 steps 1–2).
//! - [`edge_sections`]: axis, (r, θ, z) sections, Cartesian vertices, direct meshing (§12.3).
//! - [`visual_hull`]: calibrated voxel carving with 3×4 matrices, marching tetrahedra.
//! - [`metrics`]: volume, area, watertightness, Chamfer and Hausdorff distances (§12.4).
//! - [`poisson`]: screened Poisson surface from oriented points (§12.1).
//! - [`marching_cubes`]: table-free, watertight iso-surface extraction on a dense grid.
//! - [`render`]: a small shaded picture of a mesh.
//! - [`input`]: image folders, `turntable.json` cameras, OpenCV matrix files.
//! - [`silhouettes_to_mesh`]: the whole silhouette path in one call.

pub mod edge_sections;
pub mod input;
pub mod marching_cubes;
pub mod metrics;
pub mod poisson;
pub mod render;
pub mod rgbd;
pub mod silhouette;
pub mod visual_hull;

pub use poisson::{PoissonParams, PoissonResult, poisson_reconstruct};

use crate::error::Result;
use crate::mesh::TriangleMesh;
use rayon::prelude::*;

/// Parameters of the silhouette path.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SilhouetteParams {
    /// Chroma key.
    pub key: silhouette::KeyParams,
    /// Sections and meshing.
    pub sections: edge_sections::SectionParams,
}

/// The silhouette path's output.
#[derive(Debug, Clone)]
pub struct SilhouetteReconstruction {
    /// The closed mesh.
    pub mesh: TriangleMesh,
    /// The masks, one per image.
    pub masks: Vec<silhouette::Mask>,
    /// Background hue estimated per image, degrees.
    pub hues: Vec<f64>,
    /// Axis row, tilt and turning direction found.
    pub sections: edge_sections::SectionResult,
}

/// Images (8-bit RGB, all `width × height`) → masks → edge sections → closed mesh.
pub fn silhouettes_to_mesh(
    images: &[&[u8]],
    width: usize,
    height: usize,
    p: &SilhouetteParams,
) -> Result<SilhouetteReconstruction> {
    let keyed: Vec<silhouette::Silhouette> = images
        .par_iter()
        .map(|img| silhouette::key_image(img, width, height, &p.key))
        .collect::<Result<_>>()?;
    let hues = keyed.iter().map(|s| s.hue_deg).collect();
    let masks: Vec<silhouette::Mask> = keyed.into_iter().map(|s| s.mask).collect();
    let mut sections = edge_sections::reconstruct_edge_sections(&masks, &p.sections)?;
    let mesh = std::mem::take(&mut sections.mesh);
    Ok(SilhouetteReconstruction {
        mesh,
        masks,
        hues,
        sections,
    })
}
