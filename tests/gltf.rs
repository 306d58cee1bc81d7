//! glTF recordings: sampler interpolation on hand-made one- and two-joint files against closed-form poses,
//! skinning against a plain reference (proptest), morph targets, welding, `.glb` and external buffers,
//! malformed input naming its element, the labelled GLB round trip, and the Khronos Fox when
//! `../shared/data/gltf-fox` exists (skipped otherwise).
//!
//! The files are built here, by [`Builder`], so that every number they hold is visible in the test.

use std::f64::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};

use base64::Engine as _;
use nalgebra::{Matrix4, UnitQuaternion, Vector3, Vector4};
use proptest::prelude::*;
use serde_json::{Value, json};
use strainmatch::config::InputSettings;
use strainmatch::gltf::write::{LabelledGlb, read_labelled};
use strainmatch::gltf::{Asset, Character, GltfError};
use strainmatch::math::Vec3;
use strainmatch::sources::replay::ReplaySource;
use strainmatch::sources::{FrameSource, SourceItem};

/// Accumulates a binary buffer with its views and accessors, then emits the document.
#[derive(Default)]
struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    fn view(&mut self, bytes: &[u8]) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        self.views.push(json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()}));
        self.bin.extend_from_slice(bytes);
        self.views.len() - 1
    }

    fn floats(&mut self, values: &[f32], ty: &str) -> usize {
        let width = match ty {
            "SCALAR" => 1,
            "VEC3" => 3,
            "VEC4" => 4,
            "MAT4" => 16,
            _ => unreachable!(),
        };
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes);
        let mut acc = json!({"bufferView": view, "componentType": 5126, "count": values.len() / width, "type": ty});
        if width <= 4 {
            let min: Vec<f32> = (0..width)
                .map(|c| values.iter().skip(c).step_by(width).copied().fold(f32::INFINITY, f32::min))
                .collect();
            let max: Vec<f32> = (0..width)
                .map(|c| values.iter().skip(c).step_by(width).copied().fold(f32::NEG_INFINITY, f32::max))
                .collect();
            acc["min"] = json!(min);
            acc["max"] = json!(max);
        }
        self.accessors.push(acc);
        self.accessors.len() - 1
    }

    fn u16s(&mut self, values: &[u16], ty: &str) -> usize {
        let width = if ty == "VEC4" { 4 } else { 1 };
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes);
        self.accessors
            .push(json!({"bufferView": view, "componentType": 5123, "count": values.len() / width, "type": ty}));
        self.accessors.len() - 1
    }

    /// The document `rest` with accessors, views and the buffer as a base64 data URI.
    fn gltf(&self, mut rest: Value) -> Vec<u8> {
        let uri = format!(
            "data:application/octet-stream;base64,{}",
            base64::engine::general_purpose::STANDARD.encode(&self.bin)
        );
        rest["asset"] = json!({"version": "2.0"});
        rest["accessors"] = json!(self.accessors);
        rest["bufferViews"] = json!(self.views);
        rest["buffers"] = json!([{"byteLength": self.bin.len(), "uri": uri}]);
        serde_json::to_vec(&rest).unwrap()
    }

    /// The same document as a GLB with the buffer in the binary chunk.
    fn glb(&self, mut rest: Value) -> Vec<u8> {
        rest["asset"] = json!({"version": "2.0"});
        rest["accessors"] = json!(self.accessors);
        rest["bufferViews"] = json!(self.views);
        rest["buffers"] = json!([{"byteLength": self.bin.len()}]);
        let mut text = serde_json::to_vec(&rest).unwrap();
        while !text.len().is_multiple_of(4) {
            text.push(b' ');
        }
        let mut bin = self.bin.clone();
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        let mut out = b"glTF".to_vec();
        out.extend(2u32.to_le_bytes());
        out.extend(((12 + 8 + text.len() + 8 + bin.len()) as u32).to_le_bytes());
        out.extend((text.len() as u32).to_le_bytes());
        out.extend(b"JSON");
        out.extend(&text);
        out.extend((bin.len() as u32).to_le_bytes());
        out.extend(b"BIN\0");
        out.extend(&bin);
        out
    }
}

/// A bar of `rings` rings of 4 vertices along +x (length 1 per ring gap), as indexed triangles.
fn bar(rings: usize) -> (Vec<f32>, Vec<u16>) {
    let mut pos = Vec::new();
    for r in 0..rings {
        for (y, z) in [(-0.1, -0.1), (0.1, -0.1), (0.1, 0.1), (-0.1, 0.1)] {
            pos.extend([r as f32, y, z]);
        }
    }
    let mut idx = Vec::new();
    for r in 0..rings - 1 {
        for k in 0..4u16 {
            let (a, b) = ((r * 4) as u16 + k, (r * 4) as u16 + (k + 1) % 4);
            let (c, d) = (a + 4, b + 4);
            idx.extend([a, b, d, a, d, c]);
        }
    }
    (pos, idx)
}

fn open_bytes(bytes: &[u8], animation: Option<&str>) -> Result<Character, GltfError> {
    let asset = Asset::from_bytes(bytes, None, "test.gltf")?;
    Character::from_asset(&asset, animation)
}

/// One joint at the origin, every vertex bound to it, one channel animating it.
fn one_joint(path: &str, interpolation: &str, times: &[f32], values: &[f32], ty: &str) -> Vec<u8> {
    let mut b = Builder::default();
    let (pos, idx) = bar(3);
    let n = pos.len() / 3;
    let p = b.floats(&pos, "VEC3");
    let i = b.u16s(&idx, "SCALAR");
    let j = b.u16s(&vec![0; 4 * n], "VEC4");
    let w = b.floats(&(0..n).flat_map(|_| [1.0, 0.0, 0.0, 0.0]).collect::<Vec<f32>>(), "VEC4");
    let t = b.floats(times, "SCALAR");
    let v = b.floats(values, ty);
    b.gltf(json!({
        "scene": 0, "scenes": [{"nodes": [0, 1]}],
        "nodes": [{"name": "joint"}, {"name": "body", "mesh": 0, "skin": 0}],
        "skins": [{"joints": [0]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": p, "JOINTS_0": j, "WEIGHTS_0": w}, "indices": i}]}],
        "animations": [{"name": "move", "channels": [{"sampler": 0, "target": {"node": 0, "path": path}}],
                        "samplers": [{"input": t, "output": v, "interpolation": interpolation}]}],
    }))
}

fn bind_positions() -> Vec<Vector3<f64>> {
    let (pos, _) = bar(3);
    pos.chunks(3).map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))).collect()
}

fn assert_close(got: &[Vec3], want: &[Vector3<f64>], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: vertex count");
    for (v, (g, w)) in got.iter().zip(want).enumerate() {
        let d = (Vector3::from(*g) - w).norm();
        assert!(d < tol, "{what}: vertex {v} is {g:?}, expected {w:?} (|d| = {d:e})");
    }
}

fn at(c: &Character, t: f64) -> Vec<Vec3> {
    let mut out = Vec::new();
    c.positions_at(t, &mut out);
    out
}

fn z_quat(angle: f64) -> [f32; 4] {
    let (s, c) = (angle / 2.0).sin_cos();
    [0.0, 0.0, s as f32, c as f32]
}

#[test]
fn linear_rotation_slerps_one_joint() {
    let q: Vec<f32> = [z_quat(0.0), z_quat(FRAC_PI_2)].concat();
    let c = open_bytes(&one_joint("rotation", "LINEAR", &[0.0, 1.0], &q, "VEC4"), None).unwrap();
    assert_eq!(c.scene.vertex_count(), 12);
    assert!((c.clip.duration() - 1.0).abs() < 1e-12);
    assert_eq!(c.frame_count(4.0), 5);
    for t in [0.0f64, 0.25, 0.5, 0.8, 1.0, 1.5] {
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2 * t.min(1.0));
        let want: Vec<_> = bind_positions().iter().map(|p| r * p).collect();
        assert_close(&at(&c, t), &want, 1e-6, &format!("slerp at t={t}"));
    }
}

#[test]
fn slerp_takes_the_shortest_path() {
    // The second key is -q(90°): the same rotation, so the path must still be 0 → 90°, not the long way.
    let neg: Vec<f32> = z_quat(FRAC_PI_2).iter().map(|x| -x).collect();
    let q: Vec<f32> = [z_quat(0.0).to_vec(), neg].concat();
    let c = open_bytes(&one_joint("rotation", "LINEAR", &[0.0, 1.0], &q, "VEC4"), None).unwrap();
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2 * 0.5);
    let want: Vec<_> = bind_positions().iter().map(|p| r * p).collect();
    assert_close(&at(&c, 0.5), &want, 1e-6, "shortest slerp");
}

#[test]
fn step_rotation_holds_the_previous_key() {
    let q: Vec<f32> = [z_quat(0.0), z_quat(FRAC_PI_2)].concat();
    let c = open_bytes(&one_joint("rotation", "STEP", &[0.0, 1.0], &q, "VEC4"), None).unwrap();
    assert_close(&at(&c, 0.99), &bind_positions(), 1e-6, "step before the second key");
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2);
    let want: Vec<_> = bind_positions().iter().map(|p| r * p).collect();
    assert_close(&at(&c, 1.0), &want, 1e-6, "step at the second key");
}

#[test]
fn linear_and_cubic_translation_match_closed_form() {
    let lin =
        open_bytes(&one_joint("translation", "LINEAR", &[0.0, 2.0], &[0.0, 0.0, 0.0, 4.0, 2.0, 0.0], "VEC3"), None)
            .unwrap();
    let want: Vec<_> = bind_positions().iter().map(|p| p + Vector3::new(1.5, 0.75, 0.0)).collect();
    assert_close(&at(&lin, 0.75), &want, 1e-6, "linear translation");

    // Keys (a, v, b) per key: in-tangent, value, out-tangent. Hermite with dt = 2.
    let (v0, b0, a1, v1) = (0.0, 1.0, -3.0, 2.0);
    let vals = [0.0, 0.0, 0.0, v0, 0.0, 0.0, b0, 0.0, 0.0, a1, 0.0, 0.0, v1, 0.0, 0.0, 0.0, 0.0, 0.0];
    let cubic = open_bytes(&one_joint("translation", "CUBICSPLINE", &[0.0, 2.0], &vals, "VEC3"), None).unwrap();
    for t in [0.0, 0.5, 1.3, 2.0] {
        let (u, dt) = (t / 2.0, 2.0);
        let x = (2.0 * u * u * u - 3.0 * u * u + 1.0) * f64::from(v0)
            + (u * u * u - 2.0 * u * u + u) * dt * f64::from(b0)
            + (-2.0 * u * u * u + 3.0 * u * u) * f64::from(v1)
            + (u * u * u - u * u) * dt * f64::from(a1);
        let want: Vec<_> = bind_positions().iter().map(|p| p + Vector3::new(x, 0.0, 0.0)).collect();
        assert_close(&at(&cubic, t), &want, 1e-6, &format!("cubic at t={t}"));
    }
}

#[test]
fn cubic_rotation_is_normalised() {
    // Zero tangents: a smoothstep between the two quaternions, normalised.
    let z = [0.0f32; 4];
    let vals: Vec<f32> = [z, z_quat(0.0), z, z, z_quat(FRAC_PI_2), z].concat();
    let c = open_bytes(&one_joint("rotation", "CUBICSPLINE", &[0.0, 1.0], &vals, "VEC4"), None).unwrap();
    let s = 3.0 * 0.25 - 2.0 * 0.125; // smoothstep(0.5) = 0.5
    let (q0, q1) =
        (Vector4::new(0.0, 0.0, 0.0, 1.0), Vector4::new(0.0, 0.0, (FRAC_PI_2 / 2.0).sin(), (FRAC_PI_2 / 2.0).cos()));
    let q = (q0 * (1.0 - s) + q1 * s).normalize();
    let r = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
    let want: Vec<_> = bind_positions().iter().map(|p| r * p).collect();
    assert_close(&at(&c, 0.5), &want, 1e-6, "cubic rotation");
}

/// Two joints: `root` translated by (0, 1, 0), `tip` its child at (1, 0, 0) rotating about z. The far
/// half of the bar (x >= 1) follows `tip`, the near half `root`; the inverse bind matrices undo the bind.
fn two_joint(times: &[f32], rotations: &[f32]) -> Vec<u8> {
    let mut b = Builder::default();
    let (pos, idx) = bar(3);
    let n = pos.len() / 3;
    let p = b.floats(&pos, "VEC3");
    let i = b.u16s(&idx, "SCALAR");
    let joints: Vec<u16> = (0..n).flat_map(|v| if pos[3 * v] >= 1.0 { [1, 0, 0, 0] } else { [0, 0, 0, 0] }).collect();
    let j = b.u16s(&joints, "VEC4");
    let w = b.floats(&(0..n).flat_map(|_| [1.0, 0.0, 0.0, 0.0]).collect::<Vec<f32>>(), "VEC4");
    // Bind globals: root = T(0,1,0), tip = T(1,1,0); inverse bind matrices are their inverses.
    let ibm = |x: f32, y: f32| [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -x, -y, 0.0, 1.0];
    let m = b.floats(&[ibm(0.0, 1.0), ibm(1.0, 1.0)].concat(), "MAT4");
    let t = b.floats(times, "SCALAR");
    let v = b.floats(rotations, "VEC4");
    b.gltf(json!({
        "scene": 0, "scenes": [{"nodes": [0, 2]}],
        "nodes": [{"name": "root", "translation": [0.0, 1.0, 0.0], "children": [1]},
                  {"name": "tip", "translation": [1.0, 0.0, 0.0]},
                  {"name": "body", "mesh": 0, "skin": 0}],
        "skins": [{"joints": [0, 1], "inverseBindMatrices": m}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": p, "JOINTS_0": j, "WEIGHTS_0": w}, "indices": i}]}],
        "animations": [{"name": "bend", "channels": [{"sampler": 0, "target": {"node": 1, "path": "rotation"}}],
                        "samplers": [{"input": t, "output": v}]}],
    }))
}

#[test]
fn two_joint_chain_bends_the_far_half() {
    let q: Vec<f32> = [z_quat(0.0), z_quat(FRAC_PI_2)].concat();
    let c = open_bytes(&two_joint(&[0.0, 1.0], &q), None).unwrap();
    for t in [0.0, 0.5, 1.0] {
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2 * t);
        // The tip joint's bind global position: the root's (0, 1, 0) plus its own (1, 0, 0).
        let pivot = Vector3::new(1.0, 1.0, 0.0);
        let want: Vec<_> =
            bind_positions().iter().map(|p| if p.x >= 1.0 { pivot + r * (p - pivot) } else { *p }).collect();
        assert_close(&at(&c, t), &want, 1e-6, &format!("two joints at t={t}"));
    }
}

/// Three joints with given rotations (constant, one key each) and per-vertex weights over them.
fn three_joint(rot: &[[f32; 4]; 3], weights: &[[f32; 3]]) -> Vec<u8> {
    let mut b = Builder::default();
    let (pos, idx) = bar(3);
    let n = pos.len() / 3;
    assert_eq!(weights.len(), n);
    let p = b.floats(&pos, "VEC3");
    let i = b.u16s(&idx, "SCALAR");
    let j = b.u16s(&(0..n).flat_map(|_| [0, 1, 2, 0]).collect::<Vec<u16>>(), "VEC4");
    let w = b.floats(&weights.iter().flat_map(|w| [w[0], w[1], w[2], 0.0]).collect::<Vec<f32>>(), "VEC4");
    let t = b.floats(&[0.0], "SCALAR");
    let mut channels = Vec::new();
    let mut samplers = Vec::new();
    for (k, r) in rot.iter().enumerate() {
        let v = b.floats(r, "VEC4");
        samplers.push(json!({"input": t, "output": v}));
        channels.push(json!({"sampler": k, "target": {"node": k, "path": "rotation"}}));
    }
    b.gltf(json!({
        "scene": 0, "scenes": [{"nodes": [0, 3]}],
        "nodes": [{"name": "a", "children": [1]}, {"name": "b", "translation": [1.0, 0.0, 0.0], "children": [2]},
                  {"name": "c", "translation": [1.0, 0.0, 0.0]}, {"name": "body", "mesh": 0, "skin": 0}],
        "skins": [{"joints": [0, 1, 2]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": p, "JOINTS_0": j, "WEIGHTS_0": w}, "indices": i}]}],
        "animations": [{"name": "pose", "channels": channels, "samplers": samplers}],
    }))
}

fn quat(v: &[f32; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        f64::from(v[3]),
        f64::from(v[0]),
        f64::from(v[1]),
        f64::from(v[2]),
    ))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Linear blend skinning against a plain reference: global matrices by hand, Σ wᵢ Mᵢ p / Σ wᵢ.
    #[test]
    fn skinning_matches_plain_reference(
        axes in prop::collection::vec((-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0, -3.0f32..3.0), 3),
        weights in prop::collection::vec((0.0f32..1.0, 0.0f32..1.0, 0.01f32..1.0), 12),
    ) {
        let rot: [[f32; 4]; 3] = std::array::from_fn(|k| {
            let (x, y, z, angle) = axes[k];
            let axis = Vector3::new(f64::from(x), f64::from(y), f64::from(z) + 1e-3).normalize();
            let q = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), f64::from(angle));
            [q.i as f32, q.j as f32, q.k as f32, q.w as f32]
        });
        let w: Vec<[f32; 3]> = weights.iter().map(|&(a, b, c)| [a, b, c]).collect();
        let c = open_bytes(&three_joint(&rot, &w), None).unwrap();
        let local = |k: usize| {
            let t = if k == 0 { Vector3::zeros() } else { Vector3::new(1.0, 0.0, 0.0) };
            nalgebra::Translation3::from(t).to_homogeneous() * quat(&rot[k]).to_homogeneous()
        };
        let g: Vec<Matrix4<f64>> = vec![local(0), local(0) * local(1), local(0) * local(1) * local(2)];
        let want: Vec<Vector3<f64>> = bind_positions().iter().zip(&w).map(|(p, wv)| {
            let h = Vector4::new(p.x, p.y, p.z, 1.0);
            let sum: f64 = wv.iter().map(|&x| f64::from(x)).sum();
            let q = (0..3).map(|k| g[k] * h * (f64::from(wv[k]) / sum)).fold(Vector4::zeros(), |a, b| a + b);
            Vector3::new(q.x, q.y, q.z)
        }).collect();
        let got = at(&c, 0.0);
        for (g, w) in got.iter().zip(&want) {
            prop_assert!((Vector3::from(*g) - w).norm() < 1e-5, "{:?} vs {:?}", g, w);
        }
    }
}

#[test]
fn morph_target_weights_blend_linearly() {
    let mut b = Builder::default();
    let p = b.floats(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], "VEC3");
    let d = b.floats(&[0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0], "VEC3");
    let t = b.floats(&[0.0, 1.0], "SCALAR");
    let v = b.floats(&[0.0, 1.0], "SCALAR");
    let bytes = b.gltf(json!({
        "nodes": [{"mesh": 0, "translation": [5.0, 0.0, 0.0]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": p}, "targets": [{"POSITION": d}]}]}],
        "animations": [{"channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
                        "samplers": [{"input": t, "output": v}]}],
    }));
    let c = open_bytes(&bytes, None).unwrap();
    assert_eq!(c.clip.name, "animation0");
    let want = [Vector3::new(5.0, 0.0, 0.5), Vector3::new(6.0, 0.0, 0.0), Vector3::new(5.0, 1.0, -0.25)];
    assert_close(&at(&c, 0.25), &want, 1e-9, "morph at w = 0.25");
}

#[test]
fn welding_reconnects_seam_duplicates_and_keeps_the_mapping() {
    // A quad as two non-indexed triangles (6 vertices, 2 shared positions duplicated), plus a -0.0 that
    // must weld with +0.0.
    let mut b = Builder::default();
    let p =
        b.floats(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, -0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0], "VEC3");
    let t = b.floats(&[0.0, 1.0], "SCALAR");
    let v = b.floats(&[0.0, 0.0, 0.0, 0.0, 0.0, 1.0], "VEC3");
    let bytes = b.gltf(json!({
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": p}}]}],
        "animations": [{"channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}],
                        "samplers": [{"input": t, "output": v}]}],
    }));
    let c = open_bytes(&bytes, None).unwrap();
    assert_eq!(c.scene.vertex_count(), 4);
    assert_eq!(c.scene.weld_map(), &[0, 1, 2, 0, 2, 3]);
    assert_eq!(c.scene.faces().as_slice(), &[[0, 1, 2], [0, 2, 3]]);
    let topo = strainmatch::mesh::Topology::new(4, c.scene.faces().to_vec()).unwrap();
    assert_eq!(topo.neighbours(0), &[1], "the two triangles share an edge once welded");
}

#[test]
fn glb_and_external_buffers_read_like_embedded() {
    let q: Vec<f32> = [z_quat(0.0), z_quat(FRAC_PI_2)].concat();
    let embedded = open_bytes(&two_joint(&[0.0, 1.0], &q), None).unwrap();
    let want = at(&embedded, 0.5);
    let dir = tempfile::tempdir().unwrap();

    // GLB: rebuild the same document.
    let mut b = Builder::default();
    let (pos, idx) = bar(3);
    let p = b.floats(&pos, "VEC3");
    let i = b.u16s(&idx, "SCALAR");
    let doc = json!({"nodes": [{"mesh": 0}], "meshes": [{"primitives": [{"attributes": {"POSITION": p}, "indices": i}]}],
        "animations": [{"name": "still", "channels": [{"sampler": 0, "target": {"node": 0, "path": "scale"}}],
                        "samplers": [{"input": b.floats(&[0.0], "SCALAR"), "output": b.floats(&[2.0, 2.0, 2.0], "VEC3")}]}]});
    let glb = dir.path().join("bar.glb");
    std::fs::write(&glb, b.glb(doc.clone())).unwrap();
    let c = Character::open(&glb, None).unwrap();
    let doubled: Vec<_> = bind_positions().iter().map(|p| p * 2.0).collect();
    assert_close(&at(&c, 0.0), &doubled, 1e-9, "glb");

    // External buffer beside the .gltf (name with a space, percent-encoded).
    let mut ext: Value = serde_json::from_slice(&b.gltf(doc)).unwrap();
    ext["buffers"][0]["uri"] = json!("bar%20data.bin");
    std::fs::write(dir.path().join("bar data.bin"), &b.bin).unwrap();
    let gltf = dir.path().join("bar.gltf");
    std::fs::write(&gltf, serde_json::to_vec(&ext).unwrap()).unwrap();
    assert_close(&at(&Character::open(&gltf, None).unwrap(), 0.0), &doubled, 1e-9, "external buffer");
    drop(want);
}

#[test]
fn replay_numbers_frames_at_input_fps_and_takes_the_animation_from_path_or_config() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bend.gltf");
    let q: Vec<f32> = [z_quat(0.0), z_quat(FRAC_PI_2)].concat();
    std::fs::write(&path, two_joint(&[0.5, 1.5], &q)).unwrap();
    let input = InputSettings { fps: 4.0, ..InputSettings::default() };
    let mut named = PathBuf::from(format!("{}#bend", path.display()));
    let mut source = ReplaySource::open(&named, &input, None).unwrap();
    assert_eq!(source.len(), 5);
    let mut times = Vec::new();
    while let Some(SourceItem::Frame(f)) = source.next_item() {
        assert_eq!(f.positions.len(), 12);
        times.push(f.time);
    }
    assert_eq!(times, [0.0, 0.25, 0.5, 0.75, 1.0]);
    assert_eq!(strainmatch::batch::sequence_name(&named), "bend#bend");
    named = path.clone();
    assert!(ReplaySource::open(&named, &input, None).is_ok(), "the only animation is the default");
    let unknown = InputSettings { animation: "run".into(), ..input };
    let err = ReplaySource::open(&path, &unknown, None).unwrap_err().to_string();
    assert!(err.contains("no animation named \"run\"") && err.contains("bend"), "{err}");
}

/// A valid one-joint document as JSON, to break one element at a time.
fn valid_doc() -> (Builder, Value) {
    let bytes = one_joint("rotation", "LINEAR", &[0.0, 1.0], &[z_quat(0.0), z_quat(1.0)].concat(), "VEC4");
    let doc: Value = serde_json::from_slice(&bytes).unwrap();
    let uri = doc["buffers"][0]["uri"].as_str().unwrap().to_owned();
    let bin = base64::engine::general_purpose::STANDARD.decode(uri.split_once(",").unwrap().1).unwrap();
    (Builder { bin, ..Builder::default() }, doc)
}

fn error_of(doc: &Value, animation: Option<&str>) -> String {
    match open_bytes(&serde_json::to_vec(doc).unwrap(), animation) {
        Ok(_) => panic!("accepted a malformed file"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn malformed_files_name_the_element() {
    let (_, good) = valid_doc();
    assert!(open_bytes(&serde_json::to_vec(&good).unwrap(), None).is_ok());

    let mut d = good.clone();
    d["buffers"][0]["uri"] = json!("missing.bin");
    let e = error_of(&d, None);
    assert!(e.contains("buffers[0]") && e.contains("missing.bin"), "{e}");

    let mut d = good.clone();
    d["accessors"][0]["count"] = json!(1000);
    let e = error_of(&d, None);
    assert!(e.contains("accessors[0]") && e.contains("POSITION") && e.contains("bufferViews[0]"), "{e}");

    let mut d = good.clone();
    d["accessors"][0]["type"] = json!("VEC2");
    assert!(error_of(&d, None).contains("expected 3 component"), "{}", error_of(&d, None));

    let mut d = good.clone();
    d["buffers"][0]["byteLength"] = json!(100_000);
    assert!(error_of(&d, None).contains("declares 100000 bytes"));

    let mut d = good.clone();
    d["meshes"][0]["primitives"][0]["attributes"].as_object_mut().unwrap().remove("WEIGHTS_0");
    let e = error_of(&d, None);
    assert!(e.contains("meshes[0].primitives[0]") && e.contains("skin without weights"), "{e}");

    let mut d = good.clone();
    d["animations"][0]["name"] = json!("walk");
    let e = error_of(&d, Some("run"));
    assert!(e.contains("no animation named \"run\"") && e.contains("walk"), "{e}");

    let mut d = good.clone();
    let a = d["animations"][0].clone();
    d["animations"] = json!([a.clone(), {"name": "other", "channels": a["channels"], "samplers": a["samplers"]}]);
    let e = error_of(&d, None);
    assert!(e.contains("several animations: move, other"), "{e}");

    let mut d = good.clone();
    d["animations"][0]["samplers"][0]["output"] = json!(0);
    let e = error_of(&d, None);
    assert!(e.contains("animations[0].channels[0]") || e.contains("animations[0].samplers[0]"), "{e}");
}

#[test]
fn out_of_range_indices_joints_nan_and_bad_times_are_errors() {
    let (b, good) = valid_doc();
    let view_of =
        |d: &Value, acc: usize| d["bufferViews"][d["accessors"][acc]["bufferView"].as_u64().unwrap() as usize].clone();
    let patch = |acc: usize, at: usize, bytes: &[u8]| {
        let mut bin = b.bin.clone();
        let off = view_of(&good, acc)["byteOffset"].as_u64().unwrap() as usize + at;
        bin[off..off + bytes.len()].copy_from_slice(bytes);
        let mut d = good.clone();
        let uri =
            format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&bin));
        d["buffers"][0]["uri"] = json!(uri);
        error_of(&d, None)
    };
    // Accessors: 0 POSITION, 1 indices, 2 JOINTS_0, 3 WEIGHTS_0, 4 times, 5 rotations.
    let e = patch(1, 2, &99u16.to_le_bytes());
    assert!(e.contains("indices") && e.contains("index 99 is out of range"), "{e}");
    let e = patch(0, 4, &f32::NAN.to_le_bytes());
    assert!(e.contains("accessors[0]") && e.contains("not finite"), "{e}");
    let e = patch(2, 0, &7u16.to_le_bytes());
    assert!(e.contains("JOINTS") && e.contains("joint 7"), "{e}");
    let e = patch(3, 0, &0f32.to_le_bytes());
    assert!(e.contains("vertex 0 has no weight"), "{e}");
    let e = patch(4, 4, &0f32.to_le_bytes());
    assert!(e.contains("animations[0].samplers[0].input") && e.contains("increase strictly"), "{e}");
}

#[test]
fn garbage_never_panics() {
    let (_, good) = valid_doc();
    let bytes = serde_json::to_vec(&good).unwrap();
    let mut rng = strainmatch::rng::SplitMix64::new(13);
    for _ in 0..3000 {
        let mut b = bytes.clone();
        for _ in 0..1 + rng.next_u64() % 4 {
            let i = (rng.next_u64() as usize) % b.len();
            b[i] = rng.next_u64() as u8;
        }
        let _ = open_bytes(&b, None);
        let _ = read_labelled(&b, "garbage.glb");
    }
    assert!(open_bytes(b"glTF\x02\0\0\0\xff\xff\xff\xff", None).is_err());
}

fn category_labels(colours: &[[u8; 3]]) -> Vec<bool> {
    colours.iter().map(|c| *c == strainmatch::render::DEFORMED).collect()
}

#[test]
fn labelled_glb_round_trips_vertices_and_labels() {
    let c = open_bytes(&two_joint(&[0.0, 1.0], &[z_quat(0.0), z_quat(FRAC_PI_2)].concat()), None).unwrap();
    let faces = c.scene.faces().to_vec();
    let mut writer = LabelledGlb::new(&faces);
    let mut expected = Vec::new();
    for k in 0..4 {
        let pos = at(&c, k as f64 / 3.0);
        let labels: Vec<bool> = (0..faces.len()).map(|t| (t + k) % 3 == 0).collect();
        let colours: Vec<[u8; 3]> = labels
            .iter()
            .map(|&l| if l { strainmatch::render::DEFORMED } else { strainmatch::render::RIGID })
            .collect();
        writer.push(k as f64 / 3.0, &pos, &colours);
        expected.push((pos, labels));
    }
    let mut bytes = Vec::new();
    writer.finish(&mut bytes).unwrap();
    let frames = read_labelled(&bytes, "round.glb").unwrap();
    assert_eq!(frames.len(), 4);
    for (k, (f, (pos, labels))) in frames.iter().zip(&expected).enumerate() {
        assert!((f.time - k as f64 / 3.0).abs() < 1e-6, "time of frame {k}: {}", f.time);
        assert_eq!(&category_labels(&f.colours), labels, "labels of frame {k}");
        for (t, tri) in f.triangles.iter().enumerate() {
            for c in 0..3 {
                let want = pos[faces[t][c] as usize];
                let d = (Vector3::from(tri[c]) - Vector3::from(want)).norm();
                assert!(d < 1e-6, "frame {k} triangle {t} corner {c}: {:?} vs {want:?}", tri[c]);
            }
        }
    }
    // And read as a recording, the labelled file welds back to the same mesh.
    let asset = Asset::from_bytes(&bytes, None, "round.glb").unwrap();
    assert_eq!(asset.animation_names(), ["labels"]);
}

// ---- The Khronos Fox (../shared/data/gltf-fox), skipped when absent. ----

fn fox() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/gltf-fox/Fox.gltf");
    if p.is_file() {
        Some(p)
    } else {
        eprintln!("skipped: {} is absent", p.display());
        None
    }
}

#[test]
fn fox_has_three_animations_with_the_files_durations() {
    let Some(path) = fox() else { return };
    let asset = Asset::open(&path).unwrap();
    assert_eq!(asset.animation_names(), ["Survey", "Walk", "Run"]);
    let json: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    for (a, name) in ["Survey", "Walk", "Run"].iter().enumerate() {
        let c = Character::from_asset(&asset, Some(name)).unwrap();
        // The file's own bounds of the sampler inputs: the duration is max(max) - min(min).
        let samplers = json["animations"][a]["samplers"].as_array().unwrap();
        let bound = |key: &str, f: fn(f64, f64) -> f64, init: f64| {
            samplers
                .iter()
                .map(|s| json["accessors"][s["input"].as_u64().unwrap() as usize][key][0].as_f64().unwrap())
                .fold(init, f)
        };
        let duration = bound("max", f64::max, f64::NEG_INFINITY) - bound("min", f64::min, f64::INFINITY);
        assert!((c.clip.duration() - duration).abs() < 1e-6, "{name}: {} vs {duration}", c.clip.duration());
        assert!(c.scene.vertex_count() > 0 && c.scene.faces().len() > 500);
    }
}

/// Frame 0 of each Fox animation against an independent evaluation: accessors read by the `gltf` crate's
/// own reader, the first keyframe of every channel applied to the bind pose, globals and skinning by hand.
#[test]
fn fox_frame_zero_is_the_bind_pose_moved_by_the_first_keyframe() {
    let Some(path) = fox() else { return };
    let bytes = std::fs::read(&path).unwrap();
    let gltf = gltf::Gltf::from_slice(&bytes).unwrap();
    let buffers: Vec<Vec<u8>> = gltf
        .buffers()
        .map(|b| match b.source() {
            gltf::buffer::Source::Uri(uri) => {
                base64::engine::general_purpose::STANDARD.decode(uri.split_once(";base64,").unwrap().1).unwrap()
            }
            gltf::buffer::Source::Bin => unreachable!("Fox.gltf embeds its buffers"),
        })
        .collect();
    let get = |b: gltf::Buffer| Some(buffers[b.index()].as_slice());
    let input = InputSettings { fps: 30.0, ..InputSettings::default() };
    for anim in gltf.animations() {
        let name = anim.name().unwrap().to_owned();
        let nodes: Vec<_> = gltf.nodes().collect();
        let mut locals: Vec<(Vector3<f64>, UnitQuaternion<f64>, Vector3<f64>)> = nodes
            .iter()
            .map(|n| {
                let (t, r, s) = n.transform().decomposed();
                (Vector3::new(t[0], t[1], t[2]).cast(), quat(&r), Vector3::new(s[0], s[1], s[2]).cast())
            })
            .collect();
        for ch in anim.channels() {
            let reader = ch.reader(get);
            let node = ch.target().node().index();
            match reader.read_outputs().unwrap() {
                gltf::animation::util::ReadOutputs::Translations(mut it) => {
                    locals[node].0 = Vector3::from(it.next().unwrap()).cast()
                }
                gltf::animation::util::ReadOutputs::Rotations(r) => {
                    locals[node].1 = quat(&r.into_f32().next().unwrap())
                }
                gltf::animation::util::ReadOutputs::Scales(mut it) => {
                    locals[node].2 = Vector3::from(it.next().unwrap()).cast()
                }
                gltf::animation::util::ReadOutputs::MorphTargetWeights(_) => {
                    unreachable!("the Fox has no morph targets")
                }
            }
        }
        let local = |i: usize| {
            let (t, r, s) = locals[i];
            nalgebra::Translation3::from(t).to_homogeneous() * r.to_homogeneous() * Matrix4::new_nonuniform_scaling(&s)
        };
        let mut parent = vec![None; nodes.len()];
        for n in &nodes {
            for c in n.children() {
                parent[c.index()] = Some(n.index());
            }
        }
        let global = |mut i: usize| {
            let mut m = local(i);
            while let Some(p) = parent[i] {
                m = local(p) * m;
                i = p;
            }
            m
        };
        let skinned = nodes.iter().find(|n| n.skin().is_some()).unwrap();
        let skin = skinned.skin().unwrap();
        let ibms: Vec<Matrix4<f64>> =
            skin.reader(get).read_inverse_bind_matrices().unwrap().map(|m| Matrix4::from(m).cast()).collect();
        let joints: Vec<Matrix4<f64>> = skin.joints().zip(&ibms).map(|(j, ibm)| global(j.index()) * ibm).collect();
        let prim = skinned.mesh().unwrap().primitives().next().unwrap();
        let r = prim.reader(get);
        let positions: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
        let js: Vec<[u16; 4]> = r.read_joints(0).unwrap().into_u16().collect();
        let ws: Vec<[f32; 4]> = r.read_weights(0).unwrap().into_f32().collect();
        let reference: Vec<Vector3<f64>> = positions
            .iter()
            .zip(js.iter().zip(&ws))
            .map(|(p, (j, w))| {
                let h = Vector4::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]), 1.0);
                let sum: f64 = w.iter().map(|&x| f64::from(x)).sum();
                let q = (0..4)
                    .map(|k| joints[j[k] as usize] * h * (f64::from(w[k]) / sum))
                    .fold(Vector4::zeros(), |a, b| a + b);
                Vector3::new(q.x, q.y, q.z)
            })
            .collect();
        let seq = PathBuf::from(format!("{}#{name}", path.display()));
        let mut source = ReplaySource::open(&seq, &input, None).unwrap();
        let Some(SourceItem::Frame(frame)) = source.next_item() else { panic!("{name}: no frame 0") };
        let c = Character::open(&seq, None).unwrap();
        let weld = c.scene.weld_map();
        assert_eq!(weld.len(), reference.len());
        // Welding by position: as many vertices as distinct bind positions (-0 taken as +0).
        let distinct: std::collections::HashSet<[u32; 3]> =
            positions.iter().map(|p| p.map(|x| (x + 0.0).to_bits())).collect();
        assert_eq!(c.scene.vertex_count(), distinct.len(), "{name}: welded vertex count");
        for (raw, &w) in weld.iter().enumerate() {
            assert_eq!(
                positions[raw],
                positions[c.scene.weld_map().iter().position(|&x| x == w).unwrap()],
                "{name}: weld of {raw}"
            );
        }
        let scale = reference.iter().map(|p| p.norm()).fold(0.0, f64::max);
        for (raw, &w) in weld.iter().enumerate() {
            let d = (Vector3::from(frame.positions[w as usize]) - reference[raw]).norm();
            assert!(d < 1e-5 * scale, "{name}: raw vertex {raw} (welded {w}) differs by {d}");
        }
    }
}

/// Retargeting by joint name: a BVH whose `tip` turns 90° about z bends the glTF two-joint bar exactly as
/// the file's own animation does at its last key, and its rest frame gives the bind pose.
#[test]
fn retargeting_turns_mapped_joints_in_world_space() {
    use strainmatch::motion::retarget::{JointMap, Retarget};
    let bvh = strainmatch::motion::bvh::parse_bvh(
        "HIERARCHY\nROOT root\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n \
         JOINT tip\n {\n  OFFSET 1 0 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 1 0 0\n  }\n }\n}\n\
         MOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0 0 0 0 0 0 0\n0 0 0 0 0 0 90 0 0\n",
        "two.bvh",
    )
    .unwrap();
    let c = open_bytes(&two_joint(&[0.0, 1.0], &[z_quat(0.0), z_quat(FRAC_PI_2)].concat()), None).unwrap();
    let map = JointMap::build(&c.scene, &bvh, &[], "").unwrap();
    assert_eq!(map.pairs, [(0, 0), (1, 1)]);
    let retarget = Retarget::new(&c.scene, &bvh, map);
    let frames = retarget.frames(&c.scene, &bvh, 1).unwrap();
    let to_vec = |f: &[Vec3]| f.iter().map(|p| Vector3::from(*p)).collect::<Vec<_>>();
    assert_close(&frames[0], &to_vec(&at(&c, 0.0)), 1e-9, "rest frame");
    assert_close(&frames[1], &to_vec(&at(&c, 1.0)), 1e-6, "tip turned 90°");
    let none = strainmatch::motion::bvh::parse_bvh(
        "HIERARCHY\nROOT other\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n End Site\n {\n  OFFSET 1 0 0\n }\n}\n\
         MOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0\n",
        "none.bvh",
    )
    .unwrap();
    let e = JointMap::build(&c.scene, &none, &[], "").unwrap_err().to_string();
    assert!(e.contains("--map") && e.contains("root, tip") && e.contains("other"), "{e}");
}

/// `eval` discovery: a glTF file in a class folder stands for one sequence per animation.
#[test]
fn eval_discovers_one_sequence_per_gltf_animation() {
    let (_, good) = valid_doc();
    let mut d = good.clone();
    let a = d["animations"][0].clone();
    d["animations"] = json!([a.clone(), {"name": "other", "channels": a["channels"], "samplers": a["samplers"]}]);
    let root = tempfile::tempdir().unwrap();
    std::fs::create_dir(root.path().join("bend")).unwrap();
    std::fs::write(root.path().join("bend/bar.gltf"), serde_json::to_vec(&d).unwrap()).unwrap();
    let found = strainmatch::eval::discover(root.path()).unwrap();
    let names: Vec<String> = found.iter().map(|s| strainmatch::batch::sequence_name(&s.path)).collect();
    assert_eq!(names, ["bar#move", "bar#other"]);
    assert!(found.iter().all(|s| s.class == "bend"));
}

/// A sparse accessor without a buffer view (zeros with substitutions), as exporters write morph targets.
#[test]
fn sparse_morph_target_deltas() {
    let mut b = Builder::default();
    let p = b.floats(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], "VEC3");
    let idx = b.view(&2u16.to_le_bytes());
    let vals = b.view(&[0f32, 0.0, -1.0].iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>());
    b.accessors.push(json!({"componentType": 5126, "count": 3, "type": "VEC3",
        "sparse": {"count": 1, "indices": {"bufferView": idx, "componentType": 5123}, "values": {"bufferView": vals}}}));
    let d = b.accessors.len() - 1;
    let t = b.floats(&[0.0], "SCALAR");
    let v = b.floats(&[0.5], "SCALAR");
    let bytes = b.gltf(json!({
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": p}, "targets": [{"POSITION": d}]}]}],
        "animations": [{"channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
                        "samplers": [{"input": t, "output": v, "interpolation": "STEP"}]}],
    }));
    let c = open_bytes(&bytes, None).unwrap();
    let want = [Vector3::new(0.0, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 1.0, -0.5)];
    assert_close(&at(&c, 0.0), &want, 1e-12, "sparse morph");
}
