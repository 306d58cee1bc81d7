//! The GED embedding (paper 5.1): every graph becomes its vector of distances to the prototypes.
//!
//! Prototypes are every training graph (the paper, `codebook.prototypes = 0`) or `m` graphs chosen by
//! farthest-point (k-centres) selection from a seeded start. Distances are computed once per pair of
//! isomorphism classes ([`GraphSet`]); the embedding is kept as one row per distinct training graph and
//! one column per distinct prototype ("group"), expanded to the full prototype columns by
//! `column_group`. This file owns prototype choice and the training distances; PCA is [`super::pca`].

use crate::graph::KeyFrameGraph;
use crate::graph::ged::{CacheStats, Ged, GraphSet, ProgressFn};
use crate::rng::SplitMix64;

/// The embedding of a training set, in distinct rows × distinct prototype groups.
#[derive(Debug, Clone)]
pub(crate) struct TrainingEmbedding {
    /// Training graphs by isomorphism class.
    pub set: GraphSet,
    /// Class of each training graph.
    pub class_of: Vec<usize>,
    /// Training-graph index of each prototype column.
    pub prototype_graphs: Vec<usize>,
    /// Group (distinct prototype) of each prototype column.
    pub column_group: Vec<usize>,
    /// `rows[class][group]`: distance from a training class to a prototype group.
    pub rows: Vec<Vec<f64>>,
    /// What the distance cache saved.
    pub stats: CacheStats,
}

fn count_methods(stats: &mut CacheStats, results: &[(f64, bool)]) {
    for &(_, exact) in results {
        if exact {
            stats.exact_pairs += 1;
        } else {
            stats.bipartite_pairs += 1;
        }
    }
}

/// Distances of the training graphs to their prototypes. `prototypes = 0` (or ≥ the number of training
/// graphs) takes every training graph, unless the training has more than `2 × cap > 0` distinct graphs: then
/// every training graph keeps its column, but through the nearest of `cap` distinct graphs chosen by
/// farthest-point selection (the columns keep the graphs' multiplicities, as in the uncapped embedding,
/// while the distances cost `classes × cap` instead of `classes²`). `prototypes = m > 0`: farthest-point
/// selection of `m` distinct graphs, one column each.
pub(crate) fn embed_training(
    graphs: &[&KeyFrameGraph],
    ged: &Ged,
    prototypes: usize,
    cap: usize,
    seed: u64,
    progress: Option<&ProgressFn<'_>>,
) -> TrainingEmbedding {
    let mut set = GraphSet::new();
    let class_of: Vec<usize> = graphs.iter().map(|g| set.insert(g)).collect();
    let classes = set.len();
    let mut stats = CacheStats { distinct_rows: classes, ..CacheStats::default() };
    // Farthest-point columns cost classes × cap distances, all pairs classes² / 2: cap only where it saves.
    let capped = prototypes == 0 && cap > 0 && classes > 2 * cap;
    let (prototype_graphs, column_group, rows) = if (prototypes == 0 && !capped) || prototypes >= graphs.len() {
        let pairs: Vec<(usize, usize)> = (0..classes).flat_map(|p| (p + 1..classes).map(move |q| (p, q))).collect();
        let results = set.pair_distances(ged, &pairs, progress);
        count_methods(&mut stats, &results);
        let mut rows = vec![vec![0.0; classes]; classes];
        for (&(p, q), &(d, _)) in pairs.iter().zip(&results) {
            rows[p][q] = d;
            rows[q][p] = d;
        }
        stats.computed_pairs = pairs.len();
        ((0..graphs.len()).collect::<Vec<usize>>(), class_of.clone(), rows)
    } else {
        let wanted = if capped { cap } else { prototypes };
        let mut first_index = vec![usize::MAX; classes];
        for (i, &c) in class_of.iter().enumerate().rev() {
            first_index[c] = i;
        }
        let (chosen, columns) = farthest_point(&set, ged, &class_of, wanted, seed, progress, &mut stats);
        let rows: Vec<Vec<f64>> = (0..classes).map(|c| columns.iter().map(|col| col[c]).collect()).collect();
        if capped {
            // Each class's nearest prototype (ties: the earlier chosen) stands for it in its columns.
            let nearest: Vec<usize> = rows
                .iter()
                .map(|row| {
                    row.iter().enumerate().fold((0, f64::INFINITY), |b, (k, &d)| if d < b.1 { (k, d) } else { b }).0
                })
                .collect();
            let prototype_graphs = class_of.iter().map(|&c| first_index[chosen[nearest[c]]]).collect();
            let column_group = class_of.iter().map(|&c| nearest[c]).collect();
            (prototype_graphs, column_group, rows)
        } else {
            (chosen.iter().map(|&c| first_index[c]).collect(), (0..chosen.len()).collect(), rows)
        }
    };
    stats.distinct_cols = rows.first().map_or(0, Vec::len);
    stats.cache_hits = (graphs.len() * prototype_graphs.len()).saturating_sub(stats.computed_pairs);
    TrainingEmbedding { set, class_of, prototype_graphs, column_group, rows, stats }
}

/// Farthest-point selection over classes: the first from the seed, then the class farthest from all
/// chosen ones (ties: lowest class id), until `wanted` or no class is left uncovered. Returns the chosen
/// classes and, for each, its column of distances to every class.
fn farthest_point(
    set: &GraphSet,
    ged: &Ged,
    class_of: &[usize],
    wanted: usize,
    seed: u64,
    progress: Option<&ProgressFn<'_>>,
    stats: &mut CacheStats,
) -> (Vec<usize>, Vec<Vec<f64>>) {
    let (graphs, classes) = (class_of.len(), set.len());
    let mut rng = SplitMix64::new(seed);
    let first_graph = rng.below(graphs as u64) as usize;
    let mut chosen = vec![class_of[first_graph]];
    let mut columns: Vec<Vec<f64>> = Vec::new();
    let mut min_d = vec![f64::INFINITY; classes];
    let total = wanted.min(classes) * classes;
    let mut done_before = 0usize;
    loop {
        let q = *chosen.last().unwrap_or(&0);
        // Distances to earlier prototypes are already known from their own columns.
        let pairs: Vec<(usize, usize)> = (0..classes).filter(|c| !chosen.contains(c)).map(|c| (c, q)).collect();
        let offset = done_before;
        let results = match progress {
            Some(f) => set.pair_distances(ged, &pairs, Some(&|d, _| f(offset + d, total))),
            None => set.pair_distances(ged, &pairs, None),
        };
        done_before += classes;
        count_methods(stats, &results);
        stats.computed_pairs += pairs.len();
        let mut column = vec![0.0; classes];
        for (&(c, _), &(d, _)) in pairs.iter().zip(&results) {
            column[c] = d;
        }
        for (earlier, &c) in columns.iter().zip(&chosen) {
            column[c] = earlier[q];
        }
        for (m, &d) in min_d.iter_mut().zip(&column) {
            *m = m.min(d);
        }
        columns.push(column);
        if chosen.len() >= wanted {
            break;
        }
        let (next, far) = min_d.iter().enumerate().fold((0, -1.0), |b, (c, &d)| if d > b.1 { (c, d) } else { b });
        if far <= 0.0 {
            break;
        }
        chosen.push(next);
    }
    (chosen, columns)
}
