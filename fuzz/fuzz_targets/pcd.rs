//! PCD reader (ascii, binary, binary_compressed/LZF): bytes → cloud or typed error.
#![no_main]
use libfuzzer_sys::fuzz_target;
use pomona::io::{NanPolicy, ReadOptions, pcd};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.pcd");
    let _ = pcd::read_cloud(path, data, &ReadOptions::default());
    let keep = ReadOptions {
        nan: NanPolicy::Keep,
        ..ReadOptions::default()
    };
    let _ = pcd::read_cloud(path, data, &keep);
});
