//! strainmatch tells, live, which known motions an animated triangle mesh is performing.
//!
//! It implements Luo, Cordier & Seo, *Similarity of Deforming Meshes Based on Spatio-temporal
//! Segmentation* (3DOR 2014) as a streaming processor. The modules follow the data flow:
//! frames ([`mesh`], [`io`], [`sources`]) → strain ([`strain`]) → labels ([`labels`]) → spatio-temporal
//! segments and key-frame graphs ([`segment`], [`graph`]) → codebook labels ([`codebook`]) → alignment and
//! live matching ([`align`]) → the runtime ([`pipeline`]) → events ([`events`]). See `ARCHITECTURE.md`.
#![deny(missing_docs)]

pub mod align;
pub mod batch;
pub mod checkpoint;
pub mod codebook;
pub mod config;
pub mod demo;
pub mod eval;
pub mod events;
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
pub mod segment;
pub mod signature;
pub mod sources;
pub mod strain;
pub mod synth;
