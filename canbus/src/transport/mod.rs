//! Async transports behind one small seam.
//!
//! Code that moves frames (the daemon's loop, the simulator) is generic over
//! [`FrameSource`] and [`FrameSink`], so the same code runs on SocketCAN
//! ([`CanBus`]), on candump logs from files or pipes ([`LogSource`],
//! [`LogSink`]) and, in tests, on an in-memory [`ChannelBus`].
//!
//! Bus faults come back as [`BusError`]s; [`BusError::is_retryable`] tells a
//! caller which ones to back off and retry (full transmit queue, interface
//! down) rather than give up on.

use std::future::Future;
use std::io;
use std::path::PathBuf;

use crate::candump::CandumpError;
use crate::frame::{Frame, Timestamp};
use crate::spec::InterfaceError;

mod can;
mod channel;
mod log;
mod open;

pub use can::CanBus;
pub use channel::{ChannelBus, ChannelSink, ChannelSource, channel};
pub use log::{LogSink, LogSource, MAX_LOG_LINE};
pub use open::{
    BusSink, BusSource, DynBufRead, DynWrite, SinkOptions, SourceOptions, open_sink, open_source,
};

/// A frame and when it was received (or logged).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Received {
    /// Kernel receive time, log timestamp, or the sender's time on a channel.
    pub timestamp: Timestamp,
    /// The frame; may be an error frame when error reception is on.
    pub frame: Frame,
}

/// Something frames come out of.
pub trait FrameSource {
    /// The next frame, `Ok(None)` at the end of the stream (end of a log,
    /// all channel senders gone). A live bus never ends.
    fn recv(&mut self) -> impl Future<Output = Result<Option<Received>, BusError>> + Send;

    /// Frames the kernel dropped before this source could read them (its socket's receive
    /// queue was full), since it was opened; as far as known by the last receive. 0 where
    /// nothing can be lost unseen (a log, a channel).
    fn rx_dropped(&self) -> u64 {
        0
    }

    /// Well-formed log lines skipped because their interface column was not one the source
    /// was told to read; 0 for a bus.
    fn other_interface(&self) -> u64 {
        0
    }
}

/// Something frames go into.
pub trait FrameSink {
    /// Send one frame. `timestamp` is what a log records; a live bus ignores
    /// it (the kernel stamps frames itself).
    fn send(
        &mut self,
        timestamp: Timestamp,
        frame: &Frame,
    ) -> impl Future<Output = Result<(), BusError>> + Send;

    /// Push buffered output out (a no-op on a live bus and a channel).
    fn flush(&mut self) -> impl Future<Output = Result<(), BusError>> + Send;
}

/// A transport failure.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BusError {
    /// `socket(PF_CAN)` failed with EAFNOSUPPORT.
    #[error(
        "SocketCAN is not available (socket(PF_CAN): address family not supported): the kernel \
         lacks CAN support, or a sandbox such as RestrictAddressFamilies= excludes AF_CAN"
    )]
    CanUnsupported,
    /// No interface of that name (ENODEV), or it was unregistered.
    #[error("no such CAN interface {interface:?}")]
    NoSuchDevice {
        /// The interface name.
        interface: String,
    },
    /// The name can never be a Linux interface.
    #[error("invalid interface name: {0}")]
    InvalidInterface(#[from] InterfaceError),
    /// The interface is down (ENETDOWN). Retryable: it may come back up.
    #[error("CAN interface is down (ENETDOWN)")]
    InterfaceDown,
    /// The transmit queue is full (ENOBUFS/EAGAIN), e.g. an overloaded bus,
    /// no other node acknowledging, or a bus-off controller. Retryable.
    #[error("CAN transmit queue full (ENOBUFS): bus overloaded, unacknowledged or bus-off")]
    TxBufferFull,
    /// A log line that is not a candump line.
    #[error("line {line}: {source}")]
    Malformed {
        /// 1-based line number in the log.
        line: u64,
        /// Why the line was rejected.
        source: CandumpError,
    },
    /// A log file could not be opened or created.
    #[error("cannot open log {path:?}: {source}")]
    OpenLog {
        /// The path.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// The other end of a channel is gone.
    #[error("channel closed: the receiving side is gone")]
    Closed,
    /// Any other I/O failure, with what was being done.
    #[error("{op}: {source}")]
    Io {
        /// The operation, e.g. `"read log"`.
        op: &'static str,
        /// The OS error.
        source: io::Error,
    },
}

impl BusError {
    /// True for faults worth retrying with backoff on the same transport:
    /// a full transmit queue and an interface that is down. A caller must
    /// back off: ENOBUFS comes back at once, so a tight retry loop spins.
    pub fn is_retryable(&self) -> bool {
        matches!(self, Self::TxBufferFull | Self::InterfaceDown)
    }

    /// True when writing failed because the reader went away (EPIPE: a pipe or FIFO whose
    /// read end is closed, as after `| head`). Nothing will read further output, so a
    /// writer may stop quietly, as candump does.
    pub fn is_output_closed(&self) -> bool {
        matches!(self, Self::Io { source, .. } if source.kind() == io::ErrorKind::BrokenPipe)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retryable_errors() {
        assert!(BusError::TxBufferFull.is_retryable());
        assert!(BusError::InterfaceDown.is_retryable());
        assert!(!BusError::CanUnsupported.is_retryable());
        assert!(!BusError::Closed.is_retryable());
        assert!(
            !BusError::Malformed {
                line: 1,
                source: CandumpError::Empty
            }
            .is_retryable()
        );
        let e = BusError::Malformed {
            line: 7,
            source: CandumpError::DataNotHex,
        };
        assert_eq!(e.to_string(), "line 7: data is not hexadecimal");
    }

    #[test]
    fn a_broken_pipe_is_a_closed_output() {
        let io = |kind| BusError::Io {
            op: "write log",
            source: io::Error::from(kind),
        };
        assert!(io(io::ErrorKind::BrokenPipe).is_output_closed());
        assert!(!io(io::ErrorKind::PermissionDenied).is_output_closed());
        assert!(!BusError::Closed.is_output_closed());
    }
}
