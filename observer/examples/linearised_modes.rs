//! Eigenvalues of the true quarter-vehicle dynamics, linearised at slip 0.2 and 20 m/s with
//! the brake torque held, next to the T-S model's v pole (−g·f_v). Run:
//! `cargo run -p observer --example linearised_modes`.
use nalgebra::Matrix2;
use observer::tyre::TyreModel;
use observer::*;

fn main() {
    let veh = QuarterVehicle::default();
    let (slip, v) = (0.2, 20.0);
    println!("| surface | peak slip | dμ/dλ at 0.2 | eigenvalues (1/s) | T-S v pole −g·μ/v |");
    println!("|---|---|---|---|---|");
    for s in Surface::ALL {
        let tyre = Tyre::from(s);
        let omega = v * (1.0 - slip) / veh.wheel_radius_m;
        let torque = veh.wheel_radius_m * veh.normal_load_n() * tyre.mu(slip, v);
        let f = |x: [f64; 2]| {
            let l = observer::slip::slip(x[0], x[1], veh.wheel_radius_m, 0.1);
            let d = veh.derivatives(tyre.mu(l, x[0]), torque);
            [d.accel_mps2, d.wheel_accel_radps2]
        };
        let h = 1e-6;
        let col = |i: usize| {
            let mut a = [v, omega];
            let mut b = [v, omega];
            a[i] += h;
            b[i] -= h;
            let (fa, fb) = (f(a), f(b));
            [(fa[0] - fb[0]) / (2.0 * h), (fa[1] - fb[1]) / (2.0 * h)]
        };
        let (c0, c1) = (col(0), col(1));
        let j = Matrix2::new(c0[0], c1[0], c0[1], c1[1]);
        let eig = j.complex_eigenvalues();
        let b = s.burckhardt();
        println!(
            "| {s} | {:.3} | {:+.3} | {:+.3}, {:+.3} | {:+.3} |",
            b.peak_slip(),
            tyre.dmu_dslip(slip, v),
            eig[0].re,
            eig[1].re,
            -veh.gravity_mps2 * tyre.mu(slip, v) / v
        );
    }
}
