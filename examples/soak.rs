//! Soak: a long stream of a ~1,000-triangle synthetic mesh through the threaded live pipeline, reporting
//! peak memory, so that "memory flat in the length of a stream" is measured rather than claimed.
//!
//! - `cargo run --release --example soak -- 1000` and `-- 100000`: frames generated on the fly (no disk),
//!   through `Pipeline::run_threaded`; prints frames, key frames, seconds and peak resident memory (VmHWM).
//! - `cargo run --release --example soak -- --pc2 target/soak.pc2 100000`: writes the same stream as a PC2
//!   point cache (and `target/soak.obj` for its faces), streaming, for `strainmatch replay target/soak.pc2`.

use std::io::Write;

use strainmatch::Config;
use strainmatch::Event;
use strainmatch::io::pc2::Pc2Header;
use strainmatch::mesh::{Frame, Topology};
use strainmatch::pipeline::{Input, Pipeline};
use strainmatch::synth::{MotionKind, MotionParams, generate};

/// Peak resident set size in kB, from /proc (Linux).
fn peak_rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    // One cycle of a two-bend motion on a 16 × 33 cylinder (1,024 triangles), with a little noise, repeated.
    let cycle = generate(MotionKind::BendTwo, &MotionParams { frames: 48, noise: 0.0002, ..Default::default() });
    let frames_of = |n: u64| {
        let cycle = &cycle;
        (0..n).map(move |i| cycle.frames[(i % (cycle.frames.len() as u64 - 1)) as usize].clone())
    };
    if args.first().map(String::as_str) == Some("--pc2") {
        let path = std::path::PathBuf::from(args.get(1).ok_or("--pc2 PATH FRAMES")?);
        let n: u64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(100_000);
        let header =
            Pc2Header { points: cycle.frames[0].len() as u32, start: 0.0, sample_rate: 1.0, samples: n as u32 };
        let mut w = std::io::BufWriter::new(std::fs::File::create(&path)?);
        w.write_all(&header.to_bytes())?;
        for f in frames_of(n) {
            for p in f {
                for c in p {
                    w.write_all(&(c as f32).to_le_bytes())?;
                }
            }
        }
        w.flush()?;
        let mut m = std::io::BufWriter::new(std::fs::File::create(path.with_extension("obj"))?);
        strainmatch::io::write_obj(&mut m, &cycle.frames[0], &cycle.faces)?;
        m.flush()?;
        println!("wrote {} ({n} frames) and its mesh", path.display());
        return Ok(());
    }
    let n: u64 = args.first().map(|s| s.parse()).transpose()?.unwrap_or(100_000);
    let topology = Topology::new(cycle.frames[0].len(), cycle.faces.clone())?;
    let pipeline = Pipeline::new(&topology, &Config::default())?;
    let inputs = frames_of(n).enumerate().map(|(i, positions)| {
        Input::Frame(Frame { index: i as u64, time: i as f64 / 30.0, positions, faces: None, origin: String::new() })
    });
    let start = std::time::Instant::now();
    let mut key_frames = 0u64;
    pipeline
        .run_threaded(inputs, 16, |e| {
            key_frames += matches!(e, Event::KeyFrame(_)) as u64;
            Ok::<(), ()>(())
        })
        .expect("the sink never fails");
    let secs = start.elapsed().as_secs_f64();
    println!(
        "{n} frames × {} triangles: {key_frames} key frames in {secs:.2} s ({:.0} frames/s), peak RSS {} kB",
        topology.triangle_count(),
        n as f64 / secs,
        peak_rss_kb().map_or("?".into(), |k| k.to_string())
    );
    Ok(())
}
