//! One wheel checked against the others: its rolling radius relative to theirs (learnt while
//! every wheel rolls free), a ratio beyond what radii and cornering explain (a wrong tyre, a
//! wrong sensor scale), and a reading that stopped changing while the others move.

use super::super::trend::ExpSlope;
use super::PlausibilitySettings;
use super::frozen::Frozen;

/// Why a wheel is left out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WheelFault {
    /// Rolling free, it disagrees with the other wheels beyond `wheel_fault_ratio`.
    Ratio,
    /// Its reading repeats one value while the others move.
    Stuck,
}

/// What the other wheels say at the time of a reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Others {
    /// Median of the other current, not isolated wheels' calibrated speeds, m/s.
    pub median_mps: Option<f64>,
    /// How many there are.
    pub count: usize,
    /// Whether each of them rolls free (unbraked).
    pub all_released: bool,
    /// Whether they agree among themselves within `wheel_fault_ratio` (a consensus).
    pub agree: bool,
    /// Something that moves with the vehicle's speed (the accelerometer's integral, or the
    /// others' median), m/s: a stuck reading stands still while it moves.
    pub motion_mps: Option<f64>,
}

/// One wheel's cross-check state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct WheelCheck {
    pub last_time_s: Option<f64>,
    /// The latest calibrated speed, m/s.
    pub speed_mps: Option<f64>,
    /// Whether the latest reading was unbraked.
    pub released: bool,
    /// The wheel's own speed trend (raw), for the accelerometer's sign check.
    pub trend: ExpSlope,
    /// ln of this wheel's rolling radius relative to the others'.
    log_radius: f64,
    /// `exp(−log_radius)`, and the `log_radius` it was computed for.
    factor: f64,
    factor_of: Option<f64>,
    frozen: Frozen,
    /// Time spent disagreeing over the comparable readings since the last agreeing one, s
    /// (a reading that cannot be compared, braked or alone, neither adds nor resets).
    disagree_s: f64,
    /// Time spent agreeing over the comparable readings while isolated, s.
    agree_s: f64,
    agree_since_s: Option<f64>,
    pub fault: Option<WheelFault>,
}

impl WheelCheck {
    /// The calibration's relative radius (1.0: as configured).
    pub fn radius_scale(&self) -> f64 {
        self.log_radius.exp()
    }

    /// Takes a reading `raw_mps` (R·ω with the configured R); returns the calibrated speed.
    pub fn observe(
        &mut self,
        s: &PlausibilitySettings,
        time_s: f64,
        raw_mps: f64,
        released: bool,
        others: &Others,
    ) -> f64 {
        let dt = self.last_time_s.map_or(0.0, |t| (time_s - t).max(0.0));
        self.last_time_s = Some(time_s);
        self.released = released;
        self.trend.add(dt, s.wheel_trend_tau_s, raw_mps);
        self.frozen
            .observe(time_s, raw_mps, others.motion_mps, s.stuck_settle_s);
        // A wheel at rest or locked reads a constant 0 while the others move: that is a
        // (harmless) lower bound, not a stuck sensor.
        let stuck = raw_mps >= s.min_compare_speed_mps
            && self
                .frozen
                .stuck(
                    time_s,
                    others.motion_mps,
                    s.stuck_after_s,
                    s.stuck_min_samples,
                    s.stuck_motion_mps,
                )
                .is_some();
        let comparable = released
            && others.all_released
            && others.agree
            && others.count >= 2
            && others
                .median_mps
                .is_some_and(|m| m >= s.min_compare_speed_mps);
        let log_ratio = match others.median_mps {
            Some(m) if comparable && raw_mps > 0.0 => Some((raw_mps / m).ln()),
            _ => None,
        };
        match self.fault {
            None if stuck => {
                self.fault = Some(WheelFault::Stuck);
                self.agree_since_s = None;
            }
            None => self.check_ratio(s, dt, log_ratio),
            // Alive again once it has kept changing (not frozen anew) for `readmit_after_s`.
            Some(WheelFault::Stuck) => {
                if stuck {
                    self.agree_since_s = None;
                } else if self.frozen.changed() || self.agree_since_s.is_some() {
                    let since = *self.agree_since_s.get_or_insert(time_s);
                    if time_s - since >= s.readmit_after_s {
                        self.readmit();
                    }
                }
            }
            Some(WheelFault::Ratio) => match log_ratio {
                Some(r) if (r - self.log_radius).abs() < 0.5 * s.wheel_fault_ratio => {
                    self.agree_s += dt;
                    if self.agree_s >= s.readmit_after_s {
                        self.readmit();
                    }
                }
                // Braked, or no others to compare with: it stays out until it is seen to agree.
                None => {}
                Some(_) => self.agree_s = 0.0,
            },
        }
        // The learnt radius moves slowly: one `exp` when it changes, not per reading.
        if self.factor_of.is_none_or(|of| of != self.log_radius) {
            self.factor = (-self.log_radius).exp();
            self.factor_of = Some(self.log_radius);
        }
        let speed = raw_mps * self.factor;
        self.speed_mps = Some(speed);
        speed
    }

    fn check_ratio(&mut self, s: &PlausibilitySettings, dt: f64, log_ratio: Option<f64>) {
        let Some(r) = log_ratio else {
            return;
        };
        if (r - self.log_radius).abs() > s.wheel_fault_ratio {
            self.disagree_s += dt;
            if self.disagree_s >= s.wheel_isolate_after_s {
                self.fault = Some(WheelFault::Ratio);
                self.agree_s = 0.0;
            }
        } else {
            self.disagree_s = 0.0;
            // Learn the radius slowly (cornering averages out), within what a tyre explains.
            let k = (dt / s.radius_cal_tau_s).min(1.0);
            self.log_radius = (self.log_radius + k * (r - self.log_radius))
                .clamp(-s.radius_cal_max, s.radius_cal_max);
        }
    }

    fn readmit(&mut self) {
        self.fault = None;
        self.agree_since_s = None;
        self.agree_s = 0.0;
        self.disagree_s = 0.0;
    }
}
