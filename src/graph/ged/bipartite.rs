//! The bipartite approximation of graph edit distance (Riesen & Bunke 2009): one linear assignment over
//! the `(n1+n2) × (n1+n2)` matrix of node edit costs plus half the cost of editing each node's star of
//! edges (for a substitution, the difference of the neighbour counts per neighbour kind; for a deletion or
//! insertion, the degree), then the true cost of the induced edit path, an upper bound of the exact
//! distance. Counting star edges per neighbour kind (instead of the plain `|deg u − deg v|`) breaks the
//! many ties of key-frame forests: on small forests it lowered the mean bipartite/exact ratio from 1.59
//! to 1.37 (`cargo test --test ged quality -- --nocapture`).
//!
//! This file owns the cost matrix and the induced path; the solver is [`super::assignment`].

use super::{Compact, CostModel, EditPath, assignment::solve_assignment, path_cost};

/// A finite stand-in for "forbidden" in the assignment matrix (far above any real edit cost).
const FORBIDDEN: f64 = 1e12;
/// Weight of the star (local edge) costs: each edge lies in two stars, so half of it is charged to each.
const EDGE_WEIGHT: f64 = 0.5;

pub(crate) fn bipartite_path(a: &Compact, b: &Compact, cost: &CostModel) -> EditPath {
    let (n1, n2) = (a.n(), b.n());
    let n = n1 + n2;
    let mut c = vec![0.0f64; n * n];
    for i in 0..n1 {
        let row = &mut c[i * n..(i + 1) * n];
        let di = a.degree(i) as f64;
        for (j, entry) in row[..n2].iter_mut().enumerate() {
            *entry = cost.substitution(a.kinds[i], b.kinds[j]) + EDGE_WEIGHT * star_distance(a, i, b, j);
        }
        for k in 0..n1 {
            row[n2 + k] = if k == i { 1.0 + EDGE_WEIGHT * di } else { FORBIDDEN };
        }
    }
    for k in 0..n2 {
        let row = &mut c[(n1 + k) * n..(n1 + k + 1) * n];
        for (j, entry) in row[..n2].iter_mut().enumerate() {
            *entry = if j == k { 1.0 + EDGE_WEIGHT * b.degree(j) as f64 } else { FORBIDDEN };
        }
        // Dummy-to-dummy entries stay 0.
    }
    let assignment = solve_assignment(&c, n, n);
    let mapping: Vec<Option<usize>> = assignment[..n1].iter().map(|t| t.filter(|&j| j < n2)).collect();
    let cost = path_cost(a, b, &mapping, cost);
    EditPath { mapping, cost }
}

/// Edit cost of the star of `i` into the star of `j`: edges are unlabelled, but a neighbour of the other
/// kind can only be matched through a relabelling, so edges are counted per neighbour kind.
fn star_distance(a: &Compact, i: usize, b: &Compact, j: usize) -> f64 {
    let count = |g: &Compact, v: usize| {
        let deformed = g.adj[v].iter().filter(|&&w| g.kinds[w] == crate::graph::NodeKind::Deformed).count();
        (g.adj[v].len() - deformed, deformed)
    };
    let ((ra, da), (rb, db)) = (count(a, i), count(b, j));
    (ra.abs_diff(rb) + da.abs_diff(db)) as f64
}
