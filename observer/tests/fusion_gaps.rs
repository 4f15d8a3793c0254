//! The fusion through the gaps of a logger that drops bursts of frames (issue 13): a wheel
//! measurement queued before a gap must not come out after it as a fresh one. Carried over the
//! gap by the held acceleration's integral, it only restated the prediction, with a fresh
//! measurement's small variance: a speed 0.6 m/s off, flagged valid. It now carries that
//! integral's uncertainty.

use observer::estimators::{Brake, FusionSettings, SpeedFusion};

const R: f64 = 0.25;
const DT: f64 = 0.011;

fn fusion() -> SpeedFusion {
    SpeedFusion::new(settings())
}

fn settings() -> FusionSettings {
    FusionSettings {
        wheel_radius_m: R,
        ..FusionSettings::default()
    }
}

/// `steps` cycles of four free wheels at `accel`, the accelerometer reading `reading(accel)`.
fn cruise_reading(
    f: &mut SpeedFusion,
    v: &mut f64,
    accel: f64,
    steps: usize,
    reading: impl Fn(f64) -> f64,
) {
    for _ in 0..steps {
        *v += accel * DT;
        f.predict(DT, Some(reading(accel)));
        for i in 0..4 {
            f.update_wheel(i, *v / R, Brake::Released);
        }
    }
}

fn cruise(f: &mut SpeedFusion, v: &mut f64, accel: f64, steps: usize) {
    cruise_reading(f, v, accel, steps, |a| a);
}

/// Never far off while valid, and σ covers the error (3σ, plus the test's own slack).
fn assert_honest(f: &SpeedFusion, v: f64, what: &str) {
    let e = f.estimate();
    let error = (e.speed_mps - v).abs();
    assert!(
        !e.valid || error <= 0.5,
        "{what}: {error:.2} m/s off while valid ({e:?})"
    );
    assert!(
        error <= 3.0 * e.speed_std_mps + 0.05,
        "{what}: σ {:.3} does not cover {error:.2}",
        e.speed_std_mps
    );
}

#[test]
fn a_measurement_from_before_a_gap_does_not_make_the_speed_after_it_look_certain() {
    for gap_s in [0.1, 0.3, 0.5, 0.7, 0.95] {
        let mut f = fusion();
        let mut v = 15.0;
        cruise(&mut f, &mut v, -0.7, 500);
        assert!(f.estimate().valid);
        // The logger drops everything for the gap, while the car brakes harder.
        f.predict(gap_s, None);
        v += -1.2 * gap_s;
        for i in 0..4 {
            f.update_wheel(i, v / R, Brake::Released);
            assert_honest(&f, v, &format!("gap {gap_s} s, wheel {i}"));
        }
        // Fresh data re-anchors it.
        cruise(&mut f, &mut v, -1.2, 100);
        let e = f.estimate();
        assert!(e.valid, "gap {gap_s} s: {e:?}");
        assert!((e.speed_mps - v).abs() < 0.1, "gap {gap_s} s: {e:?} vs {v}");
    }
}

/// A live accelerometer's least noise: a value repeated exactly while the wheels move is
/// what a stuck sensor looks like, and the cross-checks would isolate it.
fn live(a: f64) -> f64 {
    thread_local! {
        // Per test (each runs on its own thread): deterministic.
        static FLIP: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    }
    let up = FLIP.with(|f| f.replace(!f.get()));
    a + if up { 0.01 } else { -0.01 }
}

fn live_cruise(f: &mut SpeedFusion, v: &mut f64, accel: f64, steps: usize) {
    cruise_reading(f, v, accel, steps, live);
}

/// The gap itself: the logger drops everything, the filter holds the acceleration, and
/// every wheel comes back through [`SpeedFusion::resume_wheel`].
fn gap(f: &mut SpeedFusion, gap_s: f64) {
    gap_with(f, gap_s, false);
}

fn gap_with(f: &mut SpeedFusion, gap_s: f64, pedal_switch: bool) {
    f.predict(gap_s, None);
    for i in 0..4 {
        f.resume_wheel(i, pedal_switch);
    }
}

/// A free wheel back from a gap is trusted again on its first reading with its brake heard
/// released after the gap (here with an accelerometer sample after it), not after a settling time:
/// with a gap four times a second, settling afresh left the speed invalid three quarters of
/// the time. Until the brake is heard, it is not trusted.
#[test]
fn a_free_wheel_back_from_a_gap_is_trusted_once_its_brake_is_heard_released() {
    let mut f = fusion();
    let mut v = 20.0;
    live_cruise(&mut f, &mut v, 0.3, 300);
    assert!(f.estimate().valid);
    gap(&mut f, 0.4);
    v += 0.3 * 0.4;
    // The first frames after the gap: the brake not heard yet.
    v += 0.3 * DT;
    f.predict(DT, Some(live(0.3)));
    for i in 0..4 {
        f.update_wheel(i, v / R, Brake::Unknown);
    }
    let e = f.estimate();
    assert!(!e.valid, "a held brake is not enough: {e:?}");
    // The brake frame says released: the next readings are trusted at once.
    v += 0.3 * DT;
    f.predict(DT, Some(live(0.3)));
    for i in 0..4 {
        f.update_wheel(i, v / R, Brake::Released);
    }
    let e = f.estimate();
    assert!(e.valid, "trusted once the brake is heard released: {e:?}");
    assert!((e.speed_mps - v).abs() < 0.1, "{e:?} vs {v}");
}

/// At speed, a brake onset's slip allowed for (1 % of 25 m/s) keeps σ above the limit: the
/// reading heard before the brake frame that says released is the one fused instead, since
/// that frame shows the wheel was free when it was taken. Waiting out the trust delay for the
/// next one left the speed invalid for four wheel frames after every gap on the RAV4 drive.
#[test]
fn the_reading_before_the_released_brake_frame_re_anchors_at_once() {
    let mut f = fusion();
    let mut v = 25.0;
    live_cruise(&mut f, &mut v, 0.3, 300);
    // As on the RAV4's bus: the accelerometer's first frame after the gap comes before the
    // wheels' (it stands for the whole gap), and the brake frame between two wheel frames.
    f.predict(0.4, Some(live(0.3)));
    v += 0.3 * 0.4;
    for i in 0..4 {
        f.resume_wheel(i, false);
        f.update_wheel(i, v / R, Brake::Unknown);
    }
    assert!(!f.estimate().valid, "{:?}", f.estimate());
    for i in 0..4 {
        f.update_wheel(i, v / R, Brake::Released);
    }
    let e = f.estimate();
    assert!(
        e.valid,
        "valid at the first reading after the brake frame: {e:?}"
    );
    assert!((e.speed_mps - v).abs() < 0.1, "{e:?} vs {v}");
}

/// Over a bump after a gap the front wheels read 1.2 m/s above the rear: the wheels that
/// come back together are fused one by one, and the first must carry the others'
/// disagreement. Without it v̂ came out between them, 0.6 m/s off the body, flagged valid.
#[test]
fn wheels_that_disagree_after_a_gap_do_not_make_the_speed_valid() {
    let mut f = fusion();
    let mut v = 15.0;
    live_cruise(&mut f, &mut v, 0.0, 300);
    gap(&mut f, 0.6);
    let read = |f: &mut SpeedFusion, v: f64, brake: Brake| {
        f.predict(DT, Some(live(0.0)));
        for i in 0..4 {
            let front = if i < 2 { 1.2 } else { 0.0 };
            f.update_wheel(i, (v + front) / R, brake);
            assert_honest(f, v, &format!("wheel {i}, {brake:?}"));
        }
    };
    read(&mut f, v, Brake::Unknown);
    read(&mut f, v, Brake::Released);
}

/// A brake applied inside the gap, the wheels slipping 8 % after it: read as braked (or with
/// the brake not heard yet), they bound v̂ from below only, and the speed is never claimed
/// closer than it is.
#[test]
fn a_brake_applied_inside_a_gap_is_not_taken_for_free_rolling() {
    for brake in [Brake::Applied, Brake::Unknown] {
        let mut f = fusion();
        let mut v = 20.0;
        live_cruise(&mut f, &mut v, 0.0, 300);
        gap(&mut f, 0.5);
        // Braking began half-way through the gap.
        v -= 6.0 * 0.25;
        for _ in 0..30 {
            v -= 6.0 * DT;
            f.predict(DT, Some(live(-6.0)));
            for i in 0..4 {
                f.update_wheel(i, 0.92 * v / R, brake);
            }
            assert_honest(&f, v, &format!("{brake:?}"));
        }
    }
}

/// A wheel released just before a gap settles afresh after it: the pressure an ABS holds
/// between its pulses reads as low as a released brake's, so a release seen once before a gap
/// says nothing of the brake through it. Counting the gap as unbraked took an ABS-braked
/// wheel for a free one, 0.9 m/s off while valid (mc-1-0149 of `report montecarlo --realism`).
#[test]
fn a_wheel_released_just_before_a_gap_settles_afresh_after_it() {
    let settings = settings();
    let mut f = SpeedFusion::new(settings);
    let mut v = 20.0;
    live_cruise(&mut f, &mut v, 0.0, 300);
    // A stop's braking, then released for less than the settling time, then a gap.
    for _ in 0..50 {
        v -= 4.0 * DT;
        f.predict(DT, Some(live(-4.0)));
        for i in 0..4 {
            f.update_wheel(i, 0.95 * v / R, Brake::Applied);
        }
    }
    for _ in 0..5 {
        f.predict(DT, Some(live(0.0)));
        for i in 0..4 {
            f.update_wheel(i, v / R, Brake::Released);
        }
    }
    gap(&mut f, 0.3);
    let mut t = 0.0;
    let mut trusted_after_s = None;
    while t < 2.0 {
        t += DT;
        f.predict(DT, Some(live(0.0)));
        for i in 0..4 {
            f.update_wheel(i, v / R, Brake::Released);
        }
        let e = f.estimate();
        if e.valid && (e.speed_mps - v).abs() < 0.1 {
            trusted_after_s.get_or_insert(t);
        }
    }
    let after = trusted_after_s.expect("the wheels are trusted again");
    assert!(
        after >= settings.release_settle_s,
        "trusted {after:.2} s after the gap, before a settling time"
    );
}

/// With a pedal switch, a wheel released just before a gap (the pedal up) goes on settling
/// after it, the gap counted: on a bus that drops bursts more often than the settling time
/// it would otherwise never be trusted again. Four gaps of 0.15 s in every 0.4 s here.
#[test]
fn with_a_pedal_switch_a_wheel_settling_when_a_gap_began_goes_on_settling() {
    let settings = settings();
    let run = |pedal_switch: bool| {
        let mut f = SpeedFusion::new(settings);
        let mut v = 20.0;
        live_cruise(&mut f, &mut v, 0.0, 300);
        for _ in 0..50 {
            v -= 4.0 * DT;
            f.predict(DT, Some(live(-4.0)));
            for i in 0..4 {
                f.update_wheel(i, 0.95 * v / R, Brake::Applied);
            }
        }
        let mut t = 0.0;
        for cycle in 0..300 {
            // 0.1 s of frames, then 0.15 s dropped: never a settling time in one piece.
            if cycle % 10 == 0 {
                gap_with(&mut f, 0.15, pedal_switch);
                t += 0.15;
            }
            t += DT;
            f.predict(DT, Some(live(0.0)));
            for i in 0..4 {
                f.update_wheel(i, v / R, Brake::Released);
            }
            let e = f.estimate();
            if e.valid && (e.speed_mps - v).abs() < 0.1 {
                return Some(t);
            }
        }
        None
    };
    let after = run(true).expect("trusted again with a pedal switch");
    assert!(
        after <= 2.0 * (settings.release_settle_s + settings.settle_timeout_s),
        "trusted only after {after:.2} s"
    );
    assert_eq!(
        run(false),
        None,
        "with pressures, each gap starts the settling over"
    );
}

/// Gaps from the first cycles on, a pedal switch, and after each gap two frames before the
/// brake is heard: when the speed is first valid and within 0.1 m/s, with or without a short
/// brake application at the start.
fn first_valid_through_early_gaps(braked_first: bool) -> Option<f64> {
    let mut f = fusion();
    let v = 20.0;
    let brake = if braked_first {
        Brake::Applied
    } else {
        Brake::Released
    };
    for _ in 0..5 {
        f.predict(DT, Some(live(0.0)));
        for i in 0..4 {
            f.update_wheel(i, v / R, brake);
        }
    }
    let mut t = 5.0 * DT;
    for cycle in 0..400 {
        let after_gap = cycle % 25;
        if after_gap == 0 {
            gap_with(&mut f, 0.1, true);
            t += 0.1;
        }
        t += DT;
        f.predict(DT, Some(live(0.0)));
        let heard = if after_gap < 2 {
            Brake::Unknown
        } else {
            Brake::Released
        };
        for i in 0..4 {
            f.update_wheel(i, v / R, heard);
        }
        let e = f.estimate();
        if e.valid && (e.speed_mps - v).abs() < 0.1 {
            return Some(t);
        }
    }
    None
}

/// A wheel never braked since the start, back from a gap before its trend has formed, waits
/// for its brake without holding the speed invalid: it cannot be spinning up from a brake.
/// (Held for `inconsistency_hold_s` after each gap, the first second of the RAV4 drive with a
/// lossy logger stayed invalid, 1.6 % of the drive.) A wheel that was braked keeps the hold.
#[test]
fn early_gaps_hold_the_speed_invalid_only_after_a_brake() {
    let never_braked = first_valid_through_early_gaps(false).expect("valid once settled");
    let braked = first_valid_through_early_gaps(true).expect("valid once settled");
    eprintln!("first valid: never braked {never_braked:.2} s, braked first {braked:.2} s");
    assert!(never_braked < braked, "{never_braked} vs {braked}");
}
