//! Prediction on a new scan: the whole chain a model was trained with (units → preprocess →
//! segment → describe → classify), then the segment decisions mapped back to every point of the
//! input cloud.
//!
//! **Per-point labels refer to the input cloud**, not the preprocessed one, so the output PLY
//! has exactly the input's points. The segments are described and classified as the
//! segmentation cut them; then every preprocessed point in no segment joins the segment nearest
//! to it along the surface, within the model's reach ([`super::CoverageParams`],
//! [`crate::segment::absorb`]), and takes its class. Each input point inside the model's depth
//! range takes the class (and segment) of its nearest preprocessed point when that point lies
//! within one voxel diagonal (the voxel grid's centroids are never farther from their own
//! points); every other point — outside the depth range, isolated outliers removed by SOR,
//! points no segment reaches — is [`Class::Other`]. One neighbour index of the preprocessed
//! cloud serves normals, segmentation, absorption and this mapping.
//!
//! Robustness on clouds that are not orchard scans (the real clouds of ../shared/data/real are
//! maize, offices, fruit scans…): when the model's depth pass-through would keep no point (a
//! cloud not in the sensor frame), the stage is skipped; when the cloud has no colours but the
//! model needs them, every point is given mid grey. Both are reported as warnings, and the
//! prediction goes on, so it always ends with a summary, even one that found no apple.

use rayon::prelude::*;
use serde::Serialize;
use std::borrow::Cow;
use std::time::Instant;

use super::model::Model;
use super::{PipelineParams, SegmentMethod, Units, preprocess_scene_indexed};
use crate::class::Class;
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::features::describe::{SegmentFeatures, describe_segments};
use crate::filter::pass_through;
use crate::search::Search;
use crate::segment::absorb_unassigned;

/// Options of [`predict_scene`] beyond the model.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PredictOptions {
    /// Unit of the input coordinates; `None` uses the model's setting (normally auto-detect).
    pub units: Option<Units>,
}

/// Wall time of one stage.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageTiming {
    /// Stage name: `units`, `preprocess`, `segment`, `describe`, `classify`, `absorb`, `map`.
    pub stage: String,
    /// Seconds.
    pub seconds: f64,
}

/// The prediction for one segment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentSummary {
    /// Segment id (the `segment` value of its points).
    pub id: usize,
    /// Predicted class.
    pub class: Class,
    /// Per-class scores in the model's class order (higher = more likely).
    pub scores: Vec<f64>,
    /// Points of the preprocessed cloud in the segment.
    pub points: usize,
    /// Points of the preprocessed cloud outside the segment that joined it for labelling
    /// ([`super::CoverageParams`]); they do not enter its description.
    pub absorbed: usize,
    /// Input points mapped to the segment (its own and its absorbed points).
    pub input_points: usize,
    /// Centroid of the segment's preprocessed points, metres.
    pub centroid: [f64; 3],
    /// Keypoints described (0 for a global descriptor).
    pub keypoints: usize,
    /// True when too few keypoints were detected and the fallback filled in (§4.4).
    pub keypoint_fallback: bool,
    /// For apple segments of a model with a blocked-apple classifier: at least 50 % occluded.
    pub blocked: Option<bool>,
}

/// Everything [`predict_scene`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenePrediction {
    /// The unit the input was read in.
    pub units: Units,
    /// The classes of the model, in score order.
    pub classes: Vec<Class>,
    /// Per input point: the class id ([`Class::id`]).
    pub labels: Vec<i32>,
    /// Per input point: its segment id, or −1.
    pub point_segments: Vec<i32>,
    /// Points of the preprocessed cloud.
    pub processed_points: usize,
    /// The segments, by id.
    pub segments: Vec<SegmentSummary>,
    /// Stage timings, in order.
    pub timings: Vec<StageTiming>,
    /// Things the caller should know (skipped stages, missing colours, undescribable segments).
    pub warnings: Vec<String>,
}

impl ScenePrediction {
    /// Input points per class, indexed by class id (apple, branch, leaf, other).
    pub fn class_counts(&self) -> [usize; 4] {
        let mut c = [0usize; 4];
        for &l in &self.labels {
            if let Some(k) = Class::from_id(l) {
                c[k.id() as usize] += 1;
            }
        }
        c
    }

    /// Segments per class, indexed by class id.
    pub fn segment_counts(&self) -> [usize; 4] {
        let mut c = [0usize; 4];
        for s in &self.segments {
            c[s.class.id() as usize] += 1;
        }
        c
    }

    /// Total wall time of the stages, seconds.
    pub fn total_seconds(&self) -> f64 {
        self.timings.iter().map(|t| t.seconds).sum()
    }
}

fn needs_colors(params: &PipelineParams) -> bool {
    let seg = match params.segment {
        SegmentMethod::Rgb(_) | SegmentMethod::PclRgb(_) | SegmentMethod::RgOtsu { .. } => true,
        SegmentMethod::Euclidean(_) => false,
    };
    seg || params.describe.descriptor.needs_colors()
}

/// Describes the segments, one by one when the batch fails (a segment the descriptor cannot
/// describe), so that one bad segment does not sink the scene. `None` marks the failures.
fn describe_tolerant(
    cloud: &PointCloud,
    segments: &[Vec<usize>],
    params: &PipelineParams,
    warnings: &mut Vec<String>,
) -> Vec<Option<SegmentFeatures>> {
    match describe_segments(cloud, segments, &params.describe) {
        Ok(f) => f.into_iter().map(Some).collect(),
        Err(_) => {
            let out: Vec<Option<SegmentFeatures>> = segments
                .par_iter()
                .map(|s| {
                    describe_segments(cloud, std::slice::from_ref(s), &params.describe)
                        .ok()
                        .and_then(|mut v| v.pop())
                })
                .collect();
            let bad = out.iter().filter(|f| f.is_none()).count();
            warnings.push(format!(
                "{bad} of {} segments could not be described and are labelled other",
                segments.len()
            ));
            out
        }
    }
}

fn centroid(cloud: &PointCloud, idx: &[usize]) -> [f64; 3] {
    let mut m = [0.0; 3];
    for &i in idx {
        for (k, v) in m.iter_mut().enumerate() {
            *v += cloud.positions[i][k];
        }
    }
    let n = idx.len().max(1) as f64;
    [m[0] / n, m[1] / n, m[2] / n]
}

/// Runs `model`'s pipeline on `cloud` and classifies every segment; see the module docs for how
/// labels reach the input points. Errors on an empty cloud or one with non-finite coordinates;
/// anything else that makes the chain inapplicable becomes a warning.
pub fn predict_scene(
    cloud: &PointCloud,
    model: &Model,
    opts: &PredictOptions,
) -> Result<ScenePrediction> {
    if cloud.is_empty() {
        return Err(Error::InvalidInput("the scan has no points".into()));
    }
    cloud.validate()?;
    if let Some(i) = cloud.first_non_finite() {
        return Err(Error::InvalidInput(format!(
            "point {i} has a non-finite coordinate {:?}",
            cloud.positions[i]
        )));
    }
    let mut warnings = Vec::new();
    let mut timings = Vec::new();
    let mut params = model.pipeline.clone();
    if let Some(u) = opts.units {
        params.units = u;
    }
    let units = params.units.resolve(cloud);
    params.units = units;
    let t = Instant::now();
    let mut metric: Cow<'_, PointCloud> = units.to_metres(cloud);
    if cloud.colors.is_none() && needs_colors(&params) {
        metric.to_mut().colors = Some(vec![[0.5; 3]; cloud.len()]);
        warnings.push(
            "the cloud has no colours; every point was given mid grey, so colour cues are absent"
                .into(),
        );
    }
    // Rows inside the depth range, or all rows when the range holds none of them.
    let in_range: Option<Vec<usize>> = match &params.preprocess.depth {
        Some(pt) => {
            let kept = pass_through(&metric, pt)?;
            if kept.is_empty() {
                warnings.push(format!(
                    "no point lies in the depth range [{}, {}] m (not a sensor-frame scan?); \
                     the depth filter was skipped",
                    pt.lo, pt.hi
                ));
                params.preprocess.depth = None;
                None
            } else {
                Some(kept)
            }
        }
        None => None,
    };
    timings.push(StageTiming {
        stage: "units".into(),
        seconds: t.elapsed().as_secs_f64(),
    });

    let t = Instant::now();
    // `metric` is already in metres: the scene stage must not scale it a second time.
    let (scene_cloud, index, _, _) = preprocess_scene_indexed(
        &metric,
        &PipelineParams {
            units: Units::Metres,
            ..params.clone()
        },
    )?;
    let pre_seconds = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let seg = params.segment.run(&scene_cloud, &index)?;
    timings.push(StageTiming {
        stage: "preprocess".into(),
        seconds: pre_seconds,
    });
    timings.push(StageTiming {
        stage: "segment".into(),
        seconds: t.elapsed().as_secs_f64(),
    });
    let scene_segments = &seg.clusters;

    let t = Instant::now();
    let feats = describe_tolerant(&scene_cloud, scene_segments, &params, &mut warnings);
    timings.push(StageTiming {
        stage: "describe".into(),
        seconds: t.elapsed().as_secs_f64(),
    });

    let t = Instant::now();
    let described: Vec<SegmentFeatures> = feats.iter().flatten().cloned().collect();
    let preds = model.classify_segments(&described)?;
    let mut pred_iter = preds.into_iter();
    let mut segments = Vec::with_capacity(scene_segments.len());
    for (id, (seg, f)) in scene_segments.iter().zip(&feats).enumerate() {
        let (class, scores, keypoints, fallback, blocked) = match f {
            Some(f) => {
                let p = pred_iter.next().ok_or_else(|| {
                    Error::InvalidInput("the model returned fewer predictions than segments".into())
                })?;
                let blocked = if p.class == Class::Apple {
                    // A cue-based blocked model was trained on whole ground-truth apples; the
                    // region-grown segments here are fragments whose cues it misreads (21 of 28
                    // demo fruits called blocked at 57-100 % visible), so only a descriptor
                    // model answers here and fruits otherwise use their visible fraction.
                    model.classify_blocked(f)?.map(|b| b.blocked)
                } else {
                    None
                };
                (
                    p.class,
                    p.scores,
                    f.keypoints.len(),
                    f.keypoint_fallback,
                    blocked,
                )
            }
            None => (Class::Other, Vec::new(), 0, false, None),
        };
        segments.push(SegmentSummary {
            id,
            class,
            scores,
            points: seg.len(),
            absorbed: 0,
            input_points: 0,
            centroid: centroid(&scene_cloud, seg),
            keypoints,
            keypoint_fallback: fallback,
            blocked,
        });
    }
    timings.push(StageTiming {
        stage: "classify".into(),
        seconds: t.elapsed().as_secs_f64(),
    });

    // Points in no segment join the nearest classified segment along the surface.
    let t = Instant::now();
    let covered = match &params.coverage.absorb {
        Some(p) => absorb_unassigned(&scene_cloud, &index, &seg, p)?,
        None => seg,
    };
    for (summary, grown) in segments.iter_mut().zip(&covered.clusters) {
        summary.absorbed = grown.len() - summary.points;
    }
    let seg_of = covered.labels;
    timings.push(StageTiming {
        stage: "absorb".into(),
        seconds: t.elapsed().as_secs_f64(),
    });

    // Back to the input points.
    let t = Instant::now();
    let n = cloud.len();
    let reach = params.preprocess.voxel.map_or(0.005, |v| {
        (v.leaf[0].powi(2) + v.leaf[1].powi(2) + v.leaf[2].powi(2)).sqrt()
    });
    let mut point_segments = vec![-1i32; n];
    if !scene_cloud.is_empty() {
        let rows: Cow<'_, [usize]> = match &in_range {
            Some(r) => Cow::Borrowed(r),
            None => Cow::Owned((0..n).collect()),
        };
        let queries: Vec<[f64; 3]> = rows.iter().map(|&i| metric.positions[i]).collect();
        let nearest = index.map_neighborhoods(
            &queries,
            Search::Hybrid {
                radius: reach * 1.000_001,
                max_nn: 1,
            },
            |_, nb| nb.first().map_or(-1, |&(_, j)| seg_of[j as usize]),
        )?;
        for (&row, s) in rows.iter().zip(nearest) {
            point_segments[row] = s;
        }
    }
    let mut labels = vec![Class::Other.id(); n];
    for (row, &s) in point_segments.iter().enumerate() {
        if s >= 0 {
            let seg = &mut segments[s as usize];
            seg.input_points += 1;
            labels[row] = seg.class.id();
        }
    }
    timings.push(StageTiming {
        stage: "map".into(),
        seconds: t.elapsed().as_secs_f64(),
    });
    Ok(ScenePrediction {
        units,
        classes: model.classes.clone(),
        labels,
        point_segments,
        processed_points: scene_cloud.len(),
        segments,
        timings,
        warnings,
    })
}

/// The input cloud with the prediction attached: `label` = class id per point, colours = class
/// colours ([`Class::color`]), and an extra `segment` field. Positions stay in the input's
/// units.
pub fn labelled_cloud(cloud: &PointCloud, pred: &ScenePrediction) -> Result<PointCloud> {
    if pred.labels.len() != cloud.len() {
        return Err(Error::InvalidInput(format!(
            "the prediction has {} labels for a cloud of {} points",
            pred.labels.len(),
            cloud.len()
        )));
    }
    let mut out = PointCloud::from_positions(cloud.positions.clone());
    out.viewpoint = cloud.viewpoint;
    out.labels = Some(pred.labels.clone());
    out.colors = Some(
        pred.labels
            .iter()
            .map(|&l| {
                let c = Class::from_id(l).unwrap_or(Class::Other).color();
                c.map(crate::cloud::color_from_u8)
            })
            .collect(),
    );
    out.fields.push(crate::cloud::ScalarField {
        name: "segment".into(),
        kind: crate::cloud::ScalarKind::I32,
        values: pred.point_segments.iter().map(|&s| f64::from(s)).collect(),
    });
    Ok(out)
}
