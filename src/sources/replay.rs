//! Replay of a recording: a directory of frame files, a PC2 cache with its mesh, or a glTF animation
//! (evaluated at `index / input.fps` after its first key, see [`crate::gltf`]), read lazily (one frame
//! in memory at a time) and optionally paced at the recording's own rate (`--realtime`).
//!
//! Numbering is that of [`crate::io::sequence`] and matches [`super::watch::WatchSource`] on the same
//! files: positions in number order (a file that fails to read keeps its position and yields
//! [`SourceItem::Error`]), times `(number - first) / input.fps` (PC2: from the header), holes in the
//! numbering yield [`SourceItem::Gap`] before the next frame. Files in a `rejected/` subdirectory (left by
//! `watch`) keep their positions too, unless a file of the same number is back in the directory itself.
//! Only regular files (or symlinks to them) are read: anything else is an error naming it, never a
//! blocked or endless read. It does not check topology or resample.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::read_ahead::{self, ReadAhead};
use super::{Clock, FrameSource, MAX_GAP_LIST, SourceError, SourceItem};
use crate::config::InputSettings;
use crate::io::pc2::Pc2File;
use crate::io::sequence::{frame_time, list_frame_files, read_frame_file};
use crate::io::{MeshFormat, ReadError, read_mesh_file};
use crate::mesh::Frame;

enum Recording {
    Directory { files: Arc<Vec<(u64, PathBuf)>>, fps: f64, ahead: Option<ReadAhead<Result<Frame, ReadError>>> },
    Pc2 { file: Pc2File, faces: Arc<Vec<[u32; 3]>>, fps: f64, truncation_reported: bool },
    Gltf { character: Box<crate::gltf::Character>, frames: u64, fps: f64, origin: String },
}

/// Paces frames at their time stamps: frame time `t` is yielded at `start + (t - t0)` on the clock.
struct Pacing {
    clock: Box<dyn Clock>,
    origin: Option<(f64, f64)>,
}

/// A recording replayed as a [`FrameSource`].
pub struct ReplaySource {
    recording: Recording,
    /// Next stream position.
    position: u64,
    resume_after: Option<u64>,
    pacing: Option<Pacing>,
    pending: Option<SourceItem>,
}

impl std::fmt::Debug for ReplaySource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReplaySource").field("position", &self.position).finish_non_exhaustive()
    }
}

impl ReplaySource {
    /// Opens a directory of frame files, a `.pc2` file whose mesh is the `.obj` or `.ply` of the same
    /// stem beside it (else use [`ReplaySource::open_pc2`]), or a glTF file (`FILE.gltf#ANIMATION`, or the
    /// animation `input.animation` names, or the file's only one). `resume_after = Some(i)` skips positions `<= i`.
    pub fn open(path: &Path, input: &InputSettings, resume_after: Option<u64>) -> Result<Self, ReadError> {
        // `FILE.gltf#ANIMATION` names a file that exists without its `#ANIMATION` part.
        if std::fs::metadata(crate::gltf::split_animation(path).0).is_err() {
            return Err(ReadError::Content {
                origin: path.display().to_string(),
                reason: "no such file or directory (a recording is a directory of frame files, a .pc2 point \
                         cache or a .gltf/.glb file)"
                    .into(),
            });
        }
        if path.is_dir() {
            let mut files = list_frame_files(path)?;
            // A directory that `watch` followed keeps its rejected files in `rejected/`; they keep their
            // stream positions (and fail again), so that a replay numbers frames as the watch did.
            let rejected = path.join(super::watch::REJECTED_DIR);
            // Not through a symlink; a file in the directory itself wins over a rejected one of its number.
            if std::fs::symlink_metadata(&rejected).is_ok_and(|m| m.is_dir()) {
                let late =
                    |p: &Path| super::watch::read_note(p).is_some_and(|t| t.starts_with(super::watch::LATE_PREFIX));
                let present: std::collections::BTreeSet<u64> = files.iter().map(|(n, _)| *n).collect();
                files
                    .extend(list_frame_files(&rejected)?.into_iter().filter(|(n, p)| !present.contains(n) && !late(p)));
                crate::io::sequence::sort_checked(&mut files)?;
            }
            if files.is_empty() {
                return Err(ReadError::Content {
                    origin: path.display().to_string(),
                    reason: "no frame files: expected .obj or .ply files with a frame number in the name".into(),
                });
            }
            let directory = Recording::Directory { files: Arc::new(files), fps: input.fps, ahead: None };
            return Ok(Self::new(directory, resume_after));
        }
        if crate::gltf::is_gltf_path(path) {
            let animation = Some(input.animation.as_str()).filter(|a| !a.is_empty());
            let character = crate::gltf::Character::open(path, animation)?;
            let (frames, origin) = (character.frame_count(input.fps), character.origin());
            let character = Box::new(character);
            return Ok(Self::new(Recording::Gltf { character, frames, fps: input.fps, origin }, resume_after));
        }
        let is_pc2 = path.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("pc2"));
        if !is_pc2 {
            return Err(ReadError::Content {
                origin: path.display().to_string(),
                reason: "not a recording: a recording is a directory of frame files, a .pc2 point cache or a .gltf/.glb file".into(),
            });
        }
        let mesh = ["obj", "ply", "OBJ", "PLY"].iter().map(|e| path.with_extension(e)).find(|p| p.is_file());
        match mesh {
            Some(mesh) => Self::open_pc2(path, &mesh, input, resume_after),
            None => Err(ReadError::Content {
                origin: path.display().to_string(),
                reason: format!(
                    "a PC2 file carries no faces, and no .obj or .ply of the same name lies beside it; put the \
                     mesh the cache was made from there as {}",
                    path.with_extension("obj").display()
                ),
            }),
        }
    }

    /// Opens the point cache `pc2` with the faces of `mesh` (OBJ or PLY with the same vertex count).
    /// Every frame carries the mesh's faces (one shared list).
    pub fn open_pc2(
        pc2: &Path,
        mesh: &Path,
        input: &InputSettings,
        resume_after: Option<u64>,
    ) -> Result<Self, ReadError> {
        if MeshFormat::of_path(mesh).is_none() {
            return Err(ReadError::Extension { path: mesh.display().to_string() });
        }
        let mesh_data = read_mesh_file(mesh)?;
        let file = Pc2File::open(pc2)?;
        if file.header().points as usize != mesh_data.positions.len() {
            return Err(ReadError::Content {
                origin: pc2.display().to_string(),
                reason: format!(
                    "{} points per sample, but the mesh {} has {} vertices; use the mesh the cache was made from",
                    file.header().points,
                    mesh.display(),
                    mesh_data.positions.len()
                ),
            });
        }
        let faces = Arc::new(mesh_data.faces);
        Ok(Self::new(Recording::Pc2 { file, faces, fps: input.fps, truncation_reported: false }, resume_after))
    }

    fn new(recording: Recording, resume_after: Option<u64>) -> Self {
        let position = resume_after.map_or(0, |i| i.saturating_add(1));
        Self { recording, position, resume_after, pacing: None, pending: None }
    }

    /// Paces the replay: each frame is yielded once `clock` has advanced by its time since the first
    /// yielded frame (`--realtime`).
    pub fn with_pacing(mut self, clock: Box<dyn Clock>) -> Self {
        self.pacing = Some(Pacing { clock, origin: None });
        self
    }

    /// Number of stream positions (files or samples) in the recording.
    pub fn len(&self) -> u64 {
        match &self.recording {
            Recording::Directory { files, .. } => files.len() as u64,
            Recording::Pc2 { file, .. } => u64::from(file.header().samples),
            Recording::Gltf { frames, .. } => *frames,
        }
    }

    /// Whether the recording has no positions at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn pace(&mut self, frame: &Frame) {
        if let Some(p) = &mut self.pacing {
            let now = p.clock.now();
            let (start, t0) = *p.origin.get_or_insert((now, frame.time));
            p.clock.sleep(start + (frame.time - t0) - now);
        }
    }

    fn read_next(&mut self) -> Option<SourceItem> {
        let index = self.position;
        match &mut self.recording {
            Recording::Directory { files, fps, ahead } => {
                let i = usize::try_from(index).ok().filter(|&i| i < files.len())?;
                // Files are parsed ahead on a few threads (bounded, handed out in order).
                let threads = read_ahead::default_threads();
                if ahead.is_none() && threads > 1 {
                    let (list, fps) = (files.clone(), *fps);
                    *ahead = Some(ReadAhead::new(i, files.len(), threads, 2 * threads, move |k| {
                        let (number, path) = &list[k];
                        read_frame_file(path, k as u64, frame_time(*number, list[0].0, fps))
                    }));
                }
                let (number, path) = &files[i];
                // Holes are reported before the frame after them, unless resuming skipped past them.
                let gap = (i > 0 && files[i - 1].0 + 1 < *number).then(|| {
                    let after = files[i - 1].0;
                    SourceItem::Gap { after_number: after, missing: (after + 1..*number).take(MAX_GAP_LIST).collect() }
                });
                let read = match ahead {
                    Some(a) => a.take(i).expect("a job per file"),
                    None => read_frame_file(path, index, frame_time(*number, files[0].0, *fps)),
                };
                let item = match read {
                    Ok(frame) => SourceItem::Frame(frame),
                    Err(error) => SourceItem::Error(SourceError::Read { index, error }),
                };
                self.position += 1;
                match gap {
                    Some(gap) => {
                        self.pending = Some(item);
                        Some(gap)
                    }
                    None => Some(item),
                }
            }
            Recording::Pc2 { file, faces, fps, truncation_reported } => {
                let k = u32::try_from(index).ok().filter(|&k| k < file.header().samples)?;
                if k >= file.complete_samples() {
                    if *truncation_reported {
                        return None;
                    }
                    *truncation_reported = true;
                    self.position = u64::from(file.header().samples);
                    return Some(SourceItem::Error(SourceError::Read { index, error: file.truncation_error() }));
                }
                self.position += 1;
                Some(match file.frame(k) {
                    Ok(positions) => SourceItem::Frame(Frame {
                        index,
                        time: file.header().time(index, *fps),
                        positions,
                        faces: Some(faces.clone()),
                        origin: format!("{}#{k}", file.origin()),
                    }),
                    Err(error) => SourceItem::Error(SourceError::Read { index, error }),
                })
            }
            Recording::Gltf { character, frames, fps, origin } => {
                if index >= *frames {
                    return None;
                }
                self.position += 1;
                let time = index as f64 / *fps;
                let mut positions = Vec::new();
                character.positions_at(time, &mut positions);
                Some(SourceItem::Frame(Frame {
                    index,
                    time,
                    positions,
                    faces: Some(character.scene.faces().clone()),
                    origin: format!("{origin}@{index}"),
                }))
            }
        }
    }
}

impl FrameSource for ReplaySource {
    fn next_item(&mut self) -> Option<SourceItem> {
        let item = match self.pending.take() {
            Some(item) => item,
            None => self.read_next()?,
        };
        if let SourceItem::Frame(frame) = &item {
            self.pace(frame);
        }
        Some(item)
    }
}

impl ReplaySource {
    /// The `resume_after` the source was opened with.
    pub fn resume_after(&self) -> Option<u64> {
        self.resume_after
    }
}
