//! The daemon's sans-IO `Pipeline::on_frame` (and `on_tick`) on arbitrary frame sequences, built
//! with the shipped config (systemd/estimatord.toml, its gains and the built-in DBC).
//!
//! Each 12-byte record of the input is one event. Most records target one of the DBC's
//! messages and, when asked, carry a correct E2E counter and checksum (computed here), so the
//! fuzzer gets past the checksum into the estimators; others are raw frames with any id. Time
//! moves forward by small or large steps, or backwards. Every output frame must be a DBC
//! message of its size with a valid checksum whose signals decode to finite values, and the
//! pipeline's own estimates must be finite.
#![no_main]

use std::path::PathBuf;
use std::sync::LazyLock;

use canbus::{Frame, Timestamp};
use estimatord::{Config, Setup, WheelName};
use libfuzzer_sys::fuzz_target;

static SETUP: LazyLock<Setup> = LazyLock::new(|| {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../systemd/estimatord.toml");
    let text = std::fs::read_to_string(&path).expect("read systemd/estimatord.toml");
    let config = Config::from_toml_str(&text, &path).expect("example config");
    Setup::from_config(config).expect("example setup")
});

const RECORD: usize = 12;
const EPOCH_US: u64 = 1_700_000_000_000_000;

fuzz_target!(|input: &[u8]| {
    let setup = &*SETUP;
    let db = &setup.database;
    let messages = db.messages();
    let mut pipeline = setup.pipeline();
    let mut t_us = EPOCH_US;
    let mut fed = 0u64;
    let mut outputs: Vec<Frame> = Vec::new();

    for rec in input.chunks_exact(RECORD) {
        let [op, dt, counter, dlc, d0, d1, d2, d3, d4, d5, d6, d7] = rec else {
            unreachable!("chunks_exact");
        };
        let mut data = [*d0, *d1, *d2, *d3, *d4, *d5, *d6, *d7];
        // Time: bits 5..7 of op pick the step.
        t_us = match op >> 5 {
            0..=3 => t_us.saturating_add(u64::from(*dt) * 100), // 0..25.5 ms
            4 => t_us.saturating_add(u64::from(*dt) * 1_000),   // 0..255 ms
            5 => t_us.saturating_add(u64::from(*dt) * 1_000_000), // up to 255 s
            6 => t_us.saturating_sub(u64::from(*dt) * 1_000),   // backwards
            _ => u64::from_le_bytes([*dt, *counter, *dlc, *d0, 0, 0, 0, 0]) << 24, // anywhere
        };
        let now = Timestamp::from_micros(t_us);
        if op & 0x1F == 0x1F {
            pipeline.on_tick(now, &mut |f| outputs.push(f));
            continue;
        }
        let frame = if op & 0x10 == 0 && !messages.is_empty() {
            // A DBC message of its own size, E2E-protected when bit 3 is set.
            let m = &messages[usize::from(op & 0x07) % messages.len()];
            let size = m.size().min(8);
            let payload = &mut data[..size];
            if op & 0x08 != 0 {
                let _ = m.protect(payload, counter & 0x0F);
            }
            let id = m.id();
            if id & 0x8000_0000 != 0 {
                Frame::extended(id & 0x1FFF_FFFF, payload)
            } else {
                Frame::standard(id as u16, payload)
            }
        } else {
            // A raw frame: any standard or extended id, any length.
            let len = usize::from(dlc % 9);
            let raw = u32::from_le_bytes([*counter, *dt, *dlc, 0]);
            if op & 0x08 != 0 {
                Frame::extended(raw & 0x1FFF_FFFF, &data[..len])
            } else {
                Frame::standard((raw & 0x7FF) as u16, &data[..len])
            }
        };
        let Ok(frame) = frame else {
            continue;
        };
        pipeline.on_frame(now, &frame, &mut |f| outputs.push(f));
        fed += 1;
    }
    assert_eq!(
        pipeline.counters().frames_in,
        fed,
        "frames_in counts every frame fed"
    );

    for f in &outputs {
        let m = db
            .message(f.id())
            .unwrap_or_else(|| panic!("output id {:#x} is not in the DBC", f.id()));
        assert_eq!(f.len(), m.size(), "{} DLC", m.name());
        if let Err(e) = m.check(f.data()) {
            panic!("{}: output fails its own E2E check: {e}", m.name());
        }
        for s in m.signals() {
            match s.decode(f.data()) {
                Ok(v) => assert!(v.is_finite(), "{} {} = {v}", m.name(), s.name()),
                Err(dbc::DecodeError::NotAvailable) => {}
                Err(e) => panic!("{} {}: {e}", m.name(), s.name()),
            }
        }
    }
    if let Some(v) = pipeline.vehicle_speed_mps() {
        assert!(v.is_finite(), "vehicle speed {v}");
    }
    for w in WheelName::ALL {
        if let Some(e) = pipeline.wheel_estimate(w) {
            assert!(e.speed_mps.is_finite() && e.slip.is_finite(), "{w}: {e:?}");
        }
    }
});
