"""The daemon seen from rclpy with standard types only: the graph, the lifecycle through
~/change_state, topic rates, the Trigger services, parameters, bad requests and service
round trips. Prints one JSON line (RESULT {...}) for the Rust test to judge."""

import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition, TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetAvailableStates, GetAvailableTransitions, GetState
from rcl_interfaces.msg import Log, Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    GetParameterTypes,
    ListParameters,
    SetParameters,
    SetParametersAtomically,
)
from rclpy.action import get_action_names_and_types
from rclpy.qos import QoSProfile
from sensor_msgs.msg import FluidPressure
from std_srvs.srv import Trigger

from peer import NODE, NS, call, finish, percentile, start, wait_until

node = start("softworm_peer_graph")
out = {}

# 1. The graph: node, topics, services, actions, parameters.
want_services = [
    f"{NODE}/change_state",
    f"{NODE}/get_state",
    f"{NODE}/get_available_states",
    f"{NODE}/get_available_transitions",
    f"{NODE}/get_parameters",
    f"{NODE}/set_parameters",
    f"{NODE}/list_parameters",
    f"{NODE}/describe_parameters",
    f"{NODE}/get_parameter_types",
    f"{NODE}/set_parameters_atomically",
    f"{NS}/vent",
    f"{NS}/stop",
    f"{NS}/clear_faults",
    f"{NS}/set_segment_pressure",
]


def graph_complete():
    # Node names come from ros_discovery_info, endpoints from DDS discovery: wait for both.
    nodes = [f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()]
    if NODE not in nodes:
        return False
    services = dict(node.get_service_names_and_types())
    actions = dict(get_action_names_and_types(node))
    return all(s in services for s in want_services) and f"{NS}/crawl" in actions and f"{NS}/insert" in actions


out["discovery_s"] = wait_until(node, "the daemon's services and actions", graph_complete, 40.0)
out["nodes"] = [f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()]
out["topics"] = {n: t for n, t in node.get_topic_names_and_types()}
out["services"] = {n: t for n, t in node.get_service_names_and_types() if n.startswith(NS)}
out["actions"] = {n: t for n, t in get_action_names_and_types(node)}

# 2. Topics (subscribed before the lifecycle moves, so the transition events are seen).
counts = {}
stamps = {}
last = {}


def on(topic):
    def cb(msg):
        counts[topic] = counts.get(topic, 0) + 1
        stamps.setdefault(topic, []).append(time.monotonic())
        last[topic] = msg

    return cb


qos = QoSProfile(depth=50)
segs = ["rear_anchor", "extender", "front_anchor", "twister"]
subs = []
for s in segs:
    subs.append(node.create_subscription(FluidPressure, f"{NS}/{s}/pressure", on(f"{s}/pressure"), qos))
    subs.append(node.create_subscription(FluidPressure, f"{NS}/{s}/setpoint", on(f"{s}/setpoint"), qos))
subs.append(node.create_subscription(DiagnosticArray, "/diagnostics", on("diagnostics"), qos))
events = []
subs.append(node.create_subscription(TransitionEvent, f"{NODE}/transition_event", lambda m: events.append(m), qos))
logs = []
subs.append(node.create_subscription(Log, "/rosout", lambda m: logs.append(m), QoSProfile(depth=1000)))

# 3. Lifecycle.
get_state = node.create_client(GetState, f"{NODE}/get_state")
change = node.create_client(ChangeState, f"{NODE}/change_state")
states = node.create_client(GetAvailableStates, f"{NODE}/get_available_states")
transitions = node.create_client(GetAvailableTransitions, f"{NODE}/get_available_transitions")


def state():
    r, _ = call(node, get_state, GetState.Request())
    return [r.current_state.id, r.current_state.label]


def change_state(tid, label=""):
    r, _ = call(node, change, ChangeState.Request(transition=Transition(id=tid, label=label)))
    return r.success


# Let the subscriptions match before the first transition.
wait_until(node, "first pressure sample", lambda: counts.get("rear_anchor/pressure", 0) > 0, 20.0)
out["state_initial"] = state()
r, _ = call(node, states, GetAvailableStates.Request())
out["available_states"] = [[s.id, s.label] for s in r.available_states]
r, _ = call(node, transitions, GetAvailableTransitions.Request())
out["transitions_unconfigured"] = [[t.transition.id, t.transition.label, t.goal_state.id] for t in r.available_transitions]
out["activate_while_unconfigured"] = change_state(Transition.TRANSITION_ACTIVATE)
out["unknown_transition"] = change_state(99)
out["configure"] = change_state(Transition.TRANSITION_CONFIGURE)
out["state_configured"] = state()
out["activate_by_label"] = change_state(0, "activate")
out["state_active"] = state()
r, _ = call(node, transitions, GetAvailableTransitions.Request())
out["transitions_active"] = [[t.transition.id, t.transition.label, t.goal_state.id] for t in r.available_transitions]

# 4. Rates over a fixed window while active.
for k in list(counts):
    counts[k] = 0
    stamps[k] = []
t0 = time.monotonic()
window_s = 3.0
while time.monotonic() - t0 < window_s:
    rclpy.spin_once(node, timeout_sec=0.01)
out["rates_hz"] = {k: v / window_s for k, v in counts.items()}
p = last.get("rear_anchor/pressure")
out["pressure_frame"] = p.header.frame_id if p else None
d = last.get("diagnostics")
out["diagnostics"] = (
    {s.name: {"level": int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else int(s.level),
              "message": s.message, "hardware_id": s.hardware_id,
              "values": {kv.key: kv.value for kv in s.values}} for s in d.status}
    if d else None
)

# 5. Trigger services answer, with the loop's words.
trig = {}
for n in ["clear_faults", "stop", "vent"]:
    c = node.create_client(Trigger, f"{NS}/{n}")
    r, _ = call(node, c, Trigger.Request())
    trig[n] = [r.success, r.message]
out["triggers"] = trig

# 6. Round trips: the node alone (get_state) and through the loop (vent).
rtt = {"get_state": [], "vent": []}
vent = node.create_client(Trigger, f"{NS}/vent")
for _ in range(200):
    _, dt = call(node, get_state, GetState.Request())
    rtt["get_state"].append(dt)
for _ in range(200):
    _, dt = call(node, vent, Trigger.Request())
    rtt["vent"].append(dt)
out["rtt_ms"] = {k: {"p50": 1e3 * percentile(v, 50), "p99": 1e3 * percentile(v, 99),
                     "max": 1e3 * max(v), "n": len(v)} for k, v in rtt.items()}

# 7. Parameters.
listp = node.create_client(ListParameters, f"{NODE}/list_parameters")
getp = node.create_client(GetParameters, f"{NODE}/get_parameters")
setp = node.create_client(SetParameters, f"{NODE}/set_parameters")
seta = node.create_client(SetParametersAtomically, f"{NODE}/set_parameters_atomically")
desc = node.create_client(DescribeParameters, f"{NODE}/describe_parameters")
types = node.create_client(GetParameterTypes, f"{NODE}/get_parameter_types")
names = ["stroke_m", "rate_limit_pa_per_s", "settle_dwell_s", "settle_band_pa", "friction_safety_factor"]
r, _ = call(node, listp, ListParameters.Request())
out["param_names"] = list(r.result.names)
r, _ = call(node, getp, GetParameters.Request(names=names))
out["params_before"] = {n: v.double_value for n, v in zip(names, r.values)}
r, _ = call(node, types, GetParameterTypes.Request(names=names + ["nope"]))
out["param_types"] = list(r.types)
r, _ = call(node, desc, DescribeParameters.Request(names=["stroke_m"]))
out["describe_stroke"] = [d.name for d in r.descriptors]


def dbl(name, v):
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v))


new_stroke = out["params_before"]["stroke_m"] * 0.8
r, _ = call(node, setp, SetParameters.Request(parameters=[
    dbl("stroke_m", new_stroke),
    dbl("stroke_m", 0.5),  # 500 mm: beyond what the gait allows
    dbl("settle_dwell_s", float("nan")),
    Parameter(name="settle_band_pa", value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=2000)),
    dbl("no_such_parameter", 1.0),
    Parameter(name="stroke_m", value=ParameterValue(type=ParameterType.PARAMETER_NOT_SET)),
    dbl("stroke_m", 0.029),  # inside the range; the extender cannot give it
]))
out["set_results"] = [[x.successful, x.reason] for x in r.results]
r, _ = call(node, seta, SetParametersAtomically.Request(parameters=[dbl("friction_safety_factor", 0.2)]))
out["set_atomic_bad"] = [r.result.successful, r.result.reason]
r, _ = call(node, getp, GetParameters.Request(names=names))
out["params_after"] = {n: v.double_value for n, v in zip(names, r.values)}
out["new_stroke"] = new_stroke


def txt(name, v):
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v))


# The gait's timing by name: a string parameter.
r, _ = call(node, getp, GetParameters.Request(names=["gait_mode"]))
out["gait_mode_before"] = [r.values[0].type, r.values[0].string_value]
r, _ = call(node, setp, SetParameters.Request(parameters=[
    txt("gait_mode", "fast"),
    dbl("gait_mode", 1.0),
    txt("gait_mode", "timed"),
]))
out["gait_mode_results"] = [[x.successful, x.reason] for x in r.results]
r, _ = call(node, getp, GetParameters.Request(names=["gait_mode"]))
out["gait_mode_after"] = r.values[0].string_value
r, _ = call(node, setp, SetParameters.Request(parameters=[txt("gait_mode", "sequential")]))
out["gait_mode_back"] = [[x.successful, x.reason] for x in r.results]

# 8. Back to inactive.
out["deactivate"] = change_state(Transition.TRANSITION_DEACTIVATE)
out["state_deactivated"] = state()
wait_until(node, "transition events", lambda: len(events) >= 3, 5.0)
out["transition_events"] = [[e.transition.id, e.transition.label, e.start_state.id, e.goal_state.id] for e in events]
t0 = time.monotonic()
while time.monotonic() - t0 < 0.5:
    rclpy.spin_once(node, timeout_sec=0.05)
out["rosout"] = [[int(m.level), m.name, m.msg] for m in logs if "wormd" in m.name]
finish(out)
