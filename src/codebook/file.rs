//! The codebook file: versioned JSON (`"format": "strainmatch-codebook", "version": 1`) holding the GED
//! settings, prototypes, PCA, centres, D and D̄, and the reference label sequences. Loading checks the
//! format and version before anything else, then every size, then every number and setting (finite,
//! within range, at least one reference), and names the first inconsistency.
//!
//! This file owns the on-disk form only; floats round-trip exactly (serde_json `float_roundtrip`).

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{Codebook, CodebookError, Engine, ReferenceSequence, TrainingStats};
use crate::codebook::pca::Pca;
use crate::config::{CodebookSettings, GedSettings};
use crate::graph::KeyFrameGraph;

/// The `"format"` value of a codebook file.
pub const FORMAT: &str = "strainmatch-codebook";
/// The file version this build writes and reads.
pub const VERSION: u64 = 2;
/// The oldest file version this build still reads (version 1: no signatures; metric `paper` only).
pub const OLDEST_VERSION: u64 = 1;

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CodebookFile {
    format: String,
    version: u64,
    ged: GedSettings,
    settings: CodebookSettings,
    prototypes: Vec<KeyFrameGraph>,
    pca: Pca,
    centres: Vec<Vec<f64>>,
    d: Vec<Vec<f64>>,
    d_bar: f64,
    references: Vec<ReferenceSequence>,
    training: TrainingStats,
    /// Version 2: the settings of the references' signatures.
    #[serde(default)]
    signature: Option<crate::config::SignatureSettings>,
}

#[derive(Deserialize)]
struct Header {
    format: Option<serde_json::Value>,
    version: Option<serde_json::Value>,
}

fn validate(f: &CodebookFile) -> Result<(), String> {
    let m = f.prototypes.len();
    if m == 0 {
        return Err("no prototypes".into());
    }
    if f.pca.mean.len() != m {
        return Err(format!("pca.mean has {} entries for {m} prototypes", f.pca.mean.len()));
    }
    let r = f.pca.basis.len();
    if r == 0 {
        return Err("pca.basis is empty".into());
    }
    if let Some((i, row)) = f.pca.basis.iter().enumerate().find(|(_, row)| row.len() != m) {
        return Err(format!("pca.basis[{i}] has {} entries for {m} prototypes", row.len()));
    }
    if f.pca.explained_variance.len() != r {
        return Err(format!(
            "pca.explained_variance has {} entries for {r} components",
            f.pca.explained_variance.len()
        ));
    }
    let k = f.centres.len();
    if k == 0 {
        return Err("no centres".into());
    }
    if let Some((i, c)) = f.centres.iter().enumerate().find(|(_, c)| c.len() != r) {
        return Err(format!("centres[{i}] has {} coordinates for {r} components", c.len()));
    }
    if f.d.len() != k || f.d.iter().any(|row| row.len() != k) {
        return Err(format!("d is not {k}×{k} for {k} centres"));
    }
    for s in &f.references {
        let n = s.labels.len();
        if s.frames.len() != n || s.times.len() != n || s.embeddings.len() != n {
            return Err(format!(
                "reference {:?} has {n} labels, {} frames, {} times and {} embeddings",
                s.name,
                s.frames.len(),
                s.times.len(),
                s.embeddings.len()
            ));
        }
        if let Some((i, l)) = s.labels.iter().enumerate().find(|(_, l)| **l >= k) {
            return Err(format!("reference {:?} key frame {i} has label {l} but there are {k} centres", s.name));
        }
        if let Some((i, e)) = s.embeddings.iter().enumerate().find(|(_, e)| e.len() != r) {
            return Err(format!("reference {:?} embedding {i} has {} coordinates for {r} components", s.name, e.len()));
        }
    }
    Ok(())
}

/// The signatures of version 2 files: every reference has one per frame (or none at all), each of
/// `signature.bins` finite values.
fn validate_signatures(f: &CodebookFile) -> Result<(), String> {
    let Some(settings) = &f.signature else {
        return match f.references.iter().find(|s| !s.signatures.is_empty()) {
            Some(s) => Err(format!("reference {:?} has signatures but the file has no \"signature\" settings", s.name)),
            None => Ok(()),
        };
    };
    for s in &f.references {
        if s.signatures.len() != s.signature_frames.len() {
            return Err(format!(
                "reference {:?} has {} signatures and {} signature frames",
                s.name,
                s.signatures.len(),
                s.signature_frames.len()
            ));
        }
        if let Some((i, x)) = s.signatures.iter().enumerate().find(|(_, x)| x.len() != settings.bins) {
            return Err(format!(
                "reference {:?} signature {i} has {} bins, signature.bins is {}",
                s.name,
                x.len(),
                settings.bins
            ));
        }
        if let Some(i) = s.signatures.iter().position(|x| x.iter().any(|v| !v.is_finite())) {
            return Err(format!("reference {:?} signature {i} has a value that is not finite", s.name));
        }
    }
    Ok(())
}

/// Largest magnitude of any number in the embedding space a library carries (PCA mean, centres,
/// embeddings, distances): GED distances are small counts or ratios, so anything near this is a
/// damaged or hostile file, and squared distances of such numbers would overflow to infinity.
pub const MAX_VALUE: f64 = 1e12;
/// Most nodes a prototype graph may have (key-frame graphs have one node per segment alive at a frame).
pub const MAX_PROTOTYPE_NODES: usize = 10_000;
/// Largest `ged.exact_max_nodes` a library may carry (the exact search is exponential in it).
pub const MAX_EXACT_NODES: usize = 16;

/// Checks every number and setting the library carries (sizes are [`validate`]'s): settings within the
/// ranges the configuration accepts, every float finite and within [`MAX_VALUE`], the PCA basis of unit
/// rows, at least one reference, prototypes of bounded size. Names the first offending entry.
fn validate_values(f: &CodebookFile) -> Result<(), String> {
    // Named settings (`ged.method`, `settings.mode`, ...) are typed: an unknown name does not parse.
    let g = &f.ged;
    if g.exact_max_nodes > MAX_EXACT_NODES {
        return Err(format!("ged.exact_max_nodes = {} is above {MAX_EXACT_NODES}", g.exact_max_nodes));
    }
    if !(g.relabel_cost.is_finite() && (0.0..=MAX_VALUE).contains(&g.relabel_cost)) {
        return Err(format!("ged.relabel_cost = {} is not a finite number >= 0", g.relabel_cost));
    }
    let c = &f.settings;
    if !(c.pca_variance > 0.0 && c.pca_variance <= 1.0) {
        return Err(format!("settings.pca_variance = {} is not in (0, 1]", c.pca_variance));
    }
    if c.k == 0 || c.restarts == 0 {
        return Err(format!("settings.k = {} and settings.restarts = {} must be >= 1", c.k, c.restarts));
    }
    if f.references.is_empty() {
        return Err("no references: a library needs at least one reference sequence to match against".into());
    }
    if let Some((i, p)) = f.prototypes.iter().enumerate().find(|(_, p)| p.node_count() > MAX_PROTOTYPE_NODES) {
        return Err(format!("prototypes[{i}] has {} nodes, more than {MAX_PROTOTYPE_NODES}", p.node_count()));
    }
    let check = |what: String, x: f64, nonnegative: bool| -> Result<(), String> {
        if !x.is_finite() || x.abs() > MAX_VALUE || (nonnegative && x < 0.0) {
            let range = if nonnegative { "0" } else { "-1e12" };
            Err(format!("{what} = {x} is out of range (finite, in [{range}, 1e12])"))
        } else {
            Ok(())
        }
    };
    let rows = |name: &str, rows: &[Vec<f64>], nonnegative: bool| -> Result<(), String> {
        for (i, row) in rows.iter().enumerate() {
            for (j, &x) in row.iter().enumerate() {
                check(format!("{name}[{i}][{j}]"), x, nonnegative)?;
            }
        }
        Ok(())
    };
    for (j, &x) in f.pca.mean.iter().enumerate() {
        check(format!("pca.mean[{j}]"), x, false)?;
    }
    for (i, row) in f.pca.basis.iter().enumerate() {
        let norm: f64 = row.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm.is_nan() || (norm - 1.0).abs() > 1e-6 {
            return Err(format!("pca.basis[{i}] has length {norm}; the principal axes are unit vectors"));
        }
    }
    for (i, &x) in f.pca.explained_variance.iter().enumerate() {
        check(format!("pca.explained_variance[{i}]"), x, true)?;
    }
    check("pca.total_variance".into(), f.pca.total_variance, true)?;
    rows("centres", &f.centres, false)?;
    rows("d", &f.d, true)?;
    check("d_bar".into(), f.d_bar, true)?;
    for s in &f.references {
        for (i, &t) in s.times.iter().enumerate() {
            check(format!("reference {:?} times[{i}]", s.name), t, false)?;
        }
        rows(&format!("reference {:?} embeddings", s.name), &s.embeddings, false)?;
    }
    if f.training.distinct_graphs > f.training.graphs {
        return Err(format!(
            "training counts {} distinct graphs among {}",
            f.training.distinct_graphs, f.training.graphs
        ));
    }
    Ok(())
}

impl Codebook {
    /// The codebook as JSON text (the file format).
    pub fn to_json_string(&self) -> String {
        let file = CodebookFile {
            format: FORMAT.into(),
            version: VERSION,
            ged: self.ged.clone(),
            settings: self.settings.clone(),
            prototypes: self.prototypes.clone(),
            pca: self.pca.clone(),
            centres: self.centres.clone(),
            d: self.d.clone(),
            d_bar: self.d_bar,
            references: self.references.clone(),
            training: self.training.clone(),
            signature: self.signature.clone(),
        };
        // Serialising plain data with finite floats cannot fail.
        serde_json::to_string(&file).unwrap_or_default()
    }

    /// Reads a codebook from JSON text; `origin` names it in errors.
    pub fn from_json_str_named(text: &str, origin: &str) -> Result<Codebook, CodebookError> {
        let json = |e: serde_json::Error| CodebookError::Json { origin: origin.into(), reason: e.to_string() };
        let header: Header = serde_json::from_str(text).map_err(json)?;
        match header.format.as_ref().and_then(|v| v.as_str()) {
            Some(FORMAT) => {}
            _ => {
                let found = header.format.map_or_else(|| "(missing)".to_string(), |v| v.to_string());
                return Err(CodebookError::Format { origin: origin.into(), found });
            }
        }
        match header.version.as_ref().and_then(|v| v.as_u64()) {
            Some(v) if (OLDEST_VERSION..=VERSION).contains(&v) => {}
            Some(found) => return Err(CodebookError::Version { origin: origin.into(), found, supported: VERSION }),
            None => {
                return Err(CodebookError::Inconsistent {
                    origin: origin.into(),
                    what: "\"version\" is missing or not a whole number".into(),
                });
            }
        }
        let f: CodebookFile = serde_json::from_str(text).map_err(json)?;
        validate(&f)
            .and_then(|()| validate_values(&f))
            .and_then(|()| validate_signatures(&f))
            .map_err(|what| CodebookError::Inconsistent { origin: origin.into(), what })?;
        let engine = Engine::new(&f.ged, &f.prototypes)?;
        Ok(Codebook {
            ged: f.ged,
            settings: f.settings,
            prototypes: f.prototypes,
            pca: f.pca,
            centres: f.centres,
            d: f.d,
            d_bar: f.d_bar,
            references: f.references,
            training: f.training,
            signature: f.signature,
            engine,
        })
    }

    /// Reads a codebook from JSON text.
    pub fn from_json_str(text: &str) -> Result<Codebook, CodebookError> {
        Self::from_json_str_named(text, "(string)")
    }

    /// Writes the codebook to `path` as JSON.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), CodebookError> {
        let path = path.as_ref();
        std::fs::write(path, self.to_json_string())
            .map_err(|e| CodebookError::Io { path: path.display().to_string(), reason: e.to_string() })
    }

    /// Reads a codebook file.
    pub fn load(path: impl AsRef<Path>) -> Result<Codebook, CodebookError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|e| CodebookError::Io { path: path.display().to_string(), reason: e.to_string() })?;
        Self::from_json_str_named(&text, &path.display().to_string())
    }
}
