//! `sim-bus run --vehicle-config FILE`: the simulated sensors sent through a car's own DBC.
//!
//! The file is an estimatord config (`systemd/estimatord.toml` documents it; the worked
//! examples are in `examples/`). The simulator reads only the keys that say where the
//! daemon expects its inputs, with its own serde structs (it never depends on the daemon),
//! and ignores every other key:
//!
//! - `dbc`: the car's DBC (relative to the file; default the built-in `vehicle.dbc`);
//! - `[vehicle] wheel_radius_m`: the radius a `km/h` wheel speed is converted with;
//! - `[[wheel]] name, speed_signal, speed_unit, pressure_signal, pressure_unit,
//!   brake_gain_nm_per_bar | brake_gain_nm_per_unit` (the defaults as the daemon's);
//! - `[brake] switch_signal`: 1 while the scenario's brake is on;
//! - `[accel] signal, unit, scale, offset_mps2`: the mounting is reproduced, so the daemon's
//!   correction `(reading − offset) / scale` gives back the body's acceleration;
//! - `[message.NAME] cycle_ms`: each message is sent at its own period (else the DBC's
//!   `GenMsgCycleTime`, else every sensor cycle);
//! - `[e2e.NAME]`: the checksum profile and its signals, resolved as the daemon does.
//!
//! Signal names may be written `MESSAGE.SIGNAL` where a DBC reuses a name (the `dbc` crate's
//! lookup). The values are converted from the simulator's units (rad/s, bar, m/s²) to the
//! ones the config declares, so the daemon turns them back into what the simulator sampled.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dbc::{Database, E2e, Message, ProfileKind, ProfileParams};
use serde::Deserialize;

use crate::scenario::WheelPos;

/// Why a vehicle config cannot drive the simulator. Each names the file and the key.
#[derive(Debug, thiserror::Error)]
pub enum VehicleConfigError {
    /// The file could not be read.
    #[error("vehicle config {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Malformed TOML or a known key of the wrong type.
    #[error("vehicle config {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// toml's message, on one line.
        message: String,
    },
    /// The DBC does not load.
    #[error("vehicle config {path}: DBC {dbc}: {source}")]
    Dbc {
        /// The file.
        path: PathBuf,
        /// The DBC.
        dbc: String,
        /// The cause.
        source: dbc::DbcError,
    },
    /// A key holds a value that cannot be used.
    #[error("vehicle config {path}: {key}: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The key, e.g. `wheel[FL].speed_signal`.
        key: String,
        /// What is wrong.
        reason: String,
    },
}

#[derive(Debug, Deserialize)]
struct RawConfig {
    dbc: Option<PathBuf>,
    vehicle: Option<RawVehicle>,
    #[serde(default, rename = "wheel")]
    wheels: Vec<RawWheel>,
    accel: Option<RawAccel>,
    brake: Option<RawBrake>,
    #[serde(default, rename = "message")]
    messages: BTreeMap<String, RawMessage>,
    #[serde(default)]
    e2e: BTreeMap<String, RawE2e>,
}

#[derive(Debug, Deserialize)]
struct RawVehicle {
    wheel_radius_m: Option<f64>,
}

#[derive(Debug, Deserialize)]
struct RawWheel {
    name: WheelPos,
    speed_signal: Option<String>,
    speed_unit: Option<String>,
    pressure_signal: Option<String>,
    pressure_unit: Option<String>,
    brake_gain_nm_per_bar: Option<f64>,
    brake_gain_nm_per_unit: Option<f64>,
}

#[derive(Debug, Deserialize)]
struct RawAccel {
    signal: Option<String>,
    unit: Option<String>,
    scale: Option<f64>,
    offset_mps2: Option<f64>,
}

#[derive(Debug, Deserialize)]
struct RawBrake {
    switch_signal: Option<String>,
}

#[derive(Debug, Deserialize)]
struct RawMessage {
    cycle_ms: Option<f64>,
}

#[derive(Debug, Deserialize)]
struct RawE2e {
    enabled: Option<bool>,
    profile: Option<String>,
    counter: Option<String>,
    checksum: Option<String>,
    data_id: Option<i64>,
    data_id_mode: Option<String>,
    data_id_list: Option<Vec<i64>>,
}

/// What one signal of a car message carries, in the signal's own unit.
#[derive(Debug, Clone, PartialEq)]
pub enum CarSlot {
    /// A wheel's speed: the sampled ω (rad/s) times `per_radps`.
    WheelSpeed {
        /// The wheel.
        wheel: WheelPos,
        /// Signal units per rad/s (1, 60/2π, or 3.6·R for km/h).
        per_radps: f64,
    },
    /// A brake pressure, possibly shared by several wheels (a master cylinder): the mean over
    /// `wheels` of each one's sampled torque divided by its configured gain, in the unit.
    Pressure {
        /// The wheels it brakes, with N·m per signal unit (the gain, through the unit).
        wheels: Vec<(WheelPos, f64)>,
    },
    /// The acceleration, as a sensor mounted with `scale` and `offset_mps2` reads it, in
    /// units of `mps2_per_unit` m/s².
    Accel {
        /// Reading per m/s² of forward acceleration.
        scale: f64,
        /// Reading at rest, m/s².
        offset_mps2: f64,
        /// m/s² per signal unit (1, or 9.80665 for g).
        mps2_per_unit: f64,
    },
    /// The brake switch: 1 while the scenario's brake is on.
    BrakeSwitch,
}

/// One message the simulator sends through the car's DBC.
#[derive(Debug, Clone)]
pub struct CarMessage {
    /// The DBC message.
    pub message: Message,
    /// Its E2E protection, if any (the config's `[e2e.NAME]`, else the DBC's convention).
    pub e2e: Option<E2e>,
    /// Its period, µs (`None`: every sensor cycle).
    pub period_us: Option<u64>,
    /// The mapped signals: index in [`Message::signals`], what it carries.
    pub slots: Vec<(usize, CarSlot)>,
}

impl CarMessage {
    /// The wheels whose speed it carries.
    pub fn speed_wheels(&self) -> impl Iterator<Item = WheelPos> + '_ {
        self.slots.iter().filter_map(|(_, s)| match s {
            CarSlot::WheelSpeed { wheel, .. } => Some(*wheel),
            _ => None,
        })
    }

    /// The wheels whose brake pressure it carries.
    pub fn pressure_wheels(&self) -> impl Iterator<Item = WheelPos> + '_ {
        self.slots.iter().flat_map(|(_, s)| match s {
            CarSlot::Pressure { wheels } => wheels.iter().map(|(w, _)| *w).collect(),
            _ => Vec::new(),
        })
    }
}

/// A vehicle config resolved against its DBC: the messages to send, in ascending id.
#[derive(Debug, Clone)]
pub struct VehicleConfig {
    /// The file it came from.
    pub path: PathBuf,
    /// The messages.
    pub messages: Vec<CarMessage>,
}

impl VehicleConfig {
    /// Reads `path` and resolves it against the DBC it names. `scenario_radius_m` converts
    /// km/h wheel speeds when the file has no `[vehicle] wheel_radius_m`.
    pub fn load(path: &Path, scenario_radius_m: f64) -> Result<Self, VehicleConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| VehicleConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path, scenario_radius_m)
    }

    /// [`Self::load`] from text; `path` locates the DBC and names errors.
    pub fn from_toml_str(
        text: &str,
        path: &Path,
        scenario_radius_m: f64,
    ) -> Result<Self, VehicleConfigError> {
        let raw: RawConfig = toml::from_str(text).map_err(|e| VehicleConfigError::Parse {
            path: path.to_path_buf(),
            message: e.message().trim().replace('\n', " "),
        })?;
        let base = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        let db = match &raw.dbc {
            None => Database::builtin().map_err(|source| VehicleConfigError::Dbc {
                path: path.to_path_buf(),
                dbc: "built-in vehicle.dbc".into(),
                source,
            })?,
            Some(p) => {
                let p = if p.is_absolute() {
                    p.clone()
                } else {
                    base.join(p)
                };
                Database::from_path(&p).map_err(|source| VehicleConfigError::Dbc {
                    path: path.to_path_buf(),
                    dbc: p.display().to_string(),
                    source,
                })?
            }
        };
        Resolver {
            path,
            db: &db,
            slots: BTreeMap::new(),
        }
        .resolve(raw, scenario_radius_m)
    }
}

struct Resolver<'a> {
    path: &'a Path,
    db: &'a Database,
    /// message id -> its slots.
    slots: BTreeMap<u32, Vec<(usize, CarSlot)>>,
}

impl Resolver<'_> {
    fn invalid(&self, key: &str, reason: impl Into<String>) -> VehicleConfigError {
        VehicleConfigError::Invalid {
            path: self.path.to_path_buf(),
            key: key.to_owned(),
            reason: reason.into(),
        }
    }

    /// Finds `name` in the DBC and records what it carries (a shared pressure signal is
    /// recorded once, with every wheel it brakes).
    fn place(&mut self, key: &str, name: &str, slot: CarSlot) -> Result<(), VehicleConfigError> {
        let r = self
            .db
            .lookup_signal(name)
            .map_err(|e| self.invalid(key, format!("{name:?}: {e}")))?;
        let list = self.slots.entry(r.message_id).or_default();
        if let Some((_, existing)) = list.iter_mut().find(|(i, _)| *i == r.index) {
            match (existing, slot) {
                (CarSlot::Pressure { wheels }, CarSlot::Pressure { wheels: more }) => {
                    wheels.extend(more);
                    return Ok(());
                }
                _ => {
                    return Err(self.invalid(
                        key,
                        format!("signal {name:?} is already mapped to another role"),
                    ));
                }
            }
        }
        list.push((r.index, slot));
        Ok(())
    }

    fn resolve(
        mut self,
        raw: RawConfig,
        scenario_radius_m: f64,
    ) -> Result<VehicleConfig, VehicleConfigError> {
        let radius = raw
            .vehicle
            .and_then(|v| v.wheel_radius_m)
            .unwrap_or(scenario_radius_m);
        if !(radius.is_finite() && radius > 0.0) {
            return Err(self.invalid("vehicle.wheel_radius_m", format!("{radius} is not > 0")));
        }
        let has_switch = raw.brake.is_some();
        for w in &raw.wheels {
            let n = w.name;
            let key = |k: &str| format!("wheel[{n}].{k}");
            let speed = w
                .speed_signal
                .clone()
                .unwrap_or_else(|| format!("WheelSpeed_{n}"));
            let per_radps = match w.speed_unit.as_deref().unwrap_or("rad/s") {
                "rad/s" => 1.0,
                "rpm" => 60.0 / std::f64::consts::TAU,
                "km/h" => 3.6 * radius,
                other => {
                    return Err(self.invalid(
                        &key("speed_unit"),
                        format!("{other:?}: expected \"rad/s\", \"rpm\" or \"km/h\""),
                    ));
                }
            };
            self.place(
                &key("speed_signal"),
                &speed,
                CarSlot::WheelSpeed {
                    wheel: n,
                    per_radps,
                },
            )?;
            // As the daemon: with a brake switch a wheel may have no pressure at all.
            let pressure = match (&w.pressure_signal, has_switch) {
                (None, true) => continue,
                (given, _) => given
                    .clone()
                    .unwrap_or_else(|| format!("BrakePressure_{n}")),
            };
            let unit = w.pressure_unit.as_deref().unwrap_or("bar");
            let bar_per_unit = match unit {
                "bar" | "raw" => 1.0,
                "kPa" => 0.01,
                "MPa" => 10.0,
                other => {
                    return Err(self.invalid(
                        &key("pressure_unit"),
                        format!("{other:?}: expected \"bar\", \"kPa\", \"MPa\" or \"raw\""),
                    ));
                }
            };
            let (gain_key, gain) = if unit == "raw" {
                ("brake_gain_nm_per_unit", w.brake_gain_nm_per_unit)
            } else {
                ("brake_gain_nm_per_bar", w.brake_gain_nm_per_bar)
            };
            let gain = match gain {
                Some(g) if g.is_finite() && g > 0.0 => g,
                Some(g) => return Err(self.invalid(&key(gain_key), format!("{g} is not > 0"))),
                None => {
                    return Err(self.invalid(
                        &key(gain_key),
                        format!("needed for pressure_unit = {unit:?}"),
                    ));
                }
            };
            self.place(
                &key("pressure_signal"),
                &pressure,
                CarSlot::Pressure {
                    wheels: vec![(n, gain * bar_per_unit)],
                },
            )?;
        }
        if let Some(b) = raw.brake {
            let name = b
                .switch_signal
                .ok_or_else(|| self.invalid("brake", "[brake] names no `switch_signal`"))?;
            self.place("brake.switch_signal", &name, CarSlot::BrakeSwitch)?;
        }
        if let Some(a) = raw.accel {
            let mps2_per_unit = match a.unit.as_deref().unwrap_or("m/s2") {
                "m/s2" | "m/s^2" => 1.0,
                "g" => 9.806_65,
                other => {
                    return Err(self.invalid(
                        "accel.unit",
                        format!("{other:?}: expected \"m/s2\" or \"g\""),
                    ));
                }
            };
            let scale = a.scale.unwrap_or(1.0);
            if !(scale.is_finite() && (0.5..=2.0).contains(&scale.abs())) {
                return Err(self.invalid("accel.scale", format!("{scale}: need 0.5 ≤ |scale| ≤ 2")));
            }
            let offset_mps2 = a.offset_mps2.unwrap_or(0.0);
            if !offset_mps2.is_finite() {
                return Err(self.invalid("accel.offset_mps2", "must be finite"));
            }
            let name = a.signal.unwrap_or_else(|| "LongAccel".into());
            self.place(
                "accel.signal",
                &name,
                CarSlot::Accel {
                    scale,
                    offset_mps2,
                    mps2_per_unit,
                },
            )?;
        }
        // As the daemon: a period for a message the input DBC lacks is an error. (An
        // `[e2e.NAME]` may name one of the daemon's output messages: not sim-bus's business.)
        for name in raw.messages.keys() {
            if self.db.message_by_name(name).is_none() {
                return Err(self.invalid(
                    &format!("message.{name}"),
                    "no message of that name in the DBC",
                ));
            }
        }

        let mut messages = Vec::with_capacity(self.slots.len());
        for (id, slots) in std::mem::take(&mut self.slots) {
            let Some(message) = self.db.message(id) else {
                continue;
            };
            let name = message.name().to_owned();
            let period_us = match raw.messages.get(&name).and_then(|m| m.cycle_ms) {
                Some(ms) if ms.is_finite() && (1.0..=60_000.0).contains(&ms) => {
                    Some((ms * 1000.0).round() as u64)
                }
                Some(ms) => {
                    return Err(self.invalid(
                        &format!("message.{name}.cycle_ms"),
                        format!("{ms} must be in [1, 60000] ms"),
                    ));
                }
                None => message
                    .cycle_time_ms()
                    .filter(|ms| *ms > 0)
                    .map(|ms| ms * 1000),
            };
            let e2e = self.e2e_of(message, raw.e2e.get(&name))?;
            messages.push(CarMessage {
                message: message.clone(),
                e2e,
                period_us,
                slots,
            });
        }
        Ok(VehicleConfig {
            path: self.path.to_path_buf(),
            messages,
        })
    }

    /// The message's E2E, resolved as the daemon's `mapping::e2e_of` does.
    fn e2e_of(
        &self,
        message: &Message,
        raw: Option<&RawE2e>,
    ) -> Result<Option<E2e>, VehicleConfigError> {
        let name = message.name();
        let key = format!("e2e.{name}");
        let Some(r) = raw else {
            return Ok(message.e2e().copied());
        };
        let bad = |e: &dyn std::fmt::Display| self.invalid(&key, e.to_string());
        if r.enabled == Some(false) {
            return Ok(None);
        }
        let Some(profile) = &r.profile else {
            return match (&r.counter, &r.checksum) {
                (Some(c), Some(s)) => message.e2e_with(c, s).map(Some).map_err(|e| bad(&e)),
                _ => Err(self.invalid(
                    &key,
                    "name both `counter` and `checksum`, set a `profile`, or `enabled = false`",
                )),
            };
        };
        let kind: ProfileKind = profile.parse().map_err(|e| bad(&e))?;
        let data_id = r
            .data_id
            .map(|v| u16::try_from(v).map_err(|_| self.invalid(&key, "data_id is 0..=65535")))
            .transpose()?;
        let p1_mode = match &r.data_id_mode {
            Some(m) => m.parse().map_err(|e| bad(&e))?,
            None => dbc::P1DataIdMode::default(),
        };
        let data_id_list = match &r.data_id_list {
            Some(list) => {
                let bytes: Vec<u8> = list
                    .iter()
                    .map(|&v| u8::try_from(v))
                    .collect::<Result<_, _>>()
                    .map_err(|_| self.invalid(&key, "data_id_list values are 0..=255"))?;
                Some(
                    <[u8; 16]>::try_from(bytes)
                        .map_err(|_| self.invalid(&key, "data_id_list needs 16 values"))?,
                )
            }
            None => None,
        };
        let params = ProfileParams {
            data_id,
            p1_mode,
            data_id_list,
        };
        let Some(profile) = kind.profile(message.id(), &params).map_err(|e| bad(&e))? else {
            return Ok(None);
        };
        if kind == ProfileKind::Crc8J1850 && r.checksum.is_none() {
            return match message.e2e_by_convention().map_err(|e| bad(&e))? {
                Some(e) => Ok(Some(e)),
                None => Err(self.invalid(
                    &key,
                    "crc8-j1850 without `checksum` needs the <PFX>_AliveCounter / \
                     <PFX>_Checksum pair",
                )),
            };
        }
        message
            .e2e_profile_named(profile, r.counter.as_deref(), r.checksum.as_deref())
            .map(Some)
            .map_err(|e| bad(&e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn examples() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
    }

    #[test]
    fn the_builtin_dbc_roles_resolve_with_the_daemons_defaults() {
        let text = "gains = \"g.toml\"\n[[wheel]]\nname = \"FL\"\nbrake_gain_nm_per_bar = 20.0\n\
                    [accel]\n[unknown_table]\nwhatever = 1\n";
        let c = VehicleConfig::from_toml_str(text, Path::new("x/estimatord.toml"), 0.25).unwrap();
        // An [e2e] table for one of the daemon's outputs is no concern of the simulator's.
        let with_output = format!("{text}[e2e.VehicleSpeedEstimate]\nenabled = false\n");
        VehicleConfig::from_toml_str(&with_output, Path::new("c.toml"), 0.25).unwrap();
        let names: Vec<&str> = c.messages.iter().map(|m| m.message.name()).collect();
        assert_eq!(
            names,
            ["WheelSpeedsFront", "BrakePressuresFront", "VehicleAccel"]
        );
        // vehicle.dbc's messages follow the naming convention and declare their period.
        assert!(c.messages.iter().all(|m| m.e2e.is_some()));
        assert!(c.messages.iter().all(|m| m.period_us == Some(10_000)));
    }

    #[test]
    fn a_shared_pressure_signal_carries_every_wheel_with_its_gain() {
        let c =
            VehicleConfig::load(&examples().join("vw-golf-mk7-mqb/estimatord.toml"), 0.3).unwrap();
        let esp05 = c
            .messages
            .iter()
            .find(|m| m.message.name() == "ESP_05")
            .unwrap();
        assert_eq!(esp05.period_us, Some(20_000));
        assert!(esp05.e2e.unwrap().has_counter());
        let [(_, CarSlot::Pressure { wheels })] = esp05.slots.as_slice() else {
            panic!("{:?}", esp05.slots)
        };
        assert_eq!(
            wheels,
            &[
                (WheelPos::FL, 20.0),
                (WheelPos::FR, 20.0),
                (WheelPos::RL, 9.0),
                (WheelPos::RR, 9.0)
            ]
        );
        let esp19 = c
            .messages
            .iter()
            .find(|m| m.message.name() == "ESP_19")
            .unwrap();
        assert!(esp19.e2e.is_none());
        // km/h with the config's 0.25 m, not the scenario's 0.3 m.
        assert!(esp19.slots.iter().all(|(_, s)| matches!(
            s,
            CarSlot::WheelSpeed { per_radps, .. } if (*per_radps - 0.9).abs() < 1e-12
        )));
    }

    fn run(example: &str, scenario: &str) -> (VehicleConfig, Vec<crate::Cycle>) {
        let scenario = crate::Scenario::builtin(scenario).unwrap().unwrap();
        let car = VehicleConfig::load(
            &examples().join(example).join("estimatord.toml"),
            scenario.vehicle.wheel_radius_m,
        )
        .unwrap();
        let mut sim = crate::Simulation::with_vehicle_config(&scenario, 0, &car).unwrap();
        let mut cycles = Vec::new();
        while let Some(c) = sim.next_cycle().unwrap() {
            cycles.push(c);
        }
        (car, cycles)
    }

    /// Every frame of message `name`, with its cycle, checked against its E2E and counter.
    fn frames<'a>(
        car: &'a VehicleConfig,
        cycles: &'a [crate::Cycle],
        name: &str,
    ) -> (&'a CarMessage, Vec<(&'a crate::Cycle, &'a [u8])>) {
        let m = car
            .messages
            .iter()
            .find(|m| m.message.name() == name)
            .unwrap();
        let mut tracker = m.e2e.map(|e| e.counter_tracker());
        let mut out = Vec::new();
        for c in cycles {
            for f in c
                .frames
                .iter()
                .filter(|f| f.id() == m.message.arbitration_id())
            {
                if let (Some(e2e), Some(t)) = (&m.e2e, tracker.as_mut()) {
                    let counter = e2e.check(m.message.id(), f.data()).unwrap();
                    assert!(
                        matches!(
                            t.observe(counter),
                            dbc::CounterStatus::Ok | dbc::CounterStatus::Resync
                        ),
                        "{name} at {}",
                        c.truth.time_s
                    );
                }
                out.push((c, f.data()));
            }
        }
        (m, out)
    }

    fn decode(m: &CarMessage, data: &[u8], signal: &str) -> f64 {
        let s = m.message.signal(signal).unwrap();
        s.raw_to_physical(s.decode_raw(data).unwrap())
    }

    /// The same scenario through `vehicle.dbc`: the very samples, per cycle, to compare the
    /// car's frames with (same seed, same noise streams).
    fn builtin_samples(scenario: &str, signal: &str) -> Vec<f64> {
        let db = Database::builtin().unwrap();
        let r = db.lookup_signal(signal).unwrap();
        let m = db.message(r.message_id).unwrap();
        let scenario = crate::Scenario::builtin(scenario).unwrap().unwrap();
        let mut sim = crate::Simulation::with_epoch(&scenario, 0).unwrap();
        let mut out = Vec::new();
        while let Some(c) = sim.next_cycle().unwrap() {
            let f = c
                .frames
                .iter()
                .find(|f| f.id() == m.arbitration_id())
                .unwrap();
            out.push(m.signals()[r.index].decode(f.data()).unwrap());
        }
        out
    }

    #[test]
    fn a_golf_gets_its_wheels_pressure_and_accel_through_vw_mqb_frames() {
        let (car, cycles) = run("vw-golf-mk7-mqb", "four-wheel");
        let (esp19, speeds) = frames(&car, &cycles, "ESP_19");
        let (esp05, pressures) = frames(&car, &cycles, "ESP_05");
        let (esp02, accels) = frames(&car, &cycles, "ESP_02");
        // ESP_19 every 10 ms cycle, ESP_05 and ESP_02 every other one.
        assert_eq!(speeds.len(), cycles.len());
        assert_eq!(pressures.len(), cycles.len().div_ceil(2));
        assert_eq!(accels.len(), cycles.len().div_ceil(2));
        let index = |c: &crate::Cycle| usize::try_from(c.index - 1).unwrap();
        // ω·R·3.6 with R = the config's 0.25 m, to the two DBCs' quantisation.
        let fl = builtin_samples("four-wheel", "WheelSpeed_FL");
        for (c, data) in &speeds {
            let kmh = decode(esp19, data, "ESP_VL_Radgeschw_02");
            let want = fl[index(c)] * 0.9;
            assert!(
                (kmh - want).abs() < 0.02,
                "{kmh} vs {want} at {}",
                c.truth.time_s
            );
        }
        // The mean over the wheels of T_b / K_b (the scenario's 20 N·m/bar turned into the
        // config's 20 front, 9 rear), to the 0.3 bar step.
        let p: Vec<Vec<f64>> = ["FL", "FR", "RL", "RR"]
            .iter()
            .map(|w| builtin_samples("four-wheel", &format!("BrakePressure_{w}")))
            .collect();
        let mut compared = 0;
        for (c, data) in &pressures {
            let i = index(c);
            // vehicle.dbc clamps a negative reading (noise at rest) to 0, ESP_Bremsdruck
            // goes down to -30 bar: compare where no wheel was clamped.
            if [0, 1, 2, 3].iter().any(|&w| p[w][i] < 0.5) {
                continue;
            }
            compared += 1;
            let want = (p[0][i] + p[1][i] + (p[2][i] + p[3][i]) * 20.0 / 9.0) / 4.0;
            let bar = decode(esp05, data, "ESP_Bremsdruck");
            assert!(
                (bar - want).abs() < 0.2,
                "{bar} vs {want} at {} {:?}",
                c.truth.time_s,
                [p[0][i], p[1][i], p[2][i], p[3][i]]
            );
        }
        assert!(compared > 50, "{compared} braked frames");
        let a = builtin_samples("four-wheel", "LongAccel");
        for (c, data) in &accels {
            let got = decode(esp02, data, "ESP_Laengsbeschl");
            let want = a[index(c)];
            assert!(
                (got - want).abs() < 0.02,
                "{got} vs {want} at {}",
                c.truth.time_s
            );
        }
    }

    #[test]
    fn a_rav4_gets_a_reversed_accelerometer_and_a_brake_switch() {
        let (car, cycles) = run("toyota-rav4-2017", "four-wheel");
        let (kin, accels) = frames(&car, &cycles, "KINEMATICS");
        let (brake, switches) = frames(&car, &cycles, "BRAKE_MODULE");
        // 12 ms and 24 ms on 10 ms cycles: 5 frames in 6 cycles, 5 in 12.
        let n = cycles.len() as f64;
        assert!((accels.len() as f64 - n * 10.0 / 12.0).abs() <= 2.0);
        assert!((switches.len() as f64 - n * 10.0 / 24.0).abs() <= 2.0);
        for (c, data) in &accels {
            let a = decode(kin, data, "ACCEL_X");
            assert!(
                (a + c.truth.accel_mps2).abs() < 1.5,
                "{a} vs {}",
                c.truth.accel_mps2
            );
        }
        for (c, data) in &switches {
            let on = decode(brake, data, "BRAKE_PRESSED");
            assert_eq!(
                on == 1.0,
                c.truth.time_s > 5.0 + 1e-9,
                "at {}",
                c.truth.time_s
            );
        }
    }

    #[test]
    fn a_civic_gets_honda_checksums_and_a_saturated_accelerometer() {
        let (car, cycles) = run("honda-civic-2016", "four-wheel");
        let (wheels, speeds) = frames(&car, &cycles, "WHEEL_SPEEDS");
        assert!(wheels.e2e.is_some_and(|e| !e.has_counter()));
        assert_eq!(speeds.len(), cycles.len().div_ceil(2));
        let (kin, accels) = frames(&car, &cycles, "KINEMATICS");
        let lowest = accels
            .iter()
            .map(|(_, d)| decode(kin, d, "LONG_ACCEL"))
            .fold(f64::INFINITY, f64::min);
        assert!(
            (lowest + 5.12).abs() < 0.03,
            "9 bits of 0.02 m/s²: {lowest}"
        );
        let _ = frames(&car, &cycles, "POWERTRAIN_DATA");
    }

    #[test]
    fn faults_on_vehicle_dbc_messages_are_refused_and_scenario_wheels_must_exist() {
        let path = examples().join("vw-golf-mk7-mqb/estimatord.toml");
        let car = VehicleConfig::load(&path, 0.25).unwrap();
        let scenario = crate::Scenario::builtin("bus-faults").unwrap().unwrap();
        let e = crate::Simulation::with_vehicle_config(&scenario, 0, &car).unwrap_err();
        assert!(e.to_string().contains("targets message"), "{e}");
        let scenario = crate::Scenario::builtin("dry-asphalt").unwrap().unwrap();
        let e = crate::Simulation::with_vehicle_config(&scenario, 0, &car).unwrap_err();
        assert!(e.to_string().contains("wheel FR"), "{e}");
    }

    #[test]
    fn bad_keys_are_named() {
        for (text, key) in [
            (
                "[[wheel]]\nname = \"FL\"\nspeed_unit = \"mph\"\n",
                "wheel[FL].speed_unit",
            ),
            (
                "[[wheel]]\nname = \"FL\"\nspeed_signal = \"Nope\"\n",
                "wheel[FL].speed_signal",
            ),
            (
                "[[wheel]]\nname = \"FL\"\n",
                "wheel[FL].brake_gain_nm_per_bar",
            ),
            ("[accel]\nscale = 0.1\n", "accel.scale"),
            ("[message.Nope]\ncycle_ms = 10\n", "message.Nope"),
            (
                "[accel]\n[e2e.VehicleAccel]\nprofile = \"magic\"\n",
                "e2e.VehicleAccel",
            ),
        ] {
            match VehicleConfig::from_toml_str(text, Path::new("c.toml"), 0.25) {
                Err(VehicleConfigError::Invalid { key: k, .. }) => assert_eq!(k, key, "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
    }
}
