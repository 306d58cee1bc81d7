//! Online spatio-temporal segmentation (paper 4.2, Algorithm 1; DESIGN §2.4–2.5): segments grown frame by
//! frame with union-find, the noise floor, key frames, and the emission watermark of key-frame graphs.
//!
//! A node is a deformed (triangle, frame) pair; nodes connect when they are spatial neighbours in the same
//! frame or the same triangle in consecutive frames; a segment is a connected component. Each frame, the
//! deformed triangles are grouped by edge adjacency and each group is linked to the segments its triangles
//! belonged to at the previous frame: no link means a birth, several links a merge (the segment with the
//! earliest start survives), and a segment that no group links has ended.
//!
//! Invariants this stage guarantees:
//! - a segment that has ended never changes again (its triangles at `last + 1` were all rigid, and links only
//!   reach back one frame), so a key frame whose active segments have all ended is final;
//! - with `max_lag = unlimited` the key frames and graphs equal the batch definition over the whole sequence;
//!   with a finite lag they equal it whenever every segment is at most `max_lag` frames long;
//! - memory is O(triangles + live segments + pending key frames), never O(frames × triangles). A pending key
//!   frame keeps its frame's triangle areas: its `ST` is the union of its segments' whole extents, which grow
//!   after the frame, so any triangle's area may still be needed; a candidate that can no longer be a key
//!   frame releases them.
//!
//! This module owns segment bookkeeping and key-frame decisions; it builds graphs with
//! [`KeyFrameGraph::from_mask`] and knows nothing of strain or codebooks.

use std::collections::{BTreeMap, VecDeque};

use serde::{Deserialize, Serialize};

use crate::config::SegmentSettings;
use crate::events::{Event, KeyFrame, KeyFrameReason, SegmentId};
use crate::graph::KeyFrameGraph;
use crate::labels::LabelFrame;
use crate::mesh::Topology;

/// Union-find with path halving and union by size over dense indices `0..n`.
#[derive(Debug, Clone, Default)]
pub struct UnionFind {
    parent: Vec<u32>,
    size: Vec<u32>,
}

impl UnionFind {
    /// `n` singletons.
    pub fn new(n: usize) -> Self {
        Self { parent: (0..n as u32).collect(), size: vec![1; n] }
    }

    /// Resets to `n` singletons, reusing memory.
    pub fn reset(&mut self, n: usize) {
        self.parent.clear();
        self.parent.extend(0..n as u32);
        self.size.clear();
        self.size.resize(n, 1);
    }

    /// Representative of `x`.
    pub fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let gp = self.parent[self.parent[x as usize] as usize];
            self.parent[x as usize] = gp;
            x = gp;
        }
        x
    }

    /// Joins the sets of `a` and `b`; returns the new representative.
    pub fn union(&mut self, a: u32, b: u32) -> u32 {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra == rb {
            return ra;
        }
        let (big, small) = if self.size[ra as usize] >= self.size[rb as usize] { (ra, rb) } else { (rb, ra) };
        self.parent[small as usize] = big;
        self.size[big as usize] += self.size[small as usize];
        big
    }
}

/// One spatio-temporal segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// Identifier.
    pub id: SegmentId,
    /// First frame of the interval.
    pub first: u64,
    /// Last frame with a deformed triangle (so far).
    pub last: u64,
    /// Every triangle that belonged to it in any frame, ascending.
    pub extent: Vec<u32>,
    /// Reached both floors of the noise filter.
    pub significant: bool,
    /// Ended (no deformed triangle at `last + 1`).
    pub ended: bool,
}

/// A frame that may be a key frame, waiting for the segments active at it to end.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct PendingKeyFrame {
    frame: u64,
    time: f64,
    first: bool,
    segment_end: bool,
    /// Segments born at this frame (start candidates), renamed on merges.
    born: Vec<SegmentId>,
    /// Segments with deformed triangles at this frame, renamed on merges.
    active: Vec<SegmentId>,
    /// Triangle areas at this frame, for its graph; emptied once the frame can no longer be a key frame
    /// (it stays queued, so that later candidates are emitted exactly when they would be otherwise).
    areas: Vec<f64>,
}

impl PendingKeyFrame {
    /// Whether this candidate may still turn out a key frame: it is the first frame, a significant segment
    /// ended just before it, or a segment born at it may still count as starting here. A born segment that
    /// ended as noise never becomes significant, and one merged into an earlier-started survivor never
    /// starts here again (a segment's start only moves earlier), so once this is false it stays false and
    /// `Segmenter::resolve` will not need the areas.
    fn may_be_key_frame(&self, segments: &BTreeMap<SegmentId, Segment>) -> bool {
        self.first
            || self.segment_end
            || self
                .born
                .iter()
                .any(|id| segments.get(id).is_some_and(|s| s.first == self.frame && (s.significant || !s.ended)))
    }
}

/// Counters of a segmenter.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SegmentCounters {
    /// Frames seen.
    pub frames: u64,
    /// Segments that reached the floor.
    pub significant: u64,
    /// Segments that ended below the floor.
    pub noise: u64,
    /// Key frames emitted.
    pub key_frames: u64,
}

const NONE: SegmentId = SegmentId::MAX;

/// The online segmenter: labelled frames in, segment and key-frame events out.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Segmenter {
    topology: Topology,
    min_triangles: usize,
    min_frames: u64,
    max_lag: u64,
    /// Segment of each triangle at the previous frame (`NONE` if rigid there).
    prev_segment: Vec<SegmentId>,
    /// Live and recently ended segments, by id.
    segments: BTreeMap<SegmentId, Segment>,
    /// Segments with deformed triangles at the previous frame.
    live: Vec<SegmentId>,
    pending: VecDeque<PendingKeyFrame>,
    next_id: SegmentId,
    last_frame: Option<u64>,
    counters: SegmentCounters,
    /// Keep ended significant segments for [`Segmenter::take_finished`] (batch pictures and dumps).
    record_finished: bool,
    finished: Vec<Segment>,
    #[serde(skip)]
    scratch: Scratch,
}

#[derive(Debug, Clone, Default)]
struct Scratch {
    visited: Vec<u64>,
    stamp: u64,
    stack: Vec<u32>,
    groups: Groups,
    merged: Vec<u32>,
    region: Vec<u32>,
    st: Vec<bool>,
    uf: UnionFind,
    /// Per live index: linked by a group this frame.
    linked: Vec<bool>,
    /// Per live index: the survivor it was merged into, or `NONE`.
    rename: Vec<SegmentId>,
    /// (union-find root, live index) of the linked live segments.
    classes: Vec<(u32, u32)>,
    /// Segments with deformed triangles at this frame, ascending.
    now_live: Vec<SegmentId>,
    /// Resolved candidates whose buffers are reused.
    spare: Vec<PendingKeyFrame>,
    /// Area buffers released by candidates that can no longer be key frames, reused.
    spare_areas: Vec<Vec<f64>>,
}

/// Resolved candidates kept for their buffers.
const SPARE_CANDIDATES: usize = 4;

/// One frame's groups of edge-adjacent deformed triangles, flattened (no allocation per group): group `g`
/// has triangles `triangles[ends[g-1].0..ends[g].0]` (ascending) and links (the segments its triangles
/// belonged to at the previous frame, first-seen order) `links[ends[g-1].1..ends[g].1]`.
#[derive(Debug, Clone, Default)]
struct Groups {
    triangles: Vec<u32>,
    links: Vec<SegmentId>,
    ends: Vec<(usize, usize)>,
}

impl Groups {
    fn clear(&mut self) {
        self.triangles.clear();
        self.links.clear();
        self.ends.clear();
    }

    fn len(&self) -> usize {
        self.ends.len()
    }

    fn start(&self, g: usize) -> (usize, usize) {
        if g == 0 { (0, 0) } else { self.ends[g - 1] }
    }

    fn triangles(&self, g: usize) -> &[u32] {
        &self.triangles[self.start(g).0..self.ends[g].0]
    }

    fn links(&self, g: usize) -> &[SegmentId] {
        &self.links[self.start(g).1..self.ends[g].1]
    }
}

impl Segmenter {
    /// A segmenter for `topology`.
    pub fn new(topology: &Topology, settings: &SegmentSettings) -> Self {
        let n = topology.triangle_count();
        Self {
            topology: topology.clone(),
            min_triangles: settings.min_triangles_for(n),
            min_frames: settings.min_frames,
            max_lag: settings.max_lag.frames(),
            prev_segment: vec![NONE; n],
            segments: BTreeMap::new(),
            live: Vec::new(),
            pending: VecDeque::new(),
            next_id: 0,
            last_frame: None,
            counters: SegmentCounters::default(),
            record_finished: false,
            finished: Vec::new(),
            scratch: Scratch::default(),
        }
    }

    /// Keeps every significant segment that ends, with its extent, until [`Segmenter::take_finished`].
    /// For batch commands (space-time pictures, ST dumps); a live stream leaves it off.
    pub fn record_finished(&mut self, on: bool) {
        self.record_finished = on;
    }

    /// The significant segments that ended since the last call (with `record_finished` on).
    pub fn take_finished(&mut self) -> Vec<Segment> {
        std::mem::take(&mut self.finished)
    }

    /// Counters so far.
    pub fn counters(&self) -> SegmentCounters {
        self.counters
    }

    /// Index of the last frame pushed.
    pub fn last_frame(&self) -> Option<u64> {
        self.last_frame
    }

    /// Number of key frames waiting for their segments to end.
    pub fn pending_key_frames(&self) -> usize {
        self.pending.len()
    }

    /// Takes one labelled frame; returns the events it makes final, in order: merges, ends, starts, then
    /// key frames (ascending frame).
    pub fn push(&mut self, frame: &LabelFrame) -> Vec<Event> {
        let n = self.topology.triangle_count();
        assert_eq!(frame.deformed.len(), n, "label frame must have one label per triangle");
        let p = frame.index;
        let is_first = self.last_frame.is_none();
        self.last_frame = Some(p);
        self.counters.frames += 1;
        let mut events = Vec::new();
        let mut groups = std::mem::take(&mut self.scratch.groups);
        self.group(frame, &mut groups);
        self.merge(&groups, p, &mut events);
        let born = self.assign(&groups, p);
        self.scratch.groups = groups;
        let segment_end = self.end_continued(&mut events);
        self.promote(p, &mut events);
        if is_first || !born.is_empty() || segment_end {
            self.queue(frame, is_first, segment_end, born);
        }
        self.emit_ready(p, false, &mut events);
        self.release_dead_candidates();
        self.collect_garbage();
        events
    }

    /// Frees the areas of the queued candidates that can no longer be key frames (most of a pending key
    /// frame's memory and of a checkpoint's size; see [`PendingKeyFrame::may_be_key_frame`]).
    fn release_dead_candidates(&mut self) {
        for pk in &mut self.pending {
            if !pk.areas.is_empty() && !pk.may_be_key_frame(&self.segments) {
                let areas = std::mem::take(&mut pk.areas);
                if self.scratch.spare_areas.len() < SPARE_CANDIDATES {
                    self.scratch.spare_areas.push(areas);
                }
            }
        }
    }

    /// Step 1, group: this frame's deformed triangles by edge adjacency, with each group's links (the
    /// segments its triangles belonged to at the previous frame).
    fn group(&mut self, frame: &LabelFrame, groups: &mut Groups) {
        let n = frame.deformed.len();
        let scratch = &mut self.scratch;
        if scratch.visited.len() != n {
            scratch.visited = vec![0; n];
            scratch.stamp = 0;
        }
        scratch.stamp += 1;
        let stamp = scratch.stamp;
        groups.clear();
        for seed in 0..n {
            if !frame.deformed[seed] || scratch.visited[seed] == stamp {
                continue;
            }
            let (tri_start, link_start) = (groups.triangles.len(), groups.links.len());
            scratch.visited[seed] = stamp;
            scratch.stack.push(seed as u32);
            let mut last_link = NONE;
            while let Some(t) = scratch.stack.pop() {
                groups.triangles.push(t);
                let prev = self.prev_segment[t as usize];
                // Neighbouring triangles mostly share their previous segment: skip the scan then. A group
                // links few segments, so the scan is short.
                if prev != NONE && prev != last_link {
                    last_link = prev;
                    if !groups.links[link_start..].contains(&prev) {
                        groups.links.push(prev);
                    }
                }
                for &u in self.topology.neighbours(t as usize) {
                    if frame.deformed[u as usize] && scratch.visited[u as usize] != stamp {
                        scratch.visited[u as usize] = stamp;
                        scratch.stack.push(u);
                    }
                }
            }
            groups.triangles[tri_start..].sort_unstable();
            groups.ends.push((groups.triangles.len(), groups.links.len()));
        }
    }

    /// Step 2, merge: previous segments that share a group become one (union-find over the live segments;
    /// the survivor of a class is the member with the earliest start, then the smallest id). Fills
    /// `scratch.rename` (by live index: the survivor, or `NONE`) and renames the pending key frames' ids.
    fn merge(&mut self, groups: &Groups, p: u64, events: &mut Vec<Event>) {
        let live = &self.live;
        let scratch = &mut self.scratch;
        // `live` is ascending, so a segment's index is found by binary search.
        let index_of = |s: &SegmentId| live.binary_search(s).expect("links point at live segments") as u32;
        let m = live.len();
        scratch.uf.reset(m);
        for g in 0..groups.len() {
            for w in groups.links(g).windows(2) {
                scratch.uf.union(index_of(&w[0]), index_of(&w[1]));
            }
        }
        scratch.rename.clear();
        scratch.rename.resize(m, NONE);
        scratch.linked.clear();
        scratch.linked.resize(m, false);
        for l in &groups.links {
            scratch.linked[index_of(l) as usize] = true;
        }
        // Classes in ascending root order, members ascending: (root, live index) pairs, sorted.
        scratch.classes.clear();
        for i in 0..m {
            if scratch.linked[i] {
                let root = scratch.uf.find(i as u32);
                scratch.classes.push((root, i as u32));
            }
        }
        scratch.classes.sort_unstable();
        let mut any_rename = false;
        let mut start = 0;
        while start < scratch.classes.len() {
            let root = scratch.classes[start].0;
            let end = start + scratch.classes[start..].partition_point(|&(r, _)| r == root);
            let members = &scratch.classes[start..end];
            start = end;
            if members.len() == 1 {
                continue;
            }
            let survivor = members
                .iter()
                .map(|&(_, i)| live[i as usize])
                .min_by_key(|s| (self.segments[s].first, *s))
                .expect("a union-find class has a member");
            let mut announced = self.segments[&survivor].significant;
            let mut from = Vec::new();
            for &(_, i) in members {
                let loser = live[i as usize];
                if loser == survivor {
                    continue;
                }
                scratch.rename[i as usize] = survivor;
                any_rename = true;
                let lost = self.segments.remove(&loser).expect("live segment exists");
                if lost.significant {
                    announced = true;
                    from.push(loser);
                    // The absorbed segment was counted when it started; the survivor carries on as one.
                    self.counters.significant -= 1;
                }
                let s = self.segments.get_mut(&survivor).expect("survivor exists");
                s.first = s.first.min(lost.first);
                merge_sorted(&mut s.extent, &lost.extent, &mut scratch.merged);
            }
            let s = self.segments.get_mut(&survivor).expect("survivor exists");
            if announced && !s.significant {
                // A significant part makes the whole significant: it is at least as large and as long.
                s.significant = true;
                self.counters.significant += 1;
            }
            if !from.is_empty() {
                events.push(Event::SegmentMerged { into: survivor, from, frame: p });
            }
        }
        if any_rename {
            let rename = |id: &mut SegmentId| {
                if let Ok(i) = live.binary_search(id)
                    && scratch.rename[i] != NONE
                {
                    *id = scratch.rename[i];
                }
            };
            for pk in &mut self.pending {
                pk.born.iter_mut().for_each(rename);
                pk.active.iter_mut().for_each(rename);
                pk.born.sort_unstable();
                pk.born.dedup();
                pk.active.sort_unstable();
                pk.active.dedup();
            }
        }
    }

    /// The survivor a previous segment was merged into (itself if none), by its live index.
    fn renamed(&self, live_index: usize) -> SegmentId {
        match self.scratch.rename[live_index] {
            NONE => self.live[live_index],
            r => r,
        }
    }

    /// Step 3, assign: every group gets its segment (the first link's survivor, or a new one: a birth) and
    /// grows its extent; fills `scratch.now_live` (ascending). Returns the segments born.
    fn assign(&mut self, groups: &Groups, p: u64) -> Vec<SegmentId> {
        let mut born = Vec::new();
        let mut now_live = std::mem::take(&mut self.scratch.now_live);
        now_live.clear();
        // Links are collected: the previous frame's assignment can be overwritten with this frame's.
        self.prev_segment.fill(NONE);
        for g in 0..groups.len() {
            let (group, links) = (groups.triangles(g), groups.links(g));
            let id = match links.first() {
                Some(l) => self.renamed(self.live.binary_search(l).expect("links point at live segments")),
                None => {
                    let id = self.next_id;
                    self.next_id += 1;
                    self.segments.insert(
                        id,
                        Segment { id, first: p, last: p, extent: Vec::new(), significant: false, ended: false },
                    );
                    born.push(id);
                    id
                }
            };
            let s = self.segments.get_mut(&id).expect("segment exists");
            s.last = p;
            merge_sorted(&mut s.extent, group, &mut self.scratch.merged);
            for &t in group {
                self.prev_segment[t as usize] = id;
            }
            now_live.push(id);
        }
        now_live.sort_unstable();
        now_live.dedup();
        self.scratch.now_live = now_live;
        born
    }

    /// Step 4, end: segments live at the previous frame and not continued have ended at p - 1 (in the
    /// previous live order). Makes `now_live` the live set. Returns whether a significant one ended.
    fn end_continued(&mut self, events: &mut Vec<Event>) -> bool {
        let mut segment_end = false;
        for i in 0..self.live.len() {
            let id = self.renamed(i);
            if self.scratch.now_live.binary_search(&id).is_ok() {
                continue;
            }
            segment_end |= self.end_segment(id, events);
        }
        std::mem::swap(&mut self.live, &mut self.scratch.now_live);
        segment_end
    }

    /// Step 5, promote: live segments that reach both floors now start to count.
    fn promote(&mut self, p: u64, events: &mut Vec<Event>) {
        for id in &self.live {
            let seg = self.segments.get_mut(id).expect("live segment exists");
            if !seg.significant && seg.extent.len() >= self.min_triangles && p - seg.first + 1 >= self.min_frames {
                seg.significant = true;
                self.counters.significant += 1;
                events.push(Event::SegmentStarted { segment: *id, first: seg.first, frame: p });
            }
        }
    }

    /// Step 6, queue: this frame is a key-frame candidate (the first, a segment was born, or one ended); its
    /// buffers come from a resolved candidate when one is spare.
    fn queue(&mut self, frame: &LabelFrame, first: bool, segment_end: bool, born: Vec<SegmentId>) {
        let mut pk = self.scratch.spare.pop().unwrap_or_default();
        pk.frame = frame.index;
        pk.time = frame.time;
        pk.first = first;
        pk.segment_end = segment_end;
        pk.born = born;
        pk.active.clear();
        pk.active.extend_from_slice(&self.live);
        if pk.areas.capacity() == 0
            && let Some(buf) = self.scratch.spare_areas.pop()
        {
            pk.areas = buf;
        }
        pk.areas.clear();
        pk.areas.extend_from_slice(&frame.areas);
        self.pending.push_back(pk);
    }

    /// Ends the stream: every open segment ends, every pending key frame is emitted.
    pub fn finish(&mut self) -> Vec<Event> {
        let mut events = Vec::new();
        for id in std::mem::take(&mut self.live) {
            self.end_segment(id, &mut events);
        }
        self.live.clear();
        self.prev_segment.iter_mut().for_each(|s| *s = NONE);
        let now = self.last_frame.unwrap_or(0);
        self.emit_ready(now, true, &mut events);
        self.collect_garbage();
        events
    }

    /// Marks a segment ended; reports it (significant) or counts it (noise). Returns whether it was significant.
    fn end_segment(&mut self, id: SegmentId, events: &mut Vec<Event>) -> bool {
        let Some(seg) = self.segments.get_mut(&id) else { return false };
        if seg.ended {
            return false;
        }
        seg.ended = true;
        if !seg.significant {
            self.counters.noise += 1;
            return false;
        }
        events.push(Event::SegmentEnded {
            segment: id,
            first: seg.first,
            last: seg.last,
            extent: seg.extent.len() as u32,
        });
        if self.record_finished {
            self.finished.push(seg.clone());
        }
        true
    }

    fn emit_ready(&mut self, now: u64, force_all: bool, events: &mut Vec<Event>) {
        while let Some(front) = self.pending.front() {
            let all_ended = front.active.iter().all(|id| self.segments.get(id).is_none_or(|s| s.ended));
            let forced = now.saturating_sub(front.frame) >= self.max_lag;
            if !(all_ended || forced || force_all) {
                break;
            }
            let pk = self.pending.pop_front().expect("a front exists");
            if let Some(kf) = self.resolve(&pk) {
                self.counters.key_frames += 1;
                events.push(Event::KeyFrame(kf));
            }
            if self.scratch.spare.len() < SPARE_CANDIDATES {
                self.scratch.spare.push(pk);
            }
        }
    }

    /// Decides whether a pending frame is a key frame and builds its graph from what is known now.
    fn resolve(&mut self, pk: &PendingKeyFrame) -> Option<KeyFrame> {
        let mut reasons = Vec::new();
        if pk.first {
            reasons.push(KeyFrameReason::First);
        }
        let starts_here =
            pk.born.iter().any(|id| self.segments.get(id).is_some_and(|s| s.significant && s.first == pk.frame));
        if starts_here {
            reasons.push(KeyFrameReason::SegmentStart);
        }
        if pk.segment_end {
            reasons.push(KeyFrameReason::SegmentEnd);
        }
        if reasons.is_empty() {
            return None;
        }
        let n = self.topology.triangle_count();
        let st = &mut self.scratch.st;
        st.clear();
        st.resize(n, false);
        let mut segments = Vec::new();
        let mut open = 0u32;
        for id in &pk.active {
            let Some(seg) = self.segments.get(id) else { continue };
            if !seg.significant {
                continue;
            }
            segments.push(*id);
            open += (!seg.ended) as u32;
            for &t in &seg.extent {
                st[t as usize] = true;
            }
        }
        let graph = KeyFrameGraph::from_mask(&self.topology, st, &pk.areas, &mut self.scratch.region);
        Some(KeyFrame {
            frame: pk.frame,
            time: pk.time,
            reasons,
            segments,
            open_segments: open,
            graph,
            label: None,
            label_distance: None,
            embedding: None,
        })
    }

    /// Drops ended segments that no pending key frame can refer to (they ended before its frame).
    fn collect_garbage(&mut self) {
        let horizon = self.pending.front().map(|p| p.frame).unwrap_or(u64::MAX);
        self.segments.retain(|_, s| !s.ended || s.last >= horizon);
    }
}

/// What a checkpoint keeps of a [`Segmenter`]: everything but the topology and the settings (rebuilt from
/// the stream) and the scratch buffers. Triangle assignments are stored as `id + 1` (0 = rigid) so that
/// they encode in one or two bytes each.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmenterState {
    prev_segment: Vec<u64>,
    segments: Vec<Segment>,
    live: Vec<SegmentId>,
    pending: Vec<PendingKeyFrame>,
    next_id: SegmentId,
    last_frame: Option<u64>,
    counters: SegmentCounters,
    record_finished: bool,
    finished: Vec<Segment>,
}

impl Segmenter {
    /// The state to checkpoint.
    pub fn state(&self) -> SegmenterState {
        SegmenterState {
            prev_segment: self.prev_segment.iter().map(|&s| if s == NONE { 0 } else { s + 1 }).collect(),
            segments: self.segments.values().cloned().collect(),
            live: self.live.clone(),
            pending: self.pending.iter().cloned().collect(),
            next_id: self.next_id,
            last_frame: self.last_frame,
            counters: self.counters,
            record_finished: self.record_finished,
            finished: self.finished.clone(),
        }
    }

    /// Restores a state from [`Segmenter::state`] into a segmenter built for the same mesh, checking every
    /// length and id against it.
    pub fn restore_state(&mut self, state: SegmenterState) -> Result<(), String> {
        let n = self.topology.triangle_count();
        if state.prev_segment.len() != n {
            return Err(format!("{} triangle assignments for a mesh of {n} triangles", state.prev_segment.len()));
        }
        let mut segments = BTreeMap::new();
        for seg in state.segments {
            if seg.id >= state.next_id || seg.first > seg.last {
                return Err(format!("segment {} is malformed", seg.id));
            }
            if seg.extent.windows(2).any(|w| w[0] >= w[1]) || seg.extent.last().is_some_and(|&t| t as usize >= n) {
                return Err(format!("segment {}: its extent is not ascending triangle ids below {n}", seg.id));
            }
            if segments.insert(seg.id, seg).is_some() {
                return Err("a segment id appears twice".into());
            }
        }
        if state.live.windows(2).any(|w| w[0] >= w[1])
            || state.live.iter().any(|id| segments.get(id).is_none_or(|s| s.ended))
        {
            return Err("live segments must be ascending ids of open segments".into());
        }
        let mut prev_segment = Vec::with_capacity(n);
        for &s in &state.prev_segment {
            let id = if s == 0 { NONE } else { s - 1 };
            if id != NONE && state.live.binary_search(&id).is_err() {
                return Err(format!("a triangle belongs to segment {id}, which is not live"));
            }
            prev_segment.push(id);
        }
        let last = state.last_frame.unwrap_or(0);
        for pk in &state.pending {
            // Only a candidate that can no longer be a key frame has released its areas.
            let areas_ok = pk.areas.len() == n || (pk.areas.is_empty() && !pk.first && !pk.segment_end);
            if !areas_ok || pk.frame > last || state.last_frame.is_none() {
                return Err(format!("pending key frame {} does not fit the mesh or the stream", pk.frame));
            }
            if pk.born.iter().chain(&pk.active).any(|&id| id >= state.next_id) {
                return Err(format!("pending key frame {} names an unknown segment", pk.frame));
            }
        }
        if state.pending.windows(2).any(|w| w[0].frame >= w[1].frame) {
            return Err("pending key frames must be in frame order".into());
        }
        self.prev_segment = prev_segment;
        self.segments = segments;
        self.live = state.live;
        self.pending = state.pending.into_iter().collect();
        self.next_id = state.next_id;
        self.last_frame = state.last_frame;
        self.counters = state.counters;
        self.record_finished = state.record_finished;
        self.finished = state.finished;
        Ok(())
    }
}

/// `into ∪= add`, both ascending without duplicates; `buf` is scratch.
fn merge_sorted(into: &mut Vec<u32>, add: &[u32], buf: &mut Vec<u32>) {
    if add.is_empty() {
        return;
    }
    if into.last().is_none_or(|&l| l < add[0]) {
        into.extend_from_slice(add);
        return;
    }
    buf.clear();
    buf.reserve(into.len() + add.len());
    let (mut i, mut j) = (0, 0);
    while i < into.len() && j < add.len() {
        let (a, b) = (into[i], add[j]);
        if a < b {
            buf.push(a);
            i += 1;
        } else if b < a {
            buf.push(b);
            j += 1;
        } else {
            buf.push(a);
            i += 1;
            j += 1;
        }
    }
    buf.extend_from_slice(&into[i..]);
    buf.extend_from_slice(&add[j..]);
    std::mem::swap(into, buf);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merge_sorted_unions() {
        let mut a = vec![1, 3, 5];
        merge_sorted(&mut a, &[2, 3, 9], &mut Vec::new());
        assert_eq!(a, vec![1, 2, 3, 5, 9]);
        merge_sorted(&mut a, &[10, 11], &mut Vec::new());
        assert_eq!(a, vec![1, 2, 3, 5, 9, 10, 11]);
    }

    fn frame(index: u64, deformed: &[u32], n: usize) -> LabelFrame {
        let mut mask = vec![false; n];
        deformed.iter().for_each(|&t| mask[t as usize] = true);
        LabelFrame {
            index,
            time: index as f64,
            deformed_count: deformed.len() as u32,
            deformed: mask,
            areas: vec![1.0; n],
            sigma: 1.0,
            threshold: 1.0,
            counts: Default::default(),
            signature: Vec::new(),
        }
    }

    #[test]
    fn a_candidate_that_can_no_longer_be_a_key_frame_releases_its_areas() {
        // A strip of 12 triangles: segment A (triangle 0) lives on; B (triangle 10) is born at frame 1 and
        // ends as noise after one frame, so frame 1 can no longer be a key frame once frame 2 is seen.
        let faces: Vec<[u32; 3]> = (0..12u32).map(|i| [i, i + 1, i + 2]).collect();
        let topology = Topology::new(14, faces).unwrap();
        let settings =
            SegmentSettings { min_triangles: 0.0, min_frames: 2, max_lag: crate::config::MaxLag::Frames(32) };
        let mut seg = Segmenter::new(&topology, &settings);
        seg.push(&frame(0, &[0], 12));
        seg.push(&frame(1, &[0, 10], 12));
        assert!(seg.pending.iter().all(|pk| pk.areas.len() == 12), "both candidates are still open");
        seg.push(&frame(2, &[0], 12));
        let held: Vec<(u64, usize)> = seg.pending.iter().map(|pk| (pk.frame, pk.areas.len())).collect();
        assert_eq!(held, vec![(0, 12), (1, 0)], "frame 0 (first) keeps its areas, frame 1 has released them");
        // A state with a released candidate restores; one whose certain key frame lost its areas does not.
        let state = seg.state();
        Segmenter::new(&topology, &settings).restore_state(state.clone()).unwrap();
        let mut edited = state;
        edited.pending[0].areas.clear();
        assert!(Segmenter::new(&topology, &settings).restore_state(edited).is_err());
        // The released candidate still blocks the queue: nothing is emitted before A ends, then frame 0 only.
        let events = seg.push(&frame(3, &[], 12));
        let keys: Vec<u64> =
            events.iter().filter_map(|e| if let Event::KeyFrame(k) = e { Some(k.frame) } else { None }).collect();
        assert_eq!(keys, vec![0, 3]);
    }

    #[test]
    fn union_find_is_order_independent() {
        let pairs = [(0u32, 1u32), (2, 3), (1, 3), (5, 6)];
        let mut a = UnionFind::new(8);
        let mut b = UnionFind::new(8);
        for &(x, y) in &pairs {
            a.union(x, y);
        }
        for &(x, y) in pairs.iter().rev() {
            b.union(y, x);
        }
        for x in 0..8 {
            for y in 0..8 {
                assert_eq!(a.find(x) == a.find(y), b.find(x) == b.find(y));
            }
        }
    }
}
