//! Sensor faults (issue 16, "find the sensor that lies"): each fault kind injected into Monte
//! Carlo stops (`report montecarlo --fault KIND`) or into the built-in scenarios and a Monte
//! Carlo subset (`report faults`), every subject also run without the fault, and the runs
//! tabled by fault kind × group ([`fault_table`]).
//!
//! | kind | scenario key | value | wrong from | onset |
//! |---|---|---|---|---|
//! | `accel-reversed` | `[sensors] accel_scale` | −1.0 (mounted backwards) | t = 0 | A |
//! | `accel-scale` | `[sensors] accel_scale` | 1.15 | t = 0 | A |
//! | `accel-under-reads` | `[sensors] accel_scale` | 0.97 (v̂ falls too slowly braking) | t = 0 | A |
//! | `accel-stuck` | `[sensors] accel_stuck_after_s` | T | T | T |
//! | `wheel-scale-low` | `[[wheel]] speed_scale` | 0.9 (wrong tyre size) | t = 0 | t = 0 |
//! | `wheel-scale-high` | `[[wheel]] speed_scale` | 1.1 | t = 0 | t = 0 |
//! | `wheel-stuck` | `[[wheel]] speed_stuck_after_s` | T | T | T |
//!
//! T is the brake onset (`brake_start_s`), or [`STUCK_AT_START_S`] for a stop braked from the
//! first frame. A is the first truth row at which |scale − 1| · |true acceleration| ≥
//! [`OBSERVABLE_ACCEL_ERROR_MPS2`] ([`accel_scale_onset`]): a scaled or reversed accelerometer
//! reads exactly like a healthy one while the true acceleration is 0, so its fault only shows
//! once the vehicle accelerates or brakes; a run where that never happens is
//! [`Onset::NotObservable`] (no latency, not counted in the isolations in time). A wrong tyre
//! shows at once, from the wheels rolling free. A wheel fault goes on one wheel: the first
//! `[[wheel]]` of a scenario, or one drawn for a Monte Carlo stop ([`Stop::with_fault`]). An
//! accelerometer fault is not run on a subject without an accelerometer.
//!
//! The daemon is isolated in time when the faulty sensor's `EstimatorStatus` bit is set within
//! [`BOUND_CRUISING_S`] of the onset if the vehicle was not braking then, [`BOUND_BRAKING_S`]
//! if it was; a false isolation is any other sensor's bit set (on a run without a fault: any
//! bit), or the faulty sensor's before it went wrong, see
//! [`crate::evaluation::FaultFlags::isolation_from`].
//!
//! The table's groups are split by wheel count ([`wheel_band`]): a wheel can only be checked
//! against the others when there are at least [`MIN_CROSS_CHECKED_WHEELS`] (with 2, a
//! disagreement cannot say which one is wrong; with 1 there is nothing to compare).

use std::fmt::{self, Write as _};
use std::path::{Path, PathBuf};
use std::str::FromStr;

use super::Stop;
use super::runner::{RunFiles, Tools, design, parallel_map, simulate_and_score};
use crate::evaluation::{
    ACCEL_FAULT, Evaluation, FAULT_BITS, FaultFlags, Isolation, PrimaryStats, TruthSample,
};

/// A sensor fault kind, as `--fault` names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SensorFault {
    /// The accelerometer mounted backwards: `accel_scale = -1.0`.
    AccelReversed,
    /// An accelerometer scale error: `accel_scale = 1.15`.
    AccelScale,
    /// An accelerometer that under-reads by a few percent: `accel_scale = 0.97`. Braking, the
    /// integral then falls too slowly and v̂ runs high, which no braked wheel's lower bound
    /// can catch; too small to be isolated, it must be covered by σ.
    AccelUnderReads,
    /// The accelerometer frozen from T on: `accel_stuck_after_s = T`.
    AccelStuck,
    /// One wheel reads 10 % slow: `speed_scale = 0.9`.
    WheelScaleLow,
    /// One wheel reads 10 % fast: `speed_scale = 1.1`.
    WheelScaleHigh,
    /// One wheel's speed frozen from T on: `speed_stuck_after_s = T`.
    WheelStuck,
}

impl SensorFault {
    /// Every kind, in table order.
    pub const ALL: [SensorFault; 7] = [
        SensorFault::AccelReversed,
        SensorFault::AccelScale,
        SensorFault::AccelUnderReads,
        SensorFault::AccelStuck,
        SensorFault::WheelScaleLow,
        SensorFault::WheelScaleHigh,
        SensorFault::WheelStuck,
    ];

    /// The `--fault` name.
    pub fn name(self) -> &'static str {
        match self {
            SensorFault::AccelReversed => "accel-reversed",
            SensorFault::AccelScale => "accel-scale",
            SensorFault::AccelUnderReads => "accel-under-reads",
            SensorFault::AccelStuck => "accel-stuck",
            SensorFault::WheelScaleLow => "wheel-scale-low",
            SensorFault::WheelScaleHigh => "wheel-scale-high",
            SensorFault::WheelStuck => "wheel-stuck",
        }
    }

    /// A fault of the accelerometer (else of one wheel's speed sensor).
    pub fn on_accel(self) -> bool {
        matches!(
            self,
            SensorFault::AccelReversed
                | SensorFault::AccelScale
                | SensorFault::AccelUnderReads
                | SensorFault::AccelStuck
        )
    }

    /// A frozen signal (starts at T), else a scale or sign error (there from t = 0).
    pub fn stuck(self) -> bool {
        matches!(self, SensorFault::AccelStuck | SensorFault::WheelStuck)
    }

    /// The accelerometer's `accel_scale` for a scale or sign error of it (None: another kind).
    pub fn accel_scale(self) -> Option<f64> {
        match self {
            SensorFault::AccelReversed => Some(ACCEL_REVERSED_SCALE),
            SensorFault::AccelScale => Some(ACCEL_SCALE_ERROR),
            SensorFault::AccelUnderReads => Some(ACCEL_UNDER_READ_SCALE),
            _ => None,
        }
    }
}

impl fmt::Display for SensorFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A `--fault` value that names no kind.
#[derive(Debug, thiserror::Error)]
#[error("unknown sensor fault {given:?} (expected one of {known})")]
pub struct UnknownFault {
    given: String,
    known: String,
}

impl FromStr for SensorFault {
    type Err = UnknownFault;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        SensorFault::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| UnknownFault {
                given: s.to_owned(),
                known: SensorFault::ALL.map(SensorFault::name).join(", "),
            })
    }
}

/// Onset of a stuck fault on a stop braked from the first frame, s (there is no earlier
/// brake onset to freeze at, and a sample before it to freeze).
pub const STUCK_AT_START_S: f64 = 0.2;
/// `accel-reversed`: `accel_scale`.
pub const ACCEL_REVERSED_SCALE: f64 = -1.0;
/// `accel-scale`: `accel_scale`.
pub const ACCEL_SCALE_ERROR: f64 = 1.15;
/// `accel-under-reads`: `accel_scale`.
pub const ACCEL_UNDER_READ_SCALE: f64 = 0.97;
/// `wheel-scale-low`: `speed_scale`.
pub const WHEEL_SCALE_LOW: f64 = 0.9;
/// `wheel-scale-high`: `speed_scale`.
pub const WHEEL_SCALE_HIGH: f64 = 1.1;
/// Isolation bound when the vehicle was not braking at the onset, s.
pub const BOUND_CRUISING_S: f64 = 1.0;
/// Isolation bound when it was braking at the onset, s.
pub const BOUND_BRAKING_S: f64 = 0.5;
/// The error a scaled or reversed accelerometer must make, |scale − 1| · |true acceleration|,
/// m/s², for its fault to show ([`accel_scale_onset`]).
pub const OBSERVABLE_ACCEL_ERROR_MPS2: f64 = 0.5;
/// Wheels needed to tell which one lies: with 2, a disagreement cannot say which is wrong;
/// with 1 there is nothing to compare.
pub const MIN_CROSS_CHECKED_WHEELS: usize = 3;

/// When a fault showed in a run: what the isolation latency runs from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Onset {
    /// At `s` seconds since t = 0, the vehicle braking then or not (which sets the bound).
    At {
        /// Since t = 0, s.
        s: f64,
        /// The brake was on (the bound is then [`BOUND_BRAKING_S`]).
        braking: bool,
    },
    /// Never: nothing in the run tells the faulty sensor from a healthy one.
    NotObservable,
}

impl Onset {
    /// When, s since t = 0 (None: never).
    pub fn time_s(&self) -> Option<f64> {
        match self {
            Onset::At { s, .. } => Some(*s),
            Onset::NotObservable => None,
        }
    }

    /// How soon after the onset the daemon must flag the fault, s (None: it never showed).
    pub fn bound_s(&self) -> Option<f64> {
        match self {
            Onset::At { braking: true, .. } => Some(BOUND_BRAKING_S),
            Onset::At { braking: false, .. } => Some(BOUND_CRUISING_S),
            Onset::NotObservable => None,
        }
    }
}

/// The onset of an accelerometer scale or sign error (`accel_scale = scale`) in a run with
/// `truth`: the first row at which |scale − 1| · |true acceleration| ≥
/// [`OBSERVABLE_ACCEL_ERROR_MPS2`]; [`Onset::NotObservable`] if none. It is braking when that
/// row or the next is: the acceleration at a row is differenced up to the next row's speed,
/// so a deceleration first seen at the last row before the brake is the brake's.
pub fn accel_scale_onset(scale: f64, truth: &[TruthSample]) -> Onset {
    truth
        .iter()
        .position(|t| {
            (scale - 1.0).abs() * t.accel_mps2.abs() >= OBSERVABLE_ACCEL_ERROR_MPS2 - 1e-9
        })
        .map_or(Onset::NotObservable, |i| Onset::At {
            s: truth[i].t_s,
            braking: truth[i..].iter().take(2).any(|t| t.braking),
        })
}

/// The wheel-count half of a table group: `3–4 wheels` when the wheels can be checked
/// against each other ([`MIN_CROSS_CHECKED_WHEELS`]), else `1–2 wheels`.
pub fn wheel_band(wheels: usize) -> &'static str {
    if wheels >= MIN_CROSS_CHECKED_WHEELS {
        "3–4 wheels"
    } else {
        "1–2 wheels"
    }
}

/// One fault injected into one subject.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Injection {
    /// What.
    pub kind: SensorFault,
    /// The faulty wheel (None for an accelerometer fault).
    pub wheel: Option<&'static str>,
    /// When the sensor goes wrong, s since t = 0: T for a stuck fault, 0 for a scale or sign
    /// error. When it shows is [`Injection::onset`].
    pub from_s: f64,
    /// The brake was on at `from_s`.
    pub braking_from: bool,
}

impl Injection {
    /// `kind` on a subject whose brake comes on at `brake_start_s` (`brakes`: it comes on at
    /// all); a wheel fault goes on `wheel`.
    pub fn new(kind: SensorFault, wheel: &'static str, brake_start_s: f64, brakes: bool) -> Self {
        let stuck_at_s = if brake_start_s > 0.0 {
            brake_start_s
        } else {
            STUCK_AT_START_S
        };
        let from_s = if kind.stuck() { stuck_at_s } else { 0.0 };
        Self {
            kind,
            wheel: (!kind.on_accel()).then_some(wheel),
            from_s,
            braking_from: brakes && from_s >= brake_start_s,
        }
    }

    /// When the fault shows in a run with `truth`: for the accelerometer's scale and sign faults
    /// once the true acceleration makes the scale error big enough ([`accel_scale_onset`]),
    /// for every other kind when the sensor goes wrong ([`Injection::from_s`]).
    pub fn onset(&self, truth: &[TruthSample]) -> Onset {
        match self.kind.accel_scale() {
            Some(scale) => accel_scale_onset(scale, truth),
            None => Onset::At {
                s: self.from_s,
                braking: self.braking_from,
            },
        }
    }

    /// The scenario key and its value: in `[sensors]` for an accelerometer fault, in the
    /// faulty wheel's `[[wheel]]` table otherwise.
    pub fn key(&self) -> (&'static str, f64) {
        match self.kind {
            SensorFault::AccelReversed => ("accel_scale", ACCEL_REVERSED_SCALE),
            SensorFault::AccelScale => ("accel_scale", ACCEL_SCALE_ERROR),
            SensorFault::AccelUnderReads => ("accel_scale", ACCEL_UNDER_READ_SCALE),
            SensorFault::AccelStuck => ("accel_stuck_after_s", self.from_s),
            SensorFault::WheelScaleLow => ("speed_scale", WHEEL_SCALE_LOW),
            SensorFault::WheelScaleHigh => ("speed_scale", WHEEL_SCALE_HIGH),
            SensorFault::WheelStuck => ("speed_stuck_after_s", self.from_s),
        }
    }

    /// The index in [`FAULT_BITS`] of the bit that isolates this fault.
    pub fn fault_bit(&self) -> Option<usize> {
        match self.wheel {
            None => Some(ACCEL_FAULT),
            Some(w) => crate::evaluation::wheel_fault_bit(w),
        }
    }

    /// E.g. `wheel-stuck on RL from 3.71 s`.
    pub fn label(&self) -> String {
        let mut out = self.kind.name().to_owned();
        if let Some(w) = self.wheel {
            let _ = write!(out, " on {w}");
        }
        if self.kind.stuck() {
            let _ = write!(out, " from {:.2} s", self.from_s);
        }
        out
    }
}

/// Why a fault could not be written into a scenario's TOML.
#[derive(Debug, thiserror::Error)]
pub enum InjectError {
    /// The scenario text is not TOML.
    #[error("scenario TOML: {0}")]
    Parse(#[from] toml::de::Error),
    /// The edited scenario could not be written back.
    #[error("writing the scenario TOML: {0}")]
    Write(#[from] toml::ser::Error),
    /// The faulty wheel has no `[[wheel]]` table.
    #[error("the scenario has no [[wheel]] named {0}")]
    NoWheel(String),
    /// `[sensors]` is not a table.
    #[error("`sensors` is not a table")]
    SensorsNotATable,
}

/// `text` (a scenario) with `injection`'s key set (see [`Injection::key`]); comments are lost,
/// so a first comment line says what was injected.
pub fn inject_toml(text: &str, injection: &Injection) -> Result<String, InjectError> {
    let mut doc: toml::Table = text.parse()?;
    let (key, value) = injection.key();
    let table = match injection.wheel {
        None => doc
            .entry("sensors")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or(InjectError::SensorsNotATable)?,
        Some(wheel) => doc
            .get_mut("wheel")
            .and_then(toml::Value::as_array_mut)
            .and_then(|wheels| {
                wheels
                    .iter_mut()
                    .filter_map(toml::Value::as_table_mut)
                    .find(|t| t.get("name").and_then(toml::Value::as_str) == Some(wheel))
            })
            .ok_or_else(|| InjectError::NoWheel(wheel.to_owned()))?,
    };
    table.insert(key.to_owned(), toml::Value::Float(value));
    Ok(format!(
        "# With sensor fault {} (issue 16, `report faults`).\n{}",
        injection.label(),
        toml::to_string(&doc)?
    ))
}

/// `kind` on a parsed scenario: on its first wheel, stuck from its brake onset. None for an
/// accelerometer fault when the scenario sends no acceleration.
pub fn scenario_injection(scenario: &sim_bus::Scenario, kind: SensorFault) -> Option<Injection> {
    if kind.on_accel() && !scenario.sensors.send_accel {
        return None;
    }
    let wheel = scenario.wheels.first()?.name.name();
    let c = &scenario.controller;
    Some(Injection::new(
        kind,
        wheel,
        c.brake_start_s,
        c.kind != sim_bus::ControllerKind::None,
    ))
}

/// What a scored run measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultScore {
    /// The primary's accuracy and validity over the braking phase.
    pub primary: PrimaryStats,
    /// The primary's RMSE on the same subject without the fault (None: that run has none).
    pub baseline_rmse: Option<f64>,
    /// When the fault showed (None: the run without a fault).
    pub onset: Option<Onset>,
    /// How the fault was isolated.
    pub isolation: Isolation,
}

/// The isolation of `injection` (None: no fault) that showed at `onset`, from `flags`: the
/// latency from the onset, the faulty sensor's bit false only before it went wrong.
pub fn isolation_of(
    flags: &FaultFlags,
    injection: Option<&Injection>,
    onset: Option<Onset>,
) -> Isolation {
    match injection {
        None => flags.isolation(None, 0.0),
        Some(i) => flags.isolation_from(
            i.fault_bit(),
            i.from_s,
            onset.map_or(Some(i.from_s), |o| o.time_s()),
        ),
    }
}

impl FaultScore {
    /// From a scored run with `injection` (None: the run without a fault).
    pub fn of(
        eval: &Evaluation,
        injection: Option<&Injection>,
        baseline_rmse: Option<f64>,
    ) -> Self {
        let onset = injection.map(|i| i.onset(&eval.run_truth));
        Self {
            primary: eval.primary,
            baseline_rmse,
            onset,
            isolation: isolation_of(&eval.flags, injection, onset),
        }
    }

    /// RMSE / the no-fault run's RMSE.
    pub fn rmse_ratio(&self) -> Option<f64> {
        Some(self.primary.rmse? / self.baseline_rmse?).filter(|r| r.is_finite())
    }
}

/// How one run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum FaultResult {
    /// Simulated, replayed and scored.
    Scored(FaultScore),
    /// `estimatord design` failed for the stop's vehicle: counted, not scored.
    DesignFailed(String),
    /// Anything else failed.
    Failed(String),
}

/// One run of a subject, with a fault or without.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultRun {
    /// The subject's group (`built-in`, `MC braked at start`, `MC cruise first`), which the
    /// table splits by `wheels` ([`FaultRun::table_group`]).
    pub group: String,
    /// The subject's wheels (0: unknown, the run failed before its scenario was read).
    pub wheels: usize,
    /// The run's name (the stem of its files).
    pub name: String,
    /// The subject's parameters, one line.
    pub description: String,
    /// The fault (None: the run without one).
    pub injection: Option<Injection>,
    /// What came of it.
    pub result: FaultResult,
}

impl FaultRun {
    /// The score, when scored.
    pub fn score(&self) -> Option<&FaultScore> {
        match &self.result {
            FaultResult::Scored(s) => Some(s),
            _ => None,
        }
    }

    /// Isolated within its bound (None: no fault, not scored, or the fault never showed).
    pub fn isolated_in_time(&self) -> Option<bool> {
        self.injection.as_ref()?;
        let score = self.score()?;
        Some(score.isolation.within(score.onset?.bound_s()?))
    }

    /// Scored, with a fault that never showed ([`Onset::NotObservable`]).
    pub fn not_observable(&self) -> bool {
        self.score().and_then(|s| s.onset) == Some(Onset::NotObservable)
    }

    /// The table group: the subject's group and its [`wheel_band`], e.g. `built-in, 3–4
    /// wheels` (just the group when the wheels are unknown).
    pub fn table_group(&self) -> String {
        if self.wheels == 0 {
            self.group.clone()
        } else {
            format!("{}, {}", self.group, wheel_band(self.wheels))
        }
    }
}

/// The table groups of `runs`: the subjects' groups in order of appearance, each split into
/// `3–4 wheels` then `1–2 wheels` (only those with runs).
pub fn table_groups(runs: &[FaultRun]) -> Vec<String> {
    let mut bases: Vec<&str> = Vec::new();
    for r in runs {
        if !bases.contains(&r.group.as_str()) {
            bases.push(&r.group);
        }
    }
    let mut groups: Vec<String> = Vec::new();
    for base in bases {
        let mut of_base: Vec<(usize, String)> = runs
            .iter()
            .filter(|r| r.group == base)
            .map(|r| {
                let rank = match r.wheels {
                    0 => 2,
                    n if n >= MIN_CROSS_CHECKED_WHEELS => 0,
                    _ => 1,
                };
                (rank, r.table_group())
            })
            .collect();
        of_base.sort();
        of_base.dedup();
        groups.extend(of_base.into_iter().map(|(_, g)| g));
    }
    groups
}

/// What one unit of work runs, without a fault and then with each kind.
#[derive(Debug, Clone)]
pub enum Subject {
    /// A Monte Carlo stop, with its own design and config.
    Stop(Box<Stop>),
    /// A built-in scenario name or a scenario file, at a noise seed, with a shared config.
    Scenario {
        /// Built-in name or path.
        scenario: String,
        /// `sim-bus run --seed`.
        seed: u64,
        /// The daemon config (its gains must exist).
        config: PathBuf,
    },
}

/// The group of a Monte Carlo stop.
pub fn stop_group(stop: &Stop) -> String {
    format!("MC {}", stop.family().name())
}

/// The group of the built-in scenarios (and scenario files).
pub const SCENARIO_GROUP: &str = "built-in";

fn write(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("writing {}: {e}", path.display()))
}

fn scored(
    result: Result<Evaluation, String>,
    injection: Option<&Injection>,
    baseline_rmse: Option<f64>,
) -> FaultResult {
    match result {
        Ok(eval) => FaultResult::Scored(FaultScore::of(&eval, injection, baseline_rmse)),
        Err(e) => FaultResult::Failed(e),
    }
}

/// Runs `subject` in `dir` without a fault, then with each of `kinds` that applies to it.
pub fn run_subject(
    subject: &Subject,
    kinds: &[SensorFault],
    tools: &Tools,
    dir: &Path,
) -> Vec<FaultRun> {
    if let Err(e) = std::fs::create_dir_all(dir) {
        return vec![FaultRun {
            group: String::new(),
            wheels: 0,
            name: format!("{subject:?}"),
            description: String::new(),
            injection: None,
            result: FaultResult::Failed(format!("creating {}: {e}", dir.display())),
        }];
    }
    match subject {
        Subject::Stop(stop) => run_stop(stop, kinds, tools, dir),
        Subject::Scenario {
            scenario,
            seed,
            config,
        } => run_scenario(scenario, *seed, config, kinds, tools, dir),
    }
}

fn run_stop(stop: &Stop, kinds: &[SensorFault], tools: &Tools, dir: &Path) -> Vec<FaultRun> {
    let base = RunFiles::new(dir, stop);
    let gains_name = base
        .gains
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let run = |stop: &Stop, result: FaultResult| FaultRun {
        group: stop_group(stop),
        wheels: stop.wheels.len(),
        name: stop.name(),
        description: stop.describe(),
        injection: stop.fault,
        result,
    };
    let prepared = write(&base.scenario, &stop.scenario_toml())
        .and_then(|()| write(&base.config, &stop.config_toml(&gains_name)));
    if let Err(e) = prepared {
        return vec![run(stop, FaultResult::Failed(e))];
    }
    let faulty: Vec<Stop> = kinds.iter().filter_map(|k| stop.with_fault(*k)).collect();
    if let Err(e) = design(tools, &base) {
        // Nothing of this vehicle can run: every run counts, none is scored.
        return std::iter::once(stop)
            .chain(&faulty)
            .map(|s| run(s, FaultResult::DesignFailed(e.clone())))
            .collect();
    }
    let base_result = simulate_and_score(tools, &base, None);
    let baseline_rmse = base_result.as_ref().ok().and_then(|e| e.primary.rmse);
    let mut runs = vec![run(stop, scored(base_result, None, baseline_rmse))];
    for f in &faulty {
        // The daemon does not know about the fault: same config and gains.
        let files = RunFiles {
            config: base.config.clone(),
            gains: base.gains.clone(),
            ..RunFiles::new(dir, f)
        };
        let result = write(&files.scenario, &f.scenario_toml())
            .and_then(|()| simulate_and_score(tools, &files, None));
        runs.push(run(f, scored(result, f.fault.as_ref(), baseline_rmse)));
    }
    runs
}

fn run_scenario(
    scenario: &str,
    seed: u64,
    config: &Path,
    kinds: &[SensorFault],
    tools: &Tools,
    dir: &Path,
) -> Vec<FaultRun> {
    let stem = Path::new(scenario)
        .file_stem()
        .map_or_else(|| scenario.to_owned(), |s| s.to_string_lossy().into_owned());
    let base_name = format!("{stem}-{seed}");
    let fail = |e: String| {
        vec![FaultRun {
            group: SCENARIO_GROUP.to_owned(),
            wheels: 0,
            name: base_name.clone(),
            description: scenario.to_owned(),
            injection: None,
            result: FaultResult::Failed(e),
        }]
    };
    let text = match sim_bus::BUILTIN.iter().find(|(n, _)| *n == scenario) {
        Some((_, text)) => (*text).to_owned(),
        None => match std::fs::read_to_string(scenario) {
            Ok(text) => text,
            Err(e) => return fail(format!("reading {scenario}: {e}")),
        },
    };
    let parsed = match sim_bus::Scenario::from_toml_str(&text, scenario) {
        Ok(s) => s,
        Err(e) => return fail(e.to_string()),
    };
    let description = format!("{}, seed {seed}", parsed.description);
    let files_of = |name: &str| RunFiles {
        config: config.to_path_buf(),
        ..RunFiles::named(dir, name)
    };
    let base = files_of(&base_name);
    let base_result =
        write(&base.scenario, &text).and_then(|()| simulate_and_score(tools, &base, Some(seed)));
    let baseline_rmse = base_result.as_ref().ok().and_then(|e| e.primary.rmse);
    let mut runs = vec![FaultRun {
        group: SCENARIO_GROUP.to_owned(),
        wheels: parsed.wheels.len(),
        name: base_name.clone(),
        description: description.clone(),
        injection: None,
        result: scored(base_result, None, baseline_rmse),
    }];
    for kind in kinds {
        let Some(injection) = scenario_injection(&parsed, *kind) else {
            continue;
        };
        let name = format!("{base_name}-{kind}");
        let files = files_of(&name);
        let result = inject_toml(&text, &injection)
            .map_err(|e| format!("{name}: {e}"))
            .and_then(|t| write(&files.scenario, &t))
            .and_then(|()| simulate_and_score(tools, &files, Some(seed)));
        runs.push(FaultRun {
            group: SCENARIO_GROUP.to_owned(),
            wheels: parsed.wheels.len(),
            name,
            description: description.clone(),
            injection: Some(injection),
            result: scored(result, Some(&injection), baseline_rmse),
        });
    }
    runs
}

/// Runs every subject on `jobs` threads; the runs come back in the subjects' order.
/// `on_done` sees each subject's runs as they finish (for progress).
pub fn run_subjects(
    subjects: &[Subject],
    kinds: &[SensorFault],
    tools: &Tools,
    dir: &Path,
    jobs: usize,
    on_done: &(dyn Fn(&[FaultRun]) + Sync),
) -> Vec<FaultRun> {
    parallel_map(subjects, jobs, &|s| {
        let runs = run_subject(s, kinds, tools, dir);
        on_done(&runs);
        runs
    })
    .into_iter()
    .zip(subjects)
    .flat_map(|(runs, s)| {
        runs.unwrap_or_else(|| {
            vec![FaultRun {
                group: String::new(),
                wheels: 0,
                name: format!("{s:?}"),
                description: String::new(),
                injection: None,
                result: FaultResult::Failed("the worker thread died".into()),
            }]
        })
    })
    .collect()
}

fn cell(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "–".to_owned(), |v| format!("{v:.decimals$}"))
}

/// The markdown table: one row per fault kind (none first) × table group ([`table_groups`]),
/// then the runs with a false isolation and the runs not scored.
pub fn fault_table(runs: &[FaultRun]) -> String {
    use crate::stats::{max, median};
    let groups = table_groups(runs);
    let kinds: Vec<Option<SensorFault>> = std::iter::once(None)
        .chain(SensorFault::ALL.map(Some))
        .collect();
    let mut out = String::new();
    out.push_str(
        "Primary VehicleSpeed over the braking phase, m/s; every subject is also run without \
         the fault (`none`). Groups are split by wheel count, because a wheel can only be \
         checked against the other wheels when there are at least 3 (with 2, a disagreement \
         cannot say which one is wrong; with 1 there is nothing to compare). RMSE ratio = RMSE \
         / the same subject's RMSE without the fault. Onset = the brake start for the stuck \
         faults (0.2 s for stops braked from the first frame), t = 0 for the wheel-scale \
         faults, and for the accelerometer's scale and sign faults the first truth sample with \
         |scale − 1| · |true acceleration| ≥ 0.5 m/s² (a scaled or reversed accelerometer \
         reads like a healthy one while the true acceleration is 0); not observable = runs \
         where that never happens, left out of the latency and of isolated in time. Latency \
         = onset to the first EstimatorStatus frame with the faulty sensor's bit set (over the \
         runs where it ever was); isolated in time = within 1.0 s of the onset, 0.5 s if \
         braking at it, of the runs where the fault showed. False isolations: runs where \
         another sensor's bit was set (without a fault: any bit), or the faulty one's before \
         the sensor went wrong (a stuck fault's onset).\n\n",
    );
    out.push_str(
        "| fault | group | runs (scored) | max \\|error\\| while valid, worst | RMSE ratio median / worst | valid share median | latency median / worst (s) | isolated in time | not observable | false isolations |\n",
    );
    out.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for kind in &kinds {
        for group in &groups {
            let rows: Vec<&FaultRun> = runs
                .iter()
                .filter(|r| r.table_group() == *group && r.injection.map(|i| i.kind) == *kind)
                .collect();
            if rows.is_empty() {
                continue;
            }
            let scores: Vec<&FaultScore> = rows.iter().filter_map(|r| r.score()).collect();
            let collect = |f: &dyn Fn(&FaultScore) -> Option<f64>| -> Vec<f64> {
                scores.iter().filter_map(|s| f(s)).collect()
            };
            let max_err = collect(&|s| s.primary.max_abs_valid);
            let ratio = collect(&FaultScore::rmse_ratio);
            let valid = collect(&|s| Some(s.primary.valid_share()));
            let latency = collect(&|s| s.isolation.latency_s);
            let false_count = scores
                .iter()
                .filter(|s| s.isolation.false_isolation)
                .count();
            let (ratio_cell, latency_cell, isolated_cell, unobservable_cell) = if kind.is_some() {
                let isolated = rows
                    .iter()
                    .filter(|r| r.isolated_in_time() == Some(true))
                    .count();
                let unobservable = rows.iter().filter(|r| r.not_observable()).count();
                (
                    format!("{} / {}", cell(median(&ratio), 2), cell(max(&ratio), 2)),
                    format!("{} / {}", cell(median(&latency), 2), cell(max(&latency), 2)),
                    format!("{isolated} of {}", scores.len() - unobservable),
                    unobservable.to_string(),
                )
            } else {
                let dash = || "–".to_owned();
                (dash(), dash(), dash(), dash())
            };
            let _ = writeln!(
                out,
                "| {} | {group} | {} ({}) | {} | {ratio_cell} | {} | {latency_cell} | {isolated_cell} | {unobservable_cell} | {false_count} |",
                kind.map_or("none", SensorFault::name),
                rows.len(),
                scores.len(),
                cell(max(&max_err), 3),
                median(&valid).map_or_else(|| "–".to_owned(), |v| format!("{:.1} %", 100.0 * v)),
            );
        }
    }

    let falsely: Vec<(&FaultRun, &FaultScore)> = runs
        .iter()
        .filter_map(|r| r.score().map(|s| (r, s)))
        .filter(|(_, s)| s.isolation.false_isolation)
        .collect();
    if !falsely.is_empty() {
        let _ = writeln!(out, "\nFalse isolations ({}):\n", falsely.len());
        for (r, s) in falsely {
            let flagged: Vec<&str> = FAULT_BITS
                .iter()
                .zip(s.isolation.flagged)
                .filter(|(_, on)| *on)
                .map(|(b, _)| *b)
                .collect();
            let _ = writeln!(
                out,
                "- {} ({}): {} set",
                r.name,
                r.description,
                flagged.join(", ")
            );
        }
    }
    let unscored: Vec<&FaultRun> = runs.iter().filter(|r| r.score().is_none()).collect();
    if !unscored.is_empty() {
        let _ = writeln!(out, "\nNot scored ({}):\n", unscored.len());
        for r in unscored {
            let (what, why) = match &r.result {
                FaultResult::DesignFailed(e) => ("design failed", e.as_str()),
                FaultResult::Failed(e) => ("failed", e.as_str()),
                FaultResult::Scored(_) => continue,
            };
            let why = why.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
            let _ = writeln!(out, "- {} ({}): {what}: {why}", r.name, r.description);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::FaultFlags;
    use crate::montecarlo::generate;

    #[test]
    fn kinds_round_trip_through_their_names_and_unknown_lists_them() {
        for k in SensorFault::ALL {
            assert_eq!(k.name().parse::<SensorFault>().unwrap(), k);
        }
        let e = "accel-flipped"
            .parse::<SensorFault>()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("accel-flipped") && e.contains("wheel-stuck"),
            "{e}"
        );
    }

    /// 10 ms truth rows: a cruise at 20 m/s for `cruise_s`, then a brake at `decel_mps2`.
    fn cruise_then_brake(cruise_s: f64, decel_mps2: f64, len_s: f64) -> Vec<TruthSample> {
        let truth: Vec<(u64, f64, bool)> = (1..=(len_s * 100.0).round() as u64)
            .map(|k| {
                let t = k as f64 * 0.01;
                let braking = t > cruise_s + 1e-9;
                let v = 20.0 - decel_mps2 * (t - cruise_s).max(0.0);
                (1_000_000 + k * 10_000, v, braking)
            })
            .collect();
        crate::evaluation::truth_samples(&truth, 1_000_000)
    }

    #[test]
    fn a_scale_fault_shows_once_the_truth_accelerates_and_not_at_a_constant_cruise() {
        // Cruise for 3 s, then brake at 4 m/s²: a reversed accelerometer is off by 8 m/s², a
        // 1.15 one by 0.6 m/s², both ≥ 0.5 from the first row braked (the central difference
        // there already sees half the deceleration: 2 m/s², an error of 4 or 0.3 m/s²).
        let truth = cruise_then_brake(3.0, 4.0, 5.0);
        let onset = |kind| Injection::new(kind, "FL", 3.0, true).onset(&truth);
        let Onset::At { s, braking } = onset(SensorFault::AccelReversed) else {
            panic!("{:?}", onset(SensorFault::AccelReversed));
        };
        assert!((s - 3.0).abs() < 1e-9, "the last cruise row: {s}");
        assert!(braking, "the deceleration seen there is the brake's");
        let Onset::At { s, braking } = onset(SensorFault::AccelScale) else {
            panic!("{:?}", onset(SensorFault::AccelScale));
        };
        assert!(
            (s - 3.01).abs() < 1e-9 && braking,
            "the first braked row: {s}"
        );
        assert_eq!(
            onset(SensorFault::AccelScale).bound_s(),
            Some(BOUND_BRAKING_S)
        );
        // A gentle brake, 2 m/s²: 0.3 m/s² of error at 1.15 never shows; reversed, 4 does.
        let gentle = cruise_then_brake(3.0, 2.0, 5.0);
        assert_eq!(
            accel_scale_onset(ACCEL_SCALE_ERROR, &gentle),
            Onset::NotObservable
        );
        assert!(matches!(
            accel_scale_onset(ACCEL_REVERSED_SCALE, &gentle),
            Onset::At { .. }
        ));
        // Never decelerates: neither shows, and there is no bound to be late against.
        let cruise = cruise_then_brake(10.0, 4.0, 5.0);
        assert!(cruise.iter().all(|t| t.accel_mps2 == 0.0));
        for kind in [SensorFault::AccelReversed, SensorFault::AccelScale] {
            let o = Injection::new(kind, "FL", 0.0, false).onset(&cruise);
            assert_eq!(
                (o, o.bound_s(), o.time_s()),
                (Onset::NotObservable, None, None)
            );
        }
        assert_eq!(
            accel_scale_onset(ACCEL_SCALE_ERROR, &[]),
            Onset::NotObservable
        );
        // Every other kind shows when it goes wrong, whatever the truth.
        let stuck = Injection::new(SensorFault::AccelStuck, "FL", 3.0, true);
        assert_eq!(
            stuck.onset(&cruise),
            Onset::At {
                s: 3.0,
                braking: true
            }
        );
        let tyre = Injection::new(SensorFault::WheelScaleHigh, "FL", 3.0, true);
        assert_eq!(
            tyre.onset(&truth),
            Onset::At {
                s: 0.0,
                braking: false
            }
        );
    }

    #[test]
    fn onsets_keys_and_bounds() {
        let bound = |i: &Injection| i.onset(&[]).bound_s();
        // Cruise first: stuck faults start at the brake, wheel-scale faults at t = 0 while
        // cruising.
        let stuck = Injection::new(SensorFault::WheelStuck, "RL", 3.71, true);
        assert_eq!(stuck.key(), ("speed_stuck_after_s", 3.71));
        assert_eq!((stuck.from_s, stuck.braking_from), (3.71, true));
        assert_eq!(bound(&stuck), Some(BOUND_BRAKING_S));
        assert_eq!(stuck.fault_bit(), Some(3));
        assert_eq!(stuck.label(), "wheel-stuck on RL from 3.71 s");
        let low = Injection::new(SensorFault::WheelScaleLow, "FR", 3.71, true);
        assert_eq!(low.key(), ("speed_scale", 0.9));
        assert_eq!((low.from_s, low.braking_from), (0.0, false));
        assert_eq!(bound(&low), Some(BOUND_CRUISING_S));
        assert_eq!(low.fault_bit(), Some(2));
        // Braked from the first frame: stuck at 0.2 s, every onset while braking.
        let a = Injection::new(SensorFault::AccelStuck, "FL", 0.0, true);
        assert_eq!(a.key(), ("accel_stuck_after_s", STUCK_AT_START_S));
        assert_eq!((a.wheel, a.fault_bit()), (None, Some(ACCEL_FAULT)));
        assert_eq!(bound(&a), Some(BOUND_BRAKING_S));
        let r = Injection::new(SensorFault::AccelReversed, "FL", 0.0, true);
        assert_eq!(r.key(), ("accel_scale", -1.0));
        assert_eq!((r.from_s, r.braking_from), (0.0, true));
        assert_eq!(
            Injection::new(SensorFault::AccelScale, "FL", 0.0, true).key(),
            ("accel_scale", 1.15)
        );
        assert_eq!(
            Injection::new(SensorFault::WheelScaleHigh, "FL", 0.0, true).key(),
            ("speed_scale", 1.1)
        );
        // Never braked: never braking at the onset.
        assert!(!Injection::new(SensorFault::AccelStuck, "FL", 0.0, false).braking_from);
    }

    fn wheel_table<'a>(doc: &'a toml::Table, name: &str) -> &'a toml::Table {
        doc["wheel"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w.as_table().unwrap())
            .find(|w| w["name"].as_str() == Some(name))
            .unwrap()
    }

    #[test]
    fn stop_faults_are_written_with_the_pinned_keys_and_change_nothing_else() {
        let stops: Vec<Stop> = (0..60).map(|i| generate(5, i, true)).collect();
        let mut seen_wheels = std::collections::BTreeSet::new();
        for stop in &stops {
            let plain: toml::Table = stop.scenario_toml().parse().unwrap();
            for kind in SensorFault::ALL {
                let Some(faulty) = stop.with_fault(kind) else {
                    assert!(kind.on_accel() && !stop.sensors.send_accel);
                    continue;
                };
                let f = faulty.fault.unwrap();
                assert_eq!(faulty.name(), format!("{}-{}", stop.name(), kind.name()));
                let text = faulty.scenario_toml();
                let parsed = sim_bus::Scenario::from_toml_str(&text, "generated.toml")
                    .unwrap_or_else(|e| panic!("{e}\n{text}"));
                let mut doc: toml::Table = text.parse().unwrap();
                let (key, value) = f.key();
                let removed = if let Some(w) = f.wheel {
                    seen_wheels.insert(w);
                    let table = doc["wheel"]
                        .as_array_mut()
                        .unwrap()
                        .iter_mut()
                        .map(|t| t.as_table_mut().unwrap())
                        .find(|t| t["name"].as_str() == Some(w))
                        .unwrap();
                    table.remove(key)
                } else {
                    doc["sensors"].as_table_mut().unwrap().remove(key)
                };
                assert_eq!(removed.and_then(|v| v.as_float()), Some(value), "{text}");
                // The rest of the scenario, but for its name, is the stop as drawn.
                let name = doc.insert("name".into(), plain["name"].clone());
                assert_eq!(
                    name.and_then(|n| n.as_str().map(str::to_owned)),
                    Some(faulty.name())
                );
                // A scale or sign fault replaces the scale error realism drew.
                let mut expected = plain.clone();
                if key == "accel_scale" {
                    let drawn = expected["sensors"].as_table_mut().unwrap().remove(key);
                    assert!(drawn.is_some(), "realism draws a scale error");
                }
                assert_eq!(doc, expected, "{kind}");
                let p = &parsed.sensors;
                let w = parsed
                    .wheels
                    .iter()
                    .find(|w| Some(w.name.name()) == f.wheel);
                match kind {
                    SensorFault::AccelReversed => assert_eq!(p.accel_scale, -1.0),
                    SensorFault::AccelScale => assert_eq!(p.accel_scale, 1.15),
                    SensorFault::AccelUnderReads => assert_eq!(p.accel_scale, 0.97),
                    SensorFault::AccelStuck => {
                        assert_eq!(p.accel_stuck_after_s, Some(f.from_s));
                        let expected = if stop.brake_start_s > 0.0 {
                            stop.brake_start_s
                        } else {
                            STUCK_AT_START_S
                        };
                        assert_eq!(f.from_s, expected);
                    }
                    SensorFault::WheelScaleLow => assert_eq!(w.unwrap().speed_scale, 0.9),
                    SensorFault::WheelScaleHigh => assert_eq!(w.unwrap().speed_scale, 1.1),
                    SensorFault::WheelStuck => {
                        assert_eq!(w.unwrap().speed_stuck_after_s, Some(f.from_s));
                    }
                }
            }
            // Every wheel fault of a stop is on the same wheel.
            let wheels: std::collections::BTreeSet<_> = [
                SensorFault::WheelScaleLow,
                SensorFault::WheelScaleHigh,
                SensorFault::WheelStuck,
            ]
            .iter()
            .map(|k| stop.with_fault(*k).unwrap().fault.unwrap().wheel)
            .collect();
            assert_eq!(wheels.len(), 1);
        }
        assert!(
            seen_wheels.len() >= 3,
            "the faulty wheel is drawn: {seen_wheels:?}"
        );
        // Drawing the wheel does not change the stop.
        assert_eq!(generate(5, 3, true), stops[3]);
    }

    #[test]
    fn builtin_faults_are_written_with_the_pinned_keys() {
        for (name, text) in sim_bus::BUILTIN {
            let scenario = sim_bus::Scenario::from_toml_str(text, name).unwrap();
            let first = scenario.wheels[0].name.name();
            for kind in SensorFault::ALL {
                let injection = scenario_injection(&scenario, kind).unwrap();
                let edited = inject_toml(text, &injection).unwrap();
                let doc: toml::Table = edited.parse().unwrap();
                let (key, value) = injection.key();
                let table = match injection.wheel {
                    Some(w) => {
                        assert_eq!(w, first);
                        wheel_table(&doc, w)
                    }
                    None => doc["sensors"].as_table().unwrap(),
                };
                assert_eq!(table[key].as_float(), Some(value), "{name} {kind}");
                let parsed = sim_bus::Scenario::from_toml_str(&edited, name)
                    .unwrap_or_else(|e| panic!("{name} {kind}: {e}\n{edited}"));
                // Only the fault differs from the built-in.
                let mut expected = scenario.clone();
                match kind {
                    SensorFault::AccelReversed
                    | SensorFault::AccelScale
                    | SensorFault::AccelUnderReads => {
                        expected.sensors.accel_scale = value;
                    }
                    SensorFault::AccelStuck => expected.sensors.accel_stuck_after_s = Some(value),
                    SensorFault::WheelScaleLow | SensorFault::WheelScaleHigh => {
                        expected.wheels[0].speed_scale = value;
                    }
                    SensorFault::WheelStuck => {
                        expected.wheels[0].speed_stuck_after_s = Some(value);
                    }
                }
                assert_eq!(parsed, expected, "{name} {kind}");
                let brake = scenario.controller.brake_start_s;
                if kind.stuck() {
                    assert_eq!(value, if brake > 0.0 { brake } else { 0.2 });
                }
            }
        }
        // No [sensors] table yet: one is made.
        let bare = "name = \"t\"\ninitial_speed_mps = 20.0\nseed = 1\nstop_speed_mps = 1.0\n\
                    [[wheel]]\nname = \"FR\"\nroad = \"ice\"\n";
        let i = Injection::new(SensorFault::AccelReversed, "FR", 0.0, true);
        let doc: toml::Table = inject_toml(bare, &i).unwrap().parse().unwrap();
        assert_eq!(doc["sensors"]["accel_scale"].as_float(), Some(-1.0));
        let missing = Injection::new(SensorFault::WheelStuck, "RR", 0.0, true);
        assert!(matches!(
            inject_toml(bare, &missing),
            Err(InjectError::NoWheel(w)) if w == "RR"
        ));
    }

    fn primary(rmse: f64, max_valid: f64) -> PrimaryStats {
        PrimaryStats {
            rows: 100,
            rows_with_output: 100,
            rows_with_value: 100,
            rmse: Some(rmse),
            valid_rows: 90,
            max_abs_valid: Some(max_valid),
            ..PrimaryStats::default()
        }
    }

    /// A scored run of `group` with 4 wheels; the onset is the injection's own (t = 0 for
    /// the accelerometer's scale faults, as on a braked start).
    fn run(group: &str, injection: Option<Injection>, rmse: f64, flags: [&[u64]; 5]) -> FaultRun {
        let onset = injection.map(|i| match i.kind.accel_scale() {
            Some(_) => Onset::At {
                s: 0.0,
                braking: false,
            },
            None => i.onset(&[]),
        });
        run_with(group, 4, injection, onset, rmse, flags)
    }

    fn run_with(
        group: &str,
        wheels: usize,
        injection: Option<Injection>,
        onset: Option<Onset>,
        rmse: f64,
        flags: [&[u64]; 5],
    ) -> FaultRun {
        let flags = FaultFlags {
            start_us: 0,
            set_us: flags.map(<[u64]>::to_vec),
        };
        FaultRun {
            group: group.to_owned(),
            wheels,
            name: format!("{group}-{injection:?}"),
            description: "d".into(),
            injection,
            result: FaultResult::Scored(FaultScore {
                primary: primary(rmse, 0.1 * rmse),
                baseline_rmse: Some(0.1),
                onset,
                isolation: isolation_of(&flags, injection.as_ref(), onset),
            }),
        }
    }

    #[test]
    fn the_table_counts_isolations_in_time_and_false_ones() {
        let stuck = Some(Injection::new(SensorFault::WheelStuck, "FL", 4.0, true));
        let scale = Some(Injection::new(SensorFault::AccelScale, "FL", 4.0, true));
        let runs = vec![
            run("g", None, 0.1, [&[], &[], &[], &[], &[]]),
            run("g", None, 0.1, [&[], &[], &[], &[9_000_000], &[]]),
            // Bound 0.5 s (braking at 4 s): 0.3 s is in time, 0.7 s is late.
            run("g", stuck, 0.2, [&[], &[4_300_000], &[], &[], &[]]),
            run("g", stuck, 0.4, [&[], &[4_700_000], &[], &[], &[]]),
            // Bound 1.0 s (cruising at t = 0): 0.9 s in time, with RL wrongly flagged too.
            run("g", scale, 0.3, [&[900_000], &[], &[], &[5_000_000], &[]]),
            FaultRun {
                result: FaultResult::DesignFailed("infeasible".into()),
                ..run("g", scale, 0.3, [&[], &[], &[], &[], &[]])
            },
            // Never showed: flagged anyway, which is neither a latency nor false (the sensor
            // was wrong all along), and not counted in the isolations in time.
            run_with(
                "g",
                4,
                scale,
                Some(Onset::NotObservable),
                0.5,
                [&[2_000_000], &[], &[], &[], &[]],
            ),
            // Showed at 3 s, braking: flagged at 2.5 s (already wrong: not false), and the
            // first flag from the onset 0.6 s later is late for the 0.5 s bound.
            run_with(
                "g",
                4,
                scale,
                Some(Onset::At {
                    s: 3.0,
                    braking: true,
                }),
                0.4,
                [&[2_500_000, 3_600_000], &[], &[], &[], &[]],
            ),
        ];
        let text = fault_table(&runs);
        assert!(
            text.contains("| none | g, 3–4 wheels | 2 (2) | 0.010 | – | 90.0 % | – | – | – | 1 |"),
            "{text}"
        );
        assert!(
            text.contains(
                "| wheel-stuck | g, 3–4 wheels | 2 (2) | 0.040 | 3.00 / 4.00 | 90.0 % | 0.50 / 0.70 | 1 of 2 | 0 | 0 |"
            ),
            "{text}"
        );
        assert!(
            text.contains(
                "| accel-scale | g, 3–4 wheels | 4 (3) | 0.050 | 4.00 / 5.00 | 90.0 % | 0.75 / 0.90 | 1 of 2 | 1 | 1 |"
            ),
            "{text}"
        );
        assert!(
            !text.contains("| accel-reversed |"),
            "no runs, no row: {text}"
        );
        assert!(text.contains("False isolations (2)"), "{text}");
        assert!(text.contains("WheelFault_RL set"), "{text}");
        assert!(text.contains("design failed: infeasible"), "{text}");
    }

    #[test]
    fn groups_split_by_wheel_count_cross_checked_first_and_rows_stay_fault_major() {
        assert_eq!(
            (1..=4).map(wheel_band).collect::<Vec<_>>(),
            ["1–2 wheels", "1–2 wheels", "3–4 wheels", "3–4 wheels"]
        );
        let stuck = |wheel| Some(Injection::new(SensorFault::WheelStuck, wheel, 0.0, true));
        let none = [&[][..]; 5];
        let runs = vec![
            // The built-ins come first, a 1-wheel one before a 4-wheel one.
            run_with("built-in", 1, None, None, 0.1, none),
            run_with(
                "built-in",
                1,
                stuck("FL"),
                stuck("FL").map(|i| i.onset(&[])),
                0.2,
                none,
            ),
            run_with("built-in", 4, None, None, 0.1, none),
            run_with(
                "built-in",
                4,
                stuck("RL"),
                stuck("RL").map(|i| i.onset(&[])),
                0.3,
                none,
            ),
            run_with("MC braked at start", 2, None, None, 0.1, none),
            run_with("MC braked at start", 3, None, None, 0.1, none),
            run_with("MC cruise first", 2, None, None, 0.1, none),
        ];
        assert_eq!(runs[0].table_group(), "built-in, 1–2 wheels");
        assert_eq!(runs[5].table_group(), "MC braked at start, 3–4 wheels");
        assert_eq!(
            table_groups(&runs),
            [
                "built-in, 3–4 wheels",
                "built-in, 1–2 wheels",
                "MC braked at start, 3–4 wheels",
                "MC braked at start, 1–2 wheels",
                "MC cruise first, 1–2 wheels",
            ]
        );
        // A run whose scenario was never read has no wheel count: its group alone.
        let unknown = FaultRun {
            wheels: 0,
            ..run_with("built-in", 0, None, None, 0.1, none)
        };
        assert_eq!(unknown.table_group(), "built-in");
        // Fault-major: every group of `none`, then every group of wheel-stuck.
        let text = fault_table(&runs);
        let rows: Vec<(&str, &str)> = text
            .lines()
            .filter(|l| l.starts_with("| none") || l.starts_with("| wheel-stuck"))
            .map(|l| {
                let cells: Vec<&str> = l.split(" | ").collect();
                (cells[0].trim_start_matches("| "), cells[1])
            })
            .collect();
        assert_eq!(
            rows,
            [
                ("none", "built-in, 3–4 wheels"),
                ("none", "built-in, 1–2 wheels"),
                ("none", "MC braked at start, 3–4 wheels"),
                ("none", "MC braked at start, 1–2 wheels"),
                ("none", "MC cruise first, 1–2 wheels"),
                ("wheel-stuck", "built-in, 3–4 wheels"),
                ("wheel-stuck", "built-in, 1–2 wheels"),
            ]
        );
        assert!(
            text.contains("| none | built-in, 3–4 wheels | 1 (1) |")
                && text.contains("| wheel-stuck | built-in, 1–2 wheels | 1 (1) | 0.020 |"),
            "each row counts only its own wheel band: {text}"
        );
        assert!(text.contains("at least 3"), "the caption says why: {text}");
    }
}
