//! `estimatord replay` on regular files: a synchronous loop, and batches of logs replayed in
//! parallel.
//!
//! A log file cannot stall like a bus, so the async shell of [`crate::service::run`] (timers,
//! backoff, a blocking-pool hand-off per read and write) buys it nothing and costs most of
//! the replay's time. Here lines are parsed where they lie in a large read buffer, every
//! output frame is formatted straight into a large write buffer, and nothing is allocated
//! per frame. The pipeline is the same, so the output bytes are the same as the async path
//! writes for the same input (a test checks it); so are the counters and the log lines.
//! Input from a pipe, a FIFO or a terminal keeps the async path (`cli`): a read there can
//! block for as long as the writer likes, and the daemon must still stop on a signal.
//!
//! A batch runs each log on its own pipeline (its own estimator state) on worker threads,
//! one per core at most; a signal stops every worker at its next read.

use std::fs::File;
use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use canbus::candump::parse_line;
use canbus::transport::{BusError, MAX_LOG_LINE};
use canbus::{CandumpError, LineFormatter};

use crate::cli::CliError;
use crate::logging::LogFormat;
use crate::service::{RunError, RunReport, RunStats, log_closing};
use crate::setup::Setup;

/// Bytes asked for per read: a few thousand lines, so the syscalls per frame are few, while
/// a batch's buffers stay far inside the RSS budget.
const READ_CHUNK: usize = 128 * 1024;
/// Output is written once this much is buffered.
const WRITE_CHUNK: usize = 128 * 1024;

/// How one log is replayed.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// Skip and count malformed lines instead of failing on the first one.
    pub skip_malformed: bool,
    /// Read only the lines of these interfaces (empty: every line).
    pub interfaces: Vec<String>,
    /// Interface name written on output lines; `None`: the input line's.
    pub output_interface: Option<String>,
    /// How the counters summary is logged.
    pub log_format: LogFormat,
}

/// One log to replay and where its output goes; `-` is stdin or stdout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReplayJob {
    /// The candump log read.
    pub input: PathBuf,
    /// The candump log written (created or truncated).
    pub output: PathBuf,
}

/// True when `path` (`-`: stdin) is a regular file: then [`replay_log`] can read it without
/// ever blocking on a writer, and the synchronous path applies.
pub fn is_regular_input(path: &Path) -> bool {
    if path.as_os_str() == "-" {
        canbus::FileId::of_stdin().is_some()
    } else {
        std::fs::metadata(path).is_ok_and(|m| m.is_file())
    }
}

/// Replays a candump log from `input` to `output`, until the input ends, `stop` is set (it is
/// looked at before every read) or the output's reader goes away. Output is flushed before
/// returning, also on a malformed line.
pub fn replay_log(
    setup: &Setup,
    input: impl Read,
    mut output: impl Write,
    options: &ReplayOptions,
    stop: &AtomicBool,
) -> Result<RunReport, RunError> {
    let mut pipeline = setup.pipeline();
    let mut lines = Lines::new(input, stop);
    let mut formatter = LineFormatter::new(options.output_interface.as_deref().unwrap_or("vcan0"));
    // Room for a full chunk plus the output set of the frame that crossed it.
    let mut out: Vec<u8> = Vec::with_capacity(WRITE_CHUNK + 4096);
    let mut stats = RunStats::default();
    let mut malformed = crate::service::MalformedLog::default();
    let mut input_ended = false;
    let mut output_closed = false;

    let ended: Result<(), RunError> = loop {
        let parsed = match lines.next() {
            Ok(Next::Line(line)) => parse_line(line),
            Ok(Next::TooLong) => Err(CandumpError::LineTooLong { max: MAX_LOG_LINE }),
            Ok(Next::End) => {
                input_ended = true;
                break Ok(());
            }
            Ok(Next::Stopped) => break Ok(()),
            Err(source) => {
                break Err(RunError::Receive(BusError::Io {
                    op: "read log",
                    source,
                }));
            }
        };
        match parsed {
            Ok(record)
                if !options.interfaces.is_empty()
                    && !options.interfaces.iter().any(|i| i == record.interface) =>
            {
                stats.other_interface += 1;
            }
            Ok(record) => {
                // Outputs carry the input's interface unless one was given; the formatter
                // is made again only when the interface changes (rarely: a two-bus log).
                if options.output_interface.is_none() && formatter.interface() != record.interface {
                    formatter = LineFormatter::new(record.interface);
                }
                let (ts, frame) = (record.timestamp, record.frame);
                let sent = &mut stats.frames_sent;
                pipeline.on_frame(ts, &frame, &mut |f| {
                    formatter.format(&mut out, ts, &f);
                    *sent += 1;
                });
            }
            Err(CandumpError::Empty) => continue,
            Err(source) if options.skip_malformed => {
                stats.malformed_lines += 1;
                malformed.log(lines.line_number, source);
            }
            Err(source) => {
                break Err(RunError::Malformed {
                    line: lines.line_number,
                    source,
                });
            }
        }
        if out.len() >= WRITE_CHUNK {
            match write_out(&mut output, &out) {
                Ok(false) => out.clear(),
                Ok(true) => {
                    output_closed = true;
                    break Ok(());
                }
                Err(e) => break Err(e),
            }
        }
    };
    if !output_closed {
        let flushed = write_out(&mut output, &out).and_then(|closed| {
            if closed {
                return Ok(true);
            }
            write_out_result(output.flush())
        });
        match flushed {
            Ok(closed) => output_closed = closed,
            // The first error is the one to report.
            Err(e) if ended.is_ok() => return Err(e),
            Err(_) => {}
        }
    }
    ended?;
    let report = RunReport {
        counters: pipeline.counters().clone(),
        stats,
        input_ended,
        output_closed,
    };
    // The same closing lines as `service::run`.
    log_closing(options.log_format, &report);
    Ok(report)
}

/// Writes `bytes`; `Ok(true)` when the output's reader is gone (EPIPE), which ends the run
/// quietly, as in `service::run`.
fn write_out(output: &mut impl Write, bytes: &[u8]) -> Result<bool, RunError> {
    if bytes.is_empty() {
        return Ok(false);
    }
    write_out_result(output.write_all(bytes))
}

fn write_out_result(result: std::io::Result<()>) -> Result<bool, RunError> {
    match result {
        Ok(()) => Ok(false),
        Err(source) => {
            let e = BusError::Io {
                op: "write log",
                source,
            };
            if e.is_output_closed() {
                tracing::info!("output closed by its reader (broken pipe); stopping");
                Ok(true)
            } else {
                Err(RunError::Send(e))
            }
        }
    }
}

/// What [`Lines::next`] found.
enum Next<'a> {
    /// A line, without its `\n`.
    Line(&'a [u8]),
    /// A line longer than [`MAX_LOG_LINE`], consumed whole.
    TooLong,
    /// End of input.
    End,
    /// `stop` was set.
    Stopped,
}

/// Lines of a reader, handed out in place from one buffer, with the numbering and the
/// over-long-line rule of `canbus::transport::LogSource`.
struct Lines<'s, R> {
    reader: R,
    buf: Vec<u8>,
    start: usize,
    end: usize,
    eof: bool,
    /// Inside a line already known to be too long: drop bytes up to its newline.
    skipping: bool,
    /// Lines read so far (the number of the last line handed out).
    line_number: u64,
    stop: &'s AtomicBool,
}

impl<'s, R: Read> Lines<'s, R> {
    fn new(reader: R, stop: &'s AtomicBool) -> Self {
        Self {
            reader,
            buf: vec![0; READ_CHUNK],
            start: 0,
            end: 0,
            eof: false,
            skipping: false,
            line_number: 0,
            stop,
        }
    }

    fn next(&mut self) -> std::io::Result<Next<'_>> {
        loop {
            let pending = self.buf.get(self.start..self.end).unwrap_or_default();
            let newline = find_newline(pending);
            if newline.is_some() || (self.eof && (self.start < self.end || self.skipping)) {
                let len = newline.unwrap_or(pending.len());
                let (from, to) = (self.start, self.start + len);
                self.start = newline.map_or(self.end, |_| to + 1);
                self.line_number += 1;
                if std::mem::take(&mut self.skipping) || len > MAX_LOG_LINE {
                    return Ok(Next::TooLong);
                }
                return Ok(Next::Line(self.buf.get(from..to).unwrap_or_default()));
            }
            if self.eof {
                return Ok(Next::End);
            }
            if pending.len() > MAX_LOG_LINE {
                // Too long already: nothing of it is needed, only where it ends.
                self.skipping = true;
                self.start = self.end;
            }
            if self.stop.load(Ordering::Relaxed) {
                return Ok(Next::Stopped);
            }
            // Keep the partial line, read after it.
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
            let free = self.buf.get_mut(self.end..).unwrap_or_default();
            match self.reader.read(free) {
                Ok(0) => self.eof = true,
                Ok(n) => self.end += n,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
    }
}

/// Position of the first `\n`, eight bytes at a time (a candump line is about 45 bytes).
#[inline]
fn find_newline(s: &[u8]) -> Option<usize> {
    const ONES: u64 = 0x0101_0101_0101_0101;
    const HIGHS: u64 = 0x8080_8080_8080_8080;
    const NEWLINES: u64 = ONES * b'\n' as u64;
    let mut chunks = s.chunks_exact(8);
    let mut base = 0;
    for chunk in &mut chunks {
        let Ok(bytes) = <[u8; 8]>::try_from(chunk) else {
            break;
        };
        let x = u64::from_le_bytes(bytes) ^ NEWLINES;
        // The lowest set high bit marks the first zero byte of x (exact for the lowest one).
        let zero = x.wrapping_sub(ONES) & !x & HIGHS;
        if zero != 0 {
            return Some(base + (zero.trailing_zeros() / 8) as usize);
        }
        base += 8;
    }
    chunks
        .remainder()
        .iter()
        .position(|&b| b == b'\n')
        .map(|i| base + i)
}

fn open_input(path: &Path) -> Result<File, CliError> {
    let opened = if path.as_os_str() == "-" {
        // A duplicate of fd 0, read without std's own stdin buffer.
        use std::os::fd::AsFd;
        std::io::stdin()
            .as_fd()
            .try_clone_to_owned()
            .map(File::from)
    } else {
        File::open(path)
    };
    opened.map_err(|source| CliError::Open {
        what: "input log",
        spec: path.display().to_string(),
        source: BusError::OpenLog {
            path: path.to_path_buf(),
            source,
        },
    })
}

fn create_output(path: &Path) -> Result<File, CliError> {
    let created = if path.as_os_str() == "-" {
        // A duplicate of fd 1: std's stdout is line-buffered, this is not.
        use std::os::fd::AsFd;
        std::io::stdout()
            .as_fd()
            .try_clone_to_owned()
            .map(File::from)
    } else {
        File::create(path)
    };
    created.map_err(|source| CliError::Open {
        what: "output log",
        spec: path.display().to_string(),
        source: BusError::OpenLog {
            path: path.to_path_buf(),
            source,
        },
    })
}

fn run_job(
    setup: &Setup,
    job: &ReplayJob,
    options: &ReplayOptions,
    stop: &AtomicBool,
) -> Result<RunReport, CliError> {
    // Checked before the output is created, so a bad name truncates nothing.
    if let Some(name) = &options.output_interface {
        canbus::validate_interface(name).map_err(|e| CliError::Open {
            what: "output log",
            spec: job.output.display().to_string(),
            source: BusError::InvalidInterface(e),
        })?;
    }
    let input = open_input(&job.input)?;
    let output = create_output(&job.output)?;
    let report = replay_log(setup, input, output, options, stop)?;
    if !report.input_ended && !report.output_closed {
        tracing::warn!("replay interrupted before the end of the input");
    }
    Ok(report)
}

/// Replays every job, each on its own pipeline, on up to one worker thread per core (the
/// order of the results is the order of `jobs`). SIGTERM or SIGINT stops all of them at their
/// next read; each still flushes what it has. With more than one job, every log line of a
/// job names its input.
pub fn run_jobs(
    setup: &Setup,
    jobs: &[ReplayJob],
    options: &ReplayOptions,
) -> Result<Vec<Result<RunReport, CliError>>, CliError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(CliError::Runtime)?;
    let shutdown = {
        let _entered = rt.enter();
        crate::cli::shutdown_signal().map_err(CliError::Runtime)?
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let workers = jobs.len().min(cores).max(1);
    let stop = AtomicBool::new(false);
    let next = AtomicUsize::new(0);
    let finished = AtomicUsize::new(0);
    let all_done = tokio::sync::Notify::new();
    let batch = jobs.len() > 1;

    let mut results: Vec<Option<Result<RunReport, CliError>>> =
        std::iter::repeat_with(|| None).take(jobs.len()).collect();
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|| {
                    // Counted when the worker ends, by a panic too: else the main thread would
                    // wait for it until a signal.
                    let _finished = WorkerDone {
                        finished: &finished,
                        workers,
                        all_done: &all_done,
                        stop: &stop,
                    };
                    let mut done = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(job) = jobs.get(i) else { break };
                        let span = batch.then(|| {
                            tracing::info_span!("replay", input = %job.input.display()).entered()
                        });
                        let result = run_job(setup, job, options, &stop);
                        if let (true, Err(e)) = (batch, &result) {
                            tracing::error!("{e}");
                        }
                        drop(span);
                        done.push((i, result));
                    }
                    done
                })
            })
            .collect();
        rt.block_on(async {
            tokio::select! {
                () = shutdown => {
                    tracing::info!("shutdown requested");
                    stop.store(true, Ordering::Relaxed);
                }
                () = all_done.notified() => {}
            }
        });
        for handle in handles {
            match handle.join() {
                Ok(done) => {
                    for (i, result) in done {
                        if let Some(slot) = results.get_mut(i) {
                            *slot = Some(result);
                        }
                    }
                }
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
    });
    rt.shutdown_background();
    // Every index was taken by exactly one worker.
    Ok(results.into_iter().flatten().collect())
}

/// A replay worker's end, counted when it is dropped: the last worker to end, by returning or
/// by a panic, wakes the main thread. A panic also stops the other workers at their next
/// read: the replay ends with it instead of running every job left first.
struct WorkerDone<'a> {
    finished: &'a AtomicUsize,
    workers: usize,
    all_done: &'a tokio::sync::Notify,
    stop: &'a AtomicBool,
}

impl Drop for WorkerDone<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.stop.store(true, Ordering::Relaxed);
        }
        if self.finished.fetch_add(1, Ordering::AcqRel) + 1 == self.workers {
            // Stores a permit if the main thread is not waiting yet.
            self.all_done.notify_one();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_worker_that_panics_still_counts_as_ended_and_stops_the_others() {
        let finished = AtomicUsize::new(0);
        let all_done = tokio::sync::Notify::new();
        let stop = AtomicBool::new(false);
        let workers = 2;
        let done = || WorkerDone {
            finished: &finished,
            workers,
            all_done: &all_done,
            stop: &stop,
        };
        std::thread::scope(|scope| {
            let ok = scope.spawn(|| {
                let _done = done();
            });
            let panics = scope.spawn(|| {
                let _done = done();
                panic!("a worker's bug");
            });
            assert!(ok.join().is_ok());
            assert!(panics.join().is_err());
        });
        assert_eq!(finished.load(Ordering::Acquire), workers);
        assert!(
            stop.load(Ordering::Relaxed),
            "a panic stops the other workers"
        );
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        // The permit the last one stored: `notified` returns at once.
        rt.block_on(async {
            tokio::time::timeout(std::time::Duration::from_secs(60), all_done.notified())
                .await
                .expect("the last worker's end wakes the main thread")
        });
    }

    #[test]
    fn finds_newlines_at_every_position() {
        for len in 0..40 {
            for at in 0..len {
                let mut s = vec![b'x'; len];
                s[at] = b'\n';
                if at + 3 < len {
                    s[at + 3] = b'\n';
                }
                assert_eq!(find_newline(&s), Some(at), "len {len} at {at}");
            }
            assert_eq!(find_newline(&vec![b'x'; len]), None);
        }
        // Bytes that differ from '\n' in one bit, or are 0x0A + 0x80, are not newlines.
        let tricky = [0x0B, 0x08, 0x8A, 0x0A ^ 0x01, 0x00, 0xFF, 0x09, 0x8B, b'\n'];
        assert_eq!(find_newline(&tricky), Some(8));
    }

    fn lines_of(text: &[u8], chunk: usize) -> Vec<String> {
        let stop = AtomicBool::new(false);
        // A reader that returns at most `chunk` bytes per read, as a pipe might.
        struct Trickle<'a>(&'a [u8], usize);
        impl Read for Trickle<'_> {
            fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
                let n = self.0.len().min(self.1).min(buf.len());
                buf[..n].copy_from_slice(&self.0[..n]);
                self.0 = &self.0[n..];
                Ok(n)
            }
        }
        let mut lines = Lines::new(Trickle(text, chunk), &stop);
        let mut out = Vec::new();
        loop {
            let n = lines.line_number;
            match lines.next().unwrap() {
                Next::Line(l) => out.push(format!("{}:{}", n + 1, String::from_utf8_lossy(l))),
                Next::TooLong => out.push(format!("{}:too long", n + 1)),
                Next::End => break,
                Next::Stopped => unreachable!(),
            }
        }
        out
    }

    #[test]
    fn lines_are_numbered_and_over_long_ones_consumed_whole() {
        let long = "A".repeat(MAX_LOG_LINE + 1);
        let just = "B".repeat(MAX_LOG_LINE);
        let text = format!("one\n\ntwo\r\n{long}\n{just}\nlast");
        let want = [
            "1:one".to_owned(),
            "2:".to_owned(),
            "3:two\r".to_owned(),
            "4:too long".to_owned(),
            format!("5:{just}"),
            "6:last".to_owned(),
        ];
        for chunk in [1, 7, 64, 100_000] {
            assert_eq!(lines_of(text.as_bytes(), chunk), want, "chunk {chunk}");
        }
        // An over-long last line without a newline, and a huge one spanning many reads.
        let huge = "C".repeat(3 * READ_CHUNK);
        let text = format!("x\n{huge}\ny\n{long}");
        assert_eq!(
            lines_of(text.as_bytes(), 100_000),
            ["1:x", "2:too long", "3:y", "4:too long"]
        );
        assert!(lines_of(b"", 10).is_empty());
        assert_eq!(lines_of(b"\n", 10), ["1:"]);
    }
}
