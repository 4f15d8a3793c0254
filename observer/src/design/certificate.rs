//! (a) The matrices of the design and its certificate: LMI (24), the pole-region disks, and
//! their recomputation from a gains file's own numbers. Plain nalgebra, no solver: built
//! whether or not feature `design` is on, so every consumer of a gains file can check it
//! ([`Gains::validate`] runs [`certify`]).

use std::fmt;

use nalgebra::{DMatrix, Matrix2, SymmetricEigen, Vector2};

use crate::ModelError;
use crate::fuzzy::TsModel;
use crate::gains::{Certificate, DesignSettings, Gains};

/// How the design problem is posed. Validated by [`DesignOptions::validate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesignOptions {
    /// `U = u I`, the bound `dᵀd ≤ eᵀUe` on the premise-mismatch term d. The default 0
    /// neglects d (see the module docs); [`honest_u`](crate::design::honest_u) gives the value
    /// the model really needs.
    pub u: f64,
    /// `H = h_scale · B1` in `ΔB1 = H F E`.
    pub h_scale: f64,
    /// `E` in `ΔB1 = H F E`.
    pub e: f64,
    /// Radius r of the pole-region disk, 1/s.
    pub pole_radius: f64,
    /// Centre of the pole-region disk on the real axis, 1/s (negative).
    pub pole_center: f64,
    /// Margin δ that turns the strict inequalities into `≤ −δ I` and `X ≥ δ I`.
    pub margin: f64,
    /// Upper bound on ε1, imposed for u ≤ 1 (with u = 0 the optimum is at ε1 → ∞; for
    /// u > 1 the ε1 u term bounds ε1 by itself).
    pub eps1_max: f64,
    /// Interior-point iteration limit.
    pub max_iter: u32,
    /// Let clarabel print its iteration log to stdout (for diagnosis only).
    pub verbose: bool,
}

impl Default for DesignOptions {
    fn default() -> Self {
        Self {
            u: 0.0,
            h_scale: 0.1,
            e: 1.0,
            pole_radius: 50.0,
            pole_center: -50.0,
            margin: 1e-3,
            eps1_max: 1e6,
            max_iter: 200,
            verbose: false,
        }
    }
}

impl DesignOptions {
    /// Checks that every number is finite, `u, h_scale, e ≥ 0`, `margin, pole_radius > 0`,
    /// `eps1_max > margin`, and that the disk lies in the closed left half-plane
    /// (`pole_center ≤ −pole_radius`).
    pub fn validate(&self) -> Result<(), CertifyError> {
        let bad = |name: &'static str, value: f64, reason: &'static str| {
            Err(CertifyError::InvalidOptions {
                name,
                value,
                reason,
            })
        };
        for (name, value) in [
            ("u", self.u),
            ("h_scale", self.h_scale),
            ("e", self.e),
            ("pole_radius", self.pole_radius),
            ("pole_center", self.pole_center),
            ("margin", self.margin),
            ("eps1_max", self.eps1_max),
        ] {
            if !value.is_finite() {
                return bad(name, value, "must be finite");
            }
        }
        for (name, value) in [("u", self.u), ("h_scale", self.h_scale), ("e", self.e)] {
            if value < 0.0 {
                return bad(name, value, "must be >= 0");
            }
        }
        if self.margin <= 0.0 {
            return bad("margin", self.margin, "must be > 0");
        }
        if self.pole_radius <= 0.0 {
            return bad("pole_radius", self.pole_radius, "must be > 0");
        }
        if self.pole_center > -self.pole_radius {
            return bad(
                "pole_center",
                self.pole_center,
                "must be <= -pole_radius (disk in the left half-plane)",
            );
        }
        if self.eps1_max <= self.margin {
            return bad("eps1_max", self.eps1_max, "must be > margin");
        }
        if self.max_iter == 0 {
            return bad("max_iter", 0.0, "must be > 0");
        }
        Ok(())
    }

    /// The options a gains file was designed with (margin, cap and iteration limit at their
    /// defaults: they do not enter the matrices of the certificate).
    pub fn from_settings(settings: &DesignSettings) -> Self {
        Self {
            u: settings.u,
            h_scale: settings.h_scale,
            e: settings.e,
            pole_radius: settings.pole_radius,
            pole_center: settings.pole_center,
            ..Self::default()
        }
    }

    /// The part of the options recorded in a gains file.
    pub fn settings(&self) -> DesignSettings {
        DesignSettings {
            u: self.u,
            h_scale: self.h_scale,
            e: self.e,
            pole_radius: self.pole_radius,
            pole_center: self.pole_center,
        }
    }
}

/// Which matrix of the certificate failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Check {
    /// X > 0.
    LyapunovPositive,
    /// LMI (24) of a rule (0-based index).
    Hinf {
        /// Rule index, 0..4.
        rule: usize,
    },
    /// The pole-region LMI of a rule (0-based index).
    PoleRegion {
        /// Rule index, 0..4.
        rule: usize,
    },
}

impl fmt::Display for Check {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Check::LyapunovPositive => write!(f, "X > 0"),
            Check::Hinf { rule } => write!(f, "LMI (24) of rule {}", rule + 1),
            Check::PoleRegion { rule } => write!(f, "pole-region LMI of rule {}", rule + 1),
        }
    }
}

/// Why a certificate does not hold (or cannot be computed).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CertifyError {
    /// An option (or a gains file's `[settings]`) is out of range.
    #[error("invalid design option {name} = {value}: {reason}")]
    InvalidOptions {
        /// The option.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The rule it breaks.
        reason: &'static str,
    },
    /// The model, tyre or envelope is unusable.
    #[error("design model: {0}")]
    Model(#[from] ModelError),
    /// A matrix of the certificate is not definite as it must be.
    #[error("certificate failed: {which} has eigenvalue {eigenvalue}")]
    CertificateFailed {
        /// The matrix that failed.
        which: Check,
        /// Its offending eigenvalue (max for the LMIs, min for X).
        eigenvalue: f64,
    },
}

/// Recomputes the certificate of a gains file from its own numbers (X, L_i, ε1, ε2, γ and
/// settings): X > 0, each LMI (24) < 0 and each pole-region LMI < 0, with nalgebra.
pub fn certify(gains: &Gains) -> Result<Certificate, CertifyError> {
    let options = DesignOptions::from_settings(&gains.settings);
    options.validate()?;
    let model = gains.model();
    validate_model(&model)?;
    certify_parts(&model, gains, &options)
}

pub(crate) fn certify_parts(
    model: &TsModel,
    gains: &Gains,
    options: &DesignOptions,
) -> Result<Certificate, CertifyError> {
    let x = Matrix2::new(gains.x[0][0], gains.x[0][1], gains.x[1][0], gains.x[1][1]);
    let y = gains.l.map(|l| x * Vector2::new(l[0], l[1]));
    let rho = gains.gamma * gains.gamma;
    let eps1 = gains.certificate.eps1;
    let eps2 = gains.certificate.eps2;

    let x_min = min_eigenvalue_2(&x);
    if x_min.is_nan() || x_min <= 0.0 || x[(0, 1)] != x[(1, 0)] {
        return Err(CertifyError::CertificateFailed {
            which: Check::LyapunovPositive,
            eigenvalue: x_min,
        });
    }
    let mut lmi_max = [0.0; 4];
    for (rule, m) in lmi_matrices(model, &x, &y, eps1, eps2, rho, options)
        .iter()
        .enumerate()
    {
        let max = max_eigenvalue(m);
        if max.is_nan() || max >= 0.0 {
            return Err(CertifyError::CertificateFailed {
                which: Check::Hinf { rule },
                eigenvalue: max,
            });
        }
        lmi_max[rule] = max;
    }
    let mut pole_max = Vec::with_capacity(4);
    for (rule, m) in pole_region_matrices(model, &x, &y, options)
        .iter()
        .enumerate()
    {
        let max = max_eigenvalue(m);
        if max.is_nan() || max >= 0.0 {
            return Err(CertifyError::CertificateFailed {
                which: Check::PoleRegion { rule },
                eigenvalue: max,
            });
        }
        pole_max.push(max);
    }
    Ok(Certificate {
        x_min_eigenvalue: x_min,
        lmi_max_eigenvalues: lmi_max,
        pole_region_max_eigenvalues: pole_max,
        eps1,
        eps2,
    })
}

/// The four 10×10 matrices of LMI (24) at given values of the decision variables (`rho` = γ²).
///
/// Row/column order: e (2), w (1), n (1), w̄ (2), ñ (1), the ε1 block (2), the ε2 block (1).
/// A design is certified when every one of them is negative definite.
pub fn lmi_matrices(
    model: &TsModel,
    x: &Matrix2<f64>,
    y: &[Vector2<f64>; 4],
    eps1: f64,
    eps2: f64,
    rho: f64,
    options: &DesignOptions,
) -> [DMatrix<f64>; 4] {
    std::array::from_fn(|i| lmi_matrix(model, i, x, &y[i], eps1, eps2, rho, options))
}

/// Index of each block's first row in the matrix of (24).
pub(crate) const E: usize = 0;
const W: usize = 2;
const N: usize = 3;
const WBAR: usize = 4;
const NTILDE: usize = 6;
pub(crate) const EPS1: usize = 7;
const EPS2: usize = 9;
/// Size of the matrix of (24).
pub const LMI_SIZE: usize = 10;

#[allow(clippy::too_many_arguments)]
fn lmi_matrix(
    model: &TsModel,
    rule: usize,
    x: &Matrix2<f64>,
    y: &Vector2<f64>,
    eps1: f64,
    eps2: f64,
    rho: f64,
    options: &DesignOptions,
) -> DMatrix<f64> {
    let a = model.a[rule];
    let c = model.c;
    let cz_t_cz = Matrix2::identity();
    let h = model.b1 * options.h_scale;
    let theta = a.transpose() * x + x * a - c.transpose() * y.transpose() - y * c
        + Matrix2::identity() * (eps1 * options.u)
        + cz_t_cz;

    let mut m = DMatrix::zeros(LMI_SIZE, LMI_SIZE);
    let mut put = |row: usize, col: usize, value: f64| {
        m[(row, col)] = value;
        m[(col, row)] = value;
    };
    let xb1 = x * model.b1;
    let xb2 = x * model.b2;
    let xh = x * h;
    for r in 0..2 {
        for c in 0..2 {
            put(E + r, E + c, theta[(r, c)]);
            put(E + r, WBAR + c, x[(r, c)]);
            put(E + r, EPS1 + c, x[(r, c)]);
        }
        put(E + r, W, xb1[r]);
        put(E + r, N, -y[r]);
        put(E + r, NTILDE, xb2[r]);
        put(E + r, EPS2, xh[r]);
    }
    put(W, W, -rho + eps2 * options.e * options.e);
    put(N, N, -rho);
    put(WBAR, WBAR, -rho);
    put(WBAR + 1, WBAR + 1, -rho);
    put(NTILDE, NTILDE, -rho);
    put(EPS1, EPS1, -eps1);
    put(EPS1 + 1, EPS1 + 1, -eps1);
    put(EPS2, EPS2, -eps2);
    m
}

/// The four 4×4 pole-region LMIs `[[−rX, qX + XA_i − Y_iC], [*, −rX]]` (centre −q, radius r).
pub fn pole_region_matrices(
    model: &TsModel,
    x: &Matrix2<f64>,
    y: &[Vector2<f64>; 4],
    options: &DesignOptions,
) -> [DMatrix<f64>; 4] {
    let r = options.pole_radius;
    let q = -options.pole_center;
    std::array::from_fn(|i| {
        let off = x * q + x * model.a[i] - y[i] * model.c;
        let mut m = DMatrix::zeros(4, 4);
        for row in 0..2 {
            for col in 0..2 {
                m[(row, col)] = -r * x[(row, col)];
                m[(2 + row, 2 + col)] = -r * x[(row, col)];
                m[(row, 2 + col)] = off[(row, col)];
                m[(2 + col, row)] = off[(row, col)];
            }
        }
        m
    })
}

/// Checks that the model's numbers are usable: vehicle, envelope, finite bounds with width.
pub(crate) fn validate_model(model: &TsModel) -> Result<(), ModelError> {
    model.vehicle.validate()?;
    model.envelope.validate()?;
    let b = model.bounds;
    let finite = [b.fv_min, b.fv_max, b.fw_min, b.fw_max]
        .iter()
        .all(|v| v.is_finite());
    if !finite || b.fv_max < b.fv_min || b.fw_max < b.fw_min {
        return Err(ModelError::DegenerateBounds(b));
    }
    let all_finite = model.a.iter().all(|a| a.iter().all(|v| v.is_finite()))
        && model
            .b1
            .iter()
            .chain(model.b2.iter())
            .all(|v| v.is_finite());
    if !all_finite {
        return Err(ModelError::DegenerateBounds(b));
    }
    Ok(())
}

pub(crate) fn max_eigenvalue(m: &DMatrix<f64>) -> f64 {
    SymmetricEigen::new(m.clone())
        .eigenvalues
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max)
}

pub(crate) fn min_eigenvalue_2(x: &Matrix2<f64>) -> f64 {
    SymmetricEigen::new(*x)
        .eigenvalues
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};

    use super::*;
    use crate::gains::GainsError;

    fn workspace() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
    }

    fn shipped() -> (String, Gains) {
        let path = workspace().join("systemd/gains.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let gains = Gains::from_toml_str(&text, "systemd/gains.toml").unwrap();
        (text, gains)
    }

    fn gains_files(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                gains_files(&path, out);
            } else if path.to_string_lossy().ends_with("gains.toml") {
                out.push(path);
            }
        }
    }

    /// Every gains file in the repository loads, so its recomputed certificate holds and
    /// agrees with the stored one.
    #[test]
    fn every_shipped_gains_file_certifies_on_load() {
        let mut files = Vec::new();
        for dir in ["systemd", "report", "tests"] {
            gains_files(&workspace().join(dir), &mut files);
        }
        assert!(files.len() >= 2, "{files:?}");
        for path in files {
            let g = Gains::load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(certify(&g).unwrap(), g.certificate, "{}", path.display());
        }
    }

    /// A hand-edited L is refused on load: grossly (the LMIs fail) and slightly (they still
    /// hold, but the stored certificate is no longer what the numbers give).
    #[test]
    fn hand_edited_gains_are_refused_on_load() {
        let (text, g) = shipped();
        let l12 = g.l[0][1].to_string();
        assert_eq!(text.matches(&l12).count(), 1, "{l12} must occur once");

        for (edit, lmis_fail) in [(10.0, true), (1.001, false)] {
            let edited = text.replace(&l12, &(g.l[0][1] * edit).to_string());
            let parsed: Gains = toml::from_str(&edited).unwrap();
            assert_eq!(certify(&parsed).is_err(), lmis_fail, "L1 × {edit}");
            match Gains::from_toml_str(&edited, "edited.toml") {
                Err(GainsError::Invalid { reason, .. }) => {
                    assert!(reason.contains("certificate"), "{reason}")
                }
                other => panic!("L1 × {edit}: expected Invalid, got {other:?}"),
            }
        }

        // γ below what the LMIs allow, X not positive definite, a doctored certificate.
        let mut low_gamma = g.clone();
        low_gamma.gamma *= 0.5;
        assert!(matches!(
            certify(&low_gamma),
            Err(CertifyError::CertificateFailed {
                which: Check::Hinf { .. },
                ..
            })
        ));
        assert!(low_gamma.validate("low").is_err());
        let mut not_pd = g.clone();
        not_pd.x[0][0] = -1.0;
        assert!(matches!(
            certify(&not_pd),
            Err(CertifyError::CertificateFailed {
                which: Check::LyapunovPositive,
                ..
            })
        ));
        let mut doctored = g.clone();
        doctored.certificate.lmi_max_eigenvalues[2] = -1.0;
        assert!(doctored.validate("doctored").is_err());
        g.validate("shipped").unwrap();
    }
}
