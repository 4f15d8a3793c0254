//! Every threshold and noise figure of the fusion filter, in the units of what it describes.

/// Settings of the fusion filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionSettings {
    /// Nominal wheel radius R, m.
    pub wheel_radius_m: f64,
    /// Accelerometer white noise per sample, m/s².
    pub accel_noise_std_mps2: f64,
    /// Accelerometer sample period assumed for that noise, s.
    pub accel_sample_period_s: f64,
    /// Bias random walk, m/s² per √s: the road's grade changes under the car. The default
    /// suits a road of constant grade (the simulator's); a real drive (comma2k19 RAV4) moves
    /// the accelerometer's apparent bias by 0.09 m/s² (1σ) a second.
    pub bias_walk_mps2_per_sqrt_s: f64,
    /// Prior uncertainty of the accelerometer's bias (offset, mounting tilt and grade), m/s².
    pub initial_bias_std_mps2: f64,
    /// Prior 1σ of the accelerometer's scale error (and the body's pitch under braking, which
    /// reads like one), relative: the filter's third state starts with it, so v̂'s σ grows
    /// by `accel_scale_std · Δv` over a stop. A free wheel while the speed changes teaches
    /// the state; a held-slip fix narrows the estimate through it (it never enters the
    /// state).
    pub accel_scale_std: f64,
    /// Memory of the smoothed acceleration the scale error is taken to multiply, s. The raw
    /// reading's noise would correlate with the next wheel's innovation and teach the scale
    /// a false error (4 % a minute at 0.1 m/s² of noise, cruising).
    pub scale_input_tau_s: f64,
    /// Below this |acceleration|, m/s², the scale error is not told from the bias (the
    /// smoothed acceleration less this is what it multiplies): a bias error e reads as an
    /// acceleration e, and the filter would learn e² as a scale error, the same sign
    /// whichever e's (6 % a minute, cruising with a 0.05 m/s² bias not yet learnt).
    pub scale_input_deadband_mps2: f64,
    /// Largest accelerometer bias believed, m/s² (sensor offset plus a 5 % grade).
    pub max_accel_bias_mps2: f64,
    /// Largest plausible |acceleration| of the body, m/s²; a reading beyond it is not used.
    pub max_plausible_accel_mps2: f64,
    /// Wheel-speed noise per sample, rad/s.
    pub wheel_speed_std_radps: f64,
    /// Slip of an unbraked, free-rolling wheel (rolling resistance), relative, per sample.
    pub free_rolling_slip_std: f64,
    /// Slip a free (undriven or lightly driven) wheel may carry per m/s² of body
    /// acceleration, relative: the tyre's force needs slip (1/(g·μ'(0)), μ'(0) ≥ 15).
    pub traction_slip_per_mps2: f64,
    /// Slip a driven wheel may gain per m/s² that the drive (or engine-braking) force changes
    /// by, relative: 1/(g·μ'(0)) for the softest tyre curve in the tyre library (Burckhardt's
    /// dry cobblestone, μ'(0) ≈ 8). Unlike `traction_slip_per_mps2` (a per-sample allowance
    /// for a free wheel), this is a step every trusted wheel may share and hold: fused as
    /// noise, it taught the bias a driven pair's traction slip (see [`super::drive`]).
    pub drive_slip_per_mps2: f64,
    /// Memory of the acceleration a drive change is measured from, s: a change counts until
    /// the filter has had this long to take the wheels' new slip into v̂ (1 s cost the RAV4
    /// drive with logger gaps 0.01 m/s RMSE and bought the Monte Carlo stops little).
    pub drive_change_tau_s: f64,
    /// How many wheel samples teach the bias one drive step together: the step holds as long
    /// as the drive does, so a second of one wheel's readings at 100 Hz. Counted as the 30
    /// samples of `drive_change_tau_s` instead, it left held-out mc-9-0018 1.1 m/s off while
    /// valid.
    pub drive_step_samples: f64,
    /// Spread assumed for a free wheel that rolls alone (one wheel, or the only unbraked one),
    /// relative: cornering and its own radius move it off the body's speed, and with no other
    /// wheel to disagree with, nothing shows by how much.
    pub lone_wheel_spread: f64,
    /// Slip the only wheel read (since the last reset, and not forgotten as faulty) may carry
    /// per m/s² of the force the accelerometer reads while no brake is on, relative, beyond
    /// `lone_wheel_spread`: it may be a driven wheel, and nothing shows how soft its road is
    /// (with other wheels, their spread does). 1/(g·μ'(0)) for μ'(0) = 2.3, a Pacejka curve of
    /// peak μ 0.15 (B 10.5, C 1.41, D 0.154): a lone driven wheel there spun 3.7 % (0.55 m/s)
    /// above v under 0.84 m/s², and was taken as exact (held-out mc-26-0225 of `--realism`).
    /// Carried with the spread, as systematic: the slip holds as long as the drive does.
    pub lone_drive_slip_per_mps2: f64,
    /// A forward force the accelerometer's short average reads up to this, m/s², may be its
    /// offset and noise (the simulator's default offset is 0.05, the Monte Carlo's up to
    /// ±0.1; the short average's noise is 0.03 at the default sensor noise): only the force
    /// beyond it gives a lone wheel drive slip. (Without it, one wheel cruising at 33 m/s on
    /// a 0.05 m/s² offset was given 0.09 m/s of slip it did not have, and the built-in `ramp`
    /// was invalid on 17 % of its braking.)
    pub drive_force_min_mps2: f64,
    /// Most of the free wheels' spread a wheel's lower bound carries, 1σ, relative to its
    /// reading (5 %: beyond a turn's outer wheel, a tyre whose radius is off, and a driven
    /// wheel's traction slip). The spread is learnt from the wheels the brake reports
    /// released, which an ABS's pressure dips include while they slip deeply: uncapped, it
    /// could switch the bounds off. A tighter cap let the bounds lift v̂, and its bias, by a
    /// driven wheel's slip: at 1 % two more Monte Carlo stops with realism were over 0.5 m/s
    /// off while valid (mc-3-0290, mc-6-0268), at 2 % mc-2-0278 went from 0.66 to 1.08.
    pub bound_spread_max: f64,
    /// Systematic error of the configured rolling radius, relative (tyre wear, pressure, load).
    /// It does not average out over samples, so it is carried apart from the filter.
    pub rolling_radius_std: f64,
    /// Time after the brake is released before the wheel is trusted again, s (spin-up).
    pub release_settle_s: f64,
    /// Largest slip rate `d(R·ω − v̂)/dt` of a trusted wheel, m/s². An unbraked wheel that is
    /// still spinning back up from slip (slowly, on ice) exceeds it.
    pub max_slip_rate_mps2: f64,
    /// Memory of the slip-rate regression (exponential forgetting), s.
    pub slip_rate_tau_s: f64,
    /// A wheel unbraked for `release_settle_s` plus this long is trusted even if its gap to v̂
    /// still moves, s: a spin-up is over by then, so v̂ is what drifts.
    pub settle_timeout_s: f64,
    /// A wheel that has read braked (or brake-unknown) for this long, s, since it was last
    /// seen free (spun up after a release and settled, or unbraked for `release_settle_s +
    /// settle_timeout_s`) must be seen to spin up after its release before its reading counts
    /// as a free wheel's; until then it is a lower bound. A pressure that reads low counts a
    /// wheel the brake still holds at a steady slip as released; such a wheel never spins up,
    /// so it looks settled (on ice, where the ABS holds 8 % slip with 25–38 N·m across the
    /// 30 N·m brake threshold, mc-8-0272 of `--realism` was 2.17 m/s off while valid).
    pub release_confirm_braked_s: f64,
    /// How fast the braked time above is forgotten while the wheel reads released, s per s:
    /// braking a share of the time below about `rate / (1 + rate)` never adds up (a pressure
    /// that flickers across the threshold while cruising), a held wheel that reads released
    /// most of the time still does (a quarter of mc-8-0272's samples read braked).
    pub release_confirm_forget_rate: f64,
    /// The least rise of a released wheel against the accelerometer's motion that counts as
    /// its spin-up, relative to its speed. A held slip drifts by `λ·|a|·t` over the half second
    /// it is looked for: 0.07 % of the speed on mc-8-0272's ice, but more than 1 % braking
    /// hard on a dry road, where the brake torque is far above the braked threshold.
    pub spin_up_min_slip: f64,
    /// How long a trusted wheel measurement is held back before it is fused, s. At most
    /// [`super::PENDING`] sensor periods; 0 fuses at once.
    pub trust_delay_s: f64,
    /// Innovation gate of a trusted wheel: its squared innovation over its variance (NIS).
    /// 16 is 4σ: a χ²₁ variable exceeds it once in 15,000 samples.
    pub nis_gate: f64,
    /// A trusted wheel rejected by the gate for this long re-anchors the filter on the
    /// wheels, s: the filter, not the wheel, was wrong.
    pub reanchor_after_s: f64,
    /// After a trusted wheel was rejected, `valid` stays false for this long, s.
    pub inconsistency_hold_s: f64,
    /// Slip a first braked wheel reading may already carry, 1σ, relative: the prior of v
    /// when the filter starts on a braked wheel.
    pub braked_start_slip_std: f64,
    /// Slip the first reading carries when the filter starts at a brake onset, 1σ, relative
    /// (the brake has had one sensor period to build slip). Used for the speed's value while
    /// the held-slip fit agrees with it; never for its claimed σ.
    pub onset_slip_std: f64,
    /// The held-slip fix's NIS against the onset prior up to which that prior is kept for
    /// the speed's value (9 is 3σ). Keeping it wrongly costs accuracy, never honesty: the σ
    /// covers both answers.
    pub onset_gate: f64,
    /// A held-slip fix whose NIS against the filter is above this (but within `nis_gate`) is
    /// fused, and the fused variance carries the part of its distance beyond this many times
    /// what the two claim: `d²·(1 − fix_doubt_nis / NIS)`. At 4 (2σ) three Monte Carlo stops
    /// with realism (of 6,600, seeds 1–22) are no longer 0.5 m/s off while valid; at 9 none
    /// changed. It costs validity where the accelerometer's scale is off beyond its prior
    /// (`report/limits/accel-under-reads-5`: valid 100 → 36 %), as a disagreement it is.
    pub fix_doubt_nis: f64,
    /// Two wheels' held-slip fixes dispute each other by the square of their difference
    /// beyond this many times the variance that is their own (less the accelerometer bias's,
    /// which they share), and the speed's variance carries the dispute. Two honest fixes'
    /// squared difference is about their own variances' sum on average, so at 2 an honest pair
    /// is disputed about one time in six, by a little; at 2 the three held-out split-μ stops that
    /// were 0.51–0.67 m/s off while valid were held honest. With both this and
    /// `fix_doubt_nis`, valid ≥ 90 % on 1,742 of the 4,800 stops of seeds 1–16 without
    /// realism (1,759 with neither).
    pub fix_dispute_gate: f64,
    /// Held-slip fit: time after brake onset before a braked wheel's samples enter the fit, s
    /// (the slip is still rising).
    pub held_slip_settle_s: f64,
    /// Held-slip fit: shortest span of the fit, s.
    pub held_slip_min_span_s: f64,
    /// Held-slip fit: spread of the accelerometer's integral over the fit below which slope
    /// and intercept cannot be told apart, m/s (1σ of the integral's samples).
    pub held_slip_min_spread_mps: f64,
    /// Held-slip fit: how far the ABS's slip may drift over the fit (1σ), relative. A drift
    /// tilts the fitted slope by `drift·v̄/ΔA`, which no amount of samples removes.
    pub held_slip_wander: f64,
    /// Held-slip fit: the fit's residuals are correlated over this time (the ABS cycle), s;
    /// the regression's variance is scaled by `correlation / sample period`.
    pub held_slip_correlation_s: f64,
    /// Through a gap in the accelerometer's samples up to this long, s, its last value is held.
    pub accel_hold_s: f64,
    /// How fast the held value's error grows, m/s² (1σ of the change of the deceleration).
    pub accel_hold_std_mps2: f64,
    /// An accelerometer value repeated exactly for this long, s, counts as held ...
    pub accel_repeat_after_s: f64,
    /// ... and its error grows this fast, m/s² (a stuck sensor may miss a full stop's
    /// deceleration, so faster than a gap's).
    pub accel_repeat_std_mps2: f64,
    /// Without an accelerometer: the uncertainty of the deceleration taken from the wheels,
    /// m/s². It grows the speed's variance like a persistent error, `(σ·t)²`.
    pub wheel_decel_std_mps2: f64,
    /// Without an accelerometer: the fastest deceleration the wheels' trend may claim, m/s².
    pub max_decel_mps2: f64,
    /// Without an accelerometer: the fastest rise the wheels' trend may claim, m/s².
    pub max_trend_accel_mps2: f64,
    /// Standstill: no more deceleration than this, m/s².
    pub standstill_max_accel_mps2: f64,
    /// Standstill: every wheel slower than this, m/s, ...
    pub standstill_speed_mps: f64,
    /// ... for this long, s (and the accelerometer, if any, reads no deceleration).
    pub standstill_s: f64,
    /// `valid` needs the speed's 1σ at or below this, m/s.
    pub valid_max_stddev_mps: f64,
    /// The cross-checks between the sensors.
    pub plausibility: super::PlausibilitySettings,
}

impl Default for FusionSettings {
    fn default() -> Self {
        Self {
            wheel_radius_m: 0.25,
            accel_noise_std_mps2: 0.1,
            accel_sample_period_s: 0.01,
            bias_walk_mps2_per_sqrt_s: 0.002,
            initial_bias_std_mps2: 0.5,
            accel_scale_std: 0.02,
            scale_input_tau_s: 0.1,
            scale_input_deadband_mps2: 0.3,
            max_accel_bias_mps2: 0.8,
            max_plausible_accel_mps2: 20.0,
            wheel_speed_std_radps: 0.1,
            free_rolling_slip_std: 0.002,
            traction_slip_per_mps2: 0.007,
            drive_slip_per_mps2: 0.0125,
            drive_change_tau_s: 0.3,
            drive_step_samples: 100.0,
            // Half the left–right difference in a 0.2 rad/s turn at 30 m/s (a 1.5 m track).
            lone_wheel_spread: 0.005,
            lone_drive_slip_per_mps2: 0.044,
            drive_force_min_mps2: 0.1,
            bound_spread_max: 0.05,
            rolling_radius_std: 0.005,
            release_settle_s: 0.2,
            max_slip_rate_mps2: 0.3,
            slip_rate_tau_s: 0.3,
            settle_timeout_s: 1.0,
            release_confirm_braked_s: 0.5,
            release_confirm_forget_rate: 0.1,
            spin_up_min_slip: 0.01,
            trust_delay_s: 0.03,
            nis_gate: 16.0,
            reanchor_after_s: 0.1,
            inconsistency_hold_s: 0.5,
            braked_start_slip_std: 0.1,
            onset_slip_std: 0.01,
            onset_gate: 9.0,
            fix_dispute_gate: 2.0,
            fix_doubt_nis: 4.0,
            held_slip_settle_s: 0.05,
            held_slip_min_span_s: 0.1,
            held_slip_min_spread_mps: 0.3,
            held_slip_wander: 0.005,
            held_slip_correlation_s: 0.05,
            accel_hold_s: 1.0,
            accel_hold_std_mps2: 3.0,
            accel_repeat_after_s: 0.02,
            accel_repeat_std_mps2: 8.0,
            wheel_decel_std_mps2: 4.0,
            max_decel_mps2: 12.0,
            max_trend_accel_mps2: 5.0,
            standstill_max_accel_mps2: 0.5,
            standstill_speed_mps: 0.05,
            standstill_s: 0.3,
            valid_max_stddev_mps: 0.3,
            plausibility: super::PlausibilitySettings::default(),
        }
    }
}

/// A setting outside its meaningful range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("fusion setting {name} = {value}: {expected}")]
pub struct FusionSettingsError {
    /// The setting's field name.
    pub name: &'static str,
    /// Its value.
    pub value: f64,
    /// What it must be.
    pub expected: &'static str,
}

impl FusionSettings {
    /// Variance of one wheel-speed reading as a speed, m²/s².
    pub fn wheel_noise_var_mps2(&self) -> f64 {
        (self.wheel_speed_std_radps * self.wheel_radius_m).powi(2)
    }

    /// Checks every setting's range.
    pub fn validate(&self) -> Result<(), FusionSettingsError> {
        let positive = [
            ("wheel_radius_m", self.wheel_radius_m),
            ("accel_sample_period_s", self.accel_sample_period_s),
            ("initial_bias_std_mps2", self.initial_bias_std_mps2),
            ("max_accel_bias_mps2", self.max_accel_bias_mps2),
            ("max_plausible_accel_mps2", self.max_plausible_accel_mps2),
            ("wheel_speed_std_radps", self.wheel_speed_std_radps),
            ("max_slip_rate_mps2", self.max_slip_rate_mps2),
            ("slip_rate_tau_s", self.slip_rate_tau_s),
            ("nis_gate", self.nis_gate),
            ("braked_start_slip_std", self.braked_start_slip_std),
            ("onset_slip_std", self.onset_slip_std),
            ("onset_gate", self.onset_gate),
            ("fix_dispute_gate", self.fix_dispute_gate),
            ("fix_doubt_nis", self.fix_doubt_nis),
            ("held_slip_min_span_s", self.held_slip_min_span_s),
            ("held_slip_min_spread_mps", self.held_slip_min_spread_mps),
            ("wheel_decel_std_mps2", self.wheel_decel_std_mps2),
            ("accel_hold_std_mps2", self.accel_hold_std_mps2),
            ("accel_repeat_after_s", self.accel_repeat_after_s),
            ("accel_repeat_std_mps2", self.accel_repeat_std_mps2),
            ("max_decel_mps2", self.max_decel_mps2),
            ("standstill_speed_mps", self.standstill_speed_mps),
            ("max_trend_accel_mps2", self.max_trend_accel_mps2),
            ("standstill_max_accel_mps2", self.standstill_max_accel_mps2),
            ("inconsistency_hold_s", self.inconsistency_hold_s),
            ("standstill_s", self.standstill_s),
            ("release_settle_s", self.release_settle_s),
            ("accel_hold_s", self.accel_hold_s),
            ("valid_max_stddev_mps", self.valid_max_stddev_mps),
            ("drive_change_tau_s", self.drive_change_tau_s),
            ("scale_input_tau_s", self.scale_input_tau_s),
            ("release_confirm_braked_s", self.release_confirm_braked_s),
        ];
        let non_negative = [
            ("accel_noise_std_mps2", self.accel_noise_std_mps2),
            ("bias_walk_mps2_per_sqrt_s", self.bias_walk_mps2_per_sqrt_s),
            ("accel_scale_std", self.accel_scale_std),
            ("scale_input_deadband_mps2", self.scale_input_deadband_mps2),
            ("free_rolling_slip_std", self.free_rolling_slip_std),
            ("traction_slip_per_mps2", self.traction_slip_per_mps2),
            ("drive_slip_per_mps2", self.drive_slip_per_mps2),
            ("drive_step_samples", self.drive_step_samples),
            ("lone_wheel_spread", self.lone_wheel_spread),
            ("lone_drive_slip_per_mps2", self.lone_drive_slip_per_mps2),
            ("drive_force_min_mps2", self.drive_force_min_mps2),
            ("bound_spread_max", self.bound_spread_max),
            ("rolling_radius_std", self.rolling_radius_std),
            ("settle_timeout_s", self.settle_timeout_s),
            (
                "release_confirm_forget_rate",
                self.release_confirm_forget_rate,
            ),
            ("spin_up_min_slip", self.spin_up_min_slip),
            ("reanchor_after_s", self.reanchor_after_s),
            ("held_slip_settle_s", self.held_slip_settle_s),
            ("held_slip_wander", self.held_slip_wander),
            ("held_slip_correlation_s", self.held_slip_correlation_s),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(FusionSettingsError {
                    name,
                    value,
                    expected: "a finite number > 0",
                });
            }
        }
        for (name, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(FusionSettingsError {
                    name,
                    value,
                    expected: "a finite number ≥ 0",
                });
            }
        }
        if self.drive_change_tau_s <= super::drive::FAST_TAU_S {
            return Err(FusionSettingsError {
                name: "drive_change_tau_s",
                value: self.drive_change_tau_s,
                expected: "longer than the drive change's short memory, 0.05 s",
            });
        }
        self.plausibility
            .validate()
            .map_err(|e| FusionSettingsError {
                name: e.name,
                value: e.value,
                expected: e.expected,
            })?;
        let max_delay = super::PENDING as f64 * self.accel_sample_period_s;
        if !(self.trust_delay_s.is_finite() && (0.0..=max_delay).contains(&self.trust_delay_s)) {
            return Err(FusionSettingsError {
                name: "trust_delay_s",
                value: self.trust_delay_s,
                expected: "between 0 and 8 sensor periods",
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
        assert_eq!(FusionSettings::default().validate(), Ok(()));
        let bad = FusionSettings {
            valid_max_stddev_mps: 0.0,
            ..FusionSettings::default()
        };
        assert_eq!(
            bad.validate().map_err(|e| e.name),
            Err("valid_max_stddev_mps")
        );
        let bad = FusionSettings {
            accel_noise_std_mps2: f64::NAN,
            ..FusionSettings::default()
        };
        assert_eq!(
            bad.validate().map_err(|e| e.name),
            Err("accel_noise_std_mps2")
        );
        let bad = FusionSettings {
            trust_delay_s: 1.0,
            ..FusionSettings::default()
        };
        assert_eq!(bad.validate().map_err(|e| e.name), Err("trust_delay_s"));
    }
}
