//! Batch jobs over recorded sequences: segment a whole sequence (with the dumps and pictures the `segment`
//! command offers), and the two-pass `global` σ of the paper. They drive the same stages as a live run,
//! through [`Pipeline`], so a reference built here and a live run of the same frames agree.
//!
//! This module reads recordings through [`ReplaySource`]; it writes nothing (the CLI does).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use serde::Serialize;

use crate::align::dtw::{dtw_path, dtw_similarity, rho_from_cost};
use crate::align::frame_match::{FrameMatcher, SignatureReference};
use crate::align::similarity::{align_symbols, self_score, similarity_matrix};
use crate::align::{AlignError, Alignment, Normalisation, Scoring, Symbol};
use crate::codebook::{Codebook, CodebookError, ReferenceSequence, TrainingSequence, train_pair};
use crate::graph::ged::ProgressFn;
use crate::pipeline::reference_symbols;

use crate::config::{CodebookMode, Config, Metric, SigmaPolicy, SignatureSettings, SymbolKind};
use crate::events::{Event, KeyFrame};
use crate::io::ReadError;
use crate::labels::StrainSum;
use crate::labels::{LabelFrame, smooth_strain};
use crate::math::Vec3;
use crate::mesh::{Frame, Topology, TopologyError};
use crate::pipeline::{
    Chain, FrontSettings, FrontStage, Input, Node, Pipeline, PipelineError, RunOptions, Tap, events_only,
    inputs_from_positions, run_inline,
};
use crate::render::SegmentBox;
use crate::segment::Segment;
use crate::sources::replay::ReplaySource;
use crate::sources::{FrameSource, SourceItem};
use crate::strain::StrainFrame;
use std::convert::Infallible;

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
    /// Training or loading a codebook failed.
    #[error(transparent)]
    Codebook(#[from] CodebookError),
    /// Alignment failed.
    #[error(transparent)]
    Align(#[from] AlignError),
    /// The cluster failed, or another worker's item failed (its message).
    #[error(transparent)]
    Cluster(#[from] crate::cluster::ClusterError),
    /// The library's signatures do not suit the `[signature]` settings.
    #[error(transparent)]
    Signatures(#[from] SignatureLibraryError),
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

/// A segmented sequence (serialisable: a cluster's workers exchange them).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct SequenceRun {
    /// Name (the folder or file name).
    pub name: String,
    /// The mesh connectivity.
    pub topology: Topology,
    /// All events, in order.
    pub events: Vec<Event>,
    /// Indices of the frames processed, in order (rows of the kept arrays).
    pub frames: Vec<u64>,
    /// Their times, seconds.
    pub times: Vec<f64>,
    /// Excess strain per processed frame (with `Keep::strain`).
    pub strain: Vec<Vec<f64>>,
    /// Labels per processed frame (with `Keep::labels` or `Keep::st`).
    pub labels: Vec<Vec<bool>>,
    /// ST mask per processed frame (with `Keep::st`).
    pub st: Vec<Vec<bool>>,
    /// Significant segments with their extents (with `Keep::st`).
    pub segments: Vec<Segment>,
    /// The strain signature of every processed frame (always kept: frames × bins).
    pub signatures: Vec<Vec<f64>>,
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

    /// The space-time figure of the run (needs `Keep::st`), titled `title`, with its key frames marked.
    pub fn figure(&self, title: &str) -> crate::render::RgbImage {
        let key_columns: Vec<usize> =
            self.key_frames().iter().filter_map(|k| self.frames.binary_search(&k.frame).ok()).collect();
        let boxes = self.segment_boxes();
        let st = crate::render::SpaceTime {
            title,
            deformed: &self.labels,
            segmented: &self.st,
            boxes: &boxes,
            frames: &self.frames,
            times: &self.times,
            key_columns: &key_columns,
        };
        crate::render::space_time_figure(&st, 1200).0
    }
}

/// The name of a recording: its folder or file stem (`STEM#ANIMATION` for a glTF animation).
pub fn sequence_name(path: &Path) -> String {
    if let (file, Some(animation)) = crate::gltf::split_animation(path) {
        return format!("{}#{animation}", sequence_name(&file));
    }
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
/// The front stage and the labels' smoothing, chained, without labelling.
fn global_mean_strain(inputs: impl Iterator<Item = Input>, topology: &Topology, config: &Config) -> f64 {
    let mut sum = StrainSum::default();
    let (mut values, mut scratch) = (Vec::new(), Vec::new());
    let rounds = config.labels.smoothing;
    let mut chain =
        Node::new(FrontStage::new(topology, &FrontSettings::from(config))).then(Tap::new(|s: &StrainFrame| {
            values.clone_from(&s.strain);
            smooth_strain(topology, &mut values, &mut scratch, rounds);
            sum.add_frame(&values);
        }));
    let _ = run_inline(&mut chain, inputs, RunOptions::default(), |_| Ok::<(), Infallible>(()));
    drop(chain);
    sum.mean()
}

/// The pipeline a batch job uses: live σ policies as they are, `global` from a first pass over `first_pass`.
fn batch_pipeline(
    topology: &Topology,
    config: &Config,
    first_pass: impl FnOnce() -> Result<Box<dyn Iterator<Item = Input>>, BatchError>,
) -> Result<Pipeline, BatchError> {
    if config.labels.sigma == SigmaPolicy::Global {
        let mean = global_mean_strain(first_pass()?, topology, config);
        Ok(Pipeline::with_global_mean(topology, config, mean))
    } else {
        Ok(Pipeline::new(topology, config)?)
    }
}

/// Runs `inputs` through `pipeline` (its stages chained with taps that keep what `keep` asks for).
fn run_pipeline(
    name: String,
    topology: Topology,
    mut pipeline: Pipeline,
    inputs: impl Iterator<Item = Input>,
    keep: Keep,
    progress: &mut dyn FnMut(u64),
) -> SequenceRun {
    pipeline.segments.segmenter_mut().record_finished(keep.st);
    let (mut frames, mut times, mut signatures) = (Vec::new(), Vec::new(), Vec::new());
    let (mut strain, mut labels, mut events) = (Vec::new(), Vec::new(), Vec::new());
    let Pipeline { front, labels: labeler, segments, post, .. } = pipeline;
    let mut chain = Node::new(front)
        .then(Tap::new(|s: &StrainFrame| {
            frames.push(s.index);
            times.push(s.time);
            signatures.push(s.signature.clone());
            if keep.strain {
                strain.push(s.strain.clone());
            }
        }))
        .then(labeler)
        .then(Tap::new(|l: &LabelFrame| {
            if keep.labels || keep.st {
                labels.push(l.deformed.clone());
            }
        }))
        .then(segments)
        .then(post);
    let mut consumed = 0u64;
    let counted = inputs.inspect(|_| {
        consumed += 1;
        progress(consumed);
    });
    let _ = run_inline(
        &mut chain,
        counted,
        RunOptions::default(),
        events_only(|e| {
            events.push(e);
            Ok::<(), Infallible>(())
        }),
    );
    let finished =
        if keep.st { chain.first_mut().second_mut().stage_mut().segmenter_mut().take_finished() } else { Vec::new() };
    drop(chain);
    let mut run = SequenceRun {
        name,
        topology,
        events,
        frames,
        times,
        strain,
        labels,
        st: Vec::new(),
        segments: finished,
        signatures,
    };
    if keep.st {
        let n = run.topology.triangle_count();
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
    run
}

/// Segments a whole recording (a directory of frames or a PC2 file), returning its events and what `keep`
/// asks for. `progress(done, total)` is called after each file.
pub fn segment_sequence(
    path: &Path,
    config: &Config,
    keep: Keep,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<SequenceRun, BatchError> {
    segment_sequence_with(path, config, keep, None, progress)
}

/// As [`segment_sequence`], matched against a library (`segment --library`): codebook labels on the key
/// frames, and the matches a live run of the same frames gives (per frame, or per key frame under metric
/// `paper`).
pub fn segment_sequence_with(
    path: &Path,
    config: &Config,
    keep: Keep,
    library: Option<Arc<Codebook>>,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<SequenceRun, BatchError> {
    let mut source = ReplaySource::open(path, &config.input, None)?;
    let total = source.len();
    let (first, early) = first_frame(&mut source, path)?;
    let topology = topology_of(&first, path)?;
    let pipeline = batch_pipeline(&topology, config, || {
        let mut again = ReplaySource::open(path, &config.input, None)?;
        Ok(Box::new(std::iter::from_fn(move || again.next_item().map(Input::from))))
    })?;
    let mut pipeline = pipeline;
    if let Some(codebook) = library {
        match_library(&mut pipeline, codebook, config)?;
    }
    let inputs = early
        .into_iter()
        .chain(std::iter::once(Input::Frame(first)))
        .chain(std::iter::from_fn(move || source.next_item().map(Input::from)));
    Ok(run_pipeline(sequence_name(path), topology, pipeline, inputs, keep, &mut |done| progress(done, total)))
}

/// Segments frames held in memory (synthetic motions, tests); time stamps are index / `input.fps`.
pub fn segment_frames(
    name: &str,
    faces: &[[u32; 3]],
    frames: &[Vec<Vec3>],
    config: &Config,
    keep: Keep,
) -> Result<SequenceRun, BatchError> {
    let vertex_count = frames.first().map_or(0, Vec::len);
    let topology = Topology::new(vertex_count, faces.to_vec())
        .map_err(|error| BatchError::Topology { path: name.to_string(), error })?;
    let inputs = || inputs_from_positions(name, frames, config.input.fps);
    let pipeline = batch_pipeline(&topology, config, || Ok(Box::new(inputs().collect::<Vec<_>>().into_iter())))?;
    Ok(run_pipeline(name.to_string(), topology, pipeline, inputs(), keep, &mut |_| {}))
}

/// A sequence's key frames as codebook training input.
pub fn training_sequence(run: &SequenceRun) -> TrainingSequence {
    let keys = run.key_frames();
    TrainingSequence {
        name: run.name.clone(),
        graphs: keys.iter().map(|k| k.graph.clone()).collect(),
        frames: keys.iter().map(|k| k.frame).collect(),
        times: keys.iter().map(|k| k.time).collect(),
    }
}

/// Segments several recordings (in parallel over recordings); `progress(done, total)` after each.
pub fn segment_all(
    paths: &[PathBuf],
    config: &Config,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<SequenceRun>, BatchError> {
    segment_each(paths, config, progress).into_iter().collect()
}

/// As [`segment_all`], with every recording's own result (a command that skips unreadable recordings
/// with `--keep-going` needs them all).
pub fn segment_each(
    paths: &[PathBuf],
    config: &Config,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Vec<Result<SequenceRun, BatchError>> {
    let done = AtomicUsize::new(0);
    crate::cluster::map_results(paths.len(), |i| {
        let run = segment_sequence(&paths[i], config, Keep::default(), &mut |_, _| {});
        progress(done.fetch_add(1, Ordering::Relaxed) + 1, paths.len());
        run
    })
    .into_iter()
    .collect()
}

/// Trains one codebook over the key frames of `runs` (the `library` mode).
pub fn build_codebook(
    runs: &[SequenceRun],
    config: &Config,
    progress: Option<&ProgressFn<'_>>,
) -> Result<Codebook, BatchError> {
    let training: Vec<TrainingSequence> = runs.iter().map(training_sequence).collect();
    let mut codebook = Codebook::train_with_progress(&training, &config.ged, &config.codebook, progress)?;
    // Library file version 2: every reference also keeps its per-frame signatures (metric `signature`).
    for (reference, run) in codebook.references.iter_mut().zip(runs) {
        reference.signatures = run.signatures.clone();
        reference.signature_frames = run.frames.clone();
    }
    codebook.signature = Some(config.signature.clone());
    Ok(codebook)
}

/// Why a library cannot drive the per-frame signature matcher.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SignatureLibraryError {
    /// A version 1 file, or one built without signatures.
    #[error(
        "the library holds no strain signatures (a version 1 file): rebuild it with `strainmatch library build`, \
         or use --set metric=paper"
    )]
    NoSignatures,
    /// Signatures made with other settings than the live run's.
    #[error(
        "the library's signatures were made with other [signature] settings ({library}) than this run's ({run}); \
         use the same settings, or rebuild the library"
    )]
    Settings {
        /// The library's, as TOML-ish text.
        library: String,
        /// The run's.
        run: String,
    },
}

/// Why a stream cannot be matched against a library (see [`match_library`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LibraryMatchError {
    /// The codebook does not suit the `[alignment]` and `[matching]` settings.
    #[error(transparent)]
    Align(#[from] AlignError),
    /// The library's signatures do not suit the `[signature]` settings.
    #[error(transparent)]
    Signatures(#[from] SignatureLibraryError),
}

impl From<LibraryMatchError> for BatchError {
    fn from(e: LibraryMatchError) -> Self {
        match e {
            LibraryMatchError::Align(e) => BatchError::Align(e),
            LibraryMatchError::Signatures(e) => BatchError::Signatures(e),
        }
    }
}

/// Matches `pipeline`'s stream against `codebook` as every command does (live, `segment --library`, the
/// demo): codebook labels on the key frames, and, unless the metric is `paper`, the per-frame signature
/// matcher (whose `match` events then replace the key-frame ones).
pub fn match_library(
    pipeline: &mut Pipeline,
    codebook: Arc<Codebook>,
    config: &Config,
) -> Result<(), LibraryMatchError> {
    if config.metric != Metric::Paper {
        pipeline.set_frame_matcher(matcher_over(shared_signature_references(&codebook, config)?, config));
    }
    pipeline.set_codebook(codebook)?;
    Ok(())
}

/// [`signature_references`] of a shared library, built once per library in this process: every stream (and
/// the cluster's shards) matched against the same `Arc<Codebook>` uses one copy (1 byte per bin and
/// reference frame: 1.9 MB for 2,000 references of 40 frames, which 64 streams would otherwise hold 64
/// times). The cache holds the library weakly, and a library behind an `Arc` with a weak pointer cannot be
/// changed in place (`Arc::get_mut` refuses, `Arc::make_mut` copies), so a hit is always the same,
/// unchanged library.
pub fn shared_signature_references(
    codebook: &Arc<Codebook>,
    config: &Config,
) -> Result<Arc<Vec<SignatureReference>>, SignatureLibraryError> {
    type Entry = (std::sync::Weak<Codebook>, Arc<Vec<SignatureReference>>);
    static CACHE: std::sync::Mutex<Vec<Entry>> = std::sync::Mutex::new(Vec::new());
    // The settings are checked on every call: another configuration may be refused for the same library.
    let built = signature_settings_fit(codebook, config)?;
    let mut cache = CACHE.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    cache.retain(|(weak, _)| weak.strong_count() > 0);
    if let Some((_, refs)) = cache.iter().find(|(weak, _)| weak.as_ptr() == Arc::as_ptr(codebook)) {
        return Ok(refs.clone());
    }
    let refs = built(codebook);
    cache.push((Arc::downgrade(codebook), refs.clone()));
    Ok(refs)
}

/// The per-frame matcher over a library's signatures, for `config` (metric `signature` or `fused`).
pub fn frame_matcher(codebook: &Codebook, config: &Config) -> Result<FrameMatcher, SignatureLibraryError> {
    Ok(matcher_over(signature_references(codebook, config)?, config))
}

/// The per-frame matcher over `references` with `config`'s `[signature]` and `[matching]` settings.
fn matcher_over(references: Arc<Vec<SignatureReference>>, config: &Config) -> FrameMatcher {
    FrameMatcher::new(references, config.signature.live_decay, config.matching.every, config.matching.top)
}

/// A library's signatures as matcher references; refused when they were made differently from `config`'s
/// (the histogram keys must agree; DTW and live keys may differ).
pub fn signature_references(
    codebook: &Codebook,
    config: &Config,
) -> Result<Arc<Vec<SignatureReference>>, SignatureLibraryError> {
    Ok(signature_settings_fit(codebook, config)?(codebook))
}

/// Quantises a library's signatures into matcher references.
type QuantiseLibrary = fn(&Codebook) -> Arc<Vec<SignatureReference>>;

/// Checks that `codebook`'s signatures were made as `config` makes them; then the function that quantises
/// them into matcher references.
fn signature_settings_fit(codebook: &Codebook, config: &Config) -> Result<QuantiseLibrary, SignatureLibraryError> {
    let Some(lib) = &codebook.signature else { return Err(SignatureLibraryError::NoSignatures) };
    let run = &config.signature;
    let key = |s: &SignatureSettings| {
        format!(
            "bins {}, log_min {}, log_max {}, speed {}, lag {}, smoothing {}",
            s.bins, s.log_min, s.log_max, s.speed, s.lag, s.smoothing
        )
    };
    if key(lib) != key(run) {
        return Err(SignatureLibraryError::Settings { library: key(lib), run: key(run) });
    }
    Ok(|codebook| {
        let bins = codebook.signature.as_ref().map_or(0, |s| s.bins);
        Arc::new(
            codebook
                .references
                .iter()
                .map(|r| SignatureReference::new(r.name.clone(), r.signature_frames.clone(), &r.signatures, bins))
                .collect(),
        )
    })
}

/// The signature similarity matrix of segmented sequences (DTW, `signature.band`), in parallel over pairs.
pub fn signature_matrix(runs: &[SequenceRun], config: &Config) -> Vec<Vec<f64>> {
    let n = runs.len();
    let index: Vec<(usize, usize)> = (0..n).flat_map(|a| (a + 1..n).map(move |b| (a, b))).collect();
    let values: Vec<f64> = crate::cluster::map_indexed(index.len(), |i| {
        let (a, b) = index[i];
        dtw_similarity(&runs[a].signatures, &runs[b].signatures, config.signature.band)
    });
    let mut rho = vec![vec![0.0; n]; n];
    for (i, r) in runs.iter().enumerate() {
        rho[i][i] = if r.signatures.is_empty() { 0.0 } else { 1.0 };
    }
    for (&(a, b), &v) in index.iter().zip(&values) {
        rho[a][b] = v;
        rho[b][a] = v;
    }
    rho
}

/// `weight · signature + (1 − weight) · paper`, entry by entry (metric `fused`).
pub fn fuse(signature: &[Vec<f64>], paper: &[Vec<f64>], weight: f64) -> Vec<Vec<f64>> {
    signature
        .iter()
        .zip(paper)
        .map(|(s, p)| s.iter().zip(p).map(|(x, y)| weight * x + (1.0 - weight) * y).collect())
        .collect()
}

/// One aligned pair of key frames, as frames and times of both sequences.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct AlignedKeyFrames {
    /// Frame index in the first sequence.
    pub a_frame: u64,
    /// Its time.
    pub a_time: f64,
    /// Frame index in the second sequence.
    pub b_frame: u64,
    /// Its time.
    pub b_time: f64,
}

/// One pair of the similarity matrix, explained.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct PairReport {
    /// First sequence (index).
    pub a: usize,
    /// Second sequence.
    pub b: usize,
    /// Smith-Waterman score.
    pub delta: f64,
    /// Similarity.
    pub rho: f64,
    /// Gaps inside the alignment.
    pub gaps: usize,
    /// The temporal alignment.
    pub aligned: Vec<AlignedKeyFrames>,
    /// The pair's own centre distances (pairwise mode only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub d: Option<Vec<Vec<f64>>>,
}

/// A sequence's label sequence with its key-frame frames and times.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelledSequence {
    /// Name.
    pub name: String,
    /// Cluster label per key frame (library mode; in pairwise mode each pair has its own labels).
    pub labels: Vec<usize>,
    /// Key-frame frame indices.
    pub frames: Vec<u64>,
    /// Key-frame times.
    pub times: Vec<f64>,
}

/// The similarity matrix over a set of sequences with everything needed to explain it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimilarityReport {
    /// `library` or `pairwise`.
    pub mode: String,
    /// Sequence names, in matrix order.
    pub names: Vec<String>,
    /// ρ.
    pub rho: Vec<Vec<f64>>,
    /// δ (diagonal: self-scores).
    pub delta: Vec<Vec<f64>>,
    /// Per sequence: labels and key frames.
    pub sequences: Vec<LabelledSequence>,
    /// Centre distances D of the library codebook (library mode).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub d: Option<Vec<Vec<f64>>>,
    /// Mean centre distance D̄ (library mode).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub d_bar: Option<f64>,
    /// Every pair `a < b` (for `signature`, `aligned` lists the DTW path's frames; `delta` is its cost).
    pub pairs: Vec<PairReport>,
    /// Metric `fused`: the signature side of every pair (DTW path frames, ρ of the signatures alone).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub signature_pairs: Vec<PairReport>,
}

fn aligned_frames(alignment: &Alignment, a: &ReferenceSequence, b: &ReferenceSequence) -> Vec<AlignedKeyFrames> {
    alignment
        .pairs
        .iter()
        .map(|&(i, j)| AlignedKeyFrames {
            a_frame: a.frames[i],
            a_time: a.times[i],
            b_frame: b.frames[j],
            b_time: b.times[j],
        })
        .collect()
}

fn normalisation(config: &Config) -> Normalisation {
    config.alignment.normalize
}

/// The similarity matrix of segmented sequences under `metric`: `paper` (in `codebook.mode`, `library` or
/// `pairwise`), `signature` (DTW on per-frame signatures; the explanation aligns frames) or `fused`.
pub fn similarity(runs: &[SequenceRun], config: &Config) -> Result<SimilarityReport, BatchError> {
    similarity_with(runs, config, true)
}

/// [`similarity`], with the signature pairs' DTW paths only when `explain` (they are what `--explain`
/// writes, and at n² pairs of tens of aligned frames they dominate memory and, on a cluster, the exchange;
/// the matrices are the same either way).
pub fn similarity_with(runs: &[SequenceRun], config: &Config, explain: bool) -> Result<SimilarityReport, BatchError> {
    match config.metric {
        Metric::Signature => Ok(signature_similarity(runs, config, explain)),
        Metric::Fused => {
            let mut report = paper_similarity(runs, config)?;
            let signature = signature_similarity(runs, config, explain);
            report.rho = fuse(&signature.rho, &report.rho, config.signature.fused_weight);
            for p in &mut report.pairs {
                p.rho = report.rho[p.a][p.b];
            }
            report.mode = format!("fused ({})", report.mode);
            report.signature_pairs = signature.pairs;
            Ok(report)
        }
        Metric::Paper => paper_similarity(runs, config),
    }
}

/// The signature similarity, with every pair's DTW path as aligned frames when `explain`.
fn signature_similarity(runs: &[SequenceRun], config: &Config, explain: bool) -> SimilarityReport {
    let n = runs.len();
    let band = config.signature.band;
    let index: Vec<(usize, usize)> = (0..n).flat_map(|a| (a + 1..n).map(move |b| (a, b))).collect();
    let pairs: Vec<PairReport> = crate::cluster::map_indexed(index.len(), |i| {
        let (a, b) = index[i];
        let (ra, rb) = (&runs[a], &runs[b]);
        let path = dtw_path(&ra.signatures, &rb.signatures, band);
        let time = |r: &SequenceRun, i: usize| r.frames[i] as f64 / config.input.fps;
        PairReport {
            a,
            b,
            delta: path.cost,
            rho: rho_from_cost(path.cost, ra.signatures.len(), rb.signatures.len()),
            gaps: 0,
            aligned: path
                .pairs
                .iter()
                .take(if explain { usize::MAX } else { 0 })
                .map(|&(i, j)| AlignedKeyFrames {
                    a_frame: ra.frames[i],
                    a_time: time(ra, i),
                    b_frame: rb.frames[j],
                    b_time: time(rb, j),
                })
                .collect(),
            d: None,
        }
    });
    let mut rho = vec![vec![0.0; n]; n];
    let mut delta = vec![vec![0.0; n]; n];
    for (i, r) in runs.iter().enumerate() {
        rho[i][i] = if r.signatures.is_empty() { 0.0 } else { 1.0 };
    }
    for p in &pairs {
        rho[p.a][p.b] = p.rho;
        rho[p.b][p.a] = p.rho;
        delta[p.a][p.b] = p.delta;
        delta[p.b][p.a] = p.delta;
    }
    SimilarityReport {
        mode: "signature".into(),
        names: runs.iter().map(|r| r.name.clone()).collect(),
        rho,
        delta,
        sequences: runs
            .iter()
            .map(|r| LabelledSequence {
                name: r.name.clone(),
                labels: Vec::new(),
                frames: r.frames.clone(),
                times: r.frames.iter().map(|&f| f as f64 / config.input.fps).collect(),
            })
            .collect(),
        d: None,
        d_bar: None,
        pairs,
        signature_pairs: Vec::new(),
    }
}

/// The paper's similarity matrix, in `codebook.mode` (`library` or `pairwise`).
fn paper_similarity(runs: &[SequenceRun], config: &Config) -> Result<SimilarityReport, BatchError> {
    let embeddings = config.alignment.symbols == SymbolKind::Embeddings;
    let names: Vec<String> = runs.iter().map(|r| r.name.clone()).collect();
    let n = runs.len();
    if config.codebook.mode == CodebookMode::Pairwise {
        let training: Vec<TrainingSequence> = runs.iter().map(training_sequence).collect();
        let index: Vec<(usize, usize)> = (0..n).flat_map(|a| (a + 1..n).map(move |b| (a, b))).collect();
        let pairs: Vec<PairReport> = crate::cluster::map_results(index.len(), |i| -> Result<PairReport, BatchError> {
            let (a, b) = index[i];
            let cb = train_pair(&training[a], &training[b], &config.ged, &config.codebook)?;
            let scoring = Scoring::from_settings(&cb.centres, &config.alignment)?;
            let (ra, rb) = (&cb.references[0], &cb.references[1]);
            let (sa, sb) = (reference_symbols(ra, embeddings), reference_symbols(rb, embeddings));
            let al = align_symbols(&sa, &sb, &scoring);
            let (da, db) = (self_score(&sa, &scoring), self_score(&sb, &scoring));
            let rho = normalisation(config).rho(al.score, da, sa.len(), db, sb.len());
            Ok(PairReport {
                a,
                b,
                delta: al.score,
                rho,
                gaps: al.gaps,
                aligned: aligned_frames(&al, ra, rb),
                d: Some(cb.d.clone()),
            })
        })
        .into_iter()
        .collect::<Result<_, _>>()?;
        let mut rho = vec![vec![0.0; n]; n];
        let mut delta = vec![vec![0.0; n]; n];
        for (i, t) in training.iter().enumerate() {
            rho[i][i] = if t.graphs.is_empty() { 0.0 } else { 1.0 };
        }
        for p in &pairs {
            rho[p.a][p.b] = p.rho;
            rho[p.b][p.a] = p.rho;
            delta[p.a][p.b] = p.delta;
            delta[p.b][p.a] = p.delta;
        }
        let sequences = training
            .iter()
            .map(|t| LabelledSequence {
                name: t.name.clone(),
                labels: Vec::new(),
                frames: t.frames.clone(),
                times: t.times.clone(),
            })
            .collect();
        return Ok(SimilarityReport {
            mode: "pairwise".into(),
            names,
            rho,
            delta,
            sequences,
            d: None,
            d_bar: None,
            pairs,
            signature_pairs: Vec::new(),
        });
    }
    let codebook = build_codebook(runs, config, None)?;
    let scoring = Scoring::from_settings(&codebook.centres, &config.alignment)?;
    let symbols: Vec<Vec<Symbol>> = codebook.references.iter().map(|r| reference_symbols(r, embeddings)).collect();
    let m = similarity_matrix(&symbols, &names, &scoring, normalisation(config))?;
    let pairs = m
        .pairs
        .iter()
        .map(|p| PairReport {
            a: p.a,
            b: p.b,
            delta: p.delta,
            rho: p.rho,
            gaps: p.alignment.gaps,
            aligned: aligned_frames(&p.alignment, &codebook.references[p.a], &codebook.references[p.b]),
            d: None,
        })
        .collect();
    let sequences = codebook
        .references
        .iter()
        .map(|r| LabelledSequence {
            name: r.name.clone(),
            labels: r.labels.clone(),
            frames: r.frames.clone(),
            times: r.times.clone(),
        })
        .collect();
    Ok(SimilarityReport {
        mode: "library".into(),
        names,
        rho: m.rho,
        delta: m.delta,
        sequences,
        d: Some(codebook.d.clone()),
        d_bar: Some(codebook.d_bar),
        pairs,
        signature_pairs: Vec::new(),
    })
}
