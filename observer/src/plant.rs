//! The closed-loop braking plant: one rigid body on one to four quarter-vehicle wheels, each on
//! its own road, with a first-order brake actuator per wheel and a bang-bang ABS.
//!
//! Each wheel carries `vehicle.mass_kg` of the body, so the body's deceleration is the mean of
//! the wheels' `Fz μ / M`. With one wheel this is exactly the paper's quarter-vehicle model.
//! The state (v, ω_i, T_b,i) is integrated with classic RK4; the caller picks the step
//! (the simulator and the paper reproduction use 1 ms).

use crate::slip::slip;
use crate::tyre::{Tyre, TyreModel};
use crate::vehicle::QuarterVehicle;

/// Default first-order brake actuator time constant, s.
pub const DEFAULT_ACTUATOR_TAU_S: f64 = 0.02;
/// Slip regularisation speed used by the plant, m/s.
pub const PLANT_MIN_SPEED_MPS: f64 = 0.1;

/// One braked wheel of the plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wheel {
    /// The road under this wheel.
    pub tyre: Tyre,
    /// Angular speed ω, rad/s (≥ 0: a braked wheel locks, it does not spin backwards).
    pub wheel_speed_radps: f64,
    /// Brake torque actually applied (actuator output), N·m.
    pub brake_torque_nm: f64,
}

/// The body and its wheels.
#[derive(Debug, Clone, PartialEq)]
pub struct Plant {
    /// Per-wheel quarter-vehicle parameters.
    pub vehicle: QuarterVehicle,
    /// Actuator time constant, s.
    pub actuator_tau_s: f64,
    /// Body speed v, m/s.
    pub speed_mps: f64,
    /// Distance travelled, m.
    pub distance_m: f64,
    /// The wheels.
    pub wheels: Vec<Wheel>,
}

impl Plant {
    /// A plant rolling freely (ω = v/R, no brake) at `speed_mps`, one wheel per tyre.
    pub fn new(vehicle: QuarterVehicle, speed_mps: f64, tyres: &[Tyre]) -> Self {
        let wheels = tyres
            .iter()
            .map(|tyre| Wheel {
                tyre: *tyre,
                wheel_speed_radps: speed_mps / vehicle.wheel_radius_m,
                brake_torque_nm: 0.0,
            })
            .collect();
        Self {
            vehicle,
            actuator_tau_s: DEFAULT_ACTUATOR_TAU_S,
            speed_mps,
            distance_m: 0.0,
            wheels,
        }
    }

    /// True slip of wheel `i`.
    pub fn slip(&self, i: usize) -> f64 {
        self.wheels.get(i).map_or(0.0, |w| {
            slip(
                self.speed_mps,
                w.wheel_speed_radps,
                self.vehicle.wheel_radius_m,
                PLANT_MIN_SPEED_MPS,
            )
        })
    }

    /// Friction coefficient currently acting on wheel `i`.
    pub fn mu(&self, i: usize) -> f64 {
        self.wheels
            .get(i)
            .map_or(0.0, |w| w.tyre.mu(self.slip(i), self.speed_mps))
    }

    /// Body deceleration (negative while braking), m/s².
    pub fn accel_mps2(&self) -> f64 {
        let n = self.wheels.len().max(1) as f64;
        let sum: f64 = (0..self.wheels.len())
            .map(|i| self.vehicle.derivatives(self.mu(i), 0.0).accel_mps2)
            .sum();
        sum / n
    }

    /// Advances by `dt_s` with per-wheel brake torque commands (missing entries mean no brake).
    pub fn step(&mut self, dt_s: f64, torque_commands_nm: &[f64]) {
        let n = self.wheels.len();
        let mut state = Vec::with_capacity(1 + 2 * n);
        state.push(self.speed_mps);
        for w in &self.wheels {
            state.push(w.wheel_speed_radps);
            state.push(w.brake_torque_nm);
        }
        let k1 = self.rhs(&state, torque_commands_nm);
        let k2 = self.rhs(&axpy(&state, 0.5 * dt_s, &k1), torque_commands_nm);
        let k3 = self.rhs(&axpy(&state, 0.5 * dt_s, &k2), torque_commands_nm);
        let k4 = self.rhs(&axpy(&state, dt_s, &k3), torque_commands_nm);
        let next: Vec<f64> = (0..state.len())
            .map(|j| state[j] + dt_s / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]))
            .collect();
        self.distance_m += dt_s * 0.5 * (self.speed_mps + next[0].max(0.0));
        self.speed_mps = next[0].max(0.0);
        for (i, w) in self.wheels.iter_mut().enumerate() {
            // A braked wheel locks at ω = 0 rather than reversing.
            w.wheel_speed_radps = next[1 + 2 * i].max(0.0);
            w.brake_torque_nm = next[2 + 2 * i].max(0.0);
        }
    }

    fn rhs(&self, state: &[f64], commands: &[f64]) -> Vec<f64> {
        let n = self.wheels.len();
        let v = state[0];
        let mut d = vec![0.0; state.len()];
        let mut accel_sum = 0.0;
        for (i, w) in self.wheels.iter().enumerate() {
            let omega = state[1 + 2 * i].max(0.0);
            let torque = state[2 + 2 * i];
            let lambda = slip(v, omega, self.vehicle.wheel_radius_m, PLANT_MIN_SPEED_MPS);
            let mu = w.tyre.mu(lambda, v);
            let der = self.vehicle.derivatives(mu, torque);
            accel_sum += der.accel_mps2;
            // At lock the brake holds the wheel: no negative ω' from ω = 0.
            d[1 + 2 * i] = if omega <= 0.0 {
                der.wheel_accel_radps2.max(0.0)
            } else {
                der.wheel_accel_radps2
            };
            let command = commands.get(i).copied().unwrap_or(0.0).max(0.0);
            d[2 + 2 * i] = (command - torque) / self.actuator_tau_s;
        }
        d[0] = if n == 0 { 0.0 } else { accel_sum / n as f64 };
        d
    }
}

fn axpy(x: &[f64], a: f64, y: &[f64]) -> Vec<f64> {
    x.iter().zip(y).map(|(x, y)| x + a * y).collect()
}

/// Bang-bang slip control on the torque *level*: full torque below the target slip, none above.
///
/// Evaluated every plant step (1 ms) on the true slip, through the first-order actuator this
/// holds the slip in a narrow band around the target. (A bang-bang on the torque *rate*
/// instead swings the slow J = 12.9 kg·m² wheel between 0 and 0.84 slip.)
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BangBangAbs {
    /// Slip to hold.
    pub target_slip: f64,
    /// Torque applied below the target, N·m.
    pub max_torque_nm: f64,
}

/// Default ABS torque authority, N·m.
///
/// Well above R·Fz·μ_max for the Table I vehicle (≈ 790 N·m on dry asphalt): the heavy wheel
/// (J = 12.9 kg·m²) only reaches the target slip quickly with a large torque surplus. Measured
/// with `cargo run -p observer --example absband`: 1200 N·m never reaches 0.2 slip on dry
/// asphalt within the first second; 2000 N·m holds 0.194–0.204 after 0.5 s.
pub const DEFAULT_MAX_BRAKE_TORQUE_NM: f64 = 2000.0;

impl Default for BangBangAbs {
    fn default() -> Self {
        Self {
            target_slip: 0.2,
            max_torque_nm: DEFAULT_MAX_BRAKE_TORQUE_NM,
        }
    }
}

impl BangBangAbs {
    /// Torque command for a measured slip.
    pub fn command(&self, slip: f64) -> f64 {
        if slip < self.target_slip {
            self.max_torque_nm
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tyre::Surface;

    fn run_abs(surface: Surface, dt: f64, until_s: f64) -> Plant {
        let mut plant = Plant::new(QuarterVehicle::default(), 33.33, &[surface.into()]);
        let abs = BangBangAbs::default();
        let steps = (until_s / dt).round() as usize;
        for _ in 0..steps {
            let cmd = abs.command(plant.slip(0));
            plant.step(dt, &[cmd]);
        }
        plant
    }

    #[test]
    fn no_brake_keeps_speed() {
        let mut plant = Plant::new(
            QuarterVehicle::default(),
            20.0,
            &[Surface::DryAsphalt.into()],
        );
        for _ in 0..5000 {
            plant.step(1e-3, &[0.0]);
        }
        assert!((plant.speed_mps - 20.0).abs() < 1e-9);
        assert!((plant.distance_m - 100.0).abs() < 1e-6);
    }

    #[test]
    fn locked_wheel_decelerates_at_mu_of_one() {
        for surface in [Surface::DryAsphalt, Surface::Snow] {
            let mut plant = Plant::new(QuarterVehicle::default(), 30.0, &[surface.into()]);
            plant.wheels[0].wheel_speed_radps = 0.0;
            plant.wheels[0].brake_torque_nm = 5000.0;
            let v0 = plant.speed_mps;
            let dt = 1e-3;
            let expected = -9.81 * surface.burckhardt().mu(1.0, v0);
            let a = plant.accel_mps2();
            assert!((a - expected).abs() < 1e-9, "{a} vs {expected}");
            plant.step(dt, &[5000.0]);
            assert_eq!(plant.wheels[0].wheel_speed_radps, 0.0);
            assert!(((plant.speed_mps - v0) / dt - expected).abs() < 0.05);
        }
    }

    #[test]
    fn abs_holds_slip_band_on_dry_asphalt() {
        let dt = 1e-3;
        let mut plant = run_abs(Surface::DryAsphalt, dt, 0.5);
        let abs = BangBangAbs::default();
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for _ in 0..1000 {
            plant.step(dt, &[abs.command(plant.slip(0))]);
            lo = lo.min(plant.slip(0));
            hi = hi.max(plant.slip(0));
        }
        assert!(lo > 0.18 && hi < 0.22, "slip band {lo}..{hi}");
    }

    #[test]
    fn rk4_converges_as_step_shrinks() {
        // A held torque step (a held input keeps the trajectory smooth, so RK4's order shows),
        // large enough to drive the wheel past the friction peak within the run.
        let simulate = |dt: f64| {
            let mut plant = Plant::new(
                QuarterVehicle::default(),
                30.0,
                &[Surface::WetAsphalt.into()],
            );
            let steps = (0.6 / dt).round() as usize;
            for _ in 0..steps {
                plant.step(dt, &[800.0]);
            }
            plant.wheels[0].wheel_speed_radps
        };
        let reference = simulate(1e-4);
        let errors: Vec<f64> = [8e-3, 4e-3, 2e-3, 1e-3]
            .iter()
            .map(|dt| (simulate(*dt) - reference).abs())
            .collect();
        assert!(errors[3] < 1e-6, "1 ms error {errors:?}");
        for pair in errors.windows(2) {
            // Fourth order: halving the step cuts the error by ~16; demand at least 8.
            assert!(pair[1] < pair[0] / 8.0, "{errors:?}");
        }
    }
}
