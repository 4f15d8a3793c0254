//! `cargo xtask`: the project's automation, in Rust so that it runs wherever
//! cargo does. `demo` and `test` are the two commands a new user needs; both
//! first install missing system packages (`deps`). `vcan-run` gives any command
//! a real SocketCAN `vcan0`: on the host when its kernel has vcan, otherwise in
//! a small qemu VM that shares the host's root. `package` builds the .debs.

mod demo;
mod deps;
mod fuzz;
mod package;
mod stages;
mod systemd;
mod util;
mod vcan;

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(name = "cargo xtask", about = "estimatord project automation")]
struct Cli {
    #[command(subcommand)]
    task: Task,
}

#[derive(Debug, Subcommand)]
enum Task {
    /// Install missing system packages (apt), Python modules (pip) and Rust components.
    Deps,
    /// The whole chain on the paper's scenarios: sim-bus log -> estimatord replay -> error
    /// tables and plots from the daemon's own frames (out/demo/), then the Section IV
    /// reproduction (out/paper/).
    Demo,
    /// The whole test suite, stage by stage (what CI runs).
    Test {
        /// Run only these stages (repeatable); see --list.
        #[arg(long = "only", value_name = "STAGE")]
        only: Vec<String>,
        /// List the stages and exit.
        #[arg(long)]
        list: bool,
    },
    /// Each cargo-fuzz target in fuzz/ for ~20 s from its committed corpus (installs cargo-fuzz
    /// if missing); fails on any crash.
    FuzzSmoke,
    /// The Debian packages in target/debian/: estimatord (gateway: no `design`, with sim-bus,
    /// units, config, man pages, completions) and estimatord-design (installs cargo-deb if
    /// missing).
    Package {
        /// Rust target triple to cross-build for (its std and a cross linker must be installed).
        #[arg(long, value_name = "TRIPLE")]
        target: Option<String>,
    },
    /// `systemd-analyze verify` and the `security` exposure bound on systemd/*.service.
    SystemdCheck,
    /// Run a command where a real SocketCAN vcan0 is up (host, or a qemu VM).
    VcanRun {
        #[command(flatten)]
        vm: VmArgs,
        /// The command and its arguments.
        #[arg(last = true, required = true, value_name = "CMD")]
        cmd: Vec<String>,
    },
    /// Run the tests/vcan/*.sh scripts on vcan0, all in one VM boot.
    VcanTest {
        #[command(flatten)]
        vm: VmArgs,
        /// Run only these scripts (default: every tests/vcan/*.sh).
        scripts: Vec<String>,
    },
}

#[derive(Debug, clap::Args)]
struct VmArgs {
    /// Use the qemu VM even if the host kernel has vcan.
    #[arg(long)]
    vm: bool,
    /// Give up (and fail) after this many seconds.
    #[arg(long, default_value_t = 600, value_name = "SECS")]
    timeout: u64,
}

impl VmArgs {
    fn options(&self) -> vcan::Options {
        vcan::Options {
            force_vm: self.vm,
            timeout: Duration::from_secs(self.timeout),
        }
    }
}

/// Every process xtask starts gets this environment. The LMI design (clarabel on OpenBLAS)
/// otherwise spins a BLAS thread per core, which on the 2-core build machines only contends.
const CHILD_ENV: &[(&str, &str)] = &[("OPENBLAS_NUM_THREADS", "1")];

/// Children inherit our environment, and edition 2024 allows `set_var` only in `unsafe`
/// (forbidden here), so when a [`CHILD_ENV`] variable is unset xtask runs itself once more
/// with it set. A value the caller set is kept.
fn reexec_with_child_env() -> Option<ExitCode> {
    let missing: Vec<&(&str, &str)> = CHILD_ENV
        .iter()
        .filter(|(key, _)| std::env::var_os(key).is_none())
        .collect();
    if missing.is_empty() {
        return None;
    }
    let exe = std::env::current_exe().ok()?;
    let mut cmd = std::process::Command::new(exe);
    cmd.args(std::env::args_os().skip(1));
    for (key, value) in missing {
        cmd.env(key, value);
    }
    Some(match cmd.status() {
        Ok(status) => ExitCode::from(u8::try_from(util::exit_code(status)).unwrap_or(u8::MAX)),
        Err(err) => {
            eprintln!("error: could not re-run xtask with {CHILD_ENV:?}: {err}");
            ExitCode::FAILURE
        }
    })
}

fn main() -> ExitCode {
    if let Some(code) = reexec_with_child_env() {
        return code;
    }
    match run(Cli::parse().task) {
        Ok(code) => ExitCode::from(code),
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

/// Runs one task; the value is the process exit code.
fn run(task: Task) -> Result<u8> {
    match task {
        Task::Deps => deps::ensure().map(|()| 0),
        Task::Demo => {
            deps::ensure_for(deps::DEMO)?;
            demo::run().map(|()| 0)
        }
        Task::Test { only, list } => {
            if list {
                println!("{}", stages::stage_names());
                return Ok(0);
            }
            let selected: Vec<&str> = if only.is_empty() {
                stages::TEST_STAGES.iter().map(|s| s.name).collect()
            } else {
                only.iter().map(String::as_str).collect()
            };
            deps::ensure_for(&deps::stage_needs(selected))?;
            stages::run(&only).map(|()| 0)
        }
        Task::FuzzSmoke => fuzz::smoke().map(|()| 0),
        Task::Package { target } => {
            deps::ensure_for(deps::PACKAGE)?;
            package::package(target.as_deref()).map(|_| 0)
        }
        Task::SystemdCheck => {
            deps::ensure_for(deps::SYSTEMD_CHECK)?;
            systemd::check().map(|()| 0)
        }
        Task::VcanRun { vm, cmd } => {
            deps::ensure_for(deps::VCAN)?;
            let code = vcan::run(&cmd, &vm.options())?;
            // Exit codes above 255 cannot happen from a shell; clamp just in case.
            Ok(u8::try_from(code).unwrap_or(u8::MAX))
        }
        Task::VcanTest { vm, scripts } => {
            deps::ensure_for(deps::VCAN)?;
            vcan::test(&scripts, &vm.options())?;
            Ok(0)
        }
    }
}
