//! End-to-end protection: an alive counter and a CRC-8 checksum per frame.
//!
//! The checksum is CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF) over the CAN id's
//! low and high byte followed by every data byte except the checksum's own byte. Putting the
//! id first (like AUTOSAR E2E profile 1's data id) means a frame copied onto another id fails
//! the check even if its payload is otherwise well formed.

use crate::error::{E2eConfigError, E2eError};
use crate::signal::{BitLayout, Signal};

/// CRC-8/SAE-J1850 (poly 0x1D, not reflected), one table step per byte. By hand rather than
/// through the `crc` crate's digest: its three `update` calls per frame were a third of the
/// cost of protecting an output frame. The tests check it against that crate.
// A static, not a const: a const would copy the 256-byte table on every use.
static CRC8_TABLE: [u8; 256] = crc8_table();

// Indexing in const evaluation: out of range would fail the build, not panic at run time.
#[allow(clippy::indexing_slicing)]
const fn crc8_table() -> [u8; 256] {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u8;
        let mut bit = 0;
        while bit < 8 {
            c = if c & 0x80 != 0 {
                (c << 1) ^ 0x1D
            } else {
                c << 1
            };
            bit += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
}

#[inline]
fn crc8_step(crc: u8, byte: u8) -> u8 {
    // A u8 always indexes a 256-entry table: the fallback is never taken (and compiled out).
    CRC8_TABLE
        .get(usize::from(crc ^ byte))
        .copied()
        .unwrap_or_default()
}

/// Where a message keeps its alive counter and checksum.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct E2e {
    counter: BitLayout,
    checksum: BitLayout,
    /// Byte holding the checksum, skipped when computing the CRC.
    checksum_byte: usize,
}

impl E2e {
    /// Builds the protection from a counter and a checksum signal of the same message.
    pub fn new(counter: &Signal, checksum: &Signal) -> Result<Self, E2eConfigError> {
        let cl = *counter.layout();
        let sl = *checksum.layout();
        let (first, last) = sl.byte_span();
        if sl.len() != 8 || first != last {
            return Err(E2eConfigError::ChecksumNotOneByte {
                signal: checksum.name().to_owned(),
            });
        }
        if !(1..=8).contains(&cl.len()) {
            return Err(E2eConfigError::CounterWidth {
                signal: counter.name().to_owned(),
                bits: cl.len(),
            });
        }
        let (cf, cla) = cl.byte_span();
        if (cf..=cla).contains(&first) {
            return Err(E2eConfigError::Overlap {
                counter: counter.name().to_owned(),
                checksum: checksum.name().to_owned(),
            });
        }
        Ok(Self {
            counter: cl,
            checksum: sl,
            checksum_byte: first,
        })
    }

    pub const fn counter_layout(&self) -> &BitLayout {
        &self.counter
    }

    pub const fn checksum_layout(&self) -> &BitLayout {
        &self.checksum
    }

    /// Number of distinct counter values (16 for a 4-bit counter).
    pub const fn counter_modulus(&self) -> u16 {
        1u16 << self.counter.len()
    }

    /// The counter value that follows `counter`, wrapping at [`Self::counter_modulus`].
    pub const fn next_counter(&self, counter: u8) -> u8 {
        // The modulus is a power of two (1 << width): a mask, not a division.
        ((counter as u16 + 1) & (self.counter_modulus() - 1)) as u8
    }

    /// A fresh [`CounterTracker`] for this counter's width.
    pub const fn counter_tracker(&self) -> CounterTracker {
        CounterTracker::new(self.counter_modulus())
    }

    #[inline]
    fn needed(&self) -> usize {
        self.counter
            .bytes_needed()
            .max(self.checksum.bytes_needed())
    }

    #[inline]
    fn check_len(&self, data: &[u8]) -> Result<(), E2eError> {
        let needed = self.needed();
        if data.len() < needed {
            return Err(E2eError::ShortData {
                needed,
                found: data.len(),
            });
        }
        Ok(())
    }

    /// The checksum `data` should carry on CAN id `id` (its low 16 bits are used).
    #[inline]
    pub fn compute_checksum(&self, id: u32, data: &[u8]) -> Result<u8, E2eError> {
        self.check_len(data)?;
        Ok(self.crc(id, data))
    }

    /// CRC over id and data; `data` is already known to be long enough.
    #[inline]
    fn crc(&self, id: u32, data: &[u8]) -> u8 {
        // init 0xFF, xorout 0xFF.
        let crc = crc8_step(crc8_step(0xFF, (id & 0xFF) as u8), ((id >> 8) & 0xFF) as u8);
        let (before, after) = data.split_at(self.checksum_byte.min(data.len()));
        let crc = before.iter().fold(crc, |c, &b| crc8_step(c, b));
        let crc = after
            .get(1..)
            .unwrap_or_default()
            .iter()
            .fold(crc, |c, &b| crc8_step(c, b));
        crc ^ 0xFF
    }

    /// Writes `counter` (taken modulo the counter's width) and then the checksum.
    #[inline]
    pub fn protect(&self, id: u32, data: &mut [u8], counter: u8) -> Result<(), E2eError> {
        self.check_len(data)?;
        let short = E2eError::ShortData {
            needed: self.needed(),
            found: data.len(),
        };
        self.counter.insert(u64::from(counter), data).ok_or(short)?;
        let crc = self.crc(id, data);
        self.checksum.insert(u64::from(crc), data).ok_or(short)
    }

    /// Verifies the checksum and returns the frame's alive counter.
    #[inline]
    pub fn check(&self, id: u32, data: &[u8]) -> Result<u8, E2eError> {
        let expected = self.compute_checksum(id, data)?;
        let short = E2eError::ShortData {
            needed: self.needed(),
            found: data.len(),
        };
        // Both fields are at most 8 bits wide (checked in `new`), so the casts are exact.
        let found = self.checksum.extract(data).ok_or(short)? as u8;
        if found != expected {
            return Err(E2eError::BadChecksum { expected, found });
        }
        Ok(self.counter.extract(data).ok_or(short)? as u8)
    }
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
    /// (`modulus` 0 is taken as 1).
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc8_table_matches_the_crc_crate() {
        let reference = crc::Crc::<u8>::new(&crc::CRC_8_SAE_J1850);
        let mut data = [0u8; 10];
        for seed in 0u32..5000 {
            // A cheap LCG spreads the bytes; every length up to 10 is covered.
            let mut x = seed.wrapping_mul(2_654_435_761);
            for b in data.iter_mut() {
                x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
                *b = (x >> 24) as u8;
            }
            let bytes = data.get(..(seed % 11) as usize).unwrap();
            let ours = bytes.iter().fold(0xFF, |c, &b| crc8_step(c, b)) ^ 0xFF;
            assert_eq!(ours, reference.checksum(bytes), "{bytes:02X?}");
        }
    }
}
