//! Integration tests of `strainmatch::align`: Smith-Waterman against Biopython fixtures, the sliding live
//! matcher against a fresh Smith-Waterman over the window at every key frame, and the properties of ρ.
//!
//! Oracles: `tests/fixtures/sw/biopython_local.json` (made by `scripts/gen_sw_fixtures.py` with Biopython's
//! `PairwiseAligner`) and `naive_sw` below, a plain full-matrix Smith-Waterman written for these tests.

use proptest::prelude::*;
use serde::Deserialize;
use strainmatch::align::{
    Affinity, AlignError, EmbeddingScoring, LiveMatcher, LiveReference, Normalisation, Scoring, Symbol, align_symbols,
    self_score, similarity, similarity_matrix, smith_waterman_score,
};
use strainmatch::rng::SplitMix64;

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1.0)
}

// ---------------------------------------------------------------------------------------------------
// Biopython fixtures

#[derive(Deserialize)]
struct Fixture {
    generator: String,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    k: usize,
    affinity: Vec<Vec<f64>>,
    centres: Option<Vec<Vec<f64>>>,
    beta: Option<f64>,
    gap: f64,
    a: Vec<u32>,
    b: Vec<u32>,
    score: f64,
    optimal_alignments: i64,
    pairs: Option<Vec<(usize, usize)>>,
}

fn load_fixture() -> Fixture {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/sw/biopython_local.json");
    let text = std::fs::read_to_string(path).expect("fixture present in the repository");
    serde_json::from_str(&text).expect("fixture parses")
}

#[test]
fn smith_waterman_equals_biopython_on_every_fixture() {
    let fixture = load_fixture();
    assert_eq!(fixture.generator, "scripts/gen_sw_fixtures.py");
    assert!(fixture.cases.len() >= 200, "need at least 200 cases, have {}", fixture.cases.len());
    let mut paths_compared = 0;
    for (n, case) in fixture.cases.iter().enumerate() {
        let values: Vec<f64> = case.affinity.iter().flatten().copied().collect();
        let affinity = Affinity::from_matrix(case.k, values, case.gap).unwrap();
        if let (Some(centres), Some(beta)) = (&case.centres, case.beta) {
            // The paper's construction, recomputed here, must give numpy's matrix and gap.
            let ours = Affinity::from_centres(centres).unwrap().with_beta(beta).unwrap();
            assert!(close(ours.gap(), case.gap, 1e-12), "case {n}: gap {} vs {}", ours.gap(), case.gap);
            for k in 0..case.k {
                for l in 0..case.k {
                    let (x, y) = (ours.get(k, l).unwrap(), case.affinity[k][l]);
                    assert!(close(x, y, 1e-12), "case {n}: A[{k}][{l}] = {x}, numpy {y}");
                }
            }
        }
        let scoring = Scoring::Labels(affinity);
        let a: Vec<Symbol> = case.a.iter().map(|&x| Symbol::Label(x)).collect();
        let b: Vec<Symbol> = case.b.iter().map(|&x| Symbol::Label(x)).collect();
        let al = align_symbols(&a, &b, &scoring);
        assert!(close(al.score, case.score, 1e-9), "case {n}: score {} vs Biopython {}", al.score, case.score);
        let score_only = smith_waterman_score(a.len(), b.len(), |i, j| scoring.score(&a[i], &b[j]), scoring.gap());
        assert_eq!(score_only.to_bits(), al.score.to_bits(), "case {n}: score-only path differs");
        // δ = ΣA − T·ε: our path is an optimal one even when Biopython picked another.
        let recomputed = al.recompute(|i, j| scoring.score(&a[i], &b[j]), scoring.gap());
        assert!(
            close(recomputed, case.score, 1e-9),
            "case {n}: path recomputes to {recomputed}, optimum {}",
            case.score
        );
        assert!(al.pairs.windows(2).all(|w| w[0].0 < w[1].0 && w[0].1 < w[1].1), "case {n}: pairs not increasing");
        if let Some(pairs) = &case.pairs {
            assert_eq!(case.optimal_alignments, 1);
            assert_eq!(&al.pairs, pairs, "case {n}: unique optimum, different path");
            paths_compared += 1;
        }
        if al.score > 0.0 {
            assert_eq!(al.a_span, Some((al.pairs[0].0, al.pairs[al.pairs.len() - 1].0)));
        } else {
            assert!(al.pairs.is_empty() && al.a_span.is_none());
        }
    }
    assert!(paths_compared >= 50, "only {paths_compared} unique optima to compare paths on");
}

// ---------------------------------------------------------------------------------------------------
// A plain oracle, and generators

/// First and last aligned position of A, and of B (inclusive).
type Spans = ((usize, usize), (usize, usize));

/// Full-matrix Smith-Waterman, written independently of the crate: returns the score and, for the first
/// maximum in row-major order, the traceback spans (diagonal, then up, then left).
fn naive_sw(a: &[Symbol], b: &[Symbol], scoring: &Scoring) -> (f64, Option<Spans>) {
    let (n, m, gap) = (a.len(), b.len(), scoring.gap());
    let mut h = vec![vec![0.0f64; m + 1]; n + 1];
    let mut best = (0.0, 0, 0);
    for i in 1..=n {
        for j in 1..=m {
            let s = scoring.score(&a[i - 1], &b[j - 1]);
            let mut v = 0.0f64;
            for c in [h[i - 1][j - 1] + s, h[i - 1][j] - gap, h[i][j - 1] - gap] {
                if c > v {
                    v = c;
                }
            }
            h[i][j] = v;
            if v > best.0 {
                best = (v, i, j);
            }
        }
    }
    if best.0 <= 0.0 {
        return (0.0, None);
    }
    let (mut i, mut j) = (best.1, best.2);
    let end = (i - 1, j - 1);
    let mut first = end;
    while i > 0 && j > 0 && h[i][j] > 0.0 {
        let s = scoring.score(&a[i - 1], &b[j - 1]);
        if h[i][j] == h[i - 1][j - 1] + s {
            first = (i - 1, j - 1);
            i -= 1;
            j -= 1;
        } else if h[i][j] == h[i - 1][j] - gap {
            i -= 1;
        } else {
            j -= 1;
        }
    }
    (best.0, Some(((first.0, end.0), (first.1, end.1))))
}

/// A random labelling scoring: the paper's affinity from random centres, or an arbitrary matrix.
fn random_label_scoring(rng: &mut SplitMix64, k: usize, from_centres: bool) -> Scoring {
    if from_centres {
        let centres: Vec<Vec<f64>> = (0..k).map(|_| (0..3).map(|_| rng.normal()).collect()).collect();
        Scoring::Labels(Affinity::from_centres(&centres).unwrap().with_beta(rng.uniform(0.0, 0.5)).unwrap())
    } else {
        let values = (0..k * k).map(|_| rng.uniform(-1.0, 1.0)).collect();
        Scoring::Labels(Affinity::from_matrix(k, values, rng.uniform(0.0, 0.6)).unwrap())
    }
}

fn random_labels(rng: &mut SplitMix64, k: usize, n: usize) -> Vec<Symbol> {
    (0..n).map(|_| Symbol::Label(rng.below(k as u64) as u32)).collect()
}

fn random_embeddings(rng: &mut SplitMix64, dim: usize, n: usize) -> Vec<Symbol> {
    (0..n).map(|_| Symbol::Embedding((0..dim).map(|_| rng.normal()).collect())).collect()
}

/// Drives a matcher over `live` and checks, at every key frame, every reference's score, ρ and spans
/// against a fresh Smith-Waterman over the window.
fn check_sliding(refs: &[LiveReference], scoring: &Scoring, live: &[Symbol], window: usize, norm: Normalisation) {
    let mut matcher =
        LiveMatcher::new(refs.to_vec(), scoring.clone(), window, refs.len()).unwrap().with_normalisation(norm);
    for t in 0..live.len() {
        let update = matcher.push(live[t].clone()).unwrap();
        let start = if window == 0 { 0 } else { (t + 1).saturating_sub(window) };
        let win = &live[start..=t];
        assert_eq!(update.key_frame, t);
        assert_eq!(update.window_start, start);
        let live_self = naive_sw(win, win, scoring).0;
        assert!(
            close(update.live_self_score, live_self, 1e-9),
            "t {t}: self {} vs {live_self}",
            update.live_self_score
        );
        let mut expected = Vec::new();
        for (r, reference) in refs.iter().enumerate() {
            let (delta, spans) = naive_sw(win, &reference.symbols, scoring);
            let got = update.best.iter().find(|s| s.reference == r);
            match (got, spans) {
                (None, None) => {}
                (Some(g), Some((live_span, ref_span))) => {
                    assert_eq!(
                        g.delta.to_bits(),
                        delta.to_bits(),
                        "t {t} window {window} ref {r}: δ {} vs {delta}",
                        g.delta
                    );
                    let ref_self = naive_sw(&reference.symbols, &reference.symbols, scoring).0;
                    let rho = norm.rho(delta, live_self, win.len(), ref_self, reference.symbols.len());
                    assert!(close(g.rho, rho, 1e-9), "t {t} ref {r}: ρ {} vs {rho}", g.rho);
                    assert_eq!(g.live_span, (live_span.0 + start, live_span.1 + start), "t {t} ref {r}: live span");
                    assert_eq!(g.ref_span, ref_span, "t {t} ref {r}: reference span");
                    expected.push(r);
                }
                (g, s) => panic!("t {t} window {window} ref {r}: matcher {g:?}, oracle δ {delta} spans {s:?}"),
            }
        }
        assert_eq!(update.best.len(), expected.len());
        assert!(
            update.best.windows(2).all(|w| (w[0].rho, w[0].delta) >= (w[1].rho, w[1].delta)),
            "t {t}: not sorted by ρ then δ"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, .. ProptestConfig::default() })]

    #[test]
    fn sliding_score_equals_fresh_smith_waterman_labels(
        seed in any::<u64>(),
        k in 2usize..7,
        from_centres in any::<bool>(),
        window in prop::sample::select(vec![0usize, 1, 3, 8]),
        shorter in any::<bool>(),
    ) {
        let mut rng = SplitMix64::new(seed);
        let scoring = random_label_scoring(&mut rng, k, from_centres);
        let count = 1 + rng.below(40) as usize; // up to 40 references: several lane groups
        let refs: Vec<LiveReference> = (0..count)
            .map(|r| {
                let len = rng.below(16) as usize;
                LiveReference { name: format!("r{r}"), symbols: random_labels(&mut rng, k, len) }
            })
            .collect();
        let live_len = 1 + rng.below(30) as usize;
        let live = random_labels(&mut rng, k, live_len);
        let norm = if shorter { Normalisation::Shorter } else { Normalisation::Geometric };
        check_sliding(&refs, &scoring, &live, window, norm);
    }

    #[test]
    fn sliding_score_equals_fresh_smith_waterman_embeddings(
        seed in any::<u64>(),
        window in prop::sample::select(vec![0usize, 2, 5]),
    ) {
        let mut rng = SplitMix64::new(seed);
        let centres: Vec<Vec<f64>> = (0..4).map(|_| vec![rng.normal(), rng.normal()]).collect();
        let scoring = Scoring::Embeddings(EmbeddingScoring::from_centres(&centres, 1.0 / 6.0).unwrap());
        let refs: Vec<LiveReference> = (0..3)
            .map(|r| {
                let len = rng.below(10) as usize;
                LiveReference { name: format!("r{r}"), symbols: random_embeddings(&mut rng, 2, len) }
            })
            .collect();
        let live_len = 1 + rng.below(20) as usize;
        let live = random_embeddings(&mut rng, 2, live_len);
        check_sliding(&refs, &scoring, &live, window, Normalisation::Geometric);
    }

    #[test]
    fn rho_of_a_sequence_with_itself_is_one_and_rho_is_symmetric(seed in any::<u64>(), k in 2usize..8) {
        let mut rng = SplitMix64::new(seed);
        let scoring = random_label_scoring(&mut rng, k, true);
        let a_len = 1 + rng.below(25) as usize;
        let a = random_labels(&mut rng, k, a_len);
        let b_len = 1 + rng.below(25) as usize;
        let b = random_labels(&mut rng, k, b_len);
        let (saa, sbb) = (self_score(&a, &scoring), self_score(&b, &scoring));
        prop_assert!(close(similarity(align_symbols(&a, &a, &scoring).score, saa, saa), 1.0, 1e-12));
        let ab = align_symbols(&a, &b, &scoring).score;
        let ba = align_symbols(&b, &a, &scoring).score;
        prop_assert_eq!(ab.to_bits(), ba.to_bits());
        prop_assert_eq!(similarity(ab, saa, sbb), similarity(ba, sbb, saa));
        // With labels from centres, δ_AA = |A|·D̄ and ρ is capped by the length ratio (documented).
        if let Scoring::Labels(aff) = &scoring {
            let dbar = aff.mean_distance().unwrap();
            prop_assert!(close(saa, a.len() as f64 * dbar, 1e-12));
        }
        let cap = ((a.len().min(b.len()) as f64) / (a.len().max(b.len()) as f64)).sqrt();
        prop_assert!(similarity(ab, saa, sbb) <= cap + 1e-12);
    }
}

#[test]
fn self_score_is_computed_not_assumed_for_a_general_affinity() {
    // Off-diagonal affinity 3 beats the diagonal 1: δ(AA) for "0 1" is the cross pairing, not 2·1.
    let scoring = Scoring::Labels(Affinity::from_matrix(2, vec![1.0, 3.0, 3.0, 1.0], 0.5).unwrap());
    assert!(!scoring.self_score_is_diagonal());
    let a = vec![Symbol::Label(0), Symbol::Label(1), Symbol::Label(0)];
    let naive = naive_sw(&a, &a, &scoring).0;
    assert_eq!(self_score(&a, &scoring), naive);
    assert!(naive > 3.0, "{naive}");
}

#[test]
fn rho_is_one_for_a_rigidly_moved_copy_of_the_embedding_space() {
    // A rigid motion of the mesh changes no key frame; here the strongest form at this level: rotate and
    // translate every embedding and the centres, and every δ and ρ is unchanged (distances are).
    let mut rng = SplitMix64::new(11);
    let centres: Vec<Vec<f64>> = (0..5).map(|_| vec![rng.normal(), rng.normal()]).collect();
    let seqs: Vec<Vec<Symbol>> = (0..3).map(|_| random_embeddings(&mut rng, 2, 12)).collect();
    let (c, s) = (0.6f64, 0.8f64);
    let mv = |x: &[f64]| vec![c * x[0] - s * x[1] + 5.0, s * x[0] + c * x[1] - 2.0];
    let moved_centres: Vec<Vec<f64>> = centres.iter().map(|x| mv(x)).collect();
    let moved: Vec<Vec<Symbol>> = seqs
        .iter()
        .map(|q| {
            q.iter().map(|x| if let Symbol::Embedding(v) = x { Symbol::Embedding(mv(v)) } else { x.clone() }).collect()
        })
        .collect();
    let sc = Scoring::Embeddings(EmbeddingScoring::from_centres(&centres, 1.0 / 6.0).unwrap());
    let msc = Scoring::Embeddings(EmbeddingScoring::from_centres(&moved_centres, 1.0 / 6.0).unwrap());
    let names: Vec<String> = vec!["a".into(), "b".into(), "c".into()];
    let m0 = similarity_matrix(&seqs, &names, &sc, Normalisation::Geometric).unwrap();
    let m1 = similarity_matrix(&moved, &names, &msc, Normalisation::Geometric).unwrap();
    for (i, moved_i) in moved.iter().enumerate() {
        assert!(close(m0.rho[i][i], 1.0, 1e-12));
        // A rigidly moved mesh gives the same key frames, hence the same symbols under one codebook: at this
        // level its copy is the sequence itself (the mesh-level check belongs to the end-to-end tests).
        let both = vec![moved_i.clone(), moved_i.clone()];
        let m = similarity_matrix(&both, &names, &msc, Normalisation::Geometric).unwrap();
        assert!(close(m.rho[0][1], 1.0, 1e-12), "ρ(A, moved A) = {}", m.rho[0][1]);
        for j in 0..3 {
            assert!(close(m0.rho[i][j], m1.rho[i][j], 1e-9), "ρ[{i}][{j}] {} vs {}", m0.rho[i][j], m1.rho[i][j]);
            assert_eq!(m0.rho[i][j], m0.rho[j][i]);
        }
    }
}

#[test]
fn similarity_matrix_matches_pairwise_alignments_and_names_bad_input() {
    let mut rng = SplitMix64::new(5);
    let scoring = random_label_scoring(&mut rng, 5, true);
    let seqs: Vec<Vec<Symbol>> = (0..4).map(|_| random_labels(&mut rng, 5, 10)).collect();
    let names: Vec<String> = (0..4).map(|i| format!("s{i}")).collect();
    let m = similarity_matrix(&seqs, &names, &scoring, Normalisation::Geometric).unwrap();
    assert_eq!(m.pairs.len(), 6);
    for p in &m.pairs {
        let (delta, _) = naive_sw(&seqs[p.a], &seqs[p.b], &scoring);
        assert_eq!(p.delta.to_bits(), delta.to_bits());
        let recomputed = p.alignment.recompute(|i, j| scoring.score(&seqs[p.a][i], &seqs[p.b][j]), scoring.gap());
        assert!(close(recomputed, delta, 1e-9));
    }
    let mut bad = seqs.clone();
    bad[2][3] = Symbol::Label(9);
    let e = similarity_matrix(&bad, &names, &scoring, Normalisation::Geometric).unwrap_err();
    assert_eq!(e, AlignError::LabelOutOfRange { sequence: "s2".into(), position: 3, label: 9, k: 5 });
    assert!(e.to_string().contains("s2") && e.to_string().contains("key frame 3"), "{e}");
}

#[test]
fn live_matcher_resumes_from_a_serialised_checkpoint() {
    let mut rng = SplitMix64::new(3);
    for (window, from_centres) in [(0, true), (0, false), (6, true)] {
        let scoring = random_label_scoring(&mut rng, 4, from_centres);
        let refs: Vec<LiveReference> =
            (0..9).map(|r| LiveReference { name: format!("r{r}"), symbols: random_labels(&mut rng, 4, 12) }).collect();
        let live = random_labels(&mut rng, 4, 30);
        let mut straight = LiveMatcher::new(refs.clone(), scoring.clone(), window, 3).unwrap();
        let mut first = LiveMatcher::new(refs, scoring, window, 3).unwrap();
        for x in &live[..13] {
            assert_eq!(straight.push(x.clone()), first.push(x.clone()));
        }
        let json = serde_json::to_string(&first).unwrap();
        let mut resumed: LiveMatcher = serde_json::from_str(&json).unwrap();
        for x in &live[13..] {
            assert_eq!(straight.push(x.clone()), resumed.push(x.clone()));
        }
        // A damaged checkpoint is an error, not a panic.
        let damaged = json.replacen("\"window\":", "\"window\":1", 1);
        assert!(serde_json::from_str::<LiveMatcher>(&damaged).is_err());
    }
}

#[test]
fn live_view_switches_reference_soon_after_the_motion_changes() {
    // Two references with distinct label cycles; the live stream plays a noisy copy of the first, then
    // of the second. With window 8 the best reference must switch within a few key frames (about W/2: the
    // new motion must outscore what is left of the old one in the window).
    let mut rng = SplitMix64::new(9);
    let k = 6;
    let centres: Vec<Vec<f64>> = (0..k).map(|i| vec![i as f64, (i * i) as f64 * 0.3]).collect();
    let scoring = Scoring::Labels(Affinity::from_centres(&centres).unwrap());
    let cycle = |xs: &[u32], n: usize| (0..n).map(|i| Symbol::Label(xs[i % xs.len()])).collect::<Vec<_>>();
    let refs = vec![
        LiveReference { name: "walk".into(), symbols: cycle(&[0, 1, 2, 1], 40) },
        LiveReference { name: "jump".into(), symbols: cycle(&[3, 4, 5, 5, 4], 40) },
    ];
    let mut live = cycle(&[0, 1, 2, 1], 30);
    live.extend(cycle(&[3, 4, 5, 5, 4], 30));
    for (t, x) in live.iter_mut().enumerate() {
        if t % 7 == 3 {
            *x = Symbol::Label(rng.below(k as u64) as u32); // a wrong label now and then
        }
    }
    let mut matcher = LiveMatcher::new(refs, scoring, 8, 2).unwrap();
    let best: Vec<String> = live.iter().map(|x| matcher.push(x.clone()).unwrap().best[0].name.clone()).collect();
    assert!(best[8..30].iter().all(|n| n == "walk"), "{best:?}");
    let switched = best[30..].iter().position(|n| n == "jump").expect("switches");
    assert!(switched <= 5, "switched {switched} key frames after the change: {best:?}");
    assert!(best[30 + switched..].iter().all(|n| n == "jump"), "{best:?}");
}

#[test]
fn scoring_from_settings_follows_the_alignment_section() {
    let centres = vec![vec![0.0, 0.0], vec![3.0, 4.0]];
    // D = [[0, 5], [5, 0]], D̄ = 2.5: A = [[2.5, −2.5], [−2.5, 2.5]], ε = β·D̄.
    let mut settings = strainmatch::config::AlignmentSettings { beta: 0.2, ..Default::default() };
    let Scoring::Labels(a) = Scoring::from_settings(&centres, &settings).unwrap() else { panic!("labels expected") };
    assert_eq!((a.get(0, 0), a.get(0, 1), a.mean_distance()), (Some(2.5), Some(-2.5), Some(2.5)));
    assert!(close(a.gap(), 0.5, 1e-15));
    settings.symbols = strainmatch::config::SymbolKind::Embeddings;
    let Scoring::Embeddings(e) = Scoring::from_settings(&centres, &settings).unwrap() else { panic!("embeddings") };
    assert_eq!((e.dim(), e.mean_distance()), (2, 2.5));
    let s = Scoring::Embeddings(e);
    assert_eq!(s.score(&Symbol::Embedding(vec![0.0, 0.0]), &Symbol::Embedding(vec![0.0, 1.0])), 1.5);
    assert_eq!(Scoring::from_settings(&[], &settings), Err(AlignError::NoCentres));
}
