//! Model-file reader: arbitrary bytes (seeded with small trained models) → model or typed error,
//! never a panic, hang or out-of-memory.
#![no_main]
use libfuzzer_sys::fuzz_target;
use pomona::pipeline::model::Model;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = Model::from_json(Path::new("fuzz.json"), data);
});
