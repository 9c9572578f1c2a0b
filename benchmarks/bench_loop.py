#!/usr/bin/env python3
"""Real-time factor of the full closed loop at a 1 ms control period (the circle, lockstep),
nodes in separate processes and in one process, each with rclpy's SingleThreadedExecutor and
with rclpy.experimental.EventsExecutor; plus the latency of one hop (ping-pong of a JointState,
half the round trip). Prints tables of medians over repeated runs. Targets: >= 1.0x in separate
processes, >= 3x in one process (2-core machine).

    python benchmarks/bench_loop.py [--duration 1.0] [--repeats 3] [--record] [--pings 1000]

Separate processes: what `launch_experiment` runs, each node's own entry point
(umm_common.runtime.run_node), the executor chosen through UMM_EXECUTOR.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.environ.setdefault("UMM_ROOT", ROOT)
CIRCLE = os.path.join(ROOT, "config/scenarios/paper_circle.yaml")
DOMAIN = 49


# ------------------------------------------------------------------ closed loop
def loop_processes(scenario, executor, record, repeats, composed=False):
    from umm_bringup import launcher
    os.environ["UMM_EXECUTOR"] = executor      # inherited by the node processes (run_node)
    out = []
    for k in range(repeats):
        with tempfile.TemporaryDirectory() as d:
            res = launcher.run(scenario, "acd_observer", run_name=f"bench{k}", bags_dir=d, progress=False,
                               record=record, composed=composed)
        rtf = next(float(t.split("=")[1]) for t in res.sim_summary.split() if t.startswith("real_time_factor="))
        out.append(rtf)
    return out


def loop_composed(scenario, executor, record, repeats):
    """``launch_experiment --composed``: every node, the recorder too, in one composed_nodes
    process (intra-process delivery)."""
    return loop_processes(scenario, executor, record, repeats, composed=True)


def loop_one_process(scenario, executor, record, repeats, intra_process=False):
    from umm_bringup.inprocess import run_in_process
    out = []
    for k in range(repeats):
        with tempfile.TemporaryDirectory() as d:
            res = run_in_process(scenario, "acd_observer", run_dir=os.path.join(d, "b") if record else None,
                                 executor=executor, domain_id=DOMAIN, record=record, intra_process=intra_process)
        out.append(res.real_time_factor)
    return out


# ------------------------------------------------------------------ one hop
def pong(executor: str, domain: int) -> int:
    import rclpy
    from rclpy.context import Context
    from sensor_msgs.msg import JointState
    from umm_common.runtime import make_executor
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("bench_pong", context=ctx)
    pub = node.create_publisher(JointState, "/bench/pong", 10)
    node.create_subscription(JointState, "/bench/ping", lambda m: pub.publish(m), 10)
    ex = make_executor(executor, ctx)
    ex.add_node(node)
    try:
        while rclpy.ok(context=ctx):
            ex.spin_once(timeout_sec=0.1)
    except BaseException:
        pass
    return 0


def hop_latency(executor: str, separate: bool, pings: int) -> float:
    """Median one-way latency (s) of a JointState between two nodes (half the round trip)."""
    import rclpy
    from rclpy.context import Context
    from sensor_msgs.msg import JointState
    from umm_common.runtime import make_executor
    domain = DOMAIN - 1
    proc = None
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node("bench_ping", context=ctx)
        ex = make_executor(executor, ctx)
        ex.add_node(node)
        if separate:
            proc = subprocess.Popen([sys.executable, __file__, "--pong", executor, str(domain)])
        else:
            pn = rclpy.create_node("bench_pong", context=ctx)
            pp = pn.create_publisher(JointState, "/bench/pong", 10)
            pn.create_subscription(JointState, "/bench/ping", lambda m: pp.publish(m), 10)
            ex.add_node(pn)
        got = []
        node.create_subscription(JointState, "/bench/pong", lambda m: got.append(time.perf_counter()), 10)
        pub = node.create_publisher(JointState, "/bench/ping", 10)
        t_end = time.monotonic() + 30
        while ((pub.get_subscription_count() < 1 or node.count_publishers("/bench/pong") < 1)
               and time.monotonic() < t_end):
            ex.spin_once(timeout_sec=0.05)
        msg = JointState(name=["joint1", "joint2", "joint3"], position=[0.1, 0.2, 0.3], velocity=[0.0] * 3,
                         effort=[0.0] * 3)
        rtts = []
        for k in range(pings + 50):
            n0 = len(got)
            t0 = time.perf_counter()
            pub.publish(msg)
            t_lim = time.monotonic() + 1.0
            while len(got) == n0 and time.monotonic() < t_lim:
                ex.spin_once(timeout_sec=0.01)
            if len(got) > n0 and k >= 50:
                rtts.append(got[-1] - t0)
        return statistics.median(rtts) / 2 if rtts else float("nan")
    finally:
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=10)
        rclpy.shutdown(context=ctx)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=1.0, help="s of the circle per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--record", action="store_true", help="with the recorder (default: the loop alone)")
    ap.add_argument("--pings", type=int, default=1000)
    ap.add_argument("--skip-loop", action="store_true")
    a = ap.parse_args(argv)
    from umm_bringup.inprocess import short_scenario
    rows = []
    if not a.skip_loop:
        with tempfile.TemporaryDirectory() as d:
            sc = short_scenario(CIRCLE, a.duration, d)
            layouts = (("separate processes", loop_processes, ("single", "events")),
                       ("one process", loop_one_process, ("single", "events")),
                       ("composed (launcher --composed, intra-process)", loop_composed, ("events",)))
            for layout, fn, executors in layouts:
                for ex in executors:
                    print(f"[bench] loop: {layout}, {ex} executor, {a.repeats} x {a.duration} s ...", flush=True)
                    r = fn(sc, ex, a.record, a.repeats)
                    rows.append((layout, ex, statistics.median(r), min(r), max(r)))
        print(f"\nClosed loop, circle, 1 ms period, mode acd_observer, {'with' if a.record else 'without'} "
              f"recorder; real-time factor (sim s / wall s), median of {a.repeats}:\n")
        print("| nodes | executor | RTF median | min | max | target |")
        print("|---|---|---|---|---|---|")
        for layout, ex, med, lo, hi in rows:
            target = {"separate processes": ">= 0.5x (issue 8)", "one process": "-"}.get(layout, ">= 1.0x (issue 8)")
            print(f"| {layout} | {ex} | {med:.2f}x | {lo:.2f} | {hi:.2f} | {target} |")
    print(f"\n[bench] hop latency, {a.pings} pings each ...", flush=True)
    print("\nOne hop (JointState, 3 joints), median of half the round trip:\n")
    print("| nodes | executor | latency |")
    print("|---|---|---|")
    for separate in (True, False):
        for ex in ("single", "events"):
            lat = hop_latency(ex, separate, a.pings)
            print(f"| {'separate processes' if separate else 'one process'} | {ex} | {1e6 * lat:.0f} us |", flush=True)
    print("\nA lockstep step is 4 hops in series (sim -> idp -> observer -> controller -> sim) plus the work.")
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--pong":
        sys.exit(pong(sys.argv[2], int(sys.argv[3])))
    sys.exit(main())
