//! Checkpoints: the state of every stage at a consistent cut, where the event log stood, and which stream
//! and configuration they belong to, in a compact binary file written atomically (write a temporary file,
//! fsync, rename, fsync the directory), so that a restarted `watch` or `replay` resumes after the last input
//! it processed and its event log continues exactly: no event duplicated or missing.
//!
//! The file is `MAGIC`, the format version (u32 LE), the payload length (u64 LE), the payload (postcard)
//! and a CRC-32 (IEEE) checksum of the payload, zero-extended to u64 LE (format 2 used FNV-1a there and
//! still loads). The mesh connectivity is stored once, in the payload's
//! header; stages store only their own dynamic state and validate it when restored. A state is bound to its
//! stream: the recording's identity (source, vertex count, a fingerprint of the faces), the digest of the
//! configuration that shapes the events, and the library's fingerprint; a mismatch is a typed error.
//!
//! This module owns the format, its validation and the stores ([`FileStore`], [`MemoryStore`]); the runtime
//! ([`crate::runtime`]) decides when to save.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};

use crate::mesh::{Frame, Topology, TopologyError};
use crate::pipeline::StageState;

/// The first bytes of every checkpoint file.
pub const MAGIC: [u8; 8] = *b"SMSTATE\0";

/// Version of the checkpoint format (bumped on any incompatible change of the file or of a stage state).
pub const VERSION: u32 = 3;

/// The previous format: the same payload, an FNV-1a checksum (byte-serial, ~1.4 ns a byte: 6 ms of a
/// 4.5 MB checkpoint's save, where CRC-32 with carry-less multiplication takes well under 1 ms).
const VERSION_FNV: u32 = 2;

/// The checksum of a payload in the current format.
pub fn checksum(payload: &[u8]) -> u64 {
    crc32fast::hash(payload) as u64
}

/// Why a checkpoint cannot be read, written or used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The OS refused.
    #[error("{path}: cannot {action} the checkpoint")]
    Io {
        /// File.
        path: String,
        /// `read` or `write`.
        action: &'static str,
        /// OS error.
        #[source]
        source: std::io::Error,
    },
    /// Not a checkpoint at all.
    #[error("{path}: not a strainmatch checkpoint (it does not start with the checkpoint mark)")]
    NotACheckpoint {
        /// File.
        path: String,
    },
    /// Written by an incompatible version.
    #[error("{path}: checkpoint format {found}, this build reads {expected}; run with --restart to start over")]
    Version {
        /// File.
        path: String,
        /// Found.
        found: u32,
        /// Expected.
        expected: u32,
    },
    /// Shorter or longer than its header says.
    #[error("{path}: the checkpoint is truncated or has trailing bytes ({found} bytes, {expected} expected)")]
    Length {
        /// File.
        path: String,
        /// Bytes found.
        found: u64,
        /// Bytes the header announces.
        expected: u64,
    },
    /// The checksum does not match: the file was damaged or edited.
    #[error("{path}: the checkpoint's checksum does not match (damaged or edited); run with --restart to start over")]
    Checksum {
        /// File.
        path: String,
    },
    /// The payload does not decode.
    #[error("{path}: the checkpoint's contents do not decode")]
    Decode {
        /// File.
        path: String,
        /// Decoder error.
        #[source]
        source: postcard::Error,
    },
    /// The stored mesh is not a mesh.
    #[error("{path}: the checkpoint's mesh is invalid")]
    Topology {
        /// File.
        path: String,
        /// Why.
        #[source]
        source: TopologyError,
    },
    /// A stage refused its state.
    #[error("{path}: the checkpoint does not fit this stream")]
    State {
        /// File.
        path: String,
        /// The stage's error.
        #[source]
        source: crate::pipeline::StateError,
    },
    /// Made for another recording.
    #[error(
        "{path}: the checkpoint belongs to another recording ({saved}), not {now}; run with --restart to start over"
    )]
    OtherRecording {
        /// File.
        path: String,
        /// The recording the checkpoint was made for.
        saved: String,
        /// The recording given now.
        now: String,
    },
    /// Made with another configuration.
    #[error(
        "{path}: the checkpoint was made with another configuration (digest {saved:016x}, now {now:016x}); resume with \
         the same --config and --set, or run with --restart to start over"
    )]
    OtherConfiguration {
        /// File.
        path: String,
        /// Digest saved.
        saved: u64,
        /// Digest now.
        now: u64,
    },
    /// Made with another library.
    #[error("{path}: the checkpoint was made with another library file; resume with the same --library or --restart")]
    LibraryChanged {
        /// File.
        path: String,
    },
}

/// Which recording a stream is: where it comes from and its first frame's mesh.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StreamIdentity {
    /// The source as the user named it (a directory, a `.pc2` file, or a name for in-memory streams).
    pub source: String,
    /// Vertices of the first frame.
    pub vertex_count: u64,
    /// Triangles of the first frame.
    pub triangle_count: u64,
    /// FNV-1a fingerprint of the first frame's faces.
    pub faces: u64,
}

impl StreamIdentity {
    /// The identity of a stream named `source` whose mesh is `topology`.
    pub fn new(source: impl Into<String>, topology: &Topology) -> Self {
        Self {
            source: source.into(),
            vertex_count: topology.vertex_count() as u64,
            triangle_count: topology.triangle_count() as u64,
            faces: faces_fingerprint(topology.faces()),
        }
    }

    /// The identity of a recording named `source` whose first frame is `frame` (read again on resume, so
    /// that a recording replaced under the same name is noticed). A frame without faces leaves the faces
    /// unchecked.
    pub fn of_frame(source: impl Into<String>, frame: &Frame) -> Self {
        let faces = frame.faces.as_deref().map(Vec::as_slice).unwrap_or_default();
        Self {
            source: source.into(),
            vertex_count: frame.positions.len() as u64,
            triangle_count: faces.len() as u64,
            faces: if faces.is_empty() { 0 } else { faces_fingerprint(faces) },
        }
    }

    /// Only the source's name (nothing of the recording could be read to check).
    pub fn named(source: impl Into<String>) -> Self {
        Self { source: source.into(), vertex_count: 0, triangle_count: 0, faces: 0 }
    }

    /// Whether `now` is this recording: the same source and, as far as `now` knows them, the same vertex
    /// count and faces.
    pub fn same_recording(&self, now: &StreamIdentity) -> bool {
        self.source == now.source
            && (now.vertex_count == 0 || now.vertex_count == self.vertex_count)
            && (now.triangle_count == 0 || (now.triangle_count == self.triangle_count && now.faces == self.faces))
    }
}

impl std::fmt::Display for StreamIdentity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {} vertices, {} triangles", self.source, self.vertex_count, self.triangle_count)
    }
}

fn faces_fingerprint(faces: &[[u32; 3]]) -> u64 {
    let mut bytes = Vec::with_capacity(faces.len() * 12);
    for f in faces {
        for v in f {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    fingerprint(&bytes)
}

/// Where the event log stood at a checkpoint.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LogPosition {
    /// Sequence number of the next event.
    pub next_seq: u64,
    /// Bytes of the log written and flushed (a file log is cut back to this on resume).
    pub bytes: u64,
}

/// What binds a checkpoint to its stream.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Binding {
    /// The recording.
    pub identity: StreamIdentity,
    /// [`crate::config::Config::stream_digest`] of the configuration.
    pub config_digest: u64,
    /// Fingerprint of the library file, if any.
    pub library: Option<u64>,
}

/// A checkpoint: the binding, the mesh once, the event log's position and every stage's state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Which stream, configuration and library.
    pub binding: Binding,
    /// The mesh: vertex count and faces (stored once; stages rebuild from it).
    pub vertex_count: u64,
    /// Faces of the mesh.
    pub faces: Vec<[u32; 3]>,
    /// Where the event log stood.
    pub log: LogPosition,
    /// Stream inputs consumed (frames and errors).
    pub consumed: u64,
    /// Last stream position the state includes: a resumed source starts after it.
    pub resume_after: Option<u64>,
    /// The stream ended: nothing is left to resume.
    pub finished: bool,
    /// Every stage's state, in chain order (empty once finished).
    pub stages: Vec<StageState>,
}

impl Checkpoint {
    /// The stored mesh.
    pub fn topology(&self, path: &str) -> Result<Topology, CheckpointError> {
        Topology::new(self.vertex_count as usize, self.faces.clone())
            .map_err(|source| CheckpointError::Topology { path: path.into(), source })
    }

    /// Checks the binding against the stream about to run; `path` names the checkpoint in errors.
    pub fn check_binding(&self, now: &Binding, path: &str) -> Result<(), CheckpointError> {
        let saved = &self.binding;
        if !saved.identity.same_recording(&now.identity) {
            return Err(CheckpointError::OtherRecording {
                path: path.into(),
                saved: saved.identity.to_string(),
                now: if now.identity.vertex_count == 0 {
                    now.identity.source.clone()
                } else {
                    now.identity.to_string()
                },
            });
        }
        if saved.config_digest != now.config_digest {
            return Err(CheckpointError::OtherConfiguration {
                path: path.into(),
                saved: saved.config_digest,
                now: now.config_digest,
            });
        }
        if saved.library != now.library {
            return Err(CheckpointError::LibraryChanged { path: path.into() });
        }
        Ok(())
    }

    /// The checkpoint as file bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        // Encoded straight after the header into a buffer of about the right size (one copy of the states).
        let estimate =
            self.stages.iter().map(|s| s.name.len() + s.bytes.len() + 10).sum::<usize>() + self.faces.len() * 12 + 1024;
        let mut out = Vec::with_capacity(estimate);
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&[0; 8]);
        let mut out = postcard::to_extend(self, out).expect("checkpoints encode");
        let header = MAGIC.len() + 12;
        let len = (out.len() - header) as u64;
        out[MAGIC.len() + 4..header].copy_from_slice(&len.to_le_bytes());
        let sum = checksum(&out[header..]);
        out.extend_from_slice(&sum.to_le_bytes());
        out
    }

    /// Reads file bytes, checking the mark, version, length and checksum; `path` names the file in errors.
    pub fn from_bytes(bytes: &[u8], path: &str) -> Result<Checkpoint, CheckpointError> {
        let path = path.to_string();
        if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
            return Err(CheckpointError::NotACheckpoint { path });
        }
        let header = MAGIC.len() + 12;
        if bytes.len() < header {
            return Err(CheckpointError::Length { path, found: bytes.len() as u64, expected: header as u64 + 8 });
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if version != VERSION && version != VERSION_FNV {
            return Err(CheckpointError::Version { path, found: version, expected: VERSION });
        }
        let len = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes"));
        let expected = (header as u64).saturating_add(len).saturating_add(8);
        if bytes.len() as u64 != expected {
            return Err(CheckpointError::Length { path, found: bytes.len() as u64, expected });
        }
        let payload = &bytes[header..header + len as usize];
        let sum = u64::from_le_bytes(bytes[header + len as usize..].try_into().expect("8 bytes"));
        let computed = if version == VERSION_FNV { fingerprint(payload) } else { checksum(payload) };
        if computed != sum {
            return Err(CheckpointError::Checksum { path });
        }
        postcard::from_bytes(payload).map_err(|source| CheckpointError::Decode { path, source })
    }
}

/// Where checkpoints are kept.
pub trait CheckpointStore: Send {
    /// The last checkpoint saved, if any.
    fn load(&mut self) -> Result<Option<Checkpoint>, CheckpointError>;
    /// Replaces the stored checkpoint (atomically: a reader sees the old one or the new one).
    fn save(&mut self, checkpoint: &Checkpoint) -> Result<(), CheckpointError>;
    /// Forgets the stored checkpoint (start over).
    fn clear(&mut self) -> Result<(), CheckpointError>;
    /// How errors name this store (a file path).
    fn name(&self) -> String;
}

/// Checkpoints in a file, replaced atomically.
#[derive(Debug, Clone)]
pub struct FileStore {
    path: PathBuf,
}

impl FileStore {
    /// A store at `path` (nothing is read or written yet).
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self { path: path.into() }
    }

    fn io(&self, action: &'static str) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
        move |source| CheckpointError::Io { path: self.path.display().to_string(), action, source }
    }
}

impl CheckpointStore for FileStore {
    fn load(&mut self) -> Result<Option<Checkpoint>, CheckpointError> {
        match std::fs::read(&self.path) {
            Ok(bytes) => Checkpoint::from_bytes(&bytes, &self.name()).map(Some),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(self.io("read")(e)),
        }
    }

    fn save(&mut self, checkpoint: &Checkpoint) -> Result<(), CheckpointError> {
        let bytes = checkpoint.to_bytes();
        let tmp = self.path.with_extension("tmp");
        {
            let mut f = std::fs::File::create(&tmp).map_err(self.io("write"))?;
            f.write_all(&bytes).map_err(self.io("write"))?;
            f.sync_all().map_err(self.io("write"))?;
        }
        std::fs::rename(&tmp, &self.path).map_err(self.io("write"))?;
        let dir = self.path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    }

    fn clear(&mut self) -> Result<(), CheckpointError> {
        match std::fs::remove_file(&self.path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(self.io("write")(e)),
            _ => Ok(()),
        }
    }

    fn name(&self) -> String {
        self.path.display().to_string()
    }
}

/// Checkpoints in memory, as file bytes (tests, embedding): clones share the same slot, so a test can
/// keep one while a run that is "killed" drops the other.
#[derive(Debug, Clone, Default)]
pub struct MemoryStore {
    bytes: Arc<Mutex<Option<Vec<u8>>>>,
    saves: Arc<Mutex<u64>>,
}

impl MemoryStore {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// The stored bytes, if any.
    pub fn bytes(&self) -> Option<Vec<u8>> {
        self.bytes.lock().expect("store lock").clone()
    }

    /// Replaces the stored bytes (tests damage them).
    pub fn set_bytes(&self, bytes: Option<Vec<u8>>) {
        *self.bytes.lock().expect("store lock") = bytes;
    }

    /// How many checkpoints were saved.
    pub fn saves(&self) -> u64 {
        *self.saves.lock().expect("store lock")
    }
}

impl CheckpointStore for MemoryStore {
    fn load(&mut self) -> Result<Option<Checkpoint>, CheckpointError> {
        self.bytes().map(|b| Checkpoint::from_bytes(&b, &self.name())).transpose()
    }

    fn save(&mut self, checkpoint: &Checkpoint) -> Result<(), CheckpointError> {
        self.set_bytes(Some(checkpoint.to_bytes()));
        *self.saves.lock().expect("store lock") += 1;
        Ok(())
    }

    fn clear(&mut self) -> Result<(), CheckpointError> {
        self.set_bytes(None);
        Ok(())
    }

    fn name(&self) -> String {
        "(memory)".into()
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
