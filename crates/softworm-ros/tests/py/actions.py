"""The daemon's own interfaces from rclpy (softworm_interfaces, built by tests/setup-python):
state at its rate, set_segment_pressure, the crawl action (feedback, result, a second goal
refused, cancel ending safely) and a crawl to the plate followed by an insert goal.
Usage: actions.py HOLE_ANGLE_RAD TOLERANCE_RAD. Prints one JSON line (RESULT {...})."""

import math
import sys
import time

import rclpy
from action_msgs.msg import GoalStatus
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rcl_interfaces.msg import Log
from rclpy.action import ActionClient
from rclpy.qos import QoSProfile
from softworm_interfaces.action import Crawl, Insert
from softworm_interfaces.msg import WormState
from softworm_interfaces.srv import SetSegmentPressure
from std_srvs.srv import Trigger

from peer import NODE, NS, call, finish, start, wait_until

hole_angle_rad, tolerance_rad = float(sys.argv[1]), float(sys.argv[2])
node = start("softworm_peer_actions")
out = {}

states = []
node.create_subscription(WormState, f"{NS}/state", lambda m: states.append((time.monotonic(), m)), QoSProfile(depth=100))
logs = []
node.create_subscription(Log, "/rosout", lambda m: logs.append(m), QoSProfile(depth=1000))
crawl = ActionClient(node, Crawl, f"{NS}/crawl")
insert = ActionClient(node, Insert, f"{NS}/insert")
change = node.create_client(ChangeState, f"{NODE}/change_state")
setp = node.create_client(SetSegmentPressure, f"{NS}/set_segment_pressure")
vent = node.create_client(Trigger, f"{NS}/vent")

if not crawl.wait_for_server(timeout_sec=40) or not insert.wait_for_server(timeout_sec=10):
    raise TimeoutError("the action servers are not on the graph")
wait_until(node, "the state topic", lambda: len(states) > 0, 20.0)


def spin_for(s):
    t0 = time.monotonic()
    while time.monotonic() - t0 < s:
        rclpy.spin_once(node, timeout_sec=0.01)


def until(fut, timeout_s):
    rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout_s)
    if not fut.done():
        raise TimeoutError(f"no answer within {timeout_s} s")
    return fut.result()


class Goal:
    """One goal: when it was sent, its feedback with arrival times, its handle."""

    def __init__(self, client, goal):
        self.feedback = []
        self.t_sent = time.perf_counter()
        self.handle = until(client.send_goal_async(goal, feedback_callback=self.on_feedback), 15)
        self.t_answer = time.perf_counter()

    def on_feedback(self, msg):
        self.feedback.append((time.perf_counter(), msg.feedback))

    def result(self, timeout_s):
        r = until(self.handle.get_result_async(), timeout_s)
        return r.status, r.result

    def first_feedback_ms(self):
        return 1e3 * (self.feedback[0][0] - self.t_sent) if self.feedback else None


def change_state(tid):
    r, _ = call(node, change, ChangeState.Request(transition=Transition(id=tid)))
    return r.success


def set_pressure(seg, pa):
    r, _ = call(node, setp, SetSegmentPressure.Request(segment=seg, pressure_pa=pa))
    return [r.success, r.message]


def last_state():
    spin_for(0.1)
    return states[-1][1]


# Refused while unconfigured, with the reason on /rosout.
g = Goal(crawl, Crawl.Goal(distance_m=0.0, cycles=1))
out["crawl_unconfigured_accepted"] = g.handle.accepted
out["configure"] = change_state(Transition.TRANSITION_CONFIGURE)
out["set_pressure_inactive"] = set_pressure("extender", 10e3)
out["activate"] = change_state(Transition.TRANSITION_ACTIVATE)

# State at its rate, with the lifecycle and the segments.
n0 = len(states)
spin_for(2.0)
out["state_hz"] = (len(states) - n0) / 2.0
s = last_state()
out["state"] = {"lifecycle": [s.lifecycle_id, s.lifecycle_label], "segments": [x.name for x in s.segments],
                "distance_source": s.distance_source, "link_connected": s.link_connected, "mode": s.mode}

# set_segment_pressure: refused with reasons, then one accepted and held.
out["set_pressure_bad"] = {
    "unknown": set_pressure("nose", 10e3),
    "nan": set_pressure("extender", float("nan")),
    "over": set_pressure("extender", 500e3),
    "negative": set_pressure("extender", -5e3),
}
out["set_pressure_ok"] = set_pressure("rear_anchor", 30e3)
t0 = time.monotonic()
while time.monotonic() - t0 < 10 and abs(last_state().segments[0].pressure_pa - 30e3) > 3e3:
    pass
out["rear_anchor_pa"] = last_state().segments[0].pressure_pa
r, _ = call(node, vent, Trigger.Request())
out["vent"] = [r.success, r.message]

# A bad goal, then a crawl of two cycles: feedback, a second goal refused, the result.
g = Goal(crawl, Crawl.Goal(distance_m=float("nan"), cycles=0))
out["crawl_nan_accepted"] = g.handle.accepted
g = Goal(insert, Insert.Goal(hole_angle_rad=float("nan"), tolerance_rad=tolerance_rad))
out["insert_nan_accepted"] = g.handle.accepted
g = Goal(crawl, Crawl.Goal(distance_m=0.0, cycles=2))
out["crawl_accepted"] = g.handle.accepted
out["crawl_accept_ms"] = 1e3 * (g.t_answer - g.t_sent)
g2 = Goal(crawl, Crawl.Goal(distance_m=0.0, cycles=1))
out["second_crawl_accepted"] = g2.handle.accepted
gi = Goal(insert, Insert.Goal(hole_angle_rad=hole_angle_rad, tolerance_rad=tolerance_rad))
out["insert_during_crawl_accepted"] = gi.handle.accepted
out["set_pressure_during_goal"] = set_pressure("extender", 10e3)
status, res = g.result(60)
out["crawl_result"] = {"status": status, "success": res.success, "cycles": res.cycles,
                       "distance_m": res.distance_m, "message": res.message}
out["crawl_feedback"] = [[f.cycles, f.distance_m, f.stage] for _, f in g.feedback]
out["crawl_first_feedback_ms"] = g.first_feedback_ms()

# Cancel mid-crawl: the result says it ended safely; the state shows the anchors holding.
g = Goal(crawl, Crawl.Goal(distance_m=0.0, cycles=0))
wait_until(node, "feedback of the crawl to cancel", lambda: len(g.feedback) >= 3, 20.0)
c = until(g.handle.cancel_goal_async(), 10)
out["cancel_response"] = {"return_code": c.return_code, "canceling": len(c.goals_canceling)}
status, res = g.result(30)
out["cancel_result"] = {"status": status, "success": res.success, "message": res.message}
spin_for(0.3)
s = last_state()
out["after_cancel"] = {"mode": s.mode, "goal_id": s.goal_id,
                       "segments": {x.name: [x.setpoint_pa, x.pressure_pa, x.vented] for x in s.segments}}
out["first_feedback_ms"] = [g.first_feedback_ms(), out["crawl_first_feedback_ms"]]

# The rest of the tube to the plate, then the insert goal.
t0 = time.monotonic()
g = Goal(crawl, Crawl.Goal(distance_m=0.0, cycles=0))
status, res = g.result(150)
out["to_plate"] = {"status": status, "success": res.success, "cycles": res.cycles,
                   "distance_m": res.distance_m, "message": res.message, "wall_s": time.monotonic() - t0}
out["at_plate"] = last_state().at_plate
g = Goal(insert, Insert.Goal(hole_angle_rad=hole_angle_rad, tolerance_rad=tolerance_rad))
out["insert_accepted"] = g.handle.accepted
status, res = g.result(120)
out["insert_result"] = {"status": status, "inserted": res.inserted, "attempts": res.attempts,
                        "angle_rad": res.angle_rad, "message": res.message}
out["insert_feedback"] = [[f.attempt, f.twist_angle_rad] for _, f in g.feedback]
out["insert_first_feedback_ms"] = g.first_feedback_ms()
s = last_state()
out["final_state"] = {"inserted": s.inserted, "at_plate": s.at_plate, "mode": s.mode, "cycles": s.cycles,
                      "distance_m": s.distance_m}
spin_for(0.3)
out["rosout"] = [[int(m.level), m.msg] for m in logs if "wormd" in m.name]
out["status_codes"] = {"succeeded": GoalStatus.STATUS_SUCCEEDED, "canceled": GoalStatus.STATUS_CANCELED,
                       "aborted": GoalStatus.STATUS_ABORTED}
finish(out)
