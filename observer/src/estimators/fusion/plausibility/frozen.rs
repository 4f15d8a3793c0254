//! A signal that stopped changing: a live sensor's noise makes bit-identical readings over
//! many samples implausible while the vehicle's speed changes.

/// Tracks how long a signal has repeated one value, and how far a reference moved meanwhile.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct Frozen {
    last: Option<f64>,
    since_s: f64,
    samples: u32,
    /// The reference (another sensor's speed, m/s) and when it was taken: `settle_s` after the
    /// value last changed, so a step of the reference at that moment (a brake onset's slip)
    /// does not count as motion.
    reference: Option<(f64, f64)>,
}

impl Frozen {
    /// Takes a reading; `reference_mps` is what the vehicle's speed is now by other sensors.
    pub fn observe(&mut self, time_s: f64, value: f64, reference_mps: Option<f64>, settle_s: f64) {
        if self.last.is_some_and(|v| v.to_bits() == value.to_bits()) {
            self.samples = self.samples.saturating_add(1);
            if self.reference.is_none() && time_s - self.since_s >= settle_s {
                self.reference = reference_mps.map(|r| (r, time_s));
            }
        } else {
            *self = Self {
                last: Some(value),
                since_s: time_s,
                samples: 1,
                reference: None,
            };
        }
    }

    /// How the reference moved while the value stood still, m/s, and over how long, s: once
    /// the value has repeated for `after_s` and `min_samples` and the reference moved by at
    /// least `motion_mps`.
    pub fn stuck(
        &self,
        time_s: f64,
        reference_mps: Option<f64>,
        after_s: f64,
        min_samples: u32,
        motion_mps: f64,
    ) -> Option<(f64, f64)> {
        let (then, taken_s) = self.reference?;
        let moved = reference_mps? - then;
        let span_s = time_s - taken_s;
        (self.samples >= min_samples
            && time_s - self.since_s >= after_s
            && span_s > 0.0
            && moved.abs() >= motion_mps)
            .then_some((moved, span_s))
    }

    /// How many readings in a row have had the latest value.
    pub fn repeats(&self) -> u32 {
        self.samples
    }

    /// Whether the latest reading differed from the one before.
    pub fn changed(&self) -> bool {
        self.samples == 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_repeated_value_is_stuck_only_while_the_reference_moves() {
        let mut f = Frozen::default();
        let mut observe = |t: f64, value: f64, reference: f64| {
            f.observe(t, value, Some(reference), 0.05);
            (f.stuck(t, Some(reference), 0.2, 5, 0.5), f.changed())
        };
        // 0.3 s of the same value at constant speed: right, so not stuck.
        for k in 0..30 {
            assert_eq!(observe(0.01 * f64::from(k), 20.0, 20.0).0, None);
        }
        // Now the others decelerate at 8 m/s²: stuck once they moved 0.5 m/s.
        let mut stuck_at = None;
        for k in 30..60 {
            let t = 0.01 * f64::from(k);
            if let (Some((moved, span)), _) = observe(t, 20.0, 20.0 - 8.0 * (t - 0.3)) {
                assert!(moved < -0.5 && span >= 0.0, "{moved} over {span}");
                stuck_at.get_or_insert(t);
            }
        }
        let t = stuck_at.expect("stuck");
        assert!((0.36..0.38).contains(&t), "{t}");
        // A change ends it.
        assert_eq!(observe(0.6, 19.0, 17.6), (None, true));
    }
}
