//! XYZ/TXT reader: bytes → cloud or typed error.
#![no_main]
use libfuzzer_sys::fuzz_target;
use pomona::io::{ReadOptions, xyz};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = xyz::read_cloud(Path::new("fuzz.xyz"), data, &ReadOptions::default());
});
