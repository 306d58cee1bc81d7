//! The similarity ρ of two sequences from their Smith-Waterman scores (paper equation 3) and the batch
//! similarity matrix over a set of symbol sequences (the paper's Figure 4), with every pair's alignment.
//!
//! This file owns normalisation and the batch loop; it does not build codebooks (the caller passes
//! symbol sequences and a [`Scoring`]) and writes nothing (CSV, PNG and explain files are the CLI's).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::sw::{Alignment, smith_waterman, smith_waterman_score};
use super::{AlignError, Scoring, Symbol};

/// The paper's similarity `ρ_AB = δ_AB / sqrt(δ_AA · δ_BB)`; 0 when either self-score is `<= 0` (an empty
/// sequence).
///
/// With cluster labels `δ_AA = |A|·D̄` is the largest score any alignment of A can reach, so
/// `ρ <= sqrt(min(|A|,|B|) / max(|A|,|B|))`: two sequences of very different lengths cannot score high
/// even when one is a perfect excerpt of the other (see [`Normalisation::Shorter`]).
pub fn similarity(delta_ab: f64, delta_aa: f64, delta_bb: f64) -> f64 {
    if delta_aa > 0.0 && delta_bb > 0.0 { delta_ab / (delta_aa * delta_bb).sqrt() } else { 0.0 }
}

/// How δ is normalised into ρ (`alignment.normalize`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Normalisation {
    /// `δ_AB / sqrt(δ_AA · δ_BB)` (the paper). Capped by `sqrt(min(|A|,|B|) / max(|A|,|B|))` with cluster
    /// labels, since a self-score is the largest score a sequence can reach.
    #[default]
    Geometric,
    /// `δ_AB / δ_SS` with S the shorter sequence (ties: A): an excerpt of a longer sequence scores 1.
    Shorter,
}

impl std::str::FromStr for Normalisation {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "geometric" => Ok(Normalisation::Geometric),
            "shorter" => Ok(Normalisation::Shorter),
            other => Err(format!("alignment.normalize {other:?}: expected \"geometric\" or \"shorter\"")),
        }
    }
}

impl std::fmt::Display for Normalisation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Normalisation::Geometric => "geometric",
            Normalisation::Shorter => "shorter",
        })
    }
}

impl Normalisation {
    /// ρ from the pair score and the two self-scores with the sequences' lengths; 0 when a needed
    /// self-score is `<= 0`.
    pub fn rho(self, delta_ab: f64, delta_aa: f64, len_a: usize, delta_bb: f64, len_b: usize) -> f64 {
        match self {
            Normalisation::Geometric => similarity(delta_ab, delta_aa, delta_bb),
            Normalisation::Shorter => {
                let shorter = if len_a <= len_b { delta_aa } else { delta_bb };
                if shorter > 0.0 { delta_ab / shorter } else { 0.0 }
            }
        }
    }
}

/// The self-alignment score δ_AA of a sequence (computed by Smith-Waterman, not assumed to be `n·D̄`,
/// unless the scoring guarantees it: see [`Scoring::self_score_is_diagonal`]).
pub fn self_score(symbols: &[Symbol], scoring: &Scoring) -> f64 {
    if scoring.self_score_is_diagonal() {
        diagonal_self_score(symbols, scoring)
    } else {
        smith_waterman_score(
            symbols.len(),
            symbols.len(),
            |i, j| scoring.score(&symbols[i], &symbols[j]),
            scoring.gap(),
        )
    }
}

/// `Σ score(x_i, x_i)`, summed in order (the diagonal path of the self-alignment, same additions).
pub(crate) fn diagonal_self_score<'a>(symbols: impl IntoIterator<Item = &'a Symbol>, scoring: &Scoring) -> f64 {
    symbols.into_iter().fold(0.0, |acc, s| acc + scoring.score(s, s))
}

/// Smith-Waterman of two symbol sequences with traceback.
pub fn align_symbols(a: &[Symbol], b: &[Symbol], scoring: &Scoring) -> Alignment {
    smith_waterman(a.len(), b.len(), |i, j| scoring.score(&a[i], &b[j]), scoring.gap())
}

/// One pair of the similarity matrix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairAlignment {
    /// Index of the first sequence.
    pub a: usize,
    /// Index of the second sequence.
    pub b: usize,
    /// δ_ab.
    pub delta: f64,
    /// ρ_ab under the matrix's normalisation.
    pub rho: f64,
    /// The alignment (pairs are key-frame positions of `a` and `b`).
    pub alignment: Alignment,
}

/// The similarity matrix of a set of sequences.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimilarityMatrix {
    /// ρ, symmetric, `rho[i][i] = 1` for every non-empty sequence (0 for an empty one).
    pub rho: Vec<Vec<f64>>,
    /// δ, symmetric (the diagonal holds the self-scores).
    pub delta: Vec<Vec<f64>>,
    /// Every pair `a < b` with its alignment, in row-major order.
    pub pairs: Vec<PairAlignment>,
}

/// The similarity matrix of `sequences` (named by `names` in error messages; missing names are
/// `sequence <index>`). Pairs are computed in parallel with rayon; the result does not depend on the
/// thread count. Each pair's δ is the score of aligning the lower index against the higher one
/// (Smith-Waterman is symmetric for a symmetric scoring).
pub fn similarity_matrix(
    sequences: &[Vec<Symbol>],
    names: &[String],
    scoring: &Scoring,
    normalisation: Normalisation,
) -> Result<SimilarityMatrix, AlignError> {
    for (i, s) in sequences.iter().enumerate() {
        let name = names.get(i).cloned().unwrap_or_else(|| format!("sequence {i}"));
        scoring.check(&name, s)?;
    }
    let n = sequences.len();
    let selfs: Vec<f64> = sequences.par_iter().map(|s| self_score(s, scoring)).collect();
    let index: Vec<(usize, usize)> = (0..n).flat_map(|a| (a + 1..n).map(move |b| (a, b))).collect();
    let pairs: Vec<PairAlignment> = index
        .par_iter()
        .map(|&(a, b)| {
            let alignment = align_symbols(&sequences[a], &sequences[b], scoring);
            let (la, lb) = (sequences[a].len(), sequences[b].len());
            let rho = normalisation.rho(alignment.score, selfs[a], la, selfs[b], lb);
            PairAlignment { a, b, delta: alignment.score, rho, alignment }
        })
        .collect();
    let mut rho = vec![vec![0.0; n]; n];
    let mut delta = vec![vec![0.0; n]; n];
    for i in 0..n {
        delta[i][i] = selfs[i];
        rho[i][i] = normalisation.rho(selfs[i], selfs[i], sequences[i].len(), selfs[i], sequences[i].len());
    }
    for p in &pairs {
        delta[p.a][p.b] = p.delta;
        delta[p.b][p.a] = p.delta;
        rho[p.a][p.b] = p.rho;
        rho[p.b][p.a] = p.rho;
    }
    Ok(SimilarityMatrix { rho, delta, pairs })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rho_closed_forms() {
        assert_eq!(similarity(2.0, 4.0, 1.0), 1.0);
        assert_eq!(similarity(1.0, 0.0, 1.0), 0.0);
        assert_eq!(Normalisation::Shorter.rho(3.0, 3.0, 3, 12.0, 12), 1.0);
        assert_eq!(Normalisation::Geometric.rho(3.0, 3.0, 3, 12.0, 12), 0.5);
        assert_eq!("shorter".parse::<Normalisation>(), Ok(Normalisation::Shorter));
        assert!("x".parse::<Normalisation>().is_err());
    }
}
