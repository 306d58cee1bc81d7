//! The demo, with no input needed: synthesise a small library of distinct motions (several variants of
//! each: speed, phase, noise), build a codebook from it, then stream a live sequence made of one motion
//! followed by another through the threaded live pipeline, and report which reference matches as it goes.
//!
//! The library side of the demo is here (so that a test can drive it); the CLI adds the terminal view and
//! writes the files.

use std::sync::Arc;

use crate::batch::{BatchError, Keep, SequenceRun, SimilarityReport, build_codebook, segment_frames, similarity};
use crate::codebook::Codebook;
use crate::config::Config;
use crate::events::Event;
use crate::mesh::Topology;
use crate::pipeline::{Pipeline, inputs_from_positions};
use crate::synth::{MotionKind, MotionParams, Shape, SynthSequence, concatenate, generate};

/// Settings the demo applies before the user's `--set` overrides: a short live window, so that the view
/// follows a change of motion within a few key frames (with everything since the start in the window, the
/// first motion's alignment would keep its score).
pub const DEMO_OVERRIDES: [&str; 2] = ["matching.window=6", "signature.live_decay=0.9"];

/// One library motion of the demo.
#[derive(Debug, Clone)]
pub struct DemoMotion {
    /// Reference name, `class/variant`.
    pub name: String,
    /// The motion.
    pub kind: MotionKind,
    /// Its parameters.
    pub params: MotionParams,
}

/// The class of a reference name (`class/variant` → `class`).
pub fn class_of(name: &str) -> &str {
    name.split('/').next().unwrap_or(name)
}

/// The demo's library: three motions of distinct structure on the same cylinder (one band, two bands, a
/// twisting end), four variants each.
pub fn library_motions() -> Vec<DemoMotion> {
    let base = MotionParams {
        shape: Some(Shape::Cylinder),
        around: DEMO_AROUND,
        rings: DEMO_RINGS,
        ..MotionParams::default()
    };
    let variants = [
        ("normal", MotionParams { ..base.clone() }),
        ("slow", MotionParams { frames: 56, ..base.clone() }),
        ("phase", MotionParams { phase: 0.1, frames: 44, ..base.clone() }),
        ("noisy", MotionParams { noise: 0.0003, seed: 7, ..base.clone() }),
    ];
    let mut out = Vec::new();
    for kind in [MotionKind::BendMiddle, MotionKind::BendBoth, MotionKind::Twist] {
        for (v, p) in &variants {
            out.push(DemoMotion { name: format!("{}/{v}", kind.name()), kind, params: p.clone() });
        }
    }
    out
}

/// The live sequence: two cycles of the first motion, then two of the second, on the same mesh.
/// Returns the sequence and the frame at which the motion changes.
pub fn live_sequence(first: MotionKind, second: MotionKind) -> (SynthSequence, u64) {
    let p = MotionParams {
        shape: Some(Shape::Cylinder),
        around: DEMO_AROUND,
        rings: DEMO_RINGS,
        frames: 70,
        speed: 2.0,
        seed: 99,
        ..MotionParams::default()
    };
    let seq = concatenate(&[(first, p.clone()), (second, p.clone())]).expect("both motions share the cylinder mesh");
    (seq, p.frames as u64 - 1)
}

/// Everything the demo computed.
#[derive(Debug, Clone)]
pub struct DemoResult {
    /// The codebook built from the library.
    pub codebook: Arc<Codebook>,
    /// The library sequences, segmented.
    pub library: Vec<SequenceRun>,
    /// Similarity over the library.
    pub similarity: SimilarityReport,
    /// The live run's events (as the threaded pipeline emitted them).
    pub live_events: Vec<Event>,
    /// The live run segmented in batch (for the space-time picture).
    pub live_run: SequenceRun,
    /// Frame at which the live motion changes.
    pub change_frame: u64,
    /// The live motion's classes, before and after the change.
    pub live_classes: (String, String),
}

impl DemoResult {
    /// The best reference after each match event: `(frame, reference name, ρ)`.
    pub fn best_over_time(&self) -> Vec<(u64, String, f64)> {
        self.live_events
            .iter()
            .filter_map(|e| match e {
                Event::Match { frame, best, .. } => best.first().map(|b| (*frame, b.reference.clone(), b.rho)),
                _ => None,
            })
            .collect()
    }

    /// Frames after the change until the best match belongs to the second motion's class and stays there
    /// to the end: the frame of the first match event of that final run minus the change frame (`None` if
    /// it never switches).
    pub fn switch_frames(&self) -> Option<u64> {
        let after: Vec<_> = self.best_over_time().into_iter().filter(|(f, _, _)| *f > self.change_frame).collect();
        let target = &self.live_classes.1;
        let first_right = match after.iter().rposition(|(_, r, _)| class_of(r) != target) {
            None => 0,
            Some(i) => i + 1,
        };
        after.get(first_right).map(|(f, _, _)| f - self.change_frame)
    }

    /// How many match events after the change the best match first belongs to the second motion's class
    /// and stays there to the end (`None` if it never does); with per-frame matching (metric `signature`,
    /// `matching.every = 1`) every frame has one.
    pub fn switch_latency(&self) -> Option<usize> {
        let after: Vec<_> = self.best_over_time().into_iter().filter(|(f, _, _)| *f > self.change_frame).collect();
        let target = &self.live_classes.1;
        let last_wrong = after.iter().rposition(|(_, r, _)| class_of(r) != target);
        match last_wrong {
            None if !after.is_empty() => Some(1),
            Some(i) if i + 1 < after.len() => Some(i + 2),
            _ => None,
        }
    }
}

/// Runs the demo: library, codebook, similarity, and the live stream through the threaded pipeline.
/// `on_event` sees every live event as it is emitted (the terminal view).
pub fn run_demo(config: &Config, on_event: &mut dyn FnMut(&Event)) -> Result<DemoResult, BatchError> {
    let motions = library_motions();
    let library = motions
        .iter()
        .map(|m| {
            let seq = generate(m.kind, &m.params);
            segment_frames(&m.name, &seq.faces, &seq.frames, config, Keep::default())
        })
        .collect::<Result<Vec<_>, _>>()?;
    let codebook = Arc::new(build_codebook(&library, config, None)?);
    let report = similarity(&library, config)?;

    let (first, second) = (MotionKind::BendMiddle, MotionKind::Twist);
    let (live, change_frame) = live_sequence(first, second);
    let topology = Topology::new(live.frames[0].len(), live.faces.clone())
        .map_err(|error| BatchError::Topology { path: "demo live sequence".into(), error })?;
    let mut pipeline = Pipeline::new(&topology, config)?;
    crate::batch::match_library(&mut pipeline, codebook.clone(), config)?;
    let inputs = inputs_from_positions("live", &live.frames, config.input.fps);
    let mut live_events = Vec::new();
    pipeline.run_threaded(inputs.collect::<Vec<_>>(), 8, |e| {
        on_event(&e);
        live_events.push(e);
        Ok::<(), BatchError>(())
    })?;
    let live_run =
        segment_frames("live", &live.faces, &live.frames, config, Keep { strain: false, labels: true, st: true })?;
    Ok(DemoResult {
        codebook,
        library,
        similarity: report,
        live_events,
        live_run,
        change_frame,
        live_classes: (first.name().to_string(), second.name().to_string()),
    })
}

/// Resolution of the demo's cylinders: fine enough that the default strain smoothing (a few 1-ring rounds)
/// stays narrow next to the bent bands.
const DEMO_AROUND: usize = 32;
/// Rings along the demo's cylinders.
const DEMO_RINGS: usize = 65;
