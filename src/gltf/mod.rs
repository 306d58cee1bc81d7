//! glTF 2.0 recordings: a `.gltf` (embedded base64 or external buffers) or `.glb` file whose skinned or
//! morphed mesh, driven by one named animation, is a deforming triangle mesh; and the labelled `.glb` that
//! `segment --gltf-out` writes ([`mod@write`]).
//!
//! This module owns loading the file (the `gltf` crate parses and validates the JSON; buffers and
//! accessors are read here, with bounds checks, so that every error names its element, e.g.
//! `accessors[4]` or `animations[1].channels[3]`), and [`Character`] (in [`animate`]): the scene's
//! meshes merged and welded into one triangle mesh, evaluated at any time of an animation. It does not
//! pace, number or check frames: [`crate::sources::replay`] turns a [`Character`] into a frame stream.
//!
//! A sequence is named `FILE.gltf#ANIMATION` (or `FILE.glb#ANIMATION`); without `#`, the animation comes
//! from `input.animation` (`--animation`), and with neither, the file's only animation is used (several
//! are an error that lists them).

pub mod animate;
pub mod write;

use std::path::{Path, PathBuf};

use base64::Engine as _;
use gltf::accessor::DataType;

pub use animate::{Character, Clip, Interpolation, Local, Scene};

/// A glTF file that cannot be used, with the element at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{origin}: {element}{sep}{reason}", sep = if element.is_empty() { "" } else { ": " })]
pub struct GltfError {
    /// The file.
    pub origin: String,
    /// The JSON element at fault (`accessors[3]`, `animations[0].channels[2]`), or empty for the file.
    pub element: String,
    /// What is wrong and what was expected.
    pub reason: String,
}

impl From<GltfError> for crate::io::ReadError {
    fn from(e: GltfError) -> Self {
        let reason = if e.element.is_empty() { e.reason } else { format!("{}: {}", e.element, e.reason) };
        crate::io::ReadError::Content { origin: e.origin, reason }
    }
}

/// Whether `path` names a glTF file (`.gltf` or `.glb`, any case), ignoring a `#ANIMATION` suffix.
pub fn is_gltf_path(path: &Path) -> bool {
    split_animation(path)
        .0
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("gltf") || e.eq_ignore_ascii_case("glb"))
}

/// Splits `FILE.gltf#ANIMATION` into the file and the animation name (`None` without `#`). A `#` is only
/// a separator after a `.gltf` or `.glb` file name, so other paths come back whole.
pub fn split_animation(path: &Path) -> (PathBuf, Option<String>) {
    let text = path.to_string_lossy();
    if let Some(i) = text.rfind('#') {
        let (file, name) = (&text[..i], &text[i + 1..]);
        let lower = file.to_ascii_lowercase();
        if lower.ends_with(".gltf") || lower.ends_with(".glb") {
            return (PathBuf::from(file), Some(name.to_owned()));
        }
    }
    (path.to_path_buf(), None)
}

/// A parsed and validated glTF document with its buffers loaded.
pub struct Asset {
    origin: String,
    document: gltf::Document,
    buffers: Vec<Vec<u8>>,
}

impl std::fmt::Debug for Asset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Asset").field("origin", &self.origin).finish_non_exhaustive()
    }
}

/// Largest file or external buffer read (a guard against a corrupt length, not a format limit).
const MAX_FILE_BYTES: u64 = 2 << 30;

/// Largest number of components of an accessor without a buffer view (it holds zeros, or sparse values).
const MAX_ZERO_COMPONENTS: usize = 1 << 26;

impl Asset {
    /// Reads and validates `path` (`.gltf` or `.glb`); external buffers are resolved beside it.
    pub fn open(path: &Path) -> Result<Self, GltfError> {
        let origin = path.display().to_string();
        let bytes = read_limited(path).map_err(|reason| GltfError {
            origin: origin.clone(),
            element: String::new(),
            reason,
        })?;
        Self::from_bytes(&bytes, path.parent(), &origin)
    }

    /// Parses a file's bytes; `base` is the folder external buffer URIs are relative to (`None`: external
    /// buffers are an error, as for fuzzing).
    pub fn from_bytes(bytes: &[u8], base: Option<&Path>, origin: &str) -> Result<Self, GltfError> {
        let err = |element: String, reason: String| GltfError { origin: origin.to_owned(), element, reason };
        let invalid = |e: gltf::Error| err(String::new(), format!("not a valid glTF 2.0 file: {e}"));
        // gltf-json 1.4's validation indexes some arrays unchecked and skips animation channels: check
        // those on an unvalidated parse first, and treat a panic left in it as an invalid file.
        let unchecked = gltf::Gltf::from_slice_without_validation(bytes).map_err(invalid)?;
        check_unvalidated(&unchecked.document).map_err(|(element, reason)| err(element, reason))?;
        drop(unchecked);
        let validated = std::panic::catch_unwind(|| gltf::Gltf::from_slice(bytes));
        let gltf = match validated {
            Ok(result) => result.map_err(invalid)?,
            Err(_) => return Err(err(String::new(), "not a valid glTF 2.0 file (the validator failed on it)".into())),
        };
        let mut blob = gltf.blob;
        let document = gltf.document;
        let mut buffers = Vec::with_capacity(document.buffers().len());
        for buffer in document.buffers() {
            let element = format!("buffers[{}]", buffer.index());
            let data = match buffer.source() {
                gltf::buffer::Source::Bin => blob
                    .take()
                    .ok_or_else(|| err(element.clone(), "refers to the GLB binary chunk, which is absent".into()))?,
                gltf::buffer::Source::Uri(uri) => load_uri(uri, base).map_err(|r| err(element.clone(), r))?,
            };
            if data.len() < buffer.length() {
                return Err(err(element, format!("declares {} bytes but holds {}", buffer.length(), data.len())));
            }
            buffers.push(data);
        }
        Ok(Self { origin: origin.to_owned(), document, buffers })
    }

    /// The file name, for messages.
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// The validated document.
    pub fn document(&self) -> &gltf::Document {
        &self.document
    }

    /// Names of the animations, in file order (unnamed ones as `animation<i>`).
    pub fn animation_names(&self) -> Vec<String> {
        self.document.animations().map(|a| animation_name(&a)).collect()
    }

    pub(crate) fn error(&self, element: impl Into<String>, reason: impl Into<String>) -> GltfError {
        GltfError { origin: self.origin.clone(), element: element.into(), reason: reason.into() }
    }

    /// Reads accessor `index` as `count × width` finite reals (floats, or normalised integers as the glTF
    /// specification maps them). `what` names the referring element in errors.
    pub(crate) fn reals(&self, accessor: &gltf::Accessor, width: usize, what: &str) -> Result<Vec<f64>, GltfError> {
        let element = format!("accessors[{}] ({what})", accessor.index());
        if accessor.dimensions().multiplicity() != width {
            return Err(self.error(
                element,
                format!("has type {:?}, expected {width} component(s) per element", accessor.dimensions()),
            ));
        }
        let normalized = accessor.normalized();
        if accessor.data_type() != DataType::F32 && !normalized {
            return Err(self.error(
                element,
                format!("has component type {:?}; expected float or normalised integers", accessor.data_type()),
            ));
        }
        let values = self.components(accessor, &element)?;
        let out: Vec<f64> = values.into_iter().map(|v| v.normalise(normalized)).collect();
        if let Some(i) = out.iter().position(|v| !v.is_finite()) {
            return Err(self.error(element, format!("element {} is not finite (NaN or infinite)", i / width)));
        }
        Ok(out)
    }

    /// Reads accessor `index` as unsigned integers (indices, joints), `count × width`.
    pub(crate) fn uints(&self, accessor: &gltf::Accessor, width: usize, what: &str) -> Result<Vec<u32>, GltfError> {
        let element = format!("accessors[{}] ({what})", accessor.index());
        if accessor.dimensions().multiplicity() != width {
            return Err(
                self.error(element, format!("has type {:?}, expected {width} component(s)", accessor.dimensions()))
            );
        }
        if !matches!(accessor.data_type(), DataType::U8 | DataType::U16 | DataType::U32) || accessor.normalized() {
            return Err(self
                .error(element, format!("has component type {:?}; expected unsigned integers", accessor.data_type())));
        }
        Ok(self.components(accessor, &element)?.into_iter().map(|c| c.raw as u32).collect())
    }

    /// Every component of `accessor` (dense data, then sparse substitutions), bounds-checked.
    fn components(&self, accessor: &gltf::Accessor, element: &str) -> Result<Vec<Component>, GltfError> {
        let width = accessor.dimensions().multiplicity();
        let kind = accessor.data_type();
        let size = kind.size();
        let count = accessor.count();
        let total = count.checked_mul(width).ok_or_else(|| self.error(element, "count overflows"))?;
        // Bytes are range-checked below before anything is allocated; an accessor without a buffer view
        // (all zeros) is bounded so that a corrupt count cannot exhaust memory.
        if accessor.view().is_none() && total > MAX_ZERO_COMPONENTS {
            return Err(self.error(element, format!("count {count} without a bufferView is implausibly large")));
        }
        let mut out = Vec::new();
        if let Some(view) = accessor.view() {
            let data = self.view_bytes(&view)?;
            let elem = size * width;
            let stride = view.stride().unwrap_or(elem);
            if stride < elem {
                return Err(self.error(
                    format!("bufferViews[{}]", view.index()),
                    format!("byteStride {stride} is smaller than an element ({elem} bytes)"),
                ));
            }
            let start = accessor.offset();
            if count > 0 {
                let end = (count - 1)
                    .checked_mul(stride)
                    .and_then(|x| x.checked_add(start))
                    .and_then(|x| x.checked_add(elem))
                    .ok_or_else(|| self.error(element, "byte range overflows"))?;
                if end > data.len() {
                    return Err(self.error(
                        element,
                        format!(
                            "reads bytes {start}..{end} of bufferViews[{}], which holds {}",
                            view.index(),
                            data.len()
                        ),
                    ));
                }
            }
            out = vec![Component { raw: 0, kind }; total];
            for i in 0..count {
                for c in 0..width {
                    let at = start + i * stride + c * size;
                    out[i * width + c] = Component::read(&data[at..at + size], kind);
                }
            }
        }
        if out.is_empty() {
            out = vec![Component { raw: 0, kind }; total];
        }
        if let Some(sparse) = accessor.sparse() {
            let n = sparse.count();
            let idx = sparse.indices();
            let idx_kind = match idx.index_type() {
                gltf::accessor::sparse::IndexType::U8 => DataType::U8,
                gltf::accessor::sparse::IndexType::U16 => DataType::U16,
                gltf::accessor::sparse::IndexType::U32 => DataType::U32,
            };
            let idx_data = self.view_bytes(&idx.view())?;
            let val_data = self.view_bytes(&sparse.values().view())?;
            let sparse_el = format!("{element}.sparse");
            let idx_end = n.checked_mul(idx_kind.size()).and_then(|x| x.checked_add(idx.offset()));
            let val_end = n.checked_mul(size * width).and_then(|x| x.checked_add(sparse.values().offset()));
            if idx_end.is_none_or(|e| e > idx_data.len()) || val_end.is_none_or(|e| e > val_data.len()) {
                return Err(self.error(sparse_el, format!("{n} entries do not fit their buffer views")));
            }
            for k in 0..n {
                let at = idx.offset() + k * idx_kind.size();
                let target = Component::read(&idx_data[at..at + idx_kind.size()], idx_kind).raw as usize;
                if target >= count {
                    return Err(
                        self.error(sparse_el, format!("index {target} at entry {k} is out of range (count {count})"))
                    );
                }
                for c in 0..width {
                    let at = sparse.values().offset() + (k * width + c) * size;
                    out[target * width + c] = Component::read(&val_data[at..at + size], kind);
                }
            }
        }
        Ok(out)
    }

    fn view_bytes(&self, view: &gltf::buffer::View) -> Result<&[u8], GltfError> {
        let buffer = &self.buffers[view.buffer().index()];
        let end = view.offset().checked_add(view.length());
        match end {
            Some(end) if end <= buffer.len() => Ok(&buffer[view.offset()..end]),
            _ => Err(self.error(
                format!("bufferViews[{}]", view.index()),
                format!(
                    "bytes {}..+{} lie outside buffers[{}] ({} bytes)",
                    view.offset(),
                    view.length(),
                    view.buffer().index(),
                    buffer.len()
                ),
            )),
        }
    }
}

/// What `gltf-json` 1.4 does not validate before using it: every channel's target node and path (its
/// `Animation::validate` skips the channels; the wrapper unwraps them) and primitives' attribute accessors
/// (its primitive hook indexes `accessors` unchecked).
fn check_unvalidated(document: &gltf::Document) -> Result<(), (String, String)> {
    use gltf::json::validation::Checked;
    let root = document.as_json();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            let targets = prim.targets.iter().flatten().flat_map(|t| [t.positions, t.normals, t.tangents]).flatten();
            let all = prim.attributes.values().copied().chain(prim.indices).chain(targets);
            if let Some(bad) = all.map(|i| i.value()).find(|&i| i >= root.accessors.len()) {
                return Err((
                    format!("meshes[{m}].primitives[{p}]"),
                    format!("refers to accessor {bad}, which does not exist"),
                ));
            }
        }
    }
    for (a, anim) in root.animations.iter().enumerate() {
        for (c, ch) in anim.channels.iter().enumerate() {
            let el = format!("animations[{a}].channels[{c}]");
            if ch.target.node.value() >= root.nodes.len() {
                return Err((format!("{el}.target.node"), format!("node {} does not exist", ch.target.node.value())));
            }
            if matches!(ch.target.path, Checked::Invalid) {
                return Err((format!("{el}.target.path"), "expected translation, rotation, scale or weights".into()));
            }
        }
    }
    Ok(())
}

/// One raw accessor component: the bits (as read, little-endian) and their type.
#[derive(Debug, Clone, Copy)]
struct Component {
    raw: u64,
    kind: DataType,
}

impl Component {
    fn read(bytes: &[u8], kind: DataType) -> Self {
        let mut b = [0u8; 8];
        b[..bytes.len()].copy_from_slice(bytes);
        Self { raw: u64::from_le_bytes(b), kind }
    }

    /// The value, normalised integers mapped to [0, 1] or [-1, 1] as the glTF specification says.
    fn normalise(self, normalized: bool) -> f64 {
        let r = self.raw;
        match (self.kind, normalized) {
            (DataType::F32, _) => f64::from(f32::from_bits(r as u32)),
            (DataType::I8, true) => (f64::from(r as u8 as i8) / 127.0).max(-1.0),
            (DataType::U8, true) => f64::from(r as u8) / 255.0,
            (DataType::I16, true) => (f64::from(r as u16 as i16) / 32767.0).max(-1.0),
            (DataType::U16, true) => f64::from(r as u16) / 65535.0,
            (DataType::U32, true) => r as u32 as f64 / f64::from(u32::MAX),
            (DataType::I8, false) => f64::from(r as u8 as i8),
            (DataType::U8, false) => f64::from(r as u8),
            (DataType::I16, false) => f64::from(r as u16 as i16),
            (DataType::U16, false) => f64::from(r as u16),
            (DataType::U32, false) => r as u32 as f64,
        }
    }
}

/// The name of an animation as sequences use it (`animation<i>` when unnamed).
pub(crate) fn animation_name(a: &gltf::Animation) -> String {
    a.name().map_or_else(|| format!("animation{}", a.index()), str::to_owned)
}

/// A regular file's bytes ([`crate::io::read_regular_file`]: no FIFO or device is read), refused above
/// [`MAX_FILE_BYTES`].
fn read_limited(path: &Path) -> Result<Vec<u8>, String> {
    let meta = std::fs::metadata(path).map_err(|e| e.to_string())?;
    if meta.len() > MAX_FILE_BYTES {
        return Err(format!("{} bytes is more than the {MAX_FILE_BYTES} this reader accepts", meta.len()));
    }
    crate::io::read_regular_file(path).map_err(|e| match e {
        crate::io::ReadError::Content { reason, .. } | crate::io::ReadError::Io { reason, .. } => reason,
        other => other.to_string(),
    })
}

/// A buffer's bytes from a `data:` URI (base64) or a relative file beside the glTF file.
fn load_uri(uri: &str, base: Option<&Path>) -> Result<Vec<u8>, String> {
    if let Some(rest) = uri.strip_prefix("data:") {
        let (_, data) = rest.split_once(";base64,").ok_or("a data: URI must be base64 (`data:...;base64,...`)")?;
        return base64::engine::general_purpose::STANDARD
            .decode(data.trim_end())
            .map_err(|e| format!("bad base64 in the data: URI: {e}"));
    }
    if uri.contains("://") {
        return Err(format!("URI {uri:?}: only data: URIs and files beside the glTF file are read"));
    }
    let base = base.ok_or_else(|| format!("external buffer {uri:?} cannot be resolved here"))?;
    let decoded = percent_decode(uri);
    let path = base.join(&decoded);
    read_limited(&path).map_err(|e| format!("external buffer {}: {e}", path.display()))
}

/// Decodes `%XX` escapes of a URI path (the only encoding file URIs in glTF use).
fn percent_decode(uri: &str) -> String {
    let bytes = uri.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%'
            && i + 2 < bytes.len()
            && let Some(v) = std::str::from_utf8(&bytes[i + 1..i + 3]).ok().and_then(|h| u8::from_str_radix(h, 16).ok())
        {
            out.push(v);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn animation_suffix() {
        assert_eq!(split_animation(Path::new("a/Fox.gltf#Walk")), (PathBuf::from("a/Fox.gltf"), Some("Walk".into())));
        assert_eq!(split_animation(Path::new("a/b#c.obj")), (PathBuf::from("a/b#c.obj"), None));
        assert!(is_gltf_path(Path::new("x.GLB#Run")));
        assert!(!is_gltf_path(Path::new("x.pc2")));
        assert_eq!(percent_decode("a%20b.bin"), "a b.bin");
        assert_eq!(percent_decode("a%2"), "a%2");
    }
}
