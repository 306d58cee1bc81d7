//! Criterion benches of issue 10: the cost of a frame's strain signature next to the strain kernel on the
//! same mesh (target: the signature ≤ 10 % of the kernel), and one live frame of the per-frame matcher
//! against 1,000 references of 300 frames (target: ≤ 2 ms on one core).
//!
//! Run: `RAYON_NUM_THREADS=1 taskset -c 0 cargo bench --bench signature`.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use strainmatch::align::frame_match::FrameMatcher;
use strainmatch::config::{SignatureSettings, StrainSettings};
use strainmatch::mesh::Topology;
use strainmatch::signature::SignatureStage;
use strainmatch::strain::StrainKernel;
use strainmatch::synth::{MotionKind, MotionParams, generate};

fn signature_vs_kernel(c: &mut Criterion) {
    // A bending cylinder of 128 × 129 vertices: 32,512 triangles.
    let seq =
        generate(MotionKind::BendMiddle, &MotionParams { around: 128, rings: 129, frames: 8, ..Default::default() });
    let topology = Topology::new(seq.frames[0].len(), seq.faces.clone()).expect("a valid mesh");
    let n = topology.triangle_count();
    let strain_settings = StrainSettings::default();
    let mut kernel = StrainKernel::new(&topology, &strain_settings);
    let (mut strain, mut areas) = (vec![0.0; n], vec![0.0; n]);
    kernel.push(&seq.frames[0], &mut strain, &mut areas);
    kernel.push(&seq.frames[1], &mut strain, &mut areas);
    let mut g = c.benchmark_group("signature");
    let mut k = 0;
    g.bench_function(format!("strain_kernel_{n}_triangles"), |b| {
        b.iter(|| {
            k = (k + 1) % seq.frames.len();
            black_box(kernel.push(&seq.frames[k], &mut strain, &mut areas))
        })
    });
    let settings = SignatureSettings::default();
    let mut stage = SignatureStage::new(&topology, &settings, &strain_settings);
    g.bench_function(format!("signature_{n}_triangles"), |b| {
        b.iter(|| black_box(stage.push(&seq.frames[1], &strain, &areas)))
    });
    let running = SignatureSettings { speed: strainmatch::config::SignatureSpeed::Running, ..Default::default() };
    let mut stage = SignatureStage::new(&topology, &running, &strain_settings);
    g.bench_function(format!("signature_running_{n}_triangles"), |b| {
        b.iter(|| black_box(stage.push(&seq.frames[1], &strain, &areas)))
    });
    g.finish();
}

fn live_frame(c: &mut Criterion) {
    let (references, stream) = strainmatch::synth::random_signature_library(7, 1000, 300, 24, 256);
    let mut matcher = FrameMatcher::new(Arc::new(references), 0.97, 1, 3);
    for (f, s) in stream.iter().enumerate().take(64) {
        matcher.push(f as u64, 0.0, s);
    }
    let mut t = 64u64;
    c.bench_function("live_frame_1000_refs_300_frames", |b| {
        b.iter(|| {
            t += 1;
            black_box(matcher.push(t, 0.0, &stream[(t % 256) as usize]))
        })
    });
}

criterion_group!(benches, signature_vs_kernel, live_frame);
criterion_main!(benches);
