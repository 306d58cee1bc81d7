//! The distance cache over distinct graphs: [`GraphSet`] interns key-frame graphs by isomorphism class
//! (a Weisfeiler-Lehman colour-refinement hash, confirmed by an exact VF2 isomorphism test on node kinds
//! and edges), and [`distance_matrix`] computes each distinct pair once, in parallel over pairs (rayon).
//!
//! Only node kinds and edges define a class; triangle counts, areas and node order do not. This file
//! does not choose the GED method: that is [`super::Ged`].

use std::collections::{BTreeSet, HashMap};
use std::sync::atomic::{AtomicUsize, Ordering};

use petgraph::graph::{NodeIndex, UnGraph};

use super::{Compact, Ged};
use crate::graph::{KeyFrameGraph, NodeKind};

/// A progress callback `(done, total)`, called from worker threads (so it must be `Sync`).
pub type ProgressFn<'a> = dyn Fn(usize, usize) + Sync + 'a;

/// What a distance matrix cost: distinct graphs, distinct pairs computed, and how they were computed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct CacheStats {
    /// Isomorphism classes among the rows.
    pub distinct_rows: usize,
    /// Isomorphism classes among the columns.
    pub distinct_cols: usize,
    /// Distinct unordered pairs of distinct classes whose distance was computed.
    pub computed_pairs: usize,
    /// Matrix entries not computed on their own (repeats, mirrored pairs, same-class pairs).
    pub cache_hits: usize,
    /// Computed pairs that used the exact method.
    pub exact_pairs: usize,
    /// Computed pairs that used the bipartite method (refined if configured).
    pub bipartite_pairs: usize,
}

impl CacheStats {
    /// Share of matrix entries served from the cache (0 for an empty matrix).
    pub fn hit_rate(&self) -> f64 {
        let total = self.computed_pairs + self.cache_hits;
        if total == 0 { 0.0 } else { self.cache_hits as f64 / total as f64 }
    }
}

#[inline]
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn distinct_count(colours: &[u64]) -> usize {
    let mut s = colours.to_vec();
    s.sort_unstable();
    s.dedup();
    s.len()
}

/// Stable Weisfeiler-Lehman colours (isomorphism-invariant) and the graph hash built from them.
fn refine_colours(g: &Compact) -> (Vec<u64>, u64) {
    let n = g.n();
    let mut colours: Vec<u64> = g
        .kinds
        .iter()
        .map(|k| {
            mix(match k {
                NodeKind::Rigid => 1,
                NodeKind::Deformed => 2,
            })
        })
        .collect();
    let mut classes = distinct_count(&colours);
    let mut scratch = Vec::new();
    for _ in 0..n {
        let next: Vec<u64> = (0..n)
            .map(|v| {
                scratch.clear();
                scratch.extend(g.adj[v].iter().map(|&w| colours[w]));
                scratch.sort_unstable();
                scratch.iter().fold(mix(colours[v]), |h, &c| mix(h ^ c))
            })
            .collect();
        let next_classes = distinct_count(&next);
        colours = next;
        if next_classes == classes {
            break;
        }
        classes = next_classes;
    }
    let mut sorted = colours.clone();
    sorted.sort_unstable();
    let hash = sorted.iter().fold(mix(mix(n as u64) ^ g.edges as u64), |h, &c| mix(h ^ c));
    (colours, hash)
}

pub(crate) fn compact_hash(g: &Compact) -> u64 {
    refine_colours(g).1
}

/// The canonical hash of a graph's isomorphism class (node kinds and edges only): isomorphic graphs have
/// equal hashes; unequal graphs almost always differ (confirm with an isomorphism test).
pub fn canonical_hash(g: &KeyFrameGraph) -> u64 {
    compact_hash(&Compact::new(g))
}

fn coloured(g: &Compact, colours: &[u64]) -> UnGraph<u64, ()> {
    let mut out = UnGraph::with_capacity(g.n(), g.edges);
    for &c in colours {
        out.add_node(c);
    }
    for (v, list) in g.adj.iter().enumerate() {
        for &w in list.iter().filter(|&&w| w > v) {
            out.add_edge(NodeIndex::new(v), NodeIndex::new(w), ());
        }
    }
    out
}

fn isomorphic_coloured(a: &Compact, ca: &[u64], b: &Compact, cb: &[u64]) -> bool {
    if a.n() != b.n() || a.edges != b.edges {
        return false;
    }
    let (ga, gb) = (coloured(a, ca), coloured(b, cb));
    petgraph::algo::is_isomorphic_matching(&ga, &gb, |x, y| x == y, |_, _| true)
}

/// Exact isomorphism test on kinds and edges.
pub(crate) fn isomorphic(a: &Compact, b: &Compact) -> bool {
    let ((ca, ha), (cb, hb)) = (refine_colours(a), refine_colours(b));
    ha == hb && isomorphic_coloured(a, &ca, b, &cb)
}

/// Key-frame graphs interned by isomorphism class. Class ids are dense, in order of first insertion;
/// each class keeps its first-inserted graph as representative.
#[derive(Debug, Clone, Default)]
pub struct GraphSet {
    representatives: Vec<KeyFrameGraph>,
    compacts: Vec<Compact>,
    colours: Vec<Vec<u64>>,
    hashes: Vec<u64>,
    counts: Vec<usize>,
    by_hash: HashMap<u64, Vec<usize>>,
}

impl GraphSet {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    fn lookup(&self, c: &Compact, colours: &[u64], hash: u64) -> Option<usize> {
        self.by_hash
            .get(&hash)?
            .iter()
            .copied()
            .find(|&id| isomorphic_coloured(&self.compacts[id], &self.colours[id], c, colours))
    }

    /// The class of `g`, added if new; counts one more member either way.
    pub fn insert(&mut self, g: &KeyFrameGraph) -> usize {
        let c = Compact::new(g);
        let (colours, hash) = refine_colours(&c);
        if let Some(id) = self.lookup(&c, &colours, hash) {
            self.counts[id] += 1;
            return id;
        }
        let id = self.representatives.len();
        self.representatives.push(g.clone());
        self.compacts.push(c);
        self.colours.push(colours);
        self.hashes.push(hash);
        self.counts.push(1);
        self.by_hash.entry(hash).or_default().push(id);
        id
    }

    /// The class of `g` if the set has it.
    pub fn find(&self, g: &KeyFrameGraph) -> Option<usize> {
        let c = Compact::new(g);
        let (colours, hash) = refine_colours(&c);
        self.lookup(&c, &colours, hash)
    }

    /// Number of classes.
    pub fn len(&self) -> usize {
        self.representatives.len()
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.representatives.is_empty()
    }

    /// The representative graph of a class (`class < len()`).
    pub fn representative(&self, class: usize) -> &KeyFrameGraph {
        &self.representatives[class]
    }

    /// How many inserted graphs fell in a class.
    pub fn multiplicity(&self, class: usize) -> usize {
        self.counts[class]
    }

    /// Distance between two classes' representatives (0 for the same class) and whether it was exact.
    pub(crate) fn class_distance(&self, ged: &Ged, p: usize, q: usize) -> (f64, bool) {
        if p == q {
            return (0.0, ged.uses_exact(self.compacts[p].n(), self.compacts[q].n()));
        }
        ged.distance_compact(&self.compacts[p], self.hashes[p], &self.compacts[q], self.hashes[q])
    }

    /// Distance from an outside graph to a class representative, computed as [`Ged::distance`] does.
    pub(crate) fn distance_to(&self, ged: &Ged, g: &Compact, hash: u64, q: usize) -> f64 {
        ged.distance_compact(g, hash, &self.compacts[q], self.hashes[q]).0
    }

    /// Distances of many class pairs, in parallel (across the cluster's workers inside a cluster:
    /// [`crate::cluster::map_indexed`]), in the order given; `progress` gets `(done, total)`.
    pub(crate) fn pair_distances(
        &self,
        ged: &Ged,
        pairs: &[(usize, usize)],
        progress: Option<&ProgressFn<'_>>,
    ) -> Vec<(f64, bool)> {
        let done = AtomicUsize::new(0);
        let total = pairs.len();
        crate::cluster::map_indexed(pairs.len(), |i| {
            let (p, q) = pairs[i];
            let r = self.class_distance(ged, p, q);
            let k = done.fetch_add(1, Ordering::Relaxed) + 1;
            if let Some(f) = progress {
                f(k, total);
            }
            r
        })
    }
}

pub(crate) fn compact_and_hash(g: &KeyFrameGraph) -> (Compact, u64) {
    let c = Compact::new(g);
    let h = compact_hash(&c);
    (c, h)
}

/// The `rows × cols` matrix of [`Ged::distance`] (row-major), each distinct pair of isomorphism classes
/// computed once (in parallel), with what the cache saved.
pub fn distance_matrix(ged: &Ged, rows: &[&KeyFrameGraph], cols: &[&KeyFrameGraph]) -> (Vec<f64>, CacheStats) {
    distance_matrix_with_progress(ged, rows, cols, None)
}

/// [`distance_matrix`] with a progress callback over the distinct pairs.
pub fn distance_matrix_with_progress(
    ged: &Ged,
    rows: &[&KeyFrameGraph],
    cols: &[&KeyFrameGraph],
    progress: Option<&ProgressFn<'_>>,
) -> (Vec<f64>, CacheStats) {
    let mut set = GraphSet::new();
    let rc: Vec<usize> = rows.iter().map(|g| set.insert(g)).collect();
    let cc: Vec<usize> = cols.iter().map(|g| set.insert(g)).collect();
    let distinct = |v: &[usize]| v.iter().copied().collect::<BTreeSet<usize>>();
    let (dr, dc) = (distinct(&rc), distinct(&cc));
    let mut pairs = BTreeSet::new();
    for &p in &dr {
        for &q in &dc {
            if p != q {
                pairs.insert((p.min(q), p.max(q)));
            }
        }
    }
    let pairs: Vec<(usize, usize)> = pairs.into_iter().collect();
    let results = set.pair_distances(ged, &pairs, progress);
    let mut stats = CacheStats {
        distinct_rows: dr.len(),
        distinct_cols: dc.len(),
        computed_pairs: pairs.len(),
        cache_hits: (rows.len() * cols.len()).saturating_sub(pairs.len()),
        ..CacheStats::default()
    };
    let mut table: HashMap<(usize, usize), f64> = HashMap::with_capacity(pairs.len());
    for (&pair, &(d, exact)) in pairs.iter().zip(&results) {
        table.insert(pair, d);
        if exact {
            stats.exact_pairs += 1;
        } else {
            stats.bipartite_pairs += 1;
        }
    }
    let mut out = Vec::with_capacity(rows.len() * cols.len());
    for &p in &rc {
        for &q in &cc {
            out.push(if p == q { 0.0 } else { table[&(p.min(q), p.max(q))] });
        }
    }
    (out, stats)
}
