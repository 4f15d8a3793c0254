//! `sim-bus`: flags in, [`sim_bus::drive::drive`] out.
//!
//! It resolves the scenario, opens the `canbus` sink named by `--bus`, and hands both to the
//! library's async shell: paced by a tokio interval in real time (the default on `can:IFACE`),
//! or as fast as the sink takes frames with synthetic timestamps from a fixed epoch (the
//! default on `log:PATH` / `log:-`, byte-identical for the same scenario and seed).
//!
//! A stdout whose reader goes away (`sim-bus run --bus log:- | head`) ends any command
//! quietly with status 0, as candump does; an output that is the scenario file is refused
//! before anything is opened for writing.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::fs::File;
use std::io::{BufWriter, IsTerminal, Write};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use canbus::transport::{SinkOptions, open_sink};
use canbus::{BusSpec, FileId, Timestamp};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use sim_bus::cli::{Cli, Command, RunArgs};
use sim_bus::drive::{DriveError, Pacing, drive};
use sim_bus::{BUILTIN, DEFAULT_EPOCH_US, EndReason, Scenario, Simulation, VehicleConfig};

fn main() -> ExitCode {
    match run_cli(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        // Nobody reads further output: stop as if it had all been written.
        Err(e) if output_closed(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sim-bus: {}", describe(&e));
            ExitCode::FAILURE
        }
    }
}

/// True when `e` is stdout's (or the log's, or the truth CSV's) reader going away.
fn output_closed(e: &anyhow::Error) -> bool {
    e.chain().any(|cause| {
        cause
            .downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            || cause
                .downcast_ref::<DriveError>()
                .is_some_and(DriveError::is_output_closed)
    })
}

/// Refuses an output that is the scenario file it was read from (by device and inode, so a
/// symlink or a hard link counts too), before anything is opened for writing.
fn refuse_overwriting_scenario(args: &RunArgs) -> Result<()> {
    let Some(scenario) = Scenario::builtin(&args.scenario)
        .is_none()
        .then(|| FileId::of_path(std::path::Path::new(&args.scenario)))
        .flatten()
    else {
        return Ok(());
    };
    let mut outputs = vec![(format!("--bus {}", args.bus), args.bus.output_file_id())];
    if let Some(truth) = &args.truth {
        outputs.push((
            format!("--truth {}", truth.display()),
            FileId::of_path(truth),
        ));
    }
    for (what, id) in outputs {
        if id == Some(scenario) {
            bail!(
                "refusing to write {what}: it is the same file as the scenario file {}, which \
                 writing would destroy",
                args.scenario
            );
        }
    }
    Ok(())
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
    refuse_overwriting_scenario(&args)?;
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
    let mut sim = match &args.vehicle_config {
        None => Simulation::with_epoch(&scenario, epoch_us)?,
        Some(path) => {
            let car = VehicleConfig::load(path, scenario.vehicle.wheel_radius_m)?;
            Simulation::with_vehicle_config(&scenario, epoch_us, &car)?
        }
    };
    let mut truth_out = match &args.truth {
        Some(path) => {
            let file = File::create(path)
                .with_context(|| format!("create truth file {}", path.display()))?;
            Some(BufWriter::new(file))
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

    let shutdown = async {
        // Ctrl-C ends a real-time run cleanly; if the handler cannot be installed, run on.
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    let pacing = if realtime {
        Pacing::RealTime
    } else {
        Pacing::Fast
    };
    let summary = drive(
        &mut sim,
        &mut sink,
        pacing,
        truth_out.as_mut(),
        shutdown,
        |cycle| {
            if let Some(bar) = &progress {
                let done = (scenario.initial_speed_mps - cycle.truth.vehicle_speed_mps) * 100.0;
                bar.set_position(done.max(0.0) as u64);
                bar.set_message(format!(
                    "{} t = {:.1} s, v = {:.1} m/s",
                    scenario.name, cycle.truth.time_s, cycle.truth.vehicle_speed_mps
                ));
            }
        },
    )
    .await?;
    if let Some(bar) = progress {
        bar.finish_and_clear();
    }
    if std::io::stderr().is_terminal() {
        let how = match summary.end {
            Some(EndReason::Stopped) => "stopped",
            Some(EndReason::TimeLimit) => "time limit",
            None => "interrupted",
        };
        eprintln!(
            "sim-bus: {} {how} at t = {:.2} s, v = {:.2} m/s, {} cycles, {} frames",
            scenario.name,
            sim.time_s(),
            sim.plant().speed_mps,
            summary.cycles,
            summary.frames
        );
    }
    Ok(())
}
