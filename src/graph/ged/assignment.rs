//! The linear sum assignment problem (LSAP): the Hungarian method with potentials and shortest augmenting
//! paths (Kuhn-Munkres in the Jonker-Volgenant formulation), O(n²·m) for an `n × m` matrix with `n ≤ m`.
//!
//! This file owns only the solver; which matrix is built (bipartite GED, IPFP's linear step) is decided
//! by its callers.

/// Minimum-cost assignment of every row of a dense `rows × cols` cost matrix (row-major) to a distinct
/// column. With `rows > cols` every column is assigned to a distinct row instead and the other rows get
/// `None`. Returns, for each row, its column. Costs must be finite (use a large value for "forbidden").
pub fn solve_assignment(cost: &[f64], rows: usize, cols: usize) -> Vec<Option<usize>> {
    debug_assert_eq!(cost.len(), rows * cols);
    if rows == 0 || cols == 0 {
        return vec![None; rows];
    }
    if rows <= cols {
        hungarian(cost, rows, cols).into_iter().map(Some).collect()
    } else {
        let mut t = vec![0.0; rows * cols];
        for r in 0..rows {
            for c in 0..cols {
                t[c * rows + r] = cost[r * cols + c];
            }
        }
        let col_to_row = hungarian(&t, cols, rows);
        let mut out = vec![None; rows];
        for (c, r) in col_to_row.into_iter().enumerate() {
            out[r] = Some(c);
        }
        out
    }
}

/// Hungarian method for `n ≤ m`; returns the column of each row.
fn hungarian(cost: &[f64], n: usize, m: usize) -> Vec<usize> {
    // 1-based potentials and matching as in the classic formulation; p[j] = row matched to column j.
    let mut u = vec![0.0f64; n + 1];
    let mut v = vec![0.0f64; m + 1];
    let mut p = vec![0usize; m + 1];
    let mut way = vec![0usize; m + 1];
    let mut minv = vec![0.0f64; m + 1];
    let mut used = vec![false; m + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0usize;
        minv.fill(f64::INFINITY);
        used.fill(false);
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let row = &cost[(i0 - 1) * m..i0 * m];
            let mut delta = f64::INFINITY;
            let mut j1 = 0usize;
            for j in 1..=m {
                if !used[j] {
                    let cur = row[j - 1] - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            if j1 == 0 {
                // Only possible with non-finite costs: stop rather than loop.
                break;
            }
            for j in 0..=m {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut ans = vec![usize::MAX; n];
    for j in 1..=m {
        if p[j] != 0 {
            ans[p[j] - 1] = j - 1;
        }
    }
    // Rows left unassigned (non-finite input only) take the free columns in order, to stay a valid injection.
    if ans.contains(&usize::MAX) {
        let mut taken = vec![false; m];
        for &a in ans.iter().filter(|&&a| a != usize::MAX) {
            taken[a] = true;
        }
        let mut free = (0..m).filter(|&c| !taken[c]);
        for a in ans.iter_mut().filter(|a| **a == usize::MAX) {
            *a = free.next().unwrap_or(0);
        }
    }
    ans
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    /// Brute force over all injections of rows into columns.
    fn brute(cost: &[f64], n: usize, m: usize) -> f64 {
        fn rec(cost: &[f64], n: usize, m: usize, i: usize, used: &mut Vec<bool>) -> f64 {
            if i == n {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for j in 0..m {
                if !used[j] {
                    used[j] = true;
                    best = best.min(cost[i * m + j] + rec(cost, n, m, i + 1, used));
                    used[j] = false;
                }
            }
            best
        }
        rec(cost, n, m, 0, &mut vec![false; m])
    }

    #[test]
    fn matches_brute_force_on_random_matrices() {
        let mut rng = SplitMix64::new(3);
        for _ in 0..300 {
            let n = 1 + rng.below(6) as usize;
            let m = 1 + rng.below(6) as usize;
            let cost: Vec<f64> = (0..n * m).map(|_| (rng.below(10) as f64) - 3.0).collect();
            let a = solve_assignment(&cost, n, m);
            let assigned: Vec<usize> = a.iter().flatten().copied().collect();
            assert_eq!(assigned.len(), n.min(m));
            let mut s = assigned.clone();
            s.sort_unstable();
            s.dedup();
            assert_eq!(s.len(), assigned.len(), "injective");
            let total: f64 = a.iter().enumerate().filter_map(|(i, j)| j.map(|j| cost[i * m + j])).sum();
            let expected = if n <= m {
                brute(&cost, n, m)
            } else {
                let mut t = vec![0.0; n * m];
                for r in 0..n {
                    for c in 0..m {
                        t[c * n + r] = cost[r * m + c];
                    }
                }
                brute(&t, m, n)
            };
            assert!((total - expected).abs() < 1e-9, "{n}x{m}: {total} vs {expected}");
        }
    }
}
