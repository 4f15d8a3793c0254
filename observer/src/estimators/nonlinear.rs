//! The paper's "Nonlinear Observer" (its ref. [5]): `v̂' = a + K(|a|)·(R ω − v̂)`, the measured
//! body acceleration integrated with a wheel-speed feedback whose gain is scheduled on |a|.
//!
//! The schedule: while the body barely decelerates the wheel rolls with little slip and R·ω is
//! a good speed reference, so K is high; under hard braking the wheel slips and R·ω reads low,
//! so K falls and the accelerometer carries the estimate alone. K falls linearly from `k_max`
//! at |a| ≤ `accel_low_mps2` to `k_min` at |a| ≥ `accel_high_mps2`. The defaults (5 → 0 1/s
//! between 0.5 and 2 m/s², i.e. no wheel feedback once braking is clearly slip-producing) are
//! a principle, not a fit to any scenario: any K > 0 under ABS pulls v̂ towards R·ω, which
//! is 20 % low at λ = 0.2 (measured: K = 0.2 1/s gave 1.0 m/s RMSE on dry asphalt).
//! Without an accelerometer a = 0.

use super::{Estimate, Estimator, GateStep, LowSpeedGate, Measurement, finite_dt};
use crate::vehicle::QuarterVehicle;

/// The gain schedule K(|a|).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonlinearSchedule {
    /// Gain at low deceleration, 1/s.
    pub k_max: f64,
    /// Gain at high deceleration, 1/s.
    pub k_min: f64,
    /// |a| at and below which K = k_max, m/s².
    pub accel_low_mps2: f64,
    /// |a| at and above which K = k_min, m/s².
    pub accel_high_mps2: f64,
}

impl Default for NonlinearSchedule {
    fn default() -> Self {
        Self {
            k_max: 5.0,
            k_min: 0.0,
            accel_low_mps2: 0.5,
            accel_high_mps2: 2.0,
        }
    }
}

impl NonlinearSchedule {
    /// K at a measured acceleration.
    pub fn gain(&self, accel_mps2: f64) -> f64 {
        let a = accel_mps2.abs();
        let span = self.accel_high_mps2 - self.accel_low_mps2;
        let t = if span > 0.0 {
            ((a - self.accel_low_mps2) / span).clamp(0.0, 1.0)
        } else if a >= self.accel_high_mps2 {
            1.0
        } else {
            0.0
        };
        let k = self.k_max + (self.k_min - self.k_max) * t;
        if k.is_finite() { k.max(0.0) } else { 0.0 }
    }
}

/// The Nonlinear Observer for one wheel.
#[derive(Debug, Clone)]
pub struct NonlinearObserver {
    vehicle: QuarterVehicle,
    schedule: NonlinearSchedule,
    speed_mps: f64,
    last_wheel_speed_radps: f64,
    gate: LowSpeedGate,
    initialised: bool,
}

impl NonlinearObserver {
    /// A Nonlinear Observer, leaving the model below `min_speed_mps`.
    pub fn new(vehicle: QuarterVehicle, schedule: NonlinearSchedule, min_speed_mps: f64) -> Self {
        Self {
            vehicle,
            schedule,
            speed_mps: 0.0,
            last_wheel_speed_radps: 0.0,
            gate: LowSpeedGate::new(min_speed_mps),
            initialised: false,
        }
    }

    fn estimate(&self) -> Estimate {
        self.gate.estimate(
            self.speed_mps,
            self.last_wheel_speed_radps,
            self.vehicle.wheel_radius_m,
        )
    }
}

impl Estimator for NonlinearObserver {
    fn name(&self) -> &'static str {
        "nonlinear"
    }

    fn reset(&mut self, m: &Measurement) {
        self.last_wheel_speed_radps = super::finite_or(m.wheel_speed_radps, 0.0);
        self.speed_mps = self.last_wheel_speed_radps * self.vehicle.wheel_radius_m;
        self.gate.reset(self.speed_mps);
        self.initialised = true;
    }

    fn step(&mut self, dt_s: f64, m: &Measurement) -> Estimate {
        if !self.initialised || !m.is_finite() {
            if !self.initialised {
                self.reset(m);
            }
            return self.estimate();
        }
        let wheel_linear_mps = m.wheel_speed_radps * self.vehicle.wheel_radius_m;
        match self.gate.update(self.speed_mps, wheel_linear_mps) {
            GateStep::Low | GateStep::Enter => self.speed_mps = wheel_linear_mps.max(0.0),
            GateStep::Track => {
                let a = m.long_accel_mps2.unwrap_or(0.0);
                let k = self.schedule.gain(a);
                let dt = finite_dt(dt_s);
                // Exact solution over the interval with a, K and ω held: stable for any dt.
                let decay = (-k * dt).exp();
                let forced = if k > 1e-12 { (1.0 - decay) / k } else { dt };
                self.speed_mps =
                    wheel_linear_mps + (self.speed_mps - wheel_linear_mps) * decay + a * forced;
            }
        }
        self.last_wheel_speed_radps = m.wheel_speed_radps;
        self.estimate()
    }
}
