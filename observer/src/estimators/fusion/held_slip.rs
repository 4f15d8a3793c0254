//! The held-slip fit: the speed from a braked wheel whose slip an ABS holds still.
//!
//! While the slip holds, `R·ω = (1 − λ)·(v₀ + A)`, with `A` the accelerometer integral, corrected
//! by the filter's bias and scale, since the fit began. A least-squares line of R·ω on A has slope `s = 1 − λ`, and
//! the speed now is `z̄/s + (A − Ā)` (the line's mean point carried to now). Its variance is
//! what the fit can honestly claim:
//! - the scatter about the line, per independent sample (the ABS's cycle correlates the
//!   residuals, so a sample counts for `correlation / period` of one);
//! - the slope's error, which reaches the speed as `v̄·Δs/s`: the regression's own, and the
//!   tilt a drifting slip gives, `drift·v̄/ΔA`, which no sample count removes (at a small slip
//!   and a short fit, this is metres per second);
//! - the accelerometer bias not yet known, `Δb`, which tilts the line so that the speed is off
//!   by `Δb·v/|ā|`. Every wheel's fit shares it: [`HeldSlipFix::common_variance_mps2`] keeps
//!   it apart, so that two wheels' fixes can be compared on what is their own
//!   ([`HeldSlipFix::tightest`]).
//!
//! The accelerometer's scale error ε (or the body's pitch) is not in it: the slope absorbs ε,
//! so the fix reads `(1 + ε)·v`, and the filter, which carries ε as a state, weighs it so
//! (`Filter::judge_fix`).

/// How many samples the fit takes between two solutions of its line.
const SOLVE_EVERY: f64 = 4.0;

/// Sums of a braked wheel's R·ω (z) on the accelerometer integral A, from the fit's start.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct HeldSlipFit {
    n: f64,
    a: f64,
    aa: f64,
    z: f64,
    az: f64,
    zz: f64,
    /// Time and integral of the first sample.
    start: Option<(f64, f64)>,
    /// Time of the last sample.
    last_s: f64,
}

/// The least-squares line about its mean point.
#[derive(Debug, Clone, Copy)]
struct Line {
    slope: f64,
    mean_a: f64,
    mean_z: f64,
    /// `Σ(A − Ā)²` and its inverse.
    sxx: f64,
    inv_sxx: f64,
    /// 1 / the number of samples.
    inv_n: f64,
    /// The squared residuals' sum.
    ssr: f64,
}

/// What the fit says of the speed now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct HeldSlipFix {
    /// The speed at the last sample's integral, m/s.
    pub speed_mps: f64,
    /// Its variance, m²/s².
    pub variance_mps2: f64,
    /// The part of it every wheel's fix shares (the accelerometer bias's), m²/s².
    pub common_variance_mps2: f64,
}

impl HeldSlipFix {
    /// The tightest of several wheels' fixes of the same moment, and the variance by which
    /// any other's disputes it: the square of their difference beyond `gate` times the
    /// variance that is their own (less the bias's, which they roughly share: each fix's bias
    /// term scales with the speed it reads, so leaving it out overstates a dispute, the safe
    /// way). Two slips cannot both be held where their fixes disagree by more than the fits
    /// allow; which one is not cannot be told, so the speed's variance must cover the other.
    /// The dispute is returned apart, for the fused speed's variance: added to the fix's own,
    /// it would lower the fix's NIS against the filter and so the doubt it earns there, and
    /// narrow σ (found in review). On snow an ABS let one wheel's slip creep from 12 % to 25 %
    /// over a stop, and that wheel's fix, 0.55 m/s low at 2.4 m/s with σ 0.23, was the
    /// tighter (its bias term scales with the lower speed it reads), while a dry wheel's,
    /// 0.42 m/s above it, was 0.13 off: mc-19-0032 of the Monte Carlo, valid 0.55 m/s off
    /// before.
    pub(super) fn tightest(fixes: &[Option<Self>], gate: f64) -> Option<(Self, f64)> {
        let best = fixes
            .iter()
            .flatten()
            .min_by(|a, b| a.variance_mps2.total_cmp(&b.variance_mps2))?;
        let dispute = fixes
            .iter()
            .flatten()
            .map(|other| {
                (other.speed_mps - best.speed_mps).powi(2)
                    - gate * (other.own_variance_mps2() + best.own_variance_mps2())
            })
            .fold(0.0, f64::max);
        Some((*best, dispute))
    }

    fn own_variance_mps2(&self) -> f64 {
        (self.variance_mps2 - self.common_variance_mps2).max(0.0)
    }
}

/// What the fix's variance is built from, beyond the fit's own data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct FixTerms {
    /// Shortest span of the fit, s.
    pub min_span_s: f64,
    /// Smallest 1σ spread of A over the fit, m/s.
    pub min_spread_mps: f64,
    /// The accelerometer bias's variance now.
    pub bias_var: f64,
    /// 1σ drift of the slip over the fit.
    pub wander: f64,
    /// Samples per independent residual.
    pub correlation_samples: f64,
}

impl HeldSlipFit {
    fn add(&mut self, time_s: f64, integral_mps: f64, z: f64) {
        let (_, a0) = *self.start.get_or_insert((time_s, integral_mps));
        let a = integral_mps - a0;
        self.n += 1.0;
        self.a += a;
        self.aa += a * a;
        self.z += z;
        self.az += a * z;
        self.zz += z * z;
        self.last_s = time_s;
    }

    /// Adds a sample and, every `SOLVE_EVERY` samples, returns the fix at it. If the wheel has not been holding its slip
    /// (its scatter about the line is over four times `scatter_var`, the sensor's noise plus
    /// the slip's wander: a slip that rises and then holds, or an ABS cycling deeply, bends
    /// R·ω away from any line), the fit starts again from this sample and there is no fix.
    pub(super) fn observe(
        &mut self,
        time_s: f64,
        integral_mps: f64,
        z: f64,
        scatter_var: f64,
        terms: &FixTerms,
    ) -> Option<HeldSlipFix> {
        self.add(time_s, integral_mps, z);
        // The line is solved every few samples only: it is the costliest step of a braked
        // reading, and the fix between two solutions is carried by the integral anyway.
        if self.n % SOLVE_EVERY != 0.0 {
            return None;
        }
        let line = self.line()?;
        // The scatter per sample, ssr / (n − 2), against four times what it should be.
        if line.ssr > 4.0 * scatter_var * (self.n - 2.0) {
            *self = Self::default();
            self.add(time_s, integral_mps, z);
            return None;
        }
        self.fix_on(&line, integral_mps, terms)
    }

    /// Whether the fit has just started (no line yet).
    pub(super) fn is_new(&self) -> bool {
        self.n < 10.0
    }

    fn line(&self) -> Option<Line> {
        if self.n < 10.0 {
            return None;
        }
        // One division per quantity at most: this runs on every braked reading.
        let inv_n = 1.0 / self.n;
        let mean_a = self.a * inv_n;
        let mean_z = self.z * inv_n;
        let sxx = self.aa - self.a * mean_a;
        if sxx <= 0.0 {
            return None;
        }
        let inv_sxx = 1.0 / sxx;
        let sxz = self.az - self.a * mean_z;
        let szz = self.zz - self.z * mean_z;
        let slope = sxz * inv_sxx;
        let ssr = (szz - slope * sxz).max(0.0);
        Some(Line {
            slope,
            mean_a,
            mean_z,
            sxx,
            inv_sxx,
            inv_n,
            ssr,
        })
    }

    /// The fix at `integral_mps` (the integral now), once the fit spans `min_span_s`, A has
    /// spread enough to tell slope from intercept, and the slope is a slip's (−2 % to 50 %).
    #[cfg(test)]
    fn fix(&self, integral_mps: f64, terms: &FixTerms) -> Option<HeldSlipFix> {
        self.fix_on(&self.line()?, integral_mps, terms)
    }

    fn fix_on(&self, line: &Line, integral_mps: f64, terms: &FixTerms) -> Option<HeldSlipFix> {
        let (t0, a0) = self.start?;
        let span_s = self.last_s - t0;
        let spread = (line.sxx * line.inv_n).sqrt();
        if span_s < terms.min_span_s
            || spread < terms.min_spread_mps
            || !(0.5..=1.02).contains(&line.slope)
        {
            return None;
        }
        let inv_s = 1.0 / line.slope;
        let a_now = integral_mps - a0;
        let mean_speed = line.mean_z * inv_s;
        let speed_mps = mean_speed + (a_now - line.mean_a);
        let sigma2 = line.ssr / (self.n - 2.0) * terms.correlation_samples.max(1.0);
        let mean_var = sigma2 * line.inv_n * inv_s * inv_s;
        // ΔA: the spread of a uniform sweep, √12·σ_A; the drift tilts the slope by drift·v̄/ΔA.
        let drift_tilt = terms.wander * mean_speed / (12.0f64.sqrt() * spread);
        let slope_var = sigma2 * line.inv_sxx + drift_tilt * drift_tilt;
        let slope_term = (mean_speed * inv_s).powi(2) * slope_var;
        let mean_decel = (a_now.abs() / span_s.max(1e-3)).max(0.1);
        let bias_term = terms.bias_var * (speed_mps / mean_decel).powi(2);
        let variance_mps2 = mean_var + slope_term + bias_term;
        (speed_mps.is_finite() && variance_mps2.is_finite()).then_some(HeldSlipFix {
            speed_mps,
            variance_mps2,
            common_variance_mps2: bias_term,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn terms() -> FixTerms {
        FixTerms {
            min_span_s: 0.1,
            min_spread_mps: 0.3,
            bias_var: 0.0,
            wander: 0.0,
            correlation_samples: 1.0,
        }
    }

    #[test]
    fn a_held_slip_gives_the_speed() {
        let mut fit = HeldSlipFit::default();
        let v = |t: f64| 30.0 - 9.0 * t;
        for k in 0..100 {
            let t = f64::from(k) * 0.01;
            fit.add(t, -9.0 * t, 0.8 * v(t));
        }
        let fix = fit.fix(-9.0 * 0.99, &terms()).expect("a fix");
        assert!((fix.speed_mps - v(0.99)).abs() < 1e-9, "{fix:?}");
    }

    #[test]
    fn a_slip_still_rising_is_not_held() {
        let line = |t: f64| 0.8 * (30.0 - 9.0 * t);
        let rising = |t: f64| (1.0 - 0.2 * (t / 0.3).min(1.0)) * (30.0 - 9.0 * t);
        let noise_var = 0.03f64.powi(2) + (0.01 * 24.0f64).powi(2);
        for (z, holds) in [(&line as &dyn Fn(f64) -> f64, true), (&rising, false)] {
            let mut fit = HeldSlipFit::default();
            let mut restarted = false;
            for k in 0..100 {
                let t = f64::from(k) * 0.01;
                fit.observe(t, -9.0 * t, z(t), noise_var, &terms());
                restarted |= fit.n < 10.0 && k >= 10;
            }
            assert_eq!(!restarted, holds);
        }
    }

    #[test]
    fn a_drifting_slip_is_covered_by_the_wander_term() {
        // The slip drifts from 0.10 to 0.11 over a 0.5 s fit: the fitted line is tilted and
        // the fix is off by about v̄²·δ/(s·ΔA) ≈ 28²·0.01/(0.9·4.5) ≈ 1.9 m/s. A wander of
        // 0.01 must say so.
        let v = |t: f64| 30.0 - 9.0 * t;
        let mut fit = HeldSlipFit::default();
        for k in 0..50 {
            let t = f64::from(k) * 0.01;
            let slip = 0.10 + 0.01 * t / 0.5;
            fit.add(t, -9.0 * t, (1.0 - slip) * v(t));
        }
        let now = -9.0 * 0.49;
        let error = fit.fix(now, &terms()).expect("a fix").speed_mps - v(0.49);
        assert!(error.abs() > 1.0, "the drift tilts the fix: {error}");
        let covered = fit
            .fix(
                now,
                &FixTerms {
                    wander: 0.01,
                    ..terms()
                },
            )
            .expect("a fix");
        assert!(
            error.abs() <= 3.0 * covered.variance_mps2.sqrt(),
            "error {error} against σ {}",
            covered.variance_mps2.sqrt()
        );
    }

    fn fix(speed_mps: f64, std_mps: f64, common_std_mps: f64) -> Option<HeldSlipFix> {
        Some(HeldSlipFix {
            speed_mps,
            variance_mps2: std_mps * std_mps,
            common_variance_mps2: common_std_mps * common_std_mps,
        })
    }

    #[test]
    fn fixes_that_agree_leave_the_tightest_as_it_is() {
        let fixes = [
            fix(10.0, 0.3, 0.2),
            None,
            fix(10.1, 0.4, 0.2),
            fix(9.9, 0.5, 0.1),
        ];
        assert_eq!(
            HeldSlipFix::tightest(&fixes, 2.0),
            fixes[0].map(|f| (f, 0.0))
        );
        assert_eq!(HeldSlipFix::tightest(&[None, None], 2.0), None);
    }

    #[test]
    fn a_disputed_fix_covers_the_other() {
        // mc-19-0032 at 3.61 s: a snow wheel's fix 1.885 (σ 0.231, of it 0.216 the bias's)
        // and a dry wheel's 2.302 (σ 0.267, 0.263 the bias's); the truth 2.43. Their
        // difference is within their whole σ but far beyond what is their own.
        let fixes = [fix(1.885, 0.231, 0.216), fix(2.302, 0.267, 0.263)];
        let (used, dispute) = HeldSlipFix::tightest(&fixes, 2.0).expect("a fix");
        assert_eq!(used, fixes[0].expect("a fix"));
        let sigma = (used.variance_mps2 + dispute).sqrt();
        assert!(sigma > 0.3, "no longer valid: σ {sigma}");
        assert!((2.43 - used.speed_mps).abs() <= 3.0 * sigma);
        // The same two as honest neighbours, their own σ wide enough: no dispute.
        let fixes = [fix(1.885, 0.3, 0.1), fix(2.302, 0.35, 0.1)];
        assert_eq!(
            HeldSlipFix::tightest(&fixes, 2.0),
            fixes[0].map(|f| (f, 0.0))
        );
    }
}
