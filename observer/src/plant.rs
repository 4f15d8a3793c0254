//! The closed-loop braking plant: one rigid body on one to four quarter-vehicle wheels, each on
//! its own road, with a first-order brake actuator per wheel and a bang-bang ABS.
//!
//! Each wheel carries `vehicle.mass_kg` of the body, so the body's deceleration is the mean of
//! the wheels' `Fz μ / M`. With one wheel this is exactly the paper's quarter-vehicle model.
//! The state (v, ω_i, T_b,i) is integrated with classic RK4; the caller picks the step
//! (the simulator and the paper reproduction use 1 ms).
//!
//! Beyond the paper (all off by default, and then the arithmetic is exactly the paper's):
//! - each wheel has its own true rolling radius [`Wheel::radius_m`];
//! - a wheel may get a drive torque ([`Plant::step_driven`]): it spins faster than the ground,
//!   the slip is negative (traction) and the tyre force pushes the body;
//! - a constant yaw rate [`Plant::yaw_rate_radps`] gives each wheel its own ground speed,
//!   v − ψ̇·y with y its lateral position ([`Wheel::lateral_position_m`], ISO 8855: positive to
//!   the left, so a positive ψ̇ is a left turn and the left wheels are the inner, slower ones);
//! - a road grade [`Plant::grade_rad`] (positive uphill) adds −g·sin θ to v';
//! - the accelerometer ([`Plant::accelerometer_mps2`]) reads v' + g·sin(θ − pitch), with the
//!   body pitched nose-down by [`Plant::pitch_rad_per_mps2`] per m/s² of deceleration.
//!
//! Slip is taken relative to each wheel's own ground speed v_g with its own radius R:
//! λ = (v_g − Rω) / max(v_g, Rω, 0.1 m/s). Braking (Rω ≤ v_g) this is eq. (4) with the usual
//! low-speed floor; under traction (Rω > v_g) the denominator is Rω, so λ stays in [−1, 0) and
//! is −1 for a wheel spinning at standstill. The tyre laws are odd in λ, so μ < 0 and the force
//! accelerates the body.

use crate::slip::slip;
use crate::tyre::{Tyre, TyreModel};
use crate::vehicle::QuarterVehicle;

/// Default first-order brake actuator time constant, s.
pub const DEFAULT_ACTUATOR_TAU_S: f64 = 0.02;
/// Slip regularisation speed used by the plant, m/s.
pub const PLANT_MIN_SPEED_MPS: f64 = 0.1;

/// One braked wheel of the plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wheel {
    /// The road under this wheel.
    pub tyre: Tyre,
    /// Angular speed ω, rad/s (≥ 0: a braked wheel locks, it does not spin backwards).
    pub wheel_speed_radps: f64,
    /// Brake torque actually applied (actuator output), N·m.
    pub brake_torque_nm: f64,
    /// True rolling radius of this wheel, m ([`Plant::new`] sets the vehicle's R).
    pub radius_m: f64,
    /// Lateral position of the wheel from the body's centre line, m, positive to the left
    /// (ISO 8855): left wheels at +b/2, right wheels at −b/2 for a track width b. Only matters
    /// with a yaw rate; [`Plant::new`] sets 0.
    pub lateral_position_m: f64,
}

/// The body and its wheels.
#[derive(Debug, Clone, PartialEq)]
pub struct Plant {
    /// Per-wheel quarter-vehicle parameters.
    pub vehicle: QuarterVehicle,
    /// Actuator time constant, s.
    pub actuator_tau_s: f64,
    /// Body speed v, m/s.
    pub speed_mps: f64,
    /// Distance travelled, m.
    pub distance_m: f64,
    /// The wheels.
    pub wheels: Vec<Wheel>,
    /// Constant yaw rate ψ̇, rad/s, positive turning left (default 0). Limited to v / max|y| so
    /// that no wheel's ground speed goes negative: at low speed the turn tightens to a pivot
    /// about the inner wheels, and at standstill the body does not turn.
    pub yaw_rate_radps: f64,
    /// Road grade angle θ, rad, positive uphill (default 0): v' gets −g·sin θ. The normal load
    /// stays M·g (cos θ is not applied; 0.5 % at a 10 % grade).
    pub grade_rad: f64,
    /// Body pitch per unit deceleration, rad per m/s² (default 0): pitch = this · (−v'),
    /// positive nose-down while braking. Only the accelerometer sees it.
    pub pitch_rad_per_mps2: f64,
    /// v' as the last step integrated it, (v₁ − v₀)/dt, for the accelerometer (`None` before
    /// the first step).
    step_accel_mps2: Option<f64>,
}

impl Plant {
    /// A plant rolling freely (ω = v/R, no brake) at `speed_mps`, one wheel per tyre.
    pub fn new(vehicle: QuarterVehicle, speed_mps: f64, tyres: &[Tyre]) -> Self {
        let wheels = tyres
            .iter()
            .map(|tyre| Wheel {
                tyre: *tyre,
                wheel_speed_radps: speed_mps / vehicle.wheel_radius_m,
                brake_torque_nm: 0.0,
                radius_m: vehicle.wheel_radius_m,
                lateral_position_m: 0.0,
            })
            .collect();
        Self {
            vehicle,
            actuator_tau_s: DEFAULT_ACTUATOR_TAU_S,
            speed_mps,
            distance_m: 0.0,
            wheels,
            yaw_rate_radps: 0.0,
            grade_rad: 0.0,
            pitch_rad_per_mps2: 0.0,
            step_accel_mps2: None,
        }
    }

    /// Sets every wheel rolling freely on its own ground speed, ω = v_g / R (after changing
    /// radii, lateral positions or the yaw rate of a new plant).
    pub fn roll_freely(&mut self) {
        for i in 0..self.wheels.len() {
            let ground = self.ground_speed(i, self.speed_mps);
            if let Some(w) = self.wheels.get_mut(i) {
                w.wheel_speed_radps = ground / w.radius_m;
            }
        }
    }

    /// The yaw rate in effect at body speed `v`: [`Self::yaw_rate_radps`], limited so that no
    /// wheel runs backwards.
    fn effective_yaw_rate(&self, v: f64) -> f64 {
        if self.yaw_rate_radps == 0.0 {
            return 0.0;
        }
        let reach = self
            .wheels
            .iter()
            .map(|w| w.lateral_position_m.abs())
            .fold(0.0, f64::max);
        if reach > 0.0 {
            let limit = v.max(0.0) / reach;
            self.yaw_rate_radps.clamp(-limit, limit)
        } else {
            0.0
        }
    }

    /// Ground speed under wheel `i` at body (centre) speed `v`: v − ψ̇·y, m/s.
    fn ground_speed(&self, i: usize, v: f64) -> f64 {
        let y = self.wheels.get(i).map_or(0.0, |w| w.lateral_position_m);
        v - self.effective_yaw_rate(v) * y
    }

    /// Ground speed under wheel `i` now, m/s (the body speed without a yaw rate).
    pub fn wheel_ground_speed_mps(&self, i: usize) -> f64 {
        self.ground_speed(i, self.speed_mps)
    }

    /// True slip of wheel `i`, relative to its own ground speed and radius.
    pub fn slip(&self, i: usize) -> f64 {
        self.wheels.get(i).map_or(0.0, |w| {
            plant_slip(
                self.ground_speed(i, self.speed_mps),
                w.wheel_speed_radps,
                w.radius_m,
            )
        })
    }

    /// Friction coefficient currently acting on wheel `i`.
    pub fn mu(&self, i: usize) -> f64 {
        self.wheels.get(i).map_or(0.0, |w| {
            w.tyre
                .mu(self.slip(i), self.ground_speed(i, self.speed_mps))
        })
    }

    /// Body acceleration v' (negative while braking), m/s²: the tyre forces and the grade.
    pub fn accel_mps2(&self) -> f64 {
        let n = self.wheels.len().max(1) as f64;
        let sum: f64 = (0..self.wheels.len())
            .map(|i| self.vehicle.derivatives(self.mu(i), 0.0).accel_mps2)
            .sum();
        sum / n - self.grade_accel_mps2()
    }

    /// g·sin θ: the part of the deceleration that comes from the grade, m/s².
    fn grade_accel_mps2(&self) -> f64 {
        self.vehicle.gravity_mps2 * self.grade_rad.sin()
    }

    /// What a longitudinal accelerometer fixed to the body reads, m/s²: v' + g·sin(θ − pitch),
    /// pitch = [`Self::pitch_rad_per_mps2`] · (−v'). θ and the body's attitude are nose-up
    /// positive, and the nose dives under braking: braking on a flat road (pitch > 0) the axis
    /// points down the way the car goes and picks up gravity's reaction, so it reads more
    /// negative than v' (as on a downhill). In 0.1.0 and before this read θ + pitch, the sign of a
    /// nose rising under braking. On a grade, gravity along the road is not an
    /// acceleration it can feel: it reads the tyre forces alone (coasting, only the drag that
    /// spins the wheels down with the body). Equals v' by default.
    ///
    /// v' is the mean over the last step, as the state was integrated: the derivative at the
    /// step's end is not what the body did when a light wheel's brake chatters within the step
    /// (at the end of a stop it read −10 m/s² while the body slowed at −4.7, and the estimator
    /// that trusted it was 0.7 m/s off). Before the first step, the derivative now.
    pub fn accelerometer_mps2(&self) -> f64 {
        let accel = self.step_accel_mps2.unwrap_or_else(|| self.accel_mps2());
        let pitch_rad = self.pitch_rad_per_mps2 * -accel;
        accel + self.vehicle.gravity_mps2 * (self.grade_rad - pitch_rad).sin()
    }

    /// Advances by `dt_s` with per-wheel brake torque commands (missing entries mean no brake).
    pub fn step(&mut self, dt_s: f64, torque_commands_nm: &[f64]) {
        self.step_driven(dt_s, torque_commands_nm, &[]);
    }

    /// Advances by `dt_s` with per-wheel brake torque commands and drive torques, N·m (missing
    /// entries mean none). A drive torque acts on the wheel directly (no actuator lag), against
    /// the brake: J ω' = R Fz μ − T_b + T_d.
    pub fn step_driven(&mut self, dt_s: f64, torque_commands_nm: &[f64], drive_torques_nm: &[f64]) {
        let n = self.wheels.len();
        let mut state = Vec::with_capacity(1 + 2 * n);
        state.push(self.speed_mps);
        for w in &self.wheels {
            state.push(w.wheel_speed_radps);
            state.push(w.brake_torque_nm);
        }
        let (brake, drive) = (torque_commands_nm, drive_torques_nm);
        let k1 = self.rhs(&state, brake, drive);
        let k2 = self.rhs(&axpy(&state, 0.5 * dt_s, &k1), brake, drive);
        let k3 = self.rhs(&axpy(&state, 0.5 * dt_s, &k2), brake, drive);
        let k4 = self.rhs(&axpy(&state, dt_s, &k3), brake, drive);
        let next: Vec<f64> = (0..state.len())
            .map(|j| state[j] + dt_s / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]))
            .collect();
        self.distance_m += dt_s * 0.5 * (self.speed_mps + next[0].max(0.0));
        if dt_s > 0.0 {
            self.step_accel_mps2 = Some((next[0].max(0.0) - self.speed_mps) / dt_s);
        }
        self.speed_mps = next[0].max(0.0);
        for (i, w) in self.wheels.iter_mut().enumerate() {
            // A braked wheel locks at ω = 0 rather than reversing.
            w.wheel_speed_radps = next[1 + 2 * i].max(0.0);
            w.brake_torque_nm = next[2 + 2 * i].max(0.0);
        }
    }

    fn rhs(&self, state: &[f64], commands: &[f64], drive: &[f64]) -> Vec<f64> {
        let n = self.wheels.len();
        let v = state[0];
        let mut d = vec![0.0; state.len()];
        let mut accel_sum = 0.0;
        for (i, w) in self.wheels.iter().enumerate() {
            let omega = state[1 + 2 * i].max(0.0);
            let torque = state[2 + 2 * i];
            let ground = self.ground_speed(i, v);
            let lambda = plant_slip(ground, omega, w.radius_m);
            let mu = w.tyre.mu(lambda, ground);
            let drive_nm = drive.get(i).copied().unwrap_or(0.0);
            let wheel = QuarterVehicle {
                wheel_radius_m: w.radius_m,
                ..self.vehicle
            };
            let der = wheel.derivatives(mu, torque - drive_nm);
            accel_sum += der.accel_mps2;
            // At lock the brake holds the wheel: no negative ω' from ω = 0.
            d[1 + 2 * i] = if omega <= 0.0 {
                der.wheel_accel_radps2.max(0.0)
            } else {
                der.wheel_accel_radps2
            };
            let command = commands.get(i).copied().unwrap_or(0.0).max(0.0);
            d[2 + 2 * i] = (command - torque) / self.actuator_tau_s;
        }
        let tyre_accel = if n == 0 { 0.0 } else { accel_sum / n as f64 };
        d[0] = tyre_accel - self.grade_accel_mps2();
        d
    }
}

/// Slip of a wheel at ground speed `ground_mps`, relative to the larger of the ground and the
/// rolling speed (see the module docs). Braking (Rω ≤ v_g) this is exactly
/// [`slip`](crate::slip::slip) with the plant's 0.1 m/s floor.
fn plant_slip(ground_mps: f64, wheel_speed_radps: f64, radius_m: f64) -> f64 {
    let rolling_mps = wheel_speed_radps * radius_m;
    if rolling_mps > ground_mps {
        let traction = (ground_mps - rolling_mps) / rolling_mps.max(PLANT_MIN_SPEED_MPS);
        if traction.is_finite() {
            traction.clamp(-1.0, 1.0)
        } else {
            0.0
        }
    } else {
        slip(ground_mps, wheel_speed_radps, radius_m, PLANT_MIN_SPEED_MPS)
    }
}

fn axpy(x: &[f64], a: f64, y: &[f64]) -> Vec<f64> {
    x.iter().zip(y).map(|(x, y)| x + a * y).collect()
}

/// Bang-bang slip control on the torque *level*: full torque below the target slip, none above.
///
/// Evaluated every plant step (1 ms) on the true slip, through the first-order actuator this
/// holds the slip in a narrow band around the target. (A bang-bang on the torque *rate*
/// instead swings the slow J = 12.9 kg·m² wheel between 0 and 0.84 slip.)
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BangBangAbs {
    /// Slip to hold.
    pub target_slip: f64,
    /// Torque applied below the target, N·m.
    pub max_torque_nm: f64,
}

/// Default ABS torque authority, N·m.
///
/// Well above R·Fz·μ_max for the Table I vehicle (≈ 790 N·m on dry asphalt): the heavy wheel
/// (J = 12.9 kg·m²) only reaches the target slip quickly with a large torque surplus. Measured
/// with `cargo run -p observer --example absband`: 1200 N·m never reaches 0.2 slip on dry
/// asphalt within the first second; 2000 N·m holds 0.194–0.204 after 0.5 s.
pub const DEFAULT_MAX_BRAKE_TORQUE_NM: f64 = 2000.0;

impl Default for BangBangAbs {
    fn default() -> Self {
        Self {
            target_slip: 0.2,
            max_torque_nm: DEFAULT_MAX_BRAKE_TORQUE_NM,
        }
    }
}

impl BangBangAbs {
    /// Torque command for a measured slip.
    pub fn command(&self, slip: f64) -> f64 {
        if slip < self.target_slip {
            self.max_torque_nm
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tyre::Surface;

    fn run_abs(surface: Surface, dt: f64, until_s: f64) -> Plant {
        let mut plant = Plant::new(QuarterVehicle::default(), 33.33, &[surface.into()]);
        let abs = BangBangAbs::default();
        let steps = (until_s / dt).round() as usize;
        for _ in 0..steps {
            let cmd = abs.command(plant.slip(0));
            plant.step(dt, &[cmd]);
        }
        plant
    }

    #[test]
    fn no_brake_keeps_speed() {
        let mut plant = Plant::new(
            QuarterVehicle::default(),
            20.0,
            &[Surface::DryAsphalt.into()],
        );
        for _ in 0..5000 {
            plant.step(1e-3, &[0.0]);
        }
        assert!((plant.speed_mps - 20.0).abs() < 1e-9);
        assert!((plant.distance_m - 100.0).abs() < 1e-6);
    }

    #[test]
    fn locked_wheel_decelerates_at_mu_of_one() {
        for surface in [Surface::DryAsphalt, Surface::Snow] {
            let mut plant = Plant::new(QuarterVehicle::default(), 30.0, &[surface.into()]);
            plant.wheels[0].wheel_speed_radps = 0.0;
            plant.wheels[0].brake_torque_nm = 5000.0;
            let v0 = plant.speed_mps;
            let dt = 1e-3;
            let expected = -9.81 * surface.burckhardt().mu(1.0, v0);
            let a = plant.accel_mps2();
            assert!((a - expected).abs() < 1e-9, "{a} vs {expected}");
            plant.step(dt, &[5000.0]);
            assert_eq!(plant.wheels[0].wheel_speed_radps, 0.0);
            assert!(((plant.speed_mps - v0) / dt - expected).abs() < 0.05);
        }
    }

    #[test]
    fn abs_holds_slip_band_on_dry_asphalt() {
        let dt = 1e-3;
        let mut plant = run_abs(Surface::DryAsphalt, dt, 0.5);
        let abs = BangBangAbs::default();
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for _ in 0..1000 {
            plant.step(dt, &[abs.command(plant.slip(0))]);
            lo = lo.min(plant.slip(0));
            hi = hi.max(plant.slip(0));
        }
        assert!(lo > 0.18 && hi < 0.22, "slip band {lo}..{hi}");
    }

    fn two_wheels(speed_mps: f64) -> Plant {
        let tyre: Tyre = Surface::DryAsphalt.into();
        let mut plant = Plant::new(QuarterVehicle::default(), speed_mps, &[tyre, tyre]);
        plant.wheels[0].lateral_position_m = 0.75;
        plant.wheels[1].lateral_position_m = -0.75;
        plant
    }

    #[test]
    fn the_defaults_are_the_paper_model() {
        let plant = Plant::new(QuarterVehicle::default(), 20.0, &[Surface::Snow.into()]);
        assert_eq!(plant.wheels[0].radius_m, 0.25);
        assert_eq!(plant.wheels[0].lateral_position_m, 0.0);
        assert_eq!(
            (
                plant.yaw_rate_radps,
                plant.grade_rad,
                plant.pitch_rad_per_mps2
            ),
            (0.0, 0.0, 0.0)
        );
        let mut braked = plant.clone();
        braked.step(1e-3, &[800.0]);
        let mut driven = plant.clone();
        driven.step_driven(1e-3, &[800.0], &[0.0]);
        assert_eq!(braked, driven);
        // Flat and unpitched it reads the step's mean v', within RK4's curvature of v.
        assert!((braked.accelerometer_mps2() - braked.accel_mps2()).abs() < 0.05);
    }

    #[test]
    fn slip_is_symmetric_between_braking_and_traction() {
        // Braking: eq. (4) with the 0.1 m/s floor, exactly.
        for (v, w) in [
            (20.0, 64.0),
            (20.0, 0.0),
            (0.05, 0.0),
            (0.0, 0.0),
            (20.0, 80.0),
        ] {
            assert_eq!(
                plant_slip(v, w, 0.25),
                slip(v, w, 0.25, PLANT_MIN_SPEED_MPS)
            );
        }
        // Traction: relative to the rolling speed, so bounded by −1.
        assert!((plant_slip(10.0, 48.0, 0.25) + 2.0 / 12.0).abs() < 1e-12);
        assert_eq!(plant_slip(0.0, 40.0, 0.25), -1.0);
        assert!((plant_slip(0.0, 0.2, 0.25) + 0.5).abs() < 1e-12);
        // The tyre law is odd: traction slip pushes the body forward.
        let tyre: Tyre = Surface::DryAsphalt.into();
        assert!(tyre.mu(plant_slip(10.0, 48.0, 0.25), 10.0) < 0.0);
    }

    #[test]
    fn a_yaw_rate_splits_left_and_right_wheel_speeds_by_yaw_times_track() {
        let mut plant = two_wheels(20.0);
        plant.yaw_rate_radps = 0.2;
        plant.roll_freely();
        for _ in 0..1000 {
            plant.step(1e-3, &[0.0, 0.0]);
        }
        let r = plant.vehicle.wheel_radius_m;
        let (left, right) = (
            plant.wheels[0].wheel_speed_radps * r,
            plant.wheels[1].wheel_speed_radps * r,
        );
        assert!((left - (20.0 - 0.2 * 0.75)).abs() < 1e-9, "{left}");
        assert!((right - (20.0 + 0.2 * 0.75)).abs() < 1e-9, "{right}");
        assert!((right - left - 0.2 * 1.5).abs() < 1e-9);
        assert!((plant.speed_mps - 20.0).abs() < 1e-9);
        assert!(plant.slip(0).abs() < 1e-12 && plant.slip(1).abs() < 1e-12);
        assert!((plant.wheel_ground_speed_mps(0) - left).abs() < 1e-9);
        // At a crawl the turn tightens so the inner wheel never runs backwards.
        let mut slow = two_wheels(0.05);
        slow.yaw_rate_radps = 0.2;
        assert_eq!(slow.wheel_ground_speed_mps(0), 0.0);
        assert!((slow.wheel_ground_speed_mps(1) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn a_grade_without_braking_decelerates_the_body_by_g_sin() {
        let theta = (0.08f64).atan();
        // A light wheel: the body decelerates at g·sin θ. (Its slip dynamics are fast, so
        // the step is 10 µs.)
        let light = QuarterVehicle {
            wheel_inertia_kgm2: 0.01,
            ..QuarterVehicle::default()
        };
        let mut plant = Plant::new(light, 20.0, &[Surface::DryAsphalt.into()]);
        plant.grade_rad = theta;
        for _ in 0..20_000 {
            plant.step(1e-5, &[0.0]);
        }
        let expected = 9.81 * theta.sin();
        let decel = (20.0 - plant.speed_mps) / 0.2;
        assert!(
            (decel - expected).abs() < 2e-3 * expected,
            "{decel} vs {expected}"
        );
        // The accelerometer feels no grade: it reads the tyre force alone, ≈ 0.
        assert!(
            plant.accelerometer_mps2().abs() < 1e-3,
            "{}",
            plant.accelerometer_mps2()
        );
        // Table I: the wheel's inertia shares the deceleration, M / (M + J/R²).
        let q = QuarterVehicle::default();
        let mut heavy = Plant::new(q, 20.0, &[Surface::DryAsphalt.into()]);
        heavy.grade_rad = theta;
        for _ in 0..2000 {
            heavy.step(1e-3, &[0.0]);
        }
        let share = q.mass_kg / (q.mass_kg + q.wheel_inertia_kgm2 / q.wheel_radius_m.powi(2));
        let decel = (20.0 - heavy.speed_mps) / 2.0;
        assert!(
            (decel - expected * share).abs() < 1e-2 * expected,
            "{decel}"
        );
        // Downhill it speeds up.
        let mut down = Plant::new(q, 20.0, &[Surface::DryAsphalt.into()]);
        down.grade_rad = -theta;
        down.step(1e-3, &[0.0]);
        assert!(down.speed_mps > 20.0);
    }

    /// The accelerometer reads what the body did: over any run of steps, its readings sum to
    /// the change of v (a light wheel's brake chattering at the end of a stop made the
    /// derivative at each step's end read twice the body's deceleration).
    #[test]
    fn the_accelerometer_integrates_to_the_speed_change() {
        let q = QuarterVehicle {
            wheel_inertia_kgm2: 0.93,
            ..QuarterVehicle::default()
        };
        let mut plant = Plant::new(q, 3.0, &[Surface::DryAsphalt.into()]);
        let abs = BangBangAbs {
            target_slip: 0.09,
            max_torque_nm: 2500.0,
        };
        let (dt, v0) = (1e-3, plant.speed_mps);
        let mut integral = 0.0;
        while plant.speed_mps > 1.0 {
            let command = abs.command(plant.slip(0));
            plant.step(dt, &[command]);
            integral += plant.accelerometer_mps2() * dt;
        }
        let change = plant.speed_mps - v0;
        assert!((integral - change).abs() < 1e-9, "{integral} vs {change}");
    }

    #[test]
    fn pitch_changes_only_the_accelerometer() {
        let mut flat = Plant::new(
            QuarterVehicle::default(),
            30.0,
            &[Surface::DryAsphalt.into()],
        );
        let mut pitched = flat.clone();
        pitched.pitch_rad_per_mps2 = 0.5f64.to_radians();
        for _ in 0..300 {
            flat.step(1e-3, &[1500.0]);
            pitched.step(1e-3, &[1500.0]);
        }
        assert_eq!(flat.speed_mps, pitched.speed_mps);
        assert_eq!(flat.wheels, pitched.wheels);
        // v' as the last step integrated it.
        let a = flat.accelerometer_mps2();
        assert!(a < -3.0, "braking: {a}");
        assert!((a - pitched.accel_mps2()).abs() < 0.05, "{a}");
        let expected = a - 9.81 * (0.5f64.to_radians() * -a).sin();
        assert!((pitched.accelerometer_mps2() - expected).abs() < 1e-12);
        // Nose down: more negative than v', like a downhill.
        assert!(pitched.accelerometer_mps2() < a);
    }

    #[test]
    fn a_rolling_radius_changes_omega_by_v_over_the_true_radius() {
        let mut plant = Plant::new(
            QuarterVehicle::default(),
            20.0,
            &[Surface::DryAsphalt.into()],
        );
        plant.wheels[0].radius_m = 0.26;
        plant.roll_freely();
        for _ in 0..1000 {
            plant.step(1e-3, &[0.0]);
        }
        assert!((plant.wheels[0].wheel_speed_radps - 20.0 / 0.26).abs() < 1e-9);
        assert!(plant.slip(0).abs() < 1e-12);
        assert!((plant.speed_mps - 20.0).abs() < 1e-9);
        // Braked, the slip is against the true radius.
        plant.wheels[0].wheel_speed_radps = 0.8 * 20.0 / 0.26;
        assert!((plant.slip(0) - 0.2).abs() < 1e-12);
    }

    #[test]
    fn a_drive_torque_from_standstill_accelerates_the_body() {
        let mut plant = Plant::new(
            QuarterVehicle::default(),
            0.0,
            &[Surface::DryAsphalt.into()],
        );
        let (mut prev, dt) = (0.0, 1e-3);
        for step in 0..4000 {
            plant.step_driven(dt, &[0.0], &[500.0]);
            let (v, slip, mu) = (plant.speed_mps, plant.slip(0), plant.mu(0));
            assert!(v.is_finite() && slip.is_finite() && mu.is_finite());
            assert!(v >= prev, "step {step}: {v} < {prev}");
            assert!((-1.0..=0.0).contains(&slip), "traction slip {slip}");
            prev = v;
        }
        // 500 N·m through R = 0.25 m on M + J/R² (481 kg) is about 4.2 m/s², less the slip.
        assert!(
            (12.0..17.0).contains(&plant.speed_mps),
            "{}",
            plant.speed_mps
        );
        assert!(plant.slip(0) < -0.01 && plant.accel_mps2() > 3.0);
        assert!(plant.wheels[0].wheel_speed_radps * 0.25 > plant.speed_mps);
    }

    #[test]
    fn rk4_converges_as_step_shrinks() {
        // A held torque step (a held input keeps the trajectory smooth, so RK4's order shows),
        // large enough to drive the wheel past the friction peak within the run.
        let simulate = |dt: f64| {
            let mut plant = Plant::new(
                QuarterVehicle::default(),
                30.0,
                &[Surface::WetAsphalt.into()],
            );
            let steps = (0.6 / dt).round() as usize;
            for _ in 0..steps {
                plant.step(dt, &[800.0]);
            }
            plant.wheels[0].wheel_speed_radps
        };
        let reference = simulate(1e-4);
        let errors: Vec<f64> = [8e-3, 4e-3, 2e-3, 1e-3]
            .iter()
            .map(|dt| (simulate(*dt) - reference).abs())
            .collect();
        assert!(errors[3] < 1e-6, "1 ms error {errors:?}");
        for pair in errors.windows(2) {
            // Fourth order: halving the step cuts the error by ~16; demand at least 8.
            assert!(pair[1] < pair[0] / 8.0, "{errors:?}");
        }
    }
}
