//! Files a batch job's results are written to: the `segment` command's dumps (strain, labels and ST mask as
//! NPY, the space-time picture, coloured PLY frames, key-frame graphs as DOT) and similarity matrices as
//! CSV. (What a person watching a live stream sees is [`crate::live_view`].)
//!
//! This module owns output formats chosen by the user; it computes nothing (the results come from
//! [`crate::batch`]) and never writes the event log (that is [`crate::sinks`]).

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::batch::SequenceRun;
use crate::config::Config;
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
    /// Strain signatures (`[signature]`), frames × bins, f64 NPY.
    pub signature: Option<PathBuf>,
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
        if let Some(p) = &self.signature {
            let flat: Vec<f64> = run.signatures.iter().flatten().copied().collect();
            crate::io::npy::write_npy_f64(p, rows, config.signature.bins, &flat).map_err(io(p))?;
        }
        let as_u8 = |m: &[Vec<bool>]| -> Vec<u8> { m.iter().flatten().map(|&b| b as u8).collect() };
        if let Some(p) = &self.labels {
            crate::io::npy::write_npy_u8(p, rows, n, &as_u8(&run.labels)).map_err(io(p))?;
        }
        if let Some(p) = &self.st {
            crate::io::npy::write_npy_u8(p, rows, n, &as_u8(&run.st)).map_err(io(p))?;
        }
        if let Some(p) = &self.image {
            // The name a user sees for this recording elsewhere (`library build`, `similarity`).
            let name = crate::names::resolve_paths(&[seq.to_path_buf()])
                .ok()
                .and_then(|v| v.into_iter().next())
                .map_or_else(|| run.name.clone(), |n| n.name);
            let title = format!("{name}: {rows} frames x {n} triangles, {} key frames", run.key_frames().len());
            run.figure(&title).write_png(p).map_err(io(p))?;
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
