//! Retargeting a BVH motion onto a glTF character's skeleton by joint names (`synth skin --mesh X.gltf`).
//!
//! Mapping: a glTF joint takes the BVH joint of the same normalised name, else of the same entry of
//! [`COMMON_JOINTS`] (a table of common names: Mixamo, CMU, Bandai Namco, Blender rigs, the Khronos Fox),
//! unless a map file names its BVH joint explicitly (lines `GLTF_JOINT BVH_JOINT`, `#` comments; it wins
//! over the table). Normalising lowercases, drops a `mixamorig`/`b_`/`bip01`/`def-`/`j_` prefix and a
//! trailing `_NN` index, keeps letters and digits, and reads a side as `left`/`right` (`_L`, `.l`, `Left`).
//!
//! What it does: every mapped glTF joint turns in world space as its BVH joint turns away from the BVH
//! rest pose (`R(t) = D_bvh(t) · R_rest`, where `D_bvh(t)` is the BVH joint's world rotation, identity
//! at rest); an unmapped joint keeps its local rest rotation (it follows its parent). The glTF joint mapped
//! to the BVH hips (or the first mapped joint) also moves by the BVH hips' displacement, scaled by the ratio
//! of the two skeletons' hip heights. The character is then skinned by its own weights, so frames are
//! the welded glTF mesh.
//!
//! What it does not do: it does not correct rest poses that differ (a T-pose capture on an A-pose
//! character keeps the difference in every frame), bone lengths (only the root translation is scaled),
//! foot contacts, or axis conventions (both files are taken as Y-up, facing +Z, as their specifications
//! say). A quadruped (the Fox) driven by a biped capture moves, but not like an animal.

use std::collections::HashMap;

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use super::bvh::Bvh;
use crate::gltf::animate::{Local, Pose, Scene};
use crate::math::Vec3;

/// Common joint names, by part: the first is the canonical name, the rest are aliases (normalised,
/// side removed).
pub const COMMON_JOINTS: &[&[&str]] = &[
    &["hips", "hip", "pelvis"],
    &["spine", "spine01", "spine1", "abdomen", "lowerback"],
    &["chest", "spine02", "spine2", "upperchest", "thorax"],
    &["neck", "neck1", "neck01"],
    &["head"],
    &["shoulder", "clavicle", "collar"],
    &["upperarm", "arm", "humerus"],
    &["forearm", "lowerarm", "elbow"],
    &["hand", "wrist"],
    &["upperleg", "upleg", "thigh", "leg01", "femur"],
    &["lowerleg", "leg", "leg02", "shin", "calf", "knee"],
    &["foot", "foot01", "ankle"],
    &["toe", "toes", "toebase", "foot02"],
];

/// A joint name reduced for matching: (side, part) where side is `""`, `"left"` or `"right"`.
pub fn normalise_joint_name(name: &str) -> (String, String) {
    let mut s = name.to_ascii_lowercase();
    for prefix in ["mixamorig:", "mixamorig_", "mixamorig", "bip01 ", "bip01_", "def-", "b_", "j_"] {
        if let Some(rest) = s.strip_prefix(prefix) {
            s = rest.to_owned();
            break;
        }
    }
    // A trailing `_NN` index (the Fox's `b_Spine01_02`).
    if let Some(i) = s.rfind('_')
        && s[i + 1..].chars().all(|c| c.is_ascii_digit())
        && i + 1 < s.len()
    {
        s.truncate(i);
    }
    let mut side = "";
    for (suffix, which) in [("_l", "left"), (".l", "left"), ("_r", "right"), (".r", "right")] {
        if let Some(rest) = s.strip_suffix(suffix) {
            s = rest.to_owned();
            side = which;
        }
    }
    let mut part: String = s.chars().filter(|c| c.is_ascii_alphanumeric()).collect();
    if side.is_empty() {
        for which in ["left", "right"] {
            if let Some(rest) = part.strip_prefix(which) {
                part = rest.to_owned();
                side = which;
                break;
            }
        }
    }
    (side.to_owned(), part)
}

fn canonical(name: &str) -> Option<(String, &'static str)> {
    let (side, part) = normalise_joint_name(name);
    COMMON_JOINTS.iter().find(|aliases| aliases.contains(&part.as_str())).map(|a| (side, a[0]))
}

/// Why a character cannot be retargeted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RetargetError {
    /// A line of the map file is not `GLTF_JOINT BVH_JOINT` or names an unknown joint.
    #[error("{origin}:{line}: {reason}")]
    Map {
        /// The map file.
        origin: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// No glTF joint found a BVH joint.
    #[error(
        "no glTF joint matches a BVH joint by name; give a --map FILE (lines `GLTF_JOINT BVH_JOINT`). glTF joints: {gltf}; BVH joints: {bvh}"
    )]
    NothingMapped {
        /// glTF joint names.
        gltf: String,
        /// BVH joint names.
        bvh: String,
    },
    /// The character has no skin.
    #[error("the glTF character has no skin to retarget onto")]
    NoSkin,
}

/// glTF joint (node index) → BVH joint (index).
#[derive(Debug, Clone, PartialEq)]
pub struct JointMap {
    /// Pairs, in glTF hierarchy order.
    pub pairs: Vec<(usize, usize)>,
}

/// Parses a map file's text: `GLTF_JOINT BVH_JOINT` per line, `#` starts a comment.
pub fn parse_map(text: &str, origin: &str) -> Result<Vec<(String, String)>, RetargetError> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut words = line.split_whitespace();
        match (words.next(), words.next(), words.next()) {
            (Some(g), Some(b), None) => out.push((g.to_owned(), b.to_owned())),
            _ => {
                return Err(RetargetError::Map {
                    origin: origin.into(),
                    line: i + 1,
                    reason: format!("expected `GLTF_JOINT BVH_JOINT`, found {line:?}"),
                });
            }
        }
    }
    Ok(out)
}

impl JointMap {
    /// Maps the skin joints of `scene` to joints of `bvh`: `explicit` pairs (names) first, then equal
    /// normalised names, then [`COMMON_JOINTS`]. A BVH joint drives at most one glTF joint.
    pub fn build(scene: &Scene, bvh: &Bvh, explicit: &[(String, String)], origin: &str) -> Result<Self, RetargetError> {
        let joints: Vec<usize> = scene.skin_joints().flatten().copied().collect();
        if joints.is_empty() {
            return Err(RetargetError::NoSkin);
        }
        let names = scene.node_names();
        let mut chosen: HashMap<usize, usize> = HashMap::new();
        let mut used = vec![false; bvh.joints.len()];
        for (line, (g, b)) in explicit.iter().enumerate() {
            let gi = joints.iter().copied().find(|&j| names[j] == *g);
            let bi = bvh.joint_index(b);
            match (gi, bi) {
                (Some(gi), Some(bi)) => {
                    chosen.insert(gi, bi);
                    used[bi] = true;
                }
                _ => {
                    return Err(RetargetError::Map {
                        origin: origin.into(),
                        line: line + 1,
                        reason: format!("{g:?} is not a joint of the character or {b:?} not one of the BVH"),
                    });
                }
            }
        }
        let bvh_norm: Vec<(String, String)> = bvh.joints.iter().map(|j| normalise_joint_name(&j.name)).collect();
        let bvh_canon: Vec<Option<(String, &str)>> = bvh.joints.iter().map(|j| canonical(&j.name)).collect();
        for &g in scene.hierarchy_order().iter().filter(|g| joints.contains(g)) {
            if chosen.contains_key(&g) {
                continue;
            }
            let norm = normalise_joint_name(&names[g]);
            let canon = canonical(&names[g]);
            let found = (0..bvh.joints.len()).find(|&b| !used[b] && bvh_norm[b] == norm).or_else(|| {
                canon
                    .as_ref()
                    .and_then(|c| (0..bvh.joints.len()).find(|&b| !used[b] && bvh_canon[b].as_ref() == Some(c)))
            });
            if let Some(b) = found {
                chosen.insert(g, b);
                used[b] = true;
            }
        }
        if chosen.is_empty() {
            return Err(RetargetError::NothingMapped {
                gltf: joints.iter().map(|&j| names[j].as_str()).collect::<Vec<_>>().join(", "),
                bvh: bvh.joints.iter().map(|j| j.name.as_str()).collect::<Vec<_>>().join(", "),
            });
        }
        let pairs = scene.hierarchy_order().iter().filter_map(|g| chosen.get(g).map(|&b| (*g, b))).collect();
        Ok(Self { pairs })
    }
}

/// Rotation part of a matrix with its (per-column) scale removed.
fn rotation_of(m: &Matrix3<f64>) -> UnitQuaternion<f64> {
    let mut r = *m;
    for mut c in r.column_iter_mut() {
        let n = c.norm();
        if n > 0.0 {
            c /= n;
        }
    }
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r))
}

/// A BVH motion bound to a glTF character by a [`JointMap`].
#[derive(Debug, Clone)]
pub struct Retarget {
    map: JointMap,
    /// glTF rest world rotations per node.
    rest_world: Vec<UnitQuaternion<f64>>,
    /// (glTF node, BVH joint) that carries the translation, and the scale from BVH to glTF units.
    root: (usize, usize, f64),
    rest_bvh_root: Vector3<f64>,
}

impl Retarget {
    /// Prepares `scene` for `bvh` with `map`.
    pub fn new(scene: &Scene, bvh: &Bvh, map: JointMap) -> Self {
        let rest = scene.rest_pose();
        let globals = scene.globals(rest);
        let rest_world: Vec<_> =
            globals.iter().map(|g| rotation_of(&g.fixed_view::<3, 3>(0, 0).into_owned())).collect();
        let hips = map
            .pairs
            .iter()
            .copied()
            .find(|&(_, b)| canonical(&bvh.joints[b].name).is_some_and(|c| c.1 == "hips"))
            .unwrap_or(map.pairs[0]);
        let bvh_rest = bvh.rest_pose();
        let bvh_min = bvh_rest.positions.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
        let joints: Vec<usize> = scene.skin_joints().flatten().copied().collect();
        let gltf_min = joints.iter().map(|&j| globals[j][(1, 3)]).fold(f64::INFINITY, f64::min);
        let (gh, bh) = (globals[hips.0][(1, 3)] - gltf_min, bvh_rest.positions[hips.1][1] - bvh_min);
        let scale = if gh > 0.0 && bh > 0.0 { gh / bh } else { 1.0 };
        let rest_bvh_root = Vector3::from(bvh_rest.positions[hips.1]);
        Self { map, rest_world, root: (hips.0, hips.1, scale), rest_bvh_root }
    }

    /// The joint map.
    pub fn map(&self) -> &JointMap {
        &self.map
    }

    /// The character's pose for BVH frame `frame`.
    pub fn pose(&self, scene: &Scene, bvh: &Bvh, frame: usize) -> Result<Pose, super::bvh::BvhError> {
        let bvh_pose = bvh.pose(frame)?;
        let mut pose = scene.rest_pose().clone();
        let target: HashMap<usize, UnitQuaternion<f64>> =
            self.map.pairs.iter().map(|&(g, b)| (g, bvh_pose.world[b].rotation * self.rest_world[g])).collect();
        let mut world = self.rest_world.clone();
        for &i in scene.hierarchy_order() {
            let parent = scene.parents()[i].map_or_else(UnitQuaternion::identity, |p| world[p]);
            match (&mut pose.locals[i], target.get(&i)) {
                (Local::Trs(trs), Some(w)) => {
                    trs.rotation = parent.inverse() * w;
                    world[i] = *w;
                }
                (local, _) => world[i] = parent * rotation_of(&local.matrix().fixed_view::<3, 3>(0, 0).into_owned()),
            }
        }
        let (g, b, scale) = self.root;
        let delta = (Vector3::from(bvh_pose.positions[b]) - self.rest_bvh_root) * scale;
        let parent_linear = match scene.parents()[g] {
            Some(p) => scene.globals(scene.rest_pose())[p].fixed_view::<3, 3>(0, 0).into_owned(),
            None => Matrix3::identity(),
        };
        if let (Local::Trs(trs), Some(inv)) = (&mut pose.locals[g], parent_linear.try_inverse()) {
            trs.translation += inv * delta;
        }
        Ok(pose)
    }

    /// Positions of the welded character for every `every`-th BVH frame.
    pub fn frames(&self, scene: &Scene, bvh: &Bvh, every: usize) -> Result<Vec<Vec<Vec3>>, super::MotionError> {
        if every == 0 {
            return Err(super::MotionError::EveryZero);
        }
        let mut out = Vec::new();
        for f in (0..bvh.frames.len()).step_by(every) {
            let pose = self.pose(scene, bvh, f)?;
            let mut positions = Vec::new();
            scene.deform(&pose, &mut positions);
            out.push(positions);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_normalise_across_conventions() {
        assert_eq!(normalise_joint_name("b_LeftUpperArm_09"), ("left".into(), "upperarm".into()));
        assert_eq!(normalise_joint_name("UpperArm_L"), ("left".into(), "upperarm".into()));
        assert_eq!(normalise_joint_name("mixamorig:RightForeArm"), ("right".into(), "forearm".into()));
        assert_eq!(normalise_joint_name("b_Spine01_02"), ("".into(), "spine01".into()));
        assert_eq!(canonical("LeftUpLeg"), Some(("left".into(), "upperleg")));
        assert_eq!(canonical("b_LeftLeg01_015"), Some(("left".into(), "upperleg")));
        assert_eq!(canonical("LowerLeg_R"), Some(("right".into(), "lowerleg")));
        assert_eq!(canonical("b_Hip_01"), Some(("".into(), "hips")));
        assert_eq!(canonical("b_Tail01_012"), None);
    }

    #[test]
    fn map_file_lines() {
        let m = parse_map("# comment\nb_Hip_01 Hips\n\n  tail  Spine # why\n", "m.txt").unwrap();
        assert_eq!(m, [("b_Hip_01".into(), "Hips".into()), ("tail".into(), "Spine".into())]);
        let e = parse_map("a b c\n", "m.txt").unwrap_err().to_string();
        assert!(e.starts_with("m.txt:1:"), "{e}");
    }
}
