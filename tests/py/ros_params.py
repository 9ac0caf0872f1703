"""Waits (at most argv[1] s) for the node argv[3] in namespace argv[2] on the ROS graph and
reads the parameters argv[4:] through its get_parameters service; prints one RESULT line:
{"seen", "nodes", "values": {name: value or null}}."""

import json
import sys
import time

import rclpy
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters

limit, namespace, name, wanted = float(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4:]
rclpy.init()
node = rclpy.create_node("sw_params_probe")
t0 = time.time()
seen = False
while time.time() - t0 < limit:
    rclpy.spin_once(node, timeout_sec=0.1)
    if (name, namespace) in node.get_node_names_and_namespaces():
        seen = True
        break
values = {}
if seen:
    fqn = namespace.rstrip("/") + "/" + name
    cli = node.create_client(GetParameters, fqn + "/get_parameters")
    if cli.wait_for_service(timeout_sec=max(1.0, limit - (time.time() - t0))):
        f = cli.call_async(GetParameters.Request(names=wanted))
        rclpy.spin_until_future_complete(node, f, timeout_sec=10.0)
        if f.result() is not None:
            for n, v in zip(wanted, f.result().values):
                if v.type == ParameterType.PARAMETER_DOUBLE:
                    values[n] = v.double_value
                elif v.type == ParameterType.PARAMETER_STRING:
                    values[n] = v.string_value
                else:
                    values[n] = None
nodes = sorted(f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces())
print("RESULT " + json.dumps({"seen": seen, "nodes": nodes, "values": values}), flush=True)
node.destroy_node()
rclpy.shutdown()
