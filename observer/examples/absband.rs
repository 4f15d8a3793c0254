use observer::plant::*;
use observer::*;
fn main() {
    for surface in [Surface::DryAsphalt, Surface::WetCobblestone] {
        for max in [900.0, 1000.0, 1200.0, 1500.0, 2000.0] {
            let mut plant = Plant::new(QuarterVehicle::default(), 33.33, &[surface.into()]);
            let abs = BangBangAbs {
                target_slip: 0.2,
                max_torque_nm: max,
            };
            let (mut lo, mut hi) = (f64::MAX, f64::MIN);
            let mut t = 0.0;
            while plant.speed_mps > 1.0 && t < 20.0 {
                plant.step(1e-3, &[abs.command(plant.slip(0))]);
                t += 1e-3;
                if t > 0.5 && plant.speed_mps > 3.0 {
                    lo = lo.min(plant.slip(0));
                    hi = hi.max(plant.slip(0));
                }
            }
            println!(
                "{surface} max {max}: band {lo:.3}..{hi:.3} stop {t:.2}s dist {:.1}",
                plant.distance_m
            );
        }
    }
}
