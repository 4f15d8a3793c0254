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
    /// Estimated wheel speed ω̂ (the measured one where the estimator has no wheel state).
    pub wheel_speed_radps: f64,
    /// Slip computed from v̂ and the measured wheel speed.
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
}
