//! Dynamic time warping on per-frame signatures (issue 10): the batch DTW behind `metric = "signature"`
//! (with an optional Sakoe-Chiba band, and its traceback for `similarity --explain`), and the subsequence
//! alignment the live matcher updates at every frame in O(|reference|).
//!
//! **Batch DTW** uses the symmetric step pattern (horizontal and vertical steps weigh 1, diagonal steps 2),
//! so every path from `(0, 0)` to `(n−1, m−1)` weighs exactly `n + m` and the normalised cost is the path
//! cost over `n + m`. With frame distances in `[0, √2]` (unit signatures), ρ = 1 − cost / ((n + m)·√2) is in
//! [0, 1], symmetric, and 1 exactly when the two sequences' signatures are equal.
//!
//! **Subsequence alignment** (live): the live stream against a reference, open at both ends. Each live
//! frame advances the path by one row, the reference position by 0, 1 or 2 (steps (1,0), (1,1), (1,2):
//! the live motion may be up to twice as fast as the reference, or pause). A path may start at any live
//! frame and any reference frame; live frames before its start cost the background `κ` each. Costs are
//! discounted by `γ` per frame of age, so every path ending at live frame `t` has the same total weight
//! `W_t = Σ γ^k`, which makes the minimum over paths an exact dynamic programme and `cost / W_t` a
//! decayed mean frame distance. [`subsequence_dtw`] computes it from scratch (O(n·m)); [`LiveSubsequence`]
//! updates one column per frame.
//!
//! This module owns the alignments only; signatures come from [`crate::signature`].

use serde::{Deserialize, Serialize};

/// The largest distance between two unit signatures.
pub const MAX_DISTANCE: f64 = std::f64::consts::SQRT_2;

/// The background cost of a live frame before a match starts (half the largest distance): a match is
/// preferred over "no match" while its frames are closer than this.
pub const BACKGROUND: f64 = MAX_DISTANCE / 2.0;

/// Euclidean distance between two signatures.
#[inline]
pub fn frame_distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// Whether cell `(i, j)` of an `n × m` DTW lies in the Sakoe-Chiba band of relative half-width `band`
/// (`|i/n − j/m| ≤ band`, widened so that neighbouring rows always overlap; `band = 0`: no band). The
/// predicate is symmetric in swapping the two sequences.
#[inline]
pub fn in_band(i: usize, j: usize, n: usize, m: usize, band: f64) -> bool {
    if band <= 0.0 {
        return true;
    }
    let (i, j, n, m) = (i as f64, j as f64, n as f64, m as f64);
    (i * m - j * n).abs() <= (band * n * m).max(n.max(m))
}

/// Total cost of the symmetric DTW of an `n × m` distance `dist` (0 when either is empty: then ρ is
/// defined by [`dtw_similarity`]), two rows at a time.
pub fn dtw_cost(n: usize, m: usize, mut dist: impl FnMut(usize, usize) -> f64, band: f64) -> f64 {
    if n == 0 || m == 0 {
        return 0.0;
    }
    let mut prev = vec![f64::INFINITY; m];
    let mut cur = vec![f64::INFINITY; m];
    for i in 0..n {
        for j in 0..m {
            if !in_band(i, j, n, m, band) {
                cur[j] = f64::INFINITY;
                continue;
            }
            let d = dist(i, j);
            cur[j] = if i == 0 && j == 0 {
                2.0 * d
            } else {
                let diag = if i > 0 && j > 0 { prev[j - 1] + 2.0 * d } else { f64::INFINITY };
                let up = if i > 0 { prev[j] + d } else { f64::INFINITY };
                let left = if j > 0 { cur[j - 1] + d } else { f64::INFINITY };
                diag.min(up).min(left)
            };
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[m - 1]
}

/// A DTW alignment with its path.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DtwAlignment {
    /// Total (weighted) path cost.
    pub cost: f64,
    /// The aligned frame pairs `(i, j)`, in order from `(0, 0)` to `(n−1, m−1)`.
    pub pairs: Vec<(usize, usize)>,
}

/// The symmetric DTW with its traceback (for explanations; O(n·m) memory).
pub fn dtw_path(a: &[Vec<f64>], b: &[Vec<f64>], band: f64) -> DtwAlignment {
    let (n, m) = (a.len(), b.len());
    if n == 0 || m == 0 {
        return DtwAlignment { cost: 0.0, pairs: Vec::new() };
    }
    let mut g = vec![f64::INFINITY; n * m];
    for i in 0..n {
        for j in 0..m {
            if !in_band(i, j, n, m, band) {
                continue;
            }
            let d = frame_distance(&a[i], &b[j]);
            g[i * m + j] = if i == 0 && j == 0 {
                2.0 * d
            } else {
                let diag = if i > 0 && j > 0 { g[(i - 1) * m + j - 1] + 2.0 * d } else { f64::INFINITY };
                let up = if i > 0 { g[(i - 1) * m + j] + d } else { f64::INFINITY };
                let left = if j > 0 { g[i * m + j - 1] + d } else { f64::INFINITY };
                diag.min(up).min(left)
            };
        }
    }
    let mut pairs = vec![(n - 1, m - 1)];
    let (mut i, mut j) = (n - 1, m - 1);
    while i > 0 || j > 0 {
        let d = frame_distance(&a[i], &b[j]);
        let here = g[i * m + j];
        (i, j) = if i > 0 && j > 0 && g[(i - 1) * m + j - 1] + 2.0 * d == here {
            (i - 1, j - 1)
        } else if i > 0 && g[(i - 1) * m + j] + d == here {
            (i - 1, j)
        } else {
            (i, j - 1)
        };
        pairs.push((i, j));
    }
    pairs.reverse();
    DtwAlignment { cost: g[n * m - 1], pairs }
}

/// ρ from a DTW cost: `1 − cost / ((n + m)·√2)`, clamped to [0, 1].
pub fn rho_from_cost(cost: f64, n: usize, m: usize) -> f64 {
    if n + m == 0 { 0.0 } else { (1.0 - cost / ((n + m) as f64 * MAX_DISTANCE)).clamp(0.0, 1.0) }
}

/// The signature similarity ρ of two sequences of unit signatures: 1 for equal signatures, symmetric,
/// in [0, 1]; 0 when either sequence is empty.
pub fn dtw_similarity(a: &[Vec<f64>], b: &[Vec<f64>], band: f64) -> f64 {
    if a.is_empty() || b.is_empty() {
        return 0.0;
    }
    let cost = dtw_cost(a.len(), b.len(), |i, j| frame_distance(&a[i], &b[j]), band);
    rho_from_cost(cost, a.len(), b.len())
}

/// The best subsequence alignment of a live prefix against a reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SubsequenceMatch {
    /// Decayed path cost (background included).
    pub cost: f64,
    /// The decayed weight `W_t` every path has; `cost / weight` is the decayed mean distance.
    pub weight: f64,
    /// Live frame (position in the stream) where the path starts.
    pub live_start: usize,
    /// Reference frame where it starts.
    pub ref_start: usize,
    /// Reference frame where it ends (aligned with the current live frame).
    pub ref_end: usize,
}

impl SubsequenceMatch {
    /// ρ of the match: `1 − (cost / weight) / √2`, in [0, 1].
    pub fn rho(&self) -> f64 {
        if self.weight > 0.0 { (1.0 - self.cost / self.weight / MAX_DISTANCE).clamp(0.0, 1.0) } else { 0.0 }
    }
}

/// The predecessor rule shared by [`subsequence_dtw`] and [`LiveSubsequence`]: among the previous
/// frame's cells `stay = j`, `one = j − 1`, `two = j − 2` (raw costs, ties to the earlier in that order),
/// the cheapest, discounted by `decay`; a fresh start (`fresh`, the discounted background) wins only if
/// strictly cheaper. Returns the chosen cost and the index of the chosen candidate (0, 1, 2, or 3 = fresh).
#[inline(always)]
fn predecessor(stay: f64, one: f64, two: f64, fresh: f64, decay: f64) -> (f64, u8) {
    let (mut best, mut which) = (stay, 0u8);
    if one < best {
        best = one;
        which = 1;
    }
    if two < best {
        best = two;
        which = 2;
    }
    let best = decay * best;
    if fresh < best { (fresh, 3) } else { (best, which) }
}

/// The subsequence alignment of `live` against `reference` from scratch (O(n·m), the plain definition the
/// live update is tested against): the best path ending at the last live frame. `None` when either is
/// empty.
pub fn subsequence_dtw(live: &[Vec<f64>], reference: &[Vec<f64>], decay: f64) -> Option<SubsequenceMatch> {
    let (n, m) = (live.len(), reference.len());
    if n == 0 || m == 0 {
        return None;
    }
    // grid[t][j] = (cost, live start, reference start) of the best path ending at (t, j).
    let mut grid = vec![vec![(f64::INFINITY, 0usize, 0usize); m]; n];
    let mut background = 0.0;
    let mut weight = 0.0;
    for t in 0..n {
        for j in 0..m {
            let d = frame_distance(&live[t], &reference[j]);
            let prev = |jj: Option<usize>| match (t.checked_sub(1), jj) {
                (Some(tp), Some(jj)) => grid[tp][jj],
                _ => (f64::INFINITY, 0, 0),
            };
            let cands = [prev(Some(j)), prev(j.checked_sub(1)), prev(j.checked_sub(2))];
            let (cost, which) = predecessor(cands[0].0, cands[1].0, cands[2].0, decay * background, decay);
            let (live_start, ref_start) =
                if which == 3 { (t, j) } else { (cands[which as usize].1, cands[which as usize].2) };
            grid[t][j] = (cost + d, live_start, ref_start);
        }
        background = BACKGROUND + decay * background;
        weight = 1.0 + decay * weight;
    }
    let (ref_end, best) = grid[n - 1]
        .iter()
        .enumerate()
        .fold((0, grid[n - 1][0]), |(bj, b), (j, c)| if c.0 < b.0 { (j, *c) } else { (bj, b) });
    Some(SubsequenceMatch { cost: best.0, weight, live_start: best.1, ref_start: best.2, ref_end })
}

/// Cells before the reference's first frame (always infinite), so that the update has no edge cases.
const PAD: usize = 2;

/// The live subsequence alignment against one reference: one column of [`subsequence_dtw`], updated per
/// live frame in O(|reference|) time and memory (structure of arrays, branch-free selection).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LiveSubsequence {
    decay: f64,
    /// Cost per reference frame, after `PAD` infinite cells.
    cost: Vec<f64>,
    /// Where each cell's path starts: live frame in the high 32 bits, reference frame in the low 32.
    start: Vec<u64>,
    background: f64,
    weight: f64,
    pushed: usize,
}

impl LiveSubsequence {
    /// An empty alignment against a reference of `len` frames.
    pub fn new(len: usize, decay: f64) -> Self {
        Self {
            decay,
            cost: vec![f64::INFINITY; len + PAD],
            start: vec![0; len + PAD],
            background: 0.0,
            weight: 0.0,
            pushed: 0,
        }
    }

    /// Live frames pushed so far.
    pub fn pushed(&self) -> usize {
        self.pushed
    }

    /// Checks a restored alignment against a reference of `len` frames: lengths, no NaN cost, every path
    /// start inside the live frames pushed and the reference (what a damaged checkpoint could break).
    pub fn check(&self, len: usize) -> Result<(), String> {
        if self.cost.len() != len + PAD || self.start.len() != len + PAD {
            return Err(format!("an alignment of {} cells for a reference of {len} frames", self.cost.len()));
        }
        let valid = self.decay > 0.0 && self.decay <= 1.0 && self.background.is_finite() && self.weight.is_finite();
        if !valid {
            return Err("an alignment's decay or weights are not valid".into());
        }
        if self.cost.iter().any(|c| c.is_nan()) {
            return Err("an alignment cost is not a number".into());
        }
        let bad_start = self.start[PAD..]
            .iter()
            .any(|&s| (s >> 32) as usize > self.pushed || (s & 0xffff_ffff) as usize >= len.max(1));
        if bad_start {
            return Err("an alignment path starts outside the frames seen".into());
        }
        Ok(())
    }

    /// Takes the next live frame, given its distance to every reference frame (`distances[j]`), and
    /// returns the best match ending at it (`None` for an empty reference).
    pub fn push(&mut self, distances: &[f64]) -> Option<SubsequenceMatch> {
        let m = self.cost.len() - PAD;
        debug_assert_eq!(distances.len(), m);
        let t = (self.pushed as u64) << 32;
        let g = self.decay;
        let fresh = g * self.background;
        let (cost, start) = (&mut self.cost, &mut self.start);
        let (mut best_cost, mut best_j) = (f64::INFINITY, usize::MAX);
        // Right to left, so that cells j − 1 and j − 2 still hold the previous frame.
        for j in (0..m).rev() {
            let k = j + PAD;
            let (c, which) = predecessor(cost[k], cost[k - 1], cost[k - 2], fresh, g);
            let from = start[k - (which.min(2) as usize)];
            let s = if which == 3 { t | j as u64 } else { from };
            let c = c + distances[j];
            cost[k] = c;
            start[k] = s;
            // Ties to the lowest j, as the batch fold.
            let better = c <= best_cost;
            best_cost = if better { c } else { best_cost };
            best_j = if better { j } else { best_j };
        }
        self.background = BACKGROUND + g * self.background;
        self.weight = 1.0 + g * self.weight;
        self.pushed += 1;
        (best_j != usize::MAX).then(|| {
            let s = start[best_j + PAD];
            SubsequenceMatch {
                cost: best_cost,
                weight: self.weight,
                live_start: (s >> 32) as usize,
                ref_start: (s & 0xffff_ffff) as usize,
                ref_end: best_j,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(i: usize, bins: usize) -> Vec<f64> {
        let mut v = vec![0.0; bins];
        v[i % bins] = 1.0;
        v
    }

    #[test]
    fn dtw_by_hand() {
        // a = [e0, e1], b = [e0, e0, e1]: path (0,0),(0,1),(1,2), all distances 0.
        let a = vec![unit(0, 3), unit(1, 3)];
        let b = vec![unit(0, 3), unit(0, 3), unit(1, 3)];
        assert_eq!(dtw_similarity(&a, &b, 0.0), 1.0);
        // a = [e0], b = [e1]: cost 2·√2, weight 2: ρ = 0.
        assert_eq!(dtw_similarity(&[unit(0, 2)], &[unit(1, 2)], 0.0), 0.0);
        let p = dtw_path(&a, &b, 0.0);
        assert_eq!(p.pairs, vec![(0, 0), (0, 1), (1, 2)]);
        assert_eq!(p.cost, 0.0);
    }

    #[test]
    fn subsequence_finds_the_reference_part() {
        let reference: Vec<Vec<f64>> = (0..6).map(|i| unit(i, 6)).collect();
        let live = vec![unit(5, 6), unit(2, 6), unit(3, 6), unit(4, 6)];
        let s = subsequence_dtw(&live, &reference, 1.0).unwrap();
        assert_eq!((s.live_start, s.ref_start, s.ref_end), (1, 2, 4));
        // The first live frame costs the background; the others 0.
        assert!((s.cost - BACKGROUND).abs() < 1e-12 && s.weight == 4.0, "{s:?}");
    }
}
