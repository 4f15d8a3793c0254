//! The paper's T-S fuzzy observer with estimated premise variables, eq. (16):
//! `x̂' = Σ μ_i(ξ̂) [A_i x̂ + L_i (y − C x̂)] + B2 u`.

use nalgebra::{Matrix2, Vector2};

use super::{Estimate, Estimator, GateStep, LowSpeedGate, Measurement, finite_dt};
use crate::fuzzy::{TsModel, premise_at};
use crate::gains::Gains;
use crate::slip::slip;
use crate::tyre::Tyre;

/// Largest Euler substep as a fraction of the fastest error time constant.
const SUBSTEP_FRACTION: f64 = 0.25;
/// Upper bound on substeps per call, so a long gap cannot cost unbounded CPU.
const MAX_SUBSTEPS: usize = 64;

/// The fuzzy observer for one wheel.
#[derive(Debug, Clone)]
pub struct FuzzyObserver {
    model: TsModel,
    tyre: Tyre,
    gains: [Vector2<f64>; 4],
    /// Largest rate (1/s) of any rule's error dynamics; sets the substep.
    rate_bound: f64,
    state: Vector2<f64>,
    gate: LowSpeedGate,
    initialised: bool,
}

impl FuzzyObserver {
    /// An observer running on designed gains.
    pub fn new(gains: &Gains) -> Self {
        let model = gains.model();
        let l = gains.l.map(|[a, b]| Vector2::new(a, b));
        let rate_bound = (0..4)
            .map(|i| (model.a[i] - l[i] * model.c).norm())
            .fold(1.0, f64::max);
        Self {
            gate: LowSpeedGate::new(model.envelope.speed_min_mps),
            model,
            tyre: gains.tyre,
            gains: l,
            rate_bound,
            state: Vector2::zeros(),
            initialised: false,
        }
    }

    /// The T-S model in use.
    pub fn model(&self) -> &TsModel {
        &self.model
    }

    /// The blended rule matrices Σ μ_i A_i and gains Σ μ_i L_i at the estimated premise.
    fn blend(&self, x: &Vector2<f64>) -> (Matrix2<f64>, Vector2<f64>) {
        let radius = self.model.vehicle.wheel_radius_m;
        let env = &self.model.envelope;
        let slip_hat = slip(x[0], x[1], radius, env.speed_min_mps);
        let premise = premise_at(&self.tyre, &self.model.vehicle, env, slip_hat, x[0]);
        let grades = self.model.memberships(premise);
        let gain = self
            .gains
            .iter()
            .zip(&grades)
            .fold(Vector2::zeros(), |acc, (l, m)| acc + l * *m);
        (self.model.blended(&grades), gain)
    }

    fn estimate(&self) -> Estimate {
        self.gate.estimate(
            self.state[0],
            self.state[1],
            self.model.vehicle.wheel_radius_m,
        )
    }
}

impl Estimator for FuzzyObserver {
    fn name(&self) -> &'static str {
        "fuzzy"
    }

    fn reset(&mut self, m: &Measurement) {
        let omega = super::finite_or(m.wheel_speed_radps, 0.0);
        self.state = Vector2::new(omega * self.model.vehicle.wheel_radius_m, omega);
        self.gate.reset(self.state[0]);
        self.initialised = true;
    }

    fn step(&mut self, dt_s: f64, m: &Measurement) -> Estimate {
        if !self.initialised || !m.is_finite() {
            if !self.initialised {
                self.reset(m);
            }
            return self.estimate();
        }
        if self.gate_tracks(m) {
            self.track(dt_s, m);
        }
        self.estimate()
    }

    fn reset_and_estimate(&mut self, m: &Measurement) -> Estimate {
        self.reset(m);
        if !m.is_finite() {
            return self.estimate();
        }
        // `step` by 0 s from the reset state leaves that state as it is, so the blend (two
        // `exp` of the tyre model) is skipped: each Euler substep adds dx·0, which is ±0 where
        // dx is finite (x + ±0 = x for any x but −0.0) and NaN otherwise, and a state gone NaN
        // is reset to the same reset state. Only a −0.0 in the state (ω = −0.0) could come
        // out +0.0: that takes the full step.
        if self.gate_tracks(m) && self.state.iter().any(|x| *x == 0.0 && x.is_sign_negative()) {
            self.track(0.0, m);
        }
        self.estimate()
    }
}

impl FuzzyObserver {
    /// Passes the wheel's reading through the low-speed gate. Outside the model's envelope, or
    /// just back in it, the state follows the wheel (on entry the clean re-initialisation
    /// v̂ = R·ω, ω̂ = ω) and this is false; true where the model is to track.
    fn gate_tracks(&mut self, m: &Measurement) -> bool {
        let wheel_linear_mps = m.wheel_speed_radps * self.model.vehicle.wheel_radius_m;
        match self.gate.update(self.state[0], wheel_linear_mps) {
            GateStep::Low | GateStep::Enter => {
                self.state = Vector2::new(wheel_linear_mps.max(0.0), m.wheel_speed_radps);
                false
            }
            GateStep::Track => true,
        }
    }

    /// Integrates the model over `dt_s` (the `Track` regime of a step).
    fn track(&mut self, dt_s: f64, m: &Measurement) {
        let dt_s = finite_dt(dt_s);
        let steps =
            ((dt_s * self.rate_bound / SUBSTEP_FRACTION).ceil() as usize).clamp(1, MAX_SUBSTEPS);
        let h = dt_s / steps as f64;
        // The memberships are held over the sample (they move with v̂ and λ̂, slowly
        // against 10 ms); the error dynamics are then linear and the Euler substeps
        // only resolve the fast ω̂ error poles.
        let (a, l) = self.blend(&self.state);
        let forced = l * m.wheel_speed_radps + self.model.b2 * m.brake_torque_nm;
        for _ in 0..steps {
            let dx = a * self.state - l * self.state[1] + forced;
            self.state += dx * h;
        }
        if !self.state.iter().all(|x| x.is_finite()) {
            self.reset(m);
        }
    }
}
