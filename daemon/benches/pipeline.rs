//! The sans-IO pipeline per input frame: E2E check, decode, estimator steps, fusion, encode
//! and protect of the outputs. A 10 ms cycle of the example config is 5 input frames (2 wheel
//! speed, 2 pressure, 1 acceleration) and 8 output frames.
//!
//! `cargo bench -p estimatord --bench pipeline`

use std::hint::black_box;
use std::path::Path;

use canbus::{Frame, Timestamp};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use dbc::Database;
use estimatord::{Config, Setup};

fn setup(comparison: bool) -> Setup {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../systemd/estimatord.toml");
    let mut text = std::fs::read_to_string(&path).unwrap();
    if comparison {
        text = text.replace("# comparison = false", "comparison = true");
    }
    Setup::from_config(Config::from_toml_str(&text, &path).unwrap()).unwrap()
}

/// `cycles` cycles of a braking-like input, counters running, 10 ms apart.
fn input(cycles: usize) -> Vec<(Timestamp, Frame)> {
    let db = Database::builtin().unwrap();
    let mut counter = 0u8;
    let mut out = Vec::new();
    for k in 0..cycles {
        let t = Timestamp::from_micros(1_700_000_000_000_000 + 10_000 * k as u64);
        let omega = 120.0 - 0.03 * k as f64;
        let pressure = if k % 7 < 4 { 60.0 } else { 20.0 };
        for (id, values) in [
            (
                0x1B0u32,
                [
                    ("BrakePressure_FL", pressure),
                    ("BrakePressure_FR", pressure),
                ],
            ),
            (
                0x1B1,
                [
                    ("BrakePressure_RL", pressure),
                    ("BrakePressure_RR", pressure),
                ],
            ),
            (0x1C0, [("LongAccel", -8.0), ("LongAccel", -8.0)]),
            (
                0x1A0,
                [("WheelSpeed_FL", omega), ("WheelSpeed_FR", omega + 0.3)],
            ),
            (
                0x1A1,
                [("WheelSpeed_RL", omega - 0.2), ("WheelSpeed_RR", omega)],
            ),
        ] {
            let m = db.message(id).unwrap();
            let mut data = [0u8; 8];
            for (name, v) in values {
                m.signal(name).unwrap().encode(v, &mut data).unwrap();
            }
            m.protect(&mut data, counter).unwrap();
            out.push((t, Frame::standard(id as u16, &data).unwrap()));
        }
        counter = (counter + 1) % 16;
    }
    out
}

fn bench(c: &mut Criterion) {
    // 16 cycles: the alive counters wrap cleanly when the input repeats.
    let frames = input(1600);
    let mut group = c.benchmark_group("pipeline");
    group.throughput(Throughput::Elements(frames.len() as u64));
    for (name, comparison) in [
        ("on_frame/fuzzy", false),
        ("on_frame/fuzzy+comparison", true),
    ] {
        let setup = setup(comparison);
        let mut pipeline = setup.pipeline();
        let mut sink = Vec::with_capacity(16);
        let mut offset = 0u64;
        group.bench_function(name, |b| {
            b.iter(|| {
                // Time moves on between iterations so nothing times out or repeats.
                for (t, f) in &frames {
                    let t = t.saturating_add_micros(offset);
                    pipeline.on_frame(t, black_box(f), &mut |out| sink.push(out));
                    sink.clear();
                }
                offset += 16_000_000;
            });
        });
        assert_eq!(
            pipeline.counters().rejected_total(),
            0,
            "bench input was rejected"
        );
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
