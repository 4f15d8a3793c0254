//! candump -L: one line parsed, one line formatted, and LogSource/LogSink
//! throughput on an in-memory log (frames/s through the replay transport).
#![allow(missing_docs)]

use std::hint::black_box;

use canbus::candump::parse_line_frame;
use canbus::transport::{FrameSink, FrameSource, LogSink, LogSource};
use canbus::{Frame, LineFormatter, Timestamp, format_line, parse_line};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

const LINE: &[u8] = b"(1718031234.567890) vcan0 1A0#0102030405060708\n";
const LOG_LINES: u64 = 100_000;

fn frame() -> Frame {
    Frame::standard(0x1A0, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap_or_else(|e| panic!("{e}"))
}

fn per_line(c: &mut Criterion) {
    c.bench_function("candump_parse_line", |b| {
        b.iter(|| parse_line(black_box(LINE)))
    });
    // What a replay parses: the frame and its time, no interface name.
    c.bench_function("candump_parse_line_frame", |b| {
        b.iter(|| parse_line_frame(black_box(LINE)))
    });
    let frame = frame();
    let ts = Timestamp::from_micros(1_718_031_234_567_890);
    let mut out = Vec::with_capacity(128);
    // An output set: four lines with one timestamp, the prefix formatted once.
    let mut formatter = LineFormatter::new("vcan0");
    c.bench_function("candump_line_formatter_4_lines", |b| {
        let mut t = 0u64;
        b.iter(|| {
            out.clear();
            t += 10_000;
            let ts = Timestamp::from_micros(1_718_031_234_000_000 + t);
            for _ in 0..4 {
                formatter.format(&mut out, black_box(ts), black_box(&frame));
            }
            black_box(out.len())
        })
    });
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

fn throughput(c: &mut Criterion) {
    let frame = frame();
    let mut log = Vec::new();
    for i in 0..LOG_LINES {
        format_line(
            &mut log,
            Timestamp::from_micros(1_718_031_234_000_000 + i * 10_000),
            "vcan0",
            &frame,
        );
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let mut group = c.benchmark_group("log_transport");
    group.throughput(Throughput::Elements(LOG_LINES));
    group.sample_size(20);
    group.bench_function("log_source_recv", |b| {
        b.iter(|| {
            rt.block_on(async {
                let reader = tokio::io::BufReader::with_capacity(64 * 1024, log.as_slice());
                let mut source = LogSource::new(reader);
                let mut n = 0u64;
                while let Ok(Some(r)) = source.recv().await {
                    n += u64::from(r.frame.data()[0]);
                }
                black_box(n)
            })
        })
    });
    group.bench_function("log_sink_send", |b| {
        b.iter(|| {
            rt.block_on(async {
                let mut sink =
                    LogSink::new(tokio::io::sink(), "vcan0").unwrap_or_else(|e| panic!("{e}"));
                for i in 0..LOG_LINES {
                    let _ = sink.send(Timestamp::from_micros(i), &frame).await;
                }
                let _ = sink.flush().await;
            })
        })
    });
    group.finish();
}

criterion_group!(benches, per_line, throughput);
criterion_main!(benches);
