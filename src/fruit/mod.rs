//! Fruit location: spheres fitted to the apple-coloured points (ALGORITHMS.md §10).
//!
//! - [`sphere`]: the sphere model, its 4-point minimal solve, the residual |‖p − c‖ − r|, the
//!   algebraic (Kåsa) and geometric (Levenberg–Marquardt) least-squares fits.
//! - [`ransac`]: the RANSAC loop (PCL `RandomSampleConsensus` semantics, our own seeded
//!   ChaCha8 stream), adaptive iteration count from the confidence, radius bounds, refinement.
//! - [`multi`]: several fruits per cluster (touching apples) by iterative extraction, and
//!   merging of fruits split across clusters.
//! - [`locate`]: fruit points → clusters → fruits with a noise-adaptive refit, visible fraction
//!   and blocked flag, in two stages that can be run apart: the search
//!   ([`locate::find_candidates`]) and the refinement under the sensor's noise model
//!   ([`locate::refine_candidates`], which a second pass with another size prior reuses the
//!   search for); [`visibility`] estimates how much of a fruit's silhouette was seen;
//!   [`axis_cue`] finds the wood a fruit hangs from, a cue for its axis; [`template`] fits a
//!   cultivar's shape (stalk cavity, calyx basin, taper) on a cued axis; [`streak_axis`]
//!   estimates the axis from a fruit's meridian streaks. Neither is used by default: both were
//!   measured and did not lower the error (README "Known shortcomings"). [`shape_fit`] fits
//!   the generator's apple surface with its axis searched from several starts about gravity
//!   (lower error with a size prior, but about 100 ms per fruit; off by default).
//!   [`whole_fruit`] estimates the whole fruit's best-fit sphere radius from a side view by
//!   revolving its horizontal bands about gravity's axis (the YCB check's radius, not the
//!   orchard's caliper radius; the pipeline reports it only when asked).
//!
//! Units are metres; the inlier threshold is a distance, never squared.

pub mod axis_cue;
pub mod bound;
pub mod evaluate;
pub mod locate;
pub mod multi;
pub mod ransac;
pub mod ray_fit;
pub mod shape_bound;
pub mod shape_fit;
pub mod sphere;
pub mod streak_axis;
pub mod template;
pub mod visibility;
pub mod whole_fruit;

pub use axis_cue::{WoodCueParams, WoodIndex};
pub use evaluate::{AppleMatch, match_spheres};
pub use locate::{
    FruitCandidate, LocateParams, LocatedFruit, RefinedFruit, SizePrior, cluster_points,
    color_fruit_points, find_candidates, locate_fruits, locate_fruits_with_sight,
    refine_candidates, refine_candidates_from,
};
pub use multi::{
    AcceptSphere, FruitSphere, MultiSphereParams, MultiSphereResult, extract_spheres,
    extract_spheres_with,
};
pub use ransac::{
    RansacParams, Score, SphereFit, inliers_of, iterations_for, ransac_sphere, ransac_sphere_subset,
};
pub use ray_fit::{
    FitCounts, RayFit, RayNoiseParams, Spheroid, SpheroidParams, fit_counts, fit_ray_weighted,
    fit_spheroid_ray_weighted, fit_spheroid_ray_weighted_from, spheroid_cost,
};
pub use shape_fit::{
    ShapeFit, ShapeFitParams, ShapeFitReport, ShapeFree, ShapeResidual, fit_shape_search,
    refit_located,
};
pub use sphere::{GeometricFit, LmParams, Sphere, fit_algebraic, fit_geometric, sphere_from_four};
pub use template::{FruitShape, TemplateFit, TemplateParams, fit_template_ray_weighted};
pub use visibility::{SeeThroughParams, SightIndex, VisibilityParams, visible_fraction};
