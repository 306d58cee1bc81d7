//! Live matching in a few lines, through the library's facade: write reference recordings and a live take
//! (synthesised here; yours come from your capture), build a [`Library`], replay the take as `strainmatch
//! replay` would, and print the best reference after each key frame.
//!
//! `cargo run --release --example live_match`

use strainmatch::synth::{MotionKind, MotionParams, Shape, generate};
use strainmatch::{Config, Library, Session};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let config = Config::from_toml_str("", "example", &["matching.window=6".into()])?;
    let params = MotionParams { shape: Some(Shape::Cylinder), ..Default::default() };
    let dir = std::env::temp_dir().join(format!("strainmatch-live-match-{}", std::process::id()));

    // References: one recording per motion.
    let mut references = Vec::new();
    for kind in [MotionKind::BendMiddle, MotionKind::BendBoth, MotionKind::Twist] {
        let seq = generate(kind, &params);
        let path = dir.join(kind.name());
        strainmatch::io::write_obj_frames(&path, &seq.faces, &seq.frames)?;
        references.push(path);
    }
    let library = Library::build(&references, &config)?;

    // A live take of another variant of one motion (slower, noisy).
    let take = generate(MotionKind::BendBoth, &MotionParams { frames: 55, noise: 0.0002, ..params });
    let recording = dir.join("take");
    strainmatch::io::write_obj_frames(&recording, &take.faces, &take.frames)?;
    let session = Session::replay_with(&recording, &config, &library)?;
    for (frame, best) in session.matches() {
        if let Some(top) = best.first() {
            println!("frame {frame:>3}: {} (ρ = {:.2})", top.reference, top.rho);
        }
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
