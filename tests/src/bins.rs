//! The real binaries: found in cargo's target dir, built there first when missing or older
//! than their sources.
//!
//! `cargo test --workspace` already builds `estimatord` and `sim-bus` (their packages have
//! integration tests), so the build below is a no-op there. Run alone (`cargo test -p
//! e2e-tests`), it builds them with the profile of the running test binary. The staleness
//! test is a superset of what cargo looks at, so at worst it asks cargo once too often.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::SystemTime;

use crate::E2eError;

/// The binaries the tests run, with their packages.
pub const BINARIES: &[(&str, &str)] = &[("estimatord", "estimatord"), ("sim-bus", "sim-bus")];

/// Sources whose change must rebuild the binaries (folders are walked).
const SOURCES: &[&str] = &[
    "Cargo.toml",
    "Cargo.lock",
    "daemon/Cargo.toml",
    "daemon/src",
    "sim-bus/Cargo.toml",
    "sim-bus/src",
    "sim-bus/scenarios",
    "observer/Cargo.toml",
    "observer/src",
    "dbc/Cargo.toml",
    "dbc/src",
    "dbc/vehicle.dbc",
    "canbus/Cargo.toml",
    "canbus/src",
];

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest
        .parent()
        .map_or_else(|| manifest.to_path_buf(), Path::to_path_buf)
}

/// The profile folder of the running binary (`target/debug` for `target/debug/deps/x-123`).
pub fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().ok();
    let from_exe = exe.as_deref().and_then(|exe| {
        let dir = exe.parent()?;
        if dir.file_name()? == "deps" {
            dir.parent().map(Path::to_path_buf)
        } else {
            Some(dir.to_path_buf())
        }
    });
    from_exe.unwrap_or_else(|| workspace_root().join("target").join("debug"))
}

/// Path of binary `name`, built first if needed (once per process).
pub fn binary(name: &str) -> Result<PathBuf, E2eError> {
    static BUILT: OnceLock<Result<(), String>> = OnceLock::new();
    BUILT
        .get_or_init(|| ensure_built(&profile_dir()))
        .clone()
        .map_err(E2eError::Process)?;
    Ok(profile_dir().join(name))
}

fn ensure_built(dir: &Path) -> Result<(), String> {
    let newest_source = SOURCES
        .iter()
        .map(|s| newest_mtime(&workspace_root().join(s)))
        .max()
        .flatten();
    let stale = BINARIES.iter().any(|(bin, _)| {
        let built = std::fs::metadata(dir.join(bin)).and_then(|m| m.modified());
        match (built, newest_source) {
            (Ok(built), Some(src)) => built < src,
            (Ok(_), None) => false,
            (Err(_), _) => true,
        }
    });
    if !stale {
        return Ok(());
    }
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(workspace_root()).arg("build");
    match dir.file_name().and_then(|n| n.to_str()) {
        Some("debug") | None => {}
        Some("release") => {
            cmd.arg("--release");
        }
        Some(profile) => {
            cmd.args(["--profile", profile]);
        }
    }
    for (bin, package) in BINARIES {
        cmd.args(["-p", package, "--bin", bin]);
    }
    eprintln!("e2e-tests: building {BINARIES:?} into {}", dir.display());
    let status = cmd
        .status()
        .map_err(|e| format!("could not run cargo build: {e}"))?;
    if !status.success() {
        return Err(format!("cargo build of {BINARIES:?} failed ({status})"));
    }
    for (bin, _) in BINARIES {
        if !dir.join(bin).is_file() {
            return Err(format!(
                "cargo build succeeded but {} is missing",
                dir.join(bin).display()
            ));
        }
    }
    Ok(())
}

/// Newest modification time under `path` (skipping `target` folders and dotfiles).
fn newest_mtime(path: &Path) -> Option<SystemTime> {
    let meta = std::fs::metadata(path).ok()?;
    if meta.is_file() {
        return meta.modified().ok();
    }
    std::fs::read_dir(path)
        .ok()?
        .filter_map(Result::ok)
        .filter(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            !name.starts_with('.') && name != "target"
        })
        .filter_map(|e| newest_mtime(&e.path()))
        .max()
}
