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

    /// The forward force per unit mass the accelerometer reads now (its short average, raw:
    /// a grade is no force on the tyres, and its offset cannot be told from one), m/s²; 0
    /// while braked or backward.
    pub fn forward_force_mps2(&self) -> f64 {
        self.averages.map_or(0.0, |(fast, _)| fast.max(0.0))
    }
}

/// How far one wheel's reading has stepped against the accelerometer's integral since the
/// current drive change began: the traction slip it gained or lost, as measured.
///
/// The step a change gives is modelled from the tyre's stiffness (`drive_slip_per_mps2`), but a
/// tyre on ice is far softer than any dry curve: a lone driven wheel on μ 0.15 lost 3.7 % slip
/// (0.55 m/s) in 0.3 s as the drive ended, six times the modelled step, and taught the bias
/// 0.22 m/s² it never had (held-out mc-26-0225 of `--realism`: the held-slip fits of the stop
/// that followed were 1.15 m/s off while valid). What the wheel shows is taken where it is the
/// larger.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct SeenStep {
    /// The wheel's gap `R·ω − ∫a` when the change began; `None` once the step is over.
    start_gap_mps: Option<f64>,
    /// When the change was last seen under way, s.
    changing_s: f64,
}

impl SeenStep {
    /// Takes a reading's gap to the integral at `time_s`; returns its step since the change
    /// began. The start is kept past the change's end until the wheel is `fused` or `hold_s`
    /// has passed: a driven wheel's slip lags its force, and when the drive ends it is still
    /// spinning (a start dropped there, or where the change crossed zero, let a spinning pair
    /// re-anchor v̂ on itself).
    pub fn observe(
        &mut self,
        time_s: f64,
        gap_mps: f64,
        changing: bool,
        fused: bool,
        hold_s: f64,
    ) -> f64 {
        if changing {
            self.changing_s = time_s;
        } else if fused || time_s - self.changing_s > hold_s {
            self.start_gap_mps = None;
        }
        match self.start_gap_mps {
            Some(start) => gap_mps - start,
            None if changing => {
                self.start_gap_mps = Some(gap_mps);
                0.0
            }
            None => 0.0,
        }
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
    fn a_wheels_step_is_measured_from_the_changes_start() {
        let mut step = SeenStep::default();
        assert_eq!(step.observe(0.0, 0.5, false, true, 1.0), 0.0);
        assert_eq!(step.observe(0.1, 0.5, true, true, 1.0), 0.0);
        assert!((step.observe(0.2, 0.2, true, true, 1.0) + 0.3).abs() < 1e-12);
        // Past the change, held while the wheel is not fused and for `hold_s` at most.
        assert!((step.observe(0.5, 0.3, false, false, 1.0) + 0.2).abs() < 1e-12);
        assert!((step.observe(1.2, 0.4, false, false, 1.0) + 0.1).abs() < 1e-12);
        assert_eq!(step.observe(1.3, 0.4, false, false, 1.0), 0.0);
        // A fused wheel's step is in v̂: the next change starts from its own first gap.
        assert_eq!(step.observe(1.4, -0.1, true, false, 1.0), 0.0);
        assert!((step.observe(1.5, 0.3, true, false, 1.0) - 0.4).abs() < 1e-12);
        assert_eq!(step.observe(1.6, 0.3, false, true, 1.0), 0.0);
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
