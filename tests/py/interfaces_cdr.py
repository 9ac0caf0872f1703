"""The daemon's interface types (softworm_interfaces) both ways against real ROS 2 readers.

For each item on stdin, this script
- deserialises the CDR bytes the Rust side wrote with rclpy (the package built by
  tests/setup-python) and returns the fields as rclpy read them;
- builds a fresh rclpy message from the given field values and returns
  `rclpy.serialization.serialize_message`'s bytes, for the Rust side to decode;
- if a `definition` (the ros2msg schema text the recordings embed) is given, parses it with
  mcap_ros2's and with rosbags' schema parsers and decodes the same bytes with each;
- returns the class constants asked for.
With the argument `clients`, it instead creates rclpy action clients for Crawl and Insert, a
SetSegmentPressure client and a WormState publisher (the type support rclpy loads for them
is not the one serialisation uses) and prints what it made.

stdin:  [{"type": "softworm_interfaces/action/Crawl.Goal", "cdr": "<hex>", "fields": {...},
          "definition": "<ros2msg text>" (optional), "constants": ["NAME", ...] (optional)}]
stdout: [{"type": ..., "rclpy_read": {...}, "rclpy_cdr": "<hex>", "mcap_read": {...},
          "rosbags_read": {...}, "rosbags_constants": {...}, "constants": {...}}]

Type names are `package/kind/Name`, with `.Request`/`.Response` or `.Goal`/`.Result`/
`.Feedback` for the parts of a service or an action (rclpy's nested classes). Field values
follow serde_json's conventions: JSON null stands for a NaN or infinite float (serde_json
writes those as null). In the readings, every float is written as "f64:" and its 16 hex
digits of IEEE-754 bits, so that the comparison is exact whatever the JSON parser does with
decimals; non-finite floats read as null, as serde_json writes them.
"""

import array
import dataclasses
import importlib
import json
import math
import struct
import sys
from types import SimpleNamespace

from rclpy.serialization import deserialize_message, serialize_message
from rosidl_parser.definition import AbstractNestedType, BasicType, NamespacedType


def rclpy_class(type_name):
    """The rclpy class for `package/kind/Name[.Part]`."""
    try:
        package, kind, name = type_name.split("/")
    except ValueError:
        sys.exit(f"type {type_name!r}: expected package/kind/Name[.Part]")
    base, _, part = name.partition(".")
    cls = getattr(importlib.import_module(f"{package}.{kind}"), base)
    return getattr(cls, part) if part else cls


def namespaced_class(t):
    """The rclpy class of a rosidl NamespacedType (a nested message field)."""
    return getattr(importlib.import_module(".".join(t.namespaces)), t.name)


def value_for(slot_type, value, where):
    """A Python value for a field of rosidl type `slot_type` from its JSON value."""
    if isinstance(slot_type, NamespacedType):
        if not isinstance(value, dict):
            sys.exit(f"{where}: a {slot_type.name} needs an object, got {value!r}")
        return build(namespaced_class(slot_type), value, where)
    if isinstance(slot_type, AbstractNestedType):
        if not isinstance(value, list):
            sys.exit(f"{where}: a sequence needs a list, got {value!r}")
        return [value_for(slot_type.value_type, v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(slot_type, BasicType) and slot_type.typename in ("float", "double"):
        return math.nan if value is None else float(value)
    return value


def build(cls, values, where):
    """An rclpy message of class `cls` with exactly the given fields set."""
    names = list(cls.get_fields_and_field_types())
    missing = [n for n in names if n not in values]
    extra = [n for n in values if n not in names]
    if missing or extra:
        sys.exit(f"{where}: fields differ from {cls.__name__}'s: missing {missing}, unknown {extra}")
    msg = cls()
    for name, slot_type in zip(names, cls.SLOT_TYPES):
        setattr(msg, name, value_for(slot_type, values[name], f"{where}.{name}"))
    return msg


def plain(v):
    """A JSON-able reading of a message from any of the three readers."""
    if hasattr(v, "get_fields_and_field_types"):  # rclpy
        return {f: plain(getattr(v, f)) for f in v.get_fields_and_field_types()}
    if dataclasses.is_dataclass(v) and not isinstance(v, type):  # rosbags
        return {f.name: plain(getattr(v, f.name)) for f in rosbags_fields(v, constants=False)}
    if isinstance(v, SimpleNamespace):  # mcap_ros2
        return {f: plain(getattr(v, f)) for f in type(v).__slots__}
    if isinstance(v, (list, tuple, array.array)):
        return [plain(x) for x in v]
    if hasattr(v, "tolist"):  # numpy arrays and scalars
        return plain(v.tolist())
    if isinstance(v, float):
        if not math.isfinite(v):
            return None
        return "f64:" + struct.pack(">d", v).hex()
    return v


def rosbags_fields(v, constants):
    """A rosbags message's fields, or its constants (both dataclass fields there; the
    constants and `__msgtype__` have defaults, the message's own fields do not)."""
    return [
        f
        for f in dataclasses.fields(v)
        if not f.name.startswith("__") and (f.default is not dataclasses.MISSING) == constants
    ]


def with_mcap(type_name, definition, data):
    from mcap_ros2._dynamic import generate_dynamic

    return plain(generate_dynamic(type_name, definition)[type_name](data))


def with_rosbags(type_name, definition, data):
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    store = get_typestore(Stores.ROS2_KILTED)
    store.register(get_types_from_msg(definition, type_name))
    msg = store.deserialize_cdr(data, type_name)
    return plain(msg), {f.name: f.default for f in rosbags_fields(msg, constants=True)}


def clients():
    """rclpy loads the package's type support for entities, not only for serialisation: an
    action client per action, a service client and a state publisher. Prints their types."""
    import rclpy
    from rclpy.action import ActionClient
    from softworm_interfaces.action import Crawl, Insert
    from softworm_interfaces.msg import WormState
    from softworm_interfaces.srv import SetSegmentPressure

    rclpy.init()
    try:
        node = rclpy.create_node("softworm_interfaces_probe")
        made = [
            ActionClient(node, Crawl, "crawl"),
            ActionClient(node, Insert, "insert"),
            node.create_client(SetSegmentPressure, "set_segment_pressure"),
            node.create_publisher(WormState, "state", 10),
        ]
        names = [type(m).__name__ for m in made]
        print(json.dumps({"created": names, "topics": dict(node.get_topic_names_and_types())}))
        node.destroy_node()
    finally:
        rclpy.shutdown()


def main():
    if sys.argv[1:] == ["clients"]:
        clients()
        return
    out = []
    for item in json.load(sys.stdin):
        type_name = item["type"]
        cls = rclpy_class(type_name)
        data = bytes.fromhex(item["cdr"])
        result = {
            "type": type_name,
            "rclpy_read": plain(deserialize_message(data, cls)),
            "rclpy_cdr": serialize_message(build(cls, item["fields"], type_name)).hex(),
        }
        if "definition" in item:
            result["mcap_read"] = with_mcap(type_name, item["definition"], data)
            result["rosbags_read"], result["rosbags_constants"] = with_rosbags(
                type_name, item["definition"], data
            )
        if "constants" in item:
            result["constants"] = {c: getattr(cls, c) for c in item["constants"]}
        out.append(result)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
