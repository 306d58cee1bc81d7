//! Principal component analysis of embeddings (nalgebra SVD), centred on the training mean.
//!
//! Embeddings repeat: a training graph that occurs `w` times gives `w` equal rows, and a prototype
//! class that occurs `c` times gives `c` equal columns. [`Pca::fit_grouped`] works on the distinct rows
//! and column groups only (rows weighted by `√w`, columns by `√c`), which has the same principal axes as
//! the full matrix, and returns them expanded to the full columns. [`Pca::fit`] is the plain case.
//!
//! This file owns the fit and the projection; which embedding is fitted is [`super::embed`]'s business.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// How many components to keep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Components {
    /// Exactly this many (capped at the number available, at least 1).
    Count(usize),
    /// The fewest explaining at least this share of the variance (in `(0, 1]`).
    Variance(f64),
}

/// A fitted PCA: `project(x) = basis · (x − mean)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pca {
    /// Training mean, one entry per embedding dimension.
    pub mean: Vec<f64>,
    /// Kept principal axes (orthonormal rows), largest variance first; each as long as `mean`.
    pub basis: Vec<Vec<f64>>,
    /// Variance along each kept axis (sample variance, divisor `N − 1`).
    pub explained_variance: Vec<f64>,
    /// Total variance of the training embeddings (sum over all axes).
    pub total_variance: f64,
}

/// The SVD did not converge (only possible with non-finite input).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("PCA: the SVD of the {rows}×{cols} embedding matrix did not converge (non-finite distances?)")]
pub struct PcaError {
    /// Distinct rows.
    pub rows: usize,
    /// Distinct column groups.
    pub cols: usize,
}

impl Pca {
    /// Plain PCA of `rows` (all of equal length).
    pub fn fit(rows: &[Vec<f64>], components: Components) -> Result<Pca, PcaError> {
        let dims = rows.first().map_or(0, Vec::len);
        let groups: Vec<usize> = (0..dims).collect();
        Self::fit_grouped(rows, &vec![1.0; rows.len()], &groups, components)
    }

    /// PCA of the matrix whose distinct rows are `rows` (row `r` repeated `weights[r]` times, values per
    /// column group) and whose full column `j` is group `column_group[j]` of the rows.
    pub fn fit_grouped(
        rows: &[Vec<f64>],
        weights: &[f64],
        column_group: &[usize],
        components: Components,
    ) -> Result<Pca, PcaError> {
        let groups = rows.first().map_or(0, Vec::len);
        let mut group_count = vec![0usize; groups];
        for &g in column_group {
            if g < groups {
                group_count[g] += 1;
            }
        }
        let n: f64 = weights.iter().sum();
        let mut group_mean = vec![0.0; groups];
        for (row, &w) in rows.iter().zip(weights) {
            for (m, &x) in group_mean.iter_mut().zip(row) {
                *m += w * x;
            }
        }
        if n > 0.0 {
            for m in &mut group_mean {
                *m /= n;
            }
        }
        let mean: Vec<f64> = column_group.iter().map(|&g| group_mean.get(g).copied().unwrap_or(0.0)).collect();
        let dof = if n > 1.0 { n - 1.0 } else { 1.0 };
        if rows.is_empty() || groups == 0 {
            return Ok(Pca { mean, basis: Vec::new(), explained_variance: Vec::new(), total_variance: 0.0 });
        }
        let y = DMatrix::from_fn(rows.len(), groups, |r, g| {
            weights[r].sqrt() * (rows[r][g] - group_mean[g]) * (group_count[g] as f64).sqrt()
        });
        let svd = y.try_svd(false, true, f64::EPSILON, 100_000).ok_or(PcaError { rows: rows.len(), cols: groups })?;
        let v_t = svd.v_t.ok_or(PcaError { rows: rows.len(), cols: groups })?;
        let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
        order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]).then(a.cmp(&b)));
        let variance: Vec<f64> = order.iter().map(|&k| svd.singular_values[k].powi(2) / dof).collect();
        let total: f64 = variance.iter().sum();
        let keep = match components {
            Components::Count(r) => r.clamp(1, order.len()),
            Components::Variance(share) => {
                let mut acc = 0.0;
                let mut k = 0;
                while k < variance.len() {
                    acc += variance[k];
                    k += 1;
                    if acc >= share * total * (1.0 - 1e-12) {
                        break;
                    }
                }
                k.max(1)
            }
        };
        let mut basis = Vec::with_capacity(keep);
        for &k in &order[..keep] {
            let mut axis: Vec<f64> = column_group
                .iter()
                .map(|&g| if group_count[g] > 0 { v_t[(k, g)] / (group_count[g] as f64).sqrt() } else { 0.0 })
                .collect();
            // Deterministic sign: the entry of largest magnitude is positive.
            let pivot = axis.iter().copied().fold(0.0f64, |best, x| if x.abs() > best.abs() { x } else { best });
            if pivot < 0.0 {
                for x in &mut axis {
                    *x = -*x;
                }
            }
            basis.push(axis);
        }
        Ok(Pca { mean, basis, explained_variance: variance[..keep].to_vec(), total_variance: total })
    }

    /// Number of embedding dimensions (the input length).
    pub fn dims(&self) -> usize {
        self.mean.len()
    }

    /// Number of kept components (the output length).
    pub fn components(&self) -> usize {
        self.basis.len()
    }

    /// Coordinates of `x` (length [`Pca::dims`]) on the kept axes.
    pub fn project(&self, x: &[f64]) -> Vec<f64> {
        self.basis
            .iter()
            .map(|axis| axis.iter().zip(x.iter().zip(&self.mean)).map(|(a, (x, m))| a * (x - m)).sum())
            .collect()
    }

    /// The point of the embedding space with coordinates `y` on the kept axes.
    pub fn reconstruct(&self, y: &[f64]) -> Vec<f64> {
        let mut x = self.mean.clone();
        for (axis, &c) in self.basis.iter().zip(y) {
            for (xi, a) in x.iter_mut().zip(axis) {
                *xi += c * a;
            }
        }
        x
    }
}
