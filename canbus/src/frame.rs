//! Classic CAN frames, identifiers and receive timestamps.
//!
//! The fields are private so every `Frame` upholds its invariants: the id
//! fits its format, `len <= 8`, and bytes past `len` are zero (so two frames
//! with the same payload compare equal however they were built).

use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Largest standard (11-bit) identifier.
pub const CAN_SFF_MASK: u32 = 0x0000_07FF;
/// Largest extended (29-bit) identifier.
pub const CAN_EFF_MASK: u32 = 0x1FFF_FFFF;
/// SocketCAN's error-frame flag in the `can_id` word (candump prints it in the id).
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// Error-class bits of an error frame's `can_id` (same width as an extended id).
pub const CAN_ERR_MASK: u32 = 0x1FFF_FFFF;
/// Largest classic CAN payload, in bytes.
pub const CAN_MAX_DLEN: usize = 8;

/// Why a frame could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Standard id above 0x7FF or extended id above 0x1FFFFFFF.
    #[error("CAN id {id:#X} does not fit a {} identifier", if *extended { "29-bit extended" } else { "11-bit standard" })]
    IdOutOfRange {
        /// The rejected id.
        id: u32,
        /// Whether an extended id was asked for.
        extended: bool,
    },
    /// More than 8 data bytes (or a remote DLC above 8).
    #[error("classic CAN carries at most 8 data bytes, got {len}")]
    TooLong {
        /// The rejected length.
        len: usize,
    },
    /// Error-class bits outside `CAN_ERR_MASK`.
    #[error("error class {class:#X} has bits outside CAN_ERR_MASK")]
    ErrorClassOutOfRange {
        /// The rejected class word.
        class: u32,
    },
}

/// A CAN identifier with its format (standard 11-bit or extended 29-bit).
///
/// The format is part of the identity: `0x123` standard and `0x123` extended
/// are different frames on the bus, and candump writes them differently
/// (`123#` vs `00000123#`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CanId {
    raw: u32,
    extended: bool,
}

impl CanId {
    /// A standard id, `None` above 0x7FF.
    pub const fn standard(id: u16) -> Option<Self> {
        if id as u32 <= CAN_SFF_MASK {
            Some(Self {
                raw: id as u32,
                extended: false,
            })
        } else {
            None
        }
    }

    /// An extended id, `None` above 0x1FFFFFFF.
    pub const fn extended(id: u32) -> Option<Self> {
        if id <= CAN_EFF_MASK {
            Some(Self {
                raw: id,
                extended: true,
            })
        } else {
            None
        }
    }

    /// Either format, chosen by the caller.
    pub fn new(id: u32, extended: bool) -> Result<Self, FrameError> {
        let limit = if extended { CAN_EFF_MASK } else { CAN_SFF_MASK };
        if id <= limit {
            Ok(Self { raw: id, extended })
        } else {
            Err(FrameError::IdOutOfRange { id, extended })
        }
    }

    /// The numeric id without format flags.
    pub const fn raw(self) -> u32 {
        self.raw
    }

    /// True for a 29-bit id.
    pub const fn is_extended(self) -> bool {
        self.extended
    }
}

/// What a classic CAN frame carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameKind {
    /// A data frame: `len` payload bytes.
    Data,
    /// A remote transmission request: `len` is the requested DLC, no payload.
    Remote,
    /// A SocketCAN error frame: the id holds the error class
    /// ([`ErrorClass`]), the payload holds the error details.
    Error,
}

/// Error-class bits of an error frame (`linux/can/error.h`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ErrorClass(pub u32);

impl ErrorClass {
    /// TX timeout (by netdevice driver).
    pub const TX_TIMEOUT: u32 = 0x0000_0001;
    /// Lost arbitration; data\[0\] holds the bit.
    pub const LOST_ARBITRATION: u32 = 0x0000_0002;
    /// Controller problems; data\[1\] holds the details (warning, passive, overflow).
    pub const CONTROLLER: u32 = 0x0000_0004;
    /// Protocol violations; data\[2..4\].
    pub const PROTOCOL: u32 = 0x0000_0008;
    /// Transceiver status; data\[4\].
    pub const TRANSCEIVER: u32 = 0x0000_0010;
    /// No acknowledge on transmission.
    pub const NO_ACK: u32 = 0x0000_0020;
    /// Bus off.
    pub const BUS_OFF: u32 = 0x0000_0040;
    /// Bus error (may flood).
    pub const BUS_ERROR: u32 = 0x0000_0080;
    /// Controller restarted after bus-off.
    pub const RESTARTED: u32 = 0x0000_0100;
    /// TX/RX error counters in data\[6..8\].
    pub const COUNTERS: u32 = 0x0000_0200;

    /// True if every bit of `bits` is set.
    pub const fn contains(self, bits: u32) -> bool {
        self.0 & bits == bits
    }

    /// The controller went bus-off.
    pub const fn is_bus_off(self) -> bool {
        self.contains(Self::BUS_OFF)
    }
}

/// One classic CAN frame (no CAN FD).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Frame {
    id: u32,
    extended: bool,
    kind: FrameKind,
    len: u8,
    data: [u8; CAN_MAX_DLEN],
}

impl Frame {
    /// A data frame with `data.len() <= 8` bytes.
    pub fn new_data(id: CanId, data: &[u8]) -> Result<Self, FrameError> {
        let (len, bytes) = pad(data)?;
        Ok(Self {
            id: id.raw,
            extended: id.extended,
            kind: FrameKind::Data,
            len,
            data: bytes,
        })
    }

    /// A data frame of the first `len` (at most 8) bytes of `data`; the bytes after them are
    /// cleared. The same frame as [`Self::new_data`] on `&data[..len]`, without the copy
    /// through a slice, for codecs that build payloads in an 8-byte buffer.
    #[inline]
    pub fn from_padded(
        id: CanId,
        data: [u8; CAN_MAX_DLEN],
        len: usize,
    ) -> Result<Self, FrameError> {
        if len > CAN_MAX_DLEN {
            return Err(FrameError::TooLong { len });
        }
        let keep = u64::MAX
            .checked_shr(8 * (CAN_MAX_DLEN - len) as u32)
            .unwrap_or(0);
        Ok(Self {
            id: id.raw,
            extended: id.extended,
            kind: FrameKind::Data,
            len: len as u8,
            data: (u64::from_le_bytes(data) & keep).to_le_bytes(),
        })
    }

    /// A standard-id data frame (convenience for tests and codecs).
    pub fn standard(id: u16, data: &[u8]) -> Result<Self, FrameError> {
        let id = CanId::standard(id).ok_or(FrameError::IdOutOfRange {
            id: u32::from(id),
            extended: false,
        })?;
        Self::new_data(id, data)
    }

    /// An extended-id data frame.
    pub fn extended(id: u32, data: &[u8]) -> Result<Self, FrameError> {
        let id = CanId::extended(id).ok_or(FrameError::IdOutOfRange { id, extended: true })?;
        Self::new_data(id, data)
    }

    /// A remote frame requesting `dlc <= 8` bytes.
    pub fn new_remote(id: CanId, dlc: u8) -> Result<Self, FrameError> {
        if usize::from(dlc) > CAN_MAX_DLEN {
            return Err(FrameError::TooLong {
                len: usize::from(dlc),
            });
        }
        Ok(Self {
            id: id.raw,
            extended: id.extended,
            kind: FrameKind::Remote,
            len: dlc,
            data: [0; CAN_MAX_DLEN],
        })
    }

    /// An error frame with class bits `class` (without `CAN_ERR_FLAG`) and up
    /// to 8 detail bytes. The kernel always sends 8.
    pub fn new_error(class: u32, data: &[u8]) -> Result<Self, FrameError> {
        if class > CAN_ERR_MASK {
            return Err(FrameError::ErrorClassOutOfRange { class });
        }
        let (len, bytes) = pad(data)?;
        Ok(Self {
            id: class,
            // Error frames have no format; candump writes them 8 digits wide
            // because of the flag, not because they are extended.
            extended: false,
            kind: FrameKind::Error,
            len,
            data: bytes,
        })
    }

    /// The numeric id (for an error frame: the class bits, without the flag).
    pub const fn id(&self) -> u32 {
        self.id
    }

    /// The id with its format; `None` for an error frame, which has no id.
    pub const fn can_id(&self) -> Option<CanId> {
        match self.kind {
            FrameKind::Error => None,
            FrameKind::Data | FrameKind::Remote => Some(CanId {
                raw: self.id,
                extended: self.extended,
            }),
        }
    }

    /// True for a 29-bit id (always false for error frames).
    pub const fn is_extended(&self) -> bool {
        self.extended
    }

    /// Data, remote or error.
    pub const fn kind(&self) -> FrameKind {
        self.kind
    }

    /// True for a data frame.
    pub const fn is_data(&self) -> bool {
        matches!(self.kind, FrameKind::Data)
    }

    /// True for an error frame.
    pub const fn is_error(&self) -> bool {
        matches!(self.kind, FrameKind::Error)
    }

    /// The DLC: payload length, or requested length for a remote frame.
    pub const fn len(&self) -> usize {
        self.len as usize
    }

    /// True when the DLC is zero.
    pub const fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The payload (empty for a remote frame).
    pub fn data(&self) -> &[u8] {
        match self.kind {
            FrameKind::Remote => &[],
            FrameKind::Data | FrameKind::Error => {
                self.data.get(..usize::from(self.len)).unwrap_or(&[])
            }
        }
    }

    /// All 8 payload bytes, zero past `len`.
    pub const fn data_padded(&self) -> &[u8; CAN_MAX_DLEN] {
        &self.data
    }

    /// The error class of an error frame.
    pub const fn error_class(&self) -> Option<ErrorClass> {
        match self.kind {
            FrameKind::Error => Some(ErrorClass(self.id)),
            FrameKind::Data | FrameKind::Remote => None,
        }
    }
}

fn pad(data: &[u8]) -> Result<(u8, [u8; CAN_MAX_DLEN]), FrameError> {
    let mut bytes = [0u8; CAN_MAX_DLEN];
    let dst = bytes
        .get_mut(..data.len())
        .ok_or(FrameError::TooLong { len: data.len() })?;
    dst.copy_from_slice(data);
    // data.len() <= 8 here, so the cast is lossless.
    Ok((data.len() as u8, bytes))
}

/// A point in time, in whole microseconds since the Unix epoch.
///
/// Microseconds because that is what candump logs and SocketCAN's
/// `SO_TIMESTAMP` carry; integer so replay is exact and deterministic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Timestamp {
    micros: u64,
}

impl Timestamp {
    /// From microseconds since the epoch.
    pub const fn from_micros(micros: u64) -> Self {
        Self { micros }
    }

    /// Microseconds since the epoch.
    pub const fn as_micros(self) -> u64 {
        self.micros
    }

    /// From a wall-clock time; times before the epoch clamp to 0 and times
    /// past year ~586 000 clamp to `u64::MAX` µs.
    pub fn from_system_time(time: SystemTime) -> Self {
        let micros = time
            .duration_since(UNIX_EPOCH)
            .map(|d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX))
            .unwrap_or(0);
        Self { micros }
    }

    /// The wall clock now.
    pub fn now() -> Self {
        Self::from_system_time(SystemTime::now())
    }

    /// Elapsed time since `earlier`, `None` if `earlier` is later.
    pub fn checked_duration_since(self, earlier: Self) -> Option<Duration> {
        self.micros
            .checked_sub(earlier.micros)
            .map(Duration::from_micros)
    }

    /// Signed seconds from `earlier` to `self` (negative if time went back),
    /// e.g. an observer step `dt_s`.
    pub fn seconds_since(self, earlier: Self) -> f64 {
        let delta_us = i128::from(self.micros) - i128::from(earlier.micros);
        delta_us as f64 * 1e-6
    }

    /// `self + micros`, saturating.
    pub const fn saturating_add_micros(self, micros: u64) -> Self {
        Self {
            micros: self.micros.saturating_add(micros),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_padded_is_new_data_on_the_prefix() {
        let id = CanId::standard(0x123).unwrap();
        let data = [1, 2, 3, 4, 5, 6, 7, 8];
        for len in 0..=8 {
            assert_eq!(
                Frame::from_padded(id, data, len),
                Frame::new_data(id, &data[..len]),
                "{len}"
            );
        }
        assert_eq!(
            Frame::from_padded(id, data, 9),
            Err(FrameError::TooLong { len: 9 })
        );
    }

    #[test]
    fn data_is_len_bytes_and_padding_is_zero() {
        let f = Frame::standard(0x1A0, &[1, 2, 3]).unwrap();
        assert_eq!(f.data(), &[1, 2, 3]);
        assert_eq!(f.data_padded(), &[1, 2, 3, 0, 0, 0, 0, 0]);
        assert_eq!(f.len(), 3);
        assert_eq!(f.can_id(), CanId::standard(0x1A0));
    }

    #[test]
    fn ids_are_range_checked() {
        assert_eq!(
            Frame::standard(0x800, &[]),
            Err(FrameError::IdOutOfRange {
                id: 0x800,
                extended: false
            })
        );
        assert!(Frame::extended(0x1FFF_FFFF, &[]).is_ok());
        assert!(Frame::extended(0x2000_0000, &[]).is_err());
        assert_eq!(
            Frame::standard(1, &[0; 9]),
            Err(FrameError::TooLong { len: 9 })
        );
        assert!(Frame::new_remote(CanId::standard(1).unwrap(), 9).is_err());
        assert!(Frame::new_error(0x4000_0000, &[]).is_err());
    }

    #[test]
    fn standard_and_extended_same_number_differ() {
        let a = Frame::standard(0x123, &[1]).unwrap();
        let b = Frame::extended(0x123, &[1]).unwrap();
        assert_ne!(a, b);
    }

    #[test]
    fn remote_has_no_payload() {
        let f = Frame::new_remote(CanId::extended(0x123).unwrap(), 4).unwrap();
        assert_eq!(f.len(), 4);
        assert!(f.data().is_empty());
        assert!(!f.is_empty());
    }

    #[test]
    fn error_frame_class() {
        let f = Frame::new_error(ErrorClass::BUS_OFF, &[0; 8]).unwrap();
        assert!(f.is_error());
        assert!(f.can_id().is_none());
        assert!(f.error_class().is_some_and(ErrorClass::is_bus_off));
    }

    #[test]
    fn timestamp_arithmetic() {
        let a = Timestamp::from_micros(1_000_000);
        let b = Timestamp::from_micros(1_010_000);
        assert_eq!(b.checked_duration_since(a), Some(Duration::from_millis(10)));
        assert_eq!(a.checked_duration_since(b), None);
        assert!((b.seconds_since(a) - 0.01).abs() < 1e-12);
        assert!((a.seconds_since(b) + 0.01).abs() < 1e-12);
        assert_eq!(
            Timestamp::from_system_time(UNIX_EPOCH),
            Timestamp::default()
        );
    }
}
