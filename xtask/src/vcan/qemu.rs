//! Booting the guest with qemu (TCG) and reading its console.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::Stdio;
use std::thread;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

use super::initramfs::{EXIT_MARKER, SETUP_FAILED_MARKER};
use crate::util;

/// Guest memory. Two processes plus candump need far less; the rest is slack for the tests.
const MEMORY_MB: u32 = 1024;

/// What the guest's console said about the run.
#[derive(Debug, Default, PartialEq, Eq)]
struct Verdict {
    exit_code: Option<i32>,
    setup_failure: Option<String>,
}

/// Boots the VM and returns the guest script's exit code.
pub fn boot(kernel: &Path, initrd: &Path, append: &str, timeout: Duration) -> Result<i32> {
    let mut cmd = super::qemu_unpacked::command()?;
    cmd.args(["-accel", "tcg"])
        // All features TCG can emulate, so host-built binaries find the instructions they probe for.
        .args(["-cpu", "max"])
        .args(["-m", &MEMORY_MB.to_string()])
        .args(["-smp", "1"])
        .args(["-display", "none", "-monitor", "none", "-serial", "stdio"])
        .args(["-no-reboot", "-nic", "none"])
        .arg("-kernel")
        .arg(kernel)
        .arg("-initrd")
        .arg(initrd)
        .args(["-append", append])
        .args([
            "-virtfs",
            "local,path=/,mount_tag=hostroot,security_model=passthrough,multidevs=remap",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    let mut child = cmd
        .spawn()
        .with_context(|| format!("could not start `{}`", util::render(&cmd)))?;
    let stdout = child.stdout.take().context("qemu has no stdout pipe")?;

    let started = Instant::now();
    let stamps = std::env::var_os("XTASK_VCAN_TIMESTAMPS").is_some();
    let reader = thread::spawn(move || {
        let mut out = Stamped {
            inner: std::io::stdout(),
            started: stamps.then_some(started),
            at_line_start: true,
        };
        stream_console(BufReader::new(stdout), &mut out)
    });

    let deadline = Instant::now() + timeout;
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            bail!(
                "the vcan VM did not finish within {}; killed it",
                util::fmt_duration(timeout)
            );
        }
        thread::sleep(Duration::from_millis(50));
    };
    let verdict = reader
        .join()
        .map_err(|_| anyhow::anyhow!("console reader thread panicked"))?;

    if let Some(reason) = verdict.setup_failure {
        bail!("the vcan VM failed to set up: {reason}");
    }
    match verdict.exit_code {
        Some(code) => Ok(code),
        None => bail!(
            "the vcan VM stopped ({}) without reporting the command's exit status",
            util::describe_status(status)
        ),
    }
}

/// Stdout, optionally prefixing each line with the host's seconds since boot
/// (`XTASK_VCAN_TIMESTAMPS=1`), to see where a slow guest spends its time.
struct Stamped {
    inner: std::io::Stdout,
    started: Option<Instant>,
    at_line_start: bool,
}

impl Write for Stamped {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if let (Some(started), true) = (self.started, self.at_line_start) {
            write!(
                self.inner,
                "[host {:7.3}] ",
                started.elapsed().as_secs_f64()
            )?;
        }
        self.at_line_start = buf.ends_with(b"\n");
        self.inner.write_all(buf)?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// Copies the console to our stdout (without the serial line's `\r`) and
/// picks out the markers written by the guest's init.
fn stream_console(console: impl BufRead, out: &mut impl Write) -> Verdict {
    let mut verdict = Verdict::default();
    for line in console.split(b'\n') {
        let Ok(line) = line else { break };
        let text = String::from_utf8_lossy(&line);
        let text = text.trim_end_matches('\r');
        if let Some(found) = scan_line(text, &mut verdict) {
            if !found.is_empty() {
                let _ = writeln!(out, "{found}");
            }
            continue;
        }
        let _ = writeln!(out, "{text}");
        let _ = out.flush();
    }
    verdict
}

/// Records a marker found in `line`. Returns `Some(text before the marker)` when
/// the line held one (a script may leave its last line without a newline).
fn scan_line<'a>(line: &'a str, verdict: &mut Verdict) -> Option<&'a str> {
    if let Some(at) = line.find(EXIT_MARKER) {
        let code = &line[at + EXIT_MARKER.len()..];
        verdict.exit_code = code.trim().parse().ok();
        return Some(&line[..at]);
    }
    if let Some(at) = line.find(SETUP_FAILED_MARKER) {
        verdict.setup_failure = Some(line[at + SETUP_FAILED_MARKER.len()..].trim().to_owned());
        return Some(&line[..at]);
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_exit_marker_wins_and_is_not_echoed() {
        let console =
            b"[ 0.1] booting\r\nhello\r\nno newline hereVCAN-VM-EXIT=3\r\nreboot: Power down\r\n";
        let mut out = Vec::new();
        let verdict = stream_console(&console[..], &mut out);
        assert_eq!(verdict.exit_code, Some(3));
        assert_eq!(verdict.setup_failure, None);
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "[ 0.1] booting\nhello\nno newline here\nreboot: Power down\n"
        );
    }

    #[test]
    fn a_console_without_marker_has_no_exit_code() {
        let verdict = stream_console(&b"Kernel panic - not syncing\r\n"[..], &mut Vec::new());
        assert_eq!(verdict, Verdict::default());
    }

    #[test]
    fn setup_failures_are_reported() {
        let verdict = stream_console(
            &b"VCAN-VM-SETUP-FAILED: insmod 03-vcan.ko\r\n"[..],
            &mut Vec::new(),
        );
        assert_eq!(verdict.setup_failure.as_deref(), Some("insmod 03-vcan.ko"));
    }
}
