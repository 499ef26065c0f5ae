//! Writing a generated scene to a directory: `scene.ply` (binary PLY with `label`, `instance` and
//! `pixel`), `scene.json` (the ground-truth sidecar), `camera.png` and `classes.png`. Every file
//! is written atomically; this is the only place in `synth` that touches the file system, apart
//! from the dataset writer that calls it.

use super::image::{camera_rgb, classes_rgb, encode_png};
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

/// Writes `scene` into `dir` (created if needed).
pub fn write_scene(dir: &Path, scene: &OrchardScene) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    crate::io::write_cloud(&dir.join(SCENE_PLY), &scene.cloud)?;
    write_json(&dir.join(SCENE_JSON), &scene.truth)?;
    let (w, h) = (scene.frame.width, scene.frame.height);
    write_bytes_atomic(
        &dir.join(CAMERA_PNG),
        &encode_png(&camera_rgb(&scene.frame), w, h)?,
    )?;
    write_bytes_atomic(
        &dir.join(CLASSES_PNG),
        &encode_png(&classes_rgb(&scene.frame), w, h)?,
    )?;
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
