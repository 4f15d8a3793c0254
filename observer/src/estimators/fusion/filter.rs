//! The Kalman filter on `x = [v, b]`: body speed and accelerometer bias, `v' = a_m − b`.
//!
//! It knows nothing of wheels or brakes: it is propagated with an acceleration and takes
//! measurements of v, each with its variance, through one gated update, plus the one-sided
//! update of a lower bound.

use nalgebra::{Matrix2, Vector2};

/// What a gated update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Gate {
    /// Fused.
    Applied,
    /// Its normalised innovation squared exceeded the gate: not fused.
    Rejected,
}

/// The filter's state and covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Filter {
    pub x: Vector2<f64>,
    pub p: Matrix2<f64>,
}

impl Filter {
    /// Starts at `speed_mps` (variance `speed_var`) with a zero bias of variance `bias_var`.
    pub fn new(speed_mps: f64, speed_var: f64, bias_var: f64) -> Self {
        Self {
            x: Vector2::new(speed_mps, 0.0),
            p: Matrix2::new(speed_var, 0.0, 0.0, bias_var),
        }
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

    /// Propagates by `dt` with acceleration `accel` (bias-corrected by the state when
    /// `through_bias`), adding `q_v` to v's variance and `q_b` to b's.
    pub fn predict(&mut self, dt: f64, accel: f64, through_bias: bool, q_v: f64, q_b: f64) {
        if through_bias {
            self.x[0] += (accel - self.x[1]) * dt;
            let f = Matrix2::new(1.0, -dt, 0.0, 1.0);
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
    /// takes `bias_gain` (0 to 1) of its optimal gain: less where the measurement's error may
    /// be a step it shares with the samples around it (a drive change), which the optimal
    /// gain would read as a bias. The covariance is that of the gain used (the Joseph form
    /// holds for any gain), so it stays honest.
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
        let (p00, p01, p11) = (self.p[(0, 0)], self.p[(1, 0)], self.p[(1, 1)]);
        let (k0, k1) = (p00 / s, bias_gain * p01 / s);
        let innovation = z - self.x[0];
        self.x[0] += k0 * innovation;
        self.x[1] = (self.x[1] + k1 * innovation).clamp(-max_bias, max_bias);
        // The Joseph form (I − KH)P(I − KH)ᵀ + K r Kᵀ, written out for H = [1 0]: it stays
        // symmetric and positive whatever the rounding.
        let a = 1.0 - k0;
        let n00 = a * a * p00 + k0 * k0 * r;
        let n01 = a * (p01 - k1 * p00) + k0 * k1 * r;
        let n11 = p11 - 2.0 * k1 * p01 + k1 * k1 * p00 + k1 * k1 * r;
        self.p = Matrix2::new(n00, n01, n01, n11);
    }

    /// A lower bound: `v ≥ z`, the bound read with noise of variance `r`. Only a clear
    /// violation counts (v̂ below `z − k·√r`): the estimate is then projected onto the bound
    /// (`z − k·√r`, the state moved along its covariance, so the bias moves with v), and its
    /// covariance is kept, since a bound says how slow the vehicle is not, never how fast it
    /// is. A bound v̂ already meets says nothing new: every braked sample bounds the same slip.
    /// The bias moves by `bias_gain` (0 to 1) of its share, as in [`Self::update`].
    /// Returns whether it applied.
    pub fn bound(&mut self, z: f64, r: f64, k: f64, max_bias: f64, bias_gain: f64) -> bool {
        let floor = z - k * r.max(0.0).sqrt();
        let p_vv = self.p[(0, 0)];
        if !(floor > self.x[0] && p_vv.is_finite() && p_vv > 0.0) {
            return false;
        }
        let step = floor - self.x[0];
        self.x[1] += bias_gain.clamp(0.0, 1.0) * self.p[(1, 0)] / p_vv * step;
        self.x[1] = self.x[1].clamp(-max_bias, max_bias);
        self.x[0] = floor;
        true
    }

    /// The posterior of v if `z` (variance `r`) were fused, without fusing it.
    pub fn fused_with(&self, z: f64, r: f64) -> (f64, f64) {
        let p = self.speed_var();
        let s = p + r;
        if !(s.is_finite() && s > 0.0) {
            return (self.x[0], p);
        }
        (self.x[0] + p / s * (z - self.x[0]), p * r / s)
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
        let mut f = Filter::new(20.0, 1.0, 0.01);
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
        let mut f = Filter::new(20.0, 0.01, 0.01);
        assert_eq!(f.update(25.0, 0.01, 16.0, 1.0, 1.0), Gate::Rejected);
        assert_eq!(f.speed(), 20.0);
        assert_eq!(f.update(20.1, 0.01, 16.0, 1.0, 1.0), Gate::Applied);
        assert!((f.speed() - 20.05).abs() < 1e-9);
    }

    #[test]
    fn a_bias_gain_of_zero_moves_the_speed_alone_and_keeps_the_covariance_honest() {
        let mut f = Filter::new(20.0, 0.04, 0.01);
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

    proptest::proptest! {
        /// For any bias gain, the update's covariance is the matrix form
        /// (I − KH)P(I − KH)ᵀ + K r Kᵀ, symmetric and positive definite, and the bias's
        /// variance never drops below what the optimal gain leaves.
        #[test]
        fn any_bias_gain_keeps_the_covariance_honest(
            p00 in 0.001f64..10.0,
            p11 in 0.001f64..1.0,
            rho in -0.95f64..0.95,
            r in 0.001f64..10.0,
            g in 0.0f64..=1.0,
        ) {
            let p01 = rho * (p00 * p11).sqrt();
            let mut f = Filter::new(20.0, p00, p11);
            f.p[(0, 1)] = p01;
            f.p[(1, 0)] = p01;
            let mut optimal = f;
            let prior = f.p;
            f.update(20.1, r, f64::INFINITY, 10.0, g);
            optimal.update(20.1, r, f64::INFINITY, 10.0, 1.0);
            let s = p00 + r;
            let k = nalgebra::Vector2::new(p00 / s, g * p01 / s);
            let h = nalgebra::RowVector2::new(1.0, 0.0);
            let a = nalgebra::Matrix2::identity() - k * h;
            let expected = a * prior * a.transpose() + k * r * k.transpose();
            proptest::prop_assert!((f.p - expected).abs().max() < 1e-9 * (1.0 + p00));
            proptest::prop_assert!((f.p[(0, 1)] - f.p[(1, 0)]).abs() < 1e-12);
            let det = f.p[(0, 0)] * f.p[(1, 1)] - f.p[(0, 1)] * f.p[(1, 0)];
            proptest::prop_assert!(f.p[(0, 0)] > 0.0 && det > 0.0);
            proptest::prop_assert!(f.bias_var() >= optimal.bias_var() - 1e-12);
        }
    }
}
