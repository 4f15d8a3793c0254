//! Reading what the processes wrote: candump -L logs, the truth CSV, and signal values
//! decoded by name with the `dbc` crate (the daemon's and the simulator's own codec).

use std::path::Path;

use canbus::Frame;
use dbc::{Database, DecodeError, Message};

use crate::E2eError;

/// One candump -L line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Record {
    /// 1-based line number in its log.
    pub line: usize,
    /// The line's timestamp, µs since the epoch.
    pub time_us: u64,
    /// The frame.
    pub frame: Frame,
}

/// Parses a whole candump -L log; `what` names it in errors ("output log").
pub fn parse_log(what: &str, text: &str) -> Result<Vec<Record>, E2eError> {
    let mut records = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let rec = canbus::parse_line(line.as_bytes()).map_err(|e| E2eError::Log {
            what: what.to_owned(),
            line: i + 1,
            reason: format!("{e}: {line:?}"),
        })?;
        records.push(Record {
            line: i + 1,
            time_us: rec.timestamp.as_micros(),
            frame: rec.frame,
        });
    }
    Ok(records)
}

/// Reads and parses a candump -L log file.
pub fn read_log(path: &Path) -> Result<Vec<Record>, E2eError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| E2eError::io(format!("reading {}", path.display()), e))?;
    parse_log(&path.display().to_string(), &text)
}

/// A candump timestamp (`1700000000.010000`) as µs since the epoch.
pub fn parse_time_us(text: &str) -> Option<u64> {
    let (secs, frac) = text.split_once('.')?;
    if frac.len() != 6 || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    secs.parse::<u64>()
        .ok()?
        .checked_mul(1_000_000)?
        .checked_add(frac.parse().ok()?)
}

/// The CAN database, looked up by signal name.
#[derive(Debug)]
pub struct Codec {
    db: Database,
}

impl Codec {
    /// The project's `dbc/vehicle.dbc`, compiled into the `dbc` crate.
    pub fn builtin() -> Result<Self, E2eError> {
        Database::builtin()
            .map(|db| Self { db })
            .map_err(|e| E2eError::Dbc(e.to_string()))
    }

    /// The database itself.
    pub fn database(&self) -> &Database {
        &self.db
    }

    /// The DBC message of a frame (standard or extended id), if the DBC has it.
    pub fn message(&self, frame: &Frame) -> Option<&Message> {
        let id = if frame.is_extended() {
            frame.id() | 0x8000_0000
        } else {
            frame.id()
        };
        self.db.message(id).filter(|_| frame.is_data())
    }

    /// The id of the one message carrying signal `name`.
    pub fn message_id_of(&self, name: &str) -> Result<u32, E2eError> {
        self.db
            .lookup_signal(name)
            .map(|r| r.message_id)
            .map_err(|e| E2eError::Dbc(e.to_string()))
    }

    /// The message (by DBC name) with the given id.
    pub fn message_name(&self, id: u32) -> &str {
        self.db.message(id).map_or("?", Message::name)
    }

    /// Signal `name` decoded from `frame`: `None` if the frame's message does not carry it.
    pub fn value(&self, frame: &Frame, name: &str) -> Option<Result<f64, DecodeError>> {
        self.message(frame)?
            .signal(name)
            .map(|s| s.decode(frame.data()))
    }

    /// Signal `name` of `frame`, required to be present and decodable.
    pub fn require(&self, rec: &Record, name: &str) -> Result<f64, E2eError> {
        match self.value(&rec.frame, name) {
            Some(Ok(v)) => Ok(v),
            Some(Err(e)) => Err(E2eError::Check(format!(
                "line {} ({}): {name}: {e}",
                rec.line,
                self.message_name(rec.frame.id())
            ))),
            None => Err(E2eError::Check(format!(
                "line {}: frame {:#x} does not carry {name}",
                rec.line,
                rec.frame.id()
            ))),
        }
    }

    /// A flag signal (0/1) as a bool.
    pub fn flag(&self, rec: &Record, name: &str) -> Result<bool, E2eError> {
        Ok(self.require(rec, name)? >= 0.5)
    }
}

/// The simulator's truth CSV: `time_s,vehicle_speed_mps,...`, one row per frame cycle.
#[derive(Debug, Clone)]
pub struct Truth {
    /// Column names, `time_s` first.
    pub columns: Vec<String>,
    /// Rows, in time order.
    pub rows: Vec<TruthRow>,
}

/// One truth row.
#[derive(Debug, Clone)]
pub struct TruthRow {
    /// The cycle's frame timestamp, µs since the epoch (joins the log by equality).
    pub time_us: u64,
    /// The other columns, in header order (`values[0]` is `vehicle_speed_mps`).
    pub values: Vec<f64>,
}

impl Truth {
    /// Parses the CSV text, with the simulator's own reader ([`sim_bus::truth::read`]).
    pub fn parse(text: &str) -> Result<Self, E2eError> {
        let truth = sim_bus::truth::read(text.as_bytes()).map_err(|e| E2eError::Truth {
            line: e.line,
            reason: e.reason,
        })?;
        let columns = sim_bus::truth::header(&truth.wheels)
            .split(',')
            .map(str::to_owned)
            .collect();
        let rows = truth
            .rows
            .iter()
            .map(|r| TruthRow {
                time_us: r.time_us(),
                values: std::iter::once(r.vehicle_speed_mps)
                    .chain(r.wheels.iter().flat_map(|w| {
                        [
                            w.wheel_speed_radps,
                            w.slip,
                            w.brake_torque_nm,
                            w.brake_pressure_bar,
                            w.mu,
                        ]
                    }))
                    .collect(),
            })
            .collect();
        Ok(Self { columns, rows })
    }

    /// Reads and parses a truth CSV file.
    pub fn read(path: &Path) -> Result<Self, E2eError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| E2eError::io(format!("reading {}", path.display()), e))?;
        Self::parse(&text)
    }

    /// Index into [`TruthRow::values`] of column `name`.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.columns
            .iter()
            .position(|c| c == name)
            .and_then(|i| i.checked_sub(1))
    }

    /// The wheels present (`FL`, ...), from the `slip_<W>` columns.
    pub fn wheels(&self) -> Vec<String> {
        self.columns
            .iter()
            .filter_map(|c| c.strip_prefix("slip_"))
            .map(str::to_owned)
            .collect()
    }

    /// Index of the first row where any wheel's true brake torque exceeds `torque_nm`.
    pub fn braking_start(&self, torque_nm: f64) -> Option<usize> {
        let torque_columns: Vec<usize> = self
            .wheels()
            .iter()
            .filter_map(|w| self.column(&format!("brake_torque_{w}_nm")))
            .collect();
        self.rows.iter().position(|r| {
            torque_columns
                .iter()
                .any(|&c| r.values.get(c).is_some_and(|t| *t > torque_nm))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn candump_times_are_exact_micros() {
        assert_eq!(
            parse_time_us("1700000000.010000"),
            Some(1_700_000_000_010_000)
        );
        assert_eq!(parse_time_us("1.5"), None);
        assert_eq!(parse_time_us("x.000001"), None);
    }

    #[test]
    fn truth_rows_and_columns() {
        let csv = "time_s,vehicle_speed_mps,wheel_speed_FL_radps,slip_FL,brake_torque_FL_nm,\
                   brake_pressure_FL_bar,mu_FL\n\
                   1700000000.010000,33.3,133.0,0.0,0.5,0.025,0.0\n\
                   1700000000.020000,33.2,130.0,0.02,800.0,40.0,0.9\n";
        let truth = Truth::parse(csv).unwrap();
        assert_eq!(truth.wheels(), ["FL"]);
        assert_eq!(truth.column("slip_FL"), Some(2));
        assert_eq!(truth.braking_start(1.0), Some(1));
        assert!(Truth::parse("a,b\n").is_err());
        assert!(Truth::parse("time_s,vehicle_speed_mps\n1.000000,x\n").is_err());
    }

    #[test]
    fn logs_name_the_bad_line() {
        let err = parse_log("input", "(1.000000) vcan0 123#00\ngarbage\n").unwrap_err();
        assert!(err.to_string().starts_with("input line 2:"), "{err}");
    }
}
