"""Measures the daemon as it runs (release build, simulated worm in real time, ROS 2 and
recording on): control-loop period p50/p99/max (from its /diagnostics: the last 1 s window, and the
median and worst p99 of every window of the phase) idle and while crawling, service round trip from rclpy (p50/p99), action goal -> first feedback, recording
throughput and the daemon's CPU share, idle CPU and memory. Not a test: a measured report.

Usage: wormd_bench.py WORMD_BINARY CONFIG OUT.json  (run by launch-scripts/bench-wormd)"""

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

binary, config, out_path = sys.argv[1], sys.argv[2], sys.argv[3]
os.environ.setdefault("ROS_DOMAIN_ID", "77")
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "crates/softworm-ros/tests/py"))

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from softworm_interfaces.action import Crawl  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from peer import NODE, NS, call, percentile  # noqa: E402

rec_dir = tempfile.mkdtemp(prefix="wormd-bench-")
proc = subprocess.Popen([binary, "--config", config, "--record-dir", rec_dir],
                        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
assert "wormd: ready" in proc.stdout.readline()
hz = os.sysconf("SC_CLK_TCK")


def cpu_s():
    f = open(f"/proc/{proc.pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / hz


def rss_mb():
    for line in open(f"/proc/{proc.pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def rec_bytes():
    return sum(p.stat().st_size for p in Path(rec_dir).glob("*.mcap"))


rclpy.init()
node = rclpy.create_node("wormd_bench")
diags = []
node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diags.append(m), 10)
change = node.create_client(ChangeState, f"{NODE}/change_state")
get_state = node.create_client(GetState, f"{NODE}/get_state")
vent = node.create_client(Trigger, f"{NS}/vent")
crawl = ActionClient(node, Crawl, f"{NS}/crawl")
crawl.wait_for_server(timeout_sec=30)


def spin(s):
    t = time.monotonic() + s
    while time.monotonic() < t:
        rclpy.spin_once(node, timeout_sec=0.02)


def loop_timing(since=0):
    """The loop's last statistics window, and the p99 of every 1 s window since diags[since]."""
    def of(d):
        for st in d.status:
            if st.name.endswith("control loop"):
                return {kv.key: kv.value for kv in st.values}
        return {}
    last = of(diags[-1]) if diags else {}
    p99s = sorted(float(of(d).get("period_p99_us", "nan")) for d in diags[since:])
    if p99s:
        last["windows"] = len(p99s)
        last["window_p99_us_median"] = p99s[len(p99s) // 2]
        last["window_p99_us_worst"] = p99s[-1]
    return last


res = {}
call(node, change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE)))
spin(3.0)
c0, t0, d0 = cpu_s(), time.monotonic(), len(diags)
spin(10.0)
res["idle_inactive"] = {"cpu_percent": 100 * (cpu_s() - c0) / (time.monotonic() - t0), "rss_mb": rss_mb(),
                        "loop": loop_timing(d0)}
for name, client, req in (("get_state", get_state, GetState.Request()), ("vent", vent, Trigger.Request())):
    xs = [call(node, client, req)[1] * 1e3 for _ in range(500)]
    res[f"{name}_ms"] = {"p50": percentile(xs, 50), "p99": percentile(xs, 99), "max": max(xs)}
call(node, change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_ACTIVATE)))
fb_ms = []
b0, c0, t0, d0 = rec_bytes(), cpu_s(), time.monotonic(), len(diags)
for _ in range(4):
    first = {}
    t_sent = time.perf_counter()
    fut = crawl.send_goal_async(Crawl.Goal(distance_m=0.0, cycles=2),
                                feedback_callback=lambda m: first.setdefault("t", time.perf_counter()))
    rclpy.spin_until_future_complete(node, fut, timeout_sec=10)
    r = fut.result().get_result_async()
    rclpy.spin_until_future_complete(node, r, timeout_sec=60)
    if "t" in first:
        fb_ms.append(1e3 * (first["t"] - t_sent))
spin(1.5)
dt = time.monotonic() - t0
res["crawling"] = {"seconds": dt, "cpu_percent": 100 * (cpu_s() - c0) / dt, "rss_mb": rss_mb(),
                   "recording_kb_per_s": (rec_bytes() - b0) / 1e3 / dt, "loop": loop_timing(d0)}
res["goal_to_first_feedback_ms"] = {"p50": percentile(fb_ms, 50), "max": max(fb_ms) if fb_ms else None, "n": len(fb_ms)}
proc.send_signal(signal.SIGINT)
proc.wait(timeout=15)
res["exit_code"] = proc.returncode
Path(out_path).write_text(json.dumps(res, indent=2))
print(json.dumps(res, indent=2))
