//! The paper's Section IV, end to end in one process.

use observer::design::{DesignOptions, design};
use observer::estimators::{AnyEstimator, Estimate, EstimatorKind};
use observer::paper::{ErrorStats, Sample, Setup, run_estimator, simulate};
use observer::{Envelope, Gains, QuarterVehicle, Surface, TsModel, Tyre};

/// One estimator's run on one scenario.
#[derive(Debug, Clone)]
pub struct EstimatorRun {
    /// Which estimator.
    pub kind: EstimatorKind,
    /// Its estimate at every sample.
    pub estimates: Vec<Estimate>,
    /// Error in v, m/s.
    pub speed: ErrorStats,
    /// Error in slip.
    pub slip: ErrorStats,
}

/// One surface of the reproduction.
#[derive(Debug, Clone)]
pub struct SurfaceRun {
    /// The road.
    pub surface: Surface,
    /// The design used by the fuzzy observer (and the EKF's tyre).
    pub gains: Gains,
    /// The samples (truth and measurements).
    pub samples: Vec<Sample>,
    /// All four estimators.
    pub runs: Vec<EstimatorRun>,
}

/// Errors of the reproduction.
#[derive(Debug, thiserror::Error)]
pub enum ReproductionError {
    /// The T-S model could not be built.
    #[error("T-S model: {0}")]
    Model(#[from] observer::ModelError),
    /// The LMI design failed.
    #[error("LMI design: {0}")]
    Design(#[from] observer::design::DesignError),
}

/// Designs for `surface` (the observer knows the road, as in the paper), simulates the stop
/// and runs every estimator on the same measurements.
pub fn run_surface(surface: Surface, seed: u64) -> Result<SurfaceRun, ReproductionError> {
    let tyre = Tyre::from(surface);
    let model = TsModel::new(&tyre, QuarterVehicle::default(), Envelope::default())?;
    let gains = design(&model, &tyre, &DesignOptions::default())?;
    let samples = simulate(&Setup::paper(tyre, seed));
    let runs = EstimatorKind::ALL
        .iter()
        .map(|&kind| {
            let mut estimator = AnyEstimator::from_gains(kind, &gains);
            let estimates = run_estimator(&mut estimator, &samples);
            EstimatorRun {
                kind,
                speed: ErrorStats::of(
                    estimates.iter().map(|e| e.speed_mps),
                    samples.iter().map(|s| s.speed_mps),
                ),
                slip: ErrorStats::of(
                    estimates.iter().map(|e| e.slip),
                    samples.iter().map(|s| s.slip),
                ),
                estimates,
            }
        })
        .collect();
    Ok(SurfaceRun {
        surface,
        gains,
        samples,
        runs,
    })
}

/// The text table for one surface.
pub fn table(run: &SurfaceRun) -> String {
    let mut out = format!(
        "{} (gamma = {:.4}, {} samples, stop after {:.2} s)\n",
        run.surface,
        run.gains.gamma,
        run.samples.len(),
        run.samples.last().map_or(0.0, |s| s.time_s)
    );
    out.push_str(
        "| estimator | v RMSE (m/s) | v max abs (m/s) | v final (m/s) | slip RMSE | slip max abs | slip final |\n",
    );
    out.push_str("|---|---|---|---|---|---|---|\n");
    for r in &run.runs {
        out.push_str(&format!(
            "| {} | {:.4} | {:.4} | {:+.4} | {:.4} | {:.4} | {:+.4} |\n",
            r.kind,
            r.speed.rmse,
            r.speed.max_abs,
            r.speed.final_error,
            r.slip.rmse,
            r.slip.max_abs,
            r.slip.final_error
        ));
    }
    out
}
