//! The classification pipeline on top of every other module: a scene cloud is preprocessed,
//! segmented and described ([`segment_scene`] and `features::describe`), the segments of a
//! labelled dataset become training samples ([`samples`]), a classifier is tuned and trained on
//! them ([`train`]), and the result is a versioned model file ([`model`]) that classifies the
//! segments of new scans.
//!
//! [`PipelineParams`] is everything a model must remember about how its inputs were produced
//! (preprocessing, segmentation, descriptor, units): prediction reruns exactly the chain the
//! training data went through. Nothing below this module depends on it.

pub mod evaluate;
pub mod fruit_calibration;
pub mod fruit_fixed;
pub mod fruit_fragments;
pub mod fruit_points;
pub mod fruit_shape;
pub mod fruit_size;
pub mod fruit_support;
pub mod fruit_verifier;
pub mod fruits;
pub mod model;
mod params;
pub mod predict;
pub mod samples;
pub mod train;

use serde::{Deserialize, Serialize};
use std::borrow::Cow;

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::features::describe::DescribeParams;
use crate::filter::{
    PassThrough, PreprocessParams, PreprocessReport, StatisticalOutlier, VoxelGrid, preprocess,
};
use crate::normals::NormalParams;
use crate::search::NeighborIndex;
use crate::segment::{
    AbsorbParams, ColorRegionGrowingParams, ColorThresholdParams, EuclideanParams,
    RegionGrowingRgbParams, Segmentation, color_region_growing, color_threshold,
    euclidean_clusters, region_growing_rgb,
};

use params::{
    ColorRegionGrowingParamsDef, ColorThresholdParamsDef, EuclideanParamsDef, PreprocessParamsDef,
    RegionGrowingRgbParamsDef, opt_absorb,
};

/// The segmentation stage of the pipeline: one of the methods of [`crate::segment`] with its
/// parameters. The default is the seed-002 RGB region growing of ALGORITHMS.md §3.2 with the
/// Appendix A values except the minimum region size, 5 instead of 50: a leaf is 10–20 voxels,
/// and with 50 most of a canopy fell into no segment and was never classified (on the demo
/// scene 21,328 of 25,974 points). Smaller regions are classified too, and
/// [`CoverageParams`] gives the rest a class.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SegmentMethod {
    /// Seed 002 RGB region growing (§3.2).
    Rgb(#[serde(with = "ColorRegionGrowingParamsDef")] ColorRegionGrowingParams),
    /// PCL RegionGrowingRGB (§3.1).
    PclRgb(#[serde(with = "RegionGrowingRgbParamsDef")] RegionGrowingRgbParams),
    /// R−G thresholding (§3.3); the fruit points are split into Euclidean clusters (§3.4) and
    /// every other point is left unsegmented.
    RgOtsu {
        /// The threshold.
        #[serde(with = "ColorThresholdParamsDef")]
        threshold: ColorThresholdParams,
        /// How the fruit points are clustered.
        #[serde(with = "EuclideanParamsDef")]
        clusters: EuclideanParams,
    },
    /// Euclidean cluster extraction of the whole cloud (§3.4).
    Euclidean(#[serde(with = "EuclideanParamsDef")] EuclideanParams),
}

impl Default for SegmentMethod {
    fn default() -> Self {
        SegmentMethod::Rgb(ColorRegionGrowingParams {
            min_size: 5,
            ..ColorRegionGrowingParams::default()
        })
    }
}

impl SegmentMethod {
    /// Short name, as on the command line (`rgb`, `pcl-rgb`, `rg-otsu`, `euclidean`).
    pub fn name(&self) -> &'static str {
        match self {
            SegmentMethod::Rgb(_) => "rgb",
            SegmentMethod::PclRgb(_) => "pcl-rgb",
            SegmentMethod::RgOtsu { .. } => "rg-otsu",
            SegmentMethod::Euclidean(_) => "euclidean",
        }
    }

    /// Segments `cloud`, whose neighbour index `index` the caller built once.
    pub fn run(&self, cloud: &PointCloud, index: &NeighborIndex) -> Result<Segmentation> {
        match self {
            SegmentMethod::Rgb(p) => color_region_growing(cloud, index, p),
            SegmentMethod::PclRgb(p) => Ok(region_growing_rgb(cloud, index, p)?.segmentation),
            SegmentMethod::RgOtsu {
                threshold,
                clusters,
            } => {
                let r = color_threshold(cloud, threshold)?;
                euclidean_clusters(cloud, index, Some(&r.fruit), clusters)
            }
            SegmentMethod::Euclidean(p) => euclidean_clusters(cloud, index, None, p),
        }
    }
}

/// Length unit of an input cloud's coordinates. The pipeline works in metres; a cloud in
/// millimetres is scaled by 0.001 before anything else.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Units {
    /// Decide per cloud with [`Units::detect`].
    #[default]
    Auto,
    /// Metres.
    Metres,
    /// Millimetres.
    Millimetres,
}

impl Units {
    /// Guesses the unit of a cloud: millimetres when the median distance of its points from the
    /// origin (the sensor, for a scan in the sensor frame) exceeds 20, or, for a cloud far from
    /// its origin, when its largest bounding-box extent exceeds 50. A tree scanned in metres
    /// lies within a few metres of the sensor and spans a few metres; in millimetres both
    /// figures are a thousand times larger.
    pub fn detect(cloud: &PointCloud) -> Units {
        let mut r: Vec<f64> = cloud
            .positions
            .iter()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt())
            .collect();
        if r.is_empty() {
            return Units::Metres;
        }
        let mid = r.len() / 2;
        let median = *r.select_nth_unstable_by(mid, f64::total_cmp).1;
        let extent = cloud.bounds().map_or(0.0, |(lo, hi)| {
            (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max)
        });
        if median > 20.0 || extent > 50.0 {
            Units::Millimetres
        } else {
            Units::Metres
        }
    }

    /// The unit `self` stands for on `cloud` (resolves [`Units::Auto`]).
    pub fn resolve(self, cloud: &PointCloud) -> Units {
        match self {
            Units::Auto => Units::detect(cloud),
            u => u,
        }
    }

    /// `cloud` in metres: borrowed when it already is, scaled by 0.001 when in millimetres.
    pub fn to_metres(self, cloud: &PointCloud) -> Cow<'_, PointCloud> {
        match self.resolve(cloud) {
            Units::Millimetres => {
                let mut c = cloud.clone();
                for p in &mut c.positions {
                    for v in p.iter_mut() {
                        *v *= 1e-3;
                    }
                }
                if let Some(vp) = &mut c.viewpoint {
                    for v in vp.iter_mut() {
                        *v *= 1e-3;
                    }
                }
                Cow::Owned(c)
            }
            _ => Cow::Borrowed(cloud),
        }
    }
}

/// Everything that turns a raw scene cloud into described segments. A model stores the values
/// it was trained with, and prediction reuses them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PipelineParams {
    /// Pre-processing chain (depth → SOR → voxel → normals).
    #[serde(with = "PreprocessParamsDef")]
    pub preprocess: PreprocessParams,
    /// Segmentation method.
    pub segment: SegmentMethod,
    /// Keypoints and descriptor per segment.
    pub describe: DescribeParams,
    /// Unit of the input coordinates.
    pub units: Units,
    /// How prediction labels the points the segmentation left out. A model file without this
    /// field (written before it existed) gets the current default.
    #[serde(default)]
    pub coverage: CoverageParams,
}

/// How the points that no segment holds after segmentation get a class at prediction.
///
/// Region growing keeps only colour-pure regions of at least its minimum size; on a canopy most
/// leaves are smaller than that, so without this step most of a scan would stay unlabelled.
/// With `absorb` set, every classified segment then takes in the unassigned points nearest to
/// it along the surface ([`crate::segment::absorb`]), so they inherit its class; the
/// segments are described and classified *before* they grow, exactly as region growing cut
/// them. Training on ground-truth segments never uses this.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CoverageParams {
    /// Geodesic absorption into the nearest segment; `None` labels those points `other`.
    #[serde(with = "opt_absorb")]
    pub absorb: Option<AbsorbParams>,
}

impl Default for CoverageParams {
    /// Absorption with [`AbsorbParams::default`].
    fn default() -> Self {
        CoverageParams {
            absorb: Some(AbsorbParams::default()),
        }
    }
}

impl Default for PipelineParams {
    /// Appendix A: depth [0.5, 2.0] m, SOR (30, 1.0), 5 mm voxels, normals Hybrid(0.015, 30),
    /// seed-002 RGB region growing ([`SegmentMethod::default`]), the default descriptor, units
    /// detected, unsegmented points absorbed ([`CoverageParams::default`]).
    fn default() -> Self {
        PipelineParams {
            preprocess: default_preprocess(),
            segment: SegmentMethod::default(),
            describe: DescribeParams::default(),
            units: Units::Auto,
            coverage: CoverageParams::default(),
        }
    }
}

/// The project's default pre-processing chain (ALGORITHMS.md Appendix A), as `pomona demo` runs
/// it.
pub fn default_preprocess() -> PreprocessParams {
    PreprocessParams {
        depth: Some(PassThrough::default()),
        sor: Some(StatisticalOutlier::default()),
        voxel: Some(VoxelGrid::default()),
        normals: Some(NormalParams::default()),
    }
}

/// A preprocessed scene and its segments.
#[derive(Debug, Clone)]
pub struct SegmentedScene {
    /// The preprocessed cloud, in metres, with normals (labels and instances carried along by
    /// majority vote when the input had them).
    pub cloud: PointCloud,
    /// Point indices (into `cloud`) of each segment, ascending.
    pub segments: Vec<Vec<usize>>,
    /// The unit the input was read in (after detection).
    pub units: Units,
    /// What each pre-processing stage did.
    pub report: PreprocessReport,
}

/// Preprocesses a scene cloud (converted to metres first) with the pipeline's chain.
pub fn preprocess_scene(
    cloud: &PointCloud,
    params: &PipelineParams,
) -> Result<(PointCloud, Units, PreprocessReport)> {
    if cloud.is_empty() {
        return Err(Error::InvalidInput("the scene cloud has no points".into()));
    }
    let units = params.units.resolve(cloud);
    let metric = units.to_metres(cloud);
    let (out, report) = preprocess(&metric, &params.preprocess)?;
    Ok((out, units, report))
}

/// As [`preprocess_scene`], and also the neighbour index of the preprocessed cloud: the normals
/// are estimated over that index, and the caller reuses it for segmentation, absorption and
/// mapping labels back, so one k-d tree serves every stage after the voxel grid.
pub fn preprocess_scene_indexed(
    cloud: &PointCloud,
    params: &PipelineParams,
) -> Result<(PointCloud, NeighborIndex, Units, PreprocessReport)> {
    if cloud.is_empty() {
        return Err(Error::InvalidInput("the scene cloud has no points".into()));
    }
    let units = params.units.resolve(cloud);
    let metric = units.to_metres(cloud);
    let chain = PreprocessParams {
        normals: None,
        ..params.preprocess
    };
    let (mut out, mut report) = preprocess(&metric, &chain)?;
    let t = std::time::Instant::now();
    let index = NeighborIndex::from_cloud(&out)?;
    if let Some(np) = &params.preprocess.normals {
        report
            .stages
            .push(crate::filter::normals_stage(&mut out, &index, np, t)?);
    }
    Ok((out, index, units, report))
}

/// Preprocess a scene cloud and segment it: the preprocessed cloud (with normals) and its
/// segments (indices into it). The neighbour index of the preprocessed cloud is built once here.
pub fn segment_scene(cloud: &PointCloud, params: &PipelineParams) -> Result<SegmentedScene> {
    let (out, index, units, report) = preprocess_scene_indexed(cloud, params)?;
    let seg = params.segment.run(&out, &index)?;
    Ok(SegmentedScene {
        cloud: out,
        segments: seg.clusters,
        units,
        report,
    })
}
