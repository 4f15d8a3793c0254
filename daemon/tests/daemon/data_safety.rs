//! Issue 14: inputs are never destroyed, a closed stdout is a clean exit, JSON logs are valid
//! JSON with numeric counters, and time that goes backwards (or an empty input) is counted
//! and said, never silently absorbed.

use std::fmt;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use estimatord::WheelName;
use serde::de::{self, Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_json::Value;

use crate::common::*;

/// A fresh scratch folder holding a copy of the fixture log (`drive.log`) and of the shipped
/// gains, and a config (`estimatord.toml`) with `top` keys that uses them.
fn scratch(name: &str, top: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("estimatord-safety-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(fixtures_dir().join("four-wheel.log"), dir.join("drive.log")).unwrap();
    std::fs::copy(systemd_dir().join("gains.toml"), dir.join("gains.toml")).unwrap();
    let config = config_text(&["FL", "FR", "RL", "RR"], top, "");
    std::fs::write(dir.join("estimatord.toml"), config).unwrap();
    dir
}

fn fixture_lines() -> Vec<String> {
    std::fs::read_to_string(fixtures_dir().join("four-wheel.log"))
        .unwrap()
        .lines()
        .map(str::to_owned)
        .collect()
}

fn joined(lines: &[String]) -> String {
    lines.iter().map(|l| format!("{l}\n")).collect()
}

/// The line's timestamp in µs.
fn stamp_us(line: &str) -> u64 {
    canbus::parse_line(line.as_bytes())
        .unwrap()
        .timestamp
        .as_micros()
}

/// `line` with its timestamp replaced.
fn restamped(line: &str, us: u64) -> String {
    let rest = line.split_once(") ").unwrap().1;
    format!("({}.{:06}) {rest}", us / 1_000_000, us % 1_000_000)
}

// ---------------------------------------------------------------------------------------
// 1. Never destroy input.
// ---------------------------------------------------------------------------------------

/// Asserts the command was refused with one error line naming the overlap, status 78, and
/// that `file` still holds `bytes`.
fn assert_refused(o: &Output, file: &Path, bytes: &[u8], case: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(78), "{case}: {err}");
    let errors: Vec<&str> = err.lines().filter(|l| l.contains("ERROR")).collect();
    assert_eq!(errors.len(), 1, "{case}: {err}");
    assert!(
        errors[0].contains("refusing to write") && errors[0].contains("same file as the"),
        "{case}: {err}"
    );
    assert!(
        std::fs::read(file).unwrap() == bytes,
        "{case}: {} was changed",
        file.display()
    );
}

#[test]
fn an_output_that_is_an_input_is_refused_before_anything_is_opened_for_writing() {
    let dir = scratch("same-file", "");
    let config = dir.join("estimatord.toml");
    let log = dir.join("drive.log");
    let original = std::fs::read(&log).unwrap();
    let symlink = dir.join("link.log");
    std::os::unix::fs::symlink(&log, &symlink).unwrap();
    let hard = dir.join("hard.log");
    std::fs::hard_link(&log, &hard).unwrap();
    let replay = |input: &Path, output: &Path| replay_with(&config, input, output, &[]);
    assert_refused(&replay(&log, &log), &log, &original, "replay X -> X");
    assert_refused(
        &replay(&log, &symlink),
        &log,
        &original,
        "replay -> symlink",
    );
    assert_refused(&replay(&hard, &log), &log, &original, "replay hard link ->");
    let via_dot = dir.join(".").join("drive.log");
    assert_refused(&replay(&log, &via_dot), &log, &original, "replay -> ./X");

    // stdin redirected from the file the output names.
    let o = estimatord()
        .args(["replay", "--config"])
        .arg(&config)
        .args(["--input", "-", "--output"])
        .arg(&log)
        .stdin(std::fs::File::open(&log).unwrap())
        .output()
        .unwrap();
    assert_refused(&o, &log, &original, "replay - < X -> X");
    // stdout appending to the input: it would read its own output.
    let append = std::fs::OpenOptions::new().append(true).open(&log).unwrap();
    let o = estimatord()
        .args(["replay", "--config"])
        .arg(&config)
        .arg("--input")
        .arg(&log)
        .args(["--output", "-"])
        .stdout(append)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert_refused(&o, &log, &original, "replay X -> - >> X");

    // `run` with the output bus on the input log, and on the config's own files.
    let run = |output: &str| {
        estimatord()
            .args(["run", "--config"])
            .arg(&config)
            .arg("--bus")
            .arg(format!("log:{}", log.display()))
            .arg("--output-bus")
            .arg(format!("log:{output}"))
            .output()
            .unwrap()
    };
    assert_refused(
        &run(&symlink.display().to_string()),
        &log,
        &original,
        "run -> symlink",
    );
    let gains = dir.join("gains.toml");
    let gains_bytes = std::fs::read(&gains).unwrap();
    assert_refused(
        &run(&gains.display().to_string()),
        &gains,
        &gains_bytes,
        "run -> gains",
    );
    let config_bytes = std::fs::read(&config).unwrap();
    assert_refused(
        &run(&config.display().to_string()),
        &config,
        &config_bytes,
        "run -> config",
    );
    // The config's `output_bus` is checked too.
    let looping = dir.join("looping.toml");
    std::fs::write(
        &looping,
        config_text(
            &["FL", "FR", "RL", "RR"],
            &format!("bus = \"log:{0}\"\noutput_bus = \"log:{0}\"", log.display()),
            "",
        ),
    )
    .unwrap();
    let o = estimatord()
        .args(["run", "--config"])
        .arg(&looping)
        .output()
        .unwrap();
    assert_refused(&o, &log, &original, "run, config bus = output_bus");

    // `design` would write its gains over the config it reads.
    let o = estimatord()
        .args(["design", "--config"])
        .arg(&config)
        .arg("--output")
        .arg(&config)
        .output()
        .unwrap();
    assert_refused(&o, &config, &config_bytes, "design -> config");

    // A different output is fine, and the input is still intact afterwards.
    let o = replay(&symlink, &dir.join("out.log"));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read(&log).unwrap() == original);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn run_on_a_log_without_an_output_bus_writes_to_stdout_not_to_the_input() {
    let dir = scratch("run-stdout", "");
    let log = dir.join("drive.log");
    let original = std::fs::read(&log).unwrap();
    let o = estimatord()
        .args(["run", "--config"])
        .arg(dir.join("estimatord.toml"))
        .arg("--bus")
        .arg(format!("log:{}", log.display()))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        std::fs::read(&log).unwrap() == original,
        "the input changed"
    );
    assert!(
        stderr(&o).contains(&format!("estimating on log:{} -> log:-", log.display())),
        "{}",
        stderr(&o)
    );
    // The answers are on stdout: at least one output set per wheel frame.
    let out = String::from_utf8(o.stdout).unwrap();
    let wheel_frames = fixture_lines()
        .iter()
        .filter(|l| l.contains(" 1A0#") || l.contains(" 1A1#"))
        .count();
    let speeds = out
        .lines()
        .map(|l| canbus::parse_line(l.as_bytes()).unwrap().frame.id())
        .filter(|&id| id == 0x300)
        .count();
    assert!(
        speeds >= wheel_frames,
        "{speeds} estimates for {wheel_frames} wheel frames"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------
// 2. A closed stdout is a clean exit.
// ---------------------------------------------------------------------------------------

/// Runs `cmd` with stdout a pipe whose read end is closed before the command writes a byte:
/// the read end is dropped first, and only then is `feed` written to its stdin, which the
/// command reads (a config or a log) before it writes anything.
fn run_into_closed_pipe(cmd: &mut Command, feed: Vec<u8>) -> Output {
    let mut child = cmd
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let mut stdin = child.stdin.take().unwrap();
    // A thread, so a child that logs a lot cannot block us both.
    let writer = std::thread::spawn(move || {
        // A child that stopped reading (it failed) is the assertion's business, not ours.
        let _ = stdin.write_all(&feed);
    });
    let o = child.wait_with_output().unwrap();
    writer.join().unwrap();
    o
}

fn assert_clean_exit(o: &Output, case: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(0), "{case}: {err}");
    assert!(!err.contains("panicked"), "{case}: {err}");
    assert!(!err.contains("ERROR"), "{case}: {err}");
}

/// The example config with an absolute gains path, so it can be read from stdin.
fn config_for_stdin() -> Vec<u8> {
    let text = std::fs::read_to_string(example_config_path()).unwrap();
    let gains = systemd_dir().join("gains.toml");
    let text = text.replacen(
        "gains = \"gains.toml\"",
        &format!("gains = {:?}", gains.display().to_string()),
        1,
    );
    assert!(text.contains(&gains.display().to_string()));
    text.into_bytes()
}

#[test]
fn a_closed_stdout_ends_every_command_cleanly() {
    let log = std::fs::read(fixtures_dir().join("four-wheel.log")).unwrap();

    let o = run_into_closed_pipe(
        estimatord().args(["check", "--config", "/dev/stdin"]),
        config_for_stdin(),
    );
    assert_clean_exit(&o, "check");

    let dir = scratch("closed-stdout", "");
    let o = run_into_closed_pipe(
        estimatord()
            .args(["design", "--config", "/dev/stdin", "--output"])
            .arg(dir.join("designed.toml")),
        config_for_stdin(),
    );
    assert_clean_exit(&o, "design");
    assert!(dir.join("designed.toml").exists());

    for format in ["text", "json"] {
        let o = run_into_closed_pipe(
            estimatord()
                .args(["--log-format", format, "replay", "--config"])
                .arg(example_config_path())
                .args(["--input", "-", "--output", "-"]),
            log.clone(),
        );
        assert_clean_exit(&o, &format!("replay, {format} logs"));
        assert!(stderr(&o).contains("output closed"), "{}", stderr(&o));
        assert!(!stderr(&o).contains("interrupted"), "{}", stderr(&o));
    }

    // `run` on a log answers on stdout.
    let o = run_into_closed_pipe(
        estimatord()
            .args(["run", "--config"])
            .arg(example_config_path())
            .args(["--bus", "log:-"]),
        log,
    );
    assert_clean_exit(&o, "run");
    assert!(stderr(&o).contains("output closed"), "{}", stderr(&o));
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------
// 3. JSON logs: no duplicate keys, the counters as numbers.
// ---------------------------------------------------------------------------------------

/// A JSON value that refuses an object holding a key twice (serde_json would silently keep
/// the last one).
struct Strict(Value);

impl<'de> Deserialize<'de> for Strict {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(StrictVisitor)
    }
}

struct StrictVisitor;

impl<'de> Visitor<'de> for StrictVisitor {
    type Value = Strict;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a JSON value")
    }

    fn visit_bool<E>(self, v: bool) -> Result<Strict, E> {
        Ok(Strict(Value::Bool(v)))
    }

    fn visit_i64<E>(self, v: i64) -> Result<Strict, E> {
        Ok(Strict(Value::from(v)))
    }

    fn visit_u64<E>(self, v: u64) -> Result<Strict, E> {
        Ok(Strict(Value::from(v)))
    }

    fn visit_f64<E>(self, v: f64) -> Result<Strict, E> {
        Ok(Strict(Value::from(v)))
    }

    fn visit_str<E>(self, v: &str) -> Result<Strict, E> {
        Ok(Strict(Value::from(v)))
    }

    fn visit_unit<E>(self) -> Result<Strict, E> {
        Ok(Strict(Value::Null))
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Strict, A::Error> {
        let mut items = Vec::new();
        while let Some(Strict(v)) = seq.next_element()? {
            items.push(v);
        }
        Ok(Strict(Value::Array(items)))
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Strict, A::Error> {
        let mut object = serde_json::Map::new();
        while let Some(key) = map.next_key::<String>()? {
            let Strict(v) = map.next_value()?;
            if object.contains_key(&key) {
                return Err(de::Error::custom(format!("duplicate key {key:?}")));
            }
            object.insert(key, v);
        }
        Ok(Strict(Value::Object(object)))
    }
}

/// Parses one log line, refusing duplicate keys.
fn strict_json(line: &str) -> Value {
    match serde_json::from_str::<Strict>(line) {
        Ok(Strict(v)) => v,
        Err(e) => panic!("not strict JSON ({e}): {line}"),
    }
}

#[test]
fn the_strict_parser_catches_the_duplicate_message_key() {
    let old = r#"{"level":"WARN","fields":{"message":"rejected input frame","message":"WheelSpeedsFront"}}"#;
    assert!(serde_json::from_str::<Strict>(old).is_err());
    // serde_json alone takes it.
    assert!(serde_json::from_str::<Value>(old).is_ok());
    let good = r#"{"fields":{"message":"counters","frames_in":3,"list":[1,{"a":null}]}}"#;
    assert_eq!(strict_json(good)["fields"]["frames_in"], 3);
}

/// The counter fields every summary carries, as numbers.
const SUMMARY_FIELDS: [&str; 27] = [
    "frames_in",
    "frames_out",
    "sent",
    "accepted",
    "ignored",
    "rejected",
    "rejected_dlc",
    "rejected_checksum",
    "rejected_counter_repeated",
    "rejected_counter_skipped",
    "rejected_sna",
    "rejected_range",
    "counter_lost",
    "error_frames",
    "bus_off",
    "timeouts_wheel",
    "timeouts_pressure",
    "timeouts_accel",
    "resumes",
    "malformed_lines",
    "time_backwards",
    "rx_failures",
    "rx_dropped",
    "tx_failures",
    "tx_dropped",
    "clamped",
    "resets",
];

/// The fixture log, with a bad checksum on one front wheel frame, the rear wheel frames
/// missing for 0.3 s (two wheel timeouts) and one stray frame stamped an hour early, cut
/// after `cut` lines.
fn troubled_log() -> (Vec<String>, Vec<String>) {
    let mut lines = fixture_lines();
    let t0 = stamp_us(&lines[0]);
    let bad = lines.iter().position(|l| l.contains(" 1A0#")).unwrap() + 50;
    assert!(lines[bad].contains(" 1A0#"));
    let last = lines[bad].pop().unwrap();
    lines[bad].push(if last == '0' { '1' } else { '0' });
    lines.retain(|l| {
        let t = stamp_us(l) - t0;
        !(l.contains(" 1A1#") && (1_000_000..1_300_000).contains(&t))
    });
    let stray = lines
        .iter()
        .position(|l| stamp_us(l) - t0 >= 1_500_000)
        .unwrap();
    lines.insert(stray, restamped("(0.0) vcan0 555#00", t0 - 3_600_000_000));
    let cut = lines
        .iter()
        .position(|l| stamp_us(l).saturating_sub(t0) >= 1_800_000)
        .unwrap();
    let rest = lines.split_off(cut);
    (lines, rest)
}

#[test]
fn json_logs_are_valid_json_with_numeric_counters() {
    let dir = scratch("json", "summary_interval_s = 0.05");
    let (head, tail) = troubled_log();
    let frames = (head.len() + tail.len()) as u64;
    let mut child = estimatord()
        .args(["--log-format", "json", "run", "--config"])
        .arg(dir.join("estimatord.toml"))
        .args(["--bus", "log:-", "--output-bus", "log:/dev/null"])
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(joined(&head).as_bytes()).unwrap();
    stdin.flush().unwrap();
    // A periodic summary that has seen the first part (stdin stays open: a live stream).
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut lines = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let mut line = String::new();
        assert!(
            err.read_line(&mut line).unwrap() > 0,
            "exited early: {lines:?}"
        );
        let v = strict_json(line.trim_end());
        lines.push(v.clone());
        if v["fields"]["message"] == "counters" && v["fields"]["frames_in"] == head.len() as u64 {
            break;
        }
        assert!(Instant::now() < deadline, "no summary: {lines:?}");
    }
    stdin.write_all(joined(&tail).as_bytes()).unwrap();
    drop(stdin);
    let mut rest = String::new();
    err.read_to_string(&mut rest).unwrap();
    assert!(child.wait().unwrap().success(), "{rest}");
    lines.extend(rest.lines().map(strict_json));

    for v in &lines {
        assert!(
            v["level"].is_string() && v["fields"]["message"].is_string(),
            "{v}"
        );
    }
    let fields = |v: &Value| v["fields"].clone();
    let summaries: Vec<Value> = lines
        .iter()
        .map(fields)
        .filter(|f| f["message"] == "counters")
        .collect();
    assert!(summaries.len() >= 2, "{lines:?}");
    for s in &summaries {
        for key in SUMMARY_FIELDS {
            assert!(s[key].is_u64(), "{key} is not a number in {s}");
        }
    }
    let last = summaries.last().unwrap();
    assert_eq!(last["frames_in"], frames, "{last}");
    assert_eq!(last["rejected_checksum"], 1, "{last}");
    assert_eq!(last["time_backwards"], 1, "{last}");
    assert_eq!(last["ignored"], 1, "{last}");
    assert!(last["timeouts_wheel"].as_u64().unwrap() >= 2, "{last}");
    assert!(last["resumes"].as_u64().unwrap() >= 2, "{last}");

    let rejected = lines
        .iter()
        .map(fields)
        .find(|f| {
            f["message"]
                .as_str()
                .unwrap()
                .starts_with("rejected input frame")
        })
        .expect("a rejection warning");
    assert_eq!(rejected["dbc_message"], "WheelSpeedsFront", "{rejected}");
    assert_eq!(rejected["reason"], "checksum", "{rejected}");
    assert!(rejected["suppressed"].is_u64(), "{rejected}");
    let back = lines
        .iter()
        .map(fields)
        .find(|f| {
            f["message"]
                .as_str()
                .unwrap()
                .contains("time went backwards")
        })
        .expect("a time warning");
    // Behind the frame before it, at 1.49 s.
    assert_eq!(
        back["back_us"].as_u64(),
        Some(3_600_000_000 + 1_490_000),
        "{back}"
    );
    assert!(
        lines
            .iter()
            .map(fields)
            .any(|f| f["message"].as_str().unwrap().contains("timed out")
                && f["wheel"].is_string()),
        "{lines:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn text_logs_keep_the_summary_on_one_line() {
    let dir = scratch("text-summary", "");
    let o = replay_with(
        &dir.join("estimatord.toml"),
        &dir.join("drive.log"),
        &dir.join("out.log"),
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    let summary: Vec<&str> = err.lines().filter(|l| l.contains("frames in=")).collect();
    assert_eq!(summary.len(), 1, "{err}");
    for key in [
        " out=",
        " rejected=0 (dlc=0 ",
        " timeouts wheel=0 ",
        " time_backwards=0 ",
        " rx_failures=0 rx_dropped=0 ",
        " resets=0",
        " sensor_isolations=0",
    ] {
        assert!(summary[0].contains(key), "{key:?} not in {}", summary[0]);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------
// 4. Time that goes backwards, and an empty input.
// ---------------------------------------------------------------------------------------

const T0: u64 = 1_700_000_000_000_000;

#[test]
fn a_frame_stamped_back_is_counted_and_processed_at_the_last_good_time() {
    let setup = four_wheels();
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    let (t, _) = steady(&mut p, &mut ecu, T0, 20, [80.0; 4]);
    let before = p.wheel_estimate(WheelName::FL).unwrap();
    // A whole cycle stamped 2 s early: every frame of it counts, and is used.
    let frames = ecu.cycle([79.0; 4], [0.0; 4], 0.0);
    let out = feed_all(&mut p, t - 2_000_000, &frames);
    assert_eq!(
        p.counters().time_backwards,
        1,
        "one step back, then on its time line"
    );
    assert_eq!(p.counters().accepted, 21 * 5, "nothing dropped");
    assert_eq!(ids(&out).iter().filter(|&&id| id == 0x300).count(), 2);
    // Processed at the last good time: a zero-length step on a new reading.
    let after = p.wheel_estimate(WheelName::FL).unwrap();
    assert_ne!(after, before);
    assert!((after.speed_mps - before.speed_mps).abs() < 0.3);
    // The next cycle stays on the new time line, 10 ms later: no gap, no timeout.
    let (_, _) = steady(&mut p, &mut ecu, t - 2_000_000 + 10_000, 5, [79.0; 4]);
    assert_eq!(p.counters().time_backwards, 1);
    assert_eq!(p.counters().wheel_timeouts, 0);
    assert_eq!(p.counters().accepted, 26 * 5);
    assert!(p.wheel_estimate(WheelName::RR).is_some());
}

#[test]
fn a_stray_frame_stamped_far_back_leaves_the_clock_alone() {
    let setup = four_wheels();
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    let (t, _) = steady(&mut p, &mut ecu, T0, 20, [80.0; 4]);
    let stray = canbus::Frame::standard(0x555, &[0]).unwrap();
    feed(&mut p, t - 3_600_000_000, &stray);
    assert_eq!(p.counters().time_backwards, 1);
    // Back on time: 10 ms after the last good frame, not an hour.
    steady(&mut p, &mut ecu, t, 5, [80.0; 4]);
    assert_eq!(p.counters().wheel_timeouts, 0);
    assert_eq!(p.counters().time_backwards, 1);
}

#[test]
fn a_replay_of_a_spliced_log_warns_rate_limited_and_drops_nothing() {
    let dir = scratch("spliced", "");
    let mut lines = fixture_lines();
    let t0 = stamp_us(&lines[0]);
    // From 1 s on, the log is 10 s earlier (two recordings spliced), and after that every
    // 20th frame is 5 µs behind the one before it (jitter of a merged log): the third of
    // its cycle's five frames, which share one timestamp.
    let splice = lines
        .iter()
        .position(|l| stamp_us(l) - t0 >= 1_000_000)
        .unwrap();
    let mut jittered = 0;
    for (i, line) in lines.iter_mut().enumerate().skip(splice) {
        let mut t = stamp_us(line) - 10_000_000;
        if i > splice + 5 && i % 20 == 2 {
            t -= 5;
            jittered += 1;
        }
        *line = restamped(line, t);
    }
    std::fs::write(dir.join("spliced.log"), joined(&lines)).unwrap();
    let o = replay_with(
        &dir.join("estimatord.toml"),
        &dir.join("spliced.log"),
        &dir.join("out.log"),
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    let summary = err.lines().find(|l| l.contains("frames in=")).unwrap();
    assert!(
        summary.contains(&format!(" time_backwards={} ", 1 + jittered)),
        "{summary}"
    );
    assert!(
        summary.contains(&format!("frames in={} ", lines.len())),
        "{summary}"
    );
    assert!(
        summary.contains(" rejected=0 ") && summary.contains(" timeouts wheel=0 "),
        "{summary}"
    );
    // Warned, but at most once per second of log time (the log is 2.83 s long).
    let warnings: Vec<&str> = err
        .lines()
        .filter(|l| l.contains("WARN") && l.contains("input time went backwards"))
        .collect();
    assert!(!warnings.is_empty() && warnings.len() <= 3, "{err}");
    // The splice: from 0.99 s to 1.00 s - 10 s.
    assert!(warnings[0].contains("by 9990000 µs"), "{err}");
    // Every wheel frame still answered.
    let out = std::fs::read_to_string(dir.join("out.log")).unwrap();
    let golden = std::fs::read_to_string(fixtures_dir().join("four-wheel.out.log")).unwrap();
    assert_eq!(out.lines().count(), golden.lines().count());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_empty_input_warns_no_frames() {
    let dir = scratch("empty", "");
    for (input, what) in [("", "empty"), ("\n\n", "blank lines")] {
        std::fs::write(dir.join("empty.log"), input).unwrap();
        let o = replay_with(
            &dir.join("estimatord.toml"),
            &dir.join("empty.log"),
            &dir.join("out.log"),
            &[],
        );
        assert!(o.status.success(), "{what}: {}", stderr(&o));
        let err = stderr(&o);
        assert!(
            err.lines()
                .any(|l| l.contains("WARN") && l.contains("no frames in the input")),
            "{what}: {err}"
        );
    }
    // A log with frames does not say so.
    let o = replay_with(
        &dir.join("estimatord.toml"),
        &dir.join("drive.log"),
        &dir.join("out.log"),
        &[],
    );
    assert!(!stderr(&o).contains("no frames"), "{}", stderr(&o));
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------
// The service loop with a reader that goes away and a source that loses frames.
// ---------------------------------------------------------------------------------------

/// A source of steady four-wheel cycles that says the kernel dropped `drops_per_frame`
/// frames before each one (as SocketCAN's `SO_RXQ_OVFL` count would).
struct LossySource {
    frames: std::collections::VecDeque<canbus::transport::Received>,
    drops_per_frame: u64,
    dropped: u64,
}

impl LossySource {
    fn new(cycles: u64, drops_per_frame: u64) -> Self {
        let mut ecu = Ecu::new();
        let mut frames = std::collections::VecDeque::new();
        for k in 0..cycles {
            for frame in ecu.cycle([80.0; 4], [0.0; 4], 0.0) {
                frames.push_back(canbus::transport::Received {
                    timestamp: canbus::Timestamp::from_micros(T0 + k * 10_000),
                    frame,
                });
            }
        }
        Self {
            frames,
            drops_per_frame,
            dropped: 0,
        }
    }
}

impl canbus::transport::FrameSource for LossySource {
    async fn recv(
        &mut self,
    ) -> Result<Option<canbus::transport::Received>, canbus::transport::BusError> {
        let next = self.frames.pop_front();
        if next.is_some() {
            self.dropped += self.drops_per_frame;
        }
        Ok(next)
    }

    fn rx_dropped(&self) -> u64 {
        self.dropped
    }
}

/// A sink whose reader goes away after `accept` frames (EPIPE from then on).
struct ClosingSink {
    accept: u64,
    sent: u64,
}

impl canbus::transport::FrameSink for ClosingSink {
    async fn send(
        &mut self,
        _: canbus::Timestamp,
        _: &canbus::Frame,
    ) -> Result<(), canbus::transport::BusError> {
        if self.sent == self.accept {
            return Err(canbus::transport::BusError::Io {
                op: "write log",
                source: std::io::ErrorKind::BrokenPipe.into(),
            });
        }
        self.sent += 1;
        Ok(())
    }

    async fn flush(&mut self) -> Result<(), canbus::transport::BusError> {
        Ok(())
    }
}

#[tokio::test]
async fn a_reader_that_goes_away_ends_the_run_without_an_error() {
    let setup = four_wheels();
    let report = estimatord::run(
        LossySource::new(50, 0),
        ClosingSink {
            accept: 30,
            sent: 0,
        },
        &setup,
        estimatord::RunOptions::replay(false),
        std::future::pending(),
    )
    .await
    .expect("a closed output is not an error");
    assert!(report.output_closed);
    assert!(!report.input_ended);
    assert_eq!(report.stats.frames_sent, 30);
    // It stopped there: not all 250 frames were read.
    assert!(report.counters.frames_in < 250, "{:?}", report.counters);

    // Any other send failure still is an error.
    struct Broken;
    impl canbus::transport::FrameSink for Broken {
        async fn send(
            &mut self,
            _: canbus::Timestamp,
            _: &canbus::Frame,
        ) -> Result<(), canbus::transport::BusError> {
            Err(canbus::transport::BusError::Io {
                op: "write log",
                source: std::io::ErrorKind::PermissionDenied.into(),
            })
        }
        async fn flush(&mut self) -> Result<(), canbus::transport::BusError> {
            Ok(())
        }
    }
    let result = estimatord::run(
        LossySource::new(5, 0),
        Broken,
        &setup,
        estimatord::RunOptions::replay(false),
        std::future::pending(),
    )
    .await;
    assert!(
        matches!(result, Err(estimatord::RunError::Send(_))),
        "{result:?}"
    );
}

#[tokio::test]
async fn the_kernels_drops_reach_the_counters() {
    let setup = four_wheels();
    let (sink, _keep) = canbus::transport::channel(4096);
    let report = estimatord::run(
        LossySource::new(10, 3),
        sink,
        &setup,
        estimatord::RunOptions::replay(false),
        std::future::pending(),
    )
    .await
    .unwrap();
    assert_eq!(report.counters.frames_in, 50);
    assert_eq!(report.stats.rx_dropped, 150);
    let line = estimatord::service::summary_line(&report.counters, &report.stats);
    assert!(line.contains(" rx_dropped=150 "), "{line}");
}
