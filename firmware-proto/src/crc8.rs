//! CRC-8/AUTOSAR: poly 0x2F, init 0xFF, no reflection, xorout 0xFF. Check value: CRC of ASCII
//! `123456789` = 0xDF. It is the check byte of the checked CAN encoding (protocol 1.1).
//!
//! Chosen over CRC-8/SAE-J1850 (0x1D) for its Hamming distance 4 on messages up to 119 data
//! bits, which covers every checked frame but the sample (152 bits, distance 3).

/// The generator polynomial (x^8 + x^5 + x^3 + x^2 + x + 1, MSB-first, top bit implicit).
pub const CRC8_POLY: u8 = 0x2F;
/// The register's initial value.
pub const CRC8_INIT: u8 = 0xFF;
/// XORed into the register at the end.
pub const CRC8_XOROUT: u8 = 0xFF;
/// The CRC-8 of the nine ASCII bytes `123456789`.
pub const CRC8_CHECK: u8 = 0xDF;

/// One byte-step table, built at compile time from the bitwise algorithm (256 bytes).
const TABLE: [u8; 256] = {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = i as u8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ CRC8_POLY
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
};

/// The CRC-8 of `data` (table-driven).
pub fn crc8(data: &[u8]) -> u8 {
    crc8_finish(crc8_update(CRC8_INIT, data))
}

/// Continues a CRC-8 computation on the raw register (start from [`CRC8_INIT`], finish with
/// [`crc8_finish`]): for checks over several frames.
pub fn crc8_update(mut reg: u8, data: &[u8]) -> u8 {
    for &byte in data {
        reg = TABLE[usize::from(reg ^ byte)];
    }
    reg
}

/// The final XOR of a CRC-8 register.
pub const fn crc8_finish(reg: u8) -> u8 {
    reg ^ CRC8_XOROUT
}

/// The CRC-8 of `data`, computed bit by bit: the reference the README gives firmware authors.
pub fn crc8_bitwise(data: &[u8]) -> u8 {
    let mut crc = CRC8_INIT;
    for &byte in data {
        crc ^= byte;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ CRC8_POLY
            } else {
                crc << 1
            };
        }
    }
    crc ^ CRC8_XOROUT
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value() {
        assert_eq!(crc8(b"123456789"), CRC8_CHECK);
        assert_eq!(crc8_bitwise(b"123456789"), CRC8_CHECK);
        assert_eq!(crc8(b""), 0x00);
        assert_eq!(
            crc8_finish(crc8_update(crc8_update(CRC8_INIT, b"1234"), b"56789")),
            CRC8_CHECK
        );
    }

    #[test]
    fn table_matches_bitwise() {
        for a in 0..=255u8 {
            for b in [0u8, 1, 0x7F, 0x80, 0xFF] {
                assert_eq!(crc8(&[a, b]), crc8_bitwise(&[a, b]));
            }
        }
    }
}
