//! The primary vehicle-speed estimator: the accelerometer integrated with an online bias
//! estimate, anchored by the wheels whenever they can be trusted.
//!
//! The paper's observers (and the EKF) infer speed from the brake torque and a friction model.
//! Measured on the simulator, both are dominated by what they cannot know: a 5 N·m torque
//! bias drifts them by 0.07 m/s per second of braking, a 5 % torque gain error by more than a
//! metre per second, and a wrong road by 5–20 times their nominal error. This estimator uses
//! neither torque magnitudes nor a friction model:
//!
//! - state `x = [v, b]`: body speed and accelerometer bias; `v' = a_m − b`, `b` a slow
//!   random walk (it also absorbs road grade);
//! - a wheel that is not braked (`T_b` below a threshold for a settling time) and whose speed
//!   moves with the body (filtered `d(R·ω − v̂)/dt` near 0, so it is not still spinning up)
//!   rolls with ≈ 0 slip, so `R·ω` is a direct measurement of `v`: this calibrates the bias
//!   while cruising and anchors `v`;
//! - a braked wheel has slip ≥ 0, so `R·ω ≤ v`: it is used only as a lower bound (an
//!   update when the estimate falls clearly, 3σ, below it);
//! - all wheels share one body, so every valid wheel updates the same state;
//! - a trusted measurement waits `trust_delay_s` before it is fused (shifted by the
//!   accelerometer's integral meanwhile), and is dropped if its wheel's brake comes on in that
//!   time: the sensors report the onset a window late, and by then the wheel is already
//!   slipping;
//! - with no anchor at all (joined mid-stop, so every wheel slips), a braked wheel whose slip
//!   holds still, as an ABS holds it, still tells the speed: `R·ω = (1 − λ)(v₀ + ∫a)`, so a
//!   least-squares fit of R·ω on the accelerometer's integral gives `1 − λ` as its slope and
//!   `v₀` from its intercept. It is applied only while no trusted wheel has anchored v̂.
//!
//! Its accuracy during a stop is set by how well the bias was learnt before it and by the
//! accelerometer's noise integrated over the stop; with no unbraked phase at all it is only as
//! good as the accelerometer bias allows. Without an accelerometer it holds v and relies on
//! the wheels alone.

use nalgebra::{Matrix2, RowVector2, Vector2};

use super::finite_dt;

/// Settings of the fusion filter, in the units of the sensors they describe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionSettings {
    /// Wheel radius R, m.
    pub wheel_radius_m: f64,
    /// Accelerometer white noise per sample, m/s².
    pub accel_noise_std_mps2: f64,
    /// Accelerometer sample period assumed for that noise, s.
    pub accel_sample_period_s: f64,
    /// Bias random walk, m/s² per √s.
    pub bias_walk_mps2_per_sqrt_s: f64,
    /// Initial bias uncertainty, m/s².
    pub initial_bias_std_mps2: f64,
    /// Wheel-speed noise per sample, rad/s.
    pub wheel_speed_std_radps: f64,
    /// Slip of an unbraked, free-rolling wheel (rolling resistance, tyre growth), relative.
    pub free_rolling_slip_std: f64,
    /// Brake torque below which a wheel counts as unbraked, N·m.
    pub unbraked_torque_nm: f64,
    /// Time after the brake is released before the wheel is trusted again, s (spin-up).
    pub release_settle_s: f64,
    /// Largest slip rate `d(R·ω − v̂)/dt` of a trusted wheel, m/s². An unbraked wheel that is
    /// still spinning back up from slip (slowly, on ice) exceeds it.
    pub max_slip_rate_mps2: f64,
    /// Memory of the slip-rate regression (exponential forgetting), s.
    pub slip_rate_tau_s: f64,
    /// Largest accelerometer bias believed, m/s² (sensor offset plus a 5 % grade).
    pub max_accel_bias_mps2: f64,
    /// How long a trusted wheel measurement is held back before it is fused, s. At most
    /// `PENDING` sensor periods; 0 fuses at once.
    pub trust_delay_s: f64,
    /// Held-slip fix: time after brake onset before a braked wheel's samples enter the fit, s
    /// (the slip is still rising).
    pub held_slip_settle_s: f64,
    /// Held-slip fix: shortest span of the fit, s.
    pub held_slip_min_span_s: f64,
    /// Held-slip fix: how far the ABS's mean slip may wander over the fit (1σ); it sets the
    /// fix's model error, `v · wander / (1 − λ)`.
    pub held_slip_wander: f64,
    /// `VehicleSpeedValid` needs the speed's 1σ at or below this, m/s.
    pub valid_max_stddev_mps: f64,
}

/// What the fusion knows of one wheel's brake.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Brake {
    /// Not braked: the wheel may roll freely.
    Released,
    /// Braked: the wheel may slip, so it only bounds the speed from below.
    Applied,
    /// Not known (pressure not yet seen, or timed out): treated as applied, since taking an
    /// unknown brake for released would trust a wheel that may slip.
    Unknown,
}

/// A setting outside its meaningful range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("fusion setting {name} = {value}: {expected}")]
pub struct FusionSettingsError {
    /// The setting's field name.
    pub name: &'static str,
    /// Its value.
    pub value: f64,
    /// What it must be.
    pub expected: &'static str,
}

impl FusionSettings {
    /// Checks every setting's range.
    pub fn validate(&self) -> Result<(), FusionSettingsError> {
        let positive = [
            ("wheel_radius_m", self.wheel_radius_m),
            ("accel_sample_period_s", self.accel_sample_period_s),
            ("initial_bias_std_mps2", self.initial_bias_std_mps2),
            ("wheel_speed_std_radps", self.wheel_speed_std_radps),
            ("max_slip_rate_mps2", self.max_slip_rate_mps2),
            ("slip_rate_tau_s", self.slip_rate_tau_s),
            ("max_accel_bias_mps2", self.max_accel_bias_mps2),
            ("held_slip_min_span_s", self.held_slip_min_span_s),
            ("valid_max_stddev_mps", self.valid_max_stddev_mps),
        ];
        let non_negative = [
            ("accel_noise_std_mps2", self.accel_noise_std_mps2),
            ("bias_walk_mps2_per_sqrt_s", self.bias_walk_mps2_per_sqrt_s),
            ("free_rolling_slip_std", self.free_rolling_slip_std),
            ("unbraked_torque_nm", self.unbraked_torque_nm),
            ("release_settle_s", self.release_settle_s),
            ("trust_delay_s", self.trust_delay_s),
            ("held_slip_settle_s", self.held_slip_settle_s),
            ("held_slip_wander", self.held_slip_wander),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(FusionSettingsError {
                    name,
                    value,
                    expected: "a finite number > 0",
                });
            }
        }
        for (name, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(FusionSettingsError {
                    name,
                    value,
                    expected: "a finite number ≥ 0",
                });
            }
        }
        Ok(())
    }
}

impl Default for FusionSettings {
    fn default() -> Self {
        Self {
            wheel_radius_m: 0.25,
            accel_noise_std_mps2: 0.1,
            accel_sample_period_s: 0.01,
            bias_walk_mps2_per_sqrt_s: 0.002,
            initial_bias_std_mps2: 0.3,
            wheel_speed_std_radps: 0.1,
            free_rolling_slip_std: 0.002,
            unbraked_torque_nm: 30.0,
            release_settle_s: 0.2,
            max_slip_rate_mps2: 0.3,
            slip_rate_tau_s: 0.3,
            max_accel_bias_mps2: 0.5,
            trust_delay_s: 0.03,
            held_slip_settle_s: 0.05,
            held_slip_min_span_s: 0.1,
            held_slip_wander: 0.01,
            valid_max_stddev_mps: 0.3,
        }
    }
}

/// What the fusion filter knows after an update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionEstimate {
    /// Body speed, m/s.
    pub speed_mps: f64,
    /// 1σ uncertainty of the speed, m/s.
    pub speed_std_mps: f64,
    /// Estimated accelerometer bias, m/s².
    pub accel_bias_mps2: f64,
    /// False until the first wheel measurement initialised the filter.
    pub initialised: bool,
    /// Whether the speed may be trusted: initialised, σ within `valid_max_stddev_mps`, and the
    /// filter's consistency checks pass.
    pub valid: bool,
}

/// How many standard deviations a braked wheel must exceed v̂ by before it lifts it.
const BOUND_SIGMAS: f64 = 3.0;

/// Least squares of a braked wheel's R·ω on the accelerometer's integral A since the fit began:
/// sums of 1, A, A², z, A·z, z².
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct HeldSlipFit {
    n: f64,
    a: f64,
    aa: f64,
    z: f64,
    az: f64,
    zz: f64,
    /// Time and raw accelerometer integral of the first sample.
    start: Option<(f64, f64)>,
    /// Time of the last sample.
    last_s: f64,
}

/// A [`HeldSlipFit`]'s line: `z = intercept + slope · A`.
#[derive(Debug, Clone, Copy)]
struct Line {
    slope: f64,
    intercept: f64,
    /// `n·ΣA² − (ΣA)²`.
    den: f64,
    /// The scatter about the line, per sample.
    residual_var: f64,
}

/// What a [`HeldSlipFit`] says: the speed now and its variance.
#[derive(Debug, Clone, Copy, PartialEq)]
struct HeldSlipFix {
    speed_mps: f64,
    variance_mps2: f64,
    /// The part of the variance the fit's own scatter contributes (shrinks as it grows).
    fit_variance_mps2: f64,
}

impl HeldSlipFit {
    fn add(&mut self, time_s: f64, raw_integral_mps: f64, z: f64) {
        let (_, a0) = *self.start.get_or_insert((time_s, raw_integral_mps));
        let a = raw_integral_mps - a0;
        self.n += 1.0;
        self.a += a;
        self.aa += a * a;
        self.z += z;
        self.az += a * z;
        self.zz += z * z;
        self.last_s = time_s;
    }

    /// Whether the wheel has been holding its slip over the fit: its scatter about the line is
    /// no more than four times `noise_var` (the sensor's noise plus the slip's wander). A slip
    /// that rises and then holds, or an ABS cycling deeply, bends R·ω away from any line. A
    /// slip drifting steadily does not: it looks like another held slip with another v₀, which
    /// only the slope's range and the wander term guard against.
    fn holds_slip(&self, noise_var: f64) -> bool {
        self.line()
            .is_none_or(|line| line.residual_var <= 4.0 * noise_var)
    }

    /// The least-squares line, once it has 10 samples and A has moved.
    fn line(&self) -> Option<Line> {
        let den = self.n * self.aa - self.a * self.a;
        if self.n < 10.0 || den <= 0.0 {
            return None;
        }
        let slope = (self.n * self.az - self.a * self.z) / den;
        let intercept = (self.z - slope * self.a) / self.n;
        let ssr = (self.zz - intercept * self.z - slope * self.az).max(0.0);
        Some(Line {
            slope,
            intercept,
            den,
            residual_var: ssr / (self.n - 2.0),
        })
    }

    /// The fix at the last sample, once the fit spans `min_span_s` and the accelerometer
    /// moved enough to tell slope from intercept. `bias_var` is the accelerometer bias's
    /// variance, `wander` the slip's.
    fn fix(
        &self,
        raw_integral_mps: f64,
        min_span_s: f64,
        bias_var: f64,
        wander: f64,
    ) -> Option<HeldSlipFix> {
        let (t0, a0) = self.start?;
        let span_s = self.last_s - t0;
        let Line {
            slope,
            intercept,
            den,
            residual_var: sigma2,
        } = self.line()?;
        // The accelerometer's integral must spread by 0.3 m/s (1σ) or more over the fit, or
        // slope and intercept cannot be told apart.
        let a_spread = (den / (self.n * self.n)).sqrt();
        // 1 − λ: a slip between −2 % and 50 %, or the wheel is not holding a slip.
        if span_s < min_span_s || a_spread < 0.3 || !(0.5..=1.02).contains(&slope) {
            return None;
        }
        let var_slope = self.n * sigma2 / den;
        let var_intercept = self.aa * sigma2 / den;
        let cov = -self.a * sigma2 / den;
        let v0 = intercept / slope;
        // Delta method for intercept / slope.
        let var_v0 = var_intercept / slope.powi(2) + intercept.powi(2) * var_slope / slope.powi(4)
            - 2.0 * intercept * cov / slope.powi(3);
        let speed_mps = v0 + (raw_integral_mps - a0);
        // An accelerometer bias b tilts A by b·t: v₀ is off by v₀·b/|mean a|, and v by b·span.
        let mean_accel = (raw_integral_mps - a0).abs() / span_s.max(1e-3);
        let bias_term = bias_var * ((v0 / mean_accel.max(0.1)).powi(2) + span_s.powi(2));
        let wander_term = (speed_mps * wander / slope).powi(2);
        let fit_variance_mps2 = var_v0.max(0.0);
        let variance_mps2 = fit_variance_mps2 + bias_term + wander_term;
        (speed_mps.is_finite() && variance_mps2.is_finite()).then_some(HeldSlipFix {
            speed_mps,
            variance_mps2,
            fit_variance_mps2,
        })
    }
}

/// Trusted measurements a wheel can hold back at once (the oldest is fused when it is full).
const PENDING: usize = 8;

/// A trusted wheel measurement waiting for `trust_delay_s`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Pending {
    time_s: f64,
    speed_mps: f64,
    variance_mps2: f64,
    /// `∫(a − b̂) dt` when it was taken, to carry it to the time it is fused.
    accel_integral_mps: f64,
}

/// Per-wheel bookkeeping: how long the brake has been off, and the held-back measurements.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct WheelState {
    unbraked_for_s: f64,
    last_time_s: Option<f64>,
    /// Exponentially weighted regression of the gap R·ω − v̂ on time since the brake released.
    slope: SlopeFit,
    /// Ring buffer, oldest at `pending_head`.
    pending: [Pending; PENDING],
    pending_head: usize,
    pending_len: usize,
    /// Time since the brake came on, through the ABS's short releases, s; `None` once the
    /// wheel has been unbraked for `release_settle_s`.
    stop_s: Option<f64>,
    held_slip: HeldSlipFit,
    /// The fit variance of the last held-slip fix applied from this wheel.
    held_slip_applied: Option<f64>,
}

impl WheelState {
    fn push(&mut self, m: Pending) -> Option<Pending> {
        let evicted = (self.pending_len == PENDING).then(|| self.pop()).flatten();
        let slot = (self.pending_head + self.pending_len) % PENDING;
        if let Some(p) = self.pending.get_mut(slot) {
            *p = m;
            self.pending_len += 1;
        }
        evicted
    }

    fn oldest(&self) -> Option<&Pending> {
        (self.pending_len > 0)
            .then(|| self.pending.get(self.pending_head))
            .flatten()
    }

    fn pop(&mut self) -> Option<Pending> {
        let m = *self.oldest()?;
        self.pending_head = (self.pending_head + 1) % PENDING;
        self.pending_len -= 1;
        Some(m)
    }
}

/// Least-squares slope with exponential forgetting: sums of w, w·t, w·t², w·g, w·t·g.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct SlopeFit {
    n: f64,
    t: f64,
    tt: f64,
    g: f64,
    tg: f64,
}

impl SlopeFit {
    fn add(&mut self, forget: f64, t: f64, g: f64) {
        self.n = forget * self.n + 1.0;
        self.t = forget * self.t + t;
        self.tt = forget * self.tt + t * t;
        self.g = forget * self.g + g;
        self.tg = forget * self.tg + t * g;
    }

    /// The slope, or None until the points span time.
    fn slope(&self) -> Option<f64> {
        let den = self.n * self.tt - self.t * self.t;
        (self.n >= 3.0 && den > 1e-12).then(|| (self.n * self.tg - self.t * self.g) / den)
    }
}

/// What v̂ last rested on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Anchor {
    /// Only the braked wheels' lower bounds (initialised from a braked wheel): their updates
    /// shrink the covariance although they only say "not slower than this".
    Bounds,
    /// A held-slip fix.
    HeldSlip,
    /// A trusted, free-rolling wheel.
    Wheel,
}

/// The vehicle-level fusion filter for up to four wheels.
#[derive(Debug, Clone)]
pub struct SpeedFusion {
    settings: FusionSettings,
    x: Vector2<f64>,
    p: Matrix2<f64>,
    initialised: bool,
    time_s: f64,
    /// `∫(a − b̂) dt` since the start: v̂'s motion from the accelerometer alone.
    accel_integral_mps: f64,
    /// `∫a dt` since the start, the raw accelerometer, for the held-slip fits.
    raw_accel_integral_mps: f64,
    anchor: Anchor,
    wheels: [WheelState; 4],
}

impl SpeedFusion {
    /// A filter waiting for its first wheel measurement.
    pub fn new(settings: FusionSettings) -> Self {
        Self {
            settings,
            x: Vector2::zeros(),
            p: Matrix2::identity(),
            initialised: false,
            time_s: 0.0,
            accel_integral_mps: 0.0,
            raw_accel_integral_mps: 0.0,
            anchor: Anchor::Bounds,
            wheels: [WheelState::default(); 4],
        }
    }

    /// Forgets everything (for example after every input went stale).
    pub fn reset(&mut self) {
        *self = Self::new(self.settings);
    }

    /// The current estimate.
    pub fn estimate(&self) -> FusionEstimate {
        FusionEstimate {
            speed_mps: self.x[0],
            speed_std_mps: self.p[(0, 0)].max(0.0).sqrt(),
            accel_bias_mps2: self.x[1],
            initialised: self.initialised,
            valid: self.initialised
                && self.p[(0, 0)].max(0.0).sqrt() <= self.settings.valid_max_stddev_mps,
        }
    }

    /// Propagates by `dt_s` with a measured acceleration (None: no accelerometer, v held).
    pub fn predict(&mut self, dt_s: f64, long_accel_mps2: Option<f64>) {
        let dt = finite_dt(dt_s).min(1.0);
        self.time_s += dt;
        if !self.initialised || dt == 0.0 {
            return;
        }
        let s = &self.settings;
        match long_accel_mps2.filter(|a| a.is_finite()) {
            Some(a) => {
                self.accel_integral_mps += (a - self.x[1]) * dt;
                self.raw_accel_integral_mps += a * dt;
                self.x[0] = (self.x[0] + (a - self.x[1]) * dt).max(0.0);
                let f = Matrix2::new(1.0, -dt, 0.0, 1.0);
                // Accelerometer noise integrated over dt: a white sequence of variance σ² at
                // the sample period T has intensity σ²·T.
                let q_v = s.accel_noise_std_mps2.powi(2) * s.accel_sample_period_s * dt;
                let q_b = s.bias_walk_mps2_per_sqrt_s.powi(2) * dt;
                self.p = f * self.p * f.transpose() + Matrix2::new(q_v, 0.0, 0.0, q_b);
            }
            None => {
                // No accelerometer: v is a random walk as fast as hard braking.
                self.p[(0, 0)] += 100.0 * dt;
            }
        }
    }

    /// Fuses wheel `index`'s speed, given what is known of its brake.
    pub fn update_wheel(&mut self, index: usize, wheel_speed_radps: f64, brake: Brake) {
        self.fuse_wheel(index, wheel_speed_radps, brake != Brake::Released);
    }

    fn fuse_wheel(&mut self, index: usize, wheel_speed_radps: f64, braked: bool) {
        if !wheel_speed_radps.is_finite() {
            return;
        }
        let s = self.settings;
        let z = (wheel_speed_radps * s.wheel_radius_m).max(0.0);
        let r_noise = (s.wheel_speed_std_radps * s.wheel_radius_m).powi(2);
        let Some(wheel) = self.wheels.get_mut(index) else {
            return;
        };
        let dt = wheel
            .last_time_s
            .map_or(0.0, |t| (self.time_s - t).max(0.0));
        wheel.last_time_s = Some(self.time_s);
        if braked || wheel.stop_s.is_some() {
            // An ABS holds the slip through its short releases; the fit runs on through them.
            let stop_s = wheel.stop_s.map_or(0.0, |t| t + dt);
            wheel.stop_s = Some(stop_s);
            if stop_s >= s.held_slip_settle_s {
                wheel
                    .held_slip
                    .add(self.time_s, self.raw_accel_integral_mps, z);
                let noise_var = r_noise + (z * s.held_slip_wander).powi(2);
                if !wheel.held_slip.holds_slip(noise_var) {
                    // Start again from this sample: what came before did not hold one slip.
                    wheel.held_slip = HeldSlipFit::default();
                    wheel
                        .held_slip
                        .add(self.time_s, self.raw_accel_integral_mps, z);
                }
            }
        }
        if !braked {
            wheel.unbraked_for_s += dt;
            if wheel.unbraked_for_s >= s.release_settle_s {
                wheel.stop_s = None;
                wheel.held_slip = HeldSlipFit::default();
                wheel.held_slip_applied = None;
            }
            let forget = (-dt / s.slip_rate_tau_s.max(1e-3)).exp();
            wheel.slope.add(forget, wheel.unbraked_for_s, z - self.x[0]);
        } else {
            wheel.unbraked_for_s = 0.0;
            wheel.slope = SlopeFit::default();
            // The brake came on: what this wheel measured just before was already slipping.
            wheel.pending_len = 0;
        }
        let settled = wheel
            .slope
            .slope()
            .is_some_and(|rate| rate.abs() < s.max_slip_rate_mps2);
        let trusted = !braked && wheel.unbraked_for_s >= s.release_settle_s && settled;

        if !self.initialised {
            // An unbraked wheel rolls nearly free even before it has been seen to settle; a
            // braked one may already hold any slip (joined mid-stop), so v̂ then starts on it as
            // a lower bound.
            self.x = Vector2::new(z, 0.0);
            self.p = Matrix2::new(
                if braked { 25.0 } else { 0.1 },
                0.0,
                0.0,
                s.initial_bias_std_mps2.powi(2),
            );
            self.initialised = true;
            self.anchor = if braked {
                Anchor::Bounds
            } else {
                Anchor::Wheel
            };
            return;
        }
        if trusted {
            let held = Pending {
                time_s: self.time_s,
                speed_mps: z,
                variance_mps2: r_noise + (s.free_rolling_slip_std * z).powi(2),
                accel_integral_mps: self.accel_integral_mps,
            };
            let evicted = self.wheels.get_mut(index).and_then(|w| w.push(held));
            if let Some(m) = evicted {
                self.fuse_held(m);
            }
            self.fuse_due(index);
        } else if z - self.x[0] > BOUND_SIGMAS * r_noise.sqrt() {
            // A braked wheel cannot be faster than the body. Only a clear violation counts:
            // applying every noisy sample above v̂ would pull the estimate up by the noise.
            self.update(z, r_noise);
        } else if self.anchor != Anchor::Wheel {
            // Anchored by a trusted wheel, v̂ is left alone: a fix carries the slip's wander and
            // the bias's tilt, and measured over the sweep it only added error there.
            let Some(fix) = self.wheels.get(index).and_then(|w| {
                w.held_slip.fix(
                    self.raw_accel_integral_mps,
                    s.held_slip_min_span_s,
                    self.p[(1, 1)].max(0.0),
                    s.held_slip_wander,
                )
            }) else {
                return;
            };
            // While v̂ rests on lower bounds alone, their updates have shrunk its variance
            // without measuring it, so the first fix replaces v̂. Later fixes of the same fit
            // share its data and the accelerometer's bias, so they are not stacked: while v̂
            // rests on the fixes, a fit that has become four times tighter replaces v̂ again.
            let applied = self.wheels.get(index).and_then(|w| w.held_slip_applied);
            if self.anchor == Anchor::HeldSlip
                && applied.is_some_and(|last| fix.fit_variance_mps2 >= 0.25 * last)
            {
                return;
            }
            if self.anchor == Anchor::Bounds {
                // The bounds also moved the bias, which they never measured: back to the prior.
                self.x[1] = 0.0;
                self.p[(1, 1)] = s.initial_bias_std_mps2.powi(2);
            }
            self.x[0] = fix.speed_mps.max(0.0);
            self.p[(0, 0)] = fix.variance_mps2;
            self.p[(0, 1)] = 0.0;
            self.p[(1, 0)] = 0.0;
            self.anchor = Anchor::HeldSlip;
            if let Some(w) = self.wheels.get_mut(index) {
                w.held_slip_applied = Some(fix.fit_variance_mps2);
            }
        }
    }

    /// Fuses wheel `index`'s held measurements that have waited `trust_delay_s`.
    fn fuse_due(&mut self, index: usize) {
        let due = self.time_s - self.settings.trust_delay_s;
        while let Some(m) = self
            .wheels
            .get_mut(index)
            .filter(|w| w.oldest().is_some_and(|m| m.time_s <= due + 1e-9))
            .and_then(WheelState::pop)
        {
            self.fuse_held(m);
        }
    }

    /// A held measurement, carried to now by the accelerometer's motion since it was taken
    /// (plus that motion's noise).
    fn fuse_held(&mut self, m: Pending) {
        let s = &self.settings;
        let age_s = (self.time_s - m.time_s).max(0.0);
        let z = m.speed_mps + (self.accel_integral_mps - m.accel_integral_mps);
        let r = m.variance_mps2 + s.accel_noise_std_mps2.powi(2) * s.accel_sample_period_s * age_s;
        self.update(z.max(0.0), r);
        self.anchor = Anchor::Wheel;
    }

    fn update(&mut self, z: f64, r: f64) {
        let h = RowVector2::new(1.0, 0.0);
        let s = self.p[(0, 0)] + r;
        if !(s.is_finite() && s > 0.0) {
            return;
        }
        let k = self.p * h.transpose() / s;
        self.x += k * (z - self.x[0]);
        let b_max = self.settings.max_accel_bias_mps2;
        self.x[1] = self.x[1].clamp(-b_max, b_max);
        let i_kh = Matrix2::identity() - k * h;
        self.p = i_kh * self.p * i_kh.transpose() + k * k.transpose() * r;
        self.p = 0.5 * (self.p + self.p.transpose());
        if !self.x.iter().chain(self.p.iter()).all(|v| v.is_finite()) {
            self.reset();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The brake state a torque stands for, at the default threshold.
    fn brake(torque_nm: f64) -> Brake {
        if torque_nm >= FusionSettings::default().unbraked_torque_nm {
            Brake::Applied
        } else {
            Brake::Released
        }
    }

    #[test]
    fn learns_the_bias_while_cruising_then_integrates_through_a_stop() {
        let mut f = SpeedFusion::new(FusionSettings::default());
        let bias = 0.05;
        let (mut v, dt) = (30.0, 0.01);
        // 2 s of cruising, unbraked wheels at ω = v/R, accelerometer reads only its bias.
        for _ in 0..200 {
            f.predict(dt, Some(bias));
            f.update_wheel(0, v / 0.25, brake(0.0));
        }
        assert!((f.estimate().accel_bias_mps2 - bias).abs() < 0.02);
        // A 3 s stop at −9 m/s² with the wheel at 20 % slip: only the accelerometer counts.
        for _ in 0..300 {
            v -= 9.0 * dt;
            f.predict(dt, Some(-9.0 + bias));
            f.update_wheel(0, 0.8 * v / 0.25, brake(800.0));
        }
        let e = f.estimate();
        assert!((e.speed_mps - v).abs() < 0.06, "{} vs {v}", e.speed_mps);
    }

    #[test]
    fn a_wheel_that_brakes_soon_after_is_not_trusted_before_it() {
        // 2 s of cruising at 30 m/s; then one sample already 0.3 m/s slow (the wheel slips)
        // while the pressure still reads below the threshold, and the brake shows next cycle.
        let run = |trust_delay_s: f64| {
            let mut f = SpeedFusion::new(FusionSettings {
                trust_delay_s,
                ..FusionSettings::default()
            });
            for _ in 0..200 {
                f.predict(0.01, Some(0.0));
                f.update_wheel(0, 30.0 / 0.25, brake(0.0));
            }
            f.predict(0.01, Some(0.0));
            f.update_wheel(0, 29.7 / 0.25, brake(20.0));
            f.predict(0.01, Some(0.0));
            f.update_wheel(0, 29.0 / 0.25, brake(900.0));
            f.estimate().speed_mps
        };
        let at_once = run(0.0);
        let held = run(0.03);
        assert!(at_once < 30.0 - 0.005, "fused at once: {at_once}");
        assert!((held - 30.0).abs() < 1e-3, "held back and dropped: {held}");
    }

    #[test]
    fn held_measurements_are_carried_by_the_accelerometer() {
        // A trusted wheel during a gentle 1 m/s² deceleration: fused 30 ms late, each
        // measurement is shifted by the motion since, so the estimate does not lag.
        let mut f = SpeedFusion::new(FusionSettings::default());
        let mut v = 30.0;
        for _ in 0..300 {
            v -= 0.01;
            f.predict(0.01, Some(-1.0));
            f.update_wheel(0, v / 0.25, brake(0.0));
        }
        assert!(
            (f.estimate().speed_mps - v).abs() < 0.01,
            "{} vs {v}",
            f.estimate().speed_mps
        );
    }

    #[test]
    fn a_braked_wheel_is_a_lower_bound_only() {
        let mut f = SpeedFusion::new(FusionSettings::default());
        f.update_wheel(0, 80.0, brake(500.0));
        let v0 = f.estimate().speed_mps;
        // Slower braked wheel: no pull down.
        f.predict(0.01, Some(0.0));
        f.update_wheel(0, 60.0, brake(500.0));
        assert_eq!(f.estimate().speed_mps, v0);
        // Faster wheel: the estimate rises to it.
        f.update_wheel(0, 100.0, brake(500.0));
        assert!(f.estimate().speed_mps > v0);
    }

    #[test]
    fn joined_mid_stop_a_held_slip_gives_the_speed() {
        // No unbraked sample at all: the first wheel speed already carries 20 % slip, so v̂
        // starts 6 m/s low, and the accelerometer's 0.05 m/s² bias was never learnt.
        let mut f = SpeedFusion::new(FusionSettings::default());
        let (mut v, dt, bias) = (30.0, 0.01, 0.05);
        f.update_wheel(0, 0.8 * v / 0.25, brake(900.0));
        assert!((f.estimate().speed_mps - v).abs() > 5.0);
        for _ in 0..150 {
            v -= 9.0 * dt;
            f.predict(dt, Some(-9.0 + bias));
            f.update_wheel(0, 0.8 * v / 0.25, brake(900.0));
        }
        // The bias tilts the fit: v₀·b/|a| ≈ 0.17 m/s, plus b·t since.
        let e = f.estimate();
        assert!((e.speed_mps - v).abs() < 0.4, "{} vs {v}", e.speed_mps);
        assert!(e.speed_std_mps > 0.1, "claims {} m/s", e.speed_std_mps);
    }

    #[test]
    fn a_slip_still_rising_is_not_held() {
        let line = |t: f64| 0.8 * (30.0 - 9.0 * t);
        // The slip rises from 0 to 20 % in the first 0.3 s, then holds (a stop's onset): R·ω
        // bends away from any line by about a metre per second.
        let rising = |t: f64| (1.0 - 0.2 * (t / 0.3).min(1.0)) * (30.0 - 9.0 * t);
        let noise_var = 0.03f64.powi(2) + (0.01 * 24.0f64).powi(2);
        for (z, holds) in [(&line as &dyn Fn(f64) -> f64, true), (&rising, false)] {
            let mut fit = HeldSlipFit::default();
            for k in 0..100 {
                let t = f64::from(k) * 0.01;
                fit.add(t, -9.0 * t, z(t));
            }
            assert_eq!(fit.holds_slip(noise_var), holds);
        }
    }

    #[test]
    fn an_unbraked_first_sample_is_not_displaced_by_a_fix() {
        // The stop begins with the first sample (no cruise): that sample rolls free, so v̂ is
        // right from the start, and the held-slip fit, tilted by the unlearnt bias, must not
        // replace it.
        let mut f = SpeedFusion::new(FusionSettings::default());
        let (mut v, dt, bias) = (30.0, 0.01, 0.3);
        f.update_wheel(0, v / 0.25, brake(0.0));
        for _ in 0..150 {
            v -= 9.0 * dt;
            f.predict(dt, Some(-9.0 + bias));
            f.update_wheel(0, 0.8 * v / 0.25, brake(900.0));
        }
        // Integrating the bias alone: 0.3 · 1.5 = 0.45 m/s. A fix would add v₀·b/|a| ≈ 1 m/s.
        let e = f.estimate();
        assert!((e.speed_mps - v).abs() < 0.5, "{} vs {v}", e.speed_mps);
    }

    proptest! {
        #[test]
        fn never_non_finite(steps in prop::collection::vec(
            (0.0f64..0.2, prop::option::of(-50.0f64..50.0), 0usize..6, -10.0f64..400.0, -100.0f64..3000.0),
            1..80))
        {
            let mut f = SpeedFusion::new(FusionSettings::default());
            for (dt, a, wheel, omega, torque) in steps {
                f.predict(dt, a);
                f.update_wheel(wheel, omega, brake(torque));
                let e = f.estimate();
                prop_assert!(e.speed_mps.is_finite() && e.speed_std_mps.is_finite() && e.accel_bias_mps2.is_finite());
                prop_assert!(e.speed_mps >= 0.0);
            }
        }
    }
}
