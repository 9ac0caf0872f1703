"""Action goals to the daemon from rclpy, for its recording of them: configure and
activate, then a crawl goal with a NaN distance (refused), an insert goal before the plate
(refused), a crawl of one cycle (accepted) with a second crawl sent while it runs
(refused), and the first crawl's result.

Usage: ros_goals.py
Prints one JSON line (RESULT {...}); the Rust test reads the recording and decides."""

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rclpy.action import ActionClient
from softworm_interfaces.action import Crawl, Insert

from peer import NODE, NS, call, finish, start

node = start("softworm_goals")
change = node.create_client(ChangeState, f"{NODE}/change_state")
crawl = ActionClient(node, Crawl, f"{NS}/crawl")
insert = ActionClient(node, Insert, f"{NS}/insert")
if not crawl.wait_for_server(timeout_sec=40) or not insert.wait_for_server(timeout_sec=10):
    raise TimeoutError("the daemon's action servers are not on the graph")


def until(fut, timeout_s):
    rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout_s)
    if not fut.done():
        raise TimeoutError(f"no answer within {timeout_s} s")
    return fut.result()


def send(client, goal):
    return until(client.send_goal_async(goal), 15)


out = {}
for name, tid in (("configure", Transition.TRANSITION_CONFIGURE), ("activate", Transition.TRANSITION_ACTIVATE)):
    r, _ = call(node, change, ChangeState.Request(transition=Transition(id=tid)))
    out[name] = r.success
out["crawl_nan_accepted"] = send(crawl, Crawl.Goal(distance_m=float("nan"), cycles=0)).accepted
out["insert_accepted"] = send(insert, Insert.Goal(hole_angle_rad=-0.5, tolerance_rad=0.25)).accepted
h = send(crawl, Crawl.Goal(distance_m=0.0, cycles=1))
out["crawl_accepted"] = h.accepted
out["second_crawl_accepted"] = send(crawl, Crawl.Goal(distance_m=0.004, cycles=3)).accepted
r = until(h.get_result_async(), 60)
out["crawl_result"] = {"status": r.status, "success": r.result.success, "cycles": r.result.cycles,
                       "distance_m": r.result.distance_m, "message": r.result.message}
finish(out)
