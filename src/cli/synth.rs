//! `pomona synth`: synthetic orchard scenes, datasets and turntable scans with ground truth.

use anyhow::Context;
use pomona::synth::apple::{SizeDistribution, parse_apple_sizes};
use pomona::synth::dataset::{self, DatasetParams};
use pomona::synth::kinect::Lighting;
use pomona::synth::orchard::{self, OrchardParams};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `pomona synth`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: SynthCommand,
}

#[derive(clap::Subcommand)]
enum SynthCommand {
    /// One orchard scene: scene.ply, scene.json (truth), camera.png, classes.png in DIR.
    Orchard(OrchardArgs),
    /// Many scenes (trees × views) with a manifest, split into train/test by tree.
    Dataset(DatasetArgs),
    // ---- turntable: helper H5 (src/synth/turntable*.rs) fills this variant and its args ----
    /// Turntable scans of a fruit (silhouette images and RGB-D frames) with ground truth.
    Turntable(TurntableArgs),
    // ---- end turntable ----
}

/// Lighting condition on the command line.
#[derive(Clone, Copy, clap::ValueEnum)]
enum LightingArg {
    /// Sun behind the camera.
    Front,
    /// Sun behind the canopy.
    Back,
}

impl From<LightingArg> for Lighting {
    fn from(l: LightingArg) -> Lighting {
        match l {
            LightingArg::Front => Lighting::FrontLit,
            LightingArg::Back => Lighting::BackLit,
        }
    }
}

/// Options shared by `orchard` and `dataset`.
#[derive(clap::Args)]
struct CommonArgs {
    /// Sample apple diameters from real caliper data: the apple-sizes folder (its
    /// data_ground_truth/evaluation_ground_truth_data.csv) or a CSV of that layout. Default: the
    /// built-in Fuji distribution (mean 85.5 mm, sd 4.0 mm).
    #[arg(long, value_name = "PATH")]
    apple_sizes: Option<PathBuf>,
    /// Fraction of the returned points written (1 = all).
    #[arg(long, default_value_t = 1.0)]
    keep: f64,
    /// Multiplier on leaf density.
    #[arg(long, default_value_t = 1.0)]
    leaf_density: f64,
    /// Number of fruit clusters attempted per tree.
    #[arg(long)]
    clusters: Option<usize>,
}

/// Arguments of `pomona synth orchard`.
#[derive(clap::Args)]
struct OrchardArgs {
    /// Seed (the same seed gives byte-identical files).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output directory.
    #[arg(short = 'o', long = "output", value_name = "DIR")]
    output: PathBuf,
    /// Camera distance to the trunk (m); default drawn from 0.8–2.0 m.
    #[arg(long)]
    distance: Option<f64>,
    /// Camera azimuth around the tree (degrees); default drawn from ±40°.
    #[arg(long)]
    azimuth: Option<f64>,
    /// Lighting; default drawn from the seed.
    #[arg(long, value_enum)]
    lighting: Option<LightingArg>,
    /// Sensor height above the ground (m); default drawn from 1.1–1.7 m.
    #[arg(long)]
    height: Option<f64>,
    #[command(flatten)]
    common: CommonArgs,
}

/// Arguments of `pomona synth dataset`.
#[derive(clap::Args)]
struct DatasetArgs {
    /// Number of trees.
    #[arg(long, default_value_t = 8)]
    trees: usize,
    /// Views per tree.
    #[arg(long, default_value_t = 2)]
    views: usize,
    /// Master seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Fraction of trees (the last ones) held out for test.
    #[arg(long, default_value_t = 0.3)]
    test_fraction: f64,
    /// Output directory.
    #[arg(short = 'o', long = "output", value_name = "DIR")]
    output: PathBuf,
    /// Shrink the pictures by this integer factor (1 = 512 × 424).
    #[arg(long, default_value_t = 1)]
    picture_scale: usize,
    #[command(flatten)]
    common: CommonArgs,
}

// ---- turntable: helper H5 replaces this struct and `run_turntable` ----
/// Chroma-key screen colour on the command line.
#[derive(Clone, Copy, clap::ValueEnum)]
enum ScreenArg {
    /// Saturated green (seeded shade), the default.
    Green,
    /// Saturated blue, for green fruit.
    Blue,
}

/// Arguments of `pomona synth turntable`.
#[derive(clap::Args)]
struct TurntableArgs {
    /// Parametric fruit (ignored when --mesh is given).
    #[arg(long, default_value = "apple", value_parser = ["apple", "orange", "ellipsoid"])]
    fruit: String,
    /// Seed (the same seed gives byte-identical files).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output directory.
    #[arg(short = 'o', long = "output", value_name = "DIR")]
    output: PathBuf,
    /// Render a scanned mesh instead (an OBJ such as a YCB textured.obj; its map_Kd texture is
    /// used when present). It must be closed after welding.
    #[arg(long, value_name = "PATH")]
    mesh: Option<PathBuf>,
    /// Positions in the turn.
    #[arg(long, default_value_t = 36)]
    views: usize,
    /// Rotation between positions (degrees).
    #[arg(long, default_value_t = 10.0)]
    step: f64,
    /// Skip the RGB-D frames.
    #[arg(long)]
    no_rgbd: bool,
    /// RGB-D passes: 1, or 2 (the default) for a second turn with the fruit flipped upside
    /// down and put back by hand (random yaw, up to 4° of tilt and ±4 mm of offset, from the
    /// seed). A camera above the plane of rotation never sees the bottom cap, so a scanner
    /// operator flips the fruit and scans again; one pass leaves the bottom to the visual hull,
    /// which bridges a concave calyx basin.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u8).range(1..=2))]
    passes: u8,
    /// Chroma-key screen colour.
    #[arg(long, value_enum, default_value = "green")]
    screen: ScreenArg,
}

fn run_turntable(args: TurntableArgs) -> anyhow::Result<()> {
    use pomona::synth::turntable::{self, TurntableParams};
    let t0 = Instant::now();
    let mut params = TurntableParams {
        seed: args.seed,
        views: args.views,
        step_deg: args.step,
        with_rgbd: !args.no_rgbd,
        ..TurntableParams::default()
    };
    if args.passes < 2 {
        params.flip = None;
    }
    if let ScreenArg::Blue = args.screen {
        params.background = Some([0.12, 0.25, 0.70]);
    }
    let fruit = match &args.mesh {
        Some(path) => turntable::read_fruit_obj(path)?,
        None => turntable::parametric_fruit(args.fruit.parse()?, args.seed, params.mesh_resolution),
    };
    let scan = turntable::synthesize(&fruit, &params)?;
    let t_render = t0.elapsed();
    let written = pomona::synth::turntable_io::write_scan(&args.output, &scan)?;
    println!(
        "turntable {} (seed {}): {} RGB views + {} RGB-D frames{}, {} files in {}",
        scan.fruit.name,
        params.seed,
        scan.rgb_images.len(),
        scan.rgbd_depth.len(),
        match &scan.flip {
            Some(f) => format!(
                " + {} RGB-D frames with the fruit flipped (rgbd_flipped/)",
                f.depth.len()
            ),
            None => String::new(),
        },
        written.files.len(),
        args.output.display()
    );
    println!(
        "true mesh: {} vertices, {} triangles, volume {:.6e} m³ ({:.1} cm³), area {:.6e} m²",
        scan.fruit.mesh.vertices.len(),
        scan.fruit.mesh.faces.len(),
        scan.volume,
        scan.volume * 1e6,
        scan.area
    );
    println!(
        "rendered in {:.2} s, written in {:.2} s",
        t_render.as_secs_f64(),
        (t0.elapsed() - t_render).as_secs_f64()
    );
    Ok(())
}
// ---- end turntable ----

/// Runs `pomona synth`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        SynthCommand::Orchard(a) => run_orchard(a),
        SynthCommand::Dataset(a) => run_dataset(a),
        SynthCommand::Turntable(a) => run_turntable(a),
    }
}

fn sizes(path: &Option<PathBuf>) -> anyhow::Result<SizeDistribution> {
    let Some(p) = path else {
        return Ok(SizeDistribution::default());
    };
    let file = if p.is_dir() {
        let nested = p.join("data_ground_truth/evaluation_ground_truth_data.csv");
        if nested.is_file() {
            nested
        } else {
            p.join("evaluation_ground_truth_data.csv")
        }
    } else {
        p.clone()
    };
    let text = std::fs::read_to_string(&file)
        .with_context(|| format!("{}: cannot read apple sizes", file.display()))?;
    let name = file.display().to_string();
    let diameters = parse_apple_sizes(&name, &text)?;
    Ok(SizeDistribution::Empirical {
        source: name,
        diameters,
    })
}

fn apply_common(c: &CommonArgs, tree: &mut pomona::synth::tree::TreeParams) -> anyhow::Result<()> {
    tree.sizes = sizes(&c.apple_sizes)?;
    tree.leaf_density = c.leaf_density;
    if let Some(n) = c.clusters {
        tree.clusters = n;
    }
    Ok(())
}

fn run_orchard(a: OrchardArgs) -> anyhow::Result<()> {
    let start = Instant::now();
    let mut p = OrchardParams::from_seed(a.seed);
    apply_common(&a.common, &mut p.tree)?;
    p.keep_fraction = a.common.keep;
    p.view.distance = a.distance;
    p.view.azimuth_deg = a.azimuth;
    p.view.height = a.height;
    p.view.lighting = a.lighting.map(Lighting::from);
    let scene = orchard::generate(&p)?;
    let generated = start.elapsed().as_secs_f64();
    pomona::synth::write_scene(&a.output, &scene)?;
    let t = &scene.truth;
    let c = &t.counts_kept;
    let blocked = t
        .apples
        .iter()
        .filter(|x| x.blocked && x.silhouette_pixels > 0)
        .count();
    let seen = t.apples.iter().filter(|x| x.points > 0).count();
    println!(
        "{}: {} points (apple {}, branch {}, leaf {}, other {}); {} apples ({} with points, {} blocked); \
         {} light, camera {:.2} m; generated in {:.2} s, written in {:.2} s",
        a.output.display(),
        scene.cloud.len(),
        c.apple,
        c.branch,
        c.leaf,
        c.other,
        t.apples.len(),
        seen,
        blocked,
        t.sensor.light.lighting.name(),
        t.sensor.distance,
        generated,
        start.elapsed().as_secs_f64() - generated
    );
    Ok(())
}

fn run_dataset(a: DatasetArgs) -> anyhow::Result<()> {
    let start = Instant::now();
    let mut p = DatasetParams {
        seed: a.seed,
        trees: a.trees,
        views: a.views,
        test_fraction: a.test_fraction,
        keep_fraction: a.common.keep,
        picture_scale: a.picture_scale,
        ..DatasetParams::default()
    };
    apply_common(&a.common, &mut p.tree)?;
    let total = a.trees * a.views;
    let bar = indicatif::ProgressBar::new(total as u64);
    let out: &Path = &a.output;
    let m = dataset::write_dataset(out, &p, |e| {
        bar.set_message(e.path.clone());
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let points: usize = m.scenes.iter().map(|s| s.points).sum();
    println!(
        "{}: {} scenes, {} points; train trees {:?}, test trees {:?}; {:.1} s",
        out.join(dataset::MANIFEST).display(),
        m.scenes.len(),
        points,
        m.train_trees,
        m.test_trees,
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
