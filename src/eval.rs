//! Retrieval quality of the similarity metric on a labelled set of recordings (issue 6, DESIGN §2.9):
//! ROOT holds one folder per class, each holding sequences (directories of frames or `.pc2` files); this
//! module computes the similarity matrix (through [`crate::batch`]) and scores same-class retrieval:
//! leave-one-out nearest-neighbour accuracy, mean average precision, mean within- and between-class
//! similarity, a per-class breakdown, timings and, optionally, the same scores at each stage of the
//! pipeline (raw GED embedding, PCA, k-means labels, alignment) to show where information is lost.
//!
//! It owns the metric functions ([`nearest_neighbour_accuracy`], [`mean_average_precision`],
//! [`within_between`]), which are pure, and [`evaluate`], whose only I/O is listing ROOT and reading the
//! recordings through `batch`. It writes nothing: the `eval` command writes the text, JSON and heat map.
//!
//! Conventions, chosen so that numbers are never flattering: a class with one sequence is a *distractor*
//! (a candidate for every query, never a query itself, since it has nothing to retrieve); ties in a row
//! of the matrix are broken against the query (among equally similar candidates, those of another class
//! rank first, then by index), so a constant row scores as badly as it can.

use std::path::{Path, PathBuf};
use std::time::Instant;

use std::sync::atomic::{AtomicUsize, Ordering};

use serde::Serialize;

use crate::align::similarity::similarity_matrix;
use crate::align::{Scoring, Symbol};
use crate::batch::{self, BatchError, Keep, SequenceRun};
use crate::codebook::Codebook;
use crate::config::{Config, Metric};
use crate::graph::KeyFrameGraph;
use crate::graph::ged::{Ged, distance_matrix};
use crate::pipeline::reference_symbols;
use crate::report::pipe_table;

/// Why an evaluation failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// ROOT or a class folder cannot be listed.
    #[error("{path}: cannot list the folder ({reason}); eval needs ROOT/CLASS/SEQUENCE")]
    List {
        /// Folder.
        path: String,
        /// OS error text.
        reason: String,
    },
    /// ROOT holds no sequence at all.
    #[error(
        "{0}: no sequence found; eval needs one folder per class under ROOT, each holding sequences \
         (directories of frame files, or .pc2 files with their mesh beside them)"
    )]
    Empty(String),
    /// No class has two sequences, so there is nothing to retrieve.
    #[error("{0}: every class has a single sequence; retrieval needs at least one class with two or more")]
    NoQueries(String),
    /// Segmenting or comparing the sequences failed.
    #[error(transparent)]
    Batch(#[from] BatchError),
    /// Sequences with problems, without `keep_going`.
    #[error(transparent)]
    Refused(#[from] crate::report::BatchRefusal),
    /// The GED settings are invalid (stage diagnostics).
    #[error("stage diagnostics: {0}")]
    Ged(String),
}

/// A recording with its class.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize)]
pub struct ClassedSequence {
    /// The class (its folder name under ROOT).
    pub class: String,
    /// The recording: a directory of frames or a `.pc2` file.
    pub path: PathBuf,
}

/// Lists ROOT's classes and their sequences, ordered by class name, then by sequence path. In a class
/// folder, every subdirectory is a sequence of frame files and every `.pc2` file is a point cache (its
/// mesh, an OBJ or PLY of the same stem beside it, is not a sequence of its own); every `.gltf`/`.glb` file
/// is one sequence per animation (`FILE.gltf#ANIMATION`); other files are ignored.
/// Hidden entries (starting with `.`) are skipped.
pub fn discover(root: &Path) -> Result<Vec<ClassedSequence>, EvalError> {
    let list = |dir: &Path| -> Result<Vec<PathBuf>, EvalError> {
        let err = |e: std::io::Error| EvalError::List { path: dir.display().to_string(), reason: e.to_string() };
        let mut out = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(err)? {
            let path = entry.map_err(err)?.path();
            let hidden = path.file_name().and_then(|n| n.to_str()).is_none_or(|n| n.starts_with('.'));
            if !hidden {
                out.push(path);
            }
        }
        out.sort();
        Ok(out)
    };
    let mut found = Vec::new();
    for class_dir in list(root)?.into_iter().filter(|p| p.is_dir()) {
        let class = batch::sequence_name(&class_dir);
        for path in list(&class_dir)? {
            let is_pc2 = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("pc2"));
            if crate::gltf::is_gltf_path(&path) && path.is_file() {
                // A glTF file stands for one sequence per animation.
                let asset = crate::gltf::Asset::open(&path)
                    .map_err(|e| EvalError::List { path: path.display().to_string(), reason: e.to_string() })?;
                for name in asset.animation_names() {
                    let path = PathBuf::from(format!("{}#{name}", path.display()));
                    found.push(ClassedSequence { class: class.clone(), path });
                }
            } else if path.is_dir() || (is_pc2 && path.is_file()) {
                found.push(ClassedSequence { class: class.clone(), path });
            }
        }
    }
    if found.is_empty() {
        return Err(EvalError::Empty(root.display().to_string()));
    }
    Ok(found)
}

/// The order of candidates for query `i` in row `row`, best first: by similarity (descending), ties
/// broken against the query (other-class candidates first), then by index. NaN ranks last.
fn ranking(row: &[f64], i: usize, classes: &[usize]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..row.len()).filter(|&j| j != i).collect();
    let key = |j: usize| if row[j].is_nan() { f64::NEG_INFINITY } else { row[j] };
    order.sort_by(|&a, &b| {
        key(b)
            .total_cmp(&key(a))
            .then_with(|| (classes[a] == classes[i]).cmp(&(classes[b] == classes[i])))
            .then(a.cmp(&b))
    });
    order
}

/// Whether sequence `i` is a query: its class has another member.
fn is_query(i: usize, classes: &[usize]) -> bool {
    classes.iter().enumerate().any(|(j, &c)| j != i && c == classes[i])
}

/// The leave-one-out nearest neighbour of every query (`None` for distractors): the most similar other
/// sequence, ties broken against the query (see the module doc).
pub fn nearest_neighbours(matrix: &[Vec<f64>], classes: &[usize]) -> Vec<Option<usize>> {
    (0..classes.len())
        .map(|i| if is_query(i, classes) { ranking(&matrix[i], i, classes).first().copied() } else { None })
        .collect()
}

/// Share of queries whose nearest neighbour has their class (0 when there is no query).
pub fn nearest_neighbour_accuracy(matrix: &[Vec<f64>], classes: &[usize]) -> f64 {
    let nn = nearest_neighbours(matrix, classes);
    let (mut hits, mut queries) = (0usize, 0usize);
    for (i, n) in nn.iter().enumerate() {
        if let Some(j) = n {
            queries += 1;
            hits += usize::from(classes[*j] == classes[i]);
        }
    }
    if queries == 0 { 0.0 } else { hits as f64 / queries as f64 }
}

/// Average precision of query `i` (`None` for a distractor): the mean, over the other members of its
/// class, of the precision at their rank.
pub fn average_precision(matrix: &[Vec<f64>], classes: &[usize], i: usize) -> Option<f64> {
    if !is_query(i, classes) {
        return None;
    }
    let (mut hits, mut sum) = (0usize, 0.0);
    for (rank, j) in ranking(&matrix[i], i, classes).into_iter().enumerate() {
        if classes[j] == classes[i] {
            hits += 1;
            sum += hits as f64 / (rank + 1) as f64;
        }
    }
    Some(sum / hits as f64)
}

/// Mean of [`average_precision`] over the queries (0 when there is none).
pub fn mean_average_precision(matrix: &[Vec<f64>], classes: &[usize]) -> f64 {
    let ap: Vec<f64> = (0..classes.len()).filter_map(|i| average_precision(matrix, classes, i)).collect();
    if ap.is_empty() { 0.0 } else { ap.iter().sum::<f64>() / ap.len() as f64 }
}

/// Mean similarity over ordered pairs `i ≠ j` of the same class, and over pairs of different classes
/// (each 0 when there is no such pair). Both triangles of the matrix count, so an asymmetric matrix is
/// averaged fairly.
pub fn within_between(matrix: &[Vec<f64>], classes: &[usize]) -> (f64, f64) {
    let (mut w, mut nw, mut b, mut nb) = (0.0, 0usize, 0.0, 0usize);
    for (i, row) in matrix.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            if i == j {
                continue;
            }
            if classes[i] == classes[j] {
                w += v;
                nw += 1;
            } else {
                b += v;
                nb += 1;
            }
        }
    }
    (if nw == 0 { 0.0 } else { w / nw as f64 }, if nb == 0 { 0.0 } else { b / nb as f64 })
}

/// NN accuracy of a random ranking: the mean over queries of (class size − 1) / (n − 1).
pub fn chance_accuracy(classes: &[usize]) -> f64 {
    let n = classes.len();
    let rates: Vec<f64> = (0..n)
        .filter(|&i| is_query(i, classes))
        .map(|i| (classes.iter().filter(|&&c| c == classes[i]).count() - 1) as f64 / (n - 1) as f64)
        .collect();
    if rates.is_empty() { 0.0 } else { rates.iter().sum::<f64>() / rates.len() as f64 }
}

/// Retrieval scores of one similarity matrix.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Retrieval {
    /// Leave-one-out nearest-neighbour accuracy over the queries.
    pub nn_accuracy: f64,
    /// Mean average precision over the queries.
    pub map: f64,
    /// Mean similarity between two sequences of the same class.
    pub within: f64,
    /// Mean similarity between sequences of different classes.
    pub between: f64,
}

impl Retrieval {
    /// The scores of `matrix` for sequences of `classes`.
    pub fn of(matrix: &[Vec<f64>], classes: &[usize]) -> Self {
        let (within, between) = within_between(matrix, classes);
        Self {
            nn_accuracy: nearest_neighbour_accuracy(matrix, classes),
            map: mean_average_precision(matrix, classes),
            within,
            between,
        }
    }
}

/// One class's share of the scores.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassScore {
    /// Class name.
    pub class: String,
    /// Sequences in it.
    pub sequences: usize,
    /// Queries among them (0 for a distractor class of one).
    pub queries: usize,
    /// Queries whose nearest neighbour is of this class.
    pub nn_hits: usize,
    /// Mean average precision of its queries (0 without queries).
    pub map: f64,
    /// Mean similarity between two of its sequences.
    pub within: f64,
    /// Mean similarity of its sequences to the others.
    pub between: f64,
}

/// One sequence as the evaluation saw it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SequenceSummary {
    /// Name (folder or file stem).
    pub name: String,
    /// Class.
    pub class: String,
    /// Frames processed.
    pub frames: usize,
    /// Key frames.
    pub key_frames: usize,
    /// Mean node count of its key-frame graphs.
    pub mean_nodes: f64,
    /// Nearest neighbour (index), for queries.
    pub nearest: Option<usize>,
    /// Average precision, for queries.
    pub average_precision: Option<f64>,
}

/// Retrieval scored at one stage of the pipeline (library mode, `EvalOptions::stages`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageScore {
    /// What the sequences were compared by.
    pub stage: String,
    /// The scores.
    pub retrieval: Retrieval,
    /// The scores of the `EvalOptions::focus` queries.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub focus: Option<FocusScore>,
}

/// Wall-clock seconds per phase.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Timings {
    /// Reading and segmenting every sequence.
    pub segment: f64,
    /// Codebook training (library mode) or all pairwise codebooks and alignments (pairwise mode).
    pub codebook: f64,
    /// Alignment of every pair (library mode).
    pub align: f64,
    /// Stage diagnostics (0 unless asked).
    pub stages: f64,
    /// Everything.
    pub total: f64,
}

/// What [`evaluate`] found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// ROOT.
    pub root: String,
    /// The configuration used (with its preset).
    pub config: Config,
    /// Class names, sorted.
    pub classes: Vec<String>,
    /// Per sequence, in matrix order (by class, then name).
    pub sequences: Vec<SequenceSummary>,
    /// Class index of each sequence.
    pub class_of: Vec<usize>,
    /// The similarity matrix ρ.
    pub rho: Vec<Vec<f64>>,
    /// Scores over all queries.
    pub retrieval: Retrieval,
    /// NN accuracy of a random ranking, for comparison.
    pub chance_nn_accuracy: f64,
    /// Scores over the queries of `EvalOptions::focus` classes only (all sequences stay candidates).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub focus: Option<FocusScore>,
    /// Per class.
    pub per_class: Vec<ClassScore>,
    /// Confusion of the nearest neighbour: `confusion[c][d]` queries of class `c` whose nearest neighbour is
    /// of class `d` (classes in [`EvalReport::classes`] order).
    pub confusion: Vec<Vec<usize>>,
    /// Per stage (with `EvalOptions::stages`, library mode).
    pub stages: Vec<StageScore>,
    /// Timings.
    pub timings: Timings,
    /// Frame warnings and the sequences skipped or truncated (`keep_going`), for stderr.
    #[serde(skip)]
    pub warnings: Vec<String>,
    /// What was skipped, for the exit code.
    #[serde(skip)]
    pub outcome: crate::report::Outcome,
}

/// Scores restricted to the queries of some classes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FocusScore {
    /// The classes.
    pub classes: Vec<String>,
    /// Their queries.
    pub queries: usize,
    /// NN accuracy over their queries.
    pub nn_accuracy: f64,
    /// Mean average precision over their queries.
    pub map: f64,
}

/// Options of [`evaluate`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EvalOptions {
    /// Also score each stage of the pipeline (library mode only; costs a second GED embedding).
    pub stages: bool,
    /// Classes whose queries get a score of their own (e.g. the motion-capture classes).
    pub focus: Vec<String>,
    /// Skip unreadable sequences and use those with rejected frames (see [`crate::report::check_batch`]);
    /// without it, any such sequence refuses the evaluation.
    pub keep_going: bool,
}

/// Pairwise Euclidean distances of per-sequence descriptors, negated into a similarity (higher = closer).
/// A sequence without descriptor (no key frame) is at −∞ from everything.
fn negative_distances(descriptors: &[Option<Vec<f64>>]) -> Vec<Vec<f64>> {
    descriptors
        .iter()
        .map(|a| {
            descriptors
                .iter()
                .map(|b| match (a, b) {
                    (Some(a), Some(b)) => -a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt(),
                    _ => f64::NEG_INFINITY,
                })
                .collect()
        })
        .collect()
}

/// The mean of some vectors (`None` for none).
fn mean_vector<'a>(rows: impl Iterator<Item = &'a [f64]>) -> Option<Vec<f64>> {
    let mut sum: Option<Vec<f64>> = None;
    let mut n = 0usize;
    for r in rows {
        let s = sum.get_or_insert_with(|| vec![0.0; r.len()]);
        for (a, b) in s.iter_mut().zip(r) {
            *a += b;
        }
        n += 1;
    }
    sum.map(|s| s.into_iter().map(|x| x / n as f64).collect())
}

/// A stage's name and its sequence × sequence similarity matrix.
type StageMatrix = (String, Vec<Vec<f64>>);

/// Retrieval by each stage's information, each sequence reduced to an order-free mean (so that only the
/// stage's content is judged): per-triangle strain and deformed share over the frames (before any graph),
/// then over key frames: graph size (nodes, edges), raw GED embedding, PCA projection, k-means label
/// histogram.
fn stage_matrices(runs: &[SequenceRun], codebook: &Codebook, config: &Config) -> Result<Vec<StageMatrix>, EvalError> {
    // Per-triangle means over the frames: comparable only between sequences of one mesh, so a pair of
    // different meshes is never retrieved at these stages.
    let per_triangle = |rows: &dyn Fn(&SequenceRun) -> Vec<Vec<f64>>| -> Vec<Vec<f64>> {
        let descriptors: Vec<(usize, Option<Vec<f64>>)> = runs
            .iter()
            .map(|r| (r.topology.triangle_count(), mean_vector(rows(r).iter().map(Vec::as_slice))))
            .collect();
        let mut m = negative_distances(&descriptors.iter().map(|d| d.1.clone()).collect::<Vec<_>>());
        for (i, row) in m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                if descriptors[i].0 != descriptors[j].0 {
                    *v = f64::NEG_INFINITY;
                }
            }
        }
        m
    };
    let strain = per_triangle(&|r| r.strain.clone());
    let labels =
        per_triangle(&|r| r.labels.iter().map(|l| l.iter().map(|&b| f64::from(u8::from(b))).collect()).collect());
    let graphs: Vec<Vec<&KeyFrameGraph>> =
        runs.iter().map(|r| r.key_frames().into_iter().map(|k| &k.graph).collect()).collect();
    let size: Vec<Option<Vec<f64>>> = graphs
        .iter()
        .map(|gs| {
            let rows: Vec<Vec<f64>> = gs.iter().map(|g| vec![g.node_count() as f64, g.edge_count() as f64]).collect();
            mean_vector(rows.iter().map(Vec::as_slice))
        })
        .collect();
    let ged = Ged::new(&config.ged).map_err(|e| EvalError::Ged(e.to_string()))?;
    let all: Vec<&KeyFrameGraph> = graphs.iter().flatten().copied().collect();
    let prototypes: Vec<&KeyFrameGraph> = codebook.prototypes.iter().collect();
    let (flat, _) = distance_matrix(&ged, &all, &prototypes);
    let m = prototypes.len();
    let mut next = 0usize;
    let raw: Vec<Option<Vec<f64>>> = graphs
        .iter()
        .map(|gs| {
            let rows = (next..next + gs.len()).map(|r| &flat[r * m..(r + 1) * m]);
            next += gs.len();
            mean_vector(rows)
        })
        .collect();
    let pca: Vec<Option<Vec<f64>>> =
        codebook.references.iter().map(|r| mean_vector(r.embeddings.iter().map(Vec::as_slice))).collect();
    let k = codebook.k();
    let histogram: Vec<Option<Vec<f64>>> = codebook
        .references
        .iter()
        .map(|r| {
            let rows: Vec<Vec<f64>> =
                r.labels.iter().map(|&l| (0..k).map(|c| f64::from(u8::from(c == l))).collect()).collect();
            mean_vector(rows.iter().map(Vec::as_slice))
        })
        .collect();
    let mut out = vec![
        ("strain (mean per triangle, same mesh only)".to_string(), strain),
        ("labels (deformed share per triangle, same mesh only)".to_string(), labels),
    ];
    out.extend(
        [
            ("graph size (mean nodes, edges)", size),
            ("raw GED embedding (mean)", raw),
            ("PCA projection (mean)", pca),
            ("k-means labels (histogram)", histogram),
        ]
        .into_iter()
        .map(|(stage, d)| (stage.to_string(), negative_distances(&d))),
    );
    Ok(out)
}

/// The library-mode matrix over an already trained codebook (what `batch::similarity` computes).
fn library_matrix(codebook: &Codebook, config: &Config, names: &[String]) -> Result<Vec<Vec<f64>>, EvalError> {
    let embeddings = config.alignment.symbols == crate::config::SymbolKind::Embeddings;
    let scoring = Scoring::from_settings(&codebook.centres, &config.alignment).map_err(BatchError::from)?;
    let symbols: Vec<Vec<Symbol>> = codebook.references.iter().map(|r| reference_symbols(r, embeddings)).collect();
    let normalisation = config.alignment.normalize;
    Ok(similarity_matrix(&symbols, names, &scoring, normalisation).map_err(BatchError::from)?.rho)
}

/// Scores a similarity matrix over classed sequences (pure; [`evaluate`] calls it).
pub fn score(
    classes_of: &[String],
    matrix: &[Vec<f64>],
    focus: &[String],
) -> (Vec<String>, Vec<usize>, Retrieval, Vec<ClassScore>, Option<FocusScore>) {
    let mut classes: Vec<String> = classes_of.to_vec();
    classes.sort();
    classes.dedup();
    let class_of: Vec<usize> = classes_of.iter().map(|c| classes.binary_search(c).unwrap_or_default()).collect();
    let retrieval = Retrieval::of(matrix, &class_of);
    let nn = nearest_neighbours(matrix, &class_of);
    let n = class_of.len();
    let per_class = (0..classes.len())
        .map(|c| {
            let members: Vec<usize> = (0..n).filter(|&i| class_of[i] == c).collect();
            let queries: Vec<usize> = members.iter().copied().filter(|&i| nn[i].is_some()).collect();
            let nn_hits = queries.iter().filter(|&&i| nn[i].is_some_and(|j| class_of[j] == c)).count();
            let aps: Vec<f64> = queries.iter().filter_map(|&i| average_precision(matrix, &class_of, i)).collect();
            let mean = |v: &[f64]| if v.is_empty() { 0.0 } else { v.iter().sum::<f64>() / v.len() as f64 };
            let within: Vec<f64> = members
                .iter()
                .flat_map(|&i| members.iter().filter(move |&&j| j != i).map(move |&j| matrix[i][j]))
                .collect();
            let between: Vec<f64> =
                members.iter().flat_map(|&i| (0..n).filter(|&j| class_of[j] != c).map(move |j| matrix[i][j])).collect();
            ClassScore {
                class: classes[c].clone(),
                sequences: members.len(),
                queries: queries.len(),
                nn_hits,
                map: mean(&aps),
                within: mean(&within),
                between: mean(&between),
            }
        })
        .collect::<Vec<_>>();
    let focus = (!focus.is_empty()).then(|| {
        let chosen: Vec<&ClassScore> = per_class.iter().filter(|c| focus.contains(&c.class)).collect();
        let queries: usize = chosen.iter().map(|c| c.queries).sum();
        let hits: usize = chosen.iter().map(|c| c.nn_hits).sum();
        let ap_sum: f64 = chosen.iter().map(|c| c.map * c.queries as f64).sum();
        let div = |x: f64| if queries == 0 { 0.0 } else { x / queries as f64 };
        FocusScore {
            classes: chosen.iter().map(|c| c.class.clone()).collect(),
            queries,
            nn_accuracy: div(hits as f64),
            map: div(ap_sum),
        }
    });
    (classes, class_of, retrieval, per_class, focus)
}

/// Evaluates retrieval over ROOT (see the module doc) with `config` (`codebook.mode` chooses library or
/// pairwise similarity). `progress(done, total)` reports the segmentation, one call per sequence.
pub fn evaluate(
    root: &Path,
    config: &Config,
    options: &EvalOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<EvalReport, EvalError> {
    let start = Instant::now();
    let found = discover(root)?;
    let paths: Vec<PathBuf> = found.iter().map(|s| s.path.clone()).collect();
    // Keep strain and labels for the per-triangle stages; the events are the same either way.
    let keep = if options.stages { Keep { strain: true, labels: true, st: false } } else { Keep::default() };
    let done = AtomicUsize::new(0);
    let results: Vec<Result<SequenceRun, BatchError>> = crate::cluster::map_results(paths.len(), |i| {
        let run = batch::segment_sequence(&paths[i], config, keep, &mut |_, _| {});
        progress(done.fetch_add(1, Ordering::Relaxed) + 1, paths.len());
        run
    });
    let mut warnings = Vec::new();
    for run in results.iter().flatten() {
        for (origin, message) in crate::report::frame_errors(run) {
            let e = crate::events::Event::FrameError { origin: origin.into(), message: message.into() };
            warnings.extend(crate::report::warning_for(&e));
        }
    }
    let readable: Vec<bool> = results.iter().map(Result::is_ok).collect();
    let names: Vec<String> = found.iter().map(|s| format!("{}/{}", s.class, batch::sequence_name(&s.path))).collect();
    let (runs, outcome) = crate::report::check_batch(&names, &paths, results, options.keep_going)?;
    let found: Vec<ClassedSequence> = found.into_iter().zip(&readable).filter(|(_, ok)| **ok).map(|(s, _)| s).collect();
    let class_names: Vec<String> = found.iter().map(|s| s.class.clone()).collect();
    {
        let mut sorted = class_names.clone();
        sorted.sort();
        let has_query = sorted.windows(2).any(|w| w[0] == w[1]);
        if !has_query {
            return Err(EvalError::NoQueries(root.display().to_string()));
        }
    }
    let mut timings = Timings { segment: start.elapsed().as_secs_f64(), ..Timings::default() };
    let names: Vec<String> = runs.iter().map(|r| r.name.clone()).collect();
    let need_paper = config.metric != Metric::Signature || options.stages;
    let (paper_rho, mut stages) = if !need_paper {
        (Vec::new(), Vec::new())
    } else if config.codebook.mode == crate::config::CodebookMode::Pairwise {
        let t = Instant::now();
        let report = batch::similarity(&runs, config)?;
        timings.codebook = t.elapsed().as_secs_f64();
        (report.rho, Vec::new())
    } else {
        let t = Instant::now();
        let codebook = batch::build_codebook(&runs, config, None)?;
        timings.codebook = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let rho = library_matrix(&codebook, config, &names)?;
        timings.align = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let mut stages = Vec::new();
        if options.stages {
            let mut matrices = stage_matrices(&runs, &codebook, config)?;
            matrices.push(("alignment (ρ)".to_string(), rho.clone()));
            stages = matrices
                .into_iter()
                .map(|(stage, m)| {
                    let (_, _, retrieval, _, focus) = score(&class_names, &m, &options.focus);
                    StageScore { stage, retrieval, focus }
                })
                .collect();
        }
        timings.stages = t.elapsed().as_secs_f64();
        (rho, stages)
    };
    let rho = if config.metric == Metric::Paper {
        paper_rho
    } else {
        let t = Instant::now();
        let signature = batch::signature_matrix(&runs, config);
        timings.align += t.elapsed().as_secs_f64();
        if options.stages {
            let (_, _, retrieval, _, focus) = score(&class_names, &signature, &options.focus);
            stages.push(StageScore { stage: "signature DTW (ρ)".into(), retrieval, focus });
        }
        if config.metric == Metric::Fused {
            batch::fuse(&signature, &paper_rho, config.signature.fused_weight)
        } else {
            signature
        }
    };
    let (classes, class_of, retrieval, per_class, focus) = score(&class_names, &rho, &options.focus);
    let nn = nearest_neighbours(&rho, &class_of);
    let mut confusion = vec![vec![0usize; classes.len()]; classes.len()];
    for (i, j) in nn.iter().enumerate() {
        if let Some(j) = j {
            confusion[class_of[i]][class_of[*j]] += 1;
        }
    }
    let sequences = runs
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let keys = r.key_frames();
            let nodes: usize = keys.iter().map(|k| k.graph.node_count()).sum();
            SequenceSummary {
                name: r.name.clone(),
                class: class_names[i].clone(),
                frames: r.frames.len(),
                key_frames: keys.len(),
                mean_nodes: if keys.is_empty() { 0.0 } else { nodes as f64 / keys.len() as f64 },
                nearest: nn[i],
                average_precision: average_precision(&rho, &class_of, i),
            }
        })
        .collect();
    timings.total = start.elapsed().as_secs_f64();
    Ok(EvalReport {
        root: root.display().to_string(),
        config: config.clone(),
        chance_nn_accuracy: chance_accuracy(&class_of),
        classes,
        sequences,
        class_of,
        rho,
        retrieval,
        focus,
        per_class,
        confusion,
        stages,
        timings,
        warnings,
        outcome,
    })
}

impl EvalReport {
    /// A plain-text summary: the headline scores on the first three lines, then per class, per stage and
    /// per sequence.
    pub fn to_text(&self) -> String {
        let r = &self.retrieval;
        let c = &self.config;
        let mut out = format!(
            "eval {}: {} sequences in {} classes; metric {}, preset {}, ged.normalize {}, ged.refine {}, alignment.symbols \
             {}, alignment.normalize {}, codebook.mode {}, labels.smoothing {}\n",
            self.root,
            self.sequences.len(),
            self.classes.len(),
            c.metric,
            c.preset,
            c.ged.normalize,
            c.ged.refine,
            c.alignment.symbols,
            c.alignment.normalize,
            c.codebook.mode,
            c.labels.smoothing
        );
        let headline = vec![
            format!("{:.3}", r.nn_accuracy),
            format!("{:.3}", r.map),
            format!("{:.3}", r.within),
            format!("{:.3}", r.between),
            format!("{:.3}", self.chance_nn_accuracy),
            format!("{:.1}", self.timings.total),
        ];
        out += &pipe_table(&["NN accuracy", "mAP", "within", "between", "chance NN", "seconds"], &[headline]);
        if let Some(f) = &self.focus {
            out += &format!(
                "focus {}: {} queries, NN accuracy {:.3}, mAP {:.3}\n",
                f.classes.join(","),
                f.queries,
                f.nn_accuracy,
                f.map
            );
        }
        let t = &self.timings;
        out += &format!(
            "timings (s): segment {:.1}, codebook {:.1}, align {:.1}, stages {:.1}, total {:.1}\n\n",
            t.segment, t.codebook, t.align, t.stages, t.total
        );
        let rows: Vec<Vec<String>> = self
            .per_class
            .iter()
            .map(|p| {
                vec![
                    p.class.clone(),
                    p.sequences.to_string(),
                    p.queries.to_string(),
                    p.nn_hits.to_string(),
                    format!("{:.3}", p.map),
                    format!("{:.3}", p.within),
                    format!("{:.3}", p.between),
                ]
            })
            .collect();
        out += &pipe_table(&["class", "sequences", "queries", "NN hits", "mAP", "within", "between"], &rows);
        out += "\nconfusion of the nearest neighbour (rows: query class, columns: its nearest neighbour's class)\n";
        let mut header: Vec<&str> = vec!["class"];
        header.extend(self.classes.iter().map(String::as_str));
        let rows: Vec<Vec<String>> = self
            .confusion
            .iter()
            .enumerate()
            .map(|(c, row)| std::iter::once(self.classes[c].clone()).chain(row.iter().map(|x| x.to_string())).collect())
            .collect();
        out += &pipe_table(&header, &rows);
        if !self.stages.is_empty() {
            let rows: Vec<Vec<String>> = self
                .stages
                .iter()
                .map(|s| {
                    let (fa, fm) = s.focus.as_ref().map_or(("-".into(), "-".into()), |f| {
                        (format!("{:.3}", f.nn_accuracy), format!("{:.3}", f.map))
                    });
                    vec![
                        s.stage.clone(),
                        format!("{:.3}", s.retrieval.nn_accuracy),
                        format!("{:.3}", s.retrieval.map),
                        fa,
                        fm,
                    ]
                })
                .collect();
            out += "\n";
            out += &pipe_table(&["stage", "NN accuracy", "mAP", "focus NN accuracy", "focus mAP"], &rows);
        }
        let rows: Vec<Vec<String>> = self
            .sequences
            .iter()
            .map(|s| {
                let nearest = s
                    .nearest
                    .map_or("-".to_string(), |j| format!("{} ({})", self.sequences[j].name, self.sequences[j].class));
                let ap = s.average_precision.map_or("-".to_string(), |a| format!("{a:.3}"));
                vec![
                    s.name.clone(),
                    s.class.clone(),
                    s.frames.to_string(),
                    s.key_frames.to_string(),
                    format!("{:.1}", s.mean_nodes),
                    nearest,
                    ap,
                ]
            })
            .collect();
        out += "\n";
        out += &pipe_table(&["sequence", "class", "frames", "key frames", "mean nodes", "nearest", "AP"], &rows);
        out
    }

    /// Sequence names in matrix order, prefixed by their class unless the name already contains it (for
    /// the heat map).
    pub fn labels(&self) -> Vec<String> {
        self.sequences
            .iter()
            .map(|s| if s.name.contains(&s.class) { s.name.clone() } else { format!("{}/{}", s.class, s.name) })
            .collect()
    }

    /// The class of each sequence, in matrix order (the heat map's groups).
    pub fn groups(&self) -> Vec<String> {
        self.sequences.iter().map(|s| s.class.clone()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two classes {0,1} and {2,3} and a distractor 4.
    fn matrix() -> (Vec<Vec<f64>>, Vec<usize>) {
        let m = vec![
            vec![1.0, 0.9, 0.2, 0.1, 0.5],
            vec![0.9, 1.0, 0.3, 0.8, 0.1],
            vec![0.2, 0.3, 1.0, 0.4, 0.6],
            vec![0.1, 0.8, 0.4, 1.0, 0.0],
            vec![0.5, 0.1, 0.6, 0.0, 1.0],
        ];
        (m, vec![0, 0, 1, 1, 2])
    }

    #[test]
    fn nearest_neighbour_by_hand() {
        let (m, c) = matrix();
        // 0 → 1 (hit), 1 → 0 (hit), 2 → 4 (miss), 3 → 1 (miss), 4 is a distractor.
        assert_eq!(nearest_neighbours(&m, &c), vec![Some(1), Some(0), Some(4), Some(1), None]);
        assert_eq!(nearest_neighbour_accuracy(&m, &c), 0.5);
    }

    #[test]
    fn average_precision_by_hand() {
        let (m, c) = matrix();
        // Query 0: ranking 1, 4, 2, 3: its one relevant item at rank 1 → AP 1.
        assert_eq!(average_precision(&m, &c, 0), Some(1.0));
        // Query 2: ranking 4 (0.6), 3 (0.4), 1, 0: relevant at rank 2 → 1/2.
        assert_eq!(average_precision(&m, &c, 2), Some(0.5));
        // Query 3: ranking 1 (0.8), 2 (0.4), 0, 4: relevant at rank 2 → 1/2.
        assert_eq!(average_precision(&m, &c, 3), Some(0.5));
        assert_eq!(average_precision(&m, &c, 4), None);
        assert_eq!(mean_average_precision(&m, &c), (1.0 + 1.0 + 0.5 + 0.5) / 4.0);
    }

    #[test]
    fn ties_count_against_the_query() {
        // A constant row: the other-class candidate ranks first, the relevant one last.
        let m = vec![vec![1.0, 0.5, 0.5, 0.5], vec![0.5; 4], vec![0.5; 4], vec![0.5; 4]];
        let c = vec![0, 0, 1, 1];
        assert_eq!(nearest_neighbours(&m, &c)[0], Some(2));
        assert_eq!(nearest_neighbour_accuracy(&m, &c), 0.0);
        // Relevant item at rank 3 of 3.
        assert_eq!(average_precision(&m, &c, 0), Some(1.0 / 3.0));
        // NaN ranks last.
        let m = vec![vec![1.0, 0.1, f64::NAN], vec![0.1, 1.0, 0.0], vec![0.0, 0.0, 1.0]];
        assert_eq!(nearest_neighbours(&m, &[0, 0, 1])[0], Some(1));
    }

    #[test]
    fn average_precision_with_several_relevant_items() {
        // Query 0 with relevant {1, 2}: ranking 1 (0.9, hit), 3 (0.8), 2 (0.7, hit) → (1/1 + 2/3) / 2.
        let m = vec![vec![1.0, 0.9, 0.7, 0.8], vec![0.0; 4], vec![0.0; 4], vec![0.0; 4]];
        let ap = average_precision(&m, &[0, 0, 0, 1], 0).unwrap();
        assert!((ap - (1.0 + 2.0 / 3.0) / 2.0).abs() < 1e-15, "{ap}");
    }

    #[test]
    fn within_between_and_chance_by_hand() {
        let (m, c) = matrix();
        let (w, b) = within_between(&m, &c);
        // Same-class ordered pairs: (0,1),(1,0) = 0.9 each, (2,3),(3,2) = 0.4 each.
        assert!((w - (0.9 * 2.0 + 0.4 * 2.0) / 4.0).abs() < 1e-15);
        let cross: f64 = [0.2, 0.1, 0.5, 0.3, 0.8, 0.1, 0.2, 0.3, 0.6, 0.1, 0.8, 0.0, 0.5, 0.1, 0.6, 0.0].iter().sum();
        assert!((b - cross / 16.0).abs() < 1e-15);
        // Every query has one same-class candidate among 4.
        assert_eq!(chance_accuracy(&c), 0.25);
    }

    #[test]
    fn score_breaks_down_per_class_and_focus() {
        let (m, _) = matrix();
        let names: Vec<String> = ["a", "a", "b", "b", "z"].iter().map(|s| s.to_string()).collect();
        let (classes, class_of, r, per, focus) = score(&names, &m, &["a".to_string()]);
        assert_eq!(classes, vec!["a", "b", "z"]);
        assert_eq!(class_of, vec![0, 0, 1, 1, 2]);
        assert_eq!(r.nn_accuracy, 0.5);
        assert_eq!((per[0].queries, per[0].nn_hits, per[1].nn_hits, per[2].queries), (2, 2, 0, 0));
        assert_eq!(per[1].map, 0.5);
        let f = focus.unwrap();
        assert_eq!((f.queries, f.nn_accuracy, f.map), (2, 1.0, 1.0));
    }
}
