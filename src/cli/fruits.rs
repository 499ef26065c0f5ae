//! `pomona fruits SCAN [--model M] [--method model|color-threshold] -o FRUITS.json|FRUITS.csv
//! [--mesh SPHERES.ply] [--units m|mm|auto] [--no-recall] [--size-prior fuji|MEAN,SD] [--no-scan-prior]
//! [--no-support] [--no-recover] [--no-facing] [--no-verifier] [--verifier V.json] [--shape-fit]
//! [--no-calibration] [--calibration FILE] [--up X,Y,Z] [--whole-fruit-radius]`: the
//! centre, radius, diameter, inlier count, RMS residual, estimated visible fraction and blocked
//! flag of every apple (ALGORITHMS.md §10). The model method adds, by default, the apples the
//! classifier missed (the recall pass of `pipeline::fruit_points`). `--size-prior` adds the
//! cultivar's caliper distribution as a prior on each fruit's radius (`LocateParams::size_prior`);
//! without it, a scan with enough well-seen fruits is fitted again with their median radius as
//! the prior (`FruitOptions::scan_prior`; `--no-scan-prior` turns it off). `--up` gives
//! gravity's "up" in the scan's frame (default `0,-1,0`, a level camera with y down), about
//! which each fruit's axis is expected (`SpheroidParams::up`): give it for a pitched camera.
//! Lengths in the JSON/CSV are metres, in the scan's own frame. The optional mesh holds one
//! sphere per fruit in the scan's own units, so it overlays the scan in a viewer (red: visible,
//! orange: blocked).

use anyhow::bail;
use pomona::TriangleMesh;
use pomona::pipeline::Units;
use pomona::pipeline::fruits::{FruitMethod, FruitOptions, FruitScene, find_fruits};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use super::predict::{UnitArg, load_model};

/// How fruit points are chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    /// The classifier's apple segments (the full pipeline).
    Model,
    /// R − G above an Otsu threshold (Mai et al.), no model.
    ColorThreshold,
}

/// Arguments of `pomona fruits`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scan (PLY, PCD, XYZ/TXT) with colours.
    pub input: PathBuf,
    /// Output table: `.json` or `.csv`.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Model file (default: models/default.json of the source tree).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Where fruit points come from.
    #[arg(long, value_enum, default_value_t = MethodArg::Model)]
    pub method: MethodArg,
    /// Also write the fitted spheres as a triangle mesh (PLY/OBJ/STL by extension).
    #[arg(long)]
    pub mesh: Option<PathBuf>,
    /// Unit of the input coordinates.
    #[arg(long, value_enum)]
    pub units: Option<UnitArg>,
    /// RANSAC seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Model method: leave out the recall pass for the apples the classifier missed (fruit
    /// colour, spheres, confirmation by the scan around them; `pipeline::fruit_points`).
    #[arg(long)]
    pub no_recall: bool,
    /// A size prior on every fruit's caliper radius: `MEAN_DIAM,SD_DIAM` in metres (the
    /// cultivar's caliper diameters, as growers measure them) or `fuji` (85.5 ± 4.0 mm, the
    /// Bortolotti et al. Fuji data). Off by default: a prior for another cultivar biases
    /// every radius towards its mean.
    #[arg(long, value_parser = parse_size_prior)]
    pub size_prior: Option<pomona::fruit::SizePrior>,
    /// Leave out the scan's own size prior (the second fit with the median radius of the
    /// scan's well-seen fruits as a prior on the others; used when no `--size-prior` is given).
    #[arg(long)]
    pub no_scan_prior: bool,
    /// Model method: leave out the support refit (every fruit refitted, last, without the
    /// inliers another fruit explains better and the leaf-coloured ones;
    /// `pipeline::fruit_support`).
    #[arg(long)]
    pub no_support: bool,
    /// Refit every fruit, last, with an apple-shaped surface (stalk cavity, calyx, ribs, taper)
    /// whose axis is searched about `--up` (`fruit::shape_fit`): a more accurate centre on
    /// the synthetic orchard, but seconds per scan instead of milliseconds, and its shape prior
    /// is the synthetic generator's Fuji-like apple. Off by default.
    #[arg(long)]
    pub shape_fit: bool,
    /// Model method: the support refit without its own-point recovery (the fruit-coloured scan
    /// points near each fruit's sensor-facing cap that no other fruit explains better;
    /// `pipeline::fruit_support::RecoverParams`).
    #[arg(long)]
    pub no_recover: bool,
    /// Model method: the support refit keeps the inliers that face away from the sensor
    /// (`pipeline::fruit_support::SupportParams::min_facing`; by default they are removed, as
    /// points a convex fruit could not show).
    #[arg(long)]
    pub no_facing: bool,
    /// Model method: leave out the calibration (every fruit's centre and radius corrected, last,
    /// by its error predicted from the fit's own observables; `pipeline::fruit_calibration`).
    /// The shipped calibration was fitted on the synthetic orchard generator: real fruit needs
    /// its own, so turn it off for real scans until one is fitted.
    #[arg(long, conflicts_with = "calibration")]
    pub no_calibration: bool,
    /// Model method: a calibration file to use instead of the shipped one
    /// (models/fruit_calibration.json, embedded; `pipeline::fruit_calibration`). A file of
    /// another version or with other features is refused.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Model method: the recall pass accepts its candidate spheres by its hand-written rules
    /// instead of the learned verifier (`pipeline::fruit_verifier`).
    #[arg(long, conflicts_with = "verifier")]
    pub no_verifier: bool,
    /// Model method: the recall pass's verifier from this file (`fruits --train-verifier`)
    /// instead of the one built in (`models/verifier.json`).
    #[arg(long)]
    pub verifier: Option<PathBuf>,
    /// Gravity's "up" in the scan's frame, `X,Y,Z` (any length; normalised): fruit hang, so
    /// each fruit's axis is expected about it. Default `0,-1,0`, a level camera with y down;
    /// give the camera's own for a pitched or rolled one (from the arm or an IMU).
    #[arg(long, value_parser = parse_up, allow_hyphen_values = true)]
    pub up: Option<[f64; 3]>,
    /// Also report each fruit's whole best-fit sphere radius (`whole_sphere_radius`, metres;
    /// `fruit::whole_fruit`): for a fruit seen within 20° of its horizon (about `--up`), the
    /// least-squares sphere of its view revolved about a vertical axis, else the sphere fit's
    /// radius. The radius of a sphere fitted to the whole fruit (what a mesh's best-fit sphere
    /// gives), not the caliper radius `radius`.
    #[arg(long)]
    pub whole_fruit_radius: bool,
}

/// `X,Y,Z`: three finite numbers, not all zero; normalised.
fn parse_up(v: &str) -> Result<[f64; 3], String> {
    let bad = || format!("`{v}`: expected X,Y,Z, a direction (e.g. 0,-0.94,0.34)");
    let parts: Vec<f64> = v
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|_| bad()))
        .collect::<Result<_, _>>()?;
    let [x, y, z] = parts[..] else {
        return Err(bad());
    };
    let n = (x * x + y * y + z * z).sqrt();
    if !(n.is_finite() && n > 1e-9) {
        return Err(bad());
    }
    Ok([x / n, y / n, z / n])
}

/// `fuji` or `MEAN_DIAM,SD_DIAM` (metres, both positive).
fn parse_size_prior(v: &str) -> Result<pomona::fruit::SizePrior, String> {
    if v.trim().eq_ignore_ascii_case("fuji") {
        return Ok(pomona::fruit::SizePrior::fuji());
    }
    let bad = || format!("`{v}`: expected MEAN_DIAM,SD_DIAM in metres (e.g. 0.0855,0.004) or fuji");
    let (m, sd) = v.split_once(',').ok_or_else(bad)?;
    let m: f64 = m.trim().parse().map_err(|_| bad())?;
    let sd: f64 = sd.trim().parse().map_err(|_| bad())?;
    let p = pomona::fruit::SizePrior::new(m, sd);
    p.validate().map_err(|e| e.to_string())?;
    Ok(p)
}

/// The recall pass in the JSON report.
#[derive(Serialize)]
struct RecallReport {
    /// R − G threshold (u8 units) of the fruit colour.
    threshold: f64,
    /// Learned from the classifier's apple and leaf points (false: Otsu fallback).
    learned: bool,
    /// Candidate points and spheres, and the spheres kept.
    candidate_points: usize,
    candidates: usize,
    accepted: usize,
    /// First-pass spheres the shape rules dropped as branch spheres (not in `fruits`).
    dropped_first: usize,
}

#[derive(Serialize)]
struct Report<'a> {
    input: String,
    method: &'static str,
    units: Units,
    points: usize,
    fruit_points: usize,
    clusters: usize,
    threshold: Option<f64>,
    fruits: &'a [pomona::pipeline::fruits::FruitSummary],
    recall: Option<RecallReport>,
    timings: &'a [pomona::pipeline::predict::StageTiming],
    warnings: &'a [String],
}

fn csv(scene: &FruitScene, whole: bool) -> String {
    let mut s = String::from(
        "id,center_x,center_y,center_z,radius,diameter,inliers,rms,visible_fraction,blocked,blocked_by",
    );
    s.push_str(if whole {
        ",whole_sphere_radius\n"
    } else {
        "\n"
    });
    for f in &scene.fruits {
        let _ = write!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{}",
            f.id,
            f.center[0],
            f.center[1],
            f.center[2],
            f.radius,
            f.diameter,
            f.inliers,
            f.rms,
            f.visible_fraction,
            f.blocked,
            match f.blocked_by {
                pomona::pipeline::fruits::BlockedSource::Classifier => "classifier",
                pomona::pipeline::fruits::BlockedSource::VisibleFraction => "visible-fraction",
            }
        );
        match (whole, f.whole_sphere_radius) {
            (true, Some(r)) => {
                let _ = writeln!(s, ",{r}");
            }
            (true, None) => s.push_str(",\n"),
            (false, _) => s.push('\n'),
        }
    }
    s
}

/// One UV sphere per fruit (12 rings × 24 segments), scaled by `scale` (metres → input units).
fn sphere_mesh(scene: &FruitScene, scale: f64) -> TriangleMesh {
    let (rings, segs) = (12usize, 24usize);
    let mut vertices = Vec::new();
    let mut colors = Vec::new();
    let mut faces = Vec::new();
    for f in &scene.fruits {
        let base = vertices.len() as u32;
        let color = if f.blocked {
            [1.0, 0.6, 0.1]
        } else {
            [0.86, 0.12, 0.12]
        };
        for i in 0..=rings {
            let theta = std::f64::consts::PI * i as f64 / rings as f64;
            for j in 0..segs {
                let phi = std::f64::consts::TAU * j as f64 / segs as f64;
                let d = [
                    theta.sin() * phi.cos(),
                    theta.sin() * phi.sin(),
                    theta.cos(),
                ];
                vertices.push([
                    (f.center[0] + f.radius * d[0]) * scale,
                    (f.center[1] + f.radius * d[1]) * scale,
                    (f.center[2] + f.radius * d[2]) * scale,
                ]);
                colors.push(color);
            }
        }
        for i in 0..rings {
            for j in 0..segs {
                let a = base + (i * segs + j) as u32;
                let b = base + (i * segs + (j + 1) % segs) as u32;
                let c = a + segs as u32;
                let d = b + segs as u32;
                faces.push([a, c, b]);
                faces.push([b, c, d]);
            }
        }
    }
    TriangleMesh {
        vertices,
        faces,
        vertex_normals: None,
        vertex_colors: Some(colors),
    }
}

/// Runs `pomona fruits`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let t_all = Instant::now();
    let ext = args
        .output
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if !matches!(ext.as_deref(), Some("json" | "csv")) {
        bail!(
            "{}: the output must end in .json or .csv",
            args.output.display()
        );
    }
    let method = match args.method {
        MethodArg::Model => FruitMethod::Model,
        MethodArg::ColorThreshold => FruitMethod::ColorThreshold,
    };
    let model = match method {
        FruitMethod::Model => Some(load_model(args.model.as_deref())?.0),
        FruitMethod::ColorThreshold => match &args.model {
            Some(p) => Some(load_model(Some(p))?.0),
            None => None,
        },
    };
    let cloud = pomona::io::read_cloud(&args.input)?;
    let mut opts = FruitOptions {
        method,
        units: args.units.map(UnitArg::units),
        ..FruitOptions::default()
    };
    opts.locate.spheres.ransac.seed = args.seed;
    opts.locate.size_prior = args.size_prior;
    if let (Some(up), Some(sp)) = (args.up, opts.locate.spheroid.as_mut()) {
        sp.up = up;
    }
    if args.no_scan_prior {
        opts.scan_prior = None;
    }
    if args.no_recall {
        opts.recall = None;
    }
    if args.no_support {
        opts.support = None;
    }
    if args.shape_fit {
        opts.shape_fit = Some(pomona::fruit::ShapeFitParams::default());
    }
    if args.whole_fruit_radius {
        opts.whole_fruit = Some(pomona::fruit::whole_fruit::WholeFruitParams::default());
    }
    if args.no_recover {
        opts.support.iter_mut().for_each(|sp| sp.recover = None);
    }
    if args.no_facing {
        opts.support.iter_mut().for_each(|sp| sp.min_facing = None);
    }
    if args.no_calibration {
        opts.calibration = None;
    }
    if let Some(p) = &args.calibration {
        let file = pomona::pipeline::fruit_calibration::CalibrationFile::load(p)?;
        opts.calibration = Some(file.calibration());
    }
    if args.no_verifier {
        opts.recall.iter_mut().for_each(|r| r.verifier = None);
    } else if let Some(p) = &args.verifier {
        // Lives for the rest of the run (the recall settings hold a `&'static`).
        let v: &'static pomona::pipeline::fruit_verifier::Verifier = Box::leak(Box::new(
            pomona::pipeline::fruit_verifier::Verifier::load(p)?,
        ));
        opts.recall.iter_mut().for_each(|r| r.verifier = Some(v));
    }
    let scene = find_fruits(&cloud, model.as_ref(), &opts)?;
    let body = if ext.as_deref() == Some("csv") {
        csv(&scene, args.whole_fruit_radius).into_bytes()
    } else {
        let r = Report {
            input: args.input.display().to_string(),
            method: method.name(),
            units: scene.units,
            points: scene.points,
            fruit_points: scene.fruit_points,
            clusters: scene.clusters,
            threshold: scene.threshold,
            fruits: &scene.fruits,
            recall: scene.recall.as_ref().map(|r| RecallReport {
                threshold: r.threshold,
                learned: r.learned,
                candidate_points: r.candidate_points.len(),
                candidates: r.candidates.len(),
                accepted: r.accepted().count(),
                dropped_first: r.dropped_first.len(),
            }),
            timings: &scene.timings,
            warnings: &scene.warnings,
        };
        let mut b = serde_json::to_vec_pretty(&r)?;
        b.push(b'\n');
        b
    };
    pomona::atomic::write_bytes_atomic(&args.output, &body)?;
    if let Some(m) = &args.mesh {
        let scale = if scene.units == Units::Millimetres {
            1000.0
        } else {
            1.0
        };
        pomona::io::write_mesh(m, &sphere_mesh(&scene, scale))?;
    }
    println!(
        "{}: {} points, {} fruit points ({}), {} clusters, {} fruits ({} blocked)",
        args.input.display(),
        scene.points,
        scene.fruit_points,
        method.name(),
        scene.clusters,
        scene.fruits.len(),
        scene.fruits.iter().filter(|f| f.blocked).count()
    );
    if let Some(r) = &scene.recall {
        println!(
            "  recall pass: R − G > {:.1} ({}), {} candidate points, {} candidate spheres, {} kept; {} first-pass spheres dropped ({} branch-shaped, {} leaf-coloured)",
            r.threshold,
            if r.learned {
                "from the classifier's apple and leaf points"
            } else {
                "Otsu fallback"
            },
            r.candidate_points.len(),
            r.candidates.len(),
            r.accepted().count(),
            r.dropped_first.len(),
            r.dropped.iter().filter(|d| d.colour_ok).count(),
            r.dropped.iter().filter(|d| !d.colour_ok).count()
        );
    }
    for f in scene.fruits.iter().take(20) {
        println!(
            "  #{:<3} centre ({:+.3}, {:+.3}, {:+.3}) m  diameter {:.1} mm  {} inliers  rms {:.1} mm  visible {:.0} %{}",
            f.id,
            f.center[0],
            f.center[1],
            f.center[2],
            f.diameter * 1e3,
            f.inliers,
            f.rms * 1e3,
            f.visible_fraction * 100.0,
            if f.blocked { "  blocked" } else { "" }
        );
    }
    if scene.fruits.len() > 20 {
        println!(
            "  … {} more in {}",
            scene.fruits.len() - 20,
            args.output.display()
        );
    }
    let stages: Vec<String> = scene
        .timings
        .iter()
        .map(|t| format!("{} {:.0} ms", t.stage, t.seconds * 1e3))
        .collect();
    println!(
        "  time: {} ({:.2} s in total)",
        stages.join(", "),
        t_all.elapsed().as_secs_f64()
    );
    for w in &scene.warnings {
        println!("  warning: {w}");
    }
    println!("wrote {}", args.output.display());
    if let Some(m) = &args.mesh {
        println!("wrote {}", m.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{parse_size_prior, parse_up};

    /// `--up` takes three numbers and normalises them; anything else is refused.
    #[test]
    fn up_argument() {
        let u = parse_up("0, -2, 0").unwrap();
        assert_eq!(u, [0.0, -1.0, 0.0]);
        let u = parse_up("-0.3,-0.9,0.3").unwrap();
        assert!(((u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt() - 1.0).abs() < 1e-12);
        for bad in ["0,0,0", "1,2", "1,2,3,4", "a,b,c", "nan,1,0", ""] {
            assert!(parse_up(bad).is_err(), "{bad}");
        }
    }

    /// `--size-prior` takes `fuji` or two positive numbers in metres, and nothing else.
    #[test]
    fn size_prior_argument() {
        assert_eq!(
            parse_size_prior("fuji").unwrap(),
            pomona::fruit::SizePrior::fuji()
        );
        let p = parse_size_prior("0.075, 0.005").unwrap();
        assert_eq!((p.mean_diameter, p.sd_diameter), (0.075, 0.005));
        for bad in [
            "",
            "0.075",
            "0.075,",
            "a,b",
            "0.075,0",
            "-0.07,0.004",
            "75,4,1",
        ] {
            assert!(parse_size_prior(bad).is_err(), "{bad}");
        }
    }
}
