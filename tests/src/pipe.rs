//! Running the real processes: `sim-bus run --bus log:-` piped into `estimatord replay
//! --input - --output -`, with a `tee` in the pipe that keeps a copy of the bus log, all as
//! separate processes joined by OS pipes.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use crate::E2eError;
use crate::bins::{binary, profile_dir, workspace_root};

/// The daemon config of the end-to-end runs: the example config with the comparison
/// estimators on (`outputs.comparison = true`).
pub fn eval_config() -> PathBuf {
    workspace_root().join("report").join("eval.toml")
}

/// A fresh scratch folder `target/e2e-tests/<tag>` (kept after the run, for a look on failure).
pub fn scratch_dir(tag: &str) -> Result<PathBuf, E2eError> {
    let target = profile_dir()
        .parent()
        .map_or_else(|| workspace_root().join("target"), Path::to_path_buf);
    let dir = target.join("e2e-tests").join(tag);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)
        .map_err(|e| E2eError::io(format!("creating {}", dir.display()), e))?;
    Ok(dir)
}

/// A command for one of the project's binaries, with the environment every process of the
/// tests gets (one OpenBLAS thread: the machines have two cores).
pub fn command(bin: &str) -> Result<Command, E2eError> {
    let mut cmd = Command::new(binary(bin)?);
    cmd.env("OPENBLAS_NUM_THREADS", "1")
        .current_dir(workspace_root());
    Ok(cmd)
}

/// What one piped run left behind.
#[derive(Debug)]
pub struct PipeRun {
    /// Its scratch folder.
    pub dir: PathBuf,
    /// The bus log as it went through the pipe (tee's copy).
    pub input_log: PathBuf,
    /// The truth CSV.
    pub truth: PathBuf,
    /// The daemon's stdout: its output frames as candump -L.
    pub output: String,
    /// The daemon's stderr (log lines and the final counters summary).
    pub daemon_stderr: String,
}

fn stderr_file(dir: &Path, name: &str) -> Result<File, E2eError> {
    let path = dir.join(name);
    File::create(&path).map_err(|e| E2eError::io(format!("creating {}", path.display()), e))
}

fn spawn_err(what: &str) -> impl Fn(std::io::Error) -> E2eError + '_ {
    move |e| E2eError::io(format!("starting {what}"), e)
}

/// `sim-bus run --scenario SCENARIO --bus log:- --truth DIR/truth.csv | tee DIR/input.log |
/// estimatord replay --config CONFIG --input - --output -`, in `scratch_dir(tag)`.
pub fn sim_to_daemon(scenario: &str, config: &Path, tag: &str) -> Result<PipeRun, E2eError> {
    sim_to_daemon_with(scenario, &[], config, tag)
}

/// [`sim_to_daemon`] with extra `sim-bus run` arguments (for example `--seed N`).
pub fn sim_to_daemon_with(
    scenario: &str,
    sim_args: &[&str],
    config: &Path,
    tag: &str,
) -> Result<PipeRun, E2eError> {
    let dir = scratch_dir(tag)?;
    let truth = dir.join("truth.csv");
    let input_log = dir.join("input.log");
    let mut sim = command("sim-bus")?
        .args(["run", "--scenario", scenario, "--bus", "log:-", "--truth"])
        .arg(&truth)
        .args(sim_args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(stderr_file(&dir, "sim-bus.stderr")?)
        .spawn()
        .map_err(spawn_err("sim-bus"))?;
    let sim_out = sim
        .stdout
        .take()
        .ok_or_else(|| E2eError::Process("sim-bus has no stdout pipe".into()))?;
    let mut tee = Command::new("tee")
        .arg(&input_log)
        .stdin(sim_out)
        .stdout(Stdio::piped())
        .stderr(stderr_file(&dir, "tee.stderr")?)
        .spawn()
        .map_err(spawn_err("tee"))?;
    let tee_out = tee
        .stdout
        .take()
        .ok_or_else(|| E2eError::Process("tee has no stdout pipe".into()))?;
    let daemon = command("estimatord")?
        .args(["replay", "--config"])
        .arg(config)
        .args(["--input", "-", "--output", "-"])
        .stdin(tee_out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(spawn_err("estimatord"))?;
    let out = daemon
        .wait_with_output()
        .map_err(|e| E2eError::io("waiting for estimatord", e))?;
    let sim_status = sim
        .wait()
        .map_err(|e| E2eError::io("waiting for sim-bus", e))?;
    let tee_status = tee.wait().map_err(|e| E2eError::io("waiting for tee", e))?;
    let daemon_stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    std::fs::write(dir.join("estimatord.stderr"), &daemon_stderr)
        .map_err(|e| E2eError::io("writing estimatord.stderr", e))?;
    std::fs::write(dir.join("output.log"), &out.stdout)
        .map_err(|e| E2eError::io("writing output.log", e))?;
    if !sim_status.success() || !tee_status.success() || !out.status.success() {
        let sim_err = std::fs::read_to_string(dir.join("sim-bus.stderr")).unwrap_or_default();
        return Err(E2eError::Process(format!(
            "pipeline for {scenario} failed: sim-bus {sim_status}, tee {tee_status}, estimatord {}\nsim-bus stderr: {sim_err}\nestimatord stderr (tail): {}",
            out.status,
            tail(&daemon_stderr, 20)
        )));
    }
    Ok(PipeRun {
        dir,
        input_log,
        truth,
        output: String::from_utf8_lossy(&out.stdout).into_owned(),
        daemon_stderr,
    })
}

/// `estimatord replay` of `input` to stdout; returns the whole process output (any status).
pub fn replay(config: &Path, input: &Path, extra: &[&str]) -> Result<Output, E2eError> {
    command("estimatord")?
        .args(["replay", "--config"])
        .arg(config)
        .arg("--input")
        .arg(input)
        .args(["--output", "-"])
        .args(extra)
        .stdin(Stdio::null())
        .output()
        .map_err(spawn_err("estimatord replay"))
}

/// The last `n` lines of `text`.
pub fn tail(text: &str, n: usize) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines
        .get(lines.len().saturating_sub(n)..)
        .unwrap_or_default()
        .join("\n")
}

/// The names of the built-in scenarios, from `sim-bus list`.
pub fn builtin_scenarios() -> Result<Vec<String>, E2eError> {
    let out = command("sim-bus")?
        .arg("list")
        .stdin(Stdio::null())
        .output()
        .map_err(spawn_err("sim-bus list"))?;
    if !out.status.success() {
        return Err(E2eError::Process(format!(
            "sim-bus list failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        )));
    }
    Ok(String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_owned)
        .collect())
}
