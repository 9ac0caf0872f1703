//! CRC-16/CCITT-FALSE (a.k.a. CRC-16/IBM-3740): poly 0x1021, init 0xFFFF, no reflection,
//! xorout 0. Check value: CRC of ASCII `123456789` = 0x29B1.

/// The generator polynomial (x^16 + x^12 + x^5 + 1, MSB-first, top bit implicit).
pub const CRC16_POLY: u16 = 0x1021;
/// The register's initial value.
pub const CRC16_INIT: u16 = 0xFFFF;
/// The CRC of the nine ASCII bytes `123456789`.
pub const CRC16_CHECK: u16 = 0x29B1;

/// One byte-step table, built at compile time from the bitwise algorithm (512 bytes).
const TABLE: [u16; 256] = {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ CRC16_POLY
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

/// The CRC of `data` (table-driven).
pub fn crc16(data: &[u8]) -> u16 {
    crc16_update(CRC16_INIT, data)
}

/// Continues a CRC computation: `crc16_update(crc16(a), b) == crc16(a ++ b)`.
pub fn crc16_update(mut crc: u16, data: &[u8]) -> u16 {
    for &byte in data {
        crc = (crc << 8) ^ TABLE[usize::from((crc >> 8) as u8 ^ byte)];
    }
    crc
}

/// The CRC of `data`, computed bit by bit: the reference the README gives firmware authors.
pub fn crc16_bitwise(data: &[u8]) -> u16 {
    let mut crc = CRC16_INIT;
    for &byte in data {
        crc ^= u16::from(byte) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ CRC16_POLY
            } else {
                crc << 1
            };
        }
    }
    crc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value() {
        assert_eq!(crc16(b"123456789"), CRC16_CHECK);
        assert_eq!(crc16_bitwise(b"123456789"), CRC16_CHECK);
        assert_eq!(crc16(b""), CRC16_INIT);
        assert_eq!(crc16_update(crc16(b"1234"), b"56789"), CRC16_CHECK);
    }
}
