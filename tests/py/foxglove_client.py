"""A Foxglove WebSocket client (subprotocol foxglove.sdk.v1, what the foxglove SDK speaks; the `websockets` package):
connects to wormd's live view, checks the advertised channel of TOPIC, subscribes, and
decodes N messages with rclpy (a real ROS 2 peer's CDR reader). Prints one JSON object.

Usage: foxglove_client.py URL TOPIC N
"""

import asyncio
import json
import struct
import sys

import websockets
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import FluidPressure


async def main(url, topic, n):
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:
        channel = None
        server = None
        while channel is None:
            msg = json.loads(await asyncio.wait_for(ws.recv(), 10))
            if msg.get("op") == "serverInfo":
                server = msg.get("name")
            if msg.get("op") == "advertise":
                for c in msg["channels"]:
                    if c["topic"] == topic:
                        channel = c
        await ws.send(
            json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channel["id"]}]})
        )
        got = []
        while len(got) < n:
            frame = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(frame, str) or frame[0] != 0x01:
                continue
            sub, log_time = struct.unpack_from("<IQ", frame, 1)
            m = deserialize_message(frame[13:], FluidPressure)
            got.append(
                {
                    "subscription": sub,
                    "log_time": log_time,
                    "frame_id": m.header.frame_id,
                    "stamp_ns": m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                    "fluid_pressure": m.fluid_pressure,
                }
            )
        print(
            json.dumps(
                {
                    "server": server,
                    "subprotocol": ws.subprotocol,
                    "encoding": channel["encoding"],
                    "schema_name": channel["schemaName"],
                    "schema_encoding": channel.get("schemaEncoding"),
                    "messages": got,
                }
            )
        )


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], sys.argv[2], int(sys.argv[3])))
