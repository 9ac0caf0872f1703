"""A real ROS 2 peer's view of CDR payloads: rclpy deserialises each payload given on stdin
into its ROS message class and serialises it again. Prints JSON: per payload the fields as
rclpy read them and rclpy's own bytes.

stdin: [{"type": "sensor_msgs/msg/FluidPressure", "cdr": "<hex>"}, ...]
"""

import importlib
import json
import sys

from rclpy.serialization import deserialize_message, serialize_message


def message_class(type_name):
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def fields(m):
    if hasattr(m, "get_fields_and_field_types"):
        return {f: fields(getattr(m, f)) for f in m.get_fields_and_field_types()}
    if isinstance(m, (list, tuple)) or type(m).__name__ == "array":
        return [fields(x) for x in m]
    if isinstance(m, bytes):
        return list(m)
    return m


def main():
    out = []
    for item in json.load(sys.stdin):
        msg = deserialize_message(bytes.fromhex(item["cdr"]), message_class(item["type"]))
        out.append(
            {"type": item["type"], "fields": fields(msg), "cdr": serialize_message(msg).hex()}
        )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
