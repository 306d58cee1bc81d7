//! Weighted k-means (Lloyd) with k-means++ seeding from a fixed seed and several restarts; the restart
//! with the lowest inertia wins (the first one on ties), so a seed gives the same clustering everywhere.
//!
//! Points come with weights (how many training graphs share that point), which is equivalent to
//! repeating them. `K` is capped at the number of distinct points. This file owns the clustering only.

use crate::rng::SplitMix64;

/// Iteration cap of one Lloyd run.
const MAX_ITER: usize = 300;

/// A clustering: centres, the nearest centre of every input point, and the weighted inertia.
#[derive(Debug, Clone, PartialEq)]
pub struct KMeans {
    /// Cluster centres (at most `k`, fewer when there are fewer distinct points).
    pub centres: Vec<Vec<f64>>,
    /// Nearest centre of each point (ties: lowest index).
    pub assignment: Vec<usize>,
    /// Sum over points of weight × squared distance to their centre.
    pub inertia: f64,
}

/// Squared Euclidean distance.
pub fn squared_distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// The nearest centre of `x` (ties: lowest index) and its Euclidean distance; `(0, ∞)` with no centres.
pub fn nearest(centres: &[Vec<f64>], x: &[f64]) -> (usize, f64) {
    let mut best = (0, f64::INFINITY);
    for (k, c) in centres.iter().enumerate() {
        let d = squared_distance(c, x);
        if d < best.1 {
            best = (k, d);
        }
    }
    (best.0, best.1.sqrt())
}

fn distinct_points(points: &[Vec<f64>]) -> usize {
    let mut keys: Vec<Vec<u64>> = points.iter().map(|p| p.iter().map(|x| (x + 0.0).to_bits()).collect()).collect();
    keys.sort_unstable();
    keys.dedup();
    keys.len()
}

/// Index drawn with probability proportional to `mass` (the last positive one on round-off).
fn draw(rng: &mut SplitMix64, mass: &[f64]) -> usize {
    let total: f64 = mass.iter().sum();
    let mut target = rng.next_f64() * total;
    let mut last = 0;
    for (i, &m) in mass.iter().enumerate() {
        if m > 0.0 {
            last = i;
            if target < m {
                return i;
            }
            target -= m;
        }
    }
    last
}

fn plus_plus(points: &[Vec<f64>], weights: &[f64], k: usize, rng: &mut SplitMix64) -> Vec<Vec<f64>> {
    let mut centres = vec![points[draw(rng, weights)].clone()];
    let mut d2: Vec<f64> = points.iter().map(|p| squared_distance(p, &centres[0])).collect();
    while centres.len() < k {
        let mass: Vec<f64> = d2.iter().zip(weights).map(|(d, w)| d * w).collect();
        if mass.iter().all(|&m| m <= 0.0) {
            break;
        }
        let c = points[draw(rng, &mass)].clone();
        for (d, p) in d2.iter_mut().zip(points) {
            *d = d.min(squared_distance(p, &c));
        }
        centres.push(c);
    }
    centres
}

fn lloyd(points: &[Vec<f64>], weights: &[f64], mut centres: Vec<Vec<f64>>) -> KMeans {
    let dims = points[0].len();
    let mut assignment = vec![usize::MAX; points.len()];
    for _ in 0..MAX_ITER {
        let mut changed = false;
        for (a, p) in assignment.iter_mut().zip(points) {
            let (k, _) = nearest(&centres, p);
            if *a != k {
                *a = k;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        let mut sums = vec![vec![0.0; dims]; centres.len()];
        let mut mass = vec![0.0; centres.len()];
        for ((p, &a), &w) in points.iter().zip(&assignment).zip(weights) {
            mass[a] += w;
            for (s, x) in sums[a].iter_mut().zip(p) {
                *s += w * x;
            }
        }
        for k in 0..centres.len() {
            if mass[k] > 0.0 {
                centres[k] = sums[k].iter().map(|s| s / mass[k]).collect();
            } else {
                // Empty cluster: move it to the point that is worst served (first on ties).
                let (mut far, mut far_d) = (0, -1.0);
                for (i, (p, &a)) in points.iter().zip(&assignment).enumerate() {
                    let d = weights[i] * squared_distance(p, &centres[a]);
                    if d > far_d {
                        (far, far_d) = (i, d);
                    }
                }
                centres[k] = points[far].clone();
                assignment[far] = k;
            }
        }
    }
    for (a, p) in assignment.iter_mut().zip(points) {
        *a = nearest(&centres, p).0;
    }
    let inertia =
        points.iter().zip(&assignment).zip(weights).map(|((p, &a), w)| w * squared_distance(p, &centres[a])).sum();
    KMeans { centres, assignment, inertia }
}

/// k-means of weighted `points` (equal lengths, weights > 0) into at most `k` clusters, `restarts`
/// k-means++ runs drawn in turn from one SplitMix64 stream seeded with `seed`. No points: no centres.
pub fn kmeans(points: &[Vec<f64>], weights: &[f64], k: usize, restarts: usize, seed: u64) -> KMeans {
    if points.is_empty() || k == 0 {
        return KMeans { centres: Vec::new(), assignment: vec![0; points.len()], inertia: 0.0 };
    }
    let k = k.min(distinct_points(points));
    let mut rng = SplitMix64::new(seed);
    let mut best: Option<KMeans> = None;
    for _ in 0..restarts.max(1) {
        let run = lloyd(points, weights, plus_plus(points, weights, k, &mut rng));
        if best.as_ref().is_none_or(|b| run.inertia < b.inertia) {
            best = Some(run);
        }
    }
    best.unwrap_or(KMeans { centres: Vec::new(), assignment: vec![0; points.len()], inertia: 0.0 })
}
