//! One full LMI observer design (Section III, eqs. 24–25 plus the pole-region disks) on the
//! default dry-asphalt set-up: model set-up is outside the timed loop, the solve and the
//! nalgebra certificate are inside.
//!
//! The design pins OpenBLAS to one thread (openblas-link): clarabel's cones are 10×10, and worker
//! threads only add synchronisation (measured on 2 shared cores under load: 33 ms with one
//! thread against 95–140 ms with the default thread pool).

use criterion::{Criterion, criterion_group, criterion_main};
use observer::design::{DesignOptions, design};
use observer::{Envelope, QuarterVehicle, Surface, TsModel, Tyre};

fn bench_design(c: &mut Criterion) {
    let tyre = Tyre::from(Surface::DryAsphalt);
    let model = match TsModel::new(&tyre, QuarterVehicle::default(), Envelope::default()) {
        Ok(m) => m,
        Err(e) => panic!("default model: {e}"),
    };
    let options = DesignOptions::default();
    c.bench_function("lmi_design_dry_asphalt", |b| {
        b.iter(|| match design(&model, &tyre, &options) {
            Ok(g) => g.gamma,
            Err(e) => panic!("design failed: {e}"),
        })
    });
}

criterion_group!(benches, bench_design);
criterion_main!(benches);
