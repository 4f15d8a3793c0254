//! systemd readiness and watchdog (`Type=notify`, `WatchdogSec=`) through sd-notify, behind
//! a small trait so tests can see what the loop reports.

use std::time::Duration;

/// Where the service loop reports readiness, liveness and status.
pub trait Notifier: Send {
    /// READY=1: the bus is open and frames are being processed.
    fn ready(&mut self, status: &str);
    /// WATCHDOG=1 from the processing loop.
    fn watchdog(&mut self);
    /// STATUS=... one line.
    fn status(&mut self, status: &str);
    /// STOPPING=1.
    fn stopping(&mut self);
    /// How often to send WATCHDOG=1 (half of `WATCHDOG_USEC`), if the watchdog is on.
    fn watchdog_interval(&self) -> Option<Duration>;
}

/// The real thing: `$NOTIFY_SOCKET`. Without it every call is a no-op.
#[derive(Debug)]
pub struct SystemdNotifier {
    enabled: bool,
    watchdog: Option<Duration>,
}

impl SystemdNotifier {
    /// Reads `NOTIFY_SOCKET` and `WATCHDOG_USEC`/`WATCHDOG_PID` from the environment.
    pub fn from_env() -> Self {
        let enabled = std::env::var_os("NOTIFY_SOCKET").is_some();
        let mut usec = 0u64;
        let watchdog = (enabled && sd_notify::watchdog_enabled(false, &mut usec) && usec > 0)
            .then(|| Duration::from_micros(usec / 2).max(Duration::from_millis(1)));
        Self { enabled, watchdog }
    }

    fn send(&self, states: &[sd_notify::NotifyState<'_>]) {
        if self.enabled {
            if let Err(e) = sd_notify::notify(false, states) {
                tracing::debug!("sd_notify failed: {e}");
            }
        }
    }
}

impl Notifier for SystemdNotifier {
    fn ready(&mut self, status: &str) {
        self.send(&[
            sd_notify::NotifyState::Ready,
            sd_notify::NotifyState::Status(status),
        ]);
    }

    fn watchdog(&mut self) {
        self.send(&[sd_notify::NotifyState::Watchdog]);
    }

    fn status(&mut self, status: &str) {
        self.send(&[sd_notify::NotifyState::Status(status)]);
    }

    fn stopping(&mut self) {
        self.send(&[sd_notify::NotifyState::Stopping]);
    }

    fn watchdog_interval(&self) -> Option<Duration> {
        self.watchdog
    }
}

/// Reports nothing (replay, tests).
#[derive(Debug, Default, Clone, Copy)]
pub struct NoNotifier;

impl Notifier for NoNotifier {
    fn ready(&mut self, _status: &str) {}
    fn watchdog(&mut self) {}
    fn status(&mut self, _status: &str) {}
    fn stopping(&mut self) {}
    fn watchdog_interval(&self) -> Option<Duration> {
        None
    }
}
