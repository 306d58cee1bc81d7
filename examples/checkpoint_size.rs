//! Size and save time of a mid-stream checkpoint: replays a recording's first N frames (default 30)
//! through the live runtime with a checkpoint after them, and prints each stage's state size, the file
//! size and the time one save takes (encode + atomic write + fsync).
//!
//! `cargo run --release --example checkpoint_size -- DIR [N]`

use std::time::Instant;

use strainmatch::checkpoint::{CheckpointStore, FileStore, MemoryStore};
use strainmatch::config::Config;
use strainmatch::runtime::live::{self, Start, Stream};
use strainmatch::sinks::MemorySink;
use strainmatch::sources::FrameSource;
use strainmatch::sources::replay::ReplaySource;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = args.next().ok_or("usage: checkpoint_size DIR [FRAMES]")?;
    let frames: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(30);
    let config = Config::from_toml_str("", "example", &[format!("checkpoint.every={frames}")])?;
    let stream = Stream { threaded: false, ..Stream::new(dir.clone(), &config) };
    let mut source = ReplaySource::open(dir.as_ref(), &config.input, None)?;
    let mut read = 0;
    let shutdown = std::sync::atomic::AtomicBool::new(true);
    let items = std::iter::from_fn(|| {
        read += 1;
        if read > frames { None } else { source.next_item() }
    });
    let store = MemoryStore::new();
    live::run(&stream, Start::Fresh, items, &mut MemorySink::new(), Some(&mut store.clone()), Some(&shutdown))?;
    let cp = store.clone().load()?.ok_or("no checkpoint")?;
    for s in &cp.stages {
        println!("stage {:<10} {:>10} bytes", s.name, s.bytes.len());
    }
    println!("faces (stored once) {:>8} triangles", cp.faces.len());
    let bytes = cp.to_bytes();
    println!("checkpoint file     {:>10} bytes after {frames} frames", bytes.len());
    let mut encode = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        std::hint::black_box(cp.to_bytes());
        encode = encode.min(t.elapsed().as_secs_f64());
    }
    println!("file bytes (best of 5) {:>7.2} ms (encode + checksum)", encode * 1e3);
    let tmp = std::env::temp_dir().join(format!("strainmatch-checkpoint-size-{}.bin", std::process::id()));
    let mut file = FileStore::new(&tmp);
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        file.save(&cp)?;
        best = best.min(t.elapsed().as_secs_f64());
    }
    file.clear()?;
    println!("save (best of 5)    {:>10.2} ms (file bytes + write + fsync + rename)", best * 1e3);
    Ok(())
}
