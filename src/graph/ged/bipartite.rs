//! The bipartite approximation of graph edit distance (Riesen & Bunke 2009): one linear assignment over
//! the `(n1+n2) × (n1+n2)` matrix of node edit costs (solved on its equivalent `n1 × n2` core) plus half
//! the cost of editing each node's star of edges (for a substitution, the difference of the neighbour
//! counts per neighbour kind; for a deletion or insertion, the degree), then the true cost of the induced
//! edit path, an upper bound of the exact distance. Counting star edges per neighbour kind (instead of the
//! plain `|deg u − deg v|`) breaks the many ties of key-frame forests: on small forests it lowered the mean
//! bipartite/exact ratio from 1.59 to 1.37, and solving the assignment on its `n1 × n2` core (other
//! tie-breaks) gives 1.34 (`cargo test --test ged quality -- --nocapture`).
//!
//! This file owns the cost matrix and the induced path; the solver is [`super::assignment`].

use super::{Compact, CostModel, EditPath, assignment::solve_assignment, path_cost};

/// Weight of the star (local edge) costs: each edge lies in two stars, so half of it is charged to each.
const EDGE_WEIGHT: f64 = 0.5;

pub(crate) fn bipartite_path(a: &Compact, b: &Compact, cost: &CostModel) -> EditPath {
    let (n1, n2) = (a.n(), b.n());
    // The square (n1+n2)² assignment of Riesen & Bunke, solved on its n1 × n2 core: with del(i) and ins(j)
    // the costs of deleting i and inserting j, a partial matching M costs Σ del + Σ ins + Σ_M c'(i, j) with
    // c' = c − del − ins, so the best one is a rectangular assignment over min(c', 0), keeping the pairs whose
    // c' ≤ 0 (a row sent where c' > 0 is better deleted). Same optimum, about (1 + n2/n1)² times less work.
    let del: Vec<f64> = (0..n1).map(|i| 1.0 + EDGE_WEIGHT * a.degree(i) as f64).collect();
    let ins: Vec<f64> = (0..n2).map(|j| 1.0 + EDGE_WEIGHT * b.degree(j) as f64).collect();
    let mut reduced = vec![0.0f64; n1 * n2];
    for i in 0..n1 {
        for j in 0..n2 {
            let c = cost.substitution(a.kinds[i], b.kinds[j]) + EDGE_WEIGHT * star_distance(a, i, b, j);
            reduced[i * n2 + j] = c - del[i] - ins[j];
        }
    }
    let clamped: Vec<f64> = reduced.iter().map(|&c| c.min(0.0)).collect();
    let assignment = solve_assignment(&clamped, n1, n2);
    let mapping: Vec<Option<usize>> =
        assignment.iter().enumerate().map(|(i, t)| t.filter(|&j| reduced[i * n2 + j] <= 0.0)).collect();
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::NodeKind;
    use crate::rng::SplitMix64;

    /// The textbook `(n1+n2)²` Riesen-Bunke matrix and its optimal assignment value.
    fn square_optimum(a: &Compact, b: &Compact, cost: &CostModel) -> f64 {
        const FORBIDDEN: f64 = 1e12;
        let (n1, n2) = (a.n(), b.n());
        let n = n1 + n2;
        let mut c = vec![0.0f64; n * n];
        for i in 0..n1 {
            for j in 0..n2 {
                c[i * n + j] = cost.substitution(a.kinds[i], b.kinds[j]) + EDGE_WEIGHT * star_distance(a, i, b, j);
            }
            for k in 0..n1 {
                c[i * n + n2 + k] = if k == i { 1.0 + EDGE_WEIGHT * a.degree(i) as f64 } else { FORBIDDEN };
            }
        }
        for k in 0..n2 {
            for j in 0..n2 {
                c[(n1 + k) * n + j] = if j == k { 1.0 + EDGE_WEIGHT * b.degree(j) as f64 } else { FORBIDDEN };
            }
        }
        let assignment = solve_assignment(&c, n, n);
        assignment.iter().enumerate().map(|(r, col)| c[r * n + col.expect("square")]).sum()
    }

    /// The value of a partial matching under the same node costs.
    fn matching_value(a: &Compact, b: &Compact, mapping: &[Option<usize>], cost: &CostModel) -> f64 {
        let mut used = vec![false; b.n()];
        let mut v = 0.0;
        for (i, m) in mapping.iter().enumerate() {
            match m {
                Some(j) => {
                    used[*j] = true;
                    v += cost.substitution(a.kinds[i], b.kinds[*j]) + EDGE_WEIGHT * star_distance(a, i, b, *j);
                }
                None => v += 1.0 + EDGE_WEIGHT * a.degree(i) as f64,
            }
        }
        for (j, u) in used.iter().enumerate() {
            if !u {
                v += 1.0 + EDGE_WEIGHT * b.degree(j) as f64;
            }
        }
        v
    }

    fn random_graph(rng: &mut SplitMix64) -> Compact {
        let n = rng.below(12) as usize;
        let kinds = (0..n).map(|_| if rng.below(2) == 0 { NodeKind::Rigid } else { NodeKind::Deformed }).collect();
        let mut edges = Vec::new();
        for a in 0..n as u32 {
            for b in a + 1..n as u32 {
                if rng.below(3) == 0 {
                    edges.push([a, b]);
                }
            }
        }
        Compact::from_parts(kinds, &edges)
    }

    #[test]
    fn the_reduced_assignment_reaches_the_square_optimum() {
        let mut rng = SplitMix64::new(11);
        for case in 0..400 {
            let (a, b) = (random_graph(&mut rng), random_graph(&mut rng));
            let cost = CostModel { relabel_cost: [0.0, 0.5, 1.0, 2.0][case % 4] };
            let path = bipartite_path(&a, &b, &cost);
            let got = matching_value(&a, &b, &path.mapping, &cost);
            let want = square_optimum(&a, &b, &cost);
            assert!((got - want).abs() < 1e-9, "case {case}: reduced {got} vs square {want}");
        }
    }
}
