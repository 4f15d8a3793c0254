//! The command line (clap derive) and what each subcommand does.

use std::future::Future;
use std::path::{Path, PathBuf};

use canbus::transport::{BusError, SinkOptions, SourceOptions, open_sink, open_source};
use canbus::{BusSpec, LogPath};
use clap::{Args, Parser, Subcommand};

use crate::logging::LogFormat;
use crate::notify::SystemdNotifier;
use crate::service::{RunError, RunOptions, run};
use crate::setup::{Setup, SetupError};

/// Exit status for a config, DBC or gains error (sysexits' EX_CONFIG), so a unit can say
/// `RestartPreventExitStatus=78`.
pub const EXIT_CONFIG: u8 = 78;

/// Vehicle speed and wheel slip estimator on CAN.
#[derive(Debug, Parser)]
#[command(name = "estimatord", version, about, propagate_version = true)]
pub struct Cli {
    /// Log format on stderr (text is journald-friendly under systemd).
    #[arg(long, value_enum, default_value_t = LogFormat::Text, global = true)]
    pub log_format: LogFormat,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run on a live bus (SocketCAN, or a candump log stream) until SIGTERM/SIGINT.
    Run(RunArgs),
    /// Run the same pipeline over a candump -L log, time from the log; deterministic.
    Replay(ReplayArgs),
    /// Design the observer gains (LMI) for the config's vehicle, tyre and envelope.
    #[cfg(feature = "design")]
    Design(DesignArgs),
    /// Validate config, DBC, mapping and gains, and print what the daemon will do.
    Check(CheckArgs),
}

/// `estimatord run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Config file.
    #[arg(long, short)]
    pub config: PathBuf,
    /// Input bus (`can:IFACE`, `log:PATH`, `log:-`); default: the config's `bus`.
    #[arg(long)]
    pub bus: Option<BusSpec>,
    /// Output bus; default: the config's `output_bus`, else the input bus.
    #[arg(long)]
    pub output_bus: Option<BusSpec>,
}

/// `estimatord replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Config file.
    #[arg(long, short)]
    pub config: PathBuf,
    /// candump -L log to read, `-` for stdin.
    #[arg(long, short)]
    pub input: PathBuf,
    /// Where to write the output frames as candump -L, `-` for stdout.
    #[arg(long, short)]
    pub output: PathBuf,
    /// Skip and count malformed lines instead of stopping at the first.
    #[arg(long)]
    pub skip_malformed: bool,
    /// Interface name written on output lines; default: the config bus's interface, else vcan0.
    #[arg(long)]
    pub interface: Option<String>,
}

/// `estimatord design`.
#[cfg(feature = "design")]
#[derive(Debug, Args)]
pub struct DesignArgs {
    /// Config file ([vehicle] and [design]).
    #[arg(long, short)]
    pub config: PathBuf,
    /// Gains file to write.
    #[arg(long, short)]
    pub output: PathBuf,
}

/// `estimatord check`.
#[derive(Debug, Args)]
pub struct CheckArgs {
    /// Config file.
    #[arg(long, short)]
    pub config: PathBuf,
}

/// A command that failed.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Config, DBC, mapping or gains.
    #[error(transparent)]
    Setup(#[from] SetupError),
    /// A transport could not be opened.
    #[error("cannot open {what} {spec}: {source}")]
    Open {
        /// "input bus", "output bus", ...
        what: &'static str,
        /// The spec.
        spec: String,
        /// The cause.
        source: BusError,
    },
    /// The run stopped on an error.
    #[error(transparent)]
    Run(#[from] RunError),
    /// The tokio runtime or signal handlers could not start.
    #[error("{0}")]
    Runtime(std::io::Error),
    /// The design failed.
    #[cfg(feature = "design")]
    #[error("design: {0}")]
    Design(String),
    /// The gains file could not be written.
    #[error(transparent)]
    Gains(#[from] observer::GainsError),
}

impl CliError {
    /// The process exit status for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Setup(_) => EXIT_CONFIG,
            _ => 1,
        }
    }
}

/// Runs a parsed command line.
pub fn execute(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Run(args) => run_command(args),
        Command::Replay(args) => replay_command(args),
        #[cfg(feature = "design")]
        Command::Design(args) => design_command(args),
        Command::Check(args) => check_command(&args.config),
    }
}

/// Runs `main` on a single-threaded runtime. The runtime is not waited for afterwards: a
/// blocking stdin read (`log:-` on a pipe that stays open) must not keep a stopped daemon alive.
fn block_on<T>(main: impl Future<Output = Result<T, CliError>>) -> Result<T, CliError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(CliError::Runtime)?;
    let result = rt.block_on(main);
    rt.shutdown_background();
    result
}

/// Completes on SIGTERM or SIGINT.
pub fn shutdown_signal() -> Result<impl Future<Output = ()>, std::io::Error> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    Ok(async move {
        tokio::select! {
            _ = term.recv() => tracing::info!("SIGTERM"),
            _ = int.recv() => tracing::info!("SIGINT"),
        }
    })
}

fn load(config: &Path) -> Result<Setup, CliError> {
    let setup = Setup::load(config)?;
    for w in setup.unit_warnings() {
        tracing::warn!("{w}");
    }
    Ok(setup)
}

fn interface_of(spec: &BusSpec) -> Option<&str> {
    match spec {
        BusSpec::Can(iface) => Some(iface),
        BusSpec::Log(_) => None,
    }
}

fn run_command(args: RunArgs) -> Result<(), CliError> {
    let setup = load(&args.config)?;
    let config = &setup.config;
    let bus = args.bus.unwrap_or_else(|| config.bus.clone());
    let output_bus = args
        .output_bus
        .or_else(|| config.output_bus.clone())
        .unwrap_or_else(|| bus.clone());
    block_on(async {
        let shutdown = shutdown_signal().map_err(CliError::Runtime)?;
        let source_options = SourceOptions {
            filter: Some(setup.mapping.input_ids().collect()),
            receive_error_frames: true,
            skip_malformed: false,
        };
        let source = open_source(&bus, &source_options)
            .await
            .map_err(|source| CliError::Open {
                what: "input bus",
                spec: bus.to_string(),
                source,
            })?;
        let sink_options = SinkOptions {
            log_interface: interface_of(&bus).unwrap_or("vcan0").to_owned(),
        };
        let sink = open_sink(&output_bus, &sink_options)
            .await
            .map_err(|source| CliError::Open {
                what: "output bus",
                spec: output_bus.to_string(),
                source,
            })?;
        let status = format!(
            "estimating on {bus} -> {output_bus}: {} wheels, {}",
            setup.mapping.wheels.len(),
            config.estimator.primary
        );
        tracing::info!("{status}");
        let options = RunOptions {
            notifier: Box::new(SystemdNotifier::from_env()),
            ready_status: status,
            ..RunOptions::live(config.summary_interval)
        };
        run(source, sink, &setup, options, shutdown).await?;
        Ok(())
    })
}

fn log_path(p: &Path) -> LogPath {
    if p.as_os_str() == "-" {
        LogPath::Stdio
    } else {
        LogPath::File(p.to_path_buf())
    }
}

fn replay_command(args: ReplayArgs) -> Result<(), CliError> {
    let setup = load(&args.config)?;
    let interface = args
        .interface
        .clone()
        .or_else(|| interface_of(&setup.config.bus).map(str::to_owned))
        .unwrap_or_else(|| "vcan0".to_owned());
    let input = BusSpec::Log(log_path(&args.input));
    let output = BusSpec::Log(log_path(&args.output));
    block_on(async {
        let shutdown = shutdown_signal().map_err(CliError::Runtime)?;
        let source = open_source(&input, &SourceOptions::default())
            .await
            .map_err(|source| CliError::Open {
                what: "input log",
                spec: args.input.display().to_string(),
                source,
            })?;
        let sink = open_sink(
            &output,
            &SinkOptions {
                log_interface: interface,
            },
        )
        .await
        .map_err(|source| CliError::Open {
            what: "output log",
            spec: args.output.display().to_string(),
            source,
        })?;
        let options = RunOptions::replay(args.skip_malformed);
        let report = run(source, sink, &setup, options, shutdown).await?;
        if !report.input_ended {
            tracing::warn!("replay interrupted before the end of the input");
        }
        Ok(())
    })
}

fn check_command(config: &Path) -> Result<(), CliError> {
    let setup = load(config)?;
    print!("{}", setup.describe());
    let warnings = setup.unit_warnings();
    if warnings.is_empty() {
        println!("ok");
    } else {
        for w in warnings {
            println!("warning: {w}");
        }
        println!("ok (with warnings)");
    }
    Ok(())
}

#[cfg(feature = "design")]
fn design_command(args: DesignArgs) -> Result<(), CliError> {
    use observer::TsModel;
    use observer::design::{DesignOptions, design_detailed};

    let config = crate::config::Config::load(&args.config).map_err(SetupError::from)?;
    let d = &config.design;
    let model = TsModel::new(&d.tyre, config.vehicle, d.envelope)
        .map_err(|e| CliError::Design(e.to_string()))?;
    let defaults = DesignOptions::default();
    let options = DesignOptions {
        u: d.u.unwrap_or(defaults.u),
        h_scale: d.h_scale.unwrap_or(defaults.h_scale),
        e: d.e.unwrap_or(defaults.e),
        pole_radius: d.pole_radius.unwrap_or(defaults.pole_radius),
        pole_center: d.pole_center.unwrap_or(defaults.pole_center),
        ..defaults
    };
    let design =
        design_detailed(&model, &d.tyre, &options).map_err(|e| CliError::Design(e.to_string()))?;
    let gains = &design.gains;
    let text = format!(
        "# Observer gains generated by `estimatord design --config {}`.\n\
         # Regenerate after changing [vehicle] or [design]; the daemon checks the vehicle.\n{}",
        args.config.display(),
        gains.to_toml_string()?
    );
    std::fs::write(&args.output, text).map_err(|source| observer::GainsError::Io {
        path: args.output.display().to_string(),
        source,
    })?;
    let c = &gains.certificate;
    println!("gamma = {}", gains.gamma);
    println!("certificate:");
    println!("  min eig(X)            = {:.4e} (> 0)", c.x_min_eigenvalue);
    for (i, e) in c.lmi_max_eigenvalues.iter().enumerate() {
        println!("  max eig(LMI 24, i={}) = {e:.4e} (< 0)", i + 1);
    }
    for (i, e) in c.pole_region_max_eigenvalues.iter().enumerate() {
        println!("  max eig(pole LMI {})   = {e:.4e} (< 0)", i + 1);
    }
    for (i, l) in gains.l.iter().enumerate() {
        println!("L{} = [{}, {}]", i + 1, l[0], l[1]);
    }
    println!(
        "solved in {} iterations, {:.1} ms; wrote {}",
        design.iterations,
        design.solve_time_s * 1e3,
        args.output.display()
    );
    Ok(())
}
