//! Debian packages unpacked into a cache folder without installing them: fetched with
//! `apt-get download`, unpacked with `dpkg -x` into a scratch tree, completed by the caller,
//! marked and published with one rename, so a run killed midway leaves no half tree behind.
//! The guest kernel and, where apt cannot install it, qemu come this way.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};

use crate::util::{self, Privilege};

/// Present in a tree once it is complete.
const COMPLETE_MARKER: &str = ".xtask-complete";

/// Whether `root` holds a completely unpacked tree.
pub fn is_complete(root: &Path) -> bool {
    root.join(COMPLETE_MARKER).exists()
}

/// Unpacks `packages` into `root`, once. `finish` gets the scratch tree and the `.deb` files
/// to complete it (an index, a check that it runs) before it is published. A concurrent run
/// that publishes first wins, which is fine.
pub fn unpack(
    root: &Path,
    packages: &[&str],
    finish: impl FnOnce(&Path, &[PathBuf]) -> Result<()>,
) -> Result<()> {
    if is_complete(root) {
        return Ok(());
    }
    let parent = root.parent().context("an unpack root has no parent")?;
    fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    remove_dead_fetches(parent);
    let scratch = parent.join(format!(".fetch-{}", std::process::id()));
    let _ = fs::remove_dir_all(&scratch);
    fs::create_dir_all(&scratch)?;
    let result = (|| -> Result<()> {
        for package in packages {
            download(package, &scratch)?;
        }
        let debs: Vec<PathBuf> = fs::read_dir(&scratch)?
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "deb"))
            .collect();
        if debs.is_empty() {
            bail!("apt-get download produced no .deb");
        }
        let tree = scratch.join("tree");
        for deb in &debs {
            util::run(Command::new("dpkg").arg("-x").arg(deb).arg(&tree))?;
        }
        finish(&tree, &debs)?;
        fs::write(tree.join(COMPLETE_MARKER), packages.join("\n") + "\n")?;
        if fs::rename(&tree, root).is_err() && !is_complete(root) {
            bail!(
                "could not move {} into {}",
                packages.join(" "),
                root.display()
            );
        }
        Ok(())
    })();
    let _ = fs::remove_dir_all(&scratch);
    result
}

/// Removes `.fetch-PID` folders of runs that were killed mid-download.
fn remove_dead_fetches(dir: &Path) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.filter_map(Result::ok) {
        let name = entry.file_name().to_string_lossy().into_owned();
        let dead = name
            .strip_prefix(".fetch-")
            .and_then(|pid| pid.parse::<u32>().ok())
            .is_some_and(|pid| !Path::new("/proc").join(pid.to_string()).exists());
        if dead {
            let _ = fs::remove_dir_all(entry.path());
        }
    }
}

fn download(package: &str, into: &Path) -> Result<()> {
    let attempt = || {
        let mut cmd = Command::new("apt-get");
        cmd.args(["download", "-q"]);
        if util::is_root() {
            // apt's `_apt` sandbox user cannot write into target/; as root say so instead of warning.
            cmd.args(["-o", "APT::Sandbox::User=root"]);
        }
        util::run(cmd.arg(package).current_dir(into))
    };
    if attempt().is_ok() {
        return Ok(());
    }
    // Stale or empty package lists are the usual cause; refresh them if we may.
    let privilege = Privilege::detect();
    if privilege == Privilege::None {
        bail!("`apt-get download {package}` failed; try `sudo apt-get update` and run again");
    }
    util::run(privilege.command("apt-get").args(["update", "-q"]))?;
    attempt()
}
