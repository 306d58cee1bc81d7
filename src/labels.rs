//! Deformed/rigid labels (paper 4.2, DESIGN §2.3): σ from a policy over the strain seen so far, the Gaussian
//! kernel `ŝ = exp(−½(e/σ)²)`, and the threshold: a triangle is deformed iff `ŝ < τ`, i.e. iff
//! `e > σ·√(2·ln(1/τ))`.
//!
//! Optional 1-ring smoothing of strain (`labels.smoothing`, DESIGN §2.9) happens here, before σ is taken,
//! so σ and the threshold see the same values. This module owns σ bookkeeping; it knows nothing of segments.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::config::{LabelSettings, SigmaPolicy};
use crate::mesh::Topology;
use crate::strain::{StrainCounts, StrainFrame};

/// Why labelling cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LabelError {
    /// `global` needs the whole sequence before the first label.
    #[error(
        "labels.sigma = \"global\" needs the whole sequence before the first label; live commands use \"running\", \"window=W\" or \"fixed=x\" (batch commands compute global σ in a first pass)"
    )]
    GlobalNeedsSequence,
}

/// A compensated (Neumaier) sum, so that a running mean over millions of triangle-frames stays exact enough
/// that `running` at frame p equals `global` over frames 0..=p.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StrainSum {
    sum: f64,
    compensation: f64,
    count: u64,
}

impl StrainSum {
    /// Adds one frame's values.
    pub fn add_frame(&mut self, values: &[f64]) {
        // Pairwise-free plain sum per frame, then compensated accumulation across frames.
        let frame_sum: f64 = values.iter().sum();
        self.add(frame_sum, values.len() as u64);
    }

    /// Adds a pre-summed frame.
    pub fn add(&mut self, frame_sum: f64, count: u64) {
        let t = self.sum + frame_sum;
        if self.sum.abs() >= frame_sum.abs() {
            self.compensation += (self.sum - t) + frame_sum;
        } else {
            self.compensation += (frame_sum - t) + self.sum;
        }
        self.sum = t;
        self.count += count;
    }

    /// Mean of everything added (0 when empty).
    pub fn mean(&self) -> f64 {
        if self.count == 0 { 0.0 } else { (self.sum + self.compensation) / self.count as f64 }
    }
}

/// σ for a mean strain under the settings: `max(sigma_scale·mean, min_sigma)`.
pub fn sigma_from_mean(mean: f64, settings: &LabelSettings) -> f64 {
    (settings.sigma_scale * mean).max(settings.min_sigma)
}

/// The strain above which a triangle is deformed, for a given σ: `σ·√(2·ln(1/τ))`; `+∞` when σ = 0.
pub fn threshold(sigma: f64, tau: f64) -> f64 {
    if sigma > 0.0 { sigma * (2.0 * (1.0 / tau).ln()).sqrt() } else { f64::INFINITY }
}

/// The normalised strain `exp(−½(e/σ)²)` (1 when σ = 0).
pub fn normalised_strain(e: f64, sigma: f64) -> f64 {
    if sigma > 0.0 { (-0.5 * (e / sigma).powi(2)).exp() } else { 1.0 }
}

/// `rounds` of 1-ring averaging: each triangle takes the mean of itself and its edge neighbours.
pub fn smooth_strain(topology: &Topology, values: &mut Vec<f64>, scratch: &mut Vec<f64>, rounds: u32) {
    for _ in 0..rounds {
        scratch.clear();
        scratch.extend((0..values.len()).map(|t| {
            let nb = topology.neighbours(t);
            let s: f64 = values[t] + nb.iter().map(|&u| values[u as usize]).sum::<f64>();
            s / (1 + nb.len()) as f64
        }));
        std::mem::swap(values, scratch);
    }
}

/// One labelled frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelFrame {
    /// Frame index.
    pub index: u64,
    /// Time stamp.
    pub time: f64,
    /// `true` = deformed.
    pub deformed: Vec<bool>,
    /// Triangle areas at this frame (carried for the key-frame graphs).
    pub areas: Vec<f64>,
    /// σ used.
    pub sigma: f64,
    /// Strain threshold used.
    pub threshold: f64,
    /// Number of deformed triangles.
    pub deformed_count: u32,
    /// Strain counters of the frame.
    pub counts: StrainCounts,
    /// The frame's strain signature, carried from the strain frame.
    #[serde(default)]
    pub signature: Vec<f64>,
}

/// The labelling stage.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Labeler {
    settings: LabelSettings,
    topology: Option<Topology>,
    /// Global σ given by a first pass (batch `global` policy).
    global_sigma: Option<f64>,
    running: StrainSum,
    /// Per-frame (sum, count) of the last W frames.
    window: VecDeque<(f64, u64)>,
    #[serde(skip)]
    scratch: Vec<f64>,
}

impl Labeler {
    /// A labeler for a live stream. Fails for the `global` policy (see [`Labeler::with_global_mean`]).
    pub fn new(topology: &Topology, settings: &LabelSettings) -> Result<Self, LabelError> {
        if settings.sigma == SigmaPolicy::Global {
            return Err(LabelError::GlobalNeedsSequence);
        }
        Ok(Self::build(topology, settings, None))
    }

    /// A labeler whose σ was computed over the whole sequence by a first pass (mean strain `global_mean`).
    pub fn with_global_mean(topology: &Topology, settings: &LabelSettings, global_mean: f64) -> Self {
        Self::build(topology, settings, Some(sigma_from_mean(global_mean, settings)))
    }

    fn build(topology: &Topology, settings: &LabelSettings, global_sigma: Option<f64>) -> Self {
        Self {
            settings: settings.clone(),
            topology: (settings.smoothing > 0).then(|| topology.clone()),
            global_sigma,
            running: StrainSum::default(),
            window: VecDeque::new(),
            scratch: Vec::new(),
        }
    }

    /// Smooths `strain` in place if configured (the values σ and the threshold apply to).
    pub fn prepare(&mut self, strain: &mut Vec<f64>) {
        if let Some(topo) = &self.topology {
            smooth_strain(topo, strain, &mut self.scratch, self.settings.smoothing);
        }
    }

    /// σ after taking in this frame's (prepared) strain.
    fn update_sigma(&mut self, strain: &[f64]) -> f64 {
        let frame_sum: f64 = strain.iter().sum();
        let count = strain.len() as u64;
        self.running.add(frame_sum, count);
        match self.settings.sigma {
            SigmaPolicy::Global => self.global_sigma.unwrap_or(self.settings.min_sigma),
            SigmaPolicy::Fixed(x) => x,
            SigmaPolicy::Running => sigma_from_mean(self.running.mean(), &self.settings),
            SigmaPolicy::Window(w) => {
                self.window.push_back((frame_sum, count));
                while self.window.len() > w {
                    self.window.pop_front();
                }
                let mut s = StrainSum::default();
                for &(fs, c) in &self.window {
                    s.add(fs, c);
                }
                sigma_from_mean(s.mean(), &self.settings)
            }
        }
    }

    /// Labels one frame.
    pub fn push(&mut self, frame: StrainFrame) -> LabelFrame {
        let StrainFrame { index, time, mut strain, areas, counts, signature } = frame;
        self.prepare(&mut strain);
        let sigma = self.update_sigma(&strain);
        let thr = threshold(sigma, self.settings.tau);
        let deformed: Vec<bool> = strain.iter().map(|&e| e > thr).collect();
        let deformed_count = deformed.iter().filter(|&&d| d).count() as u32;
        LabelFrame { index, time, deformed, areas, sigma, threshold: thr, deformed_count, counts, signature }
    }
}

/// What a checkpoint keeps of a [`Labeler`]: the running sums (settings and topology come from the
/// stream's configuration and first frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelerState {
    running: StrainSum,
    window: VecDeque<(f64, u64)>,
}

impl Labeler {
    /// The state to checkpoint.
    pub fn state(&self) -> LabelerState {
        LabelerState { running: self.running, window: self.window.clone() }
    }

    /// Restores a state from [`Labeler::state`], checking it fits the settings.
    pub fn restore_state(&mut self, state: LabelerState) -> Result<(), String> {
        if let SigmaPolicy::Window(w) = self.settings.sigma
            && state.window.len() > w
        {
            return Err(format!("{} frames in a σ window of {w}", state.window.len()));
        }
        if !matches!(self.settings.sigma, SigmaPolicy::Window(_)) && !state.window.is_empty() {
            return Err("a σ window without the window policy".into());
        }
        if state.window.iter().any(|&(s, _)| !(s.is_finite() && s >= 0.0)) || !state.running.mean().is_finite() {
            return Err("strain sums must be finite and >= 0".into());
        }
        self.running = state.running;
        self.window = state.window;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threshold_matches_the_kernel_inequality() {
        let (sigma, tau) = (0.3, 0.5);
        let thr = threshold(sigma, tau);
        assert!(normalised_strain(thr * 1.000001, sigma) < tau);
        assert!(normalised_strain(thr * 0.999999, sigma) > tau);
        assert_eq!(threshold(0.0, tau), f64::INFINITY);
    }

    #[test]
    fn global_policy_is_refused_live() {
        let topo = Topology::new(3, vec![[0, 1, 2]]).unwrap();
        let s = LabelSettings { sigma: SigmaPolicy::Global, ..Default::default() };
        assert_eq!(Labeler::new(&topo, &s).unwrap_err(), LabelError::GlobalNeedsSequence);
    }
}
