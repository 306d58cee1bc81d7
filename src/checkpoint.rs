//! Checkpoint files: the whole pipeline state at a frame boundary plus where the event log stood, written
//! atomically (write a temporary file, fsync, rename, fsync the directory), so that a restarted `watch` or
//! `replay` resumes after the last input it processed and its event log continues exactly: no event is
//! duplicated or missing.
//!
//! This module owns the file format and the atomic write; the runtime decides when to take a snapshot
//! ([`crate::pipeline::run_threaded_with`]).

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::pipeline::{PipelineState, STATE_VERSION};

/// Marks checkpoint files.
pub const FORMAT: &str = "strainmatch-checkpoint";

/// Why a checkpoint cannot be read or written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CheckpointError {
    /// The OS refused.
    #[error("{path}: {reason}")]
    Io {
        /// File.
        path: String,
        /// OS error.
        reason: String,
    },
    /// Not a checkpoint, or a damaged one.
    #[error("{path}: not a readable strainmatch checkpoint ({reason}); delete it to start afresh")]
    Format {
        /// File.
        path: String,
        /// Parser message.
        reason: String,
    },
    /// Written by an incompatible version.
    #[error("{path}: checkpoint version {found}, this build reads {expected}; delete it to start afresh")]
    Version {
        /// File.
        path: String,
        /// Found.
        found: u32,
        /// Expected.
        expected: u32,
    },
    /// Made with another library than the one given now.
    #[error("{path}: the checkpoint was made with another library file; resume with the same --library")]
    LibraryChanged {
        /// File.
        path: String,
    },
}

/// A checkpoint: the pipeline state and the position of the event log.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Always [`FORMAT`].
    pub format: String,
    /// [`STATE_VERSION`].
    pub version: u32,
    /// Sequence number of the next event.
    pub next_seq: u64,
    /// Bytes of the event log written and flushed at the snapshot (the log is cut back to this on resume).
    pub events_bytes: u64,
    /// FNV-1a fingerprint of the library file in use, if any.
    pub library: Option<u64>,
    /// The stream ended (nothing left to resume).
    pub finished: bool,
    /// The stages (absent once finished).
    pub state: Option<PipelineState>,
}

impl Checkpoint {
    /// Reads a checkpoint, checking its format, version and library.
    pub fn load(path: &Path, library: Option<u64>) -> Result<Checkpoint, CheckpointError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| CheckpointError::Io { path: path.display().to_string(), reason: e.to_string() })?;
        let c: Checkpoint = serde_json::from_str(&text)
            .map_err(|e| CheckpointError::Format { path: path.display().to_string(), reason: e.to_string() })?;
        if c.format != FORMAT {
            return Err(CheckpointError::Format {
                path: path.display().to_string(),
                reason: format!("format {:?}", c.format),
            });
        }
        if c.version != STATE_VERSION {
            return Err(CheckpointError::Version {
                path: path.display().to_string(),
                found: c.version,
                expected: STATE_VERSION,
            });
        }
        if c.library != library {
            return Err(CheckpointError::LibraryChanged { path: path.display().to_string() });
        }
        Ok(c)
    }

    /// Writes the checkpoint atomically: a reader sees the old file or the new one, never a mix.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let io = |e: std::io::Error| CheckpointError::Io { path: path.display().to_string(), reason: e.to_string() };
        let json = serde_json::to_vec(self).expect("checkpoints serialise");
        let tmp: PathBuf = path.with_extension("tmp");
        {
            let mut f = std::fs::File::create(&tmp).map_err(io)?;
            f.write_all(&json).map_err(io)?;
            f.sync_all().map_err(io)?;
        }
        std::fs::rename(&tmp, path).map_err(io)?;
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    }
}

/// FNV-1a over bytes: a stable fingerprint (std's hasher is not stable across releases).
pub fn fingerprint(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}
