//! Test helpers: configs, a frame encoder on the built-in DBC, and output decoding.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use canbus::{Frame, Timestamp};
use dbc::Database;
use estimatord::{Config, Pipeline, Setup};

pub fn systemd_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../systemd")
}

pub fn fixtures_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

pub fn example_config_path() -> PathBuf {
    systemd_dir().join("estimatord.toml")
}

/// A config on the shipped gains with these wheels (K_b = 20), `top` keys before the tables
/// and `tables` after them.
pub fn config_text(wheels: &[&str], top: &str, tables: &str) -> String {
    let mut s = format!(
        "gains = \"gains.toml\"\n{top}\n[vehicle]\nmass_kg = 275.0\nwheel_inertia_kgm2 = 12.891\nwheel_radius_m = 0.25\n[accel]\n"
    );
    for w in wheels {
        s.push_str(&format!(
            "[[wheel]]\nname = \"{w}\"\nbrake_gain_nm_per_bar = 20.0\n"
        ));
    }
    s.push_str(tables);
    s
}

pub fn setup_from(text: &str) -> Setup {
    let config = Config::from_toml_str(text, &systemd_dir().join("test.toml")).unwrap();
    Setup::from_config(config).unwrap()
}

pub fn four_wheels() -> Setup {
    setup_from(&config_text(&["FL", "FR", "RL", "RR"], "", ""))
}

pub fn db() -> Database {
    Database::builtin().unwrap()
}

/// Encodes input frames like an ECU would: unnamed signals SNA, counters running.
pub struct Ecu {
    pub db: Database,
    counters: HashMap<u32, u8>,
}

impl Ecu {
    pub fn new() -> Self {
        Self {
            db: db(),
            counters: HashMap::new(),
        }
    }

    /// The payload of `message` with these values and the given counter (checksum set).
    pub fn payload(&self, message: &str, values: &[(&str, f64)], counter: u8) -> Vec<u8> {
        let m = self.db.message_by_name(message).unwrap();
        let mut data = vec![0u8; m.size()];
        for s in m.signals() {
            if s.not_available_raw().is_some() {
                s.encode_not_available(&mut data).unwrap();
            }
        }
        for (name, v) in values {
            m.signal(name)
                .unwrap_or_else(|| panic!("no {name}"))
                .encode(*v, &mut data)
                .unwrap();
        }
        m.protect(&mut data, counter).unwrap();
        data
    }

    /// The next frame of `message` (its counter advances).
    pub fn frame(&mut self, message: &str, values: &[(&str, f64)]) -> Frame {
        let id = self.db.message_by_name(message).unwrap().id();
        let c = self.counters.entry(id).or_insert(0);
        let counter = *c;
        *c = (*c + 1) % 16;
        let data = self.payload(message, values, counter);
        Frame::standard(id as u16, &data).unwrap()
    }

    /// Sets the next counter of a message.
    pub fn set_counter(&mut self, message: &str, counter: u8) {
        let id = self.db.message_by_name(message).unwrap().id();
        self.counters.insert(id, counter);
    }

    /// One 10 ms cycle for four wheels: pressures and acceleration, then speeds.
    pub fn cycle(
        &mut self,
        omega_radps: [f64; 4],
        pressure_bar: [f64; 4],
        accel_mps2: f64,
    ) -> Vec<Frame> {
        let [fl, fr, rl, rr] = omega_radps;
        let [pfl, pfr, prl, prr] = pressure_bar;
        vec![
            self.frame(
                "BrakePressuresFront",
                &[("BrakePressure_FL", pfl), ("BrakePressure_FR", pfr)],
            ),
            self.frame(
                "BrakePressuresRear",
                &[("BrakePressure_RL", prl), ("BrakePressure_RR", prr)],
            ),
            self.frame("VehicleAccel", &[("LongAccel", accel_mps2)]),
            self.frame(
                "WheelSpeedsFront",
                &[("WheelSpeed_FL", fl), ("WheelSpeed_FR", fr)],
            ),
            self.frame(
                "WheelSpeedsRear",
                &[("WheelSpeed_RL", rl), ("WheelSpeed_RR", rr)],
            ),
        ]
    }
}

/// Feeds one frame at `t_us`, returning the outputs.
pub fn feed(p: &mut Pipeline, t_us: u64, f: &Frame) -> Vec<Frame> {
    let mut out = Vec::new();
    p.on_frame(Timestamp::from_micros(t_us), f, &mut |f| out.push(f));
    out
}

/// Feeds frames at `t_us`, returning all outputs.
pub fn feed_all(p: &mut Pipeline, t_us: u64, frames: &[Frame]) -> Vec<Frame> {
    frames.iter().flat_map(|f| feed(p, t_us, f)).collect()
}

/// Decoded signals of an output frame: `None` for SNA. Checks its checksum on the way.
pub fn decode(db: &Database, f: &Frame) -> BTreeMap<String, Option<f64>> {
    let m = db
        .message(f.id())
        .unwrap_or_else(|| panic!("unknown output id {:#x}", f.id()));
    assert_eq!(f.len(), m.size(), "{} DLC", m.name());
    m.check(f.data())
        .unwrap_or_else(|e| panic!("{}: {e}", m.name()));
    m.signals()
        .iter()
        .map(|s| {
            let v = match s.decode(f.data()) {
                Ok(v) => Some(v),
                Err(dbc::DecodeError::NotAvailable) => None,
                Err(e) => panic!("{} {}: {e}", m.name(), s.name()),
            };
            (s.name().to_owned(), v)
        })
        .collect()
}

/// The value of `signal` in the last output frame carrying it.
pub fn last(db: &Database, frames: &[Frame], signal: &str) -> Option<f64> {
    let r = db.find_signal(signal).unwrap();
    let f = frames.iter().rev().find(|f| f.id() == r.message_id)?;
    *decode(db, f).get(signal).unwrap()
}

pub fn ids(frames: &[Frame]) -> Vec<u32> {
    frames.iter().map(Frame::id).collect()
}

/// Runs `cycles` steady cycles from `t0_us`, 10 ms apart; returns the time after the last.
pub fn steady(
    p: &mut Pipeline,
    ecu: &mut Ecu,
    t0_us: u64,
    cycles: u64,
    omega: [f64; 4],
) -> (u64, Vec<Frame>) {
    let mut out = Vec::new();
    let mut t = t0_us;
    for _ in 0..cycles {
        let frames = ecu.cycle(omega, [0.0; 4], 0.0);
        out.extend(feed_all(p, t, &frames));
        t += 10_000;
    }
    (t, out)
}

/// The daemon binary with a clean environment (no journald or systemd notify socket, info logs,
/// one OpenBLAS thread).
pub fn estimatord() -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_estimatord"));
    c.env_remove("JOURNAL_STREAM")
        .env_remove("NOTIFY_SOCKET")
        .env("RUST_LOG", "info")
        .env("OPENBLAS_NUM_THREADS", "1");
    c
}

/// `estimatord replay` of `input` into `output` on the shipped config, with `extra` flags.
pub fn replay(input: &Path, output: &Path, extra: &[&str]) -> std::process::Output {
    replay_with(&example_config_path(), input, output, extra)
}

/// `estimatord replay` of `input` into `output` on `config`, with `extra` flags.
pub fn replay_with(
    config: &Path,
    input: &Path,
    output: &Path,
    extra: &[&str],
) -> std::process::Output {
    estimatord()
        .args(["replay", "--config"])
        .arg(config)
        .arg("--input")
        .arg(input)
        .arg("--output")
        .arg(output)
        .args(extra)
        .output()
        .unwrap()
}

/// A finished process's standard error, as text.
pub fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}
