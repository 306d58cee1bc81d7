//! The pipeline: the stages composed, driven either directly ([`Pipeline`], for batch commands and tests)
//! or one thread per stage with bounded channels ([`run_threaded`], for live commands). Both drivers call
//! the same stage functions in the same order, so they give identical events (a test asserts it).
//!
//! Stages: [`FrontStage`] (frame order and topology checks, strain), [`Labeler`], [`SegmentStage`]
//! (segments, key frames, per-frame events) and [`PostStage`] (codebook labels and live matching, when a
//! codebook is loaded). This module owns threads and channels; the stages themselves do no I/O.

use std::collections::VecDeque;
use std::sync::Arc;

use crossbeam_channel::{Receiver, Sender, bounded};
use serde::{Deserialize, Serialize};

use crate::align::live::{LiveMatcher, LiveReference};
use crate::align::{AlignError, Normalisation, Scoring, Symbol};
use crate::codebook::{Codebook, ReferenceSequence};
use crate::config::{Config, OnError};
use crate::events::{Event, MatchEntry};
use crate::io::ReadError;
use crate::io::resample::Resampler;
use crate::labels::{LabelError, LabelFrame, Labeler};
use crate::math::Vec3;
use crate::mesh::{Frame, FrameError, Topology};
use crate::segment::Segmenter;
use crate::sources::{SourceError, SourceItem};
use crate::strain::{StrainFrame, StrainStage};

/// What a source hands the pipeline.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// A frame.
    Frame(Frame),
    /// A frame that could not be read.
    Error {
        /// File or element.
        origin: String,
        /// Reason.
        message: String,
        /// Stream position the unreadable file occupies, if any (for resuming after it).
        position: Option<u64>,
    },
    /// Frames that never arrived.
    Gap {
        /// Last file number before the gap.
        after_number: u64,
        /// Missing numbers.
        missing: Vec<u64>,
    },
}

/// A stage output shown to an observer (see [`Pipeline::push_observed`]).
#[derive(Debug, Clone, Copy)]
pub enum Observed<'a> {
    /// A frame's strain (before smoothing).
    Strain(&'a StrainFrame),
    /// A frame's labels.
    Labels(&'a LabelFrame),
}

impl From<SourceItem> for Input {
    fn from(item: SourceItem) -> Self {
        match item {
            SourceItem::Frame(f) => Input::Frame(f),
            SourceItem::Gap { after_number, missing } => Input::Gap { after_number, missing },
            SourceItem::Error(e) => {
                let origin = match &e {
                    SourceError::Read { error, .. } | SourceError::Rejected { error, .. } => read_error_origin(error),
                    SourceError::Late { path, .. }
                    | SourceError::Incomplete { path, .. }
                    | SourceError::Source { path, .. } => path.clone(),
                };
                Input::Error { origin, message: e.to_string(), position: e.index() }
            }
        }
    }
}

fn read_error_origin(e: &ReadError) -> String {
    match e {
        ReadError::Io { path, .. } | ReadError::Extension { path } => path.clone(),
        ReadError::Line { origin, .. } | ReadError::Byte { origin, .. } | ReadError::Content { origin, .. } => {
            origin.clone()
        }
        ReadError::DuplicateNumber { second, .. } => second.clone(),
    }
}

/// In-memory frames as inputs (synthetic motions, tests, examples): frame `i` at time `i / fps`, named
/// `name#i`, without faces (the topology is given to the pipeline directly).
pub fn inputs_from_positions<'a>(
    name: &'a str,
    frames: impl IntoIterator<Item = &'a Vec<Vec3>> + 'a,
    fps: f64,
) -> impl Iterator<Item = Input> + 'a {
    frames.into_iter().enumerate().map(move |(i, p)| {
        Input::Frame(Frame {
            index: i as u64,
            time: i as f64 / fps,
            positions: p.clone(),
            faces: None,
            origin: format!("{name}#{i}"),
        })
    })
}

/// Why the pipeline cannot start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PipelineError {
    /// Labelling settings unusable in this mode.
    #[error(transparent)]
    Labels(#[from] LabelError),
}

/// One output of the front stage (an input gives one, or with resampling zero or several).
#[derive(Debug, Clone, PartialEq)]
pub enum FrontOutput {
    /// A frame's strain.
    Strain(StrainFrame),
    /// An event to pass through (errors, gaps).
    Event(Event),
    /// An error under `on_error = stop`: the event, then the stream ends.
    Stop(Event),
}

/// Frame checks and strain.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FrontStage {
    topology: Topology,
    strain: StrainStage,
    on_error: OnError,
    /// Resampling to `resample.fps`, when on; after the checks, before strain.
    resampler: Option<Resampler>,
    last_index: Option<u64>,
    /// Last stream position consumed (a frame's index, or an unreadable file's position).
    last_position: Option<u64>,
    last_time: Option<f64>,
    /// Frames rejected so far.
    pub errors: u64,
}

impl FrontStage {
    /// A front stage for `topology`.
    pub fn new(topology: &Topology, config: &Config) -> Self {
        Self {
            topology: topology.clone(),
            strain: StrainStage::new(topology, &config.strain),
            on_error: config.input.on_error,
            resampler: (config.resample.fps > 0.0)
                .then(|| Resampler::with_max_gap(config.resample.fps, config.resample.max_gap)),
            last_index: None,
            last_position: None,
            last_time: None,
            errors: 0,
        }
    }

    /// Checks and processes one input. A frame gives its strain; with resampling it gives the strain of
    /// every resampled frame it completes (zero or more).
    pub fn push(&mut self, input: Input) -> Vec<FrontOutput> {
        let reject = |this: &mut Self, origin: String, message: String| {
            this.errors += 1;
            let ev = Event::FrameError { origin, message };
            vec![match this.on_error {
                OnError::Skip => FrontOutput::Event(ev),
                OnError::Stop => FrontOutput::Stop(ev),
            }]
        };
        match input {
            Input::Frame(frame) => {
                if let Some(prev) = self.last_index
                    && (frame.index <= prev || self.last_time.is_some_and(|t| frame.time < t))
                {
                    let err =
                        FrameError::OutOfOrder { origin: frame.origin.clone(), index: frame.index, previous: prev };
                    return reject(self, frame.origin, err.to_string());
                }
                if let Err(err) = self.topology.check_frame(&frame) {
                    return reject(self, frame.origin.clone(), err.to_string());
                }
                self.last_index = Some(frame.index);
                self.last_position = self.last_position.max(Some(frame.index));
                self.last_time = Some(frame.time);
                match &mut self.resampler {
                    None => vec![FrontOutput::Strain(self.strain.push(&frame))],
                    Some(r) => {
                        let origin = frame.origin.clone();
                        let frames = r.push(frame);
                        let mut out = match r.take_gap() {
                            Some(gap) => {
                                let message = format!(
                                    "{:.6} s after {}: more than resample.max_gap, not interpolated across; \
                                     resampling restarts at this frame",
                                    gap.seconds, gap.from
                                );
                                reject(self, origin, message)
                            }
                            None => Vec::new(),
                        };
                        if matches!(out.last(), Some(FrontOutput::Stop(_))) {
                            return out;
                        }
                        out.extend(frames.iter().map(|f| FrontOutput::Strain(self.strain.push(f))));
                        out
                    }
                }
            }
            Input::Error { origin, message, position } => {
                if position.is_some() {
                    self.last_position = self.last_position.max(position);
                }
                reject(self, origin, message)
            }
            Input::Gap { after_number, missing } => vec![FrontOutput::Event(Event::Gap { after_number, missing })],
        }
    }
}

/// Segments, key frames and per-frame events.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SegmentStage {
    segmenter: Segmenter,
    frame_events: bool,
}

impl SegmentStage {
    /// A segment stage for `topology`.
    pub fn new(topology: &Topology, config: &Config) -> Self {
        Self { segmenter: Segmenter::new(topology, &config.segments), frame_events: config.events.frames }
    }

    /// Events of one labelled frame.
    pub fn push(&mut self, frame: &LabelFrame) -> Vec<Event> {
        let mut events = Vec::new();
        if self.frame_events {
            events.push(Event::Frame {
                frame: frame.index,
                time: frame.time,
                sigma: frame.sigma,
                threshold: frame.threshold,
                deformed: frame.deformed_count,
                degenerate: frame.counts.degenerate,
                capped: frame.counts.capped,
            });
        }
        events.extend(self.segmenter.push(frame));
        events
    }

    /// Events at the end of the stream (open segments end, pending key frames are emitted).
    pub fn finish(&mut self, errors: u64) -> Vec<Event> {
        let mut events = self.segmenter.finish();
        let c = self.segmenter.counters();
        events.push(Event::Summary {
            frames: c.frames,
            key_frames: c.key_frames,
            segments: c.significant,
            noise_segments: c.noise,
            errors,
        });
        events
    }

    /// The segmenter.
    pub fn segmenter(&self) -> &Segmenter {
        &self.segmenter
    }

    /// The segmenter, mutably.
    pub fn segmenter_mut(&mut self) -> &mut Segmenter {
        &mut self.segmenter
    }
}

/// Stages after segmentation: each key frame gets its codebook label (nearest centre of its projected
/// embedding), then the live matcher scores the recent key frames against every reference and a `match`
/// event follows the key frame. Without a codebook it passes events through unchanged.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct PostStage {
    /// The codebook (not checkpointed: it is reloaded from its file).
    #[serde(skip)]
    codebook: Option<Arc<Codebook>>,
    matcher: Option<LiveMatcher>,
    embeddings: bool,
    /// Frame index of every live key frame pushed to the matcher, by live position (the oldest are
    /// dropped once outside the window).
    live_frames: VecDeque<(usize, u64)>,
    window: usize,
}

impl PostStage {
    /// A post stage matching against the references of `codebook`, with `[alignment]` and `[matching]`.
    pub fn with_codebook(codebook: Arc<Codebook>, config: &Config) -> Result<Self, AlignError> {
        let embeddings = config.alignment.symbols == "embeddings";
        let scoring = Scoring::from_settings(&codebook.centres, &config.alignment)?;
        let references = codebook
            .references
            .iter()
            .map(|r| LiveReference { name: r.name.clone(), symbols: reference_symbols(r, embeddings) })
            .collect();
        let normalisation = config.alignment.normalize.parse::<Normalisation>().unwrap_or(Normalisation::Geometric);
        let matcher = LiveMatcher::new(references, scoring, config.matching.window, config.matching.top)?
            .with_normalisation(normalisation);
        Ok(Self {
            codebook: Some(codebook),
            matcher: Some(matcher),
            embeddings,
            live_frames: VecDeque::new(),
            window: config.matching.window,
        })
    }

    /// Re-attaches the codebook after a checkpoint was loaded.
    pub fn attach_codebook(&mut self, codebook: Arc<Codebook>) {
        self.codebook = Some(codebook);
    }

    /// Passes `event` on, labelling key frames and adding match events when a codebook is loaded.
    pub fn push(&mut self, event: Event) -> Vec<Event> {
        let Event::KeyFrame(mut kf) = event else { return vec![event] };
        let (Some(codebook), Some(matcher)) = (&self.codebook, &mut self.matcher) else {
            return vec![Event::KeyFrame(kf)];
        };
        let label = codebook.label(&kf.graph);
        let symbol = if self.embeddings {
            Symbol::Embedding(label.embedding.clone())
        } else {
            Symbol::Label(label.label as u32)
        };
        kf.label = Some(label.label);
        kf.label_distance = Some(label.distance);
        kf.embedding = Some(label.embedding);
        let (frame, time) = (kf.frame, kf.time);
        let mut out = vec![Event::KeyFrame(kf)];
        let position = matcher.pushed();
        match matcher.push(symbol) {
            Ok(update) => {
                self.live_frames.push_back((position, frame));
                if self.window > 0 {
                    while self.live_frames.len() > self.window {
                        self.live_frames.pop_front();
                    }
                }
                let live_frame =
                    |p: usize| self.live_frames.iter().find(|(q, _)| *q == p).map(|(_, f)| *f).unwrap_or(frame);
                let best = update
                    .best
                    .iter()
                    .map(|r| {
                        let reference = &codebook.references[r.reference];
                        let ref_frame = |p: usize| reference.frames.get(p).copied().unwrap_or(0);
                        MatchEntry {
                            reference: r.name.clone(),
                            delta: r.delta,
                            rho: r.rho,
                            live_frames: Some([live_frame(r.live_span.0), live_frame(r.live_span.1)]),
                            reference_frames: Some([ref_frame(r.ref_span.0), ref_frame(r.ref_span.1)]),
                        }
                    })
                    .collect();
                let window = (update.key_frame + 1 - update.window_start) as u32;
                out.push(Event::Match { frame, time, window, best });
            }
            Err(e) => out.push(Event::FrameError { origin: format!("key frame {frame}"), message: e.to_string() }),
        }
        out
    }
}

/// A reference's key frames as alignment symbols.
pub fn reference_symbols(r: &ReferenceSequence, embeddings: bool) -> Vec<Symbol> {
    if embeddings {
        r.embeddings.iter().cloned().map(Symbol::Embedding).collect()
    } else {
        r.labels.iter().map(|&l| Symbol::Label(l as u32)).collect()
    }
}

/// The whole pipeline, driven directly.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Pipeline {
    front: FrontStage,
    labels: Labeler,
    segments: SegmentStage,
    post: PostStage,
    stopped: bool,
}

impl Pipeline {
    /// A live pipeline (σ policies `running`, `window`, `fixed`).
    pub fn new(topology: &Topology, config: &Config) -> Result<Self, PipelineError> {
        let labels = Labeler::new(topology, &config.labels)?;
        Ok(Self::assemble(topology, config, labels))
    }

    /// A batch pipeline whose σ comes from the mean strain of the whole sequence (policy `global`).
    pub fn with_global_mean(topology: &Topology, config: &Config, mean: f64) -> Self {
        Self::assemble(topology, config, Labeler::with_global_mean(topology, &config.labels, mean))
    }

    fn assemble(topology: &Topology, config: &Config, labels: Labeler) -> Self {
        Self {
            front: FrontStage::new(topology, config),
            labels,
            segments: SegmentStage::new(topology, config),
            post: PostStage::default(),
            stopped: false,
        }
    }

    /// Replaces the post stage (codebook labelling, matching).
    pub fn set_post(&mut self, post: PostStage) {
        self.post = post;
    }

    /// Whether an error under `on_error = stop` has ended the stream.
    pub fn stopped(&self) -> bool {
        self.stopped
    }

    /// The segment stage (counters, pending key frames).
    pub fn segments(&self) -> &SegmentStage {
        &self.segments
    }

    /// The segment stage, mutably (to record finished segments in batch commands).
    pub fn segments_mut(&mut self) -> &mut SegmentStage {
        &mut self.segments
    }

    /// Processes one input; returns its events. After a stop, inputs are ignored.
    pub fn push(&mut self, input: Input) -> Vec<Event> {
        self.push_observed(input, &mut |_| {})
    }

    /// As [`Pipeline::push`], showing `observe` each frame's strain and labels on the way (batch dumps).
    pub fn push_observed(&mut self, input: Input, observe: &mut dyn FnMut(Observed<'_>)) -> Vec<Event> {
        if self.stopped {
            return Vec::new();
        }
        let mut out = Vec::new();
        for front in self.front.push(input) {
            match front {
                FrontOutput::Strain(s) => {
                    observe(Observed::Strain(&s));
                    let l = self.labels.push(s);
                    observe(Observed::Labels(&l));
                    for e in self.segments.push(&l) {
                        out.extend(self.post.push(e));
                    }
                }
                FrontOutput::Event(e) => out.extend(self.post.push(e)),
                FrontOutput::Stop(e) => {
                    out.extend(self.post.push(e));
                    self.stopped = true;
                }
            }
        }
        out
    }

    /// Ends the stream.
    pub fn finish(&mut self) -> Vec<Event> {
        let mut out = Vec::new();
        for e in self.segments.finish(self.front.errors) {
            out.extend(self.post.push(e));
        }
        out
    }
}

/// Runs every input through `pipeline` directly and returns all events (tests, batch commands).
pub fn run_direct(mut pipeline: Pipeline, inputs: impl IntoIterator<Item = Input>) -> Vec<Event> {
    let mut events = Vec::new();
    for input in inputs {
        events.extend(pipeline.push(input));
        if pipeline.stopped() {
            break;
        }
    }
    events.extend(pipeline.finish());
    events
}

/// The whole pipeline's state at a frame boundary: what a checkpoint holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PipelineState {
    /// Format version of the state (bumped on incompatible changes).
    pub version: u32,
    /// Last stream position the state includes (`None` before any): a resumed source starts after it.
    pub last_position: Option<u64>,
    /// Stream inputs consumed (frames and errors), for resuming the source.
    pub consumed: u64,
    /// The stages.
    pub pipeline: Pipeline,
}

/// Version of [`PipelineState`].
pub const STATE_VERSION: u32 = 1;

impl Pipeline {
    /// Index of the last frame accepted by the front stage.
    pub fn last_frame(&self) -> Option<u64> {
        self.front.last_index
    }

    /// The post stage, mutably (to re-attach a codebook after loading a checkpoint).
    pub fn post_mut(&mut self) -> &mut PostStage {
        &mut self.post
    }
}

/// What the threaded runtime hands its sink, in stream order.
#[derive(Debug, Clone)]
pub enum RunOutput {
    /// An event.
    Event(Event),
    /// A consistent snapshot of every stage after the same input (every `checkpoint_every` frames, and at
    /// the end of input when it was not a true end of stream).
    Checkpoint(Box<PipelineState>),
    /// The last output: how the run ended.
    Ended(Ending),
}

/// How the threaded runtime ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// The input is complete: open segments end, pending key frames are emitted, a summary follows.
    Finish,
    /// The input pauses (shutdown with a state file): a last checkpoint is taken instead of finishing, so
    /// that a resumed run continues the event log exactly.
    Pause,
}

/// A checkpoint marker on its way through the stages, each adding its own state.
struct Marker {
    last_position: Option<u64>,
    consumed: u64,
    front: FrontStage,
    labels: Option<Labeler>,
    segments: Option<SegmentStage>,
}

impl Marker {
    fn complete(self, post: &PostStage) -> Box<PipelineState> {
        Box::new(PipelineState {
            version: STATE_VERSION,
            last_position: self.last_position,
            consumed: self.consumed,
            pipeline: Pipeline {
                front: self.front,
                labels: self.labels.expect("the label stage fills the marker"),
                segments: self.segments.expect("the segment stage fills the marker"),
                post: post.clone(),
                stopped: false,
            },
        })
    }
}

enum StrainMsg {
    Strain(StrainFrame),
    Event(Event),
    Checkpoint(Box<Marker>),
    End { errors: u64, ending: Ending, marker: Option<Box<Marker>> },
}

enum LabelMsg {
    Labels(LabelFrame),
    Event(Event),
    Checkpoint(Box<Marker>),
    End { errors: u64, ending: Ending, marker: Option<Box<Marker>> },
}

enum SegMsg {
    Event(Event),
    Checkpoint(Box<Marker>),
    End { ending: Ending, marker: Option<Box<Marker>> },
}

/// Runs the pipeline one thread per stage, connected by bounded channels of `capacity` (back-pressure: a
/// slow sink slows the source, nothing queues without bound). `sink` is called on the calling thread for
/// every event, in order; if it returns an error the stages wind down and the error is returned.
pub fn run_threaded<I, S, E>(pipeline: Pipeline, inputs: I, capacity: usize, mut sink: S) -> Result<(), E>
where
    I: IntoIterator<Item = Input> + Send,
    I::IntoIter: Send,
    S: FnMut(Event) -> Result<(), E>,
{
    let options = RunOptions { capacity, checkpoint_every: None, consumed: 0 };
    run_threaded_with(pipeline, inputs, options, &|| Ending::Finish, |out| match out {
        RunOutput::Event(e) => sink(e),
        RunOutput::Checkpoint(_) | RunOutput::Ended(_) => Ok(()),
    })
}

/// Options of [`run_threaded_with`].
#[derive(Debug, Clone, Copy)]
pub struct RunOptions {
    /// Bounded channel capacity between stages.
    pub capacity: usize,
    /// Take a checkpoint every this many frames (`None`: never).
    pub checkpoint_every: Option<u64>,
    /// Inputs already consumed before this run (a resumed run), carried into the checkpoints.
    pub consumed: u64,
}

/// As [`run_threaded`], with checkpoints: the front stage inserts a marker after every
/// `checkpoint_every` frames; each stage adds its state to the marker as it passes, so the snapshot the sink
/// receives is consistent (every stage after the same input) and comes after exactly the events that input
/// produced. `ending()` is asked once the input ends: [`Ending::Pause`] takes a last checkpoint instead of
/// finishing the stream.
pub fn run_threaded_with<I, S, E>(
    pipeline: Pipeline,
    inputs: I,
    options: RunOptions,
    ending: &(dyn Fn() -> Ending + Sync),
    mut sink: S,
) -> Result<(), E>
where
    I: IntoIterator<Item = Input> + Send,
    I::IntoIter: Send,
    S: FnMut(RunOutput) -> Result<(), E>,
{
    let cap = options.capacity.max(1);
    let Pipeline { mut front, mut labels, mut segments, mut post, .. } = pipeline;
    let (in_tx, in_rx): (Sender<Input>, Receiver<Input>) = bounded(cap);
    let (strain_tx, strain_rx) = bounded::<StrainMsg>(cap);
    let (label_tx, label_rx) = bounded::<LabelMsg>(cap);
    let (seg_tx, seg_rx) = bounded::<SegMsg>(cap);
    let (out_tx, out_rx) = bounded::<Option<RunOutput>>(cap);
    let marker = |front: &FrontStage, consumed: u64| {
        Box::new(Marker {
            last_position: front.last_position,
            consumed,
            front: front.clone(),
            labels: None,
            segments: None,
        })
    };
    std::thread::scope(|scope| {
        // Owned by this closure, so that an early return (sink error) drops it and unblocks the stages.
        let out_rx = out_rx;
        scope.spawn(move || {
            for input in inputs {
                if in_tx.send(input).is_err() {
                    break;
                }
            }
        });
        scope.spawn(move || {
            let mut consumed = options.consumed;
            let mut frames_since = 0u64;
            let mut stopped = false;
            'inputs: for input in in_rx.iter() {
                consumed += 1;
                for out in front.push(input) {
                    let (msg, is_frame) = match out {
                        FrontOutput::Strain(s) => (StrainMsg::Strain(s), true),
                        FrontOutput::Event(e) => (StrainMsg::Event(e), false),
                        FrontOutput::Stop(e) => {
                            let _ = strain_tx.send(StrainMsg::Event(e));
                            stopped = true;
                            break 'inputs;
                        }
                    };
                    if strain_tx.send(msg).is_err() {
                        return;
                    }
                    frames_since += is_frame as u64;
                }
                if let Some(every) = options.checkpoint_every
                    && frames_since >= every
                {
                    frames_since = 0;
                    if strain_tx.send(StrainMsg::Checkpoint(marker(&front, consumed))).is_err() {
                        return;
                    }
                }
            }
            let how = if stopped { Ending::Finish } else { ending() };
            let marker = (how == Ending::Pause).then(|| marker(&front, consumed));
            let _ = strain_tx.send(StrainMsg::End { errors: front.errors, ending: how, marker });
        });
        scope.spawn(move || {
            for msg in strain_rx.iter() {
                let out = match msg {
                    StrainMsg::Strain(s) => LabelMsg::Labels(labels.push(s)),
                    StrainMsg::Event(e) => LabelMsg::Event(e),
                    StrainMsg::Checkpoint(mut m) => {
                        m.labels = Some(labels.clone());
                        LabelMsg::Checkpoint(m)
                    }
                    StrainMsg::End { errors, ending, mut marker } => {
                        if let Some(m) = &mut marker {
                            m.labels = Some(labels.clone());
                        }
                        LabelMsg::End { errors, ending, marker }
                    }
                };
                if label_tx.send(out).is_err() {
                    return;
                }
            }
        });
        scope.spawn(move || {
            for msg in label_rx.iter() {
                let events = match msg {
                    LabelMsg::Labels(l) => segments.push(&l),
                    LabelMsg::Event(e) => vec![e],
                    LabelMsg::Checkpoint(mut m) => {
                        m.segments = Some(segments.clone());
                        if seg_tx.send(SegMsg::Checkpoint(m)).is_err() {
                            return;
                        }
                        continue;
                    }
                    LabelMsg::End { errors, ending, mut marker } => {
                        if ending == Ending::Finish {
                            for e in segments.finish(errors) {
                                if seg_tx.send(SegMsg::Event(e)).is_err() {
                                    return;
                                }
                            }
                        }
                        if let Some(m) = &mut marker {
                            m.segments = Some(segments.clone());
                        }
                        let _ = seg_tx.send(SegMsg::End { ending, marker });
                        return;
                    }
                };
                for e in events {
                    if seg_tx.send(SegMsg::Event(e)).is_err() {
                        return;
                    }
                }
            }
        });
        scope.spawn(move || {
            for msg in seg_rx.iter() {
                match msg {
                    SegMsg::Event(e) => {
                        for out in post.push(e) {
                            if out_tx.send(Some(RunOutput::Event(out))).is_err() {
                                return;
                            }
                        }
                    }
                    SegMsg::Checkpoint(m) => {
                        if out_tx.send(Some(RunOutput::Checkpoint(m.complete(&post)))).is_err() {
                            return;
                        }
                    }
                    SegMsg::End { ending, marker } => {
                        if let Some(m) = marker
                            && out_tx.send(Some(RunOutput::Checkpoint(m.complete(&post)))).is_err()
                        {
                            return;
                        }
                        if out_tx.send(Some(RunOutput::Ended(ending))).is_err() {
                            return;
                        }
                        let _ = out_tx.send(None);
                        return;
                    }
                }
            }
        });
        for msg in out_rx.iter() {
            match msg {
                Some(out) => sink(out)?,
                None => break,
            }
        }
        drop(out_rx);
        Ok(())
    })
}
