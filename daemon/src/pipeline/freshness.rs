//! Freshness of one input (a wheel speed, a brake pressure, the accelerometer, the brake
//! switch): when it was last accepted and whether it has timed out. Whether the input may be
//! used is derived from these two, never stored beside them, so the two cannot disagree.

/// When an input was last accepted, and whether it has since timed out.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Freshness {
    /// Time of the last accepted sample, µs; `None` before the first.
    pub(super) last_us: Option<u64>,
    /// No sample for longer than the input's timeout (from the first frame of the bus if
    /// none has come at all).
    pub(super) timed_out: bool,
}

/// What [`Freshness::expire`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Expiry {
    /// Nothing changed.
    Unchanged,
    /// It timed out now, having had a sample before.
    TimedOut,
    /// It timed out now without ever having had a sample.
    NeverSeen,
}

impl Freshness {
    /// An accepted sample at `now_us`; true if it ends a timeout (the input resumed).
    pub(super) fn accept(&mut self, now_us: u64) -> bool {
        let resumed = self.timed_out && self.last_us.is_some();
        self.last_us = Some(now_us);
        self.timed_out = false;
        resumed
    }

    /// Marks it timed out if its last sample (or, with none, `start_us`) is more than
    /// `timeout_us` before `now_us`.
    pub(super) fn expire(&mut self, now_us: u64, start_us: u64, timeout_us: u64) -> Expiry {
        if self.timed_out {
            return Expiry::Unchanged;
        }
        let since = self.last_us.unwrap_or(start_us);
        if now_us.saturating_sub(since) <= timeout_us {
            return Expiry::Unchanged;
        }
        self.timed_out = true;
        if self.last_us.is_some() {
            Expiry::TimedOut
        } else {
            Expiry::NeverSeen
        }
    }

    /// A sample within the timeout: the input may be used.
    pub(super) fn is_fresh(&self) -> bool {
        self.last_us.is_some() && !self.timed_out
    }

    /// The last value may still be believed at `now_us`: fresh, or timed out less than
    /// `hold_us` beyond `timeout_us` ago (a logger's short gap, flagged but bridged).
    pub(super) fn is_believed(&self, now_us: u64, timeout_us: u64, hold_us: u64) -> bool {
        match self.last_us {
            None => false,
            Some(_) if !self.timed_out => true,
            Some(last) => now_us.saturating_sub(last) <= timeout_us.saturating_add(hold_us),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validity_follows_samples_and_timeouts() {
        let mut f = Freshness::default();
        assert!(!f.is_fresh());
        assert_eq!(f.expire(100, 0, 50), Expiry::NeverSeen);
        assert!(!f.accept(120), "a first sample is not a resume");
        assert!(f.is_fresh());
        assert_eq!(f.expire(160, 0, 50), Expiry::Unchanged);
        assert_eq!(f.expire(171, 0, 50), Expiry::TimedOut);
        assert_eq!(f.expire(500, 0, 50), Expiry::Unchanged, "counted once");
        assert!(!f.is_fresh());
        assert!(f.accept(510), "a sample after a timeout is a resume");
        assert!(f.is_fresh());
    }

    #[test]
    fn a_timed_out_value_is_believed_for_the_hold_only() {
        let mut f = Freshness::default();
        assert!(!f.is_believed(0, 50, 300), "nothing to believe yet");
        f.accept(1_000);
        assert_eq!(f.expire(1_051, 0, 50), Expiry::TimedOut);
        assert!(f.is_believed(1_051, 50, 300));
        assert!(f.is_believed(1_350, 50, 300));
        assert!(!f.is_believed(1_351, 50, 300));
        assert!(!f.is_believed(1_051, 50, 0), "no hold: unknown at once");
    }
}
