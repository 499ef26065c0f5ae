//! OBJ and STL mesh readers: bytes → mesh or typed error.
#![no_main]
use libfuzzer_sys::fuzz_target;
use pomona::io::{obj, stl};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = obj::read_mesh(Path::new("fuzz.obj"), data);
    let _ = stl::read_mesh(Path::new("fuzz.stl"), data);
});
