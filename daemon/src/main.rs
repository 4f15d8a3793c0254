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
            tracing::error!("{e}");
            ExitCode::from(e.exit_code())
        }
    }
}
