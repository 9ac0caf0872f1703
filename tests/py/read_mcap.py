"""Reads a softworm MCAP recording with two independent readers and prints what it found
as JSON: Python `mcap` + `mcap-ros2-support` (decoding from the embedded ros2msg schemas)
and `rosbags` (its own CDR deserialiser and type parser). Exits non-zero if either reader
fails or the two disagree.

Usage: python read_mcap.py FILE.mcap
"""

import json
import sys
from collections import Counter
from pathlib import Path

# One summary of a message for both readers and both scripts (the 3D topics included).
from mcap_messages import value_of


def with_mcap(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    counts = Counter()
    first = {}
    last = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        types = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            counts[channel.topic] += 1
            if schema.name == "sensor_msgs/msg/FluidPressure":
                value = {
                    "pa": decoded.fluid_pressure,
                    "frame_id": decoded.header.frame_id,
                    "stamp_ns": decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec,
                    "log_time_ns": message.log_time,
                }
            else:
                value = value_of(decoded)
            first.setdefault(channel.topic, value)
            last[channel.topic] = value
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return {
        "profile": header.profile,
        "types": types,
        "counts": dict(counts),
        "first": first,
        "last": last,
        "metadata": metadata,
    }


def with_rosbags(path):
    from rosbags.highlevel import AnyReader

    counts = Counter()
    last = {}
    with AnyReader([Path(path)]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, _t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] += 1
            last[conn.topic] = value_of(msg)
    return {"types": types, "counts": dict(counts), "last": last}


def main():
    path = sys.argv[1]
    a = with_mcap(path)
    b = with_rosbags(path)
    problems = []
    if a["types"] != b["types"]:
        problems.append(f"types differ: {a['types']} vs {b['types']}")
    if a["counts"] != b["counts"]:
        problems.append(f"counts differ: {a['counts']} vs {b['counts']}")
    for topic, value in b["last"].items():
        mine = a["last"].get(topic)
        mine = mine["pa"] if isinstance(mine, dict) and "pa" in mine else mine
        if mine != value:
            problems.append(f"{topic}: last value {mine!r} vs {value!r}")
    print(json.dumps({"mcap": a, "rosbags": b, "problems": problems}))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
