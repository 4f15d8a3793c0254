//! vehicle.dbc must load unchanged in cantools, and cantools must read the same layout we do.
//! Needs python3 with cantools (`pip install cantools`); fails loudly without it.

mod common;

use std::path::PathBuf;
use std::process::{Command, Output};

fn dbc_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("vehicle.dbc")
}

fn python(args: &[&str]) -> Output {
    let out = Command::new("python3")
        .args(args)
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot run python3 ({e}); install python3 and `pip install cantools`")
        });
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("No module named cantools"),
        "cantools is missing: run `pip install cantools`\n{stderr}"
    );
    out
}

#[test]
fn cantools_dump_loads_vehicle_dbc() {
    let path = dbc_path();
    let out = python(&["-m", "cantools", "dump", path.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "`python3 -m cantools dump {}` failed (is cantools installed? `pip install cantools`):\n{}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("WheelSpeedsFront"), "{stdout}");
    assert!(stdout.contains("Cycle time:     10 ms"), "{stdout}");
}

#[test]
fn cantools_sees_the_same_layout_as_the_codec() {
    const SCRIPT: &str = r#"
import sys, cantools
db = cantools.database.load_file(sys.argv[1], strict=True)
for m in db.messages:
    for s in m.signals:
        sna = [v for v, d in (s.choices or {}).items() if str(d) == "SNA"]
        print(m.frame_id, m.length, m.cycle_time, s.name, s.start, s.length,
              s.byte_order, int(s.is_signed), repr(float(s.scale)), repr(float(s.offset)),
              repr(float(s.minimum)), repr(float(s.maximum)), sna[0] if sna else "-")
"#;
    let path = dbc_path();
    let out = python(&["-c", SCRIPT, path.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "cantools could not load vehicle.dbc:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(str::to_owned)
        .collect();

    let db = common::builtin();
    let mut ours = Vec::new();
    for m in db.messages() {
        for s in m.signals() {
            let order = match s.byte_order() {
                dbc::ByteOrder::Intel => "little_endian",
                dbc::ByteOrder::Motorola => "big_endian",
            };
            let sna = s
                .not_available_raw()
                .map_or("-".to_owned(), |r| s.raw_as_i64(r).to_string());
            ours.push(format!(
                "{} {} {} {} {} {} {} {} {:?} {:?} {:?} {:?} {}",
                m.id(),
                m.size(),
                m.cycle_time_ms().unwrap(),
                s.name(),
                s.start_bit(),
                s.bit_len(),
                order,
                u8::from(s.is_signed()),
                s.factor(),
                s.offset(),
                s.min(),
                s.max(),
                sna
            ));
        }
    }
    assert_eq!(ours, theirs);
}
