//! Synthetic deforming meshes for the demo, the tests and the benchmarks: the paper's bending cylinders
//! (one bend in the middle; the upper part bends, then the lower part; two bends at once), a rigidly moving mesh, and a
//! twisting bar. Every motion takes the same [`MotionParams`] (resolution, frames, speed, start phase,
//! noise, seed), so variants of one motion (another speed, another phase, noise) are one argument away.
//!
//! Pure functions: no I/O (the CLI writes the frames with [`crate::io`]).

use serde::{Deserialize, Serialize};

use crate::math::Vec3;
use crate::rng::SplitMix64;

/// Which synthetic motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MotionKind {
    /// A cylinder bending in its middle and straightening again.
    BendMiddle,
    /// A cylinder whose upper part bends first, then its lower part.
    BendTwo,
    /// A cylinder that only rotates and translates.
    Rigid,
    /// A square bar whose upper half twists about its axis (the top turns like a wrist).
    Twist,
    /// A cylinder bending at two places at once (like a hip and a knee).
    BendBoth,
}

impl MotionKind {
    /// All motions, in the order `--help` lists them.
    pub const ALL: [MotionKind; 5] =
        [MotionKind::BendMiddle, MotionKind::BendTwo, MotionKind::BendBoth, MotionKind::Rigid, MotionKind::Twist];

    /// The motion called `name` on the command line; the error lists every name.
    pub fn from_name(name: &str) -> Result<MotionKind, String> {
        MotionKind::ALL.into_iter().find(|k| k.name() == name).ok_or_else(|| {
            let names: Vec<&str> = MotionKind::ALL.iter().map(|k| k.name()).collect();
            format!("unknown motion {name:?}; one of {}", names.join(", "))
        })
    }

    /// Kebab-case name, as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            MotionKind::BendMiddle => "bend-middle",
            MotionKind::BendTwo => "bend-two",
            MotionKind::Rigid => "rigid",
            MotionKind::Twist => "twist",
            MotionKind::BendBoth => "bend-both",
        }
    }
}

/// Parameters shared by every synthetic motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionParams {
    /// Vertices around the cylinder (or per side of the bar).
    pub around: usize,
    /// Rings of vertices along the axis.
    pub rings: usize,
    /// Number of frames.
    pub frames: usize,
    /// Motion cycles over the sequence (1 = bend and straighten once).
    pub speed: f64,
    /// Start phase, as a fraction of a cycle in [0, 1).
    pub phase: f64,
    /// Gaussian vertex noise, as a fraction of the bounding-box diagonal.
    pub noise: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// Largest bend (or twist) angle in radians.
    pub amplitude: f64,
    /// Rest shape; `None` = the motion's own (a cylinder for the bends and the rigid motion, a square bar for
    /// the twist). Both shapes have the same connectivity when `around` is a multiple of 4, so motions can be
    /// concatenated into one stream ([`concatenate`]).
    pub shape: Option<Shape>,
}

/// Rest shape of a synthetic motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Shape {
    /// An open cylinder.
    Cylinder,
    /// A square bar.
    Bar,
}

impl Default for MotionParams {
    fn default() -> Self {
        Self {
            around: 16,
            rings: 33,
            frames: 40,
            speed: 1.0,
            phase: 0.0,
            noise: 0.0,
            seed: 1,
            amplitude: 1.2,
            shape: None,
        }
    }
}

/// A synthetic sequence: faces and per-frame positions.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthSequence {
    /// Triangles.
    pub faces: Vec<[u32; 3]>,
    /// Positions per frame.
    pub frames: Vec<Vec<Vec3>>,
}

/// Height of the cylinders and bars.
pub const HEIGHT: f64 = 4.0;
/// Radius of the cylinders (half-width of the bar).
pub const RADIUS: f64 = 0.35;

/// An open cylinder along z from 0 to [`HEIGHT`]: `rings` rings of `around` vertices.
pub fn cylinder(around: usize, rings: usize) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let (around, rings) = (around.max(3), rings.max(2));
    let mut pos = Vec::with_capacity(around * rings);
    for j in 0..rings {
        let z = HEIGHT * j as f64 / (rings - 1) as f64;
        for i in 0..around {
            let a = std::f64::consts::TAU * i as f64 / around as f64;
            pos.push([RADIUS * a.cos(), RADIUS * a.sin(), z]);
        }
    }
    (pos, grid_faces(around, rings))
}

/// A square bar along z: the same grid as the cylinder with the ring on a square.
pub fn bar(around: usize, rings: usize) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let around = around.max(4) / 4 * 4;
    let rings = rings.max(2);
    let side = around / 4;
    let mut pos = Vec::with_capacity(around * rings);
    for j in 0..rings {
        let z = HEIGHT * j as f64 / (rings - 1) as f64;
        for i in 0..around {
            let (s, k) = (i / side, (i % side) as f64 / side as f64);
            let u = -RADIUS + 2.0 * RADIUS * k;
            let (x, y) = match s {
                0 => (u, -RADIUS),
                1 => (RADIUS, u),
                2 => (-u, RADIUS),
                _ => (-RADIUS, -u),
            };
            pos.push([x, y, z]);
        }
    }
    (pos, grid_faces(around, rings))
}

/// Triangles of a tube grid: two per quad, consistently oriented.
fn grid_faces(around: usize, rings: usize) -> Vec<[u32; 3]> {
    let mut faces = Vec::with_capacity(2 * around * (rings - 1));
    for j in 0..rings - 1 {
        for i in 0..around {
            let a = (j * around + i) as u32;
            let b = (j * around + (i + 1) % around) as u32;
            let c = a + around as u32;
            let d = b + around as u32;
            faces.push([a, b, d]);
            faces.push([a, d, c]);
        }
    }
    faces
}

/// Bends the points with `z` in `[z0, z1]` onto an arc of total angle `theta` about the y axis; points
/// above follow rigidly. A smooth, rigid-outside-the-zone bend (the classic bend deformer).
pub fn bend(p: Vec3, z0: f64, z1: f64, theta: f64) -> Vec3 {
    let [x, y, z] = p;
    if z <= z0 || theta.abs() < 1e-12 {
        return p;
    }
    let len = z1 - z0;
    let radius = len / theta;
    let s = (z - z0).min(len);
    let phi = theta * s / len;
    // Centre line point and the rotated local x axis at arc length s.
    let (cx, cz) = (radius * (1.0 - phi.cos()), z0 + radius * phi.sin());
    let (nx, nz) = (phi.cos(), -phi.sin());
    let (tx, tz) = (phi.sin(), phi.cos());
    let beyond = (z - z1).max(0.0);
    [cx + x * nx + beyond * tx, y, cz + x * nz + beyond * tz]
}

/// Widens the tube in `[z0, z1]` by up to `amount` (a smooth bulge, zero at both ends), as a muscle does when
/// a joint bends. Without it a bend stretches only the inner and outer sides and leaves the sides of the
/// tube unstrained; with it the whole band around the joint deforms, as the paper's cylinders show.
pub fn bulge(p: Vec3, z0: f64, z1: f64, amount: f64) -> Vec3 {
    if p[2] <= z0 || p[2] >= z1 {
        return p;
    }
    let k = 1.0 + amount * (std::f64::consts::PI * (p[2] - z0) / (z1 - z0)).sin();
    [p[0] * k, p[1] * k, p[2]]
}

/// Share of the bend angle by which the bent zone bulges.
const BULGE_PER_RADIAN: f64 = 0.25;

/// Twist about the z axis: nothing below half the height, then a turn growing as the square of the height
/// above it, to `alpha` at the top. The twist rate is zero at half height and largest at the top end, so the
/// twisting region is the upper part, top end included.
fn twist(p: Vec3, alpha: f64) -> Vec3 {
    let u = ((p[2] / HEIGHT - 0.5) / 0.5).clamp(0.0, 1.0);
    let a = alpha * u * u;
    let (c, s) = (a.cos(), a.sin());
    [c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]]
}

/// Rotation about a unit axis by an angle, then a translation.
fn rigid(p: Vec3, axis: Vec3, angle: f64, t: Vec3) -> Vec3 {
    let (c, s) = (angle.cos(), angle.sin());
    let d = axis[0] * p[0] + axis[1] * p[1] + axis[2] * p[2];
    let cr = crate::math::cross(axis, p);
    [
        p[0] * c + cr[0] * s + axis[0] * d * (1.0 - c) + t[0],
        p[1] * c + cr[1] * s + axis[1] * d * (1.0 - c) + t[1],
        p[2] * c + cr[2] * s + axis[2] * d * (1.0 - c) + t[2],
    ]
}

/// The motion's progress at frame `f`: a cycle position in `[0, 1)`.
fn cycle(params: &MotionParams, f: usize) -> f64 {
    let t = if params.frames > 1 { f as f64 / (params.frames - 1) as f64 } else { 0.0 };
    (params.speed * t + params.phase).rem_euclid(1.0)
}

/// A bump 0 → 1 → 0 over a cycle (`(1 − cos 2πu) / 2`).
fn bump(u: f64) -> f64 {
    0.5 * (1.0 - (std::f64::consts::TAU * u).cos())
}

/// Generates the frames of a motion.
pub fn generate(kind: MotionKind, params: &MotionParams) -> SynthSequence {
    let shape = params.shape.unwrap_or(if kind == MotionKind::Twist { Shape::Bar } else { Shape::Cylinder });
    let (rest, faces) = match shape {
        Shape::Bar => bar(params.around, params.rings),
        Shape::Cylinder => cylinder(params.around, params.rings),
    };
    let h = HEIGHT;
    let mut frames = Vec::with_capacity(params.frames);
    for f in 0..params.frames {
        let u = cycle(params, f);
        let amp = params.amplitude;
        let pos: Vec<Vec3> = match kind {
            MotionKind::BendMiddle => {
                let theta = amp * bump(u);
                rest.iter()
                    .map(|&p| bend(bulge(p, 0.4 * h, 0.6 * h, BULGE_PER_RADIAN * theta), 0.4 * h, 0.6 * h, theta))
                    .collect()
            }
            MotionKind::BendTwo => {
                // First half of the cycle: the upper part bends and straightens; second half: the lower part.
                let (upper, lower) =
                    if u < 0.5 { (amp * bump(2.0 * u), 0.0) } else { (0.0, amp * bump(2.0 * u - 1.0)) };
                rest.iter()
                    .map(|&p| {
                        let q = bulge(p, 0.65 * h, 0.8 * h, BULGE_PER_RADIAN * upper);
                        let q = bulge(q, 0.2 * h, 0.35 * h, BULGE_PER_RADIAN * lower);
                        let q = bend(q, 0.65 * h, 0.8 * h, upper);
                        bend_lower(q, 0.2 * h, 0.35 * h, lower)
                    })
                    .collect()
            }
            MotionKind::Rigid => {
                let angle = std::f64::consts::TAU * u;
                let axis = [0.0, 0.6, 0.8];
                let t = [1.5 * (std::f64::consts::TAU * u).sin(), 0.5 * u, 0.0];
                rest.iter().map(|&p| rigid(p, axis, angle, t)).collect()
            }
            MotionKind::Twist => {
                let alpha = 2.0 * amp * bump(u);
                rest.iter().map(|&p| twist(p, alpha)).collect()
            }
            MotionKind::BendBoth => {
                let theta = amp * bump(u);
                rest.iter()
                    .map(|&p| {
                        let q = bulge(p, 0.2 * h, 0.35 * h, BULGE_PER_RADIAN * theta);
                        let q = bulge(q, 0.65 * h, 0.8 * h, BULGE_PER_RADIAN * theta);
                        let q = bend(q, 0.65 * h, 0.8 * h, -theta);
                        bend_lower(q, 0.2 * h, 0.35 * h, theta)
                    })
                    .collect()
            }
        };
        frames.push(pos);
    }
    if params.noise > 0.0 {
        add_noise(&mut frames, params.noise, params.seed);
    }
    SynthSequence { faces, frames }
}

/// Motions played one after the other on the same mesh (each starts and ends at rest when its speed is a
/// whole number of cycles and its phase 0, so the stream is continuous). Fails when the parts' meshes differ.
pub fn concatenate(parts: &[(MotionKind, MotionParams)]) -> Option<SynthSequence> {
    let mut out: Option<SynthSequence> = None;
    for (kind, params) in parts {
        let seq = generate(*kind, params);
        match &mut out {
            None => out = Some(seq),
            Some(acc) => {
                if acc.faces != seq.faces {
                    return None;
                }
                acc.frames.extend(seq.frames.into_iter().skip(1));
            }
        }
    }
    out
}

/// Bends the part *below* `z1` (the lower part moves, the upper part stays): the mirror of [`bend`].
fn bend_lower(p: Vec3, z0: f64, z1: f64, theta: f64) -> Vec3 {
    let mirrored = [p[0], p[1], HEIGHT - p[2]];
    let b = bend(mirrored, HEIGHT - z1, HEIGHT - z0, theta);
    [b[0], b[1], HEIGHT - b[2]]
}

/// Adds Gaussian noise of `fraction` × bounding-box diagonal (of the first frame) to every coordinate.
pub fn add_noise(frames: &mut [Vec<Vec3>], fraction: f64, seed: u64) {
    let Some(first) = frames.first() else { return };
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in first {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let diag = crate::math::norm(crate::math::sub(hi, lo));
    let sd = fraction * diag;
    let mut rng = SplitMix64::new(seed);
    for frame in frames.iter_mut() {
        for p in frame.iter_mut() {
            for c in p.iter_mut() {
                *c += sd * rng.normal();
            }
        }
    }
}

/// The key-frame graph of a skeleton whose `active` joints are deforming, as a skinned character gives
/// (for benchmarks and tests of the graph stages, without meshes): joint `j + 1` hangs from `parent[j]`;
/// rigid nodes are the parts merged across inactive joints, and each active joint is a deformed node
/// between the two parts it joins. Node attributes are placeholders (one triangle each, no area).
pub fn skeleton_key_frame_graph(parent: &[usize], active: &[bool]) -> crate::graph::KeyFrameGraph {
    use crate::graph::{KeyFrameGraph, NodeKind};
    let n = parent.len() + 1;
    let mut parts = crate::segment::UnionFind::new(n);
    for (j, (&p, &on)) in parent.iter().zip(active).enumerate() {
        if !on {
            parts.union(j as u32 + 1, p as u32);
        }
    }
    // Rigid nodes numbered by their smallest joint, in joint order.
    let mut id = vec![usize::MAX; n];
    let mut kinds = Vec::new();
    for v in 0..n {
        let r = parts.find(v as u32) as usize;
        if id[r] == usize::MAX {
            id[r] = kinds.len();
            kinds.push(NodeKind::Rigid);
        }
        id[v] = id[r];
    }
    let mut edges = Vec::new();
    for (j, (&p, &on)) in parent.iter().zip(active).enumerate() {
        if on {
            let band = kinds.len() as u32;
            kinds.push(NodeKind::Deformed);
            edges.push([id[j + 1] as u32, band]);
            edges.push([id[p] as u32, band]);
        }
    }
    KeyFrameGraph::from_kinds(&kinds, &edges)
}

/// A random unit-length signature of `bins` bins (non-negative entries, like a square-rooted histogram).
pub fn random_signature(rng: &mut SplitMix64, bins: usize) -> Vec<f64> {
    let v: Vec<f64> = (0..bins).map(|_| rng.next_f64()).collect();
    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    v.iter().map(|x| x / norm).collect()
}

/// A synthetic library for measuring the per-frame matcher: `references` references of `frames` random
/// signatures of `bins` bins each, and a live stream of `stream` random signatures, all from `seed`.
/// Shared by the signature benchmark and the `live_frame_cost` example, so both measure the same work.
pub fn random_signature_library(
    seed: u64,
    references: usize,
    frames: usize,
    bins: usize,
    stream: usize,
) -> (Vec<crate::align::frame_match::SignatureReference>, Vec<Vec<f64>>) {
    let mut rng = SplitMix64::new(seed);
    let refs = (0..references)
        .map(|r| {
            let sigs: Vec<Vec<f64>> = (0..frames).map(|_| random_signature(&mut rng, bins)).collect();
            crate::align::frame_match::SignatureReference::new(
                format!("ref{r}"),
                (0..frames as u64).collect(),
                &sigs,
                bins,
            )
        })
        .collect();
    let live = (0..stream).map(|_| random_signature(&mut rng, bins)).collect();
    (refs, live)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bend_is_continuous_and_keeps_the_lower_part() {
        let (z0, z1, th) = (1.0, 2.0, 0.8);
        assert_eq!(bend([0.1, 0.2, 0.5], z0, z1, th), [0.1, 0.2, 0.5]);
        let a = bend([0.1, 0.0, z1 - 1e-9], z0, z1, th);
        let b = bend([0.1, 0.0, z1 + 1e-9], z0, z1, th);
        assert!(crate::math::norm(crate::math::sub(a, b)) < 1e-8);
    }

    #[test]
    fn skeleton_graphs_have_a_band_per_active_joint() {
        use crate::graph::NodeKind;
        // A chain 0-1-2-3 with joints 1 and 3 active: parts {0}, {1, 2}, {3}; bands between them.
        let g = skeleton_key_frame_graph(&[0, 1, 2], &[true, false, true]);
        assert_eq!(
            g.kinds(),
            vec![NodeKind::Rigid, NodeKind::Rigid, NodeKind::Rigid, NodeKind::Deformed, NodeKind::Deformed]
        );
        assert_eq!(g.edges(), vec![[0, 3], [1, 3], [1, 4], [2, 4]]);
        let none = skeleton_key_frame_graph(&[0, 1, 2], &[false; 3]);
        assert_eq!(none.kinds(), vec![NodeKind::Rigid]);
    }

    #[test]
    fn every_motion_is_found_by_its_name() {
        for kind in MotionKind::ALL {
            assert_eq!(MotionKind::from_name(kind.name()), Ok(kind));
        }
        assert!(MotionKind::from_name("bend-both").is_ok(), "bend-both_is_accepted (regression)");
        let e = MotionKind::from_name("wobble").unwrap_err();
        assert!(e.contains("bend-both") && e.contains("twist"), "{e}");
    }

    #[test]
    fn sequences_have_the_requested_shape() {
        let p = MotionParams { frames: 7, ..Default::default() };
        for kind in MotionKind::ALL {
            let s = generate(kind, &p);
            assert_eq!(s.frames.len(), 7);
            let n = s.frames[0].len();
            assert!(s.faces.iter().all(|f| f.iter().all(|&v| (v as usize) < n)));
        }
    }
}
