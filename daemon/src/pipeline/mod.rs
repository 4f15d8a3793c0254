//! The sans-IO heart of the daemon: frames in, frames out, no clock, no sockets.
//!
//! [`Pipeline::on_frame`] takes a received frame with its timestamp and hands every output
//! frame to a callback; [`Pipeline::on_tick`] advances time without a frame (timeouts). All
//! time comes from the caller, so replaying a log is deterministic and tests drive time
//! directly; the pipeline keeps it monotonic (a frame stamped before its predecessor is
//! counted and processed at the last good time, see [`Pipeline::on_frame`]). Nothing on the
//! per-frame path allocates or formats a string: rejections, timeouts and resumes are logged
//! at most once per second per kind (with the count held back and the frame's time), and
//! only then formatted.
//!
//! The parts: `input` checks and decodes an input frame, `output` encodes an output frame,
//! `freshness` is the one record of when each input was last heard from (validity is derived
//! from it), `time` the monotonic clock and the log throttles, `counters` what is counted.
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
//! 3. An accepted pressure, brake switch or acceleration frame updates the held input. An
//!    accepted wheel speed frame steps that wheel's estimators with dt from the frame
//!    timestamps, the latest brake pressure (T_b = K_b·P_b) and the latest acceleration while
//!    fresh, and tells the vehicle-level filter whether the wheel is braked: yes if its
//!    pressure or the switch says so, unknown if either has not been heard from within its
//!    timeout plus `pressure_hold_ms` (a held value is flagged but still believed), else no.
//!    Without a pressure the torque-based per-wheel observers are not available (their
//!    outputs are SNA); the vehicle-level filter needs no torque.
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

mod counters;
mod freshness;
mod input;
mod output;
mod time;

use canbus::{CanId, Frame, Timestamp};
use dbc::Signal;
use observer::Gains;
use observer::estimators::{
    AccelFault, AnyEstimator, Brake, BrakeArmed, Estimate, Estimator, EstimatorKind, Measurement,
    Mode, SensorFaults, SpeedFusion,
};
use observer::slip::slip;

use crate::config::{Config, Fusion, WheelName};
use crate::mapping::{InputRole, Mapping, MappingError, OutputRole};

pub use counters::{Counters, RejectReason};
use freshness::{Expiry, Freshness};
use input::{Input, Rejection, RejectionDetail};
use output::{FieldEncoder, Output, field_encoders};
use time::{LogTime, MonotonicClock, RateLimiter, Throttle, TimingEvent, TimingLog};

/// The comparison estimators, in `ComparisonSpeeds` order.
pub const COMPARISON_KINDS: [EstimatorKind; 3] = [
    EstimatorKind::Linear,
    EstimatorKind::Nonlinear,
    EstimatorKind::Ekf,
];

/// A wheel frame finding the filter more than this many acceleration periods behind it
/// brings the filter up to its time (see [`Pipeline::on_frame`]): one late sample is jitter,
/// more is a gap.
const ACCEL_LAG_PERIODS: f64 = 1.5;

/// How far past an input's deadline a tick waits before it times the input out, µs. A tick
/// cannot see a frame the kernel has stamped but not yet delivered to this socket, which
/// under load (a flood of foreign frames, a starved virtual machine) comes tens of
/// milliseconds late; timed out then, the wheel settled again and its speed was invalid
/// where a replay of the same frames, which decides at the next frame's own time, was not.
/// A frame's time decides without this grace, live as in a replay; only a bus silent
/// altogether is reported this much later than its inputs' timeouts. (Measured in the vcan
/// VM with the host's two cores saturated and a flood of foreign frames: with 20 ms the
/// live daemon still timed out 8 wheels the replay did not; with 50 ms one run of two
/// agreed, the other, half a second behind its input, did not.)
pub const TICK_TIMEOUT_GRACE_US: u64 = 50_000;

/// Most mapped signals in one input message (4 speeds + 4 pressures + 1 acceleration fit).
pub(crate) const MAX_INPUT_FIELDS: usize = 16;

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
    /// N·m per unit of the pressure signal (bar, or its raw unit).
    brake_gain_nm_per_bar: f64,
    speed_timeout_us: u64,
    pressure_timeout_us: u64,
    /// A brake pressure is mapped: the torque-based observers can run.
    has_pressure: bool,
    primary: BrakeArmed<AnyEstimator>,
    comparison: Option<Box<[BrakeArmed<AnyEstimator>; 3]>>,
    /// Last accepted wheel speed, rad/s (a magnitude).
    omega_radps: f64,
    /// The speed input: the wheel is valid while it is fresh.
    speed: Freshness,
    pressure_bar: f64,
    pressure: Freshness,
    estimate: Option<WheelEstimate>,
    /// After its speed came back from a timeout: the time since when its brake inputs must
    /// have been heard before its brake counts as known (see `apply_input`). A brake value
    /// held over the gap cannot show a brake applied inside it.
    resumed_us: Option<u64>,
}

/// The estimator pipeline. See the module docs.
#[derive(Debug, Clone)]
pub struct Pipeline {
    inputs: Vec<Input>,
    outputs: Vec<Output>,
    timeout_triggers: Vec<usize>,
    wheels: Vec<Wheel>,
    accel_timeout_us: Option<u64>,
    /// The acceleration message's period, µs.
    accel_period_us: u64,
    accel_mps2: Option<f64>,
    accel: Freshness,
    /// The brake switch, if mapped.
    switch: Option<BrakeSwitch>,
    /// How long a timed-out brake input is still believed (flagged), µs.
    brake_hold_us: u64,
    /// The fusion's trust delay and accelerometer hold, µs (its settings, validated).
    trust_delay_us: u64,
    accel_hold_us: u64,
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
    /// Time of the latest frame (inputs are accepted only at frame times, which never go
    /// back).
    frame_us: u64,
    /// No input can time out at or before this time, µs (see `check_timeouts`).
    quiet_until_us: u64,
    /// Frame time, made monotonic: every time above is on this clock.
    time: MonotonicClock,
    time_backwards_log: Throttle,
    timing_log: TimingLog,
}

/// The brake switch input.
#[derive(Debug, Clone, Copy)]
struct BrakeSwitch {
    timeout_us: u64,
    /// The last accepted reading: braking.
    on: bool,
    fresh: Freshness,
}

fn micros(d: std::time::Duration) -> u64 {
    u64::try_from(d.as_micros()).unwrap_or(u64::MAX)
}

/// A validated, finite, non-negative setting in seconds, in µs (saturating).
fn seconds_to_micros(s: f64) -> u64 {
    std::time::Duration::try_from_secs_f64(s).map_or(u64::MAX, micros)
}

impl Pipeline {
    /// Builds the pipeline for a config, reading inputs with `input_db` and sending outputs
    /// with `output_db`, with designed gains.
    pub fn new(
        config: &Config,
        input_db: &dbc::Database,
        output_db: &dbc::Database,
        gains: &Gains,
    ) -> Result<Self, MappingError> {
        let mapping = Mapping::new(config, input_db, output_db)?;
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
                has_pressure: w.pressure_message.is_some(),
                primary: armed(config.estimator.primary),
                comparison: comparison.then(|| Box::new(COMPARISON_KINDS.map(armed))),
                omega_radps: 0.0,
                speed: Freshness::default(),
                pressure_bar: 0.0,
                pressure: Freshness::default(),
                estimate: None,
                resumed_us: None,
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
                    last: p.template,
                    encoders: field_encoders(&fields),
                    fields,
                })
            })
            .collect();
        let settings = fusion_settings(mapping, config);
        Self {
            inputs,
            outputs,
            timeout_triggers: mapping.timeout_triggers.clone(),
            wheels,
            accel_timeout_us: mapping.accel.map(|(_, t)| micros(t)),
            accel_period_us: mapping
                .accel
                .and_then(|(id, _)| mapping.inputs.iter().find(|p| p.message.id() == id))
                .map_or(u64::MAX, |p| micros(p.period.0)),
            accel_mps2: None,
            accel: Freshness::default(),
            switch: mapping.brake_switch.map(|(_, timeout)| BrakeSwitch {
                timeout_us: micros(timeout),
                on: false,
                fresh: Freshness::default(),
            }),
            brake_hold_us: micros(config.estimator.brake_hold),
            trust_delay_us: seconds_to_micros(settings.trust_delay_s),
            accel_hold_us: seconds_to_micros(settings.accel_hold_s),
            fusion: config.estimator.fusion,
            speed_fusion: SpeedFusion::new(settings),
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
            frame_us: 0,
            quiet_until_us: 0,
            time: MonotonicClock::default(),
            time_backwards_log: Throttle::default(),
            timing_log: TimingLog::default(),
        }
    }

    /// What happened so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The accelerometer's scale as the filter's cross-check regresses it against the free
    /// wheels' derivative over its memory (`accel_cal_tau_s`), if the drive so far shows one.
    pub fn accel_scale(&self) -> Option<observer::estimators::ScaleEstimate> {
        self.speed_fusion.accel_scale()
    }

    /// The accelerometer's fault, while the cross-checks leave it out (or read it turned).
    pub fn accel_fault(&self) -> Option<observer::estimators::AccelFault> {
        self.speed_fusion.faults().accel
    }

    /// The primary estimator.
    pub fn primary(&self) -> EstimatorKind {
        self.primary
    }

    /// The latest estimate of wheel `corner`, `None` while it is invalid or absent.
    pub fn wheel_estimate(&self, corner: WheelName) -> Option<WheelEstimate> {
        self.wheels
            .iter()
            .find(|w| w.name == corner && w.speed.is_fresh())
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
        self.vehicle_speed_at(self.clock_us)
    }

    /// [`Self::vehicle_speed`] extrapolated to `at_us` (the pipeline's time base).
    fn vehicle_speed_at(&self, at_us: u64) -> Option<VehicleSpeedEstimate> {
        match self.fusion {
            Fusion::Kalman => {
                // The filter stands at the last acceleration sample; a wheel frame of the same
                // cycle arrives before it. Extrapolate with the held acceleration so the speed
                // sent now is the speed now (else it is one period old: μ·g·10 ms ≈ 0.1 m/s
                // high under hard braking), and its σ with it. Without moving it: the filter
                // moves only with the acceleration samples. However far behind the filter
                // stands: the extrapolation widens σ for every missed sample, and past the
                // accelerometer's hold says it does not know, so it needs no cut of its own.
                // (With the clock moved only by accepted frames, a wheel frame rejected after
                // a 50 ms logger gap sent the speed from before the gap, 0.52 m/s off under
                // hard braking and flagged valid: mc-5-0102 of `report montecarlo --realism`.)
                let ahead_s = self
                    .fusion_us
                    .map_or(0.0, |t| at_us.saturating_sub(t) as f64 * 1e-6);
                let e = if ahead_s > 0.0 {
                    self.speed_fusion.estimate_ahead(ahead_s, self.accel_mps2)
                } else {
                    self.speed_fusion.estimate()
                };
                let v = e.speed_mps;
                (e.initialised && self.wheels.iter().any(|w| w.speed.is_fresh()) && v.is_finite())
                    .then(|| {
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

    /// Works out the vehicle speed at `at_us` once for the output frames about to be sent
    /// (the extrapolation is not free, and every frame of one input must carry the same
    /// value).
    fn refresh_vehicle_speed(&mut self, at_us: u64) {
        self.sent_speed = self.vehicle_speed_at(at_us);
    }

    /// Propagates the Kalman filter to `now_us` with the held acceleration.
    /// The filter stands more than `ACCEL_LAG_PERIODS` acceleration periods behind `now_us`.
    fn fusion_lags(&self, now_us: u64) -> bool {
        self.fusion_us.is_some_and(|t| {
            now_us.saturating_sub(t) as f64 > ACCEL_LAG_PERIODS * self.accel_period_us as f64
        })
    }

    /// Propagates the filter to `now_us` without an acceleration sample (the last is held).
    fn bridge_fusion(&mut self, now_us: u64) {
        let dt_s = match self.fusion_us {
            Some(t) if now_us > t => (now_us - t) as f64 * 1e-6,
            _ => 0.0,
        };
        self.fusion_us = Some(now_us.max(self.fusion_us.unwrap_or(0)));
        self.speed_fusion.predict(dt_s, None);
    }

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
        let pending = |w: &Wheel| w.speed.last_us.is_none() && !w.speed.timed_out;
        if self.wheels.iter().all(|w| w.estimate.is_none()) || self.wheels.iter().any(pending) {
            return StatusMode::Init;
        }
        let valid = self.wheels.iter().filter(|w| w.speed.is_fresh()).count();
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
        self.frame_us = now_us;
        // Time passes with every frame, accepted or not: what is sent after it is the speed now.
        self.clock_us = self.clock_us.max(now_us);
        let stale = self.check_timeouts(now_us);

        if frame.is_error() {
            self.counters.error_frames += 1;
            if frame.error_class().is_some_and(|c| c.is_bus_off()) {
                self.counters.bus_off += 1;
                tracing::warn!(log_time = %LogTime(now_us), "CAN controller reports bus-off");
            }
            self.emit_timeout_set(stale, self.clock_us, out);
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
                self.emit_timeout_set(stale, self.clock_us, out);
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
            self.refresh_vehicle_speed(self.clock_us);
            for t in 0..triggers {
                let Some(&o) = self.inputs.get(index).and_then(|i| i.triggers.get(t)) else {
                    break;
                };
                self.emit(o, out);
            }
        } else {
            self.emit_timeout_set(stale, self.clock_us, out);
        }
    }

    /// Advances time to `now` without a frame: marks inputs stale whose deadline is
    /// [`TICK_TIMEOUT_GRACE_US`] behind `now`, and if a wheel went stale sends the fused
    /// speed and status at once (stamped `now` by the caller).
    pub fn on_tick(&mut self, now: Timestamp, out: &mut impl FnMut(Frame)) {
        let now_us = self.time.at(now.as_micros());
        if self.start_us.is_none() {
            return;
        }
        let stale = self.check_timeouts(now_us.saturating_sub(TICK_TIMEOUT_GRACE_US));
        // The set is extrapolated to the tick's time, but the clock stays the frames': a
        // tick's `now` is a guess (the last frame's time plus the time since), which under
        // load runs ahead of frames still on their way, and a frame's outputs extrapolated
        // to it then differed from a replay's (σ 0.175 against 0.153 m/s, a live VM run
        // with the CPU saturated).
        self.emit_timeout_set(stale, self.clock_us.max(now_us), out);
    }

    #[cold]
    fn time_went_back(&mut self, now_us: u64, back_us: u64) {
        self.counters.time_backwards += 1;
        if let Some(suppressed) = self.time_backwards_log.allow(now_us) {
            tracing::warn!(
                log_time = %LogTime(now_us),
                back_us,
                suppressed,
                "input time went backwards by {back_us} µs; frame processed at the last good time"
            );
        }
    }

    /// If a wheel went stale, the fused speed (extrapolated to `at_us`) and the status.
    fn emit_timeout_set(&mut self, stale: bool, at_us: u64, out: &mut impl FnMut(Frame)) {
        if stale {
            self.refresh_vehicle_speed(at_us);
            for t in 0..self.timeout_triggers.len() {
                if let Some(&o) = self.timeout_triggers.get(t) {
                    self.emit(o, out);
                }
            }
        }
    }

    /// Marks inputs stale; true if a wheel became invalid.
    ///
    /// Most frames find nothing to mark: after a pass, the earliest time any input could
    /// time out is kept, and until then the pass is skipped. Exact, because an input's
    /// deadline (its last sample, or the start, plus its timeout) only moves later: samples
    /// are accepted at frame times, which never go back; one timed out now can come back
    /// no earlier than the latest frame.
    fn check_timeouts(&mut self, now_us: u64) -> bool {
        if now_us <= self.quiet_until_us {
            return false;
        }
        let wheel_lost = self.expire_inputs(now_us);
        self.quiet_until_us = self.earliest_timeout_us();
        wheel_lost
    }

    /// The earliest time after which some input may time out (see `check_timeouts`).
    fn earliest_timeout_us(&self) -> u64 {
        let (start_us, frame_us) = (self.start_us.unwrap_or(self.frame_us), self.frame_us);
        let deadline = |f: &Freshness, timeout_us: u64| {
            let from = if f.timed_out {
                frame_us
            } else {
                f.last_us.unwrap_or(start_us)
            };
            from.saturating_add(timeout_us)
        };
        let mut earliest = u64::MAX;
        for w in &self.wheels {
            earliest = earliest.min(deadline(&w.speed, w.speed_timeout_us));
            if w.has_pressure {
                earliest = earliest.min(deadline(&w.pressure, w.pressure_timeout_us));
            }
        }
        if let Some(timeout_us) = self.accel_timeout_us {
            earliest = earliest.min(deadline(&self.accel, timeout_us));
        }
        if let Some(sw) = &self.switch {
            earliest = earliest.min(deadline(&sw.fresh, sw.timeout_us));
        }
        earliest
    }

    /// Marks inputs stale (the pass of `check_timeouts`); true if a wheel became invalid.
    fn expire_inputs(&mut self, now_us: u64) -> bool {
        let start = self.start_us.unwrap_or(now_us);
        let mut wheel_lost = false;
        for w in &mut self.wheels {
            let was_valid = w.speed.is_fresh();
            if w.speed.expire(now_us, start, w.speed_timeout_us) != Expiry::Unchanged {
                // The fusion takes the wheel back when it comes back (see `apply_input`).
                self.counters.wheel_timeouts += 1;
                if let Some(suppressed) = self.timing_log.allow(TimingEvent::WheelTimeout, now_us) {
                    tracing::warn!(
                        log_time = %LogTime(now_us),
                        wheel = w.name.as_str(),
                        suppressed,
                        "wheel speed timed out; wheel invalid"
                    );
                }
                wheel_lost |= was_valid;
            }
            if w.has_pressure
                && w.pressure.expire(now_us, start, w.pressure_timeout_us) != Expiry::Unchanged
            {
                self.counters.pressure_timeouts += 1;
                if let Some(suppressed) =
                    self.timing_log.allow(TimingEvent::PressureTimeout, now_us)
                {
                    tracing::warn!(
                        log_time = %LogTime(now_us),
                        wheel = w.name.as_str(),
                        suppressed,
                        hold_ms = self.brake_hold_us / 1000,
                        "brake pressure timed out; last value held, then brake unknown"
                    );
                }
            }
        }
        if let Some(timeout_us) = self.accel_timeout_us {
            if self.accel.expire(now_us, start, timeout_us) != Expiry::Unchanged {
                self.accel_mps2 = None;
                self.counters.accel_timeouts += 1;
                if let Some(suppressed) = self.timing_log.allow(TimingEvent::AccelTimeout, now_us) {
                    tracing::warn!(log_time = %LogTime(now_us), suppressed, "longitudinal acceleration timed out");
                }
            }
        }
        if let Some(sw) = &mut self.switch {
            if sw.fresh.expire(now_us, start, sw.timeout_us) != Expiry::Unchanged {
                self.counters.brake_switch_timeouts += 1;
                if let Some(suppressed) = self.timing_log.allow(TimingEvent::SwitchTimeout, now_us)
                {
                    tracing::warn!(
                        log_time = %LogTime(now_us),
                        suppressed,
                        hold_ms = self.brake_hold_us / 1000,
                        "brake switch timed out; last value held, then brake unknown"
                    );
                }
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
        match self.inputs.get_mut(index) {
            Some(input) => input.check(now_us, data, values, &mut self.counters),
            None => Ok(None),
        }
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
                log_time = %LogTime(now_us),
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
        // Pressures, the switch and acceleration first, so a frame that carries both a wheel
        // speed and its brake input steps the estimator with the new brake input.
        let mut speeds = [None::<(usize, f64)>; 4];
        let mut n_speeds = 0;
        let mut accel_arrived = false;
        let mut new_accel = None;
        let mut accel_clipped = false;
        for ((signal, role, to_si), value) in input.fields.iter().zip(values.iter()) {
            let Some(value) = value else { continue };
            match *role {
                InputRole::BrakePressure(w) => {
                    if let Some(wheel) = self.wheels.get_mut(w) {
                        // A negative gauge reading brakes nothing.
                        wheel.pressure_bar = value.max(0.0);
                        if wheel.pressure.accept(now_us) {
                            if let Some(suppressed) =
                                self.timing_log.allow(TimingEvent::PressureResume, now_us)
                            {
                                tracing::info!(
                                    log_time = %LogTime(now_us),
                                    wheel = wheel.name.as_str(),
                                    suppressed,
                                    "brake pressure resumed"
                                );
                            }
                        }
                    }
                }
                InputRole::BrakeSwitch => {
                    if let Some(sw) = &mut self.switch {
                        sw.on = *value >= 0.5;
                        if sw.fresh.accept(now_us) {
                            if let Some(suppressed) =
                                self.timing_log.allow(TimingEvent::SwitchResume, now_us)
                            {
                                tracing::info!(log_time = %LogTime(now_us), suppressed, "brake switch resumed");
                            }
                        }
                    }
                }
                InputRole::LongAccel => {
                    // A known mounting (backwards, tilted) is undone before anything uses it.
                    let (scale, offset) = self.accel_mounting;
                    let reading_mps2 = (*value - offset) / scale;
                    if signal.at_full_scale(*value / *to_si) {
                        // At the sensor's full scale the reading bounds the acceleration
                        // rather than measures it (a clipped sensor, or an ECU that parks the
                        // signal at a rail while it wakes: a real Kona EV's ESP reads +10.24
                        // m/s² parked). The filter carries on without it as through a missed
                        // sample: the last value below full scale held, its error growing,
                        // then the wheels' trend. Integrated, the Kona's rail moved v̂ 0.4 m/s
                        // in 40 ms, flagged valid. (Following the wheels' trend at once instead
                        // lags a brake onset: a Civic's ±5.1 m/s² sensor then left v̂ 0.26 m/s
                        // high, σ 0.25, against 0.18 with the hold.)
                        accel_clipped = true;
                        self.speed_fusion.accel_at_full_scale(reading_mps2);
                        self.counters.accel_full_scale += 1;
                        if let Some(suppressed) =
                            self.timing_log.allow(TimingEvent::AccelFullScale, now_us)
                        {
                            tracing::warn!(
                                log_time = %LogTime(now_us),
                                value = *value,
                                suppressed,
                                "longitudinal acceleration at its full scale: not used"
                            );
                        }
                    } else {
                        new_accel = Some(reading_mps2);
                        // Only a usable sample keeps the input fresh: a sensor stuck at a
                        // rail times out (LongAccelTimeout) like a silent one.
                        if self.accel.accept(now_us) {
                            if let Some(suppressed) =
                                self.timing_log.allow(TimingEvent::AccelResume, now_us)
                            {
                                tracing::info!(log_time = %LogTime(now_us), suppressed, "longitudinal acceleration resumed");
                            }
                        }
                    }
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
        if accel_clipped {
            self.accel_mps2 = None;
        } else if new_accel.is_some() {
            self.accel_mps2 = new_accel;
        }
        if accel_arrived || (n_speeds > 0 && (!self.has_accel || self.accel.timed_out)) {
            // An acceleration sample is the mean over the interval that ends now: propagate
            // with it over that interval. Without one, the wheel frames drive the clock.
            self.advance_fusion(now_us);
        } else if n_speeds > 0 && self.fusion_lags(now_us) {
            // The wheels came back from a gap before the accelerometer did (a logger that
            // drops bursts): bring the filter to the wheels' time with the last acceleration
            // held and its error growing, rather than compare speeds a gap apart.
            self.bridge_fusion(now_us);
        }
        let accel = self.accel_mps2;
        let (hold_us, braked_torque_nm, switch) =
            (self.brake_hold_us, self.braked_torque_nm, self.switch);
        let trust_delay_us = self.trust_delay_us;
        // Each wheel's brake, once per frame (a wheel's own gap handling below does not move
        // it). One heard applied on any wheel is told to the fusion before it reads this
        // frame's wheels: a wheel back from a gap is then not taken as free at once, whichever
        // wheel is read first (a gap over the brake onset: the ice side's wheel, released by
        // the ABS inside it, was read before the braked side's and fused as free at 27 % slip).
        let brakes: [Brake; 4] = std::array::from_fn(|i| match self.wheels.get(i) {
            Some(wheel) if n_speeds > 0 => {
                brake_state(wheel, switch.as_ref(), now_us, hold_us, braked_torque_nm)
            }
            _ => Brake::Unknown,
        });
        if brakes.contains(&Brake::Applied) {
            self.speed_fusion.brake_applied();
        }
        for (w, omega) in speeds.iter().flatten() {
            if let Some(wheel) = self.wheels.get_mut(*w) {
                if wheel.speed.timed_out {
                    // Back from a timeout: the fusion drops what it queued and fitted before
                    // the gap, and trusts the wheel again once its brake is heard released
                    // after it (if it rolled free before). Reading on across even a short
                    // gap with the held brake is not safe: a brake onset inside the gap, with
                    // the held pressure still saying released, made v̂ look certain 0.7 m/s
                    // off on a Monte Carlo stop with logger gaps (mc-1-0173 of `--realism`).
                    // A brake frame heard inside the gap counts if it is no older than the
                    // fusion's trust delay when the wheel comes back: a brake onset after it
                    // could build no more slip than the fusion allows a resumed reading.
                    let gap_from_us = wheel.speed.last_us.unwrap_or(0);
                    if wheel.resumed_us.is_none()
                        && brake_silent_before(wheel, switch.as_ref(), gap_from_us)
                    {
                        // Its brake input had gone silent before the wheel did (and not in an
                        // earlier gap the wheel is still coming back from): not a gap of the
                        // logger but a dead input, whose return must not be taken for a release
                        // heard after a gap. It settles afresh.
                        self.speed_fusion.forget_wheel(*w);
                        wheel.resumed_us = None;
                    } else {
                        let pedal_switch = !wheel.has_pressure && switch.is_some();
                        self.speed_fusion.resume_wheel(*w, pedal_switch);
                        wheel.resumed_us = Some(
                            now_us
                                .saturating_sub(trust_delay_us)
                                .max(gap_from_us.saturating_add(1)),
                        );
                    }
                }
                let mut brake = brakes.get(*w).copied().unwrap_or(Brake::Unknown);
                if let Some(resumed_us) = wheel.resumed_us {
                    if brake_heard_since(wheel, switch.as_ref(), resumed_us) {
                        wheel.resumed_us = None;
                    } else if brake == Brake::Released {
                        brake = Brake::Unknown;
                    }
                }
                if step_wheel(wheel, now_us, *omega, accel, &mut self.counters) {
                    if let Some(suppressed) =
                        self.timing_log.allow(TimingEvent::WheelResume, now_us)
                    {
                        tracing::info!(
                            log_time = %LogTime(now_us),
                            wheel = wheel.name.as_str(),
                            suppressed,
                            "wheel speed resumed; estimators re-initialised"
                        );
                    }
                }
                self.speed_fusion.update_wheel(*w, wheel.omega_radps, brake);
            }
        }
        // Only when every input has timed out is a reset in question (after a wheel frame,
        // never): the rest is not worked out per frame.
        let all_timed_out = self.accel_timeout_us.is_none_or(|_| self.accel.timed_out)
            && self.wheels.iter().all(|w| !w.speed.is_fresh());
        if all_timed_out {
            // With an accelerometer and free-rolling wheels the filter bridges a silence up to
            // the accelerometer's hold (its σ growing meanwhile); otherwise up to the brake
            // inputs' hold, and starts over after it: a braked wheel's slip fitted afresh on a
            // filter bridged that long claimed 0.3 m/s and was 0.9 off (mc-1-0149 of
            // `--realism`).
            let bridged_us = if self.has_accel && self.speed_fusion.wheels_free() {
                self.accel_hold_us
            } else {
                hold_us
            };
            let silent_long = |f: &Freshness, timeout_us: u64| {
                f.last_us.is_none_or(|t| {
                    now_us.saturating_sub(t) > timeout_us.saturating_add(bridged_us)
                })
            };
            let accel_gone = self
                .accel_timeout_us
                .is_none_or(|t| silent_long(&self.accel, t));
            if accel_gone
                && self
                    .wheels
                    .iter()
                    .all(|w| silent_long(&w.speed, w.speed_timeout_us))
            {
                // Nothing has carried the estimate for longer than a short gap: start over
                // from the next wheel.
                self.speed_fusion.reset();
            }
        }
        self.note_sensor_faults(now_us);
    }

    /// Logs each sensor the cross-checks isolate or take back, once per change (a change is
    /// rare: isolating needs a persistent disagreement, taking back a second of agreement).
    fn note_sensor_faults(&mut self, now_us: u64) {
        let faults = self.speed_fusion.faults();
        if faults == self.sensor_faults {
            return;
        }
        let before = std::mem::replace(&mut self.sensor_faults, faults);
        self.counters.sensor_isolations = u64::from(self.speed_fusion.isolations());
        if before.accel != faults.accel {
            match faults.accel {
                Some(AccelFault::Reversed) => tracing::warn!(
                    log_time = %LogTime(now_us),
                    "accelerometer reads backwards: used with its sign turned \
                     (declare it with [accel] scale = -1.0)"
                ),
                Some(fault) => tracing::warn!(
                    log_time = %LogTime(now_us),
                    fault = ?fault,
                    scale = ?self.speed_fusion.accel_scale().map(|e| e.scale),
                    "accelerometer disagrees with the wheels: left out of VehicleSpeed"
                ),
                None => {
                    tracing::info!(log_time = %LogTime(now_us), "accelerometer agrees with the wheels again: used")
                }
            }
        }
        for (i, wheel) in self.wheels.iter().enumerate() {
            let (was, now) = (before.wheels.get(i), faults.wheels.get(i));
            if was == now {
                continue;
            }
            match now.copied().flatten() {
                Some(fault) => tracing::warn!(
                    log_time = %LogTime(now_us),
                    wheel = wheel.name.as_str(),
                    fault = ?fault,
                    "wheel speed disagrees with the other wheels: left out of VehicleSpeed"
                ),
                None => tracing::info!(
                    log_time = %LogTime(now_us),
                    wheel = wheel.name.as_str(),
                    "wheel speed agrees with the other wheels again: used"
                ),
            }
        }
    }

    fn fused(&self, pick: impl Fn(&WheelEstimate) -> f64) -> Option<f64> {
        let mut speeds = [0.0f64; 4];
        let mut n = 0;
        for w in self
            .wheels
            .iter()
            .filter(|w| w.speed.is_fresh() && w.has_pressure)
        {
            if let (Some(e), Some(slot)) = (w.estimate.as_ref(), speeds.get_mut(n)) {
                *slot = pick(e);
                n += 1;
            }
        }
        fuse(self.fusion, speeds.get_mut(..n).unwrap_or_default())
    }

    fn value_of(&self, role: OutputRole) -> Option<f64> {
        let wheel = |w: usize| self.wheels.get(w);
        // The torque-based observers' estimates: not available without a brake pressure.
        let valid_estimate = |w: usize| {
            wheel(w)
                .filter(|w| w.speed.is_fresh() && w.has_pressure)
                .and_then(|w| w.estimate)
        };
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
                Fusion::Kalman => wheel(w).filter(|w| w.speed.is_fresh()).and_then(|wh| {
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
            OutputRole::WheelValid(w) => bit(wheel(w).is_some_and(|w| w.speed.is_fresh())),
            OutputRole::SpeedTimeout(w) => bit(wheel(w).is_some_and(|w| w.speed.timed_out)),
            OutputRole::PressureTimeout(w) => bit(wheel(w).is_some_and(|w| w.pressure.timed_out)),
            OutputRole::AccelTimeout => bit(self.accel.timed_out),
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
        // Through memos, from the last payload: a repeated value's bits are already there.
        let remembers = output.encoders.first().is_some_and(FieldEncoder::remembers);
        let mut data = if remembers {
            output.last
        } else {
            output.template
        };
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
        if remembers {
            // Before the protection: the counter and checksum are written afresh each time.
            output.last = data;
        }
        if let Some(e2e) = &output.e2e {
            let payload = data.get_mut(..output.size).unwrap_or_default();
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

/// The filter's settings: the config's, with the sensor period of the bus (the
/// accelerometer's message, else the fastest wheel speed message) in place of the core's
/// 10 ms default. Assumed 10 ms for a 20 ms accelerometer, every other sample would count as
/// a missed one and widen σ.
fn fusion_settings(mapping: &Mapping, config: &Config) -> observer::estimators::FusionSettings {
    // `Config` checked these settings when it was loaded.
    let settings = config.fusion_settings();
    let period_of = |id: u32| {
        mapping
            .inputs
            .iter()
            .find(|p| p.message.id() == id)
            .map(|p| p.period.0.as_secs_f64())
    };
    let sensor_period_s = match mapping.accel {
        Some((id, _)) => period_of(id),
        None => mapping
            .wheels
            .iter()
            .filter_map(|w| period_of(w.speed_message))
            .reduce(f64::min),
    };
    match sensor_period_s {
        Some(period) => {
            let with_period = observer::estimators::FusionSettings {
                accel_sample_period_s: period,
                ..settings
            };
            // A period the core refuses (a trust delay longer than it can queue) keeps the
            // default rather than fail at run time.
            if with_period.validate().is_ok() {
                with_period
            } else {
                settings
            }
        }
        None => settings,
    }
}

/// Whether a wheel is braked, from its pressure and the brake switch, whichever are mapped.
///
/// Either one saying "braking" makes it braked. An input that has not been heard from, or
/// whose timeout and hold have run out, makes it unknown unless the other says braking:
/// taking an unknown brake for released would trust a wheel that may be slipping (the
/// daemon joined mid-stop, or the input went silent).
fn brake_state(
    wheel: &Wheel,
    switch: Option<&BrakeSwitch>,
    now_us: u64,
    hold_us: u64,
    braked_torque_nm: f64,
) -> Brake {
    let pressure = wheel.has_pressure.then(|| {
        if !wheel
            .pressure
            .is_believed(now_us, wheel.pressure_timeout_us, hold_us)
        {
            Brake::Unknown
        } else if wheel.brake_gain_nm_per_bar * wheel.pressure_bar >= braked_torque_nm {
            Brake::Applied
        } else {
            Brake::Released
        }
    });
    let switch = switch.map(|sw| {
        if !sw.fresh.is_believed(now_us, sw.timeout_us, hold_us) {
            Brake::Unknown
        } else if sw.on {
            Brake::Applied
        } else {
            Brake::Released
        }
    });
    match (pressure, switch) {
        (Some(Brake::Applied), _) | (_, Some(Brake::Applied)) => Brake::Applied,
        (Some(Brake::Released), None | Some(Brake::Released)) | (None, Some(Brake::Released)) => {
            Brake::Released
        }
        _ => Brake::Unknown,
    }
}

/// Whether some brake input of `wheel` had been silent for longer than its timeout at
/// `at_us` (or never heard).
fn brake_silent_before(wheel: &Wheel, switch: Option<&BrakeSwitch>, at_us: u64) -> bool {
    let silent = |f: &Freshness, timeout_us: u64| {
        f.last_us
            .is_none_or(|t| at_us.saturating_sub(t) > timeout_us)
    };
    (wheel.has_pressure && silent(&wheel.pressure, wheel.pressure_timeout_us))
        || switch.is_some_and(|sw| silent(&sw.fresh, sw.timeout_us))
}

/// Whether every brake input of `wheel` has been accepted at or after `since_us`.
fn brake_heard_since(wheel: &Wheel, switch: Option<&BrakeSwitch>, since_us: u64) -> bool {
    let heard = |f: &Freshness| f.last_us.is_some_and(|t| t >= since_us);
    (!wheel.has_pressure || heard(&wheel.pressure)) && switch.is_none_or(|sw| heard(&sw.fresh))
}

/// Steps one wheel's estimators on an accepted speed sample; true if the wheel resumed
/// after a timeout (its estimators were re-initialised).
fn step_wheel(
    wheel: &mut Wheel,
    now_us: u64,
    omega_radps: f64,
    accel_mps2: Option<f64>,
    counters: &mut Counters,
) -> bool {
    let m = Measurement {
        // Speeds are magnitudes: rolling backwards brakes like rolling forwards.
        wheel_speed_radps: omega_radps.abs(),
        brake_torque_nm: wheel.brake_gain_nm_per_bar * wheel.pressure_bar,
        long_accel_mps2: accel_mps2,
    };
    wheel.omega_radps = m.wheel_speed_radps;
    let fresh = !wheel.speed.is_fresh();
    let dt_s = match (fresh, wheel.speed.last_us) {
        (false, Some(last)) if now_us > last => (now_us - last) as f64 * 1e-6,
        _ => 0.0,
    };
    let resumed = wheel.speed.accept(now_us);
    if resumed {
        counters.wheel_resumes += 1;
    }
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
    resumed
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
}
