//! End-to-end checks of the whole system as its users run it: `sim-bus` writes a braking run
//! as a candump log (or sends it on vcan0), `estimatord` estimates from it, and the daemon's
//! own output frames are decoded with `vehicle.dbc` and scored against the simulator's truth
//! CSV. The integration tests in `tests/tests/` run the real binaries as separate processes;
//! the `e2e-check` binary applies the same checks to logs recorded with `candump -L` on a live
//! vcan0 by the `tests/vcan/*.sh` scripts (`cargo xtask vcan-test`).
//!
//! Everything is checked by signal name through the DBC, never by which estimator the daemon
//! runs as its primary. The accuracy bounds and their justification live in [`bounds`].

pub mod bins;
pub mod bounds;
pub mod checks;
pub mod logs;
pub mod pipe;

pub use logs::{Codec, Record, Truth, parse_log};

/// Why an end-to-end check could not run or did not pass.
#[derive(Debug, thiserror::Error)]
pub enum E2eError {
    /// A candump log line is malformed.
    #[error("{what} line {line}: {reason}")]
    Log {
        /// Which log ("input log", "output log", ...).
        what: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// The truth CSV is malformed.
    #[error("truth CSV line {line}: {reason}")]
    Truth {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// The DBC is unusable or lacks a signal a check needs.
    #[error("DBC: {0}")]
    Dbc(String),
    /// A check failed; the text says what was expected and what was found.
    #[error("{0}")]
    Check(String),
    /// A file or process could not be used.
    #[error("{what}: {cause}")]
    Io {
        /// What was being done.
        what: String,
        /// The cause (in the message, not chained, so it is printed once).
        cause: std::io::Error,
    },
    /// A program ran but failed.
    #[error("{0}")]
    Process(String),
}

impl E2eError {
    /// An I/O error with what was being done.
    pub fn io(what: impl Into<String>, cause: std::io::Error) -> Self {
        Self::Io {
            what: what.into(),
            cause,
        }
    }
}
