//! SLCAN (Lawicel ASCII) framing for CAN links, on top of the `softworm-slcan` codec:
//! the commands a host sends to open an adapter, and frames as lines.

use softworm_firmware_proto::CanFrame;
pub use softworm_slcan::{Bitrate, Line, LineDecoder, LineError};

/// `O\r`: open the CAN channel.
pub const OPEN: &[u8] = b"O\r";
/// `C\r`: close the CAN channel.
pub const CLOSE: &[u8] = b"C\r";

/// The `Sn\r` command that sets `bitrate` (only accepted while the channel is closed).
pub fn bitrate_command(bitrate: Bitrate) -> Vec<u8> {
    softworm_slcan::encode_to_vec(&Line::Bitrate(bitrate))
}

/// Appends `frame` as a `tIIIL...\r` line.
pub fn encode_frame(frame: &CanFrame, out: &mut Vec<u8>) {
    softworm_slcan::encode(&Line::Frame(softworm_slcan::Frame::from_proto(frame)), out);
}

/// Parses one line (without its `\r`) into a standard data frame, if it is one.
pub fn decode_frame(line: &[u8]) -> Option<CanFrame> {
    match softworm_slcan::parse_line(line) {
        Ok(Line::Frame(f)) => f.to_proto(),
        _ => None,
    }
}
