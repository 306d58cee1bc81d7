//! Fuzz target: the BVH parser (and posing a parsed file) must never panic or hang.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(bvh) = strainmatch::motion::bvh::parse_bvh(&String::from_utf8_lossy(data), "fuzz.bvh") {
        let _ = bvh.pose(0);
    }
});
