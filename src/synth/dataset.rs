//! Datasets of many scenes: `trees × views` scenes with a manifest, split into train and test by
//! tree (a tree's views are never on both sides).

use super::kinect::{KinectParams, Lighting};
use super::orchard::{self, OrchardParams, ViewParams};
use super::output::{write_json, write_scene_with};
use super::tree::TreeParams;
use super::vecmath::sub_seed;
use crate::error::{Error, Result};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Manifest file name.
pub const MANIFEST: &str = "manifest.json";

/// Parameters of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetParams {
    /// Master seed.
    pub seed: u64,
    /// Number of trees.
    pub trees: usize,
    /// Views per tree.
    pub views: usize,
    /// Fraction of trees (the last ones) in the test split.
    pub test_fraction: f64,
    /// Fraction of points kept per scene (see [`OrchardParams::keep_fraction`]).
    pub keep_fraction: f64,
    /// Tree generator parameters shared by all trees.
    pub tree: TreeParams,
    /// Sensor model.
    pub kinect: KinectParams,
    /// Range of camera distances (m).
    pub distance_range: [f64; 2],
    /// Integer factor the pictures are shrunk by (1 = full resolution).
    pub picture_scale: usize,
}

impl Default for DatasetParams {
    fn default() -> Self {
        DatasetParams {
            seed: 1,
            trees: 8,
            views: 2,
            test_fraction: 0.3,
            keep_fraction: 1.0,
            tree: TreeParams::default(),
            kinect: KinectParams::default(),
            distance_range: [0.8, 2.0],
            picture_scale: 1,
        }
    }
}

/// Train or test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Training trees.
    Train,
    /// Held-out trees.
    Test,
}

/// One scene of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ManifestEntry {
    /// Scene directory relative to the dataset root.
    pub path: String,
    /// Tree index.
    pub tree: usize,
    /// View index.
    pub view: usize,
    /// Split of the tree.
    pub split: Split,
    /// Lighting of the view.
    pub lighting: Lighting,
    /// Camera distance to the trunk axis (m).
    pub distance: f64,
    /// Camera azimuth (degrees).
    pub azimuth_deg: f64,
    /// Tree seed.
    pub tree_seed: u64,
    /// View seed.
    pub view_seed: u64,
    /// Points written.
    pub points: usize,
    /// Apples in the scene.
    pub apples: usize,
    /// Apples with at least one point written.
    pub apples_seen: usize,
}

/// The dataset manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format tag.
    pub format: String,
    /// Format version.
    pub version: u32,
    /// Generation parameters.
    pub params: DatasetParams,
    /// Trees in the training split.
    pub train_trees: Vec<usize>,
    /// Trees in the test split.
    pub test_trees: Vec<usize>,
    /// Every scene.
    pub scenes: Vec<ManifestEntry>,
}

impl DatasetParams {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if self.trees == 0 || self.views == 0 {
            return Err(Error::InvalidParameter(format!(
                "a dataset needs at least one tree and one view (got {} trees, {} views)",
                self.trees, self.views
            )));
        }
        if !(0.0..1.0).contains(&self.test_fraction) {
            return Err(Error::InvalidParameter(format!(
                "test fraction {} must be in [0, 1)",
                self.test_fraction
            )));
        }
        Ok(())
    }

    /// Number of test trees: `round(trees · test_fraction)`, at least 1 and leaving at least one
    /// training tree when there are two or more trees and the fraction is positive.
    pub fn test_count(&self) -> usize {
        if self.trees < 2 || self.test_fraction <= 0.0 {
            return 0;
        }
        ((self.trees as f64 * self.test_fraction).round() as usize).clamp(1, self.trees - 1)
    }

    /// Split of tree `t`: the last [`test_count`](Self::test_count) trees are test.
    pub fn split_of(&self, t: usize) -> Split {
        if t + self.test_count() >= self.trees {
            Split::Test
        } else {
            Split::Train
        }
    }

    /// The parameters of scene `(tree, view)`. Views of a tree are spread around it (view `v`
    /// at `v · 360° / views` plus a jitter of ±35°), and lighting alternates so that both
    /// conditions appear in both splits.
    pub fn scene(&self, tree: usize, view: usize) -> OrchardParams {
        let ts = orchard::tree_seed(self.seed, tree as u64);
        let vs = orchard::view_seed(ts, view as u64);
        let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(vs, 0x6461_7461, 0));
        let az = 360.0 * view as f64 / self.views as f64 + rng.random_range(-35.0..35.0);
        let lighting = if (tree + view).is_multiple_of(2) {
            Lighting::FrontLit
        } else {
            Lighting::BackLit
        };
        OrchardParams {
            tree_seed: ts,
            view_seed: vs,
            tree: self.tree.clone(),
            kinect: self.kinect.clone(),
            view: ViewParams {
                distance_range: self.distance_range,
                azimuth_deg: Some(az),
                lighting: Some(lighting),
                ..ViewParams::default()
            },
            keep_fraction: self.keep_fraction,
        }
    }
}

/// Generates and writes every scene under `dir` (`tree-TTTT/view-V/`) and the manifest.
/// `progress` is called after each scene with its entry.
pub fn write_dataset(
    dir: &Path,
    params: &DatasetParams,
    mut progress: impl FnMut(&ManifestEntry),
) -> Result<Manifest> {
    params.validate()?;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut scenes = Vec::new();
    for t in 0..params.trees {
        for v in 0..params.views {
            let sp = params.scene(t, v);
            let scene = orchard::generate(&sp)?;
            let rel = format!("tree-{t:04}/view-{v}");
            write_scene_with(&dir.join(&rel), &scene, params.picture_scale)?;
            let s = &scene.truth.sensor;
            let entry = ManifestEntry {
                path: rel,
                tree: t,
                view: v,
                split: params.split_of(t),
                lighting: s.light.lighting,
                distance: s.distance,
                azimuth_deg: s.azimuth_deg,
                tree_seed: sp.tree_seed,
                view_seed: sp.view_seed,
                points: scene.cloud.len(),
                apples: scene.truth.apples.len(),
                apples_seen: scene
                    .truth
                    .apples
                    .iter()
                    .filter(|a| a.points_kept > 0)
                    .count(),
            };
            progress(&entry);
            scenes.push(entry);
        }
    }
    let (train_trees, test_trees): (Vec<usize>, Vec<usize>) =
        (0..params.trees).partition(|&t| params.split_of(t) == Split::Train);
    let manifest = Manifest {
        format: "pomona-synth-dataset".into(),
        version: 1,
        params: params.clone(),
        train_trees,
        test_trees,
        scenes,
    };
    write_json(&dir.join(MANIFEST), &manifest)?;
    Ok(manifest)
}
