//! Mesh sequence input and output formats (filled in by the I/O work).
