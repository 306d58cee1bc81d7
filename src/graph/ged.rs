//! Graph edit distance (filled in by the GED work).
