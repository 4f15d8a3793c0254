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

use std::collections::BTreeMap;

use canbus::candump::parse_line;
use dbc::Database;
use observer::paper::ErrorStats;

/// What the outputs are compared on: one series per estimator.
pub const ESTIMATORS: [&str; 5] = ["primary", "fuzzy", "linear", "nonlinear", "ekf"];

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
