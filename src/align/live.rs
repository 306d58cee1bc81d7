//! The live matcher (DESIGN §2.8 "Live"): for every reference of a codebook, the Smith-Waterman score of
//! the live key-frame symbols against the reference, over a sliding window of the last `matching.window`
//! key frames (0 = everything since the start), and the best references with δ, ρ and aligned spans.
//!
//! A synchronous state machine: [`LiveMatcher::push`] takes one live key frame's symbol and returns a
//! [`MatchUpdate`]; it does no I/O and is serialisable (the runtime checkpoints it).
//!
//! Invariants: the score reported for a reference equals a from-scratch Smith-Waterman of the window's
//! symbols against it (bit for bit: the same additions and maxima, see `sw::cell`).
//! - Window 0 keeps, per reference, the last DP row with each cell's path start: `O(|reference|)` per key
//!   frame and memory flat in the stream length.
//! - Window `W > 0` recomputes the window from scratch per key frame (`O(W·|reference|)`), which is exact
//!   by construction; with cluster labels it runs a kernel over groups of [`LANES`] references at once
//!   (one SIMD lane each) on a per-group profile of the window's distinct labels. Spans come from a full
//!   traceback of only the references reported.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::similarity::{Normalisation, diagonal_self_score, self_score};
use super::sw::{cell, keep_max, smith_waterman, smith_waterman_score};
use super::{AlignError, Scoring, Symbol};

/// References scored together by the label kernel (one lane each).
pub const LANES: usize = 16;

/// A reference sequence of the codebook.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LiveReference {
    /// Its name (reported in matches).
    pub name: String,
    /// Its key-frame symbols, in time order.
    pub symbols: Vec<Symbol>,
}

/// One reference's current match.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RefScore {
    /// Index of the reference in the matcher's list.
    pub reference: usize,
    /// Its name.
    pub name: String,
    /// Smith-Waterman score δ of the window against the reference (`> 0`).
    pub delta: f64,
    /// ρ under the matcher's normalisation (self-scores of the window and of the reference).
    pub rho: f64,
    /// First and last aligned live key frame (absolute live positions, inclusive).
    pub live_span: (usize, usize),
    /// First and last aligned reference key frame (positions in the reference, inclusive).
    pub ref_span: (usize, usize),
}

/// What one live key frame changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MatchUpdate {
    /// Live position of the key frame just pushed (0-based).
    pub key_frame: usize,
    /// First live position inside the window (0 with window 0).
    pub window_start: usize,
    /// Self-alignment score of the window's symbols.
    pub live_self_score: f64,
    /// The best references, by ρ then δ descending (ties: lower reference index first); at most `top`,
    /// and only references with δ > 0 (a reference that aligns nowhere is not a match).
    pub best: Vec<RefScore>,
}

/// Best cell of a growing DP matrix and where its path starts (0-based positions, live × reference).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct BestCell {
    score: f64,
    end: (usize, usize),
    start: (usize, usize),
}

/// The window-0 state of one reference: `H(t, ·)` of the live-vs-reference DP, with each positive cell's
/// traceback start (first aligned pair), and the first maximum so far in row-major order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct GrowingRow {
    h: Vec<f64>,
    start: Vec<(usize, usize)>,
    best: Option<BestCell>,
}

impl GrowingRow {
    fn new(m: usize) -> Self {
        Self { h: vec![0.0; m + 1], start: vec![(0, 0); m + 1], best: None }
    }

    /// Adds live row `t` (symbol `x`). Start propagation follows the traceback's preferences exactly
    /// (diagonal, up, left; a diagonal step from a zero cell starts the path).
    /// `score(j)` is the affinity of the live symbol with reference item `j`.
    fn push(&mut self, t: usize, score: impl Fn(usize) -> f64, gap: f64) {
        let (mut diag, mut diag_start) = (0.0, (0, 0));
        let (mut left, mut left_start) = (0.0, (0, 0));
        for j in 0..self.h.len() - 1 {
            let (up, up_start) = (self.h[j + 1], self.start[j + 1]);
            let s = score(j);
            let v = cell(diag, up, left, s, gap);
            let start = if v > 0.0 && v == diag + s {
                if diag > 0.0 { diag_start } else { (t, j) }
            } else if v > 0.0 && v == up - gap {
                up_start
            } else if v > 0.0 && v == left - gap {
                left_start
            } else {
                (t, j)
            };
            if v > self.best.map_or(0.0, |b| b.score) {
                self.best = Some(BestCell { score: v, end: (t, j), start });
            }
            (diag, diag_start) = (up, up_start);
            (left, left_start) = (v, start);
            self.h[j + 1] = v;
            self.start[j + 1] = start;
        }
    }
}

/// The window-0 self-score of the live sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum LiveSelf {
    /// The scoring's self-score is the diagonal sum (labels from centres, embeddings): `O(1)` state.
    Diagonal(f64),
    /// A general scoring: the last row and column of the self DP and every symbol so far (`O(n)`).
    General { history: Vec<Symbol>, row: Vec<f64>, col: Vec<f64>, best: f64 },
}

impl LiveSelf {
    fn new(scoring: &Scoring) -> Self {
        if scoring.self_score_is_diagonal() {
            LiveSelf::Diagonal(0.0)
        } else {
            LiveSelf::General { history: Vec::new(), row: vec![0.0], col: vec![0.0], best: 0.0 }
        }
    }

    fn score(&self) -> f64 {
        match self {
            LiveSelf::Diagonal(s) => *s,
            LiveSelf::General { best, .. } => *best,
        }
    }

    /// Appends one symbol: the new column `H(·, n+1)` then the new row `H(n+1, ·)`, `O(n)`.
    fn push(&mut self, x: &Symbol, scoring: &Scoring) {
        match self {
            LiveSelf::Diagonal(s) => *s += scoring.score(x, x),
            LiveSelf::General { history, row, col, best } => {
                history.push(x.clone());
                let n = history.len() - 1; // previous length; `row` = H(n, 0..=n), `col` = H(0..=n, n)
                let gap = scoring.gap();
                let mut new_col = vec![0.0; n + 2];
                for i in 1..=n {
                    let s = scoring.score(&history[i - 1], x);
                    new_col[i] = cell(col[i - 1], new_col[i - 1], col[i], s, gap);
                    *best = keep_max(*best, new_col[i]);
                }
                let mut new_row = vec![0.0; n + 2];
                for j in 1..=n + 1 {
                    let up = if j <= n { row[j] } else { new_col[n] };
                    let s = scoring.score(x, &history[j - 1]);
                    new_row[j] = cell(row[j - 1], up, new_row[j - 1], s, gap);
                    *best = keep_max(*best, new_row[j]);
                }
                new_col[n + 1] = new_row[n + 1];
                *row = new_row;
                *col = new_col;
            }
        }
    }
}

/// Groups of [`LANES`] references (longest first) for the label kernel; rebuilt from the references.
#[derive(Debug, Clone, PartialEq)]
struct LabelKernel {
    groups: Vec<LaneGroup>,
}

#[derive(Debug, Clone, PartialEq)]
struct LaneGroup {
    /// Reference index per lane (`None`: an empty lane).
    members: [Option<usize>; LANES],
    /// Columns: per position, the label of each lane's reference (`None` past its end).
    cols: Vec<[Option<u32>; LANES]>,
}

impl LabelKernel {
    fn new(references: &[LiveReference]) -> Self {
        let mut order: Vec<usize> = (0..references.len()).collect();
        order.sort_by_key(|&r| std::cmp::Reverse(references[r].symbols.len()));
        let groups = order
            .chunks(LANES)
            .map(|chunk| {
                let mut members = [None; LANES];
                for (l, &r) in chunk.iter().enumerate() {
                    members[l] = Some(r);
                }
                let len = chunk.iter().map(|&r| references[r].symbols.len()).max().unwrap_or(0);
                let cols = (0..len)
                    .map(|j| {
                        let mut c = [None; LANES];
                        for (l, &r) in chunk.iter().enumerate() {
                            if let Some(Symbol::Label(x)) = references[r].symbols.get(j) {
                                c[l] = Some(*x);
                            }
                        }
                        c
                    })
                    .collect();
                LaneGroup { members, cols }
            })
            .collect();
        Self { groups }
    }

    /// Writes into `out[reference]` the Smith-Waterman score of `window` (labels) against every reference.
    ///
    /// Per group: a profile `profile[slot][j][lane] = A[label of slot][reference label]` over the window's
    /// distinct labels (padding `−∞`, which scores 0 and, with ε ≥ 0, never raises the maximum), then the
    /// DP row by row, [`LANES`] lanes at a time, with the same `cell` arithmetic as `smith_waterman_score`.
    fn scores(&self, window: &[u32], affinity: &super::Affinity, out: &mut [f64]) {
        let k = affinity.k();
        let values = affinity.values();
        let gap = affinity.gap();
        let mut slot_of = vec![usize::MAX; k];
        let mut distinct: Vec<u32> = Vec::new();
        let slots: Vec<usize> = window
            .iter()
            .map(|&a| {
                let a = (a as usize).min(k.saturating_sub(1));
                if slot_of[a] == usize::MAX {
                    slot_of[a] = distinct.len();
                    distinct.push(a as u32);
                }
                slot_of[a]
            })
            .collect();
        let mut profile: Vec<[f64; LANES]> = Vec::new();
        let mut h: Vec<[f64; LANES]> = Vec::new();
        for g in &self.groups {
            let len = g.cols.len();
            profile.clear();
            for &a in &distinct {
                let row = &values[a as usize * k..(a as usize + 1) * k];
                profile.extend(g.cols.iter().map(|c| {
                    let mut p = [f64::NEG_INFINITY; LANES];
                    for (p, b) in p.iter_mut().zip(c) {
                        if let Some(b) = b {
                            *p = row.get(*b as usize).copied().unwrap_or(f64::NEG_INFINITY);
                        }
                    }
                    p
                }));
            }
            h.clear();
            h.resize(len, [0.0; LANES]);
            let best = group_dp(&slots, &profile, len, gap, &mut h);
            for (member, b) in g.members.iter().zip(best) {
                if let Some(r) = member {
                    out[*r] = b;
                }
            }
        }
    }
}

/// The lane-parallel DP of one group: rows are the window's slots, `h` is the previous row (`H(i−1, 1..)`).
///
/// Dispatches at run time to a copy compiled for AVX2 when the CPU has it (twice the lanes per
/// instruction of the SSE2 baseline). Both copies perform the same IEEE additions and comparisons (no FMA
/// is enabled, and LLVM never contracts without it), so the result is bit-identical either way.
fn group_dp(slots: &[usize], profile: &[[f64; LANES]], len: usize, gap: f64, h: &mut [[f64; LANES]]) -> [f64; LANES] {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above), the only requirement of `group_dp_avx2`.
            return unsafe { group_dp_avx2(slots, profile, len, gap, h) };
        }
    }
    group_dp_generic(slots, profile, len, gap, h)
}

/// [`group_dp_generic`] compiled with AVX2 enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn group_dp_avx2(
    slots: &[usize],
    profile: &[[f64; LANES]],
    len: usize,
    gap: f64,
    h: &mut [[f64; LANES]],
) -> [f64; LANES] {
    group_dp_generic(slots, profile, len, gap, h)
}

/// The kernel body, inlined into each target-feature copy.
#[inline(always)]
fn group_dp_generic(
    slots: &[usize],
    profile: &[[f64; LANES]],
    len: usize,
    gap: f64,
    h: &mut [[f64; LANES]],
) -> [f64; LANES] {
    let mut best = [0.0f64; LANES];
    for &slot in slots {
        let prow = &profile[slot * len..(slot + 1) * len];
        let mut diag = [0.0f64; LANES];
        let mut left = [0.0f64; LANES];
        for (p, hj) in prow.iter().zip(h.iter_mut()) {
            let up = *hj;
            let mut v = [0.0f64; LANES];
            for l in 0..LANES {
                v[l] = cell(diag[l], up[l], left[l], p[l], gap);
                best[l] = keep_max(best[l], v[l]);
            }
            diag = up;
            *hj = v;
            left = v;
        }
    }
    best
}

/// The live matcher. See the module documentation.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(try_from = "LiveMatcherState")]
pub struct LiveMatcher {
    references: Vec<LiveReference>,
    ref_self: Vec<f64>,
    scoring: Scoring,
    window: usize,
    top: usize,
    normalisation: Normalisation,
    pushed: usize,
    /// Window > 0: the last `window` symbols.
    recent: VecDeque<Symbol>,
    /// Window 0: one growing row per reference.
    growing: Vec<GrowingRow>,
    /// Window 0: the live self-score state.
    live_self: LiveSelf,
    #[serde(skip)]
    kernel: Option<LabelKernel>,
}

/// The serialised form of [`LiveMatcher`], checked on load.
#[derive(Deserialize)]
struct LiveMatcherState {
    references: Vec<LiveReference>,
    ref_self: Vec<f64>,
    scoring: Scoring,
    window: usize,
    top: usize,
    normalisation: Normalisation,
    pushed: usize,
    recent: VecDeque<Symbol>,
    growing: Vec<GrowingRow>,
    live_self: LiveSelf,
}

impl TryFrom<LiveMatcherState> for LiveMatcher {
    type Error = AlignError;
    fn try_from(s: LiveMatcherState) -> Result<Self, AlignError> {
        let mut m = LiveMatcher::new(s.references, s.scoring, s.window, s.top)?.with_normalisation(s.normalisation);
        let bad = |what: &str| Err(AlignError::BadState(what.into()));
        // The reference self-scores are recomputed by `new`; the stored ones must agree in number.
        if s.ref_self.len() != m.references.len() {
            return bad("one self-score per reference expected");
        }
        if s.recent.len() > m.window || (m.window > 0 && s.recent.len() != s.pushed.min(m.window)) {
            return bad("the window holds more or fewer key frames than pushed");
        }
        for (i, x) in s.recent.iter().enumerate() {
            m.scoring.check_symbol("live window", i, x)?;
        }
        if m.window == 0 {
            if s.growing.len() != m.references.len() {
                return bad("one DP row per reference expected");
            }
            for (g, r) in s.growing.iter().zip(&m.references) {
                if g.h.len() != r.symbols.len() + 1 || g.start.len() != g.h.len() {
                    return bad("a DP row does not match its reference's length");
                }
            }
            match (&s.live_self, &m.live_self) {
                (LiveSelf::Diagonal(_), LiveSelf::Diagonal(_)) => {}
                (LiveSelf::General { history, row, col, .. }, LiveSelf::General { .. })
                    if history.len() == s.pushed && row.len() == s.pushed + 1 && col.len() == s.pushed + 1 =>
                {
                    m.scoring.check("live history", history)?;
                }
                _ => return bad("the live self-score state does not fit the scoring"),
            }
            m.growing = s.growing;
            m.live_self = s.live_self;
        }
        m.recent = s.recent;
        m.pushed = s.pushed;
        Ok(m)
    }
}

impl LiveMatcher {
    /// A matcher over `references` scored by `scoring`, with a window of `window` key frames
    /// (`matching.window`, 0 = everything since the start) that reports the `top` best references
    /// (`matching.top`). ρ uses [`Normalisation::Geometric`] unless set by [`LiveMatcher::with_normalisation`].
    /// Fails when a reference symbol cannot be scored (wrong kind, label out of range, wrong dimension).
    pub fn new(
        references: Vec<LiveReference>,
        scoring: Scoring,
        window: usize,
        top: usize,
    ) -> Result<Self, AlignError> {
        for r in &references {
            scoring.check(&r.name, &r.symbols)?;
        }
        let ref_self = references.iter().map(|r| self_score(&r.symbols, &scoring)).collect();
        let kernel = matches!(scoring, Scoring::Labels(_)).then(|| LabelKernel::new(&references));
        let growing = if window == 0 {
            references.iter().map(|r| GrowingRow::new(r.symbols.len())).collect()
        } else {
            Vec::new()
        };
        let live_self = LiveSelf::new(&scoring);
        Ok(Self {
            references,
            ref_self,
            scoring,
            window,
            top,
            normalisation: Normalisation::Geometric,
            pushed: 0,
            recent: VecDeque::new(),
            growing,
            live_self,
            kernel,
        })
    }

    /// The same matcher with another ρ normalisation (`alignment.normalize`).
    pub fn with_normalisation(mut self, normalisation: Normalisation) -> Self {
        self.normalisation = normalisation;
        self
    }

    /// The references, in index order.
    pub fn references(&self) -> &[LiveReference] {
        &self.references
    }

    /// Number of live key frames pushed so far.
    pub fn pushed(&self) -> usize {
        self.pushed
    }

    /// The window length in key frames (0 = everything since the start).
    pub fn window(&self) -> usize {
        self.window
    }

    /// Takes the next live key frame's symbol and returns the updated best matches. Fails (leaving the
    /// matcher unchanged) when the symbol cannot be scored by the matcher's scoring.
    pub fn push(&mut self, symbol: Symbol) -> Result<MatchUpdate, AlignError> {
        self.scoring.check_symbol("live", self.pushed, &symbol)?;
        let t = self.pushed;
        self.pushed += 1;
        let mut deltas = vec![0.0; self.references.len()];
        let (window_start, live_len, live_self) = if self.window == 0 {
            let gap = self.scoring.gap();
            // With labels, the live symbol's affinity row once, instead of a lookup through `Scoring` per cell.
            let label_row = match (&self.scoring, &symbol) {
                (Scoring::Labels(a), Symbol::Label(x)) => {
                    let k = a.k();
                    a.values().get(*x as usize * k..(*x as usize + 1) * k)
                }
                _ => None,
            };
            for ((g, r), d) in self.growing.iter_mut().zip(&self.references).zip(deltas.iter_mut()) {
                match label_row {
                    Some(row) => g.push(
                        t,
                        |j| match &r.symbols[j] {
                            Symbol::Label(y) => row.get(*y as usize).copied().unwrap_or(f64::NEG_INFINITY),
                            Symbol::Embedding(_) => f64::NEG_INFINITY,
                        },
                        gap,
                    ),
                    None => g.push(t, |j| self.scoring.score(&symbol, &r.symbols[j]), gap),
                }
                *d = g.best.map_or(0.0, |b| b.score);
            }
            self.live_self.push(&symbol, &self.scoring);
            (0, self.pushed, self.live_self.score())
        } else {
            if self.recent.len() == self.window {
                self.recent.pop_front();
            }
            self.recent.push_back(symbol);
            self.window_scores(&mut deltas);
            let live_self = if self.scoring.self_score_is_diagonal() {
                diagonal_self_score(self.recent.iter(), &self.scoring)
            } else {
                self_score(self.recent.make_contiguous(), &self.scoring)
            };
            (self.pushed - self.recent.len(), self.recent.len(), live_self)
        };
        let mut ranked: Vec<(usize, f64, f64)> = deltas
            .iter()
            .enumerate()
            .filter(|(_, d)| **d > 0.0)
            .map(|(r, &d)| {
                let rho =
                    self.normalisation.rho(d, live_self, live_len, self.ref_self[r], self.references[r].symbols.len());
                (r, d, rho)
            })
            .collect();
        ranked.sort_by(|x, y| y.2.total_cmp(&x.2).then(y.1.total_cmp(&x.1)).then(x.0.cmp(&y.0)));
        ranked.truncate(self.top);
        let best = ranked.into_iter().map(|(r, delta, rho)| self.ref_score(r, delta, rho, window_start)).collect();
        Ok(MatchUpdate { key_frame: t, window_start, live_self_score: live_self, best })
    }

    /// Window > 0: the from-scratch score of the window against every reference.
    fn window_scores(&self, out: &mut [f64]) {
        if let (Some(kernel), Scoring::Labels(affinity)) = (&self.kernel, &self.scoring) {
            let labels: Vec<u32> = self.recent.iter().map(|s| if let Symbol::Label(x) = s { *x } else { 0 }).collect();
            kernel.scores(&labels, affinity, out);
            return;
        }
        let gap = self.scoring.gap();
        for (r, d) in self.references.iter().zip(out.iter_mut()) {
            *d = smith_waterman_score(
                self.recent.len(),
                r.symbols.len(),
                |i, j| self.scoring.score(&self.recent[i], &r.symbols[j]),
                gap,
            );
        }
    }

    fn ref_score(&self, r: usize, delta: f64, rho: f64, window_start: usize) -> RefScore {
        let reference = &self.references[r];
        let (live_span, ref_span) = if self.window == 0 {
            let b = self.growing[r].best.map_or(BestCell { score: 0.0, end: (0, 0), start: (0, 0) }, |b| b);
            ((b.start.0, b.end.0), (b.start.1, b.end.1))
        } else {
            let al = smith_waterman(
                self.recent.len(),
                reference.symbols.len(),
                |i, j| self.scoring.score(&self.recent[i], &reference.symbols[j]),
                self.scoring.gap(),
            );
            let a = al.a_span.unwrap_or((0, 0));
            ((a.0 + window_start, a.1 + window_start), al.b_span.unwrap_or((0, 0)))
        };
        RefScore { reference: r, name: reference.name.clone(), delta, rho, live_span, ref_span }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::align::Affinity;

    fn identity_scoring(k: usize) -> Scoring {
        let mut v = vec![-1.0; k * k];
        for i in 0..k {
            v[i * k + i] = 1.0;
        }
        Scoring::Labels(Affinity::from_matrix(k, v, 0.5).unwrap())
    }

    fn labels(xs: &[u32]) -> Vec<Symbol> {
        xs.iter().map(|&x| Symbol::Label(x)).collect()
    }

    #[test]
    fn finds_the_reference_being_played() {
        let refs = vec![
            LiveReference { name: "a".into(), symbols: labels(&[0, 1, 2, 3, 0, 1, 2, 3]) },
            LiveReference { name: "b".into(), symbols: labels(&[4, 4, 5, 5, 4, 4, 5, 5]) },
        ];
        for window in [0, 4] {
            let mut m = LiveMatcher::new(refs.clone(), identity_scoring(6), window, 2).unwrap();
            let mut last = None;
            for x in [4, 4, 5, 5] {
                last = Some(m.push(Symbol::Label(x)).unwrap());
            }
            let u = last.unwrap();
            assert_eq!(u.key_frame, 3);
            assert_eq!(u.best.len(), 1, "{u:?}");
            assert_eq!(u.best[0].name, "b");
            assert_eq!(u.best[0].delta, 4.0);
            assert_eq!(u.best[0].rho, 4.0 / (4.0f64 * 8.0).sqrt());
            assert_eq!(u.best[0].live_span, (0, 3));
        }
    }

    #[test]
    fn rejects_bad_symbols_without_changing_state() {
        let refs = vec![LiveReference { name: "a".into(), symbols: labels(&[0, 1]) }];
        let mut m = LiveMatcher::new(refs.clone(), identity_scoring(2), 0, 1).unwrap();
        let e = m.push(Symbol::Label(7)).unwrap_err();
        assert!(matches!(e, AlignError::LabelOutOfRange { label: 7, .. }), "{e}");
        assert_eq!(m.pushed(), 0);
        let bad = vec![LiveReference { name: "r".into(), symbols: vec![Symbol::Embedding(vec![1.0])] }];
        assert!(matches!(LiveMatcher::new(bad, identity_scoring(2), 0, 1), Err(AlignError::SymbolKind { .. })));
    }
}
