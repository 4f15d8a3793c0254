//! The exact 4-rule Takagi–Sugeno model of the quarter vehicle (eqs. 9–14), by sector nonlinearity.
//!
//! With f_v = μ/v and f_ω = μ/ω, the braking dynamics are `x' = A(f_v, f_ω) x + B1 w + B2 u` with
//! `A = diag(−Fz/M · f_v, R Fz/J · f_ω)`. Over an operating envelope (a slip range and a speed
//! range) both premises are bounded, and the model is exactly the membership-weighted sum of the
//! four corner models A_1..A_4.

use nalgebra::{Matrix2, RowVector2, Vector2};
use serde::{Deserialize, Serialize};

use crate::ModelError;
use crate::tyre::TyreModel;
use crate::vehicle::QuarterVehicle;

/// The region of (slip, speed) over which the sector bounds are computed and the observer's
/// premise variables are clamped.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Envelope {
    /// Smallest slip. Must be > 0 for a feasible design: slip 0 gives f_v,min = 0.
    pub slip_min: f64,
    /// Largest slip, < 1.
    pub slip_max: f64,
    /// Lowest speed, m/s. Below it the observer leaves the model (low-speed mode).
    pub speed_min_mps: f64,
    /// Highest speed, m/s.
    pub speed_max_mps: f64,
}

impl Default for Envelope {
    fn default() -> Self {
        Self {
            slip_min: 0.02,
            slip_max: 0.30,
            speed_min_mps: 1.5,
            speed_max_mps: 34.0,
        }
    }
}

impl Envelope {
    /// Checks 0 ≤ slip_min < slip_max < 1 and 0 < speed_min < speed_max, all finite.
    pub fn validate(&self) -> Result<(), ModelError> {
        let ok = self.slip_min.is_finite()
            && self.slip_max.is_finite()
            && self.speed_min_mps.is_finite()
            && self.speed_max_mps.is_finite()
            && 0.0 <= self.slip_min
            && self.slip_min < self.slip_max
            && self.slip_max < 1.0
            && 0.0 < self.speed_min_mps
            && self.speed_min_mps < self.speed_max_mps;
        if ok {
            Ok(())
        } else {
            Err(ModelError::InvalidEnvelope(*self))
        }
    }

    /// Clamps a slip into the envelope.
    pub fn clamp_slip(&self, slip: f64) -> f64 {
        if slip.is_nan() {
            return self.slip_min;
        }
        slip.clamp(self.slip_min, self.slip_max)
    }

    /// Clamps a speed into the envelope.
    pub fn clamp_speed(&self, speed_mps: f64) -> f64 {
        if speed_mps.is_nan() {
            return self.speed_min_mps;
        }
        speed_mps.clamp(self.speed_min_mps, self.speed_max_mps)
    }
}

/// Bounds of the two premise variables over an envelope.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SectorBounds {
    /// min μ/v, 1/m·s.
    pub fv_min: f64,
    /// max μ/v.
    pub fv_max: f64,
    /// min μ/ω, s/rad.
    pub fw_min: f64,
    /// max μ/ω.
    pub fw_max: f64,
}

/// Premise variables ξ = (f_v, f_ω).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Premise {
    /// ξ1 = μ/v
    pub fv: f64,
    /// ξ2 = μ/ω
    pub fw: f64,
}

/// Grid resolution of the sector-bound search (slip × speed).
const GRID_SLIP: usize = 600;
const GRID_SPEED: usize = 60;

/// The premise variables at a state, with the state clamped into the envelope first so that
/// the premise always lies inside the sector bounds computed over the same envelope.
pub fn premise_at(
    tyre: &impl TyreModel,
    vehicle: &QuarterVehicle,
    envelope: &Envelope,
    slip: f64,
    speed_mps: f64,
) -> Premise {
    let slip = envelope.clamp_slip(slip);
    let speed_mps = envelope.clamp_speed(speed_mps);
    let mu = tyre.mu(slip, speed_mps);
    let wheel_speed_radps = speed_mps * (1.0 - slip) / vehicle.wheel_radius_m;
    Premise {
        fv: mu / speed_mps,
        fw: mu / wheel_speed_radps,
    }
}

/// Computes the sector bounds of f_v and f_ω over `envelope` on a dense grid (endpoints
/// included). Both functions are monotone in speed at fixed slip for the supported tyres, and
/// the slip axis is sampled finely enough to catch the friction peak.
pub fn sector_bounds(
    tyre: &impl TyreModel,
    vehicle: &QuarterVehicle,
    envelope: &Envelope,
) -> Result<SectorBounds, ModelError> {
    envelope.validate()?;
    vehicle.validate()?;
    let mut b = SectorBounds {
        fv_min: f64::INFINITY,
        fv_max: f64::NEG_INFINITY,
        fw_min: f64::INFINITY,
        fw_max: f64::NEG_INFINITY,
    };
    for i in 0..=GRID_SLIP {
        let slip = envelope.slip_min
            + (envelope.slip_max - envelope.slip_min) * i as f64 / GRID_SLIP as f64;
        for j in 0..=GRID_SPEED {
            let v = envelope.speed_min_mps
                + (envelope.speed_max_mps - envelope.speed_min_mps) * j as f64 / GRID_SPEED as f64;
            let p = premise_at(tyre, vehicle, envelope, slip, v);
            b.fv_min = b.fv_min.min(p.fv);
            b.fv_max = b.fv_max.max(p.fv);
            b.fw_min = b.fw_min.min(p.fw);
            b.fw_max = b.fw_max.max(p.fw);
        }
    }
    let finite = [b.fv_min, b.fv_max, b.fw_min, b.fw_max]
        .iter()
        .all(|x| x.is_finite());
    if !finite || b.fv_max <= b.fv_min || b.fw_max <= b.fw_min {
        return Err(ModelError::DegenerateBounds(b));
    }
    Ok(b)
}

/// The T-S fuzzy model (14): four rules sharing B1, B2 and C.
#[derive(Debug, Clone, PartialEq)]
pub struct TsModel {
    /// The vehicle it was built for.
    pub vehicle: QuarterVehicle,
    /// The envelope it is exact over.
    pub envelope: Envelope,
    /// Premise bounds.
    pub bounds: SectorBounds,
    /// Rule matrices, in the paper's order: (f_v,max, f_ω,max), (max, min), (min, max), (min, min).
    pub a: [Matrix2<f64>; 4],
    /// Friction-uncertainty input, `[−Fz/M, R Fz/J]ᵀ`.
    pub b1: Vector2<f64>,
    /// Brake-torque input, `[0, −1/J]ᵀ`.
    pub b2: Vector2<f64>,
    /// Measured output: the wheel speed, `C = [0 1]`.
    pub c: RowVector2<f64>,
}

impl TsModel {
    /// Builds the model for a tyre, vehicle and envelope.
    pub fn new(
        tyre: &impl TyreModel,
        vehicle: QuarterVehicle,
        envelope: Envelope,
    ) -> Result<Self, ModelError> {
        let bounds = sector_bounds(tyre, &vehicle, &envelope)?;
        Ok(Self::from_bounds(vehicle, envelope, bounds))
    }

    /// Builds the model from known bounds (for example from a gains file).
    pub fn from_bounds(vehicle: QuarterVehicle, envelope: Envelope, bounds: SectorBounds) -> Self {
        let a = |fv: f64, fw: f64| Self::system_matrix(&vehicle, fv, fw);
        Self {
            vehicle,
            envelope,
            bounds,
            a: [
                a(bounds.fv_max, bounds.fw_max),
                a(bounds.fv_max, bounds.fw_min),
                a(bounds.fv_min, bounds.fw_max),
                a(bounds.fv_min, bounds.fw_min),
            ],
            b1: Vector2::new(
                -vehicle.normal_load_n() / vehicle.mass_kg,
                vehicle.wheel_radius_m * vehicle.normal_load_n() / vehicle.wheel_inertia_kgm2,
            ),
            b2: Vector2::new(0.0, -1.0 / vehicle.wheel_inertia_kgm2),
            c: RowVector2::new(0.0, 1.0),
        }
    }

    /// `A(f_v, f_ω)` of eq. (9).
    pub fn system_matrix(vehicle: &QuarterVehicle, fv: f64, fw: f64) -> Matrix2<f64> {
        let fz = vehicle.normal_load_n();
        Matrix2::new(
            -fz / vehicle.mass_kg * fv,
            0.0,
            0.0,
            vehicle.wheel_radius_m * fz / vehicle.wheel_inertia_kgm2 * fw,
        )
    }

    /// Membership grades μ_1..μ_4 (eqs. 11, 13, 14) of a premise, clamped into the bounds so that
    /// every grade is in [0, 1] and they sum to 1.
    pub fn memberships(&self, premise: Premise) -> [f64; 4] {
        let b = &self.bounds;
        let m1 = grade(premise.fv, b.fv_min, b.fv_max);
        let n1 = grade(premise.fw, b.fw_min, b.fw_max);
        let (m2, n2) = (1.0 - m1, 1.0 - n1);
        [m1 * n1, m1 * n2, m2 * n1, m2 * n2]
    }

    /// Σ μ_i A_i.
    pub fn blended(&self, memberships: &[f64; 4]) -> Matrix2<f64> {
        self.a
            .iter()
            .zip(memberships)
            .fold(Matrix2::zeros(), |acc, (a, m)| acc + a * *m)
    }
}

/// Grade of the "max" set: (ξ − min)/(max − min), clamped to [0, 1]. NaN counts as the minimum.
fn grade(x: f64, min: f64, max: f64) -> f64 {
    let g = (x - min) / (max - min);
    if g.is_nan() { 0.0 } else { g.clamp(0.0, 1.0) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tyre::{Surface, Tyre};
    use proptest::prelude::*;

    fn model(surface: Surface) -> (Tyre, TsModel) {
        let tyre = Tyre::from(surface);
        let m = TsModel::new(&tyre, QuarterVehicle::default(), Envelope::default()).unwrap();
        (tyre, m)
    }

    #[test]
    fn zero_slip_envelope_gives_zero_fv_min() {
        let tyre = Tyre::from(Surface::DryAsphalt);
        let env = Envelope {
            slip_min: 0.0,
            ..Envelope::default()
        };
        let b = sector_bounds(&tyre, &QuarterVehicle::default(), &env).unwrap();
        assert_eq!(b.fv_min, 0.0);
    }

    #[test]
    fn invalid_envelopes_are_errors() {
        let tyre = Tyre::from(Surface::DryAsphalt);
        for env in [
            Envelope {
                slip_max: 1.0,
                ..Envelope::default()
            },
            Envelope {
                speed_min_mps: 0.0,
                ..Envelope::default()
            },
            Envelope {
                slip_min: 0.4,
                ..Envelope::default()
            },
        ] {
            assert!(matches!(
                sector_bounds(&tyre, &QuarterVehicle::default(), &env),
                Err(ModelError::InvalidEnvelope(_))
            ));
        }
    }

    #[test]
    fn rule_order_follows_the_paper() {
        let (_, m) = model(Surface::DryAsphalt);
        let b = m.bounds;
        let v = QuarterVehicle::default();
        assert_eq!(m.a[0], TsModel::system_matrix(&v, b.fv_max, b.fw_max));
        assert_eq!(m.a[1], TsModel::system_matrix(&v, b.fv_max, b.fw_min));
        assert_eq!(m.a[2], TsModel::system_matrix(&v, b.fv_min, b.fw_max));
        assert_eq!(m.a[3], TsModel::system_matrix(&v, b.fv_min, b.fw_min));
    }

    proptest! {
        /// The defining property of the sector-nonlinearity model: inside the envelope the
        /// blended model *is* the nonlinear right-hand side, and the grades are a partition of 1.
        #[test]
        fn blended_model_equals_nonlinear_rhs(
            slip in 0.02f64..=0.30,
            v in 1.5f64..=34.0,
            torque in -500.0f64..2000.0,
            surface in prop::sample::select(Surface::ALL.to_vec()),
        ) {
            let (tyre, m) = model(surface);
            let veh = m.vehicle;
            let omega = v * (1.0 - slip) / veh.wheel_radius_m;
            let p = premise_at(&tyre, &veh, &m.envelope, slip, v);
            let grades = m.memberships(p);
            prop_assert!(grades.iter().all(|g| *g >= 0.0 && *g <= 1.0));
            prop_assert!((grades.iter().sum::<f64>() - 1.0).abs() < 1e-12);

            let x = Vector2::new(v, omega);
            let fuzzy = m.blended(&grades) * x + m.b2 * torque;
            let mu = tyre.mu(slip, v);
            let d = veh.derivatives(mu, torque);
            prop_assert!((fuzzy[0] - d.accel_mps2).abs() < 1e-9 * (1.0 + d.accel_mps2.abs()));
            prop_assert!((fuzzy[1] - d.wheel_accel_radps2).abs() < 1e-9 * (1.0 + d.wheel_accel_radps2.abs()));
        }

        #[test]
        fn memberships_partition_unity_for_any_premise(fv in -1e3f64..1e3, fw in -1e3f64..1e3) {
            let (_, m) = model(Surface::WetCobblestone);
            let g = m.memberships(Premise { fv, fw });
            prop_assert!(g.iter().all(|x| (0.0..=1.0).contains(x)));
            prop_assert!((g.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }
}
