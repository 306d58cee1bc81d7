//! Following a directory that another program fills with frame files (`strainmatch watch DIR`).
//!
//! **Completeness rule.** A file is taken when it is complete:
//! - where the platform reports close-after-write (Linux inotify), a file seen being written is complete
//!   at its close-after-write event, or when it is renamed into the directory, and never before, however
//!   long the writer pauses;
//! - a file that no close event will come for (present at start, created by a hard link or a symlink,
//!   or every file where the platform sends no such events, or after the event queue overflowed) falls
//!   back to its size: complete once unchanged for an interval that starts at `watch.settle` seconds and
//!   doubles each time the size changed since the last look (up to 64 times `settle`);
//! - a change of metadata only (chmod, utime: `shutil.copy` sets both after the close) does not make a
//!   complete file incomplete again; a new write does;
//! - on shutdown (SIGTERM, SIGINT) every complete file that is in order is still yielded, then every file
//!   left (still being written, or waiting behind a missing number) is reported by name as a
//!   [`SourceError::Incomplete`] and left in place for the next run.
//!
//! Files already present at start are processed first, in number order. Frames are yielded in number
//! order: a file whose predecessors are missing is held until they arrive or `watch.gap_timeout` passes,
//! then a [`SourceItem::Gap`] is yielded and the stream goes on. A file that fails to parse is retried
//! `watch.retries` times (waiting `settle` between attempts), then quarantined in `DIR/rejected/` with
//! `NAME.error.txt` giving the reason, and yields [`SourceItem::Error`]. Symlinked frame files are read
//! like regular ones (as [`super::replay::ReplaySource`] does); anything that is not a regular file once
//! resolved (a FIFO, a device) fails to read with an error naming it.
//!
//! **Quarantine.** Nothing is followed through a symlink and nothing is overwritten: `rejected/` is
//! opened with `O_NOFOLLOW | O_DIRECTORY` (a symlink or a non-directory there is refused, the file stays
//! where it is and the error says it could not be moved), the file is hard-linked into it with `linkat`
//! (which never replaces an entry) and then unlinked, and the note is created with
//! `O_CREAT | O_EXCL | O_NOFOLLOW` relative to the opened directory. When a name is taken, `NAME.1`,
//! `NAME.2`, ... are used (those carry no frame number, so they keep no stream position).
//!
//! Numbering equals [`super::replay::ReplaySource`]'s on the same files: the stream position counts files
//! in number order (rejected ones included), the time is `(number - first) / input.fps`. To keep positions
//! stable across a restart, the files in `rejected/` are counted again at start (a file rejected for
//! arriving late is not: it never had a position); a file in the directory itself with the same number
//! as a rejected one replaces it (the new file is read, the stale reason is not reported). Timeouts use
//! the injected [`Clock`]; the watcher never deletes or rewrites frame files. It does not check topology
//! or resample.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crossbeam_channel::{Receiver, TrySendError};
use notify::event::{AccessKind, AccessMode, EventKind, ModifyKind, RenameMode};
use notify::{RecommendedWatcher, RecursiveMode, Watcher};

use super::{Clock, FrameSource, MAX_GAP_LIST, SourceError, SourceItem, SystemClock};
use crate::config::{InputSettings, WatchSettings};
use crate::io::ReadError;
use crate::io::sequence::{frame_number, frame_time, read_frame_file};

/// Name of the directory (inside the watched one) where rejected files go.
pub const REJECTED_DIR: &str = "rejected";
/// First word of the `.error.txt` of a file rejected for arriving after its gap was reported.
pub(crate) const LATE_PREFIX: &str = "late:";
/// Bound of the notify event queue; when it overflows the directory is listed again instead.
const EVENT_QUEUE: usize = 4096;
/// The settle interval doubles up to this many times `watch.settle` while a file keeps growing.
const MAX_SETTLE_FACTOR: f64 = 64.0;
/// Most `NAME.N` names tried in `rejected/` before giving up on moving a file.
const MAX_QUARANTINE_NAMES: u32 = 1000;

#[derive(Debug)]
enum State {
    /// Being written (or not yet known to be complete). With `awaits_close`, only a close-after-write
    /// or a rename completes it; otherwise its size must stay unchanged for `interval` seconds.
    Growing { size: Option<u64>, stable_since: f64, interval: f64, awaits_close: bool },
    /// Complete; may be parsed from `not_before` on.
    Complete { not_before: f64 },
    /// Already in `rejected/` (found at start): yields its stored reason.
    Rejected { reason: String },
}

#[derive(Debug)]
struct Pending {
    path: PathBuf,
    state: State,
    attempts: u32,
}

/// A watched directory as a [`FrameSource`].
pub struct WatchSource {
    dir: PathBuf,
    fps: f64,
    settings: WatchSettings,
    shutdown: Arc<AtomicBool>,
    clock: Box<dyn Clock>,
    /// Kept alive for its events; `None` when the platform gives none (polling by listing).
    _watcher: Option<RecommendedWatcher>,
    events: Receiver<notify::Result<notify::Event>>,
    overflowed: Arc<AtomicBool>,
    pending: BTreeMap<u64, Pending>,
    ready: VecDeque<SourceItem>,
    /// Next stream position.
    position: u64,
    resume_after: Option<u64>,
    /// Next expected frame number (`None` until the stream's first number is known).
    expect: Option<u64>,
    /// Number of the stream's first file (the time origin).
    first: Option<u64>,
    /// Numbers reported missing: a file that shows up with one of them is late.
    reported_missing: BTreeSet<u64>,
    gap_since: Option<f64>,
    first_arrival: Option<f64>,
    last_listing: f64,
    poll: f64,
    /// Whether the platform reports close-after-write (then a file seen written waits for its close).
    closes_reported: bool,
    /// Whether the files left at shutdown have been reported.
    reported_left: bool,
}

/// What a file-system event says about a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Change {
    /// Created (or seen by listing): nothing known about its writer.
    Created,
    /// Its data changed.
    Written,
    /// Closed after writing, or renamed into the directory: complete.
    Closed,
    /// Anything else (metadata, unknown): only makes an unknown file known.
    Other,
}

impl std::fmt::Debug for WatchSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WatchSource")
            .field("dir", &self.dir)
            .field("position", &self.position)
            .field("expect", &self.expect)
            .finish_non_exhaustive()
    }
}

impl WatchSource {
    /// Starts watching `dir` with the system clock. `shutdown` ends the stream once set (after everything
    /// already complete and in order has been yielded); `resume_after = Some(i)` skips positions `<= i`.
    pub fn start(
        dir: &Path,
        input: &InputSettings,
        settings: &WatchSettings,
        shutdown: Arc<AtomicBool>,
        resume_after: Option<u64>,
    ) -> Result<Self, SourceError> {
        Self::start_with_clock(dir, input, settings, shutdown, resume_after, Box::new(SystemClock::new()))
    }

    /// As [`WatchSource::start`], with an injected clock for settle, retry and gap timeouts.
    pub fn start_with_clock(
        dir: &Path,
        input: &InputSettings,
        settings: &WatchSettings,
        shutdown: Arc<AtomicBool>,
        resume_after: Option<u64>,
        clock: Box<dyn Clock>,
    ) -> Result<Self, SourceError> {
        if !dir.is_dir() {
            return Err(SourceError::Source {
                path: dir.display().to_string(),
                reason: "not a directory; `watch` follows a directory that receives frame files".into(),
            });
        }
        let (tx, events) = crossbeam_channel::bounded(EVENT_QUEUE);
        let overflowed = Arc::new(AtomicBool::new(false));
        let flag = overflowed.clone();
        // Watch before listing, so that no file slips between the two.
        let watcher = notify::recommended_watcher(move |res: notify::Result<notify::Event>| {
            if let Err(TrySendError::Full(_)) = tx.try_send(res) {
                flag.store(true, Ordering::Relaxed);
            }
        })
        .and_then(|mut w| w.watch(dir, RecursiveMode::NonRecursive).map(|()| w));
        let watcher = match watcher {
            Ok(w) => Some(w),
            Err(e) => {
                tracing::warn!("watch {}: no file events ({e}); falling back to listing the directory", dir.display());
                None
            }
        };
        let now = clock.now();
        let closes_reported = watcher.is_some() && cfg!(any(target_os = "linux", target_os = "android"));
        let mut source = WatchSource {
            closes_reported,
            reported_left: false,
            dir: dir.to_path_buf(),
            fps: input.fps,
            settings: settings.clone(),
            shutdown,
            poll: (settings.settle / 5.0).clamp(0.002, 0.05),
            clock,
            _watcher: watcher,
            events,
            overflowed,
            pending: BTreeMap::new(),
            ready: VecDeque::new(),
            position: 0,
            resume_after,
            expect: None,
            first: None,
            reported_missing: BTreeSet::new(),
            gap_since: None,
            first_arrival: None,
            last_listing: now,
        };
        source.list_rejected();
        source.list_directory(true);
        if let Some((&n, _)) = source.pending.first_key_value() {
            source.expect = Some(n);
            source.first = Some(n);
        }
        Ok(source)
    }

    fn rejected_dir(&self) -> PathBuf {
        self.dir.join(REJECTED_DIR)
    }

    /// Files rejected by an earlier run keep their positions (a `rejected` that is a symlink is not read).
    fn list_rejected(&mut self) {
        let dir = self.rejected_dir();
        if !std::fs::symlink_metadata(&dir).is_ok_and(|m| m.is_dir()) {
            return;
        }
        let Ok(entries) = std::fs::read_dir(dir) else { return };
        for entry in entries.flatten() {
            let path = entry.path();
            let Some(n) = frame_number(&path) else { continue };
            let reason = read_note(&path).unwrap_or_else(|| "rejected by an earlier run".into());
            if reason.starts_with(LATE_PREFIX) {
                continue;
            }
            let reason = reason.trim().to_string();
            self.pending.insert(n, Pending { path, state: State::Rejected { reason }, attempts: 0 });
        }
    }

    /// Adds frame files of the directory not yet known. At start, files older than `settle` are complete.
    fn list_directory(&mut self, at_start: bool) {
        let Ok(entries) = std::fs::read_dir(&self.dir) else { return };
        let now = self.clock.now();
        for entry in entries.flatten() {
            let path = entry.path();
            // Symlinked frames count as replay counts them; what they point to is checked on reading.
            if !entry.file_type().is_ok_and(|t| t.is_file() || t.is_symlink()) {
                continue;
            }
            let Some(n) = frame_number(&path) else { continue };
            let stale = self.pending.get(&n).is_some_and(|p| matches!(p.state, State::Rejected { .. }));
            if (self.pending.contains_key(&n) && !stale)
                || self.expect.is_some_and(|e| n < e && !self.reported_missing.contains(&n))
            {
                continue;
            }
            let settled = at_start
                && std::fs::metadata(&path)
                    .ok()
                    .and_then(|m| m.modified().ok())
                    .and_then(|t| t.elapsed().ok())
                    .is_some_and(|age| age.as_secs_f64() >= self.settings.settle);
            let state = if settled { State::Complete { not_before: now } } else { self.growing(now, false) };
            if stale {
                tracing::info!("watch: {} replaces the file of the same number in rejected/", path.display());
            }
            self.note_arrival(now);
            self.pending.insert(n, Pending { path, state, attempts: 0 });
        }
        self.last_listing = now;
    }

    fn growing(&self, now: f64, written: bool) -> State {
        State::Growing {
            size: None,
            stable_since: now,
            interval: self.settings.settle,
            awaits_close: written && self.closes_reported,
        }
    }

    fn note_arrival(&mut self, now: f64) {
        self.first_arrival.get_or_insert(now);
    }

    /// Records what a file-system event says about `path` (see the completeness rule in the module doc).
    fn touch(&mut self, path: &Path, change: Change) {
        if path.parent() != Some(self.dir.as_path()) {
            return;
        }
        let Some(n) = frame_number(path) else { return };
        let now = self.clock.now();
        let initial = match change {
            Change::Closed => State::Complete { not_before: now },
            Change::Written => self.growing(now, true),
            Change::Created | Change::Other => self.growing(now, false),
        };
        match self.pending.get(&n) {
            Some(p) if matches!(p.state, State::Rejected { .. }) => {
                // A stale file of an earlier run in rejected/ must not hide a new one.
                tracing::info!("watch: {} replaces the file of the same number in rejected/", path.display());
                self.pending.insert(n, Pending { path: path.to_path_buf(), state: initial, attempts: 0 });
            }
            Some(p) if p.path == path => {
                let state = match (change, &p.state) {
                    // A close completes; a new write or a re-creation makes it incomplete again.
                    (Change::Closed, State::Complete { .. }) | (Change::Other, _) => return,
                    _ => initial,
                };
                if let Some(p) = self.pending.get_mut(&n) {
                    p.state = state;
                }
            }
            Some(p) => tracing::warn!(
                "watch: {} carries frame number {n} like {}; ignoring it (rename one of them)",
                path.display(),
                p.path.display()
            ),
            None => {
                self.note_arrival(now);
                self.pending.insert(n, Pending { path: path.to_path_buf(), state: initial, attempts: 0 });
            }
        }
    }

    fn forget(&mut self, path: &Path) {
        if let Some(n) = frame_number(path)
            && self.pending.get(&n).is_some_and(|p| p.path == path && !matches!(p.state, State::Rejected { .. }))
        {
            self.pending.remove(&n);
        }
    }

    fn drain_events(&mut self) {
        let mut relist = self.overflowed.swap(false, Ordering::Relaxed);
        while let Ok(res) = self.events.try_recv() {
            let event = match res {
                Ok(event) => event,
                Err(e) => {
                    tracing::warn!("watch {}: {e}; listing the directory again", self.dir.display());
                    relist = true;
                    continue;
                }
            };
            relist |= event.need_rescan();
            match event.kind {
                EventKind::Access(AccessKind::Close(AccessMode::Write))
                | EventKind::Modify(ModifyKind::Name(RenameMode::To)) => {
                    for p in &event.paths {
                        self.touch(p, Change::Closed);
                    }
                }
                EventKind::Modify(ModifyKind::Name(RenameMode::Both)) => {
                    if let [from, to, ..] = event.paths.as_slice() {
                        self.forget(from);
                        self.touch(to, Change::Closed);
                    }
                }
                EventKind::Modify(ModifyKind::Name(RenameMode::From)) | EventKind::Remove(_) => {
                    for p in &event.paths {
                        self.forget(p);
                    }
                }
                EventKind::Create(_) | EventKind::Modify(ModifyKind::Data(_)) => {
                    let change =
                        if matches!(event.kind, EventKind::Create(_)) { Change::Created } else { Change::Written };
                    for p in &event.paths {
                        if p.is_dir() {
                            self.forget(p);
                        } else {
                            self.touch(p, change);
                        }
                    }
                }
                // Metadata (chmod, utime) and anything unknown: a complete file stays complete.
                EventKind::Modify(_) | EventKind::Any | EventKind::Other => {
                    for p in &event.paths {
                        if std::fs::symlink_metadata(p).is_ok() && !p.is_dir() {
                            self.touch(p, Change::Other);
                        } else {
                            self.forget(p);
                        }
                    }
                }
                EventKind::Access(_) => {}
            }
        }
        if relist {
            // Close events may have been lost with the overflow: fall back to sizes for every open file.
            for p in self.pending.values_mut() {
                if let State::Growing { awaits_close, .. } = &mut p.state {
                    *awaits_close = false;
                }
            }
        }
        let now = self.clock.now();
        if relist || (self._watcher.is_none() && now - self.last_listing >= self.settings.settle.max(self.poll)) {
            self.list_directory(false);
        }
    }

    /// The size-stability fallback: a growing file that awaits no close event and whose size did not
    /// change for its interval is complete; each change seen doubles the interval.
    fn check_sizes(&mut self) {
        let now = self.clock.now();
        let max_interval = self.settings.settle * MAX_SETTLE_FACTOR;
        let mut vanished = Vec::new();
        for (&n, p) in self.pending.iter_mut() {
            if let State::Growing { size, stable_since, interval, awaits_close: false } = &mut p.state {
                match std::fs::metadata(&p.path) {
                    Ok(m) if *size == Some(m.len()) => {
                        if now - *stable_since >= *interval {
                            p.state = State::Complete { not_before: now };
                        }
                    }
                    Ok(m) => {
                        if size.is_some() {
                            *interval = (*interval * 2.0).min(max_interval);
                        }
                        *size = Some(m.len());
                        *stable_since = now;
                    }
                    Err(_) => vanished.push(n),
                }
            }
        }
        for n in vanished {
            self.pending.remove(&n);
        }
    }

    fn skipping(&self) -> bool {
        self.resume_after.is_some_and(|r| self.position <= r)
    }

    fn take_position(&mut self, number: u64) -> u64 {
        let index = self.position;
        self.position += 1;
        self.expect = Some(number + 1);
        self.gap_since = None;
        index
    }

    /// Quarantines `path` in `rejected/` with a note holding `reason` (see the module doc); returns the
    /// new path, or `None` (with a warning) if it could not be moved safely.
    fn reject(&self, path: &Path, reason: &str) -> Option<String> {
        match quarantine(&self.rejected_dir(), path, reason) {
            Ok(target) => Some(target.display().to_string()),
            Err(e) => {
                tracing::warn!("watch: cannot move {} to {}: {e}", path.display(), self.rejected_dir().display());
                None
            }
        }
    }

    /// At shutdown, after everything complete and in order was yielded: the files left, by name.
    fn report_left(&mut self) {
        let expect = self.expect;
        for (&n, p) in &self.pending {
            let reason = match &p.state {
                State::Rejected { .. } => continue,
                State::Growing { awaits_close: true, .. } => {
                    "still open for writing at shutdown (no close-after-write yet)".to_string()
                }
                State::Growing { .. } => "still changing size at shutdown".to_string(),
                State::Complete { .. } => match expect {
                    Some(e) if e < n => format!("complete, but waiting for missing frame number {e} at shutdown"),
                    Some(_) => "complete, but not read before shutdown".to_string(),
                    None => "complete, but waiting watch.gap_timeout for lower frame numbers at shutdown".to_string(),
                },
            };
            self.ready.push_back(SourceItem::Error(SourceError::Incomplete {
                path: p.path.display().to_string(),
                reason: format!("{reason}; not taken, left in place for the next run"),
            }));
        }
    }

    /// Makes progress with what is known; returns whether anything happened.
    fn step(&mut self, allow_timeouts: bool) -> bool {
        let now = self.clock.now();
        // Late and already-processed files first; a late file still being written blocks nothing.
        if let Some(expect) = self.expect {
            let below: Vec<u64> = self.pending.range(..expect).map(|(&n, _)| n).collect();
            for n in below {
                if !self.reported_missing.contains(&n) {
                    if let Some(p) = self.pending.remove(&n) {
                        tracing::warn!(
                            "watch: {} carries frame number {n}, which this stream has already passed; ignored",
                            p.path.display()
                        );
                    }
                    continue;
                }
                if !self.pending.get(&n).is_some_and(|p| matches!(p.state, State::Complete { .. })) {
                    continue;
                }
                let Some(p) = self.pending.remove(&n) else { continue };
                self.reported_missing.remove(&n);
                let reason = format!("{LATE_PREFIX} frame number {n} arrived after its gap was reported");
                let moved_to = self.reject(&p.path, &reason);
                let path = p.path.display().to_string();
                self.ready.push_back(SourceItem::Error(SourceError::Late { path, number: n, moved_to }));
                return true;
            }
        }
        let expect = match self.expect {
            Some(e) => e,
            None => {
                // Empty directory at start: begin at 0 or 1 at once, else wait a gap timeout for smaller ones.
                let Some((&n, p)) = self.pending.first_key_value() else { return false };
                let waited = self.first_arrival.is_some_and(|t| now - t >= self.settings.gap_timeout);
                if !(n <= 1 || (allow_timeouts && waited)) || !matches!(p.state, State::Complete { .. }) {
                    return false;
                }
                self.first = Some(n);
                self.expect = Some(n);
                n
            }
        };
        let skipping = self.skipping();
        let Some(p) = self.pending.get_mut(&expect) else {
            // A gap: wait for it to fill, unless resuming past it (it was reported before).
            let Some((&next, _)) = self.pending.range(expect..).next() else {
                self.gap_since = None;
                return false;
            };
            let since = *self.gap_since.get_or_insert(now);
            if !(skipping || allow_timeouts && now - since >= self.settings.gap_timeout) {
                return false;
            }
            let missing: Vec<u64> = (expect..next).take(MAX_GAP_LIST).collect();
            self.reported_missing.extend(missing.iter().copied());
            if !skipping {
                self.ready.push_back(SourceItem::Gap { after_number: expect.saturating_sub(1), missing });
            }
            self.expect = Some(next);
            self.gap_since = None;
            return true;
        };
        self.gap_since = None;
        if skipping {
            self.pending.remove(&expect);
            self.take_position(expect);
            return true;
        }
        match &p.state {
            State::Growing { .. } => false,
            State::Complete { not_before } if now < *not_before => false,
            State::Rejected { reason } => {
                let error = ReadError::Content { origin: p.path.display().to_string(), reason: reason.clone() };
                let moved_to = Some(p.path.display().to_string());
                self.pending.remove(&expect);
                let index = self.take_position(expect);
                self.ready.push_back(SourceItem::Error(SourceError::Rejected { index, error, attempts: 0, moved_to }));
                true
            }
            State::Complete { .. } => {
                let first = self.first.unwrap_or(expect);
                let time = frame_time(expect, first, self.fps);
                match read_frame_file(&p.path, self.position, time) {
                    Ok(frame) => {
                        self.pending.remove(&expect);
                        self.take_position(expect);
                        self.ready.push_back(SourceItem::Frame(frame));
                    }
                    Err(error) => {
                        p.attempts += 1;
                        if p.attempts < self.settings.retries.max(1) {
                            tracing::debug!("watch: attempt {} failed: {error}", p.attempts);
                            p.state = State::Growing {
                                size: None,
                                stable_since: now,
                                interval: self.settings.settle,
                                awaits_close: false,
                            };
                            return false;
                        }
                        let attempts = p.attempts;
                        let path = p.path.clone();
                        self.pending.remove(&expect);
                        let moved_to = self.reject(&path, &error.to_string());
                        let index = self.take_position(expect);
                        self.ready.push_back(SourceItem::Error(SourceError::Rejected {
                            index,
                            error,
                            attempts,
                            moved_to,
                        }));
                    }
                }
                true
            }
        }
    }
}

impl FrameSource for WatchSource {
    fn next_item(&mut self) -> Option<SourceItem> {
        loop {
            if let Some(item) = self.ready.pop_front() {
                return Some(item);
            }
            let stopping = self.shutdown.load(Ordering::SeqCst);
            self.drain_events();
            self.check_sizes();
            if self.step(!stopping) {
                continue;
            }
            if stopping {
                // Nothing more is complete and in order: name what is left, once.
                if !self.reported_left {
                    self.reported_left = true;
                    self.report_left();
                    continue;
                }
                return None;
            }
            self.clock.sleep(self.poll);
        }
    }
}

/// The note of a rejected file (`NAME.error.txt`), read only if it is a regular file.
pub(crate) fn read_note(path: &Path) -> Option<String> {
    let mut note = path.as_os_str().to_owned();
    note.push(".error.txt");
    let note = PathBuf::from(note);
    if !std::fs::symlink_metadata(&note).is_ok_and(|m| m.is_file()) {
        return None;
    }
    let bytes = crate::io::read_regular_file(&note).ok()?;
    Some(String::from_utf8_lossy(&bytes).trim().to_string())
}

/// Moves `path` into `rejected` (created if missing) under its own name or the first free `NAME.N`,
/// with `NAME.error.txt` holding `reason`; never follows a symlink, never replaces an entry.
#[cfg(unix)]
fn quarantine(rejected: &Path, path: &Path, reason: &str) -> std::io::Result<PathBuf> {
    use std::ffi::CString;
    use std::io::Write;
    use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
    use std::os::unix::ffi::OsStrExt;

    let cstr = |p: &[u8]| CString::new(p).map_err(|_| std::io::Error::other("a path with a NUL byte"));
    match std::fs::create_dir(rejected) {
        Err(e) if e.kind() != std::io::ErrorKind::AlreadyExists => return Err(e),
        _ => {}
    }
    let dir_c = cstr(rejected.as_os_str().as_bytes())?;
    // SAFETY: a valid NUL-terminated path; the descriptor is owned below.
    let fd =
        unsafe { libc::open(dir_c.as_ptr(), libc::O_RDONLY | libc::O_DIRECTORY | libc::O_NOFOLLOW | libc::O_CLOEXEC) };
    if fd < 0 {
        let e = std::io::Error::last_os_error();
        return Err(std::io::Error::new(e.kind(), format!("{e} (rejected/ must be a real directory, not a symlink)")));
    }
    // SAFETY: `fd` is a fresh descriptor nobody else owns.
    let dir = unsafe { OwnedFd::from_raw_fd(fd) };
    let name = path.file_name().ok_or_else(|| std::io::Error::other("no file name"))?.as_bytes().to_vec();
    let src = cstr(path.as_os_str().as_bytes())?;
    for k in 0..MAX_QUARANTINE_NAMES {
        let mut candidate = name.clone();
        if k > 0 {
            candidate.extend_from_slice(format!(".{k}").as_bytes());
        }
        let cand_c = cstr(&candidate)?;
        // linkat (flags 0) links `path` itself, even a symlink, and fails if the name exists.
        // SAFETY: valid descriptors and NUL-terminated names.
        if unsafe { libc::linkat(libc::AT_FDCWD, src.as_ptr(), dir.as_raw_fd(), cand_c.as_ptr(), 0) } != 0 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() == Some(libc::EEXIST) {
                continue;
            }
            return Err(e);
        }
        let mut note = candidate.clone();
        note.extend_from_slice(b".error.txt");
        let note_c = cstr(&note)?;
        let flags = libc::O_WRONLY | libc::O_CREAT | libc::O_EXCL | libc::O_NOFOLLOW | libc::O_CLOEXEC;
        // SAFETY: as above; mode is a plain permission set.
        let nfd = unsafe { libc::openat(dir.as_raw_fd(), note_c.as_ptr(), flags, 0o644 as libc::c_uint) };
        if nfd < 0 {
            let e = std::io::Error::last_os_error();
            // SAFETY: removes the link made above, by name, relative to the same directory.
            unsafe { libc::unlinkat(dir.as_raw_fd(), cand_c.as_ptr(), 0) };
            if e.raw_os_error() == Some(libc::EEXIST) {
                continue;
            }
            return Err(e);
        }
        // SAFETY: `nfd` is a fresh descriptor nobody else owns.
        let mut file = unsafe { std::fs::File::from_raw_fd(nfd) };
        file.write_all(format!("{reason}\n").as_bytes())?;
        std::fs::remove_file(path)?;
        return Ok(rejected.join(std::ffi::OsStr::from_bytes(&candidate)));
    }
    Err(std::io::Error::other(format!("{MAX_QUARANTINE_NAMES} names taken")))
}

/// Non-Unix fallback: exclusive creation for the note, and no move over an existing name.
#[cfg(not(unix))]
fn quarantine(rejected: &Path, path: &Path, reason: &str) -> std::io::Result<PathBuf> {
    use std::io::Write;
    if std::fs::symlink_metadata(rejected).is_ok_and(|m| !m.is_dir()) {
        return Err(std::io::Error::other("rejected/ is not a directory"));
    }
    std::fs::create_dir_all(rejected)?;
    let name = path.file_name().ok_or_else(|| std::io::Error::other("no file name"))?.to_string_lossy().into_owned();
    for k in 0..MAX_QUARANTINE_NAMES {
        let candidate = if k == 0 { name.clone() } else { format!("{name}.{k}") };
        let target = rejected.join(&candidate);
        if std::fs::symlink_metadata(&target).is_ok() {
            continue;
        }
        let Ok(mut note) = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(rejected.join(format!("{candidate}.error.txt")))
        else {
            continue;
        };
        note.write_all(format!("{reason}\n").as_bytes())?;
        std::fs::rename(path, &target)?;
        return Ok(target);
    }
    Err(std::io::Error::other(format!("{MAX_QUARANTINE_NAMES} names taken")))
}
