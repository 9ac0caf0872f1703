"""An independent re-implementation of the softworm board protocol's encodings (README.md
sections 3-5 and 5.7), written from the README alone, checked against tests/golden.txt.
(CRC-8/AUTOSAR for single frames, CRC-16/CCITT-FALSE over a sample's three frames.)

For every golden line it encodes the message from its text: the serial frame (COBS,
CRC-16/CCITT-FALSE, delimiter), the plain CAN frames and the checked CAN frames (CRC-8/AUTOSAR),
and compares them byte for byte with the file. Usage: python3 golden_check.py golden.txt
Prints one line per vector and exits non-zero on the first mismatch.
"""
import sys

TYPES = {
    "Vent": 0x01, "Heartbeat": 0x02, "Status": 0x03, "Ack": 0x04, "SetPressure": 0x05,
    "SetValves": 0x06, "SetPressures": 0x07, "Sample": 0x08, "Configure": 0x0B,
    "ClearFaults": 0x0C, "GetStatus": 0x0D, "GetVersion": 0x0E, "Version": 0x0F,
    "GetCapabilities": 0x10, "BoardCapabilities": 0x11, "ChannelCapabilities": 0x12,
    "Reset": 0x13,
}
# Body fields in wire order: (name, kind); kinds: u8 u16 u32 p (pressure) p4 (4 pressures).
LAYOUT = {
    "Vent": [("mask", "u8")],
    "Heartbeat": [("counter", "u16")],
    "Status": [("flags", "u16"), ("vented_mask", "u8"), ("rx_dropped", "u16")],
    "Ack": [("acked_type", "u8"), ("status", "ack")],
    "SetPressure": [("channel", "u8"), ("setpoint", "p")],
    "SetValves": [("channel", "u8"), ("inlet_duty", "u8"), ("exhaust_duty", "u8")],
    "SetPressures": [("setpoints", "p4")],
    "Sample": [("board_time_us", "u32"), ("flags", "u8"), ("pressures", "p4"),
               ("supply", "p")],
    "Configure": [("channel", "u8"), ("mode", "mode"), ("max_pressure", "p"),
                  ("sample_rate_hz", "u16")],
    "ClearFaults": [], "GetStatus": [], "GetVersion": [], "GetCapabilities": [],
    "Version": [(f, "u8") for f in ("protocol_major", "protocol_minor", "firmware_major",
                                    "firmware_minor", "firmware_patch", "channels")],
    "BoardCapabilities": [("max_sample_rate_hz", "u16"), ("vacuum_limit", "p"),
                          ("features", "u8")],
    "ChannelCapabilities": [("channel", "u8"), ("modes", "u8"), ("max_pressure", "p")],
    "Reset": [("key", "u16")],
}
ACK = ["ok", "over_limit", "bad_channel", "bad_message", "bad_value", "wrong_mode",
       "not_configured", "faulted"]
MODES = {"regulator": 0, "valve_pair": 1}
NODE = 3


def crc16(data):
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def crc8(data):
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def cobs(data):
    out, block = bytearray(), bytearray()
    for b in data:
        if b == 0:
            out += bytes([len(block) + 1]) + block
            block = bytearray()
        else:
            block.append(b)
    return bytes(out + bytes([len(block) + 1]) + block)


def num(s):
    return int(s, 16) if s.startswith("0x") else int(s)


def pressure(s):
    if s == "none":
        return (0x7FFF).to_bytes(2, "little")
    return (num(s) // 10).to_bytes(2, "little", signed=True)


def body(ty, fields):
    out = b""
    for name, kind in LAYOUT[ty]:
        v = fields[name]
        if kind == "u8":
            out += num(v).to_bytes(1, "little")
        elif kind == "u16":
            out += num(v).to_bytes(2, "little")
        elif kind == "u32":
            out += num(v).to_bytes(4, "little")
        elif kind == "p":
            out += pressure(v)
        elif kind == "p4":
            out += b"".join(pressure(x) for x in v.split(","))
        elif kind == "ack":
            out += bytes([ACK.index(v) if v in ACK else num(v)])
        elif kind == "mode":
            out += bytes([MODES[v]])
    return out


def frame(kind, data):
    return (kind << 4 | NODE, bytes(data))


def text(frames):
    return " ".join(f"{i:03X}#{d.hex().upper()}" for i, d in frames)


def covered(frames):
    return b"".join(i.to_bytes(2, "little") + d for i, d in frames)


def encode(msg):
    words = msg.split()
    ty, fields = words[0], dict(w.split("=", 1) for w in words[1:])
    code, seq = TYPES[ty], num(fields["seq"]).to_bytes(2, "little")
    b = body(ty, fields)
    raw = bytes([code]) + seq + b
    raw += crc16(raw).to_bytes(2, "little")
    serial = " ".join(f"{x:02X}" for x in cobs(raw) + b"\x00")
    if ty == "SetPressures":
        return serial, "-", "-"
    if ty == "Sample":
        plain = [frame(0x08, seq + b[0:5]), frame(0x09, seq + b[5:11]),
                 frame(0x0A, seq + b[11:15])]
        check = crc16(covered(plain)).to_bytes(2, "little")
        checked = plain[:2] + [(plain[2][0], plain[2][1] + check)]
    else:
        plain = [frame(code, seq + b)]
        if ty in ("GetVersion", "Version"):
            return serial, text(plain), "-"
        if ty == "Configure":
            packed = bytes([b[1] << 4 | b[0]]) + b[2:]
            one = frame(0x1B, seq + packed)
        else:
            one = plain[0]
        checked = [(one[0], one[1] + bytes([crc8(covered([one]))]))]
    return serial, text(plain), text(checked)


def main(path):
    n = 0
    for line in open(path):
        if not line.strip() or line.startswith("#"):
            continue
        name, msg, serial, can, can_checked = [c.strip() for c in line.split(" | ")]
        got = encode(msg)
        want = (serial, can, can_checked)
        for what, g, w in zip(("serial", "CAN", "CAN checked"), got, want):
            if g != w:
                print(f"MISMATCH {name} {what}: python {g} / golden {w}")
                return 1
        print(f"ok {name}")
        n += 1
    print(f"{n} vectors match")
    return 0 if n > 0 else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
