//! The paper's "Linear Observer" (its ref. [11]): `v̂' = J/(R²M)·(v̇_m − R ω')` with
//! `v̇_m = −(R/J)·T_b`, i.e. `v̂' = −(T_b + J ω')/(R M)`: the wheel's torque balance
//! integrated open loop. ω' is never differentiated numerically: the J ω' term integrates
//! exactly to J·Δω.

use super::{Estimate, Estimator, GateStep, LowSpeedGate, Measurement, finite_dt};
use crate::vehicle::QuarterVehicle;

/// The Linear Observer for one wheel.
#[derive(Debug, Clone)]
pub struct LinearObserver {
    vehicle: QuarterVehicle,
    speed_mps: f64,
    last_wheel_speed_radps: f64,
    last_brake_torque_nm: f64,
    gate: LowSpeedGate,
    initialised: bool,
}

impl LinearObserver {
    /// A Linear Observer for a quarter vehicle, leaving the model below `min_speed_mps`.
    pub fn new(vehicle: QuarterVehicle, min_speed_mps: f64) -> Self {
        Self {
            vehicle,
            speed_mps: 0.0,
            last_wheel_speed_radps: 0.0,
            last_brake_torque_nm: 0.0,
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

impl Estimator for LinearObserver {
    fn name(&self) -> &'static str {
        "linear"
    }

    fn reset(&mut self, m: &Measurement) {
        let omega = super::finite_or(m.wheel_speed_radps, 0.0);
        self.speed_mps = omega * self.vehicle.wheel_radius_m;
        self.last_wheel_speed_radps = omega;
        self.last_brake_torque_nm = super::finite_or(m.brake_torque_nm, 0.0);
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
        let r = self.vehicle.wheel_radius_m;
        let wheel_linear_mps = m.wheel_speed_radps * r;
        match self.gate.update(self.speed_mps, wheel_linear_mps) {
            GateStep::Low | GateStep::Enter => self.speed_mps = wheel_linear_mps.max(0.0),
            GateStep::Track => {
                let rm = r * self.vehicle.mass_kg;
                // Trapezoidal torque integral over the interval.
                let torque = 0.5 * (m.brake_torque_nm + self.last_brake_torque_nm);
                let d_omega = m.wheel_speed_radps - self.last_wheel_speed_radps;
                self.speed_mps -=
                    (torque * finite_dt(dt_s) + self.vehicle.wheel_inertia_kgm2 * d_omega) / rm;
            }
        }
        self.last_wheel_speed_radps = m.wheel_speed_radps;
        self.last_brake_torque_nm = m.brake_torque_nm;
        self.estimate()
    }
}
