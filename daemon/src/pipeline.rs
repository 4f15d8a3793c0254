//! The sans-IO heart of the daemon: frames in, frames out, no clock, no sockets.
//!
//! [`Pipeline::on_frame`] takes a received frame with its timestamp and hands every output
//! frame to a callback; [`Pipeline::on_tick`] advances time without a frame (timeouts). All
//! time comes from the caller, so replaying a log is deterministic and tests drive time
//! directly; the pipeline keeps it monotonic (a frame stamped before its predecessor is
//! counted and processed at the last good time, see [`Pipeline::on_frame`]). Nothing on the per-frame path allocates or formats a string (rejections are
//! logged at most once per second per reason, and only then formatted).
//!
//! Per frame:
//! 1. Unknown ids and remote frames are ignored; error frames are counted.
//! 2. An input frame is checked: DLC, checksum, alive counter. The counter may run ahead by
//!    up to `max_counter_delta` (AUTOSAR E2E's `MaxDeltaCounter`): a frame after one or more
//!    lost ones (or ones rejected here, e.g. for a bad checksum, which never advance the
//!    counter) is accepted and the missing frames are counted in [`Counters::counter_lost`].
//!    A repeated counter, or one further ahead, is a rejection; the counter resyncs after
//!    the message has been silent for its timeout.
//!    A frame failing one of these is rejected whole: nothing of it reaches an estimator.
//!    Then every mapped signal must decode (not SNA, inside the DBC range); a signal that
//!    does not is rejected on its own, and the frame's other signals are still used, so a
//!    failed sensor does not take its axle partner down. Either way the frame counts as
//!    rejected, once per reason, and is logged rate-limited.
//! 3. An accepted pressure or acceleration frame updates the held input. An accepted wheel
//!    speed frame steps that wheel's estimators with dt from the frame timestamps, the
//!    latest brake pressure (T_b = K_b·P_b) and the latest acceleration while fresh.
//! 4. Every wheel speed frame, accepted or not, produces one output set stamped with its
//!    timestamp: the fused speed, the corner speeds of the wheels it carries, the slips,
//!    the status and (if enabled) the comparison speeds.
//!
//! Fusion: with `fusion = "kalman"` (the default), `VehicleSpeed` is the vehicle-level
//! filter's speed ([`SpeedFusion`]), extrapolated to the frame's time with the held
//! acceleration, and `VehicleSpeedStdDev` its 1σ, extrapolated with it (a σ above the
//! signal's range is sent as the range's top). Both are sent whenever the filter is
//! initialised and at least one wheel is valid, even while the speed is not to be trusted;
//! `VehicleSpeedValid` = 1 only while the filter says the speed is valid (σ at most
//! `estimator.valid_max_stddev_mps` and its consistency checks pass). `Slip_*` is slip
//! against that speed, and SNA while `VehicleSpeedValid` = 0. With `fusion = "median"` or
//! `"mean"`, `VehicleSpeed` is the median of the valid wheels' estimates (the mean of the
//! middle two for an even count, hence the mean for two wheels) or their mean,
//! `VehicleSpeedValid` = 1 whenever it is sent, `VehicleSpeedStdDev` is SNA, and `Slip_*` is
//! each wheel observer's own. A wheel is valid while its speed frames keep arriving within
//! the timeout; a timed-out wheel is left out, and re-initialised (v̂ = R·ω) from its first
//! frame after it resumes. With no valid wheel, `VehicleSpeedValid` = 0 and the speed and its
//! σ are SNA. A wheel going stale also sends the fused speed and status at once, so the bus
//! learns of it even when every wheel stops.
//!
//! Low speed: speeds are magnitudes (a negative wheel speed from a signed DBC signal, i.e.
//! rolling backwards, is taken as |ω|). Below the gains envelope's `speed_min_mps` the
//! estimators follow R·ω (their low-speed mode) and slip is sent as 0. An estimate that is
//! not finite resets the wheel's estimators; values outside a signal's range are clamped and
//! counted, so no NaN or ∞ ever reaches the encoder.

use std::cell::Cell;

use canbus::{CanId, Frame, Timestamp};
use dbc::{CounterStatus, DecodeError, E2e, E2eError, Signal};
use observer::Gains;
use observer::estimators::{
    AccelFault, AnyEstimator, Brake, BrakeArmed, Estimate, Estimator, EstimatorKind, Measurement,
    Mode, SensorFaults, SpeedFusion,
};
use observer::slip::slip;

use crate::config::{Config, Fusion, WheelName};
use crate::mapping::{InputRole, Mapping, MappingError, OutputRole};

/// The comparison estimators, in `ComparisonSpeeds` order.
pub const COMPARISON_KINDS: [EstimatorKind; 3] = [
    EstimatorKind::Linear,
    EstimatorKind::Nonlinear,
    EstimatorKind::Ekf,
];

/// Most mapped signals in one input message (4 speeds + 4 pressures + 1 acceleration fit).
const MAX_INPUT_FIELDS: usize = 16;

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

    const fn index(self) -> usize {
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

/// `EstimatorMode` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum StatusMode {
    /// Starting up: no estimate yet, or a wheel not heard from within its timeout so far.
    Init = 0,
    /// Every configured wheel valid and inside the model.
    Tracking = 1,
    /// Every wheel valid, at least one below the minimum speed.
    LowSpeed = 2,
    /// Some wheels invalid, at least one valid.
    Degraded = 3,
    /// No valid wheel.
    NoWheels = 4,
}

/// `VehicleSpeed`, its 1σ and its validity bit, as sent now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleSpeedEstimate {
    /// The speed, m/s, finite and ≥ 0.
    pub speed_mps: f64,
    /// Its 1σ, m/s, ≥ 0 (possibly +∞); `None` with median/mean fusion, which has none.
    pub stddev_mps: Option<f64>,
    /// `VehicleSpeedValid`: the speed may be trusted.
    pub valid: bool,
}

/// The latest estimate of one wheel, as sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelEstimate {
    /// v̂ of the primary estimator, m/s, finite and ≥ 0.
    pub speed_mps: f64,
    /// λ = (v − ωR)/v of the primary estimator (positive when braking), 0 at low speed.
    pub slip: f64,
    /// Below the minimum speed.
    pub low_speed: bool,
    /// v̂ of each comparison estimator ([`COMPARISON_KINDS`] order), when enabled.
    pub comparison_mps: Option<[f64; 3]>,
}

#[derive(Debug, Clone)]
struct Wheel {
    name: WheelName,
    brake_gain_nm_per_bar: f64,
    speed_timeout_us: u64,
    pressure_timeout_us: u64,
    primary: BrakeArmed<AnyEstimator>,
    comparison: Option<Box<[BrakeArmed<AnyEstimator>; 3]>>,
    /// Last accepted wheel speed, rad/s (a magnitude).
    omega_radps: f64,
    /// Timestamp of the last accepted speed frame.
    last_speed_us: Option<u64>,
    /// Fresh: an accepted speed frame within the timeout.
    valid: bool,
    speed_timed_out: bool,
    pressure_bar: f64,
    last_pressure_us: Option<u64>,
    pressure_timed_out: bool,
    estimate: Option<WheelEstimate>,
}

#[derive(Debug, Clone)]
struct Input {
    id: u32,
    name: String,
    size: usize,
    e2e: Option<E2e>,
    tracker: Option<dbc::CounterTracker>,
    timeout_us: u64,
    /// Last frame with this id that passed the DLC check (accepted or not).
    last_seen_us: Option<u64>,
    fields: Vec<(Signal, InputRole, f64)>,
    triggers: Vec<usize>,
}

#[derive(Debug, Clone)]
struct Output {
    can_id: CanId,
    size: usize,
    e2e: Option<E2e>,
    counter: u8,
    template: [u8; 8],
    fields: Vec<(Signal, OutputRole)>,
    /// How each field is encoded, in `fields` order.
    encoders: Vec<FieldEncoder>,
}

/// What encoding one output field needs beside its signal.
#[derive(Debug, Clone)]
struct FieldEncoder {
    /// The signal's `encodable_range()`, worked out once: it is asked for on every frame.
    range: (f64, f64),
    /// The last value encoded, with the field bits and clamp count it gave, while the value
    /// repeats (flags, the mode, counters: most of a status frame) the bits are copied, not
    /// worked out again. Exact, because an encode is a function of the value alone, and a
    /// field's bits are then its alone: `None` (no memo) in a message whose fields overlap.
    memo: Option<Cell<FieldMemo>>,
}

#[derive(Debug, Clone, Copy, Default)]
struct FieldMemo {
    /// Something is remembered.
    filled: bool,
    /// The value was `Some`, with these bits.
    some: bool,
    bits: u64,
    raw: u64,
    clamped: u64,
}

impl FieldEncoder {
    /// `encode_value` for this field, through the memo. The hit is inline; the rest is not,
    /// so the loop over a frame's fields stays small.
    #[inline(always)]
    fn encode(&self, signal: &Signal, value: Option<f64>, payload: &mut [u8]) -> u64 {
        let Some(memo) = &self.memo else {
            return encode_value(signal, self.range, value, payload);
        };
        let m = memo.get();
        let bits = value.map_or(0, f64::to_bits);
        if m.filled
            && m.some == value.is_some()
            && m.bits == bits
            && signal.layout().insert(m.raw, payload).is_some()
        {
            return m.clamped;
        }
        self.encode_and_remember(memo, signal, value, payload)
    }

    #[inline(never)]
    fn encode_and_remember(
        &self,
        memo: &Cell<FieldMemo>,
        signal: &Signal,
        value: Option<f64>,
        payload: &mut [u8],
    ) -> u64 {
        // `encode_value`'s common case, keeping the raw value it writes for the memo.
        if let Some(v) = value.filter(|v| v.is_finite()) {
            let clamped = v.clamp(self.range.0, self.range.1);
            if let Some(raw) = signal.raw_if_encodable(clamped) {
                if signal.encode_raw(raw, payload).is_ok() {
                    let clamped = u64::from(clamped != v);
                    memo.set(FieldMemo {
                        filled: true,
                        some: true,
                        bits: v.to_bits(),
                        raw,
                        clamped,
                    });
                    return clamped;
                }
            }
        }
        let clamped = encode_value_slow(signal, self.range, value, payload);
        memo.set(match signal.layout().extract(payload) {
            Some(raw) => FieldMemo {
                filled: true,
                some: value.is_some(),
                bits: value.map_or(0, f64::to_bits),
                raw,
                clamped,
            },
            None => FieldMemo::default(),
        });
        clamped
    }
}

/// Encoders for the fields of one output message; memos only if no two fields share a bit.
fn field_encoders(fields: &[(Signal, OutputRole)]) -> Vec<FieldEncoder> {
    let mut taken = [0u8; 8];
    let mut disjoint = true;
    for (signal, _) in fields {
        // The field's bits: all ones written into an empty payload.
        let mut bits = [0u8; 8];
        disjoint &= signal.encode_raw(signal.layout().mask(), &mut bits).is_ok();
        for (t, b) in taken.iter_mut().zip(bits) {
            disjoint &= *t & b == 0;
            *t |= b;
        }
    }
    fields
        .iter()
        .map(|(signal, _)| FieldEncoder {
            range: signal.encodable_range(),
            memo: disjoint.then(Cell::default),
        })
        .collect()
}

/// Logs one kind of line at most once per interval, counting what it held back.
#[derive(Debug, Clone, Copy, Default)]
struct Throttle {
    last_us: Option<u64>,
    suppressed: u64,
}

/// Interval between two log lines of one kind (a rejection reason, time going backwards).
const LOG_INTERVAL_US: u64 = 1_000_000;

impl Throttle {
    /// `Some(suppressed since the last line)` when a line may be logged now.
    fn allow(&mut self, now_us: u64) -> Option<u64> {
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
struct RateLimiter {
    reasons: [Throttle; 6],
}

impl RateLimiter {
    /// `Some(suppressed since the last line)` when a line may be logged now.
    fn allow(&mut self, reason: RejectReason, now_us: u64) -> Option<u64> {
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
struct MonotonicClock {
    /// The last frame's timestamp and the clock's time for it.
    last: Option<(u64, u64)>,
    /// While the last frame went back: the last good frame's timestamp and time.
    before_back: Option<(u64, u64)>,
}

impl MonotonicClock {
    /// The clock's time for a frame stamped `stamp_us`, and how far the stamp went back
    /// from the frame before (0 if it did not).
    fn frame(&mut self, stamp_us: u64) -> (u64, u64) {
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
    fn at(&self, stamp_us: u64) -> u64 {
        match self.last {
            None => stamp_us,
            Some((last_stamp, time)) => time.saturating_add(stamp_us.saturating_sub(last_stamp)),
        }
    }
}

/// Why a frame was rejected, with the detail for the log line.
#[derive(Debug, Clone, Copy)]
enum Rejection {
    Dlc { expected: usize, found: usize },
    Checksum(E2eError),
    Counter(CounterStatus),
    Signal(DecodeError, usize),
}

/// A rejection's log text, written when the line is formatted.
struct RejectionDetail<'a> {
    rejection: Rejection,
    /// The signal's name, for `Rejection::Signal`.
    field: &'a str,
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
    fn reason(&self) -> RejectReason {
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

/// The estimator pipeline. See the module docs.
#[derive(Debug, Clone)]
pub struct Pipeline {
    inputs: Vec<Input>,
    outputs: Vec<Output>,
    timeout_triggers: Vec<usize>,
    wheels: Vec<Wheel>,
    accel_timeout_us: Option<u64>,
    accel_mps2: Option<f64>,
    last_accel_us: Option<u64>,
    accel_timed_out: bool,
    fusion: Fusion,
    /// The vehicle-level filter behind `VehicleSpeed` with `fusion = "kalman"`.
    speed_fusion: SpeedFusion,
    /// Time the filter has been propagated to.
    fusion_us: Option<u64>,
    /// The vehicle speed the output frames being emitted carry: worked out once per input
    /// frame or tick that sends any (see [`Pipeline::refresh_vehicle_speed`]).
    sent_speed: Option<VehicleSpeedEstimate>,
    /// Time of the latest frame.
    clock_us: u64,
    /// The accelerometer is configured (else the filter runs on the wheels alone).
    has_accel: bool,
    /// The configured accelerometer mounting: `(scale, offset)`, reading = scale·a + offset.
    accel_mounting: (f64, f64),
    /// The sensors isolated as of the last frame (for logging changes).
    sensor_faults: SensorFaults,
    wheel_radius_m: f64,
    /// Brake torque at or above which a wheel counts as braked, N·m.
    braked_torque_nm: f64,
    min_speed_mps: f64,
    primary: EstimatorKind,
    counters: Counters,
    limiter: RateLimiter,
    /// Time of the first frame: inputs never seen count as timed out from then on.
    start_us: Option<u64>,
    /// Frame time, made monotonic: every time above is on this clock.
    time: MonotonicClock,
    time_backwards_log: Throttle,
}

fn micros(d: std::time::Duration) -> u64 {
    u64::try_from(d.as_micros()).unwrap_or(u64::MAX)
}

impl Pipeline {
    /// Builds the pipeline for a config on a DBC, with designed gains.
    pub fn new(config: &Config, db: &dbc::Database, gains: &Gains) -> Result<Self, MappingError> {
        let mapping = Mapping::new(config, db)?;
        Ok(Self::from_mapping(&mapping, config, gains))
    }

    /// Builds the pipeline from an already resolved mapping.
    pub fn from_mapping(mapping: &Mapping, config: &Config, gains: &Gains) -> Self {
        let comparison = config.outputs.comparison;
        let armed = |kind| {
            BrakeArmed::with_thresholds(
                AnyEstimator::from_gains(kind, gains),
                config.estimator.braked_torque_nm,
                config.estimator.release_s,
            )
        };
        let wheels = mapping
            .wheels
            .iter()
            .map(|w| Wheel {
                name: w.name,
                brake_gain_nm_per_bar: w.brake_gain_nm_per_bar,
                speed_timeout_us: micros(w.speed_timeout),
                pressure_timeout_us: micros(w.pressure_timeout),
                primary: armed(config.estimator.primary),
                comparison: comparison.then(|| Box::new(COMPARISON_KINDS.map(armed))),
                omega_radps: 0.0,
                last_speed_us: None,
                valid: false,
                speed_timed_out: false,
                pressure_bar: 0.0,
                last_pressure_us: None,
                pressure_timed_out: false,
                estimate: None,
            })
            .collect();
        let inputs = mapping
            .inputs
            .iter()
            .map(|p| Input {
                id: p.message.id(),
                name: p.message.name().to_owned(),
                size: p.message.size(),
                e2e: p.e2e,
                // The mapping rejected a delta that does not fit the counter.
                tracker: p.e2e.map(|e| {
                    e.counter_tracker()
                        .with_max_delta(config.estimator.max_counter_delta)
                }),
                timeout_us: micros(p.timeout),
                last_seen_us: None,
                fields: p
                    .fields
                    .iter()
                    .take(MAX_INPUT_FIELDS)
                    .map(|f| (f.signal.clone(), f.role, f.to_si))
                    .collect(),
                triggers: p.triggers.clone(),
            })
            .collect();
        let outputs = mapping
            .outputs
            .iter()
            .filter_map(|p| {
                let m = &p.message;
                let can_id = if m.is_extended() {
                    CanId::extended(m.arbitration_id())
                } else {
                    u16::try_from(m.arbitration_id())
                        .ok()
                        .and_then(CanId::standard)
                }?;
                let fields: Vec<(Signal, OutputRole)> = p
                    .fields
                    .iter()
                    .map(|f| (f.signal.clone(), f.role))
                    .collect();
                Some(Output {
                    can_id,
                    size: m.size().min(8),
                    e2e: p.e2e,
                    counter: 0,
                    template: p.template,
                    encoders: field_encoders(&fields),
                    fields,
                })
            })
            .collect();
        Self {
            inputs,
            outputs,
            timeout_triggers: mapping.timeout_triggers.clone(),
            wheels,
            accel_timeout_us: mapping.accel.map(|(_, t)| micros(t)),
            accel_mps2: None,
            last_accel_us: None,
            accel_timed_out: false,
            fusion: config.estimator.fusion,
            // `Config` checked these settings when it was loaded.
            speed_fusion: SpeedFusion::new(config.fusion_settings()),
            fusion_us: None,
            sent_speed: None,
            clock_us: 0,
            has_accel: mapping.accel.is_some(),
            sensor_faults: SensorFaults::default(),
            accel_mounting: config
                .accel
                .as_ref()
                .map_or((1.0, 0.0), |a| (a.scale, a.offset_mps2)),
            wheel_radius_m: config.vehicle.wheel_radius_m,
            braked_torque_nm: config.estimator.braked_torque_nm,
            min_speed_mps: gains.envelope.speed_min_mps,
            primary: config.estimator.primary,
            counters: Counters::default(),
            limiter: RateLimiter::default(),
            start_us: None,
            time: MonotonicClock::default(),
            time_backwards_log: Throttle::default(),
        }
    }

    /// What happened so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The primary estimator.
    pub fn primary(&self) -> EstimatorKind {
        self.primary
    }

    /// The latest estimate of wheel `corner`, `None` while it is invalid or absent.
    pub fn wheel_estimate(&self, corner: WheelName) -> Option<WheelEstimate> {
        self.wheels
            .iter()
            .find(|w| w.name == corner && w.valid)
            .and_then(|w| w.estimate)
    }

    /// `VehicleSpeed`: the Kalman filter's speed (or, with `fusion = "median"|"mean"`, the
    /// wheels' primary estimates combined), `None` while it is sent as SNA. Sent even while
    /// not trusted: see [`Pipeline::vehicle_speed`] for its validity.
    pub fn vehicle_speed_mps(&self) -> Option<f64> {
        self.vehicle_speed().map(|v| v.speed_mps)
    }

    /// `VehicleSpeed`, `VehicleSpeedStdDev` and `VehicleSpeedValid` as they would be sent
    /// now; `None` while the speed is SNA (no valid wheel, or the filter not initialised).
    pub fn vehicle_speed(&self) -> Option<VehicleSpeedEstimate> {
        match self.fusion {
            Fusion::Kalman => {
                // The filter stands at the last acceleration sample; a wheel frame of the same
                // cycle arrives before it. Extrapolate with the held acceleration so the speed
                // sent now is the speed now (else it is one period old: μ·g·10 ms ≈ 0.1 m/s
                // high under hard braking), and its σ with it. Without moving it: the filter
                // moves only with the acceleration samples.
                let ahead_s = self
                    .fusion_us
                    .map_or(0.0, |t| self.clock_us.saturating_sub(t) as f64 * 1e-6)
                    .min(0.1);
                let e = if ahead_s > 0.0 {
                    self.speed_fusion.estimate_ahead(ahead_s, self.accel_mps2)
                } else {
                    self.speed_fusion.estimate()
                };
                let v = e.speed_mps;
                (e.initialised && self.wheels.iter().any(|w| w.valid) && v.is_finite()).then(|| {
                    VehicleSpeedEstimate {
                        speed_mps: v.max(0.0),
                        // A σ that is not a number is not known to be small.
                        stddev_mps: Some(if e.speed_std_mps.is_nan() {
                            f64::INFINITY
                        } else {
                            e.speed_std_mps.max(0.0)
                        }),
                        valid: e.valid,
                    }
                })
            }
            Fusion::Median | Fusion::Mean => {
                self.fused(|e| e.speed_mps)
                    .map(|speed_mps| VehicleSpeedEstimate {
                        speed_mps,
                        stddev_mps: None,
                        valid: true,
                    })
            }
        }
    }

    /// Works out the vehicle speed once for the output frames about to be sent (the
    /// extrapolation is not free, and every frame of one input must carry the same value).
    fn refresh_vehicle_speed(&mut self) {
        self.sent_speed = self.vehicle_speed();
    }

    /// Propagates the Kalman filter to `now_us` with the held acceleration.
    fn advance_fusion(&mut self, now_us: u64) {
        let dt_s = match self.fusion_us {
            Some(t) if now_us > t => (now_us - t) as f64 * 1e-6,
            _ => 0.0,
        };
        self.fusion_us = Some(now_us.max(self.fusion_us.unwrap_or(0)));
        self.speed_fusion.predict(dt_s, self.accel_mps2);
    }

    /// The status mode as it would be sent now.
    pub fn mode(&self) -> StatusMode {
        // Starting up: nothing estimated yet, or a wheel not heard from and not yet overdue.
        let pending = |w: &Wheel| w.last_speed_us.is_none() && !w.speed_timed_out;
        if self.wheels.iter().all(|w| w.estimate.is_none()) || self.wheels.iter().any(pending) {
            return StatusMode::Init;
        }
        let valid = self.wheels.iter().filter(|w| w.valid).count();
        if valid == 0 {
            StatusMode::NoWheels
        } else if valid < self.wheels.len() {
            StatusMode::Degraded
        } else if self
            .wheels
            .iter()
            .any(|w| w.estimate.is_some_and(|e| e.low_speed))
        {
            StatusMode::LowSpeed
        } else {
            StatusMode::Tracking
        }
    }

    /// Handles one received frame at `timestamp`, handing each output frame to `out`.
    /// Outputs carry the input's timestamp (the caller stamps them).
    ///
    /// Time only moves forward in here. A frame stamped before the previous frame is counted
    /// in [`Counters::time_backwards`], warned about (at most once per second, with the
    /// number held back) and processed, not dropped, at the last good time. If the frames
    /// after it return to the earlier time line, time goes on from there; if they stay on
    /// the new one (a spliced log, a clock set back), the clock follows it, keeping its
    /// spacing (see `MonotonicClock`).
    pub fn on_frame(&mut self, timestamp: Timestamp, frame: &Frame, out: &mut impl FnMut(Frame)) {
        let (now_us, back_us) = self.time.frame(timestamp.as_micros());
        if back_us > 0 {
            self.time_went_back(now_us, back_us);
        }
        self.counters.frames_in += 1;
        self.start_us.get_or_insert(now_us);
        let stale = self.check_timeouts(now_us);

        if frame.is_error() {
            self.counters.error_frames += 1;
            if frame.error_class().is_some_and(|c| c.is_bus_off()) {
                self.counters.bus_off += 1;
                tracing::warn!("CAN controller reports bus-off");
            }
            self.emit_timeout_set(stale, out);
            return;
        }
        let dbc_id = if frame.is_extended() {
            frame.id() | 0x8000_0000
        } else {
            frame.id()
        };
        let index = match self.inputs.binary_search_by_key(&dbc_id, |i| i.id) {
            Ok(i) if frame.is_data() => i,
            _ => {
                self.counters.ignored += 1;
                self.emit_timeout_set(stale, out);
                return;
            }
        };
        let mut values = [None::<f64>; MAX_INPUT_FIELDS];
        match self.check_input(index, now_us, frame.data(), &mut values) {
            Ok(None) => {
                self.counters.accepted += 1;
                self.apply_input(index, now_us, &values);
            }
            Ok(Some(signal_rejection)) => {
                // The good signals are still used: one failed sensor must not take down
                // the other signals of its frame (e.g. the other wheel of the axle).
                self.reject(index, now_us, signal_rejection);
                self.apply_input(index, now_us, &values);
            }
            Err(rejection) => self.reject(index, now_us, rejection),
        }
        let triggers = self.inputs.get(index).map_or(0, |i| i.triggers.len());
        if triggers > 0 {
            self.refresh_vehicle_speed();
            for t in 0..triggers {
                let Some(&o) = self.inputs.get(index).and_then(|i| i.triggers.get(t)) else {
                    break;
                };
                self.emit(o, out);
            }
        } else {
            self.emit_timeout_set(stale, out);
        }
    }

    /// Advances time to `now` without a frame: marks stale inputs, and if a wheel went
    /// stale sends the fused speed and status at once (stamped `now` by the caller).
    pub fn on_tick(&mut self, now: Timestamp, out: &mut impl FnMut(Frame)) {
        let now_us = self.time.at(now.as_micros());
        if self.start_us.is_none() {
            return;
        }
        let stale = self.check_timeouts(now_us);
        self.emit_timeout_set(stale, out);
    }

    #[cold]
    fn time_went_back(&mut self, now_us: u64, back_us: u64) {
        self.counters.time_backwards += 1;
        if let Some(suppressed) = self.time_backwards_log.allow(now_us) {
            tracing::warn!(
                back_us,
                suppressed,
                "input time went backwards by {back_us} µs; frame processed at the last good time"
            );
        }
    }

    fn emit_timeout_set(&mut self, stale: bool, out: &mut impl FnMut(Frame)) {
        if stale {
            self.refresh_vehicle_speed();
            for t in 0..self.timeout_triggers.len() {
                if let Some(&o) = self.timeout_triggers.get(t) {
                    self.emit(o, out);
                }
            }
        }
    }

    /// Marks inputs stale; true if a wheel became invalid.
    fn check_timeouts(&mut self, now_us: u64) -> bool {
        let start = self.start_us.unwrap_or(now_us);
        let older_than = |last: Option<u64>, timeout_us: u64| {
            now_us.saturating_sub(last.unwrap_or(start)) > timeout_us
        };
        let mut wheel_lost = false;
        for (index, w) in self.wheels.iter_mut().enumerate() {
            if !w.speed_timed_out && older_than(w.last_speed_us, w.speed_timeout_us) {
                w.speed_timed_out = true;
                // The fusion forgets the wheel too: on resume it must settle again.
                self.speed_fusion.forget_wheel(index);
                if w.valid || w.last_speed_us.is_none() {
                    self.counters.wheel_timeouts += 1;
                    tracing::warn!(
                        wheel = w.name.as_str(),
                        "wheel speed timed out; wheel invalid"
                    );
                }
                wheel_lost |= w.valid;
                w.valid = false;
            }
            if !w.pressure_timed_out && older_than(w.last_pressure_us, w.pressure_timeout_us) {
                w.pressure_timed_out = true;
                self.counters.pressure_timeouts += 1;
                tracing::warn!(
                    wheel = w.name.as_str(),
                    "brake pressure timed out; holding last value"
                );
            }
        }
        if let Some(timeout_us) = self.accel_timeout_us {
            if !self.accel_timed_out && older_than(self.last_accel_us, timeout_us) {
                self.accel_timed_out = true;
                self.accel_mps2 = None;
                self.counters.accel_timeouts += 1;
                tracing::warn!("longitudinal acceleration timed out");
            }
        }
        wheel_lost
    }

    /// Frame-level checks (`Err`: nothing of the frame is used), then every mapped signal:
    /// a signal that is SNA or out of range is left `None` in `values` and the first such
    /// problem is returned as `Ok(Some(..))`.
    fn check_input(
        &mut self,
        index: usize,
        now_us: u64,
        data: &[u8],
        values: &mut [Option<f64>; MAX_INPUT_FIELDS],
    ) -> Result<Option<Rejection>, Rejection> {
        let Some(input) = self.inputs.get_mut(index) else {
            return Ok(None);
        };
        if data.len() != input.size {
            return Err(Rejection::Dlc {
                expected: input.size,
                found: data.len(),
            });
        }
        // A message silent for longer than its timeout starts a fresh counter sequence.
        let silent = input
            .last_seen_us
            .is_some_and(|t| now_us.saturating_sub(t) > input.timeout_us);
        input.last_seen_us = Some(now_us);
        if let (Some(e2e), Some(tracker)) = (&input.e2e, &mut input.tracker) {
            let counter = e2e.check(input.id, data).map_err(Rejection::Checksum)?;
            if silent {
                tracker.reset();
            }
            match tracker.observe(counter) {
                CounterStatus::Ok | CounterStatus::Resync => {}
                CounterStatus::Lost { lost } => self.counters.counter_lost += u64::from(lost),
                status => return Err(Rejection::Counter(status)),
            }
        }
        let mut first_bad = None;
        for ((i, (signal, _, to_si)), slot) in
            input.fields.iter().enumerate().zip(values.iter_mut())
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

    fn reject(&mut self, index: usize, now_us: u64, rejection: Rejection) {
        let reason = rejection.reason();
        if let Some(c) = self.counters.rejected.get_mut(reason.index()) {
            *c += 1;
        }
        if let Some(suppressed) = self.limiter.allow(reason, now_us) {
            let Some(input) = self.inputs.get(index) else {
                return;
            };
            let field = match rejection {
                Rejection::Signal(_, i) => input.fields.get(i).map_or("?", |(s, _, _)| s.name()),
                _ => "",
            };
            // Formatted by the subscriber only if it takes the line: the pipeline itself
            // allocates nothing, even for the line it logs.
            let detail = RejectionDetail { rejection, field };
            tracing::warn!(
                // Not `message`: that is the log line's own text field.
                dbc_message = %input.name,
                id = %format_args!("{:#05x}", input.id & 0x1FFF_FFFF),
                reason = reason.as_str(),
                suppressed,
                "rejected input frame: {detail}"
            );
        }
    }

    fn apply_input(&mut self, index: usize, now_us: u64, values: &[Option<f64>; MAX_INPUT_FIELDS]) {
        let Some(input) = self.inputs.get(index) else {
            return;
        };
        // Pressures and acceleration first, so a frame that carries both a wheel speed and
        // its pressure steps the estimator with the new pressure.
        let mut speeds = [None::<(usize, f64)>; 4];
        let mut n_speeds = 0;
        let mut accel_arrived = false;
        let mut new_accel = None;
        for ((_, role, _), value) in input.fields.iter().zip(values.iter()) {
            let Some(value) = value else { continue };
            match *role {
                InputRole::BrakePressure(w) => {
                    if let Some(wheel) = self.wheels.get_mut(w) {
                        if wheel.pressure_timed_out && wheel.last_pressure_us.is_some() {
                            tracing::info!(wheel = wheel.name.as_str(), "brake pressure resumed");
                        }
                        // A negative gauge reading brakes nothing.
                        wheel.pressure_bar = value.max(0.0);
                        wheel.last_pressure_us = Some(now_us);
                        wheel.pressure_timed_out = false;
                    }
                }
                InputRole::LongAccel => {
                    // A known mounting (backwards, tilted) is undone before anything uses it.
                    let (scale, offset) = self.accel_mounting;
                    new_accel = Some((*value - offset) / scale);
                    self.last_accel_us = Some(now_us);
                    self.accel_timed_out = false;
                    accel_arrived = true;
                }
                InputRole::WheelSpeed(w) => {
                    if let Some(slot) = speeds.get_mut(n_speeds) {
                        *slot = Some((w, *value));
                        n_speeds += 1;
                    }
                }
            }
        }
        if new_accel.is_some() {
            self.accel_mps2 = new_accel;
        }
        if accel_arrived || (n_speeds > 0 && (!self.has_accel || self.accel_timed_out)) {
            // An acceleration sample is the mean over the interval that ends now: propagate
            // with it over that interval. Without one, the wheel frames drive the clock.
            self.advance_fusion(now_us);
        }
        self.clock_us = self.clock_us.max(now_us);
        let accel = self.accel_mps2;
        for (w, omega) in speeds.iter().flatten() {
            if let Some(wheel) = self.wheels.get_mut(*w) {
                step_wheel(wheel, now_us, *omega, accel, &mut self.counters);
                // Taking an unknown pressure for zero would trust a wheel that may be
                // slipping (the daemon joined mid-stop, or the pressure went silent).
                let brake = if wheel.last_pressure_us.is_none() || wheel.pressure_timed_out {
                    Brake::Unknown
                } else if wheel.brake_gain_nm_per_bar * wheel.pressure_bar >= self.braked_torque_nm
                {
                    Brake::Applied
                } else {
                    Brake::Released
                };
                self.speed_fusion.update_wheel(*w, wheel.omega_radps, brake);
            }
        }
        if self.accel_timed_out && self.wheels.iter().all(|w| !w.valid) {
            // Nothing left to carry the estimate: start over from the next wheel.
            self.speed_fusion.reset();
        }
        self.note_sensor_faults();
    }

    /// Logs each sensor the cross-checks isolate or take back, once per change (a change is
    /// rare: isolating needs a persistent disagreement, taking back a second of agreement).
    fn note_sensor_faults(&mut self) {
        let faults = self.speed_fusion.faults();
        if faults == self.sensor_faults {
            return;
        }
        let before = std::mem::replace(&mut self.sensor_faults, faults);
        self.counters.sensor_isolations = u64::from(self.speed_fusion.isolations());
        if before.accel != faults.accel {
            match faults.accel {
                Some(AccelFault::Reversed) => tracing::warn!(
                    "accelerometer reads backwards: used with its sign turned \
                     (declare it with [accel] scale = -1.0)"
                ),
                Some(fault) => tracing::warn!(
                    fault = ?fault,
                    scale = ?self.speed_fusion.accel_scale().map(|e| e.scale),
                    "accelerometer disagrees with the wheels: left out of VehicleSpeed"
                ),
                None => tracing::info!("accelerometer agrees with the wheels again: used"),
            }
        }
        for (i, wheel) in self.wheels.iter().enumerate() {
            let (was, now) = (before.wheels.get(i), faults.wheels.get(i));
            if was == now {
                continue;
            }
            match now.copied().flatten() {
                Some(fault) => tracing::warn!(
                    wheel = wheel.name.as_str(),
                    fault = ?fault,
                    "wheel speed disagrees with the other wheels: left out of VehicleSpeed"
                ),
                None => tracing::info!(
                    wheel = wheel.name.as_str(),
                    "wheel speed agrees with the other wheels again: used"
                ),
            }
        }
    }

    fn fused(&self, pick: impl Fn(&WheelEstimate) -> f64) -> Option<f64> {
        let mut speeds = [0.0f64; 4];
        let mut n = 0;
        for w in self.wheels.iter().filter(|w| w.valid) {
            if let (Some(e), Some(slot)) = (w.estimate.as_ref(), speeds.get_mut(n)) {
                *slot = pick(e);
                n += 1;
            }
        }
        fuse(self.fusion, speeds.get_mut(..n).unwrap_or_default())
    }

    fn value_of(&self, role: OutputRole) -> Option<f64> {
        let wheel = |w: usize| self.wheels.get(w);
        let valid_estimate = |w: usize| wheel(w).filter(|w| w.valid).and_then(|w| w.estimate);
        let bit = |b: bool| Some(if b { 1.0 } else { 0.0 });
        let sent = self.sent_speed;
        match role {
            OutputRole::VehicleSpeed => sent.map(|v| v.speed_mps),
            OutputRole::VehicleSpeedValid => bit(sent.is_some_and(|v| v.valid)),
            OutputRole::VehicleSpeedStdDev => sent.and_then(|v| v.stddev_mps),
            OutputRole::Mode => Some(f64::from(self.mode() as u8)),
            OutputRole::RejectedFrames => Some(self.counters.rejected_total() as f64),
            OutputRole::CornerSpeed(w) => valid_estimate(w).map(|e| e.speed_mps),
            // The DBC's sign convention: negative when braking.
            OutputRole::Slip(w) => match self.fusion {
                // Slip against the vehicle-level speed, the one a slip controller needs, and
                // only while that speed is trusted: a slip against an untrusted speed is SNA.
                Fusion::Kalman => wheel(w).filter(|w| w.valid).and_then(|wh| {
                    let v = sent.filter(|v| v.valid)?.speed_mps;
                    let low = v < self.min_speed_mps;
                    Some(if low {
                        0.0
                    } else {
                        -slip(v, wh.omega_radps, self.wheel_radius_m, self.min_speed_mps)
                    })
                }),
                Fusion::Median | Fusion::Mean => valid_estimate(w).map(|e| -e.slip),
            },
            OutputRole::WheelValid(w) => bit(wheel(w).is_some_and(|w| w.valid)),
            OutputRole::SpeedTimeout(w) => bit(wheel(w).is_some_and(|w| w.speed_timed_out)),
            OutputRole::PressureTimeout(w) => bit(wheel(w).is_some_and(|w| w.pressure_timed_out)),
            OutputRole::AccelTimeout => bit(self.accel_timed_out),
            OutputRole::AccelFault => bit(self.speed_fusion.faults().accel.is_some()),
            OutputRole::WheelFault(w) => bit(self
                .speed_fusion
                .faults()
                .wheels
                .get(w)
                .is_some_and(Option::is_some)),
            OutputRole::Comparison(k) => {
                let k = k.min(2);
                self.fused(|e| {
                    e.comparison_mps
                        .and_then(|c| c.get(k).copied())
                        .unwrap_or(f64::NAN)
                })
            }
        }
    }

    fn emit(&mut self, index: usize, out: &mut impl FnMut(Frame)) {
        let Some(output) = self.outputs.get(index) else {
            return;
        };
        let mut data = output.template;
        let payload = data.get_mut(..output.size).unwrap_or_default();
        let mut clamped = 0;
        for ((signal, role), encoder) in output.fields.iter().zip(&output.encoders) {
            let value = match role {
                // Wraps at the signal's width: a count, not a saturating value.
                OutputRole::RejectedFrames => {
                    let mask = signal.layout().mask();
                    let total = self.counters.rejected_total();
                    // `total % (mask + 1)`: mask + 1 is a power of two, so a mask (a 64-bit
                    // division per status frame is dear); a 64-bit field saturates the
                    // modulus at u64::MAX.
                    let wrapped = if mask == u64::MAX {
                        total % u64::MAX
                    } else {
                        total & mask
                    };
                    Some(wrapped as f64)
                }
                // Saturates at the range's top: a σ too large to send is still large, not
                // unknown, and not a clamp to count.
                OutputRole::VehicleSpeedStdDev => {
                    let top = encoder.range.1.min(f64::from(f32::MAX));
                    self.value_of(*role).map(|s| s.min(top))
                }
                _ => self.value_of(*role),
            };
            clamped += encoder.encode(signal, value, payload);
        }
        let Some(output) = self.outputs.get_mut(index) else {
            return;
        };
        if let Some(e2e) = &output.e2e {
            if e2e
                .protect(output.can_id.raw(), payload, output.counter)
                .is_ok()
            {
                output.counter = e2e.next_counter(output.counter);
            }
        }
        if let Ok(frame) = Frame::from_padded(output.can_id, data, output.size) {
            self.counters.frames_out += 1;
            self.counters.clamped_outputs += clamped;
            out(frame);
        }
    }
}

/// Steps one wheel's estimators on an accepted speed sample.
fn step_wheel(
    wheel: &mut Wheel,
    now_us: u64,
    omega_radps: f64,
    accel_mps2: Option<f64>,
    counters: &mut Counters,
) {
    let m = Measurement {
        // Speeds are magnitudes: rolling backwards brakes like rolling forwards.
        wheel_speed_radps: omega_radps.abs(),
        brake_torque_nm: wheel.brake_gain_nm_per_bar * wheel.pressure_bar,
        long_accel_mps2: accel_mps2,
    };
    wheel.omega_radps = m.wheel_speed_radps;
    let fresh = !wheel.valid;
    if fresh && wheel.last_speed_us.is_some() {
        counters.wheel_resumes += 1;
        tracing::info!(
            wheel = wheel.name.as_str(),
            "wheel speed resumed; estimators re-initialised"
        );
    }
    let dt_s = match (fresh, wheel.last_speed_us) {
        (false, Some(last)) if now_us > last => (now_us - last) as f64 * 1e-6,
        _ => 0.0,
    };
    if fresh {
        wheel.primary.reset(&m);
        if let Some(c) = wheel.comparison.as_deref_mut() {
            c.iter_mut().for_each(|e| e.reset(&m));
        }
    }
    let primary = checked_step(&mut wheel.primary, dt_s, &m, counters);
    let comparison_mps = wheel.comparison.as_deref_mut().map(|c| {
        let mut speeds = [0.0; 3];
        for (slot, e) in speeds.iter_mut().zip(c.iter_mut()) {
            *slot = checked_step(e, dt_s, &m, counters).speed_mps;
        }
        speeds
    });
    let low_speed = primary.mode == Mode::LowSpeed;
    wheel.estimate = Some(WheelEstimate {
        speed_mps: primary.speed_mps,
        slip: if low_speed { 0.0 } else { primary.slip },
        low_speed,
        comparison_mps,
    });
    wheel.last_speed_us = Some(now_us);
    wheel.valid = true;
    wheel.speed_timed_out = false;
}

/// A step whose result is finite and non-negative; a non-finite estimate resets the estimator.
fn checked_step(
    e: &mut impl Estimator,
    dt_s: f64,
    m: &Measurement,
    counters: &mut Counters,
) -> Estimate {
    let mut est = e.step(dt_s, m);
    if !(est.speed_mps.is_finite() && est.slip.is_finite()) {
        counters.estimator_resets += 1;
        e.reset(m);
        est = e.step(0.0, m);
        if !(est.speed_mps.is_finite() && est.slip.is_finite()) {
            est.speed_mps = 0.0;
            est.slip = 0.0;
            est.mode = Mode::LowSpeed;
        }
    }
    est.speed_mps = est.speed_mps.max(0.0);
    est.slip = est.slip.clamp(-1.0, 1.0);
    est
}

/// Fuses wheel speeds; sorts `speeds` in place. `None` for an empty slice.
pub fn fuse(fusion: Fusion, speeds: &mut [f64]) -> Option<f64> {
    if speeds.is_empty() {
        return None;
    }
    let value = match fusion {
        Fusion::Mean => speeds.iter().sum::<f64>() / speeds.len() as f64,
        // The per-wheel combinations (CornerSpeed-based comparisons) use the median under
        // the Kalman filter too.
        Fusion::Kalman | Fusion::Median => {
            speeds.sort_unstable_by(f64::total_cmp);
            let n = speeds.len();
            let hi = speeds.get(n / 2).copied().unwrap_or(0.0);
            if n % 2 == 1 {
                hi
            } else {
                let lo = speeds.get(n / 2 - 1).copied().unwrap_or(hi);
                0.5 * (lo + hi)
            }
        }
    };
    value.is_finite().then_some(value)
}

/// Encodes `value` (`None`: not available) into `data`, clamping into the signal's
/// encodable `range`. Returns 1 when the value had to be clamped or replaced by SNA, else 0.
#[inline]
fn encode_value(signal: &Signal, range: (f64, f64), value: Option<f64>, data: &mut [u8]) -> u64 {
    // The common case inline: a finite value that encodes once clamped. The same arithmetic
    // as `Signal::encode`, without building its errors.
    if let Some(v) = value.filter(|v| v.is_finite()) {
        let clamped = v.clamp(range.0, range.1);
        if let Some(raw) = signal.raw_if_encodable(clamped) {
            if signal.encode_raw(raw, data).is_ok() {
                return u64::from(clamped != v);
            }
        }
    }
    encode_value_slow(signal, range, value, data)
}

#[cold]
fn encode_value_slow(
    signal: &Signal,
    range: (f64, f64),
    value: Option<f64>,
    data: &mut [u8],
) -> u64 {
    let sna_or_zero = |data: &mut [u8]| {
        if signal.encode_not_available(data).is_err() {
            let _ = signal.encode_raw(0, data);
        }
    };
    let Some(value) = value else {
        sna_or_zero(data);
        return 0;
    };
    if !value.is_finite() {
        sna_or_zero(data);
        return 1;
    }
    let (lo, hi) = range;
    let clamped = value.clamp(lo, hi);
    if signal.encode(clamped, data).is_ok() {
        return u64::from(clamped != value);
    }
    // Rounding put it on the SNA raw value or past the edge: step one resolution inwards.
    let inward = if clamped > 0.5 * (lo + hi) {
        clamped - signal.factor().abs()
    } else {
        clamped + signal.factor().abs()
    };
    if signal.encode(inward, data).is_err() {
        sna_or_zero(data);
    }
    1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_mean() {
        assert_eq!(fuse(Fusion::Median, &mut []), None);
        assert_eq!(fuse(Fusion::Median, &mut [3.0]), Some(3.0));
        assert_eq!(fuse(Fusion::Median, &mut [3.0, 5.0]), Some(4.0));
        assert_eq!(fuse(Fusion::Median, &mut [9.0, 3.0, 5.0]), Some(5.0));
        assert_eq!(fuse(Fusion::Median, &mut [100.0, 3.0, 5.0, 4.0]), Some(4.5));
        assert_eq!(fuse(Fusion::Mean, &mut [100.0, 3.0, 5.0, 4.0]), Some(28.0));
        assert_eq!(fuse(Fusion::Mean, &mut [f64::NAN]), None);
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
