//! Forward kinematics of a [`Bvh`] ([`Bvh::pose`], [`Bvh::rest_pose`]) and the bone model that the
//! tube character and the skinning share ([`bones`], [`skeleton_size`]).
//!
//! Owns the meaning of the channels, not their syntax (that is [`crate::motion::bvh`]):
//! - A joint's local transform is `T(translation) · R`, and its world transform is the parent's world
//!   transform times it. `R` is the product of the rotation channels in the order they are listed
//!   (`Zrotation Xrotation Yrotation` gives `Rz · Rx · Ry`: intrinsic rotations, as BVH specifies).
//! - The translation is the `OFFSET`, except that a position channel *replaces* its coordinate.
//!   Exporters that give every joint six channels (the Bandai Namco takes, MotionBuilder) write the
//!   bone offset again as the position channel value; adding the two would double every bone. For a
//!   root with a zero `OFFSET` (the usual case) both readings agree.
//! - The rest pose is the skeleton as the `HIERARCHY` declares it: every rotation zero and every
//!   translation at its `OFFSET` (all channels zero would collapse six-channel skeletons to a point).
//!
//! A *bone* is a rigid segment from a joint to one of its children (or to its end site) that moves
//! with the joint's world transform. A child whose position channels move it away from its `OFFSET`
//! during the motion (the hips of a skeleton rooted on the floor) is *free*: no bone joins it to its
//! parent, so no tube stretches across the floor.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::math::{Vec3, norm, sub};
use crate::motion::bvh::{Bvh, BvhError, Channel};

/// World transforms of every joint for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Pose {
    /// World transform of each joint (index as in [`Bvh::joints`]): maps the joint's local frame to
    /// world coordinates.
    pub world: Vec<Isometry3<f64>>,
    /// World position of each joint (the translation of its world transform).
    pub positions: Vec<Vec3>,
    /// World position of each joint's end site, if it has one.
    pub end_sites: Vec<Option<Vec3>>,
}

impl Pose {
    /// Maps a point given in joint `joint`'s local frame to world coordinates.
    pub fn transform_point(&self, joint: usize, local: Vec3) -> Option<Vec3> {
        let p = self.world.get(joint)?.transform_point(&Point3::new(local[0], local[1], local[2]));
        Some([p.x, p.y, p.z])
    }
}

impl Bvh {
    /// Forward kinematics of frame `frame` (0-based).
    pub fn pose(&self, frame: usize) -> Result<Pose, BvhError> {
        let values = self.frames.get(frame).ok_or(BvhError::FrameOutOfRange { frame, frames: self.frames.len() })?;
        let expected = self.channel_count();
        if values.len() < expected {
            return Err(BvhError::FrameLength { frame, expected, found: values.len() });
        }
        Ok(self.pose_from_values(Some(values)))
    }

    /// The rest pose: rotations zero, translations at the `OFFSET`s.
    pub fn rest_pose(&self) -> Pose {
        self.pose_from_values(None)
    }

    /// Local transform of every joint for a frame's values (`None`: rest pose).
    fn pose_from_values(&self, values: Option<&[f64]>) -> Pose {
        let n = self.joints.len();
        let mut world: Vec<Isometry3<f64>> = Vec::with_capacity(n);
        let mut at = 0;
        for (index, joint) in self.joints.iter().enumerate() {
            let mut translation = joint.offset;
            let mut rotation = UnitQuaternion::identity();
            for channel in &joint.channels {
                let value = values.map_or(0.0, |v| v[at]);
                at += 1;
                match *channel {
                    Channel::Position(axis) => {
                        if values.is_some() {
                            translation[axis.index()] = value;
                        }
                    }
                    Channel::Rotation(axis) => {
                        let unit = match axis.index() {
                            0 => Vector3::x_axis(),
                            1 => Vector3::y_axis(),
                            _ => Vector3::z_axis(),
                        };
                        rotation *= UnitQuaternion::from_axis_angle(&unit, value.to_radians());
                    }
                }
            }
            let local =
                Isometry3::from_parts(Translation3::new(translation[0], translation[1], translation[2]), rotation);
            // Parents precede children in declaration order; a malformed hand-built parent index
            // that points forward is treated as a root rather than panicking.
            let global = match joint.parent {
                Some(p) if p < index => world[p] * local,
                _ => local,
            };
            world.push(global);
        }
        let positions: Vec<Vec3> = world.iter().map(|w| [w.translation.x, w.translation.y, w.translation.z]).collect();
        let end_sites = self
            .joints
            .iter()
            .zip(&world)
            .map(|(joint, w)| {
                joint.end_site.map(|e| {
                    let p = w.transform_point(&Point3::new(e[0], e[1], e[2]));
                    [p.x, p.y, p.z]
                })
            })
            .collect();
        Pose { world, positions, end_sites }
    }

    /// For every joint, whether it is free: it has a parent and its position channels move it
    /// further than 1 % of its `OFFSET` length from the `OFFSET` in some frame.
    pub fn free_joints(&self) -> Vec<bool> {
        let starts = self.channel_starts();
        self.joints
            .iter()
            .enumerate()
            .map(|(index, joint)| {
                if joint.parent.is_none() || !joint.channels.iter().any(|c| matches!(c, Channel::Position(_))) {
                    return false;
                }
                let tolerance = 0.01 * norm(joint.offset) + 1e-9;
                self.frames.iter().any(|values| {
                    let mut translation = joint.offset;
                    for (k, channel) in joint.channels.iter().enumerate() {
                        if let (Channel::Position(axis), Some(&v)) = (channel, values.get(starts[index] + k)) {
                            translation[axis.index()] = v;
                        }
                    }
                    norm(sub(translation, joint.offset)) > tolerance
                })
            })
            .collect()
    }
}

/// Where a bone ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoneEnd {
    /// At a child joint (its index).
    Joint(usize),
    /// At the joint's `End Site`.
    EndSite,
    /// A leaf joint with no (or a zero-length) end site: the bone continues the incoming bone's
    /// direction for half its length, so that hands, feet and heads get a body.
    Extension,
}

/// A rigid segment of the skeleton, in the rest pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Bone {
    /// The joint whose world transform moves the bone.
    pub joint: usize,
    /// Where it ends.
    pub end: BoneEnd,
    /// Rest-pose world position of the start (the joint).
    pub head: Vec3,
    /// Rest-pose world position of the end.
    pub tail: Vec3,
    /// The joint the bone blends toward at its head, across the joint: the parent of `joint`, if a
    /// bone joins the parent to `joint`.
    pub blend_head: Option<usize>,
    /// The joint the bone blends toward at its tail: the child joint, if it moves bones of its own.
    pub blend_tail: Option<usize>,
}

impl Bone {
    /// Rest-pose length.
    pub fn length(&self) -> f64 {
        norm(sub(self.tail, self.head))
    }
}

/// The bones of the skeleton in its rest pose, in joint order: one per (joint, child) pair whose
/// child is not free, one per non-zero end site, one extension per leaf without either; segments
/// shorter than 1e-9 × the longest `OFFSET` are dropped.
pub fn bones(bvh: &Bvh) -> Vec<Bone> {
    let rest = bvh.rest_pose();
    let free = bvh.free_joints();
    let n = bvh.joints.len();
    let longest = bvh
        .joints
        .iter()
        .map(|j| norm(j.offset))
        .chain(bvh.joints.iter().filter_map(|j| j.end_site.map(norm)))
        .fold(0.0, f64::max);
    let min_length = 1e-9 * longest.max(f64::MIN_POSITIVE);
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (index, joint) in bvh.joints.iter().enumerate() {
        if let Some(p) = joint.parent.filter(|&p| p < index) {
            children[p].push(index);
        }
    }
    // Segments first without blending; blend partners need to know which segments exist.
    let mut segments: Vec<(usize, BoneEnd, Vec3, Vec3)> = Vec::new();
    let mut incoming: Vec<Option<(Vec3, Vec3)>> = vec![None; n];
    for index in 0..n {
        let head = rest.positions[index];
        for &child in &children[index] {
            let tail = rest.positions[child];
            if !free[child] && norm(sub(tail, head)) > min_length {
                segments.push((index, BoneEnd::Joint(child), head, tail));
                incoming[child] = Some((head, tail));
            }
        }
        let end = rest.end_sites[index].filter(|&e| norm(sub(e, head)) > min_length);
        if let Some(tail) = end {
            segments.push((index, BoneEnd::EndSite, head, tail));
        } else if children[index].is_empty()
            && let Some((from, to)) = incoming[index]
        {
            let d = sub(to, from);
            segments.push((
                index,
                BoneEnd::Extension,
                head,
                [head[0] + 0.5 * d[0], head[1] + 0.5 * d[1], head[2] + 0.5 * d[2]],
            ));
        }
    }
    let mut moves_bones = vec![false; n];
    for s in &segments {
        moves_bones[s.0] = true;
    }
    segments
        .into_iter()
        .map(|(joint, end, head, tail)| Bone {
            joint,
            end,
            head,
            tail,
            blend_head: bvh.joints[joint].parent.filter(|_| incoming[joint].is_some()),
            blend_tail: match end {
                BoneEnd::Joint(c) if moves_bones[c] => Some(c),
                _ => None,
            },
        })
        .collect()
}

/// Size of the skeleton: the longest path along bones between two bone ends (head to toe or hand
/// to hand for a person). It does not depend on the pose.
pub fn skeleton_size(bones: &[Bone]) -> f64 {
    // Tree nodes: joints by index, plus one node per end site / extension tail.
    let mut nodes: Vec<usize> = Vec::new();
    let mut edges: Vec<(usize, usize, f64)> = Vec::new();
    let mut extra = usize::MAX;
    for bone in bones {
        let tail = match bone.end {
            BoneEnd::Joint(c) => c,
            _ => {
                extra -= 1;
                extra
            }
        };
        nodes.push(bone.joint);
        nodes.push(tail);
        edges.push((bone.joint, tail, bone.length()));
    }
    nodes.sort_unstable();
    nodes.dedup();
    let id = |x: usize| nodes.binary_search(&x).unwrap_or(0);
    let mut adjacency: Vec<Vec<(usize, f64)>> = vec![Vec::new(); nodes.len()];
    for &(a, b, w) in &edges {
        adjacency[id(a)].push((id(b), w));
        adjacency[id(b)].push((id(a), w));
    }
    // The bones form a forest: two farthest-point sweeps per component give its diameter.
    let farthest = |start: usize, seen: &mut Vec<bool>| -> (usize, f64) {
        let mut best = (start, 0.0);
        let mut stack = vec![(start, usize::MAX, 0.0)];
        while let Some((node, from, dist)) = stack.pop() {
            seen[node] = true;
            if dist > best.1 {
                best = (node, dist);
            }
            for &(next, w) in &adjacency[node] {
                if next != from {
                    stack.push((next, node, dist + w));
                }
            }
        }
        best
    };
    let mut seen = vec![false; nodes.len()];
    let mut size: f64 = 0.0;
    for start in 0..nodes.len() {
        if !seen[start] {
            let (far, _) = farthest(start, &mut seen);
            let (_, diameter) = farthest(far, &mut seen);
            size = size.max(diameter);
        }
    }
    size
}
