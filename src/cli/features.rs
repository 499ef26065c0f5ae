//! `pomona features IN --descriptor color-fpfh|fpfh|vfh|esf -o FEATS.csv`: describe every
//! segment of a cloud and write one CSV row per keypoint (local descriptors) or per segment
//! (global descriptors, or `--pooled`).
//!
//! Segments come from the cloud's per-point `instance`/`segment` property when it has one (ids
//! < 0 are unassigned; segments under 3 points are skipped), else from the default segmentation (PCL RegionGrowingRGB with
//! `pomona segment`'s defaults). Normals are estimated when the cloud has none (Hybrid(0.015 m,
//! 30), oriented to the viewpoint, Open3D's fill for points with < 3 neighbours).
//!
//! CSV columns: `segment` (the instance id, or the index of the grown segment), `keypoint`
//! (cloud row; local descriptors without pooling only), `label` (majority class of the
//! segment's points when the cloud is labelled, −1 when none is known), then `f0…f{d−1}`.

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use pomona::features::SegmentAggregation;
use pomona::features::describe::{DescribeParams, Descriptor, describe_segments};
use pomona::normals::{NormalFill, NormalParams, estimate_normals_in_place};
use pomona::search::NeighborIndex;
use pomona::segment::{self, RegionGrowingRgbParams};
use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Segments with fewer points are skipped (and counted in the report).
const MIN_SEGMENT: usize = 3;

/// Arguments of `pomona features`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input cloud (PLY, PCD, XYZ/TXT); colours are needed for color-fpfh and for the default
    /// segmentation.
    pub input: PathBuf,
    /// Output CSV.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Descriptor.
    #[arg(long, value_enum, default_value_t = Descriptor::ColorFpfh)]
    pub descriptor: Descriptor,
    /// FPFH radius in metres (local descriptors). Default 0.025.
    #[arg(long, default_value_t = 0.025)]
    pub fpfh_radius: f64,
    /// Pool the keypoint rows of a segment into one row (mean ⊕ std) instead of one row per
    /// keypoint (local descriptors).
    #[arg(long)]
    pub pooled: bool,
    /// ESF seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Ignore the cloud's segment property and run the default segmentation.
    #[arg(long)]
    pub resegment: bool,
}

fn spinner(msg: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new_spinner();
    pb.set_style(ProgressStyle::with_template("{spinner} {msg} {elapsed}").expect("template"));
    pb.set_message(msg.to_string());
    pb.enable_steady_tick(Duration::from_millis(120));
    pb
}

/// Groups rows by id (ids < 0 are unassigned), in ascending id order.
fn groups_of(ids: impl Iterator<Item = i64>) -> Vec<(i64, Vec<usize>)> {
    let mut m: BTreeMap<i64, Vec<usize>> = BTreeMap::new();
    for (i, id) in ids.enumerate() {
        if id >= 0 {
            m.entry(id).or_default().push(i);
        }
    }
    m.into_iter().collect()
}

/// Runs `pomona features`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if !(args.fpfh_radius.is_finite() && args.fpfh_radius > 0.0) {
        bail!(
            "--fpfh-radius must be finite and > 0, got {}",
            args.fpfh_radius
        );
    }
    let t = Instant::now();
    let mut cloud = pomona::io::read_cloud(&args.input)?;
    if cloud.is_empty() {
        bail!("{}: the cloud has no points", args.input.display());
    }
    let mut so = std::io::stdout().lock();
    writeln!(
        so,
        "read      {:>10} points  {:>8.3} s  {}",
        cloud.len(),
        t.elapsed().as_secs_f64(),
        args.input.display()
    )?;
    let ctx = || format!("describing {}", args.input.display());

    let mut index = None;
    if args.descriptor.needs_normals() && cloud.normals.is_none() {
        let pb = spinner("normals");
        let t = Instant::now();
        let idx = NeighborIndex::from_cloud(&cloud)?;
        let p = NormalParams {
            fill: NormalFill::Open3dCompat,
            ..Default::default()
        };
        estimate_normals_in_place(&mut cloud, &idx, &p).with_context(ctx)?;
        pb.finish_and_clear();
        writeln!(
            so,
            "normals   {:>10} points  {:>8.3} s  Hybrid(0.015 m, 30)",
            cloud.len(),
            t.elapsed().as_secs_f64()
        )?;
        index = Some(idx);
    }

    // Segments: the cloud's property, else the default segmentation.
    let field_ids = cloud
        .fields
        .iter()
        .find(|f| f.name == "segment" || f.name == "instance")
        .map(|f| f.values.iter().map(|&v| v as i64).collect::<Vec<_>>());
    let (segments, source): (Vec<(i64, Vec<usize>)>, &str) = match (&cloud.instances, field_ids) {
        (Some(ids), _) if !args.resegment => (
            groups_of(ids.iter().map(|&v| i64::from(v))),
            "instance property",
        ),
        (None, Some(ids)) if !args.resegment => (groups_of(ids.into_iter()), "segment property"),
        _ => {
            let pb = spinner("segmenting");
            let t = Instant::now();
            let idx = match index.take() {
                Some(i) => i,
                None => NeighborIndex::from_cloud(&cloud)?,
            };
            let r = segment::region_growing_rgb(&cloud, &idx, &RegionGrowingRgbParams::default())
                .with_context(ctx)?;
            pb.finish_and_clear();
            writeln!(
                so,
                "segment   {:>10} segments {:>7.3} s  PCL RegionGrowingRGB defaults",
                r.segmentation.num_segments(),
                t.elapsed().as_secs_f64()
            )?;
            (
                groups_of(r.segmentation.labels.iter().map(|&v| i64::from(v))),
                "region growing",
            )
        }
    };
    // VFH needs 2 points and ESF 3 non-collinear ones: segments under 3 points are skipped.
    let n_all = segments.len();
    let segments: Vec<(i64, Vec<usize>)> = segments
        .into_iter()
        .filter(|(_, r)| r.len() >= MIN_SEGMENT)
        .collect();
    let n_small = n_all - segments.len();
    if segments.is_empty() {
        bail!(
            "{}: no segments (every point unassigned in the {source})",
            args.input.display()
        );
    }
    let params = DescribeParams {
        descriptor: args.descriptor,
        fpfh_radius: args.fpfh_radius,
        aggregation: if args.pooled {
            SegmentAggregation::Pooled { log_count: false }
        } else {
            SegmentAggregation::KeypointSamples
        },
        esf: pomona::features::EsfParams {
            seed: args.seed,
            ..Default::default()
        },
        ..Default::default()
    };
    let pb = spinner("describing");
    let t = Instant::now();
    let lists: Vec<Vec<usize>> = segments.iter().map(|(_, r)| r.clone()).collect();
    let feats = describe_segments(&cloud, &lists, &params).with_context(ctx)?;
    pb.finish_and_clear();
    let describe_s = t.elapsed().as_secs_f64();

    // Majority label per segment (ties to the lowest class id), −1 when unlabelled.
    let label_of = |rows: &[usize]| -> i32 {
        let Some(labels) = &cloud.labels else {
            return -1;
        };
        let mut counts: BTreeMap<i32, usize> = BTreeMap::new();
        for &r in rows {
            if labels[r] >= 0 {
                *counts.entry(labels[r]).or_default() += 1;
            }
        }
        counts
            .iter()
            .fold(
                (-1, 0),
                |best, (&l, &c)| if c > best.1 { (l, c) } else { best },
            )
            .0
    };
    let with_keypoint = args.descriptor.is_local() && !args.pooled;
    let dim = params.dim();
    let mut n_rows = 0usize;
    let mut n_fallback = 0usize;
    pomona::atomic::write_atomic(&args.output, |w| {
        let io = |e| pomona::Error::io(&args.output, e);
        let mut header = String::from("segment");
        if with_keypoint {
            header.push_str(",keypoint");
        }
        header.push_str(",label");
        for k in 0..dim {
            header.push_str(&format!(",f{k}"));
        }
        writeln!(w, "{header}").map_err(io)?;
        let mut line = String::new();
        for ((id, rows), f) in segments.iter().zip(&feats) {
            let label = label_of(rows);
            n_fallback += usize::from(f.keypoint_fallback);
            for (k, row) in f.rows.iter().enumerate() {
                line.clear();
                line.push_str(&id.to_string());
                if with_keypoint {
                    line.push(',');
                    line.push_str(&f.keypoints[k].to_string());
                }
                line.push(',');
                line.push_str(&label.to_string());
                for v in row {
                    line.push(',');
                    line.push_str(&v.to_string());
                }
                writeln!(w, "{line}").map_err(io)?;
                n_rows += 1;
            }
        }
        Ok(())
    })?;
    writeln!(
        so,
        "describe  {:>10} segments {:>7.3} s  {} (from the {source}; {n_small} under {MIN_SEGMENT} points skipped; {n_fallback} with keypoint fallback)",
        feats.len(),
        describe_s,
        args.descriptor,
    )?;
    writeln!(
        so,
        "write     {:>10} rows     {:>7} d  {}",
        n_rows,
        dim,
        args.output.display()
    )?;
    Ok(())
}
