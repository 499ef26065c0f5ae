//! Serde mirrors of the parameter types of the lower modules, so that a model file can record
//! the whole pipeline configuration it was trained with.
//!
//! The lower modules (filter, normals, search, segment) keep their parameter types free of
//! serialisation concerns; these `#[serde(remote = …)]` definitions describe the same public
//! fields, and the compiler checks that they stay in step with the originals.

use serde::{Deserialize, Serialize};

use crate::filter::{
    OutlierConvention, PassField, PassThrough, PreprocessParams, StatisticalOutlier, VoxelAnchor,
    VoxelColor, VoxelGrid,
};
use crate::normals::{NormalFill, NormalParams, Orientation};
use crate::search::Search;
use crate::segment::{
    AbsorbParams, ColorCompare, ColorRegionGrowingParams, ColorThresholdParams, EuclideanParams,
    RegionGrowingRgbParams, RgMeasure, SmallRegionPolicy, ThresholdMode,
};

#[derive(Serialize, Deserialize)]
#[serde(remote = "PassField", rename_all = "snake_case")]
enum PassFieldDef {
    X,
    Y,
    Z,
    Range,
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "PassThrough")]
struct PassThroughDef {
    #[serde(with = "PassFieldDef")]
    field: PassField,
    lo: f64,
    hi: f64,
    negative: bool,
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "OutlierConvention", rename_all = "snake_case")]
enum OutlierConventionDef {
    Pcl,
    Open3d,
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "StatisticalOutlier")]
struct StatisticalOutlierDef {
    k: usize,
    std_mul: f64,
    #[serde(with = "OutlierConventionDef")]
    convention: OutlierConvention,
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "VoxelAnchor", rename_all = "snake_case")]
enum VoxelAnchorDef {
    Origin,
    MinBoundMinusHalfLeaf,
    Custom([f64; 3]),
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "VoxelColor", rename_all = "snake_case")]
enum VoxelColorDef {
    Float,
    TruncU8,
    RoundU8,
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "VoxelGrid")]
struct VoxelGridDef {
    leaf: [f64; 3],
    #[serde(with = "VoxelAnchorDef")]
    anchor: VoxelAnchor,
    min_points: usize,
    #[serde(with = "VoxelColorDef")]
    color: VoxelColor,
    renormalize_normals: bool,
}

/// Serde form of [`Search`] (also used for descriptor neighbourhoods).
#[derive(Serialize, Deserialize)]
#[serde(remote = "Search", rename_all = "snake_case")]
pub(crate) enum SearchDef {
    Knn(usize),
    Radius(f64),
    Hybrid { radius: f64, max_nn: usize },
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "Orientation", rename_all = "snake_case")]
enum OrientationDef {
    None,
    TowardViewpoint([f64; 3]),
    TowardCloudViewpoint,
    AlignWith([f64; 3]),
    TowardCamera([f64; 3]),
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "NormalFill", rename_all = "snake_case")]
enum NormalFillDef {
    Nan,
    Open3dCompat,
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "NormalParams")]
struct NormalParamsDef {
    #[serde(with = "SearchDef")]
    search: Search,
    #[serde(with = "OrientationDef")]
    orientation: Orientation,
    #[serde(with = "NormalFillDef")]
    fill: NormalFill,
}

/// `Option<T>` through a remote definition: a module usable as `#[serde(with = "…")]`.
macro_rules! option_with {
    ($module:ident, $ty:ty, $def:literal) => {
        pub(crate) mod $module {
            use super::*;
            use serde::{Deserializer, Serializer};

            #[derive(Serialize, Deserialize)]
            struct Wrap(#[serde(with = $def)] $ty);

            pub fn serialize<S: Serializer>(v: &Option<$ty>, s: S) -> Result<S::Ok, S::Error> {
                v.map(Wrap).serialize(s)
            }

            pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<$ty>, D::Error> {
                Ok(Option::<Wrap>::deserialize(d)?.map(|w| w.0))
            }
        }
    };
}

option_with!(opt_pass, PassThrough, "PassThroughDef");
option_with!(opt_sor, StatisticalOutlier, "StatisticalOutlierDef");
option_with!(opt_voxel, VoxelGrid, "VoxelGridDef");
option_with!(opt_normals, NormalParams, "NormalParamsDef");

/// Serde form of [`PreprocessParams`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "PreprocessParams")]
pub(crate) struct PreprocessParamsDef {
    #[serde(with = "opt_pass")]
    depth: Option<PassThrough>,
    #[serde(with = "opt_sor")]
    sor: Option<StatisticalOutlier>,
    #[serde(with = "opt_voxel")]
    voxel: Option<VoxelGrid>,
    #[serde(with = "opt_normals")]
    normals: Option<NormalParams>,
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "ColorCompare", rename_all = "snake_case")]
enum ColorCompareDef {
    SeedPoint,
    RegionMean,
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "SmallRegionPolicy", rename_all = "snake_case")]
enum SmallRegionPolicyDef {
    Drop,
    MergeNearest,
}

/// Serde form of [`ColorRegionGrowingParams`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "ColorRegionGrowingParams")]
pub(crate) struct ColorRegionGrowingParamsDef {
    k: usize,
    color_threshold: f64,
    distance_threshold: f64,
    min_size: usize,
    #[serde(with = "ColorCompareDef")]
    compare: ColorCompare,
    #[serde(with = "SmallRegionPolicyDef")]
    small_regions: SmallRegionPolicy,
}

/// Serde form of [`RegionGrowingRgbParams`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "RegionGrowingRgbParams")]
pub(crate) struct RegionGrowingRgbParamsDef {
    point_color_threshold: f64,
    region_color_threshold: f64,
    distance_threshold: f64,
    neighbour_number: usize,
    region_neighbour_number: usize,
    min_cluster_size: usize,
    max_cluster_size: usize,
    float32_distances: bool,
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "RgMeasure", rename_all = "snake_case")]
enum RgMeasureDef {
    Difference,
    Chromaticity,
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "ThresholdMode", rename_all = "snake_case")]
enum ThresholdModeDef {
    Otsu,
    Fixed(f64),
}

/// Serde form of [`ColorThresholdParams`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "ColorThresholdParams")]
pub(crate) struct ColorThresholdParamsDef {
    #[serde(with = "RgMeasureDef")]
    measure: RgMeasure,
    #[serde(with = "ThresholdModeDef")]
    mode: ThresholdMode,
}

/// Serde form of [`EuclideanParams`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "EuclideanParams")]
pub(crate) struct EuclideanParamsDef {
    tolerance: f64,
    min_size: usize,
    max_size: usize,
}

/// Serde form of [`AbsorbParams`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "AbsorbParams")]
pub(crate) struct AbsorbParamsDef {
    k: usize,
    step: f64,
    max_distance: f64,
    color_threshold: Option<f64>,
}

option_with!(opt_absorb, AbsorbParams, "AbsorbParamsDef");
