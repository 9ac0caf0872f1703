"""Lists every message of one or more MCAP recordings with two independent readers, Python
`mcap` + `mcap-ros2-support` (decoding from the embedded ros2msg schemas) and `rosbags`
(its own CDR deserialiser), as JSON: per file and reader, [topic, log_time_ns, value] in
file order, where value is `fluid_pressure`, `data`, a TFMessage's frames, a MarkerArray's
summary or, for other types, null; plus the
profile, metadata and attachments the mcap reader found. Exits non-zero if a reader fails.

Usage: python mcap_messages.py FILE.mcap [FILE.mcap ...]
"""

import json
import sys
from pathlib import Path


def value_of(msg):
    if hasattr(msg, "fluid_pressure"):
        return msg.fluid_pressure
    if hasattr(msg, "transforms"):
        # tf2_msgs/TFMessage: child -> [parent, x, y, z]
        return {
            "tf": {
                t.child_frame_id: [
                    t.header.frame_id,
                    t.transform.translation.x,
                    t.transform.translation.y,
                    t.transform.translation.z,
                ]
                for t in msg.transforms
            }
        }
    if hasattr(msg, "markers"):
        # visualization_msgs/MarkerArray: how many per namespace, the segments' lengths
        return {
            "markers": sorted({m.ns for m in msg.markers}),
            "segment_lengths_m": [m.scale.z for m in msg.markers if m.ns == "segments"],
            "frames": sorted({m.header.frame_id for m in msg.markers}),
        }
    return getattr(msg, "data", None)


def with_mcap(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        if summary is None:
            raise RuntimeError(f"{path}: no summary (not indexed)")
        for _schema, channel, message, decoded in reader.iter_decoded_messages(
            log_time_order=False
        ):
            out.append([channel.topic, message.log_time, value_of(decoded)])
        metadata = [[m.name, dict(m.metadata)] for m in reader.iter_metadata()]
        attachments = [
            [a.name, a.media_type, a.data.decode("utf-8", "replace")]
            for a in reader.iter_attachments()
        ]
        encodings = sorted({s.encoding for s in summary.schemas.values()})
    return {
        "profile": header.profile,
        "messages": out,
        "metadata": metadata,
        "attachments": attachments,
        "schema_encodings": encodings,
        "indexed_messages": sum(summary.statistics.channel_message_counts.values()),
    }


def with_rosbags(path):
    from rosbags.highlevel import AnyReader

    out = []
    with AnyReader([Path(path)]) as reader:
        for conn, t, raw in reader.messages():
            out.append([conn.topic, t, value_of(reader.deserialize(raw, conn.msgtype))])
    return {"messages": out}


def main():
    files = {}
    for path in sys.argv[1:]:
        files[path] = {"mcap": with_mcap(path), "rosbags": with_rosbags(path)}
    print(json.dumps(files))
    return 0


if __name__ == "__main__":
    sys.exit(main())
