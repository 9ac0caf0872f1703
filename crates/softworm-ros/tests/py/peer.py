"""What every rclpy peer script of the softworm-ros tests shares: a node, waiting for the
daemon on the graph, calling a service with a deadline, and printing one JSON result.

The scripts only observe and report; the Rust tests decide what passes."""

import json
import sys
import time

import rclpy
from rclpy.node import Node

NS = "/softworm"
NODE = "/softworm/wormd"


def start(name):
    rclpy.init()
    return rclpy.create_node(name)


def wait_until(node, what, pred, timeout_s=30.0):
    """Spins until pred() is true; raises with `what` when it is not within the time."""
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            raise TimeoutError(f"{what}: not within {timeout_s} s")
        rclpy.spin_once(node, timeout_sec=0.05)
    return time.monotonic() - t0


def call(node, client, request, timeout_s=15.0):
    """One service call; returns (response, round trip in s)."""
    if not client.wait_for_service(timeout_sec=timeout_s):
        raise TimeoutError(f"service {client.srv_name} not available")
    t0 = time.perf_counter()
    fut = client.call_async(request)
    rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout_s)
    if not fut.done():
        raise TimeoutError(f"service {client.srv_name} did not answer within {timeout_s} s")
    return fut.result(), time.perf_counter() - t0


def warm_up(node, client, request, attempts=5, attempt_s=3.0):
    """The first call of an idempotent service, sent again until it is answered (at most
    `attempts` times, `attempt_s` each). DDS discovery matches a client's request writer and
    its reply reader separately: `wait_for_service` can return before the server has matched
    the reader, and a reply sent then is lost (seen once in a fresh-clone run: no answer
    within 15 s). Measure round trips only after this."""
    for _ in range(attempts - 1):
        try:
            return call(node, client, request, timeout_s=attempt_s)
        except TimeoutError:
            pass
    return call(node, client, request, timeout_s=attempt_s)


def percentile(xs, q):
    xs = sorted(xs)
    if not xs:
        return float("nan")
    k = min(len(xs) - 1, max(0, int(round(q / 100.0 * (len(xs) - 1)))))
    return xs[k]


def finish(result):
    print("RESULT " + json.dumps(result, default=str), flush=True)
    try:
        rclpy.shutdown()
    except Exception:  # noqa: BLE001 (already shut down)
        pass
    sys.exit(0)
