//! A checksum's or an alive counter's place in a frame: one signal, or a value split over
//! two signals, low bits first. Hyundai/Kia's `WHL_SPD11` keeps its 4-bit checksum and its
//! 4-bit counter as two 2-bit signals each (`WHL_SPD_Checksum_LSB` / `_MSB`), in the top
//! bits of four different bytes.

use crate::signal::{BitLayout, Signal};

/// Where a checksum or counter value lives. `Copy` and heap-free.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Field {
    low: BitLayout,
    /// The high bits, for a split value; `None` for a single signal.
    high: Option<BitLayout>,
}

impl Field {
    /// A value held by one signal.
    pub const fn single(layout: BitLayout) -> Self {
        Self {
            low: layout,
            high: None,
        }
    }

    /// A value whose low bits are `low` and whose high bits are `high` (64 bits in all at
    /// most: bits beyond are lost).
    pub const fn split(low: BitLayout, high: BitLayout) -> Self {
        Self {
            low,
            high: Some(high),
        }
    }

    /// The signal holding the value, or its low bits.
    pub const fn low(&self) -> &BitLayout {
        &self.low
    }

    /// The signal holding the high bits of a split value.
    pub const fn high(&self) -> Option<&BitLayout> {
        self.high.as_ref()
    }

    /// Its signals: the low part, then the high one if split.
    pub fn parts(&self) -> impl Iterator<Item = &BitLayout> {
        std::iter::once(&self.low).chain(self.high.as_ref())
    }

    pub const fn is_split(&self) -> bool {
        self.high.is_some()
    }

    /// Width of the value in bits (both parts).
    pub const fn len(&self) -> u8 {
        match &self.high {
            Some(h) => self.low.len() + h.len(),
            None => self.low.len(),
        }
    }

    pub const fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// All ones over the value's width (at most 64 bits).
    pub const fn mask(&self) -> u64 {
        let n = self.len();
        if n >= 64 { u64::MAX } else { (1u64 << n) - 1 }
    }

    /// Bytes a frame needs to hold every part.
    pub const fn bytes_needed(&self) -> usize {
        let a = self.low.bytes_needed();
        match &self.high {
            Some(h) if h.bytes_needed() > a => h.bytes_needed(),
            _ => a,
        }
    }

    /// The value in `data`, or `None` if `data` is too short.
    #[inline]
    pub fn extract(&self, data: &[u8]) -> Option<u64> {
        let low = self.low.extract(data)?;
        match &self.high {
            Some(h) => Some(
                low | h
                    .extract(data)?
                    .checked_shl(u32::from(self.low.len()))
                    .unwrap_or(0),
            ),
            None => Some(low),
        }
    }

    /// Writes `raw` (its bits beyond [`Self::len`] ignored), or `None` if `data` is too short.
    #[inline]
    pub fn insert(&self, raw: u64, data: &mut [u8]) -> Option<()> {
        self.low.insert(raw & self.low.mask(), data)?;
        match &self.high {
            Some(h) => h.insert(
                raw.checked_shr(u32::from(self.low.len())).unwrap_or(0) & h.mask(),
                data,
            ),
            None => Some(()),
        }
    }
}

/// The signal or signals a [`Field`] is made of, as a config names them.
#[derive(Clone, Copy, Debug)]
pub enum FieldSignals<'a> {
    /// The whole value in one signal.
    One(&'a Signal),
    /// Low bits in `low`, high bits in `high`.
    Split { low: &'a Signal, high: &'a Signal },
}

impl FieldSignals<'_> {
    /// The signal's name, or both names joined by `+` (for error messages).
    pub fn name(&self) -> String {
        match self {
            Self::One(s) => s.name().to_owned(),
            Self::Split { low, high } => format!("{}+{}", low.name(), high.name()),
        }
    }

    pub fn field(&self) -> Field {
        match self {
            Self::One(s) => Field::single(*s.layout()),
            Self::Split { low, high } => Field::split(*low.layout(), *high.layout()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signal::ByteOrder;

    fn layout(start: u64, len: u64) -> BitLayout {
        BitLayout::new(start, len, ByteOrder::Intel, 8).unwrap()
    }

    #[test]
    fn a_split_value_round_trips_through_both_parts() {
        // WHL_SPD11's counter: bits 14..16 (low) and 30..32 (high).
        let f = Field::split(layout(14, 2), layout(30, 2));
        assert_eq!((f.len(), f.mask(), f.bytes_needed()), (4, 0xF, 4));
        for v in 0..16u64 {
            let mut d = [0u8; 8];
            f.insert(v, &mut d).unwrap();
            assert_eq!(f.extract(&d), Some(v));
            assert_eq!(d[1] >> 6, (v & 3) as u8);
            assert_eq!(d[3] >> 6, (v >> 2) as u8);
            assert_eq!(d[1] & 0x3F | d[3] & 0x3F, 0, "no other bit written");
        }
        assert_eq!(f.extract(&[0u8; 3]), None);
    }
}
