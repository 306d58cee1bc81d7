//! The live view a person watches on a terminal while `watch`, `replay` or the demo runs: one line per
//! change of the best reference (time, frame, best reference, similarity and the runner-up), a status
//! line redrawn while waiting (frames seen, open segments, time of the last frame, the best reference
//! now), and the frame warnings of [`crate::report`].
//!
//! [`LiveView`] is a pure function of the events it is shown; [`Console`] draws it on a writer (redrawing
//! the status line in place with a carriage return, at most ten times a second) and keeps the warnings
//! apart from it. [`view_target`] decides where the view goes. JSON events are not written here.

use std::collections::BTreeSet;
use std::io::Write;
use std::time::{Duration, Instant};

use crate::demo::class_of;
use crate::events::{Event, MatchEntry};
use crate::report::{FrameTally, Outcome};

/// The live view's state: what it has been shown so far.
#[derive(Debug, Clone, Default)]
pub struct LiveView {
    every_match: bool,
    current: Option<String>,
    best: Option<(String, f64)>,
    frames: u64,
    last_frame: Option<(u64, f64)>,
    key_frames: u64,
    open: BTreeSet<u64>,
}

impl LiveView {
    /// A view with one line per change of the best reference; with `every_match`, one line per match
    /// (the demo's view), a change marked with ▶.
    pub fn new(every_match: bool) -> Self {
        Self { every_match, ..Self::default() }
    }

    /// Shows the view one event; returns the lines to print for good (none for most events).
    pub fn push(&mut self, event: &Event) -> Vec<String> {
        match event {
            Event::Frame { frame, time, .. } => {
                self.frames += 1;
                self.last_frame = Some((*frame, *time));
            }
            Event::SegmentStarted { segment, .. } => {
                self.open.insert(*segment);
            }
            Event::SegmentMerged { from, .. } => {
                for f in from {
                    self.open.remove(f);
                }
            }
            Event::SegmentEnded { segment, .. } => {
                self.open.remove(segment);
            }
            Event::KeyFrame(_) => self.key_frames += 1,
            Event::Match { frame, time, best, .. } => return self.on_match(*frame, *time, best),
            Event::Summary { frames, key_frames, errors, .. } => {
                return vec![format!("done: {frames} frames, {key_frames} key frames, {errors} frame errors")];
            }
            _ => {}
        }
        Vec::new()
    }

    fn on_match(&mut self, frame: u64, time: f64, best: &[MatchEntry]) -> Vec<String> {
        let Some(top) = best.first() else { return Vec::new() };
        self.best = Some((top.reference.clone(), top.rho));
        let changed = self.current.as_deref() != Some(top.reference.as_str());
        let class_changed = self.current.as_deref().map(class_of) != Some(class_of(&top.reference));
        let mut out = Vec::new();
        if changed || self.every_match {
            let runner_up = match best.get(1) {
                Some(b) => format!("runner-up {} {:.0}%", b.reference, 100.0 * b.rho),
                None => "no runner-up".to_string(),
            };
            let marker = if class_changed { "▶" } else { " " };
            out.push(format!(
                "{marker} t={time:7.2}s frame {frame:>6}  {:<28} ρ {:>5.1}%  δ {:>7.3}   {runner_up}",
                top.reference,
                100.0 * top.rho,
                top.delta,
            ));
            if class_changed && let Some(old) = &self.current {
                out.push(format!("  (switched from {old})"));
            }
        }
        self.current = Some(top.reference.clone());
        out
    }

    /// The status line: frames seen, open segments, the time of the last frame, key frames, the best
    /// reference now.
    pub fn status(&self) -> String {
        let last = match self.last_frame {
            Some((f, t)) => format!("last frame {f} at t={t:.2}s"),
            None => "waiting for the first frame".to_string(),
        };
        let best = match &self.best {
            Some((name, rho)) => format!("best {name} {:.0}%", 100.0 * rho),
            None => "no match yet".to_string(),
        };
        format!(
            "… {} frames, {} open segments, {last}, {} key frames, {best}",
            self.frames,
            self.open.len(),
            self.key_frames
        )
    }
}

/// Where the live view goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewTarget {
    /// Standard output (the events go to a file).
    Stdout,
    /// Standard error (the events take stdout, or stdout is not a terminal).
    Stderr,
}

/// Where the live view goes, if anywhere: on by default when stdout or stderr is a terminal, off with
/// `quiet`; never on stdout while the JSON events go there.
pub fn view_target(quiet: bool, events_on_stdout: bool, stdout_tty: bool, stderr_tty: bool) -> Option<ViewTarget> {
    if quiet {
        None
    } else if stdout_tty && !events_on_stdout {
        Some(ViewTarget::Stdout)
    } else if stderr_tty {
        Some(ViewTarget::Stderr)
    } else {
        None
    }
}

/// Draws the view and the warnings: view lines and the status line on the view's writer, warnings on
/// stderr (through the view's writer when that is stderr, so that they do not cut the status line).
pub struct Console {
    view: Option<(LiveView, Box<dyn Write>, ViewTarget)>,
    warnings: Box<dyn Write>,
    tally: FrameTally,
    status_shown: bool,
    status: bool,
    last_status: Option<Instant>,
}

impl std::fmt::Debug for Console {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Console").field("tally", &self.tally).finish_non_exhaustive()
    }
}

const STATUS_EVERY: Duration = Duration::from_millis(100);

impl Console {
    /// A console: the view (if any) on `target`, with a status line when `status` (terminals only);
    /// warnings counted by `tally` and written to stderr.
    pub fn new(view: Option<(LiveView, ViewTarget)>, status: bool, tally: FrameTally) -> Self {
        let view = view.map(|(v, t)| {
            let w: Box<dyn Write> = match t {
                ViewTarget::Stdout => Box::new(std::io::stdout()),
                ViewTarget::Stderr => Box::new(std::io::stderr()),
            };
            (v, w, t)
        });
        Self::with_writers(view, Box::new(std::io::stderr()), status, tally)
    }

    /// As [`Console::new`], with the writers given (tests).
    pub fn with_writers(
        view: Option<(LiveView, Box<dyn Write>, ViewTarget)>,
        warnings: Box<dyn Write>,
        status: bool,
        tally: FrameTally,
    ) -> Self {
        Self { view, warnings, tally, status_shown: false, status, last_status: None }
    }

    fn clear_status(&mut self) {
        if self.status_shown
            && let Some((_, w, _)) = &mut self.view
        {
            let _ = write!(w, "\r\x1b[2K");
            self.status_shown = false;
        }
    }

    /// Shows one event: its warning (always), its view lines and the status line (with a view).
    /// Terminal write errors are ignored: the view must never stop the run.
    pub fn event(&mut self, event: &Event) {
        if let Some(warning) = self.tally.observe(event) {
            self.clear_status();
            let on_view = self.view.as_ref().is_some_and(|(_, _, t)| *t == ViewTarget::Stderr);
            match &mut self.view {
                Some((_, w, _)) if on_view => {
                    let _ = writeln!(w, "{warning}");
                }
                _ => {
                    let _ = writeln!(self.warnings, "{warning}");
                }
            }
        }
        let Some((view, _, _)) = &mut self.view else { return };
        let lines = view.push(event);
        if !lines.is_empty() {
            self.clear_status();
            if let Some((_, w, _)) = &mut self.view {
                for l in &lines {
                    let _ = writeln!(w, "{l}");
                }
                let _ = w.flush();
            }
        }
        let summary = matches!(event, Event::Summary { .. });
        if self.status && !summary {
            let due = self.last_status.is_none_or(|t| t.elapsed() >= STATUS_EVERY) || !lines.is_empty();
            if due && let Some((view, w, _)) = &mut self.view {
                let _ = write!(w, "\r\x1b[2K{}", view.status());
                let _ = w.flush();
                self.status_shown = true;
                self.last_status = Some(Instant::now());
            }
        }
    }

    /// Clears the status line and returns what the run counted.
    pub fn finish(mut self) -> Outcome {
        self.clear_status();
        if let Some((_, w, _)) = &mut self.view {
            let _ = w.flush();
        }
        let _ = self.warnings.flush();
        self.tally.outcome()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::OnError;

    fn matched(frame: u64, best: &[(&str, f64)]) -> Event {
        Event::Match {
            frame,
            time: frame as f64 / 30.0,
            window: 3,
            best: best
                .iter()
                .map(|&(r, rho)| MatchEntry {
                    reference: r.into(),
                    delta: 10.0 * rho,
                    rho,
                    live_frames: Some([0, frame]),
                    reference_frames: Some([0, 5]),
                })
                .collect(),
            metric: None,
        }
    }

    #[test]
    fn one_line_per_change_of_best_reference() {
        let mut v = LiveView::new(false);
        let a = v.push(&matched(10, &[("bend/a", 0.8), ("twist/a", 0.3)]));
        assert_eq!(a.len(), 1);
        assert!(a[0].starts_with('▶') && a[0].contains("bend/a") && a[0].contains("runner-up twist/a 30%"), "{a:?}");
        assert!(v.push(&matched(20, &[("bend/a", 0.9), ("twist/a", 0.3)])).is_empty(), "no change, no line");
        let c = v.push(&matched(30, &[("bend/b", 0.9)]));
        assert_eq!(c.len(), 1, "same class: a line without the switch note");
        assert!(c[0].starts_with(' ') && c[0].contains("no runner-up"));
        let d = v.push(&matched(40, &[("twist/a", 0.7), ("bend/b", 0.2)]));
        assert_eq!(d.len(), 2);
        assert!(d[0].contains("frame     40") && d[0].contains("ρ  70.0%"), "{d:?}");
        assert_eq!(d[1], "  (switched from bend/b)");
        let mut every = LiveView::new(true);
        every.push(&matched(10, &[("bend/a", 0.8)]));
        assert_eq!(every.push(&matched(20, &[("bend/a", 0.8)])).len(), 1, "the demo shows every match");
    }

    #[test]
    fn status_counts_frames_and_open_segments() {
        let mut v = LiveView::new(false);
        assert!(v.status().contains("waiting for the first frame"));
        for f in 0..3 {
            v.push(&Event::Frame {
                frame: f,
                time: f as f64 * 0.5,
                sigma: 1.0,
                threshold: 1.0,
                deformed: 0,
                degenerate: 0,
                capped: 0,
                signature: None,
            });
        }
        v.push(&Event::SegmentStarted { segment: 1, first: 0, frame: 1 });
        v.push(&Event::SegmentStarted { segment: 2, first: 0, frame: 1 });
        v.push(&Event::SegmentMerged { into: 1, from: vec![2], frame: 2 });
        let s = v.status();
        assert!(s.contains("3 frames") && s.contains("1 open segments") && s.contains("t=1.00s"), "{s}");
        v.push(&Event::SegmentEnded { segment: 1, first: 0, last: 2, extent: 4 });
        assert!(v.status().contains("0 open segments"));
    }

    #[test]
    fn the_view_goes_where_a_person_looks() {
        assert_eq!(view_target(true, false, true, true), None);
        assert_eq!(view_target(false, false, true, true), Some(ViewTarget::Stdout));
        assert_eq!(view_target(false, true, true, true), Some(ViewTarget::Stderr));
        assert_eq!(view_target(false, true, true, false), None);
        assert_eq!(view_target(false, false, false, false), None);
    }

    #[derive(Clone, Default)]
    struct Shared(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);
    impl Write for Shared {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn warnings_are_shown_and_counted_without_a_view() {
        let w = Shared::default();
        let mut c = Console::with_writers(None, Box::new(w.clone()), false, FrameTally::new(OnError::Skip));
        c.event(&Event::FrameError { origin: "d/3.obj".into(), message: "d/3.obj:2: bad".into() });
        let outcome = c.finish();
        assert_eq!(outcome.frames_skipped, 1);
        assert_eq!(String::from_utf8(w.0.lock().unwrap().clone()).unwrap(), "warning: skipped d/3.obj:2: bad\n");
    }
}
