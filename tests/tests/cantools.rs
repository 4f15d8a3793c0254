//! cantools, an independent DBC implementation, must read `dbc/vehicle.dbc` and decode the
//! daemon's output log to exactly the values the project's own codec (the `dbc` crate, which
//! the daemon encodes with) gives. Needs python3 with cantools (`cargo xtask deps` installs
//! it); without it the tests fail, they never skip.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use e2e_tests::bins::workspace_root;
use e2e_tests::pipe;
use e2e_tests::{Codec, parse_log};

fn dbc_path() -> PathBuf {
    workspace_root().join("dbc").join("vehicle.dbc")
}

fn python(args: &[&std::ffi::OsStr]) -> Output {
    let out = Command::new("python3")
        .args(args)
        .current_dir(workspace_root())
        .output()
        .unwrap_or_else(|e| panic!("python3 is required for the cantools tests: {e}"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("No module named cantools")
            && !stderr.contains("No module named 'cantools'"),
        "cantools is required (pip install cantools, or `cargo xtask deps`): {stderr}"
    );
    out
}

#[test]
fn cantools_dump_accepts_the_dbc() {
    let dbc = dbc_path();
    let out = python(&[
        "-m".as_ref(),
        "cantools".as_ref(),
        "dump".as_ref(),
        dbc.as_os_str(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "cantools dump failed ({}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let codec = Codec::builtin().unwrap();
    for msg in codec.database().messages() {
        let listed = stdout
            .lines()
            .any(|l| l.trim().strip_prefix("Name:").map(str::trim) == Some(msg.name()));
        assert!(listed, "cantools dump does not list {}", msg.name());
        for s in msg.signals() {
            assert!(
                stdout.contains(s.name()),
                "cantools dump does not list {}",
                s.name()
            );
        }
    }
}

/// One frame as cantools decoded it.
#[derive(Debug)]
struct Decoded {
    line: usize,
    time_us: u64,
    id: u32,
    message: String,
    /// signal -> (physical, raw)
    signals: HashMap<String, (f64, i64)>,
}

fn parse_cantools(text: &str) -> Vec<Decoded> {
    text.lines()
        .map(|l| {
            let mut words = l.split(' ');
            let mut next = || words.next().unwrap_or_else(|| panic!("short line {l:?}"));
            let line = next().parse().unwrap();
            let time_us = next().parse().unwrap();
            let id = next().parse().unwrap();
            let message = next().to_owned();
            let signals = words
                .map(|w| {
                    let (name, value) = w.split_once('=').unwrap();
                    let (physical, raw) = value.split_once(':').unwrap();
                    (
                        name.to_owned(),
                        (physical.parse().unwrap(), raw.parse().unwrap()),
                    )
                })
                .collect();
            Decoded {
                line,
                time_us,
                id,
                message,
                signals,
            }
        })
        .collect()
}

fn cantools_matches_dbc_crate(log: &Path) -> usize {
    let script = workspace_root().join("tests").join("cantools_decode.py");
    let dbc = dbc_path();
    let out = python(&[script.as_os_str(), dbc.as_os_str(), log.as_os_str()]);
    assert!(
        out.status.success(),
        "cantools_decode.py failed ({}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let decoded = parse_cantools(&String::from_utf8_lossy(&out.stdout));
    let text = std::fs::read_to_string(log).unwrap();
    let records = parse_log("output log", &text).unwrap();
    assert_eq!(
        decoded.len(),
        records.len(),
        "cantools saw a different number of frames"
    );
    let codec = Codec::builtin().unwrap();
    let mut values = 0;
    for (rec, py) in records.iter().zip(&decoded) {
        assert_eq!(
            (rec.line, rec.time_us, rec.frame.id()),
            (py.line, py.time_us, py.id),
            "line {}",
            rec.line
        );
        let msg = codec.message(&rec.frame).unwrap();
        assert_eq!(msg.name(), py.message, "line {}", rec.line);
        assert_eq!(
            msg.signals().len(),
            py.signals.len(),
            "line {}: signal count",
            rec.line
        );
        for s in msg.signals() {
            let (physical, raw) = py.signals[s.name()];
            let ours_raw = s.decode_raw(rec.frame.data()).unwrap();
            let ours = s.raw_to_physical(ours_raw);
            assert_eq!(
                s.raw_as_i64(ours_raw),
                raw,
                "line {}: {} raw",
                rec.line,
                s.name()
            );
            assert!(
                (ours - physical).abs() <= 1e-9 * physical.abs().max(1.0),
                "line {}: {}: dbc crate {ours}, cantools {physical}",
                rec.line,
                s.name()
            );
            // Where our codec calls the value valid, that is the value cantools gives too.
            if let Ok(v) = s.decode(rec.frame.data()) {
                assert!((v - physical).abs() <= 1e-9 * physical.abs().max(1.0));
            }
            values += 1;
        }
    }
    values
}

/// Four wheels on split-μ (every output message, comparison speeds on), and the bus-faults
/// run (rejections, an SNA spell, one axle only).
#[test]
fn cantools_decodes_the_daemons_output_as_its_own_codec_does() {
    for scenario in ["split-mu", "bus-faults"] {
        let run = pipe::sim_to_daemon(
            scenario,
            &pipe::eval_config(),
            &format!("cantools-{scenario}"),
        )
        .unwrap_or_else(|e| panic!("{scenario}: {e}"));
        let log = run.dir.join("output.log");
        let values = cantools_matches_dbc_crate(&log);
        assert!(values > 10_000, "{scenario}: only {values} values compared");
        eprintln!("{scenario}: cantools and the dbc crate agree on {values} signal values");
        // The input log too: cantools reads sim-bus's frames as the daemon does.
        let values = cantools_matches_dbc_crate(&run.input_log);
        eprintln!("{scenario}: ... and on {values} input signal values");
    }
}
