//! Writing a generated scene to a directory: `scene.ply` (binary PLY with `label`, `instance` and
//! `pixel`), `scene.json` (the ground-truth sidecar), `camera.png` and `classes.png`. Every file
//! is written atomically; this is the only place in `synth` that touches the file system, apart
//! from the dataset writer that calls it.

use super::image::{camera_rgb, classes_rgb, downsample, encode_png};
use super::orchard::OrchardScene;
use crate::atomic::{write_atomic, write_bytes_atomic};
use crate::error::{Error, Result};
use std::io::Write;
use std::path::Path;

/// File names inside a scene directory.
pub const SCENE_PLY: &str = "scene.ply";
/// Sidecar name.
pub const SCENE_JSON: &str = "scene.json";
/// Colour-camera picture name.
pub const CAMERA_PNG: &str = "camera.png";
/// Ground-truth class picture name.
pub const CLASSES_PNG: &str = "classes.png";

/// Writes `scene` into `dir` (created if needed), pictures at full resolution.
pub fn write_scene(dir: &Path, scene: &OrchardScene) -> Result<()> {
    write_scene_with(dir, scene, 1)
}

/// Writes `scene` into `dir`, with pictures shrunk by the integer factor `picture_scale`
/// (1 = full sensor resolution; small shipped datasets use 2).
pub fn write_scene_with(dir: &Path, scene: &OrchardScene, picture_scale: usize) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    crate::io::write_cloud(&dir.join(SCENE_PLY), &scene.cloud)?;
    write_json(&dir.join(SCENE_JSON), &scene.truth)?;
    let (w, h) = (scene.frame.width, scene.frame.height);
    let k = picture_scale.max(1);
    let (cam, cw, ch) = downsample(&camera_rgb(&scene.frame), w, h, k, true);
    write_bytes_atomic(&dir.join(CAMERA_PNG), &encode_png(&cam, cw, ch)?)?;
    let (cls, cw, ch) = downsample(&classes_rgb(&scene.frame), w, h, k, false);
    write_bytes_atomic(&dir.join(CLASSES_PNG), &encode_png(&cls, cw, ch)?)?;
    Ok(())
}

/// Writes a serialisable value as pretty JSON with a trailing newline, atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    write_atomic(path, |w| {
        serde_json::to_writer_pretty(&mut *w, value)
            .map_err(|e| Error::io(path, std::io::Error::other(e)))?;
        w.write_all(b"\n").map_err(|e| Error::io(path, e))
    })
}
