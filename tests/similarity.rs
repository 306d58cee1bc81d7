//! The batch similarity end to end on meshes: ρ(A, A) = 1, a rigidly moved copy scores 1, ρ is symmetric,
//! in both codebook modes; and the explain data maps aligned key frames to frames of both sequences.

use nalgebra::{Rotation3, Unit, Vector3};
use strainmatch::batch::{Keep, SequenceRun, segment_frames, similarity};
use strainmatch::config::Config;
use strainmatch::math::Vec3;
use strainmatch::synth::{MotionKind, MotionParams, Shape, generate};

fn runs(config: &Config) -> Vec<SequenceRun> {
    let p = MotionParams { shape: Some(Shape::Cylinder), ..Default::default() };
    let a = generate(MotionKind::BendTwo, &p);
    let r = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(0.3, -1.0, 0.4)), 2.1);
    let t = Vector3::new(12.0, -3.5, 40.0);
    let moved: Vec<Vec<Vec3>> =
        a.frames.iter().map(|f| f.iter().map(|p| (r * Vector3::from(*p) + t).into()).collect()).collect();
    let c = generate(MotionKind::Twist, &p);
    let d = generate(MotionKind::BendMiddle, &MotionParams { frames: 50, ..p });
    vec![
        segment_frames("bend-two", &a.faces, &a.frames, config, Keep::default()).unwrap(),
        segment_frames("bend-two-moved", &a.faces, &moved, config, Keep::default()).unwrap(),
        segment_frames("twist", &c.faces, &c.frames, config, Keep::default()).unwrap(),
        segment_frames("bend-middle", &d.faces, &d.frames, config, Keep::default()).unwrap(),
    ]
}

#[test]
fn self_similarity_rigid_copies_and_symmetry_in_both_modes() {
    for mode in ["library", "pairwise"] {
        // The key-frame alignment of the paper's metric (the signature metric's: tests/signature.rs).
        let config = Config::from_toml_str("", "t", &[format!("codebook.mode={mode}"), "metric=paper".into()]).unwrap();
        let runs = runs(&config);
        let report = similarity(&runs, &config).unwrap();
        let n = report.names.len();
        for i in 0..n {
            assert!((report.rho[i][i] - 1.0).abs() < 1e-12, "{mode}: ρ(A, A) = {}", report.rho[i][i]);
            for j in 0..n {
                assert_eq!(report.rho[i][j], report.rho[j][i], "{mode}: symmetric");
                assert!((0.0..=1.0 + 1e-12).contains(&report.rho[i][j]));
            }
        }
        assert!((report.rho[0][1] - 1.0).abs() < 1e-12, "{mode}: rigid copy gives {}", report.rho[0][1]);
        let pair = report.pairs.iter().find(|p| p.a == 0 && p.b == 1).unwrap();
        let keys = runs[0].key_frames();
        assert_eq!(pair.aligned.len(), keys.len(), "{mode}: every key frame aligns with its copy");
        for (al, k) in pair.aligned.iter().zip(&keys) {
            assert_eq!((al.a_frame, al.b_frame), (k.frame, k.frame));
            assert_eq!(al.a_time, k.time);
        }
    }
}
