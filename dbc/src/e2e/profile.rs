//! The checksum algorithms: what each profile feeds its CRC or sum, and the per-message
//! parameters (AUTOSAR data IDs, Volkswagen's per-message constants) it needs.

use std::fmt;
use std::str::FromStr;

use super::crc::{CRC8_H2F, CRC8_J1850, crc8, crc8_step, crc16};

/// An E2E checksum algorithm with its per-message parameters. `Copy` and heap-free: it is
/// held in every protected message and evaluated once per frame.
///
/// "The checksum's bytes" below are the bytes the checksum signal occupies; they are left
/// out of the byte-wise algorithms. The 4-bit ones (Honda, Hyundai) count the checksum's
/// own bits as zero instead, since the checksum shares its byte with other fields.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Profile {
    /// estimatord's own scheme (the default): CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout
    /// 0xFF) over the CAN id's low and high byte, then every data byte but the checksum's.
    Crc8J1850,
    /// AUTOSAR E2E profile 1: CRC-8/SAE-J1850 polynomial with start value 0x00 and no final
    /// xor over the 16-bit data ID (bytes per [`P1DataIdMode`]), then every data byte but
    /// the checksum's. 4-bit counter.
    AutosarP1 { data_id: u16, mode: P1DataIdMode },
    /// AUTOSAR E2E profile 2: CRC-8H2F (poly 0x2F, init 0xFF, xorout 0xFF) over every data
    /// byte but the checksum's, then `data_ids[counter]`. 4-bit counter.
    AutosarP2 { data_ids: [u8; 16] },
    /// AUTOSAR E2E profile 5: CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no xorout) over
    /// every data byte but the checksum's two, then the data ID's low and high byte. The CRC
    /// is stored little-endian; 8-bit counter.
    AutosarP5 { data_id: u16 },
    /// Toyota: the sum of the id's bytes, the data length and every data byte but the
    /// checksum's, modulo 256. Usually no counter.
    Toyota,
    /// Honda: 4-bit checksum. The sum of the id's nibbles and the data's nibbles (checksum
    /// bits as zero), subtracted from 8, plus 3 for extended ids, modulo 16. 2-bit counter.
    Honda,
    /// Volkswagen MQB/MEB: AUTOSAR profile 2 whose data-ID list is a per-message constant
    /// table (opendbc's `VOLKSWAGEN_MQB_MEB_CONSTANTS`, see [`vw_mqb_data_ids`]). Without a
    /// table the constant step is skipped, as opendbc does.
    VwMqb { data_ids: Option<[u8; 16]> },
    /// Hyundai/Kia classic CAN (TCS13, EMS16, SCC12, ...): 4-bit checksum, 16 minus the sum
    /// of the nibbles of the first `covered` data bytes (checksum bits as zero), modulo 16.
    /// `covered` is 7 for TCS13 (0x394), whose last byte is not summed, else the whole frame.
    Hyundai { covered: u8 },
    /// Hyundai/Kia `WHL_SPD11` (0x386), the wheel speeds: the number of set bits in the
    /// frame, leaving out the checksum's and the counter's, xor 9, modulo 16. Checksum and
    /// counter are 4 bits each, split over two 2-bit signals (low bits first).
    HyundaiBitCount,
    /// Hyundai/Kia CAN-FD: CRC-16/XMODEM (poly 0x1021, init 0) over every data byte but the
    /// checksum's two, then the id's low and high byte, xored with a constant per frame
    /// length (8, 16, 24, 32 bytes). Stored little-endian.
    HyundaiCanFd,
    /// Subaru (global platform): the sum of the id's bytes and every data byte but the
    /// checksum's, modulo 256.
    Subaru,
}

/// Which data-ID bytes AUTOSAR profile 1 puts into its CRC.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum P1DataIdMode {
    /// Low byte, then high byte (`E2E_P01_DATAID_BOTH`).
    #[default]
    Both,
    /// Low byte for even counters, high byte for odd ones (`E2E_P01_DATAID_ALT`).
    Alternating,
    /// The low byte only (`E2E_P01_DATAID_LOW`).
    Low,
}

impl FromStr for P1DataIdMode {
    type Err = UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "both" => Ok(Self::Both),
            "alternating" => Ok(Self::Alternating),
            "low" => Ok(Self::Low),
            _ => Err(UnknownName {
                name: s.to_owned(),
                expected: "\"both\", \"alternating\" or \"low\"",
            }),
        }
    }
}

/// A profile or mode name that is not one of the known ones.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown name {name:?}: expected one of {expected}")]
pub struct UnknownName {
    pub name: String,
    pub expected: &'static str,
}

/// A profile by name, before its parameters are known (what a config file names).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ProfileKind {
    /// No protection at all: the message carries no E2E (`Option<E2e>::None`).
    None,
    Crc8J1850,
    AutosarP1,
    AutosarP2,
    AutosarP5,
    Toyota,
    Honda,
    VwMqb,
    Hyundai,
    HyundaiCanFd,
    Subaru,
}

impl ProfileKind {
    /// Every kind, in the order the docs list them.
    pub const ALL: [Self; 11] = [
        Self::None,
        Self::Crc8J1850,
        Self::AutosarP1,
        Self::AutosarP2,
        Self::AutosarP5,
        Self::Toyota,
        Self::Honda,
        Self::VwMqb,
        Self::Hyundai,
        Self::HyundaiCanFd,
        Self::Subaru,
    ];

    const NAMES: &'static str = "\"none\", \"crc8-j1850\", \"autosar-p1\", \"autosar-p2\", \
        \"autosar-p5\", \"toyota\", \"honda\", \"vw-mqb\", \"hyundai\", \"hyundai-canfd\", \
        \"subaru\"";

    /// The name used in config files.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Crc8J1850 => "crc8-j1850",
            Self::AutosarP1 => "autosar-p1",
            Self::AutosarP2 => "autosar-p2",
            Self::AutosarP5 => "autosar-p5",
            Self::Toyota => "toyota",
            Self::Honda => "honda",
            Self::VwMqb => "vw-mqb",
            Self::Hyundai => "hyundai",
            Self::HyundaiCanFd => "hyundai-canfd",
            Self::Subaru => "subaru",
        }
    }

    /// Whether frames of this kind must carry an alive counter.
    pub const fn needs_counter(self) -> bool {
        matches!(
            self,
            Self::Crc8J1850 | Self::AutosarP1 | Self::AutosarP2 | Self::AutosarP5 | Self::VwMqb
        )
    }

    /// Whether the kind takes a 16-bit `data_id` (and needs one).
    pub const fn takes_data_id(self) -> bool {
        matches!(self, Self::AutosarP1 | Self::AutosarP5)
    }

    /// Whether the kind takes a 16-entry data-ID list (required for profile 2, optional for
    /// Volkswagen, whose lists come from opendbc's table by message id).
    pub const fn takes_data_id_list(self) -> bool {
        matches!(self, Self::AutosarP2 | Self::VwMqb)
    }

    /// The profile for a message with CAN id `id` (extended ids with bit 31, as
    /// [`crate::Message::id`]); `Ok(None)` for [`Self::None`].
    pub fn profile(
        self,
        id: u32,
        params: &ProfileParams,
    ) -> Result<Option<Profile>, MissingParameter> {
        let missing = |parameter| MissingParameter {
            profile: self.as_str(),
            parameter,
        };
        Ok(Some(match self {
            Self::None => return Ok(None),
            Self::Crc8J1850 => Profile::Crc8J1850,
            Self::AutosarP1 => Profile::AutosarP1 {
                data_id: params.data_id.ok_or(missing("data_id"))?,
                mode: params.p1_mode,
            },
            Self::AutosarP2 => Profile::AutosarP2 {
                data_ids: params.data_id_list.ok_or(missing("data_id_list"))?,
            },
            Self::AutosarP5 => Profile::AutosarP5 {
                data_id: params.data_id.ok_or(missing("data_id"))?,
            },
            Self::Toyota => Profile::Toyota,
            Self::Honda => Profile::Honda,
            Self::VwMqb => Profile::VwMqb {
                data_ids: params
                    .data_id_list
                    .or_else(|| vw_mqb_data_ids(id & 0x1FFF_FFFF)),
            },
            Self::Hyundai if id == HYUNDAI_WHL_SPD11 => Profile::HyundaiBitCount,
            Self::Hyundai => Profile::Hyundai {
                covered: if id == HYUNDAI_TCS13 { 7 } else { 64 },
            },
            Self::HyundaiCanFd => Profile::HyundaiCanFd,
            Self::Subaru => Profile::Subaru,
        }))
    }
}

impl fmt::Display for ProfileKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for ProfileKind {
    type Err = UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| UnknownName {
                name: s.to_owned(),
                expected: Self::NAMES,
            })
    }
}

/// Parameters a [`ProfileKind`] may need to become a [`Profile`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ProfileParams {
    /// AUTOSAR profiles 1 and 5.
    pub data_id: Option<u16>,
    /// AUTOSAR profile 1.
    pub p1_mode: P1DataIdMode,
    /// AUTOSAR profile 2; overrides opendbc's table for Volkswagen.
    pub data_id_list: Option<[u8; 16]>,
}

/// A profile was named without a parameter it needs.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("profile {profile} needs `{parameter}`")]
pub struct MissingParameter {
    pub profile: &'static str,
    pub parameter: &'static str,
}

/// Hyundai TCS13 (brake/traction status), whose checksum leaves the last byte out.
const HYUNDAI_TCS13: u32 = 0x394;
/// Hyundai WHL_SPD11 (wheel speeds), whose checksum is a bit count.
const HYUNDAI_WHL_SPD11: u32 = 0x386;

impl Profile {
    /// The kind this profile is of.
    pub const fn kind(&self) -> ProfileKind {
        match self {
            Self::Crc8J1850 => ProfileKind::Crc8J1850,
            Self::AutosarP1 { .. } => ProfileKind::AutosarP1,
            Self::AutosarP2 { .. } => ProfileKind::AutosarP2,
            Self::AutosarP5 { .. } => ProfileKind::AutosarP5,
            Self::Toyota => ProfileKind::Toyota,
            Self::Honda => ProfileKind::Honda,
            Self::VwMqb { .. } => ProfileKind::VwMqb,
            Self::Hyundai { .. } | Self::HyundaiBitCount => ProfileKind::Hyundai,
            Self::HyundaiCanFd => ProfileKind::HyundaiCanFd,
            Self::Subaru => ProfileKind::Subaru,
        }
    }

    /// Width of the checksum field in bits.
    pub const fn checksum_bits(&self) -> u8 {
        match self {
            Self::AutosarP5 { .. } | Self::HyundaiCanFd => 16,
            Self::Honda | Self::Hyundai { .. } | Self::HyundaiBitCount => 4,
            _ => 8,
        }
    }

    /// Whether frames must carry an alive counter: the kind's rule, and WHL_SPD11's bit
    /// count, which leaves the counter's bits out (without one they would be counted).
    pub const fn needs_counter(&self) -> bool {
        self.kind().needs_counter() || matches!(self, Self::HyundaiBitCount)
    }

    /// Required counter width in bits, if the profile fixes one (else 1..=8 is allowed).
    pub const fn counter_bits(&self) -> Option<u8> {
        match self {
            Self::AutosarP1 { .. }
            | Self::AutosarP2 { .. }
            | Self::VwMqb { .. }
            | Self::HyundaiBitCount => Some(4),
            Self::AutosarP5 { .. } => Some(8),
            _ => None,
        }
    }

    /// Whether the checksum is computed over bytes with the checksum's bits zeroed (true)
    /// or over the bytes outside the checksum (false).
    pub(crate) const fn masked(&self) -> bool {
        matches!(
            self,
            Self::Honda | Self::Hyundai { .. } | Self::HyundaiBitCount
        )
    }

    /// Whether the counter's bits are zeroed too (a masked profile that does not cover its
    /// own counter).
    pub(crate) const fn leaves_counter_out(&self) -> bool {
        matches!(self, Self::HyundaiBitCount)
    }

    /// The checksum of `data` (`masked`: `data` with the checksum's bits zeroed, and the
    /// counter's where [`Self::leaves_counter_out`], for the 4-bit profiles;
    /// `before`/`after`: the bytes around the checksum's, for the others). `counter` is the
    /// frame's counter value (0 without one).
    #[inline]
    pub(crate) fn compute(&self, id: u32, frame: Frame<'_>, counter: u8) -> u16 {
        let Frame {
            len,
            before,
            after,
            masked,
        } = frame;
        let raw_id = id & 0x1FFF_FFFF;
        match *self {
            Self::Crc8J1850 => crc8_j1850(id, before, after),
            Self::AutosarP1 { data_id, mode } => {
                let [lo, hi] = data_id.to_le_bytes();
                let c = match mode {
                    P1DataIdMode::Both => crc8(&CRC8_J1850, 0, &[lo, hi]),
                    P1DataIdMode::Alternating if counter % 2 == 0 => crc8_step(&CRC8_J1850, 0, lo),
                    P1DataIdMode::Alternating => crc8_step(&CRC8_J1850, 0, hi),
                    P1DataIdMode::Low => crc8_step(&CRC8_J1850, 0, lo),
                };
                u16::from(crc8(&CRC8_J1850, crc8(&CRC8_J1850, c, before), after))
            }
            Self::AutosarP2 { data_ids } => u16::from(p2(before, after, Some(&data_ids), counter)),
            Self::VwMqb { data_ids } => u16::from(p2(before, after, data_ids.as_ref(), counter)),
            Self::AutosarP5 { data_id } => {
                crc16(crc16(crc16(0xFFFF, before), after), &data_id.to_le_bytes())
            }
            Self::HyundaiCanFd => {
                let c = crc16(crc16(0, before), after);
                let c = crc16(c, &[(raw_id & 0xFF) as u8, ((raw_id >> 8) & 0xFF) as u8]);
                c ^ match len {
                    8 => 0x5F29,
                    16 => 0x041D,
                    24 => 0x819D,
                    32 => 0x9F5B,
                    _ => 0,
                }
            }
            Self::Toyota => {
                // opendbc adds the data length as an integer before the 8-bit wrap.
                let s = id_byte_sum(raw_id) + len as u32 + byte_sum(before) + byte_sum(after);
                (s & 0xFF) as u16
            }
            Self::Subaru => {
                let s = id_byte_sum(raw_id) + byte_sum(before) + byte_sum(after);
                (s & 0xFF) as u16
            }
            Self::Honda => {
                let mut s: u32 = 0;
                let mut a = raw_id;
                while a != 0 {
                    s += a & 0xF;
                    a >>= 4;
                }
                s += nibble_sum(masked);
                // opendbc: extended when the address does not fit 11 bits.
                let extended = raw_id > 0x7FF;
                let s = 8u32
                    .wrapping_sub(s)
                    .wrapping_add(if extended { 3 } else { 0 });
                (s & 0xF) as u16
            }
            Self::Hyundai { covered } => {
                let n = usize::from(covered).min(masked.len());
                let s = nibble_sum(masked.get(..n).unwrap_or(masked));
                ((16 - s % 16) % 16) as u16
            }
            Self::HyundaiBitCount => {
                let bits: u32 = masked.iter().map(|b| b.count_ones()).sum();
                ((bits ^ 9) & 0xF) as u16
            }
        }
    }
}

/// What [`Profile::compute`] reads from a frame.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Frame<'a> {
    pub len: usize,
    pub before: &'a [u8],
    pub after: &'a [u8],
    pub masked: &'a [u8],
}

/// [`Profile::Crc8J1850`]: CRC-8/SAE-J1850 over the id's low and high byte, then the bytes
/// before and after the checksum's.
#[inline]
pub(crate) fn crc8_j1850(id: u32, before: &[u8], after: &[u8]) -> u16 {
    let c = crc8(
        &CRC8_J1850,
        0xFF,
        &[(id & 0xFF) as u8, ((id >> 8) & 0xFF) as u8],
    );
    let c = crc8(&CRC8_J1850, crc8(&CRC8_J1850, c, before), after);
    u16::from(c ^ 0xFF)
}

/// AUTOSAR profile 2 / Volkswagen: CRC8H2F over the data, then the counter's data ID.
#[inline]
fn p2(before: &[u8], after: &[u8], data_ids: Option<&[u8; 16]>, counter: u8) -> u8 {
    let c = crc8(&CRC8_H2F, crc8(&CRC8_H2F, 0xFF, before), after);
    let c = match data_ids.and_then(|ids| ids.get(usize::from(counter & 0x0F))) {
        Some(&d) => crc8_step(&CRC8_H2F, c, d),
        None => c,
    };
    c ^ 0xFF
}

/// The id's bytes summed as opendbc does (`while addr: s += addr & 0xFF; addr >>= 8`).
#[inline]
fn id_byte_sum(id: u32) -> u32 {
    id.to_le_bytes().iter().map(|&b| u32::from(b)).sum()
}

#[inline]
fn byte_sum(bytes: &[u8]) -> u32 {
    bytes.iter().map(|&b| u32::from(b)).sum()
}

#[inline]
fn nibble_sum(bytes: &[u8]) -> u32 {
    bytes
        .iter()
        .map(|&b| u32::from(b & 0xF) + u32::from(b >> 4))
        .sum()
}

/// Volkswagen MQB/MEB per-message data-ID lists, by arbitration id. Copied from opendbc's
/// `VOLKSWAGEN_MQB_MEB_CONSTANTS` (commaai/opendbc, `opendbc/car/volkswagen/mqbcan.py`,
/// commit 7343a66d46213d5f73528afc6c6db713ebd88a9d).
pub fn vw_mqb_data_ids(id: u32) -> Option<[u8; 16]> {
    const fn same(b: u8) -> [u8; 16] {
        [b; 16]
    }
    let list = match id {
        0x40 => same(0x40), // Airbag_01
        0x86 => same(0x86), // LWI_01
        0x9F => same(0xF5), // LH_EPS_03
        0xAD => [
            0x3F, 0x69, 0x39, 0xDC, 0x94, 0xF9, 0x14, 0x64, 0xD8, 0x6A, 0x34, 0xCE, 0xA2, 0x55,
            0xB5, 0x2C,
        ], // Getriebe_11
        0xDB => [
            0x09, 0xFA, 0xCA, 0x8E, 0x62, 0xD5, 0xD1, 0xF0, 0x31, 0xA0, 0xAF, 0xDA, 0x4D, 0x1A,
            0x0A, 0x97,
        ], // AWV_03
        0xFC => [
            0x77, 0x5C, 0xA0, 0x89, 0x4B, 0x7C, 0xBB, 0xD6, 0x1F, 0x6C, 0x4F, 0xF6, 0x20, 0x2B,
            0x43, 0xDD,
        ], // ESC_51
        0xFD => [
            0xB4, 0xEF, 0xF8, 0x49, 0x1E, 0xE5, 0xC2, 0xC0, 0x97, 0x19, 0x3C, 0xC9, 0xF1, 0x98,
            0xD6, 0x61,
        ], // ESP_21
        0x101 => same(0xAA), // ESP_02
        0x102 => [
            0xD7, 0x12, 0x85, 0x7E, 0x0B, 0x34, 0xFA, 0x16, 0x7A, 0x25, 0x2D, 0x8F, 0x04, 0x8E,
            0x5D, 0x35,
        ], // ESC_50
        0x106 => same(0x07), // ESP_05
        0x10B => [
            0x77, 0x5C, 0xA0, 0x89, 0x4B, 0x7C, 0xBB, 0xD6, 0x1F, 0x6C, 0x4F, 0xF6, 0x20, 0x2B,
            0x43, 0xDD,
        ], // Motor_51
        0x116 => same(0xAC), // ESP_10
        0x117 => same(0x16), // ACC_10
        0x120 => [
            0xC4, 0xE2, 0x4F, 0xE4, 0xF8, 0x2F, 0x56, 0x81, 0x9F, 0xE5, 0x83, 0x44, 0x05, 0x3F,
            0x97, 0xDF,
        ], // TSK_06
        0x121 => [
            0xE9, 0x65, 0xAE, 0x6B, 0x7B, 0x35, 0xE5, 0x5F, 0x4E, 0xC7, 0x86, 0xA2, 0xBB, 0xDD,
            0xEB, 0xB4,
        ], // Motor_20
        0x122 => [
            0x37, 0x7D, 0xF3, 0xA9, 0x18, 0x46, 0x6D, 0x4D, 0x3D, 0x71, 0x92, 0x9C, 0xE5, 0x32,
            0x10, 0xB9,
        ], // ACC_06
        0x126 => same(0xDA), // HCA_01
        0x12B => [
            0x6A, 0x38, 0xB4, 0x27, 0x22, 0xEF, 0xE1, 0xBB, 0xF8, 0x80, 0x84, 0x49, 0xC7, 0x9E,
            0x1E, 0x2B,
        ], // GRA_ACC_01
        0x12E => [
            0xF8, 0xE5, 0x97, 0xC9, 0xD6, 0x07, 0x47, 0x21, 0x66, 0xDD, 0xCF, 0x6F, 0xA1, 0x94,
            0x74, 0x63,
        ], // ACC_07
        0x139 => [
            0xED, 0x03, 0x1C, 0x13, 0xC6, 0x23, 0x78, 0x7A, 0x8B, 0x40, 0x14, 0x51, 0xBF, 0x68,
            0x32, 0xBA,
        ], // VMM_02
        0x13D => [
            0x20, 0xCA, 0x68, 0xD5, 0x1B, 0x31, 0xE2, 0xDA, 0x08, 0x0A, 0xD4, 0xDE, 0x9C, 0xE4,
            0x35, 0x5B,
        ], // QFK_01
        0x14C => [
            0x16, 0x35, 0x59, 0x15, 0x9A, 0x2A, 0x97, 0xB8, 0x0E, 0x4E, 0x30, 0xCC, 0xB3, 0x07,
            0x01, 0xAD,
        ], // Motor_54
        0x14D => [
            0x1A, 0x65, 0x81, 0x96, 0xC0, 0xDF, 0x11, 0x92, 0xD3, 0x61, 0xC6, 0x95, 0x8C, 0x29,
            0x21, 0xB5,
        ], // ACC_18
        0x187 => [
            0x7F, 0xED, 0x17, 0xC2, 0x7C, 0xEB, 0x44, 0x21, 0x01, 0xFA, 0xDB, 0x15, 0x4A, 0x6B,
            0x23, 0x05,
        ], // Motor_EV_01
        0x1A4 => [
            0x69, 0xBB, 0x54, 0xE6, 0x4E, 0x46, 0x8D, 0x7B, 0xEA, 0x87, 0xE9, 0xB3, 0x63, 0xCE,
            0xF8, 0xBF,
        ], // EA_01
        0x1AB => [
            0x13, 0x21, 0x9B, 0x6A, 0x9A, 0x62, 0xD4, 0x65, 0x18, 0xF1, 0xAB, 0x16, 0x32, 0x89,
            0xE7, 0x26,
        ], // ESP_33
        0x1F0 => [
            0x2F, 0x3C, 0x22, 0x60, 0x18, 0xEB, 0x63, 0x76, 0xC5, 0x91, 0x0F, 0x27, 0x34, 0x04,
            0x7F, 0x02,
        ], // EA_02
        0x20A => [
            0x9D, 0xE8, 0x36, 0xA1, 0xCA, 0x3B, 0x1D, 0x33, 0xE0, 0xD5, 0xBB, 0x5F, 0xAE, 0x3C,
            0x31, 0x9F,
        ], // EML_06
        0x25D => [
            0xDA, 0x6B, 0x0E, 0xB2, 0x78, 0xBD, 0x5A, 0x81, 0x7B, 0xD6, 0x41, 0x39, 0x76, 0xB6,
            0xD7, 0x35,
        ], // KLR_01
        0x26B => [
            0xCE, 0xCC, 0xBD, 0x69, 0xA1, 0x3C, 0x18, 0x76, 0x0F, 0x04, 0xF2, 0x3A, 0x93, 0x24,
            0x19, 0x51,
        ], // TA_01
        0x30C => same(0x0F), // ACC_02
        0x30F => same(0x0C), // SWA_01
        0x324 => same(0x27), // ACC_04
        0x3BE => [
            0x1F, 0x28, 0xC6, 0x85, 0xE6, 0xF8, 0xB0, 0x19, 0x5B, 0x64, 0x35, 0x21, 0xE4, 0xF7,
            0x9C, 0x24,
        ], // Motor_14
        0x3C0 => same(0xC3), // Klemmen_Status_01
        0x3D5 => [
            0xC5, 0x39, 0xC7, 0xF9, 0x92, 0xD8, 0x24, 0xCE, 0xF1, 0xB5, 0x7A, 0xC4, 0xBC, 0x60,
            0xE3, 0xD1,
        ], // Licht_Anf_01
        0x65D => [
            0xAC, 0xB3, 0xAB, 0xEB, 0x7A, 0xE1, 0x3B, 0xF7, 0x73, 0xBA, 0x7C, 0x9E, 0x06, 0x5F,
            0x02, 0xD9,
        ], // ESP_20
        _ => return None,
    };
    Some(list)
}
