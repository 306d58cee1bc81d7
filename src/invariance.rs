//! The invariance suite of `eval --invariance SEQ...` (issue 10): for each recording, variants that should
//! not change which motion it is — a rigidly moved copy, a 1-to-4 subdivision, half and double speed
//! (linear interpolation), another start phase (cyclic rotation of the frames), time reversal, vertex
//! noise of 0.01 % and 0.1 % of the bounding-box diagonal (fixed seed) and resampling from 30 to 24 fps —
//! and ρ of each against the original under the configured metric, next to the best ρ of any distractor.
//!
//! The variant makers are pure functions of frames in memory; [`run_invariance`] reads the recordings
//! (through the replay source) and compares through [`crate::batch`]. Nothing is written here.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::batch::{self, BatchError, Keep, SequenceRun, sequence_name};
use crate::config::Config;
use crate::io::ReadError;
use crate::math::Vec3;
use crate::rng::SplitMix64;
use crate::sources::replay::ReplaySource;
use crate::sources::{FrameSource, SourceItem};

/// A sequence in memory: shared faces, positions per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct MemorySequence {
    /// Name.
    pub name: String,
    /// Faces.
    pub faces: Vec<[u32; 3]>,
    /// Positions per frame.
    pub frames: Vec<Vec<Vec3>>,
}

/// Why the suite cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvarianceError {
    /// A recording cannot be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// A recording has no frame with faces.
    #[error("{0}: no readable frame with faces (the suite needs a mesh)")]
    NoMesh(String),
    /// Segmenting or comparing failed.
    #[error(transparent)]
    Batch(#[from] BatchError),
}

/// Reads a whole recording into memory (unreadable frames are skipped; the first frame gives the faces).
pub fn read_sequence(path: &Path, config: &Config) -> Result<MemorySequence, InvarianceError> {
    let mut source = ReplaySource::open(path, &config.input, None)?;
    let mut faces = None;
    let mut frames = Vec::new();
    while let Some(item) = source.next_item() {
        if let SourceItem::Frame(f) = item {
            if faces.is_none() {
                faces = f.faces.as_ref().map(|x| x.to_vec());
            }
            if frames.first().is_none_or(|p: &Vec<Vec3>| p.len() == f.positions.len()) {
                frames.push(f.positions);
            }
        }
    }
    let faces = faces.ok_or_else(|| InvarianceError::NoMesh(path.display().to_string()))?;
    Ok(MemorySequence { name: sequence_name(path), faces, frames })
}

/// 1-to-4 subdivision: a vertex at the midpoint of every edge, each triangle split into four.
pub fn subdivide(faces: &[[u32; 3]], frames: &[Vec<Vec3>]) -> (Vec<[u32; 3]>, Vec<Vec<Vec3>>) {
    let v = frames.first().map_or(0, Vec::len) as u32;
    let mut midpoint = std::collections::HashMap::new();
    let mut edges: Vec<(u32, u32)> = Vec::new();
    let mut mid = |a: u32, b: u32| {
        let key = (a.min(b), a.max(b));
        *midpoint.entry(key).or_insert_with(|| {
            edges.push(key);
            v + edges.len() as u32 - 1
        })
    };
    let mut out = Vec::with_capacity(faces.len() * 4);
    for &[a, b, c] in faces {
        let (ab, bc, ca) = (mid(a, b), mid(b, c), mid(c, a));
        out.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
    }
    let frames = frames
        .iter()
        .map(|p| {
            let mut q = p.clone();
            q.extend(edges.iter().map(|&(a, b)| {
                let (x, y) = (p[a as usize], p[b as usize]);
                [(x[0] + y[0]) * 0.5, (x[1] + y[1]) * 0.5, (x[2] + y[2]) * 0.5]
            }));
            q
        })
        .collect();
    (out, frames)
}

/// A rigid motion of every frame: rotation by `angle` about the axis (1, 2, 3)/√14, then `shift`.
pub fn rigid(frames: &[Vec<Vec3>], angle: f64, shift: Vec3) -> Vec<Vec<Vec3>> {
    let n = 14f64.sqrt();
    let (x, y, z) = (1.0 / n, 2.0 / n, 3.0 / n);
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    let r = [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ];
    frames
        .iter()
        .map(|f| {
            f.iter()
                .map(|p| std::array::from_fn(|i| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + shift[i]))
                .collect()
        })
        .collect()
}

fn lerp(a: &[Vec3], b: &[Vec3], w: f64) -> Vec<Vec3> {
    a.iter().zip(b).map(|(p, q)| std::array::from_fn(|i| p[i] + (q[i] - p[i]) * w)).collect()
}

/// The motion at `rate` × the speed (`rate` < 1: slower), by linear interpolation at source positions
/// `k · rate`.
pub fn retime(frames: &[Vec<Vec3>], rate: f64) -> Vec<Vec<Vec3>> {
    if frames.len() < 2 {
        return frames.to_vec();
    }
    let last = (frames.len() - 1) as f64;
    let count = (last / rate).floor() as usize + 1;
    (0..count)
        .map(|k| {
            let s = (k as f64 * rate).min(last);
            let i = (s.floor() as usize).min(frames.len() - 2);
            lerp(&frames[i], &frames[i + 1], s - i as f64)
        })
        .collect()
}

/// Vertex noise: each coordinate plus a normal deviate of `fraction` × the first frame's bounding-box
/// diagonal (seeded).
pub fn noisy(frames: &[Vec<Vec3>], fraction: f64, seed: u64) -> Vec<Vec<Vec3>> {
    let Some(first) = frames.first() else { return Vec::new() };
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in first {
        for i in 0..3 {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
    }
    let diagonal = (0..3).map(|i| (hi[i] - lo[i]).powi(2)).sum::<f64>().sqrt();
    let sd = fraction * diagonal;
    let mut rng = SplitMix64::new(seed);
    frames.iter().map(|f| f.iter().map(|p| std::array::from_fn(|i| p[i] + sd * rng.normal())).collect()).collect()
}

/// The variants of the suite, by name.
pub fn variants(s: &MemorySequence) -> Vec<MemorySequence> {
    let named = |name: &str, faces: Vec<[u32; 3]>, frames: Vec<Vec<Vec3>>| MemorySequence {
        name: format!("{}~{name}", s.name),
        faces,
        frames,
    };
    let (sub_faces, sub_frames) = subdivide(&s.faces, &s.frames);
    let mut phase = s.frames.clone();
    phase.rotate_left(s.frames.len() / 2);
    let mut reversed = s.frames.clone();
    reversed.reverse();
    vec![
        named("rigid", s.faces.clone(), rigid(&s.frames, 0.7, [1.5, -2.0, 0.5])),
        named("subdivided", sub_faces, sub_frames),
        named("half-speed", s.faces.clone(), retime(&s.frames, 0.5)),
        named("double-speed", s.faces.clone(), retime(&s.frames, 2.0)),
        named("phase", s.faces.clone(), phase),
        named("reversed", s.faces.clone(), reversed),
        named("noise-0.01%", s.faces.clone(), noisy(&s.frames, 1e-4, 1)),
        named("noise-0.1%", s.faces.clone(), noisy(&s.frames, 1e-3, 2)),
        named("24fps", s.faces.clone(), retime(&s.frames, 30.0 / 24.0)),
    ]
}

/// One variant's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VariantScore {
    /// Variant name (`SEQ~variant`).
    pub name: String,
    /// ρ against the original.
    pub rho: f64,
    /// Whether ρ is above every distractor's ρ against the original.
    pub outranks_distractors: bool,
}

/// One sequence's suite.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SequenceInvariance {
    /// The original.
    pub name: String,
    /// Its variants.
    pub variants: Vec<VariantScore>,
    /// ρ of each distractor against the original.
    pub distractors: Vec<(String, f64)>,
}

/// The whole suite.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InvarianceReport {
    /// The metric used.
    pub metric: String,
    /// Per sequence.
    pub sequences: Vec<SequenceInvariance>,
}

impl InvarianceReport {
    /// A text table: one line per variant.
    pub fn to_text(&self) -> String {
        let mut out = format!("invariance, metric {}\nvariant | rho | above every distractor\n", self.metric);
        for s in &self.sequences {
            for v in &s.variants {
                out += &format!("{} | {:.3} | {}\n", v.name, v.rho, if v.outranks_distractors { "yes" } else { "NO" });
            }
            for (d, r) in &s.distractors {
                out += &format!("{} (distractor) | {r:.3} | -\n", d);
            }
        }
        out
    }
}

fn segment(s: &MemorySequence, config: &Config) -> Result<SequenceRun, BatchError> {
    batch::segment_frames(&s.name, &s.faces, &s.frames, config, Keep::default())
}

/// Runs the suite on `sequences` with `distractors` under `config` (every comparison through
/// [`batch::similarity`], so the metric and its settings are those of the configuration).
pub fn run_invariance(
    sequences: &[PathBuf],
    distractors: &[PathBuf],
    config: &Config,
) -> Result<InvarianceReport, InvarianceError> {
    let distractor_runs: Vec<SequenceRun> = distractors
        .iter()
        .map(|p| Ok(segment(&read_sequence(p, config)?, config)?))
        .collect::<Result<_, InvarianceError>>()?;
    let mut out = Vec::new();
    for path in sequences {
        let original = read_sequence(path, config)?;
        let vs = variants(&original);
        let mut runs = vec![segment(&original, config)?];
        for v in &vs {
            runs.push(segment(v, config)?);
        }
        runs.extend(distractor_runs.iter().cloned());
        let report = batch::similarity(&runs, config)?;
        let row = &report.rho[0];
        let distractor_rho: Vec<(String, f64)> =
            distractor_runs.iter().enumerate().map(|(k, d)| (d.name.clone(), row[1 + vs.len() + k])).collect();
        let best_distractor = distractor_rho.iter().map(|d| d.1).fold(f64::NEG_INFINITY, f64::max);
        let variants = vs
            .iter()
            .enumerate()
            .map(|(k, v)| VariantScore {
                name: v.name.clone(),
                rho: row[1 + k],
                outranks_distractors: row[1 + k] > best_distractor,
            })
            .collect();
        out.push(SequenceInvariance { name: original.name.clone(), variants, distractors: distractor_rho });
    }
    Ok(InvarianceReport { metric: config.metric.to_string(), sequences: out })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subdivision_splits_each_triangle_into_four_with_shared_midpoints() {
        let faces = vec![[0, 1, 2], [0, 2, 3]];
        let frame = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]];
        let (f, p) = subdivide(&faces, &[frame]);
        assert_eq!(f.len(), 8);
        // 4 corners + 5 distinct edges (the diagonal is shared).
        assert_eq!(p[0].len(), 9);
    }

    #[test]
    fn retime_keeps_the_ends() {
        let frames: Vec<Vec<Vec3>> = (0..5).map(|i| vec![[i as f64, 0.0, 0.0]]).collect();
        let half = retime(&frames, 0.5);
        assert_eq!(half.len(), 9);
        assert_eq!(half[1][0][0], 0.5);
        let double = retime(&frames, 2.0);
        assert_eq!(double.iter().map(|f| f[0][0]).collect::<Vec<_>>(), vec![0.0, 2.0, 4.0]);
    }
}
