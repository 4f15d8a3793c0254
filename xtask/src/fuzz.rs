//! `cargo xtask fuzz-smoke`: every cargo-fuzz target in `fuzz/` for a few seconds from its
//! committed corpus. Any crash, leak, timeout or build failure fails the stage.
//!
//! The fuzz crate is its own workspace (excluded from the main one) and needs nightly flags
//! (`-Zsanitizer=address`, sancov passes), which `RUSTC_BOOTSTRAP=1` unlocks on this stable
//! toolchain. New inputs go to a scratch corpus under `fuzz/target/`, so a CI run never
//! dirties the committed corpora.

use std::fs;
use std::path::Path;

use anyhow::{Context, Result, bail};

use crate::util;

/// The targets in `fuzz/fuzz_targets/`, each with a committed corpus in `fuzz/corpus/<name>/`.
pub const TARGETS: &[&str] = &["candump_line", "frame_decode", "config_load", "dbc_load"];

/// Seconds of fuzzing per target.
const SMOKE_SECONDS: u32 = 20;

/// Builds and runs each target for [`SMOKE_SECONDS`] from its committed corpus.
pub fn smoke() -> Result<()> {
    ensure_cargo_fuzz()?;
    let fuzz_dir = util::workspace_root().join("fuzz");
    for target in TARGETS {
        let corpus = fuzz_dir.join("corpus").join(target);
        let seeds = count_files(&corpus)?;
        if seeds == 0 {
            bail!("fuzz corpus {} is empty", corpus.display());
        }
        let scratch = fuzz_dir.join("target").join("smoke-corpus").join(target);
        if scratch.exists() {
            fs::remove_dir_all(&scratch)
                .with_context(|| format!("could not clear {}", scratch.display()))?;
        }
        fs::create_dir_all(&scratch)
            .with_context(|| format!("could not create {}", scratch.display()))?;
        eprintln!("fuzz-smoke: {target} for {SMOKE_SECONDS} s from {seeds} corpus file(s)");
        let mut cmd = util::cargo();
        cmd.current_dir(&fuzz_dir)
            .env("RUSTC_BOOTSTRAP", "1")
            // Optimised, with debug assertions and overflow checks: an overflow on bus input
            // is a bug even where a release build would wrap silently.
            .args(["fuzz", "run", "-O", "-a", target])
            .arg(&scratch)
            .arg(&corpus)
            .arg("--")
            .arg(format!("-max_total_time={SMOKE_SECONDS}"))
            .args(["-timeout=10", "-print_final_stats=1"]);
        util::run(&mut cmd).with_context(|| {
            format!(
                "fuzz target {target} failed: the crashing input is in fuzz/artifacts/{target}/"
            )
        })?;
    }
    Ok(())
}

/// Installs cargo-fuzz when `cargo fuzz` is not available; fails if it cannot.
fn ensure_cargo_fuzz() -> Result<()> {
    if util::succeeds(util::cargo().args(["fuzz", "--version"])) {
        return Ok(());
    }
    eprintln!("fuzz-smoke: cargo-fuzz missing, installing it");
    util::run(util::cargo().args(["install", "cargo-fuzz", "--locked"]))
        .context("could not install cargo-fuzz (needed by the fuzz-smoke stage)")?;
    if !util::succeeds(util::cargo().args(["fuzz", "--version"])) {
        bail!(
            "cargo-fuzz was installed but `cargo fuzz --version` still fails (is ~/.cargo/bin on PATH?)"
        );
    }
    Ok(())
}

fn count_files(dir: &Path) -> Result<usize> {
    let entries = fs::read_dir(dir)
        .with_context(|| format!("could not read fuzz corpus {}", dir.display()))?;
    let mut n = 0;
    for entry in entries {
        if entry?.file_type()?.is_file() {
            n += 1;
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_target_has_a_source_and_a_corpus() {
        let fuzz_dir = util::workspace_root().join("fuzz");
        for target in TARGETS {
            let src = fuzz_dir.join("fuzz_targets").join(format!("{target}.rs"));
            assert!(src.is_file(), "missing {}", src.display());
            let corpus = fuzz_dir.join("corpus").join(target);
            assert!(
                count_files(&corpus).unwrap() > 0,
                "empty {}",
                corpus.display()
            );
        }
    }
}
