//! Every accuracy and timing bound of the end-to-end tests, in one place, with where each
//! number comes from. The bounds are derived from the simulator's default sensor errors and
//! the vehicle's physics (sim-bus README, "Sensors"; paper Table I), not from what the
//! daemon happens to achieve, so they stay valid whichever estimator drives `VehicleSpeed`.
//!
//! The error of any speed estimate during a stop has two parts:
//!
//! 1. **An instantaneous floor** ([`floor_mps`]): what the wheel-speed sensor itself leaves.
//!    R·σ_ω of noise (4σ covers every sample of a run), the 10 ms anti-alias window, whose
//!    mean lags the truth at the window's end by half a period at the hardest deceleration
//!    (μ_peak·g, μ_peak ≈ 1.2 on dry asphalt), and half an LSB of `VehicleSpeed`. Tripled.
//! 2. **A drift** ([`drift_rate_mps2`]): between the wheel samples the speed can only be
//!    propagated with a deceleration, from the accelerometer (bias 0.05 m/s²) or from the
//!    brake torque balance (pressure bias 0.25 bar = 5 N·m at K_b = 20 N·m/bar, i.e. a tyre
//!    force error of 5/R N and a deceleration error of 5/(R·M) m/s²). Dead reckoning on both,
//!    with the biases the same way, drifts at most at their sum; ×1.25.
//!
//! Over a braking phase of T seconds that gives a max error of floor + rate·T and, since a
//! linear drift over [0, T] has an RMS of rate·T/√3, an RMSE of floor/2 + rate·T/√3.
//!
//! 3. **What nobody can know at the start**: a daemon that joins a stop already under way
//!    (`late-join`) first sees a wheel that already slips, R·ω = (1 − λ)·v, and no sensor
//!    measures v itself. Near the friction peak, where the ABS holds the slip, the tyre
//!    force hardly depends on λ, so that gap need not become observable at all. Both bounds
//!    therefore add the initial gap max_w |v − R·ω_w| at the first frame, taken from the
//!    truth (0 for every run that starts from free rolling). The estimate may keep its
//!    starting error; it must not get worse than that plus the budget.
//!
//! What this rejects: no slip compensation at all (v̂ = R·ω) is off by λ·v, 6.7 m/s at the
//! start of the paper's stops (λ = 0.2, 33.3 m/s), against a bound of about 1 m/s on dry
//! asphalt and 2 m/s on wet cobblestone; a frozen or diverging estimate reaches the whole
//! speed; a unit slip (km/h) is off by a factor 3.6. An estimator that only knows the dry
//! asphalt tyre curve and leans on it on another road is not covered by the budget either:
//! coping with an unknown road is exactly what the estimator has to do.

/// Wheel rolling radius R, m (paper Table I; the daemon's example config).
pub const WHEEL_RADIUS_M: f64 = 0.25;
/// Body mass per wheel M, kg (paper Table I).
pub const MASS_KG: f64 = 275.0;
/// g, m/s².
pub const GRAVITY_MPS2: f64 = 9.81;
/// Highest friction coefficient of the presets (dry asphalt's Burckhardt peak).
pub const MU_PEAK: f64 = 1.2;
/// sim-bus default wheel-speed noise std, rad/s.
pub const WHEEL_SPEED_NOISE_RADPS: f64 = 0.1;
/// sim-bus default sensor period, s (100 Hz, each sample a 10 ms window mean).
pub const SENSOR_PERIOD_S: f64 = 0.01;
/// Resolution of `VehicleSpeed` in vehicle.dbc, m/s.
pub const SPEED_LSB_MPS: f64 = 0.01;
/// sim-bus default accelerometer bias, m/s².
pub const ACCEL_BIAS_MPS2: f64 = 0.05;
/// sim-bus default brake pressure bias (0.25 bar) times the default K_b (20 N·m/bar), N·m.
pub const TORQUE_BIAS_NM: f64 = 5.0;

/// The instantaneous error floor, m/s: 3 × (4·R·σ_ω + μ_peak·g·T_s/2 + LSB/2) ≈ 0.49 m/s.
pub fn floor_mps() -> f64 {
    let noise = 4.0 * WHEEL_RADIUS_M * WHEEL_SPEED_NOISE_RADPS;
    let window_lag = MU_PEAK * GRAVITY_MPS2 * SENSOR_PERIOD_S / 2.0;
    3.0 * (noise + window_lag + SPEED_LSB_MPS / 2.0)
}

/// The drift budget, m/s²: 1.25 × (accel bias + T_b bias / (R·M)) ≈ 0.15 m/s².
pub fn drift_rate_mps2() -> f64 {
    1.25 * (ACCEL_BIAS_MPS2 + TORQUE_BIAS_NM / (WHEEL_RADIUS_M * MASS_KG))
}

/// Largest allowed |VehicleSpeed − v| over a scored braking phase of `braking_s` seconds.
pub fn max_error_mps(braking_s: f64) -> f64 {
    floor_mps() + drift_rate_mps2() * braking_s
}

/// Largest allowed RMS of VehicleSpeed − v over a scored braking phase of `braking_s` seconds.
pub fn rmse_mps(braking_s: f64) -> f64 {
    floor_mps() / 2.0 + drift_rate_mps2() * braking_s / 3.0_f64.sqrt()
}

/// A true brake torque above this marks the start of the braking phase that is scored, N·m.
pub const BRAKING_TORQUE_NM: f64 = 1.0;

/// The daemon's default wheel timeout, µs: 5 periods of the DBC's 10 ms wheel-speed message
/// (`wheel_timeout_ms` unset in report/eval.toml).
pub const WHEEL_TIMEOUT_US: u64 = 50_000;

/// A dropped wheel must be marked invalid at the latest this long after its last frame, µs:
/// the timeout, plus one cycle for the first frame that notices it.
pub const INVALID_AFTER_US: u64 = WHEEL_TIMEOUT_US + 10_000;

/// Live (SocketCAN) and replayed estimates of the same input frames must agree to within
/// this, m/s: half an LSB, i.e. the same raw value. The pipeline is deterministic and gets
/// the same frames with the same kernel timestamps either way.
pub const LIVE_REPLAY_TOLERANCE_MPS: f64 = SPEED_LSB_MPS / 2.0;

/// Live estimates a replay cannot reproduce: the live daemon's 10 ms timer sends a set as
/// soon as a wheel times out between frames. Each of the four wheels can time out twice in a
/// run (never seen at start, and after the last frame), hence 8; [`crate::checks`] adds one
/// for every gap longer than the wheel timeout in a wheel message's recorded frames.
pub const MAX_LIVE_TIMER_SETS: usize = 8;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_budget_is_what_the_docs_say() {
        assert!((floor_mps() - 0.50).abs() < 0.01, "{}", floor_mps());
        assert!((drift_rate_mps2() - 0.153).abs() < 0.001);
        // Paper scenario 1 (3.2 s): about 1 m/s max, 0.5 m/s RMSE; 6.7 m/s must fail.
        assert!(max_error_mps(3.18) < 1.0 && rmse_mps(3.18) < 0.6);
        assert!(max_error_mps(9.77) < 0.2 * 33.33);
    }
}
