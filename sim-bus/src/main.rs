//! `sim-bus`: the thin async shell around [`sim_bus::Simulation`].
//!
//! It resolves the scenario, opens the `canbus` sink named by `--bus`, and moves cycles from
//! the simulation to the sink: paced by a tokio interval in real time (the default on
//! `can:IFACE`), or as fast as the sink takes them with synthetic timestamps from a fixed epoch
//! (the default on `log:PATH` / `log:-`, byte-identical for the same scenario and seed).

use std::fs::File;
use std::io::{BufWriter, IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use canbus::transport::{BusError, FrameSink, SinkOptions, open_sink};
use canbus::{BusSpec, Timestamp};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use sim_bus::{BUILTIN, DEFAULT_EPOCH_US, EndReason, Scenario, Simulation, truth};

#[derive(Debug, Parser)]
#[command(
    name = "sim-bus",
    version,
    about = "Braking quarter-vehicle simulator on CAN (SocketCAN or candump -L log)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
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

#[derive(Debug, clap::Args)]
struct RunArgs {
    /// A built-in scenario name (see `sim-bus list`) or a scenario TOML file.
    #[arg(long, value_name = "NAME|FILE")]
    scenario: String,
    /// Where the frames go: can:IFACE, log:PATH or log:- (stdout).
    #[arg(long, value_name = "SPEC")]
    bus: BusSpec,
    /// Also write the true state as CSV, one row per frame cycle.
    #[arg(long, value_name = "FILE.csv")]
    truth: Option<PathBuf>,
    /// Pace cycles in real time (default on can:IFACE). Log timestamps are then wall-clock.
    #[arg(long, conflicts_with = "fast")]
    realtime: bool,
    /// Run as fast as the sink allows (default on log:...), timestamps from a fixed epoch.
    #[arg(long)]
    fast: bool,
    /// Override the scenario's seed.
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// Interface name written on each log line.
    #[arg(long, value_name = "NAME", default_value = "vcan0")]
    log_interface: String,
}

fn main() -> ExitCode {
    match run_cli(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sim-bus: {}", describe(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes on one line, skipping a cause its parent already quotes.
fn describe(e: &anyhow::Error) -> String {
    let mut text = String::new();
    let mut previous = String::new();
    for cause in e.chain() {
        let message = cause.to_string();
        if !previous.contains(&message) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&message);
        }
        previous = message;
    }
    text
}

fn run_cli(cli: Cli) -> Result<()> {
    match cli.command {
        Command::List => {
            let mut out = std::io::stdout().lock();
            for (name, text) in BUILTIN {
                let scenario = Scenario::from_toml_str(text, &format!("built-in:{name}"))?;
                writeln!(out, "{name:<16} {}", scenario.description)?;
            }
            Ok(())
        }
        Command::Show { name } => match BUILTIN.iter().find(|(n, _)| *n == name) {
            Some((_, text)) => {
                std::io::stdout().write_all(text.as_bytes())?;
                Ok(())
            }
            None => bail!("no built-in scenario named {name:?} (see `sim-bus list`)"),
        },
        Command::Run(args) => {
            let runtime = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .context("start the tokio runtime")?;
            runtime.block_on(run(args))
        }
    }
}

async fn run(args: RunArgs) -> Result<()> {
    let mut scenario = Scenario::resolve(&args.scenario)?;
    if let Some(seed) = args.seed {
        scenario.seed = seed;
    }
    let realtime = match (&args.bus, args.realtime, args.fast) {
        (_, true, _) => true,
        (_, _, true) => false,
        (BusSpec::Can(_), _, _) => true,
        (BusSpec::Log(_), _, _) => false,
    };
    let epoch_us = if realtime {
        Timestamp::now().as_micros()
    } else {
        DEFAULT_EPOCH_US
    };
    let mut sim = Simulation::with_epoch(&scenario, epoch_us)?;
    let mut truth_out = match &args.truth {
        Some(path) => {
            let file = File::create(path)
                .with_context(|| format!("create truth file {}", path.display()))?;
            let mut w = BufWriter::new(file);
            writeln!(w, "{}", truth::header(&sim.wheel_positions()))?;
            Some(w)
        }
        None => None,
    };
    let options = SinkOptions {
        log_interface: args.log_interface.clone(),
    };
    let mut sink = open_sink(&args.bus, &options)
        .await
        .with_context(|| format!("open {}", args.bus))?;

    let progress = (!realtime && std::io::stderr().is_terminal()).then(|| {
        let bar = ProgressBar::new((scenario.initial_speed_mps * 100.0) as u64);
        bar.set_style(
            ProgressStyle::with_template("{spinner} {msg} [{bar:40}] {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar
    });

    let mut interval = tokio::time::interval(Duration::from_micros(sim.period_us()));
    // After a stall, keep the period rather than sending a burst of late cycles.
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let shutdown = tokio::signal::ctrl_c();
    tokio::pin!(shutdown);
    let mut frames_sent: u64 = 0;
    loop {
        if realtime {
            tokio::select! {
                _ = interval.tick() => {}
                _ = &mut shutdown => {
                    eprintln!("sim-bus: interrupted at t = {:.2} s", sim.time_s());
                    break;
                }
            }
        }
        let Some(cycle) = sim.next_cycle()? else {
            break;
        };
        for frame in &cycle.frames {
            send_with_retry(&mut sink, cycle.timestamp, frame).await?;
            frames_sent += 1;
        }
        if realtime {
            // A live bus has nothing to flush; a real-time log should be readable as it grows.
            sink.flush().await?;
        }
        if let Some(w) = truth_out.as_mut() {
            truth::write_row(w, &cycle.truth)?;
        }
        if let Some(bar) = &progress {
            let done = (scenario.initial_speed_mps - cycle.truth.vehicle_speed_mps) * 100.0;
            bar.set_position(done.max(0.0) as u64);
            bar.set_message(format!(
                "{} t = {:.1} s, v = {:.1} m/s",
                scenario.name, cycle.truth.time_s, cycle.truth.vehicle_speed_mps
            ));
        }
    }
    sink.flush().await?;
    if let Some(mut w) = truth_out {
        w.flush().context("write truth file")?;
    }
    if let Some(bar) = progress {
        bar.finish_and_clear();
    }
    if std::io::stderr().is_terminal() {
        let how = match sim.end_reason() {
            Some(EndReason::Stopped) => "stopped",
            Some(EndReason::TimeLimit) => "time limit",
            None => "interrupted",
        };
        eprintln!(
            "sim-bus: {} {how} at t = {:.2} s, v = {:.2} m/s, {frames_sent} frames",
            scenario.name,
            sim.time_s(),
            sim.plant().speed_mps
        );
    }
    Ok(())
}

/// Sends a frame, backing off on a full transmit queue or an interface that is down.
async fn send_with_retry<S: FrameSink>(
    sink: &mut S,
    timestamp: Timestamp,
    frame: &canbus::Frame,
) -> Result<()> {
    let mut backoff = Duration::from_millis(1);
    let mut waited = Duration::ZERO;
    loop {
        match sink.send(timestamp, frame).await {
            Ok(()) => return Ok(()),
            Err(e) if e.is_retryable() && waited < Duration::from_secs(5) => {
                tokio::time::sleep(backoff).await;
                waited += backoff;
                backoff = (backoff * 2).min(Duration::from_millis(100));
            }
            Err(e) => return Err(give_up(e)),
        }
    }
}

fn give_up(e: BusError) -> anyhow::Error {
    anyhow::Error::new(e).context("send frame")
}
