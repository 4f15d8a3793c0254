//! estimatord, the daemon: it reads wheel speeds, brake pressures and acceleration off a
//! CAN bus (SocketCAN, or a `candump -L` log), runs one velocity observer per wheel from the
//! `observer` core, and sends the fused vehicle speed, per-wheel speeds and slips and a
//! status back on the bus, every signal defined by the `dbc` crate's database.
//!
//! The layers, outside in: [`cli`] (clap, opens transports) → [`service::run`] (the async
//! loop: timers, watchdog, bus-fault backoff, shutdown), or for a replay of files
//! [`replay::run_jobs`] (a synchronous loop per log) → [`Pipeline`] (sans-IO: one frame
//! in, output frames out, time passed in). The [`Setup`] loaded from a [`Config`] resolves
//! every role to a DBC signal once, at start.
//!
//! Features: `design` (default) adds `estimatord design`, the LMI gain design, which links
//! BLAS/LAPACK; without it the daemon runs on gains designed elsewhere.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

pub mod calibration;
pub mod cli;
pub mod config;
pub mod logging;
pub mod mapping;
pub mod notify;
pub mod pipeline;
pub mod replay;
pub mod service;
pub mod setup;
pub mod timing;

pub use config::{Config, ConfigError, Fusion, WheelName};
pub use mapping::{Mapping, MappingError};
pub use pipeline::{
    Counters, Pipeline, RejectReason, StatusMode, VehicleSpeedEstimate, WheelEstimate,
};
pub use service::{RunError, RunOptions, RunReport, RunStats, run};
pub use setup::{Setup, SetupError};
