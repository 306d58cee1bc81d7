//! GED and codebook benchmark (DESIGN §4: embedding and clustering of ~1,100 key-frame graphs in
//! seconds; the paper took about two hours). The graphs are synthetic key-frame graphs of realistic
//! shape, made with SplitMix64: a skeleton of rigid parts whose active joints are deformed bands
//! (5–49 nodes), repeating in cycles like periodic motions, with occasional one-joint noise.
//!
//! Before the timings it prints the cache figures (distinct graphs, hit rate, exact/bipartite split)
//! and the quality figures of DESIGN §2.9 (bipartite/exact on small graphs, refined/bipartite on
//! 16–40-node graphs). Run: `cargo bench --bench ged`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use strainmatch::codebook::{Codebook, TrainingSequence};
use strainmatch::config::{CodebookSettings, GedSettings};
use strainmatch::graph::KeyFrameGraph;
use strainmatch::graph::ged::{CostModel, Ged, Refine, bipartite_edit_path, bipartite_ged, exact_ged};
use strainmatch::rng::SplitMix64;
use strainmatch::synth::skeleton_key_frame_graph;

/// `count` sequences of `key_frames` key frames each: a cycle of 3–8 joint activations per sequence.
fn sequences(seed: u64, count: usize, key_frames: usize) -> Vec<TrainingSequence> {
    let mut rng = SplitMix64::new(seed);
    (0..count)
        .map(|s| {
            let parts = 4 + rng.below(22) as usize;
            let parent: Vec<usize> = (1..parts).map(|i| rng.below(i as u64) as usize).collect();
            let p_on = rng.uniform(0.25, 0.9);
            let cycle: Vec<Vec<bool>> =
                (0..3 + rng.below(6)).map(|_| parent.iter().map(|_| rng.next_f64() < p_on).collect()).collect();
            let graphs = (0..key_frames)
                .map(|k| {
                    let mut active = cycle[k % cycle.len()].clone();
                    if rng.next_f64() < 0.15 {
                        let j = rng.below(active.len() as u64) as usize;
                        active[j] = !active[j];
                    }
                    skeleton_key_frame_graph(&parent, &active)
                })
                .collect();
            TrainingSequence {
                name: format!("synthetic-{s}"),
                frames: (0..key_frames as u64).map(|k| 4 * k).collect(),
                times: (0..key_frames).map(|k| k as f64 / 8.0).collect(),
                graphs,
            }
        })
        .collect()
}

fn report(training: &[TrainingSequence], ged: &GedSettings, cb: &CodebookSettings) {
    let sizes: Vec<usize> = training.iter().flat_map(|s| s.graphs.iter().map(|g| g.node_count())).collect();
    let book = Codebook::train(training, ged, cb).expect("train");
    let s = &book.training;
    eprintln!(
        "codebook ({} refine={} normalize={}): {} graphs ({}-{} nodes), {} distinct, {} pairs computed \
         ({} exact, {} bipartite), cache hit rate {:.4}, PCA r = {} of {} dims, K = {}",
        ged.method,
        ged.refine,
        ged.normalize,
        s.graphs,
        sizes.iter().min().unwrap_or(&0),
        sizes.iter().max().unwrap_or(&0),
        s.distinct_graphs,
        s.cache.computed_pairs,
        s.cache.exact_pairs,
        s.cache.bipartite_pairs,
        s.cache.hit_rate(),
        book.pca.components(),
        book.pca.dims(),
        book.k()
    );
}

fn quality() {
    let cost = CostModel::default();
    let training = sequences(99, 200, 6);
    let graphs: Vec<&KeyFrameGraph> = training.iter().flat_map(|s| s.graphs.iter()).collect();
    let small: Vec<&KeyFrameGraph> = graphs.iter().copied().filter(|g| g.node_count() <= 9).collect();
    let (mut sum, mut max, mut n) = (0.0, 1.0f64, 0);
    for pair in small.windows(2).take(300) {
        let exact = exact_ged(pair[0], pair[1], &cost);
        if exact > 0.0 {
            let r = bipartite_ged(pair[0], pair[1], &cost) / exact;
            sum += r;
            max = max.max(r);
            n += 1;
        }
    }
    eprintln!("bipartite/exact on {n} pairs of <= 9 nodes: mean {:.3}, max {:.3}", sum / n as f64, max);
    let medium: Vec<&KeyFrameGraph> = graphs.iter().copied().filter(|g| (16..=40).contains(&g.node_count())).collect();
    let (mut bp, mut ipfp, mut swap, mut m) = (0.0, 0.0, 0.0, 0);
    for pair in medium.windows(2).take(200) {
        bp += bipartite_ged(pair[0], pair[1], &cost);
        ipfp += bipartite_edit_path(pair[0], pair[1], &cost, Refine::Ipfp).cost;
        swap += bipartite_edit_path(pair[0], pair[1], &cost, Refine::Swap).cost;
        m += 1;
    }
    eprintln!(
        "16-40 nodes, {m} pairs: mean path cost bipartite {:.2}, ipfp {:.2} ({:.3} of bipartite), swap {:.2} ({:.3})",
        bp / m as f64,
        ipfp / m as f64,
        ipfp / bp,
        swap / m as f64,
        swap / bp
    );
}

fn bench(c: &mut Criterion) {
    let training = sequences(2014, 40, 28);
    let ged = GedSettings::default();
    let cb = CodebookSettings::default();
    quality();
    for refine in ["none", "ipfp", "swap"] {
        report(&training, &GedSettings { refine: refine.parse().unwrap(), ..ged.clone() }, &cb);
    }
    report(&training, &GedSettings { normalize: strainmatch::config::GedNormalize::Size, ..ged.clone() }, &cb);

    let mut group = c.benchmark_group("codebook");
    group.sample_size(10);
    for refine in ["none", "ipfp", "swap"] {
        let g = GedSettings { refine: refine.parse().unwrap(), ..ged.clone() };
        group.bench_function(format!("train_1120_graphs_refine_{refine}"), |b| {
            b.iter(|| Codebook::train(black_box(&training), &g, &cb).expect("train"))
        });
    }
    group.finish();

    let graphs: Vec<&KeyFrameGraph> = training.iter().flat_map(|s| s.graphs.iter()).collect();
    let pick = |lo: usize, hi: usize| -> Vec<&KeyFrameGraph> {
        graphs.iter().copied().filter(|g| (lo..=hi).contains(&g.node_count())).take(2).collect()
    };
    let (small, medium) = (pick(7, 8), pick(25, 35));
    let mut group = c.benchmark_group("pair");
    let cost = CostModel::default();
    if small.len() == 2 {
        group.bench_function("exact_7_8_nodes", |b| b.iter(|| exact_ged(small[0], small[1], &cost)));
    }
    if medium.len() == 2 {
        group.bench_function("bipartite_25_35_nodes", |b| b.iter(|| bipartite_ged(medium[0], medium[1], &cost)));
        for refine in [Refine::Ipfp, Refine::Swap] {
            group.bench_function(format!("{refine:?}_25_35_nodes"), |b| {
                b.iter(|| bipartite_edit_path(medium[0], medium[1], &cost, refine).cost)
            });
        }
        let auto = Ged::new(&ged).expect("ged");
        group.bench_function("configured_distance_25_35_nodes", |b| b.iter(|| auto.distance(medium[0], medium[1])));
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
