"""A node with use_sim_time, as a ROS 2 user writes one, against wormd on the simulated worm:
waits (at most argv[1] s) for /clock, then measures for argv[2] wall seconds how fast its
clock runs, and compares wormd's state stamps with /clock. Prints one RESULT line:
{"clock_seen", "sim_per_wall", "state_minus_clock_s", "state_stamp_s", "clock_publishers"}."""

import json
import sys
import time

import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from softworm_interfaces.msg import WormState

limit, window = float(sys.argv[1]), float(sys.argv[2])
ns = sys.argv[3] if len(sys.argv) > 3 else "/softworm"
rclpy.init()
node = rclpy.create_node(
    "sw_clock_probe", parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)]
)
last = {}
node.create_subscription(
    Clock, "/clock", lambda m: last.__setitem__("clock", m),
    QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
)
node.create_subscription(WormState, f"{ns}/state", lambda m: last.__setitem__("state", m), 10)


def secs(t):
    return t.sec + t.nanosec * 1e-9


t0 = time.monotonic()
while time.monotonic() - t0 < limit and not ("clock" in last and "state" in last):
    rclpy.spin_once(node, timeout_sec=0.05)
out = {"clock_seen": "clock" in last}
if out["clock_seen"]:
    w0, c0 = time.monotonic(), node.get_clock().now().nanoseconds * 1e-9
    while time.monotonic() - w0 < window:
        rclpy.spin_once(node, timeout_sec=0.01)
    w1, c1 = time.monotonic(), node.get_clock().now().nanoseconds * 1e-9
    out["sim_per_wall"] = (c1 - c0) / (w1 - w0)
    # The newest of each, taken together.
    for _ in range(20):
        rclpy.spin_once(node, timeout_sec=0.01)
    if "state" in last:
        out["state_stamp_s"] = secs(last["state"].header.stamp)
        out["state_minus_clock_s"] = out["state_stamp_s"] - secs(last["clock"].clock)
out["clock_publishers"] = sorted(
    f"{i.node_namespace.rstrip('/')}/{i.node_name} {i.topic_type}"
    for i in node.get_publishers_info_by_topic("/clock")
)
print("RESULT " + json.dumps(out), flush=True)
node.destroy_node()
rclpy.shutdown()
