//! The runtime: runs a chain of stages over a source into a sink, with checkpoints, as a library.
//! [`live`] is what `watch` and `replay` do (resume exactly, SIGKILL-safe).
//!
//! This module owns the wiring between sources, the chain drivers of [`crate::pipeline`], sinks and
//! checkpoint stores. It owns no stage logic, no file format and no argument parsing.

pub mod live;
