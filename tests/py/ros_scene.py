"""Subscribes to wormd's 3D scene (argv[2], visualization_msgs/msg/MarkerArray) as RViz or
Foxglove would and waits (at most argv[1] s) for three messages; prints one RESULT line:
{"messages", "namespaces", "frames", "segments": [[id, length_m, diameter_m, a]], "types"}."""

import json
import sys
import time

import rclpy
from visualization_msgs.msg import Marker, MarkerArray

limit, topic = float(sys.argv[1]), sys.argv[2]
rclpy.init()
node = rclpy.create_node("sw_scene_probe")
got = []
node.create_subscription(MarkerArray, topic, got.append, 10)
t0 = time.monotonic()
while time.monotonic() - t0 < limit and len(got) < 3:
    rclpy.spin_once(node, timeout_sec=0.05)
out = {"messages": len(got)}
if got:
    last = got[-1]
    out["namespaces"] = sorted({m.ns for m in last.markers})
    out["frames"] = sorted({m.header.frame_id for m in last.markers})
    out["segments"] = [
        [m.id, m.scale.z, m.scale.x, m.color.a] for m in last.markers if m.ns == "segments"
    ]
    out["types"] = sorted({m.type for m in last.markers})
    out["cylinder"] = Marker.CYLINDER
out["types_on_graph"] = [t for n, t in node.get_topic_names_and_types() if n == topic]
print("RESULT " + json.dumps(out), flush=True)
node.destroy_node()
rclpy.shutdown()
