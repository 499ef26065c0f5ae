//! Leaf versus stem on the real maize scans of `../shared/data/real/corn` (issue 6 item 4).
//!
//! Used by `cargo run --release --example experiment -- corn` (which writes
//! `experiments/results/corn.md`) and by `tests/corn_real.rs` (a faster check of the same code).
//! Nothing here is shipped data: the scans are read from `../shared` at run time.
//!
//! **Data.** Twelve plants scanned on 28.2.23 (`<n>/<date>_<n>_edited.txt`, x y z r g b, row
//! aligned with `<date>_<n>_edited_no_rgb_labeled.txt`, x y z organ-instance id) and two plants
//! scanned on 15.2.23 (`15.2.23_<n>_labeled.ply`, CloudCompare `scalar_Classification`
//! 1 = leaf, 2 = stem).
//!
//! **Which instance is the stem.** Label3DMaize numbers the organs of a plant starting with the
//! stem, so instance 1 is the stem and every other instance a leaf. We do not take that on
//! trust: for every plant the loader checks that instance 1 is elongated and upright, i.e. the
//! principal axis of its points (largest PCA eigenvector) is within 25° of the vertical z axis
//! and its length (√λ₂) is at least 2.5 times its cross-section (√(λ₀+λ₁)); a plant that fails
//! is an error, not a silent relabel. Measured on the 12 plants: |e_z| of instance 1 is 0.93 to
//! 1.00 and its elongation 3.5 to 6.4. The check alone would not identify the stem (upright
//! young leaves at the top of the whorl also pass it), which is why the id is used and the
//! geometry only guards it. The 15.2.23 plants carry the stem class explicitly.
//!
//! **Split.** By plant, never by point: train on the 28.2.23 plants 1, 2, 3, 6, 7, 9; test on
//! 28.2.23 plants 11, 13, 14, 15, 16, 18 and both 15.2.23 plants 19, 20.
//!
//! **Features.** Per point, on the full-resolution cloud: PCA normals from kNN(20) aligned with
//! +z (as the e1 oracle), the 39-D Color-FPFH (Open3D FPFH with Radius(0.02 m), blocks divided
//! by their sums, the point's own RGB and HSI), and two ablations: FPFH-33 alone and the 6
//! colour values alone. Training takes at most `train_points_per_plant` points per plant, drawn
//! with a fixed seed; every point of the test plants is classified (or every `test_stride`-th).
//! Scaling to [−1, 1] is fitted on the training rows only; RBF C-SVC with C = 8, γ = 0.05 (the
//! values of the e2 LIBSVM oracle on this data; no tuning on test plants).

use pomona::classify::{ScaleMethod, Scaler, SvmModel, SvmParams};
use pomona::cloud::PointCloud;
use pomona::features::color_fpfh::{ColorFpfhParams, compute_color_fpfh};
use pomona::features::fpfh::{FpfhConvention, FpfhParams};
use pomona::metrics::{ConfusionMatrix, average_precision};
use pomona::normals::{NormalFill, NormalParams, Orientation, estimate_normals_in_place};
use pomona::search::{NeighborIndex, Search};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

/// Parameters of [`run`].
#[derive(Debug, Clone)]
pub struct CornParams {
    /// Seed of the training subsample.
    pub seed: u64,
    /// Training points drawn per training plant (stratified by class, proportional).
    pub train_points_per_plant: usize,
    /// Classify every `test_stride`-th point of each test plant (1 = all).
    pub test_stride: usize,
    /// Normal neighbourhood size.
    pub normals_k: usize,
    /// FPFH radius, metres.
    pub fpfh_radius: f64,
    /// SVM C.
    pub c: f64,
    /// SVM γ.
    pub gamma: f64,
}

impl Default for CornParams {
    fn default() -> Self {
        CornParams {
            seed: 7,
            train_points_per_plant: 700,
            test_stride: 1,
            normals_k: 20,
            fpfh_radius: 0.02,
            c: 8.0,
            gamma: 0.05,
        }
    }
}

/// The plants used for training.
pub const TRAIN_PLANTS: [&str; 6] = [
    "28.2.23/1",
    "28.2.23/2",
    "28.2.23/3",
    "28.2.23/6",
    "28.2.23/7",
    "28.2.23/9",
];
/// The plants used for testing.
pub const TEST_PLANTS: [&str; 8] = [
    "28.2.23/11",
    "28.2.23/13",
    "28.2.23/14",
    "28.2.23/15",
    "28.2.23/16",
    "28.2.23/18",
    "15.2.23/19",
    "15.2.23/20",
];

/// One plant: its coloured cloud (with normals once described) and the stem flag per point.
pub struct Plant {
    /// `date/number`.
    pub name: String,
    /// Points and colours.
    pub cloud: PointCloud,
    /// True for stem points.
    pub stem: Vec<bool>,
}

fn read(path: &Path) -> Result<PointCloud, String> {
    pomona::io::read_cloud(path).map_err(|e| e.to_string())
}

/// PCA of a point set: (unit principal axis, √λ_max, √(λ_mid + λ_min)).
fn principal_axis(points: &[[f64; 3]]) -> ([f64; 3], f64, f64) {
    let n = points.len().max(1) as f64;
    let mut mu = [0.0; 3];
    for p in points {
        (0..3).for_each(|k| mu[k] += p[k] / n);
    }
    let mut c = nalgebra::Matrix3::<f64>::zeros();
    for p in points {
        let d = nalgebra::Vector3::new(p[0] - mu[0], p[1] - mu[1], p[2] - mu[2]);
        c += d * d.transpose() / n;
    }
    let eig = c.symmetric_eigen();
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let v = eig.eigenvectors.column(idx[2]);
    let l = |i: usize| eig.eigenvalues[idx[i]].max(0.0);
    ([v[0], v[1], v[2]], l(2).sqrt(), (l(0) + l(1)).sqrt())
}

/// Loads one plant of `corn` (`date/number`), identifying the stem as described in the module
/// docs. Errors name the file.
pub fn load_plant(corn: &Path, name: &str) -> Result<Plant, String> {
    let (date, number) = name
        .split_once('/')
        .ok_or_else(|| format!("plant name {name} is not date/number"))?;
    let dir = corn.join(date).join(number);
    if date == "15.2.23" {
        let path = dir.join(format!("{date}_{number}_labeled.ply"));
        let cloud = read(&path)?;
        let labels = cloud
            .labels
            .clone()
            .ok_or_else(|| format!("{}: no scalar_Classification labels", path.display()))?;
        if cloud.colors.is_none() {
            return Err(format!("{}: no colours", path.display()));
        }
        let stem = labels.iter().map(|&l| l == 2).collect();
        return Ok(Plant {
            name: name.to_string(),
            cloud,
            stem,
        });
    }
    let rgb_path = dir.join(format!("{date}_{number}_edited.txt"));
    let lab_path = dir.join(format!("{date}_{number}_edited_no_rgb_labeled.txt"));
    let cloud = read(&rgb_path)?;
    let labelled = read(&lab_path)?;
    if cloud.colors.is_none() {
        return Err(format!("{}: no colours", rgb_path.display()));
    }
    if cloud.len() != labelled.len() {
        return Err(format!(
            "{} has {} rows but {} has {}",
            rgb_path.display(),
            cloud.len(),
            lab_path.display(),
            labelled.len()
        ));
    }
    for (i, (a, b)) in cloud.positions.iter().zip(&labelled.positions).enumerate() {
        if (0..3).any(|k| (a[k] - b[k]).abs() > 1e-5) {
            return Err(format!(
                "{} row {i} is not the same point as in {}",
                lab_path.display(),
                rgb_path.display()
            ));
        }
    }
    let ids = labelled
        .labels
        .clone()
        .ok_or_else(|| format!("{}: no instance column", lab_path.display()))?;
    let stem: Vec<bool> = ids.iter().map(|&l| l == 1).collect();
    let stem_pts: Vec<[f64; 3]> = cloud
        .positions
        .iter()
        .zip(&stem)
        .filter(|(_, s)| **s)
        .map(|(p, _)| *p)
        .collect();
    if stem_pts.len() < 10 {
        return Err(format!(
            "{}: instance 1 (the stem) has only {} points",
            lab_path.display(),
            stem_pts.len()
        ));
    }
    let (axis, len, cross) = principal_axis(&stem_pts);
    let upright = axis[2].abs() >= 25f64.to_radians().cos();
    if !upright || len < 2.5 * cross {
        return Err(format!(
            "{}: instance 1 does not look like a stem (axis {axis:?}, length {len:.3}, \
             cross-section {cross:.3})",
            lab_path.display()
        ));
    }
    Ok(Plant {
        name: name.to_string(),
        cloud,
        stem,
    })
}

/// Which columns of the 39-D Color-FPFH a variant uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// All 39.
    ColorFpfh,
    /// The 33 FPFH bins.
    Fpfh,
    /// The 6 colour values (RGB, HSI).
    Color,
}

impl Variant {
    /// All variants, the paper's descriptor first.
    pub const ALL: [Variant; 3] = [Variant::ColorFpfh, Variant::Fpfh, Variant::Color];

    /// Display name.
    pub fn name(self) -> &'static str {
        match self {
            Variant::ColorFpfh => "Color-FPFH (39)",
            Variant::Fpfh => "FPFH (33)",
            Variant::Color => "colour only (6)",
        }
    }

    fn columns(self) -> std::ops::Range<usize> {
        match self {
            Variant::ColorFpfh => 0..39,
            Variant::Fpfh => 6..39,
            Variant::Color => 0..6,
        }
    }
}

/// Normals and the 39-D Color-FPFH of every point of `plant`.
pub fn describe(plant: &mut Plant, params: &CornParams) -> Result<Vec<[f64; 39]>, String> {
    let index = NeighborIndex::new(&plant.cloud.positions).map_err(|e| e.to_string())?;
    let np = NormalParams {
        search: Search::Knn(params.normals_k),
        orientation: Orientation::AlignWith([0.0, 0.0, 1.0]),
        fill: NormalFill::Open3dCompat,
    };
    estimate_normals_in_place(&mut plant.cloud, &index, &np)
        .map_err(|e| format!("{}: {e}", plant.name))?;
    let cp = ColorFpfhParams {
        fpfh: FpfhParams {
            search: Search::Radius(params.fpfh_radius),
            convention: FpfhConvention::Open3d,
            keep_spfh: false,
        },
        ..ColorFpfhParams::default()
    };
    let all: Vec<usize> = (0..plant.cloud.len()).collect();
    let r = compute_color_fpfh(&plant.cloud, &index, &all, &cp)
        .map_err(|e| format!("{}: {e}", plant.name))?;
    Ok(r.descriptors)
}

/// Results of one variant on the test plants.
#[derive(Debug, Clone)]
pub struct VariantResult {
    /// Which variant.
    pub variant: Variant,
    /// Confusion matrix over every classified test point, classes (leaf, stem).
    pub confusion: ConfusionMatrix,
    /// AP of stem (score = decision value for stem) and of leaf.
    pub ap: [f64; 2],
    /// Per test plant: (name, points, accuracy).
    pub per_plant: Vec<(String, usize, f64)>,
    /// Support vectors.
    pub n_sv: usize,
    /// Training seconds.
    pub train_s: f64,
    /// Truth and per-class scores of every test point (for P-R plots).
    pub truth: Vec<usize>,
    /// Predicted class per test point.
    pub predicted: Vec<usize>,
    /// Scores [leaf, stem] per test point.
    pub scores: Vec<Vec<f64>>,
}

/// Everything [`run`] measured.
#[derive(Debug, Clone)]
pub struct CornResult {
    /// (name, points, stem points) of each training plant.
    pub train: Vec<(String, usize, usize)>,
    /// (name, points, stem points) of each test plant.
    pub test: Vec<(String, usize, usize)>,
    /// Training rows used.
    pub train_rows: usize,
    /// One entry per variant.
    pub variants: Vec<VariantResult>,
    /// Seconds spent reading and describing.
    pub describe_s: f64,
}

/// Runs the experiment on the corn folder `corn` (= `../shared/data/real/corn`).
pub fn run(corn: &Path, params: &CornParams) -> Result<CornResult, String> {
    let t0 = std::time::Instant::now();
    type Described = Vec<(Plant, Vec<[f64; 39]>)>;
    let load = |names: &[&str]| -> Result<Described, String> {
        names
            .iter()
            .map(|n| {
                let mut p = load_plant(corn, n)?;
                let d = describe(&mut p, params)?;
                Ok((p, d))
            })
            .collect()
    };
    let train = load(&TRAIN_PLANTS)?;
    let test = load(&TEST_PLANTS)?;
    let describe_s = t0.elapsed().as_secs_f64();
    let summary = |set: &[(Plant, Vec<[f64; 39]>)]| {
        set.iter()
            .map(|(p, _)| {
                (
                    p.name.clone(),
                    p.cloud.len(),
                    p.stem.iter().filter(|&&s| s).count(),
                )
            })
            .collect::<Vec<_>>()
    };

    // Training subsample: per plant, per class, proportional, seeded.
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut train_idx: Vec<(usize, usize)> = Vec::new();
    for (pi, (p, _)) in train.iter().enumerate() {
        let n = p.cloud.len();
        let take = params.train_points_per_plant.min(n);
        for class in [false, true] {
            let mut rows: Vec<usize> = (0..n).filter(|&i| p.stem[i] == class).collect();
            let k = ((rows.len() as f64 / n as f64) * take as f64).round() as usize;
            rows.shuffle(&mut rng);
            rows.truncate(k.max(1).min(rows.len()));
            rows.sort_unstable();
            train_idx.extend(rows.into_iter().map(|i| (pi, i)));
        }
    }
    let labels: Vec<i32> = train_idx
        .iter()
        .map(|&(pi, i)| i32::from(train[pi].0.stem[i]))
        .collect();

    let mut variants = Vec::new();
    for v in Variant::ALL {
        let cols = v.columns();
        let rows: Vec<Vec<f64>> = train_idx
            .iter()
            .map(|&(pi, i)| train[pi].1[i][cols.clone()].to_vec())
            .collect();
        let scaler = Scaler::fit(&rows, ScaleMethod::default()).map_err(|e| e.to_string())?;
        let scaled = scaler.transform(&rows).map_err(|e| e.to_string())?;
        let t = std::time::Instant::now();
        let svm = SvmModel::train(
            &scaled,
            &labels,
            &SvmParams {
                c: params.c,
                gamma: Some(params.gamma),
                // Stems are ~12 % of the points: balanced weights n / (2·n_c) keep the SVM from
                // calling everything leaf (unweighted it found no stem point at all).
                class_weights: balanced_weights(&labels),
                ..SvmParams::default()
            },
        )
        .map_err(|e| e.to_string())?;
        let train_s = t.elapsed().as_secs_f64();
        let stem_pos = svm
            .classes
            .iter()
            .position(|&c| c == 1)
            .ok_or("the training set has no stem point")?;
        let mut truth = Vec::new();
        let mut predicted = Vec::new();
        let mut scores = Vec::new();
        let mut per_plant = Vec::new();
        for (p, d) in &test {
            let rows: Vec<Vec<f64>> = (0..p.cloud.len())
                .step_by(params.test_stride.max(1))
                .map(|i| d[i][cols.clone()].to_vec())
                .collect();
            let truth_p: Vec<usize> = (0..p.cloud.len())
                .step_by(params.test_stride.max(1))
                .map(|i| usize::from(p.stem[i]))
                .collect();
            let scaled = scaler.transform(&rows).map_err(|e| e.to_string())?;
            let preds = svm.predict_many(&scaled).map_err(|e| e.to_string())?;
            let mut correct = 0;
            for (pr, &t) in preds.iter().zip(&truth_p) {
                let stem_score = pr.scores[stem_pos];
                let pred = usize::from(pr.label == 1);
                correct += usize::from(pred == t);
                truth.push(t);
                predicted.push(pred);
                scores.push(vec![-stem_score, stem_score]);
            }
            per_plant.push((
                p.name.clone(),
                truth_p.len(),
                correct as f64 / truth_p.len().max(1) as f64,
            ));
        }
        let confusion =
            ConfusionMatrix::from_labels(&truth, &predicted, 2).map_err(|e| e.to_string())?;
        let y_stem: Vec<bool> = truth.iter().map(|&t| t == 1).collect();
        let s_stem: Vec<f64> = scores.iter().map(|s| s[1]).collect();
        let y_leaf: Vec<bool> = truth.iter().map(|&t| t == 0).collect();
        let s_leaf: Vec<f64> = scores.iter().map(|s| s[0]).collect();
        let ap = [
            average_precision(&y_stem, &s_stem).map_err(|e| e.to_string())?,
            average_precision(&y_leaf, &s_leaf).map_err(|e| e.to_string())?,
        ];
        variants.push(VariantResult {
            variant: v,
            confusion,
            ap,
            per_plant,
            n_sv: svm.n_support(),
            train_s,
            truth,
            predicted,
            scores,
        });
    }
    Ok(CornResult {
        train: summary(&train),
        test: summary(&test),
        train_rows: train_idx.len(),
        variants,
        describe_s,
    })
}

/// The corn folder under a `../shared` directory.
pub fn corn_dir(shared: &Path) -> PathBuf {
    shared.join("data/real/corn")
}

/// The results as Markdown.
pub fn markdown(r: &CornResult, params: &CornParams) -> String {
    use std::fmt::Write;
    let mut s = String::from(
        "# Leaf vs stem on real maize scans (issue 6 item 4)\n\n\
         Command: `cargo run --release --example experiment -- corn` (reads \
         `../shared/data/real/corn`; skipped when it is absent). Method and stem identification: \
         `experiments/corn.rs` module docs. Classes: leaf (0), stem (1). Split by plant: no test \
         plant contributes a training point.\n\n",
    );
    let plants = |v: &[(String, usize, usize)]| {
        v.iter()
            .map(|(n, p, st)| format!("{n} ({p} pts, {st} stem)"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(s, "- training plants: {}", plants(&r.train));
    let _ = writeln!(s, "- test plants: {}", plants(&r.test));
    let _ = writeln!(
        s,
        "- {} training points (≤ {} per plant, seed {}); every {} test point classified; \
         RBF C-SVC C = {}, γ = {}; normals kNN({}) aligned with +z; FPFH Radius({} m)\n",
        r.train_rows,
        params.train_points_per_plant,
        params.seed,
        if params.test_stride == 1 {
            "".to_string()
        } else {
            format!("{}-th", params.test_stride)
        },
        params.c,
        params.gamma,
        params.normals_k,
        params.fpfh_radius
    );
    let _ = writeln!(
        s,
        "Reading the 14 plants and computing normals and Color-FPFH at every point took \
         {:.1} s.\n",
        r.describe_s
    );
    s.push_str(
        "| descriptor | test points | accuracy % | stem recall % | stem precision % | AP stem | AP leaf | SVs | train s |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for v in &r.variants {
        let rep = v.confusion.report();
        let stem = &rep.per_class[1];
        let _ = writeln!(
            s,
            "| {} | {} | {} ({}) | {} ({}) | {} ({}) | {:.4} | {:.4} | {} | {:.2} |",
            v.variant.name(),
            rep.n,
            rep.overall_accuracy.format_percent(2, Default::default()),
            rep.overall_accuracy,
            stem.recall.format_percent(2, Default::default()),
            stem.recall,
            stem.precision.format_percent(2, Default::default()),
            stem.precision,
            v.ap[0],
            v.ap[1],
            v.n_sv,
            v.train_s
        );
    }
    s.push_str("\nAccuracy per test plant (%):\n\n| plant | points |");
    for v in &r.variants {
        let _ = write!(s, " {} |", v.variant.name());
    }
    s.push_str("\n|---|---:|");
    s.push_str(&"---:|".repeat(r.variants.len()));
    s.push('\n');
    for (i, (name, n, _)) in r.variants[0].per_plant.iter().enumerate() {
        let _ = write!(s, "| {name} | {n} |");
        for v in &r.variants {
            let _ = write!(s, " {:.2} |", 100.0 * v.per_plant[i].2);
        }
        s.push('\n');
    }
    let _ = writeln!(
        s,
        "\nConfusion matrix of Color-FPFH (rows true leaf, stem; columns predicted): {:?}.\n\
         The stem is the minority class (about 10–15 % of points), so overall accuracy is \
         dominated by leaves; stem recall, precision and AP are the informative figures.",
        r.variants[0].confusion.rows()
    );
    s
}

/// LIBSVM `-wi` weights n / (k·n_c) for the k classes of `labels` (sklearn's "balanced").
fn balanced_weights(labels: &[i32]) -> Vec<(i32, f64)> {
    let mut counts: Vec<(i32, usize)> = Vec::new();
    for &l in labels {
        match counts.iter_mut().find(|(c, _)| *c == l) {
            Some((_, n)) => *n += 1,
            None => counts.push((l, 1)),
        }
    }
    let k = counts.len() as f64;
    counts
        .into_iter()
        .map(|(c, n)| (c, labels.len() as f64 / (k * n as f64)))
        .collect()
}
