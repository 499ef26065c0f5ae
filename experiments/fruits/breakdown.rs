//! Where the fruit-location error comes from (`--breakdown`): the same estimator on inputs that
//! differ in one factor at a time, against the generator's ground truth.
//!
//! For every scored apple (ground-truth instance points) of a scene:
//! - `sphere, exact`: the apple's returned pixel rays intersected with the true sphere (centre,
//!   nominal radius): what the estimator does on a perfect sphere seen from this view;
//! - `sphere + noise`: the same points with the Kinect depth noise σ(z) = σ₁·z² drawn along each
//!   ray (seeded), the sensor's only effect on a sphere;
//! - `apple, exact`: the rendered apple surface without noise (ray parameter = true depth): the
//!   apple's shape (flattened poles, cavity, calyx, ribs, taper, 12 × 24 facets);
//! - `apple + noise`: the scan itself (what the benchmark scores).
//!
//! The centre error is split along the sensor ray, across it, and along the apple's own axis
//! (its stalk direction), where the pole concavities and the flattening act. A last,
//! diagnostic group gives the default estimator each apple's true axis (spheroid start and a
//! 0.02 rad axis prior): it reads the truth, so it is not an estimator, but it bounds what an
//! axis estimate could gain.
//!
//! Also, per apple and independent of the view, the least-squares sphere of its whole smooth
//! surface (area-weighted samples) against the nominal (equatorial caliper) radius, and the
//! axis cues' angles to each apple's true axis: the level camera's −y, gravity from the camera
//! pose ([`sensor_up`]), and the wood cue (`fruit::axis_cue`) on the true branch points and
//! on every non-apple point, and the streak cue (`fruit::streak_axis`, on the scan's colours;
//! alone and combined with gravity). Each estimator takes its spheroid's "up" from its own
//! settings, from the pose, or from the wood cue ([`Up`]).
//!
//! With `POMONA_STREAK_SWEEP=1`, one `STREAK` line per streak-cue setting and condition on
//! stderr (the knobs of [`streak_variants`]); with `POMONA_STREAK_ONLY=1` the breakdown
//! computes the axis cues only and skips every fit (a quick cue measurement; its fit tables
//! are then empty).
//!
//! With `POMONA_FRUIT_TAILS=1`, one `TAIL<k>` line per apple on stderr for estimator k (the
//! default and those named "default + …", on the scan's own points): point count, visible
//! fraction, depth, the error split as in the table, and the spheroid's axis error and b/a,
//! so the tails of the error can be told apart (`repro` > 0 marks the apples where the
//! spheroid was rejected and the ray-weighted sphere kept).

use pomona::fruit::bound::front_intersection;
use pomona::fruit::streak_axis::{AxisPrior, ColourMeasure, StreakParams, streak_axis};
use pomona::fruit::{
    LmParams, LocateParams, Sphere, SpheroidParams, WoodCueParams, WoodIndex, fit_geometric,
    fit_ray_weighted, fit_spheroid_ray_weighted, inliers_of, locate_fruits,
};
use pomona::synth::OrchardScene;
use pomona::synth::kinect::{Lighting, pixel_dir};
use pomona::synth::vecmath::{add, dot, gauss, norm, scale, sub};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::fmt::Write as _;

/// Input variants, in table order.
pub const VARIANTS: [&str; 4] = [
    "sphere, exact",
    "sphere + noise",
    "apple, exact",
    "apple + noise",
];
/// Tilts (degrees) of the template-axis sensitivity rows (`POMONA_TEMPLATE_SENS=1`).
pub const SENS_TILTS: [f64; 4] = [5.0, 10.0, 20.0, 30.0];
/// The library template rows (`fruit::template::fit_template_ray_weighted` with
/// `FruitShape::fuji()`, started from the default estimator's fit): their names.
pub const TEMPLATE_ROWS: [&str; 10] = [
    "diagnostic: template on the true axis (prior 0.02 rad; reads the truth)",
    "diagnostic: template, true axis tilted 10° (seeded azimuth), prior 10° about it (reads the truth)",
    "diagnostic: template, true axis tilted 20° (seeded azimuth), prior 20° about it (reads the truth)",
    "template, gravity up, axis prior 0.35 rad",
    "template, gravity up, axis prior 0.35 rad, axis search (24 starts on rings about up)",
    "template, wood cue (true branch points, at the default's sphere) prior 0.2 rad where found, else gravity 0.35 rad",
    "template where the wood cue is found (prior 0.2 rad), else the default's fit",
    "template where the wood cue is found (axis held there), else the default's fit",
    "template (gravity, prior 0.35 rad) where its axis ends within 25° of gravity, else the default's fit",
    "template (gravity, prior 0.35 rad) where its robust cost is below the default spheroid's (same points and σ̂), else the default's fit",
];

/// The library template fits of [`TEMPLATE_ROWS`] on one apple's points (sensor frame) from
/// the default estimator's fit `start`: gravity `up`, the true `axis` (diagnostic rows; `phi`
/// the seeded azimuth of their tilt) and the wood cue `wood` (when given).
#[allow(clippy::too_many_arguments)]
fn template_fits(
    pts: &[[f64; 3]],
    truth: &Sphere,
    params: &LocateParams,
    start: &Sphere,
    up: [f64; 3],
    axis: [f64; 3],
    phi: f64,
    wood: Option<&WoodIndex>,
) -> Vec<Option<Sphere>> {
    use pomona::fruit::{RayNoiseParams, TemplateParams, fit_template_ray_weighted};
    let all: Vec<usize> = (0..pts.len()).collect();
    let rp = RayNoiseParams::default();
    let fit_full = |up: [f64; 3], sd: f64, search: bool, held: bool| {
        let tp = TemplateParams {
            up,
            axis_prior: Some(sd),
            axis_search: search,
            fixed_axis: held,
            ..TemplateParams::default()
        };
        fit_template_ray_weighted(pts, &all, [0.0; 3], start, &rp, &tp)
    };
    let fit = |up: [f64; 3], sd: f64, search: bool, held: bool| {
        fit_full(up, sd, search, held).map(|f| f.sphere())
    };
    let gravity = fit_full(up, 0.35, false, false);
    let near_up = gravity.as_ref().map(|f| {
        (
            f.sphere(),
            dot(f.axis, up).clamp(-1.0, 1.0).acos() < 25f64.to_radians(),
        )
    });
    let cheaper = gravity.as_ref().and_then(|f| {
        let sh = spheroid_of(pts, truth, params)?;
        let sp = params.spheroid?;
        let c = pomona::fruit::spheroid_cost(pts, &all, [0.0; 3], &sh, f.sigma_at_1m, &rp, &sp)?;
        Some((f.sphere(), f.cost < c))
    });
    let tilted = |deg: f64| {
        let (e1, e2) = pomona::synth::vecmath::basis(axis);
        let t = deg.to_radians();
        let side = add(scale(e1, phi.cos()), scale(e2, phi.sin()));
        pomona::synth::vecmath::normalize(add(scale(axis, t.cos()), scale(side, t.sin())))
    };
    let cue = wood
        .and_then(|w| w.stalk_direction(start.center, start.radius, up, &WoodCueParams::default()));
    vec![
        fit(axis, 0.02, false, false),
        fit(tilted(10.0), 10f64.to_radians(), false, false),
        fit(tilted(20.0), 20f64.to_radians(), false, false),
        fit(up, 0.35, false, false),
        fit(up, 0.35, true, false),
        cue.map_or_else(
            || fit(up, 0.35, false, false),
            |d| fit(d, 0.2, false, false),
        ),
        cue.map_or(Some(*start), |d| fit(d, 0.2, false, false)),
        cue.map_or(Some(*start), |d| fit(d, 0.2, false, true)),
        near_up.map(|(f, ok)| if ok { f } else { *start }),
        cheaper.map_or(Some(*start), |(f, ok)| Some(if ok { f } else { *start })),
    ]
}

/// Depth bins (true centre depth z, m).
pub const BINS: [(f64, f64); 4] = [(0.0, 1.2), (1.2, 1.6), (1.6, 2.0), (2.0, 9.0)];

#[derive(Default, Clone)]
pub(crate) struct Acc {
    n: usize,
    found: usize,
    pos: f64,
    along: f64,
    lat: f64,
    axial: f64,
    axial_abs: f64,
    rad: f64,
    rad_abs: f64,
}

impl Acc {
    fn add(&mut self, r: Option<(f64, f64, f64, f64, f64)>) {
        self.n += 1;
        if let Some((p, a, l, ax, dr)) = r {
            self.found += 1;
            self.pos += p;
            self.along += a;
            self.lat += l;
            self.axial += ax;
            self.axial_abs += ax.abs();
            self.rad += dr;
            self.rad_abs += dr.abs();
        }
    }
}

/// Gravity's "up" in the sensor frame of `scene`, from its camera pose (world z up): the
/// direction a robot knows from its arm's kinematics or an IMU, like the intrinsics. It is the
/// camera's, not any apple's, truth.
pub fn sensor_up(scene: &OrchardScene) -> [f64; 3] {
    let r = &scene.truth.sensor.pose.rotation;
    [r[0][2], r[1][2], r[2][2]]
}

/// Where an estimator of the breakdown takes its spheroid's "up" from.
#[derive(Clone, Copy, PartialEq, Debug)]
pub enum Up {
    /// Its own settings (`SpheroidParams::up`).
    Own,
    /// The scene's gravity (`sensor_up`, from the camera pose).
    Gravity,
    /// The scene's gravity and the wood cue (`fruit::axis_cue`) with these settings, among
    /// the scan's true branch points (a perfect classifier's) around the search's sphere (the
    /// estimator without its ray-weighted stages): when found, the spheroid starts its axis
    /// there with the cue's axis prior. The branch labels are the scene's class truth, as the
    /// apple points of these rows are; no apple's own truth is read.
    Wood(WoodCueParams),
}

/// Accumulated breakdown over scenes.
#[derive(Default, Clone)]
pub struct Breakdown {
    /// Estimator names and settings compared, and where each takes its spheroid's "up" from.
    pub estimators: Vec<(String, LocateParams, Up)>,
    pub(crate) cells: Vec<[[Acc; 4]; 4]>,
    pub(crate) all: Vec<[Acc; 4]>,
    pub(crate) full_dr: Vec<f64>,
    pub(crate) full_dc: Vec<f64>,
    /// Diagnostic: the default estimator (the one named "(default)") told each apple's true
    /// axis (as its spheroid's start and a tight axis prior). It reads the truth, so it is no
    /// estimator; it shows how much of the error an exact axis estimate could remove.
    pub(crate) oracle_cells: [[Acc; 4]; 4],
    pub(crate) oracle_all: [Acc; 4],
    /// Diagnostic: the exact-shape fit ([`crate::shape_oracle`]) on the two apple inputs
    /// (`apple, exact` and `apple + noise`), by depth bin and over all bins.
    /// `[k][input]`, k: exact shape, mean template on the true axis, mean template on the
    /// spheroid's axis.
    pub(crate) shape_cells: [[[Acc; 4]; 2]; 4],
    pub(crate) shape_all: [[Acc; 2]; 4],
    /// The shape fits and the default estimator on the two apple inputs, by visibility
    /// (`[visible ≥ 0.5, < 0.5]`, the benchmark's occlusion rows).
    pub(crate) shape_vis: [[[Acc; 2]; 2]; 4],
    /// Sensitivity rows (`POMONA_TEMPLATE_SENS=1`), by visibility as `shape_vis`: entry 4 +
    /// 2·t + f is the mean template on the true axis tilted by [`SENS_TILTS`]`[t]`, its axis
    /// held (f = 0) or free with a prior of that size about the tilted axis (f = 1).
    pub(crate) sens_vis: Vec<[[Acc; 2]; 2]>,
    /// The library's template fit (`fruit::template`, [`TEMPLATE_ROWS`]) on the two apple
    /// inputs by visibility, `[row][input][visible ≥ 0.5, < 0.5]`.
    pub(crate) template_vis: Vec<[[Acc; 2]; 2]>,
    /// Run the shape fits ([`crate::shape_oracle`]; about a minute more on 4 scenes).
    pub shape_fits: bool,
    /// Axis starts of the template's axis search (world frame).
    pub(crate) axis_grid: Vec<[f64; 3]>,
    pub(crate) default_vis: [[Acc; 2]; 2],
    /// The axis cues against each apple's true axis (degrees), over the scored apples:
    /// `[level camera −y, gravity from the pose, wood cue on the true branch points, wood cue
    /// on every non-apple point]`; a wood cue's list holds the apples where it was found, and
    /// `cue_gravity[k]` gravity's angle on those same apples.
    pub(crate) cue_angles: [Vec<f64>; 4],
    pub(crate) cue_gravity: [Vec<f64>; 4],
    pub(crate) cue_apples: usize,
    /// The streak cue (`fruit::streak_axis`) on every scored apple, for each of
    /// [`streak_variants`] (only the default unless `POMONA_STREAK_SWEEP` is set).
    pub(crate) streak: Vec<StreakRec>,
}

/// One scored apple's streak cue, taken at the true centre and radius on the scan's points
/// and colours (the cue's own error, apart from the fit's).
#[derive(Clone)]
pub(crate) struct StreakRec {
    /// Index into [`streak_variants`].
    variant: usize,
    /// Unsigned angle to the true axis (degrees), when the cue was found.
    angle: Option<f64>,
    /// Gravity's angle to the true axis on the same apple (degrees).
    gravity: f64,
    back_lit: bool,
    visible: f64,
    /// The cue's spread (its confidence, degrees; 90 when not found).
    spread: f64,
}

/// A streak-cue setting of [`streak_variants`]: name, settings, and the gravity prior (sd in
/// rad, pair dependence) it is combined with, if any.
pub(crate) type StreakVariant = (String, StreakParams, Option<(f64, f64)>);

/// A row of the streak cue's table: its name and which apples it keeps.
type StreakRow<'a> = (&'a str, &'a dyn Fn(&StreakRec) -> bool);

/// The streak cue's settings compared, with the gravity prior it is combined with (sd in
/// rad, pair dependence) if any: the streaks alone, combined with gravity, then (with
/// `POMONA_STREAK_SWEEP` set) the knobs one at a time.
pub(crate) fn streak_variants() -> Vec<StreakVariant> {
    let d = StreakParams::default();
    let mut v = vec![
        ("streaks alone".to_string(), d, None),
        (
            "streaks + gravity prior 0.45 rad, pair dependence 10".to_string(),
            d,
            Some((0.45, 10.0)),
        ),
    ];
    if std::env::var_os("POMONA_STREAK_SWEEP").is_some() {
        for reach in [1.6, 2.4, 4.5] {
            v.push((format!("reach {reach}"), StreakParams { reach, ..d }, None));
        }
        for width in [0.0007, 0.0015] {
            v.push((format!("width {width}"), StreakParams { width, ..d }, None));
        }
        v.push((
            "no outlier rule".to_string(),
            StreakParams { outlier: 10.0, ..d },
            None,
        ));
        for (n, m) in [
            ("chromaticity", ColourMeasure::Chromaticity),
            ("log R/G", ColourMeasure::LogRedGreen),
        ] {
            v.push((n.to_string(), StreakParams { measure: m, ..d }, None));
        }
        for (sd, k) in [
            (0.45, 3.0),
            (0.45, 30.0),
            (0.3, 10.0),
            (0.6, 10.0),
            (0.6, 3.0),
        ] {
            v.push((format!("prior {sd} dep {k}"), d, Some((sd, k))));
        }
    }
    v
}

/// Signed errors of `fit` against `truth` (mm): position, along the sensor→centre ray
/// (negative: towards the sensor), lateral, along the apple's own axis `axis` (positive:
/// towards the stalk), radius.
fn errors(fit: &Sphere, truth: &Sphere, axis: [f64; 3]) -> (f64, f64, f64, f64, f64) {
    let d = sub(fit.center, truth.center);
    let u = scale(truth.center, 1.0 / norm(truth.center));
    let along = dot(d, u);
    let lat = (dot(d, d) - along * along).max(0.0).sqrt();
    (
        norm(d) * 1e3,
        along * 1e3,
        lat * 1e3,
        dot(d, axis) * 1e3,
        (fit.radius - truth.radius) * 1e3,
    )
}

/// The estimator under test on one apple's points: the largest fruit `locate_fruits` finds in
/// the single cluster, if its centre is within r/2 of the truth.
pub(crate) fn estimate(
    points: &[[f64; 3]],
    truth: &Sphere,
    params: &LocateParams,
) -> Option<Sphere> {
    let all: Vec<usize> = (0..points.len()).collect();
    let fruits = locate_fruits(points, &[all], [0.0; 3], params).ok()?;
    let best = fruits.iter().max_by_key(|f| f.inliers.len())?;
    (best.sphere.center_distance(truth) < 0.5 * truth.radius).then_some(best.sphere)
}

/// `params` with the wood cue `w` on one apple's points (see [`Up::Wood`]): the cue among
/// `wood` around the search's sphere, and when found the spheroid's `up` and axis prior set
/// from it. `params` itself when its `spheroid` is off or no cue is found.
fn wood_cued(
    points: &[[f64; 3]],
    truth: &Sphere,
    params: &LocateParams,
    wood: &WoodIndex,
    w: &WoodCueParams,
) -> LocateParams {
    let Some(sp) = params.spheroid else {
        return *params;
    };
    let base = LocateParams {
        ray_fit: None,
        spheroid: None,
        ..*params
    };
    let Some(s0) = estimate(points, truth, &base) else {
        return *params;
    };
    match wood.stalk_direction(s0.center, s0.radius, sp.up, w) {
        Some(d) => LocateParams {
            spheroid: Some(SpheroidParams {
                up: d,
                axis_prior: Some(w.prior_sd),
                ..sp
            }),
            ..*params
        },
        None => *params,
    }
}

/// The default estimator's spheroid on one apple's points, retraced through the same stages
/// as `locate_fruits` (adaptive sphere → window → ray-weighted sphere → spheroid), with the
/// window size and the ray-weighted sphere it started from.
fn spheroid_with(
    points: &[[f64; 3]],
    truth: &Sphere,
    params: &LocateParams,
) -> Option<(pomona::fruit::Spheroid, usize, Sphere)> {
    let (Some(rp), Some(sp)) = (params.ray_fit, params.spheroid) else {
        return None;
    };
    let base = LocateParams {
        ray_fit: None,
        spheroid: None,
        ..*params
    };
    let s0 = estimate(points, truth, &base)?;
    let all: Vec<usize> = (0..points.len()).collect();
    let tau = params.spheres.ransac.threshold;
    let window = inliers_of(points, &all, &s0, (3.0 * tau).max(0.4 * s0.radius));
    let s1 = fit_ray_weighted(points, &window, [0.0; 3], &s0, &rp)
        .filter(|f| params.spheres.ransac.radius_ok(f.sphere.radius) && f.inliers.len() > 4)
        .map_or(s0, |f| f.sphere);
    fit_spheroid_ray_weighted(points, &window, [0.0; 3], &s1, &rp, &sp)
        .map(|(sh, _)| (sh, window.len(), s1))
}

/// [`spheroid_with`]'s spheroid alone.
fn spheroid_of(
    points: &[[f64; 3]],
    truth: &Sphere,
    params: &LocateParams,
) -> Option<pomona::fruit::Spheroid> {
    spheroid_with(points, truth, params).map(|(sh, _, _)| sh)
}

/// Diagnostic (`POMONA_FRUIT_TAILS=1`): one stderr line per apple for `params` (which must
/// have a spheroid stage) on its points, with the spheroid's axis and flattening, retraced
/// through the same stages as `locate_fruits` (adaptive sphere → window → ray-weighted sphere →
/// spheroid), so the tails of the error can be told apart.
fn tail_line(
    estimator: usize,
    points: &[[f64; 3]],
    truth: &Sphere,
    axis: [f64; 3],
    params: &LocateParams,
    visible: f64,
    z: f64,
) {
    if params.ray_fit.is_none() || params.spheroid.is_none() {
        return;
    }
    let Some(fit) = estimate(points, truth, params) else {
        eprintln!(
            "TAIL{estimator} n={} vis={visible:.2} z={z:.2} missed",
            points.len()
        );
        return;
    };
    let (p, along, lat, ax, dr) = errors(&fit, truth, axis);
    let shape = spheroid_with(points, truth, params);
    let u = scale(truth.center, 1.0 / norm(truth.center));
    let view = dot(axis, u).abs().acos().to_degrees();
    let (axis_err, flat, repro, nw, sph) = shape.map_or(
        (f64::NAN, f64::NAN, f64::NAN, 0, f64::NAN),
        |(sh, n, s1)| {
            (
                dot(sh.axis, axis).abs().min(1.0).acos().to_degrees(),
                sh.b / sh.a,
                norm(sub(sh.center, fit.center)) * 1e3,
                n,
                norm(sub(s1.center, truth.center)) * 1e3,
            )
        },
    );
    eprintln!(
        "TAIL{estimator} n={} win={nw} vis={visible:.2} z={z:.2} r={:.1} pos={p:.2} along={along:+.2} lat={lat:.2} axial={ax:+.2} dr={dr:+.2} axis_err={axis_err:.1} axis_view={view:.1} b/a={flat:.3} repro={repro:.2} sph={sph:.2}",
        points.len(),
        truth.radius * 1e3,
    );
}

/// One Markdown row of the breakdown table.
fn row(o: &mut String, est: &str, name: &str, bin: &str, c: &Acc) {
    let f = c.found.max(1) as f64;
    let _ = writeln!(
        o,
        "| {est} | {name} | {bin} | {} | {:.1} % | {:.2} | {:+.2} | {:.2} | {:+.2} / {:.2} | {:+.2} | {:.2} |",
        c.n,
        100.0 * c.found as f64 / c.n.max(1) as f64,
        c.pos / f,
        c.along / f,
        c.lat / f,
        c.axial / f,
        c.axial_abs / f,
        c.rad / f,
        c.rad_abs / f
    );
}

/// A scene's ground-truth apple points grouped by instance, with their pixel rays: what the
/// breakdown and the bound (`--bound`) both start from.
pub(crate) struct ApplePixels<'a> {
    /// The scan's `pixel` field: each point's row-major pixel index.
    pub pixel: &'a [f64],
    /// The point indices of each apple instance (points labelled apple with an instance).
    pub by: std::collections::BTreeMap<i32, Vec<usize>>,
    /// The median true radius of the scene's apples, a stand-in for the pipeline's typical
    /// radius (the median of its well-seen fits).
    pub typical: f64,
    intrinsics: (f64, f64, f64, f64),
    width: usize,
}

impl<'a> ApplePixels<'a> {
    /// `None` when the scan has no labels, instances or pixel field.
    pub fn of(scene: &'a OrchardScene) -> Option<Self> {
        let cloud = &scene.cloud;
        let (Some(labels), Some(inst)) = (&cloud.labels, &cloud.instances) else {
            return None;
        };
        let pixel = &cloud.fields.iter().find(|f| f.name == "pixel")?.values;
        let mut by: std::collections::BTreeMap<i32, Vec<usize>> = Default::default();
        for i in 0..cloud.len() {
            if labels[i] == pomona::Class::Apple.id() && inst[i] >= 0 {
                by.entry(inst[i]).or_default().push(i);
            }
        }
        let mut r: Vec<f64> = scene.truth.apples.iter().map(|a| a.radius).collect();
        r.sort_by(f64::total_cmp);
        Some(ApplePixels {
            pixel,
            by,
            typical: r.get(r.len() / 2).copied().unwrap_or(0.04),
            intrinsics: scene.truth.sensor.params.intrinsics(),
            width: scene.frame.width,
        })
    }

    /// The pixel ray (direction with unit depth) of each point in `idx`.
    pub fn rays(&self, idx: &[usize]) -> Vec<[f64; 3]> {
        let w = self.width;
        idx.iter()
            .map(|&i| {
                let px = self.pixel[i] as usize;
                pixel_dir(self.intrinsics, (px % w) as f64, (px / w) as f64)
            })
            .collect()
    }
}

impl Breakdown {
    /// Adds one scene's scored apples (`min_points` as in the benchmark).
    pub fn add_scene(&mut self, scene: &OrchardScene, min_points: usize) {
        let ne = self.estimators.len();
        if self.axis_grid.is_empty() {
            self.axis_grid = crate::shape_oracle::sphere_directions(48);
        }
        self.cells.resize(ne, Default::default());
        self.all.resize(ne, Default::default());
        let cloud = &scene.cloud;
        let Some(ap) = ApplePixels::of(scene) else {
            return;
        };
        let (pixel, by, typical) = (ap.pixel, &ap.by, ap.typical);
        let kp = &scene.truth.sensor.params;
        let up = sensor_up(scene);
        // The wood cue's indexes: the true branch points (a classifier's branch labels at
        // best), and every point not labelled apple (leaves included: what a cue without a
        // classifier would see).
        let (branch, non_apple) = match &cloud.labels {
            Some(l) => (
                (0..cloud.len())
                    .filter(|&i| l[i] == pomona::Class::Branch.id())
                    .collect::<Vec<_>>(),
                (0..cloud.len())
                    .filter(|&i| l[i] != pomona::Class::Apple.id())
                    .collect::<Vec<_>>(),
            ),
            None => (Vec::new(), Vec::new()),
        };
        let cue = WoodCueParams::default();
        let woods = [
            WoodIndex::new(&cloud.positions, &branch).ok(),
            WoodIndex::new(&cloud.positions, &non_apple).ok(),
        ];
        let estimators: Vec<(String, LocateParams)> = self
            .estimators
            .iter()
            .map(|(n, p, how)| {
                let mut p = *p;
                if *how != Up::Own
                    && let Some(sp) = p.spheroid.as_mut()
                {
                    sp.up = up;
                }
                if *how != Up::Own
                    && let Some(t) = p.template.as_mut()
                {
                    t.up = up;
                }
                (n.clone(), p)
            })
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(scene.truth.generator.view_seed ^ 0xb7ea_c0de);
        for a in &scene.truth.apples {
            if a.points_kept < min_points || a.visible_fraction < 0.1 {
                continue;
            }
            let Some(idx) = by.get(&a.instance) else {
                continue;
            };
            let truth = Sphere {
                center: a.centre,
                radius: a.radius,
            };
            // The apple's axis in the sensor frame (the scene's apples are in the world frame).
            let rot = &scene.truth.sensor.pose.rotation;
            let wa = scene.apples[a.instance as usize].axis;
            let axis = [dot(rot[0], wa), dot(rot[1], wa), dot(rot[2], wa)];
            let z = norm(a.centre);
            {
                // The cues' angles to the true axis (the cue taken at the true centre and
                // radius: the cue's own error, apart from the fit's).
                let ang = |d: [f64; 3]| dot(d, axis).clamp(-1.0, 1.0).acos().to_degrees();
                self.cue_apples += 1;
                self.cue_angles[0].push(ang([0.0, -1.0, 0.0]));
                self.cue_angles[1].push(ang(up));
                for (k, w) in woods.iter().enumerate() {
                    if let Some(d) = w
                        .as_ref()
                        .and_then(|w| w.stalk_direction(a.centre, a.radius, up, &cue))
                    {
                        self.cue_angles[2 + k].push(ang(d));
                        self.cue_gravity[2 + k].push(ang(up));
                    }
                }
                if let Some(colors) = &cloud.colors {
                    let back_lit = scene.truth.sensor.light.lighting == Lighting::BackLit;
                    for (variant, (_, sp, pr)) in streak_variants().iter().enumerate() {
                        let prior = pr.map(|(sd, k)| AxisPrior {
                            up,
                            sd,
                            pair_dependence: k,
                        });
                        let s = streak_axis(
                            &cloud.positions,
                            colors,
                            idx,
                            a.centre,
                            a.radius,
                            Some([0.0; 3]),
                            prior.as_ref(),
                            sp,
                        );
                        self.streak.push(StreakRec {
                            variant,
                            angle: s.map(|s| dot(s.axis, axis).abs().min(1.0).acos().to_degrees()),
                            gravity: ang(up),
                            back_lit,
                            visible: a.visible_fraction,
                            spread: s.map_or(90.0, |s| s.spread.to_degrees()),
                        });
                    }
                }
            }
            if std::env::var_os("POMONA_STREAK_ONLY").is_some() {
                continue;
            }
            let bin = BINS.iter().position(|b| z >= b.0 && z < b.1).unwrap_or(3);
            let dirs = ap.rays(idx);
            let sph_exact: Vec<[f64; 3]> = dirs
                .iter()
                .filter_map(|&d| front_intersection([0.0; 3], d, &truth).map(|t| scale(d, t)))
                .collect();
            let sph_noisy: Vec<[f64; 3]> = dirs
                .iter()
                .filter_map(|&d| {
                    front_intersection([0.0; 3], d, &truth)
                        .map(|t| scale(d, t + kp.sigma(t) * gauss(&mut rng)))
                })
                .collect();
            let app_exact: Vec<[f64; 3]> = idx
                .iter()
                .zip(&dirs)
                .map(|(&i, &d)| scale(d, scene.frame.true_depth[pixel[i] as usize]))
                .collect();
            let app_noisy: Vec<[f64; 3]> = idx.iter().map(|&i| cloud.positions[i]).collect();
            for (v, pts) in [sph_exact, sph_noisy, app_exact, app_noisy]
                .iter()
                .enumerate()
            {
                let vis_row = usize::from(a.visible_fraction < 0.5);
                for (k, (name, params)) in estimators.iter().enumerate() {
                    let r = if pts.len() >= 5 {
                        let cued = match (self.estimators[k].2, &woods[0]) {
                            (Up::Wood(cue), Some(w)) => wood_cued(pts, &truth, params, w, &cue),
                            _ => *params,
                        };
                        estimate(pts, &truth, &cued).map(|s| errors(&s, &truth, axis))
                    } else {
                        None
                    };
                    self.cells[k][v][bin].add(r);
                    self.all[k][v].add(r);
                    if v >= 2 && name.contains("(default)") {
                        self.default_vis[v - 2][vis_row].add(r);
                        let start = if pts.len() >= 5 {
                            estimate(pts, &truth, params)
                        } else {
                            None
                        };
                        let fits = start.map_or_else(
                            || vec![None; TEMPLATE_ROWS.len()],
                            |s| {
                                let phi = std::f64::consts::TAU
                                    * ((a.instance as f64 * 0.618_033_988_75).fract());
                                template_fits(
                                    pts,
                                    &truth,
                                    params,
                                    &s,
                                    up,
                                    axis,
                                    phi,
                                    woods[0].as_ref(),
                                )
                            },
                        );
                        self.template_vis
                            .resize(TEMPLATE_ROWS.len(), Default::default());
                        for (k, f) in fits.iter().enumerate() {
                            let r = f
                                .filter(|f| f.center_distance(&truth) < 0.5 * truth.radius)
                                .map(|f| errors(&f, &truth, axis));
                            self.template_vis[k][v - 2][vis_row].add(r);
                        }
                    }
                }
                if v >= 2 && self.shape_fits {
                    // The shape fits, in the world frame where the generator's shape lives.
                    let pose = &scene.truth.sensor.pose;
                    let world: Vec<[f64; 3]> = pts
                        .iter()
                        .map(|&p| add(pose.position, pose.to_world_dir(p)))
                        .collect();
                    let depths: Vec<f64> = pts.iter().map(|p| p[2]).collect();
                    let apple = &scene.apples[a.instance as usize];
                    let mean = crate::shape_oracle::mean_template(apple);
                    let est = estimators
                        .iter()
                        .find(|(n, _)| n.contains("(default)"))
                        .and_then(|(_, p)| spheroid_of(pts, &truth, p))
                        .map(|sh| {
                            let axis_w = pose.to_world_dir(sh.axis);
                            [1.0, -1.0].map(|sign| pomona::synth::apple::Apple {
                                centre: add(pose.position, pose.to_world_dir(sh.center)),
                                radius: sh.a,
                                axis: scale(axis_w, sign),
                                ..mean.clone()
                            })
                        });
                    let fit = |shape: &pomona::synth::apple::Apple| {
                        crate::shape_oracle::fit(
                            shape,
                            &world,
                            &depths,
                            pose.position,
                            kp,
                            false,
                            None,
                            None,
                        )
                    };
                    let searched = est.as_ref().and_then(|[up, _]| {
                        crate::shape_oracle::fit_axis_search(
                            up,
                            &self.axis_grid,
                            Some((typical, 0.05 * typical)),
                            &world,
                            &depths,
                            pose.position,
                            kp,
                        )
                    });
                    let fits = [
                        fit(apple),
                        fit(&mean),
                        est.and_then(|[up, down]| match (fit(&up), fit(&down)) {
                            (Some(u), Some(d)) => Some(if u.3 <= d.3 { u } else { d }),
                            (u, d) => u.or(d),
                        }),
                        searched,
                    ];
                    // Sensitivity (`POMONA_TEMPLATE_SENS=1`): the mean template on the true
                    // axis tilted by a seeded random angle, the axis held or free with a prior
                    // of that size about the tilted one.
                    let sens: Vec<Option<crate::shape_oracle::ShapeFit>> =
                        if std::env::var_os("POMONA_TEMPLATE_SENS").is_some() {
                            let mut srng = ChaCha8Rng::seed_from_u64(
                                scene.truth.generator.view_seed ^ 0x7e3a_5e75 ^ a.instance as u64,
                            );
                            let phi =
                                std::f64::consts::TAU * rand::RngExt::random::<f64>(&mut srng);
                            SENS_TILTS
                                .iter()
                                .flat_map(|&deg| {
                                    let t = pomona::synth::apple::Apple {
                                        axis: crate::shape_oracle::tilted(
                                            apple.axis,
                                            deg.to_radians(),
                                            phi,
                                        ),
                                        ..mean.clone()
                                    };
                                    [false, true].map(|free| {
                                        crate::shape_oracle::fit(
                                            &t,
                                            &world,
                                            &depths,
                                            pose.position,
                                            kp,
                                            free,
                                            None,
                                            Some(deg.to_radians()),
                                        )
                                    })
                                })
                                .collect()
                        } else {
                            Vec::new()
                        };
                    let fits: Vec<_> = fits.into_iter().chain(sens).collect();
                    if self.sens_vis.len() < fits.len() {
                        self.sens_vis.resize(fits.len(), Default::default());
                    }
                    for (k, f) in fits.iter().enumerate() {
                        let r = f.and_then(|(c, radius, _, _)| {
                            let d = crate::shape_oracle::to_sensor_dir(
                                &pose.rotation,
                                sub(c, apple.centre),
                            );
                            let fit = Sphere {
                                center: add(a.centre, d),
                                radius,
                            };
                            (fit.center_distance(&truth) < 0.5 * truth.radius)
                                .then(|| errors(&fit, &truth, axis))
                        });
                        if k >= 4 {
                            self.sens_vis[k][v - 2][vis_row].add(r);
                            continue;
                        }
                        self.shape_cells[k][v - 2][bin].add(r);
                        self.shape_all[k][v - 2].add(r);
                        self.shape_vis[k][v - 2][vis_row].add(r);
                    }
                }
                if let Some((_, dp)) = estimators.iter().find(|(n, _)| n.contains("(default)"))
                    && let Some(sp) = dp.spheroid
                {
                    let told = LocateParams {
                        spheroid: Some(SpheroidParams {
                            up: axis,
                            axis_prior: Some(0.02),
                            ..sp
                        }),
                        ..*dp
                    };
                    let r = if pts.len() >= 5 {
                        estimate(pts, &truth, &told).map(|s| errors(&s, &truth, axis))
                    } else {
                        None
                    };
                    self.oracle_cells[v][bin].add(r);
                    self.oracle_all[v].add(r);
                    if v == 3 && std::env::var_os("POMONA_FRUIT_TAILS").is_some() {
                        for (k, (name, p)) in estimators.iter().enumerate() {
                            if name.starts_with("default") || name.contains("(default)") {
                                tail_line(k, pts, &truth, axis, p, a.visible_fraction, z);
                            }
                        }
                    }
                }
            }
            // The whole smooth surface's least-squares sphere (world frame).
            let apple = &scene.apples[a.instance as usize];
            let mut surf = Vec::new();
            let (nt, np) = (90, 180);
            let mut wts = Vec::new();
            for i in 0..nt {
                let th = std::f64::consts::PI * (i as f64 + 0.5) / nt as f64;
                for j in 0..np {
                    let ph = std::f64::consts::TAU * (j as f64 + 0.5) / np as f64;
                    let r = apple.radius_at(th, ph);
                    let (e1, e2) = pomona::synth::vecmath::basis(apple.axis);
                    let dir = add(
                        scale(apple.axis, th.cos()),
                        add(
                            scale(e1, th.sin() * ph.cos()),
                            scale(e2, th.sin() * ph.sin()),
                        ),
                    );
                    surf.push(add(apple.centre, scale(dir, r)));
                    // Area weight ≈ r² sin θ (ignores the surface slope).
                    wts.push(((r * r * th.sin()) * 1e6).round().max(1.0) as usize);
                }
            }
            // Weighted LM via repetition would be heavy; subsample proportionally instead.
            let total: usize = wts.iter().sum();
            let step = (total / 20_000).max(1);
            let mut acc = 0usize;
            let mut pick = Vec::new();
            for (k, &wt) in wts.iter().enumerate() {
                acc += wt;
                while acc >= step {
                    acc -= step;
                    pick.push(k);
                }
            }
            let init = Sphere {
                center: apple.centre,
                radius: apple.radius,
            };
            if let Some(f) = fit_geometric(&surf, &pick, &init, &LmParams::default()) {
                self.full_dr.push((f.sphere.radius - apple.radius) * 1e3);
                self.full_dc
                    .push(norm(sub(f.sphere.center, apple.centre)) * 1e3);
            }
        }
    }

    /// The streak cue's row of the axis-cue table, then its split by lighting, visibility
    /// and confidence (unsigned angles: the cue has no sign; gravity's are signed, as above),
    /// and with `POMONA_STREAK_SWEEP` one line per knob setting on stderr.
    fn streak_rows(&self, o: &mut String, med: impl Fn(&[f64]) -> f64, m: impl Fn(&[f64]) -> f64) {
        let stats = |recs: &[&StreakRec]| {
            let a: Vec<f64> = recs.iter().filter_map(|r| r.angle).collect();
            let g: Vec<f64> = recs
                .iter()
                .filter(|r| r.angle.is_some())
                .map(|r| r.gravity)
                .collect();
            let within = a.iter().filter(|x| **x <= 15.0).count();
            (recs.len(), a, g, within)
        };
        let variants = streak_variants();
        let of = |v: usize, keep: &dyn Fn(&StreakRec) -> bool| {
            stats(
                &self
                    .streak
                    .iter()
                    .filter(|r| r.variant == v && keep(r))
                    .collect::<Vec<_>>(),
            )
        };
        for (v, (name, _, _)) in variants.iter().enumerate().take(2) {
            let (n, a, g, _) = of(v, &|_| true);
            if n == 0 {
                return;
            }
            let _ = writeln!(
                o,
                "| streak cue (`fruit::streak_axis`, defaults, unsigned): {name} | {:.1} % | {:.1} / {:.1} | {:.1} / {:.1} |",
                100.0 * a.len() as f64 / n as f64,
                m(&a),
                med(&a),
                m(&g),
                med(&g)
            );
        }
        let _ = writeln!(
            o,
            "\nThe streak cue by condition (at the true centre and radius, on the scan's points and colours; unsigned angle in degrees; \"≤ 15°\": share of all the row's apples with the cue found within 15° of the true axis; spread: the cue's confidence, `StreakAxis::spread`):\n\n| cue | apples | n | found | angle mean / median | ≤ 15° | gravity on the same apples, mean / median |\n|---|---|---|---|---|---|---|"
        );
        let rows: [StreakRow; 8] = [
            ("all", &|_| true),
            ("front-lit", &|r| !r.back_lit),
            ("back-lit", &|r| r.back_lit),
            ("visible ≥ 0.5", &|r| r.visible >= 0.5),
            ("visible < 0.5", &|r| r.visible < 0.5),
            ("spread ≤ 10°", &|r| r.spread <= 10.0),
            ("front-lit, spread ≤ 10°", &|r| {
                !r.back_lit && r.spread <= 10.0
            }),
            ("spread ≤ 15°", &|r| r.spread <= 15.0),
        ];
        for (v, (vname, _, _)) in variants.iter().enumerate().take(2) {
            for (name, keep) in rows {
                let (n, a, g, w) = of(v, keep);
                let _ = writeln!(
                    o,
                    "| {vname} | {name} | {n} | {:.1} % | {:.1} / {:.1} | {:.1} % | {:.1} / {:.1} |",
                    100.0 * a.len() as f64 / n.max(1) as f64,
                    m(&a),
                    med(&a),
                    100.0 * w as f64 / n.max(1) as f64,
                    m(&g),
                    med(&g)
                );
            }
        }
        if variants.len() > 1 {
            for (v, (name, _, _)) in variants.iter().enumerate() {
                for (cond, keep) in rows.iter().take(5) {
                    let (n, a, _, w) = of(v, keep);
                    eprintln!(
                        "STREAK {name:>16} | {cond:>14} | n {n:3} found {:5.1} % | mean {:5.1} median {:5.1} | <=15 {:5.1} %",
                        100.0 * a.len() as f64 / n.max(1) as f64,
                        m(&a),
                        med(&a),
                        100.0 * w as f64 / n.max(1) as f64
                    );
                }
            }
        }
    }

    /// The breakdown as Markdown.
    pub fn markdown(&self) -> String {
        let mut o = String::new();
        let _ = writeln!(
            o,
            "| estimator | input | depth z (m) | apples | found | position (mm) | along ray (mm, − = towards sensor) | lateral (mm) | along apple axis signed / abs (mm, + = towards stalk) | radius signed (mm) | radius abs (mm) |"
        );
        let _ = writeln!(o, "|---|---|---|---|---|---|---|---|---|---|---|");
        let oracle = "diagnostic: the default given each apple's true axis (reads the truth)";
        let has_oracle = self.oracle_all.iter().any(|c| c.n > 0);
        let groups = self
            .estimators
            .iter()
            .map(|(e, _, _)| e.as_str())
            .enumerate()
            .map(|(k, e)| (e, &self.cells[k], &self.all[k]))
            .chain(has_oracle.then_some((oracle, &self.oracle_cells, &self.oracle_all)));
        for (est, cells, all) in groups {
            for (v, name) in VARIANTS.iter().enumerate() {
                let rows = cells[v]
                    .iter()
                    .zip(
                        BINS.iter()
                            .map(|b| format!("{:.1}–{:.1}", b.0, b.1.min(3.0))),
                    )
                    .chain(std::iter::once((&all[v], "all".to_string())));
                for (c, bin) in rows {
                    row(&mut o, est, name, &bin, c);
                }
            }
        }
        const SHAPE_NAMES: [&str; 4] = [
            "diagnostic: exact shape, centre and scale free, from the truth (reads the truth)",
            "diagnostic: the generator's mean Fuji shape on the true axis, from the truth (reads the truth)",
            "the generator's mean Fuji shape on the default's spheroid axis, from its spheroid (optimistic template)",
            "the generator's mean Fuji shape, axis searched (48 starts over the sphere, then refined; radius prior: the scene's median true radius, sd 5 %, as the scan prior), from the spheroid (optimistic template)",
        ];
        if self.shape_all[0].iter().any(|c| c.n > 0) {
            for (k, est) in SHAPE_NAMES.iter().enumerate() {
                for (v, name) in VARIANTS[2..].iter().enumerate() {
                    let rows = self.shape_cells[k][v]
                        .iter()
                        .zip(
                            BINS.iter()
                                .map(|b| format!("{:.1}–{:.1}", b.0, b.1.min(3.0))),
                        )
                        .chain(std::iter::once((&self.shape_all[k][v], "all".to_string())));
                    for (c, bin) in rows {
                        row(&mut o, est, name, &bin, c);
                    }
                }
            }
            let _ = writeln!(
                o,
                "\nBy visibility (the benchmark's occlusion rows), on the same apples, position / radius abs (mm): the default estimator against the four shape fits above (exact; mean shape, true axis; mean shape, spheroid axis; mean shape, axis searched).\n"
            );
            let _ = writeln!(
                o,
                "| input | visible | apples | default | exact shape | mean shape, true axis | mean shape, spheroid axis | mean shape, axis searched |"
            );
            let _ = writeln!(o, "|---|---|---|---|---|---|---|---|");
            let cell = |c: &Acc| {
                let f = c.found.max(1) as f64;
                format!("{:.2} / {:.2} ({})", c.pos / f, c.rad_abs / f, c.found)
            };
            for (v, name) in VARIANTS[2..].iter().enumerate() {
                for (k, vis) in ["≥ 0.5", "< 0.5"].iter().enumerate() {
                    let d = &self.default_vis[v][k];
                    let _ = writeln!(
                        o,
                        "| {name} | {vis} | {} | {} | {} | {} | {} | {} |",
                        d.n,
                        cell(d),
                        cell(&self.shape_vis[0][v][k]),
                        cell(&self.shape_vis[1][v][k]),
                        cell(&self.shape_vis[2][v][k]),
                        cell(&self.shape_vis[3][v][k]),
                    );
                }
            }
        }
        if !self.template_vis.is_empty() {
            let _ = writeln!(
                o,
                "\nThe library's template fit (`fruit::template`, `FruitShape::fuji()`: the generator's own mean shape, so optimistic here; centre, equatorial radius and axis free, started from the default's fit), position / radius abs (mm) by visibility, beside the default on the same apples.\n\n| estimator | input | visible | apples | default | template |\n|---|---|---|---|---|---|"
            );
            let cell = |c: &Acc| {
                let f = c.found.max(1) as f64;
                format!("{:.2} / {:.2} ({})", c.pos / f, c.rad_abs / f, c.found)
            };
            for (k, est) in TEMPLATE_ROWS.iter().enumerate() {
                for (v, name) in VARIANTS[2..].iter().enumerate() {
                    for (j, vis) in ["≥ 0.5", "< 0.5"].iter().enumerate() {
                        let d = &self.default_vis[v][j];
                        let _ = writeln!(
                            o,
                            "| {est} | {name} | {vis} | {} | {} | {} |",
                            d.n,
                            cell(d),
                            cell(&self.template_vis[k][v][j]),
                        );
                    }
                }
            }
        }
        if self.sens_vis.len() > 4 {
            let _ = writeln!(
                o,
                "\nSensitivity of the mean template to its axis (`POMONA_TEMPLATE_SENS=1`): the true axis tilted by a seeded random angle (one random azimuth per apple), position / radius abs (mm) by visibility.\n\n| input | visible | tilt | axis held | axis free, prior sd = tilt about the tilted axis |\n|---|---|---|---|---|"
            );
            let cell = |c: &Acc| {
                let f = c.found.max(1) as f64;
                format!("{:.2} / {:.2} ({})", c.pos / f, c.rad_abs / f, c.found)
            };
            for (v, name) in VARIANTS[2..].iter().enumerate() {
                for (k, vis) in ["≥ 0.5", "< 0.5"].iter().enumerate() {
                    for (t, deg) in SENS_TILTS.iter().enumerate() {
                        let _ = writeln!(
                            o,
                            "| {name} | {vis} | {deg:.0}° | {} | {} |",
                            cell(&self.sens_vis[4 + 2 * t][v][k]),
                            cell(&self.sens_vis[5 + 2 * t][v][k]),
                        );
                    }
                }
            }
        }
        let m = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        if self.cue_apples > 0 {
            let med = |v: &[f64]| {
                let mut s = v.to_vec();
                s.sort_by(f64::total_cmp);
                s.get(s.len() / 2).copied().unwrap_or(f64::NAN)
            };
            let _ = writeln!(
                o,
                "\nAxis cues against the true axis ({} scored apples; a wood cue taken at the true centre and radius, `fruit::WoodIndex::stalk_direction` with its defaults), angle in degrees:\n\n| cue | found | angle mean / median | gravity's angle on the same apples, mean / median |\n|---|---|---|---|",
                self.cue_apples
            );
            let names = [
                "the level camera's −y",
                "gravity from the camera pose",
                "wood cue, true branch points",
                "wood cue, every non-apple point (leaves too)",
            ];
            for (k, name) in names.iter().enumerate() {
                let (a, g) = (&self.cue_angles[k], &self.cue_gravity[k]);
                let same = if k >= 2 {
                    format!("{:.1} / {:.1}", m(g), med(g))
                } else {
                    "".into()
                };
                let _ = writeln!(
                    o,
                    "| {name} | {:.1} % | {:.1} / {:.1} | {same} |",
                    100.0 * a.len() as f64 / self.cue_apples as f64,
                    m(a),
                    med(a)
                );
            }
            self.streak_rows(&mut o, med, m);
        }
        let _ = writeln!(
            o,
            "\nWhole smooth apple surface (area-weighted least-squares sphere, {} apples): radius − nominal {:+.2} mm on average (range {:+.2} to {:+.2}), centre offset {:.2} mm.",
            self.full_dr.len(),
            m(&self.full_dr),
            self.full_dr.iter().copied().fold(f64::INFINITY, f64::min),
            self.full_dr
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max),
            m(&self.full_dc)
        );
        o
    }
}
