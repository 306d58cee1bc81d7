//! A character made of tubes around the bones of a skeleton ([`tube_character`],
//! [`build_tube_character`]), for skinning motion capture when the user gives no mesh.
//!
//! One closed tube per [`Bone`]: rings of `segments_around` vertices
//! from the bone's head to its tail, each end closed by a flat cap (a fan around a centre vertex).
//! Tubes meeting at a joint are **separate components**, not welded: welding tubes of different
//! directions and radii needs boolean surgery that adds nothing to strain, and the skinning makes
//! the end rings of two tubes at a joint move alike anyway.
//!
//! The character carries its own skinning weights, by position along the bone: a vertex belongs to
//! its bone's joint, except within a blend length of a joint, where it blends smoothly toward the
//! joint on the other side (half and half exactly at the joint, so both tubes agree there). Weights
//! by distance would be wrong here: in many rest poses (every rotation zero) limbs overlap in space.
//!
//! Does no skinning itself ([`crate::motion::skin`]) and no I/O.

use crate::math::{Vec3, cross, dot, norm, sub};
use crate::motion::MotionError;
use crate::motion::bvh::Bvh;
use crate::motion::skeleton::{Bone, bones, skeleton_size};

/// How fine and how thick the tubes are.
#[derive(Debug, Clone, PartialEq)]
pub struct TubeParams {
    /// Tube radius as a fraction of the skeleton size ([`skeleton_size`]: head to toe for a person).
    pub radius: f64,
    /// Vertices per ring (at least 3).
    pub segments_around: usize,
    /// Rings per length of one radius along the bone (ring spacing = radius / this).
    pub rings_per_radius: f64,
    /// Fewest rings per bone (at least 2), so that short bones still bend smoothly.
    pub min_rings: usize,
    /// Blend length on each side of a joint, in radii; capped at 0.45 × the bone length so that the
    /// two ends of a bone never overlap.
    pub blend_radii: f64,
}

impl Default for TubeParams {
    /// 6,336 triangles for the 22-joint Bandai Namco skeleton (21 tubes).
    fn default() -> Self {
        Self { radius: 0.03, segments_around: 16, rings_per_radius: 2.0, min_rings: 6, blend_radii: 1.5 }
    }
}

impl TubeParams {
    fn check(&self) -> Result<(), MotionError> {
        let mut problems = Vec::new();
        if !(self.radius.is_finite() && self.radius > 0.0) {
            problems.push(format!("radius {} must be a positive fraction of the skeleton size", self.radius));
        }
        if self.segments_around < 3 {
            problems.push(format!("segments_around {} must be at least 3", self.segments_around));
        }
        if !(self.rings_per_radius.is_finite() && self.rings_per_radius > 0.0) {
            problems.push(format!("rings_per_radius {} must be positive", self.rings_per_radius));
        }
        if self.min_rings < 2 {
            problems.push(format!("min_rings {} must be at least 2", self.min_rings));
        }
        if !(self.blend_radii.is_finite() && self.blend_radii >= 0.0) {
            problems.push(format!("blend_radii {} must be zero or positive", self.blend_radii));
        }
        if problems.is_empty() { Ok(()) } else { Err(MotionError::BadTubeParams(problems.join("; "))) }
    }
}

/// A tube character in the rest pose, with its skinning weights.
#[derive(Debug, Clone, PartialEq)]
pub struct TubeCharacter {
    /// Rest-pose vertex positions.
    pub positions: Vec<Vec3>,
    /// Triangles, counter-clockwise seen from outside.
    pub faces: Vec<[u32; 3]>,
    /// Per vertex, `(joint, weight)` pairs with positive weights summing to 1.
    pub weights: Vec<Vec<(usize, f64)>>,
    /// Per vertex, the index (into [`bones`]) of the bone whose tube it belongs to.
    pub bone_of_vertex: Vec<usize>,
    /// The bones the tubes were built around.
    pub bones: Vec<Bone>,
    /// Tube radius in file units.
    pub radius: f64,
}

/// The tube character's rest positions and faces (see [`build_tube_character`] for the weights).
pub fn tube_character(bvh: &Bvh, params: &TubeParams) -> Result<(Vec<Vec3>, Vec<[u32; 3]>), MotionError> {
    let character = build_tube_character(bvh, params)?;
    Ok((character.positions, character.faces))
}

/// Builds one capped tube per bone in the rest pose, with weights by position along the bone.
pub fn build_tube_character(bvh: &Bvh, params: &TubeParams) -> Result<TubeCharacter, MotionError> {
    params.check()?;
    let bones = bones(bvh);
    if bones.is_empty() {
        return Err(MotionError::NoBones);
    }
    let radius = params.radius * skeleton_size(&bones);
    let around = params.segments_around;
    let mut positions = Vec::new();
    let mut faces = Vec::new();
    let mut weights = Vec::new();
    let mut bone_of_vertex = Vec::new();
    for (bone_index, bone) in bones.iter().enumerate() {
        let length = bone.length();
        let axis = scale(sub(bone.tail, bone.head), 1.0 / length);
        let (e1, e2) = perpendicular_basis(axis);
        let rings = params.min_rings.max((length / radius * params.rings_per_radius).ceil() as usize + 1);
        let blend = (params.blend_radii * radius).min(0.45 * length);
        let base = positions.len() as u32;
        let vertex_weights = |t: f64| bone_weights(bone, t, length, blend);
        for k in 0..rings {
            let t = length * k as f64 / (rings - 1) as f64;
            let centre = add(bone.head, scale(axis, t));
            let w = vertex_weights(t);
            for j in 0..around {
                let angle = std::f64::consts::TAU * j as f64 / around as f64;
                let offset = add(scale(e1, radius * angle.cos()), scale(e2, radius * angle.sin()));
                positions.push(add(centre, offset));
                weights.push(w.clone());
                bone_of_vertex.push(bone_index);
            }
        }
        let ring = |k: usize, j: usize| base + (k * around + j % around) as u32;
        for k in 0..rings - 1 {
            for j in 0..around {
                faces.push([ring(k, j), ring(k, j + 1), ring(k + 1, j)]);
                faces.push([ring(k, j + 1), ring(k + 1, j + 1), ring(k + 1, j)]);
            }
        }
        // Caps: centre vertices carry the weights of their ring.
        let head_centre = positions.len() as u32;
        positions.push(bone.head);
        weights.push(vertex_weights(0.0));
        bone_of_vertex.push(bone_index);
        let tail_centre = positions.len() as u32;
        positions.push(bone.tail);
        weights.push(vertex_weights(length));
        bone_of_vertex.push(bone_index);
        for j in 0..around {
            faces.push([head_centre, ring(0, j + 1), ring(0, j)]);
            faces.push([tail_centre, ring(rings - 1, j), ring(rings - 1, j + 1)]);
        }
    }
    Ok(TubeCharacter { positions, faces, weights, bone_of_vertex, bones, radius })
}

/// Weights of a point at distance `t` from the head of `bone` along it.
fn bone_weights(bone: &Bone, t: f64, length: f64, blend: f64) -> Vec<(usize, f64)> {
    // Half-and-half at the joint, falling smoothly (C¹) to zero one blend length away.
    let toward =
        |distance: f64| if blend > 0.0 && distance < blend { 0.5 * (1.0 - smoothstep(distance / blend)) } else { 0.0 };
    let mut out = Vec::with_capacity(3);
    let head = bone.blend_head.map_or(0.0, |_| toward(t));
    let tail = bone.blend_tail.map_or(0.0, |_| toward(length - t));
    out.push((bone.joint, 1.0 - head - tail));
    if let (Some(j), true) = (bone.blend_head, head > 0.0) {
        out.push((j, head));
    }
    if let (Some(j), true) = (bone.blend_tail, tail > 0.0) {
        out.push((j, tail));
    }
    out
}

/// `3x² − 2x³` on `[0, 1]`.
pub(crate) fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Two unit vectors with `e1 × e2 = axis`, chosen deterministically from the axis.
fn perpendicular_basis(axis: Vec3) -> (Vec3, Vec3) {
    // The coordinate axis least aligned with the bone gives a well-conditioned cross product.
    let abs = [axis[0].abs(), axis[1].abs(), axis[2].abs()];
    let pick = if abs[0] <= abs[1] && abs[0] <= abs[2] {
        [1.0, 0.0, 0.0]
    } else if abs[1] <= abs[2] {
        [0.0, 1.0, 0.0]
    } else {
        [0.0, 0.0, 1.0]
    };
    let e1 = cross(axis, pick);
    let e1 = scale(e1, 1.0 / norm(e1));
    let e2 = cross(axis, e1);
    debug_assert!((dot(cross(e1, e2), axis) - 1.0).abs() < 1e-9);
    (e1, e2)
}

fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
