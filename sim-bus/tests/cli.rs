//! The `sim-bus` binary as a user runs it: list, run to a log, truth CSV, errors.

use std::path::PathBuf;
use std::process::{Command, Output};

fn sim_bus(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sim-bus"))
        .args(args)
        .output()
        .expect("run sim-bus")
}

fn ok(args: &[&str]) -> Output {
    let out = sim_bus(args);
    assert!(
        out.status.success(),
        "sim-bus {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sim-bus-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn list_shows_every_builtin_with_its_description() {
    let out = ok(&["list"]);
    let text = String::from_utf8(out.stdout).unwrap();
    for (name, _) in sim_bus::BUILTIN {
        assert!(
            text.lines()
                .any(|l| l.split_whitespace().next() == Some(name)),
            "{name} missing from:\n{text}"
        );
    }
    assert_eq!(text.lines().count(), sim_bus::BUILTIN.len());
}

#[test]
fn show_prints_the_builtin_toml() {
    let out = ok(&["show", "wet-cobblestone"]);
    let text = String::from_utf8(out.stdout).unwrap();
    let parsed = sim_bus::Scenario::from_toml_str(&text, "shown").unwrap();
    assert_eq!(parsed.name, "wet-cobblestone");
}

#[test]
fn log_output_is_byte_identical_for_the_same_scenario_and_seed() {
    let a = ok(&["run", "--scenario", "dropout", "--bus", "log:-"]).stdout;
    let b = ok(&["run", "--scenario", "dropout", "--bus", "log:-"]).stdout;
    assert!(!a.is_empty());
    assert_eq!(a, b);
    let text = String::from_utf8(a.clone()).unwrap();
    assert!(
        text.starts_with("(1700000000.010000) vcan0 1A0#"),
        "{}",
        &text[..80]
    );
    let c = ok(&[
        "run",
        "--scenario",
        "dropout",
        "--bus",
        "log:-",
        "--seed",
        "99",
    ])
    .stdout;
    assert_ne!(a, c, "--seed changes the noise");
    assert_eq!(
        a.iter().filter(|b| **b == b'\n').count(),
        c.iter().filter(|b| **b == b'\n').count(),
        "but not the frame count"
    );

    // log:PATH writes the same bytes as log:-.
    let path = temp("dropout.log");
    let spec = format!("log:{}", path.display());
    ok(&["run", "--scenario", "dropout", "--bus", &spec]);
    assert_eq!(std::fs::read(&path).unwrap(), a);
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn truth_csv_shares_the_frames_time_base_and_matches_the_decoded_frames() {
    let truth_path = temp("truth.csv");
    let truth_arg = truth_path.display().to_string();
    let out = ok(&[
        "run",
        "--scenario",
        "dry-asphalt",
        "--bus",
        "log:-",
        "--truth",
        &truth_arg,
    ]);
    let log = String::from_utf8(out.stdout).unwrap();
    let truth = std::fs::read_to_string(&truth_path).unwrap();
    std::fs::remove_file(&truth_path).unwrap();
    let mut rows = truth.lines();
    assert_eq!(
        rows.next().unwrap(),
        "time_s,vehicle_speed_mps,wheel_speed_FL_radps,slip_FL,brake_torque_FL_nm,\
         brake_pressure_FL_bar,mu_FL"
    );
    let rows: Vec<Vec<&str>> = rows.map(|r| r.split(',').collect()).collect();

    let db = dbc::Database::builtin().unwrap();
    let speed = db.message(0x1A0).unwrap().signal("WheelSpeed_FL").unwrap();
    // The car cruises unbraked until brake onset; the residuals differ between the phases.
    let scenario = sim_bus::Scenario::builtin("dry-asphalt").unwrap().unwrap();
    let onset_us = 1_700_000_000_000_000 + (scenario.controller.brake_start_s * 1e6).round() as u64;
    let (mut residuals, mut cruise_residuals) = (Vec::new(), Vec::new());
    let mut log_times = Vec::new();
    for line in log.lines() {
        let record = canbus::parse_line(line.as_bytes()).unwrap();
        assert_eq!(record.interface, "vcan0");
        let us = record.timestamp.as_micros();
        let time = format!("{}.{:06}", us / 1_000_000, us % 1_000_000);
        if log_times.last() != Some(&time) {
            log_times.push(time.clone());
        }
        if record.frame.id() == 0x1A0 {
            let row = rows
                .iter()
                .find(|r| r[0] == time)
                .expect("a truth row per frame time");
            let measured = speed.decode(record.frame.data()).unwrap();
            let residual = measured - row[2].parse::<f64>().unwrap();
            if us > onset_us {
                residuals.push(residual);
            } else {
                cruise_residuals.push(residual);
            }
        }
    }
    let truth_times: Vec<&str> = rows.iter().map(|r| r[0]).collect();
    assert_eq!(
        log_times, truth_times,
        "one truth row per frame cycle, same timestamps"
    );
    let rms = |xs: &[f64]| (xs.iter().map(|r| r * r).sum::<f64>() / xs.len() as f64).sqrt();
    // Braking: 0.1 rad/s noise plus the window mean trailing the decelerating wheel by
    // ~0.2 rad/s.
    assert!(residuals.len() > 300, "{} braked cycles", residuals.len());
    let braked = rms(&residuals);
    assert!(
        braked < 0.4,
        "wheel speed frames vs truth: RMS {braked} rad/s"
    );
    // Cruising: the wheel speed is constant, so only the noise (and the 0.01 rad/s step).
    assert_eq!(
        cruise_residuals.len() as f64,
        (scenario.controller.brake_start_s * 100.0).round()
    );
    let cruise = rms(&cruise_residuals);
    assert!(
        cruise < 0.12,
        "cruise wheel speed frames vs truth: RMS {cruise} rad/s"
    );
    let last_speed: f64 = rows.last().unwrap()[1].parse().unwrap();
    assert!(last_speed < 1.0, "ends below stop_speed_mps");
}

#[test]
fn a_bad_scenario_file_is_one_clear_error_naming_key_and_file() {
    let path = temp("bad.toml");
    std::fs::write(
        &path,
        "name = \"bad\"\ninitial_speed_mps = 20.0\nseed = 1\nstop_speed_mps = 1.0\n\
         [controller]\ntarget_slip = 1.5\n[[wheel]]\nname = \"FL\"\nroad = \"dry-asphalt\"\n",
    )
    .unwrap();
    let file = path.display().to_string();
    let out = sim_bus(&["run", "--scenario", &file, "--bus", "log:-"]);
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(!out.status.success());
    assert!(out.stdout.is_empty(), "nothing is sent for a bad scenario");
    assert!(err.contains(&file) && err.contains("target_slip"), "{err}");
    assert!(err.contains("line 6"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(
        err.matches("target_slip must be").count(),
        1,
        "said once: {err}"
    );
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn unknown_scenario_and_bad_bus_are_errors_not_panics() {
    let out = sim_bus(&["run", "--scenario", "moon-dust", "--bus", "log:-"]);
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(!out.status.success() && err.contains("moon-dust") && err.contains("dry-asphalt"));
    let out = sim_bus(&["run", "--scenario", "ice", "--bus", "udp:x"]);
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(!out.status.success() && err.contains("udp"), "{err}");
    // This machine's kernel has no CAN; elsewhere the interface does not exist. Either way a
    // typed error, not a panic.
    let out = sim_bus(&["run", "--scenario", "ice", "--bus", "can:nosuchcan0"]);
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(!out.status.success() && !err.contains("panicked"), "{err}");
    assert!(
        err.contains("nosuchcan0") || err.contains("SocketCAN"),
        "{err}"
    );
}

#[test]
fn vehicle_config_sends_the_cars_messages_and_errors_name_the_file() {
    let config = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/vw-golf-mk7-mqb/estimatord.toml"
    );
    let args = [
        "run",
        "--scenario",
        "four-wheel",
        "--vehicle-config",
        config,
        "--bus",
        "log:-",
    ];
    let a = ok(&args).stdout;
    assert_eq!(a, ok(&args).stdout, "deterministic");
    let text = String::from_utf8(a).unwrap();
    let ids: std::collections::BTreeSet<&str> = text
        .lines()
        .filter_map(|l| l.split_whitespace().nth(2)?.split('#').next())
        .collect();
    // ESP_19, ESP_02, ESP_05: the car's messages only, none of vehicle.dbc's.
    assert_eq!(ids.into_iter().collect::<Vec<_>>(), ["0B2", "101", "106"]);

    let bad = temp("bad-vehicle.toml");
    std::fs::write(&bad, "[[wheel]]\nname = \"FL\"\nspeed_unit = \"mph\"\n").unwrap();
    let bad = bad.to_str().unwrap();
    for (args, needle) in [
        (
            vec![
                "run",
                "--scenario",
                "four-wheel",
                "--vehicle-config",
                bad,
                "--bus",
                "log:-",
            ],
            "wheel[FL].speed_unit",
        ),
        // The example maps four wheels; dry-asphalt has FL only.
        (
            vec![
                "run",
                "--scenario",
                "dry-asphalt",
                "--vehicle-config",
                config,
                "--bus",
                "log:-",
            ],
            "wheel FR",
        ),
    ] {
        let out = sim_bus(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains(needle) && stderr.lines().count() == 1,
            "{stderr}"
        );
        assert!(out.stdout.is_empty());
    }
}
