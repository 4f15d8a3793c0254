//! `estimatord replay` on files (the synchronous path) against a log from a pipe (the async
//! service loop), and batches: several logs at once give what each gives alone.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};

use crate::common::*;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("estimatord-batch-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn replay(args: &[&std::ffi::OsStr]) -> Output {
    estimatord()
        .args(["replay", "--config"])
        .arg(example_config_path())
        .args(args)
        .output()
        .unwrap()
}

/// The same log through a pipe on stdin, so the async loop reads it.
fn replay_piped(input: &Path, output: &Path, extra: &[&str]) -> Output {
    let mut child = estimatord()
        .args(["replay", "--config"])
        .arg(example_config_path())
        .args(["--input", "-", "--output"])
        .arg(output)
        .args(extra)
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let bytes = std::fs::read(input).unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || stdin.write_all(&bytes));
    let out = child.wait_with_output().unwrap();
    match writer.join().unwrap() {
        // A replay that stops at a bad line closes its stdin with the rest unread: whether
        // the writer was done by then is a race, and the test judges the replay's status.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe && !out.status.success() => {}
        r => r.unwrap_or_else(|e| panic!("writing the replay's stdin: {e}; {}", stderr(&out))),
    }
    out
}

/// The counters summary of a run's stderr, without the log timestamp.
fn summary(o: &Output) -> String {
    let err = stderr(o);
    let line = err
        .lines()
        .find(|l| l.contains("frames in="))
        .unwrap_or_else(|| panic!("no summary: {err}"));
    line[line.find("frames in=").unwrap()..].to_owned()
}

fn fixture_lines() -> Vec<String> {
    std::fs::read_to_string(fixtures_dir().join("four-wheel.log"))
        .unwrap()
        .lines()
        .map(str::to_owned)
        .collect()
}

/// The fixture with what a real log may hold: blank lines, CRLF, a malformed line, one too
/// long for any candump line, padded fields, an extended and an error frame.
fn messy_log() -> String {
    let mut lines = fixture_lines();
    lines.insert(3, String::new());
    lines[5].push('\r');
    lines.insert(9, "(1700000000.080000) vcan0 1A0#ZZ".into());
    lines.insert(12, "x".repeat(600));
    let padded = lines[20].replacen(") ", ")   ", 1);
    lines[20] = padded;
    lines.insert(30, "(1700000000.150000) vcan0 12345678#0102".into());
    lines.insert(
        31,
        "(1700000000.150000) vcan0 20000004#000C000000000000".into(),
    );
    lines.iter().map(|l| format!("{l}\n")).collect()
}

#[test]
fn a_file_replay_writes_and_counts_what_the_streaming_replay_does() {
    let dir = scratch("sync-async");
    let golden = std::fs::read(fixtures_dir().join("four-wheel.out.log")).unwrap();
    let input = fixtures_dir().join("four-wheel.log");
    let (file_out, pipe_out) = (dir.join("file.log"), dir.join("pipe.log"));
    let a = crate::common::replay(&input, &file_out, &[]);
    let b = replay_piped(&input, &pipe_out, &[]);
    assert!(a.status.success(), "{}", stderr(&a));
    assert!(b.status.success(), "{}", stderr(&b));
    assert!(
        std::fs::read(&file_out).unwrap() == golden,
        "file replay differs"
    );
    assert!(
        std::fs::read(&pipe_out).unwrap() == golden,
        "piped replay differs"
    );
    assert_eq!(summary(&a), summary(&b));

    // A log with everything a parser has to get right, skipped where malformed.
    std::fs::write(dir.join("messy.log"), messy_log()).unwrap();
    let a = crate::common::replay(&dir.join("messy.log"), &file_out, &["--skip-malformed"]);
    let b = replay_piped(&dir.join("messy.log"), &pipe_out, &["--skip-malformed"]);
    assert!(a.status.success(), "{}", stderr(&a));
    assert!(b.status.success(), "{}", stderr(&b));
    assert_eq!(
        std::fs::read(&file_out).unwrap(),
        std::fs::read(&pipe_out).unwrap()
    );
    assert_eq!(summary(&a), summary(&b));
    assert!(
        summary(&a).contains(" malformed_lines=2 "),
        "{}",
        summary(&a)
    );
    assert!(summary(&a).contains(" error_frames=1 "), "{}", summary(&a));
    for o in [&a, &b] {
        // The same line numbers, whichever loop read them.
        assert!(
            stderr(o).contains("skipping malformed input line 10"),
            "{}",
            stderr(o)
        );
    }
    // Without --skip-malformed both stop at the same line.
    let a = crate::common::replay(&dir.join("messy.log"), &file_out, &[]);
    let b = replay_piped(&dir.join("messy.log"), &pipe_out, &[]);
    assert_eq!(a.status.code(), Some(1));
    assert_eq!(b.status.code(), Some(1));
    for o in [&a, &b] {
        assert!(
            stderr(o).contains("input line 10: data is not hexadecimal"),
            "{}",
            stderr(o)
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_batch_gives_each_log_what_it_gives_alone() {
    let dir = scratch("batch");
    let lines = fixture_lines();
    // Three different logs in three folders: the fixture, its first half, and the fixture
    // with a stretch of frames left out (wheel timeouts and resumes).
    for sub in ["a", "b", "c"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
    }
    let inputs = [
        dir.join("a/full.log"),
        dir.join("b/half.log"),
        dir.join("c/gap.log"),
    ];
    std::fs::copy(fixtures_dir().join("four-wheel.log"), &inputs[0]).unwrap();
    let half: String = lines[..lines.len() / 2]
        .iter()
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&inputs[1], half).unwrap();
    let gap: String = lines
        .iter()
        .enumerate()
        .filter(|(i, _)| !(400..460).contains(i))
        .map(|(_, l)| format!("{l}\n"))
        .collect();
    std::fs::write(&inputs[2], gap).unwrap();

    let mut alone = Vec::new();
    for (i, input) in inputs.iter().enumerate() {
        let out = dir.join(format!("alone-{i}.log"));
        let o = crate::common::replay(input, &out, &[]);
        assert!(o.status.success(), "{}", stderr(&o));
        alone.push(std::fs::read(&out).unwrap());
    }
    assert!(alone[0] != alone[1] && alone[0] != alone[2]);

    let outdir = dir.join("out");
    let mut args: Vec<&std::ffi::OsStr> = Vec::new();
    for input in &inputs {
        args.extend(["--input".as_ref(), input.as_os_str()]);
    }
    args.extend(["--output-dir".as_ref(), outdir.as_os_str()]);
    let o = replay(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    for (input, want) in inputs.iter().zip(&alone) {
        let got = std::fs::read(outdir.join(input.file_name().unwrap())).unwrap();
        assert!(
            &got == want,
            "{} differs from its replay alone",
            input.display()
        );
    }
    // One summary per log, each naming its input.
    let err = stderr(&o);
    for input in &inputs {
        let name = input.display().to_string();
        assert_eq!(
            err.lines()
                .filter(|l| l.contains("frames in=") && l.contains(&name))
                .count(),
            1,
            "{err}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_batch_with_a_failing_log_still_writes_the_others() {
    let dir = scratch("batch-fail");
    let good = dir.join("good.log");
    std::fs::copy(fixtures_dir().join("four-wheel.log"), &good).unwrap();
    let bad = dir.join("bad.log");
    std::fs::write(&bad, "(1700000000.010000) vcan0 1A0#ZZ\n").unwrap();
    let missing = dir.join("missing.log");
    let outdir = dir.join("out");
    let o = replay(&[
        "--input".as_ref(),
        bad.as_os_str(),
        "--input".as_ref(),
        good.as_os_str(),
        "--input".as_ref(),
        missing.as_os_str(),
        "--output-dir".as_ref(),
        outdir.as_os_str(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("2 of 3 replays failed"), "{err}");
    assert!(
        err.lines()
            .any(|l| l.contains("ERROR") && l.contains("bad.log") && l.contains("input line 1")),
        "{err}"
    );
    assert!(
        err.lines()
            .any(|l| l.contains("ERROR") && l.contains("missing.log") && l.contains("cannot open")),
        "{err}"
    );
    let golden = std::fs::read(fixtures_dir().join("four-wheel.out.log")).unwrap();
    assert!(std::fs::read(outdir.join("good.log")).unwrap() == golden);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn batch_arguments_that_cannot_work_are_refused_before_anything_is_written() {
    let dir = scratch("batch-usage");
    std::fs::create_dir_all(dir.join("a")).unwrap();
    std::fs::create_dir_all(dir.join("b")).unwrap();
    let (a, b) = (dir.join("a/drive.log"), dir.join("b/drive.log"));
    for p in [&a, &b] {
        std::fs::copy(fixtures_dir().join("four-wheel.log"), p).unwrap();
    }
    let original = std::fs::read(&a).unwrap();
    let out = dir.join("out");
    let arg = |s: &'static str| -> &std::ffi::OsStr { s.as_ref() };

    // Two inputs with one file name would write one output.
    let o = replay(&[
        arg("--input"),
        a.as_os_str(),
        arg("--input"),
        b.as_os_str(),
        arg("--output-dir"),
        out.as_os_str(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("would both write"), "{}", stderr(&o));
    assert!(!out.exists());

    // Several inputs need --output-dir.
    let o = replay(&[
        arg("--input"),
        a.as_os_str(),
        arg("--input"),
        b.as_os_str(),
        arg("--output"),
        dir.join("x.log").as_os_str(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--output-dir"), "{}", stderr(&o));

    // stdin has no file name to write under.
    let o = replay(&[
        arg("--input"),
        arg("-"),
        arg("--output-dir"),
        out.as_os_str(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));

    // The input's own folder as --output-dir: the output would be the input.
    let o = replay(&[
        arg("--input"),
        a.as_os_str(),
        arg("--output-dir"),
        dir.join("a").as_os_str(),
    ]);
    assert_eq!(o.status.code(), Some(78), "{}", stderr(&o));
    assert!(stderr(&o).contains("refusing to write"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(&a).unwrap(),
        original,
        "the input was touched"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
