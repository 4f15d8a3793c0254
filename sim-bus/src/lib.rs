//! The companion simulator of estimatord: a braking vehicle on the CAN bus.
//!
//! It runs the observer core's closed-loop plant (one body on one to four quarter-vehicle
//! wheels, each on its own road, bang-bang ABS through a first-order actuator, RK4 at 1 ms),
//! samples the wheel speeds, brake pressures and body acceleration through the core's sensor
//! models (window mean + gain + bias + noise, 100 Hz), and encodes them through the same
//! `vehicle.dbc` codec and E2E protection the daemon decodes with, with faults injected as the
//! scenario says; or, with [`vehicle_config`] (`sim-bus run --vehicle-config`), through a
//! car's own DBC, signal names, units, periods and E2E profiles as an estimatord config maps
//! them. It never depends on the daemon.
//!
//! The library is the pure part: [`Scenario`] (TOML, validated, see [`scenario`] for every
//! key) and [`Simulation`], which yields one [`Cycle`] of frames and truth per sensor period
//! with no clock and no I/O. [`drive`] is the thin async shell around it: it paces cycles (or
//! not) into any `canbus` sink and writes the truth CSV ([`truth`]); the `sim-bus` binary only
//! parses flags ([`cli`], here so that its man page and completions are generated from it), opens
//! the sink and calls it.
//!
//! ```
//! let scenario = sim_bus::Scenario::builtin("dry-asphalt").ok_or("missing")??;
//! let mut sim = sim_bus::Simulation::new(&scenario)?;
//! let cycle = sim.next_cycle()?.ok_or("ended")?;
//! assert_eq!(cycle.timestamp.as_micros(), sim_bus::DEFAULT_EPOCH_US + 10_000);
//! assert_eq!(cycle.frames.len(), 3); // WheelSpeedsFront, BrakePressuresFront, VehicleAccel
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

pub mod cli;
pub mod drive;
pub mod scenario;
pub mod sim;
pub mod truth;
pub mod vehicle_config;

pub use scenario::{
    BUILTIN, ControllerKind, DriveSpec, Fault, FaultKind, MessageName, MotionSpec, Road,
    RoadChange, Scenario, ScenarioError, WheelPos,
};
pub use sim::{Cycle, DEFAULT_EPOCH_US, EndReason, SimError, Simulation, TruthRow, WheelTruth};
pub use vehicle_config::{VehicleConfig, VehicleConfigError};
