//! How noisy the sensors really are, learnt from their own samples: a configured noise below
//! the true one makes the filter learn the accelerometer's bias from noise and claim it
//! known, and v̂ then drifts through a stop with a σ that does not cover it (a Monte Carlo
//! stop with wheel and accelerometer noise twice the defaults: 0.99 m/s off while valid, 3σ
//! coverage 73 %; 0.08 m/s with the true noise configured). The configured values are the
//! floor: a learnt noise only ever widens the filter's variances (it also widens its gates,
//! which is why one outlier may move it only a little).
//!
//! For white noise of σ on a signal that changes smoothly, the second difference of three
//! evenly spaced samples, `x₂ − 2x₁ + x₀`, has variance 6σ² (the signal's own curvature over
//! two sample periods is negligible at the rates a CAN bus carries).

/// Samples the running mean of the squared second differences averages over once it has that
/// many (before, it is the plain mean of those it has).
const MEMORY_SAMPLES: f64 = 200.0;

/// Longest step between two samples that still counts as consecutive, s: across a longer gap
/// the signal's change is not noise.
const MAX_STEP_S: f64 = 0.05;

/// How unevenly three samples may be spaced (relative to the first step) and still count.
const MAX_JITTER: f64 = 0.25;

/// A second difference beyond this many of its own σ (√6 σ) counts only up to it: one spike
/// (a frame reading 0) would otherwise raise σ fortyfold and loosen every consistency check for
/// many seconds. Once the memory is full, each such sample raises the variance by about 7 %.
const CLIP_SIGMAS: f64 = 4.0;
/// Clipping starts once this many differences are in: before, σ is not yet known (the
/// configured floor may be far below the truth, or 0).
const CLIP_AFTER_SAMPLES: f64 = 20.0;

/// One sensor's noise, learnt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct NoiseTrack {
    configured_std: f64,
    mean_square: f64,
    samples: f64,
    /// The last two samples, newest first: (time, value).
    last: [Option<(f64, f64)>; 2],
}

impl NoiseTrack {
    pub fn new(configured_std: f64) -> Self {
        Self {
            configured_std,
            mean_square: 0.0,
            samples: 0.0,
            last: [None, None],
        }
    }

    /// A sample taken at `time_s`. Samples at the same time as the last are skipped.
    pub fn observe(&mut self, time_s: f64, value: f64) {
        if !(time_s.is_finite() && value.is_finite()) {
            return;
        }
        if let [Some((t1, x1)), second] = self.last {
            let step = time_s - t1;
            if step <= 0.0 {
                return;
            }
            if step > MAX_STEP_S {
                self.last = [Some((time_s, value)), None];
                return;
            }
            if let Some((t0, x0)) = second {
                let first = t1 - t0;
                if (step - first).abs() <= MAX_JITTER * first {
                    let mut d2 = value - 2.0 * x1 + x0;
                    let limit = CLIP_SIGMAS * (6.0f64).sqrt() * self.std();
                    if self.samples >= CLIP_AFTER_SAMPLES && limit > 0.0 {
                        d2 = d2.clamp(-limit, limit);
                    }
                    let next = self.mean_square
                        + (d2 * d2 - self.mean_square) / (self.samples + 1.0).min(MEMORY_SAMPLES);
                    if next.is_finite() {
                        self.samples = (self.samples + 1.0).min(MEMORY_SAMPLES);
                        self.mean_square = next;
                    }
                }
            }
        }
        self.last = [Some((time_s, value)), self.last[0]];
    }

    /// The samples so far are not to be differenced with the next (the signal is about to
    /// change for reasons other than noise, such as a brake).
    pub fn break_run(&mut self) {
        self.last = [None, None];
    }

    /// What was learnt is dropped (the sensor was found faulty: its readings were not noise).
    pub fn forget(&mut self) {
        *self = Self::new(self.configured_std);
    }

    /// 1σ of the noise: the learnt value, never below the configured one.
    pub fn std(&self) -> f64 {
        (self.mean_square / 6.0).sqrt().max(self.configured_std)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Deterministic Gaussian samples (Box–Muller on an xorshift).
    fn gaussian(seed: u64) -> impl FnMut() -> f64 {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        move || (-2.0 * uniform().ln()).sqrt() * (std::f64::consts::TAU * uniform()).cos()
    }

    /// A track of `configured` σ fed `samples` readings 10 ms apart: `signal(k, t)` plus
    /// white noise of `noise_std` (drawn from `seed`).
    fn fed(
        configured: f64,
        seed: u64,
        samples: usize,
        noise_std: f64,
        signal: impl Fn(usize, f64) -> f64,
    ) -> NoiseTrack {
        let mut noise = gaussian(seed);
        let mut track = NoiseTrack::new(configured);
        for k in 0..samples {
            let t = k as f64 * 0.01;
            track.observe(t, signal(k, t) + noise_std * noise());
        }
        track
    }

    #[test]
    fn learns_a_noise_above_the_configured_one_on_a_ramp() {
        // A steady deceleration: its second difference is zero.
        let track = fed(0.1, 1, 2000, 0.2, |_, t| 30.0 - 3.0 * t);
        assert!((track.std() - 0.2).abs() < 0.02, "{}", track.std());
    }

    /// One frame reading 0 at 67 rad/s among white noise of the configured σ.
    #[test]
    fn one_spike_moves_the_noise_only_a_little() {
        let track = fed(0.1, 2, 1000, 0.1, |k, _| if k == 500 { 0.0 } else { 67.0 });
        assert!(track.std() < 0.15, "{}", track.std());
    }

    /// A configured noise of 0 (allowed) is no floor for the clipping: the noise is learnt.
    #[test]
    fn learns_from_a_configured_noise_of_zero() {
        let track = fed(0.0, 4, 3000, 0.1, |_, _| -3.0);
        assert!((track.std() - 0.1).abs() < 0.015, "{}", track.std());
    }

    #[test]
    fn forgetting_goes_back_to_the_configured_noise() {
        let mut track = fed(0.05, 5, 500, 0.5, |_, _| 20.0);
        assert!(track.std() > 0.3, "{}", track.std());
        track.forget();
        assert_eq!(track.std(), 0.05);
    }

    /// Noise four times the configured value is still learnt, through the clipping.
    #[test]
    fn learns_a_noise_far_above_the_configured_one() {
        let track = fed(0.05, 3, 3000, 0.2, |_, _| 20.0);
        assert!((track.std() - 0.2).abs() < 0.03, "{}", track.std());
    }

    #[test]
    fn gaps_and_uneven_steps_are_not_taken_for_noise() {
        let mut track = NoiseTrack::new(0.05);
        let mut t = 0.0;
        for k in 0..500 {
            // Every tenth step a 0.3 s gap; every seventh a step twice as long.
            t += match (k % 10, k % 7) {
                (0, _) => 0.3,
                (_, 0) => 0.02,
                _ => 0.01,
            };
            track.observe(t, 20.0 - 4.0 * t);
        }
        assert_eq!(track.std(), 0.05);
    }

    proptest! {
        /// Never below the configured noise, whatever the samples.
        #[test]
        fn never_below_the_configured_noise(
            configured in 0.0f64..1.0,
            values in proptest::collection::vec(-1e3f64..1e3, 0..50),
        ) {
            let mut track = NoiseTrack::new(configured);
            for (k, v) in values.iter().enumerate() {
                track.observe(k as f64 * 0.01, *v);
            }
            prop_assert!(track.std() >= configured);
            prop_assert!(track.std().is_finite());
        }
    }
}
