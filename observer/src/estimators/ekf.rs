//! An extended Kalman filter on the nonlinear quarter-vehicle model: states (v, ω), input the
//! measured T_b, measurement ω. This is what a practising engineer would reach for instead of
//! the T-S observer: the same model knowledge, with the gain computed online from the
//! linearisation instead of fixed by an LMI.
//!
//! Noise model (continuous, white): friction uncertainty σ_μ = 0.05 enters as process noise
//! on both states (g·σ_μ on v', R·Fz·σ_μ/J on ω') plus the torque noise σ_T = 10 N·m on ω';
//! the measurement noise is σ_ω = 0.1 rad/s. These are the simulator's sensor defaults, not a
//! fit to any scenario.

use nalgebra::{Matrix2, RowVector2, Vector2};

use super::{Estimate, Estimator, GateStep, LowSpeedGate, Measurement, finite_dt};
use crate::slip::slip;
use crate::tyre::{Tyre, TyreModel};
use crate::vehicle::QuarterVehicle;

/// Largest prediction substep, s.
const MAX_SUBSTEP_S: f64 = 0.002;
/// Upper bound on substeps per call.
const MAX_SUBSTEPS: usize = 64;

/// Noise settings of the EKF.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfNoise {
    /// Friction-coefficient uncertainty σ_μ.
    pub mu_std: f64,
    /// Brake-torque noise σ_T, N·m.
    pub torque_std_nm: f64,
    /// Wheel-speed measurement noise σ_ω, rad/s.
    pub wheel_speed_std_radps: f64,
    /// Initial speed uncertainty, m/s.
    pub initial_speed_std_mps: f64,
}

impl Default for EkfNoise {
    fn default() -> Self {
        Self {
            mu_std: 0.05,
            torque_std_nm: 10.0,
            wheel_speed_std_radps: 0.1,
            initial_speed_std_mps: 1.0,
        }
    }
}

/// The EKF for one wheel.
#[derive(Debug, Clone)]
pub struct Ekf {
    vehicle: QuarterVehicle,
    tyre: Tyre,
    noise: EkfNoise,
    /// Continuous process noise intensity.
    q: Matrix2<f64>,
    x: Vector2<f64>,
    p: Matrix2<f64>,
    gate: LowSpeedGate,
    initialised: bool,
}

impl Ekf {
    /// An EKF for a vehicle on an assumed tyre, leaving the model below `min_speed_mps`.
    pub fn new(vehicle: QuarterVehicle, tyre: Tyre, noise: EkfNoise, min_speed_mps: f64) -> Self {
        let g = vehicle.gravity_mps2;
        let w_mu = vehicle.wheel_radius_m * vehicle.normal_load_n() / vehicle.wheel_inertia_kgm2;
        let q_v = (g * noise.mu_std).powi(2);
        let q_w = (w_mu * noise.mu_std).powi(2)
            + (noise.torque_std_nm / vehicle.wheel_inertia_kgm2).powi(2);
        // Friction uncertainty drives both states with opposite signs: fully correlated.
        let q_vw = -(g * noise.mu_std) * (w_mu * noise.mu_std);
        Self {
            vehicle,
            tyre,
            noise,
            q: Matrix2::new(q_v, q_vw, q_vw, q_w),
            x: Vector2::zeros(),
            p: Matrix2::identity(),
            gate: LowSpeedGate::new(min_speed_mps),
            initialised: false,
        }
    }

    fn f(&self, x: &Vector2<f64>, torque_nm: f64) -> Vector2<f64> {
        let lambda = slip(
            x[0],
            x[1],
            self.vehicle.wheel_radius_m,
            self.gate.min_speed_mps,
        );
        let mu = self.tyre.mu(lambda, x[0]);
        let d = self.vehicle.derivatives(mu, torque_nm);
        Vector2::new(d.accel_mps2, d.wheel_accel_radps2)
    }

    fn jacobian(&self, x: &Vector2<f64>, torque_nm: f64) -> Matrix2<f64> {
        let hv = 1e-4 * x[0].abs().max(1.0);
        let hw = 1e-4 * x[1].abs().max(1.0);
        let dv = (self.f(&(x + Vector2::new(hv, 0.0)), torque_nm)
            - self.f(&(x - Vector2::new(hv, 0.0)), torque_nm))
            / (2.0 * hv);
        let dw = (self.f(&(x + Vector2::new(0.0, hw)), torque_nm)
            - self.f(&(x - Vector2::new(0.0, hw)), torque_nm))
            / (2.0 * hw);
        Matrix2::from_columns(&[dv, dw])
    }

    fn estimate(&self) -> Estimate {
        self.gate
            .estimate(self.x[0], self.x[1], self.vehicle.wheel_radius_m)
    }
}

impl Estimator for Ekf {
    fn name(&self) -> &'static str {
        "ekf"
    }

    fn reset(&mut self, m: &Measurement) {
        let omega = super::finite_or(m.wheel_speed_radps, 0.0);
        self.x = Vector2::new(omega * self.vehicle.wheel_radius_m, omega);
        self.p = Matrix2::new(
            self.noise.initial_speed_std_mps.powi(2),
            0.0,
            0.0,
            self.noise.wheel_speed_std_radps.powi(2),
        );
        self.gate.reset(self.x[0]);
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
        match self.gate.update(self.x[0], wheel_linear_mps) {
            GateStep::Low | GateStep::Enter => self.reset(m),
            GateStep::Track => {
                let dt = finite_dt(dt_s);
                let steps = ((dt / MAX_SUBSTEP_S).ceil() as usize).clamp(1, MAX_SUBSTEPS);
                let h = dt / steps as f64;
                // One linearisation per sample for the covariance (second-order transition
                // matrix); the state itself is integrated through the substeps.
                let f = self.jacobian(&self.x, m.brake_torque_nm) * dt;
                let phi = Matrix2::identity() + f + f * f * 0.5;
                for _ in 0..steps {
                    self.x += self.f(&self.x, m.brake_torque_nm) * h;
                }
                self.p = phi * self.p * phi.transpose() + self.q * dt;
                // Measurement update, Joseph form for symmetry and positivity.
                let c = RowVector2::new(0.0, 1.0);
                let r = self.noise.wheel_speed_std_radps.powi(2);
                let s = (c * self.p * c.transpose())[0] + r;
                let k = self.p * c.transpose() / s;
                let innovation = m.wheel_speed_radps - self.x[1];
                self.x += k * innovation;
                let i_kc = Matrix2::identity() - k * c;
                self.p = i_kc * self.p * i_kc.transpose() + k * k.transpose() * r;
                self.p = 0.5 * (self.p + self.p.transpose());
                if !(self.x.iter().chain(self.p.iter()).all(|v| v.is_finite())) {
                    self.reset(m);
                }
            }
        }
        self.estimate()
    }
}
