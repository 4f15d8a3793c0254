//! Pins the accuracy of the daemon's primary `VehicleSpeed` (the Kalman fusion) on the
//! paper's two stops, through the real processes, over several noise seeds.
//!
//! The goals (issue 6) are RMSE ≤ 0.05 m/s on a high-friction stop and ≤ 0.15 m/s on a
//! low-friction one, with the road unknown to the daemon and the sensor biases of the
//! simulator's defaults. Measured (`report sweep --seeds 5`): 0.021 m/s mean (0.027 worst
//! seed) on dry asphalt, 0.023 (0.030) on wet cobblestone. The bounds here are the goals
//! themselves, which leaves a margin of 1.9× and 5× over the worst seed seen.
//!
//! `late-join` (no wheel ever rolls free) misses the absolute goal; it is pinned to never
//! flagging a wrong value valid and to an RMSE below the best comparison's.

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

/// `late-join`: the daemon starts 0.3 s into a stop, the wheel already at λ ≈ 0.2, so no wheel
/// ever rolls free and v is known only through the held-slip fit. The bounds pinned are the
/// ones it meets: never a wrong value flagged valid (max |error| while valid ≤ 0.5 m/s, 3σ
/// coverage ≥ 99 %) and an RMSE below the best comparison's (measured: 2.51 m/s against the
/// EKF's 2.92, valid 15 % of the stop, max |error| while valid 0.15 m/s).
#[test]
fn late_join_is_honest_and_better_than_the_comparisons() {
    let db = dbc::Database::builtin().expect("vehicle.dbc loads");
    for seed in 1..=2 {
        let seed_arg = seed.to_string();
        let run = pipe::sim_to_daemon_with(
            "late-join",
            &["--seed", &seed_arg],
            &pipe::eval_config(),
            &format!("primary-late-join-{seed}"),
        )
        .unwrap_or_else(|e| panic!("late-join seed {seed}: {e}"));
        let truth = std::fs::read_to_string(&run.truth).unwrap();
        let eval = report::evaluation::evaluate(&db, &truth, &run.output).unwrap();
        let p = &eval.primary;
        let rmse = |name: &str| {
            eval.stats
                .iter()
                .find(|(e, _, _)| *e == name)
                .map(|(_, s, _)| s.rmse)
        };
        let best = ["linear", "nonlinear", "ekf"]
            .iter()
            .filter_map(|n| rmse(n))
            .fold(f64::INFINITY, f64::min);
        let primary = p.rmse.expect("VehicleSpeed is sent");
        eprintln!(
            "late-join seed {seed}: RMSE {primary:.4} (best comparison {best:.4}), max |error| \
             while valid {:?}, valid {:.1} %, 3σ coverage {:?}",
            p.max_abs_valid,
            100.0 * p.valid_share(),
            p.coverage_3sigma()
        );
        assert!(p.max_abs_valid.is_none_or(|e| e <= 0.5), "seed {seed}");
        assert!(
            p.valid_rows == 0 || p.coverage_3sigma().is_some_and(|c| c >= 0.99),
            "seed {seed}"
        );
        assert!(primary <= best, "seed {seed}: {primary:.4} > {best:.4}");
    }
}
