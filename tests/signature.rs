//! Issue 10: strain signatures, DTW and the live subsequence alignment, against plain implementations
//! written here, and the properties ρ must have.

use proptest::prelude::*;

use strainmatch::align::dtw::{LiveSubsequence, dtw_cost, frame_distance, in_band, subsequence_dtw};
use strainmatch::align::similarity::similarity_matrix;
use strainmatch::align::{Normalisation, Scoring};
use strainmatch::batch::{Keep, build_codebook, segment_frames, similarity};
use strainmatch::config::{Config, SignatureSettings, StrainSettings};
use strainmatch::invariance::{rigid, subdivide};
use strainmatch::math::Vec3;
use strainmatch::mesh::Topology;
use strainmatch::pipeline::reference_symbols;
use strainmatch::signature::SignatureStage;
use strainmatch::strain::StrainKernel;
use strainmatch::synth::{MotionKind, MotionParams, generate};

/// The plain O(n·m) DTW: the whole matrix, by the textbook recursion with memoisation.
fn plain_dtw(d: &[Vec<f64>], band: f64) -> f64 {
    let (n, m) = (d.len(), d[0].len());
    let mut memo = vec![vec![None; m]; n];
    fn g(i: usize, j: usize, d: &[Vec<f64>], band: f64, memo: &mut Vec<Vec<Option<f64>>>) -> f64 {
        let (n, m) = (d.len(), d[0].len());
        if !in_band(i, j, n, m, band) {
            return f64::INFINITY;
        }
        if let Some(v) = memo[i][j] {
            return v;
        }
        let c = d[i][j];
        let v = if i == 0 && j == 0 {
            2.0 * c
        } else {
            let mut best = f64::INFINITY;
            if i > 0 && j > 0 {
                best = best.min(g(i - 1, j - 1, d, band, memo) + 2.0 * c);
            }
            if i > 0 {
                best = best.min(g(i - 1, j, d, band, memo) + c);
            }
            if j > 0 {
                best = best.min(g(i, j - 1, d, band, memo) + c);
            }
            best
        };
        memo[i][j] = Some(v);
        v
    }
    g(n - 1, m - 1, d, band, &mut memo)
}

fn unit_vectors(raw: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
    raw.into_iter()
        .map(|v| {
            let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if n > 0.0 { v.iter().map(|x| x / n).collect() } else { vec![1.0, 0.0, 0.0] }
        })
        .collect()
}

fn signatures(max: usize) -> impl Strategy<Value = Vec<Vec<f64>>> {
    prop::collection::vec(prop::collection::vec(0.0f64..1.0, 3), 1..max).prop_map(unit_vectors)
}

proptest! {
    #[test]
    fn dtw_equals_the_plain_recursion(a in signatures(14), b in signatures(14), band in prop_oneof![Just(0.0), 0.05f64..0.6]) {
        let d: Vec<Vec<f64>> = a.iter().map(|x| b.iter().map(|y| frame_distance(x, y)).collect()).collect();
        let fast = dtw_cost(a.len(), b.len(), |i, j| d[i][j], band);
        let plain = plain_dtw(&d, band);
        prop_assert!(fast.is_finite());
        prop_assert!((fast - plain).abs() <= 1e-12 * plain.max(1.0), "{} vs {}", fast, plain);
        // Symmetric in the two sequences.
        let back = dtw_cost(b.len(), a.len(), |i, j| d[j][i], band);
        prop_assert_eq!(fast, back);
    }

    #[test]
    fn live_subsequence_equals_the_batch_one_at_every_prefix(
        live in signatures(20),
        reference in signatures(12),
        decay in prop_oneof![Just(1.0), 0.5f64..1.0],
    ) {
        let mut state = LiveSubsequence::new(reference.len(), decay);
        for t in 0..live.len() {
            let d: Vec<f64> = reference.iter().map(|r| frame_distance(&live[t], r)).collect();
            let incremental = state.push(&d).unwrap();
            let batch = subsequence_dtw(&live[..=t], &reference, decay).unwrap();
            prop_assert_eq!(incremental, batch, "prefix {}", t + 1);
        }
    }
}

/// A flat grid of `w × h` squares, each cut into two triangles, with columns of uneven widths (so that
/// triangle areas differ and an area weighting is not a count).
fn grid(w: usize, h: usize) -> (Vec<[u32; 3]>, Vec<Vec3>) {
    let mut x = 0.0;
    let xs: Vec<f64> = (0..=w)
        .map(|i| {
            let at = x;
            x += 1.0 + (i % 3) as f64;
            at
        })
        .collect();
    let positions = (0..=h).flat_map(|j| xs.iter().map(move |&x| [x, j as f64, 0.0])).collect();
    let v = |i: usize, j: usize| (j * (w + 1) + i) as u32;
    let faces = (0..h)
        .flat_map(|j| {
            (0..w).flat_map(move |i| [[v(i, j), v(i + 1, j), v(i + 1, j + 1)], [v(i, j), v(i + 1, j + 1), v(i, j + 1)]])
        })
        .collect();
    (faces, positions)
}

fn signature_sequence(faces: &[[u32; 3]], frames: &[Vec<Vec3>], settings: &SignatureSettings) -> Vec<Vec<f64>> {
    let topology = Topology::new(frames[0].len(), faces.to_vec()).unwrap();
    let strain_settings = StrainSettings::default();
    let mut kernel = StrainKernel::new(&topology, &strain_settings);
    let mut stage = SignatureStage::new(&topology, settings, &strain_settings);
    let n = faces.len();
    let (mut strain, mut areas) = (vec![0.0; n], vec![0.0; n]);
    frames
        .iter()
        .map(|p| {
            kernel.push(p, &mut strain, &mut areas);
            stage.push(p, &strain, &areas)
        })
        .collect()
}

#[test]
fn a_rigid_motion_puts_all_the_mass_in_the_lowest_bin() {
    let (faces, rest) = grid(6, 4);
    let frames: Vec<Vec<Vec3>> =
        (0..5).map(|k| rigid(std::slice::from_ref(&rest), 0.3 * k as f64, [k as f64, 0.5, -1.0]).remove(0)).collect();
    for settings in [
        SignatureSettings::default(),
        SignatureSettings {
            lag: 3,
            smoothing: 2,
            speed: strainmatch::config::SignatureSpeed::Running,
            ..Default::default()
        },
    ] {
        for (k, s) in signature_sequence(&faces, &frames, &settings).iter().enumerate() {
            assert!((s[0] - 1.0).abs() < 1e-12, "frame {k}: {s:?}");
            assert!(s[1..].iter().all(|&x| x == 0.0), "frame {k}: {s:?}");
        }
    }
}

#[test]
fn subdivision_leaves_the_area_weighted_signature_of_a_uniform_stretch_unchanged() {
    let (faces, rest) = grid(6, 4);
    // Frame 1 stretches the left half by 1 %, the right half by 30 % (each triangle lies in one half):
    // two strain values whose area shares are not their triangle counts' shares.
    let split = 7.0;
    let stretched: Vec<Vec3> =
        rest.iter()
            .map(|p| {
                if p[0] <= split {
                    [p[0] * 1.01, p[1], p[2]]
                } else {
                    [split * 1.01 + (p[0] - split) * 1.3, p[1], p[2]]
                }
            })
            .collect();
    let frames = vec![rest, stretched];
    let settings = SignatureSettings::default();
    let coarse = signature_sequence(&faces, &frames, &settings);
    let (fine_faces, fine_frames) = subdivide(&faces, &frames);
    let fine = signature_sequence(&fine_faces, &fine_frames, &settings);
    assert_eq!(coarse.len(), fine.len());
    for (a, b) in coarse.iter().zip(&fine) {
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < 1e-9, "{a:?} vs {b:?}");
        }
    }
    // Two bins are occupied in frame 1 (the test is not about a single bin).
    assert_eq!(coarse[1].iter().filter(|&&x| x > 0.0).count(), 2, "{:?}", coarse[1]);
}

fn motion(kind: MotionKind, frames: usize, phase: f64) -> (Vec<[u32; 3]>, Vec<Vec<Vec3>>) {
    let s = generate(kind, &MotionParams { around: 12, rings: 17, frames, phase, ..MotionParams::default() });
    (s.faces, s.frames)
}

#[test]
fn rho_is_one_on_itself_and_a_moved_copy_and_symmetric() {
    let config = Config::default();
    assert_eq!(config.metric, strainmatch::config::Metric::Signature);
    let (faces, frames) = motion(MotionKind::BendMiddle, 30, 0.0);
    let moved = rigid(&frames, 1.1, [3.0, -1.0, 2.0]);
    let (f2, other) = motion(MotionKind::Twist, 24, 0.2);
    let runs = vec![
        segment_frames("a", &faces, &frames, &config, Keep::default()).unwrap(),
        segment_frames("a-moved", &faces, &moved, &config, Keep::default()).unwrap(),
        segment_frames("b", &f2, &other, &config, Keep::default()).unwrap(),
    ];
    let r = similarity(&runs, &config).unwrap();
    assert_eq!(r.mode, "signature");
    assert_eq!(r.rho[0][0], 1.0);
    assert!((r.rho[0][1] - 1.0).abs() < 1e-9, "moved copy: {}", r.rho[0][1]);
    for i in 0..3 {
        for j in 0..3 {
            assert_eq!(r.rho[i][j], r.rho[j][i]);
            assert!((0.0..=1.0).contains(&r.rho[i][j]));
        }
    }
    assert!(r.rho[0][2] < 0.99, "another motion: {}", r.rho[0][2]);
    // The explanation aligns frames from (0, 0) to the last pair.
    let p = &r.pairs[0];
    assert_eq!(p.aligned.first().map(|a| (a.a_frame, a.b_frame)), Some((0, 0)));
    assert_eq!(p.aligned.last().map(|a| (a.a_frame, a.b_frame)), Some((29, 29)));
}

#[test]
fn the_paper_row_is_unchanged() {
    // preset=paper sets metric=paper, and its similarity is exactly the codebook + Smith-Waterman one.
    let config = Config::load(None, &["preset=paper".into()]).unwrap();
    assert_eq!(config.metric, strainmatch::config::Metric::Paper);
    let runs: Vec<_> = [(MotionKind::BendMiddle, 0.0), (MotionKind::BendMiddle, 0.3), (MotionKind::Twist, 0.0)]
        .iter()
        .enumerate()
        .map(|(i, &(k, ph))| {
            let (faces, frames) = motion(k, 40, ph);
            segment_frames(&format!("s{i}"), &faces, &frames, &config, Keep::default()).unwrap()
        })
        .collect();
    let report = similarity(&runs, &config).unwrap();
    let codebook = build_codebook(&runs, &config, None).unwrap();
    let scoring = Scoring::from_settings(&codebook.centres, &config.alignment).unwrap();
    let symbols: Vec<_> = codebook.references.iter().map(|r| reference_symbols(r, false)).collect();
    let names: Vec<String> = runs.iter().map(|r| r.name.clone()).collect();
    let m = similarity_matrix(&symbols, &names, &scoring, Normalisation::Geometric).unwrap();
    assert_eq!(report.mode, "library");
    assert_eq!(report.rho, m.rho);
}
