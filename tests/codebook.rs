//! Codebook: k-means determinism and a closed-form clustering, PCA reconstruction and its grouped form
//! against the plain fit, exact JSON round trip, load errors, and that a graph identical to a training
//! graph gets that graph's label.

use strainmatch::codebook::kmeans::{kmeans, nearest};
use strainmatch::codebook::pca::{Components, Pca};
use strainmatch::codebook::{Codebook, CodebookError, TrainingSequence, train_pair};
use strainmatch::config::{CodebookSettings, GedSettings};
use strainmatch::graph::{KeyFrameGraph, NodeKind};
use strainmatch::rng::SplitMix64;
use strainmatch::synth::skeleton_key_frame_graph;

fn graph(kinds: &[NodeKind], edges: &[[u32; 2]]) -> KeyFrameGraph {
    KeyFrameGraph::from_kinds(kinds, edges)
}

fn sequences(seed: u64, count: usize, key_frames: usize) -> Vec<TrainingSequence> {
    let mut rng = SplitMix64::new(seed);
    (0..count)
        .map(|s| {
            let parts = 3 + rng.below(6) as usize;
            let parent: Vec<usize> = (1..parts).map(|i| rng.below(i as u64) as usize).collect();
            let cycle: Vec<Vec<bool>> =
                (0..3 + rng.below(3)).map(|_| parent.iter().map(|_| rng.next_f64() < 0.4).collect()).collect();
            let graphs: Vec<KeyFrameGraph> =
                (0..key_frames).map(|k| skeleton_key_frame_graph(&parent, &cycle[k % cycle.len()])).collect();
            TrainingSequence {
                name: format!("seq{s}"),
                frames: (0..key_frames as u64).map(|k| 3 * k).collect(),
                times: (0..key_frames).map(|k| k as f64 * 0.1).collect(),
                graphs,
            }
        })
        .collect()
}

fn settings() -> (GedSettings, CodebookSettings) {
    (GedSettings::default(), CodebookSettings { k: 4, ..CodebookSettings::default() })
}

#[test]
fn kmeans_is_deterministic_and_finds_separated_clusters() {
    let mut rng = SplitMix64::new(5);
    let centres = [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]];
    let mut points = Vec::new();
    let mut truth = Vec::new();
    for i in 0..90 {
        let c = centres[i % 3];
        points.push(vec![c[0] + rng.uniform(-1.0, 1.0), c[1] + rng.uniform(-1.0, 1.0)]);
        truth.push(i % 3);
    }
    let weights = vec![1.0; points.len()];
    let a = kmeans(&points, &weights, 3, 8, 42);
    let b = kmeans(&points, &weights, 3, 8, 42);
    assert_eq!(a, b, "same seed, same clustering");
    // The clustering is the ground truth up to a permutation of labels.
    for i in 0..points.len() {
        for j in 0..points.len() {
            assert_eq!(truth[i] == truth[j], a.assignment[i] == a.assignment[j], "points {i}, {j}");
        }
    }
    for (p, &l) in points.iter().zip(&a.assignment) {
        assert_eq!(nearest(&a.centres, p).0, l);
    }
    // Fewer distinct points than K: K shrinks to them.
    let few = vec![vec![1.0], vec![1.0], vec![2.0]];
    assert_eq!(kmeans(&few, &[1.0; 3], 6, 3, 1).centres.len(), 2);
}

fn random_rows(seed: u64, n: usize, m: usize) -> Vec<Vec<f64>> {
    let mut rng = SplitMix64::new(seed);
    (0..n).map(|_| (0..m).map(|_| rng.normal()).collect()).collect()
}

#[test]
fn pca_at_full_rank_reconstructs_the_embedding() {
    for (n, m) in [(12, 5), (5, 12), (1, 3), (7, 7)] {
        let rows = random_rows(n as u64 * 31 + m as u64, n, m);
        let pca = Pca::fit(&rows, Components::Count(usize::MAX)).expect("pca");
        for row in &rows {
            let back = pca.reconstruct(&pca.project(row));
            for (x, y) in row.iter().zip(&back) {
                assert!((x - y).abs() < 1e-9, "{n}x{m}: {x} vs {y}");
            }
        }
        let explained: f64 = pca.explained_variance.iter().sum();
        assert!((explained - pca.total_variance).abs() < 1e-9 * pca.total_variance.max(1.0));
    }
}

#[test]
fn pca_variance_choice_and_closed_form_line() {
    // Points on a line through (1, 2, 3) along (1, 1, 0)/√2: one component explains everything.
    let rows: Vec<Vec<f64>> = (0..6).map(|t| vec![1.0 + t as f64, 2.0 + t as f64, 3.0]).collect();
    let pca = Pca::fit(&rows, Components::Variance(0.95)).expect("pca");
    assert_eq!(pca.components(), 1);
    let h = std::f64::consts::FRAC_1_SQRT_2;
    for (a, e) in pca.basis[0].iter().zip([h, h, 0.0]) {
        assert!((a - e).abs() < 1e-12);
    }
    // Sample variance of t·√2 for t = 0..5 is 2 · 3.5.
    assert!((pca.explained_variance[0] - 7.0).abs() < 1e-9);
}

#[test]
fn grouped_pca_equals_plain_pca_on_the_expanded_matrix() {
    let distinct = random_rows(9, 6, 4);
    let weights = [1.0, 3.0, 2.0, 1.0, 1.0, 4.0];
    let column_group = [0, 1, 1, 2, 3, 3, 3, 0];
    let mut full = Vec::new();
    for (row, &w) in distinct.iter().zip(&weights) {
        for _ in 0..w as usize {
            full.push(column_group.iter().map(|&g| row[g]).collect::<Vec<f64>>());
        }
    }
    let grouped = Pca::fit_grouped(&distinct, &weights, &column_group, Components::Count(3)).expect("pca");
    let plain = Pca::fit(&full, Components::Count(3)).expect("pca");
    for (a, b) in grouped.explained_variance.iter().zip(&plain.explained_variance) {
        assert!((a - b).abs() < 1e-9, "{a} vs {b}");
    }
    for row in &full {
        let (ra, rb) = (grouped.reconstruct(&grouped.project(row)), plain.reconstruct(&plain.project(row)));
        for (x, y) in ra.iter().zip(&rb) {
            assert!((x - y).abs() < 1e-9);
        }
    }
}

#[test]
fn a_graph_identical_to_a_training_graph_gets_its_label() {
    let training = sequences(3, 6, 10);
    let (ged, cb) = settings();
    for prototypes in [0, 5] {
        let cb = CodebookSettings { prototypes, ..cb.clone() };
        let book = Codebook::train(&training, &ged, &cb).expect("train");
        assert!(book.k() >= 1 && book.k() <= 4);
        if prototypes > 0 {
            assert!(book.prototypes.len() <= prototypes);
        } else {
            assert_eq!(book.prototypes.len(), 60);
        }
        for (seq, reference) in training.iter().zip(&book.references) {
            assert_eq!(reference.labels.len(), seq.graphs.len());
            for (i, g) in seq.graphs.iter().enumerate() {
                let label = book.label(g);
                assert_eq!(label.label, reference.labels[i], "{} key frame {i}", seq.name);
                if prototypes == 0 {
                    assert_eq!(label.embedding, reference.embeddings[i], "{} key frame {i}", seq.name);
                }
            }
        }
        assert_eq!(book.d.len(), book.k());
        let mean: f64 = book.d.iter().flatten().sum::<f64>() / (book.k() * book.k()) as f64;
        assert!((book.d_bar - mean).abs() < 1e-12);
    }
}

#[test]
fn training_is_deterministic_and_json_round_trips_exactly() {
    let training = sequences(8, 5, 8);
    let (ged, cb) = settings();
    let a = Codebook::train(&training, &ged, &cb).expect("train");
    let b = Codebook::train(&training, &ged, &cb).expect("train");
    assert_eq!(a, b);
    let text = a.to_json_string();
    let back = Codebook::from_json_str(&text).expect("load");
    assert_eq!(back, a);
    assert_eq!(back.to_json_string(), text);
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("library.json");
    a.save(&path).expect("save");
    let loaded = Codebook::load(&path).expect("load");
    assert_eq!(loaded, a);
    let g = &training[2].graphs[3];
    assert_eq!(loaded.label(g), a.label(g));
    let pair = train_pair(&training[0], &training[1], &ged, &cb).expect("pair");
    assert_eq!(pair.references.len(), 2);
}

#[test]
fn loading_rejects_wrong_format_version_and_sizes() {
    let training = sequences(4, 3, 6);
    let (ged, cb) = settings();
    let text = Codebook::train(&training, &ged, &cb).expect("train").to_json_string();
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v["version"] = 3.into();
    match Codebook::from_json_str(&v.to_string()) {
        Err(CodebookError::Version { found: 3, supported: 2, .. }) => {}
        other => panic!("expected a version error, got {other:?}"),
    }
    // A version 1 file (no signatures) still loads, and refuses the per-frame matcher with a clear error.
    v["version"] = 1.into();
    v.as_object_mut().expect("object").remove("signature");
    let old = Codebook::from_json_str(&v.to_string()).expect("a version 1 file loads");
    assert!(old.signature.is_none() && old.references.iter().all(|r| r.signatures.is_empty()));
    let e = strainmatch::batch::frame_matcher(&old, &strainmatch::config::Config::default()).unwrap_err();
    assert!(e.to_string().contains("rebuild it"), "{e}");
    v["format"] = "something-else".into();
    assert!(matches!(Codebook::from_json_str(&v.to_string()), Err(CodebookError::Format { .. })));
    v["format"] = "strainmatch-codebook".into();
    v["centres"][0].as_array_mut().expect("centre").pop();
    match Codebook::from_json_str(&v.to_string()) {
        Err(e @ CodebookError::Inconsistent { .. }) => assert!(e.to_string().contains("centres[0]"), "{e}"),
        other => panic!("expected an inconsistency, got {other:?}"),
    }
    assert!(matches!(Codebook::from_json_str("{"), Err(CodebookError::Json { .. })));
    assert!(matches!(Codebook::load("/nonexistent/library.json"), Err(CodebookError::Io { .. })));
}

#[test]
fn training_errors_are_typed() {
    let (ged, cb) = settings();
    assert_eq!(Codebook::train(&[], &ged, &cb).unwrap_err(), CodebookError::EmptyTraining);
    let mut bad = sequences(1, 1, 3);
    bad[0].times.pop();
    assert!(matches!(
        Codebook::train(&bad, &ged, &cb),
        Err(CodebookError::SequenceLengths { graphs: 3, times: 2, .. })
    ));
    let wrong = GedSettings { relabel_cost: -1.0, ..GedSettings::default() };
    assert!(matches!(Codebook::train(&sequences(1, 1, 3), &wrong, &cb), Err(CodebookError::Ged(_))));
    // One distinct graph: a single cluster.
    let g = graph(&[NodeKind::Rigid], &[]);
    let same = TrainingSequence {
        name: "still".into(),
        graphs: vec![g.clone(); 4],
        frames: vec![0, 1, 2, 3],
        times: vec![0.0; 4],
    };
    let book = Codebook::train(&[same], &ged, &cb).expect("train");
    assert_eq!(book.k(), 1);
    assert_eq!(book.label(&g).label, 0);
}

#[test]
fn the_prototype_cap_keeps_every_column_through_few_distinct_prototypes_and_only_above_twice_the_cap() {
    let training = sequences(3, 6, 10);
    let (ged, cb) = settings();
    let uncapped = Codebook::train(&training, &ged, &CodebookSettings { prototype_cap: 0, ..cb.clone() }).unwrap();
    let distinct = uncapped.training.distinct_graphs;
    assert!(distinct >= 5, "the fixture has {distinct} distinct graphs");
    // At or below twice the cap the cap changes nothing.
    let loose = CodebookSettings { prototype_cap: distinct.div_ceil(2), ..cb.clone() };
    let same = Codebook::train(&training, &ged, &loose).unwrap();
    assert_eq!(same.prototypes, uncapped.prototypes);
    assert_eq!((&same.pca, &same.centres, &same.references), (&uncapped.pca, &uncapped.centres, &uncapped.references));
    let cap = 2;
    let capped = Codebook::train(&training, &ged, &CodebookSettings { prototype_cap: cap, ..cb.clone() }).unwrap();
    // Every training graph keeps a column; the columns are measured through `cap` distinct graphs.
    assert_eq!(capped.prototypes.len(), 60);
    let mut set = strainmatch::graph::ged::GraphSet::new();
    for p in &capped.prototypes {
        set.insert(p);
    }
    assert_eq!(set.len(), cap);
    // Round r measures the classes not chosen yet against the r-th prototype.
    assert_eq!(
        capped.training.cache.computed_pairs,
        cap * distinct - cap * (cap + 1) / 2,
        "distinct × cap, not distinct²"
    );
    // Each column holds the distance to its graph's nearest prototype (the first chosen on ties).
    let gd = strainmatch::graph::ged::Ged::new(&ged).unwrap();
    let reps: Vec<KeyFrameGraph> = (0..set.len()).map(|c| set.representative(c).clone()).collect();
    let all: Vec<&KeyFrameGraph> = training.iter().flat_map(|s| &s.graphs).collect();
    for (g, p) in all.iter().zip(&capped.prototypes) {
        let d: Vec<f64> = reps.iter().map(|r| gd.distance(g, r)).collect();
        let best = d.iter().cloned().fold(f64::INFINITY, f64::min);
        assert_eq!(gd.distance(g, p), best, "a column's prototype is a nearest one");
    }
    for (seq, reference) in training.iter().zip(&capped.references) {
        for (i, g) in seq.graphs.iter().enumerate() {
            assert_eq!(capped.label(g).label, reference.labels[i], "labels agree with training");
        }
    }
}
