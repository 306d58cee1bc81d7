//! The event stream: every result the pipeline reports, as one closed enum, and its JSON Lines envelope.
//!
//! Each line is one JSON object `{"v": SCHEMA_VERSION, "seq": n, "type": "...", ...}`; `seq` counts events
//! from 0 over the whole run (a resumed run continues the count). The schema is documented in the README.
//! Stages produce [`Event`]s; only sinks serialise them.

use serde::{Deserialize, Serialize};

use crate::graph::KeyFrameGraph;

/// Version of the event schema; bumped on any incompatible change.
pub const SCHEMA_VERSION: u32 = 1;

/// Identifier of a spatio-temporal segment (unique within a stream).
pub type SegmentId = u64;

/// A key frame and its graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyFrame {
    /// Frame index.
    pub frame: u64,
    /// Time stamp (seconds).
    pub time: f64,
    /// Why this frame is a key frame: `first`, `segment_start`, `segment_end` (all that apply).
    pub reasons: Vec<KeyFrameReason>,
    /// Significant segments active at this frame (their extents make the deformed nodes).
    pub segments: Vec<SegmentId>,
    /// How many of them were still open when the key frame was emitted (non-zero only when the lag forced it).
    pub open_segments: u32,
    /// The graph.
    pub graph: KeyFrameGraph,
    /// Codebook label, when a codebook is loaded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<usize>,
    /// Distance of the projected embedding to its centre, when labelled.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label_distance: Option<f64>,
    /// The projected embedding (kept for alignment over embeddings; not serialised).
    #[serde(skip)]
    pub embedding: Option<Vec<f64>>,
}

/// Why a frame is a key frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KeyFrameReason {
    /// The first frame of the stream.
    First,
    /// A segment's interval begins here.
    SegmentStart,
    /// A segment's interval ended at the previous frame.
    SegmentEnd,
}

/// One reference in a match event.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MatchEntry {
    /// Reference name.
    pub reference: String,
    /// Smith-Waterman score δ.
    pub delta: f64,
    /// Normalised similarity ρ.
    pub rho: f64,
    /// Aligned live frames `[first, last]` (frame indices), if anything aligned.
    pub live_frames: Option<[u64; 2]>,
    /// Aligned reference frames `[first, last]`.
    pub reference_frames: Option<[u64; 2]>,
}

/// Everything the pipeline reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Event {
    /// Per-frame summary (only with `events.frames = true`).
    Frame {
        /// Frame index.
        frame: u64,
        /// Time stamp.
        time: f64,
        /// σ used for the labels.
        sigma: f64,
        /// Strain threshold.
        threshold: f64,
        /// Deformed triangles.
        deformed: u32,
        /// Degenerate triangles (zero area at the previous frame).
        degenerate: u32,
        /// Capped strains.
        capped: u32,
        /// The frame's strain signature (with `events.signature = true`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        signature: Option<Vec<f64>>,
    },
    /// A segment reached the noise floor (it counts from now on; `first` may be in the past).
    SegmentStarted {
        /// Segment.
        segment: SegmentId,
        /// First frame of its interval.
        first: u64,
        /// Frame at which it reached the floor.
        frame: u64,
    },
    /// Segments found to be one: `from` are merged into `into` (which keeps the earliest start).
    SegmentMerged {
        /// Surviving segment.
        into: SegmentId,
        /// Absorbed segments.
        from: Vec<SegmentId>,
        /// Frame at which the merge was seen.
        frame: u64,
    },
    /// A significant segment ended (no deformed triangle at `last + 1`).
    SegmentEnded {
        /// Segment.
        segment: SegmentId,
        /// First frame.
        first: u64,
        /// Last frame.
        last: u64,
        /// Number of triangles in its extent.
        extent: u32,
    },
    /// A key frame with its graph.
    KeyFrame(KeyFrame),
    /// The best references after a key frame.
    Match {
        /// Key frame that triggered the update.
        frame: u64,
        /// Its time.
        time: f64,
        /// Number of live key frames in the window (per-frame matches: live frames since the best match
        /// started).
        window: u32,
        /// Best references, best first.
        best: Vec<MatchEntry>,
        /// `"signature"` for per-frame matches (metric `signature` or `fused`); absent for key-frame matches.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        metric: Option<String>,
    },
    /// A frame that could not be used (the stream goes on or stops per `input.on_error`).
    FrameError {
        /// Where it came from.
        origin: String,
        /// What is wrong.
        message: String,
    },
    /// Frames that never arrived within `watch.gap_timeout`.
    Gap {
        /// Last file number before the gap.
        after_number: u64,
        /// Missing file numbers.
        missing: Vec<u64>,
    },
    /// End of stream totals.
    Summary {
        /// Frames processed.
        frames: u64,
        /// Key frames emitted.
        key_frames: u64,
        /// Significant segments.
        segments: u64,
        /// Segments below the noise floor.
        noise_segments: u64,
        /// Frames rejected.
        errors: u64,
    },
}

impl Event {
    /// The `type` tag of the event.
    pub fn kind(&self) -> &'static str {
        match self {
            Event::Frame { .. } => "frame",
            Event::SegmentStarted { .. } => "segment_started",
            Event::SegmentMerged { .. } => "segment_merged",
            Event::SegmentEnded { .. } => "segment_ended",
            Event::KeyFrame(_) => "key_frame",
            Event::Match { .. } => "match",
            Event::FrameError { .. } => "frame_error",
            Event::Gap { .. } => "gap",
            Event::Summary { .. } => "summary",
        }
    }
}

/// An event with its envelope, as written to JSON Lines.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    /// Schema version.
    pub v: u32,
    /// Sequence number over the run.
    pub seq: u64,
    /// The event (its fields and `type` are flattened into the object).
    #[serde(flatten)]
    pub event: Event,
}

impl Envelope {
    /// One JSON line (without the newline).
    pub fn to_json_line(&self) -> String {
        serde_json::to_string(self).expect("events serialise to JSON")
    }
}
