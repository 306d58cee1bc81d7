//! The paper's batch job in a few lines: segment recorded sequences, build one codebook over them, and
//! print the similarity matrix with the temporal alignment of one pair.
//!
//! `cargo run --release --example similarity_matrix [SEQ_DIR...]` — without arguments it uses synthetic
//! motions (two variants each of two motions).

use strainmatch::Config;
use strainmatch::batch::{Keep, SequenceRun, segment_frames, segment_sequence, similarity};
use strainmatch::synth::{MotionKind, MotionParams, Shape, generate};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let config = Config::default();
    let paths: Vec<std::path::PathBuf> = std::env::args().skip(1).map(Into::into).collect();
    let runs: Vec<SequenceRun> = if paths.is_empty() {
        let base = MotionParams { shape: Some(Shape::Cylinder), ..Default::default() };
        let mut runs = Vec::new();
        for kind in [MotionKind::BendMiddle, MotionKind::Twist] {
            for (variant, p) in [("a", base.clone()), ("b", MotionParams { frames: 52, phase: 0.05, ..base.clone() })] {
                let seq = generate(kind, &p);
                let name = format!("{}/{variant}", kind.name());
                runs.push(segment_frames(&name, &seq.faces, &seq.frames, &config, Keep::default())?);
            }
        }
        runs
    } else {
        paths.iter().map(|p| segment_sequence(p, &config, Keep::default(), &mut |_, _| {})).collect::<Result<_, _>>()?
    };
    let report = similarity(&runs, &config)?;
    for (i, row) in report.rho.iter().enumerate() {
        let cells: Vec<String> = row.iter().map(|v| format!("{:>4.0}", 100.0 * v)).collect();
        println!("{:<20} {}", report.names[i], cells.join(" "));
    }
    if let Some(pair) = report.pairs.first() {
        println!(
            "\n{} ↔ {}: δ = {:.3}, ρ = {:.3}, {} gaps",
            report.names[pair.a], report.names[pair.b], pair.delta, pair.rho, pair.gaps
        );
        for a in &pair.aligned {
            println!("  frame {:>3} ({:.2}s) ↔ frame {:>3} ({:.2}s)", a.a_frame, a.a_time, a.b_frame, a.b_time);
        }
    }
    Ok(())
}
