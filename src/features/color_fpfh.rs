//! The 39-D Color-FPFH of Tao & Zhou 2017 (seed 002 Fig. 5) and its segment-level aggregation
//! (ALGORITHMS.md §6.3–6.4).
//!
//! Layout of one keypoint's vector: `[r, g, b, H, S, I, fpfh₀, …, fpfh₃₂]`: features 1–3 RGB,
//! 4–6 HSI (H normalised to [0, 1)), 7–39 the 33 FPFH bins. Stage-1 normalisation (fixed, per
//! vector) divides each 11-bin FPFH block by its own sum, so the PCL (100) and Open3D (200)
//! scales give the same vector and an all-zero block stays zero. Stage 2 (per dimension, learned
//! on the training set) belongs to the classifier.
//!
//! How keypoint vectors become a segment decision is not stated in the paper; two options:
//! - [`SegmentAggregation::KeypointSamples`] (default): every keypoint is a sample carrying its
//!   segment's label and group id (for grouped CV folds); a segment is predicted by
//!   [`vote_segment`] over its keypoints' predictions.
//! - [`SegmentAggregation::Pooled`]: one sample per segment, the mean ⊕ population std of its
//!   keypoint vectors (78-D), optionally ⊕ log(n + 1) (79-D).

use super::color::{ColorSupport, Hsi, keypoint_colors};
use super::fpfh::{FPFH_BINS, FPFH_DIM, FpfhParams, Histogram, compute_fpfh};
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::search::NeighborIndex;

/// Length of one Color-FPFH vector: 3 RGB + 3 HSI + 33 FPFH.
pub const COLOR_FPFH_DIM: usize = 6 + FPFH_DIM;

/// One keypoint's Color-FPFH vector.
pub type ColorFpfh = [f64; COLOR_FPFH_DIM];

/// Parameters of [`compute_color_fpfh`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColorFpfhParams {
    /// FPFH search and convention (project default Hybrid(0.025 m, 100), Open3D).
    pub fpfh: FpfhParams,
    /// Where the keypoint colour comes from (default: the keypoint's own colour).
    pub color_support: ColorSupport,
    /// Stage-1 normalisation: each FPFH block divided by its sum (default true).
    pub normalize_blocks: bool,
}

impl Default for ColorFpfhParams {
    fn default() -> Self {
        ColorFpfhParams {
            fpfh: FpfhParams::default(),
            color_support: ColorSupport::Point,
            normalize_blocks: true,
        }
    }
}

/// Output of [`compute_color_fpfh`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ColorFpfhResult {
    /// Cloud row of each keypoint, in the caller's order.
    pub keypoints: Vec<usize>,
    /// One 39-D vector per keypoint, parallel to `keypoints`.
    pub descriptors: Vec<ColorFpfh>,
    /// Whether the hue (feature 4) is defined, i.e. the colour is not a grey or black.
    pub hue_defined: Vec<bool>,
}

/// Divides each 11-bin block by its own sum (an all-zero block stays zero): Stage 1 of §6.3.
pub fn normalize_fpfh_blocks(h: &Histogram) -> Histogram {
    let mut out = *h;
    for block in out.chunks_exact_mut(FPFH_BINS) {
        let s: f64 = block.iter().sum();
        if s != 0.0 {
            block.iter_mut().for_each(|v| *v /= s);
        }
    }
    out
}

/// Assembles `[r, g, b, H, S, I, fpfh…]` (§6.3); `normalize_blocks` applies Stage 1.
pub fn color_fpfh_vector(
    rgb: [f64; 3],
    hsi: &Hsi,
    fpfh: &Histogram,
    normalize_blocks: bool,
) -> ColorFpfh {
    let mut x = [0.0; COLOR_FPFH_DIM];
    x[..3].copy_from_slice(&rgb);
    x[3] = hsi.h;
    x[4] = hsi.s;
    x[5] = hsi.i;
    let f = if normalize_blocks {
        normalize_fpfh_blocks(fpfh)
    } else {
        *fpfh
    };
    x[6..].copy_from_slice(&f);
    x
}

/// Computes the 39-D Color-FPFH of each keypoint row of `cloud` (which needs colours and
/// normals). `index` must be built over the cloud's positions; the FPFH uses the whole cloud
/// as neighbours and computes SPFHs only where the keypoints need them.
pub fn compute_color_fpfh(
    cloud: &PointCloud,
    index: &NeighborIndex,
    keypoints: &[usize],
    params: &ColorFpfhParams,
) -> Result<ColorFpfhResult> {
    let colors = cloud.colors.as_deref().ok_or_else(|| {
        Error::InvalidInput("Color-FPFH needs a coloured cloud, but it has no colours".into())
    })?;
    let normals = cloud.normals.as_deref().ok_or_else(|| {
        Error::InvalidInput(
            "Color-FPFH needs normals, but the cloud has none (estimate them first)".into(),
        )
    })?;
    let fp = FpfhParams {
        keep_spfh: false,
        ..params.fpfh
    };
    let geo = compute_fpfh(&cloud.positions, normals, index, &fp, Some(keypoints))?;
    let col = keypoint_colors(
        &cloud.positions,
        colors,
        index,
        keypoints,
        params.color_support,
    )?;
    let descriptors = geo
        .features
        .iter()
        .zip(&col)
        .map(|(f, c)| color_fpfh_vector(c.rgb, &c.hsi, f, params.normalize_blocks))
        .collect();
    Ok(ColorFpfhResult {
        keypoints: keypoints.to_vec(),
        descriptors,
        hue_defined: col.iter().map(|c| c.hsi.hue_defined).collect(),
    })
}

/// How keypoint descriptors become classifier samples (ALGORITHMS.md §6.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SegmentAggregation {
    /// Option A: every keypoint is a sample with its segment's label; segments are decided by a
    /// vote of their keypoints ([`vote_segment`]). CV folds must be grouped by segment.
    #[default]
    KeypointSamples,
    /// Option B: one sample per segment, mean ⊕ population std of its keypoint vectors (78-D),
    /// plus log(n + 1) of the keypoint count when `log_count` (79-D).
    Pooled {
        /// Append log(n + 1).
        log_count: bool,
    },
}

impl SegmentAggregation {
    /// Dimension of one sample under this aggregation.
    pub fn dim(self) -> usize {
        match self {
            SegmentAggregation::KeypointSamples => COLOR_FPFH_DIM,
            SegmentAggregation::Pooled { log_count } => 2 * COLOR_FPFH_DIM + usize::from(log_count),
        }
    }
}

/// The keypoint descriptors of one segment and its label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentDescriptors<'a> {
    /// The segment's keypoint vectors (at least one).
    pub descriptors: &'a [ColorFpfh],
    /// The segment's class label (ids of [`crate::Class`]); any value for unlabelled data.
    pub label: i32,
}

/// Classifier samples built from segments.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SampleSet {
    /// One row per sample, each of [`SegmentAggregation::dim`] values.
    pub features: Vec<Vec<f64>>,
    /// Label of each sample (its segment's label).
    pub labels: Vec<i32>,
    /// Segment index of each sample (the group for grouped CV and for voting).
    pub groups: Vec<usize>,
}

/// Mean ⊕ population standard deviation (ddof 0, so one keypoint gives std 0) of a segment's
/// keypoint vectors, ⊕ log(n + 1) when `log_count`. Errors on an empty segment.
pub fn pooled_descriptor(descriptors: &[ColorFpfh], log_count: bool) -> Result<Vec<f64>> {
    if descriptors.is_empty() {
        return Err(Error::InvalidInput(
            "pooled Color-FPFH: the segment has no keypoints".into(),
        ));
    }
    let n = descriptors.len() as f64;
    let mut mean = [0.0; COLOR_FPFH_DIM];
    for d in descriptors {
        for (m, v) in mean.iter_mut().zip(d) {
            *m += v;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n);
    let mut var = [0.0; COLOR_FPFH_DIM];
    for d in descriptors {
        for ((s, v), m) in var.iter_mut().zip(d).zip(&mean) {
            *s += (v - m) * (v - m);
        }
    }
    let mut out = Vec::with_capacity(2 * COLOR_FPFH_DIM + 1);
    out.extend_from_slice(&mean);
    out.extend(var.iter().map(|s| (s / n).sqrt()));
    if log_count {
        out.push((n + 1.0).ln());
    }
    Ok(out)
}

/// Builds classifier samples from segments under `aggregation`. Errors on a segment without
/// keypoints.
pub fn segment_samples(
    segments: &[SegmentDescriptors<'_>],
    aggregation: SegmentAggregation,
) -> Result<SampleSet> {
    let mut out = SampleSet::default();
    for (g, seg) in segments.iter().enumerate() {
        if seg.descriptors.is_empty() {
            return Err(Error::InvalidInput(format!(
                "segment {g} has no keypoints (use the keypoint fallback of ALGORITHMS.md §4.4)"
            )));
        }
        match aggregation {
            SegmentAggregation::KeypointSamples => {
                for d in seg.descriptors {
                    out.features.push(d.to_vec());
                    out.labels.push(seg.label);
                    out.groups.push(g);
                }
            }
            SegmentAggregation::Pooled { log_count } => {
                out.features
                    .push(pooled_descriptor(seg.descriptors, log_count)?);
                out.labels.push(seg.label);
                out.groups.push(g);
            }
        }
    }
    Ok(out)
}

/// A segment's decision from its keypoints' predictions.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SegmentVote {
    /// The winning class index.
    pub class: usize,
    /// Votes per class.
    pub votes: Vec<usize>,
    /// Mean keypoint probability per class (the segment score for P-R curves), when given.
    pub mean_probability: Option<Vec<f64>>,
}

/// Majority vote over a segment's keypoint predictions (class indices < `n_classes`).
///
/// Ties go to the largest summed class probability (when `probabilities` is given, one row of
/// `n_classes` per keypoint), then to the lowest class index (§6.4 option A).
pub fn vote_segment(
    predictions: &[usize],
    probabilities: Option<&[Vec<f64>]>,
    n_classes: usize,
) -> Result<SegmentVote> {
    if predictions.is_empty() {
        return Err(Error::InvalidInput(
            "segment vote: the segment has no keypoint predictions".into(),
        ));
    }
    if let Some(&bad) = predictions.iter().find(|&&c| c >= n_classes) {
        return Err(Error::InvalidInput(format!(
            "segment vote: predicted class {bad} but there are {n_classes} classes"
        )));
    }
    let mut votes = vec![0usize; n_classes];
    for &c in predictions {
        votes[c] += 1;
    }
    let mut sums = vec![0.0; n_classes];
    let mean_probability = match probabilities {
        None => None,
        Some(p) => {
            if p.len() != predictions.len() || p.iter().any(|row| row.len() != n_classes) {
                return Err(Error::InvalidInput(format!(
                    "segment vote: need {} probability rows of {n_classes} classes",
                    predictions.len()
                )));
            }
            for row in p {
                for (s, v) in sums.iter_mut().zip(row) {
                    *s += v;
                }
            }
            Some(sums.iter().map(|s| s / p.len() as f64).collect())
        }
    };
    let mut best = 0;
    for c in 1..n_classes {
        // Strictly better only: equal votes and equal sums keep the lower index.
        if votes[c] > votes[best] || (votes[c] == votes[best] && sums[c] > sums[best]) {
            best = c;
        }
    }
    Ok(SegmentVote {
        class: best,
        votes,
        mean_probability,
    })
}

/// Votes every segment from per-sample predictions and their `groups` (segment index per sample,
/// as in [`SampleSet::groups`]). Returns one vote per segment 0..n_segments.
pub fn vote_segments(
    groups: &[usize],
    n_segments: usize,
    predictions: &[usize],
    probabilities: Option<&[Vec<f64>]>,
    n_classes: usize,
) -> Result<Vec<SegmentVote>> {
    if groups.len() != predictions.len() || probabilities.is_some_and(|p| p.len() != groups.len()) {
        return Err(Error::InvalidInput(format!(
            "segment vote: {} groups for {} predictions",
            groups.len(),
            predictions.len()
        )));
    }
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); n_segments];
    for (k, &g) in groups.iter().enumerate() {
        let slot = members.get_mut(g).ok_or_else(|| {
            Error::InvalidInput(format!(
                "segment vote: group {g} out of range ({n_segments} segments)"
            ))
        })?;
        slot.push(k);
    }
    members
        .iter()
        .map(|m| {
            let preds: Vec<usize> = m.iter().map(|&k| predictions[k]).collect();
            let probs: Option<Vec<Vec<f64>>> =
                probabilities.map(|p| m.iter().map(|&k| p[k].clone()).collect());
            vote_segment(&preds, probs.as_deref(), n_classes)
        })
        .collect()
}
