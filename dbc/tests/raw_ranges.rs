//! opendbc writes raw integer ranges (`[0|65535]`) for scaled, offset signals. Read as
//! physical, such a range rejects valid values (issue 13: every negative acceleration of a
//! RAV4 was rejected while `check` said ok); it is taken as the field's physical range.

use dbc::Database;

/// The 2017 RAV4's `KINEMATICS` as opendbc declares it (tests/data/comma2k19), plus signals
/// whose ranges are physical and must be left alone.
const DBC: &str = r#"VERSION ""
BS_:
BU_: XXX
BO_ 36 KINEMATICS: 8 XXX
 SG_ ACCEL_X : 17|10@0+ (0.03589,-18.375) [0|65535] "m/s^2" XXX
 SG_ SIGNED_RAW : 39|8@0- (0.5,0) [-128|127] "" XXX
 SG_ PHYSICAL : 47|8@0+ (0.5,-10) [-10|100] "" XXX
 SG_ UNSCALED : 55|8@0+ (1,0) [0|255] "" XXX
"#;

fn db() -> Database {
    Database::parse(DBC).expect("parses")
}

#[test]
fn a_raw_range_on_a_scaled_signal_becomes_the_physical_range_of_the_field() {
    let db = db();
    let m = db.message(36).unwrap();
    let accel = m.signal("ACCEL_X").unwrap();
    assert!(accel.range_derived());
    // 10 bits: raw 0..=1023, so −18.375 ..= 1023·0.03589 − 18.375.
    assert!((accel.min() - -18.375).abs() < 1e-12);
    assert!((accel.max() - (1023.0 * 0.03589 - 18.375)).abs() < 1e-9);
    // Raw 256 is −9.187 m/s²: a hard stop, which the declared range would have refused.
    let mut data = [0u8; 8];
    accel.encode_raw(256, &mut data).unwrap();
    let v = accel
        .decode(&data)
        .expect("a negative acceleration decodes");
    assert!((v - (256.0 * 0.03589 - 18.375)).abs() < 1e-9, "{v}");

    let signed = m.signal("SIGNED_RAW").unwrap();
    assert!(signed.range_derived(), "a signed raw range is raw too");
    assert_eq!((signed.min(), signed.max()), (-64.0, 63.5));
}

#[test]
fn physical_ranges_and_unscaled_signals_are_left_alone() {
    let db = db();
    let m = db.message(36).unwrap();
    for name in ["PHYSICAL", "UNSCALED"] {
        let s = m.signal(name).unwrap();
        assert!(!s.range_derived(), "{name}");
    }
    assert_eq!(m.signal("PHYSICAL").unwrap().max(), 100.0);
}

#[test]
fn a_range_can_be_overridden_or_switched_off() {
    let db = db();
    let mut s = db.message(36).unwrap().signal("PHYSICAL").unwrap().clone();
    let mut data = [0u8; 8];
    s.encode_raw(250, &mut data).unwrap(); // 115, above the DBC's 100
    assert!(s.decode(&data).is_err());
    s.set_range(None, Some(120.0));
    assert_eq!(s.decode(&data).unwrap(), 115.0);
    assert_eq!(s.min(), -10.0, "the bound left out keeps the DBC's");
    s.set_range(None, Some(50.0));
    assert!(s.decode(&data).is_err());
    s.disable_range_check();
    assert_eq!(s.decode(&data).unwrap(), 115.0);
}

/// Hyundai's `ESP12.LONG_ACCEL` (opendbc `hyundai_can.dbc`): 11 bits of 0.01 m/s², offset
/// −10.23, declared [-10.23|10.24] (the field's whole range).
const ESP12: &str = r#"VERSION ""
BS_:
BU_: ESC
BO_ 544 ESP12: 8 ESC
 SG_ LONG_ACCEL : 13|11@1+ (0.01,-10.23) [-10.23|10.24] "m/s^2" ESC
 SG_ NARROW : 40|8@1+ (0.5,0) [10|100] "" ESC
"#;

#[test]
fn full_scale_is_either_end_of_what_a_signal_can_carry() {
    let db = Database::parse(ESP12).expect("parses");
    let m = db.message(544).unwrap();
    let accel = m.signal("LONG_ACCEL").unwrap();
    // Raw 0x7FF and raw 0, as the real Kona EV sends while its ESP wakes.
    for raw in [0x7FFu64, 0] {
        let mut data = [0u8; 8];
        accel.encode_raw(raw, &mut data).unwrap();
        let v = accel.decode(&data).unwrap();
        assert!(accel.at_full_scale(v), "raw {raw:#x} = {v} m/s²");
    }
    for v in [0.91, -10.22, 10.23, 0.0] {
        assert!(!accel.at_full_scale(v), "{v} m/s² is a measurement");
    }
    // A declared range inside the field: its ends, not the field's.
    let narrow = m.signal("NARROW").unwrap();
    assert!(narrow.at_full_scale(10.0) && narrow.at_full_scale(100.0));
    assert!(!narrow.at_full_scale(10.5) && !narrow.at_full_scale(127.5));
}

#[test]
fn full_scale_skips_the_not_available_value() {
    // vehicle.dbc's LongAccel: signed 16 bits of 0.001 m/s², SNA the most negative raw
    // value. With its range check off, the field's ends are its full scale; the SNA end
    // never decodes, so the raw value next to it is the rail.
    let mut db = Database::builtin().unwrap();
    let r = db.find_signal("LongAccel").unwrap();
    let s = db.signal_mut(r).unwrap();
    assert!(
        s.at_full_scale(30.0) && s.at_full_scale(-30.0),
        "the declared range's ends"
    );
    assert!(!s.at_full_scale(29.99));
    s.disable_range_check();
    assert!(s.at_full_scale(32.767));
    assert!(
        s.at_full_scale(-32.767),
        "-32.768 is SNA: -32.767 is the rail"
    );
    assert!(!s.at_full_scale(30.0));
}
