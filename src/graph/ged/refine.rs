//! Refinements of a bipartite edit path (DESIGN §2.9). Both keep the best discrete path they see, starting
//! from the given one, so they only ever lower its true cost, which stays an upper bound of the exact GED.
//!
//! - [`ipfp`]: the integer-projected fixed point of Leordeanu et al. as used for GED by Bougleux et al.
//!   (2017): Frank-Wolfe on the quadratic-assignment form `f(X) = <L, X> − tr(A X B Xᵀ)` over partial
//!   matchings `X` (n1 × n2, row and column sums ≤ 1), where `L_ij = sub(i, j) − 2` is the change of node
//!   cost when `i` is substituted by `j` instead of deleted and inserted, and each preserved edge saves 2.
//!   Each step solves the linearised problem exactly (an assignment), which is a discrete path.
//! - [`swap_search`]: first-improvement local search over the mapping: move a node to a free target or to
//!   deletion, or swap the targets of two nodes, until no move lowers the cost.
//!
//! This file owns the two searches; costs are always re-evaluated by [`super::path_cost`].

use super::{Compact, CostModel, EditPath, assignment::solve_assignment, path_cost};

/// Iteration cap of IPFP (it usually converges in a handful of steps).
const IPFP_MAX_ITER: usize = 50;
/// Pass cap of the swap search (each pass tries every move once).
const SWAP_MAX_PASSES: usize = 100;

/// `L_ij`: node cost change when `i` is substituted by `j` rather than deleted and `j` inserted.
fn linear(a: &Compact, b: &Compact, cost: &CostModel, i: usize, t: Option<usize>) -> f64 {
    match t {
        Some(j) => cost.substitution(a.kinds[i], b.kinds[j]) - 2.0,
        None => 0.0,
    }
}

/// `A X B` for a dense `n1 × n2` matrix `x` (row-major), with `A`, `B` the adjacency matrices.
fn sandwich(a: &Compact, b: &Compact, x: &[f64], out: &mut [f64], tmp: &mut [f64]) {
    let (n1, n2) = (a.n(), b.n());
    tmp.fill(0.0);
    for i in 0..n1 {
        for &k in &a.adj[i] {
            let (src, dst) = (k * n2, i * n2);
            for j in 0..n2 {
                tmp[dst + j] += x[src + j];
            }
        }
    }
    for i in 0..n1 {
        for j in 0..n2 {
            out[i * n2 + j] = b.adj[j].iter().map(|&l| tmp[i * n2 + l]).sum();
        }
    }
}

/// The partial matching minimising `<g, Y>`: an assignment over `min(g, 0)`, keeping negative entries only.
fn linear_step(g: &[f64], n1: usize, n2: usize) -> Vec<Option<usize>> {
    let clipped: Vec<f64> = g.iter().map(|&v| v.min(0.0)).collect();
    let assignment = solve_assignment(&clipped, n1, n2);
    assignment.iter().enumerate().map(|(i, t)| t.filter(|&j| g[i * n2 + j] < 0.0)).collect()
}

/// IPFP refinement started from `start`; returns the best discrete path met (never worse than `start`).
pub(crate) fn ipfp(a: &Compact, b: &Compact, cost: &CostModel, start: EditPath) -> EditPath {
    let (n1, n2) = (a.n(), b.n());
    if n1 == 0 || n2 == 0 {
        return start;
    }
    let mut lin = vec![0.0; n1 * n2];
    for i in 0..n1 {
        for j in 0..n2 {
            lin[i * n2 + j] = linear(a, b, cost, i, Some(j));
        }
    }
    let mut x = vec![0.0; n1 * n2];
    for (i, t) in start.mapping.iter().enumerate() {
        if let Some(j) = *t {
            x[i * n2 + j] = 1.0;
        }
    }
    let mut best = start;
    let (mut grad, mut m, mut tmp, mut d) =
        (vec![0.0; n1 * n2], vec![0.0; n1 * n2], vec![0.0; n1 * n2], vec![0.0; n1 * n2]);
    for _ in 0..IPFP_MAX_ITER {
        sandwich(a, b, &x, &mut m, &mut tmp);
        for k in 0..n1 * n2 {
            grad[k] = lin[k] - 2.0 * m[k];
        }
        let y = linear_step(&grad, n1, n2);
        let c = path_cost(a, b, &y, cost);
        if c < best.cost {
            best = EditPath { mapping: y.clone(), cost: c };
        }
        d.copy_from_slice(&x);
        for v in d.iter_mut() {
            *v = -*v;
        }
        for (i, t) in y.iter().enumerate() {
            if let Some(j) = *t {
                d[i * n2 + j] += 1.0;
            }
        }
        let slope: f64 = grad.iter().zip(&d).map(|(g, d)| g * d).sum();
        if slope >= -1e-9 {
            break;
        }
        sandwich(a, b, &d, &mut m, &mut tmp);
        let curvature: f64 = -m.iter().zip(&d).map(|(m, d)| m * d).sum::<f64>();
        let t = if curvature > 1e-12 { (-slope / (2.0 * curvature)).min(1.0) } else { 1.0 };
        for (xv, dv) in x.iter_mut().zip(&d) {
            *xv += t * dv;
        }
    }
    // Project the continuous fixed point onto the nearest discrete matching as a last candidate.
    let neg: Vec<f64> = x.iter().map(|&v| -v).collect();
    let y = linear_step(&neg, n1, n2);
    let c = path_cost(a, b, &y, cost);
    if c < best.cost {
        best = EditPath { mapping: y, cost: c };
    }
    best
}

/// Edges incident to `nodes` (one or two nodes of `a`) preserved by `map`, each counted once.
fn local_preserved(a: &Compact, b: &Compact, map: &[Option<usize>], nodes: &[usize]) -> usize {
    let mut count = 0;
    for (idx, &x) in nodes.iter().enumerate() {
        let Some(jx) = map[x] else { continue };
        for &w in &a.adj[x] {
            if nodes[..idx].contains(&w) {
                continue; // already counted from the other side
            }
            if let Some(jw) = map[w] {
                count += usize::from(b.has_edge(jx, jw));
            }
        }
    }
    count
}

/// Swap local search started from `start`; never worse than `start`.
pub(crate) fn swap_search(a: &Compact, b: &Compact, cost: &CostModel, start: EditPath) -> EditPath {
    let (n1, n2) = (a.n(), b.n());
    let mut map = start.mapping.clone();
    let mut inv: Vec<Option<usize>> = vec![None; n2];
    for (i, t) in map.iter().enumerate() {
        if let Some(j) = *t {
            inv[j] = Some(i);
        }
    }
    for _ in 0..SWAP_MAX_PASSES {
        let mut improved = false;
        for i in 0..n1 {
            for target in (0..n2).map(Some).chain(std::iter::once(None)) {
                let old = map[i];
                if target == old {
                    continue;
                }
                let partner = target.and_then(|j| inv[j]);
                let touched: &[usize] = match partner {
                    Some(k) => &[i, k],
                    None => &[i],
                };
                let before_p = local_preserved(a, b, &map, touched);
                let mut before_l = linear(a, b, cost, i, old);
                let mut after_l = linear(a, b, cost, i, target);
                if let Some(k) = partner {
                    before_l += linear(a, b, cost, k, target);
                    after_l += linear(a, b, cost, k, old);
                    map[k] = old;
                }
                map[i] = target;
                let after_p = local_preserved(a, b, &map, touched);
                let delta = (after_l - before_l) - 2.0 * (after_p as f64 - before_p as f64);
                if delta < -1e-12 {
                    if let Some(j) = old {
                        inv[j] = partner;
                    }
                    if let Some(j) = target {
                        inv[j] = Some(i);
                    }
                    improved = true;
                } else {
                    map[i] = old;
                    if let Some(k) = partner {
                        map[k] = target;
                    }
                }
            }
        }
        if !improved {
            break;
        }
    }
    let c = path_cost(a, b, &map, cost);
    if c < start.cost { EditPath { mapping: map, cost: c } } else { start }
}
