//! Configuration: the raw TOML structure (every key documented in `config/default.toml`), the
//! `--set key=value` overrides, and validation that reports every problem at once.
//!
//! Stages receive their own section (`StrainSettings`, `LabelSettings`, ...) explicitly; nothing reads
//! configuration globally. This module does no I/O beyond [`Config::load`] reading the named file.

use std::fmt;
use std::path::Path;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

pub use crate::align::Normalisation;

/// A configuration problem. `Invalid` lists every problem found, one per line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {reason}")]
    Read {
        /// File path.
        path: String,
        /// OS error text.
        reason: String,
    },
    /// TOML syntax or an unknown key or a value of the wrong type.
    #[error("config {origin}: {reason}")]
    Parse {
        /// File path or `--set`.
        origin: String,
        /// Parser message (names the key).
        reason: String,
    },
    /// A `--set` argument is not `key=value`.
    #[error("--set {0:?}: expected key=value with a dotted key, e.g. segments.max_lag=unlimited")]
    BadOverride(String),
    /// Values that parse but make no sense, all of them.
    #[error("invalid configuration:\n  {}", .0.join("\n  "))]
    Invalid(Vec<String>),
}

/// How σ (the width of the strain kernel) is chosen. See DESIGN §2.3.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SigmaPolicy {
    /// Mean over every triangle of every frame of the sequence (the paper; batch only).
    Global,
    /// Mean over all frames seen so far, the current one included.
    Running,
    /// Mean over the last `W` frames.
    Window(usize),
    /// A fixed σ.
    Fixed(f64),
}

impl fmt::Display for SigmaPolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SigmaPolicy::Global => write!(f, "global"),
            SigmaPolicy::Running => write!(f, "running"),
            SigmaPolicy::Window(w) => write!(f, "window={w}"),
            SigmaPolicy::Fixed(x) => write!(f, "fixed={x}"),
        }
    }
}

impl std::str::FromStr for SigmaPolicy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let s = s.trim();
        let bad = || format!("labels.sigma {s:?}: expected \"global\", \"running\", \"window=W\" or \"fixed=x\"");
        match s {
            "global" => return Ok(SigmaPolicy::Global),
            "running" => return Ok(SigmaPolicy::Running),
            _ => {}
        }
        let (k, v) = s.split_once(['=', ':']).ok_or_else(bad)?;
        match k.trim() {
            "window" => v.trim().parse().map(SigmaPolicy::Window).map_err(|_| bad()),
            "fixed" => v.trim().parse().map(SigmaPolicy::Fixed).map_err(|_| bad()),
            _ => Err(bad()),
        }
    }
}

impl Serialize for SigmaPolicy {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for SigmaPolicy {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Window {
            window: usize,
        }
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Fixed {
            fixed: f64,
        }
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Text(String),
            Window(Window),
            Fixed(Fixed),
        }
        match Raw::deserialize(d)? {
            Raw::Text(s) => s.parse().map_err(serde::de::Error::custom),
            Raw::Window(w) => Ok(SigmaPolicy::Window(w.window)),
            Raw::Fixed(f) => Ok(SigmaPolicy::Fixed(f.fixed)),
        }
    }
}

/// The emission watermark of key frames: a number of frames, or unlimited (the paper's batch definition).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MaxLag {
    /// Emit at the latest this many frames after the key frame.
    Frames(u64),
    /// Wait until every segment active at the key frame has ended.
    Unlimited,
}

impl MaxLag {
    /// The lag in frames, `u64::MAX` when unlimited.
    pub fn frames(self) -> u64 {
        match self {
            MaxLag::Frames(n) => n,
            MaxLag::Unlimited => u64::MAX,
        }
    }
}

impl Serialize for MaxLag {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            MaxLag::Frames(n) => s.serialize_u64(*n),
            MaxLag::Unlimited => s.serialize_str("unlimited"),
        }
    }
}

impl<'de> Deserialize<'de> for MaxLag {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = MaxLag;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number of frames (0 or more) or \"unlimited\"")
            }
            fn visit_u64<E: serde::de::Error>(self, n: u64) -> Result<MaxLag, E> {
                Ok(MaxLag::Frames(n))
            }
            fn visit_i64<E: serde::de::Error>(self, n: i64) -> Result<MaxLag, E> {
                u64::try_from(n)
                    .map(MaxLag::Frames)
                    .map_err(|_| E::invalid_value(serde::de::Unexpected::Signed(n), &self))
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<MaxLag, E> {
                match s.trim() {
                    "unlimited" => Ok(MaxLag::Unlimited),
                    t => t
                        .parse()
                        .map(MaxLag::Frames)
                        .map_err(|_| E::invalid_value(serde::de::Unexpected::Str(s), &self)),
                }
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// A setting that takes one of a few names: its serde form, `Display` and the list of allowed names (for
/// error messages in the user's words).
macro_rules! named_setting {
    ($(#[$doc:meta])* $name:ident { $($(#[$vdoc:meta])* $variant:ident = $text:literal),+ $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
        pub enum $name {
            $($(#[$vdoc])* #[serde(rename = $text)] $variant),+
        }

        impl $name {
            /// Every allowed value, as written in the configuration.
            pub const NAMES: &'static [&'static str] = &[$($text),+];

            /// The value as written in the configuration.
            pub fn name(self) -> &'static str {
                match self { $($name::$variant => $text),+ }
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }

        impl std::str::FromStr for $name {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s.trim() {
                    $($text => Ok($name::$variant),)+
                    other => Err(format!("{other:?}: expected one of {}", Self::NAMES.join(", "))),
                }
            }
        }
    };
}

named_setting! {
    /// `ged.method`: how graph edit distances are computed.
    GedMethodSetting {
        /// Exact A* search.
        Exact = "exact",
        /// The bipartite (assignment) upper bound.
        Bipartite = "bipartite",
        /// Exact when both graphs have at most `exact_max_nodes` nodes, else bipartite.
        Auto = "auto",
    }
}

named_setting! {
    /// `ged.normalize`: normalisation of a graph edit distance.
    GedNormalize {
        /// The raw cost.
        None = "none",
        /// Divided by |V1|+|V2|+|E1|+|E2|.
        Size = "size",
    }
}

named_setting! {
    /// `ged.refine`: refinement of the bipartite path.
    GedRefine {
        /// No refinement.
        None = "none",
        /// Integer-projected fixed point iterations.
        Ipfp = "ipfp",
        /// Pairwise swaps.
        Swap = "swap",
    }
}

named_setting! {
    /// `codebook.mode`: how batch similarity builds codebooks.
    CodebookMode {
        /// One codebook over every sequence.
        Library = "library",
        /// One codebook per pair.
        Pairwise = "pairwise",
    }
}

named_setting! {
    /// `alignment.symbols`: what Smith-Waterman aligns.
    SymbolKind {
        /// k-means labels (the paper).
        Clusters = "clusters",
        /// Projected key-frame embeddings.
        Embeddings = "embeddings",
    }
}

named_setting! {
    /// `metric`: how two motions are compared (batch similarity, eval, live matching).
    Metric {
        /// Key-frame graphs, codebook labels and Smith-Waterman (the paper).
        Paper = "paper",
        /// Per-frame strain signatures aligned by DTW.
        Signature = "signature",
        /// A weighted mean of the two similarities (`signature.fused_weight`).
        Fused = "fused",
    }
}

named_setting! {
    /// `signature.speed`: speed normalisation of the strain signature.
    SignatureSpeed {
        /// Strain as measured.
        None = "none",
        /// Strain divided by the running area-weighted mean strain.
        Running = "running",
    }
}

/// What to do with a frame that fails to read or does not fit the topology.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnError {
    /// Report it as an event and go on with the next frame.
    Skip,
    /// Report it and stop the stream (everything already emitted stays emitted).
    Stop,
}

/// `[input]`: how frames are read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputSettings {
    /// Frame rate used for time stamps when the files carry none (seconds = index / fps).
    pub fps: f64,
    /// `skip` or `stop` on a bad frame.
    pub on_error: OnError,
    /// The animation of a glTF recording named without `#ANIMATION` (`--animation`); empty: the file's
    /// only animation.
    pub animation: String,
}

impl Default for InputSettings {
    fn default() -> Self {
        Self { fps: 30.0, on_error: OnError::Skip, animation: String::new() }
    }
}

/// `[resample]`: optional resampling to a fixed rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ResampleSettings {
    /// Target frame rate; 0 turns resampling off (at most [`crate::io::resample::MAX_FPS`]).
    pub fps: f64,
    /// Widest gap between two input frames (seconds) that is interpolated across; wider gaps restart
    /// the resampling at the later frame and give a `frame_error` event.
    pub max_gap: f64,
}

impl Default for ResampleSettings {
    fn default() -> Self {
        Self { fps: 0.0, max_gap: 1.0 }
    }
}

/// `[strain]`: the strain kernel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StrainSettings {
    /// Excess strain above this (or not finite) is replaced by it and counted.
    pub cap: f64,
}

impl Default for StrainSettings {
    fn default() -> Self {
        Self { cap: 1e3 }
    }
}

/// `[labels]`: deformed/rigid labelling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LabelSettings {
    /// σ policy: `global`, `running`, `window=W`, `fixed=x`.
    pub sigma: SigmaPolicy,
    /// σ = sigma_scale · mean(e) (the paper's 2).
    pub sigma_scale: f64,
    /// Threshold τ on the normalised strain; deformed iff exp(-½(e/σ)²) < τ.
    pub tau: f64,
    /// Floor of σ for the mean-based policies.
    pub min_sigma: f64,
    /// Rounds of 1-ring smoothing of strain over edge-adjacent triangles before labelling (0 = off).
    pub smoothing: u32,
}

impl Default for LabelSettings {
    fn default() -> Self {
        Self { sigma: SigmaPolicy::Running, sigma_scale: 2.0, tau: 0.5, min_sigma: 1e-4, smoothing: 4 }
    }
}

/// `[segments]`: spatio-temporal segments and key frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SegmentSettings {
    /// Noise floor on the extent, as a fraction of the mesh's triangles.
    pub min_triangles: f64,
    /// Noise floor on the interval, in frames.
    pub min_frames: u64,
    /// Emission watermark of key frames.
    pub max_lag: MaxLag,
}

impl Default for SegmentSettings {
    fn default() -> Self {
        Self { min_triangles: 0.005, min_frames: 2, max_lag: MaxLag::Frames(32) }
    }
}

impl SegmentSettings {
    /// The paper's rule exactly: no noise floor, unlimited lag.
    pub fn paper() -> Self {
        Self { min_triangles: 0.0, min_frames: 1, max_lag: MaxLag::Unlimited }
    }

    /// The extent floor in triangles for a mesh of `n` triangles (at least 1).
    pub fn min_triangles_for(&self, n: usize) -> usize {
        ((self.min_triangles * n as f64).ceil() as usize).max(1)
    }
}

/// `[ged]`: graph edit distance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GedSettings {
    /// `exact`, `bipartite` or `auto` (exact when both graphs have at most `exact_max_nodes` nodes).
    pub method: GedMethodSetting,
    /// Size limit of `auto`'s exact method.
    pub exact_max_nodes: usize,
    /// Substitution cost between a deformed and a rigid node (0 = purely structural).
    pub relabel_cost: f64,
    /// `none` or `size` (divide by |V1|+|V2|+|E1|+|E2|).
    pub normalize: GedNormalize,
    /// Refinement of the bipartite path: `none`, `ipfp` or `swap`.
    pub refine: GedRefine,
}

impl Default for GedSettings {
    fn default() -> Self {
        Self {
            method: GedMethodSetting::Auto,
            exact_max_nodes: 8,
            relabel_cost: 1.0,
            normalize: GedNormalize::Size,
            refine: GedRefine::None,
        }
    }
}

/// `[codebook]`: embedding, PCA and k-means.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CodebookSettings {
    /// Number of prototypes chosen by farthest-point selection; 0 = every training graph (the paper).
    pub prototypes: usize,
    /// With `prototypes = 0`: above twice this many distinct training graphs, each graph's column is
    /// measured through the nearest of this many farthest-point prototypes (linear, not quadratic, in the
    /// library); 0 = never cap.
    pub prototype_cap: usize,
    /// Keep the fewest principal components explaining this share of the variance.
    pub pca_variance: f64,
    /// Keep exactly this many components instead (0 = use `pca_variance`).
    pub pca_components: usize,
    /// Number of clusters K.
    pub k: usize,
    /// k-means restarts (the best inertia wins).
    pub restarts: usize,
    /// Seed of k-means++ and prototype selection.
    pub seed: u64,
    /// Batch similarity: `library` (one codebook) or `pairwise` (one per pair).
    pub mode: CodebookMode,
}

impl Default for CodebookSettings {
    fn default() -> Self {
        Self {
            prototypes: 0,
            prototype_cap: 256,
            pca_variance: 0.95,
            pca_components: 0,
            k: 6,
            restarts: 8,
            seed: 1,
            mode: CodebookMode::Library,
        }
    }
}

/// `[alignment]`: Smith-Waterman and similarity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AlignmentSettings {
    /// Gap penalty ε = beta · D̄.
    pub beta: f64,
    /// Align `clusters` (k-means labels, the paper) or `embeddings` (projected key-frame vectors).
    pub symbols: SymbolKind,
    /// ρ normalisation: `geometric` (δ/√(δAA·δBB), the paper) or `shorter` (by the shorter sequence).
    pub normalize: Normalisation,
}

impl Default for AlignmentSettings {
    fn default() -> Self {
        Self { beta: 1.0 / 6.0, symbols: SymbolKind::Clusters, normalize: Normalisation::Geometric }
    }
}

/// `[matching]`: the live matcher.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MatchingSettings {
    /// Sliding window in key frames; 0 = everything since the start.
    pub window: usize,
    /// How many references a match event lists.
    pub top: usize,
    /// Per-frame matching (metric `signature` or `fused`): a `match` event every this many frames, and
    /// whenever the best reference changes.
    pub every: u64,
}

impl Default for MatchingSettings {
    fn default() -> Self {
        Self { window: 64, top: 3, every: 1 }
    }
}

/// `[watch]`: the directory watcher.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchSettings {
    /// Seconds to wait for a missing frame before reporting the gap and going on.
    pub gap_timeout: f64,
    /// Seconds a file's size must stay unchanged to count as complete when no close event comes.
    pub settle: f64,
    /// Parse attempts before a file is moved to `rejected/`.
    pub retries: u32,
}

impl Default for WatchSettings {
    fn default() -> Self {
        Self { gap_timeout: 5.0, settle: 0.5, retries: 3 }
    }
}

/// `[checkpoint]`: saved pipeline state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CheckpointSettings {
    /// Save the state every this many frames (and at shutdown).
    pub every: u64,
}

impl Default for CheckpointSettings {
    fn default() -> Self {
        Self { every: 100 }
    }
}

/// `[events]`: what goes into the event stream.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EventSettings {
    /// Emit a `frame` event for every frame (σ, deformed count, degenerate counts).
    pub frames: bool,
    /// Frame events also carry the frame's strain signature.
    pub signature: bool,
}

/// `[signature]`: the per-frame strain signature (issue 10) and its alignment by DTW.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SignatureSettings {
    /// Histogram bins over `[log_min, log_max]` of log10(excess strain).
    pub bins: usize,
    /// Lower end of the log10 range (strain below it, rigid motion included, falls in the first bin).
    pub log_min: f64,
    /// Upper end of the log10 range (strain above it falls in the last bin).
    pub log_max: f64,
    /// Speed normalisation: `none`, or `running` (strain divided by the running area-weighted mean).
    pub speed: SignatureSpeed,
    /// Strain against the frame this many steps back (1 = the previous frame, as the labels).
    pub lag: usize,
    /// Rounds of 1-ring smoothing of strain before the histogram (0 = off).
    pub smoothing: u32,
    /// Sakoe-Chiba band of the batch DTW, as a fraction of the longer sequence (0 = no band).
    pub band: f64,
    /// Weight of the signature similarity in `metric = "fused"` (the rest goes to the paper's ρ).
    pub fused_weight: f64,
    /// Forgetting factor of the live subsequence alignment per frame (1 = never forget).
    pub live_decay: f64,
}

impl Default for SignatureSettings {
    fn default() -> Self {
        Self {
            bins: 24,
            log_min: -7.0,
            log_max: 1.0,
            speed: SignatureSpeed::None,
            lag: 4,
            smoothing: 0,
            band: 0.0,
            fused_weight: 0.5,
            live_decay: 0.97,
        }
    }
}

/// The whole configuration. `Config::default()` equals `config/default.toml` (a test checks it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Named bundle of defaults applied before the file's and `--set` keys: `strainmatch` (the built-in
    /// defaults) or `paper` (the metric exactly as DESIGN §2 specifies it, every §2.9 remedy off). See
    /// [`Preset`].
    pub preset: Preset,
    /// The similarity metric: `paper` (key-frame graphs, codebook, Smith-Waterman), `signature` (per-frame
    /// strain signatures aligned by DTW) or `fused` (a weighted mean of the two ρ).
    pub metric: Metric,
    /// Frame input.
    pub input: InputSettings,
    /// Resampling.
    pub resample: ResampleSettings,
    /// Strain kernel.
    pub strain: StrainSettings,
    /// Labels.
    pub labels: LabelSettings,
    /// Segments and key frames.
    pub segments: SegmentSettings,
    /// Graph edit distance.
    pub ged: GedSettings,
    /// Codebook.
    pub codebook: CodebookSettings,
    /// Alignment.
    pub alignment: AlignmentSettings,
    /// Live matching.
    pub matching: MatchingSettings,
    /// Directory watch.
    pub watch: WatchSettings,
    /// Checkpoints.
    pub checkpoint: CheckpointSettings,
    /// Event stream.
    pub events: EventSettings,
    /// Strain signatures.
    pub signature: SignatureSettings,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            preset: Preset::Strainmatch,
            metric: Metric::Signature,
            input: InputSettings::default(),
            resample: ResampleSettings::default(),
            strain: StrainSettings::default(),
            labels: LabelSettings::default(),
            segments: SegmentSettings::default(),
            ged: GedSettings::default(),
            codebook: CodebookSettings::default(),
            alignment: AlignmentSettings::default(),
            matching: MatchingSettings::default(),
            watch: WatchSettings::default(),
            checkpoint: CheckpointSettings::default(),
            events: EventSettings::default(),
            signature: SignatureSettings::default(),
        }
    }
}

/// A named bundle of defaults (the top-level `preset` key).
///
/// Precedence, lowest first: the built-in defaults, the preset's keys, the config file's keys, the `--set`
/// keys. So `--set preset=paper --set ged.normalize=size` is the paper's metric with size normalisation
/// only. The preset itself is read from `--set preset=...` (the last one wins), else from the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// The built-in defaults: the paper's metric with the two remedies of DESIGN §2.9 that the evaluation in
    /// `docs/results.md` favoured, `labels.smoothing = 4` and `ged.normalize = "size"`.
    Strainmatch,
    /// The similarity metric exactly as DESIGN §2 specifies it, every remedy of §2.9 off:
    /// `ged.normalize = "none"`, `ged.refine = "none"` (plain bipartite paths), `alignment.symbols =
    /// "clusters"` (k-means labels), `alignment.normalize = "geometric"` (ρ = δAB/√(δAA·δBB)),
    /// `codebook.mode = "library"` (one codebook, as for the paper's similarity matrix), `labels.smoothing
    /// = 0`, `codebook.prototype_cap = 0` (every training graph a prototype, measured directly), `metric =
    /// "paper"`. DESIGN's own documented choices stay as they are (σ `running`, the noise floor, `max_lag`
    /// 32, `relabel_cost` 1); their paper values are one key away each (`labels.sigma = "global"`,
    /// `segments.min_triangles = 0`, `segments.min_frames = 1`, `segments.max_lag = "unlimited"`,
    /// `ged.relabel_cost = 0`).
    Paper,
}

impl Preset {
    /// Every preset.
    pub const ALL: [Preset; 2] = [Preset::Strainmatch, Preset::Paper];

    /// The name used in the `preset` key.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Strainmatch => "strainmatch",
            Preset::Paper => "paper",
        }
    }

    /// The keys this preset sets, as `section.key = value` (applied over the built-in defaults).
    pub fn keys(self) -> &'static [(&'static str, &'static str)] {
        match self {
            Preset::Strainmatch => &[],
            Preset::Paper => &[
                ("ged.normalize", "\"none\""),
                ("ged.refine", "\"none\""),
                ("alignment.symbols", "\"clusters\""),
                ("alignment.normalize", "\"geometric\""),
                ("codebook.mode", "\"library\""),
                ("labels.smoothing", "0"),
                ("codebook.prototype_cap", "0"),
                ("metric", "\"paper\""),
            ],
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Preset::ALL.into_iter().find(|p| p.name() == s.trim()).ok_or_else(|| {
            format!("preset {s:?}: expected \"strainmatch\" (the defaults) or \"paper\" (DESIGN §2, no remedies)")
        })
    }
}

/// The preset named by the overrides (last `preset=` wins) or else by the file's table.
fn chosen_preset(table: &toml::Table, overrides: &[String], origin: &str) -> Result<Preset, ConfigError> {
    let from_set = overrides.iter().rev().find_map(|o| {
        let (k, v) = o.split_once('=')?;
        (k.trim() == "preset").then(|| v.trim().trim_matches('"').to_string())
    });
    let (name, origin) = match from_set {
        Some(n) => (n, "--set".to_string()),
        None => match table.get("preset") {
            None => return Ok(Preset::Strainmatch),
            Some(toml::Value::String(s)) => (s.clone(), origin.to_string()),
            Some(other) => (other.to_string(), origin.to_string()),
        },
    };
    name.parse().map_err(|reason| ConfigError::Parse { origin, reason })
}

/// Merges `over` into `base`, key by key inside tables (values of `over` win).
fn merge_tables(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_tables(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

impl Config {
    /// Reads `path` (if any), applies `overrides` (`key=value`, dotted keys) and validates.
    pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<Config, ConfigError> {
        let text = match path {
            Some(p) => std::fs::read_to_string(p)
                .map_err(|e| ConfigError::Read { path: p.display().to_string(), reason: e.to_string() })?,
            None => String::new(),
        };
        let origin = path.map(|p| p.display().to_string()).unwrap_or_else(|| "(built-in)".into());
        Self::from_toml_str(&text, &origin, overrides)
    }

    /// As [`Config::load`], from TOML text.
    pub fn from_toml_str(text: &str, origin: &str, overrides: &[String]) -> Result<Config, ConfigError> {
        let file: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| ConfigError::Parse { origin: origin.into(), reason: e.to_string() })?;
        let preset = chosen_preset(&file, overrides, origin)?;
        let mut table = toml::Table::new();
        for (key, value) in preset.keys() {
            apply_override(&mut table, &format!("{key}={value}"))?;
        }
        merge_tables(&mut table, file);
        let mut problems = Vec::new();
        let mut set_keys = Vec::new();
        for o in overrides {
            match apply_override(&mut table, o) {
                Ok(key) => set_keys.push(key),
                Err(e) => problems.push(e.to_string()),
            }
        }
        let config = match toml::Value::Table(table.clone()).try_into::<Config>() {
            Ok(c) if problems.is_empty() => c,
            Ok(c) => {
                if let Err(ConfigError::Invalid(more)) = c.validate() {
                    problems.extend(more);
                }
                return Err(ConfigError::Invalid(problems));
            }
            Err(whole) => {
                let (found, bad) = key_problems(&table, &set_keys, origin);
                let none_found = found.is_empty();
                problems.extend(found);
                if none_found {
                    problems.push(format!("{origin}: {}", whole.to_string().trim()));
                }
                // The keys that do parse are still checked, so that one run reports every problem.
                let mut rest = table;
                for key in &bad {
                    remove_key(&mut rest, key);
                }
                if let Ok(c) = toml::Value::Table(rest).try_into::<Config>()
                    && let Err(ConfigError::Invalid(more)) = c.validate()
                {
                    problems.extend(more);
                }
                return Err(ConfigError::Invalid(problems));
            }
        };
        config.validate()?;
        Ok(config)
    }

    /// The configuration as TOML (what `strainmatch config` prints).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the configuration serialises to TOML")
    }

    /// A stable digest of the settings that shape a stream's events (everything but `[watch]` and
    /// `[checkpoint]`, which only say how the stream is followed and saved): checkpoints record it, and a
    /// state made under another configuration is refused.
    pub fn stream_digest(&self) -> u64 {
        let mut c = self.clone();
        c.watch = WatchSettings::default();
        c.checkpoint = CheckpointSettings::default();
        crate::checkpoint::fingerprint(c.to_toml().as_bytes())
    }

    /// Checks values, reporting every problem at once.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let mut p = Vec::new();
        let mut check = |ok: bool, msg: &str| {
            if !ok {
                p.push(msg.to_string());
            }
        };
        check(self.input.fps > 0.0 && self.input.fps.is_finite(), "input.fps must be a positive number");
        check(
            self.resample.fps >= 0.0 && self.resample.fps <= crate::io::resample::MAX_FPS,
            "resample.fps must be in [0, 1000] (0 = off)",
        );
        check(
            self.resample.max_gap > 0.0
                && self.resample.max_gap * self.resample.fps <= crate::io::resample::MAX_FRAMES_PER_GAP,
            "resample.max_gap must be > 0 and max_gap * fps at most 100000 frames",
        );
        check(self.strain.cap > 0.0, "strain.cap must be > 0");
        check(self.labels.sigma_scale > 0.0, "labels.sigma_scale must be > 0");
        check(self.labels.tau > 0.0 && self.labels.tau < 1.0, "labels.tau must be in (0, 1)");
        check(self.labels.min_sigma >= 0.0, "labels.min_sigma must be >= 0");
        if let SigmaPolicy::Window(w) = self.labels.sigma {
            check(w > 0, "labels.sigma window must be at least 1 frame");
        }
        if let SigmaPolicy::Fixed(x) = self.labels.sigma {
            check(x >= 0.0 && x.is_finite(), "labels.sigma fixed must be a finite value >= 0");
        }
        check(
            (0.0..=1.0).contains(&self.segments.min_triangles),
            "segments.min_triangles is a fraction of the mesh's triangles, in [0, 1]",
        );
        check(self.segments.min_frames >= 1, "segments.min_frames must be >= 1");
        check(self.ged.relabel_cost >= 0.0, "ged.relabel_cost must be >= 0");
        check(
            self.codebook.pca_variance > 0.0 && self.codebook.pca_variance <= 1.0,
            "codebook.pca_variance must be in (0, 1]",
        );
        check(self.codebook.k >= 1, "codebook.k must be >= 1");
        check(self.codebook.restarts >= 1, "codebook.restarts must be >= 1");
        check(self.alignment.beta >= 0.0, "alignment.beta must be >= 0");
        check(self.matching.top >= 1, "matching.top must be >= 1");
        check(self.watch.gap_timeout >= 0.0, "watch.gap_timeout must be >= 0");
        check(self.watch.settle >= 0.0, "watch.settle must be >= 0");
        check(self.checkpoint.every >= 1, "checkpoint.every must be >= 1");
        let sig = &self.signature;
        check((1..=1024).contains(&sig.bins), "signature.bins must be in 1..=1024");
        check(
            sig.log_min.is_finite() && sig.log_max.is_finite() && sig.log_min < sig.log_max,
            "signature.log_min must be finite and below signature.log_max",
        );
        check((1..=64).contains(&sig.lag), "signature.lag must be in 1..=64");
        check((0.0..=1.0).contains(&sig.band), "signature.band must be in [0, 1] (0 = no band)");
        check((0.0..=1.0).contains(&sig.fused_weight), "signature.fused_weight must be in [0, 1]");
        check(sig.live_decay > 0.0 && sig.live_decay <= 1.0, "signature.live_decay must be in (0, 1]");
        check(self.matching.every >= 1, "matching.every must be >= 1");
        if p.is_empty() { Ok(()) } else { Err(ConfigError::Invalid(p)) }
    }
}

/// Applies one `key=value` override to a TOML table. The value is read as TOML when it parses as
/// such (numbers, booleans, inline tables), else as a plain string (`unlimited`, `window=8`).
fn apply_override(table: &mut toml::Table, o: &str) -> Result<String, ConfigError> {
    let (key, value) = o.split_once('=').ok_or_else(|| ConfigError::BadOverride(o.into()))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(|k| k.trim().is_empty()) {
        return Err(ConfigError::BadOverride(o.into()));
    }
    let value = value.trim();
    let parsed: toml::Value = format!("x = {value}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("x"))
        .unwrap_or_else(|| toml::Value::String(value.to_string()));
    let parts: Vec<&str> = key.split('.').map(str::trim).collect();
    let mut cur = table;
    for part in &parts[..parts.len() - 1] {
        let entry = cur.entry(part.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = match entry {
            toml::Value::Table(t) => t,
            _ => return Err(ConfigError::BadOverride(o.into())),
        };
    }
    cur.insert(parts[parts.len() - 1].to_string(), parsed);
    Ok(parts.join("."))
}

/// Every key of `table` whose value does not fit, each tried alone over the built-in defaults, in the user's
/// words: where it came from, the key, the value, and what is allowed.
fn key_problems(table: &toml::Table, set_keys: &[String], origin: &str) -> (Vec<String>, Vec<String>) {
    let mut leaves = Vec::new();
    collect_leaves(table, "", &mut leaves);
    let (mut problems, mut bad) = (Vec::new(), Vec::new());
    for (key, value) in leaves {
        let mut alone = toml::Table::new();
        let mut cur = &mut alone;
        let parts: Vec<&str> = key.split('.').collect();
        for part in &parts[..parts.len() - 1] {
            cur = match cur.entry(part.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new())) {
                toml::Value::Table(t) => t,
                _ => unreachable!("just inserted a table"),
            };
        }
        cur.insert(parts[parts.len() - 1].to_string(), value.clone());
        if let Err(e) = toml::Value::Table(alone).try_into::<Config>() {
            let from = if set_keys.contains(&key) { "--set".to_string() } else { origin.to_string() };
            let reason = e.to_string();
            // toml says `unknown variant ..., expected ...` then `in `key``: the key is already named.
            let reason = reason.trim().lines().next().unwrap_or("").trim().to_string();
            problems.push(format!("{from}: {key} = {value}: {reason}"));
            bad.push(key);
        }
    }
    (problems, bad)
}

fn remove_key(table: &mut toml::Table, key: &str) {
    match key.split_once('.') {
        None => {
            table.remove(key);
        }
        Some((head, rest)) => {
            if let Some(toml::Value::Table(t)) = table.get_mut(head) {
                remove_key(t, rest);
            }
        }
    }
}

fn collect_leaves(table: &toml::Table, prefix: &str, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in table {
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match v {
            toml::Value::Table(t) if !is_value_table(&key) => collect_leaves(t, &key, out),
            _ => out.push((key, v.clone())),
        }
    }
}

/// Keys whose value may itself be a table.
fn is_value_table(key: &str) -> bool {
    key == "labels.sigma"
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_and_unknown_keys() {
        let c = Config::from_toml_str("", "t", &["segments.max_lag=unlimited".into(), "labels.sigma=window=8".into()])
            .unwrap();
        assert_eq!(c.segments.max_lag, MaxLag::Unlimited);
        assert_eq!(c.labels.sigma, SigmaPolicy::Window(8));
        let c = Config::from_toml_str("[labels]\nsigma = { fixed = 0.5 }\n", "t", &[]).unwrap();
        assert_eq!(c.labels.sigma, SigmaPolicy::Fixed(0.5));
        let e = Config::from_toml_str("[labels]\nsigmaa = 1\n", "t", &[]).unwrap_err();
        assert!(e.to_string().contains("sigmaa"), "{e}");
        let e = Config::from_toml_str("", "t", &["nope.x=1".into()]).unwrap_err();
        assert!(e.to_string().contains("nope"), "{e}");
        let e = Config::from_toml_str("", "t", &["x".into(), "y=1".into()]).unwrap_err();
        assert!(matches!(&e, ConfigError::Invalid(v) if v.len() == 2 && v[0].contains("expected key=value")), "{e}");
    }

    #[test]
    fn every_invalid_set_is_reported_at_once_in_user_words() {
        let sets: Vec<String> = [
            "segments.max_lag=-3",
            "ged.method=fast",
            "alignment.symbols=words",
            "labels.tau=2",
            "codebook.k=0",
            "segments.nope=1",
            "preset=strainmatch",
        ]
        .map(String::from)
        .into();
        let e = Config::from_toml_str("", "t", &sets).unwrap_err();
        let ConfigError::Invalid(problems) = &e else { panic!("{e}") };
        assert_eq!(problems.len(), 6, "{problems:#?}");
        let text = e.to_string();
        for needle in [
            "segments.max_lag = -3",
            "a number of frames (0 or more) or \"unlimited\"",
            "ged.method = \"fast\"",
            "exact",
            "alignment.symbols = \"words\"",
            "embeddings",
            "labels.tau must be in (0, 1)",
            "codebook.k must be >= 1",
            "segments.nope",
            "--set",
        ] {
            assert!(text.contains(needle), "missing {needle:?} in:\n{text}");
        }
        // A file's bad values are reported with the file's name.
        let e =
            Config::from_toml_str("[ged]\nrefine = \"anneal\"\n", "my.toml", &["ged.method=fast".into()]).unwrap_err();
        let text = e.to_string();
        assert!(text.contains("my.toml: ged.refine") && text.contains("--set: ged.method"), "{text}");
    }

    #[test]
    fn the_printed_configuration_reads_back_the_same() {
        let c = Config::from_toml_str(
            "",
            "t",
            &["preset=paper".into(), "segments.max_lag=unlimited".into(), "labels.sigma=window=8".into()],
        )
        .unwrap();
        let text = c.to_toml();
        assert!(text.contains("preset = \"paper\"") && text.contains("max_lag = \"unlimited\""), "{text}");
        assert_eq!(Config::from_toml_str(&text, "printed", &[]).unwrap(), c);
        assert_eq!(c.stream_digest(), Config::from_toml_str(&text, "printed", &[]).unwrap().stream_digest());
        assert_ne!(c.stream_digest(), Config::default().stream_digest());
    }

    #[test]
    fn validation_reports_every_problem() {
        let e = Config::from_toml_str("", "t", &["labels.tau=2".into(), "codebook.k=0".into()]).unwrap_err();
        match e {
            ConfigError::Invalid(v) => assert_eq!(v.len(), 2, "{v:?}"),
            other => panic!("{other}"),
        }
    }
}
