//! Sequences on disk: which files of a directory are frames and in what order
//! ([`list_frame_files`]), and how a frame file becomes a [`Frame`] ([`read_frame_file`]).
//!
//! Ordering rule: a frame file ends in `.obj` or `.ply` (any case) and its name carries an integer; frames
//! are ordered by the LAST integer of the file stem (`0001.obj`, `mesh.12.obj`, `frame_7.ply` are 1, 12
//! and 7). Files without an integer (a reference mesh `horse-gallop.obj`, `README.md`) and hidden files
//! are not frames. Numbering: the stream position is the index in this order; the time stamp is
//! `(number - first number) / input.fps`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::{MeshFormat, ReadError, read_mesh_file};
use crate::mesh::Frame;

/// The last run of ASCII digits in `stem`, if any (`None` also when it does not fit a `u64`).
pub fn last_integer(stem: &str) -> Option<u64> {
    let bytes = stem.as_bytes();
    let end = bytes.iter().rposition(u8::is_ascii_digit)? + 1;
    let start = bytes[..end].iter().rposition(|b| !b.is_ascii_digit()).map_or(0, |i| i + 1);
    stem[start..end].parse().ok()
}

/// The frame number of `path` if it names a frame file (mesh extension, not hidden, an integer in the stem).
pub fn frame_number(path: &Path) -> Option<u64> {
    MeshFormat::of_path(path)?;
    let name = path.file_name()?.to_str()?;
    if name.starts_with('.') {
        return None;
    }
    last_integer(path.file_stem()?.to_str()?)
}

/// The frame files of `dir`, ordered by number. Two files with the same number are an error naming both.
pub fn list_frame_files(dir: &Path) -> Result<Vec<(u64, PathBuf)>, ReadError> {
    let entries = std::fs::read_dir(dir).map_err(|e| ReadError::io(dir, &e))?;
    let mut files = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| ReadError::io(dir, &e))?;
        let path = entry.path();
        if let Some(n) = frame_number(&path)
            && entry.file_type().is_ok_and(|t| t.is_file() || t.is_symlink())
        {
            files.push((n, path));
        }
    }
    sort_checked(&mut files)?;
    Ok(files)
}

/// Time stamp of frame file `number` in a directory sequence that starts at `first`.
pub fn frame_time(number: u64, first: u64, fps: f64) -> f64 {
    number.saturating_sub(first) as f64 / fps
}

/// Reads one frame file into a [`Frame`] at stream position `index` and time `time`. The frame carries
/// the file's faces (`None` if the file has none) and its path as origin.
pub fn read_frame_file(path: &Path, index: u64, time: f64) -> Result<Frame, ReadError> {
    let mesh = read_mesh_file(path)?;
    Ok(Frame {
        index,
        time,
        positions: mesh.positions,
        faces: if mesh.faces.is_empty() { None } else { Some(Arc::new(mesh.faces)) },
        origin: path.display().to_string(),
    })
}

/// Sorts numbered files by number, then name (so that the error is deterministic), and fails on the
/// first number carried by two files.
pub(crate) fn sort_checked(files: &mut [(u64, PathBuf)]) -> Result<(), ReadError> {
    files.sort();
    match files.windows(2).find(|w| w[0].0 == w[1].0) {
        Some(w) => Err(ReadError::DuplicateNumber {
            number: w[0].0,
            first: w[0].1.display().to_string(),
            second: w[1].1.display().to_string(),
        }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn last_integer_of_names() {
        assert_eq!(last_integer("0001"), Some(1));
        assert_eq!(last_integer("mesh.12"), Some(12));
        assert_eq!(last_integer("frame_7"), Some(7));
        assert_eq!(last_integer("take2_frame_0030"), Some(30));
        assert_eq!(last_integer("horse-gallop"), None);
        assert_eq!(last_integer("99999999999999999999999"), None);
        assert_eq!(frame_number(Path::new("d/frame_7.PLY")), Some(7));
        assert_eq!(frame_number(Path::new("d/7.obj.tmp")), None);
        assert_eq!(frame_number(Path::new("d/.7.obj")), None);
    }
}
