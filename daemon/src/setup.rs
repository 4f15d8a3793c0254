//! Everything loaded at start: the config, the DBC, the gains, and the mapping between them.
//! Any failure here is one clear message and a non-zero exit.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use dbc::Database;
use observer::{Gains, QuarterVehicle};

use crate::config::{Config, ConfigError};
use crate::mapping::{InputRole, Mapping, MappingError, OutputRole, PeriodSource};
use crate::pipeline::Pipeline;

/// A start-up failure.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The config file.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The DBC file.
    #[error("DBC {}: {source}", path.as_deref().map_or_else(|| "(built-in vehicle.dbc)".to_owned(), |p| p.display().to_string()))]
    Dbc {
        /// `None` for the built-in DBC.
        path: Option<PathBuf>,
        /// The cause.
        source: dbc::DbcError,
    },
    /// The gains file.
    #[error(transparent)]
    Gains(#[from] observer::GainsError),
    /// The gains were designed for another vehicle.
    #[error(
        "gains file {gains_path} was designed for another vehicle: {detail}; \
         re-run `estimatord design --config {config_path}` or fix [vehicle]"
    )]
    VehicleMismatch {
        /// The gains file.
        gains_path: PathBuf,
        /// The config file.
        config_path: PathBuf,
        /// Which parameters differ.
        detail: String,
    },
    /// A DBC unit contradicts the configured unit.
    #[error(
        "config {path}: {}; fix the unit in the config, or set allow_unit_mismatch = true \
         if the DBC's unit string is wrong",
        mismatches.join("; ")
    )]
    UnitMismatch {
        /// The config file.
        path: PathBuf,
        /// One line per signal.
        mismatches: Vec<String>,
    },
    /// The config's roles do not fit the DBC.
    #[error("config {path}: {source}")]
    Mapping {
        /// The config file.
        path: PathBuf,
        /// The cause.
        source: MappingError,
    },
}

/// Config, DBC, gains and mapping, all checked.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The validated config.
    pub config: Config,
    /// The DBC the inputs are read with.
    pub database: Database,
    /// The DBC the outputs are sent with.
    pub output_database: Database,
    /// The gains.
    pub gains: Gains,
    /// The resolved roles.
    pub mapping: Mapping,
}

impl Setup {
    /// Loads the config at `path` and everything it points at.
    pub fn load(path: &Path) -> Result<Self, SetupError> {
        let config = Config::load(path)?;
        Self::from_config(config)
    }

    /// Loads the DBC and gains a validated config points at.
    pub fn from_config(config: Config) -> Result<Self, SetupError> {
        let database = load_database(&config)?;
        let gains = Gains::load(&config.gains_path)?;
        check_vehicle(&config, &gains)?;
        Self::new(config, database, gains)
    }

    /// Builds the mapping from parts already loaded (the output DBC is loaded here).
    pub fn new(config: Config, database: Database, gains: Gains) -> Result<Self, SetupError> {
        check_vehicle(&config, &gains)?;
        let output_database = load_output_database(&config)?;
        let mapping = Mapping::new(&config, &database, &output_database).map_err(|source| {
            SetupError::Mapping {
                path: config.path.clone(),
                source,
            }
        })?;
        let setup = Self {
            config,
            database,
            output_database,
            gains,
            mapping,
        };
        let mismatches = setup.unit_warnings();
        if !mismatches.is_empty() && !setup.config.allow_unit_mismatch {
            return Err(SetupError::UnitMismatch {
                path: setup.config.path.clone(),
                mismatches,
            });
        }
        Ok(setup)
    }

    /// What `check` warns about: DBC units overridden by `allow_unit_mismatch`, and input
    /// messages whose period nobody declared (their timeouts are then a guess).
    pub fn warnings(&self) -> Vec<String> {
        let mut warnings = self.unit_warnings();
        for p in &self.mapping.inputs {
            if p.period.1 == PeriodSource::Default {
                warnings.push(format!(
                    "message {} has no cycle time (no GenMsgCycleTime in the DBC, no \
                     [message.{}] cycle_ms): its timeout assumes a {} ms period; measure it \
                     with `estimatord check --config C --input LOG`",
                    p.message.name(),
                    p.message.name(),
                    p.period.0.as_millis()
                ));
            }
        }
        warnings
    }

    /// A fresh pipeline on this setup.
    pub fn pipeline(&self) -> Pipeline {
        Pipeline::from_mapping(&self.mapping, &self.config, &self.gains)
    }

    /// What the daemon will do, as `estimatord check` prints it.
    pub fn describe(&self) -> String {
        let c = &self.config;
        let m = &self.mapping;
        let mut s = String::new();
        let _ = writeln!(s, "config:    {}", c.path.display());
        let dbc_name = |p: &Option<PathBuf>| {
            p.as_deref().map_or_else(
                || "built-in vehicle.dbc".to_owned(),
                |p| p.display().to_string(),
            )
        };
        let _ = writeln!(s, "dbc:       inputs {}", dbc_name(&c.dbc_path));
        let _ = writeln!(s, "           outputs {}", dbc_name(&c.output_dbc_path));
        if !c.interfaces.is_empty() {
            let _ = writeln!(
                s,
                "interface: log lines of {} only",
                c.interfaces.join(", ")
            );
        }
        let _ = writeln!(
            s,
            "gains:     {} (gamma = {:.6}, tyre {:?})",
            c.gains_path.display(),
            self.gains.gamma,
            self.gains.tyre
        );
        let v = &c.vehicle;
        let _ = writeln!(
            s,
            "vehicle:   M = {} kg, J = {} kg·m², R = {} m (matches the gains)",
            v.mass_kg, v.wheel_inertia_kgm2, v.wheel_radius_m
        );
        let _ = writeln!(
            s,
            "estimator: primary {}, comparison {}, fusion {} of valid wheels, low speed below {} m/s",
            c.estimator.primary,
            if c.outputs.comparison {
                "linear+nonlinear+ekf"
            } else {
                "off"
            },
            c.estimator.fusion.as_str(),
            self.gains.envelope.speed_min_mps
        );
        let f = c.fusion_settings();
        let _ = writeln!(
            s,
            "kalman:    {}VehicleSpeedValid while 1σ <= {} m/s (valid_max_stddev_mps); \
             sensors: wheel speed noise {} rad/s (wheel_speed_noise_radps), accel noise {} m/s² \
             (accel_noise_mps2), accel bias prior {} m/s² (accel_bias_prior_mps2), accel bias \
             walk {} m/s²/√s (accel_bias_walk_mps2_per_sqrt_s), accel scale {} \
             (accel_scale_std), rolling radius {} (rolling_radius_std)",
            if c.estimator.fusion == crate::config::Fusion::Kalman {
                ""
            } else {
                "(unused: fusion is not kalman) "
            },
            f.valid_max_stddev_mps,
            f.wheel_speed_std_radps,
            f.accel_noise_std_mps2,
            f.initial_bias_std_mps2,
            f.bias_walk_mps2_per_sqrt_s,
            f.accel_scale_std,
            f.rolling_radius_std
        );
        let _ = writeln!(
            s,
            "counters:  alive counter steps of 1 to {} accepted (max_counter_delta); a step of k \
             counts k - 1 frames lost",
            c.estimator.max_counter_delta
        );
        let _ = writeln!(
            s,
            "bus:       in {}, out {}",
            c.bus,
            c.output_bus.as_ref().unwrap_or(&c.bus)
        );
        let ids: Vec<String> = m
            .input_ids()
            .map(|id| format!("{:03X}", id.raw()))
            .collect();
        let _ = writeln!(
            s,
            "filter:    kernel receive filter for ids {} (all else dropped)",
            ids.join(", ")
        );
        let _ = writeln!(s, "wheels:");
        for (w, cw) in m.wheels.iter().zip(&c.wheels) {
            let pressure = match (&cw.pressure_signal, w.pressure_message) {
                (Some(name), Some(id)) => format!(
                    "pressure {name} [{}] in {:#05x}, K_b = {} N·m/{}, timeout {} ms",
                    cw.pressure_unit.as_str(),
                    id & 0x1FFF_FFFF,
                    w.brake_gain_nm_per_bar,
                    if cw.pressure_unit == crate::config::PressureUnit::Raw {
                        "unit"
                    } else {
                        "bar"
                    },
                    w.pressure_timeout.as_millis()
                ),
                _ => "no pressure (braked by the brake switch; per-wheel observers not \
                      available)"
                    .to_owned(),
            };
            let _ = writeln!(
                s,
                "  {}: speed {} [{}] in {:#05x}, timeout {} ms; {pressure}",
                w.name,
                cw.speed_signal,
                cw.speed_unit.as_str(),
                w.speed_message & 0x1FFF_FFFF,
                w.speed_timeout.as_millis(),
            );
        }
        if let (Some(b), Some((id, timeout))) = (&c.brake, m.brake_switch) {
            let _ = writeln!(
                s,
                "brake:     switch {} in {:#05x} (1: braking), timeout {} ms",
                b.switch_signal,
                id & 0x1FFF_FFFF,
                timeout.as_millis()
            );
        }
        let _ = writeln!(
            s,
            "           a timed-out brake input is believed for {} ms more (pressure_hold_ms), \
             then its wheels count as brake-unknown",
            c.estimator.brake_hold.as_millis()
        );
        let _ = writeln!(s, "inputs:");
        for p in &m.inputs {
            let fields: Vec<String> = p
                .fields
                .iter()
                .map(|f| {
                    let what = match f.role {
                        InputRole::WheelSpeed(w) => format!("speed {}", wheel_name(m, w)),
                        InputRole::BrakePressure(w) => format!("pressure {}", wheel_name(m, w)),
                        InputRole::LongAccel => "accel".into(),
                        InputRole::BrakeSwitch => "brake switch".into(),
                    };
                    let unit = f.signal.unit();
                    let range = if c.signals.contains_key(f.signal.name()) {
                        if f.signal.has_range() {
                            format!(
                                "; range [{}|{}] from [signal.{}]",
                                f.signal.min(),
                                f.signal.max(),
                                f.signal.name()
                            )
                        } else {
                            format!("; no range check ([signal.{}])", f.signal.name())
                        }
                    } else if f.signal.range_derived() {
                        format!(
                            "; DBC range is the raw range, read as physical [{}|{}]",
                            f.signal.min(),
                            f.signal.max()
                        )
                    } else {
                        String::new()
                    };
                    format!(
                        "{} ({what}; DBC unit {:?}, x{} to SI{range})",
                        f.signal.name(),
                        unit,
                        f.to_si
                    )
                })
                .collect();
            let _ = writeln!(
                s,
                "  {:#05x} {} DLC {}: {}; E2E {}; period {} ms ({}), timeout {} ms{}",
                p.message.arbitration_id(),
                p.message.name(),
                p.message.size(),
                fields.join(", "),
                match &p.e2e {
                    Some(e) if e.has_counter() =>
                        format!("{} counter+checksum", e.profile().kind()),
                    Some(e) => format!("{} checksum, no counter", e.profile().kind()),
                    None => "NONE (frames are not checked)".to_owned(),
                },
                p.period.0.as_millis(),
                match p.period.1 {
                    PeriodSource::Config => "cycle_ms",
                    PeriodSource::Dbc => "GenMsgCycleTime",
                    PeriodSource::Default => "assumed: no cycle time declared",
                },
                p.timeout.as_millis(),
                if p.triggers.is_empty() {
                    String::new()
                } else {
                    let t: Vec<String> = p
                        .triggers
                        .iter()
                        .filter_map(|&i| m.outputs.get(i))
                        .map(|o| o.message.name().to_owned())
                        .collect();
                    format!("; each frame sends {}", t.join(", "))
                }
            );
        }
        let _ = writeln!(s, "outputs:");
        for p in &m.outputs {
            let fields: Vec<String> = p
                .fields
                .iter()
                .map(|f| format!("{} ({})", f.signal.name(), output_role_name(m, f.role)))
                .collect();
            let _ = writeln!(
                s,
                "  {:#05x} {} DLC {}: {}; E2E {}",
                p.message.arbitration_id(),
                p.message.name(),
                p.message.size(),
                fields.join(", "),
                if p.e2e.is_some() {
                    "counter+checksum"
                } else {
                    "none"
                }
            );
        }
        match &c.accel {
            Some(a) => {
                let mounting = if a.scale == 1.0 && a.offset_mps2 == 0.0 {
                    String::new()
                } else {
                    format!(
                        ", read as (reading - {}) / {} (offset_mps2, scale)",
                        a.offset_mps2, a.scale
                    )
                };
                let _ = writeln!(s, "accel:     {} [{}]{mounting}", a.signal, a.unit.as_str());
            }
            None => {
                let _ = writeln!(s, "accel:     none (estimators run without LongAccel)");
            }
        }
        let _ = writeln!(
            s,
            "summary:   {}",
            c.summary_interval.map_or_else(
                || "off".to_owned(),
                |d| format!("every {} s", d.as_secs_f64())
            )
        );
        s
    }

    /// Unit strings in the DBC that contradict the configured units (warnings, not errors:
    /// DBC unit strings are free text and sometimes wrong).
    pub fn unit_warnings(&self) -> Vec<String> {
        let mut warnings = Vec::new();
        for p in &self.mapping.inputs {
            for f in &p.fields {
                let dbc_unit = f.signal.unit().trim();
                let (configured, known): (&str, &[&str]) = match f.role {
                    InputRole::WheelSpeed(w) => (
                        self.config
                            .wheels
                            .get(w)
                            .map_or("", |w| w.speed_unit.as_str()),
                        &["rad/s", "rpm", "km/h"],
                    ),
                    InputRole::BrakePressure(w) => (
                        self.config
                            .wheels
                            .get(w)
                            .map_or("", |w| w.pressure_unit.as_str()),
                        &["bar", "kPa", "MPa"],
                    ),
                    InputRole::LongAccel => (
                        self.config.accel.as_ref().map_or("", |a| a.unit.as_str()),
                        &["m/s2", "g"],
                    ),
                    InputRole::BrakeSwitch => continue,
                };
                let canonical = if dbc_unit == "m/s^2" || dbc_unit == "m/s²" {
                    "m/s2"
                } else {
                    dbc_unit
                };
                // "raw" takes the DBC's value as it is, whatever its unit.
                if known.contains(&canonical) && canonical != configured && configured != "raw" {
                    warnings.push(format!(
                        "signal {} has DBC unit {dbc_unit:?} but the config says {configured:?}",
                        f.signal.name()
                    ));
                }
            }
        }
        warnings
    }
}

fn wheel_name(m: &Mapping, w: usize) -> String {
    m.wheels
        .get(w)
        .map_or_else(|| format!("#{w}"), |w| w.name.to_string())
}

fn output_role_name(m: &Mapping, role: OutputRole) -> String {
    match role {
        OutputRole::VehicleSpeed => "fused speed".into(),
        OutputRole::VehicleSpeedValid => "fused speed valid".into(),
        OutputRole::VehicleSpeedStdDev => "fused speed 1σ".into(),
        OutputRole::Mode => "mode".into(),
        OutputRole::RejectedFrames => "rejected count".into(),
        OutputRole::CornerSpeed(w) => format!("speed {}", wheel_name(m, w)),
        OutputRole::Slip(w) => format!("slip {}", wheel_name(m, w)),
        OutputRole::WheelValid(w) => format!("valid {}", wheel_name(m, w)),
        OutputRole::SpeedTimeout(w) => format!("speed timeout {}", wheel_name(m, w)),
        OutputRole::PressureTimeout(w) => format!("pressure timeout {}", wheel_name(m, w)),
        OutputRole::AccelTimeout => "accel timeout".into(),
        OutputRole::AccelFault => "accel fault".into(),
        OutputRole::WheelFault(w) => format!("fault {}", wheel_name(m, w)),
        OutputRole::Comparison(k) => format!(
            "{} fused",
            crate::pipeline::COMPARISON_KINDS
                .get(k)
                .map_or("?", |k| k.name())
        ),
    }
}

/// Loads the DBC the config names, or the built-in one.
pub fn load_database(config: &Config) -> Result<Database, SetupError> {
    match &config.dbc_path {
        None => Database::builtin().map_err(|source| SetupError::Dbc { path: None, source }),
        Some(p) => Database::from_path(p).map_err(|source| SetupError::Dbc {
            path: Some(p.clone()),
            source,
        }),
    }
}

/// Loads the DBC the outputs are sent with: the config's `output_dbc`, or the built-in one.
pub fn load_output_database(config: &Config) -> Result<Database, SetupError> {
    match &config.output_dbc_path {
        None => Database::builtin().map_err(|source| SetupError::Dbc { path: None, source }),
        Some(p) => Database::from_path(p).map_err(|source| SetupError::Dbc {
            path: Some(p.clone()),
            source,
        }),
    }
}

/// Relative difference above which two vehicle parameters are "different".
const VEHICLE_TOLERANCE: f64 = 1e-9;

fn check_vehicle(config: &Config, gains: &Gains) -> Result<(), SetupError> {
    let detail = vehicle_differences(&config.vehicle, &gains.vehicle);
    if detail.is_empty() {
        Ok(())
    } else {
        Err(SetupError::VehicleMismatch {
            gains_path: config.gains_path.clone(),
            config_path: config.path.clone(),
            detail: detail.join(", "),
        })
    }
}

fn vehicle_differences(config: &QuarterVehicle, gains: &QuarterVehicle) -> Vec<String> {
    [
        ("mass_kg", config.mass_kg, gains.mass_kg),
        (
            "wheel_inertia_kgm2",
            config.wheel_inertia_kgm2,
            gains.wheel_inertia_kgm2,
        ),
        (
            "wheel_radius_m",
            config.wheel_radius_m,
            gains.wheel_radius_m,
        ),
        ("gravity_mps2", config.gravity_mps2, gains.gravity_mps2),
    ]
    .into_iter()
    .filter(|(_, a, b)| (a - b).abs() > VEHICLE_TOLERANCE * a.abs().max(b.abs()))
    .map(|(name, a, b)| format!("{name} is {a} in the config but {b} in the gains"))
    .collect()
}
