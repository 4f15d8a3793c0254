//! The worked examples in `examples/` (issue 13): an estimatord config for each of five real
//! cars of four brands, reading the car's own opendbc DBC.
//!
//! For each example:
//! - `estimatord check --config` accepts it and prints `ok`, and its README names the DBC's
//!   source and carries opendbc's licence;
//! - `sim-bus run --scenario four-wheel --vehicle-config` writes a log through the car's DBC
//!   (its signal names, units, periods and E2E profile), `estimatord replay` reads it with the
//!   same config, accepts every frame, and its `VehicleSpeed` (decoded with the built-in
//!   `vehicle.dbc`) tracks the simulator's truth while `VehicleSpeedValid` = 1. The Honda,
//!   Volkswagen and Hyundai checksums are also checked with opendbc's own algorithms, rewritten here, so a
//!   profile the simulator and the daemon got wrong the same way would not pass.
//!
//! For the 2017 RAV4, the real comma2k19 drive (`tests/data/comma2k19/`) is replayed through
//! the daemon too and scored against the median of its four wheels and against its `SPEED`.
//! For the Kona EV, the real parked car's frames (`tests/data/kona-ev-2019/`, both of its
//! buses) go through `check --input` and `replay`: every frame of the chosen bus is accepted.
//!
//! Run with `--nocapture` for the figures; the bounds are the measured figures with margin
//! (see each `Bounds`), tight enough that a regression of the daemon, the simulator's
//! encoding or an example fails them.

use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};

use dbc::Database;
use e2e_tests::bins::workspace_root;
use e2e_tests::pipe::{command, scratch_dir, tail};
use e2e_tests::{Codec, Record, Truth, parse_log};

/// The examples, by folder under `examples/`.
const EXAMPLES: &[&str] = &[
    "toyota-rav4-2017",
    "toyota-rav4-2019",
    "honda-civic-2016",
    "vw-golf-mk7-mqb",
    "hyundai-kona-ev-2019",
];

fn config(example: &str) -> PathBuf {
    workspace_root()
        .join("examples")
        .join(example)
        .join("estimatord.toml")
}

/// `estimatord replay --config C --input I --output O [EXTRA…]`, which must succeed.
fn replay(config: &Path, input: &Path, output: &Path, extra: &[&str], what: &str) -> Output {
    let mut cmd = command("estimatord").unwrap();
    cmd.args(["replay", "--config"])
        .arg(config)
        .arg("--input")
        .arg(input)
        .arg("--output")
        .arg(output)
        .args(extra);
    run(cmd, what)
}

/// `estimatord check --config C [--input LOG] [EXTRA…]`'s stdout; it must succeed.
fn check(config: &Path, input: Option<&Path>, extra: &[&str], what: &str) -> String {
    let mut cmd = command("estimatord").unwrap();
    cmd.args(["check", "--config"]).arg(config);
    if let Some(log) = input {
        cmd.arg("--input").arg(log);
    }
    cmd.args(extra);
    String::from_utf8_lossy(&run(cmd, what).stdout).into_owned()
}

fn run(mut cmd: std::process::Command, what: &str) -> Output {
    let out = cmd
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("{what}: could not start: {e}"));
    assert!(
        out.status.success(),
        "{what} failed ({}):\nstdout: {}\nstderr: {}",
        out.status,
        tail(&String::from_utf8_lossy(&out.stdout), 20),
        tail(&String::from_utf8_lossy(&out.stderr), 20)
    );
    out
}

/// The `dbc = "..."` of a config, resolved against its folder.
fn dbc_of(config: &Path) -> PathBuf {
    let text = std::fs::read_to_string(config).unwrap();
    let value: toml::Table = toml::from_str(&text).unwrap();
    let dbc = value["dbc"].as_str().expect("every example names its DBC");
    config.parent().unwrap().join(dbc)
}

#[test]
fn every_example_folder_is_tested() {
    let mut found: Vec<String> = std::fs::read_dir(workspace_root().join("examples"))
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    found.sort();
    let mut listed: Vec<String> = EXAMPLES.iter().map(|s| (*s).to_owned()).collect();
    listed.sort();
    assert_eq!(found, listed, "examples/ and EXAMPLES differ");
}

#[test]
fn every_example_checks_ok_and_names_its_dbc_source() {
    let licence =
        std::fs::read_to_string(workspace_root().join("tests/data/comma2k19/LICENSE-opendbc"))
            .unwrap();
    let licence_line = licence
        .lines()
        .find(|l| l.starts_with("Permission is hereby granted"))
        .unwrap();
    for example in EXAMPLES {
        let config = config(example);
        let stdout = check(
            &config,
            None,
            &[],
            &format!("estimatord check --config {}", config.display()),
        );
        assert_eq!(
            stdout.lines().last(),
            Some("ok"),
            "{example}: check must end in a plain ok (no warnings):\n{stdout}"
        );
        // Every mapped message has its period from the config (opendbc declares none).
        assert!(
            !stdout.contains("assumed: no cycle time declared"),
            "{example}:\n{stdout}"
        );
        let dbc = dbc_of(&config);
        Database::from_path(&dbc).unwrap_or_else(|e| panic!("{}: {e}", dbc.display()));
        let readme = std::fs::read_to_string(config.parent().unwrap().join("README.md")).unwrap();
        let name = dbc.file_name().unwrap().to_string_lossy().into_owned();
        assert!(readme.contains(&name), "{example}: README names {name}");
        assert!(
            readme.contains("github.com/commaai/opendbc") && readme.contains("7343a66"),
            "{example}: README gives the DBC's repository and commit"
        );
        // The vendored DBCs carry opendbc's licence with them (the RAV4's is next to the
        // committed comma2k19 copy).
        if dbc.starts_with(config.parent().unwrap()) {
            assert!(
                readme.contains(licence_line),
                "{example}: README carries opendbc's MIT licence"
            );
        }
    }
}

/// Measured figures of one simulated run.
#[derive(Debug)]
struct Score {
    /// Acceleration samples at full scale (`accel_full_scale=`), and the accelerometer's
    /// timeouts (`timeouts … accel=`).
    clipped: u64,
    accel_timeouts: u64,
    estimates: usize,
    valid: usize,
    rmse_mps: f64,
    max_abs_mps: f64,
    accel_fault: bool,
}

/// What a simulated run must reach.
struct Bounds {
    rmse_mps: f64,
    max_abs_mps: f64,
    valid_share: f64,
    /// The accelerometer is isolated at some point.
    accel_fault: bool,
    /// The stop drives the accelerometer to its full scale (its samples then left out).
    accel_clips: bool,
}

/// `sim-bus run --scenario four-wheel --vehicle-config C --bus log:in.log --truth truth.csv`,
/// then `estimatord replay --config C --input in.log --output out.log`.
fn simulate(example: &str) -> Score {
    let config = config(example);
    let dir = scratch_dir(&format!("examples-{example}")).unwrap();
    let input = dir.join("in.log");
    let output = dir.join("out.log");
    let truth = dir.join("truth.csv");
    let mut sim = command("sim-bus").unwrap();
    sim.args(["run", "--scenario", "four-wheel", "--vehicle-config"])
        .arg(&config)
        .arg("--bus")
        .arg(format!("log:{}", input.display()))
        .arg("--truth")
        .arg(&truth);
    run(sim, &format!("{example}: sim-bus run"));
    let out = replay(
        &config,
        &input,
        &output,
        &[],
        &format!("{example}: estimatord replay"),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);

    // The car's frames as the simulator wrote them: the daemon accepts every one (checksums,
    // counters, ranges), and they are the car's messages, not vehicle.dbc's.
    let in_log = parse_log("input log", &std::fs::read_to_string(&input).unwrap()).unwrap();
    let car = Database::from_path(&dbc_of(&config)).unwrap();
    assert!(!in_log.is_empty());
    for rec in &in_log {
        assert!(
            car.message(rec.frame.id()).is_some(),
            "{example}: frame {:#x} is not in the car's DBC",
            rec.frame.id()
        );
    }
    // Independently of the dbc crate: the checksums as opendbc computes them.
    let opendbc_checks = in_log
        .iter()
        .filter(|rec| match (example, rec.frame.id()) {
            ("honda-civic-2016", id) => {
                let d = rec.frame.data();
                assert_eq!(
                    opendbc_honda_checksum(id, d),
                    d[d.len() - 1] & 0x0F,
                    "{example}: line {} fails opendbc's honda_checksum",
                    rec.line
                );
                true
            }
            ("vw-golf-mk7-mqb", id @ (0x101 | 0x106)) => {
                let d = rec.frame.data();
                assert_eq!(
                    opendbc_vw_mqb_checksum(id, d),
                    d[0],
                    "{example}: line {} fails opendbc's volkswagen_mqb_meb_checksum",
                    rec.line
                );
                true
            }
            ("hyundai-kona-ev-2019", id @ (0x386 | 0x394)) => {
                let d = rec.frame.data();
                let (expected, found) = if id == 0x386 {
                    (
                        opendbc_hyundai_whl_spd11_checksum(d),
                        (d[5] >> 6) | (d[7] >> 6) << 2,
                    )
                } else {
                    (opendbc_hyundai_tcs13_checksum(d), d[6] & 0x0F)
                };
                assert_eq!(
                    expected, found,
                    "{example}: line {} fails opendbc's Hyundai checksum",
                    rec.line
                );
                true
            }
            _ => false,
        })
        .count();
    if !example.starts_with("toyota-rav4") {
        assert!(
            opendbc_checks > 500,
            "{example}: {opendbc_checks} frames checked"
        );
    }
    let summary = stderr
        .lines()
        .rfind(|l| l.contains("frames in="))
        .unwrap_or_else(|| panic!("{example}: no counters summary in\n{stderr}"));
    assert!(
        summary.contains(&format!("frames in={} ", in_log.len()))
            && summary.contains(&format!("accepted={} ", in_log.len()))
            && summary.contains(" rejected=0 ")
            && summary.contains("timeouts wheel=0 pressure=0 ")
            && summary.contains(" switch=0 "),
        "{example}: every simulated frame is accepted, no wheel or brake input times out:\n{summary}"
    );
    // An accelerometer at its full scale is not used, and one that stays there times out.
    let count = |key: &str| -> u64 {
        summary
            .split_whitespace()
            .find_map(|w| w.strip_prefix(key))
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("{example}: no {key} in {summary}"))
    };
    let (clipped, accel_timeouts) = (count("accel_full_scale="), count("accel="));

    let codec = Codec::builtin().unwrap();
    let truth = Truth::read(&truth).unwrap();
    let speed_col = truth.column("vehicle_speed_mps").unwrap();
    let out_log = parse_log("output log", &std::fs::read_to_string(&output).unwrap()).unwrap();
    let estimates: Vec<&Record> = out_log
        .iter()
        .filter(|r| codec.value(&r.frame, "VehicleSpeed").is_some())
        .collect();
    let mut errors = Vec::new();
    for rec in &estimates {
        if !codec.flag(rec, "VehicleSpeedValid").unwrap() {
            continue;
        }
        let v = codec.require(rec, "VehicleSpeed").unwrap();
        let row = truth
            .rows
            .iter()
            .find(|row| row.time_us == rec.time_us)
            .unwrap_or_else(|| panic!("{example}: no truth row at {} µs", rec.time_us));
        errors.push(v - row.values[speed_col]);
    }
    let accel_fault = out_log.iter().any(|r| {
        codec
            .value(&r.frame, "AccelFault")
            .is_some_and(|v| v.unwrap() >= 0.5)
    });
    assert!(!errors.is_empty(), "{example}: no valid estimate");
    Score {
        clipped,
        accel_timeouts,
        estimates: estimates.len(),
        valid: errors.len(),
        rmse_mps: (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt(),
        max_abs_mps: errors.iter().fold(0.0, |m, e| e.abs().max(m)),
        accel_fault,
    }
}

/// opendbc's `honda_checksum` (`opendbc/can/`): 8 minus the nibble sum of the id and the
/// data without the checksum's low nibble of the last byte (+3 for extended ids), mod 16.
fn opendbc_honda_checksum(id: u32, data: &[u8]) -> u8 {
    let mut sum: i32 = 0;
    let mut a = id;
    while a != 0 {
        sum += (a & 0xF) as i32;
        a >>= 4;
    }
    for (i, &b) in data.iter().enumerate() {
        let x = if i == data.len() - 1 { b >> 4 } else { b };
        sum += i32::from(x & 0xF) + i32::from(x >> 4);
    }
    let mut s = 8 - sum;
    if id > 0x7FF {
        s += 3;
    }
    (s & 0xF) as u8
}

/// opendbc's `volkswagen_mqb_meb_checksum` (`opendbc/car/volkswagen/mqbcan.py`): CRC-8H2F
/// over bytes 1.., then the message's constant for the counter (ESP_02 0xAA, ESP_05 0x07).
fn opendbc_vw_mqb_checksum(id: u32, data: &[u8]) -> u8 {
    let step = |crc: u8| {
        (0..8).fold(crc, |c, _| {
            if c & 0x80 != 0 {
                (c << 1) ^ 0x2F
            } else {
                c << 1
            }
        })
    };
    let mut crc = 0xFFu8;
    for &b in &data[1..] {
        crc = step(crc ^ b);
    }
    let constant = match id {
        0x101 => 0xAA,
        0x106 => 0x07,
        other => panic!("no MQB constant for {other:#x} here"),
    };
    crc = step(crc ^ constant);
    crc ^ 0xFF
}

/// opendbc's WHL_SPD11 checksum (`opendbc/safety/tests/test_hyundai.py` `checksum`, 0x386):
/// the set bits but the top two of bytes 1, 3, 5 and 7 (counter and checksum), xor 9.
fn opendbc_hyundai_whl_spd11_checksum(data: &[u8]) -> u8 {
    let mut bits = 0u32;
    for (i, &b) in data.iter().enumerate() {
        let b = if matches!(i, 1 | 3 | 5 | 7) {
            b & 0x3F
        } else {
            b
        };
        bits += b.count_ones();
    }
    ((bits ^ 9) & 0xF) as u8
}

/// opendbc's TCS13 checksum (same function, 0x394): 16 minus the nibble sum of bytes 0..7
/// with the checksum's low nibble of byte 6 cleared, mod 16.
fn opendbc_hyundai_tcs13_checksum(data: &[u8]) -> u8 {
    let mut sum = 0u32;
    for (i, &b) in data.iter().take(7).enumerate() {
        let b = if i == 6 { b & 0xF0 } else { b };
        sum += u32::from(b >> 4) + u32::from(b & 0xF);
    }
    ((16 - sum % 16) % 16) as u8
}

fn check_simulated(example: &str, bounds: &Bounds) {
    let s = simulate(example);
    let share = s.valid as f64 / s.estimates as f64;
    eprintln!(
        "{example}: four-wheel through the car's DBC: {} estimates, valid {:.1} %; \
         VehicleSpeed vs truth while valid: RMSE {:.3} m/s, max |error| {:.3} m/s; \
         AccelFault {}; accelerometer at full scale {} samples, timed out {} times",
        s.estimates,
        100.0 * share,
        s.rmse_mps,
        s.max_abs_mps,
        s.accel_fault,
        s.clipped,
        s.accel_timeouts
    );
    assert!(s.rmse_mps <= bounds.rmse_mps, "{example}: {s:?}");
    assert!(s.max_abs_mps <= bounds.max_abs_mps, "{example}: {s:?}");
    assert!(
        share >= bounds.valid_share,
        "{example}: valid share {share}: {s:?}"
    );
    assert_eq!(s.accel_fault, bounds.accel_fault, "{example}: {s:?}");
    if bounds.accel_clips {
        assert!(s.clipped > 0, "{example}: {s:?}");
    } else {
        assert_eq!((s.clipped, s.accel_timeouts), (0, 0), "{example}: {s:?}");
    }
}

// Measured (seed of the scenario): RAV4 RMSE 0.021, max
// 0.068, valid 93.6 %; Civic 0.015, 0.175, 58.7 %; Golf 0.048, 0.117, 78.2 %; Kona EV 0.007,
// 0.023, 75.5 %.

/// Both RAV4s: the 2019's is the 2017's mapping on the TSS2 car's DBC (BRAKE_MODULE at 0x226).
const RAV4_BOUNDS: Bounds = Bounds {
    rmse_mps: 0.06,
    max_abs_mps: 0.15,
    valid_share: 0.85,
    accel_fault: false,
    accel_clips: false,
};

#[test]
fn toyota_rav4_2017_tracks_the_simulated_stop() {
    check_simulated("toyota-rav4-2017", &RAV4_BOUNDS);
}

#[test]
fn toyota_rav4_2019_tracks_the_simulated_stop() {
    check_simulated("toyota-rav4-2019", &RAV4_BOUNDS);
}

#[test]
fn honda_civic_2016_tracks_the_simulated_stop() {
    // KINEMATICS.LONG_ACCEL is 9 bits of 0.02 m/s²: it clips at -5.1 m/s², so in the ABS
    // stop (about -9 m/s²) its readings sit at full scale. The daemon leaves those out (the
    // last value below full scale held, its error growing, then the wheels' trend), so
    // VehicleSpeedValid drops while the wheels alone cannot vouch for the speed, and the
    // accelerometer is never found faulty: it measures right up to its rail.
    check_simulated(
        "honda-civic-2016",
        &Bounds {
            rmse_mps: 0.04,
            max_abs_mps: 0.25,
            valid_share: 0.45,
            accel_fault: false,
            accel_clips: true,
        },
    );
}

#[test]
fn vw_golf_mk7_tracks_the_simulated_stop() {
    check_simulated(
        "vw-golf-mk7-mqb",
        &Bounds {
            rmse_mps: 0.10,
            max_abs_mps: 0.25,
            valid_share: 0.65,
            accel_fault: false,
            accel_clips: false,
        },
    );
}

#[test]
fn hyundai_kona_ev_2019_tracks_the_simulated_stop() {
    // ESP12.LONG_ACCEL ends at -10.23 / +10.24 m/s²: the stop's -10 m/s² with the sensor's noise
    // reaches it, and those samples are left out as the Civic's are.
    check_simulated(
        "hyundai-kona-ev-2019",
        &Bounds {
            rmse_mps: 0.04,
            max_abs_mps: 0.10,
            valid_share: 0.65,
            accel_fault: false,
            accel_clips: true,
        },
    );
}

/// The Kona EV's real frames (SavvyCAN CSV) as a `candump -L` log, in time order.
fn kona_ev_candump() -> String {
    let csv = std::fs::read_to_string(workspace_root().join("tests/data/kona-ev-2019/parked.csv"))
        .unwrap();
    let mut lines: Vec<(u64, String)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            // Time Stamp (µs), ID, Extended, Bus, LEN, D1..D8
            let f: Vec<&str> = l.trim_end().split(',').collect();
            let t: u64 = f[0].parse().unwrap();
            let id = u32::from_str_radix(f[1], 16).unwrap();
            let len: usize = f[4].parse().unwrap();
            let data: String = f[5..5 + len].concat();
            let line = format!(
                "({}.{:06}) can{} {id:03X}#{data}",
                t / 1_000_000,
                t % 1_000_000,
                f[3]
            );
            (t, line)
        })
        .collect();
    lines.sort_by_key(|(t, _)| *t);
    lines.into_iter().map(|(_, l)| l + "\n").collect()
}

/// The Kona EV example on the real car's frames: its WHL_SPD11 split bit-count checksums,
/// TCS13's nibble sums and ESP12 (unchecked) are all accepted, on one of its two buses.
#[test]
fn hyundai_kona_ev_2019_reads_the_real_cars_frames() {
    let config = config("hyundai-kona-ev-2019");
    let dir = scratch_dir("examples-kona-real").unwrap();
    let input = dir.join("parked.log");
    std::fs::write(&input, kona_ev_candump()).unwrap();
    let output = dir.join("out.log");

    // Both buses carry every frame (the gateway's copy): unfiltered, the periods mix them.
    let both = check(&config, Some(&input), &[], "check --input, both buses");
    assert!(
        both.contains("WHL_SPD11 is on 2 interfaces (can0, can1)"),
        "{both}"
    );
    // One bus: the periods the config declares.
    let one = check(
        &config,
        Some(&input),
        &["--interface", "can0"],
        "check --input on can0",
    );
    for (message, ms) in [("ESP12", 10), ("WHL_SPD11", 20), ("TCS13", 20)] {
        assert!(
            one.contains(&format!("[message.{message}]\n  cycle_ms = {ms}\n")),
            "{message}: {one}"
        );
    }

    let out = replay(
        &config,
        &input,
        &output,
        &["--interface", "can0"],
        "estimatord replay of the Kona EV",
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    let summary = stderr.lines().rfind(|l| l.contains("frames in=")).unwrap();
    // 542 WHL_SPD11 + 339 TCS13 + 679 ESP12 frames on can0, as many on can1.
    assert!(
        summary.contains("frames in=1560 ")
            && summary.contains("accepted=1560 ")
            && summary.contains(" rejected=0 ")
            && summary.contains("other_interface=1560 "),
        "{summary}"
    );
    // The car is parked: every valid estimate says so.
    let codec = Codec::builtin().unwrap();
    let out_log = parse_log("output log", &std::fs::read_to_string(&output).unwrap()).unwrap();
    let speeds: Vec<(f64, bool)> = out_log
        .iter()
        .filter(|r| codec.value(&r.frame, "VehicleSpeed").is_some())
        .map(|r| {
            (
                codec.require(r, "VehicleSpeed").unwrap(),
                codec.flag(r, "VehicleSpeedValid").unwrap(),
            )
        })
        .collect();
    let valid = speeds.iter().filter(|s| s.1).count();
    eprintln!(
        "Kona EV parked, through examples/hyundai-kona-ev-2019: {} estimates, {valid} valid, \
         max |VehicleSpeed| while valid {:.3} m/s",
        speeds.len(),
        speeds
            .iter()
            .filter(|s| s.1)
            .fold(0.0f64, |m, s| s.0.abs().max(m))
    );
    assert_eq!(speeds.len(), 542, "one estimate per WHL_SPD11 frame");
    assert!(valid >= 400, "{valid} valid estimates");
    assert!(speeds.iter().filter(|s| s.1).all(|s| s.0.abs() <= 0.05));
}

/// `estimatord replay` of a real drive into `target/e2e-tests/examples-<tag>-real/out.log`
/// (returned), which must accept every frame and isolate no sensor.
fn replay_real_drive(config: &Path, input: &Path, tag: &str, what: &str) -> PathBuf {
    let output = scratch_dir(&format!("examples-{tag}-real"))
        .unwrap()
        .join("out.log");
    let out = replay(
        config,
        input,
        &output,
        &[],
        &format!("estimatord replay of {what}"),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    let summary = stderr.lines().rfind(|l| l.contains("frames in=")).unwrap();
    assert!(
        summary.contains(" rejected=0 ") && summary.contains("sensor_isolations=0"),
        "{summary}"
    );
    output
}

/// The RAV4 example on the real comma2k19 drive, through the daemon.
#[test]
fn toyota_rav4_2017_replays_the_real_drive() {
    let config = config("toyota-rav4-2017");
    let data = workspace_root().join("tests/data/comma2k19");
    let input = data.join("rav4-2017-segment40.log");
    let output = replay_real_drive(&config, &input, "rav4", "the comma2k19 drive");

    let car = Database::from_path(&dbc_of(&config)).unwrap();
    let value = |rec: &Record, message: &str, signal: &str| -> f64 {
        let m = car.message_by_name(message).unwrap();
        let s = m.signal(signal).unwrap();
        s.raw_to_physical(s.decode_raw(rec.frame.data()).unwrap())
    };
    let wheels_id = car.message_by_name("WHEEL_SPEEDS").unwrap().id();
    let speed_id = car.message_by_name("SPEED").unwrap().id();
    let in_log = parse_log("comma2k19 log", &std::fs::read_to_string(&input).unwrap()).unwrap();
    let codec = Codec::builtin().unwrap();
    let out_log = parse_log("output log", &std::fs::read_to_string(&output).unwrap()).unwrap();

    // Each estimate against the last wheel and SPEED frames at or before it.
    let (mut median, mut speed) = (None, None);
    let mut next = in_log.iter().peekable();
    let (mut vs_median, mut vs_speed, mut median_vs_speed) = (Vec::new(), Vec::new(), Vec::new());
    let mut estimates = 0usize;
    for rec in out_log
        .iter()
        .filter(|r| codec.value(&r.frame, "VehicleSpeed").is_some())
    {
        while let Some(i) = next.next_if(|i| i.time_us <= rec.time_us) {
            if i.frame.id() == wheels_id {
                let mut w = ["FL", "FR", "RL", "RR"]
                    .map(|c| value(i, "WHEEL_SPEEDS", &format!("WHEEL_SPEED_{c}")) / 3.6);
                w.sort_by(f64::total_cmp);
                median = Some(0.5 * (w[1] + w[2]));
            } else if i.frame.id() == speed_id {
                speed = Some(value(i, "SPEED", "SPEED") / 3.6);
            }
        }
        estimates += 1;
        if !codec.flag(rec, "VehicleSpeedValid").unwrap() {
            continue;
        }
        let v = codec.require(rec, "VehicleSpeed").unwrap();
        let (Some(m), Some(s)) = (median, speed) else {
            panic!("an estimate before the first wheel and SPEED frames");
        };
        vs_median.push(v - m);
        vs_speed.push(v - s);
        median_vs_speed.push(m - s);
    }
    let rmse = |e: &[f64]| (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
    let max_abs = |e: &[f64]| e.iter().fold(0.0f64, |m, x| x.abs().max(m));
    let share = vs_median.len() as f64 / estimates as f64;
    eprintln!(
        "comma2k19 RAV4 through examples/toyota-rav4-2017: {estimates} estimates, valid {:.1} %; \
         VehicleSpeed vs wheel median: RMSE {:.3} m/s, max |error| {:.3} m/s; vs SPEED: RMSE \
         {:.3} m/s, max |error| {:.3} m/s (the wheel median itself vs SPEED: RMSE {:.3}, max {:.3})",
        100.0 * share,
        rmse(&vs_median),
        max_abs(&vs_median),
        rmse(&vs_speed),
        max_abs(&vs_speed),
        rmse(&median_vs_speed),
        max_abs(&median_vs_speed),
    );
    // Measured: valid 98.6 %, vs median RMSE 0.026, max 0.252 (σ 0.28 there: front and rear
    // 0.5 m/s apart over a bump); vs SPEED RMSE 0.365, max 1.43 (SPEED reads about 2 % above
    // the wheels, and follows the front wheels' 1.2 m/s spike over that bump: the median
    // itself is 0.363 and 1.49 off it).
    assert!(share >= 0.93, "valid share {share}");
    assert!(
        rmse(&vs_median) <= 0.08,
        "RMSE vs wheel median {}",
        rmse(&vs_median)
    );
    assert!(
        max_abs(&vs_median) < 0.5,
        "max vs wheel median {}",
        max_abs(&vs_median)
    );
    assert!(rmse(&vs_speed) <= 0.45, "RMSE vs SPEED {}", rmse(&vs_speed));
    assert!(
        max_abs(&vs_speed) <= max_abs(&median_vs_speed) + 0.1,
        "max vs SPEED {} (the median: {})",
        max_abs(&vs_speed),
        max_abs(&median_vs_speed)
    );
    // No worse against SPEED than the wheels themselves are, beyond a few cm/s.
    assert!(rmse(&vs_speed) <= rmse(&median_vs_speed) + 0.03);
}

/// A second brand's real drive, through the daemon: a Subaru WRX (pre-global platform) pulling
/// through its gears from 22 to 94 km/h and braking at 2.5 m/s² for its last 1.7 s, logged by
/// its owner and read with opendbc's `subaru_outback_2015_generated.dbc`
/// (`tests/data/eldominio-subaru-wrx/`, see its README for the sources and licences). No
/// frame is lost; the reference is the wheels' median (the car's `Brake_Pedal.Speed` reads
/// about 5 % below its wheels).
#[test]
fn subaru_wrx_replays_a_real_drive() {
    let data = workspace_root().join("tests/data/eldominio-subaru-wrx");
    let config = data.join("estimatord.toml");
    let input = data.join("allgears.log");
    let stdout = check(
        &config,
        Some(&input),
        &[],
        "estimatord check of the Subaru config",
    );
    assert_eq!(stdout.lines().last(), Some("ok"), "{stdout}");
    let output = replay_real_drive(&config, &input, "subaru", "the WRX drive");

    let car = Database::from_path(&dbc_of(&config)).unwrap();
    let wheels = car.message_by_name("Wheel_Speeds").unwrap();
    let pedal = car.message_by_name("Brake_Pedal").unwrap();
    let pedal_value = pedal.signal("Brake_Pedal").unwrap();
    let in_log = parse_log("WRX log", &std::fs::read_to_string(&input).unwrap()).unwrap();
    let codec = Codec::builtin().unwrap();
    let out_log = parse_log("output log", &std::fs::read_to_string(&output).unwrap()).unwrap();
    let (mut median, mut next) = (None, in_log.iter().peekable());
    let (mut estimates, mut errors, mut covered) = (0usize, Vec::new(), 0usize);
    // From the first frame with the pedal pressed: every estimate, and the valid ones.
    let (mut braked, mut braking, mut braking_valid, mut braking_worst) =
        (false, 0u32, 0u32, 0.0f64);
    for rec in out_log
        .iter()
        .filter(|r| codec.value(&r.frame, "VehicleSpeed").is_some())
    {
        while let Some(i) = next.next_if(|i| i.time_us <= rec.time_us) {
            if i.frame.id() == wheels.id() {
                let mut w = ["FL", "FR", "RL", "RR"].map(|c| {
                    let s = wheels.signal(c).unwrap();
                    s.raw_to_physical(s.decode_raw(i.frame.data()).unwrap()) / 3.6
                });
                w.sort_by(f64::total_cmp);
                median = Some(0.5 * (w[1] + w[2]));
            } else if i.frame.id() == pedal.id() {
                braked |= pedal_value.decode_raw(i.frame.data()).unwrap() > 0;
            }
        }
        estimates += 1;
        let error = codec.require(rec, "VehicleSpeed").unwrap() - median.unwrap();
        let valid = codec.flag(rec, "VehicleSpeedValid").unwrap();
        if braked {
            braking += 1;
            braking_valid += u32::from(valid);
            braking_worst = braking_worst.max(error.abs());
        }
        if !valid {
            continue;
        }
        let sigma = codec.require(rec, "VehicleSpeedStdDev").unwrap();
        covered += usize::from(error.abs() <= 3.0 * sigma);
        errors.push(error);
    }
    let share = errors.len() as f64 / estimates as f64;
    let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let worst = errors.iter().fold(0.0f64, |m, e| e.abs().max(m));
    let coverage = covered as f64 / errors.len() as f64;
    eprintln!(
        "Subaru WRX drive: {estimates} estimates, valid {:.1} %; VehicleSpeed vs the wheels' \
         median while valid: RMSE {rmse:.3} m/s, max |error| {worst:.3} m/s, 3σ coverage {:.1} %; \
         from the brake pedal on, {braking} estimates, valid {:.1} %, at most {braking_worst:.3} \
         m/s off valid or not",
        100.0 * share,
        100.0 * coverage,
        100.0 * f64::from(braking_valid) / f64::from(braking.max(1))
    );
    // Measured: valid 85.9 %, RMSE 0.064, max 0.225, coverage 100 %. Invalid mostly in the
    // braking (valid 2.3 % of it, up to 0.99 m/s off while invalid: light braking leaves the
    // wheels lower bounds only, and the accelerometer reads 0.83 ± 0.12 per m/s² on this
    // drive, as `check` says).
    assert!(share >= 0.80, "valid share {share}");
    assert!(rmse <= 0.10, "RMSE {rmse}");
    assert!(worst < 0.5, "max |error| while valid {worst}");
    assert!(coverage >= 0.99, "3σ coverage {coverage}");
}
