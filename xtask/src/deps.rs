//! `cargo xtask deps`: make sure the system packages and Python modules the
//! project needs are installed. Quiet and fast when nothing is missing.

use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};

use crate::util::{self, Privilege};

/// Debian/Ubuntu packages, and why each one is here.
const APT_PACKAGES: &[&str] = &[
    "libopenblas-dev",    // clarabel's SDP cone (LMI design) links BLAS/LAPACK
    "libgfortran-12-dev", // openblas-src "system" links gfortran's runtime
    "pkg-config",
    "libfontconfig1-dev", // plotters' font rendering for the report's PNG plots
    "fonts-dejavu-core",  // a sans-serif font for those plots
    "can-utils",          // candump/cansend/canplayer: the independent bus clients in tests
    "qemu-system-x86",    // the vcan VM, where the host kernel has no CAN
    "busybox-static",     // the VM's initramfs userland
    "kmod",               // depmod for the VM kernel's modules
    "xz-utils",           // unpacks the VM kernel once, so qemu boots it without decompressing
    "iproute2",           // `ip link add dev vcan0 type vcan`
    "systemd",            // systemd-analyze for the unit checks
    "python3",
];

/// Python modules: (import name, pip name). cantools decodes our DBC independently.
const PIP_MODULES: &[(&str, &str)] = &[("cantools", "cantools"), ("can", "python-can")];

/// Rust toolchain components the test stages call.
const RUSTUP_COMPONENTS: &[(&str, &str)] = &[("fmt", "rustfmt"), ("clippy", "clippy")];

pub fn ensure() -> Result<()> {
    let mut missing_apt = missing_apt_packages()?;
    let missing_pip = missing_python_modules();
    if !missing_pip.is_empty() && !pip_works() && !missing_apt.contains(&"python3-pip") {
        missing_apt.push("python3-pip");
    }
    let missing_rustup = missing_rustup_components();

    if missing_apt.is_empty() && missing_pip.is_empty() && missing_rustup.is_empty() {
        return Ok(());
    }

    if !missing_apt.is_empty() {
        install_apt(&missing_apt)?;
    }
    if !missing_pip.is_empty() {
        install_pip(&missing_pip)?;
    }
    if !missing_rustup.is_empty() {
        install_rustup(&missing_rustup)?;
    }

    // Never claim success on an install that did not take.
    let still_apt = missing_apt_packages()?;
    let still_pip = missing_python_modules();
    let still_rustup = missing_rustup_components();
    if !still_apt.is_empty() || !still_pip.is_empty() || !still_rustup.is_empty() {
        bail!(
            "xtask deps: still missing after installing: apt {still_apt:?}, pip {still_pip:?}, rustup {still_rustup:?}"
        );
    }
    eprintln!("xtask deps: all dependencies installed");
    Ok(())
}

fn missing_apt_packages() -> Result<Vec<&'static str>> {
    if !util::on_path("dpkg-query") {
        bail!(
            "xtask deps: this set-up supports Debian and Ubuntu (dpkg/apt). Install the equivalents of: {}",
            APT_PACKAGES.join(" ")
        );
    }
    // dpkg-query exits 1 when some package is unknown; the installed ones still print.
    let out = Command::new("dpkg-query")
        .arg("-W")
        .arg("-f=${Package}\t${db:Status-Abbrev}\n")
        .args(APT_PACKAGES)
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .output()
        .context("could not run dpkg-query")?;
    let listing = String::from_utf8_lossy(&out.stdout);
    Ok(APT_PACKAGES
        .iter()
        .copied()
        .filter(|pkg| !is_installed(&listing, pkg))
        .collect())
}

/// True if `pkg` has status `ii` (installed, ok) in a `dpkg-query -W` listing.
fn is_installed(listing: &str, pkg: &str) -> bool {
    listing.lines().any(|line| {
        let mut fields = line.split('\t');
        let name = fields.next().unwrap_or_default();
        let status = fields.next().unwrap_or_default();
        name == pkg && status.starts_with("ii")
    })
}

fn missing_python_modules() -> Vec<(&'static str, &'static str)> {
    let imports: Vec<&str> = PIP_MODULES.iter().map(|(import, _)| *import).collect();
    match unimportable(&imports) {
        Ok(missing) => PIP_MODULES
            .iter()
            .copied()
            .filter(|(import, _)| missing.iter().any(|m| m == import))
            .collect(),
        // No usable python3 at all: everything is missing (apt installs python3 first).
        Err(_) => PIP_MODULES.to_vec(),
    }
}

/// The modules python3 cannot find. find_spec locates a module without
/// importing it, so this is one quick interpreter start.
fn unimportable(imports: &[&str]) -> Result<Vec<String>> {
    const PROBE: &str = "import importlib.util, sys\n\
                         for m in sys.argv[1:]:\n    \
                         print(m if importlib.util.find_spec(m) is None else '')";
    let listing = util::output(Command::new("python3").args(["-c", PROBE]).args(imports))?;
    Ok(listing
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(str::to_owned)
        .collect())
}

fn pip_works() -> bool {
    util::succeeds(Command::new("python3").args(["-m", "pip", "--version"]))
}

fn missing_rustup_components() -> Vec<&'static str> {
    RUSTUP_COMPONENTS
        .iter()
        .filter(|(sub, _)| !util::succeeds(util::cargo().args([sub, "--version"])))
        .map(|(_, component)| *component)
        .collect()
}

fn install_apt(packages: &[&str]) -> Result<()> {
    let privilege = Privilege::detect();
    if privilege == Privilege::None {
        bail!(
            "xtask deps: missing system packages: {list}\n\
             Not root and `sudo -n` is not available, so install them yourself:\n\
             \x20   sudo apt-get update && sudo apt-get install -y --no-install-recommends {list}\n\
             then run this command again.",
            list = packages.join(" ")
        );
    }
    eprintln!("xtask deps: installing {} with apt-get", packages.join(" "));
    let apt = |args: &[&str]| {
        let mut cmd = privilege.command("env");
        cmd.args(["DEBIAN_FRONTEND=noninteractive", "apt-get", "-q"])
            .args(args);
        cmd
    };
    // A fresh machine (or container) often has empty package lists.
    util::run(&mut apt(&["update"]))?;
    let mut install = apt(&["install", "-y", "--no-install-recommends"]);
    install.args(packages);
    util::run(&mut install)
}

fn install_pip(modules: &[(&str, &str)]) -> Result<()> {
    let names: Vec<&str> = modules.iter().map(|(_, pip)| *pip).collect();
    eprintln!("xtask deps: installing {} with pip", names.join(" "));
    // Root installs for the whole system (CI); anyone else installs for their user.
    let user = !util::is_root();
    let attempt = |break_system: bool| -> Result<std::process::Output> {
        let mut cmd = Command::new("python3");
        cmd.args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
        ]);
        if user {
            cmd.arg("--user");
        }
        if break_system {
            cmd.arg("--break-system-packages");
        }
        cmd.args(&names);
        cmd.stdin(Stdio::null())
            .output()
            .with_context(|| format!("could not run `{}`", util::render(&cmd)))
    };
    let first = attempt(false)?;
    if first.status.success() {
        return Ok(());
    }
    let stderr = String::from_utf8_lossy(&first.stderr);
    // Debian 12 marks its Python as externally managed (PEP 668); only then do we override.
    if !stderr.contains("externally-managed-environment") {
        bail!(
            "xtask deps: pip install {} failed:\n{stderr}",
            names.join(" ")
        );
    }
    let second = attempt(true)?;
    if !second.status.success() {
        bail!(
            "xtask deps: pip install --break-system-packages {} failed:\n{}",
            names.join(" "),
            String::from_utf8_lossy(&second.stderr)
        );
    }
    Ok(())
}

fn install_rustup(components: &[&str]) -> Result<()> {
    if !util::on_path("rustup") {
        bail!(
            "xtask deps: the Rust toolchain lacks {}; install them (rustup component add {})",
            components.join(" "),
            components.join(" ")
        );
    }
    eprintln!(
        "xtask deps: installing Rust components {}",
        components.join(" ")
    );
    util::run(
        Command::new("rustup")
            .args(["component", "add"])
            .args(components),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn python_modules_are_probed_without_importing() {
        let missing = unimportable(&["sys", "no_such_module_for_xtask"]).unwrap();
        assert_eq!(missing, ["no_such_module_for_xtask"]);
    }

    #[test]
    fn only_fully_installed_packages_count() {
        let listing = "kmod\tii \ncpio\trc \nsystemd\tiU \n";
        assert!(is_installed(listing, "kmod"));
        assert!(!is_installed(listing, "cpio"), "removed, config files left");
        assert!(
            !is_installed(listing, "systemd"),
            "unpacked, not configured"
        );
        assert!(!is_installed(listing, "can-utils"), "absent");
    }
}
