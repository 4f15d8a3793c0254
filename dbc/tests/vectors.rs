//! cansend-style vectors for vehicle.dbc, in both directions.
//!
//! The bytes were worked out by hand from the layout in /work/notes/dbc-spec.md (little-endian
//! fields, two's complement for signed ones, counter in the high nibble of byte 6) and the
//! checksums with a bitwise CRC-8/SAE-J1850 written independently of the `crc` crate; they
//! were cross-checked once against cantools' encoder and are frozen here.

mod common;

use common::{builtin, cansend, to_cansend};
use dbc::{DecodeError, DlcError, E2eError, EncodeError};

struct Vector {
    frame: &'static str,
    counter: u8,
    values: &'static [(&'static str, f64)],
}

const VECTORS: &[Vector] = &[
    Vector {
        frame: "1A0#3930307500005053",
        counter: 5,
        values: &[("WheelSpeed_FL", 123.45), ("WheelSpeed_FR", 300.0)],
    },
    Vector {
        frame: "1A1#0000E8FD0000F07E",
        counter: 15,
        values: &[("WheelSpeed_RL", 0.0), ("WheelSpeed_RR", 650.0)],
    },
    Vector {
        frame: "1B0#9A100100000000FF",
        counter: 0,
        values: &[("BrakePressure_FL", 42.5), ("BrakePressure_FR", 0.01)],
    },
    Vector {
        frame: "1B1#0F27102700009094",
        counter: 9,
        values: &[("BrakePressure_RL", 99.99), ("BrakePressure_RR", 100.0)],
    },
    Vector {
        frame: "1C0#AED90000000000CC",
        counter: 0,
        values: &[("LongAccel", -9.81)],
    },
    Vector {
        frame: "1C0#307500000000109F",
        counter: 1,
        values: &[("LongAccel", 30.0)],
    },
    Vector {
        frame: "300#DA0A010000007086",
        counter: 7,
        values: &[("VehicleSpeed", 27.78), ("VehicleSpeedValid", 1.0)],
    },
    Vector {
        frame: "301#BE0ADD0A000020CE",
        counter: 2,
        values: &[("CornerSpeed_FL", 27.5), ("CornerSpeed_FR", 27.81)],
    },
    Vector {
        frame: "302#00006400000030F6",
        counter: 3,
        values: &[("CornerSpeed_RL", 0.0), ("CornerSpeed_RR", 1.0)],
    },
    Vector {
        frame: "303#832F03187C3EB09E",
        counter: 11,
        values: &[
            ("Slip_FL", -0.125),
            ("Slip_FR", 0.05),
            ("Slip_RL", -1.0),
            ("Slip_RR", 0.999),
        ],
    },
    Vector {
        frame: "304#710801010200E00D",
        counter: 14,
        values: &[
            ("EstimatorMode", 1.0),
            ("WheelValid_FL", 1.0),
            ("WheelValid_FR", 1.0),
            ("WheelValid_RL", 1.0),
            ("WheelValid_RR", 0.0),
            ("WheelSpeedTimeout_FL", 0.0),
            ("WheelSpeedTimeout_FR", 0.0),
            ("WheelSpeedTimeout_RL", 0.0),
            ("WheelSpeedTimeout_RR", 1.0),
            ("BrakePressureTimeout_FL", 0.0),
            ("BrakePressureTimeout_FR", 0.0),
            ("BrakePressureTimeout_RL", 0.0),
            ("BrakePressureTimeout_RR", 0.0),
            ("LongAccelTimeout", 1.0),
            ("RejectedFrames", 513.0),
        ],
    },
    Vector {
        frame: "310#E8031A04E7034055",
        counter: 4,
        values: &[
            ("LinearObserverSpeed", 10.0),
            ("NonlinearObserverSpeed", 10.5),
            ("EkfSpeed", 9.99),
        ],
    },
];

#[test]
fn vectors_decode_to_expected_physical_values() {
    let db = builtin();
    for v in VECTORS {
        let (id, data) = cansend(v.frame);
        let msg = db
            .message(id)
            .unwrap_or_else(|| panic!("{}: unknown id", v.frame));
        msg.check_len(&data).unwrap();
        assert_eq!(msg.check(&data), Ok(v.counter), "{}", v.frame);
        for (name, expected) in v.values {
            let got = msg.signal(name).unwrap().decode(&data).unwrap();
            assert!(
                (got - expected).abs() < 1e-9,
                "{}: {name} decoded {got}, expected {expected}",
                v.frame
            );
        }
    }
}

#[test]
fn vectors_encode_to_expected_bytes() {
    let db = builtin();
    for v in VECTORS {
        let (id, expected) = cansend(v.frame);
        let msg = db.message(id).unwrap();
        let mut data = [0u8; 8];
        for (name, value) in v.values {
            msg.signal(name).unwrap().encode(*value, &mut data).unwrap();
        }
        msg.protect(&mut data, v.counter).unwrap();
        assert_eq!(
            to_cansend(id, &data),
            to_cansend(id, &expected),
            "{}",
            v.frame
        );
    }
}

#[test]
fn every_vehicle_message_has_a_vector() {
    let db = builtin();
    for msg in db.messages() {
        let covered = VECTORS.iter().any(|v| cansend(v.frame).0 == msg.id());
        assert!(covered, "no vector for {}", msg.name());
    }
}

#[test]
fn decode_all_yields_every_signal_of_a_frame() {
    let db = builtin();
    let (id, data) = cansend("1A0#3930307500005053");
    let msg = db.message(id).unwrap();
    let decoded: Vec<(&str, f64)> = msg
        .decode_all(&data)
        .map(|(s, v)| (s.name(), v.unwrap()))
        .collect();
    assert_eq!(
        decoded,
        vec![
            ("WheelSpeed_FL", 123.45),
            ("WheelSpeed_FR", 300.0),
            ("WSF_AliveCounter", 5.0),
            ("WSF_Checksum", f64::from(0x53u8)),
        ]
    );
}

#[test]
fn sna_frames_decode_as_not_available() {
    let db = builtin();
    // WheelSpeed_FL = 0xFFFF, counter 1.
    let (id, data) = cansend("1A0#FFFF0000000010DE");
    let msg = db.message(id).unwrap();
    assert_eq!(msg.check(&data), Ok(1));
    let fl = msg.signal("WheelSpeed_FL").unwrap();
    assert_eq!(fl.decode(&data), Err(DecodeError::NotAvailable));
    assert_eq!(fl.decode_raw(&data), Ok(0xFFFF));
    assert_eq!(msg.signal("WheelSpeed_FR").unwrap().decode(&data), Ok(0.0));

    // LongAccel SNA is the most negative raw value, 0x8000, counter 2.
    let (id, data) = cansend("1C0#008000000000208C");
    let msg = db.message(id).unwrap();
    assert_eq!(msg.check(&data), Ok(2));
    let accel = msg.signal("LongAccel").unwrap();
    assert_eq!(accel.decode(&data), Err(DecodeError::NotAvailable));
    assert_eq!(accel.describe(0x8000), Some("SNA"));
}

#[test]
fn encode_not_available_writes_the_sna_pattern() {
    let db = builtin();
    let msg = db.message(0x1A0).unwrap();
    let mut data = [0u8; 8];
    msg.signal("WheelSpeed_FL")
        .unwrap()
        .encode_not_available(&mut data)
        .unwrap();
    msg.protect(&mut data, 1).unwrap();
    assert_eq!(to_cansend(0x1A0, &data), "1A0#FFFF0000000010DE");

    let mut data = [0u8; 8];
    let accel = db.message(0x1C0).unwrap();
    accel
        .signal("LongAccel")
        .unwrap()
        .encode_not_available(&mut data)
        .unwrap();
    accel.protect(&mut data, 2).unwrap();
    assert_eq!(to_cansend(0x1C0, &data), "1C0#008000000000208C");

    // A flag has no SNA value.
    let valid = db
        .message(0x300)
        .unwrap()
        .signal("VehicleSpeedValid")
        .unwrap();
    assert_eq!(
        valid.encode_not_available(&mut data),
        Err(EncodeError::NoNotAvailableValue)
    );
}

#[test]
fn out_of_range_values_are_rejected_both_ways() {
    let db = builtin();
    let msg = db.message(0x1A0).unwrap();
    let fl = msg.signal("WheelSpeed_FL").unwrap();
    // Raw 65001 = 650.01 rad/s, above the DBC's 650.
    let (_, data) = cansend("1A0#E9FD000000000000");
    match fl.decode(&data) {
        Err(DecodeError::OutOfRange { value, min, max }) => {
            assert!((value - 650.01).abs() < 1e-9);
            assert_eq!((min, max), (0.0, 650.0));
        }
        other => panic!("expected OutOfRange, got {other:?}"),
    }
    let mut out = [0u8; 8];
    assert!(matches!(
        fl.encode(650.01, &mut out),
        Err(EncodeError::OutOfRange { .. })
    ));
    assert!(matches!(
        fl.encode(-0.01, &mut out),
        Err(EncodeError::OutOfRange { .. })
    ));
    assert_eq!(fl.encode(f64::NAN, &mut out), Err(EncodeError::NotFinite));
    assert_eq!(
        fl.encode(f64::INFINITY, &mut out),
        Err(EncodeError::NotFinite)
    );
    assert_eq!(out, [0u8; 8], "failed encodes must not touch the buffer");

    let accel = db.message(0x1C0).unwrap().signal("LongAccel").unwrap();
    // Raw -30001 = 0x8ACF: below -30 m/s2.
    let (_, data) = cansend("1C0#CF8A000000000000");
    assert!(matches!(
        accel.decode(&data),
        Err(DecodeError::OutOfRange { .. })
    ));
    assert!(matches!(
        accel.encode(-30.1, &mut out),
        Err(EncodeError::OutOfRange { .. })
    ));

    // EstimatorMode 5 is not a defined mode (range 0..4).
    let mode = db.message(0x304).unwrap().signal("EstimatorMode").unwrap();
    let (_, data) = cansend("304#0500000000000000");
    assert!(matches!(
        mode.decode(&data),
        Err(DecodeError::OutOfRange { .. })
    ));
    assert_eq!(mode.describe(1), Some("Tracking"));
}

#[test]
fn wrong_dlc_and_short_data_are_reported() {
    let db = builtin();
    let msg = db.message(0x1A0).unwrap();
    let (_, data) = cansend("1A0#39303075000050");
    assert_eq!(
        msg.check_len(&data),
        Err(DlcError::WrongDlc {
            expected: 8,
            found: 7
        })
    );
    let (_, long) = cansend("1A0#393030750000505300");
    assert_eq!(
        msg.check_len(&long),
        Err(DlcError::WrongDlc {
            expected: 8,
            found: 9
        })
    );
    assert_eq!(
        msg.check(&data),
        Err(E2eError::ShortData {
            needed: 8,
            found: 7
        })
    );
    let fr = msg.signal("WheelSpeed_FR").unwrap();
    assert_eq!(
        fr.decode(&data[..3]),
        Err(DecodeError::ShortData {
            needed: 4,
            found: 3
        })
    );
    let mut short = [0u8; 3];
    assert_eq!(
        fr.encode(1.0, &mut short),
        Err(EncodeError::ShortData {
            needed: 4,
            found: 3
        })
    );
    assert_eq!(
        fr.decode(&[]),
        Err(DecodeError::ShortData {
            needed: 4,
            found: 0
        })
    );
}

#[test]
fn bad_checksum_is_detected_for_every_corrupted_bit() {
    let db = builtin();
    let (id, good) = cansend("1A0#3930307500005053");
    let msg = db.message(id).unwrap();
    for byte in 0..8 {
        for bit in 0..8 {
            let mut bad = good.clone();
            bad[byte] ^= 1 << bit;
            match msg.check(&bad) {
                Err(E2eError::BadChecksum { expected, found }) => {
                    assert_ne!(expected, found);
                }
                other => panic!("flip byte {byte} bit {bit}: expected BadChecksum, got {other:?}"),
            }
        }
    }
    // The same payload under another id fails: the id is part of the CRC.
    let rear = db.message(0x1A1).unwrap();
    assert!(matches!(
        rear.check(&good),
        Err(E2eError::BadChecksum { .. })
    ));
}

#[test]
fn bad_checksum_reports_expected_and_found() {
    let db = builtin();
    let (id, mut data) = cansend("1A0#3930307500005053");
    data[7] = 0x00;
    assert_eq!(
        db.message(id).unwrap().check(&data),
        Err(E2eError::BadChecksum {
            expected: 0x53,
            found: 0x00
        })
    );
}

#[test]
fn protect_wraps_the_counter_to_its_width() {
    let db = builtin();
    let msg = db.message(0x1A0).unwrap();
    let e2e = msg.e2e().unwrap();
    assert_eq!(e2e.counter_modulus(), 16);
    assert_eq!(e2e.next_counter(15), 0);
    assert_eq!(e2e.next_counter(3), 4);
    let mut data = [0u8; 8];
    msg.protect(&mut data, 16 + 5).unwrap();
    assert_eq!(msg.check(&data), Ok(5));
}

#[test]
fn encoding_leaves_other_signals_alone() {
    let db = builtin();
    let (id, mut data) = cansend("303#832F03187C3EB09E");
    let msg = db.message(id).unwrap();
    msg.signal("Slip_FR")
        .unwrap()
        .encode(-0.5, &mut data)
        .unwrap();
    assert_eq!(msg.signal("Slip_FL").unwrap().decode(&data), Ok(-0.125));
    assert_eq!(msg.signal("Slip_FR").unwrap().decode(&data), Ok(-0.5));
    assert_eq!(msg.signal("Slip_RL").unwrap().decode(&data), Ok(-1.0));
    assert_eq!(msg.signal("Slip_RR").unwrap().decode(&data), Ok(0.999));
    // The checksum no longer matches until the frame is protected again.
    assert!(msg.check(&data).is_err());
    msg.protect(&mut data, 11).unwrap();
    assert_eq!(msg.check(&data), Ok(11));
}
