//! Linear blend skinning: binding a rest-pose mesh to a skeleton ([`SkinBinding::bind`] by distance
//! to the bones, [`SkinBinding::from_weights`] with given weights), deforming it for a pose
//! ([`SkinBinding::deform`]: `v' = Σ_j w_j · M_j · M_j,rest⁻¹ · v`), and skinning a whole take
//! ([`skin_sequence`]).
//!
//! Weights by distance: for a vertex at distances `d_b` from the bones (segments, rest pose) with
//! nearest distance `d_min`, bone `b` gets `smoothstep(1 − (d_b − d_min)/h)` for `d_b − d_min < h`
//! (`h` = [`SkinParams::blend_width`] × skeleton size), summed per joint and normalised. The weights
//! are continuous in the vertex position (also where the nearest bone changes), a vertex clearly
//! closest to one bone follows it rigidly, and around a joint two or three bones share it.
//!
//! Owns no I/O: meshes come in as positions and faces, frames go out as positions.

use nalgebra::{Isometry3, Point3};
use rayon::prelude::*;

use crate::math::{Vec3, dot, norm, sub};
use crate::motion::MotionError;
use crate::motion::bvh::Bvh;
use crate::motion::character::{TubeParams, build_tube_character, smoothstep};
use crate::motion::skeleton::{Bone, Pose, bones, skeleton_size};

/// The pose a mesh is given in when it is bound by distance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BindPose {
    /// The skeleton's rest pose ([`Bvh::rest_pose`]): every rotation zero.
    #[default]
    Rest,
    /// The pose of this BVH frame (0-based): for skeletons whose rest pose is not a natural one
    /// (six-channel exports often lie along one axis with the limbs folded onto the spine).
    Frame(usize),
}

/// How a mesh is bound by distance to the bones.
#[derive(Debug, Clone, PartialEq)]
pub struct SkinParams {
    /// Width of the blend between bones, as a fraction of the skeleton size: a bone whose distance
    /// exceeds the nearest bone's by this much has no influence. 0 binds every vertex to its nearest
    /// bone alone.
    pub blend_width: f64,
    /// The pose the mesh is in.
    pub bind_pose: BindPose,
}

impl Default for SkinParams {
    fn default() -> Self {
        Self { blend_width: 0.05, bind_pose: BindPose::Rest }
    }
}

/// A mesh bound to a skeleton.
#[derive(Debug, Clone, PartialEq)]
pub struct SkinBinding {
    rest_positions: Vec<Vec3>,
    /// CSR offsets into `influences`, one more than the vertex count.
    offsets: Vec<u32>,
    /// `(joint, weight)` pairs of every vertex, weights positive and summing to 1 per vertex.
    influences: Vec<(u32, f64)>,
    /// Inverse world transform of every joint in the bind pose.
    bind_inverse: Vec<Isometry3<f64>>,
}

impl SkinBinding {
    /// Binds `rest_positions` (the mesh in the pose [`SkinParams::bind_pose`], by default the
    /// skeleton's rest pose) by distance to the bones in that pose.
    pub fn bind(bvh: &Bvh, rest_positions: &[Vec3], params: &SkinParams) -> Result<Self, MotionError> {
        if !(params.blend_width.is_finite() && params.blend_width >= 0.0) {
            return Err(MotionError::BadSkinParams(format!(
                "blend_width {} must be zero or a positive fraction of the skeleton size",
                params.blend_width
            )));
        }
        check_finite(rest_positions, "mesh")?;
        let mut bones = bones(bvh);
        if bones.is_empty() {
            return Err(MotionError::NoBones);
        }
        let width = params.blend_width * skeleton_size(&bones);
        let bind = match params.bind_pose {
            BindPose::Rest => bvh.rest_pose(),
            BindPose::Frame(frame) => bvh.pose(frame)?,
        };
        // Bones are built in the rest pose; carry them rigidly into the bind pose.
        let rest = bvh.rest_pose();
        for bone in &mut bones {
            let to_bind = bind.world[bone.joint] * rest.world[bone.joint].inverse();
            let map = |p: Vec3| {
                let q = to_bind.transform_point(&Point3::new(p[0], p[1], p[2]));
                [q.x, q.y, q.z]
            };
            bone.head = map(bone.head);
            bone.tail = map(bone.tail);
        }
        let weights: Vec<Vec<(usize, f64)>> =
            rest_positions.par_iter().map(|&p| distance_weights(p, &bones, width)).collect();
        Self::with_weights_in_pose(bvh, rest_positions, &weights, &bind)
    }

    /// Binds a rest-pose mesh with given per-vertex `(joint, weight)` lists, normalised here;
    /// non-positive weights are dropped, and a vertex without a positive weight is an error.
    pub fn from_weights(
        bvh: &Bvh,
        rest_positions: &[Vec3],
        weights: &[Vec<(usize, f64)>],
    ) -> Result<Self, MotionError> {
        Self::with_weights_in_pose(bvh, rest_positions, weights, &bvh.rest_pose())
    }

    /// As [`SkinBinding::from_weights`], for a mesh given in the pose `bind` (a pose of `bvh`).
    pub fn with_weights_in_pose(
        bvh: &Bvh,
        rest_positions: &[Vec3],
        weights: &[Vec<(usize, f64)>],
        bind: &Pose,
    ) -> Result<Self, MotionError> {
        if bind.world.len() != bvh.joints.len() {
            return Err(MotionError::PoseMismatch { expected: bvh.joints.len(), found: bind.world.len() });
        }
        check_finite(rest_positions, "mesh")?;
        if weights.len() != rest_positions.len() {
            return Err(MotionError::BadSkinParams(format!(
                "{} weight lists for {} vertices; give one per vertex",
                weights.len(),
                rest_positions.len()
            )));
        }
        let joints = bvh.joints.len();
        let mut offsets = Vec::with_capacity(weights.len() + 1);
        let mut influences = Vec::new();
        offsets.push(0u32);
        for (vertex, list) in weights.iter().enumerate() {
            let total: f64 = list.iter().filter(|(_, w)| *w > 0.0).map(|(_, w)| w).sum();
            if !(total.is_finite() && total > 0.0) {
                return Err(MotionError::BadSkinParams(format!("vertex {vertex} has no positive weight")));
            }
            for &(joint, w) in list {
                if joint >= joints {
                    return Err(MotionError::BadSkinParams(format!(
                        "vertex {vertex} is weighted to joint {joint}, the skeleton has {joints}"
                    )));
                }
                if w > 0.0 {
                    influences.push((joint as u32, w / total));
                }
            }
            offsets.push(influences.len() as u32);
        }
        let bind_inverse = bind.world.iter().map(|w| w.inverse()).collect();
        Ok(Self { rest_positions: rest_positions.to_vec(), offsets, influences, bind_inverse })
    }

    /// Number of bound vertices.
    pub fn vertex_count(&self) -> usize {
        self.rest_positions.len()
    }

    /// The `(joint, weight)` pairs of vertex `v`.
    pub fn weights(&self, v: usize) -> &[(u32, f64)] {
        match (self.offsets.get(v), self.offsets.get(v + 1)) {
            (Some(&a), Some(&b)) => &self.influences[a as usize..b as usize],
            _ => &[],
        }
    }

    /// The skinned vertex positions for `pose`.
    pub fn deform(&self, pose: &Pose) -> Result<Vec<Vec3>, MotionError> {
        let mut out = Vec::new();
        self.deform_into(pose, &mut out)?;
        Ok(out)
    }

    /// As [`SkinBinding::deform`], writing into `out` (resized to fit).
    pub fn deform_into(&self, pose: &Pose, out: &mut Vec<Vec3>) -> Result<(), MotionError> {
        if pose.world.len() != self.bind_inverse.len() {
            return Err(MotionError::PoseMismatch { expected: self.bind_inverse.len(), found: pose.world.len() });
        }
        // Row-major 3×4 skinning matrices M_j · M_j,rest⁻¹.
        let matrices: Vec<[f64; 12]> = pose
            .world
            .iter()
            .zip(&self.bind_inverse)
            .map(|(world, inverse)| {
                let m = (world * inverse).to_homogeneous();
                [
                    m[(0, 0)],
                    m[(0, 1)],
                    m[(0, 2)],
                    m[(0, 3)],
                    m[(1, 0)],
                    m[(1, 1)],
                    m[(1, 2)],
                    m[(1, 3)],
                    m[(2, 0)],
                    m[(2, 1)],
                    m[(2, 2)],
                    m[(2, 3)],
                ]
            })
            .collect();
        out.clear();
        out.extend(self.rest_positions.iter().enumerate().map(|(v, p)| {
            let mut acc = [0.0; 3];
            for &(joint, w) in self.weights(v) {
                let m = &matrices[joint as usize];
                for (r, a) in acc.iter_mut().enumerate() {
                    *a += w * (m[4 * r] * p[0] + m[4 * r + 1] * p[1] + m[4 * r + 2] * p[2] + m[4 * r + 3]);
                }
            }
            acc
        }));
        Ok(())
    }
}

/// Weights of a point by distance to the bones.
fn distance_weights(p: Vec3, bones: &[Bone], width: f64) -> Vec<(usize, f64)> {
    let distances: Vec<f64> = bones.iter().map(|b| segment_distance(p, b.head, b.tail)).collect();
    let (nearest, d_min) = distances
        .iter()
        .copied()
        .enumerate()
        .fold((0, f64::INFINITY), |best, (i, d)| if d < best.1 { (i, d) } else { best });
    if width <= 0.0 {
        return vec![(bones[nearest].joint, 1.0)];
    }
    let mut out: Vec<(usize, f64)> = Vec::with_capacity(4);
    for (bone, &d) in bones.iter().zip(&distances) {
        let w = smoothstep(1.0 - (d - d_min) / width);
        if w > 0.0 {
            match out.iter_mut().find(|(j, _)| *j == bone.joint) {
                Some(entry) => entry.1 += w,
                None => out.push((bone.joint, w)),
            }
        }
    }
    out
}

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: Vec3, a: Vec3, b: Vec3) -> f64 {
    let ab = sub(b, a);
    let len2 = dot(ab, ab);
    let t = if len2 > 0.0 { (dot(sub(p, a), ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
    norm(sub(p, [a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]]))
}

fn check_finite(positions: &[Vec3], what: &str) -> Result<(), MotionError> {
    match positions.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
        Some(vertex) => Err(MotionError::NonFinite { what: what.to_string(), vertex }),
        None => Ok(()),
    }
}

/// A skinned take: fixed faces, one position list per kept frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SkinnedSequence {
    /// Triangles (shared by every frame).
    pub faces: Vec<[u32; 3]>,
    /// Vertex positions per kept frame.
    pub frames: Vec<Vec<Vec3>>,
    /// Seconds between kept frames (the BVH frame time × `every`).
    pub frame_time: f64,
}

/// Skins every `every`-th frame of `bvh` (frames 0, K, 2K, ...) onto `mesh` (positions in the rest
/// pose, faces), or onto a tube character with default [`TubeParams`] when `mesh` is `None`.
pub fn skin_sequence(
    bvh: &Bvh,
    mesh: Option<(Vec<Vec3>, Vec<[u32; 3]>)>,
    every: usize,
) -> Result<SkinnedSequence, MotionError> {
    skin_sequence_with(bvh, mesh, every, &TubeParams::default(), &SkinParams::default())
}

/// As [`skin_sequence`], with explicit tube and weight parameters.
pub fn skin_sequence_with(
    bvh: &Bvh,
    mesh: Option<(Vec<Vec3>, Vec<[u32; 3]>)>,
    every: usize,
    tube: &TubeParams,
    skin: &SkinParams,
) -> Result<SkinnedSequence, MotionError> {
    if every == 0 {
        return Err(MotionError::EveryZero);
    }
    let (binding, faces) = match mesh {
        Some((positions, faces)) => {
            if positions.is_empty() || faces.is_empty() {
                return Err(MotionError::EmptyMesh { vertices: positions.len(), faces: faces.len() });
            }
            for (face, tri) in faces.iter().enumerate() {
                if let Some(&vertex) = tri.iter().find(|&&v| v as usize >= positions.len()) {
                    return Err(MotionError::FaceOutOfRange { face, vertex, vertex_count: positions.len() });
                }
            }
            (SkinBinding::bind(bvh, &positions, skin)?, faces)
        }
        None => {
            let character = build_tube_character(bvh, tube)?;
            (SkinBinding::from_weights(bvh, &character.positions, &character.weights)?, character.faces)
        }
    };
    let kept: Vec<usize> = (0..bvh.frames.len()).step_by(every).collect();
    let frames =
        kept.par_iter().map(|&frame| binding.deform(&bvh.pose(frame)?)).collect::<Result<Vec<_>, MotionError>>()?;
    Ok(SkinnedSequence { faces, frames, frame_time: bvh.frame_time * every as f64 })
}
