//! Mesh sequence input and output formats: OBJ, PLY (ascii, binary little- and big-endian) and PC2
//! readers and writers, NPY output, frame ordering in a directory ([`sequence`]) and resampling to a
//! fixed rate ([`resample`]).
//!
//! Readers parse from a byte buffer (a file is read whole into one `Vec<u8>`, never copied into a
//! `String`), with a hand-written scanner and `fast-float2` for numbers. Every reader returns a typed
//! [`ReadError`] naming the file and the line (text formats) or byte offset (binary formats) of the first
//! problem; no input makes a reader panic (a proptest and fuzz targets check it).
//!
//! This module does not watch directories or pace replays (that is [`crate::sources`]) and does not check
//! frames against a topology (that is [`crate::mesh`]).

pub mod npy;
pub mod obj;
pub mod pc2;
pub mod ply;
pub mod resample;
pub(crate) mod scan;
pub mod sequence;

use std::path::Path;

use crate::math::Vec3;

pub use obj::{parse_obj, write_obj, write_obj_frames};
pub use ply::{PlyFormat, parse_ply, write_ply};

/// The geometry one mesh file carries: vertex positions and triangles (polygons are fan-triangulated).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeshData {
    /// Vertex positions, in file order.
    pub positions: Vec<Vec3>,
    /// Triangles as 0-based vertex indices.
    pub faces: Vec<[u32; 3]>,
}

/// Why a mesh or sequence file cannot be read. Every variant names the file, and the line or byte offset
/// where the file itself is at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReadError {
    /// The operating system refused (missing file, permissions, ...).
    #[error("{path}: {reason}")]
    Io {
        /// File or directory path.
        path: String,
        /// OS error text.
        reason: String,
    },
    /// A text format (OBJ, ascii PLY, PLY header) is malformed at a line (1-based).
    #[error("{origin}:{line}: {reason}")]
    Line {
        /// File name.
        origin: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong and what was expected.
        reason: String,
    },
    /// A binary format (binary PLY body, PC2) is malformed at a byte offset (0-based).
    #[error("{origin}: at byte {offset}: {reason}")]
    Byte {
        /// File name.
        origin: String,
        /// 0-based byte offset.
        offset: u64,
        /// What is wrong and what was expected.
        reason: String,
    },
    /// The file parses but cannot serve as a frame (no vertices, vertex counts that disagree, ...).
    #[error("{origin}: {reason}")]
    Content {
        /// File name.
        origin: String,
        /// What is wrong and how to fix it.
        reason: String,
    },
    /// The file name has no extension this crate reads.
    #[error("{path}: unknown mesh format; frame files must end in .obj or .ply (point caches in .pc2)")]
    Extension {
        /// File path.
        path: String,
    },
    /// Two files of a sequence directory carry the same frame number.
    #[error(
        "{first} and {second} both carry frame number {number}; frames are ordered by the last integer in the \
         file name, so remove or rename one of them"
    )]
    DuplicateNumber {
        /// The shared number.
        number: u64,
        /// The file seen first (in name order).
        first: String,
        /// The other file.
        second: String,
    },
}

impl ReadError {
    pub(crate) fn io(path: &Path, e: &std::io::Error) -> Self {
        ReadError::Io { path: path.display().to_string(), reason: e.to_string() }
    }
}

/// The mesh formats [`read_mesh_file`] recognises by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshFormat {
    /// Wavefront OBJ.
    Obj,
    /// Stanford PLY (any of its three encodings).
    Ply,
}

impl MeshFormat {
    /// The format of `path` by its extension (case-insensitive), if it is a mesh format.
    pub fn of_path(path: &Path) -> Option<MeshFormat> {
        let ext = path.extension()?.to_str()?;
        if ext.eq_ignore_ascii_case("obj") {
            Some(MeshFormat::Obj)
        } else if ext.eq_ignore_ascii_case("ply") {
            Some(MeshFormat::Ply)
        } else {
            None
        }
    }
}

/// Parses `bytes` in `format`; `origin` names the source in errors.
pub fn parse_mesh(bytes: &[u8], format: MeshFormat, origin: &str) -> Result<MeshData, ReadError> {
    match format {
        MeshFormat::Obj => parse_obj(bytes, origin),
        MeshFormat::Ply => parse_ply(bytes, origin),
    }
}

/// Reads an OBJ or PLY file (chosen by extension), the file read whole into one buffer. Only a regular
/// file (or a symlink to one) is read: see [`read_regular_file`].
pub fn read_mesh_file(path: &Path) -> Result<MeshData, ReadError> {
    let format = MeshFormat::of_path(path).ok_or_else(|| ReadError::Extension { path: path.display().to_string() })?;
    let bytes = read_regular_file(path)?;
    parse_mesh(&bytes, format, &path.display().to_string())
}

/// Reads a whole file that is a regular file (following symlinks). A FIFO, device, socket or directory
/// is refused without blocking: the file is opened non-blocking and checked with `fstat` on the open
/// handle (no race between the check and the read), so a link to `/dev/zero` or to a FIFO with no
/// writer is an error naming it, not an endless or blocked read. The read stops at the size `fstat`
/// gave plus one byte, so a file that grows meanwhile is not followed.
pub fn read_regular_file(path: &Path) -> Result<Vec<u8>, ReadError> {
    use std::io::Read;
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(libc::O_NONBLOCK);
    }
    let file = options.open(path).map_err(|e| ReadError::io(path, &e))?;
    let meta = file.metadata().map_err(|e| ReadError::io(path, &e))?;
    if !meta.is_file() {
        return Err(ReadError::Content {
            origin: path.display().to_string(),
            reason: "not a regular file (a FIFO, device, socket or directory); only regular files are frames".into(),
        });
    }
    let len = meta.len();
    let mut bytes = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
    file.take(len.saturating_add(1)).read_to_end(&mut bytes).map_err(|e| ReadError::io(path, &e))?;
    Ok(bytes)
}
