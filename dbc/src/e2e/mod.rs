//! End-to-end protection: a checksum per frame, most often with an alive counter.
//!
//! [`E2e`] says where a message keeps its checksum (and counter, if any) and which
//! [`Profile`] computes the checksum. The profiles:
//!
//! | name | checksum | counter | mixes in |
//! |---|---|---|---|
//! | `crc8-j1850` (default) | CRC-8/SAE-J1850, 1 byte | 1..=8 bits, required | CAN id low, high byte |
//! | `autosar-p1` | CRC-8 poly 0x1D, init 0, 1 byte | 4 bits | 16-bit data ID |
//! | `autosar-p2` | CRC-8H2F, 1 byte | 4 bits | data-ID list indexed by counter |
//! | `autosar-p5` | CRC-16/CCITT-FALSE, 2 bytes LE | 8 bits | 16-bit data ID |
//! | `toyota` | 8-bit sum | none (optional) | id bytes, length |
//! | `honda` | 4-bit nibble sum | optional (2 bits) | id nibbles, extended flag |
//! | `vw-mqb` | AUTOSAR P2 with opendbc's per-message table | 4 bits | data-ID list |
//! | `hyundai` | 4-bit nibble sum (TCS13, EMS16, SCC12) | optional | — |
//! | `hyundai` on WHL_SPD11 (0x386) | 4-bit bit count, split in two | 4 bits, split, required | — |
//! | `hyundai-canfd` | CRC-16/XMODEM, 2 bytes LE, length xor | optional | id low, high byte |
//! | `subaru` | 8-bit sum | optional | id bytes |
//! | `none` | — (no `E2e` at all) | — | — |
//!
//! Putting the id (or a data ID) into the checksum means a frame copied onto another id
//! fails the check even if its payload is otherwise well formed. The plain sums (Toyota,
//! Subaru, Honda, Hyundai) still catch every single-bit error, as the tests check, but not
//! much else: they are what those cars send, not a choice.

mod crc;
mod field;
mod profile;

pub use field::{Field, FieldSignals};
pub use profile::{
    MissingParameter, P1DataIdMode, Profile, ProfileKind, ProfileParams, UnknownName,
    vw_mqb_data_ids,
};

use crate::error::{E2eConfigError, E2eError};
use crate::signal::{ByteOrder, Signal};
use profile::Frame;

/// Longest frame (CAN FD).
const MAX_FRAME: usize = 64;

/// Where a message keeps its checksum and alive counter, and how the checksum is computed.
/// `Copy` and heap-free: checked or written once per frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct E2e {
    profile: Profile,
    counter: Option<Field>,
    checksum: Field,
    /// Bytes holding the checksum (inclusive), skipped by the byte-wise algorithms.
    checksum_bytes: (usize, usize),
    /// Bytes a frame needs to hold the counter and the checksum (checked on every frame).
    needed: usize,
}

impl E2e {
    /// Today's scheme ([`Profile::Crc8J1850`]) from a counter and a checksum signal of the
    /// same message.
    pub fn new(counter: &Signal, checksum: &Signal) -> Result<Self, E2eConfigError> {
        Self::with_profile(Profile::Crc8J1850, Some(counter), checksum)
    }

    /// Protection by `profile` with these signals. The counter may be left out where the
    /// profile allows ([`ProfileKind::needs_counter`]).
    pub fn with_profile(
        profile: Profile,
        counter: Option<&Signal>,
        checksum: &Signal,
    ) -> Result<Self, E2eConfigError> {
        Self::with_fields(
            profile,
            counter.map(FieldSignals::One),
            FieldSignals::One(checksum),
        )
    }

    /// Protection by `profile` with a checksum and counter that may each be split over two
    /// signals. Only the 4-bit checksums (Honda, Hyundai) may be split: the byte-wise
    /// algorithms leave the checksum's bytes out, so theirs must be whole bytes.
    pub fn with_fields(
        profile: Profile,
        counter: Option<FieldSignals<'_>>,
        checksum: FieldSignals<'_>,
    ) -> Result<Self, E2eConfigError> {
        let name = profile.kind().as_str();
        let cf = checksum.field();
        let sl = *cf.low();
        let (first, last) = sl.byte_span();
        let bits = profile.checksum_bits();
        let placement = |reason: String| E2eConfigError::ChecksumPlacement {
            signal: checksum.name(),
            profile: name,
            reason,
        };
        // A split value's two signals must not share a bit either.
        let parts_overlap = |f: &Field| {
            f.high()
                .is_some_and(|h| overlaps(&Field::single(*f.low()), &Field::single(*h)))
        };
        if parts_overlap(&cf) {
            return Err(E2eConfigError::SplitOverlap {
                signal: checksum.name(),
            });
        }
        if let Some(c) = counter.filter(|c| parts_overlap(&c.field())) {
            return Err(E2eConfigError::SplitOverlap { signal: c.name() });
        }
        if cf.is_split() && bits != 4 {
            return Err(placement(format!(
                "a {bits}-bit checksum must be one signal, not split in two"
            )));
        }
        match bits {
            8 if sl.len() != 8 || first != last => {
                // The error today's scheme has always given.
                return Err(if profile == Profile::Crc8J1850 {
                    E2eConfigError::ChecksumNotOneByte {
                        signal: checksum.name().to_owned(),
                    }
                } else {
                    placement("must be 8 bits in a single byte".into())
                });
            }
            16 if sl.len() != 16
                || last != first + 1
                || sl.byte_order() != ByteOrder::Intel
                || sl.start_bit() % 8 != 0 =>
            {
                return Err(placement(
                    "must be 16 bits, little-endian (Intel), in two whole bytes".into(),
                ));
            }
            4 if cf.len() != 4 || cf.parts().any(|p| p.byte_span().0 != p.byte_span().1) => {
                return Err(placement(
                    "must be 4 bits in a single byte (or split: each part in one byte)".into(),
                ));
            }
            _ => {}
        }
        let counter = match counter {
            Some(c) => {
                let cl = c.field();
                match profile.counter_bits() {
                    Some(w) if cl.len() != w => {
                        return Err(E2eConfigError::ProfileCounterWidth {
                            signal: c.name(),
                            profile: name,
                            bits: cl.len(),
                            expected: w,
                        });
                    }
                    _ if !(1..=8).contains(&cl.len()) => {
                        return Err(E2eConfigError::CounterWidth {
                            signal: c.name(),
                            bits: cl.len(),
                        });
                    }
                    _ => {}
                }
                if overlaps(&cl, &cf) {
                    return Err(E2eConfigError::Overlap {
                        counter: c.name(),
                        checksum: checksum.name(),
                    });
                }
                Some(cl)
            }
            None if profile.needs_counter() => {
                return Err(E2eConfigError::CounterRequired { profile: name });
            }
            None => None,
        };
        Ok(Self {
            profile,
            counter,
            checksum: cf,
            checksum_bytes: (first, last),
            needed: counter
                .map_or(0, |c| c.bytes_needed())
                .max(cf.bytes_needed()),
        })
    }

    /// The checksum algorithm and its parameters.
    pub const fn profile(&self) -> &Profile {
        &self.profile
    }

    /// The alive counter's field; `None` for a profile used without a counter (Toyota).
    pub const fn counter_field(&self) -> Option<&Field> {
        self.counter.as_ref()
    }

    pub const fn checksum_field(&self) -> &Field {
        &self.checksum
    }

    /// Number of distinct counter values (16 for a 4-bit counter, 1 without a counter).
    pub const fn counter_modulus(&self) -> u16 {
        match &self.counter {
            Some(c) => 1u16 << c.len(),
            None => 1,
        }
    }

    /// Whether frames carry an alive counter.
    pub const fn has_counter(&self) -> bool {
        self.counter.is_some()
    }

    /// The counter value that follows `counter`, wrapping at [`Self::counter_modulus`]
    /// (always 0 without a counter).
    pub const fn next_counter(&self, counter: u8) -> u8 {
        // The modulus is a power of two (1 << width): a mask, not a division.
        ((counter as u16 + 1) & (self.counter_modulus() - 1)) as u8
    }

    /// A fresh [`CounterTracker`] for this counter's width (one that accepts every frame
    /// without a counter).
    pub const fn counter_tracker(&self) -> CounterTracker {
        CounterTracker::new(self.counter_modulus())
    }

    #[inline]
    fn needed(&self) -> usize {
        self.needed
    }

    #[inline]
    fn short(&self, data: &[u8]) -> E2eError {
        E2eError::ShortData {
            needed: self.needed(),
            found: data.len(),
        }
    }

    #[inline]
    fn check_len(&self, data: &[u8]) -> Result<(), E2eError> {
        if data.len() < self.needed() {
            return Err(self.short(data));
        }
        if data.len() > MAX_FRAME {
            return Err(E2eError::TooLong { found: data.len() });
        }
        Ok(())
    }

    /// The frame's counter value (0 without a counter); `data` is long enough.
    #[inline]
    fn counter_of(&self, data: &[u8]) -> u8 {
        // At most 8 bits wide (checked in `with_profile`): the cast is exact.
        self.counter
            .as_ref()
            .and_then(|c| c.extract(data))
            .unwrap_or(0) as u8
    }

    /// The checksum `data` should carry on CAN id `id` (extended ids with bit 31).
    #[inline]
    pub fn compute_checksum(&self, id: u32, data: &[u8]) -> Result<u16, E2eError> {
        self.check_len(data)?;
        Ok(self.compute(id, data))
    }

    /// The checksum; `data` is already known to be long enough (and at most 64 bytes).
    #[inline]
    fn compute(&self, id: u32, data: &[u8]) -> u16 {
        let (first, last) = self.checksum_bytes;
        let before = data.get(..first).unwrap_or_default();
        let after = data.get(last + 1..).unwrap_or_default();
        let frame = Frame {
            len: data.len(),
            before,
            after,
            masked: &[],
        };
        // Today's scheme, on every frame in and out: neither the counter nor a masked copy.
        if self.profile == Profile::Crc8J1850 {
            return profile::crc8_j1850(id, before, after);
        }
        let counter = self.counter_of(data);
        if !self.profile.masked() {
            return self.profile.compute(id, frame, counter);
        }
        // Only the 4-bit profiles read a copy with the checksum's bits zeroed: the 64-byte
        // buffer is not cleared for the others.
        let mut buf = [0u8; MAX_FRAME];
        let m = buf.get_mut(..data.len()).unwrap_or_default();
        m.copy_from_slice(data);
        // In range: `check_len` ran. A failed insert would leave the field in.
        let _ = self.checksum.insert(0, m);
        if self.profile.leaves_counter_out() {
            if let Some(c) = &self.counter {
                let _ = c.insert(0, m);
            }
        }
        self.profile
            .compute(id, Frame { masked: m, ..frame }, counter)
    }

    /// Writes `counter` (taken modulo the counter's width; ignored without a counter) and
    /// then the checksum.
    #[inline]
    pub fn protect(&self, id: u32, data: &mut [u8], counter: u8) -> Result<(), E2eError> {
        self.check_len(data)?;
        if let Some(c) = &self.counter {
            c.insert(u64::from(counter) & c.mask(), data)
                .ok_or_else(|| self.short(data))?;
        }
        let sum = self.compute(id, data);
        self.checksum
            .insert(u64::from(sum), data)
            .ok_or_else(|| self.short(data))
    }

    /// Verifies the checksum and returns the frame's alive counter (0 without a counter).
    #[inline]
    pub fn check(&self, id: u32, data: &[u8]) -> Result<u8, E2eError> {
        let expected = self.compute_checksum(id, data)?;
        // At most 16 bits wide (checked in `with_profile`): the cast is exact.
        let found = self
            .checksum
            .extract(data)
            .ok_or_else(|| self.short(data))? as u16;
        if found != expected {
            return Err(E2eError::BadChecksum { expected, found });
        }
        Ok(self.counter_of(data))
    }
}

/// Whether two fields share a bit.
fn overlaps(a: &Field, b: &Field) -> bool {
    let n = a.bytes_needed().max(b.bytes_needed());
    let mut ma = [0u8; MAX_FRAME];
    let mut mb = [0u8; MAX_FRAME];
    let (Some(ma), Some(mb)) = (ma.get_mut(..n), mb.get_mut(..n)) else {
        return true;
    };
    if a.insert(a.mask(), ma).is_none() || b.insert(b.mask(), mb).is_none() {
        return true;
    }
    ma.iter().zip(mb.iter()).any(|(x, y)| x & y != 0)
}

/// What a received alive counter says about the frame sequence.
///
/// With delta = (found − last) mod modulus: 0 is [`Self::Repeated`], 1 is [`Self::Ok`],
/// `2..=max_delta` is [`Self::Lost`] (accepted, like AUTOSAR E2E's `OKSOMELOST` under
/// `MaxDeltaCounter`) and anything larger is [`Self::Skipped`] (rejected).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CounterStatus {
    /// Exactly one more than the previous counter.
    Ok,
    /// Same counter as the previous frame: a stuck sender or a duplicated frame.
    Repeated,
    /// Ahead by no more than the tracker's maximum delta: `lost` frames (≥ 1) are missing,
    /// but the sequence is still taken as continuous. The tracker continues from here.
    Lost { lost: u8 },
    /// Frames were lost beyond the maximum delta (or reordered). The tracker continues from
    /// `found`.
    Skipped { expected: u8, found: u8 },
    /// First frame, or first after [`CounterTracker::reset`]: nothing to compare with.
    Resync,
}

impl CounterStatus {
    /// The frame may be used: [`Self::Ok`], [`Self::Lost`] or [`Self::Resync`].
    pub const fn is_accepted(self) -> bool {
        matches!(self, Self::Ok | Self::Lost { .. } | Self::Resync)
    }
}

/// Follows one message's alive counter. Pure state machine: no clock, no IO.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct CounterTracker {
    modulus: u16,
    /// Largest counter delta still accepted, `1..modulus` (1 accepts only +1).
    max_delta: u8,
    last: Option<u8>,
}

impl CounterTracker {
    /// A strict tracker (maximum delta 1) for counters that count `0..modulus` and wrap
    /// (`modulus` 0 is taken as 1). Modulus 1 is a message without a counter: after the
    /// first frame ([`CounterStatus::Resync`]) every frame is [`CounterStatus::Ok`].
    pub const fn new(modulus: u16) -> Self {
        Self {
            modulus: if modulus == 0 { 1 } else { modulus },
            max_delta: 1,
            last: None,
        }
    }

    /// The same tracker accepting counter deltas up to `max_delta` ([`CounterStatus::Lost`]
    /// for 2 and more). Clamped to `1..=modulus − 1`: 0 would reject every new value, and a
    /// delta is never more than `modulus − 1` (which already accepts every value but a
    /// repeat, i.e. turns the skip check off). Callers taking it from a user should reject
    /// such values themselves rather than rely on the clamp.
    pub const fn with_max_delta(mut self, max_delta: u8) -> Self {
        let most = self.modulus - 1;
        let d = max_delta as u16;
        self.max_delta = if d > most { most as u8 } else { max_delta };
        if self.max_delta == 0 {
            self.max_delta = 1;
        }
        self
    }

    /// Number of distinct counter values.
    pub const fn modulus(&self) -> u16 {
        self.modulus
    }

    /// Largest counter delta accepted (1: strict).
    pub const fn max_delta(&self) -> u8 {
        self.max_delta
    }

    /// Forgets the previous counter (e.g. after a timeout), so the next frame resyncs.
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// The last counter accepted, if any.
    pub const fn last(&self) -> Option<u8> {
        self.last
    }

    /// Classifies `counter` (taken modulo the tracker's modulus) against the previous one.
    #[inline]
    pub fn observe(&mut self, counter: u8) -> CounterStatus {
        let c = u16::from(counter);
        // Counters come from a field of the right width, so the division is rarely needed.
        let found = if c < self.modulus {
            c
        } else {
            c % self.modulus
        };
        let Some(last) = self.last else {
            self.last = Some(found as u8);
            return CounterStatus::Resync;
        };
        if self.modulus == 1 {
            // No counter (a profile like Toyota's): nothing to compare, every frame is next.
            return CounterStatus::Ok;
        }
        let last = u16::from(last);
        // Both are below the modulus, so one conditional add is the modular difference.
        let delta = if found >= last {
            found - last
        } else {
            found + self.modulus - last
        };
        if delta == 0 {
            return CounterStatus::Repeated;
        }
        // `found` came from a u8 and `delta` ≤ `max_delta` (a u8) for `Lost`: the casts are exact.
        self.last = Some(found as u8);
        if delta == 1 {
            CounterStatus::Ok
        } else if delta <= u16::from(self.max_delta) {
            CounterStatus::Lost {
                lost: (delta - 1) as u8,
            }
        } else {
            let next = last + 1;
            let expected = if next >= self.modulus { 0 } else { next as u8 };
            CounterStatus::Skipped {
                expected,
                found: found as u8,
            }
        }
    }
}
