//! Hot path of the daemon per frame: look up the message, check DLC and E2E, track the
//! counter, decode its signals; and build one output frame (encode + protect).
//! Run: `cargo bench -p dbc --bench codec`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use dbc::{CounterTracker, Database, E2e, Message, P1DataIdMode, Profile};

/// Decodes one input frame the way the daemon does; returns the sum so nothing is elided.
fn decode_frame(db: &Database, tracker: &mut CounterTracker, id: u32, data: &[u8]) -> f64 {
    let Some(msg) = db.message(id) else {
        return f64::NAN;
    };
    if msg.check_len(data).is_err() {
        return f64::NAN;
    }
    let Ok(counter) = msg.check(data) else {
        return f64::NAN;
    };
    black_box(tracker.observe(counter));
    let mut sum = 0.0;
    // The two wheel speeds (the E2E fields are checked above, not decoded as values).
    for s in msg.signals().iter().take(2) {
        sum += s.decode(data).unwrap_or(f64::NAN);
    }
    sum
}

fn encode_frame(msg: &Message, speed_mps: f64, counter: u8) -> [u8; 8] {
    let mut data = [0u8; 8];
    let signals = msg.signals();
    if let (Some(speed), Some(valid)) = (signals.first(), signals.get(1)) {
        let _ = speed.encode(speed_mps, &mut data);
        let _ = valid.encode(1.0, &mut data);
    }
    let _ = msg.protect(&mut data, counter);
    data
}

fn bench(c: &mut Criterion) {
    let Ok(db) = Database::builtin() else {
        panic!("vehicle.dbc must parse");
    };
    let Some(out_msg) = db.message(0x300) else {
        panic!("VehicleSpeedEstimate missing");
    };
    // 1A0#3930307500005053: WheelSpeed_FL 123.45, WheelSpeed_FR 300.00, counter 5.
    let input = [0x39, 0x30, 0x30, 0x75, 0x00, 0x00, 0x50, 0x53];
    let mut tracker = CounterTracker::new(16);

    c.bench_function("decode_frame_0x1A0", |b| {
        b.iter(|| {
            tracker.reset();
            decode_frame(&db, &mut tracker, black_box(0x1A0), black_box(&input))
        });
    });
    c.bench_function("encode_frame_0x300", |b| {
        b.iter(|| encode_frame(out_msg, black_box(27.78), black_box(7)));
    });
    let Some(in_msg) = db.message(0x1A0) else {
        panic!("WheelSpeedsFront missing");
    };
    c.bench_function("e2e_check_0x1A0", |b| {
        b.iter(|| in_msg.check(black_box(&input)));
    });
    // The other profiles on the same frame and layout (vehicle.dbc's counter and checksum).
    let layouts = (
        in_msg.signal("WSF_AliveCounter"),
        in_msg.signal("WSF_Checksum"),
    );
    let (Some(counter), Some(checksum)) = layouts else {
        panic!("WheelSpeedsFront E2E signals missing");
    };
    let profiles = [
        ("toyota", Profile::Toyota),
        (
            "vw_mqb",
            Profile::VwMqb {
                data_ids: Some([0x5A; 16]),
            },
        ),
        (
            "autosar_p1",
            Profile::AutosarP1 {
                data_id: 0x123,
                mode: P1DataIdMode::Both,
            },
        ),
    ];
    for (name, profile) in profiles {
        let Ok(e) = E2e::with_profile(profile, Some(counter), checksum) else {
            panic!("{name} fits WheelSpeedsFront");
        };
        let mut data = input;
        let _ = e.protect(0x1A0, &mut data, 5);
        c.bench_function(&format!("e2e_check_{name}"), |b| {
            b.iter(|| e.check(black_box(0x1A0), black_box(&data)));
        });
    }
    // A nibble-wise profile (Honda) on a Honda-style 4-bit checksum and 2-bit counter.
    let honda = Database::parse(
        "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: X\n\nBO_ 464 WHEEL_SPEEDS: 8 X\n \
         SG_ CHECKSUM : 59|4@0+ (1,0) [0|15] \"\" X\n SG_ COUNTER : 61|2@0+ (1,0) [0|3] \"\" X\n",
    );
    let Ok(honda) = honda else {
        panic!("Honda test DBC must parse");
    };
    let Some(hm) = honda.message(464) else {
        panic!("WHEEL_SPEEDS missing");
    };
    let Ok(he) = hm.e2e_profile(Profile::Honda, Some("COUNTER"), "CHECKSUM") else {
        panic!("Honda profile fits");
    };
    // 1D0#06400C5C00000003: a real 2016 Civic frame (`tests/data/civic-2016-hack/`).
    let honda_frame = [0x06, 0x40, 0x0C, 0x5C, 0x00, 0x00, 0x00, 0x03];
    c.bench_function("e2e_check_honda", |b| {
        b.iter(|| he.check(black_box(464), black_box(&honda_frame)));
    });
    c.bench_function("decode_plus_encode", |b| {
        b.iter(|| {
            tracker.reset();
            let v = decode_frame(&db, &mut tracker, black_box(0x1A0), black_box(&input));
            encode_frame(out_msg, black_box(v * 0.05), black_box(7))
        });
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
