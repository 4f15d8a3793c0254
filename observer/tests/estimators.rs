//! The estimators on the paper's two scenarios, and their behaviour on arbitrary input.
#![cfg(all(feature = "design", feature = "sim"))]

use std::sync::OnceLock;

use observer::design::{DesignOptions, design};
use observer::estimators::{AnyEstimator, Estimator, EstimatorKind, Measurement, Mode};
use observer::paper::{ErrorStats, Setup, run_estimator, simulate};
use observer::{Envelope, Gains, QuarterVehicle, Surface, TsModel, Tyre};
use proptest::prelude::*;

fn gains(surface: Surface) -> Gains {
    let tyre = Tyre::from(surface);
    let model = TsModel::new(&tyre, QuarterVehicle::default(), Envelope::default()).unwrap();
    design(&model, &tyre, &DesignOptions::default()).unwrap()
}

fn dry_gains() -> &'static Gains {
    static GAINS: OnceLock<Gains> = OnceLock::new();
    GAINS.get_or_init(|| gains(Surface::DryAsphalt))
}

/// Error bounds from the sensor errors, not from the results:
/// - the 5 N·m torque bias integrates to a speed drift of 5/(R·M) = 0.073 m/s per second in
///   any torque-based estimator (the accelerometer observer drifts 0.05 m/s per second);
/// - below the envelope's 1.5 m/s every estimator follows R·ω, 20 % low at λ = 0.2: 0.3 m/s;
/// - white noise on top: 0.05 m/s.
///
/// Max |error| ≤ drift·T + 0.3 + 0.05; RMSE ≤ drift·T/√3 (a linear ramp) + 0.1.
fn bounds(duration_s: f64) -> (f64, f64) {
    let drift = 5.0 / (0.25 * 275.0) * duration_s;
    (drift / 3f64.sqrt() + 0.1, drift + 0.35)
}

#[test]
fn every_estimator_tracks_both_paper_scenarios() {
    for surface in [Surface::DryAsphalt, Surface::WetCobblestone] {
        let gains = gains(surface);
        let samples = simulate(&Setup::paper(Tyre::from(surface), 1));
        let duration = samples.last().unwrap().time_s;
        let (rmse_bound, max_bound) = bounds(duration);
        for kind in EstimatorKind::ALL {
            let mut estimator = AnyEstimator::from_gains(kind, &gains);
            let estimates = run_estimator(&mut estimator, &samples);
            let stats = ErrorStats::of(
                estimates.iter().map(|e| e.speed_mps),
                samples.iter().map(|s| s.speed_mps),
            );
            assert!(
                stats.rmse < rmse_bound && stats.max_abs < max_bound,
                "{surface} {kind}: {stats:?} vs bounds {rmse_bound:.3}/{max_bound:.3}"
            );
        }
    }
}

#[test]
fn fuzzy_wheel_speed_error_settles_within_half_a_second() {
    let samples = simulate(&Setup::paper(Tyre::from(Surface::DryAsphalt), 2));
    let mut observer = AnyEstimator::from_gains(EstimatorKind::Fuzzy, dry_gains());
    // Start 5 rad/s off (50 σ, as after a bad first sample), then feed the run.
    let mut first = samples[0].measurement;
    first.wheel_speed_radps += 5.0;
    observer.reset(&first);
    let noise_std = 0.1;
    let mut last_t = 0.0;
    let mut errors = Vec::new();
    for s in &samples[1..] {
        let e = observer.step(s.time_s - last_t, &s.measurement);
        last_t = s.time_s;
        if s.time_s >= 0.5 && e.mode == Mode::Tracking {
            errors.push(e.wheel_speed_radps - s.wheel_speed_radps);
        }
    }
    assert!(errors.len() > 200, "only {} samples checked", errors.len());
    // From 0.5 s on, the RMS error against the true ω is below 2σ. (Single 0.1 s windows can
    // exceed it: the 10 ms window-mean samples lag the ≈ 30 rad/s² deceleration and the
    // 20–40 Hz ABS ripple by 5 ms, ≈ 0.15 rad/s, which no 100 Hz estimator can see.)
    let overall = (errors.iter().map(|x| x * x).sum::<f64>() / errors.len() as f64).sqrt();
    assert!(overall < 2.0 * noise_std, "ω RMS error {overall}");
}

fn any_estimator() -> impl Strategy<Value = EstimatorKind> {
    prop::sample::select(EstimatorKind::ALL.to_vec())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// No NaN or ∞ out of any estimator for any finite input sequence, including standstill,
    /// a locked wheel, rolling backwards, negative torque and odd time steps.
    #[test]
    fn estimators_never_produce_non_finite_output(
        kind in any_estimator(),
        steps in prop::collection::vec(
            (
                prop_oneof![Just(0.0), Just(1e-9), 0.0f64..0.1, Just(5.0)],
                prop_oneof![Just(0.0), -50.0f64..0.0, 0.0f64..300.0, Just(1e-12)],
                prop_oneof![Just(0.0), -2000.0f64..0.0, 0.0f64..5000.0],
                prop::option::of(-50.0f64..50.0),
            ),
            1..60,
        ),
    ) {
        let mut estimator = AnyEstimator::from_gains(kind, dry_gains());
        for (dt, omega, torque, accel) in steps {
            let m = Measurement { wheel_speed_radps: omega, brake_torque_nm: torque, long_accel_mps2: accel };
            let e = estimator.step(dt, &m);
            prop_assert!(e.speed_mps.is_finite(), "{kind}: v̂ = {}", e.speed_mps);
            prop_assert!(e.wheel_speed_radps.is_finite());
            prop_assert!(e.slip.is_finite() && (-1.0..=1.0).contains(&e.slip));
        }
    }

    /// `reset_and_estimate` (the fuzzy observer's skips its blend) is `reset` then `step` by
    /// 0 s, to the bit, from any state: state and estimate alike, then on the next step.
    #[test]
    fn reset_and_estimate_is_reset_then_a_zero_step(
        kind in any_estimator(),
        history in prop::collection::vec((0.0f64..0.02, 0.0f64..300.0, 0.0f64..5000.0), 0..20),
        omega in prop_oneof![
            Just(0.0), Just(-0.0), Just(1e-300), -50.0f64..0.0, 0.0f64..300.0, Just(1e300),
            Just(f64::NAN), Just(f64::INFINITY)
        ],
        torque in prop_oneof![Just(0.0), -2000.0f64..5000.0, Just(f64::NAN)],
        next in (0.0f64..0.02, 0.0f64..300.0, 0.0f64..5000.0),
    ) {
        let mut a = AnyEstimator::from_gains(kind, dry_gains());
        for (dt, omega, torque) in history {
            a.step(dt, &Measurement { wheel_speed_radps: omega, brake_torque_nm: torque, long_accel_mps2: None });
        }
        let mut b = a.clone();
        let m = Measurement { wheel_speed_radps: omega, brake_torque_nm: torque, long_accel_mps2: None };
        let bits = |e: observer::estimators::Estimate| {
            (e.speed_mps.to_bits(), e.wheel_speed_radps.to_bits(), e.slip.to_bits(), e.mode)
        };
        let fast = a.reset_and_estimate(&m);
        b.reset(&m);
        let full = b.step(0.0, &m);
        prop_assert_eq!(bits(fast), bits(full));
        let (dt, omega, torque) = next;
        let m = Measurement { wheel_speed_radps: omega, brake_torque_nm: torque, long_accel_mps2: None };
        prop_assert_eq!(bits(a.step(dt, &m)), bits(b.step(dt, &m)));
    }

    /// Non-finite samples are refused, not propagated.
    #[test]
    fn non_finite_measurements_are_ignored(kind in any_estimator(), bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]) {
        let mut estimator = AnyEstimator::from_gains(kind, dry_gains());
        let good = Measurement { wheel_speed_radps: 100.0, brake_torque_nm: 500.0, long_accel_mps2: Some(-5.0) };
        estimator.step(0.01, &good);
        for m in [
            Measurement { wheel_speed_radps: bad, ..good },
            Measurement { brake_torque_nm: bad, ..good },
            Measurement { long_accel_mps2: Some(bad), ..good },
        ] {
            let e = estimator.step(0.01, &m);
            prop_assert!(e.speed_mps.is_finite() && e.wheel_speed_radps.is_finite() && e.slip.is_finite());
        }
    }
}

#[test]
fn low_speed_mode_follows_the_wheel_and_recovers() {
    for kind in EstimatorKind::ALL {
        let mut e = AnyEstimator::from_gains(kind, dry_gains());
        let stopped = Measurement {
            wheel_speed_radps: 0.0,
            brake_torque_nm: 100.0,
            long_accel_mps2: Some(0.0),
        };
        let est = e.step(0.01, &stopped);
        assert_eq!(est.mode, Mode::LowSpeed, "{kind}");
        assert_eq!(est.speed_mps, 0.0, "{kind}");
        // Driving off: above 1.5 + 0.5 m/s the model is re-entered from v̂ = R·ω.
        let moving = Measurement {
            wheel_speed_radps: 12.0,
            brake_torque_nm: 0.0,
            long_accel_mps2: Some(0.0),
        };
        e.step(0.01, &moving);
        let est = e.step(0.01, &moving);
        assert_eq!(est.mode, Mode::Tracking, "{kind}");
        assert!(
            (est.speed_mps - 3.0).abs() < 0.1,
            "{kind}: {}",
            est.speed_mps
        );
    }
}
