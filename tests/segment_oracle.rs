//! The online segmenter against a plain batch implementation of Algorithm 1 + noise floor + key frames +
//! graphs (whole mask in memory, breadth-first search), on random meshes with random label masks.

use std::collections::{BTreeSet, VecDeque};

use proptest::prelude::*;
use strainmatch::config::{MaxLag, SegmentSettings};
use strainmatch::events::Event;
use strainmatch::labels::LabelFrame;
use strainmatch::mesh::Topology;
use strainmatch::segment::Segmenter;
use strainmatch::strain::StrainCounts;

/// A connected component of deformed (triangle, frame) nodes.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct BatchSegment {
    first: usize,
    last: usize,
    extent: BTreeSet<u32>,
}

/// A key-frame graph as plain data: node (deformed?, triangle count, smallest triangle), sorted edges.
type PlainGraph = (Vec<(bool, u32, u32)>, BTreeSet<(u32, u32)>);

/// Significant segments as (first, last, extent size).
type PlainSegments = Vec<(usize, usize, usize)>;

/// Key frames with their graphs.
type PlainKeyFrames = Vec<(usize, PlainGraph)>;

/// Triangle adjacency by brute force over shared edges (independent of `Topology`'s).
fn neighbours(faces: &[[u32; 3]]) -> Vec<Vec<u32>> {
    let edges = |f: &[u32; 3]| -> Vec<(u32, u32)> {
        (0..3).map(|k| (f[k].min(f[(k + 1) % 3]), f[k].max(f[(k + 1) % 3]))).filter(|e| e.0 != e.1).collect()
    };
    let mut nb = vec![Vec::new(); faces.len()];
    for a in 0..faces.len() {
        for b in 0..faces.len() {
            if a != b && edges(&faces[a]).iter().any(|e| edges(&faces[b]).contains(e)) {
                nb[a].push(b as u32);
            }
        }
    }
    nb
}

/// Algorithm 1 over the whole mask: BFS over space-time nodes.
fn batch_segments(nb: &[Vec<u32>], mask: &[Vec<bool>]) -> Vec<BatchSegment> {
    let (m, n) = (mask.len(), nb.len());
    let mut seen = vec![vec![false; n]; m];
    let mut out = Vec::new();
    for p0 in 0..m {
        for t0 in 0..n {
            if !mask[p0][t0] || seen[p0][t0] {
                continue;
            }
            let mut seg = BatchSegment { first: p0, last: p0, extent: BTreeSet::new() };
            let mut queue = VecDeque::from([(t0, p0)]);
            seen[p0][t0] = true;
            while let Some((t, p)) = queue.pop_front() {
                seg.first = seg.first.min(p);
                seg.last = seg.last.max(p);
                seg.extent.insert(t as u32);
                let mut next: Vec<(usize, usize)> = nb[t].iter().map(|&u| (u as usize, p)).collect();
                if p > 0 {
                    next.push((t, p - 1));
                }
                if p + 1 < m {
                    next.push((t, p + 1));
                }
                for (u, q) in next {
                    if mask[q][u] && !seen[q][u] {
                        seen[q][u] = true;
                        queue.push_back((u, q));
                    }
                }
            }
            out.push(seg);
        }
    }
    out
}

/// Regions of equal ST value by BFS, and the edges between them.
fn batch_graph(nb: &[Vec<u32>], st: &[bool]) -> PlainGraph {
    let n = st.len();
    let mut region = vec![usize::MAX; n];
    let mut nodes = Vec::new();
    for seed in 0..n {
        if region[seed] != usize::MAX {
            continue;
        }
        let id = nodes.len();
        let mut count = 0;
        let mut queue = VecDeque::from([seed]);
        region[seed] = id;
        while let Some(t) = queue.pop_front() {
            count += 1;
            for &u in &nb[t] {
                if region[u as usize] == usize::MAX && st[u as usize] == st[seed] {
                    region[u as usize] = id;
                    queue.push_back(u as usize);
                }
            }
        }
        nodes.push((st[seed], count, seed as u32));
    }
    let mut edges = BTreeSet::new();
    for t in 0..n {
        for &u in &nb[t] {
            let (a, b) = (region[t] as u32, region[u as usize] as u32);
            if a != b {
                edges.insert((a.min(b), a.max(b)));
            }
        }
    }
    (nodes, edges)
}

/// The batch definition: significant segments, key frames and their graphs.
fn batch(faces: &[[u32; 3]], mask: &[Vec<bool>], settings: &SegmentSettings) -> (PlainSegments, PlainKeyFrames, usize) {
    let nb = neighbours(faces);
    let n = faces.len();
    let all = batch_segments(&nb, mask);
    let longest = all.iter().map(|s| s.last - s.first + 1).max().unwrap_or(0);
    let min_tri = settings.min_triangles_for(n);
    let significant: Vec<&BatchSegment> = all
        .iter()
        .filter(|s| s.extent.len() >= min_tri && (s.last - s.first + 1) as u64 >= settings.min_frames)
        .collect();
    let mut keys = BTreeSet::from([0usize]);
    for s in &significant {
        keys.insert(s.first);
        if s.last + 1 < mask.len() {
            keys.insert(s.last + 1);
        }
    }
    let graphs = keys
        .into_iter()
        .filter(|&p| p < mask.len())
        .map(|p| {
            let mut st = vec![false; n];
            for s in significant.iter().filter(|s| s.first <= p && p <= s.last) {
                for &t in &s.extent {
                    st[t as usize] = true;
                }
            }
            (p, batch_graph(&nb, &st))
        })
        .collect();
    let mut segs: Vec<(usize, usize, usize)> = significant.iter().map(|s| (s.first, s.last, s.extent.len())).collect();
    segs.sort();
    (segs, graphs, longest)
}

/// The online segmenter over the same mask, with `finish` at the end.
fn online(
    faces: &[[u32; 3]],
    nverts: usize,
    mask: &[Vec<bool>],
    settings: &SegmentSettings,
) -> (PlainSegments, PlainKeyFrames) {
    let topo = Topology::new(nverts, faces.to_vec()).unwrap();
    let mut seg = Segmenter::new(&topo, settings);
    let mut events = Vec::new();
    for (p, labels) in mask.iter().enumerate() {
        let frame = LabelFrame {
            index: p as u64,
            time: p as f64,
            deformed: labels.clone(),
            areas: vec![1.0; faces.len()],
            sigma: 1.0,
            threshold: 1.0,
            deformed_count: labels.iter().filter(|&&d| d).count() as u32,
            counts: StrainCounts::default(),
            signature: Vec::new(),
        };
        events.extend(seg.push(&frame));
    }
    events.extend(seg.finish());
    let mut segs = Vec::new();
    let mut graphs = Vec::new();
    for e in events {
        match e {
            Event::SegmentEnded { first, last, extent, .. } => {
                segs.push((first as usize, last as usize, extent as usize))
            }
            Event::KeyFrame(k) => {
                let nodes = k
                    .graph
                    .nodes()
                    .map(|n| (n.kind == strainmatch::graph::NodeKind::Deformed, n.triangles, n.first_triangle))
                    .collect();
                let edges = k.graph.edges().into_iter().map(|[a, b]| (a, b)).collect();
                graphs.push((k.frame as usize, (nodes, edges)));
            }
            _ => {}
        }
    }
    segs.sort();
    (segs, graphs)
}

/// A triangulated grid of `w × h` quads, optionally with a non-manifold fin on the first edge.
fn mesh(w: usize, h: usize, fin: bool) -> (Vec<[u32; 3]>, usize) {
    let vid = |i: usize, j: usize| (j * (w + 1) + i) as u32;
    let mut faces = Vec::new();
    for j in 0..h {
        for i in 0..w {
            faces.push([vid(i, j), vid(i + 1, j), vid(i + 1, j + 1)]);
            faces.push([vid(i, j), vid(i + 1, j + 1), vid(i, j + 1)]);
        }
    }
    let mut nverts = (w + 1) * (h + 1);
    if fin {
        faces.push([vid(0, 0), vid(1, 0), nverts as u32]);
        nverts += 1;
    }
    (faces, nverts)
}

fn case() -> impl Strategy<Value = (usize, usize, bool, Vec<Vec<bool>>)> {
    (1usize..5, 1usize..4, any::<bool>(), 1usize..14, 0.05f64..0.6).prop_flat_map(|(w, h, fin, m, density)| {
        let n = 2 * w * h + fin as usize;
        let cell = prop::bool::weighted(density);
        (Just(w), Just(h), Just(fin), prop::collection::vec(prop::collection::vec(cell, n), m))
    })
}

fn check_all_prefixes(
    w: usize,
    h: usize,
    fin: bool,
    mask: &[Vec<bool>],
    settings: &SegmentSettings,
    lag_bounded: bool,
) {
    let (faces, nverts) = mesh(w, h, fin);
    for len in 1..=mask.len() {
        let prefix = &mask[..len];
        let (want_segs, want_graphs, longest) = batch(&faces, prefix, settings);
        if lag_bounded && longest as u64 >= settings.max_lag.frames() {
            continue;
        }
        let (got_segs, got_graphs) = online(&faces, nverts, prefix, settings);
        assert_eq!(got_segs, want_segs, "segments differ after {len} frames");
        let want_frames: Vec<usize> = want_graphs.iter().map(|g| g.0).collect();
        let got_frames: Vec<usize> = got_graphs.iter().map(|g| g.0).collect();
        assert_eq!(got_frames, want_frames, "key frames differ after {len} frames");
        for (g, w) in got_graphs.iter().zip(&want_graphs) {
            assert_eq!(g.1, w.1, "graph of key frame {} differs after {len} frames", g.0);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn unlimited_lag_paper_floors((w, h, fin, mask) in case()) {
        check_all_prefixes(w, h, fin, &mask, &SegmentSettings::paper(), false);
    }

    #[test]
    fn unlimited_lag_default_floors((w, h, fin, mask) in case()) {
        let s = SegmentSettings { max_lag: MaxLag::Unlimited, ..SegmentSettings::default() };
        check_all_prefixes(w, h, fin, &mask, &s, false);
    }

    #[test]
    fn unlimited_lag_high_floors((w, h, fin, mask) in case()) {
        let s = SegmentSettings { min_triangles: 0.2, min_frames: 3, max_lag: MaxLag::Unlimited };
        check_all_prefixes(w, h, fin, &mask, &s, false);
    }

    #[test]
    fn finite_lag_equals_batch_when_segments_are_shorter((w, h, fin, mask) in case(), lag in 1u64..6) {
        let s = SegmentSettings { min_triangles: 0.0, min_frames: 2, max_lag: MaxLag::Frames(lag) };
        check_all_prefixes(w, h, fin, &mask, &s, true);
    }
}

#[test]
fn emitted_key_frames_never_wait_longer_than_the_lag() {
    // One triangle deformed forever: with lag 3 the first key frame comes out at frame 3, open.
    let (faces, nverts) = mesh(2, 1, false);
    let topo = Topology::new(nverts, faces.clone()).unwrap();
    let s = SegmentSettings { min_triangles: 0.0, min_frames: 1, max_lag: MaxLag::Frames(3) };
    let mut seg = Segmenter::new(&topo, &s);
    let mut emitted_at = Vec::new();
    for p in 0..10u64 {
        let mut deformed = vec![false; faces.len()];
        deformed[0] = true;
        let frame = LabelFrame {
            index: p,
            time: p as f64,
            deformed,
            areas: vec![1.0; faces.len()],
            sigma: 1.0,
            threshold: 1.0,
            deformed_count: 1,
            counts: StrainCounts::default(),
            signature: Vec::new(),
        };
        for e in seg.push(&frame) {
            if let Event::KeyFrame(k) = e {
                emitted_at.push((k.frame, p, k.open_segments));
            }
        }
    }
    assert_eq!(emitted_at, vec![(0, 3, 1)]);
}
