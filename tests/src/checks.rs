//! The end-to-end checks, on parsed logs: accuracy against the truth, one output set per
//! input wheel-speed frame, continuous alive counters, the dropout's validity flags, and live
//! against replayed estimates. Each returns what it measured, or an error that says which
//! line or timestamp broke what.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use crate::E2eError;
use crate::bounds;
use crate::logs::{Codec, Record, Truth};

/// The four corners, in DBC signal-name order.
pub const WHEELS: [&str; 4] = ["FL", "FR", "RL", "RR"];

fn fail<T>(msg: String) -> Result<T, E2eError> {
    Err(E2eError::Check(msg))
}

/// Seconds of a µs timestamp relative to `start_us`, for messages.
fn rel_s(time_us: u64, start_us: u64) -> f64 {
    (time_us as f64 - start_us as f64) * 1e-6
}

/// The ids of the input messages that carry a wheel speed, with the corners each carries.
pub fn wheel_speed_messages(codec: &Codec) -> BTreeMap<u32, Vec<&'static str>> {
    let mut ids: BTreeMap<u32, Vec<&'static str>> = BTreeMap::new();
    for w in WHEELS {
        if let Ok(id) = codec.message_id_of(&format!("WheelSpeed_{w}")) {
            ids.entry(id).or_default().push(w);
        }
    }
    ids
}

/// How well `VehicleSpeed` followed the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Accuracy {
    /// Truth rows scored.
    pub samples: usize,
    /// Length of the scored phase, s.
    pub braking_s: f64,
    /// RMS of VehicleSpeed − v, m/s.
    pub rmse_mps: f64,
    /// Largest |VehicleSpeed − v|, m/s.
    pub max_abs_mps: f64,
    /// When it happened, s after the first frame.
    pub max_at_s: f64,
    /// Largest |error| before the brake is applied (free rolling), m/s.
    pub cruise_max_mps: f64,
    /// Rows scored before the brake is applied.
    pub cruise_samples: usize,
    /// The speed no sensor shows at the first frame: the largest v − R·ω over the wheels,
    /// from the truth (0 from free rolling; λ·v when the daemon joins a stop), m/s.
    pub initial_gap_mps: f64,
    /// Braking-phase rows whose VehicleSpeed was sent with `VehicleSpeedValid` = 0.
    pub untrusted_braking: usize,
    /// The first of them, s after the first frame.
    pub first_untrusted_s: Option<f64>,
}

impl Accuracy {
    /// Checks the result against [`bounds`]; the error names the bound and the numbers.
    pub fn check_bounds(&self) -> Result<(), E2eError> {
        let max_bound = self.initial_gap_mps + bounds::max_error_mps(self.braking_s);
        let rmse_bound = self.initial_gap_mps + bounds::rmse_mps(self.braking_s);
        let mut problems = Vec::new();
        if self.rmse_mps.is_nan() || self.rmse_mps > rmse_bound {
            problems.push(format!(
                "RMSE {:.3} m/s > bound {rmse_bound:.3} m/s",
                self.rmse_mps
            ));
        }
        if self.max_abs_mps.is_nan() || self.max_abs_mps > max_bound {
            problems.push(format!(
                "max error {:.3} m/s at {:.2} s > bound {max_bound:.3} m/s",
                self.max_abs_mps, self.max_at_s
            ));
        }
        if self.cruise_max_mps.is_nan() || self.cruise_max_mps > bounds::floor_mps() {
            problems.push(format!(
                "max error {:.3} m/s before braking > floor {:.3} m/s (free rolling: v = R·ω)",
                self.cruise_max_mps,
                bounds::floor_mps()
            ));
        }
        // From free rolling the filter knows the speed before the stop, so it must trust it
        // through at least 90 % of the stop (issue 12's bound; on a long stop the integrated
        // accelerometer's σ may cross the limit before the end). A run that joins a stop has no
        // such knowledge: its VehicleSpeedValid may stay 0 until the estimate is good enough.
        let untrusted_share = self.untrusted_braking as f64 / self.samples.max(1) as f64;
        if self.initial_gap_mps <= bounds::floor_mps() && untrusted_share > 0.1 {
            problems.push(format!(
                "VehicleSpeedValid = 0 in {} of {} braking cycles (over 10 %), first at {:.2} s, \
                 after a start from free rolling",
                self.untrusted_braking,
                self.samples,
                self.first_untrusted_s.unwrap_or(f64::NAN)
            ));
        }
        if problems.is_empty() {
            Ok(())
        } else {
            fail(format!(
                "VehicleSpeed over {} samples ({:.2} s braking, initial gap {:.3} m/s): {}",
                self.samples,
                self.braking_s,
                self.initial_gap_mps,
                problems.join("; ")
            ))
        }
    }
}

/// Scores `VehicleSpeed` (the last one of each input cycle, i.e. after all its wheel frames)
/// against the truth's `vehicle_speed_mps`: RMSE and max error over the braking phase, max
/// error over the free rolling before it. Every cycle in which a wheel speed frame was sent
/// must have an output with a `VehicleSpeed` (not SNA). It is scored whatever
/// `VehicleSpeedValid` says (the filter sends it while not yet trusted, e.g. while its free
/// wheels settle after the start); the braking cycles with `VehicleSpeedValid` = 0 are counted for
/// [`Accuracy::check_bounds`].
pub fn accuracy(
    codec: &Codec,
    input: &[Record],
    output: &[Record],
    truth: &Truth,
) -> Result<Accuracy, E2eError> {
    let speed_id = codec.message_id_of("VehicleSpeed")?;
    let ws = wheel_speed_messages(codec);
    let input_cycles: BTreeSet<u64> = input
        .iter()
        .filter(|r| ws.contains_key(&r.frame.id()))
        .map(|r| r.time_us)
        .collect();
    let Some(&first_us) = input_cycles.first() else {
        return fail("the input log has no wheel speed frame".into());
    };
    let mut last_speed: BTreeMap<u64, &Record> = BTreeMap::new();
    for r in output.iter().filter(|r| r.frame.id() == speed_id) {
        last_speed.insert(r.time_us, r);
    }
    let Some(start) = truth.braking_start(bounds::BRAKING_TORQUE_NM) else {
        return fail("the truth CSV shows no braking".into());
    };
    let omega_columns: Vec<usize> = truth
        .wheels()
        .iter()
        .filter_map(|w| truth.column(&format!("wheel_speed_{w}_radps")))
        .collect();
    let initial_gap = truth
        .rows
        .iter()
        .find(|r| r.time_us == first_us)
        .map(|r| {
            let v = r.values.first().copied().unwrap_or(f64::NAN);
            omega_columns
                .iter()
                .filter_map(|&c| r.values.get(c))
                .map(|omega| (v - bounds::WHEEL_RADIUS_M * omega).abs())
                .fold(0.0_f64, f64::max)
        })
        .unwrap_or(f64::NAN);

    let mut errors: Vec<(u64, f64)> = Vec::new();
    let mut missing = Vec::new();
    let mut cruise_max: f64 = 0.0;
    let mut cruise_samples = 0;
    let mut untrusted_braking = 0;
    let mut first_untrusted_s = None;
    for (i, row) in truth.rows.iter().enumerate() {
        if !input_cycles.contains(&row.time_us) {
            continue;
        }
        let truth_v = row.values.first().copied().unwrap_or(f64::NAN);
        let Some(rec) = last_speed.get(&row.time_us) else {
            missing.push(format!(
                "{:.2} s: no VehicleSpeedEstimate",
                rel_s(row.time_us, first_us)
            ));
            continue;
        };
        if let Some(Err(dbc::DecodeError::NotAvailable)) = codec.value(&rec.frame, "VehicleSpeed") {
            missing.push(format!(
                "{:.2} s (line {}): VehicleSpeed SNA",
                rel_s(row.time_us, first_us),
                rec.line
            ));
            continue;
        }
        let speed = codec.require(rec, "VehicleSpeed")?;
        if i >= start && !codec.flag(rec, "VehicleSpeedValid")? {
            untrusted_braking += 1;
            first_untrusted_s.get_or_insert(rel_s(row.time_us, first_us));
        }
        let err = speed - truth_v;
        if i < start {
            cruise_max = cruise_max.max(err.abs());
            cruise_samples += 1;
        } else {
            errors.push((row.time_us, err));
        }
    }
    if !missing.is_empty() {
        return fail(format!(
            "{} cycles with wheel frames but no VehicleSpeed, first: {}",
            missing.len(),
            missing
                .iter()
                .take(5)
                .cloned()
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let (Some(&(t0, _)), Some(&(t1, _))) = (errors.first(), errors.last()) else {
        return fail("no braking cycle to score".into());
    };
    let n = errors.len();
    let rmse = (errors.iter().map(|(_, e)| e * e).sum::<f64>() / n as f64).sqrt();
    let (max_at, max_abs) = errors
        .iter()
        .map(|&(t, e)| (t, e.abs()))
        .fold((t0, 0.0_f64), |acc, x| if x.1 > acc.1 { x } else { acc });
    Ok(Accuracy {
        samples: n,
        braking_s: rel_s(t1, t0),
        rmse_mps: rmse,
        max_abs_mps: max_abs,
        max_at_s: rel_s(max_at, first_us),
        cruise_max_mps: cruise_max,
        cruise_samples,
        initial_gap_mps: initial_gap,
        untrusted_braking,
        first_untrusted_s,
    })
}

/// What [`coverage`] counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Coverage {
    /// Input cycles (timestamps) with at least one wheel speed frame.
    pub cycles: usize,
    /// Input wheel speed frames (each must produce one output set).
    pub wheel_frames: usize,
    /// `VehicleSpeedEstimate` frames out.
    pub speed_frames: usize,
    /// Sets beyond one per wheel speed frame (sent when a wheel times out).
    pub extra_sets: usize,
}

/// Output messages a wheel speed frame carrying `wheels` must produce, by the signal each
/// carries: the fused speed, the slips, the status, the comparison speeds when enabled, and
/// the corner speeds of the frame's own wheels.
fn required_outputs(
    codec: &Codec,
    wheels: &[&str],
    comparison: bool,
) -> Result<BTreeSet<u32>, E2eError> {
    let mut names = vec!["VehicleSpeed".to_owned(), "EstimatorMode".to_owned()];
    names.push("Slip_FL".to_owned());
    if comparison {
        names.push("LinearObserverSpeed".to_owned());
    }
    names.extend(wheels.iter().map(|w| format!("CornerSpeed_{w}")));
    names.iter().map(|n| codec.message_id_of(n)).collect()
}

/// Nothing lost: every input wheel speed frame (accepted or rejected) produces one output
/// set stamped with its timestamp, so at each input timestamp each required output message
/// appears at least as often as the wheel frames that need it, and at most once more (the
/// immediate set a wheel's timeout sends). No output carries a time that no input had.
pub fn coverage(
    codec: &Codec,
    input: &[Record],
    output: &[Record],
    comparison: bool,
) -> Result<Coverage, E2eError> {
    let ws = wheel_speed_messages(codec);
    let speed_id = codec.message_id_of("VehicleSpeed")?;
    let mut required: BTreeMap<(u64, u32), usize> = BTreeMap::new();
    let mut input_times = BTreeSet::new();
    let mut cycles = BTreeSet::new();
    let mut wheel_frames = 0;
    let mut per_frame: HashMap<u32, BTreeSet<u32>> = HashMap::new();
    for (&id, wheels) in &ws {
        per_frame.insert(id, required_outputs(codec, wheels, comparison)?);
    }
    for r in input {
        input_times.insert(r.time_us);
        if let Some(outs) = per_frame.get(&r.frame.id()) {
            wheel_frames += 1;
            cycles.insert(r.time_us);
            for &o in outs {
                *required.entry((r.time_us, o)).or_default() += 1;
            }
        }
    }
    let mut actual: BTreeMap<(u64, u32), usize> = BTreeMap::new();
    for r in output {
        if !input_times.contains(&r.time_us) {
            return fail(format!(
                "output line {} is stamped {} µs, a time no input frame had",
                r.line, r.time_us
            ));
        }
        *actual.entry((r.time_us, r.frame.id())).or_default() += 1;
    }
    let first = cycles.first().copied().unwrap_or(0);
    let mut problems = Vec::new();
    for (&(t, id), &need) in &required {
        let got = actual.get(&(t, id)).copied().unwrap_or(0);
        if got < need || got > need + 1 {
            problems.push(format!(
                "{:.2} s: {} × {} for {need} wheel frame(s)",
                rel_s(t, first),
                got,
                codec.message_name(id)
            ));
        }
    }
    if !problems.is_empty() {
        return fail(format!(
            "{} output sets lost or duplicated, first: {}",
            problems.len(),
            problems
                .iter()
                .take(5)
                .cloned()
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let speed_frames = output.iter().filter(|r| r.frame.id() == speed_id).count();
    Ok(Coverage {
        cycles: cycles.len(),
        wheel_frames,
        speed_frames,
        extra_sets: speed_frames.saturating_sub(wheel_frames),
    })
}

/// Every output frame of a protected message has a good checksum, and each message's alive
/// counter goes up by exactly one from frame to frame (no skip, no repeat). Returns the
/// number of frames checked. Frames of unprotected or unknown messages are skipped.
pub fn counters(codec: &Codec, output: &[Record]) -> Result<usize, E2eError> {
    let mut last: HashMap<u32, (u8, usize)> = HashMap::new();
    let mut checked = 0;
    for r in output {
        let Some(msg) = codec.message(&r.frame) else {
            continue;
        };
        let Some(e2e) = msg.e2e() else { continue };
        let counter = msg
            .check(r.frame.data())
            .map_err(|e| E2eError::Check(format!("line {} ({}): {e}", r.line, msg.name())))?;
        if let Some(&(prev, prev_line)) = last.get(&r.frame.id()) {
            let expected = e2e.next_counter(prev);
            if counter != expected {
                return fail(format!(
                    "{}: alive counter {prev} (line {prev_line}) then {counter} (line {}), expected {expected}",
                    msg.name(),
                    r.line
                ));
            }
        }
        last.insert(r.frame.id(), (counter, r.line));
        checked += 1;
    }
    Ok(checked)
}

/// What [`dropout_flags`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dropout {
    /// Last frame of the dropped message before the gap, µs.
    pub last_before_us: u64,
    /// First frame after it, µs.
    pub first_after_us: u64,
    /// Status frames in which the dropped wheels were (correctly) invalid.
    pub invalid_statuses: usize,
}

/// The validity flags around a dropout of the message carrying `dropped` wheels' speeds:
/// the other wheels stay valid and `VehicleSpeedValid` stays 1 from the dropout on (before
/// it, the filter may not yet trust its speed in its first second or two); the dropped
/// wheels are valid until their timeout, invalid with their timeout flag set from
/// [`bounds::INVALID_AFTER_US`] after their last frame until the frames resume, and valid
/// again from then on. `window_us` is the gap the scenario asks for (last frame before,
/// first frame after); the log must show exactly that gap.
pub fn dropout_flags(
    codec: &Codec,
    input: &[Record],
    output: &[Record],
    dropped: &[&str],
    window_us: (u64, u64),
) -> Result<Dropout, E2eError> {
    let Some(first_wheel) = dropped.first() else {
        return fail("no dropped wheel given".into());
    };
    let dropped_id = codec.message_id_of(&format!("WheelSpeed_{first_wheel}"))?;
    let times: Vec<u64> = input
        .iter()
        .filter(|r| r.frame.id() == dropped_id)
        .map(|r| r.time_us)
        .collect();
    let Some((last_before, first_after)) = times
        .windows(2)
        .filter_map(|w| Some((*w.first()?, *w.get(1)?)))
        .max_by_key(|(a, b)| b - a)
    else {
        return fail(format!("fewer than two {first_wheel} speed frames"));
    };
    if (last_before, first_after) != window_us {
        return fail(format!(
            "the input log's gap is {last_before}..{first_after} µs, the scenario's {window_us:?}"
        ));
    }
    let start = input.first().map_or(0, |r| r.time_us);
    let status_id = codec.message_id_of("EstimatorMode")?;
    let speed_id = codec.message_id_of("VehicleSpeed")?;
    let others: Vec<&str> = WHEELS
        .iter()
        .copied()
        .filter(|w| !dropped.contains(w))
        .collect();
    let mut invalid_statuses = 0;
    let mut last_status_at: BTreeMap<u64, &Record> = BTreeMap::new();
    for r in output.iter().filter(|r| r.time_us > start) {
        let at = rel_s(r.time_us, start);
        if r.frame.id() == speed_id
            && r.time_us >= last_before
            && !codec.flag(r, "VehicleSpeedValid")?
        {
            return fail(format!(
                "line {} ({at:.2} s): VehicleSpeedValid = 0 while {others:?} were valid",
                r.line
            ));
        }
        if r.frame.id() != status_id {
            continue;
        }
        last_status_at.insert(r.time_us, r);
        for w in &others {
            if !codec.flag(r, &format!("WheelValid_{w}"))? {
                return fail(format!(
                    "line {} ({at:.2} s): WheelValid_{w} = 0, but only {dropped:?} dropped out",
                    r.line
                ));
            }
        }
        let in_timeout = r.time_us >= last_before + bounds::INVALID_AFTER_US;
        for w in dropped {
            let valid = codec.flag(r, &format!("WheelValid_{w}"))?;
            let timed_out = codec.flag(r, &format!("WheelSpeedTimeout_{w}"))?;
            if r.time_us <= last_before + bounds::WHEEL_TIMEOUT_US {
                if !valid {
                    return fail(format!(
                        "line {} ({at:.2} s): WheelValid_{w} = 0 before its timeout",
                        r.line
                    ));
                }
            } else if in_timeout && r.time_us < first_after {
                if valid || !timed_out {
                    return fail(format!(
                        "line {} ({at:.2} s): during the dropout WheelValid_{w} = {}, WheelSpeedTimeout_{w} = {}",
                        r.line, valid as u8, timed_out as u8
                    ));
                }
            } else if r.time_us > first_after && !valid {
                return fail(format!(
                    "line {} ({at:.2} s): WheelValid_{w} = 0 after its frames resumed",
                    r.line
                ));
            }
        }
        if in_timeout && r.time_us < first_after {
            invalid_statuses += 1;
        }
    }
    // At the resume time itself the set sent after the dropped wheel's own frame is valid.
    let Some(resumed) = last_status_at.get(&first_after) else {
        return fail("no status at the time the frames resumed".into());
    };
    for w in dropped {
        if !codec.flag(resumed, &format!("WheelValid_{w}"))? {
            return fail(format!(
                "line {}: WheelValid_{w} = 0 in the set sent for its resumed frame",
                resumed.line
            ));
        }
    }
    if invalid_statuses == 0 {
        return fail("no status frame during the dropout".into());
    }
    Ok(Dropout {
        last_before_us: last_before,
        first_after_us: first_after,
        invalid_statuses,
    })
}

/// What [`live_vs_replay`] compared.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Agreement {
    /// Input wheel speed frames whose estimates were compared.
    pub compared: usize,
    /// Largest |live − replay| VehicleSpeed over the compared estimates, m/s.
    pub max_diff_mps: f64,
    /// Estimates sent live beyond the replay's (see [`bounds::MAX_LIVE_TIMER_SETS`]).
    pub live_extra: usize,
}

/// One `VehicleSpeedEstimate` as compared: the speed (`None` when SNA) and the valid flag.
type Estimate = (Option<f64>, bool);

fn estimate(codec: &Codec, r: &Record) -> Result<Estimate, E2eError> {
    let speed = codec.value(&r.frame, "VehicleSpeed").and_then(Result::ok);
    Ok((speed, codec.flag(r, "VehicleSpeedValid")?))
}

fn same(a: Estimate, b: Estimate) -> bool {
    a.1 == b.1
        && match (a.0, b.0) {
            (Some(x), Some(y)) => (x - y).abs() <= bounds::LIVE_REPLAY_TOLERANCE_MPS,
            (None, None) => true,
            _ => false,
        }
}

/// Compares the estimates a live daemon sent (in `recorded`, a candump -L log of the bus:
/// inputs and the daemon's outputs, as the kernel delivered them) with `replayed`, the output
/// of `estimatord replay` on the recorded input frames.
///
/// candump logs each frame's kernel receive time, which is the time the live daemon read too
/// (SO_TIMESTAMPNS of the same skb), and the replay stamps each output with its input's time.
/// So the replay's estimate for input wheel frame k is the one stamped with that frame's
/// time. The live daemon handles frames in batches, so its outputs may trail the inputs on
/// the bus by several frames, but it sends them in input order. Hence: the replay's estimate
/// of every input wheel frame, in order, must appear in the live `VehicleSpeedEstimate`
/// sequence (a subsequence, within [`bounds::LIVE_REPLAY_TOLERANCE_MPS`]). Live estimates
/// left over are sets its timer sent when a wheel timed out between frames (a replay only
/// notices at the next frame); at most [`bounds::MAX_LIVE_TIMER_SETS`] of them.
pub fn live_vs_replay(
    codec: &Codec,
    recorded: &[Record],
    replayed: &[Record],
) -> Result<Agreement, E2eError> {
    let ws = wheel_speed_messages(codec);
    let speed_id = codec.message_id_of("VehicleSpeed")?;
    let mut wheel_times: Vec<(u64, usize)> = Vec::new();
    let mut live: Vec<(usize, Estimate)> = Vec::new();
    for r in recorded {
        if ws.contains_key(&r.frame.id()) {
            wheel_times.push((r.time_us, r.line));
        } else if r.frame.id() == speed_id {
            live.push((r.line, estimate(codec, r)?));
        }
    }
    if wheel_times.is_empty() {
        return fail("the recorded log has no input wheel speed frame".into());
    }
    let distinct: BTreeSet<u64> = wheel_times.iter().map(|(t, _)| *t).collect();
    if distinct.len() != wheel_times.len() {
        return fail(
            "two input wheel frames share a timestamp; cannot tell their estimates apart".into(),
        );
    }
    // The replay's first estimate at each time is the one its frame triggered (a timeout
    // set follows it, or is stamped with a non-wheel frame's time).
    let mut replay: BTreeMap<u64, Estimate> = BTreeMap::new();
    for r in replayed.iter().filter(|r| r.frame.id() == speed_id) {
        if let std::collections::btree_map::Entry::Vacant(slot) = replay.entry(r.time_us) {
            slot.insert(estimate(codec, r)?);
        }
    }
    let mut next_live = live.iter();
    let mut compared = 0;
    let mut skipped = 0;
    let mut max_diff: f64 = 0.0;
    for (t, line) in &wheel_times {
        let Some(want) = replay.get(t) else {
            return fail(format!(
                "input wheel frame at line {line} ({t} µs): the replay sent no estimate for it"
            ));
        };
        let mut found = false;
        for (_, got) in next_live.by_ref() {
            if same(*got, *want) {
                if let (Some(x), Some(y)) = (got.0, want.0) {
                    max_diff = max_diff.max((x - y).abs());
                }
                found = true;
                break;
            }
            skipped += 1;
        }
        if !found {
            return fail(format!(
                "input wheel frame at line {line} ({t} µs): the replay's estimate {want:?} is not among the live estimates that follow those of the earlier frames ({compared} matched)"
            ));
        }
        compared += 1;
    }
    let live_extra = skipped + next_live.count();
    // Beyond the start and the end, a wheel also times out inside the run where its frames
    // stop for longer than the timeout (a sender paused by a loaded machine): one set each.
    let explained = bounds::MAX_LIVE_TIMER_SETS + timeout_gaps(recorded, &ws);
    if live_extra > explained {
        return fail(format!(
            "{live_extra} live estimates beyond the replay's ({compared} matched), more than the {explained} timer sets that wheel timeouts explain"
        ));
    }
    Ok(Agreement {
        compared,
        max_diff_mps: max_diff,
        live_extra,
    })
}

/// Gaps longer than the wheel timeout between two frames of one wheel-speed message.
fn timeout_gaps(recorded: &[Record], wheel_messages: &BTreeMap<u32, Vec<&'static str>>) -> usize {
    let mut last: BTreeMap<u32, u64> = BTreeMap::new();
    let mut gaps = 0;
    for r in recorded
        .iter()
        .filter(|r| wheel_messages.contains_key(&r.frame.id()))
    {
        if let Some(prev) = last.insert(r.frame.id(), r.time_us) {
            if r.time_us.saturating_sub(prev) > bounds::WHEEL_TIMEOUT_US {
                gaps += 1;
            }
        }
    }
    gaps
}

/// The highest `RejectedFrames` count in the log's status frames (0 if there are none).
pub fn max_rejected(codec: &Codec, log: &[Record]) -> Result<u64, E2eError> {
    let status_id = codec.message_id_of("RejectedFrames")?;
    let mut max = 0;
    for r in log.iter().filter(|r| r.frame.id() == status_id) {
        max = max.max(codec.require(r, "RejectedFrames")?.round() as u64);
    }
    Ok(max)
}

/// Wheel-frame-to-estimate latency on a live bus, from the recorder's own timestamps.
#[derive(Debug, Clone, PartialEq)]
pub struct Latency {
    /// Input wheel frames, each answered by one `VehicleSpeedEstimate`.
    pub answered: usize,
    /// Estimates with no wheel frame waiting for them: the daemon's timeout sets.
    pub unsolicited: usize,
    /// Sorted latencies, µs.
    pub latencies_us: Vec<u64>,
    /// Estimates per second in each whole second of the run: min and max.
    pub rate_min_per_s: usize,
    pub rate_max_per_s: usize,
    /// Input wheel frames per second, over the same whole seconds: min and max.
    pub input_rate_min_per_s: usize,
    pub input_rate_max_per_s: usize,
}

impl Latency {
    /// The nearest-rank `q` quantile (0..=1), µs.
    pub fn quantile_us(&self, q: f64) -> u64 {
        let n = self.latencies_us.len();
        if n == 0 {
            return 0;
        }
        let rank = ((q * n as f64).ceil() as usize).clamp(1, n);
        self.latencies_us.get(rank - 1).copied().unwrap_or(0)
    }
}

/// Pairs every input wheel frame with the next `VehicleSpeedEstimate` the recorder saw after
/// it, in order (the daemon answers each wheel frame with one set, in arrival order), and
/// returns the time between the two. Fails if a wheel frame is never answered or an answer
/// is stamped before its question.
pub fn latency(codec: &Codec, recorded: &[Record]) -> Result<Latency, E2eError> {
    let ws = wheel_speed_messages(codec);
    let speed_id = codec.message_id_of("VehicleSpeed")?;
    let mut pending: std::collections::VecDeque<&Record> = std::collections::VecDeque::new();
    let mut latencies_us = Vec::new();
    let mut unsolicited = 0;
    let mut inputs_per_s: BTreeMap<u64, usize> = BTreeMap::new();
    let mut outputs_per_s: BTreeMap<u64, usize> = BTreeMap::new();
    for r in recorded {
        if ws.contains_key(&r.frame.id()) {
            pending.push_back(r);
            *inputs_per_s.entry(r.time_us / 1_000_000).or_default() += 1;
        } else if r.frame.id() == speed_id {
            *outputs_per_s.entry(r.time_us / 1_000_000).or_default() += 1;
            match pending.pop_front() {
                Some(question) => {
                    let Some(dt) = r.time_us.checked_sub(question.time_us) else {
                        return fail(format!(
                            "line {}: estimate stamped {} µs before the wheel frame of line {}",
                            r.line,
                            question.time_us - r.time_us,
                            question.line
                        ));
                    };
                    latencies_us.push(dt);
                }
                None => unsolicited += 1,
            }
        }
    }
    if let Some(q) = pending.front() {
        return fail(format!(
            "{} input wheel frames were never answered, the first at line {}",
            pending.len(),
            q.line
        ));
    }
    if latencies_us.is_empty() {
        return fail("the recorded log has no answered input wheel frame".into());
    }
    latencies_us.sort_unstable();
    // Whole seconds only: the first and last are partial.
    let whole = |m: &BTreeMap<u64, usize>| -> (usize, usize) {
        let (Some(&first), Some(&last)) =
            (inputs_per_s.keys().next(), inputs_per_s.keys().next_back())
        else {
            return (0, 0);
        };
        let counts: Vec<usize> = (first + 1..last)
            .map(|s| m.get(&s).copied().unwrap_or(0))
            .collect();
        (
            counts.iter().copied().min().unwrap_or(0),
            counts.iter().copied().max().unwrap_or(0),
        )
    };
    let (rate_min_per_s, rate_max_per_s) = whole(&outputs_per_s);
    let (input_rate_min_per_s, input_rate_max_per_s) = whole(&inputs_per_s);
    Ok(Latency {
        answered: latencies_us.len(),
        unsolicited,
        latencies_us,
        rate_min_per_s,
        rate_max_per_s,
        input_rate_min_per_s,
        input_rate_max_per_s,
    })
}
