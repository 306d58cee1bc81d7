//! The codebook (paper 5.1, DESIGN §2.7): key-frame graphs → GED embedding against prototypes → PCA →
//! nearest k-means centre. [`Codebook::train`] builds one from reference sequences; [`Codebook::label`]
//! labels a new graph; the JSON file format and its validation are in [`mod@file`].
//!
//! This module owns training and labelling. It does not align label sequences (that is
//! [`crate::align`], which reads [`Codebook::d`], [`Codebook::d_bar`] and the reference sequences), and
//! it does no I/O except [`Codebook::save`] and [`Codebook::load`].

pub mod embed;
pub mod file;
pub mod kmeans;
pub mod pca;

use serde::{Deserialize, Serialize};

use crate::config::{CodebookSettings, GedSettings};
use crate::graph::KeyFrameGraph;
use crate::graph::ged::{CacheStats, Ged, GedError, GraphSet, ProgressFn};
use pca::{Components, Pca, PcaError};

pub use file::{FORMAT, VERSION};

/// A problem training, loading or saving a codebook.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CodebookError {
    /// No training sequence has a key-frame graph.
    #[error("no key-frame graphs to train on: every training sequence is empty (give sequences with motion)")]
    EmptyTraining,
    /// A training sequence's `graphs`, `frames` and `times` differ in length.
    #[error(
        "training sequence {name:?}: {graphs} graphs but {frames} frame indices and {times} times (one each per key frame)"
    )]
    SequenceLengths {
        /// Sequence name.
        name: String,
        /// Number of graphs.
        graphs: usize,
        /// Number of frame indices.
        frames: usize,
        /// Number of times.
        times: usize,
    },
    /// A `[ged]` setting is invalid.
    #[error(transparent)]
    Ged(#[from] GedError),
    /// A `[codebook]` setting is invalid.
    #[error("codebook setting: {0}")]
    Settings(String),
    /// PCA failed.
    #[error(transparent)]
    Pca(#[from] PcaError),
    /// The file could not be read or written.
    #[error("library {path}: {reason}")]
    Io {
        /// File path.
        path: String,
        /// OS error text.
        reason: String,
    },
    /// The text is not JSON or does not have the codebook's fields.
    #[error("library {origin}: not a valid library file (from `strainmatch library build`): {reason}")]
    Json {
        /// File path or `(string)`.
        origin: String,
        /// Parser message (names the field, line and column).
        reason: String,
    },
    /// The `"format"` field is not `strainmatch-codebook`.
    #[error(
        "library {origin}: \"format\" is {found:?}, expected \"strainmatch-codebook\" (is this a library file from `strainmatch library build`?)"
    )]
    Format {
        /// File path or `(string)`.
        origin: String,
        /// What the file says.
        found: String,
    },
    /// The `"version"` field is not one this build reads.
    #[error(
        "library {origin}: version {found} is not supported (this build reads version {supported}); rebuild it with `strainmatch library build`"
    )]
    Version {
        /// File path or `(string)`.
        origin: String,
        /// What the file says.
        found: u64,
        /// What this build reads.
        supported: u64,
    },
    /// Sizes or values that do not fit together.
    #[error("library {origin}: {what}; the file is damaged or was edited: rebuild it with `strainmatch library build`")]
    Inconsistent {
        /// File path or `(string)`.
        origin: String,
        /// The first inconsistency found.
        what: String,
    },
}

/// One reference motion for training: its key-frame graphs with their frame indices and times.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingSequence {
    /// Name (the folder name for a directory of frames).
    pub name: String,
    /// Key-frame graphs in time order.
    pub graphs: Vec<KeyFrameGraph>,
    /// Frame index of each key frame.
    pub frames: Vec<u64>,
    /// Time in seconds of each key frame.
    pub times: Vec<f64>,
}

/// A reference motion in the codebook: its label sequence and what alignment needs to report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceSequence {
    /// Name.
    pub name: String,
    /// Cluster label of each key frame.
    pub labels: Vec<usize>,
    /// Frame index of each key frame.
    pub frames: Vec<u64>,
    /// Time of each key frame.
    pub times: Vec<f64>,
    /// Projected embedding of each key frame (for alignment over embeddings).
    pub embeddings: Vec<Vec<f64>>,
    /// Strain signature of every frame (library file version 2; empty in version 1 files).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub signatures: Vec<Vec<f64>>,
    /// Frame index of each signature.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub signature_frames: Vec<u64>,
}

/// The label of one graph.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphLabel {
    /// Index of the nearest centre.
    pub label: usize,
    /// Euclidean distance to that centre in the projected space.
    pub distance: f64,
    /// Projected embedding.
    pub embedding: Vec<f64>,
}

/// What training saw and computed (kept in the file for reports).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainingStats {
    /// Training key-frame graphs.
    pub graphs: usize,
    /// Isomorphism classes among them.
    pub distinct_graphs: usize,
    /// The distance cache of the embedding.
    pub cache: CacheStats,
}

/// Distances from new graphs to the prototypes, computed once per distinct prototype.
#[derive(Debug, Clone)]
struct Engine {
    ged: Ged,
    /// Distinct prototypes.
    set: GraphSet,
    /// Class in `set` of each prototype column.
    column_class: Vec<usize>,
}

impl Engine {
    fn new(ged: &GedSettings, prototypes: &[KeyFrameGraph]) -> Result<Self, GedError> {
        let ged = Ged::new(ged)?;
        let mut set = GraphSet::new();
        let column_class = prototypes.iter().map(|g| set.insert(g)).collect();
        Ok(Self { ged, set, column_class })
    }

    /// Distances of `g` to every prototype column.
    fn embedding(&self, g: &KeyFrameGraph) -> Vec<f64> {
        let per_class: Vec<f64> = match self.set.find(g) {
            Some(p) => (0..self.set.len()).map(|q| self.set.class_distance(&self.ged, p, q).0).collect(),
            None => {
                let (c, h) = crate::graph::ged::compact_and_hash(g);
                (0..self.set.len()).map(|q| self.set.distance_to(&self.ged, &c, h, q)).collect()
            }
        };
        self.column_class.iter().map(|&q| per_class[q]).collect()
    }
}

/// A trained codebook. Fields are public for reading; build one with [`Codebook::train`] or
/// [`Codebook::load`], which keep them consistent.
#[derive(Debug, Clone)]
pub struct Codebook {
    /// The GED settings every distance of this codebook uses (cost model, method, normalize, refine).
    pub ged: GedSettings,
    /// The codebook settings it was trained with.
    pub settings: CodebookSettings,
    /// Prototype graphs, one per embedding dimension.
    pub prototypes: Vec<KeyFrameGraph>,
    /// PCA of the training embeddings.
    pub pca: Pca,
    /// k-means centres in the projected space (K of them).
    pub centres: Vec<Vec<f64>>,
    /// `d[k][l] = ‖c_k − c_l‖₂`.
    pub d: Vec<Vec<f64>>,
    /// Mean of all K² entries of `d`.
    pub d_bar: f64,
    /// The training sequences as label sequences.
    pub references: Vec<ReferenceSequence>,
    /// What training saw.
    pub training: TrainingStats,
    engine: Engine,
    /// The signature settings the references' signatures were made with (`None`: no signatures, e.g. a
    /// version 1 file).
    pub signature: Option<crate::config::SignatureSettings>,
}

impl PartialEq for Codebook {
    fn eq(&self, o: &Self) -> bool {
        self.ged == o.ged
            && self.settings == o.settings
            && self.prototypes == o.prototypes
            && self.pca == o.pca
            && self.centres == o.centres
            && self.d == o.d
            && self.d_bar.to_bits() == o.d_bar.to_bits()
            && self.references == o.references
            && self.training == o.training
            && self.signature == o.signature
    }
}

/// Centre distances and their mean.
fn centre_distances(centres: &[Vec<f64>]) -> (Vec<Vec<f64>>, f64) {
    let d: Vec<Vec<f64>> =
        centres.iter().map(|a| centres.iter().map(|b| kmeans::squared_distance(a, b).sqrt()).collect()).collect();
    let k = centres.len();
    let sum: f64 = d.iter().flatten().sum();
    (d, if k == 0 { 0.0 } else { sum / (k * k) as f64 })
}

fn check_settings(cb: &CodebookSettings) -> Result<(), CodebookError> {
    if cb.k == 0 {
        return Err(CodebookError::Settings("codebook.k must be >= 1".into()));
    }
    if cb.pca_components == 0 && !(cb.pca_variance > 0.0 && cb.pca_variance <= 1.0) {
        return Err(CodebookError::Settings(format!("codebook.pca_variance = {} must be in (0, 1]", cb.pca_variance)));
    }
    Ok(())
}

impl Codebook {
    /// Trains a codebook on `training` (DESIGN §2.7): embedding, PCA, k-means, label sequences.
    pub fn train(
        training: &[TrainingSequence],
        ged: &GedSettings,
        cb: &CodebookSettings,
    ) -> Result<Codebook, CodebookError> {
        Self::train_with_progress(training, ged, cb, None)
    }

    /// [`Codebook::train`] with a progress callback `(done, total)` over the distance computations
    /// (called from worker threads).
    pub fn train_with_progress(
        training: &[TrainingSequence],
        ged: &GedSettings,
        cb: &CodebookSettings,
        progress: Option<&ProgressFn<'_>>,
    ) -> Result<Codebook, CodebookError> {
        check_settings(cb)?;
        let engine_ged = Ged::new(ged)?;
        for s in training {
            if s.graphs.len() != s.frames.len() || s.graphs.len() != s.times.len() {
                return Err(CodebookError::SequenceLengths {
                    name: s.name.clone(),
                    graphs: s.graphs.len(),
                    frames: s.frames.len(),
                    times: s.times.len(),
                });
            }
        }
        let graphs: Vec<&KeyFrameGraph> = training.iter().flat_map(|s| s.graphs.iter()).collect();
        if graphs.is_empty() {
            return Err(CodebookError::EmptyTraining);
        }
        let emb = embed::embed_training(&graphs, &engine_ged, cb.prototypes, cb.prototype_cap, cb.seed, progress);
        let weights: Vec<f64> = (0..emb.set.len()).map(|c| emb.set.multiplicity(c) as f64).collect();
        let components = if cb.pca_components > 0 {
            Components::Count(cb.pca_components)
        } else {
            Components::Variance(cb.pca_variance)
        };
        let pca = Pca::fit_grouped(&emb.rows, &weights, &emb.column_group, components)?;
        // Project each class through the full-dimensional embedding, exactly as `embed` does later.
        let projected: Vec<Vec<f64>> = emb
            .rows
            .iter()
            .map(|row| pca.project(&emb.column_group.iter().map(|&g| row[g]).collect::<Vec<f64>>()))
            .collect();
        let clustering = kmeans::kmeans(&projected, &weights, cb.k, cb.restarts, cb.seed);
        let centres = clustering.centres;
        let (d, d_bar) = centre_distances(&centres);
        let mut references = Vec::with_capacity(training.len());
        let mut next = 0usize;
        for s in training {
            let classes = &emb.class_of[next..next + s.graphs.len()];
            next += s.graphs.len();
            references.push(ReferenceSequence {
                name: s.name.clone(),
                labels: classes.iter().map(|&c| kmeans::nearest(&centres, &projected[c]).0).collect(),
                frames: s.frames.clone(),
                times: s.times.clone(),
                embeddings: classes.iter().map(|&c| projected[c].clone()).collect(),
                signatures: Vec::new(),
                signature_frames: Vec::new(),
            });
        }
        let prototypes: Vec<KeyFrameGraph> = emb.prototype_graphs.iter().map(|&i| graphs[i].clone()).collect();
        let engine = Engine::new(ged, &prototypes)?;
        Ok(Codebook {
            ged: ged.clone(),
            settings: cb.clone(),
            prototypes,
            pca,
            centres,
            d,
            d_bar,
            references,
            training: TrainingStats { graphs: graphs.len(), distinct_graphs: emb.set.len(), cache: emb.stats },
            signature: None,
            engine,
        })
    }

    /// Number of clusters K (may be below `codebook.k` when training had fewer distinct points).
    pub fn k(&self) -> usize {
        self.centres.len()
    }

    /// The distances of `g` to every prototype (the unprojected embedding).
    pub fn raw_embedding(&self, g: &KeyFrameGraph) -> Vec<f64> {
        self.engine.embedding(g)
    }

    /// The projected embedding of `g` (length = kept PCA components).
    pub fn embed(&self, g: &KeyFrameGraph) -> Vec<f64> {
        self.pca.project(&self.engine.embedding(g))
    }

    /// The label of `g`: its nearest centre in the projected space.
    pub fn label(&self, g: &KeyFrameGraph) -> GraphLabel {
        let embedding = self.embed(g);
        let (label, distance) = kmeans::nearest(&self.centres, &embedding);
        GraphLabel { label, distance, embedding }
    }
}

/// Pairwise mode (paper 5.1): a codebook over the union of two sequences.
pub fn train_pair(
    a: &TrainingSequence,
    b: &TrainingSequence,
    ged: &GedSettings,
    cb: &CodebookSettings,
) -> Result<Codebook, CodebookError> {
    Codebook::train(&[a.clone(), b.clone()], ged, cb)
}
