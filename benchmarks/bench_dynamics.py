#!/usr/bin/env python3
"""Benchmark of umm_dynamics.inverse_dynamics against bare pinocchio.rnea, measured in the same run.

Prints a Markdown table: median time per call (us) over repeated batches, and the ratio to
pinocchio.rnea on the same model and states. Targets (issue 2): paper arm, quadratic drag in
closed form, <= 25 us per call and <= 30x pinocchio.rnea.

    python benchmarks/bench_dynamics.py [--calls 2000] [--repeats 15]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np
import pinocchio as pin

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.join(ROOT, "src", "umm_dynamics"))
from umm_dynamics import load_arm  # noqa: E402
from umm_dynamics import hydrodynamics as hd  # noqa: E402


def median_us(fn, states, calls, repeats):
    """Median over ``repeats`` batches of the mean time per call (us)."""
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(calls):
            q, qd, qdd = states[k % len(states)]
            fn(q, qd, qdd)
        samples.append((time.perf_counter() - t0) / calls * 1e6)
    return statistics.median(samples)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    arms = {
        "paper arm (3-DOF)": load_arm(os.path.join(ROOT, "config/paper_arm.urdf"),
                                      os.path.join(ROOT, "config/paper_arm_hydro.yaml")),
        "arm6 (6-DOF)": load_arm(os.path.join(ROOT, "config/arm6.urdf"), os.path.join(ROOT, "config/arm6_hydro.yaml")),
    }
    rows = []
    for name, arm in arms.items():
        rng = np.random.default_rng(0)
        states = [(rng.uniform(-3, 3, arm.n), rng.normal(0, 1, arm.n), rng.normal(0, 2, arm.n)) for _ in range(64)]
        model, data = arm.model, arm.model.createData()
        variants = [("closed form", arm.with_options(segments=0))]
        if arm.n == 3:
            variants += [(f"N = {N} segments", arm.with_options(segments=N)) for N in (1, 10, 100)]
        for label, a in variants:
            a.inverse_dynamics(*states[0])  # compile / warm up
            t_rnea = median_us(lambda q, v, w: pin.rnea(model, data, q, v, w), states, args.calls, args.repeats)
            t_ours = median_us(a.inverse_dynamics, states, args.calls, args.repeats)
            K, W = a.K, a.weights
            t_kernel = median_us(lambda q, v, w: hd.rnea(K, q, v, w, W), states, args.calls, args.repeats)
            rows.append((name, label, t_ours, t_kernel, t_rnea, t_ours / t_rnea))
    print(f"inverse_dynamics benchmark: median of {args.repeats} batches x {args.calls} calls, "
          f"numpy {np.__version__}, pinocchio {pin.__version__}")
    print()
    print("| arm | drag integral | inverse_dynamics us | kernel only us | pinocchio.rnea us | ratio to rnea |")
    print("|---|---|---|---|---|---|")
    for name, label, t, tk, tr, ratio in rows:
        print(f"| {name} | {label} | {t:.1f} | {tk:.1f} | {tr:.2f} | {ratio:.1f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
