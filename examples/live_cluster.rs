//! Many live streams at their frame rate against a large library, on the workers of one process
//! (docs/scaling.md, "Many live streams"): latency from a frame's arrival to its `match` event (p50, p99,
//! max, after a first second of warm-up), key frames per second per worker, CPU per live frame, and peak
//! memory.
//!
//! ```text
//! cargo run --release --example live_cluster -- --streams 64 --references 2000 --workers 2 --seconds 10
//! cargo run --release --example live_cluster -- --library target/scale/lib.json.library-serial --workers 1
//! # two processes (each reports its own streams):
//! printf '127.0.0.1:27401\n127.0.0.1:27402\n' > hosts
//! live_cluster --library L --processes 2 --process 1 --hostfile hosts & live_cluster --library L --processes 2 --process 0 --hostfile hosts
//! ```
//!
//! The library is `--library FILE` (from `library build`, e.g. `scripts/scale-bench.sh 2000`) or built in
//! memory from `--references` synthetic motions (five kinds × speed, phase, noise and amplitude variants,
//! 40 frames each, as the script makes them). Each stream is a synthetic motion of ~1,000 triangles,
//! generated as one cycle and repeated, whose frames are handed to its chain at `--fps` (a frame that is
//! late is handed over at once, and its latency counts from its due time; the streams' clocks are spread
//! over one frame period, as unsynchronised capture stations are). `matching.every = 1`, so every
//! frame has a `match` event and every frame's latency is measured. Each stream runs its chain on its own
//! thread, as `watch` and `replay` run several streams; with `--workers 2` the references are sharded
//! across two timely workers ([`strainmatch::cluster::live`]).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rayon::prelude::*;
use strainmatch::Config;
use strainmatch::Event;
use strainmatch::batch::{Keep, build_codebook, segment_frames};
use strainmatch::cluster::live::{ShardSpec, run_streams};
use strainmatch::codebook::Codebook;
use strainmatch::mesh::Frame;
use strainmatch::runtime::live::{self, Start, Stream};
use strainmatch::sinks::{Inspect, MemorySink};
use strainmatch::sources::SourceItem;
use strainmatch::synth::{MotionKind, MotionParams, generate};

/// Resident memory in kB (`VmHWM` peak or `VmRSS` now), from /proc (Linux).
fn memory_kb(key: &str) -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let line = status.lines().find(|l| l.starts_with(key)).unwrap_or("");
    line.split_whitespace().nth(1).and_then(|v| v.parse().ok()).unwrap_or(0)
}

/// User + system CPU seconds of this process so far.
fn cpu_seconds() -> f64 {
    // SAFETY: getrusage writes into the zeroed struct it is given.
    let usage = unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_SELF, &mut usage);
        usage
    };
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(usage.ru_utime) + t(usage.ru_stime)
}

const KINDS: [MotionKind; 5] =
    [MotionKind::BendMiddle, MotionKind::BendTwo, MotionKind::BendBoth, MotionKind::Twist, MotionKind::Rigid];

/// Variant `i` of the synthetic library (the parameters of `scripts/scale-bench.sh`).
fn variant(i: usize, frames: usize) -> (MotionKind, MotionParams) {
    let v = i / KINDS.len();
    let params = MotionParams {
        frames,
        speed: 0.75 + 0.25 * (v % 4) as f64,
        phase: 0.1 * (v % 7) as f64,
        noise: 0.001 * (v % 3) as f64,
        seed: i as u64 + 1,
        amplitude: 0.8 + 0.1 * (v % 5) as f64,
        ..MotionParams::default()
    };
    (KINDS[i % KINDS.len()], params)
}

fn library(references: usize, config: &Config) -> Codebook {
    let runs: Vec<_> = (0..references)
        .into_par_iter()
        .map(|i| {
            let (kind, params) = variant(i, 40);
            let seq = generate(kind, &params);
            segment_frames(&format!("{i:04}-{}", kind.name()), &seq.faces, &seq.frames, config, Keep::default())
                .expect("synthetic motions segment")
        })
        .collect();
    build_codebook(&runs, config, None).expect("a codebook of synthetic motions")
}

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let number = |name: &str, default: f64| arg(&args, name).map_or(Ok(default), |v| v.parse::<f64>());
    let streams = number("--streams", 64.0)? as usize;
    let references = number("--references", 2000.0)? as usize;
    let workers = number("--workers", 1.0)? as usize;
    let seconds = number("--seconds", 10.0)?;
    let fps = number("--fps", 30.0)?;
    let mut config = Config::default();
    config.matching.every = 1;

    let t = Instant::now();
    let codebook = match arg(&args, "--library") {
        Some(path) => Codebook::from_json_str_named(&std::fs::read_to_string(&path)?, &path)?,
        None => library(references, &config),
    };
    eprintln!("library: {} references ({:.1} s)", codebook.references.len(), t.elapsed().as_secs_f64());
    let codebook = Arc::new(codebook);
    let frames_per_stream = (seconds * fps).round() as usize;
    // One cycle per stream, repeated: the inputs cost little memory next to what is measured.
    let cycles: Vec<_> = (0..streams)
        .map(|i| {
            let (kind, mut params) = variant(i * 7 + 3, 48);
            params.speed = 1.0;
            generate(kind, &params)
        })
        .collect();
    let before_kb = memory_kb("VmRSS:");

    // A cluster of processes, as the CLI takes it: `--processes N --process I --hostfile FILE` (each process
    // runs the streams its workers own and reports them).
    let shape = strainmatch::cluster::ClusterArgs {
        workers,
        processes: number("--processes", 1.0)? as usize,
        process: number("--process", 0.0)? as usize,
        hostfile: arg(&args, "--hostfile").map(Into::into),
        connect_timeout: 30.0,
    }
    .shape(0)?;
    let spec = (!shape.is_single()).then(|| -> Result<ShardSpec, Box<dyn std::error::Error>> {
        Ok(ShardSpec {
            references: strainmatch::batch::shared_signature_references(&codebook, &config)?,
            decay: config.signature.live_decay,
        })
    });
    let spec = spec.transpose()?;
    let start = Instant::now() + Duration::from_millis(200);
    let cpu_before = cpu_seconds();
    let run_one = |i: usize, shards| -> (Vec<f64>, u64, u64) {
        let cycle = &cycles[i];
        let mut stream = Stream::new(format!("stream-{i}"), &config).with_library(codebook.clone(), 0);
        stream.threaded = false;
        stream.shards = shards;
        let due: Arc<Mutex<Vec<Instant>>> = Arc::default();
        let arrivals = due.clone();
        let faces = Arc::new(cycle.faces.clone());
        // Stations are not synchronised: stream i runs i / streams of a frame period behind stream 0.
        let offset = i as f64 / (streams as f64 * fps);
        let items = (0..frames_per_stream).map(move |k| {
            let at = start + Duration::from_secs_f64(offset + k as f64 / fps);
            let now = Instant::now();
            if at > now {
                std::thread::sleep(at - now);
            }
            arrivals.lock().expect("not poisoned").push(at);
            let positions = cycle.frames[k % (cycle.frames.len() - 1)].clone();
            let faces = (k == 0).then(|| faces.clone());
            SourceItem::Frame(Frame { index: k as u64, time: k as f64 / fps, positions, faces, origin: String::new() })
        });
        let mut latencies = Vec::with_capacity(frames_per_stream);
        let (mut key_frames, mut matches) = (0u64, 0u64);
        let mut sink = Inspect::new(MemorySink::new(), |e: &Event| {
            match e {
                Event::Match { frame, .. } => {
                    let at = due.lock().expect("not poisoned")[*frame as usize];
                    // The first second is the warm-up (each chain is built at its first frame).
                    if *frame as f64 >= fps {
                        latencies.push(at.elapsed().as_secs_f64() * 1e3);
                    }
                    matches += 1;
                }
                Event::KeyFrame(_) => key_frames += 1,
                _ => {}
            }
            false
        });
        live::run(&stream, Start::Fresh, items, &mut sink, None, None).expect("a synthetic stream runs");
        drop(sink);
        (latencies, key_frames, matches)
    };
    let (results, summary) = run_streams(&shape, spec, streams, run_one)?;
    let wall = start.elapsed().as_secs_f64();
    let cpu = cpu_seconds() - cpu_before;
    let mut latencies: Vec<f64> = results.iter().flat_map(|(_, r)| r.0.iter().copied()).collect();
    let key_frames: u64 = results.iter().map(|(_, r)| r.1).sum();
    let matches: u64 = results.iter().map(|(_, r)| r.2).sum();
    let streams = results.len();
    latencies.sort_by(f64::total_cmp);
    let q = |p: f64| latencies.get(((latencies.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(f64::NAN);
    let peak_kb = memory_kb("VmHWM:");
    println!(
        "{}{streams} streams × {frames_per_stream} frames at {fps} fps, {} references, {workers} worker(s): \
         {matches} match events; after the first second, latency frame -> match p50 {:.2} ms, p99 {:.2} ms, max \
         {:.2} ms; {:.1} key frames/s per worker; {:.2} ms of CPU per live frame ({cpu:.1} s in {wall:.2} s); \
         peak RSS {} MB ({} MB before the streams)",
        if shape.processes > 1 { format!("process {} of {}: ", shape.process, shape.processes) } else { String::new() },
        codebook.references.len(),
        q(0.5),
        q(0.99),
        latencies.last().copied().unwrap_or(f64::NAN),
        key_frames as f64 / wall / workers as f64,
        cpu * 1e3 / matches.max(1) as f64,
        peak_kb / 1024,
        before_kb / 1024,
    );
    for (worker, requests, answers) in summary.workers {
        println!(
            "worker {worker}: {requests} request bytes and {answers} answer bytes to the other worker ({:.0} B per \
             live frame)",
            (requests + answers) as f64 / (matches as f64).max(1.0)
        );
    }
    Ok(())
}
