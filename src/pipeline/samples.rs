//! Training samples from a labelled dataset (issue 5 item 1): every scene is preprocessed and
//! segmented the way prediction will do it, each segment gets its ground-truth class, and the
//! segments are described.
//!
//! Three dataset layouts are read, detected from what the path holds:
//! - **manifest**: a `manifest.json` written by `pomona synth dataset` (or the folder holding
//!   it). Scenes, trees and the train/test split come from the manifest; each scene's
//!   `scene.json` supplies the per-apple occlusion truth of the blocked-apple classifier.
//! - **labelled scenes**: a folder of clouds (any format the readers accept, searched
//!   recursively) with a per-point `label` (0 apple, 1 branch, 2 leaf, 3 other) and optionally
//!   `instance`. Each scene is its own group; the last `test_fraction` of the scenes (by path)
//!   is the test split.
//! - **class folders**: a folder with sub-folders `apple/`, `branch/`, `leaf/`, each cloud in
//!   them one segment of that class (the way seed 002 stored its samples, Fig. 7). Each file is
//!   its own group; the last `test_fraction` of each class's files (by path) is the test split.
//!   Only the voxel grid and normals of the preprocessing run on such segments.
//!
//! Segments come from ground-truth instances ([`SegmentSource::GroundTruth`]; without an
//! `instance` field, the Euclidean clusters of each class's points) or from the pipeline's own
//! segmentation with each segment labelled by the majority of its points' labels
//! ([`SegmentSource::RegionGrown`]). Every segment records its group (the tree when the manifest
//! knows it, else the scene or file), so cross-validation folds never split a segment or a tree.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use super::model::blocked_cues;
use super::{PipelineParams, preprocess_scene};
use crate::class::Class;
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::features::describe::{SegmentFeatures, describe_segments};
use crate::filter::PreprocessParams;
use crate::search::NeighborIndex;
use crate::segment::{EuclideanParams, euclidean_clusters};
use crate::synth::dataset::{MANIFEST, Manifest, Split};

/// How a dataset is laid out on disk (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DatasetKind {
    /// A `pomona synth dataset` manifest.
    Manifest,
    /// A folder of clouds with per-point labels.
    LabelledScenes,
    /// One sub-folder per class, one cloud per segment.
    ClassFolders,
}

impl DatasetKind {
    /// snake_case name, as in the model's training summary.
    pub fn name(self) -> &'static str {
        match self {
            DatasetKind::Manifest => "manifest",
            DatasetKind::LabelledScenes => "labelled_scenes",
            DatasetKind::ClassFolders => "class_folders",
        }
    }
}

/// Where the segments of a labelled scene come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SegmentSource {
    /// Ground-truth instances (clean segments, as the paper's hand-cut samples).
    #[default]
    GroundTruth,
    /// The pipeline's own segmentation, each segment labelled by majority (what prediction
    /// sees).
    RegionGrown,
}

impl SegmentSource {
    /// snake_case name.
    pub fn name(self) -> &'static str {
        match self {
            SegmentSource::GroundTruth => "ground_truth",
            SegmentSource::RegionGrown => "region_grown",
        }
    }
}

/// Options of [`load_samples`].
#[derive(Debug, Clone, PartialEq)]
pub struct SampleOptions {
    /// Segment source for labelled scenes (ignored for class folders).
    pub source: SegmentSource,
    /// Segments with fewer points with a defined normal after preprocessing are dropped.
    pub min_points: usize,
    /// Region-grown segments whose majority label covers less than this share are dropped.
    pub min_purity: f64,
    /// Test share for layouts without a split of their own.
    pub test_fraction: f64,
}

impl Default for SampleOptions {
    fn default() -> Self {
        SampleOptions {
            source: SegmentSource::GroundTruth,
            min_points: 20,
            min_purity: 0.6,
            test_fraction: 0.3,
        }
    }
}

/// One scene (or, for class folders, one segment file).
#[derive(Debug, Clone, PartialEq)]
pub struct SceneRecord {
    /// The cloud file.
    pub path: PathBuf,
    /// Group id (tree index, or scene/file index when trees are unknown).
    pub group: usize,
    /// Train or test.
    pub split: Split,
    /// Points read.
    pub points_read: usize,
    /// Points after preprocessing.
    pub points: usize,
    /// Segments kept.
    pub segments: usize,
}

/// One described, labelled segment.
#[derive(Debug, Clone)]
pub struct SegmentSample {
    /// Index into [`SampleSet::scenes`].
    pub scene: usize,
    /// Group id (tree, else scene or file): cross-validation never splits a group.
    pub group: usize,
    /// Train or test.
    pub split: Split,
    /// Ground-truth class (the majority label of its points).
    pub class: Class,
    /// Points after preprocessing.
    pub points: usize,
    /// Share of its points carrying the majority label.
    pub purity: f64,
    /// The ground-truth instance covering most of its points, when known.
    pub instance: Option<i32>,
    /// For apples with occlusion truth: visible share of the apple's silhouette.
    pub visible_fraction: Option<f64>,
    /// For apples with occlusion truth: more than 50 % occluded.
    pub blocked: Option<bool>,
    /// For apples: the occlusion cues of the blocked-apple classifier
    /// ([`super::model::blocked_cues`]), computed from the segment's preprocessed points.
    pub cues: Option<Vec<f64>>,
    /// Keypoints and descriptor rows.
    pub features: SegmentFeatures,
}

/// Everything [`load_samples`] found.
#[derive(Debug, Clone)]
pub struct SampleSet {
    /// The dataset path as given.
    pub dataset: PathBuf,
    /// Its layout.
    pub kind: DatasetKind,
    /// Where segments came from.
    pub source: SegmentSource,
    /// What a group is: `tree` (manifest), `scene` or `file`.
    pub grouping: &'static str,
    /// Scenes in load order.
    pub scenes: Vec<SceneRecord>,
    /// Kept segments, scene by scene.
    pub segments: Vec<SegmentSample>,
    /// Segments dropped, by reason (`other` class, `small`, `impure`, `no descriptor`).
    pub dropped: BTreeMap<String, usize>,
}

impl SampleSet {
    /// Segments per tree class ([`Class::TREE`] order) in a split.
    pub fn class_counts(&self, split: Split) -> [usize; 3] {
        let mut n = [0; 3];
        for s in self.segments.iter().filter(|s| s.split == split) {
            if let Some(i) = Class::TREE.iter().position(|&c| c == s.class) {
                n[i] += 1;
            }
        }
        n
    }

    /// Distinct groups in a split.
    pub fn groups(&self, split: Split) -> usize {
        let mut g: Vec<usize> = self
            .scenes
            .iter()
            .filter(|s| s.split == split)
            .map(|s| s.group)
            .collect();
        g.sort_unstable();
        g.dedup();
        g.len()
    }

    /// Scenes in a split.
    pub fn scene_count(&self, split: Split) -> usize {
        self.scenes.iter().filter(|s| s.split == split).count()
    }
}

/// One unit of work: a cloud file with its group, split and (optionally) occlusion truth.
struct Job {
    path: PathBuf,
    truth: Option<PathBuf>,
    group: usize,
    split: Split,
    /// For class folders: the class of the whole file.
    class: Option<Class>,
}

/// The per-apple fields of a synthetic `scene.json` that the blocked-apple model needs.
#[derive(Deserialize)]
struct SceneTruthApples {
    apples: Vec<AppleOcclusion>,
}

#[derive(Deserialize)]
struct AppleOcclusion {
    instance: i32,
    visible_fraction: f64,
    blocked: bool,
}

fn is_cloud_file(p: &Path) -> bool {
    matches!(
        p.extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref(),
        Some("ply" | "pcd" | "xyz" | "txt")
    )
}

fn cloud_files(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut entries: Vec<PathBuf> = rd
        .map(|e| e.map(|e| e.path()).map_err(|e| Error::io(dir, e)))
        .collect::<Result<_>>()?;
    entries.sort();
    for p in entries {
        if p.is_dir() {
            cloud_files(&p, out)?;
        } else if is_cloud_file(&p) {
            out.push(p);
        }
    }
    Ok(())
}

/// Number of test items out of `n`: round(n · fraction), at least one and leaving at least
/// one training item when n ≥ 2 and the fraction is positive (as the synthetic datasets do).
fn test_count(n: usize, fraction: f64) -> usize {
    if n < 2 || fraction <= 0.0 {
        return 0;
    }
    ((n as f64 * fraction).round() as usize).clamp(1, n - 1)
}

fn class_folder(dir: &Path, class: Class) -> Option<PathBuf> {
    let rd = std::fs::read_dir(dir).ok()?;
    rd.filter_map(|e| e.ok().map(|e| e.path())).find(|p| {
        p.is_dir()
            && p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.eq_ignore_ascii_case(class.name()))
    })
}

/// Works out the layout of `dataset` and lists its jobs.
fn plan(dataset: &Path, opts: &SampleOptions) -> Result<(DatasetKind, &'static str, Vec<Job>)> {
    let manifest_path = if dataset.is_dir() {
        let m = dataset.join(MANIFEST);
        m.is_file().then_some(m)
    } else if dataset.is_file() {
        Some(dataset.to_path_buf())
    } else {
        return Err(Error::io(
            dataset,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
        ));
    };
    if let Some(mp) = manifest_path {
        let bytes = std::fs::read(&mp).map_err(|e| Error::io(&mp, e))?;
        let m: Manifest = serde_json::from_slice(&bytes).map_err(|e| Error::Malformed {
            path: mp.clone(),
            format: "dataset manifest",
            detail: e.to_string(),
        })?;
        if m.format != "pomona-synth-dataset" {
            return Err(Error::Unsupported {
                path: mp,
                format: "dataset manifest",
                detail: format!(
                    "format tag {:?}, expected \"pomona-synth-dataset\"",
                    m.format
                ),
            });
        }
        let root = mp.parent().unwrap_or(Path::new("."));
        let jobs = m
            .scenes
            .iter()
            .map(|e| {
                let dir = root.join(&e.path);
                let truth = dir.join("scene.json");
                Job {
                    path: dir.join("scene.ply"),
                    truth: truth.is_file().then_some(truth),
                    group: e.tree,
                    split: e.split,
                    class: None,
                }
            })
            .collect();
        return Ok((DatasetKind::Manifest, "tree", jobs));
    }
    let folders: Vec<(Class, PathBuf)> = Class::TREE
        .iter()
        .filter_map(|&c| class_folder(dataset, c).map(|p| (c, p)))
        .collect();
    if !folders.is_empty() {
        let mut jobs = Vec::new();
        for (c, dir) in folders {
            let mut files = Vec::new();
            cloud_files(&dir, &mut files)?;
            let n_test = test_count(files.len(), opts.test_fraction);
            let n = files.len();
            for (i, f) in files.into_iter().enumerate() {
                jobs.push(Job {
                    path: f,
                    truth: None,
                    group: 0,
                    split: if i + n_test >= n {
                        Split::Test
                    } else {
                        Split::Train
                    },
                    class: Some(c),
                });
            }
        }
        for (i, j) in jobs.iter_mut().enumerate() {
            j.group = i;
        }
        if jobs.is_empty() {
            return Err(Error::InvalidInput(format!(
                "{}: the class folders hold no cloud files",
                dataset.display()
            )));
        }
        return Ok((DatasetKind::ClassFolders, "file", jobs));
    }
    let mut files = Vec::new();
    cloud_files(dataset, &mut files)?;
    if files.is_empty() {
        return Err(Error::InvalidInput(format!(
            "{}: no manifest.json, no apple/branch/leaf folders and no cloud files: not a dataset",
            dataset.display()
        )));
    }
    let n = files.len();
    let n_test = test_count(n, opts.test_fraction);
    let jobs = files
        .into_iter()
        .enumerate()
        .map(|(i, f)| Job {
            path: f,
            truth: None,
            group: i,
            split: if i + n_test >= n {
                Split::Test
            } else {
                Split::Train
            },
            class: None,
        })
        .collect();
    Ok((DatasetKind::LabelledScenes, "scene", jobs))
}

/// The most frequent value and its count (ties: the smallest value).
fn majority(values: impl Iterator<Item = i32>) -> Option<(i32, usize)> {
    let mut counts: BTreeMap<i32, usize> = BTreeMap::new();
    for v in values {
        *counts.entry(v).or_default() += 1;
    }
    let mut best: Option<(i32, usize)> = None;
    for (v, c) in counts {
        if best.is_none_or(|(_, bc)| c > bc) {
            best = Some((v, c));
        }
    }
    best
}

/// A candidate segment before description.
struct Candidate {
    points: Vec<usize>,
    class: Class,
    purity: f64,
    instance: Option<i32>,
}

/// Ground-truth segments of a preprocessed labelled cloud: one per instance id, or, without
/// instances, the Euclidean clusters of each class's points.
fn ground_truth_segments(cloud: &PointCloud, labels: &[i32]) -> Result<Vec<Vec<usize>>> {
    if let Some(inst) = &cloud.instances {
        let mut by: BTreeMap<i32, Vec<usize>> = BTreeMap::new();
        for (i, &k) in inst.iter().enumerate() {
            if k >= 0 {
                by.entry(k).or_default().push(i);
            }
        }
        return Ok(by.into_values().collect());
    }
    let index = NeighborIndex::from_cloud(cloud)?;
    let params = EuclideanParams {
        min_size: 1,
        max_size: usize::MAX,
        ..EuclideanParams::default()
    };
    let mut out = Vec::new();
    for c in Class::TREE {
        let subset: Vec<usize> = (0..cloud.len()).filter(|&i| labels[i] == c.id()).collect();
        if subset.is_empty() {
            continue;
        }
        let seg = euclidean_clusters(cloud, &index, Some(&subset), &params)?;
        out.extend(seg.clusters);
    }
    Ok(out)
}

/// Output of one job.
struct JobResult {
    record: SceneRecord,
    segments: Vec<SegmentSample>,
    dropped: BTreeMap<String, usize>,
}

fn load_truth(path: &Path) -> Result<BTreeMap<i32, (f64, bool)>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let t: SceneTruthApples = serde_json::from_slice(&bytes).map_err(|e| Error::Malformed {
        path: path.to_path_buf(),
        format: "scene truth JSON",
        detail: e.to_string(),
    })?;
    Ok(t.apples
        .into_iter()
        .map(|a| (a.instance, (a.visible_fraction, a.blocked)))
        .collect())
}

fn run_job(
    scene: usize,
    job: &Job,
    pipeline: &PipelineParams,
    opts: &SampleOptions,
) -> Result<JobResult> {
    let raw = crate::io::read_cloud(&job.path)?;
    let points_read = raw.len();
    let named = |e: Error| match e {
        Error::InvalidInput(m) => Error::InvalidInput(format!("{}: {m}", job.path.display())),
        Error::InvalidParameter(m) => {
            Error::InvalidParameter(format!("{}: {m}", job.path.display()))
        }
        Error::Empty { detail, .. } => Error::Empty {
            path: job.path.clone(),
            detail,
        },
        other => other,
    };
    let mut dropped: BTreeMap<String, usize> = BTreeMap::new();
    let (cloud, candidates) = if let Some(class) = job.class {
        // A class-folder file is one segment: only down-sample and estimate normals.
        let mut p = pipeline.clone();
        p.preprocess = PreprocessParams {
            depth: None,
            sor: None,
            ..pipeline.preprocess
        };
        let (cloud, _, _) = preprocess_scene(&raw, &p).map_err(named)?;
        let all: Vec<usize> = (0..cloud.len()).collect();
        (
            cloud,
            vec![Candidate {
                points: all,
                class,
                purity: 1.0,
                instance: None,
            }],
        )
    } else {
        if raw.labels.is_none() {
            return Err(Error::Unsupported {
                path: job.path.clone(),
                format: "labelled scene",
                detail: "the cloud has no per-point `label` field".into(),
            });
        }
        let (cloud, _, _) = preprocess_scene(&raw, pipeline).map_err(named)?;
        let labels = cloud.labels.clone().unwrap_or_default();
        let segments = match opts.source {
            SegmentSource::GroundTruth => ground_truth_segments(&cloud, &labels).map_err(named)?,
            SegmentSource::RegionGrown => {
                let index = NeighborIndex::from_cloud(&cloud).map_err(named)?;
                pipeline
                    .segment
                    .run(&cloud, &index)
                    .map_err(named)?
                    .clusters
            }
        };
        let mut cands = Vec::new();
        for points in segments {
            let Some((label, count)) = majority(points.iter().map(|&i| labels[i])) else {
                continue;
            };
            let instance = cloud
                .instances
                .as_ref()
                .and_then(|inst| majority(points.iter().map(|&i| inst[i])))
                .map(|(k, _)| k)
                .filter(|&k| k >= 0);
            match Class::from_id(label) {
                Some(class) if class != Class::Other => cands.push(Candidate {
                    purity: count as f64 / points.len() as f64,
                    points,
                    class,
                    instance,
                }),
                _ => *dropped.entry("other class".into()).or_default() += 1,
            }
        }
        (cloud, cands)
    };
    // A point counts when its normal is defined (every descriptor but ESF needs normals, and
    // a sparse segment has many undefined ones).
    let defined = |i: usize| {
        cloud
            .normals
            .as_ref()
            .is_none_or(|n| n[i].iter().all(|v| v.is_finite()))
    };
    let mut kept = Vec::new();
    for c in candidates {
        if c.points.iter().filter(|&&i| defined(i)).count() < opts.min_points {
            *dropped.entry("small".into()).or_default() += 1;
        } else if c.purity < opts.min_purity {
            *dropped.entry("impure".into()).or_default() += 1;
        } else {
            kept.push(c);
        }
    }
    let point_lists: Vec<Vec<usize>> = kept.iter().map(|c| c.points.clone()).collect();
    let feats: Vec<Option<SegmentFeatures>> =
        match describe_segments(&cloud, &point_lists, &pipeline.describe) {
            Ok(f) => f.into_iter().map(Some).collect(),
            // One segment the descriptor cannot handle fails the whole call; describe the
            // segments one by one then, and drop the ones that fail.
            Err(e) => {
                let one: Vec<Option<SegmentFeatures>> = point_lists
                    .par_iter()
                    .map(|seg| {
                        describe_segments(&cloud, std::slice::from_ref(seg), &pipeline.describe)
                            .ok()
                            .and_then(|mut v| v.pop())
                    })
                    .collect();
                // Not a problem of some segments but of the scene or the parameters.
                if one.iter().all(Option::is_none) {
                    return Err(named(e));
                }
                one
            }
        };
    let truth = match &job.truth {
        Some(t) => Some(load_truth(t)?),
        None => None,
    };
    let mut segments = Vec::new();
    for (c, f) in kept.into_iter().zip(feats) {
        let Some(f) = f.filter(|f| !f.rows.is_empty()) else {
            *dropped.entry("no descriptor".into()).or_default() += 1;
            continue;
        };
        let occl = (c.class == Class::Apple)
            .then(|| {
                c.instance
                    .and_then(|k| truth.as_ref().and_then(|t| t.get(&k).copied()))
            })
            .flatten();
        segments.push(SegmentSample {
            scene,
            group: job.group,
            split: job.split,
            class: c.class,
            points: c.points.len(),
            purity: c.purity,
            instance: c.instance,
            visible_fraction: occl.map(|o| o.0),
            blocked: occl.map(|o| o.1),
            cues: (c.class == Class::Apple).then(|| blocked_cues(&cloud, &c.points)),
            features: f,
        });
    }
    Ok(JobResult {
        record: SceneRecord {
            path: job.path.clone(),
            group: job.group,
            split: job.split,
            points_read,
            points: cloud.len(),
            segments: segments.len(),
        },
        segments,
        dropped,
    })
}

/// Progress callback of [`load_samples`]: (scenes done, scenes in total), called from worker
/// threads.
pub type SampleProgress<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// Reads a dataset (any of the three layouts), preprocesses, segments and describes every
/// scene (scenes in parallel), and returns the labelled segments. Errors name the file.
pub fn load_samples(
    dataset: &Path,
    pipeline: &PipelineParams,
    opts: &SampleOptions,
    progress: Option<SampleProgress>,
) -> Result<SampleSet> {
    if !(0.0..1.0).contains(&opts.test_fraction) {
        return Err(Error::InvalidParameter(format!(
            "test fraction {} must be in [0, 1)",
            opts.test_fraction
        )));
    }
    let (kind, grouping, jobs) = plan(dataset, opts)?;
    let done = AtomicUsize::new(0);
    let total = jobs.len();
    let results: Vec<JobResult> = jobs
        .par_iter()
        .enumerate()
        .map(|(i, job)| {
            let r = run_job(i, job, pipeline, opts);
            let d = done.fetch_add(1, Ordering::Relaxed) + 1;
            if let Some(p) = progress {
                p(d, total);
            }
            r
        })
        .collect::<Result<_>>()?;
    let mut set = SampleSet {
        dataset: dataset.to_path_buf(),
        kind,
        source: if kind == DatasetKind::ClassFolders {
            SegmentSource::GroundTruth
        } else {
            opts.source
        },
        grouping,
        scenes: Vec::with_capacity(results.len()),
        segments: Vec::new(),
        dropped: BTreeMap::new(),
    };
    for r in results {
        set.scenes.push(r.record);
        set.segments.extend(r.segments);
        for (k, v) in r.dropped {
            *set.dropped.entry(k).or_default() += v;
        }
    }
    Ok(set)
}
