"""A fault seen from rclpy: while a crawl runs the simulated plant loses a sensor; the node
must show the error state (transition events, get_state, state.faults, /diagnostics,
/rosout), end the goal, answer vent and clear_faults, and configure again.
Prints one JSON line (RESULT {...})."""

import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition, TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.msg import Log
from rclpy.action import ActionClient
from rclpy.qos import QoSProfile
from softworm_interfaces.action import Crawl
from softworm_interfaces.msg import WormState
from std_srvs.srv import Trigger

from peer import NODE, NS, call, finish, start, wait_until

node = start("softworm_peer_fault")
out = {}
q = QoSProfile(depth=200)
events, states, diags, logs = [], [], [], []
node.create_subscription(TransitionEvent, f"{NODE}/transition_event", events.append, q)
node.create_subscription(WormState, f"{NS}/state", states.append, q)
node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, q)
node.create_subscription(Log, "/rosout", logs.append, QoSProfile(depth=1000))
change = node.create_client(ChangeState, f"{NODE}/change_state")
get_state = node.create_client(GetState, f"{NODE}/get_state")
crawl = ActionClient(node, Crawl, f"{NS}/crawl")
if not crawl.wait_for_server(timeout_sec=40):
    raise TimeoutError("no crawl action server")
wait_until(node, "the state topic", lambda: len(states) > 0, 20.0)


def change_state(tid):
    r, _ = call(node, change, ChangeState.Request(transition=Transition(id=tid)))
    return r.success


def until(fut, timeout_s):
    rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout_s)
    if not fut.done():
        raise TimeoutError(f"no answer within {timeout_s} s")
    return fut.result()


out["configure"] = change_state(Transition.TRANSITION_CONFIGURE)
out["activate"] = change_state(Transition.TRANSITION_ACTIVATE)
gh = until(crawl.send_goal_async(Crawl.Goal(distance_m=0.0, cycles=0)), 15)
out["crawl_accepted"] = gh.accepted
r = until(gh.get_result_async(), 60)
out["crawl_result"] = {"status": r.status, "success": r.result.success, "message": r.result.message}
wait_until(node, "the error state in the state topic", lambda: any(s.faults for s in states), 10.0)
faulted = next(s for s in states if s.faults)
out["state_faulted"] = {"lifecycle": [faulted.lifecycle_id, faulted.lifecycle_label], "faults": list(faulted.faults),
                        "vented": [x.vented for x in faulted.segments]}
wait_until(node, "a diagnostics message after the fault",
           lambda: any(any(s.name.endswith("gait") and s.message.startswith("faulted") for s in d.status) for d in diags), 5.0)
d = next(d for d in diags if any(s.name.endswith("gait") and s.message.startswith("faulted") for s in d.status))
g = next(s for s in d.status if s.name.endswith("gait"))
out["diag_gait"] = {"level": int.from_bytes(g.level, "little") if isinstance(g.level, bytes) else int(g.level), "message": g.message}
out["diag_segments"] = {
    s.name: {"level": int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else int(s.level),
             "message": s.message, "hardware_id": s.hardware_id}
    for s in d.status if " segment " in s.name
}
r, _ = call(node, get_state, GetState.Request())
out["state_during"] = [r.current_state.id, r.current_state.label]


def unconfigured():
    r, _ = call(node, get_state, GetState.Request())
    out["state_after"] = [r.current_state.id, r.current_state.label]
    return r.current_state.id == 1


wait_until(node, "unconfigured after the error", unconfigured, 20.0)
wait_until(node, "the transition event out of the error", lambda: any(e.transition.id == 60 for e in events), 5.0)
out["transition_events"] = [[e.transition.id, e.transition.label, e.start_state.id, e.goal_state.id] for e in events]
vent = node.create_client(Trigger, f"{NS}/vent")
r, _ = call(node, vent, Trigger.Request())
out["vent"] = [r.success, r.message]
clear = node.create_client(Trigger, f"{NS}/clear_faults")
r, _ = call(node, clear, Trigger.Request())
out["clear_faults"] = [r.success, r.message]
time.sleep(0.2)
n0 = len(states)
wait_until(node, "a state after clearing", lambda: len(states) > n0 + 2, 5.0)
out["faults_after_clear"] = list(states[-1].faults)
out["configure_again"] = change_state(Transition.TRANSITION_CONFIGURE)
out["rosout_errors"] = [m.msg for m in logs if "wormd" in m.name and int(m.level) >= 40]
finish(out)
