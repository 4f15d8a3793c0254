//! `e2e-check`: the end-to-end checks on candump -L logs recorded from a live bus, for the
//! `tests/vcan/*.sh` scripts. Every subcommand prints what it measured and exits non-zero
//! (with the reason) when the check fails.
//!
//! ```text
//! e2e-check live-vs-replay RECORDED REPLAYED   live outputs in RECORDED == replay of it
//! e2e-check outputs RECORDED                   an estimate for every input wheel frame,
//!                                              good checksums and continuous counters
//! e2e-check inputs RECORDED                    print only the input frames (for canplayer)
//! e2e-check same-inputs A B                    A and B carry the same input frames
//! e2e-check rejected RECORDED MIN              a status frame counts >= MIN rejected frames
//! e2e-check latency RECORDED                   every input wheel frame answered; prints the
//!                                              wheel-frame-to-estimate latency quantiles and
//!                                              the estimate rate (a measurement, no bound)
//! ```

use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use e2e_tests::logs::read_log;
use e2e_tests::{Codec, Record, checks};

/// The node that sends the daemon's outputs in vehicle.dbc.
const DAEMON_NODE: &str = "ESTIMATORD";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("e2e-check: FAILED: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn is_output(codec: &Codec, r: &Record) -> bool {
    codec
        .message(&r.frame)
        .is_some_and(|m| m.transmitter() == Some(DAEMON_NODE))
}

fn split(codec: &Codec, log: &[Record]) -> (Vec<Record>, Vec<Record>) {
    log.iter().partition(|r| !is_output(codec, r))
}

fn run(args: &[String]) -> Result<()> {
    let codec = Codec::builtin()?;
    let arg = |i: usize| -> Result<&str> {
        args.get(i)
            .map(String::as_str)
            .with_context(|| format!("missing argument {i}; see the usage in the source"))
    };
    match arg(0)? {
        "live-vs-replay" => {
            let recorded = read_log(Path::new(arg(1)?))?;
            let replayed = read_log(Path::new(arg(2)?))?;
            let a = checks::live_vs_replay(&codec, &recorded, &replayed)?;
            let (_, live_out) = split(&codec, &recorded);
            let n = checks::counters(&codec, &live_out)?;
            println!(
                "e2e-check: live and replay agree on {} input wheel frames (max |diff| {:.4} m/s, {} extra live timer sets); {n} live output frames have good checksums and continuous counters",
                a.compared, a.max_diff_mps, a.live_extra
            );
        }
        "outputs" => {
            let recorded = read_log(Path::new(arg(1)?))?;
            let (inputs, outputs) = split(&codec, &recorded);
            let ws = checks::wheel_speed_messages(&codec);
            let speed_id = codec.message_id_of("VehicleSpeed")?;
            // One estimate per input wheel frame at least (the daemon answers in batches, so
            // its answers may trail the inputs on the bus; live-vs-replay checks which is which).
            let wheel_frames = inputs
                .iter()
                .filter(|r| ws.contains_key(&r.frame.id()))
                .count();
            let answered = outputs.iter().filter(|r| r.frame.id() == speed_id).count();
            if wheel_frames == 0 {
                bail!("no input wheel frame in the log");
            }
            if answered < wheel_frames {
                bail!(
                    "{wheel_frames} input wheel frames but only {answered} VehicleSpeedEstimate frames"
                );
            }
            let n = checks::counters(&codec, &outputs)?;
            println!(
                "e2e-check: {wheel_frames} input wheel frames ({} input frames in all) -> {answered} estimates; {n} output frames with good checksums and continuous counters",
                inputs.len()
            );
        }
        "inputs" => {
            let text = std::fs::read_to_string(arg(1)?).context("reading the log")?;
            let recorded = e2e_tests::parse_log(arg(1)?, &text)?;
            let lines: Vec<&str> = text.lines().collect();
            for r in recorded.iter().filter(|r| !is_output(&codec, r)) {
                let line = lines.get(r.line - 1).context("line index")?;
                println!("{line}");
            }
        }
        "same-inputs" => {
            let a = read_log(Path::new(arg(1)?))?;
            let b = read_log(Path::new(arg(2)?))?;
            let frames = |log: &[Record]| -> Vec<canbus::Frame> {
                split(&codec, log).0.into_iter().map(|r| r.frame).collect()
            };
            let (fa, fb) = (frames(&a), frames(&b));
            if let Some(i) = fa.iter().zip(&fb).position(|(x, y)| x != y) {
                bail!(
                    "input frame {i} differs: {:?} vs {:?}",
                    fa.get(i),
                    fb.get(i)
                );
            }
            if fa.len() != fb.len() {
                bail!("{} input frames vs {}", fa.len(), fb.len());
            }
            println!(
                "e2e-check: both logs carry the same {} input frames",
                fa.len()
            );
        }
        "rejected" => {
            let recorded = read_log(Path::new(arg(1)?))?;
            let min: u64 = arg(2)?.parse().context("MIN must be a number")?;
            let max = checks::max_rejected(&codec, &recorded)?;
            if max < min {
                bail!("the status frames count at most {max} rejected frames, expected >= {min}");
            }
            println!("e2e-check: the daemon's status counts {max} rejected frames (>= {min})");
        }
        "latency" => {
            let recorded = read_log(Path::new(arg(1)?))?;
            let l = checks::latency(&codec, &recorded)?;
            let q = |x: f64| l.quantile_us(x);
            println!(
                "e2e-check: latency over {} answered wheel frames: p50 {} µs, p90 {} µs, p99 {} µs, p99.9 {} µs, max {} µs; estimates per whole second {}..{} (input wheel frames {}..{}); {} timeout sets",
                l.answered,
                q(0.50),
                q(0.90),
                q(0.99),
                q(0.999),
                q(1.0),
                l.rate_min_per_s,
                l.rate_max_per_s,
                l.input_rate_min_per_s,
                l.input_rate_max_per_s,
                l.unsolicited
            );
        }
        other => bail!("unknown subcommand {other:?}"),
    }
    Ok(())
}
