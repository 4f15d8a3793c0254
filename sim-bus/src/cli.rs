//! The command line of `sim-bus` (clap derive), in the library so that the man page and the
//! shell completions are generated from the very definitions the binary parses (`docgen`).

use std::path::PathBuf;

use canbus::BusSpec;
use clap::{Parser, Subcommand};

// Plain comments on these items, not doc comments: clap would take those as help text.

// `sim-bus`: the whole command line.
#[derive(Debug, Parser)]
#[command(
    name = "sim-bus",
    version,
    about = "Braking quarter-vehicle simulator on CAN (SocketCAN or candump -L log)",
    after_help = "Exit status: 0 on success, and also when stdout's reader goes away (`| head`): \
                  output then stops quietly. 1 for any error, including an output (--bus log:, \
                  --truth) that is the scenario file."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a scenario and send its frames to a bus.
    Run(RunArgs),
    /// List the built-in scenarios.
    List,
    /// Print a built-in scenario's TOML (a starting point for your own).
    Show {
        /// Built-in scenario name.
        name: String,
    },
}

// `sim-bus run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// A built-in scenario name (see `sim-bus list`) or a scenario TOML file.
    #[arg(long, value_name = "NAME|FILE")]
    pub scenario: String,
    /// Where the frames go: can:IFACE, log:PATH or log:- (stdout).
    #[arg(long, value_name = "SPEC")]
    pub bus: BusSpec,
    /// Also write the true state as CSV, one row per frame cycle.
    #[arg(long, value_name = "FILE.csv")]
    pub truth: Option<PathBuf>,
    /// Pace cycles in real time (default on can:IFACE). Log timestamps are then wall-clock.
    #[arg(long, conflicts_with = "fast")]
    pub realtime: bool,
    /// Run as fast as the sink allows (default on log:...), timestamps from a fixed epoch.
    #[arg(long)]
    pub fast: bool,
    /// Override the scenario's seed.
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Interface name written on each log line.
    #[arg(long, value_name = "NAME", default_value = "vcan0")]
    pub log_interface: String,
    /// Send through a car's DBC as this estimatord config maps it (its dbc, wheel, brake,
    /// accel, message and e2e keys) instead of the built-in vehicle.dbc messages.
    #[arg(long, value_name = "FILE.toml")]
    pub vehicle_config: Option<PathBuf>,
}
