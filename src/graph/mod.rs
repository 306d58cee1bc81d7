//! Key-frame graphs (paper 4.3): the spatial segmentation of one key frame as a graph whose nodes are
//! connected regions of segmented (`Deformed`) or unsegmented (`Rigid`) triangles, and whose edges join
//! regions that share a mesh edge.
//!
//! This module owns the graph type and its construction from an `ST` mask; graph edit distance lives
//! in [`ged`]. The segmenter decides *which* frames are key frames and *which* triangles are segmented.

use petgraph::graph::{NodeIndex, UnGraph};
use serde::{Deserialize, Serialize};

use crate::mesh::Topology;

pub mod ged;

/// Whether a node is a region of segmented (ST = 1) or unsegmented (ST = 0) triangles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NodeKind {
    /// Triangles outside every spatio-temporal segment at this frame.
    Rigid,
    /// Triangles inside a spatio-temporal segment at this frame.
    Deformed,
}

/// One node of a key-frame graph: a connected region of triangles of one kind.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraphNode {
    /// Region kind.
    pub kind: NodeKind,
    /// Number of triangles in the region.
    pub triangles: u32,
    /// Region area over the mesh area at the key frame (0 when the mesh has no area).
    pub area_fraction: f64,
    /// Smallest triangle index of the region; nodes are ordered by it (canonical order).
    pub first_triangle: u32,
}

/// The graph of one key frame, nodes in canonical order (by smallest triangle index).
#[derive(Debug, Clone)]
pub struct KeyFrameGraph {
    /// The graph; node `i` is the `i`-th region in canonical order. Edges carry no data.
    pub graph: UnGraph<GraphNode, ()>,
}

impl PartialEq for KeyFrameGraph {
    fn eq(&self, other: &Self) -> bool {
        self.nodes().eq(other.nodes()) && self.edges() == other.edges()
    }
}

/// Serialised form: `{"nodes": [...], "edges": [[a, b], ...]}` with `a < b`, edges sorted.
#[derive(Serialize, Deserialize)]
struct GraphRepr {
    nodes: Vec<GraphNode>,
    edges: Vec<[u32; 2]>,
}

impl Serialize for KeyFrameGraph {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        GraphRepr { nodes: self.nodes().cloned().collect(), edges: self.edges() }.serialize(s)
    }
}

impl<'de> Deserialize<'de> for KeyFrameGraph {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let repr = GraphRepr::deserialize(d)?;
        let n = repr.nodes.len() as u32;
        if let Some(bad) = repr.edges.iter().find(|e| e[0] >= n || e[1] >= n || e[0] == e[1]) {
            return Err(serde::de::Error::custom(format!("edge {bad:?} is not between two distinct nodes of {n}")));
        }
        Ok(Self::from_parts(repr.nodes, &repr.edges))
    }
}

impl KeyFrameGraph {
    /// Builds a graph from nodes and edges (`[a, b]` node indices); duplicate edges are merged.
    pub fn from_parts(nodes: Vec<GraphNode>, edges: &[[u32; 2]]) -> Self {
        let mut graph = UnGraph::with_capacity(nodes.len(), edges.len());
        for n in nodes {
            graph.add_node(n);
        }
        let mut sorted: Vec<[u32; 2]> = edges.iter().map(|e| [e[0].min(e[1]), e[0].max(e[1])]).collect();
        sorted.sort_unstable();
        sorted.dedup();
        for e in sorted {
            graph.add_edge(NodeIndex::new(e[0] as usize), NodeIndex::new(e[1] as usize), ());
        }
        Self { graph }
    }

    /// A graph of the given node kinds and edges, with placeholder node attributes (one triangle each, no
    /// area, `first_triangle` = node index): for graphs made without a mesh (tests, benchmarks, synthetic
    /// skeletons). Graph edit distance looks only at kinds and edges.
    pub fn from_kinds(kinds: &[NodeKind], edges: &[[u32; 2]]) -> Self {
        let nodes = kinds
            .iter()
            .enumerate()
            .map(|(i, &kind)| GraphNode { kind, triangles: 1, area_fraction: 0.0, first_triangle: i as u32 })
            .collect();
        Self::from_parts(nodes, edges)
    }

    /// Builds the graph of one frame from its segmented mask (`st[t]` true = inside a segment) and the
    /// triangle areas at that frame. Regions are grown by edge adjacency; each region is a node.
    ///
    /// `region` is scratch space (resized to the triangle count) so that callers can avoid allocating.
    pub fn from_mask(topology: &Topology, st: &[bool], areas: &[f64], region: &mut Vec<u32>) -> Self {
        let n = topology.triangle_count();
        debug_assert_eq!(st.len(), n);
        region.clear();
        region.resize(n, u32::MAX);
        let total_area: f64 = areas.iter().sum();
        let mut nodes = Vec::new();
        let mut stack = Vec::new();
        for seed in 0..n {
            if region[seed] != u32::MAX {
                continue;
            }
            let id = nodes.len() as u32;
            let kind = st[seed];
            region[seed] = id;
            stack.push(seed as u32);
            let (mut count, mut area) = (0u32, 0.0f64);
            while let Some(t) = stack.pop() {
                count += 1;
                area += areas.get(t as usize).copied().unwrap_or(0.0);
                for &u in topology.neighbours(t as usize) {
                    if region[u as usize] == u32::MAX && st[u as usize] == kind {
                        region[u as usize] = id;
                        stack.push(u);
                    }
                }
            }
            nodes.push(GraphNode {
                kind: if kind { NodeKind::Deformed } else { NodeKind::Rigid },
                triangles: count,
                area_fraction: if total_area > 0.0 { area / total_area } else { 0.0 },
                first_triangle: seed as u32,
            });
        }
        let mut edges = Vec::new();
        for t in 0..n {
            let a = region[t];
            for &u in topology.neighbours(t) {
                let b = region[u as usize];
                if a < b {
                    edges.push([a, b]);
                }
            }
        }
        Self::from_parts(nodes, &edges)
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.graph.node_count()
    }

    /// Number of edges.
    pub fn edge_count(&self) -> usize {
        self.graph.edge_count()
    }

    /// Nodes in canonical order.
    pub fn nodes(&self) -> impl Iterator<Item = &GraphNode> + '_ {
        self.graph.node_indices().map(move |i| &self.graph[i])
    }

    /// Node kinds in canonical order.
    pub fn kinds(&self) -> Vec<NodeKind> {
        self.nodes().map(|n| n.kind).collect()
    }

    /// Edges as sorted `[a, b]` pairs with `a < b`.
    pub fn edges(&self) -> Vec<[u32; 2]> {
        let mut e: Vec<[u32; 2]> = self
            .graph
            .edge_indices()
            .map(|e| {
                let (a, b) = self.graph.edge_endpoints(e).expect("edge index from this graph");
                let (a, b) = (a.index() as u32, b.index() as u32);
                [a.min(b), a.max(b)]
            })
            .collect();
        e.sort_unstable();
        e
    }

    /// The graph in Graphviz DOT, deformed nodes red and rigid ones blue (as in the paper's figures).
    pub fn to_dot(&self, name: &str) -> String {
        let mut s = format!("graph \"{}\" {{\n  node [style=filled, fontcolor=white];\n", name.replace('"', "'"));
        for (i, n) in self.nodes().enumerate() {
            let colour = match n.kind {
                NodeKind::Deformed => "#c0392b",
                NodeKind::Rigid => "#2c6fbb",
            };
            s.push_str(&format!(
                "  n{i} [label=\"{}\\n{} tris\\n{:.1}%\", fillcolor=\"{colour}\"];\n",
                match n.kind {
                    NodeKind::Deformed => "deformed",
                    NodeKind::Rigid => "rigid",
                },
                n.triangles,
                100.0 * n.area_fraction
            ));
        }
        for [a, b] in self.edges() {
            s.push_str(&format!("  n{a} -- n{b};\n"));
        }
        s.push_str("}\n");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A strip of 6 triangles: 0-1-2-3-4-5 each adjacent to the next.
    fn strip() -> Topology {
        let mut faces = Vec::new();
        for i in 0..6u32 {
            faces.push([i, i + 1, i + 2]);
        }
        Topology::new(8, faces).unwrap()
    }

    #[test]
    fn rigid_deformed_rigid_strip() {
        let topo = strip();
        let st = [false, false, true, true, false, false];
        let g = KeyFrameGraph::from_mask(&topo, &st, &[1.0; 6], &mut Vec::new());
        assert_eq!(g.kinds(), vec![NodeKind::Rigid, NodeKind::Deformed, NodeKind::Rigid]);
        assert_eq!(g.edges(), vec![[0, 1], [1, 2]]);
        let tris: Vec<u32> = g.nodes().map(|n| n.triangles).collect();
        assert_eq!(tris, vec![2, 2, 2]);
        assert!((g.nodes().map(|n| n.area_fraction).sum::<f64>() - 1.0).abs() < 1e-12);
        let json = serde_json::to_string(&g).unwrap();
        let back: KeyFrameGraph = serde_json::from_str(&json).unwrap();
        assert_eq!(back, g);
        assert!(g.to_dot("k").contains("n1 -- n2"));
    }
}
