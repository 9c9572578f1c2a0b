"""One hop between two processes against the publishing period: what separate processes pay per
message on this machine, before any node does any work.

    python benchmarks/bench_hop.py [--periods 1,2,4] [--seconds 2] [--repeats 2] [--priority 45] [--idle-poll]
                                   [--spin]

A publisher process sends a JointState every period (absolute deadlines), stamped with the wall
clock just before the publish; a subscriber process (rclpy's EventsExecutor, as the nodes) takes
the wall clock in its callback. Both on SCHED_FIFO at ``--priority`` where allowed, Fast DDS with
the launcher's real-time profile (UDPv4, config/fastdds_realtime_localhost.xml), each pair in a
domain of its own. Prints p50 / p90 / p99 of publish-to-callback per period, the periods
alternated within each repeat. ``--idle-poll``: the same with umm_common.timing.idle_polling;
``--spin``: the subscriber's executor polls instead of sleeping until the next event.
Measured, not asserted.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from contextlib import nullcontext

import numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))

_PEER = r'''
import os, sys, time
import numpy as np
import rclpy
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import JointState
role, period, seconds = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
priority, domain = int(sys.argv[4]), int(sys.argv[5])
if priority > 0:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError:
        pass
rclpy.init(domain_id=domain)
node = rclpy.create_node("hop_" + role)
if role == "pub":
    pub = node.create_publisher(JointState, "/hop", 10)
    while pub.get_subscription_count() < 1:
        time.sleep(0.01)
    time.sleep(0.5)
    t0 = time.monotonic()
    for k in range(1, int(seconds / period) + 1):
        deadline = t0 + k * period
        while time.monotonic() < deadline:
            time.sleep(max(0.0, deadline - time.monotonic()))
        m = JointState(name=["j"], position=[0.0])
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
        pub.publish(m)
    pub.wait_for_all_acked()
    time.sleep(0.2)
else:
    got = []
    node.create_subscription(JointState, "/hop", lambda m: got.append(
        time.time_ns() - (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)), 10)
    ex = EventsExecutor()
    ex.add_node(node)
    print("ready", flush=True)
    t_end = time.monotonic() + seconds + 5.0
    n = int(seconds / period)
    while time.monotonic() < t_end and len(got) < n:
        ex.spin_once(timeout_sec=float(sys.argv[6]))
    np.save(sys.stdout.buffer, np.asarray(got, dtype=np.int64))
'''


def hop(period: float, seconds: float, priority: int, domain: int, spin: bool = False) -> np.ndarray:
    """Publish-to-callback times (s) of one publisher/subscriber pair; ``spin``: the subscriber's
    executor polls (spin_once without a timeout) instead of waiting for the next event."""
    args = [str(period), str(seconds), str(priority), str(domain), "0" if spin else "0.1"]
    sub = subprocess.Popen([sys.executable, "-c", _PEER, "sub", *args], stdout=subprocess.PIPE)
    assert sub.stdout.readline().strip() == b"ready"
    pub = subprocess.Popen([sys.executable, "-c", _PEER, "pub", *args])
    out = sub.communicate(timeout=seconds + 60)[0]
    pub.wait(timeout=30)
    import io
    return np.load(io.BytesIO(out)).astype(float) * 1e-9


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--periods", default="1,2,4", help="ms")
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--priority", type=int, default=45)
    ap.add_argument("--idle-poll", action="store_true")
    ap.add_argument("--spin", action="store_true", help="the subscriber's executor polls instead of waiting")
    a = ap.parse_args()
    sys.path.insert(0, os.path.join(ROOT, "src", "umm_common"))
    from umm_common.timing import idle_polling
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", os.path.join(ROOT, "config/fastdds_realtime_localhost.xml"))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    periods = [float(p) * 1e-3 for p in a.periods.split(",")]
    got = {p: [] for p in periods}
    domain = 90
    with idle_polling() if a.idle_poll else nullcontext():
        for _r in range(a.repeats):
            for p in periods:
                got[p].append(hop(p, a.seconds, a.priority, domain, a.spin))
                domain = 90 + (domain - 89) % 10
                time.sleep(0.2)
    print(f"one hop, publish to callback, {a.repeats} x {a.seconds:g} s a period (alternated), "
          f"SCHED_FIFO {a.priority}, UDPv4{', idle polling' if a.idle_poll else ''}"
          f"{', the subscriber polling' if a.spin else ''}")
    print()
    print("| period | messages | p50 / p90 / p99, us | p50 of each repeat, us |")
    print("|---|---|---|---|")
    for p in periods:
        allv = np.concatenate(got[p]) * 1e6
        each = " / ".join(f"{np.median(g) * 1e6:.0f}" for g in got[p])
        print(f"| {p * 1e3:g} ms | {allv.size} | {np.median(allv):.0f} / {np.percentile(allv, 90):.0f} / "
              f"{np.percentile(allv, 99):.0f} | {each} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
