//! The CRC parameters and check value the README states.

use softworm_firmware_proto::*;

#[test]
fn check_value_of_123456789() {
    assert_eq!(crc16(b"123456789"), 0x29B1);
    assert_eq!(crc16_bitwise(b"123456789"), 0x29B1);
    assert_eq!(CRC16_CHECK, 0x29B1);
    assert_eq!(CRC16_POLY, 0x1021);
    assert_eq!(CRC16_INIT, 0xFFFF);
}

#[test]
fn crc_of_empty_input_is_init() {
    assert_eq!(crc16(&[]), 0xFFFF);
}

#[test]
fn crc_is_stored_little_endian_in_frames() {
    // Heartbeat seq=0x0010 counter=0x0042: raw 02 10 00 42 00, CRC 0x2586 -> 86 25.
    let raw = [0x02, 0x10, 0x00, 0x42, 0x00];
    assert_eq!(crc16(&raw), 0x2586);
    let mut out = [0u8; SERIAL_MAX_RAW];
    let msg = Message::Heartbeat(Heartbeat {
        seq: 0x0010,
        counter: 0x0042,
    });
    let n = encode_serial_raw(&msg, &mut out).unwrap();
    assert_eq!(&out[..n], &[0x02, 0x10, 0x00, 0x42, 0x00, 0x86, 0x25]);
}
