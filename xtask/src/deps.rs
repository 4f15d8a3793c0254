//! `cargo xtask deps`: make sure the system packages and Python modules the
//! project needs are installed. Quiet and fast when nothing is missing.

use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};

use crate::util::{self, Privilege};
use crate::vcan::qemu_unpacked;

/// What a dependency is for. Each task, and each stage of `cargo xtask test`, installs only
/// the packages of the needs it has (see [`DEMO`], [`STAGE_NEEDS`], ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Need {
    /// Compiling and linking the default workspace: the LMI design links the system
    /// OpenBLAS, the report links fontconfig.
    Build,
    /// The report's PNG plots at run time (the demo, and the tests that render them).
    Plots,
    /// The independent decoders of our DBC in the tests (cantools, python-can).
    Cantools,
    /// rustfmt and clippy.
    Lints,
    /// A real vcan0: `ip` on the host, or the qemu VM (kernel, initramfs), and the can-utils
    /// bus clients the vcan scripts run.
    Vcan,
    /// systemd-analyze for the unit checks.
    Systemd,
    /// cargo-deb's helpers for the .debs.
    Package,
}

/// Every need: `cargo xtask deps`, and a test stage [`STAGE_NEEDS`] does not list.
pub const ALL: &[Need] = &[
    Need::Build,
    Need::Plots,
    Need::Cantools,
    Need::Lints,
    Need::Vcan,
    Need::Systemd,
    Need::Package,
];
/// `cargo xtask demo`: builds, then runs sim-bus, estimatord and report (plots) on log files.
/// No VM, no bus, no Python.
pub const DEMO: &[Need] = &[Need::Build, Need::Plots];
/// `cargo xtask systemd-check`: systemd-analyze, and networkd in the VM.
pub const SYSTEMD_CHECK: &[Need] = &[Need::Systemd, Need::Vcan];
/// `cargo xtask vcan-run` / `vcan-test`: the binaries on a vcan0.
pub const VCAN: &[Need] = &[Need::Build, Need::Vcan];
/// `cargo xtask package`: release builds (the design variant links OpenBLAS) and cargo-deb.
pub const PACKAGE: &[Need] = &[Need::Build, Need::Package];

/// What each stage of `cargo xtask test` needs, by stage name.
pub const STAGE_NEEDS: &[(&str, &[Need])] = &[
    ("fmt", &[Need::Lints]),
    ("clippy", &[Need::Lints, Need::Build]),
    ("test", &[Need::Build, Need::Plots, Need::Cantools]),
    // The fuzz build has no `design` (fuzz/Cargo.toml), so links no BLAS.
    ("fuzz-smoke", &[]),
    ("systemd-check", SYSTEMD_CHECK),
    // The .debs, then systemd-analyze verify and systemctl enable on the installed units.
    ("package", &[Need::Build, Need::Package, Need::Systemd]),
    ("vcan-test", VCAN),
];

/// The union of the needs of the named test stages: everything for a stage [`STAGE_NEEDS`]
/// does not list, nothing for a name that is no stage (the stage runner refuses it).
pub fn stage_needs<'a>(stages: impl IntoIterator<Item = &'a str>) -> Vec<Need> {
    let mut needs = Vec::new();
    for stage in stages {
        if !crate::stages::TEST_STAGES.iter().any(|s| s.name == stage) {
            continue;
        }
        let of_stage = STAGE_NEEDS
            .iter()
            .find(|(name, _)| *name == stage)
            .map_or(ALL, |(_, needs)| *needs);
        for need in of_stage {
            if !needs.contains(need) {
                needs.push(*need);
            }
        }
    }
    needs
}

/// Debian/Ubuntu packages, what each is needed for, and why it is here.
const APT_PACKAGES: &[(&str, &[Need])] = &[
    // The LMI design (clarabel's SDP cone) links libopenblas (BLAS and LAPACK) through
    // openblas-link, dynamically: no gfortran development files, no source build.
    ("libopenblas-dev", &[Need::Build]),
    ("pkg-config", &[Need::Build]),
    // plotters' font rendering for the report's PNG plots.
    ("libfontconfig1-dev", &[Need::Build]),
    // A sans-serif font for those plots.
    ("fonts-dejavu-core", &[Need::Plots]),
    // candump/cansend/canplayer: the independent bus clients of the vcan scripts.
    ("can-utils", &[Need::Vcan]),
    // The vcan VM, where the host kernel has no CAN.
    ("qemu-system-x86", &[Need::Vcan]),
    // The VM's initramfs userland.
    ("busybox-static", &[Need::Vcan]),
    // depmod for the VM kernel's modules.
    ("kmod", &[Need::Vcan]),
    // Unpacks the VM kernel once, so qemu boots it without decompressing.
    ("xz-utils", &[Need::Vcan]),
    // `ip link add dev vcan0 type vcan`.
    ("iproute2", &[Need::Vcan]),
    // systemd-analyze for the unit checks (and systemd-networkd in the VM).
    ("systemd", &[Need::Systemd]),
    // dpkg-shlibdeps: cargo-deb's $auto dependencies of the .deb.
    ("dpkg-dev", &[Need::Package]),
    // strip for cargo-deb, readelf for the package stage's check.
    ("binutils", &[Need::Package]),
    ("python3", &[Need::Cantools]),
];

/// Python modules: (import name, pip name). cantools decodes our DBC independently.
const PIP_MODULES: &[(&str, &str)] = &[("cantools", "cantools"), ("can", "python-can")];

/// Rust toolchain components the test stages call.
const RUSTUP_COMPONENTS: &[(&str, &str)] = &[("fmt", "rustfmt"), ("clippy", "clippy")];

/// Everything any task needs (`cargo xtask deps`).
pub fn ensure() -> Result<()> {
    ensure_for(ALL)
}

/// The apt packages for `needs`, in list order.
fn apt_packages(needs: &[Need]) -> Vec<&'static str> {
    APT_PACKAGES
        .iter()
        .filter(|(_, of)| of.iter().any(|n| needs.contains(n)))
        .map(|(name, _)| *name)
        .collect()
}

/// Installs what `needs` call for and is missing. Quiet when nothing is.
pub fn ensure_for(needs: &[Need]) -> Result<()> {
    let apt = apt_packages(needs);
    let python = needs.contains(&Need::Cantools);
    let rustup = needs.contains(&Need::Lints);
    let missing_pip = || {
        if python {
            missing_python_modules()
        } else {
            Vec::new()
        }
    };
    let missing_rustup = || {
        if rustup {
            missing_rustup_components()
        } else {
            Vec::new()
        }
    };

    let mut missing_apt = missing_apt_packages(&apt)?;
    let missing_pip_now = missing_pip();
    if !missing_pip_now.is_empty() && !pip_works() && !missing_apt.contains(&"python3-pip") {
        missing_apt.push("python3-pip");
    }
    let missing_rustup_now = missing_rustup();

    if missing_apt.is_empty() && missing_pip_now.is_empty() && missing_rustup_now.is_empty() {
        return Ok(());
    }

    if !missing_apt.is_empty() {
        install_apt(&missing_apt)?;
    }
    if !missing_pip_now.is_empty() {
        install_pip(&missing_pip_now)?;
    }
    if !missing_rustup_now.is_empty() {
        install_rustup(&missing_rustup_now)?;
    }

    // Never claim success on an install that did not take.
    let still_apt = missing_apt_packages(&apt)?;
    let still_pip = missing_pip();
    let still_rustup = missing_rustup();
    if !still_apt.is_empty() || !still_pip.is_empty() || !still_rustup.is_empty() {
        bail!(
            "xtask deps: still missing after installing: apt {still_apt:?}, pip {still_pip:?}, rustup {still_rustup:?}"
        );
    }
    eprintln!("xtask deps: all dependencies installed");
    Ok(())
}

fn missing_apt_packages(packages: &[&'static str]) -> Result<Vec<&'static str>> {
    if packages.is_empty() {
        return Ok(Vec::new());
    }
    if !util::on_path("dpkg-query") {
        bail!(
            "xtask deps: this set-up supports Debian and Ubuntu (dpkg/apt). Install the equivalents of: {}",
            packages.join(" ")
        );
    }
    // dpkg-query exits 1 when some package is unknown; the installed ones still print.
    let out = Command::new("dpkg-query")
        .arg("-W")
        .arg("-f=${Package}\t${db:Status-Abbrev}\n")
        .args(packages)
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .output()
        .context("could not run dpkg-query")?;
    let listing = String::from_utf8_lossy(&out.stdout);
    Ok(packages
        .iter()
        .copied()
        .filter(|pkg| !is_installed(&listing, pkg))
        // Where apt could not install it, an unpacked qemu stands in for it.
        .filter(|pkg| !(*pkg == qemu_unpacked::PACKAGE && qemu_unpacked::is_available()))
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
             \x20   sudo apt-get update && sudo apt-get install -y --no-install-recommends --no-remove {list}\n\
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
    // --no-remove: installing a project dependency must never uninstall anything (apt would
    // otherwise remove a conflicting package to satisfy it, and -y would not ask).
    let install = |packages: &[&str]| {
        let mut install = apt(&["install", "-y", "--no-install-recommends", "--no-remove"]);
        install.args(packages);
        util::run(&mut install)
    };
    let Err(err) = install(packages) else {
        return Ok(());
    };
    if !packages.contains(&qemu_unpacked::PACKAGE) {
        return Err(err);
    }
    // Perhaps a newer qemu-utils that Breaks Debian's qemu (see qemu_unpacked). Install the
    // rest with qemu's own libraries and firmware, then qemu alone; unpack it only if apt
    // would have to remove a package for it.
    let runtime = qemu_unpacked::runtime_packages()?;
    let mut rest: Vec<&str> = packages
        .iter()
        .copied()
        .filter(|p| *p != qemu_unpacked::PACKAGE)
        .collect();
    rest.extend(runtime.iter().map(String::as_str));
    install(&rest).with_context(|| format!("after: {err:#}"))?;
    let Err(qemu_err) = install(&[qemu_unpacked::PACKAGE]) else {
        return Ok(());
    };
    let mut simulate = apt(&["install", "-s", "--no-install-recommends"]);
    simulate.arg(qemu_unpacked::PACKAGE);
    let plan = util::output(&mut simulate)?;
    if !plan.lines().any(|line| line.starts_with("Remv ")) {
        return Err(qemu_err);
    }
    qemu_unpacked::unpack()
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
    fn the_demo_installs_no_vm_python_or_packaging_tools() {
        let demo = apt_packages(DEMO);
        assert_eq!(
            demo,
            [
                "libopenblas-dev",
                "pkg-config",
                "libfontconfig1-dev",
                "fonts-dejavu-core"
            ]
        );
        assert!(!DEMO.contains(&Need::Cantools) && !DEMO.contains(&Need::Lints));
    }

    #[test]
    fn every_test_stage_has_its_needs_listed() {
        for stage in crate::stages::TEST_STAGES {
            assert!(
                STAGE_NEEDS.iter().any(|(name, _)| *name == stage.name),
                "stage {} has no entry in STAGE_NEEDS (it would install everything)",
                stage.name
            );
        }
        for (name, _) in STAGE_NEEDS {
            assert!(
                crate::stages::TEST_STAGES.iter().any(|s| s.name == *name),
                "STAGE_NEEDS lists {name}, which is no stage"
            );
        }
        // All stages together need everything; a name that is no stage needs nothing.
        let all = stage_needs(crate::stages::TEST_STAGES.iter().map(|s| s.name));
        assert!(ALL.iter().all(|n| all.contains(n)), "{all:?}");
        assert!(stage_needs(["no-such-stage"]).is_empty());
        assert_eq!(stage_needs(["fmt"]), [Need::Lints]);
        assert!(apt_packages(&stage_needs(["fmt", "fuzz-smoke"])).is_empty());
    }

    #[test]
    fn every_package_is_needed_by_something() {
        for (name, needs) in APT_PACKAGES {
            assert!(!needs.is_empty(), "{name}");
        }
        assert_eq!(apt_packages(ALL).len(), APT_PACKAGES.len());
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
