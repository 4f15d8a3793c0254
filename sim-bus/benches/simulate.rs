//! Fast-mode throughput: simulated seconds per wall second, for the whole core (plant + ABS +
//! sensors + DBC encode + E2E) and with the candump formatting a `log:` run adds.
//!
//! Criterion reports time per iteration; one iteration simulates `SIMULATED_S` seconds, so
//! simulated seconds per wall second = SIMULATED_S / (time per iteration).

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use sim_bus::{Scenario, Simulation};

const SIMULATED_S: f64 = 1.0;

fn scenario(name: &str) -> Scenario {
    let mut s = Scenario::builtin(name)
        .expect("built-in exists")
        .expect("built-in parses");
    // Time a braked second (the ABS is evaluated every plant step), not the built-ins' unbraked
    // cruise before brake onset.
    s.controller.brake_start_s = 0.0;
    // Exactly one simulated second per iteration, whatever the stop distance.
    s.stop_speed_mps = 0.0;
    s.max_duration_s = SIMULATED_S;
    s
}

fn run(mut sim: Simulation, format: bool) -> usize {
    let mut out = Vec::with_capacity(64 * 1024);
    let mut n = 0;
    while let Some(cycle) = sim.next_cycle().expect("cycle") {
        n += cycle.frames.len();
        if format {
            for f in &cycle.frames {
                canbus::format_line(&mut out, cycle.timestamp, "vcan0", f);
            }
            out.clear();
        }
    }
    n
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("simulated_second");
    // Elements = simulated milliseconds, so criterion's "elem/s" / 1000 = simulated s per s.
    group.throughput(Throughput::Elements((SIMULATED_S * 1000.0) as u64));
    for name in ["dry-asphalt", "four-wheel"] {
        let s = scenario(name);
        group.bench_function(format!("{name}/core"), |b| {
            b.iter_batched(
                || Simulation::new(&s).expect("simulation"),
                |sim| run(sim, false),
                BatchSize::SmallInput,
            )
        });
        group.bench_function(format!("{name}/core+candump"), |b| {
            b.iter_batched(
                || Simulation::new(&s).expect("simulation"),
                |sim| run(sim, true),
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
