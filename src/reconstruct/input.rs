//! The input stage of the reconstruction paths: a folder of photographs (sorted by the number in
//! their names), the camera described by a `synth turntable` `turntable.json`, and OpenCV
//! FileStorage XML files of 3×4 projection matrices (`viff.xml` of the voxel-carving data sets).

use crate::error::{Error, Result};
use crate::reconstruct::visual_hull::Projection;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// An 8-bit RGB image, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    /// Where it came from.
    pub path: PathBuf,
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// `width × height × 3` bytes.
    pub data: Vec<u8>,
}

fn number_key(name: &str) -> (u64, String) {
    let digits: String = name
        .chars()
        .rev()
        .skip_while(|c| !c.is_ascii_digit())
        .take_while(|c| c.is_ascii_digit())
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    (digits.parse().unwrap_or(u64::MAX), name.to_string())
}

/// The PNG and JPEG files of `dir` (or of `dir/images` when `dir` holds none), ordered by the
/// last number in their names (`image_2` before `image_10`).
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>> {
    let scan = |d: &Path| -> Result<Vec<PathBuf>> {
        let rd = std::fs::read_dir(d).map_err(|e| Error::io(d, e))?;
        let mut v: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                    matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg")
                })
            })
            .collect();
        v.sort_by_key(|p| number_key(p.file_stem().and_then(|s| s.to_str()).unwrap_or("")));
        Ok(v)
    };
    let mut v = scan(dir)?;
    if v.is_empty() && dir.join("images").is_dir() {
        v = scan(&dir.join("images"))?;
    }
    if v.is_empty() {
        return Err(Error::InvalidInput(format!(
            "{}: no PNG or JPEG images",
            dir.display()
        )));
    }
    Ok(v)
}

/// Decodes the images in parallel; all must have the same size.
pub fn read_images(paths: &[PathBuf]) -> Result<Vec<RgbImage>> {
    let imgs: Vec<RgbImage> = paths
        .par_iter()
        .map(|p| {
            let img = image::open(p)
                .map_err(|e| Error::io(p, std::io::Error::other(e)))?
                .to_rgb8();
            Ok(RgbImage {
                path: p.clone(),
                width: img.width() as usize,
                height: img.height() as usize,
                data: img.into_raw(),
            })
        })
        .collect::<Result<_>>()?;
    if let Some(f) = imgs.first()
        && let Some(bad) = imgs
            .iter()
            .find(|i| i.width != f.width || i.height != f.height)
    {
        return Err(Error::InvalidInput(format!(
            "{}: {}×{} but {} is {}×{}",
            bad.path.display(),
            bad.width,
            bad.height,
            f.path.display(),
            f.width,
            f.height
        )));
    }
    Ok(imgs)
}

/// The RGB camera of a `synth turntable` scan.
#[derive(Debug, Clone, PartialEq)]
pub struct TurntableCamera {
    /// Focal length, pixels (fx).
    pub focal_px: f64,
    /// Principal point.
    pub cx: f64,
    /// Principal point.
    pub cy: f64,
    /// Camera centre to axis, metres.
    pub distance: f64,
    /// Degrees per view.
    pub step_deg: f64,
    /// Per frame P = K·[R | t] (object frame → pixels).
    pub projections: Vec<Projection>,
    /// The true volume recorded by the generator, m³.
    pub true_volume: Option<f64>,
}

/// Reads the RGB camera of a `turntable.json`.
pub fn read_turntable_camera(path: &Path) -> Result<TurntableCamera> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let bad = |what: &str| Error::Malformed {
        path: path.to_path_buf(),
        format: "JSON",
        detail: format!("turntable.json: {what}"),
    };
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| bad(&format!("not JSON ({e})")))?;
    let num = |x: &serde_json::Value, what: &str| x.as_f64().ok_or_else(|| bad(what));
    let cam = &v["rgb"]["camera"];
    let k = &cam["intrinsics"];
    let (fx, fy, cx, cy) = (
        num(&k["fx"], "rgb.camera.intrinsics.fx")?,
        num(&k["fy"], "rgb.camera.intrinsics.fy")?,
        num(&k["cx"], "rgb.camera.intrinsics.cx")?,
        num(&k["cy"], "rgb.camera.intrinsics.cy")?,
    );
    let mut projections = Vec::new();
    for f in v["rgb"]["frames"]
        .as_array()
        .ok_or_else(|| bad("rgb.frames"))?
    {
        let t = &f["object_to_camera"];
        let mut rt = [[0.0; 4]; 3];
        for (r, row) in rt.iter_mut().enumerate() {
            for (c, x) in row.iter_mut().enumerate() {
                *x = num(&t[r][c], "object_to_camera")?;
            }
        }
        let kk = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]];
        let p: Projection = std::array::from_fn(|r| {
            std::array::from_fn(|c| (0..3).map(|i| kk[r][i] * rt[i][c]).sum())
        });
        projections.push(p);
    }
    Ok(TurntableCamera {
        focal_px: fx,
        cx,
        cy,
        distance: num(&cam["distance_to_axis_m"], "rgb.camera.distance_to_axis_m")?,
        step_deg: num(&v["step_deg"], "step_deg")?,
        projections,
        true_volume: v["true_volume_m3"].as_f64(),
    })
}

/// Parses the 3×4 matrices of an OpenCV FileStorage XML (`<name type_id="opencv-matrix">` with
/// `<rows>3</rows><cols>4</cols>…<data>…</data>`), in file order.
pub fn parse_opencv_matrices(text: &str, path: &Path) -> Result<Vec<Projection>> {
    let bad = |d: String| Error::Malformed {
        path: path.to_path_buf(),
        format: "OpenCV XML",
        detail: d,
    };
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find("type_id=\"opencv-matrix\"") {
        rest = &rest[i + 1..];
        let field = |tag: &str, s: &str| -> Option<String> {
            let open = format!("<{tag}>");
            let close = format!("</{tag}>");
            let a = s.find(&open)? + open.len();
            let b = s[a..].find(&close)? + a;
            Some(s[a..b].trim().to_string())
        };
        let n = out.len();
        let rows = field("rows", rest).ok_or_else(|| bad(format!("matrix {n}: no <rows>")))?;
        let cols = field("cols", rest).ok_or_else(|| bad(format!("matrix {n}: no <cols>")))?;
        if rows != "3" || cols != "4" {
            return Err(bad(format!("matrix {n} is {rows}×{cols}, not 3×4")));
        }
        let data = field("data", rest).ok_or_else(|| bad(format!("matrix {n}: no <data>")))?;
        let vals: Vec<f64> = data
            .split_whitespace()
            .map(|t| t.parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| bad(format!("matrix {n}: {e}")))?;
        if vals.len() != 12 || vals.iter().any(|v| !v.is_finite()) {
            return Err(bad(format!(
                "matrix {n}: {} finite values, not 12",
                vals.len()
            )));
        }
        out.push(std::array::from_fn(|r| {
            std::array::from_fn(|c| vals[4 * r + c])
        }));
    }
    if out.is_empty() {
        return Err(bad("no opencv-matrix".into()));
    }
    Ok(out)
}

/// Reads [`parse_opencv_matrices`] from a file.
pub fn read_opencv_matrices(path: &Path) -> Result<Vec<Projection>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_opencv_matrices(&text, path)
}
