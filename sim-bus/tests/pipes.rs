//! Issue 14 for `sim-bus`: a closed stdout is a clean exit, and an output that is the
//! scenario file is refused before anything is written.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn sim_bus() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sim-bus"))
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sim-bus-pipes-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn builtin_toml(name: &str) -> String {
    sim_bus::BUILTIN
        .iter()
        .find(|(n, _)| *n == name)
        .unwrap()
        .1
        .to_owned()
}

/// Runs `cmd` with stdout a pipe whose read end is closed as soon as it is spawned; `feed`
/// goes to its stdin only after that.
fn run_into_closed_pipe(cmd: &mut Command, feed: Vec<u8>) -> Output {
    let mut child = cmd
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || {
        // A child that stopped reading is the assertion's business.
        let _ = stdin.write_all(&feed);
    });
    let o = child.wait_with_output().unwrap();
    writer.join().unwrap();
    o
}

fn assert_clean_exit(o: &Output, case: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{case}: {err}");
    // Not even the one-line error: nobody asked for more output.
    assert!(err.is_empty(), "{case}: {err}");
}

#[test]
fn a_closed_stdout_ends_every_command_quietly() {
    // The scenario comes through stdin after stdout is closed: the first frame hits EPIPE.
    let o = run_into_closed_pipe(
        sim_bus().args(["run", "--scenario", "/dev/stdin", "--bus", "log:-"]),
        builtin_toml("dry-asphalt").into_bytes(),
    );
    assert_clean_exit(&o, "run --bus log:-");
    // These read nothing; their read end is gone long before they have parsed the scenarios.
    let o = run_into_closed_pipe(sim_bus().arg("list"), Vec::new());
    assert_clean_exit(&o, "list");
    let o = run_into_closed_pipe(sim_bus().args(["show", "four-wheel"]), Vec::new());
    assert_clean_exit(&o, "show");
}

fn assert_refused(o: &Output, file: &Path, bytes: &[u8], case: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{case}: {err}");
    assert!(
        err.starts_with("sim-bus: refusing to write") && err.contains("same file as the scenario"),
        "{case}: {err}"
    );
    assert_eq!(err.lines().count(), 1, "{case}: {err}");
    assert!(
        std::fs::read(file).unwrap() == bytes,
        "{case}: the scenario changed"
    );
}

#[test]
fn an_output_that_is_the_scenario_file_is_refused() {
    let dir = scratch("same-file");
    let scenario = dir.join("stop.toml");
    let text = builtin_toml("dry-asphalt");
    std::fs::write(&scenario, &text).unwrap();
    let symlink = dir.join("link.toml");
    std::os::unix::fs::symlink(&scenario, &symlink).unwrap();
    let hard = dir.join("hard.toml");
    std::fs::hard_link(&scenario, &hard).unwrap();
    let run = |extra: &[&str]| {
        sim_bus()
            .args(["run", "--scenario"])
            .arg(&scenario)
            .args(extra)
            .output()
            .unwrap()
    };
    let bus = |p: &Path| format!("log:{}", p.display());
    let out = dir.join("out.log");
    for (case, args) in [
        ("--bus the scenario", vec!["--bus".into(), bus(&scenario)]),
        ("--bus a symlink", vec!["--bus".into(), bus(&symlink)]),
        (
            "--truth a hard link",
            vec![
                "--bus".into(),
                bus(&out),
                "--truth".into(),
                hard.display().to_string(),
            ],
        ),
    ] {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        assert_refused(&run(&args), &scenario, text.as_bytes(), case);
    }
    assert!(!out.exists(), "the log was created before the refusal");
    // stdout appending to the scenario.
    let append = std::fs::OpenOptions::new()
        .append(true)
        .open(&scenario)
        .unwrap();
    let o = sim_bus()
        .args(["run", "--scenario"])
        .arg(&scenario)
        .args(["--bus", "log:-"])
        .stdout(append)
        .output()
        .unwrap();
    assert_refused(&o, &scenario, text.as_bytes(), "--bus log:- >> scenario");

    // Other outputs are fine.
    let truth = dir.join("truth.csv");
    let o = run(&["--bus", &bus(&out), "--truth", &truth.display().to_string()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::metadata(&out).unwrap().len() > 0);
    std::fs::remove_dir_all(&dir).unwrap();
}
