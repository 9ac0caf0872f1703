"""A whole tube run of the daemon driven only through ROS 2 from rclpy: configure and
activate through the lifecycle services, crawl to the end plate (the crawl action), insert
(the insert action), and measure on the way: service round trips, goal -> first feedback,
the loop timing the node reports on /diagnostics.

Usage: ros_tube_run.py HOLE_ANGLE_RAD TOLERANCE_RAD [--kill-file PATH]
With --kill-file, the script writes PATH once the crawl has done one cycle (the Rust test
then kills the virtual board and starts it again) and reports what the node said about it.
Prints one JSON line (RESULT {...}); the Rust test decides what passes."""

import math
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition, TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.action import ActionClient
from rclpy.qos import QoSProfile
from softworm_interfaces.action import Crawl, Insert
from softworm_interfaces.msg import WormState
from std_srvs.srv import Trigger

from peer import NODE, NS, call, finish, percentile, start, wait_until, warm_up

hole, tol = float(sys.argv[1]), float(sys.argv[2])
kill_file = sys.argv[sys.argv.index("--kill-file") + 1] if "--kill-file" in sys.argv else None
node = start("softworm_tube_run")
out = {}
states, diags, transitions = [], [], []
node.create_subscription(WormState, f"{NS}/state", lambda m: states.append(m), QoSProfile(depth=200))
node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diags.append(m), QoSProfile(depth=50))
node.create_subscription(TransitionEvent, f"{NODE}/transition_event", lambda m: transitions.append(m), QoSProfile(depth=50))
change = node.create_client(ChangeState, f"{NODE}/change_state")
get_state = node.create_client(GetState, f"{NODE}/get_state")
clear = node.create_client(Trigger, f"{NS}/clear_faults")
crawl = ActionClient(node, Crawl, f"{NS}/crawl")
insert = ActionClient(node, Insert, f"{NS}/insert")
if not crawl.wait_for_server(timeout_sec=40) or not insert.wait_for_server(timeout_sec=10):
    raise TimeoutError("the daemon's action servers are not on the graph")


def until(fut, timeout_s):
    rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout_s)
    if not fut.done():
        raise TimeoutError(f"no answer within {timeout_s} s")
    return fut.result()


def transition(tid):
    r, _ = call(node, change, ChangeState.Request(transition=Transition(id=tid)))
    return r.success


def goal(client, msg, timeout_s, on_feedback=None):
    fb = []
    t0 = time.perf_counter()

    def cb(m):
        fb.append(time.perf_counter() - t0)
        if on_feedback:
            on_feedback(m.feedback)

    h = until(client.send_goal_async(msg, feedback_callback=cb), 15)
    if not h.accepted:
        return {"accepted": False}
    r = until(h.get_result_async(), timeout_s)
    return {"accepted": True, "status": r.status, "result": r.result, "first_feedback_ms": 1e3 * fb[0] if fb else None}


def diag_values():
    vals = {}
    if diags:
        for st in diags[-1].status:
            for kv in st.values:
                vals[f"{st.name}/{kv.key}"] = kv.value
    return vals


# Service round trips (get_state), before anything moves, once the reply path is matched.
warm_up(node, get_state, GetState.Request())
rtt = []
for _ in range(200):
    _, dt = call(node, get_state, GetState.Request())
    rtt.append(dt * 1e3)
out["get_state_ms"] = {"p50": percentile(rtt, 50), "p99": percentile(rtt, 99), "max": max(rtt)}
out["configure"] = transition(Transition.TRANSITION_CONFIGURE)
out["activate"] = transition(Transition.TRANSITION_ACTIVATE)
killed = {"done": False}


def on_crawl_feedback(f):
    if kill_file and not killed["done"] and f.cycles >= 1:
        killed["done"] = True
        open(kill_file, "w").write("kill\n")


t0 = time.monotonic()
# With a rig to kill, three cycles (the run is in real time); else to the end plate.
c = goal(crawl, Crawl.Goal(distance_m=0.0, cycles=3 if kill_file else 0), 400, on_crawl_feedback)
out["crawl"] = {"accepted": c["accepted"], "status": c.get("status"), "success": c["result"].success,
                "cycles": c["result"].cycles, "distance_m": c["result"].distance_m,
                "message": c["result"].message, "first_feedback_ms": c["first_feedback_ms"],
                "wall_s": time.monotonic() - t0}
if kill_file:
    # What the node says in the seconds after (state at 50 Hz, /diagnostics at 1 Hz).
    t_end = time.monotonic() + 2.5
    while time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)
    out["link_down_seen"] = any(not s.link_connected for s in states)
    out["faults_seen"] = sorted({f for s in states for f in s.faults})
    out["lifecycle_seen"] = sorted({s.lifecycle_label for s in states})
    out["transitions"] = [[t.start_state.label, t.goal_state.label] for t in transitions]
    out["diag_levels"] = sorted({int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level)
                                 for d in diags for st in d.status})
    s = states[-1]
    out["after"] = {"lifecycle": s.lifecycle_label, "vented": [x.vented for x in s.segments], "mode": s.mode}
    # Recover: if the node went to its error state, clear and configure again; crawl one cycle.
    if s.lifecycle_label != "active":
        call(node, clear, Trigger.Request())
        wait_until(node, "unconfigured", lambda: states[-1].lifecycle_label == "unconfigured", 10)
        out["reconfigure"] = transition(Transition.TRANSITION_CONFIGURE)
        out["reactivate"] = transition(Transition.TRANSITION_ACTIVATE)
        c2 = goal(crawl, Crawl.Goal(distance_m=0.0, cycles=1), 60)
        out["crawl_after_recovery"] = {"success": c2["result"].success, "cycles": c2["result"].cycles,
                                       "message": c2["result"].message}
    out["diagnostics"] = diag_values()
    finish(out)
if c["result"].success:
    i = goal(insert, Insert.Goal(hole_angle_rad=hole, tolerance_rad=tol), 120)
    out["insert"] = {"accepted": i["accepted"], "status": i.get("status"), "inserted": i["result"].inserted,
                     "attempts": i["result"].attempts, "angle_rad": i["result"].angle_rad,
                     "message": i["result"].message, "first_feedback_ms": i["first_feedback_ms"]}
wait_until(node, "diagnostics", lambda: len(diags) > 0, 5)
n = len(states)
wait_until(node, "fresh state messages", lambda: len(states) >= n + 5, 5)
s = states[-1]
out["final_state"] = {"lifecycle": s.lifecycle_label, "mode": s.mode, "stage": s.stage, "cycles": s.cycles,
                      "distance_m": s.distance_m, "distance_source": s.distance_source, "inserted": s.inserted}
out["diagnostics"] = diag_values()
finish(out)
