//! The closed-loop braking run of the paper's Section IV, as pure code.
//!
//! A single quarter vehicle brakes from 33.33 m/s under bang-bang ABS at λ = 0.2 through a
//! first-order actuator; plant and ABS run at 1 kHz on the true slip. The estimators see
//! 100 Hz samples, each the mean over its 10 ms window plus noise: ω with σ = 0.1 rad/s,
//! T_b with σ = 10 N·m and a 5 N·m bias, and an accelerometer with σ = 0.1 m/s² and a
//! 0.05 m/s² bias.

use crate::estimators::{Estimate, Estimator, Measurement};
use crate::plant::{BangBangAbs, Plant};
use crate::sensors::{Sensor, SensorError};
use crate::tyre::Tyre;
use crate::vehicle::QuarterVehicle;

/// How a run is set up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setup {
    /// The road.
    pub tyre: Tyre,
    /// The vehicle.
    pub vehicle: QuarterVehicle,
    /// Speed when the brake comes on, m/s.
    pub initial_speed_mps: f64,
    /// The run ends below this speed, m/s.
    pub stop_speed_mps: f64,
    /// The ABS.
    pub abs: BangBangAbs,
    /// Plant and ABS step, s.
    pub plant_step_s: f64,
    /// Sample period of the sensors, s (a whole number of plant steps).
    pub sample_period_s: f64,
    /// Wheel-speed sensor, rad/s.
    pub wheel_speed: SensorError,
    /// Brake-torque measurement, N·m.
    pub brake_torque: SensorError,
    /// Accelerometer, m/s².
    pub accel: SensorError,
    /// Noise seed.
    pub seed: u64,
    /// Unbraked cruise before the brake comes on, s (0 in the paper).
    pub cruise_s: f64,
}

impl Setup {
    /// The paper's run on `tyre` with the default sensor errors.
    pub fn paper(tyre: Tyre, seed: u64) -> Self {
        Self {
            tyre,
            vehicle: QuarterVehicle::default(),
            initial_speed_mps: 33.33,
            stop_speed_mps: 1.0,
            abs: BangBangAbs::default(),
            plant_step_s: 1e-3,
            sample_period_s: 1e-2,
            wheel_speed: SensorError {
                noise_std: 0.1,
                bias: 0.0,
                gain: 1.0,
            },
            brake_torque: SensorError {
                noise_std: 10.0,
                bias: 5.0,
                gain: 1.0,
            },
            accel: SensorError {
                noise_std: 0.1,
                bias: 0.05,
                gain: 1.0,
            },
            seed,
            cruise_s: 0.0,
        }
    }
}

/// One sensor sample with the truth at the same instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time since the brake came on, s (negative while cruising before it).
    pub time_s: f64,
    /// True body speed.
    pub speed_mps: f64,
    /// True wheel speed.
    pub wheel_speed_radps: f64,
    /// True slip.
    pub slip: f64,
    /// True (actuator-output) brake torque.
    pub brake_torque_nm: f64,
    /// True friction coefficient.
    pub mu: f64,
    /// What the estimators see.
    pub measurement: Measurement,
}

/// Runs the closed loop until the vehicle is below the stop speed (or 60 s).
pub fn simulate(setup: &Setup) -> Vec<Sample> {
    let mut plant = Plant::new(setup.vehicle, setup.initial_speed_mps, &[setup.tyre]);
    let mut omega_sensor = Sensor::new(setup.wheel_speed, setup.seed, 1);
    let mut torque_sensor = Sensor::new(setup.brake_torque, setup.seed, 2);
    let mut accel_sensor = Sensor::new(setup.accel, setup.seed, 3);
    let per_sample = (setup.sample_period_s / setup.plant_step_s)
        .round()
        .max(1.0) as usize;
    let max_steps = (60.0 / setup.plant_step_s) as usize;
    let mut samples = Vec::new();
    // The brake comes on at t = 0; the first sample is the free-rolling state.
    let first = |plant: &Plant, m: Measurement| Sample {
        time_s: 0.0,
        speed_mps: plant.speed_mps,
        wheel_speed_radps: plant.wheels[0].wheel_speed_radps,
        slip: plant.slip(0),
        brake_torque_nm: plant.wheels[0].brake_torque_nm,
        mu: plant.mu(0),
        measurement: m,
    };
    samples.push(first(
        &plant,
        Measurement {
            wheel_speed_radps: omega_sensor.measure(plant.wheels[0].wheel_speed_radps),
            brake_torque_nm: torque_sensor.measure(0.0),
            long_accel_mps2: Some(accel_sensor.measure(0.0)),
        },
    ));
    let cruise_steps = (setup.cruise_s.max(0.0) / setup.plant_step_s).round() as usize;
    let t0 = cruise_steps as f64 * setup.plant_step_s;
    if let Some(first) = samples.first_mut() {
        first.time_s = -t0;
    }
    for step in 1..=max_steps + cruise_steps {
        let braking = step > cruise_steps;
        let command = if braking {
            setup.abs.command(plant.slip(0))
        } else {
            0.0
        };
        plant.step(setup.plant_step_s, &[command]);
        omega_sensor.accumulate(plant.wheels[0].wheel_speed_radps);
        torque_sensor.accumulate(plant.wheels[0].brake_torque_nm);
        accel_sensor.accumulate(plant.accel_mps2());
        if step % per_sample == 0 {
            samples.push(Sample {
                time_s: step as f64 * setup.plant_step_s - t0,
                speed_mps: plant.speed_mps,
                wheel_speed_radps: plant.wheels[0].wheel_speed_radps,
                slip: plant.slip(0),
                brake_torque_nm: plant.wheels[0].brake_torque_nm,
                mu: plant.mu(0),
                measurement: Measurement {
                    wheel_speed_radps: omega_sensor.sample(),
                    brake_torque_nm: torque_sensor.sample(),
                    long_accel_mps2: Some(accel_sensor.sample()),
                },
            });
            if plant.speed_mps < setup.stop_speed_mps {
                break;
            }
        }
    }
    samples
}

/// Runs an estimator over the samples (reset on the first), returning one estimate per sample.
pub fn run_estimator(estimator: &mut impl Estimator, samples: &[Sample]) -> Vec<Estimate> {
    let mut out = Vec::with_capacity(samples.len());
    let mut last_time = None;
    for s in samples {
        let estimate = match last_time {
            None => {
                estimator.reset(&s.measurement);
                estimator.step(0.0, &s.measurement)
            }
            Some(t) => estimator.step(s.time_s - t, &s.measurement),
        };
        last_time = Some(s.time_s);
        out.push(estimate);
    }
    out
}

/// Error statistics of one signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats {
    /// Root mean square error.
    pub rmse: f64,
    /// Largest absolute error.
    pub max_abs: f64,
    /// Error at the last sample (estimate − truth).
    pub final_error: f64,
}

impl ErrorStats {
    /// Statistics of `estimate − truth` over paired series (empty series give zeros).
    pub fn of(
        estimate: impl IntoIterator<Item = f64>,
        truth: impl IntoIterator<Item = f64>,
    ) -> Self {
        let mut n = 0usize;
        let (mut sum_sq, mut max_abs, mut last) = (0.0, 0.0f64, 0.0);
        for (e, t) in estimate.into_iter().zip(truth) {
            let err = e - t;
            sum_sq += err * err;
            max_abs = max_abs.max(err.abs());
            last = err;
            n += 1;
        }
        Self {
            rmse: if n == 0 {
                0.0
            } else {
                (sum_sq / n as f64).sqrt()
            },
            max_abs,
            final_error: last,
        }
    }
}
