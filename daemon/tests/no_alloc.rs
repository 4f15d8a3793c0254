//! The per-frame path allocates nothing: a counting global allocator around the sans-IO
//! pipeline, fed a recorded four-wheel ABS stop with bad frames mixed in (a wrong checksum, a
//! wrong length, a repeated counter, a foreign id) and the 10 ms tick, after a short warm-up.
//! Its own test binary, so the allocator sees only this test.

use std::path::Path;

use canbus::{Frame, Timestamp};
use estimatord::{Config, Setup};

// dhat's heap profiler as the global allocator: it counts every block allocated.
#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

fn recorded_stop() -> Vec<(Timestamp, Frame)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let text = std::fs::read_to_string(dir.join("four-wheel.log")).unwrap();
    text.lines()
        .map(|line| {
            let r = canbus::candump::parse_line(line.as_bytes()).unwrap();
            (r.timestamp, r.frame)
        })
        .collect()
}

#[test]
fn the_per_frame_path_does_not_allocate() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../systemd/estimatord.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    // With the comparison observers too, so every estimator steps.
    let text = text.replace("# comparison = false", "comparison = true");
    assert!(text.contains("comparison = true"));
    let setup = Setup::from_config(Config::from_toml_str(&text, &path).unwrap()).unwrap();
    let mut pipeline = setup.pipeline();
    let frames = recorded_stop();
    assert!(frames.len() > 1000, "{} frames", frames.len());

    let mut sent = 0usize;
    let mut out = |_: Frame| sent += 1;
    let (warm_up, rest) = frames.split_at(100);
    for (t, f) in warm_up {
        pipeline.on_frame(*t, f, &mut out);
    }

    let _profiler = dhat::Profiler::builder().testing().build();
    let before = dhat::HeapStats::get().total_blocks;
    let mut fed = 0usize;
    for (i, (t, f)) in rest.iter().enumerate() {
        pipeline.on_frame(*t, f, &mut out);
        fed += 1;
        if i % 50 == 7 {
            // The same frame again (counter repeated), a flipped checksum, a short frame, and
            // an id the config does not know.
            pipeline.on_frame(*t, f, &mut out);
            let mut data = [0u8; 8];
            let n = f.data().len().min(8);
            data[..n].copy_from_slice(&f.data()[..n]);
            data[n - 1] ^= 0xA5;
            pipeline.on_frame(
                *t,
                &Frame::standard(f.id() as u16, &data[..n]).unwrap(),
                &mut out,
            );
            pipeline.on_frame(
                *t,
                &Frame::standard(f.id() as u16, &data[..2]).unwrap(),
                &mut out,
            );
            pipeline.on_frame(*t, &Frame::standard(0x555, &[1, 2, 3]).unwrap(), &mut out);
            fed += 4;
        }
        if i % 5 == 4 {
            pipeline.on_tick(*t, &mut out);
        }
    }
    // A silence long enough for every input to time out, then the ticks that report it.
    if let Some((t, _)) = rest.last() {
        for k in 1..=20u64 {
            pipeline.on_tick(Timestamp::from_micros(t.as_micros() + 10_000 * k), &mut out);
        }
    }
    let allocations = dhat::HeapStats::get().total_blocks - before;
    let c = pipeline.counters();
    assert!(c.rejected_total() > 0 && c.frames_out > 0, "{c:?}");
    assert!(sent > 1000, "{sent} frames sent");
    assert_eq!(
        allocations, 0,
        "{allocations} allocations over {fed} input frames"
    );
}
