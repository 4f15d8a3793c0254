//! The fusion through the gaps of a logger that drops bursts of frames (issue 13): a wheel
//! measurement queued before a gap must not come out after it as a fresh one. Carried over the
//! gap by the held acceleration's integral, it only restated the prediction, with a fresh
//! measurement's small variance: a speed 0.6 m/s off, flagged valid. It now carries that
//! integral's uncertainty.

use observer::estimators::{Brake, FusionSettings, SpeedFusion};

const R: f64 = 0.25;
const DT: f64 = 0.011;

fn cruise(f: &mut SpeedFusion, v: &mut f64, accel: f64, steps: usize) {
    for _ in 0..steps {
        *v += accel * DT;
        f.predict(DT, Some(accel));
        for i in 0..4 {
            f.update_wheel(i, *v / R, Brake::Released);
        }
    }
}

#[test]
fn a_measurement_from_before_a_gap_does_not_make_the_speed_after_it_look_certain() {
    for gap_s in [0.1, 0.3, 0.5, 0.7, 0.95] {
        let mut f = SpeedFusion::new(FusionSettings {
            wheel_radius_m: R,
            ..FusionSettings::default()
        });
        let mut v = 15.0;
        cruise(&mut f, &mut v, -0.7, 500);
        assert!(f.estimate().valid);
        // The logger drops everything for the gap, while the car brakes harder.
        f.predict(gap_s, None);
        v += -1.2 * gap_s;
        for i in 0..4 {
            f.update_wheel(i, v / R, Brake::Released);
            let e = f.estimate();
            let error = (e.speed_mps - v).abs();
            assert!(
                !e.valid || error <= 0.5,
                "gap {gap_s} s, wheel {i}: {error:.2} m/s off while valid ({e:?})"
            );
            assert!(
                error <= 3.0 * e.speed_std_mps + 0.05,
                "gap {gap_s} s, wheel {i}: σ {:.3} does not cover {error:.2}",
                e.speed_std_mps
            );
        }
        // Fresh data re-anchors it.
        cruise(&mut f, &mut v, -1.2, 100);
        let e = f.estimate();
        assert!(e.valid, "gap {gap_s} s: {e:?}");
        assert!((e.speed_mps - v).abs() < 0.1, "gap {gap_s} s: {e:?} vs {v}");
    }
}
