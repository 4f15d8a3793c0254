//! candump -L line parse and format, one line each.
#![allow(missing_docs)]

use std::hint::black_box;

use canbus::{Frame, Timestamp, format_line, parse_line};
use criterion::{Criterion, criterion_group, criterion_main};

const LINE: &[u8] = b"(1718031234.567890) vcan0 1A0#0102030405060708\n";

fn bench(c: &mut Criterion) {
    c.bench_function("candump_parse_line", |b| {
        b.iter(|| parse_line(black_box(LINE)))
    });
    let frame = Frame::standard(0x1A0, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap_or_else(|e| panic!("{e}"));
    let ts = Timestamp::from_micros(1_718_031_234_567_890);
    let mut out = Vec::with_capacity(128);
    c.bench_function("candump_format_line", |b| {
        b.iter(|| {
            out.clear();
            format_line(
                &mut out,
                black_box(ts),
                black_box("vcan0"),
                black_box(&frame),
            );
            black_box(out.len())
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
