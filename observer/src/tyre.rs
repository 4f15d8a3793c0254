//! Tyre–road friction μ(λ, v): the Burckhardt model (paper eq. 5) and the Pacejka Magic Formula.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::ModelError;

/// A longitudinal friction law μ(λ, v).
///
/// Implementations are odd in slip (μ(−λ) = −μ(λ)) so that a wheel spinning faster than the
/// body (negative slip) pushes instead of brakes, and they are finite for every finite input.
pub trait TyreModel {
    /// Friction coefficient at slip `slip` and vehicle speed `speed_mps`.
    fn mu(&self, slip: f64, speed_mps: f64) -> f64;

    /// ∂μ/∂λ, by central difference unless a model knows better. Used by the EKF.
    fn dmu_dslip(&self, slip: f64, speed_mps: f64) -> f64 {
        let h = 1e-6;
        (self.mu(slip + h, speed_mps) - self.mu(slip - h, speed_mps)) / (2.0 * h)
    }
}

/// Burckhardt's friction model, eq. (5): `μ = (c1 (1 − e^{−c2 λ}) − c3 λ) e^{−c4 λ v}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Burckhardt {
    /// Peak of the curve.
    pub c1: f64,
    /// Shape of the curve.
    pub c2: f64,
    /// Difference between the peak and the value at λ = 1.
    pub c3: f64,
    /// Wetness characteristic, 0.02–0.04 s/m.
    #[serde(default = "default_c4")]
    pub c4: f64,
}

/// Default wetness characteristic, s/m.
pub const DEFAULT_C4: f64 = 0.03;

fn default_c4() -> f64 {
    DEFAULT_C4
}

impl Burckhardt {
    /// Checks that the coefficients are finite and give a friction curve that rises from zero.
    pub fn validate(&self) -> Result<(), ModelError> {
        for (name, value) in [
            ("c1", self.c1),
            ("c2", self.c2),
            ("c3", self.c3),
            ("c4", self.c4),
        ] {
            if !value.is_finite() || value < 0.0 {
                return Err(ModelError::NonPositive { name, value });
            }
        }
        if self.c1 == 0.0 || self.c2 == 0.0 {
            return Err(ModelError::NonPositive {
                name: if self.c1 == 0.0 { "c1" } else { "c2" },
                value: 0.0,
            });
        }
        Ok(())
    }

    /// Slip at the peak of the curve at zero speed: dμ/dλ = c1 c2 e^{−c2 λ} − c3 = 0.
    pub fn peak_slip(&self) -> f64 {
        if self.c3 <= 0.0 || self.c1 * self.c2 <= self.c3 {
            return 1.0;
        }
        ((self.c1 * self.c2 / self.c3).ln() / self.c2).clamp(0.0, 1.0)
    }
}

impl TyreModel for Burckhardt {
    fn mu(&self, slip: f64, speed_mps: f64) -> f64 {
        let s = slip.abs().min(1.0);
        let v = speed_mps.abs();
        let mu = (self.c1 * (1.0 - (-s * self.c2).exp()) - s * self.c3) * (-self.c4 * s * v).exp();
        mu.copysign(slip)
    }
}

/// The Pacejka Magic Formula, `μ = D sin(C atan(Bλ − E(Bλ − atan Bλ)))`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pacejka {
    /// Stiffness factor.
    pub b: f64,
    /// Shape factor.
    pub c: f64,
    /// Peak factor (the peak μ).
    pub d: f64,
    /// Curvature factor.
    pub e: f64,
}

impl Default for Pacejka {
    /// Commonly quoted dry-tarmac longitudinal coefficients.
    fn default() -> Self {
        Self {
            b: 10.0,
            c: 1.9,
            d: 1.0,
            e: 0.97,
        }
    }
}

impl TyreModel for Pacejka {
    fn mu(&self, slip: f64, _speed_mps: f64) -> f64 {
        let s = slip.clamp(-1.0, 1.0);
        let bs = self.b * s;
        self.d * (self.c * (bs - self.e * (bs - bs.atan())).atan()).sin()
    }
}

/// Any tyre model, as stored in configs, scenarios and gains files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "kebab-case")]
pub enum Tyre {
    /// Burckhardt, eq. (5).
    Burckhardt(Burckhardt),
    /// Pacejka Magic Formula.
    Pacejka(Pacejka),
}

impl Tyre {
    /// Validates the coefficients.
    pub fn validate(&self) -> Result<(), ModelError> {
        match self {
            Tyre::Burckhardt(b) => b.validate(),
            Tyre::Pacejka(p) => {
                for (name, value) in [("b", p.b), ("c", p.c), ("d", p.d), ("e", p.e)] {
                    if !value.is_finite() {
                        return Err(ModelError::NonPositive { name, value });
                    }
                }
                if p.b <= 0.0 || p.d <= 0.0 {
                    return Err(ModelError::NonPositive {
                        name: "b/d",
                        value: p.b.min(p.d),
                    });
                }
                Ok(())
            }
        }
    }
}

impl From<Surface> for Tyre {
    fn from(surface: Surface) -> Self {
        Tyre::Burckhardt(surface.burckhardt())
    }
}

impl TyreModel for Tyre {
    fn mu(&self, slip: f64, speed_mps: f64) -> f64 {
        match self {
            Tyre::Burckhardt(b) => b.mu(slip, speed_mps),
            Tyre::Pacejka(p) => p.mu(slip, speed_mps),
        }
    }
}

/// The Burckhardt road presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Surface {
    /// Dry asphalt (paper scenario 1).
    DryAsphalt,
    /// Wet asphalt.
    WetAsphalt,
    /// Dry concrete.
    DryConcrete,
    /// Dry cobblestone.
    DryCobblestone,
    /// Wet cobblestone (paper scenario 2).
    WetCobblestone,
    /// Snow.
    Snow,
    /// Ice.
    Ice,
}

impl Surface {
    /// Every preset, in a stable order.
    pub const ALL: [Surface; 7] = [
        Surface::DryAsphalt,
        Surface::WetAsphalt,
        Surface::DryConcrete,
        Surface::DryCobblestone,
        Surface::WetCobblestone,
        Surface::Snow,
        Surface::Ice,
    ];

    /// The preset's name as written in configs: `dry-asphalt`, `wet-cobblestone`, ...
    pub fn name(self) -> &'static str {
        match self {
            Surface::DryAsphalt => "dry-asphalt",
            Surface::WetAsphalt => "wet-asphalt",
            Surface::DryConcrete => "dry-concrete",
            Surface::DryCobblestone => "dry-cobblestone",
            Surface::WetCobblestone => "wet-cobblestone",
            Surface::Snow => "snow",
            Surface::Ice => "ice",
        }
    }

    /// Burckhardt coefficients (c1, c2, c3) of the preset, with c4 = 0.03 s/m.
    pub fn burckhardt(self) -> Burckhardt {
        let (c1, c2, c3) = match self {
            Surface::DryAsphalt => (1.2801, 23.99, 0.52),
            Surface::WetAsphalt => (0.857, 33.822, 0.347),
            Surface::DryConcrete => (1.1973, 25.168, 0.5373),
            Surface::DryCobblestone => (1.3713, 6.4565, 0.6691),
            Surface::WetCobblestone => (0.4004, 33.708, 0.1204),
            Surface::Snow => (0.1946, 94.129, 0.0646),
            Surface::Ice => (0.05, 306.39, 0.0),
        };
        Burckhardt {
            c1,
            c2,
            c3,
            c4: DEFAULT_C4,
        }
    }
}

impl fmt::Display for Surface {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Surface {
    type Err = ModelError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Surface::ALL
            .into_iter()
            .find(|surface| surface.name() == s)
            .ok_or_else(|| ModelError::UnknownSurface(s.to_owned()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn dry_asphalt_peak_matches_literature() {
        let b = Surface::DryAsphalt.burckhardt();
        // The well-known peak: λ ≈ 0.17, μ ≈ 1.17 at standstill.
        let peak = b.peak_slip();
        assert!((peak - 0.17).abs() < 0.01, "peak slip {peak}");
        assert!((b.mu(peak, 0.0) - 1.17).abs() < 0.01);
        // Locked wheel: μ(1) = c1 (1 − e^{−c2}) − c3.
        assert!((b.mu(1.0, 0.0) - (1.2801 * (1.0 - (-23.99f64).exp()) - 0.52)).abs() < 1e-12);
    }

    #[test]
    fn names_round_trip_and_unknown_is_an_error() {
        for s in Surface::ALL {
            assert_eq!(s.name().parse::<Surface>().unwrap(), s);
        }
        assert!(matches!(
            "lava".parse::<Surface>(),
            Err(ModelError::UnknownSurface(name)) if name == "lava"
        ));
    }

    #[test]
    fn pacejka_peaks_near_d() {
        let p = Pacejka::default();
        let peak = (0..1000)
            .map(|i| p.mu(i as f64 / 1000.0, 20.0))
            .fold(f64::MIN, f64::max);
        assert!((peak - p.d).abs() < 1e-3);
    }

    proptest! {
        #[test]
        fn friction_is_odd_and_finite(slip in -10.0f64..10.0, v in -100.0f64..100.0) {
            for surface in Surface::ALL {
                let tyre = Tyre::from(surface);
                let mu = tyre.mu(slip, v);
                prop_assert!(mu.is_finite());
                prop_assert!((mu + tyre.mu(-slip, v)).abs() < 1e-12);
                prop_assert!(mu.abs() <= 1.4);
            }
            prop_assert!(Tyre::Pacejka(Pacejka::default()).mu(slip, v).is_finite());
        }
    }
}
