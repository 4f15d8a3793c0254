//! Which sensors agree with the others, decided from the sensors alone (never from v̂, which
//! the accelerometer drives: checking the wheels against v̂ would distrust four agreeing
//! wheels in favour of one wrong accelerometer).
//!
//! - [`wheels`]: each wheel against the median of the others (ratio while all roll free,
//!   with a learnt rolling-radius calibration of up to ±3 %; a reading stuck while they move).
//! - [`accel`]: the accelerometer against the wheels (a forward reading while every wheel
//!   decelerates; a scale regressed on the free wheels' derivative; a stuck reading).
//!
//! A sensor that disagrees is isolated: the fusion leaves it out until it agrees again for
//! `readmit_after_s`, and [`SensorFaults`] says which.

mod accel;
mod frozen;
mod settings;
mod wheels;

pub use accel::{AccelFault, ScaleEstimate};
pub use settings::{PlausibilitySettings, PlausibilitySettingsError};
pub use wheels::WheelFault;

use accel::{AccelCheck, WheelsView};
use wheels::{Others, WheelCheck};

/// How long a wheel's reading counts as current, s.
const FRESH_S: f64 = 0.1;

/// Which sensors are left out now.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SensorFaults {
    /// The accelerometer's fault, if isolated.
    pub accel: Option<AccelFault>,
    /// Each wheel's fault, if isolated (FL, FR, RL, RR).
    pub wheels: [Option<WheelFault>; 4],
}

impl SensorFaults {
    /// Whether any sensor is isolated.
    pub fn any(&self) -> bool {
        self.accel.is_some() || self.wheels.iter().any(Option::is_some)
    }
}

/// The cross-checks of up to four wheels and an accelerometer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Plausibility {
    settings: PlausibilitySettings,
    /// `settings.wheel_fault_ratio.exp()`, the spread the other wheels may have among
    /// themselves: a constant, so worked out once rather than once per wheel reading.
    agree_factor: f64,
    wheels: [WheelCheck; 4],
    accel: AccelCheck,
    /// Isolations so far (every sensor, counted at each new isolation).
    isolations: u32,
}

/// What a wheel reading turned out to be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct WheelVerdict {
    /// The reading with the wheel's radius calibration applied, m/s.
    pub speed_mps: f64,
    /// Whether the wheel is left out.
    pub isolated: bool,
    /// Whether it was isolated by this reading.
    pub newly_isolated: bool,
}

impl Plausibility {
    pub fn new(settings: PlausibilitySettings) -> Self {
        Self {
            settings,
            agree_factor: settings.wheel_fault_ratio.exp(),
            wheels: [WheelCheck::default(); 4],
            accel: AccelCheck::default(),
            isolations: 0,
        }
    }

    pub fn faults(&self) -> SensorFaults {
        SensorFaults {
            accel: self.accel.fault,
            wheels: self.wheels.map(|w| w.fault),
        }
    }

    pub fn isolations(&self) -> u32 {
        self.isolations
    }

    pub fn accel_isolated(&self) -> bool {
        self.accel.isolated()
    }

    /// Whether the accelerometer is found to read backwards (used with its sign turned).
    pub fn accel_reversed(&self) -> bool {
        self.accel.reversed()
    }

    /// Whether the latest accelerometer sample repeats the one before while the wheels'
    /// trend disagrees with it.
    pub fn accel_repeat_contradicted(&self) -> bool {
        self.accel.repeat_contradicted
    }

    /// Whether the latest accelerometer sample contradicted the wheels.
    pub fn accel_suspected(&self) -> bool {
        self.accel.suspected
    }

    pub fn accel_scale(&self) -> Option<ScaleEstimate> {
        self.accel.scale(&self.settings)
    }

    /// Each wheel's learnt radius relative to the configured one.
    pub fn radius_scales(&self) -> [f64; 4] {
        self.wheels.map(|w| w.radius_scale())
    }

    /// Checks wheel `index`'s reading `raw_mps` (R·ω) at `time_s`. `accel_integral_mps`, the
    /// accelerometer's integral while it is used, tells whether the vehicle's speed moved
    /// while the reading stood still (else the other wheels do).
    pub fn observe_wheel(
        &mut self,
        index: usize,
        time_s: f64,
        raw_mps: f64,
        released: bool,
        accel_integral_mps: Option<f64>,
    ) -> WheelVerdict {
        let mut others = self.others(index, time_s);
        others.motion_mps = accel_integral_mps.or(others.median_mps);
        // Borrowed, not copied: the settings are ~200 bytes, and this runs per reading.
        let Self {
            settings: s,
            wheels,
            ..
        } = self;
        let Some(wheel) = wheels.get_mut(index) else {
            return WheelVerdict {
                speed_mps: raw_mps,
                isolated: true,
                newly_isolated: false,
            };
        };
        let before = wheel.fault.is_some();
        let speed_mps = wheel.observe(s, time_s, raw_mps, released, &others);
        let isolated = wheel.fault.is_some();
        let newly_isolated = isolated && !before;
        if newly_isolated {
            self.isolations = self.isolations.saturating_add(1);
        }
        WheelVerdict {
            speed_mps,
            isolated,
            newly_isolated,
        }
    }

    /// Checks an accelerometer sample; on a new isolation returns how far v̂ may have been
    /// carried wrong by it, m/s.
    pub fn observe_accel(
        &mut self,
        time_s: f64,
        dt_s: f64,
        accel_mps2: f64,
        bias_mps2: f64,
    ) -> Option<f64> {
        let view = self.wheels_view(time_s);
        let Self {
            settings: s, accel, ..
        } = self;
        let suspect = accel.observe(s, time_s, dt_s, accel_mps2, bias_mps2, &view);
        if suspect.is_some() {
            self.isolations = self.isolations.saturating_add(1);
        }
        suspect
    }

    fn current(&self, time_s: f64) -> impl Iterator<Item = (usize, &WheelCheck)> {
        self.wheels.iter().enumerate().filter(move |(_, w)| {
            w.fault.is_none() && w.last_time_s.is_some_and(|t| time_s - t <= FRESH_S)
        })
    }

    /// The other current, not isolated wheels.
    fn others(&self, index: usize, time_s: f64) -> Others {
        let mut speeds = [0.0; 4];
        let mut count = 0;
        let mut all_released = true;
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for (_, w) in self.current(time_s).filter(|(i, _)| *i != index) {
            if let (Some(v), Some(slot)) = (w.speed_mps, speeds.get_mut(count)) {
                *slot = v;
                count += 1;
                all_released &= w.released;
                (lo, hi) = (lo.min(v), hi.max(v));
            }
        }
        let median_mps = median(speeds.get_mut(..count).unwrap_or_default());
        // The others must agree among themselves to be a consensus: two driven wheels
        // spinning against two rolling ones leave no majority to judge by.
        let agree = count > 0 && hi <= lo * self.agree_factor;
        Others {
            median_mps,
            count,
            all_released,
            agree,
            motion_mps: median_mps,
        }
    }

    fn wheels_view(&self, time_s: f64) -> WheelsView {
        let mut speeds = [0.0; 4];
        let mut count = 0;
        let mut all_released = true;
        let mut all_braked = true;
        let mut trend_sum = 0.0;
        let mut max_trend = f64::NEG_INFINITY;
        let mut trends_known = true;
        for (_, w) in self.current(time_s) {
            if let (Some(v), Some(slot)) = (w.speed_mps, speeds.get_mut(count)) {
                *slot = v;
                count += 1;
                all_released &= w.released;
                all_braked &= !w.released;
                match w.trend.slope() {
                    Some(t) => {
                        trend_sum += t;
                        max_trend = max_trend.max(t);
                    }
                    None => trends_known = false,
                }
            }
        }
        let fastest = speeds
            .get(..count)
            .unwrap_or_default()
            .iter()
            .copied()
            .reduce(f64::max);
        WheelsView {
            mean_trend_mps2: (trends_known && count > 0).then(|| trend_sum / count as f64),
            max_trend_mps2: (trends_known && count > 0).then_some(max_trend),
            all_braked: all_braked && count > 0,
            free_median_mps: if all_released {
                median(speeds.get_mut(..count).unwrap_or_default())
            } else {
                None
            },
            fastest_mps: fastest,
        }
    }
}

/// The median of a few values (the mean of the middle two for an even count), in
/// `f64::total_cmp` order.
///
/// Up to four values (every call here: the other wheels, or all four) by compare-and-swap
/// rather than a sort, which was most of the cost. The same values in the same order as
/// sorting: `total_cmp` is a total order on the bits, so the middle ones are the same bits
/// however they are found, and the mean adds them low + high as after a sort.
fn median(values: &mut [f64]) -> Option<f64> {
    /// The pair in `total_cmp` order.
    fn ordered(a: f64, b: f64) -> (f64, f64) {
        if b.total_cmp(&a).is_lt() {
            (b, a)
        } else {
            (a, b)
        }
    }
    match *values {
        [] => None,
        [a] => Some(a),
        [a, b] => {
            let (lo, hi) = ordered(a, b);
            Some(0.5 * (lo + hi))
        }
        [a, b, c] => {
            let (lo, hi) = ordered(a, b);
            Some(if c.total_cmp(&lo).is_le() {
                lo
            } else if c.total_cmp(&hi).is_ge() {
                hi
            } else {
                c
            })
        }
        [a, b, c, d] => {
            // With a ≤ b and c ≤ d, the middle two are the larger low and the smaller high.
            let ((a, b), (c, d)) = (ordered(a, b), ordered(c, d));
            let (lo, hi) = ordered(ordered(a, c).1, ordered(b, d).0);
            Some(0.5 * (lo + hi))
        }
        _ => {
            values.sort_unstable_by(f64::total_cmp);
            let n = values.len();
            if n % 2 == 1 {
                values.get(n / 2).copied()
            } else {
                Some(0.5 * (values.get(n / 2 - 1)? + values.get(n / 2)?))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    //! The cross-checks through the fusion, on a four-wheel stop with noisy sensors: cruise,
    //! then an ABS stop at 8 m/s² with each wheel's slip cycling on its own phase.

    use super::super::{Brake, FusionSettings, SpeedFusion};
    use super::*;

    const R: f64 = 0.3;
    const DT: f64 = 0.01;

    /// A fault of one sensor from `from_s` on.
    #[derive(Clone, Copy)]
    enum Fault {
        None,
        AccelScale(f64),
        AccelStuck(f64),
        WheelScale(usize, f64),
        WheelStuck(usize, f64),
    }

    struct Run {
        /// Max |v̂ − v| while valid, m/s.
        max_valid_error: f64,
        /// The filter's accelerometer scale error at the end (the truth's is 0).
        scale_at_end: f64,
        /// First time the faults (any) were set, s.
        isolated_at: Option<f64>,
        faults_seen: SensorFaults,
        /// The faults at the end of the run.
        faults_at_end: SensorFaults,
        /// Each wheel's learnt radius at the end.
        radius_scales: [f64; 4],
        valid_share: f64,
    }

    /// A deterministic noise source (xorshift), uniform in ±√3 (unit variance).
    struct Noise(u64);
    impl Noise {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            ((self.0 >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * 3f64.sqrt()
        }
    }

    fn run(fault: Fault, cruise_s: f64, seed: u64) -> Run {
        let mut f = SpeedFusion::new(FusionSettings {
            wheel_radius_m: R,
            ..FusionSettings::default()
        });
        let mut noise = Noise(seed.max(1));
        let (mut v, mut t) = (25.0f64, 0.0f64);
        let mut held_accel = None;
        let mut held_wheel = None;
        let (mut worst, mut valid, mut steps) = (0.0f64, 0, 0);
        let mut isolated_at = None;
        let mut seen = SensorFaults::default();
        while v > 1.0 {
            let braking = t >= cruise_s;
            let a = if braking { -8.0 } else { 0.0 };
            v += a * DT;
            t += DT;
            let mut accel = a + 0.05 + 0.1 * noise.next();
            match fault {
                Fault::AccelScale(k) => accel = k * a + 0.05 + 0.1 * noise.next(),
                Fault::AccelStuck(from) if t >= from => {
                    accel = *held_accel.get_or_insert(accel);
                }
                _ => {}
            }
            f.predict(DT, Some(accel));
            for i in 0..4 {
                let slip = if braking {
                    0.08 + 0.03 * (t * 50.0 + i as f64 * 1.7).sin()
                } else {
                    0.0
                };
                let mut omega = v * (1.0 - slip) / R + 0.1 * noise.next();
                match fault {
                    Fault::WheelScale(w, k) if w == i => omega *= k,
                    Fault::WheelStuck(w, from) if w == i && t >= from => {
                        omega = *held_wheel.get_or_insert(omega);
                    }
                    _ => {}
                }
                let brake = if braking {
                    Brake::Applied
                } else {
                    Brake::Released
                };
                f.update_wheel(i, omega, brake);
            }
            // Whatever the sensors' state, the estimate ahead is the predicted copy's.
            super::super::tests::check_ahead(&f, &[0.004, 0.01, 0.2], &[Some(accel), None]);
            let e = f.estimate();
            steps += 1;
            if e.valid {
                valid += 1;
                worst = worst.max((e.speed_mps - v).abs());
            }
            let faults = f.faults();
            if faults.any() {
                isolated_at.get_or_insert(t);
                seen.accel = seen.accel.or(faults.accel);
                for (s, w) in seen.wheels.iter_mut().zip(faults.wheels) {
                    *s = s.or(w);
                }
            }
        }
        Run {
            max_valid_error: worst,
            scale_at_end: f.filter.scale(),
            isolated_at,
            faults_seen: seen,
            faults_at_end: f.faults(),
            radius_scales: f.radius_scales(),
            valid_share: f64::from(valid) / f64::from(steps),
        }
    }

    #[test]
    fn without_a_fault_nothing_is_isolated() {
        for (cruise_s, seed) in [(2.0, 1), (0.0, 2), (5.0, 3)] {
            let r = run(Fault::None, cruise_s, seed);
            assert_eq!(r.faults_seen, SensorFaults::default(), "cruise {cruise_s}");
            assert!(r.max_valid_error <= 0.5, "{}", r.max_valid_error);
            // Braked from the first sample, the speed is known only from the fits (issue 12).
            if cruise_s > 0.0 {
                assert!(r.valid_share > 0.5, "{}", r.valid_share);
            }
        }
    }

    #[test]
    fn a_reversed_accelerometer_is_isolated_at_the_brake_onset_then_used_turned_round() {
        let r = run(Fault::AccelScale(-1.0), 2.0, 4);
        assert_eq!(r.faults_seen.accel, Some(AccelFault::Sign));
        // Turned round it reads what the braked wheels do: mounted backwards, used again.
        assert_eq!(r.faults_at_end.accel, Some(AccelFault::Reversed));
        let at = r.isolated_at.expect("isolated");
        assert!((2.0..2.5).contains(&at), "isolated at {at}");
        assert!(r.max_valid_error <= 0.5, "{}", r.max_valid_error);
    }

    #[test]
    fn a_stuck_accelerometer_is_isolated_soon_after_the_brake_onset() {
        let r = run(Fault::AccelStuck(2.0), 2.0, 5);
        assert_eq!(r.faults_seen.accel, Some(AccelFault::Stuck));
        let at = r.isolated_at.expect("isolated");
        assert!((2.0..2.5).contains(&at), "isolated at {at}");
        assert!(r.max_valid_error <= 0.5, "{}", r.max_valid_error);
    }

    #[test]
    fn a_wrong_tyre_is_isolated_while_cruising() {
        for k in [0.9, 1.1] {
            let r = run(Fault::WheelScale(2, k), 2.0, 6);
            assert_eq!(
                r.faults_seen.wheels,
                [None, None, Some(WheelFault::Ratio), None]
            );
            let at = r.isolated_at.expect("isolated");
            assert!(at < 1.0, "isolated at {at}");
            assert!(r.max_valid_error <= 0.5, "{k}: {}", r.max_valid_error);
        }
    }

    #[test]
    fn a_stuck_wheel_is_isolated_soon_after_the_brake_onset() {
        let r = run(Fault::WheelStuck(1, 2.0), 2.0, 7);
        assert_eq!(
            r.faults_seen.wheels,
            [None, Some(WheelFault::Stuck), None, None]
        );
        let at = r.isolated_at.expect("isolated");
        assert!((2.0..2.5).contains(&at), "isolated at {at}");
        assert!(r.max_valid_error <= 0.5, "{}", r.max_valid_error);
        // Its lifts read as an accelerometer that over-reads; undone at its isolation.
        assert!(r.scale_at_end.abs() < 0.01, "scale {}", r.scale_at_end);
    }

    #[test]
    fn a_worn_tyre_is_calibrated_not_isolated() {
        // Wheel RL reads 2 % high (a smaller tyre): within what the calibration learns.
        let r = run(Fault::WheelScale(2, 1.02), 60.0, 8);
        assert_eq!(r.faults_seen, SensorFaults::default());
        let learnt = r.radius_scales[2];
        assert!((learnt - 1.02).abs() < 0.005, "{learnt}");
        for (i, k) in r.radius_scales.iter().enumerate().filter(|(i, _)| *i != 2) {
            assert!((k - 1.0).abs() < 0.005, "wheel {i}: {k}");
        }
        assert!(r.max_valid_error <= 0.5, "{}", r.max_valid_error);
    }

    /// Drives at 20 m/s ± 3 m/s (a 10 s period) on four free wheels with an accelerometer
    /// that reads `scale` times the truth plus an offset; returns the fusion after 60 s.
    fn drive_with(scale: f64) -> SpeedFusion {
        let mut f = SpeedFusion::new(FusionSettings {
            wheel_radius_m: R,
            ..FusionSettings::default()
        });
        let mut noise = Noise(11);
        let w = std::f64::consts::TAU / 10.0;
        for k in 0..6000 {
            let t = f64::from(k) * DT;
            let (v, a) = (20.0 + 3.0 * (w * t).sin(), 3.0 * w * (w * t).cos());
            f.predict(DT, Some(scale * a + 0.2 + 0.1 * noise.next()));
            for i in 0..4 {
                f.update_wheel(i, v / R + 0.1 * noise.next(), Brake::Released);
            }
        }
        f
    }

    #[test]
    fn the_accelerometer_scale_is_estimated_while_driving() {
        // 5 % low: estimated, within the tolerance, so kept.
        let f = drive_with(0.95);
        let e = f.accel_scale().expect("a scale");
        assert!((e.scale - 0.95).abs() < 3.0 * e.scale_std + 0.01, "{e:?}");
        assert!(e.scale_std < 0.1, "{e:?}");
        assert!((e.offset_mps2 - 0.2).abs() < 0.1, "{e:?}");
        assert_eq!(f.faults(), SensorFaults::default());
        // 40 % high: a scale fault, left out. (Over ±3 m/s of speed swing the scale's 3σ is
        // 0.17, so a fault must be that much beyond the 0.1 tolerance to be called.)
        let f = drive_with(1.4);
        assert_eq!(f.faults().accel, Some(AccelFault::Scale));
        // Backwards: found out by the regression, and used turned round.
        let f = drive_with(-1.0);
        assert_eq!(f.faults().accel, Some(AccelFault::Reversed));
        // 20 m/s + 3 sin(2π·6): back at 20 after 60 s.
        assert!(
            (f.estimate().speed_mps - 20.0).abs() < 0.3,
            "{:?}",
            f.estimate()
        );
    }

    #[test]
    fn the_median_of_a_few() {
        assert_eq!(median(&mut []), None);
        assert_eq!(median(&mut [3.0]), Some(3.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0]), Some(3.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&mut [5.0, 4.0, 1.0, 3.0, 2.0]), Some(3.0));
    }

    /// The median of a sorted copy, as `median` was before it stopped sorting.
    fn sorted_median(values: &[f64]) -> Option<f64> {
        let mut v = values.to_vec();
        v.sort_unstable_by(f64::total_cmp);
        let n = v.len();
        match n {
            0 => None,
            _ if n % 2 == 1 => v.get(n / 2).copied(),
            _ => Some(0.5 * (v.get(n / 2 - 1)? + v.get(n / 2)?)),
        }
    }

    proptest::proptest! {
        /// Bit for bit the sorted median, for every order and for ties, signed zeros and
        /// infinities; a NaN where it gives a NaN.
        #[test]
        fn the_median_is_the_sorted_one(
            values in proptest::collection::vec(
                proptest::prop_oneof![
                    -50.0f64..50.0,
                    proptest::sample::select(vec![
                        0.0, -0.0, 1.0, 1.0, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, -f64::NAN,
                    ]),
                ],
                0..6,
            )
        ) {
            // Of an even count, any NaN for a NaN: Rust leaves the sign and payload of an
            // arithmetic NaN unspecified, and the optimiser may swap the operands of `lo + hi`.
            // An odd count's median is one of the inputs, bit for bit.
            let even = values.len() % 2 == 0;
            let bits = |v: f64| if even && v.is_nan() { f64::NAN.to_bits() } else { v.to_bits() };
            let expected = sorted_median(&values).map(bits);
            let got = median(&mut values.clone()).map(bits);
            proptest::prop_assert_eq!(got, expected, "{:?}", values);
        }
    }
}
