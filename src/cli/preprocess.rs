//! `pomona preprocess`: depth pass-through → statistical outlier removal → voxel grid →
//! normals, via [`pomona::filter::preprocess`]. Prints one line per stage (points in → out,
//! time); shows a spinner only when stderr is a terminal.

use anyhow::{Context, bail};
use pomona::filter::{
    OutlierConvention, PassField, PassThrough, PreprocessParams, StatisticalOutlier, VoxelGrid,
    preprocess_with_progress,
};
use pomona::normals::NormalParams;
use pomona::search::Search;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `pomona preprocess`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input cloud (PLY, PCD, XYZ/TXT).
    pub input: PathBuf,
    /// Output cloud (format by extension); written to a temporary file and renamed.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Keep points with MIN <= z <= MAX (metres), e.g. `0.5..2.0`.
    #[arg(long, value_name = "MIN..MAX", value_parser = parse_range)]
    pub depth: Option<(f64, f64)>,
    /// Voxel-grid leaf size in metres (Open3D anchoring, float colour means).
    #[arg(long, value_name = "V")]
    pub voxel: Option<f64>,
    /// Statistical outlier removal: K neighbours (excluding the point) and STD multiplier,
    /// PCL convention, e.g. `30,1.0`.
    #[arg(long, value_name = "K,STD", value_parser = parse_sor)]
    pub sor: Option<(usize, f64)>,
    /// Estimate normals over a radius (metres), capped at --normals-max-nn neighbours.
    #[arg(long, value_name = "R", conflicts_with = "normals_k")]
    pub normals_radius: Option<f64>,
    /// Neighbour cap for --normals-radius (0 = no cap, a pure radius search).
    #[arg(
        long,
        value_name = "N",
        default_value_t = 30,
        requires = "normals_radius"
    )]
    pub normals_max_nn: usize,
    /// Estimate normals from the K nearest neighbours (the point included).
    #[arg(long, value_name = "K")]
    pub normals_k: Option<usize>,
}

fn parse_range(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s
        .split_once("..")
        .ok_or_else(|| format!("expected MIN..MAX, got `{s}`"))?;
    let lo: f64 = a.trim().parse().map_err(|_| format!("bad MIN `{a}`"))?;
    let hi: f64 = b.trim().parse().map_err(|_| format!("bad MAX `{b}`"))?;
    if lo.is_nan() || hi.is_nan() || lo > hi {
        return Err(format!("MIN must be <= MAX, got {lo}..{hi}"));
    }
    Ok((lo, hi))
}

fn parse_sor(s: &str) -> Result<(usize, f64), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("expected K,STD, got `{s}`"))?;
    let k: usize = a.trim().parse().map_err(|_| format!("bad K `{a}`"))?;
    let std: f64 = b.trim().parse().map_err(|_| format!("bad STD `{b}`"))?;
    if k == 0 || !std.is_finite() {
        return Err(format!("K must be >= 1 and STD finite, got {k},{std}"));
    }
    Ok((k, std))
}

impl Args {
    fn params(&self) -> anyhow::Result<PreprocessParams> {
        let normals_search = match (self.normals_radius, self.normals_k) {
            (Some(r), None) if self.normals_max_nn == 0 => Some(Search::Radius(r)),
            (Some(radius), None) => Some(Search::Hybrid {
                radius,
                max_nn: self.normals_max_nn,
            }),
            (None, Some(k)) => Some(Search::Knn(k)),
            (None, None) => None,
            (Some(_), Some(_)) => bail!("give either --normals-radius or --normals-k, not both"),
        };
        if let Some(s) = normals_search {
            s.validate()?;
        }
        if let Some(v) = self.voxel
            && !(v.is_finite() && v > 0.0)
        {
            bail!("--voxel must be a positive leaf size in metres, got {v}");
        }
        Ok(PreprocessParams {
            depth: self.depth.map(|(lo, hi)| PassThrough {
                field: PassField::Z,
                lo,
                hi,
                negative: false,
            }),
            sor: self.sor.map(|(k, std_mul)| StatisticalOutlier {
                k,
                std_mul,
                convention: OutlierConvention::Pcl,
            }),
            voxel: self.voxel.map(VoxelGrid::new),
            normals: normals_search.map(|search| NormalParams {
                search,
                ..Default::default()
            }),
        })
    }
}

/// Runs `pomona preprocess`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let params = args.params()?;
    let t = Instant::now();
    let cloud = pomona::io::read_cloud(&args.input)?;
    let read_s = t.elapsed().as_secs_f64();
    let spinner = std::io::stderr().is_terminal().then(|| {
        let s = indicatif::ProgressBar::new_spinner();
        s.enable_steady_tick(std::time::Duration::from_millis(120));
        s
    });
    let result = preprocess_with_progress(&cloud, &params, |stage| {
        if let Some(s) = &spinner {
            s.set_message(format!("{stage}…"));
        }
    });
    if let Some(s) = &spinner {
        s.finish_and_clear();
    }
    let (out, report) =
        result.with_context(|| format!("preprocessing {}", args.input.display()))?;
    let t = Instant::now();
    pomona::io::write_cloud(&args.output, &out)?;
    let write_s = t.elapsed().as_secs_f64();

    let mut so = std::io::stdout().lock();
    writeln!(
        so,
        "read     {:>10} points  {:>9.3} s  {}",
        cloud.len(),
        read_s,
        args.input.display()
    )?;
    for st in &report.stages {
        writeln!(
            so,
            "{:<8} {:>10} -> {:>10}  {:>9.3} s  {}",
            st.name, st.n_in, st.n_out, st.seconds, st.detail
        )?;
    }
    writeln!(
        so,
        "write    {:>10} points  {:>9.3} s  {}",
        out.len(),
        write_s,
        args.output.display()
    )?;
    Ok(())
}
