//! Batch jobs over recorded sequences: segment a whole sequence (with the dumps and pictures the `segment`
//! command offers), and the two-pass `global` σ of the paper. They drive the same stages as a live run,
//! through [`Pipeline`], so a reference built here and a live run of the same frames agree.
//!
//! This module reads recordings through [`ReplaySource`]; it writes nothing (the CLI does).

use std::path::Path;

use crate::config::{Config, SigmaPolicy};
use crate::events::{Event, KeyFrame};
use crate::io::ReadError;
use crate::labels::{Labeler, StrainSum};
use crate::mesh::{Frame, Topology, TopologyError};
use crate::pipeline::{FrontOutput, FrontStage, Input, Observed, Pipeline, PipelineError};
use crate::render::SegmentBox;
use crate::segment::Segment;
use crate::sources::replay::ReplaySource;
use crate::sources::{FrameSource, SourceItem};

/// Why a batch job failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BatchError {
    /// The recording cannot be opened.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// No frame of the recording could be read.
    #[error("{0}: no readable frame to take the mesh connectivity from")]
    NoFrames(String),
    /// The first frame's faces do not make a mesh.
    #[error("{path}: {error}")]
    Topology {
        /// Recording.
        path: String,
        /// Why.
        error: TopologyError,
    },
    /// The first frame carries no faces (a PC2 without mesh).
    #[error("{0}: the first frame carries no faces")]
    NoFaces(String),
    /// The pipeline cannot be built with this configuration.
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
}

/// What to keep of a segmented sequence besides its events.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Keep {
    /// Per-frame strain (frames × triangles).
    pub strain: bool,
    /// Per-frame labels.
    pub labels: bool,
    /// The ST mask and the segments (implies keeping the segments' extents).
    pub st: bool,
}

/// A segmented sequence.
#[derive(Debug, Clone)]
pub struct SequenceRun {
    /// Name (the folder or file name).
    pub name: String,
    /// The mesh connectivity.
    pub topology: Topology,
    /// All events, in order.
    pub events: Vec<Event>,
    /// Indices of the frames processed, in order (rows of the kept arrays).
    pub frames: Vec<u64>,
    /// Excess strain per processed frame (with `Keep::strain`).
    pub strain: Vec<Vec<f64>>,
    /// Labels per processed frame (with `Keep::labels` or `Keep::st`).
    pub labels: Vec<Vec<bool>>,
    /// ST mask per processed frame (with `Keep::st`).
    pub st: Vec<Vec<bool>>,
    /// Significant segments with their extents (with `Keep::st`).
    pub segments: Vec<Segment>,
}

impl SequenceRun {
    /// The key frames, in order.
    pub fn key_frames(&self) -> Vec<&KeyFrame> {
        self.events
            .iter()
            .filter_map(|e| match e {
                Event::KeyFrame(k) => Some(k),
                _ => None,
            })
            .collect()
    }

    /// Segment rectangles for the space-time picture (columns are processed-frame rows).
    pub fn segment_boxes(&self) -> Vec<SegmentBox> {
        let row = |f: u64| self.frames.partition_point(|&x| x < f);
        self.segments
            .iter()
            .filter(|s| !s.extent.is_empty())
            .map(|s| SegmentBox {
                first: row(s.first),
                last: row(s.last).min(self.frames.len().saturating_sub(1)),
                min_triangle: s.extent[0] as usize,
                max_triangle: *s.extent.last().expect("non-empty") as usize,
            })
            .collect()
    }
}

/// The name of a recording: its folder or file stem.
pub fn sequence_name(path: &Path) -> String {
    let p = if path.is_dir() { path.file_name() } else { path.file_stem() };
    p.map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| path.display().to_string())
}

/// Reads items until the first frame; errors before it are returned as inputs to report.
fn first_frame(source: &mut ReplaySource, path: &Path) -> Result<(Frame, Vec<Input>), BatchError> {
    let mut early = Vec::new();
    loop {
        match source.next_item() {
            Some(SourceItem::Frame(f)) => return Ok((f, early)),
            Some(item) => early.push(Input::from(item)),
            None => return Err(BatchError::NoFrames(path.display().to_string())),
        }
    }
}

fn topology_of(frame: &Frame, path: &Path) -> Result<Topology, BatchError> {
    let faces = frame.faces.clone().ok_or_else(|| BatchError::NoFaces(path.display().to_string()))?;
    Topology::from_shared(frame.positions.len(), faces)
        .map_err(|error| BatchError::Topology { path: path.display().to_string(), error })
}

/// Mean (prepared) strain over every triangle of every readable frame: the paper's global σ, first pass.
fn global_mean_strain(path: &Path, topology: &Topology, config: &Config) -> Result<f64, BatchError> {
    let mut source = ReplaySource::open(path, &config.input, None)?;
    let mut front = FrontStage::new(topology, config);
    let mut prep = Labeler::with_global_mean(topology, &config.labels, 0.0);
    let mut sum = StrainSum::default();
    while let Some(item) = source.next_item() {
        if let FrontOutput::Strain(mut s) = front.push(Input::from(item)) {
            prep.prepare(&mut s.strain);
            sum.add_frame(&s.strain);
        }
    }
    Ok(sum.mean())
}

/// Segments a whole recording (a directory of frames or a PC2 file), returning its events and what `keep`
/// asks for. `progress(done, total)` is called after each frame.
pub fn segment_sequence(
    path: &Path,
    config: &Config,
    keep: Keep,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<SequenceRun, BatchError> {
    let mut source = ReplaySource::open(path, &config.input, None)?;
    let total = source.len();
    let (first, early) = first_frame(&mut source, path)?;
    let topology = topology_of(&first, path)?;
    let mut pipeline = if config.labels.sigma == SigmaPolicy::Global {
        Pipeline::with_global_mean(&topology, config, global_mean_strain(path, &topology, config)?)
    } else {
        Pipeline::new(&topology, config)?
    };
    pipeline.segments_mut().segmenter_mut().record_finished(keep.st);
    let mut run = SequenceRun {
        name: sequence_name(path),
        topology: topology.clone(),
        events: Vec::new(),
        frames: Vec::new(),
        strain: Vec::new(),
        labels: Vec::new(),
        st: Vec::new(),
        segments: Vec::new(),
    };
    let feed = |pipeline: &mut Pipeline, input: Input, run: &mut SequenceRun| {
        let events = pipeline.push_observed(input, &mut |o| match o {
            Observed::Strain(s) => {
                run.frames.push(s.index);
                if keep.strain {
                    run.strain.push(s.strain.clone());
                }
            }
            Observed::Labels(l) => {
                if keep.labels || keep.st {
                    run.labels.push(l.deformed.clone());
                }
            }
        });
        run.events.extend(events);
    };
    let mut consumed = early.len() as u64 + 1;
    for input in early.into_iter().chain(std::iter::once(Input::Frame(first))) {
        feed(&mut pipeline, input, &mut run);
    }
    progress(consumed, total);
    while !pipeline.stopped() {
        let Some(item) = source.next_item() else { break };
        feed(&mut pipeline, Input::from(item), &mut run);
        consumed += 1;
        progress(consumed, total);
    }
    run.events.extend(pipeline.finish());
    if keep.st {
        run.segments = pipeline.segments_mut().segmenter_mut().take_finished();
        let n = topology.triangle_count();
        run.st = vec![vec![false; n]; run.frames.len()];
        for s in &run.segments {
            let lo = run.frames.partition_point(|&f| f < s.first);
            let hi = run.frames.partition_point(|&f| f <= s.last);
            for row in &mut run.st[lo..hi] {
                for &t in &s.extent {
                    row[t as usize] = true;
                }
            }
        }
    }
    Ok(run)
}
