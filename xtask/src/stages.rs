//! `cargo xtask test`: the whole suite as an ordered list of stages.
//!
//! Stages run in order and stop at the first failure, naming the stage. Each
//! stage's wall time is printed, and a summary at the end. To add a stage, add
//! one line to [`TEST_STAGES`].

use std::time::{Duration, Instant};

use anyhow::{Result, bail};

use crate::util;

/// What a stage does.
#[derive(Debug, Clone, Copy)]
pub enum Step {
    /// `cargo ARGS...` in the workspace root.
    Cargo(&'static [&'static str]),
    /// An xtask function.
    Task(fn() -> Result<()>),
}

#[derive(Debug, Clone, Copy)]
pub struct Stage {
    pub name: &'static str,
    pub step: Step,
}

impl Stage {
    pub const fn cargo(name: &'static str, args: &'static [&'static str]) -> Self {
        Self {
            name,
            step: Step::Cargo(args),
        }
    }

    pub const fn task(name: &'static str, task: fn() -> Result<()>) -> Self {
        Self {
            name,
            step: Step::Task(task),
        }
    }

    fn describe(&self) -> String {
        match self.step {
            Step::Cargo(args) => format!("cargo {}", args.join(" ")),
            Step::Task(_) => format!("cargo xtask {}", self.name),
        }
    }

    fn run(&self) -> Result<()> {
        match self.step {
            Step::Cargo(args) => util::run(util::cargo().args(args)),
            Step::Task(task) => task(),
        }
    }
}

/// The suite, in order. Debug-profile tests: the release profile would double
/// the build time in CI for no extra coverage (the demo builds release).
pub const TEST_STAGES: &[Stage] = &[
    Stage::cargo("fmt", &["fmt", "--all", "--", "--check"]),
    Stage::cargo(
        "clippy",
        &[
            "clippy",
            "--workspace",
            "--all-targets",
            "--",
            "-D",
            "warnings",
        ],
    ),
    Stage::cargo("test", &["test", "--workspace"]),
    Stage::task("fuzz-smoke", crate::fuzz::smoke),
    Stage::task("systemd-check", crate::systemd::check),
    Stage::task("package", crate::package::stage),
    Stage::task("vcan-test", crate::vcan::test_all),
];

/// Runs `stages` (all of [`TEST_STAGES`] when `only` is empty, else the named ones).
pub fn run(only: &[String]) -> Result<()> {
    for name in only {
        if !TEST_STAGES.iter().any(|s| s.name == name) {
            bail!("no stage named `{name}`; stages: {}", stage_names());
        }
    }
    let selected: Vec<&Stage> = TEST_STAGES
        .iter()
        .filter(|s| only.is_empty() || only.iter().any(|o| o == s.name))
        .collect();

    let suite_start = Instant::now();
    let mut times: Vec<(&str, Duration)> = Vec::new();
    for (i, stage) in selected.iter().enumerate() {
        eprintln!(
            "==> [{}/{}] {}: {}",
            i + 1,
            selected.len(),
            stage.name,
            stage.describe()
        );
        let start = Instant::now();
        let result = stage.run();
        let took = start.elapsed();
        if let Err(err) = result {
            print_summary(&times);
            bail!(
                "stage `{}` FAILED after {}: {err:#}",
                stage.name,
                util::fmt_duration(took)
            );
        }
        eprintln!("<== {} ok in {}", stage.name, util::fmt_duration(took));
        times.push((stage.name, took));
    }
    print_summary(&times);
    eprintln!(
        "xtask test: {} stage(s) passed in {}",
        times.len(),
        util::fmt_duration(suite_start.elapsed())
    );
    Ok(())
}

pub fn stage_names() -> String {
    TEST_STAGES
        .iter()
        .map(|s| s.name)
        .collect::<Vec<_>>()
        .join(", ")
}

fn print_summary(times: &[(&str, Duration)]) {
    if times.is_empty() {
        return;
    }
    eprintln!("xtask test: stage wall times");
    for (name, took) in times {
        eprintln!("  {name:<16} {:>8}", util::fmt_duration(*took));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_names_are_unique() {
        let mut names: Vec<&str> = TEST_STAGES.iter().map(|s| s.name).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), TEST_STAGES.len());
    }

    #[test]
    fn unknown_stage_is_an_error() {
        let err = run(&["no-such-stage".to_owned()]).unwrap_err();
        assert!(err.to_string().contains("no stage named"), "{err}");
    }
}
