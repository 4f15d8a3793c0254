//! The simulation core: plant, ABS, sensors and frame encoding, advanced one sensor cycle at a
//! time. Pure: no clock, no I/O. Time is the count of plant steps; frame timestamps are a fixed
//! epoch plus simulated time, so the same scenario and seed always give the same frames.
//!
//! One cycle (10 ms at the default rates) is:
//! 1. `steps_per_sample` plant steps (1 ms RK4 each). Before each step the road changes that are
//!    due are applied and the brake command is evaluated on the *true* state (the ABS sees the
//!    true slip, as an ECU with its own fast sensing would); the command (and the `[drive]`
//!    torque, while its phase is on) is held over the step. After each step every sensor
//!    accumulates the true value (wheel speed ω, brake pressure T_b/K_b from the actuator's
//!    output torque, and the accelerometer's reading: body acceleration plus gravity along the
//!    grade and the pitched body, see [`Plant::accelerometer_mps2`]).
//! 2. Every sensor closes its window: mean × gain + bias + noise (the gain is `accel_scale` or
//!    a wheel's `speed_scale` for those sensors); a stuck sensor (`*_stuck_after_s`) then
//!    sends its last sample from before the stuck time instead.
//! 3. The messages are encoded through `vehicle.dbc` (a missing wheel's signal is SNA), given
//!    their alive counter and checksum with the DBC's E2E, and the scenario's faults are applied.
//!    With a vehicle config ([`Simulation::with_vehicle_config`]) they are the car's messages
//!    instead, each sent when its period is due, in the config's units and E2E profiles.
//! 4. The truth row is the true state at the end of the window, i.e. at the frames' timestamp.

use std::sync::OnceLock;

use canbus::{Frame, Timestamp};
use dbc::{Database, E2e, Message};
use observer::TyreModel;
use observer::plant::{BangBangAbs, Plant};
use observer::sensors::{Sensor, SensorError};

use crate::scenario::{
    ChangeTrigger, ControllerKind, Fault, FaultKind, GapState, MessageName, RoadChange, Scenario,
    WheelPos, seconds_to_us,
};
use crate::vehicle_config::{CarSlot, VehicleConfig};

/// Timestamp of t = 0 in fast mode: 2023-11-14T22:13:20Z, in µs since the Unix epoch.
pub const DEFAULT_EPOCH_US: u64 = 1_700_000_000_000_000;

/// Why a simulation could not be set up or a frame could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The built-in DBC does not parse (a build defect, reported rather than panicking).
    #[error(transparent)]
    Dbc(#[from] dbc::DbcError),
    /// A message the simulator sends is missing from the DBC.
    #[error("vehicle.dbc has no message {0}")]
    MissingMessage(&'static str),
    /// A signal the simulator sends is missing from the DBC.
    #[error("vehicle.dbc message {message} has no signal {signal}")]
    MissingSignal {
        /// The message.
        message: &'static str,
        /// The signal.
        signal: String,
    },
    /// A message has no alive counter/checksum pair.
    #[error("vehicle.dbc message {0} has no alive counter and checksum")]
    NotProtected(&'static str),
    /// The vehicle parameters are invalid.
    #[error(transparent)]
    Model(#[from] observer::ModelError),
    /// A signal value could not be encoded.
    #[error("encoding {signal}: {error}")]
    Encode {
        /// The signal.
        signal: String,
        /// Why (shown in the message, so not chained as a source).
        error: dbc::EncodeError,
    },
    /// E2E protection failed.
    #[error(transparent)]
    E2e(#[from] dbc::E2eError),
    /// The frame could not be built.
    #[error(transparent)]
    Frame(#[from] canbus::FrameError),
    /// The scenario and the `--vehicle-config` do not fit together.
    #[error("vehicle config {path}: {reason}")]
    VehicleConfig {
        /// The vehicle config.
        path: String,
        /// Why.
        reason: String,
    },
}

/// Why the run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndReason {
    /// The body speed fell below `stop_speed_mps` (and the tail has run).
    Stopped,
    /// `max_duration_s` was reached first.
    TimeLimit,
}

/// The true state of one wheel at a cycle's timestamp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelTruth {
    /// Which wheel.
    pub wheel: WheelPos,
    /// ω, rad/s.
    pub wheel_speed_radps: f64,
    /// λ.
    pub slip: f64,
    /// Actuator output torque, N·m.
    pub brake_torque_nm: f64,
    /// T_b / K_b, bar.
    pub brake_pressure_bar: f64,
    /// μ acting on the wheel.
    pub mu: f64,
}

/// The true state at a cycle's timestamp.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthRow {
    /// Same as the cycle's frame timestamp.
    pub timestamp: Timestamp,
    /// Simulated seconds since t = 0.
    pub time_s: f64,
    /// v, m/s.
    pub vehicle_speed_mps: f64,
    /// Body acceleration, m/s² (negative while braking).
    pub accel_mps2: f64,
    /// Distance travelled, m.
    pub distance_m: f64,
    /// Every wheel present, in FL, FR, RL, RR order.
    pub wheels: Vec<WheelTruth>,
}

/// One sensor cycle's output.
#[derive(Debug, Clone, PartialEq)]
pub struct Cycle {
    /// 1 for the first cycle.
    pub index: u64,
    /// Timestamp of every frame of this cycle (epoch + simulated time).
    pub timestamp: Timestamp,
    /// The frames, in message order (WheelSpeedsFront, WheelSpeedsRear, BrakePressuresFront,
    /// BrakePressuresRear, VehicleAccel), with faults applied.
    pub frames: Vec<Frame>,
    /// The true state at `timestamp`.
    pub truth: TruthRow,
}

/// What a signal carries, with the factors from the simulator's units to the signal's.
#[derive(Debug, Clone)]
enum Slot {
    /// The wheel's sampled ω times the factor.
    WheelSpeed(WheelPos, f64),
    /// The mean over the wheels present of their sampled pressure (bar, at the scenario's
    /// gain) times each one's factor: one wheel at factor 1 for `vehicle.dbc`, several for a
    /// car's shared master-cylinder pressure.
    Pressure(Vec<(WheelPos, f64)>),
    /// The acceleration as a sensor mounted with `scale`, `offset` reads it, per unit.
    Accel {
        scale: f64,
        offset_mps2: f64,
        mps2_per_unit: f64,
    },
    /// 1 while the brake is on.
    BrakeSwitch,
}

/// Which scenario faults a message takes.
#[derive(Debug, Clone)]
enum Target {
    /// A `vehicle.dbc` message, by name.
    Builtin(MessageName),
    /// A car's message (`--vehicle-config`): by the wheels whose speed and pressure it carries.
    Car {
        speed: Vec<WheelPos>,
        pressure: Vec<WheelPos>,
    },
}

impl Target {
    fn takes(&self, f: &Fault) -> bool {
        match self {
            Target::Builtin(name) => f.targets(*name),
            Target::Car { speed, pressure } => match (f.kind, f.wheel) {
                (FaultKind::Sna, Some(w)) => speed.contains(&w) || pressure.contains(&w),
                (_, Some(w)) => speed.contains(&w),
                // Refused when the simulation is set up.
                (_, None) => f.message.is_none(),
            },
        }
    }
}

#[derive(Debug, Clone)]
struct TxMessage {
    target: Target,
    message: Message,
    /// Its protection: required for `vehicle.dbc`, as the car's DBC and config say otherwise.
    e2e: Option<E2e>,
    /// (signal index, what it carries)
    slots: Vec<(usize, Slot)>,
    counter: u8,
    /// Its period, µs; `None`: every cycle.
    period_us: Option<u64>,
    /// The next time it is due, µs since t = 0.
    next_due_us: u64,
}

#[derive(Debug, Clone)]
struct WheelSim {
    pos: WheelPos,
    brake_gain_nm_per_bar: f64,
    driven: bool,
    speed_sensor: Sensor,
    speed_freeze: Freeze,
    pressure_sensor: Sensor,
}

/// A stuck sensor (`accel_stuck_after_s`, `speed_stuck_after_s`): from `from_us` on, its
/// output repeats the last sample taken before that time. The sensor is still sampled every
/// cycle, so its noise stream advances exactly as without the fault.
#[derive(Debug, Clone, Copy)]
struct Freeze {
    from_us: Option<u64>,
    last: Option<f64>,
}

impl Freeze {
    fn new(after_s: Option<f64>) -> Self {
        Self {
            from_us: after_s.map(seconds_to_us),
            last: None,
        }
    }

    /// The value sent for `sample`, taken at `t_us`. Stuck from before the first sample, the
    /// first sample is the one that freezes.
    fn apply(&mut self, t_us: u64, sample: f64) -> f64 {
        if self.from_us.is_some_and(|from| t_us >= from) {
            *self.last.get_or_insert(sample)
        } else {
            self.last = Some(sample);
            sample
        }
    }
}

/// A running scenario.
#[derive(Debug, Clone)]
pub struct Simulation {
    scenario: Scenario,
    plant: Plant,
    abs: BangBangAbs,
    wheels: Vec<WheelSim>,
    accel_sensor: Sensor,
    accel_freeze: Freeze,
    messages: Vec<TxMessage>,
    road_changes: Vec<(RoadChange, bool)>,
    commands_nm: Vec<f64>,
    epoch_us: u64,
    step_s: f64,
    steps_per_cycle: u32,
    period_us: u64,
    steps: u64,
    cycle: u64,
    stop_crossed_us: Option<u64>,
    end: Option<EndReason>,
    /// Per scenario fault: its random gaps (`None` unless `"random-gaps"`).
    gaps: Vec<Option<GapState>>,
    drive_nm: Vec<f64>,
    /// Whether the brake was on over the last plant step (the brake switch).
    brake_on: bool,
}

/// Noise stream ids: one per sensor, so adding a wheel does not change the others' noise.
fn speed_stream(w: WheelPos) -> u64 {
    1 + w.index() as u64
}
fn pressure_stream(w: WheelPos) -> u64 {
    5 + w.index() as u64
}
const ACCEL_STREAM: u64 = 9;

impl Simulation {
    /// Sets up a scenario at t = 0 with frames stamped from [`DEFAULT_EPOCH_US`].
    pub fn new(scenario: &Scenario) -> Result<Self, SimError> {
        Self::with_epoch(scenario, DEFAULT_EPOCH_US)
    }

    /// Sets up a scenario whose t = 0 is `epoch_us` µs after the Unix epoch (real-time runs use
    /// the wall clock at start).
    pub fn with_epoch(scenario: &Scenario, epoch_us: u64) -> Result<Self, SimError> {
        Self::build(scenario, epoch_us, None)
    }

    /// [`Self::with_epoch`], sending through a car's DBC, signal names, units, periods and E2E
    /// as `vehicle` (an estimatord config, `--vehicle-config`) maps them, instead of the
    /// built-in `vehicle.dbc` messages. Every wheel the config maps must be in the scenario,
    /// and faults may target a wheel or every message, not a `vehicle.dbc` message by name.
    pub fn with_vehicle_config(
        scenario: &Scenario,
        epoch_us: u64,
        vehicle: &VehicleConfig,
    ) -> Result<Self, SimError> {
        Self::build(scenario, epoch_us, Some(vehicle))
    }

    fn build(
        scenario: &Scenario,
        epoch_us: u64,
        car: Option<&VehicleConfig>,
    ) -> Result<Self, SimError> {
        let vehicle = scenario.vehicle.quarter_vehicle();
        vehicle.validate()?;
        let positions = scenario.wheel_positions();
        let mut tyres = Vec::with_capacity(positions.len());
        let mut radii = Vec::with_capacity(positions.len());
        let mut wheels = Vec::with_capacity(positions.len());
        let s = &scenario.sensors;
        for pos in &positions {
            let Some(spec) = scenario.wheels.iter().find(|w| w.name == *pos) else {
                continue;
            };
            spec.road.tyre.validate()?;
            tyres.push(spec.road.tyre);
            radii.push(spec.rolling_radius(&scenario.vehicle));
            wheels.push(WheelSim {
                pos: *pos,
                brake_gain_nm_per_bar: spec.brake_gain_nm_per_bar,
                driven: spec.driven,
                speed_sensor: Sensor::new(
                    SensorError {
                        noise_std: s.wheel_speed_noise_radps,
                        bias: s.wheel_speed_bias_radps,
                        gain: spec.speed_scale,
                    },
                    scenario.seed,
                    speed_stream(*pos),
                ),
                speed_freeze: Freeze::new(spec.speed_stuck_after_s),
                pressure_sensor: Sensor::new(
                    SensorError {
                        noise_std: s.pressure_noise_bar,
                        bias: s.pressure_bias_bar,
                        gain: s.pressure_gain,
                    },
                    scenario.seed,
                    pressure_stream(*pos),
                ),
            });
        }
        let mut plant = Plant::new(vehicle, scenario.initial_speed_mps, &tyres);
        plant.actuator_tau_s = scenario.vehicle.actuator_tau_s;
        let half_track_m = 0.5 * scenario.vehicle.track_width_m;
        for ((pw, w), radius_m) in plant.wheels.iter_mut().zip(&wheels).zip(radii) {
            pw.radius_m = radius_m;
            // ISO 8855: y positive to the left.
            pw.lateral_position_m = if matches!(w.pos, WheelPos::FL | WheelPos::RL) {
                half_track_m
            } else {
                -half_track_m
            };
        }
        plant.yaw_rate_radps = scenario.motion.yaw_rate_radps;
        plant.grade_rad = scenario.motion.grade_rad();
        plant.pitch_rad_per_mps2 = scenario.motion.pitch_rad_per_mps2();
        plant.roll_freely();
        let period_us = scenario.sample_period_us();
        let gaps = scenario
            .faults
            .iter()
            .enumerate()
            .map(|(i, f)| {
                f.random_gaps(scenario.seed, i, period_us)
                    .map(GapState::new)
            })
            .collect();
        let accel_sensor = Sensor::new(
            SensorError {
                noise_std: s.accel_noise_mps2,
                bias: s.accel_bias_mps2,
                gain: s.accel_scale,
            },
            scenario.seed,
            ACCEL_STREAM,
        );
        let messages = match car {
            None => build_messages(builtin_database()?, &positions, s.send_accel)?,
            Some(car) => car_messages(car, scenario, &wheels)?,
        };
        Ok(Self {
            plant,
            abs: BangBangAbs {
                target_slip: scenario.controller.target_slip,
                max_torque_nm: scenario.controller.max_torque_nm,
            },
            commands_nm: vec![0.0; wheels.len()],
            drive_nm: vec![0.0; wheels.len()],
            brake_on: false,
            gaps,
            wheels,
            accel_sensor,
            accel_freeze: Freeze::new(s.accel_stuck_after_s),
            messages,
            road_changes: scenario
                .road_changes
                .iter()
                .map(|c| (c.clone(), false))
                .collect(),
            epoch_us,
            step_s: scenario.plant_step_s(),
            steps_per_cycle: scenario.steps_per_sample(),
            period_us: scenario.sample_period_us(),
            steps: 0,
            cycle: 0,
            stop_crossed_us: None,
            end: None,
            scenario: scenario.clone(),
        })
    }

    /// The scenario being run.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The plant (true state).
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * self.step_s
    }

    /// Time between cycles, µs.
    pub fn period_us(&self) -> u64 {
        self.period_us
    }

    /// Why the run ended, once it has.
    pub fn end_reason(&self) -> Option<EndReason> {
        self.end
    }

    /// The wheels present, in FL, FR, RL, RR order.
    pub fn wheel_positions(&self) -> Vec<WheelPos> {
        self.wheels.iter().map(|w| w.pos).collect()
    }

    /// Advances one sensor cycle. `Ok(None)` once the run has ended.
    pub fn next_cycle(&mut self) -> Result<Option<Cycle>, SimError> {
        if self.end.is_some() {
            return Ok(None);
        }
        for _ in 0..self.steps_per_cycle {
            self.step_plant();
        }
        self.cycle += 1;
        let t_us = self.cycle * self.period_us;
        let timestamp = Timestamp::from_micros(self.epoch_us.saturating_add(t_us));

        let mut speeds = [None; 4];
        let mut pressures = [None; 4];
        for w in &mut self.wheels {
            let i = w.pos.index();
            if let (Some(speed), Some(pressure)) = (speeds.get_mut(i), pressures.get_mut(i)) {
                let sample = w.speed_sensor.sample();
                *speed = Some(w.speed_freeze.apply(t_us, sample));
                *pressure = Some(w.pressure_sensor.sample());
            }
        }
        let accel = self.accel_freeze.apply(t_us, self.accel_sensor.sample());

        let mut frames = Vec::with_capacity(self.messages.len());
        for tx in &mut self.messages {
            encode_message(
                tx,
                &self.scenario,
                &mut self.gaps,
                t_us,
                self.period_us,
                &speeds,
                &pressures,
                accel,
                self.brake_on,
                &mut frames,
            )?;
        }

        let truth = self.truth(timestamp);
        // A drive phase starts slow on purpose: the stop only counts once it is over.
        let stop_armed = self
            .scenario
            .drive
            .is_none_or(|d| self.time_s() >= d.until_s - 1e-9);
        if stop_armed
            && self.stop_crossed_us.is_none()
            && self.plant.speed_mps < self.scenario.stop_speed_mps
        {
            self.stop_crossed_us = Some(t_us);
        }
        if let Some(t0) = self.stop_crossed_us {
            if t_us >= t0.saturating_add(seconds_to_us(self.scenario.tail_s)) {
                self.end = Some(EndReason::Stopped);
            }
        }
        if self.end.is_none() && t_us >= seconds_to_us(self.scenario.max_duration_s) {
            self.end = Some(EndReason::TimeLimit);
        }
        Ok(Some(Cycle {
            index: self.cycle,
            timestamp,
            frames,
            truth,
        }))
    }

    fn step_plant(&mut self) {
        let t_s = self.time_s();
        for (change, applied) in &mut self.road_changes {
            if *applied {
                continue;
            }
            let due = match change.trigger() {
                ChangeTrigger::Time(at) => t_s >= at,
                ChangeTrigger::Distance(at) => self.plant.distance_m >= at,
            };
            if due {
                *applied = true;
                for (w, plant_wheel) in self.wheels.iter().zip(self.plant.wheels.iter_mut()) {
                    if change.applies_to(w.pos) {
                        plant_wheel.tyre = change.road.tyre;
                    }
                }
            }
        }
        let c = &self.scenario.controller;
        // Validated not to overlap; the brake stays off while driving in any case.
        let driving = self.scenario.drive.filter(|d| d.active_at(t_s));
        let braking = t_s >= c.brake_start_s && driving.is_none();
        self.brake_on = braking && c.kind != ControllerKind::None;
        for (drive, w) in self.drive_nm.iter_mut().zip(&self.wheels) {
            *drive = match driving {
                Some(d) if w.driven => d.torque_nm,
                _ => 0.0,
            };
        }
        for (i, command) in self.commands_nm.iter_mut().enumerate() {
            *command = match (c.kind, braking) {
                (_, false) | (ControllerKind::None, _) => 0.0,
                (ControllerKind::Abs, true) => self.abs.command(self.plant.slip(i)),
                (ControllerKind::Ramp, true) => {
                    (c.ramp_rate_nm_per_s * (t_s - c.brake_start_s)).min(c.ramp_max_torque_nm)
                }
            };
        }
        self.plant
            .step_driven(self.step_s, &self.commands_nm, &self.drive_nm);
        self.steps += 1;
        for (w, pw) in self.wheels.iter_mut().zip(&self.plant.wheels) {
            w.speed_sensor.accumulate(pw.wheel_speed_radps);
            w.pressure_sensor
                .accumulate(pw.brake_torque_nm / w.brake_gain_nm_per_bar);
        }
        self.accel_sensor
            .accumulate(self.plant.accelerometer_mps2());
    }

    fn truth(&self, timestamp: Timestamp) -> TruthRow {
        let wheels = self
            .wheels
            .iter()
            .zip(&self.plant.wheels)
            .enumerate()
            .map(|(i, (w, pw))| WheelTruth {
                wheel: w.pos,
                wheel_speed_radps: pw.wheel_speed_radps,
                slip: self.plant.slip(i),
                brake_torque_nm: pw.brake_torque_nm,
                brake_pressure_bar: pw.brake_torque_nm / w.brake_gain_nm_per_bar,
                mu: pw.tyre.mu(self.plant.slip(i), self.plant.speed_mps),
            })
            .collect();
        TruthRow {
            timestamp,
            time_s: self.time_s(),
            vehicle_speed_mps: self.plant.speed_mps,
            accel_mps2: self.plant.accel_mps2(),
            distance_m: self.plant.distance_m,
            wheels,
        }
    }
}

/// The built-in `vehicle.dbc`, parsed once per process (parsing takes milliseconds, a
/// simulated second takes less).
fn builtin_database() -> Result<&'static Database, SimError> {
    static DATABASE: OnceLock<Database> = OnceLock::new();
    if let Some(db) = DATABASE.get() {
        return Ok(db);
    }
    let db = Database::builtin()?;
    Ok(DATABASE.get_or_init(|| db))
}

fn build_messages(
    db: &Database,
    positions: &[WheelPos],
    send_accel: bool,
) -> Result<Vec<TxMessage>, SimError> {
    let mut out = Vec::new();
    for name in MessageName::ALL {
        let speed = |w| Slot::WheelSpeed(w, 1.0);
        let pressure = |w| Slot::Pressure(vec![(w, 1.0)]);
        let carried: Vec<Slot> = match name {
            MessageName::WheelSpeedsFront => vec![speed(WheelPos::FL), speed(WheelPos::FR)],
            MessageName::WheelSpeedsRear => vec![speed(WheelPos::RL), speed(WheelPos::RR)],
            MessageName::BrakePressuresFront => {
                vec![pressure(WheelPos::FL), pressure(WheelPos::FR)]
            }
            MessageName::BrakePressuresRear => {
                vec![pressure(WheelPos::RL), pressure(WheelPos::RR)]
            }
            MessageName::VehicleAccel => vec![Slot::Accel {
                scale: 1.0,
                offset_mps2: 0.0,
                mps2_per_unit: 1.0,
            }],
        };
        // A message is sent if it carries at least one wheel that exists (or is the enabled
        // accelerometer); its other wheel's signal then reads SNA.
        let enabled = carried.iter().any(|slot| match slot {
            Slot::WheelSpeed(w, _) => positions.contains(w),
            Slot::Pressure(ws) => ws.iter().any(|(w, _)| positions.contains(w)),
            Slot::Accel { .. } => send_accel,
            Slot::BrakeSwitch => true,
        });
        if !enabled {
            continue;
        }
        let message = db
            .message_by_name(name.name())
            .ok_or(SimError::MissingMessage(name.name()))?
            .clone();
        let Some(e2e) = message.e2e().copied() else {
            return Err(SimError::NotProtected(name.name()));
        };
        let mut slots = Vec::with_capacity(carried.len());
        for slot in carried {
            let signal = match &slot {
                Slot::WheelSpeed(w, _) => format!("WheelSpeed_{w}"),
                Slot::Pressure(ws) => {
                    format!("BrakePressure_{}", ws.first().map_or(WheelPos::FL, |w| w.0))
                }
                Slot::Accel { .. } => "LongAccel".to_owned(),
                Slot::BrakeSwitch => continue,
            };
            let index = message
                .signal_index(&signal)
                .ok_or(SimError::MissingSignal {
                    message: name.name(),
                    signal,
                })?;
            slots.push((index, slot));
        }
        out.push(TxMessage {
            target: Target::Builtin(name),
            message,
            e2e: Some(e2e),
            slots,
            counter: 0,
            // Every cycle, as before (vehicle.dbc's periods are the sensor period).
            period_us: None,
            next_due_us: 0,
        });
    }
    Ok(out)
}

/// The messages of a `--vehicle-config`, with the scenario's wheels and gains.
fn car_messages(
    car: &VehicleConfig,
    scenario: &Scenario,
    wheels: &[WheelSim],
) -> Result<Vec<TxMessage>, SimError> {
    let fail = |reason: String| SimError::VehicleConfig {
        path: car.path.display().to_string(),
        reason,
    };
    if let Some(f) = scenario.faults.iter().find(|f| f.message.is_some()) {
        return Err(fail(format!(
            "scenario {}: a {:?} fault targets message {}, a vehicle.dbc message; with a \
             vehicle config, faults target a `wheel` or every message",
            scenario.name,
            f.kind,
            f.message.map_or("?", MessageName::name)
        )));
    }
    let gain_of = |w: WheelPos| {
        wheels
            .iter()
            .find(|s| s.pos == w)
            .map(|s| s.brake_gain_nm_per_bar)
    };
    let missing = |w: WheelPos| {
        fail(format!(
            "it maps wheel {w}, which scenario {} does not have (see `sim-bus list`: \
             four-wheel, split-mu, dropout have all four)",
            scenario.name
        ))
    };
    let mut out = Vec::with_capacity(car.messages.len());
    for m in &car.messages {
        let mut slots = Vec::with_capacity(m.slots.len());
        for (index, slot) in &m.slots {
            let slot = match slot {
                CarSlot::WheelSpeed { wheel, per_radps } => {
                    gain_of(*wheel).ok_or_else(|| missing(*wheel))?;
                    Slot::WheelSpeed(*wheel, *per_radps)
                }
                CarSlot::Pressure { wheels } => Slot::Pressure(
                    wheels
                        .iter()
                        .map(|(w, nm_per_unit)| {
                            // bar at the scenario's gain -> N·m -> the config's unit.
                            gain_of(*w)
                                .map(|k| (*w, k / nm_per_unit))
                                .ok_or_else(|| missing(*w))
                        })
                        .collect::<Result<_, _>>()?,
                ),
                CarSlot::Accel {
                    scale,
                    offset_mps2,
                    mps2_per_unit,
                } => {
                    if !scenario.sensors.send_accel {
                        continue;
                    }
                    Slot::Accel {
                        scale: *scale,
                        offset_mps2: *offset_mps2,
                        mps2_per_unit: *mps2_per_unit,
                    }
                }
                CarSlot::BrakeSwitch => Slot::BrakeSwitch,
            };
            slots.push((*index, slot));
        }
        if slots.is_empty() {
            continue;
        }
        out.push(TxMessage {
            target: Target::Car {
                speed: m.speed_wheels().collect(),
                pressure: m.pressure_wheels().collect(),
            },
            message: m.message.clone(),
            e2e: m.e2e,
            slots,
            counter: 0,
            period_us: m.period_us,
            next_due_us: 0,
        });
    }
    Ok(out)
}

#[allow(clippy::too_many_arguments)]
fn encode_message(
    tx: &mut TxMessage,
    scenario: &Scenario,
    gaps: &mut [Option<GapState>],
    t_us: u64,
    period_us: u64,
    speeds: &[Option<f64>; 4],
    pressures: &[Option<f64>; 4],
    accel: f64,
    brake_on: bool,
    frames: &mut Vec<Frame>,
) -> Result<(), SimError> {
    let mut active = Vec::new();
    for (f, gaps) in scenario.faults.iter().zip(gaps.iter_mut()) {
        // Asked every cycle, so that a gap process sees every time in order.
        let on = match (f.kind, gaps) {
            (FaultKind::RandomGaps, Some(gaps)) => gaps.in_gap(t_us),
            _ => f.active_at(t_us, period_us),
        };
        if on && tx.target.takes(f) {
            active.push(f);
        }
    }
    // A message with its own period goes out on the first cycle at or after each due time
    // (so at most once a cycle).
    if let Some(period) = tx.period_us.filter(|p| *p > 0) {
        if t_us < tx.next_due_us {
            return Ok(());
        }
        while tx.next_due_us <= t_us {
            tx.next_due_us += period;
        }
    }
    let sna_wheels: Vec<WheelPos> = active
        .iter()
        .filter(|f| f.kind == FaultKind::Sna)
        .filter_map(|f| f.wheel)
        .collect();

    let mut data = [0u8; 8];
    let data = data.get_mut(..tx.message.size().min(8)).unwrap_or_default();
    for (index, slot) in &tx.slots {
        let Some(signal) = tx.message.signals().get(*index) else {
            continue;
        };
        let value = match slot {
            _ if slot_is_sna(slot, &sna_wheels) => None,
            Slot::WheelSpeed(w, k) => speeds.get(w.index()).copied().flatten().map(|v| v * k),
            Slot::Pressure(ws) => {
                let present: Vec<f64> = ws
                    .iter()
                    .filter_map(|(w, k)| Some(pressures.get(w.index()).copied().flatten()? * k))
                    .collect();
                (!present.is_empty()).then(|| present.iter().sum::<f64>() / present.len() as f64)
            }
            Slot::Accel {
                scale,
                offset_mps2,
                mps2_per_unit,
            } => Some((accel * scale + offset_mps2) / mps2_per_unit),
            Slot::BrakeSwitch => Some(if brake_on { 1.0 } else { 0.0 }),
        };
        let value = value.filter(|v| v.is_finite());
        let result = match value {
            Some(v) => {
                // A sensor saturates at its range: clamp instead of failing the frame.
                let (lo, hi) = signal.encodable_range();
                signal.encode(v.clamp(lo, hi), data)
            }
            None => signal.encode_not_available(data),
        };
        result.map_err(|error| SimError::Encode {
            signal: signal.name().to_owned(),
            error,
        })?;
    }

    // A car's message may carry no protection: counter faults and bad checksums then have
    // nothing to act on.
    if let Some(e2e) = &tx.e2e {
        for f in active.iter().filter(|f| f.kind == FaultKind::CounterJump) {
            for _ in 0..f.jump {
                tx.counter = e2e.next_counter(tx.counter);
            }
        }
        e2e.protect(tx.message.id(), data, tx.counter)?;
        tx.counter = e2e.next_counter(tx.counter);
        if active.iter().any(|f| f.kind == FaultKind::BadChecksum) {
            let layout = e2e.checksum_field();
            let good = layout.extract(data).unwrap_or(0);
            // Any non-zero xor (within the field) makes it wrong.
            layout.insert((good ^ 0xA5) & layout.mask(), data);
        }
    }
    // Lost frames: the sender's counter has already moved on.
    if active
        .iter()
        .any(|f| matches!(f.kind, FaultKind::Dropout | FaultKind::RandomGaps))
    {
        return Ok(());
    }
    let frame = if tx.message.is_extended() {
        Frame::extended(tx.message.arbitration_id(), data)?
    } else {
        let id = u16::try_from(tx.message.arbitration_id()).map_err(|_| {
            SimError::Frame(canbus::FrameError::IdOutOfRange {
                id: tx.message.arbitration_id(),
                extended: false,
            })
        })?;
        Frame::standard(id, data)?
    };
    let copies = active
        .iter()
        .filter(|f| f.kind == FaultKind::Burst)
        .map(|f| f.copies)
        .max()
        .unwrap_or(1);
    for _ in 0..copies {
        frames.push(frame);
    }
    Ok(())
}

/// A speed or pressure slot of a wheel an `"sna"` fault blanks (a shared pressure, if any of
/// its wheels is).
fn slot_is_sna(slot: &Slot, sna_wheels: &[WheelPos]) -> bool {
    match slot {
        Slot::WheelSpeed(w, _) => sna_wheels.contains(w),
        Slot::Pressure(ws) => ws.iter().any(|(w, _)| sna_wheels.contains(w)),
        Slot::Accel { .. } | Slot::BrakeSwitch => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{BUILTIN, ControllerKind, Fault, FaultKind, SensorSpec};
    use dbc::{CounterStatus, DecodeError, E2eError};
    use observer::{Surface, TyreModel};

    pub(super) fn builtin(name: &str) -> Scenario {
        Scenario::builtin(name).unwrap().unwrap()
    }

    pub(super) fn run_all(scenario: &Scenario) -> (Vec<Cycle>, Simulation) {
        let mut sim = Simulation::new(scenario).unwrap();
        let mut cycles = Vec::new();
        while let Some(c) = sim.next_cycle().unwrap() {
            cycles.push(c);
        }
        (cycles, sim)
    }

    fn db() -> Database {
        Database::builtin().unwrap()
    }

    /// Decodes `signal` from every frame of `id` in the run: (cycle time, value or error).
    fn decode(
        db: &Database,
        cycles: &[Cycle],
        id: u32,
        signal: &str,
    ) -> Vec<(f64, Result<f64, DecodeError>)> {
        let message = db.message(id).unwrap();
        let signal = message.signal(signal).unwrap();
        cycles
            .iter()
            .flat_map(|c| {
                c.frames
                    .iter()
                    .filter(|f| f.id() == id)
                    .map(|f| (c.truth.time_s, signal.decode(f.data())))
            })
            .collect()
    }

    /// The scenario's brake onset, s: the built-ins cruise unbraked before it.
    fn onset_s(s: &Scenario) -> f64 {
        s.controller.brake_start_s
    }

    /// The scenario's only fault of `kind`.
    fn the_fault(s: &Scenario, kind: FaultKind) -> Fault {
        let mut of_kind = s.faults.iter().filter(|f| f.kind == kind);
        let fault = of_kind
            .next()
            .unwrap_or_else(|| panic!("{}: no {kind:?}", s.name));
        assert!(of_kind.next().is_none(), "{}: several {kind:?}", s.name);
        *fault
    }

    fn stats(xs: &[f64]) -> (f64, f64) {
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        (mean, var.sqrt())
    }

    #[test]
    fn without_braking_the_speed_stays_constant() {
        let mut s = builtin("four-wheel");
        s.controller.kind = ControllerKind::None;
        s.max_duration_s = 3.0;
        let (cycles, sim) = run_all(&s);
        assert_eq!(sim.end_reason(), Some(EndReason::TimeLimit));
        assert_eq!(cycles.len(), 300);
        for c in &cycles {
            assert!((c.truth.vehicle_speed_mps - 30.0).abs() < 1e-9);
            for w in &c.truth.wheels {
                assert!((w.wheel_speed_radps - 120.0).abs() < 1e-9);
                assert_eq!(w.slip, 0.0);
                assert_eq!(w.brake_torque_nm, 0.0);
            }
        }
        assert!((sim.plant().distance_m - 90.0).abs() < 1e-6);
        // Measured wheel speeds are the true 120 rad/s plus 0.1 rad/s noise.
        let speeds: Vec<f64> = decode(&db(), &cycles, 0x1A1, "WheelSpeed_RR")
            .into_iter()
            .map(|(_, v)| v.unwrap())
            .collect();
        let (mean, std) = stats(&speeds);
        assert!(
            (mean - 120.0).abs() < 0.03 && (std - 0.1).abs() < 0.02,
            "{mean} {std}"
        );
    }

    #[test]
    fn the_cruise_before_brake_onset_is_unbraked_at_constant_speed() {
        let mut cruising = 0;
        for (name, _) in BUILTIN {
            let mut s = builtin(name);
            let onset = onset_s(&s);
            if onset == 0.0 {
                continue;
            }
            cruising += 1;
            // Look at every plant step: a 1 kHz "sensor" makes every step a cycle.
            s.sensors.rate_hz = 1000.0;
            let mut sim = Simulation::new(&s).unwrap();
            let (v0, r) = (s.initial_speed_mps, s.vehicle.wheel_radius_m);
            let mut rows = 0;
            let braked = loop {
                let c = sim.next_cycle().unwrap().unwrap();
                let t = &c.truth;
                if t.time_s > onset + 1e-9 {
                    break c;
                }
                rows += 1;
                assert!(
                    (t.vehicle_speed_mps - v0).abs() < 1e-9,
                    "{name} at {}",
                    t.time_s
                );
                assert_eq!(t.accel_mps2, 0.0, "{name} at {}", t.time_s);
                assert!((t.distance_m - v0 * t.time_s).abs() < 1e-6, "{name}");
                for w in &t.wheels {
                    let at = format!("{name} {} at {}", w.wheel, t.time_s);
                    assert_eq!(w.brake_torque_nm, 0.0, "{at}");
                    assert_eq!(w.brake_pressure_bar, 0.0, "{at}");
                    assert_eq!(w.slip, 0.0, "{at}");
                    assert!((w.wheel_speed_radps * r - v0).abs() < 1e-9, "{at}");
                }
            };
            // Every step up to and including the one ending at brake onset.
            assert_eq!(rows as f64, (onset * 1000.0).round(), "{name}");
            // And the brake is applied right after: the ABS command goes through the actuator
            // in the first braked step; the ramp's command starts at 0 N·m, so one step later.
            let mut torque_nm = braked.truth.wheels[0].brake_torque_nm;
            if s.controller.kind == ControllerKind::Ramp {
                assert_eq!(torque_nm, 0.0, "{name}");
                torque_nm = sim.next_cycle().unwrap().unwrap().truth.wheels[0].brake_torque_nm;
            }
            assert!(torque_nm > 0.0, "{name}: no brake after onset");
        }
        // Every built-in but late-join (which is about a receiver joining mid-stop) cruises.
        assert_eq!(cruising, BUILTIN.len() - 1);
    }

    #[test]
    fn a_locked_wheel_decelerates_the_body_at_mu_of_one() {
        for surface in [Surface::DryAsphalt, Surface::WetCobblestone, Surface::Snow] {
            let mut s = builtin("dry-asphalt");
            s.wheels[0].road = crate::scenario::Road::preset(surface);
            s.controller.kind = ControllerKind::Ramp;
            s.controller.ramp_rate_nm_per_s = 1e6;
            s.controller.ramp_max_torque_nm = 5000.0;
            let (cycles, _) = run_all(&s);
            let g = s.vehicle.gravity_mps2;
            let tyre: observer::Tyre = surface.into();
            let mut checked = 0;
            for pair in cycles.windows(2) {
                let (a, b) = (&pair[0].truth, &pair[1].truth);
                if a.wheels[0].wheel_speed_radps > 0.0 {
                    continue;
                }
                // Locked over the whole cycle: dv/dt = −g μ(1, v).
                let v_mid = 0.5 * (a.vehicle_speed_mps + b.vehicle_speed_mps);
                let measured = (b.vehicle_speed_mps - a.vehicle_speed_mps) / (b.time_s - a.time_s);
                let expected = -g * tyre.mu(1.0, v_mid);
                assert!(
                    (measured - expected).abs() < 1e-3,
                    "{surface}: {measured} vs {expected}"
                );
                assert_eq!(b.wheels[0].slip, 1.0);
                assert!((b.accel_mps2 + g * b.wheels[0].mu).abs() < 1e-9);
                checked += 1;
            }
            assert!(
                checked > 50,
                "{surface}: wheel locked for only {checked} cycles"
            );
        }
    }

    #[test]
    fn abs_holds_the_slip_band_on_the_paper_scenarios() {
        for name in ["dry-asphalt", "wet-cobblestone"] {
            let mut s = builtin(name);
            // Look at every plant step: a 1 kHz "sensor" makes every step a cycle.
            s.sensors.rate_hz = 1000.0;
            let (cycles, sim) = run_all(&s);
            assert_eq!(sim.end_reason(), Some(EndReason::Stopped));
            // From 0.5 s after brake onset until the stop.
            let from_s = onset_s(&s) + 0.5;
            let (mut lo, mut hi) = (f64::MAX, f64::MIN);
            for c in cycles.iter().filter(|c| c.truth.time_s >= from_s - 1e-9) {
                lo = lo.min(c.truth.wheels[0].slip);
                hi = hi.max(c.truth.wheels[0].slip);
            }
            assert!(lo > 0.18 && hi < 0.22, "{name}: slip band {lo}..{hi}");
        }
    }

    #[test]
    fn every_builtin_scenario_runs_to_its_stop() {
        for (name, _) in BUILTIN {
            let s = builtin(name);
            let (cycles, sim) = run_all(&s);
            assert_eq!(sim.end_reason(), Some(EndReason::Stopped), "{name}");
            let last = cycles.last().unwrap();
            assert!(last.truth.vehicle_speed_mps < s.stop_speed_mps, "{name}");
            // No stop takes longer than braking at a mean friction of 0.03 from brake onset.
            let bound_s = onset_s(&s) + s.initial_speed_mps / (0.03 * s.vehicle.gravity_mps2);
            assert!(last.truth.time_s < bound_s.min(s.max_duration_s), "{name}");
            for c in &cycles {
                assert!(c.truth.vehicle_speed_mps.is_finite(), "{name}");
                for w in &c.truth.wheels {
                    assert!(w.slip.is_finite() && w.mu.is_finite(), "{name}");
                }
            }
        }
    }

    #[test]
    fn same_seed_same_frames_other_seed_other_noise() {
        let s = builtin("split-mu");
        let (a, _) = run_all(&s);
        let (b, _) = run_all(&s);
        assert_eq!(a, b);
        let mut other = s.clone();
        other.seed += 1;
        let (c, _) = run_all(&other);
        assert_eq!(a.len(), c.len(), "noise does not touch the plant");
        assert!(a.iter().zip(&c).all(|(x, y)| x.truth == y.truth));
        assert!(a.iter().zip(&c).any(|(x, y)| x.frames != y.frames));
    }

    #[test]
    fn timestamps_start_at_the_epoch_and_step_by_the_period() {
        let (cycles, _) = run_all(&builtin("dry-asphalt"));
        for (k, c) in cycles.iter().enumerate() {
            let expected = DEFAULT_EPOCH_US + 10_000 * (k as u64 + 1);
            assert_eq!(c.timestamp.as_micros(), expected);
            assert_eq!(c.truth.timestamp, c.timestamp);
            assert!((c.truth.time_s - 0.01 * (k as f64 + 1.0)).abs() < 1e-9);
        }
    }

    #[test]
    fn frames_carry_valid_e2e_and_continuous_counters() {
        let db = db();
        let (cycles, _) = run_all(&builtin("four-wheel"));
        for id in [0x1A0, 0x1A1, 0x1B0, 0x1B1, 0x1C0] {
            let message = db.message(id).unwrap();
            let mut tracker = message.e2e().unwrap().counter_tracker();
            let mut n = 0;
            for f in cycles
                .iter()
                .flat_map(|c| &c.frames)
                .filter(|f| f.id() == id)
            {
                let counter = message.check(f.data()).unwrap();
                let status = tracker.observe(counter);
                assert!(matches!(status, CounterStatus::Ok | CounterStatus::Resync));
                assert_eq!(f.len(), 8);
                n += 1;
            }
            assert_eq!(n, cycles.len(), "{id:#x} once per cycle");
        }
    }

    #[test]
    fn a_missing_wheel_is_sna_and_its_messages_are_not_sent() {
        let db = db();
        let (cycles, _) = run_all(&builtin("dry-asphalt"));
        assert!(cycles.iter().all(|c| c.frames.len() == 3));
        assert!(
            decode(&db, &cycles, 0x1A0, "WheelSpeed_FR")
                .iter()
                .all(|(_, v)| *v == Err(DecodeError::NotAvailable))
        );
        assert!(
            decode(&db, &cycles, 0x1B0, "BrakePressure_FR")
                .iter()
                .all(|(_, v)| *v == Err(DecodeError::NotAvailable))
        );
        assert!(decode(&db, &cycles, 0x1A1, "WheelSpeed_RL").is_empty());
    }

    /// Decoded signal values of a run, per cycle: (ω_FL, p_FL, a).
    fn decoded_fl(db: &Database, cycles: &[Cycle]) -> Vec<(f64, f64, f64)> {
        let w = decode(db, cycles, 0x1A0, "WheelSpeed_FL");
        let p = decode(db, cycles, 0x1B0, "BrakePressure_FL");
        let a = decode(db, cycles, 0x1C0, "LongAccel");
        w.into_iter()
            .zip(p)
            .zip(a)
            .map(|(((_, w), (_, p)), (_, a))| (w.unwrap(), p.unwrap(), a.unwrap()))
            .collect()
    }

    #[test]
    fn exact_sensors_decode_to_the_truth_within_quantisation_and_window_lag() {
        let db = db();
        let mut s = builtin("ramp");
        s.sensors = s.sensors.exact();
        let (cycles, _) = run_all(&s);
        let decoded = decoded_fl(&db, &cycles);
        for (k, pair) in cycles.windows(2).enumerate() {
            let (prev, now) = (&pair[0].truth, &pair[1].truth);
            let (w, p, a) = decoded[k + 1];
            // The window mean of a smooth signal trails its end value by about half the
            // change over the window; the DBC factor adds half a step.
            let near = |measured: f64, truth: f64, before: f64, step: f64| {
                (measured - truth).abs() <= 0.6 * (truth - before).abs() + 0.5 * step + 1e-9
            };
            let (wt, wb) = (
                now.wheels[0].wheel_speed_radps,
                prev.wheels[0].wheel_speed_radps,
            );
            assert!(near(w, wt, wb, 0.01), "ω {w} vs {wt} at {}", now.time_s);
            let (pt, pb) = (
                now.wheels[0].brake_pressure_bar,
                prev.wheels[0].brake_pressure_bar,
            );
            assert!(near(p, pt, pb, 0.01), "p {p} vs {pt} at {}", now.time_s);
            assert!(
                near(a, now.accel_mps2, prev.accel_mps2, 0.001),
                "a {a} vs {}",
                now.accel_mps2
            );
        }
    }

    #[test]
    fn noisy_frames_differ_from_exact_ones_by_the_documented_noise_and_bias() {
        let db = db();
        let noisy = builtin("dry-asphalt");
        let mut exact = noisy.clone();
        exact.sensors = exact.sensors.exact();
        let (noisy_cycles, _) = run_all(&noisy);
        let (exact_cycles, _) = run_all(&exact);
        let n = decoded_fl(&db, &noisy_cycles);
        let e = decoded_fl(&db, &exact_cycles);
        assert_eq!(noisy_cycles.len(), exact_cycles.len());
        // While braking: in the cruise before brake onset the true pressure is 0, and a
        // reading below zero is sent as 0, which biases the pressure mean (checked below).
        let onset = onset_s(&noisy);
        let braking: Vec<bool> = noisy_cycles
            .iter()
            .map(|c| c.truth.time_s > onset + 1e-9)
            .collect();
        let diff = |f: fn(&(f64, f64, f64)) -> f64, phase: bool| -> Vec<f64> {
            n.iter()
                .zip(&e)
                .zip(&braking)
                .filter(|(_, b)| **b == phase)
                .map(|((a, b), _)| f(a) - f(b))
                .collect()
        };
        let (w_mean, w_std) = stats(&diff(|x| x.0, true));
        let (p_mean, p_std) = stats(&diff(|x| x.1, true));
        let (a_mean, a_std) = stats(&diff(|x| x.2, true));
        let sensors = SensorSpec::default();
        let braked = braking.iter().filter(|b| **b).count();
        assert!(braked > 300, "{braked} braked samples");
        // 318 braked samples: the mean is good to ~0.06 σ, the std to ~0.04 σ (1 σ each).
        assert!(w_mean.abs() < 0.03 && (w_std - sensors.wheel_speed_noise_radps).abs() < 0.02);
        assert!(
            (p_mean - sensors.pressure_bias_bar).abs() < 0.12,
            "{p_mean}"
        );
        assert!((p_std - sensors.pressure_noise_bar).abs() < 0.08, "{p_std}");
        assert!((a_mean - sensors.accel_bias_mps2).abs() < 0.03, "{a_mean}");
        assert!((a_std - sensors.accel_noise_mps2).abs() < 0.02, "{a_std}");

        // The cruise: wheel speed and acceleration carry the same noise and bias (500
        // samples). The pressure reads max(0, bias + noise): for N(0.25, 0.5) bar that has
        // mean μ Φ(μ/σ) + σ φ(μ/σ) = 0.349 bar.
        let cruise = braking.iter().filter(|b| !**b).count();
        assert_eq!(cruise as f64, (onset * 100.0).round(), "cruise samples");
        let (w_mean, w_std) = stats(&diff(|x| x.0, false));
        let (a_mean, a_std) = stats(&diff(|x| x.2, false));
        assert!(w_mean.abs() < 0.03 && (w_std - sensors.wheel_speed_noise_radps).abs() < 0.02);
        assert!((a_mean - sensors.accel_bias_mps2).abs() < 0.03, "{a_mean}");
        assert!((a_std - sensors.accel_noise_mps2).abs() < 0.02, "{a_std}");
        let cruise_p: Vec<f64> = n
            .iter()
            .zip(&braking)
            .filter(|(_, b)| !**b)
            .map(|(x, _)| x.1)
            .collect();
        assert!(cruise_p.iter().all(|p| *p >= 0.0));
        let (p_mean, _) = stats(&cruise_p);
        assert!(
            (p_mean - 0.349).abs() < 0.06,
            "cruise pressure mean {p_mean}"
        );
    }

    #[test]
    fn pressure_gain_error_scales_the_reading() {
        let db = db();
        let mut s = builtin("gain-error");
        s.sensors = SensorSpec {
            pressure_gain: 1.05,
            ..s.sensors.exact()
        };
        let mut reference = s.clone();
        reference.sensors.pressure_gain = 1.0;
        let (a, _) = run_all(&s);
        let (b, _) = run_all(&reference);
        for (x, y) in decoded_fl(&db, &a).iter().zip(decoded_fl(&db, &b)) {
            assert!((x.1 - 1.05 * y.1).abs() < 0.02, "{} vs {}", x.1, y.1);
        }
    }

    #[test]
    fn dropout_silences_the_wheels_message_and_its_counter_skips() {
        let db = db();
        let s = builtin("dropout");
        let fault = the_fault(&s, FaultKind::Dropout);
        assert_eq!(fault.wheel, Some(WheelPos::RL));
        assert!(fault.repeat_every_s.is_none());
        let (from_s, to_s) = (fault.start_s, fault.start_s + fault.duration_s);
        // The window lies inside the stop, so the estimators meet it while braking.
        assert!(
            from_s > onset_s(&s) && to_s - from_s >= 0.1,
            "{from_s}..{to_s}"
        );
        let (cycles, _) = run_all(&s);
        assert!(cycles.last().unwrap().truth.time_s > to_s + 0.1);
        let message = db.message(0x1A1).unwrap();
        let mut tracker = message.e2e().unwrap().counter_tracker();
        let mut skips = Vec::new();
        for c in &cycles {
            let rear: Vec<_> = c.frames.iter().filter(|f| f.id() == 0x1A1).collect();
            let dropped = (from_s..to_s).contains(&(c.truth.time_s + 1e-9));
            assert_eq!(rear.len(), usize::from(!dropped), "at {}", c.truth.time_s);
            // The other messages keep coming.
            assert!(c.frames.iter().any(|f| f.id() == 0x1A0));
            assert!(c.frames.iter().any(|f| f.id() == 0x1B1));
            for f in rear {
                if let CounterStatus::Skipped { .. } =
                    tracker.observe(message.check(f.data()).unwrap())
                {
                    skips.push(c.truth.time_s);
                }
            }
        }
        assert_eq!(skips.len(), 1);
        assert!((skips[0] - to_s).abs() < 1e-9, "{skips:?}");
    }

    #[test]
    fn bus_faults_corrupt_jump_duplicate_and_blank_as_configured() {
        let db = db();
        let s = builtin("bus-faults");
        let (cycles, _) = run_all(&s);
        let bad_fault = the_fault(&s, FaultKind::BadChecksum);
        let jump_fault = the_fault(&s, FaultKind::CounterJump);
        let burst_fault = the_fault(&s, FaultKind::Burst);
        let sna_fault = the_fault(&s, FaultKind::Sna);
        assert_eq!(jump_fault.jump, 3);
        assert_eq!(burst_fault.copies, 3);
        assert_eq!(sna_fault.wheel, Some(WheelPos::FR));
        // Every fault hits while braking.
        for f in &s.faults {
            assert!(f.start_s > onset_s(&s), "{f:?}");
        }
        let period_s = |f: &Fault| f.repeat_every_s.unwrap();
        let sna_mid_s = sna_fault.start_s + 0.5 * sna_fault.duration_s;
        let at = |c: &Cycle, t: f64| (c.truth.time_s - t).abs() < 1e-9;
        let (mut bad, mut jumps, mut dups, mut sna) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let bpf = db.message(0x1B0).unwrap();
        let mut bpf_tracker = bpf.e2e().unwrap().counter_tracker();
        for c in &cycles {
            for f in &c.frames {
                let m = db.message(f.id()).unwrap();
                match m.check(f.data()) {
                    Err(E2eError::BadChecksum { .. }) => bad.push(c.truth.time_s),
                    Ok(counter) if f.id() == 0x1B0 => {
                        if let CounterStatus::Skipped { expected, found } =
                            bpf_tracker.observe(counter)
                        {
                            assert_eq!((found + 16 - expected) % 16, jump_fault.jump);
                            jumps.push(c.truth.time_s);
                        }
                    }
                    Ok(_) => {}
                    Err(e) => panic!("{e}"),
                }
            }
            if c.frames.iter().filter(|f| f.id() == 0x1C0).count()
                == usize::from(burst_fault.copies)
            {
                dups.push(c.truth.time_s);
            }
            let fr = db.message(0x1A0).unwrap().signal("WheelSpeed_FR").unwrap();
            if let Some(f) = c.frames.iter().find(|f| f.id() == 0x1A0) {
                if fr.decode(f.data()) == Err(DecodeError::NotAvailable) {
                    sna.push(c.truth.time_s);
                }
            }
            if at(c, sna_mid_s) {
                let p = db
                    .message(0x1B0)
                    .unwrap()
                    .signal("BrakePressure_FR")
                    .unwrap();
                let f = c.frames.iter().find(|f| f.id() == 0x1B0).unwrap();
                assert_eq!(p.decode(f.data()), Err(DecodeError::NotAvailable));
            }
        }
        // Each periodic fault hits once per period, from its start until the stop.
        let stop_s = cycles.last().unwrap().truth.time_s;
        let every_period = |xs: &[f64], f: &Fault| {
            let expected = ((stop_s - f.start_s) / period_s(f) + 1e-9).floor() as usize + 1;
            xs.len() == expected
                && xs
                    .iter()
                    .enumerate()
                    .all(|(i, t)| (t - (f.start_s + i as f64 * period_s(f))).abs() < 1e-9)
        };
        assert!(every_period(&bad, &bad_fault), "{bad:?}");
        assert!(every_period(&jumps, &jump_fault), "{jumps:?}");
        assert!(every_period(&dups, &burst_fault), "{dups:?}");
        assert!(!jumps.is_empty() && !dups.is_empty());
        // The SNA spell covers its whole window, one cycle per 10 ms.
        let sna_cycles = (sna_fault.duration_s * 100.0).round() as usize;
        assert!(sna_cycles >= 2);
        assert_eq!(sna.len(), sna_cycles, "{sna:?}");
        assert!((sna[0] - sna_fault.start_s).abs() < 1e-9, "{sna:?}");
    }

    #[test]
    fn road_change_switches_the_friction_law_at_its_distance() {
        let s = builtin("road-change");
        let [change] = s.road_changes.as_slice() else {
            panic!("one road change: {:?}", s.road_changes);
        };
        let at_m = change.at_distance_m.unwrap();
        let (cycles, _) = run_all(&s);
        // The change comes 25 m into the stop: the cruise before brake onset covers v0 t.
        let cruise_m = s.initial_speed_mps * onset_s(&s);
        assert!(
            (at_m - cruise_m - 25.0).abs() < 1e-6,
            "{at_m} m vs {cruise_m} m"
        );
        let dry: observer::Tyre = Surface::DryAsphalt.into();
        let wet: observer::Tyre = Surface::WetAsphalt.into();
        let mut switched = false;
        for c in &cycles {
            let w = &c.truth.wheels[0];
            let law = if c.truth.distance_m < at_m { dry } else { wet };
            // The change is applied at the start of the step that begins past its distance,
            // so the row straddling it may still be on the old road.
            let expected = law.mu(w.slip, c.truth.vehicle_speed_mps);
            if (w.mu - expected).abs() > 1e-12 {
                assert!(
                    (at_m..at_m + 0.5).contains(&c.truth.distance_m),
                    "at {} m",
                    c.truth.distance_m
                );
            }
            switched |= c.truth.distance_m > at_m + 1.0;
        }
        assert!(switched);
    }

    #[test]
    fn road_change_by_time_on_selected_wheels() {
        let mut s = builtin("four-wheel");
        s.road_changes = vec![RoadChange {
            at_time_s: Some(1.0),
            at_distance_m: None,
            road: crate::scenario::Road::preset(Surface::Ice),
            wheels: Some(vec![WheelPos::FR, WheelPos::RR]),
        }];
        let mut sim = Simulation::new(&s).unwrap();
        while sim.time_s() < 1.0 - 1e-9 {
            sim.next_cycle().unwrap();
        }
        let ice: observer::Tyre = Surface::Ice.into();
        assert!(sim.plant().wheels.iter().all(|w| w.tyre != ice));
        sim.next_cycle().unwrap();
        let on_ice: Vec<bool> = sim.plant().wheels.iter().map(|w| w.tyre == ice).collect();
        assert_eq!(on_ice, [false, true, false, true]);
    }

    #[test]
    fn rk4_at_one_millisecond_has_converged() {
        // The open-loop ramp is smooth (no bang-bang switching), so the error shows the
        // integrator: compare the state 1.5 s after brake onset against a 16 kHz reference.
        let state = |rate_hz: f64| {
            let mut s = builtin("ramp");
            s.plant_rate_hz = rate_hz;
            s.sensors = s.sensors.exact();
            let at_s = onset_s(&s) + 1.5;
            let mut sim = Simulation::new(&s).unwrap();
            while sim.time_s() < at_s - 1e-9 {
                sim.next_cycle().unwrap();
            }
            let p = sim.plant();
            assert!(p.wheels[0].brake_torque_nm > 500.0, "the ramp is under way");
            (p.speed_mps, p.wheels[0].wheel_speed_radps)
        };
        let reference = state(16_000.0);
        let errors: Vec<f64> = [1000.0, 2000.0, 4000.0, 8000.0]
            .iter()
            .map(|r| {
                let (v, w) = state(*r);
                (v - reference.0).abs().max((w - reference.1).abs() * 0.25)
            })
            .collect();
        // The ramp command is held over each step (as an ECU would), which makes the
        // overall scheme first order in the step: halving it at least halves the error.
        for pair in errors.windows(2) {
            assert!(pair[1] < 0.6 * pair[0], "{errors:?}");
        }
        // Measured: 4 mm/s at 1 ms after 1.5 s of ramp, a tenth of the 0.05 m/s RMSE goal
        // the estimators are held to.
        assert!(errors[0] < 5e-3, "1 ms error {errors:?} m/s");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        #[test]
        fn any_valid_stop_is_finite_and_encodable(
            speed in 0.5f64..80.0,
            target in 0.02f64..0.95,
            torque in 10.0f64..20000.0,
            surface in 0usize..7,
            wheels in 1usize..=4,
            seed in proptest::prelude::any::<u64>(),
        ) {
            let mut s = builtin("four-wheel");
            s.initial_speed_mps = speed;
            s.stop_speed_mps = 0.1;
            // Two seconds of braking after the cruise.
            s.max_duration_s = s.controller.brake_start_s + 2.0;
            s.seed = seed;
            s.controller.target_slip = target;
            s.controller.max_torque_nm = torque;
            s.wheels.truncate(wheels);
            for w in &mut s.wheels {
                w.road = crate::scenario::Road::preset(Surface::ALL[surface]);
            }
            let db = db();
            let mut sim = Simulation::new(&s).unwrap();
            while let Some(c) = sim.next_cycle().unwrap() {
                proptest::prop_assert!(c.truth.vehicle_speed_mps.is_finite());
                for f in &c.frames {
                    let m = db.message(f.id()).unwrap();
                    proptest::prop_assert!(m.check(f.data()).is_ok());
                }
            }
        }
    }

    #[test]
    fn sna_fault_needs_no_wheel_speed_message_of_its_own() {
        // A fault on a message the scenario does not send is harmless.
        let mut s = builtin("dry-asphalt");
        s.faults.push(Fault {
            kind: FaultKind::Dropout,
            start_s: 0.0,
            duration_s: s.max_duration_s,
            repeat_every_s: None,
            wheel: None,
            message: Some(MessageName::WheelSpeedsRear),
            jump: 5,
            copies: 3,
            rate_hz: None,
            max_duration_s: None,
        });
        let (cycles, _) = run_all(&s);
        assert!(cycles.iter().all(|c| c.frames.len() == 3));
    }
}

#[cfg(test)]
mod realism_tests {
    use super::tests::{builtin, run_all};
    use super::*;
    use crate::scenario::{DriveSpec, Fault, FaultKind};
    use dbc::CounterStatus;

    const G: f64 = 9.81;

    /// From standstill, drive for 6 s on the front wheels (700 N·m each, about 2.9 m/s²), then
    /// brake to a stop.
    const DRIVE_THEN_STOP: &str = r#"
name = "drive-then-stop"
initial_speed_mps = 0.0
seed = 5
stop_speed_mps = 1.0
[controller]
brake_start_s = 6.0
[drive]
torque_nm = 700.0
until_s = 6.0
[[wheel]]
name = "FL"
road = "dry-asphalt"
driven = true
[[wheel]]
name = "FR"
road = "dry-asphalt"
driven = true
[[wheel]]
name = "RL"
road = "dry-asphalt"
[[wheel]]
name = "RR"
road = "dry-asphalt"
"#;

    fn random_gaps(rate_hz: f64, max_duration_s: f64, message: MessageName) -> Fault {
        Fault {
            kind: FaultKind::RandomGaps,
            start_s: 1.0,
            duration_s: 0.0,
            repeat_every_s: None,
            wheel: None,
            message: Some(message),
            jump: 5,
            copies: 3,
            rate_hz: Some(rate_hz),
            max_duration_s: Some(max_duration_s),
        }
    }

    #[test]
    fn a_drive_phase_from_standstill_accelerates_then_the_stop_brakes() {
        let s = Scenario::from_toml_str(DRIVE_THEN_STOP, "test.toml").unwrap();
        let (cycles, sim) = run_all(&s);
        assert_eq!(sim.end_reason(), Some(EndReason::Stopped));
        let drive_end = cycles
            .iter()
            .position(|c| c.truth.time_s >= 6.0 - 1e-9)
            .unwrap();
        let peak = cycles[drive_end].truth.vehicle_speed_mps;
        assert!((15.0..25.0).contains(&peak), "peak {peak} m/s");
        let mut prev = 0.0;
        for c in &cycles[..drive_end] {
            let t = &c.truth;
            assert!(t.vehicle_speed_mps >= prev, "accelerating at {}", t.time_s);
            prev = t.vehicle_speed_mps;
            for w in &t.wheels {
                assert_eq!(w.brake_torque_nm, 0.0);
                assert!(w.slip.is_finite() && w.mu.is_finite());
                if w.wheel.is_front() && t.time_s > 0.1 {
                    assert!(
                        w.slip < 0.0 && w.mu < 0.0,
                        "traction at {}: {w:?}",
                        t.time_s
                    );
                } else if !w.wheel.is_front() {
                    // Undriven wheels are pulled along: a little braking slip.
                    assert!((0.0..0.05).contains(&w.slip), "{w:?}");
                }
            }
        }
        // Then a normal ABS stop (the 1 m/s stop speed only counts after the drive phase).
        let braked: Vec<_> = cycles[drive_end + 60..].iter().collect();
        assert!(
            braked
                .iter()
                .all(|c| c.truth.wheels.iter().all(|w| w.slip > 0.1))
        );
        let stop_s = cycles.last().unwrap().truth.time_s;
        assert!((7.0..12.0).contains(&stop_s), "stopped at {stop_s}");
    }

    #[test]
    fn a_yaw_rate_splits_the_wheels_ground_speeds_by_yaw_times_track() {
        let mut s = builtin("four-wheel");
        s.controller.kind = ControllerKind::None;
        s.max_duration_s = 1.0;
        s.motion.yaw_rate_radps = 0.2;
        s.vehicle.track_width_m = 1.6;
        let (cycles, _) = run_all(&s);
        let r = s.vehicle.wheel_radius_m;
        for c in &cycles {
            assert!((c.truth.vehicle_speed_mps - 30.0).abs() < 1e-9);
            for w in &c.truth.wheels {
                let left = matches!(w.wheel, WheelPos::FL | WheelPos::RL);
                let ground = if left { 30.0 - 0.16 } else { 30.0 + 0.16 };
                assert!((w.wheel_speed_radps * r - ground).abs() < 1e-9, "{w:?}");
                assert!(w.slip.abs() < 1e-12);
            }
        }
    }

    #[test]
    fn a_rolling_radius_changes_omega_by_v_over_the_true_radius() {
        let mut s = builtin("dry-asphalt");
        s.wheels[0].rolling_radius_m = Some(0.26);
        s.max_duration_s = 1.0;
        let (cycles, _) = run_all(&s);
        for c in &cycles {
            let w = &c.truth.wheels[0];
            assert!((w.wheel_speed_radps - s.initial_speed_mps / 0.26).abs() < 1e-9);
            assert!(w.slip.abs() < 1e-12);
        }
        // Braking, the slip against the true radius is the ABS's target.
        let (cycles, _) = run_all(&Scenario {
            max_duration_s: 120.0,
            ..s.clone()
        });
        let late: Vec<f64> = cycles
            .iter()
            .filter(|c| c.truth.time_s > s.controller.brake_start_s + 0.5)
            .map(|c| c.truth.wheels[0].slip)
            .collect();
        let mean = late.iter().sum::<f64>() / late.len() as f64;
        assert!((mean - 0.2).abs() < 0.02, "{mean}");
    }

    #[test]
    fn grade_slows_the_body_and_pitch_changes_only_the_accelerometer() {
        let mut flat = builtin("dry-asphalt");
        flat.sensors = flat.sensors.exact();
        let mut pitched = flat.clone();
        pitched.motion.pitch_deg_per_mps2 = 0.3;
        let (a, _) = run_all(&flat);
        let (b, _) = run_all(&pitched);
        assert_eq!(a.len(), b.len());
        let db = Database::builtin().unwrap();
        let accel = db.message(0x1C0).unwrap().signal("LongAccel").unwrap();
        let read = |c: &Cycle| {
            let f = c.frames.iter().find(|f| f.id() == 0x1C0).unwrap();
            accel.decode(f.data()).unwrap()
        };
        let mut braking = 0;
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.truth, y.truth);
            assert_eq!(
                x.frames.iter().find(|f| f.id() == 0x1A0),
                y.frames.iter().find(|f| f.id() == 0x1A0)
            );
            let decel = -x.truth.accel_mps2;
            if decel > 5.0 && x.truth.time_s > flat.controller.brake_start_s + 0.5 {
                braking += 1;
                // Nose down while braking: reads more negative, by ≈ g·sin(pitch).
                let dive = G * (0.3f64.to_radians() * decel).sin();
                let diff = read(x) - read(y);
                assert!((diff - dive).abs() < 0.05, "{diff} vs {dive}");
            }
        }
        assert!(braking > 100);

        let mut uphill = builtin("dry-asphalt");
        uphill.sensors = uphill.sensors.exact();
        uphill.motion.grade_percent = 5.0;
        uphill.controller.kind = ControllerKind::None;
        uphill.max_duration_s = 2.0;
        let (c, _) = run_all(&uphill);
        let q = uphill.vehicle;
        let share = q.mass_kg / (q.mass_kg + q.wheel_inertia_kgm2 / q.wheel_radius_m.powi(2));
        let g_sin = G * (0.05f64).atan().sin();
        let last = &c.last().unwrap().truth;
        let decel = (uphill.initial_speed_mps - last.vehicle_speed_mps) / last.time_s;
        assert!((decel - g_sin * share).abs() < 0.02 * g_sin, "{decel}");
        // Gravity along the road is not felt: the accelerometer reads v' + g·sin θ.
        assert!((read(c.last().unwrap()) - (last.accel_mps2 + g_sin)).abs() < 0.02);
    }

    #[test]
    fn random_gaps_are_seeded_poisson_gaps_of_one_period_to_max() {
        let f = random_gaps(3.0, 0.7, MessageName::VehicleAccel);
        let (period, until) = (10_000, 2_000_000_000);
        let gaps_of = |seed, index| -> Vec<(u64, u64)> {
            f.random_gaps(seed, index, period)
                .unwrap()
                .take_while(|(a, _)| *a < until)
                .collect()
        };
        let gaps = gaps_of(11, 0);
        // 2000 s at 3 Hz: 6000 ± 77 (1 σ).
        let n = gaps.len() as f64;
        assert!((n - 6000.0).abs() < 400.0, "{n} gaps");
        for (a, b) in &gaps {
            assert!(*a >= 1_000_000 && a % period == 0, "{a}");
            assert!((period..=700_000).contains(&(b - a)), "{a}..{b}");
        }
        let lengths: Vec<u64> = gaps.iter().map(|(a, b)| b - a).collect();
        assert!(lengths.contains(&period) && lengths.contains(&700_000));
        let mean = lengths.iter().sum::<u64>() as f64 / n;
        assert!((mean - 355_000.0).abs() < 10_000.0, "mean length {mean}");
        assert!(gaps.windows(2).all(|w| w[0].0 <= w[1].0));
        assert_eq!(gaps, gaps_of(11, 0));
        assert_ne!(gaps, gaps_of(12, 0));
        assert_ne!(gaps, gaps_of(11, 1));
        let dropout = Fault {
            kind: FaultKind::Dropout,
            ..f
        };
        assert!(dropout.random_gaps(11, 0, period).is_none());
    }

    #[test]
    fn random_gaps_drop_the_targeted_frames_and_the_counter_keeps_counting() {
        let mut s = builtin("four-wheel");
        s.faults = vec![random_gaps(2.0, 0.3, MessageName::WheelSpeedsRear)];
        let (cycles, _) = run_all(&s);
        let period = s.sample_period_us();
        let end_us = cycles.last().unwrap().index * period;
        let gaps: Vec<(u64, u64)> = s.faults[0]
            .random_gaps(s.seed, 0, period)
            .unwrap()
            .take_while(|(a, _)| *a <= end_us)
            .collect();
        assert!(gaps.len() >= 4, "{gaps:?}");
        let db = Database::builtin().unwrap();
        let message = db.message(0x1A1).unwrap();
        let mut tracker = message.e2e().unwrap().counter_tracker();
        let (mut missing, mut skips) = (0, 0);
        for c in &cycles {
            let t_us = c.index * period;
            let in_gap = gaps.iter().any(|(a, b)| (*a..*b).contains(&t_us));
            let rear: Vec<_> = c.frames.iter().filter(|f| f.id() == 0x1A1).collect();
            assert_eq!(rear.len(), usize::from(!in_gap), "at {t_us} µs");
            assert!(c.frames.iter().any(|f| f.id() == 0x1A0));
            missing += usize::from(in_gap);
            for f in rear {
                if let CounterStatus::Skipped { .. } =
                    tracker.observe(message.check(f.data()).unwrap())
                {
                    skips += 1;
                }
            }
        }
        assert!(missing > 0 && skips > 0);
        // Reproducible per seed; another seed gives other gaps, the same truth.
        let (again, _) = run_all(&s);
        assert_eq!(cycles, again);
        let mut reseeded = s.clone();
        reseeded.seed += 1;
        let (other, _) = run_all(&reseeded);
        let frames = |c: &[Cycle]| c.iter().map(|c| c.frames.len()).collect::<Vec<_>>();
        assert_ne!(frames(&cycles), frames(&other));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(16))]
        #[test]
        fn random_valid_realism_scenarios_stay_finite(
            speed in 0.0f64..50.0,
            yaw in -1.0f64..1.0,
            track in 0.5f64..2.5,
            grade in -30.0f64..30.0,
            pitch in -2.0f64..2.0,
            radius in 0.2f64..0.4,
            torque in 1.0f64..3000.0,
            drive_s in 0.0f64..3.0,
            driven in 0u8..16,
            rate in 0.1f64..10.0,
            gap in 0.01f64..1.0,
            seed in proptest::prelude::any::<u64>(),
        ) {
            let mut s = builtin("four-wheel");
            s.initial_speed_mps = speed;
            s.stop_speed_mps = 0.1;
            s.seed = seed;
            s.controller.brake_start_s = drive_s + 0.5;
            s.max_duration_s = drive_s + 2.5;
            s.vehicle.track_width_m = track;
            s.motion.yaw_rate_radps = yaw;
            s.motion.grade_percent = grade;
            s.motion.pitch_deg_per_mps2 = pitch;
            for (i, w) in s.wheels.iter_mut().enumerate() {
                w.rolling_radius_m = Some(radius + 0.01 * i as f64);
                w.driven = driven & (1 << i) != 0;
            }
            let any_driven = s.wheels.iter().any(|w| w.driven);
            s.drive = any_driven.then_some(DriveSpec { torque_nm: torque, from_s: 0.0, until_s: drive_s + 0.01 });
            if !any_driven {
                s.initial_speed_mps = speed.max(0.2);
            }
            s.faults = vec![random_gaps(rate, gap, MessageName::VehicleAccel)];
            let db = Database::builtin().unwrap();
            let mut sim = Simulation::new(&s).unwrap();
            while let Some(c) = sim.next_cycle().unwrap() {
                let t = &c.truth;
                proptest::prop_assert!(t.vehicle_speed_mps.is_finite() && t.vehicle_speed_mps >= 0.0);
                proptest::prop_assert!(t.accel_mps2.is_finite());
                for w in &t.wheels {
                    proptest::prop_assert!(w.wheel_speed_radps.is_finite() && w.wheel_speed_radps >= 0.0);
                    proptest::prop_assert!((-1.0..=1.0).contains(&w.slip), "{:?}", w);
                    proptest::prop_assert!(w.mu.is_finite() && w.brake_torque_nm.is_finite());
                }
                for f in &c.frames {
                    proptest::prop_assert!(db.message(f.id()).unwrap().check(f.data()).is_ok());
                }
            }
        }
    }
}

#[cfg(test)]
mod sensor_fault_tests {
    //! Issue 16's sensor faults: `accel_scale`, `accel_stuck_after_s`, `[[wheel]] speed_scale`
    //! and `speed_stuck_after_s`.
    use super::tests::{builtin, run_all};
    use super::*;

    const ACCEL_ID: u32 = 0x1C0;
    const FRONT_ID: u32 = 0x1A0;

    /// (cycle time, decoded `signal` of message `id`) over the run.
    fn decoded(cycles: &[Cycle], id: u32, signal: &str) -> Vec<(f64, f64)> {
        let db = Database::builtin().unwrap();
        let signal = db.message(id).unwrap().signal(signal).unwrap().clone();
        cycles
            .iter()
            .flat_map(|c| {
                c.frames
                    .iter()
                    .filter(|f| f.id() == id)
                    .map(|f| (c.truth.time_s, signal.decode(f.data()).unwrap()))
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// Every frame of every cycle except those of message `id`.
    fn frames_except(cycles: &[Cycle], id: u32) -> Vec<Frame> {
        cycles
            .iter()
            .flat_map(|c| c.frames.iter().filter(|f| f.id() != id).copied())
            .collect()
    }

    fn truth(cycles: &[Cycle]) -> Vec<TruthRow> {
        cycles.iter().map(|c| c.truth.clone()).collect()
    }

    #[test]
    fn accel_scale_multiplies_the_reading_and_nothing_else() {
        let mut exact = builtin("dry-asphalt");
        exact.sensors = exact.sensors.exact();
        let (reference, _) = run_all(&exact);
        for scale in [-1.0, 1.15] {
            let mut s = exact.clone();
            s.sensors.accel_scale = scale;
            let (cycles, _) = run_all(&s);
            let (a, b) = (
                decoded(&cycles, ACCEL_ID, "LongAccel"),
                decoded(&reference, ACCEL_ID, "LongAccel"),
            );
            assert_eq!(a.len(), b.len());
            // One LSB (0.001 m/s²) of quantisation on each side.
            for (x, y) in a.iter().zip(&b) {
                assert!(
                    (x.1 - scale * y.1).abs() <= 0.0021,
                    "{scale}: {x:?} vs {y:?}"
                );
            }
            assert!(b.iter().any(|y| y.1.abs() > 5.0), "the stop decelerates");
            assert_eq!(
                frames_except(&cycles, ACCEL_ID),
                frames_except(&reference, ACCEL_ID)
            );
            assert_eq!(
                truth(&cycles),
                truth(&reference),
                "the truth stays the physics"
            );
        }
    }

    #[test]
    fn speed_scale_scales_that_wheel_only() {
        let mut exact = builtin("four-wheel");
        exact.sensors = exact.sensors.exact();
        exact.max_duration_s = 7.0;
        let (reference, _) = run_all(&exact);
        let mut s = exact.clone();
        let fl = s
            .wheels
            .iter_mut()
            .find(|w| w.name == WheelPos::FL)
            .unwrap();
        fl.speed_scale = 0.9;
        let (cycles, _) = run_all(&s);
        let (a, b) = (
            decoded(&cycles, FRONT_ID, "WheelSpeed_FL"),
            decoded(&reference, FRONT_ID, "WheelSpeed_FL"),
        );
        assert!(b.iter().any(|y| y.1 > 100.0));
        for (x, y) in a.iter().zip(&b) {
            // 0.01 rad/s quantisation on each side.
            assert!((x.1 - 0.9 * y.1).abs() <= 0.011, "{x:?} vs {y:?}");
        }
        assert_eq!(
            decoded(&cycles, FRONT_ID, "WheelSpeed_FR"),
            decoded(&reference, FRONT_ID, "WheelSpeed_FR")
        );
        assert_eq!(
            frames_except(&cycles, FRONT_ID),
            frames_except(&reference, FRONT_ID)
        );
        assert_eq!(truth(&cycles), truth(&reference));
    }

    /// Checks that `stuck` repeats `reference`'s last value before `from_s` exactly from
    /// `from_s` on and equals it before.
    fn assert_frozen_from(stuck: &[(f64, f64)], reference: &[(f64, f64)], from_s: f64) {
        assert_eq!(stuck.len(), reference.len());
        let first = stuck.iter().position(|x| x.0 >= from_s - 1e-9).unwrap();
        let held = reference[first.saturating_sub(1)].1;
        for (i, (x, y)) in stuck.iter().zip(reference).enumerate() {
            if i < first {
                assert_eq!(x.1.to_bits(), y.1.to_bits(), "before the stuck time, {x:?}");
            } else {
                assert_eq!(x.1.to_bits(), held.to_bits(), "stuck, {x:?}");
            }
        }
        // The reference moves on, so the check above can fail.
        assert!(reference[first..].iter().any(|y| y.1 != held));
    }

    #[test]
    fn a_stuck_accelerometer_repeats_its_last_sample_from_the_given_time() {
        // Default (noisy) sensors: the noise must freeze too, and the others' noise not move.
        let reference_s = builtin("dry-asphalt");
        let (reference, _) = run_all(&reference_s);
        let onset = reference_s.controller.brake_start_s;
        let mut s = reference_s.clone();
        s.sensors.accel_stuck_after_s = Some(onset);
        let (cycles, _) = run_all(&s);
        assert_frozen_from(
            &decoded(&cycles, ACCEL_ID, "LongAccel"),
            &decoded(&reference, ACCEL_ID, "LongAccel"),
            onset,
        );
        assert_eq!(
            frames_except(&cycles, ACCEL_ID),
            frames_except(&reference, ACCEL_ID)
        );
        assert_eq!(truth(&cycles), truth(&reference));
    }

    #[test]
    fn a_stuck_wheel_speed_repeats_its_last_sample_and_the_other_wheel_moves_on() {
        let mut reference_s = builtin("four-wheel");
        reference_s.max_duration_s = 8.0;
        let (reference, _) = run_all(&reference_s);
        let from_s = 5.2;
        let mut s = reference_s.clone();
        s.wheels
            .iter_mut()
            .find(|w| w.name == WheelPos::FL)
            .unwrap()
            .speed_stuck_after_s = Some(from_s);
        let (cycles, _) = run_all(&s);
        assert_frozen_from(
            &decoded(&cycles, FRONT_ID, "WheelSpeed_FL"),
            &decoded(&reference, FRONT_ID, "WheelSpeed_FL"),
            from_s,
        );
        assert_eq!(
            decoded(&cycles, FRONT_ID, "WheelSpeed_FR"),
            decoded(&reference, FRONT_ID, "WheelSpeed_FR")
        );
        assert_eq!(
            frames_except(&cycles, FRONT_ID),
            frames_except(&reference, FRONT_ID)
        );
        assert_eq!(truth(&cycles), truth(&reference));
    }

    #[test]
    fn stuck_from_zero_freezes_the_first_sample() {
        let mut s = builtin("dry-asphalt");
        s.max_duration_s = 1.0;
        s.sensors.accel_stuck_after_s = Some(0.0);
        let (cycles, _) = run_all(&s);
        let a = decoded(&cycles, ACCEL_ID, "LongAccel");
        assert_eq!(a.len(), 100);
        assert!(a.iter().all(|x| x.1.to_bits() == a[0].1.to_bits()), "{a:?}");
    }

    #[test]
    fn the_defaults_and_a_stuck_time_after_the_run_change_no_frame() {
        for name in ["dry-asphalt", "four-wheel", "bus-faults"] {
            let reference = builtin(name);
            let (expected, _) = run_all(&reference);
            let mut s = reference.clone();
            s.sensors.accel_scale = 1.0;
            s.sensors.accel_stuck_after_s = Some(s.max_duration_s + 1.0);
            for w in &mut s.wheels {
                w.speed_scale = 1.0;
                w.speed_stuck_after_s = Some(s.max_duration_s + 1.0);
            }
            let (cycles, _) = run_all(&s);
            assert_eq!(cycles, expected, "{name}");
        }
    }
}
