//! Exact graph edit distance by depth-first branch-and-bound over node mappings.
//!
//! Nodes of the first graph are taken in a connectivity-first order and each is substituted by a free
//! node of the second graph or deleted; the remaining second-graph nodes are inserted at the leaf. The
//! cost of a partial path counts every node edit done and every edge whose two endpoints are decided.
//! The lower bound of the rest adds two independent admissible parts: the optimal node cost of matching
//! the remaining kind multisets, and `|E1r − E2r|`, the difference between the edges still touching
//! undecided nodes on either side (each can be preserved at most once). The search starts from the
//! bipartite path refined by swap search, so it only has to prove optimality or find a better path.
//!
//! The search can be given a work bound (a number of search nodes expanded): when it runs out, the best
//! path found so far is returned (never worse than the refined bipartite start, so an upper bound) and
//! flagged as not proven optimal. Counting nodes rather than time keeps results deterministic.
//!
//! This file owns the search only; the cost of the final path is recomputed by [`super::path_cost`].

use super::{Compact, CostModel, EditPath, bipartite::bipartite_path, path_cost, refine::swap_search};
use crate::graph::NodeKind;

/// Pruning slack: partial costs are float sums of 1 and `relabel_cost`.
const SLACK: f64 = 1e-9;

fn kind_index(k: NodeKind) -> usize {
    match k {
        NodeKind::Rigid => 0,
        NodeKind::Deformed => 1,
    }
}

/// Optimal cost of editing a multiset of kinds `ra` into `rb` (counts per kind), node costs only.
fn node_bound(ra: [usize; 2], rb: [usize; 2], relabel: f64) -> f64 {
    let same = ra[0].min(rb[0]) + ra[1].min(rb[1]);
    let ea = ra[0] + ra[1] - same;
    let eb = rb[0] + rb[1] - same;
    let x = ea.min(eb);
    x as f64 * relabel.min(2.0) + (ea.max(eb) - x) as f64
}

struct Search<'g> {
    a: &'g Compact,
    b: &'g Compact,
    relabel: f64,
    order: Vec<usize>,
    /// `rest_kinds[d]`: kind counts of `order[d..]`.
    rest_kinds: Vec<[usize; 2]>,
    /// `rest_edges[d]`: edges of `a` with an endpoint in `order[d..]`.
    rest_edges: Vec<usize>,
    map: Vec<Option<usize>>,
    used: Vec<bool>,
    free_kinds: [usize; 2],
    /// Edges of `b` whose two endpoints are used.
    b_decided: usize,
    best: f64,
    best_map: Vec<Option<usize>>,
    /// Search nodes that may still be expanded.
    budget: u64,
    /// Whether the budget ran out (the result is then not proven optimal).
    exhausted: bool,
}

impl Search<'_> {
    fn bound(&self, depth: usize, b_decided: usize, free_kinds: [usize; 2]) -> f64 {
        let e1 = self.rest_edges[depth];
        let e2 = self.b.edges - b_decided;
        node_bound(self.rest_kinds[depth], free_kinds, self.relabel) + e1.abs_diff(e2) as f64
    }

    /// Cost of deciding `u = order[depth]` as `target`, given the decisions of `order[..depth]`.
    fn step_cost(&self, depth: usize, target: Option<usize>) -> f64 {
        let u = self.order[depth];
        let mut c = match target {
            Some(j) => {
                if self.a.kinds[u] == self.b.kinds[j] {
                    0.0
                } else {
                    self.relabel
                }
            }
            None => 1.0,
        };
        let mut edges = 0usize;
        for &w in &self.order[..depth] {
            let ea = self.a.has_edge(u, w);
            let eb = match (target, self.map[w]) {
                (Some(j), Some(l)) => self.b.has_edge(j, l),
                _ => false,
            };
            edges += usize::from(ea != eb);
        }
        c += edges as f64;
        c
    }

    fn dfs(&mut self, depth: usize, g: f64) {
        if self.budget == 0 {
            self.exhausted = true;
            return;
        }
        self.budget -= 1;
        if depth == self.order.len() {
            let free = self.used.iter().filter(|u| !**u).count();
            let total = g + free as f64 + (self.b.edges - self.b_decided) as f64;
            if total < self.best - SLACK {
                self.best = total;
                self.best_map.clone_from(&self.map);
            }
            return;
        }
        let u = self.order[depth];
        let mut candidates: Vec<(f64, Option<usize>, usize)> = Vec::with_capacity(self.b.n() + 1);
        for j in (0..self.b.n()).filter(|&j| !self.used[j]) {
            let step = self.step_cost(depth, Some(j));
            let newly = self.b.adj[j].iter().filter(|&&l| self.used[l]).count();
            let mut fk = self.free_kinds;
            fk[kind_index(self.b.kinds[j])] -= 1;
            let f = g + step + self.bound(depth + 1, self.b_decided + newly, fk);
            candidates.push((f, Some(j), newly));
        }
        let step = self.step_cost(depth, None);
        let f = g + step + self.bound(depth + 1, self.b_decided, self.free_kinds);
        candidates.push((f, None, 0));
        candidates.sort_by(|x, y| x.0.total_cmp(&y.0));
        for (f, target, newly) in candidates {
            if f >= self.best - SLACK {
                break;
            }
            let step = self.step_cost(depth, target);
            self.map[u] = target;
            if let Some(j) = target {
                self.used[j] = true;
                self.free_kinds[kind_index(self.b.kinds[j])] -= 1;
                self.b_decided += newly;
            }
            self.dfs(depth + 1, g + step);
            if let Some(j) = target {
                self.used[j] = false;
                self.free_kinds[kind_index(self.b.kinds[j])] += 1;
                self.b_decided -= newly;
            }
            self.map[u] = None;
        }
    }
}

/// Connectivity-first order: the node with most neighbours already ordered next (ties: higher degree,
/// then lower index), so that edge costs are decided early.
fn search_order(a: &Compact) -> Vec<usize> {
    let n = a.n();
    let mut placed = vec![false; n];
    let mut links = vec![0usize; n];
    let mut order = Vec::with_capacity(n);
    for _ in 0..n {
        let next = (0..n).filter(|&v| !placed[v]).max_by(|&x, &y| {
            (links[x], a.degree(x), std::cmp::Reverse(x)).cmp(&(links[y], a.degree(y), std::cmp::Reverse(y)))
        });
        let Some(v) = next else { break };
        placed[v] = true;
        order.push(v);
        for &w in &a.adj[v] {
            links[w] += 1;
        }
    }
    order
}

pub(crate) fn exact_path(a: &Compact, b: &Compact, cost: &CostModel) -> EditPath {
    exact_path_bounded(a, b, cost, u64::MAX).0
}

/// [`exact_path`] expanding at most `budget` search nodes; the flag says whether the search finished
/// (the path is optimal) or ran out (the path is the best found, an upper bound).
pub(crate) fn exact_path_bounded(a: &Compact, b: &Compact, cost: &CostModel, budget: u64) -> (EditPath, bool) {
    let start = swap_search(a, b, cost, bipartite_path(a, b, cost));
    let order = search_order(a);
    let n1 = a.n();
    let mut rest_kinds = vec![[0usize; 2]; n1 + 1];
    let mut rest_edges = vec![0usize; n1 + 1];
    let mut position = vec![0usize; n1];
    for (d, &v) in order.iter().enumerate() {
        position[v] = d;
    }
    for d in (0..n1).rev() {
        let v = order[d];
        let mut k = rest_kinds[d + 1];
        k[kind_index(a.kinds[v])] += 1;
        rest_kinds[d] = k;
        // Edges to later nodes are already counted in `rest_edges[d + 1]`; those to earlier ones are new.
        let to_earlier = a.adj[v].iter().filter(|&&w| position[w] < d).count();
        rest_edges[d] = rest_edges[d + 1] + to_earlier;
    }
    let mut free_kinds = [0usize; 2];
    for &k in &b.kinds {
        free_kinds[kind_index(k)] += 1;
    }
    let mut s = Search {
        a,
        b,
        relabel: cost.relabel_cost,
        order,
        rest_kinds,
        rest_edges,
        map: vec![None; n1],
        used: vec![false; b.n()],
        free_kinds,
        b_decided: 0,
        best: start.cost,
        best_map: start.mapping.clone(),
        budget,
        exhausted: false,
    };
    s.dfs(0, 0.0);
    let finished = !s.exhausted;
    let mapping = s.best_map;
    let cost = path_cost(a, b, &mapping, cost);
    (EditPath { mapping, cost }, finished)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::{KeyFrameGraph, NodeKind};

    fn ring(n: u32, chord: u32) -> Compact {
        let kinds: Vec<NodeKind> =
            (0..n).map(|i| if i % 3 == 0 { NodeKind::Rigid } else { NodeKind::Deformed }).collect();
        let mut edges: Vec<[u32; 2]> = (0..n).map(|i| [i, (i + 1) % n]).collect();
        edges.extend((0..n).step_by(2).map(|i| [i, (i + chord) % n]));
        edges.retain(|e| e[0] != e[1]);
        Compact::new(&KeyFrameGraph::from_kinds(&kinds, &edges))
    }

    /// The documented claim of `EXACT_NODE_BUDGET`: pairs within `auto`'s default 8 nodes always finish.
    #[test]
    fn pairs_of_up_to_eight_nodes_finish_within_the_budget() {
        let mut rng = crate::rng::SplitMix64::new(3);
        let cost = CostModel { relabel_cost: 1.0 };
        for case in 0..300 {
            let graph = |rng: &mut crate::rng::SplitMix64| {
                let n = 1 + (rng.uniform(0.0, 8.0) as u32).min(7);
                let kinds: Vec<NodeKind> = (0..n)
                    .map(|_| if rng.uniform(0.0, 1.0) < 0.5 { NodeKind::Rigid } else { NodeKind::Deformed })
                    .collect();
                let density = rng.uniform(0.1, 0.9);
                let mut edges = Vec::new();
                for i in 0..n {
                    for j in i + 1..n {
                        if rng.uniform(0.0, 1.0) < density {
                            edges.push([i, j]);
                        }
                    }
                }
                Compact::new(&KeyFrameGraph::from_kinds(&kinds, &edges))
            };
            let (a, b) = (graph(&mut rng), graph(&mut rng));
            let (_, finished) = exact_path_bounded(&a, &b, &cost, crate::graph::ged::EXACT_NODE_BUDGET);
            assert!(finished, "case {case}: {} and {} nodes", a.n(), b.n());
        }
    }

    #[test]
    fn a_bounded_search_stops_with_an_upper_bound_and_says_so() {
        let cost = CostModel { relabel_cost: 1.0 };
        let (a, b) = (ring(14, 3), ring(14, 5));
        let start = swap_search(&a, &b, &cost, bipartite_path(&a, &b, &cost));
        let (bounded, finished) = exact_path_bounded(&a, &b, &cost, 1_000);
        assert!(!finished);
        assert!(bounded.cost <= start.cost + 1e-12);
        let (small_a, small_b) = (ring(6, 2), ring(6, 3));
        let (full, finished) = exact_path_bounded(&small_a, &small_b, &cost, 1_000_000);
        assert!(finished);
        assert_eq!(full.cost, exact_path(&small_a, &small_b, &cost).cost);
    }
}
