//! The transport seam of estimatord: what a CAN frame is, how it is written
//! in a `candump -L` log, and how frames move in and out of the daemon and
//! the simulator. Both depend on this crate, never on each other.
//!
//! The pure core (always compiled, no async runtime) is [`Frame`] and
//! [`Timestamp`], the zero-allocation candump line parser and formatter in
//! [`candump`], [`BusSpec`] (`can:IFACE`, `log:PATH`, `log:-`), and [`FileId`], which
//! tells a program that an output it is about to truncate is one of its inputs.
//!
//! # Features
//!
//! - `tokio` (default): the async transports in [`transport`]: the
//!   [`FrameSource`](transport::FrameSource)/[`FrameSink`](transport::FrameSink)
//!   seam, SocketCAN ([`CanBus`](transport::CanBus), via `socketcan` 4),
//!   candump logs on files or pipes ([`LogSource`](transport::LogSource),
//!   [`LogSink`](transport::LogSink)) and an in-memory
//!   [`ChannelBus`](transport::ChannelBus) for tests.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

pub mod candump;
pub mod file_id;
mod frame;
pub mod spec;
#[cfg(feature = "tokio")]
pub mod transport;

pub use candump::{
    CandumpError, LineFormatter, LogRecord, format_frame, format_line, parse_frame, parse_line,
};
pub use file_id::{FileId, first_overlap};
pub use frame::{
    CAN_EFF_MASK, CAN_ERR_FLAG, CAN_ERR_MASK, CAN_MAX_DLEN, CAN_SFF_MASK, CanId, ErrorClass, Frame,
    FrameError, FrameKind, Timestamp,
};
pub use spec::{BusSpec, BusSpecError, InterfaceError, LogPath, validate_interface};
