//! `pomona segment`: segment a coloured cloud with one of the four methods of
//! [`pomona::segment`] and write it with a `segment` property (−1 = none) and a distinct colour
//! per segment (grey for unassigned points). Prints the counts and the time of each step.

use anyhow::{Context, bail};
use pomona::cloud::{ScalarField, ScalarKind};
use pomona::search::NeighborIndex;
use pomona::segment::{
    self, ColorCompare, ColorRegionGrowingParams, ColorThresholdParams, EuclideanParams,
    RegionGrowingRgbParams, RgMeasure, Segmentation, SmallRegionPolicy, ThresholdMode,
};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

/// Segmentation method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// PCL RegionGrowingRGB, exact semantics (ALGORITHMS.md §3.1).
    PclRgb,
    /// Seed 002 RGB region growing (§3.2).
    Rgb,
    /// R−G thresholding with Otsu (§3.3); fruit = segment 0, or one segment per Euclidean
    /// cluster of fruit points with --cluster.
    RgOtsu,
    /// Euclidean cluster extraction (§3.4).
    Euclidean,
}

/// Arguments of `pomona segment`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input cloud (PLY, PCD, XYZ/TXT) with colours (except for euclidean).
    pub input: PathBuf,
    /// Output cloud (format by extension) with a `segment` property and per-segment colours.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Segmentation method.
    #[arg(long, value_enum, default_value_t = Method::PclRgb)]
    pub method: Method,
    /// pcl-rgb: point colour threshold (u8 units, unsquared). Default 6 (PCL tutorial).
    #[arg(long, default_value_t = 6.0)]
    pub point_color: f64,
    /// pcl-rgb: region colour threshold (u8 units, unsquared). Default 5.
    #[arg(long, default_value_t = 5.0)]
    pub region_color: f64,
    /// pcl-rgb: distance threshold of the colour merge (metres, unsquared). Default 10.
    #[arg(long, default_value_t = 10.0)]
    pub distance: f64,
    /// pcl-rgb: growth neighbours (kNN entries visited); rgb: k of the kNN. Default 30.
    #[arg(long, default_value_t = 30)]
    pub k: usize,
    /// pcl-rgb: minimum cluster size (smaller regions merge into their nearest). Default 600.
    #[arg(long, default_value_t = 600)]
    pub min_cluster: usize,
    /// pcl-rgb: evaluate kNN distances in f64 instead of PCL/FLANN's float32.
    #[arg(long)]
    pub f64_distances: bool,
    /// rgb: colour threshold T_c (u8 units). Default 20.
    #[arg(long, default_value_t = 20.0)]
    pub color_threshold: f64,
    /// rgb: distance threshold T_d (metres). Default 0.01.
    #[arg(long, default_value_t = 0.01)]
    pub distance_threshold: f64,
    /// rgb: minimum region size; smaller regions are dropped (or merged with --merge-small).
    #[arg(long, default_value_t = 50)]
    pub min_size: usize,
    /// rgb: compare colours with the region's running mean instead of the current point.
    #[arg(long)]
    pub region_mean: bool,
    /// rgb: merge small regions into the nearest kept region instead of dropping them.
    #[arg(long)]
    pub merge_small: bool,
    /// rg-otsu: fixed R−G threshold instead of Otsu.
    #[arg(long)]
    pub threshold: Option<f64>,
    /// rg-otsu: threshold chromaticity (R−G)/(R+G+B) instead of R−G.
    #[arg(long)]
    pub chromaticity: bool,
    /// rg-otsu: split the fruit points into Euclidean clusters (--tolerance, --min-points).
    #[arg(long)]
    pub cluster: bool,
    /// euclidean (and rg-otsu --cluster): cluster tolerance in metres. Default 0.0125.
    #[arg(long, default_value_t = 0.0125)]
    pub tolerance: f64,
    /// euclidean: minimum cluster size. Default 50.
    #[arg(long, default_value_t = 50)]
    pub min_points: usize,
    /// euclidean: maximum cluster size. Default 25000.
    #[arg(long, default_value_t = 25_000)]
    pub max_points: usize,
}

/// Runs `pomona segment`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.k == 0 {
        bail!("--k must be >= 1");
    }
    let t = Instant::now();
    let mut cloud = pomona::io::read_cloud(&args.input)?;
    let read_s = t.elapsed().as_secs_f64();
    let mut so = std::io::stdout().lock();
    writeln!(
        so,
        "read      {:>10} points  {:>8.3} s  {}",
        cloud.len(),
        read_s,
        args.input.display()
    )?;

    let t = Instant::now();
    let index = NeighborIndex::from_cloud(&cloud)?;
    let index_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let ctx = || format!("segmenting {}", args.input.display());
    let (seg, detail): (Segmentation, String) = match args.method {
        Method::PclRgb => {
            let p = RegionGrowingRgbParams {
                point_color_threshold: args.point_color,
                region_color_threshold: args.region_color,
                distance_threshold: args.distance,
                neighbour_number: args.k,
                min_cluster_size: args.min_cluster,
                float32_distances: !args.f64_distances,
                ..Default::default()
            };
            let r = segment::region_growing_rgb(&cloud, &index, &p).with_context(ctx)?;
            let d = format!(
                "{} grown segments, {} colour-merged regions",
                r.n_segments, r.n_regions
            );
            (r.segmentation, d)
        }
        Method::Rgb => {
            let p = ColorRegionGrowingParams {
                k: args.k,
                color_threshold: args.color_threshold,
                distance_threshold: args.distance_threshold,
                min_size: args.min_size,
                compare: if args.region_mean {
                    ColorCompare::RegionMean
                } else {
                    ColorCompare::SeedPoint
                },
                small_regions: if args.merge_small {
                    SmallRegionPolicy::MergeNearest
                } else {
                    SmallRegionPolicy::Drop
                },
            };
            let s = segment::color_region_growing(&cloud, &index, &p).with_context(ctx)?;
            (s, String::new())
        }
        Method::RgOtsu => {
            let p = ColorThresholdParams {
                measure: if args.chromaticity {
                    RgMeasure::Chromaticity
                } else {
                    RgMeasure::Difference
                },
                mode: args
                    .threshold
                    .map_or(ThresholdMode::Otsu, ThresholdMode::Fixed),
            };
            let r = segment::color_threshold(&cloud, &p).with_context(ctx)?;
            let d = format!(
                "threshold {} ({}), {} fruit points",
                r.threshold,
                if args.threshold.is_some() {
                    "fixed"
                } else {
                    "Otsu"
                },
                r.fruit.len()
            );
            if args.cluster {
                let e = euclidean_params(&args);
                let s = segment::euclidean_clusters(&cloud, &index, Some(&r.fruit), &e)
                    .with_context(ctx)?;
                (s, d)
            } else {
                (r.segmentation, d)
            }
        }
        Method::Euclidean => {
            let s = segment::euclidean_clusters(&cloud, &index, None, &euclidean_params(&args))
                .with_context(ctx)?;
            (s, String::new())
        }
    };
    let seg_s = t.elapsed().as_secs_f64();

    // Segment property and display colours (grey for unassigned).
    cloud.fields.retain(|f| f.name != "segment");
    cloud.fields.push(ScalarField {
        name: "segment".into(),
        kind: ScalarKind::I32,
        values: seg.labels.iter().map(|&l| f64::from(l)).collect(),
    });
    cloud.colors = Some(
        seg.labels
            .iter()
            .map(|&l| {
                if l < 0 {
                    [0.5, 0.5, 0.5]
                } else {
                    Segmentation::segment_color(l as usize)
                }
            })
            .collect(),
    );
    cloud.float_colors = false;
    let t = Instant::now();
    pomona::io::write_cloud(&args.output, &cloud)?;
    let write_s = t.elapsed().as_secs_f64();

    let sizes = seg.sizes_desc();
    writeln!(
        so,
        "index     {:>10} points  {:>8.3} s",
        cloud.len(),
        index_s
    )?;
    writeln!(
        so,
        "segment   {:>10} segments {:>7.3} s  {:?}{}{}",
        seg.num_segments(),
        seg_s,
        args.method,
        if detail.is_empty() { "" } else { ": " },
        detail
    )?;
    writeln!(
        so,
        "          {:>10} unassigned; largest {:?}",
        seg.num_unassigned(),
        &sizes[..sizes.len().min(10)]
    )?;
    writeln!(
        so,
        "write     {:>10} points  {:>8.3} s  {}",
        cloud.len(),
        write_s,
        args.output.display()
    )?;
    Ok(())
}

fn euclidean_params(args: &Args) -> EuclideanParams {
    EuclideanParams {
        tolerance: args.tolerance,
        min_size: args.min_points,
        max_size: args.max_points,
    }
}
