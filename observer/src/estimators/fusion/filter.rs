//! The Kalman filter on `x = [v, b, k]`: body speed, accelerometer bias and the
//! accelerometer's scale error. A reading `a_m = (1 + k)·a + b` gives, to first order in k,
//! `v' = (a_m − b)·(1 − k)`.
//!
//! The scale error is a state, not noise: it carries v̂ off by `k·Δv` over a stop, the same
//! sign all the way, and only a measurement that sees it (a free wheel while the speed changes,
//! a held-slip fix, which reads `(1 + k)·v`) tells it. Its variance is what makes σ grow with
//! the speed lost since the last anchor, and what lets a fix and the integral, which a scale
//! error moves opposite ways, correct each other.
//!
//! It knows nothing of wheels or brakes: it is propagated with an acceleration and takes
//! measurements of v, each with its variance, through one gated update, plus the one-sided
//! update of a lower bound.

use nalgebra::{Matrix3, RowVector3, Vector3};

/// The largest scale error the state may take, relative: beyond it the plausibility check
/// has long left the accelerometer out.
const MAX_SCALE_ERROR: f64 = 0.5;

/// What a gated update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Gate {
    /// Fused.
    Applied,
    /// Its normalised innovation squared exceeded the gate: not fused.
    Rejected,
}

/// A held-slip fix as the filter sees it ([`Filter::judge_fix`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct FixJudgement {
    /// Its normalised innovation squared.
    pub nis: f64,
    /// The posterior of v, were it fused.
    pub speed_mps: f64,
    pub speed_var: f64,
    /// The fix's variance about v̂'s error: its own and that of its scale error (what the
    /// innovation's variance holds beyond v̂'s).
    pub fix_var: f64,
}

/// The filter's state and covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Filter {
    pub x: Vector3<f64>,
    pub p: Matrix3<f64>,
}

impl Filter {
    /// Starts at `speed_mps` (variance `speed_var`) with a zero bias of variance `bias_var`
    /// and a zero scale error of variance `scale_var`.
    pub fn new(speed_mps: f64, speed_var: f64, bias_var: f64, scale_var: f64) -> Self {
        Self {
            x: Vector3::new(speed_mps, 0.0, 0.0),
            p: Matrix3::from_diagonal(&Vector3::new(speed_var, bias_var, scale_var)),
        }
    }

    /// Starts afresh at `speed_mps` (variance `speed_var`, a zero bias of variance
    /// `bias_var`), keeping what this filter knows of the scale error: the sensor is the same.
    pub fn restarted(&self, speed_mps: f64, speed_var: f64, bias_var: f64) -> Self {
        let mut f = Self::new(speed_mps, speed_var, bias_var, self.p[(2, 2)]);
        f.keep_scale_of(self);
        f
    }

    /// Takes `other`'s scale error and its variance (decorrelated from the rest), where both
    /// are finite and the variance positive; else keeps its own.
    pub fn keep_scale_of(&mut self, other: &Filter) {
        let (k, var) = (other.x[2], other.p[(2, 2)]);
        if k.is_finite() && var.is_finite() && var > 0.0 {
            self.x[2] = k;
            self.reset_scale_row(var);
        }
    }

    /// Forgets what was learnt of the scale error: 0, with variance `var` and no correlation.
    pub fn reset_scale(&mut self, var: f64) {
        self.x[2] = 0.0;
        self.reset_scale_row(var);
    }

    fn reset_scale_row(&mut self, var: f64) {
        for i in 0..2 {
            self.p[(i, 2)] = 0.0;
            self.p[(2, i)] = 0.0;
        }
        self.p[(2, 2)] = var;
    }

    pub fn speed(&self) -> f64 {
        self.x[0]
    }

    pub fn speed_var(&self) -> f64 {
        self.p[(0, 0)].max(0.0)
    }

    pub fn bias(&self) -> f64 {
        self.x[1]
    }

    pub fn bias_var(&self) -> f64 {
        self.p[(1, 1)].max(0.0)
    }

    /// The scale error k, relative.
    pub fn scale(&self) -> f64 {
        self.x[2]
    }

    /// Moves the scale error by `dk` (what a sensor found faulty had moved it by is undone).
    pub fn shift_scale(&mut self, dk: f64) {
        if dk.is_finite() {
            self.x[2] = (self.x[2] + dk).clamp(-MAX_SCALE_ERROR, MAX_SCALE_ERROR);
        }
    }

    #[cfg(test)]
    pub fn scale_var(&self) -> f64 {
        self.p[(2, 2)].max(0.0)
    }

    /// The reading `accel` as the body's acceleration, by the state's bias and scale.
    pub fn corrected(&self, accel: f64) -> f64 {
        (accel - self.x[1]) * (1.0 - self.x[2])
    }

    /// Propagates by `dt` with acceleration `accel` (a reading, corrected by the state's
    /// bias and scale, when `through_bias`), adding `q_v` to v's variance and `q_b` to b's.
    /// `scale_input` is the bias-corrected acceleration the scale error multiplies, smoothed:
    /// the Jacobian is taken at the best guess of the true acceleration, not at the reading's
    /// noise.
    pub fn predict(
        &mut self,
        dt: f64,
        accel: f64,
        scale_input: f64,
        through_bias: bool,
        noise: (f64, f64),
    ) {
        let (q_v, q_b) = noise;
        if through_bias {
            let c = accel - self.x[1];
            self.x[0] += c * (1.0 - self.x[2]) * dt;
            let f = Matrix3::new(
                1.0,
                -(1.0 - self.x[2]) * dt,
                -scale_input * dt,
                0.0,
                1.0,
                0.0,
                0.0,
                0.0,
                1.0,
            );
            self.p = f * self.p * f.transpose();
        } else {
            self.x[0] += accel * dt;
        }
        // Not `max`: a NaN must stay NaN, for the caller to see and reset.
        if self.x[0] < 0.0 {
            self.x[0] = 0.0;
        }
        self.p[(0, 0)] += q_v;
        self.p[(1, 1)] += q_b;
    }

    /// Adds `var` to the bias's variance (its uncertainty grew).
    pub fn widen_bias(&mut self, var: f64) {
        self.p[(1, 1)] += var;
    }

    /// Adds `var` to the scale error's variance (what was learnt of it is in doubt).
    pub fn widen_scale(&mut self, var: f64) {
        self.p[(2, 2)] += var;
    }

    /// Adds `var` to the speed's variance.
    pub fn widen_speed(&mut self, var: f64) {
        self.p[(0, 0)] += var;
    }

    /// The normalised innovation squared of a measurement `z` of v with variance `r`.
    pub fn nis(&self, z: f64, r: f64) -> f64 {
        let s = self.speed_var() + r;
        (z - self.x[0]).powi(2) / s.max(f64::MIN_POSITIVE)
    }

    /// Fuses a measurement `z` of v with variance `r` if its NIS is within `gate`. The bias
    /// and the scale take `bias_gain` (0 to 1) of their optimal gains: less where the
    /// measurement's error may be a step it shares with the samples around it (a drive
    /// change), which the optimal gain would read as a bias. The covariance is that of the
    /// gain used (the Joseph form holds for any gain), so it stays honest.
    pub fn update(&mut self, z: f64, r: f64, gate: f64, max_bias: f64, bias_gain: f64) -> Gate {
        // A NaN innovation is no evidence either: it fails the gate.
        let within = self.nis(z, r) <= gate;
        if !within {
            return Gate::Rejected;
        }
        self.apply(z, r, max_bias, bias_gain.clamp(0.0, 1.0));
        Gate::Applied
    }

    fn apply(&mut self, z: f64, r: f64, max_bias: f64, bias_gain: f64) {
        let s = self.p[(0, 0)] + r;
        if !(s.is_finite() && s > 0.0) {
            return;
        }
        let column = self.p.column(0) / s;
        let k = Vector3::new(column[0], bias_gain * column[1], bias_gain * column[2]);
        let innovation = z - self.x[0];
        self.x += k * innovation;
        self.clamp_sensor(max_bias);
        // The Joseph form (I − KH)P(I − KH)ᵀ + K r Kᵀ, H = [1 0 0]: it stays symmetric and
        // positive whatever the rounding, and honest for any gain.
        let a = Matrix3::identity() - k * RowVector3::new(1.0, 0.0, 0.0);
        let p = a * self.p * a.transpose() + k * r * k.transpose();
        self.p = 0.5 * (p + p.transpose());
    }

    fn clamp_sensor(&mut self, max_bias: f64) {
        self.x[1] = self.x[1].clamp(-max_bias, max_bias);
        self.x[2] = self.x[2].clamp(-MAX_SCALE_ERROR, MAX_SCALE_ERROR);
    }

    /// A lower bound: `v ≥ z`, the bound read with noise of variance `r`. Only a clear
    /// violation counts (v̂ below `z − k·√r`): the estimate is then projected onto the bound
    /// (`z − k·√r`, the state moved along its covariance, so the bias and scale move with v),
    /// and its covariance is kept, since a bound says how slow the vehicle is not, never how
    /// fast it is. A bound v̂ already meets says nothing new: every braked sample bounds the
    /// same slip. The bias and scale move by `bias_gain` (0 to 1) of their share, as in
    /// [`Self::update`]. Returns whether it applied.
    pub fn bound(&mut self, z: f64, r: f64, k: f64, max_bias: f64, bias_gain: f64) -> bool {
        let floor = z - k * r.max(0.0).sqrt();
        let p_vv = self.p[(0, 0)];
        if !(floor > self.x[0] && p_vv.is_finite() && p_vv > 0.0) {
            return false;
        }
        let step = floor - self.x[0];
        let g = bias_gain.clamp(0.0, 1.0) * step / p_vv;
        self.x[1] += g * self.p[(1, 0)];
        self.x[2] += g * self.p[(2, 0)];
        self.clamp_sensor(max_bias);
        self.x[0] = floor;
        true
    }

    /// A held-slip fix `z` of v (variance `r`, its own errors), judged without fusing it
    /// (it summarises all its samples, so it never enters the state). The fit's slope absorbs
    /// the scale error the integral carries, so the fix reads `(1 + δk)·v` for the error δk
    /// of the state's scale: `z − v̂ = δv + v·δk`, H = [1, 0, v̂]. A scale error moves the
    /// integral and the fix opposite ways, and this is what lets them tell it.
    pub fn judge_fix(&self, z: f64, r: f64) -> FixJudgement {
        let h = RowVector3::new(1.0, 0.0, self.x[0].max(0.0));
        let ph = self.p * h.transpose();
        let s = (h * ph)[0] + r;
        let p = self.speed_var();
        if !(s.is_finite() && s > 0.0) {
            return FixJudgement {
                nis: f64::INFINITY,
                speed_mps: self.x[0],
                speed_var: p,
                fix_var: f64::INFINITY,
            };
        }
        let innovation = z - self.x[0];
        FixJudgement {
            nis: innovation * innovation / s,
            speed_mps: self.x[0] + ph[0] / s * innovation,
            speed_var: (p - ph[0] * ph[0] / s).max(0.0),
            fix_var: (s - p).max(r),
        }
    }

    pub fn is_finite(&self) -> bool {
        self.x.iter().chain(self.p.iter()).all(|v| v.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clearly_violated_bound_lifts_the_mean_and_a_met_one_does_nothing() {
        let mut f = Filter::new(20.0, 1.0, 0.01, 0.0);
        assert!(!f.bound(19.0, 0.01, 3.0, 1.0, 1.0));
        assert!(
            !f.bound(20.2, 0.01, 3.0, 1.0, 1.0),
            "within the reading's noise"
        );
        assert_eq!(f.speed(), 20.0);
        assert!(f.bound(22.0, 0.01, 3.0, 1.0, 1.0));
        assert!((f.speed() - 21.7).abs() < 1e-9, "{}", f.speed());
        assert_eq!(f.speed_var(), 1.0, "a bound does not say how fast");
    }

    #[test]
    fn the_gate_rejects_an_outlier() {
        let mut f = Filter::new(20.0, 0.01, 0.01, 0.0);
        assert_eq!(f.update(25.0, 0.01, 16.0, 1.0, 1.0), Gate::Rejected);
        assert_eq!(f.speed(), 20.0);
        assert_eq!(f.update(20.1, 0.01, 16.0, 1.0, 1.0), Gate::Applied);
        assert!((f.speed() - 20.05).abs() < 1e-9);
    }

    #[test]
    fn a_bias_gain_of_zero_moves_the_speed_alone_and_keeps_the_covariance_honest() {
        let mut f = Filter::new(20.0, 0.04, 0.01, 0.0);
        f.p[(1, 0)] = 0.015;
        f.p[(0, 1)] = 0.015;
        let mut g = f;
        let mut h = f;
        assert_eq!(f.update(20.3, 0.04, 16.0, 1.0, 0.0), Gate::Applied);
        assert_eq!(g.update(20.3, 0.04, 16.0, 1.0, 1.0), Gate::Applied);
        assert_eq!(f.bias(), 0.0, "the bias is not taught");
        assert!(g.bias() > 0.05, "with the full gain it is: {}", g.bias());
        assert!(
            (f.speed() - g.speed()).abs() < 1e-12,
            "the speed's gain is the same"
        );
        // The bias's variance is not narrowed by a measurement it did not take.
        assert!((f.bias_var() - 0.01).abs() < 1e-12, "{}", f.bias_var());
        assert!(g.bias_var() < 0.01);
        let det = f.p[(0, 0)] * f.p[(1, 1)] - f.p[(1, 0)] * f.p[(0, 1)];
        assert!(det > 0.0 && (f.p[(1, 0)] - f.p[(0, 1)]).abs() < 1e-15);
        assert!(h.bound(22.0, 0.01, 3.0, 1.0, 0.0));
        assert_eq!(h.bias(), 0.0);
    }

    /// An accelerometer that reads 3 % low through a stop from 30 m/s, braked at 9 m/s² with
    /// the slip held: the integral ends ε·Δv high and a held-slip fix ε·v low. The fix judged
    /// through the scale state recovers v, where a fix taken as a plain measurement of v
    /// lands between the two, wrong by more than either claims.
    #[test]
    fn a_fix_and_the_integral_tell_a_scale_error() {
        let (sigma_k, scale) = (0.03, 0.97);
        let mut f = Filter::new(30.0, 0.01, 1e-4, sigma_k * sigma_k);
        let (mut v, dt) = (30.0, 0.01);
        while v > 5.0 {
            v -= 9.0 * dt;
            f.predict(dt, scale * -9.0, scale * -9.0, true, (0.0, 0.0));
        }
        let drift = f.speed() - v;
        assert!((drift - 0.03 * 25.0).abs() < 0.01, "{drift}");
        // σ covers the scale's prior over the 24.25 m/s of reading integrated.
        assert!(f.speed_var().sqrt() >= sigma_k * 24.25 * 0.99);
        let fix = scale * v;
        let j = f.judge_fix(fix, 0.01);
        assert!(j.nis < 4.0, "{}", j.nis);
        assert!((j.speed_mps - v).abs() < 0.1, "{} vs {v}", j.speed_mps);
        assert!((j.speed_mps - v).abs() <= 3.0 * j.speed_var.sqrt());
        // A filter that knows nothing cannot judge: no NIS passes.
        let mut lost = f;
        lost.p[(0, 0)] = f64::NAN;
        assert_eq!(lost.judge_fix(fix, 0.01).nis, f64::INFINITY);
    }

    proptest::proptest! {
        /// For any bias gain, the update's covariance is the matrix form
        /// (I − KH)P(I − KH)ᵀ + K r Kᵀ, symmetric and positive definite, and the bias's
        /// and the scale's variances never drop below what the optimal gain leaves.
        #[test]
        fn any_bias_gain_keeps_the_covariance_honest(
            p00 in 0.001f64..10.0,
            p11 in 0.001f64..1.0,
            p22 in 0.0001f64..0.01,
            rho in -0.95f64..0.95,
            rho_k in -0.6f64..0.6,
            rho_bk in -0.6f64..0.6,
            r in 0.001f64..10.0,
            g in 0.0f64..=1.0,
        ) {
            let p01 = rho * (p00 * p11).sqrt();
            let p02 = rho_k * (p00 * p22).sqrt();
            let mut f = Filter::new(20.0, p00, p11, p22);
            f.p[(0, 1)] = p01;
            f.p[(1, 0)] = p01;
            f.p[(0, 2)] = p02;
            f.p[(2, 0)] = p02;
            let p12 = rho_bk * (p11 * p22).sqrt();
            f.p[(1, 2)] = p12;
            f.p[(2, 1)] = p12;
            proptest::prop_assume!(f.p.cholesky().is_some());
            let mut optimal = f;
            let prior = f.p;
            f.update(20.1, r, f64::INFINITY, 10.0, g);
            optimal.update(20.1, r, f64::INFINITY, 10.0, 1.0);
            let s = p00 + r;
            let k = Vector3::new(p00 / s, g * p01 / s, g * p02 / s);
            let h = RowVector3::new(1.0, 0.0, 0.0);
            let a = Matrix3::identity() - k * h;
            let expected = a * prior * a.transpose() + k * r * k.transpose();
            proptest::prop_assert!((f.p - expected).abs().max() < 1e-9 * (1.0 + p00));
            proptest::prop_assert!((f.p - f.p.transpose()).abs().max() < 1e-12);
            proptest::prop_assert!(f.p.cholesky().is_some(), "positive definite");
            proptest::prop_assert!(f.bias_var() >= optimal.bias_var() - 1e-12);
            proptest::prop_assert!(f.scale_var() >= optimal.scale_var() - 1e-12);
        }
    }
}
