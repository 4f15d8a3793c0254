//! Typed errors of the codec. Every one of them comes from outside data, so none panics.

use std::path::PathBuf;

/// The DBC text could not be turned into a [`crate::Database`].
#[derive(Debug, thiserror::Error)]
pub enum DbcError {
    #[error("cannot read DBC file {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Syntax error reported by `can-dbc` (its message names the line and column).
    #[error("DBC syntax error: {detail}")]
    Syntax { detail: String },
    #[error("message {message} ({id:#x}): declared size {size} bytes is more than 64")]
    MessageTooLong { message: String, id: u32, size: u64 },
    #[error("message id {id:#x} is defined twice ({first} and {second})")]
    DuplicateMessageId {
        id: u32,
        first: String,
        second: String,
    },
    #[error("signal {signal} in message {message}: {reason}")]
    InvalidSignal {
        message: String,
        signal: String,
        reason: String,
    },
}

/// A signal could not be decoded from a frame.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum DecodeError {
    #[error("frame carries {found} data bytes, the signal needs {needed}")]
    ShortData { needed: usize, found: usize },
    #[error("signal not available (SNA raw value)")]
    NotAvailable,
    #[error("value {value} outside the DBC range [{min}, {max}]")]
    OutOfRange { value: f64, min: f64, max: f64 },
    #[error("decoded floating-point value is not finite")]
    NotFinite,
    #[error("multiplexed signal is not present in this frame")]
    MuxInactive,
}

/// A value could not be encoded into a frame.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum EncodeError {
    #[error("buffer has {found} bytes, the signal needs {needed}")]
    ShortData { needed: usize, found: usize },
    #[error("value is NaN or infinite")]
    NotFinite,
    #[error("value {value} outside the encodable range [{min}, {max}]")]
    OutOfRange { value: f64, min: f64, max: f64 },
    #[error("raw value {raw:#x} does not fit in {bits} bits")]
    RawTooWide { raw: u64, bits: u8 },
    #[error("the signal declares no \"signal not available\" value")]
    NoNotAvailableValue,
    #[error("value {value} would encode to the \"signal not available\" raw value")]
    WouldBeNotAvailable { value: f64 },
}

/// A frame's length does not match its message's DLC.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DlcError {
    #[error("wrong DLC: expected {expected} data bytes, found {found}")]
    WrongDlc { expected: usize, found: usize },
}

/// End-to-end protection failed on a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum E2eError {
    #[error("frame carries {found} data bytes, E2E needs {needed}")]
    ShortData { needed: usize, found: usize },
    /// Up to 16 bits wide (AUTOSAR profile 5, Hyundai CAN-FD); 8 or 4 for the others.
    #[error("bad checksum: expected {expected:#04x}, found {found:#04x}")]
    BadChecksum { expected: u16, found: u16 },
    #[error("message has no alive counter / checksum configured")]
    NotProtected,
    /// More than CAN FD's 64 data bytes.
    #[error("frame carries {found} data bytes, more than CAN FD's 64")]
    TooLong { found: usize },
}

/// The signals named for E2E protection cannot serve as counter and checksum.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum E2eConfigError {
    #[error("message {message} has no signal named {signal}")]
    NoSuchSignal { message: String, signal: String },
    #[error("checksum signal {signal} must be 8 bits in a single byte")]
    ChecksumNotOneByte { signal: String },
    #[error("alive counter signal {signal} must be 1..=8 bits wide, is {bits}")]
    CounterWidth { signal: String, bits: u8 },
    #[error("alive counter {counter} overlaps checksum byte {checksum}")]
    Overlap { counter: String, checksum: String },
    #[error("checksum signal {signal} does not fit profile {profile}: {reason}")]
    ChecksumPlacement {
        signal: String,
        profile: &'static str,
        reason: String,
    },
    #[error(
        "alive counter signal {signal} must be {expected} bits wide for profile {profile}, is {bits}"
    )]
    ProfileCounterWidth {
        signal: String,
        profile: &'static str,
        bits: u8,
        expected: u8,
    },
    #[error("profile {profile} needs an alive counter signal")]
    CounterRequired { profile: &'static str },
    #[error("the two signals of {signal} share a bit")]
    SplitOverlap { signal: String },
}
