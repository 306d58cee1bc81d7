//! A live stream as a library: frames from a source through the standard chain into a sink, with
//! checkpoints in a store. The guarantees of `watch` and `replay`:
//!
//! - **Resume exactly.** A checkpoint is a consistent cut saved right after the events of the same inputs,
//!   with the log's position; a resumed run restores every stage, cuts the log back to that position and
//!   continues after the last stream position the state includes. Killed at any point (even SIGKILL) and
//!   restarted, the log equals an uninterrupted run's: every event once, in order, numbered continuously.
//! - **Bound to its stream.** A state made for another recording, configuration or library is refused with
//!   a typed error ([`CheckpointError`]) unless the caller starts over.
//! - **A finished stream stays finished**: its end is saved, and a restart runs nothing.
//!
//! Use [`start`] to decide where to begin (the source must then be opened after
//! [`Start::resume_after`]), then [`run`].

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::align::AlignError;
use crate::batch::{LibraryMatchError, SignatureLibraryError};
use crate::checkpoint::{Binding, Checkpoint, CheckpointError, CheckpointStore, StreamIdentity};
use crate::cluster::live::ClientFactory;
use crate::codebook::Codebook;
use crate::config::Config;
use crate::mesh::{Frame, Topology, TopologyError};
use crate::pipeline::{
    Chain, Ending, Input, Pipeline, PipelineError, RunOptions, StageSettings, StandardChain, run_inline, run_threaded,
};
use crate::sinks::{Checkpointing, Sink, SinkError};
use crate::sources::SourceItem;

/// Why a live stream cannot start or go on.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// A checkpoint cannot be read, saved, or used for this stream.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The sink failed.
    #[error(transparent)]
    Sink(#[from] SinkError),
    /// No frame arrived before the stream ended.
    #[error("{stream}: the stream ended before its first readable frame")]
    NoFrames {
        /// The stream.
        stream: String,
    },
    /// The first frame carries no faces (a PC2 cache without its mesh).
    #[error(
        "{origin}: the first frame carries no faces; it fixes the topology, so it must be an OBJ or PLY with faces"
    )]
    NoFaces {
        /// The frame.
        origin: String,
    },
    /// The first frame's faces do not make a mesh.
    #[error("{origin}: the first frame's faces do not make a mesh")]
    Topology {
        /// The frame.
        origin: String,
        /// Why.
        #[source]
        source: TopologyError,
    },
    /// The configuration does not suit a live stream.
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    /// The library does not suit the matching settings.
    #[error("the library cannot be matched with these [alignment] and [matching] settings")]
    Library(#[source] AlignError),
    /// The library's signatures do not suit the `[signature]` settings (metric `signature` or `fused`).
    #[error(transparent)]
    Signatures(#[from] SignatureLibraryError),
}

/// What a live stream is: its name (the recording's path), configuration and library, and how it runs.
#[derive(Debug, Clone)]
pub struct Stream<'a> {
    /// The source as the user named it (bound into checkpoints).
    pub name: String,
    /// The configuration.
    pub config: &'a Config,
    /// The library to match against, with its file's fingerprint (bound into checkpoints).
    pub library: Option<(Arc<Codebook>, u64)>,
    /// Bounded channel capacity between stages.
    pub capacity: usize,
    /// One thread per stage (`true`, live commands) or all on the calling thread (tests, replays in tests).
    pub threaded: bool,
    /// The chain emits a `frame` event for every frame even when `events.frames` is off (a live view counts
    /// frames); the sink decides what the log keeps. Not part of the stream's identity.
    pub frame_events: bool,
    /// The reference shards of a cluster hold the per-frame matcher's alignments
    /// ([`crate::cluster::live`]); the events and checkpoints are the same. Not part of the identity.
    pub shards: Option<ClientFactory>,
}

impl<'a> Stream<'a> {
    /// A stream named `name` under `config`, threaded, with channels of 16.
    pub fn new(name: impl Into<String>, config: &'a Config) -> Self {
        Self {
            name: name.into(),
            config,
            library: None,
            capacity: 16,
            threaded: true,
            frame_events: false,
            shards: None,
        }
    }

    /// The same stream matched against `codebook`, whose file has `fingerprint`.
    pub fn with_library(mut self, codebook: Arc<Codebook>, fingerprint: u64) -> Self {
        self.library = Some((codebook, fingerprint));
        self
    }

    /// The standard chain for `topology`.
    pub fn chain(&self, topology: &Topology) -> Result<StandardChain, LiveError> {
        let mut settings = StageSettings::from(self.config);
        settings.segments.frame_events |= self.frame_events;
        let mut pipeline = Pipeline::from_settings(topology, &settings)?;
        if let Some((codebook, _)) = &self.library {
            crate::batch::match_library(&mut pipeline, codebook.clone(), self.config).map_err(|e| match e {
                LibraryMatchError::Align(e) => LiveError::Library(e),
                LibraryMatchError::Signatures(e) => LiveError::Signatures(e),
            })?;
            if let Some(shards) = &self.shards {
                pipeline.share_frame_matcher(Box::new(shards.client()));
            }
        }
        Ok(pipeline.into_chain())
    }

    /// What binds this stream's checkpoints, for a recording of `identity`.
    pub fn binding(&self, identity: StreamIdentity) -> Binding {
        Binding {
            identity,
            config_digest: self.config.stream_digest(),
            library: self.library.as_ref().map(|(_, f)| *f),
        }
    }
}

/// Where a stream starts.
#[derive(Debug, Clone, PartialEq)]
pub enum Start {
    /// From nothing.
    Fresh,
    /// From a checkpoint of this stream.
    Resume(Box<Checkpoint>),
    /// The checkpoint says the stream already ended: nothing to do.
    Ended(Box<Checkpoint>),
}

impl Start {
    /// The last stream position already processed: open the source after it.
    pub fn resume_after(&self) -> Option<u64> {
        match self {
            Start::Resume(cp) => cp.resume_after,
            Start::Fresh | Start::Ended(_) => None,
        }
    }
}

/// Decides where `stream` starts: afresh without a store, with `restart` (the stored state is forgotten), or
/// when the store is empty; else from the stored checkpoint, once it is checked to belong to this stream.
/// `first_frame` is the recording's first frame read again, when it can be, so that a recording replaced
/// under the same name is noticed too.
pub fn start(
    stream: &Stream<'_>,
    store: Option<&mut dyn CheckpointStore>,
    first_frame: Option<&Frame>,
    restart: bool,
) -> Result<Start, LiveError> {
    let Some(store) = store else { return Ok(Start::Fresh) };
    if restart {
        store.clear()?;
        return Ok(Start::Fresh);
    }
    let Some(cp) = store.load()? else { return Ok(Start::Fresh) };
    let identity = match first_frame {
        Some(f) => StreamIdentity::of_frame(stream.name.clone(), f),
        None => StreamIdentity::named(stream.name.clone()),
    };
    cp.check_binding(&stream.binding(identity), &store.name())?;
    Ok(if cp.finished { Start::Ended(Box::new(cp)) } else { Start::Resume(Box::new(cp)) })
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Outcome {
    /// How the stream ended (`None`: nothing ran, the stream had already ended or stopped before a frame).
    pub ending: Option<Ending>,
    /// Checkpoints saved.
    pub checkpoints: u64,
    /// Stopped before the first frame: what the source reported and was not taken (the caller shows it).
    pub untaken: Vec<String>,
}

/// Runs `items` through `stream`'s chain into `sink`, saving checkpoints in `store` every
/// `checkpoint.every` inputs and, when `shutdown` is set at the end of input, a last one instead of
/// finishing (a pause). A fresh start takes the mesh from the first frame; a resumed one restores every
/// stage and continues the sink's log at the checkpoint.
pub fn run<'a>(
    stream: &Stream<'_>,
    start: Start,
    items: impl Iterator<Item = SourceItem> + Send,
    sink: &'a mut dyn Sink,
    store: Option<&'a mut dyn CheckpointStore>,
    shutdown: Option<&AtomicBool>,
) -> Result<Outcome, LiveError> {
    let mut items = items;
    let (chain, topology, identity, consumed, early) = match start {
        Start::Ended(_) => return Ok(Outcome::default()),
        Start::Resume(cp) => {
            let name = store.as_ref().map_or_else(|| "(checkpoint)".into(), |s| s.name());
            let topology = cp.topology(&name)?;
            let mut chain = stream.chain(&topology)?;
            chain.restore(&cp.stages).map_err(|source| CheckpointError::State { path: name, source })?;
            sink.resume(cp.log)?;
            tracing::info!(position = ?cp.resume_after, seq = cp.log.next_seq, "resuming {}", stream.name);
            (chain, topology, cp.binding.identity.clone(), cp.consumed, Vec::new())
        }
        Start::Fresh => {
            let mut early = Vec::new();
            let first = loop {
                match items.next() {
                    Some(SourceItem::Frame(f)) => break f,
                    Some(item) => early.push(Input::from(item)),
                    None if shutdown.is_some_and(|s| s.load(Ordering::Relaxed)) => {
                        let untaken = early
                            .iter()
                            .filter_map(|i| match i {
                                Input::Error { message, .. } => Some(message.clone()),
                                _ => None,
                            })
                            .collect();
                        return Ok(Outcome { untaken, ..Outcome::default() });
                    }
                    None => return Err(LiveError::NoFrames { stream: stream.name.clone() }),
                }
            };
            let faces = first.faces.clone().ok_or_else(|| LiveError::NoFaces { origin: first.origin.clone() })?;
            let topology = Topology::from_shared(first.positions.len(), faces)
                .map_err(|source| LiveError::Topology { origin: first.origin.clone(), source })?;
            let chain = stream.chain(&topology)?;
            // A fresh stream starts a new log (a run killed before its first checkpoint left one behind).
            sink.resume(crate::checkpoint::LogPosition::default())?;
            let identity = StreamIdentity::new(stream.name.clone(), &topology);
            early.push(Input::Frame(first));
            (chain, topology, identity, 0, early)
        }
    };
    let checkpoints = store.is_some();
    let every = stream.config.checkpoint.every;
    let ending = move || {
        if checkpoints && shutdown.is_some_and(|s| s.load(Ordering::Relaxed)) { Ending::Pause } else { Ending::Finish }
    };
    let options = RunOptions {
        capacity: stream.capacity,
        checkpoint_every: checkpoints.then_some(every),
        consumed,
        ending: &ending,
    };
    let mut out = Checkpointing::new(sink, store, stream.binding(identity), &topology);
    let inputs = early.into_iter().chain(items.map(Input::from));
    if stream.threaded {
        run_threaded(chain, inputs, options, |m| out.handle(m))?;
    } else {
        let mut chain = chain;
        run_inline(&mut chain, inputs, options, |m| out.handle(m))?;
    }
    Ok(Outcome { ending: out.ended, checkpoints: out.saved, untaken: Vec::new() })
}
