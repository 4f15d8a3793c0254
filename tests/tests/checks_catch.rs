//! The checks themselves must fail on broken output: a lost output set, a skipped or
//! repeated alive counter, a live estimate that differs from the replay's. Each case starts
//! from a real run and breaks one thing.

use e2e_tests::bounds;
use e2e_tests::checks;
use e2e_tests::logs::{Record, read_log};
use e2e_tests::pipe;
use e2e_tests::{Codec, parse_log};

/// One real run into its own scratch folder (`tag`: the tests of this file run in parallel).
fn run(tag: &str) -> (Codec, Vec<Record>, Vec<Record>) {
    let run = pipe::sim_to_daemon("dry-asphalt", &pipe::eval_config(), tag)
        .unwrap_or_else(|e| panic!("{e}"));
    let input = read_log(&run.input_log).unwrap();
    let output = parse_log("output log", &run.output).unwrap();
    (Codec::builtin().unwrap(), input, output)
}

/// A live recording as the bus would carry it: each input, then the outputs stamped with
/// its time (outputs re-stamped 1 µs later, as a kernel would).
fn as_recorded(codec: &Codec, input: &[Record], output: &[Record]) -> Vec<Record> {
    let ws = checks::wheel_speed_messages(codec);
    let mut recorded = Vec::new();
    let mut outs = output.iter().peekable();
    for r in input {
        recorded.push(*r);
        if ws.contains_key(&r.frame.id()) {
            while let Some(o) = outs.next_if(|o| o.time_us == r.time_us) {
                recorded.push(Record {
                    time_us: o.time_us + 1,
                    ..*o
                });
            }
        }
    }
    recorded.extend(outs.copied());
    for (i, r) in recorded.iter_mut().enumerate() {
        r.line = i + 1;
    }
    recorded
}

#[test]
fn broken_outputs_are_caught() {
    let (codec, input, output) = run("checks-catch-1");
    checks::coverage(&codec, &input, &output, true).unwrap();
    checks::counters(&codec, &output).unwrap();
    let speed_id = codec.message_id_of("VehicleSpeed").unwrap();

    // One VehicleSpeedEstimate lost.
    let mut lost = output.clone();
    let i = lost
        .iter()
        .enumerate()
        .filter(|(_, r)| r.frame.id() == speed_id)
        .nth(100)
        .map(|(i, _)| i)
        .unwrap();
    lost.remove(i);
    let err = checks::coverage(&codec, &input, &lost, true).unwrap_err();
    assert!(err.to_string().contains("lost or duplicated"), "{err}");
    let err = checks::counters(&codec, &lost).unwrap_err();
    assert!(err.to_string().contains("alive counter"), "{err}");

    // One frame sent twice.
    let mut twice = output.clone();
    twice.insert(10, output[9]);
    let err = checks::counters(&codec, &twice).unwrap_err();
    assert!(err.to_string().contains("alive counter"), "{err}");

    // A corrupted payload.
    let mut corrupt = output.clone();
    let mut data = [0u8; 8];
    data.copy_from_slice(corrupt[0].frame.data());
    data[0] ^= 1;
    corrupt[0].frame = canbus::Frame::standard(corrupt[0].frame.id() as u16, &data).unwrap();
    assert!(checks::counters(&codec, &corrupt).is_err());
}

#[test]
fn live_and_replay_must_agree() {
    let (codec, input, output) = run("checks-catch-2");
    let recorded = as_recorded(&codec, &input, &output);
    let agreement = checks::live_vs_replay(&codec, &recorded, &output).unwrap();
    assert_eq!(agreement.live_extra, 0);
    assert!(agreement.compared > 500, "{agreement:?}");

    // The replay computes one estimate 0.02 m/s differently.
    let speed_msg = codec
        .database()
        .message(codec.message_id_of("VehicleSpeed").unwrap())
        .unwrap();
    let mut replay = output.clone();
    let k = replay
        .iter()
        .enumerate()
        .filter(|(_, r)| r.frame.id() == speed_msg.id())
        .nth(400)
        .map(|(k, _)| k)
        .unwrap();
    let signal = speed_msg.signal("VehicleSpeed").unwrap();
    let mut data = [0u8; 8];
    data.copy_from_slice(replay[k].frame.data());
    let v = signal.decode(&data).unwrap();
    signal.encode(v + 0.02, &mut data).unwrap();
    replay[k].frame = canbus::Frame::standard(speed_msg.id() as u16, &data).unwrap();
    let err = checks::live_vs_replay(&codec, &recorded, &replay).unwrap_err();
    assert!(
        err.to_string().contains("not among the live estimates"),
        "{err}"
    );

    // The live daemon missed an input wheel frame's answer.
    let mut missed = recorded.clone();
    let j = missed
        .iter()
        .enumerate()
        .filter(|(_, r)| r.frame.id() == speed_msg.id())
        .nth(300)
        .map(|(j, _)| j)
        .unwrap();
    missed.remove(j);
    assert!(checks::live_vs_replay(&codec, &missed, &output).is_err());

    // Nine live sets the replay has not, with no gap in the wheel frames to explain them.
    let first = recorded
        .iter()
        .position(|r| r.frame.id() == speed_msg.id())
        .unwrap();
    let mut spurious = recorded.clone();
    for _ in 0..=bounds::MAX_LIVE_TIMER_SETS {
        spurious.insert(first, recorded[first]);
    }
    let err = checks::live_vs_replay(&codec, &spurious, &output).unwrap_err();
    assert!(err.to_string().contains("timer sets"), "{err}");
    // The same, after a gap longer than the wheel timeout in one wheel message's frames (a
    // paused sender): one more set is explained.
    let ws = checks::wheel_speed_messages(&codec);
    let mut gapped = spurious.clone();
    let g = gapped
        .iter()
        .position(|r| ws.contains_key(&r.frame.id()))
        .unwrap();
    let gapped_id = gapped[g].frame.id();
    let shift = bounds::WHEEL_TIMEOUT_US + 1;
    for r in gapped.iter_mut().skip(g + 1) {
        r.time_us += shift;
    }
    let mut replay_shifted = output.clone();
    let cut = gapped[g].time_us;
    for r in replay_shifted.iter_mut().filter(|r| r.time_us > cut) {
        r.time_us += shift;
    }
    let a = checks::live_vs_replay(&codec, &gapped, &replay_shifted)
        .unwrap_or_else(|e| panic!("a gap in {gapped_id:#x} explains one set: {e}"));
    assert_eq!(a.live_extra, bounds::MAX_LIVE_TIMER_SETS + 1);
}

#[test]
fn latency_pairs_each_wheel_frame_with_its_answer() {
    let (codec, input, output) = run("checks-catch-latency");
    // as_recorded stamps every answer 1 µs after its wheel frame.
    let recorded = as_recorded(&codec, &input, &output);
    let l = checks::latency(&codec, &recorded).unwrap();
    assert_eq!(l.latencies_us.first(), Some(&1));
    assert_eq!(l.quantile_us(0.99), 1);
    assert_eq!(l.quantile_us(1.0), 1);
    assert!(l.rate_min_per_s > 0 && l.rate_min_per_s == l.input_rate_min_per_s);

    // Delay the answer to one wheel frame by 2 ms: the maximum shows it.
    let speed_id = codec.message_id_of("VehicleSpeed").unwrap();
    let mut late = recorded.clone();
    let i = late.iter().position(|r| r.frame.id() == speed_id).unwrap();
    late[i].time_us += 2_000;
    let l = checks::latency(&codec, &late).unwrap();
    assert_eq!(l.quantile_us(1.0), 2_001);

    // The last answer lost: its wheel frame is reported unanswered.
    let mut lost = recorded.clone();
    let j = lost.iter().rposition(|r| r.frame.id() == speed_id).unwrap();
    lost.remove(j);
    let err = checks::latency(&codec, &lost).unwrap_err().to_string();
    assert!(err.contains("never answered"), "{err}");
}
