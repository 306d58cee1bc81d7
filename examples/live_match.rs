//! Live matching in a few lines: build a library from synthetic reference motions, then stream a live
//! motion through the threaded pipeline and print the best reference after each key frame.
//!
//! `cargo run --release --example live_match`

use std::sync::Arc;

use strainmatch::batch::{Keep, build_codebook, segment_frames};
use strainmatch::config::Config;
use strainmatch::events::Event;
use strainmatch::mesh::Topology;
use strainmatch::pipeline::{Input, Pipeline, PostStage, inputs_from_positions};
use strainmatch::synth::{MotionKind, MotionParams, Shape, generate};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let config = Config::from_toml_str("", "example", &["matching.window=6".into()])?;
    let params = MotionParams { shape: Some(Shape::Cylinder), ..Default::default() };

    // References: one recording per motion, segmented in batch.
    let mut references = Vec::new();
    for kind in [MotionKind::BendMiddle, MotionKind::BendBoth, MotionKind::Twist] {
        let seq = generate(kind, &params);
        references.push(segment_frames(kind.name(), &seq.faces, &seq.frames, &config, Keep::default())?);
    }
    let codebook = Arc::new(build_codebook(&references, &config, None)?);

    // A live stream of another variant of one motion (slower, noisy).
    let live = generate(MotionKind::BendBoth, &MotionParams { frames: 55, noise: 0.0002, ..params });
    let topology = Topology::new(live.frames[0].len(), live.faces.clone())?;
    let mut pipeline = Pipeline::new(&topology, &config)?;
    pipeline.set_post(PostStage::with_codebook(codebook, &config)?);
    let inputs: Vec<Input> = inputs_from_positions("live", &live.frames, config.input.fps).collect();
    pipeline.run_threaded(inputs, 8, |event| {
        if let Event::Match { frame, best, .. } = &event
            && let Some(top) = best.first()
        {
            println!("frame {frame:>3}: {} (ρ = {:.2})", top.reference, top.rho);
        }
        Ok::<(), ()>(())
    })
    .expect("the sink never fails");
    Ok(())
}
