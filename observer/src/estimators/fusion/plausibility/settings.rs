//! The thresholds of the sensor cross-checks, in the units of what they compare.

/// Settings of the cross-checks between the wheels and the accelerometer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlausibilitySettings {
    /// Below this consensus speed, m/s, wheels are not compared by ratio (a ratio of two
    /// small, quantised speeds is noise).
    pub min_compare_speed_mps: f64,
    /// A free-rolling wheel whose log-ratio to the other wheels' median exceeds this (after
    /// its radius calibration) disagrees. Covers the cornering spread (track·yaw/2v, 3 % at
    /// 10 m/s and 0.4 rad/s) and the noise: a 10 % wrong tyre is past it, a worn one is not.
    pub wheel_fault_ratio: f64,
    /// A wheel that disagrees for this long, s, is isolated.
    pub wheel_isolate_after_s: f64,
    /// Largest relative radius difference the calibration learns (and so corrects).
    pub radius_cal_max: f64,
    /// Memory of the radius calibration, s: long, so cornering averages out.
    pub radius_cal_tau_s: f64,
    /// A reading bit-identical for this long, s, ...
    pub stuck_after_s: f64,
    /// (the other sensors' motion counted from this long after it last changed, s: a brake
    /// onset steps the wheels' speed down by their slip at once) ...
    pub stuck_settle_s: f64,
    /// ... over at least this many samples, ...
    pub stuck_min_samples: u32,
    /// ... while the other sensors moved by at least this much, m/s, is stuck.
    pub stuck_motion_mps: f64,
    /// A repeated accelerometer value is stuck only if the wheels' mean rate over the span
    /// differs from it by more than this, m/s² (a steady deceleration read without noise
    /// repeats too).
    pub stuck_rate_mps2: f64,
    /// An accelerometer value repeated exactly this long, s, while the wheels moved, is stuck
    /// whatever its value.
    pub stuck_long_s: f64,
    /// An isolated sensor is taken back after it has agreed (or, stuck, changed) for this
    /// long, s.
    pub readmit_after_s: f64,
    /// Memory of each wheel's own trend, s (for the accelerometer's sign check).
    pub wheel_trend_tau_s: f64,
    /// Sign check: the wheels decelerating faster than this on average, m/s² (or every wheel
    /// braked and decelerating), ...
    pub braked_decel_mps2: f64,
    /// ... while the accelerometer (less its bias) reads forward beyond this slack, m/s² (a
    /// body whose every tyre brakes cannot feel a forward specific force) ...
    pub forward_slack_mps2: f64,
    /// ... by this much summed over time (a CUSUM), m/s, isolates the accelerometer.
    pub forward_evidence_mps: f64,
    /// Scale check: a silence of the accelerometer longer than this, s, restarts the
    /// smoothing (its integral missed the motion in the gap).
    pub accel_gap_s: f64,
    /// Scale check: memory of the smoothed derivatives compared, s.
    pub accel_slope_tau_s: f64,
    /// Scale check: memory of the regression of the accelerometer on the wheels, s.
    pub accel_cal_tau_s: f64,
    /// Scale check: scatter of the smoothed reading about `scale·d + offset`, m/s² (noise,
    /// pitch, traction slip), 1σ.
    pub accel_cal_residual_std_mps2: f64,
    /// Scale check: prior on the reading's offset (mounting tilt, grade, bias), m/s², 1σ. At
    /// a constant speed the scale stays unknown (its σ says so).
    pub accel_offset_prior_mps2: f64,
    /// Scale check: a scale further from 1 than this, with its 3σ inside, is a fault.
    pub accel_scale_tolerance: f64,
}

impl Default for PlausibilitySettings {
    fn default() -> Self {
        Self {
            min_compare_speed_mps: 5.0,
            wheel_fault_ratio: 0.06,
            wheel_isolate_after_s: 0.3,
            radius_cal_max: 0.03,
            radius_cal_tau_s: 20.0,
            stuck_after_s: 0.3,
            stuck_settle_s: 0.1,
            stuck_min_samples: 5,
            stuck_motion_mps: 0.5,
            stuck_rate_mps2: 3.0,
            stuck_long_s: 1.0,
            readmit_after_s: 1.0,
            wheel_trend_tau_s: 0.15,
            braked_decel_mps2: 2.0,
            forward_slack_mps2: 0.3,
            forward_evidence_mps: 0.08,
            accel_gap_s: 0.05,
            accel_slope_tau_s: 0.5,
            accel_cal_tau_s: 10.0,
            accel_cal_residual_std_mps2: 0.3,
            accel_offset_prior_mps2: 0.5,
            accel_scale_tolerance: 0.1,
        }
    }
}

/// A cross-check setting outside its meaningful range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("plausibility setting {name} = {value}: {expected}")]
pub struct PlausibilitySettingsError {
    /// The setting's field name.
    pub name: &'static str,
    /// Its value.
    pub value: f64,
    /// What it must be.
    pub expected: &'static str,
}

impl PlausibilitySettings {
    /// Checks every setting's range.
    pub fn validate(&self) -> Result<(), PlausibilitySettingsError> {
        let positive = [
            ("min_compare_speed_mps", self.min_compare_speed_mps),
            ("wheel_fault_ratio", self.wheel_fault_ratio),
            ("wheel_isolate_after_s", self.wheel_isolate_after_s),
            ("radius_cal_max", self.radius_cal_max),
            ("radius_cal_tau_s", self.radius_cal_tau_s),
            ("stuck_after_s", self.stuck_after_s),
            ("stuck_settle_s", self.stuck_settle_s),
            ("stuck_min_samples", f64::from(self.stuck_min_samples)),
            ("stuck_motion_mps", self.stuck_motion_mps),
            ("stuck_rate_mps2", self.stuck_rate_mps2),
            ("stuck_long_s", self.stuck_long_s),
            ("readmit_after_s", self.readmit_after_s),
            ("wheel_trend_tau_s", self.wheel_trend_tau_s),
            ("braked_decel_mps2", self.braked_decel_mps2),
            ("forward_slack_mps2", self.forward_slack_mps2),
            ("forward_evidence_mps", self.forward_evidence_mps),
            ("accel_gap_s", self.accel_gap_s),
            ("accel_slope_tau_s", self.accel_slope_tau_s),
            ("accel_cal_tau_s", self.accel_cal_tau_s),
            (
                "accel_cal_residual_std_mps2",
                self.accel_cal_residual_std_mps2,
            ),
            ("accel_offset_prior_mps2", self.accel_offset_prior_mps2),
            ("accel_scale_tolerance", self.accel_scale_tolerance),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(PlausibilitySettingsError {
                    name,
                    value,
                    expected: "a finite number > 0",
                });
            }
        }
        if self.radius_cal_max >= self.wheel_fault_ratio {
            // A calibration that may learn a fault's size would hide it.
            return Err(PlausibilitySettingsError {
                name: "radius_cal_max",
                value: self.radius_cal_max,
                expected: "below wheel_fault_ratio",
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_valid_and_bad_values_are_named() {
        assert_eq!(PlausibilitySettings::default().validate(), Ok(()));
        let bad = PlausibilitySettings {
            wheel_fault_ratio: -1.0,
            ..PlausibilitySettings::default()
        };
        assert_eq!(bad.validate().map_err(|e| e.name), Err("wheel_fault_ratio"));
        let bad = PlausibilitySettings {
            radius_cal_max: 0.1,
            ..PlausibilitySettings::default()
        };
        assert_eq!(bad.validate().map_err(|e| e.name), Err("radius_cal_max"));
    }
}
