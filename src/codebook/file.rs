//! The codebook file: versioned JSON (`"format": "strainmatch-codebook", "version": 1`) holding the GED
//! settings, prototypes, PCA, centres, D and D̄, and the reference label sequences. Loading checks the
//! format and version before anything else, then every size, and names the first inconsistency.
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
        validate(&f).map_err(|what| CodebookError::Inconsistent { origin: origin.into(), what })?;
        validate_signatures(&f).map_err(|what| CodebookError::Inconsistent { origin: origin.into(), what })?;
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
