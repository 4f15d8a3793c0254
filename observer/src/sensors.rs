//! Sensor models: Gaussian noise, bias, gain error and window averaging, seeded and pure.
//!
//! A sample is the true signal averaged over its sample window (the anti-alias filtering an
//! ECU does; point samples at 100 Hz alias the 13–48 Hz ABS torque ripple), times the gain,
//! plus the bias, plus white noise.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Error model of one sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorError {
    /// Standard deviation of the white noise, in the signal's unit.
    pub noise_std: f64,
    /// Constant offset.
    pub bias: f64,
    /// Multiplicative gain (1 = exact).
    pub gain: f64,
}

impl SensorError {
    /// A perfect sensor.
    pub const EXACT: SensorError = SensorError {
        noise_std: 0.0,
        bias: 0.0,
        gain: 1.0,
    };
}

/// A noisy sensor with its own reproducible random stream.
#[derive(Debug, Clone)]
pub struct Sensor {
    error: SensorError,
    rng: ChaCha8Rng,
    noise: Option<Normal<f64>>,
    sum: f64,
    count: u32,
}

impl Sensor {
    /// A sensor whose noise stream is determined by `seed` and `stream` (one stream per sensor).
    pub fn new(error: SensorError, seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        let noise = (error.noise_std.is_finite() && error.noise_std > 0.0)
            .then(|| Normal::new(0.0, error.noise_std).ok())
            .flatten();
        Self {
            error,
            rng,
            noise,
            sum: 0.0,
            count: 0,
        }
    }

    /// Adds a true value to the current averaging window.
    pub fn accumulate(&mut self, true_value: f64) {
        self.sum += true_value;
        self.count += 1;
    }

    /// Closes the window and returns the measured sample.
    pub fn sample(&mut self) -> f64 {
        let mean = if self.count == 0 {
            0.0
        } else {
            self.sum / f64::from(self.count)
        };
        self.sum = 0.0;
        self.count = 0;
        self.measure(mean)
    }

    /// Measures a value directly (a point sample).
    pub fn measure(&mut self, true_value: f64) -> f64 {
        let noise = self.noise.map_or(0.0, |n| n.sample(&mut self.rng));
        true_value * self.error.gain + self.error.bias + noise
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream() {
        let e = SensorError {
            noise_std: 1.0,
            bias: 0.5,
            gain: 1.0,
        };
        let mut a = Sensor::new(e, 7, 1);
        let mut b = Sensor::new(e, 7, 1);
        let mut c = Sensor::new(e, 7, 2);
        let xa: Vec<f64> = (0..10).map(|_| a.measure(0.0)).collect();
        let xb: Vec<f64> = (0..10).map(|_| b.measure(0.0)).collect();
        let xc: Vec<f64> = (0..10).map(|_| c.measure(0.0)).collect();
        assert_eq!(xa, xb);
        assert_ne!(xa, xc);
    }

    #[test]
    fn window_average_bias_and_gain() {
        let mut s = Sensor::new(
            SensorError {
                noise_std: 0.0,
                bias: 1.0,
                gain: 2.0,
            },
            1,
            0,
        );
        for v in [1.0, 2.0, 3.0] {
            s.accumulate(v);
        }
        assert_eq!(s.sample(), 2.0 * 2.0 + 1.0);
    }

    #[test]
    fn noise_has_the_requested_std() {
        let mut s = Sensor::new(
            SensorError {
                noise_std: 0.1,
                bias: 0.0,
                gain: 1.0,
            },
            3,
            0,
        );
        let n = 20000;
        let xs: Vec<f64> = (0..n).map(|_| s.measure(0.0)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.003);
        assert!((var.sqrt() - 0.1).abs() < 0.003);
    }
}
