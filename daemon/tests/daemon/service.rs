//! The whole daemon (`estimatord::run`) in-process over in-memory buses, tokio time paused.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use canbus::transport::{
    BusError, ChannelBus, ChannelSink, ChannelSource, FrameSink, FrameSource, LogSink, LogSource,
    Received, channel,
};
use canbus::{Frame, Timestamp};
use estimatord::notify::Notifier;
use estimatord::{RunError, RunOptions, run};
use tokio::sync::oneshot;
use tokio::time::Instant;

use crate::common::*;

const T0: u64 = 1_700_000_000_000_000;

fn stop_pair() -> (
    oneshot::Sender<()>,
    impl Future<Output = ()> + Send + 'static,
) {
    let (tx, rx) = oneshot::channel::<()>();
    (tx, async move {
        let _ = rx.await;
    })
}

/// The live daemon on four wheels over an in-memory bus: the ECU's end, the stop switch and
/// the task.
fn spawn_live_four_wheels() -> (
    ChannelBus,
    oneshot::Sender<()>,
    tokio::task::JoinHandle<Result<estimatord::RunReport, RunError>>,
) {
    let setup = four_wheels();
    let (ecu_end, daemon_end) = ChannelBus::pair(256);
    let (src, sink) = daemon_end.split();
    let (stop, shutdown) = stop_pair();
    let daemon =
        tokio::spawn(async move { run(src, sink, &setup, RunOptions::live(None), shutdown).await });
    (ecu_end, stop, daemon)
}

async fn send_cycle(bus: &mut impl FrameSink, ecu: &mut Ecu, t_us: u64, omega: [f64; 4]) {
    for f in ecu.cycle(omega, [0.0; 4], 0.0) {
        bus.send(Timestamp::from_micros(t_us), &f).await.unwrap();
    }
}

#[tokio::test(start_paused = true)]
async fn runs_in_process_and_reports_a_timeout_on_its_own() {
    let db = db();
    let (mut ecu_end, stop, daemon) = spawn_live_four_wheels();
    let mut ecu = Ecu::new();
    for k in 0..10 {
        send_cycle(&mut ecu_end, &mut ecu, T0 + k * 10_000, [80.0; 4]).await;
        // Outputs come back stamped with the input frame's time.
        for _ in 0..8 {
            let r = ecu_end.recv().await.unwrap().unwrap();
            assert_eq!(r.timestamp.as_micros(), T0 + k * 10_000);
            decode(&db, &r.frame);
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // The ECU goes silent. With no frame at all, the timer notices the wheels are stale:
    // 50 ms after the last frame, and 50 ms of grace for a frame still on its way.
    let started = Instant::now();
    let r = ecu_end.recv().await.unwrap().unwrap();
    let waited = started.elapsed();
    assert!(
        waited >= Duration::from_millis(90) && waited <= Duration::from_millis(130),
        "{waited:?}"
    );
    assert_eq!(r.frame.id(), 0x300);
    let values = decode(&db, &r.frame);
    assert_eq!(values["VehicleSpeedValid"], Some(0.0));
    assert_eq!(values["VehicleSpeed"], None);
    // Stamped on the frames' time base: the last frame's time plus the silence.
    let since_last = r.timestamp.as_micros() - (T0 + 90_000);
    assert!((100_000..=130_000).contains(&since_last), "{since_last}");
    let status = ecu_end.recv().await.unwrap().unwrap();
    assert_eq!(decode(&db, &status.frame)["EstimatorMode"], Some(4.0));

    stop.send(()).unwrap();
    let report = daemon.await.unwrap().unwrap();
    assert!(!report.input_ended);
    assert_eq!(report.counters.frames_in, 50);
    assert_eq!(report.counters.wheel_timeouts, 4);
    assert_eq!(report.stats.frames_sent, 82);
}

#[tokio::test(start_paused = true)]
async fn frames_queued_during_a_pause_are_handled_before_the_tick() {
    // The daemon is paused for 100 ms (a loaded or virtual machine) while the wheels keep
    // sending on time: when it wakes, its tick is due and the queued frames are waiting. Taken
    // tick first, its clock (last frame + time since) would time out every wheel.
    let (mut ecu_end, stop, daemon) = spawn_live_four_wheels();
    let mut ecu = Ecu::new();
    for k in 0..4 {
        send_cycle(&mut ecu_end, &mut ecu, T0 + k * 10_000, [80.0; 4]).await;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // Ten cycles queue up without the daemon running (no await point yields to it), then the
    // clock jumps past them.
    for k in 4..14 {
        send_cycle(&mut ecu_end, &mut ecu, T0 + k * 10_000, [80.0; 4]).await;
    }
    tokio::time::advance(Duration::from_millis(100)).await;
    tokio::time::sleep(Duration::from_millis(5)).await;
    stop.send(()).unwrap();
    let report = daemon.await.unwrap().unwrap();
    assert_eq!(report.counters.frames_in, 70);
    assert_eq!(report.counters.wheel_timeouts, 0);
}

/// A sink that fails with ENOBUFS until `fail_until`, recording each attempt.
struct FlakySink {
    inner: ChannelSink,
    fail_until: Instant,
    attempts: Arc<Mutex<Vec<Instant>>>,
}

impl FrameSink for FlakySink {
    async fn send(&mut self, ts: Timestamp, frame: &Frame) -> Result<(), BusError> {
        let now = Instant::now();
        if now < self.fail_until {
            self.attempts.lock().unwrap().push(now);
            return Err(BusError::TxBufferFull);
        }
        self.inner.send(ts, frame).await
    }

    async fn flush(&mut self) -> Result<(), BusError> {
        Ok(())
    }
}

#[tokio::test(start_paused = true)]
async fn enobufs_on_send_backs_off_and_recovers() {
    let setup = four_wheels();
    let (mut to_daemon, src) = channel(1024);
    let (out_tx, mut out_rx) = channel(4096);
    let attempts = Arc::new(Mutex::new(Vec::new()));
    let start = Instant::now();
    let sink = FlakySink {
        inner: out_tx,
        fail_until: start + Duration::from_millis(200),
        attempts: attempts.clone(),
    };
    let (stop, shutdown) = stop_pair();
    let daemon =
        tokio::spawn(async move { run(src, sink, &setup, RunOptions::live(None), shutdown).await });
    let mut ecu = Ecu::new();
    for k in 0..60 {
        send_cycle(&mut to_daemon, &mut ecu, T0 + k * 10_000, [80.0; 4]).await;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    stop.send(()).unwrap();
    let report = daemon.await.unwrap().unwrap();
    let attempts = attempts.lock().unwrap().clone();
    // 20 cycles × 8 frames would be 160 attempts without backoff: 10, 20, 40, 80 ms gaps.
    assert!(
        (4..=6).contains(&attempts.len()),
        "{} attempts",
        attempts.len()
    );
    for pair in attempts.windows(2) {
        assert!(
            pair[1] - pair[0] >= Duration::from_millis(10),
            "{attempts:?}"
        );
    }
    assert_eq!(report.stats.tx_failures, attempts.len() as u64);
    assert!(report.stats.tx_dropped > 100);
    // Sending resumed: the outputs of the later cycles arrived.
    let mut delivered = 0;
    while let Ok(Ok(Some(_))) = tokio::time::timeout(Duration::from_millis(1), out_rx.recv()).await
    {
        delivered += 1;
    }
    assert_eq!(delivered, report.stats.frames_sent);
    assert_eq!(
        report.stats.frames_sent + report.stats.tx_dropped,
        report.counters.frames_out
    );
    assert!(delivered >= 8 * 20, "{delivered}");
}

/// A source whose first `failures` receives fail with ENETDOWN.
struct FlakySource {
    inner: ChannelSource,
    failures: u32,
}

impl FrameSource for FlakySource {
    async fn recv(&mut self) -> Result<Option<Received>, BusError> {
        if self.failures > 0 {
            self.failures -= 1;
            return Err(BusError::InterfaceDown);
        }
        self.inner.recv().await
    }
}

#[tokio::test(start_paused = true)]
async fn interface_down_on_receive_is_retried_with_backoff() {
    let setup = four_wheels();
    let (mut to_daemon, src) = channel(64);
    let (out_tx, mut out_rx) = channel(64);
    let source = FlakySource {
        inner: src,
        failures: 4,
    };
    let (stop, shutdown) = stop_pair();
    let start = Instant::now();
    let daemon =
        tokio::spawn(
            async move { run(source, out_tx, &setup, RunOptions::live(None), shutdown).await },
        );
    let mut ecu = Ecu::new();
    send_cycle(&mut to_daemon, &mut ecu, T0, [80.0; 4]).await;
    out_rx.recv().await.unwrap().unwrap();
    // 10 + 20 + 40 + 80 ms of backoff before the first receive succeeded.
    let elapsed = start.elapsed();
    assert!(
        elapsed >= Duration::from_millis(150) && elapsed < Duration::from_millis(200),
        "{elapsed:?}"
    );
    stop.send(()).unwrap();
    let report = daemon.await.unwrap().unwrap();
    assert_eq!(report.stats.rx_failures, 4);
    assert_eq!(report.counters.frames_in, 5);
}

#[tokio::test]
async fn a_malformed_line_names_its_number_or_is_skipped() {
    let setup = four_wheels();
    let mut ecu = Ecu::new();
    let mut text = Vec::new();
    for (i, f) in ecu.cycle([80.0; 4], [0.0; 4], 0.0).iter().enumerate() {
        canbus::format_line(&mut text, Timestamp::from_micros(T0), "vcan0", f);
        if i == 1 {
            text.extend_from_slice(b"(1700000000.000000) vcan0 1A0#01020\n");
        }
    }
    text.extend_from_slice(b"garbage\n");

    let (sink, _rx) = channel(64);
    let (_stop, shutdown) = stop_pair();
    let err = run(
        LogSource::new(&text[..]),
        sink,
        &setup,
        RunOptions::replay(false),
        shutdown,
    )
    .await
    .unwrap_err();
    assert!(
        matches!(err, RunError::Malformed { line: 3, .. }),
        "{err:?}"
    );
    let message = err.to_string();
    assert!(
        message.contains("line 3") && message.contains("odd number"),
        "{message}"
    );

    let (sink, _rx) = channel(64);
    let (_stop, shutdown) = stop_pair();
    let report = run(
        LogSource::new(&text[..]),
        sink,
        &setup,
        RunOptions::replay(true),
        shutdown,
    )
    .await
    .unwrap();
    assert!(report.input_ended);
    assert_eq!(report.stats.malformed_lines, 2);
    assert_eq!(report.counters.frames_in, 5);
    assert_eq!(report.stats.frames_sent, 8);
}

#[tokio::test(start_paused = true)]
async fn shutdown_flushes_the_output() {
    let setup = four_wheels();
    let dir = std::env::temp_dir().join(format!("estimatord-flush-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("out.log");
    let file = tokio::fs::File::create(&path).await.unwrap();
    let sink = LogSink::new(file, "can1").unwrap();
    let (mut to_daemon, src) = channel(64);
    let (stop, shutdown) = stop_pair();
    let daemon =
        tokio::spawn(async move { run(src, sink, &setup, RunOptions::live(None), shutdown).await });
    let mut ecu = Ecu::new();
    for k in 0..5 {
        send_cycle(&mut to_daemon, &mut ecu, T0 + k * 10_000, [80.0; 4]).await;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // Not written yet: the log sink buffers.
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "");
    stop.send(()).unwrap();
    daemon.await.unwrap().unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(text.lines().count(), 40);
    assert!(text.starts_with("(1700000000.000000) can1 300#"), "{text}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[derive(Clone, Default)]
struct Recorder(Arc<Mutex<Vec<String>>>);

impl Notifier for Recorder {
    fn ready(&mut self, status: &str) {
        self.0.lock().unwrap().push(format!("READY {status}"));
    }
    fn watchdog(&mut self) {
        self.0.lock().unwrap().push("WATCHDOG".into());
    }
    fn status(&mut self, status: &str) {
        self.0.lock().unwrap().push(format!("STATUS {status}"));
    }
    fn stopping(&mut self) {
        self.0.lock().unwrap().push("STOPPING".into());
    }
    fn watchdog_interval(&self) -> Option<Duration> {
        Some(Duration::from_millis(100))
    }
}

#[tokio::test(start_paused = true)]
async fn ready_watchdog_and_status_come_from_the_loop() {
    let setup = four_wheels();
    let recorder = Recorder::default();
    let (mut to_daemon, src) = channel(64);
    let (out_tx, _out_rx) = channel(4096);
    let options = RunOptions {
        notifier: Box::new(recorder.clone()),
        ready_status: "on test bus".into(),
        ..RunOptions::live(Some(Duration::from_millis(250)))
    };
    let (stop, shutdown) = stop_pair();
    let daemon = tokio::spawn(async move { run(src, out_tx, &setup, options, shutdown).await });
    let mut ecu = Ecu::new();
    for k in 0..100 {
        send_cycle(&mut to_daemon, &mut ecu, T0 + k * 10_000, [80.0; 4]).await;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    stop.send(()).unwrap();
    daemon.await.unwrap().unwrap();
    let log = recorder.0.lock().unwrap().clone();
    assert_eq!(log[0], "READY on test bus");
    assert_eq!(log.last().unwrap(), "STOPPING");
    let watchdogs = log.iter().filter(|l| *l == "WATCHDOG").count();
    assert!(
        (10..=12).contains(&watchdogs),
        "{watchdogs} watchdog pings in 1 s at 100 ms"
    );
    let statuses: Vec<&String> = log.iter().filter(|l| l.starts_with("STATUS")).collect();
    assert!((3..=4).contains(&statuses.len()), "{statuses:?}");
    let last_status = statuses.last().unwrap();
    assert!(
        last_status.contains("frames in=") && last_status.contains("rejected=0"),
        "{last_status}"
    );
}
