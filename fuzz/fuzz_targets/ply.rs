//! Fuzz target: the PLY reader must return `Ok` or a typed error on any bytes, never panic or hang.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = strainmatch::io::parse_ply(data, "fuzz.ply");
});
