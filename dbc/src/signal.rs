//! One signal: where its bits sit in a frame and how raw bits map to a physical value.

use crate::error::{DecodeError, EncodeError};

/// Bit numbering of a signal, as declared by `@1` (Intel) or `@0` (Motorola) in the DBC.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ByteOrder {
    /// `@1`: little-endian; the start bit is the signal's least significant bit.
    Intel,
    /// `@0`: big-endian; the start bit is the signal's most significant bit, numbered in
    /// DBC's sawtooth order (bit 7 of byte 0 is 7, the next bit down the frame is 6, ...,
    /// bit 0 of byte 0 is 0, then bit 7 of byte 1 is 15).
    Motorola,
}

/// How the raw bits are interpreted before factor and offset apply.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ValueKind {
    /// `+`: unsigned integer.
    Unsigned,
    /// `-`: two's complement integer.
    Signed,
    /// `SIG_VALTYPE_ ... : 1`: IEEE 754 single (length must be 32).
    Float32,
    /// `SIG_VALTYPE_ ... : 2`: IEEE 754 double (length must be 64).
    Float64,
}

/// Position of a bit field in a frame, with everything the hot path needs precomputed.
///
/// A field of up to 64 bits spans at most 9 bytes, so it is gathered into a `u128`, shifted
/// and masked; no loops over individual bits and no allocation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct BitLayout {
    start_bit: u16,
    len: u8,
    order: ByteOrder,
    /// First and last (inclusive) byte the field touches.
    first_byte: u8,
    last_byte: u8,
    /// Right shift applied to the gathered bytes to bring the field's LSB to bit 0.
    shift: u8,
    /// Right shift within the frame's first 8 bytes read as one little-endian (Intel) or
    /// big-endian (Motorola) `u64`; used when the field lies in those bytes (the common,
    /// fast case).
    word_shift: u8,
    /// All-ones mask of the field's width.
    mask: u64,
}

/// Why a [`BitLayout`] cannot be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LayoutError {
    #[error("signal length {0} is outside 1..=64 bits")]
    BadLength(u64),
    #[error(
        "signal (start bit {start_bit}, length {len}) does not fit in a {frame_len}-byte frame"
    )]
    OutsideFrame {
        start_bit: u64,
        len: u64,
        frame_len: usize,
    },
}

impl BitLayout {
    /// Builds the layout of a field declared `start_bit|len@order` in a frame of `frame_len` bytes.
    pub fn new(
        start_bit: u64,
        len: u64,
        order: ByteOrder,
        frame_len: usize,
    ) -> Result<Self, LayoutError> {
        if !(1..=64).contains(&len) {
            return Err(LayoutError::BadLength(len));
        }
        let outside = LayoutError::OutsideFrame {
            start_bit,
            len,
            frame_len,
        };
        let frame_bits = (frame_len as u64).saturating_mul(8);
        if start_bit >= frame_bits {
            return Err(outside);
        }
        let (first, last, shift, word_shift) = match order {
            ByteOrder::Intel => {
                let msb = start_bit + len - 1;
                if msb >= frame_bits {
                    return Err(outside);
                }
                (start_bit / 8, msb / 8, start_bit % 8, start_bit % 64)
            }
            ByteOrder::Motorola => {
                // Linear big-endian position: byte-major, MSB of each byte first.
                let msb_lin = (start_bit / 8) * 8 + (7 - start_bit % 8);
                let lsb_lin = msb_lin + len - 1;
                if lsb_lin >= frame_bits {
                    return Err(outside);
                }
                (
                    msb_lin / 8,
                    lsb_lin / 8,
                    7 - lsb_lin % 8,
                    63 - lsb_lin.min(63),
                )
            }
        };
        // frame_len is at most 64 for anything we accept, so these fit (checked anyway).
        let to_u8 = |v: u64| u8::try_from(v).map_err(|_| outside);
        let to_u16 = |v: u64| u16::try_from(v).map_err(|_| outside);
        Ok(Self {
            start_bit: to_u16(start_bit)?,
            len: to_u8(len)?,
            order,
            first_byte: to_u8(first)?,
            last_byte: to_u8(last)?,
            shift: to_u8(shift)?,
            word_shift: to_u8(word_shift)?,
            mask: if len >= 64 {
                u64::MAX
            } else {
                (1u64 << len) - 1
            },
        })
    }

    /// The start bit as written in the DBC.
    pub const fn start_bit(&self) -> u16 {
        self.start_bit
    }

    /// Length in bits (1..=64).
    pub const fn len(&self) -> u8 {
        self.len
    }

    /// Never true: a layout has at least one bit. Present for clippy's `len_without_is_empty`.
    pub const fn is_empty(&self) -> bool {
        false
    }

    pub const fn byte_order(&self) -> ByteOrder {
        self.order
    }

    /// First and last (inclusive) byte index the field touches.
    pub const fn byte_span(&self) -> (usize, usize) {
        (self.first_byte as usize, self.last_byte as usize)
    }

    /// Minimum number of data bytes a frame needs to carry this field.
    #[inline]
    pub const fn bytes_needed(&self) -> usize {
        self.last_byte as usize + 1
    }

    /// All-ones mask of the field's width, in the low bits.
    #[inline]
    pub const fn mask(&self) -> u64 {
        self.mask
    }

    #[inline]
    fn span<'a>(&self, data: &'a [u8]) -> Option<&'a [u8]> {
        data.get(self.first_byte as usize..=self.last_byte as usize)
    }

    /// Whether the field lies in the first 8 bytes, so the one-word fast path applies.
    #[inline]
    const fn in_first_word(&self) -> bool {
        self.last_byte < 8
    }

    /// Extracts the raw bits (unsigned, not sign-extended).
    #[inline]
    pub fn extract(&self, data: &[u8]) -> Option<u64> {
        if self.in_first_word() {
            if let Some(word) = data.first_chunk::<8>() {
                let word = match self.order {
                    ByteOrder::Intel => u64::from_le_bytes(*word),
                    ByteOrder::Motorola => u64::from_be_bytes(*word),
                };
                return Some((word >> self.word_shift) & self.mask());
            }
        }
        let bytes = self.span(data)?;
        let gathered = match self.order {
            ByteOrder::Intel => bytes
                .iter()
                .rev()
                .fold(0u128, |acc, &b| (acc << 8) | u128::from(b)),
            ByteOrder::Motorola => bytes
                .iter()
                .fold(0u128, |acc, &b| (acc << 8) | u128::from(b)),
        };
        // Truncation to u64 is the masking step: the field is at most 64 bits wide.
        Some(((gathered >> self.shift) as u64) & self.mask())
    }

    /// Writes `raw` (already within [`Self::mask`]) into the field, leaving other bits alone.
    /// Returns `None` when `data` is too short.
    #[inline]
    pub fn insert(&self, raw: u64, data: &mut [u8]) -> Option<()> {
        if self.in_first_word() {
            if let Some(bytes) = data.first_chunk_mut::<8>() {
                let mask = self.mask() << self.word_shift;
                let value = (raw << self.word_shift) & mask;
                let word = match self.order {
                    ByteOrder::Intel => u64::from_le_bytes(*bytes),
                    ByteOrder::Motorola => u64::from_be_bytes(*bytes),
                };
                let word = (word & !mask) | value;
                *bytes = match self.order {
                    ByteOrder::Intel => word.to_le_bytes(),
                    ByteOrder::Motorola => word.to_be_bytes(),
                };
                return Some(());
            }
        }
        let first = self.first_byte as usize;
        let last = self.last_byte as usize;
        let bytes = data.get_mut(first..=last)?;
        let value = u128::from(raw & self.mask()) << self.shift;
        let mask = u128::from(self.mask()) << self.shift;
        let n = bytes.len();
        for (j, byte) in bytes.iter_mut().enumerate() {
            // Intel: byte j of the span holds bits 8j..; Motorola: the last byte holds the LSBs.
            let k = match self.order {
                ByteOrder::Intel => j,
                ByteOrder::Motorola => n - 1 - j,
            };
            let m = (mask >> (8 * k)) as u8;
            let v = (value >> (8 * k)) as u8;
            *byte = (*byte & !m) | (v & m);
        }
        Some(())
    }
}

/// Multiplexing role of a signal within its message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Multiplex {
    /// An ordinary signal, present in every frame.
    Plain,
    /// The multiplexer switch (`M`).
    Switch,
    /// Present only when the message's switch has this raw value (`m<value>`).
    Muxed(u64),
}

/// A signal's decoder and encoder, built once from the DBC.
#[derive(Clone, Debug, PartialEq)]
pub struct Signal {
    pub(crate) name: String,
    pub(crate) layout: BitLayout,
    pub(crate) kind: ValueKind,
    pub(crate) factor: f64,
    pub(crate) offset: f64,
    /// DBC `[min|max]`; enforced only when `min < max` (DBC writes `[0|0]` for "no range").
    pub(crate) min: f64,
    pub(crate) max: f64,
    /// Raw integer bounds for encoding: the DBC range (if any) intersected with what the
    /// field can represent.
    pub(crate) raw_lo: f64,
    pub(crate) raw_hi: f64,
    pub(crate) unit: String,
    pub(crate) sna_raw: Option<u64>,
    pub(crate) value_descriptions: Vec<(i64, String)>,
    pub(crate) comment: Option<String>,
    pub(crate) receivers: Vec<String>,
    pub(crate) multiplex: Multiplex,
    /// The DBC's `[min|max]` was the raw range of the field, and the physical range was
    /// derived from it (see [`Signal::derive_range_if_raw`]).
    pub(crate) range_derived: bool,
}

impl Signal {
    /// Builds a signal; `min`/`max` follow the DBC convention (`min >= max` means no range).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        name: String,
        layout: BitLayout,
        kind: ValueKind,
        factor: f64,
        offset: f64,
        min: f64,
        max: f64,
        unit: String,
    ) -> Self {
        let mut signal = Self {
            name,
            layout,
            kind,
            factor,
            offset,
            min,
            max,
            raw_lo: 0.0,
            raw_hi: 0.0,
            unit,
            sna_raw: None,
            value_descriptions: Vec::new(),
            comment: None,
            receivers: Vec::new(),
            multiplex: Multiplex::Plain,
            range_derived: false,
        };
        signal.compute_raw_bounds();
        signal
    }

    /// The integer range the field's width can hold, `None` for floats.
    fn width_range(&self) -> Option<(f64, f64)> {
        let bits = i32::from(self.layout.len);
        match self.kind {
            ValueKind::Unsigned => Some((0.0, 2f64.powi(bits) - 1.0)),
            ValueKind::Signed => Some((-(2f64.powi(bits - 1)), 2f64.powi(bits - 1) - 1.0)),
            ValueKind::Float32 | ValueKind::Float64 => None,
        }
    }

    /// Whether the DBC's `[min|max]` is just a raw integer range — unsigned `[0|2^k−1]` or
    /// signed `[−2^(k−1)|2^(k−1)−1]` for the field's width or wider — while factor and offset
    /// make the physical range different. opendbc writes `[0|65535]` for a 10-bit
    /// acceleration with factor 0.03589 and offset −18.375, whose physical values run from
    /// −18.375 to 18.34: read as physical, that range would reject every negative value.
    pub fn range_is_raw(&self) -> bool {
        if self.width_range().is_none() || !self.has_range() {
            return false;
        }
        if self.factor == 1.0 && self.offset == 0.0 {
            return false;
        }
        let declared = (self.min, self.max);
        (i32::from(self.layout.len)..=64).any(|k| {
            let unsigned = (0.0, 2f64.powi(k) - 1.0);
            let signed = (-(2f64.powi(k - 1)), 2f64.powi(k - 1) - 1.0);
            declared == unsigned || declared == signed
        })
    }

    /// Replaces a raw `[min|max]` (see [`Signal::range_is_raw`]) by the physical range of the
    /// field; true if it did.
    pub fn derive_range_if_raw(&mut self) -> bool {
        if !self.range_is_raw() {
            return false;
        }
        if let Some((lo, hi)) = self.width_range() {
            let a = lo * self.factor + self.offset;
            let b = hi * self.factor + self.offset;
            (self.min, self.max) = if a <= b { (a, b) } else { (b, a) };
            self.range_derived = true;
            self.compute_raw_bounds();
        }
        self.range_derived
    }

    /// Whether [`Signal::derive_range_if_raw`] replaced the DBC's range.
    pub const fn range_derived(&self) -> bool {
        self.range_derived
    }

    /// Overrides the accepted physical range: a bound left `None` keeps the DBC's (or, if the
    /// DBC has none, is what the field can hold).
    pub fn set_range(&mut self, min: Option<f64>, max: Option<f64>) {
        let (field_lo, field_hi) =
            self.width_range()
                .map_or((f64::NEG_INFINITY, f64::INFINITY), |(lo, hi)| {
                    let a = lo * self.factor + self.offset;
                    let b = hi * self.factor + self.offset;
                    if a <= b { (a, b) } else { (b, a) }
                });
        let (dbc_lo, dbc_hi) = if self.has_range() {
            (self.min, self.max)
        } else {
            (field_lo, field_hi)
        };
        self.min = min.unwrap_or(dbc_lo);
        self.max = max.unwrap_or(dbc_hi);
        self.compute_raw_bounds();
    }

    /// Accepts every value the field can hold (SNA is still rejected).
    pub fn disable_range_check(&mut self) {
        self.min = 0.0;
        self.max = 0.0;
        self.compute_raw_bounds();
    }

    fn compute_raw_bounds(&mut self) {
        let bits = i32::from(self.layout.len);
        let (mut lo, mut hi) = match self.kind {
            ValueKind::Unsigned => (0.0, 2f64.powi(bits) - 1.0),
            ValueKind::Signed => (-(2f64.powi(bits - 1)), 2f64.powi(bits - 1) - 1.0),
            ValueKind::Float32 | ValueKind::Float64 => (f64::NEG_INFINITY, f64::INFINITY),
        };
        if self.has_range() && matches!(self.kind, ValueKind::Unsigned | ValueKind::Signed) {
            // Small slack so that a DBC max of 650 with factor 0.01 admits raw 65000 despite
            // 650/0.01 landing a hair off the integer in binary floating point.
            let a = (self.min - self.offset) / self.factor;
            let b = (self.max - self.offset) / self.factor;
            let (a, b) = if a <= b { (a, b) } else { (b, a) };
            lo = lo.max((a - 1e-6).ceil());
            hi = hi.min((b + 1e-6).floor());
        }
        self.raw_lo = lo;
        self.raw_hi = hi;
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub const fn layout(&self) -> &BitLayout {
        &self.layout
    }

    pub const fn start_bit(&self) -> u16 {
        self.layout.start_bit
    }

    /// Length in bits.
    pub const fn bit_len(&self) -> u8 {
        self.layout.len
    }

    pub const fn byte_order(&self) -> ByteOrder {
        self.layout.order
    }

    pub const fn kind(&self) -> ValueKind {
        self.kind
    }

    pub const fn is_signed(&self) -> bool {
        matches!(self.kind, ValueKind::Signed)
    }

    pub const fn factor(&self) -> f64 {
        self.factor
    }

    pub const fn offset(&self) -> f64 {
        self.offset
    }

    /// DBC minimum (physical).
    pub const fn min(&self) -> f64 {
        self.min
    }

    /// DBC maximum (physical).
    pub const fn max(&self) -> f64 {
        self.max
    }

    /// Whether the DBC declares a usable `[min|max]` (it does unless `min >= max`, e.g. `[0|0]`).
    pub fn has_range(&self) -> bool {
        self.min < self.max
    }

    pub fn unit(&self) -> &str {
        &self.unit
    }

    pub fn comment(&self) -> Option<&str> {
        self.comment.as_deref()
    }

    pub fn receivers(&self) -> &[String] {
        &self.receivers
    }

    pub const fn multiplex(&self) -> Multiplex {
        self.multiplex
    }

    /// Raw bit pattern meaning "signal not available", if one is declared.
    pub const fn not_available_raw(&self) -> Option<u64> {
        self.sna_raw
    }

    /// Overrides the SNA raw value (e.g. from a config for a vehicle DBC that does not
    /// declare `VAL_ ... "SNA"`). The pattern is masked to the signal width.
    pub fn set_not_available_raw(&mut self, raw: Option<u64>) {
        self.sna_raw = raw.map(|r| r & self.layout.mask());
    }

    /// `VAL_` entries as (raw value, description); signed signals use signed raw values.
    pub fn value_descriptions(&self) -> &[(i64, String)] {
        &self.value_descriptions
    }

    /// The `VAL_` description for a raw value, e.g. `"Tracking"` for `EstimatorMode` 1.
    pub fn describe(&self, raw: u64) -> Option<&str> {
        let key = self.raw_as_i64(raw);
        self.value_descriptions
            .iter()
            .find(|(v, _)| *v == key)
            .map(|(_, d)| d.as_str())
    }

    /// Raw bits as an integer: sign-extended for signed signals, as-is otherwise.
    #[inline]
    pub fn raw_as_i64(&self, raw: u64) -> i64 {
        match self.kind {
            ValueKind::Signed => {
                let unused = 64 - u32::from(self.layout.len);
                ((raw << unused) as i64) >> unused
            }
            _ => raw as i64,
        }
    }

    fn short(&self, found: usize) -> DecodeError {
        DecodeError::ShortData {
            needed: self.layout.bytes_needed(),
            found,
        }
    }

    /// The raw bit pattern (unsigned, not sign-extended) of this signal in `data`.
    #[inline]
    pub fn decode_raw(&self, data: &[u8]) -> Result<u64, DecodeError> {
        self.layout
            .extract(data)
            .ok_or_else(|| self.short(data.len()))
    }

    /// Physical value of a raw bit pattern, without SNA or range checks.
    #[inline]
    pub fn raw_to_physical(&self, raw: u64) -> f64 {
        let scaled = match self.kind {
            ValueKind::Unsigned => raw as f64,
            ValueKind::Signed => self.raw_as_i64(raw) as f64,
            ValueKind::Float32 => f64::from(f32::from_bits(raw as u32)),
            ValueKind::Float64 => f64::from_bits(raw),
        };
        scaled * self.factor + self.offset
    }

    /// Decodes the physical value, rejecting SNA, non-finite floats and values outside the
    /// DBC range.
    #[inline]
    pub fn decode(&self, data: &[u8]) -> Result<f64, DecodeError> {
        let raw = self.decode_raw(data)?;
        if self.sna_raw == Some(raw) {
            return Err(DecodeError::NotAvailable);
        }
        let value = self.raw_to_physical(raw);
        if !value.is_finite() {
            return Err(DecodeError::NotFinite);
        }
        let in_range = match self.kind {
            ValueKind::Unsigned | ValueKind::Signed => {
                let r = match self.kind {
                    ValueKind::Signed => self.raw_as_i64(raw) as f64,
                    _ => raw as f64,
                };
                r >= self.raw_lo && r <= self.raw_hi
            }
            ValueKind::Float32 | ValueKind::Float64 => {
                !self.has_range() || (value >= self.min && value <= self.max)
            }
        };
        if in_range {
            Ok(value)
        } else {
            Err(DecodeError::OutOfRange {
                value,
                min: self.min,
                max: self.max,
            })
        }
    }

    /// Writes a raw bit pattern. Fails if it is wider than the signal.
    #[inline]
    pub fn encode_raw(&self, raw: u64, data: &mut [u8]) -> Result<(), EncodeError> {
        if raw & !self.layout.mask() != 0 {
            return Err(EncodeError::RawTooWide {
                raw,
                bits: self.layout.len,
            });
        }
        let found = data.len();
        self.layout.insert(raw, data).ok_or(EncodeError::ShortData {
            needed: self.layout.bytes_needed(),
            found,
        })
    }

    /// Writes the signal's "not available" raw value.
    pub fn encode_not_available(&self, data: &mut [u8]) -> Result<(), EncodeError> {
        let raw = self.sna_raw.ok_or(EncodeError::NoNotAvailableValue)?;
        self.encode_raw(raw, data)
    }

    /// Whether `physical` is at either end of [`Self::encodable_range`] (within half a step):
    /// where a sensor clipped at its full scale reads, and where some ECUs park a signal they
    /// cannot measure yet (Hyundai's `ESP12.LONG_ACCEL` reads +10.24 then −10.23 m/s² while
    /// the ESP wakes). Such a value bounds the quantity rather than measures it.
    ///
    /// For integer fields the ends are raw values; one that is the signal's "not available"
    /// value never decodes, so the end is the raw value next to it. A float field's ends are
    /// its declared range, exactly (none without a range).
    pub fn at_full_scale(&self, physical: f64) -> bool {
        match self.kind {
            ValueKind::Float32 | ValueKind::Float64 => {
                let (lo, hi) = self.encodable_range();
                physical <= lo || physical >= hi
            }
            ValueKind::Unsigned | ValueKind::Signed => {
                let sna = self.sna_raw.map(|r| self.raw_as_i64(r) as f64);
                let (mut lo, mut hi) = (self.raw_lo, self.raw_hi);
                if sna == Some(lo) {
                    lo += 1.0;
                }
                if sna == Some(hi) {
                    hi -= 1.0;
                }
                let raw = (physical - self.offset) / self.factor;
                // Within half a step of either end (a negative factor swaps them).
                (raw - lo).abs() <= 0.5 || (raw - hi).abs() <= 0.5
            }
        }
    }

    /// Physical bounds that [`Self::encode`] accepts (DBC range intersected with what fits).
    pub fn encodable_range(&self) -> (f64, f64) {
        match self.kind {
            ValueKind::Unsigned | ValueKind::Signed => {
                let a = self.raw_lo * self.factor + self.offset;
                let b = self.raw_hi * self.factor + self.offset;
                if a <= b { (a, b) } else { (b, a) }
            }
            ValueKind::Float32 | ValueKind::Float64 => {
                if self.has_range() {
                    (self.min, self.max)
                } else {
                    (f64::NEG_INFINITY, f64::INFINITY)
                }
            }
        }
    }

    /// Physical value to raw bit pattern, rounding to the nearest step of `factor`.
    #[inline]
    pub fn physical_to_raw(&self, value: f64) -> Result<u64, EncodeError> {
        self.raw_core(value)
            .map_err(|miss| self.encode_error(miss, value))
    }

    /// The raw value [`Self::physical_to_raw`] gives for `value`, `None` where it gives an
    /// error: the same arithmetic without building the error, for a loop that encodes many
    /// values and handles the rare miss its own way.
    #[inline]
    pub fn raw_if_encodable(&self, value: f64) -> Option<u64> {
        self.raw_core(value).ok()
    }

    #[inline]
    fn raw_core(&self, value: f64) -> Result<u64, RawMiss> {
        if !value.is_finite() {
            return Err(RawMiss::NotFinite);
        }
        // A factor of 1 and offset of 0 (counters, flags, modes) leave the value as it is:
        // skipping the division gives the same bits and is the encoder's dearest step.
        let scaled = if self.factor == 1.0 && self.offset == 0.0 {
            value
        } else {
            (value - self.offset) / self.factor
        };
        let raw = match self.kind {
            ValueKind::Unsigned | ValueKind::Signed => {
                let r = round_half_away(scaled);
                if !(r >= self.raw_lo && r <= self.raw_hi) {
                    return Err(RawMiss::OutOfRange);
                }
                // In range, so the cast is exact; the mask turns negatives into two's complement.
                (r as i64 as u64) & self.layout.mask()
            }
            ValueKind::Float32 | ValueKind::Float64 => {
                if self.has_range() && !(value >= self.min && value <= self.max) {
                    return Err(RawMiss::OutOfRange);
                }
                if matches!(self.kind, ValueKind::Float32) {
                    let f = scaled as f32;
                    if !f.is_finite() {
                        return Err(RawMiss::OutOfRange);
                    }
                    u64::from(f.to_bits())
                } else {
                    scaled.to_bits()
                }
            }
        };
        if self.sna_raw == Some(raw) {
            return Err(RawMiss::NotAvailable);
        }
        Ok(raw)
    }

    #[cold]
    fn encode_error(&self, miss: RawMiss, value: f64) -> EncodeError {
        match miss {
            RawMiss::NotFinite => EncodeError::NotFinite,
            RawMiss::OutOfRange => {
                let (min, max) = self.encodable_range();
                EncodeError::OutOfRange { value, min, max }
            }
            RawMiss::NotAvailable => EncodeError::WouldBeNotAvailable { value },
        }
    }

    /// Encodes a physical value into `data`, leaving the other bits alone.
    #[inline]
    pub fn encode(&self, value: f64, data: &mut [u8]) -> Result<(), EncodeError> {
        let raw = self.physical_to_raw(value)?;
        self.encode_raw(raw, data)
    }
}

/// Why [`Signal::raw_core`] gave no raw value; the caller builds the detailed error.
#[derive(Clone, Copy, Debug)]
enum RawMiss {
    NotFinite,
    OutOfRange,
    NotAvailable,
}

/// `x.round()` (half away from zero), inline. Without SSE4.1, the baseline x86-64 target,
/// `f64::round` is a libm call, which cost as much as the rest of an encode.
#[inline]
fn round_half_away(x: f64) -> f64 {
    // 2^52: from there on every f64 is an integer; NaN and ∞ take this path too.
    if x.is_nan() || x.abs() >= 4_503_599_627_370_496.0 {
        return x.round();
    }
    // Truncation is exact below 2^52, and so is the fraction `x - t`; copysign keeps the
    // sign of a zero result (-0.3 rounds to -0.0, as `round` does).
    let t = ((x as i64) as f64).copysign(x);
    let frac = x - t;
    if frac >= 0.5 {
        t + 1.0
    } else if frac <= -0.5 {
        t - 1.0
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::round_half_away;

    #[test]
    fn rounds_like_f64_round() {
        let mut cases = vec![
            0.0,
            -0.0,
            0.3,
            -0.3,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            -2.5,
            0.49999999999999994,
            -0.49999999999999994,
            4_503_599_627_370_495.5,
            -4_503_599_627_370_495.5,
            4_503_599_627_370_496.0,
            1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE,
        ];
        // Values around every half step of a 16-bit field at factor 0.01, as the encoder sees.
        for raw in -70_000i64..70_000 {
            let x = raw as f64 * 0.5;
            cases.extend([
                x,
                f64::from_bits(x.to_bits() + 1),
                f64::from_bits(x.to_bits().wrapping_sub(1)),
            ]);
            cases.push((raw as f64 * 0.01 + 0.005) / 0.01);
        }
        for x in cases {
            let (got, want) = (round_half_away(x), x.round());
            assert_eq!(got.to_bits(), want.to_bits(), "{x:e}: {got:e} != {want:e}");
        }
        assert!(round_half_away(f64::NAN).is_nan());
    }
}
