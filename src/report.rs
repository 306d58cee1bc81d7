//! What a run tells the person who started it besides its events: every rejected frame as a warning line,
//! the count at the end, which sequences a batch command refused, skipped or truncated, and the exit code.
//!
//! The policy (README, "Errors and exit codes"): exit [`EXIT_OK`] only when nothing was skipped;
//! [`EXIT_SKIPPED`] when the run finished but frames (or, with `--keep-going`, sequences) were skipped;
//! [`EXIT_STOPPED`] when `input.on_error = "stop"` ended a stream at a bad frame (everything before it was
//! still written); [`EXIT_FAILED`] when the command could not do its job. Batch commands refuse a sequence
//! with frame errors unless `--keep-going` ([`check_batch`]).
//!
//! Pure: it counts events and formats lines; the CLI decides where they go. It owns neither the events
//! (see [`crate::events`]) nor the live view ([`crate::live_view`]).

use std::path::PathBuf;

use crate::batch::{BatchError, SequenceRun};
use crate::config::OnError;
use crate::events::Event;

/// Exit code: everything was read and used.
pub const EXIT_OK: i32 = 0;
/// Exit code: the command failed (bad argument value, unreadable file, refused batch, ...).
pub const EXIT_FAILED: i32 = 1;
/// Exit code: the command line itself is wrong (clap's usage errors).
pub const EXIT_USAGE: i32 = 2;
/// Exit code: the run finished, but frames were skipped (`input.on_error = "skip"`, frame files that never
/// arrived) or, with `--keep-going`, sequences were skipped or truncated.
pub const EXIT_SKIPPED: i32 = 3;
/// Exit code: `input.on_error = "stop"` ended a stream at a bad frame; what came before was written.
pub const EXIT_STOPPED: i32 = 4;

/// The exit codes with what they mean, for `--help` and the man page.
pub const EXIT_CODES_HELP: &str = "Exit codes: 0 everything was used; 1 the command failed; 2 usage error; \
     3 finished, but frames (or, with --keep-going, sequences) were skipped; 4 input.on_error = \"stop\" \
     ended a stream at a bad frame (what came before was written).";

/// How a command ended, short of failing.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Outcome {
    /// Frames rejected (each was a `frame_error` event and a warning).
    pub frames_skipped: u64,
    /// Frame files that never arrived (`gap` events).
    pub frames_missing: u64,
    /// A stream ended at a bad frame (`input.on_error = "stop"`).
    pub stopped: bool,
    /// Sequences left out with `--keep-going` (name or path, and why).
    pub sequences_skipped: Vec<String>,
    /// Sequences used although frames of theirs were rejected (`--keep-going`).
    pub sequences_truncated: Vec<String>,
}

impl Outcome {
    /// Nothing skipped.
    pub fn clean() -> Self {
        Self::default()
    }

    /// The process exit code for this outcome (see the module doc).
    pub fn exit_code(&self) -> i32 {
        if self.stopped {
            EXIT_STOPPED
        } else if self.frames_skipped > 0
            || self.frames_missing > 0
            || !self.sequences_skipped.is_empty()
            || !self.sequences_truncated.is_empty()
        {
            EXIT_SKIPPED
        } else {
            EXIT_OK
        }
    }

    /// The closing lines for stderr: the counts and what they mean; empty when nothing was skipped.
    pub fn closing_lines(&self) -> Vec<String> {
        let mut out = Vec::new();
        for s in &self.sequences_skipped {
            out.push(format!("warning: skipped sequence {s}"));
        }
        for s in &self.sequences_truncated {
            out.push(format!("warning: truncated sequence {s}, used without them"));
        }
        let plural = |n: u64| if n == 1 { "" } else { "s" };
        if self.stopped {
            out.push(format!(
                "error: input.on_error = \"stop\": the stream stopped at a bad frame ({} frame{} rejected); \
                 everything before it was written (exit code {EXIT_STOPPED})",
                self.frames_skipped,
                plural(self.frames_skipped)
            ));
        } else if self.exit_code() == EXIT_SKIPPED {
            let mut parts = Vec::new();
            if self.frames_skipped > 0 {
                parts.push(format!("{} frame{} skipped", self.frames_skipped, plural(self.frames_skipped)));
            }
            if self.frames_missing > 0 {
                parts.push(format!("{} frame file{} never arrived", self.frames_missing, plural(self.frames_missing)));
            }
            if !self.sequences_skipped.is_empty() {
                parts.push(format!("{} sequence(s) skipped", self.sequences_skipped.len()));
            }
            if !self.sequences_truncated.is_empty() {
                parts.push(format!("{} sequence(s) truncated", self.sequences_truncated.len()));
            }
            out.push(format!("warning: {} (exit code {EXIT_SKIPPED})", parts.join(", ")));
        }
        out
    }
}

/// The warning line for one event, if it is a problem a person must see: a rejected frame (its file, line
/// and message) or frame files that never arrived.
pub fn warning_for(event: &Event) -> Option<String> {
    match event {
        Event::FrameError { origin, message } => Some(if message.contains(origin.as_str()) {
            format!("warning: skipped {message}")
        } else {
            format!("warning: skipped {origin}: {message}")
        }),
        Event::Gap { after_number, missing } => Some(format!(
            "warning: {} frame file(s) after number {after_number} never arrived: {}",
            missing.len(),
            list_numbers(missing)
        )),
        _ => None,
    }
}

fn list_numbers(n: &[u64]) -> String {
    let shown: Vec<String> = n.iter().take(8).map(u64::to_string).collect();
    if n.len() > 8 { format!("{}, ...", shown.join(", ")) } else { shown.join(", ") }
}

/// Counts the problems in a stream of events, for the closing line and the exit code.
#[derive(Debug, Clone)]
pub struct FrameTally {
    on_error: OnError,
    outcome: Outcome,
}

impl FrameTally {
    /// A tally for a stream read with `on_error`.
    pub fn new(on_error: OnError) -> Self {
        Self { on_error, outcome: Outcome::default() }
    }

    /// Counts `event`; returns its warning line if it is a problem ([`warning_for`]).
    pub fn observe(&mut self, event: &Event) -> Option<String> {
        match event {
            Event::FrameError { .. } => {
                self.outcome.frames_skipped += 1;
                if self.on_error == OnError::Stop {
                    self.outcome.stopped = true;
                }
            }
            Event::Gap { missing, .. } => self.outcome.frames_missing += missing.len() as u64,
            _ => {}
        }
        warning_for(event)
    }

    /// What was counted.
    pub fn outcome(&self) -> Outcome {
        self.outcome.clone()
    }
}

/// A sequence a batch command could not use as it is.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceProblem {
    /// The reference's name.
    pub name: String,
    /// The recording.
    pub path: PathBuf,
    /// What is wrong.
    pub what: ProblemKind,
}

/// What is wrong with a sequence.
#[derive(Debug, Clone, PartialEq)]
pub enum ProblemKind {
    /// It could not be read at all.
    Unreadable(String),
    /// Frames of it were rejected: how many, and the first message.
    FrameErrors {
        /// Rejected frames.
        count: usize,
        /// The first rejection's message.
        first: String,
    },
}

/// `name (path)`, or the path alone when the name is the path.
fn label(name: &str, path: &std::path::Path) -> String {
    let p = path.display().to_string();
    if p == name || p.trim_end_matches('/') == name { p } else { format!("{name} ({p})") }
}

impl std::fmt::Display for SequenceProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let who = label(&self.name, &self.path);
        match &self.what {
            ProblemKind::Unreadable(why) => write!(f, "{who}: cannot be read: {why}"),
            ProblemKind::FrameErrors { count, first } => {
                write!(f, "{who}: {count} frame(s) rejected, the first: {first}")
            }
        }
    }
}

/// A batch command refused its sequences.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BatchRefusal {
    /// Some sequences have problems and `--keep-going` was not given.
    #[error(
        "{} of {total} sequences cannot be used as they are (give --keep-going to skip unreadable ones and \
         use the others without their rejected frames):\n  {}",
        problems.len(),
        problems.iter().map(|p| p.to_string()).collect::<Vec<_>>().join("\n  ")
    )]
    Problems {
        /// Every problem.
        problems: Vec<SequenceProblem>,
        /// Sequences given.
        total: usize,
    },
    /// With `--keep-going`, nothing was left to work on.
    #[error("none of the {0} sequences could be read")]
    NothingLeft(usize),
    /// The sequences cannot be given unique names.
    #[error(transparent)]
    Names(#[from] crate::names::NameError),
}

/// The frame errors of a segmented sequence, as `(origin, message)`.
pub fn frame_errors(run: &SequenceRun) -> Vec<(&str, &str)> {
    run.events
        .iter()
        .filter_map(|e| match e {
            Event::FrameError { origin, message } => Some((origin.as_str(), message.as_str())),
            _ => None,
        })
        .collect()
}

/// A batch command's sequences after its policy: with problems and without `keep_going`, a refusal that
/// lists every problem; with `keep_going`, the readable sequences (those with rejected frames included,
/// truncated) and an [`Outcome`] that names what was skipped or truncated. `results` are in the order of
/// `names` and `paths`.
pub fn check_batch(
    names: &[String],
    paths: &[PathBuf],
    results: Vec<Result<SequenceRun, BatchError>>,
    keep_going: bool,
) -> Result<(Vec<SequenceRun>, Outcome), BatchRefusal> {
    let total = results.len();
    let mut problems = Vec::new();
    let mut runs = Vec::new();
    let mut outcome = Outcome::default();
    for ((result, name), path) in results.into_iter().zip(names).zip(paths) {
        match result {
            Ok(run) => {
                let errors = frame_errors(&run);
                if let Some((_, first)) = errors.first() {
                    problems.push(SequenceProblem {
                        name: name.clone(),
                        path: path.clone(),
                        what: ProblemKind::FrameErrors { count: errors.len(), first: first.to_string() },
                    });
                    outcome.frames_skipped += errors.len() as u64;
                    outcome.sequences_truncated.push(format!(
                        "{}: {} frame(s) rejected",
                        label(name, path),
                        errors.len()
                    ));
                }
                runs.push(run);
            }
            Err(e) => {
                outcome.sequences_skipped.push(format!("{}: {e}", label(name, path)));
                problems.push(SequenceProblem {
                    name: name.clone(),
                    path: path.clone(),
                    what: ProblemKind::Unreadable(e.to_string()),
                });
            }
        }
    }
    if !problems.is_empty() && !keep_going {
        return Err(BatchRefusal::Problems { problems, total });
    }
    if runs.is_empty() {
        return Err(BatchRefusal::NothingLeft(total));
    }
    Ok((runs, outcome))
}

/// A text table with `|` between columns, every column as wide as its widest cell (numbers right-aligned,
/// text left-aligned, column by column), so that it reads as a table in a terminal and still splits on `|`.
pub fn pipe_table(header: &[&str], rows: &[Vec<String>]) -> String {
    let width = |s: &str| s.chars().count();
    let columns = header.len().max(rows.iter().map(Vec::len).max().unwrap_or(0));
    let mut widths = vec![0; columns];
    for (i, h) in header.iter().enumerate() {
        widths[i] = width(h);
    }
    for row in rows {
        for (i, cell) in row.iter().enumerate() {
            widths[i] = widths[i].max(width(cell));
        }
    }
    let is_number = |s: &str| s.trim_end_matches('%').parse::<f64>().is_ok() || s == "-";
    // A column of numbers is right-aligned, its header too.
    let numeric: Vec<bool> =
        (0..columns).map(|i| !rows.is_empty() && rows.iter().all(|r| r.get(i).is_none_or(|c| is_number(c)))).collect();
    let line = |cells: &mut dyn Iterator<Item = &str>| -> String {
        let padded: Vec<String> = cells
            .enumerate()
            .map(|(i, c)| {
                let pad = " ".repeat(widths[i] - width(c));
                if numeric[i] { format!("{pad}{c}") } else { format!("{c}{pad}") }
            })
            .collect();
        padded.join(" | ").trim_end().to_string() + "\n"
    };
    let mut out = line(&mut header.iter().copied());
    for row in rows {
        out += &line(&mut row.iter().map(String::as_str));
    }
    out
}

/// A batch command's first step: names the recordings (`NAME=PATH` or unique defaults, see
/// [`crate::names`]), segments them (`progress(done, total)` after each), passes every frame warning to
/// `warn`, and applies [`check_batch`]. The runs carry their reference names.
pub fn segment_named(
    args: &[String],
    config: &crate::config::Config,
    keep_going: bool,
    progress: &(dyn Fn(usize, usize) + Sync),
    warn: &mut dyn FnMut(String),
) -> Result<(Vec<SequenceRun>, Outcome), BatchRefusal> {
    let named = crate::names::resolve(args)?;
    let paths: Vec<PathBuf> = named.iter().map(|n| n.path.clone()).collect();
    let names: Vec<String> = named.into_iter().map(|n| n.name).collect();
    let mut results = crate::batch::segment_each(&paths, config, progress);
    for (run, name) in results.iter_mut().zip(&names) {
        if let Ok(run) = run {
            run.name = name.clone();
            for e in &run.events {
                if let (Event::FrameError { .. }, Some(w)) = (e, warning_for(e)) {
                    warn(w);
                }
            }
        }
    }
    check_batch(&names, &paths, results, keep_going)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pipe_tables_are_aligned() {
        let t = pipe_table(
            &["class", "mAP"],
            &[vec!["walk".into(), "0.5".into()], vec!["dash-long".into(), "10.25".into()]],
        );
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines, ["class     |   mAP", "walk      |   0.5", "dash-long | 10.25"]);
        let bars: Vec<usize> = lines.iter().map(|l| l.find('|').unwrap()).collect();
        assert!(bars.windows(2).all(|w| w[0] == w[1]));
    }

    fn frame_error(origin: &str) -> Event {
        Event::FrameError { origin: origin.into(), message: format!("{origin}:3: vertex x is not a number") }
    }

    #[test]
    fn exit_codes_follow_the_policy() {
        assert_eq!(Outcome::clean().exit_code(), EXIT_OK);
        assert!(Outcome::clean().closing_lines().is_empty());
        let mut skip = FrameTally::new(OnError::Skip);
        let w = skip.observe(&frame_error("a/0003.obj")).expect("a warning");
        assert_eq!(w, "warning: skipped a/0003.obj:3: vertex x is not a number");
        assert_eq!(skip.outcome().exit_code(), EXIT_SKIPPED);
        assert!(skip.outcome().closing_lines()[0].contains("1 frame skipped"));
        let mut stop = FrameTally::new(OnError::Stop);
        stop.observe(&frame_error("a/0003.obj"));
        assert_eq!(stop.outcome().exit_code(), EXIT_STOPPED);
        assert!(stop.outcome().closing_lines()[0].contains("stopped"));
        let mut gap = FrameTally::new(OnError::Skip);
        let w = gap.observe(&Event::Gap { after_number: 4, missing: vec![5, 6] }).unwrap();
        assert!(w.contains("5, 6"), "{w}");
        assert_eq!(gap.outcome().frames_missing, 2);
        assert_eq!(gap.outcome().exit_code(), EXIT_SKIPPED);
        assert_eq!(
            FrameTally::new(OnError::Skip).observe(&Event::SegmentMerged { into: 1, from: vec![2], frame: 3 }),
            None
        );
    }

    #[test]
    fn a_message_without_its_origin_gets_it() {
        let e = Event::FrameError { origin: "key frame 7".into(), message: "no label".into() };
        assert_eq!(warning_for(&e).unwrap(), "warning: skipped key frame 7: no label");
    }
}
