//! The truth CSV: what really happened, one row per sensor cycle, on the frames' time base.
//!
//! Header: `time_s,vehicle_speed_mps`, then for each wheel present (FL, FR, RL, RR order)
//! `wheel_speed_<W>_radps,slip_<W>,brake_torque_<W>_nm,brake_pressure_<W>_bar,mu_<W>`.
//! `time_s` is the cycle's frame timestamp in seconds since the Unix epoch, printed with six
//! decimals exactly as candump prints it (`1700000000.010000`), so a row joins its frames by
//! string equality. Values are the true state at that instant (the end of the sensor window).

use std::io::{self, Write};

use crate::scenario::WheelPos;
use crate::sim::TruthRow;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::WheelTruth;
    use canbus::Timestamp;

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
}
