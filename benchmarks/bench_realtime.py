"""Real-time closed loop: the paper circle against a plant integrated on the wall clock.

    python benchmarks/bench_realtime.py [--duration 2.0] [--periods 1,2,4] [--mode acd_observer_ff]

Composed deployment (every node its own rclpy Node, all in one process and one executor, the
recorder included, as ``umm_bringup.inprocess`` builds them), sim_node ``mode: realtime``,
controller and observer ``timing: realtime``, no /clock. For each control period it prints
the tool error (max / RMS over t >= 0.5 s, from the simulator's ground truth in the bag), the
state-to-command latency the simulator measured (p50 / p99 / p99.9 / max), the share of missed
periods, the age of P and D^ the controller used, and the CPU time of the process per control
period. Measured, not asserted: run it on your machine.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import yaml

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
for pkg in ("umm_common", "umm_dynamics", "umm_scenario", "umm_sim", "umm_observer", "umm_controller", "umm_bringup"):
    sys.path.insert(0, os.path.join(ROOT, "src", pkg))
os.environ.setdefault("UMM_ROOT", ROOT)

from umm_bringup.inprocess import run_in_process, short_scenario  # noqa: E402
from umm_bringup.registry import REALTIME_OVERRIDES  # noqa: E402

REALTIME = list(REALTIME_OVERRIDES)


def scenario_with_period(duration: float, period: float, out_dir: str) -> str:
    path = short_scenario(os.path.join(ROOT, "config/scenarios/paper_circle.yaml"), duration, out_dir)
    with open(path, encoding="utf-8") as f:
        data = yaml.safe_load(f)
    data["control_period"] = period
    data["name"] = f"paper_circle_{period * 1e3:g}ms"
    out = os.path.join(out_dir, f"circle_{period * 1e3:g}ms.yaml")
    with open(out, "w", encoding="utf-8") as f:
        yaml.safe_dump(data, f, sort_keys=False)
    return out


def tool_error(bag: str) -> tuple:
    from mcap_ros2.reader import read_ros2_messages
    rows, labels = [], None
    for name in sorted(os.listdir(bag)):
        if name.endswith(".mcap"):
            for m in read_ros2_messages(os.path.join(bag, name), topics=["/sim/ground_truth"]):
                labels = labels or m.ros_msg.layout.dim[0].label.split(",")
                rows.append(list(m.ros_msg.data))
    gt = np.array(rows)
    t = gt[:, labels.index("t")]
    tool = gt[:, [labels.index(k) for k in ("tool_x", "tool_y", "tool_z")]]
    ref = np.column_stack([0.3 * np.sin(1.5 * t) + 0.4, 0.3 * np.cos(1.5 * t) + 0.4, np.full_like(t, 0.01)])
    e = 1e3 * np.linalg.norm(tool - ref, axis=1)[t >= 0.5]
    return float(e.max()), float(np.sqrt(np.mean(e ** 2))), len(t)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--periods", default="1,2,4", help="control periods, ms")
    ap.add_argument("--mode", default="acd_observer_ff")
    ap.add_argument("--no-record", action="store_true", help="without the recorder (tool error from the sim's counters)")
    ap.add_argument("--no-intra-process", action="store_true", help="every delivery through Fast DDS")
    a = ap.parse_args()
    out = "/tmp/umm_bench_realtime"
    rows = []
    for k, ms in enumerate(float(x) for x in a.periods.split(",")):
        sc = scenario_with_period(a.duration, ms * 1e-3, out)
        kept = {}
        wall0 = time.monotonic()
        r = run_in_process(sc, a.mode, run_dir=os.path.join(out, f"bag_{ms:g}ms"), extra=REALTIME,
                           domain_id=60 + k, record=not a.no_record, intra_process=not a.no_intra_process,
                           keep=lambda nodes: kept.update(
                               sim=nodes["sim_node"].counters(),
                               ctl={kv.key: kv.value for kv in nodes["controller_node"].statuses()[0].values}))
        cpu = r.cpu_time        # from the simulation's start to its end (start-up excluded)
        steps = kept["sim"]["steps"]
        emax, erms, n = tool_error(r.bag) if r.bag else (float("nan"), float("nan"), steps - kept["sim"]["missed_periods"])
        s, c = kept["sim"], kept["ctl"]
        rows.append((ms, emax, erms, s["latency_p50_ms"], s["latency_p99_ms"], s["latency_p99.9_ms"],
                     s["latency_max_ms"], 100.0 * s["missed_periods"] / max(steps, 1), c.get("P_age_p50_ms"),
                     c.get("P_age_p99_ms"), 1e3 * cpu / steps, 1e3 * cpu / max(n, 1), time.monotonic() - wall0))
    print(f"\nreal-time closed loop, composed (one process, one executor), "
          f"{'no recorder' if a.no_record else 'recorder in the process'}, "
          f"{'Fast DDS between the nodes' if a.no_intra_process else 'intra-process delivery'}, "
          f"{a.mode}, paper circle {a.duration:g} s")
    print("| period | tool error max / RMS, mm | latency p50 / p99 / p99.9 / max, ms | missed periods "
          "| P age p50 / p99, ms | CPU per period, ms | CPU per published state, ms |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]:g} ms | {r[1]:.1f} / {r[2]:.1f} | {r[3]:.3f} / {r[4]:.3f} / {r[5]:.3f} / {r[6]:.3f} | "
              f"{r[7]:.1f} % | {r[8]} / {r[9]} | {r[10]:.2f} | {r[11]:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
