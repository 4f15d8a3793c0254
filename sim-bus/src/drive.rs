//! The async shell: moves cycles from a [`Simulation`] to any `canbus` [`FrameSink`], paced
//! in real time or not, and writes the truth CSV. It takes its sink and its shutdown future as
//! arguments, so tests run it in-process on a channel with tokio's paused clock.

use std::future::Future;
use std::io::Write;
use std::time::Duration;

use canbus::transport::{BusError, FrameSink};
use canbus::{Frame, Timestamp};

use crate::sim::{Cycle, EndReason, SimError, Simulation};
use crate::truth;

/// How cycles are paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// One cycle per sensor period of wall time (a tokio interval; a missed tick delays the
    /// following ones instead of bursting).
    RealTime,
    /// As fast as the sink accepts frames.
    Fast,
}

/// What a drive did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Summary {
    /// Cycles run.
    pub cycles: u64,
    /// Frames sent (bursts count every copy).
    pub frames: u64,
    /// Why the run ended; `None` if the shutdown future fired first.
    pub end: Option<EndReason>,
}

/// Why a drive failed.
#[derive(Debug, thiserror::Error)]
pub enum DriveError {
    /// The simulation could not build a frame.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The sink failed (after backoff, for retryable faults).
    #[error("send frame: {0}")]
    Bus(BusError),
    /// The truth CSV could not be written.
    #[error("write truth CSV: {0}")]
    Truth(std::io::Error),
}

impl DriveError {
    /// True when the output's reader went away (a broken pipe on the log or the truth CSV,
    /// as after `sim-bus run --bus log:- | head`): nothing will read more, so a caller may
    /// stop quietly.
    pub fn is_output_closed(&self) -> bool {
        match self {
            DriveError::Bus(e) => e.is_output_closed(),
            DriveError::Truth(e) => e.kind() == std::io::ErrorKind::BrokenPipe,
            DriveError::Sim(_) => false,
        }
    }
}

/// How long a retryable send fault (full queue, interface down) is retried before giving up.
pub const SEND_RETRY_LIMIT: Duration = Duration::from_secs(5);

/// Runs `sim` to its end (or until `shutdown` completes) into `sink`.
///
/// `truth_out`, if given, receives the CSV header and one row per cycle. `on_cycle` is called
/// after each cycle has been sent (the binary's progress bar).
pub async fn drive<S, W>(
    sim: &mut Simulation,
    sink: &mut S,
    pacing: Pacing,
    mut truth_out: Option<&mut W>,
    shutdown: impl Future<Output = ()>,
    mut on_cycle: impl FnMut(&Cycle),
) -> Result<Summary, DriveError>
where
    S: FrameSink,
    W: Write,
{
    if let Some(w) = truth_out.as_mut() {
        writeln!(w, "{}", truth::header(&sim.wheel_positions())).map_err(DriveError::Truth)?;
    }
    let mut interval = tokio::time::interval(Duration::from_micros(sim.period_us()));
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    tokio::pin!(shutdown);
    let mut summary = Summary {
        cycles: 0,
        frames: 0,
        end: None,
    };
    loop {
        if pacing == Pacing::RealTime {
            tokio::select! {
                _ = interval.tick() => {}
                () = &mut shutdown => break,
            }
        }
        let Some(cycle) = sim.next_cycle()? else {
            break;
        };
        for frame in &cycle.frames {
            send_with_retry(sink, cycle.timestamp, frame).await?;
            summary.frames += 1;
        }
        if pacing == Pacing::RealTime {
            // A live bus has nothing to flush; a real-time log should be readable as it grows.
            sink.flush().await.map_err(DriveError::Bus)?;
        }
        if let Some(w) = truth_out.as_mut() {
            truth::write_row(w, &cycle.truth).map_err(DriveError::Truth)?;
        }
        summary.cycles += 1;
        on_cycle(&cycle);
    }
    sink.flush().await.map_err(DriveError::Bus)?;
    if let Some(w) = truth_out.as_mut() {
        w.flush().map_err(DriveError::Truth)?;
    }
    summary.end = sim.end_reason();
    Ok(summary)
}

/// Sends a frame, backing off (1 ms doubling to 100 ms) on a full transmit queue or an
/// interface that is down, for at most [`SEND_RETRY_LIMIT`].
async fn send_with_retry<S: FrameSink>(
    sink: &mut S,
    timestamp: Timestamp,
    frame: &Frame,
) -> Result<(), DriveError> {
    let mut backoff = Duration::from_millis(1);
    let mut waited = Duration::ZERO;
    loop {
        match sink.send(timestamp, frame).await {
            Ok(()) => return Ok(()),
            Err(e) if e.is_retryable() && waited < SEND_RETRY_LIMIT => {
                tokio::time::sleep(backoff).await;
                waited += backoff;
                backoff = (backoff * 2).min(Duration::from_millis(100));
            }
            Err(e) => return Err(DriveError::Bus(e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scenario;
    use canbus::transport::{FrameSource, channel};

    fn scenario() -> Scenario {
        Scenario::builtin("dry-asphalt").unwrap().unwrap()
    }

    #[tokio::test(start_paused = true)]
    async fn real_time_sends_one_cycle_per_period_and_stops_on_shutdown() {
        let mut sim = Simulation::new(&scenario()).unwrap();
        let (mut sink, mut source) = channel(4096);
        let start = tokio::time::Instant::now();
        let shutdown = tokio::time::sleep(Duration::from_millis(995));
        let mut arrivals = Vec::new();
        let summary = drive(
            &mut sim,
            &mut sink,
            Pacing::RealTime,
            None::<&mut Vec<u8>>,
            shutdown,
            |_| arrivals.push(tokio::time::Instant::now() - start),
        )
        .await
        .unwrap();
        // Ticks at 0, 10, ..., 990 ms: 100 cycles before the shutdown at 995 ms.
        assert_eq!(summary.cycles, 100);
        assert_eq!(summary.end, None);
        for (k, t) in arrivals.iter().enumerate() {
            assert_eq!(*t, Duration::from_millis(10 * k as u64));
        }
        drop(sink);
        let mut frames = 0;
        while let Some(r) = source.recv().await.unwrap() {
            frames += 1;
            assert!(r.frame.is_data());
        }
        assert_eq!(frames, summary.frames);
        assert_eq!(frames, 300);
    }

    #[tokio::test]
    async fn fast_runs_to_the_stop_and_writes_the_truth() {
        let mut sim = Simulation::new(&scenario()).unwrap();
        let (mut sink, mut source) = channel(8192);
        let mut csv = Vec::new();
        let summary = drive(
            &mut sim,
            &mut sink,
            Pacing::Fast,
            Some(&mut csv),
            std::future::pending(),
            |_| {},
        )
        .await
        .unwrap();
        assert_eq!(summary.end, Some(EndReason::Stopped));
        let text = String::from_utf8(csv).unwrap();
        assert_eq!(text.lines().count() as u64, summary.cycles + 1);
        drop(sink);
        let mut n = 0;
        while source.recv().await.unwrap().is_some() {
            n += 1;
        }
        assert_eq!(n, summary.frames);
    }

    #[tokio::test]
    async fn a_closed_sink_is_an_error() {
        let mut sim = Simulation::new(&scenario()).unwrap();
        let (mut sink, source) = channel(1);
        drop(source);
        let result = drive(
            &mut sim,
            &mut sink,
            Pacing::Fast,
            None::<&mut Vec<u8>>,
            std::future::pending(),
            |_| {},
        )
        .await;
        assert!(matches!(result, Err(DriveError::Bus(BusError::Closed))));
    }
}
