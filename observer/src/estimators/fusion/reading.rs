//! What one wheel's speed reading means to the fusion: a free-rolling wheel's measurement of
//! v, or only a lower bound (braked, brake unknown, or still spinning up); and
//! the held-slip fit of a braked wheel. Deciding this is kept apart from the filter, which
//! only sees measurements with their variances.

use super::held_slip::{FixTerms, HeldSlipFit, HeldSlipFix};
use super::trend::ExpSlope;
use super::{BOUND_SIGMAS, Brake, FusionSettings, PENDING};

/// A measurement of v taken from a wheel, with what is needed to carry it to a later time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct Measured {
    pub time_s: f64,
    pub speed_mps: f64,
    pub variance_mps2: f64,
    /// The bias-corrected accelerometer integral when it was taken.
    pub integral_mps: f64,
}

/// What a reading is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Reading {
    /// A free-rolling wheel: queued, fused once it has waited `trust_delay_s` without the
    /// brake coming on.
    Trusted,
    /// `v ≥ speed` only.
    LowerBound(Measured),
    /// A free wheel back from a gap, its brake heard released since: one reading fused at
    /// once (nothing else anchors v̂ then), carried to now by the accelerometer's integral.
    /// It is the last reading taken before the brake frame that said released, or, if none
    /// came between the gap and that frame, this reading, whose variance then includes the
    /// slip a brake onset within the trust delay could carry. `common_var` is the slip
    /// common to every wheel that comes back with it (the drive force's, and an onset's),
    /// which the fusion adds once more for each other such wheel. With `queued`, this
    /// reading also waits in the queue like any trusted one.
    Resumed {
        measured: Measured,
        common_var: f64,
        queued: bool,
    },
}

/// What the fusion knows at the time of a reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Context {
    pub time_s: f64,
    /// The filter's speed now.
    pub speed_mps: f64,
    /// `∫(a − b̂)(1 − k̂) dt` now.
    pub integral_mps: f64,
    /// |(a − b̂)(1 − k̂)| now, m/s² (0 without an accelerometer).
    pub accel_abs_mps2: f64,
    /// Whether an accelerometer drives the integral (the held-slip fit needs one).
    pub has_accel: bool,
    /// The spread of the free wheels' readings (rolling radii, cornering), as a variance.
    pub free_spread_var: f64,
    /// An accelerometer carries v̂: its latest sample, or one held within `accel_hold_s`
    /// through a gap (unlike `has_accel`, which is false while a gap's last value is held).
    pub accel_in_use: bool,
    /// |(a − b̂)(1 − k̂)| of the latest accelerometer sample, held or not, m/s².
    pub last_accel_abs_mps2: f64,
    /// When some wheel's brake was last heard applied.
    pub last_applied_s: Option<f64>,
}

/// A wheel back from a gap in its readings, before its first reading with a known brake.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Resume {
    /// It was trusted (unbraked and settled) when the gap began.
    free_before: bool,
    /// It was neither drifting from v̂ nor rejected when the gap began.
    calm_before: bool,
    /// How long it had been unbraked when the gap began, s.
    unbraked_for_s: f64,
    /// Its brake is known from a pedal switch alone, which an ABS does not modulate.
    pedal_switch: bool,
    /// Its last reading before the gap.
    last_time_s: Option<f64>,
    /// Its last reading since the gap, taken while its brake was not yet heard. A brake
    /// frame that comes after it and says released shows it was free when it was taken
    /// (the pedal switch, or the pressure, leads the slip), with no onset to allow for.
    waiting: Option<Measured>,
}

/// A wheel's release of its brake, while it stays unbraked.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Release {
    /// The gap between `R·ω` and the reference at its first unbraked reading (or when the
    /// reference last changed), m/s.
    gap_mps: f64,
    /// The reference is the accelerometer's integral (else v̂: no accelerometer in use).
    against_integral: bool,
    /// The gap rose by more than the noise while a spin-up lasts, ...
    rose: bool,
    /// ... and is still that far up at the latest reading (an ABS's partial release rises
    /// and falls back as the brake holds the wheel again).
    risen: bool,
}

impl Release {
    /// The wheel spun up: its gap rose, and stays up.
    fn spun_up(&self) -> bool {
        self.rose && self.risen
    }
}

/// One wheel's bookkeeping.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct WheelReader {
    unbraked_for_s: f64,
    /// When the last reading was taken.
    pub last_time_s: Option<f64>,
    /// The last reading, m/s.
    pub last_speed_mps: Option<f64>,
    /// `∫(a − b̂) dt` at the last reading, to carry it to a later time.
    pub last_integral_mps: f64,
    /// Exponentially weighted regression of the gap R·ω − v̂ on time since the brake released.
    slip_rate: ExpSlope,
    /// Ring buffer of trusted measurements, oldest at `head`.
    pending: [Measured; PENDING],
    head: usize,
    len: usize,
    /// Time since the brake came on, through the ABS's short releases, s; `None` once the
    /// wheel has been unbraked for `release_settle_s`.
    stop_s: Option<f64>,
    held_slip: HeldSlipFit,
    /// The latest fix of the held-slip fit, with the integral it was taken at.
    pub fix: Option<(HeldSlipFix, f64)>,
    /// When that fix was taken.
    pub fix_time_s: Option<f64>,
    /// Since when a trusted measurement of this wheel has been rejected by the gate.
    pub rejected_since_s: Option<f64>,
    /// When a trusted measurement of this wheel was last fused (through the gate).
    pub applied_s: Option<f64>,
    /// Unbraked and past its settling time, but its gap to v̂ still moving: either the wheel
    /// spins up or v̂ drifts, and until that is known v̂ is not to be trusted.
    pub unsettled: bool,
    /// How long the slip-rate regression has had samples since it was last cleared, s.
    trend_age_s: f64,
    /// Whether the last reading was trusted.
    last_trusted: bool,
    /// Back from a gap and waiting for a known brake (see [`WheelReader::resume`]).
    resume: Option<Resume>,
    /// Its current release, while unbraked since.
    release: Option<Release>,
    /// How long it has read braked since it was last seen free (spun up after a release, or
    /// unbraked for `release_settle_s + settle_timeout_s`), s.
    braked_since_free_s: f64,
}

impl WheelReader {
    /// Back from a gap: everything measured before it is dropped (the queue, the trend, the
    /// held-slip fit); whether it was free when the gap began is kept.
    pub fn resume(&mut self, s: &FusionSettings, pedal_switch: bool) {
        if let Some(resume) = &mut self.resume {
            // A second gap before the first one's brake was heard: what it knew of the wheel
            // before the first still holds.
            // A reading from before this gap is not confirmed by a brake frame after it.
            resume.waiting = None;
            return;
        }
        // Trusted, and neither drifting from v̂ nor being rejected by the gate: a wheel the
        // gate was rejecting is not to be snapped in against the gap's wide prior.
        let calm_before = !self.unsettled && self.rejected_since_s.is_none();
        let free_before =
            self.last_trusted && calm_before && self.unbraked_for_s >= s.release_settle_s;
        *self = Self {
            resume: Some(Resume {
                free_before,
                calm_before,
                unbraked_for_s: self.unbraked_for_s,
                pedal_switch,
                last_time_s: self.last_time_s,
                waiting: None,
            }),
            braked_since_free_s: self.braked_since_free_s,
            ..Self::default()
        };
    }

    /// Braked for at least `release_confirm_braked_s` since it was last seen free, and not
    /// seen free again yet.
    pub fn is_unconfirmed(&self, s: &FusionSettings) -> bool {
        self.braked_since_free_s >= s.release_confirm_braked_s
    }

    /// Whether its current release has shown a spin-up.
    #[cfg(test)]
    pub fn has_spun_up(&self) -> bool {
        self.release.is_some_and(|r| r.spun_up())
    }

    /// Unbraked for at least the settling time a spin-up takes (its last reading).
    pub fn is_past_spin_up(&self, s: &FusionSettings) -> bool {
        self.resume.is_none() && self.unbraked_for_s >= s.release_settle_s
    }

    /// Whether it rolled free at its last reading (or before the gap it is back from).
    pub fn was_free(&self) -> bool {
        self.resume.map_or(self.last_trusted, |r| r.free_before)
    }

    /// Whether it is back from a gap, rolled free before it, and its brake is not yet known
    /// again.
    pub fn is_resuming_free(&self) -> bool {
        self.resume.is_some_and(|r| r.free_before)
    }

    /// Whether it is back from a gap, its brake not yet known again, and before the gap it
    /// rolled free, or it was `never_braked` (so not spinning up from a brake) and neither
    /// drifting nor rejected.
    pub fn is_resuming_released(&self, never_braked: bool) -> bool {
        self.resume
            .is_some_and(|r| r.free_before || (never_braked && r.calm_before))
    }

    /// Reads `speed_mps` (R·ω) with what is known of the brake.
    pub fn read(
        &mut self,
        s: &FusionSettings,
        ctx: &Context,
        speed_mps: f64,
        brake: Brake,
        bias_var: f64,
    ) -> Reading {
        let braked = brake != Brake::Released;
        let noise_var = s.wheel_noise_var_mps2();
        let mut resumed_free = None;
        let mut carry_hold_var = 0.0;
        let mut traction_accel_mps2 = ctx.accel_abs_mps2;
        if let Some(resume) = self.resume {
            match brake {
                // Its brake not heard since the gap: a lower bound only, and nothing else
                // learnt from it.
                Brake::Unknown => return self.resuming_bound(s, ctx, speed_mps, noise_var),
                // Free before the gap and released after it: free now, unless a stab of the
                // brake inside the gap left it still spinning up (accepted: the stab must
                // begin and end inside the gap, and the spin-up is over within about 0.1 s of
                // the release). The slip a drive force needs is judged on the acceleration
                // after the gap; while the filter runs on the held value (the wheels came
                // back before the accelerometer), on that value widened by its error,
                // `accel_hold_std_mps2`. (Counting samples since the wheel resumed missed the
                // one that came just before it, and held a 3 m/s² error against a fresh
                // sample: σ 0.44 m/s at 19 m/s, the speed invalid after most gaps.)
                // Not if some wheel's brake has been heard applied since its last reading
                // before the gap: a brake came on meanwhile, and on ice a wheel the ABS
                // released inside the gap spins up for longer than 0.1 s (held-out
                // mc-21-0193 of `--realism`: a 0.4 s gap over the onset, the ice side's
                // wheels fused as free at 11 % slip, 3.05 m/s off while valid).
                Brake::Released
                    if resume.free_before
                        && ctx.accel_in_use
                        && !ctx
                            .last_applied_s
                            .is_some_and(|t| resume.last_time_s.is_none_or(|last| t > last)) =>
                {
                    self.unbraked_for_s = s.release_settle_s + s.settle_timeout_s;
                    resumed_free = Some(resume.waiting);
                    if !ctx.has_accel {
                        traction_accel_mps2 = ctx.last_accel_abs_mps2 + s.accel_hold_std_mps2;
                        // The waiting reading is carried to now on the held acceleration.
                        let age_s = resume.waiting.map_or(0.0, |w| ctx.time_s - w.time_s);
                        carry_hold_var = (s.accel_hold_std_mps2 * age_s.max(0.0)).powi(2);
                    }
                }
                // Released by the pedal before the gap and after it, not yet settled: it goes
                // on settling, the gap counted as unbraked (see `SpeedFusion::resume_wheel`).
                Brake::Released
                    if resume.pedal_switch && resume.unbraked_for_s > 0.0 && ctx.accel_in_use =>
                {
                    // Up to the last reading: the step from it to this one is added below.
                    let last_s = self.last_time_s.unwrap_or(ctx.time_s);
                    let gap_s = resume.last_time_s.map_or(0.0, |t| (last_s - t).max(0.0));
                    self.unbraked_for_s = resume.unbraked_for_s + gap_s;
                }
                // Braked; released only briefly before the gap on a pressure an ABS modulates;
                // or no accelerometer to judge the slip by: it settles afresh.
                _ => {}
            }
            self.resume = None;
        }
        let dt = self.last_time_s.map_or(0.0, |t| (ctx.time_s - t).max(0.0));
        self.last_time_s = Some(ctx.time_s);
        self.last_speed_mps = Some(speed_mps);
        self.last_integral_mps = ctx.integral_mps;
        if (braked || self.stop_s.is_some()) && ctx.has_accel {
            self.fit(s, ctx, speed_mps, dt, noise_var, bias_var);
        }
        if braked {
            self.unbraked_for_s = 0.0;
            self.slip_rate.clear();
            self.trend_age_s = 0.0;
            // The brake came on: what this wheel measured just before was already slipping.
            self.len = 0;
            self.rejected_since_s = None;
            self.applied_s = None;
            self.release = None;
            // An unknown brake counts: the wheel may be braked.
            self.braked_since_free_s += dt;
        } else {
            // Against the accelerometer's motion (held through a gap), not v̂, which a fix may
            // move meanwhile; against v̂ only without an accelerometer.
            let against_integral = ctx.accel_in_use;
            let gap_mps = speed_mps
                - if against_integral {
                    ctx.integral_mps
                } else {
                    ctx.speed_mps
                };
            let release = self.release.get_or_insert(Release {
                gap_mps,
                against_integral,
                rose: false,
                risen: false,
            });
            if release.against_integral != against_integral {
                // The two references differ by the integral's start: a new baseline (a dropped
                // accelerometer sample otherwise read as a spin-up of the whole speed).
                release.gap_mps = gap_mps;
                release.against_integral = against_integral;
            }
            // Beyond two readings' noise and `spin_up_min_slip`: a rise, not noise, nor the
            // slow drift of a held slip (`λ·|a|`). Looked for while a spin-up lasts, not after,
            // when the integral's own drift would move the gap as much; and it must stay up:
            // an ABS's partial release rises and falls back (a wheel at 8 % that rose to 6 %
            // and read released for 1 s, held at 8 % again, was 1.7 m/s off while valid).
            let rise_mps =
                (BOUND_SIGMAS * (2.0 * noise_var).sqrt()).max(s.spin_up_min_slip * speed_mps);
            release.risen = gap_mps - release.gap_mps > rise_mps;
            if self.unbraked_for_s <= s.release_settle_s + s.slip_rate_tau_s && release.risen {
                release.rose = true;
            }
            self.unbraked_for_s += dt;
            // Braking that is a small share of the time never adds up (a pressure's flicker
            // while cruising); a held wheel that reads released a share of the time does.
            self.braked_since_free_s =
                (self.braked_since_free_s - s.release_confirm_forget_rate * dt).max(0.0);
            if self.unbraked_for_s >= s.release_settle_s + s.settle_timeout_s {
                self.braked_since_free_s = 0.0;
            }
            if self.unbraked_for_s >= s.release_settle_s {
                self.stop_s = None;
                self.held_slip = HeldSlipFit::default();
                self.fix = None;
            }
            self.slip_rate
                .add(dt, s.slip_rate_tau_s, speed_mps - ctx.speed_mps);
            self.trend_age_s += dt;
        }
        let settled = self
            .slip_rate
            .slope()
            .is_some_and(|rate| rate.abs() < s.max_slip_rate_mps2);
        let measured = Measured {
            time_s: ctx.time_s,
            speed_mps,
            variance_mps2: noise_var,
            integral_mps: ctx.integral_mps,
        };
        // A wheel unbraked for long is free whatever its trend against v̂ says: then v̂, not
        // the wheel, is drifting (an unlearnt grade or bias), and the gate will say so.
        let free_for_long = self.unbraked_for_s >= s.release_settle_s + s.settle_timeout_s;
        // Only once the trend has had its memory to form is a moving gap a finding, not noise.
        self.unsettled = !braked
            && self.unbraked_for_s >= s.release_settle_s
            && self.trend_age_s >= s.release_settle_s + s.slip_rate_tau_s
            && !settled;
        // Released after a long brake and not seen to spin up, the brake may still hold it at a
        // steady slip (see `release_confirm_braked_s`): a lower bound, as a braked wheel is.
        let spun_up = self.release.is_some_and(|r| r.spun_up());
        if !braked
            && self.unbraked_for_s >= s.release_settle_s
            && (settled || free_for_long)
            && (spun_up || !self.is_unconfirmed(s))
        {
            // A driven or loaded tyre needs slip to carry its force: the more the body
            // accelerates, the less a free wheel is exactly free.
            let slip_std = s.free_rolling_slip_std + s.traction_slip_per_mps2 * traction_accel_mps2;
            let trusted = Measured {
                variance_mps2: noise_var + (slip_std * speed_mps).powi(2) + ctx.free_spread_var,
                ..measured
            };
            self.last_trusted = true;
            // Spun up and settled: free. (A rise alone is not enough: an ABS's release phase
            // rises part of the way and brakes again.)
            if spun_up {
                self.braked_since_free_s = 0.0;
            }
            let traction_slip = s.traction_slip_per_mps2 * traction_accel_mps2;
            match resumed_free {
                // Confirmed free by the brake frame after it: as trusted as a queued reading
                // that waited out the trust delay; this one queues like any other.
                Some(Some(waiting)) => {
                    self.push(trusted);
                    let slip_var =
                        ((s.free_rolling_slip_std + traction_slip) * waiting.speed_mps).powi(2);
                    // Carried to now by the accelerometer's motion since, as a queued reading is.
                    let age_s = (ctx.time_s - waiting.time_s).max(0.0);
                    let carry_var =
                        s.accel_noise_std_mps2.powi(2) * s.accel_sample_period_s * age_s
                            + carry_hold_var;
                    Reading::Resumed {
                        measured: Measured {
                            time_s: ctx.time_s,
                            speed_mps: (waiting.speed_mps + ctx.integral_mps
                                - waiting.integral_mps)
                                .max(0.0),
                            variance_mps2: waiting.variance_mps2
                                + slip_var
                                + ctx.free_spread_var
                                + carry_var,
                            integral_mps: ctx.integral_mps,
                        },
                        common_var: (traction_slip * waiting.speed_mps).powi(2),
                        queued: true,
                    }
                }
                Some(None) => {
                    let onset_std = s.onset_slip_std * speed_mps;
                    let traction_std = traction_slip * speed_mps;
                    Reading::Resumed {
                        measured: Measured {
                            variance_mps2: trusted.variance_mps2 + onset_std.powi(2),
                            ..trusted
                        },
                        common_var: onset_std.powi(2) + traction_std.powi(2),
                        queued: false,
                    }
                }
                None => {
                    self.push(trusted);
                    Reading::Trusted
                }
            }
        } else {
            // Not trusted now: a rejection streak, if any, has ended.
            self.rejected_since_s = None;
            self.applied_s = None;
            self.last_trusted = false;
            lower_bound(s, ctx, measured)
        }
    }

    /// A resuming wheel's reading: `v ≥ R·ω`, and its time and speed for the freshness
    /// checks; its trend and queue wait for a known brake.
    fn resuming_bound(
        &mut self,
        s: &FusionSettings,
        ctx: &Context,
        speed_mps: f64,
        noise_var: f64,
    ) -> Reading {
        self.last_time_s = Some(ctx.time_s);
        self.last_speed_mps = Some(speed_mps);
        self.last_integral_mps = ctx.integral_mps;
        let measured = Measured {
            time_s: ctx.time_s,
            speed_mps,
            variance_mps2: noise_var,
            integral_mps: ctx.integral_mps,
        };
        if let Some(resume) = &mut self.resume {
            resume.waiting = Some(measured);
        }
        lower_bound(s, ctx, measured)
    }

    fn fit(
        &mut self,
        s: &FusionSettings,
        ctx: &Context,
        speed_mps: f64,
        dt: f64,
        noise_var: f64,
        bias_var: f64,
    ) {
        // An ABS holds the slip through its short releases; the fit runs on through them.
        let stop_s = self.stop_s.map_or(0.0, |t| t + dt);
        self.stop_s = Some(stop_s);
        if stop_s < s.held_slip_settle_s {
            return;
        }
        let scatter_var = noise_var + (speed_mps * s.held_slip_wander).powi(2);
        let terms = FixTerms {
            min_span_s: s.held_slip_min_span_s,
            min_spread_mps: s.held_slip_min_spread_mps,
            bias_var,
            wander: s.held_slip_wander,
            correlation_samples: s.held_slip_correlation_s / s.accel_sample_period_s,
        };
        match self
            .held_slip
            .observe(ctx.time_s, ctx.integral_mps, speed_mps, scatter_var, &terms)
        {
            Some(fix) => {
                self.fix = Some((fix, ctx.integral_mps));
                self.fix_time_s = Some(ctx.time_s);
            }
            // A restart drops the fix; between solutions the last one stands (it is carried
            // by the integral, and goes stale after FRESH_S).
            None if self.held_slip.is_new() => {
                self.fix = None;
                self.fix_time_s = None;
            }
            None => {}
        }
    }

    fn push(&mut self, m: Measured) {
        if self.len == PENDING {
            // Full (wheel frames faster than the accelerometer's period, which the delay is
            // validated against): the oldest is dropped.
            self.pop();
        }
        let slot = (self.head + self.len) % PENDING;
        if let Some(p) = self.pending.get_mut(slot) {
            *p = m;
            self.len += 1;
        }
    }

    /// The oldest held measurement if it was taken at or before `due_s`.
    pub fn pop_due(&mut self, due_s: f64) -> Option<Measured> {
        let oldest = *self.pending.get(self.head).filter(|_| self.len > 0)?;
        (oldest.time_s <= due_s + 1e-9)
            .then(|| self.pop())
            .flatten()
    }

    /// Drops the held-slip fit (its integral lost the accelerometer); a new one starts with the
    /// next braked reading.
    pub fn restart_fit(&mut self) {
        self.held_slip = HeldSlipFit::default();
        self.fix = None;
        self.fix_time_s = None;
    }

    /// Whether its last reading was unbraked.
    pub fn is_released(&self) -> bool {
        self.last_time_s.is_some() && self.unbraked_for_s > 0.0
    }

    fn pop(&mut self) -> Option<Measured> {
        if self.len == 0 {
            return None;
        }
        let m = self.pending.get(self.head).copied();
        self.head = (self.head + 1) % PENDING;
        self.len -= 1;
        m
    }
}

/// A wheel's reading (with its noise's variance) as a lower bound on v. Slip only lowers a
/// wheel, but the outer wheel in a turn and a tyre whose radius is off read above v, as a free
/// wheel does: the bound carries the free wheels' spread (at most `bound_spread_max` of the
/// reading) and rolling slip, not the sensor's noise alone. (With the noise alone, an outer
/// rear wheel 0.3 m/s above v in a turn lifted v̂ 0.13 m/s, and the bias with it by 0.22
/// m/s², which then carried v̂ 0.68 m/s off, flagged valid, through the stop: mc-7-0012 of
/// `--realism`.)
fn lower_bound(s: &FusionSettings, ctx: &Context, noisy: Measured) -> Reading {
    let v = noisy.speed_mps;
    let spread_var = ctx.free_spread_var.min((s.bound_spread_max * v).powi(2));
    Reading::LowerBound(Measured {
        variance_mps2: noisy.variance_mps2 + spread_var + (s.free_rolling_slip_std * v).powi(2),
        ..noisy
    })
}
