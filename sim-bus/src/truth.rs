//! The truth CSV: what really happened, one row per sensor cycle, on the frames' time base.
//!
//! Header: `time_s,vehicle_speed_mps`, then for each wheel present (FL, FR, RL, RR order)
//! `wheel_speed_<W>_radps,slip_<W>,brake_torque_<W>_nm,brake_pressure_<W>_bar,mu_<W>`.
//! `time_s` is the cycle's frame timestamp in seconds since the Unix epoch, printed with six
//! decimals exactly as candump prints it (`1700000000.010000`), so a row joins its frames by
//! string equality. Values are the true state at that instant (the end of the sensor window).
//!
//! [`read`] reads such a file back into typed rows; it is the one truth reader (the report and
//! the end-to-end tests use it).

use std::io::{self, Write};

use canbus::Timestamp;
use serde::Deserialize;

use crate::scenario::WheelPos;
use crate::sim::{TruthRow, WheelTruth};

/// The CSV header line (without newline).
pub fn header(wheels: &[WheelPos]) -> String {
    let mut h = String::from("time_s,vehicle_speed_mps");
    for w in wheels {
        h.push_str(&format!(
            ",wheel_speed_{w}_radps,slip_{w},brake_torque_{w}_nm,brake_pressure_{w}_bar,mu_{w}"
        ));
    }
    h
}

/// Writes one row (with newline).
pub fn write_row<W: Write>(out: &mut W, row: &TruthRow) -> io::Result<()> {
    let us = row.timestamp.as_micros();
    write!(
        out,
        "{}.{:06},{:.6}",
        us / 1_000_000,
        us % 1_000_000,
        row.vehicle_speed_mps
    )?;
    for w in &row.wheels {
        write!(
            out,
            ",{:.6},{:.6},{:.6},{:.6},{:.6}",
            w.wheel_speed_radps, w.slip, w.brake_torque_nm, w.brake_pressure_bar, w.mu
        )?;
    }
    out.write_all(b"\n")
}

/// Values per wheel in a truth row.
const WHEEL_COLUMNS: usize = 5;

/// A truth CSV, read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    /// The wheels present, in column (FL, FR, RL, RR) order.
    pub wheels: Vec<WheelPos>,
    /// The rows, in file order.
    pub rows: Vec<TruthRecord>,
}

/// One truth row as read back: what [`write_row`] writes, to its six decimals.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthRecord {
    /// The cycle's frame timestamp, exact to the µs (joins the candump log by equality).
    pub timestamp: Timestamp,
    /// v, m/s.
    pub vehicle_speed_mps: f64,
    /// Every wheel present, in [`Truth::wheels`] order.
    pub wheels: Vec<WheelTruth>,
}

impl TruthRecord {
    /// The timestamp in µs since the Unix epoch.
    pub fn time_us(&self) -> u64 {
        self.timestamp.as_micros()
    }

    /// Whether any wheel's true brake torque exceeds `torque_nm`.
    pub fn braking(&self, torque_nm: f64) -> bool {
        self.wheels.iter().any(|w| w.brake_torque_nm > torque_nm)
    }
}

impl Truth {
    /// Index of the first row where any wheel's true brake torque exceeds `torque_nm`.
    pub fn braking_start(&self, torque_nm: f64) -> Option<usize> {
        self.rows.iter().position(|r| r.braking(torque_nm))
    }
}

/// A truth CSV that does not read back.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("truth CSV line {line}: {reason}")]
pub struct TruthError {
    /// 1-based line (1 is the header).
    pub line: usize,
    /// What is wrong.
    pub reason: String,
}

/// A `time_s` field: `<seconds>.<six digits>`, exactly.
struct CsvTime(Timestamp);

impl<'de> Deserialize<'de> for CsvTime {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = <&str>::deserialize(d)?;
        parse_time(text).map(CsvTime).ok_or_else(|| {
            serde::de::Error::custom(format!("time_s {text:?} is not <seconds>.<6 digits>"))
        })
    }
}

fn parse_time(text: &str) -> Option<Timestamp> {
    let (secs, frac) = text.split_once('.')?;
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if frac.len() != 6 || !digits(secs) || !digits(frac) {
        return None;
    }
    let us = secs
        .parse::<u64>()
        .ok()?
        .checked_mul(1_000_000)?
        .checked_add(frac.parse().ok()?)?;
    Some(Timestamp::from_micros(us))
}

/// A row before it is split into wheels: the time, the speed, then five values per wheel.
#[derive(Deserialize)]
struct RawRow(CsvTime, f64, #[serde(default)] Vec<f64>);

/// Reads a truth CSV as [`header`] and [`write_row`] write it. The header must be exactly the
/// writer's for some set of wheels; every row must have every column, the time exact to the µs.
pub fn read<R: io::Read>(reader: R) -> Result<Truth, TruthError> {
    let mut csv = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_reader(reader);
    let at = |line: u64, reason: String| TruthError {
        line: usize::try_from(line).unwrap_or(usize::MAX),
        reason,
    };
    let from_csv = |e: csv::Error| {
        let line = e.position().map_or(1, csv::Position::line);
        at(line, e.to_string())
    };
    let names: Vec<String> = csv
        .headers()
        .map_err(from_csv)?
        .iter()
        .map(str::to_owned)
        .collect();
    let wheels = wheels_of(&names).map_err(|reason| at(1, reason))?;
    let mut rows = Vec::new();
    for record in csv.records() {
        let record = record.map_err(from_csv)?;
        let line = record.position().map_or(0, csv::Position::line);
        let RawRow(CsvTime(timestamp), vehicle_speed_mps, values) = record
            .deserialize(None)
            .map_err(|e| at(line, e.to_string()))?;
        if values.len() != wheels.len() * WHEEL_COLUMNS {
            return Err(at(
                line,
                format!(
                    "{} fields, the header has {}",
                    values.len() + 2,
                    names.len()
                ),
            ));
        }
        let wheels = wheels
            .iter()
            .zip(values.chunks_exact(WHEEL_COLUMNS))
            .map(|(wheel, v)| match *v {
                [
                    wheel_speed_radps,
                    slip,
                    brake_torque_nm,
                    brake_pressure_bar,
                    mu,
                ] => Ok(WheelTruth {
                    wheel: *wheel,
                    wheel_speed_radps,
                    slip,
                    brake_torque_nm,
                    brake_pressure_bar,
                    mu,
                }),
                _ => Err(at(line, "short row".into())),
            })
            .collect::<Result<Vec<_>, _>>()?;
        rows.push(TruthRecord {
            timestamp,
            vehicle_speed_mps,
            wheels,
        });
    }
    Ok(Truth { wheels, rows })
}

/// The wheels a header names, if it is exactly the writer's header for them.
fn wheels_of(names: &[String]) -> Result<Vec<WheelPos>, String> {
    let wheel_names = names.get(2..).unwrap_or_default();
    let mut wheels = Vec::new();
    for group in wheel_names.chunks(WHEEL_COLUMNS) {
        let first = group.first().map(String::as_str).unwrap_or_default();
        let wheel = WheelPos::ALL
            .into_iter()
            .find(|w| first == format!("wheel_speed_{w}_radps"))
            .ok_or_else(|| format!("unexpected column {first:?}"))?;
        wheels.push(wheel);
    }
    let expected = header(&wheels);
    if names.join(",") != expected {
        return Err(format!(
            "header {:?} is not the simulator's {expected:?}",
            names.join(",")
        ));
    }
    Ok(wheels)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_row_line_up() {
        let h = header(&[WheelPos::FL, WheelPos::RR]);
        assert_eq!(
            h,
            "time_s,vehicle_speed_mps,wheel_speed_FL_radps,slip_FL,brake_torque_FL_nm,\
             brake_pressure_FL_bar,mu_FL,wheel_speed_RR_radps,slip_RR,brake_torque_RR_nm,\
             brake_pressure_RR_bar,mu_RR"
        );
        let wheel = |wheel| WheelTruth {
            wheel,
            wheel_speed_radps: 100.0,
            slip: 0.2,
            brake_torque_nm: 800.0,
            brake_pressure_bar: 40.0,
            mu: 1.1,
        };
        let row = TruthRow {
            timestamp: Timestamp::from_micros(1_700_000_000_010_000),
            time_s: 0.01,
            vehicle_speed_mps: 33.0,
            accel_mps2: -9.0,
            distance_m: 0.3,
            wheels: vec![wheel(WheelPos::FL), wheel(WheelPos::RR)],
        };
        let mut out = Vec::new();
        write_row(&mut out, &row).unwrap();
        let line = String::from_utf8(out).unwrap();
        assert!(
            line.starts_with("1700000000.010000,33.000000,100.000000,0.200000,"),
            "{line}"
        );
        assert_eq!(line.trim_end().split(',').count(), h.split(',').count());
    }

    #[test]
    fn rows_read_back_as_written() {
        let wheel = |wheel, k: f64| WheelTruth {
            wheel,
            wheel_speed_radps: 100.0 + k,
            slip: -0.123_456_7 * k,
            brake_torque_nm: 800.25 * k,
            brake_pressure_bar: 40.0 / 3.0,
            mu: 1.1 - k,
        };
        let wheels = [WheelPos::FR, WheelPos::RL];
        let rows: Vec<TruthRow> = (0..3u32)
            .map(|i| {
                let k = f64::from(i);
                TruthRow {
                    timestamp: Timestamp::from_micros(
                        1_700_000_000_000_000 + 10_000 * u64::from(i),
                    ),
                    time_s: 0.01 * k,
                    vehicle_speed_mps: 33.0 - k / 7.0,
                    accel_mps2: -9.0,
                    distance_m: 0.3 * k,
                    wheels: wheels.iter().map(|w| wheel(*w, k)).collect(),
                }
            })
            .collect();
        let mut out = format!("{}\n", header(&wheels)).into_bytes();
        for row in &rows {
            write_row(&mut out, row).unwrap();
        }
        let truth = read(out.as_slice()).unwrap();
        assert_eq!(truth.wheels, wheels);
        assert_eq!(truth.rows.len(), rows.len());
        let close = |a: f64, b: f64| (a - b).abs() <= 5e-7;
        for (back, row) in truth.rows.iter().zip(&rows) {
            assert_eq!(back.timestamp, row.timestamp);
            assert!(close(back.vehicle_speed_mps, row.vehicle_speed_mps));
            for (b, w) in back.wheels.iter().zip(&row.wheels) {
                assert_eq!(b.wheel, w.wheel);
                assert!(close(b.wheel_speed_radps, w.wheel_speed_radps));
                assert!(close(b.slip, w.slip), "{} {}", b.slip, w.slip);
                assert!(close(b.brake_torque_nm, w.brake_torque_nm));
                assert!(close(b.brake_pressure_bar, w.brake_pressure_bar));
                assert!(close(b.mu, w.mu));
            }
        }
        assert_eq!(truth.braking_start(1.0), Some(1));
        assert_eq!(truth.rows[2].time_us(), 1_700_000_000_020_000);
        // No wheels at all is a valid file too.
        let bare = read("time_s,vehicle_speed_mps\n1.000000,2.5\n".as_bytes()).unwrap();
        assert_eq!(bare.rows[0].vehicle_speed_mps, 2.5);
        assert!(bare.wheels.is_empty());
    }

    #[test]
    fn a_simulated_run_reads_back() {
        let scenario = crate::Scenario::builtin("split-mu").unwrap().unwrap();
        let mut sim = crate::Simulation::new(&scenario).unwrap();
        let mut out = format!("{}\n", header(&sim.wheel_positions())).into_bytes();
        let mut rows = Vec::new();
        for _ in 0..700 {
            let cycle = sim.next_cycle().unwrap().unwrap();
            write_row(&mut out, &cycle.truth).unwrap();
            rows.push(cycle.truth);
        }
        let truth = read(out.as_slice()).unwrap();
        assert_eq!(truth.wheels, WheelPos::ALL);
        for (back, row) in truth.rows.iter().zip(&rows) {
            assert_eq!(back.timestamp, row.timestamp);
            for (b, w) in back.wheels.iter().zip(&row.wheels) {
                assert!((b.slip - w.slip).abs() <= 5e-7 && (b.mu - w.mu).abs() <= 5e-7);
            }
        }
        let onset = truth.braking_start(1.0).unwrap();
        assert!((truth.rows[onset].time_us() - crate::DEFAULT_EPOCH_US) as f64 > 5e6);
    }

    #[test]
    fn bad_files_name_the_line() {
        let h = header(&[WheelPos::FL]);
        let row = "1700000000.010000,33.0,132.0,0.0,0.0,0.0,0.0";
        read(format!("{h}\n{row}\n").as_bytes()).unwrap();
        let bad = |text: String, line: usize, what: &str| {
            let e = read(text.as_bytes()).unwrap_err();
            assert_eq!(e.line, line, "{e}");
            assert!(e.to_string().contains(what), "{what}: {e}");
        };
        bad("a,b\n".into(), 1, "header");
        bad(format!("{h},extra\n{row}\n"), 1, "extra");
        bad(h.replace("slip_FL", "slip_FR"), 1, "header");
        bad(format!("{h}\n{row}\n{}\n", row.replace("33.0", "x")), 3, "");
        bad(
            format!("{h}\n{}\n", row.replace(".010000", ".01")),
            2,
            "time_s",
        );
        bad(
            format!("{h}\n{}\n", row.replace("1700000000.", "-1.")),
            2,
            "time_s",
        );
        bad(format!("{h}\n{row},1.0\n"), 2, "");
        bad(format!("{h}\n{}\n", &row[..row.len() - 4]), 2, "");
    }
}
