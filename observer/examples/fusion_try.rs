use observer::estimators::*;
use observer::paper::*;
use observer::*;
fn main() {
    for surface in Surface::ALL {
        for cruise in [0.0, 5.0] {
            let mut rm = vec![];
            for seed in 1..=8 {
                let mut setup = Setup::paper(Tyre::from(surface), seed);
                setup.cruise_s = cruise;
                if matches!(surface, Surface::Ice) {
                    setup.abs.target_slip = 0.05;
                }
                if matches!(surface, Surface::Snow) {
                    setup.abs.target_slip = 0.1;
                }
                let s = simulate(&setup);
                let mut f = SpeedFusion::new(FusionSettings::default());
                let mut last = s[0].time_s;
                let mut errs = vec![];
                let mut printed = false;
                for x in &s {
                    f.predict(x.time_s - last, x.measurement.long_accel_mps2);
                    last = x.time_s;
                    let brake = if x.measurement.brake_torque_nm >= 30.0 {
                        Brake::Applied
                    } else {
                        Brake::Released
                    };
                    f.update_wheel(0, x.measurement.wheel_speed_radps, brake);
                    if x.time_s >= 0.0
                        && !printed
                        && cruise > 0.0
                        && surface == Surface::WetCobblestone
                    {
                        printed = true;
                        let e = f.estimate();
                        println!(
                            "  seed {seed} at onset: bias {:.4} std {:.4} verr {:.4}",
                            e.accel_bias_mps2,
                            e.speed_std_mps,
                            e.speed_mps - x.speed_mps
                        );
                    }
                    if x.time_s >= 0.0 {
                        errs.push(f.estimate().speed_mps - x.speed_mps);
                    }
                }
                rm.push((errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt());
            }
            println!(
                "{surface} cruise {cruise}: fusion RMSE mean {:.4} {:?}",
                rm.iter().sum::<f64>() / 8.0,
                rm.iter()
                    .map(|x| (x * 1000.0).round() / 1000.0)
                    .collect::<Vec<_>>()
            );
        }
    }
}
