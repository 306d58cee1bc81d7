//! Resampling a frame stream to a fixed rate (DESIGN §2.1): an I/O-free state machine holding one frame.
//!
//! Output frame `j` is at time `t_j = (k0 + j) / fps`, where `k0 = ceil(t_first · fps)` so that no output
//! precedes the first input. Its positions are linearly interpolated, by time stamp, between the two input
//! frames around `t_j` (`(1-α)·a + α·b`, so an output exactly at an input's time copies it exactly).
//! Outputs are renumbered `0, 1, 2, ...`; the faces are the later input's. Input frames must have
//! increasing times and equal vertex counts (the topology check upstream guarantees both); a frame that
//! does not is dropped and counted ([`Resampler::dropped`]).
//!
//! Bounds: two inputs more than `max_gap` seconds apart are not interpolated across: resampling restarts
//! at the later frame as at a first one (numbering goes on) and [`Resampler::take_gap`] reports it, so
//! that one push never yields more than `max_gap · fps + 1` frames (the configuration also bounds `fps`,
//! see [`MAX_FPS`]).

use crate::mesh::Frame;

/// Relative tolerance when an output time coincides with an input time.
const TIME_EPS: f64 = 1e-9;

/// The largest `resample.fps` the configuration accepts.
pub const MAX_FPS: f64 = 1000.0;
/// The largest number of frames one input may make (`resample.max_gap · resample.fps`).
pub const MAX_FRAMES_PER_GAP: f64 = 100_000.0;

/// A gap between two inputs wider than `max_gap`, which the resampler did not fill.
#[derive(Debug, Clone, PartialEq)]
pub struct SkippedGap {
    /// Origin of the frame before the gap.
    pub from: String,
    /// Seconds between the two frames.
    pub seconds: f64,
}

/// Resamples pushed frames to `fps` frames per second.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Resampler {
    fps: f64,
    /// Widest gap (seconds) interpolated across.
    #[serde(default = "default_max_gap")]
    max_gap: f64,
    #[serde(skip)]
    gap: Option<SkippedGap>,
    previous: Option<Frame>,
    /// Integer time index of the next output (`t = next_k / fps`).
    next_k: i64,
    emitted: u64,
    dropped: u64,
}

fn default_max_gap() -> f64 {
    crate::config::ResampleSettings::default().max_gap
}

impl Resampler {
    /// A resampler to `fps` (> 0, finite; validated in the configuration) with the default `max_gap`.
    pub fn new(fps: f64) -> Self {
        Self::with_max_gap(fps, default_max_gap())
    }

    /// A resampler to `fps` that does not interpolate across gaps wider than `max_gap` seconds.
    pub fn with_max_gap(fps: f64, max_gap: f64) -> Self {
        Self { fps, max_gap, gap: None, previous: None, next_k: 0, emitted: 0, dropped: 0 }
    }

    /// The gap the last [`Resampler::push`] did not fill, if any (taken: a second call returns `None`).
    pub fn take_gap(&mut self) -> Option<SkippedGap> {
        self.gap.take()
    }

    /// Input frames ignored because their time did not increase or their vertex count changed.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    fn out_time(&self) -> f64 {
        self.next_k as f64 / self.fps
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= TIME_EPS * a.abs().max(b.abs()).max(1.0)
    }

    /// Feeds the next input frame; returns the output frames that are now determined.
    pub fn push(&mut self, frame: Frame) -> Vec<Frame> {
        let mut out = Vec::new();
        let prev = match self.previous.take() {
            Some(prev) if frame.time - prev.time > self.max_gap && frame.positions.len() == prev.positions.len() => {
                self.gap = Some(SkippedGap { from: prev.origin.clone(), seconds: frame.time - prev.time });
                None
            }
            other => other,
        };
        let Some(prev) = prev else {
            // The first frame, or the first after a gap: outputs start at the first grid time not before it.
            self.next_k = ((frame.time * self.fps - TIME_EPS).ceil() as i64).max(self.next_k);
            if Self::close(self.out_time(), frame.time) {
                out.push(self.output(&frame, &frame, 0.0));
            }
            self.previous = Some(frame);
            return out;
        };
        if frame.time.partial_cmp(&prev.time) != Some(std::cmp::Ordering::Greater)
            || frame.positions.len() != prev.positions.len()
        {
            self.dropped += 1;
            self.previous = Some(prev);
            return out;
        }
        loop {
            let t = self.out_time();
            if t > frame.time && !Self::close(t, frame.time) {
                break;
            }
            let alpha = if Self::close(t, frame.time) {
                1.0
            } else {
                ((t - prev.time) / (frame.time - prev.time)).clamp(0.0, 1.0)
            };
            out.push(self.output(&prev, &frame, alpha));
        }
        self.previous = Some(frame);
        out
    }

    /// Ends the stream: returns the outputs still pending (none with this scheme: every output up to the
    /// last input's time has been emitted by `push`), and resets the resampler for a new stream.
    pub fn finish(&mut self) -> Vec<Frame> {
        *self = Self::with_max_gap(self.fps, self.max_gap);
        Vec::new()
    }

    fn output(&mut self, a: &Frame, b: &Frame, alpha: f64) -> Frame {
        let positions = if alpha == 0.0 {
            a.positions.clone()
        } else if alpha == 1.0 {
            b.positions.clone()
        } else {
            a.positions
                .iter()
                .zip(&b.positions)
                .map(|(p, q)| std::array::from_fn(|i| (1.0 - alpha) * p[i] + alpha * q[i]))
                .collect()
        };
        let origin = if alpha == 0.0 {
            a.origin.clone()
        } else if alpha == 1.0 {
            b.origin.clone()
        } else {
            format!("{} ~ {} at {alpha:.4}", a.origin, b.origin)
        };
        let frame = Frame { index: self.emitted, time: self.out_time(), positions, faces: b.faces.clone(), origin };
        self.emitted += 1;
        self.next_k += 1;
        frame
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(index: u64, time: f64, x: f64) -> Frame {
        Frame { index, time, positions: vec![[x, 2.0 * x, 0.0]], faces: None, origin: format!("f{index}") }
    }

    /// Plain oracle: every output time against the whole input list.
    fn oracle(inputs: &[(f64, f64)], fps: f64) -> Vec<(f64, f64)> {
        let (t0, t1) = (inputs[0].0, inputs[inputs.len() - 1].0);
        let mut out = Vec::new();
        let mut k = (t0 * fps - 1e-9).ceil() as i64;
        while (k as f64 / fps) <= t1 + 1e-9 {
            let t = k as f64 / fps;
            let i = inputs.iter().rposition(|&(ti, _)| ti <= t + 1e-9).unwrap();
            let x = if i + 1 == inputs.len() || (inputs[i].0 - t).abs() < 1e-9 {
                inputs[i].1
            } else {
                let (ta, xa) = inputs[i];
                let (tb, xb) = inputs[i + 1];
                let a = (t - ta) / (tb - ta);
                (1.0 - a) * xa + a * xb
            };
            out.push((t, x));
            k += 1;
        }
        out
    }

    #[test]
    fn matches_the_oracle_on_irregular_times() {
        let mut rng = crate::rng::SplitMix64::new(5);
        for fps in [7.0, 30.0, 24.5] {
            let mut t = rng.uniform(0.0, 0.3);
            let inputs: Vec<(f64, f64)> = (0..40)
                .map(|_| {
                    t += rng.uniform(0.01, 0.2);
                    (t, rng.uniform(-1.0, 1.0))
                })
                .collect();
            let mut r = Resampler::new(fps);
            let mut got = Vec::new();
            for (i, &(t, x)) in inputs.iter().enumerate() {
                got.extend(r.push(frame(i as u64, t, x)));
            }
            got.extend(r.finish());
            let want = oracle(&inputs, fps);
            assert_eq!(got.len(), want.len(), "fps {fps}");
            for (j, (g, w)) in got.iter().zip(&want).enumerate() {
                assert_eq!(g.index, j as u64);
                assert!((g.time - w.0).abs() < 1e-12, "output {j}: time {} vs {}", g.time, w.0);
                assert!((g.positions[0][0] - w.1).abs() < 1e-12, "output {j}: {} vs {}", g.positions[0][0], w.1);
                assert!((g.positions[0][1] - 2.0 * w.1).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn a_gap_wider_than_max_gap_restarts_instead_of_filling() {
        let mut r = Resampler::with_max_gap(10.0, 1.0);
        let mut got = r.push(frame(0, 0.0, 0.0));
        got.extend(r.push(frame(1, 0.5, 5.0)));
        assert_eq!(r.take_gap(), None);
        // 1000 seconds later: no 10,000 frames, one restart.
        got.extend(r.push(frame(2, 1000.0, 7.0)));
        let gap = r.take_gap().expect("gap reported");
        assert_eq!(gap.from, "f1");
        assert!((gap.seconds - 999.5).abs() < 1e-9);
        assert_eq!(r.take_gap(), None);
        got.extend(r.push(frame(3, 1000.2, 9.0)));
        let xs: Vec<f64> = got.iter().map(|f| f.positions[0][0]).collect();
        assert_eq!(xs[..6], [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(xs[6..], [7.0, 8.0, 9.0]);
        assert!(got.iter().enumerate().all(|(i, f)| f.index == i as u64));
        // A gap of exactly max_gap is still filled.
        let mut r = Resampler::with_max_gap(10.0, 1.0);
        r.push(frame(0, 0.0, 0.0));
        assert_eq!(r.push(frame(1, 1.0, 1.0)).len(), 10);
        assert_eq!(r.take_gap(), None);
    }

    #[test]
    fn same_rate_is_identity_and_bad_frames_are_dropped() {
        let mut r = Resampler::new(10.0);
        let mut got = Vec::new();
        for i in 0..5u64 {
            got.extend(r.push(frame(i, i as f64 / 10.0, i as f64)));
        }
        got.extend(r.push(frame(9, 0.2, 9.0)));
        assert_eq!(r.dropped(), 1);
        assert_eq!(got.len(), 5);
        for (i, f) in got.iter().enumerate() {
            assert_eq!(f.positions[0][0], i as f64);
            assert_eq!(f.origin, format!("f{i}"));
        }
        // Doubling the rate puts midpoints in between.
        let mut r = Resampler::new(20.0);
        let out: Vec<Frame> = (0..3u64).flat_map(|i| r.push(frame(i, i as f64 / 10.0, i as f64))).collect();
        let xs: Vec<f64> = out.iter().map(|f| f.positions[0][0]).collect();
        assert_eq!(xs, vec![0.0, 0.5, 1.0, 1.5, 2.0]);
    }
}
