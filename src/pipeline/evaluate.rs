//! Test-set evaluation of trained models, as the plain data [`crate::report`] takes: a model's
//! segment predictions and per-class scores on the held-out split of a dataset, and the
//! picture data of one classified test scene with its fitted fruits.
//!
//! This is the orchestration behind `pomona report` and the experiments: models and datasets
//! are read here (through [`super::model`], [`super::samples`] and [`super::fruits`]); the
//! report module below never touches a model.

use std::path::Path;

use super::PipelineParams;
use super::fruits::{FruitOptions, find_fruits};
use super::model::{BLOCKED_LABELS, Model};
use super::samples::{SampleOptions, SampleProgress, SampleSet, load_samples};
use crate::class::Class;
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::metrics::ConfusionMatrix;
use crate::report::{FruitOutline, SceneView, ScoredSet};
use crate::synth::dataset::Split;

/// The test segments of `samples` whose class the model knows, scored by `model`.
/// Truth and predictions are indices into `model.classes`; scores are the model's per-class
/// segment scores (mean over the segment's keypoint rows). Errors when the split holds no
/// segment of a known class.
pub fn score_split(
    model: &Model,
    samples: &SampleSet,
    split: Split,
    name: &str,
) -> Result<ScoredSet> {
    let segs: Vec<_> = samples
        .segments
        .iter()
        .filter(|s| s.split == split && model.classes.contains(&s.class))
        .collect();
    if segs.is_empty() {
        return Err(Error::InvalidInput(format!(
            "{}: no {split:?} segment of the model's classes ({})",
            samples.dataset.display(),
            model
                .classes
                .iter()
                .map(|c| c.name())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let feats: Vec<_> = segs.iter().map(|s| s.features.clone()).collect();
    let preds = model.classify_segments(&feats)?;
    let pos = |c: Class| model.classes.iter().position(|&m| m == c).unwrap_or(0);
    Ok(ScoredSet {
        name: name.to_string(),
        truth: segs.iter().map(|s| pos(s.class)).collect(),
        predicted: preds.iter().map(|p| pos(p.class)).collect(),
        scores: preds.iter().map(|p| p.scores.clone()).collect(),
        facts: vec![
            (
                "descriptor".into(),
                model.pipeline.describe.descriptor.to_string(),
            ),
            ("classifier".into(), model.classifier.name().to_string()),
            ("dimension".into(), model.training.sample_dim.to_string()),
        ],
    })
}

/// The blocked-apple model on the test apples with occlusion truth: classes
/// (blocked, unblocked). `None` when the model has no blocked classifier or no such apple exists.
pub fn score_blocked(
    model: &Model,
    samples: &SampleSet,
    split: Split,
    name: &str,
) -> Result<Option<ScoredSet>> {
    if model.blocked.is_none() {
        return Ok(None);
    }
    let apples: Vec<_> = samples
        .segments
        .iter()
        .filter(|s| s.split == split && s.class == Class::Apple && s.blocked.is_some())
        .collect();
    if apples.is_empty() {
        return Ok(None);
    }
    let feats: Vec<_> = apples.iter().map(|s| s.features.clone()).collect();
    let cues: Vec<Vec<f64>> = apples
        .iter()
        .map(|s| s.cues.clone().unwrap_or_default())
        .collect();
    let Some(preds) = model.classify_blocked_with_cues(&feats, &cues)? else {
        return Ok(None);
    };
    // BLOCKED_LABELS = [0 = blocked, 1 = unblocked]: index 0 is blocked.
    debug_assert_eq!(BLOCKED_LABELS, [0, 1]);
    Ok(Some(ScoredSet {
        name: name.to_string(),
        truth: apples
            .iter()
            .map(|s| usize::from(!s.blocked.unwrap_or(false)))
            .collect(),
        predicted: preds.iter().map(|p| usize::from(!p.blocked)).collect(),
        scores: preds.iter().map(|p| p.scores.clone()).collect(),
        facts: Vec::new(),
    }))
}

/// Loads the segments of `dataset` as `pipeline` produces them (ground-truth segments by
/// default), reporting (scenes done, total) to `progress`.
pub fn load_dataset(
    dataset: &Path,
    pipeline: &PipelineParams,
    progress: Option<SampleProgress>,
) -> Result<SampleSet> {
    load_samples(dataset, pipeline, &SampleOptions::default(), progress)
}

/// The first test scene of `samples` (in dataset order), if any.
pub fn first_test_scene(samples: &SampleSet) -> Option<&Path> {
    samples
        .scenes
        .iter()
        .find(|s| s.split == Split::Test)
        .map(|s| s.path.as_path())
}

/// Classifies `cloud` with `model`, fits its fruits, and returns the picture data: every input
/// point with its predicted class (metres) and the fitted spheres.
pub fn classified_scene(cloud: &PointCloud, model: &Model, caption: &str) -> Result<SceneView> {
    let found = find_fruits(cloud, Some(model), &FruitOptions::default())?;
    let labels = found
        .prediction
        .as_ref()
        .map(|p| p.labels.clone())
        .ok_or_else(|| Error::InvalidInput("fruit search returned no class prediction".into()))?;
    let scale = match found.units {
        super::Units::Millimetres => 1e-3,
        _ => 1.0,
    };
    Ok(SceneView {
        caption: caption.to_string(),
        positions: cloud
            .positions
            .iter()
            .map(|p| p.map(|v| v * scale))
            .collect(),
        classes: labels
            .iter()
            .map(|&l| Class::from_id(l).filter(|c| *c != Class::Other))
            .collect(),
        fruits: found
            .fruits
            .iter()
            .map(|f| FruitOutline {
                centre: f.center,
                radius: f.radius,
            })
            .collect(),
    })
}

/// Per-point confusion of predicted against true labels (both [`Class`] ids), over the points
/// whose truth is a tree class (apple, branch, leaf): rows and columns are class ids 0–3, so a
/// tree point left `other` counts against recall. Errors when the lengths differ.
pub fn point_confusion(truth: &[i32], predicted: &[i32]) -> Result<ConfusionMatrix> {
    if truth.len() != predicted.len() {
        return Err(Error::InvalidInput(format!(
            "{} true labels for {} predicted",
            truth.len(),
            predicted.len()
        )));
    }
    let mut cm = ConfusionMatrix::new(4)?;
    for (&t, &p) in truth.iter().zip(predicted) {
        if matches!(
            Class::from_id(t),
            Some(Class::Apple | Class::Branch | Class::Leaf)
        ) {
            let p = Class::from_id(p).unwrap_or(Class::Other);
            cm.record(t as usize, p.id() as usize)?;
        }
    }
    Ok(cm)
}
