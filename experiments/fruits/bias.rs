//! `--bias-records FILE` and `--bias-report A.tsv,B.tsv[,…]`: is the model path's remaining
//! centre error systematic (issue 7 item 5)?
//!
//! `--bias-records FILE` writes one tab-separated row per apple the model path found (scored,
//! centre depth 0.8–2 m, the tables' apples): the seed, the condition (lighting, the truth's
//! blocked flag), the fruit's observables ([`Observables`]: estimated visible fraction, range,
//! radius, inliers, angle between view and up, stage of origin) and its errors, the centre error
//! e = ĉ − c in the frame the estimator knows ([`FruitFrame`]: view from the sensor to ĉ,
//! gravity's up made perpendicular to it, their cross product) and the radius error r̂ − r,
//! and the fruit's patch axis (the unit direction from the centroid of its inliers to ĉ) in
//! that frame.
//!
//! `--bias-report A.tsv,B.tsv` reads such files (one per seed, or per any disjoint scene set)
//! and writes (`-o`) and prints: per condition the mean signed components with their standard
//! errors, the same by bins of every observable, and how far mean ‖e‖ and mean |r̂ − r| would
//! fall per condition if a correction fitted on one file were removed from the fruits of the
//! other (cross-fitted, both ways, pooled): a constant (the mean, and the geometric median,
//! the best constant for mean ‖e‖), per-bin means of one observable, per-bin means along each
//! fruit's patch axis, the 40 nearest fruits in the observables, and a linear model on all of
//! them (least squares, and fitted for mean ‖e‖ and mean |e_r| by reweighting).
//! `--bias-fit-on C.tsv,D.tsv` adds the same corrections fitted on those files (other seeds)
//! and applied to the report's.
//!
//! `--fit-calibration OUT.json` (main.rs) runs the model path without its calibration on
//! calibration seeds (20000 and up; other seeds are refused), fits the calibration stage's
//! model ([`fit_calibration`], the "fitted for mean ‖e‖" linear row of the report) to these
//! records and writes the calibration file (models/fruit_calibration.json).

use anyhow::{Context, Result, bail};
use pomona::fruit::{LocateParams, Sphere, match_spheres};
use pomona::pipeline::fruit_calibration::{
    Calibration, CalibrationSample, Observables, fit_calibration,
};
use pomona::pipeline::fruits::{FruitOrigin, FruitScene};
use pomona::synth::kinect::Lighting;
use std::fmt::Write as _;
use std::path::Path;

/// One found apple: its condition, observables and errors (lengths in metres, angle radians).
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    pub seed: u64,
    pub front: bool,
    pub blocked: bool,
    /// The fruit's observables (with the blocked flag the CLI reports and the patch axis).
    pub obs: Observables,
    /// "first", "prior", "size" or "recall".
    pub origin: String,
    /// Centre error along view, up, side (m).
    pub e: [f64; 3],
    /// Radius error r̂ − r (m).
    pub er: f64,
}

const HEADER: &str = "seed\tfront\tblocked\tvis\trange\tradius\tinliers\tview_up\trecall\test_blocked\torigin\te_view\te_up\te_side\te_r\tpatch_view\tpatch_up\tpatch_side";

impl Record {
    fn line(&self) -> String {
        let o = &self.obs;
        format!(
            "{}\t{}\t{}\t{:.4}\t{:.5}\t{:.6}\t{}\t{:.5}\t{}\t{}\t{}\t{:.7}\t{:.7}\t{:.7}\t{:.7}\t{:.5}\t{:.5}\t{:.5}",
            self.seed,
            u8::from(self.front),
            u8::from(self.blocked),
            o.visible_fraction,
            o.range,
            o.radius,
            o.inliers,
            o.view_up_angle,
            u8::from(o.recall),
            u8::from(self.obs.blocked),
            self.origin,
            self.e[0],
            self.e[1],
            self.e[2],
            self.er,
            o.patch[0],
            o.patch[1],
            o.patch[2]
        )
    }

    fn parse(line: &str) -> Result<Record> {
        let f: Vec<&str> = line.split('\t').collect();
        if f.len() != 18 {
            bail!("expected 18 fields, found {}", f.len());
        }
        let num = |k: usize| -> Result<f64> {
            f[k].parse::<f64>()
                .with_context(|| format!("field {k} {:?}", f[k]))
        };
        let flag = |k: usize| -> Result<bool> {
            match f[k] {
                "0" => Ok(false),
                "1" => Ok(true),
                v => bail!("field {k}: expected 0 or 1, found {v:?}"),
            }
        };
        Ok(Record {
            seed: f[0].parse()?,
            front: flag(1)?,
            blocked: flag(2)?,
            obs: Observables {
                visible_fraction: num(3)?,
                range: num(4)?,
                radius: num(5)?,
                inliers: f[6].parse()?,
                view_up_angle: num(7)?,
                recall: flag(8)?,
                blocked: flag(9)?,
                patch: [num(15)?, num(16)?, num(17)?],
            },
            origin: f[10].to_string(),
            e: [num(11)?, num(12)?, num(13)?],
            er: num(14)?,
        })
    }
}

/// Writes `records` as a TSV file.
pub fn write_records(path: &Path, records: &[Record]) -> Result<()> {
    let mut s = String::from(HEADER);
    s.push('\n');
    for r in records {
        s.push_str(&r.line());
        s.push('\n');
    }
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent)?;
    }
    pomona::atomic::write_bytes_atomic(path, s.as_bytes())?;
    eprintln!("wrote {} ({} records)", path.display(), records.len());
    Ok(())
}

/// Reads a file [`write_records`] wrote.
pub fn read_records(path: &Path) -> Result<Vec<Record>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    if lines.next() != Some(HEADER) {
        bail!("{}: not a --bias-records file (header)", path.display());
    }
    lines
        .enumerate()
        .filter(|(_, l)| !l.is_empty())
        .map(|(i, l)| {
            Record::parse(l).with_context(|| format!("{} line {}", path.display(), i + 2))
        })
        .collect()
}

/// The records of one scene: every scored apple in the depth range the model path found.
pub fn scene_records(
    scene: &pomona::synth::OrchardScene,
    seed: u64,
    fs: &FruitScene,
    params: &LocateParams,
    min_points: usize,
) -> Vec<Record> {
    let (seen, truth) = super::seen_apples(scene);
    let model: Vec<Sphere> = fs.located.iter().map(|f| f.sphere).collect();
    let (mm, _) = match_spheres(&model, &truth);
    let up = params.spheroid.map_or([0.0, -1.0, 0.0], |s| s.up);
    let front = scene.truth.sensor.light.lighting == Lighting::FrontLit;
    let mut out = Vec::new();
    for (t, a) in seen.iter().enumerate() {
        if !(super::is_scored(a, min_points) && super::in_range(a.centre[2])) {
            continue;
        }
        let Some(f) = mm[t].fruit else { continue };
        let lf = &fs.located[f];
        let origin = fs
            .origins
            .get(f)
            .copied()
            .unwrap_or(FruitOrigin::FirstPass { prior: false });
        let blocked = fs.fruits.get(f).is_some_and(|s| s.blocked);
        let Some((obs, frame)) =
            Observables::of(lf, origin, blocked, &scene.cloud.positions, [0.0; 3], up)
        else {
            continue;
        };
        let d = [
            lf.sphere.center[0] - a.centre[0],
            lf.sphere.center[1] - a.centre[1],
            lf.sphere.center[2] - a.centre[2],
        ];
        out.push(Record {
            seed,
            front,
            blocked: a.blocked,
            obs,
            origin: match origin {
                FruitOrigin::FirstPass { prior: true } => "prior",
                FruitOrigin::FirstPass { prior: false } => "first",
                FruitOrigin::SizeStep => "size",
                FruitOrigin::Recall => "recall",
            }
            .into(),
            e: frame.components(d),
            er: lf.sphere.radius - a.radius,
        });
    }
    out
}

/// The four conditions of the tables and "all".
const CONDITIONS: [&str; 5] = ["front-lit", "back-lit", "occl < 50 %", "occl > 50 %", "all"];

fn in_condition(r: &Record, c: usize) -> bool {
    match c {
        0 => r.front,
        1 => !r.front,
        2 => !r.blocked,
        3 => r.blocked,
        _ => true,
    }
}

/// Mean and standard error of `v`.
fn mean_se(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, f64::NAN);
    }
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, (var / n).sqrt())
}

fn norm3(e: [f64; 3]) -> f64 {
    (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt()
}

/// The signed components (view, up, side, radius) of `r`, mm.
fn targets(r: &Record) -> [f64; 4] {
    [r.e[0] * 1e3, r.e[1] * 1e3, r.e[2] * 1e3, r.er * 1e3]
}

/// One table row: n, mean ‖e‖, mean |e_r|, then the four signed means ± se (mm).
fn stats_row(rs: &[&Record]) -> String {
    let pos: Vec<f64> = rs.iter().map(|r| norm3(r.e) * 1e3).collect();
    let rad: Vec<f64> = rs.iter().map(|r| r.er.abs() * 1e3).collect();
    let mut s = format!(
        "{} | {:.2} | {:.2}",
        rs.len(),
        mean_se(&pos).0,
        mean_se(&rad).0
    );
    for k in 0..4 {
        let v: Vec<f64> = rs.iter().map(|r| targets(r)[k]).collect();
        let (m, se) = mean_se(&v);
        let _ = write!(s, " | {m:+.2} ± {se:.2}");
    }
    let v: Vec<f64> = rs.iter().map(|r| along_patch(r)).collect();
    let (m, se) = mean_se(&v);
    let _ = write!(s, " | {m:+.2} ± {se:.2}");
    s
}

/// An observable the bins and corrections use.
#[derive(Clone, Copy)]
struct Feature {
    name: &'static str,
    get: fn(&Record) -> f64,
    /// Bins by fixed edges (categorical features have edges between their values).
    edges: &'static [f64],
}

const FEATURES: [Feature; 8] = [
    Feature {
        name: "estimated visible fraction",
        get: |r| r.obs.visible_fraction,
        edges: &[0.35, 0.5, 0.65, 0.8],
    },
    Feature {
        name: "range (m)",
        get: |r| r.obs.range,
        edges: &[1.1, 1.4, 1.7],
    },
    Feature {
        name: "fitted radius (mm)",
        get: |r| r.obs.radius * 1e3,
        edges: &[39.0, 41.5, 44.0],
    },
    Feature {
        name: "inliers",
        get: |r| r.obs.inliers as f64,
        edges: &[100.0, 200.0, 400.0],
    },
    Feature {
        name: "angle view–up (deg)",
        get: |r| r.obs.view_up_angle.to_degrees(),
        edges: &[80.0, 90.0, 100.0],
    },
    Feature {
        name: "stage (0 first pass, 1 recall)",
        get: |r| f64::from(u8::from(r.obs.recall)),
        edges: &[0.5],
    },
    Feature {
        name: "estimated blocked flag (0/1)",
        get: |r| f64::from(u8::from(r.obs.blocked)),
        edges: &[0.5],
    },
    Feature {
        name: "angle patch axis–view (deg)",
        get: |r| r.obs.patch[0].clamp(-1.0, 1.0).acos().to_degrees(),
        edges: &[10.0, 20.0, 35.0],
    },
];

/// The centre error along the patch axis (mm, + = the centre too far from the seen patch).
fn along_patch(r: &Record) -> f64 {
    (0..3).map(|k| r.e[k] * r.obs.patch[k]).sum::<f64>() * 1e3
}

/// Per-bin means of the error along the patch axis (and of the radius error), by bins of a
/// feature, removed along each fruit's own patch axis.
struct PatchBinned {
    feature: Feature,
    means: Vec<[f64; 2]>,
}

impl PatchBinned {
    fn fit(feature: Feature, rs: &[&Record]) -> PatchBinned {
        let means = bin_means(&feature, rs, |r| [along_patch(r), r.er * 1e3]);
        PatchBinned { feature, means }
    }
}

impl Correction for PatchBinned {
    fn offset(&self, r: &Record) -> [f64; 4] {
        let m = self.means[bin_of(self.feature.edges, (self.feature.get)(r))];
        [
            m[0] * r.obs.patch[0],
            m[0] * r.obs.patch[1],
            m[0] * r.obs.patch[2],
            m[1],
        ]
    }
}

/// The header of a corrections table: one column per condition, mean ‖e‖ / mean |e_r|.
fn correction_header() -> String {
    format!(
        "| correction | {} |\n|---|{}",
        CONDITIONS
            .iter()
            .map(|c| format!("{c} ‖e‖ / \\|e_r\\|"))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(CONDITIONS.len())
    )
}

/// The mean of `value` over the fruits in each bin of `feature` (a bin with fewer than
/// `MIN_BIN` fruits: zero, no offset).
fn bin_means<const K: usize>(
    feature: &Feature,
    rs: &[&Record],
    value: impl Fn(&Record) -> [f64; K],
) -> Vec<[f64; K]> {
    let nb = feature.edges.len() + 1;
    let mut sum = vec![[0.0; K]; nb];
    let mut n = vec![0usize; nb];
    for r in rs {
        let b = bin_of(feature.edges, (feature.get)(r));
        for (acc, v) in sum[b].iter_mut().zip(value(r)) {
            *acc += v;
        }
        n[b] += 1;
    }
    sum.iter()
        .zip(&n)
        .map(|(s, &n)| {
            if n >= MIN_BIN {
                s.map(|x| x / n as f64)
            } else {
                [0.0; K]
            }
        })
        .collect()
}

fn bin_of(edges: &[f64], x: f64) -> usize {
    edges.iter().take_while(|&&e| x >= e).count()
}

fn bin_label(edges: &[f64], b: usize) -> String {
    match (b.checked_sub(1).map(|k| edges[k]), edges.get(b)) {
        (None, Some(hi)) => format!("< {hi}"),
        (Some(lo), Some(hi)) => format!("{lo}–{hi}"),
        (Some(lo), None) => format!("≥ {lo}"),
        (None, None) => "all".into(),
    }
}

/// A correction: the offset (view, up, side, radius; mm) to subtract from a record's errors.
trait Correction {
    fn offset(&self, r: &Record) -> [f64; 4];
}

/// The same offset for every fruit.
struct Constant([f64; 4]);

impl Correction for Constant {
    fn offset(&self, _: &Record) -> [f64; 4] {
        self.0
    }
}

/// Per-bin means of one feature (bins with fewer than `MIN_BIN` fruits: no offset).
struct Binned {
    feature: Feature,
    means: Vec<[f64; 4]>,
}

const MIN_BIN: usize = 8;

impl Binned {
    fn fit(feature: Feature, rs: &[&Record]) -> Binned {
        let means = bin_means(&feature, rs, targets);
        Binned { feature, means }
    }
}

impl Correction for Binned {
    fn offset(&self, r: &Record) -> [f64; 4] {
        self.means[bin_of(self.feature.edges, (self.feature.get)(r))]
    }
}

/// The calibration stage's own model ([`fit_calibration`]): linear in the 11 features of
/// `Observables::features`, by least squares (`robust` false) or fitted for mean ‖e‖ and mean
/// |e_r| (reweighted).
struct Linear(Option<Calibration>);

impl Linear {
    fn fit(rs: &[&Record], robust: bool) -> Linear {
        Linear(fit_calibration(&samples(rs), if robust { 40 } else { 1 }).ok())
    }
}

/// The records as the calibration fit's samples.
pub fn samples(rs: &[&Record]) -> Vec<CalibrationSample> {
    rs.iter()
        .map(|r| CalibrationSample {
            observables: r.obs,
            center_error: r.e,
            radius_error: r.er,
        })
        .collect()
}

impl Correction for Linear {
    fn offset(&self, r: &Record) -> [f64; 4] {
        self.0.as_ref().map_or([0.0; 4], |c| {
            let (d, e) = c.offsets(&r.obs);
            [d[0] * 1e3, d[1] * 1e3, d[2] * 1e3, e * 1e3]
        })
    }
}

/// The mean offset of the `K_NEAREST` fitted fruits nearest in the standardised observables
/// (a flexible learner: if it cannot predict the error, a small model cannot either).
struct Knn {
    points: Vec<(Vec<f64>, [f64; 4])>,
    mean: Vec<f64>,
    sd: Vec<f64>,
}

const K_NEAREST: usize = 40;

fn knn_x(r: &Record) -> Vec<f64> {
    r.obs.features()[1..].to_vec()
}

impl Knn {
    fn fit(rs: &[&Record]) -> Knn {
        let xs: Vec<Vec<f64>> = rs.iter().map(|r| knn_x(r)).collect();
        let p = xs.first().map_or(0, Vec::len);
        let n = xs.len().max(1) as f64;
        let mean: Vec<f64> = (0..p)
            .map(|j| xs.iter().map(|x| x[j]).sum::<f64>() / n)
            .collect();
        let sd: Vec<f64> = (0..p)
            .map(|j| {
                (xs.iter().map(|x| (x[j] - mean[j]).powi(2)).sum::<f64>() / n)
                    .sqrt()
                    .max(1e-9)
            })
            .collect();
        let points = xs
            .into_iter()
            .zip(rs)
            .map(|(x, r)| {
                let z = x
                    .iter()
                    .enumerate()
                    .map(|(j, v)| (v - mean[j]) / sd[j])
                    .collect();
                (z, targets(r))
            })
            .collect();
        Knn { points, mean, sd }
    }
}

impl Correction for Knn {
    fn offset(&self, r: &Record) -> [f64; 4] {
        let z: Vec<f64> = knn_x(r)
            .iter()
            .enumerate()
            .map(|(j, v)| (v - self.mean[j]) / self.sd[j])
            .collect();
        let mut d: Vec<(f64, usize)> = self
            .points
            .iter()
            .enumerate()
            .map(|(i, (x, _))| (x.iter().zip(&z).map(|(a, b)| (a - b).powi(2)).sum(), i))
            .collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0));
        let k = K_NEAREST.min(d.len()).max(1);
        let mut o = [0.0; 4];
        for &(_, i) in d.iter().take(k) {
            for (kk, x) in o.iter_mut().enumerate() {
                *x += self.points.get(i).map_or(0.0, |p| p.1[kk]) / k as f64;
            }
        }
        o
    }
}

/// The constant that minimises mean ‖e − b‖ (the geometric median of the centre errors,
/// Weiszfeld) and mean |e_r − b_r| (the median radius error): the best constant for the
/// metric the tables report, where the mean is the best for the squared error.
fn geometric_median(rs: &[&Record]) -> [f64; 4] {
    let t: Vec<[f64; 4]> = rs.iter().map(|r| targets(r)).collect();
    let mut b = [0.0; 3];
    for _ in 0..200 {
        let (mut num, mut den) = ([0.0; 3], 0.0);
        for x in &t {
            let d = ((x[0] - b[0]).powi(2) + (x[1] - b[1]).powi(2) + (x[2] - b[2]).powi(2))
                .sqrt()
                .max(1e-6);
            for k in 0..3 {
                num[k] += x[k] / d;
            }
            den += 1.0 / d;
        }
        if den > 0.0 {
            b = num.map(|v| v / den);
        }
    }
    let mut rad: Vec<f64> = t.iter().map(|x| x[3]).collect();
    rad.sort_by(f64::total_cmp);
    let med = rad.get(rad.len() / 2).copied().unwrap_or(0.0);
    [b[0], b[1], b[2], med]
}

/// Per-bin means over two features at once (the estimated blocked flag × range bins).
struct Binned2 {
    a: Feature,
    b: Feature,
    means: Vec<[f64; 4]>,
}

impl Binned2 {
    fn cell(&self, r: &Record) -> usize {
        bin_of(self.a.edges, (self.a.get)(r)) * (self.b.edges.len() + 1)
            + bin_of(self.b.edges, (self.b.get)(r))
    }
    fn fit(a: Feature, b: Feature, rs: &[&Record]) -> Binned2 {
        let mut m = Binned2 {
            a,
            b,
            means: vec![[0.0; 4]; (a.edges.len() + 1) * (b.edges.len() + 1)],
        };
        let mut n = vec![0usize; m.means.len()];
        let mut sum = vec![[0.0; 4]; m.means.len()];
        for r in rs {
            let c = m.cell(r);
            let t = targets(r);
            for k in 0..4 {
                sum[c][k] += t[k];
            }
            n[c] += 1;
        }
        for (c, mean) in m.means.iter_mut().enumerate() {
            if n[c] >= MIN_BIN {
                *mean = sum[c].map(|x| x / n[c] as f64);
            }
        }
        m
    }
}

impl Correction for Binned2 {
    fn offset(&self, r: &Record) -> [f64; 4] {
        self.means[self.cell(r)]
    }
}

/// Per condition, mean ‖e‖ and mean |e_r| (mm) of `rs` after subtracting `c`'s offsets
/// (`components` selects which of view / up / side / radius are corrected).
fn corrected(rs: &[&Record], c: &dyn Correction, components: [bool; 4]) -> Vec<(f64, f64)> {
    (0..CONDITIONS.len())
        .map(|cond| {
            let (mut p, mut q, mut n) = (0.0, 0.0, 0usize);
            for r in rs.iter().filter(|r| in_condition(r, cond)) {
                let t = targets(r);
                let o = c.offset(r);
                let d: Vec<f64> = (0..4)
                    .map(|k| if components[k] { t[k] - o[k] } else { t[k] })
                    .collect();
                p += (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                q += d[3].abs();
                n += 1;
            }
            (p / n.max(1) as f64, q / n.max(1) as f64)
        })
        .collect()
}

/// `--bias-report`: the report over the record files `paths` (markdown).
/// With `fit_on` (`--bias-fit-on C.tsv,D.tsv`), also every correction fitted on those files
/// pooled and applied to the report's files (what a calibration fitted on other seeds gives).
pub fn report(paths: &[String], fit_on: Option<&[String]>) -> Result<String> {
    if paths.len() < 2 {
        bail!("--bias-report needs at least two record files (A.tsv,B.tsv): it cross-fits");
    }
    let sets: Vec<Vec<Record>> = paths
        .iter()
        .map(|p| read_records(Path::new(p)))
        .collect::<Result<_>>()?;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# Is the model path's centre error systematic? (`fruits --bias-report {}{}`)\n",
        paths.join(","),
        fit_on.map_or(String::new(), |f| format!(" --bias-fit-on {}", f.join(",")))
    );
    let _ = writeln!(
        out,
        "Each record file is written by `cargo run --release --example fruits -- --scenes 8 --seed S \
         --min-points 30 --breakdown-scenes 0 --model models/default.json --bias-records FILE` \
         (with `--no-calibration` for the model path without its calibration stage, \
         `pipeline::fruit_calibration`), one row per apple found.\n"
    );
    let _ = writeln!(
        out,
        "Errors of the apples the model path found (scored, centre depth 0.8–2 m), in the frame the \
         estimator knows: **view** (sensor → fitted centre, + = too far), **up** (gravity's up made \
         perpendicular to the view, + = too high), **side** (view × up); **r** = fitted − true \
         radius. Means ± standard errors, mm. Conditions as in the tables (the truth's lighting \
         and blocked flag).\n"
    );
    let all: Vec<&Record> = sets.iter().flatten().collect();
    let head = "| n | mean ‖e‖ | mean \\|e_r\\| | view | up | side | r | patch axis |";
    let _ = writeln!(out, "## Per condition\n");
    let _ = writeln!(
        out,
        "| set | condition {head}\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for (i, set) in sets.iter().enumerate() {
        let name = Path::new(&paths[i])
            .file_name()
            .map_or(paths[i].clone(), |f| f.to_string_lossy().into_owned());
        for (c, cname) in CONDITIONS.iter().enumerate() {
            let rs: Vec<&Record> = set.iter().filter(|r| in_condition(r, c)).collect();
            let _ = writeln!(out, "| {name} | {cname} | {} |", stats_row(&rs));
        }
    }
    for (c, cname) in CONDITIONS.iter().enumerate() {
        let rs: Vec<&Record> = all.iter().copied().filter(|r| in_condition(r, c)).collect();
        let _ = writeln!(out, "| pooled | {cname} | {} |", stats_row(&rs));
    }
    let _ = writeln!(
        out,
        "\nRoot mean square of each component (pooled, mm): {}.",
        CONDITIONS
            .iter()
            .enumerate()
            .map(|(c, name)| {
                let rs: Vec<&Record> = all.iter().copied().filter(|r| in_condition(r, c)).collect();
                let n = rs.len().max(1) as f64;
                let rms: Vec<String> = (0..4)
                    .map(|k| {
                        let v = (rs.iter().map(|r| targets(r)[k].powi(2)).sum::<f64>() / n).sqrt();
                        format!("{v:.2}")
                    })
                    .collect();
                format!(
                    "{name} view {} / up {} / side {} / r {}",
                    rms[0], rms[1], rms[2], rms[3]
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
    );
    let _ = writeln!(
        out,
        "\nShare of the mean squared centre error E‖e‖² that the mean offset m explains \
         (‖m‖² / E‖e‖², pooled): {}.",
        CONDITIONS
            .iter()
            .enumerate()
            .map(|(c, name)| {
                let rs: Vec<&Record> = all.iter().copied().filter(|r| in_condition(r, c)).collect();
                let n = rs.len().max(1) as f64;
                let ms: f64 = rs.iter().map(|r| norm3(r.e).powi(2) * 1e6).sum::<f64>() / n;
                let m: Vec<f64> = (0..3)
                    .map(|k| rs.iter().map(|r| r.e[k] * 1e3).sum::<f64>() / n)
                    .collect();
                let m2: f64 = m.iter().map(|x| x * x).sum();
                format!(
                    "{name} {m2:.2} / {ms:.2} mm² ({:.1} %)",
                    100.0 * m2 / ms.max(1e-12)
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
    );
    for (label, cond) in [("all conditions", 4usize), ("occluded > 50 % (truth)", 3)] {
        let _ = writeln!(out, "\n## By observable, {label} (pooled)\n");
        let _ = writeln!(
            out,
            "| observable | bin {head}\n|---|---|---|---|---|---|---|---|---|---|"
        );
        for f in FEATURES {
            for b in 0..=f.edges.len() {
                let rs: Vec<&Record> = all
                    .iter()
                    .copied()
                    .filter(|r| in_condition(r, cond) && bin_of(f.edges, (f.get)(r)) == b)
                    .collect();
                let _ = writeln!(
                    out,
                    "| {} | {} | {} |",
                    f.name,
                    bin_label(f.edges, b),
                    stats_row(&rs)
                );
            }
        }
    }
    // Cross-fitted corrections: fit on one set, apply to every other, pool the corrected.
    let _ = writeln!(
        out,
        "\n## Cross-fitted corrections\n\nEach correction is fitted on one file's fruits and \
         removed from the other files' fruits (every ordered pair; the corrected errors pooled), \
         so no fruit is corrected by a fit that saw it. Mean ‖e‖ (centre, view/up/side \
         corrected) and mean |e_r| (radius) per condition, mm; `none` is the raw error.\n"
    );
    let _ = writeln!(out, "{}", correction_header());
    type Fitter = Box<dyn Fn(&[&Record]) -> Box<dyn Correction>>;
    let mut fitters: Vec<(String, Fitter)> = vec![(
        "none".into(),
        Box::new(|_: &[&Record]| Box::new(Constant([0.0; 4])) as Box<dyn Correction>),
    )];
    fitters.push((
        "constant (mean offset)".into(),
        Box::new(|rs: &[&Record]| {
            let mut m = [0.0; 4];
            for r in rs {
                let t = targets(r);
                for k in 0..4 {
                    m[k] += t[k] / rs.len().max(1) as f64;
                }
            }
            Box::new(Constant(m)) as Box<dyn Correction>
        }),
    ));
    for f in FEATURES {
        fitters.push((
            format!("bins of {}", f.name),
            Box::new(move |rs: &[&Record]| Box::new(Binned::fit(f, rs)) as Box<dyn Correction>),
        ));
    }
    for f in [FEATURES[0], FEATURES[1], FEATURES[3], FEATURES[7]] {
        fitters.push((
            format!("along the patch axis, bins of {}", f.name),
            Box::new(move |rs: &[&Record]| {
                Box::new(PatchBinned::fit(f, rs)) as Box<dyn Correction>
            }),
        ));
    }
    fitters.push((
        "geometric median (best constant for mean ‖e‖)".into(),
        Box::new(|rs: &[&Record]| Box::new(Constant(geometric_median(rs))) as Box<dyn Correction>),
    ));
    fitters.push((
        "bins of estimated blocked flag × range".into(),
        Box::new(|rs: &[&Record]| {
            Box::new(Binned2::fit(FEATURES[6], FEATURES[1], rs)) as Box<dyn Correction>
        }),
    ));
    fitters.push((
        format!("{K_NEAREST} nearest fruits in the standardised observables"),
        Box::new(|rs: &[&Record]| Box::new(Knn::fit(rs)) as Box<dyn Correction>),
    ));
    fitters.push((
        "linear in all observables".into(),
        Box::new(|rs: &[&Record]| Box::new(Linear::fit(rs, false)) as Box<dyn Correction>),
    ));
    fitters.push((
        "linear in all observables, fitted for mean ‖e‖ and mean |e_r| (IRLS)".into(),
        Box::new(|rs: &[&Record]| Box::new(Linear::fit(rs, true)) as Box<dyn Correction>),
    ));
    for (name, fit) in &fitters {
        let mut pooled: Vec<Vec<(f64, f64, usize)>> = vec![Vec::new(); CONDITIONS.len()];
        for (i, a) in sets.iter().enumerate() {
            let fit_on: Vec<&Record> = a.iter().collect();
            let c = fit(&fit_on);
            for (j, b) in sets.iter().enumerate() {
                if i == j {
                    continue;
                }
                let apply: Vec<&Record> = b.iter().collect();
                for (k, v) in corrected(&apply, c.as_ref(), [true; 4])
                    .into_iter()
                    .enumerate()
                {
                    let n = apply.iter().filter(|r| in_condition(r, k)).count();
                    pooled[k].push((v.0, v.1, n));
                }
            }
        }
        let cells: Vec<String> = pooled
            .iter()
            .map(|v| {
                let n: usize = v.iter().map(|x| x.2).sum();
                let p: f64 = v.iter().map(|x| x.0 * x.2 as f64).sum::<f64>() / n.max(1) as f64;
                let q: f64 = v.iter().map(|x| x.1 * x.2 as f64).sum::<f64>() / n.max(1) as f64;
                format!("{p:.3} / {q:.3}")
            })
            .collect();
        let _ = writeln!(out, "| {name} | {} |", cells.join(" | "));
    }
    if let Some(fit_paths) = fit_on {
        let fit_sets: Vec<Record> = fit_paths
            .iter()
            .map(|p| read_records(Path::new(p)))
            .collect::<Result<Vec<_>>>()?
            .into_iter()
            .flatten()
            .collect();
        let _ = writeln!(
            out,
            "\n## Fitted on {} ({} fruits), applied to the files above ({} fruits)\n",
            fit_paths.join(", "),
            fit_sets.len(),
            all.len()
        );
        let _ = writeln!(out, "{}", correction_header());
        let fit_refs: Vec<&Record> = fit_sets.iter().collect();
        for (name, fit) in &fitters {
            let c = fit(&fit_refs);
            let cells: Vec<String> = corrected(&all, c.as_ref(), [true; 4])
                .iter()
                .map(|(p, q)| format!("{p:.3} / {q:.3}"))
                .collect();
            let _ = writeln!(out, "| {name} | {} |", cells.join(" | "));
        }
        let gm = geometric_median(&fit_refs);
        let _ = writeln!(
            out,
            "\nThe geometric-median constant fitted there: view {:+.2}, up {:+.2}, side {:+.2}, r {:+.2} mm.",
            gm[0], gm[1], gm[2], gm[3]
        );
    }
    let in_sample = |c: &dyn Correction| {
        corrected(&all, c, [true; 4])
            .iter()
            .map(|(p, q)| format!("{p:.3} / {q:.3}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(
        out,
        "\nIn-sample (fitted and applied on all the files together; optimistic, conditions in \
         the order of the table): geometric median {}; linear {}; linear (IRLS) {}.",
        in_sample(&Constant(geometric_median(&all))),
        in_sample(&Linear::fit(&all, false)),
        in_sample(&Linear::fit(&all, true))
    );
    Ok(out)
}
