//! Bakes a glTF animation to per-frame OBJ files (`DIR/0000.obj`, ...), the welded mesh that strainmatch
//! reads: for tools that take only frame files, and to compare reading the glTF with reading its frames.
//!
//! `cargo run --release --example gltf_bake -- FILE.gltf#ANIMATION OUT_DIR [FPS]` (default 30 fps).

use std::io::Write;

use strainmatch::config::InputSettings;
use strainmatch::sources::replay::ReplaySource;
use strainmatch::sources::{FrameSource, SourceItem};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [seq, out, rest @ ..] = args.as_slice() else {
        return Err("usage: gltf_bake FILE.gltf#ANIMATION OUT_DIR [FPS]".into());
    };
    let fps = rest.first().map(|f| f.parse()).transpose()?.unwrap_or(30.0);
    let input = InputSettings { fps, ..InputSettings::default() };
    let mut source = ReplaySource::open(seq.as_ref(), &input, None)?;
    std::fs::create_dir_all(out)?;
    let mut n = 0;
    while let Some(item) = source.next_item() {
        let SourceItem::Frame(frame) = item else { continue };
        let path = std::path::Path::new(out).join(format!("{:04}.obj", frame.index));
        let file = std::fs::OpenOptions::new().write(true).create_new(true).open(&path)?;
        let mut w = std::io::BufWriter::new(file);
        strainmatch::io::write_obj(&mut w, &frame.positions, frame.faces.as_deref().map_or(&[], |f| f.as_slice()))?;
        w.flush()?;
        n += 1;
    }
    eprintln!("wrote {n} frames to {out}");
    Ok(())
}
