//! CRC tables for the E2E profiles, built at compile time (MSB-first, not reflected).
//!
//! By hand rather than through the `crc` crate's digest: a per-frame digest with several
//! `update` calls was a third of the cost of protecting an output frame. The tests check
//! every table against that crate.

// Statics, not consts: a const would copy the table on every use.

/// CRC-8/SAE-J1850 polynomial 0x1D (today's `crc8-j1850`, AUTOSAR profile 1).
pub(crate) static CRC8_J1850: [u8; 256] = crc8_table(0x1D);
/// CRC-8H2F polynomial 0x2F (AUTOSAR profile 2, Volkswagen MQB).
pub(crate) static CRC8_H2F: [u8; 256] = crc8_table(0x2F);
/// CRC-16 polynomial 0x1021 (CCITT-FALSE for AUTOSAR profile 5, XMODEM for Hyundai CAN-FD:
/// same table, different start value).
pub(crate) static CRC16_1021: [u16; 256] = crc16_table(0x1021);

// Indexing in const evaluation: out of range would fail the build, not panic at run time.
#[allow(clippy::indexing_slicing)]
const fn crc8_table(poly: u8) -> [u8; 256] {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u8;
        let mut bit = 0;
        while bit < 8 {
            c = if c & 0x80 != 0 {
                (c << 1) ^ poly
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

#[allow(clippy::indexing_slicing)]
const fn crc16_table(poly: u16) -> [u16; 256] {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            c = if c & 0x8000 != 0 {
                (c << 1) ^ poly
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

/// One CRC-8 step with `table`.
#[inline]
pub(crate) fn crc8_step(table: &[u8; 256], crc: u8, byte: u8) -> u8 {
    // A u8 always indexes a 256-entry table: the fallback is never taken (and compiled out).
    table
        .get(usize::from(crc ^ byte))
        .copied()
        .unwrap_or_default()
}

/// CRC-8 register after `bytes`, starting from `crc` (no final xor).
#[inline]
pub(crate) fn crc8(table: &[u8; 256], crc: u8, bytes: &[u8]) -> u8 {
    bytes.iter().fold(crc, |c, &b| crc8_step(table, c, b))
}

/// One CRC-16 (poly 0x1021) step.
#[inline]
pub(crate) fn crc16_step(crc: u16, byte: u8) -> u16 {
    let i = usize::from((crc >> 8) as u8 ^ byte);
    (crc << 8) ^ CRC16_1021.get(i).copied().unwrap_or_default()
}

/// CRC-16 register after `bytes`, starting from `crc` (no final xor).
#[inline]
pub(crate) fn crc16(crc: u16, bytes: &[u8]) -> u16 {
    bytes.iter().fold(crc, |c, &b| crc16_step(c, b))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic byte strings of every length up to 10.
    fn samples() -> impl Iterator<Item = Vec<u8>> {
        (0u32..3000).map(|seed| {
            // A cheap LCG spreads the bytes.
            let mut x = seed.wrapping_mul(2_654_435_761);
            (0..seed % 11)
                .map(|_| {
                    x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
                    (x >> 24) as u8
                })
                .collect()
        })
    }

    #[test]
    fn tables_match_the_crc_crate() {
        let j1850 = crc::Crc::<u8>::new(&crc::CRC_8_SAE_J1850);
        let h2f = crc::Crc::<u8>::new(&crc::CRC_8_AUTOSAR);
        let ccitt = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);
        let xmodem = crc::Crc::<u16>::new(&crc::CRC_16_XMODEM);
        for bytes in samples() {
            assert_eq!(
                crc8(&CRC8_J1850, 0xFF, &bytes) ^ 0xFF,
                j1850.checksum(&bytes),
                "{bytes:02X?}"
            );
            assert_eq!(
                crc8(&CRC8_H2F, 0xFF, &bytes) ^ 0xFF,
                h2f.checksum(&bytes),
                "{bytes:02X?}"
            );
            assert_eq!(
                crc16(0xFFFF, &bytes),
                ccitt.checksum(&bytes),
                "{bytes:02X?}"
            );
            assert_eq!(crc16(0, &bytes), xmodem.checksum(&bytes), "{bytes:02X?}");
        }
    }
}
