//! Benchmarks of the motion tools on a real take (Bandai Namco `walk_normal_001`, when
//! `../shared/data` is present; otherwise a synthetic chain with the same frame count): BVH parsing,
//! skinning a whole take onto the tube character, and distance binding of a mesh.
//!
//! `cargo bench --bench motion`

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use strainmatch::motion::bvh::parse_bvh;
use strainmatch::motion::character::{TubeParams, build_tube_character};
use strainmatch::motion::skin::{SkinBinding, SkinParams, skin_sequence};

fn take_text() -> (String, String) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/bandai-namco-motion-1/dataset-1_walk_normal_001.bvh");
    if let Ok(text) = std::fs::read_to_string(&path) {
        return ("walk_normal_001".into(), text);
    }
    // Synthetic stand-in: a 20-joint chain, 195 frames of smooth rotations.
    let mut text = String::from("HIERARCHY\n");
    for j in 0..20 {
        let kind = if j == 0 { "ROOT" } else { "JOINT" };
        text += &format!(
            "{kind} j{j}\n{{\nOFFSET 0 {} 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n",
            if j == 0 { 0 } else { 8 }
        );
    }
    text += "End Site\n{\nOFFSET 0 8 0\n}\n";
    text += &"}\n".repeat(20);
    text += "MOTION\nFrames: 195\nFrame Time: 0.0333333\n";
    for f in 0..195 {
        let mut values = Vec::new();
        for j in 0..20 {
            let a = 20.0 * ((f as f64) * 0.1 + j as f64).sin();
            values.extend([0.0, if j == 0 { 0.0 } else { 8.0 }, 0.0, a, 0.5 * a, -a]);
        }
        text += &values.iter().map(|v| format!("{v}")).collect::<Vec<_>>().join(" ");
        text += "\n";
    }
    ("synthetic_chain".into(), text)
}

fn motion(c: &mut Criterion) {
    let (name, text) = take_text();
    let bvh = parse_bvh(&text, &name).expect("bench take parses");
    let character = build_tube_character(&bvh, &TubeParams::default()).expect("tube character");
    eprintln!(
        "{name}: {} joints, {} frames, tube character {} vertices / {} triangles",
        bvh.joints.len(),
        bvh.frames.len(),
        character.positions.len(),
        character.faces.len()
    );
    c.bench_function(&format!("parse_bvh/{name}"), |b| b.iter(|| parse_bvh(black_box(&text), &name).unwrap()));
    c.bench_function(&format!("skin_sequence_tube/{name}"), |b| {
        b.iter(|| skin_sequence(black_box(&bvh), None, 1).unwrap())
    });
    c.bench_function(&format!("bind_by_distance/{name}"), |b| {
        b.iter(|| SkinBinding::bind(black_box(&bvh), &character.positions, &SkinParams::default()).unwrap())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = motion
}
criterion_main!(benches);
