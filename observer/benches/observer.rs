//! One estimator step per wheel: the fuzzy observer and the EKF (the daemon's per-frame cost).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use observer::design::{DesignOptions, design};
use observer::estimators::{AnyEstimator, Estimator, EstimatorKind, Measurement};
use observer::{Envelope, QuarterVehicle, Surface, TsModel, Tyre};

fn steps(c: &mut Criterion) {
    let tyre = Tyre::from(Surface::DryAsphalt);
    let model =
        TsModel::new(&tyre, QuarterVehicle::default(), Envelope::default()).expect("default model");
    let gains = design(&model, &tyre, &DesignOptions::default()).expect("default design");
    for kind in EstimatorKind::ALL {
        let mut estimator = AnyEstimator::from_gains(kind, &gains);
        let m = Measurement {
            wheel_speed_radps: 80.0,
            brake_torque_nm: 700.0,
            long_accel_mps2: Some(-9.0),
        };
        estimator.reset(&Measurement {
            wheel_speed_radps: 100.0,
            ..m
        });
        let mut omega = 100.0;
        c.bench_function(&format!("{kind}_step_10ms"), |b| {
            b.iter(|| {
                // Keep the state moving so the work is representative, never settling.
                omega = if omega < 20.0 { 100.0 } else { omega - 0.3 };
                estimator.step(
                    black_box(0.01),
                    black_box(&Measurement {
                        wheel_speed_radps: omega,
                        ..m
                    }),
                )
            })
        });
    }
}

fn fusion(c: &mut Criterion) {
    use observer::estimators::{Brake, FusionSettings, SpeedFusion};
    let mut f = SpeedFusion::new(FusionSettings::default());
    f.update_wheel(0, 100.0, Brake::Released);
    let mut omega = 100.0;
    // One sample of a four-wheel car: a prediction and four wheel updates.
    c.bench_function("fusion_cycle_4_wheels", |b| {
        b.iter(|| {
            omega = if omega < 20.0 { 100.0 } else { omega - 0.3 };
            f.predict(black_box(0.01), black_box(Some(-9.0)));
            for wheel in 0..4 {
                f.update_wheel(wheel, black_box(omega), Brake::Applied);
            }
            f.estimate()
        })
    });
    // Joined mid-stop: no wheel ever trusted, so every braked update also solves its wheel's
    // held-slip fit (the costliest path).
    let mut f = SpeedFusion::new(FusionSettings::default());
    f.update_wheel(0, 80.0, Brake::Applied);
    let mut omega = 80.0;
    c.bench_function("fusion_cycle_4_wheels_joined_mid_stop", |b| {
        b.iter(|| {
            omega = if omega < 20.0 { 80.0 } else { omega - 0.29 };
            f.predict(black_box(0.01), black_box(Some(-9.0)));
            for wheel in 0..4 {
                f.update_wheel(wheel, black_box(omega), Brake::Applied);
            }
            f.estimate()
        })
    });
    // Cruising: every wheel trusted, so each update is held back and fused 30 ms later.
    let mut f = SpeedFusion::new(FusionSettings::default());
    let mut t = 0u64;
    c.bench_function("fusion_cycle_4_wheels_cruise", |b| {
        b.iter(|| {
            t += 1;
            let omega = 100.0 + 0.01 * (t % 7) as f64;
            f.predict(black_box(0.01), black_box(Some(0.05)));
            for wheel in 0..4 {
                f.update_wheel(wheel, black_box(omega), Brake::Released);
            }
            f.estimate()
        })
    });
}

criterion_group!(benches, steps, fusion);
criterion_main!(benches);
