//! Per-segment descriptors for classification: the one dispatch that `train`, `predict` and the
//! reports use to turn segments into classifier rows (ALGORITHMS.md §6.4, §7; Table 5 of
//! Tao & Zhou 2017).
//!
//! Four descriptors ([`Descriptor`]):
//! - [`Descriptor::ColorFpfh`] (default): the 39-D Color-FPFH at each keypoint of the segment.
//! - [`Descriptor::Fpfh`]: the 33-D FPFH alone at the same keypoints (Table 5's FPFH-33).
//! - [`Descriptor::Vfh`]: one 308-D VFH per segment ([`super::vfh`]).
//! - [`Descriptor::Esf`]: one 640-D ESF per segment ([`super::esf`]).
//!
//! The two local descriptors are computed at the keypoints of [`crate::keypoints`] and then
//! aggregated per [`SegmentAggregation`]: one row per keypoint (Option A, each keypoint a
//! sample) or one pooled row per segment (Option B). The global ones always give one row per
//! segment and ignore the aggregation.
//!
//! **Neighbourhoods of the local descriptors.** The FPFH at a keypoint takes its neighbours from
//! the **whole cloud**, not only from the keypoint's segment. The segment boundaries come from
//! colour region growing, so they cut through continuous surfaces; truncating the neighbourhood
//! there would give half-neighbourhoods (and different histograms) at every keypoint near a
//! boundary, which are exactly the points a NARF-like detector favours. The whole-cloud choice
//! also lets one k-d tree and one table of SPFHs serve every segment. The keypoints themselves
//! are detected on the segment alone ([`crate::keypoints`]), and VFH and ESF use the segment's
//! own points only. FPFH blocks are divided by their sums (Stage 1 of §6.3) for both local
//! descriptors when `normalize_blocks` is set (default), so FPFH-33 equals Color-FPFH minus its
//! six colour values, and the ablation isolates the colour.

use super::color_fpfh::normalize_fpfh_blocks;
use super::color_fpfh::{COLOR_FPFH_DIM, ColorFpfhParams, SegmentAggregation, compute_color_fpfh};
use super::esf::{ESF_DIM, EsfParams, esf};
use super::fpfh::{FPFH_DIM, FpfhConvention, FpfhParams, compute_fpfh};
use super::vfh::{VFH_DIM, VfhParams, vfh};
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::keypoints::{KeypointParams, SegmentKeypoints, segments_keypoints};
use crate::search::{NeighborIndex, Search};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Which descriptor [`describe_segments`] computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Descriptor {
    /// 39-D Color-FPFH per keypoint (the paper's descriptor).
    #[default]
    ColorFpfh,
    /// 33-D FPFH per keypoint.
    Fpfh,
    /// 308-D VFH per segment (PCL `VFHEstimation`).
    Vfh,
    /// 640-D ESF per segment (PCL `ESFEstimation`).
    Esf,
}

impl Descriptor {
    /// Every descriptor, in Table 5 order.
    pub const ALL: [Descriptor; 4] = [
        Descriptor::ColorFpfh,
        Descriptor::Fpfh,
        Descriptor::Vfh,
        Descriptor::Esf,
    ];

    /// Length of one row under `aggregation` (ignored by the global descriptors).
    pub fn dim(self, aggregation: SegmentAggregation) -> usize {
        let base = match self {
            Descriptor::ColorFpfh => COLOR_FPFH_DIM,
            Descriptor::Fpfh => FPFH_DIM,
            Descriptor::Vfh => return VFH_DIM,
            Descriptor::Esf => return ESF_DIM,
        };
        match aggregation {
            SegmentAggregation::KeypointSamples => base,
            SegmentAggregation::Pooled { log_count } => 2 * base + usize::from(log_count),
        }
    }

    /// The command-line and file name: `color-fpfh`, `fpfh`, `vfh`, `esf`.
    pub fn name(self) -> &'static str {
        match self {
            Descriptor::ColorFpfh => "color-fpfh",
            Descriptor::Fpfh => "fpfh",
            Descriptor::Vfh => "vfh",
            Descriptor::Esf => "esf",
        }
    }

    /// True for the descriptors computed at keypoints (Color-FPFH, FPFH).
    pub fn is_local(self) -> bool {
        matches!(self, Descriptor::ColorFpfh | Descriptor::Fpfh)
    }

    /// Whether the cloud needs colours for this descriptor.
    pub fn needs_colors(self) -> bool {
        self == Descriptor::ColorFpfh
    }

    /// Whether the cloud needs normals for this descriptor.
    pub fn needs_normals(self) -> bool {
        self != Descriptor::Esf
    }
}

impl std::fmt::Display for Descriptor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Parameters of [`describe_segments`]; the default follows ALGORITHMS.md Appendix A.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DescribeParams {
    /// The descriptor.
    pub descriptor: Descriptor,
    /// Keypoint detection for the local descriptors.
    pub keypoints: KeypointParams,
    /// FPFH search radius in metres (Hybrid with `fpfh_max_nn`). Default 0.025.
    pub fpfh_radius: f64,
    /// FPFH neighbour cap. Default 100.
    pub fpfh_max_nn: usize,
    /// How keypoint rows become samples (local descriptors only).
    pub aggregation: SegmentAggregation,
    /// Divide each FPFH block by its sum (§6.3 Stage 1). Default true.
    pub normalize_blocks: bool,
    /// VFH settings.
    pub vfh: VfhParams,
    /// ESF settings; segment `s` uses seed `esf.seed + s`, so results do not depend on thread
    /// scheduling.
    pub esf: EsfParams,
}

impl Default for DescribeParams {
    fn default() -> Self {
        DescribeParams {
            descriptor: Descriptor::ColorFpfh,
            keypoints: KeypointParams::default(),
            fpfh_radius: 0.025,
            fpfh_max_nn: 100,
            aggregation: SegmentAggregation::KeypointSamples,
            normalize_blocks: true,
            vfh: VfhParams::default(),
            esf: EsfParams::default(),
        }
    }
}

impl DescribeParams {
    /// The FPFH search these parameters ask for.
    pub fn fpfh_search(&self) -> Search {
        Search::Hybrid {
            radius: self.fpfh_radius,
            max_nn: self.fpfh_max_nn,
        }
    }

    /// Length of one row.
    pub fn dim(&self) -> usize {
        self.descriptor.dim(self.aggregation)
    }
}

/// The descriptor rows of one segment.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SegmentFeatures {
    /// One row per keypoint (local descriptor, keypoint samples) or a single row (global
    /// descriptor, or pooled); each row has [`DescribeParams::dim`] values.
    pub rows: Vec<Vec<f64>>,
    /// The keypoints (cloud rows) the local rows were computed at, parallel to `rows` for
    /// keypoint samples; for pooled rows, the keypoints pooled; empty for global descriptors.
    pub keypoints: Vec<usize>,
    /// True when the keypoint detector found too few points and the §4.4 fallback filled in.
    pub keypoint_fallback: bool,
}

/// Mean ⊕ population standard deviation of `rows` (each of length `dim`), ⊕ log(n + 1) when
/// `log_count` (§6.4 Option B). `rows` must not be empty.
pub fn pool_rows(rows: &[Vec<f64>], dim: usize, log_count: bool) -> Vec<f64> {
    let n = rows.len() as f64;
    let mut mean = vec![0.0; dim];
    for r in rows {
        for (m, v) in mean.iter_mut().zip(r) {
            *m += v;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n);
    let mut var = vec![0.0; dim];
    for r in rows {
        for ((s, v), m) in var.iter_mut().zip(r).zip(&mean) {
            *s += (v - m) * (v - m);
        }
    }
    let mut out = mean;
    out.extend(var.iter().map(|s| (s / n).sqrt()));
    if log_count {
        out.push((n + 1.0).ln());
    }
    out
}

fn check_segments(cloud: &PointCloud, segments: &[Vec<usize>]) -> Result<()> {
    let n = cloud.len();
    for (s, seg) in segments.iter().enumerate() {
        if seg.is_empty() {
            return Err(Error::InvalidInput(format!("segment {s} is empty")));
        }
        if let Some(&bad) = seg.iter().find(|&&i| i >= n) {
            return Err(Error::InvalidInput(format!(
                "segment {s} lists row {bad}, out of range for a cloud of {n} points"
            )));
        }
    }
    Ok(())
}

/// Describes every segment of `cloud` (which has normals, and colours for Color-FPFH).
/// Segments are lists of rows of `cloud`; the result is parallel to `segments`. Parallel
/// (rayon); one k-d tree is built for the whole cloud.
///
/// Points whose normal is not finite are skipped: never keypoints or FPFH neighbours (local
/// descriptors), left out of VFH.
///
/// Errors: missing normals or colours, an empty segment, a row out of range, a parameter out of
/// its domain, a segment without a keypoint that has a finite normal, or a segment the chosen descriptor cannot describe (fewer than 2 points with
/// normals for VFH, fewer than 3 non-collinear points for ESF), naming the segment.
pub fn describe_segments(
    cloud: &PointCloud,
    segments: &[Vec<usize>],
    params: &DescribeParams,
) -> Result<Vec<SegmentFeatures>> {
    let d = params.descriptor;
    if d.needs_normals() && cloud.normals.is_none() {
        return Err(Error::InvalidInput(format!(
            "{d} needs normals, but the cloud has none (estimate them first)"
        )));
    }
    if d.needs_colors() && cloud.colors.is_none() {
        return Err(Error::InvalidInput(format!(
            "{d} needs colours, but the cloud has none"
        )));
    }
    check_segments(cloud, segments)?;
    match d {
        Descriptor::ColorFpfh | Descriptor::Fpfh => describe_local(cloud, segments, params),
        Descriptor::Vfh => {
            let normals = cloud.normals.as_deref().unwrap_or_default();
            let vp = cloud.viewpoint.unwrap_or([0.0; 3]);
            segments
                .par_iter()
                .enumerate()
                .map(|(s, seg)| {
                    let row = vfh(&cloud.positions, normals, seg, vp, &params.vfh)
                        .map_err(|e| in_segment(s, e))?;
                    Ok(global(row))
                })
                .collect()
        }
        Descriptor::Esf => segments
            .par_iter()
            .enumerate()
            .map(|(s, seg)| {
                let p = EsfParams {
                    seed: params.esf.seed.wrapping_add(s as u64),
                    ..params.esf
                };
                let row = esf(&cloud.positions, seg, &p).map_err(|e| in_segment(s, e))?;
                Ok(global(row))
            })
            .collect(),
    }
}

fn global(row: Vec<f64>) -> SegmentFeatures {
    SegmentFeatures {
        rows: vec![row],
        keypoints: Vec::new(),
        keypoint_fallback: false,
    }
}

fn in_segment(s: usize, e: Error) -> Error {
    match e {
        Error::InvalidInput(m) => Error::InvalidInput(format!("segment {s}: {m}")),
        other => other,
    }
}

fn describe_local(
    cloud: &PointCloud,
    segments: &[Vec<usize>],
    params: &DescribeParams,
) -> Result<Vec<SegmentFeatures>> {
    let search = params.fpfh_search();
    search.validate()?;
    let normals = cloud.normals.as_deref().unwrap_or_default();
    let finite = |i: usize| normals[i].iter().all(|v| v.is_finite());
    let mut kps: Vec<SegmentKeypoints> = segments_keypoints(cloud, segments, &params.keypoints)?;
    // Points without a normal (NaN from normal estimation) can be neither keypoints nor FPFH
    // neighbours: they are left out of the index (it skips non-finite rows) and of the
    // keypoint lists.
    let index = if (0..cloud.len()).all(finite) {
        NeighborIndex::from_cloud(cloud)?
    } else {
        let masked: Vec<[f64; 3]> = (0..cloud.len())
            .map(|i| {
                if finite(i) {
                    cloud.positions[i]
                } else {
                    [f64::NAN; 3]
                }
            })
            .collect();
        for k in kps.iter_mut() {
            k.indices.retain(|&i| finite(i));
        }
        NeighborIndex::new(&masked)?
    };
    for (s, k) in kps.iter().enumerate() {
        if k.indices.is_empty() {
            return Err(Error::InvalidInput(format!(
                "segment {s} has no keypoint with a finite normal"
            )));
        }
    }
    let all: Vec<usize> = kps.iter().flat_map(|k| k.indices.iter().copied()).collect();
    let fpfh = FpfhParams {
        search,
        convention: FpfhConvention::Open3d,
        keep_spfh: false,
    };
    // One call over every keypoint of every segment: SPFHs are shared across segments.
    let rows: Vec<Vec<f64>> = match params.descriptor {
        Descriptor::ColorFpfh => {
            let p = ColorFpfhParams {
                fpfh,
                normalize_blocks: params.normalize_blocks,
                ..Default::default()
            };
            let r = compute_color_fpfh(cloud, &index, &all, &p)?;
            r.descriptors.iter().map(|x| x.to_vec()).collect()
        }
        _ => {
            let r = compute_fpfh(&cloud.positions, normals, &index, &fpfh, Some(&all))?;
            r.features
                .iter()
                .map(|h| {
                    if params.normalize_blocks {
                        normalize_fpfh_blocks(h).to_vec()
                    } else {
                        h.to_vec()
                    }
                })
                .collect()
        }
    };
    let base = params.descriptor.dim(SegmentAggregation::KeypointSamples);
    let mut out = Vec::with_capacity(segments.len());
    let mut rows = rows.into_iter();
    for k in kps {
        let seg_rows: Vec<Vec<f64>> = rows.by_ref().take(k.indices.len()).collect();
        let rows = match params.aggregation {
            SegmentAggregation::KeypointSamples => seg_rows,
            SegmentAggregation::Pooled { log_count } => {
                vec![pool_rows(&seg_rows, base, log_count)]
            }
        };
        out.push(SegmentFeatures {
            rows,
            keypoints: k.indices,
            keypoint_fallback: k.fallback,
        });
    }
    Ok(out)
}
