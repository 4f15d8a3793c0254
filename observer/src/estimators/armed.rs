//! Arming a per-wheel estimator on brake application.
//!
//! The paper's observers are braking observers: each starts from `v̂ = R·ω` when the brake
//! comes on (how the paper and the measurements in this project run them). While the wheel is
//! unbraked it rolls freely, so `R·ω` *is* the speed and the estimator is held there; it is
//! armed from that state at brake onset and stays armed until the brake has been off for
//! `release_s` (longer than an ABS release phase), so ABS cycling does not re-arm it.

use super::{Estimate, Estimator, Measurement, Mode};

/// Default torque above which a wheel counts as braked, N·m.
pub const DEFAULT_BRAKED_TORQUE_NM: f64 = 30.0;
/// Default time the brake must be off before the estimator disarms, s.
pub const DEFAULT_RELEASE_S: f64 = 1.0;

/// An estimator that runs only while its wheel is braked.
#[derive(Debug, Clone)]
pub struct BrakeArmed<E> {
    inner: E,
    braked_torque_nm: f64,
    release_s: f64,
    armed: bool,
    unbraked_for_s: f64,
}

impl<E: Estimator> BrakeArmed<E> {
    /// Wraps `inner` with the default thresholds.
    pub fn new(inner: E) -> Self {
        Self::with_thresholds(inner, DEFAULT_BRAKED_TORQUE_NM, DEFAULT_RELEASE_S)
    }

    /// Wraps `inner` with explicit thresholds.
    pub fn with_thresholds(inner: E, braked_torque_nm: f64, release_s: f64) -> Self {
        Self {
            inner,
            braked_torque_nm,
            release_s,
            armed: false,
            unbraked_for_s: 0.0,
        }
    }

    /// True while braking (the inner estimator is integrating).
    pub fn is_armed(&self) -> bool {
        self.armed
    }

    /// The wrapped estimator.
    pub fn inner(&self) -> &E {
        &self.inner
    }
}

impl<E: Estimator> Estimator for BrakeArmed<E> {
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    fn reset(&mut self, m: &Measurement) {
        self.armed = false;
        self.unbraked_for_s = 0.0;
        self.inner.reset(m);
    }

    fn step(&mut self, dt_s: f64, m: &Measurement) -> Estimate {
        let braked = m.brake_torque_nm >= self.braked_torque_nm;
        if braked {
            self.unbraked_for_s = 0.0;
            if !self.armed {
                self.armed = true;
                return self.inner.reset_and_estimate(m);
            }
        } else if self.armed {
            self.unbraked_for_s += if dt_s.is_finite() { dt_s.max(0.0) } else { 0.0 };
            if self.unbraked_for_s >= self.release_s {
                self.armed = false;
            }
        }
        if self.armed {
            self.inner.step(dt_s, m)
        } else {
            // Free rolling: the wheel is the speed.
            let mut e = self.inner.reset_and_estimate(m);
            if e.mode == Mode::Tracking {
                e.slip = 0.0;
            }
            e
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimators::LinearObserver;
    use crate::vehicle::QuarterVehicle;

    fn m(omega: f64, torque: f64) -> Measurement {
        Measurement {
            wheel_speed_radps: omega,
            brake_torque_nm: torque,
            long_accel_mps2: None,
        }
    }

    #[test]
    fn held_at_the_wheel_until_braked_then_integrates() {
        let mut e = BrakeArmed::new(LinearObserver::new(QuarterVehicle::default(), 1.5));
        // A 5 N·m torque offset while cruising does not accumulate.
        for _ in 0..500 {
            let est = e.step(0.01, &m(100.0, 5.0));
            assert_eq!(est.speed_mps, 25.0);
        }
        assert!(!e.is_armed());
        let est = e.step(0.01, &m(100.0, 500.0));
        assert!(e.is_armed());
        assert_eq!(est.speed_mps, 25.0);
        // 500 N·m for 10 ms at constant ω: v̂ falls by T·dt/(R·M) = 5/68.75.
        let est = e.step(0.01, &m(100.0, 500.0));
        assert!((est.speed_mps - (25.0 - 5.0 / 68.75)).abs() < 1e-9);
        // A short release (ABS) keeps it armed; a long one disarms.
        for _ in 0..50 {
            e.step(0.01, &m(99.0, 0.0));
        }
        assert!(e.is_armed());
        for _ in 0..60 {
            e.step(0.01, &m(99.0, 0.0));
        }
        assert!(!e.is_armed());
    }
}
