"""Waits (at most argv[1] s) for the node /softworm/wormd on the ROS graph and asks its
lifecycle state; prints one RESULT line: {"seen", "state", "after_s"}."""

import json
import sys
import time

import rclpy
from lifecycle_msgs.srv import GetState

limit = float(sys.argv[1])
rclpy.init()
node = rclpy.create_node("sw_seen_probe")
t0 = time.time()
seen = False
state = None
while time.time() - t0 < limit:
    rclpy.spin_once(node, timeout_sec=0.1)
    if ("wormd", "/softworm") in node.get_node_names_and_namespaces():
        seen = True
        break
if seen:
    cli = node.create_client(GetState, "/softworm/wormd/get_state")
    if cli.wait_for_service(timeout_sec=max(1.0, limit - (time.time() - t0))):
        f = cli.call_async(GetState.Request())
        rclpy.spin_until_future_complete(node, f, timeout_sec=10.0)
        if f.result() is not None:
            state = f.result().current_state.label
print("RESULT " + json.dumps({"seen": seen, "state": state, "after_s": round(time.time() - t0, 3)}), flush=True)
node.destroy_node()
rclpy.shutdown()
