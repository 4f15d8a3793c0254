//! The primary vehicle-speed estimator: the accelerometer integrated with an online bias
//! estimate, anchored by the wheels whenever they can be trusted, and honest about how well it
//! knows the speed.
//!
//! The paper's observers (and the EKF) infer speed from the brake torque and a friction model.
//! Measured on the simulator, both are dominated by what they cannot know: a 5 N·m torque
//! bias drifts them by 0.07 m/s per second of braking, a 5 % torque gain error by more than a
//! metre per second, and a wrong road by 5–20 times their nominal error. This estimator uses
//! neither torque magnitudes nor a friction model.
//!
//! - [`filter`]: a Kalman filter on `x = [v, b, k]`, body speed, accelerometer bias and
//!   scale error, `v' = (a_m − b)(1 − k)`, b a slow random walk (it also absorbs road grade),
//!   k constant (`accel_scale_std` its prior: scale error, pitch under braking). A scale
//!   error moves v̂ by k·Δv over a stop, so σ grows with the speed lost since an anchor.
//! - [`reading`]: what a wheel's reading means. An unbraked wheel that has settled (its gap to
//!   v̂ no longer moving) rolls free: `R·ω` measures v (held back `trust_delay_s`, then fused
//!   through the NIS gate). A braked wheel, or one whose brake is unknown, has slip ≥ 0: it
//!   bounds v from below, and only a clearly violated bound moves the filter.
//! - [`held_slip`]: a braked wheel whose slip an ABS holds still also tells the speed, from a
//!   least-squares line of R·ω on the accelerometer's integral, with a variance that includes
//!   the slope's uncertainty. It summarises all its samples, so it is fused with the filter's
//!   prior at every output (gated), never stacked into the state.
//! - [`drive`]: a change in the drive force (from the accelerometer, while no brake is on)
//!   steps a driven wheel's slip, and every sample after shares the step: the bias takes a
//!   smaller share of every wheel's innovation (which are driven is not configured), so that
//!   the step is not learnt as a bias.
//! - Without an accelerometer the filter follows the fastest wheel's trend (the ABS reference
//!   speed) and its variance grows like a persistent deceleration error, so it soon says it
//!   does not know. Every wheel near 0 rad/s for `standstill_s`, with no deceleration, is a
//!   standstill: v = 0.
//! - The rolling radius's error is systematic: it does not average out over samples, so it is
//!   added to the reported σ apart from the filter.
//! - [`plausibility`]: the sensors checked against each other, never against v̂ (which the
//!   accelerometer drives): a wheel against the other wheels, the accelerometer against the
//!   wheels. A sensor that disagrees is left out ([`SpeedFusion::faults`]); a reversed
//!   accelerometer is used turned round.
//!
//! [`FusionEstimate::valid`] is the speed's σ within `valid_max_stddev_mps` and no trusted
//! wheel rejected by the gate in the last `inconsistency_hold_s`: a slip controller may trust
//! v̂ then, and must not otherwise.

mod drive;
mod filter;
mod held_slip;
mod noise;
mod plausibility;
mod reading;
mod settings;
mod trend;

pub use plausibility::{
    AccelFault, PlausibilitySettings, PlausibilitySettingsError, ScaleEstimate, SensorFaults,
    WheelFault,
};
pub use settings::{FusionSettings, FusionSettingsError};

use drive::DriveChange;
use filter::{Filter, Gate};
use held_slip::HeldSlipFix;
use noise::NoiseTrack;
use plausibility::Plausibility;
use reading::{Context, Reading, WheelReader};
use trend::ExpSlope;

use super::finite_dt;

/// Trusted measurements a wheel can hold back at once.
const PENDING: usize = 8;

/// Variance of v at a standstill, m²/s²: the wheels say exactly 0.
const STANDSTILL_VAR: f64 = 1e-4;

/// How far, in its noise's σ, a braked wheel must be above v̂ before it lifts it: applying
/// every noisy sample above v̂ would ratchet the estimate up by the noise.
const BOUND_SIGMAS: f64 = 3.0;

/// How long a wheel's reading or fix counts as current, s.
const FRESH_S: f64 = 0.1;

/// What the fusion knows of one wheel's brake.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Brake {
    /// Not braked: the wheel may roll freely.
    Released,
    /// Braked: the wheel may slip, so it only bounds the speed from below.
    Applied,
    /// Not known (pressure not yet seen, or timed out; or, for a wheel back from a gap, not
    /// heard since the gap): treated as applied, since taking an unknown brake for released
    /// would trust a wheel that may slip.
    Unknown,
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
    /// Whether the speed may be trusted: initialised, σ within `valid_max_stddev_mps`, and no
    /// trusted wheel rejected by the gate lately.
    pub valid: bool,
}

/// The wheels' trend, for a filter without an accelerometer: the slope of the fastest wheel's
/// speed, one point per time step. A step's point enters the slope when the next step begins.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Trend {
    slope: ExpSlope,
    /// The step not yet in `slope`: its time and the fastest reading.
    current: Option<(f64, f64)>,
    /// Time of the last point in `slope`.
    last_s: Option<f64>,
}

impl Trend {
    const TAU_S: f64 = 0.2;

    /// The fastest reading of a new time step.
    fn add(&mut self, time_s: f64, speed_mps: f64) {
        if let Some((t, fastest)) = self.current.replace((time_s, speed_mps)) {
            let dt = self.last_s.map_or(0.0, |last| t - last);
            self.slope.add(dt, Self::TAU_S, fastest);
            self.last_s = Some(t);
        }
    }

    fn slope(&self) -> f64 {
        self.slope.slope().unwrap_or(0.0)
    }
}

/// What a prediction moves of the state [`SpeedFusion::estimate`] reads: the estimate taken
/// now, or carried ahead by [`SpeedFusion::estimate_ahead`].
#[derive(Debug, Clone, Copy)]
struct Ahead {
    filter: Filter,
    /// The accelerometer's noise as learnt up to this time (a prediction learns it too).
    accel_noise_std_mps2: f64,
    time_s: f64,
    integral_mps: f64,
    has_accel: bool,
    last_inconsistent_s: Option<f64>,
}

/// `previous` moved towards `value` by an exponential average of memory `tau_s` over `dt`.
fn smoothed(previous: f64, value: f64, dt: f64, tau_s: f64) -> f64 {
    previous + (value - previous) * (1.0 - (-dt / tau_s).exp())
}

/// `value`'s part beyond ±`band` (0 within it).
fn beyond(value: f64, band: f64) -> f64 {
    value - value.clamp(-band, band)
}

/// A queued wheel measurement older than the trust delay by more than this many sensor
/// periods was queued before a gap, and is not fused.
const STALE_PERIODS: f64 = 2.0;

/// The vehicle-level fusion filter for up to four wheels.
#[derive(Debug, Clone)]
pub struct SpeedFusion {
    settings: FusionSettings,
    filter: Filter,
    initialised: bool,
    time_s: f64,
    /// `∫(a − b̂)(1 − k̂) dt` since the start: v̂'s motion from the accelerometer alone.
    integral_mps: f64,
    /// |(a − b̂)(1 − k̂)| of the latest accelerometer sample; 0 without one.
    accel_abs_mps2: f64,
    /// (a − b̂)(1 − k̂) smoothed over `scale_input_tau_s`: what the scale error multiplies.
    scale_input_mps2: f64,
    /// Whether the latest prediction had an accelerometer sample.
    has_accel: bool,
    /// The last accelerometer sample and when it came, held through short gaps.
    last_accel: Option<(f64, f64)>,
    /// Variance of the rolling radius's systematic error at the last anchor, m²/s².
    systematic_var: f64,
    /// The free wheels' spread as of the latest reading (see `free_spread_var`).
    spread_var: f64,
    /// How much of v's variance is the braked start's wide prior beyond an onset's, m²/s²;
    /// 0 once a free wheel anchored v̂.
    start_excess_var: f64,
    /// Time the filter has run on the wheels alone since a free wheel anchored it, s.
    unanchored_s: f64,
    /// When a trusted wheel was last rejected by the gate.
    last_inconsistent_s: Option<f64>,
    /// Some wheel's brake has been known (so an unknown one now means its brake input went
    /// silent, not that the filter has just started). Kept through [`Self::reset`].
    brake_was_known: bool,
    /// Each wheel's brake has been applied since the start (so it may be spinning up after
    /// a release). Kept through [`Self::reset`].
    braked_seen: [bool; 4],
    standstill_for_s: f64,
    /// The standstill has anchored v̂ = 0 and no wheel has turned since.
    at_rest: bool,
    /// The accelerometer's reading when the rest began (or when it first read during it).
    rest_accel_mps2: Option<f64>,
    /// An acceleration sample at its sensor's full scale: |a| at least this, and when
    /// (see [`Self::accel_at_full_scale`]).
    clipped_accel_abs: Option<(f64, f64)>,
    /// The fastest current wheel, and the time step it was found at.
    fastest: Option<(f64, f64)>,
    /// When the standstill was last checked.
    standstill_checked_s: f64,
    trend: Trend,
    wheels: [WheelReader; 4],
    /// The sensors' cross-checks: which are left out.
    plausibility: Plausibility,
    /// The accelerometer's latest value and since when it has repeated it exactly.
    accel_repeat: Option<(f64, f64)>,
    /// Each wheel's unbroken run of lifts of v̂ as a lower bound.
    lift_runs: [LiftRun; 4],
    /// How far each wheel's lower bounds have lifted v̂ since another wheel (or a standstill)
    /// last anchored it, runs broken or not, m/s: if the wheel is then found faulty, v̂ may be
    /// that much too high. An unbroken run is not enough: a stuck wheel on an ABS-modulated
    /// brake is a bound, then free, then a bound again, and its lifts before the break were
    /// forgotten (mc-1-0021 of `report faults`: 0.28 m/s of lifts undone by nothing at its
    /// isolation, then 1.48 m/s off, flagged valid). Nothing else takes them out of v̂ but an
    /// anchor by another sensor.
    lifted_since_anchor_mps: [f64; 4],
    /// How far each wheel's lifts moved the scale error's state since another sensor last
    /// anchored v̂: undone at its isolation. A stuck wheel holding v̂ up through a stop reads as
    /// an accelerometer that over-reads, and left in, that scale carried v̂ 1.5 m/s low after
    /// it (the built-in `four-wheel` with `report faults --fault wheel-stuck`).
    scale_lifted_since_anchor: [f64; 4],
    /// Each wheel's speed noise (rad/s) and the accelerometer's, learnt while they roll free;
    /// `settings` carries the largest, never below what was configured.
    wheel_noise: [NoiseTrack; 4],
    accel_noise: NoiseTrack,
    /// How much the drive force has just changed: the slip step a driven wheel may share.
    drive: DriveChange,
    /// A wheel was fused (anchored v̂) since the last accelerometer sample.
    wheel_fused: bool,
    /// When a wheel was last read braked.
    last_applied_s: Option<f64>,
}

/// An unbroken run of one wheel's lifts of v̂: their sum, and v̂'s σ before the first.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct LiftRun {
    mps: f64,
    start_std_mps: f64,
}

impl LiftRun {
    /// The run after a bound that lifted v̂ by `step` (`None`: did not lift, the run ends),
    /// v̂'s σ being `std_mps` before it.
    fn after(self, step: Option<f64>, std_mps: f64) -> Self {
        match step {
            None => Self::default(),
            Some(step) if self.mps > 0.0 => Self {
                mps: self.mps + step,
                ..self
            },
            Some(step) => Self {
                mps: step,
                start_std_mps: std_mps,
            },
        }
    }
}

impl SpeedFusion {
    /// A filter waiting for its first wheel measurement. The settings should have passed
    /// [`FusionSettings::validate`].
    pub fn new(settings: FusionSettings) -> Self {
        Self {
            settings,
            filter: Filter::new(
                0.0,
                1.0,
                settings.initial_bias_std_mps2.powi(2),
                settings.accel_scale_std.powi(2),
            ),
            initialised: false,
            time_s: 0.0,
            integral_mps: 0.0,
            accel_abs_mps2: 0.0,
            scale_input_mps2: 0.0,
            has_accel: false,
            last_accel: None,
            systematic_var: 0.0,
            spread_var: 0.0,
            start_excess_var: 0.0,
            unanchored_s: 0.0,
            last_inconsistent_s: None,
            brake_was_known: false,
            braked_seen: [false; 4],
            standstill_for_s: 0.0,
            at_rest: false,
            rest_accel_mps2: None,
            clipped_accel_abs: None,
            fastest: None,
            standstill_checked_s: 0.0,
            trend: Trend::default(),
            wheels: [WheelReader::default(); 4],
            plausibility: Plausibility::new(settings.plausibility),
            wheel_noise: [NoiseTrack::new(settings.wheel_speed_std_radps); 4],
            accel_noise: NoiseTrack::new(settings.accel_noise_std_mps2),
            drive: DriveChange::default(),
            wheel_fused: false,
            last_applied_s: None,
            accel_repeat: None,
            lift_runs: [LiftRun::default(); 4],
            lifted_since_anchor_mps: [0.0; 4],
            scale_lifted_since_anchor: [0.0; 4],
        }
    }

    /// The settings it runs with.
    pub fn settings(&self) -> &FusionSettings {
        &self.settings
    }

    /// Some wheel's brake is heard applied now, before this cycle's wheels are read: a wheel
    /// back from a gap is then not taken as free at once (see [`SpeedFusion::update_wheel`]),
    /// whichever wheel is read first.
    pub fn brake_applied(&mut self) {
        self.last_applied_s = Some(self.time_s);
    }

    /// Forgets wheel `index`'s history (its speed timed out): on resume it settles again
    /// before it is trusted.
    pub fn forget_wheel(&mut self, index: usize) {
        if let Some(w) = self.wheels.get_mut(index) {
            *w = WheelReader::default();
        }
        // Its lifts are no longer a run; what they put into v̂ stays counted.
        if let Some(run) = self.lift_runs.get_mut(index) {
            *run = LiftRun::default();
        }
    }

    /// Wheel `index` is back after a gap in its readings (its speed timed out). If it rolled
    /// free and settled before the gap, it is trusted again as soon as its first reading
    /// after the gap comes with a known released brake, an accelerometer carrying v̂: the
    /// caller must pass [`Brake::Unknown`] until its brake input has been heard after the
    /// gap, since a held value cannot show a brake applied inside it (and should call
    /// [`Self::forget_wheel`] instead if the brake input itself had died before the gap).
    /// One reading is then fused at once: its last one before the brake frame that said
    /// released (carried to now by the integral), or, if none came between, this one widened
    /// by the slip a brake onset could carry; either with the drive force's slip (on the
    /// acceleration after the gap, or the held one widened by the hold's error while the filter
    /// runs on it). Otherwise it settles afresh.
    ///
    /// A wheel still settling when the gap began goes on settling after it, the gap counted
    /// as unbraked, only where its brake is known from a pedal switch alone
    /// (`pedal_switch`): an ABS's pressure dips as low as a released brake's between its
    /// pulses, and counting the gap took an ABS-braked wheel for a free one (0.9 m/s off
    /// while valid on mc-1-0149 of `report montecarlo --realism`); the pedal stays down.
    ///
    /// Waiting out a full settling time instead left the speed invalid three quarters of
    /// the time on a logger that drops bursts four times a second.
    pub fn resume_wheel(&mut self, index: usize, pedal_switch: bool) {
        let settings = self.settings;
        if let Some(w) = self.wheels.get_mut(index) {
            w.resume(&settings, pedal_switch);
        }
    }

    /// Whether every wheel that has been read rolled free at its last reading (or before the
    /// gap it is back from): a silence is then bridged with the held acceleration, and the
    /// wheels re-anchor v̂ as soon as their brake is heard released after it.
    pub fn wheels_free(&self) -> bool {
        self.wheels
            .iter()
            .filter(|w| w.last_time_s.is_some())
            .all(WheelReader::was_free)
    }

    /// Forgets the speed (for example after every input went stale). What the cross-checks
    /// learnt of the sensors (faults, calibration) is kept: the sensors are the same.
    pub fn reset(&mut self) {
        let (plausibility, brake_was_known) = (self.plausibility, self.brake_was_known);
        let (wheel_noise, accel_noise) = (self.wheel_noise, self.accel_noise);
        let braked_seen = self.braked_seen;
        // The sensor is the same: what was learnt of its scale is kept.
        let before = self.filter;
        *self = Self::new(self.settings);
        self.filter.keep_scale_of(&before);
        self.plausibility = plausibility;
        self.brake_was_known = brake_was_known;
        self.braked_seen = braked_seen;
        // What was learnt is kept; the samples before are not differenced with those after
        // (the clock starts again from 0).
        self.wheel_noise = wheel_noise;
        self.accel_noise = accel_noise;
        for track in &mut self.wheel_noise {
            track.break_run();
        }
        self.accel_noise.break_run();
    }

    /// The sensors left out now.
    pub fn faults(&self) -> SensorFaults {
        self.plausibility.faults()
    }

    /// How many times a sensor has been isolated since the start.
    pub fn isolations(&self) -> u32 {
        self.plausibility.isolations()
    }

    /// The accelerometer's scale and offset as estimated from the free-rolling wheels, once a
    /// drive has shown them.
    pub fn accel_scale(&self) -> Option<ScaleEstimate> {
        self.plausibility.accel_scale()
    }

    /// Each wheel's learnt rolling radius relative to the configured one.
    pub fn radius_scales(&self) -> [f64; 4] {
        self.plausibility.radius_scales()
    }

    /// The current estimate: the filter, fused with the best current held-slip fix.
    ///
    /// A filter started on a braked wheel knows v only from below, and its prior spans every
    /// slip that reading may carry. Most often, though, such a start is a brake onset, where
    /// the first reading carries almost no slip yet (`onset_slip_std`). While the fix agrees
    /// with that narrower prior (NIS within the gate), the speed is the fusion under it, which
    /// keeps the fix's scatter out; the variance is still the wide prior's, plus the distance
    /// between the two answers, so the claim covers either being the truth.
    pub fn estimate(&self) -> FusionEstimate {
        self.estimate_from(&Ahead {
            filter: self.filter,
            accel_noise_std_mps2: self.settings.accel_noise_std_mps2,
            time_s: self.time_s,
            integral_mps: self.integral_mps,
            has_accel: self.has_accel,
            last_inconsistent_s: self.last_inconsistent_s,
        })
    }

    /// [`SpeedFusion::estimate`] with the part of the state a prediction moves taken from
    /// `at` (the rest from `self`).
    fn estimate_from(&self, at: &Ahead) -> FusionEstimate {
        let s = &self.settings;
        let filter = &at.filter;
        let (prior, prior_var) = (filter.speed(), filter.speed_var());
        let mut fixed = false;
        let (best, dispute) = self.best_fix(at).unzip();
        let dispute = dispute.unwrap_or(0.0);
        let judged = best.map(|fix| (fix, filter.judge_fix(fix.speed_mps, fix.variance_mps2)));
        let (speed, var) = match judged {
            Some((fix, judged)) if judged.nis <= s.nis_gate => {
                fixed = true;
                // A fix beyond `fix_doubt_nis` of the filter is fused, but the distance past
                // that is doubt the fused variance carries: one of the two is off by more
                // than it claims. A fix 2 m/s below the truth at NIS 13 pulled v̂ 0.36 m/s
                // down and narrowed σ to 0.17 (mc-22-0092 of `--realism`, 0.60 m/s off while
                // valid).
                let distance2 = (fix.speed_mps - prior).powi(2);
                let doubt = if judged.nis > s.fix_doubt_nis {
                    distance2 * (1.0 - s.fix_doubt_nis / judged.nis)
                } else {
                    0.0
                };
                let (wide, wide_var) = (judged.speed_mps, judged.speed_var + doubt + dispute);
                let onset_var = (prior_var - self.start_excess_var).max(1e-6);
                let onset_nis = distance2 / (onset_var + judged.fix_var);
                if self.start_excess_var > 0.0 && onset_nis <= s.onset_gate {
                    let k = onset_var / (onset_var + judged.fix_var);
                    let onset = prior + k * (fix.speed_mps - prior);
                    (onset, wide_var + (onset - wide).powi(2))
                } else {
                    (wide, wide_var)
                }
            }
            // The fix and the filter disagree by more than either claims: one of them is
            // wrong, and which cannot be told here. An accelerometer that under-reads by ε
            // carries the integral ε·v₀ above the truth and the fix ε·v below it (the fit's
            // slope absorbs the scale): on a 30 m/s stop at ε = 3 %, 0.9 m/s apart at the
            // end, where each claimed 0.15. The speed stays the filter's, and its variance
            // covers the distance, so the claim holds whichever is right.
            Some((fix, _)) => (prior, prior_var + (fix.speed_mps - prior).powi(2) + dispute),
            None => (prior, prior_var),
        };
        // A held-slip fix narrows σ without the filter's check of the wheels' lower bound: a
        // wheel's current reading above the fused speed by more than its noise says the fix
        // is wrong (a slip fitted on an accelerometer biased by a grade it never learnt: 0.5
        // m/s below a braked wheel at 3 m/s, σ 0.25, on mc-1-0031 of `--realism`). The speed
        // is lifted to the wheel, widened by the lift, and not to be trusted.
        let (speed, var, below_wheel) = match self.wheel_floor(at) {
            Some(floor) if fixed && speed < floor => (floor, var + (floor - speed).powi(2), true),
            _ => (speed, var, false),
        };
        let speed_std_mps = (var + self.systematic_var).sqrt();
        let consistent = !below_wheel
            && at
                .last_inconsistent_s
                .is_none_or(|t| at.time_s - t >= s.inconsistency_hold_s);
        let finite = speed.is_finite() && var.is_finite();
        FusionEstimate {
            speed_mps: if speed.is_finite() {
                speed.max(0.0)
            } else {
                speed
            },
            speed_std_mps,
            accel_bias_mps2: filter.bias(),
            initialised: self.initialised,
            valid: self.initialised
                && consistent
                && finite
                && speed_std_mps.is_finite()
                && speed_std_mps <= s.valid_max_stddev_mps,
        }
    }

    /// The highest current wheel reading carried to `at` by the accelerometer's integral, less
    /// `BOUND_SIGMAS` of its noise, its rolling slip and the integral's noise over its age: what
    /// v is above, whatever the brakes do (a braked wheel's slip is ≥ 0). A wheel radius that
    /// is off, or a driven wheel's traction slip, can put a wheel above it; the floor can only
    /// make the speed invalid, never valid.
    fn wheel_floor(&self, at: &Ahead) -> Option<f64> {
        if !at.has_accel {
            return None;
        }
        let s = &self.settings;
        let noise_var = s.wheel_noise_var_mps2();
        self.wheels
            .iter()
            .filter_map(|w| {
                let t = w.last_time_s.filter(|t| at.time_s - t <= FRESH_S)?;
                let age_s = (at.time_s - t).max(0.0);
                let carried = w.last_speed_mps? + at.integral_mps - w.last_integral_mps;
                // A free wheel reads v within its rolling slip (radii learnt by the
                // cross-checks), a braked one below it.
                let var = noise_var
                    + (s.free_rolling_slip_std * carried).powi(2)
                    + at.accel_noise_std_mps2.powi(2) * s.accel_sample_period_s * age_s;
                Some(carried - BOUND_SIGMAS * var.sqrt())
            })
            .reduce(f64::max)
    }

    /// The tightest fresh held-slip fix among the wheels, carried to `at`'s time and
    /// integral, and the variance by which another wheel's disputes it
    /// ([`HeldSlipFix::tightest`]).
    fn best_fix(&self, at: &Ahead) -> Option<(HeldSlipFix, f64)> {
        if !at.has_accel {
            return None;
        }
        let fixes = self.wheels.each_ref().map(|w| {
            w.fix
                .filter(|_| w.fix_time_s.is_some_and(|t| at.time_s - t <= FRESH_S))
                .map(|(fix, integral)| HeldSlipFix {
                    speed_mps: fix.speed_mps + (at.integral_mps - integral),
                    ..fix
                })
        });
        HeldSlipFix::tightest(&fixes, self.settings.fix_dispute_gate)
    }

    /// The estimate `dt_s` ahead with acceleration `long_accel_mps2`, as
    /// `{ let mut f = self.clone(); f.predict(dt_s, a); f.estimate() }` would give it, without
    /// moving the filter: for an output sent between two accelerometer samples.
    ///
    /// It neither copies the whole fusion (wheel readers, fits, cross-checks: several KB) nor
    /// learns anything: only the few values `estimate` reads are carried ahead, by the same
    /// arithmetic as [`SpeedFusion::predict`]. In particular the sensor cross-checks do not
    /// observe the sample again (the copy's `predict` would have counted a repeat of a sample
    /// they have already seen): their verdicts are taken as they stand. What `predict` does
    /// beyond that (fits restarted, repeat and anchor bookkeeping) cannot change the estimate:
    /// a restarted fit matters only without an accelerometer, when no fix is used anyway.
    pub fn estimate_ahead(&self, dt_s: f64, long_accel_mps2: Option<f64>) -> FusionEstimate {
        let s = &self.settings;
        let raw_dt = finite_dt(dt_s);
        let dt = raw_dt.min(s.accel_hold_s);
        let mut at = Ahead {
            filter: self.filter,
            accel_noise_std_mps2: s.accel_noise_std_mps2,
            time_s: self.time_s + dt,
            integral_mps: self.integral_mps,
            has_accel: self.has_accel,
            last_inconsistent_s: self.last_inconsistent_s,
        };
        if !self.initialised || dt == 0.0 {
            return self.estimate_from(&at);
        }
        if raw_dt > dt {
            at.filter.widen_speed((s.max_decel_mps2 * raw_dt).powi(2));
            at.last_inconsistent_s = Some(at.time_s);
        }
        let mut last_accel = self.last_accel;
        let mut accel =
            long_accel_mps2.filter(|a| a.is_finite() && a.abs() <= s.max_plausible_accel_mps2);
        if let Some(a) = accel {
            let p = &self.plausibility;
            if p.accel_suspected() {
                at.last_inconsistent_s = Some(at.time_s);
            }
            let since = match self.accel_repeat {
                Some((last, since)) if last.to_bits() == a.to_bits() => since,
                _ => at.time_s,
            };
            let age = at.time_s - since;
            if age >= s.accel_repeat_after_s && p.accel_repeat_contradicted() {
                at.filter
                    .widen_speed(s.accel_repeat_std_mps2.powi(2) * (2.0 * age * dt + dt * dt));
            }
            if p.accel_isolated() {
                accel = None;
                last_accel = None;
            } else if p.accel_reversed() {
                accel = Some(-a);
            }
        }
        at.has_accel = accel.is_some();
        match accel {
            Some(a) => {
                // As `predict` learns the accelerometer's noise from this sample.
                let mut noise = self.accel_noise;
                self.learn_accel_noise(&mut noise, at.time_s, a);
                at.accel_noise_std_mps2 = noise.std();
                let missed_s = dt - s.accel_sample_period_s;
                if missed_s > 0.5 * s.accel_sample_period_s {
                    at.filter
                        .widen_speed((s.accel_hold_std_mps2 * missed_s).powi(2));
                }
                let corrected = at.filter.corrected(a);
                at.integral_mps += corrected * dt;
                let q_v = s.accel_noise_std_mps2.powi(2) * s.accel_sample_period_s * dt;
                let q_b = s.bias_walk_mps2_per_sqrt_s.powi(2) * dt;
                let input = smoothed(self.scale_input_mps2, corrected, dt, s.scale_input_tau_s);
                let input = beyond(input, s.scale_input_deadband_mps2);
                at.filter.predict(dt, a, input, true, (q_v, q_b));
            }
            None => match last_accel.filter(|(_, t)| at.time_s - t <= s.accel_hold_s) {
                Some((a, t)) => {
                    let age = at.time_s - t;
                    let q_v = s.accel_hold_std_mps2.powi(2) * (2.0 * age * dt + dt * dt);
                    at.integral_mps += at.filter.corrected(a) * dt;
                    let input = beyond(self.scale_input_mps2, s.scale_input_deadband_mps2);
                    at.filter.predict(dt, a, input, true, (q_v, 0.0));
                }
                None => {
                    let unanchored_s = self.unanchored_s + dt;
                    let q_v = s.wheel_decel_std_mps2.powi(2) * (2.0 * unanchored_s * dt + dt * dt);
                    let slope = self
                        .trend
                        .slope()
                        .clamp(-s.max_decel_mps2, s.max_trend_accel_mps2);
                    at.filter.predict(dt, slope, 0.0, false, (q_v, 0.0));
                }
            },
        }
        self.estimate_from(&at)
    }

    /// Feeds the accelerometer sample `a` at `time_s` to `noise`: learnt only while every
    /// wheel rolls free (an ABS modulates the deceleration itself).
    fn learn_accel_noise(&self, noise: &mut NoiseTrack, time_s: f64, a: f64) {
        if self
            .wheels
            .iter()
            .all(|w| w.last_time_s.is_none() || w.is_released())
        {
            noise.observe(time_s, a);
        } else {
            noise.break_run();
        }
    }

    /// The next acceleration sample is at its sensor's full scale, `reading_mps2`: the true
    /// acceleration is at least that large, so it is not integrated (the following
    /// [`Self::predict`] gets `None` and holds the last value below full scale), but its
    /// size still tells that the car is not at rest, and the slip a free wheel may carry.
    pub fn accel_at_full_scale(&mut self, reading_mps2: f64) {
        self.clipped_accel_abs =
            Some((reading_mps2.abs(), self.time_s)).filter(|(a, _)| a.is_finite());
    }

    /// Propagates by `dt_s` with a measured acceleration (None: no accelerometer).
    pub fn predict(&mut self, dt_s: f64, long_accel_mps2: Option<f64>) {
        let raw_dt = finite_dt(dt_s);
        // The longest step bridged as one prediction is the accelerometer hold.
        let dt = raw_dt.min(self.settings.accel_hold_s);
        self.time_s += dt;
        if !self.initialised || dt == 0.0 {
            return;
        }
        let s = self.settings;
        if raw_dt > dt {
            // A silence longer than the filter may bridge: whatever happened in it is unknown,
            // up to the hardest deceleration a tyre allows.
            self.filter.widen_speed((s.max_decel_mps2 * raw_dt).powi(2));
            self.last_inconsistent_s = Some(self.time_s);
        }
        let mut accel =
            long_accel_mps2.filter(|a| a.is_finite() && a.abs() <= s.max_plausible_accel_mps2);
        if let Some(a) = accel {
            let bias = self.filter.bias();
            if let Some(suspect_mps) = self.plausibility.observe_accel(self.time_s, dt, a, bias) {
                // It carried v̂ while it was suspected: v̂ may be wrong by that much, and what
                // was fitted or learnt on its integral (held slips, its bias) is not known.
                self.filter.widen_speed(suspect_mps * suspect_mps);
                self.filter.widen_bias(s.initial_bias_std_mps2.powi(2));
                self.filter.reset_scale(s.accel_scale_std.powi(2));
                self.scale_input_mps2 = 0.0;
                self.last_inconsistent_s = Some(self.time_s);
                self.last_accel = None;
                self.drive.restart();
                for wheel in &mut self.wheels {
                    wheel.restart_fit();
                }
            }
            if self.plausibility.accel_suspected() {
                self.last_inconsistent_s = Some(self.time_s);
            }
            // A value repeated exactly while the wheels' trend disagrees with it is no
            // evidence the sensor still follows the body: past a few samples its error grows
            // as through a gap, until it changes again (or the wheels bear it out).
            let since = match self.accel_repeat {
                Some((last, since)) if last.to_bits() == a.to_bits() => since,
                _ => self.time_s,
            };
            self.accel_repeat = Some((a, since));
            let age = self.time_s - since;
            if age >= s.accel_repeat_after_s && self.plausibility.accel_repeat_contradicted() {
                self.filter
                    .widen_speed(s.accel_repeat_std_mps2.powi(2) * (2.0 * age * dt + dt * dt));
            }
            if self.plausibility.accel_isolated() {
                accel = None;
                // Its last value is not to be held either.
                self.last_accel = None;
                self.scale_input_mps2 = 0.0;
            } else if self.plausibility.accel_reversed() {
                accel = Some(-a);
            }
        }
        self.has_accel = accel.is_some();
        match accel {
            Some(a) => {
                self.clipped_accel_abs = None;
                let mut noise = self.accel_noise;
                self.learn_accel_noise(&mut noise, self.time_s, a);
                self.accel_noise = noise;
                self.settings.accel_noise_std_mps2 = noise.std();
                self.last_accel = Some((a, self.time_s));
                // A brake's force (and its release) is no drive change.
                if self
                    .last_applied_s
                    .is_some_and(|t| self.time_s - t < s.release_settle_s)
                {
                    self.drive.restart();
                } else {
                    self.drive
                        .observe(dt, a, s.drive_change_tau_s, self.wheel_fused);
                }
                self.wheel_fused = false;
                // A sample that ends a gap (samples missed, or the bus silent) stands for the
                // whole gap, over which the deceleration may have changed.
                let missed_s = dt - s.accel_sample_period_s;
                if missed_s > 0.5 * s.accel_sample_period_s {
                    self.filter
                        .widen_speed((s.accel_hold_std_mps2 * missed_s).powi(2));
                }
                let corrected = self.filter.corrected(a);
                self.integral_mps += corrected * dt;
                // Accelerometer noise integrated over dt: a white sequence of variance σ² at
                // the sample period T has intensity σ²·T.
                let q_v = s.accel_noise_std_mps2.powi(2) * s.accel_sample_period_s * dt;
                let q_b = s.bias_walk_mps2_per_sqrt_s.powi(2) * dt;
                // A scale error (or the body's pitch) is the filter's third state: it moves
                // v̂ by k·Δv, and σ with it.
                self.scale_input_mps2 =
                    smoothed(self.scale_input_mps2, corrected, dt, s.scale_input_tau_s);
                let input = beyond(self.scale_input_mps2, s.scale_input_deadband_mps2);
                self.filter.predict(dt, a, input, true, (q_v, q_b));
                self.accel_abs_mps2 = corrected.abs();
            }
            None => {
                // The fits' integral has lost its accelerometer: they start again after it,
                // and so does the drive change (its averages would read across the gap).
                for wheel in &mut self.wheels {
                    wheel.restart_fit();
                }
                self.drive.restart();
                // A clipped sample still bounds |a| from below: locked wheels in a hard
                // stop on a saturated sensor are not a standstill.
                self.accel_abs_mps2 = self
                    .clipped_accel_abs
                    .filter(|(_, t)| self.time_s - t <= s.accel_hold_s)
                    .map_or(0.0, |(a, _)| a);
                let held = self
                    .last_accel
                    .filter(|(_, t)| self.time_s - t <= s.accel_hold_s);
                match held {
                    Some((a, t)) => {
                        // A short gap (a lossy bus or logger): the deceleration is held, and
                        // its error grows like σ_hold·age.
                        let age = self.time_s - t;
                        let q_v = s.accel_hold_std_mps2.powi(2) * (2.0 * age * dt + dt * dt);
                        self.integral_mps += self.filter.corrected(a) * dt;
                        let input = beyond(self.scale_input_mps2, s.scale_input_deadband_mps2);
                        self.filter.predict(dt, a, input, true, (q_v, 0.0));
                    }
                    None => {
                        // The wheels' trend, with an error that persists: σ_v grows like σ·t.
                        self.unanchored_s += dt;
                        let q_v = s.wheel_decel_std_mps2.powi(2)
                            * (2.0 * self.unanchored_s * dt + dt * dt);
                        // The ABS reference speed: the fastest wheel's trend, its fall
                        // limited to what a tyre can do.
                        // A wheel spinning back up after the ABS must not lift it either.
                        let slope = self
                            .trend
                            .slope()
                            .clamp(-s.max_decel_mps2, s.max_trend_accel_mps2);
                        self.filter.predict(dt, slope, 0.0, false, (q_v, 0.0));
                    }
                }
            }
        }
    }

    /// Fuses wheel `index`'s speed, given what is known of its brake.
    pub fn update_wheel(&mut self, index: usize, wheel_speed_radps: f64, brake: Brake) {
        if !wheel_speed_radps.is_finite() {
            return;
        }
        match brake {
            // A brake that was known and no longer is (its input went silent past what the
            // caller bridges): whether the wheels rolled free or slipped meanwhile is not known,
            // and a slip fitted on them may outlive the silence (0.54 m/s off while valid on a
            // lossy log). Not to be trusted until `inconsistency_hold_s` after it is known again.
            // A free wheel back from a gap waits for its brake to be heard again: that its brake
            // is not known yet is expected there, and it is not trusted meanwhile. So does one
            // never braked since the start, whose trend had not yet formed (the first second
            // of a drive: each gap there cost 0.5 s of validity on the RAV4 drive with a lossy
            // logger). A wheel braked (or spinning up) before the gap keeps the rule: a slip
            // fitted after the gap on a short span made v̂ look certain 0.9 m/s off on a Monte
            // Carlo ABS stop with logger gaps (mc-1-0149 of `--realism`).
            Brake::Unknown
                if self.brake_was_known
                    && !self.wheels.get(index).is_some_and(|w| {
                        w.is_resuming_released(self.braked_seen.get(index) != Some(&true))
                    }) =>
            {
                self.last_inconsistent_s = Some(self.time_s);
            }
            Brake::Unknown => {}
            Brake::Released => self.brake_was_known = true,
            Brake::Applied => {
                self.brake_was_known = true;
                self.last_applied_s = Some(self.time_s);
                if let Some(seen) = self.braked_seen.get_mut(index) {
                    *seen = true;
                }
            }
        }

        // No copy of the settings here: this runs four times a cycle.
        let raw_mps = (wheel_speed_radps * self.settings.wheel_radius_m).max(0.0);
        let verdict = self.plausibility.observe_wheel(
            index,
            self.time_s,
            raw_mps,
            brake == Brake::Released,
            self.has_accel.then_some(self.integral_mps),
        );
        // Learnt on a wheel whose brake is released and that is not left out: a braked wheel's
        // speed moves with the brake, not only its noise, and a faulty wheel's is not the
        // others'. A wheel spinning up after a release or a gap is kept: what its speed adds
        // can only widen the variances, while a noise learnt too low locks the filter out (a
        // realism Monte Carlo stop on ice, mc-1-0244: v̂ stayed near 41 m/s through an 80 s
        // stop, RMSE 19.6 m/s, when spin-up was left out too; 1.0 with it).
        let learns = brake == Brake::Released && !verdict.isolated;
        if let Some(track) = self.wheel_noise.get_mut(index) {
            if verdict.newly_isolated {
                // What it learnt before it was found faulty goes too: it would stay in the
                // maximum over the wheels below.
                track.forget();
            }
            if learns {
                track.observe(self.time_s, wheel_speed_radps);
            } else {
                track.break_run();
            }
        }
        self.settings.wheel_speed_std_radps = self
            .wheel_noise
            .iter()
            .map(NoiseTrack::std)
            .fold(0.0, f64::max);
        if verdict.newly_isolated {
            // Its queued measurements go with it; what it did to v̂ as a lower bound is undone
            // in the variance (the value may be that much too high).
            let lifted = self
                .lifted_since_anchor_mps
                .get_mut(index)
                .map_or(0.0, std::mem::take);
            self.filter.widen_speed(lifted * lifted);
            if lifted > 0.0 {
                // Its lifts moved the bias too (the bound is a projection along the
                // covariance): what the bias was learnt to be since is not known either.
                self.filter
                    .widen_bias(self.settings.initial_bias_std_mps2.powi(2));
                self.filter
                    .widen_scale(self.settings.accel_scale_std.powi(2));
            }
            let scale_moved = self
                .scale_lifted_since_anchor
                .get_mut(index)
                .map_or(0.0, std::mem::take);
            self.filter.shift_scale(-scale_moved);
            self.forget_wheel(index);
            self.last_inconsistent_s = Some(self.time_s);
        }
        if verdict.isolated {
            return;
        }
        let speed_mps = verdict.speed_mps;
        let max_bias = self.settings.max_accel_bias_mps2;
        // Only free wheels show the spread; a braked wheel's bound takes the last one seen,
        // capped (see `bound_spread_max`).
        if brake == Brake::Released {
            self.spread_var = self.free_spread_var();
        }
        let spread_var = self.spread_var;
        let ctx = Context {
            time_s: self.time_s,
            // Before the start the filter has no speed: the first reading is its own reference
            // (against 0 it would read as a wheel spinning down for a second).
            speed_mps: if self.initialised {
                self.filter.speed()
            } else {
                speed_mps
            },
            integral_mps: self.integral_mps,
            accel_abs_mps2: self.accel_abs_mps2,
            has_accel: self.has_accel,
            free_spread_var: spread_var,
            accel_in_use: self
                .last_accel
                .is_some_and(|(_, t)| self.time_s - t <= self.settings.accel_hold_s),
            last_accel_abs_mps2: self
                .last_accel
                .map_or(0.0, |(a, _)| self.filter.corrected(a).abs()),
            last_applied_s: self.last_applied_s,
        };
        let bias_var = self.filter.bias_var();
        let Some(wheel) = self.wheels.get_mut(index) else {
            return;
        };
        if !ctx.has_accel && brake != Brake::Released && wheel.is_released() {
            // No fresh accelerometer sample: v̂ follows the wheels' trend, which lags a brake
            // onset by its memory, or a held acceleration from before it, while the
            // deceleration may jump to a tyre's limit at once (0.53 m/s off, σ 0.29, flagged
            // valid, 60 ms after the brake on Monte Carlo stop mc-3-0108). Not to be trusted
            // for `inconsistency_hold_s`.
            self.last_inconsistent_s = Some(self.time_s);
        }
        let reading = wheel.read(&self.settings, &ctx, speed_mps, brake, bias_var);
        if self.drifting(index) && !self.outvoted(index) {
            self.last_inconsistent_s = Some(self.time_s);
        }
        // Once per time step: the fastest current wheel feeds the trend and the standstill.
        if self.fastest.is_none_or(|(t, _)| t != self.time_s) {
            let fastest = self.fastest_fresh_wheel();
            self.fastest = Some((self.time_s, fastest));
            self.trend.add(self.time_s, fastest);
        }
        let fastest = self.fastest.map_or(speed_mps, |(_, v)| v);
        if !self.initialised {
            self.start(speed_mps, brake);
            return;
        }
        match reading {
            Reading::Trusted => self.fuse_due(index),
            Reading::Resumed {
                measured,
                common_var,
                queued,
            } => {
                self.fuse_resumed(index, measured, common_var);
                if queued {
                    self.fuse_due(index);
                }
            }
            Reading::LowerBound(m) => {
                let before = (self.filter.speed(), self.filter.speed_var());
                let past_spin_up = brake == Brake::Released
                    && self
                        .wheels
                        .get(index)
                        .is_some_and(|w| w.is_past_spin_up(&self.settings));
                if past_spin_up {
                    // Unbraked for longer than a spin-up takes, not yet trusted (its gap to v̂
                    // still moves), and far below v̂: v̂, carried by the accelerometer alone,
                    // has drifted from a free wheel. Not to be trusted until a wheel anchors it
                    // again. A wheel's own `unsettled` needs its trend's memory, which a logger
                    // that drops bursts clears at every gap: without this, v̂ drifted 0.3 m/s
                    // from free wheels, flagged valid, on the RAV4 drive with logger gaps.
                    // The wheel's noise, not its bound's variance: the spread widens what the
                    // wheel may read above v, not how far below v a free wheel may be.
                    let slip = self.settings.traction_slip_per_mps2 * self.accel_abs_mps2;
                    let var = before.1
                        + self.settings.wheel_noise_var_mps2()
                        + (slip * m.speed_mps).powi(2);
                    if before.0 - m.speed_mps > BOUND_SIGMAS * var.sqrt() && !self.outvoted(index) {
                        self.last_inconsistent_s = Some(self.time_s);
                    }
                }
                // A drive force that just grew puts a driven wheel above v: its lifts are no
                // evidence of the bias either (without this, held-out mc-11-0287 of
                // `--realism` was 0.87 m/s off while valid, 3σ coverage 83 %; 0.58 and 100 %
                // with it).
                let bias_gain = self.drive_bias_gain(m.speed_mps, m.variance_mps2, true);
                let scale_before = self.filter.scale();
                let lifted = self.filter.bound(
                    m.speed_mps,
                    m.variance_mps2,
                    BOUND_SIGMAS,
                    max_bias,
                    bias_gain,
                );
                let step = (self.filter.speed() - before.0).max(0.0);
                if let Some(total) = self.lifted_since_anchor_mps.get_mut(index) {
                    *total += step;
                }
                if let Some(total) = self.scale_lifted_since_anchor.get_mut(index) {
                    *total += self.filter.scale() - scale_before;
                }
                if let Some(run) = self.lift_runs.get_mut(index) {
                    *run = run.after(lifted.then_some(step), before.1.sqrt());
                    // One wheel holding v̂ up sample after sample, by more than v̂'s 3σ in all:
                    // v̂ falls below it faster than σ allows (the wheel is stuck or reads
                    // high, or the accelerometer overreads). Not to be trusted until it ends.
                    // The σ is the one before the run: a large first lift widens v̂, and
                    // against the widened σ the lifts that follow went unnoticed (a stuck
                    // wheel on ice held v̂ 0.4 m/s high, flagged valid, before it was found).
                    if run.mps > BOUND_SIGMAS * run.start_std_mps.min(before.1.sqrt()) {
                        self.last_inconsistent_s = Some(self.time_s);
                    }
                }
                if lifted && step > BOUND_SIGMAS * before.1.sqrt() {
                    // v̂ was wrong by more than it claimed: say so, and widen it by the step,
                    // since the truth may be a whole slip above the bound.
                    self.filter.widen_speed(step * step);
                    self.last_inconsistent_s = Some(self.time_s);
                }
            }
        }
        self.check_standstill(fastest);
        if !self.filter.is_finite() {
            self.reset();
        }
    }

    /// The filter's start on its first reading.
    fn start(&mut self, speed_mps: f64, brake: Brake) {
        let s = &self.settings;
        let noise_var = s.wheel_noise_var_mps2();
        let speed_var = if brake == Brake::Released {
            // An unbraked wheel rolls nearly free even before it has been seen to settle.
            noise_var + (s.free_rolling_slip_std * speed_mps).powi(2)
        } else {
            // A braked wheel may already hold any slip (the stop began before the daemon):
            // its reading is only a lower bound, and v̂ starts on it knowing little.
            noise_var + (s.braked_start_slip_std * speed_mps).powi(2)
        };
        self.filter = self
            .filter
            .restarted(speed_mps, speed_var, s.initial_bias_std_mps2.powi(2));
        self.initialised = true;
        // Even an unbraked first reading may be a wheel still spinning up: nothing is trusted
        // before the wheels have been seen to settle.
        self.last_inconsistent_s = Some(self.time_s);
        if brake != Brake::Released {
            self.start_excess_var = ((s.braked_start_slip_std.powi(2) - s.onset_slip_std.powi(2))
                * speed_mps.powi(2))
            .max(0.0);
        }
        if brake == Brake::Released {
            self.anchored(speed_mps, None);
        }
    }

    /// A free wheel (`by`, or a standstill: `None`) anchored v̂ at `speed_mps`.
    fn anchored(&mut self, speed_mps: f64, by: Option<usize>) {
        // A wheel's fusion brings the drive change's step into v̂ (see `DriveChange::observe`).
        self.wheel_fused |= by.is_some();
        // Another sensor's measurement replaces what the wheels' lifts put into v̂.
        for (i, (lifted, scale)) in self
            .lifted_since_anchor_mps
            .iter_mut()
            .zip(&mut self.scale_lifted_since_anchor)
            .enumerate()
        {
            if by != Some(i) {
                *lifted = 0.0;
                *scale = 0.0;
            }
        }
        self.systematic_var =
            (self.settings.rolling_radius_std * speed_mps).powi(2) + self.spread_var;
        self.start_excess_var = 0.0;
        self.unanchored_s = 0.0;
    }

    /// The spread of the current unbraked wheels' readings, as a variance (half the range,
    /// squared): radii and cornering make free wheels disagree, systematically.
    fn free_spread_var(&self) -> f64 {
        let (lo, hi, n) = self
            .wheels
            .iter()
            // A free wheel back from a gap counts with its reading while it waits for its
            // brake: the wheels that come back together are fused one by one, and the first
            // of them must not be taken as certain before the others' disagreement is seen
            // (front and rear 0.9 m/s apart over a bump made v̂ 0.6 m/s off, flagged valid,
            // on the RAV4 drive with logger gaps).
            .filter(|w| {
                (w.is_released() || w.is_resuming_free())
                    && w.last_time_s.is_some_and(|t| self.time_s - t <= FRESH_S)
            })
            .filter_map(|w| w.last_speed_mps)
            .fold((f64::INFINITY, f64::NEG_INFINITY, 0u8), |(lo, hi, n), v| {
                (lo.min(v), hi.max(v), n.saturating_add(1))
            });
        match n {
            0 => 0.0,
            // One alone: its cornering and radius, which another wheel would show, assumed.
            // Taken as exact, a single wheel in a turn or under traction was 0.6–0.96 m/s off
            // while valid on 7 of 3,000 Monte Carlo stops with realism (seeds 1–5).
            1 => (self
                .settings
                .lone_wheel_spread
                .hypot(self.lone_drive_slip())
                * lo)
                .powi(2),
            _ => (0.5 * (hi - lo)).powi(2),
        }
    }

    /// The drive slip a lone free wheel may carry (see `lone_drive_slip_per_mps2`), from the
    /// forward force the accelerometer reads while no brake is on ([`DriveChange`]), beyond
    /// what its offset and noise read (`drive_force_min_mps2`). Only a forward force puts a
    /// driven wheel above v, where nothing else bounds it; a braking force is on the braked
    /// wheels. Only for a wheel read alone ([`Self::alone`]): where there are others,
    /// their spread shows a driven wheel's slip, and one alone is the first of them back from
    /// a gap (a logger drops the frame that carries all four, and the first fused after it is
    /// alone until the others are; with the slip there too, the lossy RAV4 log was valid
    /// 94.4 % on seed 2, not 94.6).
    fn lone_drive_slip(&self) -> f64 {
        let s = &self.settings;
        if !self.alone() {
            return 0.0;
        }
        let force = beyond(self.drive.forward_force_mps2(), s.drive_force_min_mps2);
        s.lone_drive_slip_per_mps2 * force
    }

    /// Only one wheel has been read since the last reset (a wheel forgotten as faulty no longer
    /// counts): nothing can show what its tyre does.
    fn alone(&self) -> bool {
        self.wheels
            .iter()
            .filter(|w| w.last_time_s.is_some())
            .count()
            <= 1
    }

    /// The wheels read within [`FRESH_S`].
    fn fresh_wheels(&self) -> impl Iterator<Item = &WheelReader> {
        self.wheels
            .iter()
            .filter(|w| w.last_time_s.is_some_and(|t| self.time_s - t <= FRESH_S))
    }

    /// The accelerometer's latest sample that was used (not at full scale, not isolated),
    /// within the hold.
    fn latest_accel(&self) -> Option<f64> {
        self.last_accel
            .filter(|(_, t)| self.time_s - t <= self.settings.accel_hold_s)
            .map(|(a, _)| a)
    }

    fn fastest_fresh_wheel(&self) -> f64 {
        self.fresh_wheels()
            .filter_map(|w| w.last_speed_mps)
            .fold(0.0, f64::max)
    }

    /// Every current wheel at rest, and no deceleration: v = 0.
    fn check_standstill(&mut self, fastest_mps: f64) {
        let s = &self.settings;
        let dt = (self.time_s - self.standstill_checked_s).max(0.0);
        self.standstill_checked_s = self.time_s;
        // Locked wheels in a slide read 0 too: to begin, the filter must find v = 0 plausible
        // (within its gate), and the accelerometer must read less than
        // `standstill_max_accel_mps2` after its bias (a sample at full scale counts as at
        // least its rail). Once at rest,
        // the car stays so while no wheel turns: it cannot start to move with every wheel
        // still (it would have to slide from rest), so an accelerometer reading a grade or
        // an offset the bias has not learnt does not end it. A real Kona EV parked on a
        // 9 % slope reads 0.91 m/s² once its ESP wakes; without this v̂ drifted 0.3 m/s,
        // flagged valid, before σ caught up.
        // It lasts only with two witnesses: at least two wheels still reading (one wheel
        // frozen at 0 is not enough), and the accelerometer, if it reads, within
        // `standstill_max_accel_mps2` of what it read at rest (a grade reads the same all
        // along; rolling away changes it).
        let plausible = self.filter.nis(0.0, STANDSTILL_VAR) <= s.nis_gate;
        let may_begin = self.accel_abs_mps2 < s.standstill_max_accel_mps2 && plausible;
        let reading = self.latest_accel();
        let accel_steady = match (self.rest_accel_mps2, reading) {
            (Some(rest), Some(a)) => (a - rest).abs() < s.standstill_max_accel_mps2,
            _ => true,
        };
        let may_last = self.at_rest && self.fresh_wheels().count() >= 2 && accel_steady;
        let still = fastest_mps < s.standstill_speed_mps && (may_last || may_begin);
        self.standstill_for_s = if still {
            self.standstill_for_s + dt
        } else {
            0.0
        };
        self.at_rest = still && self.standstill_for_s >= s.standstill_s;
        self.rest_accel_mps2 = if self.at_rest {
            self.rest_accel_mps2.or(reading)
        } else {
            None
        };
        if self.at_rest {
            self.filter.widen_speed(self.filter.speed().powi(2));
            self.filter.update(
                0.0,
                STANDSTILL_VAR,
                f64::INFINITY,
                s.max_accel_bias_mps2,
                1.0,
            );
            self.anchored(0.0, None);
        }
    }

    /// Fuses a free wheel's first reading after a gap at once (see [`Reading::Resumed`]).
    fn fuse_resumed(&mut self, index: usize, m: reading::Measured, common_var: f64) {
        // Fused as independent once per wheel that comes back together, a common error would
        // shrink by their count: each carries that many times its variance.
        let others = self
            .wheels
            .iter()
            .filter(|w| w.last_time_s.is_some() || w.is_resuming_free())
            .count()
            .saturating_sub(1) as f64;
        let max_bias = self.settings.max_accel_bias_mps2;
        let r = m.variance_mps2 + others * common_var;
        let bias_gain = self.drive_bias_gain(m.speed_mps, r, false);
        match self
            .filter
            .update(m.speed_mps, r, self.settings.nis_gate, max_bias, bias_gain)
        {
            Gate::Applied => {
                if let Some(w) = self.wheels.get_mut(index) {
                    w.applied_s = Some(m.time_s);
                }
                self.anchored(m.speed_mps, Some(index));
            }
            // v̂ was bridged over the gap with σ growing; a free wheel far outside it says the
            // bridge was wrong: not to be trusted until the wheels settle it again.
            Gate::Rejected => {
                self.last_inconsistent_s = Some(self.time_s);
                if let Some(w) = self.wheels.get_mut(index) {
                    w.rejected_since_s.get_or_insert(m.time_s);
                }
            }
        }
    }

    /// Whether wheel `index` agrees with v̂: the gate took one of its measurements within
    /// `FRESH_S`, and its latest reading is within `BOUND_SIGMAS` of v̂ (v̂'s σ, the wheel's
    /// noise and the free wheels' spread).
    fn agrees(&self, index: usize) -> bool {
        let Some(w) = self.wheels.get(index) else {
            return false;
        };
        let noise_var = self.settings.wheel_noise_var_mps2();
        let bound = BOUND_SIGMAS * (self.filter.speed_var() + noise_var + self.spread_var).sqrt();
        w.applied_s.is_some_and(|t| self.time_s - t <= FRESH_S)
            && w.last_speed_mps
                .is_some_and(|reading| (reading - self.filter.speed()).abs() <= bound)
    }

    /// Whether wheel `index`'s gap to v̂ moves (its trend) in a way that says v̂ may drift:
    /// unless the wheel agrees with v̂ (see [`Self::agrees`]), in which case the gap moves by
    /// noise. (Across a short logger gap four free wheels' trends read "moving" while v̂ was
    /// 0.03 m/s off, and the RAV4 drive went invalid 0.5 s each time. Without the bound on the
    /// reading, an accelerometer whose offset stepped by 1 m/s² carried v̂ 0.54 m/s off from
    /// four agreeing wheels, valid.)
    fn drifting(&self, index: usize) -> bool {
        self.wheels.get(index).is_some_and(|w| w.unsettled) && !self.agrees(index)
    }

    /// Whether wheel `index`'s disagreement with v̂ is its own: at least two other wheels agree
    /// with v̂ (see [`Self::agrees`]) and are neither rejected nor drifting, and they outnumber
    /// the wheels that disagree (this one included). Two against two
    /// cannot say which pair is off, so that stays v̂'s inconsistency.
    fn outvoted(&self, index: usize) -> bool {
        let (mut agreeing, mut disagreeing) = (0u8, 1u8);
        for (i, w) in self.wheels.iter().enumerate() {
            if i == index {
                continue;
            }
            if w.rejected_since_s.is_some() || self.drifting(i) {
                disagreeing += 1;
            } else if self.agrees(i) {
                agreeing += 1;
            }
        }
        agreeing >= 2 && agreeing > disagreeing
    }

    /// The share of its optimal gain the bias may take from a wheel reading `speed_mps` with
    /// variance `r`, given the slip step a drive change may have given it (only a grown drive
    /// force, which puts a driven wheel above v, when `rising_only`: a lower bound). Every
    /// wheel is cut: which are driven is not configured.
    ///
    /// The step is the same in every sample of the change: fused as noise, the samples teach
    /// it to the bias together, so to the bias it weighs `drive_step_samples` times. How far
    /// that moves the bias grows with how little the bias is known (its gain): the count is
    /// scaled by the bias's variance against its prior. A bias
    /// learnt over a drive is moved little by one step, and must go on learning through the
    /// throttle changes a grade brings: on the RAV4 drive with logger gaps, a full count froze
    /// it whenever the throttle moved, and v̂ was 0.06 m/s RMSE off through the gaps, not 0.05.
    /// The speed takes the step (v̂ then reads the driven wheels' slip, as it does while the
    /// drive holds): its gain is left alone.
    fn drive_bias_gain(&self, speed_mps: f64, r: f64, rising_only: bool) -> f64 {
        let s = &self.settings;
        let change = self.drive.change_mps2();
        let change = if rising_only {
            change.max(0.0)
        } else {
            change.abs()
        };
        let step_var = (s.drive_slip_per_mps2 * change * speed_mps).powi(2);
        let known = (self.filter.bias_var() / s.initial_bias_std_mps2.powi(2)).min(1.0);
        let shared = s.drive_step_samples * known;
        if step_var > 0.0 && r > 0.0 {
            r / (r + shared * step_var)
        } else {
            1.0
        }
    }

    /// Fuses wheel `index`'s held measurements that have waited `trust_delay_s`.
    fn fuse_due(&mut self, index: usize) {
        let s = self.settings;
        let due = self.time_s - s.trust_delay_s;
        while let Some(m) = self.wheels.get_mut(index).and_then(|w| w.pop_due(due)) {
            // Carried to now by the accelerometer's motion since (plus that motion's noise).
            let age_s = (self.time_s - m.time_s).max(0.0);
            let z = (m.speed_mps + (self.integral_mps - m.integral_mps)).max(0.0);
            let mut r =
                m.variance_mps2 + s.accel_noise_std_mps2.powi(2) * s.accel_sample_period_s * age_s;
            let stale_s = age_s - s.trust_delay_s - STALE_PERIODS * s.accel_sample_period_s;
            if stale_s > 0.0 {
                // Queued before a gap in the input and carried over it by the held
                // acceleration's integral: it is as uncertain as that integral, whose error grows
                // like σ_hold·age. With a fresh measurement's variance it restated the
                // prediction as a certainty (0.4–0.7 m/s off, flagged valid, on a lossy log).
                r += (s.accel_hold_std_mps2 * stale_s).powi(2);
            }
            let bias_gain = self.drive_bias_gain(z, r, false);
            let gate = self
                .filter
                .update(z, r, s.nis_gate, s.max_accel_bias_mps2, bias_gain);
            let outvoted = gate == Gate::Rejected && self.outvoted(index);
            let Some(wheel) = self.wheels.get_mut(index) else {
                return;
            };
            match gate {
                Gate::Applied => {
                    wheel.rejected_since_s = None;
                    // Evidence of agreement for the outvoting, as of when it was measured; one
                    // carried over a gap is not.
                    if stale_s <= 0.0 {
                        wheel.applied_s = Some(m.time_s);
                    }
                    self.anchored(z, Some(index));
                }
                Gate::Rejected => {
                    let since = *wheel.rejected_since_s.get_or_insert(m.time_s);
                    if outvoted {
                        // The other wheels agree with v̂: this one is off (a bump, a turn, its
                        // own radius), not v̂. Its measurement is not fused, and it does not
                        // make the speed invalid. (Counted as v̂'s inconsistency, one wheel
                        // 0.7 m/s off over a bump left the RAV4 drive invalid 1.2 s.) Its
                        // rejection streak starts over, so that it does not re-anchor v̂ on
                        // itself the moment the others stop outvoting it.
                        wheel.rejected_since_s = Some(m.time_s);
                        continue;
                    }
                    self.last_inconsistent_s = Some(self.time_s);
                    if m.time_s - since >= s.reanchor_after_s {
                        // The wheel has disagreed for too long: the filter, not the free
                        // wheel, is wrong. Widen v̂ to the disagreement and take the wheel.
                        wheel.rejected_since_s = None;
                        self.filter.widen_speed((z - self.filter.speed()).powi(2));
                        self.filter
                            .update(z, r, f64::INFINITY, s.max_accel_bias_mps2, bias_gain);
                        self.anchored(z, Some(index));
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A live accelerometer's least noise on `a`, sample `k`: a reading repeated exactly while
    /// the wheels move is what a stuck sensor looks like.
    fn live(a: f64, k: usize) -> f64 {
        a + if k % 2 == 0 { 0.01 } else { -0.01 }
    }

    /// Without an accelerometer a brake onset makes the speed invalid at once: the wheels'
    /// trend lags the deceleration, which may jump to a tyre's limit (mc-3-0108: 0.53 m/s off,
    /// flagged valid, 60 ms after the brake).
    #[test]
    fn without_an_accelerometer_a_brake_onset_is_not_trusted() {
        let r = 0.3;
        let mut f = SpeedFusion::new(FusionSettings {
            wheel_radius_m: r,
            ..FusionSettings::default()
        });
        let (dt, mut v) = (0.01, 14.0);
        for _ in 0..300 {
            f.predict(dt, None);
            for i in 0..4 {
                f.update_wheel(i, v / r, Brake::Released);
            }
        }
        assert!(f.estimate().valid, "{:?}", f.estimate());
        // 11 m/s² from the first step, the wheels slipping 5 %.
        for step in 0..6 {
            v -= 11.0 * dt;
            f.predict(dt, None);
            for i in 0..4 {
                f.update_wheel(i, 0.95 * v / r, Brake::Applied);
            }
            let e = f.estimate();
            assert!(!e.valid, "step {step}: {e:?} vs {v}");
        }
    }

    /// One wheel alone cannot show its own cornering or radius: σ carries
    /// `lone_wheel_spread` of the speed, which four wheels that agree do not need.
    #[test]
    fn a_lone_wheel_carries_the_spread_it_cannot_show() {
        let r = 0.3;
        let run = |wheels: usize| {
            let mut f = SpeedFusion::new(FusionSettings {
                wheel_radius_m: r,
                ..FusionSettings::default()
            });
            for k in 0..500 {
                f.predict(0.01, Some(live(0.0, k)));
                for i in 0..wheels {
                    f.update_wheel(i, 30.0 / r, Brake::Released);
                }
            }
            f.estimate()
        };
        let (one, four) = (run(1), run(4));
        let s = FusionSettings::default();
        // The radius's error and the assumed spread, both systematic.
        let floor = (s.rolling_radius_std * 30.0).hypot(s.lone_wheel_spread * 30.0);
        assert!(one.speed_std_mps >= floor, "{one:?}");
        assert!(
            four.speed_std_mps < one.speed_std_mps,
            "{four:?} vs {one:?}"
        );
    }

    /// Four free wheels at 20 m/s for 3 s, then `off` of them reading `jump` m/s higher for
    /// 0.3 s (a bump, a turn): the estimate at the end, and whether it was valid throughout.
    fn wheels_jump(off: usize, jump: f64) -> (FusionEstimate, bool) {
        let r = 0.3;
        let mut f = SpeedFusion::new(FusionSettings {
            wheel_radius_m: r,
            ..FusionSettings::default()
        });
        for k in 0..300 {
            f.predict(0.01, Some(live(0.0, k)));
            for i in 0..4 {
                f.update_wheel(i, 20.0 / r, Brake::Released);
            }
        }
        let mut always_valid = true;
        for k in 300..330 {
            f.predict(0.01, Some(live(0.0, k)));
            for i in 0..4 {
                let v = if i < off { 20.0 + jump } else { 20.0 };
                f.update_wheel(i, v / r, Brake::Released);
            }
            always_valid &= f.estimate().valid;
        }
        (f.estimate(), always_valid)
    }

    /// One wheel 0.4 m/s off while three agree with v̂ is that wheel's fault: the gate's
    /// rejection of its first jumped reading does not make the speed invalid (the RAV4 drive:
    /// a rear wheel 0.7 m/s low over a bump left the speed invalid 1.2 s), and v̂ stays within
    /// 0.1 m/s. (Checked to fail without the outvoting.) Two of four 1 m/s off: their spread
    /// is in σ, and the speed is not valid. Two of four only 0.4 m/s off stay valid, their
    /// spread (0.2 m/s) in σ; the two-against-two rule itself only acts on a rejection.
    #[test]
    fn one_wheel_off_is_outvoted_two_are_not() {
        let (e, valid) = wheels_jump(1, 0.4);
        assert!(valid, "{e:?}");
        assert!((e.speed_mps - 20.0).abs() < 0.1, "{e:?}");
        let (e, valid) = wheels_jump(2, 1.0);
        assert!(!valid, "two of four off, still valid: {e:?}");
        // Without the jump nothing changes: the test can tell.
        assert!(wheels_jump(2, 0.0).1);
    }

    /// Four free wheels steady at 20 m/s, then the accelerometer's offset steps by `step`
    /// m/s² (a mounting that shifted, a grade the bias has not learnt): the largest error
    /// while valid over the next 3 s.
    fn worst_valid_after_offset_step(wheels: usize, step: f64) -> f64 {
        let r = 0.3;
        let mut f = SpeedFusion::new(FusionSettings {
            wheel_radius_m: r,
            ..FusionSettings::default()
        });
        let mut worst = 0.0f64;
        for k in 0..600 {
            let offset = if k < 300 { 0.0 } else { step };
            f.predict(0.01, Some(live(offset, k)));
            for i in 0..wheels {
                let noise = if (k + i) % 2 == 0 { 0.01 } else { -0.01 };
                f.update_wheel(i, (20.0 + noise) / r, Brake::Released);
            }
            let e = f.estimate();
            if e.valid {
                worst = worst.max((e.speed_mps - 20.0).abs());
            }
        }
        worst
    }

    /// A free wheel whose gap to v̂ keeps moving says v̂ drifts, even while the gate takes its
    /// readings: only a reading that also stays close to v̂ moves by noise. (Exempting every
    /// wheel the gate took, v̂ ran 0.54 m/s off four agreeing wheels, valid.)
    #[test]
    fn an_accelerometer_offset_step_is_not_followed_while_valid() {
        // Measured: 0.37, 0.37, 0.44, 0.42, 0.46 m/s, as before the exemption. A step of
        // 1.5 m/s² is still followed 0.66 m/s off while valid (left open: the free wheels'
        // traction-slip allowance grows with the acceleration the offset fakes).
        for (wheels, step) in [(4, 1.0), (4, -1.0), (4, 1.2), (3, 1.0), (2, 1.0)] {
            let worst = worst_valid_after_offset_step(wheels, step);
            assert!(
                worst < 0.5,
                "{wheels} wheels, step {step}: {worst:.3} m/s off while valid"
            );
        }
    }

    /// The brake state a torque stands for, at a 30 N·m threshold.
    fn brake(torque_nm: f64) -> Brake {
        if torque_nm >= 30.0 {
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
        for k in 0..300 {
            v -= 9.0 * dt;
            f.predict(dt, Some(live(-9.0 + bias, k)));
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
            // One wheel, its spread taken as known: the gate, not σ, is under test.
            let mut f = SpeedFusion::new(FusionSettings {
                trust_delay_s,
                lone_wheel_spread: 0.0,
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
            (f.estimate().speed_mps, f.estimate().valid)
        };
        // Fused at once, the slipping sample is caught by the gate (0.3 m/s is 5σ off), and
        // the estimate says it is not to be trusted for a while.
        let (at_once, valid) = run(0.0);
        assert!((at_once - 30.0).abs() < 1e-3, "gated: {at_once}");
        assert!(
            !valid,
            "a rejected trusted wheel makes the estimate invalid"
        );
        // Held back, it is dropped when the brake shows, and nothing was inconsistent.
        let (held, valid) = run(0.03);
        assert!((held - 30.0).abs() < 1e-3, "held back and dropped: {held}");
        assert!(valid);
    }

    #[test]
    fn held_measurements_are_carried_by_the_accelerometer() {
        // A trusted wheel during a gentle 1 m/s² deceleration: fused 30 ms late, each
        // measurement is shifted by the motion since, so the estimate does not lag.
        let mut f = SpeedFusion::new(FusionSettings::default());
        let mut v = 30.0;
        for k in 0..300 {
            v -= 0.01;
            f.predict(0.01, Some(live(-1.0, k)));
            f.update_wheel(0, v / 0.25, brake(0.0));
        }
        assert!(
            (f.estimate().speed_mps - v).abs() < 0.01,
            "{} vs {v}",
            f.estimate().speed_mps
        );
    }

    /// The outer wheel of a turn reads above v: braked lightly (no slip yet), it is still no
    /// more than a free wheel's bound. Taken at its noise alone, it lifted v̂ and, through the
    /// covariance, the bias, which then carried v̂ off through the stop (mc-7-0012 of
    /// `--realism`: 0.68 m/s off, flagged valid). Checked to fail without the spread in the
    /// bound.
    #[test]
    fn an_outer_wheel_braked_lightly_lifts_neither_speed_nor_bias() {
        let r = 0.3;
        let mut f = SpeedFusion::new(FusionSettings {
            wheel_radius_m: r,
            ..FusionSettings::default()
        });
        // ±0.25 m/s about v = 20 m/s, with a little noise (a wheel reading exactly constant
        // is taken for a stuck sensor).
        let wheel = |k: usize, offset: f64| (20.0 + offset + 0.02 * (1.7 * k as f64).sin()) / r;
        for k in 0..600 {
            f.predict(0.01, Some(live(0.0, k)));
            f.update_wheel(0, wheel(k, 0.25), Brake::Released);
            f.update_wheel(1, wheel(k + 7, -0.25), Brake::Released);
        }
        let before = f.estimate();
        assert!((before.speed_mps - 20.0).abs() < 0.05, "{before:?}");
        assert!(before.accel_bias_mps2.abs() < 0.05, "{before:?}");
        for k in 600..630 {
            f.predict(0.01, Some(live(0.0, k)));
            f.update_wheel(0, wheel(k, 0.25), Brake::Applied);
            f.update_wheel(1, wheel(k + 7, -0.25), Brake::Released);
        }
        // Only the inner wheel anchors v̂ now: it may lean to it, within σ, but not be lifted.
        let e = f.estimate();
        assert!(e.speed_mps < before.speed_mps + 0.02, "{e:?} vs {before:?}");
        assert!((e.speed_mps - 20.0).abs() < 3.0 * e.speed_std_mps, "{e:?}");
        assert!(
            (e.accel_bias_mps2 - before.accel_bias_mps2).abs() < 0.03,
            "{e:?} vs {before:?}"
        );
        // A braked wheel well above everything the spread allows still lifts v̂: the bounds
        // are widened, not switched off.
        f.predict(0.01, Some(live(0.0, 630)));
        f.update_wheel(0, wheel(630, 1.5), Brake::Applied);
        let lifted = f.estimate();
        assert!(lifted.speed_mps > e.speed_mps + 0.5, "{lifted:?} vs {e:?}");
    }

    /// A driven pair that gains traction slip as the throttle opens, early in a drive: the
    /// step in both wheels is not the accelerometer's bias (held-out mc-12-0285 of
    /// `--realism` learnt 0.6 m/s² of bias from it, claimed to 0.11 m/s²).
    #[test]
    fn a_driven_pairs_traction_step_does_not_teach_the_bias() {
        let run = |settings: FusionSettings| {
            let r = settings.wheel_radius_m;
            let mut f = SpeedFusion::new(settings);
            let (bias, mut v) = (0.2, 38.0);
            let wobble = |k: usize| 0.02 * (1.7 * k as f64).sin();
            for k in 0..150 {
                // The throttle opens from 0.3 s over 0.15 s: the body accelerates at 0.3 m/s²,
                // and the driven wheels carry 0.8 % traction slip (a soft tyre curve).
                let on = ((k as f64 - 30.0) / 15.0).clamp(0.0, 1.0);
                let (accel, slip) = (0.3 * on, 0.008 * on);
                v += accel * 0.01;
                f.predict(0.01, Some(live(accel + bias, k)));
                for (i, phase) in [(0, 0), (1, 5)] {
                    let speed = v * (1.0 + slip) + wobble(k + phase);
                    f.update_wheel(i, speed / r, Brake::Released);
                }
            }
            let e = f.estimate();
            (e.accel_bias_mps2 - bias, f.filter.bias_var().sqrt())
        };
        let settings = FusionSettings {
            wheel_radius_m: 0.3,
            ..FusionSettings::default()
        };
        let (error, std) = run(settings);
        assert!(error.abs() <= 3.0 * std, "bias {error:+.3} off, σ {std:.3}");
        // Without the drive step's weight the same run is what the stop saw.
        let (error, std) = run(FusionSettings {
            drive_slip_per_mps2: 0.0,
            ..settings
        });
        assert!(error.abs() > 3.0 * std, "bias {error:+.3} off, σ {std:.3}");
    }

    /// A lone driven wheel on a soft road (as held-out mc-26-0225 of `--realism`): it spins
    /// 3.7 % above v while the drive pushes the body at 0.5 m/s² up a grade (0.3 m/s² on the
    /// accelerometer), and loses the slip with a 0.1 s lag when the drive ends. Returns the
    /// worst error while valid in units of σ, the bias's error at the end in units of its
    /// claimed σ, and the share of the run that was valid.
    fn driven_wheels(settings: FusionSettings) -> (f64, f64, f64) {
        let r = settings.wheel_radius_m;
        let mut f = SpeedFusion::new(settings);
        let (bias, mut v, mut slip) = (0.3, 14.5, 0.0);
        let wobble = |k: usize| 0.02 * (1.7 * k as f64).sin();
        let (mut worst, mut valid) = (0.0f64, 0u32);
        for k in 0..900 {
            let t = k as f64 * 0.01;
            let driven = (3.0..6.0).contains(&t);
            let accel = if driven { 0.5 } else { 0.0 };
            let target = if driven { 0.037 } else { 0.0 };
            slip += (target - slip) * 0.01 / 0.1;
            v += accel * 0.01;
            f.predict(0.01, Some(live(accel + bias, k)));
            f.update_wheel(0, (v * (1.0 + slip) + wobble(k)) / r, Brake::Released);
            let e = f.estimate();
            if e.valid {
                valid += 1;
                worst = worst.max((e.speed_mps - v).abs() / e.speed_std_mps);
            }
        }
        let bias_error = (f.estimate().accel_bias_mps2 - bias).abs() / f.filter.bias_var().sqrt();
        (worst, bias_error, f64::from(valid) / 900.0)
    }

    #[test]
    fn a_lone_driven_wheels_slip_is_neither_speed_nor_bias() {
        let settings = FusionSettings {
            wheel_radius_m: 0.3,
            ..FusionSettings::default()
        };
        let (worst, bias_error, valid) = driven_wheels(settings);
        // Honest by being right, not by being invalid throughout (61 %).
        assert!(valid >= 0.5, "valid {:.0} % of the run", 100.0 * valid);
        assert!(worst <= 3.0, "valid {worst:.1}σ off");
        assert!(bias_error <= 3.0, "bias {bias_error:.1}σ off");
        // Without the lone wheel's drive slip, the spinning wheel is taken as exact: 5.6σ off
        // while valid, and its slip is taught to the bias (11σ).
        let (worst, bias_error, _) = driven_wheels(FusionSettings {
            lone_drive_slip_per_mps2: 0.0,
            ..settings
        });
        assert!(worst > 3.0, "valid {worst:.1}σ off");
        assert!(bias_error > 3.0, "bias {bias_error:.1}σ off");
    }

    /// What a wheel's bounds lifted v̂ by is counted across the breaks an ABS release makes in
    /// its run, and forgotten only when another wheel anchors v̂ (white box: the count itself).
    #[test]
    fn a_wheels_lifts_are_counted_until_another_wheel_anchors() {
        let r = 0.3;
        let mut f = SpeedFusion::new(FusionSettings {
            wheel_radius_m: r,
            ..FusionSettings::default()
        });
        let wobble = |k: usize| 0.02 * (1.7 * k as f64).sin();
        for k in 0..300 {
            f.predict(0.01, Some(live(0.0, k)));
            f.update_wheel(0, (20.0 + wobble(k)) / r, Brake::Released);
            f.update_wheel(1, (20.0 + wobble(k + 5)) / r, Brake::Released);
        }
        // Both braked, the body slowing at 2 m/s²; wheel 0 reads 1 m/s high (stuck high, a
        // wrong tyre), released for one sample in ten.
        let mut v = 20.0;
        for k in 300..360 {
            v -= 0.02;
            f.predict(0.01, Some(live(-2.0, k)));
            let brake = if k % 10 == 0 {
                Brake::Released
            } else {
                Brake::Applied
            };
            f.update_wheel(0, (v + 1.0 + wobble(k)) / r, brake);
            f.update_wheel(1, (0.95 * v + wobble(k + 5)) / r, Brake::Applied);
        }
        let counted = f.lifted_since_anchor_mps[0];
        assert!(counted > 0.5, "{counted}");
        assert!(
            f.lift_runs[0].mps < counted,
            "the releases broke the run: {:?}",
            f.lift_runs[0]
        );
        // Wheel 1 rolls free again and anchors v̂: wheel 0's lifts are out of it.
        for k in 360..560 {
            f.predict(0.01, Some(live(0.0, k)));
            f.update_wheel(1, (v + wobble(k + 5)) / r, Brake::Released);
        }
        assert_eq!(f.lifted_since_anchor_mps[0], 0.0);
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

    /// Braked from the first frame on ice: every wheel held at 8 % slip at 0.5 m/s². After the
    /// first second, wheel 1's pressure reads low: it reads released for 30 of every 40
    /// samples, in one run. With a `dip`, the run at 10 s lasts 1 s and its slip dips by `dip`
    /// at its start (an ABS's partial release: most at the fifth sample, back at the tenth). The accelerometer's
    /// sample `dropped` is missing. Returns the worst error while valid and whether any
    /// estimate's error went beyond 3σ.
    fn held_on_ice(settings: FusionSettings, dropped: Option<usize>, dip: f64) -> (f64, bool) {
        let mut f = SpeedFusion::new(settings);
        let (mut v, dt, r) = (27.0, 0.01, 0.3);
        let (mut worst, mut uncovered) = (0.0f64, false);
        for k in 0..2000 {
            v -= 0.5 * dt;
            f.predict(dt, (dropped != Some(k)).then(|| live(-0.5, k)));
            for i in 0..4 {
                let released =
                    i == 1 && k >= 100 && (k % 40 < 30 || (dip > 0.0 && (1000..1100).contains(&k)));
                let brake = if released {
                    Brake::Released
                } else {
                    Brake::Applied
                };
                let into = (k % 40) as f64;
                let slip = if released && (1000..1010).contains(&k) {
                    0.08 - dip * (1.0 - (into - 5.0).abs() / 5.0).max(0.0)
                } else {
                    0.08
                };
                f.update_wheel(i, (1.0 - slip) * v / r, brake);
            }
            let e = f.estimate();
            let error = (e.speed_mps - v).abs();
            if e.valid {
                worst = worst.max(error);
            }
            uncovered |= error > 3.0 * e.speed_std_mps;
        }
        (worst, uncovered)
    }

    /// A wheel the brake holds at a steady slip while its pressure reads released looks like a
    /// free wheel that settled: it never spins up. Without a spin-up after a long braking it
    /// is not taken as free (mc-8-0272 of `--realism`: 2.17 m/s off while valid).
    #[test]
    fn a_wheel_held_at_slip_that_reads_released_is_not_a_free_wheel() {
        let r = 0.3;
        let settings = FusionSettings {
            wheel_radius_m: r,
            ..FusionSettings::default()
        };
        // Also with an accelerometer sample missing at a release (its first released reading,
        // and later), when the spin-up's reference changes from the integral to v̂ and back.
        // And with an ABS's partial release at the start of each released run, 8 % to 6 %
        // and back: a rise, but not the held slip's.
        for (dropped, dip) in [
            (None, 0.0),
            (Some(120), 0.0),
            (Some(1000), 0.0),
            (None, 0.02),
        ] {
            let (worst, uncovered) = held_on_ice(settings, dropped, dip);
            assert!(
                worst <= 0.5 && !uncovered,
                "{worst} m/s off while valid, sample {dropped:?} dropped, dip {dip}"
            );
        }
        // Without the rule the same wheel is taken as free, 8 % below the truth.
        let unguarded = FusionSettings {
            release_confirm_braked_s: 1e9,
            ..settings
        };
        let (worst, _) = held_on_ice(unguarded, None, 0.0);
        assert!(worst > 1.5, "the case must be one that fails: {worst}");
    }

    /// A wheel that does spin up after a long braking is a free wheel as soon as it settles:
    /// the rule costs a real release nothing. Braked at 20 % slip for 1 s, then released and
    /// back at v in 0.1 s: the speed is valid and right 0.5 s later, and every wheel's
    /// spin-up was seen (a rise of 0.02 of its speed a sample, twice `spin_up_min_slip`).
    #[test]
    fn a_wheel_that_spins_up_after_a_release_is_free() {
        let r = 0.3;
        let mut f = SpeedFusion::new(FusionSettings {
            wheel_radius_m: r,
            ..FusionSettings::default()
        });
        let (mut v, dt) = (25.0, 0.01);
        for k in 0..200 {
            f.predict(dt, Some(live(0.0, k)));
            for i in 0..4 {
                f.update_wheel(i, v / r, Brake::Released);
            }
        }
        for k in 0..150 {
            let braking = k < 100;
            let a = if braking { -6.0 } else { 0.0 };
            v += a * dt;
            f.predict(dt, Some(live(a, k)));
            let slip = if braking {
                0.2
            } else {
                (0.2 - 0.02 * (k - 100) as f64).max(0.0)
            };
            for i in 0..4 {
                let brake = if braking {
                    Brake::Applied
                } else {
                    Brake::Released
                };
                f.update_wheel(i, (1.0 - slip) * v / r, brake);
            }
        }
        let e = f.estimate();
        assert!(e.valid && (e.speed_mps - v).abs() < 0.1, "{e:?} vs {v}");
        assert!(f.wheels.iter().all(WheelReader::has_spun_up));
    }

    /// A pressure that flickers across the threshold for one sample a second while cruising
    /// never adds up to a braking that needs a spin-up: after 100 s every wheel is still free
    /// and the speed valid (the cascade of mc-2-0178, where every wheel waited for a spin-up
    /// that never came).
    #[test]
    fn a_pressure_that_flickers_while_cruising_leaves_the_wheels_free() {
        let r = 0.3;
        let mut f = SpeedFusion::new(FusionSettings {
            wheel_radius_m: r,
            ..FusionSettings::default()
        });
        let v = 20.0;
        for k in 0..10_000 {
            f.predict(0.01, Some(live(0.0, k)));
            for i in 0..4 {
                // Each wheel flickers once a second, at its own time.
                let brake = if (k + 25 * i) % 100 == 0 {
                    Brake::Applied
                } else {
                    Brake::Released
                };
                f.update_wheel(i, v / r, brake);
            }
        }
        let e = f.estimate();
        assert!(e.valid && (e.speed_mps - v).abs() < 0.1, "{e:?}");
        assert!(f.wheels.iter().all(|w| !w.is_unconfirmed(&f.settings)));
    }

    #[test]
    fn joined_mid_stop_a_held_slip_gives_the_speed() {
        // No unbraked sample at all: the first wheel speed already carries 20 % slip, so v̂
        // starts 6 m/s low, and the accelerometer's 0.05 m/s² bias was never learnt.
        let mut f = SpeedFusion::new(FusionSettings::default());
        let (mut v, dt, bias) = (30.0, 0.01, 0.05);
        f.update_wheel(0, 0.8 * v / 0.25, brake(900.0));
        assert!((f.estimate().speed_mps - v).abs() > 5.0);
        for k in 0..150 {
            v -= 9.0 * dt;
            f.predict(dt, Some(live(-9.0 + bias, k)));
            f.update_wheel(0, 0.8 * v / 0.25, brake(900.0));
        }
        // The fit gives the speed to within what the filter claims, and the start's 6 m/s
        // error is gone; the unlearnt bias keeps it from claiming a trustworthy speed.
        // The onset prior is kept while the fit, still loose from the unknown bias, agrees
        // with it at 3σ, so the value moves only part of the way; the σ says how far it may be.
        let e = f.estimate();
        let error = (e.speed_mps - v).abs();
        assert!(error < 6.0 / 2.5, "{} vs {v}", e.speed_mps);
        assert!(
            error <= 3.0 * e.speed_std_mps,
            "{error} against σ {}",
            e.speed_std_mps
        );
        assert!(!e.valid || error <= 0.5);
    }

    /// A 30 m/s ABS stop at 9 m/s² on one wheel held at 20 % slip, its accelerometer reading
    /// `scale` times the truth: the worst error while valid, the last error and validity, and
    /// the worst error while valid in units of the claimed σ.
    fn under_reading_run(settings: FusionSettings, scale: f64) -> (f64, f64, bool, f64) {
        let mut f = SpeedFusion::new(settings);
        let (mut v, dt) = (30.0, 0.01);
        for k in 0..200 {
            f.predict(dt, Some(live(0.0, k)));
            f.update_wheel(0, v / 0.25, brake(0.0));
        }
        let (mut worst_valid, mut worst_sigmas): (f64, f64) = (0.0, 0.0);
        for k in 0.. {
            if v < 2.0 {
                break;
            }
            v -= 9.0 * dt;
            f.predict(dt, Some(live(scale * -9.0, k)));
            f.update_wheel(0, 0.8 * v / 0.25, brake(900.0));
            let e = f.estimate();
            let error = (e.speed_mps - v).abs();
            if e.valid {
                worst_valid = worst_valid.max(error);
                worst_sigmas = worst_sigmas.max(error / e.speed_std_mps);
            }
        }
        let e = f.estimate();
        (worst_valid, (e.speed_mps - v).abs(), e.valid, worst_sigmas)
    }

    /// [`under_reading_run`], every valid sample within 3σ.
    fn under_reading_stop(settings: FusionSettings, scale: f64) -> (f64, f64, bool) {
        let (worst_valid, last_error, last_valid, worst_sigmas) =
            under_reading_run(settings, scale);
        assert!(worst_sigmas <= 3.0, "{worst_sigmas}σ off while valid");
        (worst_valid, last_error, last_valid)
    }

    /// An accelerometer that reads 3 % low carries the integral ε·Δv above the truth through
    /// an ABS stop, while the held-slip fit reads ε·v below it: the scale error, a state of
    /// the filter, moves them opposite ways, and together they tell it. (`report faults
    /// --fault accel-under-reads`: 0.90 m/s off while valid on the built-in `four-wheel`
    /// with the scale error as a widening of the bias.)
    #[test]
    fn a_fix_and_the_integral_tell_an_under_reading_accelerometer() {
        let (worst_valid, last_error, last_valid) =
            under_reading_stop(FusionSettings::default(), 0.97);
        // The integral alone ends ε·(v₀ − v) = 0.84 m/s high.
        assert!(last_error < 0.2, "{last_error}");
        assert!(last_valid);
        assert!(worst_valid < 0.3, "{worst_valid} m/s off while valid");
    }

    /// With a scale prior that rules the error out, the fix and the filter disagree by more
    /// than either claims: the speed is no longer claimed, whichever is wrong.
    #[test]
    fn a_fix_that_disputes_the_filter_widens_it() {
        let settings = FusionSettings {
            accel_scale_std: 0.002,
            ..FusionSettings::default()
        };
        let (worst_valid, last_error, last_valid) = under_reading_stop(settings, 0.97);
        assert!(last_error > 0.7, "{last_error}");
        assert!(!last_valid);
        assert!(worst_valid < 0.5, "{worst_valid} m/s off while valid");
    }

    /// An accelerometer 15 % low, far beyond its prior (the `accel-scale` fault's size): the
    /// fix and the filter drift apart, within the gate for a while. Fused as if they agreed,
    /// the speed was 0.51 m/s off while valid; with the distance beyond `fix_doubt_nis` in σ,
    /// 0.33.
    #[test]
    fn a_fix_far_from_the_filter_is_doubted() {
        let run = |doubt| {
            let settings = FusionSettings {
                fix_doubt_nis: doubt,
                ..FusionSettings::default()
            };
            under_reading_run(settings, 0.85).0
        };
        let (trusted, doubted) = (run(f64::INFINITY), run(4.0));
        assert!(trusted > 0.5, "{trusted}");
        assert!(doubted < 0.4, "{doubted}");
    }

    /// Two tight fixes (σ 0.02) above the filter after a 5 m/s cruise, 0.4–0.6 m/s off it and
    /// 0.15–0.3 apart: counting their dispute never narrows σ, nor makes the speed valid
    /// where it was not. (Added to the fix's own variance, the dispute lowered the fix's NIS
    /// and the doubt it earns: here σ 0.45, invalid, became 0.08, valid; found in review.)
    #[test]
    fn a_dispute_never_narrows_sigma() {
        for (off, apart) in [(0.45, 0.2), (0.5, 0.15), (0.6, 0.3), (0.4, 0.2)] {
            let run = |gate: f64| {
                let mut f = SpeedFusion::new(FusionSettings {
                    fix_dispute_gate: gate,
                    ..FusionSettings::default()
                });
                let v = 5.0;
                for k in 0..500 {
                    f.predict(0.01, Some(live(0.0, k)));
                    for i in 0..4 {
                        f.update_wheel(i, v / 0.25, brake(0.0));
                    }
                }
                let at = f.estimate().speed_mps;
                for (i, dv) in [(0, off), (1, off + apart)] {
                    let fix = HeldSlipFix {
                        speed_mps: at + dv,
                        variance_mps2: 0.0004,
                        common_variance_mps2: 0.0001,
                    };
                    f.wheels[i].fix = Some((fix, f.integral_mps));
                    f.wheels[i].fix_time_s = Some(f.time_s);
                }
                f.estimate()
            };
            let (with, without) = (run(2.0), run(f64::INFINITY));
            assert!(
                with.speed_std_mps >= without.speed_std_mps,
                "{off} {apart}: σ {} against {}",
                with.speed_std_mps,
                without.speed_std_mps
            );
            assert!(!with.valid || without.valid, "{off} {apart}");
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
        for k in 0..150 {
            v -= 9.0 * dt;
            f.predict(dt, Some(live(-9.0 + bias, k)));
            f.update_wheel(0, 0.8 * v / 0.25, brake(900.0));
        }
        // Integrating the bias alone: 0.3 · 1.5 = 0.45 m/s. A fix would add v₀·b/|a| ≈ 1 m/s.
        let e = f.estimate();
        assert!((e.speed_mps - v).abs() < 0.5, "{} vs {v}", e.speed_mps);
    }

    #[test]
    fn a_standstill_anchors_the_speed_at_zero() {
        // The last second of a stop, 2 m/s to rest at 2 m/s² on a locked wheel, with an
        // accelerometer bias of 0.3 m/s² never learnt: v̂ ends 0.3 m/s high. Then 0.4 s at
        // rest, the accelerometer reading its bias: the standstill anchors v̂ = 0.
        let mut f = SpeedFusion::new(FusionSettings::default());
        let (mut v, bias) = (2.0, 0.3);
        f.update_wheel(0, v / 0.25, brake(900.0));
        while v > 0.0 {
            v = (v - 0.02f64).max(0.0);
            f.predict(0.01, Some(-2.0 + bias));
            f.update_wheel(0, 0.0, brake(900.0));
        }
        assert!(f.estimate().speed_mps > 0.2, "{:?}", f.estimate());
        for _ in 0..40 {
            f.predict(0.01, Some(bias));
            f.update_wheel(0, 0.0, brake(900.0));
        }
        let e = f.estimate();
        assert!(e.speed_mps < 0.02, "{e:?}");
        assert!(e.valid, "a standstill is known: {e:?}");
    }

    /// `wheels` braked wheels at rest for `steps` steps of 20 ms, the accelerometer reading `a`.
    fn parked(f: &mut SpeedFusion, steps: usize, a: Option<f64>, wheels: usize) {
        for _ in 0..steps {
            f.predict(0.02, a);
            for w in 0..wheels {
                f.update_wheel(w, 0.0, brake(900.0));
            }
        }
    }

    #[test]
    fn a_standstill_lasts_while_no_wheel_turns_whatever_a_steady_accelerometer_reads() {
        // Parked, the brake held, no accelerometer yet (a Kona EV's ESP still asleep): the
        // standstill anchors v̂ = 0. Then the accelerometer wakes reading a 9 % grade, more
        // than the bias may hold: v̂ stays 0, valid, while the wheels read 0.
        let mut f = SpeedFusion::new(FusionSettings::default());
        parked(&mut f, 50, None, 2);
        assert!(f.estimate().valid && f.estimate().speed_mps < 0.01);
        for _ in 0..250 {
            parked(&mut f, 1, Some(0.91), 2);
            let e = f.estimate();
            assert!(e.speed_mps < 0.02, "{e:?}");
        }
        assert!(f.estimate().valid, "{:?}", f.estimate());
        // Released and rolling away: the wheels turn, and the standstill ends.
        for _ in 0..50 {
            f.predict(0.02, Some(0.91 + 1.0));
            f.update_wheel(0, 1.2 / 0.25, brake(0.0));
            f.update_wheel(1, 1.2 / 0.25, brake(0.0));
        }
        assert!(f.estimate().speed_mps > 1.0, "{:?}", f.estimate());
    }

    #[test]
    fn a_standstill_needs_two_wheels_and_a_steady_accelerometer_to_last() {
        // One wheel alone may be frozen at 0: with only it reading, the grade the bias
        // cannot hold ends the rest, and v̂ follows the accelerometer (its σ growing).
        let mut f = SpeedFusion::new(FusionSettings::default());
        parked(&mut f, 50, None, 1);
        assert!(f.estimate().speed_mps < 0.01);
        parked(&mut f, 100, Some(0.91), 1);
        assert!(f.estimate().speed_mps > 0.05, "{:?}", f.estimate());
        // Two wheels at 0 while the accelerometer moves 1 m/s² from its reading at rest
        // (the car rolls off down the grade, its wheel sensors not yet reading): the rest
        // ends too.
        let mut f = SpeedFusion::new(FusionSettings::default());
        parked(&mut f, 50, Some(0.3), 2);
        assert!(f.estimate().valid && f.estimate().speed_mps < 0.01);
        parked(&mut f, 10, Some(1.3), 2);
        assert!(f.estimate().speed_mps > 0.05, "{:?}", f.estimate());
    }

    #[test]
    fn locked_wheels_on_a_clipped_accelerometer_are_not_a_standstill() {
        // Cruising, then every wheel locks at 20 m/s while the accelerometer sits at its
        // full scale (-5.1 m/s², a Civic's, in a -9 m/s² slide): its samples are not
        // integrated, but their size still says the car is not at rest.
        let mut f = SpeedFusion::new(FusionSettings::default());
        for _ in 0..300 {
            f.predict(0.01, Some(0.0));
            f.update_wheel(0, 80.0, brake(0.0));
            f.update_wheel(1, 80.0, brake(0.0));
        }
        // 3 s of it: while the sensor reads at least 5.1 m/s², the car is not at rest,
        // whatever the wheels' trend has brought v̂ down to.
        for _ in 0..300 {
            f.accel_at_full_scale(-5.1);
            f.predict(0.01, None);
            f.update_wheel(0, 0.0, brake(900.0));
            f.update_wheel(1, 0.0, brake(900.0));
            let e = f.estimate();
            assert!(!(e.valid && e.speed_mps < 0.5), "{e:?}");
        }
    }

    #[test]
    fn locked_wheels_in_a_slide_are_not_a_standstill() {
        // Cruising at 20 m/s, then every wheel locks on ice (the accelerometer reads only
        // 0.4 m/s² of deceleration): v̂ is carried on, not anchored at 0.
        let mut f = SpeedFusion::new(FusionSettings::default());
        for _ in 0..300 {
            f.predict(0.01, Some(0.0));
            f.update_wheel(0, 80.0, brake(0.0));
        }
        for _ in 0..60 {
            f.predict(0.01, Some(-0.4));
            f.update_wheel(0, 0.0, brake(900.0));
        }
        assert!(f.estimate().speed_mps > 19.0, "{:?}", f.estimate());
    }

    #[test]
    fn without_an_accelerometer_a_stop_is_soon_not_trusted() {
        // Cruising on a free wheel, then braked: the wheels' trend is all there is, and its
        // error grows like a persistent deceleration error, so within 0.1 s σ > 0.3 m/s.
        let mut f = SpeedFusion::new(FusionSettings::default());
        for _ in 0..60 {
            f.predict(0.01, None);
            f.update_wheel(0, 100.0, brake(0.0));
        }
        assert!(f.estimate().valid, "{:?}", f.estimate());
        let mut omega = 100.0;
        for _ in 0..10 {
            omega -= 3.0;
            f.predict(0.01, None);
            f.update_wheel(0, omega, brake(900.0));
        }
        let e = f.estimate();
        assert!(!e.valid && e.speed_std_mps > 0.3, "{e:?}");
        // The trend's fall is limited to what a tyre can do (12 m/s², not the wheel's 75).
        assert!(e.speed_mps > 25.0 - 12.0 * 0.1 - 0.05, "{e:?}");
    }

    #[test]
    fn a_held_gap_in_the_accelerometer_widens_sigma() {
        // 0.15 s without acceleration samples (a logger gap) right at a brake onset: the held
        // value is the cruise's 0, the truth −8 m/s², so v̂ is 0.09 m/s high, and σ must say so.
        let mut f = SpeedFusion::new(FusionSettings::default());
        for _ in 0..200 {
            f.predict(0.01, Some(0.0));
            f.update_wheel(0, 120.0, brake(0.0));
        }
        let before = f.estimate().speed_std_mps;
        f.predict(0.15, None);
        let e = f.estimate();
        assert!(
            e.speed_std_mps > 3.0 * 0.09 && e.speed_std_mps > before,
            "{e:?}"
        );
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

        /// `estimate_ahead` is the estimate of a copy predicted ahead, bit for bit, whenever
        /// the copy's cross-checks, seeing the sample again, would not change their verdict
        /// (`estimate_ahead` does not let them see it: the copy counting a repeat of a sample
        /// already seen was a flaw of the copy).
        #[test]
        fn estimate_ahead_is_a_predicted_copy(
            v0 in 5.0f64..40.0,
            bias in -0.3f64..0.3,
            decel in 1.0f64..10.0,
            slip in 0.0f64..0.3,
            brake_from in 0usize..150,
            fault in 0u8..6,
            fault_from in 0usize..300,
            steps in prop::collection::vec(
                (0u8..40, 0.0f64..0.3, 0u8..40, 1u8..16, 0.0f64..0.2, prop::option::of(-12.0f64..4.0)),
                1..400),
        ) {
            let mut f = SpeedFusion::new(FusionSettings::default());
            let radius = f.settings().wheel_radius_m;
            let mut v = v0;
            let mut last = None;
            let (mut compared, mut fired) = (0u32, 0u32);
            for (k, (dt_kind, dt_any, accel_kind, wheels, ahead_s, other)) in
                steps.into_iter().enumerate()
            {
                let dt = match dt_kind {
                    0 => 0.0,
                    1 => dt_any,
                    _ => 0.01,
                };
                let braked = k >= brake_from && v > 0.0;
                let accel = if braked { -decel } else { 0.0 };
                v = (v + accel * dt).max(0.0);
                let a = match (k >= fault_from).then_some(fault) {
                    _ if accel_kind == 0 => None,
                    _ if accel_kind == 1 => Some(f64::NAN),
                    Some(1) => last.or(Some(accel + bias)),
                    Some(2) => Some(-accel + bias),
                    Some(3) => Some(1.6 * accel + bias),
                    Some(4) => Some(live(accel + bias + 3.0, k)),
                    _ => Some(live(accel + bias, k)),
                };
                last = a;
                f.predict(dt, a);
                let torque = if braked { 900.0 } else { 0.0 };
                let wheels = if accel_kind == 2 { wheels } else { 15 };
                for w in 0..4 {
                    if wheels & (1 << w) != 0 {
                        let speed = if braked { (1.0 - slip) * v } else { v };
                        f.update_wheel(w, speed / radius + live(0.0, k + w), brake(torque));
                    }
                }
                let (c, n) = check_ahead(&f, &[ahead_s], &[a, other.map(|x| x + bias), None]);
                compared += c;
                fired += n;
            }
            prop_assert!(compared > fired, "{compared} compared, {fired} fired");
        }
    }

    /// Asserts `estimate_ahead` equals a predicted copy's estimate, bit for bit, for each
    /// step and acceleration, skipping those where the copy's cross-checks would change their
    /// verdict. Returns how many were compared and how many skipped.
    pub(super) fn check_ahead(
        f: &SpeedFusion,
        steps_s: &[f64],
        accels: &[Option<f64>],
    ) -> (u32, u32) {
        let (mut compared, mut fired) = (0, 0);
        for &dt in steps_s {
            for &a in accels {
                if cross_check_fires(f, dt, a) {
                    fired += 1;
                    continue;
                }
                let mut copy = f.clone();
                copy.predict(dt, a);
                let (old, new) = (copy.estimate(), f.estimate_ahead(dt, a));
                assert_eq!(bits(&old), bits(&new), "{dt} s, {a:?}: {old:?} vs {new:?}");
                compared += 1;
            }
        }
        (compared, fired)
    }

    /// Whether the copy's `predict(dt_s, a)` would have its cross-checks change their verdict
    /// on the sample (a new isolation, or a flag its `predict` reads).
    fn cross_check_fires(f: &SpeedFusion, dt_s: f64, a: Option<f64>) -> bool {
        let s = f.settings;
        let dt = finite_dt(dt_s).min(s.accel_hold_s);
        let Some(a) = a.filter(|a| a.is_finite() && a.abs() <= s.max_plausible_accel_mps2) else {
            return false;
        };
        if !f.initialised || dt == 0.0 {
            return false;
        }
        let flags = |p: &Plausibility| {
            (
                p.accel_suspected(),
                p.accel_repeat_contradicted(),
                p.accel_isolated(),
                p.accel_reversed(),
            )
        };
        let mut p = f.plausibility;
        let isolated = p
            .observe_accel(f.time_s + dt, dt, a, f.filter.bias())
            .is_some();
        isolated || flags(&p) != flags(&f.plausibility)
    }

    fn bits(e: &FusionEstimate) -> (u64, u64, u64, bool, bool) {
        (
            e.speed_mps.to_bits(),
            e.speed_std_mps.to_bits(),
            e.accel_bias_mps2.to_bits(),
            e.initialised,
            e.valid,
        )
    }
}
