//! The config file: TOML as written by people, validated in one place into a typed [`Config`].
//!
//! [`Config::load`] reads the file and checks everything that can be checked without the DBC
//! and the gains file (units, names, numbers, bus specs); [`crate::Setup::load`] then resolves
//! the signal names against the DBC and checks the gains against the vehicle.
//! `systemd/estimatord.toml` documents every key.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use canbus::BusSpec;
use observer::estimators::{EstimatorKind, FusionSettings, FusionSettingsError};
use observer::{Envelope, QuarterVehicle, Surface, Tyre};
use serde::Deserialize;

/// Default bus when neither the config nor the command line names one.
pub const DEFAULT_BUS: &str = "can:vcan0";
/// Default period of the one-line counters summary.
pub const DEFAULT_SUMMARY_INTERVAL_S: f64 = 10.0;
/// A message is timed out after this many of its periods without a valid frame.
pub const DEFAULT_TIMEOUT_PERIODS: u64 = 5;
/// Period assumed for a message whose DBC declares no `GenMsgCycleTime`.
pub const DEFAULT_PERIOD_MS: u64 = 10;
/// How long a timed-out brake input is believed by default, ms: it bridges most gaps of a
/// logger that drops frames (100–700 ms seen on a real car) while staying well short of the
/// time a brake onset takes to make the wheels slip by much.
pub const DEFAULT_BRAKE_HOLD_MS: u64 = 300;
/// Largest alive-counter delta accepted by default: one lost (or corrupted) frame is
/// tolerated, so it costs that frame alone and not the good one after it as well.
pub const DEFAULT_MAX_COUNTER_DELTA: u8 = 2;

/// A config that could not be loaded. Each names the file and, where it can, the key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("config {path}: {source}")]
    Io {
        /// The config file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The TOML is malformed, has an unknown key or a value of the wrong type.
    #[error("config {path}: line {line}, column {column}: {message}")]
    Parse {
        /// The config file.
        path: PathBuf,
        /// 1-based line of the offending text.
        line: usize,
        /// 1-based column.
        column: usize,
        /// toml's message, on one line (it names the key).
        message: String,
    },
    /// A key holds a value that parses but cannot be used.
    #[error("config {path}: {key}: {reason}")]
    Invalid {
        /// The config file.
        path: PathBuf,
        /// The key, e.g. `wheel[2].brake_gain_nm_per_bar`.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// One corner of the vehicle: the core's corner type, shared with the simulator's scenarios.
pub use observer::Corner as WheelName;

/// Unit of a wheel speed signal in the DBC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
pub enum SpeedUnit {
    /// Angular speed, rad/s (the built-in DBC).
    #[default]
    #[serde(rename = "rad/s")]
    RadPerS,
    /// Angular speed, revolutions per minute.
    #[serde(rename = "rpm")]
    Rpm,
    /// The wheel's linear (circumferential) speed in km/h; converted with `wheel_radius_m`.
    #[serde(rename = "km/h")]
    KmPerH,
}

impl SpeedUnit {
    /// Factor from the signal's unit to rad/s for a wheel of radius `radius_m`.
    pub fn to_radps_factor(self, radius_m: f64) -> f64 {
        match self {
            SpeedUnit::RadPerS => 1.0,
            SpeedUnit::Rpm => std::f64::consts::TAU / 60.0,
            SpeedUnit::KmPerH => 1.0 / (3.6 * radius_m),
        }
    }

    /// As written in the config.
    pub const fn as_str(self) -> &'static str {
        match self {
            SpeedUnit::RadPerS => "rad/s",
            SpeedUnit::Rpm => "rpm",
            SpeedUnit::KmPerH => "km/h",
        }
    }
}

/// Unit of a brake pressure signal in the DBC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
pub enum PressureUnit {
    /// bar (the built-in DBC).
    #[default]
    #[serde(rename = "bar")]
    Bar,
    /// kilopascal.
    #[serde(rename = "kPa")]
    KPa,
    /// megapascal.
    #[serde(rename = "MPa")]
    MPa,
    /// Whatever the DBC's physical value is (many cars send a master-cylinder pressure with
    /// no unit, or a percentage): the gain is then N·m per unit of it
    /// (`brake_gain_nm_per_unit`).
    #[serde(rename = "raw")]
    Raw,
}

impl PressureUnit {
    /// Factor from the signal's unit to the unit its gain is in: bar, or the raw unit.
    pub const fn to_bar_factor(self) -> f64 {
        match self {
            PressureUnit::Bar | PressureUnit::Raw => 1.0,
            PressureUnit::KPa => 0.01,
            PressureUnit::MPa => 10.0,
        }
    }

    /// As written in the config.
    pub const fn as_str(self) -> &'static str {
        match self {
            PressureUnit::Bar => "bar",
            PressureUnit::KPa => "kPa",
            PressureUnit::MPa => "MPa",
            PressureUnit::Raw => "raw",
        }
    }
}

/// Unit of the longitudinal acceleration signal in the DBC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
pub enum AccelUnit {
    /// m/s² (the built-in DBC).
    #[default]
    #[serde(rename = "m/s2", alias = "m/s^2")]
    MetrePerS2,
    /// Multiples of standard gravity (9.80665 m/s²).
    #[serde(rename = "g")]
    G,
}

impl AccelUnit {
    /// Factor from the signal's unit to m/s².
    pub const fn to_mps2_factor(self) -> f64 {
        match self {
            AccelUnit::MetrePerS2 => 1.0,
            AccelUnit::G => 9.806_65,
        }
    }

    /// As written in the config.
    pub const fn as_str(self) -> &'static str {
        match self {
            AccelUnit::MetrePerS2 => "m/s2",
            AccelUnit::G => "g",
        }
    }
}

/// How `VehicleSpeed` is formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fusion {
    /// The vehicle-level filter (`observer::estimators::SpeedFusion`): the accelerometer
    /// integrated with an online bias estimate, anchored by the unbraked wheels and bounded
    /// below by the braked ones. Uses no torque and no friction model.
    #[default]
    Kalman,
    /// The median of the valid wheels' primary estimates (the mean of the middle two for an
    /// even count, so the mean for two wheels). One wheel that goes wrong cannot drag it
    /// when 3 or 4 are valid.
    Median,
    /// The arithmetic mean of the valid wheels.
    Mean,
}

impl Fusion {
    /// As written in the config.
    pub const fn as_str(self) -> &'static str {
        match self {
            Fusion::Kalman => "kalman",
            Fusion::Median => "median",
            Fusion::Mean => "mean",
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The file as written.

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    gains: PathBuf,
    dbc: Option<PathBuf>,
    output_dbc: Option<PathBuf>,
    interfaces: Option<Vec<String>>,
    #[serde(default)]
    allow_unit_mismatch: bool,
    bus: Option<String>,
    output_bus: Option<String>,
    summary_interval_s: Option<f64>,
    vehicle: QuarterVehicle,
    #[serde(default)]
    design: RawDesign,
    #[serde(default)]
    estimator: RawEstimator,
    #[serde(default, rename = "wheel")]
    wheels: Vec<RawWheel>,
    accel: Option<RawAccel>,
    brake: Option<RawBrake>,
    #[serde(default)]
    sensors: SensorsConfig,
    #[serde(default)]
    outputs: RawOutputs,
    #[serde(default)]
    e2e: BTreeMap<String, RawE2e>,
    #[serde(default, rename = "message")]
    messages: BTreeMap<String, RawMessage>,
    #[serde(default, rename = "signal")]
    signals: BTreeMap<String, RawSignal>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDesign {
    road: Option<String>,
    tyre: Option<Tyre>,
    envelope: Option<Envelope>,
    u: Option<f64>,
    h_scale: Option<f64>,
    e: Option<f64>,
    pole_radius: Option<f64>,
    pole_center: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEstimator {
    primary: Option<EstimatorKind>,
    wheel_timeout_ms: Option<f64>,
    input_timeout_ms: Option<f64>,
    // Wide, so a negative or huge value is a range error naming the key, not a type error.
    max_counter_delta: Option<i64>,
    fusion: Option<Fusion>,
    braked_torque_nm: Option<f64>,
    release_s: Option<f64>,
    valid_max_stddev_mps: Option<f64>,
    pressure_hold_ms: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWheel {
    name: WheelName,
    speed_signal: Option<String>,
    #[serde(default)]
    speed_unit: SpeedUnit,
    pressure_signal: Option<String>,
    #[serde(default)]
    pressure_unit: PressureUnit,
    brake_gain_nm_per_bar: Option<f64>,
    brake_gain_nm_per_unit: Option<f64>,
    corner_speed_signal: Option<String>,
    slip_signal: Option<String>,
    valid_signal: Option<String>,
    speed_timeout_signal: Option<String>,
    pressure_timeout_signal: Option<String>,
    fault_signal: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAccel {
    signal: Option<String>,
    #[serde(default)]
    unit: AccelUnit,
    timeout_signal: Option<String>,
    fault_signal: Option<String>,
    scale: Option<f64>,
    offset_mps2: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBrake {
    switch_signal: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMessage {
    cycle_ms: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSignal {
    min: Option<f64>,
    max: Option<f64>,
    range_check: Option<bool>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawOutputs {
    comparison: Option<bool>,
    vehicle_speed_signal: Option<String>,
    vehicle_speed_valid_signal: Option<String>,
    vehicle_speed_stddev_signal: Option<String>,
    mode_signal: Option<String>,
    rejected_frames_signal: Option<String>,
    linear_speed_signal: Option<String>,
    nonlinear_speed_signal: Option<String>,
    ekf_speed_signal: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawE2e {
    #[serde(default = "yes")]
    enabled: bool,
    profile: Option<String>,
    counter: Option<String>,
    checksum: Option<String>,
    data_id: Option<i64>,
    data_id_mode: Option<String>,
    data_id_list: Option<Vec<i64>>,
}

fn yes() -> bool {
    true
}

// ---------------------------------------------------------------------------------------------
// The validated config.

/// A validated config. Paths are absolute or relative to the working directory (already
/// resolved against the config file's directory).
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// The config file it came from (for messages).
    pub path: PathBuf,
    /// The gains file.
    pub gains_path: PathBuf,
    /// The DBC the inputs are read with (the car's); `None` for the built-in `vehicle.dbc`.
    pub dbc_path: Option<PathBuf>,
    /// The DBC the outputs are sent with; `None` for the built-in `vehicle.dbc`, whatever
    /// `dbc_path` is (a car's DBC does not carry the estimator's messages).
    pub output_dbc_path: Option<PathBuf>,
    /// Log lines whose interface column is not one of these are ignored (empty: all are
    /// read). SocketCAN buses are one interface each and are not filtered.
    pub interfaces: Vec<String>,
    /// A DBC unit that contradicts the configured one is a warning, not an error.
    pub allow_unit_mismatch: bool,
    /// Input bus for `run`.
    pub bus: BusSpec,
    /// Output bus for `run`; `None` sends on the input bus.
    pub output_bus: Option<BusSpec>,
    /// Period of the counters summary in the log; `None` turns it off.
    pub summary_interval: Option<Duration>,
    /// The per-wheel quarter vehicle.
    pub vehicle: QuarterVehicle,
    /// Inputs of `estimatord design`.
    pub design: DesignConfig,
    /// Estimator choice and timing.
    pub estimator: EstimatorConfig,
    /// The wheels that exist, in config order (at most one per corner).
    pub wheels: Vec<WheelConfig>,
    /// The acceleration input, if the vehicle has one.
    pub accel: Option<AccelConfig>,
    /// The brake switch input, if mapped.
    pub brake: Option<BrakeConfig>,
    /// The sensors' noise figures, for the Kalman filter.
    pub sensors: SensorsConfig,
    /// Output names and switches.
    pub outputs: OutputsConfig,
    /// E2E overrides by message name.
    pub e2e: BTreeMap<String, E2eOverride>,
    /// Timing overrides by message name.
    pub messages: BTreeMap<String, MessageOverride>,
    /// Range overrides by signal name.
    pub signals: BTreeMap<String, SignalOverride>,
}

/// The brake switch: a signal that is 1 while the driver (or a system) brakes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BrakeConfig {
    /// Input signal (e.g. opendbc's `BRAKE_PRESSED`).
    pub switch_signal: String,
}

/// A message's timing, overriding the DBC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MessageOverride {
    /// Its period, overriding `GenMsgCycleTime` (opendbc's DBCs carry none).
    pub cycle: Option<Duration>,
}

/// A signal's physical range, overriding the DBC's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalOverride {
    /// Lowest accepted value (the DBC's if `None`).
    pub min: Option<f64>,
    /// Highest accepted value.
    pub max: Option<f64>,
    /// `false`: accept any decodable value.
    pub range_check: bool,
}

/// Inputs of the LMI design (`estimatord design`).
#[derive(Debug, Clone, PartialEq)]
pub struct DesignConfig {
    /// The tyre/road the design is for.
    pub tyre: Tyre,
    /// The operating envelope.
    pub envelope: Envelope,
    /// Overrides of the design settings (`None` keeps the core's default).
    pub u: Option<f64>,
    /// ΔB1 scale.
    pub h_scale: Option<f64>,
    /// E in ΔB1 = H F E.
    pub e: Option<f64>,
    /// Pole-region disk radius, 1/s.
    pub pole_radius: Option<f64>,
    /// Pole-region disk centre, 1/s.
    pub pole_center: Option<f64>,
}

/// Which estimator drives the outputs, and its timing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorConfig {
    /// The estimator behind `VehicleSpeed`, `CornerSpeed_*` and `Slip_*`.
    pub primary: EstimatorKind,
    /// Wheel speed timeout; `None`: 5 periods of the wheel's speed message.
    pub wheel_timeout: Option<Duration>,
    /// Brake pressure and acceleration timeout; `None`: 5 periods of their message.
    pub input_timeout: Option<Duration>,
    /// Largest alive-counter delta an input frame may show and still be accepted
    /// (AUTOSAR E2E's `MaxDeltaCounter`), 1..=255: 1 is strict (only +1), 2 tolerates one
    /// lost frame. Above a message's counter modulus − 1 it acts as modulus − 1 for it.
    pub max_counter_delta: u8,
    /// How `VehicleSpeed` is formed.
    pub fusion: Fusion,
    /// Brake torque from which a wheel counts as braked, N·m: the per-wheel observers are
    /// armed (start from v̂ = R·ω) when it is crossed, and the Kalman filter stops using
    /// the wheel as a speed reference.
    pub braked_torque_nm: f64,
    /// Time the brake must be off before a per-wheel observer disarms, s.
    pub release_s: f64,
    /// With `fusion = "kalman"`, `VehicleSpeedValid` is 1 only while the filter's 1σ is at
    /// most this, m/s.
    pub valid_max_stddev_mps: f64,
    /// How long a timed-out brake input (pressure or switch) is still believed, flagged,
    /// before its wheels count as brake-unknown: a logger that drops a few frames must not
    /// make every wheel unusable, a silence longer than a brake onset must.
    pub brake_hold: Duration,
}

/// The sensors' noise figures the Kalman filter (`fusion = "kalman"`) is tuned with. A key
/// left out keeps the core's default.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorsConfig {
    /// Wheel speed noise, 1σ per sample, rad/s.
    pub wheel_speed_noise_radps: f64,
    /// Accelerometer white noise, 1σ per sample, m/s².
    pub accel_noise_mps2: f64,
    /// Prior 1σ of the accelerometer's bias (offset plus road grade), m/s².
    pub accel_bias_prior_mps2: f64,
    /// How fast that bias wanders (a road's grade changing), m/s² per √s.
    pub accel_bias_walk_mps2_per_sqrt_s: f64,
    /// 1σ of the accelerometer's scale error (and the body's pitch under braking), relative.
    pub accel_scale_std: f64,
    /// 1σ of the configured rolling radius's error, relative.
    pub rolling_radius_std: f64,
}

impl Default for SensorsConfig {
    fn default() -> Self {
        let f = FusionSettings::default();
        Self {
            wheel_speed_noise_radps: f.wheel_speed_std_radps,
            accel_noise_mps2: f.accel_noise_std_mps2,
            accel_bias_prior_mps2: f.initial_bias_std_mps2,
            accel_bias_walk_mps2_per_sqrt_s: f.bias_walk_mps2_per_sqrt_s,
            accel_scale_std: f.accel_scale_std,
            rolling_radius_std: f.rolling_radius_std,
        }
    }
}

/// One wheel that exists on the vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct WheelConfig {
    /// Its corner.
    pub name: WheelName,
    /// Wheel speed input signal.
    pub speed_signal: String,
    /// Its unit.
    pub speed_unit: SpeedUnit,
    /// Brake pressure input signal; `None` where only the brake switch is mapped (the
    /// torque-based per-wheel observers are then not available). Several wheels may share one.
    pub pressure_signal: Option<String>,
    /// Its unit.
    pub pressure_unit: PressureUnit,
    /// K_b in T_b = K_b·P_b: N·m per bar, or per unit with `pressure_unit = "raw"`.
    pub brake_gain_nm_per_bar: f64,
    /// Output: this wheel observer's velocity.
    pub corner_speed_signal: String,
    /// Output: this wheel's slip.
    pub slip_signal: String,
    /// Output: validity bit.
    pub valid_signal: String,
    /// Output: wheel speed timeout bit.
    pub speed_timeout_signal: String,
    /// Output: brake pressure timeout bit.
    pub pressure_timeout_signal: String,
    /// Output: the bit set while the wheel disagrees with the others and is left out.
    pub fault_signal: String,
}

/// The longitudinal acceleration input.
#[derive(Debug, Clone, PartialEq)]
pub struct AccelConfig {
    /// Input signal.
    pub signal: String,
    /// Its unit.
    pub unit: AccelUnit,
    /// Output: timeout bit.
    pub timeout_signal: String,
    /// Output: the bit set while the accelerometer disagrees with the wheels and is left out.
    pub fault_signal: String,
    /// What the sensor reads per m/s² of forward acceleration (−1: mounted backwards).
    pub scale: f64,
    /// What it reads at rest on level ground, m/s² (its offset and mounting tilt).
    pub offset_mps2: f64,
}

/// Output signal names and the comparison switch.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputsConfig {
    /// Send the comparison estimators' fused speeds too.
    pub comparison: bool,
    /// Fused speed.
    pub vehicle_speed_signal: String,
    /// Its validity bit.
    pub vehicle_speed_valid_signal: String,
    /// Its 1σ uncertainty.
    pub vehicle_speed_stddev_signal: String,
    /// Estimator mode.
    pub mode_signal: String,
    /// Rejected input frame count.
    pub rejected_frames_signal: String,
    /// Linear observer fused speed (comparison).
    pub linear_speed_signal: String,
    /// Nonlinear observer fused speed (comparison).
    pub nonlinear_speed_signal: String,
    /// EKF fused speed (comparison).
    pub ekf_speed_signal: String,
}

/// E2E of one message, overriding the naming convention.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum E2eOverride {
    /// The message carries no alive counter or checksum (`enabled = false` or
    /// `profile = "none"`).
    Disabled,
    /// Counter and checksum signal names, checked with the default `crc8-j1850` profile.
    Signals {
        /// Alive counter signal.
        counter: String,
        /// Checksum signal.
        checksum: String,
    },
    /// A named profile (`profile = ...`) other than `none`.
    Profile(E2eProfileOverride),
}

/// `[e2e.NAME]` with a `profile`: which algorithm, which signals, which parameters.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct E2eProfileOverride {
    /// The profile (never [`dbc::ProfileKind::None`], which is [`E2eOverride::Disabled`]).
    pub kind: dbc::ProfileKind,
    /// Alive counter signal; `None`: the message's `COUNTER` if it has one (for
    /// `crc8-j1850`: the DBC's naming convention, with `checksum` also `None`).
    pub counter: Option<String>,
    /// Checksum signal; `None`: `CHECKSUM` (for `crc8-j1850`: the naming convention).
    pub checksum: Option<String>,
    /// Data ID, data-ID mode and data-ID list, as the profile takes them.
    pub params: dbc::ProfileParams,
}

impl Config {
    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates config text; `path` locates relative paths and names errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let raw: RawConfig = toml::from_str(text).map_err(|e| {
            let offset = e.span().map_or(0, |s| s.start).min(text.len());
            let before = text.get(..offset).unwrap_or_default();
            let line = before.matches('\n').count() + 1;
            let column = before.rfind('\n').map_or(offset, |nl| offset - nl - 1) + 1;
            ConfigError::Parse {
                path: path.to_path_buf(),
                line,
                column,
                message: e.message().trim().replace('\n', " "),
            }
        })?;
        validate(raw, path)
    }

    /// The config file's directory, against which relative paths resolve.
    pub fn base_dir(&self) -> &Path {
        base_dir_of(&self.path)
    }

    /// The wheel at `corner`, if it exists.
    pub fn wheel(&self, corner: WheelName) -> Option<&WheelConfig> {
        self.wheels.iter().find(|w| w.name == corner)
    }

    /// The Kalman filter's settings: the wheel radius, `[sensors]` and
    /// `estimator.valid_max_stddev_mps`, the core's defaults for the rest.
    pub fn fusion_settings(&self) -> FusionSettings {
        fusion_settings(&self.vehicle, &self.estimator, &self.sensors)
    }
}

fn fusion_settings(
    vehicle: &QuarterVehicle,
    estimator: &EstimatorConfig,
    sensors: &SensorsConfig,
) -> FusionSettings {
    FusionSettings {
        wheel_radius_m: vehicle.wheel_radius_m,
        wheel_speed_std_radps: sensors.wheel_speed_noise_radps,
        accel_noise_std_mps2: sensors.accel_noise_mps2,
        initial_bias_std_mps2: sensors.accel_bias_prior_mps2,
        bias_walk_mps2_per_sqrt_s: sensors.accel_bias_walk_mps2_per_sqrt_s,
        accel_scale_std: sensors.accel_scale_std,
        rolling_radius_std: sensors.rolling_radius_std,
        valid_max_stddev_mps: estimator.valid_max_stddev_mps,
        ..FusionSettings::default()
    }
}

/// The config key a fusion setting comes from (`None`: a core default, not configurable).
fn fusion_setting_key(field: &str) -> Option<&'static str> {
    Some(match field {
        "wheel_radius_m" => "vehicle.wheel_radius_m",
        "wheel_speed_std_radps" => "sensors.wheel_speed_noise_radps",
        "accel_noise_std_mps2" => "sensors.accel_noise_mps2",
        "initial_bias_std_mps2" => "sensors.accel_bias_prior_mps2",
        "bias_walk_mps2_per_sqrt_s" => "sensors.accel_bias_walk_mps2_per_sqrt_s",
        "accel_scale_std" => "sensors.accel_scale_std",
        "rolling_radius_std" => "sensors.rolling_radius_std",
        "valid_max_stddev_mps" => "estimator.valid_max_stddev_mps",
        _ => return None,
    })
}

fn base_dir_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

fn resolve(base: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

fn validate(raw: RawConfig, path: &Path) -> Result<Config, ConfigError> {
    let invalid = |key: &str, reason: String| ConfigError::Invalid {
        path: path.to_path_buf(),
        key: key.to_owned(),
        reason,
    };
    let base = base_dir_of(path);

    if raw.gains.as_os_str().is_empty() {
        return Err(invalid("gains", "must name the gains file".into()));
    }
    let gains_path = resolve(base, &raw.gains);
    let dbc_path = match raw.dbc {
        Some(p) if p.as_os_str().is_empty() => {
            return Err(invalid(
                "dbc",
                "empty path (leave the key out for the built-in DBC)".into(),
            ));
        }
        Some(p) => Some(resolve(base, &p)),
        None => None,
    };
    let output_dbc_path = match raw.output_dbc {
        Some(p) if p.as_os_str().is_empty() => {
            return Err(invalid(
                "output_dbc",
                "empty path (leave the key out for the built-in DBC)".into(),
            ));
        }
        Some(p) => Some(resolve(base, &p)),
        None => None,
    };
    let interfaces = raw.interfaces.unwrap_or_default();
    if let Some(bad) = interfaces
        .iter()
        .find(|i| i.is_empty() || i.len() > 15 || i.contains(|c: char| c.is_whitespace()))
    {
        return Err(invalid(
            "interfaces",
            format!("{bad:?} is not an interface name (1–15 characters, no spaces)"),
        ));
    }
    let brake = match raw.brake {
        None => None,
        Some(RawBrake {
            switch_signal: None,
        }) => {
            return Err(invalid(
                "brake",
                "[brake] names no `switch_signal` (leave the table out if there is none)".into(),
            ));
        }
        Some(RawBrake {
            switch_signal: Some(name),
        }) => Some(BrakeConfig {
            switch_signal: name_or(Some(name), "brake.switch_signal", &invalid, String::new)?,
        }),
    };
    let parse_bus =
        |key: &str, spec: &str| BusSpec::from_str(spec).map_err(|e| invalid(key, e.to_string()));
    let bus = parse_bus("bus", raw.bus.as_deref().unwrap_or(DEFAULT_BUS))?;
    let output_bus = match raw.output_bus.as_deref() {
        Some(spec) => Some(parse_bus("output_bus", spec)?),
        None => None,
    };
    let summary_interval = match raw.summary_interval_s {
        None => Some(Duration::from_secs_f64(DEFAULT_SUMMARY_INTERVAL_S)),
        Some(0.0) => None,
        Some(s) if s.is_finite() && s > 0.0 && s <= 86_400.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => {
            return Err(invalid(
                "summary_interval_s",
                format!("{s} is not a number of seconds in (0, 86400] (0 turns the summary off)"),
            ));
        }
    };

    raw.vehicle
        .validate()
        .map_err(|e| invalid("vehicle", e.to_string()))?;
    let vehicle = raw.vehicle;

    let design = validate_design(raw.design, &invalid)?;
    let estimator = validate_estimator(raw.estimator, &invalid)?;
    let sensors = raw.sensors;
    // The core checks its own ranges; the error names the key the bad value came from.
    fusion_settings(&vehicle, &estimator, &sensors)
        .validate()
        .map_err(|e: FusionSettingsError| {
            let reason = format!("{} must be {}", e.value, e.expected);
            match fusion_setting_key(e.name) {
                Some(key) => invalid(key, reason),
                None => invalid("estimator", format!("fusion setting {}: {reason}", e.name)),
            }
        })?;

    if raw.wheels.is_empty() {
        return Err(invalid(
            "wheel",
            "no [[wheel]] tables: list each wheel that exists (FL, FR, RL, RR)".into(),
        ));
    }
    let mut wheels: Vec<WheelConfig> = Vec::with_capacity(raw.wheels.len());
    for (i, w) in raw.wheels.into_iter().enumerate() {
        let key = |k: &str| format!("wheel[{i}].{k}");
        if wheels.iter().any(|other| other.name == w.name) {
            return Err(invalid(
                &key("name"),
                format!("wheel {} is listed twice", w.name),
            ));
        }
        let n = w.name;
        // With a brake switch, a wheel without a pressure signal is braked by the switch
        // alone; without one, the built-in DBC's per-wheel pressure is the default.
        let pressure_signal = match (w.pressure_signal, &brake) {
            (None, Some(_)) => None,
            (given, _) => Some(name_or(given, &key("pressure_signal"), &invalid, || {
                format!("BrakePressure_{n}")
            })?),
        };
        let gain = match (
            pressure_signal.is_some(),
            w.pressure_unit,
            w.brake_gain_nm_per_bar,
            w.brake_gain_nm_per_unit,
        ) {
            (false, _, None, None) => 0.0,
            (false, _, _, _) => {
                return Err(invalid(
                    &key("brake_gain_nm_per_bar"),
                    "a brake gain needs a `pressure_signal`".into(),
                ));
            }
            (true, PressureUnit::Raw, None, Some(g)) => g,
            (true, PressureUnit::Raw, _, _) => {
                return Err(invalid(
                    &key("brake_gain_nm_per_unit"),
                    "pressure_unit = \"raw\" needs `brake_gain_nm_per_unit` (N·m per unit of \
                     the signal), not brake_gain_nm_per_bar"
                        .into(),
                ));
            }
            (true, _, Some(g), None) => g,
            (true, unit, _, _) => {
                return Err(invalid(
                    &key("brake_gain_nm_per_bar"),
                    format!(
                        "pressure_unit = {:?} needs `brake_gain_nm_per_bar` (N·m per bar){}",
                        unit.as_str(),
                        " and no brake_gain_nm_per_unit (that is for pressure_unit = \"raw\")"
                    ),
                ));
            }
        };
        if pressure_signal.is_some() && !(gain.is_finite() && gain > 0.0) {
            return Err(invalid(
                &key(if w.pressure_unit == PressureUnit::Raw {
                    "brake_gain_nm_per_unit"
                } else {
                    "brake_gain_nm_per_bar"
                }),
                format!("{gain} must be positive and finite"),
            ));
        }
        wheels.push(WheelConfig {
            name: n,
            speed_signal: name_or(w.speed_signal, &key("speed_signal"), &invalid, || {
                format!("WheelSpeed_{n}")
            })?,
            speed_unit: w.speed_unit,
            pressure_signal,
            pressure_unit: w.pressure_unit,
            brake_gain_nm_per_bar: gain,
            corner_speed_signal: name_or(
                w.corner_speed_signal,
                &key("corner_speed_signal"),
                &invalid,
                || format!("CornerSpeed_{n}"),
            )?,
            slip_signal: name_or(w.slip_signal, &key("slip_signal"), &invalid, || {
                format!("Slip_{n}")
            })?,
            valid_signal: name_or(w.valid_signal, &key("valid_signal"), &invalid, || {
                format!("WheelValid_{n}")
            })?,
            speed_timeout_signal: name_or(
                w.speed_timeout_signal,
                &key("speed_timeout_signal"),
                &invalid,
                || format!("WheelSpeedTimeout_{n}"),
            )?,
            pressure_timeout_signal: name_or(
                w.pressure_timeout_signal,
                &key("pressure_timeout_signal"),
                &invalid,
                || format!("BrakePressureTimeout_{n}"),
            )?,
            fault_signal: name_or(w.fault_signal, &key("fault_signal"), &invalid, || {
                format!("WheelFault_{n}")
            })?,
        });
    }

    let accel = match raw.accel {
        None => None,
        Some(a) => Some(AccelConfig {
            fault_signal: name_or(a.fault_signal, "accel.fault_signal", &invalid, || {
                "AccelFault".into()
            })?,
            scale: match a.scale {
                None => 1.0,
                Some(k) if k.is_finite() && (0.5..=2.0).contains(&k.abs()) => k,
                Some(k) => {
                    return Err(invalid(
                        "accel.scale",
                        format!(
                            "{k}: must be finite with 0.5 ≤ |scale| ≤ 2 (−1.0: mounted backwards)"
                        ),
                    ));
                }
            },
            offset_mps2: match a.offset_mps2 {
                None => 0.0,
                Some(o) if o.is_finite() && o.abs() <= 5.0 => o,
                Some(o) => {
                    return Err(invalid(
                        "accel.offset_mps2",
                        format!("{o}: must be finite and within ±5 m/s²"),
                    ));
                }
            },
            signal: name_or(a.signal, "accel.signal", &invalid, || "LongAccel".into())?,
            unit: a.unit,
            timeout_signal: name_or(a.timeout_signal, "accel.timeout_signal", &invalid, || {
                "LongAccelTimeout".into()
            })?,
        }),
    };

    let o = raw.outputs;
    let outputs = OutputsConfig {
        comparison: o.comparison.unwrap_or(false),
        vehicle_speed_signal: name_or(
            o.vehicle_speed_signal,
            "outputs.vehicle_speed_signal",
            &invalid,
            || "VehicleSpeed".into(),
        )?,
        vehicle_speed_valid_signal: name_or(
            o.vehicle_speed_valid_signal,
            "outputs.vehicle_speed_valid_signal",
            &invalid,
            || "VehicleSpeedValid".into(),
        )?,
        vehicle_speed_stddev_signal: name_or(
            o.vehicle_speed_stddev_signal,
            "outputs.vehicle_speed_stddev_signal",
            &invalid,
            || "VehicleSpeedStdDev".into(),
        )?,
        mode_signal: name_or(o.mode_signal, "outputs.mode_signal", &invalid, || {
            "EstimatorMode".into()
        })?,
        rejected_frames_signal: name_or(
            o.rejected_frames_signal,
            "outputs.rejected_frames_signal",
            &invalid,
            || "RejectedFrames".into(),
        )?,
        linear_speed_signal: name_or(
            o.linear_speed_signal,
            "outputs.linear_speed_signal",
            &invalid,
            || "LinearObserverSpeed".into(),
        )?,
        nonlinear_speed_signal: name_or(
            o.nonlinear_speed_signal,
            "outputs.nonlinear_speed_signal",
            &invalid,
            || "NonlinearObserverSpeed".into(),
        )?,
        ekf_speed_signal: name_or(
            o.ekf_speed_signal,
            "outputs.ekf_speed_signal",
            &invalid,
            || "EkfSpeed".into(),
        )?,
    };

    if estimator.fusion != Fusion::Kalman {
        if let Some(w) = wheels.iter().find(|w| w.pressure_signal.is_none()) {
            return Err(invalid(
                "estimator.fusion",
                format!(
                    "fusion = {:?} fuses the per-wheel observers, which need a brake pressure; \
                     wheel {} has none (use fusion = \"kalman\")",
                    estimator.fusion.as_str(),
                    w.name
                ),
            ));
        }
    }

    let mut messages = BTreeMap::new();
    for (name, m) in raw.messages {
        let cycle = match m.cycle_ms {
            None => None,
            Some(ms) if ms.is_finite() && (1.0..=60_000.0).contains(&ms) => {
                Some(Duration::from_secs_f64(ms / 1000.0))
            }
            Some(ms) => {
                return Err(invalid(
                    &format!("message.{name}.cycle_ms"),
                    format!("{ms} must be in [1, 60000] ms"),
                ));
            }
        };
        messages.insert(name, MessageOverride { cycle });
    }
    let mut signals = BTreeMap::new();
    for (name, r) in raw.signals {
        let key = |k: &str| format!("signal.{name}.{k}");
        for (k, v) in [("min", r.min), ("max", r.max)] {
            if v.is_some_and(|v| !v.is_finite()) {
                return Err(invalid(&key(k), "must be finite".into()));
            }
        }
        if let (Some(lo), Some(hi)) = (r.min, r.max) {
            if lo > hi {
                return Err(invalid(&key("min"), format!("{lo} is above max = {hi}")));
            }
        }
        let range_check = r.range_check.unwrap_or(true);
        if !range_check && (r.min.is_some() || r.max.is_some()) {
            return Err(invalid(
                &key("range_check"),
                "range_check = false takes no min or max".into(),
            ));
        }
        signals.insert(
            name,
            SignalOverride {
                min: r.min,
                max: r.max,
                range_check,
            },
        );
    }

    let mut e2e = BTreeMap::new();
    for (message, r) in raw.e2e {
        let key = format!("e2e.{message}");
        let value = validate_e2e(&key, r, &invalid)?;
        e2e.insert(message, value);
    }

    Ok(Config {
        path: path.to_path_buf(),
        gains_path,
        dbc_path,
        output_dbc_path,
        interfaces,
        allow_unit_mismatch: raw.allow_unit_mismatch,
        bus,
        output_bus,
        summary_interval,
        vehicle,
        design,
        estimator,
        wheels,
        accel,
        brake,
        sensors,
        outputs,
        e2e,
        messages,
        signals,
    })
}

fn name_or(
    given: Option<String>,
    key: &str,
    invalid: &impl Fn(&str, String) -> ConfigError,
    default: impl FnOnce() -> String,
) -> Result<String, ConfigError> {
    match given {
        None => Ok(default()),
        Some(name) if name.trim().is_empty() || name.trim() != name => {
            Err(invalid(key, format!("{name:?} is not a signal name")))
        }
        Some(name) => Ok(name),
    }
}

fn validate_design(
    d: RawDesign,
    invalid: &impl Fn(&str, String) -> ConfigError,
) -> Result<DesignConfig, ConfigError> {
    let tyre = match (d.road, d.tyre) {
        (Some(_), Some(_)) => {
            return Err(invalid(
                "design",
                "give either `road` (a preset) or a `[design.tyre]` table, not both".into(),
            ));
        }
        (Some(road), None) => Tyre::from(
            road.parse::<Surface>()
                .map_err(|e| invalid("design.road", e.to_string()))?,
        ),
        (None, Some(tyre)) => tyre,
        (None, None) => Tyre::from(Surface::DryAsphalt),
    };
    tyre.validate()
        .map_err(|e| invalid("design.tyre", e.to_string()))?;
    let envelope = d.envelope.unwrap_or_default();
    envelope
        .validate()
        .map_err(|e| invalid("design.envelope", e.to_string()))?;
    for (key, value) in [
        ("design.u", d.u),
        ("design.h_scale", d.h_scale),
        ("design.e", d.e),
        ("design.pole_radius", d.pole_radius),
        ("design.pole_center", d.pole_center),
    ] {
        if let Some(v) = value {
            if !v.is_finite() {
                return Err(invalid(key, format!("{v} is not finite")));
            }
        }
    }
    if let Some(u) = d.u.filter(|u| *u < 0.0) {
        return Err(invalid("design.u", format!("{u} must be >= 0")));
    }
    if let Some(r) = d.pole_radius.filter(|r| *r <= 0.0) {
        return Err(invalid("design.pole_radius", format!("{r} must be > 0")));
    }
    if let Some(c) = d.pole_center.filter(|c| *c > 0.0) {
        return Err(invalid("design.pole_center", format!("{c} must be <= 0")));
    }
    Ok(DesignConfig {
        tyre,
        envelope,
        u: d.u,
        h_scale: d.h_scale,
        e: d.e,
        pole_radius: d.pole_radius,
        pole_center: d.pole_center,
    })
}

fn validate_estimator(
    e: RawEstimator,
    invalid: &impl Fn(&str, String) -> ConfigError,
) -> Result<EstimatorConfig, ConfigError> {
    let timeout = |key: &str, ms: Option<f64>| match ms {
        None => Ok(None),
        Some(ms) if (1.0..=60_000.0).contains(&ms) => {
            Ok(Some(Duration::from_secs_f64(ms / 1000.0)))
        }
        Some(ms) => Err(invalid(key, format!("{ms} must be in [1, 60000] ms"))),
    };
    Ok(EstimatorConfig {
        primary: e.primary.unwrap_or(EstimatorKind::Fuzzy),
        wheel_timeout: timeout("estimator.wheel_timeout_ms", e.wheel_timeout_ms)?,
        input_timeout: timeout("estimator.input_timeout_ms", e.input_timeout_ms)?,
        max_counter_delta: match e.max_counter_delta {
            None => DEFAULT_MAX_COUNTER_DELTA,
            // A delta is below the counter's modulus, at most 256 for an 8-bit counter.
            Some(d) => u8::try_from(d).ok().filter(|&d| d >= 1).ok_or_else(|| {
                invalid(
                    "estimator.max_counter_delta",
                    format!("{d} must be in [1, 255] (1: strict, every frame +1)"),
                )
            })?,
        },
        fusion: e.fusion.unwrap_or_default(),
        braked_torque_nm: match e.braked_torque_nm {
            None => observer::estimators::armed::DEFAULT_BRAKED_TORQUE_NM,
            Some(t) if t.is_finite() && t > 0.0 && t < 10_000.0 => t,
            Some(t) => {
                return Err(invalid(
                    "estimator.braked_torque_nm",
                    format!("{t} must be in (0, 10000) N·m"),
                ));
            }
        },
        release_s: match e.release_s {
            None => observer::estimators::armed::DEFAULT_RELEASE_S,
            Some(t) if t.is_finite() && (0.0..=60.0).contains(&t) => t,
            Some(t) => {
                return Err(invalid(
                    "estimator.release_s",
                    format!("{t} must be in [0, 60] s"),
                ));
            }
        },
        // Range-checked with the other fusion settings by `FusionSettings::validate`.
        valid_max_stddev_mps: e
            .valid_max_stddev_mps
            .unwrap_or(FusionSettings::default().valid_max_stddev_mps),
        brake_hold: match e.pressure_hold_ms {
            None => Duration::from_millis(DEFAULT_BRAKE_HOLD_MS),
            Some(ms) if ms.is_finite() && (0.0..=5_000.0).contains(&ms) => {
                Duration::from_secs_f64(ms / 1000.0)
            }
            Some(ms) => {
                return Err(invalid(
                    "estimator.pressure_hold_ms",
                    format!("{ms} must be in [0, 5000] ms"),
                ));
            }
        },
    })
}

/// One `[e2e.NAME]` table (`key` is `e2e.NAME`).
fn validate_e2e(
    key: &str,
    r: RawE2e,
    invalid: &impl Fn(&str, String) -> ConfigError,
) -> Result<E2eOverride, ConfigError> {
    use dbc::ProfileKind;
    let sub = |k: &str| format!("{key}.{k}");
    for (k, v) in [("counter", &r.counter), ("checksum", &r.checksum)] {
        if v.as_deref().is_some_and(|s| s.trim().is_empty()) {
            return Err(invalid(&sub(k), "must name a signal".into()));
        }
    }
    let has_params = r.data_id.is_some() || r.data_id_mode.is_some() || r.data_id_list.is_some();
    if !r.enabled {
        if r.profile.is_some() || r.counter.is_some() || r.checksum.is_some() || has_params {
            return Err(invalid(
                key,
                "enabled = false takes no profile, counter, checksum or data ID".into(),
            ));
        }
        return Ok(E2eOverride::Disabled);
    }
    let Some(name) = r.profile else {
        // No profile: today's scheme with both signals named.
        if has_params {
            let k = if r.data_id.is_some() {
                "data_id"
            } else if r.data_id_mode.is_some() {
                "data_id_mode"
            } else {
                "data_id_list"
            };
            return Err(invalid(&sub(k), "needs a `profile` that takes it".into()));
        }
        return match (r.counter, r.checksum) {
            (Some(counter), Some(checksum)) => Ok(E2eOverride::Signals { counter, checksum }),
            _ => Err(invalid(
                key,
                "name both `counter` and `checksum`, set a `profile`, or set `enabled = false`"
                    .into(),
            )),
        };
    };
    let kind: ProfileKind = name
        .parse()
        .map_err(|e: dbc::UnknownName| invalid(&sub("profile"), e.to_string()))?;
    if kind == ProfileKind::None {
        if r.counter.is_some() || r.checksum.is_some() || has_params {
            return Err(invalid(
                key,
                "profile = \"none\" takes no counter, checksum or data ID".into(),
            ));
        }
        return Ok(E2eOverride::Disabled);
    }
    let not_for = |k: &str| invalid(&sub(k), format!("profile {kind} takes no {k}"));
    let data_id = match r.data_id {
        Some(_) if !kind.takes_data_id() => return Err(not_for("data_id")),
        Some(v) => Some(u16::try_from(v).map_err(|_| {
            invalid(
                &sub("data_id"),
                format!("{v} is not a 16-bit data ID (0..=65535)"),
            )
        })?),
        None if kind.takes_data_id() => {
            return Err(invalid(
                &sub("data_id"),
                format!("profile {kind} needs its 16-bit data ID (0..=65535)"),
            ));
        }
        None => None,
    };
    let p1_mode = match r.data_id_mode {
        Some(_) if kind != ProfileKind::AutosarP1 => return Err(not_for("data_id_mode")),
        Some(m) => m
            .parse()
            .map_err(|e: dbc::UnknownName| invalid(&sub("data_id_mode"), e.to_string()))?,
        None => dbc::P1DataIdMode::default(),
    };
    let data_id_list = match r.data_id_list {
        Some(_) if !kind.takes_data_id_list() => return Err(not_for("data_id_list")),
        Some(list) => {
            let bytes: Vec<u8> = list
                .iter()
                .map(|&v| u8::try_from(v))
                .collect::<Result<_, _>>()
                .map_err(|_| invalid(&sub("data_id_list"), "values must be 0..=255".into()))?;
            Some(<[u8; 16]>::try_from(bytes).map_err(|b| {
                invalid(
                    &sub("data_id_list"),
                    format!("needs 16 values (one per counter value), has {}", b.len()),
                )
            })?)
        }
        None if kind == ProfileKind::AutosarP2 => {
            return Err(invalid(
                &sub("data_id_list"),
                "profile autosar-p2 needs its 16 data IDs (one per counter value)".into(),
            ));
        }
        None => None,
    };
    if kind == ProfileKind::Crc8J1850 && r.counter.is_some() != r.checksum.is_some() {
        let missing = if r.counter.is_some() {
            "checksum"
        } else {
            "counter"
        };
        return Err(invalid(
            &sub(missing),
            "crc8-j1850 takes both `counter` and `checksum`, or neither (the DBC's naming \
             convention)"
                .into(),
        ));
    }
    Ok(E2eOverride::Profile(E2eProfileOverride {
        kind,
        counter: r.counter,
        checksum: r.checksum,
        params: dbc::ProfileParams {
            data_id,
            p1_mode,
            data_id_list,
        },
    }))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// One wheel on vehicle.dbc: the smallest valid config (the mapping's tests use it too).
    pub(crate) const MINIMAL: &str = r#"
gains = "gains.toml"
[vehicle]
mass_kg = 275.0
wheel_inertia_kgm2 = 12.891
wheel_radius_m = 0.25
[[wheel]]
name = "FL"
brake_gain_nm_per_bar = 12.0
"#;

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::from_toml_str(text, Path::new("/etc/estimatord/estimatord.toml"))
    }

    #[test]
    fn minimal_config_takes_the_documented_defaults() {
        let c = parse(MINIMAL).unwrap();
        assert_eq!(c.gains_path, Path::new("/etc/estimatord/gains.toml"));
        assert_eq!(c.dbc_path, None);
        assert_eq!(c.bus, BusSpec::Can("vcan0".into()));
        assert_eq!(c.output_bus, None);
        assert_eq!(c.summary_interval, Some(Duration::from_secs(10)));
        assert_eq!(c.estimator.primary, EstimatorKind::Fuzzy);
        assert_eq!(c.estimator.fusion, Fusion::Kalman);
        assert_eq!(c.estimator.wheel_timeout, None);
        assert_eq!(c.estimator.max_counter_delta, 2);
        let w = &c.wheels[0];
        assert_eq!(w.speed_signal, "WheelSpeed_FL");
        assert_eq!(w.pressure_signal.as_deref(), Some("BrakePressure_FL"));
        assert_eq!(w.corner_speed_signal, "CornerSpeed_FL");
        assert_eq!(w.slip_signal, "Slip_FL");
        assert_eq!(w.valid_signal, "WheelValid_FL");
        assert_eq!(w.speed_unit, SpeedUnit::RadPerS);
        assert_eq!(w.pressure_unit, PressureUnit::Bar);
        assert!(c.accel.is_none());
        assert!(!c.outputs.comparison);
        assert_eq!(c.outputs.vehicle_speed_signal, "VehicleSpeed");
        assert_eq!(c.outputs.vehicle_speed_valid_signal, "VehicleSpeedValid");
        assert_eq!(c.outputs.vehicle_speed_stddev_signal, "VehicleSpeedStdDev");
        assert_eq!(c.design.envelope, Envelope::default());
        assert_eq!(c.estimator.valid_max_stddev_mps, 0.3);
        assert_eq!(c.sensors.wheel_speed_noise_radps, 0.1);
        assert_eq!(c.sensors.accel_noise_mps2, 0.1);
        assert_eq!(c.sensors.accel_bias_prior_mps2, 0.5);
        // The filter's settings are the core's defaults, on this vehicle's wheel.
        assert_eq!(
            c.fusion_settings(),
            FusionSettings {
                wheel_radius_m: 0.25,
                ..FusionSettings::default()
            }
        );
    }

    #[test]
    fn sensors_and_valid_max_stddev_reach_the_fusion_settings() {
        let text = format!(
            "{MINIMAL}[estimator]\nvalid_max_stddev_mps = 0.5\n[sensors]\n\
             wheel_speed_noise_radps = 0.2\naccel_noise_mps2 = 0.05\naccel_bias_prior_mps2 = 0.1\n\
             [outputs]\nvehicle_speed_stddev_signal = \"MySigma\"\n"
        );
        let c = parse(&text).unwrap();
        let f = c.fusion_settings();
        assert_eq!(f.wheel_speed_std_radps, 0.2);
        assert_eq!(f.accel_noise_std_mps2, 0.05);
        assert_eq!(f.initial_bias_std_mps2, 0.1);
        assert_eq!(f.valid_max_stddev_mps, 0.5);
        assert_eq!(f.wheel_radius_m, 0.25);
        assert_eq!(c.outputs.vehicle_speed_stddev_signal, "MySigma");
        // One key alone leaves the others at their defaults; a noiseless accelerometer is
        // allowed.
        let c = parse(&format!("{MINIMAL}[sensors]\naccel_noise_mps2 = 0\n")).unwrap();
        assert_eq!(
            c.sensors,
            SensorsConfig {
                accel_noise_mps2: 0.0,
                ..SensorsConfig::default()
            }
        );
    }

    #[test]
    fn bad_sensor_figures_name_their_key() {
        for (table, line, key) in [
            (
                "sensors",
                "wheel_speed_noise_radps = 0",
                "sensors.wheel_speed_noise_radps",
            ),
            (
                "sensors",
                "wheel_speed_noise_radps = -0.1",
                "sensors.wheel_speed_noise_radps",
            ),
            (
                "sensors",
                "wheel_speed_noise_radps = nan",
                "sensors.wheel_speed_noise_radps",
            ),
            (
                "sensors",
                "accel_noise_mps2 = -1",
                "sensors.accel_noise_mps2",
            ),
            (
                "sensors",
                "accel_noise_mps2 = inf",
                "sensors.accel_noise_mps2",
            ),
            (
                "sensors",
                "accel_bias_prior_mps2 = 0",
                "sensors.accel_bias_prior_mps2",
            ),
            (
                "estimator",
                "valid_max_stddev_mps = 0",
                "estimator.valid_max_stddev_mps",
            ),
            (
                "estimator",
                "valid_max_stddev_mps = -0.3",
                "estimator.valid_max_stddev_mps",
            ),
            (
                "estimator",
                "valid_max_stddev_mps = inf",
                "estimator.valid_max_stddev_mps",
            ),
        ] {
            let text = format!("{MINIMAL}[{table}]\n{line}\n");
            match parse(&text) {
                Err(e @ ConfigError::Invalid { .. }) => {
                    let ConfigError::Invalid { key: k, .. } = &e else {
                        unreachable!()
                    };
                    assert_eq!(k, key, "{line}");
                    assert!(!e.to_string().contains('\n'), "{e}");
                }
                other => panic!("{line}: {other:?}"),
            }
        }
        // Unknown keys and wrong types are parse errors that point at the key.
        for (line, name) in [
            ("wheel_speed_noise = 0.1", "wheel_speed_noise"),
            ("accel_noise_mps2 = \"high\"", "line 11, column 20"),
        ] {
            let text = format!("{MINIMAL}[sensors]\n{line}\n");
            match parse(&text) {
                Err(e @ ConfigError::Parse { .. }) => {
                    assert!(e.to_string().contains(name), "{e}")
                }
                other => panic!("{line}: {other:?}"),
            }
        }
        let text = format!("{MINIMAL}[outputs]\nvehicle_speed_stddev_signal = \"\"\n");
        assert!(matches!(
            parse(&text),
            Err(ConfigError::Invalid { key, .. }) if key == "outputs.vehicle_speed_stddev_signal"
        ));
    }

    #[test]
    fn relative_paths_resolve_against_the_config_directory() {
        let c = Config::from_toml_str(MINIMAL, Path::new("conf/estimatord.toml")).unwrap();
        assert_eq!(c.gains_path, Path::new("conf/gains.toml"));
        let c = Config::from_toml_str(MINIMAL, Path::new("estimatord.toml")).unwrap();
        assert_eq!(c.gains_path, Path::new("./gains.toml"));
        let text = MINIMAL.replace("\"gains.toml\"", "\"/var/lib/g.toml\"\ndbc = \"my.dbc\"");
        let c = Config::from_toml_str(&text, Path::new("conf/estimatord.toml")).unwrap();
        assert_eq!(c.gains_path, Path::new("/var/lib/g.toml"));
        assert_eq!(c.dbc_path.as_deref(), Some(Path::new("conf/my.dbc")));
    }

    #[test]
    fn unknown_keys_are_errors_naming_the_key() {
        let text = format!("{MINIMAL}\n[estimator]\nprimery = \"ekf\"\n");
        let e = parse(&text).unwrap_err().to_string();
        assert!(
            e.contains("primery") && e.contains("line 12, column 1"),
            "{e}"
        );
        assert!(!e.contains('\n'), "one line: {e}");
        let text = MINIMAL.replace("mass_kg", "mass");
        assert!(parse(&text).unwrap_err().to_string().contains("mass"));
    }

    #[test]
    fn bad_values_name_their_key() {
        let cases = [
            (
                MINIMAL.replace("12.0", "-1.0"),
                "wheel[0].brake_gain_nm_per_bar",
            ),
            (MINIMAL.replace("12.891", "0.0"), "vehicle"),
            (format!("bus = \"udp:1\"\n{MINIMAL}"), "bus"),
            (
                format!("summary_interval_s = -3\n{MINIMAL}"),
                "summary_interval_s",
            ),
            (
                format!("{MINIMAL}[[wheel]]\nname = \"FL\"\nbrake_gain_nm_per_bar = 1.0\n"),
                "wheel[1].name",
            ),
            (
                format!("{MINIMAL}[estimator]\nwheel_timeout_ms = 0.1\n"),
                "estimator.wheel_timeout_ms",
            ),
            (
                format!("{MINIMAL}[estimator]\nmax_counter_delta = 0\n"),
                "estimator.max_counter_delta",
            ),
            (
                format!("{MINIMAL}[estimator]\nmax_counter_delta = 256\n"),
                "estimator.max_counter_delta",
            ),
            (
                format!("{MINIMAL}[estimator]\nmax_counter_delta = -1\n"),
                "estimator.max_counter_delta",
            ),
            (
                format!("{MINIMAL}[design]\nroad = \"lava\"\n"),
                "design.road",
            ),
            (
                format!(
                    "{MINIMAL}[design.envelope]\nslip_min = 0.5\nslip_max = 0.1\nspeed_min_mps = 1\nspeed_max_mps = 30\n"
                ),
                "design.envelope",
            ),
            (
                format!("{MINIMAL}[e2e.WheelSpeedsFront]\ncounter = \"X\"\n"),
                "e2e.WheelSpeedsFront",
            ),
            (
                MINIMAL.replace("name = \"FL\"", "name = \"FL\"\nspeed_signal = \" \""),
                "wheel[0].speed_signal",
            ),
        ];
        for (text, key) in cases {
            match parse(&text) {
                Err(ConfigError::Invalid { key: k, .. }) => assert_eq!(k, key, "{text}"),
                other => panic!("{key}: {other:?}"),
            }
        }
    }

    #[test]
    fn max_counter_delta_takes_one_to_255() {
        for d in [1u8, 2, 15, 255] {
            let text = format!("{MINIMAL}[estimator]\nmax_counter_delta = {d}\n");
            assert_eq!(parse(&text).unwrap().estimator.max_counter_delta, d);
        }
        let text = format!("{MINIMAL}[estimator]\nmax_counter_delta = 2.5\n");
        assert!(matches!(parse(&text), Err(ConfigError::Parse { .. })));
    }

    #[test]
    fn wrong_types_and_units_are_parse_errors() {
        for text in [
            MINIMAL.replace("name = \"FL\"", "name = \"XX\""),
            MINIMAL.replace("name = \"FL\"", "name = \"FL\"\nspeed_unit = \"mph\""),
            MINIMAL.replace("name = \"FL\"", "name = \"FL\"\npressure_unit = \"psi\""),
            format!("{MINIMAL}[estimator]\nprimary = \"magic\"\n"),
            MINIMAL.replace("gains = \"gains.toml\"", ""),
        ] {
            assert!(
                matches!(parse(&text), Err(ConfigError::Parse { .. })),
                "{text}"
            );
        }
    }

    #[test]
    fn units_convert() {
        assert_eq!(SpeedUnit::RadPerS.to_radps_factor(0.3), 1.0);
        assert!((SpeedUnit::Rpm.to_radps_factor(0.3) * 60.0 - std::f64::consts::TAU).abs() < 1e-12);
        // 36 km/h = 10 m/s on a 0.25 m wheel = 40 rad/s.
        assert!((36.0 * SpeedUnit::KmPerH.to_radps_factor(0.25) - 40.0).abs() < 1e-12);
        assert!((250.0 * PressureUnit::KPa.to_bar_factor() - 2.5).abs() < 1e-12);
        assert!((1.5 * PressureUnit::MPa.to_bar_factor() - 15.0).abs() < 1e-12);
        assert!((AccelUnit::G.to_mps2_factor() - 9.80665).abs() < 1e-12);
    }

    #[test]
    fn e2e_overrides() {
        let text = format!(
            "{MINIMAL}[e2e.WheelSpeedsFront]\ncounter = \"A\"\nchecksum = \"B\"\n[e2e.VehicleAccel]\nenabled = false\n"
        );
        let c = parse(&text).unwrap();
        assert_eq!(
            c.e2e.get("WheelSpeedsFront"),
            Some(&E2eOverride::Signals {
                counter: "A".into(),
                checksum: "B".into()
            })
        );
        assert_eq!(c.e2e.get("VehicleAccel"), Some(&E2eOverride::Disabled));
    }

    #[test]
    fn e2e_profiles_parse_with_their_parameters() {
        let text = format!(
            "{MINIMAL}[e2e.SPEED]\nprofile = \"toyota\"\n\
             [e2e.Brake]\nprofile = \"autosar-p5\"\ndata_id = 0x1234\ncounter = \"C\"\nchecksum = \"S\"\n\
             [e2e.P1]\nprofile = \"autosar-p1\"\ndata_id = 291\ndata_id_mode = \"alternating\"\n\
             [e2e.P2]\nprofile = \"autosar-p2\"\ndata_id_list = [0,1,2,3,4,5,6,7,8,9,10,11,12,13,14,15]\n\
             [e2e.ESP_05]\nprofile = \"vw-mqb\"\n\
             [e2e.Off]\nprofile = \"none\"\n\
             [e2e.Conv]\nprofile = \"crc8-j1850\"\n"
        );
        let c = parse(&text).unwrap();
        let profile = |name: &str| match c.e2e.get(name) {
            Some(E2eOverride::Profile(p)) => p.clone(),
            other => panic!("{name}: {other:?}"),
        };
        let toyota = profile("SPEED");
        assert_eq!(toyota.kind, dbc::ProfileKind::Toyota);
        assert_eq!((toyota.counter, toyota.checksum), (None, None));
        let p5 = profile("Brake");
        assert_eq!(p5.kind, dbc::ProfileKind::AutosarP5);
        assert_eq!(p5.params.data_id, Some(0x1234));
        assert_eq!(p5.counter.as_deref(), Some("C"));
        assert_eq!(p5.checksum.as_deref(), Some("S"));
        assert_eq!(profile("P1").params.p1_mode, dbc::P1DataIdMode::Alternating);
        let list = profile("P2").params.data_id_list.unwrap();
        assert_eq!(list[15], 15);
        assert_eq!(profile("ESP_05").params.data_id_list, None);
        assert_eq!(c.e2e.get("Off"), Some(&E2eOverride::Disabled));
        assert_eq!(profile("Conv").kind, dbc::ProfileKind::Crc8J1850);
    }

    #[test]
    fn bad_e2e_tables_name_their_key() {
        let cases = [
            ("profile = \"toyata\"", "e2e.M.profile"),
            ("profile = \"autosar-p5\"", "e2e.M.data_id"),
            ("profile = \"autosar-p1\"\ndata_id = 70000", "e2e.M.data_id"),
            ("profile = \"autosar-p1\"\ndata_id = -1", "e2e.M.data_id"),
            (
                "profile = \"autosar-p1\"\ndata_id = 1\ndata_id_mode = \"odd\"",
                "e2e.M.data_id_mode",
            ),
            ("profile = \"autosar-p2\"", "e2e.M.data_id_list"),
            (
                "profile = \"autosar-p2\"\ndata_id_list = [1, 2]",
                "e2e.M.data_id_list",
            ),
            (
                "profile = \"vw-mqb\"\ndata_id_list = [256,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0]",
                "e2e.M.data_id_list",
            ),
            ("profile = \"toyota\"\ndata_id = 1", "e2e.M.data_id"),
            (
                "profile = \"honda\"\ndata_id_list = [0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0]",
                "e2e.M.data_id_list",
            ),
            (
                "profile = \"autosar-p5\"\ndata_id = 1\ndata_id_mode = \"low\"",
                "e2e.M.data_id_mode",
            ),
            (
                "profile = \"crc8-j1850\"\ncounter = \"A\"",
                "e2e.M.checksum",
            ),
            ("profile = \"toyota\"\nchecksum = \" \"", "e2e.M.checksum"),
            ("profile = \"none\"\ncounter = \"A\"", "e2e.M"),
            ("enabled = false\nprofile = \"toyota\"", "e2e.M"),
            (
                "data_id = 5\ncounter = \"A\"\nchecksum = \"B\"",
                "e2e.M.data_id",
            ),
        ];
        for (body, key) in cases {
            let text = format!("{MINIMAL}[e2e.M]\n{body}\n");
            match parse(&text) {
                Err(ConfigError::Invalid { key: k, reason, .. }) => {
                    assert_eq!(k, key, "{body}: {reason}");
                }
                other => panic!("{body}: expected an invalid key, got {other:?}"),
            }
        }
    }
}
