//! `--pair-errors`: one `PAIR` line (stderr) per scored apple in the depth range, with
//! the errors of the model path and of the ground-truth-points path on the same apple, so that
//! the model path's excess error can be traced to the apples that carry it (issue 7 item 5).
//!
//! Per apple: the model path's fruit (its position and signed radius error, inliers, how many
//! of them are the apple's own true points, leaf, branch, another apple's or other points, the
//! share of the apple's seen points among them, and the stage that produced it,
//! [`FruitOrigin`]); the ground-truth path's fit (all the apple's points, no prior, as in the
//! fitting-floor table); the same with the scan's own size prior (the model path's typical
//! radius, `FruitOptions::scan_prior`), which the model path has and the ground-truth path
//! has not; and the model fruit's own true inliers alone, refitted with that prior ("clean"),
//! which separates the foreign points' share of the excess from the lost own points' share.
//! Then trial refits of the model fruit from its sphere, with the same refinement and prior
//! ([`refine_candidates`], the window its pool): on all its inliers (`self`), without the
//! foreign ones (`own`, an oracle), without the other apples' (`noapple`) or the leaf, branch
//! and other points (`noclass`, both oracles), without the points below the recall pass's R − G
//! threshold (`col`) or below the leaf chroma median plus half (`chmid`) or a quarter (`chq1`)
//! of the way to the apple median, without the points another fruit explains better (`excl`),
//! and `excl` with `chq1` (`exq1`, the removals of `pipeline::fruit_support` but its facing
//! rule), without the points facing away from the sensor (`facing`, its
//! `SupportParams::min_facing`, session 17); with the
//! apple's true points the fruit does not hold added to its inliers (`addown`), only those of
//! them the classifier did not call apple (`addlost`) or only those it did (`addrej`: in a
//! fruit-point cluster but left out by the fit or the support refit), and every true point of
//! the apple alone (`allown`; all oracles: what the lost own points cost), with the counts
//! `miss_pa` / `miss_pn` of those points by predicted class and `miss_near` / `miss_nearq1`
//! within 10 mm of the fruit's sphere (and of at least the `chq1` chroma); a set equal to
//! the inliers prints the `self` refit. Each scene also prints a `STAGES` line: the model
//! path's stage times (ms). A path that did not find the apple
//! prints `nan`. To read them: group by `origin` or by the foreign share `1 − own/inl`, and
//! sort by the excess `m_pos − p_pos`.

use anyhow::Result;
use pomona::fruit::{
    FruitCandidate, LocateParams, SizePrior, Sphere, locate_fruits, match_spheres,
    refine_candidates,
};
use pomona::pipeline::fruits::{FruitOptions, FruitOrigin, FruitScene};
use pomona::synth::kinect::Lighting;

/// The position error (m) along the view ray of `fit` against `truth` (+ = away from the
/// sensor at the origin).
fn along(fit: &Sphere, truth: &Sphere) -> f64 {
    let c = truth.center;
    let n = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt().max(1e-12);
    (0..3)
        .map(|k| (fit.center[k] - c[k]) * c[k] / n)
        .sum::<f64>()
}

/// Writes the `PAIR` lines of one scene (see the module documentation).
pub fn lines(
    scene: &pomona::synth::OrchardScene,
    index: usize,
    fs: &FruitScene,
    params: &LocateParams,
    min_points: usize,
) -> Result<()> {
    let cloud = &scene.cloud;
    // The model path's stage times (ms), to see what a change costs where.
    let stages: Vec<String> = fs
        .timings
        .iter()
        .map(|t| format!("{}={:.1}", t.stage.replace(' ', "_"), t.seconds * 1e3))
        .collect();
    eprintln!("STAGES scene={index} {}", stages.join(" "));
    let (Some(labels), Some(inst)) = (&cloud.labels, &cloud.instances) else {
        return Ok(());
    };
    let apple = pomona::Class::Apple.id();
    let (seen, truth) = super::seen_apples(scene);
    let model: Vec<Sphere> = fs.located.iter().map(|f| f.sphere).collect();
    let (mm, _) = match_spheres(&model, &truth);
    let gt = super::truth_method(scene, params)?;
    let (mg, _) = match_spheres(&gt.spheres, &truth);
    let prior_params = fs
        .typical_radius
        .zip(FruitOptions::default().scan_prior)
        .map(|(t, rel)| LocateParams {
            size_prior: Some(SizePrior::new(2.0 * t, rel * 2.0 * t)),
            ..*params
        });
    let mp = match &prior_params {
        Some(pp) => Some(match_spheres(&super::truth_method(scene, pp)?.spheres, &truth).0),
        None => None,
    };
    let lit = if scene.truth.sensor.light.lighting == Lighting::FrontLit {
        "front"
    } else {
        "back"
    };
    let nan = f64::NAN;
    for (t, a) in seen.iter().enumerate() {
        if !(super::is_scored(a, min_points) && super::in_range(a.centre[2])) {
            continue;
        }
        let ts = &truth[t];
        let own_total = (0..cloud.len())
            .filter(|&i| labels[i] == apple && inst[i] == a.instance)
            .count();
        let err = |s: &Sphere| {
            (
                s.center_distance(ts) * 1e3,
                (s.radius - ts.radius) * 1e3,
                along(s, ts) * 1e3,
            )
        };
        let (m_pos, m_rad, m_along) = mm[t].fruit.map_or((nan, nan, nan), |f| err(&model[f]));
        let (g_pos, g_rad, g_along) = mg[t].fruit.map_or((nan, nan, nan), |f| err(&gt.spheres[f]));
        let (p_pos, p_rad) = mp
            .as_ref()
            .map(|m| &m[t])
            .filter(|m| m.fruit.is_some())
            .map_or((nan, nan), |m| {
                (m.position_error * 1e3, m.radius_error * 1e3)
            });
        let mut counts = [0usize; 5]; // own, leaf, branch, other apple, other
        let mut origin = "none";
        let (mut c_pos, mut c_rad) = (nan, nan);
        let (mut inl, mut m_vis) = (0, nan);
        let mut variants = String::new();
        if let Some(f) = mm[t].fruit {
            let lf = &fs.located[f];
            inl = lf.inliers.len();
            m_vis = lf.visible_fraction;
            let mut own = Vec::new();
            for &i in &lf.inliers {
                let k = if labels[i] == apple && inst[i] == a.instance {
                    own.push(i);
                    0
                } else if labels[i] == pomona::Class::Leaf.id() {
                    1
                } else if labels[i] == pomona::Class::Branch.id() {
                    2
                } else if labels[i] == apple {
                    3
                } else {
                    4
                };
                counts[k] += 1;
            }
            origin = match fs.origins.get(f) {
                Some(FruitOrigin::FirstPass { prior: true }) => "prior",
                Some(FruitOrigin::FirstPass { prior: false }) => "first",
                Some(FruitOrigin::SizeStep) => "size",
                Some(FruitOrigin::Recall) => "recall",
                None => "?",
            };
            let pp = prior_params.as_ref().unwrap_or(params);
            // Trial refits of the model fruit (the same refinement, other point sets).
            let refit = |pool: Vec<usize>| -> Result<(f64, f64)> {
                if pool.len() < 5 {
                    return Ok((nan, nan));
                }
                let cand = FruitCandidate {
                    sphere: lf.sphere,
                    inliers: pool.clone(),
                    pool,
                    clusters: lf.clusters.clone(),
                };
                let r = refine_candidates(&cloud.positions, &[cand], [0.0; 3], pp)?;
                Ok(r.first().map_or((nan, nan), |g| {
                    let e = err(&g.sphere);
                    (e.0, e.1)
                }))
            };
            let (v_self, w_self) = refit(lf.inliers.clone())?;
            variants.push_str(&format!(" self_pos={v_self:.3} self_rad={w_self:.3}"));
            let colours = cloud.colors.as_deref().unwrap_or(&[]);
            let thr = fs
                .recall
                .as_ref()
                .map_or(f64::NEG_INFINITY, |r| r.threshold);
            let rg = |i: usize| {
                colours.get(i).map_or(f64::INFINITY, |c| {
                    (c[0] * 255.0).round() - (c[1] * 255.0).round()
                })
            };
            let is_own = |i: usize| labels[i] == apple && inst[i] == a.instance;
            let keep = |f: &dyn Fn(usize) -> bool| -> Vec<usize> {
                lf.inliers.iter().copied().filter(|&i| f(i)).collect()
            };
            let chroma = |i: usize| {
                colours.get(i).map_or(f64::NAN, |c| {
                    let t = c[0] + c[1] + c[2];
                    if t > 0.0 { (c[0] - c[1]) / t } else { 0.0 }
                })
            };
            let (cam, clm) = fs
                .recall
                .as_ref()
                .map_or((None, None), |r| r.chroma_medians);
            let (cam, clm) = (cam.unwrap_or(f64::NAN), clm.unwrap_or(f64::NAN));
            let mid = 0.5 * (cam + clm);
            let q1 = clm + 0.25 * (cam - clm);
            // Exclusive support: a point that is also an inlier of another located fruit and
            // lies nearer that fruit's surface goes to it.
            let other_closer = |i: usize| {
                let p = &cloud.positions[i];
                let mine = lf.sphere.signed_distance(p).abs();
                fs.located.iter().enumerate().any(|(j, o)| {
                    j != f
                        && o.inliers.binary_search(&i).is_ok()
                        && o.sphere.signed_distance(p).abs() < mine
                })
            };
            let not_chroma =
                |i: usize, t: f64| chroma(i).partial_cmp(&t) != Some(std::cmp::Ordering::Less);
            // The apple's true points the fruit does not hold (lost by the classifier or
            // outside its window): `addown` adds them to its inliers, `allown` is every true
            // point of the apple alone (both oracles, refitted from the model's sphere).
            let missing: Vec<usize> = (0..cloud.len())
                .filter(|&i| is_own(i) && lf.inliers.binary_search(&i).is_err())
                .collect();
            let with_missing = |base: Vec<usize>| -> Vec<usize> {
                let mut v = base;
                v.extend_from_slice(&missing);
                v.sort_unstable();
                v
            };
            // The lost own points the classifier did not call apple (`addlost`) and those it
            // did (in a cluster but not the fruit's inliers: `addrej`), each added alone.
            let pred_apple = |i: usize| {
                fs.prediction
                    .as_ref()
                    .is_some_and(|p| p.labels.get(i) == Some(&apple))
            };
            let add = |extra: &dyn Fn(usize) -> bool| -> Vec<usize> {
                let mut v = lf.inliers.clone();
                v.extend(missing.iter().copied().filter(|&i| extra(i)));
                v.sort_unstable();
                v
            };
            let near_shell = |i: usize| lf.sphere.residual(&cloud.positions[i]) < 0.01;
            variants.push_str(&format!(
                " miss_pa={} miss_pn={} miss_near={} miss_nearq1={}",
                missing.iter().filter(|&&i| pred_apple(i)).count(),
                missing.iter().filter(|&&i| !pred_apple(i)).count(),
                missing.iter().filter(|&&i| near_shell(i)).count(),
                missing
                    .iter()
                    .filter(|&&i| near_shell(i) && chroma(i) >= q1)
                    .count(),
            ));
            // Facing the sensor: the outward direction from the fruit's centre makes a
            // non-negative cosine with the ray back to the sensor (`facing`, what
            // `SupportParams::min_facing` keeps by default).
            let facing = |i: usize| {
                let p = cloud.positions[i];
                let c = lf.sphere.center;
                let out = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
                out[0] * -p[0] + out[1] * -p[1] + out[2] * -p[2] >= 0.0
            };
            let sets: [(&str, Vec<usize>); 13] = [
                ("addown", with_missing(lf.inliers.clone())),
                ("addlost", add(&|i| !pred_apple(i))),
                ("addrej", add(&|i| pred_apple(i))),
                ("allown", with_missing(keep(&|i| is_own(i)))),
                ("own", keep(&|i| is_own(i))),
                ("noapple", keep(&|i| is_own(i) || labels[i] != apple)),
                ("noclass", keep(&|i| labels[i] == apple)),
                ("col", keep(&|i| rg(i) > thr)),
                ("chmid", keep(&|i| not_chroma(i, mid))),
                ("chq1", keep(&|i| not_chroma(i, q1))),
                ("excl", keep(&|i| !other_closer(i))),
                ("exq1", keep(&|i| !other_closer(i) && not_chroma(i, q1))),
                ("facing", keep(&|i| facing(i))),
            ];
            let foreign_ch: Vec<f64> = lf
                .inliers
                .iter()
                .filter(|&&i| !is_own(i) && labels[i] != apple)
                .map(|&i| chroma(i))
                .collect();
            let own_low = lf
                .inliers
                .iter()
                .filter(|&&i| is_own(i) && chroma(i) < q1)
                .count();
            variants.push_str(&format!(
                " cam={cam:.3} clm={clm:.3} fch={:.3} ownlowq1={own_low}",
                foreign_ch.iter().sum::<f64>() / foreign_ch.len().max(1) as f64
            ));
            for (name, set) in sets {
                let n = set.len();
                let (v, w) = if n != lf.inliers.len() {
                    refit(set)?
                } else {
                    (v_self, w_self)
                };
                variants.push_str(&format!(
                    " {name}_pos={v:.3} {name}_rad={w:.3} {name}_drop={}",
                    lf.inliers.len() as i64 - n as i64
                ));
            }
            let col_own_drop = lf
                .inliers
                .iter()
                .filter(|&&i| is_own(i) && rg(i) <= thr)
                .count();
            variants.push_str(&format!(" col_owndrop={col_own_drop} thr={thr:.1}"));
            if own.len() >= pp.clusters.min_size {
                let clean = locate_fruits(&cloud.positions, &[own], [0.0; 3], pp)?;
                if let Some(s) = clean
                    .iter()
                    .map(|c| c.sphere)
                    .filter(|s| s.center_distance(ts) < 0.5 * ts.radius)
                    .min_by(|x, y| x.center_distance(ts).total_cmp(&y.center_distance(ts)))
                {
                    (c_pos, c_rad, _) = err(&s);
                }
            }
        }
        eprintln!(
            "PAIR scene={index} lit={lit} blocked={} z={:.3} vis={:.2} pts={own_total} \
             m_pos={m_pos:.3} m_rad={m_rad:.3} m_along={m_along:.3} g_pos={g_pos:.3} \
             g_rad={g_rad:.3} g_along={g_along:.3} p_pos={p_pos:.3} p_rad={p_rad:.3} \
             c_pos={c_pos:.3} c_rad={c_rad:.3} inl={inl} own={} leaf={} branch={} oapple={} \
             other={} origin={origin} m_vis={m_vis:.2} typ={:.4}{variants}",
            u8::from(a.blocked),
            a.centre[2],
            a.visible_fraction,
            counts[0],
            counts[1],
            counts[2],
            counts[3],
            counts[4],
            fs.typical_radius.unwrap_or(nan)
        );
    }
    Ok(())
}
