//! SocketCAN: a raw CAN socket from `socketcan` 4, driven by tokio's `AsyncFd`.
//!
//! Frames are received with our own `recvmsg` (through `nix`, no `unsafe` here) rather than
//! the crate's reader, because the kernel's drop counter (`SO_RXQ_OVFL`) comes in the same
//! ancillary data as the timestamp and the crate does not hand it out.

use std::io::{self, IoSliceMut};
use std::os::fd::AsRawFd;
use std::time::{Duration, SystemTime};

use nix::sys::socket::{ControlMessageOwned, MsgFlags, recvmsg};
use nix::sys::time::TimeSpec;
use socketcan::{
    CanDataFrame, CanErrorFrame, CanFilter, CanFrame, CanRemoteFrame, EmbeddedFrame, ExtendedId,
    Id, Socket, SocketOptions, StandardId,
};
use tokio::io::Interest;
use tokio::io::unix::AsyncFd;

use super::{BusError, FrameSink, FrameSource, Received};
use crate::frame::{
    CAN_EFF_MASK, CAN_ERR_FLAG, CAN_ERR_MASK, CAN_SFF_MASK, CanId, Frame, FrameKind, Timestamp,
};
use crate::spec::validate_interface;

// From linux/can.h: flags in the `can_id` word.
const CAN_EFF_FLAG: u32 = 0x8000_0000;
const CAN_RTR_FLAG: u32 = 0x4000_0000;

/// `sizeof(struct can_frame)`: a classic frame as `read`/`recvmsg` deliver it
/// (`can_id` at 0, `len` at 4, `data` at 8..16).
const CAN_MTU: usize = 16;
/// The socket's receive queue asked for, bytes (the kernel doubles it for its bookkeeping):
/// about 1,400 frames, 3 s of a four-wheel car's inputs. The default (rmem_default, about 300
/// frames) overflowed when the daemon was starved of CPU for 0.6 s (a loaded host running the
/// vcan tests in a qemu VM: 273 input frames lost under a flood of foreign ids). Granted as
/// asked with CAP_NET_ADMIN (SO_RCVBUFFORCE); otherwise capped at `net.core.rmem_max`.
const RECEIVE_BUFFER_BYTES: libc::c_int = 512 * 1024;
const CAN_ID_AT: usize = 0;
const CAN_LEN_AT: usize = 4;
const CAN_DATA_AT: usize = 8;

/// A raw CAN socket bound to one interface.
///
/// Receives carry the kernel's `SO_TIMESTAMPNS` arrival time (the clock
/// candump uses), falling back to the wall clock at receipt if the kernel
/// sends none. Frames this socket sends are not received back by it.
///
/// `SO_RXQ_OVFL` is on: each received frame carries the socket's count of
/// frames the kernel dropped because the receive queue was full (the reader
/// fell behind), and [`FrameSource::rx_dropped`] reports it, as `candump -d`
/// does. A drop becomes known with the next frame received after it.
///
/// Bus-off shows up twice: as an error frame with
/// [`ErrorClass::BUS_OFF`](crate::ErrorClass::BUS_OFF) on receive (when error
/// reception is on) and as [`BusError::TxBufferFull`] on send, because the
/// kernel stops the transmit queue.
#[derive(Debug)]
pub struct CanBus {
    socket: AsyncFd<socketcan::CanSocket>,
    interface: String,
    /// Ancillary data buffer for `recvmsg`, reused: a timestamp and the drop count.
    cmsg: Vec<u8>,
    drops: DropCounter,
}

impl CanBus {
    /// Open a raw CAN socket on `interface` (e.g. `vcan0`) with receive
    /// timestamps and drop counting on, the kernel default filter (all
    /// frames) and error frames off. Must be called inside a tokio runtime.
    ///
    /// Errors: [`BusError::InvalidInterface`] for a name Linux rejects,
    /// [`BusError::CanUnsupported`] where `socket(PF_CAN)` is refused
    /// (checked first, so a kernel without CAN says so instead of "no such
    /// device"), [`BusError::NoSuchDevice`] when the interface is missing.
    pub fn open(interface: &str) -> Result<Self, BusError> {
        validate_interface(interface)?;
        probe_can_support(interface)?;
        let open_error = |e| classify(e, "open CAN socket", interface);
        let socket = socketcan::CanSocket::open(interface).map_err(open_error)?;
        socket.set_nonblocking(true).map_err(open_error)?;
        socket
            .set_recv_timestamp(true)
            .map_err(|e| classify(e, "enable SO_TIMESTAMPNS", interface))?;
        socket
            .set_socket_option_int(libc::SOL_SOCKET, libc::SO_RXQ_OVFL, 1)
            .map_err(|e| classify(e, "enable SO_RXQ_OVFL", interface))?;
        // Without the capability FORCE is refused; the plain request is then capped by the
        // kernel, never refused.
        if socket
            .set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, RECEIVE_BUFFER_BYTES)
            .is_err()
        {
            socket
                .set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUF, RECEIVE_BUFFER_BYTES)
                .map_err(|e| classify(e, "set SO_RCVBUF", interface))?;
        }
        // `register`, the replacement tokio suggests, is `unsafe` (forbidden here) for a promise
        // this type keeps anyway: the socket owns its fd, and `as_raw_fd` always returns it.
        // socketcan's own tokio socket is built the same way.
        #[allow(deprecated)]
        let socket = AsyncFd::new(socket).map_err(open_error)?;
        Ok(Self {
            socket,
            interface: interface.to_owned(),
            cmsg: nix::cmsg_space!(TimeSpec, u32),
            drops: DropCounter::default(),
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
        let socket = self.socket.get_ref();
        let result = if ids.is_empty() {
            socket.set_filter_drop_all()
        } else {
            let filters: Vec<CanFilter> = ids.iter().map(|&id| exact_filter(id)).collect();
            socket.set_filters(&filters)
        };
        result.map_err(|e| classify(e, "set CAN_RAW_FILTER", &self.interface))
    }

    /// Receive every data frame again (the kernel default).
    pub fn accept_all(&self) -> Result<(), BusError> {
        self.socket
            .get_ref()
            .set_filter_accept_all()
            .map_err(|e| classify(e, "set CAN_RAW_FILTER", &self.interface))
    }

    /// Receive SocketCAN error frames (all classes) so they can be counted,
    /// or stop receiving them.
    pub fn set_receive_errors(&self, on: bool) -> Result<(), BusError> {
        let mask = if on { CAN_ERR_MASK } else { 0 };
        self.socket
            .get_ref()
            .set_error_filter(mask)
            .map_err(|e| classify(e, "set CAN_RAW_ERR_FILTER", &self.interface))
    }
}

/// One `recvmsg` on a CAN socket: the frame's bytes and length, its `SO_TIMESTAMPNS`
/// time and its `SO_RXQ_OVFL` count, each if the kernel sent it.
fn receive(
    fd: std::os::fd::RawFd,
    buf: &mut [u8; CAN_MTU],
    cmsg: &mut [u8],
) -> io::Result<(usize, Option<SystemTime>, Option<u32>)> {
    let mut iov = [IoSliceMut::new(buf)];
    let msg = recvmsg::<()>(fd, &mut iov, Some(cmsg), MsgFlags::empty())?;
    let mut time = None;
    let mut drops = None;
    for c in msg.cmsgs()? {
        match c {
            ControlMessageOwned::ScmTimestampns(ts) => time = system_time(ts),
            ControlMessageOwned::RxqOvfl(n) => drops = Some(n),
            _ => {}
        }
    }
    Ok((msg.bytes, time, drops))
}

fn system_time(ts: TimeSpec) -> Option<SystemTime> {
    let secs = u64::try_from(ts.tv_sec()).ok()?;
    let nanos = u32::try_from(ts.tv_nsec()).ok()?;
    SystemTime::UNIX_EPOCH.checked_add(Duration::new(secs, nanos))
}

/// Frames dropped, from the kernel's running count. The kernel sends its count (a `u32`
/// that wraps) only on frames received after a drop; it starts at 0 when the socket opens.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct DropCounter {
    last: u32,
    total: u64,
}

impl DropCounter {
    fn observe(&mut self, kernel_count: u32) {
        self.total += u64::from(kernel_count.wrapping_sub(self.last));
        self.last = kernel_count;
    }
}

impl FrameSource for CanBus {
    async fn recv(&mut self) -> Result<Option<Received>, BusError> {
        let mut buf = [0u8; CAN_MTU];
        let cmsg = &mut self.cmsg;
        // A frame already queued in the kernel is taken at once, whatever tokio's readiness
        // says: after this process was paused (a loaded or virtual machine), the runtime
        // may wake it for a timer before its IO driver has seen the frames that came in the
        // pause, and a receive polled once (the daemon takes what is ready before a tick)
        // would find none, so the tick timed out inputs whose frames were waiting, on time
        // (a live VM run under full CPU load: the accelerometer timed out 50 ms after its
        // last handled frame, with five more of its frames in the queue). The socket is
        // non-blocking: an empty queue is `WouldBlock`, and the wait below takes over.
        let received = match receive(self.socket.get_ref().as_raw_fd(), &mut buf, cmsg) {
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                self.socket
                    .async_io(Interest::READABLE, |s| {
                        receive(s.as_raw_fd(), &mut buf, cmsg.as_mut_slice())
                    })
                    .await
            }
            other => other,
        };
        let (n, time, drops) =
            received.map_err(|e| classify(e, "receive CAN frame", &self.interface))?;
        if let Some(count) = drops {
            self.drops.observe(count);
        }
        let frame = buf
            .get(..n)
            .filter(|b| b.len() == CAN_MTU)
            .ok_or_else(|| invalid("kernel frame is not a classic CAN frame"))
            .and_then(from_raw)?;
        Ok(Some(Received {
            timestamp: Timestamp::from_system_time(time.unwrap_or_else(SystemTime::now)),
            frame,
        }))
    }

    fn rx_dropped(&self) -> u64 {
        self.drops.total
    }
}

impl FrameSink for CanBus {
    async fn send(&mut self, _timestamp: Timestamp, frame: &Frame) -> Result<(), BusError> {
        let raw = to_socketcan(frame)?;
        self.socket
            .async_io(Interest::WRITABLE, |s| s.write_frame(&raw))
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

/// A `struct can_frame` as the kernel delivers it (`CAN_MTU` bytes, native endian).
fn from_raw(raw: &[u8]) -> Result<Frame, BusError> {
    let word = |at: usize| {
        raw.get(at..at + 4)
            .and_then(|b| <[u8; 4]>::try_from(b).ok())
            .map(u32::from_ne_bytes)
    };
    let can_id = word(CAN_ID_AT).ok_or_else(|| invalid("kernel frame too short"))?;
    let len = raw.get(CAN_LEN_AT).copied().unwrap_or(0);
    let data = raw
        .get(CAN_DATA_AT..CAN_DATA_AT + usize::from(len))
        .ok_or_else(|| invalid("kernel frame length above 8"))?;
    let id = if can_id & CAN_EFF_FLAG != 0 {
        CanId::extended(can_id & CAN_EFF_MASK)
    } else {
        u16::try_from(can_id & CAN_SFF_MASK)
            .ok()
            .and_then(CanId::standard)
    };
    if can_id & CAN_ERR_FLAG != 0 {
        Frame::new_error(can_id & CAN_ERR_MASK, data)
            .map_err(|_| invalid("kernel error frame malformed"))
    } else if can_id & CAN_RTR_FLAG != 0 {
        let id = id.ok_or_else(|| invalid("kernel frame id out of range"))?;
        Frame::new_remote(id, len).map_err(|_| invalid("kernel remote DLC above 8"))
    } else {
        let id = id.ok_or_else(|| invalid("kernel frame id out of range"))?;
        Frame::new_data(id, data).map_err(|_| invalid("kernel frame too long"))
    }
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
            assert_eq!(from_raw(&kernel_bytes(&raw)).unwrap(), frame, "{frame:?}");
        }
        // The kernel always sees 8 error detail bytes.
        let short = Frame::new_error(ErrorClass::CONTROLLER, &[0, 4]).unwrap();
        let back = from_raw(&kernel_bytes(&to_socketcan(&short).unwrap())).unwrap();
        assert_eq!(back.data(), &[0, 4, 0, 0, 0, 0, 0, 0]);
        // Not a frame anyone could send.
        let mut bad = kernel_bytes(&to_socketcan(&frames[0]).unwrap());
        bad[CAN_LEN_AT] = 9;
        assert!(from_raw(&bad).is_err());
    }

    /// What `recvmsg` delivers for `frame`: the `can_id` word with socketcan's own flag
    /// encoding, the length and the data, at `struct can_frame`'s offsets.
    fn kernel_bytes(frame: &CanFrame) -> [u8; CAN_MTU] {
        use socketcan::Frame as _;
        let mut b = [0u8; CAN_MTU];
        b[CAN_ID_AT..CAN_ID_AT + 4].copy_from_slice(&frame.id_word().to_ne_bytes());
        b[CAN_LEN_AT] = u8::try_from(frame.dlc()).unwrap();
        let data = frame.data();
        b[CAN_DATA_AT..CAN_DATA_AT + data.len()].copy_from_slice(data);
        b
    }

    #[test]
    fn the_raw_layout_is_the_kernels() {
        assert_eq!(std::mem::size_of::<libc::can_frame>(), CAN_MTU);
        assert_eq!(std::mem::offset_of!(libc::can_frame, can_id), CAN_ID_AT);
        assert_eq!(std::mem::offset_of!(libc::can_frame, can_dlc), CAN_LEN_AT);
        assert_eq!(std::mem::offset_of!(libc::can_frame, data), CAN_DATA_AT);
    }

    #[test]
    fn drops_accumulate_from_the_kernels_wrapping_count() {
        let mut d = DropCounter::default();
        d.observe(3);
        d.observe(3);
        assert_eq!(d.total, 3);
        d.observe(u32::MAX);
        assert_eq!(d.total, u64::from(u32::MAX));
        // The kernel's u32 wraps; the total does not.
        d.observe(4);
        assert_eq!(d.total, u64::from(u32::MAX) + 5);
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
