//! `pomona info FILE`: what a cloud or mesh file holds.
//!
//! Prints the format and body encoding, the point count (and faces for meshes), every
//! attribute with its storage type, bounds, organisation, colour statistics and the label
//! histogram. The file is read with NaN points and non-unit normals kept, so that `info`
//! describes a file rather than judging it (it reports how many of each there are).

use anyhow::Context;
use pomona::io::{self, NanPolicy, NormalPolicy, ReadOptions};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `pomona info`.
#[derive(clap::Args)]
pub struct Args {
    /// The file to describe (.ply, .pcd, .xyz, .txt, .csv, .obj, .stl).
    pub file: PathBuf,
}

fn fmt3(p: [f64; 3]) -> String {
    format!("({:.6}, {:.6}, {:.6})", p[0], p[1], p[2])
}

/// Runs `pomona info`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let opts = ReadOptions {
        nan: NanPolicy::Keep,
        normals: NormalPolicy::Keep,
    };
    let (cloud, src) = io::read_cloud_info(&args.file, &opts)?;
    let s = io::summarize(&cloud);
    let mut out = std::io::stdout().lock();
    let mut text = String::new();
    use std::fmt::Write as _;
    let _ = writeln!(text, "file:       {}", args.file.display());
    let _ = writeln!(text, "format:     {} ({})", src.format, src.encoding);
    if !src.elements.is_empty() {
        let e: Vec<String> = src
            .elements
            .iter()
            .map(|(n, c)| format!("{n} {c}"))
            .collect();
        let _ = writeln!(text, "elements:   {}", e.join(", "));
    }
    let _ = writeln!(text, "points:     {}", s.points);
    if let Some(f) = src.faces {
        let _ = writeln!(text, "faces:      {f}");
    }
    if s.non_finite > 0 {
        let _ = writeln!(text, "non-finite: {} points", s.non_finite);
    }
    let _ = writeln!(text, "fields:");
    for (name, kind) in &s.attributes {
        let _ = writeln!(text, "  {name:<24} {kind}");
    }
    match cloud.organization {
        Some(o) => {
            let _ = writeln!(text, "organised:  {} x {}", o.width, o.height);
        }
        None => {
            let _ = writeln!(text, "organised:  no");
        }
    }
    if let Some(v) = cloud.viewpoint {
        let _ = writeln!(text, "viewpoint:  {}", fmt3(v));
    }
    match s.bounds {
        Some((lo, hi)) => {
            let _ = writeln!(text, "bounds min: {}", fmt3(lo));
            let _ = writeln!(text, "bounds max: {}", fmt3(hi));
            let _ = writeln!(
                text,
                "extent:     {}",
                fmt3([hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]])
            );
        }
        None => {
            let _ = writeln!(text, "bounds:     none (no finite point)");
        }
    }
    if let Some(c) = s.colors {
        let _ = writeln!(
            text,
            "colours ({}):",
            if cloud.float_colors { "float" } else { "uchar" }
        );
        for (name, st) in ["red", "green", "blue"].iter().zip(c) {
            let _ = writeln!(
                text,
                "  {name:<6} mean {:.4}  min {:.4}  max {:.4}   (x255: mean {:.1}, min {:.0}, max {:.0})",
                st.mean,
                st.min,
                st.max,
                st.mean * 255.0,
                st.min * 255.0,
                st.max * 255.0
            );
        }
    }
    if let Some(n) = s.non_unit_normals
        && n > 0
    {
        let _ = writeln!(text, "normals:    {n} are not unit vectors");
    }
    if let Some(h) = &s.labels {
        let _ = writeln!(text, "labels (id, Pomona class, count):");
        for (l, c) in h {
            let name = match pomona::Class::from_id(*l) {
                Some(class) => class.name().to_string(),
                None if *l < 0 => "unlabelled".to_string(),
                None => "-".to_string(),
            };
            let pct = 100.0 * *c as f64 / s.points.max(1) as f64;
            let _ = writeln!(text, "  {l:>6} {name:<10} {c:>10}  {pct:5.1}%");
        }
    }
    if let Some(k) = s.instances {
        let _ = writeln!(text, "instances:  {k} distinct ids");
    }
    out.write_all(text.as_bytes())
        .context("writing to stdout")?;
    Ok(())
}
