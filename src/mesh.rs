//! Mesh connectivity and frames: the [`Topology`] shared by every frame of a sequence (faces and the
//! edge adjacency of triangles, built once), the [`Frame`] that sources produce, and the checks that
//! a frame fits the topology ([`Topology::check_frame`]).
//!
//! This module owns no I/O: readers live in [`crate::io`]. It does not resample or compute strain.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::math::{Real, Vec3, triangle_area};

/// One frame of a deforming mesh as a source produces it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Position of the frame in its sequence (0-based, after ordering; resampled frames are renumbered).
    pub index: u64,
    /// Time stamp in seconds.
    pub time: f64,
    /// Vertex positions.
    pub positions: Vec<Vec3>,
    /// Faces carried by the frame file (OBJ, PLY), if any; checked against the topology.
    #[serde(skip)]
    pub faces: Option<Arc<Vec<[u32; 3]>>>,
    /// Where the frame came from (file name), for messages.
    pub origin: String,
}

/// Why a frame does not fit the topology. Every variant names the frame and the first offending element.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// Vertex count differs from the topology's.
    #[error(
        "{origin} (frame {index}): {found} vertices, the sequence has {expected}; every frame must carry the same vertices"
    )]
    VertexCount {
        /// Frame origin.
        origin: String,
        /// Frame index.
        index: u64,
        /// Expected vertex count.
        expected: usize,
        /// Vertex count found.
        found: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("{origin} (frame {index}): vertex {vertex} has a non-finite coordinate {value}")]
    NonFinite {
        /// Frame origin.
        origin: String,
        /// Frame index.
        index: u64,
        /// 0-based vertex index.
        vertex: usize,
        /// The offending value (as text, so that NaN compares equal in tests).
        value: String,
    },
    /// The frame's faces differ from the sequence's.
    #[error("{origin} (frame {index}): {detail}; the connectivity must stay fixed")]
    FacesChanged {
        /// Frame origin.
        origin: String,
        /// Frame index.
        index: u64,
        /// First difference.
        detail: String,
    },
    /// Frame index or time does not increase.
    #[error("{origin} (frame {index}): arrives after frame {previous}; frames must come in increasing order")]
    OutOfOrder {
        /// Frame origin.
        origin: String,
        /// Frame index.
        index: u64,
        /// Index of the frame processed before it.
        previous: u64,
    },
}

/// Why faces cannot make a topology.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TopologyError {
    /// No faces at all.
    #[error("the mesh has no triangles")]
    Empty,
    /// A face refers to a vertex that does not exist.
    #[error("face {face} refers to vertex {vertex}, but the mesh has {vertex_count} vertices")]
    VertexOutOfRange {
        /// Face index.
        face: usize,
        /// Offending vertex index.
        vertex: u32,
        /// Vertex count.
        vertex_count: usize,
    },
    /// Too many triangles to index with `u32`.
    #[error("{0} triangles is more than this build supports (2^32 - 1)")]
    TooLarge(usize),
}

/// Fixed connectivity: vertex count, triangles, and which triangles share an edge.
///
/// Two triangles are spatial neighbours when they share an edge (both endpoints). The faces of a
/// non-manifold edge (a fan of `k >= 3` faces) are linked in a ring, in face order: each is a
/// neighbour of the next and the previous one around the edge, so adjacency stays linear in the number
/// of faces whatever the input (`k` faces on one edge give `2k` links, not `k(k-1)`). For `k = 3` the
/// ring is every pair, as before; for larger fans two faces are connected through the ones between
/// them. A ring was chosen over a star through a virtual node because every consumer (segments, 1-ring
/// smoothing, key-frame graphs) reads triangle-to-triangle lists and stays unchanged. Triangles that
/// repeat a vertex (`[a, a, b]`) are kept: they are degenerate and get zero strain, but they still have
/// neighbours.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Topology {
    vertex_count: usize,
    faces: Arc<Vec<[u32; 3]>>,
    /// CSR offsets into `neighbours`, length `faces.len() + 1`.
    offsets: Vec<u32>,
    /// Neighbour triangle indices, sorted ascending per triangle, without duplicates.
    neighbours: Vec<u32>,
}

/// CSR triangle adjacency of `faces`: undirected edges sorted with their faces, then each edge's
/// faces linked in a ring (two faces: one link; `k >= 3`: `k` links). Linear memory, `O(T log T)` time.
fn edge_adjacency(faces: &[[u32; 3]]) -> (Vec<u32>, Vec<u32>) {
    let mut edges: Vec<(u32, u32, u32)> = Vec::with_capacity(faces.len() * 3);
    for (f, tri) in faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            if a != b {
                edges.push((a.min(b), a.max(b), f as u32));
            }
        }
    }
    edges.sort_unstable();
    edges.dedup();
    let mut links: Vec<(u32, u32)> = Vec::with_capacity(edges.len() * 2);
    let mut start = 0;
    while start < edges.len() {
        let key = (edges[start].0, edges[start].1);
        let end = start + edges[start..].iter().take_while(|e| (e.0, e.1) == key).count();
        let fan = &edges[start..end];
        let k = fan.len();
        if k >= 2 {
            // A pair is one link; a ring of k >= 3 faces closes back to the first.
            let count = if k == 2 { 1 } else { k };
            for i in 0..count {
                let (x, y) = (fan[i].2, fan[(i + 1) % k].2);
                links.push((x, y));
                links.push((y, x));
            }
        }
        start = end;
    }
    links.sort_unstable();
    links.dedup();
    let mut offsets = Vec::with_capacity(faces.len() + 1);
    offsets.push(0u32);
    let mut at = 0;
    for t in 0..faces.len() as u32 {
        at += links[at..].iter().take_while(|l| l.0 == t).count();
        offsets.push(at as u32);
    }
    let neighbours = links.into_iter().map(|l| l.1).collect();
    (offsets, neighbours)
}

impl Topology {
    /// Builds the topology and its triangle adjacency.
    pub fn new(vertex_count: usize, faces: Vec<[u32; 3]>) -> Result<Self, TopologyError> {
        Self::from_shared(vertex_count, Arc::new(faces))
    }

    /// As [`Topology::new`], sharing the face list.
    pub fn from_shared(vertex_count: usize, faces: Arc<Vec<[u32; 3]>>) -> Result<Self, TopologyError> {
        if faces.is_empty() {
            return Err(TopologyError::Empty);
        }
        if faces.len() >= u32::MAX as usize {
            return Err(TopologyError::TooLarge(faces.len()));
        }
        for (f, tri) in faces.iter().enumerate() {
            for &v in tri {
                if v as usize >= vertex_count {
                    return Err(TopologyError::VertexOutOfRange { face: f, vertex: v, vertex_count });
                }
            }
        }
        let (offsets, neighbours) = edge_adjacency(&faces);
        Ok(Self { vertex_count, faces, offsets, neighbours })
    }

    /// Number of vertices every frame must carry.
    pub fn vertex_count(&self) -> usize {
        self.vertex_count
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.faces.len()
    }

    /// The triangles.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// The shared face list.
    pub fn shared_faces(&self) -> &Arc<Vec<[u32; 3]>> {
        &self.faces
    }

    /// Triangles sharing an edge with triangle `t`, ascending.
    #[inline]
    pub fn neighbours(&self, t: usize) -> &[u32] {
        &self.neighbours[self.offsets[t] as usize..self.offsets[t + 1] as usize]
    }

    /// Area of every triangle for the given positions, written into `out` (resized to fit).
    pub fn triangle_areas(&self, positions: &[Vec3], out: &mut Vec<Real>) {
        out.clear();
        out.extend(
            self.faces
                .iter()
                .map(|t| triangle_area(positions[t[0] as usize], positions[t[1] as usize], positions[t[2] as usize])),
        );
    }

    /// Checks that `frame` fits: same vertex count, finite coordinates, and the same faces if it
    /// carries any. Reports the first offending element.
    pub fn check_frame(&self, frame: &Frame) -> Result<(), FrameError> {
        if frame.positions.len() != self.vertex_count {
            return Err(FrameError::VertexCount {
                origin: frame.origin.clone(),
                index: frame.index,
                expected: self.vertex_count,
                found: frame.positions.len(),
            });
        }
        for (v, p) in frame.positions.iter().enumerate() {
            if let Some(bad) = p.iter().find(|c| !c.is_finite()) {
                return Err(FrameError::NonFinite {
                    origin: frame.origin.clone(),
                    index: frame.index,
                    vertex: v,
                    value: bad.to_string(),
                });
            }
        }
        if let Some(faces) = &frame.faces
            && !Arc::ptr_eq(faces, &self.faces)
            && faces.as_slice() != self.faces.as_slice()
        {
            let detail = if faces.len() != self.faces.len() {
                format!("{} faces, the sequence has {}", faces.len(), self.faces.len())
            } else {
                let f = faces.iter().zip(self.faces.iter()).position(|(a, b)| a != b).unwrap_or(0);
                format!("face {f} is {:?}, the sequence has {:?}", faces[f], self.faces[f])
            };
            return Err(FrameError::FacesChanged { origin: frame.origin.clone(), index: frame.index, detail });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(positions: Vec<Vec3>, faces: Option<Vec<[u32; 3]>>) -> Frame {
        Frame { index: 3, time: 0.1, positions, faces: faces.map(Arc::new), origin: "f.obj".into() }
    }

    #[test]
    fn adjacency_of_a_quad_and_a_non_manifold_fin() {
        // Two triangles sharing edge 1-2, plus a third on the same edge (non-manifold), plus a loose one.
        let topo = Topology::new(6, vec![[0, 1, 2], [2, 1, 3], [1, 2, 4], [3, 4, 5]]).unwrap();
        assert_eq!(topo.neighbours(0), &[1, 2]);
        assert_eq!(topo.neighbours(1), &[0, 2]);
        assert_eq!(topo.neighbours(2), &[0, 1]);
        assert_eq!(topo.neighbours(3), &[] as &[u32]);
    }

    /// Plain oracle: every edge's faces in face order, pairwise when at most three, else a ring.
    fn oracle(faces: &[[u32; 3]]) -> Vec<Vec<u32>> {
        let mut by_edge: std::collections::BTreeMap<(u32, u32), Vec<u32>> = Default::default();
        for (f, t) in faces.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                if a != b {
                    let list = by_edge.entry((a.min(b), a.max(b))).or_default();
                    if !list.contains(&(f as u32)) {
                        list.push(f as u32);
                    }
                }
            }
        }
        let mut adj = vec![std::collections::BTreeSet::new(); faces.len()];
        for list in by_edge.values() {
            let k = list.len();
            for i in 0..k {
                for j in 0..k {
                    let ring = j == (i + 1) % k || i == (j + 1) % k;
                    if i != j && (k <= 3 || ring) {
                        adj[list[i] as usize].insert(list[j]);
                    }
                }
            }
        }
        adj.into_iter().map(|s| s.into_iter().collect()).collect()
    }

    #[test]
    fn adjacency_matches_the_oracle_on_random_soups() {
        let mut rng = crate::rng::SplitMix64::new(11);
        for case in 0..200 {
            let v = 3 + (case % 7) as u32;
            let faces: Vec<[u32; 3]> = (0..1 + case % 40)
                .map(|_| std::array::from_fn(|_| (rng.uniform(0.0, f64::from(v)) as u32).min(v - 1)))
                .collect();
            let topo = Topology::new(v as usize, faces.clone()).unwrap();
            let want = oracle(&faces);
            for (t, w) in want.iter().enumerate() {
                assert_eq!(topo.neighbours(t), w.as_slice(), "case {case} triangle {t} of {faces:?}");
            }
        }
    }

    #[test]
    fn a_fan_of_many_faces_on_one_edge_is_linear() {
        // 10,000 copies of one triangle: each face has two ring neighbours, not 9,999.
        let topo = Topology::new(3, vec![[0, 1, 2]; 10_000]).unwrap();
        assert_eq!(topo.neighbours(0), &[1, 9_999]);
        assert_eq!(topo.neighbours(5), &[4, 6]);
        assert!((0..10_000).all(|t| topo.neighbours(t).len() == 2));
    }

    #[test]
    fn bad_faces_are_rejected() {
        assert_eq!(Topology::new(3, vec![]), Err(TopologyError::Empty));
        assert_eq!(
            Topology::new(3, vec![[0, 1, 3]]),
            Err(TopologyError::VertexOutOfRange { face: 0, vertex: 3, vertex_count: 3 })
        );
    }

    #[test]
    fn frame_checks_name_the_first_offence() {
        let topo = Topology::new(3, vec![[0, 1, 2]]).unwrap();
        let ok = frame(vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], Some(vec![[0, 1, 2]]));
        assert_eq!(topo.check_frame(&ok), Ok(()));
        let short = frame(vec![[0.0; 3]; 2], None);
        assert!(matches!(topo.check_frame(&short), Err(FrameError::VertexCount { expected: 3, found: 2, .. })));
        let nan = frame(vec![[0.0; 3], [0.0, f64::NAN, 0.0], [0.0; 3]], None);
        assert!(matches!(topo.check_frame(&nan), Err(FrameError::NonFinite { vertex: 1, .. })));
        let changed = frame(ok.positions.clone(), Some(vec![[0, 2, 1]]));
        let err = topo.check_frame(&changed).unwrap_err();
        assert!(err.to_string().contains("face 0 is [0, 2, 1]"), "{err}");
    }
}
