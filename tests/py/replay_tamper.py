"""Copies an MCAP recording with one change, for `wormctl replay`'s tests.

Usage: replay_tamper.py IN.mcap OUT.mcap MODE
  stroke      the controller's setup (in the first control step's `build` event) with
              gait.stroke_m times 1.25; every other message copied as it was
  no-setup    the first control step's events left out (the controller is never built)

Written with the Python `mcap` package (reader and writer) and `mcap_ros2` (the step
decoded and encoded again from the recording's own schema), so the copy is a second
implementation's MCAP, not wormctl's.
"""

import json
import sys

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

STEP = "softworm_interfaces/msg/ControllerStep"


def main() -> None:
    src, dst, mode = sys.argv[1], sys.argv[2], sys.argv[3]
    changed = False
    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader = make_reader(f_in)
        header = reader.get_header()
        w = Writer(f_out, compression=CompressionType.ZSTD)
        w.start(profile=header.profile, library="replay_tamper.py")
        schema_ids, channel_ids = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schema_ids:
                schema_ids[schema.id] = w.register_schema(
                    name=schema.name, encoding=schema.encoding, data=schema.data
                )
            if channel.id not in channel_ids:
                channel_ids[channel.id] = w.register_channel(
                    topic=channel.topic,
                    message_encoding=channel.message_encoding,
                    schema_id=schema_ids.get(channel.schema_id, 0),
                    metadata=dict(channel.metadata),
                )
            data = message.data
            if not changed and schema is not None and schema.name == STEP:
                text = schema.data.decode()
                msg = generate_dynamic(STEP, text)[STEP](data)
                events = list(msg.events)
                if mode == "no-setup":
                    events = []
                else:
                    for i, e in enumerate(events):
                        ev = json.loads(e)
                        if "build" in ev:
                            ev["build"]["gait"]["stroke_m"] *= 1.25
                            events[i] = json.dumps(ev)
                fields = {
                    name: getattr(msg, name)
                    for name in msg.__slots__
                }
                fields["events"] = events
                data = serialize_dynamic(STEP, text)[STEP](fields)
                changed = True
            w.add_message(
                channel_id=channel_ids[channel.id],
                log_time=message.log_time,
                publish_time=message.publish_time,
                data=data,
                sequence=message.sequence,
            )
        for a in reader.iter_attachments():
            w.add_attachment(
                log_time=a.log_time,
                create_time=a.create_time,
                name=a.name,
                media_type=a.media_type,
                data=a.data,
            )
        w.finish()
    if not changed:
        sys.exit(f"{src} has no {STEP} message")


if __name__ == "__main__":
    main()
