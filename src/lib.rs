//! strainmatch tells, live, which known motions an animated triangle mesh is performing.
//!
//! It implements Luo, Cordier & Seo, *Similarity of Deforming Meshes Based on Spatio-temporal
//! Segmentation* (3DOR 2014) as a streaming processor. The modules follow the data flow:
//! frames ([`mesh`], [`io`], [`sources`]) → strain ([`strain`]) → labels ([`labels`]) → spatio-temporal
//! segments and key-frame graphs ([`segment`], [`graph`]) → codebook labels ([`codebook`]) → alignment and
//! live matching ([`align`]) → the stage chain ([`pipeline`]) → the runtime ([`runtime`]) → sinks ([`sinks`]) and
//! checkpoints ([`checkpoint`]) → events ([`events`]). See `ARCHITECTURE.md`.
//!
//! To replay a recording in a test and assert on what it matches, start with [`Session`] (its module
//! shows a whole test); to run a live stream with checkpoints, [`runtime::live`].
#![deny(missing_docs)]

pub mod align;
pub mod batch;
pub mod checkpoint;
pub mod cluster;
pub mod codebook;
pub mod config;
pub mod demo;
pub mod eval;
pub mod events;
pub mod export;
pub mod gltf;
pub mod graph;
pub mod invariance;
pub mod io;
pub mod labels;
pub mod live_view;
pub mod math;
pub mod mesh;
pub mod motion;
pub mod names;
pub mod outdir;
pub mod pipeline;
pub mod render;
pub mod report;
pub mod rng;
pub mod runtime;
pub mod segment;
pub mod session;
pub mod signature;
pub mod sinks;
pub mod sources;
pub mod strain;
pub mod synth;

pub use checkpoint::{Checkpoint, CheckpointError, FileStore, MemoryStore};
pub use config::{Config, ConfigError};
pub use events::{Event, KeyFrame, MatchEntry};
pub use runtime::live::{LiveError, Stream};
pub use session::{Library, Session, SessionError};
pub use sinks::{JsonLines, MemorySink, Sink};
