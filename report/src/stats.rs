//! Order statistics for the reports: median and percentiles of a sample.
//!
//! Non-finite values (NaN) are left out; an empty sample has no statistic (`None`).

/// The `p`-quantile (0 ≤ p ≤ 1) of `values`, linearly interpolated between order statistics
/// (the R-7 / NumPy default): p = 0 is the minimum, p = 1 the maximum.
pub fn quantile(values: &[f64], p: f64) -> Option<f64> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| !v.is_nan()).collect();
    if sorted.is_empty() || !(0.0..=1.0).contains(&p) {
        return None;
    }
    sorted.sort_by(f64::total_cmp);
    let position = p * (sorted.len() - 1) as f64;
    let below = position.floor() as usize;
    let above = position.ceil() as usize;
    let (lo, hi) = (sorted[below], sorted[above]);
    if below == above || lo == hi {
        return Some(lo);
    }
    Some(lo + (hi - lo) * (position - below as f64))
}

/// The median (mean of the middle two for an even count).
pub fn median(values: &[f64]) -> Option<f64> {
    quantile(values, 0.5)
}

/// The largest value.
pub fn max(values: &[f64]) -> Option<f64> {
    quantile(values, 1.0)
}

/// The smallest value.
pub fn min(values: &[f64]) -> Option<f64> {
    quantile(values, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[7.0]), Some(7.0));
    }

    #[test]
    fn empty_and_nan_samples() {
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[f64::NAN]), None);
        assert_eq!(median(&[f64::NAN, 1.0, 3.0]), Some(2.0));
        assert_eq!(quantile(&[1.0], 1.5), None);
    }

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        let v: Vec<f64> = (1..=21).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.95), Some(20.0));
        assert_eq!(min(&v), Some(1.0));
        assert_eq!(max(&v), Some(21.0));
        // 0.95 of 10 values: position 8.55 between 9 and 10.
        let w: Vec<f64> = (1..=10).map(f64::from).collect();
        let p95 = quantile(&w, 0.95).unwrap();
        assert!((p95 - 9.55).abs() < 1e-12, "{p95}");
    }

    #[test]
    fn infinities_sort_to_the_ends() {
        assert_eq!(max(&[1.0, f64::INFINITY]), Some(f64::INFINITY));
        assert_eq!(min(&[1.0, f64::NEG_INFINITY]), Some(f64::NEG_INFINITY));
    }
}
