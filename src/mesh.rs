//! Mesh connectivity and frames: the [`Topology`] shared by every frame of a sequence (faces and the
//! edge adjacency of triangles, built once), the [`Frame`] that sources produce, and the checks that
//! a frame fits the topology ([`Topology::check_frame`]).
//!
//! This module owns no I/O: readers live in [`crate::io`]. It does not resample or compute strain.

use std::collections::HashMap;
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
/// Two triangles are spatial neighbours when they share an edge (both endpoints). A non-manifold edge
/// (three or more faces) makes all of its faces pairwise neighbours. Triangles that repeat a vertex
/// (`[a, a, b]`) are kept: they are degenerate and get zero strain, but they still have neighbours.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Topology {
    vertex_count: usize,
    faces: Arc<Vec<[u32; 3]>>,
    /// CSR offsets into `neighbours`, length `faces.len() + 1`.
    offsets: Vec<u32>,
    /// Neighbour triangle indices, sorted ascending per triangle, without duplicates.
    neighbours: Vec<u32>,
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
        // Map each undirected edge to the triangles that carry it.
        let mut by_edge: HashMap<(u32, u32), Vec<u32>> = HashMap::with_capacity(faces.len() * 2);
        for (f, tri) in faces.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                if a == b {
                    continue;
                }
                let key = if a < b { (a, b) } else { (b, a) };
                let list = by_edge.entry(key).or_default();
                if list.last() != Some(&(f as u32)) {
                    list.push(f as u32);
                }
            }
        }
        let mut adjacency: Vec<Vec<u32>> = vec![Vec::new(); faces.len()];
        for list in by_edge.values() {
            for (x, &a) in list.iter().enumerate() {
                for &b in &list[x + 1..] {
                    adjacency[a as usize].push(b);
                    adjacency[b as usize].push(a);
                }
            }
        }
        let mut offsets = Vec::with_capacity(faces.len() + 1);
        let mut neighbours = Vec::new();
        offsets.push(0);
        for mut list in adjacency {
            list.sort_unstable();
            list.dedup();
            neighbours.extend_from_slice(&list);
            offsets.push(neighbours.len() as u32);
        }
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
