//! Files a batch job's results are written to: the `segment` command's dumps (strain, labels and ST mask as
//! NPY, the space-time picture, coloured PLY frames, key-frame graphs as DOT) and similarity matrices as
//! CSV. It also holds the live view's text: what a person watching a stream sees.
//!
//! This module owns output formats chosen by the user; it computes nothing (the results come from
//! [`crate::batch`]) and never writes the event log (that is [`crate::sinks`]).

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::batch::SequenceRun;
use crate::config::Config;
use crate::events::Event;
use crate::io::ReadError;
use crate::render;
use crate::sources::replay::ReplaySource;
use crate::sources::{FrameSource, SourceItem};

/// Why an output file cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The OS refused.
    #[error("{path}: cannot write")]
    Io {
        /// File or directory.
        path: String,
        /// OS error.
        #[source]
        source: std::io::Error,
    },
    /// The recording could not be read again (coloured PLY frames).
    #[error(transparent)]
    Read(#[from] ReadError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ExportError + '_ {
    move |source| ExportError::Io { path: path.display().to_string(), source }
}

/// The `segment` command's optional outputs.
#[derive(Debug, Clone, Default)]
pub struct SegmentOutputs {
    /// Excess strain, frames × triangles, f64 NPY.
    pub strain: Option<PathBuf>,
    /// Labels (1 = deformed), u8 NPY.
    pub labels: Option<PathBuf>,
    /// The ST mask, u8 NPY.
    pub st: Option<PathBuf>,
    /// The space-time picture (PNG).
    pub image: Option<PathBuf>,
    /// Every frame as a binary PLY with face colours, into this directory.
    pub ply_dir: Option<PathBuf>,
    /// Each key-frame graph as Graphviz DOT, into this directory.
    pub dot_dir: Option<PathBuf>,
    /// The recording as a labelled GLB (faces coloured per frame; an existing file is not replaced).
    pub gltf: Option<PathBuf>,
}

impl SegmentOutputs {
    /// What the segmented run must keep for these outputs.
    pub fn keep(&self) -> crate::batch::Keep {
        crate::batch::Keep {
            strain: self.strain.is_some(),
            labels: self.labels.is_some() || self.image.is_some() || self.ply_dir.is_some() || self.gltf.is_some(),
            st: self.st.is_some() || self.image.is_some() || self.ply_dir.is_some() || self.gltf.is_some(),
        }
    }

    /// Writes every output asked for; `seq` is the recording (read again for PLY frames).
    pub fn write(&self, seq: &Path, config: &Config, run: &SequenceRun) -> Result<(), ExportError> {
        let (rows, n) = (run.frames.len(), run.topology.triangle_count());
        if let Some(p) = &self.strain {
            let flat: Vec<f64> = run.strain.iter().flatten().copied().collect();
            crate::io::npy::write_npy_f64(p, rows, n, &flat).map_err(io(p))?;
        }
        let as_u8 = |m: &[Vec<bool>]| -> Vec<u8> { m.iter().flatten().map(|&b| b as u8).collect() };
        if let Some(p) = &self.labels {
            crate::io::npy::write_npy_u8(p, rows, n, &as_u8(&run.labels)).map_err(io(p))?;
        }
        if let Some(p) = &self.st {
            crate::io::npy::write_npy_u8(p, rows, n, &as_u8(&run.st)).map_err(io(p))?;
        }
        if let Some(p) = &self.image {
            render::space_time_image(&run.labels, &run.st, &run.segment_boxes(), 1200).write_png(p).map_err(io(p))?;
        }
        if let Some(dir) = &self.ply_dir {
            write_coloured_plys(seq, dir, config, run)?;
        }
        if let Some(path) = &self.gltf {
            write_labelled_glb(seq, path, config, run)?;
        }
        if let Some(dir) = &self.dot_dir {
            std::fs::create_dir_all(dir).map_err(io(dir))?;
            for k in run.key_frames() {
                let name = format!("key_{:05}", k.frame);
                let path = dir.join(format!("{name}.dot"));
                std::fs::write(&path, k.graph.to_dot(&name)).map_err(io(&path))?;
            }
        }
        Ok(())
    }
}

/// Writes every processed frame of `seq` as `DIR/frame_NNNNN.ply`, faces coloured by their label and ST.
pub fn write_coloured_plys(seq: &Path, dir: &Path, config: &Config, run: &SequenceRun) -> Result<(), ExportError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mut source = ReplaySource::open(seq, &config.input, None)?;
    let faces = run.topology.faces();
    let mut colours = vec![[0u8; 3]; faces.len()];
    while let Some(item) = source.next_item() {
        let SourceItem::Frame(frame) = item else { continue };
        let Ok(row) = run.frames.binary_search(&frame.index) else { continue };
        for (t, c) in colours.iter_mut().enumerate() {
            *c = render::category(run.labels[row][t], run.st[row][t]);
        }
        let path = dir.join(format!("frame_{:05}.ply", frame.index));
        let mut w = std::io::BufWriter::new(std::fs::File::create(&path).map_err(io(&path))?);
        crate::io::write_ply(&mut w, &frame.positions, faces, Some(&colours), crate::io::PlyFormat::BinaryLittleEndian)
            .and_then(|()| w.flush())
            .map_err(io(&path))?;
    }
    Ok(())
}

/// Re-reads the recording and writes it as a labelled GLB (refusing to replace an existing file).
pub fn write_labelled_glb(seq: &Path, out: &Path, config: &Config, run: &SequenceRun) -> Result<(), ExportError> {
    let mut source = ReplaySource::open(seq, &config.input, None)?;
    let faces = run.topology.faces();
    let mut glb = crate::gltf::write::LabelledGlb::new(faces);
    let mut colours = vec![[0u8; 3]; faces.len()];
    while let Some(item) = source.next_item() {
        let SourceItem::Frame(frame) = item else { continue };
        let Ok(row) = run.frames.binary_search(&frame.index) else { continue };
        for (t, c) in colours.iter_mut().enumerate() {
            *c = render::category(run.labels[row][t], run.st[row][t]);
        }
        glb.push(frame.time, &frame.positions, &colours);
    }
    let file = std::fs::OpenOptions::new().write(true).create_new(true).open(out).map_err(|source| {
        ExportError::Io { path: format!("{} (an existing file is not replaced)", out.display()), source }
    })?;
    let mut w = std::io::BufWriter::new(file);
    glb.finish(&mut w).and_then(|()| w.flush()).map_err(io(out))?;
    Ok(())
}

/// A matrix with row and column names as CSV (names quoted, values to 6 decimals).
pub fn matrix_csv(names: &[String], m: &[Vec<f64>]) -> String {
    let quote = |s: &str| format!("\"{}\"", s.replace('"', "\"\""));
    let mut out = String::from("name");
    for n in names {
        out.push(',');
        out.push_str(&quote(n));
    }
    out.push('\n');
    for (i, row) in m.iter().enumerate() {
        out.push_str(&quote(&names[i]));
        for v in row {
            out.push_str(&format!(",{v:.6}"));
        }
        out.push('\n');
    }
    out
}

/// What the live view shows, one line per event worth a person's attention: the best reference after each
/// match (marked `▶` when the class changes, with the one it switched from), errors, gaps and the summary.
#[derive(Debug, Default)]
pub struct LiveView {
    current: Option<String>,
}

impl LiveView {
    /// The lines `event` adds to the view.
    pub fn lines(&mut self, event: &Event) -> Vec<String> {
        match event {
            Event::Match { frame, time, best, .. } => {
                let Some(top) = best.first() else { return Vec::new() };
                let others: Vec<String> =
                    best.iter().skip(1).map(|b| format!("{} {:.0}%", b.reference, 100.0 * b.rho)).collect();
                // A change of class (the name up to its first '/') is what a person watches for.
                let class = |n: &str| n.split('/').next().unwrap_or(n).to_string();
                let changed = self.current.as_deref().map(class) != Some(class(&top.reference));
                let marker = if changed { "▶" } else { " " };
                let mut out = vec![format!(
                    "{marker} t={time:7.2}s frame {frame:>6}  {:<28} ρ {:>5.1}%  δ {:>7.3}   {}",
                    top.reference,
                    100.0 * top.rho,
                    top.delta,
                    others.join(", ")
                )];
                if changed {
                    if let Some(old) = &self.current {
                        out.push(format!("  (switched from {old})"));
                    }
                    self.current = Some(top.reference.clone());
                }
                out
            }
            Event::FrameError { origin, message } => vec![format!("! {origin}: {message}")],
            Event::Gap { after_number, missing } => {
                vec![format!("! gap after frame file {after_number}: {} missing", missing.len())]
            }
            Event::Summary { frames, key_frames, errors, .. } => {
                vec![format!("done: {frames} frames, {key_frames} key frames, {errors} errors")]
            }
            _ => Vec::new(),
        }
    }
}
