//! The command line (clap derive) and what each subcommand does.

use std::future::Future;
use std::io::Write;
use std::path::{Path, PathBuf};

use canbus::transport::{BusError, SinkOptions, SourceOptions, open_sink, open_source};
use canbus::{BusSpec, FileId, LogPath, first_overlap};
use clap::{Args, Parser, Subcommand};

use crate::logging::LogFormat;
use crate::notify::SystemdNotifier;
use crate::replay::{ReplayJob, ReplayOptions, is_regular_input, run_jobs};
use crate::service::{RunError, RunOptions, run};
use crate::setup::{Setup, SetupError};

/// Exit status for a config, DBC or gains error (sysexits' EX_CONFIG), so a unit can say
/// `RestartPreventExitStatus=78`.
pub const EXIT_CONFIG: u8 = 78;

/// What `--help` says about exit statuses.
const EXIT_STATUS_HELP: &str = "\
Exit status: 0 on success, and also when stdout's reader goes away (`| head`): output then \
stops quietly. 78 (EX_CONFIG) for a config, DBC, gains or mapping error, and for an output \
that is one of the inputs (refused before anything is opened for writing). 2 for arguments \
that do not go together. 1 for any other failure (in a batch: any log that failed).";

/// Vehicle speed and wheel slip estimator on CAN.
#[derive(Debug, Parser)]
#[command(
    name = "estimatord",
    version,
    about,
    propagate_version = true,
    after_help = EXIT_STATUS_HELP
)]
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
    /// Run the same pipeline over a candump -L log, time from the log; deterministic. Several
    /// logs (a batch) run in parallel, each on its own.
    Replay(ReplayArgs),
    /// Design the observer gains (LMI) for the config's vehicle, tyre and envelope.
    #[cfg(feature = "design")]
    Design(DesignArgs),
    /// Not in this build: the LMI gain design is `estimatord-design design` (package
    /// estimatord-design). Hidden from the help, man page and completions, which describe what
    /// this build does; running it prints that one line and fails.
    #[cfg(not(feature = "design"))]
    #[command(hide = true, disable_help_flag = true)]
    Design(DesignUnavailableArgs),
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
    /// Output bus; default: the config's `output_bus`, else the input bus for `can:`, and
    /// stdout (`log:-`) for a log input, which is never written to.
    #[arg(long)]
    pub output_bus: Option<BusSpec>,
}

/// `estimatord replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Config file.
    #[arg(long, short)]
    pub config: PathBuf,
    /// candump -L log to read, `-` for stdin. Repeat it to replay a batch: each log on its own
    /// (fresh estimator state, its own output), in parallel over the cores, with --output-dir.
    #[arg(long, short, required = true, value_name = "LOG")]
    pub input: Vec<PathBuf>,
    /// Where to write the output frames as candump -L, `-` for stdout (one --input).
    #[arg(
        long,
        short,
        value_name = "LOG",
        required_unless_present = "output_dir",
        conflicts_with = "output_dir"
    )]
    pub output: Option<PathBuf>,
    /// Write each input's output into DIR under the input's file name (DIR is created if
    /// missing): `--input a/x.log --input b/y.log --output-dir out` writes out/x.log and
    /// out/y.log. Two inputs with one file name, or an output that is an input, are refused.
    #[arg(long, value_name = "DIR")]
    pub output_dir: Option<PathBuf>,
    /// Skip and count malformed lines instead of stopping at the first.
    #[arg(long)]
    pub skip_malformed: bool,
    /// Read only the input lines of this interface (repeat for several): a log of can0 and
    /// can1 holds two buses. Default: the config's `interfaces`, else every line.
    #[arg(long, value_name = "NAME")]
    pub interface: Vec<String>,
    /// Interface name written on output lines. Default: the interface of the input line that
    /// gave them (from a pipe: the first of --interface / `interfaces`, else vcan0).
    #[arg(long, value_name = "NAME")]
    pub output_interface: Option<String>,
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

/// `estimatord design` in a build without the `design` feature: whatever follows is accepted,
/// so that every form of the command gets the one message naming the package to install.
#[cfg(not(feature = "design"))]
#[derive(Debug, Args)]
pub struct DesignUnavailableArgs {
    /// Ignored.
    #[arg(
        num_args = 0..,
        trailing_var_arg = true,
        allow_hyphen_values = true,
        hide = true
    )]
    pub ignored: Vec<std::ffi::OsString>,
}

/// What `estimatord design` says in a build without the `design` feature.
pub const DESIGN_UNAVAILABLE: &str = "the LMI gain design is not in this build of estimatord \
     (it links OpenBLAS/LAPACK and is an offline step): install the package estimatord-design \
     and run `estimatord-design design --config FILE --output gains.toml`";

/// `estimatord check`.
#[derive(Debug, Args)]
pub struct CheckArgs {
    /// Config file.
    #[arg(long, short)]
    pub config: PathBuf,
    /// A candump -L log of the real bus: measure each mapped message's period and gaps on
    /// it and print the cycle times and timeouts it suggests.
    #[arg(long, short, value_name = "LOG")]
    pub input: Option<PathBuf>,
    /// With --input: read only the lines of this interface (repeat for several). Default:
    /// the config's `interfaces`, else every line.
    #[arg(long, value_name = "NAME")]
    pub interface: Vec<String>,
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
    /// `design` in a build without the `design` feature.
    #[cfg(not(feature = "design"))]
    #[error("design: {DESIGN_UNAVAILABLE}")]
    DesignUnavailable,
    /// The gains file could not be written.
    #[error(transparent)]
    Gains(#[from] observer::GainsError),
    /// An output is one of the inputs: opening it for writing would destroy it.
    #[error(
        "refusing to write {output}: it is the same file as the {input}, which writing would \
         destroy"
    )]
    SameFile {
        /// The output, e.g. `output log "drive.log"`.
        output: String,
        /// The input it is, e.g. `input log "drive.log"`.
        input: String,
    },
    /// Writing to stdout failed (other than its reader going away).
    #[error("write to stdout: {0}")]
    Stdout(std::io::Error),
    /// Command line arguments that do not go together (beyond what clap checks).
    #[error("{0}")]
    Usage(String),
    /// Some replays of a batch failed (each was logged with its input).
    #[error("{failed} of {total} replays failed")]
    Batch {
        /// Replays that failed.
        failed: usize,
        /// Replays in the batch.
        total: usize,
    },
}

impl CliError {
    /// The process exit status for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Setup(_) | CliError::SameFile { .. } => EXIT_CONFIG,
            // As clap exits for a usage error.
            CliError::Usage(_) => 2,
            _ => 1,
        }
    }
}

/// Runs a parsed command line.
pub fn execute(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Run(args) => run_command(args, cli.log_format),
        Command::Replay(args) => replay_command(args, cli.log_format),
        #[cfg(feature = "design")]
        Command::Design(args) => design_command(args),
        #[cfg(not(feature = "design"))]
        Command::Design(_) => Err(CliError::DesignUnavailable),
        Command::Check(args) => check_command(&args),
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
    for w in setup.warnings() {
        tracing::warn!("{w}");
    }
    Ok(setup)
}

/// A file the command reads or writes, named for an error message.
struct NamedFile {
    what: String,
    id: Option<FileId>,
}

impl NamedFile {
    fn path(what: &str, path: &Path) -> Self {
        Self {
            what: format!("{what} {:?}", path.display().to_string()),
            id: FileId::of_path(path),
        }
    }

    fn bus_input(spec: &BusSpec) -> Self {
        Self {
            what: format!("input bus {spec}"),
            id: spec.input_file_id(),
        }
    }

    fn bus_output(spec: &BusSpec) -> Self {
        Self {
            what: format!("output bus {spec}"),
            id: spec.output_file_id(),
        }
    }
}

/// The files a loaded setup has read: config, gains and DBC.
fn setup_inputs(setup: &Setup) -> Vec<NamedFile> {
    let config = &setup.config;
    let mut files = vec![
        NamedFile::path("config file", &config.path),
        NamedFile::path("gains file", &config.gains_path),
    ];
    if let Some(dbc) = &config.dbc_path {
        files.push(NamedFile::path("DBC file", dbc));
    }
    files
}

/// Refuses an output that is one of the inputs (by device and inode, so a symlink, a hard
/// link or stdin redirected from the file count too). Call it before opening anything for
/// writing: creating a log truncates it.
fn refuse_overwriting_inputs(inputs: &[NamedFile], outputs: &[NamedFile]) -> Result<(), CliError> {
    let ids = |files: &[NamedFile]| files.iter().map(|f| f.id).collect::<Vec<_>>();
    match first_overlap(&ids(inputs), &ids(outputs)) {
        Some((o, i)) => Err(CliError::SameFile {
            output: outputs.get(o).map_or_else(String::new, |f| f.what.clone()),
            input: inputs.get(i).map_or_else(String::new, |f| f.what.clone()),
        }),
        None => Ok(()),
    }
}

/// Writes `text` to stdout. A reader that went away (`estimatord check | head -3`) is not
/// an error: nobody wants the rest, so the command ends as if it had written it.
fn print_stdout(text: &str) -> Result<(), CliError> {
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        result => result.map_err(CliError::Stdout),
    }
}

fn interface_of(spec: &BusSpec) -> Option<&str> {
    match spec {
        BusSpec::Can(iface) => Some(iface),
        BusSpec::Log(_) => None,
    }
}

fn run_command(args: RunArgs, log_format: LogFormat) -> Result<(), CliError> {
    let setup = load(&args.config)?;
    let config = &setup.config;
    let bus = args.bus.unwrap_or_else(|| config.bus.clone());
    let output_bus = args
        .output_bus
        .or_else(|| config.output_bus.clone())
        .unwrap_or_else(|| match &bus {
            // A live bus is answered on itself; a log is only ever read.
            BusSpec::Can(_) => bus.clone(),
            BusSpec::Log(_) => BusSpec::Log(LogPath::Stdio),
        });
    let mut inputs = setup_inputs(&setup);
    inputs.push(NamedFile::bus_input(&bus));
    refuse_overwriting_inputs(&inputs, &[NamedFile::bus_output(&output_bus)])?;
    block_on(async {
        let shutdown = shutdown_signal().map_err(CliError::Runtime)?;
        let source_options = SourceOptions {
            filter: Some(setup.mapping.input_ids().collect()),
            receive_error_frames: true,
            skip_malformed: false,
            interfaces: config.interfaces.clone(),
        };
        let source = open_source(&bus, &source_options)
            .await
            .map_err(|source| CliError::Open {
                what: "input bus",
                spec: bus.to_string(),
                source,
            })?;
        let sink_options = SinkOptions {
            log_interface: interface_of(&bus)
                .or(config.interfaces.first().map(String::as_str))
                .unwrap_or("vcan0")
                .to_owned(),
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
            log_format,
            ..RunOptions::live(config.summary_interval)
        };
        run(source, sink, &setup, options, shutdown).await?;
        Ok(())
    })
}

/// `"path"`, or `- (stdin)` for `-`.
fn log_name(p: &Path, stdio: &str) -> String {
    if p.as_os_str() == "-" {
        format!("- ({stdio})")
    } else {
        format!("{:?}", p.display().to_string())
    }
}

fn log_path(p: &Path) -> LogPath {
    if p.as_os_str() == "-" {
        LogPath::Stdio
    } else {
        LogPath::File(p.to_path_buf())
    }
}

fn replay_command(args: ReplayArgs, log_format: LogFormat) -> Result<(), CliError> {
    let setup = load(&args.config)?;
    let interfaces = if args.interface.is_empty() {
        setup.config.interfaces.clone()
    } else {
        args.interface.clone()
    };
    for name in &interfaces {
        canbus::validate_interface(name)
            .map_err(|e| CliError::Usage(format!("interface {name:?}: {e}")))?;
    }
    let jobs = replay_jobs(&args)?;
    let mut inputs = setup_inputs(&setup);
    let mut outputs = Vec::new();
    for job in &jobs {
        inputs.push(NamedFile {
            what: format!("input log {}", log_name(&job.input, "stdin")),
            id: BusSpec::Log(log_path(&job.input)).input_file_id(),
        });
        outputs.push(NamedFile {
            what: format!("output log {}", log_name(&job.output, "stdout")),
            id: BusSpec::Log(log_path(&job.output)).output_file_id(),
        });
    }
    refuse_overwriting_inputs(&inputs, &outputs)?;
    if let Some(dir) = &args.output_dir {
        std::fs::create_dir_all(dir).map_err(|source| {
            CliError::Usage(format!(
                "cannot create --output-dir {}: {source}",
                dir.display()
            ))
        })?;
    }
    let options = ReplayOptions {
        skip_malformed: args.skip_malformed,
        interfaces,
        output_interface: args.output_interface.clone(),
        log_format,
    };
    // A pipe, FIFO or terminal can block a read for as long as its writer likes: that one
    // input takes the async loop, which stops on a signal whatever the input does.
    if let [job] = jobs.as_slice() {
        if !is_regular_input(&job.input) {
            return replay_stream(&setup, job, options);
        }
    }
    let results = run_jobs(&setup, &jobs, &options)?;
    let total = results.len();
    let mut errors = results.into_iter().filter_map(Result::err);
    match (total, errors.next()) {
        (_, None) => Ok(()),
        (1, Some(e)) => Err(e),
        (_, Some(_)) => Err(CliError::Batch {
            failed: 1 + errors.count(),
            total,
        }),
    }
}

/// The (input, output) pairs of `replay`: `--output` for one input, else one output in
/// `--output-dir` per input, named as the input is.
fn replay_jobs(args: &ReplayArgs) -> Result<Vec<ReplayJob>, CliError> {
    let usage = |m: String| Err(CliError::Usage(m));
    match (&args.output, &args.output_dir) {
        (Some(output), None) => match args.input.as_slice() {
            [input] => Ok(vec![ReplayJob {
                input: input.clone(),
                output: output.clone(),
            }]),
            _ => usage("several --input need --output-dir DIR, not --output".into()),
        },
        (None, Some(dir)) => {
            let mut jobs: Vec<ReplayJob> = Vec::with_capacity(args.input.len());
            for input in &args.input {
                let Some(name) = input.file_name().filter(|_| input.as_os_str() != "-") else {
                    return usage(format!(
                        "--output-dir names each output after its input, and {} has no file name",
                        log_name(input, "stdin")
                    ));
                };
                let output = dir.join(name);
                if let Some(other) = jobs.iter().find(|j| j.output == output) {
                    return usage(format!(
                        "{} and {} would both write {}",
                        other.input.display(),
                        input.display(),
                        output.display()
                    ));
                }
                jobs.push(ReplayJob {
                    input: input.clone(),
                    output,
                });
            }
            Ok(jobs)
        }
        // clap requires exactly one of them.
        _ => usage("give --output or --output-dir".into()),
    }
}

/// `replay` of one log from a pipe, FIFO or terminal, through the async service loop.
fn replay_stream(setup: &Setup, job: &ReplayJob, options: ReplayOptions) -> Result<(), CliError> {
    let input = BusSpec::Log(log_path(&job.input));
    let output = BusSpec::Log(log_path(&job.output));
    block_on(async {
        let shutdown = shutdown_signal().map_err(CliError::Runtime)?;
        let source_options = SourceOptions {
            interfaces: options.interfaces.clone(),
            ..SourceOptions::default()
        };
        let source = open_source(&input, &source_options)
            .await
            .map_err(|source| CliError::Open {
                what: "input log",
                spec: job.input.display().to_string(),
                source,
            })?;
        let sink = open_sink(
            &output,
            &SinkOptions {
                log_interface: options
                    .output_interface
                    .clone()
                    .or_else(|| options.interfaces.first().cloned())
                    .unwrap_or_else(|| "vcan0".to_owned()),
            },
        )
        .await
        .map_err(|source| CliError::Open {
            what: "output log",
            spec: job.output.display().to_string(),
            source,
        })?;
        let options = RunOptions {
            log_format: options.log_format,
            ..RunOptions::replay(options.skip_malformed)
        };
        let report = run(source, sink, setup, options, shutdown).await?;
        if !report.input_ended && !report.output_closed {
            tracing::warn!("replay interrupted before the end of the input");
        }
        Ok(())
    })
}

fn check_command(args: &CheckArgs) -> Result<(), CliError> {
    // Not `load`: check prints its warnings with the plan instead of logging them too.
    let setup = Setup::load(&args.config)?;
    let mut text = setup.describe();
    if let Some(log) = &args.input {
        let body = std::fs::read_to_string(log)
            .map_err(|e| CliError::Usage(format!("cannot read --input {}: {e}", log.display())))?;
        let interfaces = if args.interface.is_empty() {
            &setup.config.interfaces
        } else {
            &args.interface
        };
        let timings = crate::timing::measure(&setup.mapping, &body, interfaces)
            .map_err(|e| CliError::Usage(format!("--input {}: {e}", log.display())))?;
        text.push_str(&crate::timing::report(&timings));
        if let Some(calibration) = crate::calibration::measure(&setup, &body, interfaces)
            .map_err(|e| CliError::Usage(format!("--input {}: {e}", log.display())))?
        {
            text.push_str(&crate::calibration::report(&calibration));
        }
    }
    let warnings = setup.warnings();
    if warnings.is_empty() {
        text.push_str("ok\n");
    } else {
        for w in warnings {
            text.push_str(&format!("warning: {w}\n"));
        }
        text.push_str("ok (with warnings)\n");
    }
    print_stdout(&text)
}

#[cfg(feature = "design")]
fn design_command(args: DesignArgs) -> Result<(), CliError> {
    use observer::TsModel;
    use observer::design::{DesignOptions, design_detailed};

    let config = crate::config::Config::load(&args.config).map_err(SetupError::from)?;
    refuse_overwriting_inputs(
        &[NamedFile::path("config file", &args.config)],
        &[NamedFile::path("gains output", &args.output)],
    )?;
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
    let mut out = format!("gamma = {}\ncertificate:\n", gains.gamma);
    out.push_str(&format!(
        "  min eig(X)            = {:.4e} (> 0)\n",
        c.x_min_eigenvalue
    ));
    for (i, e) in c.lmi_max_eigenvalues.iter().enumerate() {
        out.push_str(&format!("  max eig(LMI 24, i={}) = {e:.4e} (< 0)\n", i + 1));
    }
    for (i, e) in c.pole_region_max_eigenvalues.iter().enumerate() {
        out.push_str(&format!(
            "  max eig(pole LMI {})   = {e:.4e} (< 0)\n",
            i + 1
        ));
    }
    for (i, l) in gains.l.iter().enumerate() {
        out.push_str(&format!("L{} = [{}, {}]\n", i + 1, l[0], l[1]));
    }
    out.push_str(&format!(
        "solved in {} iterations, {:.1} ms; wrote {}\n",
        design.iterations,
        design.solve_time_s * 1e3,
        args.output.display()
    ));
    print_stdout(&out)
}
