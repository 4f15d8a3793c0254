//! (c) The premise-mismatch bound: how large U in `dᵀd ≤ eᵀUe` must really be for this model
//! (see the module docs of [`crate::design`] for why that makes the LMIs infeasible).

use nalgebra::{Matrix2, Vector2};

use crate::fuzzy::{TsModel, premise_at};
use crate::tyre::Tyre;

/// Samples the smallest u with `dᵀd ≤ u eᵀe` for the premise-mismatch term
/// `d = Σ (μ_i(ξ) − μ_i(ξ̂)) A_i x` over the envelope: the square of a Lipschitz constant.
///
/// Both the true state x and the estimate x̂ range over a grid of the envelope (slip × speed,
/// ω = v(1 − λ)/R); the premises of x̂ are clamped into the envelope as the observer does. All
/// ordered grid pairs are tried, and at every grid point small steps in 16 directions catch
/// the local (Jacobian) limit. A sample gives a lower bound on the true supremum, which is
/// enough to show the LMI infeasible.
pub fn honest_u(model: &TsModel, tyre: &Tyre) -> f64 {
    const N_SLIP: usize = 24;
    const N_SPEED: usize = 24;
    const DIRECTIONS: usize = 16;
    let env = &model.envelope;
    let veh = &model.vehicle;
    let radius = veh.wheel_radius_m;
    let blended_at = |v: f64, omega: f64| {
        let slip = if v > 0.0 {
            1.0 - omega * radius / v
        } else {
            0.0
        };
        let premise = premise_at(tyre, veh, env, slip, v);
        model.blended(&model.memberships(premise))
    };
    let mut states = Vec::with_capacity(N_SLIP * N_SPEED);
    for i in 0..N_SLIP {
        let slip = env.slip_min + (env.slip_max - env.slip_min) * i as f64 / (N_SLIP - 1) as f64;
        for j in 0..N_SPEED {
            let v = env.speed_min_mps
                + (env.speed_max_mps - env.speed_min_mps) * j as f64 / (N_SPEED - 1) as f64;
            let x = Vector2::new(v, v * (1.0 - slip) / radius);
            states.push((x, blended_at(x[0], x[1])));
        }
    }
    let ratio = |x: &Vector2<f64>, a: &Matrix2<f64>, x_hat: &Vector2<f64>, a_hat: &Matrix2<f64>| {
        let e2 = (x - x_hat).norm_squared();
        if e2 > 0.0 {
            ((a - a_hat) * x).norm_squared() / e2
        } else {
            0.0
        }
    };
    let mut u: f64 = 0.0;
    for (x, a) in &states {
        for (x_hat, a_hat) in &states {
            u = u.max(ratio(x, a, x_hat, a_hat));
        }
        // Local limit: x̂ = x + h·(cos θ, sin θ), a step well above rounding, well below the grid.
        let h = 1e-5 * x.norm();
        for k in 0..DIRECTIONS {
            let theta = std::f64::consts::TAU * k as f64 / DIRECTIONS as f64;
            let x_hat = x + Vector2::new(theta.cos(), theta.sin()) * h;
            let a_hat = blended_at(x_hat[0], x_hat[1]);
            u = u.max(ratio(x, a, &x_hat, &a_hat));
        }
    }
    u
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fuzzy::Envelope;
    use crate::tyre::Surface;
    use crate::vehicle::QuarterVehicle;

    fn setup(surface: Surface) -> (Tyre, TsModel) {
        let tyre = Tyre::from(surface);
        let m = TsModel::new(&tyre, QuarterVehicle::default(), Envelope::default()).unwrap();
        (tyre, m)
    }

    #[test]
    fn honest_u_sees_the_local_slope_of_the_premises() {
        // A pure v error at low speed and small slip moves λ and hence μ/v steeply; u must be at
        // least the squared finite-difference slope of d there.
        let (tyre, model) = setup(Surface::DryAsphalt);
        let veh = model.vehicle;
        let v: f64 = 5.0;
        let x = Vector2::new(v, v * 0.9 / veh.wheel_radius_m);
        let a_of = |s: &Vector2<f64>| {
            let slip = 1.0 - s[1] * veh.wheel_radius_m / s[0];
            model.blended(&model.memberships(premise_at(&tyre, &veh, &model.envelope, slip, s[0])))
        };
        let x_hat = x + Vector2::new(0.01, 0.0);
        let d = (a_of(&x) - a_of(&x_hat)) * x;
        let local = d.norm_squared() / 0.01f64.powi(2);
        assert!(local > 0.0);
        assert!(honest_u(&model, &tyre) >= 0.9 * local);
    }
}
