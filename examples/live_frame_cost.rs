//! CPU cost of the per-frame signature matcher (issue 10), for `perf stat` on a shared machine, where
//! criterion's wall-clock figures are inflated by other load: `FRAMES` live frames (argument 1, default
//! 0) against 1,000 references of 300 frames of 24 bins. Run it with 0 and with N frames under
//! `perf stat -e task-clock` and divide the difference by N:
//!
//! ```text
//! cargo build --release --example live_frame_cost
//! perf stat -e task-clock taskset -c 0 target/release/examples/live_frame_cost 0
//! perf stat -e task-clock taskset -c 0 target/release/examples/live_frame_cost 2000
//! ```

use std::sync::Arc;

use strainmatch::align::frame_match::FrameMatcher;

fn main() {
    let frames: u64 = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(0);
    let (references, stream) = strainmatch::synth::random_signature_library(7, 1000, 300, 24, 256);
    let mut matcher = FrameMatcher::new(Arc::new(references), 0.97, 1, 3);
    let mut events = 0usize;
    for t in 0..frames {
        events += matcher.push(t, 0.0, &stream[(t % 256) as usize]).is_some() as usize;
    }
    println!("{frames} frames, {events} match events");
}
