//! Fuzz target: the library (codebook JSON) loader must return a codebook or a typed error, never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = strainmatch::codebook::Codebook::from_json_str(&String::from_utf8_lossy(data));
});
