//! A real car's recording through the vehicle-level fusion (issue 16): comma2k19's example
//! drive, a 2017 Toyota RAV4, one minute at 29–73 km/h without braking, decoded with the car's
//! own opendbc DBC (`tests/data/comma2k19/`, see its README for the source and licences).
//!
//! The car's `KINEMATICS.ACCEL_X` reads with the opposite sign to the derivative of its speed.
//! Mapped as the DBC says, the accelerometer must be found out and left out, and VehicleSpeed
//! must never be 0.5 m/s off the car's own `SPEED` while valid; with the mounting declared
//! (scale −1), nothing is isolated and the estimate follows the car's speed.
//!
//! Run with `--nocapture` to see the figures the README quotes.

use std::path::PathBuf;

use canbus::candump::parse_line_frame;
use dbc::Database;
use observer::estimators::{AccelFault, Brake, FusionSettings, SpeedFusion};

/// Nominal rolling radius used to turn the car's wheel speeds (km/h) into rad/s; the fusion
/// multiplies it back, so its value does not matter.
const RADIUS_M: f64 = 0.33;

fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/comma2k19")
}

/// One decoded input, in log order.
enum Input {
    /// `KINEMATICS.ACCEL_X`, m/s².
    Accel(f64, f64),
    /// `WHEEL_SPEEDS`, FL FR RL RR, m/s.
    Wheels(f64, [f64; 4]),
    /// `SPEED.SPEED`, m/s (the car's own speed, the reference).
    Speed(f64),
    /// `BRAKE_MODULE.BRAKE_PRESSED`.
    Brake(bool),
}

fn decode() -> Vec<Input> {
    let dir = data_dir();
    let db = Database::from_path(&dir.join("toyota_new_mc_pt_generated.dbc")).expect("DBC");
    let log = std::fs::read_to_string(dir.join("rav4-2017-segment40.log")).expect("log");
    // opendbc declares raw ranges ([0|0], [0|65535]) for signed physical values: decode the
    // raw value and scale it, without the range check (issue 13).
    let value = |id: u32, name: &str, data: &[u8]| -> f64 {
        let s = db
            .message(id)
            .and_then(|m| m.signal(name))
            .unwrap_or_else(|| panic!("{name} in 0x{id:X}"));
        s.raw_to_physical(s.decode_raw(data).expect("decodes"))
    };
    let mut inputs = Vec::new();
    for line in log.lines() {
        let (ts, frame) = parse_line_frame(line.as_bytes()).expect("a candump line");
        let t = ts.as_micros() as f64 * 1e-6;
        let d = frame.data();
        inputs.push(match frame.id() {
            0x24 => Input::Accel(t, value(0x24, "ACCEL_X", d)),
            0xAA => Input::Wheels(
                t,
                ["FL", "FR", "RL", "RR"].map(|w| value(0xAA, &format!("WHEEL_SPEED_{w}"), d) / 3.6),
            ),
            0xB4 => Input::Speed(value(0xB4, "SPEED", d) / 3.6),
            0x224 => Input::Brake(value(0x224, "BRAKE_PRESSED", d) > 0.5),
            other => panic!("unexpected id 0x{other:X}"),
        });
    }
    inputs
}

/// The mean of the middle two of four wheel speeds: the comparison floor (issue 13).
fn wheel_median(speeds: [f64; 4]) -> f64 {
    let mut s = speeds;
    s.sort_by(f64::total_cmp);
    0.5 * (s[1] + s[2])
}

#[derive(Debug)]
struct Outcome {
    /// Against the car's `SPEED` (the speedometer's signal: it reads about 2 % above the
    /// wheels, see the README).
    rmse_vs_speed_mps: f64,
    /// Against the median of the four wheels, the comparison floor.
    rmse_vs_wheels_mps: f64,
    /// Largest |error| against the wheels' median while valid, where the wheels agree within
    /// 2 %.
    max_valid_error_mps: f64,
    valid_share: f64,
    /// Seconds from the start to the accelerometer's isolation, and why.
    accel_isolated: Option<(f64, AccelFault)>,
    wheel_isolated: bool,
    estimated_scale: Option<f64>,
    /// The accelerometer's verdict at the end.
    accel_at_end: Option<AccelFault>,
}

/// Runs the fusion over the drive with the accelerometer read as `scale · reading` (None: no
/// accelerometer), scored against the car's own speed at every wheel frame.
fn run(inputs: &[Input], accel_scale: Option<f64>) -> Outcome {
    let mut f = SpeedFusion::new(FusionSettings {
        wheel_radius_m: RADIUS_M,
        ..FusionSettings::default()
    });
    let (mut last_t, mut start) = (None::<f64>, None::<f64>);
    let (mut reference, mut brake) = (None, Brake::Unknown);
    let (mut sum2, mut n, mut valid, mut worst) = (0.0, 0u32, 0u32, 0.0f64);
    let mut wheel_sum2 = 0.0;
    let mut accel_isolated = None;
    let mut wheel_isolated = false;
    let mut advance = |f: &mut SpeedFusion, t: f64, accel: Option<f64>| {
        let dt = last_t.map_or(0.0, |l| (t - l).max(0.0));
        last_t = Some(t);
        f.predict(dt, accel);
    };
    for input in inputs {
        match *input {
            Input::Accel(t, a) => {
                if let Some(k) = accel_scale {
                    start.get_or_insert(t);
                    advance(&mut f, t, Some(k * a));
                }
            }
            Input::Wheels(t, speeds) => {
                start.get_or_insert(t);
                if accel_scale.is_none() {
                    advance(&mut f, t, None);
                }
                for (i, v) in speeds.iter().enumerate() {
                    f.update_wheel(i, v / RADIUS_M, brake);
                }
                let e = f.estimate();
                let faults = f.faults();
                if let (None, Some(fault)) = (accel_isolated, faults.accel) {
                    accel_isolated = Some((t - start.unwrap_or(t), fault));
                }
                wheel_isolated |= faults.wheels.iter().any(Option::is_some);
                if let Some(v) = reference {
                    let error: f64 = e.speed_mps - v;
                    let wheel_error = e.speed_mps - wheel_median(speeds);
                    sum2 += error * error;
                    wheel_sum2 += wheel_error * wheel_error;
                    n += 1;
                    // Where the wheels spread by more than 2 % (a tight turn, the front
                    // wheels' traction slip) their median is no reference for the body.
                    let (lo, hi) = speeds.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
                        (lo.min(v), hi.max(v))
                    });
                    let agree = hi - lo <= 0.02 * wheel_median(speeds);
                    if e.valid {
                        valid += 1;
                        if agree {
                            worst = worst.max(wheel_error.abs());
                        }
                    }
                }
            }
            Input::Speed(v) => reference = Some(v),
            Input::Brake(pressed) => {
                brake = if pressed {
                    Brake::Applied
                } else {
                    Brake::Released
                }
            }
        }
    }
    Outcome {
        rmse_vs_speed_mps: (sum2 / f64::from(n.max(1))).sqrt(),
        rmse_vs_wheels_mps: (wheel_sum2 / f64::from(n.max(1))).sqrt(),
        max_valid_error_mps: worst,
        valid_share: f64::from(valid) / f64::from(n.max(1)),
        accel_isolated,
        wheel_isolated,
        estimated_scale: f.accel_scale().map(|e| e.scale),
        accel_at_end: f.faults().accel,
    }
}

#[test]
fn a_reversed_accelerometer_on_a_real_car_is_found_out_and_left_out() {
    let inputs = decode();
    assert!(inputs.len() > 14_000, "{} frames", inputs.len());
    let as_mapped = run(&inputs, Some(1.0));
    let declared = run(&inputs, Some(-1.0));
    let without = run(&inputs, None);
    eprintln!("as the DBC says:        {as_mapped:?}");
    eprintln!("scale = -1 declared:    {declared:?}");
    eprintln!("without accelerometer:  {without:?}");

    // As the DBC says: the scale regression on the free-rolling wheels finds the sign.
    let (at_s, fault) = as_mapped
        .accel_isolated
        .expect("the reversed accelerometer isolated");
    assert_eq!(fault, AccelFault::Sign);
    assert!(at_s < 5.0, "isolated after {at_s} s");
    // Then the regression, −1 within its 3σ, says it is mounted backwards: used turned round.
    assert_eq!(
        as_mapped.accel_at_end,
        Some(AccelFault::Reversed),
        "{as_mapped:?}"
    );
    assert!(as_mapped.max_valid_error_mps <= 0.5, "{as_mapped:?}");
    assert!(!as_mapped.wheel_isolated, "four agreeing wheels are kept");

    // Declared: nothing isolated, and the speed follows the car's own.
    assert_eq!(declared.accel_isolated, None, "{declared:?}");
    assert_eq!(declared.accel_at_end, None);
    // Declared, its regressed scale is positive and inside the tolerance's 3σ.
    assert!(
        declared.estimated_scale.is_some_and(|k| k > 0.5),
        "{declared:?}"
    );
    assert!(!declared.wheel_isolated);
    assert!(declared.max_valid_error_mps <= 0.5, "{declared:?}");
    assert!(declared.rmse_vs_wheels_mps < 0.1, "{declared:?}");
    // The speedometer's signal reads 2 % high: even the wheels' median is 0.36 m/s off it.
    assert!(declared.rmse_vs_speed_mps < 0.4, "{declared:?}");
    assert!(declared.valid_share > 0.9, "{declared:?}");

    assert!(without.max_valid_error_mps <= 0.5, "{without:?}");
}
