"""An iceoryx2 peer of wormd written against the documented layouts only (softworm-ipc's
payload doc): reads the state, sends a command, prints one JSON object per line.

Usage: ipc_peer.py PREFIX read N        -> N states (sequence, lifecycle, mode, pressures)
       ipc_peer.py PREFIX vent          -> the reply to a Vent command
       ipc_peer.py PREFIX set SEG PA    -> the reply to a SetPressure command
"""

import ctypes
import json
import sys
import time

import iceoryx2 as iox2

MAX_SEGMENTS = 8


class SegmentState(ctypes.Structure):
    _fields_ = [
        ("pressure_pa", ctypes.c_double),
        ("setpoint_pa", ctypes.c_double),
        ("max_pressure_pa", ctypes.c_double),
        ("stretch", ctypes.c_double),
        ("diameter_m", ctypes.c_double),
        ("twist_rad", ctypes.c_double),
        ("vented", ctypes.c_uint8),
        ("contact", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 6),
    ]

    @staticmethod
    def type_name() -> str:
        return "softworm::SegmentState"


class WormState(ctypes.Structure):
    _fields_ = [
        ("sequence", ctypes.c_uint64),
        ("unix_ns", ctypes.c_uint64),
        ("time_s", ctypes.c_double),
        ("distance_m", ctypes.c_double),
        ("goal_distance_m", ctypes.c_double),
        ("goal_id", ctypes.c_uint64),
        ("cycles", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("lifecycle", ctypes.c_uint8),
        ("segment_count", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 6),
        ("segments", SegmentState * MAX_SEGMENTS),
        ("mode", ctypes.c_char * 16),
        ("stage", ctypes.c_char * 32),
        ("fault", ctypes.c_char * 160),
        ("link", ctypes.c_char * 64),
        ("health_flags", ctypes.c_uint32),
        ("loop_stalls", ctypes.c_uint32),
        ("loop_longest_s", ctypes.c_double),
        ("loop_overruns", ctypes.c_uint64),
        ("recording", ctypes.c_uint8),
        ("surface_state", ctypes.c_uint8 * 3),
        ("surface_restarts", ctypes.c_uint16 * 3),
        ("reserved2", ctypes.c_uint8 * 6),
        ("health", ctypes.c_char * 160),
    ]

    @staticmethod
    def type_name() -> str:
        return "softworm::WormState"


class Command(ctypes.Structure):
    _fields_ = [
        ("kind", ctypes.c_uint32),
        ("segment", ctypes.c_uint32),
        ("session", ctypes.c_uint64),
        ("value", ctypes.c_double),
        ("value2", ctypes.c_double),
        ("count", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "softworm::Command"


class Reply(ctypes.Structure):
    _fields_ = [
        ("goal_id", ctypes.c_uint64),
        ("ok", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 7),
        ("message", ctypes.c_char * 240),
    ]

    @staticmethod
    def type_name() -> str:
        return "softworm::Reply"


assert ctypes.sizeof(WormState) == 984, ctypes.sizeof(WormState)
assert ctypes.sizeof(Command) == 40
assert ctypes.sizeof(Reply) == 256


def command(node, prefix, cmd):
    svc = (
        node.service_builder(iox2.ServiceName.new(prefix + "/command"))
        .request_response(Command, Reply)
        .open()
    )
    client = svc.client_builder().create()
    pending = client.send_copy(cmd)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        r = pending.receive()
        if r is not None:
            rep = r.payload().contents
            return {"ok": bool(rep.ok), "message": rep.message.decode(), "goal_id": rep.goal_id}
        time.sleep(0.001)
    raise SystemExit("no reply within 5 s")


def main():
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    prefix, what = sys.argv[1], sys.argv[2]
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    if what == "read":
        n = int(sys.argv[3])
        svc = (
            node.service_builder(iox2.ServiceName.new(prefix + "/state"))
            .publish_subscribe(WormState)
            .open()
        )
        sub = svc.subscriber_builder().create()
        got = 0
        deadline = time.monotonic() + 10
        while got < n and time.monotonic() < deadline:
            s = sub.receive()
            if s is None:
                time.sleep(0.0005)
                continue
            st = s.payload().contents
            segs = [st.segments[i] for i in range(st.segment_count)]
            print(
                json.dumps(
                    {
                        "sequence": st.sequence,
                        "unix_ns": st.unix_ns,
                        "recv_unix_ns": time.time_ns(),
                        "lifecycle": st.lifecycle,
                        "mode": st.mode.decode(),
                        "stage": st.stage.decode(),
                        "pressure_pa": [g.pressure_pa for g in segs],
                        "setpoint_pa": [g.setpoint_pa for g in segs],
                        "max_pressure_pa": [g.max_pressure_pa for g in segs],
                        "vented": [g.vented for g in segs],
                    }
                ),
                flush=True,
            )
            got += 1
        if got < n:
            raise SystemExit(f"only {got} of {n} states within 10 s")
    elif what == "vent":
        print(json.dumps(command(node, prefix, Command(kind=1))), flush=True)
    elif what == "set":
        cmd = Command(kind=3, segment=int(sys.argv[3]), value=float(sys.argv[4]))
        print(json.dumps(command(node, prefix, cmd)), flush=True)
    else:
        raise SystemExit(f"unknown action {what}")


if __name__ == "__main__":
    main()
