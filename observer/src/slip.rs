//! Longitudinal wheel slip, eq. (4): λ = (v − ωR)/v.
//!
//! λ is only defined for v > 0. Below `min_speed_mps` the denominator is held at `min_speed_mps`,
//! so the value stays bounded and continuous through standstill; the result is clamped to
//! [−1, 1] (1 is a locked wheel, negative values a wheel spinning faster than the body, which
//! includes rolling backwards at standstill). Callers that need to know report the low-speed
//! regime themselves with [`is_low_speed`].

/// Default speed below which slip is regularised, m/s.
pub const DEFAULT_MIN_SPEED_MPS: f64 = 0.5;

/// Slip of a wheel turning at `wheel_speed_radps` on a body moving at `speed_mps`.
///
/// Never NaN or infinite for finite inputs, and 0 for non-finite ones.
pub fn slip(speed_mps: f64, wheel_speed_radps: f64, radius_m: f64, min_speed_mps: f64) -> f64 {
    let denominator = speed_mps
        .abs()
        .max(min_speed_mps.abs())
        .max(f64::MIN_POSITIVE);
    let slip = (speed_mps - wheel_speed_radps * radius_m) / denominator;
    if slip.is_finite() {
        slip.clamp(-1.0, 1.0)
    } else {
        0.0
    }
}

/// True where slip is regularised rather than the textbook ratio.
pub fn is_low_speed(speed_mps: f64, min_speed_mps: f64) -> bool {
    speed_mps.is_nan() || speed_mps.abs() < min_speed_mps
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn textbook_values_above_min_speed() {
        assert_eq!(slip(20.0, 80.0, 0.25, 0.5), 0.0);
        assert!((slip(20.0, 64.0, 0.25, 0.5) - 0.2).abs() < 1e-12);
        assert_eq!(slip(20.0, 0.0, 0.25, 0.5), 1.0);
    }

    #[test]
    fn standstill_and_lock_are_bounded() {
        assert_eq!(slip(0.0, 0.0, 0.25, 0.5), 0.0);
        assert_eq!(slip(0.0, 10.0, 0.25, 0.5), -1.0);
        assert_eq!(slip(0.1, 0.0, 0.25, 0.5), 0.2);
        assert!(is_low_speed(0.1, 0.5));
        assert!(is_low_speed(f64::NAN, 0.5));
        assert!(!is_low_speed(3.0, 0.5));
    }

    proptest! {
        #[test]
        fn always_finite_and_bounded(v in -1e6f64..1e6, w in -1e6f64..1e6, min in 0.0f64..10.0) {
            let s = slip(v, w, 0.25, min);
            prop_assert!(s.is_finite());
            prop_assert!((-1.0..=1.0).contains(&s));
        }
    }
}
