//! The accelerometer checked against the wheels.
//!
//! - Sign: while every wheel decelerates hard, the body cannot feel a forward specific force
//!   (every tyre force points back). A reading that does is reversed, or stuck forward.
//! - Scale: while the wheels roll free and the speed changes, the accelerometer's smoothed
//!   reading regressed on the wheels' smoothed derivative gives its scale (and offset). Both
//!   sides are smoothed by the same filter, so neither lags the other.
//! - Stuck: the same value over many samples while the fastest wheel's speed moves.

use super::super::trend::ExpSlope;
use super::PlausibilitySettings;
use super::frozen::Frozen;

/// Why the accelerometer is left out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AccelFault {
    /// It reads forward while every wheel decelerates, or its estimated scale is negative.
    Sign,
    /// Its estimated scale is off 1 by more than `accel_scale_tolerance`.
    Scale,
    /// Its reading repeats one value while the wheels' speed moves.
    Stuck,
    /// It reads backwards (a sign fault that the reading turned round explains): used with its
    /// sign turned. The mounting belongs in the config (`[accel] scale = -1.0`).
    Reversed,
}

/// What the wheels say at the time of an accelerometer sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct WheelsView {
    /// The mean of the current wheels' own trends, m/s² (averaged, the ABS cycles of the
    /// wheels partly cancel).
    pub mean_trend_mps2: Option<f64>,
    /// The least deceleration among the current wheels' own trends, m/s² (a wheel spinning
    /// down from wheelspin decelerates while the body does not; the undriven ones do not).
    pub max_trend_mps2: Option<f64>,
    /// Whether every current wheel is braked.
    pub all_braked: bool,
    /// The median calibrated speed of the current wheels, when every one of them rolls free.
    pub free_median_mps: Option<f64>,
    /// The fastest current wheel, m/s.
    pub fastest_mps: Option<f64>,
}

/// Sums of an exponentially forgetting regression of a on d.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Regression {
    n: f64,
    d: f64,
    a: f64,
    dd: f64,
    da: f64,
    aa: f64,
    /// Time covered, s (up to the memory).
    span_s: f64,
    /// The last step and its forgetting factor (one `exp` per change of step, not per pair).
    cached: Option<(f64, f64)>,
}

/// The accelerometer's scale as the regression sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaleEstimate {
    /// Reading per m/s² of true acceleration (−1: mounted backwards).
    pub scale: f64,
    /// 1σ of that.
    pub scale_std: f64,
    /// Reading at zero acceleration, m/s² (mounting tilt, grade and bias).
    pub offset_mps2: f64,
}

impl Regression {
    fn add(&mut self, dt: f64, tau_s: f64, d: f64, a: f64) {
        let f = match self.cached {
            Some((step, f)) if step == dt => f,
            _ => {
                let f = (-dt / tau_s).exp();
                self.cached = Some((dt, f));
                f
            }
        };
        self.n = f * self.n + 1.0;
        self.d = f * self.d + d;
        self.a = f * self.a + a;
        self.dd = f * self.dd + d * d;
        self.da = f * self.da + d * a;
        self.aa = f * self.aa + a * a;
        self.span_s = (self.span_s + dt).min(tau_s);
    }

    /// The scale and offset of `a = scale·d + offset`, by least squares with a prior on the
    /// offset (0 ± `offset_prior`: mounting tilt, grade and bias are bounded), so a steady
    /// acceleration already tells a sign: a reading of −1.6 m/s² while the wheels gain
    /// 1.8 m/s² would need an offset of −3.4. `residual_std` is the scatter of one smoothed
    /// pair; the pairs are correlated over the smoothing's memory `slope_tau_s`. `None` until
    /// the regression spans 4 memories.
    fn estimate(
        &self,
        residual_std: f64,
        offset_prior: f64,
        slope_tau_s: f64,
    ) -> Option<ScaleEstimate> {
        let independent = self.span_s / slope_tau_s;
        if self.n < 3.0 || independent < 4.0 {
            return None;
        }
        // Each pair weighs as 1/(n/independent) of an independent one, in units of 1/σ_r².
        let c = independent / self.n;
        let prior = (residual_std / offset_prior).powi(2);
        let (m00, m01, m11) = (c * self.dd, c * self.d, c * self.n + prior);
        let (b0, b1) = (c * self.da, c * self.a);
        let det = m00 * m11 - m01 * m01;
        if !(det.is_finite() && det > 1e-12) {
            return None;
        }
        let scale = (m11 * b0 - m01 * b1) / det;
        let offset = (m00 * b1 - m01 * b0) / det;
        // The assumed scatter, not the fitted one: pitch, traction slip and grade changes are
        // systematic, and a fit on the data alone understated them (healthy sensors isolated
        // on 3 of 300 realism stops).
        Some(ScaleEstimate {
            scale,
            scale_std: residual_std * (m11 / det).sqrt(),
            offset_mps2: offset,
        })
    }
}

/// The accelerometer's cross-check state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct AccelCheck {
    frozen: Frozen,
    /// CUSUM of the forward reading beyond the slack while braked, m/s.
    forward_evidence_mps: f64,
    /// ∫(a − b̂ − the wheels' trend) dt while it read forward: how far it may have carried v̂.
    suspect_mps: f64,
    /// ∫a dt while the wheels roll free, the input of `accel_slope`.
    integral_mps: f64,
    accel_slope: ExpSlope,
    speed_slope: ExpSlope,
    /// How long both slopes have been fed, s.
    smoothed_for_s: f64,
    /// When the last sample came.
    last_time_s: Option<f64>,
    regression: Regression,
    agree_since_s: Option<f64>,
    pub fault: Option<AccelFault>,
    /// The latest sample contradicted the wheels (not yet for long enough to isolate).
    pub suspected: bool,
    /// Sign fault: how long the reading turned round has read what the braked wheels do, s.
    reversal_agree_s: f64,
    /// The latest sample repeats the one before, and the wheels' trend disagrees with it.
    pub repeat_contradicted: bool,
}

impl AccelCheck {
    /// The latest scale estimate, if the drive so far has shown one.
    pub fn scale(&self, s: &PlausibilitySettings) -> Option<ScaleEstimate> {
        self.regression.estimate(
            s.accel_cal_residual_std_mps2,
            s.accel_offset_prior_mps2,
            s.accel_slope_tau_s,
        )
    }

    /// Takes a sample `accel_mps2` over `dt_s` (the filter's bias estimate `bias_mps2`).
    /// On a new isolation returns how far v̂ may have been carried wrong by it, m/s.
    pub fn observe(
        &mut self,
        s: &PlausibilitySettings,
        time_s: f64,
        dt_s: f64,
        reading_mps2: f64,
        bias_mps2: f64,
        view: &WheelsView,
    ) -> Option<f64> {
        let before = self.fault;
        let was_reversed = self.reversed();
        // Once found reversed, every check runs on the reading turned round.
        let accel_mps2 = if was_reversed {
            -reading_mps2
        } else {
            reading_mps2
        };
        let forward = accel_mps2 - bias_mps2;
        self.frozen
            .observe(time_s, accel_mps2, view.fastest_mps, s.stuck_settle_s);
        // A steady deceleration read with little noise may repeat for a while: stuck at once
        // if the wheels moved at a rate the repeated value does not explain, and in any case
        // once it has repeated for `stuck_long_s` while they moved (no live sensor does).
        let stuck = self
            .frozen
            .stuck(
                time_s,
                view.fastest_mps,
                s.stuck_after_s,
                s.stuck_min_samples,
                s.stuck_motion_mps,
            )
            .is_some_and(|(moved, span)| {
                (forward - moved / span).abs() > s.stuck_rate_mps2 || span >= s.stuck_long_s
            });
        let braking_hard = view
            .max_trend_mps2
            .is_some_and(|t| t < -s.braked_decel_mps2);
        // Braked and decelerating, yet read forward: a CUSUM of the reading beyond a slack,
        // suspected at once, isolated once it sums to `forward_evidence_mps`. A hard stop's
        // reversed reading gets there in two samples, an icy one's (0.5 m/s²) in half a second.
        let decelerating = view.mean_trend_mps2.is_some_and(|t| t < 0.0);
        if braking_hard || (view.all_braked && decelerating) {
            self.forward_evidence_mps =
                (self.forward_evidence_mps + (forward - s.forward_slack_mps2) * dt_s).max(0.0);
        } else {
            self.forward_evidence_mps = 0.0;
        }
        if self.forward_evidence_mps > 0.0 {
            // Reversed, it carried v̂ the wrong way by twice what it read.
            self.suspect_mps += 2.0 * forward.max(0.0) * dt_s;
        } else {
            self.suspect_mps = 0.0;
        }
        let reads_forward = self.forward_evidence_mps >= s.forward_evidence_mps;
        self.suspected = self.forward_evidence_mps >= 0.25 * s.forward_evidence_mps;
        // A repeated value the wheels' trend does not bear out may be a stuck one; so may one
        // repeated while every wheel is braked (at a brake onset the trend has yet to show).
        self.repeat_contradicted = self.frozen.repeats() >= 2
            && (view.all_braked
                || view
                    .mean_trend_mps2
                    .is_some_and(|t| (forward - t).abs() > s.stuck_rate_mps2));
        // A gap in the samples (a lossy bus) leaves the integral short of the motion the
        // wheels saw in it: the smoothing starts again after one.
        let gap = self.last_time_s.is_some_and(|t| time_s - t > s.accel_gap_s);
        self.last_time_s = Some(time_s);
        let none = WheelsView::default();
        self.learn_scale(s, dt_s, accel_mps2, if gap { &none } else { view });
        let scale = self.scale(s);
        let tolerance = s.accel_scale_tolerance;
        let scale_fault = scale.and_then(|e| {
            let off = (e.scale - 1.0).abs() - 3.0 * e.scale_std > tolerance;
            if e.scale + 3.0 * e.scale_std < 0.0 || (off && e.scale < 0.0) {
                Some(AccelFault::Sign)
            } else if off {
                Some(AccelFault::Scale)
            } else {
                None
            }
        });
        let scale_agrees =
            scale.is_some_and(|e| (e.scale - 1.0).abs() + 3.0 * e.scale_std < tolerance);
        match self.fault {
            None | Some(AccelFault::Reversed) => {
                if reads_forward {
                    self.fault = Some(AccelFault::Sign);
                }
                if stuck {
                    self.fault = Some(AccelFault::Stuck);
                    self.suspect_mps = self.suspect_mps.max(s.stuck_motion_mps);
                } else if let Some(fault) = scale_fault {
                    self.fault.get_or_insert(fault);
                }
                if was_reversed && self.fault == Some(AccelFault::Sign) {
                    // Wrong the other way round too: left out.
                    self.reversal_agree_s = 0.0;
                }
            }
            Some(AccelFault::Stuck) => {
                if stuck {
                    self.agree_since_s = None;
                } else if self.frozen.changed() || self.agree_since_s.is_some() {
                    self.readmit_after(s, time_s);
                }
            }
            Some(AccelFault::Sign) => {
                // Turned round, does it read what the braked wheels do, for a while? Then it is
                // mounted backwards, and of use again; read as it is and agreeing (a false
                // alarm), it is taken back; else (stuck forward) it stays out.
                let turned = -accel_mps2 - bias_mps2;
                if view.all_braked && decelerating {
                    let explained = view
                        .mean_trend_mps2
                        .is_some_and(|t| (turned - t).abs() < s.stuck_rate_mps2);
                    self.reversal_agree_s = if explained {
                        self.reversal_agree_s + dt_s
                    } else {
                        0.0
                    };
                }
                // The sign is known to be wrong; −1 within the estimate's 3σ (and the tolerance)
                // says it is mounted backwards rather than broken.
                let regression_reversed = scale.is_some_and(|e| {
                    (e.scale + 1.0).abs() < s.accel_scale_tolerance + 3.0 * e.scale_std
                });
                let braking_agrees = braking_hard && forward < -0.5 * s.braked_decel_mps2;
                if self.reversal_agree_s >= s.readmit_after_s || regression_reversed {
                    self.reverse();
                } else if scale_agrees || braking_agrees {
                    self.readmit_after(s, time_s);
                } else if reads_forward || scale_fault.is_some() {
                    self.agree_since_s = None;
                }
            }
            Some(AccelFault::Scale) => {
                // Agreement: a regression inside the tolerance.
                if scale_agrees {
                    self.readmit_after(s, time_s);
                } else if scale_fault.is_some() {
                    self.agree_since_s = None;
                }
            }
        }
        let newly = self.fault.is_some() && self.fault != before;
        let suspect = self.suspect_mps;
        if newly {
            self.suspect_mps = 0.0;
        }
        newly.then_some(suspect)
    }

    /// From now on the reading is turned round; what was learnt of it so far was learnt
    /// backwards.
    fn reverse(&mut self) {
        self.fault = Some(AccelFault::Reversed);
        self.regression = Regression::default();
        self.accel_slope.clear();
        self.speed_slope.clear();
        self.integral_mps = 0.0;
        self.smoothed_for_s = 0.0;
        self.forward_evidence_mps = 0.0;
        self.reversal_agree_s = 0.0;
        self.agree_since_s = None;
    }

    /// Whether the reading is turned round before use.
    pub fn reversed(&self) -> bool {
        self.fault == Some(AccelFault::Reversed)
    }

    /// Whether the accelerometer is left out.
    pub fn isolated(&self) -> bool {
        self.fault.is_some() && !self.reversed()
    }

    fn readmit_after(&mut self, s: &PlausibilitySettings, time_s: f64) {
        let since = *self.agree_since_s.get_or_insert(time_s);
        if time_s - since >= s.readmit_after_s {
            self.fault = None;
            self.agree_since_s = None;
            self.forward_evidence_mps = 0.0;
            self.suspect_mps = 0.0;
        }
    }

    /// Feeds the scale regression while the wheels roll free; forgets the smoothing when they
    /// do not (a braked wheel's derivative is not the body's).
    fn learn_scale(
        &mut self,
        s: &PlausibilitySettings,
        dt: f64,
        accel_mps2: f64,
        view: &WheelsView,
    ) {
        let Some(speed) = view.free_median_mps else {
            self.accel_slope.clear();
            self.speed_slope.clear();
            self.integral_mps = 0.0;
            self.smoothed_for_s = 0.0;
            return;
        };
        self.integral_mps += accel_mps2 * dt;
        self.smoothed_for_s += dt;
        self.accel_slope
            .add(dt, s.accel_slope_tau_s, self.integral_mps);
        self.speed_slope.add(dt, s.accel_slope_tau_s, speed);
        // A slope over less than its memory is mostly the noise of its first points.
        if self.smoothed_for_s < s.accel_slope_tau_s {
            return;
        }
        if let (Some(a), Some(d)) = (self.accel_slope.slope(), self.speed_slope.slope()) {
            self.regression.add(dt, s.accel_cal_tau_s, d, a);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four braked wheels decelerating at 8 m/s².
    fn braking() -> WheelsView {
        WheelsView {
            mean_trend_mps2: Some(-8.0),
            max_trend_mps2: Some(-7.0),
            all_braked: true,
            free_median_mps: None,
            fastest_mps: Some(20.0),
        }
    }

    #[test]
    fn a_false_sign_alarm_is_taken_back_once_the_reading_agrees() {
        let s = PlausibilitySettings::default();
        let mut check = AccelCheck::default();
        let mut t = 0.0;
        let mut step = |check: &mut AccelCheck, reading: f64, k: u32| {
            t += 0.01;
            // A live sensor's noise, so nothing reads as stuck.
            let noise = if k % 2 == 0 { 0.01 } else { -0.01 };
            check.observe(&s, t, 0.01, reading + noise, 0.0, &braking())
        };
        // A burst that reads forward while every wheel brakes: isolated for its sign.
        for k in 0..10 {
            step(&mut check, 8.0, k);
        }
        assert_eq!(check.fault, Some(AccelFault::Sign));
        // Then it reads the deceleration the wheels show: taken back after 1 s, not reversed.
        for k in 0..120 {
            step(&mut check, -8.0, k);
        }
        assert_eq!(check.fault, None);
    }

    #[test]
    fn a_reading_that_turned_round_matches_the_braked_wheels_is_reversed() {
        let s = PlausibilitySettings::default();
        let mut check = AccelCheck::default();
        for k in 0..150u32 {
            let noise = if k % 2 == 0 { 0.01 } else { -0.01 };
            let t = f64::from(k + 1) * 0.01;
            check.observe(&s, t, 0.01, 8.0 + noise, 0.0, &braking());
        }
        assert_eq!(check.fault, Some(AccelFault::Reversed));
        assert!(check.reversed() && !check.isolated());
    }
}
