//! One CAN message: its signals, DLC, cycle time and E2E protection.

use crate::e2e::{E2e, FieldSignals, Profile};
use crate::error::{DecodeError, DlcError, E2eConfigError, E2eError};
use crate::signal::{Multiplex, Signal};

/// Suffixes of the naming convention `<PFX>_AliveCounter` / `<PFX>_Checksum`.
pub const ALIVE_COUNTER_SUFFIX: &str = "_AliveCounter";
pub const CHECKSUM_SUFFIX: &str = "_Checksum";

/// The checksum signal of a profile that names none (opendbc's name).
pub const DEFAULT_CHECKSUM_SIGNAL: &str = "CHECKSUM";
/// The counter signal of a profile that names none, used when the message has it.
pub const DEFAULT_COUNTER_SIGNAL: &str = "COUNTER";
/// Suffixes of a value split over two signals, low bits first (opendbc's Hyundai
/// `WHL_SPD_Checksum_LSB` / `_MSB`).
pub const SPLIT_LOW_SUFFIX: &str = "_LSB";
pub const SPLIT_HIGH_SUFFIX: &str = "_MSB";

/// A message of the database with its signal decoders.
#[derive(Clone, Debug, PartialEq)]
pub struct Message {
    pub(crate) id: u32,
    pub(crate) extended: bool,
    pub(crate) name: String,
    pub(crate) size: usize,
    pub(crate) transmitter: Option<String>,
    pub(crate) cycle_time_ms: Option<u64>,
    pub(crate) comment: Option<String>,
    pub(crate) signals: Vec<Signal>,
    pub(crate) multiplexor: Option<usize>,
    pub(crate) e2e: Option<E2e>,
}

impl Message {
    /// CAN id; extended ids carry bit 31 (`CAN_EFF_FLAG`), as in `can-dbc`'s `MessageId::raw`.
    pub const fn id(&self) -> u32 {
        self.id
    }

    /// The id without the extended flag.
    pub const fn arbitration_id(&self) -> u32 {
        self.id & 0x1FFF_FFFF
    }

    pub const fn is_extended(&self) -> bool {
        self.extended
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Declared data length in bytes (the DLC of classic CAN).
    pub const fn size(&self) -> usize {
        self.size
    }

    pub fn transmitter(&self) -> Option<&str> {
        self.transmitter.as_deref()
    }

    /// `GenMsgCycleTime` of the message (or the attribute's default), in milliseconds.
    pub const fn cycle_time_ms(&self) -> Option<u64> {
        self.cycle_time_ms
    }

    pub fn comment(&self) -> Option<&str> {
        self.comment.as_deref()
    }

    #[inline]
    pub fn signals(&self) -> &[Signal] {
        &self.signals
    }

    pub fn signal(&self, name: &str) -> Option<&Signal> {
        self.signals.iter().find(|s| s.name == name)
    }

    pub fn signal_index(&self, name: &str) -> Option<usize> {
        self.signals.iter().position(|s| s.name == name)
    }

    pub fn signal_mut(&mut self, name: &str) -> Option<&mut Signal> {
        self.signals.iter_mut().find(|s| s.name == name)
    }

    /// Rejects frames whose length differs from the declared size.
    #[inline]
    pub fn check_len(&self, data: &[u8]) -> Result<(), DlcError> {
        if data.len() == self.size {
            Ok(())
        } else {
            Err(DlcError::WrongDlc {
                expected: self.size,
                found: data.len(),
            })
        }
    }

    /// E2E protection found by the naming convention at load time, or set with [`Self::set_e2e`].
    pub const fn e2e(&self) -> Option<&E2e> {
        self.e2e.as_ref()
    }

    /// Replaces (or removes) the message's E2E protection.
    pub fn set_e2e(&mut self, e2e: Option<E2e>) {
        self.e2e = e2e;
    }

    /// E2E protection from explicitly named signals, for DBCs that do not follow the
    /// `<PFX>_AliveCounter` / `<PFX>_Checksum` convention.
    pub fn e2e_with(&self, counter_name: &str, checksum_name: &str) -> Result<E2e, E2eConfigError> {
        let find = |name: &str| {
            self.signal(name)
                .ok_or_else(|| E2eConfigError::NoSuchSignal {
                    message: self.name.clone(),
                    signal: name.to_owned(),
                })
        };
        E2e::new(find(counter_name)?, find(checksum_name)?)
    }

    /// E2E protection by `profile` from explicitly named signals; `counter_name` may be
    /// `None` where the profile has no counter (Toyota).
    pub fn e2e_profile(
        &self,
        profile: Profile,
        counter_name: Option<&str>,
        checksum_name: &str,
    ) -> Result<E2e, E2eConfigError> {
        let find = |name: &str| {
            self.signal(name)
                .ok_or_else(|| E2eConfigError::NoSuchSignal {
                    message: self.name.clone(),
                    signal: name.to_owned(),
                })
        };
        let counter = counter_name.map(find).transpose()?;
        E2e::with_profile(profile, counter, find(checksum_name)?)
    }

    /// E2E protection by `profile` from names as a config gives them, or opendbc's when
    /// none are given. A name `N` is the signal `N`, or the pair `N_LSB` / `N_MSB` (a value
    /// split in two, low bits first) where there is no signal `N`. Without a name the
    /// checksum is [`DEFAULT_CHECKSUM_SIGNAL`], else the message's one `*Checksum_LSB` /
    /// `*Checksum_MSB` pair; the counter is [`DEFAULT_COUNTER_SIGNAL`] or the one
    /// `*Counter_LSB` / `*Counter_MSB` pair, and none if the message has neither.
    pub fn e2e_profile_named(
        &self,
        profile: Profile,
        counter_name: Option<&str>,
        checksum_name: Option<&str>,
    ) -> Result<E2e, E2eConfigError> {
        let missing = |name: &str| E2eConfigError::NoSuchSignal {
            message: self.name.clone(),
            signal: name.to_owned(),
        };
        let checksum = match checksum_name {
            Some(n) => self.field_signals(n).ok_or_else(|| missing(n))?,
            None => self
                .field_signals(DEFAULT_CHECKSUM_SIGNAL)
                .or_else(|| self.split_pair_ending("checksum"))
                .ok_or_else(|| {
                    missing(&format!(
                        "{DEFAULT_CHECKSUM_SIGNAL} (nor exactly one *Checksum{SPLIT_LOW_SUFFIX} / \
                         *Checksum{SPLIT_HIGH_SUFFIX} pair)"
                    ))
                })?,
        };
        let counter = match counter_name {
            Some(n) => Some(self.field_signals(n).ok_or_else(|| missing(n))?),
            None => self
                .field_signals(DEFAULT_COUNTER_SIGNAL)
                .or_else(|| self.split_pair_ending("counter")),
        };
        E2e::with_fields(profile, counter, checksum)
    }

    /// The signal `name`, or the split pair `name_LSB` / `name_MSB`.
    fn field_signals(&self, name: &str) -> Option<FieldSignals<'_>> {
        if let Some(s) = self.signal(name) {
            return Some(FieldSignals::One(s));
        }
        let low = self.signal(&format!("{name}{SPLIT_LOW_SUFFIX}"))?;
        let high = self.signal(&format!("{name}{SPLIT_HIGH_SUFFIX}"))?;
        Some(FieldSignals::Split { low, high })
    }

    /// The one `<N>_LSB` / `<N>_MSB` pair whose `<N>` ends in `ending` (any case); `None`
    /// if there is none or more than one.
    fn split_pair_ending(&self, ending: &str) -> Option<FieldSignals<'_>> {
        let mut pairs = self.signals.iter().filter_map(|s| {
            let stem = s.name().strip_suffix(SPLIT_LOW_SUFFIX)?;
            if !stem.to_ascii_lowercase().ends_with(ending) {
                return None;
            }
            let high = self.signal(&format!("{stem}{SPLIT_HIGH_SUFFIX}"))?;
            Some(FieldSignals::Split { low: s, high })
        });
        let first = pairs.next()?;
        pairs.next().is_none().then_some(first)
    }

    /// E2E protection by the naming convention: exactly one `<PFX>_AliveCounter` with a
    /// matching `<PFX>_Checksum`. `Ok(None)` when the message has no such pair.
    pub fn e2e_by_convention(&self) -> Result<Option<E2e>, E2eConfigError> {
        let mut found = None;
        for counter in &self.signals {
            let Some(prefix) = counter.name.strip_suffix(ALIVE_COUNTER_SUFFIX) else {
                continue;
            };
            let checksum_name = format!("{prefix}{CHECKSUM_SUFFIX}");
            if let Some(checksum) = self.signal(&checksum_name) {
                if found.is_some() {
                    // Two counter/checksum pairs: ambiguous, let the user say which.
                    return Ok(None);
                }
                found = Some(E2e::new(counter, checksum)?);
            }
        }
        Ok(found)
    }

    /// Writes the alive counter and checksum with the message's own id.
    #[inline]
    pub fn protect(&self, data: &mut [u8], counter: u8) -> Result<(), E2eError> {
        self.e2e
            .as_ref()
            .ok_or(E2eError::NotProtected)?
            .protect(self.id, data, counter)
    }

    /// Checks the checksum with the message's own id and returns the alive counter.
    #[inline]
    pub fn check(&self, data: &[u8]) -> Result<u8, E2eError> {
        self.e2e
            .as_ref()
            .ok_or(E2eError::NotProtected)?
            .check(self.id, data)
    }

    /// Whether signal `index` is present in `data` (always, unless it is multiplexed).
    pub fn is_present(&self, index: usize, data: &[u8]) -> Result<bool, DecodeError> {
        let Some(signal) = self.signals.get(index) else {
            return Ok(false);
        };
        match (signal.multiplex, self.multiplexor) {
            (Multiplex::Muxed(value), Some(switch)) => match self.signals.get(switch) {
                Some(s) => Ok(s.decode_raw(data)? == value),
                None => Ok(false),
            },
            (Multiplex::Muxed(_), None) => Ok(false),
            _ => Ok(true),
        }
    }

    /// Decodes signal `index`, reporting [`DecodeError::MuxInactive`] for a multiplexed
    /// signal whose switch value does not select it.
    pub fn decode_signal(&self, index: usize, data: &[u8]) -> Result<f64, DecodeError> {
        let Some(signal) = self.signals.get(index) else {
            return Err(DecodeError::MuxInactive);
        };
        if !matches!(signal.multiplex, Multiplex::Muxed(_)) || self.is_present(index, data)? {
            signal.decode(data)
        } else {
            Err(DecodeError::MuxInactive)
        }
    }

    /// Every signal present in `data` with its decoded value, without allocating.
    pub fn decode_all<'a>(
        &'a self,
        data: &'a [u8],
    ) -> impl Iterator<Item = (&'a Signal, Result<f64, DecodeError>)> + 'a {
        self.signals
            .iter()
            .enumerate()
            .filter(move |(i, _)| self.is_present(*i, data).unwrap_or(true))
            .map(move |(_, s)| (s, s.decode(data)))
    }
}
