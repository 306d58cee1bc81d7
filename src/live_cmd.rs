//! The live commands, `watch` and `replay`: arguments, the state file and the library, then
//! [`strainmatch::runtime::live`] with the live view ([`strainmatch::live_view`]) on the terminal.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use clap::Args;

use strainmatch::checkpoint::{CheckpointStore, FileStore};
use strainmatch::codebook::Codebook;
use strainmatch::config::Config;
use strainmatch::events::Event;
use strainmatch::live_view::{self, Console, LiveView};
use strainmatch::report::{FrameTally, Outcome};
use strainmatch::runtime::live::{self, Start, Stream};
use strainmatch::sinks::{Inspect, JsonLines};
use strainmatch::sources::replay::ReplaySource;
use strainmatch::sources::watch::WatchSource;
use strainmatch::sources::{FrameSource, SourceItem, SystemClock};

use crate::{ConfigArgs, stderr_is_terminal, stdout_is_terminal};

/// Options of the live commands.
#[derive(Args)]
pub(crate) struct LiveCommon {
    /// A library to match against (from `library build`); without it, key frames are not labelled.
    #[arg(long, short)]
    library: Option<PathBuf>,
    /// Write events here instead of stdout (with --state, needed for an exact continuation of the log).
    #[arg(long, short = 'o', visible_alias = "out", value_name = "FILE")]
    events: Option<PathBuf>,
    /// No live view (on by default when stdout or stderr is a terminal). Frame warnings are still shown.
    #[arg(long, short)]
    quiet: bool,
    /// Save the whole pipeline state here every checkpoint.every frames and at shutdown; if the file
    /// exists, resume after the last input it holds and continue the event log exactly.
    #[arg(long, value_name = "FILE")]
    state: Option<PathBuf>,
    /// Bounded channel capacity between stages.
    #[arg(long, default_value_t = 16)]
    capacity: usize,
    /// Start over: forget the state in --state (even one made for another recording or configuration)
    /// and write a new event log.
    #[arg(long)]
    restart: bool,
}

#[derive(Args)]
pub(crate) struct LiveArgs {
    /// The directory to follow (files already there are processed first, in order). SIGINT or SIGTERM
    /// drains the pipeline and exits 0.
    dir: PathBuf,
    #[command(flatten)]
    live: LiveCommon,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Args)]
pub(crate) struct ReplayArgs {
    /// A recording: a directory of frames, a .pc2 file (with a mesh of the same name beside it), or a
    /// .gltf/.glb animation (FILE.gltf#ANIMATION or --animation).
    seq: PathBuf,
    /// Pace the replay at the recording's own rate.
    #[arg(long)]
    realtime: bool,
    #[command(flatten)]
    live: LiveCommon,
    #[command(flatten)]
    config: ConfigArgs,
}

/// The library of `--library` with its file's fingerprint (checkpoints remember which library they used).
fn load_library(path: Option<&Path>) -> Result<Option<(Arc<Codebook>, u64)>> {
    let Some(p) = path else { return Ok(None) };
    let bytes = fs::read(p).with_context(|| format!("reading {}", p.display()))?;
    let cb = Codebook::from_json_str_named(&String::from_utf8_lossy(&bytes), &p.display().to_string())?;
    Ok(Some((Arc::new(cb), strainmatch::checkpoint::fingerprint(&bytes))))
}

/// The first frame of the recording at `path`, if one reads (to check a checkpoint's recording on resume).
fn first_frame(path: &Path, config: &Config) -> Option<strainmatch::mesh::Frame> {
    let mut source = ReplaySource::open(path, &config.input, None).ok()?;
    std::iter::from_fn(|| source.next_item()).find_map(|item| match item {
        SourceItem::Frame(f) => Some(f),
        _ => None,
    })
}

/// Runs a live command: checks its state file, opens the source after what the state holds, and streams
/// events to the log (and the live view) until the source ends or a signal stops it.
fn run_live(
    recording: &Path,
    args: &LiveCommon,
    config: &Config,
    stop_reading_on_shutdown: bool,
    open: impl FnOnce(Option<u64>, Arc<AtomicBool>) -> Result<Box<dyn FrameSource>>,
) -> Result<Outcome> {
    if config.labels.sigma == strainmatch::config::SigmaPolicy::Global {
        return Err(strainmatch::labels::LabelError::GlobalNeedsSequence.into());
    }
    let shutdown = strainmatch::sources::shutdown_on_signals()?;
    let name = fs::canonicalize(recording).unwrap_or_else(|_| recording.to_path_buf()).display().to_string();
    let mut stream = Stream::new(name, config);
    stream.capacity = args.capacity;
    if let Some((codebook, fingerprint)) = load_library(args.library.as_deref())? {
        stream = stream.with_library(codebook, fingerprint);
    }
    let mut store = args.state.as_ref().map(FileStore::new);
    let probe = store.is_some().then(|| first_frame(recording, config)).flatten();
    let start =
        live::start(&stream, store.as_mut().map(|s| s as &mut dyn CheckpointStore), probe.as_ref(), args.restart)?;
    if let Start::Ended(_) = start {
        eprintln!(
            "{}: this stream already ended; nothing to resume (--restart runs it again)",
            args.state.as_deref().unwrap_or(Path::new("")).display()
        );
        return Ok(Outcome::clean());
    }
    let mut source = open(start.resume_after(), shutdown.clone())?;
    // The live view: on by default on a terminal. Its status line counts frames, so the chain emits frame
    // events for it; they go into the log only when events.frames asks for them.
    let target = live_view::view_target(args.quiet, args.events.is_none(), stdout_is_terminal(), stderr_is_terminal());
    stream.frame_events = target.is_some();
    let mut console =
        Console::new(target.map(|t| (LiveView::new(false), t)), true, FrameTally::new(config.input.on_error));
    let log_frames = config.events.frames;
    let mut sink = Inspect::new(JsonLines::new(args.events.as_deref()), |e: &Event| {
        console.event(e);
        log_frames || !matches!(e, Event::Frame { .. })
    });
    let flag = shutdown.clone();
    let items = std::iter::from_fn(move || {
        // A watch source drains what is complete and ends by itself on shutdown; a replay stops reading.
        if stop_reading_on_shutdown && flag.load(Ordering::Relaxed) {
            return None;
        }
        source.next_item()
    });
    let store = store.as_mut().map(|s| s as &mut dyn CheckpointStore);
    let outcome = live::run(&stream, start, items, &mut sink, store, Some(&shutdown))?;
    // Stopped before anything arrived: nothing to do but say what was not taken.
    for message in &outcome.untaken {
        eprintln!("strainmatch: {message}");
    }
    drop(sink);
    Ok(console.finish())
}

pub(crate) fn cmd_watch(args: LiveArgs) -> Result<Outcome> {
    let config = args.config.load()?;
    run_live(&args.dir, &args.live, &config, false, |resume_after, shutdown| {
        let source = WatchSource::start(&args.dir, &config.input, &config.watch, shutdown, resume_after)?;
        eprintln!("watching {} (SIGINT or SIGTERM to stop)", args.dir.display());
        Ok(Box::new(source))
    })
}

pub(crate) fn cmd_replay(args: ReplayArgs) -> Result<Outcome> {
    let config = args.config.load()?;
    run_live(&args.seq, &args.live, &config, true, |resume_after, _| {
        let mut source = ReplaySource::open(&args.seq, &config.input, resume_after)?;
        if args.realtime {
            source = source.with_pacing(Box::new(SystemClock::new()));
        }
        Ok(Box::new(source))
    })
}
