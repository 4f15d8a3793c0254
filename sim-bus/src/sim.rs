//! The simulation core: plant, ABS, sensors and frame encoding, advanced one sensor cycle at a
//! time. Pure: no clock, no I/O. Time is the count of plant steps; frame timestamps are a fixed
//! epoch plus simulated time, so the same scenario and seed always give the same frames.
//!
//! One cycle (10 ms at the default rates) is:
//! 1. `steps_per_sample` plant steps (1 ms RK4 each). Before each step the road changes that are
//!    due are applied and the brake command is evaluated on the *true* state (the ABS sees the
//!    true slip, as an ECU with its own fast sensing would); the command is held over the step.
//!    After each step every sensor accumulates the true value (wheel speed ω, brake pressure
//!    T_b/K_b from the actuator's output torque, body acceleration).
//! 2. Every sensor closes its window: mean × gain + bias + noise.
//! 3. The messages are encoded through `vehicle.dbc` (a missing wheel's signal is SNA), given
//!    their alive counter and checksum with the DBC's E2E, and the scenario's faults are applied.
//! 4. The truth row is the true state at the end of the window, i.e. at the frames' timestamp.

use canbus::{Frame, Timestamp};
use dbc::{Database, Message};
use observer::TyreModel;
use observer::plant::{BangBangAbs, Plant};
use observer::sensors::{Sensor, SensorError};

use crate::scenario::{
    ChangeTrigger, ControllerKind, FaultKind, MessageName, RoadChange, Scenario, WheelPos,
    seconds_to_us,
};

/// Timestamp of t = 0 in fast mode: 2023-11-14T22:13:20Z, in µs since the Unix epoch.
pub const DEFAULT_EPOCH_US: u64 = 1_700_000_000_000_000;

/// Why a simulation could not be set up or a frame could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The built-in DBC does not parse (a build defect, reported rather than panicking).
    #[error("vehicle.dbc: {0}")]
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
    #[error("vehicle: {0}")]
    Model(#[from] observer::ModelError),
    /// A signal value could not be encoded.
    #[error("encoding {signal}: {source}")]
    Encode {
        /// The signal.
        signal: String,
        /// Why.
        #[source]
        source: dbc::EncodeError,
    },
    /// E2E protection failed.
    #[error("E2E: {0}")]
    E2e(#[from] dbc::E2eError),
    /// The frame could not be built.
    #[error("frame: {0}")]
    Frame(#[from] canbus::FrameError),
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

#[derive(Debug, Clone, Copy)]
enum Slot {
    WheelSpeed(WheelPos),
    Pressure(WheelPos),
    Accel,
}

#[derive(Debug, Clone)]
struct TxMessage {
    name: MessageName,
    message: Message,
    /// (signal index, what it carries)
    slots: Vec<(usize, Slot)>,
    counter: u8,
}

#[derive(Debug, Clone)]
struct WheelSim {
    pos: WheelPos,
    brake_gain_nm_per_bar: f64,
    speed_sensor: Sensor,
    pressure_sensor: Sensor,
}

/// A running scenario.
#[derive(Debug, Clone)]
pub struct Simulation {
    scenario: Scenario,
    plant: Plant,
    abs: BangBangAbs,
    wheels: Vec<WheelSim>,
    accel_sensor: Sensor,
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
        let vehicle = scenario.vehicle.quarter_vehicle();
        vehicle.validate()?;
        let positions = scenario.wheel_positions();
        let mut tyres = Vec::with_capacity(positions.len());
        let mut wheels = Vec::with_capacity(positions.len());
        let s = &scenario.sensors;
        for pos in &positions {
            let Some(spec) = scenario.wheels.iter().find(|w| w.name == *pos) else {
                continue;
            };
            spec.road.tyre.validate()?;
            tyres.push(spec.road.tyre);
            wheels.push(WheelSim {
                pos: *pos,
                brake_gain_nm_per_bar: spec.brake_gain_nm_per_bar,
                speed_sensor: Sensor::new(
                    SensorError {
                        noise_std: s.wheel_speed_noise_radps,
                        bias: s.wheel_speed_bias_radps,
                        gain: 1.0,
                    },
                    scenario.seed,
                    speed_stream(*pos),
                ),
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
        let accel_sensor = Sensor::new(
            SensorError {
                noise_std: s.accel_noise_mps2,
                bias: s.accel_bias_mps2,
                gain: 1.0,
            },
            scenario.seed,
            ACCEL_STREAM,
        );
        let messages = build_messages(&Database::builtin()?, &positions, s.send_accel)?;
        Ok(Self {
            plant,
            abs: BangBangAbs {
                target_slip: scenario.controller.target_slip,
                max_torque_nm: scenario.controller.max_torque_nm,
            },
            commands_nm: vec![0.0; wheels.len()],
            wheels,
            accel_sensor,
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
                *speed = Some(w.speed_sensor.sample());
                *pressure = Some(w.pressure_sensor.sample());
            }
        }
        let accel = self.accel_sensor.sample();

        let mut frames = Vec::with_capacity(self.messages.len());
        for tx in &mut self.messages {
            encode_message(
                tx,
                &self.scenario,
                t_us,
                self.period_us,
                &speeds,
                &pressures,
                accel,
                &mut frames,
            )?;
        }

        let truth = self.truth(timestamp);
        if self.stop_crossed_us.is_none() && self.plant.speed_mps < self.scenario.stop_speed_mps {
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
        let braking = t_s >= c.brake_start_s;
        for (i, command) in self.commands_nm.iter_mut().enumerate() {
            *command = match (c.kind, braking) {
                (_, false) | (ControllerKind::None, _) => 0.0,
                (ControllerKind::Abs, true) => self.abs.command(self.plant.slip(i)),
                (ControllerKind::Ramp, true) => {
                    (c.ramp_rate_nm_per_s * (t_s - c.brake_start_s)).min(c.ramp_max_torque_nm)
                }
            };
        }
        self.plant.step(self.step_s, &self.commands_nm);
        self.steps += 1;
        for (w, pw) in self.wheels.iter_mut().zip(&self.plant.wheels) {
            w.speed_sensor.accumulate(pw.wheel_speed_radps);
            w.pressure_sensor
                .accumulate(pw.brake_torque_nm / w.brake_gain_nm_per_bar);
        }
        self.accel_sensor.accumulate(self.plant.accel_mps2());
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

fn build_messages(
    db: &Database,
    positions: &[WheelPos],
    send_accel: bool,
) -> Result<Vec<TxMessage>, SimError> {
    let mut out = Vec::new();
    for name in MessageName::ALL {
        let carried: Vec<Slot> = match name {
            MessageName::WheelSpeedsFront => vec![
                Slot::WheelSpeed(WheelPos::FL),
                Slot::WheelSpeed(WheelPos::FR),
            ],
            MessageName::WheelSpeedsRear => vec![
                Slot::WheelSpeed(WheelPos::RL),
                Slot::WheelSpeed(WheelPos::RR),
            ],
            MessageName::BrakePressuresFront => {
                vec![Slot::Pressure(WheelPos::FL), Slot::Pressure(WheelPos::FR)]
            }
            MessageName::BrakePressuresRear => {
                vec![Slot::Pressure(WheelPos::RL), Slot::Pressure(WheelPos::RR)]
            }
            MessageName::VehicleAccel => vec![Slot::Accel],
        };
        // A message is sent if it carries at least one wheel that exists (or is the enabled
        // accelerometer); its other wheel's signal then reads SNA.
        let enabled = carried.iter().any(|slot| match slot {
            Slot::WheelSpeed(w) | Slot::Pressure(w) => positions.contains(w),
            Slot::Accel => send_accel,
        });
        if !enabled {
            continue;
        }
        let message = db
            .message_by_name(name.name())
            .ok_or(SimError::MissingMessage(name.name()))?
            .clone();
        if message.e2e().is_none() {
            return Err(SimError::NotProtected(name.name()));
        }
        let mut slots = Vec::with_capacity(carried.len());
        for slot in carried {
            let signal = match slot {
                Slot::WheelSpeed(w) => format!("WheelSpeed_{w}"),
                Slot::Pressure(w) => format!("BrakePressure_{w}"),
                Slot::Accel => "LongAccel".to_owned(),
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
            name,
            message,
            slots,
            counter: 0,
        });
    }
    Ok(out)
}

#[allow(clippy::too_many_arguments)]
fn encode_message(
    tx: &mut TxMessage,
    scenario: &Scenario,
    t_us: u64,
    period_us: u64,
    speeds: &[Option<f64>; 4],
    pressures: &[Option<f64>; 4],
    accel: f64,
    frames: &mut Vec<Frame>,
) -> Result<(), SimError> {
    let active: Vec<_> = scenario
        .faults
        .iter()
        .filter(|f| f.targets(tx.name) && f.active_at(t_us, period_us))
        .collect();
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
            Slot::WheelSpeed(w) => speeds.get(w.index()).copied().flatten(),
            Slot::Pressure(w) => pressures.get(w.index()).copied().flatten(),
            Slot::Accel => Some(accel),
        };
        let value = match slot {
            Slot::WheelSpeed(w) | Slot::Pressure(w) if sna_wheels.contains(w) => None,
            _ => value.filter(|v| v.is_finite()),
        };
        let result = match value {
            Some(v) => {
                // A sensor saturates at its range: clamp instead of failing the frame.
                let (lo, hi) = signal.encodable_range();
                signal.encode(v.clamp(lo, hi), data)
            }
            None => signal.encode_not_available(data),
        };
        result.map_err(|source| SimError::Encode {
            signal: signal.name().to_owned(),
            source,
        })?;
    }

    let e2e = tx
        .message
        .e2e()
        .ok_or(SimError::NotProtected(tx.name.name()))?;
    for f in active.iter().filter(|f| f.kind == FaultKind::CounterJump) {
        for _ in 0..f.jump {
            tx.counter = e2e.next_counter(tx.counter);
        }
    }
    tx.message.protect(data, tx.counter)?;
    tx.counter = e2e.next_counter(tx.counter);
    if active.iter().any(|f| f.kind == FaultKind::BadChecksum) {
        let layout = e2e.checksum_layout();
        let good = layout.extract(data).unwrap_or(0);
        // Any non-zero xor makes it wrong.
        layout.insert(good ^ 0xA5, data);
    }
    // Lost frames: the sender's counter has already moved on.
    if active.iter().any(|f| f.kind == FaultKind::Dropout) {
        return Ok(());
    }
    let id = u16::try_from(tx.message.arbitration_id()).map_err(|_| {
        SimError::Frame(canbus::FrameError::IdOutOfRange {
            id: tx.message.arbitration_id(),
            extended: false,
        })
    })?;
    let frame = Frame::standard(id, data)?;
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
