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

use strainmatch::align::frame_match::{FrameMatcher, SignatureReference};
use strainmatch::rng::SplitMix64;

fn unit(rng: &mut SplitMix64, bins: usize) -> Vec<f64> {
    let v: Vec<f64> = (0..bins).map(|_| rng.next_f64()).collect();
    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    v.iter().map(|x| x / norm).collect()
}

fn main() {
    let frames: u64 = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(0);
    let mut rng = SplitMix64::new(7);
    let bins = 24;
    let references: Vec<SignatureReference> = (0..1000)
        .map(|r| {
            let sigs: Vec<Vec<f64>> = (0..300).map(|_| unit(&mut rng, bins)).collect();
            SignatureReference::new(format!("ref{r}"), (0..300).collect(), &sigs, bins)
        })
        .collect();
    let stream: Vec<Vec<f64>> = (0..256).map(|_| unit(&mut rng, bins)).collect();
    let mut matcher = FrameMatcher::new(Arc::new(references), 0.97, 1, 3);
    let mut events = 0usize;
    for t in 0..frames {
        events += matcher.push(t, 0.0, &stream[(t % 256) as usize]).is_some() as usize;
    }
    println!("{frames} frames, {events} match events");
}
