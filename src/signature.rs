//! Per-frame strain signatures (issue 10): each frame becomes the share of the mesh's **area** in `bins`
//! equal bins of log10(excess strain) over `[log_min, log_max]`, square-rooted so that the signature has
//! unit Euclidean length (the Euclidean distance between two signatures is then the Hellinger distance of
//! the histograms times √2, at most √2).
//!
//! Weighting by triangle area, not by count, makes the signature independent of the mesh's resolution (a
//! 1-to-4 subdivision of a uniformly stretched mesh gives the same signature) and of its connectivity, so
//! sequences of different meshes are comparable without any vertex correspondence. A rigid motion (e = 0)
//! puts all the mass in the first bin.
//!
//! Options (`[signature]`): speed normalisation by the running area-weighted mean strain (`speed =
//! "running"`, the mean floored at `10^log_min` so that a rigid motion's round-off stays in the first bin), strain against the frame `lag` steps back (lifts the motion above per-frame vertex noise),
//! and 1-ring smoothing of the strain before the histogram.
//!
//! This module owns the [`SignatureStage`] (a synchronous state machine, no I/O) and the histogram
//! ([`signature_of`]); it does not align signatures (that is [`crate::align::dtw`]).

use serde::{Deserialize, Serialize};

use crate::config::{SignatureSettings, StrainSettings};
use crate::labels::smooth_strain;
use crate::math::Vec3;
use crate::mesh::Topology;
use crate::strain::StrainKernel;

/// `log10(2)`.
const LOG10_2: f64 = std::f64::consts::LOG10_2;

/// `log2(x)` for `x > 0` to about 2e-6, without a libm call (so the histogram pass vectorises); `x = 0`
/// gives about −1023, below every bin.
#[inline(always)]
fn fast_log2(x: f64) -> f64 {
    let bits = x.to_bits();
    let exponent = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    // log2(m) = 2/ln2 · atanh(t), t = (m − 1)/(m + 1) ∈ [0, 1/3].
    let t = (m - 1.0) / (m + 1.0);
    let t2 = t * t;
    let series = t * (1.0 + t2 * (1.0 / 3.0 + t2 * (1.0 / 5.0 + t2 * (1.0 / 7.0 + t2 * (1.0 / 9.0 + t2 / 11.0)))));
    exponent as f64 + series * (2.0 / std::f64::consts::LN_2)
}

/// The bin layout of a signature.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bins {
    /// Number of bins.
    pub count: usize,
    /// log10 of the lower end.
    pub log_min: f64,
    /// log10 of the upper end.
    pub log_max: f64,
}

impl Bins {
    /// The layout of `settings`.
    pub fn of(settings: &SignatureSettings) -> Self {
        Self { count: settings.bins.max(1), log_min: settings.log_min, log_max: settings.log_max }
    }

    /// The bin of strain `e` (after any scaling): clamped into `0..count`.
    #[inline(always)]
    pub fn index(&self, e: f64) -> usize {
        let width = (self.log_max - self.log_min) / self.count as f64;
        let x = (fast_log2(e) * LOG10_2 - self.log_min) / width;
        // `as` saturates (negative and NaN give 0).
        (x.max(0.0) as usize).min(self.count - 1)
    }
}

/// Bin indices of `strain[t] · scale` into `out` (the vectorisable pass: no branch, no libm call).
#[inline(always)]
fn bin_indices_body(strain: &[f64], scale: f64, bins: &Bins, out: &mut [u32]) {
    let width = (bins.log_max - bins.log_min) / bins.count as f64;
    let (a, b) = (LOG10_2 / width, bins.log_min / width);
    let top = (bins.count - 1) as f64;
    for (o, &e) in out.iter_mut().zip(strain) {
        let x = fast_log2(e * scale) * a - b;
        // NaN fails both comparisons and becomes 0 through the saturating cast.
        *o = x.clamp(0.0, top) as u32;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn bin_indices_avx2(strain: &[f64], scale: f64, bins: &Bins, out: &mut [u32]) {
    bin_indices_body(strain, scale, bins, out)
}

fn bin_indices(strain: &[f64], scale: f64, bins: &Bins, out: &mut [u32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { bin_indices_avx2(strain, scale, bins, out) };
        }
    }
    bin_indices_body(strain, scale, bins, out)
}

/// The signature of one frame: `out[b] = √(area in bin b / total area)` of strain `strain[t] · scale`.
/// All mass goes to the first bin when the total area is 0.
pub fn signature_of(strain: &[f64], areas: &[f64], scale: f64, bins: &Bins, scratch: &mut Vec<u32>, out: &mut [f64]) {
    debug_assert_eq!(out.len(), bins.count);
    scratch.clear();
    scratch.resize(strain.len(), 0);
    bin_indices(strain, scale, bins, scratch);
    out.iter_mut().for_each(|x| *x = 0.0);
    let mut total = 0.0;
    for (&b, &a) in scratch.iter().zip(areas) {
        out[b as usize] += a;
        total += a;
    }
    if total > 0.0 && total.is_finite() {
        let inv = 1.0 / total;
        out.iter_mut().for_each(|x| *x = (*x * inv).sqrt());
    } else {
        out.iter_mut().for_each(|x| *x = 0.0);
        out[0] = 1.0;
    }
}

/// The signature stage: a frame's positions and strain in, its signature out.
#[derive(Debug, Clone)]
pub struct SignatureStage {
    bins: Bins,
    running_speed: bool,
    smoothing: u32,
    /// For `lag > 1`: one kernel per residue of the frame count modulo the lag, so that kernel `j` sees
    /// frames `j, j + lag, …` and gives each one's strain against the frame `lag` steps back.
    kernels: Vec<StrainKernel>,
    /// For `lag > 1`: the positions of the frame each kernel saw last (slot `j` for kernel `j`), buffers
    /// reused, so that a checkpoint can rebuild the kernels from `V` points per slot instead of their
    /// per-triangle matrices.
    ring: Vec<Vec<Vec3>>,
    /// The topology, kept for smoothing only.
    topology: Option<Topology>,
    /// Area-weighted strain sum and area sum of the frames so far (first frame excluded), for `running`.
    strain_area: f64,
    area: f64,
    frames: u64,
    values: Vec<f64>,
    smooth_scratch: Vec<f64>,
    lag_areas: Vec<f64>,
    bin_scratch: Vec<u32>,
}

impl SignatureStage {
    /// A stage for `topology` under `settings` (the strain cap of `strain` applies to lagged strain).
    pub fn new(topology: &Topology, settings: &SignatureSettings, strain: &StrainSettings) -> Self {
        let lag = settings.lag.max(1);
        Self {
            bins: Bins::of(settings),
            running_speed: settings.speed == crate::config::SignatureSpeed::Running,
            smoothing: settings.smoothing,
            kernels: if lag > 1 { (0..lag).map(|_| StrainKernel::new(topology, strain)).collect() } else { Vec::new() },
            ring: if lag > 1 { vec![Vec::new(); lag] } else { Vec::new() },
            topology: (settings.smoothing > 0).then(|| topology.clone()),
            strain_area: 0.0,
            area: 0.0,
            frames: 0,
            values: Vec::new(),
            smooth_scratch: Vec::new(),
            lag_areas: Vec::new(),
            bin_scratch: Vec::new(),
        }
    }

    /// Number of bins of every signature this stage gives.
    pub fn bins(&self) -> usize {
        self.bins.count
    }

    /// The signature of the frame at `positions`, whose strain against the previous frame is `strain`
    /// (areas `areas`, as the strain stage gives them).
    pub fn push(&mut self, positions: &[Vec3], strain: &[f64], areas: &[f64]) -> Vec<f64> {
        let n = strain.len();
        self.values.clear();
        if self.kernels.is_empty() {
            self.values.extend_from_slice(strain);
        } else {
            let lag = self.kernels.len() as u64;
            let slot = (self.frames % lag) as usize;
            self.values.resize(n, 0.0);
            self.lag_areas.resize(n, 0.0);
            self.kernels[slot].push(positions, &mut self.values, &mut self.lag_areas);
            self.ring[slot].clear();
            self.ring[slot].extend_from_slice(positions);
            if self.frames < lag {
                // No frame `lag` steps back yet: the strain against the previous frame stands in.
                self.values.copy_from_slice(strain);
            }
        }
        if let Some(topology) = &self.topology {
            smooth_strain(topology, &mut self.values, &mut self.smooth_scratch, self.smoothing);
        }
        let mut scale = 1.0;
        if self.running_speed {
            if self.frames > 0 {
                self.strain_area += self.values.iter().zip(areas).map(|(e, a)| e * a).sum::<f64>();
                self.area += areas.iter().sum::<f64>();
            }
            let mean = if self.area > 0.0 { self.strain_area / self.area } else { 0.0 };
            // Floored at the lowest bin's edge, so that the round-off of a rigid motion (e ≈ 1e-16, mean
            // as small) is not blown up into a full-scale signature.
            let floor = 10f64.powf(self.bins.log_min);
            if mean.is_finite() {
                scale = 1.0 / mean.max(floor);
            }
        }
        self.frames += 1;
        let mut out = vec![0.0; self.bins.count];
        signature_of(&self.values, areas, scale, &self.bins, &mut self.bin_scratch, &mut out);
        out
    }
}

/// What a checkpoint keeps of a [`SignatureStage`]: counters, and for `lag > 1` the positions of the last
/// `min(frames, lag) − 1` frames before the newest, oldest first (the newest is the strain stage's previous
/// frame, stored once, by the front stage).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignatureState {
    frames: u64,
    strain_area: f64,
    area: f64,
    older: Vec<Vec<Vec3>>,
}

impl SignatureStage {
    /// The state to checkpoint (see [`SignatureState`]).
    pub fn state(&self) -> SignatureState {
        let lag = self.kernels.len() as u64;
        let kept = if lag > 1 { self.frames.min(lag) } else { 0 };
        // Frames f = frames − kept … frames − 2, each in slot f mod lag.
        let older = (self.frames - kept..self.frames.saturating_sub(1))
            .map(|f| self.ring[(f % lag.max(1)) as usize].clone())
            .collect();
        SignatureState { frames: self.frames, strain_area: self.strain_area, area: self.area, older }
    }

    /// Restores [`SignatureStage::state`] into a fresh stage; `newest` is the previous frame's positions (the
    /// strain stage's), `None` before the first frame. Every position must have been checked to be `V`
    /// finite points: the kernels are rebuilt by pushing the kept frames in order, exactly as they were.
    pub fn restore(&mut self, s: SignatureState, newest: Option<&[Vec3]>) -> Result<(), String> {
        let lag = self.kernels.len() as u64;
        let kept = if lag > 1 { s.frames.min(lag) } else { 0 };
        if newest.is_some() != (s.frames > 0) {
            return Err("the signature's frame count and the previous frame disagree".into());
        }
        if s.older.len() as u64 != kept.saturating_sub(1) {
            return Err(format!(
                "{} kept frames where the signature lag needs {}",
                s.older.len(),
                kept.saturating_sub(1)
            ));
        }
        if !(s.strain_area.is_finite() && s.area.is_finite() && s.strain_area >= 0.0 && s.area >= 0.0) {
            return Err("the running mean strain is not finite".into());
        }
        if lag > 1 {
            let n = self.kernels[0].triangle_count();
            let (mut strain, mut areas) = (vec![0.0; n], vec![0.0; n]);
            let frames = s.older.iter().map(Vec::as_slice).chain(newest);
            for (f, p) in (s.frames - kept..s.frames).zip(frames) {
                let slot = (f % lag) as usize;
                self.kernels[slot].push(p, &mut strain, &mut areas);
                self.ring[slot].clear();
                self.ring[slot].extend_from_slice(p);
            }
        }
        self.frames = s.frames;
        self.strain_area = s.strain_area;
        self.area = s.area;
        Ok(())
    }
}

/// The positions a [`SignatureState`] holds (to check them against the mesh before restoring).
impl SignatureState {
    /// Every kept frame's positions.
    pub fn positions(&self) -> impl Iterator<Item = &[Vec3]> {
        self.older.iter().map(Vec::as_slice)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_log2_is_close_to_libm() {
        for i in 0..2000 {
            let x = 10f64.powf(-9.0 + i as f64 * 0.006);
            assert!((fast_log2(x) - x.log2()).abs() < 5e-6, "x = {x}");
        }
        assert!(fast_log2(0.0) < -1000.0);
    }

    #[test]
    fn bins_clamp_and_place_by_log10() {
        let b = Bins { count: 8, log_min: -7.0, log_max: 1.0 };
        assert_eq!(b.index(0.0), 0);
        assert_eq!(b.index(1e-12), 0);
        assert_eq!(b.index(1e6), 7);
        assert_eq!(b.index(f64::INFINITY), 7);
        // 10^-6.5 is in the middle of bin 0, 10^-3.5 of bin 3, 10^0.5 of bin 7.
        assert_eq!(b.index(10f64.powf(-6.5)), 0);
        assert_eq!(b.index(10f64.powf(-3.5)), 3);
        assert_eq!(b.index(10f64.powf(0.5)), 7);
    }

    #[test]
    fn signature_has_unit_length_and_weights_by_area() {
        let b = Bins { count: 4, log_min: -4.0, log_max: 0.0 };
        let mut out = vec![0.0; 4];
        // Areas 3 and 1 in bins 1 and 3: shares 0.75 and 0.25.
        signature_of(&[10f64.powf(-2.5), 10f64.powf(-0.5)], &[3.0, 1.0], 1.0, &b, &mut Vec::new(), &mut out);
        assert!((out[1] - 0.75f64.sqrt()).abs() < 1e-12 && (out[3] - 0.5).abs() < 1e-12, "{out:?}");
        assert!((out.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-12);
        // Zero total area: all mass in the first bin.
        signature_of(&[1.0], &[0.0], 1.0, &b, &mut Vec::new(), &mut out);
        assert_eq!(out, vec![1.0, 0.0, 0.0, 0.0]);
    }
}
