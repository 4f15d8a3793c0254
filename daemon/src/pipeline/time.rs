//! The pipeline's sense of time: a monotonic clock over the frames' timestamps, and the
//! throttles that keep a flood of identical log lines down to one a second.

use super::counters::RejectReason;

/// Logs one kind of line at most once per interval, counting what it held back.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Throttle {
    pub(super) last_us: Option<u64>,
    pub(super) suppressed: u64,
}

/// Interval between two log lines of one kind (a rejection reason, time going backwards).
pub(super) const LOG_INTERVAL_US: u64 = 1_000_000;

impl Throttle {
    /// `Some(suppressed since the last line)` when a line may be logged now.
    pub(super) fn allow(&mut self, now_us: u64) -> Option<u64> {
        let due = match self.last_us {
            None => true,
            Some(t) => now_us < t || now_us - t >= LOG_INTERVAL_US,
        };
        if due {
            self.last_us = Some(now_us);
            Some(std::mem::take(&mut self.suppressed))
        } else {
            self.suppressed += 1;
            None
        }
    }
}

/// A [`Throttle`] per rejection reason.
#[derive(Debug, Clone, Default)]
pub(super) struct RateLimiter {
    pub(super) reasons: [Throttle; 6],
}

impl RateLimiter {
    /// `Some(suppressed since the last line)` when a line may be logged now.
    pub(super) fn allow(&mut self, reason: RejectReason, now_us: u64) -> Option<u64> {
        self.reasons.get_mut(reason.index())?.allow(now_us)
    }
}

/// The pipeline's clock: monotonic, whatever the frames' timestamps do.
///
/// It advances by the step between a frame's timestamp and the one before it. A frame
/// stamped before its predecessor is processed at the last good time (a zero-length step:
/// nothing is dropped). What comes next decides which time line goes on:
/// - a frame back on the earlier time line: the step back was a lone stray frame, and time
///   goes on from the last good frame as if it had not been there;
/// - a frame on the new time line (a log spliced from two recordings, a wall clock set back
///   under a live bus: the kernel stamps frames with CLOCK_REALTIME): the clock follows it
///   from there, keeping its spacing. Clamping to the last good time instead would freeze
///   every estimator until the new timestamps caught up with the old ones.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct MonotonicClock {
    /// The last frame's timestamp and the clock's time for it.
    pub(super) last: Option<(u64, u64)>,
    /// While the last frame went back: the last good frame's timestamp and time.
    pub(super) before_back: Option<(u64, u64)>,
}

impl MonotonicClock {
    /// The clock's time for a frame stamped `stamp_us`, and how far the stamp went back
    /// from the frame before (0 if it did not).
    pub(super) fn frame(&mut self, stamp_us: u64) -> (u64, u64) {
        let (now, back) = match (self.last, self.before_back) {
            (None, _) => (stamp_us, 0),
            (Some(_), Some((good_stamp, good_time))) if stamp_us >= good_stamp => {
                (good_time.saturating_add(stamp_us - good_stamp), 0)
            }
            (Some((last_stamp, time)), _) if stamp_us >= last_stamp => {
                (time.saturating_add(stamp_us - last_stamp), 0)
            }
            (Some((last_stamp, time)), _) => (time, last_stamp - stamp_us),
        };
        self.before_back = if back > 0 {
            self.before_back.or(self.last)
        } else {
            None
        };
        self.last = Some((stamp_us, now));
        (now, back)
    }

    /// The clock's time at `stamp_us` on the last frame's time line without a frame (a
    /// timer); never before the last frame's time.
    pub(super) fn at(&self, stamp_us: u64) -> u64 {
        match self.last {
            None => stamp_us,
            Some((last_stamp, time)) => time.saturating_add(stamp_us.saturating_sub(last_stamp)),
        }
    }
}

/// The input-timing lines: one throttle per kind, so a logger that drops frames every
/// second gives one line a second per kind with the count held back, not one per gap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum TimingEvent {
    WheelTimeout,
    WheelResume,
    PressureTimeout,
    PressureResume,
    AccelTimeout,
    AccelResume,
    SwitchTimeout,
    SwitchResume,
    /// An acceleration sample at its signal's full scale, left out.
    AccelFullScale,
}

/// A [`Throttle`] per [`TimingEvent`].
#[derive(Debug, Clone, Default)]
pub(super) struct TimingLog {
    events: [Throttle; 9],
}

impl TimingLog {
    /// `Some(suppressed since the last line)` when a line of this kind may be logged now.
    pub(super) fn allow(&mut self, event: TimingEvent, now_us: u64) -> Option<u64> {
        self.events.get_mut(event as usize)?.allow(now_us)
    }
}

/// A frame time, µs, written in a log line as seconds (`1718031234.567890`): the time of
/// the log being replayed, or the kernel's receive time on a live bus, so a line can be
/// matched to the frame that caused it.
#[derive(Debug, Clone, Copy)]
pub(super) struct LogTime(pub(super) u64);

impl std::fmt::Display for LogTime {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{:06}", self.0 / 1_000_000, self.0 % 1_000_000)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::counters::RejectReason;

    #[test]
    fn log_time_is_seconds_with_microseconds() {
        assert_eq!(
            LogTime(1_718_031_234_567_890).to_string(),
            "1718031234.567890"
        );
        assert_eq!(LogTime(5).to_string(), "0.000005");
    }

    #[test]
    fn rate_limiter_counts_what_it_holds_back() {
        let mut r = RateLimiter::default();
        assert_eq!(r.allow(RejectReason::BadChecksum, 0), Some(0));
        for t in 1..10 {
            assert_eq!(r.allow(RejectReason::BadChecksum, t * 1000), None);
        }
        // Other reasons are limited separately.
        assert_eq!(r.allow(RejectReason::WrongDlc, 5000), Some(0));
        assert_eq!(r.allow(RejectReason::BadChecksum, 1_000_000), Some(9));
        assert_eq!(r.allow(RejectReason::BadChecksum, 1_000_001), None);
        // Time going backwards (a spliced log) does not silence it for good.
        assert_eq!(r.allow(RejectReason::BadChecksum, 10), Some(1));
    }

    #[test]
    fn the_clock_follows_a_new_time_line_after_a_step_back() {
        let mut c = MonotonicClock::default();
        assert_eq!(c.at(5), 5);
        assert_eq!(c.frame(1_000), (1_000, 0));
        assert_eq!(c.frame(1_010), (1_010, 0));
        // Back by 510: processed at the last good time.
        assert_eq!(c.frame(500), (1_010, 510));
        // The next frame stays on the new time line: on with its spacing.
        assert_eq!(c.frame(510), (1_020, 0));
        assert_eq!(c.frame(510), (1_020, 0));
        // A timer on the last frame's time line, never before that frame.
        assert_eq!(c.at(530), 1_040);
        assert_eq!(c.at(0), 1_020);
        // Now the old time line is history: 1_015 is just later.
        assert_eq!(c.frame(1_015), (1_525, 0));
    }

    #[test]
    fn a_lone_stray_frame_does_not_move_the_clock() {
        let mut c = MonotonicClock::default();
        assert_eq!(c.frame(1_000_000), (1_000_000, 0));
        // Stamped an hour early, then two more in the same hour, back on time.
        assert_eq!(c.frame(1_000), (1_000_000, 999_000));
        assert_eq!(c.frame(900), (1_000_000, 100));
        assert_eq!(c.frame(1_010_000), (1_010_000, 0));
        assert_eq!(c.frame(1_020_000), (1_020_000, 0));
        // Jitter: a frame 5 µs behind its predecessor costs nothing later.
        assert_eq!(c.frame(1_019_995), (1_020_000, 5));
        assert_eq!(c.frame(1_030_000), (1_030_000, 0));
    }
}
