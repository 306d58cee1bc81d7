//! The library's front door for the design card's third use, replaying recorded sequences in tests: a
//! [`Library`] of reference motions (built from recordings or loaded from a `library build` file) and a
//! [`Session`] that replays a recording through the live runtime and keeps its events and matches.
//!
//! A session runs exactly what `strainmatch replay` runs (the same chain, the same events), on the calling
//! thread and without checkpoints. This module owns no stage logic; it wires [`crate::runtime::live`] to a
//! memory sink.
//!
//! ```
//! use strainmatch::synth::{MotionKind, MotionParams, generate};
//! use strainmatch::{Config, Library, Session};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let dir = tempfile::tempdir()?;
//! let config = Config::from_toml_str("", "my test", &["matching.window=6".into()])?;
//! // Two reference recordings (a user has their own; here they are synthesised).
//! let mut references = Vec::new();
//! for kind in [MotionKind::BendMiddle, MotionKind::Twist] {
//!     let seq = generate(kind, &MotionParams::default());
//!     let path = dir.path().join(kind.name());
//!     strainmatch::io::write_obj_frames(&path, &seq.faces, &seq.frames)?;
//!     references.push(path);
//! }
//! let library = Library::build(&references, &config)?;
//!
//! // The recording under test: another take of the twist, slower and noisy.
//! let take = generate(MotionKind::Twist, &MotionParams { speed: 0.8, noise: 0.0002, seed: 7, ..Default::default() });
//! let recording = dir.path().join("take");
//! strainmatch::io::write_obj_frames(&recording, &take.faces, &take.frames)?;
//!
//! let session = Session::replay_with(&recording, &config, &library)?;
//! assert!(session.key_frames().count() >= 2);
//! assert_eq!(session.best_match().map(|m| m.reference.as_str()), Some("twist"));
//! # Ok(())
//! # }
//! ```

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::batch::{BatchError, build_codebook, segment_all};
use crate::codebook::{Codebook, CodebookError};
use crate::config::Config;
use crate::events::{Event, KeyFrame, MatchEntry};
use crate::io::ReadError;
use crate::runtime::live::{self, LiveError, Start, Stream};
use crate::sinks::MemorySink;
use crate::sources::FrameSource;
use crate::sources::replay::ReplaySource;

/// Why a session or a library cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The recording cannot be opened.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The stream cannot run.
    #[error(transparent)]
    Live(#[from] LiveError),
    /// Segmenting the references failed.
    #[error(transparent)]
    Batch(#[from] BatchError),
    /// The library file cannot be read.
    #[error(transparent)]
    Codebook(#[from] CodebookError),
    /// The library file cannot be read.
    #[error("{path}: cannot read the library")]
    Io {
        /// File.
        path: String,
        /// OS error.
        #[source]
        source: std::io::Error,
    },
}

/// Reference motions to match against: a codebook with the label sequence of every reference.
#[derive(Debug, Clone)]
pub struct Library {
    codebook: Arc<Codebook>,
    fingerprint: u64,
}

impl Library {
    /// Segments `recordings` (directories of frames or `.pc2` files, named by their folder or file stem) and
    /// trains a codebook over their key frames, as `strainmatch library build` does.
    pub fn build(recordings: &[PathBuf], config: &Config) -> Result<Self, SessionError> {
        let runs = segment_all(recordings, config, &|_, _| {})?;
        Ok(Self::from_codebook(build_codebook(&runs, config, None)?))
    }

    /// Reads a library written by `strainmatch library build`.
    pub fn load(path: &Path) -> Result<Self, SessionError> {
        let bytes =
            std::fs::read(path).map_err(|source| SessionError::Io { path: path.display().to_string(), source })?;
        let codebook = Codebook::from_json_str_named(&String::from_utf8_lossy(&bytes), &path.display().to_string())?;
        Ok(Self { codebook: Arc::new(codebook), fingerprint: crate::checkpoint::fingerprint(&bytes) })
    }

    /// A library of a codebook in memory.
    pub fn from_codebook(codebook: Codebook) -> Self {
        let fingerprint = crate::checkpoint::fingerprint(codebook.to_json_string().as_bytes());
        Self { codebook: Arc::new(codebook), fingerprint }
    }

    /// The codebook.
    pub fn codebook(&self) -> &Codebook {
        &self.codebook
    }

    /// The reference names, in library order.
    pub fn references(&self) -> impl Iterator<Item = &str> {
        self.codebook.references.iter().map(|r| r.name.as_str())
    }
}

/// A recording replayed through the live runtime: every event it gave, in order.
#[derive(Debug, Clone)]
pub struct Session {
    events: Vec<Event>,
}

impl Session {
    /// Replays `recording` (a directory of frames or a `.pc2` file) without a library: segments and key
    /// frames only.
    pub fn replay(recording: impl AsRef<Path>, config: &Config) -> Result<Self, SessionError> {
        Self::run(recording.as_ref(), config, None)
    }

    /// Replays `recording`, labelling key frames and matching them against `library`.
    pub fn replay_with(recording: impl AsRef<Path>, config: &Config, library: &Library) -> Result<Self, SessionError> {
        Self::run(recording.as_ref(), config, Some(library))
    }

    fn run(recording: &Path, config: &Config, library: Option<&Library>) -> Result<Self, SessionError> {
        let mut stream = Stream { threaded: false, ..Stream::new(recording.display().to_string(), config) };
        if let Some(l) = library {
            stream = stream.with_library(l.codebook.clone(), l.fingerprint);
        }
        let mut source = ReplaySource::open(recording, &config.input, None)?;
        let mut sink = MemorySink::new();
        live::run(&stream, Start::Fresh, std::iter::from_fn(|| source.next_item()), &mut sink, None, None)?;
        Ok(Self { events: sink.events() })
    }

    /// Every event, in order (as the JSON Lines log has them).
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// The key frames, in order.
    pub fn key_frames(&self) -> impl Iterator<Item = &KeyFrame> {
        self.events.iter().filter_map(|e| match e {
            Event::KeyFrame(k) => Some(k),
            _ => None,
        })
    }

    /// Every match event as (frame, ranked references), in order.
    pub fn matches(&self) -> impl Iterator<Item = (u64, &[MatchEntry])> {
        self.events.iter().filter_map(|e| match e {
            Event::Match { frame, best, .. } => Some((*frame, best.as_slice())),
            _ => None,
        })
    }

    /// The best reference of the last match: what the live view shows at the end of the recording.
    pub fn best_match(&self) -> Option<&MatchEntry> {
        self.matches().last().and_then(|(_, best)| best.first())
    }
}
