//! The bipartite approximation of graph edit distance (Riesen & Bunke 2009): one linear assignment over
//! the `(n1+n2) × (n1+n2)` matrix of node edit costs plus the cost of editing each node's star of
//! unlabelled edges (`|deg u − deg v|` for a substitution, the degree for a deletion or insertion), then
//! the true cost of the induced edit path, which is an upper bound of the exact distance.
//!
//! This file owns the cost matrix and the induced path; the solver is [`super::assignment`].

use super::{Compact, CostModel, EditPath, assignment::solve_assignment, path_cost};

/// A finite stand-in for "forbidden" in the assignment matrix (far above any real edit cost).
const FORBIDDEN: f64 = 1e12;

pub(crate) fn bipartite_path(a: &Compact, b: &Compact, cost: &CostModel) -> EditPath {
    let (n1, n2) = (a.n(), b.n());
    let n = n1 + n2;
    let mut c = vec![0.0f64; n * n];
    for i in 0..n1 {
        let row = &mut c[i * n..(i + 1) * n];
        let di = a.degree(i) as f64;
        for j in 0..n2 {
            row[j] = cost.substitution(a.kinds[i], b.kinds[j]) + (di - b.degree(j) as f64).abs();
        }
        for k in 0..n1 {
            row[n2 + k] = if k == i { 1.0 + di } else { FORBIDDEN };
        }
    }
    for k in 0..n2 {
        let row = &mut c[(n1 + k) * n..(n1 + k + 1) * n];
        for j in 0..n2 {
            row[j] = if j == k { 1.0 + b.degree(j) as f64 } else { FORBIDDEN };
        }
        // Dummy-to-dummy entries stay 0.
    }
    let assignment = solve_assignment(&c, n, n);
    let mapping: Vec<Option<usize>> = assignment[..n1].iter().map(|t| t.filter(|&j| j < n2)).collect();
    let cost = path_cost(a, b, &mapping, cost);
    EditPath { mapping, cost }
}
