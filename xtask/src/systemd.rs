//! `cargo xtask systemd-check`: the units in `systemd/` must pass
//! `systemd-analyze verify` cleanly and rate an exposure of at most
//! [`MAX_EXPOSURE`] in `systemd-analyze security --offline=true`.
//!
//! `verify` checks that every `ExecStart=` binary exists and that the unit's
//! dependencies (sysinit.target, the device unit, ...) resolve. The binaries are
//! not installed on a build machine, so we verify against a throw-away root
//! (`--root=DIR`): it holds the distribution's own unit directory (copied, so
//! the default dependencies resolve exactly as on the host), our units in
//! `etc/systemd/system/`, and stub executables at the `ExecStart=` paths. Nothing
//! is written outside `target/`. `verify` exits 0 even on unknown keys or bad
//! values (it only warns), so any output at all counts as a failure here.
//!
//! systemd has no offline verifier for networkd files, so `vcan0.netdev` and
//! `vcan0.network` get a structural check here and then a real one: the
//! distribution's systemd-networkd must create and configure vcan0 from them,
//! in a throw-away VM.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};

use crate::util;

/// The services and the instance (interface) used to verify each template.
const SERVICES: &[&str] = &["estimatord@.service", "sim-bus@.service"];
const VERIFY_INSTANCE: &str = "vcan0";
/// The acceptance bound from the daemon issue (Debian's systemd-timesyncd rates 2.3).
pub const MAX_EXPOSURE: f64 = 1.5;
/// The systemd-networkd pair, checked structurally (systemd has no offline verifier for them).
const NETDEV: &str = "vcan0.netdev";
const NETWORK: &str = "vcan0.network";

pub fn check() -> Result<()> {
    let unit_dir = util::workspace_root().join("systemd");
    verify(&unit_dir)?;
    for service in SERVICES {
        let exposure = exposure(&unit_dir.join(service))?;
        if exposure > MAX_EXPOSURE {
            bail!("{service}: exposure {exposure:.1} is above the bound {MAX_EXPOSURE:.1}");
        }
        eprintln!("systemd-check: {service}: exposure {exposure:.1} (bound {MAX_EXPOSURE:.1})");
    }
    check_networkd(&unit_dir)?;
    eprintln!("systemd-check: {NETDEV} and {NETWORK} are consistent");
    networkd_in_vm()?;
    Ok(())
}

/// Runs the real systemd-networkd on our .netdev/.network in a VM of its own,
/// and requires that it creates vcan0 as a vcan link, brings it up and reports
/// it `configured`. (The VM, because networkd on a host would fight the host's.)
const NETWORKD_CHECK: &str = r#"set -u
# The VM's /run is a private tmpfs (xtask.tmpfs): nothing here touches the host.
mountpoint -q /run || { echo "networkd check: /run is not private; refusing"; exit 1; }
ip link del dev vcan0 2>/dev/null
mkdir -p /run/systemd/network
cp systemd/vcan0.netdev systemd/vcan0.network /run/systemd/network/
# Without udev, networkd only configures links when /sys is read-only (its container rule).
mount -o remount,ro /sys || exit 1
SYSTEMD_LOG_LEVEL=debug /lib/systemd/systemd-networkd > /run/networkd.log 2>&1 &
networkd=$!
# Poll sparingly: every exec in a TCG guest costs a few hundred ms.
state=
for i in $(seq 60); do
    state=$(awk '/vcan0: State changed:/ { s = $NF } END { print s }' /run/networkd.log)
    case "$state" in configured | unmanaged | failed | linger) break ;; esac
    sleep 0.5
done
kill "$networkd"
mount -o remount,rw /sys
details=$(ip -details link show dev vcan0 2>&1)
echo "$details"
if [ "$state" != configured ]; then
    echo "networkd check: vcan0 ended '${state:-unknown}', not 'configured'; networkd said:"
    grep -i vcan0 /run/networkd.log
    exit 1
fi
echo "$details" | grep -q '^ *vcan ' || { echo "networkd check: vcan0 is not a vcan link"; exit 1; }
echo "$details" | grep -qE '[<,]UP[,>]' || { echo "networkd check: vcan0 is not up"; exit 1; }
echo "networkd check: systemd-networkd created vcan0 from $(basename systemd/vcan0.netdev) and configured it"
"#;

fn networkd_in_vm() -> Result<()> {
    let code = crate::vcan::run_script_in_vm(
        "systemd-networkd on vcan0.netdev/vcan0.network",
        NETWORKD_CHECK,
        std::time::Duration::from_secs(300),
    )?;
    if code != 0 {
        bail!(
            "systemd-networkd did not set up vcan0 from {NETDEV} and {NETWORK} (exit status {code})"
        );
    }
    Ok(())
}

fn verify(unit_dir: &Path) -> Result<()> {
    let root = util::target_dir()
        .join("xtask")
        .join(format!("systemd-root-{}", std::process::id()));
    let result = build_root(unit_dir, &root).and_then(|()| run_verify(&root));
    // The root is scratch: remove it whether or not verify passed.
    let _ = fs::remove_dir_all(&root);
    result
}

fn build_root(unit_dir: &Path, root: &Path) -> Result<()> {
    let _ = fs::remove_dir_all(root);
    let system_units = distro_unit_dir()?;
    let lib_systemd = root.join("usr/lib/systemd");
    fs::create_dir_all(&lib_systemd)?;
    util::run(
        Command::new("cp")
            .arg("-a")
            .arg(&system_units)
            .arg(lib_systemd.join("system")),
    )?;
    let etc = root.join("etc/systemd/system");
    fs::create_dir_all(&etc)?;
    for service in SERVICES {
        let src = unit_dir.join(service);
        let text =
            fs::read_to_string(&src).with_context(|| format!("reading {}", src.display()))?;
        fs::write(etc.join(service), &text)?;
        for exe in exec_paths(&text) {
            stub_executable(root, &exe)?;
        }
    }
    Ok(())
}

/// Where the distribution keeps its units (`/usr/lib/systemd/system`, or `/lib/...` without usrmerge).
fn distro_unit_dir() -> Result<PathBuf> {
    ["/usr/lib/systemd/system", "/lib/systemd/system"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.join("sysinit.target").exists())
        .context("no systemd unit directory with sysinit.target; is systemd installed?")
}

/// The absolute program paths of every `Exec*=` line (prefixes like `-` or `@` stripped).
fn exec_paths(unit: &str) -> Vec<String> {
    unit.lines()
        .map(str::trim)
        .filter(|l| l.starts_with("Exec"))
        .filter_map(|l| l.split_once('='))
        .filter_map(|(_, cmd)| cmd.split_whitespace().next())
        .map(|prog| {
            prog.trim_start_matches(['-', '@', ':', '+', '!'])
                .to_owned()
        })
        .filter(|prog| prog.starts_with('/'))
        .collect()
}

fn stub_executable(root: &Path, exe: &str) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    let path = root.join(exe.trim_start_matches('/'));
    if let Some(dir) = path.parent() {
        fs::create_dir_all(dir)?;
    }
    fs::write(
        &path,
        "#!/bin/sh\n# stub for systemd-analyze verify\nexit 0\n",
    )?;
    fs::set_permissions(&path, fs::Permissions::from_mode(0o755))?;
    Ok(())
}

fn run_verify(root: &Path) -> Result<()> {
    let instances: Vec<String> = SERVICES
        .iter()
        .map(|s| s.replace("@.", &format!("@{VERIFY_INSTANCE}.")))
        .collect();
    let mut cmd = Command::new("systemd-analyze");
    cmd.arg("verify")
        .arg(format!("--root={}", root.display()))
        .arg("--man=no")
        .args(&instances);
    let out = cmd
        .output()
        .with_context(|| format!("could not run `{}`", util::render(&cmd)))?;
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    if !out.status.success() || !text.trim().is_empty() {
        bail!(
            "systemd-analyze verify {} ({}):\n{}",
            instances.join(" "),
            util::describe_status(out.status),
            text.trim()
        );
    }
    eprintln!(
        "systemd-check: systemd-analyze verify {}: clean",
        instances.join(" ")
    );
    Ok(())
}

fn exposure(unit: &Path) -> Result<f64> {
    let out = util::output(
        Command::new("systemd-analyze")
            .args(["security", "--offline=true", "--no-pager"])
            .arg(unit),
    )?;
    parse_exposure(&out).with_context(|| {
        format!(
            "no \"Overall exposure level\" line in `systemd-analyze security` for {}:\n{out}",
            unit.display()
        )
    })
}

/// Parses `→ Overall exposure level for x.service: 0.9 SAFE 😀`.
fn parse_exposure(report: &str) -> Option<f64> {
    let line = report
        .lines()
        .find(|l| l.contains("Overall exposure level for"))?;
    let (_, rest) = line.rsplit_once(": ")?;
    rest.split_whitespace().next()?.parse().ok()
}

/// A parsed `.netdev`/`.network` file: (section, key, value), in order.
fn parse_ini(text: &str) -> Result<Vec<(String, String, String)>> {
    let mut section = String::new();
    let mut entries = Vec::new();
    for (n, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with(';') {
            continue;
        }
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            section = name.to_owned();
        } else if let Some((key, value)) = line.split_once('=') {
            if section.is_empty() {
                bail!("line {}: `{line}` outside any [Section]", n + 1);
            }
            entries.push((
                section.clone(),
                key.trim().to_owned(),
                value.trim().to_owned(),
            ));
        } else {
            bail!(
                "line {}: `{line}` is neither a section, a key=value nor a comment",
                n + 1
            );
        }
    }
    Ok(entries)
}

fn lookup<'a>(
    entries: &'a [(String, String, String)],
    section: &str,
    key: &str,
) -> Option<&'a str> {
    entries
        .iter()
        .find(|(s, k, _)| s == section && k == key)
        .map(|(_, _, v)| v.as_str())
}

fn check_networkd(unit_dir: &Path) -> Result<()> {
    let read = |name: &str| -> Result<Vec<(String, String, String)>> {
        let path = unit_dir.join(name);
        let text =
            fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        parse_ini(&text).with_context(|| format!("parsing {}", path.display()))
    };
    let netdev = read(NETDEV)?;
    let network = read(NETWORK)?;
    let name = lookup(&netdev, "NetDev", "Name").context("vcan0.netdev: no [NetDev] Name=")?;
    let kind = lookup(&netdev, "NetDev", "Kind").context("vcan0.netdev: no [NetDev] Kind=")?;
    if kind != "vcan" {
        bail!("{NETDEV}: Kind={kind}, expected vcan");
    }
    let matched = lookup(&network, "Match", "Name").context("vcan0.network: no [Match] Name=")?;
    if matched != name || format!("{name}.netdev") != NETDEV {
        bail!("{NETWORK} matches `{matched}` but {NETDEV} creates `{name}`");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exposure_is_read_from_the_summary_line() {
        let report = "✗ PrivateNetwork=   Service has access to the host's network   0.5\n\n\
                      → Overall exposure level for estimatord@i.service: 0.9 SAFE 😀\n";
        assert_eq!(parse_exposure(report), Some(0.9));
        assert_eq!(parse_exposure("nothing here"), None);
    }

    #[test]
    fn exec_paths_strip_prefixes_and_arguments() {
        let unit =
            "[Service]\nExecStart=/usr/bin/estimatord run --bus can:%i\nExecStartPre=-/bin/true\n";
        assert_eq!(exec_paths(unit), ["/usr/bin/estimatord", "/bin/true"]);
    }

    #[test]
    fn ini_rejects_keys_outside_sections() {
        assert!(parse_ini("Name=vcan0\n").is_err());
        assert!(parse_ini("[NetDev]\nbogus line\n").is_err());
        let entries = parse_ini("# c\n[NetDev]\nName = vcan0\n").unwrap();
        assert_eq!(lookup(&entries, "NetDev", "Name"), Some("vcan0"));
    }

    /// The checked-in units themselves: the networkd pair must agree.
    #[test]
    fn checked_in_networkd_files_are_consistent() {
        check_networkd(&util::workspace_root().join("systemd")).unwrap();
    }
}
