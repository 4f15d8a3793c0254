//! What the pipeline sends on good input: the output sets, fusion, comparison, E2E.

use estimatord::{StatusMode, WheelName};
use observer::Surface;
use observer::plant::{BangBangAbs, Plant};

use crate::common::*;

const T0: u64 = 1_700_000_000_000_000;

#[test]
fn each_wheel_speed_frame_sends_one_protected_output_set() {
    let setup = four_wheels();
    let db = db();
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    let mut t = T0;
    let mut all = Vec::new();
    // Long enough for the Kalman filter to have seen its free wheels settle (it does not
    // trust the speed meanwhile).
    for _ in 0..200 {
        let frames = ecu.cycle([80.0; 4], [0.0; 4], 0.0);
        // Pressures and accel send nothing; each speed frame one set for its axle.
        for (i, f) in frames.iter().enumerate() {
            let out = feed(&mut p, t, f);
            match i {
                0..=2 => assert!(out.is_empty()),
                3 => assert_eq!(ids(&out), [0x300, 0x301, 0x303, 0x304]),
                _ => assert_eq!(ids(&out), [0x300, 0x302, 0x303, 0x304]),
            }
            all.extend(out);
        }
        t += 10_000;
    }
    assert_eq!(p.counters().frames_out, all.len() as u64);
    assert_eq!(p.counters().accepted, 1000);
    // Every output passes its own E2E check (decode() checks), counters run +1 per frame.
    for id in [0x300u32, 0x301, 0x302, 0x303, 0x304] {
        let m = db.message(id).unwrap();
        let counters: Vec<u8> = all
            .iter()
            .filter(|f| f.id() == id)
            .map(|f| m.check(f.data()).unwrap())
            .collect();
        for pair in counters.windows(2) {
            assert_eq!(pair[1], (pair[0] + 1) % 16, "{}", m.name());
        }
    }
    let last_set = &all[all.len() - 4..];
    for f in last_set {
        decode(&db, f);
    }
    // The fuzzy observer, built for braking, sits a little below R·ω when cruising.
    let near = |v: Option<f64>| (v.unwrap() - 20.0).abs() < 0.5;
    assert!(near(last(&db, &all, "VehicleSpeed")));
    assert_eq!(last(&db, &all, "VehicleSpeedValid"), Some(1.0));
    assert_eq!(
        last(&db, &all, "EstimatorMode"),
        Some(StatusMode::Tracking as u8 as f64)
    );
    for w in ["FL", "FR", "RL", "RR"] {
        assert!(near(last(&db, &all, &format!("CornerSpeed_{w}"))));
        assert!(last(&db, &all, &format!("Slip_{w}")).unwrap().abs() < 0.03);
        assert_eq!(last(&db, &all, &format!("WheelValid_{w}")), Some(1.0));
    }
    assert_eq!(last(&db, &all, "RejectedFrames"), Some(0.0));
    // No comparison output unless enabled.
    assert!(all.iter().all(|f| f.id() != 0x310));
}

#[test]
fn status_starts_in_init_until_every_wheel_reported() {
    let setup = four_wheels();
    let db = db();
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    let frames = ecu.cycle([80.0; 4], [0.0; 4], 0.0);
    let out = feed_all(&mut p, T0, &frames[..4]);
    assert_eq!(
        last(&db, &out, "EstimatorMode"),
        Some(StatusMode::Init as u8 as f64)
    );
    // A speed from the first frames, but not a trusted one: the wheels have yet to be seen
    // rolling freely (one may be spinning up after an ABS release).
    assert!(last(&db, &out, "VehicleSpeed").is_some());
    assert_eq!(last(&db, &out, "VehicleSpeedValid"), Some(0.0));
    let out = feed(&mut p, T0, &frames[4]);
    assert_eq!(
        last(&db, &out, "EstimatorMode"),
        Some(StatusMode::Tracking as u8 as f64)
    );
}

#[test]
fn vehicle_speed_is_the_median_or_mean_of_valid_wheels() {
    // One wheel reads 30 m/s, three read 20: the median ignores it, the mean does not.
    let omega = [80.0, 80.0, 80.0, 120.0];
    // On the linear observer, which holds R·ω exactly at constant speed.
    let run = |tables: &str| {
        let tables = format!("[estimator]\nprimary = \"linear\"\n{tables}");
        let tables = if tables.contains("fusion") {
            tables
        } else {
            format!("{tables}fusion = \"median\"\n")
        };
        let setup = setup_from(&config_text(&["FL", "FR", "RL", "RR"], "", &tables));
        let mut p = setup.pipeline();
        let mut ecu = Ecu::new();
        steady(&mut p, &mut ecu, T0, 5, omega);
        p.vehicle_speed_mps().unwrap()
    };
    assert!((run("") - 20.0).abs() < 1e-9);
    assert!((run("fusion = \"mean\"\n") - 22.5).abs() < 1e-9);
    // Two valid wheels: median = mean.
    let setup = setup_from(&config_text(
        &["FL", "RR"],
        "",
        "[estimator]\nprimary = \"linear\"\nfusion = \"median\"\n",
    ));
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    steady(&mut p, &mut ecu, T0, 5, omega);
    assert!((p.vehicle_speed_mps().unwrap() - 25.0).abs() < 1e-9);
}

#[test]
fn comparison_speeds_are_fused_like_the_primary() {
    let setup = setup_from(&config_text(
        &["FL", "FR"],
        "",
        "[outputs]\ncomparison = true\n",
    ));
    let db = db();
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    let mut t = T0;
    let mut out = Vec::new();
    for _ in 0..30 {
        out = feed_all(
            &mut p,
            t,
            &[
                ecu.frame(
                    "BrakePressuresFront",
                    &[("BrakePressure_FL", 0.0), ("BrakePressure_FR", 0.0)],
                ),
                ecu.frame(
                    "WheelSpeedsFront",
                    &[("WheelSpeed_FL", 80.0), ("WheelSpeed_FR", 80.0)],
                ),
            ],
        );
        t += 10_000;
    }
    assert_eq!(ids(&out), [0x300, 0x301, 0x303, 0x304, 0x310]);
    for s in ["LinearObserverSpeed", "NonlinearObserverSpeed", "EkfSpeed"] {
        let v = last(&db, &out, s).unwrap();
        assert!((v - 20.0).abs() < 0.5, "{s} = {v}");
    }
    // Wheels the vehicle lacks are SNA / invalid, not zero speeds.
    assert!((last(&db, &out, "CornerSpeed_FL").unwrap() - 20.0).abs() < 0.5);
    let slips = decode(&db, out.iter().find(|f| f.id() == 0x303).unwrap());
    assert_eq!(slips["Slip_RL"], None);
    assert_eq!(last(&db, &out, "WheelValid_RL"), Some(0.0));
}

#[test]
fn ekf_can_be_the_primary() {
    let setup = setup_from(&config_text(
        &["FL"],
        "",
        "[estimator]\nprimary = \"ekf\"\n",
    ));
    assert_eq!(
        setup.pipeline().primary(),
        observer::estimators::EstimatorKind::Ekf
    );
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    steady(&mut p, &mut ecu, T0, 10, [80.0; 4]);
    assert!((p.vehicle_speed_mps().unwrap() - 20.0).abs() < 0.5);
}

/// Closed-loop ABS braking from the core's plant, sent through the DBC: the fuzzy observer
/// tracks the true speed within 0.5 m/s on dry asphalt.
#[test]
fn tracks_an_abs_stop_from_the_plant() {
    let setup = setup_from(&config_text(&["FL"], "", ""));
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    let mut plant = Plant::new(setup.config.vehicle, 30.0, &[Surface::DryAsphalt.into()]);
    let abs = BangBangAbs::default();
    let plant_dt = 0.001;
    let mut t = T0;
    let mut worst: f64 = 0.0;
    for cycle in 0..250 {
        for _ in 0..10 {
            let cmd = abs.command(plant.slip(0));
            plant.step(plant_dt, &[cmd]);
        }
        t += 10_000;
        let w = &plant.wheels[0];
        feed_all(
            &mut p,
            t,
            &[
                ecu.frame(
                    "BrakePressuresFront",
                    &[("BrakePressure_FL", w.brake_torque_nm / 20.0)],
                ),
                ecu.frame("VehicleAccel", &[("LongAccel", plant.accel_mps2())]),
                ecu.frame(
                    "WheelSpeedsFront",
                    &[("WheelSpeed_FL", w.wheel_speed_radps)],
                ),
            ],
        );
        let est = p.wheel_estimate(WheelName::FL).unwrap();
        if cycle >= 20 {
            worst = worst.max((est.speed_mps - plant.speed_mps).abs());
        }
    }
    assert!(plant.speed_mps < 20.0, "the plant braked");
    assert!(worst < 0.5, "worst speed error {worst} m/s");
}

/// The 0x300 and 0x303 frames of an output stream, decoded.
fn speed_and_slips(
    db: &dbc::Database,
    out: &[canbus::Frame],
) -> Vec<std::collections::BTreeMap<String, Option<f64>>> {
    out.iter()
        .filter(|f| f.id() == 0x300 || f.id() == 0x303)
        .map(|f| decode(db, f))
        .collect()
}

#[test]
fn vehicle_speed_carries_its_sigma_and_is_trusted_only_while_it_is_small() {
    let db = db();
    // Cruising on four free-rolling wheels, once it has seen them settle, the filter is sure
    // of the speed.
    let mut p = four_wheels().pipeline();
    let mut ecu = Ecu::new();
    let (_, out) = steady(&mut p, &mut ecu, T0, 200, [80.0; 4]);
    let sigma = last(&db, &out, "VehicleSpeedStdDev").unwrap();
    assert!(
        sigma.is_finite() && (0.0..=0.3).contains(&sigma),
        "σ = {sigma}"
    );
    assert_eq!(last(&db, &out, "VehicleSpeedValid"), Some(1.0));
    let sent = p.vehicle_speed().unwrap();
    assert!(sent.valid);
    assert!(
        (sent.stddev_mps.unwrap() - sigma).abs() <= 0.0005,
        "{sent:?}"
    );
    assert!(last(&db, &out, "Slip_FL").is_some());

    // The same drive with a bound no σ meets: speed and σ are still sent, never trusted, and
    // no slip is sent against them.
    let setup = setup_from(&config_text(
        &["FL", "FR", "RL", "RR"],
        "",
        "[estimator]\nvalid_max_stddev_mps = 1e-6\n",
    ));
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    let (_, out) = steady(&mut p, &mut ecu, T0, 50, [80.0; 4]);
    let frames = speed_and_slips(&db, &out);
    assert_eq!(frames.len(), 2 * 2 * 50);
    for values in frames {
        if values.contains_key("VehicleSpeed") {
            assert!(
                (values["VehicleSpeed"].unwrap() - 20.0).abs() < 0.5,
                "{values:?}"
            );
            assert!(values["VehicleSpeedStdDev"].unwrap().is_finite());
            assert_eq!(values["VehicleSpeedValid"], Some(0.0));
        } else {
            let slips = values.iter().filter(|(k, _)| k.starts_with("Slip_"));
            assert!(slips.clone().count() == 4, "{values:?}");
            assert!(slips.clone().all(|(_, v)| v.is_none()), "{values:?}");
        }
    }
    assert_eq!(p.vehicle_speed().map(|v| v.valid), Some(false));
    assert_eq!(p.counters().clamped_outputs, 0);
}

#[test]
fn a_stop_joined_braked_is_sent_but_not_trusted_at_first() {
    // Every wheel braked from its first frame: none rolls free, so nothing measures v; the
    // filter starts on the wheels as a lower bound, with a σ far above 0.3 m/s.
    let db = db();
    let mut p = four_wheels().pipeline();
    let mut ecu = Ecu::new();
    let mut t = T0;
    let mut out = Vec::new();
    for k in 0..5 {
        // Slipping wheels at 16 m/s on a body decelerating at 8 m/s².
        let omega = 64.0 - 3.2 * f64::from(k) * 0.01;
        out.extend(feed_all(&mut p, t, &ecu.cycle([omega; 4], [60.0; 4], -8.0)));
        t += 10_000;
    }
    let frames = speed_and_slips(&db, &out);
    assert!(!frames.is_empty());
    for values in frames {
        if values.contains_key("VehicleSpeed") {
            assert!(values["VehicleSpeed"].is_some(), "{values:?}");
            assert!(values["VehicleSpeedStdDev"].unwrap() > 0.3, "{values:?}");
            assert_eq!(values["VehicleSpeedValid"], Some(0.0));
        } else {
            let slips = values.iter().filter(|(k, _)| k.starts_with("Slip_"));
            assert!(slips.clone().count() == 4, "{values:?}");
            assert!(slips.clone().all(|(_, v)| v.is_none()), "{values:?}");
        }
    }
}

#[test]
fn median_fusion_sends_no_sigma() {
    let setup = setup_from(&config_text(
        &["FL", "FR", "RL", "RR"],
        "",
        "[estimator]\nfusion = \"median\"\n",
    ));
    let db = db();
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    let (_, out) = steady(&mut p, &mut ecu, T0, 5, [80.0; 4]);
    for values in speed_and_slips(&db, &out) {
        if values.contains_key("VehicleSpeed") {
            assert!(values["VehicleSpeed"].is_some());
            assert_eq!(values["VehicleSpeedStdDev"], None);
            assert_eq!(values["VehicleSpeedValid"], Some(1.0));
        }
    }
    // Each wheel observer's own slip, as before.
    for w in ["FL", "FR", "RL", "RR"] {
        assert!(last(&db, &out, &format!("Slip_{w}")).is_some());
    }
}

#[test]
fn a_sigma_above_the_signal_range_is_sent_as_its_top() {
    // No accelerometer and every wheel braked: nothing bounds v from above, so the filter's
    // σ grows without limit (its v is a random walk as fast as hard braking).
    let text = config_text(&["FL", "FR", "RL", "RR"], "", "").replace("[accel]\n", "");
    let db = db();
    let mut p = setup_from(&text).pipeline();
    let mut ecu = Ecu::new();
    let mut t = T0;
    let mut out = Vec::new();
    for _ in 0..12_000 {
        out = ecu
            .cycle([64.0; 4], [60.0; 4], 0.0)
            .iter()
            .filter(|f| f.id() != 0x1C0)
            .flat_map(|f| feed(&mut p, t, f))
            .collect();
        t += 10_000;
    }
    let sent = p.vehicle_speed().unwrap();
    assert!(sent.stddev_mps.unwrap() > 65.0, "{sent:?}");
    assert_eq!(last(&db, &out, "VehicleSpeedStdDev"), Some(65.0));
    assert_eq!(last(&db, &out, "VehicleSpeedValid"), Some(0.0));
    assert!(last(&db, &out, "VehicleSpeed").is_some());
}

/// A stop on four wheels whose accelerometer is mounted backwards: 1 s of cruising at 20 m/s,
/// then 8 m/s² with every wheel braked at 5 % slip. Returns (VehicleSpeed error while valid,
/// the time after the brake onset at which AccelFault first read 1).
fn reversed_accel_stop(config: &str) -> (f64, Option<f64>) {
    let setup = setup_from(config);
    let db = db();
    let mut p = setup.pipeline();
    let mut ecu = Ecu::new();
    let (mut v, mut t, dt) = (20.0f64, T0, 0.01);
    let (mut worst, mut flagged) = (0.0f64, None);
    for k in 0..250u32 {
        let braking = k >= 100;
        let a = if braking { -8.0 } else { 0.0 };
        v = (v + a * dt).max(0.0);
        let slip = if braking { 0.05 } else { 0.0 };
        // A live sensor's noise, read backwards.
        let noise = if k % 2 == 0 { 0.02 } else { -0.02 };
        let pressure = if braking { 50.0 } else { 0.0 };
        let frames = ecu.cycle([v * (1.0 - slip) / 0.25; 4], [pressure; 4], -(a + noise));
        let out = feed_all(&mut p, t, &frames);
        if let Some(valid) = last(&db, &out, "VehicleSpeedValid") {
            let speed = last(&db, &out, "VehicleSpeed").unwrap_or(f64::NAN);
            if valid == 1.0 {
                worst = worst.max((speed - v).abs());
            }
        }
        if braking && flagged.is_none() && last(&db, &out, "AccelFault") == Some(1.0) {
            flagged = Some(f64::from(k - 100) * dt);
        }
        t += 10_000;
    }
    (worst, flagged)
}

#[test]
fn a_backwards_accelerometer_is_flagged_and_a_declared_one_is_read_right() {
    let wheels = ["FL", "FR", "RL", "RR"];
    let (worst, flagged) = reversed_accel_stop(&config_text(&wheels, "", ""));
    let at = flagged.expect("AccelFault set");
    assert!(at <= 0.5, "flagged {at} s after the onset");
    assert!(worst <= 0.5, "{worst} m/s off while valid");
    // Declared in the config, the reading is turned round before anything uses it.
    let declared = config_text(&wheels, "", "").replace("[accel]\n", "[accel]\nscale = -1.0\n");
    let (worst, flagged) = reversed_accel_stop(&declared);
    assert_eq!(flagged, None);
    assert!(worst <= 0.5, "{worst} m/s off while valid");
}

#[test]
fn the_accelerometer_mounting_is_checked_on_load() {
    let wheels = ["FL"];
    for (keys, bad) in [
        ("scale = 0.0", "accel.scale"),
        ("scale = 3.0", "accel.scale"),
        ("offset_mps2 = 9.0", "accel.offset_mps2"),
    ] {
        let text = config_text(&wheels, "", "").replace("[accel]\n", &format!("[accel]\n{keys}\n"));
        let err = estimatord::Config::from_toml_str(&text, &systemd_dir().join("test.toml"))
            .expect_err(keys)
            .to_string();
        assert!(err.contains(bad), "{keys}: {err}");
    }
    let ok = config_text(&wheels, "", "")
        .replace("[accel]\n", "[accel]\nscale = -1.0\noffset_mps2 = 0.3\n");
    setup_from(&ok);
}

/// A wheel frame rejected after a gap still sends the speed as of now: carried over the gap
/// by the held deceleration with σ widened for every missed sample, never the speed from
/// before the gap (mc-5-0102 of `report montecarlo --realism`: 0.52 m/s off, flagged valid,
/// when the frame after a 50 ms gap failed its counter check under hard braking).
#[test]
fn a_rejected_frame_after_a_gap_sends_the_speed_now() {
    let db = db();
    let mut p = four_wheels().pipeline();
    let mut ecu = Ecu::new();
    let (r, decel) = (0.25, 4.0);
    let mut v = 25.0;
    let mut t = T0;
    let mut out = Vec::new();
    // Coasting down at 4 m/s² on free wheels until the filter trusts the speed.
    for k in 0..300 {
        v -= decel * 0.01;
        // A live sensor's least noise: a value repeated exactly looks stuck.
        let accel = -decel + if k % 2 == 0 { 0.01 } else { -0.01 };
        out = feed_all(&mut p, t, &ecu.cycle([v / r; 4], [0.0; 4], accel));
        t += 10_000;
    }
    assert_eq!(last(&db, &out, "VehicleSpeedValid"), Some(1.0));
    // 40 ms lost (the wheels not yet timed out), and the first frame after the gap fails
    // its checksum.
    for _ in 0..4 {
        v -= decel * 0.01;
        t += 10_000;
    }
    let rejected_before: u64 = p.counters().rejected.iter().sum();
    let mut data = ecu.payload(
        "WheelSpeedsFront",
        &[("WheelSpeed_FL", v / r), ("WheelSpeed_FR", v / r)],
        0,
    );
    data[7] ^= 0x01;
    let id = db.message_by_name("WheelSpeedsFront").unwrap().id();
    let front = canbus::Frame::standard(id as u16, &data).unwrap();
    let out = feed(&mut p, t - 10_000, &front);
    let rejected: u64 = p.counters().rejected.iter().sum();
    assert_eq!(rejected, rejected_before + 1, "the frame is rejected");
    let sent = last(&db, &out, "VehicleSpeed").unwrap();
    let valid = last(&db, &out, "VehicleSpeedValid") == Some(1.0);
    // 0.16 m/s below the speed before the gap; 0.08 m/s is half of that.
    assert!(valid, "sent {sent}, not valid");
    assert!((sent - v).abs() < 0.08, "sent {sent} against {v}");
}

/// An acceleration at its signal's full scale bounds the acceleration, it does not measure
/// it: a clipped sensor, or an ECU that parks the signal at a rail (a real Kona EV's ESP
/// reads +10.24 m/s² while it wakes). The filter carries on as through missed samples, and
/// the frames are counted, not rejected: the wheel speeds in other frames stay in use.
#[test]
fn an_acceleration_at_full_scale_is_not_integrated() {
    let db = db();
    let mut p = four_wheels().pipeline();
    let mut ecu = Ecu::new();
    let (r, decel, slip) = (0.25, 6.0, 0.05);
    let mut v = 25.0;
    let mut t = T0;
    // Cruising on free wheels until the filter knows the speed, then braked at 6 m/s² with
    // every wheel at 5 % slip: the wheels only bound v from below, and the accelerometer
    // carries v̂.
    let noise = |k: i32| if k % 2 == 0 { 0.01 } else { -0.01 };
    for k in 0..200 {
        feed_all(&mut p, t, &ecu.cycle([v / r; 4], [0.0; 4], noise(k)));
        t += 10_000;
    }
    let mut out = Vec::new();
    for k in 0..80 {
        v -= decel * 0.01;
        out = feed_all(
            &mut p,
            t,
            &ecu.cycle([v * (1.0 - slip) / r; 4], [40.0; 4], -decel + noise(k)),
        );
        t += 10_000;
    }
    assert_eq!(last(&db, &out, "VehicleSpeedValid"), Some(1.0));
    // 50 ms of the rail: vehicle.dbc's LongAccel ends at +30 m/s².
    let mut worst: f64 = 0.0;
    let mut valid = 0;
    for _ in 0..5 {
        v -= decel * 0.01;
        let out = feed_all(
            &mut p,
            t,
            &ecu.cycle([v * (1.0 - slip) / r; 4], [40.0; 4], 30.0),
        );
        t += 10_000;
        if last(&db, &out, "VehicleSpeedValid") == Some(1.0) {
            valid += 1;
            worst = worst.max((last(&db, &out, "VehicleSpeed").unwrap() - v).abs());
        }
    }
    // Integrated, +30 m/s² for 50 ms would carry v̂ up to 1.8 m/s high (the cross-checks
    // then flag it invalid: without the rule, none of these five is valid).
    assert!(worst < 0.05, "{worst} m/s off while valid");
    assert_eq!(valid, 5, "a held deceleration over 50 ms is still known");
    assert_eq!(p.counters().accel_full_scale, 5);
    assert_eq!(p.counters().rejected.iter().sum::<u64>(), 0);
}
