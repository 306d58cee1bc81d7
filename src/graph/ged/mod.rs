//! Graph edit distance between key-frame graphs (DESIGN §2.6, §2.9): the cost model, the exact
//! branch-and-bound, the bipartite approximation of Riesen & Bunke with its optional refinements
//! (IPFP, swap local search), size normalisation, and the distance cache over isomorphism classes.
//!
//! Only a node's `kind` and the edge structure matter here; triangle counts and areas are ignored.
//! This module does not embed, cluster or store anything: that is [`crate::codebook`].
//!
//! Every method returns the cost of a concrete edit path (a partial injective node mapping), computed
//! by [`edit_path_cost`] from integer counts, so the exact value is an exact optimum and the bipartite
//! and refined values are upper bounds of it by construction.

mod assignment;
mod bipartite;
mod cache;
mod exact;
mod refine;

pub use assignment::solve_assignment;
pub(crate) use cache::compact_and_hash;
pub use cache::{CacheStats, GraphSet, ProgressFn, canonical_hash, distance_matrix, distance_matrix_with_progress};

use crate::config::GedSettings;
use crate::graph::{KeyFrameGraph, NodeKind};

/// Costs of the edit operations: node and edge insertion/deletion cost 1, substitution of a node by one
/// of the same kind 0, by one of the other kind `relabel_cost`. Edges carry no labels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CostModel {
    /// Substitution cost between a deformed and a rigid node (0 = purely structural distance).
    pub relabel_cost: f64,
}

impl Default for CostModel {
    fn default() -> Self {
        Self { relabel_cost: 1.0 }
    }
}

impl CostModel {
    /// Substitution cost between nodes of kinds `a` and `b`.
    #[inline]
    pub fn substitution(&self, a: NodeKind, b: NodeKind) -> f64 {
        if a == b { 0.0 } else { self.relabel_cost }
    }
}

/// Search nodes the exact method may expand for one pair inside [`Ged`], whatever the configuration or
/// a library file says: beyond it the best path found so far is used (an upper bound, never worse than
/// the refined bipartite path the search starts from) and the pair counts as not exact. Graphs of up to
/// `auto`'s default 8 nodes finish far below it; a library edited to `method = "exact"` over large
/// graphs stays bounded (about 10 ms a pair).
pub const EXACT_NODE_BUDGET: u64 = 200_000;

/// Which algorithm [`Ged`] uses for a pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GedMethod {
    /// Exact branch-and-bound for every pair (exponential: small graphs only).
    Exact,
    /// The bipartite upper bound (optionally refined) for every pair.
    Bipartite,
    /// Exact when both graphs have at most this many nodes, bipartite otherwise.
    Auto {
        /// Size limit of the exact method.
        exact_max_nodes: usize,
    },
}

/// Refinement of the bipartite edit path (DESIGN §2.9); each only ever lowers its cost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refine {
    /// The plain bipartite path (Riesen & Bunke).
    None,
    /// Integer-projected fixed point (Frank-Wolfe on the quadratic-assignment form), started from BP.
    Ipfp,
    /// Local search over the node mapping (reassign or swap targets) until no move improves.
    Swap,
}

/// Normalisation of a distance (DESIGN §2.9).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Normalize {
    /// The raw edit cost (the paper).
    None,
    /// Divided by `|V1|+|V2|+|E1|+|E2|` (0 for two empty graphs).
    Size,
}

/// A `[ged]` setting that cannot be used (the names of methods, refinements and normalisations are typed in
/// [`crate::config`], so only numbers can be wrong here).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GedError {
    /// `ged.relabel_cost` is negative or not finite.
    #[error("ged.relabel_cost = {0}: expected a finite number >= 0")]
    BadRelabelCost(f64),
}

/// An edit path given by its node mapping: `mapping[i] = Some(j)` substitutes node `i` of the first graph
/// by node `j` of the second, `None` deletes it; second-graph nodes that no one maps to are inserted.
#[derive(Debug, Clone, PartialEq)]
pub struct EditPath {
    /// Node mapping from the first graph into the second (injective on the `Some` entries).
    pub mapping: Vec<Option<usize>>,
    /// Cost of the edit path under the cost model ([`edit_path_cost`]).
    pub cost: f64,
}

/// A compact form of a key-frame graph for the GED kernels: kinds, adjacency lists and matrix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Compact {
    pub(crate) kinds: Vec<NodeKind>,
    pub(crate) adj: Vec<Vec<usize>>,
    /// Row-major `n × n` adjacency matrix.
    pub(crate) mat: Vec<bool>,
    pub(crate) edges: usize,
}

impl Compact {
    pub(crate) fn new(g: &KeyFrameGraph) -> Self {
        Self::from_parts(g.kinds(), &g.edges())
    }

    pub(crate) fn from_parts(kinds: Vec<NodeKind>, edges: &[[u32; 2]]) -> Self {
        let n = kinds.len();
        let mut adj = vec![Vec::new(); n];
        let mut mat = vec![false; n * n];
        let mut count = 0;
        for &[a, b] in edges {
            let (a, b) = (a as usize, b as usize);
            if a == b || a >= n || b >= n || mat[a * n + b] {
                continue;
            }
            mat[a * n + b] = true;
            mat[b * n + a] = true;
            adj[a].push(b);
            adj[b].push(a);
            count += 1;
        }
        for l in &mut adj {
            l.sort_unstable();
        }
        Self { kinds, adj, mat, edges: count }
    }

    #[inline]
    pub(crate) fn n(&self) -> usize {
        self.kinds.len()
    }

    #[inline]
    pub(crate) fn has_edge(&self, a: usize, b: usize) -> bool {
        self.mat[a * self.n() + b]
    }

    #[inline]
    pub(crate) fn degree(&self, a: usize) -> usize {
        self.adj[a].len()
    }
}

/// The cost of the edit path given by `mapping` (see [`EditPath`]) from `a` to `b`. Counted in integers
/// (insertions/deletions, relabellings) and combined once, so that equal paths give bit-equal costs.
/// Out-of-range or repeated targets are not a valid path: the result is then `f64::INFINITY`.
pub fn edit_path_cost(a: &KeyFrameGraph, b: &KeyFrameGraph, mapping: &[Option<usize>], cost: &CostModel) -> f64 {
    path_cost(&Compact::new(a), &Compact::new(b), mapping, cost)
}

pub(crate) fn path_cost(a: &Compact, b: &Compact, mapping: &[Option<usize>], cost: &CostModel) -> f64 {
    if mapping.len() != a.n() {
        return f64::INFINITY;
    }
    let mut used = vec![false; b.n()];
    let (mut indel, mut relabel) = (0u64, 0u64);
    for (i, t) in mapping.iter().enumerate() {
        match *t {
            Some(j) => {
                if j >= b.n() || used[j] {
                    return f64::INFINITY;
                }
                used[j] = true;
                relabel += u64::from(a.kinds[i] != b.kinds[j]);
            }
            None => indel += 1,
        }
    }
    indel += used.iter().filter(|u| !**u).count() as u64;
    let mut preserved = 0u64;
    for (i, list) in a.adj.iter().enumerate() {
        for &k in list.iter().filter(|&&k| k > i) {
            if let (Some(j), Some(l)) = (mapping[i], mapping[k]) {
                preserved += u64::from(b.has_edge(j, l));
            }
        }
    }
    indel += (a.edges + b.edges) as u64 - 2 * preserved;
    combine(indel, relabel, cost)
}

#[inline]
pub(crate) fn combine(indel: u64, relabel: u64, cost: &CostModel) -> f64 {
    if relabel == 0 { indel as f64 } else { indel as f64 + relabel as f64 * cost.relabel_cost }
}

/// Exact graph edit distance (branch-and-bound, exponential in the worst case: meant for graphs of up to
/// about ten nodes). Symmetric, zero exactly on isomorphic graphs (kinds matter when `relabel_cost > 0`).
pub fn exact_ged(a: &KeyFrameGraph, b: &KeyFrameGraph, cost: &CostModel) -> f64 {
    exact::exact_path(&Compact::new(a), &Compact::new(b), cost).cost
}

/// The optimal edit path of [`exact_ged`].
pub fn exact_edit_path(a: &KeyFrameGraph, b: &KeyFrameGraph, cost: &CostModel) -> EditPath {
    exact::exact_path(&Compact::new(a), &Compact::new(b), cost)
}

/// The bipartite approximation of Riesen & Bunke: a linear assignment over node costs plus local edge
/// costs, then the true cost of the induced edit path (an upper bound of [`exact_ged`]).
pub fn bipartite_ged(a: &KeyFrameGraph, b: &KeyFrameGraph, cost: &CostModel) -> f64 {
    bipartite::bipartite_path(&Compact::new(a), &Compact::new(b), cost).cost
}

/// The edit path of [`bipartite_ged`], optionally refined; the refined cost is never above the plain one.
pub fn bipartite_edit_path(a: &KeyFrameGraph, b: &KeyFrameGraph, cost: &CostModel, refine: Refine) -> EditPath {
    let (a, b) = (Compact::new(a), Compact::new(b));
    refined_path(&a, &b, cost, refine)
}

pub(crate) fn refined_path(a: &Compact, b: &Compact, cost: &CostModel, refine: Refine) -> EditPath {
    let start = bipartite::bipartite_path(a, b, cost);
    match refine {
        Refine::None => start,
        Refine::Ipfp => refine::ipfp(a, b, cost, start),
        Refine::Swap => refine::swap_search(a, b, cost, start),
    }
}

/// Graph edit distance as configured by `[ged]`: method (auto/exact/bipartite), refinement and
/// normalisation. [`Ged::distance`] is symmetric and exactly zero on isomorphic graphs for every method.
#[derive(Debug, Clone, PartialEq)]
pub struct Ged {
    /// Edit costs.
    pub cost: CostModel,
    /// Algorithm choice.
    pub method: GedMethod,
    /// Refinement of bipartite paths.
    pub refine: Refine,
    /// Normalisation of the result.
    pub normalize: Normalize,
}

impl Ged {
    /// Reads `[ged]`; an unknown option or a bad cost is an error naming the key.
    pub fn new(settings: &GedSettings) -> Result<Self, GedError> {
        use crate::config::{GedMethodSetting, GedNormalize, GedRefine};
        let method = match settings.method {
            GedMethodSetting::Exact => GedMethod::Exact,
            GedMethodSetting::Bipartite => GedMethod::Bipartite,
            GedMethodSetting::Auto => GedMethod::Auto { exact_max_nodes: settings.exact_max_nodes },
        };
        let refine = match settings.refine {
            GedRefine::None => Refine::None,
            GedRefine::Ipfp => Refine::Ipfp,
            GedRefine::Swap => Refine::Swap,
        };
        let normalize = match settings.normalize {
            GedNormalize::None => Normalize::None,
            GedNormalize::Size => Normalize::Size,
        };
        if !(settings.relabel_cost.is_finite() && settings.relabel_cost >= 0.0) {
            return Err(GedError::BadRelabelCost(settings.relabel_cost));
        }
        Ok(Self { cost: CostModel { relabel_cost: settings.relabel_cost }, method, refine, normalize })
    }

    /// Whether a pair of graphs of these sizes is computed exactly.
    pub fn uses_exact(&self, nodes_a: usize, nodes_b: usize) -> bool {
        match self.method {
            GedMethod::Exact => true,
            GedMethod::Bipartite => false,
            GedMethod::Auto { exact_max_nodes } => nodes_a <= exact_max_nodes && nodes_b <= exact_max_nodes,
        }
    }

    /// The configured distance between `a` and `b`.
    pub fn distance(&self, a: &KeyFrameGraph, b: &KeyFrameGraph) -> f64 {
        let (ca, cb) = (Compact::new(a), Compact::new(b));
        let (ha, hb) = (cache::compact_hash(&ca), cache::compact_hash(&cb));
        self.distance_compact(&ca, ha, &cb, hb).0
    }

    /// Distance between two compact graphs with their canonical hashes, and whether it was exact.
    /// Pairs are put in a canonical order (by size, then hash) so that the result is bit-for-bit symmetric.
    pub(crate) fn distance_compact(&self, a: &Compact, ha: u64, b: &Compact, hb: u64) -> (f64, bool) {
        let exact = self.uses_exact(a.n(), b.n());
        let finished = std::cell::Cell::new(true);
        let one_way = |x: &Compact, y: &Compact| {
            if exact {
                let (path, done) = exact::exact_path_bounded(x, y, &self.cost, EXACT_NODE_BUDGET);
                finished.set(finished.get() && done);
                path.cost
            } else {
                refined_path(x, y, &self.cost, self.refine).cost
            }
        };
        let (ka, kb) = ((a.n(), a.edges, ha), (b.n(), b.edges, hb));
        let raw = if ka < kb {
            one_way(a, b)
        } else if kb < ka {
            one_way(b, a)
        } else if cache::isomorphic(a, b) {
            0.0
        } else {
            one_way(a, b).min(one_way(b, a))
        };
        (self.normalized(raw, a, b), exact && finished.get())
    }

    fn normalized(&self, raw: f64, a: &Compact, b: &Compact) -> f64 {
        match self.normalize {
            Normalize::None => raw,
            Normalize::Size => {
                let size = a.n() + b.n() + a.edges + b.edges;
                if size == 0 { 0.0 } else { raw / size as f64 }
            }
        }
    }
}
