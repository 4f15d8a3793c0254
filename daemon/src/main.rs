//! `estimatord`: logging, the command line, and the exit status.

use std::process::ExitCode;

use clap::Parser;
use estimatord::cli::{Cli, execute};

fn main() -> ExitCode {
    let cli = Cli::parse();
    estimatord::logging::init(cli.log_format);
    match execute(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line, also for multi-line causes (DBC and TOML parsers draw carets).
            let message: Vec<String> = e
                .to_string()
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .map(str::to_owned)
                .collect();
            tracing::error!("{}", message.join(" "));
            ExitCode::from(e.exit_code())
        }
    }
}
