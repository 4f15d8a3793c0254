//! SocketCAN through `socketcan` 4's tokio socket.

use std::io;
use std::time::SystemTime;

use socketcan::tokio::CanSocket;
use socketcan::{
    CanDataFrame, CanErrorFrame, CanFilter, CanFrame, CanRemoteFrame, EmbeddedFrame, ExtendedId,
    Id, SocketOptions, StandardId,
};

use super::{BusError, FrameSink, FrameSource, Received};
use crate::frame::{CAN_EFF_MASK, CAN_ERR_MASK, CAN_SFF_MASK, CanId, Frame, FrameKind, Timestamp};
use crate::spec::validate_interface;

// From linux/can.h: flags in the `can_id` word.
const CAN_EFF_FLAG: u32 = 0x8000_0000;
const CAN_RTR_FLAG: u32 = 0x4000_0000;

/// A raw CAN socket bound to one interface.
///
/// Receives carry the kernel's `SO_TIMESTAMPNS` arrival time (the clock
/// candump uses), falling back to the wall clock at receipt if the kernel
/// sends none. Frames this socket sends are not received back by it.
///
/// Bus-off shows up twice: as an error frame with
/// [`ErrorClass::BUS_OFF`](crate::ErrorClass::BUS_OFF) on receive (when error
/// reception is on) and as [`BusError::TxBufferFull`] on send, because the
/// kernel stops the transmit queue.
#[derive(Debug)]
pub struct CanBus {
    socket: CanSocket,
    interface: String,
}

impl CanBus {
    /// Open a raw CAN socket on `interface` (e.g. `vcan0`) with receive
    /// timestamps on, the kernel default filter (all frames) and error
    /// frames off. Must be called inside a tokio runtime.
    ///
    /// Errors: [`BusError::InvalidInterface`] for a name Linux rejects,
    /// [`BusError::CanUnsupported`] where `socket(PF_CAN)` is refused
    /// (checked first, so a kernel without CAN says so instead of "no such
    /// device"), [`BusError::NoSuchDevice`] when the interface is missing.
    pub fn open(interface: &str) -> Result<Self, BusError> {
        validate_interface(interface)?;
        probe_can_support(interface)?;
        let socket =
            CanSocket::open(interface).map_err(|e| classify(e, "open CAN socket", interface))?;
        socket
            .set_recv_timestamp(true)
            .map_err(|e| classify(e, "enable SO_TIMESTAMPNS", interface))?;
        Ok(Self {
            socket,
            interface: interface.to_owned(),
        })
    }

    /// The interface this socket is bound to.
    pub fn interface(&self) -> &str {
        &self.interface
    }

    /// Let the kernel deliver only data frames with exactly these ids
    /// (format included). An empty list drops every data frame, which is
    /// what a send-only socket wants. Error frames are governed separately
    /// by [`set_receive_errors`](Self::set_receive_errors). At most 512 ids
    /// (`CAN_RAW_FILTER_MAX`).
    pub fn set_filters(&self, ids: &[CanId]) -> Result<(), BusError> {
        let result = if ids.is_empty() {
            self.socket.set_filter_drop_all()
        } else {
            let filters: Vec<CanFilter> = ids.iter().map(|&id| exact_filter(id)).collect();
            self.socket.set_filters(&filters)
        };
        result.map_err(|e| classify(e, "set CAN_RAW_FILTER", &self.interface))
    }

    /// Receive every data frame again (the kernel default).
    pub fn accept_all(&self) -> Result<(), BusError> {
        self.socket
            .set_filter_accept_all()
            .map_err(|e| classify(e, "set CAN_RAW_FILTER", &self.interface))
    }

    /// Receive SocketCAN error frames (all classes) so they can be counted,
    /// or stop receiving them.
    pub fn set_receive_errors(&self, on: bool) -> Result<(), BusError> {
        let mask = if on { CAN_ERR_MASK } else { 0 };
        self.socket
            .set_error_filter(mask)
            .map_err(|e| classify(e, "set CAN_RAW_ERR_FILTER", &self.interface))
    }
}

impl FrameSource for CanBus {
    async fn recv(&mut self) -> Result<Option<Received>, BusError> {
        let (raw, stamps) = self
            .socket
            .read_frame_with_timestamps()
            .await
            .map_err(|e| classify(e, "receive CAN frame", &self.interface))?;
        let time = stamps.socket.unwrap_or_else(SystemTime::now);
        let frame = from_socketcan(&raw)?;
        Ok(Some(Received {
            timestamp: Timestamp::from_system_time(time),
            frame,
        }))
    }
}

impl FrameSink for CanBus {
    async fn send(&mut self, _timestamp: Timestamp, frame: &Frame) -> Result<(), BusError> {
        let raw = to_socketcan(frame)?;
        self.socket
            .write_frame(raw)
            .await
            .map_err(|e| classify(e, "send CAN frame", &self.interface))
    }

    async fn flush(&mut self) -> Result<(), BusError> {
        Ok(())
    }
}

/// A filter matching one id in one format, data frames only.
fn exact_filter(id: CanId) -> CanFilter {
    if id.is_extended() {
        CanFilter::new(
            id.raw() | CAN_EFF_FLAG,
            CAN_EFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG,
        )
    } else {
        CanFilter::new(id.raw(), CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG)
    }
}

/// Open and drop a raw CAN socket bound to all interfaces: the one check
/// that tells "no CAN in this kernel/sandbox" from "no such interface".
fn probe_can_support(interface: &str) -> Result<(), BusError> {
    match <socketcan::CanSocket as socketcan::Socket>::open_iface(0) {
        Ok(_) => Ok(()),
        Err(e) => Err(classify(e, "open CAN socket", interface)),
    }
}

/// Map an OS error to the typed faults callers act on.
fn classify(err: io::Error, op: &'static str, interface: &str) -> BusError {
    match err.raw_os_error() {
        Some(libc::EAFNOSUPPORT) => BusError::CanUnsupported,
        Some(libc::ENODEV | libc::ENXIO) => BusError::NoSuchDevice {
            interface: interface.to_owned(),
        },
        Some(libc::ENETDOWN) => BusError::InterfaceDown,
        Some(libc::ENOBUFS | libc::EAGAIN) => BusError::TxBufferFull,
        _ => BusError::Io { op, source: err },
    }
}

fn hal_id(id: CanId) -> Option<Id> {
    if id.is_extended() {
        ExtendedId::new(id.raw()).map(Id::Extended)
    } else {
        u16::try_from(id.raw())
            .ok()
            .and_then(StandardId::new)
            .map(Id::Standard)
    }
}

fn invalid(what: &'static str) -> BusError {
    BusError::Io {
        op: "convert CAN frame",
        source: io::Error::new(io::ErrorKind::InvalidData, what),
    }
}

fn to_socketcan(frame: &Frame) -> Result<CanFrame, BusError> {
    match (frame.kind(), frame.can_id().and_then(hal_id)) {
        (FrameKind::Data, Some(id)) => CanDataFrame::new(id, frame.data())
            .map(CanFrame::Data)
            .ok_or_else(|| invalid("data frame not representable")),
        (FrameKind::Remote, Some(id)) => CanRemoteFrame::new_remote(id, frame.len())
            .map(CanFrame::Remote)
            .ok_or_else(|| invalid("remote frame not representable")),
        (FrameKind::Error, _) => CanErrorFrame::new_error(frame.id(), frame.data())
            .map(CanFrame::Error)
            .map_err(|_| invalid("error frame not representable")),
        (FrameKind::Data | FrameKind::Remote, None) => Err(invalid("frame id out of range")),
    }
}

fn from_hal_id(id: Id) -> Option<CanId> {
    match id {
        Id::Standard(id) => CanId::standard(id.as_raw()),
        Id::Extended(id) => CanId::extended(id.as_raw()),
    }
}

fn from_socketcan(raw: &CanFrame) -> Result<Frame, BusError> {
    let frame = match raw {
        CanFrame::Data(f) => from_hal_id(f.id())
            .ok_or_else(|| invalid("kernel frame id out of range"))
            .and_then(|id| {
                Frame::new_data(id, f.data()).map_err(|_| invalid("kernel frame too long"))
            })?,
        CanFrame::Remote(f) => from_hal_id(f.id())
            .ok_or_else(|| invalid("kernel frame id out of range"))
            .and_then(|id| {
                let dlc = u8::try_from(f.dlc()).unwrap_or(u8::MAX);
                Frame::new_remote(id, dlc).map_err(|_| invalid("kernel remote DLC above 8"))
            })?,
        CanFrame::Error(f) => Frame::new_error(f.error_bits(), f.data())
            .map_err(|_| invalid("kernel error frame malformed"))?,
    };
    Ok(frame)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::ErrorClass;
    use crate::spec::InterfaceError;

    #[test]
    fn frames_convert_both_ways() {
        let frames = [
            Frame::standard(0x1A0, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
            Frame::standard(0x7FF, &[]).unwrap(),
            Frame::extended(0x123, &[0xAA]).unwrap(),
            Frame::extended(0x1FFF_FFFF, &[1, 2]).unwrap(),
            Frame::new_remote(CanId::standard(0x10).unwrap(), 4).unwrap(),
            Frame::new_remote(CanId::extended(0x10).unwrap(), 0).unwrap(),
            Frame::new_error(ErrorClass::BUS_OFF, &[0; 8]).unwrap(),
        ];
        for frame in frames {
            let raw = to_socketcan(&frame).unwrap();
            assert_eq!(from_socketcan(&raw).unwrap(), frame, "{frame:?}");
        }
        // The kernel always sees 8 error detail bytes.
        let short = Frame::new_error(ErrorClass::CONTROLLER, &[0, 4]).unwrap();
        let back = from_socketcan(&to_socketcan(&short).unwrap()).unwrap();
        assert_eq!(back.data(), &[0, 4, 0, 0, 0, 0, 0, 0]);
    }

    #[test]
    fn filters_match_one_id_and_format() {
        let std_filter = exact_filter(CanId::standard(0x1A0).unwrap());
        let ext_filter = exact_filter(CanId::extended(0x1A0).unwrap());
        assert_ne!(std_filter, ext_filter);
        assert_eq!(
            std_filter,
            CanFilter::new(0x1A0, CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG)
        );
        assert_eq!(
            ext_filter,
            CanFilter::new(
                0x1A0 | CAN_EFF_FLAG,
                CAN_EFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG
            )
        );
    }

    #[test]
    fn os_errors_are_typed() {
        let e = |code| io::Error::from_raw_os_error(code);
        assert!(matches!(
            classify(e(libc::EAFNOSUPPORT), "x", "vcan0"),
            BusError::CanUnsupported
        ));
        assert!(matches!(
            classify(e(libc::ENODEV), "x", "vcan0"),
            BusError::NoSuchDevice { interface } if interface == "vcan0"
        ));
        assert!(matches!(
            classify(e(libc::ENETDOWN), "x", "vcan0"),
            BusError::InterfaceDown
        ));
        for code in [libc::ENOBUFS, libc::EAGAIN] {
            let err = classify(e(code), "x", "vcan0");
            assert!(matches!(err, BusError::TxBufferFull));
            assert!(err.is_retryable());
        }
        assert!(matches!(
            classify(e(libc::EPERM), "x", "vcan0"),
            BusError::Io { op: "x", .. }
        ));
    }

    #[tokio::test]
    async fn invalid_interface_is_rejected_before_any_syscall() {
        assert!(matches!(
            CanBus::open("this-name-is-too-long"),
            Err(BusError::InvalidInterface(InterfaceError::TooLong {
                len: 21
            }))
        ));
        assert!(matches!(
            CanBus::open("a/b"),
            Err(BusError::InvalidInterface(InterfaceError::BadCharacter))
        ));
    }

    /// Opening `vcan0` gives a typed result on any kernel. The expected
    /// outcome is derived independently of `CanBus`: from a raw probe socket
    /// and from sysfs.
    #[tokio::test]
    async fn open_vcan0_is_ok_or_a_typed_error() {
        let probe = <socketcan::CanSocket as socketcan::Socket>::open_iface(0);
        let kernel_has_can = match &probe {
            Ok(_) => true,
            Err(e) if e.raw_os_error() == Some(libc::EAFNOSUPPORT) => false,
            Err(e) => panic!("unexpected probe error {e}"),
        };
        let vcan0_exists = std::path::Path::new("/sys/class/net/vcan0").exists();
        match (kernel_has_can, vcan0_exists, CanBus::open("vcan0")) {
            (false, _, Err(BusError::CanUnsupported)) => {}
            (true, false, Err(BusError::NoSuchDevice { interface })) => {
                assert_eq!(interface, "vcan0");
            }
            (true, true, Ok(bus)) => {
                assert_eq!(bus.interface(), "vcan0");
                bus.set_filters(&[CanId::standard(0x1A0).unwrap()]).unwrap();
                bus.set_filters(&[]).unwrap();
                bus.set_receive_errors(true).unwrap();
                bus.accept_all().unwrap();
            }
            (can, exists, other) => {
                panic!("kernel CAN {can}, vcan0 present {exists}: unexpected {other:?}")
            }
        }
    }
}
