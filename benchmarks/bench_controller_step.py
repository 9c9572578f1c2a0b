#!/usr/bin/env python3
"""Cost of one TACDController.step per mode (the controller's core, no ROS), and of the
inversion's one-off work when a reference arrives (P* and P*_h on every sample). Prints a
Markdown table, median over repeated batches (us per step; s per set_reference).

    python benchmarks/bench_controller_step.py [--steps 2000] [--repeats 5]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
for pkg in ("umm_common", "umm_dynamics", "umm_controller", "umm_scenario"):
    sys.path.insert(0, os.path.join(ROOT, "src", pkg))
os.chdir(ROOT)
from umm_common.modes import MODES  # noqa: E402
from umm_controller.control import ControllerParams, TACDController  # noqa: E402
from umm_controller.ik import joint_reference  # noqa: E402
from umm_controller.paths import tool_path  # noqa: E402
from umm_dynamics import load_arm, load_drives  # noqa: E402
from umm_scenario.scenario import load_scenario  # noqa: E402


def paper_sine():
    """(arm, drives, joint reference) of the paper's sine scenario: what the controller
    benchmarks run on (this one and bench_controller_node)."""
    sc = load_scenario("config/scenarios/paper_sine.yaml")
    arm = load_arm(sc.arm_urdf, sc.arm_hydro)
    ref = joint_reference(arm, tool_path(sc.path, sc.file), sc.duration, sc.control_period, seed=sc.initial_q)
    return arm, load_drives(sc.drives, arm.joint_names), ref


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    arm, d, ref = paper_sine()
    samples = [ref.sample(k * 1e-3) + (ref.sample_jerk(k * 1e-3),) for k in range(a.steps)]
    P, Dh = np.zeros(d.n), np.full(d.n, 0.01)
    print("| mode | us per step (median of batches) | set_reference s |\n|---|---|---|")
    for mode in MODES:
        per_step, setup = [], []
        for _ in range(a.repeats):
            ctl = TACDController(d, ControllerParams(mode=mode), arm=arm)
            t0 = time.perf_counter()
            ctl.set_reference(ref)
            setup.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            for k, (qs, qds, qdds, qddds) in enumerate(samples):
                ctl.step(1e-3, qs, qds, d.ip * qds, qs, qds, qdds, qddds, P, Dh, t_ref=k * 1e-3)
            per_step.append((time.perf_counter() - t0) / a.steps * 1e6)
        print(f"| {mode} | {statistics.median(per_step):.0f} | {statistics.median(setup):.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
