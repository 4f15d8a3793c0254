//! Scoring the daemon's own output frames against the simulator's truth CSV.
//!
//! The daemon stamps each output with the timestamp of the input frame that produced it, and
//! the simulator writes one truth row per sensor cycle on the same time base, so outputs and
//! truth join on the timestamp. Only the braking phase is scored: from the first row where any
//! wheel's true brake torque exceeds 1 N·m to the end of the run.
//!
//! `VehicleSpeed` is decoded whatever `VehicleSpeedValid` says, with the valid bit and
//! `VehicleSpeedStdDev` beside it: the primary's RMSE covers every row with a value, and
//! [`PrimaryStats`] adds max |error| while valid, the valid share and the 3σ coverage.
//!
//! The sensor fault bits of `EstimatorStatus` ([`FAULT_BITS`], issue 16) are decoded over the
//! whole run, not only the braking phase (a scale fault is there from t = 0): [`FaultFlags`]
//! keeps when each was set, and [`FaultFlags::isolation`] turns that into the latency from a
//! fault's onset and whether a healthy sensor was flagged. The whole run's truth, with the true
//! acceleration differenced from the speed, is kept too ([`Evaluation::run_truth`]): a scale
//! or sign error of the accelerometer only shows once the vehicle accelerates or brakes.

use std::collections::BTreeMap;

use canbus::candump::parse_line;
use dbc::Database;
use observer::paper::ErrorStats;

/// What the outputs are compared on: one series per estimator.
pub const ESTIMATORS: [&str; 5] = ["primary", "fuzzy", "linear", "nonlinear", "ekf"];

/// The sensor fault bits of `EstimatorStatus`: the accelerometer, then the wheels FL, FR, RL,
/// RR. [`OutputRow::faults`] and [`FaultFlags::set_us`] are indexed the same way.
pub const FAULT_BITS: [&str; 5] = [
    "AccelFault",
    "WheelFault_FL",
    "WheelFault_FR",
    "WheelFault_RL",
    "WheelFault_RR",
];

/// Index of the accelerometer's bit in [`FAULT_BITS`].
pub const ACCEL_FAULT: usize = 0;

/// Index in [`FAULT_BITS`] of the wheel `corner` (`"FL"`, `"FR"`, `"RL"`, `"RR"`).
pub fn wheel_fault_bit(corner: &str) -> Option<usize> {
    FAULT_BITS
        .iter()
        .position(|b| b.strip_prefix("WheelFault_") == Some(corner))
}

/// Errors reading the inputs.
#[derive(Debug, thiserror::Error)]
pub enum EvaluationError {
    /// The truth CSV is malformed.
    #[error("truth CSV line {line}: {reason}")]
    Truth {
        /// 1-based line.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// The log is malformed.
    #[error("output log line {line}: {reason}")]
    Log {
        /// 1-based line.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// The DBC lacks a signal this needs.
    #[error("DBC: {0}")]
    Dbc(String),
}

/// The decoded estimates at one timestamp.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct OutputRow {
    /// VehicleSpeed, whatever VehicleSpeedValid says (None: SNA, or no frame).
    pub primary: Option<f64>,
    /// VehicleSpeedValid (None: no VehicleSpeedEstimate frame at this timestamp).
    pub primary_valid: Option<bool>,
    /// VehicleSpeedStdDev, the fusion's 1σ (None: SNA, 0, or not in the DBC).
    pub primary_stddev: Option<f64>,
    /// Mean of the CornerSpeed_* seen at this timestamp (the paper's per-wheel observers).
    pub corner_sum: f64,
    /// How many corner speeds went into `corner_sum`.
    pub corner_count: u32,
    /// LinearObserverSpeed.
    pub linear: Option<f64>,
    /// NonlinearObserverSpeed.
    pub nonlinear: Option<f64>,
    /// EkfSpeed.
    pub ekf: Option<f64>,
    /// The [`FAULT_BITS`] of the EstimatorStatus frame at this timestamp (false when there is
    /// no such frame, or the DBC lacks the signal: a daemon that does not set them yet).
    pub faults: [bool; 5],
}

impl OutputRow {
    /// The value of estimator `name` (one of [`ESTIMATORS`]).
    pub fn get(&self, name: &str) -> Option<f64> {
        match name {
            "primary" => self.primary,
            "fuzzy" => (self.corner_count > 0).then(|| self.corner_sum / self.corner_count as f64),
            "linear" => self.linear,
            "nonlinear" => self.nonlinear,
            "ekf" => self.ekf,
            _ => None,
        }
    }
}

/// The scored run.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// Truth (time since onset, true speed) for each scored row.
    pub truth: Vec<(f64, f64)>,
    /// Per estimator: (time since onset, estimate) where it had one.
    pub series: Vec<(&'static str, Vec<(f64, f64)>)>,
    /// Per estimator: its error statistics over the rows where it had a value.
    pub stats: Vec<(&'static str, ErrorStats, usize)>,
    /// Scored truth rows.
    pub rows: usize,
    /// The primary's validity and uncertainty over the same rows.
    pub primary: PrimaryStats,
    /// When each sensor fault bit was set, over the whole run.
    pub flags: FaultFlags,
    /// Every truth row of the run (not only the braking phase), on the run's own clock: where
    /// a fault's onset is looked for ([`crate::montecarlo::faults::Injection::onset`]).
    pub run_truth: Vec<TruthSample>,
}

/// One truth row on the run's clock, with the true acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// Seconds since the run's t = 0 ([`FaultFlags::start_us`]).
    pub t_s: f64,
    /// True vehicle speed, m/s.
    pub speed_mps: f64,
    /// True longitudinal acceleration, m/s²: the truth CSV has no acceleration column, so the
    /// vehicle speed differenced over ±1 sample (one-sided at the first and last row).
    pub accel_mps2: f64,
    /// A true brake torque above 1 N·m on any wheel.
    pub braking: bool,
}

/// `truth` (timestamp µs, speed, braking; see [`parse_truth`]) on the clock of a run that
/// starts at `start_us`, with the speed differenced into the true acceleration.
pub fn truth_samples(truth: &[(u64, f64, bool)], start_us: u64) -> Vec<TruthSample> {
    let secs = |us: u64| (us as f64 - start_us as f64) * 1e-6;
    (0..truth.len())
        .map(|i| {
            let (before, after) = (
                truth[i.saturating_sub(1)],
                truth[(i + 1).min(truth.len() - 1)],
            );
            let dt = secs(after.0) - secs(before.0);
            let (us, speed_mps, braking) = truth[i];
            TruthSample {
                t_s: secs(us),
                speed_mps,
                accel_mps2: if dt > 0.0 {
                    (after.1 - before.1) / dt
                } else {
                    0.0
                },
                braking,
            }
        })
        .collect()
}

/// When the daemon flagged each sensor ([`FAULT_BITS`]), on the logs' time base.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FaultFlags {
    /// The run's t = 0, µs: one sensor period before the first truth row (sim-bus stamps its
    /// first cycle one period after t = 0).
    pub start_us: u64,
    /// Per bit, the timestamps (µs, ascending) of the EstimatorStatus frames that set it.
    pub set_us: [Vec<u64>; 5],
}

/// How the daemon isolated one injected fault (or, with none injected, whether it flagged
/// anything).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Isolation {
    /// Time from the fault's onset to the first frame at or after it with the faulty
    /// sensor's bit set, s (None: never, or no fault).
    pub latency_s: Option<f64>,
    /// A healthy sensor was flagged: another sensor's bit was ever set, or the faulty
    /// sensor's before the onset (it was healthy then). With no fault: any bit at all.
    pub false_isolation: bool,
    /// Per [`FAULT_BITS`] entry: set at least once.
    pub flagged: [bool; 5],
}

impl Isolation {
    /// Isolated within `bound_s` of the onset.
    pub fn within(&self, bound_s: f64) -> bool {
        self.latency_s.is_some_and(|l| l <= bound_s + 1e-9)
    }
}

impl FaultFlags {
    /// The isolation of a fault on sensor `faulty` (an index into [`FAULT_BITS`]; None: no
    /// fault injected) that began `onset_s` seconds after the run's t = 0.
    pub fn isolation(&self, faulty: Option<usize>, onset_s: f64) -> Isolation {
        self.isolation_from(faulty, onset_s, Some(onset_s))
    }

    /// The isolation of a fault on sensor `faulty` that was there from `present_s` but only
    /// showed from `onset_s` (None: it never showed, and there is no latency). The latency runs
    /// from `onset_s`; the faulty sensor's bit is a false isolation only before `present_s`,
    /// when the sensor was still healthy.
    pub fn isolation_from(
        &self,
        faulty: Option<usize>,
        present_s: f64,
        onset_s: Option<f64>,
    ) -> Isolation {
        let to_us = |s: f64| {
            self.start_us
                .saturating_add((s.max(0.0) * 1e6).round() as u64)
        };
        let present_us = to_us(present_s);
        let flagged = std::array::from_fn(|i| !self.set_us[i].is_empty());
        let latency_s = onset_s.map(to_us).and_then(|onset_us| {
            faulty
                .and_then(|f| self.set_us.get(f))
                .and_then(|set| set.iter().find(|t| **t >= onset_us))
                .map(|t| (t - onset_us) as f64 * 1e-6)
        });
        let false_isolation = self.set_us.iter().enumerate().any(|(i, set)| {
            if Some(i) == faulty {
                set.first().is_some_and(|t| *t < present_us)
            } else {
                !set.is_empty()
            }
        });
        Isolation {
            latency_s,
            false_isolation,
            flagged,
        }
    }

    /// From decoded rows and the run's t = 0.
    pub fn of(rows: &BTreeMap<u64, OutputRow>, start_us: u64) -> Self {
        let mut flags = Self {
            start_us,
            ..Self::default()
        };
        for (us, row) in rows {
            for (set, on) in flags.set_us.iter_mut().zip(row.faults) {
                if on {
                    set.push(*us);
                }
            }
        }
        flags
    }
}

/// The primary `VehicleSpeed` over the braking phase: accuracy, validity and its own σ.
///
/// "Valid" rows are those whose output carries a VehicleSpeed value with VehicleSpeedValid
/// = 1; the error of every other row with a value still counts in the RMSE.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PrimaryStats {
    /// Braking-phase truth rows.
    pub rows: usize,
    /// Of those, rows at which the daemon sent an output (a bus or logger gap sends none).
    pub rows_with_output: usize,
    /// Rows with a VehicleSpeed value (valid or not).
    pub rows_with_value: usize,
    /// RMSE over the rows with a value (None: no value at all).
    pub rmse: Option<f64>,
    /// Valid rows.
    pub valid_rows: usize,
    /// Largest |error| over the valid rows (None: none valid).
    pub max_abs_valid: Option<f64>,
    /// Valid rows with a σ (VehicleSpeedStdDev neither SNA nor 0).
    pub sigma_rows: usize,
    /// Valid rows with |error| ≤ 3σ.
    pub covered_rows: usize,
    /// Median σ over the valid rows that have one.
    pub median_stddev: Option<f64>,
}

impl PrimaryStats {
    /// Scores `(true speed, output row at that timestamp)` for every braking-phase truth row.
    pub fn of<'a>(rows: impl IntoIterator<Item = (f64, Option<&'a OutputRow>)>) -> Self {
        let mut out = Self::default();
        let mut sum_sq = 0.0;
        let mut sigmas = Vec::new();
        for (truth, row) in rows {
            out.rows += 1;
            out.rows_with_output += usize::from(row.is_some());
            let Some((row, estimate)) = row.and_then(|r| r.primary.map(|e| (r, e))) else {
                continue;
            };
            let error = estimate - truth;
            out.rows_with_value += 1;
            sum_sq += error * error;
            if row.primary_valid != Some(true) {
                continue;
            }
            out.valid_rows += 1;
            out.max_abs_valid = Some(out.max_abs_valid.unwrap_or(0.0).max(error.abs()));
            if let Some(sigma) = row.primary_stddev {
                out.sigma_rows += 1;
                sigmas.push(sigma);
                if error.abs() <= 3.0 * sigma {
                    out.covered_rows += 1;
                }
            }
        }
        out.rmse = (out.rows_with_value > 0).then(|| (sum_sq / out.rows_with_value as f64).sqrt());
        out.median_stddev = crate::stats::median(&sigmas);
        out
    }

    /// Valid rows / braking-phase rows the daemon answered (0 when nothing was scored). A
    /// cycle whose input frames never arrived has no output to be valid or not.
    pub fn valid_share(&self) -> f64 {
        if self.rows_with_output == 0 {
            0.0
        } else {
            self.valid_rows as f64 / self.rows_with_output as f64
        }
    }

    /// Share of the valid rows whose |error| is within 3σ. A valid row without a σ counts as
    /// not covered; None when no valid row has a σ at all (the daemon does not send it).
    pub fn coverage_3sigma(&self) -> Option<f64> {
        (self.sigma_rows > 0).then(|| self.covered_rows as f64 / self.valid_rows as f64)
    }
}

/// Decodes the daemon's output log into rows keyed by timestamp (µs).
pub fn decode_outputs(
    db: &Database,
    log: &str,
) -> Result<BTreeMap<u64, OutputRow>, EvaluationError> {
    let find = |name: &str| {
        db.lookup_signal(name)
            .map_err(|e| EvaluationError::Dbc(format!("{name}: {e}")))
    };
    let speed = find("VehicleSpeed")?;
    let valid = find("VehicleSpeedValid")?;
    // Optional: a DBC from before the signal existed still scores, without σ.
    let stddev = db.lookup_signal("VehicleSpeedStdDev").ok();
    let corners = [
        find("CornerSpeed_FL")?,
        find("CornerSpeed_FR")?,
        find("CornerSpeed_RL")?,
        find("CornerSpeed_RR")?,
    ];
    let linear = find("LinearObserverSpeed")?;
    let nonlinear = find("NonlinearObserverSpeed")?;
    let ekf = find("EkfSpeed")?;
    // Optional: a DBC from before issue 16 still scores, with every fault bit 0.
    let fault_bits = FAULT_BITS.map(|name| db.lookup_signal(name).ok());
    let mut rows: BTreeMap<u64, OutputRow> = BTreeMap::new();
    for (i, line) in log.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let record = parse_line(line.as_bytes()).map_err(|e| EvaluationError::Log {
            line: i + 1,
            reason: e.to_string(),
        })?;
        let id = record.frame.id();
        let data = record.frame.data();
        let row = rows.entry(record.timestamp.as_micros()).or_default();
        let value = |r: dbc::SignalRef| db.signal(r).and_then(|s| s.decode(data).ok());
        // EstimatorStatus; looked up by signal, wherever the DBC puts the bits.
        for (bit, signal) in row.faults.iter_mut().zip(&fault_bits) {
            if let Some(signal) = signal.filter(|s| s.message_id == id) {
                *bit = value(signal) == Some(1.0);
            }
        }
        if id == speed.message_id {
            row.primary = value(speed);
            row.primary_valid = value(valid).map(|v| v == 1.0);
            // σ = 0 is what a daemon that does not fill the signal yet sends: no σ.
            row.primary_stddev = stddev
                .filter(|s| s.message_id == id)
                .and_then(value)
                .filter(|s| *s > 0.0);
        } else if id == linear.message_id {
            row.linear = value(linear);
            row.nonlinear = value(nonlinear);
            row.ekf = value(ekf);
        } else if corners.iter().any(|c| c.message_id == id) {
            for c in corners.iter().filter(|c| c.message_id == id) {
                if let Some(v) = value(*c) {
                    row.corner_sum += v;
                    row.corner_count += 1;
                }
            }
        }
    }
    Ok(rows)
}

/// Parses the truth CSV into (timestamp µs, speed, any brake applied) rows, with the
/// simulator's own reader ([`sim_bus::truth::read`]); "braking" is a true brake torque above
/// 1 N·m on any wheel.
pub fn parse_truth(csv: &str) -> Result<Vec<(u64, f64, bool)>, EvaluationError> {
    let truth = sim_bus::truth::read(csv.as_bytes()).map_err(|e| EvaluationError::Truth {
        line: e.line,
        reason: e.reason,
    })?;
    Ok(truth
        .rows
        .iter()
        .map(|r| (r.time_us(), r.vehicle_speed_mps, r.braking(1.0)))
        .collect())
}

/// The run's t = 0 on the truth's time base: sim-bus stamps cycle k at k sensor periods, so it
/// is one period (the first rows' spacing) before the first row.
fn run_start_us(truth: &[(u64, f64, bool)]) -> u64 {
    match truth {
        [first, second, ..] => first.0.saturating_sub(second.0.saturating_sub(first.0)),
        [first] => first.0,
        [] => 0,
    }
}

/// Scores the outputs against the truth over the braking phase.
pub fn evaluate(db: &Database, truth_csv: &str, log: &str) -> Result<Evaluation, EvaluationError> {
    let truth = parse_truth(truth_csv)?;
    let outputs = decode_outputs(db, log)?;
    let onset = truth
        .iter()
        .position(|(_, _, braking)| *braking)
        .unwrap_or(truth.len());
    let scored = truth.get(onset..).unwrap_or_default();
    let t0 = scored.first().map_or(0, |r| r.0);
    let t = |us: u64| (us as f64 - t0 as f64) * 1e-6;
    let mut series = Vec::new();
    let mut stats = Vec::new();
    for name in ESTIMATORS {
        let pairs: Vec<(f64, f64, f64)> = scored
            .iter()
            .filter_map(|(us, v, _)| {
                outputs
                    .get(us)
                    .and_then(|o| o.get(name))
                    .map(|e| (t(*us), e, *v))
            })
            .collect();
        if pairs.is_empty() {
            continue;
        }
        stats.push((
            name,
            ErrorStats::of(pairs.iter().map(|p| p.1), pairs.iter().map(|p| p.2)),
            pairs.len(),
        ));
        series.push((name, pairs.iter().map(|p| (p.0, p.1)).collect()));
    }
    let primary = PrimaryStats::of(scored.iter().map(|(us, v, _)| (*v, outputs.get(us))));
    Ok(Evaluation {
        truth: scored.iter().map(|(us, v, _)| (t(*us), *v)).collect(),
        series,
        stats,
        rows: scored.len(),
        primary,
        flags: FaultFlags::of(&outputs, run_start_us(&truth)),
        run_truth: truth_samples(&truth, run_start_us(&truth)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(speed: Option<f64>, valid: Option<bool>, sigma: Option<f64>) -> OutputRow {
        OutputRow {
            primary: speed,
            primary_valid: valid,
            primary_stddev: sigma,
            ..OutputRow::default()
        }
    }

    #[test]
    fn primary_stats_separate_value_validity_and_sigma() {
        let rows = [
            row(Some(10.1), Some(true), Some(0.05)), // |e| 0.1 ≤ 0.15: covered
            row(Some(9.7), Some(true), Some(0.05)),  // |e| 0.3 > 0.15
            row(Some(11.0), Some(false), Some(0.05)), // invalid: RMSE only
            row(None, Some(false), None),            // SNA speed: nothing
        ];
        let truth = 10.0;
        let mut input: Vec<(f64, Option<&OutputRow>)> =
            rows.iter().map(|r| (truth, Some(r))).collect();
        input.push((truth, None)); // no output at all at this timestamp
        let s = PrimaryStats::of(input);
        assert_eq!(s.rows, 5);
        assert_eq!(s.rows_with_value, 3);
        let rmse = ((0.01 + 0.09 + 1.0) / 3.0f64).sqrt();
        assert!((s.rmse.unwrap() - rmse).abs() < 1e-9);
        assert_eq!(s.valid_rows, 2);
        assert!((s.max_abs_valid.unwrap() - 0.3).abs() < 1e-9);
        assert_eq!(s.rows_with_output, 4);
        assert!((s.valid_share() - 0.5).abs() < 1e-12);
        assert_eq!(s.coverage_3sigma(), Some(0.5));
        assert_eq!(s.median_stddev, Some(0.05));
    }

    #[test]
    fn missing_sigma_gives_no_coverage_and_partial_sigma_counts_as_a_miss() {
        let none = [row(Some(10.0), Some(true), None)];
        let s = PrimaryStats::of(none.iter().map(|r| (10.0, Some(r))));
        assert_eq!(s.coverage_3sigma(), None);
        assert_eq!(s.median_stddev, None);
        assert_eq!(s.max_abs_valid, Some(0.0));
        let partial = [
            row(Some(10.0), Some(true), None),
            row(Some(10.0), Some(true), Some(0.1)),
        ];
        let s = PrimaryStats::of(partial.iter().map(|r| (10.0, Some(r))));
        assert_eq!(s.coverage_3sigma(), Some(0.5));
    }

    #[test]
    fn nothing_scored_is_not_a_division_by_zero() {
        let s = PrimaryStats::of(std::iter::empty());
        assert_eq!(s.valid_share(), 0.0);
        assert_eq!(s.rmse, None);
        assert_eq!(s.max_abs_valid, None);
        assert_eq!(s.coverage_3sigma(), None);
    }

    fn flags(start_us: u64, set_us: [&[u64]; 5]) -> FaultFlags {
        FaultFlags {
            start_us,
            set_us: set_us.map(<[u64]>::to_vec),
        }
    }

    #[test]
    fn isolation_latency_runs_from_the_onset_to_the_first_flag_at_or_after_it() {
        let t0 = 1_000_000;
        // RL (bit 3) flagged 0.43 s and 0.44 s after a 5 s onset.
        let f = flags(t0, [&[], &[], &[], &[t0 + 5_430_000, t0 + 5_440_000], &[]]);
        let i = f.isolation(Some(3), 5.0);
        assert!((i.latency_s.unwrap() - 0.43).abs() < 1e-9, "{i:?}");
        assert!(!i.false_isolation);
        assert_eq!(i.flagged, [false, false, false, true, false]);
        assert!(i.within(0.5) && !i.within(0.4));
        // Flagged exactly at the onset: latency 0.
        let at = flags(t0, [&[t0 + 200_000], &[], &[], &[], &[]]);
        assert_eq!(at.isolation(Some(ACCEL_FAULT), 0.2).latency_s, Some(0.0));
        // The wrong bit: no latency, a false isolation.
        let i = f.isolation(Some(1), 5.0);
        assert_eq!(i.latency_s, None);
        assert!(i.false_isolation && !i.within(10.0));
        // Flagged before the onset, when the sensor was still healthy: false, and the latency
        // is that of the first flag after the onset.
        let early = flags(t0, [&[t0 + 1_000_000, t0 + 6_000_000], &[], &[], &[], &[]]);
        let i = early.isolation(Some(ACCEL_FAULT), 5.0);
        assert!(i.false_isolation);
        assert!((i.latency_s.unwrap() - 1.0).abs() < 1e-9);
        // Never flagged: no latency, nothing false.
        let none = flags(t0, [&[], &[], &[], &[], &[]]);
        let i = none.isolation(Some(ACCEL_FAULT), 0.0);
        assert_eq!((i.latency_s, i.false_isolation), (None, false));
        // No fault injected: any flag is false.
        assert!(!none.isolation(None, 0.0).false_isolation);
        assert!(f.isolation(None, 0.0).false_isolation);
    }

    #[test]
    fn a_fault_present_before_it_shows_is_timed_from_when_it_shows() {
        let t0 = 1_000_000;
        // AccelFault set 2.0 s and 3.2 s in; the fault was there from t = 0, showed at 3.0 s.
        let f = flags(t0, [&[t0 + 2_000_000, t0 + 3_200_000], &[], &[], &[], &[]]);
        let i = f.isolation_from(Some(ACCEL_FAULT), 0.0, Some(3.0));
        assert!((i.latency_s.unwrap() - 0.2).abs() < 1e-9, "{i:?}");
        assert!(
            !i.false_isolation,
            "flagging a sensor already wrong is not false"
        );
        // It never showed: no latency, and still nothing false.
        let i = f.isolation_from(Some(ACCEL_FAULT), 0.0, None);
        assert_eq!((i.latency_s, i.false_isolation), (None, false));
        // Another sensor's bit is false either way.
        let other = flags(t0, [&[], &[t0], &[], &[], &[]]);
        assert!(
            other
                .isolation_from(Some(ACCEL_FAULT), 0.0, None)
                .false_isolation
        );
    }

    #[test]
    fn truth_samples_difference_the_speed_over_one_sample_each_side() {
        // 10 ms rows: cruise at 20 m/s, then −5 m/s² from the fourth row, braking from it.
        let start = 1_000_000;
        let speeds = [20.0, 20.0, 20.0, 19.95, 19.9, 19.85];
        let truth: Vec<(u64, f64, bool)> = speeds
            .iter()
            .enumerate()
            .map(|(i, v)| (start + 10_000 * (i as u64 + 1), *v, i >= 3))
            .collect();
        let s = truth_samples(&truth, start);
        let a: Vec<f64> = s.iter().map(|x| x.accel_mps2).collect();
        let expected = [0.0, 0.0, -2.5, -5.0, -5.0, -5.0];
        for (got, want) in a.iter().zip(expected) {
            assert!((got - want).abs() < 1e-6, "{a:?}");
        }
        assert!((s[0].t_s - 0.01).abs() < 1e-12 && (s[5].t_s - 0.06).abs() < 1e-12);
        assert_eq!(s.iter().filter(|x| x.braking).count(), 3);
        assert_eq!(s[4].speed_mps, 19.9);
        assert!(truth_samples(&[], 0).is_empty());
        assert_eq!(truth_samples(&truth[..1], start)[0].accel_mps2, 0.0);
    }

    #[test]
    fn fault_bits_decode_from_estimator_status_and_time_from_the_run_start() {
        let db = Database::builtin().unwrap();
        let status = db.message_by_name("EstimatorStatus").unwrap();
        let frame = |bits: &[&str]| {
            let mut data = [0u8; 8];
            for name in FAULT_BITS {
                let on = bits.contains(&name);
                let s = status.signal(name).unwrap();
                s.encode(if on { 1.0 } else { 0.0 }, &mut data).unwrap();
            }
            data.iter().map(|b| format!("{b:02X}")).collect::<String>()
        };
        let log = format!(
            "(1700000000.010000) vcan0 304#{}\n(1700000000.020000) vcan0 304#{}\n\
             (1700000000.030000) vcan0 304#{}\n",
            frame(&[]),
            frame(&["AccelFault", "WheelFault_RR"]),
            frame(&["WheelFault_FR"]),
        );
        let rows = decode_outputs(&db, &log).unwrap();
        assert_eq!(rows[&1_700_000_000_010_000].faults, [false; 5]);
        assert_eq!(
            rows[&1_700_000_000_020_000].faults,
            [true, false, false, false, true]
        );
        let truth = [
            (1_700_000_000_010_000, 20.0, false),
            (1_700_000_000_020_000, 20.0, false),
        ];
        let f = FaultFlags::of(&rows, run_start_us(&truth));
        assert_eq!(f.start_us, 1_700_000_000_000_000);
        assert_eq!(f.set_us[2], vec![1_700_000_000_030_000]);
        assert_eq!(f.set_us[4], vec![1_700_000_000_020_000]);
        let i = f.isolation(wheel_fault_bit("FR"), 0.025);
        assert!((i.latency_s.unwrap() - 0.005).abs() < 1e-9);
        assert!(
            i.false_isolation,
            "AccelFault and WheelFault_RR were set too"
        );
        assert_eq!(wheel_fault_bit("RL"), Some(3));
        assert_eq!(wheel_fault_bit("XX"), None);
    }

    #[test]
    fn decodes_speed_while_invalid_and_sigma() {
        let db = Database::builtin().unwrap();
        // VehicleSpeed 12.34 m/s (raw 1234 = 0x04D2), valid 0, σ 0.050 (raw 50 = 0x0032).
        let invalid = "(1700000000.010000) vcan0 300#D204003200000000";
        // Same speed, valid 1, σ SNA (raw 0xFFFF).
        let sna = "(1700000000.020000) vcan0 300#D20401FFFF000000";
        let log = format!("{invalid}\n{sna}\n");
        let rows = decode_outputs(&db, &log).unwrap();
        let first = rows[&1_700_000_000_010_000];
        assert!((first.primary.unwrap() - 12.34).abs() < 1e-9);
        assert_eq!(first.primary_valid, Some(false));
        assert!((first.primary_stddev.unwrap() - 0.05).abs() < 1e-9);
        let second = rows[&1_700_000_000_020_000];
        assert_eq!(second.primary_valid, Some(true));
        assert_eq!(second.primary_stddev, None);
    }
}
