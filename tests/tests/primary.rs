//! Pins the accuracy of the daemon's primary `VehicleSpeed` (the Kalman fusion) on the
//! paper's two stops, through the real processes, over several noise seeds.
//!
//! The goals (issue 6) are RMSE ≤ 0.05 m/s on a high-friction stop and ≤ 0.15 m/s on a
//! low-friction one, with the road unknown to the daemon and the sensor biases of the
//! simulator's defaults. Measured (`report sweep --seeds 5`): 0.013 m/s mean (0.020 worst
//! seed) on dry asphalt, 0.036 (0.045) on wet cobblestone. The bounds here are the goals
//! themselves, which leaves a margin of 2.5× and 3× over the worst seed seen.
//!
//! `late-join` (no wheel ever rolls free) misses the absolute goal; it is pinned to what the
//! held-slip fix gives, 1.23 m/s (worst seed 1.235), with a bound of 2 m/s that a start-error
//! carried through the stop (3.64 m/s without the fix) cannot meet.

use e2e_tests::checks;
use e2e_tests::logs::read_log;
use e2e_tests::pipe;
use e2e_tests::{Codec, Truth, parse_log};

fn rmse(scenario: &str, seed: u64) -> f64 {
    let seed_arg = seed.to_string();
    let run = pipe::sim_to_daemon_with(
        scenario,
        &["--seed", &seed_arg],
        &pipe::eval_config(),
        &format!("primary-{scenario}-{seed}"),
    )
    .unwrap_or_else(|e| panic!("{scenario} seed {seed}: {e}"));
    let codec = Codec::builtin().expect("vehicle.dbc loads");
    let input = read_log(&run.input_log).unwrap();
    let output = parse_log("output log", &run.output).unwrap();
    let truth = Truth::read(&run.truth).unwrap();
    let acc = checks::accuracy(&codec, &input, &output, &truth)
        .unwrap_or_else(|e| panic!("{scenario} seed {seed}: {e}"));
    eprintln!(
        "{scenario} seed {seed}: VehicleSpeed RMSE {:.4} m/s, max {:.4} m/s over {:.2} s",
        acc.rmse_mps, acc.max_abs_mps, acc.braking_s
    );
    acc.rmse_mps
}

#[test]
fn dry_asphalt_within_five_centimetres_per_second() {
    for seed in 1..=3 {
        let e = rmse("dry-asphalt", seed);
        assert!(e <= 0.05, "dry-asphalt seed {seed}: RMSE {e:.4} m/s > 0.05");
    }
}

#[test]
fn wet_cobblestone_within_fifteen_centimetres_per_second() {
    for seed in 1..=3 {
        let e = rmse("wet-cobblestone", seed);
        assert!(
            e <= 0.15,
            "wet-cobblestone seed {seed}: RMSE {e:.4} m/s > 0.15"
        );
    }
}

#[test]
fn late_join_is_recovered_by_the_held_slip_fix() {
    for seed in 1..=2 {
        let e = rmse("late-join", seed);
        assert!(e <= 2.0, "late-join seed {seed}: RMSE {e:.4} m/s > 2.0");
    }
}
