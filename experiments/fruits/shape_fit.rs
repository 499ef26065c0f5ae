//! `--shape-fit-gt`: the shape fit with its axis searched (`pomona::fruit::shape_fit`) against
//! the default spheroid on the same ground-truth apple points (issue 7 item 5, position).
//!
//! For every scored apple (the main tables' rules; its own returned points, one cluster, as
//! the ground-truth path and `--bound`'s `gt` column gather them, [`crate::breakdown::ApplePixels`])
//! the default estimator (spheroid, gravity's up from the camera pose) is run with no size
//! prior and with the Fuji prior; where it finds the apple (centre within r/2, the truth read
//! for that only), the shape fit starts from its sphere with the same size prior and gravity's
//! up. Both are scored against the truth. Settings: `--shape-fit-free pose-axis|depths|all`,
//! `--shape-fit-cone T1[,T2]` (rad; 0 = no cone), `--shape-fit-azimuths N`,
//! `--shape-fit-axis-sd S`, `--shape-fit-points N` (the search's thinning), `--shape-fit-model-sd M`
//! (m), `--shape-fit-best-mode` (the best start's mode instead of the posterior-weighted mean),
//! `--shape-fit-residual ray|fast|radial` (`ShapeResidual`), `--shape-fit-iterations N`,
//! `--shape-fit-polish-points N`, `--shape-fit-no-polish`, `--shape-fit-below-visible V` (only
//! the fruits of estimated visible fraction below V; the model path's `--shape-fit`). The same
//! flags set `--shape-fit`'s settings.

use crate::breakdown::{ApplePixels, estimate, sensor_up};
use anyhow::{Result, bail};
use pomona::fruit::{ShapeFitParams, ShapeFree, ShapeResidual, SizePrior, fit_shape_search};
use pomona::synth::OrchardScene;
use pomona::synth::vecmath::{norm, sub};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::time::Instant;

/// The size priors, in table order.
const PRIORS: [&str; 2] = ["none", "Fuji"];

/// One apple's figures for one size prior: (spheroid position, spheroid |radius|, shape-fit
/// position, shape-fit |radius|) in mm, the shape fit's µs, points, evaluations, winning start.
type Cell = Option<([f64; 4], f64, usize, usize, usize)>;

/// The diagnostic beside a cell: the fit started from the true axis alone (the truth read for
/// the diagnosis, never for the estimator): its position error (mm), its axis error and the
/// search's (degrees), and whether its cost is below the search's (the search missed a better
/// mode).
type Oracle = Option<(f64, f64, f64, bool)>;

struct AppleRow {
    depth: f64,
    rows: [usize; 2],
    cells: [Cell; 2],
    oracle: [Oracle; 2],
    /// The spheroid found it but the shape fit returned nothing (per prior).
    dropped: [bool; 2],
}

/// The shape-fit settings from the command line (defaults otherwise).
pub fn params_from_args() -> Result<ShapeFitParams> {
    let mut p = ShapeFitParams::default();
    let argv: Vec<String> = std::env::args().collect();
    if argv.iter().any(|a| a == "--shape-fit-best-mode") {
        p.mode_average = false;
    }
    if argv.iter().any(|a| a == "--shape-fit-no-polish") {
        p.polish_points = 0;
    }
    for w in argv.windows(2) {
        match w[0].as_str() {
            "--shape-fit-free" => {
                p.free = match w[1].as_str() {
                    "pose-axis" => ShapeFree::PoseAxis,
                    "depths" => ShapeFree::PoseAxisDepths,
                    "all" => ShapeFree::All,
                    v => bail!("--shape-fit-free {v}: expected pose-axis, depths or all"),
                }
            }
            "--shape-fit-cone" => {
                let v: Vec<f64> = w[1]
                    .split(',')
                    .map(|s| s.trim().parse())
                    .collect::<std::result::Result<_, _>>()?;
                p.cone_tilts = [
                    v.first().copied().unwrap_or(0.0),
                    v.get(1).copied().unwrap_or(0.0),
                ];
            }
            "--shape-fit-residual" => {
                p.residual = match w[1].as_str() {
                    "ray" => ShapeResidual::Ray,
                    "radial" => ShapeResidual::Radial,
                    "fast" => ShapeResidual::RayFast,
                    v => bail!("--shape-fit-residual {v}: expected ray, fast or radial"),
                }
            }
            "--shape-fit-iterations" => p.iterations = w[1].parse()?,
            "--shape-fit-below-visible" => p.below_visible = w[1].parse()?,
            "--shape-fit-polish-points" => p.polish_points = w[1].parse()?,
            "--shape-fit-azimuths" => p.cone_azimuths = w[1].parse()?,
            "--shape-fit-axis-sd" => p.axis_sd = w[1].parse()?,
            "--shape-fit-points" => p.max_points = w[1].parse()?,
            "--shape-fit-model-sd" => p.model_sd = w[1].parse()?,
            _ => {}
        }
    }
    p.validate()?;
    Ok(p)
}

/// The comparison over the scenes.
#[derive(Default)]
pub struct ShapeFitGt {
    apples: Vec<AppleRow>,
}

impl ShapeFitGt {
    /// Adds one scene's scored apples.
    pub fn add_scene(
        &mut self,
        scene: &OrchardScene,
        min_points: usize,
        params: &ShapeFitParams,
    ) -> Result<()> {
        let Some(ap) = ApplePixels::of(scene) else {
            return Ok(());
        };
        let lighting = scene.truth.sensor.light.lighting;
        let up = sensor_up(scene);
        let fuji = SizePrior::fuji();
        let with_size = |size_prior| crate::default_params_with_size(scene, size_prior);
        let est = [with_size(None), with_size(Some(fuji))];
        let radius_prior = [None, Some(fuji.radius())];
        let jobs: Vec<_> = scene
            .truth
            .apples
            .iter()
            .filter(|a| crate::is_scored(a, min_points))
            .filter_map(|a| ap.by.get(&a.instance).map(|idx| (a, idx)))
            .collect();
        let done: Vec<AppleRow> = jobs
            .par_iter()
            .map(|(a, idx)| {
                let truth = crate::truth_sphere(a);
                let own: Vec<[f64; 3]> = idx.iter().map(|&i| scene.cloud.positions[i]).collect();
                let mut dropped = [false; 2];
                let mut oracle = [None; 2];
                let true_axis = scene.apples.get(a.instance as usize).map(|apple| {
                    pomona::fruit::shape_bound::ShapedFruit::in_sensor_frame(
                        apple,
                        &scene.truth.sensor.pose,
                    )
                    .axis
                });
                let angle = |u: [f64; 3], v: [f64; 3]| {
                    pomona::synth::vecmath::dot(u, v)
                        .clamp(-1.0, 1.0)
                        .acos()
                        .to_degrees()
                };
                let cells = std::array::from_fn(|k| {
                    let s = estimate(&own, &truth, &est[k])?;
                    let t = Instant::now();
                    let fit =
                        fit_shape_search([0.0; 3], &own, &s, up, &[], radius_prior[k], params)
                            .ok()
                            .flatten();
                    let us = t.elapsed().as_secs_f64() * 1e6;
                    let e = |c: [f64; 3]| norm(sub(c, truth.center)) * 1e3;
                    let sph = [e(s.center), (s.radius - truth.radius).abs() * 1e3];
                    // A fit that returns nothing keeps the spheroid (as the pipeline would).
                    let Some(fit) = fit else {
                        dropped[k] = true;
                        return Some(([sph[0], sph[1], sph[0], sph[1]], us, own.len(), 0, 0));
                    };
                    if let Some(ax) = true_axis {
                        let op = ShapeFitParams {
                            up_start: false,
                            cone_tilts: [0.0, 0.0],
                            ..*params
                        };
                        if let Ok(Some(of)) =
                            fit_shape_search([0.0; 3], &own, &s, up, &[ax], radius_prior[k], &op)
                        {
                            oracle[k] = Some((
                                e(of.fruit.centre),
                                angle(of.fruit.axis, ax),
                                angle(fit.fruit.axis, ax),
                                of.cost < fit.cost - 1e-9,
                            ));
                        }
                    }
                    Some((
                        [
                            sph[0],
                            sph[1],
                            e(fit.fruit.centre),
                            (fit.fruit.radius - truth.radius).abs() * 1e3,
                        ],
                        us,
                        fit.points,
                        fit.evaluations,
                        fit.start,
                    ))
                });
                AppleRow {
                    depth: a.centre[2],
                    rows: crate::condition_rows(lighting, a.blocked),
                    cells,
                    oracle,
                    dropped,
                }
            })
            .collect();
        self.apples.extend(done);
        Ok(())
    }

    /// The table as Markdown (apples at 0.8–2 m).
    pub fn markdown(&self, params: &ShapeFitParams) -> String {
        let mut o = String::new();
        let _ = writeln!(o, "Shape fit settings: {params:?}\n");
        let _ = writeln!(
            o,
            "| condition | size prior | apples found by the spheroid | shape fit returned none (spheroid kept) | spheroid position (mm) | shape fit position (mm) | spheroid radius (mm) | shape fit radius (mm) | shape fit µs / apple | points / apple | evaluations / apple | won by an axis other than up | diagnosis: fit from the true axis, position (mm) | its axis error (°) | the search's axis error (°) | true-axis fit of lower cost |"
        );
        let _ = writeln!(
            o,
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        );
        for (row, (name, ..)) in crate::MAI.iter().enumerate() {
            for (k, prior) in PRIORS.iter().enumerate() {
                let g: Vec<&AppleRow> = self
                    .apples
                    .iter()
                    .filter(|a| crate::in_range(a.depth) && a.rows.contains(&row))
                    .collect();
                let cells: Vec<_> = g.iter().filter_map(|a| a.cells[k]).collect();
                let n = cells.len().max(1) as f64;
                let mean = |j: usize| cells.iter().map(|c| c.0[j]).sum::<f64>() / n;
                let or: Vec<_> = g.iter().filter_map(|a| a.oracle[k]).collect();
                let no = or.len().max(1) as f64;
                let _ = writeln!(
                    o,
                    "| {name} | {prior} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.0} | {:.0} | {:.0} | {} | {:.2} | {:.1} | {:.1} | {} / {} |",
                    cells.len(),
                    g.iter().filter(|a| a.dropped[k]).count(),
                    mean(0),
                    mean(2),
                    mean(1),
                    mean(3),
                    cells.iter().map(|c| c.1).sum::<f64>() / n,
                    cells.iter().map(|c| c.2 as f64).sum::<f64>() / n,
                    cells.iter().map(|c| c.3 as f64).sum::<f64>() / n,
                    cells.iter().filter(|c| c.4 != 0).count(),
                    or.iter().map(|c| c.0).sum::<f64>() / no,
                    or.iter().map(|c| c.1).sum::<f64>() / no,
                    or.iter().map(|c| c.2).sum::<f64>() / no,
                    or.iter().filter(|c| c.3).count(),
                    or.len(),
                );
            }
        }
        o
    }
}
