//! Criterion benches of `strainmatch::align` on seeded inputs: one live key frame against 1,000
//! references of 200 labels (window 64, and window 0), and a batch Smith-Waterman with traceback.
//!
//! Run: `RAYON_NUM_THREADS=1 taskset -c 0 cargo bench --bench align` (the live matcher uses one thread).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use strainmatch::align::{
    Affinity, EmbeddingScoring, LiveMatcher, LiveReference, Normalisation, Scoring, Symbol, align_symbols,
    similarity_matrix, smith_waterman_score,
};
use strainmatch::rng::SplitMix64;

const K: usize = 6;

fn label_scoring(rng: &mut SplitMix64) -> Scoring {
    let centres: Vec<Vec<f64>> = (0..K).map(|_| (0..4).map(|_| rng.normal()).collect()).collect();
    Scoring::Labels(Affinity::from_centres(&centres).expect("finite centres"))
}

fn labels(rng: &mut SplitMix64, n: usize) -> Vec<Symbol> {
    (0..n).map(|_| Symbol::Label(rng.below(K as u64) as u32)).collect()
}

fn references(rng: &mut SplitMix64, count: usize, len: usize) -> Vec<LiveReference> {
    (0..count).map(|r| LiveReference { name: format!("ref{r}"), symbols: labels(rng, len) }).collect()
}

fn live_key_frame(c: &mut Criterion) {
    let mut rng = SplitMix64::new(42);
    let scoring = label_scoring(&mut rng);
    let refs = references(&mut rng, 1000, 200);
    let stream = labels(&mut rng, 4096);
    for window in [64usize, 0] {
        let mut matcher = LiveMatcher::new(refs.clone(), scoring.clone(), window, 3).expect("valid references");
        for s in &stream[..64] {
            matcher.push(s.clone()).expect("valid symbol");
        }
        let mut t = 64;
        c.bench_function(&format!("live key frame, 1000 refs x 200 labels, window {window}"), |b| {
            b.iter(|| {
                t = (t + 1) % stream.len();
                black_box(matcher.push(stream[t].clone()).expect("valid symbol"))
            })
        });
    }

    // Baseline for the ratio: a plain score-only Smith-Waterman of the 64-label window against each
    // reference, one after the other (what the kernel computes, lane by lane).
    let window: Vec<Symbol> = stream[..64].to_vec();
    let gap = scoring.gap();
    c.bench_function("baseline: scalar smith_waterman_score, 64 x 200 labels x 1000 refs", |b| {
        b.iter(|| {
            refs.iter()
                .map(|r| smith_waterman_score(64, 200, |i, j| scoring.score(&window[i], &r.symbols[j]), gap))
                .fold(0.0, f64::max)
        })
    });

    // Embeddings (dimension 8) take the generic path: same sizes, fewer references.
    let centres: Vec<Vec<f64>> = (0..K).map(|_| (0..8).map(|_| rng.normal()).collect()).collect();
    let emb = Scoring::Embeddings(EmbeddingScoring::from_centres(&centres, 1.0 / 6.0).expect("finite"));
    let embed = |rng: &mut SplitMix64, n: usize| -> Vec<Symbol> {
        (0..n).map(|_| Symbol::Embedding((0..8).map(|_| rng.normal()).collect())).collect()
    };
    let refs: Vec<LiveReference> =
        (0..100).map(|r| LiveReference { name: format!("e{r}"), symbols: embed(&mut rng, 200) }).collect();
    let stream = embed(&mut rng, 256);
    let mut matcher = LiveMatcher::new(refs, emb, 64, 3).expect("valid references");
    for s in &stream[..64] {
        matcher.push(s.clone()).expect("valid symbol");
    }
    let mut t = 64;
    c.bench_function("live key frame, 100 refs x 200 embeddings (dim 8), window 64", |b| {
        b.iter(|| {
            t = (t + 1) % stream.len();
            black_box(matcher.push(stream[t].clone()).expect("valid symbol"))
        })
    });
}

fn batch(c: &mut Criterion) {
    let mut rng = SplitMix64::new(7);
    let scoring = label_scoring(&mut rng);
    let a = labels(&mut rng, 200);
    let b = labels(&mut rng, 200);
    c.bench_function("smith_waterman with traceback, 200 x 200 labels", |bench| {
        bench.iter(|| black_box(align_symbols(&a, &b, &scoring)))
    });
    let seqs: Vec<Vec<Symbol>> = (0..20).map(|_| labels(&mut rng, 100)).collect();
    let names: Vec<String> = (0..20).map(|i| format!("s{i}")).collect();
    c.bench_function("similarity_matrix, 20 sequences x 100 labels", |bench| {
        bench.iter(|| black_box(similarity_matrix(&seqs, &names, &scoring, Normalisation::Geometric).expect("valid")))
    });
}

criterion_group!(benches, live_key_frame, batch);
criterion_main!(benches);
