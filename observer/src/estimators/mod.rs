//! Velocity estimators. Each one is a pure `step(dt, measurement) -> estimate`.

/// One sample of what a wheel's estimator sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Measured wheel angular speed ω.
    pub wheel_speed_radps: f64,
    /// Measured brake torque T_b = K_b·P_b.
    pub brake_torque_nm: f64,
    /// Measured longitudinal acceleration of the body, if the vehicle has the sensor.
    pub long_accel_mps2: Option<f64>,
}

/// What an estimator knows after a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Estimated vehicle (body) speed v̂.
    pub speed_mps: f64,
    /// Estimated wheel speed ω̂ (the last finite measured one where the estimator has no
    /// wheel state).
    pub wheel_speed_radps: f64,
    /// Slip computed from v̂ and the estimator's wheel speed (ω̂, or the last finite measured ω
    /// for the estimators without a wheel state).
    pub slip: f64,
    /// The regime the estimator is in.
    pub mode: Mode,
}

/// Estimator regime.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    /// Normal tracking inside the model's envelope.
    Tracking,
    /// Below the minimum speed: v̂ follows R·ω and slip is not meaningful.
    LowSpeed,
}

/// A velocity estimator for one wheel.
pub trait Estimator {
    /// Short stable name (used in tables and CAN signal names).
    fn name(&self) -> &'static str;
    /// Re-initialises on a measurement: v̂ = R·ω, no memory of the past.
    fn reset(&mut self, measurement: &Measurement);
    /// Advances by `dt_s` seconds with the measurement taken at the end of the interval.
    fn step(&mut self, dt_s: f64, measurement: &Measurement) -> Estimate;
    /// [`Self::reset`], then [`Self::step`] by 0 s: the estimate from the measurement alone
    /// (a free-rolling wheel's, every sample). An estimator may do it more cheaply, with the
    /// same result to the bit.
    fn reset_and_estimate(&mut self, measurement: &Measurement) -> Estimate {
        self.reset(measurement);
        self.step(0.0, measurement)
    }
}

pub mod armed;
pub mod ekf;
pub mod fusion;
pub mod fuzzy;
pub mod linear;
pub mod nonlinear;

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

pub use armed::BrakeArmed;
pub use ekf::{Ekf, EkfNoise};
pub use fusion::{
    AccelFault, Brake, FusionEstimate, FusionSettings, FusionSettingsError, PlausibilitySettings,
    PlausibilitySettingsError, ScaleEstimate, SensorFaults, SpeedFusion, WheelFault,
};
pub use fuzzy::FuzzyObserver;
pub use linear::LinearObserver;
pub use nonlinear::{NonlinearObserver, NonlinearSchedule};

impl Measurement {
    /// True when every present value is finite.
    pub fn is_finite(&self) -> bool {
        self.wheel_speed_radps.is_finite()
            && self.brake_torque_nm.is_finite()
            && self.long_accel_mps2.is_none_or(f64::is_finite)
    }
}

/// Which estimator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatorKind {
    /// The paper's T-S fuzzy observer.
    Fuzzy,
    /// The paper's Linear Observer.
    Linear,
    /// The paper's Nonlinear Observer.
    Nonlinear,
    /// The extended Kalman filter.
    Ekf,
}

impl EstimatorKind {
    /// All kinds, in table order.
    pub const ALL: [EstimatorKind; 4] = [
        EstimatorKind::Fuzzy,
        EstimatorKind::Linear,
        EstimatorKind::Nonlinear,
        EstimatorKind::Ekf,
    ];

    /// Name as written in configs.
    pub fn name(self) -> &'static str {
        match self {
            EstimatorKind::Fuzzy => "fuzzy",
            EstimatorKind::Linear => "linear",
            EstimatorKind::Nonlinear => "nonlinear",
            EstimatorKind::Ekf => "ekf",
        }
    }
}

impl fmt::Display for EstimatorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An unknown estimator name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown estimator {0:?} (known: fuzzy, linear, nonlinear, ekf)")]
pub struct UnknownEstimator(pub String);

impl FromStr for EstimatorKind {
    type Err = UnknownEstimator;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        EstimatorKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| UnknownEstimator(s.to_owned()))
    }
}

/// Any of the estimators, for code that picks one at run time.
// Kept unboxed on purpose: estimators live in a fixed per-wheel slot, never moved per frame.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum AnyEstimator {
    /// The T-S fuzzy observer.
    Fuzzy(FuzzyObserver),
    /// The Linear Observer.
    Linear(LinearObserver),
    /// The Nonlinear Observer.
    Nonlinear(NonlinearObserver),
    /// The EKF.
    Ekf(Ekf),
}

impl AnyEstimator {
    /// Builds an estimator of `kind` from designed gains (vehicle, tyre and envelope come
    /// from the gains file; the comparison observers use its vehicle and minimum speed).
    pub fn from_gains(kind: EstimatorKind, gains: &crate::Gains) -> Self {
        let min_speed = gains.envelope.speed_min_mps;
        match kind {
            EstimatorKind::Fuzzy => AnyEstimator::Fuzzy(FuzzyObserver::new(gains)),
            EstimatorKind::Linear => {
                AnyEstimator::Linear(LinearObserver::new(gains.vehicle, min_speed))
            }
            EstimatorKind::Nonlinear => AnyEstimator::Nonlinear(NonlinearObserver::new(
                gains.vehicle,
                NonlinearSchedule::default(),
                min_speed,
            )),
            EstimatorKind::Ekf => AnyEstimator::Ekf(Ekf::new(
                gains.vehicle,
                gains.tyre,
                EkfNoise::default(),
                min_speed,
            )),
        }
    }

    fn inner(&mut self) -> &mut dyn Estimator {
        match self {
            AnyEstimator::Fuzzy(e) => e,
            AnyEstimator::Linear(e) => e,
            AnyEstimator::Nonlinear(e) => e,
            AnyEstimator::Ekf(e) => e,
        }
    }
}

impl Estimator for AnyEstimator {
    fn name(&self) -> &'static str {
        match self {
            AnyEstimator::Fuzzy(e) => e.name(),
            AnyEstimator::Linear(e) => e.name(),
            AnyEstimator::Nonlinear(e) => e.name(),
            AnyEstimator::Ekf(e) => e.name(),
        }
    }

    fn reset(&mut self, measurement: &Measurement) {
        self.inner().reset(measurement);
    }

    fn step(&mut self, dt_s: f64, measurement: &Measurement) -> Estimate {
        self.inner().step(dt_s, measurement)
    }

    fn reset_and_estimate(&mut self, measurement: &Measurement) -> Estimate {
        self.inner().reset_and_estimate(measurement)
    }
}

/// Hysteresis above the minimum speed before a stopped estimator re-enters the model, m/s.
const LOW_SPEED_HYSTERESIS_MPS: f64 = 0.5;

/// The explicit low-speed regime shared by all estimators: below `min_speed_mps` the model
/// (and slip) is not meaningful, so v̂ follows R·ω; the model is re-entered once R·ω is
/// `LOW_SPEED_HYSTERESIS_MPS` above the threshold, from a fresh state.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LowSpeedGate {
    min_speed_mps: f64,
    low: bool,
}

impl LowSpeedGate {
    fn new(min_speed_mps: f64) -> Self {
        let min_speed_mps = if min_speed_mps.is_finite() {
            min_speed_mps.max(0.0)
        } else {
            0.0
        };
        Self {
            min_speed_mps,
            low: true,
        }
    }

    fn reset(&mut self, speed_mps: f64) {
        self.low = speed_mps.is_nan() || speed_mps < self.min_speed_mps;
    }

    /// Decides the regime for this step from the current estimate and the wheel's linear speed.
    fn update(&mut self, estimate_mps: f64, wheel_linear_mps: f64) -> GateStep {
        if self.low {
            if wheel_linear_mps > self.min_speed_mps + LOW_SPEED_HYSTERESIS_MPS {
                self.low = false;
                return GateStep::Enter;
            }
            GateStep::Low
        } else if estimate_mps.is_nan() || estimate_mps < self.min_speed_mps {
            self.low = true;
            GateStep::Low
        } else {
            GateStep::Track
        }
    }

    /// The estimate for a speed and wheel speed in the current regime, with its slip.
    fn estimate(&self, speed_mps: f64, wheel_speed_radps: f64, radius_m: f64) -> Estimate {
        Estimate {
            speed_mps,
            wheel_speed_radps,
            slip: crate::slip::slip(speed_mps, wheel_speed_radps, radius_m, self.min_speed_mps),
            mode: self.mode(),
        }
    }

    fn mode(&self) -> Mode {
        if self.low {
            Mode::LowSpeed
        } else {
            Mode::Tracking
        }
    }
}

/// What an estimator does this step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum GateStep {
    /// Below the minimum speed: follow the wheel.
    Low,
    /// Just left low speed: re-initialise from the measurement.
    Enter,
    /// Integrate the model.
    Track,
}

/// A usable time step: non-finite or negative intervals integrate nothing.
fn finite_dt(dt_s: f64) -> f64 {
    if dt_s.is_finite() && dt_s > 0.0 {
        dt_s
    } else {
        0.0
    }
}

fn finite_or(x: f64, fallback: f64) -> f64 {
    if x.is_finite() { x } else { fallback }
}
