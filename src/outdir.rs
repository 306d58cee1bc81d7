//! Output directories of the commands that write a sequence (`synth motion`, `synth skin`, `synth
//! interpolate`): they are created when missing and refused when they already hold something, because
//! frames written there would mix with the files already present and a reader would take the mixture for
//! one sequence. With `--force` the recordings already there (frame files and point caches) are removed
//! first, so the directory then holds one sequence; other files are left alone. A directory that is a
//! symbolic link is refused either way. A point cache (`synth skin --format pc2`) is a recording of its own
//! among others, so [`prepare_files`] refuses only the files it would replace.
//!
//! It does not write frames (the CLI does, with [`crate::io`]).

use std::path::{Path, PathBuf};

/// Why an output directory cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OutDirError {
    /// The directory holds files and `--force` was not given.
    #[error(
        "{path}: the output directory is not empty ({count} entries, e.g. {example}); frames written there \
         would mix with what it holds. Choose a new or empty directory, or give --force to remove the \
         recordings in it first"
    )]
    NotEmpty {
        /// The directory.
        path: String,
        /// Entries in it.
        count: usize,
        /// One of them.
        example: String,
    },
    /// A file to be written exists and `--force` was not given.
    #[error("{path} already exists; give --force to replace it")]
    Exists {
        /// The file.
        path: String,
    },
    /// The path is a symbolic link or not a directory.
    #[error("{path}: {reason}")]
    Unusable {
        /// The path.
        path: String,
        /// Why.
        reason: String,
    },
}

fn unusable(path: &Path, reason: impl std::fmt::Display) -> OutDirError {
    OutDirError::Unusable { path: path.display().to_string(), reason: reason.to_string() }
}

/// Whether a file is a recording a reader would take: a numbered `.obj`/`.ply` frame or a `.pc2` cache.
fn is_recording(path: &Path) -> bool {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("pc2") => true,
        Some("obj" | "ply") => crate::io::sequence::frame_number(path).is_some(),
        _ => false,
    }
}

/// Creates `dir` if it is missing; `Ok(true)` if it was created, an error if it is a symbolic link or not a
/// directory.
fn ensure_dir(dir: &Path) -> Result<bool, OutDirError> {
    match std::fs::symlink_metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            std::fs::create_dir_all(dir).map_err(|e| unusable(dir, format!("cannot create it: {e}")))?;
            Ok(true)
        }
        Err(e) => Err(unusable(dir, e)),
        Ok(m) if m.file_type().is_symlink() => {
            Err(unusable(dir, "is a symbolic link; give the directory it points to, or a new one"))
        }
        Ok(m) if !m.is_dir() => Err(unusable(dir, "exists and is not a directory")),
        Ok(_) => Ok(false),
    }
}

/// Makes `dir` ready to receive the files `names` (a recording among others, such as a point cache and its
/// mesh): refuses any that exists unless `force`, which removes them. Returns the files removed.
pub fn prepare_files(dir: &Path, names: &[&str], force: bool) -> Result<Vec<PathBuf>, OutDirError> {
    ensure_dir(dir)?;
    let existing: Vec<PathBuf> =
        names.iter().map(|n| dir.join(n)).filter(|p| std::fs::symlink_metadata(p).is_ok()).collect();
    if let (Some(first), false) = (existing.first(), force) {
        return Err(OutDirError::Exists { path: first.display().to_string() });
    }
    for p in &existing {
        std::fs::remove_file(p).map_err(|e| unusable(p, format!("cannot remove it: {e}")))?;
    }
    Ok(existing)
}

/// Makes `dir` ready to receive a sequence; returns the recordings removed (with `force`).
pub fn prepare(dir: &Path, force: bool) -> Result<Vec<PathBuf>, OutDirError> {
    if ensure_dir(dir)? {
        return Ok(Vec::new());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| unusable(dir, format!("cannot list it: {e}")))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    if entries.is_empty() {
        return Ok(Vec::new());
    }
    if !force {
        let example = entries[0].file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        return Err(OutDirError::NotEmpty { path: dir.display().to_string(), count: entries.len(), example });
    }
    let mut removed = Vec::new();
    for p in entries.into_iter().filter(|p| is_recording(p)) {
        // remove_file on a symbolic link removes the link, never what it points to.
        std::fs::remove_file(&p).map_err(|e| unusable(&p, format!("cannot remove it: {e}")))?;
        removed.push(p);
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_non_empty_directory_is_refused_unless_forced() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("out");
        assert_eq!(prepare(&dir, false).unwrap(), Vec::<PathBuf>::new());
        assert!(dir.is_dir(), "created");
        assert!(prepare(&dir, false).is_ok(), "empty is fine");
        std::fs::write(dir.join("0000.obj"), "v 0 0 0\n").unwrap();
        std::fs::write(dir.join("notes.txt"), "mine").unwrap();
        let e = prepare(&dir, false).unwrap_err();
        assert!(matches!(e, OutDirError::NotEmpty { count: 2, .. }), "{e}");
        assert!(e.to_string().contains("--force"));
        let removed = prepare(&dir, true).unwrap();
        assert_eq!(removed, vec![dir.join("0000.obj")]);
        assert!(dir.join("notes.txt").exists(), "other files stay");
    }

    #[test]
    fn a_point_cache_joins_others_but_replaces_none_unless_forced() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("walk");
        assert!(prepare_files(&dir, &["a.pc2", "a.obj"], false).unwrap().is_empty());
        std::fs::write(dir.join("a.pc2"), "x").unwrap();
        assert!(prepare_files(&dir, &["b.pc2", "b.obj"], false).is_ok(), "another cache beside it");
        let e = prepare_files(&dir, &["a.pc2", "a.obj"], false).unwrap_err();
        assert!(matches!(e, OutDirError::Exists { .. }), "{e}");
        assert_eq!(prepare_files(&dir, &["a.pc2", "a.obj"], true).unwrap(), vec![dir.join("a.pc2")]);
    }

    #[cfg(unix)]
    #[test]
    fn a_symlinked_directory_is_refused() {
        let tmp = tempfile::tempdir().unwrap();
        std::fs::create_dir(tmp.path().join("real")).unwrap();
        std::os::unix::fs::symlink(tmp.path().join("real"), tmp.path().join("link")).unwrap();
        assert!(matches!(prepare(&tmp.path().join("link"), true), Err(OutDirError::Unusable { .. })));
    }
}
