//! Pre-processing filters (ALGORITHMS.md §1): depth pass-through, voxel grid, statistical and
//! radius outlier removal, and [`preprocess`], the chain the CLI, the demo and the prediction
//! pipeline share.
//!
//! Filters that remove points return the kept **indices** (ascending), so a chain can compose
//! them and materialise the cloud once with [`PointCloud::select`]; the voxel grid returns a new
//! cloud since its points are new.

pub mod outlier;
pub mod passthrough;
pub mod voxel;

pub use outlier::{
    OutlierConvention, RadiusOutlier, SorResult, StatisticalOutlier, radius_outlier_removal,
    statistical_outlier_removal,
};
pub use passthrough::{PassField, PassThrough, pass_through};
pub use voxel::{VoxelAnchor, VoxelColor, VoxelGrid, voxel_grid};

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::normals::{NormalParams, estimate_normals_in_place};
use crate::search::NeighborIndex;
use std::borrow::Cow;
use std::path::PathBuf;
use std::time::Instant;

/// Which stages [`preprocess`] runs, in this order: depth → SOR → voxel → normals. `None`
/// skips a stage.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PreprocessParams {
    /// Depth (or other field) pass-through.
    pub depth: Option<PassThrough>,
    /// Statistical outlier removal, on the full-resolution points.
    pub sor: Option<StatisticalOutlier>,
    /// Voxel-grid down-sampling.
    pub voxel: Option<VoxelGrid>,
    /// Normal estimation on the final points.
    pub normals: Option<NormalParams>,
}

/// One stage of a [`PreprocessReport`].
#[derive(Debug, Clone, PartialEq)]
pub struct StageReport {
    /// Stage name: "depth", "sor", "voxel" or "normals".
    pub name: &'static str,
    /// Points entering the stage.
    pub n_in: usize,
    /// Points leaving the stage.
    pub n_out: usize,
    /// Wall time of the stage, seconds (includes building its neighbour index).
    pub seconds: f64,
    /// Stage-specific detail (e.g. the SOR threshold, the number of undefined normals).
    pub detail: String,
}

/// What [`preprocess`] did, stage by stage.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PreprocessReport {
    /// The stages that ran, in order.
    pub stages: Vec<StageReport>,
}

fn empty(stage: &str) -> Error {
    Error::Empty {
        path: PathBuf::from("preprocess"),
        detail: format!("the {stage} stage kept no points"),
    }
}

/// Runs the configured stages on `cloud` and returns the result and a per-stage report.
/// Errors when a stage removes every point.
pub fn preprocess(
    cloud: &PointCloud,
    params: &PreprocessParams,
) -> Result<(PointCloud, PreprocessReport)> {
    preprocess_with_progress(cloud, params, |_| {})
}

/// As [`preprocess`], calling `on_stage(name)` as each stage starts (for a progress display).
pub fn preprocess_with_progress<F: FnMut(&'static str)>(
    cloud: &PointCloud,
    params: &PreprocessParams,
    mut on_stage: F,
) -> Result<(PointCloud, PreprocessReport)> {
    cloud.validate()?;
    let mut report = PreprocessReport::default();
    // Index-only stages compose into `rows` before the cloud is materialised once.
    let mut rows: Option<Vec<usize>> = None;
    if let Some(pt) = &params.depth {
        on_stage("depth");
        let t = Instant::now();
        let kept = pass_through(cloud, pt)?;
        report.stages.push(StageReport {
            name: "depth",
            n_in: cloud.len(),
            n_out: kept.len(),
            seconds: t.elapsed().as_secs_f64(),
            detail: format!("{:?} in [{}, {}]", pt.field, pt.lo, pt.hi),
        });
        if kept.is_empty() {
            return Err(empty("depth"));
        }
        rows = Some(kept);
    }
    if let Some(sor) = &params.sor {
        on_stage("sor");
        let t = Instant::now();
        // Only the positions of the surviving rows are needed for the search.
        let sub: Cow<'_, PointCloud> = match &rows {
            Some(r) => Cow::Owned(PointCloud::from_positions(
                r.iter().map(|&i| cloud.positions[i]).collect(),
            )),
            None => Cow::Borrowed(cloud),
        };
        let index = NeighborIndex::from_cloud(&sub)?;
        let res = statistical_outlier_removal(&sub, &index, sor)?;
        let composed: Vec<usize> = match &rows {
            Some(r) => res.kept.iter().map(|&k| r[k]).collect(),
            None => res.kept.clone(),
        };
        report.stages.push(StageReport {
            name: "sor",
            n_in: sub.len(),
            n_out: composed.len(),
            seconds: t.elapsed().as_secs_f64(),
            detail: format!(
                "k {} std {} ({:?}): threshold {:.6} m",
                sor.k, sor.std_mul, sor.convention, res.threshold
            ),
        });
        if composed.is_empty() {
            return Err(empty("sor"));
        }
        rows = Some(composed);
    }
    let mut current: Option<PointCloud> = rows.map(|r| cloud.select(&r));
    if let Some(vg) = &params.voxel {
        on_stage("voxel");
        let t = Instant::now();
        let src = current.as_ref().unwrap_or(cloud);
        let out = voxel_grid(src, vg)?;
        report.stages.push(StageReport {
            name: "voxel",
            n_in: src.len(),
            n_out: out.len(),
            seconds: t.elapsed().as_secs_f64(),
            detail: format!("leaf {:?} m, anchor {:?}", vg.leaf, vg.anchor),
        });
        if out.is_empty() {
            return Err(empty("voxel"));
        }
        current = Some(out);
    }
    let mut out = current.unwrap_or_else(|| cloud.clone());
    if let Some(np) = &params.normals {
        on_stage("normals");
        let t = Instant::now();
        let index = NeighborIndex::from_cloud(&out)?;
        report.stages.push(normals_stage(&mut out, &index, np, t)?);
    }
    Ok((out, report))
}

/// The normals stage of a preprocessing chain on an index the caller built (and may reuse):
/// estimates `cloud`'s normals in place and reports the stage, timed from `started` so that the
/// index build counts.
pub fn normals_stage(
    cloud: &mut PointCloud,
    index: &NeighborIndex,
    np: &NormalParams,
    started: Instant,
) -> Result<StageReport> {
    let undefined = estimate_normals_in_place(cloud, index, np)?;
    Ok(StageReport {
        name: "normals",
        n_in: cloud.len(),
        n_out: cloud.len(),
        seconds: started.elapsed().as_secs_f64(),
        detail: format!("{}: {undefined} undefined", np.search),
    })
}
