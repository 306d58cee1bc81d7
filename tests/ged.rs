//! Graph edit distance: exact GED against networkx (`tests/fixtures/ged/`, made by
//! `scripts/gen_ged_fixtures.py`, which also stores a Python brute force as the reference for
//! `relabel_cost >= 2`, where networkx 3.6.1 is not exact), against a brute force over all node mappings
//! written here, and the properties of the bipartite bound, its refinements, size normalisation and the
//! class cache.

use std::collections::BTreeSet;

use proptest::prelude::*;
use serde_json::Value;
use strainmatch::config::GedSettings;
use strainmatch::graph::ged::{
    self, CostModel, Ged, GraphSet, Refine, bipartite_edit_path, bipartite_ged, canonical_hash, distance_matrix,
    edit_path_cost, exact_edit_path, exact_ged,
};
use strainmatch::graph::{KeyFrameGraph, NodeKind};
use strainmatch::rng::SplitMix64;

const TOL: f64 = 1e-9;

fn graph(kinds: &[NodeKind], edges: &[[u32; 2]]) -> KeyFrameGraph {
    KeyFrameGraph::from_kinds(kinds, edges)
}

fn decode(v: &Value) -> KeyFrameGraph {
    let kinds: Vec<NodeKind> = v["kinds"]
        .as_array()
        .expect("kinds")
        .iter()
        .map(|k| if k.as_str() == Some("deformed") { NodeKind::Deformed } else { NodeKind::Rigid })
        .collect();
    let edges: Vec<[u32; 2]> = v["edges"]
        .as_array()
        .expect("edges")
        .iter()
        .map(|e| [e[0].as_u64().expect("edge") as u32, e[1].as_u64().expect("edge") as u32])
        .collect();
    graph(&kinds, &edges)
}

struct Pair {
    how: String,
    cost: CostModel,
    a: KeyFrameGraph,
    b: KeyFrameGraph,
    ged: f64,
    networkx: f64,
    networkx_exact: bool,
    isomorphic: bool,
}

fn fixture(name: &str) -> Value {
    let path = format!("{}/tests/fixtures/ged/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(&path).expect("fixture present")).expect("fixture JSON")
}

fn pairs() -> Vec<Pair> {
    fixture("pairs.json")["pairs"]
        .as_array()
        .expect("pairs")
        .iter()
        .map(|p| Pair {
            how: p["how"].as_str().unwrap_or("").into(),
            cost: CostModel { relabel_cost: p["relabel_cost"].as_f64().expect("cost") },
            a: decode(&p["a"]),
            b: decode(&p["b"]),
            ged: p["ged"].as_f64().expect("ged"),
            networkx: p["networkx"].as_f64().expect("networkx"),
            networkx_exact: p["networkx_exact"].as_bool().expect("networkx_exact"),
            isomorphic: p["isomorphic"].as_bool().expect("isomorphic"),
        })
        .collect()
}

#[test]
fn exact_equals_networkx_on_every_fixture_pair() {
    let pairs = pairs();
    let with_networkx = pairs.iter().filter(|p| p.networkx_exact).count();
    assert!(with_networkx >= 200, "only {with_networkx} fixture pairs checked against networkx");
    for (i, p) in pairs.iter().enumerate() {
        let d = exact_ged(&p.a, &p.b, &p.cost);
        if p.networkx_exact {
            assert!(
                (d - p.networkx).abs() < TOL,
                "pair {i} ({}, relabel {}): ours {d}, networkx {}",
                p.how,
                p.cost.relabel_cost,
                p.networkx
            );
        } else {
            // networkx is only an upper bound here (see the script); the brute force is the reference.
            assert!(d <= p.networkx + TOL, "pair {i}: ours {d} above networkx {}", p.networkx);
        }
        assert!(
            (d - p.ged).abs() < TOL,
            "pair {i} ({}, relabel {}): ours {d}, brute force {}",
            p.how,
            p.cost.relabel_cost,
            p.ged
        );
        let path = exact_edit_path(&p.a, &p.b, &p.cost);
        assert_eq!(edit_path_cost(&p.a, &p.b, &path.mapping, &p.cost), path.cost, "pair {i}: path cost");
    }
}

#[test]
fn bipartite_and_refined_bound_exact_from_above() {
    for (i, p) in pairs().iter().enumerate() {
        let exact = exact_ged(&p.a, &p.b, &p.cost);
        let bp = bipartite_ged(&p.a, &p.b, &p.cost);
        assert!(bp >= exact - TOL, "pair {i}: bipartite {bp} < exact {exact}");
        for refine in [Refine::Ipfp, Refine::Swap] {
            let r = bipartite_edit_path(&p.a, &p.b, &p.cost, refine);
            assert!(
                r.cost >= exact - TOL && r.cost <= bp + TOL,
                "pair {i} {refine:?}: {} vs exact {exact}, bp {bp}",
                r.cost
            );
            assert_eq!(edit_path_cost(&p.a, &p.b, &r.mapping, &p.cost), r.cost, "pair {i}: refined path cost");
        }
    }
}

#[test]
fn exact_is_symmetric_and_zero_exactly_on_isomorphic_pairs() {
    let mut zero_seen = 0;
    for (i, p) in pairs().iter().enumerate() {
        let ab = exact_ged(&p.a, &p.b, &p.cost);
        let ba = exact_ged(&p.b, &p.a, &p.cost);
        assert_eq!(ab.to_bits(), ba.to_bits(), "pair {i}: {ab} vs {ba}");
        if p.isomorphic {
            assert_eq!(ab, 0.0, "pair {i}: isomorphic but {ab}");
            zero_seen += 1;
        } else if p.cost.relabel_cost > 0.0 {
            assert!(ab > 0.0, "pair {i}: not isomorphic but 0");
        }
    }
    assert!(zero_seen >= 20, "too few isomorphic fixtures: {zero_seen}");
}

#[test]
fn exact_matches_networkx_matrices_and_satisfies_the_triangle_inequality() {
    for m in fixture("matrix.json")["matrices"].as_array().expect("matrices") {
        let cost = CostModel { relabel_cost: m["relabel_cost"].as_f64().expect("cost") };
        let graphs: Vec<KeyFrameGraph> = m["graphs"].as_array().expect("graphs").iter().map(decode).collect();
        let n = graphs.len();
        let mut d = vec![vec![0.0; n]; n];
        for i in 0..n {
            for j in 0..n {
                d[i][j] = exact_ged(&graphs[i], &graphs[j], &cost);
                let nx = m["ged"][i][j].as_f64().expect("ged");
                assert!(
                    (d[i][j] - nx).abs() < TOL,
                    "relabel {}: ({i},{j}) ours {} networkx {nx}",
                    cost.relabel_cost,
                    d[i][j]
                );
            }
        }
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    assert!(d[i][k] <= d[i][j] + d[j][k] + TOL, "triangle ({i},{j},{k}) fails");
                }
            }
        }
    }
}

fn settings(method: &str, refine: &str, normalize: &str) -> GedSettings {
    GedSettings {
        method: method.parse().unwrap(),
        refine: refine.parse().unwrap(),
        normalize: normalize.parse().unwrap(),
        ..GedSettings::default()
    }
}

#[test]
fn configured_distance_is_symmetric_normalised_and_zero_on_isomorphic_pairs() {
    let pairs = pairs();
    for method in ["exact", "bipartite", "auto"] {
        for refine in ["none", "ipfp", "swap"] {
            let ged = Ged::new(&settings(method, refine, "none")).expect("valid");
            let sized = Ged::new(&settings(method, refine, "size")).expect("valid");
            for (i, p) in pairs.iter().enumerate().filter(|(_, p)| p.cost.relabel_cost == 1.0) {
                let ab = ged.distance(&p.a, &p.b);
                assert_eq!(ab.to_bits(), ged.distance(&p.b, &p.a).to_bits(), "{method}/{refine} pair {i}");
                assert!(ab >= p.ged - TOL, "{method}/{refine} pair {i}: {ab} below exact {}", p.ged);
                if p.isomorphic {
                    assert_eq!(ab, 0.0, "{method}/{refine} pair {i}");
                }
                let size = p.a.node_count() + p.b.node_count() + p.a.edge_count() + p.b.edge_count();
                let expected = if size == 0 { 0.0 } else { ab / size as f64 };
                assert_eq!(sized.distance(&p.a, &p.b), expected, "{method}/{refine} pair {i} normalised");
            }
        }
    }
    let empty = graph(&[], &[]);
    assert_eq!(Ged::new(&settings("auto", "none", "size")).expect("valid").distance(&empty, &empty), 0.0);
}

#[test]
fn unknown_settings_are_errors_naming_the_key() {
    for (key, value) in [("ged.method", "fast"), ("ged.refine", "annealing"), ("ged.normalize", "log")] {
        let e = strainmatch::config::Config::from_toml_str("", "t", &[format!("{key}={value}")]).unwrap_err();
        assert!(e.to_string().contains(key) && e.to_string().contains(value), "{e}");
    }
    let bad = GedSettings { relabel_cost: -1.0, ..GedSettings::default() };
    assert_eq!(Ged::new(&bad).unwrap_err(), ged::GedError::BadRelabelCost(-1.0));
}

#[test]
fn graph_set_interns_permuted_copies_and_ignores_node_attributes() {
    let mut set = GraphSet::new();
    for p in pairs().iter().filter(|p| p.how == "permuted") {
        assert_eq!(canonical_hash(&p.a), canonical_hash(&p.b));
        let ca = set.insert(&p.a);
        assert_eq!(set.insert(&p.b), ca);
        assert_eq!(set.find(&p.b), Some(ca));
    }
    let a = graph(&[NodeKind::Rigid, NodeKind::Deformed, NodeKind::Rigid], &[[0, 1], [1, 2]]);
    let mut bigger = a.clone();
    for n in bigger.graph.node_weights_mut() {
        n.triangles = 99;
        n.area_fraction = 0.5;
    }
    let recoloured = graph(&[NodeKind::Deformed, NodeKind::Rigid, NodeKind::Deformed], &[[0, 1], [1, 2]]);
    let id = set.insert(&a);
    assert_eq!(set.insert(&bigger), id);
    assert_ne!(set.insert(&recoloured), id);
    assert_eq!(set.multiplicity(id), 2);
}

#[test]
fn distance_matrix_equals_pairwise_distances_and_counts_its_cache() {
    let pairs = pairs();
    let mut graphs: Vec<&KeyFrameGraph> = pairs.iter().take(30).flat_map(|p| [&p.a, &p.b]).collect();
    graphs.extend(pairs.iter().filter(|p| p.how == "permuted").take(5).map(|p| &p.b));
    let ged = Ged::new(&settings("auto", "none", "none")).expect("valid");
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let progress = |_: usize, _: usize| {
        calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    };
    let (d, stats) = ged::distance_matrix_with_progress(&ged, &graphs, &graphs[..20], Some(&progress));
    for (i, a) in graphs.iter().enumerate() {
        for (j, b) in graphs[..20].iter().enumerate() {
            assert_eq!(d[i * 20 + j], ged.distance(a, b), "entry ({i},{j})");
        }
    }
    let mut set = GraphSet::new();
    let classes: BTreeSet<usize> = graphs.iter().map(|g| set.insert(g)).collect();
    assert_eq!(stats.distinct_rows, classes.len());
    assert_eq!(stats.computed_pairs + stats.cache_hits, graphs.len() * 20);
    assert_eq!(stats.exact_pairs + stats.bipartite_pairs, stats.computed_pairs);
    assert_eq!(calls.into_inner(), stats.computed_pairs);
    let (square, s2) = distance_matrix(&ged, &graphs, &graphs);
    let n = graphs.len();
    assert!(s2.computed_pairs <= classes.len() * (classes.len() - 1) / 2);
    for i in 0..n {
        for j in 0..n {
            assert_eq!(square[i * n + j], square[j * n + i]);
        }
    }
}

/// Every partial injective mapping of `a` into `b`, the minimum cost: the plain definition of GED.
fn brute_force_ged(a: &KeyFrameGraph, b: &KeyFrameGraph, cost: &CostModel) -> f64 {
    fn rec(
        a: &KeyFrameGraph,
        b: &KeyFrameGraph,
        cost: &CostModel,
        i: usize,
        map: &mut Vec<Option<usize>>,
        used: &mut Vec<bool>,
    ) -> f64 {
        if i == a.node_count() {
            return edit_path_cost(a, b, map, cost);
        }
        map.push(None);
        let mut best = rec(a, b, cost, i + 1, map, used);
        map.pop();
        for j in 0..b.node_count() {
            if !used[j] {
                used[j] = true;
                map.push(Some(j));
                best = best.min(rec(a, b, cost, i + 1, map, used));
                map.pop();
                used[j] = false;
            }
        }
        best
    }
    rec(a, b, cost, 0, &mut Vec::new(), &mut vec![false; b.node_count()])
}

fn arb_graph(max_nodes: usize) -> impl Strategy<Value = KeyFrameGraph> {
    (0..=max_nodes).prop_flat_map(|n| {
        let kinds = proptest::collection::vec(prop_oneof![Just(NodeKind::Rigid), Just(NodeKind::Deformed)], n);
        let edges = proptest::collection::vec((0..n.max(1) as u32, 0..n.max(1) as u32), 0..=n * 2);
        (kinds, edges).prop_map(|(kinds, edges)| {
            let edges: Vec<[u32; 2]> = edges.into_iter().filter(|(a, b)| a != b).map(|(a, b)| [a, b]).collect();
            graph(&kinds, &edges)
        })
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn exact_equals_brute_force_and_bounds_hold(
        a in arb_graph(5),
        b in arb_graph(5),
        relabel in prop_oneof![Just(0.0), Just(0.5), Just(1.0), Just(2.5)],
    ) {
        let cost = CostModel { relabel_cost: relabel };
        let exact = exact_ged(&a, &b, &cost);
        prop_assert!((exact - brute_force_ged(&a, &b, &cost)).abs() < TOL);
        let bp = bipartite_ged(&a, &b, &cost);
        prop_assert!(bp >= exact - TOL);
        for refine in [Refine::Ipfp, Refine::Swap] {
            let r = bipartite_edit_path(&a, &b, &cost, refine).cost;
            prop_assert!(r >= exact - TOL && r <= bp + TOL);
        }
    }
}

/// A key-frame-like forest: rigid pieces joined by deformed bands (kinds mostly alternate along edges).
fn forest(rng: &mut SplitMix64, n: usize) -> KeyFrameGraph {
    let mut kinds = vec![NodeKind::Rigid];
    let mut edges = Vec::new();
    for i in 1..n {
        let parent = rng.below(i as u64) as usize;
        let flip = rng.next_f64() < 0.85;
        let pk = kinds[parent];
        kinds.push(if flip == (pk == NodeKind::Rigid) { NodeKind::Deformed } else { NodeKind::Rigid });
        if rng.next_f64() < 0.95 {
            edges.push([parent as u32, i as u32]);
        }
    }
    graph(&kinds, &edges)
}

/// Prints the quality figures DESIGN §2.9 asks for; asserts only the inequalities that must hold.
#[test]
fn quality_of_bipartite_and_refinements_printed() {
    let mut rng = SplitMix64::new(11);
    let cost = CostModel::default();
    let (mut ratio_sum, mut ratio_max, mut count) = (0.0, 1.0f64, 0);
    for _ in 0..60 {
        let (na, nb) = (3 + rng.below(5) as usize, 3 + rng.below(5) as usize);
        let (a, b) = (forest(&mut rng, na), forest(&mut rng, nb));
        let exact = exact_ged(&a, &b, &cost);
        if exact > 0.0 {
            let r = bipartite_ged(&a, &b, &cost) / exact;
            assert!(r >= 1.0 - TOL);
            ratio_sum += r;
            ratio_max = ratio_max.max(r);
            count += 1;
        }
    }
    eprintln!(
        "bipartite/exact on {count} small forest pairs (3-7 nodes): mean {:.3}, max {:.3}",
        ratio_sum / count as f64,
        ratio_max
    );
    let (mut bp_sum, mut ipfp_sum, mut swap_sum) = (0.0, 0.0, 0.0);
    for _ in 0..10 {
        let (na, nb) = (16 + rng.below(25) as usize, 16 + rng.below(25) as usize);
        let (a, b) = (forest(&mut rng, na), forest(&mut rng, nb));
        let bp = bipartite_ged(&a, &b, &cost);
        let ipfp = bipartite_edit_path(&a, &b, &cost, Refine::Ipfp).cost;
        let swap = bipartite_edit_path(&a, &b, &cost, Refine::Swap).cost;
        assert!(ipfp <= bp && swap <= bp);
        bp_sum += bp;
        ipfp_sum += ipfp;
        swap_sum += swap;
    }
    eprintln!(
        "16-40-node forests, 10 pairs: mean cost bipartite {:.1}, ipfp {:.1} ({:.3}x), swap {:.1} ({:.3}x)",
        bp_sum / 10.0,
        ipfp_sum / 10.0,
        ipfp_sum / bp_sum,
        swap_sum / 10.0,
        swap_sum / bp_sum
    );
}
