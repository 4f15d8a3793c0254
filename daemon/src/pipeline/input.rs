//! Input messages: the frame-level checks (DLC, checksum, alive counter), the decoding of
//! each mapped signal, and what a rejection says in the log.

use dbc::{CounterStatus, DecodeError, E2e, E2eError, Signal};

use super::MAX_INPUT_FIELDS;
use super::counters::{Counters, RejectReason};
use crate::mapping::InputRole;

#[derive(Debug, Clone)]
pub(super) struct Input {
    pub(super) id: u32,
    pub(super) name: String,
    pub(super) size: usize,
    pub(super) e2e: Option<E2e>,
    pub(super) tracker: Option<dbc::CounterTracker>,
    pub(super) timeout_us: u64,
    /// Last frame with this id that passed the DLC check (accepted or not).
    pub(super) last_seen_us: Option<u64>,
    pub(super) fields: Vec<(Signal, InputRole, f64)>,
    pub(super) triggers: Vec<usize>,
}

impl Input {
    /// Frame-level checks (`Err`: nothing of the frame is used), then every mapped signal:
    /// a signal that is SNA or out of range is left `None` in `values` and the first such
    /// problem is returned as `Ok(Some(..))`.
    pub(super) fn check(
        &mut self,
        now_us: u64,
        data: &[u8],
        values: &mut [Option<f64>; MAX_INPUT_FIELDS],
        counters: &mut Counters,
    ) -> Result<Option<Rejection>, Rejection> {
        if data.len() != self.size {
            return Err(Rejection::Dlc {
                expected: self.size,
                found: data.len(),
            });
        }
        // A message silent for longer than its timeout starts a fresh counter sequence.
        let silent = self
            .last_seen_us
            .is_some_and(|t| now_us.saturating_sub(t) > self.timeout_us);
        self.last_seen_us = Some(now_us);
        if let Some(e2e) = &self.e2e {
            let counter = e2e.check(self.id, data).map_err(Rejection::Checksum)?;
            if let Some(tracker) = &mut self.tracker {
                if silent {
                    tracker.reset();
                }
                match tracker.observe(counter) {
                    CounterStatus::Ok | CounterStatus::Resync => {}
                    CounterStatus::Lost { lost } => counters.counter_lost += u64::from(lost),
                    status => return Err(Rejection::Counter(status)),
                }
            }
        }
        let mut first_bad = None;
        for ((i, (signal, _, to_si)), slot) in self.fields.iter().enumerate().zip(values.iter_mut())
        {
            let value = signal.decode(data).map(|raw| raw * to_si).and_then(|v| {
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(DecodeError::NotFinite)
                }
            });
            match value {
                Ok(v) => *slot = Some(v),
                Err(e) => {
                    *slot = None;
                    first_bad.get_or_insert(Rejection::Signal(e, i));
                }
            }
        }
        Ok(first_bad)
    }
}

/// Why a frame was rejected, with the detail for the log line.
#[derive(Debug, Clone, Copy)]
pub(super) enum Rejection {
    Dlc { expected: usize, found: usize },
    Checksum(E2eError),
    Counter(CounterStatus),
    Signal(DecodeError, usize),
}

/// A rejection's log text, written when the line is formatted.
pub(super) struct RejectionDetail<'a> {
    pub(super) rejection: Rejection,
    /// The signal's name, for `Rejection::Signal`.
    pub(super) field: &'a str,
}

impl std::fmt::Display for RejectionDetail<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.rejection {
            Rejection::Dlc { expected, found } => {
                write!(f, "wrong DLC: expected {expected} bytes, found {found}")
            }
            Rejection::Checksum(e) => write!(f, "{e}"),
            Rejection::Counter(CounterStatus::Repeated) => f.write_str("alive counter repeated"),
            Rejection::Counter(CounterStatus::Skipped { expected, found }) => {
                write!(
                    f,
                    "alive counter skipped: expected {expected}, found {found}"
                )
            }
            Rejection::Counter(s) => write!(f, "alive counter {s:?}"),
            Rejection::Signal(e, _) => write!(f, "{}: {e}", self.field),
        }
    }
}

impl Rejection {
    pub(super) fn reason(&self) -> RejectReason {
        match self {
            Rejection::Dlc { .. } => RejectReason::WrongDlc,
            Rejection::Checksum(_) => RejectReason::BadChecksum,
            Rejection::Counter(CounterStatus::Repeated) => RejectReason::CounterRepeated,
            Rejection::Counter(_) => RejectReason::CounterSkipped,
            Rejection::Signal(DecodeError::NotAvailable, _) => RejectReason::NotAvailable,
            Rejection::Signal(..) => RejectReason::OutOfRange,
        }
    }
}
