//! The stages composed into one chain, and the one generic way to drive a chain: inline on the calling
//! thread ([`run_inline`]: batch commands, tests) or one thread per stage connected by bounded channels
//! ([`run_threaded`]: live commands). Both drivers hand every stage the same [`Msg`]s in the same order, so
//! they give identical events (a test asserts it for every chain, at channel capacities 1 and 64).
//!
//! A stage implements [`Stage`]: it takes one input and appends its outputs, passes events through,
//! finishes at the end of the stream, and saves and restores its own state. Stages are joined with
//! [`Chain::then`]; adding a stage is a change to the chain, not to the drivers. The standard chain is
//! [`FrontStage`] (frame order and topology checks, strain) → [`Labeler`] → [`SegmentStage`] (segments, key
//! frames, per-frame events) → [`PostStage`] (codebook labels and live matching, when a codebook is loaded);
//! [`Pipeline`] builds it.
//!
//! This module owns the stage plumbing, threads and channels. It does no I/O: sources feed it, sinks and
//! checkpoint stores ([`crate::sinks`], [`crate::runtime`]) take what comes out.

use std::collections::VecDeque;
use std::convert::Infallible;
use std::sync::Arc;
use std::thread::Scope;

use crossbeam_channel::{Receiver, bounded};
use serde::{Deserialize, Serialize};

use crate::align::frame_match::{FrameMatcher, FrameMatcherState};
use crate::align::live::{LiveMatcher, LiveReference};
use crate::align::{AlignError, Scoring, Symbol};
use crate::codebook::{Codebook, ReferenceSequence};
use crate::config::{
    AlignmentSettings, Config, LabelSettings, MatchingSettings, Metric, OnError, ResampleSettings, SegmentSettings,
    SignatureSettings, StrainSettings, SymbolKind,
};
use crate::events::{Event, MatchEntry};
use crate::io::ReadError;
use crate::io::resample::Resampler;
use crate::labels::{LabelError, LabelFrame, Labeler};
use crate::math::Vec3;
use crate::mesh::{Frame, FrameError, Topology};
use crate::segment::Segmenter;
use crate::signature::{SignatureStage, SignatureState};
use crate::sources::{SourceError, SourceItem};
use crate::strain::{StrainFrame, StrainStage};

// ---------------------------------------------------------------------------------------------------------
// Inputs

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

// ---------------------------------------------------------------------------------------------------------
// The stage protocol

/// One message between two stages, in stream order.
#[derive(Debug, Clone, PartialEq)]
pub enum Msg<T> {
    /// Data for the next stage.
    Data(T),
    /// An event passing through to the sink (later stages may transform it, e.g. label a key frame).
    Event(Event),
    /// A checkpoint marker: each stage appends its state as it passes, so that the sink receives a
    /// consistent cut (every stage after the same input) right after the events that input produced.
    Checkpoint(Box<Marker>),
    /// The end of the stream; nothing follows.
    End(Ending),
}

/// How a stream ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Ending {
    /// The input is complete: open segments end, pending key frames are emitted, a summary follows.
    Finish,
    /// The input pauses (shutdown with a state file): nothing is finished, a checkpoint precedes it, so that
    /// a resumed run continues the event log exactly.
    Pause,
}

/// A checkpoint marker on its way through the stages.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Marker {
    /// Stream inputs consumed before the marker (frames and errors).
    pub consumed: u64,
    /// Last stream position the state includes (set by the front stage): a resumed source starts after it.
    pub resume_after: Option<u64>,
    /// Each stage's state, in chain order.
    pub states: Vec<StageState>,
}

/// One stage's saved state.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StageState {
    /// The stage's [`Stage::NAME`].
    pub name: String,
    /// Its state, in the stage's own postcard encoding.
    #[serde(with = "byte_string")]
    pub bytes: Vec<u8>,
}

/// A `Vec<u8>` as one byte string rather than a sequence of numbers: in postcard the same bytes on the
/// wire (a varint length, then the bytes), but written with one copy instead of one call per byte (the
/// encoding of a multi-megabyte checkpoint went from ~15 ms to well under 1).
mod byte_string {
    use serde::de::{Deserializer, Error, SeqAccess, Visitor};
    use serde::ser::Serializer;

    pub fn serialize<S: Serializer>(bytes: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(bytes)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        struct Bytes;
        impl<'de> Visitor<'de> for Bytes {
            type Value = Vec<u8>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a byte string")
            }
            fn visit_bytes<E: Error>(self, v: &[u8]) -> Result<Vec<u8>, E> {
                Ok(v.to_vec())
            }
            fn visit_byte_buf<E: Error>(self, v: Vec<u8>) -> Result<Vec<u8>, E> {
                Ok(v)
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<u8>, A::Error> {
                let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 20));
                while let Some(b) = seq.next_element()? {
                    out.push(b);
                }
                Ok(out)
            }
        }
        d.deserialize_byte_buf(Bytes)
    }
}

/// Why a saved stage state cannot be restored. Every variant names the stage.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    /// The bytes do not decode.
    #[error("the state of stage {stage} does not decode")]
    Decode {
        /// Stage.
        stage: &'static str,
        /// Decoder error.
        #[source]
        source: postcard::Error,
    },
    /// The state decodes but does not fit this stream (lengths, ids, settings).
    #[error("the state of stage {stage} does not fit this stream: {reason}")]
    Invalid {
        /// Stage.
        stage: &'static str,
        /// What does not fit.
        reason: String,
    },
    /// The live matcher refused its state.
    #[error("the state of stage {stage} does not fit the library")]
    Matcher {
        /// Stage.
        stage: &'static str,
        /// The matcher's error.
        #[source]
        source: AlignError,
    },
    /// The states are of other stages than this chain's.
    #[error("the checkpoint holds the states of stages [{found}], this chain has [{expected}]")]
    Chain {
        /// Stage names of the chain.
        expected: String,
        /// Stage names in the checkpoint.
        found: String,
    },
}

impl StateError {
    /// A state that does not fit, for `stage`.
    pub fn invalid(stage: &'static str, reason: impl Into<String>) -> Self {
        StateError::Invalid { stage, reason: reason.into() }
    }
}

/// Encodes a stage state (postcard: compact, no schema in the bytes; the checkpoint file versions it).
pub fn encode_state<T: Serialize>(state: &T) -> Vec<u8> {
    postcard::to_allocvec(state).expect("stage states encode")
}

/// Decodes a stage state written by [`encode_state`].
pub fn decode_state<'a, T: Deserialize<'a>>(stage: &'static str, bytes: &'a [u8]) -> Result<T, StateError> {
    postcard::from_bytes(bytes).map_err(|source| StateError::Decode { stage, source })
}

/// A synchronous state machine without I/O: one input in, zero or more outputs appended.
pub trait Stage: Send {
    /// What the stage takes.
    type In: Send;
    /// What it gives the next stage.
    type Out: Send;
    /// Its name in checkpoints and errors.
    const NAME: &'static str;

    /// Takes one input and appends its outputs. Appending [`Msg::End`] ends the stream here (an error under
    /// `input.on_error = stop`): later inputs are ignored and later stages finish.
    fn push(&mut self, input: Self::In, out: &mut Vec<Msg<Self::Out>>);

    /// An event from an earlier stage: passed on unchanged unless the stage says otherwise.
    fn event(&mut self, event: Event, out: &mut Vec<Msg<Self::Out>>) {
        out.push(Msg::Event(event));
    }

    /// The end of the stream ([`Ending::Finish`]): appends what the stage still holds.
    fn finish(&mut self, out: &mut Vec<Msg<Self::Out>>) {
        let _ = out;
    }

    /// The last stream position the stage consumed (only the first stage knows): a source resumed from a
    /// checkpoint starts after it.
    fn position(&self) -> Option<u64> {
        None
    }

    /// The stage's state, for a checkpoint.
    fn save(&self) -> Vec<u8>;

    /// Restores a state saved by [`Stage::save`] into a stage freshly built for the same stream,
    /// validating everything against the stream's mesh and settings.
    fn restore(&mut self, bytes: &[u8]) -> Result<(), StateError>;
}

/// A stage in a chain: the stage and whether it has seen the end.
#[derive(Debug, Clone)]
pub struct Node<S> {
    stage: S,
    ended: bool,
}

impl<S: Stage> Node<S> {
    /// A chain of one stage.
    pub fn new(stage: S) -> Self {
        Self { stage, ended: false }
    }

    /// The stage.
    pub fn stage(&self) -> &S {
        &self.stage
    }

    /// The stage, mutably.
    pub fn stage_mut(&mut self) -> &mut S {
        &mut self.stage
    }

    /// One message through the stage (the only place messages are interpreted, for both drivers).
    fn handle(&mut self, msg: Msg<S::In>, out: &mut Vec<Msg<S::Out>>) {
        if self.ended {
            return;
        }
        let start = out.len();
        match msg {
            Msg::Data(x) => self.stage.push(x, out),
            Msg::Event(e) => self.stage.event(e, out),
            Msg::Checkpoint(mut m) => {
                m.resume_after = m.resume_after.max(self.stage.position());
                m.states.push(StageState { name: S::NAME.to_string(), bytes: self.stage.save() });
                out.push(Msg::Checkpoint(m));
            }
            Msg::End(ending) => {
                if ending == Ending::Finish {
                    self.stage.finish(out);
                }
                out.push(Msg::End(ending));
            }
        }
        if out[start..].iter().any(|m| matches!(m, Msg::End(_))) {
            self.ended = true;
        }
    }
}

/// Stages joined in order: driven inline or one thread per stage.
pub trait Chain: Send + Sized {
    /// What the first stage takes.
    type In: Send;
    /// What the last stage gives.
    type Out: Send;

    /// Stage names, in order.
    fn names(&self, out: &mut Vec<&'static str>);

    /// One message through every stage, on this thread.
    fn handle(&mut self, msg: Msg<Self::In>, out: &mut Vec<Msg<Self::Out>>);

    /// Runs every stage on its own thread of `scope`, reading `rx`; returns the last stage's output.
    fn spawn<'scope>(
        self,
        scope: &'scope Scope<'scope, '_>,
        rx: Receiver<Msg<Self::In>>,
        capacity: usize,
    ) -> Receiver<Msg<Self::Out>>
    where
        Self: 'scope,
        Self::In: 'scope,
        Self::Out: 'scope;

    /// Restores every stage from `states` (one per stage, in order).
    fn restore_from(&mut self, states: &[StageState]) -> Result<(), StateError>;

    /// Number of stages.
    fn len(&self) -> usize {
        let mut v = Vec::new();
        self.names(&mut v);
        v.len()
    }

    /// Whether the chain is empty (never: a chain has at least one stage).
    fn is_empty(&self) -> bool {
        false
    }

    /// This chain followed by `stage`.
    fn then<S: Stage<In = Self::Out>>(self, stage: S) -> Then<Self, Node<S>> {
        Then { first: self, second: Node::new(stage), buffer: Vec::new() }
    }

    /// Restores every stage from a checkpoint's states, checking they are this chain's stages.
    fn restore(&mut self, states: &[StageState]) -> Result<(), StateError> {
        let mut names = Vec::new();
        self.names(&mut names);
        let found: Vec<&str> = states.iter().map(|s| s.name.as_str()).collect();
        if names != found {
            return Err(StateError::Chain { expected: names.join(", "), found: found.join(", ") });
        }
        self.restore_from(states)
    }
}

impl<S: Stage> Chain for Node<S> {
    type In = S::In;
    type Out = S::Out;

    fn names(&self, out: &mut Vec<&'static str>) {
        out.push(S::NAME);
    }

    fn handle(&mut self, msg: Msg<S::In>, out: &mut Vec<Msg<S::Out>>) {
        Node::handle(self, msg, out)
    }

    fn spawn<'scope>(
        mut self,
        scope: &'scope Scope<'scope, '_>,
        rx: Receiver<Msg<S::In>>,
        capacity: usize,
    ) -> Receiver<Msg<S::Out>>
    where
        Self: 'scope,
        S::In: 'scope,
        S::Out: 'scope,
    {
        let (tx, out_rx) = bounded(capacity.max(1));
        scope.spawn(move || {
            let mut out = Vec::new();
            for msg in rx.iter() {
                Node::handle(&mut self, msg, &mut out);
                for m in out.drain(..) {
                    if tx.send(m).is_err() {
                        return;
                    }
                }
                if self.ended {
                    // Dropping `rx` tells the earlier stages and the source to stop.
                    return;
                }
            }
        });
        out_rx
    }

    fn restore_from(&mut self, states: &[StageState]) -> Result<(), StateError> {
        self.stage.restore(&states[0].bytes)
    }
}

/// Two chains in sequence (built with [`Chain::then`]).
#[derive(Debug)]
pub struct Then<A: Chain, B: Chain> {
    first: A,
    second: B,
    buffer: Vec<Msg<A::Out>>,
}

impl<A: Chain, B: Chain<In = A::Out>> Then<A, B> {
    /// The first part.
    pub fn first(&self) -> &A {
        &self.first
    }

    /// The first part, mutably.
    pub fn first_mut(&mut self) -> &mut A {
        &mut self.first
    }

    /// The last part.
    pub fn second(&self) -> &B {
        &self.second
    }

    /// The last part, mutably.
    pub fn second_mut(&mut self) -> &mut B {
        &mut self.second
    }
}

impl<A: Chain, B: Chain<In = A::Out>> Chain for Then<A, B> {
    type In = A::In;
    type Out = B::Out;

    fn names(&self, out: &mut Vec<&'static str>) {
        self.first.names(out);
        self.second.names(out);
    }

    fn handle(&mut self, msg: Msg<A::In>, out: &mut Vec<Msg<B::Out>>) {
        let mut buffer = std::mem::take(&mut self.buffer);
        self.first.handle(msg, &mut buffer);
        for m in buffer.drain(..) {
            self.second.handle(m, out);
        }
        self.buffer = buffer;
    }

    fn spawn<'scope>(
        self,
        scope: &'scope Scope<'scope, '_>,
        rx: Receiver<Msg<A::In>>,
        capacity: usize,
    ) -> Receiver<Msg<B::Out>>
    where
        Self: 'scope,
        A::In: 'scope,
        B::Out: 'scope,
    {
        let middle = self.first.spawn(scope, rx, capacity);
        self.second.spawn(scope, middle, capacity)
    }

    fn restore_from(&mut self, states: &[StageState]) -> Result<(), StateError> {
        let n = self.first.len();
        self.first.restore_from(&states[..n])?;
        self.second.restore_from(&states[n..])
    }
}

// ---------------------------------------------------------------------------------------------------------
// Drivers

/// When the drivers insert checkpoint markers, and how a run that reaches the end of its input ends.
#[derive(Clone, Copy)]
pub struct RunOptions<'a> {
    /// Bounded channel capacity between stages (threaded driver).
    pub capacity: usize,
    /// Insert a checkpoint marker after every this many inputs (`None`: never).
    pub checkpoint_every: Option<u64>,
    /// Inputs already consumed before this run (a resumed run), carried into the markers.
    pub consumed: u64,
    /// Asked once the input ends: [`Ending::Pause`] takes a last checkpoint instead of finishing.
    pub ending: &'a (dyn Fn() -> Ending + Sync),
}

impl std::fmt::Debug for RunOptions<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunOptions")
            .field("capacity", &self.capacity)
            .field("checkpoint_every", &self.checkpoint_every)
            .field("consumed", &self.consumed)
            .finish_non_exhaustive()
    }
}

fn finish_always() -> Ending {
    Ending::Finish
}

impl Default for RunOptions<'_> {
    fn default() -> Self {
        Self { capacity: 16, checkpoint_every: None, consumed: 0, ending: &finish_always }
    }
}

/// The messages a driver feeds the first stage: the inputs, a marker after every `checkpoint_every`
/// inputs, and the end (a checkpoint first when it is a pause).
fn head<'a, T: 'a>(inputs: impl Iterator<Item = T> + 'a, options: RunOptions<'a>) -> impl Iterator<Item = Msg<T>> + 'a {
    let mut consumed = options.consumed;
    let mut since = 0u64;
    let mut inputs = inputs.fuse();
    let mut queue: VecDeque<Msg<T>> = VecDeque::new();
    let mut done = false;
    std::iter::from_fn(move || {
        if let Some(m) = queue.pop_front() {
            return Some(m);
        }
        if done {
            return None;
        }
        match inputs.next() {
            Some(x) => {
                consumed += 1;
                since += 1;
                if options.checkpoint_every.is_some_and(|every| since >= every) {
                    since = 0;
                    queue.push_back(Msg::Checkpoint(Box::new(Marker { consumed, ..Marker::default() })));
                }
                Some(Msg::Data(x))
            }
            None => {
                done = true;
                let ending = (options.ending)();
                if ending == Ending::Pause {
                    queue.push_back(Msg::End(ending));
                    return Some(Msg::Checkpoint(Box::new(Marker { consumed, ..Marker::default() })));
                }
                Some(Msg::End(ending))
            }
        }
    })
}

/// Runs `inputs` through `chain` on this thread; `sink` gets every output message in order, the last one
/// being [`Msg::End`]. A sink error stops the run and is returned.
pub fn run_inline<C, I, E>(
    chain: &mut C,
    inputs: I,
    options: RunOptions<'_>,
    mut sink: impl FnMut(Msg<C::Out>) -> Result<(), E>,
) -> Result<(), E>
where
    C: Chain,
    I: IntoIterator<Item = C::In>,
{
    let mut out = Vec::new();
    for msg in head(inputs.into_iter(), options) {
        chain.handle(msg, &mut out);
        let mut ended = false;
        for m in out.drain(..) {
            ended |= matches!(m, Msg::End(_));
            sink(m)?;
        }
        if ended {
            break;
        }
    }
    Ok(())
}

/// As [`run_inline`], one thread per stage (and one for the source) joined by bounded channels of
/// `options.capacity`: a slow sink slows the source, nothing queues without bound. `sink` runs on the
/// calling thread; if it fails, the stages wind down and its error is returned.
pub fn run_threaded<C, I, E>(
    chain: C,
    inputs: I,
    options: RunOptions<'_>,
    mut sink: impl FnMut(Msg<C::Out>) -> Result<(), E>,
) -> Result<(), E>
where
    C: Chain,
    I: IntoIterator<Item = C::In> + Send,
    I::IntoIter: Send,
{
    let capacity = options.capacity.max(1);
    std::thread::scope(|scope| {
        let (tx, rx) = bounded(capacity);
        scope.spawn(move || {
            for msg in head(inputs.into_iter(), options) {
                if tx.send(msg).is_err() {
                    return;
                }
            }
        });
        // Owned here, so that an early return (sink error) drops it and unblocks the stages.
        let out = chain.spawn(scope, rx, capacity);
        for m in out.iter() {
            let ended = matches!(m, Msg::End(_));
            sink(m)?;
            if ended {
                break;
            }
        }
        Ok(())
    })
}

/// Only the events of a chain's output (drops markers and the end).
pub fn events_only<E>(mut sink: impl FnMut(Event) -> Result<(), E>) -> impl FnMut(Msg<Infallible>) -> Result<(), E> {
    move |m| match m {
        Msg::Event(e) => sink(e),
        Msg::Data(never) => match never {},
        Msg::Checkpoint(_) | Msg::End(_) => Ok(()),
    }
}

/// A stage that shows every data item to `observe` and passes it on (batch dumps of strain and labels).
pub struct Tap<T, F> {
    observe: F,
    _item: std::marker::PhantomData<fn(T)>,
}

impl<T, F: FnMut(&T)> Tap<T, F> {
    /// A tap calling `observe`.
    pub fn new(observe: F) -> Self {
        Self { observe, _item: std::marker::PhantomData }
    }
}

impl<T: Send, F: FnMut(&T) + Send> Stage for Tap<T, F> {
    type In = T;
    type Out = T;
    const NAME: &'static str = "tap";

    fn push(&mut self, input: T, out: &mut Vec<Msg<T>>) {
        (self.observe)(&input);
        out.push(Msg::Data(input));
    }

    fn save(&self) -> Vec<u8> {
        Vec::new()
    }

    fn restore(&mut self, _bytes: &[u8]) -> Result<(), StateError> {
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------------------
// The stages

/// Why the pipeline cannot start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PipelineError {
    /// Labelling settings unusable in this mode.
    #[error(transparent)]
    Labels(#[from] LabelError),
}

/// Frame checks and strain.
#[derive(Debug, Clone)]
pub struct FrontStage {
    topology: Topology,
    strain: StrainStage,
    /// The strain signature of each frame (issue 10), next to the strain.
    signature: SignatureStage,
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

/// What a checkpoint keeps of the front stage.
#[derive(Serialize, Deserialize)]
struct FrontState {
    previous: Option<Vec<Vec3>>,
    signature: SignatureState,
    resampler: Option<Resampler>,
    last_index: Option<u64>,
    last_position: Option<u64>,
    last_time: Option<f64>,
    errors: u64,
}

impl FrontStage {
    /// A front stage for `topology`.
    pub fn new(topology: &Topology, settings: &FrontSettings) -> Self {
        Self {
            topology: topology.clone(),
            strain: StrainStage::new(topology, &settings.strain),
            signature: SignatureStage::new(topology, &settings.signature, &settings.strain),
            on_error: settings.on_error,
            resampler: (settings.resample.fps > 0.0)
                .then(|| Resampler::with_max_gap(settings.resample.fps, settings.resample.max_gap)),
            last_index: None,
            last_position: None,
            last_time: None,
            errors: 0,
        }
    }

    /// Index of the last frame accepted.
    pub fn last_frame(&self) -> Option<u64> {
        self.last_index
    }

    fn reject(&mut self, origin: String, message: String, out: &mut Vec<Msg<StrainFrame>>) {
        self.errors += 1;
        out.push(Msg::Event(Event::FrameError { origin, message }));
        if self.on_error == OnError::Stop {
            out.push(Msg::End(Ending::Finish));
        }
    }
}

impl Stage for FrontStage {
    type In = Input;
    type Out = StrainFrame;
    const NAME: &'static str = "front";

    /// Checks and processes one input. A frame gives its strain; with resampling it gives the strain of
    /// every resampled frame it completes (zero or more).
    fn push(&mut self, input: Input, out: &mut Vec<Msg<StrainFrame>>) {
        match input {
            Input::Frame(frame) => {
                if let Some(prev) = self.last_index
                    && (frame.index <= prev || self.last_time.is_some_and(|t| frame.time < t))
                {
                    let err =
                        FrameError::OutOfOrder { origin: frame.origin.clone(), index: frame.index, previous: prev };
                    return self.reject(frame.origin, err.to_string(), out);
                }
                if let Err(err) = self.topology.check_frame(&frame) {
                    return self.reject(frame.origin.clone(), err.to_string(), out);
                }
                self.last_index = Some(frame.index);
                self.last_position = self.last_position.max(Some(frame.index));
                self.last_time = Some(frame.time);
                match &mut self.resampler {
                    None => out.push(Msg::Data(strain_and_signature(&mut self.strain, &mut self.signature, &frame))),
                    Some(r) => {
                        let origin = frame.origin.clone();
                        let frames = r.push(frame);
                        if let Some(gap) = r.take_gap() {
                            let message = format!(
                                "{:.6} s after {}: more than resample.max_gap, not interpolated across; \
                                 resampling restarts at this frame",
                                gap.seconds, gap.from
                            );
                            self.reject(origin, message, out);
                            if self.on_error == OnError::Stop {
                                return;
                            }
                        }
                        out.extend(
                            frames
                                .iter()
                                .map(|f| Msg::Data(strain_and_signature(&mut self.strain, &mut self.signature, f))),
                        );
                    }
                }
            }
            Input::Error { origin, message, position } => {
                if position.is_some() {
                    self.last_position = self.last_position.max(position);
                }
                self.reject(origin, message, out)
            }
            Input::Gap { after_number, missing } => out.push(Msg::Event(Event::Gap { after_number, missing })),
        }
    }

    fn position(&self) -> Option<u64> {
        self.last_position
    }

    fn save(&self) -> Vec<u8> {
        encode_state(&FrontState {
            previous: self.strain.previous().map(<[Vec3]>::to_vec),
            signature: self.signature.state(),
            resampler: self.resampler.clone(),
            last_index: self.last_index,
            last_position: self.last_position,
            last_time: self.last_time,
            errors: self.errors,
        })
    }

    fn restore(&mut self, bytes: &[u8]) -> Result<(), StateError> {
        let s: FrontState = decode_state(Self::NAME, bytes)?;
        let bad = |r: &str| Err(StateError::invalid(Self::NAME, r));
        if let Some(p) = &s.previous {
            if p.len() != self.topology.vertex_count() {
                return bad(&format!(
                    "{} previous positions for a mesh of {} vertices",
                    p.len(),
                    self.topology.vertex_count()
                ));
            }
            if p.iter().flatten().any(|x| !x.is_finite()) {
                return bad("a previous position is not finite");
            }
        }
        for p in s.signature.positions() {
            if p.len() != self.topology.vertex_count() || p.iter().flatten().any(|x| !x.is_finite()) {
                return bad("a frame kept for the signature does not fit the mesh");
            }
        }
        if s.previous.is_some() != s.last_index.is_some() && self.resampler.is_none() {
            return bad("the previous frame and the last index disagree");
        }
        if s.resampler.is_some() != self.resampler.is_some() {
            return bad("resampling is configured differently");
        }
        if s.last_index > s.last_position || s.last_time.is_some_and(|t| !t.is_finite()) {
            return bad("the stream position is inconsistent");
        }
        self.signature.restore(s.signature, s.previous.as_deref()).map_err(|r| StateError::invalid(Self::NAME, r))?;
        self.strain.restore_previous(s.previous);
        self.resampler = s.resampler;
        self.last_index = s.last_index;
        self.last_position = s.last_position;
        self.last_time = s.last_time;
        self.errors = s.errors;
        Ok(())
    }
}

/// A frame's strain, with its signature (issue 10) computed next to it.
fn strain_and_signature(strain: &mut StrainStage, signature: &mut SignatureStage, frame: &Frame) -> StrainFrame {
    let mut s = strain.push(frame);
    s.signature = signature.push(&frame.positions, &s.strain, &s.areas);
    s
}

impl Stage for Labeler {
    type In = StrainFrame;
    type Out = LabelFrame;
    const NAME: &'static str = "labels";

    fn push(&mut self, input: StrainFrame, out: &mut Vec<Msg<LabelFrame>>) {
        out.push(Msg::Data(Labeler::push(self, input)));
    }

    fn save(&self) -> Vec<u8> {
        encode_state(&self.state())
    }

    fn restore(&mut self, bytes: &[u8]) -> Result<(), StateError> {
        let s = decode_state(Self::NAME, bytes)?;
        self.restore_state(s).map_err(|r| StateError::invalid(Self::NAME, r))
    }
}

/// Segments, key frames and per-frame events; the end-of-stream summary.
#[derive(Debug)]
pub struct SegmentStage {
    segmenter: Segmenter,
    frame_events: bool,
    /// Frame errors that passed (the summary's count).
    errors: u64,
    /// Frame events carry the signature.
    signature_events: bool,
    /// Per-frame matching on signatures (metric `signature` or `fused`, with a library).
    frame_matcher: Option<FrameMatcher>,
}

impl SegmentStage {
    /// A segment stage for `topology`.
    pub fn new(topology: &Topology, settings: &SegmentStageSettings) -> Self {
        Self {
            segmenter: Segmenter::new(topology, &settings.segments),
            frame_events: settings.frame_events,
            errors: 0,
            signature_events: settings.signature_events,
            frame_matcher: None,
        }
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

#[derive(Serialize, Deserialize)]
struct SegmentStageState {
    segmenter: crate::segment::SegmenterState,
    errors: u64,
    /// The per-frame matcher's alignments (its references come from the library, not the checkpoint).
    frame_matcher: Option<FrameMatcherState>,
}

impl Stage for SegmentStage {
    type In = LabelFrame;
    type Out = Infallible;
    const NAME: &'static str = "segments";

    fn push(&mut self, frame: LabelFrame, out: &mut Vec<Msg<Infallible>>) {
        if self.frame_events {
            out.push(Msg::Event(Event::Frame {
                frame: frame.index,
                time: frame.time,
                sigma: frame.sigma,
                threshold: frame.threshold,
                deformed: frame.deformed_count,
                degenerate: frame.counts.degenerate,
                capped: frame.counts.capped,
                signature: self.signature_events.then(|| frame.signature.clone()),
            }));
        }
        out.extend(self.segmenter.push(&frame).into_iter().map(Msg::Event));
        if let Some(m) = &mut self.frame_matcher {
            out.extend(m.push(frame.index, frame.time, &frame.signature).map(Msg::Event));
        }
    }

    fn event(&mut self, event: Event, out: &mut Vec<Msg<Infallible>>) {
        self.errors += matches!(event, Event::FrameError { .. }) as u64;
        out.push(Msg::Event(event));
    }

    /// Open segments end, pending key frames are emitted, and the summary follows.
    fn finish(&mut self, out: &mut Vec<Msg<Infallible>>) {
        out.extend(self.segmenter.finish().into_iter().map(Msg::Event));
        let c = self.segmenter.counters();
        out.push(Msg::Event(Event::Summary {
            frames: c.frames,
            key_frames: c.key_frames,
            segments: c.significant,
            noise_segments: c.noise,
            errors: self.errors,
        }));
    }

    fn save(&self) -> Vec<u8> {
        encode_state(&SegmentStageState {
            segmenter: self.segmenter.state(),
            errors: self.errors,
            frame_matcher: self.frame_matcher.as_ref().map(FrameMatcher::state),
        })
    }

    fn restore(&mut self, bytes: &[u8]) -> Result<(), StateError> {
        let s: SegmentStageState = decode_state(Self::NAME, bytes)?;
        match (&mut self.frame_matcher, s.frame_matcher) {
            (None, None) => {}
            (Some(now), Some(saved)) => now.restore(saved).map_err(|r| StateError::invalid(Self::NAME, r))?,
            _ => {
                return Err(StateError::invalid(
                    Self::NAME,
                    "the state was saved with per-frame matching and used without, or the reverse",
                ));
            }
        }
        self.segmenter.restore_state(s.segmenter).map_err(|r| StateError::invalid(Self::NAME, r))?;
        self.errors = s.errors;
        Ok(())
    }
}

/// Stages after segmentation: each key frame gets its codebook label (nearest centre of its projected
/// embedding), then the live matcher scores the recent key frames against every reference and a `match`
/// event follows the key frame. Without a codebook it passes events through unchanged.
#[derive(Debug, Clone, Default)]
pub struct PostStage {
    codebook: Option<Arc<Codebook>>,
    matcher: Option<LiveMatcher>,
    embeddings: bool,
    /// Frame index of every live key frame pushed to the matcher, by live position (the oldest are
    /// dropped once outside the window).
    live_frames: VecDeque<(usize, u64)>,
    window: usize,
    /// Key-frame match events are not emitted (metric `signature` or `fused`: the frame matcher answers).
    quiet: bool,
}

#[derive(Serialize, Deserialize)]
struct PostState {
    matcher: Option<LiveMatcher>,
    live_frames: VecDeque<(usize, u64)>,
}

impl PostStage {
    /// A post stage matching against the references of `codebook`, with `[alignment]` and `[matching]`.
    pub fn with_codebook(codebook: Arc<Codebook>, settings: &PostSettings) -> Result<Self, AlignError> {
        let embeddings = settings.alignment.symbols == SymbolKind::Embeddings;
        let scoring = Scoring::from_settings(&codebook.centres, &settings.alignment)?;
        let references = codebook
            .references
            .iter()
            .map(|r| LiveReference { name: r.name.clone(), symbols: reference_symbols(r, embeddings) })
            .collect();
        let matcher = LiveMatcher::new(references, scoring, settings.matching.window, settings.matching.top)?
            .with_normalisation(settings.alignment.normalize);
        Ok(Self {
            codebook: Some(codebook),
            matcher: Some(matcher),
            embeddings,
            live_frames: VecDeque::new(),
            window: settings.matching.window,
            quiet: settings.metric != Metric::Paper,
        })
    }

    /// Labels a key frame and scores it; other events pass unchanged.
    fn label_and_match(&mut self, event: Event, out: &mut Vec<Msg<Infallible>>) {
        let Event::KeyFrame(mut kf) = event else { return out.push(Msg::Event(event)) };
        let (Some(codebook), Some(matcher)) = (&self.codebook, &mut self.matcher) else {
            return out.push(Msg::Event(Event::KeyFrame(kf)));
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
        out.push(Msg::Event(Event::KeyFrame(kf)));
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
                if !self.quiet {
                    out.push(Msg::Event(Event::Match { frame, time, window, best, metric: None }));
                }
            }
            Err(e) => {
                out.push(Msg::Event(Event::FrameError { origin: format!("key frame {frame}"), message: e.to_string() }))
            }
        }
    }
}

impl Stage for PostStage {
    type In = Infallible;
    type Out = Infallible;
    const NAME: &'static str = "post";

    fn push(&mut self, input: Infallible, _out: &mut Vec<Msg<Infallible>>) {
        match input {}
    }

    fn event(&mut self, event: Event, out: &mut Vec<Msg<Infallible>>) {
        self.label_and_match(event, out)
    }

    fn save(&self) -> Vec<u8> {
        encode_state(&PostState { matcher: self.matcher.clone(), live_frames: self.live_frames.clone() })
    }

    fn restore(&mut self, bytes: &[u8]) -> Result<(), StateError> {
        let s: PostState = decode_state(Self::NAME, bytes)?;
        match (&self.matcher, &s.matcher) {
            (None, None) => {}
            (Some(now), Some(saved)) => {
                let names = |m: &LiveMatcher| m.references().iter().map(|r| r.name.clone()).collect::<Vec<_>>();
                if names(now) != names(saved) || now.window() != saved.window() {
                    return Err(StateError::invalid(Self::NAME, "the library's references or window differ"));
                }
            }
            _ => return Err(StateError::invalid(Self::NAME, "the state was saved with a library and used without")),
        }
        if s.live_frames.len() > s.matcher.as_ref().map_or(0, |m| m.pushed())
            || s.live_frames.iter().zip(s.live_frames.iter().skip(1)).any(|(a, b)| b.0 <= a.0 || b.1 <= a.1)
        {
            return Err(StateError::invalid(Self::NAME, "the live key frames are not in order"));
        }
        self.matcher = s.matcher;
        self.live_frames = s.live_frames;
        Ok(())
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

// ---------------------------------------------------------------------------------------------------------
// Stage settings

/// What the front stage reads of the configuration: `input.on_error`, `[resample]`, `[strain]`,
/// `[signature]`.
#[derive(Debug, Clone, PartialEq)]
pub struct FrontSettings {
    /// What a bad frame does to the stream.
    pub on_error: OnError,
    /// Resampling to a fixed rate (off when `fps` is 0).
    pub resample: ResampleSettings,
    /// The strain kernel.
    pub strain: StrainSettings,
    /// The per-frame strain signature.
    pub signature: SignatureSettings,
}

impl From<&Config> for FrontSettings {
    fn from(config: &Config) -> Self {
        Self {
            on_error: config.input.on_error,
            resample: config.resample.clone(),
            strain: config.strain.clone(),
            signature: config.signature.clone(),
        }
    }
}

/// What the segment stage reads of the configuration: `[segments]` and `[events]`.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentStageSettings {
    /// The segmenter's noise floor and emission lag.
    pub segments: SegmentSettings,
    /// Emit a `frame` event per frame (`events.frames`; live commands also turn it on for their view).
    pub frame_events: bool,
    /// Frame events carry the signature (`events.signature`).
    pub signature_events: bool,
}

impl From<&Config> for SegmentStageSettings {
    fn from(config: &Config) -> Self {
        Self {
            segments: config.segments.clone(),
            frame_events: config.events.frames,
            signature_events: config.events.signature,
        }
    }
}

/// What the post stage reads of the configuration: `[alignment]`, `[matching]` and `metric`.
#[derive(Debug, Clone, PartialEq)]
pub struct PostSettings {
    /// Scoring of the key-frame alignment.
    pub alignment: AlignmentSettings,
    /// The sliding window and how many matches an event lists.
    pub matching: MatchingSettings,
    /// Key-frame match events are emitted only with metric `paper` (otherwise the frame matcher answers).
    pub metric: Metric,
}

impl From<&Config> for PostSettings {
    fn from(config: &Config) -> Self {
        Self { alignment: config.alignment.clone(), matching: config.matching.clone(), metric: config.metric }
    }
}

/// Every standard stage's settings, taken once from a [`Config`] (by [`Pipeline::new`]).
#[derive(Debug, Clone, PartialEq)]
pub struct StageSettings {
    /// The front stage's.
    pub front: FrontSettings,
    /// The labeller's (`[labels]`).
    pub labels: LabelSettings,
    /// The segment stage's.
    pub segments: SegmentStageSettings,
    /// The post stage's.
    pub post: PostSettings,
}

impl From<&Config> for StageSettings {
    fn from(config: &Config) -> Self {
        Self {
            front: FrontSettings::from(config),
            labels: config.labels.clone(),
            segments: SegmentStageSettings::from(config),
            post: PostSettings::from(config),
        }
    }
}

// ---------------------------------------------------------------------------------------------------------
// The standard chain

/// The standard chain: front → labels → segments → post.
pub type StandardChain = Then<Then<Then<Node<FrontStage>, Node<Labeler>>, Node<SegmentStage>>, Node<PostStage>>;

/// The standard stages, before they are chained (batch jobs insert taps between them).
#[derive(Debug)]
pub struct Pipeline {
    /// Frame checks and strain.
    pub front: FrontStage,
    /// σ and labels.
    pub labels: Labeler,
    /// Segments and key frames.
    pub segments: SegmentStage,
    /// Codebook labels and matching.
    pub post: PostStage,
    /// What [`Pipeline::set_codebook`] builds the post stage with.
    post_settings: PostSettings,
}

impl Pipeline {
    /// A live pipeline (σ policies `running`, `window`, `fixed`): the one place that turns a configuration
    /// into the stages' settings.
    pub fn new(topology: &Topology, config: &Config) -> Result<Self, PipelineError> {
        Self::from_settings(topology, &StageSettings::from(config))
    }

    /// A live pipeline from settings already taken from a configuration (and possibly adjusted).
    pub fn from_settings(topology: &Topology, settings: &StageSettings) -> Result<Self, PipelineError> {
        let labels = Labeler::new(topology, &settings.labels)?;
        Ok(Self::assemble(topology, settings, labels))
    }

    /// A batch pipeline whose σ comes from the mean strain of the whole sequence (policy `global`).
    pub fn with_global_mean(topology: &Topology, config: &Config, mean: f64) -> Self {
        let settings = StageSettings::from(config);
        let labels = Labeler::with_global_mean(topology, &settings.labels, mean);
        Self::assemble(topology, &settings, labels)
    }

    fn assemble(topology: &Topology, settings: &StageSettings, labels: Labeler) -> Self {
        Self {
            front: FrontStage::new(topology, &settings.front),
            labels,
            segments: SegmentStage::new(topology, &settings.segments),
            post: PostStage::default(),
            post_settings: settings.post.clone(),
        }
    }

    /// Labels key frames with `codebook` and matches them against its references (the post stage).
    pub fn set_codebook(&mut self, codebook: Arc<Codebook>) -> Result<(), AlignError> {
        self.post = PostStage::with_codebook(codebook, &self.post_settings)?;
        Ok(())
    }

    /// Replaces the post stage (codebook labelling, matching).
    pub fn set_post(&mut self, post: PostStage) {
        self.post = post;
    }

    /// Installs the per-frame signature matcher (metric `signature` or `fused`); its `match` events follow
    /// each frame's segment events.
    pub fn set_frame_matcher(&mut self, matcher: FrameMatcher) {
        self.segments.frame_matcher = Some(matcher);
    }

    /// The per-frame signature matcher, if one is installed.
    pub fn frame_matcher(&self) -> Option<&FrameMatcher> {
        self.segments.frame_matcher.as_ref()
    }

    /// Moves the per-frame matcher's alignments to `remote` (the reference shards of a cluster); the events
    /// stay the same. Returns whether there was a per-frame matcher to move.
    pub fn share_frame_matcher(&mut self, remote: Box<dyn crate::align::frame_match::RemoteScores>) -> bool {
        match self.segments.frame_matcher.take() {
            Some(m) => {
                self.segments.frame_matcher = Some(m.with_remote(remote));
                true
            }
            None => false,
        }
    }

    /// The stages as one chain.
    pub fn into_chain(self) -> StandardChain {
        Node::new(self.front).then(self.labels).then(self.segments).then(self.post)
    }

    /// Runs every input through the chain on this thread and returns all events (tests, batch jobs).
    pub fn run(self, inputs: impl IntoIterator<Item = Input>) -> Vec<Event> {
        let mut events = Vec::new();
        let _ = run_inline(
            &mut self.into_chain(),
            inputs,
            RunOptions::default(),
            events_only(|e| {
                events.push(e);
                Ok::<(), Infallible>(())
            }),
        );
        events
    }

    /// Runs the chain one thread per stage with channels of `capacity`; `sink` gets every event in order.
    pub fn run_threaded<I, E>(
        self,
        inputs: I,
        capacity: usize,
        sink: impl FnMut(Event) -> Result<(), E>,
    ) -> Result<(), E>
    where
        I: IntoIterator<Item = Input> + Send,
        I::IntoIter: Send,
    {
        let options = RunOptions { capacity, ..RunOptions::default() };
        run_threaded(self.into_chain(), inputs, options, events_only(sink))
    }
}

/// Runs every input through `pipeline` on this thread and returns all events.
pub fn run_direct(pipeline: Pipeline, inputs: impl IntoIterator<Item = Input>) -> Vec<Event> {
    pipeline.run(inputs)
}
