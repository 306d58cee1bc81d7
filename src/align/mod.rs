//! Smith-Waterman alignment, similarity and live matching (filled in by the alignment work).
