//! Fuzz target: the PC2 reader must return `Ok` or a typed error on any bytes, never panic or hang.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = strainmatch::io::pc2::parse_pc2(data, "fuzz.pc2");
});
