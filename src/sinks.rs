//! Sinks: where a chain's events go. [`JsonLines`] writes the documented JSON Lines log (to a file or
//! stdout) and resumes exactly (a file is cut back to the checkpoint's length, numbering continues);
//! [`MemorySink`] keeps the same lines in memory (tests, embedding); [`Inspect`] shows every event to a
//! closure on its way (the CLI's live view); [`Checkpointing`] joins a sink and a checkpoint store, saving
//! each checkpoint marker right after the events that precede it.
//!
//! This module owns event serialisation and log positions; it does not decide when checkpoints are taken
//! (the drivers in [`crate::pipeline`] do) nor where frames come from.

use std::convert::Infallible;
use std::fs;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crate::checkpoint::{Binding, Checkpoint, CheckpointError, CheckpointStore, LogPosition};
use crate::events::{Envelope, Event, SCHEMA_VERSION};
use crate::mesh::Topology;
use crate::pipeline::{Ending, Msg};

/// Why a sink cannot take an event.
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    /// The OS refused.
    #[error("{path}: cannot write the event log")]
    Io {
        /// File (or `stdout`).
        path: String,
        /// OS error.
        #[source]
        source: std::io::Error,
    },
    /// Saving a checkpoint failed.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
}

impl SinkError {
    /// Whether the reader went away (a closed pipe): a clean end for a command line tool.
    pub fn is_broken_pipe(&self) -> bool {
        matches!(self, SinkError::Io { source, .. } if source.kind() == std::io::ErrorKind::BrokenPipe)
    }
}

/// Takes events in stream order.
pub trait Sink {
    /// One event.
    fn event(&mut self, event: Event) -> Result<(), SinkError>;
    /// Where the log stands (next sequence number and bytes written).
    fn position(&self) -> LogPosition;
    /// Makes everything written so far durable enough for a checkpoint to point at it.
    fn flush(&mut self) -> Result<(), SinkError>;
    /// Continues a log at a checkpoint's position, dropping anything written after it.
    fn resume(&mut self, at: LogPosition) -> Result<(), SinkError>;
}

/// The JSON Lines envelope of one event: `{"v":1,"seq":n,"type":...}`.
pub fn json_line(seq: u64, event: Event) -> String {
    Envelope { v: SCHEMA_VERSION, seq, event }.to_json_line()
}

/// The JSON Lines event log, flushed after every event (a live reader sees each at once). A file is opened
/// on first use: created afresh by the first event, or continued by [`Sink::resume`].
pub struct JsonLines {
    out: Option<BufWriter<Box<dyn Write>>>,
    path: Option<PathBuf>,
    at: LogPosition,
}

impl std::fmt::Debug for JsonLines {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JsonLines").field("path", &self.path).field("at", &self.at).finish_non_exhaustive()
    }
}

impl JsonLines {
    /// A log at `path` (a new log replaces the file there; a resumed one continues it) or, without a path,
    /// on stdout.
    pub fn new(path: Option<&Path>) -> Self {
        Self { out: None, path: path.map(Path::to_path_buf), at: LogPosition::default() }
    }

    fn name(&self) -> String {
        self.path.as_ref().map_or_else(|| "stdout".into(), |p| p.display().to_string())
    }

    fn writer(&mut self) -> Result<&mut BufWriter<Box<dyn Write>>, SinkError> {
        if self.out.is_none() {
            let out: Box<dyn Write> = match &self.path {
                Some(p) => Box::new(fs::File::create(p).map_err(|source| io_error(Some(p), source))?),
                None => Box::new(std::io::stdout()),
            };
            self.out = Some(BufWriter::new(out));
        }
        Ok(self.out.as_mut().expect("just opened"))
    }
}

fn io_error(path: Option<&Path>, source: std::io::Error) -> SinkError {
    SinkError::Io { path: path.map_or_else(|| "stdout".into(), |p| p.display().to_string()), source }
}

impl Sink for JsonLines {
    fn event(&mut self, event: Event) -> Result<(), SinkError> {
        let line = json_line(self.at.next_seq, event);
        self.at.next_seq += 1;
        self.at.bytes += line.len() as u64 + 1;
        let name = self.name();
        let out = self.writer()?;
        writeln!(out, "{line}").and_then(|()| out.flush()).map_err(|source| SinkError::Io { path: name, source })
    }

    fn position(&self) -> LogPosition {
        self.at
    }

    fn flush(&mut self) -> Result<(), SinkError> {
        let name = self.name();
        self.writer()?.flush().map_err(|source| SinkError::Io { path: name, source })
    }

    /// A file is cut back to `at.bytes` and appended to; stdout cannot be cut back, so numbering simply
    /// continues from `at.next_seq`.
    fn resume(&mut self, at: LogPosition) -> Result<(), SinkError> {
        if let Some(p) = &self.path {
            let err = |source| io_error(Some(p), source);
            let mut f = fs::OpenOptions::new().create(true).truncate(false).write(true).open(p).map_err(err)?;
            f.set_len(at.bytes).map_err(err)?;
            f.seek(SeekFrom::End(0)).map_err(err)?;
            self.out = Some(BufWriter::new(Box::new(f)));
        }
        self.at = at;
        Ok(())
    }
}

/// The same JSON Lines in memory. Clones share the lines, so a test keeps one while a "killed" run drops
/// the other; lines written after the last checkpoint stay until a resumed run cuts them, as in a file.
#[derive(Debug, Clone, Default)]
pub struct MemorySink {
    lines: Arc<Mutex<Vec<String>>>,
}

impl MemorySink {
    /// An empty log.
    pub fn new() -> Self {
        Self::default()
    }

    /// The lines so far.
    pub fn lines(&self) -> Vec<String> {
        self.lines.lock().expect("sink lock").clone()
    }

    /// The events so far, parsed back from their lines.
    pub fn events(&self) -> Vec<Event> {
        self.lines()
            .iter()
            .map(|l| serde_json::from_str::<Envelope>(l).expect("the sink wrote this line").event)
            .collect()
    }
}

impl Sink for MemorySink {
    fn event(&mut self, event: Event) -> Result<(), SinkError> {
        let mut lines = self.lines.lock().expect("sink lock");
        let seq = lines.len() as u64;
        lines.push(json_line(seq, event));
        Ok(())
    }

    fn position(&self) -> LogPosition {
        let lines = self.lines.lock().expect("sink lock");
        LogPosition { next_seq: lines.len() as u64, bytes: lines.iter().map(|l| l.len() as u64 + 1).sum() }
    }

    fn flush(&mut self) -> Result<(), SinkError> {
        Ok(())
    }

    fn resume(&mut self, at: LogPosition) -> Result<(), SinkError> {
        self.lines.lock().expect("sink lock").truncate(at.next_seq as usize);
        Ok(())
    }
}

/// A sink that shows every event to `inspect` before passing on those it returns `true` for (a live view
/// sees every event; the log may keep fewer).
pub struct Inspect<S, F> {
    sink: S,
    inspect: F,
}

impl<S: Sink, F: FnMut(&Event) -> bool> Inspect<S, F> {
    /// `sink`, with `inspect` called on every event, deciding whether it goes on to `sink`.
    pub fn new(sink: S, inspect: F) -> Self {
        Self { sink, inspect }
    }
}

impl<S: Sink, F: FnMut(&Event) -> bool> Sink for Inspect<S, F> {
    fn event(&mut self, event: Event) -> Result<(), SinkError> {
        if (self.inspect)(&event) { self.sink.event(event) } else { Ok(()) }
    }
    fn position(&self) -> LogPosition {
        self.sink.position()
    }
    fn flush(&mut self) -> Result<(), SinkError> {
        self.sink.flush()
    }
    fn resume(&mut self, at: LogPosition) -> Result<(), SinkError> {
        self.sink.resume(at)
    }
}

/// A sink and a checkpoint store: events go to the sink; a checkpoint marker is saved, after flushing the
/// sink, with the log's position; the end of a finished stream is saved as such, so that a restart does
/// not run it twice. Without a store, markers are ignored.
pub struct Checkpointing<'a> {
    sink: &'a mut dyn Sink,
    store: Option<&'a mut dyn CheckpointStore>,
    binding: Binding,
    vertex_count: u64,
    faces: Vec<[u32; 3]>,
    /// How the stream ended, once it has.
    pub ended: Option<Ending>,
    /// Checkpoints saved.
    pub saved: u64,
}

impl<'a> Checkpointing<'a> {
    /// Checkpoints of a stream on `topology`, bound by `binding`.
    pub fn new(
        sink: &'a mut dyn Sink,
        store: Option<&'a mut dyn CheckpointStore>,
        binding: Binding,
        topology: &Topology,
    ) -> Self {
        Self {
            sink,
            store,
            binding,
            vertex_count: topology.vertex_count() as u64,
            faces: topology.faces().to_vec(),
            ended: None,
            saved: 0,
        }
    }

    fn save(
        &mut self,
        consumed: u64,
        resume_after: Option<u64>,
        finished: bool,
        stages: Vec<crate::pipeline::StageState>,
    ) -> Result<(), SinkError> {
        let Some(store) = self.store.as_deref_mut() else { return Ok(()) };
        let started = std::time::Instant::now();
        self.sink.flush()?;
        let cp = Checkpoint {
            binding: self.binding.clone(),
            vertex_count: self.vertex_count,
            faces: self.faces.clone(),
            log: self.sink.position(),
            consumed,
            resume_after,
            finished,
            stages,
        };
        store.save(&cp)?;
        self.saved += 1;
        tracing::debug!(
            seconds = started.elapsed().as_secs_f64(),
            stage_bytes = cp.stages.iter().map(|s| s.bytes.len()).sum::<usize>(),
            "checkpoint saved"
        );
        Ok(())
    }

    /// One output message of the chain.
    pub fn handle(&mut self, msg: Msg<Infallible>) -> Result<(), SinkError> {
        match msg {
            Msg::Data(never) => match never {},
            Msg::Event(e) => self.sink.event(e),
            Msg::Checkpoint(m) => self.save(m.consumed, m.resume_after, false, m.states),
            Msg::End(ending) => {
                self.ended = Some(ending);
                if ending == Ending::Finish {
                    self.save(0, None, true, Vec::new())?;
                }
                self.sink.flush()
            }
        }
    }
}
