//! Every built-in scenario through the real processes: `sim-bus run --bus log:-` piped into
//! `estimatord replay --input - --output -`, and the daemon's output frames checked against
//! the truth CSV (bounds in `e2e_tests::bounds`), for completeness and for continuous
//! counters. Plus the dropout's validity flags, determinism across process runs, and
//! malformed input lines.

use std::path::Path;

use e2e_tests::checks::{self, WHEELS};
use e2e_tests::logs::read_log;
use e2e_tests::pipe::{self, PipeRun};
use e2e_tests::{Codec, Truth, bounds, parse_log};

fn codec() -> Codec {
    Codec::builtin().expect("vehicle.dbc loads")
}

fn piped(scenario: &str, tag: &str) -> PipeRun {
    pipe::sim_to_daemon(scenario, &pipe::eval_config(), tag)
        .unwrap_or_else(|e| panic!("{scenario}: {e}"))
}

/// The whole check of one scenario: nothing lost, counters continuous, accuracy in bounds.
fn check_scenario(scenario: &str) {
    let run = piped(scenario, &format!("pipeline-{scenario}"));
    let codec = codec();
    let input = read_log(&run.input_log).unwrap();
    let output = parse_log("output log", &run.output).unwrap();
    let truth = Truth::read(&run.truth).unwrap();
    let fail = |what: &str, e: e2e_tests::E2eError| -> ! {
        panic!(
            "{scenario}: {what}: {e}\n(artefacts in {})",
            run.dir.display()
        )
    };

    let coverage = checks::coverage(&codec, &input, &output, true)
        .unwrap_or_else(|e| fail("one output set per input wheel frame", e));
    let counted = checks::counters(&codec, &output)
        .unwrap_or_else(|e| fail("output checksums and alive counters", e));
    assert_eq!(
        counted,
        output.len(),
        "{scenario}: every output is protected"
    );
    let acc = checks::accuracy(&codec, &input, &output, &truth)
        .unwrap_or_else(|e| fail("VehicleSpeed against the truth", e));
    eprintln!(
        "{scenario}: {} cycles, {} wheel frames -> {} estimates ({} timeout sets); VehicleSpeed over {:.2} s: RMSE {:.3} m/s (bound {:.3}), max {:.3} m/s at {:.2} s (bound {:.3}); before braking max {:.3} m/s over {} cycles (bound {:.3}); initial gap {:.3} m/s",
        coverage.cycles,
        coverage.wheel_frames,
        coverage.speed_frames,
        coverage.extra_sets,
        acc.braking_s,
        acc.rmse_mps,
        acc.initial_gap_mps + bounds::rmse_mps(acc.braking_s),
        acc.max_abs_mps,
        acc.max_at_s,
        acc.initial_gap_mps + bounds::max_error_mps(acc.braking_s),
        acc.cruise_max_mps,
        acc.cruise_samples,
        bounds::floor_mps(),
        acc.initial_gap_mps,
    );
    acc.check_bounds()
        .unwrap_or_else(|e| fail("accuracy bounds", e));
}

macro_rules! scenarios {
    ($($test:ident => $name:literal,)*) => {
        $(
            #[test]
            fn $test() {
                check_scenario($name);
            }
        )*
        const TESTED: &[&str] = &[$($name),*];
    };
}

scenarios! {
    dry_asphalt => "dry-asphalt",
    wet_cobblestone => "wet-cobblestone",
    wet_asphalt => "wet-asphalt",
    dry_cobblestone => "dry-cobblestone",
    dry_concrete => "dry-concrete",
    snow => "snow",
    ice => "ice",
    road_change => "road-change",
    split_mu => "split-mu",
    dropout => "dropout",
    four_wheel => "four-wheel",
    gain_error => "gain-error",
    late_join => "late-join",
    bus_faults => "bus-faults",
    ramp => "ramp",
}

/// A new built-in scenario must get its test above.
#[test]
fn every_builtin_scenario_is_tested() {
    let mut builtin = pipe::builtin_scenarios().unwrap();
    let mut tested: Vec<String> = TESTED.iter().map(|s| (*s).to_owned()).collect();
    builtin.sort();
    tested.sort();
    assert_eq!(tested, builtin, "tests vs `sim-bus list`");
}

/// The dropout scenario's fault window, from its own TOML (`sim-bus show dropout`):
/// (wheel, start µs, duration µs) relative to the first cycle's epoch.
fn dropout_fault() -> (String, u64, u64) {
    let out = pipe::command("sim-bus")
        .unwrap()
        .args(["show", "dropout"])
        .output()
        .unwrap();
    assert!(out.status.success(), "sim-bus show dropout");
    let doc: toml::Table = toml::from_str(&String::from_utf8_lossy(&out.stdout)).unwrap();
    let faults = doc["fault"].as_array().expect("[[fault]]");
    let [fault] = faults.as_slice() else {
        panic!(
            "the dropout scenario should have one fault, has {}",
            faults.len()
        )
    };
    assert_eq!(fault["kind"].as_str(), Some("dropout"));
    let secs = |key: &str| -> u64 {
        let v = fault[key]
            .as_float()
            .or_else(|| fault[key].as_integer().map(|i| i as f64))
            .unwrap();
        (v * 1e6).round() as u64
    };
    let wheel = fault["wheel"].as_str().expect("a wheel dropout").to_owned();
    (wheel, secs("start_s"), secs("duration_s"))
}

#[test]
fn dropout_marks_the_dropped_wheels_invalid_and_back() {
    let (wheel, start_us, duration_us) = dropout_fault();
    let run = piped("dropout", "dropout-flags");
    let codec = codec();
    let input = read_log(&run.input_log).unwrap();
    let output = parse_log("output log", &run.output).unwrap();
    let truth = Truth::read(&run.truth).unwrap();
    // The DBC puts two wheels in each speed message: the fault silences the whole message.
    let dropped_id = codec.message_id_of(&format!("WheelSpeed_{wheel}")).unwrap();
    let dropped: Vec<&str> = WHEELS
        .iter()
        .copied()
        .filter(|w| codec.message_id_of(&format!("WheelSpeed_{w}")).ok() == Some(dropped_id))
        .collect();
    assert_eq!(dropped.len(), 2, "{dropped:?}");
    // Cycle times relative to the epoch (the first cycle is one period after it).
    let period = truth.rows[1].time_us - truth.rows[0].time_us;
    let epoch = truth.rows[0].time_us - period;
    let rel = |t: u64| t - epoch;
    let last_before = truth
        .rows
        .iter()
        .map(|r| r.time_us)
        .filter(|&t| rel(t) < start_us)
        .max()
        .unwrap();
    let first_after = truth
        .rows
        .iter()
        .map(|r| r.time_us)
        .find(|&t| rel(t) >= start_us + duration_us)
        .unwrap();
    let seen = checks::dropout_flags(
        &codec,
        &input,
        &output,
        &dropped,
        (last_before, first_after),
    )
    .unwrap_or_else(|e| panic!("dropout flags: {e} (artefacts in {})", run.dir.display()));
    eprintln!(
        "dropout: {dropped:?} silent from {:.2} s to {:.2} s; invalid in {} status frames, valid again after",
        rel(seen.last_before_us) as f64 * 1e-6,
        rel(seen.first_after_us) as f64 * 1e-6,
        seen.invalid_statuses
    );
}

#[test]
fn replay_output_is_identical_across_process_runs() {
    let a = piped("bus-faults", "determinism-a");
    let b = piped("bus-faults", "determinism-b");
    assert!(a.output.lines().count() > 1000, "too little output");
    assert_eq!(
        std::fs::read(&a.input_log).unwrap(),
        std::fs::read(&b.input_log).unwrap(),
        "sim-bus input differs"
    );
    if a.output != b.output {
        let line = a
            .output
            .lines()
            .zip(b.output.lines())
            .position(|(x, y)| x != y)
            .map_or(0, |i| i + 1);
        panic!("estimatord replay output differs between two runs, first at line {line}");
    }
}

#[test]
fn a_malformed_line_is_named_or_skipped_and_counted() {
    let dir = pipe::scratch_dir("malformed").unwrap();
    let clean = dir.join("clean.log");
    let out = pipe::command("sim-bus")
        .unwrap()
        .args(["run", "--scenario", "dry-asphalt", "--bus"])
        .arg(format!("log:{}", clean.display()))
        .output()
        .unwrap();
    assert!(out.status.success(), "sim-bus: {out:?}");
    let text = std::fs::read_to_string(&clean).unwrap();
    let bad_line = 100;
    let mut lines: Vec<&str> = text.lines().collect();
    lines.insert(
        bad_line - 1,
        "(1700000000.5) vcan0 1A0#zz this is not candump",
    );
    let broken = dir.join("broken.log");
    std::fs::write(&broken, lines.join("\n") + "\n").unwrap();
    let config = pipe::eval_config();

    let strict = pipe::replay(&config, &broken, &[]).unwrap();
    let stderr = String::from_utf8_lossy(&strict.stderr);
    assert!(
        !strict.status.success(),
        "a malformed line must fail the replay"
    );
    assert!(
        stderr.contains(&format!("line {bad_line}")),
        "the error must name line {bad_line}: {stderr}"
    );
    assert_eq!(
        stderr.lines().filter(|l| l.contains("line ")).count(),
        1,
        "one clear message: {stderr}"
    );

    let skipped = pipe::replay(&config, &broken, &["--skip-malformed"]).unwrap();
    let stderr = String::from_utf8_lossy(&skipped.stderr);
    assert!(skipped.status.success(), "--skip-malformed: {stderr}");
    assert!(
        stderr.contains("malformed_lines=1"),
        "the summary must count the skipped line: {}",
        pipe::tail(&stderr, 3)
    );
    let reference = pipe::replay(&config, &clean, &[]).unwrap();
    assert!(reference.status.success());
    assert!(
        skipped.stdout == reference.stdout,
        "skipping the line must leave the output as without it"
    );
}

/// The helpers themselves: a scored run must fail the bounds when the estimate is off by the
/// slip (v̂ = R·ω, no estimator at all), so the accuracy check cannot pass vacuously.
#[test]
fn a_slip_blind_estimate_fails_the_bounds() {
    let run = piped("dry-asphalt", "slip-blind");
    let codec = codec();
    let input = read_log(&run.input_log).unwrap();
    let truth = Truth::read(&run.truth).unwrap();
    let omega = truth.column("wheel_speed_FL_radps").unwrap();
    let speed_msg = codec
        .database()
        .message(codec.message_id_of("VehicleSpeed").unwrap())
        .unwrap();
    // Rewrite the daemon's VehicleSpeed frames with R·ω_true.
    let mut output = parse_log("output log", &run.output).unwrap();
    for rec in &mut output {
        if rec.frame.id() != speed_msg.id() {
            continue;
        }
        let row = truth
            .rows
            .iter()
            .find(|r| r.time_us == rec.time_us)
            .unwrap();
        let mut data = [0u8; 8];
        data.copy_from_slice(rec.frame.data());
        speed_msg
            .signal("VehicleSpeed")
            .unwrap()
            .encode(bounds::WHEEL_RADIUS_M * row.values[omega], &mut data)
            .unwrap();
        rec.frame =
            canbus::Frame::new_data(canbus::CanId::new(rec.frame.id(), false).unwrap(), &data)
                .unwrap();
    }
    let acc = checks::accuracy(&codec, &input, &output, &truth).unwrap();
    let err = acc.check_bounds().expect_err("R·ω must fail");
    assert!(err.to_string().contains("bound"), "{err}");
    let _ = Path::new(&run.dir);
}
