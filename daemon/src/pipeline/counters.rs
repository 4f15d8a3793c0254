//! What the pipeline counts: frames in and out, rejections by reason, timeouts, resets.

/// Why an input frame was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RejectReason {
    /// Length differs from the DBC.
    WrongDlc,
    /// E2E checksum mismatch.
    BadChecksum,
    /// Same alive counter as the previous frame.
    CounterRepeated,
    /// Alive counter jumped (frames lost or reordered).
    CounterSkipped,
    /// A signal holds its "not available" value.
    NotAvailable,
    /// A signal is outside its DBC range (or not finite).
    OutOfRange,
}

impl RejectReason {
    /// Every reason, in counter order.
    pub const ALL: [RejectReason; 6] = [
        RejectReason::WrongDlc,
        RejectReason::BadChecksum,
        RejectReason::CounterRepeated,
        RejectReason::CounterSkipped,
        RejectReason::NotAvailable,
        RejectReason::OutOfRange,
    ];

    /// Short name used in logs and summaries.
    pub const fn as_str(self) -> &'static str {
        match self {
            RejectReason::WrongDlc => "dlc",
            RejectReason::BadChecksum => "checksum",
            RejectReason::CounterRepeated => "counter_repeated",
            RejectReason::CounterSkipped => "counter_skipped",
            RejectReason::NotAvailable => "sna",
            RejectReason::OutOfRange => "range",
        }
    }

    pub(super) const fn index(self) -> usize {
        self as usize
    }
}

/// What the pipeline has seen and done since it was built.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Counters {
    /// Every frame handed to [`Pipeline::on_frame`].
    pub frames_in: u64,
    /// Frames produced.
    pub frames_out: u64,
    /// Input frames that passed every check, signals included.
    pub accepted: u64,
    /// Frames with ids the config does not use, and remote frames.
    pub ignored: u64,
    /// SocketCAN error frames.
    pub error_frames: u64,
    /// Error frames reporting bus-off.
    pub bus_off: u64,
    /// Rejected input frames by reason ([`RejectReason::ALL`] order). A frame with a bad
    /// signal counts here too, though its good signals were used.
    pub rejected: [u64; 6],
    /// Frames missing between two frames whose alive counters were further apart than +1
    /// but within `max_counter_delta` (the sum of [`CounterStatus::Lost`]'s `lost`): lost on
    /// the bus or rejected here (a corrupted frame is counted in `rejected` too). The frames
    /// that revealed the gap were accepted; this does not count towards `frames_in`.
    pub counter_lost: u64,
    /// Wheels that went stale (speed frames stopped).
    pub wheel_timeouts: u64,
    /// Brake pressure inputs that went stale.
    pub pressure_timeouts: u64,
    /// Acceleration input going stale.
    pub accel_timeouts: u64,
    /// Brake switch input going stale.
    pub brake_switch_timeouts: u64,
    /// Wheels re-initialised after a timeout.
    pub wheel_resumes: u64,
    /// Estimators reset because an estimate was not finite.
    pub estimator_resets: u64,
    /// Output values clamped into their signal's range (or sent as SNA).
    pub clamped_outputs: u64,
    /// Frames stamped earlier than the frame before them (processed at the pipeline's clock,
    /// see [`Pipeline::on_frame`]).
    pub time_backwards: u64,
    /// Sensors isolated by the cross-checks (each isolation counted once).
    pub sensor_isolations: u64,
    /// Acceleration samples at their signal's full scale, left out of the filter.
    pub accel_full_scale: u64,
}

impl Counters {
    /// Rejected frames, all reasons.
    pub fn rejected_total(&self) -> u64 {
        self.rejected.iter().sum()
    }

    /// Rejected frames for one reason.
    pub fn rejected_for(&self, reason: RejectReason) -> u64 {
        self.rejected.get(reason.index()).copied().unwrap_or(0)
    }
}
