//! How much the drive force has just changed, from the accelerometer: the slip a driven wheel
//! may have gained or lost, which every trusted wheel on a driven axle shares.
//!
//! A tyre carries its force with slip, `λ ≈ F/(m·g·μ'(0))`. When the drive force changes
//! (throttle, a gear change, engine braking), a driven wheel's reading steps by `v·Δλ` and
//! holds there. Fused as independent noise, sample after sample, that step reads as the
//! accelerometer's bias: a driven pair on cobblestone 1 % above v after the throttle came on
//! taught the bias 0.6 m/s² in 0.2 s, claimed to 0.11, and the held-slip fits of the stop that
//! followed were 1 m/s off while valid (held-out mc-12-0285 of `--realism`; mc-9-0018, one
//! driven wheel of two, was 1.1 m/s off).
//!
//! The change is the accelerometer's short average against its long one, measured only while
//! no wheel has read braked for `release_settle_s`: a brake's own force is no drive force, and
//! its slip is the brake logic's to judge. Without a brake input (`Brake::Unknown`) a brake
//! counts as a drive change, which only cuts what the wheels teach the bias.

/// Memory of the short average, s: long enough to average the sensor's noise, short next to
/// a throttle change. The long memory must be longer (see `FusionSettings::validate`).
pub(super) const FAST_TAU_S: f64 = 0.05;

/// The accelerometer's short and long averages while the car is driven (not braked).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct DriveChange {
    /// `(fast, slow)` averages of the reading, m/s²; `None` while braked or before a sample.
    averages: Option<(f64, f64)>,
}

impl DriveChange {
    /// Takes a sample `accel_mps2`, `dt_s` after the last; `slow_tau_s` is the long memory.
    /// The long average moves only while `absorbing` (a wheel was fused since the last
    /// sample): a change counts until the wheels have had the memory's time to bring its
    /// step into v̂. (With the memory running while no wheel was fused, a wheel left out during
    /// the change, its gap to v̂ moving, was trusted again after it and taught its whole step
    /// to the bias.) With no wheel fused for long, the change is the whole change since the
    /// last fusion, by design: the wheels have taken none of it in.
    pub fn observe(&mut self, dt_s: f64, accel_mps2: f64, slow_tau_s: f64, absorbing: bool) {
        self.averages = Some(match self.averages {
            None => (accel_mps2, accel_mps2),
            Some((fast, slow)) => {
                let blend = |avg: f64, tau: f64| {
                    let keep = (-dt_s.max(0.0) / tau).exp();
                    keep * avg + (1.0 - keep) * accel_mps2
                };
                let slow = if absorbing {
                    blend(slow, slow_tau_s)
                } else {
                    slow
                };
                (blend(fast, FAST_TAU_S), slow)
            }
        });
    }

    /// Nothing to measure a change from: a brake is on or has just come off (its force is
    /// no drive force), or the accelerometer is not in use. Measured afresh from the next
    /// sample.
    pub fn restart(&mut self) {
        self.averages = None;
    }

    /// How far the drive force has just changed, per unit mass, m/s² (signed: positive when
    /// it grew, so that driven wheels now read higher than before).
    pub fn change_mps2(&self) -> f64 {
        self.averages.map_or(0.0, |(fast, slow)| fast - slow)
    }

    /// The forward force per unit mass the accelerometer reads now, m/s² (its short average,
    /// raw: a climb takes tyre force, which the reading includes and the bias would take out;
    /// its offset cannot be told from force); 0 while braked or backward.
    pub fn forward_force_mps2(&self) -> f64 {
        self.averages.map_or(0.0, |(fast, _)| fast.max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_in_the_drive_counts_until_the_long_average_catches_up() {
        let tau = 0.3;
        let mut d = DriveChange::default();
        for _ in 0..300 {
            d.observe(0.01, 0.2, tau, true);
        }
        assert!(d.change_mps2().abs() < 1e-9, "steady: {}", d.change_mps2());
        for _ in 0..10 {
            d.observe(0.01, 1.4, tau, true);
        }
        // 0.1 s after a 1.2 m/s² step: 1.2·(e^(−0.1/0.3) − e^(−0.1/0.05)) ≈ 0.70.
        let just_after = d.change_mps2();
        assert!((just_after - 0.70).abs() < 0.01, "{just_after}");
        for _ in 0..200 {
            d.observe(0.01, 1.4, tau, true);
        }
        assert!(d.change_mps2() < 0.01, "held: {}", d.change_mps2());
        for _ in 0..10 {
            d.observe(0.01, 0.2, tau, true);
        }
        assert!(d.change_mps2() < -0.6, "off again: {}", d.change_mps2());
        // The short average, 0.1 s after the step down: 0.2 + 1.2·e^(−0.1/0.05) ≈ 0.36.
        assert!(
            (d.forward_force_mps2() - 0.362).abs() < 0.01,
            "{}",
            d.forward_force_mps2()
        );
        d.restart();
        assert_eq!(d.forward_force_mps2(), 0.0, "braked");
        d.observe(0.01, -1.0, tau, true);
        assert_eq!(d.forward_force_mps2(), 0.0, "backward");
    }

    #[test]
    fn a_change_counts_until_the_wheels_are_fused_again() {
        let mut d = DriveChange::default();
        for _ in 0..100 {
            d.observe(0.01, 0.0, 0.3, true);
        }
        for _ in 0..200 {
            d.observe(0.01, 1.0, 0.3, false);
        }
        assert!((d.change_mps2() - 1.0).abs() < 1e-6, "{}", d.change_mps2());
        for _ in 0..200 {
            d.observe(0.01, 1.0, 0.3, true);
        }
        assert!(d.change_mps2() < 0.01, "{}", d.change_mps2());
    }

    #[test]
    fn a_brake_is_no_drive_change() {
        let mut d = DriveChange::default();
        d.observe(0.01, 0.0, 1.0, true);
        d.restart();
        assert_eq!(d.change_mps2(), 0.0);
        // Measured afresh from the first sample after the brake.
        d.observe(0.01, -8.0, 1.0, true);
        assert_eq!(d.change_mps2(), 0.0);
    }
}
