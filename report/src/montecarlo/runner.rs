//! Running Monte Carlo stops through the real binaries: `estimatord design` for the stop's
//! vehicle, `sim-bus run` on its scenario, `estimatord replay` of the log, and the scoring of
//! the output frames against the truth.
//!
//! Every file of run `x` sits in the work folder as `x.toml` (scenario), `x.estimatord.toml`
//! (daemon config), `x.gains.toml`, `x.log` (bus), `x.csv` (truth) and `x.out.log` (daemon
//! output), so `sim-bus run --scenario DIR/x.toml --bus log:x.log --truth x.csv` and
//! `estimatord replay --config DIR/x.estimatord.toml --input x.log --output x.out.log` repeat it.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use super::{Outcome, RunRecord, RunResult, Stop};
use crate::evaluation::{Evaluation, evaluate};

/// The binaries a run uses.
#[derive(Debug, Clone)]
pub struct Tools {
    /// `sim-bus`.
    pub sim_bus: PathBuf,
    /// `estimatord`.
    pub estimatord: PathBuf,
}

/// The files of one run.
#[derive(Debug, Clone)]
pub struct RunFiles {
    /// The scenario.
    pub scenario: PathBuf,
    /// The daemon config.
    pub config: PathBuf,
    /// The gains the config names (same folder).
    pub gains: PathBuf,
    /// The bus log.
    pub bus_log: PathBuf,
    /// The truth CSV.
    pub truth: PathBuf,
    /// The daemon's output log.
    pub output: PathBuf,
}

impl RunFiles {
    /// The files of `stop` in `dir`.
    pub fn new(dir: &Path, stop: &Stop) -> Self {
        Self::named(dir, &stop.name())
    }

    /// The files of run `name` in `dir`.
    pub fn named(dir: &Path, name: &str) -> Self {
        let file = |suffix: &str| dir.join(format!("{name}{suffix}"));
        Self {
            scenario: file(".toml"),
            config: file(".estimatord.toml"),
            gains: file(".gains.toml"),
            bus_log: file(".log"),
            truth: file(".csv"),
            output: file(".out.log"),
        }
    }

    /// The inputs that reproduce the run: scenario, config, gains.
    pub fn inputs(&self) -> [&Path; 3] {
        [&self.scenario, &self.config, &self.gains]
    }
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
}

/// Runs `cmd`; Err(what it said) when it cannot start or exits unsuccessfully.
fn run(cmd: &mut Command) -> Result<(), String> {
    let out = cmd
        .env("OPENBLAS_NUM_THREADS", "1")
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("starting {:?}: {e}", cmd.get_program()))?;
    if out.status.success() {
        return Ok(());
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    Err(format!(
        "{} exited with {}: {}",
        file_name(Path::new(cmd.get_program())),
        out.status,
        if stderr.trim().is_empty() {
            stdout.trim()
        } else {
            stderr.trim()
        }
    ))
}

/// Designs, simulates, replays and scores `stop` in `dir` (created if missing).
pub fn run_stop(stop: &Stop, tools: &Tools, dir: &Path) -> RunRecord {
    let result = run_in(stop, tools, dir);
    RunRecord {
        stop: stop.clone(),
        result,
    }
}

fn run_in(stop: &Stop, tools: &Tools, dir: &Path) -> RunResult {
    let files = RunFiles::new(dir, stop);
    let written = std::fs::create_dir_all(dir)
        .and_then(|()| std::fs::write(&files.scenario, stop.scenario_toml()))
        .and_then(|()| std::fs::write(&files.config, stop.config_toml(&file_name(&files.gains))));
    if let Err(e) = written {
        return RunResult::Failed(format!("writing the run's files in {}: {e}", dir.display()));
    }
    if let Err(e) = design(tools, &files) {
        return RunResult::DesignFailed(e);
    }
    match simulate_and_score(tools, &files, None) {
        Ok(eval) => RunResult::Scored(Outcome::from_evaluation(&eval)),
        Err(e) => RunResult::Failed(e),
    }
}

/// `estimatord design` of `files.config` into `files.gains`; Err(what it said).
pub fn design(tools: &Tools, files: &RunFiles) -> Result<(), String> {
    run(Command::new(&tools.estimatord)
        .arg("design")
        .arg("--config")
        .arg(&files.config)
        .arg("--output")
        .arg(&files.gains))
}

/// `sim-bus run` of `files.scenario` (with `--seed` when given), `estimatord replay` of its
/// log with `files.config`, and the output scored against the truth. Err says which step
/// failed and why.
pub fn simulate_and_score(
    tools: &Tools,
    files: &RunFiles,
    seed: Option<u64>,
) -> Result<Evaluation, String> {
    let mut sim = Command::new(&tools.sim_bus);
    sim.args(["run", "--scenario"])
        .arg(&files.scenario)
        .arg("--bus")
        .arg(format!("log:{}", files.bus_log.display()))
        .arg("--truth")
        .arg(&files.truth);
    if let Some(seed) = seed {
        sim.arg("--seed").arg(seed.to_string());
    }
    run(&mut sim).map_err(|e| format!("sim-bus rejected or failed the scenario: {e}"))?;
    run(Command::new(&tools.estimatord)
        .arg("replay")
        .arg("--config")
        .arg(&files.config)
        .arg("--input")
        .arg(&files.bus_log)
        .arg("--output")
        .arg(&files.output))
    .map_err(|e| format!("estimatord replay: {e}"))?;
    let read = |p: &Path| std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()));
    dbc::Database::builtin()
        .map_err(|e| e.to_string())
        .and_then(|db| {
            evaluate(&db, &read(&files.truth)?, &read(&files.output)?).map_err(|e| e.to_string())
        })
        .map_err(|e| format!("scoring: {e}"))
}

/// `f` on every item on `jobs` threads (at least one); the results come back in the items'
/// order (None only if a worker thread died).
pub fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    jobs: usize,
    f: &(dyn Fn(&T) -> R + Sync),
) -> Vec<Option<R>> {
    let next = AtomicUsize::new(0);
    let done: Mutex<Vec<Option<R>>> = Mutex::new(items.iter().map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(item) = items.get(i) else { break };
                    let result = f(item);
                    if let Ok(mut d) = done.lock() {
                        d[i] = Some(result);
                    }
                }
            });
        }
    });
    done.into_inner().unwrap_or_default()
}

/// Runs every stop on `jobs` threads (at least one); the records come back in the stops'
/// order. `on_done` sees each record as it finishes (for progress).
pub fn run_all(
    stops: &[Stop],
    tools: &Tools,
    dir: &Path,
    jobs: usize,
    on_done: &(dyn Fn(&RunRecord) + Sync),
) -> Vec<RunRecord> {
    let next = AtomicUsize::new(0);
    let done: Mutex<Vec<Option<RunRecord>>> = Mutex::new(vec![None; stops.len()]);
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(stop) = stops.get(i) else { break };
                    let record = run_stop(stop, tools, dir);
                    on_done(&record);
                    if let Ok(mut d) = done.lock() {
                        d[i] = Some(record);
                    }
                }
            });
        }
    });
    done.into_inner()
        .unwrap_or_default()
        .into_iter()
        .zip(stops)
        .map(|(r, stop)| {
            r.unwrap_or_else(|| RunRecord {
                stop: stop.clone(),
                result: RunResult::Failed("the worker thread died".into()),
            })
        })
        .collect()
}

/// Copies the inputs of each record's run from `work` into `dest` (created): the scenario,
/// the config and the gains, so `sim-bus run --scenario DEST/x.toml` and `estimatord replay
/// --config DEST/x.estimatord.toml` reproduce it. Earlier `mc-*.toml` files in `dest` are
/// removed first. Returns the copied scenario paths.
pub fn copy_inputs(
    records: &[&RunRecord],
    work: &Path,
    dest: &Path,
) -> std::io::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dest)?;
    // The worst of an earlier sweep would read as this one's: remove its run files only.
    for entry in std::fs::read_dir(dest)? {
        let path = entry?.path();
        let name = file_name(&path);
        if name.starts_with("mc-") && name.ends_with(".toml") && path.is_file() {
            std::fs::remove_file(&path)?;
        }
    }
    let mut scenarios = Vec::new();
    for r in records {
        let files = RunFiles::new(work, &r.stop);
        for src in files.inputs() {
            std::fs::copy(src, dest.join(file_name(src)))?;
        }
        scenarios.push(dest.join(file_name(&files.scenario)));
    }
    Ok(scenarios)
}
