//! Scenario files: what is simulated, read from TOML and validated in one place.
//!
//! A scenario is a TOML file. The built-in ones live in `sim-bus/scenarios/*.toml` and are
//! compiled in ([`BUILTIN`]); `sim-bus list` prints them. Every table rejects unknown keys, and
//! every error names the file, the key and (through toml's spans) the line.
//!
//! # Keys
//!
//! Top level:
//!
//! | key | default | meaning |
//! |---|---|---|
//! | `name` | required | scenario name (a built-in's name equals its file stem) |
//! | `description` | `""` | one line shown by `sim-bus list` |
//! | `initial_speed_mps` | required | body speed at t = 0, m/s (> 0; ≥ 0 with a `[drive]` phase); every wheel rolls freely on its own ground speed, ω = v_g/R_true |
//! | `seed` | required | seed of every sensor's noise stream (`--seed` overrides it) |
//! | `stop_speed_mps` | required | the run ends once the body speed is below this, m/s (≥ 0, < initial speed; with a `[drive]` phase it may be above the initial speed, and only counts from `drive.until_s` on) |
//! | `tail_s` | `0.0` | simulated time to keep going after the stop speed is crossed, s |
//! | `max_duration_s` | `120.0` | hard end of the run (reached only if the vehicle does not stop), s |
//! | `plant_rate_hz` | `1000.0` | plant + ABS rate; the RK4 step is `1/plant_rate_hz`. Must be a whole multiple of `sensors.rate_hz` |
//!
//! `[vehicle]`: the per-wheel quarter vehicle (paper Table I) and the brake actuator.
//!
//! | key | default | meaning |
//! |---|---|---|
//! | `mass_kg` | `275.0` | body mass carried by each wheel, M (> 0) |
//! | `wheel_inertia_kgm2` | `12.891` | wheel inertia, J (> 0) |
//! | `wheel_radius_m` | `0.25` | rolling radius, R (> 0) |
//! | `gravity_mps2` | `9.81` | g (> 0) |
//! | `actuator_tau_s` | `0.02` | first-order brake actuator time constant, s (> 0) |
//! | `track_width_m` | `1.5` | track width b, m (> 0): the left and right wheels are b/2 either side of the centre line (only matters with `motion.yaw_rate_radps`) |
//!
//! `[controller]`: how the brake is commanded.
//!
//! | key | default | meaning |
//! |---|---|---|
//! | `kind` | `"abs"` | `"abs"` (bang-bang on the torque level at the true slip, every plant step), `"ramp"` (open loop, no ABS) or `"none"` (no braking) |
//! | `target_slip` | `0.2` | ABS slip target, in (0, 1) |
//! | `max_torque_nm` | `2000.0` | ABS torque command below the target, N·m (> 0) |
//! | `brake_start_s` | `0.0` | brake applied from this time on, s (≥ 0) |
//! | `ramp_rate_nm_per_s` | `1000.0` | ramp: torque command slope, N·m/s (> 0) |
//! | `ramp_max_torque_nm` | `600.0` | ramp: the command is held at this level once reached, N·m (> 0) |
//!
//! `[sensors]`: the ECU's measurements. The defaults are the conditions the estimation goals are
//! measured under. Each sample is the mean of the 1 kHz true signal over its sample window, times
//! the gain, plus the bias, plus white Gaussian noise; the DBC factor then quantises it, and values
//! outside a signal's range are clamped into it (a negative pressure reads 0).
//!
//! | key | default | meaning |
//! |---|---|---|
//! | `rate_hz` | `100.0` | rate of every message; `1000 / rate_hz` must be a whole number of ms |
//! | `wheel_speed_noise_radps` | `0.1` | wheel speed noise std, rad/s |
//! | `wheel_speed_bias_radps` | `0.0` | wheel speed bias, rad/s |
//! | `pressure_noise_bar` | `0.5` | brake pressure noise std, bar (10 N·m at K_b = 20) |
//! | `pressure_bias_bar` | `0.25` | brake pressure bias, bar (5 N·m at K_b = 20) |
//! | `pressure_gain` | `1.0` | brake pressure gain (1.05 = reads 5 % high) |
//! | `accel_noise_mps2` | `0.1` | accelerometer noise std, m/s² |
//! | `accel_bias_mps2` | `0.05` | accelerometer bias, m/s² |
//! | `accel_scale` | `1.0` | accelerometer gain: it reads `accel_scale · true + bias + noise` (−1.0: mounted backwards; 1.15: a scale error). Non-zero, within ±2 |
//! | `accel_stuck_after_s` | none | from this time on (s, ≥ 0) every accelerometer sample repeats the last one taken before it, bit for bit (a frozen signal; the first sample if there is none before) |
//! | `send_accel` | `true` | send `VehicleAccel` at all |
//!
//! `[[wheel]]`: one to four braked wheels, each name at most once.
//!
//! | key | default | meaning |
//! |---|---|---|
//! | `name` | required | `FL`, `FR`, `RL` or `RR` |
//! | `road` | required | a preset name (`dry-asphalt`, `wet-asphalt`, `dry-concrete`, `dry-cobblestone`, `wet-cobblestone`, `snow`, `ice`), an inline Burckhardt table `{ c1 = .., c2 = .., c3 = .., c4 = .. }` (c4 defaults to 0.03), or a Pacejka table `{ model = "pacejka", b = .., c = .., d = .., e = .. }` |
//! | `brake_gain_nm_per_bar` | `20.0` | K_b of this wheel: T_b = K_b·P_b (> 0) |
//! | `rolling_radius_m` | `vehicle.wheel_radius_m` | this wheel's true rolling radius R_true, m (> 0). The plant uses it (free rolling ω = v_g/R_true; slip and torque arm use R_true; the truth CSV's slip is the true slip); the daemon keeps its nominal radius, so a different value is a tyre-size error it does not know about |
//! | `driven` | `false` | the wheel gets the `[drive]` torque |
//! | `speed_scale` | `1.0` | this wheel's speed sensor gain: it reads `speed_scale · ω + bias + noise` (0.9 or 1.1: a wrong tyre size the ECU does not know about; the plant is unchanged). In (0, 2] |
//! | `speed_stuck_after_s` | none | from this time on (s, ≥ 0) this wheel's speed samples repeat the last one taken before it, bit for bit (the first sample if there is none before) |
//!
//! `[drive]`: a traction phase (none by default). While `from_s ≤ t < until_s` every driven
//! wheel gets `torque_nm` of drive torque (a step, no actuator lag): it spins faster than its
//! ground speed, the slip is negative, and the tyre force accelerates the body. The brake is
//! not applied during the phase: unless `controller.kind = "none"`, `until_s` must be at most
//! `controller.brake_start_s` (an overlap is an error). The stop speed only counts from
//! `until_s` on, so a run can start from standstill, drive up to speed and then brake.
//!
//! | key | default | meaning |
//! |---|---|---|
//! | `torque_nm` | required | drive torque per driven wheel, N·m (> 0) |
//! | `from_s` | `0.0` | start of the phase, s (≥ 0) |
//! | `until_s` | required | end of the phase, s (> `from_s`) |
//!
//! `[motion]`: the body's motion beyond the straight, flat road (all constant, default 0).
//!
//! | key | default | meaning |
//! |---|---|---|
//! | `yaw_rate_radps` | `0.0` | yaw rate ψ̇, rad/s, positive turning left (ISO 8855). The left wheels (FL, RL) run on the ground at v − ψ̇·b/2, the right ones (FR, RR) at v + ψ̇·b/2; each wheel's ω and slip are relative to its own ground speed. The truth's `vehicle_speed_mps` stays the centre speed v. Limited to 2v/b, so the inner wheels never run backwards (at standstill the body does not turn); |ψ̇| ≤ 10 |
//! | `grade_percent` | `0.0` | road grade, %, positive uphill (100·tan θ, within ±100): gravity along the road adds −g·sin θ to v' (the normal load stays M·g). Unbraked, the wheels' inertia shares the deceleration: v' = −g·sin θ · M/(M + J/R²) |
//! | `pitch_deg_per_mps2` | `0.0` | body pitch per m/s² of deceleration, degrees (within ±10): pitch = this · (−v'), positive (nose down) while braking. Only the accelerometer sees it: it reads v' + g·sin(θ − pitch), so braking nose-down reads more negative than v' (as on a downhill); on a grade it reads only the tyre forces (gravity along the road is not felt) |
//!
//! `[[road_change]]`: a wheel's road changes once, at a time or at a travelled distance.
//!
//! | key | default | meaning |
//! |---|---|---|
//! | `at_time_s` | — | change at this time, s (exactly one of `at_time_s`, `at_distance_m`) |
//! | `at_distance_m` | — | change once the body has travelled this far, m |
//! | `road` | required | the new road, as for `[[wheel]]` |
//! | `wheels` | all wheels | which wheels change, e.g. `["FL", "RL"]` |
//!
//! `[[fault]]`: faults injected on the bus. A fault is active on every frame cycle whose time t
//! satisfies `start_s ≤ t < start_s + max(duration_s, one sensor period)` (so `duration_s = 0`
//! hits exactly one cycle), repeated every `repeat_every_s` if that is given.
//!
//! | key | default | meaning |
//! |---|---|---|
//! | `kind` | required | `"dropout"`: the targeted messages are not sent (their alive counters keep counting, as for frames lost on the bus, so the receiver sees a counter skip when they return); `"random-gaps"`: like `"dropout"`, in random gaps (below); `"sna"`: the targeted wheel's signals are sent as "signal not available"; `"bad-checksum"`: the checksum byte is corrupted; `"counter-jump"`: the alive counter skips `jump` values (and continues from there); `"burst"`: each frame is sent `copies` times in a row |
//! | `start_s` | required | first active time, s (≥ 0) |
//! | `duration_s` | `0.0` | active span, s (≥ 0) |
//! | `repeat_every_s` | none | repeat the fault with this period, s (> `duration_s`) |
//! | `wheel` | — | target: this wheel's speed message (`WheelSpeedsFront` for FL/FR, `WheelSpeedsRear` for RL/RR; a dropout therefore silences both wheels of that axle). For `"sna"`, the wheel's speed and pressure signals |
//! | `message` | — | target: a message by its DBC name (`WheelSpeedsFront`, `WheelSpeedsRear`, `BrakePressuresFront`, `BrakePressuresRear`, `VehicleAccel`). With neither `wheel` nor `message`, every message is targeted (`"sna"` needs a `wheel`) |
//! | `jump` | `5` | counter-jump: extra counter increments, 1–15 |
//! | `copies` | `3` | burst: times each frame is sent, 2–16 |
//! | `rate_hz` | required for `"random-gaps"` | random-gaps: mean gaps per second (> 0). Gap starts are a Poisson process from `start_s` to the run's `max_duration_s`, seeded from the scenario's `seed` (so `--seed` changes them, reproducibly); overlapping gaps merge. Only for `"random-gaps"` |
//! | `max_duration_s` | required for `"random-gaps"` | random-gaps: longest gap, s (≥ one sensor period). Each gap starts at the first cycle at or after its Poisson time and drops a whole number of cycles, uniform from 1 to ⌊max_duration_s / period⌋, so it lasts from one period to `max_duration_s`. Only for `"random-gaps"`, which takes neither `duration_s` nor `repeat_every_s` |

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use observer::plant::{DEFAULT_ACTUATOR_TAU_S, DEFAULT_MAX_BRAKE_TORQUE_NM};
use observer::{Burckhardt, Pacejka, QuarterVehicle, Surface, Tyre};
use serde::de::{self, Deserializer, MapAccess, Visitor};
use serde::{Deserialize, Serialize};

/// The built-in scenarios: (name, TOML text), in the order `sim-bus list` prints them.
pub const BUILTIN: &[(&str, &str)] = &[
    ("dry-asphalt", include_str!("../scenarios/dry-asphalt.toml")),
    (
        "wet-cobblestone",
        include_str!("../scenarios/wet-cobblestone.toml"),
    ),
    ("wet-asphalt", include_str!("../scenarios/wet-asphalt.toml")),
    (
        "dry-cobblestone",
        include_str!("../scenarios/dry-cobblestone.toml"),
    ),
    (
        "dry-concrete",
        include_str!("../scenarios/dry-concrete.toml"),
    ),
    ("snow", include_str!("../scenarios/snow.toml")),
    ("ice", include_str!("../scenarios/ice.toml")),
    ("road-change", include_str!("../scenarios/road-change.toml")),
    ("split-mu", include_str!("../scenarios/split-mu.toml")),
    ("dropout", include_str!("../scenarios/dropout.toml")),
    ("four-wheel", include_str!("../scenarios/four-wheel.toml")),
    ("gain-error", include_str!("../scenarios/gain-error.toml")),
    ("late-join", include_str!("../scenarios/late-join.toml")),
    ("bus-faults", include_str!("../scenarios/bus-faults.toml")),
    ("ramp", include_str!("../scenarios/ramp.toml")),
];

/// Why a scenario could not be loaded. Every variant names the file (or built-in) it came from.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read scenario file {file}: {error}")]
    Io {
        /// The path as given.
        file: String,
        /// The OS error (shown in the message, so not chained as a source).
        error: std::io::Error,
    },
    /// TOML syntax, an unknown or missing key, or a value out of range. toml's message carries
    /// the line, column and a snippet; the key is named in it.
    #[error("scenario {file}: {error}")]
    Parse {
        /// Where the text came from.
        file: String,
        /// The error with its span (shown in the message, so not chained as a source).
        error: toml::de::Error,
    },
    /// A rule that spans several keys (duplicate wheels, a fault with two targets, ...).
    #[error("scenario {file}: {key}: {reason}")]
    Invalid {
        /// Where the text came from.
        file: String,
        /// The key (path) at fault, e.g. `wheel[1].name`.
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// `--scenario` is neither a built-in name nor a readable file.
    #[error("no built-in scenario named {name:?} and no such file (built in: {known})")]
    Unknown {
        /// What was asked for.
        name: String,
        /// The built-in names, comma-separated.
        known: String,
    },
}

/// A wheel position: the core's corner type, shared with the daemon's config.
pub use observer::Corner as WheelPos;

/// The input messages of `vehicle.dbc` that the simulator sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum MessageName {
    /// 0x1A0, `WheelSpeed_FL`/`_FR`.
    WheelSpeedsFront,
    /// 0x1A1, `WheelSpeed_RL`/`_RR`.
    WheelSpeedsRear,
    /// 0x1B0, `BrakePressure_FL`/`_FR`.
    BrakePressuresFront,
    /// 0x1B1, `BrakePressure_RL`/`_RR`.
    BrakePressuresRear,
    /// 0x1C0, `LongAccel`.
    VehicleAccel,
}

impl MessageName {
    /// Every message, in the order a cycle sends them.
    pub const ALL: [MessageName; 5] = [
        MessageName::WheelSpeedsFront,
        MessageName::WheelSpeedsRear,
        MessageName::BrakePressuresFront,
        MessageName::BrakePressuresRear,
        MessageName::VehicleAccel,
    ];

    /// The DBC message name.
    pub fn name(self) -> &'static str {
        match self {
            MessageName::WheelSpeedsFront => "WheelSpeedsFront",
            MessageName::WheelSpeedsRear => "WheelSpeedsRear",
            MessageName::BrakePressuresFront => "BrakePressuresFront",
            MessageName::BrakePressuresRear => "BrakePressuresRear",
            MessageName::VehicleAccel => "VehicleAccel",
        }
    }

    /// Position in [`Self::ALL`].
    pub fn index(self) -> usize {
        match self {
            MessageName::WheelSpeedsFront => 0,
            MessageName::WheelSpeedsRear => 1,
            MessageName::BrakePressuresFront => 2,
            MessageName::BrakePressuresRear => 3,
            MessageName::VehicleAccel => 4,
        }
    }

    /// The speed message that carries `wheel`.
    pub fn wheel_speeds(wheel: WheelPos) -> Self {
        if wheel.is_front() {
            MessageName::WheelSpeedsFront
        } else {
            MessageName::WheelSpeedsRear
        }
    }

    /// The pressure message that carries `wheel`.
    pub fn brake_pressures(wheel: WheelPos) -> Self {
        if wheel.is_front() {
            MessageName::BrakePressuresFront
        } else {
            MessageName::BrakePressuresRear
        }
    }
}

/// A road surface: a tyre law and a label for humans.
#[derive(Debug, Clone, PartialEq)]
pub struct Road {
    /// The preset name, or `custom-burckhardt` / `custom-pacejka`.
    pub label: String,
    /// The friction law.
    pub tyre: Tyre,
}

impl Road {
    /// A preset.
    pub fn preset(surface: Surface) -> Self {
        Self {
            label: surface.name().to_owned(),
            tyre: surface.into(),
        }
    }
}

/// An inline road table, before it is known whether it is Burckhardt or Pacejka.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RoadTable {
    model: Option<String>,
    c1: Option<f64>,
    c2: Option<f64>,
    c3: Option<f64>,
    c4: Option<f64>,
    b: Option<f64>,
    c: Option<f64>,
    d: Option<f64>,
    e: Option<f64>,
}

impl RoadTable {
    fn into_road(self) -> Result<Road, String> {
        let model = self.model.as_deref().unwrap_or("burckhardt");
        let (label, tyre) = match model {
            "burckhardt" => {
                if self.b.or(self.c).or(self.d).or(self.e).is_some() {
                    return Err("road: b, c, d, e belong to model = \"pacejka\"".to_owned());
                }
                let need = |key: &str, v: Option<f64>| {
                    v.ok_or_else(|| {
                        format!("road: missing field `{key}` (Burckhardt needs c1, c2, c3)")
                    })
                };
                let tyre = Tyre::Burckhardt(Burckhardt {
                    c1: need("c1", self.c1)?,
                    c2: need("c2", self.c2)?,
                    c3: need("c3", self.c3)?,
                    c4: self.c4.unwrap_or(observer::tyre::DEFAULT_C4),
                });
                ("custom-burckhardt", tyre)
            }
            "pacejka" => {
                if self.c1.or(self.c2).or(self.c3).or(self.c4).is_some() {
                    return Err(
                        "road: c1..c4 belong to Burckhardt, not model = \"pacejka\"".to_owned()
                    );
                }
                let need = |key: &str, v: Option<f64>| {
                    v.ok_or_else(|| {
                        format!("road: missing field `{key}` (Pacejka needs b, c, d, e)")
                    })
                };
                let tyre = Tyre::Pacejka(Pacejka {
                    b: need("b", self.b)?,
                    c: need("c", self.c)?,
                    d: need("d", self.d)?,
                    e: need("e", self.e)?,
                });
                ("custom-pacejka", tyre)
            }
            other => {
                return Err(format!(
                    "road: unknown model {other:?} (expected \"burckhardt\" or \"pacejka\")"
                ));
            }
        };
        tyre.validate().map_err(|e| format!("road: {e}"))?;
        Ok(Road {
            label: label.to_owned(),
            tyre,
        })
    }
}

impl<'de> Deserialize<'de> for Road {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct RoadVisitor;

        impl<'de> Visitor<'de> for RoadVisitor {
            type Value = Road;

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a road preset name or an inline { c1, c2, c3, c4 } table")
            }

            fn visit_str<E: de::Error>(self, name: &str) -> Result<Road, E> {
                Surface::from_str(name)
                    .map(Road::preset)
                    .map_err(|e| E::custom(format!("road: {e}")))
            }

            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Road, A::Error> {
                let table = RoadTable::deserialize(de::value::MapAccessDeserializer::new(map))?;
                table.into_road().map_err(de::Error::custom)
            }
        }

        deserializer.deserialize_any(RoadVisitor)
    }
}

// Range checks run inside deserialisation, so toml reports them with the value's span.
fn check<'de, D: Deserializer<'de>>(
    d: D,
    key: &str,
    rule: &str,
    ok: impl Fn(f64) -> bool,
) -> Result<f64, D::Error> {
    let value = f64::deserialize(d)?;
    if value.is_finite() && ok(value) {
        Ok(value)
    } else {
        Err(de::Error::custom(format!(
            "{key} must be {rule}, got {value}"
        )))
    }
}

macro_rules! checked {
    ($fn_name:ident, $key:literal, $rule:literal, $ok:expr) => {
        fn $fn_name<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
            check(d, $key, $rule, $ok)
        }
    };
}

checked!(
    initial_speed,
    "initial_speed_mps",
    "non-negative and at most 300 (and positive without a [drive] phase)",
    |v| (0.0..=300.0).contains(&v)
);
checked!(stop_speed, "stop_speed_mps", "non-negative", |v| v >= 0.0);
checked!(tail, "tail_s", "non-negative", |v| v >= 0.0);
checked!(max_duration, "max_duration_s", "positive", |v| v > 0.0);
checked!(
    plant_rate,
    "plant_rate_hz",
    "between 100 and 1000000",
    |v| (100.0..=1e6).contains(&v)
);
checked!(mass, "mass_kg", "positive", |v| v > 0.0);
checked!(inertia, "wheel_inertia_kgm2", "positive", |v| v > 0.0);
checked!(radius, "wheel_radius_m", "positive", |v| v > 0.0);
checked!(gravity, "gravity_mps2", "positive", |v| v > 0.0);
checked!(actuator_tau, "actuator_tau_s", "positive", |v| v > 0.0);
checked!(target_slip, "target_slip", "in (0, 1)", |v| v > 0.0
    && v < 1.0);
checked!(max_torque, "max_torque_nm", "positive", |v| v > 0.0);
checked!(brake_start, "brake_start_s", "non-negative", |v| v >= 0.0);
checked!(ramp_rate, "ramp_rate_nm_per_s", "positive", |v| v > 0.0);
checked!(ramp_max, "ramp_max_torque_nm", "positive", |v| v > 0.0);
checked!(sensor_rate, "rate_hz", "between 1 and 1000", |v| (1.0
    ..=1000.0)
    .contains(&v));
checked!(ws_noise, "wheel_speed_noise_radps", "non-negative", |v| v
    >= 0.0);
checked!(ws_bias, "wheel_speed_bias_radps", "finite", |_| true);
checked!(p_bias, "pressure_bias_bar", "finite", |_| true);
checked!(a_bias, "accel_bias_mps2", "finite", |_| true);
checked!(p_noise, "pressure_noise_bar", "non-negative", |v| v >= 0.0);
checked!(p_gain, "pressure_gain", "positive", |v| v > 0.0);
checked!(a_noise, "accel_noise_mps2", "non-negative", |v| v >= 0.0);
checked!(a_scale, "accel_scale", "non-zero and within ±2", |v| v
    != 0.0
    && v.abs() <= 2.0);
checked!(ws_scale, "speed_scale", "in (0, 2]", |v| v > 0.0
    && v <= 2.0);
checked!(brake_gain, "brake_gain_nm_per_bar", "positive", |v| v > 0.0);
checked!(start, "start_s", "non-negative", |v| v >= 0.0);
checked!(duration, "duration_s", "non-negative", |v| v >= 0.0);
checked!(at_time, "at_time_s", "non-negative", |v| v >= 0.0);
checked!(at_distance, "at_distance_m", "non-negative", |v| v >= 0.0);
checked!(track_width, "track_width_m", "positive", |v| v > 0.0);
checked!(drive_torque, "torque_nm", "positive", |v| v > 0.0);
checked!(drive_from, "from_s", "non-negative", |v| v >= 0.0);
checked!(drive_until, "until_s", "positive", |v| v > 0.0);
checked!(yaw_rate, "yaw_rate_radps", "within ±10", |v| v.abs()
    <= 10.0);
checked!(grade, "grade_percent", "within ±100", |v| v.abs() <= 100.0);
checked!(pitch, "pitch_deg_per_mps2", "within ±10", |v| v.abs()
    <= 10.0);

fn opt_rolling_radius<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    check(d, "rolling_radius_m", "positive", |v| v > 0.0).map(Some)
}
fn opt_accel_stuck<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    check(d, "accel_stuck_after_s", "non-negative", |v| v >= 0.0).map(Some)
}
fn opt_speed_stuck<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    check(d, "speed_stuck_after_s", "non-negative", |v| v >= 0.0).map(Some)
}
fn opt_gap_rate<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    check(d, "rate_hz", "positive", |v| v > 0.0).map(Some)
}
fn opt_gap_max<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    check(d, "max_duration_s", "positive", |v| v > 0.0).map(Some)
}

fn opt_at_time<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    at_time(d).map(Some)
}
fn opt_at_distance<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    at_distance(d).map(Some)
}
fn opt_repeat<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    check(d, "repeat_every_s", "positive", |v| v > 0.0).map(Some)
}
fn jump<'de, D: Deserializer<'de>>(d: D) -> Result<u8, D::Error> {
    let v = u8::deserialize(d)?;
    if (1..=15).contains(&v) {
        Ok(v)
    } else {
        Err(de::Error::custom(format!("jump must be 1..=15, got {v}")))
    }
}
fn copies<'de, D: Deserializer<'de>>(d: D) -> Result<u8, D::Error> {
    let v = u8::deserialize(d)?;
    if (2..=16).contains(&v) {
        Ok(v)
    } else {
        Err(de::Error::custom(format!("copies must be 2..=16, got {v}")))
    }
}

fn default_max_duration() -> f64 {
    120.0
}
fn default_plant_rate() -> f64 {
    1000.0
}

/// A validated scenario.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Scenario name.
    pub name: String,
    /// One line for `sim-bus list`.
    #[serde(default)]
    pub description: String,
    /// Body speed at t = 0, m/s.
    #[serde(deserialize_with = "initial_speed")]
    pub initial_speed_mps: f64,
    /// Seed of the sensor noise streams.
    pub seed: u64,
    /// The run ends once the body is slower than this, m/s.
    #[serde(deserialize_with = "stop_speed")]
    pub stop_speed_mps: f64,
    /// Extra simulated time after the stop speed is crossed, s.
    #[serde(default, deserialize_with = "tail")]
    pub tail_s: f64,
    /// Hard end of the run, s.
    #[serde(default = "default_max_duration", deserialize_with = "max_duration")]
    pub max_duration_s: f64,
    /// Plant and ABS rate, Hz (RK4 step = 1/rate).
    #[serde(default = "default_plant_rate", deserialize_with = "plant_rate")]
    pub plant_rate_hz: f64,
    /// The quarter vehicle and actuator.
    #[serde(default)]
    pub vehicle: VehicleSpec,
    /// The brake command.
    #[serde(default)]
    pub controller: ControllerSpec,
    /// Sensor error models and rate.
    #[serde(default)]
    pub sensors: SensorSpec,
    /// The braked wheels.
    #[serde(rename = "wheel")]
    pub wheels: Vec<WheelSpec>,
    /// Road changes.
    #[serde(default, rename = "road_change")]
    pub road_changes: Vec<RoadChange>,
    /// Injected bus faults.
    #[serde(default, rename = "fault")]
    pub faults: Vec<Fault>,
    /// A traction phase on the driven wheels.
    #[serde(default)]
    pub drive: Option<DriveSpec>,
    /// Yaw rate, grade and pitch.
    #[serde(default)]
    pub motion: MotionSpec,
}

/// `[vehicle]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleSpec {
    /// M, kg.
    #[serde(default = "table_one_mass", deserialize_with = "mass")]
    pub mass_kg: f64,
    /// J, kg·m².
    #[serde(default = "table_one_inertia", deserialize_with = "inertia")]
    pub wheel_inertia_kgm2: f64,
    /// R, m.
    #[serde(default = "table_one_radius", deserialize_with = "radius")]
    pub wheel_radius_m: f64,
    /// g, m/s².
    #[serde(default = "table_one_gravity", deserialize_with = "gravity")]
    pub gravity_mps2: f64,
    /// Brake actuator time constant, s.
    #[serde(default = "default_tau", deserialize_with = "actuator_tau")]
    pub actuator_tau_s: f64,
    /// Track width b, m.
    #[serde(default = "default_track_width", deserialize_with = "track_width")]
    pub track_width_m: f64,
}

/// Default track width, m.
pub const DEFAULT_TRACK_WIDTH_M: f64 = 1.5;

fn default_track_width() -> f64 {
    DEFAULT_TRACK_WIDTH_M
}

fn table_one_mass() -> f64 {
    QuarterVehicle::default().mass_kg
}
fn table_one_inertia() -> f64 {
    QuarterVehicle::default().wheel_inertia_kgm2
}
fn table_one_radius() -> f64 {
    QuarterVehicle::default().wheel_radius_m
}
fn table_one_gravity() -> f64 {
    QuarterVehicle::default().gravity_mps2
}
fn default_tau() -> f64 {
    DEFAULT_ACTUATOR_TAU_S
}

impl Default for VehicleSpec {
    fn default() -> Self {
        let q = QuarterVehicle::default();
        Self {
            mass_kg: q.mass_kg,
            wheel_inertia_kgm2: q.wheel_inertia_kgm2,
            wheel_radius_m: q.wheel_radius_m,
            gravity_mps2: q.gravity_mps2,
            actuator_tau_s: DEFAULT_ACTUATOR_TAU_S,
            track_width_m: DEFAULT_TRACK_WIDTH_M,
        }
    }
}

impl VehicleSpec {
    /// The core's quarter-vehicle parameters.
    pub fn quarter_vehicle(&self) -> QuarterVehicle {
        QuarterVehicle {
            mass_kg: self.mass_kg,
            wheel_inertia_kgm2: self.wheel_inertia_kgm2,
            wheel_radius_m: self.wheel_radius_m,
            gravity_mps2: self.gravity_mps2,
        }
    }
}

/// How the brake is commanded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// Bang-bang ABS on the true slip.
    #[default]
    Abs,
    /// Open-loop torque ramp, then hold.
    Ramp,
    /// No braking.
    None,
}

/// `[controller]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// Which controller.
    #[serde(default)]
    pub kind: ControllerKind,
    /// ABS slip target.
    #[serde(default = "default_target_slip", deserialize_with = "target_slip")]
    pub target_slip: f64,
    /// ABS torque below the target, N·m.
    #[serde(default = "default_max_torque", deserialize_with = "max_torque")]
    pub max_torque_nm: f64,
    /// Braking starts here, s.
    #[serde(default, deserialize_with = "brake_start")]
    pub brake_start_s: f64,
    /// Ramp slope, N·m/s.
    #[serde(default = "default_ramp_rate", deserialize_with = "ramp_rate")]
    pub ramp_rate_nm_per_s: f64,
    /// Ramp hold level, N·m.
    #[serde(default = "default_ramp_max", deserialize_with = "ramp_max")]
    pub ramp_max_torque_nm: f64,
}

fn default_target_slip() -> f64 {
    0.2
}
fn default_max_torque() -> f64 {
    DEFAULT_MAX_BRAKE_TORQUE_NM
}
fn default_ramp_rate() -> f64 {
    1000.0
}
fn default_ramp_max() -> f64 {
    600.0
}

impl Default for ControllerSpec {
    fn default() -> Self {
        Self {
            kind: ControllerKind::Abs,
            target_slip: default_target_slip(),
            max_torque_nm: default_max_torque(),
            brake_start_s: 0.0,
            ramp_rate_nm_per_s: default_ramp_rate(),
            ramp_max_torque_nm: default_ramp_max(),
        }
    }
}

/// `[sensors]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Rate of every message, Hz.
    #[serde(default = "default_rate", deserialize_with = "sensor_rate")]
    pub rate_hz: f64,
    /// Wheel speed noise std, rad/s.
    #[serde(default = "default_ws_noise", deserialize_with = "ws_noise")]
    pub wheel_speed_noise_radps: f64,
    /// Wheel speed bias, rad/s.
    #[serde(default, deserialize_with = "ws_bias")]
    pub wheel_speed_bias_radps: f64,
    /// Pressure noise std, bar.
    #[serde(default = "default_p_noise", deserialize_with = "p_noise")]
    pub pressure_noise_bar: f64,
    /// Pressure bias, bar.
    #[serde(default = "default_p_bias", deserialize_with = "p_bias")]
    pub pressure_bias_bar: f64,
    /// Pressure gain.
    #[serde(default = "one", deserialize_with = "p_gain")]
    pub pressure_gain: f64,
    /// Accelerometer noise std, m/s².
    #[serde(default = "default_a_noise", deserialize_with = "a_noise")]
    pub accel_noise_mps2: f64,
    /// Accelerometer bias, m/s².
    #[serde(default = "default_a_bias", deserialize_with = "a_bias")]
    pub accel_bias_mps2: f64,
    /// Accelerometer gain (−1: mounted backwards).
    #[serde(default = "one", deserialize_with = "a_scale")]
    pub accel_scale: f64,
    /// From this time on, s, the accelerometer repeats its last earlier sample.
    #[serde(default, deserialize_with = "opt_accel_stuck")]
    pub accel_stuck_after_s: Option<f64>,
    /// Whether `VehicleAccel` is sent.
    #[serde(default = "yes")]
    pub send_accel: bool,
}

fn default_rate() -> f64 {
    100.0
}
fn default_ws_noise() -> f64 {
    0.1
}
fn default_p_noise() -> f64 {
    0.5
}
fn default_p_bias() -> f64 {
    0.25
}
fn one() -> f64 {
    1.0
}
fn default_a_noise() -> f64 {
    0.1
}
fn default_a_bias() -> f64 {
    0.05
}
fn yes() -> bool {
    true
}

impl Default for SensorSpec {
    fn default() -> Self {
        Self {
            rate_hz: default_rate(),
            wheel_speed_noise_radps: default_ws_noise(),
            wheel_speed_bias_radps: 0.0,
            pressure_noise_bar: default_p_noise(),
            pressure_bias_bar: default_p_bias(),
            pressure_gain: 1.0,
            accel_noise_mps2: default_a_noise(),
            accel_bias_mps2: default_a_bias(),
            accel_scale: 1.0,
            accel_stuck_after_s: None,
            send_accel: true,
        }
    }
}

impl SensorSpec {
    /// Perfect sensors at the same rate (for tests that compare frames with the truth).
    pub fn exact(self) -> Self {
        Self {
            wheel_speed_noise_radps: 0.0,
            wheel_speed_bias_radps: 0.0,
            pressure_noise_bar: 0.0,
            pressure_bias_bar: 0.0,
            pressure_gain: 1.0,
            accel_noise_mps2: 0.0,
            accel_bias_mps2: 0.0,
            accel_scale: 1.0,
            accel_stuck_after_s: None,
            ..self
        }
    }
}

/// `[[wheel]]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelSpec {
    /// Position.
    pub name: WheelPos,
    /// Road at t = 0.
    pub road: Road,
    /// K_b, N·m/bar.
    #[serde(default = "default_brake_gain", deserialize_with = "brake_gain")]
    pub brake_gain_nm_per_bar: f64,
    /// True rolling radius, m (`None`: the vehicle's `wheel_radius_m`).
    #[serde(default, deserialize_with = "opt_rolling_radius")]
    pub rolling_radius_m: Option<f64>,
    /// Whether the `[drive]` torque acts on this wheel.
    #[serde(default)]
    pub driven: bool,
    /// Speed sensor gain (a tyre-size error the ECU does not know about).
    #[serde(default = "one", deserialize_with = "ws_scale")]
    pub speed_scale: f64,
    /// From this time on, s, the speed sensor repeats its last earlier sample.
    #[serde(default, deserialize_with = "opt_speed_stuck")]
    pub speed_stuck_after_s: Option<f64>,
}

impl WheelSpec {
    /// The true rolling radius on `vehicle`, m.
    pub fn rolling_radius(&self, vehicle: &VehicleSpec) -> f64 {
        self.rolling_radius_m.unwrap_or(vehicle.wheel_radius_m)
    }
}

/// `[drive]`: a traction phase.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveSpec {
    /// Drive torque per driven wheel, N·m.
    #[serde(deserialize_with = "drive_torque")]
    pub torque_nm: f64,
    /// Start of the phase, s.
    #[serde(default, deserialize_with = "drive_from")]
    pub from_s: f64,
    /// End of the phase, s.
    #[serde(deserialize_with = "drive_until")]
    pub until_s: f64,
}

impl DriveSpec {
    /// Whether the phase is on at `t_s`.
    pub fn active_at(&self, t_s: f64) -> bool {
        (self.from_s..self.until_s).contains(&t_s)
    }
}

/// `[motion]`: constant yaw rate, grade and pitch gain.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionSpec {
    /// ψ̇, rad/s, positive turning left.
    #[serde(default, deserialize_with = "yaw_rate")]
    pub yaw_rate_radps: f64,
    /// Grade, %, positive uphill.
    #[serde(default, deserialize_with = "grade")]
    pub grade_percent: f64,
    /// Pitch per unit deceleration, degrees per m/s².
    #[serde(default, deserialize_with = "pitch")]
    pub pitch_deg_per_mps2: f64,
}

impl MotionSpec {
    /// Grade angle θ = atan(grade_percent / 100), rad.
    pub fn grade_rad(&self) -> f64 {
        (self.grade_percent / 100.0).atan()
    }

    /// Pitch gain, rad per m/s².
    pub fn pitch_rad_per_mps2(&self) -> f64 {
        self.pitch_deg_per_mps2.to_radians()
    }
}

/// Default brake gain K_b, N·m/bar.
pub const DEFAULT_BRAKE_GAIN_NM_PER_BAR: f64 = 20.0;

fn default_brake_gain() -> f64 {
    DEFAULT_BRAKE_GAIN_NM_PER_BAR
}

/// When a road change happens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ChangeTrigger {
    /// At this simulated time, s.
    Time(f64),
    /// Once the body has travelled this far, m.
    Distance(f64),
}

/// `[[road_change]]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoadChange {
    /// Change time, s.
    #[serde(default, deserialize_with = "opt_at_time")]
    pub at_time_s: Option<f64>,
    /// Change distance, m.
    #[serde(default, deserialize_with = "opt_at_distance")]
    pub at_distance_m: Option<f64>,
    /// The new road.
    pub road: Road,
    /// Wheels that change (`None`: all).
    #[serde(default)]
    pub wheels: Option<Vec<WheelPos>>,
}

impl RoadChange {
    /// The trigger (validated to be exactly one of time or distance).
    pub fn trigger(&self) -> ChangeTrigger {
        match (self.at_time_s, self.at_distance_m) {
            (Some(t), _) => ChangeTrigger::Time(t),
            (None, Some(d)) => ChangeTrigger::Distance(d),
            (None, None) => ChangeTrigger::Time(0.0),
        }
    }

    /// Whether this change applies to `wheel`.
    pub fn applies_to(&self, wheel: WheelPos) -> bool {
        self.wheels.as_ref().is_none_or(|w| w.contains(&wheel))
    }
}

/// What a fault does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// Frames are not sent.
    Dropout,
    /// Frames are not sent, in seeded random gaps (as USB CAN loggers lose them).
    RandomGaps,
    /// A wheel's signals are sent as "signal not available".
    Sna,
    /// The checksum is wrong.
    BadChecksum,
    /// The alive counter skips.
    CounterJump,
    /// Each frame is sent several times.
    Burst,
}

/// `[[fault]]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// What happens.
    pub kind: FaultKind,
    /// First active time, s.
    #[serde(deserialize_with = "start")]
    pub start_s: f64,
    /// Active span, s (at least one cycle).
    #[serde(default, deserialize_with = "duration")]
    pub duration_s: f64,
    /// Repetition period, s.
    #[serde(default, deserialize_with = "opt_repeat")]
    pub repeat_every_s: Option<f64>,
    /// Target wheel.
    #[serde(default)]
    pub wheel: Option<WheelPos>,
    /// Target message.
    #[serde(default)]
    pub message: Option<MessageName>,
    /// Counter-jump size.
    #[serde(default = "default_jump", deserialize_with = "jump")]
    pub jump: u8,
    /// Burst size.
    #[serde(default = "default_copies", deserialize_with = "copies")]
    pub copies: u8,
    /// Random gaps: mean gaps per second.
    #[serde(default, deserialize_with = "opt_gap_rate")]
    pub rate_hz: Option<f64>,
    /// Random gaps: longest gap, s.
    #[serde(default, deserialize_with = "opt_gap_max")]
    pub max_duration_s: Option<f64>,
}

fn default_jump() -> u8 {
    5
}
fn default_copies() -> u8 {
    3
}

impl Fault {
    /// Whether the fault acts on `message` at all.
    pub fn targets(&self, message: MessageName) -> bool {
        match (self.kind, self.wheel, self.message) {
            (FaultKind::Sna, Some(w), _) => {
                message == MessageName::wheel_speeds(w)
                    || message == MessageName::brake_pressures(w)
            }
            (_, Some(w), _) => message == MessageName::wheel_speeds(w),
            (_, None, Some(m)) => message == m,
            (_, None, None) => true,
        }
    }

    /// Whether the fault is active at `t_us` (µs since the start of the run), given the
    /// cycle length `period_us`. Not for `"random-gaps"`, whose windows are
    /// [`Self::random_gaps`].
    pub fn active_at(&self, t_us: u64, period_us: u64) -> bool {
        let start_us = seconds_to_us(self.start_s);
        let Some(since) = t_us.checked_sub(start_us) else {
            return false;
        };
        let span_us = seconds_to_us(self.duration_s).max(period_us);
        let phase = match self.repeat_every_s {
            Some(period) => since % seconds_to_us(period).max(1),
            None => since,
        };
        phase < span_us
    }
}

impl Fault {
    /// The gaps of a `"random-gaps"` fault, as `[start, end)` windows in µs since the start
    /// of the run, in order of their start (they may overlap), generated lazily. Gap starts
    /// are a Poisson process of rate `rate_hz` from `start_s` on, drawn from `seed` on a
    /// stream of this fault's own (`index` is its place in the scenario's faults); each gap
    /// starts at the first cycle at or after its time and covers a whole number of cycles,
    /// uniform from 1 to ⌊max_duration_s / period⌋. `None` for other kinds.
    pub fn random_gaps(&self, seed: u64, index: usize, period_us: u64) -> Option<RandomGaps> {
        use rand::SeedableRng;
        let (FaultKind::RandomGaps, Some(rate_hz), Some(max_s)) =
            (self.kind, self.rate_hz, self.max_duration_s)
        else {
            return None;
        };
        let period_us = period_us.max(1);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(RANDOM_GAPS_STREAM.saturating_add(index as u64));
        Some(RandomGaps {
            rng,
            rate_hz,
            period_us,
            max_cycles: (seconds_to_us(max_s) / period_us).max(1),
            t_s: self.start_s,
        })
    }
}

/// The gap windows of a `"random-gaps"` fault, `[start, end)` in µs (see
/// [`Fault::random_gaps`]). Ends when the times no longer fit in a `u64`.
#[derive(Debug, Clone)]
pub struct RandomGaps {
    rng: rand_chacha::ChaCha8Rng,
    rate_hz: f64,
    period_us: u64,
    max_cycles: u64,
    t_s: f64,
}

impl Iterator for RandomGaps {
    type Item = (u64, u64);

    fn next(&mut self) -> Option<(u64, u64)> {
        use rand::Rng;
        // Exponential inter-arrival time; 1 − u is in (0, 1], so the log is finite.
        let u: f64 = self.rng.r#gen();
        self.t_s += -(1.0 - u).ln() / self.rate_hz;
        if !self.t_s.is_finite() || self.t_s * 1e6 >= u64::MAX as f64 / 2.0 {
            return None;
        }
        let start_us = seconds_to_us(self.t_s)
            .div_ceil(self.period_us)
            .max(1)
            .checked_mul(self.period_us)?;
        let cycles = self.rng.gen_range(1..=self.max_cycles);
        let end_us = start_us.checked_add(cycles.checked_mul(self.period_us)?)?;
        Some((start_us, end_us))
    }
}

/// Whether the cycles of a `"random-gaps"` fault fall in a gap, asked at increasing times.
#[derive(Debug, Clone)]
pub(crate) struct GapState {
    gaps: RandomGaps,
    pending: Option<(u64, u64)>,
    /// The latest end of the gaps that started at or before the last time asked.
    end_us: u64,
}

impl GapState {
    pub(crate) fn new(mut gaps: RandomGaps) -> Self {
        let pending = gaps.next();
        Self {
            gaps,
            pending,
            end_us: 0,
        }
    }

    /// Whether `t_us` is in a gap. `t_us` must not decrease from one call to the next.
    pub(crate) fn in_gap(&mut self, t_us: u64) -> bool {
        while let Some((_, end)) = self.pending.filter(|(start, _)| *start <= t_us) {
            self.end_us = self.end_us.max(end);
            self.pending = self.gaps.next();
        }
        t_us < self.end_us
    }
}

/// First noise stream of the random-gaps faults (the sensors use 1–9).
const RANDOM_GAPS_STREAM: u64 = 100;

/// Seconds to whole microseconds (inputs are validated finite and non-negative).
pub(crate) fn seconds_to_us(s: f64) -> u64 {
    (s * 1e6).round().max(0.0) as u64
}

impl Scenario {
    /// Parses and validates scenario text; `file` names the source in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ScenarioError> {
        let scenario: Scenario = toml::from_str(text).map_err(|error| ScenarioError::Parse {
            file: file.to_owned(),
            error,
        })?;
        scenario.validate(file)?;
        Ok(scenario)
    }

    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|error| ScenarioError::Io {
            file: file.clone(),
            error,
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// A built-in scenario by name, `None` if there is none of that name.
    pub fn builtin(name: &str) -> Option<Result<Self, ScenarioError>> {
        BUILTIN
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(n, text)| Self::from_toml_str(text, &format!("built-in:{n}")))
    }

    /// A built-in name, else a file path.
    pub fn resolve(name_or_path: &str) -> Result<Self, ScenarioError> {
        if let Some(result) = Self::builtin(name_or_path) {
            return result;
        }
        let path = Path::new(name_or_path);
        if path.exists() {
            return Self::load(path);
        }
        Err(ScenarioError::Unknown {
            name: name_or_path.to_owned(),
            known: BUILTIN
                .iter()
                .map(|(n, _)| *n)
                .collect::<Vec<_>>()
                .join(", "),
        })
    }

    /// Simulated seconds per plant step.
    pub fn plant_step_s(&self) -> f64 {
        1.0 / self.plant_rate_hz
    }

    /// Plant steps per sensor sample.
    pub fn steps_per_sample(&self) -> u32 {
        // Validated to be a whole number.
        (self.plant_rate_hz / self.sensors.rate_hz).round() as u32
    }

    /// Sensor period in microseconds.
    pub fn sample_period_us(&self) -> u64 {
        (1e6 / self.sensors.rate_hz).round() as u64
    }

    /// The wheel positions present, in DBC order.
    pub fn wheel_positions(&self) -> Vec<WheelPos> {
        let mut w: Vec<WheelPos> = self.wheels.iter().map(|w| w.name).collect();
        w.sort();
        w
    }

    fn validate(&self, file: &str) -> Result<(), ScenarioError> {
        let invalid = |key: String, reason: String| ScenarioError::Invalid {
            file: file.to_owned(),
            key,
            reason,
        };
        if self.name.trim().is_empty() {
            return Err(invalid("name".into(), "must not be empty".into()));
        }
        if self.drive.is_none() && self.initial_speed_mps <= 0.0 {
            return Err(invalid(
                "initial_speed_mps".into(),
                "must be positive without a [drive] phase".into(),
            ));
        }
        if self.drive.is_none() && self.stop_speed_mps >= self.initial_speed_mps {
            return Err(invalid(
                "stop_speed_mps".into(),
                format!(
                    "must be below initial_speed_mps ({} >= {})",
                    self.stop_speed_mps, self.initial_speed_mps
                ),
            ));
        }
        let rate_ratio = self.plant_rate_hz / self.sensors.rate_hz;
        if (rate_ratio - rate_ratio.round()).abs() > 1e-9 || rate_ratio < 1.0 {
            return Err(invalid(
                "plant_rate_hz".into(),
                format!(
                    "must be a whole multiple of sensors.rate_hz ({} / {})",
                    self.plant_rate_hz, self.sensors.rate_hz
                ),
            ));
        }
        let period_us = 1e6 / self.sensors.rate_hz;
        if (period_us - period_us.round()).abs() > 1e-6 {
            return Err(invalid(
                "sensors.rate_hz".into(),
                format!("must give a whole number of microseconds per sample, got {period_us}"),
            ));
        }
        if self.wheels.is_empty() || self.wheels.len() > 4 {
            return Err(invalid(
                "wheel".into(),
                format!(
                    "need one to four [[wheel]] tables, found {}",
                    self.wheels.len()
                ),
            ));
        }
        for (i, w) in self.wheels.iter().enumerate() {
            if self.wheels.iter().take(i).any(|o| o.name == w.name) {
                return Err(invalid(
                    format!("wheel[{i}].name"),
                    format!("wheel {} appears twice", w.name),
                ));
            }
        }
        let present = |p: WheelPos| self.wheels.iter().any(|w| w.name == p);
        let driven = self.wheels.iter().position(|w| w.driven);
        match (&self.drive, driven) {
            (Some(_), None) => {
                return Err(invalid(
                    "drive".into(),
                    "no [[wheel]] has driven = true".into(),
                ));
            }
            (None, Some(i)) => {
                return Err(invalid(
                    format!("wheel[{i}].driven"),
                    "a driven wheel needs a [drive] table".into(),
                ));
            }
            (Some(drive), Some(_)) => {
                if drive.until_s <= drive.from_s {
                    return Err(invalid(
                        "drive.until_s".into(),
                        format!(
                            "must be after drive.from_s ({} <= {})",
                            drive.until_s, drive.from_s
                        ),
                    ));
                }
                let brake_s = self.controller.brake_start_s;
                if self.controller.kind != ControllerKind::None && drive.until_s > brake_s {
                    return Err(invalid(
                        "drive.until_s".into(),
                        format!(
                            "the drive phase must end by controller.brake_start_s \
                             ({} > {brake_s}): the brake is not applied while driving",
                            drive.until_s
                        ),
                    ));
                }
            }
            (None, None) => {}
        }
        for (i, change) in self.road_changes.iter().enumerate() {
            if change.at_time_s.is_some() == change.at_distance_m.is_some() {
                return Err(invalid(
                    format!("road_change[{i}]"),
                    "needs exactly one of at_time_s and at_distance_m".into(),
                ));
            }
            for w in change.wheels.iter().flatten() {
                if !present(*w) {
                    return Err(invalid(
                        format!("road_change[{i}].wheels"),
                        format!("wheel {w} is not in the scenario"),
                    ));
                }
            }
        }
        for (i, fault) in self.faults.iter().enumerate() {
            if fault.wheel.is_some() && fault.message.is_some() {
                return Err(invalid(
                    format!("fault[{i}]"),
                    "give either wheel or message, not both".into(),
                ));
            }
            if let Some(w) = fault.wheel {
                if !present(w) {
                    return Err(invalid(
                        format!("fault[{i}].wheel"),
                        format!("wheel {w} is not in the scenario"),
                    ));
                }
            }
            if fault.kind == FaultKind::Sna && fault.wheel.is_none() {
                return Err(invalid(
                    format!("fault[{i}].wheel"),
                    "an \"sna\" fault needs a wheel".into(),
                ));
            }
            let gaps = fault.kind == FaultKind::RandomGaps;
            for (key, given) in [
                ("rate_hz", fault.rate_hz.is_some()),
                ("max_duration_s", fault.max_duration_s.is_some()),
            ] {
                if gaps && !given {
                    return Err(invalid(
                        format!("fault[{i}].{key}"),
                        "a \"random-gaps\" fault needs rate_hz and max_duration_s".into(),
                    ));
                }
                if !gaps && given {
                    return Err(invalid(
                        format!("fault[{i}].{key}"),
                        "only a \"random-gaps\" fault takes rate_hz and max_duration_s".into(),
                    ));
                }
            }
            if gaps {
                if fault.duration_s != 0.0 || fault.repeat_every_s.is_some() {
                    return Err(invalid(
                        format!("fault[{i}]"),
                        "a \"random-gaps\" fault takes no duration_s or repeat_every_s \
                         (its gaps come from rate_hz and max_duration_s)"
                            .into(),
                    ));
                }
                let max_s = fault.max_duration_s.unwrap_or(0.0);
                let period_s = 1.0 / self.sensors.rate_hz;
                if seconds_to_us(max_s) < self.sample_period_us() {
                    return Err(invalid(
                        format!("fault[{i}].max_duration_s"),
                        format!("must be at least one sensor period ({max_s} < {period_s})"),
                    ));
                }
            }
            if let Some(period) = fault.repeat_every_s {
                if period <= fault.duration_s {
                    return Err(invalid(
                        format!("fault[{i}].repeat_every_s"),
                        format!("must exceed duration_s ({period} <= {})", fault.duration_s),
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
name = "t"
initial_speed_mps = 20.0
seed = 1
stop_speed_mps = 1.0
[[wheel]]
name = "FL"
road = "dry-asphalt"
"#;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_toml_str(text, "test.toml")
    }

    fn error(text: &str) -> String {
        match parse(text) {
            Ok(s) => panic!("expected an error, parsed {s:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn minimal_file_gets_the_documented_defaults() {
        let s = parse(MINIMAL).unwrap();
        assert_eq!(s.vehicle, VehicleSpec::default());
        assert_eq!(s.vehicle.quarter_vehicle(), QuarterVehicle::default());
        assert_eq!(s.controller, ControllerSpec::default());
        assert_eq!(s.controller.target_slip, 0.2);
        assert_eq!(s.sensors.rate_hz, 100.0);
        assert_eq!(s.sensors.wheel_speed_noise_radps, 0.1);
        assert_eq!(s.sensors.pressure_noise_bar, 0.5);
        assert_eq!(s.sensors.pressure_bias_bar, 0.25);
        assert_eq!(s.sensors.accel_noise_mps2, 0.1);
        assert_eq!(s.sensors.accel_bias_mps2, 0.05);
        assert_eq!(s.wheels[0].brake_gain_nm_per_bar, 20.0);
        assert_eq!(s.steps_per_sample(), 10);
        assert_eq!(s.sample_period_us(), 10_000);
        assert_eq!(s.wheels[0].road, Road::preset(Surface::DryAsphalt));
    }

    #[test]
    fn every_builtin_parses_and_is_named_after_its_file() {
        for (name, text) in BUILTIN {
            let s = Scenario::from_toml_str(text, name).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(&s.name, name);
            assert!(!s.description.is_empty(), "{name} has no description");
        }
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
        let mut on_disk: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
            .collect();
        on_disk.sort();
        let mut built_in: Vec<String> = BUILTIN.iter().map(|(n, _)| (*n).to_owned()).collect();
        built_in.sort();
        assert_eq!(on_disk, built_in, "every scenarios/*.toml is built in");
    }

    #[test]
    fn unknown_key_names_key_and_file() {
        let e = error(&format!("{MINIMAL}\n[vehicle]\nmas_kg = 3.0\n"));
        assert!(e.contains("test.toml") && e.contains("mas_kg"), "{e}");
        let e = error(&MINIMAL.replace("seed = 1", "seed = 1\nspeed = 3"));
        assert!(e.contains("test.toml") && e.contains("speed"), "{e}");
    }

    #[test]
    fn missing_field_names_key_and_file() {
        let e = error(&MINIMAL.replace("seed = 1\n", ""));
        assert!(e.contains("test.toml") && e.contains("seed"), "{e}");
        let e = error(&MINIMAL.replace("road = \"dry-asphalt\"\n", ""));
        assert!(e.contains("test.toml") && e.contains("road"), "{e}");
    }

    #[test]
    fn negative_mass_names_key_file_and_line() {
        let e = error(&format!("{MINIMAL}\n[vehicle]\nmass_kg = -275.0\n"));
        assert!(e.contains("test.toml"), "{e}");
        assert!(e.contains("mass_kg must be positive, got -275"), "{e}");
        assert!(e.contains("line 11"), "{e}");
    }

    #[test]
    fn target_slip_outside_the_open_interval() {
        for bad in ["0.0", "1.0", "-0.1", "1.5", "nan"] {
            let e = error(&format!("{MINIMAL}\n[controller]\ntarget_slip = {bad}\n"));
            assert!(
                e.contains("test.toml") && e.contains("target_slip must be in (0, 1)"),
                "{e}"
            );
        }
    }

    #[test]
    fn unknown_road_preset() {
        let e = error(&MINIMAL.replace("dry-asphalt", "lava"));
        assert!(e.contains("test.toml"), "{e}");
        assert!(e.contains("road: unknown road preset \"lava\""), "{e}");
        assert!(e.contains("dry-asphalt"), "lists the known presets: {e}");
    }

    #[test]
    fn inline_roads() {
        let s = parse(&MINIMAL.replace("\"dry-asphalt\"", "{ c1 = 1.0, c2 = 20.0, c3 = 0.4 }"))
            .unwrap();
        assert_eq!(
            s.wheels[0].road.tyre,
            Tyre::Burckhardt(Burckhardt {
                c1: 1.0,
                c2: 20.0,
                c3: 0.4,
                c4: 0.03
            })
        );
        let s = parse(&MINIMAL.replace(
            "\"dry-asphalt\"",
            "{ model = \"pacejka\", b = 10.0, c = 1.9, d = 1.0, e = 0.97 }",
        ))
        .unwrap();
        assert_eq!(s.wheels[0].road.tyre, Tyre::Pacejka(Pacejka::default()));
        let e = error(&MINIMAL.replace("\"dry-asphalt\"", "{ c1 = 1.0, c2 = 20.0 }"));
        assert!(e.contains("c3") && e.contains("test.toml"), "{e}");
        let e = error(&MINIMAL.replace("\"dry-asphalt\"", "{ c1 = -1.0, c2 = 20.0, c3 = 0.1 }"));
        assert!(e.contains("c1") && e.contains("test.toml"), "{e}");
        let e = error(&MINIMAL.replace(
            "\"dry-asphalt\"",
            "{ c1 = 1.0, c2 = 20.0, c3 = 0.1, q = 1 }",
        ));
        assert!(e.contains("q") && e.contains("test.toml"), "{e}");
    }

    #[test]
    fn cross_key_rules() {
        let two_fl = format!("{MINIMAL}\n[[wheel]]\nname = \"FL\"\nroad = \"ice\"\n");
        let e = error(&two_fl);
        assert!(e.contains("wheel[1].name") && e.contains("twice"), "{e}");
        let e = error(&MINIMAL.replace("FL", "XX"));
        assert!(e.contains("XX") && e.contains("test.toml"), "{e}");
        let e = error(&format!(
            "{MINIMAL}\n[[road_change]]\nroad = \"ice\"\nat_time_s = 1.0\nat_distance_m = 2.0\n"
        ));
        assert!(e.contains("road_change[0]"), "{e}");
        let e = error(&format!(
            "{MINIMAL}\n[[fault]]\nkind = \"dropout\"\nstart_s = 1.0\nwheel = \"RR\"\n"
        ));
        assert!(e.contains("fault[0].wheel") && e.contains("RR"), "{e}");
        let e = error(&MINIMAL.replace("stop_speed_mps = 1.0", "stop_speed_mps = 30.0"));
        assert!(e.contains("stop_speed_mps"), "{e}");
        let e = error(&format!("{MINIMAL}\n[sensors]\nrate_hz = 300.0\n"));
        assert!(e.contains("plant_rate_hz"), "{e}");
        let no_wheels = MINIMAL.split("[[wheel]]").next().unwrap().to_owned();
        let e = error(&no_wheels);
        assert!(e.contains("wheel") && e.contains("test.toml"), "{e}");
    }

    #[test]
    fn realism_keys_default_to_the_paper_model() {
        let s = parse(MINIMAL).unwrap();
        assert_eq!(s.vehicle.track_width_m, 1.5);
        assert_eq!(s.motion, MotionSpec::default());
        assert_eq!(
            (
                s.motion.yaw_rate_radps,
                s.motion.grade_percent,
                s.motion.pitch_deg_per_mps2
            ),
            (0.0, 0.0, 0.0)
        );
        assert_eq!(s.drive, None);
        assert_eq!(s.wheels[0].rolling_radius_m, None);
        assert_eq!(s.wheels[0].rolling_radius(&s.vehicle), 0.25);
        assert!(!s.wheels[0].driven);
        assert_eq!(s.sensors.accel_scale, 1.0);
        assert_eq!(s.sensors.accel_stuck_after_s, None);
        assert_eq!(s.wheels[0].speed_scale, 1.0);
        assert_eq!(s.wheels[0].speed_stuck_after_s, None);
    }

    /// The sensor-fault keys of issue 16, on top of [`MINIMAL`].
    const SENSOR_FAULTS: &str = "
[sensors]
accel_scale = -1.0
accel_stuck_after_s = 2.5
[[wheel]]
name = \"RR\"
road = \"ice\"
speed_scale = 1.1
speed_stuck_after_s = 0.0
";

    #[test]
    fn sensor_fault_keys_parse() {
        let s = parse(&format!("{MINIMAL}{SENSOR_FAULTS}")).unwrap();
        assert_eq!(s.sensors.accel_scale, -1.0);
        assert_eq!(s.sensors.accel_stuck_after_s, Some(2.5));
        assert_eq!(s.wheels[1].speed_scale, 1.1);
        assert_eq!(s.wheels[1].speed_stuck_after_s, Some(0.0));
        // The other wheel keeps the defaults.
        assert_eq!(s.wheels[0].speed_scale, 1.0);
        assert_eq!(s.wheels[0].speed_stuck_after_s, None);
        // Spelling the defaults out is the same scenario as leaving them out.
        let explicit = MINIMAL.replace(
            "road = \"dry-asphalt\"",
            "road = \"dry-asphalt\"\nspeed_scale = 1.0",
        );
        assert_eq!(
            parse(&format!("{explicit}\n[sensors]\naccel_scale = 1.0\n")).unwrap(),
            parse(MINIMAL).unwrap()
        );
    }

    #[test]
    fn sensor_fault_keys_are_validated_and_named() {
        let text = format!("{MINIMAL}{SENSOR_FAULTS}");
        let bad = |from: &str, to: &str, expect: &str| {
            assert!(text.contains(from), "{from}");
            let e = error(&text.replace(from, to));
            assert!(e.contains(expect) && e.contains("test.toml"), "{to}: {e}");
        };
        for v in ["0.0", "2.5", "-2.01", "nan", "inf"] {
            bad(
                "accel_scale = -1.0",
                &format!("accel_scale = {v}"),
                "accel_scale must be non-zero and within ±2",
            );
        }
        for v in ["0.0", "-1.0", "2.1", "nan"] {
            bad(
                "speed_scale = 1.1",
                &format!("speed_scale = {v}"),
                "speed_scale must be in (0, 2]",
            );
        }
        bad(
            "accel_stuck_after_s = 2.5",
            "accel_stuck_after_s = -0.1",
            "accel_stuck_after_s must be non-negative",
        );
        bad(
            "speed_stuck_after_s = 0.0",
            "speed_stuck_after_s = nan",
            "speed_stuck_after_s must be non-negative",
        );
        // The bounds themselves are allowed.
        for (from, to) in [
            ("accel_scale = -1.0", "accel_scale = -2.0"),
            ("accel_scale = -1.0", "accel_scale = 2.0"),
            ("speed_scale = 1.1", "speed_scale = 2.0"),
        ] {
            parse(&text.replace(from, to)).unwrap_or_else(|e| panic!("{to}: {e}"));
        }
        // Each key belongs to its own table.
        bad(
            "accel_scale = -1.0",
            "accel_scale = -1.0\nspeed_scale = 1.0",
            "speed_scale",
        );
        bad("speed_scale = 1.1", "accel_scale = 1.1", "accel_scale");
    }

    const REALISM: &str = r#"
name = "t"
initial_speed_mps = 0.0
seed = 1
stop_speed_mps = 1.0
[controller]
brake_start_s = 8.0
[vehicle]
track_width_m = 1.6
[motion]
yaw_rate_radps = 0.1
grade_percent = 4.0
pitch_deg_per_mps2 = 0.2
[drive]
torque_nm = 500.0
from_s = 0.5
until_s = 6.0
[[wheel]]
name = "FL"
road = "dry-asphalt"
rolling_radius_m = 0.255
driven = true
[[fault]]
kind = "random-gaps"
start_s = 1.0
rate_hz = 0.5
max_duration_s = 0.7
message = "WheelSpeedsFront"
"#;

    #[test]
    fn realism_keys_parse() {
        let s = parse(REALISM).unwrap();
        assert_eq!(s.vehicle.track_width_m, 1.6);
        assert_eq!(s.motion.yaw_rate_radps, 0.1);
        assert!((s.motion.grade_rad() - 0.04f64.atan()).abs() < 1e-15);
        assert!((s.motion.pitch_rad_per_mps2() - 0.2f64.to_radians()).abs() < 1e-15);
        assert_eq!(
            s.drive,
            Some(DriveSpec {
                torque_nm: 500.0,
                from_s: 0.5,
                until_s: 6.0
            })
        );
        let drive = s.drive.unwrap();
        assert!(!drive.active_at(0.4) && drive.active_at(0.5) && !drive.active_at(6.0));
        assert_eq!(s.wheels[0].rolling_radius(&s.vehicle), 0.255);
        assert!(s.wheels[0].driven);
        assert_eq!(s.faults[0].kind, FaultKind::RandomGaps);
        assert_eq!(s.faults[0].rate_hz, Some(0.5));
        assert_eq!(s.faults[0].max_duration_s, Some(0.7));
    }

    #[test]
    fn realism_keys_are_validated() {
        let bad = |from: &str, to: &str, expect: &[&str]| {
            assert!(REALISM.contains(from), "{from}");
            let e = error(&REALISM.replace(from, to));
            for x in expect {
                assert!(e.contains(x) && e.contains("test.toml"), "{x}: {e}");
            }
        };
        bad(
            "until_s = 6.0",
            "until_s = 9.0",
            &["drive.until_s", "brake_start_s"],
        );
        bad(
            "until_s = 6.0",
            "until_s = 0.5",
            &["drive.until_s", "from_s"],
        );
        bad(
            "torque_nm = 500.0",
            "torque_nm = 0.0",
            &["torque_nm must be positive"],
        );
        bad("torque_nm = 500.0\n", "", &["torque_nm"]);
        bad("driven = true\n", "", &["drive", "driven = true"]);
        bad(
            "track_width_m = 1.6",
            "track_width_m = 0.0",
            &["track_width_m must be positive"],
        );
        bad(
            "rolling_radius_m = 0.255",
            "rolling_radius_m = -1.0",
            &["rolling_radius_m"],
        );
        bad(
            "grade_percent = 4.0",
            "grade_percent = 150.0",
            &["grade_percent"],
        );
        bad(
            "yaw_rate_radps = 0.1",
            "yaw_rate_radps = nan",
            &["yaw_rate_radps"],
        );
        bad(
            "pitch_deg_per_mps2 = 0.2",
            "pitch_deg_per_mps2 = 20.0",
            &["pitch_deg_per_mps2"],
        );
        bad(
            "[motion]\n",
            "[motion]\nroll_rate_radps = 1.0\n",
            &["roll_rate_radps"],
        );
        bad("[drive]\n", "[drive]\nspeed_mps = 1.0\n", &["speed_mps"]);
        bad("rate_hz = 0.5\n", "", &["fault[0].rate_hz", "random-gaps"]);
        bad(
            "rate_hz = 0.5",
            "rate_hz = 0.0",
            &["rate_hz must be positive"],
        );
        bad("max_duration_s = 0.7\n", "", &["fault[0].max_duration_s"]);
        bad(
            "max_duration_s = 0.7",
            "max_duration_s = 0.005",
            &["fault[0].max_duration_s", "period"],
        );
        bad(
            "rate_hz = 0.5",
            "rate_hz = 0.5\nduration_s = 1.0",
            &["fault[0]", "duration_s"],
        );
        bad(
            "rate_hz = 0.5",
            "rate_hz = 0.5\nrepeat_every_s = 1.0",
            &["repeat_every_s"],
        );
        bad(
            "\"random-gaps\"",
            "\"dropout\"",
            &["fault[0].rate_hz", "only"],
        );
        // Without a drive phase, the initial speed must be positive and above the stop speed.
        let e = error(&MINIMAL.replace("initial_speed_mps = 20.0", "initial_speed_mps = 0.0"));
        assert!(
            e.contains("initial_speed_mps") && e.contains("[drive]"),
            "{e}"
        );
        let e = error(&format!(
            "{MINIMAL}\n[drive]\ntorque_nm = 1.0\nuntil_s = 1.0\n"
        ));
        assert!(e.contains("drive") && e.contains("driven"), "{e}");
        // The drive may overlap the brake start if nothing brakes.
        let none = REALISM.replace(
            "brake_start_s = 8.0",
            "brake_start_s = 1.0\nkind = \"none\"",
        );
        parse(&none).unwrap();
    }

    #[test]
    fn fault_windows() {
        let f = Fault {
            kind: FaultKind::Dropout,
            start_s: 1.0,
            duration_s: 0.5,
            repeat_every_s: None,
            wheel: None,
            message: None,
            jump: 5,
            copies: 3,
            rate_hz: None,
            max_duration_s: None,
        };
        assert!(!f.active_at(990_000, 10_000));
        assert!(f.active_at(1_000_000, 10_000));
        assert!(f.active_at(1_490_000, 10_000));
        assert!(!f.active_at(1_500_000, 10_000));
        let once = Fault {
            duration_s: 0.0,
            ..f
        };
        assert!(once.active_at(1_000_000, 10_000));
        assert!(!once.active_at(1_010_000, 10_000));
        let periodic = Fault {
            repeat_every_s: Some(2.0),
            ..f
        };
        assert!(periodic.active_at(3_100_000, 10_000));
        assert!(!periodic.active_at(3_600_000, 10_000));
        let wheel = Fault {
            wheel: Some(WheelPos::RL),
            ..f
        };
        assert!(wheel.targets(MessageName::WheelSpeedsRear));
        assert!(!wheel.targets(MessageName::BrakePressuresRear));
        let sna = Fault {
            kind: FaultKind::Sna,
            ..wheel
        };
        assert!(sna.targets(MessageName::BrakePressuresRear));
        assert!(!sna.targets(MessageName::WheelSpeedsFront));
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_text_is_an_error_or_a_valid_scenario_never_a_panic(text in "\\PC{0,200}") {
            let _ = parse(&text);
        }

        #[test]
        fn mutated_builtins_never_panic(
            which in 0..BUILTIN.len(),
            at in 0usize..2000,
            insert in "[-=\\[\\]{}\",.a-z0-9 \n]{0,12}",
        ) {
            let text = BUILTIN[which].1;
            let at = text.char_indices().map(|(i, _)| i).nth(at).unwrap_or(text.len());
            let mut mutated = String::from(&text[..at]);
            mutated.push_str(&insert);
            mutated.push_str(&text[at..]);
            if let Err(e) = parse(&mutated) {
                proptest::prop_assert!(e.to_string().contains("test.toml"), "{}", e);
            }
        }
    }

    #[test]
    fn unknown_scenario_lists_the_builtins() {
        let e = Scenario::resolve("no-such-scenario")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("dry-asphalt") && e.contains("no-such-scenario"),
            "{e}"
        );
    }
}
