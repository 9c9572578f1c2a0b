#!/usr/bin/env python3
"""CPU cost of controller_node per state in real time (``timing: realtime``, ``input_wait`` 0,
delay compensation on): its P, D^ and joint_states callbacks called directly, in that order,
with messages built beforehand (no executor, no delivery; the command's publish included, to
no subscriber). The glue around bench_controller_step's core: message conversion, the
prediction, the reference sampling, the statistics, the publish. Prints a Markdown table,
median over repeated batches (us of this thread's CPU time per state).

    python benchmarks/bench_controller_node.py [--states 2000] [--repeats 5]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))     # bench_controller_step's paper_sine
for pkg in ("umm_common", "umm_dynamics", "umm_controller", "umm_scenario"):
    sys.path.insert(0, os.path.join(ROOT, "src", pkg))
os.chdir(ROOT)
import rclpy  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from bench_controller_step import paper_sine  # noqa: E402
from umm_common import messages  # noqa: E402
from umm_common.modes import MODES  # noqa: E402
from umm_controller.controller_node import ControllerNode  # noqa: E402

DOMAIN = 57


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--states", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    _arm, _drives, ref = paper_sine()
    names = list(ref.joint_names)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    t0 = time.time_ns() - 60_000_000_000      # a minute old: the lead is the whole period
    batches = []
    for b in range(a.repeats):
        batch = []
        for k in range(a.states):
            stamp = t0 + (b * a.states + k) * 1_000_000
            q, qd, _ = ref.sample(k * 1e-3)
            batch.append((messages.arrays_to_joint_state(stamp, names, effort=np.full(len(names), 0.1)),
                          messages.arrays_to_joint_state(stamp, names, effort=np.full(len(names), 0.3)),
                          messages.arrays_to_joint_state(stamp, names, q, qd, np.zeros(len(names)))))
        batches.append(batch)
    print("| mode | us per state (P, D^, joint_states callbacks) |\n|---|---|")
    for mode in MODES:
        node = ControllerNode(context=ctx, parameter_overrides=[
            Parameter("timing", value="realtime"), Parameter("mode", value=mode), Parameter("input_wait", value=0.0)])
        node._on_reference(messages.reference_to_msg(ref, 0))
        per_state = []
        for batch in batches:
            node._reset_run()
            t = time.thread_time()
            for P, D, js in batch:
                node._on_torques(P)
                node._on_disturbance(D)
                node._on_joint_states(js)
            per_state.append((time.thread_time() - t) / a.states * 1e6)
        node.destroy_node()
        print(f"| {mode} | {statistics.median(per_state):.0f} |")
    rclpy.shutdown(context=ctx)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
