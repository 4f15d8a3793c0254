//! The async shell around the [`Pipeline`]: frames from a [`FrameSource`], outputs to a
//! [`FrameSink`], timers for timeouts, the counters summary and the systemd watchdog, and
//! bus-fault handling. [`run`] is the whole daemon; the binary only opens the transports.
//!
//! Bus faults: a receive or send that fails with a retryable error (interface down, full
//! transmit queue / ENOBUFS, which is also what bus-off looks like) is logged and retried
//! with exponential backoff from 10 ms to 1 s; it never spins and never ends the loop.
//! While sending is backed off, output sets are dropped and counted rather than queued:
//! a late speed estimate is worse than none. Other transport errors end the run with an
//! error (a deleted interface, an unwritable output file), except an output whose reader
//! went away (EPIPE: `estimatord replay --output - | head`): nothing will read more, so the
//! run ends quietly, as candump's does, and [`RunReport::output_closed`] says so.

use std::future::Future;
use std::time::Duration;

use canbus::transport::{BusError, FrameSink, FrameSource, Received};
use canbus::{CandumpError, Frame, Timestamp};
use futures::{FutureExt, StreamExt};
use tokio::time::Instant;

use crate::logging::LogFormat;
use crate::notify::{NoNotifier, Notifier};
use crate::pipeline::{Counters, Pipeline, RejectReason};
use crate::setup::Setup;

/// Frames handled per wake-up before timers and shutdown are looked at again.
const BATCH: usize = 256;
/// Backoff bounds for bus faults.
const BACKOFF_MIN: Duration = Duration::from_millis(10);
const BACKOFF_MAX: Duration = Duration::from_secs(1);
/// Default period of the live timeout check.
pub const DEFAULT_TICK: Duration = Duration::from_millis(10);

/// How [`run`] behaves.
pub struct RunOptions {
    /// Live bus: timeouts also advance on a timer (frame time + elapsed time). Off for
    /// replay, where time is only what the log says, so output is deterministic.
    pub live: bool,
    /// Skip and count malformed log lines instead of failing on the first one.
    pub skip_malformed: bool,
    /// Period of the one-line counters summary; `None` logs it only at the end.
    pub summary_interval: Option<Duration>,
    /// Period of the live timeout check.
    pub tick: Duration,
    /// Readiness, watchdog and status reports.
    pub notifier: Box<dyn Notifier>,
    /// Text of the READY status line (e.g. which bus).
    pub ready_status: String,
    /// How the counters summary is logged: one text line, or (JSON logs) one numeric field
    /// per counter.
    pub log_format: LogFormat,
}

impl std::fmt::Debug for RunOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunOptions")
            .field("live", &self.live)
            .field("skip_malformed", &self.skip_malformed)
            .field("summary_interval", &self.summary_interval)
            .field("tick", &self.tick)
            .field("log_format", &self.log_format)
            .finish_non_exhaustive()
    }
}

impl RunOptions {
    /// A live bus with the given summary period, no systemd.
    pub fn live(summary_interval: Option<Duration>) -> Self {
        Self {
            live: true,
            skip_malformed: false,
            summary_interval,
            tick: DEFAULT_TICK,
            notifier: Box::new(NoNotifier),
            ready_status: "running".into(),
            log_format: LogFormat::Text,
        }
    }

    /// Replay of a log: no timer-driven timeouts, no summary until the end.
    pub fn replay(skip_malformed: bool) -> Self {
        Self {
            live: false,
            skip_malformed,
            summary_interval: None,
            tick: DEFAULT_TICK,
            notifier: Box::new(NoNotifier),
            ready_status: "replaying".into(),
            log_format: LogFormat::Text,
        }
    }
}

/// What the shell counted, beside the pipeline's counters.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RunStats {
    /// Frames written to the sink.
    pub frames_sent: u64,
    /// Log lines skipped because their interface is not one of `interfaces`.
    pub other_interface: u64,
    /// Malformed log lines skipped.
    pub malformed_lines: u64,
    /// Receives that failed with a retryable error.
    pub rx_failures: u64,
    /// Frames the kernel dropped before the daemon read them (SocketCAN's `SO_RXQ_OVFL`:
    /// its receive queue was full).
    pub rx_dropped: u64,
    /// Sends that failed with a retryable error.
    pub tx_failures: u64,
    /// Output frames dropped while sending was failing or backed off.
    pub tx_dropped: u64,
}

/// How a run ended without error.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunReport {
    /// The pipeline's counters.
    pub counters: Counters,
    /// The shell's counters.
    pub stats: RunStats,
    /// True if the input ended (end of log); false on shutdown.
    pub input_ended: bool,
    /// True if the run stopped because the output's reader went away (a broken pipe).
    pub output_closed: bool,
}

/// Why a run stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A malformed log line (without `--skip-malformed`).
    #[error("input line {line}: {source} (use --skip-malformed to skip such lines)")]
    Malformed {
        /// 1-based line number.
        line: u64,
        /// Why it was rejected.
        source: CandumpError,
    },
    /// Receiving failed in a way retrying cannot fix.
    #[error("receive: {0}")]
    Receive(BusError),
    /// Sending failed in a way retrying cannot fix.
    #[error("send: {0}")]
    Send(BusError),
}

#[derive(Debug, Default)]
struct Backoff {
    current: Option<Duration>,
}

impl Backoff {
    fn next(&mut self) -> Duration {
        let d = self
            .current
            .map_or(BACKOFF_MIN, |c| c.saturating_mul(2).min(BACKOFF_MAX));
        self.current = Some(d);
        d
    }

    fn reset(&mut self) -> bool {
        self.current.take().is_some()
    }
}

/// Maps monotonic (tokio) time onto the frames' time base: the last frame's timestamp plus
/// the time elapsed since it was handled.
#[derive(Debug, Default)]
struct FrameClock {
    base: Option<(Timestamp, Instant)>,
}

impl FrameClock {
    fn observe(&mut self, ts: Timestamp) {
        self.base = Some((ts, Instant::now()));
    }

    fn now(&self) -> Option<Timestamp> {
        self.base.map(|(ts, at)| {
            ts.saturating_add_micros(u64::try_from(at.elapsed().as_micros()).unwrap_or(u64::MAX))
        })
    }
}

struct Shell<K> {
    sink: K,
    pipeline: Pipeline,
    out: Vec<Frame>,
    stats: RunStats,
    clock: FrameClock,
    tx_backoff: Backoff,
    tx_blocked_until: Option<Instant>,
    last_tx_log: Option<Instant>,
    malformed_log: MalformedLog,
    last_rx_dropped_log: Option<Instant>,
}

impl<K: FrameSink> Shell<K> {
    async fn handle(&mut self, rx: Received) -> Result<(), RunError> {
        self.clock.observe(rx.timestamp);
        let out = &mut self.out;
        self.pipeline
            .on_frame(rx.timestamp, &rx.frame, &mut |f| out.push(f));
        self.send_pending(rx.timestamp).await
    }

    async fn tick(&mut self) -> Result<(), RunError> {
        let Some(now) = self.clock.now() else {
            return Ok(());
        };
        let out = &mut self.out;
        self.pipeline.on_tick(now, &mut |f| out.push(f));
        self.send_pending(now).await
    }

    async fn send_pending(&mut self, ts: Timestamp) -> Result<(), RunError> {
        if self.out.is_empty() {
            return Ok(());
        }
        if let Some(until) = self.tx_blocked_until {
            if Instant::now() < until {
                self.stats.tx_dropped += self.out.len() as u64;
                self.out.clear();
                return Ok(());
            }
            self.tx_blocked_until = None;
        }
        let mut i = 0;
        while let Some(frame) = self.out.get(i).copied() {
            i += 1;
            match self.sink.send(ts, &frame).await {
                Ok(()) => {
                    self.stats.frames_sent += 1;
                    if self.tx_backoff.reset() {
                        tracing::info!(
                            failures = self.stats.tx_failures,
                            dropped = self.stats.tx_dropped,
                            "sending works again"
                        );
                    }
                }
                Err(e) if e.is_retryable() => {
                    self.stats.tx_failures += 1;
                    let delay = self.tx_backoff.next();
                    self.tx_blocked_until = Some(Instant::now() + delay);
                    // This frame and the rest of the set are dropped.
                    self.stats.tx_dropped += (self.out.len() - (i - 1)) as u64;
                    let now = Instant::now();
                    if self
                        .last_tx_log
                        .is_none_or(|t| now.duration_since(t) >= Duration::from_secs(1))
                    {
                        self.last_tx_log = Some(now);
                        tracing::warn!(
                            failures = self.stats.tx_failures,
                            dropped = self.stats.tx_dropped,
                            "send failed: {e}; dropping outputs, next attempt in {} ms",
                            delay.as_millis()
                        );
                    }
                    break;
                }
                Err(e) => {
                    self.out.clear();
                    return Err(RunError::Send(e));
                }
            }
        }
        self.out.clear();
        Ok(())
    }

    /// Takes the source's count of frames the kernel dropped, warning (at most once a
    /// second) when it grew.
    fn rx_dropped(&mut self, total: u64) {
        if total <= self.stats.rx_dropped {
            return;
        }
        let new = total - self.stats.rx_dropped;
        self.stats.rx_dropped = total;
        let now = Instant::now();
        if self
            .last_rx_dropped_log
            .is_none_or(|t| now.duration_since(t) >= Duration::from_secs(1))
        {
            self.last_rx_dropped_log = Some(now);
            tracing::warn!(
                rx_dropped = total,
                "the kernel dropped {new} received frames (socket receive queue full: the \
                 daemon fell behind)"
            );
        }
    }

    fn malformed(&mut self, line: u64, source: CandumpError) {
        self.stats.malformed_lines += 1;
        self.malformed_log.log(line, source);
    }
}

/// One-line summary of the counters, as logged every `summary_interval`.
pub fn summary_line(c: &Counters, s: &RunStats) -> String {
    let mut reasons = String::new();
    for r in RejectReason::ALL {
        if !reasons.is_empty() {
            reasons.push(' ');
        }
        reasons.push_str(r.as_str());
        reasons.push('=');
        reasons.push_str(&c.rejected_for(r).to_string());
    }
    format!(
        "frames in={} out={} sent={} accepted={} ignored={} rejected={} ({reasons}) \
         counter_lost={} error_frames={} bus_off={} timeouts wheel={} pressure={} accel={} \
         switch={} resumes={} malformed_lines={} other_interface={} time_backwards={} rx_failures={} rx_dropped={} \
         tx_failures={} tx_dropped={} clamped={} resets={} sensor_isolations={} \
         accel_full_scale={}",
        c.frames_in,
        c.frames_out,
        s.frames_sent,
        c.accepted,
        c.ignored,
        c.rejected_total(),
        c.counter_lost,
        c.error_frames,
        c.bus_off,
        c.wheel_timeouts,
        c.pressure_timeouts,
        c.accel_timeouts,
        c.brake_switch_timeouts,
        c.wheel_resumes,
        s.malformed_lines,
        s.other_interface,
        c.time_backwards,
        s.rx_failures,
        s.rx_dropped,
        s.tx_failures,
        s.tx_dropped,
        c.clamped_outputs,
        c.estimator_resets,
        c.sensor_isolations,
        c.accel_full_scale,
    )
}

/// Logs the counters summary: [`summary_line`] as the message in text logs; in JSON logs one
/// numeric field per counter (the same names, `timeouts wheel=` as `timeouts_wheel`, a
/// rejection reason `r` as `rejected_r`), with the message `counters`.
pub fn log_summary(format: LogFormat, c: &Counters, s: &RunStats) {
    match format {
        LogFormat::Text => tracing::info!("{}", summary_line(c, s)),
        LogFormat::Json => {
            let r = |reason| c.rejected_for(reason);
            tracing::info!(
                frames_in = c.frames_in,
                frames_out = c.frames_out,
                sent = s.frames_sent,
                accepted = c.accepted,
                ignored = c.ignored,
                rejected = c.rejected_total(),
                rejected_dlc = r(RejectReason::WrongDlc),
                rejected_checksum = r(RejectReason::BadChecksum),
                rejected_counter_repeated = r(RejectReason::CounterRepeated),
                rejected_counter_skipped = r(RejectReason::CounterSkipped),
                rejected_sna = r(RejectReason::NotAvailable),
                rejected_range = r(RejectReason::OutOfRange),
                counter_lost = c.counter_lost,
                error_frames = c.error_frames,
                bus_off = c.bus_off,
                timeouts_wheel = c.wheel_timeouts,
                timeouts_pressure = c.pressure_timeouts,
                timeouts_accel = c.accel_timeouts,
                timeouts_switch = c.brake_switch_timeouts,
                resumes = c.wheel_resumes,
                malformed_lines = s.malformed_lines,
                other_interface = s.other_interface,
                time_backwards = c.time_backwards,
                rx_failures = s.rx_failures,
                rx_dropped = s.rx_dropped,
                tx_failures = s.tx_failures,
                tx_dropped = s.tx_dropped,
                clamped = c.clamped_outputs,
                resets = c.estimator_resets,
                sensor_isolations = c.sensor_isolations,
                accel_full_scale = c.accel_full_scale,
                "counters"
            );
        }
    }
}

/// `Ok(true)` when sending failed because the output's reader is gone: the run ends there,
/// without an error.
fn output_closed(result: Result<(), RunError>) -> Result<bool, RunError> {
    match result {
        Ok(()) => Ok(false),
        Err(RunError::Send(e)) if e.is_output_closed() => {
            tracing::info!("output closed by its reader (broken pipe); stopping");
            Ok(true)
        }
        Err(e) => Err(e),
    }
}

fn earliest(deadlines: &[Option<Instant>]) -> Option<Instant> {
    deadlines.iter().flatten().min().copied()
}

/// Runs the daemon: reads `source` until it ends or `shutdown` completes, writes every
/// output frame to `sink`, and flushes it at the end.
pub async fn run<S, K>(
    source: S,
    sink: K,
    setup: &Setup,
    mut options: RunOptions,
    shutdown: impl Future<Output = ()>,
) -> Result<RunReport, RunError>
where
    S: FrameSource,
    K: FrameSink,
{
    let mut shell = Shell {
        sink,
        pipeline: setup.pipeline(),
        out: Vec::with_capacity(64),
        stats: RunStats::default(),
        clock: FrameClock::default(),
        tx_backoff: Backoff::default(),
        tx_blocked_until: None,
        last_tx_log: None,
        malformed_log: MalformedLog::default(),
        last_rx_dropped_log: None,
    };
    // The stream owns the source, so a receive interrupted by a timer is resumed, not lost.
    // Each item carries the source's drop count as of that receive.
    let frames = futures::stream::unfold(source, |mut s| async move {
        let r = s.recv().await;
        let counts = (s.rx_dropped(), s.other_interface());
        Some(((r, counts), s))
    });
    tokio::pin!(frames);
    tokio::pin!(shutdown);

    let notifier = &mut options.notifier;
    notifier.ready(&options.ready_status);
    let watchdog_every = notifier.watchdog_interval();
    if watchdog_every.is_some() {
        notifier.watchdog();
    }
    let start = Instant::now();
    let mut next_tick = options.live.then(|| start + options.tick);
    let mut next_summary = options.summary_interval.map(|d| start + d);
    let mut next_watchdog = watchdog_every.map(|d| start + d);
    let timer = tokio::time::sleep_until(start + BACKOFF_MAX);
    tokio::pin!(timer);
    let mut armed: Option<Instant> = None;
    let mut rx_backoff = Backoff::default();
    let mut input_ended = false;
    let mut closed = false;

    'outer: loop {
        let deadline = earliest(&[next_tick, next_summary, next_watchdog]);
        if deadline != armed {
            if let Some(d) = deadline {
                timer.as_mut().reset(d);
            }
            armed = deadline;
        }
        // One item from the stream (waiting), then up to BATCH more that are ready now. A due
        // timer also first takes what is ready: the tick's clock is the last frame's time plus
        // the time since, so after this process was paused (a loaded or virtual machine) the
        // frames queued meanwhile, which arrived on time, must be handled before it, or their
        // wheels would be timed out for the pause.
        let first = tokio::select! {
            biased;
            () = &mut shutdown => {
                tracing::info!("shutdown requested");
                break 'outer;
            }
            () = &mut timer, if armed.is_some() => {
                armed = None;
                None
            }
            item = frames.next() => Some(item),
        };
        let mut waiting = first;
        for _ in 0..BATCH {
            let item = match waiting.take() {
                Some(item) => item,
                None => match frames.next().now_or_never() {
                    Some(next) => next,
                    None => break,
                },
            };
            let item = item.map(|(r, (dropped, other_interface))| {
                shell.rx_dropped(dropped);
                shell.stats.other_interface = other_interface;
                r
            });
            match item {
                None | Some(Ok(None)) => {
                    input_ended = true;
                    break 'outer;
                }
                Some(Ok(Some(rx))) => {
                    rx_backoff.reset();
                    if output_closed(shell.handle(rx).await)? {
                        closed = true;
                        break 'outer;
                    }
                }
                Some(Err(BusError::Malformed { line, source })) => {
                    if options.skip_malformed {
                        shell.malformed(line, source);
                    } else {
                        return Err(RunError::Malformed { line, source });
                    }
                }
                Some(Err(e)) if e.is_retryable() => {
                    shell.stats.rx_failures += 1;
                    let delay = rx_backoff.next();
                    tracing::warn!(
                        failures = shell.stats.rx_failures,
                        "receive failed: {e}; retrying in {} ms",
                        delay.as_millis()
                    );
                    tokio::select! {
                        biased;
                        () = &mut shutdown => {
                            tracing::info!("shutdown requested");
                            break 'outer;
                        }
                        () = tokio::time::sleep(delay) => {}
                    }
                    break;
                }
                Some(Err(e)) => return Err(RunError::Receive(e)),
            }
        }
        let now = Instant::now();
        if next_tick.is_some_and(|t| t <= now) {
            next_tick = Some(now + options.tick);
            if output_closed(shell.tick().await)? {
                closed = true;
                break 'outer;
            }
        }
        if let Some(d) = options.summary_interval {
            if next_summary.is_some_and(|t| t <= now) {
                next_summary = Some(now + d);
                let (c, s) = (shell.pipeline.counters(), &shell.stats);
                log_summary(options.log_format, c, s);
                notifier.status(&summary_line(c, s));
            }
        }
        if let Some(d) = watchdog_every {
            if next_watchdog.is_some_and(|t| t <= now) {
                next_watchdog = Some(now + d);
                notifier.watchdog();
            }
        }
    }

    notifier.stopping();
    if !closed {
        closed = output_closed(shell.sink.flush().await.map_err(RunError::Send))?;
    }
    let report = RunReport {
        counters: shell.pipeline.counters().clone(),
        stats: shell.stats,
        input_ended,
        output_closed: closed,
    };
    log_closing(options.log_format, &report);
    Ok(report)
}

/// The closing lines of a run: a warning if no frame came at all, then the final summary.
pub(crate) fn log_closing(format: LogFormat, report: &RunReport) {
    if report.counters.frames_in == 0 {
        if report.input_ended {
            tracing::warn!("no frames in the input");
        } else {
            tracing::warn!("no frames received");
        }
    }
    log_summary(format, &report.counters, &report.stats);
}

/// The rate-limited warning for skipped input lines (at most one a second, with a count of
/// those it held back), shared by the async shell and the file replay.
#[derive(Debug, Default)]
pub(crate) struct MalformedLog {
    last: Option<Instant>,
    suppressed: u64,
}

impl MalformedLog {
    pub(crate) fn log(&mut self, line: u64, source: CandumpError) {
        let now = Instant::now();
        if self
            .last
            .is_none_or(|t| now.duration_since(t) >= Duration::from_secs(1))
        {
            self.last = Some(now);
            let suppressed = std::mem::take(&mut self.suppressed);
            tracing::warn!(suppressed, "skipping malformed input line {line}: {source}");
        } else {
            self.suppressed += 1;
        }
    }
}
