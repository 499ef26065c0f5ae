//! The model path's last stage (issue 7 item 5): a small correction of every fruit's centre
//! and radius by the systematic part of its error, predicted from what the fit knows about
//! itself ([`Calibration`]).
//!
//! **Frame.** A centre error is read in a frame the estimator knows ([`FruitFrame`]): the view
//! direction from the sensor to the fitted centre, gravity's up made perpendicular to it, and
//! their cross product (the sensor's position and, from the camera pose, gravity are known).
//!
//! **Observables** ([`Observables`]): the estimated visible fraction, the range, the radius,
//! the inlier count, the angle between the view and up, the stage that produced the fruit, the
//! reported blocked flag, and the *patch axis*, the unit direction from the centroid of the
//! fruit's inliers to its fitted centre (along the view for a fruit seen whole, tilted for one
//! seen from the side), the direction in which a partial view leaves the centre least
//! constrained. [`Observables::features`] makes the 11 inputs of the correction from them.
//!
//! **Correction.** ĉ' = ĉ − F x in the frame and r' = r − g·x, with x the 11 features and F
//! (3 × 11) and g (11) fitted ([`fit_calibration`]) to minimise the tables' own metrics, mean
//! ‖e − F x‖ and mean |e_r − g·x| (iteratively reweighted least squares, a small ridge), on
//! the errors of the default model path's fruits. The predicted offset is capped at
//! [`MAX_OFFSET`], so an odd fruit cannot be moved far. It costs a few hundred floating-point
//! operations per fruit.
//!
//! **Diagnosis** (the fruits experiment's `--bias-records` / `--bias-report`,
//! experiments/results/fruit_bias.md). On tuning seeds 1000 and 2000 (8 scenes each, 774
//! apples found at 0.8–2 m) the default model path's mean centre error is +0.96 ± 0.08 mm
//! along the view (too far), +0.54 ± 0.07 mm up, −0.07 ± 0.06 mm sideways, the radius
//! +0.17 ± 0.05 mm, and +1.17 ± 0.08 mm along the patch axis (+1.42 ± 0.13 mm more than 50 %
//! occluded): a real offset, but it is 5.9–16.5 % of the mean squared error (5.9 % more than
//! 50 % occluded), so removing it lowers mean ‖e‖ little. Cross-fitted (fitted on one seed,
//! applied to the other), front-lit / back-lit / occluded < 50 % / > 50 %: the best constant
//! 2.74 / 2.72 / 2.10 / 3.64 → 2.59 / 2.62 / 1.94 / 3.58 mm; per-bin means of one
//! observable at best 3.52 mm more than 50 % occluded (along the patch axis, by range; worse
//! than the constant in the other columns); the 40 nearest fruits in the observables 2.58 /
//! 2.59 / 1.95 / 3.51 mm; this linear model 2.55 / 2.55 / 1.93 / 3.46 mm. With the opt-in
//! shape fit ([`crate::fruit::shape_fit`]) the offset is gone (+0.48 mm along the view, −0.05
//! up; every correction within 0.02 mm or worse), so the stage is skipped when the shape fit
//! ran. The measurement of the stage in the pipeline is in `pipeline::fruits`.
//!
//! **Calibrated on the synthetic generator.** The coefficients shipped (models/fruit_calibration.json,
//! embedded as [`DEFAULT_CALIBRATION_JSON`]) were fitted on the fruits experiment's scenes of
//! calibration seeds 20000 and up only: they describe how the default model path's sphere and
//! spheroid fits err on the generator's apple shape (stalk cavity, calyx, flattening, taper)
//! under its Kinect model, like the classifier and the shape fit's prior. Real fruit needs its
//! own calibration (`--no-calibration` turns the stage off in `pomona fruits`); the file's
//! `command` says how to regenerate it. It was fitted on, and measured with, the default model
//! path (scan size prior, size step, recall pass, support refit with own-point recovery, "up"
//! from the camera pose); with a cultivar size prior (`--size-prior`) or a stage turned off it
//! still runs but was not measured, and a change to an earlier stage calls for refitting it.

use serde::{Deserialize, Serialize};
use std::path::Path;

use super::fruits::FruitOrigin;
use crate::error::{Error, FileHeader, Result};
use crate::fruit::LocatedFruit;
use crate::vec3::{V3, cross, dot, norm, scale, sub};

/// The format tag of a calibration file.
pub const CALIBRATION_FORMAT: &str = "pomona-fruit-calibration";

/// The calibration file version this build reads and writes; bumped whenever the features or
/// the fields change.
pub const CALIBRATION_VERSION: u32 = 1;

/// The number of features of [`Observables::features`].
pub const N_FEATURES: usize = 11;

/// The features' definitions, in order (a file must name the same).
pub const FEATURE_NAMES: [&str; N_FEATURES] = [
    "1",
    "visible_fraction - 0.6",
    "range_m - 1.4",
    "(radius_m - 0.0425) * 100",
    "ln(inliers) - 5.5",
    "cos(angle view-up)",
    "recall pass (0/1)",
    "blocked flag (0/1)",
    "patch axis . view - 1",
    "patch axis . up",
    "patch axis . side",
];

/// The largest centre (and, separately, radius) offset the stage applies, metres.
pub const MAX_OFFSET: f64 = 0.005;

/// The calibration shipped with this build (models/fruit_calibration.json).
pub const DEFAULT_CALIBRATION_JSON: &str = include_str!("../../models/fruit_calibration.json");

/// An orthonormal frame at a fitted fruit that the estimator knows without the truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FruitFrame {
    /// Unit view direction, from the sensor to the fitted centre (+ = away from the sensor).
    pub view: V3,
    /// Gravity's up made perpendicular to `view` (unit).
    pub up: V3,
    /// `view × up` (unit).
    pub side: V3,
}

impl FruitFrame {
    /// The frame at `center` seen from `viewpoint` with gravity's `up` (any length). `None`
    /// when the centre is at the viewpoint or up is (nearly) along the view, where the frame is
    /// undefined.
    pub fn new(center: V3, viewpoint: V3, up: V3) -> Option<FruitFrame> {
        let d = sub(center, viewpoint);
        let n = norm(d);
        let nu = norm(up);
        let usable = n > 1e-9 && nu > 1e-12 && n.is_finite() && nu.is_finite();
        if !usable {
            return None;
        }
        let view = scale(d, 1.0 / n);
        let u = scale(up, 1.0 / nu);
        let perp = sub(u, scale(view, dot(u, view)));
        let np = norm(perp);
        if np < 1e-6 {
            return None;
        }
        let up = scale(perp, 1.0 / np);
        Some(FruitFrame {
            view,
            up,
            side: cross(view, up),
        })
    }

    /// The components of `d` along `view`, `up` and `side`.
    pub fn components(&self, d: V3) -> [f64; 3] {
        [dot(d, self.view), dot(d, self.up), dot(d, self.side)]
    }

    /// The vector with components `c` along `view`, `up` and `side`.
    pub fn vector(&self, c: [f64; 3]) -> V3 {
        let mut v = [0.0; 3];
        for (k, axis) in [self.view, self.up, self.side].iter().enumerate() {
            for (j, x) in v.iter_mut().enumerate() {
                *x += c[k] * axis[j];
            }
        }
        v
    }
}

/// What a fitted fruit says about itself, the inputs of the correction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observables {
    /// Estimated fraction of its silhouette seen ([`LocatedFruit::visible_fraction`]).
    pub visible_fraction: f64,
    /// Distance from the sensor to the fitted centre (m).
    pub range: f64,
    /// Fitted radius (m).
    pub radius: f64,
    /// Supporting points.
    pub inliers: usize,
    /// Angle between the view direction and gravity's up (radians, 0..π; π/2 for a level view).
    pub view_up_angle: f64,
    /// The recall pass produced it ([`FruitOrigin::Recall`]); otherwise the first pass or the
    /// size step.
    pub recall: bool,
    /// The blocked flag reported for it (`FruitSummary::blocked`).
    pub blocked: bool,
    /// The patch axis (unit, from the centroid of the inliers to the fitted centre) in the
    /// fruit's [`FruitFrame`]: view, up, side components.
    pub patch: [f64; 3],
}

impl Observables {
    /// The observables of `fruit` (produced by `origin`, reported `blocked`; its inliers index
    /// `positions`) seen from `viewpoint` with gravity's `up`, and its frame. `None` when the
    /// frame is undefined ([`FruitFrame::new`]) or an inlier index is outside `positions`.
    pub fn of(
        fruit: &LocatedFruit,
        origin: FruitOrigin,
        blocked: bool,
        positions: &[[f64; 3]],
        viewpoint: V3,
        up: V3,
    ) -> Option<(Observables, FruitFrame)> {
        let frame = FruitFrame::new(fruit.sphere.center, viewpoint, up)?;
        let d = sub(fruit.sphere.center, viewpoint);
        let cos = (dot(d, up) / (norm(d) * norm(up))).clamp(-1.0, 1.0);
        let mut centroid = [0.0; 3];
        for &i in &fruit.inliers {
            let p = positions.get(i)?;
            for k in 0..3 {
                centroid[k] += p[k];
            }
        }
        let patch = if fruit.inliers.is_empty() {
            [1.0, 0.0, 0.0]
        } else {
            let c = scale(centroid, 1.0 / fruit.inliers.len() as f64);
            let a = sub(fruit.sphere.center, c);
            let na = norm(a);
            if na > 1e-9 {
                frame.components(scale(a, 1.0 / na))
            } else {
                [1.0, 0.0, 0.0]
            }
        };
        Some((
            Observables {
                visible_fraction: fruit.visible_fraction,
                range: norm(d),
                radius: fruit.sphere.radius,
                inliers: fruit.inliers.len(),
                view_up_angle: cos.acos(),
                recall: origin == FruitOrigin::Recall,
                blocked,
                patch,
            },
            frame,
        ))
    }

    /// The correction's inputs, in the order of [`FEATURE_NAMES`] (each of order one).
    pub fn features(&self) -> [f64; N_FEATURES] {
        [
            1.0,
            self.visible_fraction - 0.6,
            self.range - 1.4,
            (self.radius - 0.0425) * 1e2,
            (self.inliers.max(1) as f64).ln() - 5.5,
            self.view_up_angle.cos(),
            f64::from(u8::from(self.recall)),
            f64::from(u8::from(self.blocked)),
            self.patch[0] - 1.0,
            self.patch[1],
            self.patch[2],
        ]
    }
}

/// The fitted correction: the predicted centre error in the fruit's frame (view, up, side) and
/// the predicted radius error, linear in [`Observables::features`] (metres per unit feature).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// Rows view, up, side.
    pub center: [[f64; N_FEATURES]; 3],
    /// The radius row.
    pub radius: [f64; N_FEATURES],
}

impl Calibration {
    /// The predicted errors of a fruit with observables `o`: centre (view, up, side) and
    /// radius, each capped at [`MAX_OFFSET`] (the centre by its length).
    pub fn offsets(&self, o: &Observables) -> ([f64; 3], f64) {
        let x = o.features();
        let row = |b: &[f64; N_FEATURES]| b.iter().zip(&x).map(|(b, x)| b * x).sum::<f64>();
        let mut c = [
            row(&self.center[0]),
            row(&self.center[1]),
            row(&self.center[2]),
        ];
        let n = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        if n > MAX_OFFSET {
            c = c.map(|v| v * MAX_OFFSET / n);
        }
        (c, row(&self.radius).clamp(-MAX_OFFSET, MAX_OFFSET))
    }

    /// Corrects `fruit` (observables `o`, frame `frame`): the predicted errors removed from its
    /// centre and radius (the radius kept positive).
    pub fn apply(&self, fruit: &mut LocatedFruit, o: &Observables, frame: &FruitFrame) {
        let (c, r) = self.offsets(o);
        let d = frame.vector(c);
        for (k, x) in fruit.sphere.center.iter_mut().enumerate() {
            *x -= d[k];
        }
        let radius = fruit.sphere.radius - r;
        if radius > 0.0 {
            fruit.sphere.radius = radius;
        }
    }
}

/// A calibration file (`models/fruit_calibration.json`): the coefficients and where they came
/// from. Lengths in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationFile {
    /// [`CALIBRATION_FORMAT`].
    pub format: String,
    /// [`CALIBRATION_VERSION`].
    pub version: u32,
    /// What it is and what it is for.
    pub about: String,
    /// The command that regenerates it.
    pub command: String,
    /// The scene seeds it was fitted on.
    pub seeds: Vec<u64>,
    /// The fruits (matched, scored apples) it was fitted on.
    pub fruits: usize,
    /// [`FEATURE_NAMES`].
    pub features: Vec<String>,
    /// [`Calibration::center`].
    pub center: [[f64; N_FEATURES]; 3],
    /// [`Calibration::radius`].
    pub radius: [f64; N_FEATURES],
}

impl CalibrationFile {
    /// Parses a calibration file's text; `path` names it in errors. Checks the format tag and
    /// the version first (another version is reported as such), then the feature names and
    /// that every coefficient is finite.
    pub fn parse(text: &str, path: &Path) -> Result<CalibrationFile> {
        let malformed = |detail: String| Error::Malformed {
            path: path.to_path_buf(),
            format: "fruit calibration JSON",
            detail,
        };
        let header: FileHeader =
            serde_json::from_str(text).map_err(|e| malformed(e.to_string()))?;
        header.check(
            path,
            "fruit calibration",
            CALIBRATION_FORMAT,
            CALIBRATION_VERSION,
            "",
            "regenerate it with the command in models/README.md",
        )?;
        let file: CalibrationFile =
            serde_json::from_str(text).map_err(|e| malformed(e.to_string()))?;
        if file.features.len() != N_FEATURES
            || file.features.iter().zip(FEATURE_NAMES).any(|(a, b)| a != b)
        {
            return Err(malformed(format!(
                "features {:?}, expected {:?}",
                file.features, FEATURE_NAMES
            )));
        }
        if file
            .center
            .iter()
            .flatten()
            .chain(&file.radius)
            .any(|v| !v.is_finite())
        {
            return Err(malformed("a coefficient is not finite".into()));
        }
        Ok(file)
    }

    /// Reads and parses a calibration file.
    pub fn load(path: &Path) -> Result<CalibrationFile> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        CalibrationFile::parse(&text, path)
    }

    /// The coefficients.
    pub fn calibration(&self) -> Calibration {
        Calibration {
            center: self.center,
            radius: self.radius,
        }
    }

    /// A file for `calibration`, with its provenance.
    pub fn new(
        calibration: &Calibration,
        about: String,
        command: String,
        seeds: Vec<u64>,
        fruits: usize,
    ) -> CalibrationFile {
        CalibrationFile {
            format: CALIBRATION_FORMAT.into(),
            version: CALIBRATION_VERSION,
            about,
            command,
            seeds,
            fruits,
            features: FEATURE_NAMES.iter().map(|s| s.to_string()).collect(),
            center: calibration.center,
            radius: calibration.radius,
        }
    }
}

/// The calibration shipped with this build ([`DEFAULT_CALIBRATION_JSON`]).
pub fn default_calibration() -> Result<Calibration> {
    CalibrationFile::parse(
        DEFAULT_CALIBRATION_JSON,
        Path::new("models/fruit_calibration.json (embedded)"),
    )
    .map(|f| f.calibration())
}

/// One fruit to fit on: its observables, its centre error ĉ − c in its frame (view, up, side)
/// and its radius error r̂ − r (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationSample {
    /// What the fit knew.
    pub observables: Observables,
    /// Centre error in the frame.
    pub center_error: [f64; 3],
    /// Radius error.
    pub radius_error: f64,
}

/// Fits a [`Calibration`] to `samples`: with `iterations` 1, least squares; with more, that
/// many rounds of reweighting (weights 1 / ‖residual‖ for the centre, 1 / |residual| for the
/// radius, floored at 0.05 mm) towards the fit that minimises mean ‖e − F x‖ and mean
/// |e_r − g·x|, the tables' metrics. A ridge of the mean weight on every coefficient but the
/// constant keeps it small where the data say little. Needs at least 2 × [`N_FEATURES`]
/// samples.
pub fn fit_calibration(samples: &[CalibrationSample], iterations: usize) -> Result<Calibration> {
    if samples.len() < 2 * N_FEATURES {
        return Err(Error::InvalidInput(format!(
            "{} fruits to fit a calibration on; at least {} needed",
            samples.len(),
            2 * N_FEATURES
        )));
    }
    let xs: Vec<[f64; N_FEATURES]> = samples.iter().map(|s| s.observables.features()).collect();
    let ts: Vec<[f64; 4]> = samples
        .iter()
        .map(|s| {
            [
                s.center_error[0],
                s.center_error[1],
                s.center_error[2],
                s.radius_error,
            ]
        })
        .collect();
    if ts.iter().flatten().any(|v| !v.is_finite()) {
        return Err(Error::InvalidInput("a fruit's error is not finite".into()));
    }
    let mut w = vec![[1.0f64; 2]; samples.len()];
    let mut beta = [[0.0; 4]; N_FEATURES];
    for _ in 0..iterations.max(1) {
        for (g, cols) in [(0usize, 0..3usize), (1, 3..4)] {
            let mut a = nalgebra::DMatrix::<f64>::zeros(N_FEATURES, N_FEATURES);
            let mut b = nalgebra::DMatrix::<f64>::zeros(N_FEATURES, 4);
            for ((x, t), wi) in xs.iter().zip(&ts).zip(&w) {
                for i in 0..N_FEATURES {
                    for j in 0..N_FEATURES {
                        a[(i, j)] += wi[g] * x[i] * x[j];
                    }
                    for k in cols.clone() {
                        b[(i, k)] += wi[g] * x[i] * t[k];
                    }
                }
            }
            let ridge = w.iter().map(|v| v[g]).sum::<f64>() / samples.len() as f64;
            for i in 1..N_FEATURES {
                a[(i, i)] += ridge;
            }
            let s = a.lu().solve(&b).ok_or_else(|| {
                Error::InvalidInput("the calibration's normal equations are singular".into())
            })?;
            for (i, row) in beta.iter_mut().enumerate() {
                for k in cols.clone() {
                    row[k] = s[(i, k)];
                }
            }
        }
        for ((x, t), wi) in xs.iter().zip(&ts).zip(w.iter_mut()) {
            let mut o = [0.0; 4];
            for (xi, b) in x.iter().zip(&beta) {
                for k in 0..4 {
                    o[k] += xi * b[k];
                }
            }
            let dc = ((t[0] - o[0]).powi(2) + (t[1] - o[1]).powi(2) + (t[2] - o[2]).powi(2)).sqrt();
            *wi = [1.0 / dc.max(5e-5), 1.0 / (t[3] - o[3]).abs().max(5e-5)];
        }
    }
    let mut c = Calibration {
        center: [[0.0; N_FEATURES]; 3],
        radius: [0.0; N_FEATURES],
    };
    for (i, row) in beta.iter().enumerate() {
        for k in 0..3 {
            c.center[k][i] = row[k];
        }
        c.radius[i] = row[3];
    }
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fruit::Sphere;

    fn fruit(center: V3, inliers: Vec<usize>) -> LocatedFruit {
        LocatedFruit {
            sphere: Sphere {
                center,
                radius: 0.04,
            },
            inliers,
            rms: 0.001,
            visible_fraction: 0.6,
            blocked: false,
            clusters: vec![0],
        }
    }

    #[test]
    fn frame_is_orthonormal_and_round_trips() {
        let f = FruitFrame::new([0.1, -0.2, 1.5], [0.0; 3], [0.05, -1.0, 0.3]).unwrap();
        for (a, b) in [(f.view, f.up), (f.view, f.side), (f.up, f.side)] {
            assert!(dot(a, b).abs() < 1e-12);
        }
        for a in [f.view, f.up, f.side] {
            assert!((norm(a) - 1.0).abs() < 1e-12);
        }
        // view points from the sensor to the centre, up keeps gravity's sign.
        assert!(dot(f.view, [0.1, -0.2, 1.5]) > 0.0);
        assert!(dot(f.up, [0.05, -1.0, 0.3]) > 0.0);
        let d = [0.003, -0.001, 0.002];
        let back = f.vector(f.components(d));
        for k in 0..3 {
            assert!((back[k] - d[k]).abs() < 1e-15);
        }
        assert!(FruitFrame::new([0.0, -1.0, 0.0], [0.0; 3], [0.0, -1.0, 0.0]).is_none());
        assert!(FruitFrame::new([0.0; 3], [0.0; 3], [0.0, -1.0, 0.0]).is_none());
    }

    #[test]
    fn observables_of_a_level_view() {
        // Inliers on the sensor-facing cap and, for the second fruit, on its upper side.
        let positions = vec![[0.0, 0.0, 1.16], [0.01, 0.0, 1.161], [-0.01, 0.0, 1.161]];
        let f = fruit([0.0, 0.0, 1.2], vec![0, 1, 2]);
        let (o, frame) = Observables::of(
            &f,
            FruitOrigin::Recall,
            true,
            &positions,
            [0.0; 3],
            [0.0, -1.0, 0.0],
        )
        .unwrap();
        assert!((o.range - 1.2).abs() < 1e-12);
        assert!((o.view_up_angle - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(o.inliers, 3);
        assert!(o.recall && o.blocked);
        // The patch is in front of the centre: the axis is the view.
        assert!((o.patch[0] - 1.0).abs() < 1e-9, "{:?}", o.patch);
        assert!((frame.view[2] - 1.0).abs() < 1e-12);
        let x = o.features();
        assert_eq!(x[0], 1.0);
        assert!((x[6] - 1.0).abs() < 1e-12 && (x[7] - 1.0).abs() < 1e-12);
        // Seen from above (points above the centre, y down): the axis points down, against up.
        let top = vec![[0.0, -0.04, 1.2], [0.01, -0.039, 1.2]];
        let g = fruit([0.0, 0.0, 1.2], vec![0, 1]);
        let (o, _) = Observables::of(
            &g,
            FruitOrigin::SizeStep,
            false,
            &top,
            [0.0; 3],
            [0.0, -1.0, 1.0],
        )
        .unwrap();
        assert!((o.view_up_angle - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert!(o.patch[1] < -0.9, "{:?}", o.patch);
        assert!(!o.recall);
        // An inlier index outside the points.
        let bad = fruit([0.0, 0.0, 1.2], vec![7]);
        assert!(
            Observables::of(
                &bad,
                FruitOrigin::Recall,
                false,
                &top,
                [0.0; 3],
                [0.0, -1.0, 0.0]
            )
            .is_none()
        );
    }

    /// Samples whose errors are a known linear function of the features plus noise with
    /// heavy tails.
    fn samples(truth: &Calibration, n: usize) -> Vec<CalibrationSample> {
        let mut state = 12345u64;
        let mut rnd = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        (0..n)
            .map(|i| {
                let a = rnd() * 1.2;
                let b = rnd() * 1.2;
                let o = Observables {
                    visible_fraction: 0.6 + rnd(),
                    range: 1.4 + rnd(),
                    radius: 0.0425 + 0.01 * rnd(),
                    inliers: 50 + (rnd() + 0.5).mul_add(500.0, 0.0) as usize,
                    view_up_angle: 1.57 + rnd(),
                    recall: i % 7 == 0,
                    blocked: i % 3 == 0,
                    patch: [(1.0 - a * a - b * b).sqrt(), a, b],
                };
                let (c, r) = truth.offsets(&o);
                let tail = if i % 10 == 0 { 0.01 } else { 0.001 };
                CalibrationSample {
                    observables: o,
                    center_error: [
                        c[0] + tail * rnd(),
                        c[1] + tail * rnd(),
                        c[2] + tail * rnd(),
                    ],
                    radius_error: r + tail * rnd(),
                }
            })
            .collect()
    }

    #[test]
    fn fit_recovers_a_linear_offset_and_apply_removes_it() {
        let mut truth = Calibration {
            center: [[0.0; N_FEATURES]; 3],
            radius: [0.0; N_FEATURES],
        };
        truth.center[0][0] = 0.001; // 1 mm too far
        truth.center[1][0] = 0.0005;
        truth.center[0][2] = 0.002; // grows with range
        truth.center[1][9] = -0.003; // along the patch axis' up component
        truth.radius[0] = 0.0002;
        truth.radius[7] = 0.0008;
        let data = samples(&truth, 6000);
        for iterations in [1, 30] {
            let fit = fit_calibration(&data, iterations).unwrap();
            for (k, row) in fit.center.iter().enumerate() {
                for (i, v) in row.iter().enumerate() {
                    let want = truth.center[k][i];
                    assert!(
                        (v - want).abs() < 3e-4,
                        "iterations {iterations}: center[{k}][{i}] = {v}, want {want}"
                    );
                }
            }
            for (i, v) in fit.radius.iter().enumerate() {
                assert!((v - truth.radius[i]).abs() < 3e-4, "radius[{i}] = {v}");
            }
        }
        // Apply: a fruit whose error is exactly the predicted one comes out on the truth.
        let o = data[1].observables;
        let f0 = FruitFrame::new([0.1, 0.0, 1.3], [0.0; 3], [0.0, -1.0, 0.0]).unwrap();
        let (c, r) = truth.offsets(&o);
        let true_centre = [0.1, 0.0, 1.3];
        let mut f = fruit(true_centre, vec![]);
        let d = f0.vector(c);
        for k in 0..3 {
            f.sphere.center[k] += d[k];
        }
        f.sphere.radius += r;
        truth.apply(&mut f, &o, &f0);
        for k in 0..3 {
            assert!((f.sphere.center[k] - true_centre[k]).abs() < 1e-12);
        }
        assert!((f.sphere.radius - 0.04).abs() < 1e-12);
        assert!(fit_calibration(&data[..10], 1).is_err());
    }

    #[test]
    fn offsets_are_capped() {
        let mut c = Calibration {
            center: [[0.0; N_FEATURES]; 3],
            radius: [0.0; N_FEATURES],
        };
        c.center[0][0] = 0.03;
        c.center[1][0] = 0.04;
        c.radius[0] = -0.02;
        let o = samples(&c, 1)[0].observables;
        let (d, r) = c.offsets(&o);
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        assert!((n - MAX_OFFSET).abs() < 1e-15);
        assert!((d[1] / d[0] - 4.0 / 3.0).abs() < 1e-12);
        assert_eq!(r, -MAX_OFFSET);
    }

    #[test]
    fn calibration_files_are_checked() {
        let p = Path::new("cal.json");
        let c = default_calibration().expect("the embedded calibration parses");
        assert_eq!(
            super::super::fruits::FruitOptions::default().calibration,
            Some(c)
        );
        // The shipped file was fitted on calibration seeds only (20000 and up), on real data.
        let shipped = CalibrationFile::parse(DEFAULT_CALIBRATION_JSON, p).unwrap();
        assert!(!shipped.seeds.is_empty() && shipped.seeds.iter().all(|&s| s >= 20000));
        assert!(shipped.fruits > 100 && c.center[0][0] != 0.0);
        let file = CalibrationFile::new(&c, "a".into(), "b".into(), vec![20000], 10);
        let text = serde_json::to_string(&file).unwrap();
        assert_eq!(CalibrationFile::parse(&text, p).unwrap(), file);
        let other = text.replace("\"version\":1", "\"version\":2");
        let e = CalibrationFile::parse(&other, p).unwrap_err().to_string();
        assert!(e.contains("version 2"), "{e}");
        let tag = text.replace(CALIBRATION_FORMAT, "pomona-model");
        assert!(matches!(
            CalibrationFile::parse(&tag, p),
            Err(Error::Unsupported { .. })
        ));
        let feat = text.replace("ln(inliers) - 5.5", "inliers");
        assert!(matches!(
            CalibrationFile::parse(&feat, p),
            Err(Error::Malformed { .. })
        ));
        assert!(matches!(
            CalibrationFile::parse(&text[..text.len() / 2], p),
            Err(Error::Malformed { .. })
        ));
    }
}
