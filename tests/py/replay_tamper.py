"""Copies an MCAP recording with one change, for `wormctl replay`'s tests.

Usage: replay_tamper.py IN.mcap OUT.mcap MODE
  stroke      the controller setup's gait.stroke_m times 1.25 (every message kept)
  no-setup    the controller setup attachment left out (every message kept)

Written with the Python `mcap` package (its reader and writer), so the copy is a second
implementation's MCAP, not wormctl's.
"""

import json
import sys

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

SETUP = "softworm-controller.json"


def main() -> None:
    src, dst, mode = sys.argv[1], sys.argv[2], sys.argv[3]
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
            w.add_message(
                channel_id=channel_ids[channel.id],
                log_time=message.log_time,
                publish_time=message.publish_time,
                data=message.data,
                sequence=message.sequence,
            )
        found = False
        for a in reader.iter_attachments():
            data = a.data
            if a.name == SETUP:
                found = True
                if mode == "no-setup":
                    continue
                setup = json.loads(data)
                setup["gait"]["stroke_m"] *= 1.25
                data = json.dumps(setup).encode()
            w.add_attachment(
                log_time=a.log_time,
                create_time=a.create_time,
                name=a.name,
                media_type=a.media_type,
                data=data,
            )
        w.finish()
    if not found:
        sys.exit(f"{src} has no {SETUP} attachment")


if __name__ == "__main__":
    main()
