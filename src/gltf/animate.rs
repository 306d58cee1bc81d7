//! Evaluation of a glTF scene: node hierarchy and global transforms, animation samplers (LINEAR, STEP,
//! CUBICSPLINE; quaternion slerp for rotations), morph-target weights and linear blend skinning with up to
//! 8 influences (`JOINTS_0/1`, `WEIGHTS_0/1`), all primitives of all mesh nodes of the scene merged into
//! one welded triangle mesh.
//!
//! Welding: the vertices of the primitives that share a space (one skin, or one unskinned node) and whose
//! bind-pose positions are bitwise equal as `f32` (−0 taken as +0) become one vertex; exporters duplicate
//! vertices along UV and normal seams by copying their position, so this reconnects the surface without a
//! tolerance that could merge distinct vertices. The first duplicate's skinning is used for the welded
//! vertex; [`Scene::weld_map`] keeps the raw-to-welded mapping. Triangles whose corners weld together are
//! dropped (counted in [`Scene::dropped_triangles`]).
//!
//! It does not read files (see [`super::Asset`]) or number frames.

use std::collections::HashMap;
use std::sync::Arc;

use gltf::animation::Property;
use gltf::mesh::{Mode, Semantic};
use nalgebra::{Matrix4, Quaternion, Translation3, UnitQuaternion, Vector3, Vector4};

use super::{Asset, GltfError, animation_name};
use crate::math::Vec3;

/// Translation, rotation, scale: a node's local transform `T · R · S`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trs {
    /// Translation.
    pub translation: Vector3<f64>,
    /// Rotation.
    pub rotation: UnitQuaternion<f64>,
    /// Scale.
    pub scale: Vector3<f64>,
}

impl Default for Trs {
    fn default() -> Self {
        Self { translation: Vector3::zeros(), rotation: UnitQuaternion::identity(), scale: Vector3::repeat(1.0) }
    }
}

impl Trs {
    /// `T · R · S` as a matrix.
    pub fn matrix(&self) -> Matrix4<f64> {
        Translation3::from(self.translation).to_homogeneous()
            * self.rotation.to_homogeneous()
            * Matrix4::new_nonuniform_scaling(&self.scale)
    }
}

/// A node's local transform as the file gives it: a matrix (never animated) or TRS.
#[derive(Debug, Clone, PartialEq)]
pub enum Local {
    /// A `matrix` node.
    Matrix(Matrix4<f64>),
    /// A TRS node.
    Trs(Trs),
}

impl Local {
    /// The transform as a matrix.
    pub fn matrix(&self) -> Matrix4<f64> {
        match self {
            Local::Matrix(m) => *m,
            Local::Trs(t) => t.matrix(),
        }
    }
}

/// The animated state of every node: local transforms and morph weights.
#[derive(Debug, Clone, PartialEq)]
pub struct Pose {
    /// Local transform per node.
    pub locals: Vec<Local>,
    /// Morph-target weights per node (empty for nodes without targets).
    pub weights: Vec<Vec<f64>>,
}

#[derive(Debug, Clone)]
struct SkinData {
    joints: Vec<usize>,
    inverse_bind: Vec<Matrix4<f64>>,
}

/// One primitive of one mesh node.
#[derive(Debug, Clone)]
struct Part {
    node: usize,
    skin: Option<usize>,
    base: Vec<Vector3<f64>>,
    /// Position deltas per morph target (empty vectors for targets without POSITION).
    targets: Vec<Vec<Vector3<f64>>>,
    /// Influences per vertex: `influences_per_vertex` (joint slot, weight) pairs, weights summing to 1.
    influences: Vec<(u32, f64)>,
    influences_per_vertex: usize,
    /// (vertex of this part, welded vertex) for the vertices that represent a welded vertex.
    representatives: Vec<(u32, u32)>,
}

/// The scene's meshes merged into one welded triangle mesh, with the node hierarchy and skins that move it.
#[derive(Debug, Clone)]
pub struct Scene {
    names: Vec<String>,
    parents: Vec<Option<usize>>,
    /// Nodes with every parent before its children.
    order: Vec<usize>,
    rest: Pose,
    skins: Vec<SkinData>,
    parts: Vec<Part>,
    faces: Arc<Vec<[u32; 3]>>,
    weld: Vec<u32>,
    vertex_count: usize,
    dropped_triangles: usize,
}

fn trs_of(t: gltf::scene::Transform) -> Local {
    match t {
        gltf::scene::Transform::Matrix { matrix } => {
            let cols: Vec<f64> = matrix.iter().flatten().map(|&x| f64::from(x)).collect();
            Local::Matrix(Matrix4::from_column_slice(&cols))
        }
        gltf::scene::Transform::Decomposed { translation: t, rotation: r, scale: s } => {
            let q = Quaternion::new(f64::from(r[3]), f64::from(r[0]), f64::from(r[1]), f64::from(r[2]));
            Local::Trs(Trs {
                translation: Vector3::new(f64::from(t[0]), f64::from(t[1]), f64::from(t[2])),
                rotation: UnitQuaternion::from_quaternion(q),
                scale: Vector3::new(f64::from(s[0]), f64::from(s[1]), f64::from(s[2])),
            })
        }
    }
}

fn position_key(space: usize, p: &Vector3<f64>) -> (usize, [u32; 3]) {
    // Positions come from f32 accessors; +0.0 normalises -0.0.
    let bits = |x: f64| ((x as f32) + 0.0).to_bits();
    (space, [bits(p.x), bits(p.y), bits(p.z)])
}

impl Scene {
    /// The scene of `asset` (its default scene, else scene 0, else every root node) with every mesh node's
    /// triangle primitives merged and welded. Point and line primitives are skipped (logged).
    pub fn from_asset(asset: &Asset) -> Result<Self, GltfError> {
        let doc = asset.document();
        let n = doc.nodes().len();
        let mut parents = vec![None; n];
        for node in doc.nodes() {
            for child in node.children() {
                if let Some(p) = parents[child.index()] {
                    return Err(asset.error(
                        format!("nodes[{}]", child.index()),
                        format!("is a child of both nodes[{p}] and nodes[{}]; a node has one parent", node.index()),
                    ));
                }
                parents[child.index()] = Some(node.index());
            }
        }
        // Parents before children; a node never reached from a root lies on a cycle.
        let mut order = Vec::with_capacity(n);
        let mut stack: Vec<usize> = (0..n).rev().filter(|&i| parents[i].is_none()).collect();
        while let Some(i) = stack.pop() {
            order.push(i);
            stack.extend(doc.nodes().nth(i).into_iter().flat_map(|nd| nd.children().map(|c| c.index())));
        }
        if order.len() != n {
            let mut seen = vec![false; n];
            order.iter().for_each(|&i| seen[i] = true);
            let bad = seen.iter().position(|s| !s).unwrap_or(0);
            return Err(asset.error(format!("nodes[{bad}]"), "lies on a cycle of the node hierarchy"));
        }
        let names =
            doc.nodes().map(|nd| nd.name().map_or_else(|| format!("node{}", nd.index()), str::to_owned)).collect();
        let mut rest =
            Pose { locals: doc.nodes().map(|nd| trs_of(nd.transform())).collect(), weights: vec![Vec::new(); n] };

        let mut skins = Vec::new();
        for skin in doc.skins() {
            let joints: Vec<usize> = skin.joints().map(|j| j.index()).collect();
            let inverse_bind = match skin.inverse_bind_matrices() {
                Some(acc) => {
                    let what = format!("skins[{}].inverseBindMatrices", skin.index());
                    let m = asset.reals(&acc, 16, &what)?;
                    if m.len() / 16 < joints.len() {
                        return Err(asset.error(what, format!("{} matrices for {} joints", m.len() / 16, joints.len())));
                    }
                    m.chunks_exact(16).take(joints.len()).map(Matrix4::from_column_slice).collect()
                }
                None => vec![Matrix4::identity(); joints.len()],
            };
            skins.push(SkinData { joints, inverse_bind });
        }

        // The mesh nodes of the scene, in hierarchy order.
        let roots: Vec<usize> = match doc.default_scene().or_else(|| doc.scenes().next()) {
            Some(scene) => scene.nodes().map(|nd| nd.index()).collect(),
            None => (0..n).filter(|&i| parents[i].is_none()).collect(),
        };
        let mut in_scene = vec![false; n];
        let mut stack = roots;
        while let Some(i) = stack.pop() {
            if !in_scene[i] {
                in_scene[i] = true;
                stack.extend(doc.nodes().nth(i).into_iter().flat_map(|nd| nd.children().map(|c| c.index())));
            }
        }

        let mut parts = Vec::new();
        let mut raw_faces: Vec<[usize; 3]> = Vec::new();
        let mut raw_offset = 0usize;
        let mut raw_keys = Vec::new();
        let mut raw_owner: Vec<(usize, u32)> = Vec::new();
        for &i in order.iter().filter(|&&i| in_scene[i]) {
            let node = doc.nodes().nth(i).expect("index in range");
            let Some(mesh) = node.mesh() else { continue };
            let targets_count = mesh.primitives().map(|p| p.morph_targets().len()).max().unwrap_or(0);
            if targets_count > 0 {
                let defaults = node.weights().or(mesh.weights()).map(|w| w.iter().map(|&x| f64::from(x)).collect());
                let mut w: Vec<f64> = defaults.unwrap_or_default();
                w.resize(targets_count, 0.0);
                rest.weights[i] = w;
            }
            for prim in mesh.primitives() {
                let el = format!("meshes[{}].primitives[{}]", mesh.index(), prim.index());
                let corners_of = |count: usize| -> Result<Vec<usize>, GltfError> {
                    match prim.indices() {
                        Some(acc) => {
                            let idx = asset.uints(&acc, 1, &format!("{el}.indices"))?;
                            if let Some(&bad) = idx.iter().find(|&&x| x as usize >= count) {
                                return Err(asset.error(
                                    format!("{el}.indices"),
                                    format!("index {bad} is out of range: the primitive has {count} vertices"),
                                ));
                            }
                            Ok(idx.into_iter().map(|x| x as usize).collect())
                        }
                        None => Ok((0..count).collect()),
                    }
                };
                let tris: fn(&[usize]) -> Vec<[usize; 3]> = match prim.mode() {
                    Mode::Triangles => |c| c.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
                    Mode::TriangleStrip => |c| {
                        (2..c.len())
                            .map(|k| if k % 2 == 0 { [c[k - 2], c[k - 1], c[k]] } else { [c[k - 1], c[k - 2], c[k]] })
                            .collect()
                    },
                    Mode::TriangleFan => |c| (2..c.len()).map(|k| [c[0], c[k - 1], c[k]]).collect(),
                    other => {
                        tracing::warn!(file = asset.origin(), element = %el, mode = ?other, "not triangles: skipped");
                        continue;
                    }
                };
                let pos_acc = prim
                    .get(&Semantic::Positions)
                    .ok_or_else(|| asset.error(el.clone(), "has no POSITION attribute"))?;
                let base: Vec<Vector3<f64>> = asset
                    .reals(&pos_acc, 3, &format!("{el}.attributes.POSITION"))?
                    .chunks_exact(3)
                    .map(|p| Vector3::new(p[0], p[1], p[2]))
                    .collect();
                let count = base.len();
                let mut targets = Vec::new();
                for (k, target) in prim.morph_targets().enumerate() {
                    let deltas = match target.positions() {
                        Some(acc) => {
                            let what = format!("{el}.targets[{k}].POSITION");
                            let d: Vec<Vector3<f64>> = asset
                                .reals(&acc, 3, &what)?
                                .chunks_exact(3)
                                .map(|p| Vector3::new(p[0], p[1], p[2]))
                                .collect();
                            if d.len() != count {
                                return Err(asset.error(what, format!("{} deltas for {count} vertices", d.len())));
                            }
                            d
                        }
                        None => Vec::new(),
                    };
                    targets.push(deltas);
                }
                let (influences, per_vertex) = match node.skin() {
                    Some(skin) => skin_influences(asset, &prim, &el, count, skins[skin.index()].joints.len())?,
                    None => (Vec::new(), 0),
                };
                let space = node.skin().map_or(usize::MAX - i, |s| s.index());
                let part_index = parts.len();
                for (v, p) in base.iter().enumerate() {
                    raw_keys.push(position_key(space, p));
                    raw_owner.push((part_index, v as u32));
                }
                for t in tris(&corners_of(count)?) {
                    raw_faces.push([t[0] + raw_offset, t[1] + raw_offset, t[2] + raw_offset]);
                }
                raw_offset += count;
                parts.push(Part {
                    node: i,
                    skin: node.skin().map(|s| s.index()),
                    base,
                    targets,
                    influences,
                    influences_per_vertex: per_vertex,
                    representatives: Vec::new(),
                });
            }
        }
        if raw_faces.is_empty() {
            return Err(asset.error("", "the scene has no triangles (no mesh node with a triangle primitive)"));
        }

        let mut welded_of: HashMap<(usize, [u32; 3]), u32> = HashMap::with_capacity(raw_keys.len());
        let mut weld = Vec::with_capacity(raw_keys.len());
        for (r, key) in raw_keys.iter().enumerate() {
            let next = welded_of.len() as u32;
            let w = *welded_of.entry(*key).or_insert(next);
            if w == next {
                let (part, v) = raw_owner[r];
                parts[part].representatives.push((v, w));
            }
            weld.push(w);
        }
        let vertex_count = welded_of.len();
        let mut faces = Vec::with_capacity(raw_faces.len());
        let mut dropped = 0;
        for t in raw_faces {
            let f = [weld[t[0]], weld[t[1]], weld[t[2]]];
            if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] {
                dropped += 1;
            } else {
                faces.push(f);
            }
        }
        if dropped > 0 {
            tracing::warn!(file = asset.origin(), dropped, "triangles whose corners weld together were dropped");
        }
        if faces.is_empty() {
            return Err(asset.error("", "every triangle is degenerate once duplicate vertices are welded"));
        }
        Ok(Self {
            names,
            parents,
            order,
            rest,
            skins,
            parts,
            faces: Arc::new(faces),
            weld,
            vertex_count,
            dropped_triangles: dropped,
        })
    }

    /// Welded vertex count.
    pub fn vertex_count(&self) -> usize {
        self.vertex_count
    }

    /// Triangles on welded vertices.
    pub fn faces(&self) -> &Arc<Vec<[u32; 3]>> {
        &self.faces
    }

    /// Welded vertex of every raw vertex (primitives in order of nodes in the hierarchy, then of primitives).
    pub fn weld_map(&self) -> &[u32] {
        &self.weld
    }

    /// Triangles dropped because two of their corners welded into one vertex.
    pub fn dropped_triangles(&self) -> usize {
        self.dropped_triangles
    }

    /// Node names (`node<i>` when unnamed).
    pub fn node_names(&self) -> &[String] {
        &self.names
    }

    /// Parent of every node.
    pub fn parents(&self) -> &[Option<usize>] {
        &self.parents
    }

    /// Nodes with parents before children.
    pub fn hierarchy_order(&self) -> &[usize] {
        &self.order
    }

    /// The pose the file gives when nothing is animated.
    pub fn rest_pose(&self) -> &Pose {
        &self.rest
    }

    /// The joints (node indices) of every skin.
    pub fn skin_joints(&self) -> impl Iterator<Item = &[usize]> {
        self.skins.iter().map(|s| s.joints.as_slice())
    }

    /// Global transform of every node in `pose`.
    pub fn globals(&self, pose: &Pose) -> Vec<Matrix4<f64>> {
        let mut g = vec![Matrix4::identity(); self.names.len()];
        for &i in &self.order {
            let local = pose.locals[i].matrix();
            g[i] = match self.parents[i] {
                Some(p) => g[p] * local,
                None => local,
            };
        }
        g
    }

    /// The welded vertex positions in `pose`: morph targets, then skinning (a skinned primitive ignores its
    /// node's own transform, as the specification says) or the node's global transform.
    pub fn deform(&self, pose: &Pose, out: &mut Vec<Vec3>) {
        let globals = self.globals(pose);
        let joint_matrices: Vec<Vec<Matrix4<f64>>> = self
            .skins
            .iter()
            .map(|s| s.joints.iter().zip(&s.inverse_bind).map(|(&j, ibm)| globals[j] * ibm).collect())
            .collect();
        out.clear();
        out.resize(self.vertex_count, [0.0; 3]);
        for part in &self.parts {
            let weights = &pose.weights[part.node];
            for &(v, w) in &part.representatives {
                let v = v as usize;
                let mut p = part.base[v];
                for (k, deltas) in part.targets.iter().enumerate() {
                    if let (Some(&wk), Some(d)) = (weights.get(k), deltas.get(v))
                        && wk != 0.0
                    {
                        p += d * wk;
                    }
                }
                let h = Vector4::new(p.x, p.y, p.z, 1.0);
                let q = match part.skin {
                    Some(s) => {
                        let k = part.influences_per_vertex;
                        let mut acc = Vector4::zeros();
                        for &(slot, weight) in &part.influences[v * k..(v + 1) * k] {
                            if weight != 0.0 {
                                acc += joint_matrices[s][slot as usize] * h * weight;
                            }
                        }
                        acc
                    }
                    None => globals[part.node] * h,
                };
                out[w as usize] = [q.x, q.y, q.z];
            }
        }
    }
}

/// Influences of a skinned primitive: `JOINTS_0`/`WEIGHTS_0` (and `_1` for 8), weights normalised.
fn skin_influences(
    asset: &Asset,
    prim: &gltf::Primitive,
    el: &str,
    count: usize,
    joint_count: usize,
) -> Result<(Vec<(u32, f64)>, usize), GltfError> {
    let mut sets = Vec::new();
    for set in 0..2u32 {
        match (prim.get(&Semantic::Joints(set)), prim.get(&Semantic::Weights(set))) {
            (Some(j), Some(w)) => {
                let joints = asset.uints(&j, 4, &format!("{el}.attributes.JOINTS_{set}"))?;
                let weights = asset.reals(&w, 4, &format!("{el}.attributes.WEIGHTS_{set}"))?;
                if joints.len() != 4 * count || weights.len() != 4 * count {
                    return Err(asset.error(
                        format!("{el}.attributes.JOINTS_{set}"),
                        format!(
                            "JOINTS/WEIGHTS hold {} and {} elements for {count} vertices",
                            joints.len() / 4,
                            weights.len() / 4
                        ),
                    ));
                }
                sets.push((joints, weights));
            }
            (None, None) => break,
            (Some(_), None) => {
                return Err(asset.error(
                    el,
                    format!("a skin without weights: JOINTS_{set} but no WEIGHTS_{set} on a skinned node's mesh"),
                ));
            }
            (None, Some(_)) => return Err(asset.error(el, format!("WEIGHTS_{set} without JOINTS_{set}"))),
        }
    }
    if sets.is_empty() {
        return Err(
            asset.error(el, "a skin without weights: the node has a skin but the primitive has no JOINTS_0/WEIGHTS_0")
        );
    }
    let k = 4 * sets.len();
    let mut out = Vec::with_capacity(k * count);
    for v in 0..count {
        let start = out.len();
        for (joints, weights) in &sets {
            for c in 0..4 {
                let (j, w) = (joints[4 * v + c], weights[4 * v + c]);
                if w < 0.0 {
                    return Err(
                        asset.error(format!("{el}.attributes.WEIGHTS"), format!("vertex {v} has negative weight {w}"))
                    );
                }
                if w > 0.0 && j as usize >= joint_count {
                    return Err(asset.error(
                        format!("{el}.attributes.JOINTS"),
                        format!("vertex {v} uses joint {j}, but the skin has {joint_count} joints"),
                    ));
                }
                out.push((if w > 0.0 { j } else { 0 }, w));
            }
        }
        let sum: f64 = out[start..].iter().map(|x| x.1).sum();
        if sum <= 0.0 {
            return Err(
                asset.error(format!("{el}.attributes.WEIGHTS_0"), format!("vertex {v} has no weight (all zero)"))
            );
        }
        out[start..].iter_mut().for_each(|x| x.1 /= sum);
    }
    Ok((out, k))
}

/// How a sampler interpolates between keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolation {
    /// Linear (slerp for rotations).
    Linear,
    /// The previous key's value.
    Step,
    /// Cubic Hermite spline with in- and out-tangents per key.
    CubicSpline,
}

#[derive(Debug, Clone)]
struct Channel {
    node: usize,
    property: Property,
    interpolation: Interpolation,
    times: Vec<f64>,
    values: Vec<f64>,
    width: usize,
}

/// One animation, ready to sample.
#[derive(Debug, Clone)]
pub struct Clip {
    /// The animation's name.
    pub name: String,
    /// First key time over all channels, seconds.
    pub start: f64,
    /// Last key time over all channels, seconds.
    pub end: f64,
    channels: Vec<Channel>,
}

/// Samples keyframes at time `t` into `out` (`width` values): clamped to the first and last key outside
/// them; `rotation` renormalises the quaternion (x, y, z, w) and slerps for LINEAR.
pub fn sample(
    interpolation: Interpolation,
    times: &[f64],
    values: &[f64],
    width: usize,
    t: f64,
    rotation: bool,
    out: &mut [f64],
) {
    let cubic = interpolation == Interpolation::CubicSpline;
    let value = |k: usize| -> &[f64] {
        let at = if cubic { (3 * k + 1) * width } else { k * width };
        &values[at..at + width]
    };
    let n = times.len();
    let k = times.partition_point(|&x| x <= t);
    if k == 0 || k == n || interpolation == Interpolation::Step {
        let key = k.saturating_sub(1).min(n - 1);
        out.copy_from_slice(value(if k == 0 { 0 } else { key }));
    } else {
        let (k0, k1) = (k - 1, k);
        let dt = times[k1] - times[k0];
        let u = (t - times[k0]) / dt;
        match interpolation {
            Interpolation::Linear if rotation => {
                let q = |s: &[f64]| UnitQuaternion::from_quaternion(Quaternion::new(s[3], s[0], s[1], s[2]));
                let (a, b) = (q(value(k0)), q(value(k1)));
                // Shortest path: q and -q are the same rotation.
                let b = if a.coords.dot(&b.coords) < 0.0 { UnitQuaternion::new_unchecked(-b.into_inner()) } else { b };
                let r = a.try_slerp(&b, u, 1e-12).unwrap_or(a);
                out.copy_from_slice(&[r.i, r.j, r.k, r.w]);
            }
            Interpolation::Linear => {
                for ((o, a), b) in out.iter_mut().zip(value(k0)).zip(value(k1)) {
                    *o = a + (b - a) * u;
                }
            }
            Interpolation::CubicSpline => {
                let (u2, u3) = (u * u, u * u * u);
                let (h00, h10, h01, h11) =
                    (2.0 * u3 - 3.0 * u2 + 1.0, u3 - 2.0 * u2 + u, -2.0 * u3 + 3.0 * u2, u3 - u2);
                let out_tangent = &values[(3 * k0 + 2) * width..(3 * k0 + 3) * width];
                let in_tangent = &values[(3 * k1) * width..(3 * k1 + 1) * width];
                for c in 0..width {
                    out[c] =
                        h00 * value(k0)[c] + h10 * dt * out_tangent[c] + h01 * value(k1)[c] + h11 * dt * in_tangent[c];
                }
            }
            Interpolation::Step => unreachable!("handled above"),
        }
    }
    if rotation {
        let norm = out.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm > 0.0 {
            out.iter_mut().for_each(|x| *x /= norm);
        }
    }
}

impl Clip {
    /// Animation `index` of `asset`, checked against `scene` (targets exist, key counts match).
    pub fn from_asset(asset: &Asset, scene: &Scene, index: usize) -> Result<Self, GltfError> {
        let anim = asset
            .document()
            .animations()
            .nth(index)
            .ok_or_else(|| asset.error(format!("animations[{index}]"), "does not exist"))?;
        let mut channels = Vec::new();
        let (mut start, mut end) = (f64::INFINITY, f64::NEG_INFINITY);
        for channel in anim.channels() {
            let el = format!("animations[{index}].channels[{}]", channel.index());
            let sampler = channel.sampler();
            let sel = format!("animations[{index}].samplers[{}]", sampler.index());
            let node = channel.target().node().index();
            let property = channel.target().property();
            let width = match property {
                Property::Translation | Property::Scale => 3,
                Property::Rotation => 4,
                Property::MorphTargetWeights => {
                    let w = scene.rest.weights[node].len();
                    if w == 0 {
                        return Err(asset.error(
                            el,
                            format!("animates the weights of nodes[{node}], which has no morph targets in the scene"),
                        ));
                    }
                    w
                }
            };
            if matches!(property, Property::Translation | Property::Rotation | Property::Scale)
                && matches!(scene.rest.locals[node], Local::Matrix(_))
            {
                return Err(
                    asset.error(el, format!("animates nodes[{node}], which has a matrix; animated nodes must use TRS"))
                );
            }
            let interpolation = match sampler.interpolation() {
                gltf::animation::Interpolation::Linear => Interpolation::Linear,
                gltf::animation::Interpolation::Step => Interpolation::Step,
                gltf::animation::Interpolation::CubicSpline => Interpolation::CubicSpline,
            };
            let times = asset.reals(&sampler.input(), 1, &format!("{sel}.input"))?;
            if times.is_empty() {
                return Err(asset.error(format!("{sel}.input"), "has no keys"));
            }
            if let Some(k) = times.windows(2).position(|w| w[1] <= w[0]) {
                return Err(asset.error(
                    format!("{sel}.input"),
                    format!("key times must increase strictly: key {} ({}) after {}", k + 1, times[k + 1], times[k]),
                ));
            }
            let out_acc = sampler.output();
            let component_width = if property == Property::MorphTargetWeights { 1 } else { width };
            let values = asset.reals(&out_acc, component_width, &format!("{sel}.output"))?;
            let per_key = if interpolation == Interpolation::CubicSpline { 3 * width } else { width };
            if values.len() != times.len() * per_key {
                return Err(asset.error(
                    el,
                    format!(
                        "{} keys need {} output values ({:?}, {width} per key), the output accessor has {}",
                        times.len(),
                        times.len() * per_key,
                        interpolation,
                        values.len()
                    ),
                ));
            }
            start = start.min(times[0]);
            end = end.max(times[times.len() - 1]);
            channels.push(Channel { node, property, interpolation, times, values, width });
        }
        if channels.is_empty() {
            return Err(asset.error(format!("animations[{index}]"), "has no channels"));
        }
        Ok(Self { name: animation_name(&anim), start, end, channels })
    }

    /// Duration in seconds (last key minus first key).
    pub fn duration(&self) -> f64 {
        self.end - self.start
    }

    /// Sets the animated properties of `pose` at time `t` (seconds, on the file's clock).
    pub fn apply(&self, t: f64, pose: &mut Pose) {
        let mut buf = [0.0; 4];
        for c in &self.channels {
            match c.property {
                Property::MorphTargetWeights => {
                    let w = &mut pose.weights[c.node];
                    sample(c.interpolation, &c.times, &c.values, c.width, t, false, w);
                }
                prop => {
                    let out = &mut buf[..c.width];
                    sample(c.interpolation, &c.times, &c.values, c.width, t, prop == Property::Rotation, out);
                    let Local::Trs(trs) = &mut pose.locals[c.node] else { continue };
                    match prop {
                        Property::Translation => trs.translation = Vector3::new(out[0], out[1], out[2]),
                        Property::Scale => trs.scale = Vector3::new(out[0], out[1], out[2]),
                        _ => {
                            let q = Quaternion::new(out[3], out[0], out[1], out[2]);
                            trs.rotation = UnitQuaternion::new_unchecked(q);
                        }
                    }
                }
            }
        }
    }
}

/// A glTF scene driven by one of its animations: a deforming welded triangle mesh sampled in time.
#[derive(Debug, Clone)]
pub struct Character {
    /// The merged, welded meshes.
    pub scene: Scene,
    /// The animation.
    pub clip: Clip,
    origin: String,
}

impl Character {
    /// Opens `path` (`FILE.gltf`, `FILE.glb`, optionally `#ANIMATION`); `animation` names the animation
    /// when the path does not (the path wins). Without either, the file's only animation is used.
    pub fn open(path: &std::path::Path, animation: Option<&str>) -> Result<Self, GltfError> {
        let (file, from_path) = super::split_animation(path);
        let asset = Asset::open(&file)?;
        Self::from_asset(&asset, from_path.as_deref().or(animation))
    }

    /// The character of `asset` with animation `name` (see [`Character::open`]).
    pub fn from_asset(asset: &Asset, name: Option<&str>) -> Result<Self, GltfError> {
        let names = asset.animation_names();
        let index = match name {
            Some(n) => names.iter().position(|a| a == n).ok_or_else(|| {
                asset.error("animations", format!("no animation named {n:?}; the file has: {}", list_or_none(&names)))
            })?,
            None if names.len() == 1 => 0,
            None => {
                return Err(asset.error(
                    "animations",
                    format!(
                        "{}; name one as FILE#ANIMATION or with --animation",
                        if names.is_empty() {
                            "the file has no animation".to_owned()
                        } else {
                            format!("several animations: {}", names.join(", "))
                        }
                    ),
                ));
            }
        };
        let scene = Scene::from_asset(asset)?;
        let clip = Clip::from_asset(asset, &scene, index)?;
        Ok(Self { scene, clip, origin: asset.origin().to_owned() })
    }

    /// The file name and animation, for frame origins.
    pub fn origin(&self) -> String {
        format!("{}#{}", self.origin, self.clip.name)
    }

    /// Frames when sampling at `fps` from the first key to the last, both included.
    pub fn frame_count(&self, fps: f64) -> u64 {
        (self.clip.duration() * fps + 1e-9).floor() as u64 + 1
    }

    /// The pose at `t` seconds after the animation's first key.
    pub fn pose_at(&self, t: f64) -> Pose {
        let mut pose = self.scene.rest.clone();
        self.clip.apply(self.clip.start + t, &mut pose);
        pose
    }

    /// Welded positions at `t` seconds after the animation's first key.
    pub fn positions_at(&self, t: f64, out: &mut Vec<Vec3>) {
        self.scene.deform(&self.pose_at(t), out);
    }
}

fn list_or_none(names: &[String]) -> String {
    if names.is_empty() { "no animation".into() } else { names.join(", ") }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_linear_cubic_scalar() {
        let times = [0.0, 1.0, 3.0];
        let values = [0.0, 10.0, 30.0];
        let mut o = [0.0];
        sample(Interpolation::Linear, &times, &values, 1, 0.5, false, &mut o);
        assert!((o[0] - 5.0).abs() < 1e-12);
        sample(Interpolation::Linear, &times, &values, 1, -1.0, false, &mut o);
        assert_eq!(o[0], 0.0);
        sample(Interpolation::Linear, &times, &values, 1, 9.0, false, &mut o);
        assert_eq!(o[0], 30.0);
        sample(Interpolation::Step, &times, &values, 1, 2.9, false, &mut o);
        assert_eq!(o[0], 10.0);
        // Cubic with zero tangents: smoothstep between keys.
        let cubic = [0.0, 0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 30.0, 0.0];
        sample(Interpolation::CubicSpline, &times, &cubic, 1, 0.5, false, &mut o);
        assert!((o[0] - 5.0).abs() < 1e-12);
        sample(Interpolation::CubicSpline, &times, &cubic, 1, 0.25, false, &mut o);
        assert!((o[0] - 10.0 * (3.0 * 0.0625 - 2.0 * 0.015625)).abs() < 1e-12);
    }
}
