//! The whole fruit's best-fit sphere against a partial view's (issue 7 item 5, the YCB apple's
//! side views), measured on the synthetic generator's apples: the study behind
//! `pomona::fruit::whole_fruit` and the settings of its `WholeFruitParams`.
//!
//! ```sh
//! cargo run --release --example whole_fruit -- --apples 100 --seed 50000 --step 2.5 [--noise 0.0015] [--tsv OUT.tsv]
//! cargo run --release --example whole_fruit -- --ycb ../shared/oracles/c_ycb
//! ```
//!
//! For every apple (`synth::apple::Apple::random` from seed `--seed` + its number, Fuji
//! diameters, its stalk axis up jittered by `--tilt` × a random unit vector, 0.25 like the
//! orchard's), `--samples` (20 000) area-weighted samples of its surface as the YCB oracle
//! samples its mesh; the whole surface's least-squares sphere; then for views at elevations
//! −60°…+60° in steps of `--step` degrees about gravity's up (random azimuth, camera at
//! `--distance`, 0.4 m, from the centre), the samples visible (facing the camera and the first
//! hit of their ray), with isotropic Gaussian noise of sd `--noise` metres, their
//! least-squares sphere, its residual pattern (`patch_shape`), the revolved profile's radius
//! and `whole_fruit_radius`'s estimate (settings `--band`, `--min-band-points`,
//! `--max-elevation-deg`, default `WholeFruitParams::default()`). Prints by elevation the gap
//! r_visible − r_whole, the revolved radius's error and both mean absolute errors, and writes
//! one row per view to `--tsv`. `--ycb DIR` prints the same for the YCB oracle's exact
//! visible surfaces and noisy views (up = +z) instead.

use anyhow::{Context, Result, bail};
use pomona::fruit::whole_fruit::{
    WholeFruitParams, patch_shape, revolved_radius, whole_fruit_radius,
};
use pomona::fruit::{LmParams, Sphere, fit_algebraic, fit_geometric};
use pomona::synth::apple::{Apple, FUJI_DIAMETER};
use pomona::synth::raycast::{Bvh, Ray, Triangle};
use pomona::synth::vecmath::random_unit;
use pomona::vec3::{V3, add, cross, dot, norm, normalize, scale, sub};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::fmt::Write as _;

struct Args {
    apples: usize,
    seed: u64,
    distance: f64,
    samples: usize,
    tilt: f64,
    tsv: Option<String>,
    ycb: Option<String>,
    noise: f64,
    step: f64,
    params: WholeFruitParams,
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        apples: 100,
        seed: 50000,
        distance: 0.4,
        samples: 20000,
        tilt: 0.25,
        tsv: None,
        ycb: None,
        noise: 0.0,
        step: 15.0,
        params: WholeFruitParams::default(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut v = || it.next().with_context(|| format!("{k} needs a value"));
        match k.as_str() {
            "--apples" => a.apples = v()?.parse()?,
            "--seed" => a.seed = v()?.parse()?,
            "--distance" => a.distance = v()?.parse()?,
            "--samples" => a.samples = v()?.parse()?,
            "--tilt" => a.tilt = v()?.parse()?,
            "--tsv" => a.tsv = Some(v()?),
            "--ycb" => a.ycb = Some(v()?),
            "--noise" => a.noise = v()?.parse()?,
            "--step" => a.step = v()?.parse()?,
            "--band" => a.params.band = v()?.parse()?,
            "--min-band-points" => a.params.min_band_points = v()?.parse()?,
            "--max-elevation-deg" => a.params.max_elevation = v()?.parse::<f64>()?.to_radians(),
            _ => bail!("unknown argument {k}"),
        }
    }
    Ok(a)
}

/// One view's record.
struct Row {
    apple: usize,
    elevation_deg: f64,
    nominal: f64,
    whole: f64,
    visible: f64,
    fraction: f64,
    beta_v: f64,
    beta_h: f64,
    mean_cos: f64,
    axis_tilt_deg: f64,
    revolved: f64,
    estimate: f64,
}

fn lsq(points: &[V3], idx: &[usize]) -> Option<Sphere> {
    let start = fit_algebraic(points, idx)?;
    Some(fit_geometric(points, idx, &start, &LmParams::default())?.sphere)
}

fn study(i: usize, args: &Args, elevations: &[f64]) -> Vec<Row> {
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed + i as u64);
    let d = FUJI_DIAMETER.sample(&mut rng);
    let axis = normalize(add(
        [0.0, 0.0, 1.0],
        scale(random_unit(&mut rng), args.tilt),
    ));
    let apple = Apple::random(&mut rng, [0.0; 3], d, axis, [1.0, 0.0, 0.0]);
    let (v, f) = apple.mesh(120, 240);
    let tris: Vec<Triangle> = f
        .iter()
        .map(|t| [v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]])
        .collect();
    let mut cum = Vec::with_capacity(tris.len());
    let mut total = 0.0;
    for t in &tris {
        total += 0.5 * norm(cross(sub(t[1], t[0]), sub(t[2], t[0])));
        cum.push(total);
    }
    let mut pts = Vec::with_capacity(args.samples);
    let mut normals = Vec::with_capacity(args.samples);
    for _ in 0..args.samples {
        let u0: f64 = rng.random::<f64>() * total;
        let k = cum.partition_point(|&c| c <= u0).min(tris.len() - 1);
        let [a, b, c] = tris[k];
        let (u, w): (f64, f64) = (rng.random(), rng.random());
        let su = u.sqrt();
        let p = add(
            add(scale(a, 1.0 - su), scale(b, su * (1.0 - w))),
            scale(c, su * w),
        );
        pts.push(p);
        normals.push(normalize(cross(sub(b, a), sub(c, a))));
    }
    let all: Vec<usize> = (0..pts.len()).collect();
    let Some(whole) = lsq(&pts, &all) else {
        return Vec::new();
    };
    let bvh = Bvh::build(tris);
    let mut rows = Vec::new();
    for &e in elevations {
        let az: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let er = e.to_radians();
        let dir = [er.cos() * az.cos(), er.cos() * az.sin(), er.sin()];
        let cam = scale(dir, args.distance);
        let vis: Vec<usize> = (0..pts.len())
            .filter(|&j| {
                let to = sub(cam, pts[j]);
                if dot(to, normals[j]) <= 0.0 {
                    return false;
                }
                let ray_dir = sub(pts[j], cam);
                let len = norm(ray_dir);
                !bvh.any_hit(&Ray::new(cam, ray_dir), 1e-9, 1.0 - 1e-5 / len)
            })
            .collect();
        let noisy: Vec<V3> = pts
            .iter()
            .map(|p| {
                if args.noise > 0.0 {
                    let g = [0, 1, 2].map(|_| pomona::synth::vecmath::gauss(&mut rng));
                    add(*p, scale(g, args.noise))
                } else {
                    *p
                }
            })
            .collect();
        let pts = &noisy;
        let Some(s) = lsq(pts, &vis) else { continue };
        let Some(ps) = patch_shape(pts, &vis, &s, cam, [0.0, 0.0, 1.0]) else {
            continue;
        };
        rows.push(Row {
            apple: i,
            elevation_deg: e,
            nominal: apple.radius,
            whole: whole.radius,
            visible: s.radius,
            fraction: vis.len() as f64 / pts.len() as f64,
            beta_v: ps.beta_vertical,
            beta_h: ps.beta_horizontal,
            mean_cos: ps.mean_cos,
            axis_tilt_deg: axis[2].clamp(-1.0, 1.0).acos().to_degrees(),
            estimate: whole_fruit_radius(pts, &vis, &s, cam, [0.0, 0.0, 1.0], &args.params)
                .map_or(f64::NAN, |w| w.radius),
            revolved: revolved_radius(pts, &vis, [0.0, 0.0, 1.0], &args.params)
                .map_or(f64::NAN, |x| x.0),
        });
    }
    rows
}

/// The YCB oracle's exact visible surfaces (`DIR` = ../shared/oracles/c_ycb): per view the
/// gap of its least-squares sphere to the mesh's and its patch shape, up = +z.
fn ycb(dir: &str) -> Result<()> {
    let dir = std::path::Path::new(dir);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json"))?)?;
    for fruit in ["apple", "orange"] {
        let fd = dir.join(fruit);
        let gt: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(fd.join("mesh_gt.json"))?)?;
        let mesh_r = gt["lsq_sphere_area_weighted"]["geometric"]["radius"]
            .as_f64()
            .context("mesh radius")?;
        let full = pomona::io::read_cloud(&fd.join("full_sample.ply"))?;
        let all: Vec<usize> = (0..full.len()).collect();
        let whole = lsq(&full.positions, &all).context("whole fit")?;
        println!(
            "{fruit}: mesh LSQ r {:.2} mm, sample LSQ r {:.2} mm",
            mesh_r * 1e3,
            whole.radius * 1e3
        );
        for view in 0..3 {
            let bytes = std::fs::read(fd.join(format!("view{view}_visible_idx.npy")))?;
            let npy = npyz::NpyFile::new(&bytes[..])?;
            let idx: Vec<usize> = npy
                .into_vec::<i32>()?
                .into_iter()
                .map(|i| i as usize)
                .collect();
            let cam = &meta["fruits"][fruit]["views"][format!("view{view}")]["camera"];
            let cam = [0, 1, 2].map(|k| cam[k].as_f64().unwrap_or(0.0));
            let s = lsq(&full.positions, &idx).context("visible fit")?;
            let ps = patch_shape(&full.positions, &idx, &s, cam, [0.0, 0.0, 1.0])
                .context("patch shape")?;
            let rv = revolved_radius(
                &full.positions,
                &idx,
                [0.0, 0.0, 1.0],
                &WholeFruitParams::default(),
            )
            .map_or(f64::NAN, |x| x.0);
            println!(
                "  view{view}: revolved − mesh {:+.2} mm",
                (rv - mesh_r) * 1e3
            );
            for noise in 1..=2 {
                let c = pomona::io::read_cloud(&fd.join(format!("view{view}_noise{noise}mm.ply")))?;
                let ix: Vec<usize> = (0..c.len()).collect();
                let sn = lsq(&c.positions, &ix).context("noisy fit")?;
                let rn = revolved_radius(
                    &c.positions,
                    &ix,
                    [0.0, 0.0, 1.0],
                    &WholeFruitParams::default(),
                )
                .map_or(f64::NAN, |x| x.0);
                println!(
                    "    noise {noise} mm: sphere − mesh {:+.2} mm, revolved − mesh {:+.2} mm",
                    (sn.radius - mesh_r) * 1e3,
                    (rn - mesh_r) * 1e3
                );
            }
            println!(
                "  view{view}: elevation {:+.1}°, visible {:.3}, gap {:+.2} mm ({:+.2} %), β_v {:+.2} mm, β_h {:+.2} mm, mean cos {:.3}",
                ps.elevation.to_degrees(),
                idx.len() as f64 / full.len() as f64,
                (s.radius - mesh_r) * 1e3,
                (s.radius - mesh_r) / mesh_r * 100.0,
                ps.beta_vertical * 1e3,
                ps.beta_horizontal * 1e3,
                ps.mean_cos
            );
        }
    }
    Ok(())
}

fn main() -> Result<()> {
    let args = parse_args()?;
    if let Some(d) = &args.ycb {
        return ycb(d);
    }
    let nstep = (60.0 / args.step).round() as i32;
    let elevations: Vec<f64> = (-nstep..=nstep).map(|k| args.step * k as f64).collect();
    let rows: Vec<Row> = (0..args.apples)
        .into_par_iter()
        .flat_map_iter(|i| study(i, &args, &elevations))
        .collect();
    println!(
        "{} apples (seed {}), camera {} m, {} samples, axis jitter {}",
        args.apples, args.seed, args.distance, args.samples, args.tilt
    );
    println!(
        "| elevation | n | gap mm (mean ± sd) | gap / r_whole % | β_v mm | β_h mm | visible | revolved − whole mm (mean ± sd) | mean abs: sphere, estimate mm |"
    );
    for &e in &elevations {
        let sel: Vec<&Row> = rows.iter().filter(|r| r.elevation_deg == e).collect();
        let n = sel.len() as f64;
        let gaps: Vec<f64> = sel.iter().map(|r| (r.visible - r.whole) * 1e3).collect();
        let m = gaps.iter().sum::<f64>() / n;
        let sd = (gaps.iter().map(|g| (g - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let rel = sel
            .iter()
            .map(|r| (r.visible - r.whole) / r.whole * 100.0)
            .sum::<f64>()
            / n;
        let bv = sel.iter().map(|r| r.beta_v * 1e3).sum::<f64>() / n;
        let bh = sel.iter().map(|r| r.beta_h * 1e3).sum::<f64>() / n;
        let fr = sel.iter().map(|r| r.fraction).sum::<f64>() / n;
        let rv: Vec<f64> = sel
            .iter()
            .map(|r| (r.revolved - r.whole) * 1e3)
            .filter(|x| x.is_finite())
            .collect();
        let rm = rv.iter().sum::<f64>() / rv.len() as f64;
        let ma = |f: &dyn Fn(&Row) -> f64| {
            sel.iter()
                .map(|r| (f(r) - r.whole).abs() * 1e3)
                .sum::<f64>()
                / n
        };
        let (mas, mae) = (ma(&|r| r.visible), ma(&|r| r.estimate));
        let rsd =
            (rv.iter().map(|g| (g - rm).powi(2)).sum::<f64>() / (rv.len() as f64 - 1.0)).sqrt();
        println!(
            "| {e:+.0}° | {} | {m:+.2} ± {sd:.2} | {rel:+.2} | {bv:+.2} | {bh:+.2} | {fr:.3} | {rm:+.2} ± {rsd:.2} | {mas:.2}, {mae:.2} |",
            sel.len()
        );
    }
    let whole_vs_nominal = rows
        .iter()
        .map(|r| (r.whole - r.nominal) * 1e3)
        .sum::<f64>()
        / rows.len() as f64;
    println!("mean r_whole − r_nominal {whole_vs_nominal:+.2} mm");
    let n = rows.len() as f64;
    let all_s = rows
        .iter()
        .map(|r| (r.visible - r.whole).abs())
        .sum::<f64>()
        / n
        * 1e3;
    let all_e = rows
        .iter()
        .map(|r| (r.estimate - r.whole).abs())
        .sum::<f64>()
        / n
        * 1e3;
    println!(
        "all views: mean |sphere − whole| {all_s:.3} mm, mean |estimate − whole| {all_e:.3} mm"
    );
    if let Some(path) = &args.tsv {
        let mut s = String::from(
            "apple\televation_deg\tnominal\twhole\tvisible\tfraction\tbeta_v\tbeta_h\tmean_cos\taxis_tilt_deg\trevolved\n",
        );
        for r in &rows {
            writeln!(
                s,
                "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}",
                r.apple,
                r.elevation_deg,
                r.nominal,
                r.whole,
                r.visible,
                r.fraction,
                r.beta_v,
                r.beta_h,
                r.mean_cos,
                r.axis_tilt_deg,
                r.revolved
            )?;
        }
        std::fs::write(path, s)?;
    }
    Ok(())
}
