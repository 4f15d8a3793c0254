//! Scoring the daemon's own output frames against the simulator's truth CSV.
//!
//! The daemon stamps each output with the timestamp of the input frame that produced it, and
//! the simulator writes one truth row per sensor cycle on the same time base, so outputs and
//! truth join on the timestamp. Only the braking phase is scored: from the first row where any
//! wheel's true brake torque exceeds 1 N·m to the end of the run.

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
    /// VehicleSpeed when VehicleSpeedValid = 1.
    pub primary: Option<f64>,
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
            row.primary = (value(valid) == Some(1.0)).then(|| value(speed)).flatten();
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

/// Parses the truth CSV into (timestamp µs, speed, any brake applied) rows.
pub fn parse_truth(csv: &str) -> Result<Vec<(u64, f64, bool)>, EvaluationError> {
    let mut lines = csv.lines().enumerate();
    let header = lines
        .next()
        .map(|(_, h)| h.split(',').collect::<Vec<_>>())
        .unwrap_or_default();
    if header.first() != Some(&"time_s") || header.get(1) != Some(&"vehicle_speed_mps") {
        return Err(EvaluationError::Truth {
            line: 1,
            reason: "header must start with time_s,vehicle_speed_mps".into(),
        });
    }
    let torque_columns: Vec<usize> = header
        .iter()
        .enumerate()
        .filter(|(_, h)| h.starts_with("brake_torque_"))
        .map(|(i, _)| i)
        .collect();
    let mut out = Vec::new();
    for (i, line) in lines {
        let bad = |reason: &str| EvaluationError::Truth {
            line: i + 1,
            reason: reason.to_owned(),
        };
        let fields: Vec<&str> = line.split(',').collect();
        let time = fields.first().ok_or_else(|| bad("empty line"))?;
        let (secs, micros) = time
            .split_once('.')
            .ok_or_else(|| bad("time_s without '.'"))?;
        let us = secs.parse::<u64>().map_err(|_| bad("time_s seconds"))? * 1_000_000
            + micros.parse::<u64>().map_err(|_| bad("time_s micros"))?;
        let speed: f64 = fields
            .get(1)
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| bad("vehicle_speed_mps"))?;
        let braking = torque_columns.iter().any(|&c| {
            fields
                .get(c)
                .and_then(|v| v.parse::<f64>().ok())
                .is_some_and(|t| t > 1.0)
        });
        out.push((us, speed, braking));
    }
    Ok(out)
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
    Ok(Evaluation {
        truth: scored.iter().map(|(us, v, _)| (t(*us), *v)).collect(),
        series,
        stats,
        rows: scored.len(),
    })
}
