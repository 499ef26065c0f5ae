//! `pomona reconstruct silhouettes DIR -o MESH` (issue 8, seed 000's path) and
//! `pomona reconstruct rgbd DIR -o MESH` (seed 003's path): build a closed mesh from a turntable
//! scan, print its vertex and face counts, volume, area and the time taken, and write a PNG
//! render beside the mesh (`MESH` with `.png`).

use anyhow::Context;
use pomona::reconstruct::edge_sections::{SectionCamera, SectionParams, SectionRule};
use pomona::reconstruct::metrics::mesh_stats;
use pomona::reconstruct::render::{RenderParams, render_mesh};
use pomona::reconstruct::{SilhouetteParams, input, silhouettes_to_mesh};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// `pomona reconstruct …`
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Sub,
}

#[derive(clap::Subcommand)]
enum Sub {
    /// 36 chroma-key photographs → edge sections → closed mesh (PLY, OBJ or STL).
    Silhouettes(SilArgs),
    /// RGB-D frames → turntable guess, FPFH-RANSAC, point-to-plane ICP → merged cloud →
    /// Poisson → closed mesh.
    Rgbd(RgbdArgs),
}

#[derive(clap::Args)]
struct SilArgs {
    /// Folder of images (or a `synth turntable` folder with images/ and turntable.json).
    dir: PathBuf,
    /// Output mesh (.ply, .obj or .stl); a PNG render is written beside it.
    #[arg(short, long)]
    output: PathBuf,
    /// Degrees between consecutive images (default: from turntable.json, else 10).
    #[arg(long)]
    step: Option<f64>,
    /// Length per pixel at the axis when no turntable.json gives the camera (orthographic).
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// Focal length in pixels (with --distance: perspective; default from turntable.json).
    #[arg(long)]
    focal: Option<f64>,
    /// Camera-to-axis distance (with --focal).
    #[arg(long)]
    distance: Option<f64>,
    /// Number of z rows M.
    #[arg(long, default_value_t = 200)]
    rows: usize,
    /// Seed 000's rule: each section from its own view only (not the visual hull).
    #[arg(long)]
    section_view_only: bool,
    /// Do not write the PNG render.
    #[arg(long)]
    no_render: bool,
    /// Calibrated visual hull instead of edge sections: an OpenCV FileStorage XML of one 3×4
    /// projection matrix per image (e.g. `viff.xml`), images in name-number order.
    #[arg(long)]
    projections: Option<PathBuf>,
    /// Cells along the longest side of the carved box (with --projections).
    #[arg(long, default_value_t = 160)]
    resolution: usize,
}

#[derive(clap::Args)]
struct RgbdArgs {
    /// Folder of a `synth turntable` scan (rgbd/ and turntable.json; a second pass with the
    /// fruit flipped, rgbd_flipped/, is found and registered onto the first by itself), or a
    /// folder of partial clouds in turntable order (then registered without the turntable
    /// guess).
    dir: PathBuf,
    /// Output mesh (.ply, .obj or .stl).
    #[arg(short, long)]
    output: PathBuf,
    /// PNG render of the mesh (default: the mesh path with `.png`).
    #[arg(long, value_name = "PNG")]
    render: Option<PathBuf>,
    /// Do not write the PNG render.
    #[arg(long)]
    no_render: bool,
    /// Registration voxel in metres (ICP at 3v then 0.4v).
    #[arg(long, default_value_t = 0.002)]
    voxel: f64,
    /// Poisson depth (2^depth cells across the bounding cube).
    #[arg(long, default_value_t = 8)]
    depth: u32,
    /// Seed of the RANSAC fallback.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Do not fill the surface the depth never saw from the colour silhouettes' visual hull
    /// (Poisson alone then closes it, too flat).
    #[arg(long)]
    no_hull: bool,
    /// Without turntable.json, write the mesh even when the registered poses fail the check
    /// that they are one turntable's equal steps (a loud warning instead of the refusal).
    #[arg(long)]
    force: bool,
}

/// Runs `pomona reconstruct`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Sub::Silhouettes(a) => silhouettes(a),
        Sub::Rgbd(a) => rgbd(a),
    }
}

/// Renders the mesh ([`render_mesh`], default view) into a PNG file.
fn write_render(mesh: &pomona::TriangleMesh, png: &Path) -> anyhow::Result<()> {
    let p = RenderParams::default();
    let px = render_mesh(mesh, &p);
    pomona::atomic::write_atomic(png, |w| {
        use image::ImageEncoder;
        image::codecs::png::PngEncoder::new(w)
            .write_image(
                &px,
                p.width as u32,
                p.height as u32,
                image::ExtendedColorType::Rgb8,
            )
            .map_err(|e| pomona::Error::io(png, std::io::Error::other(e)))
    })?;
    Ok(())
}

fn carve_cmd(a: &SilArgs, xml: &Path, imgs: &[input::RgbImage], t0: Instant) -> anyhow::Result<()> {
    use pomona::reconstruct::silhouette::{KeyParams, key_image};
    use pomona::reconstruct::visual_hull::{HullParams, carve};
    let cams = input::read_opencv_matrices(xml)?;
    anyhow::ensure!(
        cams.len() == imgs.len(),
        "{} images but {} matrices in {}",
        imgs.len(),
        cams.len(),
        xml.display()
    );
    let t1 = Instant::now();
    let masks = imgs
        .iter()
        .map(|i| {
            key_image(&i.data, i.width, i.height, &KeyParams::default())
                .map(|s| s.mask)
                .with_context(|| format!("keying {}", i.path.display()))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let hull = carve(
        &masks,
        &cams,
        &HullParams {
            resolution: a.resolution,
            bbox: None,
        },
    )?;
    let mesh = hull.mesh();
    let t_rec = t1.elapsed();
    println!(
        "visual hull: {} images, {} matrices, grid {:?} step {:.4}, {} nodes kept",
        imgs.len(),
        cams.len(),
        hull.dims,
        hull.step,
        hull.count()
    );
    finish_mesh(&MeshOut {
        output: &a.output,
        mesh: &mesh,
        units: "units of the projection matrices",
        true_volume: None,
        stages: format!("masks + carve + mesh {:.3} s", t_rec.as_secs_f64()),
        t0,
        render: (!a.no_render).then(|| a.output.with_extension("png")),
    })
}

fn silhouettes(a: SilArgs) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let json = a.dir.join("turntable.json");
    let cam = if json.is_file() {
        Some(input::read_turntable_camera(&json)?)
    } else {
        None
    };
    let paths = input::list_images(&a.dir)?;
    let imgs = input::read_images(&paths)?;
    let t_read = t0.elapsed();
    let (w, h) = imgs.first().map(|i| (i.width, i.height)).unwrap_or((0, 0));
    let camera = match (a.focal, a.distance, &cam) {
        (Some(f), Some(d), _) => SectionCamera::Perspective {
            focal_px: f,
            distance: d,
        },
        (_, _, Some(c)) => SectionCamera::Perspective {
            focal_px: c.focal_px,
            distance: c.distance,
        },
        _ => SectionCamera::Orthographic { scale: a.scale },
    };
    let step = a
        .step
        .or(cam.as_ref().map(|c| c.step_deg))
        .unwrap_or(360.0 / imgs.len().max(1) as f64);
    let params = SilhouetteParams {
        sections: SectionParams {
            camera,
            step_deg: step,
            axis_col: cam.as_ref().map(|c| c.cx),
            // `synth turntable` turns counter-clockwise; a bare folder: found from the images.
            direction: cam.as_ref().map(|_| 1.0),
            rows: a.rows,
            rule: if a.section_view_only {
                SectionRule::SectionView
            } else {
                SectionRule::AllViews
            },
            ..SectionParams::default()
        },
        ..SilhouetteParams::default()
    };
    if let Some(xml) = &a.projections {
        return carve_cmd(&a, xml, &imgs, t0);
    }
    let t1 = Instant::now();
    let views: Vec<&[u8]> = imgs.iter().map(|i| i.data.as_slice()).collect();
    let rec = silhouettes_to_mesh(&views, w, h, &params)
        .with_context(|| format!("reconstructing from {}", a.dir.display()))?;
    let t_rec = t1.elapsed();
    println!(
        "silhouettes: {} images {}×{}, background hue {:.1}° (mean), axis row {:.2} px (tilt {:.4}), turning {}",
        imgs.len(),
        w,
        h,
        rec.hues.iter().sum::<f64>() / rec.hues.len().max(1) as f64,
        rec.sections.axis_row,
        rec.sections.axis_tilt,
        if rec.sections.direction > 0.0 {
            "counter-clockwise"
        } else {
            "clockwise"
        }
    );
    finish_mesh(&MeshOut {
        output: &a.output,
        mesh: &rec.mesh,
        units: "units of the camera: m³/m² with a turntable.json or --distance",
        true_volume: cam.as_ref().and_then(|c| c.true_volume),
        stages: format!(
            "read {:.3} s, masks + sections + mesh {:.3} s",
            t_read.as_secs_f64(),
            t_rec.as_secs_f64()
        ),
        t0,
        render: (!a.no_render).then(|| a.output.with_extension("png")),
    })
}

/// Prints the angle-free chain's check of one pass (no rig or angles): the evidence, what the
/// poses come from, and a loud warning on stderr when the check failed (only reached with
/// `--force`; without it the library refuses such poses).
fn print_turn_check(c: &pomona::reconstruct::rgbd::TurnCheck) {
    let k = &c.consistency;
    println!(
        "pass {} without turntable angles: pairwise {}, {k}; turn step {:.3}° about the axis found{}; check {}; poses from {}",
        c.pass + 1,
        if c.colored_icp {
            "FPFH-RANSAC + ICP + coloured ICP"
        } else {
            "FPFH-RANSAC + ICP"
        },
        k.step_deg,
        if c.full_turn {
            " (a full turn, loop closed)"
        } else {
            ""
        },
        if k.passed { "passed" } else { "FAILED" },
        if c.axis_from_data {
            "the axis-constrained registration seeded by that axis and step"
        } else {
            "the free pairwise chain"
        }
    );
    if !k.passed {
        eprintln!(
            "WARNING (--force): the pairwise registrations are not one turntable's equal steps ({k}); the poses, and so the mesh, are unreliable. Give turntable.json (rig and angles) for the turntable-constrained path."
        );
    }
}

fn rgbd(a: RgbdArgs) -> anyhow::Result<()> {
    use pomona::reconstruct::rgbd::{RgbdParams, read_scan_dir, reconstruct_rgbd_passes};
    let t0 = Instant::now();
    let scan = read_scan_dir(&a.dir)?;
    let t_read = t0.elapsed();
    let params = RgbdParams {
        voxel: a.voxel,
        seed: a.seed,
        hull: (!a.no_hull).then(pomona::reconstruct::rgbd::HullFill::default),
        angle_free: pomona::reconstruct::rgbd::AngleFreeParams {
            require_consistent: !a.force,
            ..Default::default()
        },
        poisson: pomona::reconstruct::PoissonParams {
            depth: a.depth,
            ..Default::default()
        },
        ..RgbdParams::default()
    };
    let bar = spinner("reconstruct rgbd: frames");
    let mut passes: Vec<&[pomona::reconstruct::rgbd::RgbdFrame]> = vec![&scan.frames];
    if let Some((f, _)) = &scan.flipped {
        passes.push(f);
    }
    let rec = reconstruct_rgbd_passes(
        &passes,
        scan.world_to_camera.as_ref(),
        &params,
        &mut |stage| bar.set_message(format!("reconstruct rgbd: {stage}")),
    )
    .map_err(|e| {
        let hint = if matches!(e, pomona::Error::InconsistentPoses(_)) {
            " (--force writes the mesh anyway)"
        } else {
            ""
        };
        anyhow::Error::new(e).context(format!("reconstructing from {}{hint}", a.dir.display()))
    })?;
    bar.finish_and_clear();
    let ransac = rec.pairs.iter().filter(|p| p.used_ransac).count();
    let worst = rec
        .pairs
        .iter()
        .map(|p| p.fitness)
        .fold(f64::INFINITY, f64::min);
    println!(
        "rgbd: {} ({} frames{}), turntable guess {}, {} pairs registered (RANSAC kept on {ransac}), worst fine-ICP fitness {worst:.3}{}",
        if rec.pass_frames.len() == 1 {
            "1 pass".to_string()
        } else {
            format!("{} passes", rec.pass_frames.len())
        },
        rec.pass_frames
            .iter()
            .map(|n| n.to_string())
            .collect::<Vec<_>>()
            .join(" + "),
        if rec.pass_frames.len() == 1 {
            "; no rgbd_flipped/ second pass"
        } else {
            "; the second with the fruit flipped"
        },
        if scan.world_to_camera.is_some() {
            "yes"
        } else {
            "no"
        },
        rec.pairs.len(),
        rec.loop_error
            .map(|(r, t)| format!(", loop error {r:.3}° / {:.2} mm spread", t * 1e3))
            .unwrap_or_default()
    );
    for c in &rec.turn_checks {
        print_turn_check(c);
    }
    for ip in &rec.inter_pass {
        let t = &ip.transformation;
        println!(
            "pass {} (fruit flipped) registered onto pass 1 by FPFH-RANSAC + point-to-plane ICP: fitness {:.3} at {:.1} mm, fine-ICP fitness {:.3} and rmse {:.3} mm, free-space violation {} ({} and {} points; {} candidates, fitness/violation {}), rotation {:.1}°, {:.2} s",
            ip.pass + 1,
            ip.coarse_fitness,
            3e3 * params.voxel,
            ip.fitness,
            ip.inlier_rmse * 1e3,
            ip.violation
                .map_or("n/a (no camera matrix)".into(), |v| format!("{v:.4}")),
            ip.points.0,
            ip.points.1,
            ip.candidates.len(),
            ip.candidates
                .iter()
                .map(|c| format!(
                    "{:.3}/{}",
                    c.fitness,
                    c.violation.map_or("-".into(), |v| format!("{v:.4}"))
                ))
                .collect::<Vec<_>>()
                .join(", "),
            pomona::registration::rotation_angle_deg(t, &pomona::registration::IDENTITY),
            ip.seconds
        );
    }
    println!(
        "merged cloud: {} oriented points; frame: {}",
        rec.merged.len(),
        if rec.object_frame {
            "turntable object frame"
        } else {
            "first camera"
        }
    );
    match (&rec.hull, &scan.silhouette_note) {
        (Some(h), _) => println!(
            "hull fill: visual hull of the colour silhouettes {:.6e} m³, {} of its {} vertices unseen by the depth added to Poisson",
            h.hull_volume, h.added, h.hull_vertices
        ),
        (None, Some(note)) => println!("hull fill: off ({note})"),
        (None, None) => println!("hull fill: off"),
    }
    finish_mesh(&MeshOut {
        output: &a.output,
        mesh: &rec.mesh,
        units: "m³, m²",
        true_volume: scan.true_volume,
        stages: format!(
            "read {:.3} s, frames {:.3} s, registration {:.3} s, merge {:.3} s, hull {:.3} s, Poisson {:.3} s",
            t_read.as_secs_f64(),
            rec.timings[0],
            rec.timings[1],
            rec.timings[2],
            rec.timings[3],
            rec.timings[4],
        ),
        t0,
        render: (!a.no_render).then(|| {
            a.render
                .clone()
                .unwrap_or_else(|| a.output.with_extension("png"))
        }),
    })
}

/// A reconstructed mesh to write and report ([`finish_mesh`]).
struct MeshOut<'a> {
    /// Where the mesh goes (.ply, .obj or .stl).
    output: &'a Path,
    /// The mesh.
    mesh: &'a pomona::TriangleMesh,
    /// The units of the volume and area, as printed beside them.
    units: &'a str,
    /// The true volume, when the scan knows it (the error is printed too).
    true_volume: Option<f64>,
    /// The time taken per stage, already formatted; the total is appended.
    stages: String,
    /// When the command started (for the total).
    t0: Instant,
    /// Where the PNG render goes; `None` = no render.
    render: Option<PathBuf>,
}

/// The ending every `reconstruct` subcommand shares: writes the mesh, prints its vertex and
/// face counts, watertightness, volume, area and the time taken, and writes the PNG render.
fn finish_mesh(m: &MeshOut) -> anyhow::Result<()> {
    pomona::io::write_mesh(m.output, m.mesh)?;
    let st = mesh_stats(m.mesh);
    println!(
        "mesh {}: {} vertices, {} faces, watertight {}, χ = {}",
        m.output.display(),
        st.vertices,
        st.faces,
        st.watertight,
        st.euler
    );
    println!(
        "volume {:.6e}, area {:.6e} ({}){}",
        st.volume,
        st.area,
        m.units,
        m.true_volume
            .map(|v| format!(
                "; true volume {v:.6e} ({:+.2} %)",
                100.0 * (st.volume - v) / v
            ))
            .unwrap_or_default()
    );
    println!(
        "time: {}, total {:.3} s",
        m.stages,
        m.t0.elapsed().as_secs_f64()
    );
    if let Some(png) = &m.render {
        write_render(m.mesh, png)?;
        println!("render {}", png.display());
    }
    Ok(())
}

/// A spinner on stderr naming the current stage (hidden when stderr is not a terminal).
fn spinner(msg: &str) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new_spinner();
    if let Ok(style) = indicatif::ProgressStyle::with_template("{spinner} {msg} {elapsed}") {
        pb.set_style(style);
    }
    pb.set_message(msg.to_string());
    pb.enable_steady_tick(std::time::Duration::from_millis(120));
    pb
}
