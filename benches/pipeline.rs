//! Strain, labels and segmentation on a 50,000-triangle mesh, in triangle-frames per second
//! (`cargo bench --bench pipeline`). The mesh is the bend-two cylinder at 100 × 251 vertices, 24 frames,
//! cycled, with vertex noise of 0.05 % of the diagonal (and once without); frames are in memory, so parsing
//! is excluded (the CLI benchmark in the README includes it).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use strainmatch::config::Config;
use strainmatch::labels::Labeler;
use strainmatch::mesh::{Frame, Topology};
use strainmatch::segment::Segmenter;
use strainmatch::strain::{StrainKernel, StrainStage};
use strainmatch::synth::{MotionKind, MotionParams, generate};

fn synthetic_frames(noise: f64) -> (Topology, Vec<Frame>) {
    let params = MotionParams { around: 100, rings: 251, frames: 24, noise, ..Default::default() };
    let seq = generate(MotionKind::BendTwo, &params);
    let topo = Topology::new(seq.frames[0].len(), seq.faces.clone()).unwrap();
    let frames = seq
        .frames
        .into_iter()
        .enumerate()
        .map(|(i, positions)| Frame {
            index: i as u64,
            time: i as f64 / 30.0,
            positions,
            faces: None,
            origin: String::new(),
        })
        .collect();
    (topo, frames)
}

fn bench(c: &mut Criterion) {
    let (topo, frames) = synthetic_frames(0.0005);
    let n = topo.triangle_count();
    assert_eq!(n, 50_000);
    let config = Config::default();
    let mut g = c.benchmark_group("50k_triangles");
    g.throughput(Throughput::Elements(n as u64));

    let mut kernel = StrainKernel::new(&topo, &config.strain);
    let (mut strain, mut areas) = (vec![0.0; n], vec![0.0; n]);
    let mut i = 0;
    g.bench_function("strain_kernel", |b| {
        b.iter(|| {
            i = (i + 1) % frames.len();
            kernel.push(&frames[i].positions, &mut strain, &mut areas)
        })
    });

    let mut stage = StrainStage::new(&topo, &config.strain);
    let mut labeler = Labeler::new(&topo, &config.labels).unwrap();
    let mut segmenter = Segmenter::new(&topo, &config.segments);
    let mut index = 0u64;
    g.bench_function("strain_labels_segments", |b| {
        b.iter(|| {
            let mut s = stage.push(&frames[index as usize % frames.len()]);
            s.index = index;
            index += 1;
            let l = labeler.push(s);
            segmenter.push(&l).len()
        })
    });

    // The same without vertex noise: no speck segments, the segmenter's bookkeeping is light.
    let (topo, clean) = synthetic_frames(0.0);
    let mut stage = StrainStage::new(&topo, &config.strain);
    let mut labeler = Labeler::new(&topo, &config.labels).unwrap();
    let mut segmenter = Segmenter::new(&topo, &config.segments);
    let mut index = 0u64;
    g.bench_function("strain_labels_segments_noiseless", |b| {
        b.iter(|| {
            let mut s = stage.push(&clean[index as usize % clean.len()]);
            s.index = index;
            index += 1;
            let l = labeler.push(s);
            segmenter.push(&l).len()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
