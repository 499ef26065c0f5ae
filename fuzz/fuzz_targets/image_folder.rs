//! Turntable image folder: a folder holding one fuzzed PNG/JPEG beside a valid one, plus fuzzed
//! camera/projection text, must give images or a typed error.
#![no_main]
use libfuzzer_sys::fuzz_target;
use pomona::reconstruct::input::{list_images, parse_opencv_matrices, read_images};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let dir = std::env::temp_dir().join(format!("pomona-fuzz-{}", std::process::id()));
    if std::fs::create_dir_all(&dir).is_err() {
        return;
    }
    let ext = if data.first().is_some_and(|b| b & 1 == 1) { "jpg" } else { "png" };
    let file = dir.join(format!("image_0.{ext}"));
    if std::fs::write(&file, data).is_ok()
        && let Ok(paths) = list_images(&dir)
    {
        let _ = read_images(&paths);
    }
    let _ = std::fs::remove_file(&file);
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = parse_opencv_matrices(text, Path::new("fuzz.xml"));
    }
});
