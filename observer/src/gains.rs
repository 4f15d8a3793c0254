//! The gains file: the output of an LMI design, loaded by the daemon and the simulator.
//!
//! It is TOML and self-describing: besides γ, X and the L_i it records the envelope, premise
//! bounds, vehicle and tyre it was designed for, so a consumer can check that it matches.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::fuzzy::{Envelope, SectorBounds, TsModel};
use crate::tyre::Tyre;
use crate::vehicle::QuarterVehicle;

/// Errors loading or saving a gains file.
#[derive(Debug, thiserror::Error)]
pub enum GainsError {
    /// The file could not be read or written.
    #[error("gains file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The TOML did not parse into a gains file.
    #[error("gains file {path}: {source}")]
    Parse {
        /// The file.
        path: String,
        /// The cause.
        source: toml::de::Error,
    },
    /// Serialisation failed.
    #[error("gains serialisation: {0}")]
    Serialize(#[from] toml::ser::Error),
    /// A value in the file is unusable.
    #[error("gains file {path}: {reason}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

/// How the design was posed, recorded for traceability.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DesignSettings {
    /// Lipschitz-type bound U (as U·I) on the premise-mismatch term d. 0 neglects d.
    pub u: f64,
    /// ΔB1 = H F E with H = h_scale·B1.
    pub h_scale: f64,
    /// E in ΔB1 = H F E.
    pub e: f64,
    /// Radius of the pole-region disk, 1/s (the error poles of each rule lie in it).
    pub pole_radius: f64,
    /// Centre of that disk on the real axis, 1/s (negative).
    pub pole_center: f64,
}

/// The certificate of a design, recomputed from the returned variables (not read from the solver).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Certificate {
    /// Smallest eigenvalue of X (> 0).
    pub x_min_eigenvalue: f64,
    /// Largest eigenvalue of each LMI (24) matrix, i = 1..4 (< 0).
    pub lmi_max_eigenvalues: [f64; 4],
    /// Largest eigenvalue of each pole-region LMI (< 0), if one was imposed.
    #[serde(default)]
    pub pole_region_max_eigenvalues: Vec<f64>,
    /// The Young multiplier ε1 of LMI (24) (premise-mismatch term), needed to recheck it.
    pub eps1: f64,
    /// The Young multiplier ε2 of LMI (24) (ΔB1 = H F E), needed to recheck it.
    pub eps2: f64,
}

impl Certificate {
    /// Relative tolerance of [`Certificate::agrees_with`]: far above the rounding of a
    /// recomputation elsewhere, far below any edit that matters.
    pub const TOLERANCE: f64 = 1e-6;

    /// True if both certificates have the same shape and every number agrees to
    /// [`Certificate::TOLERANCE`] relative (ε1 and ε2 are inputs of the recomputation and
    /// must be equal).
    pub fn agrees_with(&self, other: &Certificate) -> bool {
        let close = |a: f64, b: f64| (a - b).abs() <= Self::TOLERANCE * a.abs().max(b.abs());
        self.eps1 == other.eps1
            && self.eps2 == other.eps2
            && close(self.x_min_eigenvalue, other.x_min_eigenvalue)
            && self
                .lmi_max_eigenvalues
                .iter()
                .zip(&other.lmi_max_eigenvalues)
                .all(|(a, b)| close(*a, *b))
            && self.pole_region_max_eigenvalues.len() == other.pole_region_max_eigenvalues.len()
            && self
                .pole_region_max_eigenvalues
                .iter()
                .zip(&other.pole_region_max_eigenvalues)
                .all(|(a, b)| close(*a, *b))
    }
}

/// A designed observer: γ, the Lyapunov matrix and the four gains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Achieved H∞ level.
    pub gamma: f64,
    /// Lyapunov matrix X, row-major.
    pub x: [[f64; 2]; 2],
    /// Observer gains L_i (2×1 each), in rule order.
    pub l: [[f64; 2]; 4],
    /// The operating envelope.
    pub envelope: Envelope,
    /// Premise bounds over that envelope.
    pub bounds: SectorBounds,
    /// The vehicle designed for.
    pub vehicle: QuarterVehicle,
    /// The tyre designed for.
    pub tyre: Tyre,
    /// How the problem was posed.
    pub settings: DesignSettings,
    /// The certificate.
    pub certificate: Certificate,
}

impl Gains {
    /// Parses a gains file's text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, GainsError> {
        let gains: Gains = toml::from_str(text).map_err(|source| GainsError::Parse {
            path: origin.to_owned(),
            source,
        })?;
        gains.validate(origin)?;
        Ok(gains)
    }

    /// Reads and validates a gains file.
    pub fn load(path: &Path) -> Result<Self, GainsError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| GainsError::Io {
            path: origin.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// The TOML text of the file.
    pub fn to_toml_string(&self) -> Result<String, GainsError> {
        Ok(toml::to_string_pretty(self)?)
    }

    /// Writes the file.
    pub fn save(&self, path: &Path) -> Result<(), GainsError> {
        let text = self.to_toml_string()?;
        std::fs::write(path, text).map_err(|source| GainsError::Io {
            path: path.display().to_string(),
            source,
        })
    }

    /// The T-S model these gains belong to.
    pub fn model(&self) -> TsModel {
        TsModel::from_bounds(self.vehicle, self.envelope, self.bounds)
    }

    /// Checks that every number is finite, the vehicle, envelope and tyre are valid, and the
    /// certificate holds: it is recomputed from the file's own numbers ([`crate::design::certify`])
    /// and must hold and agree with the stored one.
    pub fn validate(&self, origin: &str) -> Result<(), GainsError> {
        let invalid = |reason: String| GainsError::Invalid {
            path: origin.to_owned(),
            reason,
        };
        let numbers = std::iter::once(self.gamma)
            .chain(self.x.iter().flatten().copied())
            .chain(self.l.iter().flatten().copied());
        if numbers.into_iter().any(|v| !v.is_finite()) {
            return Err(invalid("non-finite gamma, X or L".into()));
        }
        self.vehicle
            .validate()
            .map_err(|e| invalid(e.to_string()))?;
        self.envelope
            .validate()
            .map_err(|e| invalid(e.to_string()))?;
        self.tyre.validate().map_err(|e| invalid(e.to_string()))?;
        // Recompute the certificate from the file's own X, L_i, ε1, ε2, γ and settings: a
        // hand-edited L (or γ, X, bounds) whose LMIs no longer hold is refused here.
        let recomputed = crate::design::certify(self).map_err(|e| invalid(e.to_string()))?;
        if !self.certificate.agrees_with(&recomputed) {
            return Err(invalid(format!(
                "certificate: the stored eigenvalues {:?} are not what the file's numbers give \
                 ({recomputed:?})",
                self.certificate
            )));
        }
        Ok(())
    }
}
