//! Monte Carlo stops (issue 12): random vehicles, roads, speeds, wheels and sensors, each
//! written as a `sim-bus` scenario and a matching `estimatord` config, and the bounds every
//! stop is held to.
//!
//! Generation is pure: [`generate`]`(seed, index, realism)` draws stop `index` from its own
//! ChaCha8 stream (`seed`, stream `index`), so any run can be reproduced alone, without
//! drawing the ones before it. Every value is rounded when drawn, so the [`Stop`] equals the
//! TOML written from it. The processes (design, simulate, replay, score) are in [`runner`];
//! the markdown summary is [`summary`]. Sensor faults (issue 16, `--fault`) are injected into a
//! stop with [`Stop::with_fault`] and tabled by [`faults`].
//!
//! Ranges (per corner, as the simulator's quarter vehicle: each wheel carries `mass_kg`):
//!
//! | what | range |
//! |---|---|
//! | M, J, R | 180–600 kg, 0.8–14 kg·m², 0.27–0.38 m |
//! | initial speed | 12–42 m/s |
//! | road | a preset (60 %), a random Burckhardt (20 %) or Pacejka (20 %) curve with peak μ 0.1–1.2 and peak slip 0.03–0.4 |
//! | wheels | 1–4, a random subset of FL FR RL RR; split-μ (left ≠ right road) in 30 % of the runs that have both sides |
//! | target slip | 0.07–0.25; on a road whose peak μ < 0.3 or whose peak slip < 0.1 (snow, ice): from the slip reaching 95 % of the peak (at least 0.07) to 0.04 above it |
//! | ABS torque | 1.5–3 × R·M·g·μ_peak (the highest peak among the wheels) |
//! | brake gains | 12–30 N·m/bar per wheel (raised so full torque stays ≤ 600 bar), the same in the daemon config |
//! | sensor noise | each σ 0.5–2 × the default (ω 0.1 rad/s, pressure 0.5 bar, accel 0.1 m/s²) |
//! | biases | accel ±0.1 m/s², pressure ±0.5 bar, wheel speed ±0.03 rad/s |
//! | accelerometer | not sent in 10 % of the runs (and then absent from the daemon config) |
//! | brake onset | 50 %: from the first frame (`brake_start_s = 0`); 50 %: after a 2–6 s cruise |
//!
//! With `realism`: true rolling radius off the nominal by a normal 0.5 % (1σ, the daemon's default rolling_radius_std), clipped at ±1.5 %, track width 1.4–1.7 m, yaw
//! rate ±0.2 rad/s, grade ±6 % (at most half the lowest peak μ, so every stop can stop),
//! pitch 0–0.15 °/(m/s²) nose-down under braking (the accelerometer over-reads a deceleration by
//! up to 2.6 %), random frame gaps (0.5–4 Hz, up to 0.1–0.7 s), in 60 % of the cruise-first
//! runs a traction phase (one axle driven, 0.3–1.5 m/s², ending ≥ 0.5 s before the brake), and
//! an accelerometer scale error of a normal 0.4 % (1σ; the daemon's accel_scale_std is 2 %),
//! clipped at ±1.2 %: either sign, so that an accelerometer that under-reads is drawn too.

use std::fmt::Write as _;

use observer::Surface;
use observer::tyre::{Burckhardt, Pacejka, Tyre, TyreModel};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::evaluation::{Evaluation, PrimaryStats};

pub mod faults;
pub mod runner;

use faults::{Injection, SensorFault};

/// The corners, in the simulator's and the daemon's order.
pub const CORNERS: [&str; 4] = ["FL", "FR", "RL", "RR"];

/// Peak μ from which a stop counts as high friction.
pub const HIGH_MU: f64 = 0.6;
/// Bound: max |error| while VehicleSpeedValid = 1, m/s.
pub const MAX_ERROR_VALID_MPS: f64 = 0.5;
/// Bound: share of the braking phase with VehicleSpeedValid = 1.
pub const MIN_VALID_SHARE: f64 = 0.9;
/// Bound: share of the valid rows with |error| ≤ 3σ.
pub const MIN_COVERAGE_3SIGMA: f64 = 0.99;
/// Bound for cruise-first stops: primary RMSE ≤ this × the best comparison's.
pub const CRUISE_MAX_RATIO: f64 = 0.5;

/// Bound: RMSE, m/s, by family and friction.
pub fn rmse_bound(family: Family, high_mu: bool) -> f64 {
    match (family, high_mu) {
        (Family::BrakedAtStart, true) => 0.10,
        (Family::BrakedAtStart, false) => 0.20,
        (Family::CruiseFirst, true) => 0.05,
        (Family::CruiseFirst, false) => 0.15,
    }
}

/// When the brake comes on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Family {
    /// Braked from the first frame (`brake_start_s = 0`): no wheel ever rolls free.
    BrakedAtStart,
    /// A 2–6 s unbraked cruise first.
    CruiseFirst,
}

impl Family {
    /// Both, in report order.
    pub const ALL: [Family; 2] = [Family::BrakedAtStart, Family::CruiseFirst];

    /// Human name.
    pub fn name(self) -> &'static str {
        match self {
            Family::BrakedAtStart => "braked at start",
            Family::CruiseFirst => "cruise first",
        }
    }
}

/// A road: a preset by name, or an inline curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Road {
    /// One of the Burckhardt presets.
    Preset(Surface),
    /// An inline Burckhardt or Pacejka curve.
    Curve(Tyre),
}

/// Where a friction curve peaks (at standstill, on a 0.001 slip grid).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// Peak μ.
    pub mu: f64,
    /// Slip at the peak.
    pub slip: f64,
    /// Smallest slip reaching 95 % of the peak (where a flat curve like ice "peaks").
    pub slip95: f64,
}

impl Road {
    /// The friction law.
    pub fn tyre(&self) -> Tyre {
        match self {
            Road::Preset(s) => Tyre::from(*s),
            Road::Curve(t) => *t,
        }
    }

    /// Where μ(λ, 0) peaks.
    pub fn peak(&self) -> Peak {
        let tyre = self.tyre();
        let mu: Vec<(f64, f64)> = (1..=1000)
            .map(|k| {
                let s = f64::from(k) * 1e-3;
                (s, tyre.mu(s, 0.0))
            })
            .collect();
        let (slip, peak) =
            mu.iter().copied().fold(
                (0.0, f64::NEG_INFINITY),
                |a, b| if b.1 > a.1 { b } else { a },
            );
        let slip95 = mu
            .iter()
            .find(|(_, m)| *m >= 0.95 * peak)
            .map_or(slip, |(s, _)| *s);
        Peak {
            mu: peak,
            slip,
            slip95,
        }
    }

    /// The value of a scenario's `road` key.
    pub fn toml(&self) -> String {
        match self {
            Road::Preset(s) => format!("\"{}\"", s.name()),
            Road::Curve(Tyre::Burckhardt(b)) => format!(
                "{{ c1 = {:?}, c2 = {:?}, c3 = {:?}, c4 = {:?} }}",
                b.c1, b.c2, b.c3, b.c4
            ),
            Road::Curve(Tyre::Pacejka(p)) => format!(
                "{{ model = \"pacejka\", b = {:?}, c = {:?}, d = {:?}, e = {:?} }}",
                p.b, p.c, p.d, p.e
            ),
        }
    }

    /// A short label for tables.
    pub fn label(&self) -> String {
        match self {
            Road::Preset(s) => s.name().to_owned(),
            Road::Curve(Tyre::Burckhardt(_)) => format!("burckhardt μ{:.2}", self.peak().mu),
            Road::Curve(Tyre::Pacejka(_)) => format!("pacejka μ{:.2}", self.peak().mu),
        }
    }
}

/// One braked wheel.
#[derive(Debug, Clone, PartialEq)]
pub struct Wheel {
    /// Corner, one of [`CORNERS`].
    pub name: &'static str,
    /// Its road.
    pub road: Road,
    /// K_b, N·m/bar (the scenario's and the daemon config's).
    pub brake_gain_nm_per_bar: f64,
    /// Realism: the true rolling radius, m (the daemon knows only the nominal one).
    pub rolling_radius_m: Option<f64>,
    /// Realism: the wheel is driven in the traction phase.
    pub driven: bool,
}

/// The ECU's sensor errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensors {
    /// ω noise σ, rad/s.
    pub wheel_speed_noise_radps: f64,
    /// ω bias, rad/s.
    pub wheel_speed_bias_radps: f64,
    /// Pressure noise σ, bar.
    pub pressure_noise_bar: f64,
    /// Pressure bias, bar.
    pub pressure_bias_bar: f64,
    /// Accelerometer noise σ, m/s².
    pub accel_noise_mps2: f64,
    /// Accelerometer bias, m/s².
    pub accel_bias_mps2: f64,
    /// Whether VehicleAccel is sent at all.
    pub send_accel: bool,
}

/// Realism: a traction phase before the brake.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    /// Torque on each driven wheel, N·m.
    pub torque_nm: f64,
    /// Start, s.
    pub from_s: f64,
    /// End, s (before the brake onset).
    pub until_s: f64,
}

/// Realism keys beyond the quarter vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Realism {
    /// `[vehicle] track_width_m`.
    pub track_width_m: f64,
    /// `[motion] yaw_rate_radps`.
    pub yaw_rate_radps: f64,
    /// `[motion] grade_percent`.
    pub grade_percent: f64,
    /// `[motion] pitch_deg_per_mps2`.
    pub pitch_deg_per_mps2: f64,
    /// `[drive]`, cruise-first runs only.
    pub drive: Option<Drive>,
    /// `[[fault]] kind = "random-gaps"`: rate, Hz.
    pub gap_rate_hz: f64,
    /// … and longest gap, s.
    pub gap_max_duration_s: f64,
    /// `[sensors] accel_scale`: the accelerometer's gain error (drawn last, so that adding it
    /// left every other draw of a stop as it was).
    pub accel_scale: f64,
}

/// One generated stop.
#[derive(Debug, Clone, PartialEq)]
pub struct Stop {
    /// The Monte Carlo seed it was drawn from.
    pub master_seed: u64,
    /// Its index in that sweep (its ChaCha stream).
    pub index: u64,
    /// The scenario's noise seed.
    pub noise_seed: u32,
    /// Body mass per corner, kg.
    pub mass_kg: f64,
    /// Wheel inertia, kg·m².
    pub wheel_inertia_kgm2: f64,
    /// Nominal wheel radius, m.
    pub wheel_radius_m: f64,
    /// Speed at t = 0, m/s.
    pub initial_speed_mps: f64,
    /// ABS slip target.
    pub target_slip: f64,
    /// ABS torque, N·m.
    pub max_torque_nm: f64,
    /// Brake onset, s (0: braked from the first frame).
    pub brake_start_s: f64,
    /// The braked wheels, in [`CORNERS`] order.
    pub wheels: Vec<Wheel>,
    /// Left and right wheels are on different roads.
    pub split_mu: bool,
    /// Sensor errors.
    pub sensors: Sensors,
    /// The realism keys, if drawn with `realism`.
    pub realism: Option<Realism>,
    /// The design envelope's top speed, m/s (covers every speed the stop reaches).
    pub design_speed_max_mps: f64,
    /// An injected sensor fault (issue 16; None as drawn, see [`Stop::with_fault`]).
    pub fault: Option<Injection>,
}

/// The ChaCha stream a stop's faulty wheel is drawn from: its own stream plus 2^63, so the
/// draw changes nothing in the stop (which uses stream `index`).
const FAULT_STREAM: u64 = 1 << 63;

fn round(x: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    (x * scale).round() / scale
}

fn draw(rng: &mut ChaCha8Rng, lo: f64, hi: f64, decimals: i32) -> f64 {
    round(rng.gen_range(lo..=hi), decimals)
}

fn random_road(rng: &mut ChaCha8Rng) -> Road {
    let kind = rng.gen_range(0..10);
    if kind < 6 {
        return Road::Preset(*Surface::ALL.choose(rng).unwrap_or(&Surface::DryAsphalt));
    }
    loop {
        let road = if kind < 8 {
            let c1 = draw(rng, 0.1, 1.4, 4);
            Road::Curve(Tyre::Burckhardt(Burckhardt {
                c1,
                c2: draw(rng, 6.0, 100.0, 3),
                c3: draw(rng, 0.0, 0.6 * c1, 4),
                c4: draw(rng, 0.02, 0.04, 4),
            }))
        } else {
            Road::Curve(Tyre::Pacejka(Pacejka {
                b: draw(rng, 4.0, 14.0, 3),
                c: draw(rng, 1.2, 1.9, 3),
                d: draw(rng, 0.1, 1.2, 3),
                e: draw(rng, -1.0, 0.9, 3),
            }))
        };
        let peak = road.peak();
        if (0.1..=1.2).contains(&peak.mu) && (0.03..=0.4).contains(&peak.slip) {
            return road;
        }
    }
}

/// Draws stop `index` of Monte Carlo seed `seed` (ChaCha8, stream `index`).
pub fn generate(seed: u64, index: u64, realism: bool) -> Stop {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    let noise_seed: u32 = rng.r#gen();
    let mass_kg = draw(&mut rng, 180.0, 600.0, 1);
    let wheel_inertia_kgm2 = draw(&mut rng, 0.8, 14.0, 3);
    let wheel_radius_m = draw(&mut rng, 0.27, 0.38, 4);
    let initial_speed_mps = draw(&mut rng, 12.0, 42.0, 2);
    let cruise_first = rng.gen_bool(0.5);
    let brake_start_s = if cruise_first {
        draw(&mut rng, 2.0, 6.0, 2)
    } else {
        0.0
    };

    let count = rng.gen_range(1..=4);
    let mut names: Vec<&'static str> = CORNERS.choose_multiple(&mut rng, count).copied().collect();
    names.sort_by_key(|n| CORNERS.iter().position(|c| c == n));
    let is_left = |n: &str| n.ends_with('L');
    let both_sides = names.iter().any(|n| is_left(n)) && names.iter().any(|n| !is_left(n));
    let left_road = random_road(&mut rng);
    let split_mu = both_sides && rng.gen_bool(0.3);
    let right_road = if split_mu {
        loop {
            let r = random_road(&mut rng);
            if r != left_road {
                break r;
            }
        }
    } else {
        left_road
    };
    let road_of = |n: &str| if is_left(n) { left_road } else { right_road };
    let peaks: Vec<Peak> = names.iter().map(|n| road_of(n).peak()).collect();
    let lowest = peaks
        .iter()
        .copied()
        .fold(peaks[0], |a, b| if b.mu < a.mu { b } else { a });
    let mu_max = peaks.iter().map(|p| p.mu).fold(0.0, f64::max);

    let target_slip = if lowest.mu < 0.3 || lowest.slip < 0.1 {
        let lo = lowest.slip95.clamp(0.07, 0.21);
        draw(&mut rng, lo, lo + 0.04, 3)
    } else {
        draw(&mut rng, 0.07, 0.25, 3)
    };
    let fz = mass_kg * 9.81;
    let max_torque_nm = round(rng.gen_range(1.5..=3.0) * wheel_radius_m * fz * mu_max, 1);
    let mut wheels: Vec<Wheel> = names
        .iter()
        .map(|&name| Wheel {
            name,
            road: road_of(name),
            brake_gain_nm_per_bar: round(
                rng.gen_range(12.0..=30.0f64).max(max_torque_nm / 600.0),
                2,
            ),
            rolling_radius_m: None,
            driven: false,
        })
        .collect();
    let sensors = Sensors {
        wheel_speed_noise_radps: draw(&mut rng, 0.05, 0.2, 4),
        wheel_speed_bias_radps: draw(&mut rng, -0.03, 0.03, 4),
        pressure_noise_bar: draw(&mut rng, 0.25, 1.0, 3),
        pressure_bias_bar: draw(&mut rng, -0.5, 0.5, 3),
        accel_noise_mps2: draw(&mut rng, 0.05, 0.2, 4),
        accel_bias_mps2: draw(&mut rng, -0.1, 0.1, 4),
        send_accel: !rng.gen_bool(0.1),
    };

    let mut top_speed = initial_speed_mps;
    let realism = realism.then(|| {
        for w in &mut wheels {
            // The daemon's prior: the configured radius is right to 0.5 % (1σ, a radius
            // calibrated once against GPS); a tyre further off is beyond 3σ.
            let error = rng.sample::<f64, _>(rand_distr::StandardNormal) * 0.005;
            w.rolling_radius_m = Some(round(
                wheel_radius_m * (1.0 + error.clamp(-0.015, 0.015)),
                5,
            ));
        }
        let grade_limit = (50.0 * lowest.mu).min(6.0);
        let grade_percent = draw(&mut rng, -grade_limit, grade_limit, 2);
        let drive = (cruise_first && rng.gen_bool(0.6)).then(|| {
            // One axle; the other when the chosen one has no wheel in the stop.
            let front = rng.gen_bool(0.5);
            let on_axle = |w: &Wheel, front: bool| w.name.starts_with('F') == front;
            let axle = if wheels.iter().any(|w| on_axle(w, front)) {
                front
            } else {
                !front
            };
            let mut driven = 0usize;
            let mut driven_mu = f64::INFINITY;
            for w in wheels.iter_mut().filter(|w| on_axle(w, axle)) {
                w.driven = true;
                driven += 1;
                driven_mu = driven_mu.min(w.road.peak().mu);
            }
            let accel = rng.gen_range(0.3..=1.5);
            // Per driven wheel: the body's mean force is driven/n of one wheel's.
            let torque = (accel * mass_kg * wheel_radius_m * wheels.len() as f64 / driven as f64)
                .min(0.8 * wheel_radius_m * fz * driven_mu);
            let from_s = draw(&mut rng, 0.0, 0.3 * brake_start_s, 2);
            let until_s = draw(&mut rng, from_s + 0.5, brake_start_s - 0.5, 2);
            Drive {
                torque_nm: round(torque, 1),
                from_s,
                until_s,
            }
        });
        if let Some(d) = drive {
            let n = wheels.len() as f64;
            let driven = wheels.iter().filter(|w| w.driven).count() as f64;
            top_speed +=
                d.torque_nm * driven / (n * mass_kg * wheel_radius_m) * (d.until_s - d.from_s);
        }
        // A downhill grade speeds the cruise up.
        top_speed += 9.81 * grade_percent.abs() / 100.0 * brake_start_s;
        Realism {
            track_width_m: draw(&mut rng, 1.4, 1.7, 3),
            yaw_rate_radps: draw(&mut rng, -0.2, 0.2, 4),
            grade_percent,
            pitch_deg_per_mps2: draw(&mut rng, 0.0, 0.15, 4),
            drive,
            gap_rate_hz: draw(&mut rng, 0.5, 4.0, 3),
            gap_max_duration_s: draw(&mut rng, 0.1, 0.7, 3),
            accel_scale: round(
                1.0 + (rng.sample::<f64, _>(rand_distr::StandardNormal) * 0.004)
                    .clamp(-0.012, 0.012),
                5,
            ),
        }
    });
    Stop {
        master_seed: seed,
        index,
        noise_seed,
        mass_kg,
        wheel_inertia_kgm2,
        wheel_radius_m,
        initial_speed_mps,
        target_slip,
        max_torque_nm,
        brake_start_s,
        wheels,
        split_mu,
        sensors,
        realism,
        design_speed_max_mps: (top_speed + 2.0).ceil().max(34.0),
        fault: None,
    }
}

impl Stop {
    /// When the brake comes on.
    pub fn family(&self) -> Family {
        if self.brake_start_s > 0.0 {
            Family::CruiseFirst
        } else {
            Family::BrakedAtStart
        }
    }

    /// The lowest peak μ among the wheels (a split-μ stop counts by its slippery side).
    pub fn peak_mu(&self) -> f64 {
        self.wheels
            .iter()
            .map(|w| w.road.peak().mu)
            .fold(f64::INFINITY, f64::min)
    }

    /// Peak μ ≥ [`HIGH_MU`].
    pub fn high_mu(&self) -> bool {
        self.peak_mu() >= HIGH_MU
    }

    /// The scenario's name and the stem of its files (with the fault's name after it).
    pub fn name(&self) -> String {
        let base = format!("mc-{}-{:04}", self.master_seed, self.index);
        match &self.fault {
            Some(f) => format!("{base}-{}", f.kind.name()),
            None => base,
        }
    }

    /// The same stop with sensor fault `kind` injected (None: an accelerometer fault on a stop
    /// without one). A wheel fault goes on a wheel drawn from the stop's own fault stream
    /// ([`FAULT_STREAM`]), the same wheel for every wheel fault of the stop; a stuck fault
    /// starts at the brake onset ([`Injection::new`]).
    pub fn with_fault(&self, kind: SensorFault) -> Option<Stop> {
        if kind.on_accel() && !self.sensors.send_accel {
            return None;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.master_seed);
        rng.set_stream(FAULT_STREAM | self.index);
        let wheel = self.wheels.choose(&mut rng)?.name;
        Some(Stop {
            fault: Some(Injection::new(kind, wheel, self.brake_start_s, true)),
            ..self.clone()
        })
    }

    /// The roads, left side first for split-μ.
    pub fn roads_label(&self) -> String {
        let mut labels: Vec<String> = Vec::new();
        for w in &self.wheels {
            let l = w.road.label();
            if !labels.contains(&l) {
                labels.push(l);
            }
        }
        labels.join(" / ")
    }

    /// One line of the key parameters.
    pub fn describe(&self) -> String {
        let wheels: Vec<&str> = self.wheels.iter().map(|w| w.name).collect();
        format!(
            "{}, {}{}, μ {:.2}, v0 {:.1} m/s, {} {}, M {:.0} kg, J {:.2} kg·m², R {:.3} m, λ* {:.3}, {}{}{}{}",
            self.family().name(),
            self.roads_label(),
            if self.split_mu { " (split-μ)" } else { "" },
            self.peak_mu(),
            self.initial_speed_mps,
            wheels.len(),
            wheels.join(" "),
            self.mass_kg,
            self.wheel_inertia_kgm2,
            self.wheel_radius_m,
            self.target_slip,
            if self.brake_start_s > 0.0 {
                format!("brake at {:.2} s", self.brake_start_s)
            } else {
                "brake from t = 0".to_owned()
            },
            if self.sensors.send_accel {
                ""
            } else {
                ", no accelerometer"
            },
            match &self.realism {
                Some(r) => format!(
                    ", realism (grade {:+.1} %, yaw {:+.2} rad/s{})",
                    r.grade_percent,
                    r.yaw_rate_radps,
                    if r.drive.is_some() { ", traction" } else { "" }
                ),
                None => String::new(),
            },
            match &self.fault {
                Some(f) => format!(", fault {}", f.label()),
                None => String::new(),
            }
        )
    }

    /// The `sim-bus` scenario file.
    pub fn scenario_toml(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "# Monte Carlo stop {} of seed {} (`report montecarlo`{}).\n# {}",
            self.index,
            self.master_seed,
            if self.realism.is_some() {
                " --realism"
            } else {
                ""
            },
            self.describe()
        );
        let _ = writeln!(s, "name = \"{}\"", self.name());
        let _ = writeln!(
            s,
            "description = \"Monte Carlo stop {} of seed {}\"",
            self.index, self.master_seed
        );
        let _ = writeln!(s, "initial_speed_mps = {:?}", self.initial_speed_mps);
        let _ = writeln!(s, "seed = {}", self.noise_seed);
        let _ = writeln!(s, "stop_speed_mps = 1.0");
        let _ = writeln!(s, "max_duration_s = 300.0");
        let _ = writeln!(s, "\n[vehicle]");
        let _ = writeln!(s, "mass_kg = {:?}", self.mass_kg);
        let _ = writeln!(s, "wheel_inertia_kgm2 = {:?}", self.wheel_inertia_kgm2);
        let _ = writeln!(s, "wheel_radius_m = {:?}", self.wheel_radius_m);
        if let Some(r) = &self.realism {
            let _ = writeln!(s, "track_width_m = {:?}", r.track_width_m);
        }
        let _ = writeln!(s, "\n[controller]");
        let _ = writeln!(s, "target_slip = {:?}", self.target_slip);
        let _ = writeln!(s, "max_torque_nm = {:?}", self.max_torque_nm);
        let _ = writeln!(s, "brake_start_s = {:?}", self.brake_start_s);
        let c = &self.sensors;
        let _ = writeln!(s, "\n[sensors]");
        let _ = writeln!(
            s,
            "wheel_speed_noise_radps = {:?}",
            c.wheel_speed_noise_radps
        );
        let _ = writeln!(s, "wheel_speed_bias_radps = {:?}", c.wheel_speed_bias_radps);
        let _ = writeln!(s, "pressure_noise_bar = {:?}", c.pressure_noise_bar);
        let _ = writeln!(s, "pressure_bias_bar = {:?}", c.pressure_bias_bar);
        let _ = writeln!(s, "accel_noise_mps2 = {:?}", c.accel_noise_mps2);
        let _ = writeln!(s, "accel_bias_mps2 = {:?}", c.accel_bias_mps2);
        let _ = writeln!(s, "send_accel = {}", c.send_accel);
        // Issue 16's pinned keys: an accelerometer fault in [sensors], a wheel's in its table.
        let fault_key = self.fault.as_ref().map(Injection::key);
        if let (Some(f), Some((key, value))) = (&self.fault, fault_key) {
            if f.wheel.is_none() {
                let _ = writeln!(s, "{key} = {value:?}");
            }
        }
        // An injected scale or sign fault replaces the drawn scale error.
        if let Some(r) = &self.realism {
            if fault_key.is_none_or(|(key, _)| key != "accel_scale") {
                let _ = writeln!(s, "accel_scale = {:?}", r.accel_scale);
            }
        }
        if let Some(r) = &self.realism {
            let _ = writeln!(s, "\n[motion]");
            let _ = writeln!(s, "yaw_rate_radps = {:?}", r.yaw_rate_radps);
            let _ = writeln!(s, "grade_percent = {:?}", r.grade_percent);
            let _ = writeln!(s, "pitch_deg_per_mps2 = {:?}", r.pitch_deg_per_mps2);
            if let Some(d) = &r.drive {
                let _ = writeln!(s, "\n[drive]");
                let _ = writeln!(s, "torque_nm = {:?}", d.torque_nm);
                let _ = writeln!(s, "from_s = {:?}", d.from_s);
                let _ = writeln!(s, "until_s = {:?}", d.until_s);
            }
        }
        for w in &self.wheels {
            let _ = writeln!(s, "\n[[wheel]]");
            let _ = writeln!(s, "name = \"{}\"", w.name);
            let _ = writeln!(s, "road = {}", w.road.toml());
            let _ = writeln!(s, "brake_gain_nm_per_bar = {:?}", w.brake_gain_nm_per_bar);
            if let Some(r) = w.rolling_radius_m {
                let _ = writeln!(s, "rolling_radius_m = {r:?}");
            }
            if w.driven {
                let _ = writeln!(s, "driven = true");
            }
            if let (Some(f), Some((key, value))) = (&self.fault, fault_key) {
                if f.wheel == Some(w.name) {
                    let _ = writeln!(s, "{key} = {value:?}");
                }
            }
        }
        if let Some(r) = &self.realism {
            let _ = writeln!(s, "\n[[fault]]");
            let _ = writeln!(s, "kind = \"random-gaps\"");
            let _ = writeln!(s, "start_s = 0.0");
            let _ = writeln!(s, "rate_hz = {:?}", r.gap_rate_hz);
            let _ = writeln!(s, "max_duration_s = {:?}", r.gap_max_duration_s);
        }
        s
    }

    /// The `estimatord` config: the nominal vehicle, the stop's wheels with their brake gains,
    /// the accelerometer when the stop sends it, the comparison observers on. `gains` is the
    /// gains file's path relative to the config.
    pub fn config_toml(&self, gains: &str) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "# estimatord config for Monte Carlo stop {} of seed {} (`report montecarlo`).\n\
             # Gains: `estimatord design --config THIS_FILE --output {gains}`.",
            self.index, self.master_seed
        );
        let _ = writeln!(s, "gains = \"{gains}\"");
        let _ = writeln!(s, "\n[vehicle]");
        let _ = writeln!(s, "mass_kg = {:?}", self.mass_kg);
        let _ = writeln!(s, "wheel_inertia_kgm2 = {:?}", self.wheel_inertia_kgm2);
        let _ = writeln!(s, "wheel_radius_m = {:?}", self.wheel_radius_m);
        let _ = writeln!(s, "\n[design]");
        let _ = writeln!(s, "road = \"dry-asphalt\"");
        let _ = writeln!(s, "\n[design.envelope]");
        let _ = writeln!(s, "slip_min = 0.02");
        let _ = writeln!(s, "slip_max = 0.30");
        let _ = writeln!(s, "speed_min_mps = 1.5");
        let _ = writeln!(s, "speed_max_mps = {:?}", self.design_speed_max_mps);
        for w in &self.wheels {
            let _ = writeln!(s, "\n[[wheel]]");
            let _ = writeln!(s, "name = \"{}\"", w.name);
            let _ = writeln!(s, "brake_gain_nm_per_bar = {:?}", w.brake_gain_nm_per_bar);
        }
        if self.sensors.send_accel {
            let _ = writeln!(s, "\n[accel]");
        }
        let _ = writeln!(s, "\n[outputs]");
        let _ = writeln!(s, "comparison = true");
        s
    }
}

/// What a scored run measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// The primary's accuracy, validity and σ.
    pub primary: PrimaryStats,
    /// RMSE of the Linear, Nonlinear and EKF comparisons.
    pub comparison_rmse: [Option<f64>; 3],
}

impl Outcome {
    /// From a scored run.
    pub fn from_evaluation(eval: &Evaluation) -> Self {
        let rmse = |name: &str| {
            eval.stats
                .iter()
                .find(|(e, _, _)| *e == name)
                .map(|(_, s, _)| s.rmse)
        };
        Self {
            primary: eval.primary,
            comparison_rmse: [rmse("linear"), rmse("nonlinear"), rmse("ekf")],
        }
    }

    /// The best comparison's RMSE.
    pub fn best_comparison_rmse(&self) -> Option<f64> {
        self.comparison_rmse
            .iter()
            .flatten()
            .copied()
            .reduce(f64::min)
    }

    /// Primary RMSE / best comparison RMSE.
    pub fn ratio(&self) -> Option<f64> {
        Some(self.primary.rmse? / self.best_comparison_rmse()?)
    }

    /// median σ / RMSE: how honest the σ is (≈ 1 when it matches the error).
    pub fn sigma_over_rmse(&self) -> Option<f64> {
        Some(self.primary.median_stddev? / self.primary.rmse?)
    }
}

/// Which of issue 12's bounds a run meets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bounds {
    /// max |error| while valid ≤ 0.5 m/s (false when never valid).
    pub max_error_valid: bool,
    /// valid ≥ 90 % of the braking phase.
    pub valid_share: bool,
    /// primary RMSE ≤ the best comparison's.
    pub beats_best: bool,
    /// 3σ coverage ≥ 99 % (false when there is no σ).
    pub coverage: bool,
    /// RMSE within [`rmse_bound`] for the family and friction.
    pub rmse: bool,
    /// Cruise first: RMSE ≤ 0.5 × the best comparison's (None for the other family).
    pub half_best: Option<bool>,
}

impl Bounds {
    /// The bounds of `stop` on `outcome`.
    pub fn check(stop: &Stop, outcome: &Outcome) -> Self {
        let p = &outcome.primary;
        let ratio = outcome.ratio();
        Self {
            // Never valid is no wrong value flagged valid (the valid share fails instead).
            max_error_valid: p.max_abs_valid.is_none_or(|e| e <= MAX_ERROR_VALID_MPS),
            valid_share: p.valid_share() >= MIN_VALID_SHARE,
            beats_best: ratio.is_some_and(|r| r <= 1.0),
            // Coverage is of valid rows; with none, nothing was claimed.
            coverage: p.valid_rows == 0
                || p.coverage_3sigma()
                    .is_some_and(|c| c >= MIN_COVERAGE_3SIGMA),
            rmse: p
                .rmse
                .is_some_and(|e| e <= rmse_bound(stop.family(), stop.high_mu())),
            half_best: (stop.family() == Family::CruiseFirst)
                .then(|| ratio.is_some_and(|r| r <= CRUISE_MAX_RATIO)),
        }
    }

    /// Every bound holds.
    pub fn all(&self) -> bool {
        self.failures().is_empty()
    }

    /// The bounds that do not hold, by name.
    pub fn failures(&self) -> Vec<&'static str> {
        [
            (self.max_error_valid, "max |error| while valid ≤ 0.5 m/s"),
            (self.valid_share, "valid ≥ 90 %"),
            (self.beats_best, "RMSE ≤ best comparison"),
            (self.coverage, "3σ coverage ≥ 99 %"),
            (self.rmse, "RMSE bound"),
            (
                self.half_best.unwrap_or(true),
                "RMSE ≤ 0.5 × best comparison",
            ),
        ]
        .into_iter()
        .filter(|(ok, _)| !ok)
        .map(|(_, name)| name)
        .collect()
    }
}

/// How one run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum RunResult {
    /// Designed, simulated, replayed and scored.
    Scored(Outcome),
    /// `estimatord design` failed for the stop's vehicle: counted, reported, not scored.
    DesignFailed(String),
    /// Anything else failed (sim-bus rejecting a generated scenario is a generator bug).
    Failed(String),
}

/// One run: the stop and how it ended.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRecord {
    /// What was run.
    pub stop: Stop,
    /// What came of it.
    pub result: RunResult,
}

impl RunRecord {
    /// The outcome, when scored.
    pub fn outcome(&self) -> Option<&Outcome> {
        match &self.result {
            RunResult::Scored(o) => Some(o),
            _ => None,
        }
    }

    /// The bounds, when scored (an unscored run meets none).
    pub fn bounds(&self) -> Option<Bounds> {
        self.outcome().map(|o| Bounds::check(&self.stop, o))
    }
}

fn cell(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "–".to_owned(), |v| format!("{v:.decimals$}"))
}

fn percent(v: Option<f64>) -> String {
    v.map_or_else(|| "–".to_owned(), |v| format!("{:.1} %", 100.0 * v))
}

fn distribution(values: &[f64], decimals: usize) -> String {
    use crate::stats::{max, median, quantile};
    if values.is_empty() {
        return "–".to_owned();
    }
    format!(
        "{} / {} / {}",
        cell(median(values), decimals),
        cell(quantile(values, 0.95), decimals),
        cell(max(values), decimals)
    )
}

/// The order the worst runs are listed in: max |error| while valid (never valid counts as 0:
/// nothing wrong was flagged valid), then the RMSE ratio, both descending. An unscored run
/// comes first.
pub fn worst(records: &[RunRecord], n: usize) -> Vec<&RunRecord> {
    let key = |r: &RunRecord| {
        let o = r.outcome();
        (
            o.map_or(f64::INFINITY, |o| o.primary.max_abs_valid.unwrap_or(0.0)),
            o.and_then(Outcome::ratio).unwrap_or(f64::INFINITY),
        )
    };
    let mut scored: Vec<&RunRecord> = records.iter().filter(|r| r.outcome().is_some()).collect();
    scored.sort_by(|a, b| {
        let (ka, kb) = (key(a), key(b));
        kb.0.total_cmp(&ka.0).then(kb.1.total_cmp(&ka.1))
    });
    scored.truncate(n);
    scored
}

/// The markdown report of a sweep: per family × friction and overall, the distributions,
/// the bound counts, the unscored runs and the worst `n_worst` stops.
pub fn summary(records: &[RunRecord], n_worst: usize) -> String {
    let mut out = String::new();
    let groups: Vec<(String, Vec<&RunRecord>)> = Family::ALL
        .iter()
        .flat_map(|&f| {
            [true, false].map(|high| {
                (
                    format!("{}, {} μ", f.name(), if high { "high" } else { "low" }),
                    records
                        .iter()
                        .filter(|r| r.stop.family() == f && r.stop.high_mu() == high)
                        .collect::<Vec<_>>(),
                )
            })
        })
        .chain(std::iter::once((
            "all".to_owned(),
            records.iter().collect(),
        )))
        .collect();

    out.push_str(
        "Primary VehicleSpeed over the braking phase, m/s. Distributions are median / p95 / worst \
         over the scored runs (max |error| while valid over the runs that were ever valid); \
         ratio = primary RMSE / best comparison RMSE (linear, nonlinear, ekf); 3σ coverage is \
         – where no valid row carries a σ.\n\n",
    );
    out.push_str(
        "| group | runs (scored) | RMSE | max \\|error\\| while valid | ratio | valid share median / worst | 3σ coverage pooled / worst | median σ / RMSE |\n",
    );
    out.push_str("|---|---|---|---|---|---|---|---|\n");
    for (name, group) in &groups {
        let scored: Vec<(&Stop, &Outcome)> = group
            .iter()
            .filter_map(|r| r.outcome().map(|o| (&r.stop, o)))
            .collect();
        let collect = |f: &dyn Fn(&Outcome) -> Option<f64>| -> Vec<f64> {
            scored.iter().filter_map(|(_, o)| f(o)).collect()
        };
        let rmse = collect(&|o| o.primary.rmse);
        let max_err = collect(&|o| o.primary.max_abs_valid);
        let ratio = collect(&Outcome::ratio);
        let valid = collect(&|o| Some(o.primary.valid_share()));
        let coverage = collect(&|o| o.primary.coverage_3sigma());
        let (covered, with_valid) = scored
            .iter()
            .filter(|(_, o)| o.primary.coverage_3sigma().is_some())
            .fold((0usize, 0usize), |(c, v), (_, o)| {
                (c + o.primary.covered_rows, v + o.primary.valid_rows)
            });
        let pooled = (with_valid > 0).then(|| covered as f64 / with_valid as f64);
        let sigma_ratio = collect(&Outcome::sigma_over_rmse);
        let _ = writeln!(
            out,
            "| {name} | {} ({}) | {} | {} | {} | {} / {} | {} / {} | {} |",
            group.len(),
            scored.len(),
            distribution(&rmse, 3),
            distribution(&max_err, 3),
            distribution(&ratio, 2),
            percent(crate::stats::median(&valid)),
            percent(crate::stats::min(&valid)),
            percent(pooled),
            percent(crate::stats::min(&coverage)),
            cell(crate::stats::median(&sigma_ratio), 2),
        );
    }

    out.push_str(
        "\nRuns meeting each bound of issue 12 (unscored runs meet none). RMSE bound: braked at \
         start ≤ 0.10 (high μ) / 0.20 (low μ); cruise first ≤ 0.05 / 0.15, and ≤ 0.5 × best \
         comparison.\n\n",
    );
    out.push_str(
        "| group | runs | max \\|error\\| valid ≤ 0.5 | valid ≥ 90 % | ≤ best comparison | 3σ coverage ≥ 99 % | RMSE bound | ≤ 0.5 × best (cruise) | all |\n",
    );
    out.push_str("|---|---|---|---|---|---|---|---|---|\n");
    for (name, group) in &groups {
        let bounds: Vec<Option<Bounds>> = group.iter().map(|r| r.bounds()).collect();
        let count = |f: &dyn Fn(&Bounds) -> bool| bounds.iter().flatten().filter(|b| f(b)).count();
        let cruise = group
            .iter()
            .filter(|r| r.stop.family() == Family::CruiseFirst)
            .count();
        let _ = writeln!(
            out,
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} |",
            group.len(),
            count(&|b| b.max_error_valid),
            count(&|b| b.valid_share),
            count(&|b| b.beats_best),
            count(&|b| b.coverage),
            count(&|b| b.rmse),
            if cruise == 0 {
                "–".to_owned()
            } else {
                format!("{} of {cruise}", count(&|b| b.half_best == Some(true)))
            },
            count(&Bounds::all),
        );
    }

    let unscored: Vec<&RunRecord> = records.iter().filter(|r| r.outcome().is_none()).collect();
    if !unscored.is_empty() {
        let design = unscored
            .iter()
            .filter(|r| matches!(r.result, RunResult::DesignFailed(_)))
            .count();
        let _ = writeln!(
            out,
            "\nNot scored: {} run(s), {design} of them because `estimatord design` failed for the vehicle.\n",
            unscored.len()
        );
        for r in unscored {
            let (what, why) = match &r.result {
                RunResult::DesignFailed(e) => ("design failed", e.as_str()),
                RunResult::Failed(e) => ("failed", e.as_str()),
                RunResult::Scored(_) => continue,
            };
            let why = why.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
            let _ = writeln!(
                out,
                "- {} ({}): {what}: {why}",
                r.stop.name(),
                r.stop.describe()
            );
        }
    }

    let worst = worst(records, n_worst);
    if !worst.is_empty() {
        let _ = writeln!(
            out,
            "\nWorst {} stops (by max |error| while valid, then by RMSE ratio):\n",
            worst.len()
        );
        out.push_str(
            "| stop | max \\|error\\| valid | RMSE | ratio | valid | 3σ coverage | failed bounds | parameters |\n",
        );
        out.push_str("|---|---|---|---|---|---|---|---|\n");
        for r in worst {
            let Some(o) = r.outcome() else { continue };
            let failed = r
                .bounds()
                .map(|b| b.failures().join(", "))
                .unwrap_or_default();
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                r.stop.name(),
                cell(o.primary.max_abs_valid, 3),
                cell(o.primary.rmse, 3),
                cell(o.ratio(), 2),
                percent(Some(o.primary.valid_share())),
                percent(o.primary.coverage_3sigma()),
                if failed.is_empty() {
                    "none".to_owned()
                } else {
                    failed.replace('|', "\\|")
                },
                r.stop.describe(),
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stops(realism: bool) -> Vec<Stop> {
        (0..400).map(|i| generate(7, i, realism)).collect()
    }

    #[test]
    fn same_seed_and_index_give_the_same_stop_alone() {
        let all = stops(false);
        assert_eq!(generate(7, 123, false), all[123]);
        assert_eq!(
            generate(7, 123, false).scenario_toml(),
            all[123].scenario_toml()
        );
        assert_ne!(generate(8, 123, false), all[123]);
        assert_ne!(all[1], all[2]);
    }

    #[test]
    fn vehicle_speed_and_sensor_ranges() {
        for s in stops(false) {
            assert!((180.0..=600.0).contains(&s.mass_kg), "{s:?}");
            assert!((0.8..=14.0).contains(&s.wheel_inertia_kgm2), "{s:?}");
            assert!((0.27..=0.38).contains(&s.wheel_radius_m), "{s:?}");
            assert!((12.0..=42.0).contains(&s.initial_speed_mps), "{s:?}");
            assert!((0.07..=0.25).contains(&s.target_slip), "{s:?}");
            assert!(s.brake_start_s == 0.0 || (2.0..=6.0).contains(&s.brake_start_s));
            assert!((1..=4).contains(&s.wheels.len()));
            assert!(s.design_speed_max_mps >= s.initial_speed_mps + 2.0);
            let c = &s.sensors;
            assert!((0.05..=0.2).contains(&c.wheel_speed_noise_radps));
            assert!((0.25..=1.0).contains(&c.pressure_noise_bar));
            assert!((0.05..=0.2).contains(&c.accel_noise_mps2));
            assert!(c.accel_bias_mps2.abs() <= 0.1);
            assert!(c.pressure_bias_bar.abs() <= 0.5);
            assert!(c.wheel_speed_bias_radps.abs() <= 0.03);
            let mu_max = s
                .wheels
                .iter()
                .map(|w| w.road.peak().mu)
                .fold(0.0, f64::max);
            let authority = s.wheel_radius_m * s.mass_kg * 9.81 * mu_max;
            let k = s.max_torque_nm / authority;
            assert!((1.49..=3.01).contains(&k), "ABS torque {k} × authority");
            for w in &s.wheels {
                assert!(w.brake_gain_nm_per_bar >= 12.0);
                assert!(s.max_torque_nm / w.brake_gain_nm_per_bar <= 600.5);
                assert!(w.rolling_radius_m.is_none() && !w.driven);
            }
            assert!(s.realism.is_none());
        }
    }

    #[test]
    fn wheels_are_distinct_ordered_corners_and_split_mu_has_both_sides() {
        for s in stops(false) {
            let names: Vec<&str> = s.wheels.iter().map(|w| w.name).collect();
            let mut sorted = names.clone();
            sorted.sort_by_key(|n| CORNERS.iter().position(|c| c == n));
            sorted.dedup();
            assert_eq!(names, sorted);
            let left: Vec<Road> = s
                .wheels
                .iter()
                .filter(|w| w.name.ends_with('L'))
                .map(|w| w.road)
                .collect();
            let right: Vec<Road> = s
                .wheels
                .iter()
                .filter(|w| w.name.ends_with('R'))
                .map(|w| w.road)
                .collect();
            assert!(left.windows(2).all(|w| w[0] == w[1]));
            assert!(right.windows(2).all(|w| w[0] == w[1]));
            if s.split_mu {
                assert!(!left.is_empty() && !right.is_empty());
                assert_ne!(left[0], right[0]);
            } else {
                assert!(s.wheels.iter().all(|w| w.road == s.wheels[0].road));
            }
        }
    }

    #[test]
    fn the_mix_covers_every_case() {
        let all = stops(false);
        let share = |f: &dyn Fn(&Stop) -> bool| {
            all.iter().filter(|s| f(s)).count() as f64 / all.len() as f64
        };
        assert!((0.4..0.6).contains(&share(&|s| s.family() == Family::CruiseFirst)));
        assert!((0.03..0.2).contains(&share(&|s| !s.sensors.send_accel)));
        assert!(share(&|s| s.split_mu) > 0.05);
        assert!(share(&|s| s.high_mu()) > 0.2 && share(&|s| !s.high_mu()) > 0.2);
        for n in 1..=4 {
            assert!(share(&|s| s.wheels.len() == n) > 0.1, "{n} wheels");
        }
        for surface in Surface::ALL {
            assert!(
                all.iter()
                    .any(|s| s.wheels.iter().any(|w| w.road == Road::Preset(surface)))
            );
        }
        assert!(
            share(&|s| s
                .wheels
                .iter()
                .any(|w| matches!(w.road, Road::Curve(Tyre::Burckhardt(_)))))
                > 0.1
        );
        assert!(
            share(&|s| s
                .wheels
                .iter()
                .any(|w| matches!(w.road, Road::Curve(Tyre::Pacejka(_)))))
                > 0.1
        );
    }

    #[test]
    fn random_curves_peak_sensibly_and_low_mu_targets_sit_near_the_peak() {
        for s in stops(false) {
            for w in &s.wheels {
                let p = w.road.peak();
                if let Road::Curve(_) = w.road {
                    assert!((0.1..=1.2).contains(&p.mu), "{:?}: {p:?}", w.road);
                    assert!((0.03..=0.4).contains(&p.slip), "{:?}: {p:?}", w.road);
                }
            }
            let lowest = s
                .wheels
                .iter()
                .map(|w| w.road.peak())
                .fold(None::<Peak>, |a, p| match a {
                    Some(a) if a.mu <= p.mu => Some(a),
                    _ => Some(p),
                })
                .unwrap();
            if lowest.mu < 0.3 {
                let lo = lowest.slip95.clamp(0.07, 0.21);
                assert!(
                    s.target_slip >= lo - 1e-9 && s.target_slip <= lo + 0.04 + 1e-9,
                    "{s:?}"
                );
            }
        }
        // The presets the issue names: snow peaks near 0.06, ice is flat from about 0.01.
        let snow = Road::Preset(Surface::Snow).peak();
        assert!(
            (0.04..0.08).contains(&snow.slip) && (snow.mu - 0.19).abs() < 0.01,
            "{snow:?}"
        );
        assert!(Road::Preset(Surface::Ice).peak().slip95 < 0.02);
    }

    #[test]
    fn every_plain_scenario_is_accepted_by_the_simulator() {
        for s in stops(false) {
            let text = s.scenario_toml();
            let parsed = sim_bus::Scenario::from_toml_str(&text, "generated.toml")
                .unwrap_or_else(|e| panic!("{e}\n{text}"));
            assert_eq!(parsed.name, s.name());
            assert_eq!(parsed.wheels.len(), s.wheels.len());
            assert_eq!(parsed.controller.brake_start_s, s.brake_start_s);
            assert_eq!(parsed.sensors.send_accel, s.sensors.send_accel);
            for (p, w) in parsed.wheels.iter().zip(&s.wheels) {
                assert_eq!(p.road.tyre, w.road.tyre());
                assert_eq!(p.brake_gain_nm_per_bar, w.brake_gain_nm_per_bar);
            }
        }
    }

    #[test]
    fn realism_keys_are_written_with_their_pinned_names_and_ranges() {
        let all = stops(true);
        for s in &all {
            let text = s.scenario_toml();
            let doc: toml::Table = text.parse().unwrap_or_else(|e| panic!("{e}\n{text}"));
            let r = s.realism.as_ref().expect("realism drawn");
            let vehicle = doc["vehicle"].as_table().unwrap();
            let track = vehicle["track_width_m"].as_float().unwrap();
            assert!((1.4..=1.7).contains(&track));
            let motion = doc["motion"].as_table().unwrap();
            assert!(motion["yaw_rate_radps"].as_float().unwrap().abs() <= 0.2);
            let grade = motion["grade_percent"].as_float().unwrap();
            assert!(grade.abs() <= 6.0 && grade.abs() <= 50.0 * s.peak_mu() + 1e-9);
            assert!((0.0..=0.15).contains(&motion["pitch_deg_per_mps2"].as_float().unwrap()));
            let scale = doc["sensors"]["accel_scale"].as_float().unwrap();
            assert!((0.988..=1.012).contains(&scale), "{scale}");
            for (w, table) in s.wheels.iter().zip(doc["wheel"].as_array().unwrap()) {
                let rr = table["rolling_radius_m"].as_float().unwrap();
                assert!((rr / s.wheel_radius_m - 1.0).abs() <= 0.015 + 1e-4);
                assert_eq!(
                    table
                        .get("driven")
                        .and_then(|d| d.as_bool())
                        .unwrap_or(false),
                    w.driven
                );
            }
            let fault = &doc["fault"].as_array().unwrap()[0];
            assert_eq!(fault["kind"].as_str(), Some("random-gaps"));
            assert!((0.5..=4.0).contains(&fault["rate_hz"].as_float().unwrap()));
            assert!((0.1..=0.7).contains(&fault["max_duration_s"].as_float().unwrap()));
            match (&r.drive, doc.get("drive")) {
                (Some(d), Some(table)) => {
                    assert_eq!(s.family(), Family::CruiseFirst);
                    assert!(d.from_s >= 0.0 && d.until_s >= d.from_s + 0.5 - 1e-9);
                    assert!(d.until_s <= s.brake_start_s - 0.5 + 1e-9);
                    assert!(d.torque_nm > 0.0);
                    assert_eq!(table["until_s"].as_float(), Some(d.until_s));
                    assert!(s.wheels.iter().any(|w| w.driven));
                }
                (None, None) => assert!(s.wheels.iter().all(|w| !w.driven)),
                other => panic!("drive mismatch {other:?}"),
            }
        }
        assert!(
            all.iter()
                .any(|s| s.realism.is_some_and(|r| r.drive.is_some()))
        );
        // The scale error takes either sign: an accelerometer that under-reads is drawn too.
        let scales: Vec<f64> = all
            .iter()
            .filter_map(|s| s.realism)
            .map(|r| r.accel_scale)
            .collect();
        assert!(scales.iter().any(|&k| k < 0.998) && scales.iter().any(|&k| k > 1.002));
        // Realism draws after the plain keys: the quarter vehicle is the same stop.
        let plain = generate(7, 5, false);
        let real = generate(7, 5, true);
        assert_eq!(
            (plain.mass_kg, plain.initial_speed_mps),
            (real.mass_kg, real.initial_speed_mps)
        );
    }

    #[test]
    fn config_has_the_nominal_vehicle_wheels_gains_and_accel_when_sent() {
        for s in stops(true).iter().take(100) {
            let doc: toml::Table = s.config_toml("g.toml").parse().unwrap();
            assert_eq!(doc["gains"].as_str(), Some("g.toml"));
            assert_eq!(
                doc["vehicle"]["wheel_radius_m"].as_float(),
                Some(s.wheel_radius_m)
            );
            assert_eq!(doc["vehicle"]["mass_kg"].as_float(), Some(s.mass_kg));
            assert_eq!(doc["outputs"]["comparison"].as_bool(), Some(true));
            assert_eq!(doc.contains_key("accel"), s.sensors.send_accel);
            let wheels = doc["wheel"].as_array().unwrap();
            assert_eq!(wheels.len(), s.wheels.len());
            for (t, w) in wheels.iter().zip(&s.wheels) {
                assert_eq!(t["name"].as_str(), Some(w.name));
                assert_eq!(
                    t["brake_gain_nm_per_bar"].as_float(),
                    Some(w.brake_gain_nm_per_bar)
                );
            }
            let top = doc["design"]["envelope"]["speed_max_mps"]
                .as_float()
                .unwrap();
            assert!(top >= s.initial_speed_mps);
        }
    }

    fn outcome(rmse: f64, max_valid: f64, valid: usize, covered: usize, best: f64) -> Outcome {
        Outcome {
            primary: PrimaryStats {
                rows: 100,
                rows_with_output: 100,
                rows_with_value: 100,
                rmse: Some(rmse),
                valid_rows: valid,
                max_abs_valid: Some(max_valid),
                sigma_rows: valid,
                covered_rows: covered,
                median_stddev: Some(0.02),
            },
            comparison_rmse: [Some(best * 2.0), Some(best), None],
        }
    }

    fn stop_of(family: Family, high: bool) -> Stop {
        (0..)
            .map(|i| generate(3, i, false))
            .find(|s| s.family() == family && s.high_mu() == high)
            .unwrap()
    }

    #[test]
    fn bounds_follow_family_and_friction() {
        let cruise_high = stop_of(Family::CruiseFirst, true);
        let start_low = stop_of(Family::BrakedAtStart, false);
        let good = outcome(0.04, 0.3, 95, 95, 0.1);
        assert!(Bounds::check(&cruise_high, &good).all());
        // 0.06 passes braked-at-start low μ (0.20) but not cruise high μ (0.05).
        let b = Bounds::check(&cruise_high, &outcome(0.06, 0.3, 95, 95, 0.2));
        assert_eq!(b.failures(), vec!["RMSE bound"]);
        assert!(Bounds::check(&start_low, &outcome(0.06, 0.3, 95, 95, 0.1)).all());
        // Cruise first must halve the best comparison; braked at start need only match it.
        let b = Bounds::check(&cruise_high, &outcome(0.04, 0.3, 95, 95, 0.06));
        assert_eq!(b.failures(), vec!["RMSE ≤ 0.5 × best comparison"]);
        assert_eq!(
            Bounds::check(&start_low, &outcome(0.04, 0.3, 95, 95, 0.06)).half_best,
            None
        );
        let b = Bounds::check(&start_low, &outcome(0.15, 0.6, 89, 88, 0.1));
        assert_eq!(
            b.failures(),
            vec![
                "max |error| while valid ≤ 0.5 m/s",
                "valid ≥ 90 %",
                "RMSE ≤ best comparison",
                "3σ coverage ≥ 99 %"
            ]
        );
        // No σ at all: coverage cannot be shown, so it is not met.
        let mut no_sigma = good;
        no_sigma.primary.sigma_rows = 0;
        assert!(!Bounds::check(&cruise_high, &no_sigma).coverage);
    }

    #[test]
    fn worst_orders_by_max_error_then_ratio_and_summary_counts() {
        let s = stop_of(Family::CruiseFirst, true);
        let rec = |o: Outcome| RunRecord {
            stop: s.clone(),
            result: RunResult::Scored(o),
        };
        let records = vec![
            rec(outcome(0.04, 0.3, 95, 95, 0.1)),
            rec(outcome(0.09, 0.3, 95, 95, 0.1)),
            rec(outcome(0.02, 0.7, 95, 95, 0.1)),
            RunRecord {
                stop: s.clone(),
                result: RunResult::DesignFailed("infeasible".into()),
            },
        ];
        let w = worst(&records, 5);
        assert_eq!(w.len(), 3);
        assert_eq!(w[0].outcome().unwrap().primary.max_abs_valid, Some(0.7));
        assert_eq!(w[1].outcome().unwrap().primary.rmse, Some(0.09));
        let text = summary(&records, 5);
        assert!(text.contains("| cruise first, high μ | 4 (3) |"), "{text}");
        assert!(
            text.contains("| all | 4 | 2 | 3 | 3 | 3 | 2 | 2 of 4 | 1 |"),
            "{text}"
        );
        assert!(
            text.contains("1 of them because `estimatord design` failed"),
            "{text}"
        );
    }
}
