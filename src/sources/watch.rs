//! Following a directory that another program fills with frame files (`strainmatch watch DIR`).
//!
//! A file is taken when it is complete: a close-after-write or a rename-into-the-directory event from
//! `notify`, or, where the file system gives no such events, its size unchanged for `watch.settle`
//! seconds. Files already present at start are processed first, in number order. Frames are yielded in
//! number order: a file whose predecessors are missing is held until they arrive or `watch.gap_timeout`
//! passes, then a [`SourceItem::Gap`] is yielded and the stream goes on. A file that fails to parse is
//! retried `watch.retries` times (waiting `settle` between attempts), then moved to `DIR/rejected/` with
//! `NAME.error.txt` giving the reason, and yields [`SourceItem::Error`].
//!
//! Numbering equals [`super::replay::ReplaySource`]'s on the same files: the stream position counts files
//! in number order (rejected ones included), the time is `(number - first) / input.fps`. To keep positions
//! stable across a restart, the files in `rejected/` are counted again at start (a file rejected for
//! arriving late is not: it never had a position). Timeouts use the injected [`Clock`]; the watcher never
//! deletes or rewrites frame files. It does not check topology or resample.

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

#[derive(Debug)]
enum State {
    /// Being written (or not yet known to be complete).
    Growing { size: Option<u64>, stable_since: f64 },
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
        let mut source = WatchSource {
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

    /// Files rejected by an earlier run keep their positions.
    fn list_rejected(&mut self) {
        let Ok(entries) = std::fs::read_dir(self.rejected_dir()) else { return };
        for entry in entries.flatten() {
            let path = entry.path();
            let Some(n) = frame_number(&path) else { continue };
            let mut note = path.clone().into_os_string();
            note.push(".error.txt");
            let reason = std::fs::read_to_string(&note).unwrap_or_else(|_| "rejected by an earlier run".into());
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
            if !entry.file_type().is_ok_and(|t| t.is_file()) {
                continue;
            }
            let Some(n) = frame_number(&path) else { continue };
            if self.pending.contains_key(&n)
                || self.expect.is_some_and(|e| n < e && !self.reported_missing.contains(&n))
            {
                continue;
            }
            let settled = at_start
                && entry
                    .metadata()
                    .ok()
                    .and_then(|m| m.modified().ok())
                    .and_then(|t| t.elapsed().ok())
                    .is_some_and(|age| age.as_secs_f64() >= self.settings.settle);
            let state = if settled {
                State::Complete { not_before: now }
            } else {
                State::Growing { size: None, stable_since: now }
            };
            self.note_arrival(now);
            self.pending.insert(n, Pending { path, state, attempts: 0 });
        }
        self.last_listing = now;
    }

    fn note_arrival(&mut self, now: f64) {
        self.first_arrival.get_or_insert(now);
    }

    /// Records what a file-system event says about `path`: `complete` for close-after-write and
    /// rename-in, otherwise (created, written) it is growing.
    fn touch(&mut self, path: &Path, complete: bool) {
        if path.parent() != Some(self.dir.as_path()) {
            return;
        }
        let Some(n) = frame_number(path) else { return };
        let now = self.clock.now();
        let state = if complete {
            State::Complete { not_before: now }
        } else {
            State::Growing { size: None, stable_since: now }
        };
        match self.pending.get_mut(&n) {
            Some(p) if p.path == path => {
                if !matches!(p.state, State::Rejected { .. }) {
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
                self.pending.insert(n, Pending { path: path.to_path_buf(), state, attempts: 0 });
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
                EventKind::Access(AccessKind::Close(AccessMode::Write)) => {
                    for p in &event.paths {
                        self.touch(p, true);
                    }
                }
                EventKind::Modify(ModifyKind::Name(RenameMode::To)) => {
                    for p in &event.paths {
                        self.touch(p, true);
                    }
                }
                EventKind::Modify(ModifyKind::Name(RenameMode::Both)) => {
                    if let [from, to, ..] = event.paths.as_slice() {
                        self.forget(from);
                        self.touch(to, true);
                    }
                }
                EventKind::Modify(ModifyKind::Name(RenameMode::From)) | EventKind::Remove(_) => {
                    for p in &event.paths {
                        self.forget(p);
                    }
                }
                EventKind::Create(_) | EventKind::Modify(_) | EventKind::Any | EventKind::Other => {
                    for p in &event.paths {
                        if p.is_file() {
                            self.touch(p, false);
                        } else {
                            self.forget(p);
                        }
                    }
                }
                EventKind::Access(_) => {}
            }
        }
        let now = self.clock.now();
        if relist || (self._watcher.is_none() && now - self.last_listing >= self.settings.settle.max(self.poll)) {
            self.list_directory(false);
        }
    }

    /// The size-stability fallback: a growing file whose size did not change for `settle` is complete.
    fn check_sizes(&mut self) {
        let now = self.clock.now();
        let settle = self.settings.settle;
        let mut vanished = Vec::new();
        for (&n, p) in self.pending.iter_mut() {
            if let State::Growing { size, stable_since } = &mut p.state {
                match std::fs::metadata(&p.path) {
                    Ok(m) if *size == Some(m.len()) => {
                        if now - *stable_since >= settle {
                            p.state = State::Complete { not_before: now };
                        }
                    }
                    Ok(m) => {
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

    /// Moves `path` to `rejected/` with `NAME.error.txt` holding `reason`; returns the new path.
    fn reject(&self, path: &Path, reason: &str) -> Option<String> {
        let dir = self.rejected_dir();
        let name = path.file_name()?;
        let target = dir.join(name);
        let mut note = target.clone().into_os_string();
        note.push(".error.txt");
        let result = std::fs::create_dir_all(&dir)
            .and_then(|()| std::fs::write(&note, format!("{reason}\n")))
            .and_then(|()| std::fs::rename(path, &target));
        match result {
            Ok(()) => Some(target.display().to_string()),
            Err(e) => {
                tracing::warn!("watch: cannot move {} to {}: {e}", path.display(), dir.display());
                None
            }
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
                    self.pending.remove(&n);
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
                            p.state = State::Growing { size: None, stable_since: now };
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
                // Nothing more is complete and in order.
                return self.ready.pop_front();
            }
            self.clock.sleep(self.poll);
        }
    }
}
