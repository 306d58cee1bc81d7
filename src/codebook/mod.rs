//! Codebook: GED embedding, PCA, k-means (filled in by the codebook work).
