//! qemu where apt cannot install it: unpacked from Debian's own packages into
//! `target/vcan-vm/qemu/`.
//!
//! Some machines carry a newer `qemu-utils` (a bookworm backport, 10.x) that Breaks the
//! distribution's `qemu-system-common` 7.2. apt would then remove `qemu-utils` to install
//! `qemu-system-x86`, and `cargo xtask deps` never removes anything (`--no-remove`). So the
//! two packages holding the binary and its modules (TCG itself is a module in Debian's 7.2)
//! are unpacked here instead, while their libraries, firmware and data (`seabios`,
//! `qemu-system-data`, ...), which conflict with nothing, are installed by apt as usual.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};

use super::debs;
use crate::util;

/// The apt package the VM needs, which this module stands in for.
pub const PACKAGE: &str = "qemu-system-x86";
/// The packages unpacked here: the binary, and the modules it loads.
const UNPACKED: &[&str] = &["qemu-system-x86", "qemu-system-common"];
/// The program the VM runs.
pub const PROGRAM: &str = "qemu-system-x86_64";
/// Where the installed `qemu-system-data` and `seabios` put the firmware an unpacked binary
/// cannot find relative to itself.
const FIRMWARE_DIRS: &[&str] = &[
    "/usr/share/qemu",
    "/usr/share/seabios",
    "/usr/lib/ipxe/qemu",
];

fn root() -> PathBuf {
    util::target_dir().join("vcan-vm").join("qemu")
}

/// The unpacked binary, if an earlier run unpacked it completely.
fn unpacked_binary() -> Option<PathBuf> {
    let root = root();
    debs::is_complete(&root).then(|| root.join("usr/bin").join(PROGRAM))
}

/// True if a qemu for the VM is there: installed on PATH, or unpacked here.
pub fn is_available() -> bool {
    util::on_path(PROGRAM) || unpacked_binary().is_some()
}

/// The command that starts the VM's qemu: the one on PATH, or else the unpacked one, told
/// where its modules and firmware are.
pub fn command() -> Result<Command> {
    if util::on_path(PROGRAM) {
        return Ok(Command::new(PROGRAM));
    }
    let Some(binary) = unpacked_binary() else {
        bail!("{PROGRAM} is not installed; run `cargo xtask deps` (it installs {PACKAGE})");
    };
    let mut cmd = Command::new(binary);
    cmd.env(
        "QEMU_MODULE_DIR",
        root().join("usr/lib/x86_64-linux-gnu/qemu"),
    );
    for dir in FIRMWARE_DIRS.iter().filter(|d| Path::new(d).is_dir()) {
        cmd.args(["-L", dir]);
    }
    Ok(cmd)
}

/// What the unpacked packages need installed: their Depends, less each other and virtual
/// packages (none in Debian 12's qemu 7.2; a new one would show when the binary is run).
pub fn runtime_packages() -> Result<Vec<String>> {
    let listing = util::output(
        Command::new("apt-cache")
            .args([
                "depends",
                "--no-recommends",
                "--no-suggests",
                "--no-conflicts",
                "--no-breaks",
                "--no-replaces",
                "--no-enhances",
            ])
            .args(UNPACKED),
    )?;
    Ok(parse_depends(&listing))
}

fn parse_depends(listing: &str) -> Vec<String> {
    let mut packages: Vec<String> = listing
        .lines()
        .filter_map(|line| {
            let line = line.trim_start().trim_start_matches('|');
            line.strip_prefix("Depends:")
        })
        .map(str::trim)
        .filter(|name| !name.starts_with('<') && !UNPACKED.contains(name))
        .map(str::to_owned)
        .collect();
    packages.sort();
    packages.dedup();
    packages
}

/// Downloads and unpacks the packages (once).
pub fn unpack() -> Result<()> {
    let root = root();
    if debs::is_complete(&root) {
        return Ok(());
    }
    eprintln!(
        "xtask deps: {PACKAGE} cannot be installed without removing a package; unpacking it into {} instead",
        root.display()
    );
    debs::unpack(&root, UNPACKED, |tree, _| {
        let binary = tree.join("usr/bin").join(PROGRAM);
        if !binary.exists() {
            bail!("the unpacked packages hold no {}", binary.display());
        }
        // Its shared libraries must all be there before it counts as installed.
        util::output(Command::new(&binary).arg("--version"))
            .with_context(|| format!("the unpacked {} does not run", binary.display()))?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depends_leave_out_the_unpacked_packages_and_virtual_ones() {
        let listing = "qemu-system-x86\n  Depends: libc6\n  Depends: qemu-system-common\n \
                       |Depends: libjpeg62-turbo\n  Depends: <libvirtual>\n  Depends: seabios\n\
                       qemu-system-common\n  Depends: libc6\n  Depends: libusb-1.0-0\n";
        assert_eq!(
            parse_depends(listing),
            ["libc6", "libjpeg62-turbo", "libusb-1.0-0", "seabios"]
        );
    }
}
