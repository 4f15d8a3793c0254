//! Each kind of bad input the daemon must survive (issue 3, section 3).

use canbus::{CanId, Frame, Timestamp};
use estimatord::{RejectReason, StatusMode, WheelName};
use proptest::prelude::*;

use crate::common::*;

const T0: u64 = 1_700_000_000_000_000;
const FRONT: &str = "WheelSpeedsFront";

/// A pipeline warmed up on 4 wheels at 80 rad/s (20 m/s), with the ECU that fed it.
fn warm() -> (estimatord::Pipeline, Ecu, u64) {
    warm_on(&four_wheels())
}

/// [`warm`] on a given setup.
fn warm_on(setup: &estimatord::Setup) -> (estimatord::Pipeline, Ecu, u64) {
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    let (t, _) = steady(&mut p, &mut ecu, T0, 20, [80.0; 4]);
    (p, ecu, t)
}

/// Sends one bad front frame carrying 40 rad/s; asserts it was rejected for `reason`, that
/// the FL estimator did not see it, and that the output set still went out.
fn assert_rejected(p: &mut estimatord::Pipeline, t: u64, frame: &Frame, reason: RejectReason) {
    let before = p.wheel_estimate(WheelName::FL).unwrap();
    let rejected = p.counters().rejected_for(reason);
    let total = p.counters().rejected_total();
    let out = feed(p, t, frame);
    assert_eq!(
        p.counters().rejected_for(reason),
        rejected + 1,
        "{reason:?}"
    );
    assert_eq!(p.counters().rejected_total(), total + 1);
    assert_eq!(
        p.wheel_estimate(WheelName::FL).unwrap(),
        before,
        "estimator was fed"
    );
    // One output set per wheel-speed frame, accepted or not.
    assert_eq!(ids(&out), [0x300, 0x301, 0x303, 0x304]);
    let db = db();
    assert_eq!(last(&db, &out, "RejectedFrames"), Some((total + 1) as f64));
    assert!((last(&db, &out, "CornerSpeed_FL").unwrap() - before.speed_mps).abs() < 0.006);
}

#[test]
fn unknown_ids_remote_and_extended_frames_are_ignored() {
    let (mut p, _, t) = warm();
    let before = p.counters().clone();
    let foreign = [
        Frame::standard(0x123, &[1, 2, 3]).unwrap(),
        Frame::standard(0x300, &[0; 8]).unwrap(), // our own output id, as seen on vcan
        Frame::extended(0x1A0, &[0; 8]).unwrap(), // right number, wrong format
        Frame::new_remote(CanId::standard(0x1A0).unwrap(), 8).unwrap(),
    ];
    for f in &foreign {
        assert!(feed(&mut p, t, f).is_empty(), "{f:?}");
    }
    let c = p.counters();
    assert_eq!(c.ignored, before.ignored + 4);
    assert_eq!(c.rejected_total(), before.rejected_total());
    assert_eq!(c.frames_out, before.frames_out);
}

#[test]
fn the_kernel_filter_lists_exactly_the_input_ids() {
    let setup = four_wheels();
    let ids: Vec<u32> = setup.mapping.input_ids().map(|id| id.raw()).collect();
    assert_eq!(ids, [0x1A0, 0x1A1, 0x1B0, 0x1B1, 0x1C0]);
    assert!(setup.mapping.input_ids().all(|id| !id.is_extended()));
    // Without [accel] the acceleration id is not let through either.
    let setup = setup_from(&config_text(&["FL"], "", "").replace("[accel]\n", ""));
    let ids: Vec<u32> = setup.mapping.input_ids().map(|id| id.raw()).collect();
    assert_eq!(ids, [0x1A0, 0x1B0]);
}

#[test]
fn wrong_dlc_is_rejected() {
    let (mut p, mut ecu, t) = warm();
    ecu.set_counter(FRONT, 4);
    let data = ecu.payload(
        FRONT,
        &[("WheelSpeed_FL", 40.0), ("WheelSpeed_FR", 40.0)],
        4,
    );
    for len in [0, 7] {
        let f = Frame::standard(0x1A0, data.get(..len).unwrap()).unwrap();
        assert_rejected(&mut p, t, &f, RejectReason::WrongDlc);
    }
}

#[test]
fn bad_checksum_is_rejected() {
    let (mut p, ecu, t) = warm();
    let mut data = ecu.payload(
        FRONT,
        &[("WheelSpeed_FL", 40.0), ("WheelSpeed_FR", 40.0)],
        4,
    );
    data[7] ^= 0x01;
    assert_rejected(
        &mut p,
        t,
        &Frame::standard(0x1A0, &data).unwrap(),
        RejectReason::BadChecksum,
    );
    // A frame copied onto another input id fails too (the id is in the CRC).
    let data = ecu.payload(FRONT, &[("WheelSpeed_FL", 40.0)], 4);
    let wrong_id = Frame::standard(0x1A1, &data).unwrap();
    let before = p.counters().rejected_for(RejectReason::BadChecksum);
    feed(&mut p, t, &wrong_id);
    assert_eq!(
        p.counters().rejected_for(RejectReason::BadChecksum),
        before + 1
    );
}

#[test]
fn repeated_and_skipped_counters_are_rejected_then_resynced() {
    let (mut p, mut ecu, t) = warm();
    // warm() sent 20 front frames: counters 0..=19 mod 16, so the last was 3.
    let values = [("WheelSpeed_FL", 40.0), ("WheelSpeed_FR", 40.0)];
    let repeated = Frame::standard(0x1A0, &ecu.payload(FRONT, &values, 3)).unwrap();
    assert_rejected(&mut p, t, &repeated, RejectReason::CounterRepeated);
    let skipped = Frame::standard(0x1A0, &ecu.payload(FRONT, &values, 6)).unwrap();
    assert_rejected(&mut p, t + 10_000, &skipped, RejectReason::CounterSkipped);
    // The sequence continues from the skipped value: 7 is accepted.
    ecu.set_counter(FRONT, 7);
    let next = ecu.frame(FRONT, &values);
    let accepted = p.counters().accepted;
    let before = p.wheel_estimate(WheelName::FL).unwrap();
    feed(&mut p, t + 20_000, &next);
    assert_eq!(p.counters().accepted, accepted + 1);
    assert_ne!(
        p.wheel_estimate(WheelName::FL).unwrap(),
        before,
        "the accepted frame was used"
    );
}

/// Sends a corrupted front frame (counter 4) and then the next good one (counter 5) after
/// `warm_on(setup)`; returns the pipeline and the FL estimate before the good frame.
fn corrupted_then_good(
    setup: &estimatord::Setup,
) -> (estimatord::Pipeline, estimatord::WheelEstimate) {
    let (mut p, ecu, t) = warm_on(setup);
    // warm() sent 20 front frames: counters 0..=19 mod 16, so the last was 3.
    let values = [("WheelSpeed_FL", 40.0), ("WheelSpeed_FR", 40.0)];
    let mut corrupted = ecu.payload(FRONT, &values, 4);
    corrupted[7] ^= 0x01;
    let corrupted = Frame::standard(0x1A0, &corrupted).unwrap();
    assert_rejected(&mut p, t, &corrupted, RejectReason::BadChecksum);
    let before = p.wheel_estimate(WheelName::FL).unwrap();
    let good = Frame::standard(0x1A0, &ecu.payload(FRONT, &values, 5)).unwrap();
    feed(&mut p, t + 10_000, &good);
    let c = p.counters();
    assert_eq!(c.accepted + c.rejected_total() + c.ignored, c.frames_in);
    (p, before)
}

#[test]
fn a_corrupted_frame_costs_only_itself_the_next_good_one_is_accepted_as_lost() {
    let (p, before) = corrupted_then_good(&four_wheels());
    let c = p.counters();
    assert_eq!(c.rejected_for(RejectReason::BadChecksum), 1);
    assert_eq!(c.rejected_for(RejectReason::CounterSkipped), 0);
    assert_eq!(
        c.rejected_total(),
        1,
        "only the corrupted frame is rejected"
    );
    assert_eq!(c.counter_lost, 1, "counter 3 -> 5: one frame missing");
    assert_ne!(
        p.wheel_estimate(WheelName::FL).unwrap(),
        before,
        "the good frame after the corrupted one was used"
    );
    let line = estimatord::service::summary_line(c, &estimatord::RunStats::default());
    assert!(
        line.contains(") counter_lost=1 error_frames=0 "),
        "counter_lost after the reject reasons, outside the parentheses: {line}"
    );
}

#[test]
fn with_max_counter_delta_1_the_good_frame_after_a_corrupted_one_is_rejected() {
    let strict = setup_from(&config_text(
        &["FL", "FR", "RL", "RR"],
        "",
        "[estimator]\nmax_counter_delta = 1\n",
    ));
    let (p, before) = corrupted_then_good(&strict);
    let c = p.counters();
    assert_eq!(c.rejected_for(RejectReason::BadChecksum), 1);
    assert_eq!(c.rejected_for(RejectReason::CounterSkipped), 1);
    assert_eq!(c.counter_lost, 0);
    assert_eq!(p.wheel_estimate(WheelName::FL).unwrap(), before);
}

#[test]
fn a_counter_delta_the_counter_cannot_hold_is_a_setup_error() {
    // vehicle.dbc's alive counters have 4 bits: 15 accepts every step but a repeat, 16 is
    // meaningless.
    let text = |d: u8| {
        config_text(
            &["FL", "FR", "RL", "RR"],
            "",
            &format!("[estimator]\nmax_counter_delta = {d}\n"),
        )
    };
    let path = systemd_dir().join("test.toml");
    let config = |d| estimatord::config::Config::from_toml_str(&text(d), &path).unwrap();
    assert!(estimatord::Setup::from_config(config(15)).is_ok());
    let err = estimatord::Setup::from_config(config(16))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("max_counter_delta = 16") && err.contains("16 values, so at most 15"),
        "{err}"
    );
}

#[test]
fn counter_gaps_up_to_the_maximum_are_accepted_and_counted() {
    let tolerant = setup_from(&config_text(
        &["FL", "FR", "RL", "RR"],
        "",
        "[estimator]\nmax_counter_delta = 4\n",
    ));
    let (mut p, ecu, t) = warm_on(&tolerant);
    let values = [("WheelSpeed_FL", 80.0), ("WheelSpeed_FR", 80.0)];
    let front = |counter| Frame::standard(0x1A0, &ecu.payload(FRONT, &values, counter)).unwrap();
    let accepted = p.counters().accepted;
    // Last counter 3: 7 is 3 lost, then 10 is 2 lost, then 15 (delta 5) is a skip.
    feed(&mut p, t, &front(7));
    feed(&mut p, t + 10_000, &front(10));
    assert_eq!(p.counters().accepted, accepted + 2);
    assert_eq!(p.counters().counter_lost, 5);
    assert_rejected(&mut p, t + 20_000, &front(15), RejectReason::CounterSkipped);
    // Over the wrap from 15: 2 is delta 3.
    feed(&mut p, t + 30_000, &front(2));
    assert_eq!(p.counters().accepted, accepted + 3);
    assert_eq!(p.counters().counter_lost, 7);
}

#[test]
fn not_available_values_are_rejected_per_signal() {
    let (mut p, ecu, t) = warm();
    // FL is SNA (the helper leaves unnamed signals SNA); FR carries 40 rad/s.
    let data = ecu.payload(FRONT, &[("WheelSpeed_FR", 40.0)], 4);
    let fr_before = p.wheel_estimate(WheelName::FR).unwrap();
    assert_rejected(
        &mut p,
        t,
        &Frame::standard(0x1A0, &data).unwrap(),
        RejectReason::NotAvailable,
    );
    // The axle partner was still used.
    assert_ne!(p.wheel_estimate(WheelName::FR).unwrap(), fr_before);
}

#[test]
fn out_of_range_values_are_rejected() {
    let (mut p, ecu, t) = warm();
    let db = db();
    let mut data = ecu.payload(FRONT, &[("WheelSpeed_FR", 40.0)], 4);
    // 650.01 rad/s: above the DBC maximum of 650, below the SNA raw value.
    let m = db.message(0x1A0).unwrap();
    m.signal("WheelSpeed_FL")
        .unwrap()
        .encode_raw(65_001, &mut data)
        .unwrap();
    m.protect(&mut data, 4).unwrap();
    assert_rejected(
        &mut p,
        t,
        &Frame::standard(0x1A0, &data).unwrap(),
        RejectReason::OutOfRange,
    );
    // An accel out of [-30, 30] is rejected and not held.
    let mut data = ecu.payload("VehicleAccel", &[], 4);
    let acc = db.message(0x1C0).unwrap();
    acc.signal("LongAccel")
        .unwrap()
        .encode_raw(31_000, &mut data)
        .unwrap();
    acc.protect(&mut data, 4).unwrap();
    let before = p.counters().rejected_for(RejectReason::OutOfRange);
    assert!(feed(&mut p, t, &Frame::standard(0x1C0, &data).unwrap()).is_empty());
    assert_eq!(
        p.counters().rejected_for(RejectReason::OutOfRange),
        before + 1
    );
}

#[test]
fn a_wheel_that_stops_is_invalid_left_out_and_reinitialised_on_resume() {
    // Median fusion, so VehicleSpeed is visibly the valid wheels' own estimates.
    let setup = setup_from(&config_text(
        &["FL", "FR", "RL", "RR"],
        "",
        "[estimator]\nfusion = \"median\"\n",
    ));
    let db = db();
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    // Front wheels at 80 rad/s (20 m/s), rear at 100 rad/s (25 m/s).
    let omega = [80.0, 80.0, 100.0, 100.0];
    let (mut t, _) = steady(&mut p, &mut ecu, T0, 20, omega);
    assert_eq!(p.mode(), StatusMode::Tracking);
    let front = p.wheel_estimate(WheelName::FL).unwrap().speed_mps;
    let rear = p.wheel_estimate(WheelName::RL).unwrap().speed_mps;
    assert!((front - 20.0).abs() < 0.5 && (rear - 25.0).abs() < 0.5);
    assert!((p.vehicle_speed_mps().unwrap() - 0.5 * (front + rear)).abs() < 1e-9);

    // The rear frames stop: only front frames (and all pressures) for 100 ms.
    let mut out = Vec::new();
    for _ in 0..10 {
        let frames = ecu.cycle(omega, [0.0; 4], 0.0);
        out = feed_all(&mut p, t, &frames[..4]);
        t += 10_000;
    }
    assert_eq!(p.counters().wheel_timeouts, 2);
    assert!(p.wheel_estimate(WheelName::RL).is_none());
    assert_eq!(last(&db, &out, "WheelValid_RL"), Some(0.0));
    assert_eq!(last(&db, &out, "WheelSpeedTimeout_RR"), Some(1.0));
    assert_eq!(last(&db, &out, "WheelValid_FL"), Some(1.0));
    assert_eq!(
        last(&db, &out, "EstimatorMode"),
        Some(StatusMode::Degraded as u8 as f64)
    );
    // Fused over the front wheels only.
    let front = p.wheel_estimate(WheelName::FL).unwrap().speed_mps;
    assert!((last(&db, &out, "VehicleSpeed").unwrap() - front).abs() < 0.006);
    assert_eq!(last(&db, &out, "VehicleSpeedValid"), Some(1.0));

    // The rear resumes with a counter that has moved on (the ECU kept counting): the
    // tracker resyncs and the wheel restarts from v̂ = R·ω = 15 m/s, not from its old 25.
    ecu.set_counter("WheelSpeedsRear", 11);
    let resumed = ecu.frame(
        "WheelSpeedsRear",
        &[("WheelSpeed_RL", 60.0), ("WheelSpeed_RR", 60.0)],
    );
    let out = feed(&mut p, t, &resumed);
    assert_eq!(p.counters().rejected_total(), 0);
    assert_eq!(p.counters().wheel_resumes, 2);
    assert!((last(&db, &out, "CornerSpeed_RL").unwrap() - 15.0).abs() < 0.006);
    assert_eq!(last(&db, &out, "WheelValid_RL"), Some(1.0));
    assert_eq!(last(&db, &out, "WheelSpeedTimeout_RL"), Some(0.0));
}

#[test]
fn all_wheels_stale_sends_vehicle_speed_invalid_at_once() {
    let (mut p, mut ecu, t) = warm();
    let db = db();
    // Nothing for 40 ms: still valid.
    let mut out = Vec::new();
    p.on_tick(Timestamp::from_micros(t + 40_000), &mut |f| out.push(f));
    assert!(out.is_empty());
    // 90 ms: past the 50 ms timeout, but a tick waits 50 ms more (a frame stamped before
    // the deadline may still be on its way to the socket under load).
    p.on_tick(Timestamp::from_micros(t + 90_000), &mut |f| out.push(f));
    assert!(out.is_empty());
    // 101 ms: every wheel is stale; the timeout set goes out without any input frame.
    p.on_tick(Timestamp::from_micros(t + 101_000), &mut |f| out.push(f));
    assert_eq!(ids(&out), [0x300, 0x304]);
    assert_eq!(last(&db, &out, "VehicleSpeedValid"), Some(0.0));
    assert_eq!(last(&db, &out, "VehicleSpeed"), None, "SNA");
    assert_eq!(
        last(&db, &out, "EstimatorMode"),
        Some(StatusMode::NoWheels as u8 as f64)
    );
    for w in ["FL", "FR", "RL", "RR"] {
        assert_eq!(
            last(&db, &out, &format!("WheelSpeedTimeout_{w}")),
            Some(1.0)
        );
    }
    assert_eq!(last(&db, &out, "BrakePressureTimeout_FL"), Some(1.0));
    assert_eq!(last(&db, &out, "LongAccelTimeout"), Some(1.0));
    // Said once, not on every tick.
    let mut again = Vec::new();
    p.on_tick(Timestamp::from_micros(t + 111_000), &mut |f| again.push(f));
    assert!(again.is_empty());
    // A speed frame alone: a valid wheel again, and a speed, but not a trusted one: after
    // 120 ms with no input at all, and its brake pressure still unknown, the wheel only bounds
    // the speed from below.
    let out = feed(
        &mut p,
        t + 120_000,
        &ecu.frame(FRONT, &[("WheelSpeed_FL", 80.0), ("WheelSpeed_FR", 80.0)]),
    );
    assert_eq!(last(&db, &out, "WheelValid_FL"), Some(1.0));
    assert!(last(&db, &out, "VehicleSpeed").is_some());
    assert_eq!(last(&db, &out, "VehicleSpeedValid"), Some(0.0));
    assert_eq!(last(&db, &out, "CornerSpeed_FL"), Some(20.0));
    assert_eq!(last(&db, &out, "CornerSpeed_RL"), None);
    assert_eq!(last(&db, &out, "Slip_RL"), None);
}

#[test]
fn stale_pressure_is_held_and_flagged() {
    let (mut p, mut ecu, mut t) = warm();
    let db = db();
    let mut out = Vec::new();
    for _ in 0..8 {
        out = feed_all(
            &mut p,
            t,
            &[
                ecu.frame(FRONT, &[("WheelSpeed_FL", 80.0), ("WheelSpeed_FR", 80.0)]),
                ecu.frame(
                    "WheelSpeedsRear",
                    &[("WheelSpeed_RL", 80.0), ("WheelSpeed_RR", 80.0)],
                ),
            ],
        );
        t += 10_000;
    }
    assert_eq!(p.counters().pressure_timeouts, 4);
    assert_eq!(p.counters().accel_timeouts, 1);
    assert_eq!(last(&db, &out, "BrakePressureTimeout_RR"), Some(1.0));
    assert_eq!(last(&db, &out, "LongAccelTimeout"), Some(1.0));
    // Wheels stay valid on their speed frames.
    assert_eq!(last(&db, &out, "WheelValid_RR"), Some(1.0));
    assert_eq!(
        last(&db, &out, "EstimatorMode"),
        Some(StatusMode::Tracking as u8 as f64)
    );
}

#[test]
fn error_frames_are_counted_and_bus_off_noticed() {
    let (mut p, _, t) = warm();
    let bus_off = Frame::new_error(0x40, &[0; 8]).unwrap();
    let ctrl = Frame::new_error(0x04, &[0, 0x10, 0, 0, 0, 0, 0, 0]).unwrap();
    assert!(feed(&mut p, t, &bus_off).is_empty());
    assert!(feed(&mut p, t, &ctrl).is_empty());
    assert_eq!(p.counters().error_frames, 2);
    assert_eq!(p.counters().bus_off, 1);
    assert_eq!(p.counters().rejected_total(), 0);
}

#[test]
fn standstill_lock_and_stop_stay_finite_and_in_range() {
    let setup = four_wheels();
    let db = db();
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    // 20 m/s, then every wheel locks (ω = 0) under full pressure for 1 s.
    let (mut t, _) = steady(&mut p, &mut ecu, T0, 20, [80.0; 4]);
    let mut out = Vec::new();
    for _ in 0..100 {
        out = feed_all(&mut p, t, &ecu.cycle([0.0; 4], [120.0; 4], -9.0));
        t += 10_000;
        for f in &out {
            for (name, v) in decode(&db, f) {
                if let Some(v) = v {
                    assert!(v.is_finite(), "{name}");
                }
            }
        }
    }
    // Standstill: the wheels at rest, no pressure. A wheel at rest looks like a locked
    // one, so the observer needs a while (its model decelerates v̂) to call it a stop.
    for _ in 0..400 {
        out = feed_all(&mut p, t, &ecu.cycle([0.0; 4], [0.0; 4], 0.0));
        t += 10_000;
    }
    let v = last(&db, &out, "VehicleSpeed").unwrap();
    assert!((0.0..=1.5).contains(&v), "standstill speed {v}");
    assert_eq!(
        last(&db, &out, "EstimatorMode"),
        Some(StatusMode::LowSpeed as u8 as f64)
    );
    assert_eq!(
        last(&db, &out, "Slip_FL"),
        Some(0.0),
        "no slip at low speed"
    );
    assert_eq!(last(&db, &out, "VehicleSpeedValid"), Some(1.0));
}

#[test]
fn a_locking_wheel_at_speed_reports_braking_slip() {
    let setup = setup_from(&config_text(&["FL"], "", ""));
    let db = db();
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    let mut t = T0;
    let mut out = Vec::new();
    // 0.6 s rolling free: long enough for the wheel to be trusted (settled after 0.2 s). The
    // accelerometer carries the body speed through the lock (without one, a brake onset
    // makes the speed invalid at once, and the slip SNA).
    for k in 0..60 {
        let accel = if k % 2 == 0 { 0.01 } else { -0.01 };
        out = feed_all(
            &mut p,
            t,
            &[
                ecu.frame("BrakePressuresFront", &[("BrakePressure_FL", 0.0)]),
                ecu.frame(FRONT, &[("WheelSpeed_FL", 80.0)]),
                ecu.frame("VehicleAccel", &[("LongAccel", accel)]),
            ],
        );
        t += 10_000;
    }
    // Over 50 ms the wheel decelerates to a lock while the observer holds the body speed.
    for k in 1..=5 {
        out = feed_all(
            &mut p,
            t,
            &[
                ecu.frame("BrakePressuresFront", &[("BrakePressure_FL", 100.0)]),
                ecu.frame(FRONT, &[("WheelSpeed_FL", 80.0 - 16.0 * f64::from(k))]),
                ecu.frame("VehicleAccel", &[("LongAccel", -2.0 - 0.01 * f64::from(k))]),
            ],
        );
        t += 10_000;
    }
    let slip = last(&db, &out, "Slip_FL").unwrap();
    assert!(
        slip < -0.5,
        "locked wheel slip {slip} (negative when braking)"
    );
    assert!(last(&db, &out, "CornerSpeed_FL").unwrap() > 5.0);
}

/// Rolling backwards: on a DBC whose wheel speed is signed, a negative ω is its magnitude.
#[test]
fn rolling_backwards_is_taken_as_magnitude() {
    let text = dbc::VEHICLE_DBC
        .replace(
            "SG_ WheelSpeed_FL : 0|16@1+ (0.01,0) [0|650]",
            "SG_ WheelSpeed_FL : 0|16@1- (0.01,0) [-300|300]",
        )
        .replace(
            "VAL_ 416 WheelSpeed_FL 65535 \"SNA\" ;",
            "VAL_ 416 WheelSpeed_FL -32768 \"SNA\" ;",
        );
    let dir = std::env::temp_dir().join(format!("estimatord-signed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let dbc_path = dir.join("signed.dbc");
    std::fs::write(&dbc_path, &text).unwrap();
    let gains = systemd_dir().join("gains.toml");
    let config = config_text(&["FL"], "", "").replace(
        "gains = \"gains.toml\"",
        &format!(
            "gains = {:?}\ndbc = {:?}",
            gains.display().to_string(),
            dbc_path.display().to_string()
        ),
    );
    let setup = setup_from(&config);
    let db = dbc::Database::parse(&text).unwrap();
    let run = |sign: f64| {
        let mut p = setup.pipeline();
        let mut counter = 0u8;
        let mut out = Vec::new();
        for k in 0..30u64 {
            let m = db.message(0x1A0).unwrap();
            let mut data = vec![0u8; 8];
            m.signal("WheelSpeed_FR")
                .unwrap()
                .encode_not_available(&mut data)
                .unwrap();
            m.signal("WheelSpeed_FL")
                .unwrap()
                .encode(sign * (12.0 - 0.2 * k as f64), &mut data)
                .unwrap();
            m.protect(&mut data, counter).unwrap();
            counter = (counter + 1) % 16;
            out = feed(
                &mut p,
                T0 + k * 10_000,
                &Frame::standard(0x1A0, &data).unwrap(),
            );
        }
        (last(&db, &out, "CornerSpeed_FL"), p.counters().clone())
    };
    let (backwards, c) = run(-1.0);
    assert_eq!(c.rejected_total(), 0);
    assert_eq!(backwards, run(1.0).0);
    assert!(backwards.unwrap() >= 0.0);
    std::fs::remove_dir_all(&dir).unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Whatever valid-looking inputs and timing arrive, every output decodes, is in range
    /// and finite; `VehicleSpeedValid` = 1 only with a `VehicleSpeed` (which is also sent
    /// while not trusted), `VehicleSpeedStdDev` is SNA exactly when `VehicleSpeed` is, and
    /// the slips are SNA while `VehicleSpeedValid` = 0 (Kalman fusion).
    #[test]
    fn outputs_are_always_finite_and_consistent(
        steps in proptest::collection::vec(
            (0.0f64..650.0, 0.0f64..650.0, -30.0f64..30.0, 0u64..80_000, any::<bool>()),
            1..120,
        )
    ) {
        let setup = setup_from(&config_text(&["FL", "FR", "RL", "RR"], "", "[outputs]\ncomparison = true\n"));
        let db = db();
        let mut p = setup.pipeline();
        let mut ecu = Ecu::new();
        let mut t = T0;
        let mut speed_valid = false;
        for (omega, pressure, accel, dt_us, rear) in steps {
            t += dt_us;
            // Rear frames sometimes missing (timeouts), never counter gaps.
            let mut frames = vec![
                ecu.frame("BrakePressuresFront", &[("BrakePressure_FL", pressure), ("BrakePressure_FR", pressure)]),
                ecu.frame("VehicleAccel", &[("LongAccel", accel)]),
                ecu.frame("WheelSpeedsFront", &[("WheelSpeed_FL", omega), ("WheelSpeed_FR", omega * 0.9)]),
            ];
            if rear {
                frames.push(ecu.frame("BrakePressuresRear", &[("BrakePressure_RL", pressure), ("BrakePressure_RR", pressure)]));
                frames.push(ecu.frame("WheelSpeedsRear", &[("WheelSpeed_RL", omega), ("WheelSpeed_RR", omega)]));
            }
            for f in &frames {
                let out = feed(&mut p, t, f);
                for o in &out {
                    let values = decode(&db, o);
                    for (name, v) in &values {
                        if let Some(v) = v {
                            prop_assert!(v.is_finite(), "{} = {}", name, v);
                        }
                    }
                    if o.id() == 0x300 {
                        speed_valid = values["VehicleSpeedValid"] == Some(1.0);
                        let speed = values["VehicleSpeed"];
                        prop_assert!(!speed_valid || speed.is_some(), "{:?}", values);
                        prop_assert_eq!(values["VehicleSpeedStdDev"].is_some(), speed.is_some());
                    }
                    // Sent after VehicleSpeedEstimate in the same set.
                    if o.id() == 0x303 && !speed_valid {
                        for (name, v) in &values {
                            if name.starts_with("Slip_") {
                                prop_assert_eq!(*v, None, "{} against an untrusted speed", name);
                            }
                        }
                    }
                }
            }
        }
        prop_assert_eq!(p.counters().rejected_total(), 0);
    }
}
