//! The runtime in-process: a stream killed at every checkpoint boundary and at random points resumes to the
//! uninterrupted event log (memory sink, memory store, a replay paced by a fake clock); every chain gives
//! the same messages inline and threaded; checkpoints are bound to their stream, and damaged or edited
//! ones give typed errors, never a panic.

use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use proptest::prelude::*;
use strainmatch::batch::{build_codebook, segment_frames};
use strainmatch::checkpoint::{Checkpoint, CheckpointError, CheckpointStore, LogPosition, MemoryStore, StreamIdentity};
use strainmatch::config::{Config, Metric};
use strainmatch::events::Event;
use strainmatch::mesh::{Frame, Topology};
use strainmatch::pipeline::{
    Chain, FrontSettings, FrontStage, Input, Node, Pipeline, RunOptions, StateError, Tap, run_inline, run_threaded,
};
use strainmatch::rng::SplitMix64;
use strainmatch::runtime::live::{self, Start, Stream};
use strainmatch::sinks::{MemorySink, Sink, SinkError};
use strainmatch::sources::replay::ReplaySource;
use strainmatch::sources::{FakeClock, FrameSource, SourceError, SourceItem};
use strainmatch::strain::StrainFrame;
use strainmatch::synth::{MotionKind, MotionParams, generate};

/// A stream of items: frames of a bending tube, with an unreadable file and a hole in the numbering.
fn items(frames: usize) -> (Vec<SourceItem>, Arc<Vec<[u32; 3]>>) {
    let seq = generate(
        MotionKind::BendTwo,
        &MotionParams { frames, speed: 3.0, around: 10, rings: 21, noise: 0.001, ..Default::default() },
    );
    let faces = Arc::new(seq.faces.clone());
    let mut out = Vec::new();
    for (i, p) in seq.frames.iter().enumerate() {
        let index = i as u64;
        if i == 7 {
            let error =
                strainmatch::io::ReadError::Content { origin: "frames/0007.obj".into(), reason: "cut short".into() };
            out.push(SourceItem::Error(SourceError::Read { index, error }));
            continue;
        }
        if i == 12 {
            out.push(SourceItem::Gap { after_number: 11, missing: vec![] });
        }
        out.push(SourceItem::Frame(Frame {
            index,
            time: i as f64 / 30.0,
            positions: p.clone(),
            faces: Some(faces.clone()),
            origin: format!("frames/{i:04}.obj"),
        }));
    }
    (out, faces)
}

/// The items a source opened after `resume_after` yields: positions `<= resume_after` are skipped, and a
/// gap is reported with the item after it.
fn after(items: &[SourceItem], resume_after: Option<u64>) -> Vec<SourceItem> {
    let mut out = Vec::new();
    let mut gap = None;
    for item in items {
        let position = match item {
            SourceItem::Frame(f) => Some(f.index),
            SourceItem::Error(e) => e.index(),
            SourceItem::Gap { .. } => {
                gap = Some(item.clone());
                continue;
            }
        };
        if position.is_some_and(|p| resume_after.is_some_and(|r| p <= r)) {
            gap = None;
            continue;
        }
        out.extend(gap.take());
        out.push(item.clone());
    }
    out
}

/// The first line where two logs differ (a short failure message).
fn first_difference(a: &[String], b: &[String]) -> String {
    match a.iter().zip(b).position(|(x, y)| x != y) {
        Some(i) => format!("line {i}:\n  {}\n  {}", a[i], b[i]),
        None => format!("lengths {} and {}", a.len(), b.len()),
    }
}

/// A library of two synthetic motions (with strain signatures, for the per-frame matcher).
fn library(config: &Config) -> Arc<strainmatch::codebook::Codebook> {
    let lib: Vec<_> = [MotionKind::BendTwo, MotionKind::Twist]
        .into_iter()
        .map(|k| {
            let s = generate(k, &MotionParams { frames: 30, speed: 3.0, around: 10, rings: 21, ..Default::default() });
            segment_frames(k.name(), &s.faces, &s.frames, config, Default::default()).unwrap()
        })
        .collect();
    let training = Config {
        codebook: strainmatch::config::CodebookSettings { k: 2, ..config.codebook.clone() },
        ..config.clone()
    };
    Arc::new(build_codebook(&lib, &training, None).unwrap())
}

fn config() -> Config {
    Config::from_toml_str("", "test", &["events.frames=true".into(), "checkpoint.every=4".into()]).unwrap()
}

/// A sink that fails (the process "dies") once it has taken `budget` events; what it took stays in the log.
struct Dying {
    sink: MemorySink,
    budget: u64,
}

impl Sink for Dying {
    fn event(&mut self, event: Event) -> Result<(), SinkError> {
        if self.budget == 0 {
            return Err(SinkError::Io { path: "killed".into(), source: std::io::Error::other("killed") });
        }
        self.budget -= 1;
        self.sink.event(event)
    }
    fn position(&self) -> LogPosition {
        self.sink.position()
    }
    fn flush(&mut self) -> Result<(), SinkError> {
        self.sink.flush()
    }
    fn resume(&mut self, at: LogPosition) -> Result<(), SinkError> {
        self.sink.resume(at)
    }
}

/// A store that dies right after its `budget`-th save is durable (a kill exactly at a checkpoint boundary).
struct DyingStore {
    store: MemoryStore,
    budget: u64,
}

impl CheckpointStore for DyingStore {
    fn load(&mut self) -> Result<Option<Checkpoint>, CheckpointError> {
        self.store.load()
    }
    fn save(&mut self, checkpoint: &Checkpoint) -> Result<(), CheckpointError> {
        self.store.save(checkpoint)?;
        if self.budget == 0 {
            return Err(CheckpointError::Io {
                path: "killed".into(),
                action: "write",
                source: std::io::Error::other("killed"),
            });
        }
        self.budget -= 1;
        Ok(())
    }
    fn clear(&mut self) -> Result<(), CheckpointError> {
        self.store.clear()
    }
    fn name(&self) -> String {
        self.store.name()
    }
}

/// Runs the stream once from whatever the store holds; `Ok(true)` when it finished.
fn attempt(
    stream: &Stream<'_>,
    all: &[SourceItem],
    sink: &mut dyn Sink,
    store: &mut dyn CheckpointStore,
) -> Result<bool, live::LiveError> {
    let first = match &all[0] {
        SourceItem::Frame(f) => f.clone(),
        _ => unreachable!(),
    };
    let start = live::start(stream, Some(&mut *store), Some(&first), false)?;
    if let Start::Ended(_) = start {
        return Ok(true);
    }
    let source = after(all, start.resume_after());
    let outcome = live::run(stream, start, source.into_iter(), sink, Some(store), None)?;
    Ok(outcome.ending == Some(strainmatch::pipeline::Ending::Finish))
}

fn uninterrupted(stream: &Stream<'_>, all: &[SourceItem]) -> Vec<String> {
    let mut sink = MemorySink::new();
    live::run(stream, Start::Fresh, all.iter().cloned(), &mut sink, None, None).unwrap();
    sink.lines()
}

#[test]
fn killed_at_every_checkpoint_boundary_resumes_to_the_uninterrupted_log() {
    let config = config();
    let (all, _) = items(40);
    // Without a library, and with one under the default metric: per-frame matching on signatures (lag 4,
    // so the signature stage's kept frames and the matcher's alignments are in every checkpoint).
    let codebook = library(&config);
    for (threaded, with_library) in [(false, false), (true, false), (false, true), (true, true)] {
        let mut stream = Stream { threaded, capacity: 2, ..Stream::new("frames", &config) };
        if with_library {
            stream = stream.with_library(codebook.clone(), 7);
        }
        let reference = uninterrupted(&stream, &all);
        assert!(reference.iter().any(|l| l.contains(r#""type":"key_frame""#)));
        assert_eq!(reference.iter().any(|l| l.contains(r#""metric":"signature""#)), with_library);
        // How many checkpoints an uninterrupted run with a store saves.
        let full = MemoryStore::new();
        assert!(attempt(&stream, &all, &mut MemorySink::new(), &mut full.clone()).unwrap());
        let saves = full.saves();
        assert!(saves >= 8, "{saves} checkpoints");
        for boundary in 0..saves {
            let (sink, store) = (MemorySink::new(), MemoryStore::new());
            let mut dying = DyingStore { store: store.clone(), budget: boundary };
            assert!(attempt(&stream, &all, &mut sink.clone(), &mut dying).is_err(), "the kill must interrupt");
            assert!(attempt(&stream, &all, &mut sink.clone(), &mut store.clone()).unwrap());
            let lines = sink.lines();
            assert!(
                lines == reference,
                "killed after checkpoint {boundary}, threaded {threaded}: {}",
                first_difference(&lines, &reference)
            );
        }
    }
}

#[test]
fn killed_at_random_points_again_and_again_resumes_to_the_uninterrupted_log() {
    let config = config();
    let (all, _) = items(40);
    let mut rng = SplitMix64::new(99);
    for threaded in [false, true] {
        let stream = Stream { threaded, capacity: 1, ..Stream::new("frames", &config) };
        let reference = uninterrupted(&stream, &all);
        for trial in 0..6 {
            let (sink, store) = (MemorySink::new(), MemoryStore::new());
            let mut kills = 0;
            loop {
                let mut dying = Dying { sink: sink.clone(), budget: rng.below(reference.len() as u64 / 3 + 1) };
                match attempt(&stream, &all, &mut dying, &mut store.clone()) {
                    Ok(done) => {
                        assert!(done);
                        break;
                    }
                    Err(live::LiveError::Sink(_)) => kills += 1,
                    Err(e) => panic!("{e}"),
                }
                assert!(kills < 200);
            }
            let lines = sink.lines();
            assert!(
                lines == reference,
                "trial {trial}, {kills} kills, threaded {threaded}: {}",
                first_difference(&lines, &reference)
            );
        }
    }
}

#[test]
fn a_paced_replay_paused_by_shutdown_resumes_to_the_same_log() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    let seq = generate(
        MotionKind::BendTwo,
        &MotionParams { frames: 30, speed: 3.0, around: 10, rings: 21, ..Default::default() },
    );
    strainmatch::io::write_obj_frames(&dir, &seq.faces, &seq.frames).unwrap();
    let config = config();
    let stream = Stream::new(dir.display().to_string(), &config);
    let open = |resume_after: Option<u64>, clock: &FakeClock| {
        ReplaySource::open(&dir, &config.input, resume_after).unwrap().with_pacing(Box::new(clock.clone()))
    };
    let clock = FakeClock::new();
    let mut source = open(None, &clock);
    let reference = {
        let mut sink = MemorySink::new();
        live::run(&stream, Start::Fresh, std::iter::from_fn(|| source.next_item()), &mut sink, None, None).unwrap();
        sink.lines()
    };
    // The fake clock advanced by the recording's duration without anyone waiting.
    assert!(
        (strainmatch::sources::Clock::now(&clock) - 29.0 / 30.0).abs() < 1e-9,
        "{}",
        strainmatch::sources::Clock::now(&clock)
    );
    for stop_at in [1u64, 5, 13, 22] {
        let (sink, store) = (MemorySink::new(), MemoryStore::new());
        let shutdown = AtomicBool::new(false);
        let clock = FakeClock::new();
        let mut source = open(None, &clock);
        let mut read = 0;
        let items = std::iter::from_fn(|| {
            if read == stop_at {
                shutdown.store(true, Ordering::Relaxed);
                return None;
            }
            read += 1;
            source.next_item()
        });
        let out = live::run(&stream, Start::Fresh, items, &mut sink.clone(), Some(&mut store.clone()), Some(&shutdown))
            .unwrap();
        assert_eq!(out.ending, Some(strainmatch::pipeline::Ending::Pause));
        let start = live::start(&stream, Some(&mut store.clone()), None, false).unwrap();
        assert_eq!(start.resume_after(), Some(stop_at - 1));
        let mut source = open(start.resume_after(), &clock);
        live::run(
            &stream,
            start,
            std::iter::from_fn(|| source.next_item()),
            &mut sink.clone(),
            Some(&mut store.clone()),
            None,
        )
        .unwrap();
        let lines = sink.lines();
        assert!(lines == reference, "paused after {stop_at} frames: {}", first_difference(&lines, &reference));
    }
}

/// Every output message of a chain, inline and threaded, with markers every `every` inputs.
fn both_drivers<C: Chain<In = Input>>(make: impl Fn() -> C, inputs: &[Input], every: u64) -> Vec<String>
where
    C::Out: std::fmt::Debug,
{
    let options = RunOptions { checkpoint_every: Some(every), ..RunOptions::default() };
    let mut inline = Vec::new();
    run_inline(&mut make(), inputs.to_vec(), options, |m| {
        inline.push(format!("{m:?}"));
        Ok::<(), Infallible>(())
    })
    .unwrap();
    assert!(inline.iter().any(|m| m.starts_with("Checkpoint")), "markers pass");
    assert!(inline.last().unwrap().starts_with("End"), "the end comes last");
    for capacity in [1, 64] {
        let mut threaded = Vec::new();
        run_threaded(make(), inputs.to_vec(), RunOptions { capacity, ..options }, |m| {
            threaded.push(format!("{m:?}"));
            Ok::<(), Infallible>(())
        })
        .unwrap();
        assert_eq!(threaded, inline, "capacity {capacity}");
    }
    inline
}

#[test]
fn every_chain_gives_the_same_messages_inline_and_threaded() {
    let (all, faces) = items(30);
    let inputs: Vec<Input> = all.into_iter().map(Input::from).collect();
    let config = config();
    let first = match &inputs[0] {
        Input::Frame(f) => f.positions.len(),
        _ => unreachable!(),
    };
    let topology = Topology::from_shared(first, faces.clone()).unwrap();
    // The standard chain, without and with a library.
    both_drivers(|| Pipeline::new(&topology, &config).unwrap().into_chain(), &inputs, 3);
    // With a library: the paper's key-frame matcher, and the per-frame signature matcher (the default).
    let codebook = library(&config);
    for metric in [Metric::Paper, Metric::Signature] {
        let config = Config { metric, ..config.clone() };
        let stream = Stream::new("frames", &config).with_library(codebook.clone(), 1);
        let with_library = both_drivers(|| stream.chain(&topology).unwrap(), &inputs, 5);
        let matches = with_library.iter().filter(|m| m.contains("Match")).count();
        assert!(matches > 0, "the library chain matches ({metric})");
        let per_frame = with_library.iter().filter(|m| m.contains("metric: Some(")).count();
        assert_eq!(per_frame > 0, metric == Metric::Signature, "{metric}: {per_frame} per-frame matches");
    }
    // Under on_error = stop the front stage ends the stream itself.
    let stop = Config {
        input: strainmatch::config::InputSettings {
            on_error: strainmatch::config::OnError::Stop,
            ..config.input.clone()
        },
        ..config.clone()
    };
    let stopped = both_drivers(|| Pipeline::new(&topology, &stop).unwrap().into_chain(), &inputs, 2);
    assert!(stopped.iter().filter(|m| m.contains("FrameError")).count() == 1);
    // A batch chain: strain tapped between the front stage and the labels.
    let tapped = || {
        let p = Pipeline::new(&topology, &config).unwrap();
        Node::new(p.front).then(Tap::new(|_: &StrainFrame| {})).then(p.labels).then(p.segments).then(p.post)
    };
    both_drivers(tapped, &inputs, 4);
    // The front stage alone.
    both_drivers(|| Node::new(FrontStage::new(&topology, &FrontSettings::from(&config))), &inputs, 1);
}

/// A checkpoint taken mid-stream, with its stream.
fn mid_stream_checkpoint() -> (Config, Vec<SourceItem>, Vec<u8>) {
    let config = config();
    let (all, _) = items(30);
    let stream = Stream { threaded: false, ..Stream::new("frames", &config) };
    let store = MemoryStore::new();
    let mut dying = DyingStore { store: store.clone(), budget: 3 };
    assert!(attempt(&stream, &all, &mut MemorySink::new(), &mut dying).is_err());
    let bytes = store.bytes().unwrap();
    (config, all, bytes)
}

#[test]
fn a_state_from_another_recording_or_configuration_or_library_is_refused() {
    let (config, all, bytes) = mid_stream_checkpoint();
    let store = MemoryStore::new();
    let first = match &all[0] {
        SourceItem::Frame(f) => f.clone(),
        _ => unreachable!(),
    };
    let try_start = |stream: &Stream<'_>, frame: Option<&Frame>| {
        store.set_bytes(Some(bytes.clone()));
        live::start(stream, Some(&mut store.clone()), frame, false)
    };
    let same = Stream::new("frames", &config);
    assert!(matches!(try_start(&same, Some(&first)), Ok(Start::Resume(_))));
    let other = Stream::new("other-frames", &config);
    let e = try_start(&other, Some(&first)).unwrap_err();
    assert!(matches!(e, live::LiveError::Checkpoint(CheckpointError::OtherRecording { .. })), "{e}");
    assert!(e.to_string().contains("another recording") && e.to_string().contains("--restart"), "{e}");
    // The same name, but the recording was replaced by one with another mesh.
    let mut replaced = first.clone();
    replaced.positions.pop();
    let e = try_start(&same, Some(&replaced)).unwrap_err();
    assert!(matches!(e, live::LiveError::Checkpoint(CheckpointError::OtherRecording { .. })), "{e}");
    let changed = Config::from_toml_str("", "t", &["events.frames=true".into(), "labels.tau=0.4".into()]).unwrap();
    let e = try_start(&Stream::new("frames", &changed), Some(&first)).unwrap_err();
    assert!(matches!(e, live::LiveError::Checkpoint(CheckpointError::OtherConfiguration { .. })), "{e}");
    // Settings that only say how the stream is followed and saved do not count.
    let every = Config::from_toml_str("", "t", &["events.frames=true".into(), "checkpoint.every=9".into()]).unwrap();
    assert!(matches!(try_start(&Stream::new("frames", &every), Some(&first)), Ok(Start::Resume(_))));
    // Asking to start over forgets the state.
    store.set_bytes(Some(bytes.clone()));
    assert_eq!(live::start(&other, Some(&mut store.clone()), Some(&first), true).unwrap(), Start::Fresh);
    assert!(store.bytes().is_none());
}

#[test]
fn a_finished_stream_is_not_run_twice() {
    let config = config();
    let (all, _) = items(20);
    let stream = Stream { threaded: false, ..Stream::new("frames", &config) };
    let (sink, store) = (MemorySink::new(), MemoryStore::new());
    assert!(attempt(&stream, &all, &mut sink.clone(), &mut store.clone()).unwrap());
    let before = sink.lines();
    let start = live::start(&stream, Some(&mut store.clone()), None, false).unwrap();
    assert!(matches!(start, Start::Ended(_)));
    assert!(attempt(&stream, &all, &mut sink.clone(), &mut store.clone()).unwrap());
    assert_eq!(sink.lines(), before);
}

/// Restores a checkpoint's bytes into a fresh chain for its stream: the typed result, never a panic.
fn restore(bytes: &[u8], config: &Config) -> Result<(), String> {
    let cp = Checkpoint::from_bytes(bytes, "state").map_err(|e| e.to_string())?;
    let topology = cp.topology("state").map_err(|e| e.to_string())?;
    let mut chain = Pipeline::new(&topology, config).unwrap().into_chain();
    chain.restore(&cp.stages).map_err(|e: StateError| e.to_string())
}

#[test]
fn damaged_states_give_typed_errors() {
    let (config, _, bytes) = mid_stream_checkpoint();
    assert_eq!(restore(&bytes, &config), Ok(()));
    let cut = &bytes[..bytes.len() - 3];
    assert!(matches!(Checkpoint::from_bytes(cut, "s"), Err(CheckpointError::Length { .. })));
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 2] ^= 0x10;
    assert!(matches!(Checkpoint::from_bytes(&flipped, "s"), Err(CheckpointError::Checksum { .. })));
    assert!(matches!(Checkpoint::from_bytes(b"{\"format\":1}", "s"), Err(CheckpointError::NotACheckpoint { .. })));
    let mut version = bytes.clone();
    version[8] = 9;
    assert!(matches!(Checkpoint::from_bytes(&version, "s"), Err(CheckpointError::Version { found: 9, .. })));
    // Hand-edited with a valid checksum: a stage with too few previous positions.
    let mut cp = Checkpoint::from_bytes(&bytes, "s").unwrap();
    cp.vertex_count += 1;
    let e = restore(&cp.to_bytes(), &config).unwrap_err();
    assert!(e.contains("front") && e.contains("vertices"), "{e}");
    let mut cp = Checkpoint::from_bytes(&bytes, "s").unwrap();
    cp.stages.swap(1, 2);
    let e = restore(&cp.to_bytes(), &config).unwrap_err();
    assert!(e.contains("stages"), "{e}");
    // Identity of the stream the state was made for.
    let cp = Checkpoint::from_bytes(&bytes, "s").unwrap();
    assert_eq!(cp.binding.identity.source, "frames");
    assert!(cp.binding.identity.same_recording(&StreamIdentity::named("frames")));
}

/// Re-encodes a checkpoint whose payload was edited, with a valid checksum (what a hand edit looks like).
fn with_payload(bytes: &[u8], edit: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    let mut payload = bytes[20..bytes.len() - 8].to_vec();
    edit(&mut payload);
    let mut out = bytes[..12].to_vec();
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&payload);
    out.extend_from_slice(&strainmatch::checkpoint::checksum(&payload).to_le_bytes());
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn mutated_states_never_panic(
        cut in any::<prop::sample::Index>(),
        at in any::<prop::sample::Index>(),
        value in any::<u8>(),
        len in 1usize..16,
        kind in 0u8..4,
    ) {
        static STATE: std::sync::OnceLock<(Config, Vec<u8>)> = std::sync::OnceLock::new();
        let (config, bytes) = STATE.get_or_init(|| {
            let (c, _, b) = mid_stream_checkpoint();
            (c, b)
        });
        let mutated = match kind {
            0 => bytes[..cut.index(bytes.len())].to_vec(),
            1 => {
                let mut b = bytes.clone();
                let i = at.index(b.len());
                b[i] ^= 1 << (value % 8);
                b
            }
            2 => with_payload(bytes, |p| {
                let i = at.index(p.len());
                let end = (i + len).min(p.len());
                for x in &mut p[i..end] {
                    *x = value;
                }
            }),
            _ => with_payload(bytes, |p| {
                let i = at.index(p.len());
                p.truncate(i);
            }),
        };
        // Whatever the bytes, the result is a value or a typed error.
        let _ = restore(&mutated, config);
        if kind < 2 && mutated != *bytes {
            prop_assert!(Checkpoint::from_bytes(&mutated, "s").is_err());
        }
    }
}

/// The stage states inside a checkpoint are written as one byte string (one copy): on the wire exactly
/// what the earlier sequence-of-numbers encoding wrote, so files saved before still load.
#[test]
fn stage_state_bytes_keep_their_wire_format() {
    #[derive(serde::Serialize)]
    struct Before {
        name: String,
        bytes: Vec<u8>,
    }
    let bytes: Vec<u8> = (0..=255u8).cycle().take(1000).collect();
    let now = strainmatch::pipeline::StageState { name: "front".into(), bytes: bytes.clone() };
    let encoded = postcard::to_allocvec(&now).unwrap();
    assert_eq!(encoded, postcard::to_allocvec(&Before { name: "front".into(), bytes }).unwrap());
    assert_eq!(postcard::from_bytes::<strainmatch::pipeline::StageState>(&encoded).unwrap(), now);
}

/// A file of the previous format (2: FNV-1a checksum, the same payload) still loads; a bad FNV checksum is
/// still refused.
#[test]
fn a_format_2_checkpoint_still_loads() {
    let (_, _, bytes) = mid_stream_checkpoint();
    let payload = &bytes[20..bytes.len() - 8];
    let mut old = b"SMSTATE\0".to_vec();
    old.extend_from_slice(&2u32.to_le_bytes());
    old.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    old.extend_from_slice(payload);
    old.extend_from_slice(&strainmatch::checkpoint::fingerprint(payload).to_le_bytes());
    assert_eq!(Checkpoint::from_bytes(&old, "s").unwrap(), Checkpoint::from_bytes(&bytes, "s").unwrap());
    let n = old.len();
    old[n - 1] ^= 1;
    assert!(matches!(
        Checkpoint::from_bytes(&old, "s"),
        Err(strainmatch::checkpoint::CheckpointError::Checksum { .. })
    ));
}

#[test]
fn streams_matched_against_one_library_share_its_quantised_signatures() {
    let config = config();
    let lib = library(&config);
    let (items, faces) = items(4);
    let Some(SourceItem::Frame(first)) = items.first() else { panic!("a frame first") };
    let topology = Topology::from_shared(first.positions.len(), faces).unwrap();
    let matched = |codebook: &Arc<strainmatch::codebook::Codebook>| {
        let mut p = Pipeline::new(&topology, &config).unwrap();
        strainmatch::batch::match_library(&mut p, codebook.clone(), &config).unwrap();
        p
    };
    let (a, b) = (matched(&lib), matched(&lib));
    let refs = |p: &Pipeline| p.frame_matcher().expect("a per-frame matcher").references().clone();
    assert!(Arc::ptr_eq(&refs(&a), &refs(&b)), "one copy for two streams of the same library");
    // Another library (even an equal copy) has its own, equal references.
    let copy = Arc::new((*lib).clone());
    let c = matched(&copy);
    assert!(!Arc::ptr_eq(&refs(&a), &refs(&c)));
    assert_eq!(*refs(&a), *refs(&c));
    assert_eq!(*refs(&a), *strainmatch::batch::signature_references(&lib, &config).unwrap());
    // The shared copy changes nothing in the events.
    let inputs: Vec<Input> = items.iter().cloned().map(Input::from).collect();
    assert_eq!(format!("{:?}", a.run(inputs.clone())), format!("{:?}", c.run(inputs)));
}
