//! The accelerometer's calibration measured on a real log (`estimatord check --input LOG`):
//! its scale against the free wheels' derivative, as the daemon's own cross-check regresses
//! it, and whether the configured `[accel] scale` matches the car.
//!
//! A car's acceleration signal may read backwards, or at a scale other than its DBC says (on
//! the comma2k19 RAV4 drive ACCEL_X reads about 0.8 of the wheels' derivative, its sign
//! turned), while the filter trusts the scale to `accel_scale_std`. The log is replayed
//! through the pipeline, so what is measured is the reading as the daemon would use it: after
//! the config's unit, scale and offset. Pure code: lines in, a verdict out.

use std::fmt::Write as _;

use observer::estimators::{AccelFault, ScaleEstimate};

use crate::setup::Setup;
use crate::timing::{TimingError, records};

/// A measured scale this many of its σ from 1 is reported as off.
const OFF_SIGMAS: f64 = 3.0;

/// What the log says of the accelerometer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelCalibration {
    /// The configured `[accel] scale`.
    pub configured_scale: f64,
    /// The tightest scale estimate over the log (the regression's memory is 10 s), with the
    /// log time it was taken at, s from the first line.
    pub tightest: Option<(f64, ScaleEstimate)>,
    /// At that time the cross-checks had found it reading backwards and used it turned round
    /// (the estimate is of the turned reading).
    pub turned_at_tightest: bool,
    /// The first fault the cross-checks found, with its log time, s from the first line.
    pub first_fault: Option<(f64, AccelFault)>,
}

/// Replays `log` (candump -L, lines of `interfaces` only; empty: all) through `setup`'s
/// pipeline and returns what it learnt of the accelerometer; `None` if none is mapped.
pub fn measure(
    setup: &Setup,
    log: &str,
    interfaces: &[String],
) -> Result<Option<AccelCalibration>, TimingError> {
    let Some(accel) = &setup.config.accel else {
        return Ok(None);
    };
    let mut pipeline = setup.pipeline();
    let mut calibration = AccelCalibration {
        configured_scale: accel.scale,
        tightest: None,
        turned_at_tightest: false,
        first_fault: None,
    };
    let mut start_us = None;
    for record in records(log, interfaces) {
        let record = record?;
        let at_us = record.timestamp.as_micros();
        let since_s = at_us.saturating_sub(*start_us.get_or_insert(at_us)) as f64 * 1e-6;
        pipeline.on_frame(record.timestamp, &record.frame, &mut |_| {});
        if let Some(estimate) = pipeline.accel_scale() {
            if calibration
                .tightest
                .is_none_or(|(_, best)| estimate.scale_std < best.scale_std)
            {
                calibration.tightest = Some((since_s, estimate));
                calibration.turned_at_tightest =
                    pipeline.accel_fault() == Some(AccelFault::Reversed);
            }
        }
        if calibration.first_fault.is_none() {
            calibration.first_fault = pipeline.accel_fault().map(|f| (since_s, f));
        }
    }
    Ok(Some(calibration))
}

/// The lines `check --input` prints.
pub fn report(calibration: &AccelCalibration) -> String {
    // The scale the estimate is relative to: the configured one, or its opposite while the
    // daemon used the reading turned round.
    let configured = if calibration.turned_at_tightest {
        -calibration.configured_scale
    } else {
        calibration.configured_scale
    };
    let mut out = String::from("accelerometer against the free wheels' derivative: ");
    match calibration.tightest {
        None => out.push_str(
            "not measured (the log never accelerates or brakes for long with the wheels \
             rolling free)\n",
        ),
        Some((at_s, e)) => {
            let _ = writeln!(
                out,
                "reads {:.2} ± {:.2} per m/s² as {} (offset {:+.2} m/s²; the tightest 10 s, at \
                 {at_s:.1} s)",
                e.scale,
                e.scale_std,
                if calibration.turned_at_tightest {
                    "the daemon used it, turned round"
                } else {
                    "configured"
                },
                e.offset_mps2
            );
            if e.scale < 0.0 && (e.scale + 1.0).abs() <= OFF_SIGMAS * e.scale_std {
                let _ = writeln!(
                    out,
                    "  it reads backwards: set `[accel] scale = {:.1}`",
                    -configured
                );
            } else if (e.scale - 1.0).abs() > OFF_SIGMAS * e.scale_std {
                let _ = writeln!(
                    out,
                    "  off by more than {OFF_SIGMAS}σ: `[accel] scale = {:.2}` would match the \
                     wheels, or declare the doubt with `[sensors] accel_scale_std = {:.2}` (the \
                     filter trusts the scale to that, 1σ)",
                    configured * e.scale,
                    (e.scale - 1.0).abs()
                );
            } else {
                let _ = writeln!(
                    out,
                    "  consistent with `[accel] scale = {configured}` within {OFF_SIGMAS}σ"
                );
            }
        }
    }
    if let Some((at_s, fault)) = calibration.first_fault {
        let _ = writeln!(
            out,
            "  the cross-checks left it out at {at_s:.1} s: {}",
            match fault {
                AccelFault::Sign | AccelFault::Reversed => format!(
                    "it read the wrong way round (`[accel] scale = {:.1}` if it always does)",
                    -calibration.configured_scale
                ),
                AccelFault::Scale => "its scale is off the wheels'".to_owned(),
                AccelFault::Stuck => "its reading repeated while the wheels moved".to_owned(),
            }
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn estimate(scale: f64, scale_std: f64) -> ScaleEstimate {
        ScaleEstimate {
            scale,
            scale_std,
            offset_mps2: 0.0,
        }
    }

    fn rav4_example() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/toyota-rav4-2017/estimatord.toml")
    }

    fn rav4_log() -> String {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
        std::fs::read_to_string(dir.join("../tests/data/comma2k19/rav4-2017-segment40.log"))
            .expect("the log")
    }

    fn calibration(scale: Option<ScaleEstimate>, fault: Option<AccelFault>) -> AccelCalibration {
        AccelCalibration {
            configured_scale: 1.0,
            tightest: scale.map(|e| (12.0, e)),
            turned_at_tightest: false,
            first_fault: fault.map(|f| (3.0, f)),
        }
    }

    #[test]
    fn the_verdict_follows_the_measured_scale() {
        let ok = report(&calibration(Some(estimate(0.97, 0.05)), None));
        assert!(ok.contains("consistent with `[accel] scale = 1`"), "{ok}");
        let low = report(&calibration(Some(estimate(0.78, 0.05)), None));
        assert!(low.contains("`[accel] scale = 0.78`"), "{low}");
        assert!(low.contains("accel_scale_std = 0.22"), "{low}");
        let backwards = report(&calibration(
            Some(estimate(-0.9, 0.1)),
            Some(AccelFault::Reversed),
        ));
        assert!(
            backwards.contains("reads backwards: set `[accel] scale = -1.0`"),
            "{backwards}"
        );
        assert!(backwards.contains("left it out at 3.0 s"), "{backwards}");
        // Measured while the daemon used it turned round: relative to the opposite scale.
        let turned = report(&AccelCalibration {
            turned_at_tightest: true,
            ..calibration(Some(estimate(0.92, 0.1)), Some(AccelFault::Reversed))
        });
        assert!(turned.contains("turned round"), "{turned}");
        assert!(
            turned.contains("consistent with `[accel] scale = -1`"),
            "{turned}"
        );
        let none = report(&calibration(None, None));
        assert!(none.contains("not measured"), "{none}");
    }

    /// The comma2k19 RAV4 drive with its worked example (ACCEL_X declared backwards): the
    /// drive shows a scale, positive as configured, and no fault.
    #[test]
    fn the_rav4_drive_shows_its_accelerometers_scale() {
        let setup = Setup::load(&rav4_example()).expect("the example loads");
        let log = rav4_log();
        let c = measure(&setup, &log, &[])
            .expect("a clean log")
            .expect("an accelerometer is mapped");
        let (_, e) = c.tightest.expect("the drive accelerates and brakes");
        assert!(e.scale > 0.5 && e.scale < 1.1 && e.scale_std < 0.3, "{c:?}");
        assert_eq!(c.first_fault, None, "{c:?}");
        assert_eq!(c.configured_scale, -1.0);
    }

    /// The same drive with ACCEL_X as its DBC has it: the cross-checks find it backwards, and
    /// the report says so, with the scale measured on the reading turned round.
    #[test]
    fn the_rav4_drive_as_its_dbc_says_reads_backwards() {
        let path = rav4_example();
        let text = std::fs::read_to_string(&path).expect("the example");
        assert!(text.contains("\nscale = -1.0\n"));
        let config = crate::Config::from_toml_str(&text.replace("\nscale = -1.0\n", "\n"), &path)
            .expect("the example without its scale");
        let setup = Setup::from_config(config).expect("it loads");
        let log = rav4_log();
        let c = measure(&setup, &log, &[])
            .expect("a clean log")
            .expect("mapped");
        assert!(
            matches!(
                c.first_fault,
                Some((_, AccelFault::Sign | AccelFault::Reversed))
            ),
            "{c:?}"
        );
        let text = report(&c);
        assert!(
            text.contains("`[accel] scale = -1.0` if it always does"),
            "{text}"
        );
    }

    #[test]
    fn a_malformed_line_is_an_error_naming_it() {
        let setup = Setup::load(&rav4_example()).expect("the example loads");
        let err = measure(&setup, "(1.000000) can0 0AA#00\nnot a line\n", &[]).unwrap_err();
        assert!(err.to_string().starts_with("line 2"), "{err}");
    }
}
