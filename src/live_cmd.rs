//! The live commands, `watch` and `replay`: arguments, the state file and the library, then
//! [`strainmatch::runtime::live`] with the live view ([`strainmatch::live_view`]) on the terminal.
//! Several recordings or directories run together, one `live::run` per stream on a thread of its own in
//! the process of the worker that owns it ([`strainmatch::cluster::streams`]), each with its own log and
//! checkpoint; on several workers the library's references are sharded across them
//! ([`strainmatch::cluster::live`]).

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use clap::Args;

use strainmatch::checkpoint::{CheckpointStore, FileStore};
use strainmatch::cluster::ClusterArgs;
use strainmatch::cluster::live::{ClientFactory, ShardSpec};
use strainmatch::cluster::streams::StreamShape;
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
    /// Each stream's events go to DIR/NAME.jsonl (NAME as the batch commands name recordings, `/` written
    /// `-`); needed with more than one stream.
    #[arg(long, value_name = "DIR", conflicts_with = "events")]
    events_dir: Option<PathBuf>,
    /// Each stream's state goes to DIR/NAME.state, with the cluster shape in DIR/cluster-shape.txt (a
    /// state directory made with another --workers or other streams is refused).
    #[arg(long, value_name = "DIR", conflicts_with = "state")]
    state_dir: Option<PathBuf>,
    #[command(flatten)]
    cluster: ClusterArgs,
}

#[derive(Args)]
pub(crate) struct LiveArgs {
    /// The directories to follow (files already there are processed first, in order), each its own
    /// stream. SIGINT or SIGTERM drains every pipeline and exits 0.
    #[arg(required_unless_present = "streams_in")]
    dirs: Vec<PathBuf>,
    /// A directory of stream directories: each subdirectory of DIR (in name order; hidden ones and symbolic
    /// links are left out) is a stream, after the DIRS given. The set is fixed at start: a subdirectory
    /// made later is not followed until the next start (which the state directory's shape check refuses
    /// unless --restart, as any other change of streams).
    #[arg(long, value_name = "DIR")]
    streams_in: Option<PathBuf>,
    #[command(flatten)]
    live: LiveCommon,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Args)]
pub(crate) struct ReplayArgs {
    /// A recording: a directory of frames, a .pc2 file (with a mesh of the same name beside it), or a
    /// .gltf/.glb animation (FILE.gltf#ANIMATION or --animation). Several run together, each its own stream.
    #[arg(required = true)]
    seqs: Vec<PathBuf>,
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
#[allow(clippy::too_many_arguments)]
fn run_live(
    recording: &Path,
    args: &LiveCommon,
    out: &StreamOutputs,
    library: Option<(Arc<Codebook>, u64)>,
    config: &Config,
    stop_reading_on_shutdown: bool,
    shutdown: Arc<AtomicBool>,
    shards: Option<ClientFactory>,
    open: impl FnOnce(Option<u64>, Arc<AtomicBool>) -> Result<Box<dyn FrameSource>>,
) -> Result<Outcome> {
    let name = fs::canonicalize(recording).unwrap_or_else(|_| recording.to_path_buf()).display().to_string();
    let mut stream = Stream::new(name, config);
    stream.capacity = args.capacity;
    stream.shards = shards;
    if let Some((codebook, fingerprint)) = library {
        stream = stream.with_library(codebook, fingerprint);
    }
    let mut store = out.state.as_ref().map(FileStore::new);
    let probe = store.is_some().then(|| first_frame(recording, config)).flatten();
    let start =
        live::start(&stream, store.as_mut().map(|s| s as &mut dyn CheckpointStore), probe.as_ref(), args.restart)?;
    if let Start::Ended(_) = start {
        eprintln!(
            "{}: this stream already ended; nothing to resume (--restart runs it again)",
            out.state.as_deref().unwrap_or(Path::new("")).display()
        );
        return Ok(Outcome::clean());
    }
    let mut source = open(start.resume_after(), shutdown.clone())?;
    // The live view: on by default on a terminal. Its status line counts frames, so the chain emits frame
    // events for it; they go into the log only when events.frames asks for them.
    let target = live_view::view_target(out.quiet, out.events.is_none(), stdout_is_terminal(), stderr_is_terminal());
    stream.frame_events = target.is_some();
    let mut console =
        Console::new(target.map(|t| (LiveView::new(false), t)), true, FrameTally::new(config.input.on_error));
    let log_frames = config.events.frames;
    let mut sink = Inspect::new(JsonLines::new(out.events.as_deref()), |e: &Event| {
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

/// Where one stream's events and state go, and whether it may show the live view.
struct StreamOutputs {
    events: Option<PathBuf>,
    state: Option<PathBuf>,
    quiet: bool,
}

/// Opens a stream's source: `(recording, resume_after, shutdown)`.
type OpenSource<'a> = dyn Fn(&Path, Option<u64>, Arc<AtomicBool>) -> Result<Box<dyn FrameSource>> + Sync + 'a;

/// The file name of stream `name` in an events or state directory.
fn file_name(name: &str, extension: &str) -> String {
    format!("{}.{extension}", name.replace('/', "-"))
}

/// Runs every recording of `paths` as its own stream: one alone exactly as always; several each on a
/// thread of its owning worker (stream `i` on worker `i % workers`), with per-stream files in the events
/// and state directories. `open(path, resume_after, shutdown)` opens a stream's source.
fn run_streams(
    paths: &[PathBuf],
    args: &LiveCommon,
    config: &Config,
    stop_reading_on_shutdown: bool,
    open: &OpenSource<'_>,
) -> Result<Outcome> {
    if config.labels.sigma == strainmatch::config::SigmaPolicy::Global {
        return Err(strainmatch::labels::LabelError::GlobalNeedsSequence.into());
    }
    let argv: Vec<String> = std::env::args().collect();
    let shape = args.cluster.shape(strainmatch::cluster::job_digest(&argv))?;
    if paths.len() > 1 && args.events_dir.is_none() {
        anyhow::bail!("{} streams need --events-dir DIR (each stream's events go to DIR/NAME.jsonl)", paths.len());
    }
    if paths.len() > 1 && args.state.is_some() {
        anyhow::bail!("{} streams need --state-dir DIR, not --state (each stream has its own state)", paths.len());
    }
    let library = load_library(args.library.as_deref())?;
    let shutdown = strainmatch::sources::shutdown_on_signals()?;
    let outputs: Vec<StreamOutputs> = if args.events_dir.is_none() && args.state_dir.is_none() {
        vec![StreamOutputs { events: args.events.clone(), state: args.state.clone(), quiet: args.quiet }]
    } else {
        let named = strainmatch::names::resolve_paths(paths)?;
        let names: Vec<String> = named.iter().map(|n| n.name.clone()).collect();
        let mut files: Vec<String> = names.iter().map(|n| file_name(n, "")).collect();
        files.sort();
        if let Some(w) = files.windows(2).find(|w| w[0] == w[1]) {
            anyhow::bail!("two streams would write the same files {}*; name their folders apart", w[0]);
        }
        for dir in [&args.events_dir, &args.state_dir].into_iter().flatten() {
            fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        if let Some(dir) = &args.state_dir {
            StreamShape::new(&names, shape.processes, shape.workers).check_or_write(dir, args.restart)?;
        }
        names
            .iter()
            .map(|n| StreamOutputs {
                events: args.events_dir.as_ref().map(|d| d.join(file_name(n, "jsonl"))).or_else(|| args.events.clone()),
                state: args.state_dir.as_ref().map(|d| d.join(file_name(n, "state"))).or_else(|| args.state.clone()),
                quiet: args.quiet || paths.len() > 1,
            })
            .collect()
    };
    let one = |i: usize, shards: Option<ClientFactory>| -> Result<Outcome> {
        let path = &paths[i];
        let result = run_live(
            path,
            args,
            &outputs[i],
            library.clone(),
            config,
            stop_reading_on_shutdown,
            shutdown.clone(),
            shards,
            |resume_after, shutdown| open(path, resume_after, shutdown),
        );
        if result.is_err() && paths.len() > 1 {
            // One stream failed: the others drain, save their state and stop, as on SIGTERM.
            shutdown.store(true, Ordering::Relaxed);
        }
        result.with_context(|| format!("stream {}", path.display()))
    };
    if shape.is_single() && paths.len() == 1 {
        return one(0, None);
    }
    // On a cluster the library's references are sharded across the workers (when there is per-frame
    // matching to share); each stream runs on a thread of its own in the process of its owner worker (a
    // watch never ends, so a worker cannot take its streams one after another).
    let spec = match &library {
        Some((codebook, _)) if !shape.is_single() && config.metric != strainmatch::config::Metric::Paper => {
            Some(ShardSpec {
                references: strainmatch::batch::shared_signature_references(codebook, config)?,
                decay: config.signature.live_decay,
            })
        }
        _ => None,
    };
    let (results, summary) = strainmatch::cluster::live::run_streams(&shape, spec, paths.len(), one)?;
    for (worker, requests, answers) in &summary.workers {
        eprintln!(
            "cluster worker {worker} of {}: live, {requests} request bytes and {answers} answer bytes sent to other \
             workers",
            shape.peers()
        );
    }
    let results: Vec<Result<Outcome>> = results.into_iter().map(|(_, r)| r).collect();
    let mut total = Outcome::clean();
    let mut failed = None;
    for r in results {
        match r {
            Ok(o) => {
                total.frames_skipped += o.frames_skipped;
                total.frames_missing += o.frames_missing;
                total.stopped |= o.stopped;
                total.sequences_skipped.extend(o.sequences_skipped);
                total.sequences_truncated.extend(o.sequences_truncated);
            }
            Err(e) => {
                eprintln!("strainmatch: error: {e:#}");
                failed.get_or_insert(e);
            }
        }
    }
    match failed {
        Some(e) => Err(e),
        None => Ok(total),
    }
}

/// The subdirectories of `root` that are streams: real directories (not followed through a symbolic
/// link), not hidden, in name order.
fn stream_dirs(root: &Path) -> Result<Vec<PathBuf>> {
    let mut dirs = Vec::new();
    for entry in fs::read_dir(root).with_context(|| format!("reading the stream directories in {}", root.display()))? {
        let entry = entry.with_context(|| format!("reading {}", root.display()))?;
        let hidden = entry.file_name().to_string_lossy().starts_with('.');
        if !hidden && entry.file_type().is_ok_and(|t| t.is_dir()) {
            dirs.push(entry.path());
        }
    }
    dirs.sort();
    if dirs.is_empty() {
        anyhow::bail!("{}: no stream directory in it (--streams-in wants one subdirectory per stream)", root.display());
    }
    Ok(dirs)
}

pub(crate) fn cmd_watch(args: LiveArgs) -> Result<Outcome> {
    let config = args.config.load()?;
    let mut dirs = args.dirs.clone();
    if let Some(root) = &args.streams_in {
        dirs.extend(stream_dirs(root)?);
    }
    run_streams(&dirs, &args.live, &config, false, &|dir, resume_after, shutdown| {
        let source = WatchSource::start(dir, &config.input, &config.watch, shutdown, resume_after)?;
        eprintln!("watching {} (SIGINT or SIGTERM to stop)", dir.display());
        Ok(Box::new(source))
    })
}

pub(crate) fn cmd_replay(args: ReplayArgs) -> Result<Outcome> {
    let config = args.config.load()?;
    run_streams(&args.seqs, &args.live, &config, true, &|seq, resume_after, _| {
        let mut source = ReplaySource::open(seq, &config.input, resume_after)?;
        if args.realtime {
            source = source.with_pacing(Box::new(SystemClock::new()));
        }
        Ok(Box::new(source))
    })
}
