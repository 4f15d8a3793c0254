//! Logging to stderr through tracing, shaped for where stderr goes.
//!
//! - a terminal: the usual human format with colours;
//! - the journal (`JOURNAL_STREAM` set, as systemd does for `StandardError=journal`): one line
//!   per event with a `<N>` syslog priority prefix that journald turns into the entry's
//!   priority, no colours and no timestamp (the journal has its own);
//! - anything else (a file, a pipe): plain text with timestamps, no colours;
//! - `--log-format json`: one JSON object per line.
//!
//! `RUST_LOG` filters as usual (default `info`).

use std::fmt;
use std::io::IsTerminal;

use tracing::{Event, Level, Subscriber};
use tracing_subscriber::EnvFilter;
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::registry::LookupSpan;

/// `--log-format`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable; journald-friendly when stderr is the journal.
    #[default]
    Text,
    /// One JSON object per line.
    Json,
}

/// Journald's stream format: `<priority>message fields`.
#[derive(Debug, Clone, Copy)]
pub struct JournalFormat;

/// The syslog priority of a tracing level.
pub fn syslog_priority(level: Level) -> u8 {
    match level {
        Level::ERROR => 3,
        Level::WARN => 4,
        Level::INFO => 6,
        Level::DEBUG | Level::TRACE => 7,
    }
}

impl<S, N> FormatEvent<S, N> for JournalFormat
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        mut writer: Writer<'_>,
        event: &Event<'_>,
    ) -> fmt::Result {
        write!(writer, "<{}>", syslog_priority(*event.metadata().level()))?;
        ctx.field_format().format_fields(writer.by_ref(), event)?;
        writeln!(writer)
    }
}

/// Installs the global subscriber. Call once, first thing in `main`.
pub fn init(format: LogFormat) {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let journal = std::env::var_os("JOURNAL_STREAM").is_some();
    let tty = std::io::stderr().is_terminal();
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false);
    // A second init (tests) fails harmlessly.
    let _ = match (format, journal, tty) {
        (LogFormat::Json, _, _) => builder.json().with_ansi(false).try_init(),
        (LogFormat::Text, true, _) => builder
            .with_ansi(false)
            .event_format(JournalFormat)
            .try_init(),
        (LogFormat::Text, false, false) => builder.with_ansi(false).try_init(),
        (LogFormat::Text, false, true) => builder.try_init(),
    };
}
