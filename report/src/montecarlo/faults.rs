//! Sensor faults (issue 16, "find the sensor that lies"): each fault kind injected into Monte
//! Carlo stops (`report montecarlo --fault KIND`) or into the built-in scenarios and a Monte
//! Carlo subset (`report faults`), every subject also run without the fault, and the runs
//! tabled by fault kind × group ([`fault_table`]).
//!
//! | kind | scenario key | value | onset |
//! |---|---|---|---|
//! | `accel-reversed` | `[sensors] accel_scale` | −1.0 (mounted backwards) | t = 0 |
//! | `accel-scale` | `[sensors] accel_scale` | 1.15 | t = 0 |
//! | `accel-stuck` | `[sensors] accel_stuck_after_s` | T | T |
//! | `wheel-scale-low` | `[[wheel]] speed_scale` | 0.9 (wrong tyre size) | t = 0 |
//! | `wheel-scale-high` | `[[wheel]] speed_scale` | 1.1 | t = 0 |
//! | `wheel-stuck` | `[[wheel]] speed_stuck_after_s` | T | T |
//!
//! T is the brake onset (`brake_start_s`), or [`STUCK_AT_START_S`] for a stop braked from the
//! first frame. A wheel fault goes on one wheel: the first `[[wheel]]` of a scenario, or one
//! drawn for a Monte Carlo stop ([`Stop::with_fault`]). An accelerometer fault is not run on a
//! subject without an accelerometer.
//!
//! The daemon is isolated in time when the faulty sensor's `EstimatorStatus` bit is set within
//! [`BOUND_CRUISING_S`] of the onset if the vehicle was not braking then, [`BOUND_BRAKING_S`]
//! if it was; a false isolation is any other sensor's bit set (on a run without a fault: any
//! bit), see [`crate::evaluation::FaultFlags::isolation`].

use std::fmt::{self, Write as _};
use std::path::{Path, PathBuf};
use std::str::FromStr;

use super::Stop;
use super::runner::{RunFiles, Tools, design, parallel_map, simulate_and_score};
use crate::evaluation::{ACCEL_FAULT, Evaluation, FAULT_BITS, Isolation, PrimaryStats};

/// A sensor fault kind, as `--fault` names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SensorFault {
    /// The accelerometer mounted backwards: `accel_scale = -1.0`.
    AccelReversed,
    /// An accelerometer scale error: `accel_scale = 1.15`.
    AccelScale,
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
    pub const ALL: [SensorFault; 6] = [
        SensorFault::AccelReversed,
        SensorFault::AccelScale,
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
            SensorFault::AccelReversed | SensorFault::AccelScale | SensorFault::AccelStuck
        )
    }

    /// A frozen signal (starts at T), else a scale or sign error (there from t = 0).
    pub fn stuck(self) -> bool {
        matches!(self, SensorFault::AccelStuck | SensorFault::WheelStuck)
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
/// `wheel-scale-low`: `speed_scale`.
pub const WHEEL_SCALE_LOW: f64 = 0.9;
/// `wheel-scale-high`: `speed_scale`.
pub const WHEEL_SCALE_HIGH: f64 = 1.1;
/// Isolation bound when the vehicle was not braking at the onset, s.
pub const BOUND_CRUISING_S: f64 = 1.0;
/// Isolation bound when it was braking at the onset, s.
pub const BOUND_BRAKING_S: f64 = 0.5;

/// One fault injected into one subject.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Injection {
    /// What.
    pub kind: SensorFault,
    /// The faulty wheel (None for an accelerometer fault).
    pub wheel: Option<&'static str>,
    /// When the fault begins, s since t = 0.
    pub onset_s: f64,
    /// The brake was on at the onset (the bound is then [`BOUND_BRAKING_S`]).
    pub braking_at_onset: bool,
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
        let onset_s = if kind.stuck() { stuck_at_s } else { 0.0 };
        Self {
            kind,
            wheel: (!kind.on_accel()).then_some(wheel),
            onset_s,
            braking_at_onset: brakes && onset_s >= brake_start_s,
        }
    }

    /// The scenario key and its value: in `[sensors]` for an accelerometer fault, in the
    /// faulty wheel's `[[wheel]]` table otherwise.
    pub fn key(&self) -> (&'static str, f64) {
        match self.kind {
            SensorFault::AccelReversed => ("accel_scale", ACCEL_REVERSED_SCALE),
            SensorFault::AccelScale => ("accel_scale", ACCEL_SCALE_ERROR),
            SensorFault::AccelStuck => ("accel_stuck_after_s", self.onset_s),
            SensorFault::WheelScaleLow => ("speed_scale", WHEEL_SCALE_LOW),
            SensorFault::WheelScaleHigh => ("speed_scale", WHEEL_SCALE_HIGH),
            SensorFault::WheelStuck => ("speed_stuck_after_s", self.onset_s),
        }
    }

    /// The index in [`FAULT_BITS`] of the bit that isolates this fault.
    pub fn fault_bit(&self) -> Option<usize> {
        match self.wheel {
            None => Some(ACCEL_FAULT),
            Some(w) => crate::evaluation::wheel_fault_bit(w),
        }
    }

    /// How soon after the onset the daemon must flag it, s.
    pub fn bound_s(&self) -> f64 {
        if self.braking_at_onset {
            BOUND_BRAKING_S
        } else {
            BOUND_CRUISING_S
        }
    }

    /// E.g. `wheel-stuck on RL from 3.71 s`.
    pub fn label(&self) -> String {
        let mut out = self.kind.name().to_owned();
        if let Some(w) = self.wheel {
            let _ = write!(out, " on {w}");
        }
        if self.kind.stuck() {
            let _ = write!(out, " from {:.2} s", self.onset_s);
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
    /// How the fault was isolated.
    pub isolation: Isolation,
}

impl FaultScore {
    /// From a scored run with `injection` (None: the run without a fault).
    pub fn of(
        eval: &Evaluation,
        injection: Option<&Injection>,
        baseline_rmse: Option<f64>,
    ) -> Self {
        Self {
            primary: eval.primary,
            baseline_rmse,
            isolation: eval.flags.isolation(
                injection.and_then(Injection::fault_bit),
                injection.map_or(0.0, |i| i.onset_s),
            ),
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
    /// The table group (`built-in`, `MC braked at start`, `MC cruise first`).
    pub group: String,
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

    /// Isolated within its bound (None: no fault, or not scored).
    pub fn isolated_in_time(&self) -> Option<bool> {
        let i = self.injection.as_ref()?;
        Some(self.score()?.isolation.within(i.bound_s()))
    }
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

/// The markdown table: one row per fault kind (none first) × group (in order of appearance),
/// then the runs with a false isolation and the runs not scored.
pub fn fault_table(runs: &[FaultRun]) -> String {
    use crate::stats::{max, median};
    let mut groups: Vec<&str> = Vec::new();
    for r in runs {
        if !groups.contains(&r.group.as_str()) {
            groups.push(&r.group);
        }
    }
    let kinds: Vec<Option<SensorFault>> = std::iter::once(None)
        .chain(SensorFault::ALL.map(Some))
        .collect();
    let mut out = String::new();
    out.push_str(
        "Primary VehicleSpeed over the braking phase, m/s; every subject is also run without \
         the fault (`none`). RMSE ratio = RMSE / the same subject's RMSE without the fault. \
         Latency = onset to the first EstimatorStatus frame with the faulty sensor's bit set \
         (over the runs where it ever was); isolated in time = within 1.0 s of the onset, \
         0.5 s if braking at it. False isolations: runs where another sensor's bit was set (without a fault: any \
         bit), or the faulty one's before the onset.\n\n",
    );
    out.push_str(
        "| fault | group | runs (scored) | max \\|error\\| while valid, worst | RMSE ratio median / worst | valid share median | latency median / worst (s) | isolated in time | false isolations |\n",
    );
    out.push_str("|---|---|---|---|---|---|---|---|---|\n");
    for kind in &kinds {
        for group in &groups {
            let rows: Vec<&FaultRun> = runs
                .iter()
                .filter(|r| r.group == *group && r.injection.map(|i| i.kind) == *kind)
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
            let (ratio_cell, latency_cell, isolated_cell) = if kind.is_some() {
                let isolated = rows
                    .iter()
                    .filter(|r| r.isolated_in_time() == Some(true))
                    .count();
                (
                    format!("{} / {}", cell(median(&ratio), 2), cell(max(&ratio), 2)),
                    format!("{} / {}", cell(median(&latency), 2), cell(max(&latency), 2)),
                    format!("{isolated} of {}", scores.len()),
                )
            } else {
                ("–".to_owned(), "–".to_owned(), "–".to_owned())
            };
            let _ = writeln!(
                out,
                "| {} | {group} | {} ({}) | {} | {ratio_cell} | {} | {latency_cell} | {isolated_cell} | {false_count} |",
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

    #[test]
    fn onsets_keys_and_bounds() {
        // Cruise first: stuck faults start at the brake, scale faults at t = 0 while cruising.
        let stuck = Injection::new(SensorFault::WheelStuck, "RL", 3.71, true);
        assert_eq!(stuck.key(), ("speed_stuck_after_s", 3.71));
        assert_eq!((stuck.onset_s, stuck.braking_at_onset), (3.71, true));
        assert_eq!(stuck.bound_s(), BOUND_BRAKING_S);
        assert_eq!(stuck.fault_bit(), Some(3));
        assert_eq!(stuck.label(), "wheel-stuck on RL from 3.71 s");
        let low = Injection::new(SensorFault::WheelScaleLow, "FR", 3.71, true);
        assert_eq!(low.key(), ("speed_scale", 0.9));
        assert_eq!((low.onset_s, low.braking_at_onset), (0.0, false));
        assert_eq!(low.bound_s(), BOUND_CRUISING_S);
        assert_eq!(low.fault_bit(), Some(2));
        // Braked from the first frame: stuck at 0.2 s, every onset while braking.
        let a = Injection::new(SensorFault::AccelStuck, "FL", 0.0, true);
        assert_eq!(a.key(), ("accel_stuck_after_s", STUCK_AT_START_S));
        assert_eq!((a.wheel, a.fault_bit()), (None, Some(ACCEL_FAULT)));
        assert_eq!(a.bound_s(), BOUND_BRAKING_S);
        let r = Injection::new(SensorFault::AccelReversed, "FL", 0.0, true);
        assert_eq!(r.key(), ("accel_scale", -1.0));
        assert!(r.braking_at_onset);
        assert_eq!(
            Injection::new(SensorFault::AccelScale, "FL", 0.0, true).key(),
            ("accel_scale", 1.15)
        );
        assert_eq!(
            Injection::new(SensorFault::WheelScaleHigh, "FL", 0.0, true).key(),
            ("speed_scale", 1.1)
        );
        // Never braked: never braking at the onset.
        assert!(!Injection::new(SensorFault::AccelStuck, "FL", 0.0, false).braking_at_onset);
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
                assert_eq!(doc, plain, "{kind}");
                let p = &parsed.sensors;
                let w = parsed
                    .wheels
                    .iter()
                    .find(|w| Some(w.name.name()) == f.wheel);
                match kind {
                    SensorFault::AccelReversed => assert_eq!(p.accel_scale, -1.0),
                    SensorFault::AccelScale => assert_eq!(p.accel_scale, 1.15),
                    SensorFault::AccelStuck => {
                        assert_eq!(p.accel_stuck_after_s, Some(f.onset_s));
                        let expected = if stop.brake_start_s > 0.0 {
                            stop.brake_start_s
                        } else {
                            STUCK_AT_START_S
                        };
                        assert_eq!(f.onset_s, expected);
                    }
                    SensorFault::WheelScaleLow => assert_eq!(w.unwrap().speed_scale, 0.9),
                    SensorFault::WheelScaleHigh => assert_eq!(w.unwrap().speed_scale, 1.1),
                    SensorFault::WheelStuck => {
                        assert_eq!(w.unwrap().speed_stuck_after_s, Some(f.onset_s));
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
                    SensorFault::AccelReversed | SensorFault::AccelScale => {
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

    fn run(group: &str, injection: Option<Injection>, rmse: f64, flags: [&[u64]; 5]) -> FaultRun {
        let flags = FaultFlags {
            start_us: 0,
            set_us: flags.map(<[u64]>::to_vec),
        };
        FaultRun {
            group: group.to_owned(),
            name: format!("{group}-{injection:?}"),
            description: "d".into(),
            injection,
            result: FaultResult::Scored(FaultScore {
                primary: primary(rmse, 0.1 * rmse),
                baseline_rmse: Some(0.1),
                isolation: flags.isolation(
                    injection.and_then(|i| i.fault_bit()),
                    injection.map_or(0.0, |i| i.onset_s),
                ),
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
        ];
        let text = fault_table(&runs);
        assert!(
            text.contains("| none | g | 2 (2) | 0.010 | – | 90.0 % | – | – | 1 |"),
            "{text}"
        );
        assert!(
            text.contains(
                "| wheel-stuck | g | 2 (2) | 0.040 | 3.00 / 4.00 | 90.0 % | 0.50 / 0.70 | 1 of 2 | 0 |"
            ),
            "{text}"
        );
        assert!(
            text.contains(
                "| accel-scale | g | 2 (1) | 0.030 | 3.00 / 3.00 | 90.0 % | 0.90 / 0.90 | 1 of 1 | 1 |"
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
}
