//! The physics and estimation core of estimatord.
//!
//! Everything that knows about vehicle dynamics lives here as pure code: the quarter-vehicle
//! braking model and tyre laws, the exact Takagi–Sugeno fuzzy rewrite of the model, the
//! H∞ LMI observer design, the estimators (the paper's fuzzy observer, its Linear and
//! Nonlinear comparison observers, and an EKF), and the closed-loop plant with ABS and
//! sensors that the simulator and the paper reproduction share. There is no I/O, no async and
//! no clock: time comes in as `dt`.
//!
//! # Features
//!
//! * `design` (default): the SDP solve of the LMI design ([`design::design`]), on clarabel's
//!   PSD cone; links the system OpenBLAS (`libopenblas-dev`) through `openblas-link`. Without
//!   it the crate still checks a gains file's certificate ([`design::certify`], which
//!   [`Gains::validate`] runs on every load), with nalgebra only.
//! * `sim` (default): [`plant`], [`sensors`] and [`paper`], the closed loop with ABS, the
//!   noisy sensors and the paper's scenarios, for the simulator and the report. Brings in
//!   rand; the daemon builds without it.

pub mod corner;
pub mod design;
pub mod estimators;
pub mod fuzzy;
pub mod gains;
#[cfg(feature = "sim")]
pub mod paper;
#[cfg(feature = "sim")]
pub mod plant;
#[cfg(feature = "sim")]
pub mod sensors;
pub mod slip;
pub mod tyre;
pub mod vehicle;

pub use corner::Corner;
pub use fuzzy::{Envelope, Premise, SectorBounds, TsModel};
pub use gains::{Gains, GainsError};
pub use tyre::{Burckhardt, Pacejka, Surface, Tyre, TyreModel};
pub use vehicle::QuarterVehicle;

/// Errors in model parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// A parameter that must be positive and finite is not.
    #[error("{name} must be positive and finite, got {value}")]
    NonPositive {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A road preset name that does not exist.
    #[error(
        "unknown road preset {0:?} (known: dry-asphalt, wet-asphalt, dry-concrete, dry-cobblestone, wet-cobblestone, snow, ice)"
    )]
    UnknownSurface(String),
    /// An operating envelope that is empty or out of range.
    #[error(
        "invalid envelope {0:?}: need 0 <= slip_min < slip_max < 1 and 0 < speed_min_mps < speed_max_mps"
    )]
    InvalidEnvelope(Envelope),
    /// Premise bounds that are not finite or have no width.
    #[error("degenerate sector bounds {0:?}")]
    DegenerateBounds(SectorBounds),
}
