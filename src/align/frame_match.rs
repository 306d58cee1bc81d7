//! The per-frame live matcher (issue 10): every live frame's signature updates the subsequence alignment
//! ([`LiveSubsequence`]) against every reference in O(|reference|), and a `match` event is due every
//! `matching.every` frames and whenever the best reference changes.
//!
//! The references' signatures are held once, transposed (bin-major) and quantised to a byte per bin, so
//! the distances from a live frame to all of a reference's frames are one vectorisable integer pass per
//! bin over a quarter of the memory `f32` would need (the pass is bound by memory bandwidth). Memory is flat in the stream's
//! length: one column per reference and a bounded ring of recent frame indices.
//!
//! This module owns the matching state; it builds [`Event::Match`] values but does no I/O.

use std::collections::VecDeque;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::dtw::{LiveSubsequence, SubsequenceMatch};
use crate::events::{Event, MatchEntry};

/// How many recent live frame indices are kept to report where a match starts (older starts are reported
/// without live frames).
const FRAME_RING: usize = 4096;

/// Quantisation steps of a signature value in [0, 1] (one byte per bin: the live pass over 1,000
/// references of 300 frames reads 7 MB per frame instead of 29 MB as `f32`, and is bound by that; the
/// distance error is at most √bins / (2·255), about 0.01 for 24 bins, typically a fifth of that).
const LEVELS: f64 = 255.0;

/// A signature value as a byte.
#[inline]
fn quantise(x: f64) -> u8 {
    (x.clamp(0.0, 1.0) * LEVELS).round() as u8
}

/// One reference's signatures, ready for matching.
#[derive(Debug, Clone, PartialEq)]
pub struct SignatureReference {
    /// Name.
    pub name: String,
    /// Frame index of each signature.
    pub frames: Vec<u64>,
    /// Bin-major quantised signatures: `data[b * len + j]` is bin `b` of frame `j`.
    data: Vec<u8>,
    len: usize,
}

impl SignatureReference {
    /// A reference from per-frame signatures (all of `bins` values) and their frame indices.
    pub fn new(name: String, frames: Vec<u64>, signatures: &[Vec<f64>], bins: usize) -> Self {
        let len = signatures.len();
        let mut data = vec![0u8; bins * len];
        for (j, s) in signatures.iter().enumerate() {
            for (b, &x) in s.iter().take(bins).enumerate() {
                data[b * len + j] = quantise(x);
            }
        }
        Self { name, frames, data, len }
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether it has no frame.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Euclidean distances from the quantised `signature` to every frame, into `out` (integer arithmetic
    /// on the quantised values).
    pub fn distances(&self, signature: &[u8], sq: &mut Vec<u32>, out: &mut [f64]) {
        sq.clear();
        sq.resize(self.len, 0);
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { distances_avx2(&self.data, self.len, signature, sq, out) };
            }
        }
        distances_body(&self.data, self.len, signature, sq, out)
    }
}

/// The distance pass: per bin, one sweep over the reference's frames (vectorises; integer arithmetic, so
/// the AVX2 copy gives the same results).
#[inline(always)]
fn distances_body(data: &[u8], len: usize, signature: &[u8], sq: &mut [u32], out: &mut [f64]) {
    for (b, &q) in signature.iter().enumerate() {
        let row = &data[b * len..(b + 1) * len];
        let q = q as i32;
        for (s, &r) in sq.iter_mut().zip(row) {
            let d = q - r as i32;
            *s += (d * d) as u32;
        }
    }
    for (o, &s) in out.iter_mut().zip(sq.iter()) {
        *o = (s as f64).sqrt() * (1.0 / LEVELS);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn distances_avx2(data: &[u8], len: usize, signature: &[u8], sq: &mut [u32], out: &mut [f64]) {
    distances_body(data, len, signature, sq, out)
}

/// The alignments of some of a library's references (all of them, or one worker's shard) and their scores
/// for each live frame.
///
/// A shard holds the references `first, first + stride, first + 2·stride, …` (worker `w` of `P` holds
/// `w, w + P, …`; the whole library is `first = 0, stride = 1`), so the same code scores a library on one
/// worker or spread over many ([`crate::cluster::live`]).
#[derive(Debug, Clone)]
pub struct ShardScorer {
    references: Arc<Vec<SignatureReference>>,
    first: usize,
    stride: usize,
    states: Vec<LiveSubsequence>,
    pushed: u64,
    sq: Vec<u32>,
    dist: Vec<f64>,
}

impl ShardScorer {
    /// Fresh alignments, forgetting by `decay` per frame, for the references `first, first + stride, …`.
    pub fn new(references: Arc<Vec<SignatureReference>>, first: usize, stride: usize, decay: f64) -> Self {
        let stride = stride.max(1);
        let states =
            references.iter().skip(first).step_by(stride).map(|r| LiveSubsequence::new(r.len(), decay)).collect();
        Self { references, first, stride, states, pushed: 0, sq: Vec::new(), dist: Vec::new() }
    }

    /// The global indices of this shard's references, in order.
    pub fn indices(&self) -> impl Iterator<Item = usize> + '_ {
        (self.first..self.references.len()).step_by(self.stride)
    }

    /// Live frames scored so far.
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// This shard's alignments, in the order of [`ShardScorer::indices`].
    pub fn states(&self) -> &[LiveSubsequence] {
        &self.states
    }

    /// Takes `states` (saved after `pushed` live frames) as this shard's alignments, once checked against
    /// its references.
    pub fn restore(&mut self, pushed: u64, states: Vec<LiveSubsequence>) -> Result<(), String> {
        let indices: Vec<usize> = self.indices().collect();
        if states.len() != indices.len() {
            return Err(format!("{} alignments for a shard of {} references", states.len(), indices.len()));
        }
        for (state, &i) in states.iter().zip(&indices) {
            let r = &self.references[i];
            state.check(r.len()).map_err(|e| format!("reference {}: {e}", r.name))?;
            if state.pushed() as u64 != pushed {
                return Err(format!("reference {}: the alignment saw another number of frames", r.name));
            }
        }
        self.states = states;
        self.pushed = pushed;
        Ok(())
    }

    /// Updates every alignment of the shard with the quantised live `query` and appends its `best` lowest
    /// matches, as `(global index, match)` in [`best_first`] order, to `out`.
    pub fn score(&mut self, query: &[u8], best: usize, out: &mut Vec<(usize, SubsequenceMatch)>) {
        let from = out.len();
        let (first, stride) = (self.first, self.stride);
        for (k, state) in self.states.iter_mut().enumerate() {
            let i = first + k * stride;
            let r = &self.references[i];
            self.dist.resize(r.len(), 0.0);
            r.distances(query, &mut self.sq, &mut self.dist);
            if let Some(m) = state.push(&self.dist) {
                out.push((i, m));
            }
        }
        self.pushed += 1;
        keep_best(out, from, best);
    }
}

/// Keeps of `out[from..]` only its `best` lowest matches, in [`best_first`] order: a shard's own scores, or
/// every shard's best merged into the library's. `best_first` is a total order (indices differ), so selecting
/// the best then sorting them gives exactly the head of a full sort, in O(n) rather than O(n log n) for
/// thousands of references.
pub fn keep_best(out: &mut Vec<(usize, SubsequenceMatch)>, from: usize, best: usize) {
    let part = &mut out[from..];
    if best > 0 && part.len() > best {
        part.select_nth_unstable_by(best - 1, best_first);
    }
    let keep = part.len().min(best);
    part[..keep].sort_by(best_first);
    out.truncate(from + keep);
}

/// Deals `items` (one per reference, in library order) to `peers` shards as [`ShardScorer`] holds them:
/// reference `i` goes to shard `i % peers`, at place `i / peers`.
pub fn split_by_shard<T>(items: Vec<T>, peers: usize) -> Vec<Vec<T>> {
    let mut parts: Vec<Vec<T>> = (0..peers).map(|_| Vec::new()).collect();
    for (i, item) in items.into_iter().enumerate() {
        parts[i % peers].push(item);
    }
    parts
}

/// The inverse of [`split_by_shard`]: the `n` items of the library, in library order, from every shard's
/// part (in shard order); an error names the first shard that lacks one.
pub fn join_shards<T>(parts: Vec<Vec<T>>, n: usize) -> Result<Vec<T>, String> {
    let peers = parts.len();
    let mut parts: Vec<std::vec::IntoIter<T>> = parts.into_iter().map(Vec::into_iter).collect();
    (0..n).map(|i| parts[i % peers].next().ok_or_else(|| format!("shard {} lacks reference {i}", i % peers))).collect()
}

/// The order of matches: lowest decayed cost first (every reference has the same weight), ties to the lower
/// reference index. Merging every shard's best `k` in this order gives the library's best `k` exactly.
pub fn best_first(a: &(usize, SubsequenceMatch), b: &(usize, SubsequenceMatch)) -> std::cmp::Ordering {
    a.1.cost.total_cmp(&b.1.cost).then(a.0.cmp(&b.0))
}

/// The quantised form of a live signature, as a shard scores it.
pub fn quantised(signature: &[f64], out: &mut Vec<u8>) {
    out.clear();
    out.extend(signature.iter().map(|&x| quantise(x)));
}

/// Scores computed elsewhere: the shards of a library spread over the workers of a cluster
/// ([`crate::cluster::live::ShardClient`]). Every call is a round trip; a failure means the cluster is gone,
/// and the matcher treats it as a crash (the stream resumes from its last checkpoint).
pub trait RemoteScores: Send + std::fmt::Debug {
    /// The best `best` matches of the library for live frame number `position` (quantised `query`), in
    /// [`best_first`] order, into `out` (cleared first).
    fn score(
        &mut self,
        position: u64,
        query: &[u8],
        best: usize,
        out: &mut Vec<(usize, SubsequenceMatch)>,
    ) -> Result<(), String>;
    /// Every reference's alignment after `position` live frames, in library order.
    fn snapshot(&self, position: u64) -> Result<Vec<LiveSubsequence>, String>;
    /// Puts `states` (every reference's, in library order, after `position` frames) back in the shards.
    fn restore(&mut self, position: u64, states: Vec<LiveSubsequence>) -> Result<(), String>;
}

/// Where a matcher's scores come from.
#[derive(Debug)]
enum Scores {
    /// Every reference, on this thread.
    Local(ShardScorer),
    /// Shards on the workers of a cluster.
    Remote(Box<dyn RemoteScores>),
}

/// What a checkpoint keeps of a [`FrameMatcher`]: every reference's alignment and the event schedule (the
/// references come from the library, see [`FrameMatcher::restore`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameMatcherState {
    states: Vec<LiveSubsequence>,
    every: u64,
    top: usize,
    since: u64,
    last_best: Option<usize>,
    recent: VecDeque<u64>,
    pushed: u64,
}

/// The per-frame matcher.
#[derive(Debug)]
pub struct FrameMatcher {
    references: Arc<Vec<SignatureReference>>,
    scores_from: Scores,
    every: u64,
    top: usize,
    since: u64,
    last_best: Option<usize>,
    recent: VecDeque<u64>,
    pushed: u64,
    query: Vec<u8>,
    scores: Vec<(usize, SubsequenceMatch)>,
}

impl FrameMatcher {
    /// A matcher against `references`, forgetting by `decay` per frame, an event every `every` frames
    /// (and on a change of best) listing the `top` best.
    pub fn new(references: Arc<Vec<SignatureReference>>, decay: f64, every: u64, top: usize) -> Self {
        Self {
            scores_from: Scores::Local(ShardScorer::new(references.clone(), 0, 1, decay)),
            references,
            every: every.max(1),
            top: top.max(1),
            since: 0,
            last_best: None,
            recent: VecDeque::new(),
            pushed: 0,
            query: Vec::new(),
            scores: Vec::new(),
        }
    }

    /// The same matcher with its alignments held by `remote` (the shards of a cluster) instead of this
    /// thread; only before the first frame.
    pub fn with_remote(mut self, remote: Box<dyn RemoteScores>) -> Self {
        assert_eq!(self.pushed, 0, "a matcher goes remote before its first frame");
        self.scores_from = Scores::Remote(remote);
        self
    }

    /// The references.
    pub fn references(&self) -> &Arc<Vec<SignatureReference>> {
        &self.references
    }

    /// What a checkpoint keeps. A remote matcher fetches its alignments from the shards; a lost cluster is a
    /// crash (panics with the reason).
    pub fn state(&self) -> FrameMatcherState {
        let states = match &self.scores_from {
            Scores::Local(s) => s.states.clone(),
            Scores::Remote(r) => {
                r.snapshot(self.pushed).unwrap_or_else(|e| panic!("cluster: cannot save the live alignments: {e}"))
            }
        };
        FrameMatcherState {
            states,
            every: self.every,
            top: self.top,
            since: self.since,
            last_best: self.last_best,
            recent: self.recent.clone(),
            pushed: self.pushed,
        }
    }

    /// Takes the alignments of `saved` (a checkpoint's, which holds no references) into this matcher, built
    /// afresh from the library, after checking that they fit its references; the settings stay this
    /// matcher's (the configuration digest binds them).
    pub fn restore(&mut self, saved: FrameMatcherState) -> Result<(), String> {
        if saved.states.len() != self.references.len() {
            return Err(format!(
                "{} per-frame alignments for a library of {} references",
                saved.states.len(),
                self.references.len()
            ));
        }
        for (state, r) in saved.states.iter().zip(self.references.iter()) {
            state.check(r.len()).map_err(|e| format!("reference {}: {e}", r.name))?;
            if state.pushed() as u64 != saved.pushed {
                return Err(format!("reference {}: the alignment saw another number of frames", r.name));
            }
        }
        if saved.last_best.is_some_and(|b| b >= self.references.len())
            || saved.recent.len() > FRAME_RING
            || saved.recent.len() as u64 > saved.pushed
            || saved.recent.iter().zip(saved.recent.iter().skip(1)).any(|(a, b)| b <= a)
        {
            return Err("the per-frame matcher's recent frames or best reference are not valid".into());
        }
        match &mut self.scores_from {
            Scores::Local(s) => s.restore(saved.pushed, saved.states)?,
            Scores::Remote(r) => r.restore(saved.pushed, saved.states).map_err(|e| format!("cluster: {e}"))?,
        }
        self.since = saved.since;
        self.last_best = saved.last_best;
        self.recent = saved.recent;
        self.pushed = saved.pushed;
        Ok(())
    }

    /// Updates every reference's alignment with live frame `frame` (time `time`) of signature `signature`
    /// and returns the match event, if one is due. A remote matcher whose cluster is lost panics (a crash:
    /// the stream resumes from its last checkpoint).
    pub fn push(&mut self, frame: u64, time: f64, signature: &[f64]) -> Option<Event> {
        quantised(signature, &mut self.query);
        self.scores.clear();
        match &mut self.scores_from {
            Scores::Local(s) => s.score(&self.query, self.top, &mut self.scores),
            Scores::Remote(r) => r
                .score(self.pushed, &self.query, self.top, &mut self.scores)
                .unwrap_or_else(|e| panic!("cluster: cannot score live frame {frame}: {e}")),
        }
        let position = self.pushed;
        self.pushed += 1;
        self.recent.push_back(frame);
        if self.recent.len() > FRAME_RING {
            self.recent.pop_front();
        }
        let best = self.scores.first().map(|s| s.0);
        self.since += 1;
        let changed = best != self.last_best;
        if !changed && self.since < self.every {
            return None;
        }
        self.since = 0;
        self.last_best = best;
        let oldest = position + 1 - self.recent.len() as u64;
        let live_frame = |p: usize| {
            let p = p as u64;
            (p >= oldest).then(|| self.recent[(p - oldest) as usize])
        };
        let entries: Vec<MatchEntry> = self
            .scores
            .iter()
            .take(self.top)
            .map(|(i, m)| {
                let r = &self.references[*i];
                let rf = |j: usize| r.frames.get(j).copied().unwrap_or(j as u64);
                MatchEntry {
                    reference: r.name.clone(),
                    delta: m.cost / m.weight,
                    rho: m.rho(),
                    live_frames: live_frame(m.live_start).map(|f| [f, frame]),
                    reference_frames: Some([rf(m.ref_start), rf(m.ref_end)]),
                }
            })
            .collect();
        let window = self.scores.first().map_or(0, |(_, m)| (position - m.live_start as u64 + 1) as u32);
        Some(Event::Match { frame, time, window, best: entries, metric: Some("signature".into()) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transposed_distances_match_the_plain_ones() {
        let sigs = vec![vec![1.0, 0.0, 0.0], vec![0.0, 0.6, 0.8], vec![0.0, 0.0, 1.0]];
        let r = SignatureReference::new("r".into(), vec![0, 1, 2], &sigs, 3);
        let q = [0.0, 0.8, 0.6].map(quantise);
        let mut out = vec![0.0; 3];
        r.distances(&q, &mut Vec::new(), &mut out);
        for (j, s) in sigs.iter().enumerate() {
            let plain = super::super::dtw::frame_distance(&[0.0, 0.8, 0.6], s);
            // Quantisation: at most √3 / 510 per distance.
            assert!((out[j] - plain).abs() <= 3f64.sqrt() / 510.0, "{j}: {} vs {plain}", out[j]);
        }
    }

    /// Shards in this thread, as the cluster's workers hold them: a plain stand-in for the network.
    #[derive(Debug)]
    struct LocalShards(Vec<ShardScorer>);

    impl RemoteScores for LocalShards {
        fn score(
            &mut self,
            position: u64,
            query: &[u8],
            best: usize,
            out: &mut Vec<(usize, SubsequenceMatch)>,
        ) -> Result<(), String> {
            out.clear();
            for s in &mut self.0 {
                assert_eq!(s.pushed(), position);
                s.score(query, best, out);
            }
            keep_best(out, 0, best);
            Ok(())
        }
        fn snapshot(&self, _position: u64) -> Result<Vec<LiveSubsequence>, String> {
            let n: usize = self.0.iter().map(|s| s.states().len()).sum();
            join_shards(self.0.iter().map(|s| s.states().to_vec()).collect(), n)
        }
        fn restore(&mut self, position: u64, states: Vec<LiveSubsequence>) -> Result<(), String> {
            let parts = split_by_shard(states, self.0.len());
            for (shard, mine) in self.0.iter_mut().zip(parts) {
                shard.restore(position, mine)?;
            }
            Ok(())
        }
    }

    #[test]
    fn sharded_scores_merged_give_the_events_and_state_of_one_matcher() {
        let (references, stream) = crate::synth::random_signature_library(3, 11, 40, 8, 90);
        let references = Arc::new(references);
        for peers in 1..=4 {
            let shards = (0..peers).map(|w| ShardScorer::new(references.clone(), w, peers, 0.95)).collect();
            let mut one = FrameMatcher::new(references.clone(), 0.95, 4, 3);
            let mut many = FrameMatcher::new(references.clone(), 0.95, 4, 3).with_remote(Box::new(LocalShards(shards)));
            let mut events = 0;
            for (t, s) in stream.iter().enumerate() {
                let (a, b) = (one.push(t as u64, 0.0, s), many.push(t as u64, 0.0, s));
                events += a.is_some() as usize;
                assert_eq!(a, b, "{peers} shards, frame {t}");
                if t % 30 == 29 {
                    assert_eq!(one.state(), many.state(), "{peers} shards, frame {t}");
                    // A restored copy of the sharded state goes on exactly as the original.
                    let mut copy = FrameMatcher::new(references.clone(), 0.95, 4, 3);
                    copy.restore(many.state()).unwrap();
                    one = copy;
                }
            }
            assert!(events > stream.len() / 4, "events every 4 frames at least");
        }
    }

    #[test]
    fn events_every_n_frames_and_on_change() {
        let a = SignatureReference::new("a".into(), vec![0, 1], &[vec![1.0, 0.0], vec![1.0, 0.0]], 2);
        let b = SignatureReference::new("b".into(), vec![0, 1], &[vec![0.0, 1.0], vec![0.0, 1.0]], 2);
        let mut m = FrameMatcher::new(Arc::new(vec![a, b]), 0.9, 3, 2);
        let mut names = Vec::new();
        for (f, s) in
            [[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0]].iter().enumerate()
        {
            if let Some(Event::Match { best, .. }) = m.push(f as u64, 0.0, s) {
                names.push((f, best[0].reference.clone()));
            }
        }
        // Frame 0 (first best), frame 3 (every 3), then the switch to b, then every 3 from there.
        assert_eq!(names[0], (0, "a".to_string()));
        assert_eq!(names[1], (3, "a".to_string()));
        assert!(names[2].1 == "b" && names[2].0 <= 6, "{names:?}");
    }
}
