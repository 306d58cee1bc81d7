//! Smith-Waterman local alignment with a linear gap (DESIGN §2.8), generic in its scoring: the caller
//! passes `score(i, j)`, the affinity of item `i` of A with item `j` of B, so that the same code aligns
//! cluster labels and embeddings.
//!
//! `H(i,j) = max(0, H(i−1,j−1) + score(i,j), H(i−1,j) − ε, H(i,j−1) − ε)`, `δ = max H`. This file owns
//! the full-matrix version with traceback and the linear-memory score-only version; the sliding
//! live matcher and its vectorised kernel live in [`super::live`].

use serde::{Deserialize, Serialize};

/// An optimal local alignment of A (length `n`) with B (length `m`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Alignment {
    /// The Smith-Waterman score δ (`>= 0`; 0 for the empty alignment).
    pub score: f64,
    /// Matched pairs `(i, j)` (0-based positions in A and B), in increasing order.
    pub pairs: Vec<(usize, usize)>,
    /// Number of gap steps `T` in the traceback: `δ = Σ score(pairs) − T·ε` up to rounding.
    pub gaps: usize,
    /// First and last aligned position of A (inclusive); `None` for the empty alignment.
    pub a_span: Option<(usize, usize)>,
    /// First and last aligned position of B (inclusive); `None` for the empty alignment.
    pub b_span: Option<(usize, usize)>,
}

impl Alignment {
    /// The empty alignment (score 0).
    pub fn empty() -> Self {
        Self { score: 0.0, pairs: Vec::new(), gaps: 0, a_span: None, b_span: None }
    }

    /// `Σ score(pairs) − gaps·ε`, recomputed from the pairs (equals [`Alignment::score`] up to rounding).
    pub fn recompute(&self, score: impl Fn(usize, usize) -> f64, gap: f64) -> f64 {
        self.pairs.iter().map(|&(i, j)| score(i, j)).sum::<f64>() - self.gaps as f64 * gap
    }
}

/// `max(acc, x)` where a NaN `x` never wins (compiles to one `maxpd`, unlike `f64::max`).
#[inline(always)]
pub(crate) fn keep_max(acc: f64, x: f64) -> f64 {
    if x > acc { x } else { acc }
}

/// One Smith-Waterman cell from its three neighbours: the one formula every path of the crate uses, so
/// that the score-only, traceback and live versions agree to the last bit.
#[inline(always)]
pub(crate) fn cell(diag: f64, up: f64, left: f64, s: f64, gap: f64) -> f64 {
    keep_max(keep_max(keep_max(0.0, diag + s), up - gap), left - gap)
}

/// Smith-Waterman with traceback over A (`n` items) and B (`m` items).
///
/// `gap` is the linear gap penalty ε (expected `>= 0`). The end cell is the first maximum of `H` in
/// row-major order (smallest `i`, then smallest `j`); the traceback prefers the diagonal, then up (a gap
/// in B: an item of A left unmatched), then left, and stops at a zero cell. Memory is `(n+1)(m+1)` floats;
/// use [`smith_waterman_score`] when only δ is needed.
pub fn smith_waterman(n: usize, m: usize, score: impl Fn(usize, usize) -> f64, gap: f64) -> Alignment {
    if n == 0 || m == 0 {
        return Alignment::empty();
    }
    let w = m + 1;
    let mut h = vec![0.0f64; (n + 1) * w];
    let (mut best, mut bi, mut bj) = (0.0f64, 0usize, 0usize);
    for i in 1..=n {
        for j in 1..=m {
            let v = cell(h[(i - 1) * w + j - 1], h[(i - 1) * w + j], h[i * w + j - 1], score(i - 1, j - 1), gap);
            h[i * w + j] = v;
            if v > best {
                (best, bi, bj) = (v, i, j);
            }
        }
    }
    if best <= 0.0 {
        return Alignment::empty();
    }
    let (mut i, mut j) = (bi, bj);
    let mut pairs = Vec::new();
    let mut gaps = 0;
    // Each step decreases i or j, so this ends; a cell matching none of its predecessors (possible only
    // with non-finite scores) ends the path too.
    while i > 0 && j > 0 && h[i * w + j] > 0.0 {
        let v = h[i * w + j];
        if v == h[(i - 1) * w + j - 1] + score(i - 1, j - 1) {
            pairs.push((i - 1, j - 1));
            i -= 1;
            j -= 1;
        } else if v == h[(i - 1) * w + j] - gap {
            gaps += 1;
            i -= 1;
        } else if v == h[i * w + j - 1] - gap {
            gaps += 1;
            j -= 1;
        } else {
            break;
        }
    }
    pairs.reverse();
    let a_span = pairs.first().zip(pairs.last()).map(|(f, l)| (f.0, l.0));
    let b_span = pairs.first().zip(pairs.last()).map(|(f, l)| (f.1, l.1));
    Alignment { score: best, pairs, gaps, a_span, b_span }
}

/// The Smith-Waterman score δ only, in `O(m)` memory (same arithmetic as [`smith_waterman`], so the same
/// value to the last bit).
pub fn smith_waterman_score(n: usize, m: usize, score: impl Fn(usize, usize) -> f64, gap: f64) -> f64 {
    let mut row = vec![0.0f64; m + 1];
    let mut best = 0.0f64;
    for i in 0..n {
        let mut diag = 0.0;
        let mut left = 0.0;
        for (j, h) in row[1..].iter_mut().enumerate() {
            let up = *h;
            let v = cell(diag, up, left, score(i, j), gap);
            diag = up;
            *h = v;
            left = v;
            best = keep_max(best, v);
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_sequences_align_on_the_diagonal() {
        // Identity scoring 1 / mismatch -1, gap 2: "abc" vs "abc" scores 3 with no gaps.
        let a = [0, 1, 2];
        let al = smith_waterman(3, 3, |i, j| if a[i] == a[j] { 1.0 } else { -1.0 }, 2.0);
        assert_eq!(al.score, 3.0);
        assert_eq!(al.pairs, vec![(0, 0), (1, 1), (2, 2)]);
        assert_eq!(al.gaps, 0);
        assert_eq!(al.a_span, Some((0, 2)));
    }

    #[test]
    fn one_gap_closed_form() {
        // A = x y z, B = x z with match 2, mismatch -5, gap 1: x-x, gap on y, z-z: 2 + 2 - 1 = 3.
        let a = [0, 1, 2];
        let b = [0, 2];
        let al = smith_waterman(3, 2, |i, j| if a[i] == b[j] { 2.0 } else { -5.0 }, 1.0);
        assert_eq!(al.score, 3.0);
        assert_eq!(al.pairs, vec![(0, 0), (2, 1)]);
        assert_eq!(al.gaps, 1);
        assert_eq!(smith_waterman_score(3, 2, |i, j| if a[i] == b[j] { 2.0 } else { -5.0 }, 1.0), 3.0);
    }

    #[test]
    fn all_negative_gives_the_empty_alignment() {
        let al = smith_waterman(4, 5, |_, _| -1.0, 0.5);
        assert_eq!(al, Alignment::empty());
        assert_eq!(smith_waterman(0, 5, |_, _| 1.0, 0.5), Alignment::empty());
    }

    #[test]
    fn nan_scores_do_not_panic() {
        let al = smith_waterman(3, 3, |i, _| if i == 1 { f64::NAN } else { 1.0 }, 0.1);
        assert!(al.score.is_finite() && al.score > 0.0);
    }
}
