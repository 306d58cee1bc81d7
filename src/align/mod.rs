//! Alignment of key-frame symbol sequences (paper 5.2 and 6, DESIGN §2.8): the affinity between symbols,
//! Smith-Waterman with traceback ([`sw`]), the similarity ρ and the batch similarity matrix
//! ([`mod@similarity`]), and the sliding live matcher ([`live`]).
//!
//! This module owns the *scoring* of two key frames: either by their k-means labels through the affinity
//! matrix `A = D̄ − D` ([`Affinity`], the paper), or by the distance between their projected embeddings
//! (`D̄ − ‖x − y‖₂`, [`EmbeddingScoring`], DESIGN §2.9 `alignment.symbols = "embeddings"`). It does not
//! compute labels or embeddings (that is the codebook's job) and does no I/O.
//!
//! ```
//! use strainmatch::align::{Affinity, LiveMatcher, LiveReference, Scoring, Symbol};
//!
//! let centres = vec![vec![0.0, 0.0], vec![1.0, 0.0], vec![0.0, 2.0]];
//! let scoring = Scoring::Labels(Affinity::from_centres(&centres)?);
//! let labels = |xs: &[u32]| xs.iter().map(|&x| Symbol::Label(x)).collect::<Vec<_>>();
//! let references = vec![
//!     LiveReference { name: "walk".into(), symbols: labels(&[0, 1, 0, 1, 0, 1]) },
//!     LiveReference { name: "jump".into(), symbols: labels(&[2, 2, 1, 2, 2, 1]) },
//! ];
//! let mut matcher = LiveMatcher::new(references, scoring, 4, 1)?;
//! let mut update = None;
//! for x in [2, 2, 1, 2] {
//!     update = Some(matcher.push(Symbol::Label(x))?);
//! }
//! let best = &update.unwrap().best[0];
//! assert_eq!(best.name, "jump");
//! assert_eq!((best.live_span, best.ref_span), ((0, 3), (0, 3)));
//! # Ok::<(), strainmatch::align::AlignError>(())
//! ```

use serde::{Deserialize, Serialize};

pub mod dtw;
pub mod frame_match;
pub mod live;
pub mod similarity;
pub mod sw;

pub use live::{LiveMatcher, LiveReference, MatchUpdate, RefScore};
pub use similarity::{Normalisation, align_symbols, self_score};
pub use similarity::{PairAlignment, SimilarityMatrix, similarity, similarity_matrix};
pub use sw::{Alignment, smith_waterman, smith_waterman_score};

/// The paper's gap coefficient β (ε = β·D̄).
pub const DEFAULT_BETA: f64 = 1.0 / 6.0;

/// An alignment input problem. Every message names the offending element and says how to fix it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AlignError {
    /// `Affinity::from_centres` or `EmbeddingScoring::from_centres` got no centres.
    #[error("no cluster centres: the codebook must hold at least one centre to build an affinity")]
    NoCentres,
    /// Centres (or embeddings) of different dimensions.
    #[error(
        "centre {index} has {found} coordinates, centre 0 has {expected}: all centres must have the same dimension"
    )]
    CentreDimension {
        /// Index of the offending centre.
        index: usize,
        /// Dimension of centre 0.
        expected: usize,
        /// Dimension found.
        found: usize,
    },
    /// A value that must be finite is not.
    #[error("{what} is not finite ({value}): check the codebook or the configuration that produced it")]
    NotFinite {
        /// Which value (e.g. `centre 2 coordinate 0`, `affinity[1][3]`).
        what: String,
        /// The value.
        value: f64,
    },
    /// A matrix whose size is not K×K.
    #[error("affinity matrix for K = {k} symbols needs {} entries, got {len}", k * k)]
    MatrixSize {
        /// Number of symbols.
        k: usize,
        /// Number of entries given.
        len: usize,
    },
    /// A negative or non-finite gap penalty.
    #[error("gap penalty {0} must be a finite number >= 0 (it is beta * mean distance; check alignment.beta)")]
    BadGap(f64),
    /// A negative or non-finite mean distance.
    #[error("mean distance {0} must be a finite number >= 0")]
    BadMeanDistance(f64),
    /// A cluster label that the affinity does not cover.
    #[error(
        "{sequence}: key frame {position} has label {label}, but the affinity covers labels 0..{k}: use the codebook that labelled it"
    )]
    LabelOutOfRange {
        /// Sequence name.
        sequence: String,
        /// Key-frame position in the sequence.
        position: usize,
        /// The label.
        label: u32,
        /// Number of labels of the affinity.
        k: usize,
    },
    /// An embedding of the wrong dimension.
    #[error("{sequence}: key frame {position} has an embedding of {found} coordinates, the scoring expects {expected}")]
    EmbeddingDimension {
        /// Sequence name.
        sequence: String,
        /// Key-frame position in the sequence.
        position: usize,
        /// Expected dimension.
        expected: usize,
        /// Dimension found.
        found: usize,
    },
    /// A label where an embedding is expected, or the other way round.
    #[error("{sequence}: key frame {position} is {found}, but the scoring aligns {expected} (alignment.symbols)")]
    SymbolKind {
        /// Sequence name.
        sequence: String,
        /// Key-frame position in the sequence.
        position: usize,
        /// "labels" or "embeddings".
        expected: &'static str,
        /// "a label" or "an embedding".
        found: &'static str,
    },
    /// A non-finite embedding coordinate.
    #[error("{sequence}: key frame {position} has a non-finite embedding coordinate {coordinate}")]
    EmbeddingNotFinite {
        /// Sequence name.
        sequence: String,
        /// Key-frame position in the sequence.
        position: usize,
        /// Coordinate index.
        coordinate: usize,
    },
    /// A deserialised live matcher whose parts do not fit together.
    #[error("live matcher state is inconsistent: {0}; the checkpoint is damaged or from another version")]
    BadState(String),
}

/// One key frame as the aligner sees it: a k-means label, or a projected embedding.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Symbol {
    /// Index of the nearest k-means centre (the paper's cluster label).
    Label(u32),
    /// The key frame's embedding projected on the PCA basis.
    Embedding(Vec<f64>),
}

/// The paper's affinity between cluster labels: `A[k][l] = D̄ − D[k][l]`, with the linear gap `ε`.
///
/// Invariant (checked on construction and deserialisation): `values` has `k²` finite entries and `gap` is
/// finite and `>= 0`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "AffinityRaw")]
pub struct Affinity {
    k: usize,
    values: Vec<f64>,
    distances: Option<Vec<f64>>,
    mean_distance: Option<f64>,
    gap: f64,
}

#[derive(Deserialize)]
struct AffinityRaw {
    k: usize,
    values: Vec<f64>,
    distances: Option<Vec<f64>>,
    mean_distance: Option<f64>,
    gap: f64,
}

impl TryFrom<AffinityRaw> for Affinity {
    type Error = AlignError;
    fn try_from(r: AffinityRaw) -> Result<Self, AlignError> {
        let mut a = Affinity::from_matrix(r.k, r.values, r.gap)?;
        if let Some(d) = &r.distances
            && d.len() != r.k * r.k
        {
            return Err(AlignError::MatrixSize { k: r.k, len: d.len() });
        }
        a.distances = r.distances;
        a.mean_distance = r.mean_distance;
        Ok(a)
    }
}

fn check_finite(what: impl FnOnce() -> String, value: f64) -> Result<(), AlignError> {
    if value.is_finite() { Ok(()) } else { Err(AlignError::NotFinite { what: what(), value }) }
}

fn check_gap(gap: f64) -> Result<(), AlignError> {
    if gap.is_finite() && gap >= 0.0 { Ok(()) } else { Err(AlignError::BadGap(gap)) }
}

/// Checks that the centres are non-empty, of one dimension and finite.
fn check_centres(centres: &[Vec<f64>]) -> Result<(), AlignError> {
    let first = centres.first().ok_or(AlignError::NoCentres)?;
    for (index, c) in centres.iter().enumerate() {
        if c.len() != first.len() {
            return Err(AlignError::CentreDimension { index, expected: first.len(), found: c.len() });
        }
        for (t, &x) in c.iter().enumerate() {
            check_finite(|| format!("centre {index} coordinate {t}"), x)?;
        }
    }
    Ok(())
}

/// `‖x − y‖₂`.
fn euclidean(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt()
}

/// Mean of the `K²` pairwise distances between centres (the paper's `D̄`), and the distances row-major.
fn centre_distances(centres: &[Vec<f64>]) -> (Vec<f64>, f64) {
    let k = centres.len();
    let mut d = vec![0.0; k * k];
    for i in 0..k {
        for j in 0..k {
            d[i * k + j] = euclidean(&centres[i], &centres[j]);
        }
    }
    let mean = d.iter().sum::<f64>() / (k * k) as f64;
    (d, mean)
}

impl Affinity {
    /// The paper's affinity from k-means centres: `D[k][l] = ‖c_k − c_l‖₂`, `D̄` the mean of all `K²`
    /// entries, `A = D̄ − D`, gap `ε = β·D̄` with the paper's `β = 1/6` (change it with [`Affinity::with_beta`]).
    pub fn from_centres(centres: &[Vec<f64>]) -> Result<Self, AlignError> {
        check_centres(centres)?;
        let (d, mean) = centre_distances(centres);
        Self::from_distances(centres.len(), d, mean, DEFAULT_BETA)
    }

    /// The hook for a robust variant: `A = m − D` and `ε = β·m` for a distance matrix `D` (K×K, row-major)
    /// and a chosen reference distance `m` (the paper's mean, or e.g. a median or trimmed mean).
    pub fn from_distances(k: usize, distances: Vec<f64>, mean_distance: f64, beta: f64) -> Result<Self, AlignError> {
        if distances.len() != k * k {
            return Err(AlignError::MatrixSize { k, len: distances.len() });
        }
        if !(mean_distance.is_finite() && mean_distance >= 0.0) {
            return Err(AlignError::BadMeanDistance(mean_distance));
        }
        let values = distances.iter().map(|d| mean_distance - d).collect();
        let mut a = Self::from_matrix(k, values, beta * mean_distance)?;
        a.distances = Some(distances);
        a.mean_distance = Some(mean_distance);
        Ok(a)
    }

    /// An arbitrary affinity matrix (K×K, row-major, `values[k * K + l]` scores label `k` against label `l`)
    /// with gap penalty `gap`. The matrix need not be symmetric.
    pub fn from_matrix(k: usize, values: Vec<f64>, gap: f64) -> Result<Self, AlignError> {
        if values.len() != k * k {
            return Err(AlignError::MatrixSize { k, len: values.len() });
        }
        for (i, &v) in values.iter().enumerate() {
            check_finite(|| format!("affinity[{}][{}]", i / k.max(1), i % k.max(1)), v)?;
        }
        check_gap(gap)?;
        Ok(Self { k, values, distances: None, mean_distance: None, gap })
    }

    /// The same affinity with gap `ε = β·D̄`. Without a known `D̄` (built by [`Affinity::from_matrix`]) the
    /// gap is left unchanged.
    pub fn with_beta(mut self, beta: f64) -> Result<Self, AlignError> {
        if let Some(m) = self.mean_distance {
            check_gap(beta * m)?;
            self.gap = beta * m;
        }
        Ok(self)
    }

    /// Number of labels K.
    pub fn k(&self) -> usize {
        self.k
    }

    /// `A[k][l]`; `None` outside `0..K`.
    pub fn get(&self, k: usize, l: usize) -> Option<f64> {
        (k < self.k && l < self.k).then(|| self.values[k * self.k + l])
    }

    /// The gap penalty ε.
    pub fn gap(&self) -> f64 {
        self.gap
    }

    /// `D̄`, when the affinity was built from centres or distances.
    pub fn mean_distance(&self) -> Option<f64> {
        self.mean_distance
    }

    /// The distance matrix `D` as rows (for the explain file), when known.
    pub fn distance_rows(&self) -> Option<Vec<Vec<f64>>> {
        self.distances.as_ref().map(|d| d.chunks(self.k.max(1)).map(<[f64]>::to_vec).collect())
    }

    /// The affinity matrix as rows.
    pub fn rows(&self) -> Vec<Vec<f64>> {
        self.values.chunks(self.k.max(1)).map(<[f64]>::to_vec).collect()
    }

    /// Row-major values (`k * K + l`).
    pub(crate) fn values(&self) -> &[f64] {
        &self.values
    }

    /// True when every diagonal entry is `>= 0` and `A[k][l] <= min(A[k][k], A[l][l])`: then the
    /// self-alignment score of any sequence is the sum of its diagonal affinities (the paper's `n·D̄`).
    fn diagonal_dominant(&self) -> bool {
        let k = self.k;
        (0..k).all(|i| {
            let aii = self.values[i * k + i];
            aii >= 0.0 && (0..k).all(|j| self.values[i * k + j] <= aii.min(self.values[j * k + j]))
        })
    }
}

/// Scoring of key frames by their projected embeddings: `A(x, y) = D̄ − ‖x − y‖₂`, gap `ε = β·D̄`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "EmbeddingScoringRaw")]
pub struct EmbeddingScoring {
    dim: usize,
    mean_distance: f64,
    gap: f64,
}

#[derive(Deserialize)]
struct EmbeddingScoringRaw {
    dim: usize,
    mean_distance: f64,
    gap: f64,
}

impl TryFrom<EmbeddingScoringRaw> for EmbeddingScoring {
    type Error = AlignError;
    fn try_from(r: EmbeddingScoringRaw) -> Result<Self, AlignError> {
        let mut s = EmbeddingScoring::new(r.dim, r.mean_distance, 0.0)?;
        check_gap(r.gap)?;
        s.gap = r.gap;
        Ok(s)
    }
}

impl EmbeddingScoring {
    /// Embeddings of `dim` coordinates, the given reference distance `D̄` (a constant) and gap `β·D̄`.
    pub fn new(dim: usize, mean_distance: f64, beta: f64) -> Result<Self, AlignError> {
        if !(mean_distance.is_finite() && mean_distance >= 0.0) {
            return Err(AlignError::BadMeanDistance(mean_distance));
        }
        check_gap(beta * mean_distance)?;
        Ok(Self { dim, mean_distance, gap: beta * mean_distance })
    }

    /// `D̄` = the mean pairwise distance between the codebook centres (all `K²` pairs), gap `β·D̄`.
    pub fn from_centres(centres: &[Vec<f64>], beta: f64) -> Result<Self, AlignError> {
        check_centres(centres)?;
        let (_, mean) = centre_distances(centres);
        Self::new(centres[0].len(), mean, beta)
    }

    /// Embedding dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// `D̄`.
    pub fn mean_distance(&self) -> f64 {
        self.mean_distance
    }

    /// The gap penalty ε.
    pub fn gap(&self) -> f64 {
        self.gap
    }
}

/// How two key frames score against each other: by label affinity or by embedding distance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scoring {
    /// Cluster labels through an affinity matrix (`alignment.symbols = "clusters"`, the paper).
    Labels(Affinity),
    /// Projected embeddings (`alignment.symbols = "embeddings"`).
    Embeddings(EmbeddingScoring),
}

impl Scoring {
    /// The scoring `[alignment]` asks for over a codebook's k-means `centres`: `symbols = "clusters"` gives
    /// [`Affinity::from_centres`] with gap `beta·D̄`, `"embeddings"` gives [`EmbeddingScoring::from_centres`].
    pub fn from_settings(
        centres: &[Vec<f64>],
        settings: &crate::config::AlignmentSettings,
    ) -> Result<Self, AlignError> {
        if settings.symbols == crate::config::SymbolKind::Embeddings {
            Ok(Scoring::Embeddings(EmbeddingScoring::from_centres(centres, settings.beta)?))
        } else {
            Ok(Scoring::Labels(Affinity::from_centres(centres)?.with_beta(settings.beta)?))
        }
    }

    /// The gap penalty ε.
    pub fn gap(&self) -> f64 {
        match self {
            Scoring::Labels(a) => a.gap(),
            Scoring::Embeddings(e) => e.gap(),
        }
    }

    /// Checks that every symbol of `symbols` (a sequence called `sequence` in messages) can be scored.
    pub fn check(&self, sequence: &str, symbols: &[Symbol]) -> Result<(), AlignError> {
        for (position, s) in symbols.iter().enumerate() {
            self.check_symbol(sequence, position, s)?;
        }
        Ok(())
    }

    /// Checks one symbol (see [`Scoring::check`]).
    pub fn check_symbol(&self, sequence: &str, position: usize, symbol: &Symbol) -> Result<(), AlignError> {
        let kind = |expected, found| AlignError::SymbolKind { sequence: sequence.into(), position, expected, found };
        match (self, symbol) {
            (Scoring::Labels(a), Symbol::Label(label)) => {
                if (*label as usize) < a.k() {
                    Ok(())
                } else {
                    Err(AlignError::LabelOutOfRange { sequence: sequence.into(), position, label: *label, k: a.k() })
                }
            }
            (Scoring::Embeddings(e), Symbol::Embedding(x)) => {
                if x.len() != e.dim() {
                    return Err(AlignError::EmbeddingDimension {
                        sequence: sequence.into(),
                        position,
                        expected: e.dim(),
                        found: x.len(),
                    });
                }
                match x.iter().position(|v| !v.is_finite()) {
                    Some(coordinate) => {
                        Err(AlignError::EmbeddingNotFinite { sequence: sequence.into(), position, coordinate })
                    }
                    None => Ok(()),
                }
            }
            (Scoring::Labels(_), Symbol::Embedding(_)) => Err(kind("labels", "an embedding")),
            (Scoring::Embeddings(_), Symbol::Label(_)) => Err(kind("embeddings", "a label")),
        }
    }

    /// The affinity of two key frames. Symbols that [`Scoring::check`] would reject score `−∞` (they never
    /// align), so that this never panics.
    pub fn score(&self, a: &Symbol, b: &Symbol) -> f64 {
        match (self, a, b) {
            (Scoring::Labels(aff), Symbol::Label(x), Symbol::Label(y)) => {
                aff.get(*x as usize, *y as usize).unwrap_or(f64::NEG_INFINITY)
            }
            (Scoring::Embeddings(e), Symbol::Embedding(x), Symbol::Embedding(y))
                if x.len() == e.dim && y.len() == e.dim =>
            {
                e.mean_distance - euclidean(x, y)
            }
            _ => f64::NEG_INFINITY,
        }
    }

    /// True when the self-alignment score of any sequence is the sum of its symbols' self-affinities
    /// (so it can be kept incrementally in O(1)): embeddings always, labels when the affinity's diagonal
    /// dominates (always for an affinity built from centres).
    pub fn self_score_is_diagonal(&self) -> bool {
        match self {
            Scoring::Labels(a) => a.diagonal_dominant(),
            Scoring::Embeddings(_) => true,
        }
    }
}
