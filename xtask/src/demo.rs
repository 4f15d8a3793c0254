//! `cargo xtask demo`: the product as a user first meets it, end to end through the real
//! binaries. For each of the paper's two scenarios `sim-bus` writes a candump log and the
//! truth CSV, `estimatord replay` estimates from the log with the default config, and
//! `report evaluate` scores the daemon's own output frames (decoded with its DBC) against
//! the truth, printing the error table and writing plots. Then `report paper` runs the
//! in-process Section IV reproduction.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result};

use crate::util;

/// The paper's two scenarios (sim-bus built-ins).
pub const SCENARIOS: &[&str] = &["dry-asphalt", "wet-cobblestone"];
/// The daemon config: the example config with the comparison estimators on.
const CONFIG: &str = "report/eval-fl.toml";
/// Where the chain writes its logs, tables' inputs and plots.
const DEMO_DIR: &str = "out/demo";
/// Where `report paper` writes its figures.
const PAPER_DIR: &str = "out/paper";

pub fn run() -> Result<()> {
    let root = util::workspace_root();
    let start = Instant::now();
    util::run(util::cargo().args([
        "build",
        "--release",
        "-p",
        "sim-bus",
        "--bin",
        "sim-bus",
        "-p",
        "estimatord",
        "--bin",
        "estimatord",
        "-p",
        "report",
        "--bin",
        "report",
    ]))?;
    let bin = util::target_dir().join("release");
    let demo_dir = root.join(DEMO_DIR);
    for scenario in SCENARIOS {
        let dir = demo_dir.join(scenario);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        chain(&bin, &root, scenario, &dir)?;
    }
    eprintln!("==> report paper: the in-process Section IV reproduction");
    util::run(
        Command::new(bin.join("report"))
            .current_dir(&root)
            .args(["paper", "--out", PAPER_DIR]),
    )?;
    println!();
    println!("Plots of the daemon's own output frames:");
    for scenario in SCENARIOS {
        println!("  {}", demo_dir.join(scenario).display());
    }
    println!(
        "Section IV reproduction figures: {}",
        root.join(PAPER_DIR).display()
    );
    eprintln!(
        "xtask demo: done in {}",
        util::fmt_duration(start.elapsed())
    );
    Ok(())
}

/// sim-bus -> candump log + truth; estimatord replay -> output log; report evaluate.
fn chain(bin: &Path, root: &Path, scenario: &str, dir: &Path) -> Result<()> {
    let input = dir.join("input.log");
    let truth = dir.join("truth.csv");
    let output = dir.join("output.log");
    let path = |p: &PathBuf| p.display().to_string();
    eprintln!("==> {scenario}: sim-bus -> {}", input.display());
    util::run(Command::new(bin.join("sim-bus")).current_dir(root).args([
        "run",
        "--scenario",
        scenario,
        "--bus",
        &format!("log:{}", path(&input)),
        "--truth",
        &path(&truth),
    ]))?;
    eprintln!(
        "==> {scenario}: estimatord replay --config {CONFIG} -> {}",
        output.display()
    );
    util::run(
        Command::new(bin.join("estimatord"))
            .current_dir(root)
            .args([
                "replay",
                "--config",
                CONFIG,
                "--input",
                &path(&input),
                "--output",
                &path(&output),
            ]),
    )?;
    println!();
    println!("## {scenario}: the daemon's output frames against the truth");
    util::run(Command::new(bin.join("report")).current_dir(root).args([
        "evaluate",
        "--truth",
        &path(&truth),
        "--log",
        &path(&output),
        "--plots",
        &path(&dir.to_path_buf()),
        "--name",
        scenario,
    ]))?;
    Ok(())
}
