//! The quarter-vehicle braking model (paper eqs. 1–4).

use serde::{Deserialize, Serialize};

use crate::ModelError;

/// Standard gravity used for the normal load `Fz = M·g`.
pub const GRAVITY_MPS2: f64 = 9.81;

/// Parameters of one quarter vehicle: the share of body mass on one wheel, and that wheel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuarterVehicle {
    /// Body mass carried by this wheel, M.
    pub mass_kg: f64,
    /// Total rotational inertia of the wheel (tyre, rim, brake, drive line share), J.
    pub wheel_inertia_kgm2: f64,
    /// Effective rolling radius, R.
    pub wheel_radius_m: f64,
    /// Gravity, g. `Fz = M·g` (flat road, no load transfer, as in the paper).
    #[serde(default = "default_gravity")]
    pub gravity_mps2: f64,
}

fn default_gravity() -> f64 {
    GRAVITY_MPS2
}

impl Default for QuarterVehicle {
    /// Table I of the paper.
    fn default() -> Self {
        Self {
            mass_kg: 275.0,
            wheel_inertia_kgm2: 12.891,
            wheel_radius_m: 0.25,
            gravity_mps2: GRAVITY_MPS2,
        }
    }
}

/// Time derivatives of the quarter-vehicle state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Derivatives {
    /// dv/dt
    pub accel_mps2: f64,
    /// dω/dt
    pub wheel_accel_radps2: f64,
}

impl QuarterVehicle {
    /// Checks that every parameter is finite and positive.
    pub fn validate(&self) -> Result<(), ModelError> {
        for (name, value) in [
            ("mass_kg", self.mass_kg),
            ("wheel_inertia_kgm2", self.wheel_inertia_kgm2),
            ("wheel_radius_m", self.wheel_radius_m),
            ("gravity_mps2", self.gravity_mps2),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ModelError::NonPositive { name, value });
            }
        }
        Ok(())
    }

    /// Normal load on the tyre, Fz = M·g.
    pub fn normal_load_n(&self) -> f64 {
        self.mass_kg * self.gravity_mps2
    }

    /// Eqs. (1)–(3): `M v' = −Fz μ`, `J ω' = R Fz μ − T_b`.
    pub fn derivatives(&self, mu: f64, brake_torque_nm: f64) -> Derivatives {
        let tyre_force_n = self.normal_load_n() * mu;
        Derivatives {
            accel_mps2: -tyre_force_n / self.mass_kg,
            wheel_accel_radps2: (self.wheel_radius_m * tyre_force_n - brake_torque_nm)
                / self.wheel_inertia_kgm2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_one_defaults() {
        let q = QuarterVehicle::default();
        assert_eq!(q.mass_kg, 275.0);
        assert_eq!(q.wheel_inertia_kgm2, 12.891);
        assert_eq!(q.wheel_radius_m, 0.25);
        assert!((q.normal_load_n() - 275.0 * 9.81).abs() < 1e-9);
        q.validate().unwrap();
    }

    #[test]
    fn rejects_nonpositive_parameters() {
        let q = QuarterVehicle {
            mass_kg: -1.0,
            ..QuarterVehicle::default()
        };
        assert!(matches!(
            q.validate(),
            Err(ModelError::NonPositive {
                name: "mass_kg",
                ..
            })
        ));
        let q = QuarterVehicle {
            wheel_radius_m: f64::NAN,
            ..QuarterVehicle::default()
        };
        assert!(q.validate().is_err());
    }

    #[test]
    fn free_rolling_wheel_has_no_torque_balance_error() {
        // With μ = 0 and no brake, nothing accelerates.
        let d = QuarterVehicle::default().derivatives(0.0, 0.0);
        assert_eq!(d.accel_mps2, 0.0);
        assert_eq!(d.wheel_accel_radps2, 0.0);
    }
}
