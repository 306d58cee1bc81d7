//! Many live streams at once: which worker owns which stream, and the shape file of a state directory.
//!
//! Stream `i` (in the order given) is owned by worker `i % workers`; the owner runs that stream's whole
//! chain with its own sink, `seq` and checkpoint, so its log is the log of the stream run alone. A state
//! directory records the shape it was made with ([`SHAPE_FILE`]: processes, workers and every stream's
//! owner); resuming with another shape is refused ([`StreamShapeError::OtherShape`]) rather than moving
//! checkpoints between workers.
//!
//! This module owns the assignment and the shape file; it does not run streams (the live commands do, with
//! [`crate::runtime::live`] on [`super::live::run_streams`]).

use std::path::{Path, PathBuf};

/// The file beside the per-stream checkpoints that records the shape they were made with.
pub const SHAPE_FILE: &str = "cluster-shape.txt";

/// The first line of a shape file (its format).
const HEADER: &str = "strainmatch live cluster shape 1";

/// The worker that owns stream `index` among `workers`.
pub fn owner(index: usize, workers: usize) -> usize {
    index % workers.max(1)
}

/// Why a state directory cannot be used for these streams.
#[derive(Debug, thiserror::Error)]
pub enum StreamShapeError {
    /// The OS refused.
    #[error("{path}: cannot {action} the cluster shape file")]
    Io {
        /// File.
        path: String,
        /// `read` or `write`.
        action: &'static str,
        /// OS error.
        #[source]
        source: std::io::Error,
    },
    /// The checkpoints were made by another shape.
    #[error(
        "{path}: the checkpoints in this state directory were made by another cluster shape ({saved}); this run \
         is {now}. Resume with the same --workers and the same streams in the same order, or give --restart \
         to start every stream over"
    )]
    OtherShape {
        /// The shape file.
        path: String,
        /// The shape saved, in one line.
        saved: String,
        /// This run's shape, in one line.
        now: String,
    },
}

/// The shape of a many-stream run: processes, workers, and each stream's name with its owner.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StreamShape {
    /// Processes.
    pub processes: usize,
    /// Workers per process.
    pub workers: usize,
    /// Every stream's name with its owning worker, in the order given.
    pub streams: Vec<(String, usize)>,
}

impl StreamShape {
    /// The shape of `names` over `processes` × `workers` (stream `i` on worker [`owner`]`(i, total)`).
    pub fn new(names: &[String], processes: usize, workers: usize) -> Self {
        let total = processes * workers;
        let streams = names.iter().enumerate().map(|(i, n)| (n.clone(), owner(i, total))).collect();
        StreamShape { processes, workers, streams }
    }

    /// The shape file's text.
    pub fn to_text(&self) -> String {
        let mut out = format!("{HEADER}\nprocesses {}\nworkers {}\n", self.processes, self.workers);
        for (name, worker) in &self.streams {
            out.push_str(&format!("worker {worker} stream {name}\n"));
        }
        out
    }

    /// One line for messages.
    fn summary(text: &str) -> String {
        let mut lines = text.lines().skip(1);
        let head: Vec<&str> = lines.by_ref().take(2).collect();
        let streams: Vec<String> = lines
            .filter_map(|l| l.strip_prefix("worker "))
            .map(|l| l.replacen(" stream ", ": ", 1))
            .map(|l| format!("worker {l}"))
            .collect();
        format!("{}; {}", head.join(", "), streams.join(", "))
    }

    /// Checks `dir`'s shape file against this shape and writes it when missing (or when `restart`).
    pub fn check_or_write(&self, dir: &Path, restart: bool) -> Result<(), StreamShapeError> {
        let path: PathBuf = dir.join(SHAPE_FILE);
        let shown = path.display().to_string();
        let now = self.to_text();
        if !restart {
            match std::fs::read_to_string(&path) {
                Ok(saved) if saved == now => return Ok(()),
                Ok(saved) => {
                    return Err(StreamShapeError::OtherShape {
                        path: shown,
                        saved: Self::summary(&saved),
                        now: Self::summary(&now),
                    });
                }
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(source) => return Err(StreamShapeError::Io { path: shown, action: "read", source }),
            }
        }
        // Processes of one machine may share the directory: each writes the same text, whole, by a rename.
        let temporary = dir.join(format!(".{SHAPE_FILE}.{}", std::process::id()));
        std::fs::write(&temporary, now)
            .and_then(|()| std::fs::rename(&temporary, &path))
            .map_err(|source| StreamShapeError::Io { path: shown, action: "write", source })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_go_round_robin_and_the_shape_file_refuses_another_shape() {
        let names: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        let two = StreamShape::new(&names, 1, 2);
        assert_eq!(two.streams.iter().map(|s| s.1).collect::<Vec<_>>(), [0, 1, 0]);
        let dir = std::env::temp_dir().join(format!("sm-shape-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        two.check_or_write(&dir, false).unwrap();
        two.check_or_write(&dir, false).unwrap();
        let one = StreamShape::new(&names, 1, 1);
        let err = one.check_or_write(&dir, false).unwrap_err().to_string();
        assert!(err.contains("workers 2") && err.contains("workers 1") && err.contains("--restart"), "{err}");
        one.check_or_write(&dir, true).unwrap();
        one.check_or_write(&dir, false).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
