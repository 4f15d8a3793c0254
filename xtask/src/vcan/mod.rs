//! `vcan-run` and `vcan-test`: run commands where a real SocketCAN `vcan0` is up.
//!
//! If the host kernel has vcan (an interface can be created, or `modprobe vcan`
//! works), the command runs natively. Otherwise it runs in a qemu VM (TCG) that
//! boots Debian's kernel and shares the host's root over 9p, as described in
//! `shared/VCAN-VM.md`: the guest runs the host's own binaries and can-utils,
//! in the caller's working directory. Either way the command's exit status is
//! ours, and nothing ever skips.

mod debs;
mod initramfs;
mod kernel;
mod qemu;
pub mod qemu_unpacked;

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

use crate::util;

pub const IFACE: &str = "vcan0";
/// Scripts run by `vcan-test`: every `*.sh` directly in this folder, in name
/// order, all in one VM boot. Put shared helpers in a subfolder.
pub const SCRIPT_DIR: &str = "tests/vcan";
/// Cargo invocations run on the host before `vcan-test` boots, so the scripts
/// find the binaries they need already built (building inside TCG is far slower).
/// The tests/vcan scripts run the release `sim-bus`, `estimatord` and `e2e-check`.
const VCAN_TEST_PREBUILD: &[&[&str]] = &[&[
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
    "e2e-tests",
    "--bin",
    "e2e-check",
]];

/// Kernel modules for the 9p root and for CAN; dependencies are added from modules.dep.
const GUEST_MODULES: &[&str] = &[
    "virtio_pci",
    "9pnet_virtio",
    "9p",
    "can",
    "can_raw",
    "can_dev",
    "vcan",
];
/// Guest folders that get a private tmpfs unless the host shares a path inside them.
const GUEST_TMPFS: &[&str] = &["/tmp", "/run"];
/// Host environment passed to the guest command (the guest starts from `env -i`).
const PASSED_ENV: &[&str] = &[
    "HOME",
    "USER",
    "LOGNAME",
    "LANG",
    "LC_ALL",
    "CI",
    "RUST_LOG",
    "RUST_BACKTRACE",
    "CARGO_TARGET_DIR",
    "OPENBLAS_NUM_THREADS",
];
const PASSED_ENV_PREFIXES: &[&str] = &[
    "ESTIMATORD_",
    "SIM_BUS_",
    "VCAN_",
    "XTASK_",
    "LIVE_",
    "E2E_",
];

#[derive(Debug, Clone)]
pub struct Options {
    /// Use the VM even where the host has vcan.
    pub force_vm: bool,
    pub timeout: Duration,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            force_vm: false,
            timeout: Duration::from_secs(600),
        }
    }
}

/// Runs `cmd` (program and arguments) with vcan0 up; returns its exit code.
pub fn run(cmd: &[String], opts: &Options) -> Result<i32> {
    let cwd = std::env::current_dir().context("no current directory")?;
    run_in(cmd, &cwd, opts)
}

fn run_in(cmd: &[String], cwd: &Path, opts: &Options) -> Result<i32> {
    if cmd.is_empty() {
        bail!("vcan-run needs a command");
    }
    if !opts.force_vm && native_vcan_available() {
        eprintln!("vcan-run: the host kernel has vcan; running natively");
        run_native(cmd, cwd, opts.timeout)
    } else {
        eprintln!("vcan-run: no vcan in the host kernel; running in a qemu VM (TCG)");
        run_in_vm(cmd, cwd, opts.timeout)
    }
}

/// `vcan-test` as a stage of `cargo xtask test`.
pub fn test_all() -> Result<()> {
    test(&[], &Options::default())
}

/// Runs the shell script `text` as root in a throw-away VM, from the workspace
/// root, and returns its exit code. For checks that need a whole system of their
/// own (e.g. systemd-networkd), so it uses the VM even where the host has vcan.
pub fn run_script_in_vm(name: &str, text: &str, timeout: Duration) -> Result<i32> {
    let dir = work_dir()?;
    let script = dir.join(format!("check-{}.sh", std::process::id()));
    fs::write(&script, text)?;
    eprintln!("vcan-run: {name} in a qemu VM (TCG)");
    let result = run_in_vm(
        &["/bin/sh".to_owned(), path_str(&script)?],
        &util::workspace_root(),
        timeout,
    );
    let _ = fs::remove_file(&script);
    result
}

/// Runs `scripts` (default: every `tests/vcan/*.sh`) in one vcan0 session. Every
/// script runs; the result is an error if any failed.
pub fn test(scripts: &[String], opts: &Options) -> Result<()> {
    let root = util::workspace_root();
    let scripts = if scripts.is_empty() {
        discover_scripts(&root.join(SCRIPT_DIR))?
    } else {
        scripts.to_vec()
    };
    for script in &scripts {
        check_script(&root, script)?;
    }
    for args in VCAN_TEST_PREBUILD {
        util::run(util::cargo().args(*args))?;
    }
    let dir = work_dir()?;
    let runner = dir.join(format!("vcan-test-{}.sh", std::process::id()));
    fs::write(&runner, runner_script(&scripts))?;
    let start = Instant::now();
    let result = run_in(&["/bin/sh".to_owned(), path_str(&runner)?], &root, opts);
    let _ = fs::remove_file(&runner);
    let code = result?;
    eprintln!(
        "vcan-test: {} script(s), exit status {code}, wall time {}",
        scripts.len(),
        util::fmt_duration(start.elapsed())
    );
    if code != 0 {
        bail!("vcan-test failed (exit status {code}); see the per-script results above");
    }
    Ok(())
}

fn discover_scripts(dir: &Path) -> Result<Vec<String>> {
    let mut scripts: Vec<String> = fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.is_file() && p.extension().is_some_and(|x| x == "sh"))
        .filter_map(|p| {
            p.file_name()
                .map(|n| format!("{SCRIPT_DIR}/{}", n.to_string_lossy()))
        })
        .collect();
    scripts.sort();
    if scripts.is_empty() {
        bail!("no *.sh scripts in {}", dir.display());
    }
    Ok(scripts)
}

fn check_script(root: &Path, script: &str) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    let path = root.join(script);
    let meta =
        fs::metadata(&path).with_context(|| format!("no vcan test script {}", path.display()))?;
    if meta.permissions().mode() & 0o111 == 0 {
        bail!("{script} is not executable (chmod +x {script})");
    }
    if !is_plain_path(script) {
        bail!("vcan test script path `{script}` has characters the runner does not quote");
    }
    Ok(())
}

/// The shell script that runs every test script in turn and summarises.
fn runner_script(scripts: &[String]) -> String {
    let list: Vec<String> = scripts
        .iter()
        .map(|s| sh_quote(&format!("./{s}")))
        .collect();
    format!(
        r#"# generated by `cargo xtask vcan-test`
failed=0
total=0
summary=
for script in {list}; do
    total=$((total + 1))
    echo "=== vcan-test: $script"
    start=$(date +%s.%N)
    if "$script"; then
        result=PASS
    else
        result="FAIL (exit $?)"
        failed=$((failed + 1))
    fi
    took=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN {{ printf "%.1fs", b - a }}')
    echo "=== vcan-test: $result $script ($took)"
    summary="$summary
vcan-test:   $result $script ($took)"
done
echo "vcan-test: results$summary"
echo "vcan-test: $((total - failed))/$total scripts passed"
[ "$failed" -eq 0 ]
"#,
        list = list.join(" ")
    )
}

// --- native ---------------------------------------------------------------

/// True if vcan0 is usable on the host: it exists as a vcan, or we can create vcan links.
fn native_vcan_available() -> bool {
    if is_vcan(IFACE) {
        return true;
    }
    if !util::on_path("ip") {
        return false;
    }
    let probe = || {
        let _ = util::succeeds(Command::new("ip").args(["link", "del", "dev", "vcan-probe"]));
        let created = util::succeeds(Command::new("ip").args([
            "link",
            "add",
            "dev",
            "vcan-probe",
            "type",
            "vcan",
        ]));
        if created {
            let _ = util::succeeds(Command::new("ip").args(["link", "del", "dev", "vcan-probe"]));
        }
        created
    };
    probe() || (util::succeeds(Command::new("modprobe").arg("vcan")) && probe())
}

fn is_vcan(iface: &str) -> bool {
    Command::new("ip")
        .args(["-details", "link", "show", "dev", iface])
        .output()
        .is_ok_and(|o| o.status.success() && shows_vcan_kind(&String::from_utf8_lossy(&o.stdout)))
}

/// `ip -details link show` prints the link kind as the first word of a line
/// (`    vcan numtxqueues 1 ...`); the interface name alone proves nothing.
fn shows_vcan_kind(details: &str) -> bool {
    details
        .lines()
        .any(|l| l.split_whitespace().next() == Some("vcan"))
}

fn run_native(cmd: &[String], cwd: &Path, timeout: Duration) -> Result<i32> {
    if !is_vcan(IFACE) {
        util::run(Command::new("ip").args(["link", "add", "dev", IFACE, "type", "vcan"]))?;
    }
    // Already up is fine (e.g. brought up by systemd-networkd for a non-root user).
    let up = fs::read_to_string(format!("/sys/class/net/{IFACE}/operstate"))
        .is_ok_and(|s| s.trim() != "down");
    if !up {
        util::run(Command::new("ip").args(["link", "set", "up", IFACE]))?;
    }
    let (program, args) = cmd.split_first().context("empty command")?;
    let mut child = Command::new(program);
    child
        .args(args)
        .current_dir(cwd)
        .env("PATH", guest_path())
        .env("XTASK_VCAN", "native")
        .env("XTASK_TARGET_DIR", util::target_dir());
    wait_with_timeout(child, timeout)
}

/// Waits for `cmd`; after `timeout`, kills it and every process it started.
///
/// The child stays in our process group so that Ctrl-C in a terminal reaches it.
fn wait_with_timeout(mut cmd: Command, timeout: Duration) -> Result<i32> {
    let mut child = cmd
        .spawn()
        .with_context(|| format!("could not start `{}`", util::render(&cmd)))?;
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(util::exit_code(status));
        }
        if Instant::now() >= deadline {
            let mut doomed = descendants(child.id());
            doomed.push(child.id());
            let _ = Command::new("kill")
                .arg("-KILL")
                .args(doomed.iter().map(u32::to_string))
                .status();
            let _ = child.wait();
            bail!(
                "`{}` did not finish within {}; killed it",
                util::render(&cmd),
                util::fmt_duration(timeout)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Every live process below `root`, from the parent pids in /proc/*/stat.
fn descendants(root: u32) -> Vec<u32> {
    let parents: Vec<(u32, u32)> = fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .filter_map(Result::ok)
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter_map(|pid| {
            let stat = fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
            Some((pid, parent_pid(&stat)?))
        })
        .collect();
    let mut found = vec![root];
    let mut i = 0;
    while let Some(&parent) = found.get(i) {
        found.extend(
            parents
                .iter()
                .filter(|(_, pp)| *pp == parent)
                .map(|(pid, _)| *pid),
        );
        i += 1;
    }
    found.retain(|pid| *pid != root);
    found
}

/// The 4th field of /proc/PID/stat; the 2nd, `(comm)`, may itself hold spaces or parentheses.
fn parent_pid(stat: &str) -> Option<u32> {
    let (_, after_comm) = stat.rsplit_once(')')?;
    after_comm.split_whitespace().nth(1)?.parse().ok()
}

// --- VM -------------------------------------------------------------------

fn run_in_vm(cmd: &[String], cwd: &Path, timeout: Duration) -> Result<i32> {
    let dir = work_dir()?;
    let kernel = kernel::ensure(&dir)?;
    let modules = kernel.modules_in_load_order(GUEST_MODULES)?;
    let busybox = ["/bin/busybox", "/usr/bin/busybox"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.exists())
        .context("no busybox; install busybox-static")?;

    let id = std::process::id();
    let initrd = dir.join(format!("initrd-{id}.cpio"));
    let script = dir.join(format!("cmd-{id}.sh"));
    let result = (|| {
        initramfs::build(&initrd, &busybox, &modules)?;
        fs::write(&script, guest_script(cmd, cwd))?;
        let append = format!(
            "console=ttyS0 quiet edd=off panic=-1 xtask.script={} xtask.tmpfs={}",
            path_str(&script)?,
            guest_tmpfs(&[cwd, &util::workspace_root(), &util::target_dir()]).join(",")
        );
        let start = Instant::now();
        let code = qemu::boot(&kernel.image, &initrd, &append, timeout)?;
        eprintln!(
            "vcan-run: guest (kernel {}) exited with status {code} after {}",
            kernel.version,
            util::fmt_duration(start.elapsed())
        );
        Ok(code)
    })();
    let _ = fs::remove_file(&initrd);
    let _ = fs::remove_file(&script);
    result
}

/// `target/vcan-vm/`: the kernel cache and per-run scratch files.
fn work_dir() -> Result<PathBuf> {
    let dir = util::target_dir().join("vcan-vm");
    fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    remove_stale_scratch(&dir);
    Ok(dir)
}

/// Removes scratch files (`name-PID.ext`) left by runs that were killed before
/// they could clean up. Files of runs still alive are kept.
fn remove_stale_scratch(dir: &Path) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.filter_map(Result::ok) {
        let name = entry.file_name().to_string_lossy().into_owned();
        if let Some(pid) = scratch_owner(&name) {
            if !Path::new("/proc").join(pid.to_string()).exists() {
                let _ = fs::remove_file(entry.path());
            }
        }
    }
}

/// The pid in `cmd-123.sh`, `initrd-123.cpio` or `vcan-test-123.sh`.
fn scratch_owner(name: &str) -> Option<u32> {
    let stem = name
        .strip_suffix(".sh")
        .or_else(|| name.strip_suffix(".cpio"))?;
    let (kind, pid) = stem.rsplit_once('-')?;
    ["cmd", "initrd", "vcan-test", "check"]
        .contains(&kind)
        .then(|| pid.parse().ok())?
}

/// The script the guest runs: environment, working directory, then the command.
fn guest_script(cmd: &[String], cwd: &Path) -> String {
    let mut script = String::from("# generated by `cargo xtask vcan-run`\n");
    let mut export = |key: &str, value: &str| {
        script.push_str(&format!("export {key}={}\n", sh_quote(value)));
    };
    export("PATH", &guest_path());
    export("XTASK_VCAN", "vm");
    export("XTASK_TARGET_DIR", &util::target_dir().to_string_lossy());
    for (key, value) in std::env::vars() {
        let passed = PASSED_ENV.contains(&key.as_str())
            || PASSED_ENV_PREFIXES.iter().any(|p| key.starts_with(p));
        if passed && key != "XTASK_VCAN" && key != "XTASK_TARGET_DIR" && is_env_name(&key) {
            export(&key, &value);
        }
    }
    script.push_str(&format!(
        "cd {} || exit 125\n",
        sh_quote(&cwd.to_string_lossy())
    ));
    let words: Vec<String> = cmd.iter().map(|w| sh_quote(w)).collect();
    script.push_str(&format!("exec {}\n", words.join(" ")));
    script
}

/// The host PATH plus the sbin folders (`ip`, `modprobe`) that users' PATHs often lack.
fn guest_path() -> String {
    let mut path: Vec<String> = std::env::var("PATH")
        .unwrap_or_default()
        .split(':')
        .filter(|p| !p.is_empty())
        .map(str::to_owned)
        .collect();
    for dir in [
        "/usr/local/sbin",
        "/usr/local/bin",
        "/usr/sbin",
        "/usr/bin",
        "/sbin",
        "/bin",
    ] {
        if !path.iter().any(|p| p == dir) {
            path.push(dir.to_owned());
        }
    }
    path.join(":")
}

/// The tmpfs folders that hold none of `shared`.
fn guest_tmpfs(shared: &[&Path]) -> Vec<String> {
    GUEST_TMPFS
        .iter()
        .filter(|dir| !shared.iter().any(|p| p.starts_with(dir)))
        .map(|d| (*d).to_owned())
        .collect()
}

/// A path for the kernel command line: it must not need quoting.
fn path_str(path: &Path) -> Result<String> {
    let s = path.to_string_lossy().into_owned();
    if !is_plain_path(&s) {
        bail!(
            "path {s} has characters the kernel command line cannot carry; use a target dir without them (CARGO_TARGET_DIR)"
        );
    }
    Ok(s)
}

fn is_plain_path(s: &str) -> bool {
    !s.is_empty()
        && s.chars().all(|c| {
            c.is_ascii_alphanumeric() || matches!(c, '/' | '.' | '_' | '-' | '+' | '@' | ',')
        })
}

fn is_env_name(s: &str) -> bool {
    !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Quotes `s` for POSIX sh: `'…'`, with `'` written as `'\''`.
fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoting_survives_the_shell() {
        let nasty = [
            "a b",
            "it's",
            "$(reboot)",
            "`x`",
            "\"q\"",
            "back\\slash",
            "",
            "new\nline",
        ];
        let words: Vec<String> = nasty.iter().map(|w| sh_quote(w)).collect();
        let out = Command::new("sh")
            .arg("-c")
            .arg(format!("printf '%s\\0' {}", words.join(" ")))
            .output()
            .unwrap();
        let back: Vec<String> = out
            .stdout
            .split(|b| *b == 0)
            .map(|w| String::from_utf8_lossy(w).into_owned())
            .collect();
        assert_eq!(&back[..nasty.len()], nasty);
    }

    #[test]
    fn the_guest_script_keeps_cwd_and_sbin() {
        let script = guest_script(
            &["candump".into(), "-L".into(), "vcan0".into()],
            Path::new("/work/main"),
        );
        assert!(script.contains("cd '/work/main' || exit 125\n"));
        assert!(script.contains("exec 'candump' '-L' 'vcan0'\n"));
        let path_line = script
            .lines()
            .find(|l| l.starts_with("export PATH="))
            .unwrap();
        assert!(path_line.contains("/usr/sbin") && path_line.contains("/sbin"));
    }

    #[test]
    fn tmpfs_never_covers_a_shared_path() {
        let shared = [
            Path::new("/tmp/checkout"),
            Path::new("/tmp/checkout/target"),
        ];
        assert_eq!(guest_tmpfs(&shared), ["/run"]);
        assert_eq!(guest_tmpfs(&[Path::new("/work/main")]), ["/tmp", "/run"]);
    }

    #[test]
    fn the_link_kind_decides_not_the_name() {
        let vcan = "2: vcan0: <NOARP,UP,LOWER_UP> mtu 72\n    link/can  promiscuity 0\n    vcan numtxqueues 1\n";
        let dummy = "3: vcan0: <BROADCAST,NOARP> mtu 1500\n    link/ether 1a:2b\n    dummy addrgenmode eui64\n";
        assert!(shows_vcan_kind(vcan));
        assert!(!shows_vcan_kind(dummy));
    }

    #[test]
    fn parent_pid_survives_odd_process_names() {
        assert_eq!(parent_pid("42 (a) b (c)) S 7 42 42 0"), Some(7));
        assert_eq!(parent_pid("garbage"), None);
    }

    #[test]
    fn a_timeout_kills_the_command_and_its_children() {
        let mut cmd = Command::new("sh");
        cmd.args(["-c", "sleep 300 & sleep 300; echo never"]);
        let start = Instant::now();
        let err = wait_with_timeout(cmd, Duration::from_millis(300)).unwrap_err();
        assert!(err.to_string().contains("did not finish"), "{err}");
        assert!(start.elapsed() < Duration::from_secs(10));
    }

    #[test]
    fn native_exit_codes_pass_through() {
        let mut cmd = Command::new("sh");
        cmd.args(["-c", "exit 42"]);
        assert_eq!(wait_with_timeout(cmd, Duration::from_secs(30)).unwrap(), 42);
    }

    #[test]
    fn only_per_run_scratch_files_are_claimed() {
        assert_eq!(scratch_owner("cmd-123.sh"), Some(123));
        assert_eq!(scratch_owner("initrd-9.cpio"), Some(9));
        assert_eq!(scratch_owner("vcan-test-77.sh"), Some(77));
        assert_eq!(scratch_owner("kernel"), None);
        assert_eq!(scratch_owner("smoke-1.sh"), None);
        assert_eq!(scratch_owner("cmd-x.sh"), None);
    }

    #[test]
    fn kernel_command_line_paths_must_be_plain() {
        assert!(path_str(Path::new("/work/main/target/vcan-vm/cmd-1.sh")).is_ok());
        assert!(path_str(Path::new("/home/me/my repo/target")).is_err());
    }

    #[test]
    fn the_runner_runs_every_script_and_fails_if_any_did() {
        let dir = std::env::temp_dir().join(format!("xtask-runner-test-{}", std::process::id()));
        fs::create_dir_all(dir.join(SCRIPT_DIR)).unwrap();
        let write = |name: &str, body: &str| {
            use std::os::unix::fs::PermissionsExt;
            let p = dir.join(SCRIPT_DIR).join(name);
            fs::write(&p, body).unwrap();
            fs::set_permissions(&p, fs::Permissions::from_mode(0o755)).unwrap();
        };
        write("a.sh", "#!/bin/sh\nexit 3\n");
        write("b.sh", "#!/bin/sh\necho ran-b\n");
        let scripts = discover_scripts(&dir.join(SCRIPT_DIR)).unwrap();
        assert_eq!(scripts, ["tests/vcan/a.sh", "tests/vcan/b.sh"]);
        let out = Command::new("sh")
            .arg("-c")
            .arg(runner_script(&scripts))
            .current_dir(&dir)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        fs::remove_dir_all(&dir).unwrap();
        assert!(!out.status.success());
        assert!(
            stdout.contains("FAIL (exit 3) ./tests/vcan/a.sh"),
            "{stdout}"
        );
        assert!(
            stdout.contains("ran-b") && stdout.contains("PASS ./tests/vcan/b.sh"),
            "{stdout}"
        );
        assert!(stdout.contains("1/2 scripts passed"), "{stdout}");
    }
}
