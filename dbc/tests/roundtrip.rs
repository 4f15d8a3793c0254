//! Property tests: every signal of vehicle.dbc round-trips over its physical range, and
//! the bit layout agrees with a naive bit-by-bit reference for any position and order.

mod common;

use common::builtin;
use dbc::{BitLayout, ByteOrder, Database, Signal};
use proptest::prelude::*;

/// Raw integer bounds of what `encode` accepts, from the physical range and the factor.
fn raw_bounds(s: &Signal) -> (i64, i64) {
    let (lo, hi) = s.encodable_range();
    let a = ((lo - s.offset()) / s.factor()).round() as i64;
    let b = ((hi - s.offset()) / s.factor()).round() as i64;
    (a.min(b), a.max(b))
}

fn check_signal(db: &Database, msg_id: u32, s: &Signal, raw: i64, background: [u8; 8]) {
    let msg = db.message(msg_id).unwrap();
    let mask = s.layout().mask();
    if s.not_available_raw() == Some((raw as u64) & mask) {
        return;
    }
    let value = raw as f64 * s.factor() + s.offset();
    let mut data = background;
    s.encode(value, &mut data)
        .unwrap_or_else(|e| panic!("{}: encode {value}: {e}", s.name()));
    let back = s.decode(&data).unwrap();
    assert!(
        (back - value).abs() <= s.factor().abs() * 1e-6,
        "{}: {value} came back as {back}",
        s.name()
    );
    assert_eq!(s.decode_raw(&data).unwrap(), (raw as u64) & mask);
    // Every other signal kept its bits.
    for other in msg.signals().iter().filter(|o| o.name() != s.name()) {
        assert_eq!(
            other.decode_raw(&data),
            other.decode_raw(&background),
            "encoding {} disturbed {}",
            s.name(),
            other.name()
        );
    }
}

#[test]
fn every_signal_round_trips_at_its_range_ends() {
    let db = builtin();
    let mut count = 0;
    for msg in db.messages() {
        for s in msg.signals() {
            let (lo, hi) = raw_bounds(s);
            for raw in [lo, lo + 1, (lo + hi) / 2, hi - 1, hi] {
                check_signal(db, msg.id(), s, raw, [0xA5; 8]);
            }
            count += 1;
        }
    }
    assert_eq!(
        count, 65,
        "signal count of vehicle.dbc changed: update this test"
    );
}

proptest! {
    #[test]
    fn every_signal_round_trips_over_its_physical_range(
        pick in any::<u64>(),
        background in any::<[u8; 8]>(),
    ) {
        let db = builtin();
        for msg in db.messages() {
            for s in msg.signals() {
                let (lo, hi) = raw_bounds(s);
                let span = (hi - lo) as u64 + 1;
                let raw = lo + (pick % span) as i64;
                check_signal(db, msg.id(), s, raw, background);
            }
        }
    }

    #[test]
    fn e2e_round_trips_and_catches_single_byte_corruption(
        payload in any::<[u8; 8]>(),
        counter in 0u8..16,
        which in 0usize..8,
        flip in 1u8..=255,
    ) {
        let db = builtin();
        for msg in db.messages() {
            let mut data = payload;
            msg.protect(&mut data, counter).unwrap();
            prop_assert_eq!(msg.check(&data), Ok(counter));
            data[which] ^= flip;
            // CRC-8 detects every error burst of up to 8 bits.
            prop_assert!(msg.check(&data).is_err());
        }
    }

    /// Both code paths (one 64-bit word for fields in bytes 0..8 of a long enough buffer, a
    /// byte span otherwise) against the reference, in a 16-byte (CAN FD sized) frame.
    #[test]
    fn layout_matches_a_naive_bit_reference(
        start in 0u64..128,
        len in 1u64..=64,
        motorola in any::<bool>(),
        raw in any::<u64>(),
        background in any::<[u8; 16]>(),
    ) {
        let order = if motorola { ByteOrder::Motorola } else { ByteOrder::Intel };
        let positions = naive_positions(start, len, motorola);
        let Ok(layout) = BitLayout::new(start, len, order, 16) else {
            // Only layouts that really leave the frame are refused.
            prop_assert!(positions.iter().any(|&p| p >= 128));
            return Ok(());
        };
        prop_assert!(positions.iter().all(|&p| p < 128));
        let needed = layout.bytes_needed();
        prop_assert_eq!(needed as u64, positions.iter().max().unwrap() / 8 + 1);
        let raw = raw & layout.mask();
        // Reference: bit i of the value (LSB = 0) sits at frame bit positions[i], where
        // frame bit b is bit b % 8 of byte b / 8.
        let mut expected = background;
        for (i, &p) in positions.iter().enumerate() {
            let bit = (raw >> i) & 1;
            let (byte, b) = ((p / 8) as usize, p % 8);
            expected[byte] = (expected[byte] & !(1 << b)) | ((bit as u8) << b);
        }
        for buf_len in [16, needed] {
            let mut data = background;
            let buf = &mut data[..buf_len];
            layout.insert(raw, buf).unwrap();
            prop_assert_eq!(&buf[..], &expected[..buf_len]);
            prop_assert_eq!(layout.extract(buf), Some(raw));
            prop_assert_eq!(layout.extract(&buf[..needed - 1]), None);
        }
    }
}

/// Frame bit positions (byte * 8 + bit-in-byte) of value bits LSB first, walked one bit at
/// a time the way the DBC format describes it.
fn naive_positions(start: u64, len: u64, motorola: bool) -> Vec<u64> {
    if !motorola {
        return (start..start + len).collect();
    }
    // Motorola: start is the MSB; moving towards the LSB goes down within a byte and from
    // bit 0 of byte n to bit 7 of byte n + 1.
    let mut msb_first = Vec::new();
    let mut p = start;
    for _ in 0..len {
        msb_first.push(p);
        p = if p % 8 == 0 { p + 15 } else { p - 1 };
    }
    msb_first.reverse();
    msb_first
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Truncated or corrupted DBC text is an error or a database, never a panic.
    #[test]
    fn mangled_dbc_text_never_panics(
        cut in 0usize..dbc::VEHICLE_DBC.len(),
        at in 0usize..dbc::VEHICLE_DBC.len(),
        junk in "[ -~\n]{0,8}",
    ) {
        let text = dbc::VEHICLE_DBC;
        let truncated = text.get(..cut).unwrap_or(text);
        let _ = Database::parse(truncated);
        let (a, b) = text.split_at(at);
        let spliced = format!("{a}{junk}{b}");
        let _ = Database::parse(&spliced);
    }
}
