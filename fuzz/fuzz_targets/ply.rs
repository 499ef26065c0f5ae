//! PLY reader: arbitrary bytes must give a cloud or a typed error, never a panic, hang or OOM.
#![no_main]
use libfuzzer_sys::fuzz_target;
use pomona::io::{ReadOptions, ply};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.ply");
    let _ = ply::read_cloud(path, data, &ReadOptions::default());
    let _ = ply::read_mesh(path, data);
});
