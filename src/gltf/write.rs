//! The labelled `.glb` that `segment --gltf-out` writes, and its reader (for the round-trip test and for
//! users who post-process it).
//!
//! Layout (plain glTF 2.0, no extension, so that Blender and every viewer open it): one root node
//! `strainmatch` whose children are one node per frame (`frame_00000`, ...), each with its own mesh of
//! non-indexed triangles (three corners per triangle, so that a triangle's label colours it flat) with
//! `POSITION` and `COLOR_0` (normalised `u8` RGBA, the labels' colours of [`crate::render`]). One
//! animation, `labels`, shows one frame node at a time by a STEP animation of the nodes' scale (1 while
//! the frame is current, 0 otherwise) at the frames' time stamps; without animation, frame 0 shows.
//!
//! Memory: the binary chunk is built in memory (frames × triangles × 3 × 16 bytes) because a GLB's JSON,
//! which comes first, holds every accessor's bounds.

use std::io::Write;

use serde_json::{Value, json};

use super::{Asset, GltfError};
use crate::math::Vec3;

/// Builds a labelled GLB frame by frame.
#[derive(Debug)]
pub struct LabelledGlb {
    faces: Vec<[u32; 3]>,
    times: Vec<f64>,
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
    /// (POSITION, COLOR_0) accessor per frame.
    frames: Vec<(usize, usize)>,
}

impl LabelledGlb {
    /// A writer for frames of the mesh `faces`.
    pub fn new(faces: &[[u32; 3]]) -> Self {
        Self {
            faces: faces.to_vec(),
            times: Vec::new(),
            bin: Vec::new(),
            views: Vec::new(),
            accessors: Vec::new(),
            frames: Vec::new(),
        }
    }

    /// Appends `bytes` as a buffer view; `vertex` data gets the ARRAY_BUFFER target (34962), which the
    /// Khronos validator asks of vertex attributes, while animation keys get none.
    fn view(&mut self, bytes: &[u8], vertex: bool) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let mut view = json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()});
        if vertex {
            view["target"] = json!(34962);
        }
        self.views.push(view);
        self.bin.extend_from_slice(bytes);
        self.views.len() - 1
    }

    fn accessor(&mut self, value: Value) -> usize {
        self.accessors.push(value);
        self.accessors.len() - 1
    }

    fn floats(&mut self, values: &[f32], ty: &str, width: usize, vertex: bool) -> usize {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes, vertex);
        let (mut min, mut max) = (vec![f32::INFINITY; width], vec![f32::NEG_INFINITY; width]);
        for chunk in values.chunks_exact(width) {
            for c in 0..width {
                min[c] = min[c].min(chunk[c]);
                max[c] = max[c].max(chunk[c]);
            }
        }
        self.accessor(json!({"bufferView": view, "componentType": 5126, "count": values.len() / width,
            "type": ty, "min": min, "max": max}))
    }

    /// Adds a frame at `time` seconds: welded `positions` of the mesh and one colour per triangle.
    ///
    /// # Panics
    /// If `colours` does not hold one colour per triangle or a face indexes past `positions` (a caller bug).
    pub fn push(&mut self, time: f64, positions: &[Vec3], colours: &[[u8; 3]]) {
        assert_eq!(colours.len(), self.faces.len(), "one colour per triangle");
        let mut corners = Vec::with_capacity(self.faces.len() * 9);
        let mut rgba = Vec::with_capacity(self.faces.len() * 12);
        for (f, c) in self.faces.iter().zip(colours) {
            for &v in f {
                corners.extend(positions[v as usize].iter().map(|&x| x as f32));
                rgba.extend_from_slice(&[c[0], c[1], c[2], 255]);
            }
        }
        let position = self.floats(&corners, "VEC3", 3, true);
        let view = self.view(&rgba, true);
        let colour = self.accessor(json!({"bufferView": view, "componentType": 5121, "normalized": true,
            "count": rgba.len() / 4, "type": "VEC4"}));
        self.frames.push((position, colour));
        self.times.push(time);
    }

    /// Writes the GLB.
    pub fn finish(mut self, out: &mut impl Write) -> std::io::Result<()> {
        let n = self.frames.len();
        let mut nodes = vec![json!({"name": "strainmatch", "children": (1..=n).collect::<Vec<_>>()})];
        let mut meshes = Vec::with_capacity(n);
        for (f, &(position, colour)) in self.frames.iter().enumerate() {
            meshes.push(json!({"primitives": [{"attributes": {"POSITION": position, "COLOR_0": colour}, "mode": 4}]}));
            let s = if f == 0 { 1.0 } else { 0.0 };
            nodes.push(json!({"name": format!("frame_{f:05}"), "mesh": f, "scale": [s, s, s]}));
        }
        let mut channels = Vec::new();
        let mut samplers = Vec::new();
        if n > 1 {
            let times = self.times.clone();
            for f in 0..n {
                // Keys: the first frame's time (hidden unless f = 0), f's time (shown), the next (hidden).
                let mut keys: Vec<(f32, f32)> = Vec::new();
                if f > 0 {
                    keys.push((times[0] as f32, 0.0));
                }
                keys.push((times[f] as f32, 1.0));
                if f + 1 < n {
                    keys.push((times[f + 1] as f32, 0.0));
                }
                let input: Vec<f32> = keys.iter().map(|k| k.0).collect();
                let output: Vec<f32> = keys.iter().flat_map(|k| [k.1; 3]).collect();
                let i = self.floats(&input, "SCALAR", 1, false);
                let o = self.floats(&output, "VEC3", 3, false);
                samplers.push(json!({"input": i, "output": o, "interpolation": "STEP"}));
                channels.push(json!({"sampler": f, "target": {"node": f + 1, "path": "scale"}}));
            }
        }
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let mut doc = json!({
            "asset": {"version": "2.0", "generator": concat!("strainmatch ", env!("CARGO_PKG_VERSION"))},
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": nodes,
            "meshes": meshes,
            "accessors": self.accessors,
            "bufferViews": self.views,
            "buffers": [{"byteLength": self.bin.len()}],
        });
        if !channels.is_empty() {
            doc["animations"] = json!([{"name": "labels", "channels": channels, "samplers": samplers}]);
        }
        let mut text = serde_json::to_vec(&doc).map_err(std::io::Error::other)?;
        while !text.len().is_multiple_of(4) {
            text.push(b' ');
        }
        let total = 12 + 8 + text.len() + 8 + self.bin.len();
        let total = u32::try_from(total).map_err(|_| std::io::Error::other("a GLB is limited to 4 GiB"))?;
        out.write_all(b"glTF")?;
        out.write_all(&2u32.to_le_bytes())?;
        out.write_all(&total.to_le_bytes())?;
        out.write_all(&(text.len() as u32).to_le_bytes())?;
        out.write_all(b"JSON")?;
        out.write_all(&text)?;
        out.write_all(&(self.bin.len() as u32).to_le_bytes())?;
        out.write_all(b"BIN\0")?;
        out.write_all(&self.bin)
    }
}

/// A frame read back from a labelled GLB.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelledFrame {
    /// Time stamp (the key at which the frame shows; 0 for a single frame).
    pub time: f64,
    /// Corners of every triangle.
    pub triangles: Vec<[Vec3; 3]>,
    /// Colour of every triangle.
    pub colours: Vec<[u8; 3]>,
}

/// Reads a GLB written by [`LabelledGlb`]: the frames in order, with their triangles and colours.
pub fn read_labelled(bytes: &[u8], origin: &str) -> Result<Vec<LabelledFrame>, GltfError> {
    let asset = Asset::from_bytes(bytes, None, origin)?;
    let doc = asset.document();
    let root = doc
        .nodes()
        .find(|n| n.name() == Some("strainmatch"))
        .ok_or_else(|| asset.error("nodes", "no node named `strainmatch`: not written by segment --gltf-out"))?;
    let mut shown_at = vec![0.0; doc.nodes().len()];
    if let Some(anim) = doc.animations().next() {
        for ch in anim.channels() {
            let s = ch.sampler();
            let times = asset.reals(&s.input(), 1, "animation input")?;
            let values = asset.reals(&s.output(), 3, "animation output")?;
            if let Some(k) = values.chunks_exact(3).position(|v| v[0] == 1.0) {
                shown_at[ch.target().node().index()] = times.get(k).copied().unwrap_or(0.0);
            }
        }
    }
    let mut frames = Vec::new();
    for node in root.children() {
        let el = format!("nodes[{}]", node.index());
        let mesh = node.mesh().ok_or_else(|| asset.error(el.clone(), "a frame node without mesh"))?;
        let prim = mesh.primitives().next().ok_or_else(|| asset.error(el.clone(), "a mesh without primitive"))?;
        let pos = prim.get(&gltf::mesh::Semantic::Positions).ok_or_else(|| asset.error(el.clone(), "no POSITION"))?;
        let col = prim.get(&gltf::mesh::Semantic::Colors(0)).ok_or_else(|| asset.error(el.clone(), "no COLOR_0"))?;
        let p = asset.reals(&pos, 3, "POSITION")?;
        let c = asset.reals(&col, 4, "COLOR_0")?;
        if !p.len().is_multiple_of(9) || c.len() / 4 != p.len() / 3 {
            return Err(asset.error(el, "POSITION and COLOR_0 do not make whole triangles"));
        }
        let triangles =
            p.chunks_exact(9).map(|t| [[t[0], t[1], t[2]], [t[3], t[4], t[5]], [t[6], t[7], t[8]]]).collect();
        let to_u8 = |x: f64| (x * 255.0).round().clamp(0.0, 255.0) as u8;
        let colours = c.chunks_exact(12).map(|t| [to_u8(t[0]), to_u8(t[1]), to_u8(t[2])]).collect();
        frames.push(LabelledFrame { time: shown_at[node.index()], triangles, colours });
    }
    Ok(frames)
}
