//! Output messages: their template, protection and the encoding of each field, with a memo
//! for the fields whose value repeats (most of a status frame): such a field's bits are left
//! as the last frame of the message had them.

use std::cell::Cell;

use canbus::CanId;
use dbc::{E2e, Signal};

use crate::mapping::OutputRole;

#[derive(Debug, Clone)]
pub(super) struct Output {
    pub(super) can_id: CanId,
    pub(super) size: usize,
    pub(super) e2e: Option<E2e>,
    pub(super) counter: u8,
    pub(super) template: [u8; 8],
    /// With memos: the payload as the last frame's fields left it (before its protection),
    /// which the next frame starts from, so a field whose value repeats is already in
    /// place. Its bits outside the fields are the template's.
    pub(super) last: [u8; 8],
    pub(super) fields: Vec<(Signal, OutputRole)>,
    /// How each field is encoded, in `fields` order.
    pub(super) encoders: Vec<FieldEncoder>,
}

/// What encoding one output field needs beside its signal.
#[derive(Debug, Clone)]
pub(super) struct FieldEncoder {
    /// The signal's `encodable_range()`, worked out once: it is asked for on every frame.
    pub(super) range: (f64, f64),
    /// The last value encoded and the clamp count it gave: while the value repeats (flags,
    /// the mode, counters: most of a status frame) the field's bits are left as the last
    /// frame had them ([`Output::last`]), not worked out again. Exact, because an encode is
    /// a function of the value alone, and a field's bits are then its alone: `None` (no
    /// memo) in a message whose fields overlap.
    pub(super) memo: Option<Cell<FieldMemo>>,
}

#[derive(Debug, Clone, Copy, Default)]
pub(super) struct FieldMemo {
    /// Something is remembered.
    pub(super) filled: bool,
    /// The value was `Some`, with these bits (its field's bits are in [`Output::last`]).
    pub(super) some: bool,
    pub(super) bits: u64,
    pub(super) clamped: u64,
}

impl FieldEncoder {
    /// `encode_value` for this field, through the memo. The hit is inline; the rest is not,
    /// so the loop over a frame's fields stays small.
    ///
    /// With a memo, `payload` must be the one the last call for this field wrote into
    /// ([`Output::last`]): a hit leaves the field's bits as they are, the remembered ones.
    #[inline(always)]
    pub(super) fn encode(&self, signal: &Signal, value: Option<f64>, payload: &mut [u8]) -> u64 {
        let Some(memo) = &self.memo else {
            return encode_value(signal, self.range, value, payload);
        };
        let m = memo.get();
        let bits = value.map_or(0, f64::to_bits);
        if m.filled && m.some == value.is_some() && m.bits == bits {
            return m.clamped;
        }
        self.encode_and_remember(memo, signal, value, payload)
    }

    /// Whether the field is encoded through a memo (all of a message's fields or none).
    pub(super) fn remembers(&self) -> bool {
        self.memo.is_some()
    }

    #[inline(never)]
    pub(super) fn encode_and_remember(
        &self,
        memo: &Cell<FieldMemo>,
        signal: &Signal,
        value: Option<f64>,
        payload: &mut [u8],
    ) -> u64 {
        // `encode_value`'s common case.
        if let Some(v) = value.filter(|v| v.is_finite()) {
            let clamped = v.clamp(self.range.0, self.range.1);
            if let Some(raw) = signal.raw_if_encodable(clamped) {
                if signal.encode_raw(raw, payload).is_ok() {
                    let clamped = u64::from(clamped != v);
                    memo.set(FieldMemo {
                        filled: true,
                        some: true,
                        bits: v.to_bits(),
                        clamped,
                    });
                    return clamped;
                }
            }
        }
        let clamped = encode_value_slow(signal, self.range, value, payload);
        // Remembered only if the field fits the payload (it always does in a built pipeline).
        memo.set(match signal.layout().extract(payload) {
            Some(_) => FieldMemo {
                filled: true,
                some: value.is_some(),
                bits: value.map_or(0, f64::to_bits),
                clamped,
            },
            None => FieldMemo::default(),
        });
        clamped
    }
}

/// Encoders for the fields of one output message; memos only if no two fields share a bit.
pub(super) fn field_encoders(fields: &[(Signal, OutputRole)]) -> Vec<FieldEncoder> {
    let mut taken = [0u8; 8];
    let mut disjoint = true;
    for (signal, _) in fields {
        // The field's bits: all ones written into an empty payload.
        let mut bits = [0u8; 8];
        disjoint &= signal.encode_raw(signal.layout().mask(), &mut bits).is_ok();
        for (t, b) in taken.iter_mut().zip(bits) {
            disjoint &= *t & b == 0;
            *t |= b;
        }
    }
    fields
        .iter()
        .map(|(signal, _)| FieldEncoder {
            range: signal.encodable_range(),
            memo: disjoint.then(Cell::default),
        })
        .collect()
}

/// Encodes `value` (`None`: not available) into `data`, clamping into the signal's
/// encodable `range`. Returns 1 when the value had to be clamped or replaced by SNA, else 0.
#[inline]
pub(super) fn encode_value(
    signal: &Signal,
    range: (f64, f64),
    value: Option<f64>,
    data: &mut [u8],
) -> u64 {
    // The common case inline: a finite value that encodes once clamped. The same arithmetic
    // as `Signal::encode`, without building its errors.
    if let Some(v) = value.filter(|v| v.is_finite()) {
        let clamped = v.clamp(range.0, range.1);
        if let Some(raw) = signal.raw_if_encodable(clamped) {
            if signal.encode_raw(raw, data).is_ok() {
                return u64::from(clamped != v);
            }
        }
    }
    encode_value_slow(signal, range, value, data)
}

#[cold]
pub(super) fn encode_value_slow(
    signal: &Signal,
    range: (f64, f64),
    value: Option<f64>,
    data: &mut [u8],
) -> u64 {
    let sna_or_zero = |data: &mut [u8]| {
        if signal.encode_not_available(data).is_err() {
            let _ = signal.encode_raw(0, data);
        }
    };
    let Some(value) = value else {
        sna_or_zero(data);
        return 0;
    };
    if !value.is_finite() {
        sna_or_zero(data);
        return 1;
    }
    let (lo, hi) = range;
    let clamped = value.clamp(lo, hi);
    if signal.encode(clamped, data).is_ok() {
        return u64::from(clamped != value);
    }
    // Rounding put it on the SNA raw value or past the edge: step one resolution inwards.
    let inward = if clamped > 0.5 * (lo + hi) {
        clamped - signal.factor().abs()
    } else {
        clamped + signal.factor().abs()
    };
    if signal.encode(inward, data).is_err() {
        sna_or_zero(data);
    }
    1
}
