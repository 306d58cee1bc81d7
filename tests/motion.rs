//! Tests of the motion tools: BVH parsing (a hand-written skeleton, malformed files with their line
//! numbers), forward kinematics (hand-computed poses, and a property against a plain matrix
//! implementation), skinning (rest pose, rigid root motion, a bent elbow), key-pose interpolation,
//! and, when `../shared/data` is present, every Bandai Namco take parsed and skinned.
//!
//! Strain here is computed by a small deformation-gradient helper written for the tests (DESIGN
//! §2.2), independent of the crate's strain module.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use proptest::prelude::*;
use strainmatch::math::Vec3;
use strainmatch::motion::MotionError;
use strainmatch::motion::bvh::{Axis, Bvh, BvhError, Channel, parse_bvh, read_bvh};
use strainmatch::motion::character::{TubeParams, build_tube_character, tube_character};
use strainmatch::motion::interpolate::interpolate_poses;
use strainmatch::motion::skeleton::{BoneEnd, bones, skeleton_size};
use strainmatch::motion::skin::{BindPose, SkinBinding, SkinParams, skin_sequence};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/motion").join(name)
}

fn arm() -> Bvh {
    read_bvh(data("arm.bvh")).expect("arm.bvh parses")
}

fn close(a: Vec3, b: Vec3, tol: f64) -> bool {
    (0..3).all(|k| (a[k] - b[k]).abs() <= tol)
}

fn assert_close(a: Vec3, b: Vec3, tol: f64, what: &str) {
    assert!(close(a, b, tol), "{what}: {a:?} vs expected {b:?}");
}

// ---------------------------------------------------------------------------------------------
// Strain helper (DESIGN §2.2), written independently for the tests.

fn excess_strain(v: [Vec3; 3], w: [Vec3; 3]) -> f64 {
    let frame = |p: [Vec3; 3]| {
        let a = Vector3::from(p[0]);
        let e1 = Vector3::from(p[1]) - a;
        let e2 = Vector3::from(p[2]) - a;
        let n = e1.cross(&e2);
        let e3 = n / n.norm().sqrt();
        Matrix3::from_columns(&[e1, e2, e3])
    };
    let v = frame(v);
    let w = frame(w);
    let f = w * v.try_inverse().expect("non-degenerate test triangle");
    let eig = (f.transpose() * f).symmetric_eigenvalues();
    let max = eig.max();
    let min = eig.min();
    max + 1.0 / min - 2.0
}

fn triangle_strains(faces: &[[u32; 3]], before: &[Vec3], after: &[Vec3]) -> Vec<f64> {
    faces
        .iter()
        .map(|t| {
            let get = |p: &[Vec3]| [p[t[0] as usize], p[t[1] as usize], p[t[2] as usize]];
            excess_strain(get(before), get(after))
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// BVH parsing

#[test]
fn hand_written_file_parses_to_the_expected_skeleton() {
    let bvh = arm();
    let names: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, ["Shoulder", "Elbow", "Wrist"]);
    let parents: Vec<Option<usize>> = bvh.joints.iter().map(|j| j.parent).collect();
    assert_eq!(parents, [None, Some(0), Some(1)]);
    let offsets: Vec<Vec3> = bvh.joints.iter().map(|j| j.offset).collect();
    assert_eq!(offsets, [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [8.0, 0.0, 0.0]]);
    use Axis::*;
    use Channel::*;
    assert_eq!(bvh.joints[0].channels, [Position(X), Position(Y), Position(Z), Rotation(Z), Rotation(X), Rotation(Y)]);
    assert_eq!(bvh.joints[1].channels, [Rotation(X), Rotation(Y), Rotation(Z)]);
    assert_eq!(bvh.joints[2].channels, [Rotation(Y), Rotation(Z), Rotation(X)]);
    assert_eq!(bvh.joints.iter().map(|j| j.end_site).collect::<Vec<_>>(), [None, None, Some([3.0, 0.0, 0.0])]);
    assert_eq!(bvh.frame_time, 0.04);
    assert_eq!(bvh.frames.len(), 4);
    assert_eq!(bvh.frames[1], [1.0, 2.0, 3.0, 90.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(bvh.channel_starts(), [0, 6, 9]);
}

#[test]
fn several_roots_glued_braces_mixed_case_and_blank_lines_parse() {
    let text = std::fs::read_to_string(data("two_roots.bvh")).unwrap();
    let bvh = parse_bvh(&text, "two_roots.bvh").unwrap();
    assert_eq!(bvh.joints.len(), 3);
    assert_eq!(bvh.joints[1].parent, None);
    assert_eq!(bvh.joints[2].parent, Some(1));
    assert_eq!(bvh.joints[2].name, "C");
    assert_eq!(bvh.joints[1].channels, [Channel::Rotation(Axis::Y)]);
    assert_eq!(bvh.joints[2].channels, []);
    assert_eq!(bvh.frames, [vec![1.5, -2.0, 0.3, 90.0], vec![0.0, 0.0, 0.0, -90.0]]);
    // B turns +90° about Y: its child at local (0,0,2) goes to (5,0,0) + Ry(90)·(0,0,2) = (7,0,0).
    let pose = bvh.pose(0).unwrap();
    assert_close(pose.positions[0], [1.5, -2.0, 0.3], 1e-12, "A");
    assert_close(pose.end_sites[0].unwrap(), [1.5, -1.0, 0.3], 1e-12, "A end site");
    assert_close(pose.positions[2], [7.0, 0.0, 0.0], 1e-12, "C at +90");
    assert_close(bvh.pose(1).unwrap().positions[2], [3.0, 0.0, 0.0], 1e-12, "C at -90");
}

fn parse_bad(name: &str) -> BvhError {
    let text = std::fs::read_to_string(data(&format!("bad/{name}"))).unwrap();
    parse_bvh(&text, name).expect_err(name)
}

#[test]
fn malformed_files_give_errors_with_line_numbers() {
    let o = |s: &str| s.to_string();
    let cases: Vec<(&str, BvhError)> = vec![
        (
            "unknown_channel.bvh",
            BvhError::UnknownChannel { origin: o("unknown_channel.bvh"), line: 9, name: o("Wrotation") },
        ),
        (
            "bad_offset.bvh",
            BvhError::BadNumber { origin: o("bad_offset.bvh"), line: 8, token: o("-5,0"), context: o("OFFSET y") },
        ),
        (
            "unclosed.bvh",
            BvhError::UnexpectedEnd {
                origin: o("unclosed.bvh"),
                line: 11,
                expected: o("\"JOINT\", \"End Site\" or \"}\""),
            },
        ),
        (
            "misspelt_joint.bvh",
            BvhError::Unexpected {
                origin: o("misspelt_joint.bvh"),
                line: 6,
                expected: o("\"JOINT\", \"End Site\" or \"}\""),
                found: o("JIONT"),
            },
        ),
        (
            "short_frame.bvh",
            BvhError::FrameValueCount { origin: o("short_frame.bvh"), line: 17, frame: 2, expected: 6, found: 5 },
        ),
        ("frame_count.bvh", BvhError::FrameCount { origin: o("frame_count.bvh"), line: 8, declared: 3, found: 2 }),
        (
            "bad_frame_value.bvh",
            BvhError::BadNumber { origin: o("bad_frame_value.bvh"), line: 11, token: o("nan"), context: o("frame 1") },
        ),
        ("zero_frame_time.bvh", BvhError::BadFrameTime { origin: o("zero_frame_time.bvh"), line: 9, value: 0.0 }),
        ("no_motion.bvh", BvhError::UnexpectedEnd { origin: o("no_motion.bvh"), line: 6, expected: o("\"MOTION\"") }),
        (
            "duplicate_channel.bvh",
            BvhError::DuplicateChannel {
                origin: o("duplicate_channel.bvh"),
                line: 6,
                joint: o("Hips"),
                name: o("Zrotation"),
            },
        ),
        (
            "missing_frames_header.bvh",
            BvhError::Unexpected {
                origin: o("missing_frames_header.bvh"),
                line: 8,
                expected: o("\"Frames: N\""),
                found: o("Frame Time: 0.1"),
            },
        ),
    ];
    let listed: Vec<String> = {
        let mut v: Vec<String> = std::fs::read_dir(data("bad"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    let mut named: Vec<String> = cases.iter().map(|(n, _)| n.to_string()).collect();
    named.sort();
    assert_eq!(listed, named, "every malformed fixture has an expected error");
    for (name, expected) in cases {
        let err = parse_bad(name);
        assert_eq!(err, expected, "{name}");
        let message = err.to_string();
        assert!(message.starts_with(&format!("{name}:")), "{message}");
    }
}

#[test]
fn empty_and_truncated_text_are_errors_not_panics() {
    for text in ["", "HIERARCHY", "HIERARCHY\nROOT", "HIERARCHY\nROOT a {", "HIERARCHY\nROOT a { OFFSET 1 2", "MOTION"]
    {
        assert!(parse_bvh(text, "t.bvh").is_err(), "{text:?}");
    }
    let err = read_bvh(data("does-not-exist.bvh")).unwrap_err();
    assert!(matches!(err, BvhError::Io { .. }), "{err}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// Truncated or corrupted files give an error or a usable skeleton, never a panic.
    #[test]
    fn corrupted_files_never_panic(cut in 0usize..600, at in 0usize..600, junk in "[ {}a-zA-Z0-9.:-]{0,8}") {
        let text = std::fs::read_to_string(data("arm.bvh")).unwrap();
        let cut = cut.min(text.len());
        let at = at.min(cut);
        let corrupted = format!("{}{}{}", &text[..at], junk, &text[at..cut]);
        for candidate in [&text[..cut], corrupted.as_str()] {
            if let Ok(bvh) = parse_bvh(candidate, "fuzz.bvh") {
                for frame in 0..bvh.frames.len() {
                    prop_assert!(bvh.pose(frame).is_ok());
                }
                let _ = skin_sequence(&bvh, None, 1);
            }
        }
    }
}

#[test]
fn absurdly_deep_nesting_is_an_error() {
    let mut text = String::from("HIERARCHY\n");
    for j in 0..1000 {
        text += &format!("{} j{j} {{ OFFSET 0 1 0\n", if j == 0 { "ROOT" } else { "JOINT" });
    }
    assert!(matches!(parse_bvh(&text, "deep.bvh"), Err(BvhError::TooDeep { line: 258, max: 256, .. })));
}

// ---------------------------------------------------------------------------------------------
// Forward kinematics

#[test]
fn forward_kinematics_of_known_poses() {
    let bvh = arm();
    // Frame 0: all zero, identical to the rest pose.
    let rest = bvh.rest_pose();
    assert_eq!(rest.positions, [[0.0; 3], [10.0, 0.0, 0.0], [18.0, 0.0, 0.0]]);
    let p0 = bvh.pose(0).unwrap();
    for j in 0..3 {
        assert_close(p0.positions[j], rest.positions[j], 1e-12, "frame 0");
    }
    // Frame 1: root at (1,2,3), turned 90° about Z (x → y).
    let p1 = bvh.pose(1).unwrap();
    assert_close(p1.positions[0], [1.0, 2.0, 3.0], 1e-12, "root");
    assert_close(p1.positions[1], [1.0, 12.0, 3.0], 1e-12, "elbow");
    assert_close(p1.positions[2], [1.0, 20.0, 3.0], 1e-12, "wrist");
    assert_close(p1.end_sites[2].unwrap(), [1.0, 23.0, 3.0], 1e-12, "fingertip");
    // Frame 2: elbow bent 90° about Z (its third channel).
    let p2 = bvh.pose(2).unwrap();
    assert_close(p2.positions[1], [10.0, 0.0, 0.0], 1e-12, "elbow");
    assert_close(p2.positions[2], [10.0, 8.0, 0.0], 1e-12, "wrist");
    assert_close(p2.end_sites[2].unwrap(), [10.0, 11.0, 0.0], 1e-12, "fingertip");
    // Frame 3: root Zrotation 90 then Xrotation 90, intrinsic: R = Rz·Rx, so the elbow offset
    // (10,0,0) goes to Rz·(10,0,0) = (0,10,0). The extrinsic reading Rx·Rz would give (0,0,10).
    let p3 = bvh.pose(3).unwrap();
    assert_close(p3.positions[1], [0.0, 10.0, 0.0], 1e-12, "intrinsic order");
    assert!(matches!(bvh.pose(4), Err(BvhError::FrameOutOfRange { frame: 4, frames: 4 })));
}

fn rotation_matrix(axis: Axis, degrees: f64) -> Matrix3<f64> {
    let (s, c) = degrees.to_radians().sin_cos();
    match axis {
        Axis::X => Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c),
        Axis::Y => Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c),
        Axis::Z => Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
    }
}

/// Plain FK of a chain of joints, each listing the rotation channels in `orders[j]`.
fn plain_chain_positions(offsets: &[Vec3], orders: &[[Axis; 3]], angles: &[[f64; 3]], root: Vec3) -> Vec<Vec3> {
    let mut rotation = Matrix3::identity();
    let mut position = Vector3::from(root);
    let mut out = Vec::new();
    for j in 0..offsets.len() {
        if j > 0 {
            position += rotation * Vector3::from(offsets[j]);
        }
        out.push([position.x, position.y, position.z]);
        for k in 0..3 {
            rotation *= rotation_matrix(orders[j][k], angles[j][k]);
        }
    }
    out
}

fn axis_strategy() -> impl Strategy<Value = [Axis; 3]> {
    prop_oneof![
        Just([Axis::X, Axis::Y, Axis::Z]),
        Just([Axis::X, Axis::Z, Axis::Y]),
        Just([Axis::Y, Axis::X, Axis::Z]),
        Just([Axis::Y, Axis::Z, Axis::X]),
        Just([Axis::Z, Axis::X, Axis::Y]),
        Just([Axis::Z, Axis::Y, Axis::X]),
    ]
}

fn chain_bvh(offsets: &[Vec3], orders: &[[Axis; 3]]) -> String {
    let name = |a: Axis| match a {
        Axis::X => "Xrotation",
        Axis::Y => "Yrotation",
        Axis::Z => "Zrotation",
    };
    let mut text = String::from("HIERARCHY\n");
    for (j, (o, order)) in offsets.iter().zip(orders).enumerate() {
        let kind = if j == 0 { "ROOT" } else { "JOINT" };
        let position = if j == 0 { "6 Xposition Yposition Zposition" } else { "3" };
        text += &format!(
            "{kind} j{j}\n{{\nOFFSET {} {} {}\nCHANNELS {position} {} {} {}\n",
            o[0],
            o[1],
            o[2],
            name(order[0]),
            name(order[1]),
            name(order[2])
        );
    }
    text += "End Site\n{\nOFFSET 1 0 0\n}\n";
    text += &"}\n".repeat(offsets.len());
    text
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// FK equals a plain product of 3×3 rotation matrices for random chains, channel orders and angles.
    #[test]
    fn forward_kinematics_matches_plain_matrices(
        offsets in prop::collection::vec(prop::array::uniform3(-5.0f64..5.0), 1..5),
        orders in prop::collection::vec(axis_strategy(), 5),
        angles in prop::collection::vec(prop::array::uniform3(-180.0f64..180.0), 5),
        root in prop::array::uniform3(-10.0f64..10.0),
    ) {
        let n = offsets.len();
        let mut text = chain_bvh(&offsets, &orders[..n]);
        let mut values = vec![root[0], root[1], root[2]];
        for a in &angles[..n] {
            values.extend_from_slice(a);
        }
        let line: Vec<String> = values.iter().map(|v| format!("{v:e}")).collect();
        text += &format!("MOTION\nFrames: 1\nFrame Time: 0.1\n{}\n", line.join(" "));
        let bvh = parse_bvh(&text, "chain.bvh").unwrap();
        let pose = bvh.pose(0).unwrap();
        let expected = plain_chain_positions(&offsets, &orders[..n], &angles[..n], root);
        prop_assert_eq!(expected.len(), n);
        for (j, (got, want)) in pose.positions.iter().zip(&expected).enumerate() {
            prop_assert!(close(*got, *want, 1e-9), "joint {j}: {got:?} vs {want:?}");
        }
    }
}

#[test]
fn position_channels_replace_the_offset_and_free_joints_get_no_bone() {
    // A six-channel skeleton as exported by MotionBuilder: the hips' position channels carry the
    // world position (far from the OFFSET), the spine's repeat its OFFSET.
    let text = "HIERARCHY\nROOT floor\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
        JOINT hips\n{\nOFFSET 0 90 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
        JOINT spine\n{\nOFFSET 0 20 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
        End Site\n{\nOFFSET 0 30 0\n}\n}\n}\n}\n\
        MOTION\nFrames: 2\nFrame Time: 0.1\n\
        0 0 0 0 0 0 0 90 0 0 0 0 0 20 0 0 0 0\n\
        0 0 0 0 0 0 100 92 -50 0 0 0 0 20 0 0 0 0\n";
    let bvh = parse_bvh(text, "six.bvh").unwrap();
    let pose = bvh.pose(1).unwrap();
    assert_close(pose.positions[1], [100.0, 92.0, -50.0], 1e-12, "hips at their channels");
    assert_close(pose.positions[2], [100.0, 112.0, -50.0], 1e-12, "spine one OFFSET above, not two");
    assert_eq!(bvh.free_joints(), [false, true, false]);
    let bones = bones(&bvh);
    let ends: Vec<(usize, BoneEnd)> = bones.iter().map(|b| (b.joint, b.end)).collect();
    assert_eq!(ends, [(1, BoneEnd::Joint(2)), (2, BoneEnd::EndSite)], "no bone from the floor to the hips");
    assert_eq!(bones[0].blend_head, None);
    assert_eq!(bones[0].blend_tail, Some(2));
    assert_eq!(bones[1].blend_head, Some(1));
    assert!((skeleton_size(&bones) - 50.0).abs() < 1e-12);
}

// ---------------------------------------------------------------------------------------------
// Tube character and skinning

#[test]
fn tube_character_is_closed_and_sized_as_asked() {
    let bvh = arm();
    let params = TubeParams::default();
    let character = build_tube_character(&bvh, &params).unwrap();
    // Two bones (shoulder→elbow, elbow→wrist) and the wrist's end site.
    assert_eq!(character.bones.len(), 3);
    assert!((character.radius - 0.03 * 21.0).abs() < 1e-12);
    // Every edge of a closed tube is shared by exactly two triangles.
    let mut edges = std::collections::HashMap::new();
    for t in &character.faces {
        for k in 0..3 {
            let (a, b) = (t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3]));
            *edges.entry((a, b)).or_insert(0) += 1;
        }
    }
    assert!(edges.values().all(|&c| c == 2), "tubes are closed 2-manifolds");
    // Every ring vertex lies at the radius from its bone's axis.
    for (v, p) in character.positions.iter().enumerate() {
        let bone = &character.bones[character.bone_of_vertex[v]];
        let (a, b) = (Vector3::from(bone.head), Vector3::from(bone.tail));
        let x = Vector3::from(*p) - a;
        let axis = (b - a).normalize();
        let radial = (x - axis * x.dot(&axis)).norm();
        assert!(radial.abs() < 1e-9 || (radial - character.radius).abs() < 1e-9, "vertex {v} at {radial}");
    }
    // Outward orientation: the signed volume is positive and equals the sum of the cylinders'
    // (inscribed polygon prism) volumes.
    let volume: f64 = character
        .faces
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| Vector3::from(character.positions[i as usize]));
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum();
    let s = params.segments_around as f64;
    let polygon_area = 0.5 * s * character.radius.powi(2) * (std::f64::consts::TAU / s).sin();
    let expected: f64 = character.bones.iter().map(|b| b.length() * polygon_area).sum();
    assert!((volume - expected).abs() < 1e-9 * expected, "{volume} vs {expected}");
    let (positions, faces) = tube_character(&bvh, &params).unwrap();
    assert_eq!((positions, faces), (character.positions, character.faces));
    assert!(matches!(
        tube_character(&bvh, &TubeParams { segments_around: 2, ..TubeParams::default() }),
        Err(MotionError::BadTubeParams(_))
    ));
}

/// Rest positions, faces, and the tube character bound two ways (its own weights, by distance).
type Bound = (Vec<Vec3>, Vec<[u32; 3]>, Vec<(&'static str, SkinBinding)>);

fn bindings(bvh: &Bvh) -> Bound {
    let character = build_tube_character(bvh, &TubeParams::default()).unwrap();
    let own = SkinBinding::from_weights(bvh, &character.positions, &character.weights).unwrap();
    let by_distance = SkinBinding::bind(bvh, &character.positions, &SkinParams::default()).unwrap();
    (character.positions, character.faces, vec![("tube weights", own), ("distance weights", by_distance)])
}

#[test]
fn rest_pose_leaves_the_mesh_unchanged() {
    let bvh = arm();
    let (rest, _, bindings) = bindings(&bvh);
    for (name, binding) in &bindings {
        let deformed = binding.deform(&bvh.rest_pose()).unwrap();
        for (v, (a, b)) in deformed.iter().zip(&rest).enumerate() {
            assert_close(*a, *b, 1e-12, &format!("{name}, vertex {v}"));
        }
        for v in 0..binding.vertex_count() {
            let total: f64 = binding.weights(v).iter().map(|(_, w)| w).sum();
            assert!((total - 1.0).abs() < 1e-12, "{name}: weights of {v} sum to {total}");
        }
    }
}

fn with_frames(bvh: &Bvh, frames: Vec<Vec<f64>>) -> Bvh {
    Bvh { frames, ..bvh.clone() }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// A rigid motion of the root (the arm's joints held) moves the skinned mesh rigidly.
    #[test]
    fn rigid_root_motion_moves_the_mesh_rigidly(
        t in prop::array::uniform3(-50.0f64..50.0),
        r in prop::array::uniform3(-180.0f64..180.0),
    ) {
        let bvh = arm();
        let (rest, faces, bindings) = bindings(&bvh);
        let moved = with_frames(&bvh, vec![vec![t[0], t[1], t[2], r[0], r[1], r[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]);
        let pose = moved.pose(0).unwrap();
        for (name, binding) in &bindings {
            let deformed = binding.deform(&pose).unwrap();
            let worst = triangle_strains(&faces, &rest, &deformed).into_iter().fold(0.0, f64::max);
            prop_assert!(worst < 1e-9, "{name}: strain {worst}");
            for i in (0..rest.len()).step_by(7) {
                for j in (i..rest.len()).step_by(13) {
                    let before = Vector3::from(rest[i]) - Vector3::from(rest[j]);
                    let after = Vector3::from(deformed[i]) - Vector3::from(deformed[j]);
                    prop_assert!((before.norm() - after.norm()).abs() < 1e-9, "{name}: distance {i}-{j}");
                }
            }
        }
    }
}

#[test]
fn a_bent_elbow_deforms_only_triangles_near_the_elbow() {
    let bvh = arm();
    let (rest, faces, bindings) = bindings(&bvh);
    let elbow = Vector3::from(bvh.rest_pose().positions[1]);
    let size = 21.0;
    let radius = 0.03 * size;
    let pose = bvh.pose(2).unwrap(); // elbow at 90°
    for (name, binding) in &bindings {
        // How far from the elbow a vertex may still blend: the tube blend zone, or the distance-weight
        // width (the distance to the other bone may exceed the nearest by up to it).
        let reach = match *name {
            "tube weights" => 1.5 * radius + radius,
            _ => 0.05 * size + 2.0 * radius,
        };
        let deformed = binding.deform(&pose).unwrap();
        let strains = triangle_strains(&faces, &rest, &deformed);
        let mut near_and_deformed = 0;
        for (t, (&e, tri)) in strains.iter().zip(&faces).enumerate() {
            let centroid = tri.iter().map(|&v| Vector3::from(rest[v as usize])).sum::<Vector3<f64>>() / 3.0;
            let distance = (centroid - elbow).norm();
            if distance > reach {
                assert!(e < 1e-9, "{name}: triangle {t} at {distance:.2} from the elbow has strain {e}");
            } else if e > 1e-3 {
                near_and_deformed += 1;
            }
        }
        assert!(near_and_deformed >= 32, "{name}: only {near_and_deformed} triangles deform at the elbow");
        // The hand follows the forearm rigidly: fingertip end of the tube at the bent position.
        let tip = rest.iter().position(|p| close(*p, [21.0, 0.0, 0.0], 1e-12)).expect("fingertip cap centre");
        assert_close(deformed[tip], [10.0, 11.0, 0.0], 1e-9, name);
    }
}

#[test]
fn a_mesh_bound_in_a_frame_pose_is_unchanged_there_and_unbends_in_the_rest_pose() {
    let bvh = arm();
    let (rest, _, bindings) = bindings(&bvh);
    let bent_pose = bvh.pose(2).unwrap();
    // The tube character as the user would model it with the elbow bent.
    let bent = bindings[0].1.deform(&bent_pose).unwrap();
    let params = SkinParams { bind_pose: BindPose::Frame(2), ..SkinParams::default() };
    let binding = SkinBinding::bind(&bvh, &bent, &params).unwrap();
    let again = binding.deform(&bent_pose).unwrap();
    for (v, (a, b)) in again.iter().zip(&bent).enumerate() {
        assert_close(*a, *b, 1e-12, &format!("vertex {v} in its bind pose"));
    }
    // In the rest pose the arm straightens: vertices away from the elbow return to the straight tube.
    let straight = binding.deform(&bvh.rest_pose()).unwrap();
    let elbow = Vector3::from(bvh.rest_pose().positions[1]);
    let mut far = 0;
    for (v, (a, b)) in straight.iter().zip(&rest).enumerate() {
        if (Vector3::from(*b) - elbow).norm() > 0.05 * 21.0 + 3.0 * 0.03 * 21.0 {
            far += 1;
            assert_close(*a, *b, 1e-9, &format!("vertex {v} straightened"));
        }
    }
    assert!(far > rest.len() / 2);
    let beyond = SkinParams { bind_pose: BindPose::Frame(9), ..SkinParams::default() };
    assert_eq!(
        SkinBinding::bind(&bvh, &bent, &beyond),
        Err(MotionError::Bvh(BvhError::FrameOutOfRange { frame: 9, frames: 4 }))
    );
}

#[test]
fn skin_sequence_keeps_every_kth_frame_and_checks_its_inputs() {
    let bvh = arm();
    let seq = skin_sequence(&bvh, None, 3).unwrap();
    assert_eq!(seq.frames.len(), 2, "frames 0 and 3 of 4");
    assert!((seq.frame_time - 0.12).abs() < 1e-15);
    let character = build_tube_character(&bvh, &TubeParams::default()).unwrap();
    assert_eq!(seq.faces, character.faces);
    let direct = SkinBinding::from_weights(&bvh, &character.positions, &character.weights)
        .unwrap()
        .deform(&bvh.pose(3).unwrap())
        .unwrap();
    assert_eq!(seq.frames[1], direct);
    // A user mesh: a small triangle strip along the arm, bound by distance.
    let strip: Vec<Vec3> = (0..=20).flat_map(|i| [[i as f64, 0.5, 0.0], [i as f64, -0.5, 0.0]]).collect();
    let strip_faces: Vec<[u32; 3]> =
        (0..20u32).flat_map(|i| [[2 * i, 2 * i + 1, 2 * i + 2], [2 * i + 1, 2 * i + 3, 2 * i + 2]]).collect();
    let seq = skin_sequence(&bvh, Some((strip.clone(), strip_faces.clone())), 1).unwrap();
    assert_eq!(seq.frames.len(), 4);
    assert_eq!(
        seq.frames[0],
        SkinBinding::bind(&bvh, &strip, &SkinParams::default()).unwrap().deform(&bvh.pose(0).unwrap()).unwrap()
    );
    assert_eq!(skin_sequence(&bvh, None, 0), Err(MotionError::EveryZero));
    assert_eq!(
        skin_sequence(&bvh, Some((strip.clone(), vec![[0, 1, 99]])), 1),
        Err(MotionError::FaceOutOfRange { face: 0, vertex: 99, vertex_count: 42 })
    );
    assert_eq!(skin_sequence(&bvh, Some((vec![], vec![])), 1), Err(MotionError::EmptyMesh { vertices: 0, faces: 0 }));
    let mut bad = strip;
    bad[5][1] = f64::NAN;
    assert_eq!(
        skin_sequence(&bvh, Some((bad, strip_faces)), 1),
        Err(MotionError::NonFinite { what: "mesh".into(), vertex: 5 })
    );
    let shorter = Bvh { joints: bvh.joints[..2].to_vec(), frames: vec![vec![0.0; 9]], ..bvh.clone() };
    let binding = SkinBinding::from_weights(&bvh, &character.positions, &character.weights).unwrap();
    assert_eq!(binding.deform(&shorter.pose(0).unwrap()), Err(MotionError::PoseMismatch { expected: 3, found: 2 }));
}

// ---------------------------------------------------------------------------------------------
// Interpolation

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Key poses reappear exactly at multiples of `frames_per_pose`; in-between frames lie on the
    /// segment between their two key poses at the right fraction.
    #[test]
    fn interpolation_hits_the_key_poses_exactly(
        poses in prop::collection::vec(prop::collection::vec(prop::array::uniform3(-1e3f64..1e3), 4), 1..5),
        frames_per_pose in 1usize..7,
    ) {
        let frames = interpolate_poses(&poses, frames_per_pose).unwrap();
        prop_assert_eq!(frames.len(), (poses.len() - 1) * frames_per_pose + 1);
        for (k, pose) in poses.iter().enumerate() {
            prop_assert_eq!(&frames[k * frames_per_pose], pose);
        }
        prop_assert_eq!(frames.first().unwrap(), &poses[0]);
        prop_assert_eq!(frames.last().unwrap(), poses.last().unwrap());
        for (f, frame) in frames.iter().enumerate() {
            let k = (f / frames_per_pose).min(poses.len() - 1);
            let t = (f - k * frames_per_pose) as f64 / frames_per_pose as f64;
            if t > 0.0 {
                for (v, p) in frame.iter().enumerate() {
                    let a = poses[k][v];
                    let b = poses[k + 1][v];
                    let expected = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2])];
                    prop_assert!(close(*p, expected, 1e-9), "frame {f} vertex {v}");
                }
            }
        }
    }
}

#[test]
fn interpolation_rejects_bad_input() {
    let a = vec![[0.0; 3]; 3];
    assert_eq!(
        interpolate_poses(&[a.clone(), vec![[0.0; 3]; 2]], 4),
        Err(MotionError::PoseVertexCount { pose: 1, expected: 3, found: 2 })
    );
    assert_eq!(interpolate_poses(&[], 4), Err(MotionError::NoPoses));
    assert_eq!(interpolate_poses(std::slice::from_ref(&a), 0), Err(MotionError::FramesPerPoseZero));
    assert_eq!(interpolate_poses(std::slice::from_ref(&a), 5).unwrap(), vec![a.clone()]);
    let mut b = a.clone();
    b[2][0] = f64::INFINITY;
    assert_eq!(interpolate_poses(&[a, b], 2), Err(MotionError::NonFinite { what: "key pose 1".into(), vertex: 2 }));
}

// ---------------------------------------------------------------------------------------------
// Real data (skipped when ../shared/data is absent)

fn bandai_dir() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/bandai-namco-motion-1");
    let dir = if dir.is_dir() { dir } else { PathBuf::from("/work/shared/data/bandai-namco-motion-1") };
    dir.is_dir().then_some(dir)
}

#[test]
fn every_bandai_namco_take_parses_and_skins() {
    let Some(dir) = bandai_dir() else {
        eprintln!("skipped: bandai-namco-motion-1 not found");
        return;
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "bvh"))
        .collect();
    files.sort();
    assert!(!files.is_empty());
    let mut triangles = None;
    for path in &files {
        let bvh = read_bvh(path).unwrap_or_else(|e| panic!("{e}"));
        assert!(bvh.frames.len() > 10, "{}", path.display());
        assert!((bvh.frame_time - 1.0 / 30.0).abs() < 1e-6, "{}: 30 fps", path.display());
        let seq = skin_sequence(&bvh, None, 15).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(seq.frames.len(), bvh.frames.len().div_ceil(15));
        assert!(*triangles.get_or_insert(seq.faces.len()) == seq.faces.len(), "one character for every take");
        // A standing person: first frame about 1.5-1.9 m tall (centimetres), every coordinate finite.
        let frame = &seq.frames[0];
        assert!(frame.iter().all(|p| p.iter().all(|c| c.is_finite())));
        let (lo, hi) =
            frame.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p[1]), hi.max(p[1])));
        assert!((120.0..200.0).contains(&(hi - lo)), "{}: height {}", path.display(), hi - lo);
        // Bones keep their length: the rest-pose tubes' end caps stay one bone length apart.
        let pose = bvh.pose(bvh.frames.len() / 2).unwrap();
        for bone in bones(&bvh) {
            if let BoneEnd::Joint(c) = bone.end {
                let d = Vector3::from(pose.positions[c]) - Vector3::from(pose.positions[bone.joint]);
                assert!((d.norm() - bone.length()).abs() < 1e-3 * bone.length().max(1.0), "{}", path.display());
            }
        }
    }
    let triangles = triangles.unwrap();
    eprintln!("{} takes, tube character of {triangles} triangles", files.len());
    assert!((5_000..=20_000).contains(&triangles), "{triangles} triangles");
}
