//! The `candump -L` log line: parse and format, zero-allocation.
//!
//! ```text
//! (1718031234.567890) vcan0 1A0#0102030405060708
//! (1718031234.567890) vcan0 1A0#R            remote frame, DLC 0
//! (1718031234.567890) vcan0 1A0#R4           remote frame, DLC 4
//! (1718031234.567890) vcan0 12345678#01      extended id (8 digits)
//! (1718031234.567890) vcan0 1A0#             no data
//! (1718031234.567890) vcan0 20000040#0000000000000000   error frame (CAN_ERR_FLAG in the id)
//! ```
//!
//! The grammar follows can-utils (`lib.c`: `sprint_canframe`/`parse_canframe`,
//! `candump.c`): the width of the id picks its format (3 hex digits standard,
//! 8 extended or error), the timestamp has exactly six fractional digits, and
//! candump pads the seconds to 10 digits and may left-pad the interface name
//! with spaces, so fields are separated by one or more blanks. A trailing
//! `R`/`T` direction field (`candump -x`) is accepted and dropped.
//!
//! Not supported, each with its own error: CAN FD (`##`) and the `_<dlc>`
//! raw-DLC suffix.
//!
//! # Why not `socketcan::dump`
//!
//! socketcan 4's `dump` parser was checked first. It does not fit the hot
//! path: it allocates per line (a `String` for the device, a `Vec` for every
//! payload via `hex`), it only reads through its own synchronous
//! `BufRead`-based `Reader` (there is no function that parses one line,
//! which an async reader needs), and it folds most failures into one
//! `InvalidCanFrame`, which makes the "clear error naming the line" requirement
//! impossible to meet well. This parser borrows the interface name from the
//! line, never allocates, and reports a specific [`CandumpError`].

use std::fmt;

use crate::frame::{
    CAN_EFF_MASK, CAN_ERR_FLAG, CAN_ERR_MASK, CAN_MAX_DLEN, CAN_SFF_MASK, CanId, Frame, FrameKind,
    Timestamp,
};

/// One parsed log line. Borrows the interface name from the line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogRecord<'a> {
    /// The capture time.
    pub timestamp: Timestamp,
    /// The interface name as logged, e.g. `vcan0`.
    pub interface: &'a str,
    /// The frame.
    pub frame: Frame,
}

impl LogRecord<'_> {
    /// Append this record as one candump line (with `\n`) to `out`.
    pub fn format_into(&self, out: &mut Vec<u8>) {
        format_line(out, self.timestamp, self.interface, &self.frame);
    }
}

impl fmt::Display for LogRecord<'_> {
    /// The candump line without the newline (for messages; not the hot path).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut line = Vec::with_capacity(64);
        self.format_into(&mut line);
        line.pop();
        f.write_str(&String::from_utf8_lossy(&line))
    }
}

/// Why a log line was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
#[non_exhaustive]
pub enum CandumpError {
    /// Nothing but whitespace.
    #[error("empty line")]
    Empty,
    /// The line does not start with `(`.
    #[error("expected a `(seconds.micros)` timestamp at the start of the line")]
    MissingTimestamp,
    /// The timestamp is not `(digits.digits)`.
    #[error("malformed timestamp, expected `(seconds.micros)`")]
    TimestampSyntax,
    /// The fraction does not have exactly six digits.
    #[error("timestamp fraction has {digits} digits, candump writes exactly 6")]
    TimestampFraction {
        /// Digits found after the dot.
        digits: usize,
    },
    /// The timestamp does not fit in u64 microseconds.
    #[error("timestamp out of range")]
    TimestampOverflow,
    /// No interface field after the timestamp.
    #[error("missing interface name after the timestamp")]
    MissingInterface,
    /// The interface name has non-printable or non-ASCII bytes.
    #[error("interface name must be printable ASCII")]
    BadInterface,
    /// No frame field after the interface.
    #[error("missing frame after the interface name")]
    MissingFrame,
    /// The frame field has no `#`.
    #[error("frame has no `#` between id and data")]
    MissingSeparator,
    /// The id is neither 3 (standard) nor 8 (extended/error) hex digits.
    #[error("CAN id has {digits} digits, expected 3 (standard) or 8 (extended)")]
    IdWidth {
        /// Digits found before the `#`.
        digits: usize,
    },
    /// The id has a non-hex character.
    #[error("CAN id is not hexadecimal")]
    IdNotHex,
    /// A 3-digit id above 0x7FF.
    #[error("standard CAN id {id:#X} is above 0x7FF")]
    StandardIdOutOfRange {
        /// The parsed id.
        id: u32,
    },
    /// An 8-digit id above 0x1FFFFFFF that is not an error frame.
    #[error("extended CAN id {id:#X} is above 0x1FFFFFFF")]
    ExtendedIdOutOfRange {
        /// The parsed id.
        id: u32,
    },
    /// A CAN FD frame (`##`); this crate is classic CAN only.
    #[error("CAN FD frames (`##`) are not supported")]
    CanFdUnsupported,
    /// `R` followed by something other than one DLC digit 0..=8.
    #[error("remote frame DLC must be one digit 0..8")]
    RemoteDlc,
    /// An error frame written as a remote frame.
    #[error("error frames cannot be remote frames")]
    ErrorFrameRemote,
    /// An odd number of data hex digits.
    #[error("data has an odd number of hex digits")]
    DataOddDigits,
    /// A non-hex character in the data.
    #[error("data is not hexadecimal")]
    DataNotHex,
    /// More than 8 data bytes.
    #[error("{bytes} data bytes, classic CAN carries at most 8")]
    DataTooLong {
        /// Bytes found.
        bytes: usize,
    },
    /// The `_<dlc>` raw-DLC suffix.
    #[error("the `_<dlc>` raw DLC suffix is not supported")]
    Len8DlcUnsupported,
    /// Something after the frame other than a lone `R`/`T` direction.
    #[error("unexpected text after the frame")]
    TrailingField,
    /// A line longer than any candump line (reported by line readers, not
    /// by [`parse_line`]).
    #[error("line longer than {max} bytes")]
    LineTooLong {
        /// The limit.
        max: usize,
    },
}

use CandumpError as E;

/// Parse one `candump -L` line (a trailing `\n` or `\r\n` is allowed).
///
/// Never panics and never allocates; the interface name borrows from `line`.
#[inline]
pub fn parse_line(line: &[u8]) -> Result<LogRecord<'_>, CandumpError> {
    match parse_canonical(line) {
        Some((timestamp, iface, frame)) => match std::str::from_utf8(iface) {
            Ok(interface) => Ok(LogRecord {
                timestamp,
                interface,
                frame,
            }),
            Err(_) => parse_line_general(line),
        },
        None => parse_line_general(line),
    }
}

/// [`parse_line`] without the interface name: the timestamp and the frame, which is all a
/// replay needs (and saves checking the name's UTF-8 again).
#[inline]
pub fn parse_line_frame(line: &[u8]) -> Result<(Timestamp, Frame), CandumpError> {
    match parse_canonical(line) {
        Some((timestamp, _, frame)) => Ok((timestamp, frame)),
        None => parse_line_general(line).map(|r| (r.timestamp, r.frame)),
    }
}

/// The line exactly as candump writes a data frame, in one pass:
/// `(SECS.USECS) IFACE ID#HEX` with single spaces, a 3-digit standard or 8-digit extended id
/// and up to 8 data bytes, then nothing or a newline. `None` for anything else, including
/// every line that is not valid, which [`parse_line_general`] then parses (or rejects with
/// its reason). Whatever this accepts, the general parser accepts with the same result (a
/// proptest checks it); it is the replay hot path, several times faster. The interface
/// comes back as bytes, all printable ASCII.
#[inline]
fn parse_canonical(line: &[u8]) -> Option<(Timestamp, &[u8], Frame)> {
    let line = match line {
        [rest @ .., b'\r', b'\n'] | [rest @ .., b'\n'] => rest,
        _ => line,
    };
    let (micros, rest) = match line.first_chunk::<20>() {
        // candump's own `(%010lu.%06lu) `: digits at fixed places, eight at a time.
        Some(head)
            if head[0] == b'(' && head[11] == b'.' && head[18] == b')' && head[19] == b' ' =>
        {
            let high = eight_digits([
                head[1], head[2], head[3], head[4], head[5], head[6], head[7], head[8],
            ])?;
            let low = eight_digits([
                head[9], head[10], head[12], head[13], head[14], head[15], head[16], head[17],
            ])?;
            // high: the first 8 of 10 second digits; low: the last 2 and the 6 fraction ones.
            (high * 100_000_000 + low, line.get(20..)?)
        }
        _ => parse_canonical_timestamp(line)?,
    };
    let space = rest.iter().position(|&b| b == b' ')?;
    let (iface, rest) = rest.split_at_checked(space)?;
    if iface.is_empty() || !iface.iter().all(u8::is_ascii_graphic) {
        return None;
    }
    let frame = rest.get(1..)?;
    let (id, body) = match frame.first_chunk::<4>() {
        Some(&[a, b, c, b'#']) => {
            let (a, b, c) = (nibble_or_ff(a), nibble_or_ff(b), nibble_or_ff(c));
            if (a | b | c) > 0xF {
                return None;
            }
            let id = (u32::from(a) << 8) | (u32::from(b) << 4) | u32::from(c);
            (CanId::new(id, false).ok()?, frame.get(4..)?)
        }
        _ if frame.get(8) == Some(&b'#') => {
            let (id, body) = frame.split_at_checked(8)?;
            let raw = id
                .iter()
                .try_fold(0u32, |acc, &d| Some((acc << 4) | u32::from(hex_value(d)?)))?;
            // Error frames (CAN_ERR_FLAG) and ids too large take the general path.
            (CanId::new(raw, true).ok()?, body.get(1..)?)
        }
        _ => return None,
    };
    if body.len() % 2 != 0 || body.len() > 2 * CAN_MAX_DLEN {
        return None;
    }
    let mut data = [0u8; CAN_MAX_DLEN];
    // Any non-hex digit sets a high nibble here: one test after the loop.
    let mut bad = 0u8;
    for (dst, pair) in data.iter_mut().zip(body.chunks_exact(2)) {
        let [hi, lo] = *pair else { return None };
        let (hi, lo) = (nibble_or_ff(hi), nibble_or_ff(lo));
        bad |= hi | lo;
        *dst = (hi << 4) | (lo & 0x0F);
    }
    if bad > 0xF {
        return None;
    }
    let frame = Frame::from_padded(id, data, body.len() / 2).ok()?;
    Some((Timestamp::from_micros(micros), iface, frame))
}

/// `(SECS.USECS) ` with seconds of another width than 10 (1 to 12 digits, so that the
/// microseconds cannot overflow): micros and the rest of the line.
fn parse_canonical_timestamp(line: &[u8]) -> Option<(u64, &[u8])> {
    let rest = line.strip_prefix(b"(")?;
    let dot = rest.iter().take(13).position(|&b| b == b'.')?;
    let (secs_digits, rest) = rest.split_at_checked(dot)?;
    if secs_digits.is_empty() {
        return None;
    }
    let secs = decimal(secs_digits)?;
    let (frac_digits, rest) = rest.get(1..)?.split_at_checked(6)?;
    let micros = secs * 1_000_000 + decimal(frac_digits)?;
    Some((micros, rest.strip_prefix(b") ")?))
}

/// Eight ASCII decimal digits (the first most significant) to their value, SWAR; `None`
/// if any byte is not a digit.
#[inline]
fn eight_digits(bytes: [u8; 8]) -> Option<u64> {
    let x = u64::from_le_bytes(bytes);
    let v = x.wrapping_sub(0x3030_3030_3030_3030);
    // Each byte 0x30..=0x3F, and less than 10 once 0x30 is taken off.
    if x & 0xF0F0_F0F0_F0F0_F0F0 != 0x3030_3030_3030_3030
        || v.wrapping_add(0x0606_0606_0606_0606) & 0xF0F0_F0F0_F0F0_F0F0 != 0
    {
        return None;
    }
    // Pairs, then quads, then all eight (byte 0, the first digit, is the lowest byte).
    let v = (v.wrapping_mul(10) + (v >> 8)) & 0x00FF_00FF_00FF_00FF;
    let v = (v.wrapping_mul(100) + (v >> 16)) & 0x0000_FFFF_0000_FFFF;
    Some((v.wrapping_mul(10_000) + (v >> 32)) & 0xFFFF_FFFF)
}

/// ASCII decimal digits (at most 19) to their value; `None` on any other byte.
#[inline]
fn decimal(digits: &[u8]) -> Option<u64> {
    digits.iter().try_fold(0u64, |acc, &b| {
        let d = b.wrapping_sub(b'0');
        (d < 10).then(|| acc * 10 + u64::from(d))
    })
}

/// A hex digit's value from a table, `None` for any other byte.
#[inline]
fn hex_value(b: u8) -> Option<u8> {
    let v = nibble_or_ff(b);
    (v != 0xFF).then_some(v)
}

/// A hex digit's value, 0xFF for any other byte.
#[inline]
fn nibble_or_ff(b: u8) -> u8 {
    // A u8 always indexes the 256-entry table: the fallback is compiled out.
    HEX_VALUE.get(usize::from(b)).copied().unwrap_or(0xFF)
}

/// Digit values of `0-9`, `A-F` and `a-f`; 0xFF for every other byte.
// Indexing in a const initialiser: out of range would fail the build, not panic at run time.
#[allow(clippy::indexing_slicing)]
static HEX_VALUE: [u8; 256] = {
    let mut table = [0xFFu8; 256];
    let mut i = 0;
    while i < 256 {
        let b = i as u8;
        table[i] = match b {
            b'0'..=b'9' => b - b'0',
            b'A'..=b'F' => b - b'A' + 10,
            b'a'..=b'f' => b - b'a' + 10,
            _ => 0xFF,
        };
        i += 1;
    }
    table
};

/// Every candump line: the grammar in the module docs, with a specific error for each way a
/// line can be wrong.
fn parse_line_general(line: &[u8]) -> Result<LogRecord<'_>, CandumpError> {
    let line = trim_end(line);
    let rest = match line.split_first() {
        None => return Err(E::Empty),
        Some((b'(', rest)) => rest,
        Some(_) => return Err(E::MissingTimestamp),
    };
    let (timestamp, rest) = parse_timestamp(rest)?;
    let (iface, rest) = match next_field(rest) {
        Field::Token(tok, rest) => (tok, rest),
        Field::End => return Err(E::MissingInterface),
        Field::NoBlank => return Err(E::TimestampSyntax),
    };
    if !iface.iter().all(u8::is_ascii_graphic) {
        return Err(E::BadInterface);
    }
    let interface = std::str::from_utf8(iface).map_err(|_| E::BadInterface)?;
    let (frame_tok, rest) = match next_field(rest) {
        Field::Token(tok, rest) => (tok, rest),
        // next_field on an interface token's remainder always starts at a
        // blank or the end, so NoBlank cannot happen; map it anyway.
        Field::End | Field::NoBlank => return Err(E::MissingFrame),
    };
    let frame = parse_frame(frame_tok)?;
    match next_field(rest) {
        Field::End => {}
        Field::Token(b"R" | b"T", tail) if matches!(next_field(tail), Field::End) => {}
        Field::Token(..) | Field::NoBlank => return Err(E::TrailingField),
    }
    Ok(LogRecord {
        timestamp,
        interface,
        frame,
    })
}

/// Parse a cansend-style frame such as `1A0#0102`, `12345678#R`, `123#`.
pub fn parse_frame(tok: &[u8]) -> Result<Frame, CandumpError> {
    let hash = tok
        .iter()
        .position(|&b| b == b'#')
        .ok_or(E::MissingSeparator)?;
    let (id_digits, after) = tok.split_at_checked(hash).ok_or(E::MissingSeparator)?;
    let body = after.get(1..).unwrap_or(&[]);
    let width = id_digits.len();
    if width != 3 && width != 8 {
        return Err(E::IdWidth { digits: width });
    }
    let raw = parse_hex_u32(id_digits).ok_or(E::IdNotHex)?;

    let id = if width == 3 {
        if raw > CAN_SFF_MASK {
            return Err(E::StandardIdOutOfRange { id: raw });
        }
        CanId::new(raw, false)
    } else if raw & CAN_ERR_FLAG != 0 {
        let class = raw & !CAN_ERR_FLAG;
        if class > CAN_ERR_MASK {
            return Err(E::ExtendedIdOutOfRange { id: raw });
        }
        return match body.first() {
            Some(b'#') => Err(E::CanFdUnsupported),
            Some(b'R' | b'r') => Err(E::ErrorFrameRemote),
            _ => {
                let (len, data) = parse_data(body)?;
                let bytes = data.get(..usize::from(len)).unwrap_or(&[]);
                Frame::new_error(class, bytes).map_err(|_| E::ExtendedIdOutOfRange { id: raw })
            }
        };
    } else {
        if raw > CAN_EFF_MASK {
            return Err(E::ExtendedIdOutOfRange { id: raw });
        }
        CanId::new(raw, true)
    }
    .map_err(|_| E::ExtendedIdOutOfRange { id: raw })?;

    match body.split_first() {
        Some((b'#', _)) => Err(E::CanFdUnsupported),
        Some((b'R' | b'r', dlc)) => {
            let dlc = match dlc {
                [] => 0,
                [d @ b'0'..=b'8'] => d - b'0',
                _ => return Err(E::RemoteDlc),
            };
            Frame::new_remote(id, dlc).map_err(|_| E::RemoteDlc)
        }
        _ => {
            let (len, data) = parse_data(body)?;
            let bytes = data.get(..usize::from(len)).unwrap_or(&[]);
            Frame::new_data(id, bytes).map_err(|_| E::DataTooLong {
                bytes: usize::from(len),
            })
        }
    }
}

/// Append one candump line for `frame` (with `\n`) to `out`.
///
/// Writes exactly what `candump -L` prints: `(%010u.%06u) IFACE FRAME`,
/// uppercase hex, 3-digit standard and 8-digit extended/error ids, `R[dlc]`
/// for remote frames. Allocation-free once `out` has grown to a line.
pub fn format_line(out: &mut Vec<u8>, timestamp: Timestamp, interface: &str, frame: &Frame) {
    let mut prefix = Stack::<32>::new();
    push_timestamp(&mut prefix, timestamp);
    out.extend_from_slice(prefix.as_slice());
    out.extend_from_slice(interface.as_bytes());
    out.push(b' ');
    push_frame_line(out, frame, true);
}

/// Append the cansend-style frame text (`1A0#0102`) to `out`.
pub fn format_frame(out: &mut Vec<u8>, frame: &Frame) {
    push_frame_line(out, frame, false);
}

/// Writes candump lines for one interface, like [`format_line`], faster when several lines
/// in a row share a timestamp (every output set of the daemon does): the
/// `(seconds.micros) IFACE ` prefix is formatted once per timestamp and copied after that,
/// and a standard data frame is written at fixed places from lookup tables.
#[derive(Debug, Clone)]
pub struct LineFormatter {
    interface: String,
    /// The prefix for `prefix_for`, in the first `prefix_len` bytes.
    prefix: [u8; PREFIX_MAX],
    prefix_len: usize,
    prefix_for: Option<Timestamp>,
}

/// Longest prefix kept on the stack: a 14-digit timestamp and a 15-byte interface name fit.
const PREFIX_MAX: usize = 48;

impl LineFormatter {
    /// Lines name `interface` (not validated here).
    pub fn new(interface: &str) -> Self {
        Self {
            interface: interface.to_owned(),
            prefix: [0; PREFIX_MAX],
            prefix_len: 0,
            prefix_for: None,
        }
    }

    /// The interface name written on every line.
    pub fn interface(&self) -> &str {
        &self.interface
    }

    /// Append the line for `frame` at `timestamp` (with `\n`) to `out`: the same bytes as
    /// [`format_line`].
    #[inline]
    pub fn format(&mut self, out: &mut Vec<u8>, timestamp: Timestamp, frame: &Frame) {
        if self.prefix_for != Some(timestamp) && !self.set_prefix(timestamp) {
            // An interface name too long for the stack buffer.
            format_line(out, timestamp, &self.interface, frame);
            return;
        }
        if frame.kind() != FrameKind::Data || frame.is_extended() {
            out.extend_from_slice(self.prefix.get(..self.prefix_len).unwrap_or_default());
            push_frame_line(out, frame, true);
            return;
        }
        // Prefix, then `III#` and 16 data digits at fixed places, then `\n` after the data:
        // one copy into `out`.
        let mut line = [0u8; PREFIX_MAX + 32];
        line[..PREFIX_MAX].copy_from_slice(&self.prefix);
        let Some(text) = line
            .get_mut(self.prefix_len..self.prefix_len + 32)
            .and_then(|t| <&mut [u8; 32]>::try_from(t).ok())
        else {
            return;
        };
        let id = frame.id();
        text[0] = hex_upper(id >> 8);
        text[1] = hex_upper(id >> 4);
        text[2] = hex_upper(id);
        text[3] = b'#';
        for (pair, &byte) in text[4..20].chunks_exact_mut(2).zip(frame.data_padded()) {
            pair.copy_from_slice(&hex_pair(byte));
        }
        let end = 4 + 2 * frame.len();
        if let Some(newline) = text.get_mut(end) {
            *newline = b'\n';
        }
        out.extend_from_slice(line.get(..self.prefix_len + end + 1).unwrap_or_default());
    }

    /// Formats the prefix for `timestamp`; false if it does not fit [`PREFIX_MAX`].
    fn set_prefix(&mut self, timestamp: Timestamp) -> bool {
        let mut general = Stack::<32>::new();
        let fixed = timestamp_text(timestamp);
        let ts = match &fixed {
            Some(text) => text.as_slice(),
            None => {
                push_timestamp(&mut general, timestamp);
                general.as_slice()
            }
        };
        let name = self.interface.as_bytes();
        let len = ts.len() + name.len() + 1;
        let Some(prefix) = self.prefix.get_mut(..len) else {
            return false;
        };
        let (head, tail) = prefix.split_at_mut(ts.len());
        head.copy_from_slice(ts);
        let (middle, space) = tail.split_at_mut(name.len());
        middle.copy_from_slice(name);
        space.fill(b' ');
        self.prefix_len = len;
        self.prefix_for = Some(timestamp);
        true
    }
}

/// `(%010u.%06u) ` for a timestamp whose seconds have at most 10 digits (until the year
/// 2286), two digits at a time; `None` for a later one.
#[inline]
fn timestamp_text(timestamp: Timestamp) -> Option<[u8; 20]> {
    let micros = timestamp.as_micros();
    let (mut secs, mut frac) = (micros / 1_000_000, micros % 1_000_000);
    if secs >= 10_000_000_000 {
        return None;
    }
    let mut text = *b"(0000000000.000000) ";
    for pair in text[1..11].rchunks_exact_mut(2) {
        pair.copy_from_slice(&decimal_pair(secs % 100));
        secs /= 100;
    }
    for pair in text[12..18].rchunks_exact_mut(2) {
        pair.copy_from_slice(&decimal_pair(frac % 100));
        frac /= 100;
    }
    Some(text)
}

/// `n` (below 100) as two decimal digits.
#[inline]
fn decimal_pair(n: u64) -> [u8; 2] {
    let n = n as u8 % 100;
    [b'0' + n / 10, b'0' + n % 10]
}

/// Upper-case hex digits.
static HEX_UPPER: [u8; 16] = *b"0123456789ABCDEF";

/// The upper-case hex digit of the low nibble of `n`.
#[inline]
fn hex_upper(n: u32) -> u8 {
    // A nibble always indexes the table: the fallback is compiled out.
    HEX_UPPER.get((n & 0xF) as usize).copied().unwrap_or(b'0')
}

/// `byte` as two upper-case hex digits.
#[inline]
fn hex_pair(byte: u8) -> [u8; 2] {
    HEX_PAIRS
        .get(usize::from(byte))
        .copied()
        .unwrap_or_default()
}

/// Every byte as two upper-case hex digits.
// Indexing in a const initialiser: out of range would fail the build, not panic at run time.
#[allow(clippy::indexing_slicing)]
static HEX_PAIRS: [[u8; 2]; 256] = {
    let mut table = [[0u8; 2]; 256];
    let mut i = 0;
    while i < 256 {
        table[i] = [HEX_UPPER[i >> 4], HEX_UPPER[i & 0xF]];
        i += 1;
    }
    table
};

/// A small byte buffer on the stack: a line's parts are assembled here and copied into the
/// output `Vec` at once, instead of one capacity-checked push per byte.
struct Stack<const N: usize> {
    bytes: [u8; N],
    len: usize,
}

impl<const N: usize> Stack<N> {
    #[inline]
    fn new() -> Self {
        Self {
            bytes: [0; N],
            len: 0,
        }
    }

    /// Callers size `N` for the longest text they write; a byte past it would be dropped.
    #[inline]
    fn push(&mut self, b: u8) {
        if let Some(slot) = self.bytes.get_mut(self.len) {
            *slot = b;
            self.len += 1;
        }
    }

    #[inline]
    fn as_slice(&self) -> &[u8] {
        self.bytes.get(..self.len).unwrap_or(&[])
    }
}

/// `(%010u.%06u) ` (30 bytes at most).
#[inline]
fn push_timestamp(out: &mut Stack<32>, timestamp: Timestamp) {
    let micros = timestamp.as_micros();
    out.push(b'(');
    push_decimal(out, micros / 1_000_000, 10);
    out.push(b'.');
    push_decimal(out, micros % 1_000_000, 6);
    out.push(b')');
    out.push(b' ');
}

/// The frame text, and a `\n` if `newline`, appended to `out` in one copy.
#[inline]
fn push_frame_line(out: &mut Vec<u8>, frame: &Frame, newline: bool) {
    // 8 id digits, `#`, 16 data digits, `\n`.
    let mut text = Stack::<26>::new();
    match frame.kind() {
        FrameKind::Error => push_hex(&mut text, frame.id() | CAN_ERR_FLAG, 8),
        FrameKind::Data | FrameKind::Remote if frame.is_extended() => {
            push_hex(&mut text, frame.id(), 8)
        }
        FrameKind::Data | FrameKind::Remote => push_hex(&mut text, frame.id(), 3),
    }
    text.push(b'#');
    match frame.kind() {
        FrameKind::Remote => {
            text.push(b'R');
            // can-utils prints the DLC only when it is not zero.
            if !frame.is_empty() {
                text.push(hex_digit(frame.len() as u8));
            }
        }
        FrameKind::Data | FrameKind::Error => {
            for &byte in frame.data() {
                text.push(hex_digit(byte >> 4));
                text.push(hex_digit(byte));
            }
        }
    }
    if newline {
        text.push(b'\n');
    }
    out.extend_from_slice(text.as_slice());
}

/// Longest line [`format_line`] writes for a 15-byte interface name, handy
/// for sizing buffers.
pub const MAX_LINE_LEN: usize = 1 + 20 + 1 + 6 + 2 + 15 + 1 + 8 + 1 + 2 * CAN_MAX_DLEN + 1;

fn trim_end(line: &[u8]) -> &[u8] {
    let mut end = line.len();
    while let Some(b) = end.checked_sub(1).and_then(|i| line.get(i)) {
        if b.is_ascii_whitespace() {
            end -= 1;
        } else {
            break;
        }
    }
    line.get(..end).unwrap_or(&[])
}

enum Field<'a> {
    /// A token and what follows it.
    Token(&'a [u8], &'a [u8]),
    /// Only blanks (or nothing) left.
    End,
    /// Text directly after the previous field, with no blank between.
    NoBlank,
}

#[inline]
fn is_blank(b: u8) -> bool {
    b == b' ' || b == b'\t'
}

#[inline]
fn next_field(s: &[u8]) -> Field<'_> {
    let start = s.iter().position(|&b| !is_blank(b)).unwrap_or(s.len());
    if start == s.len() {
        return Field::End;
    }
    if start == 0 {
        return Field::NoBlank;
    }
    let s = s.get(start..).unwrap_or(&[]);
    let end = s.iter().position(|&b| is_blank(b)).unwrap_or(s.len());
    match s.split_at_checked(end) {
        Some((tok, rest)) => Field::Token(tok, rest),
        None => Field::End,
    }
}

/// `digits.digits)` → micros and the rest after `)`.
#[inline]
fn parse_timestamp(s: &[u8]) -> Result<(Timestamp, &[u8]), CandumpError> {
    let mut rest = s;
    let mut secs: u64 = 0;
    let mut sec_digits = 0usize;
    while let Some((&b, tail)) = rest.split_first() {
        if !b.is_ascii_digit() {
            break;
        }
        secs = secs
            .checked_mul(10)
            .and_then(|v| v.checked_add(u64::from(b - b'0')))
            .ok_or(E::TimestampOverflow)?;
        sec_digits += 1;
        rest = tail;
    }
    if sec_digits == 0 {
        return Err(E::TimestampSyntax);
    }
    rest = match rest.split_first() {
        Some((b'.', tail)) => tail,
        Some((b')', _)) => return Err(E::TimestampFraction { digits: 0 }),
        _ => return Err(E::TimestampSyntax),
    };
    let mut frac: u64 = 0;
    let mut frac_digits = 0usize;
    while let Some((&b, tail)) = rest.split_first() {
        if !b.is_ascii_digit() {
            break;
        }
        if frac_digits < 6 {
            frac = frac * 10 + u64::from(b - b'0');
        }
        frac_digits += 1;
        rest = tail;
    }
    rest = match rest.split_first() {
        Some((b')', tail)) => tail,
        _ => return Err(E::TimestampSyntax),
    };
    if frac_digits != 6 {
        return Err(E::TimestampFraction {
            digits: frac_digits,
        });
    }
    let micros = secs
        .checked_mul(1_000_000)
        .and_then(|v| v.checked_add(frac))
        .ok_or(E::TimestampOverflow)?;
    Ok((Timestamp::from_micros(micros), rest))
}

#[inline]
fn nibble(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'A'..=b'F' => Some(b - b'A' + 10),
        b'a'..=b'f' => Some(b - b'a' + 10),
        _ => None,
    }
}

#[inline]
fn parse_hex_u32(digits: &[u8]) -> Option<u32> {
    // Callers pass at most 8 digits, so this cannot overflow.
    digits
        .iter()
        .try_fold(0u32, |acc, &b| Some((acc << 4) | u32::from(nibble(b)?)))
}

#[inline]
fn parse_data(body: &[u8]) -> Result<(u8, [u8; CAN_MAX_DLEN]), CandumpError> {
    if body.contains(&b'_') {
        return Err(E::Len8DlcUnsupported);
    }
    if body.len() % 2 != 0 {
        return Err(E::DataOddDigits);
    }
    let bytes = body.len() / 2;
    if bytes > CAN_MAX_DLEN {
        return Err(E::DataTooLong { bytes });
    }
    let mut data = [0u8; CAN_MAX_DLEN];
    for (dst, pair) in data.iter_mut().zip(body.chunks_exact(2)) {
        let [hi, lo] = *pair else {
            return Err(E::DataOddDigits);
        };
        let hi = nibble(hi).ok_or(E::DataNotHex)?;
        let lo = nibble(lo).ok_or(E::DataNotHex)?;
        *dst = (hi << 4) | lo;
    }
    // bytes <= 8, lossless.
    Ok((bytes as u8, data))
}

#[inline]
fn hex_digit(n: u8) -> u8 {
    let n = n & 0x0F;
    if n < 10 { b'0' + n } else { b'A' + n - 10 }
}

#[inline]
fn push_hex<const N: usize>(out: &mut Stack<N>, value: u32, digits: u32) {
    for shift in (0..digits).rev() {
        out.push(hex_digit((value >> (shift * 4)) as u8));
    }
}

/// Decimal with at least `min_digits` digits, zero-padded (like `%0Nu`).
#[inline]
fn push_decimal<const N: usize>(out: &mut Stack<N>, mut value: u64, min_digits: usize) {
    let mut buf = [b'0'; 20];
    let mut used = 0usize;
    for slot in buf.iter_mut().rev() {
        *slot = b'0' + (value % 10) as u8;
        value /= 10;
        used += 1;
        if value == 0 && used >= min_digits {
            break;
        }
    }
    let start = buf.len().saturating_sub(used);
    for &b in buf.get(start..).unwrap_or(&buf) {
        out.push(b);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::ErrorClass;
    use proptest::prelude::*;

    fn parse(s: &str) -> Result<LogRecord<'_>, CandumpError> {
        parse_line(s.as_bytes())
    }

    fn line(ts: u64, iface: &str, frame: &Frame) -> String {
        let mut out = Vec::new();
        format_line(&mut out, Timestamp::from_micros(ts), iface, frame);
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn parses_the_issue_example() {
        let rec = parse("(1718031234.567890) vcan0 1A0#0102030405060708\n").unwrap();
        assert_eq!(rec.timestamp.as_micros(), 1_718_031_234_567_890);
        assert_eq!(rec.interface, "vcan0");
        assert_eq!(
            rec.frame,
            Frame::standard(0x1A0, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap()
        );
    }

    #[test]
    fn parses_every_frame_form() {
        let cases: &[(&str, Frame)] = &[
            ("123#", Frame::standard(0x123, &[]).unwrap()),
            ("7FF#AB", Frame::standard(0x7FF, &[0xAB]).unwrap()),
            ("7ff#ab", Frame::standard(0x7FF, &[0xAB]).unwrap()),
            (
                "123#R",
                Frame::new_remote(CanId::standard(0x123).unwrap(), 0).unwrap(),
            ),
            (
                "123#R8",
                Frame::new_remote(CanId::standard(0x123).unwrap(), 8).unwrap(),
            ),
            (
                "00000123#R4",
                Frame::new_remote(CanId::extended(0x123).unwrap(), 4).unwrap(),
            ),
            ("00000123#01", Frame::extended(0x123, &[1]).unwrap()),
            (
                "1FFFFFFF#0102",
                Frame::extended(0x1FFF_FFFF, &[1, 2]).unwrap(),
            ),
            (
                "20000004#000C000000000000",
                Frame::new_error(ErrorClass::CONTROLLER, &[0, 0x0C, 0, 0, 0, 0, 0, 0]).unwrap(),
            ),
            (
                "20000040#0000000000000000",
                Frame::new_error(ErrorClass::BUS_OFF, &[0; 8]).unwrap(),
            ),
        ];
        for (body, want) in cases {
            let text = format!("(1469439874.299591) can0 {body}");
            let rec = parse(&text).unwrap_or_else(|e| panic!("{text}: {e}"));
            assert_eq!(rec.frame, *want, "{text}");
            assert_eq!(parse_frame(body.as_bytes()), Ok(*want), "{body}");
        }
    }

    #[test]
    fn accepts_candump_padding_crlf_and_direction() {
        let rec = parse("(0000000005.000001)   can0 123#01 R\r\n").unwrap();
        assert_eq!(rec.timestamp.as_micros(), 5_000_001);
        assert_eq!(rec.interface, "can0");
        assert!(parse("(5.000001) can0 123#01 T").is_ok());
        assert!(parse("(5.000001)\tcan0\t123#01").is_ok());
    }

    #[test]
    fn rejects_malformed_lines_with_a_reason() {
        let cases: &[(&str, CandumpError)] = &[
            ("", E::Empty),
            ("   \n", E::Empty),
            ("1718031234.567890 vcan0 1A0#01", E::MissingTimestamp),
            ("() vcan0 1A0#01", E::TimestampSyntax),
            ("(abc.567890) vcan0 1A0#01", E::TimestampSyntax),
            (
                "(1718031234) vcan0 1A0#01",
                E::TimestampFraction { digits: 0 },
            ),
            (
                "(1718031234.5678) vcan0 1A0#01",
                E::TimestampFraction { digits: 4 },
            ),
            (
                "(1718031234.5678901) vcan0 1A0#01",
                E::TimestampFraction { digits: 7 },
            ),
            ("(1718031234.567890 vcan0 1A0#01", E::TimestampSyntax),
            ("(1718031234.567890)vcan0 1A0#01", E::TimestampSyntax),
            (
                "(99999999999999999999.000000) vcan0 1A0#01",
                E::TimestampOverflow,
            ),
            ("(18446744073709.551616) vcan0 1A0#01", E::TimestampOverflow),
            ("(1718031234.567890)", E::MissingInterface),
            ("(1718031234.567890)   ", E::MissingInterface),
            ("(1718031234.567890) vcan0", E::MissingFrame),
            ("(1718031234.567890) vcan0 1A00102", E::MissingSeparator),
            ("(1718031234.567890) vcan0 1A#01", E::IdWidth { digits: 2 }),
            (
                "(1718031234.567890) vcan0 01A0#01",
                E::IdWidth { digits: 4 },
            ),
            ("(1718031234.567890) vcan0 #01", E::IdWidth { digits: 0 }),
            ("(1718031234.567890) vcan0 1G0#01", E::IdNotHex),
            (
                "(1718031234.567890) vcan0 800#01",
                E::StandardIdOutOfRange { id: 0x800 },
            ),
            (
                "(1718031234.567890) vcan0 40000000#01",
                E::ExtendedIdOutOfRange { id: 0x4000_0000 },
            ),
            (
                "(1718031234.567890) vcan0 80000123#01",
                E::ExtendedIdOutOfRange { id: 0x8000_0123 },
            ),
            (
                "(1718031234.567890) vcan0 60000001#01",
                E::ExtendedIdOutOfRange { id: 0x6000_0001 },
            ),
            (
                "(1718031234.567890) vcan0 1A0##500112233",
                E::CanFdUnsupported,
            ),
            ("(1718031234.567890) vcan0 1A0#R9", E::RemoteDlc),
            ("(1718031234.567890) vcan0 1A0#R12", E::RemoteDlc),
            ("(1718031234.567890) vcan0 1A0#RX", E::RemoteDlc),
            ("(1718031234.567890) vcan0 20000004#R", E::ErrorFrameRemote),
            ("(1718031234.567890) vcan0 1A0#012", E::DataOddDigits),
            ("(1718031234.567890) vcan0 1A0#01ZZ", E::DataNotHex),
            ("(1718031234.567890) vcan0 1A0#01.2", E::DataNotHex),
            (
                "(1718031234.567890) vcan0 1A0#010203040506070809",
                E::DataTooLong { bytes: 9 },
            ),
            (
                "(1718031234.567890) vcan0 1A0#1122334455667788_E",
                E::Len8DlcUnsupported,
            ),
            ("(1718031234.567890) vcan0 1A0#01 extra", E::TrailingField),
            ("(1718031234.567890) vcan0 1A0#01 R R", E::TrailingField),
            ("(1718031234.567890) vc\u{e9}n0 1A0#01", E::BadInterface),
            ("(1718031234.567890) vcan\u{1}0 1A0#01", E::BadInterface),
        ];
        for (text, want) in cases {
            assert_eq!(parse(text), Err(*want), "{text:?}");
        }
    }

    #[test]
    fn formats_exactly_like_candump() {
        let f = Frame::standard(0x1A0, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        assert_eq!(
            line(1_718_031_234_567_890, "vcan0", &f),
            "(1718031234.567890) vcan0 1A0#0102030405060708\n"
        );
        // candump pads seconds to 10 digits (`%010lu`).
        let f = Frame::standard(0x5, &[0xAB, 0xCD]).unwrap();
        assert_eq!(
            line(5_000_001, "can0", &f),
            "(0000000005.000001) can0 005#ABCD\n"
        );
        let f = Frame::extended(0x123, &[]).unwrap();
        assert_eq!(line(0, "can0", &f), "(0000000000.000000) can0 00000123#\n");
        let f = Frame::new_remote(CanId::standard(0x7FF).unwrap(), 0).unwrap();
        assert_eq!(line(0, "can0", &f), "(0000000000.000000) can0 7FF#R\n");
        let f = Frame::new_remote(CanId::extended(0x1FFF_FFFF).unwrap(), 3).unwrap();
        assert_eq!(
            line(0, "can0", &f),
            "(0000000000.000000) can0 1FFFFFFF#R3\n"
        );
        let f = Frame::new_error(ErrorClass::BUS_OFF, &[0; 8]).unwrap();
        assert_eq!(
            line(u64::MAX, "can0", &f),
            "(18446744073709.551615) can0 20000040#0000000000000000\n"
        );
        let rec = LogRecord {
            timestamp: Timestamp::from_micros(1),
            interface: "vcan0",
            frame: Frame::standard(0x10, &[0xFF]).unwrap(),
        };
        assert_eq!(rec.to_string(), "(0000000000.000001) vcan0 010#FF");
        assert!(line(u64::MAX, "abcdefghijklmno", &f).len() <= MAX_LINE_LEN);
    }

    fn parts_of(r: LogRecord<'_>) -> (Timestamp, &[u8], Frame) {
        (r.timestamp, r.interface.as_bytes(), r.frame)
    }

    #[test]
    fn eight_digits_is_decimal() {
        for n in [
            0u64, 1, 9, 10, 99_999_999, 12_345_678, 10_000_000, 90_000_009,
        ] {
            let text = format!("{n:08}");
            assert_eq!(
                eight_digits(text.as_bytes().try_into().unwrap()),
                Some(n),
                "{n}"
            );
        }
        for bad in [
            *b"1234567/",
            *b"1234567:",
            *b"a2345678",
            *b" 2345678",
            *b"1234\x00678",
        ] {
            assert_eq!(eight_digits(bad), None, "{bad:?}");
        }
    }

    fn arb_frame() -> impl Strategy<Value = Frame> {
        let data = proptest::collection::vec(any::<u8>(), 0..=8);
        prop_oneof![
            (0u16..=0x7FF, data.clone()).prop_map(|(id, d)| Frame::standard(id, &d).unwrap()),
            (0u32..=0x1FFF_FFFF, data.clone()).prop_map(|(id, d)| Frame::extended(id, &d).unwrap()),
            (0u32..=0x7FF, any::<bool>(), 0u8..=8).prop_map(|(id, ext, dlc)| {
                Frame::new_remote(CanId::new(id, ext).unwrap(), dlc).unwrap()
            }),
            (0u32..=0x1FFF_FFFF, any::<bool>(), 0u8..=8).prop_map(|(id, ext, dlc)| {
                let id = if ext { id } else { id & 0x7FF };
                Frame::new_remote(CanId::new(id, ext).unwrap(), dlc).unwrap()
            }),
            (0u32..=0x1FFF_FFFF, data).prop_map(|(c, d)| Frame::new_error(c, &d).unwrap()),
        ]
    }

    proptest! {
        #[test]
        fn round_trip(ts in any::<u64>(), iface in "[a-z][a-z0-9_.-]{0,14}", frame in arb_frame()) {
            let mut out = Vec::new();
            let rec = LogRecord { timestamp: Timestamp::from_micros(ts), interface: &iface, frame };
            rec.format_into(&mut out);
            prop_assert_eq!(out.last(), Some(&b'\n'));
            prop_assert_eq!(parse_line(&out), Ok(rec));
            // The frame text alone round-trips too (cansend-style vectors).
            let mut body = Vec::new();
            format_frame(&mut body, &frame);
            prop_assert_eq!(parse_frame(&body), Ok(frame));
        }

        #[test]
        fn never_panics_on_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..80)) {
            let _ = parse_line(&bytes);
        }

        #[test]
        fn the_fast_path_agrees_with_the_general_parser(
            ts in prop_oneof![any::<u64>(), 0u64..1_000_000_000_000_000_000],
            iface in "[a-z][a-z0-9_.-]{0,14}",
            frame in arb_frame(),
            ending in prop_oneof![Just(""), Just("\n"), Just("\r\n"), Just(" \n"), Just(" R\n")],
        ) {
            let mut out = Vec::new();
            format_line(&mut out, Timestamp::from_micros(ts), &iface, &frame);
            out.pop();
            out.extend_from_slice(ending.as_bytes());
            let general = parse_line_general(&out);
            match parse_canonical(&out) {
                Some(parts) => prop_assert_eq!(Ok(parts), general.map(parts_of)),
                // Only other frame kinds, huge timestamps and non-canonical endings miss it.
                None => prop_assert!(
                    !frame.is_data() || ts >= 1_000_000_000_000_000_000 || ending.starts_with(' '),
                    "{}", String::from_utf8_lossy(&out)
                ),
            }
        }

        #[test]
        fn the_fast_path_accepts_nothing_the_general_parser_rejects(
            s in r"\([0-9.]{0,22}\)[ \t]{0,2}[a-z0-9\t]{0,6}[ \t]{0,2}[0-9A-Fa-f#Rr_ ]{0,30}[\r\n ]{0,2}"
        ) {
            if let Some(parts) = parse_canonical(s.as_bytes()) {
                prop_assert_eq!(parse_line_general(s.as_bytes()).map(parts_of), Ok(parts));
            }
        }

        #[test]
        fn line_formatter_writes_what_format_line_does(
            stamps in proptest::collection::vec(0u64..3, 1..12),
            iface in "[a-z][a-z0-9_.-]{0,14}",
            frame in arb_frame(),
        ) {
            let mut formatter = LineFormatter::new(&iface);
            let (mut fast, mut plain) = (Vec::new(), Vec::new());
            for (i, s) in stamps.iter().enumerate() {
                // Runs of equal timestamps, as the daemon's output sets have.
                let ts = Timestamp::from_micros(1_700_000_000_000_000 + s * 10_000 + i as u64 / 4);
                formatter.format(&mut fast, ts, &frame);
                format_line(&mut plain, ts, &iface, &frame);
            }
            prop_assert_eq!(fast, plain);
        }

        #[test]
        fn never_panics_on_near_miss_lines(s in r"\([0-9.]{0,22}\) ?[a-z0-9]{0,6} ?[0-9A-Fa-f#Rr_]{0,30}( [RT])?") {
            if let Ok(rec) = parse_line(s.as_bytes()) {
                // Anything accepted re-parses to itself after formatting.
                let mut out = Vec::new();
                rec.format_into(&mut out);
                prop_assert_eq!(parse_line(&out), Ok(rec));
            }
        }
    }
}
