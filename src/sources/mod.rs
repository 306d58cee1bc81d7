//! Frame sources: where frames come from before the pipeline sees them. [`replay::ReplaySource`] reads a
//! recording (a directory of frame files or a PC2 cache), optionally paced at its own rate;
//! [`watch::WatchSource`] follows a directory that another program fills. Both give the same items for
//! the same files, numbered the same way (see [`crate::io::sequence`]), behind [`FrameSource`].
//!
//! Sources own threads, file-system access and wall-clock time (through an injected [`Clock`]); they do
//! not check frames against the topology, resample or decide whether an error stops the stream (the
//! pipeline does that, via `input.on_error`).

pub mod read_ahead;
pub mod replay;
pub mod watch;

use std::sync::{Arc, Mutex};

use crate::io::ReadError;
use crate::mesh::Frame;

/// One item of a source's stream.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceItem {
    /// The next frame.
    Frame(Frame),
    /// A file that could not be read; the source goes on with the next one.
    Error(SourceError),
    /// Frame numbers that never arrived (watch: after `watch.gap_timeout`; replay: holes in the numbering).
    Gap {
        /// Number of the last file before the gap.
        after_number: u64,
        /// The missing numbers, ascending (at most [`MAX_GAP_LIST`] of them; the rest are implied).
        missing: Vec<u64>,
    },
}

/// The longest list of missing numbers a [`SourceItem::Gap`] carries.
pub const MAX_GAP_LIST: usize = 10_000;

/// A stream of frames. `next_item` blocks until an item is available; `None` is the end of the stream.
pub trait FrameSource: Send {
    /// The next item, or `None` at the end of the stream.
    fn next_item(&mut self) -> Option<SourceItem>;
}

/// Why a source produced no frame for a file, or cannot go on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SourceError {
    /// The file at stream position `index` did not read; it keeps its position.
    #[error("frame {index}: {error}")]
    Read {
        /// Stream position of the file.
        index: u64,
        /// The reader's error (names the file and the line or byte).
        error: ReadError,
    },
    /// A watched file failed every parse attempt and was moved aside.
    #[error("frame {index}: {error} (after {attempts} attempts; {})", moved_to_text(.moved_to))]
    Rejected {
        /// Stream position of the file.
        index: u64,
        /// The last reader error.
        error: ReadError,
        /// Parse attempts made.
        attempts: u32,
        /// Where the file was moved (`DIR/rejected/NAME`), if the move succeeded.
        moved_to: Option<String>,
    },
    /// A watched file arrived after its number had been reported missing; it has no stream position.
    #[error("{path}: frame number {number} arrived after its gap was reported; {}", moved_to_text(.moved_to))]
    Late {
        /// The file.
        path: String,
        /// Its frame number.
        number: u64,
        /// Where the file was moved, if the move succeeded.
        moved_to: Option<String>,
    },
    /// A watched file not taken at shutdown (still being written, or behind a missing number); it is
    /// left in place and has no stream position.
    #[error("{path}: {reason}")]
    Incomplete {
        /// The file.
        path: String,
        /// Why it was not taken.
        reason: String,
    },
    /// The source itself cannot start or go on (directory missing, watcher failed).
    #[error("{path}: {reason}")]
    Source {
        /// Directory or file.
        path: String,
        /// What went wrong and how to fix it.
        reason: String,
    },
}

fn moved_to_text(moved_to: &Option<String>) -> String {
    match moved_to {
        Some(p) => format!("moved to {p}"),
        None => "could not be moved aside".into(),
    }
}

impl SourceError {
    /// The stream position the error occupies, if any.
    pub fn index(&self) -> Option<u64> {
        match self {
            SourceError::Read { index, .. } | SourceError::Rejected { index, .. } => Some(*index),
            SourceError::Late { .. } | SourceError::Incomplete { .. } | SourceError::Source { .. } => None,
        }
    }
}

/// Wall-clock time as sources see it: injected so that tests of pacing and timeouts need not wait.
pub trait Clock: Send {
    /// Seconds since an arbitrary origin, monotonic.
    fn now(&self) -> f64;
    /// Waits `secs` seconds (no-op for `secs <= 0`).
    fn sleep(&self, secs: f64);
}

/// The real, monotonic clock.
#[derive(Debug, Clone)]
pub struct SystemClock {
    origin: std::time::Instant,
}

impl SystemClock {
    /// A clock whose origin is now.
    pub fn new() -> Self {
        Self { origin: std::time::Instant::now() }
    }
}

impl Default for SystemClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for SystemClock {
    fn now(&self) -> f64 {
        self.origin.elapsed().as_secs_f64()
    }
    fn sleep(&self, secs: f64) {
        if secs > 0.0 && secs.is_finite() {
            std::thread::sleep(std::time::Duration::from_secs_f64(secs));
        }
    }
}

/// A clock for tests: time stands still except when someone sleeps, which advances it at once. Clones
/// share the same time, so a test can read what the source waited.
#[derive(Debug, Clone, Default)]
pub struct FakeClock {
    now: Arc<Mutex<f64>>,
}

impl FakeClock {
    /// A fake clock at time 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves time forward by `secs`.
    pub fn advance(&self, secs: f64) {
        if let Ok(mut t) = self.now.lock() {
            *t += secs.max(0.0);
        }
    }
}

impl Clock for FakeClock {
    fn now(&self) -> f64 {
        self.now.lock().map(|t| *t).unwrap_or(0.0)
    }
    fn sleep(&self, secs: f64) {
        self.advance(secs);
    }
}

/// A shutdown flag set by SIGINT or SIGTERM, for [`watch::WatchSource::start`] and the runtime: the first
/// signal sets it (the pipeline drains and the program exits 0); a second one while it is set exits at
/// once with status 1, for a pipeline that does not drain.
pub fn shutdown_on_signals() -> std::io::Result<Arc<std::sync::atomic::AtomicBool>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let flag = Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        // Registered first, so it sees the flag as it was before this signal set it.
        signal_hook::flag::register_conditional_shutdown(signal, 1, flag.clone())?;
        signal_hook::flag::register(signal, flag.clone())?;
    }
    Ok(flag)
}
